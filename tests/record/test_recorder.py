"""The 30 Hz recorder on explicit time: frames when due, late frames counted, the episode's world
frame, the action (commanded, or the next measured state), images, and SLAM loss."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from yor_client import messages as m

from yor_host.record import RecordError
from yor_host.record.dataset import DatasetWriter, read_dataset, yor_features
from yor_host.record.recorder import Recorder, SlamWatch, fit_image

SIDES = ("left", "right")


def state(t: float, *, slam_poses: int | None = None, x0: float = 2.0) -> m.RobotState:
    """A robot driving +x at 0.2 m/s from odom (x0, 1, pi/2), its lift rising 10 mm/s."""
    nav = None if slam_poses is None else m.NavStatus(status="idle", slam_poses=slam_poses)
    return m.RobotState(
        stamp_s=t, seq=int(t * 100),
        lift=m.LiftState(height_m=0.5 + 0.01 * t, velocity_mps=0.01, homed=True, moving=True),
        base=m.BaseState(odom=m.Pose2(x0, 1.0 + 0.2 * t, math.pi / 2)),
        arms={s: m.ArmState(q=np.zeros(6), qd=np.zeros(6), tau=np.zeros(6),
                            ee_pos=np.array([0.3 + 0.05 * t, 0.0, 0.2]),
                            ee_quat=np.array([1.0, 0.0, 0.0, 0.0])) for s in SIDES},
        grippers={s: m.GripperState(position_rad=0.1 * t, current_ma=0.0) for s in SIDES},
        nav=nav)


def test_frames_at_30_hz_on_the_given_clock() -> None:
    r = Recorder()
    r.start(100.0, "drive")
    taken = [r.step(100.0 + k * 0.01, state(k * 0.01)) for k in range(101)]  # 100 Hz for 1 s
    assert sum(taken) == 31  # t = 0, 1/30, ..., 1.0
    assert r.late_frames == 0
    ep = r.stop()
    assert ep.length == 31 and ep.task == "drive" and ep.discard_reason == ""
    s = ep.frames["observation.state"]
    # World frame = the first frame's odometry: the base drove 0.2 m/s forward from (0, 0).
    np.testing.assert_allclose(s[:, 14], 0.2 * np.round(np.arange(31) / 30, 2), atol=2e-3)
    np.testing.assert_allclose(s[:, 15], 0.0, atol=1e-6)
    np.testing.assert_allclose(s[:, 16:18], [[0.0, 1.0]] * 31, atol=1e-6)
    assert s[0, 18] == pytest.approx(0.5)
    # Without a commanded action, the action is the next frame's measured state.
    a = ep.frames["action"]
    np.testing.assert_array_equal(a[:-1], s[1:])
    np.testing.assert_array_equal(a[-1], s[-1])


def test_late_steps_count_the_missed_frames() -> None:
    r = Recorder()
    r.start(0.0, "t")
    assert r.step(0.0, state(0.0))
    assert r.step(0.2, state(0.2))  # 6 periods later: frames at 1/30 .. 5/30 missed
    assert r.late_frames == 5
    assert not r.step(0.21, state(0.21))  # next due at 7/30
    assert r.step(7 / 30, state(7 / 30))
    assert r.frames == 3


def test_commanded_action_is_recorded_as_given() -> None:
    r = Recorder()
    r.start(0.0, "t")
    cmd = np.arange(19, dtype=np.float64) / 10
    for k in range(3):
        r.step(k / 30, state(k / 30), action=cmd + k)
    ep = r.stop()
    np.testing.assert_allclose(ep.frames["action"], [cmd + k for k in range(3)], rtol=1e-6)
    r.start(1.0, "t")
    with pytest.raises(RecordError, match=r"action: float64\(18,\), expected finite \(19,\)"):
        r.step(1.0, state(0.0), action=cmd[:18])


def test_images_wait_for_every_camera_and_fit_to_size() -> None:
    r = Recorder(cameras=("head", "wrist_left"), size_px=64)
    r.start(0.0, "t")
    wide = np.zeros((72, 128, 3), np.uint8)
    wide[:, 28:100] = 200  # the centre square
    assert not r.step(0.0, state(0.0), images={"head": wide})  # wrist_left has none yet
    assert r.waiting_images == 1
    assert r.step(1 / 30, state(1 / 30), images={"head": wide, "wrist_left": wide})
    ep = r.stop()
    v = ep.videos["observation.images.head"]
    assert v.shape == (1, 64, 64, 3) and v.dtype == np.uint8
    assert v.min() == 200  # centre-cropped: only the square is left
    assert fit_image(np.ones((64, 64, 3), np.uint8), 64).shape == (64, 64, 3)
    with pytest.raises(RecordError, match=r"image: uint8\(64, 64\), expected uint8"):
        fit_image(np.ones((64, 64), np.uint8), 64)


def test_slam_watch() -> None:
    w = SlamWatch(stale_s=0.5)
    assert w.step(0.0, None, 10) == ""
    assert w.step(0.1, None, 10) == ""  # not known to be arriving yet
    assert w.step(0.2, None, 22) == ""  # arriving
    assert w.step(0.69, None, 22) == ""
    assert w.step(0.71, None, 22) == "no SLAM pose for 0.510 s (limit 0.5 s)"
    assert w.step(0.8, None, 22) == ""  # reported once
    # A counter that never moved is no SLAM, not a loss.
    w2 = SlamWatch()
    assert all(w2.step(t / 10, None, 0) == "" for t in range(30))
    # The explicit flag.
    assert SlamWatch().step(0.0, False, None) == "SLAM reported tracking lost"


def test_slam_loss_marks_the_episode_and_the_export_discards_it(tmp_path: Path) -> None:
    r = Recorder()
    r.start(0.0, "t")
    for k in range(60):  # 2 s at 30 Hz; SLAM poses stop arriving after 0.5 s
        r.step(k / 30, state(k / 30, slam_poses=12 * min(k, 15)))
    assert "no SLAM pose" in r.discard_reason
    ep = r.stop()
    assert ep.length == 60 and ep.discard_reason.startswith("SLAM lost tracking: no SLAM pose")
    w = DatasetWriter(tmp_path / "ds", yor_features())
    res = w.add_episode(ep)
    assert not res.saved and res.reason == ep.discard_reason
    # The same episode with SLAM arriving throughout is kept.
    r.start(10.0, "t")
    for k in range(60):
        r.step(10.0 + k / 30, state(k / 30, slam_poses=4 * k))
    ep2 = r.stop()
    assert ep2.discard_reason == ""
    assert w.add_episode(ep2).saved
    w.finalize()
    ds = read_dataset(tmp_path / "ds")
    assert len(ds.episodes) == 1


def test_start_stop_discard_rules() -> None:
    r = Recorder()
    with pytest.raises(RecordError, match="not recording"):
        r.stop()
    with pytest.raises(RecordError, match="task: empty"):
        r.start(0.0, "  ")
    r.start(0.0, "t")
    with pytest.raises(RecordError, match="already recording"):
        r.start(0.0, "t")
    r.step(0.0, state(0.0))
    r.discard()
    assert not r.recording and r.frames == 0
    assert not r.step(1.0, state(1.0))  # nothing taken while stopped
    bare = m.RobotState(stamp_s=0.0, seq=0)
    r.start(0.0, "t")
    with pytest.raises(RecordError, match="arm_left, gripper_left, arm_right, gripper_right, "
                                          "base, lift absent"):
        r.step(0.0, bare)
    r2 = Recorder(missing="placeholder")
    r2.start(0.0, "t")
    assert r2.step(0.0, bare)
    assert r2.absent == ["arm_left", "gripper_left", "arm_right", "gripper_right", "base", "lift"]


def test_a_part_dropping_out_marks_the_episode() -> None:
    r = Recorder()
    r.start(0.0, "t")
    assert r.step(0.0, state(0.0))
    gone = state(1 / 30)
    gone.lift = None  # the lift's device went away
    assert not r.step(1 / 30, gone)
    assert not r.step(2 / 30, gone)
    assert r.discard_reason == "state: lift absent (the recording needs every part; " \
        "missing='placeholder' fills them) at 0.03 s"
    ep = r.stop()
    assert ep.length == 1 and ep.discard_reason == r.discard_reason
    r.start(1.0, "t")
    assert r.discard_reason == ""  # a new episode starts clean


def test_a_frozen_camera_marks_the_episode() -> None:
    r = Recorder(cameras=("head",), size_px=64)
    img = np.zeros((64, 64, 3), np.uint8)
    r.start(0.0, "t")
    # Before the first frame an old image is taken (the episode starts with what there is).
    assert r.step(0.0, state(0.0), images={"head": img}, image_times={"head": -2.0})
    for k in range(1, 16):  # images arriving with each frame
        assert r.step(k / 30, state(k / 30), images={"head": img},
                      image_times={"head": k / 30})
    assert r.discard_reason == ""
    # Then the camera stops: its last image at 0.5 s.
    for k in range(16, 40):
        r.step(k / 30, state(k / 30), images={"head": img}, image_times={"head": 15 / 30})
    assert r.discard_reason == "camera head: no new image for 0.53 s (limit 0.5 s) at 1.03 s"
    assert r.frames == 31  # frames up to 0.5 s past the last image
    assert r.stop().discard_reason == r.discard_reason


def test_the_environment_state_is_recorded_per_frame_and_a_missing_one_is_refused(
        tmp_path: Path) -> None:
    key = "observation.environment_state"
    rec = Recorder(extra={key: 2})
    rec.start(0.0, "recycle")
    for k in range(3):
        rec.step(k / 30, state(k / 30), extra={key: [0.1 * k, -1.0]})
    with pytest.raises(RecordError, match=r"environment_state: .*expected finite \(2,\)"):
        rec.step(3 / 30, state(3 / 30))
    with pytest.raises(RecordError, match="environment_state"):
        rec.step(3 / 30, state(3 / 30), extra={key: [math.nan, 0.0]})
    ep = rec.stop()
    assert ep.frames[key].shape == (3, 2)
    assert ep.frames[key][:, 0] == pytest.approx([0.0, 0.1, 0.2])
    w = DatasetWriter(tmp_path / "ds", yor_features(environment=("a.x_m", "a.y_m")), static=None)
    assert w.add_episode(ep).saved
    w.finalize()
    d = read_dataset(tmp_path / "ds")
    assert d.info["features"][key]["names"] == ["a.x_m", "a.y_m"]
    assert d.column(key, 0)[:, 1] == pytest.approx([-1.0, -1.0, -1.0])
