"""The robot's wiring: every device's driver and subsystem under ONE supervisor, from the
configuration.

:func:`build_wiring` is the one place the robot is put together: the lift's subsystem over its
driver, the base's over the swerve driver, both arms' (:func:`yor_host.arm.setup.build_arm_parts`),
the grippers' when the gripper subsystem exists, and one supervisor over all of them
(:func:`yor_host.safety.session.build_supervisor`: the ``[safety]`` table, each subsystem at its
own control period, one e-stop for all). ``yor supervise`` runs it
(:class:`yor_host.runtime.robot.RobotRuntime`); the simulator's demos and fault matrices build
theirs with it too, so the robot and the simulator are wired the same way.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import can

from yor_host.arm.model import YorModel
from yor_host.arm.setup import SIDES, ArmParts, build_arm_parts
from yor_host.commands import Source
from yor_host.config import JointLimits, RobotConfig
from yor_host.hal.lift import LiftDriver
from yor_host.safety.arm import ArmSubsystem
from yor_host.safety.base import BaseDriver, BaseSubsystem
from yor_host.safety.lift import LiftSubsystem
from yor_host.safety.session import build_supervisor, lift_subsystem
from yor_host.safety.supervisor import Subsystem, Supervisor

log = logging.getLogger(__name__)

GRIPPER_MODULE = "yor_host.safety.gripper"


# -- the wiring ----------------------------------------------------------------------------------
class OffLockIO:
    """A subsystem whose device I/O is slow, with that I/O moved off the supervisor's lock.

    The grippers' Dynamixel transactions take milliseconds each (the SDK waits for each reply);
    done inside ``Supervisor.step`` they would hold the runtime's one lock and the arms' 200 Hz
    loop with it. Wrapped, the supervisor still decides everything under the lock (checks,
    limits, arbitration, watchdogs, the stop); what it decides is recorded, and :meth:`service`,
    on the subsystem's own loop thread and outside the lock, carries the latest decision to the
    inner subsystem (its ``send`` / ``send_stop`` / ``clear_faults``) and collects its feedback
    for the next step. A decision reaches the device within one period of that loop; feedback
    keeps its read time as its arrival (the supervisor judges its age from then).
    """

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name: str = inner.name
        self.devices: tuple[str, ...] = tuple(inner.devices)
        self.feedback_timeout_s: float = inner.feedback_timeout_s
        self._io = threading.Lock()
        self._decision: tuple[str, Any, bool] | None = None
        self._clear = False
        self._samples: list[Any] = []

    def __getattr__(self, name: str) -> Any:  # state, errors, driver, poll_period_s, ...
        return getattr(self.inner, name)

    # Subsystem protocol (under the supervisor's lock): no device I/O here.
    def check(self, command: Any) -> None:
        self.inner.check(command)

    def limit(self, command: Any, now_s: float, dt_s: float, from_rest: bool,
              source: Source) -> tuple[Any, list[Any]]:
        out: tuple[Any, list[Any]] = self.inner.limit(command, now_s, dt_s, from_rest, source)
        return out

    def stop_command(self) -> Any:
        return self.inner.stop_command()

    def send(self, command: Any, now_s: float) -> None:
        with self._io:
            self._decision = ("send", command, False)

    def send_stop(self, now_s: float, hard: bool = False) -> Any:
        with self._io:
            self._decision = ("stop", None, hard)
        return self.inner.stop_command()

    def poll_feedback(self, now_s: float) -> list[Any]:
        with self._io:
            out, self._samples = self._samples, []
        return out

    def clear_faults(self, now_s: float) -> None:
        with self._io:
            self._clear = True

    def enable_blocker(self) -> str:
        blocker: str = self.inner.enable_blocker()
        return blocker

    # The subsystem's own thread, outside the supervisor's lock.
    def service(self, now_s: float) -> None:
        with self._io:
            decision, clear = self._decision, self._clear
            self._clear = False
        if clear:
            self.inner.clear_faults(now_s)
        if decision is not None:
            kind, command, hard = decision
            if kind == "send":
                self.inner.send(command, now_s)
            else:
                self.inner.send_stop(now_s, hard)
        samples = list(self.inner.poll_feedback(now_s))
        if samples:
            with self._io:
                self._samples.extend(samples)


def lift_height_of(driver: LiftDriver | None, clock: Callable[[], float] | None = None
                   ) -> Callable[[], float | None]:
    """The lift's measured shoulder height for the base's height-dependent cap: None (the cap
    then counts the lift at its top: the lowest cap) until homed and whenever the telemetry is
    older than ``lift.telemetry_timeout_s`` by ``clock`` (default: the driver's newest service
    time), so a silent lift never leaves the base on the cap of a low height."""
    def height() -> float | None:
        if driver is None:
            return None
        tel = driver.telemetry
        if tel is None or not tel.homed:
            return None
        now = clock() if clock is not None else driver.now_s
        return None if driver.is_stale(now) else tel.height_m
    return height


def lift_travel_of(cfg: RobotConfig, driver: LiftDriver | None) -> Callable[[], float]:
    """The lift's travel above its bottom for the arms' collision checks; 0 (the bottom, where
    the arms come closest to the base) while unknown."""
    height = lift_height_of(driver)

    def travel() -> float:
        h = height()
        return 0.0 if h is None else max(0.0, h - cfg.lift.shoulder_height_min_m)
    return travel


@dataclass
class RobotWiring:
    """Drivers, subsystems and the one supervisor over them (see the module docstring)."""

    cfg: RobotConfig
    supervisor: Supervisor
    lift_driver: LiftDriver | None = None
    lift: LiftSubsystem | None = None
    base_driver: BaseDriver | None = None
    base: BaseSubsystem | None = None
    arm_drivers: dict[str, Any] = field(default_factory=dict)  # side -> PiperDriver
    arms: dict[str, ArmSubsystem] = field(default_factory=dict)  # side -> subsystem
    arm_limits: JointLimits | None = None
    arm_model: YorModel | None = None
    grippers: dict[str, Any] = field(default_factory=dict)  # side -> gripper subsystem
    gripper_bus: Any = None  # yor_host.hal.gripper.GripperBus (both grippers' U2D2)
    gripper_note: str = ""

    @property
    def subsystems(self) -> list[Subsystem]:
        out: list[Subsystem] = []
        if self.lift is not None:
            out.append(self.lift)
        if self.base is not None:
            out.append(self.base)
        out += [self.arms[s] for s in SIDES if s in self.arms]
        out += [self.grippers[s] for s in SIDES if s in self.grippers]
        return out


def gripper_builder() -> tuple[Callable[..., Any] | None, str]:
    """The gripper subsystems' builder when :mod:`yor_host.safety.gripper` exists (and says why
    not otherwise): ``build_grippers(arms, port, clock=...) -> (bus, {"gripper_left": sub,
    "gripper_right": sub})``."""
    if importlib.util.find_spec(GRIPPER_MODULE) is None:
        return None, f"{GRIPPER_MODULE} not present: grippers not supervised"
    mod = importlib.import_module(GRIPPER_MODULE)
    fn = getattr(mod, "build_grippers", None)
    if not callable(fn):
        return None, f"{GRIPPER_MODULE} has no build_grippers(cfg, port): grippers not wired"
    return fn, ""


def build_wiring(cfg: RobotConfig, *, lift_driver: LiftDriver | None = None,
                 base_driver: BaseDriver | None = None,
                 arm_buses: Mapping[str, can.BusABC] | None = None,
                 arm_model: YorModel | None = None, arm_limits: JointLimits | None = None,
                 lift_height_m: Callable[[], float | None] | None = None,
                 lift_travel_m: Callable[[], float] | None = None,
                 gripper_port: str | None = None,
                 gripper_clock: Callable[[], float] | None = None,
                 grippers_off_lock: bool = False,
                 clock: Callable[[], float] | None = None) -> RobotWiring:
    """The robot's subsystems over the given drivers / buses (absent ones are left out) and ONE
    supervisor over all of them. ``lift_height_m`` / ``lift_travel_m`` default to the lift
    driver's measurement (the base's cap and the arms' collision checks follow the lift), its age
    judged by ``clock`` (the runtime's; default the lift driver's newest service time)."""
    lift = lift_subsystem(cfg, lift_driver) if lift_driver is not None else None
    height = lift_height_m or lift_height_of(lift_driver, clock)
    travel = lift_travel_m or lift_travel_of(cfg, lift_driver)
    base = (BaseSubsystem(cfg.base, base_driver, height, (cfg.lift.shoulder_height_min_m,
                                                          cfg.lift.shoulder_height_max_m))
            if base_driver is not None else None)
    parts: ArmParts | None = None
    model = None
    if arm_buses:
        model = arm_model or YorModel.load(collision_margin_m=cfg.arms.self_collision_margin_m)
        parts = build_arm_parts(cfg.arms, model, arm_buses, travel, arm_limits)
    grippers: dict[str, Any] = {}
    gbus = None
    note = ""
    if gripper_port is not None:
        fn, note = gripper_builder()
        if fn is not None:
            gbus, subs = fn(cfg.arms, gripper_port, clock=gripper_clock)
            grippers = {name.removeprefix("gripper_"): OffLockIO(sub) if grippers_off_lock
                        else sub for name, sub in subs.items()}
    wiring = RobotWiring(cfg, build_supervisor(cfg, []), lift_driver, lift, base_driver, base,
                         dict(parts.drivers) if parts else {}, dict(parts.subs) if parts else {},
                         parts.limits if parts else None, model, grippers, gbus, note)
    wiring.supervisor = build_supervisor(cfg, wiring.subsystems)
    return wiring


