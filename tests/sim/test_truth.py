"""`yor sim`'s ground-truth channel (hil_sim/truth.py): the Truth struct over a ZeroMQ PUB on
loopback, the subscriber's newest-only reads and its timeout, the URL in the endpoints file."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from hil_sim.truth import (
    TRUTH_DEVICE,
    Truth,
    TruthPublisher,
    TruthSubscriber,
    TruthTimeoutError,
    decode,
    encode,
    truth_url,
)
from yor_host.core.errors import ConfigError, DeviceError
from yor_host.runtime.endpoints import SimNotRunningError, read_sim_devices, write_sim_endpoints


def _truth(k: int) -> Truth:
    return Truth(
        t_s=time.monotonic(), base_pose=[0.1 * k, -0.2, 0.3], base_twist=[0.5, 0.0, -0.1],
        lift_height_m=0.2, ee_world={"left": [0.4, 0.3, 0.9, 1.0, 0.0, 0.0, 0.0],
                                     "right": [0.4, -0.3, 0.9, 1.0, 0.0, 0.0, 0.0]},
        ee_lift_top={"left": [0.4, 0.3, -0.1, 1.0, 0.0, 0.0, 0.0],
                     "right": [0.4, -0.3, -0.1, 1.0, 0.0, 0.0, 0.0]},
        arm_qd_max_radps={"left": 0.01, "right": 0.0}, gripper_rad={"left": 0.4, "right": 0.0},
        gripper_torque_on={"left": True, "right": False}, box_pos_m=[0.4, 0.0, 0.81],
        frames_received={"base": 10 * k, "arm_left": 3, "arm_right": 4}, lift_pwm_duty=-0.25,
        base_drive_speed_mps=0.5, sim_time_s=float(k))


def test_a_truth_survives_the_wire_and_names_its_fields() -> None:
    t = _truth(3)
    back = decode(encode(t))
    assert back == t
    assert set(Truth.__struct_fields__) >= {
        "t_s", "base_pose", "base_twist", "lift_height_m", "ee_world", "ee_lift_top",
        "arm_qd_max_radps", "gripper_rad", "gripper_torque_on", "box_pos_m", "frames_received",
        "lift_pwm_duty", "base_drive_speed_mps"}


def test_the_subscriber_gets_the_newest_truth_and_times_out_clearly() -> None:
    pub = TruthPublisher()
    assert pub.url.startswith("tcp://127.0.0.1:")
    try:
        with TruthSubscriber(pub.url) as sub:
            deadline = time.monotonic() + 5.0
            got: Truth | None = None
            k = 0
            while got is None and time.monotonic() < deadline:  # the slow-joiner handshake
                k += 1
                pub.publish(_truth(k))
                try:
                    got = sub.latest(0.05)
                except TruthTimeoutError:
                    pass
            assert got is not None and got.frames_received["base"] % 10 == 0
            for j in range(k + 1, k + 6):  # five while nobody reads: only the newest is kept
                pub.publish(_truth(j))
            time.sleep(0.1)
            newest = sub.latest(1.0)
            assert newest.sim_time_s == float(k + 5)
            with pytest.raises(TruthTimeoutError, match=r"no ground truth .* within 0.05 s"):
                sub.latest(0.05)  # nothing new since
            assert isinstance(TruthTimeoutError("x"), DeviceError)
    finally:
        pub.close()


def test_truth_url_reads_the_running_simulators_endpoints_file(tmp_path: Path) -> None:
    path = tmp_path / "sim.json"
    with pytest.raises(SimNotRunningError, match="does not exist"):
        truth_url(path)
    devices = {"lift": {"kind": "serial", "endpoint": "/dev/pts/9"},
               TRUTH_DEVICE: {"kind": "zmq", "endpoint": "tcp://127.0.0.1:5999"}}
    write_sim_endpoints(devices, path=path)  # this process's PID: "running"
    assert truth_url(path) == "tcp://127.0.0.1:5999"
    assert read_sim_devices(path) == devices
    write_sim_endpoints({"lift": devices["lift"]}, path=path)
    with pytest.raises(ConfigError, match="publishes no ground truth"):
        truth_url(path)
    write_sim_endpoints(devices, pid=2 ** 22 + 12345, path=path)  # a PID that is not running
    with pytest.raises(SimNotRunningError, match="not running"):
        truth_url(path)
