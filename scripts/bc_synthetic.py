#!/usr/bin/env python3
"""The behaviour-cloning options on the synthetic pick-and-place in closed loop: the figures of
docs/recording.md, "Training".

    python scripts/bc_synthetic.py --seeds 0,1,2 [--options '{"context": 1, "noise": 0.3}']

Writes 100 expert episodes of ``tests/policy/bc_expert.py`` (dataset seed 7) to a temporary
directory, trains ``yor_client.train`` with the given options per seed (300 epochs at most,
early stopping as the defaults), rolls each model out on 30 layouts it never saw (rng 99) and
prints one JSON line per seed: the trials that succeeded of 30, the epochs, the wall time, the
held-out errors and the drop errors (mm; null: never gripped at its place or never let go).
About 20-80 s per seed on one core.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "policy"))

import bc_expert as expert  # noqa: E402
from yor_client.train import TrainOptions, train  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2", help="training seeds, comma-separated")
    ap.add_argument("--options", default="{}", help="TrainOptions fields as a JSON object")
    ap.add_argument("--trials", type=int, default=30, help="layouts rolled out (default 30)")
    args = ap.parse_args()
    kw = json.loads(args.options)
    tmp = Path(tempfile.mkdtemp(prefix="yor-bc-"))
    try:
        root = tmp / "demos"
        expert.write_dataset(root, 100, seed=7)
        for seed in (int(s) for s in args.seeds.split(",")):
            t0 = time.perf_counter()
            policy, res = train(root, TrainOptions(**{"epochs": 300, **kw, "seed": seed}))
            rng = np.random.default_rng(99)
            errs = [expert.drop_error_m(expert.rollout(policy, env), env)
                    for env in (expert.random_environment(rng) for _ in range(args.trials))]
            ok = sum(e is not None and e < 0.10 for e in errs)
            print(json.dumps({"seed": seed, "options": kw, "succeeded": ok,
                              "trials": args.trials, "epochs": res.epochs,
                              "seconds": round(time.perf_counter() - t0, 1),
                              "val_errors": res.val_errors,
                              "drop_errors_mm": [None if e is None else round(1000 * e)
                                                 for e in errs]}), flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
