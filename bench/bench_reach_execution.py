"""The whole-body reach executed as the runtime executes it, in lock-step, part by part.

    python bench/bench_reach_execution.py [--offset-m Y] [--rate-hz R] [--seconds S] [--json]

The runtime's reach (yor_host.runtime.reach) runs one ``WholeBodyIK`` step at ``REACH_RATE_HZ``
(``--rate-hz``: another rate, a divisor of 200 Hz) and submits its base velocity and each
arm's joint target one step ahead. Here the same IK drives a body whose execution is
modelled, each part either exactly or as the runtime's parts do it, at 200 Hz:

- the base: exactly the commanded body velocity, or through the supervisor's rate limits
  (``yor_host.safety.limits.limit_rate_2d`` / ``limit_rate`` at the configuration's
  ``accel_max_mps2`` / ``yaw_accel_max_radps2``);
- the arms: each step's joint target reached linearly within the step, or planned to rest
  from the current reference by the controller's own ``JointTrajectory`` (Ruckig, the
  configured joint limits) and followed exactly (the runtime before the streamed targets), or
  streamed (``JointTrajectory.stream_to``, what the runtime's reach sends now: each target
  approached so as to arrive when the next is due, within the velocity and acceleration
  limits) and followed exactly.

The left EE is sent to a world target ``--offset-m`` to its left (the hold demo's reach: 0.40 m,
beyond the arm alone); the right EE has no target (the IK keeps it where it was in the world).
Per combination: the right EE's largest excursion, the left EE's final error, when it first
came within 10 mm, and the base's travel. What the simulator adds on top (the swerve's modules
turning, the drives' loops, the MIT law in MuJoCo) is not modelled: ``yor demo hold --reach``
measures the whole. A benchmark of behaviour, not of speed: nothing asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
from yor_client.teleop.mapping import quat_down

from yor_host.arm.ik import ArmIK, IKTarget
from yor_host.arm.model import YorModel
from yor_host.arm.trajectory import JointTrajectory
from yor_host.arm.wholebody import WholeBodyIK, WholeBodyState
from yor_host.config import load_config
from yor_host.config.arms import JointLimits
from yor_host.runtime.reach import REACH_RATE_HZ
from yor_host.safety.limits import limit_rate, limit_rate_2d

TICK_S = 0.005  # the arms' loop: 200 Hz
SIDES = ("left", "right")


def home_state(model: YorModel) -> WholeBodyState:
    """Both EEs 0.30 m ahead, 0.25 m out, 0.10 m below the lift top, pointing down."""
    q = {s: ArmIK(model, s).solve(IKTarget(np.array([0.30, 0.25 if s == "left" else -0.25,
                                                      -0.10]), np.array(quat_down(s))),
                                  np.zeros(6), 300).q for s in SIDES}
    return WholeBodyState(base=(0.0, 0.0, 0.0), lift_travel_m=0.2, q=q)


def run(offset_m: float, seconds: float, base_exact: bool, arms: str,
        rate_hz: float = REACH_RATE_HZ) -> dict[str, object]:
    """``arms``: "exact", "planned to rest" or "streamed" (see the module docstring)."""
    cfg = load_config()
    model = YorModel.load()
    ik = WholeBodyIK(model)
    state = home_state(model)
    limits = JointLimits.piper()
    trajs = {s: JointTrajectory(TICK_S, limits) for s in SIDES}
    for s in SIDES:
        trajs[s].reset(state.q[s])
    p, quat = ik.ee_world(state, "left")
    right0, _ = ik.ee_world(state, "right")
    goal = p + np.array([0.0, offset_m, 0.0])
    base = list(state.base)
    lift = state.lift_travel_m
    q = {s: np.array(state.q[s]) for s in SIDES}
    q_from = {s: q[s].copy() for s in SIDES}
    q_to = {s: q[s].copy() for s in SIDES}
    v_cmd, v_out, lift_rate = (0.0, 0.0, 0.0), [0.0, 0.0, 0.0], 0.0
    a, a_yaw = cfg.base.accel_max_mps2, cfg.base.yaw_accel_max_radps2
    every = max(1, round(1.0 / rate_hz / TICK_S))
    right_max = travel = 0.0
    reached_s: float | None = None
    at = state
    for k in range(round(seconds / TICK_S)):
        if k % every == 0:
            cmd = ik.step(at, {"left": (goal, quat)}, every * TICK_S)
            v_cmd, lift_rate = (cmd.vx_mps, cmd.vy_mps, cmd.omega_radps), cmd.lift_mps
            for s in SIDES:
                q_from[s], q_to[s] = q[s].copy(), cmd.q_target[s]
                if arms == "planned to rest":
                    trajs[s].set_target(cmd.q_target[s])
                elif arms == "streamed":
                    trajs[s].stream_to(cmd.q_target[s], every * TICK_S)
        if base_exact:
            v_out = list(v_cmd)
        else:
            (vx, vy), _ = limit_rate_2d(v_out[0], v_out[1], v_cmd[0], v_cmd[1], a, TICK_S)
            w, _ = limit_rate("yaw_rate", v_out[2], v_cmd[2], a_yaw, TICK_S)
            v_out = [vx, vy, w]
        c, s_ = math.cos(base[2]), math.sin(base[2])
        dx = (c * v_out[0] - s_ * v_out[1]) * TICK_S
        dy = (s_ * v_out[0] + c * v_out[1]) * TICK_S
        base = [base[0] + dx, base[1] + dy, base[2] + v_out[2] * TICK_S]
        travel += math.hypot(dx, dy)
        lift += lift_rate * TICK_S
        for s in SIDES:
            if arms == "exact":
                f = (k % every + 1) / every
                q[s] = q_from[s] + f * (q_to[s] - q_from[s])
            else:
                q[s] = trajs[s].step()[0]
        at = WholeBodyState(base=(base[0], base[1], base[2]), lift_travel_m=lift,
                            q={s: q[s].tolist() for s in SIDES})
        right, _ = ik.ee_world(at, "right")
        right_max = max(right_max, float(np.linalg.norm(right - right0)))
        left, _ = ik.ee_world(at, "left")
        if reached_s is None and np.linalg.norm(left - goal) < 0.01:
            reached_s = round((k + 1) * TICK_S, 3)
    left, _ = ik.ee_world(at, "left")
    return {"base": "exact" if base_exact else "rate-limited",
            "arms": arms,
            "right_ee_max_mm": round(right_max * 1000, 1),
            "left_ee_final_mm": round(float(np.linalg.norm(left - goal)) * 1000, 1),
            "reached_within_10mm_s": reached_s, "base_travel_m": round(travel, 3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offset-m", type=float, default=0.40)
    ap.add_argument("--rate-hz", type=float, default=REACH_RATE_HZ)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if not (math.isfinite(a.rate_hz) and 0.0 < a.rate_hz <= 1.0 / TICK_S):
        ap.error(f"--rate-hz {a.rate_hz} must be within (0, {1.0 / TICK_S:g}]")
    rows = [run(a.offset_m, a.seconds, base_exact, arms, a.rate_hz)
            for base_exact, arms in ((True, "exact"), (False, "exact"), (True, "planned to rest"),
                                     (False, "planned to rest"), (False, "streamed"))]
    if a.json:
        print(json.dumps({"offset_m": a.offset_m, "reach_rate_hz": a.rate_hz,
                          "rows": rows}))
    else:
        for r in rows:
            print(f"base {r['base']:>12}, arms {r['arms']:>15}: right EE up to "
                  f"{r['right_ee_max_mm']} mm, left EE {r['left_ee_final_mm']} mm off at the "
                  f"end (within 10 mm at {r['reached_within_10mm_s']} s), base "
                  f"{r['base_travel_m']} m", file=sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
