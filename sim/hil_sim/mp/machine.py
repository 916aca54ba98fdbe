"""Simulated ``machine`` for the lift board: Pin, PWM, WDT, reset and friends, backed by ``simhw``.

MicroPython-compatible and importable by CPython; first on MICROPYPATH it shadows the unix port's
built-in ``machine`` (which has no Pin/PWM/WDT). Resets end the process: ``reset()`` and an expired
watchdog raise ``SystemExit(RESET_EXIT_CODE)`` (42), and the process supervisor
(``hil_sim.pico.EmulatedPico``) boots the "board" again. The watchdog is checked lazily, at the
next hardware access (feed, pin, PWM, state machine), not by a timer.
"""

import os

import simhw

RESET_EXIT_CODE = simhw.RESET_EXIT_CODE
PWRON_RESET = 1  # values as on the rp2 port
WDT_RESET = 3
WDT_MAX_MS = 8388  # ms, the RP2040 watchdog's longest timeout

_freq_hz = simhw.SYS_CLOCK_HZ
_reset_cause = WDT_RESET if simhw.take_reset_cause() == "wdt" else PWRON_RESET


class Pin:
    """A GPIO by number (``"LED"`` = 25). Levels come from ``simhw`` (the simulated wiring)."""

    IN = 0
    OUT = 1
    OPEN_DRAIN = 2
    ALT = 3
    PULL_UP = 1
    PULL_DOWN = 2
    IRQ_FALLING = 4
    IRQ_RISING = 8

    def __init__(self, id, mode: int = -1, pull: int = -1, *, value=None) -> None:
        if id == "LED":
            id = simhw.LED_PIN
        if not isinstance(id, int) or not 0 <= id <= 29:
            raise ValueError("invalid pin %r" % (id,))
        self._id = id
        self._mode = self.IN
        self._pull = 0
        self.init(mode, pull, value=value)

    def init(self, mode: int = -1, pull: int = -1, *, value=None) -> None:
        if mode != -1:
            if mode not in (self.IN, self.OUT, self.OPEN_DRAIN, self.ALT):
                raise ValueError("invalid pin mode %r" % (mode,))
            self._mode = mode
        if pull != -1:
            if pull not in (0, self.PULL_UP, self.PULL_DOWN, None):
                raise ValueError("invalid pull %r" % (pull,))
            self._pull = pull or 0
        if value is not None:
            simhw.pin_write(self._id, value)  # latch first, then drive: no glitch
        simhw.pin_config(self._id, self._mode, self._pull)

    def value(self, x=None):
        """Read the level (0/1), or set the output latch to *x*."""
        if x is None:
            return simhw.pin_read(self._id)
        simhw.pin_write(self._id, x)
        return None

    __call__ = value

    def on(self) -> None:
        simhw.pin_write(self._id, 1)

    def off(self) -> None:
        simhw.pin_write(self._id, 0)

    high = on
    low = off

    def toggle(self) -> None:
        simhw.pin_write(self._id, 1 - simhw.pin_read(self._id))

    def irq(self, handler=None, trigger=IRQ_FALLING | IRQ_RISING, hard=False):
        return None

    def __repr__(self) -> str:
        return "Pin(GPIO%d)" % self._id


class PWM:
    """PWM on a pin; slice = (gpio >> 1) & 7, channel A/B = gpio & 1, frequency shared per slice."""

    def __init__(self, pin: Pin, *, freq=None, duty_u16=None, duty_ns=None, invert=False) -> None:
        if not isinstance(pin, Pin):
            raise TypeError("PWM needs a machine.Pin, got %r" % (pin,))
        self._pin = pin._id
        self.init(freq=freq, duty_u16=duty_u16, duty_ns=duty_ns)

    def init(self, *, freq=None, duty_u16=None, duty_ns=None) -> None:
        if freq is not None:
            self.freq(freq)
        if duty_u16 is not None:
            self.duty_u16(duty_u16)
        if duty_ns is not None:
            self.duty_ns(duty_ns)

    def freq(self, value=None):
        """Get or set the slice frequency in Hz."""
        if value is None:
            return simhw.pwm_freq(self._pin)
        if not 8 <= value <= simhw.SYS_CLOCK_HZ // 2:
            raise ValueError("PWM freq %r Hz out of range" % (value,))
        simhw.pwm_config(self._pin, value)
        return None

    def duty_u16(self, value=None):
        """Get or set the duty cycle, 0..65535 (65535 = always high)."""
        if value is None:
            return simhw.pwm_duty(self._pin)
        if not isinstance(value, int) or not 0 <= value <= 65535:
            raise ValueError("duty_u16 must be 0..65535, got %r" % (value,))
        simhw.pwm_write(self._pin, value)
        return None

    def duty_ns(self, value=None):
        f = simhw.pwm_freq(self._pin) or 1
        if value is None:
            return simhw.pwm_duty(self._pin) * 1_000_000_000 // (65535 * f)
        self.duty_u16(min(65535, value * f * 65535 // 1_000_000_000))
        return None

    def deinit(self) -> None:
        simhw.pwm_write(self._pin, 0)


class WDT:
    """The hardware watchdog: once started it cannot be stopped; expiry resets the board."""

    def __init__(self, id: int = 0, timeout: int = 5000) -> None:
        if not 1 <= timeout <= WDT_MAX_MS:
            raise ValueError("WDT timeout %r ms outside 1..%d" % (timeout, WDT_MAX_MS))
        simhw.watchdog_start(timeout)

    def feed(self) -> None:
        simhw.watchdog_feed()


def reset() -> None:
    """Hard reset: the process exits with RESET_EXIT_CODE."""
    simhw.hard_reset("reset")


def soft_reset() -> None:
    simhw.hard_reset("reset")


def reset_cause() -> int:
    """WDT_RESET after a watchdog expiry (simhw's YOR_SIM_RESET_CAUSE_FILE), else PWRON_RESET."""
    return _reset_cause


def freq(hz=None):
    """Get or set the system clock in Hz (the setting is recorded only)."""
    global _freq_hz
    if hz is None:
        return _freq_hz
    _freq_hz = hz
    return None


def unique_id() -> bytes:
    """8-byte board id; ``YOR_SIM_UID`` (16 hex digits) overrides the default."""
    text = os.getenv("YOR_SIM_UID") or "e6614c311b7d5a2c"
    return bytes(int(text[i:i + 2], 16) for i in range(0, 16, 2))


def idle() -> None:
    return None


def disable_irq() -> int:
    return 0


def enable_irq(state: int = 0) -> None:
    return None
