"""Cost of pose fusion: odometry predicts at 100 Hz and SLAM poses at 120 Hz arriving 30 ms late.

    python bench/bench_fusion.py [--seconds S] [--seed S] [--json]

A simulated run: the base drives a circle at 0.3 m/s; odometry increments (with 1 % noise)
reach `PoseFusion.predict` every 10 ms; SLAM poses (truth + 1 cm noise) are stamped at 120 Hz
and delivered 30 ms after their stamp, so each lands ~3 odometry increments back (split at
its instant, the rest re-applied). Every call is timed alone with time.perf_counter_ns;
median, p99 and max per call kind are printed, with the fused pose's final error. A benchmark,
not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import summarize

from yor_host.kinematics.se2 import SE2, Twist2d
from yor_host.nav.fusion import FusionParams, PoseFusion

ODOM_HZ = 100.0
SLAM_HZ = 120.0
SLAM_LATENCY_S = 0.030
SPEED_MPS = 0.3
YAW_RATE_RADPS = 0.3


def run(seconds: float, seed: int) -> dict[str, dict[str, float]]:
    rng = random.Random(seed)
    step = SE2.exp(Twist2d(SPEED_MPS / ODOM_HZ, 0.0, YAW_RATE_RADPS / ODOM_HZ))

    def truth_at(t: float) -> SE2:
        tw = Twist2d(SPEED_MPS * t, 0.0, YAW_RATE_RADPS * t)
        return SE2.exp(tw)

    # (delivery time, order, kind, payload stamp)
    events: list[tuple[float, int, str, float]] = []
    for k in range(1, int(seconds * ODOM_HZ) + 1):
        events.append((k / ODOM_HZ, 2 * k, "odom", k / ODOM_HZ))
    for j in range(1, int(seconds * SLAM_HZ) + 1):
        t = j / SLAM_HZ
        events.append((t + SLAM_LATENCY_S, 2 * j + 1, "slam", t))
    heapq.heapify(events)

    fusion = PoseFusion(FusionParams(), SE2(), 0.0)
    clock = time.perf_counter_ns
    predict_ns: list[int] = []
    update_ns: list[int] = []
    results: dict[str, int] = {}
    while events:
        _, _, kind, stamp = heapq.heappop(events)
        if kind == "odom":
            d = SE2(step.x * (1.0 + rng.gauss(0.0, 0.01)), step.y, step.theta)
            t0 = clock()
            fusion.predict(d, stamp)
            predict_ns.append(clock() - t0)
        else:
            tp = truth_at(stamp)
            z = SE2(tp.x + rng.gauss(0.0, 0.01), tp.y + rng.gauss(0.0, 0.01), tp.theta)
            t0 = clock()
            r = fusion.update_slam(z, stamp)
            update_ns.append(clock() - t0)
            results[r] = results.get(r, 0) + 1
    truth = truth_at(fusion.stamp)
    err = math.hypot(fusion.pose.x - truth.x, fusion.pose.y - truth.y)
    return {
        "predict": {**summarize(predict_ns, "us"), "calls": float(len(predict_ns))},
        "update_slam": {**summarize(update_ns, "us"), "calls": float(len(update_ns)),
                        **{f"result_{k}": float(v) for k, v in sorted(results.items())}},
        "final": {"position_error_m": err, "history_len": float(fusion.history_len)},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    result = run(args.seconds, args.seed)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    p, u, f = result["predict"], result["update_slam"], result["final"]
    print(f"predict (100 Hz): median {p['median_us']:.1f} us, p99 {p['p99_us']:.1f} us, "
          f"max {p['max_us']:.1f} us over {p['calls']:.0f} calls")
    print(f"update_slam (120 Hz, 30 ms late): median {u['median_us']:.1f} us, "
          f"p99 {u['p99_us']:.1f} us, max {u['max_us']:.1f} us over {u['calls']:.0f} calls "
          f"({u.get('result_ok', 0):.0f} ok)")
    print(f"final position error {f['position_error_m'] * 1000:.1f} mm, "
          f"history {f['history_len']:.0f} events")
    return 0


if __name__ == "__main__":
    sys.exit(main())
