"""The e-stop latch on its own (host/yor_host/safety/estop.py): its reset refuses while any input
is pressed, naming every pressed input, and a cleared reset says nothing (found by mutation
testing, scripts/mutation.py). The supervisor checks the inputs before it asks the latch; the
latch keeps its own check so that no other caller can lose a latch."""

from __future__ import annotations

from yor_host.safety.estop import EStopLatch


def test_the_latch_refuses_to_reset_while_inputs_are_pressed_naming_them() -> None:
    seen: list[tuple[bool, str]] = []
    latch = EStopLatch(on_change=lambda latched, why: seen.append((latched, why)))
    assert latch.reset() == (True, "")  # nothing latched: nothing to clear
    assert latch.set_input("lift_pico", True, 1.0)
    latch.set_input("base_gpio", True, 1.1)
    ok, why = latch.reset()
    assert not ok and latch.latched
    assert why == "e-stop input still pressed: base_gpio, lift_pico; release it first"
    latch.set_input("lift_pico", False, 2.0)
    assert latch.reset()[0] is False  # one still pressed
    latch.set_input("base_gpio", False, 2.1)
    assert latch.reset() == (True, "")
    assert not latch.latched and latch.reason == ""
    assert seen == [(True, "e-stop input lift_pico pressed"), (False, "")]
