"""The e-stop latch on its own (host/yor_host/safety/estop.py): its reset refuses while any input
is pressed, naming every pressed input, and a cleared reset says nothing; it keeps the time of
its first trip; a failing change hook is logged and never stops the latch (found by mutation
testing, scripts/mutation.py). The supervisor checks the inputs before it asks the latch; the
latch keeps its own check so that no other caller can lose a latch."""

from __future__ import annotations

import logging

import pytest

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


def test_the_latch_records_when_it_tripped_and_a_later_press_keeps_that_time() -> None:
    pressed = EStopLatch()
    assert pressed.set_input("lift_pico", True, 1.5)
    assert (pressed.latched, pressed.since_s) == (True, 1.5)
    assert not pressed.set_input("base_gpio", True, 2.0)  # already latched: not a new trip
    pressed.request("operator", 2.5)
    assert (pressed.since_s, pressed.reason) == (1.5, "e-stop input lift_pico pressed")
    requested = EStopLatch()
    requested.request("operator", 4.25)
    assert (requested.latched, requested.since_s) == (True, 4.25)
    assert requested.reason == "software e-stop: operator"


def test_a_failing_change_hook_is_logged_under_the_latchs_logger_and_the_latch_holds(
        caplog: pytest.LogCaptureFixture) -> None:
    def broken(latched: bool, why: str) -> None:
        raise OSError("disk full")  # e.g. the runtime could not persist the latch

    latch = EStopLatch(on_change=broken)
    with caplog.at_level(logging.ERROR, logger="yor_host.safety.estop"):
        latch.request("operator", 3.0)
    assert latch.latched and latch.since_s == 3.0
    failures = [r for r in caplog.records if r.name == "yor_host.safety.estop"]
    assert [r.getMessage() for r in failures] == ["e-stop latch: on_change failed"]
    exc_info = failures[0].exc_info
    assert isinstance(exc_info, tuple) and exc_info[0] is OSError  # with its traceback
    assert latch.reset() == (True, "")  # the hook fails again; the latch clears all the same
    assert not latch.latched
