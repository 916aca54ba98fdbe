"""The e-stop latch survives a restart of the runtime: a run that ended latched starts latched
(with its reason) until an operator resets it; the file fails closed when damaged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from yor_host.commands import Source
from yor_host.config import load_config
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.estop_store import EStopStore, default_estop_file
from yor_host.runtime.robot import RobotRuntime
from yor_host.safety.supervisor import SupervisorError


def _runtime(path: Path) -> RobotRuntime:
    # No devices: the latch is the supervisor's, whatever is wired.
    return RobotRuntime(load_config(), subsystems=(), endpoints=Endpoints(None, None, {}, None),
                        estop_file=path)


def test_a_run_that_ended_latched_starts_latched_until_an_operator_resets(tmp_path: Path) -> None:
    path = tmp_path / "estop_latch.json"
    first = _runtime(path)
    assert not first.supervisor.estop.latched  # no file yet: a first start
    first.request_estop("operator button")
    assert json.loads(path.read_text())["latched"] is True
    del first  # the process dies with the latch set (nothing else is written)

    second = _runtime(path)
    assert second.supervisor.estop.latched
    assert "latched when the last run ended" in second.supervisor.estop.reason
    assert "operator button" in second.supervisor.estop.reason
    with pytest.raises(SupervisorError, match="only an operator"):
        second.reset(Source.POLICY)
    assert json.loads(path.read_text())["latched"] is True
    second.reset(Source.TELEOP)
    assert not second.supervisor.estop.latched
    assert json.loads(path.read_text())["latched"] is False

    third = _runtime(path)
    assert not third.supervisor.estop.latched


@pytest.mark.parametrize("text", ["", "{", "[]", '{"latched": "no"}', '{"reason": "x"}'])
def test_a_damaged_latch_file_fails_closed(tmp_path: Path, text: str) -> None:
    path = tmp_path / "estop_latch.json"
    path.write_text(text)
    why = EStopStore(path).load()
    assert why is not None and "damaged" in why and str(path) in why
    rt = _runtime(path)
    assert rt.supervisor.estop.latched


def test_a_latch_file_that_cannot_be_written_is_counted_and_the_latch_holds(
        tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    store = EStopStore(blocker / "estop_latch.json")  # its directory is a file
    store.save(True, "x")
    assert store.write_errors == 1 and "cannot write" in store.last_error
    rt = _runtime(blocker / "estop_latch.json")
    rt.request_estop("still latched in memory")
    assert rt.supervisor.estop.latched


def test_the_default_file_is_in_the_state_directory(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("YOR_STATE_DIR", str(tmp_path))
    assert default_estop_file() == tmp_path / "estop_latch.json"
    monkeypatch.delenv("YOR_STATE_DIR")
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    assert default_estop_file() == tmp_path / "xdg" / "yor" / "estop_latch.json"


def test_freezing_the_startup_objects_leaves_little_for_a_full_collection() -> None:
    # yor supervise freezes what start-up made (a full collection of ~100k objects took 57-91 ms
    # there, longer than the arms' 50 ms feedback timeout); what is made later is collected.
    import gc

    from yor_host.runtime.robot import freeze_startup_objects

    before = len(gc.get_objects())
    try:
        freeze_startup_objects()
        assert gc.get_freeze_count() >= before // 2
        assert len(gc.get_objects()) < before // 2
        cyc: list[object] = []
        cyc.append(cyc)  # cyclic garbage made afterwards is still collected
        del cyc
        assert gc.collect() >= 1
    finally:
        gc.unfreeze()
