"""``yor arms park``: park the arms on their rests and disable them, in real time, on the robot's
buses (or the simulator's: the bus URLs of ``yor sim``).

The host side is the one of :mod:`yor_host.arm.setup`, stepped every ``control_period_s``: wait
for fresh feedback, bring each arm up (MIT mode, motors enabled: an arm holds where it is), enable
it in the supervisor, stream ``ArmCommand.park()`` until it is seated and at rest on its rest,
then ``ArmCommand.disable_parked()`` (checked by the subsystem before the 0x471 frame goes out).
Whatever fails (no feedback, a latched fault, not seated in time) leaves the arm holding, motors
on: the session never disables an arm it has not parked.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import can

from yor_host.arm.model import YorModel
from yor_host.arm.setup import build_arms_host
from yor_host.commands import ARM_PARK, ArmCommand, Source
from yor_host.config import RobotConfig
from yor_host.core.errors import CommandError
from yor_host.safety.arm import require_parkable
from yor_host.safety.supervisor import SupervisorError

FEEDBACK_WAIT_S = 2.0
BRING_UP_S = 0.3
OFF_CONFIRM_S = 0.4  # the enabled bits arrive at 10 Hz


@dataclass
class ParkOutcome:
    side: str
    seated: bool
    park_time_s: float
    disabled: bool
    error: str = ""

    def to_dict(self) -> dict[str, object]:
        return {"side": self.side, "seated": self.seated,
                "park_time_s": None if math.isnan(self.park_time_s) else round(
                    self.park_time_s, 3),
                "disabled": self.disabled, "error": self.error}


def park_arms(cfg: RobotConfig, buses: Mapping[str, can.BusABC], *, timeout_s: float = 20.0,
              lift_travel_m: float = 0.0, say: Callable[[str], None] = lambda _s: None,
              clock: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep) -> list[ParkOutcome]:
    """Park and disable the arms on ``buses`` ("left" / "right" -> bus); see the module doc.
    ``lift_travel_m``: the lift's travel for the collision checks (0: the lowest, where the arms
    come closest to the base)."""
    arms = cfg.arms
    model = YorModel.load(collision_margin_m=arms.self_collision_margin_m)
    host = build_arms_host(cfg, model, buses, lambda: lift_travel_m)
    sides: Sequence[str] = list(host.drivers)
    period = arms.control_period_s
    t0 = clock()
    deadline = [t0]

    def now() -> float:
        return clock() - t0

    def step(commands: Mapping[str, ArmCommand]) -> None:
        t = now()
        for d in host.drivers.values():
            d.service(t)
        for s, c in commands.items():
            try:
                host.sup.submit(Source.TELEOP, f"arm_{s}", c, t)
            except CommandError as e:
                errors.setdefault(s, str(e))
        host.sup.step(t)
        deadline[0] += period
        sleep(max(0.0, deadline[0] - clock()))

    def spin(seconds: float, commands: Mapping[str, ArmCommand] | None = None) -> None:
        end = now() + seconds
        while now() < end:
            step(commands or {})

    errors: dict[str, str] = {}
    out = {s: ParkOutcome(s, False, math.nan, False) for s in sides}
    end = now() + FEEDBACK_WAIT_S
    while now() < end and any(d.is_stale(now(), arms.feedback_timeout_s)
                              for d in host.drivers.values()):
        step({})
    for s, d in host.drivers.items():
        if d.is_stale(now(), arms.feedback_timeout_s):
            errors[s] = (f"no fresh feedback from the {s} arm "
                         f"({', '.join(d.stale_groups(now(), arms.feedback_timeout_s))})")
    live = [s for s in sides if s not in errors]
    say(f"bringing up: {', '.join(live) or 'nothing'}")
    for s in live:
        host.drivers[s].set_mode_mit(now())
        host.drivers[s].enable(now())
    spin(BRING_UP_S)
    for s in live:
        try:
            host.sup.enable(f"arm_{s}", now())
            require_parkable(host.sup, f"arm_{s}")
        except SupervisorError as e:
            errors[s] = str(e)
    live = [s for s in live if s not in errors]
    say(f"parking: {', '.join(live) or 'nothing'}")
    start = now()
    seated: dict[str, float] = {}
    while now() - start < timeout_s and len(seated) < len(live):
        step({s: ARM_PARK for s in live if s not in errors})
        for s in live:
            # A latched fault or the e-stop ends this arm's park at once, named as the cause.
            stop = host.sup.latched_reason(f"arm_{s}") or (
                host.sup.estop.reason if host.sup.estop.latched else "")
            if s not in seated and s not in errors and stop:
                errors[s] = (f"stopped before it was seated: {stop}; the arm holds: remove the "
                             "cause, then run yor arms park again")
            if s not in seated and s not in errors and not host.subs[s].disable_blocker(now()):
                seated[s] = now() - start
        live = [s for s in live if s not in errors]
    for s in live:
        if s not in seated:
            errors[s] = (f"not seated on its rest within {timeout_s:.1f} s: "
                         f"{host.subs[s].disable_blocker(now())}; the arm holds")
    ready = [s for s in live if s in seated]
    step({s: ArmCommand.disable_parked() for s in ready})
    for s in ready:
        host.sup.disable(f"arm_{s}", now())
    spin(OFF_CONFIRM_S)
    for s in sides:
        o = out[s]
        o.seated = s in seated
        o.park_time_s = seated.get(s, math.nan)
        o.disabled = host.subs[s].powered_off and not host.drivers[s].state.any_enabled
        o.error = errors.get(s, "" if o.disabled else "disable not confirmed by the arm")
        say(f"{s}: " + (f"parked in {o.park_time_s:.2f} s and disabled" if o.disabled
                        else f"NOT disabled: {o.error}"))
    # An arm not disabled keeps holding: the PiPER keeps applying its newest MIT command (the
    # hold) after this process ends.
    return [out[s] for s in sides]
