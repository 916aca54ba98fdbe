"""The simulated board's one shared hardware state: pins, PWM, enables, watchdog and the lift plant.

MicroPython-compatible and importable by CPython. ``machine`` and ``rp2`` (simulated) call into
this module; the plant (``lift_plant.LiftPlant``) is advanced on wall time (``time.ticks_us``
deltas through ``time.ticks_diff``) whenever the board reads counts or changes the drive.

Environment, read at import:

- ``YOR_SIM_PLANT``: JSON object of plant parameter overrides; ``YOR_SIM_SEED``: int seed for the
  plant's ±20 % parameter variation.
- ``YOR_SIM_ESTOP``: ``1`` = e-stop loop open (pressed) at power-on; ``YOR_SIM_MAINT``: ``1`` =
  MAINT jumper fitted (GP9 held low).
- ``YOR_SIM_TRUTH_PATH``: if set, :func:`truth` is written there as JSON (atomically, at most every
  ``TRUTH_PERIOD_US``, and on reset) so the simulator process can follow the plant.
- ``YOR_SIM_CTRL_PATH``: if set, a JSON object ``{"estop_open": bool, "maint_held": bool}`` read at
  the same period: fault injection from the simulator process at run time.
- ``YOR_SIM_RESET_CAUSE_FILE``: if set, where a reset leaves its cause for the next boot's
  ``machine.reset_cause()``; ``YOR_SIM_RESET_CAUSE=wdt`` forces a watchdog cause instead.
- ``YOR_SIM_BOTTOM_SWITCH``: ``1`` = a bottom limit switch is wired to GP10 (normally open to
  GND, closed within BOTTOM_SWITCH_M of the bottom); otherwise GP10 reads its pull-up.
- ``YOR_SIM_WDT_EXACT``: ``1`` = the watchdog resets after exactly the firmware's timeout. By
  default it waits at least ``WDT_SIM_MIN_MS``: the simulated watchdog already leaves out the
  time the OS kept the process from a CPU and the simulator's own file exchange, but on a loaded
  machine a process still loses tens of ms now and then that the board never would, and a
  150 ms watchdog would reset the emulated board under other tests. Fault tests set it; a
  test's hand-driven clock (``init(clock=...)``) is always exact.
- ``YOR_SIM_HANG_PATH``: if set, a file there (checked at the truth period, then removed) makes
  the firmware hang: :func:`hang` (``hil_sim.pico.EmulatedPico.hang_firmware`` writes it).

Wiring mirrored here (see docs/wiring.md): the hardware e-stop also cuts the motor supply, so
while the loop is open the plant coasts whatever the bridge inputs say.
"""

import json
import os
import time

from lift_plant import LiftPlant

ENC_A_PIN = 2
ENC_B_PIN = 3
RPWM_PIN = 4
LPWM_PIN = 5
R_EN_PIN = 6
L_EN_PIN = 7
ESTOP_PIN = 8
MAINT_PIN = 9
BOTTOM_SWITCH_PIN = 10  # the optional bottom limit switch (board_rp2.BOTTOM_SWITCH_PIN when fitted)
BOTTOM_SWITCH_M = 0.0005  # it closes in the last 0.5 mm of travel
LED_PIN = 25

RESET_EXIT_CODE = 42  # SystemExit status of machine.reset() and of a watchdog expiry
SYS_CLOCK_HZ = 125_000_000  # Hz; PWM TOP = SYS_CLOCK_HZ / freq - 1 (divider 1)
MIN_STEP_US = 200  # µs; reads closer together than this reuse the last plant state
TRUTH_PERIOD_US = 20_000  # µs between truth/ctrl file exchanges
WDT_SIM_MIN_MS = 1000  # ms: the shortest watchdog the emulated board enforces unless YOR_SIM_WDT_EXACT

# Pin modes as numbers (machine.Pin uses the same values).
MODE_IN = 0
MODE_OUT = 1
PULL_UP = 1
PULL_DOWN = 2

# Quadrature state s = B << 1 | A for count & 3; counting up means A leads B (0, 1, 3, 2, ...).
_GRAY = (0, 1, 3, 2)


def _monotonic_us() -> int:
    return time.monotonic_ns() // 1000


def _plain_diff(a: int, b: int) -> int:
    return a - b


if hasattr(time, "ticks_us"):  # MicroPython: wrapping ticks, compared only through ticks_diff
    _ticks_us = getattr(time, "ticks_us")  # noqa: B009  (getattr: CPython's time has neither)
    _ticks_diff = getattr(time, "ticks_diff")  # noqa: B009
else:  # CPython
    _ticks_us = _monotonic_us
    _ticks_diff = _plain_diff


def _env_flag(name: str) -> bool:
    v = os.getenv(name)
    return v is not None and v.strip().lower() in ("1", "true", "yes", "on")


def init(plant=None, estop_open=None, maint_held=None, clock=None) -> None:
    """(Re)build the whole state; at import from the environment, in tests with arguments.

    *plant* replaces the plant from ``YOR_SIM_PLANT``/``YOR_SIM_SEED``; *clock* replaces
    ``time.ticks_us`` (a callable returning µs; differences must be plain ints).
    """
    global _plant, _now, _last_us, _estop_open, _maint_held, _modes, _levels, _pwm_top
    global _pwm_duty, _wdt_timeout_us, _wdt_fed_us, _io_last_us, _drive
    global _wdt_gap_max_us, _hang_us, _hang_to_reset_us, _wdt_fed_wait_us, _schedstat
    _now = clock or _ticks_us
    _schedstat = clock is None
    if plant is None:
        text = os.getenv("YOR_SIM_PLANT")
        seed = os.getenv("YOR_SIM_SEED")
        plant = LiftPlant(json.loads(text) if text else None, int(seed) if seed else None)
    _plant = plant
    _estop_open = _env_flag("YOR_SIM_ESTOP") if estop_open is None else bool(estop_open)
    _maint_held = _env_flag("YOR_SIM_MAINT") if maint_held is None else bool(maint_held)
    _modes = {}  # pin -> (mode, pull)
    _levels = {}  # pin -> output latch 0/1
    _pwm_top = {}  # slice -> TOP (counter period - 1)
    _pwm_duty = {}  # pin -> duty_u16
    _wdt_timeout_us = 0  # 0 = not started
    _wdt_fed_us = 0
    _wdt_gap_max_us = 0
    _wdt_fed_wait_us = 0
    _hang_us = None
    _hang_to_reset_us = None
    _drive = (0.0, False)
    _last_us = _now()
    _io_last_us = _last_us


def _dt_us(since: int) -> int:
    return _ticks_diff(_now(), since)


# --- plant ----------------------------------------------------------------------------------

def advance(force: bool = False) -> None:
    """Step the plant over the wall time since its last step, with the drive that was applied."""
    global _last_us
    now = _now()
    dt = _ticks_diff(now, _last_us)
    if dt < 0 or (dt < MIN_STEP_US and not force):
        return
    _last_us = now
    duty, enabled = _drive
    _plant.step(dt / 1e6, duty, enabled and not _estop_open)
    if _io_path_set:
        _exchange_files(False)


def encoder_counts() -> int:
    """The plant's quadrature count since power-on (advances the plant first)."""
    advance()
    check_watchdog()
    return _plant.encoder_counts()


def _pwm_frac(pin: int) -> float:
    top = _pwm_top.get(pin >> 1 & 7)
    duty = _pwm_duty.get(pin)
    if top is None or duty is None:
        return 0.0
    # The RP2040 quantises duty to the counter period: level = duty_u16 * (TOP + 1) / 65535.
    level = duty * (top + 1) // 65535
    return level / (top + 1)


def _update_drive() -> None:
    """Recompute the bridge output after the plant has been advanced with the old one."""
    global _drive
    advance(True)
    enabled = _levels.get(R_EN_PIN, 0) == 1 and _levels.get(L_EN_PIN, 0) == 1
    duty = _pwm_frac(RPWM_PIN) - _pwm_frac(LPWM_PIN) if enabled else 0.0
    _drive = (duty, enabled)


def drive() -> tuple:
    """(duty_frac in [-1, 1], bridge enabled) as the BTS7960 currently applies them."""
    return _drive


def truth() -> dict:
    """The plant's true state for the simulator (advances the plant first). SI units."""
    advance()
    duty, enabled = _drive
    return {
        "position_m": _plant.position_m,
        "velocity_mps": _plant.velocity_mps,
        "current_a": getattr(_plant, "current_a", 0.0),
        "encoder_counts": _plant.encoder_counts(),
        "duty_frac": duty,
        "bridge_enabled": enabled,
        "motor_powered": enabled and not _estop_open,
        "estop_open": _estop_open,
        "maint_held": _maint_held,
        "wdt_feed_gap_max_ms": _wdt_gap_max_us / 1000.0,  # the loop's worst period so far
        "hung": _hang_us is not None,
        "hang_to_reset_ms": None if _hang_to_reset_us is None else _hang_to_reset_us / 1000.0,
    }


def plant():
    """The LiftPlant instance (tests and in-process simulators)."""
    return _plant


# --- pins -----------------------------------------------------------------------------------

def pin_config(pin: int, mode: int, pull: int) -> None:
    _modes[pin] = (mode, pull)


def pin_write(pin: int, level: int) -> None:
    level = 1 if level else 0
    old = _levels.get(pin)
    _levels[pin] = level
    if pin in (R_EN_PIN, L_EN_PIN) and old != level:
        _update_drive()
    check_watchdog()


def pin_read(pin: int) -> int:
    """Level seen on *pin*: output latch for outputs, the wiring for inputs."""
    mode, pull = _modes.get(pin, (MODE_IN, 0))
    if mode == MODE_OUT:
        return _levels.get(pin, 0)
    if pin == ESTOP_PIN:  # NC switch to GND: closed pulls low, open reads the pull-up
        return 1 if _estop_open else 0
    if pin == MAINT_PIN:  # jumper to GND
        return 0 if _maint_held else (1 if pull == PULL_UP else 0)
    if pin == BOTTOM_SWITCH_PIN and _env_flag("YOR_SIM_BOTTOM_SWITCH"):
        advance()
        if _plant.position_m <= BOTTOM_SWITCH_M:
            return 0
    if pin in (ENC_A_PIN, ENC_B_PIN):
        s = _GRAY[encoder_counts() & 3]
        return s & 1 if pin == ENC_A_PIN else s >> 1
    return 1 if pull == PULL_UP else 0


def set_estop(open_: bool) -> None:
    """Open (True) or close the e-stop loop; open also cuts the motor supply."""
    global _estop_open
    advance(True)
    _estop_open = bool(open_)


def set_maint(held: bool) -> None:
    global _maint_held
    _maint_held = bool(held)


def pwm_config(pin: int, freq_hz: int) -> None:
    """Set the slice's frequency (both channels of a slice share it); divider 1 assumed."""
    top = SYS_CLOCK_HZ // freq_hz - 1
    _pwm_top[pin >> 1 & 7] = top if top < 65536 else 65535
    _update_drive()


def pwm_freq(pin: int) -> int:
    top = _pwm_top.get(pin >> 1 & 7)
    return 0 if top is None else SYS_CLOCK_HZ // (top + 1)


def pwm_write(pin: int, duty_u16: int) -> None:
    if _pwm_duty.get(pin) != duty_u16:
        _pwm_duty[pin] = duty_u16
        _update_drive()
    check_watchdog()


def pwm_duty(pin: int) -> int:
    return _pwm_duty.get(pin, 0)


# --- watchdog and reset ---------------------------------------------------------------------

def _runqueue_wait_us() -> int:
    """µs this process has spent runnable but waiting for a CPU (Linux schedstat); 0 if unknown.

    The RP2040's watchdog counts time the firmware had; a process on a loaded machine also loses
    time it never had, so the simulated watchdog leaves that out (it still counts sleeping and
    running, so a hung or oversleeping loop is reset as on the board). Only on the real clock:
    a test's hand-driven clock has no such time."""
    if not _schedstat:
        return 0
    try:
        with open("/proc/self/schedstat") as f:
            return int(f.read().split()[1]) // 1000
    except (OSError, ValueError, IndexError):
        return 0


def _wdt_elapsed_us() -> int:
    """Watchdog time since the last feed: wall time minus the time spent waiting for a CPU and
    in the simulator's own file exchange (neither exists on the board)."""
    wall = _dt_us(_wdt_fed_us)
    if wall <= _wdt_timeout_us:
        return wall  # cheap path: no file read while well fed
    return wall - (_runqueue_wait_us() - _wdt_fed_wait_us) - (_sim_io_us - _wdt_fed_io_us)


def watchdog_start(timeout_ms: int) -> None:
    global _wdt_timeout_us, _wdt_fed_us, _wdt_gap_max_us, _wdt_fed_wait_us, _wdt_fed_io_us
    if _schedstat and not _env_flag("YOR_SIM_WDT_EXACT") and timeout_ms < WDT_SIM_MIN_MS:
        timeout_ms = WDT_SIM_MIN_MS
    _wdt_timeout_us = timeout_ms * 1000
    _wdt_fed_us = _now()
    _wdt_fed_wait_us = _runqueue_wait_us()
    _wdt_fed_io_us = _sim_io_us
    _wdt_gap_max_us = 0


def watchdog_feed() -> None:
    global _wdt_fed_us, _wdt_gap_max_us, _wdt_fed_wait_us, _wdt_fed_io_us
    check_watchdog()
    wait = _runqueue_wait_us()
    now = _now()
    gap = _ticks_diff(now, _wdt_fed_us) - (wait - _wdt_fed_wait_us) - (_sim_io_us - _wdt_fed_io_us)
    if gap > _wdt_gap_max_us:
        _wdt_gap_max_us = gap  # the loop's worst period as the watchdog counts it
    _wdt_fed_us = now
    _wdt_fed_wait_us = wait
    _wdt_fed_io_us = _sim_io_us


# --- firmware hang (fault injection; the YOR firmware-hang hook) -----------------------------

def hang() -> None:
    """The firmware stops servicing its loop, stuck inside this hardware access.

    As on the board, the PWM keeps its last duty and the plant moves on with it; nothing but the
    hardware watchdog (checked here every millisecond, as its timer would count) ends it: the
    reset releases every pin, so the motor is off from that moment. Without a watchdog it hangs
    until the process is killed.
    """
    global _hang_us, _hang_wait_us, _hang_io_us
    _hang_wait_us = _runqueue_wait_us()
    _hang_io_us = _sim_io_us
    _hang_us = _now()
    sleep_ms = getattr(time, "sleep_ms", None)
    while True:
        advance(True)
        check_watchdog()
        if sleep_ms is not None:
            sleep_ms(1)
        else:
            time.sleep(0.001)


def _maybe_hang() -> None:
    if not _hang_path:
        return
    try:
        os.remove(_hang_path)
    except OSError:
        return  # no request
    hang()


def check_watchdog() -> None:
    """Lazily enforce the watchdog: reset if it expired before this hardware access."""
    if _wdt_timeout_us and _wdt_elapsed_us() > _wdt_timeout_us:
        hard_reset("wdt")


def hard_reset(cause: str = "reset") -> None:
    """The board resets: the process exits with RESET_EXIT_CODE and its supervisor reboots it.

    *cause* ("wdt" or "reset") is kept in ``YOR_SIM_RESET_CAUSE_FILE`` when that is set, for the
    next boot's ``machine.reset_cause()`` (the RP2040 keeps its watchdog reason across a reset).
    """
    global _drive, _hang_to_reset_us
    advance(True)
    if _hang_us is not None:  # in watchdog time, as the watchdog counted it
        _hang_to_reset_us = (_dt_us(_hang_us) - (_runqueue_wait_us() - _hang_wait_us)
                             - (_sim_io_us - _hang_io_us))
    _drive = (0.0, False)  # the reset releases the pins: the enables' pull-downs coast the bridge
    if _io_path_set:
        _exchange_files(True)
    if _cause_path:
        with open(_cause_path, "w") as f:
            f.write(cause)
    raise SystemExit(RESET_EXIT_CODE)


def take_reset_cause() -> str:
    """The cause left by the previous boot ("wdt", "reset" or "" = power-on), consumed once."""
    cause = os.getenv("YOR_SIM_RESET_CAUSE") or ""
    if _cause_path:
        try:
            with open(_cause_path) as f:
                cause = f.read().strip()
            os.remove(_cause_path)
        except OSError:
            pass
    return cause


# --- files shared with the simulator process --------------------------------------------------

_truth_path = os.getenv("YOR_SIM_TRUTH_PATH")
_ctrl_path = os.getenv("YOR_SIM_CTRL_PATH")
_hang_path = os.getenv("YOR_SIM_HANG_PATH")
_io_path_set = bool(_truth_path or _ctrl_path or _hang_path)
_cause_path = os.getenv("YOR_SIM_RESET_CAUSE_FILE")


def _exchange_files(force: bool) -> None:
    global _io_last_us, _sim_io_us
    if not force and _dt_us(_io_last_us) < TRUTH_PERIOD_US:
        return
    _io_last_us = t0 = _now()
    try:
        _exchange(force)
    finally:
        _sim_io_us += _dt_us(t0)  # the simulator's time, which the watchdog leaves out


def _exchange(force: bool) -> None:
    global _estop_open, _maint_held
    if _truth_path:
        tmp = _truth_path + ".tmp"
        with open(tmp, "w") as f:
            f.write(json.dumps(truth()))
        os.rename(tmp, _truth_path)
    if _hang_path and not force:
        _maybe_hang()
    if _ctrl_path:
        try:
            with open(_ctrl_path) as f:
                ctrl = json.loads(f.read())
        except (OSError, ValueError):
            return
        if "estop_open" in ctrl:
            _estop_open = bool(ctrl["estop_open"])
        if "maint_held" in ctrl:
            _maint_held = bool(ctrl["maint_held"])


_plant: LiftPlant = None  # type: ignore[assignment]  # set by init() below
_now = _ticks_us
_last_us = 0
_io_last_us = 0
_estop_open = False
_maint_held = False
_modes: dict = {}
_levels: dict = {}
_pwm_top: dict = {}
_pwm_duty: dict = {}
_wdt_timeout_us = 0
_wdt_fed_us = 0
_wdt_gap_max_us = 0
_wdt_fed_wait_us = 0
_wdt_fed_io_us = 0
_sim_io_us = 0
_schedstat = True
_hang_us = None
_hang_wait_us = 0
_hang_io_us = 0
_hang_to_reset_us = None
_drive = (0.0, False)
init()
