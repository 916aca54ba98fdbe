"""Stateful property test of the supervisor over the real lift driver and firmware (lock-step).

Hypothesis drives arbitrary commands (NaN, ±inf, huge), time steps, feedback redeliveries
(duplicated, reordered, stale), e-stop press/release/reset and injected faults; after every step
it checks what actually reached the serial port and the supervisor's state:
no output exceeds a cap; a command or feedback timeout gives the stop within the stated time; the
e-stop stays latched until release + reset; reordered feedback never moves state backwards; the
first output after a resume starts from rest.
"""

from __future__ import annotations

import math

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule
from supervisor_rig import Rig, make_rig

from yor_host.commands import Feedback, LiftCommand, Source
from yor_host.core.errors import CommandError
from yor_host.safety.supervisor import State, SupervisorError

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-0.1, 0.1),
    st.sampled_from([0.0, 0.035, -0.035, 1e308, -1e308, math.nan, math.inf]),
)
heights = st.one_of(st.floats(0.5, 1.4), st.sampled_from([math.nan, math.inf, 0.62, 1.22]))
sources = st.sampled_from(list(Source))
EPS = 1e-6


class SupervisorMachine(RuleBasedStateMachine):
    rig: Rig

    @initialize()
    def setup(self) -> None:
        self.rig = make_rig()
        self.cfg = self.rig.cfg
        self.period = self.cfg.safety.control_period_s
        self.timeouts = self.rig.sup.config.source_timeouts_s
        self.estop_model = False
        self.last_valid: dict[Source, float] = {}
        self.checked = 0
        self.history: list[Feedback] = []
        self.hw_pressed = False
        self.prev_v = 0.0
        self.prev_t: float | None = None

    # -- rules ---------------------------------------------------------------------------------
    @rule(source=sources, v=floats)
    def velocity(self, source: Source, v: float) -> None:
        self._submit(source, LiftCommand.velocity(v))

    @rule(source=sources, h=heights)
    def move(self, source: Source, h: float) -> None:
        self._submit(source, LiftCommand.move_to(h))

    def _submit(self, source: Source, cmd: LiftCommand) -> None:
        try:
            self.rig.sup.submit(source, "lift", cmd, self.rig.now)
            self.last_valid[source] = self.rig.now
        except CommandError as e:
            value = cmd.v_mps if cmd.kind == "velocity" else cmd.height_m
            assert not math.isfinite(value) or cmd.kind == "move", e
            assert e.field in ("velocity_mps", "height_m")
            self.last_valid.pop(source, None)  # its slot is now the stop

    @rule(seconds=st.sampled_from([0.02, 0.06, 0.2, 0.4]))
    def advance(self, seconds: float) -> None:
        end = self.rig.now + seconds
        while self.rig.now < end - 1e-9:
            outs = self.rig.tick()
            self._check_step(outs["lift"])

    @rule(seconds=st.sampled_from([0.05, 0.3, 1.0]), v=st.floats(-0.05, 0.05))
    def host_stall(self, seconds: float, v: float) -> None:
        """The host process stalls (GC pause, SIGSTOP) with a command standing, then resumes."""
        self._submit(Source.TELEOP, LiftCommand.velocity(v))
        self.rig.sim.sleep(seconds)  # board and plant go on; the supervisor is not stepped
        self._submit(Source.TELEOP, LiftCommand.velocity(v))

    @rule()
    def enable(self) -> None:
        try:
            self.rig.sup.enable("lift", self.rig.now)
        except SupervisorError:
            pass

    @rule()
    def software_estop(self) -> None:
        self.rig.sup.request_estop("test", self.rig.now)
        self.estop_model = True

    @rule()
    def press_hw_estop(self) -> None:
        self.rig.sim.estop = True
        self.hw_pressed = True

    @rule()
    def release_hw_estop(self) -> None:
        self.rig.sim.estop = False
        self.hw_pressed = False

    @rule()
    def reset(self) -> None:
        try:
            self.rig.sup.reset(self.rig.now, Source.TELEOP)
            cleared = True
        except SupervisorError:
            cleared = False
        if cleared:
            assert not any(self.rig.sup.estop.inputs.values())
            self.estop_model = False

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
    def _check_step(self, out: object) -> None:
        tel = self.rig.driver.telemetry
        if tel is not None:
            self.history.append(Feedback("lift_pico", tel.stamp_s, tel.uptime_s, tel.boot_id,
                                         tel.estop_input, None, tel.faults))
            del self.history[:-60]
        sup = self.rig.sup
        if sup.estop.latched:
            self.estop_model = True
        state = sup.state("lift")
        if self.estop_model:
            assert state is State.ESTOPPED
        now = self.rig.now
        if state is State.ENABLED:
            fresh = [s for s, t in self.last_valid.items()
                     if now - t <= self.timeouts[s] + EPS]
            if not fresh:
                assert out.sent.kind == "stop", (out, self.last_valid, now)  # type: ignore[attr-defined]
        else:
            assert out.sent.kind == "stop"  # type: ignore[attr-defined]

    @invariant()
    def nothing_unsafe_reached_the_port(self) -> None:
        if not hasattr(self, "rig"):
            return
        sent = self.rig.sent
        cap = self.cfg.lift.speed_max_mps
        accel = self.cfg.lift.accel_mps2
        for f in sent[self.checked:]:
            if f.kind in ("velocity", "move", "home"):
                assert f.state == "enabled", f  # motion only while enabled
            if f.kind == "velocity":
                assert abs(f.value) <= cap + 1e-6, f
                gap = self.period if self.prev_t is None else f.t_s - self.prev_t
                if gap > 1.5 * self.period:
                    self.prev_v = 0.0  # a pause in the stream: the supervisor restarts from rest
                toward_rest = abs(f.value) <= abs(self.prev_v) and f.value * self.prev_v >= 0
                if not toward_rest:  # the lift's stop is immediate (self-locking): exempt
                    assert abs(f.value - self.prev_v) <= accel * self.period + 2e-6, (
                        f, self.prev_v)
                self.prev_v, self.prev_t = f.value, f.t_s
            else:
                self.prev_v, self.prev_t = 0.0, f.t_s  # anything else: next velocity from rest
        self.checked = len(sent)
        assert self.rig.sim.max_abs_velocity_mps <= 0.035 + 1e-9


SupervisorMachine.TestCase.settings = settings(max_examples=100, stateful_step_count=40,
                                               deadline=None)
TestSupervisorStateful = SupervisorMachine.TestCase
