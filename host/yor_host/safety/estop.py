"""The e-stop latch: software request or hardware input; cleared only by release then reset.

Like UR's and Stretch's runstop: once tripped it stays latched while any input is pressed, a reset
while pressed does nothing, and no command sequence clears it. Reset is edge-like: it clears the
latch once, after the inputs were seen released.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class EStopLatch:
    latched: bool = False
    reason: str = ""
    since_s: float = -math.inf
    _inputs: dict[str, bool] | None = None
    # Called with (latched, reason) whenever the latch trips or is cleared (the runtime persists
    # it, so a restart comes up latched); an exception in it never stops the latch.
    on_change: Callable[[bool, str], None] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        self._inputs = {}

    @property
    def inputs(self) -> dict[str, bool]:
        assert self._inputs is not None
        return self._inputs

    def set_input(self, name: str, pressed: bool, now_s: float) -> bool:
        """Update one hardware input (an e-stop loop read by a device). True when it tripped now."""
        self.inputs[name] = bool(pressed)
        if pressed and not self.latched:
            self._trip(f"e-stop input {name} pressed", now_s)
            return True
        return False

    def request(self, why: str, now_s: float) -> None:
        """Software e-stop (an operator's button, a client, a fault handler)."""
        if not self.latched:
            self._trip(f"software e-stop: {why}", now_s)

    def _trip(self, reason: str, now_s: float) -> None:
        self.latched = True
        self.reason = reason
        self.since_s = now_s
        self._changed()

    def _changed(self) -> None:
        if self.on_change is not None:
            try:
                self.on_change(self.latched, self.reason)
            except Exception:  # the latch itself must hold whatever the hook does
                import logging

                logging.getLogger(__name__).exception("e-stop latch: on_change failed")

    @property
    def any_pressed(self) -> bool:
        return any(self.inputs.values())

    def reset(self) -> tuple[bool, str]:
        """Clear the latch if every input is released. Returns (cleared, why not)."""
        if not self.latched:
            return True, ""
        pressed = sorted(n for n, p in self.inputs.items() if p)
        if pressed:
            return False, f"e-stop input still pressed: {', '.join(pressed)}; release it first"
        self.latched = False
        self.reason = ""
        self._changed()
        return True, ""
