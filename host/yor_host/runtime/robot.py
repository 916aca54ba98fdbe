"""The robot's runtime: every device under one supervisor, each loop at its rate.

**The wiring** (:func:`yor_host.runtime.wiring.build_wiring`) is the one place the robot is put
together from its configuration, one supervisor over every subsystem; ``yor supervise`` runs it
(:class:`RobotRuntime`); the simulator's demos and fault matrices build their subsystems through
it over their lock-step devices and step the supervisor themselves.

**The runtime** (:class:`RobotRuntime`) opens the devices named by :class:`Endpoints` (the
configuration's, or a running ``yor sim``'s), and runs one :class:`FixedRateLoop` per rate:

=============  ==========================================  =================================
loop           period                                      does
=============  ==========================================  =================================
``lift``       ``safety.control_period_s`` (50 Hz)         driver I/O, ``step(only="lift")``
``base``       ``base.control_period_s`` (100 Hz)          ``step(only="base")``, odometry
``arms``       ``arms.control_period_s`` (200 Hz)          both drivers, both arms' steps
``grippers``   half the grippers' read period (100 Hz)     when the gripper subsystem exists
``nav``        ``1 / nav.tracker.rate_hz`` (50 Hz)         tracking -> ``Source.NAVIGATION``
``costmap``    ``1 / nav.local_map.rate_hz`` (10 Hz)       newest depth frame -> live map
               (mapping worker: the tracking rate)         (the worker's newest map -> nav)
``mapping``    ``1 / nav.mapping.update_rate_hz`` (5 Hz)   newest depth frame -> voxel map
               (none with the mapping worker)
``hold``       ``1 / HOLD_RATE_HZ`` (120 Hz), from the     an EE held in the world
               first hold                                  (:mod:`yor_host.runtime.holds`)
=============  ==========================================  =================================

*Threads and the lock.* One thread per loop, and ONE re-entrant lock (:attr:`RobotRuntime.lock`)
around every use of the supervisor (and of the drivers it steps). Whoever calls the supervisor
reads the clock *inside* the lock, so the times the supervisor sees never run backwards (it
refuses a time earlier than the last). Chosen over one control thread stepping every subsystem
at integer divisors of 200 Hz because the configured periods need not divide each other, each
loop keeps its own period and overrun statistics, and a device whose I/O is slow (the base's
start-up verification, a serial write timing out) delays only its own loop's deadlines; the cost
is one wake-up per loop period (measured in bench/bench_runtime.py). Navigation has a lock of its
own (:attr:`RobotRuntime.nav_lock`); the two are never held together, so mapping (tens of ms)
never holds up the supervisor.

*Mapping* (the voxel map, 5 Hz) and the live cost map (10 Hz) run in a worker process of their
own with ``[nav] mapping_process = true`` (as shipped; :mod:`yor_host.runtime.mapper`): tens of
ms of numpy per depth frame, which as threads here held the interpreter lock and made the control
loops overrun on a 2-core computer. :meth:`RobotRuntime.feed_cloud` sends each frame to it with
the fused pose at arrival; the ``costmap`` loop (at the tracking rate) hands the worker's newest
cost map to the navigator (a copy, no numpy work); start() starts the worker, stop() ends it, and
one that exits is reported in the state's ``nav`` (``mapper``) and restarted after a back-off,
navigation stopping meanwhile on its stale map. With ``false`` the two run here as the
``costmap`` and ``mapping`` loops, fed the newest depth frame (frames arriving faster are
dropped, never queued), on the one :class:`~yor_host.nav.stack.NavStack` (in-process tests).

*Devices that are missing or drop out.* The lift's driver reopens its port by itself; the CAN
buses are :class:`~yor_host.runtime.devices.ReconnectingBus` es. A subsystem whose device is
absent gets no feedback: it cannot be enabled, and an enabled one is stopped and latched by the
feedback watchdog; the other subsystems run on. When the device is back with fresh feedback, a
fault latched by the dropout (stale feedback, a restart while enabled) is cleared for that
subsystem alone (:meth:`~yor_host.safety.supervisor.Supervisor.reset_subsystem`): it comes back
DISABLED, never moving, and needs an enable. The base is verified again after every reconnect,
and every ``VERIFY_RETRY_S`` while its verification fails (it stays disabled meanwhile).

*Inputs from the network interface* (:mod:`yor_host.api`, stamped with this runtime's clock on
arrival minus the sender's declared latency): :meth:`RobotRuntime.feed_slam` (the SLAM pose) and
:meth:`RobotRuntime.feed_cloud` (a depth cloud); :meth:`RobotRuntime.navigate_to` (the planner)
and :meth:`RobotRuntime.move_to` (the paper's position controller without the planner,
:class:`~yor_host.nav.tracker.MoveTo`) for goals, one at a time (a new goal of either kind
replaces the other), :meth:`RobotRuntime.cancel_navigation` ending either. Both are stepped by
the ``nav`` loop at the tracking rate and submitted as ``Source.NAVIGATION``: the navigation caps,
the navigation watchdog and teleop takeover apply to a move_to as to a planned goal. A move_to in
``map`` tracks the fused pose, in ``odom`` the wheel odometry, and a ``base`` delta is composed
onto the odometry pose when it arrives and tracked in ``odom`` (a SLAM correction does not move
a short relative move). The map frame starts at the odometry origin (the base's pose when the
runtime started) until SLAM places it.

**state()** — what the state stream publishes: :mod:`yor_host.runtime.state` (the keys).
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from yor_host.arm.setup import SIDES
from yor_host.commands import Source
from yor_host.config import RobotConfig
from yor_host.core.clock import Clock, RealClock
from yor_host.hal.lift import LiftDriver
from yor_host.kinematics.se2 import SE2
from yor_host.runtime.devices import ReconnectingBus
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.estop_store import EStopStore
from yor_host.runtime.holds import WorldHolds
from yor_host.runtime.loop import FixedRateLoop
from yor_host.runtime.reach import WorldReach
from yor_host.runtime.wiring import build_wiring
from yor_host.safety.supervisor import State, SupervisorError

log = logging.getLogger(__name__)

STOP_FLUSH_S = 0.3  # stop(): keep sending every stop this long after the loops ended
# A device counts as absent (reported, retried) after this long without feedback; the
# supervisor's feedback watchdogs (tens of ms) stop and latch an enabled subsystem long before.
PRESENCE_TIMEOUT_S = 0.5
GRIPPER_RETRY_S = 1.0  # a gripper that does not answer: connect tried again this often
SWITCH_INTERVAL_S = 0.0005  # the interpreter's thread switch interval while the runtime runs
VERIFY_RETRY_S = 5.0  # a base whose verification failed (no reply, a wrong ID): verified again
_DROPOUT_LATCHES = ("feedback stale", "restarted while enabled")



def freeze_startup_objects() -> None:
    """Move every object alive now (modules, models, drivers: ~100k) out of the garbage
    collector's reach (``gc.freeze``). A full collection walks every tracked object with the
    interpreter's lock held: measured in ``yor supervise --sim``, 57 ms, longer than the arms' 50 ms
    feedback timeout. Afterwards a full collection walks only what was made since; cyclic garbage
    made later is still collected. For a process that runs one runtime for its whole life (what
    is frozen is never collected)."""
    gc.collect()
    gc.freeze()


# -- the runtime ---------------------------------------------------------------------------------
@dataclass
class NavSetup:
    """Where the navigation's grid lies (the NavStack needs a fixed grid), and the start pose."""

    geometry: Any  # yor_host.nav.planner.GridGeometry
    shape: tuple[int, int]
    initial: SE2 = field(default_factory=SE2)

    @classmethod
    def from_config(cls, cfg: RobotConfig, initial: SE2 | None = None) -> NavSetup:
        """The grid of ``[nav.grid]`` (cells of ``nav.mapping.grid_cell_size_m``); the initial
        pose defaults to the odometry origin (the map frame starts where the base starts)."""
        from yor_host.nav.planner import GridGeometry

        g, cell = cfg.nav.grid, cfg.nav.mapping.grid_cell_size
        return cls(GridGeometry(g.origin_x_m, g.origin_y_m, cell), g.shape(cell),
                   SE2() if initial is None else initial)


@dataclass
class _Device:
    present: bool = False
    error: str = "not connected yet"
    lost_at_s: float | None = None
    dropped: bool = False  # lost since it was last present: a dropout latch may be cleared


class RobotRuntime:
    """The robot's runtime process (see the module docstring).

    ``endpoints`` default to the configuration's. For tests and the simulator the devices may be
    given directly: ``lift_transport`` (a callable opening the lift's link, e.g. a lock-step
    pty end), ``can_buses`` ("base" / "left" / "right" -> an open bus, used as is).
    ``subsystems`` limits what is opened (default every configured one). ``nav``: the grid for
    the NavStack; None: no navigation.
    """

    def __init__(self, cfg: RobotConfig, *, clock: Clock | None = None,
                 endpoints: Endpoints | None = None, nav: NavSetup | None = None,
                 subsystems: Sequence[str] = ("lift", "base", "arm_left", "arm_right",
                                              "grippers"),
                 lift_transport: Callable[[], Any] | None = None,
                 can_buses: Mapping[str, can.BusABC] | None = None,
                 verify_base: bool = True, bus_retry_s: float = 0.5,
                 bus_silence_s: float = 1.0,
                 say: Callable[[str], None] = lambda _s: None,
                 estop_file: str | Path | None = None) -> None:
        from yor_host.hal.swerve import SwerveDriver
        from yor_host.hal.swerve_config import load_swerve_config

        self.cfg = cfg
        self.clock: Clock = clock or RealClock()
        self.endpoints = endpoints or Endpoints.from_config(cfg)
        self.say = say
        self.lock = threading.RLock()
        self.nav_lock = threading.Lock()
        self.events: list[tuple[float, str, str]] = []
        self._owned_buses: list[can.BusABC] = []
        self._buses: dict[str, can.BusABC] = {}
        ep = self.endpoints
        given = dict(can_buses or {})

        def bus(name: str, url: str | None) -> can.BusABC | None:
            if name in given:
                return given[name]
            if url is None:
                return None
            b = ReconnectingBus(url, retry_s=bus_retry_s, silence_s=bus_silence_s)
            self._owned_buses.append(b)
            return b

        lift_driver = None
        if "lift" in subsystems and (ep.lift_port is not None or lift_transport is not None):
            lcfg = cfg.lift if ep.lift_port is None else _with_port(cfg, ep.lift_port)
            lift_driver = LiftDriver(lcfg, open_transport=lift_transport)
        self.swerve_cfg = load_swerve_config()
        base_driver = None
        if "base" in subsystems and (b := bus("base", ep.base_bus)) is not None:
            self._buses["base"] = b
            base_driver = SwerveDriver(b, self.swerve_cfg,
                                       feedback_timeout_s=cfg.base.feedback_timeout_s,
                                       control_period_s=cfg.base.control_period_s)
        arm_buses: dict[str, can.BusABC] = {}
        for side in SIDES:
            if f"arm_{side}" in subsystems and (
                    b := bus(side, ep.arm_buses.get(side))) is not None:
                arm_buses[side] = b
                self._buses[side] = b
        self.wiring = build_wiring(
            cfg, lift_driver=lift_driver, base_driver=base_driver, arm_buses=arm_buses or None,
            gripper_port=ep.gripper_port if "grippers" in subsystems else None,
            gripper_clock=self.clock.now, grippers_off_lock=True, clock=self.clock.now)
        self._gripper_retry_at: dict[str, float] = {}
        self.supervisor = self.wiring.supervisor
        # The e-stop latch across restarts (``yor supervise`` keeps it in the state directory):
        # a run that ended latched starts latched, until an operator resets it.
        self.estop_store = EStopStore(estop_file) if estop_file is not None else None
        if self.estop_store is not None:
            why = self.estop_store.load()
            if why:
                self.supervisor.request_estop(f"latched when the last run ended ({why})",
                                              self.clock.now())
            self.supervisor.estop.on_change = self.estop_store.save
        self.verify_base = verify_base
        self._base_verified_connects = -1
        self._base_verify_retry_at = -math.inf
        self._devices = {name: _Device() for name in self.supervisor.subsystems()}
        self._odometry: Any = None
        self._odometry_positions: Any = None  # the module positions it last integrated
        self.odometry_pose = SE2()
        self._fused_odometry = SE2()  # the odometry pose the fused pose was last predicted with
        self.nav_stack: Any = None
        if nav is not None:
            from yor_host.nav.stack import NavStack

            self.nav_stack = NavStack(cfg.nav, nav.geometry, nav.shape, nav.initial,
                                      self.clock.now(), clock=self.clock.now)
        # [nav] mapping_process: the mapping worker's link (yor_host.runtime.mapper), made by
        # start_mapper() (start()); None: no worker (threads, or not started).
        self.mapper: Any = None
        self.last_cost_map: Any = None  # the worker's newest cost map (_take_map)
        self._cloud: tuple[npt.NDArray[Any], npt.NDArray[np.float64], float] | None = None
        self._cloud_seq = 0
        self._slam_count = 0
        self._slam_verdicts: dict[str, int] = {}
        # Poses from the network interface, fused by the nav loop (deque: thread-safe appends).
        self._slam_queue: deque[tuple[SE2, float, bool, bool]] = deque(maxlen=256)
        self._move: Any = None  # yor_host.nav.tracker.MoveTo while a move_to is the goal
        self._move_frame = "map"  # the frame the move_to's target is tracked in: map / odom
        self._move_phase = "moving"  # moving, arrived
        self._move_reason = ""
        self._move_last_s: float | None = None
        self._nav_mode = ""  # "navigate_to", "move_to" or "" (the last goal's kind)
        self._nav_note = ""  # why the last goal ended without arriving (cancelled, base stopped)
        self._cloud_done = {"costmap": 0, "mapping": 0}
        self.loops = self._make_loops()
        self.holds = WorldHolds(self)  # the EEs held in the world: holds.hold(source, arm, on)
        self.reach = WorldReach(self)  # world EE targets by the whole body (runtime.reach)
        self._started = False
        self._stopped = False
        self._switch_interval: float | None = None
        self._loop_summary: dict[str, dict[str, object]] = {}
        self._loop_summary_at = -math.inf
        if self.wiring.gripper_note:
            self._event("grippers", self.wiring.gripper_note)

    # -- context manager -----------------------------------------------------------------------
    def __enter__(self) -> RobotRuntime:
        self.start()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # -- time and the supervisor ---------------------------------------------------------------
    @contextmanager
    def locked(self) -> Iterator[float]:
        """``with rt.locked() as now:`` — the lock held and the time read inside it (use it for
        every supervisor call: the supervisor refuses a time earlier than the last)."""
        with self.lock:
            yield self.clock.now()

    def submit(self, source: Source, subsystem: str, command: Any,
               stamp_s: float | None = None) -> None:
        with self.locked() as now:
            self.supervisor.submit(source, subsystem, command, now, stamp_s)

    def enable(self, name: str | None = None, bring_up_timeout_s: float = 1.0) -> None:
        """Enable one subsystem (or all) in the supervisor; an arm whose motors are off is
        brought up first (MIT mode, motors on: it holds where it is, as ``yor arms park``
        does), waiting up to ``bring_up_timeout_s`` for its enabled bits. The loops must run."""
        names = [name] if name is not None else self.supervisor.subsystems()
        sides = [n[4:] for n in names if n.startswith("arm_") and n[4:] in self.wiring.arms]
        self.bring_up_arms(sides, bring_up_timeout_s)
        with self.locked() as now:
            self.supervisor.enable(name, now)

    def bring_up_arms(self, sides: Sequence[str], timeout_s: float = 1.0) -> bool:
        """MIT mode and motors on for ``sides`` not all enabled; True once all report enabled."""
        drivers = self.wiring.arm_drivers
        todo = [s for s in sides if not drivers[s].state.all_enabled]
        if not todo:
            return True
        with self.locked() as now:
            for s in todo:
                drivers[s].set_mode_mit(now)
                drivers[s].enable(now)
        end = self.clock.now() + timeout_s
        while self.clock.now() < end:
            if all(drivers[s].state.all_enabled for s in todo):
                return True
            self.clock.sleep(0.01)
        return all(drivers[s].state.all_enabled for s in todo)

    def disable(self, name: str | None = None) -> None:
        with self.locked() as now:
            self.supervisor.disable(name, now)

    def request_estop(self, why: str) -> None:
        with self.locked() as now:
            self.supervisor.request_estop(why, now)

    def reset(self, source: Source = Source.TELEOP) -> None:
        """The operator's reset (the supervisor refuses it from navigation or a policy)."""
        with self.locked() as now:
            self.supervisor.reset(now, source)

    def _event(self, name: str, text: str) -> None:
        t = self.clock.now()
        self.events.append((t, name, text))
        del self.events[:-1000]
        log.warning("%s: %s", name, text)
        self.say(f"{name}: {text}")

    # -- loops ---------------------------------------------------------------------------------
    def _make_loops(self) -> list[FixedRateLoop]:
        cfg = self.cfg
        w = self.wiring
        loops: list[FixedRateLoop] = []

        def add(name: str, period: float, step: Callable[[float], None]) -> None:
            # Deadlines on the wall clock; every step reads ``self.clock`` inside the lock.
            loops.append(FixedRateLoop(name, period, step, on_error=self._loop_error))

        if w.lift is not None:
            add("lift", cfg.safety.control_period_s, self._step_lift)
        if w.base is not None:
            add("base", cfg.base.control_period_s, self._step_base)
        if w.arms:
            add("arms", cfg.arms.control_period_s, self._step_arms)
        if w.grippers:
            # Twice the grippers' read rate: each read (which also feeds the servos' Bus
            # Watchdog) happens on time, not one loop period late. At the read period (both
            # servos every tick, 50 Hz) it cost ~0.006 core-s/s less but overran
            # in half its ticks in `yor demo hold` (period p99 136 ms against the 100 ms Bus
            # Watchdog), as both reads, ~9 ms each at 57 600 baud, fell in one 20 ms tick.
            poll = min(sub.poll_period_s for sub in w.grippers.values())
            add("grippers", poll / 2.0, self._step_grippers)
        if self.nav_stack is not None:
            add("nav", 1.0 / cfg.nav.tracker.rate_hz, self._step_nav)
            if cfg.nav.mapping_process:
                # The mapping worker (yor_host.runtime.mapper) maps; this loop hands its newest
                # cost map to the navigator, at the tracking rate (no numpy beyond a copy).
                add("costmap", 1.0 / cfg.nav.tracker.rate_hz, self._step_costmap)
            else:
                add("costmap", 1.0 / cfg.nav.local_map.rate_hz, self._step_costmap)
                add("mapping", 1.0 / cfg.nav.mapping.update_rate_hz, self._step_mapping)
        return loops

    def _loop_error(self, exc: BaseException) -> None:
        # A control loop that failed once is not trusted to carry on: software e-stop.
        with self.locked() as now:
            self.supervisor.request_estop(f"control loop error: {type(exc).__name__}: {exc}",
                                          now)

    def _device_seen(self, name: str, present: bool, error: str, now: float) -> None:
        d = self._devices[name]
        if present and not d.present:
            d.present, d.error = True, ""
            self._event(name, "device connected" if d.lost_at_s is None else
                        f"device back after {now - d.lost_at_s:.1f} s: stays DISABLED until "
                        "enabled")
        elif not present and d.present:
            d.present, d.error, d.lost_at_s, d.dropped = False, error, now, True
            self._event(name, f"device lost ({error}); retrying, the other subsystems run on")
        elif not present:
            d.error = error
        if present and d.dropped:
            self._clear_dropout(name, now)

    def _clear_dropout(self, name: str, now: float) -> None:
        sup = self.supervisor
        st = sup.state(name)
        if st is State.ESTOPPED:
            return
        if st is State.FAULT and any(k in sup.latched_reason(name) for k in _DROPOUT_LATCHES):
            try:
                sup.reset_subsystem(name, now)
            except SupervisorError:
                return  # feedback not fresh yet: next step
            self._event(name, "the fault from its dropout is cleared: DISABLED, enable to use")
        if st in (State.DISABLED, State.ENABLED) or sup.state(name) is State.DISABLED:
            self._devices[name].dropped = False

    def _step_lift(self, _t: float) -> None:
        drv = self.wiring.lift_driver
        assert drv is not None
        with self.locked() as now:
            drv.service(now)
            self.supervisor.step(now, only="lift")
            self._device_seen("lift", drv.telemetry is not None
                              and drv.telemetry_age_s(now) <= PRESENCE_TIMEOUT_S,
                              drv.last_error or "no telemetry", now)

    def _step_base(self, _t: float) -> None:
        from yor_host.hal import swerve_tools
        from yor_host.hal.swerve import SwerveDriver
        from yor_host.kinematics.odometry import SwerveOdometry

        base = self.wiring.base
        drv = self.wiring.base_driver
        assert base is not None and isinstance(drv, SwerveDriver)
        bus = self._buses.get("base")
        connects = bus.connects if isinstance(bus, ReconnectingBus) else 0
        connected = bus.connected if isinstance(bus, ReconnectingBus) else True
        retry = (base.verification_problem != "" and self._base_verified_connects == connects
                 and self.clock.now() >= self._base_verify_retry_at)
        if self.verify_base and connected and (connects != self._base_verified_connects
                                               or retry):
            # (Re)connected: verify the eight controllers before the base may be enabled. This
            # loop alone waits (up to 2 s); the base is not stepped meanwhile and is not enabled.
            base.mark_verified(False, "controllers being verified after (re)connecting")
            report = swerve_tools.verify(drv.sparks, self.swerve_cfg, timeout_s=2.0,
                                         clock=self.clock)
            with self.lock:
                base.mark_verified(report.ok, "; ".join(report.problems))
            self._base_verified_connects = connects
            self._base_verify_retry_at = self.clock.now() + VERIFY_RETRY_S
            self._event("base", "controllers verified" if report.ok else
                        "verification FAILED, the base stays disabled: "
                        + "; ".join(report.problems))
        elif not self.verify_base and base.verification_problem.startswith("controllers not"):
            base.mark_verified(True)
        delta = None
        with self.locked() as now:
            self.supervisor.step(now, only="base")
            fresh = self.supervisor.feedback_age_s("base", now)
            present = connected and all(a <= PRESENCE_TIMEOUT_S for a in fresh.values())
            self._device_seen("base", present, getattr(bus, "last_error", "") or
                              "no fresh status from every controller", now)
            positions = drv.module_positions()
            if positions is not None:
                if self._odometry is None:
                    self._odometry = SwerveOdometry(drv.kinematics, positions, self.odometry_pose)
                    self._odometry_positions = positions
                elif positions == self._odometry_positions:
                    delta = SE2()  # wheels still (a disabled base): what update() would give
                else:
                    before = self._odometry.pose
                    self.odometry_pose = self._odometry.update(positions)
                    delta = before.inverse().compose(self.odometry_pose)
                    self._odometry_positions = positions
        if delta is not None and self.nav_stack is not None:
            with self.nav_lock:
                self.nav_stack.on_odometry(delta, now)
                self._fused_odometry = self.odometry_pose  # the fusion's pose has seen it

    def _step_arms(self, _t: float) -> None:
        w = self.wiring
        with self.locked() as now:
            for d in w.arm_drivers.values():
                d.service(now)
            for side in w.arms:
                self.supervisor.step(now, only=f"arm_{side}")
            for side in w.arm_drivers:
                bus = self._buses.get(side)
                connected = bus.connected if isinstance(bus, ReconnectingBus) else True
                age = self.supervisor.feedback_age_s(f"arm_{side}", now)
                fresh = all(a <= PRESENCE_TIMEOUT_S for a in age.values())
                self._device_seen(f"arm_{side}", connected and fresh,
                                  getattr(bus, "last_error", "") or "no fresh joint feedback", now)

    def _step_grippers(self, _t: float) -> None:
        from yor_host.core.errors import YorError

        for side, sub in self.wiring.grippers.items():
            name = f"gripper_{side}"
            drv = sub.driver
            t = self.clock.now()
            if not drv.connected and t >= self._gripper_retry_at.get(side, -math.inf):
                # Connect (ping, configure, torque on at the present position: no motion)
                # outside the supervisor's lock; only this loop touches the grippers' bus.
                self._gripper_retry_at[side] = t + GRIPPER_RETRY_S
                try:  # one ping: a missing servo blocks the shared bus one ping timeout
                    drv.connect(ping_retries=0)
                except YorError as e:
                    self._devices[name].error = str(e)
            # Its I/O (the reads feed its Bus Watchdog) right after a connect, before the other
            # gripper's connect takes the shared bus; then the supervisor's step, under the lock.
            sub.service(self.clock.now())
            with self.locked() as now:
                self.supervisor.step(now, only=name)
                age = self.supervisor.feedback_age_s(name, now)
                fresh = all(a <= PRESENCE_TIMEOUT_S for a in age.values())
                self._device_seen(name, drv.connected and fresh,
                                  (sub.errors[-1] if sub.errors else "") or
                                  self._devices[name].error or "no fresh state", now)

    def _step_nav(self, _t: float) -> None:
        from yor_host.nav.navigator import NavPhase

        stack = self.nav_stack
        base = self.wiring.base
        if base is not None and self._nav_mode:
            with self.lock:
                state = self.supervisor.state("base")
            if state is not State.ENABLED:
                # The base left ENABLED (e-stop, fault, disable): the goal ends; after an enable
                # nothing resumes by itself.
                self.cancel_navigation(f"{self._nav_mode} cancelled: the base is {state.value}")
        with self.nav_lock:
            if self._slam_queue:
                self._fuse_queued_slam()
            if self._move is not None:
                cmd, active = self._step_move(self.clock.now())
            else:
                cmd = stack.step(self.clock.now())
                active = stack.navigator.phase in (NavPhase.FOLLOWING, NavPhase.DOCKING,
                                                   NavPhase.WAITING_FOR_MAP)
        if active and self.wiring.base is not None:
            with self.locked() as now:
                self.supervisor.submit(Source.NAVIGATION, "base", cmd, now)

    def _step_move(self, now: float) -> tuple[Any, bool]:
        """One MoveTo step (under the nav lock): the command and whether to submit it. Stops
        (a zero command) on a pose older than ``nav.navigator.pose_timeout_s``; on arrival the
        zero command is submitted once more and the move ends."""
        from yor_host.kinematics.swerve import ChassisSpeeds

        move, stack, n = self._move, self.nav_stack, self.cfg.nav.navigator
        if self._move_phase == "arrived":
            return ChassisSpeeds(), False
        last = self._move_last_s
        self._move_last_s = now
        dt = min(n.max_dt_s, now - last) if last is not None and now > last else 1e-3
        age = now - stack.fusion.stamp  # the fusion is fed every odometry increment
        if age > n.pose_timeout_s:
            self._move_reason = (f"pose is {age:.3f} s old (> nav.navigator.pose_timeout_s "
                                 f"{n.pose_timeout_s} s)")
            return ChassisSpeeds(), True
        self._move_reason = ""
        pose = stack.pose if self._move_frame == "map" else self.odometry_pose
        cmd = move.step(pose, dt)
        if move.done:
            self._move_phase = "arrived"
            return ChassisSpeeds(), True
        return cmd, True

    def _take_cloud(self, who: str) -> tuple[Any, Any, float] | None:
        cloud = self._cloud
        if cloud is None or self._cloud_done[who] == self._cloud_seq:
            return None
        self._cloud_done[who] = self._cloud_seq
        return cloud

    def _step_costmap(self, _t: float) -> None:
        if self.cfg.nav.mapping_process:
            self._take_map()
            return
        cloud = self._take_cloud("costmap")
        if cloud is None:
            return
        stack = self.nav_stack
        with self.nav_lock:
            mapping, stack.mapping = stack.mapping, False  # the mapping loop does that part
            try:
                stack.on_cloud(*cloud)
            finally:
                stack.mapping = mapping

    def _take_map(self) -> None:
        """The mapping worker's newest map (checked and copied by the link) to the navigator."""
        link = self.mapper
        if link is None or not link.poll(self.clock.now()):
            return
        upd = link.take()
        stack = self.nav_stack
        with self.nav_lock:
            stack.map_updates, stack.cost_updates = link.map_updates, link.cost_updates
            stack.last_fused_at = upd.header.stamp_s
            if upd.occupancy is not None:
                stack.occupancy = upd.occupancy
            self.last_cost_map = upd.cost  # the newest cost map, for --rerun (yor_host.viewer)
            stack.navigator.on_cost_map(upd.cost, stack.pose, upd.header.stamp_s)

    def _step_mapping(self, _t: float) -> None:
        stack = self.nav_stack
        if not stack.mapping:
            return
        cloud = self._take_cloud("mapping")
        if cloud is None:
            return
        pts, base_t_camera, stamp = cloud
        with self.nav_lock:
            res = stack.voxels.integrate(pts, stack.world_t_camera(base_t_camera),
                                         stack.slam_ok, stamp)
            if res.accepted:
                stack.map_updates += 1
                stack.rebuild_global()

    # -- navigation inputs ---------------------------------------------------------------------
    def feed_slam(self, pose: SE2, stamp: float, ok: bool = True,
                  loop_closure: bool = False, wait: bool = True) -> str:
        """One SLAM pose (its stamp on the runtime clock); the fusion's verdict, or "no
        navigation" when none is configured. ``wait=False`` (the network interface): queued,
        never waiting for the navigation's lock (mapping holds it for tens of ms); the ``nav``
        loop fuses the queued poses, in order, at its next step ("queued")."""
        if self.nav_stack is None:
            return "no navigation"
        if not wait:
            self._slam_queue.append((pose, float(stamp), ok, loop_closure))
            return "queued"
        with self.nav_lock:
            return self._fuse_slam(pose, stamp, ok, loop_closure)

    def _fuse_slam(self, pose: SE2, stamp: float, ok: bool, loop_closure: bool) -> str:
        self._slam_count += 1
        verdict: str = self.nav_stack.on_slam(pose, stamp, ok, loop_closure)
        self._slam_verdicts[verdict] = self._slam_verdicts.get(verdict, 0) + 1
        return verdict

    def _fuse_queued_slam(self) -> None:
        """The queued SLAM poses, in arrival order, fused with one replay of the fusion's
        history from the earliest (the estimate of fusing them one by one; under the nav lock)."""
        queue = self._slam_queue
        batch = [queue.popleft() for _ in range(len(queue))]
        self._slam_count += len(batch)
        for verdict in self.nav_stack.on_slam_many(batch):
            self._slam_verdicts[verdict] = self._slam_verdicts.get(verdict, 0) + 1

    def feed_cloud(self, points_camera: npt.ArrayLike, base_t_camera: npt.ArrayLike,
                   stamp: float) -> None:
        """The newest depth cloud (camera frame) with the camera's pose on the base; the cost
        map (10 Hz) and mapping (5 Hz) loops take the newest one when they run. With the
        mapping worker: sent to it at once with the fused pose now (never waiting for a lock)."""
        link = self.mapper if self.cfg.nav.mapping_process else None
        pts = np.asarray(points_camera, dtype=np.float32 if link is not None else np.float64)
        self._cloud = (pts, np.asarray(base_t_camera, dtype=np.float64), float(stamp))
        self._cloud_seq += 1
        if link is not None and self.nav_stack is not None:
            stack = self.nav_stack
            link.send_cloud(self._cloud_seq, pts, self._cloud[1], float(stamp), stack.pose,
                            stack.slam_ok, stack.mapping)

    def navigate_to(self, goal: SE2, dock: bool = False, name: str = "") -> None:
        """Plan and drive to a map-frame goal (replaces a move_to)."""
        if self.nav_stack is None:
            raise SupervisorError("navigate_to refused: no navigation configured in this runtime")
        with self.nav_lock:
            self._move = None
            self._nav_mode = "navigate_to"
            self.nav_stack.navigator.set_goal(goal, dock=dock, name=name)
            self._nav_note = ""

    def move_to(self, target: SE2, frame: str = "map") -> SE2:
        """Drive straight to ``target`` with the position controller (no planner; replaces a
        planned goal). ``frame``: ``map`` (absolute, the fused pose), ``odom`` (absolute, the
        wheel odometry) or ``base`` (a delta from the base's pose now, tracked in odom).
        Returns the target in the frame it is tracked in."""
        from yor_host.nav.tracker import MoveTo

        if self.nav_stack is None:
            raise SupervisorError("move_to refused: no navigation configured in this runtime")
        if frame not in ("map", "odom", "base"):
            raise SupervisorError(f"move_to refused: frame {frame!r} not one of map, odom, base")
        if not all(math.isfinite(v) for v in (target.x, target.y, target.theta)):
            raise SupervisorError(f"move_to refused: target {target} must be finite")
        move = MoveTo(self.cfg.nav.tracker)
        with self.nav_lock:
            if frame == "base":
                target = self.odometry_pose.compose(target)
            move.set_target(target)
            self.nav_stack.navigator.cancel()
            self._move = move
            self._move_frame = "map" if frame == "map" else "odom"
            self._move_phase, self._move_reason, self._move_last_s = "moving", "", None
            self._nav_mode = "move_to"
            self._nav_note = ""
        return target

    def cancel_navigation(self, why: str = "cancelled") -> None:
        """End the goal of either kind (the base then decelerates through the supervisor)."""
        if self.nav_stack is not None:
            with self.nav_lock:
                if self._nav_mode:
                    self._nav_note = why
                self._move = None
                self._nav_mode = ""
                self.nav_stack.navigator.cancel()

    # -- start / stop --------------------------------------------------------------------------
    def start(self, freeze_gc: bool = False) -> None:
        """Start every loop. Also shortens the interpreter's thread switch interval (process
        wide) to ``SWITCH_INTERVAL_S``: a thread busy in Python code (mapping, the Dynamixel
        SDK waiting for a reply) then hands the GIL over within 0.5 ms, not the default 5 ms,
        one whole period of the arms' loop. ``freeze_gc`` (``yor supervise``, which owns its
        process): :func:`freeze_startup_objects` before the loops start."""
        if self._started:
            return
        self._started = True
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self.start_mapper()
        if freeze_gc:
            freeze_startup_objects()
        for loop in self.loops:
            loop.start()

    def start_mapper(self) -> None:
        """With ``[nav] mapping_process``: the mapping worker's link and process (start() calls
        it; lock-step tests that step the loops themselves may call it alone)."""
        if self.nav_stack is None or not self.cfg.nav.mapping_process or self.mapper is not None:
            return
        from yor_host.runtime.mapper import MapperLink

        stack = self.nav_stack
        self.mapper = MapperLink(self.cfg.nav, stack.geometry, stack.shape, clock=self.clock.now,
                                 max_points=self.cfg.api.max_cloud_points,
                                 on_event=lambda text: self._event("nav", text))
        self.mapper.start()

    def buses_waiting(self, timeout_s: float) -> dict[str, str]:
        """Wait up to ``timeout_s`` for the CAN buses to open; subsystem -> why, for those still
        not open (they keep being retried)."""
        out: dict[str, str] = {}
        for key, b in self._buses.items():
            if isinstance(b, ReconnectingBus) and not b.wait_connected(timeout_s):
                out["base" if key == "base" else f"arm_{key}"] = b.last_error
                timeout_s = 0.0  # waited once already
        return out

    def stop(self) -> bool:
        """End the loops and leave every device in its stop: every subsystem disabled, the stops
        sent for ``STOP_FLUSH_S`` (the base decelerates, the lift stops, the arms hold), the
        lift's STOP last, then the devices closed. False when a loop did not end (a step stuck in
        a driver: nothing more is sent from here; each device's own watchdog stops it)."""
        if self._stopped:
            return True
        self._stopped = True
        ended = all(loop.stop(timeout=3.0) for loop in self.loops)
        w = self.wiring
        if ended:
            with self.locked() as now:
                self.supervisor.disable(None, now)
            end = self.clock.now() + STOP_FLUSH_S
            while self.clock.now() < end:
                with self.locked() as now:
                    if w.lift_driver is not None:
                        w.lift_driver.service(now)
                    for d in w.arm_drivers.values():
                        d.service(now)
                    self.supervisor.step(now)
                for g in w.grippers.values():
                    g.service(self.clock.now())
                self.clock.sleep(min(self.cfg.arms.control_period_s if w.arms else 0.01, 0.01))
            if w.lift_driver is not None:
                w.lift_driver.stop(self.clock.now())
                w.lift_driver.close()
            for sub in w.grippers.values():
                sub.driver.disconnect()  # torque stays on: the jaw keeps its hold
        for b in self._owned_buses:
            b.shutdown()
        if self.mapper is not None:  # after the devices' stops: SIGTERM, then SIGKILL
            self.mapper.close()
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)  # as it was before start()
        return ended

    # -- state ---------------------------------------------------------------------------------
    def state(self, full: bool = True) -> dict[str, Any]:
        """A snapshot for the state stream (:func:`yor_host.runtime.state.snapshot`)."""
        from yor_host.runtime.state import snapshot

        return snapshot(self, full)

    def device_status(self, name: str) -> tuple[bool, str]:
        """Whether subsystem ``name``'s device is present, and why not."""
        d = self._devices[name]
        return d.present, d.error

    def loop_stats(self) -> dict[str, dict[str, object]]:
        return {loop.name: loop.stats().to_dict() for loop in self.loops}


def _with_port(cfg: RobotConfig, port: str) -> Any:
    from dataclasses import replace

    return replace(cfg.lift, port=port)
