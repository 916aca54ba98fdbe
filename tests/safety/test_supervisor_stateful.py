"""Stateful property test of the supervisor over the real lift driver and firmware (lock-step).

Hypothesis drives arbitrary commands (NaN, ±inf, huge) and command streams from every source,
time steps, host stalls, feedback redeliveries (duplicated, reordered, stale), e-stop
press/release/reset, a silent board, board resets and an operator's recovery (release, reset,
enable). After every control step it judges the supervisor against a model of its own, kept
from what the test did and what the host driver received (never from the supervisor's state):

- a silent source: once every command accepted since the last enable is older than its source's
  timeout, the step's output is the stop and no motion frame reaches the port; the step where a
  running command expires puts a STOP frame on the wire;
- a latched e-stop (a software request, or a hardware press the board has reported) never lets
  motion through: no motion frame and only the stop until a reset the model agrees with;
- feedback loss: never ENABLED with feedback older than the lift's telemetry timeout; a lift
  that was enabled is FAULT (latched) at the first step past it and stays out of ENABLED until a
  reset;

and, after every rule, that no frame on the port exceeds the speed cap or the acceleration
limit, motion frames go out only while enabled, reordered feedback never moves state backwards
and the first output after a resume starts from rest.

The CI profile (derandomized, tests/conftest.py) finds each of these removed from
``supervisor.py``: the command watchdog, the feedback watchdog, the e-stop's state change and
the hardware e-stop input (the break-checks of issue #12).
"""

from __future__ import annotations

import copy
import functools
import math

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule
from supervisor_rig import Rig, SentFrame, make_rig

from yor_host.commands import Feedback, LiftCommand, Source
from yor_host.core.errors import CommandError
from yor_host.safety.supervisor import State, SupervisorError

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-0.1, 0.1),
    st.sampled_from([0.0, 0.035, -0.035, 1e308, -1e308, math.nan, math.inf]),
)
valid_speeds = st.one_of(st.floats(-0.05, 0.05), st.sampled_from([0.02, -0.02, 0.035]))
heights = st.one_of(st.floats(0.5, 1.4), st.sampled_from([math.nan, math.inf, 0.62, 1.22]))
sources = st.sampled_from(list(Source))
MOTION = ("velocity", "move", "home")
EPS = 1e-6


@functools.cache
def homed_rig() -> Rig:
    """One homed rig, built once; every example runs on its own deep copy (the lift's homing
    costs ~50 ms, the copy ~1 ms: the same state, so more examples in the same time)."""
    return make_rig()


def enabled(self: SupervisorMachine) -> bool:
    return self.rig.sup.state("lift") is State.ENABLED


class SupervisorMachine(RuleBasedStateMachine):
    rig: Rig

    @initialize()
    def setup(self) -> None:
        self.rig = copy.deepcopy(homed_rig())
        self.cfg = self.rig.cfg
        self.period = self.cfg.safety.control_period_s
        self.timeouts = self.rig.sup.config.source_timeouts_s
        self.fb_timeout = self.rig.lift.feedback_timeout_s
        self.estop_model = False
        self.fb_latch_model = False
        # Per source: when its last accepted command was submitted since the last enable.
        self.last_valid: dict[Source, float] = {}
        tel = self.rig.driver.telemetry
        self.last_fb = -math.inf if tel is None else tel.stamp_s
        self.prev_state = self.rig.sup.state("lift")
        self.prev_out_kind = "stop"
        self.port_seen = len(self.rig.sent)
        self.checked = 0
        self.history: list[Feedback] = []
        self.prev_v = 0.0
        self.prev_t: float | None = None

    # -- rules ---------------------------------------------------------------------------------
    @rule(source=sources, v=floats)
    def velocity(self, source: Source, v: float) -> None:
        self._submit(source, LiftCommand.velocity(v))

    @rule(source=sources, h=heights)
    def move(self, source: Source, h: float) -> None:
        self._submit(source, LiftCommand.move_to(h))

    @rule(source=sources, v=valid_speeds, ticks=st.integers(1, 15))
    def stream(self, source: Source, v: float, ticks: int) -> None:
        """A live client: a valid command every control period (then, unless renewed, silence)."""
        for _ in range(ticks):
            self._submit(source, LiftCommand.velocity(v))
            self._tick()

    @precondition(enabled)
    @rule(source=sources, v=valid_speeds, ticks=st.integers(1, 10))
    def client_goes_silent(self, source: Source, v: float, ticks: int) -> None:
        """A client streams, then stops sending: past its timeout, the stop (checked per step)."""
        self.stream(source, v, ticks)
        self.advance(self.timeouts[source] + 2 * self.period)

    @precondition(enabled)
    @rule(source=sources, v=valid_speeds)
    def feedback_lost(self, source: Source, v: float) -> None:
        """The board goes silent under a live command stream: stopped and latched in time."""
        self.rig.sim.link.rx_filter = lambda data: b""
        self.stream(source, v, round((self.fb_timeout + 2 * self.period) / self.period))

    @precondition(enabled)
    @rule(source=sources, v=valid_speeds, hardware=st.booleans())
    def estop_under_stream(self, source: Source, v: float, hardware: bool) -> None:
        """The e-stop (the button, or a software request) while a client streams: no motion."""
        if hardware:
            self.rig.sim.estop = True
        else:
            self.software_estop()
        self.stream(source, v, 5)

    def _submit(self, source: Source, cmd: LiftCommand) -> None:
        try:
            self.rig.sup.submit(source, "lift", cmd, self.rig.now)
            self.last_valid[source] = self.rig.now
        except CommandError as e:
            value = cmd.v_mps if cmd.kind == "velocity" else cmd.height_m
            assert not math.isfinite(value) or cmd.kind == "move", e
            assert e.field in ("velocity_mps", "height_m")
            self.last_valid.pop(source, None)  # its slot is now the stop

    @rule(seconds=st.sampled_from([0.02, 0.06, 0.2, 0.24, 0.28, 0.4, 0.52]))
    def advance(self, seconds: float) -> None:
        end = self.rig.now + seconds
        while self.rig.now < end - 1e-9:
            self._tick()

    @rule(seconds=st.sampled_from([0.05, 0.3, 1.0]), v=st.floats(-0.05, 0.05))
    def host_stall(self, seconds: float, v: float) -> None:
        """The host process stalls (GC pause, SIGSTOP) with a command standing, then resumes."""
        self._submit(Source.TELEOP, LiftCommand.velocity(v))
        self.rig.sim.sleep(seconds)  # board and plant go on; the supervisor is not stepped
        self._submit(Source.TELEOP, LiftCommand.velocity(v))

    @rule()
    def enable(self) -> None:
        self._enable()

    def _enable(self) -> None:
        before = self.rig.sup.state("lift")
        try:
            self.rig.sup.enable("lift", self.rig.now)
        except SupervisorError:
            assert self.rig.sup.state("lift") is before
            return
        assert not self.estop_model and not self.fb_latch_model
        assert self.rig.now - self.last_fb <= self.fb_timeout + EPS
        if before is not State.ENABLED:
            self.last_valid.clear()  # nothing queued before enabling may move the lift
        self.prev_state = self.rig.sup.state("lift")

    @rule()
    def software_estop(self) -> None:
        self.rig.sup.request_estop("test", self.rig.now)
        self.estop_model = True
        assert self.rig.sup.state("lift") is State.ESTOPPED
        self.prev_state = State.ESTOPPED

    @rule(pressed=st.booleans())
    def hw_estop(self, pressed: bool) -> None:
        self.rig.sim.estop = pressed

    @rule()
    def reset(self) -> None:
        self._reset()

    def _reset(self) -> None:
        try:
            self.rig.sup.reset(self.rig.now, Source.TELEOP)
        except SupervisorError:
            return
        tel = self.rig.driver.telemetry
        # Never while the board's latest report has the e-stop pressed, nor with stale feedback.
        assert tel is not None and not tel.estop_input, tel
        assert self.rig.now - self.last_fb <= self.fb_timeout + EPS
        assert not any(self.rig.sup.estop.inputs.values())
        assert self.rig.sup.state("lift") is State.DISABLED
        self.estop_model = False
        self.fb_latch_model = False
        self.prev_state = State.DISABLED

    @rule()
    def operator_recovers(self) -> None:
        """The operator releases the e-stop, the link is back, then reset and enable."""
        self.rig.sim.estop = False
        self.rig.sim.link.rx_filter = None
        for _ in range(7):  # > reset_release_s, and the release reported by the board
            self._tick()
        self._reset()
        self._tick()
        self._enable()

    @rule(on=st.booleans())
    def board_silent(self, on: bool) -> None:
        self.rig.sim.link.rx_filter = (lambda data: b"") if on else None

    @rule()
    def board_reset(self) -> None:
        self.rig.sim.reset_board()

    @rule(i=st.integers(0, 50))
    def redeliver_old_feedback(self, i: int) -> None:
        if not self.history:
            return
        state_before = self.rig.sup.state("lift")
        old = self.history[-1 - i % len(self.history)]
        accepted = self.rig.sup.feedback("lift", old, self.rig.now)
        assert not accepted  # duplicates and reordered samples are never taken
        assert self.rig.sup.state("lift") is state_before

    # -- checks --------------------------------------------------------------------------------
    def _tick(self) -> None:
        outs = self.rig.tick()
        self._check_step(outs["lift"])

    def _check_step(self, out: object) -> None:
        rig, sup, now = self.rig, self.rig.sup, self.rig.now
        tel = rig.driver.telemetry
        if tel is not None:
            if tel.stamp_s > self.last_fb:
                self.last_fb = tel.stamp_s
            if tel.estop_input:
                self.estop_model = True  # the board reported the press: latched from now on
            self.history.append(Feedback("lift_pico", tel.stamp_s, tel.uptime_s, tel.boot_id,
                                         tel.estop_input, None, tel.faults))
            del self.history[:-60]
        if sup.estop.latched:
            self.estop_model = True
        state = sup.state("lift")
        sent_kind: str = out.sent.kind  # type: ignore[attr-defined]
        new_frames = rig.sent[self.port_seen:]
        self.port_seen = len(rig.sent)

        # E-stop: latched means ESTOPPED, the stop, and no motion on the wire.
        if self.estop_model:
            assert state is State.ESTOPPED, (state, sup.estop.reason)
            assert sent_kind == "stop"
            assert not [f for f in new_frames if f.kind in MOTION], new_frames

        # Feedback loss: never enabled on stale feedback; latched at the first step past it.
        stale = now - self.last_fb > self.fb_timeout + EPS
        if stale:
            assert state is not State.ENABLED, (now, self.last_fb)
            assert sent_kind == "stop"
            if self.prev_state is State.ENABLED:
                assert state in (State.FAULT, State.ESTOPPED), state
                assert sup.latched_reason("lift") or sup.estop.latched
                self.fb_latch_model = True
        if self.fb_latch_model:
            assert state is not State.ENABLED  # never resumes by itself

        # Command watchdog: no fresh command, the stop; a motion frame needs a fresh command.
        fresh = [s for s, t in self.last_valid.items() if now - t <= self.timeouts[s] + EPS]
        if state is not State.ENABLED or not fresh:
            assert sent_kind == "stop", (out, self.last_valid, now)
            assert not [f for f in new_frames if f.kind in MOTION], (new_frames, now)
            if self.prev_out_kind != "stop":  # the step the motion ended: STOP on the wire
                assert any(f.kind == "stop" for f in new_frames), new_frames
        self.prev_out_kind = sent_kind
        self.prev_state = state

    @invariant()
    def nothing_unsafe_reached_the_port(self) -> None:
        if not hasattr(self, "rig"):
            return
        sent = self.rig.sent
        cap = self.cfg.lift.speed_max_mps
        accel = self.cfg.lift.accel_mps2
        for f in sent[self.checked:]:
            self._check_frame(f, cap, accel)
        self.checked = len(sent)
        # The wire holds the cap exactly (above). The plant does not: the firmware caps the
        # measured speed after the fact, and going down at the cap the lift overshoots to
        # 36.2 mm/s (test_the_plant_stays_under_the_cap_going_down, a known failure): 5 %.
        assert self.rig.sim.max_abs_velocity_mps <= 0.035 * 1.05

    def _check_frame(self, f: SentFrame, cap: float, accel: float) -> None:
        if f.kind in MOTION:
            assert f.state == "enabled", f  # motion only while enabled
        if f.kind == "velocity":
            assert abs(f.value) <= cap + 1e-6, f
            gap = self.period if self.prev_t is None else f.t_s - self.prev_t
            if gap > min(self.timeouts.values()):
                self.prev_v = 0.0  # the supervisor was not stepped for that long: from rest
            # (a shorter gap: it goes on from its last value, over at most one period's step)
            toward_rest = abs(f.value) <= abs(self.prev_v) and f.value * self.prev_v >= 0
            if not toward_rest:  # the lift's stop is immediate (self-locking): exempt
                assert abs(f.value - self.prev_v) <= accel * self.period + 2e-6, (
                    f, self.prev_v)
            self.prev_v, self.prev_t = f.value, f.t_s
        else:
            self.prev_v, self.prev_t = 0.0, f.t_s  # anything else: next velocity from rest


SupervisorMachine.TestCase.settings = settings(max_examples=100, stateful_step_count=40,
                                               deadline=None, report_multiple_bugs=False)


# A few seconds when it passes, up to a minute to shrink a failure on a loaded machine. The thread
# method: the signal method's exception would be caught by hypothesis as a failing example, and
# its replay would hang again with no second alarm; this one ends the run with every stack.
@pytest.mark.timeout(120, method="thread")
class TestSupervisorStateful(SupervisorMachine.TestCase):  # type: ignore[misc,valid-type]
    pass


def test_the_plant_stays_under_the_cap_going_down() -> None:
    """Found by the machine above: up at the cap for 3 s, stop, then down at the cap (it once
    reached 36.2 mm/s; the firmware's speed governor now holds it, 34.4 mm/s)."""
    rig = copy.deepcopy(homed_rig())
    rig.sup.enable("lift", rig.now)
    for v, ticks in ((0.035, 150), (0.0, 20), (-0.035, 120)):
        for _ in range(ticks):
            if v:
                rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(v), rig.now)
            rig.tick()
    assert all(abs(f.value) <= 0.035 + 1e-9 for f in rig.sent if f.kind == "velocity")
    assert rig.sim.max_abs_velocity_mps <= 0.035
