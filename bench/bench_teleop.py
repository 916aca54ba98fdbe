"""Teleop latency: from a Quest controller event to the first MIT frame on the arm's bus that
carries the arm's response, over loopback, with every loop of the runtime running.

    python bench/bench_teleop.py [--events N] [--json]

Chosen, as bench/bench_latency.py: ``yor sim`` in its own process (both PiPERs in MuJoCo, the
base, the lift, the grippers), and in this process what ``yor supervise --sim`` runs (the
:class:`~yor_host.runtime.robot.RobotRuntime` on the simulator's endpoints, every loop, and its
network interface on free loopback ports), a scripted headset (a ZeroMQ PUB socket on
127.0.0.1 sending the Quest app's text at 90 Hz) and the teleop client (``yor teleop quest``'s
loop: :class:`~yor_client.teleop.sources.QuestSubscriber`, the Quest mapping and a
:class:`~yor_client.teleop.session.TeleopSession` as the ``quest`` source, stepping on each
frame's arrival) in threads of their own, talking over 127.0.0.1. The left arm's bus ``send`` is
tapped (the time after the write returned, the frame's id and bytes).

The lift homed and raised to 1.00 m (at its bottom end the teleop home pose is in the simulated
table), the left arm homed, its clutch engaged at rest; then per event: the arm at rest (its MIT
frames steady), a random wait, the controller moved 1 cm (alternately forward and back) and
published at once (``t_event``, just before the publish); the first MIT frame of any joint
whose position reference, velocity reference or feed-forward torque differs from the steady
frames is the response (``t_frame``; the torque carries the reference's acceleration, M(q) qdd,
from the tick the new plan starts).

- ``event_to_mit_frame``: t_event -> t_frame (p50, p99, max): the ZeroMQ hop to the teleop
  client, its step (the retargeting), the ``arm_pose`` request over the network interface, the
  IK and the plan in the supervisor, and the wait for the arms' next 200 Hz tick;
- ``reference_zmq_echo``: a DEALER -> ROUTER echo of an ``arm_pose`` request's bytes on
  127.0.0.1, in the same run (the floor of one round trip).

YOR's own software latency on a Pi 5 is reported at ~67 ms typical, 117 ms worst. A benchmark:
nothing asserted; the machine's load average is reported.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

from bench_latency import stats_ms, yor_sim, zmq_echo  # noqa: E402
from yor_client import messages as m  # noqa: E402
from yor_client.client import RobotClient  # noqa: E402
from yor_client.errors import ClientError  # noqa: E402
from yor_client.teleop.mapping import QuestMapper, TeleopLimits, quat_down  # noqa: E402
from yor_client.teleop.session import TeleopSession, run  # noqa: E402
from yor_client.teleop.sources import QuestSubscriber  # noqa: E402

from hil_sim.teleop_demo import (  # noqa: E402
    MitWatch,
    ScriptedHeadset,
    mit_response,
    operator_hand,
)
from yor_host.config import load_config  # noqa: E402
from yor_host.config.loader import with_overrides  # noqa: E402
from yor_host.hal.piper_frames import ID_MIT_CTRL  # noqa: E402
from yor_host.runtime.endpoints import read_sim_endpoints  # noqa: E402
from yor_host.runtime.robot import RobotRuntime  # noqa: E402

STEP_M = 0.01
LIFT_HEIGHT_M = 1.00  # the shoulder height of the simulator's grasps (hil_sim.grip_demo)


class MitTap(MitWatch):
    """The left arm's MIT frames as written (the time after the write returned): the bus's
    ``send`` of the runtime, wrapped."""

    def __init__(self, rt: RobotRuntime) -> None:
        super().__init__()
        bus = rt._buses["left"]
        send = bus.send
        ids = {arb: i for i, arb in enumerate(ID_MIT_CTRL)}

        def tapped(msg: Any, timeout: float | None = None) -> Any:
            r = send(msg, timeout)
            j = ids.get(msg.arbitration_id)
            if j is not None:
                self.feed(time.monotonic(), j, mit_response(bytes(msg.data)))
            return r

        bus.send = tapped  # type: ignore[method-assign]


def raise_lift(op: RobotClient) -> None:
    """The lift homed and at ``LIFT_HEIGHT_M``: the teleop home pose is 10 cm below the lift's
    top, which at the lift's bottom end is in the simulated table (the arm stalls on it)."""
    st = op.latest
    if st is None or st.lift is None or not st.lift.homed:
        op.lift_home()
        op.wait_for(lambda s: s.lift is not None and s.lift.homed and not s.lift.moving, 60.0,
                    "the lift homed")
    op.lift_height(LIFT_HEIGHT_M)
    op.wait_for(lambda s: s.lift is not None and not s.lift.moving
                and abs(s.lift.height_m - LIFT_HEIGHT_M) < 0.002, 30.0, "the lift raised")


def run_bench(n: int, seed: int) -> dict[str, Any]:
    from yor_host.api.runtime_link import api_for

    rng = random.Random(seed)
    out: dict[str, Any] = {}
    with yor_sim("--no-sensors", prefix="yor-bench-teleop-"):
        cfg = with_overrides(load_config(), {"api.request_port": 0, "api.state_port": 0,
                                             "api.estop_port": 0})
        rt = RobotRuntime(cfg, endpoints=read_sim_endpoints(), verify_base=False)
        tap = MitTap(rt)
        server = api_for(rt, cfg)
        server.start()
        rt.start()
        headset = ScriptedHeadset()
        stop = threading.Event()
        try:
            rt.buses_waiting(10.0)
            eps = dict(server.endpoints)
            with RobotClient("127.0.0.1", endpoints=eps, timeout_s=2.0) as op:
                op.wait_for(lambda s: "left" in s.arms, 60.0, "the left arm measured")
                end = time.monotonic() + 90
                home = list(TeleopLimits().home_pos_m["left"])

                def at_home(s: Any) -> bool:
                    err = sum((a - b) ** 2 for a, b in zip(s.arms["left"].ee_pos, home,
                                                           strict=True))
                    return bool(err < 0.003 ** 2)

                op.acquire("cli", ["arm_left", "lift"])
                while True:  # faults latched while the simulator started: reset, again
                    try:
                        op.reset("cli")
                        op.enable(["arm_left", "lift"], source="cli")
                        raise_lift(op)
                        op.arm_pose("left", home, list(quat_down("left")))
                        op.wait_for(at_home, 20.0, "the left arm at its home")
                        break
                    except ClientError as e:
                        st = op.latest
                        arm = None if st is None else st.subsystems.get("arm_left")
                        print(f"homing the left arm: {e} ({arm})", file=sys.stderr)
                        if time.monotonic() > end:
                            raise SystemExit(f"the left arm could not be homed: {e}") from e
                        time.sleep(0.5)
                op.release()
            client = RobotClient("127.0.0.1", endpoints=eps, timeout_s=2.0).connect()
            quest = QuestSubscriber("127.0.0.1", headset.port).start()
            session = TeleopSession(client, "quest", ["arm_left"], lease_timeout_s=0.5)
            session.start()
            loop = threading.Thread(target=run, args=(session, quest.latest, QuestMapper()),
                                    kwargs={"rate_hz": 60.0, "should_stop": stop.is_set,
                                            "wait_newer": quest.wait_newer}, daemon=True)
            loop.start()
            time.sleep(0.5)
            headset.set(left=operator_hand("left", primary=True))  # the clutch, at rest
            time.sleep(0.2)
            headset.set(left=operator_hand("left"))
            lat: list[float] = []
            missed = 0
            for k in range(n):
                steady = tap.wait_steady()
                if steady is None:
                    missed += 1
                    continue
                time.sleep(rng.uniform(0.0, 0.02))
                z = STEP_M if k % 2 == 0 else 0.0
                t_event = headset.set(left=operator_hand("left", (0.0, 0.0, z)))
                t_frame = tap.first_change(t_event, steady, 1.0)
                if t_frame is None:
                    missed += 1
                else:
                    lat.append(t_frame - t_event)
            stop.set()
            loop.join(3.0)
            quest.stop()
            client.close()
            sample = m.encode(m.ArmPose(seq=1, stamp_s=0.0, lease="0" * 16, arm="left",
                                        pos=np.zeros(3), quat=np.array([1.0, 0.0, 0.0, 0.0])))
            echo = zmq_echo(1000, sample)
            out.update({
                "event_to_mit_frame": stats_ms(lat),
                "reference_zmq_echo": stats_ms(echo),
                "missed": missed, "refusals": session.refusals,
                "loadavg_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
            })
        finally:
            stop.set()
            headset.close()
            server.stop()
            rt.stop()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--events", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    out = run_bench(args.events, args.seed)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"load {out['loadavg_1min']} on {out['cpus']} cpus; missed {out['missed']}")
    for k, v in out.items():
        if isinstance(v, dict) and "n" in v:
            print(f"{k:<20} " + "  ".join(f"{a} {b}" for a, b in v.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
