"""The Quest mapping as a step function: what each input asks of the robot, and the dead-man
(a stale frame: arms hold, base and lift stop, clutches released)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from yor_client.teleop.mapping import QuestMapper, TeleopLimits, deadzone, quat_down
from yor_client.teleop.quest import QuestFrame, QuestHand

REST = QuestHand(primary=False, secondary=False, menu=False, stick_click=False,
                 index_trigger=0.0, hand_trigger=0.0, stick_x=0.0, stick_y=0.0,
                 position_m=(0.0, 1.0, 0.0), quat_xyzw=(0.0, 0.0, 0.0, 1.0))
EE = {"left": (np.array([0.3, 0.2, -0.05]), np.array(quat_down("left"))),
      "right": (np.array([0.3, -0.2, -0.05]), np.array(quat_down("right")))}


def frame(left: dict[str, object] | None = None,
          right: dict[str, object] | None = None) -> QuestFrame:
    return QuestFrame(left=dataclasses.replace(REST, **(left or {})),
                      right=dataclasses.replace(REST, **(right or {})))


class Driver:
    """Feeds frames 10 ms apart, each fresh on arrival."""

    def __init__(self, limits: TeleopLimits | None = None) -> None:
        self.m = QuestMapper(limits)
        self.t = 0.0

    def __call__(self, f: QuestFrame | None, age_s: float = 0.0, ee: object = EE):  # type: ignore[no-untyped-def]
        self.t += 0.01
        return self.m.step(f, self.t - age_s, self.t, ee)  # type: ignore[arg-type]


def test_no_frame_yet_holds_the_arms_and_stops_base_and_lift() -> None:
    i = Driver()(None)
    assert not i.live and (i.vx_mps, i.vy_mps, i.omega_radps, i.lift_mps) == (0, 0, 0, 0)
    assert {a.mode for a in i.arms.values()} == {"hold"}


def test_the_clutch_toggles_on_presses_and_tracks_the_controllers_motion() -> None:
    d = Driver()
    assert d(frame()).arms["left"].mode == "hold"
    i = d(frame(left={"primary": True}))
    assert "left clutch engaged" in i.events and i.arms["left"].mode == "track"
    assert i.arms["left"].pos == pytest.approx(EE["left"][0])  # no motion yet: where it is
    # Held down: no new press, still engaged; the controller moves 5 cm forward (Unity +z).
    i = d(frame(left={"primary": True, "position_m": (0.0, 1.0, 0.05)}))
    assert i.arms["left"].mode == "track" and i.arms["right"].mode == "hold"
    # At the home orientation: 5 cm forward in the lift-top frame (H^-1 of -z, in the aligned
    # EE frame whose x is forward there).
    want = EE["left"][0] + np.array([0.05, 0.0, 0.0])
    assert i.arms["left"].pos == pytest.approx(want, abs=1e-9)
    assert i.arms["left"].quat == pytest.approx(EE["left"][1], abs=1e-9)
    d(frame(left={"position_m": (0.0, 1.0, 0.05)}))  # released the button: still engaged
    i = d(frame(left={"primary": True, "position_m": (0.0, 1.0, 0.05)}))  # pressed again
    assert "left clutch released" in i.events and i.arms["left"].mode == "hold"


def test_no_measured_ee_pose_refuses_the_clutch() -> None:
    d = Driver()
    d(frame())
    i = d(frame(right={"primary": True}), ee={"left": EE["left"], "right": None})
    assert "right clutch refused: no measured EE pose yet" in i.events
    assert i.arms["right"].mode == "hold"


def test_home_sends_the_home_pose_once_and_disengages() -> None:
    d = Driver()
    d(frame())
    d(frame(right={"primary": True}))
    i = d(frame(right={"secondary": True}))
    assert i.arms["right"].mode == "home" and "right arm home" in i.events
    assert i.arms["right"].pos == (0.30, -0.25, -0.10)
    assert i.arms["right"].quat == pytest.approx(quat_down("right"))
    i = d(frame(right={"secondary": True}))  # still held: not again
    assert i.arms["right"].mode == "hold" and d.m.engaged == ()


def test_a_stale_frame_is_the_dead_man_and_a_button_held_through_it_is_not_a_press() -> None:
    d = Driver()
    d(frame())
    d(frame(left={"primary": True}, right={"stick_y": 1.0}))
    i = d(frame(left={"primary": True}, right={"stick_y": 1.0}), age_s=0.101)
    assert not i.live and i.vx_mps == 0.0 and i.arms["left"].mode == "hold"
    assert "input stale: arms hold, base and lift stop" in i.events and d.m.engaged == ()
    # Fresh again with the button still down: not a new press, the clutch stays released.
    i = d(frame(left={"primary": True}, right={"stick_y": 1.0}))
    assert i.live and i.arms["left"].mode == "hold" and i.vx_mps == pytest.approx(0.25)


def test_the_sticks_drive_the_base_at_the_caps_with_the_deadzone() -> None:
    d = Driver()
    i = d(frame(right={"stick_y": 1.0, "stick_x": -1.0}, left={"stick_x": 1.0}))
    assert (i.vx_mps, i.vy_mps, i.omega_radps) == pytest.approx((0.25, 0.25, -0.6))
    i = d(frame(right={"stick_y": 0.04, "stick_x": 0.05}))
    assert (i.vx_mps, i.vy_mps) == (0.0, 0.0)


def test_both_hand_triggers_toggle_lift_mode_where_they_raise_and_lower() -> None:
    d = Driver()
    i = d(frame(left={"hand_trigger": 1.0}, right={"hand_trigger": 1.0, "stick_y": 1.0}))
    assert i.mode == "lift" and "mode lift" in i.events
    assert i.vx_mps == 0.0 and i.lift_mps == 0.0  # both: up and down cancel
    assert d(frame(left={"hand_trigger": 1.0})).lift_mps == pytest.approx(0.035)
    assert d(frame(right={"hand_trigger": 1.0})).lift_mps == pytest.approx(-0.035)
    i = d(frame(right={"stick_y": 1.0}))
    assert i.vx_mps == 0.0  # the base stays stopped in lift mode
    i = d(frame(left={"hand_trigger": 1.0}, right={"hand_trigger": 1.0}))
    assert i.mode == "base"


def test_left_menu_toggles_recording_and_the_slower_base() -> None:
    d = Driver()
    i = d(frame(left={"menu": True}, right={"stick_y": 1.0}))
    assert i.recording and "recording on" in i.events
    assert i.vx_mps == pytest.approx(0.125)
    i = d(frame(right={"stick_y": 1.0}))
    i = d(frame(left={"menu": True}, right={"stick_y": 1.0}))
    assert not i.recording and i.vx_mps == pytest.approx(0.25)


def test_the_index_trigger_closes_the_gripper_with_hysteresis() -> None:
    d = Driver()
    assert d(frame(left={"index_trigger": 0.6})).grippers_closed["left"] is True
    assert d(frame(left={"index_trigger": 0.45})).grippers_closed["left"] is True
    assert d(frame(left={"index_trigger": 0.39})).grippers_closed["left"] is False
    assert d(frame(left={"index_trigger": 0.45})).grippers_closed["left"] is False


@given(st.floats(-1, 1), st.floats(0, 0.9))
def test_deadzone_is_odd_bounded_and_zero_inside(x: float, dz: float) -> None:
    y = deadzone(x, dz)
    assert -1.0 <= y <= 1.0 and deadzone(-x, dz) == -y
    assert (y == 0.0) == (abs(x) <= dz)


def test_bad_limits_are_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="base_speed_mps"):
        TeleopLimits(base_speed_mps=float("nan"))
    with pytest.raises(ValueError, match="trigger_open"):
        TeleopLimits(trigger_open=0.6, trigger_close=0.5)
    with pytest.raises(ValueError, match="arm_slack_m"):
        TeleopLimits(arm_slack_m=-0.01)
    with pytest.raises(ValueError, match="arm_slack_rad"):
        TeleopLimits(arm_slack_rad=float("inf"))


def test_a_tracked_ee_target_carries_the_limits_slack_and_the_home_pose_none() -> None:
    """Past the arm's reach a dragged target goes to the nearest pose (``arm_pose``'s slack);
    the home pose is sent exact."""
    from yor_client.teleop.mapping import ArmIntent, Intent
    from yor_client.teleop.session import TeleopSession

    class Client:
        def __init__(self) -> None:
            self.sent: list[tuple[str, tuple[object, ...]]] = []

        def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
            return lambda *a, **k: self.sent.append((name, a))

    c = Client()
    lim = TeleopLimits(arm_slack_m=0.015, arm_slack_rad=0.04)
    session = TeleopSession(c, "quest", ["arm_left"], limits=lim)
    pos, quat = (0.3, 0.2, -0.1), (0.0, 1.0, 0.0, 0.0)
    session.apply(Intent(live=True, arms={"left": ArmIntent("track", pos, quat)}))
    session.apply(Intent(live=True, arms={"left": ArmIntent("home", pos, quat)}))
    poses = [a for name, a in c.sent if name == "arm_pose"]
    assert poses == [("left", list(pos), list(quat), 0.015, 0.04), ("left", list(pos), list(quat))]


def test_the_loop_steps_on_a_frames_arrival_not_at_its_next_tick() -> None:
    """``run(..., wait_newer=...)``: the loop waits for a newer frame (at most a period) instead
    of sleeping; each step sees the frame that woke it."""
    from yor_client.teleop.session import run

    class Client:
        latest = None

        def __init__(self) -> None:
            self.sent: list[tuple[str, tuple[object, ...]]] = []

        def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
            return lambda *a, **k: self.sent.append((name, a))

    class Session:
        def __init__(self) -> None:
            self.client = Client()
            self.applied: list[bool] = []
            self.closed = False

        def apply(self, intent: object) -> int:
            self.applied.append(intent.live)
            return 1

        def say(self, _text: str) -> None:
            pass

        def close(self) -> None:
            self.closed = True

    t = [0.0]
    stamps = [0.001, 0.002, 0.003, 0.004]
    waits: list[tuple[float, float]] = []

    def latest() -> tuple[QuestFrame, float]:
        return frame(), stamps[min(len(waits), len(stamps) - 1)]

    def wait_newer(seen: float, timeout: float) -> bool:
        waits.append((seen, timeout))
        t[0] += 0.001  # a frame arrives 1 ms later
        return True

    slept: list[float] = []
    s = Session()
    steps = run(s, latest, QuestMapper(), rate_hz=60.0, max_steps=4,  # type: ignore[arg-type]
                clock=lambda: t[0], sleep=slept.append, wait_newer=wait_newer)
    assert steps == 4 and not slept and s.closed
    assert [w[0] for w in waits] == stamps[:4]
    assert all(0 < w[1] <= 1 / 60 for w in waits)


@pytest.mark.parametrize(("unity_offset", "lift_top_motion"), [
    ((0.0, 0.0, 0.05), (0.05, 0.0, 0.0)),   # away from the operator: forward
    ((-0.05, 0.0, 0.0), (0.0, 0.05, 0.0)),  # to the operator's left: left
    ((0.0, 0.05, 0.0), (0.0, 0.0, 0.05)),   # up: up
], ids=["forward", "left", "up"])
@pytest.mark.parametrize("side", ["left", "right"])
def test_at_home_the_controllers_motion_moves_the_ee_the_same_way(
        side: str, unity_offset: tuple[float, float, float],
        lift_top_motion: tuple[float, float, float]) -> None:
    """The operator's hand and the EE move alike at the home pose, for either arm (YOR's H on
    the EE frame aligned to forward/left/up, mapping.ee_alignment)."""
    d = Driver()
    button = {side: {"primary": True}}
    d(frame())
    d(frame(**button))  # type: ignore[arg-type]
    moved = {side: {"primary": True, "position_m": tuple(
        b + o for b, o in zip((0.0, 1.0, 0.0), unity_offset, strict=True))}}
    i = d(frame(**moved))  # type: ignore[arg-type]
    want = EE[side][0] + np.array(lift_top_motion)
    assert i.arms[side].pos == pytest.approx(want, abs=1e-9)
    assert i.arms[side].quat == pytest.approx(EE[side][1], abs=1e-9)
