"""The camera process's pure conversions (yor_host.camera.frames) and its [camera] configuration:
axes, mount, anchoring, quaternions, tracking state to pose quality, clouds, images."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from camera_rig import truth, yaw_error
from hypothesis import given, settings
from hypothesis import strategies as st

from yor_host.camera import frames as fr
from yor_host.config import load_config, with_overrides
from yor_host.core.errors import ConfigError

CFG = load_config()
REPO = Path(__file__).resolve().parents[2]


def test_the_optical_frame_is_x_right_y_down_z_forward_of_the_rep103_eye() -> None:
    r = fr.EYE_T_OPTICAL[:3, :3]
    # The optical axes in the eye's axes: x right (-y_eye), y down (-z_eye), z forward (x_eye).
    assert np.array_equal(r[:, 0], [0, -1, 0]) and np.array_equal(r[:, 1], [0, 0, -1])
    assert np.array_equal(r[:, 2], [1, 0, 0])
    eye = np.array([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # ahead, left, up
    pts = fr.cloud_points(eye.reshape(1, 3, 3), 0.0, 10.0, 10)
    # 2 m ahead: depth 2; left: x_opt -1; up: y_opt -1 (depth 0: kept, range from 0).
    assert pts.tolist() == [[0.0, 0.0, 2.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]


def test_the_configured_mount_is_the_models_head_camera_site() -> None:
    """The shipped [camera] mount, on the lift's top at the bottom of its travel, puts the
    optical frame exactly where yor.xml's head_camera site (the simulated camera) is."""
    model = mujoco.MjModel.from_xml_path(str(REPO / "host/yor_host/data/models/yor.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    site = model.site("head_camera").id
    site_in_base = np.eye(4)
    site_in_base[:3, :3] = data.site_xmat[site].reshape(3, 3)
    site_in_base[:3, 3] = data.site_xpos[site]
    mount = fr.Mount.from_config(CFG.camera)
    got = mount.base_t_optical(CFG.lift.shoulder_height_min_m)  # lift travel 0: 0.60 m
    assert np.allclose(got, site_in_base, atol=1e-9)
    raised = mount.base_t_optical(CFG.lift.shoulder_height_min_m + 0.3)
    assert raised[2, 3] == pytest.approx(got[2, 3] + 0.3)
    with pytest.raises(fr.FrameError, match="lift's height"):
        mount.base_t_optical(None)
    on_base = fr.Mount.from_config(dataclasses.replace(CFG.camera, mount_frame="base"))
    assert on_base.base_t_eye(None)[2, 3] == pytest.approx(CFG.camera.mount_z_m)


@settings(max_examples=60, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: sum(v * v for v in q) > 1e-3))
def test_quaternions_round_trip_between_the_sdks_xyzw_and_the_wires_wxyz(q: list[float]) -> None:
    r = fr.quat_xyzw_matrix(q)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.linalg.det(r) == pytest.approx(1)
    wxyz = fr.matrix_quat_wxyz(r)
    n = np.array(q) / np.linalg.norm(q)
    expect = np.array([n[3], n[0], n[1], n[2]])
    assert np.allclose(wxyz, expect if expect[0] >= 0 else -expect, atol=1e-7) or (
        abs(expect[0]) < 1e-6 and np.allclose(np.abs(wxyz), np.abs(expect), atol=1e-6))


def test_the_sdks_orientation_is_read_x_y_z_w() -> None:
    s = math.sin(math.pi / 4)
    assert fr.yaw_of(fr.transform(fr.quat_xyzw_matrix([0, 0, s, s]), (0, 0, 0))) == \
        pytest.approx(math.pi / 2)
    with pytest.raises(fr.FrameError):
        fr.quat_xyzw_matrix([0, 0, 0, 0])


@pytest.mark.parametrize("frame", ["lift_top", "base"])
def test_an_anchored_session_gives_the_bases_true_pose_while_the_lift_moves(frame: str) -> None:
    """The eye on a moving lift, seen from a session whose world frame is the eye's pose when it
    opened (the SDK's convention), anchored at the base's true pose: every later pose is the
    base's true pose, z included, whatever the lift does."""
    mount = fr.Mount.from_config(dataclasses.replace(CFG.camera, mount_frame=frame))
    def eye_in_map(t: float, h: float) -> np.ndarray:
        return fr.planar(*truth(t)) @ mount.base_t_eye(h)

    world_t_map = fr.invert(eye_in_map(1.0, 0.7))  # the session opened at t = 1 s
    pf = fr.PoseFrames(mount)
    with pytest.raises(fr.FrameError, match="not anchored"):
        pf.map_t_base(np.eye(4), mount.base_t_eye(0.7))
    pf.anchor(world_t_map @ eye_in_map(1.0, 0.7), mount.base_t_eye(0.7), fr.planar(*truth(1.0)))
    for t in np.linspace(1.0, 6.0, 40):
        h = 0.7 + 0.4 * math.sin(t)
        got = pf.map_t_base(world_t_map @ eye_in_map(t, h), mount.base_t_eye(h))
        x, y, yaw = truth(t)
        assert got[:3, 3] == pytest.approx([x, y, 0.0], abs=1e-9)
        assert yaw_error(fr.yaw_of(got), yaw) < 1e-9
        _pos, quat = fr.slam_message(got)
        assert quat[0] >= 0 and np.linalg.norm(quat) == pytest.approx(1.0)
        assert 2 * math.atan2(quat[3], quat[0]) == pytest.approx(math.remainder(yaw, math.tau))


def test_tracking_state_is_the_pose_quality_and_closures_are_edges() -> None:
    q = fr.TrackingQuality()
    script = [("OK", "OK", ""), ("OK", "", ""), ("SEARCHING", "OK", ""),
              ("OK", "UNAVAILABLE", ""), ("FPS_TOO_LOW", "OK", ""), ("OK", "OK", ""),
              ("OK", "OK", ""), ("OK", "OK", "LOOP_CLOSED"), ("OK", "OK", "LOOP_CLOSED"),
              ("OK", "OK", "KNOWN_MAP"), ("OK", "OK", "LOOP_CLOSED")]
    out = [q.update(float(i), *s) for i, s in enumerate(script)]
    assert [ok for ok, _ in out] == [True, True, False, False, False, True, True, True, True,
                                     True, True]
    # Back after the loss (frame 5) and each first LOOP_CLOSED frame (7, 10).
    assert [c for _, c in out] == [False, False, False, False, False, True, False, True, False,
                                   False, True]
    assert q.losses == 1 and q.closures == 3
    assert q.events[0] == "tracking lost at 2.000 s (SEARCHING)"
    assert q.events[1].startswith("tracking back at 5.000 s after 3.00 s")


def test_a_cloud_is_cropped_to_the_depth_range_and_decimated_evenly() -> None:
    pts = np.zeros((4, 50, 3), np.float32)
    pts[:, :, 0] = np.linspace(0.1, 10.0, 200).reshape(4, 50)
    pts[:, :, 1] = np.arange(200).reshape(4, 50)
    pts[0, 3] = np.nan
    pts[1, 4, 2] = np.inf
    keep = fr.cloud_points(pts, 0.3, 6.0, 10_000)
    flat = pts.reshape(-1, 3)
    ok = np.isfinite(flat).all(axis=1) & (flat[:, 0] >= 0.3) & (flat[:, 0] <= 6.0)
    assert keep.dtype == np.float32 and keep.shape == (int(ok.sum()), 3)
    assert np.array_equal(keep[:, 2], flat[ok, 0]) and np.array_equal(keep[:, 0], -flat[ok, 1])
    few = fr.cloud_points(pts, 0.3, 6.0, 7)
    assert few.shape == (7, 3)
    assert np.all(np.diff(-few[:, 0]) > 0)  # in order, spread over the whole frame
    assert -few[-1, 0] > 0.8 * -keep[-1, 0]
    with pytest.raises(fr.FrameError):
        fr.cloud_points(np.zeros((10, 3)), 0.3, 6.0, 7)
    assert fr.cloud_limit(70_000, 65_536, 2 << 20) == 65_536
    assert fr.cloud_limit(70_000, 1 << 22, 12 * 1000) == (12 * 1000 - 4096) // 12


def test_an_image_is_the_sdks_bgra_as_rgb() -> None:
    bgra = np.zeros((2, 3, 4), np.uint8)
    bgra[..., 0], bgra[..., 1], bgra[..., 2], bgra[..., 3] = 1, 2, 3, 255
    rgb = fr.rgb_image(bgra)
    assert rgb.shape == (2, 3, 3) and rgb.flags.c_contiguous
    assert rgb[0, 0].tolist() == [3, 2, 1]
    with pytest.raises(fr.FrameError):
        fr.rgb_image(bgra.astype(np.float32))


@pytest.mark.parametrize(("override", "key", "text"), [
    ({"camera.resolution": "HD4K"}, "camera.resolution", "HD2K, HD1080, HD720, VGA"),
    ({"camera.camera_fps": 100}, "camera.camera_fps", "at HD720 (one of 15, 30, 60)"),
    ({"camera.depth_mode": "FAST"}, "camera.depth_mode", "NEURAL"),
    ({"camera.mount_frame": "head"}, "camera.mount_frame", "lift_top, base"),
    ({"camera.depth_min_m": 7.0}, "camera.depth_min_m", "< camera.depth_max_m = 6.0"),
    ({"camera.pose_rate_hz": 120.0}, "camera.pose_rate_hz", "exceeds camera.camera_fps = 60"),
    ({"camera.source": "zed"}, "camera.source", "api.sensor_sources"),
    ({"camera.cloud_max_points": 70_000}, "camera.cloud_max_points", "api.max_cloud_points"),
    ({"camera.image_bind": "0.0.0.0"}, "camera.image_bind", "must be loopback"),
    ({"camera.reconnect_min_s": 20.0}, "camera.reconnect_min_s", "camera.reconnect_max_s"),
    ({"camera.mount_pitch_rad": 4.0}, "camera.mount_pitch_rad", "<= 3.14159"),
    ({"camera.cloud_width_px": 0}, "camera.cloud_width_px", ">= 1"),
])
def test_camera_configuration_errors_name_the_key_and_the_limit(
        override: dict[str, object], key: str, text: str) -> None:
    with pytest.raises(ConfigError) as info:
        with_overrides(CFG, override)
    assert info.value.key == key and text in str(info.value)


def test_the_shipped_camera_table_loads() -> None:
    c = CFG.camera
    assert (c.resolution, c.camera_fps, c.pose_rate_hz, c.cloud_rate_hz) == ("HD720", 60, 60.0,
                                                                            10.0)
    assert c.source in CFG.api.sensors
