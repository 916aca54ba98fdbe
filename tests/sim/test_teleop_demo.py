"""``yor demo teleop``'s operator (hil_sim.teleop_demo): the controller motions it makes move the
EE where it means through the real Quest mapping; its headset speaks the app's protocol to the
real subscriber; its MIT watch finds the first changed frame. The whole demo (four processes)
is behind ``-m slow``."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from yor_client.teleop.mapping import QuestMapper, quat_down
from yor_client.teleop.quest import QuestFrame
from yor_client.teleop.sources import QuestSubscriber

from hil_sim.teleop_demo import (
    MitWatch,
    ScriptedHeadset,
    controller_offset,
    mit_response,
    operator_hand,
)

HOME = {"left": np.array([0.30, 0.25, -0.10]), "right": np.array([0.30, -0.25, -0.10])}


def _track(mapper: QuestMapper, frame: QuestFrame, now: float) -> dict[str, np.ndarray]:
    ee = {s: (HOME[s], np.asarray(quat_down(s))) for s in ("left", "right")}
    intent = mapper.step(frame, now, now, ee)
    return {s: np.asarray(a.pos) for s, a in intent.arms.items() if a.mode == "track"}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3),
       st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3))
def test_the_operators_hand_motion_moves_each_ee_by_what_it_means(dl: list[float],
                                                                  dr: list[float]) -> None:
    mapper = QuestMapper()
    rest = QuestFrame(left=operator_hand("left"), right=operator_hand("right"))
    mapper.step(rest, 0.0, 0.0, {})
    clutch = QuestFrame(left=operator_hand("left", primary=True),
                        right=operator_hand("right", primary=True))
    _track(mapper, clutch, 0.01)  # both clutches engaged at the rest pose
    moved = QuestFrame(
        left=operator_hand("left", controller_offset("left", quat_down("left"), dl)),
        right=operator_hand("right", controller_offset("right", quat_down("right"), dr)))
    got = _track(mapper, moved, 0.02)
    assert np.allclose(got["left"], HOME["left"] + dl, atol=1e-9)
    assert np.allclose(got["right"], HOME["right"] + dr, atol=1e-9)


def test_the_scripted_headset_is_read_by_the_apps_subscriber() -> None:
    headset = ScriptedHeadset(rate_hz=50.0)
    try:
        with QuestSubscriber("127.0.0.1", headset.port) as sub:
            end = time.monotonic() + 10.0
            while sub.latest() is None and time.monotonic() < end:
                time.sleep(0.02)
            headset.set(left=operator_hand("left", (0.0, 0.05, 0.0), index_trigger=1.0))
            while time.monotonic() < end:
                got = sub.latest()
                if got is not None and got[0].left.index_trigger == 1.0:
                    break
                time.sleep(0.02)
            frame, _stamp = sub.latest()  # type: ignore[misc]
            assert frame.left.index_trigger == 1.0
            assert frame.left.position_m == pytest.approx((-0.2, 1.15, 0.3))
            assert frame.right.index_trigger == 0.0 and sub.errors == 0
    finally:
        headset.close()


def test_the_mit_watch_finds_the_first_changed_frame_after_an_event() -> None:
    w = MitWatch()
    for k in range(10):
        for j in range(6):
            w.feed(1.0 + 0.005 * k, j, (100 + j, 0, 50))
    steady = w.steady(1.0)
    assert steady == {j: (100 + j, 0, 50) for j in range(6)}
    w.feed(1.06, 2, (102, 0, 50))  # unchanged
    w.feed(1.07, 3, (103, 0, 51))  # the torque field changed
    w.feed(1.08, 4, (104, 7, 50))  # the velocity field changed
    assert w.first_change(1.055, steady, 0.1) == 1.07
    assert w.first_change(1.075, steady, 0.1) == 1.08
    assert w.first_change(1.085, steady, 0.05) is None
    w.feed(1.09, 0, (99, 0, 50))
    assert w.steady(1.0) is None  # joint 0 carried two references since 1.0


def test_the_watch_reads_position_velocity_and_torque_of_an_mit_frame() -> None:
    from yor_host.hal.piper_frames import encode_mit_arm

    frames, _ = encode_mit_arm([0.1] * 6, [0.0] * 6, [100.0] * 6, [2.0] * 6, [1.0] * 6)
    pushed, _ = encode_mit_arm([0.1] * 6, [0.0] * 6, [100.0] * 6, [2.0] * 6, [1.2] * 6)
    a, b = mit_response(bytes(frames[0])), mit_response(bytes(pushed[0]))
    assert a[:2] == b[:2] and a[2] != b[2]  # only the feed-forward torque differs


@pytest.mark.slow
def test_yor_demo_teleop_succeeds_end_to_end() -> None:
    p = subprocess.run([sys.executable, "-m", "yor_host.cli", "demo", "teleop", "--json"],
                       capture_output=True, text=True, timeout=900)
    obj = json.loads(p.stdout)
    assert obj["task_succeeded"], (obj["errors"], obj["problems"])
    assert obj["latency_events"] >= 15 and obj["teleop_latency_p99_ms"] is not None
    assert p.returncode == 0
