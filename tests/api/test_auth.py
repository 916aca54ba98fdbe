"""CURVE on a non-loopback bind: authorized keys work; anyone else cannot make a request and moves
nothing (frames counted on the lift's wire); no CURVE off loopback is refused at start."""

from __future__ import annotations

import dataclasses
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest
from api_rig import LiftRobot
from yor_client.client import RobotClient
from yor_client.errors import ClientTimeout, RefusedError

from yor_host.api import keys
from yor_host.config import load_config, with_overrides
from yor_host.core.errors import ConfigError


@pytest.fixture(scope="module")
def keyring(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("keys")
    server_dir, ws = base / "robot", base / "workstation"
    server_pub, server_secret = keys.make_server(server_dir)
    good_pub, good_secret = keys.make_client(ws, "cli")  # the operator's key
    policy_pub, policy_secret = keys.make_client(ws, "policy")
    _, bad_secret = keys.make_client(ws, "mallory")  # made, never authorized
    keys.authorize(server_dir, good_pub)
    keys.authorize(server_dir, policy_pub)
    return {"dir": server_dir, "server": server_pub, "good": good_secret, "bad": bad_secret,
            "policy": policy_secret, "server_secret": server_secret}


@pytest.fixture(scope="module")
def robot(keyring: dict[str, Path]) -> Iterator[LiftRobot]:
    r = LiftRobot(bind="127.0.0.2", curve=True, keys=keyring["dir"]).start(home=True)
    try:
        yield r
    finally:
        r.stop()


def test_secrets_are_private_and_authorize_takes_only_public_keys(
        keyring: dict[str, Path]) -> None:
    for name in ("server_secret", "good", "bad", "policy"):
        assert stat.S_IMODE(keyring[name].stat().st_mode) == 0o600
    with pytest.raises(ConfigError, match="secret"):
        keys.authorize(keyring["dir"], keyring["bad"])
    assert sorted(p.name for p in (keyring["dir"] / "authorized").iterdir()) == [
        "cli.key", "policy.key"]


def test_an_authorized_client_works(robot: LiftRobot, keyring: dict[str, Path]) -> None:
    assert robot.server.endpoints["request"].startswith("tcp://127.0.0.2:")
    with RobotClient(**robot.client_kwargs(), server_key=keyring["server"],
                     client_key=keyring["good"]) as c:
        assert c.state(timeout_s=2.0).subsystems["lift"].state == "disabled"
        c.acquire("cli", ["lift"])
        c.enable(["lift"])
        before = robot.motion_frame_count
        assert c.lift_velocity(0.01).ok
        c.wait_for(lambda s: s.lift is not None and s.lift.moving, 2.0, "moving")
        assert robot.motion_frame_count > before


@pytest.mark.parametrize("who", ["unauthorized key", "no key"])
def test_anyone_else_cannot_request_and_moves_nothing(robot: LiftRobot,
                                                      keyring: dict[str, Path], who: str) -> None:
    with RobotClient(**robot.client_kwargs(), server_key=keyring["server"],
                     client_key=keyring["good"]) as owner:  # leave the lift stopped, enabled
        owner.reset("cli")
        owner.enable(["lift"])
    robot.server.leases.clear()
    creds = ({"server_key": keyring["server"], "client_key": keyring["bad"]}
             if who == "unauthorized key" else {})
    frames = robot.motion_frame_count
    requests = robot.server.stats["requests"]
    c = RobotClient(**robot.client_kwargs(), **creds, timeout_s=0.3).connect()
    try:
        with pytest.raises(ClientTimeout, match="LeaseAcquire"):
            c.acquire("cli", ["lift"])
        with pytest.raises(ClientTimeout):
            c.estop("an intruder")
        with pytest.raises(ClientTimeout):
            c.state(timeout_s=0.3)
    finally:
        c.close()
    assert robot.motion_frame_count == frames == robot.motion_frame_count
    assert robot.server.stats["requests"] == requests  # nothing was even read
    assert not robot.supervisor.estop.latched


def test_a_key_speaks_only_as_its_own_source(robot: LiftRobot,
                                             keyring: dict[str, Path]) -> None:
    with RobotClient(**robot.client_kwargs(), server_key=keyring["server"],
                     client_key=keyring["policy"]) as c:
        with pytest.raises(RefusedError) as e:
            c.reset("cli")  # a policy's key claiming the operator's name
        assert e.value.field == "source" and "policy.key" in e.value.limit
        with pytest.raises(RefusedError) as e:
            c.reset("policy")  # as itself: not an operator
        assert "operator" in e.value.limit
        with pytest.raises(RefusedError):
            c.acquire("teleop", ["lift"])
        c.acquire("policy", ["lift"])  # as itself: a policy lease


def test_a_non_loopback_bind_without_curve_is_refused() -> None:
    r = LiftRobot(bind="127.0.0.2", curve=False)
    with pytest.raises(ConfigError, match=r"requires api\.curve = true") as e:
        r.server.start()
    assert e.value.key == "api.curve"
    assert not r.server.endpoints  # nothing was bound
    with pytest.raises(ConfigError, match=r"requires api\.curve = true"):
        with_overrides(load_config(), {"api.bind": "0.0.0.0"})


def test_curve_without_keys_is_refused_naming_the_command(tmp_path: Path) -> None:
    cfg = load_config()
    r = LiftRobot(cfg, bind="127.0.0.2", curve=True, keys=tmp_path)
    with pytest.raises(FileNotFoundError, match="yor keys server"):
        r.server.start()


def test_api_table_bounds_are_checked() -> None:
    cfg = load_config()
    with pytest.raises(ConfigError) as e:
        with_overrides(cfg, {"api.state_rate_hz": 50.0})
    assert e.value.key == "api.state_rate_hz"
    with pytest.raises(ConfigError, match="never navigation or a policy"):
        with_overrides(cfg, {"api.operator_sources": "policy"})
    assert dataclasses.replace(cfg.api).source_names()["navigator"] == "navigation"
