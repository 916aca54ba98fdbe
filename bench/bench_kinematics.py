"""Cost of one base kinematics tick: discretize, IK, desaturate, optimize x4.

    python bench/bench_kinematics.py [--iterations N] [--seed S] [--json]

Each iteration runs `kinematics_tick` on one of 1024 pre-drawn random commands (within the
navigator's 0.35 m/s and 1.0 rad/s, some zero) and random measured module angles, timed alone with
time.perf_counter_ns. Reports the median and p99 per tick, and the same per stage. A benchmark,
not a test: nothing is asserted. The frame encoding of the full control tick (8 setpoints and a
heartbeat) is to be added beside `kinematics_tick`.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import measure

from yor_host.kinematics.swerve import (
    ChassisSpeeds,
    ModuleState,
    SwerveKinematics,
    desaturate,
    discretize,
    optimize,
)

DT_S = 0.02  # 50 Hz base loop (the paper's tracker rate)
MAX_MODULE_SPEED_MPS = 1.5  # the drive's mechanical top speed (paper)

KIN = SwerveKinematics.default()


def kinematics_tick(
    speeds: ChassisSpeeds, measured_angles: Sequence[float]
) -> tuple[ModuleState, ...]:
    """One base tick's kinematics, in the order the base controller applies them."""
    states = KIN.to_module_states(discretize(speeds, DT_S), prev_angles=measured_angles)
    states = desaturate(states, MAX_MODULE_SPEED_MPS)
    return tuple(optimize(s, a) for s, a in zip(states, measured_angles, strict=True))


def draw_inputs(seed: int, n: int = 1024) -> list[tuple[ChassisSpeeds, tuple[float, ...]]]:
    rng = random.Random(seed)
    out = []
    for i in range(n):
        if i % 16 == 0:
            speeds = ChassisSpeeds()  # the zero-speed (keep heading) path
        else:
            speeds = ChassisSpeeds(
                rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35), rng.uniform(-1.0, 1.0)
            )
        angles = tuple(rng.uniform(-math.pi, math.pi) for _ in range(4))
        out.append((speeds, angles))
    return out


def run(iterations: int, seed: int) -> dict[str, dict[str, float]]:
    """Timings [us] of the whole tick ("tick") and of each stage alone."""
    inputs = draw_inputs(seed)
    n = len(inputs)
    discretized = [discretize(s, DT_S) for s, _ in inputs]
    ik = [
        KIN.to_module_states(d, prev_angles=a)
        for d, (_, a) in zip(discretized, inputs, strict=True)
    ]

    def tick(i: int) -> object:
        s, a = inputs[i % n]
        return kinematics_tick(s, a)

    def stage_discretize(i: int) -> object:
        return discretize(inputs[i % n][0], DT_S)

    def stage_ik(i: int) -> object:
        return KIN.to_module_states(discretized[i % n], prev_angles=inputs[i % n][1])

    def stage_desaturate(i: int) -> object:
        return desaturate(ik[i % n], MAX_MODULE_SPEED_MPS)

    def stage_optimize4(i: int) -> object:
        a = inputs[i % n][1]
        return [optimize(s, c) for s, c in zip(ik[i % n], a, strict=True)]

    return {
        "tick": measure(tick, iterations),
        "discretize": measure(stage_discretize, iterations),
        "inverse_kinematics": measure(stage_ik, iterations),
        "desaturate": measure(stage_desaturate, iterations),
        "optimize_x4": measure(stage_optimize4, iterations),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--iterations", type=int, default=20_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = ap.parse_args(argv)
    timings = run(args.iterations, args.seed)
    python = sys.version.split()[0]
    if args.json:
        print(
            json.dumps({"iterations": args.iterations, "dt_s": DT_S, "python": python, **timings})
        )
        return 0
    print(f"base kinematics tick, {args.iterations} iterations, Python {python}:")
    for name, m in timings.items():
        print(
            f"  {name:<20} median {m['median_us']:6.2f} us   p99 {m['p99_us']:6.2f} us"
            f"   max {m['max_us']:7.2f} us"
        )
    print("  (tick = discretize + inverse kinematics + desaturate + optimize x4)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
