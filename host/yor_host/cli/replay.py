"""``yor replay DIR EPISODE``: a recorded episode's 19-D actions, replayed through the runtime.

``yor replay DIR EPISODE [--robot HOST] [--rate HZ] [--approach-timeout S] [--json]`` reads
the episode's ``action`` and ``observation.state`` columns from the LeRobot v3.0 dataset at DIR
(:func:`yor_host.record.dataset.read_dataset`), connects to the running runtime (``yor
supervise`` on the robot or ``--sim``) as a client of its network interface, takes a lease as
``--source`` (``cli`` by default: an operator/teleop source of ``[api] teleop_sources``; a
replay is the operator's) for every part of the robot a 19-D action commands (arms, grippers,
``nav`` for the base's position controller, the lift) and:

1. **approach**: commands the recorded first state (as an action) until the robot is within
   ``APPROACH_MM`` of it (EE 2 mm, base 10 mm, lift 1 mm; ``--approach-timeout`` s, 60 by
   default, else an error);
2. **replay**: at the dataset's fps (``--rate`` overrides it) sends action i at step i through
   :class:`yor_host.record.execute.Executor`; the episode's world frame is the odometry pose
   when the replay starts (the recording's frame was its own first pose);
3. **compares**, at every step, the measured state (the newest of the state stream) with the
   recorded state of that frame: ``max_ee_deviation_mm`` per arm (EE position, top-of-lift
   frame), ``max_base_deviation_mm`` (base position in the episode frame),
   ``max_lift_deviation_mm``; a part the robot does not have is ``null``.

Tolerances (docs/recording.md): EE 20 mm, base 50 mm, lift 10 mm (``within_tolerance``); the
measured state lags the recorded one by the controllers' response, which the comparison
includes.

Output: one line (``--json``: ``ok``, ``episode``, ``frames``, ``fps``, ``parts``,
``max_ee_deviation_mm`` {left, right}, ``max_base_deviation_mm``, ``max_lift_deviation_mm``,
``tolerance_mm``, ``within_tolerance``, ``refusals``, ``late_steps``). A refusal of a command is
counted and the replay goes on; ``refusals_first`` shows the first.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any, Final

from yor_host.cli.common import EXIT_FAIL, EXIT_OK, CliError, Subparsers, emit, load_robot
from yor_host.cli.remote import _client, _connection, _remote

#: The stated tolerances of a replay (mm): EE position, base position, lift height.
TOLERANCE_MM: Final[dict[str, float]] = {"ee": 20.0, "base": 50.0, "lift": 10.0}
#: The approach ends when the robot is within this of the first recorded state (mm).
APPROACH_MM: Final[dict[str, float]] = {"ee": 2.0, "base": 10.0, "lift": 1.0}


def deviations_mm(measured: Any, recorded: Any, parts: list[str]) -> dict[str, float]:
    """Per part (``arm_left``, ``arm_right``, ``base``, ``lift``) the distance (mm) between two
    19-D states, the EE and base positions only."""
    import numpy as np

    from yor_host.record.action import ARM_SLICE, BASE_X, BASE_Y, LIFT

    out: dict[str, float] = {}
    for side, sl in ARM_SLICE.items():
        if f"arm_{side}" in parts:
            d = measured[sl][:3] - recorded[sl][:3]
            out[f"arm_{side}"] = 1000.0 * float(np.linalg.norm(d))
    if "nav" in parts:
        out["base"] = 1000.0 * math.hypot(measured[BASE_X] - recorded[BASE_X],
                                          measured[BASE_Y] - recorded[BASE_Y])
    if "lift" in parts:
        out["lift"] = 1000.0 * abs(float(measured[LIFT] - recorded[LIFT]))
    return out


def _within(dev: dict[str, float], limits_mm: dict[str, float]) -> bool:
    return all(v <= limits_mm["ee" if k.startswith("arm_") else k] for k, v in dev.items())


@_remote
def cmd_replay(args: argparse.Namespace) -> int:
    import numpy as np

    from yor_host.kinematics.se2 import SE2
    from yor_host.record import RecordError
    from yor_host.record.action import from_state, odom_pose
    from yor_host.record.dataset import read_dataset
    from yor_host.record.execute import Executor, present_parts

    if args.rate is not None and not 0.0 < args.rate <= 200.0:
        raise CliError(f"--rate {args.rate}: must be in (0, 200] Hz")
    if not 0.0 < args.approach_timeout <= 600.0:
        raise CliError(f"--approach-timeout {args.approach_timeout}: must be in (0, 600] s")
    try:
        ds = read_dataset(args.dir)
    except (OSError, ValueError, KeyError) as e:
        raise CliError(f"{args.dir}: not a readable LeRobot v3.0 dataset ({e})") from e
    n_ep = len(ds.episodes)
    if not 0 <= args.episode < n_ep:
        raise CliError(f"EPISODE {args.episode}: the dataset has episodes 0..{n_ep - 1}"
                       if n_ep else f"EPISODE {args.episode}: the dataset has no episode")
    actions = np.asarray(ds.column("action", args.episode), dtype=np.float64)
    states = np.asarray(ds.column("observation.state", args.episode), dtype=np.float64)
    fps = float(ds.info["fps"])
    rate = args.rate or fps
    period = 1.0 / rate
    cfg = load_robot(args)
    worst: dict[str, float] = {}
    refusals: list[dict[str, str]] = []
    late = 0
    with _client(args) as client:
        s = client.state(timeout_s=max(args.timeout, 2.0))
        parts = present_parts(s)
        if not parts:
            raise CliError("the robot has no part a 19-D action commands")
        world = odom_pose(s) or SE2()
        client.acquire(args.source, parts)
        ex = Executor(client, world, grip_current_ma=cfg.arms.grip_current_ma,
                      gripper_travel_rad=cfg.arms.gripper_travel_rad)
        try:
            for a in actions:
                ex.commands(a)  # every action readable before anything moves
        except RecordError as e:
            raise CliError(f"episode {args.episode}: {e}") from e

        def measured() -> Any:
            return from_state(client.state(), world, missing="placeholder")[0]

        # 1. approach the first recorded state
        start = states[0].copy()
        deadline = time.monotonic() + args.approach_timeout
        while True:
            res = ex.execute(start)
            refusals += [r.as_dict() for r in res.refusals]
            if res.refusals:
                raise CliError(f"approach to the first state refused: "
                               f"{res.refusals[0].message}")
            if _within(deviations_mm(measured(), start, parts), APPROACH_MM):
                break
            if time.monotonic() > deadline:
                dev = deviations_mm(measured(), start, parts)
                raise CliError(f"approach: not within {_fmt(APPROACH_MM)} of the first state "
                               f"after {args.approach_timeout:g} s (--approach-timeout): "
                               f"{_fmt(dev)}")
            time.sleep(period)
        # 2./3. replay at the rate, comparing each step's measured state with the recording
        t0 = time.monotonic()
        k = 0
        while k < len(actions):
            dev = deviations_mm(measured(), states[k], parts)
            for name, v in dev.items():
                worst[name] = max(worst.get(name, 0.0), v)
            res = ex.execute(actions[k])
            refusals += [r.as_dict() for r in res.refusals]
            k += 1
            left = t0 + k * period - time.monotonic()
            if left < -period:  # behind by more than a period: skip the missed frames
                behind = min(int(-left // period), len(actions) - k)
                late += behind
                k += behind
            else:
                time.sleep(max(0.0, left))
        # the last frame reached (its state is the last action's target)
        time.sleep(period)
        dev = deviations_mm(measured(), states[-1], parts)
        for name, v in dev.items():
            worst[name] = max(worst.get(name, 0.0), v)

    def get(name: str) -> float | None:
        return round(worst[name], 3) if name in worst else None

    ok = _within(worst, TOLERANCE_MM)
    obj = {"ok": True, "episode": args.episode, "frames": len(actions), "fps": fps,
           "rate_hz": rate, "parts": parts,
           "max_ee_deviation_mm": {"left": get("arm_left"), "right": get("arm_right")},
           "max_base_deviation_mm": get("base"), "max_lift_deviation_mm": get("lift"),
           "tolerance_mm": TOLERANCE_MM, "within_tolerance": ok,
           "refusals": len(refusals), "refusals_first": refusals[:1], "late_steps": late}
    text = (f"episode {args.episode}: {len(actions)} frames replayed at {rate:g} Hz; max "
            f"deviation {_fmt(worst)} ({'within' if ok else 'NOT within'} the tolerances "
            f"EE {TOLERANCE_MM['ee']:g}, base {TOLERANCE_MM['base']:g}, lift "
            f"{TOLERANCE_MM['lift']:g} mm); {len(refusals)} commands refused"
            + (f" (first: {refusals[0]['message']})" if refusals else ""))
    emit(args, obj, text)
    return EXIT_OK if ok and not refusals else EXIT_FAIL


def _fmt(dev: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.1f} mm" for k, v in dev.items()) or "nothing compared"


def register(sub: Subparsers) -> None:
    p = sub.add_parser("replay", help="replay a recorded episode's 19-D actions on the robot "
                                      "and report the deviation from the recording")
    _connection(p)
    p.add_argument("--robot", dest="host", help="the robot's address (the same as --host)")
    p.add_argument("dir", type=Path, help="the LeRobot v3.0 dataset's directory")
    p.add_argument("episode", type=int, help="the episode index")
    p.add_argument("--rate", type=float, default=None,
                   help="replay rate, Hz (default: the dataset's fps)")
    p.add_argument("--approach-timeout", type=float, default=60.0,
                   help="seconds allowed to reach the first recorded state (default 60)")
    p.set_defaults(func=cmd_replay)
