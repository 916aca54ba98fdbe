"""The trained policy in closed loop on the synthetic pick-and-place (bc_expert): 100 expert
episodes, the default options, 30 layouts the dataset never saw (slow: ~1-2 min of CPU; the
figures of docs/recording.md, "Training")."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from yor_client.train import TrainOptions, train

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bc_expert as expert


@pytest.mark.slow
def test_the_default_policy_clones_the_pick_and_place_in_closed_loop(tmp_path: Path) -> None:
    expert.write_dataset(tmp_path / "demos", 100, seed=7)
    policy, res = train(tmp_path / "demos", TrainOptions(epochs=300, seed=0))
    rng = np.random.default_rng(99)
    errors = [expert.drop_error_m(expert.rollout(policy, env), env)
              for env in (expert.random_environment(rng) for _ in range(30))]
    ok = sum(e is not None and e < 0.10 for e in errors)
    print(f"{ok}/30 succeeded; {res.epochs} epochs, {res.seconds} s; drop errors (mm): "
          f"{[None if e is None else round(1000 * e) for e in errors]}")
    assert ok >= 20, errors  # 27 measured (docs/recording.md); the inputs-noise of before: 25
