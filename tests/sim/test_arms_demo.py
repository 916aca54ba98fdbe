"""The arms through the supervisor against the emulated PiPERs in MuJoCo (lock-step)."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from background import background

from hil_sim.arms_demo import TARGET_CONFIGS, ArmsSim, run_arms_demo
from hil_sim.fault_matrix_arms import ArmTrialSim
from yor_host.arm.model import default_model_path
from yor_host.commands import ArmCommand, Source
from yor_host.config import load_config
from yor_host.core.errors import CommandError
from yor_host.safety.supervisor import State, SupervisorError

DEMO = background("arms_demo", run_arms_demo)


@pytest.fixture(scope="module")
def result():  # type: ignore[no-untyped-def]
    return DEMO.result()  # computed on the suite's worker (tests/background.py)


def test_reachable_targets_within_2_mm_and_1_degree(result) -> None:  # type: ignore[no-untyped-def]
    assert len(result.targets) == 6
    for t in result.targets:
        assert t.pos_error_mm <= 2.0 and t.rot_error_deg <= 1.0, t
        assert t.min_limit_margin_rad > 0.0


def test_joint_speed_stays_under_the_limit(result) -> None:  # type: ignore[no-untyped-def]
    assert max(t.peak_joint_speed_radps for t in result.targets) <= (
        result.joint_speed_limit_radps)
    assert not result.limits_exceeded


def test_an_unreachable_target_is_refused_with_the_reason(result) -> None:  # type: ignore[no-untyped-def]
    assert result.unreachable_refused
    assert "not reachable" in result.unreachable_message and "mm" in result.unreachable_message


def test_a_pushed_arm_yields_and_returns(result) -> None:  # type: ignore[no-untyped-def]
    assert result.push_peak_deviation_mm > 5.0  # compliant: it gives way
    assert result.push_return_error_mm <= 2.0  # and comes back


# -- the supported shutdown: park, then disable ------------------------------------------------


def test_parked_and_disabled_arms_move_at_most_5_mm_in_5_s(result) -> None:  # type: ignore[no-untyped-def]
    assert [p.arm for p in result.parks] == ["left", "right"]
    for p in result.parks:
        assert p.seated and p.disabled and p.disable_frames == 1, p
        assert p.watch_s == 5.0 and p.ee_drift_mm <= 5.0, p
        assert p.joint_drift_max_rad < 0.02, p


def test_a_disable_is_refused_until_the_arm_is_parked(result) -> None:  # type: ignore[no-untyped-def]
    msg = result.disable_refused_unparked
    assert "arm_left.disable" in msg and "not seated on its park rest" in msg
    assert result.ok


def _park(sim: Any, side: str, seconds: float) -> None:
    for _ in range(round(seconds / sim.period)):
        sim.tick({side: ArmCommand.park()})


@pytest.fixture
def sim() -> Iterator[Any]:
    logging.getLogger("yor_host.safety").setLevel(logging.ERROR)
    s = ArmsSim()
    s.bring_up()
    yield s
    s.close()
    logging.getLogger("yor_host.safety").setLevel(logging.NOTSET)


def test_disable_refused_off_the_park_pose_naming_joint_and_tolerance(sim: Any) -> None:
    _park(sim, "left", 2.5)
    sub = sim.subs["left"]
    assert sub.park_phase == "seated" and sub.disable_blocker(sim.t) == ""
    sim.arms.push("left", "ee", (0.0, 0.0, 25.0), 1.0)  # lift the gripper off the rest
    for _ in range(round(0.6 / sim.period)):
        sim.tick({"left": ArmCommand.park()})
    with pytest.raises(CommandError, match=r"joint \d .* rad from its park pose .*tolerance "
                                           r"0\.0120 rad"):
        sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.disable_parked(), sim.t)
    assert all(sim.arms["left"].enabled) and not sub.powered_off


def test_a_parked_disabled_arm_gets_no_torque_frames_and_must_be_brought_up(sim: Any) -> None:
    res = sim.park(("left",), watch_s=1.0)[0]
    assert res.ok and not any(sim.arms["left"].enabled)
    mit_before = sim.arms["left"].stats.mit_frames + sim.arms["left"].stats.ignored_commands
    for _ in range(round(0.5 / sim.period)):
        sim.tick()
    assert sim.arms["left"].stats.mit_frames + sim.arms["left"].stats.ignored_commands == (
        mit_before)
    with pytest.raises(SupervisorError, match="not all enabled"):
        sim.sup.enable("arm_left", sim.t)
    with pytest.raises(CommandError, match="already parked and disabled"):
        sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.park(), sim.t)
    sim.drivers["left"].enable(sim.t)  # the bring-up: motors on (holding where they are), MIT
    sim.drivers["left"].set_mode_mit(sim.t)
    for _ in range(40):
        sim.tick()
    sim.sup.enable("arm_left", sim.t)
    assert not sim.subs["left"].powered_off
    q = np.array(TARGET_CONFIGS[0])
    pos, quat = sim.model.ee_pose("left", q, sim.world.lift_travel_m)
    cmd = ArmCommand.task(pos.tolist(), quat.tolist())
    for _ in range(round(3.0 / sim.period)):
        sim.tick({"left": cmd})
    assert np.linalg.norm(sim.ee_true("left")[0] - pos) < 0.002  # it works again


def test_the_rest_carries_the_arm_even_without_joint_friction(sim: Any) -> None:
    """Contact, not the joints' friction, holds the parked arm: zero the model's joint
    frictionloss before the disable."""
    _park(sim, "left", 2.5)
    j = sim.world.joints["left"]
    sim.world.model.dof_frictionloss[j.dof] = 0.0
    res = sim.park(("left",), watch_s=5.0)[0]
    assert res.ok and res.ee_drift_mm <= 5.0, res


def test_a_missing_rest_is_found_before_any_disable(tmp_path: Path) -> None:
    """The world without the rests (the host still believes they are there): the seat carries the
    arm past the park pose, the at-rest check never passes, the disable is refused, the arm holds
    (motors on)."""
    text = default_model_path().read_text()
    for side in ("left", "right"):
        a = text.index(f'<body name="{side}_park_rest">')
        b = text.index("</body>", a) + len("</body>")
        text = text[:a] + text[b:]
    path = tmp_path / "yor_no_rest.xml"
    path.write_text(text)
    s = ArmsSim(world_model_path=str(path))
    try:
        s.bring_up()
        res = s.park(("left",), timeout_s=4.0, watch_s=0.5)[0]
        assert not res.seated and not res.disabled
        assert "from its park pose" in res.disable_error and "tolerance" in res.disable_error
        assert all(s.arms["left"].enabled) and res.disable_frames == 0
    finally:
        s.close()


def test_a_fault_during_the_park_only_holds_never_disables() -> None:
    """Feedback loss mid-approach: the supervisor latches and holds; no 0x471 (or e-stop, or
    zero-torque) frame leaves the host, whatever the operator keeps sending."""
    logging.getLogger("yor_host.safety").setLevel(logging.ERROR)
    sim = ArmTrialSim(load_config())
    try:
        sim.bring_up()
        for _ in range(round(0.3 / sim.period)):
            sim.tick({"left": ArmCommand.park()})
        sim.device_faulty.tx.loss_prob = 1.0  # the left PiPER falls silent
        refusals = 0
        for _ in range(round(1.5 / sim.period)):
            sim.tick({"left": ArmCommand.park()})
            try:
                sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.disable_parked(), sim.t)
            except CommandError:
                refusals += 1
        assert sim.sup.state("arm_left") is State.FAULT
        assert "stale" in sim.sup.latched_reason("arm_left")
        assert refusals > 0 and not sim.subs["left"].powered_off
        assert all(sim.arms["left"].enabled)  # never disabled
        assert sim.taps["left"].violations == []  # no 0x471, no e-stop, no zero torque
        assert sim.taps["left"].mit_frames > 0  # the hold went on
        with pytest.raises(SupervisorError, match=r"arm_left: cannot park or disable: fault"):
            sim.park(("left",))
    finally:
        sim.close()
        logging.getLogger("yor_host.safety").setLevel(logging.NOTSET)


def test_park_refused_while_estopped_and_the_arm_holds(sim: Any) -> None:
    sim.sup.request_estop("test", sim.t)
    with pytest.raises(SupervisorError, match=r"estopped \(.*test"):
        sim.park(("left",))
    q0 = sim.world.q("left")
    for _ in range(round(1.0 / sim.period)):  # the command stream goes on: the arm holds
        sim.tick({"left": ArmCommand.park()})
    assert np.max(np.abs(sim.world.q("left") - q0)) < 0.01
    assert all(sim.arms["left"].enabled) and sim.subs["left"].park_phase == ""


# -- yor arms park, in real time against the emulated arms ---------------------------------------


def test_yor_arms_park_parks_and_disables_both_arms(capsys: pytest.CaptureFixture[str]) -> None:
    import can

    from hil_sim.piper import EmulatedArms, EmulatedArmsThread
    from yor_host import cli

    ch = {s: f"yor-test-arms-park-{s}" for s in ("left", "right")}
    emu = {s: can.Bus(interface="virtual", channel=ch[s]) for s in ch}
    arms = EmulatedArms(emu["left"], emu["right"])
    try:
        with EmulatedArmsThread(arms):
            rc = cli.main(["arms", "park", "--json", "--timeout", "15",
                           "--left-bus", f"virtual:{ch['left']}",
                           "--right-bus", f"virtual:{ch['right']}"])
            out = json.loads(capsys.readouterr().out)
            ee = {s: arms.world.site_pos(f"{s}_ee") for s in ch}
            time.sleep(1.0)
            moved = {s: float(np.linalg.norm(arms.world.site_pos(f"{s}_ee") - ee[s]))
                     for s in ch}
    finally:
        for b in emu.values():
            b.shutdown()
    assert rc == 0 and out["ok"], out
    assert [a["side"] for a in out["arms"]] == ["left", "right"]
    assert all(a["seated"] and a["disabled"] for a in out["arms"])
    assert not any(a.enabled.any() for a in arms.arms.values())
    assert all(m < 0.005 for m in moved.values()), moved


def test_yor_arms_park_without_an_arm_disables_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    import can

    from yor_host import cli

    listen = can.Bus(interface="virtual", channel="yor-test-arms-park-nobody")
    try:
        rc = cli.main(["arms", "park", "--json", "--side", "left",
                       "--left-bus", "virtual:yor-test-arms-park-nobody"])
        out = json.loads(capsys.readouterr().out)
        frames = []
        while (m := listen.recv(timeout=0.0)) is not None:
            frames.append(m.arbitration_id)
    finally:
        listen.shutdown()
    assert rc == 1 and not out["ok"]
    assert "no fresh feedback" in out["arms"][0]["error"]
    assert 0x471 not in frames  # no enable, and above all no disable
