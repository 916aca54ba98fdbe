"""The base's lift-height speed cap never uses stale lift telemetry: a silent lift counts as the top
(the lowest cap), like a lift that is not homed."""

from __future__ import annotations

import pytest
from supervisor_rig import make_rig

from yor_host.commands import Source
from yor_host.runtime.wiring import lift_height_of
from yor_host.safety.base import translation_cap


def test_stale_lift_telemetry_gives_the_lowest_base_cap() -> None:
    rig = make_rig(start_m=0.03)  # homed, at the bottom: the highest cap
    height = lift_height_of(rig.driver, clock=rig.sim.now)
    h = height()
    assert h is not None and h == pytest.approx(rig.cfg.lift.shoulder_height_min_m, abs=0.01)
    base = rig.cfg.base
    low = translation_cap(base, Source.TELEOP, h)
    top = translation_cap(base, Source.TELEOP, None)
    assert top.value < low.value  # the test means something: the caps differ
    # The lift goes silent (nothing serviced for longer than its telemetry timeout).
    rig.sim.sleep(rig.cfg.lift.telemetry_timeout_s + 0.05)
    assert height() is None
    assert translation_cap(base, Source.TELEOP, height()).value == top.value
    # Without a clock, the driver's newest service time judges it: fresh again once serviced.
    rig.tick()
    assert lift_height_of(rig.driver)() == pytest.approx(h, abs=0.005)
