"""The ``--rerun`` threads: sample a running runtime (or the simulator's ground truth) at
``RATE_HZ`` and log it with :class:`~yor_host.viewer.rerun_log.RerunLog`.

*Never in the way of the control loops.* The sampler is a :class:`FixedRateLoop` of its own
(not one of the runtime's loops: a failure in it is counted and logged, never a safety stop).
It takes the runtime's lock only for what :meth:`RobotRuntime.state` takes it for (the state
stream does the same at 100 Hz) plus reading each arm's active command (and once, at the start,
the arm model's lift_top frame at both ends of the travel); the navigation's lock
for the planned path and, when the cost map changed (at most once per
``rerun_log.MAP_EVERY_S``), one copy of it. All of the Rerun work happens in this thread with no
lock held. When a sample (and its logging) takes longer than the period, the samples that fell
due meanwhile are dropped, never queued (the loop's overruns and missed periods count them);
the ground truth is offered by the simulator's world thread as the newest snapshot only (an
assignment: it never waits), and the sampler logs the newest one when it runs. Camera images
come from the cameras' image topics (a ZeroMQ SUB per camera keeping the newest image,
:class:`yor_host.camera.subscriber.ImageSubscriber`), never from the control path.

What it cost is in :attr:`Feed.cpu_s` (this thread's CPU time, ``time.thread_time``) and the
loop's statistics; :meth:`Feed.summary` is one line for the command's end.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from yor_host.runtime.loop import FixedRateLoop
from yor_host.viewer.rerun_log import MAP_EVERY_S, CostMapView, RerunLog, TruthLike, ViewFrame

if TYPE_CHECKING:
    from yor_host.runtime.robot import RobotRuntime

__all__ = ["RATE_HZ", "Feed", "ImageTopics", "RuntimeSampler", "TruthFeed", "camera_urls",
           "runtime_feed", "tee", "truth_feed"]

log = logging.getLogger(__name__)

RATE_HZ = 10.0
"""Samples per second (the viewer's plots; the control loops run at 50-200 Hz)."""


class ImageTopics:
    """The newest image of each camera's image topic (name -> URL); :meth:`new` gives those that
    arrived since the previous call."""

    def __init__(self, urls: Mapping[str, str]) -> None:
        from yor_host.camera.subscriber import ImageSubscriber

        self._subs = [ImageSubscriber(name, url) for name, url in urls.items()]
        self._seen = {s.name: 0 for s in self._subs}

    def new(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for s in self._subs:
            img, n = s.latest, s.received
            if img is not None and n != self._seen[s.name]:
                out[s.name] = img
                self._seen[s.name] = n
        return out

    def close(self) -> None:
        for s in self._subs:
            s.close()


def camera_urls(cfg: Any, sim_devices: Mapping[str, Any] | None = None) -> dict[str, str]:
    """The camera process's image topic (``head``, ``[camera] image_bind:image_port``) and a
    running ``yor sim --cameras``' cameras (its endpoints file's ``camera_NAME`` devices)."""
    cam = cfg.camera
    host = f"[{cam.image_bind}]" if ":" in cam.image_bind else cam.image_bind
    urls = {"head": f"tcp://{host}:{cam.image_port}"} if cam.image_port else {}
    for dev_name, dev in (sim_devices or {}).items():
        if (dev_name.startswith("camera_") and isinstance(dev, Mapping)
                and dev.get("kind") == "zmq" and isinstance(dev.get("endpoint"), str)):
            urls[dev_name.removeprefix("camera_")] = dev["endpoint"]
    return urls


class RuntimeSampler:
    """One :class:`ViewFrame` of a running :class:`RobotRuntime` per call (see the module
    docstring for the locks it takes)."""

    def __init__(self, rt: RobotRuntime, images: ImageTopics | None = None) -> None:
        self.rt = rt
        self.images = images
        self._events = len(rt.events)
        self._map_seq: int | None = None
        self._map_t = -float("inf")
        self._map: CostMapView | None = None
        # The lift_top frame in the base frame: a prismatic joint along a fixed axis, so its two
        # ends once (the model's one MjData is the arms' loop's, used under the runtime's lock)
        # and a linear interpolation per sample.
        self._lift_top: tuple[Any, Any, float, float] | None = None
        model = rt.wiring.arm_model
        if model is not None:
            lo, hi = model.lift_range_m
            with rt.lock:
                self._lift_top = (np.array(model.lift_top_in_base_m(lo)),
                                  np.array(model.lift_top_in_base_m(hi)), lo, hi)

    def lift_top_in_base_m(self, height_m: float) -> list[float] | None:
        """The lift_top frame's origin in the base frame at ``height_m`` (clamped to the
        travel), None without the arm model."""
        if self._lift_top is None:
            return None
        p_lo, p_hi, lo, hi = self._lift_top
        f = 0.0 if hi <= lo else (min(max(height_m, lo), hi) - lo) / (hi - lo)
        return [float(v) for v in p_lo + f * (p_hi - p_lo)]

    def frame(self) -> ViewFrame:
        rt = self.rt
        state = rt.state()
        t = float(state["t_s"])
        frame = ViewFrame(state)
        height = (state.get("lift") or {}).get("height_m")
        frame.lift_top_in_base_m = self.lift_top_in_base_m(
            float(height) if height is not None else 0.0)
        with rt.lock:
            for side, sub in rt.wiring.arms.items():
                cmd = getattr(sub, "_active", None)  # the target the arm is streaming to
                if cmd is not None and cmd.kind == "task":
                    frame.ee_targets[side] = (cmd.pos, cmd.quat)
        stack = rt.nav_stack
        if stack is not None:
            with rt.nav_lock:
                frame.planned_path = stack.navigator.waypoints
                seq = int(stack.cost_updates)
                if seq != self._map_seq and (t - self._map_t >= MAP_EVERY_S or t < self._map_t):
                    cost = rt.last_cost_map if rt.cfg.nav.mapping_process else stack.cost
                    if cost is not None:
                        g = stack.geometry
                        self._map = CostMapView(np.array(cost, dtype=np.float32),
                                                g.origin_x_m, g.origin_y_m, g.resolution_m, seq)
                        self._map_seq, self._map_t = seq, t
            frame.cost_map = self._map
        events = rt.events
        if len(events) > self._events:
            frame.events = list(events[self._events:])
            self._events = len(events)
        if self.images is not None:
            frame.images = self.images.new()
        return frame


class Feed:
    """``step()`` at ``rate_hz`` in a thread of its own (:class:`FixedRateLoop`: overruns
    dropped), into ``rerun_log``; ``stop()`` ends it and closes the recording."""

    def __init__(self, name: str, step: Callable[[], None], rerun_log: RerunLog,
                 rate_hz: float = RATE_HZ, on_close: Callable[[], None] | None = None) -> None:
        self.log = rerun_log
        self._step_fn = step
        self._on_close = on_close
        self.cpu_s = 0.0
        self.errors = 0
        self.loop = FixedRateLoop(name, 1.0 / rate_hz, self._step, on_error=self._error)
        self._stopped = False

    def _step(self, _now: float) -> None:
        c0 = time.thread_time()
        try:
            self._step_fn()
        finally:
            self.cpu_s += time.thread_time() - c0

    def _error(self, exc: BaseException) -> None:
        self.errors += 1
        if self.errors <= 3:
            log.warning("--rerun: a sample failed (%r); the robot runs on", exc)

    def start(self) -> Feed:
        self.loop.start()
        return self

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        self.loop.stop(timeout=2.0)
        try:
            if self._on_close is not None:
                self._on_close()
        finally:
            self.log.close()

    def summary(self) -> str:
        st = self.loop.stats()
        return (f"rerun: {self.log.frames} samples logged in {st.iterations} periods, "
                f"{st.overruns} overruns ({st.missed_deadlines} samples dropped), "
                f"{self.errors} errors, "
                f"{self.cpu_s:.2f} s CPU in its thread")


class TruthFeed:
    """The simulator's side: :meth:`offer` (from the world's thread, every published snapshot)
    keeps the newest; :meth:`step` (the feed's thread) logs it once, with any new camera
    images."""

    def __init__(self, rerun_log: RerunLog, images: ImageTopics | None = None) -> None:
        self.log = rerun_log
        self.images = images
        self._latest: TruthLike | None = None
        self._logged: TruthLike | None = None
        self.offered = 0

    def add_cameras(self, urls: Mapping[str, str]) -> None:
        """Log these cameras' images too (name -> image topic URL)."""
        if urls and self.images is None:
            self.images = ImageTopics(urls)

    def close(self) -> None:
        if self.images is not None:
            self.images.close()

    def offer(self, truth: TruthLike) -> None:
        self._latest = truth  # one assignment: the world's thread never waits here
        self.offered += 1

    def step(self) -> None:
        truth = self._latest
        if truth is None or truth is self._logged:
            return
        self._logged = truth
        self.log.log_truth(truth, self.images.new() if self.images is not None else None)


def runtime_feed(recording: Any, rt: RobotRuntime, cameras: Mapping[str, str] | None = None,
                 rate_hz: float = RATE_HZ) -> Feed:
    """``yor supervise --rerun``: the running ``rt`` sampled into ``recording`` (from
    :func:`~yor_host.viewer.rerun_log.open_recording`), with the ``cameras``' images (name ->
    image topic URL, :func:`camera_urls`); started."""
    images = ImageTopics(cameras) if cameras else None
    sampler = RuntimeSampler(rt, images)
    rlog = RerunLog(recording)
    return Feed("rerun", lambda: rlog.log(sampler.frame()), rlog, rate_hz,
                on_close=images.close if images is not None else None).start()


def truth_feed(recording: Any, cameras: Mapping[str, str] | None = None,
               rate_hz: float = RATE_HZ) -> tuple[Feed, TruthFeed]:
    """``yor sim --rerun``: the feed (started) and the :class:`TruthFeed` whose ``offer`` the
    simulator calls with every ground-truth snapshot it publishes."""
    rlog = RerunLog(recording)
    tf = TruthFeed(rlog)
    tf.add_cameras(cameras or {})
    return Feed("rerun", tf.step, rlog, rate_hz, on_close=tf.close).start(), tf


def tee(*sinks: Callable[[Any], None]) -> Callable[[Any], None]:
    """One callable calling each of ``sinks`` in turn (the simulator's publish and offer)."""

    def call(value: Any) -> None:
        for sink in sinks:
            sink(value)

    return call
