"""Supervisor rules the other tests leave out (found by mutation testing, scripts/mutation.py): a
device's own fault latches the subsystem naming the device and the faults; samples still in
flight when a reset asked the device to clear get one grace period, and only that; refusals
name what was refused (the request a backwards clock stopped, the unknown subsystem, the Python
error of a malformed command: the arms on their emulated PiPERs, ``hil_sim.arms_demo``).

Otherwise a real lift subsystem and host driver on a lock-step simulated Pico that is never
stepped: the feedback is handed to the supervisor sample by sample, so each sample's time and
faults are exactly the test's."""

from __future__ import annotations

import pytest

from hil_sim.lockstep import LiftLockstep
from yor_host.commands import LIFT_STOP, ArmCommand, Feedback, LiftCommand, Source
from yor_host.config import load_config
from yor_host.core.errors import CommandError
from yor_host.hal.lift import LiftDriver
from yor_host.safety.lift import LiftSubsystem
from yor_host.safety.session import supervisor_config
from yor_host.safety.supervisor import CLOCK_RULE, State, Supervisor, SupervisorError

BOOT = 7


class Lift:
    """One supervised lift; ``sample`` hands the supervisor one feedback sample at ``t``."""

    def __init__(self) -> None:
        cfg = load_config()
        self.sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
        driver = LiftDriver(cfg.lift, open_transport=self.sim.link.host_end)
        self.sub = LiftSubsystem(cfg.lift, driver, cfg.safety.serial_bad_frames_per_s_max)
        self.sup = Supervisor([self.sub], supervisor_config(cfg))
        self.stamp = 0

    def sample(self, t: float, faults: tuple[str, ...] = ()) -> bool:
        self.stamp += 1
        fb = Feedback("lift_pico", t, float(self.stamp), boot_id=BOOT, faults=faults)
        return self.sup.feedback("lift", fb, t)


def enabled_lift(t: float = 10.0) -> Lift:
    lift = Lift()
    assert lift.sample(t)
    lift.sup.enable("lift", t)
    assert lift.sup.state("lift") is State.ENABLED
    return lift


def test_a_device_fault_latches_the_subsystem_naming_the_device_and_every_fault() -> None:
    lift = enabled_lift()
    lift.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.01), 10.02)
    assert lift.sup.step(10.02)["lift"].source is Source.TELEOP
    assert lift.sample(10.04, faults=("overcurrent", "encoder"))
    why = "lift_pico reports overcurrent, encoder"
    assert lift.sup.state("lift") is State.FAULT
    assert lift.sup.latched_reason("lift") == why
    assert (lift.sup.transitions[-1].new, lift.sup.transitions[-1].reason) == (State.FAULT, why)
    assert (10.04, "lift", f"latched: {why}") in lift.sup.events
    out = lift.sup.step(10.06)["lift"]
    assert out.sent == LIFT_STOP and out.stopped_because == why  # the queued command is gone
    with pytest.raises(SupervisorError) as err:
        lift.sup.enable("lift", 10.08)
    assert str(err.value) == f"lift: cannot enable: fault latched ({why}); reset"


def test_faults_in_flight_after_a_reset_get_one_grace_period_then_latch_again() -> None:
    lift = enabled_lift()
    assert lift.sample(10.04, faults=("overcurrent",))
    assert lift.sup.state("lift") is State.FAULT
    lift.sup.reset(10.1, Source.TELEOP)
    assert (lift.sup.state("lift"), lift.sup.latched_reason("lift")) == (State.DISABLED, "")
    timeout = lift.sub.feedback_timeout_s
    # Samples sent before the device saw the clear still carry its old fault: within two
    # feedback timeouts of the reset they are recorded, not latched, and enabling is allowed.
    for t in (10.12, 10.1 + timeout, 10.1 + 1.9 * timeout):
        assert lift.sample(t, faults=("overcurrent",))
        assert lift.sup.latched_reason("lift") == "", t
        assert lift.sup.device_faults("lift") == {"lift_pico": ("overcurrent",)}
    assert lift.sup.state("lift") is State.DISABLED
    # A device still reporting the fault after the grace period has not cleared it: latched.
    late = 10.1 + 2.2 * timeout
    assert lift.sample(late, faults=("overcurrent",))
    assert lift.sup.state("lift") is State.FAULT
    assert lift.sup.latched_reason("lift") == "lift_pico reports overcurrent"


@pytest.mark.parametrize("request_name", ["enable", "reset", "step"])
def test_a_request_at_an_earlier_time_is_refused_naming_the_request_and_the_rule(
        request_name: str) -> None:
    lift = enabled_lift()
    lift.sup.step(10.5)
    with pytest.raises(SupervisorError) as err:
        if request_name == "enable":
            lift.sup.enable("lift", 10.25)
        elif request_name == "reset":
            lift.sup.reset(10.25, Source.TELEOP)
        else:
            lift.sup.step(10.25)
    assert str(err.value) == (
        f"{request_name} refused: now = 10.25 s is earlier than the last time seen, "
        f"10.500000 s ({CLOCK_RULE}); every subsystem stopped")
    assert lift.sup.events[-1] == (
        10.5, "supervisor",
        f"refused {request_name} at 10.25 s: earlier than 10.500000 s ({CLOCK_RULE})")


def test_a_command_for_an_unknown_subsystem_is_refused_naming_the_known_ones() -> None:
    lift = enabled_lift()
    lift.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.01), 10.02)
    with pytest.raises(CommandError) as err:
        lift.sup.submit(Source.TELEOP, "elevator", LiftCommand.velocity(0.01), 10.03)
    e = err.value
    assert (e.subsystem, e.field, e.value) == ("elevator", "subsystem", "elevator")
    assert e.limit == "unknown subsystem (known: lift)"
    assert lift.sup.step(10.04)["lift"].source is Source.TELEOP  # the lift's command untouched


def test_a_malformed_command_is_refused_naming_the_python_error_and_the_arm_holds() -> None:
    # A malformed command the arm's check did not foresee (q is not a sequence): the Python
    # error it raised is named in the refusal, and the source's slot becomes the arm's hold.
    from hil_sim.arms_demo import ArmsSim

    sim = ArmsSim()
    try:
        sim.bring_up()
        bad = ArmCommand("joint", q=5)  # type: ignore[arg-type]
        with pytest.raises(CommandError) as err:
            sim.sup.submit(Source.TELEOP, "arm_left", bad, sim.t)
        e = err.value
        assert (e.subsystem, e.field, e.value) == ("arm_left", "command", bad)
        assert e.limit == "malformed (TypeError: object of type 'int' has no len())"
        out = sim.sup.step(sim.t + sim.period, only="arm_left")["arm_left"]
        assert out.sent == ArmCommand("hold") and out.stopped_because == "stop requested"
    finally:
        sim.close()
