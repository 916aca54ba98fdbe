"""A supervised session for one-shot tools (the CLI, the demo): drivers, supervisor, one clock.

Each ``tick`` services the drivers, re-submits the operator's standing command (the CLI is an
operator source: it must keep talking or the command watchdog stops the lift), and steps the
supervisor. Nothing reaches the lift driver except through ``Supervisor.step``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from yor_host.commands import LIFT_STOP, LiftCommand, Source
from yor_host.config import RobotConfig
from yor_host.core.clock import Clock
from yor_host.hal.lift import LiftDriver, LiftError
from yor_host.safety.lift import LiftSubsystem
from yor_host.safety.supervisor import (
    Output,
    Subsystem,
    Supervisor,
    SupervisorConfig,
    SupervisorError,
)


def supervisor_config(cfg: RobotConfig) -> SupervisorConfig:
    """The ``[safety]`` table as the supervisor's configuration, with each subsystem's own control
    period (the lift at ``safety.control_period_s``, the base at ``base.control_period_s``, the
    arms at ``arms.control_period_s``)."""
    s = cfg.safety
    return SupervisorConfig(
        source_timeouts_s={Source.TELEOP: s.teleop_timeout_s,
                           Source.NAVIGATION: s.navigation_timeout_s,
                           Source.POLICY: s.policy_timeout_s},
        takeover_hold_s=s.takeover_hold_s, min_supply_v=s.min_supply_v,
        control_period_s=s.control_period_s,
        control_periods_s=control_periods(cfg))


def control_periods(cfg: RobotConfig) -> dict[str, float]:
    """Each subsystem's control period [s], by the supervisor's subsystem names."""
    return {"lift": cfg.safety.control_period_s, "base": cfg.base.control_period_s,
            "arm_left": cfg.arms.control_period_s, "arm_right": cfg.arms.control_period_s}


def build_supervisor(cfg: RobotConfig, subsystems: Sequence[Subsystem]) -> Supervisor:
    """The one way a supervisor is made: over ``subsystems``, from ``[safety]`` (see
    :func:`supervisor_config`). The runtime (:mod:`yor_host.runtime.robot`) makes one for every
    subsystem of the robot; one-shot tools and the simulator make one over the few they use."""
    return Supervisor(subsystems, supervisor_config(cfg))


def lift_subsystem(cfg: RobotConfig, driver: LiftDriver) -> LiftSubsystem:
    """The lift's subsystem over its driver, with the ``[safety]`` serial-link limit."""
    return LiftSubsystem(cfg.lift, driver, cfg.safety.serial_bad_frames_per_s_max)


class SupervisedLift:
    """The lift driver behind a Supervisor, stepped on ``clock`` (real time or lock-step)."""

    def __init__(self, cfg: RobotConfig, driver: LiftDriver, clock: Clock,
                 source: Source = Source.TELEOP) -> None:
        self.cfg = cfg
        self.driver = driver
        self.clock = clock
        self.source = source
        self.lift = lift_subsystem(cfg, driver)
        self.supervisor = build_supervisor(cfg, [self.lift])
        self.period_s = cfg.safety.control_period_s
        self.command: LiftCommand = LIFT_STOP
        self.last_output: Output | None = None
        self.on_tick: list[Callable[[SupervisedLift], None]] = []

    def tick(self) -> None:
        now = self.clock.now()
        self.driver.service(now)
        self.supervisor.submit(self.source, "lift", self.command, now)
        self.last_output = self.supervisor.step(now)["lift"]
        for hook in self.on_tick:
            hook(self)
        self.clock.sleep(self.period_s)

    def spin(self, duration_s: float) -> None:
        end = self.clock.now() + duration_s
        while self.clock.now() < end:
            self.tick()

    def wait_until(self, pred: Callable[[], bool], timeout_s: float, what: str,
                   abort_when_stopped: bool = True) -> None:
        """Tick until ``pred()``; a refusal, a latched fault or the e-stop ends the wait early
        (unless ``abort_when_stopped`` is False: connecting and reporting status must work on a
        stopped robot)."""
        end = self.clock.now() + timeout_s
        while not pred():
            if abort_when_stopped:
                if self.lift.refusal:
                    raise LiftError(self.lift.refusal)
                latched = self.supervisor.latched_reason("lift")
                if latched:
                    raise LiftError(f"stopped: {latched}")
                if self.supervisor.estop.latched:
                    raise LiftError(f"stopped: {self.supervisor.estop.reason}")
            if self.clock.now() >= end:
                detail = f" ({self.driver.last_error})" if self.driver.last_error else ""
                raise LiftError(f"timed out after {timeout_s:.1f} s waiting for {what}{detail}")
            self.tick()

    def connect(self, timeout_s: float | None = None) -> None:
        """Handshake, parameters confirmed, fresh feedback; then enable the lift."""
        drv = self.driver
        t = timeout_s if timeout_s is not None else self.cfg.lift.handshake_timeout_s + 1.0
        self.wait_until(lambda: drv.ready and drv.telemetry is not None
                        and drv.telemetry.params_set
                        and drv.telemetry.param_hash == drv.expected_hash, t,
                        "the lift handshake and its parameter set", abort_when_stopped=False)
        self.tick()

    def enable(self) -> None:
        try:
            self.supervisor.enable("lift", self.clock.now())
        except SupervisorError as e:
            raise LiftError(str(e)) from e

    def run(self, command: LiftCommand) -> None:
        """Make ``command`` the standing operator command (re-submitted every tick)."""
        self.command = command

    def stop(self) -> None:
        self.command = LIFT_STOP

    def home(self, timeout_s: float | None = None) -> None:
        """Home through the supervisor and wait until this homing is done (default timeout: 1.5
        times the travel at homing speed, plus 5 s); the command stays HOME (``stop`` ends it).

        A lift homed before reports homed and idle until HOME reaches the board, so done needs
        this homing seen first: the state "homing", or homed cleared (HOME un-homes), after the
        command."""
        cfg = self.cfg.lift
        if timeout_s is None:
            timeout_s = cfg.travel_m / cfg.homing_speed_mps * 1.5 + 5.0
        self.run(LiftCommand.home())
        started = False

        def homed() -> bool:
            nonlocal started
            t = self.driver.telemetry
            if t is None:
                return False
            started = started or t.state == "homing" or not t.homed
            return started and t.homed and t.state == "idle"

        self.wait_until(homed, timeout_s, "homing")

    def telemetry_settled(self, height_m: float | None = None) -> bool:
        tel = self.driver.telemetry
        if tel is None or tel.state != "idle":
            return False
        if height_m is None:
            return True
        return tel.at_target and abs(tel.height_m - height_m) < 0.01
