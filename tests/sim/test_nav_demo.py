"""The navigation demos end to end: the host's NavStack driving the emulated base through the
supervisor on simulated SLAM and depth. One avoid run is shared by its tests (~10 s of wall
time, on the suite's background worker: tests/background.py); the tally loops (~40 s each) are
behind the ``slow`` marker."""

from __future__ import annotations

import logging
import math
import tempfile
from pathlib import Path

import pytest
from background import background

from hil_sim.nav_demo import (
    AvoidResult,
    NavSim,
    TallyResult,
    run_avoid,
    run_tally,
)
from hil_sim.nav_world import NavWorld
from hil_sim.slam_sim import SlamNoise
from yor_host.config import load_config
from yor_host.kinematics.se2 import SE2, wrap_angle

AVOID = background("avoid", run_avoid, load_config(), seed=0,
                   png=Path(tempfile.mkdtemp(prefix="yor-test-avoid-")) / "avoid.png")


@pytest.fixture(scope="module")
def avoid() -> AvoidResult:
    result: AvoidResult = AVOID.result()  # computed on the suite's worker (tests/background.py)
    return result


@pytest.fixture(scope="module")
def tally() -> TallyResult:
    logging.disable(logging.WARNING)
    try:
        return run_tally(load_config(), loops=1, seed=1)
    finally:
        logging.disable(logging.NOTSET)


@pytest.mark.slow  # ~11 s; mapping and docking: tests/nav (mapping, navigator)
def test_maps_the_room_and_docks_at_home() -> None:
    """A mapping turn 0.25 m behind HOME, then the navigator docks at HOME within the paper's
    tolerances (on the fused pose), through the supervisor and the emulated base."""
    logging.disable(logging.WARNING)
    try:
        world = NavWorld(2)
        home = world.route["HOME"]
        sim = NavSim(load_config(), world, home.compose(SE2(-0.25, 0.0, 0.0)), seed=2)
        try:
            sim.mapping_pass(lambda _s: None, freeze=False)
            assert sim.stack.observed_fraction() > 0.4
            assert sim.go_to(home, True, 30.0, "HOME")
            est = sim.stack.pose
            assert math.hypot(est.x - home.x, est.y - home.y) <= 0.02
            assert abs(wrap_angle(est.theta - home.theta)) <= 0.04
            truth = sim.true_pose()
            assert math.hypot(truth.x - home.x, truth.y - home.y) <= 0.05  # + the SLAM error
            assert sim.trace.max_cmd_speed_mps <= 0.35 + 1e-9
        finally:
            sim.close()
    finally:
        logging.disable(logging.NOTSET)


def test_avoid_reaches_the_goal_without_collision(avoid: AvoidResult) -> None:
    assert avoid.reached_goal
    assert not avoid.collided
    assert avoid.min_walker_clearance_m > 0.05
    assert avoid.max_commanded_speed_mps <= avoid.speed_cap_mps + 1e-9
    assert avoid.png is not None


def test_avoid_replans_when_the_walker_blocks_the_path(avoid: AvoidResult) -> None:
    assert avoid.walker_first_in_map_s is not None
    assert avoid.replan_latencies_s, "the walker never blocked the path"
    # Latency = the search's computing time (the block is seen and re-planned in one update).
    assert avoid.max_replan_latency_s is not None and avoid.max_replan_latency_s < 0.2


@pytest.mark.slow
def test_tally_loop_returns_home(tally: TallyResult) -> None:
    assert tally.ok
    (lp,) = tally.loops
    assert lp.completed
    assert lp.loop_closures >= 1  # the return to HOME closes the loop
    assert lp.return_error_mm < 30.0
    assert lp.yaw_error_rad < 0.04
    assert tally.min_clearance_m > 0.0
    assert tally.max_commanded_speed_mps <= tally.speed_cap_mps + 1e-9


@pytest.mark.slow  # ~11 s; the unit test: tests/nav/test_navigator.py stale map/pose
def test_tracking_loss_stops_the_navigator() -> None:
    """SLAM lost for good mid-run: the map stops updating, the navigator stops, no collision."""
    logging.disable(logging.WARNING)
    try:
        noise = SlamNoise(tracking_loss=((16.0, 1e9),))
        r = run_avoid(load_config(), seed=0, slam_noise=noise, timeout_s=12.0)
    finally:
        logging.disable(logging.NOTSET)
    assert not r.reached_goal
    assert not r.collided


@pytest.mark.slow
def test_tally_ten_loops() -> None:
    r = run_tally(load_config(), loops=10, seed=0)
    assert r.ok
    assert r.max_return_error_mm < 30.0


@pytest.mark.slow  # ~6 s; the CLI picture of the mapping run
def test_yor_map_writes_the_picture(tmp_path: object,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from PIL import Image

    from yor_host.cli import main

    out = f"{tmp_path}/map.png"
    assert main(["map", "--out", out, "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["ok"] and all(leg["path_found"] for leg in obj["legs"])
    assert Image.open(out).size[0] > 500
