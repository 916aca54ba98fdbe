"""``yor swerve configure`` shows what it would change and writes nothing without ``--yes``;
with it, it writes, persists, and the base then verifies. Against the emulated base in real
time behind a socketcand server on 127.0.0.1, through the CLI's own entry point."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator

import can
import pytest

from hil_sim.socketcand import SocketcandServer
from hil_sim.spark import EmulatedBase, EmulatedBaseThread
from hil_sim.swerve_plant import SwervePlant
from yor_host.cli import main
from yor_host.hal.canbus import socketcand_url
from yor_host.hal.swerve_config import Role, load_swerve_config

_names = itertools.count()


@pytest.fixture
def base() -> Iterator[tuple[str, EmulatedBase]]:
    cfg = load_swerve_config()
    name = f"test_swerve_cfg_cli_{next(_names)}"
    backing = can.Bus(interface="virtual", channel=name)
    emu_bus = can.Bus(interface="virtual", channel=name)
    emu = EmulatedBase(emu_bus, SwervePlant(seed=3), cfg)
    server = SocketcandServer(buses={"swerve": backing}).start()
    runner = EmulatedBaseThread(emu).start()
    try:
        yield socketcand_url("127.0.0.1", server.port, "swerve"), emu
    finally:
        runner.stop()
        server.stop()
        backing.shutdown()
        emu_bus.shutdown()


def test_configure_without_yes_lists_the_change_and_writes_nothing(
        base: tuple[str, EmulatedBase], capsys: pytest.CaptureFixture[str]) -> None:
    url, emu = base
    node = emu.controller("FL", Role.DRIVE)
    node.set_parameter("P 0", 0.5)
    assert main(["swerve", "configure", "--bus", url, "--json"]) != 0
    out = json.loads(capsys.readouterr().out)
    assert out["dry_run"] is True and not out["ok"]
    assert [(c["controller"], c["name"], c["actual"], c["expected"]) for c in out["changes"]] == [
        ("FL drive (ID 1)", "P 0", pytest.approx(0.5), pytest.approx(0.04))]
    assert node.parameter("P 0") == pytest.approx(0.5)  # nothing written
    assert node.persisted_parameter("P 0") != pytest.approx(0.04)
    assert main(["swerve", "configure", "--bus", url]) != 0
    assert "run again with --yes" in capsys.readouterr().out
    # With --yes: written, persisted, and the base verifies.
    assert main(["swerve", "configure", "--yes", "--bus", url, "--json"]) == 0, capsys.readouterr()
    capsys.readouterr()
    assert node.parameter("P 0") == pytest.approx(0.04)
    assert node.persisted_parameter("P 0") == pytest.approx(0.04)
    assert main(["swerve", "configure", "--bus", url]) == 0
    assert "nothing to change" in capsys.readouterr().out
