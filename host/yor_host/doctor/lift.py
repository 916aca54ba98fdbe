"""``yor doctor``'s lift checks: the Pico at ``lift.port`` running the YOR lift firmware.

It checks, in order, and stops at the first check that leaves nothing to talk to:

1. ``port_present``  the device path exists (a pyserial URL is not checked);
2. ``port_opens``    it opens (permission, another program holding it);
3. ``handshake``     the YOR lift firmware answers (a bare REPL, maintenance mode, silence);
4. ``firmware_version``  the board runs the firmware version this host was built with;
5. ``parameters``    the board confirmed robot.toml's parameter set (hash in its telemetry);
6. ``telemetry``     telemetry keeps arriving within ``lift.telemetry_timeout_s``;
7. ``faults`` / ``estop_input`` / ``homed``  what the firmware reports, each with its fix;
8. ``voltages``      information only (the lift reports none).

It drives the LiftDriver through ``service(now)`` in bounded loops: nothing blocks without a
timeout, and it sends no motion command (only the handshake and keep-alives).
"""

from __future__ import annotations

import errno
import math
import os
from collections.abc import Callable
from typing import Final

from yor_lift_fw import FIRMWARE_VERSION
from yor_lift_fw import control as fwcontrol

from yor_host.config import LiftConfig
from yor_host.doctor.report import Record, finite
from yor_host.hal.lift import (
    PORT_FIX,
    LiftDriver,
    LiftError,
    SerialTransport,
    Transport,
    not_a_serial_port,
)

POLL_S: Final[float] = 0.005
"""Service period of the doctor's wait loops (the supervisor's 200 Hz)."""

SNIFF_BYTES: Final[int] = 4096
"""Raw bytes kept from the port, to tell a REPL or maintenance mode from silence."""

FLASH_FIX: Final[str] = "flash the firmware: yor firmware flash lift"
REFLASH_FIX: Final[str] = "reflash: yor firmware flash lift"
CLEAR: Final[str] = "yor lift clear"

# The firmware's fault names (what LiftTelemetry.faults carries), by fault bit.
_FAULT: Final[dict[int, str]] = dict(fwcontrol.FAULT_NAMES)
_ESTOP_FAULT: Final[str] = _FAULT[fwcontrol.F_ESTOP]
# Latched faults: what the firmware saw, and what the builder does about it.
_FAULT_FIXES: Final[dict[str, tuple[str, str]]] = {
    _ESTOP_FAULT: ("e-stop fault latched", f"release the e-stop, then {CLEAR}"),
    _FAULT[fwcontrol.F_STALL]: (
        "stall fault latched (drive applied, the encoder did not move)",
        f"check the column for obstruction, then {CLEAR}"),
    _FAULT[fwcontrol.F_ENCODER]: (
        "encoder fault latched (implausible or reversed counts)",
        f"check the encoder cable, connector and A/B order, then {CLEAR}"),
    _FAULT[fwcontrol.F_HOMING]: (
        "homing did not reach the bottom end in time",
        f"check the column moves freely and the motor has power, then {CLEAR} and yor lift home"),
}
# Faults that explain something but need no action.
_FAULT_INFO: Final[dict[str, str]] = {
    _FAULT[fwcontrol.F_LINK]: "the board saw the host go silent before this session "
                              "(informational; cleared by the handshake)",
    _FAULT[fwcontrol.F_WDT_RESET]: "the board's last reset was its watchdog (informational; if "
                                   "it repeats, read the board's log)",
}


class _Tap:
    """A transport that keeps the first bytes it read (to recognise a REPL or a banner)."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.seen = bytearray()

    def read(self) -> bytes:
        data = self.inner.read()
        if data and len(self.seen) < SNIFF_BYTES:
            self.seen += data[: SNIFF_BYTES - len(self.seen)]
        return data

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def close(self) -> None:
        self.inner.close()


# -- the lift ----------------------------------------------------------------------------------

_STOP: Final[str] = "not checked: an earlier check failed"
_LATER: Final[tuple[str, ...]] = ("port_opens", "handshake", "firmware_version", "parameters",
                                  "telemetry", "faults", "estop_input", "homed")


def _skip_rest(rec: Record, after: str) -> None:
    for check in _LATER[_LATER.index(after) + 1:] if after in _LATER else _LATER:
        rec.skipped(check, _STOP)
    rec.info("voltages", "not reported (the lift firmware measures no voltage)")


def _open_problem(port: str, err: LiftError) -> tuple[str, str]:
    cause = err.__cause__
    code = getattr(cause, "errno", None)
    text = str(cause if cause is not None else err)
    if code in (errno.EACCES, errno.EPERM) or "Permission denied" in text:
        return (f"{port}: permission denied",
                "add your user to dialout: sudo usermod -aG dialout $USER, then log in again")
    if code in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK) or "lock" in text.lower():
        return (f"{port} is in use by another program",
                f"stop it (yor supervise? systemctl stop yor-supervise; fuser -v {port})")
    if code == errno.ENOENT:
        return (f"{port} disappeared while opening",
                "check the USB cable; ls /dev/ttyACM*")
    return (f"{port} does not open: {text}",
            "unplug and replug the Pico; check dmesg for USB errors")


def _silence_problem(port: str, seen: bytes, waited_s: float, last_error: str) -> tuple[str, str]:
    if "protocol" in last_error:
        return (last_error.split(":")[0] if ":" in last_error else last_error, REFLASH_FIX)
    if b"maintenance mode" in seen:
        return (f"the lift firmware on {port} is in maintenance mode (motor off)",
                f"release the MAINT pin (GP9) and reset the board (mpremote connect {port} "
                f"reset); if it stays there, {FLASH_FIX}")
    if b">>>" in seen or b"MicroPython" in seen:
        return (f"a MicroPython REPL answered on {port}, not the YOR lift firmware", FLASH_FIX)
    if seen:
        return (f"{port} sent {len(seen)} bytes but no handshake reply within {waited_s:.1f} s "
                "(another firmware, or the wrong port?)", FLASH_FIX)
    return (f"no reply at all from {port} within {waited_s:.1f} s "
            "(no firmware running, or the wrong port?)", FLASH_FIX)


def check_lift(cfg: LiftConfig, rec: Record, now_fn: Callable[[], float],
                sleep_fn: Callable[[float], None], timeout_s: float | None) -> None:
    port = cfg.port
    summary: dict[str, object] = {"port": port, "expected_firmware_version": FIRMWARE_VERSION}
    rec.summary.update(summary)
    summary = rec.summary
    budget = timeout_s if timeout_s is not None else cfg.handshake_timeout_s + 2.0

    # 1. the path
    if port.startswith("/"):
        if not os.path.exists(port):
            rec.problem("port_present", f"{port} not found",
                        "is the Pico plugged in? (ls /dev/ttyACM*; udev rule; "
                        "yor sim for a simulator)")
            _skip_rest(rec, "port_present")
            return
        if kind := not_a_serial_port(port):
            rec.problem("port_present", f"{port} is {kind}, not a serial port", PORT_FIX)
            _skip_rest(rec, "port_present")
            return
        rec.ok("port_present", f"{port} exists")
    else:
        rec.skipped("port_present", f"{port} is not a device path")

    # 2. open
    open_errors: list[LiftError] = []
    taps: list[_Tap] = []

    def opener() -> Transport:
        try:
            tap = _Tap(SerialTransport(port, cfg.serial_timeout_s))
        except LiftError as e:
            open_errors.append(e)
            raise
        taps.append(tap)
        return tap

    try:
        driver = LiftDriver(cfg, open_transport=opener)
    except LiftError as e:  # robot.toml's parameter set fails the firmware's own validation
        rec.problem("parameters", str(e), "check [lift] in robot.toml")
        for check in _LATER:
            if check != "parameters":
                rec.skipped(check, _STOP)
        rec.info("voltages", "not reported (the lift firmware measures no voltage)")
        return
    summary["expected_param_hash"] = f"{driver.expected_hash:08x}"
    try:
        _lift_session(driver, cfg, rec, summary, open_errors, taps, now_fn, sleep_fn, budget)
    finally:
        driver.close()


def _lift_session(driver: LiftDriver, cfg: LiftConfig, rec: Record,
                  summary: dict[str, object], open_errors: list[LiftError], taps: list[_Tap],
                  now_fn: Callable[[], float], sleep_fn: Callable[[float], None],
                  budget: float) -> None:
    port = cfg.port
    t0 = now_fn()
    deadline = t0 + budget

    def spin_until(pred: Callable[[], bool], until: float) -> bool:
        while True:
            now = now_fn()
            driver.service(now)
            if pred() or open_errors:
                return pred()
            if now >= until:
                return False
            sleep_fn(POLL_S)

    spin_until(lambda: driver.port_open, t0)  # exactly one open attempt
    if open_errors or not driver.port_open:
        err = open_errors[0] if open_errors else LiftError(driver.last_error or "did not open")
        message, fix = _open_problem(port, err)
        rec.problem("port_opens", message, fix)
        _skip_rest(rec, "port_opens")
        return
    rec.ok("port_opens", f"{port} opened")

    # 3. handshake (HELLO_REPLY)
    handshake_by = min(deadline, now_fn() + cfg.handshake_timeout_s + 0.5)
    if not spin_until(lambda: bool(driver.firmware_version), handshake_by):
        seen = bytes(taps[-1].seen) if taps else b""
        message, fix = _silence_problem(port, seen, cfg.handshake_timeout_s + 0.5,
                                        driver.last_error)
        rec.problem("handshake", message, fix)
        _skip_rest(rec, "handshake")
        return
    summary["firmware_version"] = driver.firmware_version
    summary["implementation"] = driver.implementation
    rec.ok("handshake", f"firmware {driver.firmware_version} ({driver.implementation}) answered")

    # 4. version
    if driver.firmware_version != FIRMWARE_VERSION:
        rec.problem("firmware_version",
                    f"the board runs firmware {driver.firmware_version}, this host expects "
                    f"{FIRMWARE_VERSION}", REFLASH_FIX)
    else:
        rec.ok("firmware_version", f"{FIRMWARE_VERSION} as expected")

    # 5. parameters: acknowledged, and confirmed by the hash in telemetry
    def confirmed() -> bool:
        tel = driver.telemetry
        return (driver.ready and tel is not None and tel.params_set
                and tel.param_hash == driver.expected_hash)

    if not spin_until(confirmed, deadline):
        tel = driver.telemetry
        seen_hash = f"{tel.param_hash:08x}" if tel is not None else "none"
        if "rejected parameter" in driver.last_error:
            rec.problem("parameters", driver.last_error.split(":")[0],
                        "check [lift] in robot.toml against the firmware's ranges")
        else:
            rec.problem("parameters",
                        f"parameter set not confirmed within {budget:.1f} s (board hash "
                        f"{seen_hash}, expected {driver.expected_hash:08x})",
                        f"check [lift] in robot.toml; if it persists, {REFLASH_FIX}")
    else:
        rec.ok("parameters", f"hash {driver.expected_hash:08x} confirmed by the board")

    # 6. telemetry: watch its age for a window of several periods
    tel = driver.telemetry
    if tel is None:
        rec.problem("telemetry", f"no telemetry from {port}",
                    "check the USB cable and hub; yor lift status; if it persists, "
                    f"{REFLASH_FIX}")
        for check in ("faults", "estop_input", "homed"):
            rec.skipped(check, "no telemetry")
        rec.info("voltages", "not reported (the lift firmware measures no voltage)")
        return
    window_s = max(10.0 * cfg.telemetry_period_s, 0.25)
    watch_until = min(deadline, now_fn() + window_s)
    worst = 0.0
    while True:
        now = now_fn()
        driver.service(now)
        worst = max(worst, driver.telemetry_age_s(now))
        if now >= watch_until:
            break
        sleep_fn(POLL_S)
    now = now_fn()
    age = driver.telemetry_age_s(now)
    worst = max(worst, age)
    summary["telemetry_age_s"] = finite(age)
    summary["telemetry_age_max_s"] = finite(worst)
    limit = cfg.telemetry_timeout_s
    if worst > limit:
        stale = (f"telemetry stopped ({driver.last_error or 'link lost'})"
                 if not math.isfinite(worst) else
                 f"telemetry went stale: {worst * 1000:.0f} ms old")
        rec.problem("telemetry", f"{stale} (lift.telemetry_timeout_s = {limit} s)",
                    "check the USB cable and hub (a powered hub, no long extension); "
                    "yor lift status")
    else:
        rec.ok("telemetry", f"age at most {worst * 1000:.0f} ms over {window_s:.2f} s "
                            f"(timeout {limit * 1000:.0f} ms)")

    tel = driver.telemetry or tel
    summary.update({"state": tel.state, "homed": tel.homed, "faults": list(tel.faults),
                    "estop_input": tel.estop_input, "param_hash": f"{tel.param_hash:08x}",
                    "uptime_s": round(tel.uptime_s, 3), "rx_bad_frames": tel.rx_bad_frames})

    # 7. what the firmware reports
    latched = [f for f in tel.faults if f not in _FAULT_INFO]
    for name in tel.faults:
        if name in _FAULT_INFO:
            rec.info("faults", f"{name}: {_FAULT_INFO[name]}")
        elif name in _FAULT_FIXES:
            what, fix = _FAULT_FIXES[name]
            if name == _ESTOP_FAULT:
                what += " (e-stop input open: pressed, or its loop broken)" if tel.estop_input \
                    else " (e-stop input released)"
            rec.problem("faults", what, fix)
        else:
            rec.problem("faults", f"fault {name} reported", "yor lift status; then yor lift clear")
    if not tel.faults:
        rec.ok("faults", "none")
    elif not latched:
        rec.ok("faults", "no latched fault")
    if tel.estop_input and _ESTOP_FAULT not in tel.faults:
        rec.problem("estop_input", "e-stop input open (pressed, or its loop broken)",
                    f"release the e-stop (check its wiring if it is released), then {CLEAR}")
    elif tel.estop_input:
        rec.info("estop_input", "open (see the e-stop fault)")
    else:
        rec.ok("estop_input", "closed (released)")
    if tel.rx_bad_frames:
        rec.info("telemetry", f"the board counted {tel.rx_bad_frames} bad frames since boot")
    if tel.homed:
        rec.ok("homed", f"homed, height {tel.height_m:.4f} m")
    else:
        rec.problem("homed", "not homed (the height is unknown until it is)", "yor lift home")

    # 8. voltages
    rec.info("voltages", "not reported (the lift firmware measures no voltage)")

