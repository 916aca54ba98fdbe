"""CPU time and memory of the robot's runtime with every loop at its rate, against ``yor sim``.

    python bench/bench_runtime.py [--seconds S] [--json]

Starts ``yor sim`` (its own process: the emulated Pico, eight SPARKs, both PiPERs in MuJoCo, the
grippers' U2D2), then runs :class:`yor_host.runtime.robot.RobotRuntime` in this process on the
simulator's endpoints, with navigation configured, in two phases of ``--seconds`` each:

- ``idle``: every subsystem DISABLED (the loops run, the supervisor holds every device in its
  stop and watches its feedback) -- what ``yor supervise`` does with no client;
- ``active``: every subsystem ENABLED; the base commanded (teleop, 0.05 m/s back and forth), the
  lift homing, both arms holding under stiffness and gravity, both grippers holding; a SLAM pose
  fed at 120 Hz and a depth cloud (12k points) at 15 Hz from feeder threads standing in for the
  network interface, so the navigation (50 Hz), cost-map (10 Hz) and mapping (5 Hz) loops work.

Reported per phase: core-seconds per second of the whole process (``time.process_time``), per
loop thread and for the feeders (``/proc/self/task/<tid>/stat``), the control process (every
thread but mapping and the feeders: what the issue's 0.15 core-s/s goal is about), mapping
alone, loop rates and overruns; the process's RSS and its peak (``/proc/self/status``).
``reference``: a fixed pure-Python + numpy workload timed in the same run (process CPU seconds),
so numbers from different machines can be compared. A benchmark, not a test: nothing asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from yor_host.commands import LiftCommand, Source
from yor_host.config import load_config
from yor_host.kinematics.se2 import SE2
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.nav.planner import GridGeometry
from yor_host.runtime.endpoints import SIM_ENDPOINTS_ENV, read_sim_endpoints
from yor_host.runtime.robot import NavSetup, RobotRuntime

TICK = os.sysconf("SC_CLK_TCK")


def reference_workload() -> float:
    """Process CPU seconds of a fixed workload (a Python loop and small numpy operations,
    the mix the control loops are made of)."""
    t0 = time.process_time()
    acc = 0.0
    a = np.ones(6)
    for i in range(200_000):
        acc += math.sin(i * 1e-3)
        if i % 10 == 0:
            a = a * 0.999 + 0.001
    return time.process_time() - t0 + 0.0 * acc * float(a[0])


def thread_cpu_s(tid: int) -> float:
    try:
        fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime


def rss_mb() -> tuple[float, float]:
    vals = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(("VmRSS:", "VmHWM:")):
            k, v = line.split(":")
            vals[k] = int(v.split()[0]) / 1024.0
    return vals.get("VmRSS", math.nan), vals.get("VmHWM", math.nan)


def synthetic_cloud(n: int = 12_000, seed: int = 0) -> np.ndarray:
    """Points in the camera frame (z forward): a floor 0.8 m below and a wall 2.5 m ahead."""
    rng = np.random.default_rng(seed)
    k = n // 2
    floor = np.column_stack([rng.uniform(-1.5, 1.5, k), np.full(k, 0.8),
                             rng.uniform(0.5, 3.0, k)])
    wall = np.column_stack([rng.uniform(-1.5, 1.5, n - k), rng.uniform(-0.8, 0.8, n - k),
                            np.full(n - k, 2.5)])
    return np.vstack([floor, wall])


# Camera on the base: x forward, 1.0 m up, looking forward (camera z = base x, camera y = -z).
BASE_T_CAMERA = np.array([[0.0, 0.0, 1.0, 0.1], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.0],
                          [0.0, 0.0, 0.0, 1.0]])


class Feeders:
    """SLAM at 120 Hz and depth at 15 Hz into the runtime (the network interface's job)."""

    def __init__(self, rt: RobotRuntime) -> None:
        self.rt = rt
        self.stop = threading.Event()
        self.cloud = synthetic_cloud()
        self.threads = [threading.Thread(target=self._slam, daemon=True),
                        threading.Thread(target=self._depth, daemon=True)]

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def _slam(self) -> None:
        while not self.stop.wait(1 / 120):
            self.rt.feed_slam(self.rt.odometry_pose, self.rt.clock.now())

    def _depth(self) -> None:
        while not self.stop.wait(1 / 15):
            self.rt.feed_cloud(self.cloud, BASE_T_CAMERA, self.rt.clock.now())

    def tids(self) -> list[int]:
        return [t.native_id for t in self.threads if t.native_id is not None]

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(1.0)


def measure_phase(rt: RobotRuntime, feeders: Feeders, seconds: float,
                  drive: bool) -> dict[str, Any]:
    loops = {loop.name: loop for loop in rt.loops}
    tids = {name: tid for name, loop in loops.items() if (tid := loop.thread_id) is not None}
    before = {name: thread_cpu_s(t) for name, t in tids.items()}
    feed0 = sum(thread_cpu_s(t) for t in feeders.tids())
    it0 = {n: lp.stats() for n, lp in loops.items()}
    p0, w0 = time.process_time(), time.monotonic()
    end = w0 + seconds
    k = 0
    while time.monotonic() < end:
        if drive:
            v = 0.05 if (k // 100) % 2 == 0 else -0.05
            rt.submit(Source.TELEOP, "base", ChassisSpeeds(v, 0.0, 0.0))
            rt.submit(Source.TELEOP, "lift", LiftCommand.home())
        k += 1
        time.sleep(0.02)  # a 50 Hz client
    wall = time.monotonic() - w0
    total = (time.process_time() - p0) / wall
    per_loop = {n: (thread_cpu_s(t) - before[n]) / wall for n, t in tids.items()}
    feeders_cpu = (sum(thread_cpu_s(t) for t in feeders.tids()) - feed0) / wall
    mapping = per_loop.get("mapping", 0.0)
    rates = {}
    for n, lp in loops.items():
        s1 = lp.stats()
        rates[n] = {"hz": round((s1.iterations - it0[n].iterations) / wall, 1),
                    "target_hz": round(1 / lp.period_s, 1),
                    "overruns": s1.overruns - it0[n].overruns,
                    "step_p50_ms": round(s1.step_p50_s * 1e3, 3),
                    "step_p99_ms": round(s1.step_p99_s * 1e3, 3)}
    rss, hwm = rss_mb()
    st = rt.state()
    return {
        "seconds": round(wall, 2),
        "process_core_s_per_s": round(total, 4),
        "control_core_s_per_s": round(total - mapping - feeders_cpu, 4),
        "mapping_core_s_per_s": round(mapping, 4),
        "feeders_core_s_per_s": round(feeders_cpu, 4),
        "per_loop_core_s_per_s": {n: round(v, 4) for n, v in per_loop.items()},
        "loops": rates,
        "rss_mb": round(rss, 1), "rss_peak_mb": round(hwm, 1),
        "states": {n: st[n]["state"] for n in rt.supervisor.subsystems()},
        "nav": {k2: st["nav"].get(k2) for k2 in ("phase", "map_updates", "cost_updates")},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--without", nargs="*", default=[], metavar="SUBSYSTEM",
                    help="leave these out (lift, base, arm_left, arm_right, grippers)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="yor-bench-rt-"))
    env = dict(os.environ, **{SIM_ENDPOINTS_ENV: str(tmp / "sim.json")})
    os.environ[SIM_ENDPOINTS_ENV] = str(tmp / "sim.json")
    sim = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out: dict[str, Any] = {}
    try:
        end = time.monotonic() + 30
        while not (tmp / "sim.json").exists():
            if time.monotonic() > end or sim.poll() is not None:
                raise SystemExit("yor sim did not start")
            time.sleep(0.1)
        ref = [reference_workload() for _ in range(3)]
        ep = read_sim_endpoints()
        cfg = load_config()
        keep = tuple(n for n in ("lift", "base", "arm_left", "arm_right", "grippers")
                     if n not in args.without)
        rt = RobotRuntime(cfg, endpoints=ep, subsystems=keep,
                          nav=NavSetup(GridGeometry(-5.0, -5.0, 0.05), (200, 200), SE2()))
        feeders = Feeders(rt)
        rt.start()
        rt.buses_waiting(5.0)
        end = time.monotonic() + 10
        while time.monotonic() < end and not (
                rt.state().get("base", {"verified": True})["verified"] and all(
                    rt.state()[n]["device"]["present"] for n in rt.supervisor.subsystems())):
            time.sleep(0.1)
        feeders.start()
        out["idle"] = measure_phase(rt, feeders, args.seconds, drive=False)
        errors = {}
        try:
            rt.reset()  # a gripper's Bus Watchdog may have fired while the simulator started
        except Exception as e:  # report, and measure what runs
            errors["reset"] = str(e)
        for name in rt.supervisor.subsystems():
            try:
                rt.enable(name)
            except Exception as e:
                errors[name] = str(e)[:200]
        out["enable_errors"] = errors
        out["active"] = measure_phase(rt, feeders, args.seconds, drive=True)
        feeders.close()
        rt.stop()
        ref.append(reference_workload())
        out["reference_workload_cpu_s"] = round(sorted(ref)[len(ref) // 2], 4)
        out["machine"] = {"cpus": os.cpu_count(), "python": sys.version.split()[0]}
    finally:
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for phase in ("idle", "active"):
            p = out[phase]
            print(f"{phase}: process {p['process_core_s_per_s']:.3f} core-s/s (control "
                  f"{p['control_core_s_per_s']:.3f}, mapping {p['mapping_core_s_per_s']:.3f}, "
                  f"feeders {p['feeders_core_s_per_s']:.3f}); RSS {p['rss_mb']} MB (peak "
                  f"{p['rss_peak_mb']}); loops " + ", ".join(
                      f"{n} {r['hz']}/{r['target_hz']} Hz" for n, r in p["loops"].items()))
        print(f"reference workload: {out['reference_workload_cpu_s']:.3f} CPU s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
