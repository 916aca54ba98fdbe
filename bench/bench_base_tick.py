"""Cost of one base control tick as the robot runs it, next to its parts, in one run.

    python bench/bench_base_tick.py [--iterations N] [--json]

- ``kinematics``: discretize, IK, optimize x4, desaturate (bench_kinematics.kinematics_tick);
- ``encode``: the 9 frames of a tick encoded from REV's spec (4 velocity + 4 position setpoints
  and one Secondary Heartbeat);
- ``driver_tick``: ``SwerveDriver.drive`` on a python-can virtual bus: kinematics against the
  measured module angles, optimize, cosine scaling, desaturation, 9 frames encoded and sent;
- ``supervised_tick``: the same through ``Supervisor.step`` (caps, acceleration limits, watchdogs).
Median and p99 per tick (time.perf_counter_ns). A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import random
import sys
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_kinematics import draw_inputs, kinematics_tick, measure

from yor_host.commands import Source
from yor_host.config import load_config
from yor_host.hal import spark_frames as sf
from yor_host.hal.swerve import SwerveDriver
from yor_host.hal.swerve_config import load_swerve_config
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.safety.base import BaseSubsystem
from yor_host.safety.supervisor import Supervisor, SupervisorConfig

_chan = itertools.count()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=20_000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cfg = load_config()
    swerve = load_swerve_config()
    inputs = draw_inputs(1)
    rng = random.Random(2)
    n = len(inputs)

    def kin(i: int) -> object:
        speeds, angles = inputs[i % n]
        return kinematics_tick(speeds, angles)

    ids = [(m.drive_id, m.azimuth_id) for m in swerve.modules]

    def encode(i: int) -> object:
        v = rng.uniform(-1.0, 1.0)
        out = [sf.encode("SECONDARY_HEARTBEAT", None,
                         ENABLED_SPARKS_BITFIELD=sf.enabled_bitfield(swerve.device_ids))]
        for d, z in ids:
            out.append(sf.encode("VELOCITY_SETPOINT", d, SETPOINT=v, ARBITRARY_FEEDFORWARD=0.0,
                                 PID_SLOT=0, ARBITRARY_FEEDFORWARD_UNITS=0))
            out.append(sf.encode("POSITION_SETPOINT", z, SETPOINT=abs(v) * math.pi,
                                 ARBITRARY_FEEDFORWARD=0.0, PID_SLOT=0,
                                 ARBITRARY_FEEDFORWARD_UNITS=0))
        return out

    channel = f"bench-base-{next(_chan)}"
    tx = can.Bus(interface="virtual", channel=channel)
    sink = can.Bus(interface="virtual", channel=channel)  # drained so the queue stays small
    driver = SwerveDriver(tx, swerve, control_period_s=cfg.base.control_period_s)

    def drain() -> None:
        while sink.recv(0) is not None:
            pass

    def tick(i: int) -> object:
        speeds, _ = inputs[i % n]
        driver.drive(speeds, i * 0.01)
        if i % 64 == 0:
            drain()
        return None

    sub = BaseSubsystem(cfg.base, driver)
    sub.mark_verified(True)
    sup = Supervisor([sub], SupervisorConfig(control_period_s=cfg.base.control_period_s))
    # The supervisor needs fresh feedback to stay enabled; the benchmark measures the decision
    # path, so it feeds the watchdog the way the driver's status frames would.
    from yor_host.commands import Feedback

    def feed(now: float) -> None:
        for dev in sub.devices:
            sup.feedback("base", Feedback(dev, now, now, supply_v=12.0), now)

    feed(0.0)
    sup.enable("base", 0.0)

    steps = [0]  # the supervisor's clock must not run backwards: one count over warm-up and run

    def supervised(i: int) -> object:
        steps[0] += 1
        now = 0.01 * steps[0]
        speeds, _ = inputs[i % n]
        feed(now)
        sup.submit(Source.TELEOP, "base", ChassisSpeeds(speeds.vx_mps, speeds.vy_mps,
                                                      speeds.omega_radps), now)
        sup.step(now)
        if i % 64 == 0:
            drain()
        return None

    results = {
        "kinematics": measure(kin, a.iterations),
        "encode": measure(encode, a.iterations),
        "driver_tick": measure(tick, a.iterations),
        "supervised_tick": measure(supervised, a.iterations),
    }
    tx.shutdown()
    sink.shutdown()
    if a.json:
        print(json.dumps(results))
    else:
        for name, r in results.items():
            print(f"{name:<16} median {r['median_us']:8.1f} us   p99 {r['p99_us']:8.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
