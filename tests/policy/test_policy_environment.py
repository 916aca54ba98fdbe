"""The observation's environment state: its wire form and limits (yor_client.policy), and the
robot side's PolicyRunner (yor_host.record.policy_runner) sending it, in-process, against the
live lift robot of tests/policy (the real lift firmware core and plant in lock-step, the real
supervisor and ApiServer on 127.0.0.1) and a PolicyServer in this process."""

from __future__ import annotations

import itertools
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from yor_client import policy as p
from yor_client.client import RobotClient
from yor_client.errors import MessageError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from policy_rig import LiftRobot, keep_outputs, lift_log, requested_heights

from yor_host.config import load_config
from yor_host.record.action import LIFT
from yor_host.record.policy_runner import PolicyRunner

NAMES = ["box.x_m", "box.y_m", "box.yaw_rad", "bin.x_m", "bin.y_m"]


def _obs(context: int = 3, **kw: Any) -> p.Observation:
    return p.Observation(seq=1, stamp_s=1.0, task="t", state=np.zeros((context, 19)),
                         state_stamps_s=np.arange(context, dtype=float), **kw)


def test_the_environment_round_trips_and_its_absence_is_the_old_message() -> None:
    env = np.array([1.5, -0.2, 0.3, 0.1, 1.6])
    back = p.decode_observation(p.encode(_obs(environment=env, environment_names=NAMES)))
    np.testing.assert_array_equal(back.environment, env)
    assert back.environment_names == NAMES
    rows = np.arange(15, dtype=float).reshape(3, 5)
    np.testing.assert_array_equal(p.decode_observation(p.encode(_obs(environment=rows)))
                                  .environment, rows)
    plain = p.encode(_obs())
    assert b"environment" not in plain[0] and len(plain) == 3  # not sent when there is none
    assert p.decode_observation(plain).environment is None


@pytest.mark.parametrize(("kw", "field", "limit"), [
    ({"environment": np.array([1.0, np.nan])}, "environment[1]", "must be finite"),
    ({"environment": np.array([np.inf])}, "environment[0]", "must be finite"),
    ({"environment": np.zeros((2, 5))}, "environment", "shape (E,) or one row per state (3, E)"),
    ({"environment": np.zeros((3, 2, 2))}, "environment", "shape (E,) or one row per state"),
    ({"environment": np.zeros(0)}, "environment", "0 values per state, expected 1..32"),
    ({"environment": np.zeros(33)}, "environment", "33 values per state, expected 1..32"),
    ({"environment": np.zeros(5), "environment_names": NAMES[:4]}, "environment_names",
     "one name per environment value (5), got 4"),
    ({"environment_names": NAMES}, "environment_names", "one name per environment value (0)"),
])
def test_a_malformed_environment_is_refused_naming_the_field(kw: dict[str, Any], field: str,
                                                             limit: str) -> None:
    with pytest.raises(MessageError) as e:
        p.decode_observation(p.encode(_obs(**kw)))
    assert e.value.field == field and limit in e.value.limit, e.value


def test_the_environment_is_held_to_the_observation_limits() -> None:
    with pytest.raises(MessageError, match="above the topic's limit"):
        p.decode_observation(p.encode(_obs(context=16, environment=np.zeros((16, 33)))))
    ok = p.decode_observation(p.encode(_obs(context=16, environment=np.zeros((16, 32)))))
    assert ok.environment is not None and ok.environment.shape == (16, 32)


def test_a_policy_refusing_an_observation_names_its_field_to_the_robot() -> None:
    def policy(obs: p.Observation) -> np.ndarray:
        raise MessageError("environment", "the model needs 5 values, got none")

    with p.PolicyServer(policy, "tcp://127.0.0.1:0").start() as server:
        pc = p.PolicyClient(server.url)
        try:
            pc.send(_obs())
            ans = pc.poll(10.0)
        finally:
            pc.close()
    assert isinstance(ans, p.PolicyError) and ans.seq == 1
    assert (ans.field, ans.limit) == ("environment", "the model needs 5 values, got none")


def test_the_policy_runner_sends_the_environment_and_runs_in_process(robot: LiftRobot) -> None:
    kept = keep_outputs(robot)
    seen: list[p.Observation] = []
    box = {"x": 1.0}
    lock = threading.Lock()

    def environment() -> np.ndarray:
        with lock:
            box["x"] += 0.01  # the ground truth moves: each observation has its own
            return np.array([box["x"], 0.2, 0.1, -0.5, 1.5])

    def policy(obs: p.Observation) -> np.ndarray:
        seen.append(obs)
        a = np.zeros((10, 19))
        a[:, 17] = 1.0
        assert obs.environment is not None
        a[:, LIFT] = 0.64 + 0.01 * (obs.environment[0] - 1.0)  # the lift follows the box
        return a

    events: list[tuple[dict[str, Any], str]] = []
    stop = threading.Event()
    with p.PolicyServer(policy, "tcp://127.0.0.1:0").start() as server:
        pc = p.PolicyClient(server.url)
        try:
            with RobotClient(**robot.client_kwargs(), timeout_s=2.0) as client:
                runner = PolicyRunner(
                    client, pc, task="lift it", allow_missing=True, server_timeout_s=5.0,
                    grip_current_ma=load_config().arms.grip_current_ma,
                    environment=environment, environment_names=NAMES,
                    on_event=lambda obj, text: events.append((obj, text)))
                # stop(): the caller's condition ends the run (no duration)
                threading.Timer(1.5, stop.set).start()
                summary = runner.run(None, stop=stop.is_set)
                assert client.lease  # the lease stays the caller's until it lets go
        finally:
            pc.close()
    assert summary["ok"] and summary["parts"] == ["lift"] and summary["chunks"] >= 2, summary
    # (a loaded machine's stalls may expire the lease or hold: not the subject here)
    assert [e for e, _ in events if e["event"] == "chunk_refused"] == [], events
    assert 20 <= summary["steps"] <= 60 + summary["late_steps"], summary
    assert len(seen) >= 2
    xs = [o.environment[0] for o in seen if o.environment is not None]
    assert len(xs) == len(seen) and all(b > a for a, b in itertools.pairwise(xs)), xs
    assert all(o.environment_names == NAMES and o.task == "lift it" for o in seen)
    assert all(o.environment is not None and o.environment.shape == (5,) for o in seen)
    got = requested_heights(lift_log(kept))
    wanted = {round(0.64 + 0.01 * (x - 1.0), 9) for x in xs}
    assert got and {round(h, 9) for h in got} <= wanted, (got, wanted)
