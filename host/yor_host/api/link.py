"""The link between the network server and the running robot: thin, and the only way in.

The runtime (``yor supervise``) owns the supervisor, its clock and the lock its loops step under;
it builds one :class:`SupervisorLink` around them and hands it to the server::

    link = SupervisorLink(supervisor, clock, state_fn, lock,
                          sources=cfg.api.source_names(), operator_sources=cfg.api.operators)

Every call takes the lock (waiting at most ``lock_timeout_s``: a runtime busy for longer refuses
the request rather than leave it unanswered), reads ``now = clock.now()`` and calls the supervisor
with it: the supervisor stamps commands with its own clock, never the client's. ``CommandError``
and ``RefusedError`` from the supervisor propagate to the server, which puts them in the reply.
The lock is any lock with ``acquire(timeout=)`` / ``release()`` (:class:`LockLike`): the runtime's
is re-entrant (``threading.RLock``), a bare rig's a ``threading.Lock``.
Navigation goals go to an optional :class:`Navigation` (the runtime's NavStack), and ``state_fn``
(the measured parts) is called, both OUTSIDE the lock: they take the locks they need themselves
(the runtime's navigation has a lock of its own, never held with the supervisor's, so mapping
never holds up the supervisor). :mod:`yor_host.api.runtime_link` builds this link around a
``RobotRuntime`` (``yor supervise``).

Sensor inputs (the SLAM pose, depth clouds) go to an optional :class:`Sensors`:
:meth:`SupervisorLink.feed_slam` / :meth:`SupervisorLink.feed_cloud` check the sender (one of
``sensor_sources``), the declared latency (``0 <= age_s <= sensor_age_max_s``) and the geometry
(a unit quaternion within 1 %, a rigid 4x4 camera pose), then stamp the measurement with the
link's clock on arrival minus ``age_s`` (the sender's clock is never used for control).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Final, Protocol

import numpy as np
from yor_client.messages import Measured, RobotState, SubsystemStatus

from yor_host.commands import Source
from yor_host.core.clock import Clock
from yor_host.core.errors import CommandError, RefusedError
from yor_host.safety.supervisor import Supervisor

__all__ = ["DEFAULT_SENSOR_SOURCES", "DEFAULT_SOURCES", "LockLike", "Navigation", "Sensors",
           "SupervisorLink", "measure_lift"]

#: Source names and their supervisor source when the configuration names none.
DEFAULT_SOURCES: Final[dict[str, str]] = {"cli": "teleop", "teleop": "teleop",
                                          "navigator": "navigation", "policy": "policy"}
#: Sensor source names when the configuration names none (robot.toml's [api] sensor_sources).
DEFAULT_SENSOR_SOURCES: Final[tuple[str, ...]] = ("slam", "camera", "sim")
QUAT_NORM_TOLERANCE: Final[float] = 0.01  # |1 - |q|| above this: not a unit quaternion
RIGID_TOLERANCE: Final[float] = 1e-3  # base_t_camera's rotation: |R^T R - I| and |det R - 1|
_BOTTOM: Final = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3: Final = np.eye(3)
_KINDS: Final[dict[str, Source]] = {"teleop": Source.TELEOP, "navigation": Source.NAVIGATION,
                                    "policy": Source.POLICY}


class LockLike(Protocol):
    """What the link needs of the runtime's lock (``threading.Lock`` or ``threading.RLock``)."""

    def acquire(self, blocking: bool = ..., timeout: float = ...) -> bool: ...

    def release(self) -> None: ...


class Navigation(Protocol):
    """What the link needs from the runtime's navigation (the NavStack as a command source)."""

    def move_to(self, x_m: float, y_m: float, yaw_rad: float, frame: str, now_s: float) -> None:
        """Position control to a pose (no planner); ``frame`` map / odom / base (a delta)."""

    def navigate_to(self, x_m: float, y_m: float, yaw_rad: float, now_s: float) -> None:
        """Plan and drive to a map-frame goal."""

    def cancel(self, now_s: float) -> None:
        """Stop navigating (the base decelerates through the supervisor)."""


class Sensors(Protocol):
    """What the link needs to hand sensor inputs to the runtime's navigation (stamped already:
    ``stamp_s`` on the link's clock)."""

    def slam(self, position_m: Any, quat_wxyz: Any, stamp_s: float, ok: bool,
             loop_closure: bool) -> str:
        """One SLAM base pose in the map frame (unit quaternion); a short verdict."""

    def cloud(self, points_camera: Any, base_t_camera: Any, stamp_s: float) -> None:
        """One depth frame ((N, 3) in the camera frame) with the camera's pose on the base."""


class BusyError(RefusedError):
    """The runtime held its lock for longer than the reply bound."""


class SupervisorLink:
    """The server's handle on the running robot (see the module docstring)."""

    def __init__(self, supervisor: Supervisor, clock: Clock, state_fn: Callable[[], Measured],
                 lock: LockLike, *, operator_sources: Sequence[str] = ("cli",),
                 sources: Mapping[str, str] | None = None,
                 navigation: Navigation | None = None,
                 stiffness: Callable[[str, Any, Any, float], None] | None = None,
                 lock_timeout_s: float = 0.05, sensors: Sensors | None = None,
                 sensor_sources: Sequence[str] = DEFAULT_SENSOR_SOURCES,
                 sensor_age_max_s: float = 1.0,
                 step_on_arrival: Sequence[str] = ()) -> None:
        self.supervisor = supervisor
        self.clock = clock
        self.state_fn = state_fn
        self.lock = lock
        self.operator_sources = tuple(operator_sources)
        self.sources = dict(sources if sources is not None else DEFAULT_SOURCES)
        for name, kind in self.sources.items():
            if kind not in _KINDS:
                raise ValueError(f"source {name!r}: kind {kind!r} not one of {', '.join(_KINDS)}")
        for name in self.operator_sources:
            if self.sources.get(name) != "teleop":
                raise ValueError(f"operator source {name!r} must be a teleop source: an operator"
                                 " is never navigation or a policy")
        self.navigation = navigation
        self.stiffness = stiffness
        #: The runtime's world hold (``RobotRuntime.holds.hold``), None where there is none.
        self.world_hold: Callable[[Source, str, bool], None] | None = None
        # (source, arm, pos, quat): an EE target in the world by the whole body; (why): its end.
        self.world_reach: Callable[[Source, str, Any, Any], None] | None = None
        self.end_reach: Callable[[str], None] | None = None
        self.lock_timeout_s = lock_timeout_s
        self.sensors = sensors
        self.sensor_sources = tuple(sensor_sources)
        self.sensor_age_max_s = sensor_age_max_s
        # Subsystems whose accepted command, when it differs from the source's previous one, is
        # stepped at once (the supervisor's step for that subsystem alone, under the lock), so its
        # frames leave on arrival instead of at the subsystem loop's next tick (up to a period).
        self.step_on_arrival = frozenset(step_on_arrival)
        self._last_command: dict[tuple[str, str], Any] = {}
        self._seq = 0

    # -- helpers -------------------------------------------------------------------------------
    def source(self, name: str) -> Source:
        """The supervisor source a configured name maps to (refused for an unknown name)."""
        kind = self.sources.get(name)
        if kind is None:
            raise CommandError("api", "source", name,
                               f"not a configured source ({', '.join(sorted(self.sources))}; "
                               "api.teleop_sources / navigation_sources / policy_sources)")
        return _KINDS[kind]

    def subsystems(self) -> list[str]:
        names = self.supervisor.subsystems()
        return [*names, "nav"] if self.navigation is not None else names

    def stop_command(self, subsystem: str) -> Any:
        """The subsystem's own stop command (``Subsystem.stop_command()``)."""
        # The supervisor keeps its subsystems in a private table; it has no public accessor.
        return self.supervisor._subs[subsystem].sub.stop_command()

    def _locked(self, timeout_s: float | None = None) -> _Locked:
        return _Locked(self.lock, self.lock_timeout_s if timeout_s is None else timeout_s)

    def _operator(self, source_name: str, what: str) -> None:
        if source_name not in self.operator_sources:
            raise CommandError("supervisor", "source", source_name,
                               f"{what} only from an operator source (api.operator_sources = "
                               f"{', '.join(self.operator_sources)}); never a policy")

    # -- requests ------------------------------------------------------------------------------
    def submit(self, source_name: str, subsystem: str, command: Any) -> None:
        """Hand one command to the supervisor, stamped with the link's clock."""
        source = self.source(source_name)
        with self._locked():
            now = self.clock.now()
            self.supervisor.submit(source, subsystem, command, now)
            if subsystem in self.step_on_arrival:
                key = (source_name, subsystem)
                if self._last_command.get(key) != command:
                    self._last_command[key] = command
                    self.supervisor.step(now, only=subsystem)

    def navigate(self, source_name: str, kind: str, x_m: float, y_m: float, yaw_rad: float,
                 frame: str = "map") -> None:
        self.source(source_name)
        nav = self.navigation
        if nav is None:
            raise CommandError("nav", "navigation", kind, "no navigation running in this runtime")
        now = self.now()
        if kind == "navigate_to":
            nav.navigate_to(x_m, y_m, yaw_rad, now)
        else:
            nav.move_to(x_m, y_m, yaw_rad, frame, now)

    # -- sensor inputs -------------------------------------------------------------------------
    def sensor_source(self, name: str) -> None:
        """Refuse a sender that ``[api] sensor_sources`` does not name."""
        if name not in self.sensor_sources:
            raise CommandError("api", "source", name,
                               f"not a configured sensor source ({', '.join(self.sensor_sources)};"
                               " api.sensor_sources)")

    def _stamp(self, subsystem: str, age_s: float) -> float:
        if not 0.0 <= age_s <= self.sensor_age_max_s:
            raise CommandError(subsystem, "age_s", age_s,
                               f"must be in [0, {self.sensor_age_max_s:g}] s "
                               "(api.sensor_age_max_s)")
        return float(self.clock.now()) - age_s

    def _need_sensors(self, what: str) -> Sensors:
        if self.sensors is None:
            raise CommandError("nav", "navigation", what,
                               "no navigation running in this runtime to take it")
        return self.sensors

    def feed_slam(self, source_name: str, position_m: Any, quat_wxyz: Any, age_s: float,
                  ok: bool = True, loop_closure: bool = False) -> str:
        """A SLAM pose, stamped ``now - age_s``: the runtime's verdict."""
        self.sensor_source(source_name)
        q = _float_list(quat_wxyz)  # four numbers: plain floats beat numpy here
        norm = math.sqrt(sum([v * v for v in q]))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise CommandError("nav", "quat_wxyz", round(norm, 6),
                               f"must be a unit quaternion (norm within {QUAT_NORM_TOLERANCE:g}"
                               " of 1)")
        stamp = self._stamp("nav", age_s)
        sensors = self._need_sensors("slam_pose")
        return sensors.slam(_float_list(position_m), [v / norm for v in q], stamp, ok,
                            loop_closure)

    def feed_cloud(self, source_name: str, points_camera: Any, base_t_camera: Any,
                   age_s: float) -> None:
        """A depth cloud, stamped ``now - age_s``."""
        self.sensor_source(source_name)
        t = np.asarray(base_t_camera, dtype=np.float64)
        r = t[:3, :3]
        bottom = float(np.abs(t[3] - _BOTTOM).max())
        ortho = float(np.abs(r.T @ r - _EYE3).max())
        (a, b, c), (d, e, f), (g, h, i) = r.tolist()
        det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
        if max(bottom, ortho, abs(det - 1.0)) > RIGID_TOLERANCE:
            raise CommandError("nav", "base_t_camera", "4x4",
                               "must be a rigid transform (rotation orthonormal with det 1 "
                               f"within {RIGID_TOLERANCE:g}, last row 0 0 0 1)")
        stamp = self._stamp("nav", age_s)
        sensors = self._need_sensors("depth_cloud")
        sensors.cloud(points_camera, t, stamp)

    def cancel_navigation(self) -> None:
        if self.navigation is not None:
            self.navigation.cancel(self.now())

    def hold_world(self, source_name: str, arm: str, hold: bool) -> None:
        """Start (or end) holding ``arm``'s EE still in the world (the runtime's ``hold_world``
        hook: ``(source, arm, hold)``; refused where there is none)."""
        source = self.source(source_name)
        if self.world_hold is None:
            raise CommandError(arm, "hold", str(hold), "this runtime cannot hold an end effector "
                                                       "in the world (no world-hold hook)")
        self.world_hold(source, arm, hold)

    def reach_world(self, source_name: str, arm: str, pos: Any, quat: Any) -> None:
        """An EE target in the world reached by the whole body (the runtime's ``world_reach``
        hook; refused where there is none)."""
        source = self.source(source_name)
        if self.world_reach is None:
            raise CommandError(arm, "pos", "world", "this runtime cannot reach in the world with "
                                                    "the whole body (no whole-body hook)")
        self.world_reach(source, arm, pos, quat)

    def cancel_reach(self, why: str) -> None:
        if self.end_reach is not None:
            self.end_reach(why)

    def set_stiffness(self, source_name: str, arm: str, kp: Any, kd: Any) -> None:
        self.source(source_name)
        if self.stiffness is None:
            raise CommandError(arm, "stiffness", "kp/kd",
                               "this runtime takes no stiffness gains (no stiffness hook)")
        with self._locked():
            self.stiffness(arm, kp, kd, self.clock.now())

    def estop(self, reason: str) -> None:
        """E-stop every subsystem (waits longer for the lock than a command: it must land)."""
        with self._locked(max(1.0, self.lock_timeout_s)):
            self.supervisor.request_estop(reason, self.clock.now())

    def reset(self, source_name: str) -> None:
        """Clear the e-stop latch and latched faults: only for an operator source."""
        source = self.source(source_name)
        self._operator(source_name, "reset")
        with self._locked():
            self.supervisor.reset(self.clock.now(), source)

    def enable(self, source_name: str, subsystems: Sequence[str] = ()) -> None:
        """Enable subsystems (all when empty): only for an operator source."""
        self._operator(source_name, "enable")
        with self._locked():
            now = self.clock.now()
            names: list[str | None] = list(subsystems) or [None]
            for name in names:
                if name is not None and name not in self.supervisor.subsystems():
                    raise CommandError(name, "subsystem", name, "unknown subsystem (known: "
                                       f"{', '.join(self.supervisor.subsystems())})")
                self.supervisor.enable(name, now)

    def now(self) -> float:
        return self.clock.now()

    def state(self) -> RobotState:
        """The robot's state: the supervisor's view plus the runtime's measurements."""
        with self._locked():
            view = self._supervisor_view()
        return self._robot_state(view, self.state_fn())  # outside the lock: it takes its own

    def _supervisor_view(self) -> tuple[float, dict[str, SubsystemStatus], bool, str]:
        """(now, each subsystem's status, e-stop latched, its reason); with the lock held."""
        now = self.clock.now()
        sup = self.supervisor
        subs = {}
        # The supervisor's own table, read as subsystems() / state() / latched_reason() /
        # device_faults() read it, without a call and a dict copy each (100 Hz, under the lock).
        for name, s in sup._subs.items():
            faults = [f for fs in s.device_faults.values() for f in fs]
            subs[name] = SubsystemStatus(state=s.state._value_, latched=s.latched,
                                         faults=sorted(set(faults)) if faults else [])
        estopped = sup.estop.latched
        return now, subs, estopped, sup.estop.reason if estopped else ""

    def _robot_state(self, view: tuple[float, dict[str, SubsystemStatus], bool, str],
                     measured: Measured) -> RobotState:
        now, subs, estopped, reason = view
        if measured.nav is not None:
            subs["nav"] = SubsystemStatus(state=measured.nav.status)
        self._seq += 1
        return RobotState(stamp_s=now, seq=self._seq, estopped=estopped, estop_reason=reason,
                          subsystems=subs, lift=measured.lift, base=measured.base,
                          arms=measured.arms, grippers=measured.grippers, nav=measured.nav,
                          world_holds=measured.world_holds, reaching=measured.reaching)


def _float_list(values: Any) -> list[float]:
    """``[float(v) for v in values]``; a float64 array's ``tolist()`` (the same floats, without
    a numpy scalar per element)."""
    if type(values) is np.ndarray and values.dtype == np.float64 and values.ndim == 1:
        out: list[float] = values.tolist()
        return out
    return [float(v) for v in values]


class _Locked:
    def __init__(self, lock: LockLike, timeout_s: float) -> None:
        self.lock = lock
        self.timeout_s = timeout_s

    def __enter__(self) -> None:
        if not self.lock.acquire(timeout=self.timeout_s):
            raise BusyError(f"the runtime held its lock for more than {self.timeout_s:.3f} s "
                            "(api.reply_timeout_s): request refused, nothing sent")

    def __exit__(self, *exc: object) -> None:
        self.lock.release()


def measure_lift(driver: Any) -> Any:
    """The lift's measured state from a ``LiftDriver``'s telemetry (None before any)."""
    from yor_client.messages import LiftState

    tel = driver.telemetry
    if tel is None:
        return None
    return LiftState(height_m=float(tel.height_m), velocity_mps=float(tel.velocity_mps),
                     homed=bool(tel.homed), moving=tel.state in ("homing", "moving", "velocity"))
