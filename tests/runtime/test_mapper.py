"""Mapping and the live cost map in a worker process of their own (yor_host.runtime.mapper).

Depth clouds fed through ``RobotRuntime.feed_cloud`` reach the real worker process and its cost
map, with the obstacle, comes back to the navigator; malformed or oversized maps are refused and
counted; a worker killed with SIGKILL is reported and restarted while navigation stops the base
through the supervisor (its map going stale); ``stop()`` leaves no process behind."""

from __future__ import annotations

import itertools
import math
import os
import signal
import time
from collections.abc import Callable, Iterator
from typing import Any

import msgspec
import numpy as np
import pytest
import zmq
from base_rig import BaseNavRig, SimClock

from yor_host.config import load_config, load_config_text
from yor_host.config.nav_params import LETHAL_COST
from yor_host.core.errors import ConfigError
from yor_host.kinematics.se2 import SE2
from yor_host.nav.stack import planar_matrix
from yor_host.runtime import mapper
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.robot import NavSetup, RobotRuntime
from yor_host.safety.supervisor import State

NO_DEVICES = Endpoints(None, None, {}, None)
_n = itertools.count()


def _camera() -> np.ndarray:
    """The camera 0.2 m ahead of the base centre, 1 m up, looking forward (optical frame)."""
    t = np.eye(4)
    t[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    t[:3, 3] = (0.2, 0.0, 1.0)
    return t


def _grid(xs: tuple[float, float], ys: tuple[float, float], zs: tuple[float, float],
          step: float) -> np.ndarray:
    axes = [np.arange(a, b + 1e-9, step) for a, b in (xs, ys, zs)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


FLOOR = _grid((-0.5, 2.8), (-1.2, 1.2), (0.0, 0.0), 0.05)
BOX = _grid((1.0, 1.2), (-0.3, 0.3), (0.0, 0.6), 0.03)  # an obstacle 0.2 x 0.6 x 0.6 m


def _seen_from(base: SE2, world: np.ndarray) -> np.ndarray:
    """World points in the camera's optical frame, the base at ``base``."""
    cam_t_world = np.linalg.inv(planar_matrix(base) @ _camera())
    pts = world @ cam_t_world[:3, :3].T + cam_t_world[:3, 3]
    return pts.astype(np.float32)


def _wait(what: str, cond: Callable[[], bool], timeout_s: float = 20.0,
          every: Callable[[], None] = lambda: None) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        every()
        time.sleep(0.02)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_the_key_is_validated_and_shipped_true() -> None:
    cfg = load_config()
    assert cfg.nav.mapping_process is True
    text = open(cfg.source, encoding="utf-8").read()
    with pytest.raises(ConfigError, match=r"nav\.mapping_process must be true or false"):
        load_config_text(text.replace("mapping_process = true", "mapping_process = 1"))
    with pytest.raises(ConfigError, match=r"nav\.mapping_process missing"):
        load_config_text(text.replace("mapping_process = true\n", ""))


def test_clouds_reach_the_worker_its_cost_map_reaches_the_navigator_bad_maps_are_refused(
) -> None:
    cfg = load_config()
    rt = RobotRuntime(cfg, subsystems=(), nav=NavSetup.from_config(cfg), endpoints=NO_DEVICES)
    assert [loop.name for loop in rt.loops] == ["nav", "costmap"]  # no mapping thread here
    rt.start()
    link = rt.mapper
    try:
        pid = link.pid
        assert link.status == "running" and oct(os.stat(link.dir).st_mode & 0o777) == "0o700"
        rt.navigate_to(SE2(2.0, 0.0, 0.0))  # behind the box
        pts = _seen_from(SE2(), np.vstack((FLOOR, BOX)))

        def feed() -> None:
            rt.feed_cloud(pts, _camera(), rt.clock.now())

        _wait("three cost maps from the worker", lambda: rt.state()["nav"]["cost_updates"] >= 3,
              every=feed)
        nav = rt.state()["nav"]
        assert nav["mapper"] == "running" and nav["map_updates"] >= 1, nav
        cost = link.last.cost
        geo = rt.nav_stack.geometry
        r, c = geo.cell_of(1.1, 0.0)
        assert cost[r, c] == LETHAL_COST  # the box, on the map the navigator planned on
        assert rt.nav_stack.occupancy[r, c] == 2  # and the occupancy grid, from the mapping
        _wait("a plan", lambda: rt.nav_stack.navigator.path is not None, every=feed)
        path = rt.nav_stack.navigator.path
        assert all(cost[i, j] < LETHAL_COST for i, j in path.cells)  # around it
        assert nav["mapper_counts"]["pid"] == pid

        # Maps that are not the worker's: refused, counted, nothing crashes.
        ctx = zmq.Context.instance()
        fake = ctx.socket(zmq.PUSH)
        fake.setsockopt(zmq.LINGER, 0)
        fake.connect(link.maps_url)
        rows, cols = rt.nav_stack.shape
        good = mapper.MapFrame(seq=1, stamp_s=rt.clock.now(), pose=[0.0, 0.0, 0.0], rows=rows,
                               cols=cols, occupancy=False, map_updates=0, cost_updates=0,
                               clouds=0, clouds_dropped=0, clouds_refused=0, maps_dropped=0)
        enc = msgspec.msgpack.encode
        cells = np.zeros(rows * cols, np.float32)
        bad = [
            [b"\x00random bytes"],
            [enc(good), b"\x00" * 3],  # a cost frame of the wrong size
            [enc(good), np.zeros(rows * cols * 4, np.float32)],  # oversized
            [enc(msgspec.structs.replace(good, rows=rows + 1)), cells],  # another grid
            [enc(good), np.full(rows * cols, np.nan, np.float32)],  # NaN
            [enc(good), np.full(rows * cols, 7.0, np.float32)],  # above LETHAL_COST
            [enc(good), cells, cells],  # an occupancy frame it does not announce
            [enc({**msgspec.to_builtins(good), "extra": 1}), cells],  # an unknown field
            [b"x" * (mapper.HEADER_MAX_BYTES + 1), cells],
        ]
        refused0 = link.refused
        for frames in bad:
            fake.send_multipart(frames)
        _wait("the refusals", lambda: link.refused >= refused0 + len(bad))
        fake.close(0)
        assert link.refused == refused0 + len(bad) and link.last_refusal
        assert all(loop.alive for loop in rt.loops) and link.proc.poll() is None
        updates = rt.state()["nav"]["cost_updates"]
        _wait("maps after the refusals", lambda: rt.state()["nav"]["cost_updates"] > updates,
              every=feed)
        assert rt.state()["nav"]["mapper_counts"]["maps_refused"] == refused0 + len(bad)
    finally:
        rt.stop()
    assert link.proc.poll() is not None and _gone(pid)  # no process behind
    assert not link.dir.exists() and link.status == "stopped"


def test_the_worker_refuses_malformed_clouds_and_counts_them() -> None:
    cfg = load_config()
    setup = NavSetup.from_config(cfg)
    g = setup.geometry
    worker = mapper.MapWorker(mapper.MapperSetup(
        nav=cfg.nav, origin_x_m=g.origin_x_m, origin_y_m=g.origin_y_m,
        resolution_m=g.resolution_m, rows=setup.shape[0], cols=setup.shape[1], clouds_url="",
        maps_url="", parent_pid=0, max_points=100))
    head = mapper.CloudFrame(seq=1, stamp_s=1.0, n_points=2, base_t_camera=[1.0] * 16,
                             world_t_base=[0.0, 0.0, 0.0], slam_ok=True, mapping=True)
    enc = msgspec.msgpack.encode
    for frames in ([b"junk", b""], [enc(head), b"\x00" * 5],
                   [enc(msgspec.structs.replace(head, n_points=101)), b"\x00" * 1212],
                   [enc(msgspec.structs.replace(head, stamp_s=math.inf)), b"\x00" * 24],
                   [enc(msgspec.structs.replace(head, world_t_base=[0.0, math.nan, 0.0])),
                    b"\x00" * 24],
                   [enc(head), np.full((2, 3), np.inf, np.float32)], [enc(head)]):
        assert worker.on_frames(frames) is None
    assert worker.clouds_refused == 7 and worker.last_refusal.startswith("frames")
    # A good frame of the floor: a cost map and the occupancy grid come out.
    pts = _seen_from(SE2(), FLOOR)[:100]
    out = worker.on_frames(mapper.encode_cloud(msgspec.structs.replace(
        head, n_points=len(pts), base_t_camera=_camera().ravel().tolist()), pts))
    assert out is not None
    upd = mapper.decode_map(out, setup.shape)
    assert upd.header.clouds_refused == 7 and upd.header.cost_updates == 1


# -- a worker killed: reported, restarted; navigation stops the base meanwhile ------------------
class Rig(BaseNavRig):
    """The runtime's base and navigation over an emulated base in lock-step, with the real
    mapping worker; its cost-map step runs with the navigation's."""

    def __init__(self) -> None:
        super().__init__(load_config(), "mapper")
        self.speeds: list[tuple[float, float]] = []  # (t, the supervisor's output speed)

    def nav_step(self) -> None:
        self.rt._step_costmap(self.clock.t)
        self.rt._step_nav(self.clock.t)

    def on_output(self, speed_mps: float) -> None:
        self.speeds.append((self.clock.t, speed_mps))

    def cloud(self) -> int:
        """A frame of the floor as seen from the plant's pose; its seq."""
        p = self.plant.pose
        self.rt.feed_cloud(_seen_from(SE2(p.x_m, p.y_m, p.yaw_rad), FLOOR), _camera(),
                           self.clock.now())
        return self.rt._cloud_seq

    def drive(self, seconds: float, maps: bool) -> None:
        """Tick for ``seconds`` of simulated time, a cloud every 0.1 s; ``maps``: wait (wall
        time) for each cloud's map from the worker before going on."""
        end = self.clock.t + seconds
        link = self.rt.mapper
        while self.clock.t < end - 1e-9:
            if self.ticks % 10 == 0:
                sent = link.clouds_sent
                seq = self.cloud()
                if maps:  # sent again while not delivered (the worker not connected yet)
                    _wait(f"the map of cloud {seq}", lambda s=seq: link.poll(self.clock.t)
                          and link.worker.seq >= s,
                          every=lambda n=sent: link.clouds_sent == n and self.cloud())
            self.tick()



@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def test_a_killed_worker_is_reported_restarted_and_navigation_stops_meanwhile(rig: Rig) -> None:
    rt = rig.rt
    for _ in range(20):
        rig.tick()
    rt.enable("base")
    rt.start_mapper()
    link: Any = rt.mapper
    first = link.pid
    rt.navigate_to(SE2(2.5, 0.0, 0.0))
    rig.drive(1.0, maps=True)
    assert rt.state()["nav"]["phase"] == "following"
    assert rig.speeds[-1][1] > 0.1  # driving on the worker's maps

    os.kill(first, signal.SIGKILL)
    link.proc.wait(5.0)
    killed_at = rig.clock.t
    rig.drive(0.05, maps=False)
    nav = rt.state()["nav"]
    assert nav["mapper"] == "down: exit code -9, restarting in 1.0 s", nav
    assert any("exited with code -9" in text for _, _, text in rt.events)
    # No map for nav.navigator.map_timeout_s: the navigator stops the base, which decelerates
    # through the supervisor (its stop), still ENABLED.
    timeout = rig.cfg.nav.navigator.map_timeout_s
    v0 = rig.speeds[-1][1]
    while rig.speeds[-1][1] > 1e-6:
        assert rig.clock.t - killed_at < timeout + v0 / rig.cfg.base.decel_max_mps2 + 0.3
        for _ in range(10):
            rig.tick()  # no clouds meanwhile: a restarted worker has nothing to map yet
    nav = rt.state()["nav"]
    assert nav["stop_reason"].startswith("cost map is") and "map_timeout_s" in nav["stop_reason"]
    assert rt.supervisor.state("base") is State.ENABLED
    after = [(t, v) for t, v in rig.speeds if t > killed_at + timeout]
    steps = [a[1] - b[1] for a, b in itertools.pairwise(after)]
    assert max(steps) <= rig.cfg.base.decel_max_mps2 * rig.period + 1e-6  # a ramp, not a jump
    assert after[0][1] > 0.05  # it was still moving when the map went stale
    # Restarted after its back-off, with an empty map; the navigation carries on.
    rig.drive(max(0.0, killed_at + 1.2 - rig.clock.t), maps=False)
    assert link.restarts == 1 and link.pid != first and link.status == "running"
    rig.drive(0.5, maps=True)
    assert rig.speeds[-1][1] > 0.05 and rt.state()["nav"]["phase"] == "following"
    assert rt.state()["nav"]["mapper_counts"]["restarts"] == 1
    second = link.pid
    rig.close()
    assert _gone(first) and _gone(second)


def test_a_worker_that_cannot_start_is_reported_and_retried_with_a_growing_back_off() -> None:
    cfg = load_config()
    setup = NavSetup.from_config(cfg)
    clock = SimClock()
    events: list[str] = []
    link = mapper.MapperLink(cfg.nav, setup.geometry, setup.shape, clock=clock.now,
                             max_points=10, on_event=events.append,
                             python="/nonexistent/python")
    try:
        link.start()  # no exception: a loop's error would e-stop the robot
        assert link.status.startswith("down: cannot start") and "retrying in 1.0 s" in link.status
        clock.t = 0.5
        assert not link.poll(clock.t) and link.restarts == 0
        clock.t = 1.0
        link.poll(clock.t)
        assert link.restarts == 1 and "retrying in 2.0 s" in link.status, link.status
        assert not link.send_cloud(1, np.zeros((1, 3)), np.eye(4), 1.0, SE2(), True, True)
        assert link.clouds_not_sent == 1 and len(events) == 2
    finally:
        link.close()
    assert not link.dir.exists() and link.status == "stopped"
