"""Behaviour cloning (yor_client.train) on datasets written with the project's DatasetWriter from
a synthetic pick-and-place expert (bc_expert): the held-out loss falls, the trained model's
chunk reproduces the expert's environment-dependent targets, the model file round-trips and
refuses what does not fit it, an observation that does not match the model is refused naming
the field, and the same through `yor policy train` / `yor policy serve` over loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from yor_client import policy as p
from yor_client.errors import MessageError
from yor_client.train import (
    ENVIRONMENT_KEY,
    FORMAT,
    NOISE_SCALE_M,
    BCPolicy,
    Features,
    TrainError,
    TrainOptions,
    load_demonstrations,
    noisy_batch,
    perturb,
    train,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bc_expert as expert

from yor_host.cli import main
from yor_host.record import dataset as dataset_module
from yor_host.record.action import ACTION_NAMES
from yor_host.record.dataset import DatasetWriter, Episode, yor_features

REPO = Path(__file__).resolve().parents[2]
#: No input noise: it is for the closed loop (docs/recording.md) and costs accuracy on 19
#: training episodes; the tests here are about the fit.
SMALL = TrainOptions(hidden=(128, 128), epochs=100, seed=0, noise=0.0, context=3)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("bc") / "demos"
    expert.write_dataset(root, 24, seed=7)
    return root


@pytest.fixture(scope="module")
def trained(dataset: Path) -> tuple[BCPolicy, Any]:
    return train(dataset, SMALL)


def _fresh(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(5)  # not the dataset's seed: environments it never saw
    return [expert.random_environment(rng) for _ in range(n)]


def test_the_layouts_names_are_the_robots() -> None:
    assert p.STATE_NAMES == ACTION_NAMES
    assert ENVIRONMENT_KEY == dataset_module.ENVIRONMENT_KEY


def test_training_lowers_the_held_out_loss_and_clones_the_environment_dependent_targets(
        trained: tuple[BCPolicy, Any]) -> None:
    policy, res = trained
    assert (res.episodes, res.train_episodes, res.val_episodes) == (24, 19, 5)
    assert res.frames == res.train_frames + res.val_frames > 24 * 150
    assert res.val_loss < 0.05 * res.initial_val_loss, res
    assert res.best_epoch >= 10 and len(res.history) == res.epochs
    assert res.val_errors["ee_mm"] < 10.0 and res.val_errors["base_mm"] < 80.0, res.val_errors
    # The first frame is the same state in every episode (home, at the world's origin): only
    # the environment says where the box is, so where the model sends the base comes from it.
    first, carry = [], []
    for env in _fresh(8):
        states, actions = expert.episode(env)
        targets = expert.targets(env)
        chunk = policy.predict(np.repeat(states[:1], 3, axis=0), env)
        assert chunk.shape == (10, 19)
        np.testing.assert_allclose(np.hypot(chunk[:, 16], chunk[:, 17]), 1.0, atol=1e-12)
        first.append(np.linalg.norm(chunk[:, 14:16] - targets[0][14:16], axis=1).mean())
        # the middle of the drive to the bin, with the box held: the bin's place
        k = np.flatnonzero(np.all(actions == targets[4], axis=1))
        k = int(k[len(k) // 2])
        chunk = policy.predict(states[k - 2:k + 1], env)
        carry.append(np.linalg.norm(chunk[:, 14:16] - targets[4][14:16], axis=1).mean())
        assert np.all(chunk[:, [6, 13]] < 0.4)  # still gripping
    assert np.mean(first) < 0.10 and max(first) < 0.16, first
    assert np.mean(carry) < 0.10 and max(carry) < 0.16, carry


def test_training_is_seeded(dataset: Path) -> None:
    demo = load_demonstrations(dataset)
    opts = TrainOptions(hidden=(16,), epochs=2, seed=3)
    a, ra = train(demo, opts)
    b, rb = train(demo, opts)
    c, _ = train(demo, TrainOptions(hidden=(16,), epochs=2, seed=4))
    assert ra.val_loss == rb.val_loss
    for (wa, ba), (wb, bb) in zip(a.weights, b.weights, strict=True):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    assert not np.array_equal(a.weights[0][0], c.weights[0][0])


def test_the_model_file_round_trips_without_pickle(trained: tuple[BCPolicy, Any],
                                                   tmp_path: Path) -> None:
    policy, res = trained
    path = policy.save(tmp_path / "model.bin")  # written where asked: no ".npz" appended
    assert path == tmp_path / "model.bin" and sorted(os.listdir(tmp_path)) == ["model.bin"]
    with np.load(path, allow_pickle=False) as z:
        assert str(z["format"]) == FORMAT
        assert tuple(z["environment_names"]) == tuple(expert.ENV_NAMES)
        assert int(z["context"]) == 3 and int(z["chunk"]) == 10
    back = BCPolicy.load(path)
    assert back.fingerprint == policy.fingerprint == res.fingerprint
    assert back.summary["val_loss"] == res.val_loss
    env = _fresh(1)[0]
    states = np.repeat(expert.home()[None], 3, axis=0)
    np.testing.assert_array_equal(back.predict(states, env), policy.predict(states, env))


def _rewrite(src: Path, dst: Path, **change: Any) -> Path:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in change.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v
    with dst.open("wb") as f:
        np.savez(f, **arrays)
    return dst


def test_a_model_file_that_does_not_fit_is_refused_naming_the_entry(
        trained: tuple[BCPolicy, Any], tmp_path: Path) -> None:
    good = trained[0].save(tmp_path / "good.npz")
    with np.load(good) as z:
        w1, names = z["w1"], list(z["state_names"])
    swapped = names.copy()
    swapped[0], swapped[1] = swapped[1], swapped[0]
    cases = {
        "w1": {"w1": w1[:-1]},
        "state_names": {"state_names": np.array(swapped)},
        "y_std": {"y_std": None},
        "input_names": {"environment_names": np.array(["box.x_m", "box.y_m"])},
        "format": {"format": np.array("yor-bc-mlp/0")},
        "x_mean": {"x_mean": np.full(trained[0].features.n_in, np.nan)},
    }
    for field, change in cases.items():
        with pytest.raises(TrainError) as e:
            BCPolicy.load(_rewrite(good, tmp_path / f"{field}.npz", **change))
        assert e.value.field == field, (field, e.value)
    # An object array (a pickle inside the npz) is never loaded.
    pickled = _rewrite(good, tmp_path / "pickled.npz", format=np.array([{"a": 1}], dtype=object))
    with pytest.raises(TrainError, match="Object arrays cannot be loaded"):
        BCPolicy.load(pickled)
    with pytest.raises(TrainError, match="not a model file"):
        BCPolicy.load(tmp_path / "absent.npz")


def _obs(**kw: Any) -> p.Observation:
    state = kw.pop("state", np.repeat(expert.home()[None], 3, axis=0))
    return p.Observation(seq=1, stamp_s=0.0, task="t", state=state,
                         state_stamps_s=np.arange(len(state), dtype=float), **kw)


def test_an_observation_that_does_not_match_the_model_is_refused_naming_the_field(
        trained: tuple[BCPolicy, Any]) -> None:
    policy = trained[0]
    env = _fresh(1)[0]
    assert policy(_obs(environment=env, environment_names=expert.ENV_NAMES)).shape == (10, 19)
    # one row per state: the newest is the model's
    rows = np.stack([env * 0.0, env * 0.5, env])
    np.testing.assert_array_equal(policy(_obs(environment=rows)), policy(_obs(environment=env)))
    cases = [
        ("state", _obs(state=np.zeros((2, 19)), environment=env)),
        ("environment", _obs()),
        ("environment", _obs(environment=env[:4])),
        ("environment_names", _obs(environment=env, environment_names=[
            "bin.x_m", "bin.y_m", "box.yaw_rad", "box.x_m", "box.y_m"])),
    ]
    for field, obs in cases:
        with pytest.raises(MessageError) as e:
            policy(obs)
        assert e.value.field == field, (field, e.value)
    with pytest.raises(MessageError, match=r"box\.x_m, box\.y_m, box\.yaw_rad, bin\.x_m, bin\.y_m"):
        policy(_obs())


def test_a_model_trained_without_the_environment_refuses_one(dataset: Path) -> None:
    policy, _ = train(dataset, TrainOptions(hidden=(8,), epochs=1, environment=False))
    # the newest state, each EE orientation as two columns of its matrix: 19 - 6 + 12
    assert policy.context == 1 and policy.environment_names == () and policy.features.n_in == 25
    assert policy(_obs()).shape == (10, 19)
    with pytest.raises(MessageError) as e:
        policy(_obs(environment=np.ones(5)))
    assert e.value.field == "environment"


def test_a_dataset_that_is_not_the_19d_layout_is_refused_naming_the_feature(
        tmp_path: Path) -> None:
    feats = yor_features()
    feats["action"] = dict(feats["action"], names=["x", *ACTION_NAMES[1:]])
    w = DatasetWriter(tmp_path / "d", feats, static=None)
    z = np.zeros((5, 19), np.float32)
    z[:, 17] = 1.0
    w.add_episode(Episode("t", {"observation.state": z, "action": z}))
    w.finalize()
    with pytest.raises(TrainError) as e:
        load_demonstrations(tmp_path / "d")
    assert e.value.field == "action" and "'x'" in e.value.limit
    with pytest.raises(TrainError) as e:
        train(tmp_path / "d")  # (and one episode: no held-out split)
    with pytest.raises(TrainError, match="not a LeRobot dataset"):
        load_demonstrations(tmp_path)


def test_a_single_episode_is_refused(tmp_path: Path) -> None:
    expert.write_dataset(tmp_path / "one", 1, seed=1)
    demo = load_demonstrations(tmp_path / "one")
    assert demo.environment_names == tuple(expert.ENV_NAMES)
    with pytest.raises(TrainError) as e:
        train(demo)
    assert e.value.field == "episodes"


def test_policy_train_and_serve_answer_a_chunk_over_loopback(
        dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "m.npz"
    rc = main(["policy", "train", str(dataset), "--out", str(model), "--epochs", "3",
               "--hidden", "32", "--seed", "1", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out
    res = json.loads(out.out)
    assert res["ok"] and res["episodes"] == 24 and res["epochs"] == 3 and res["out"] == str(model)
    assert res["val_loss"] < res["initial_val_loss"] and res["seconds"] > 0
    assert main(["policy", "train", str(dataset), "--out", str(model), "--epochs", "0"]) == 1
    assert "--epochs 0: must be in 1..100000" in capsys.readouterr().err
    assert main(["policy", "serve", str(tmp_path / "none.npz"), "--for", "1"]) == 1
    assert "none.npz: not a model file" in capsys.readouterr().err
    assert main(["policy", "serve", str(model), "--bind", "http://x"]) == 1
    assert "--bind 'http://x': a tcp://HOST:PORT URL" in capsys.readouterr().err
    local = BCPolicy.load(model)
    # PYTHONFAULTHANDLER: a server that does not stop is made to say where it is (SIGABRT below).
    proc = subprocess.Popen(
        [sys.executable, "-m", "yor_host.cli", "policy", "serve", str(model), "--bind",
         "tcp://127.0.0.1:0", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, cwd=REPO, env=dict(os.environ, PYTHONFAULTHANDLER="1"))
    try:
        assert proc.stdout is not None
        first = json.loads(proc.stdout.readline())
        assert first["event"] == "serving" and first["environment"] == expert.ENV_NAMES
        assert first["url"].startswith("tcp://127.0.0.1:") and first["chunk"] == 10
        pc = p.PolicyClient(first["url"])
        try:
            env = _fresh(1)[0]
            pc.send(_obs(environment=env, environment_names=expert.ENV_NAMES))
            ans = pc.poll(30.0)
            assert isinstance(ans, p.ActionChunk), ans
            assert ans.seq == 1 and ans.actions.shape == (10, 19)
            np.testing.assert_allclose(ans.actions, local.predict(_obs().state, env))
            bad = _obs()
            bad.seq = 2
            pc.send(bad)  # no environment: the model's refusal, the field named
            err = pc.poll(30.0)
            assert isinstance(err, p.PolicyError) and err.field == "environment", err
            assert err.seq == 2 and "bin.y_m" in err.limit
        finally:
            pc.close()
        # SIGTERM, as systemd stops a service (the server's flag, checked every 50 ms). Under a
        # loaded full suite a SIGINT here was twice not acted on within 30 s (not reproduced
        # alone; Ctrl-C's KeyboardInterrupt path is yor_host.cli's).
        proc.send_signal(signal.SIGTERM)
        try:
            rest, stderr = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)  # the faulthandler's traceback of every thread
            _out, where = proc.communicate(timeout=10)
            pytest.fail(f"`yor policy serve` did not stop within 30 s of SIGTERM:\n{where}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    summary = json.loads(rest.splitlines()[-1])
    assert summary["ok"] and summary["served"] == 1 and summary["errors"] == 1


def test_several_datasets_train_as_one_and_a_different_environment_is_refused(
        tmp_path: Path, dataset: Path) -> None:
    from yor_client.train import combine

    expert.write_dataset(tmp_path / "more", 3, seed=11)
    one = load_demonstrations(dataset)
    more = load_demonstrations(tmp_path / "more")
    both = combine([one, more])
    assert len(both.states) == len(one.states) + 3
    assert both.frames == one.frames + more.frames
    assert np.array_equal(both.states[-1], more.states[-1])
    assert both.fingerprint not in (one.fingerprint, more.fingerprint)
    bare = load_demonstrations(tmp_path / "more", environment=False)
    with pytest.raises(TrainError, match="more: environment"):
        combine([one, bare])


def test_the_state_noise_moves_the_whole_context_and_keeps_the_yaw_on_the_circle() -> None:
    rng = np.random.default_rng(0)
    st, _ = expert.episode(_fresh(1)[0])
    ctx = np.stack([st[10:13], st[100:103], st[200:203]])  # (3 contexts, 3 states, 19)
    moved = perturb(ctx, 0.3, rng)
    d = moved - ctx
    assert np.abs(d[..., :14]).max() > 1e-3  # moved
    np.testing.assert_allclose(d[:, 0, :16], d[:, 2, :16], atol=1e-12)  # every state alike:
    np.testing.assert_allclose(d[:, 1, :16], d[:, 2, :16], atol=1e-12)  # the velocity kept
    np.testing.assert_allclose(np.hypot(moved[..., 16], moved[..., 17]), 1.0, atol=1e-12)
    turn = np.arctan2(moved[..., 16], moved[..., 17]) - np.arctan2(ctx[..., 16], ctx[..., 17])
    assert np.ptp(np.remainder(turn + np.pi, 2 * np.pi), axis=1).max() < 1e-9  # one turn each
    # The scale: 0.3 of NOISE_SCALE_M (2 cm for an EE position) over many draws.
    many = perturb(np.repeat(ctx[:1], 4000, axis=0), 0.3, rng) - ctx[:1]
    for i in (0, 14):  # an EE's x, the base's x
        want = 0.3 * NOISE_SCALE_M[i]
        assert abs(float(many[:, -1, i].std()) - want) < 0.05 * want


def test_a_noisy_batch_teaches_the_way_back_to_the_demonstrated_action() -> None:
    """The targets come from the moved states: a displacement target (EE, lift) is the
    demonstrated action minus the *moved* state; an absolute one (grippers, the base in
    ``mixed``) stays the demonstrated action; the environment is not moved."""
    env = _fresh(1)[0]
    st, ac = expert.episode(env)
    feats = Features(1, 10, expert.ENV_NAMES, "mixed")
    k = np.arange(20, 220, 20)
    ctx = st[k][:, None, :]
    fut = ac[np.minimum(len(ac) - 1, k[:, None] + np.arange(10)[None, :])]
    envs = np.repeat(env[None], len(k), axis=0)
    x, y = noisy_batch(feats, ctx, envs, fut, 0.3, np.random.default_rng(1))
    moved = perturb(ctx, 0.3, np.random.default_rng(1))[:, -1]  # the same draw
    np.testing.assert_allclose(x[:, :3], moved[:, :3], atol=1e-12)
    assert np.abs(moved[:, :14] - st[k][:, :14]).max() > 1e-3
    a = feats.actions(moved, y)  # back to actions from the moved state: the demonstrated ones
    np.testing.assert_allclose(a[..., :16], fut[..., :16], atol=1e-9)
    np.testing.assert_allclose(a[..., 18], fut[..., 18], atol=1e-9)
    y3 = y.reshape(len(k), 10, 19)
    np.testing.assert_allclose(y3[..., 0:3], fut[..., 0:3] - moved[:, None, 0:3], atol=1e-12)
    np.testing.assert_allclose(y3[..., 6], fut[..., 6], atol=1e-12)  # a gripper: absolute
    np.testing.assert_allclose(x[:, 25:27], envs[:, 0:2], atol=1e-12)  # box x, y: as given


def test_a_model_uses_the_newest_states_of_a_longer_observation(dataset: Path) -> None:
    policy, _ = train(dataset, TrainOptions(hidden=(8,), epochs=1))  # the default context, 1
    assert policy.context == 1
    env = _fresh(1)[0]
    st, _ = expert.episode(env)
    for n in (1, 2, 3):
        np.testing.assert_array_equal(policy.predict(st[40 - n:40], env),
                                      policy.predict(st[39:40], env))
    for bad in (np.zeros((0, 19)), np.zeros((p.MAX_CONTEXT + 1, 19)), np.zeros((3, 18))):
        with pytest.raises(MessageError) as e:
            policy.predict(bad, env)
        assert e.value.field == "state" and f"1 to {p.MAX_CONTEXT} states" in e.value.limit


def test_an_orientation_near_pi_is_one_input_and_one_target_whichever_sign_it_has() -> None:
    """An EE pointing down has a rotation vector near pi, and the same orientation is written
    v or v - 2 pi v/|v| (the recorder's conversion flips between them): the inputs and the
    displacement targets must not jump with it (they did: a 2 pi jump in the targets, and the
    recycling policy's EE targets went out of reach)."""
    rng = np.random.default_rng(3)
    feats = Features(3, 10, (), "mixed")
    s = expert.home()
    v = np.array([2.185, 2.257, 0.01])  # |v| = 3.14: the recycling grasp's EE orientation
    flipped = v - 2 * np.pi * v / np.linalg.norm(v)
    states = np.repeat(s[None], 2, axis=0)
    states[0, 3:6], states[1, 3:6] = v, flipped
    states[:, 10:13] = -v  # the other arm likewise
    ctx = np.repeat(states[:, None, :], 3, axis=1)
    x = feats.inputs(ctx, None)
    np.testing.assert_allclose(x[0], x[1], atol=1e-9)
    fut = np.repeat(states[:1, None, :], 10, axis=1).repeat(2, axis=0)
    fut[..., 3:6] += rng.normal(0, 0.05, fut[..., 3:6].shape)[:1]
    y = feats.targets(states, fut)
    np.testing.assert_allclose(y[0], y[1], atol=1e-9)
    assert np.abs(y.reshape(2, 10, 19)[..., 3:6]).max() < 0.3  # a small turn, not ~2 pi
    back = feats.actions(states, y)  # and back to the commanded orientation, either way
    from yor_client.poses import rotation_between
    assert np.abs(rotation_between(back[..., 3:6], fut[..., 3:6])).max() < 1e-9


def test_the_chunk_stays_in_the_demonstrated_range_and_the_range_round_trips(
        trained: tuple[BCPolicy, Any], tmp_path: Path) -> None:
    """A regressor's gripper a little past the demonstrated closed command would be refused by
    the supervisor (outside the jaw's travel): the positions, grippers, base position and lift
    of a chunk are clipped to the training actions' range, which the model file keeps."""
    policy = trained[0]
    assert policy.action_range is not None
    lo, hi = policy.action_range
    assert lo[6] == pytest.approx(expert.CLOSED, abs=1e-5)
    assert hi[6] == pytest.approx(expert.OPEN, abs=1e-5)
    # inside the demonstrated range even where the dataset's float32 lies beyond the float64
    assert lo[6] > expert.CLOSED and hi[6] < expert.OPEN
    rng = np.random.default_rng(8)
    for env in _fresh(5):
        st, _ = expert.episode(env)
        for k in rng.integers(0, len(st), 10):
            ctx = st[max(0, k - 2):k + 1]
            ctx = np.concatenate([np.repeat(ctx[:1], 3 - len(ctx), axis=0), ctx])
            a = policy.predict(ctx + rng.normal(0, 0.05, ctx.shape) * (np.arange(19) != 16)
                               * (np.arange(19) != 17), env)
            for i in (0, 1, 2, 6, 13, 14, 15, 18):
                assert lo[i] - 1e-12 <= a[:, i].min() and a[:, i].max() <= hi[i] + 1e-12
    back = BCPolicy.load(policy.save(tmp_path / "m.npz"))
    assert back.action_range is not None
    np.testing.assert_array_equal(back.action_range[0], lo)
    np.testing.assert_array_equal(back.action_range[1], hi)


_rotvecs = st.tuples(*[st.floats(-1.0, 1.0)] * 3, st.floats(0.0, np.pi)).map(
    lambda t: np.array(t[:3]) / max(float(np.linalg.norm(t[:3])), 1e-9) * t[3])


@given(frm=_rotvecs, to=_rotvecs)
def test_the_turn_between_two_orientations_composes_back_to_the_second(frm: np.ndarray,
                                                                      to: np.ndarray) -> None:
    from yor_client.poses import rot6 as _rot6
    from yor_client.poses import rotate_by, rotation_between

    turn = rotation_between(frm, to)
    assert np.linalg.norm(turn) <= np.pi + 1e-9  # the short way round
    np.testing.assert_allclose(_rot6(rotate_by(frm, turn)), _rot6(to), atol=1e-9)
    # the same orientation written with the other sign near pi is no turn at all
    n = float(np.linalg.norm(to))
    if n > 1e-6:
        other = to - 2 * np.pi * to / n
        assert np.linalg.norm(rotation_between(to, other)) < 1e-6
