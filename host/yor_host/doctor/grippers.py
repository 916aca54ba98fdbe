"""``yor doctor``'s gripper checks: the U2D2 at ``arms.gripper_port`` and both grippers' servos,
read-only.

Only pings and reads go out (:class:`yor_host.hal.gripper.GripperDriver`'s ``open_port``,
``ping``, ``read_state`` and its item reads): no torque change, no goal, no Bus Watchdog write.
Each transaction is retried twice (a diagnostic should not call a servo missing for one lost
reply); a missing ID costs three ping timeouts (about 0.1 s).

Checks (device ``grippers`` for the port, ``gripper_left`` / ``gripper_right`` per servo):

1. ``port_present`` / ``port_opens``  the U2D2's path exists and opens;
2. ``ping``            the servo answers on its ID (``arms.left_gripper_id`` / ``right``);
3. ``model``           it is the model the gripper's limits are for (``EXPECTED_MODEL``);
4. ``hardware_error``  no latched hardware error (torque is off until a reboot);
5. ``bus_watchdog``    the Bus Watchdog: off, as configured, or fired (information);
6. ``operating_mode``  current-based position (5), or what ``yor supervise`` will set;
7. ``supply``          the input voltage within the servo's own voltage limits.
"""

from __future__ import annotations

import os
from typing import Final

from yor_host.config import ArmsConfig
from yor_host.doctor.report import Record
from yor_host.hal import gripper as g
from yor_host.hal.gripper import (
    GripperBus,
    GripperCommError,
    GripperDriver,
    GripperError,
    GripperModelError,
    GripperPortError,
    GripperTimeoutError,
)

BAUDRATE: Final[int] = 57600  # what yor_host.safety.gripper.build_grippers opens the U2D2 at
# The model the gripper's limits are set for (config/ceilings.py: its current limit and speed).
EXPECTED_MODEL: Final[str] = "XM430-W350"
SERVO_CHECKS: Final[tuple[str, ...]] = ("ping", "model", "hardware_error", "bus_watchdog",
                                        "operating_mode", "supply")
MODE_NAMES: Final[dict[int, str]] = {
    g.MODE_CURRENT: "current", g.MODE_VELOCITY: "velocity", g.MODE_POSITION: "position",
    g.MODE_EXTENDED_POSITION: "extended position",
    g.MODE_CURRENT_BASED_POSITION: "current-based position", g.MODE_PWM: "PWM"}


def check_grippers(arms: ArmsConfig, port: str, port_rec: Record,
                   servo_recs: dict[str, Record]) -> None:
    port_rec.summary.update({"port": port, "baudrate": BAUDRATE})
    if port.startswith("/"):
        if not os.path.exists(port):
            port_rec.problem("port_present", f"{port} not found",
                             "is the U2D2 plugged in (ls /dev/serial/by-id/)? "
                             "for the simulator: yor doctor --sim")
            port_rec.skipped("port_opens")
            for rec in servo_recs.values():
                rec.skip_all(SERVO_CHECKS)
            return
        port_rec.ok("port_present", f"{port} exists")
    else:
        port_rec.skipped("port_present", f"{port} is not a device path")
    bus = GripperBus(port, BAUDRATE)
    ids = {"left": arms.left_gripper_id, "right": arms.right_gripper_id}
    drivers = {side: GripperDriver(port, ids[side], bus=bus, retries=2) for side in servo_recs}
    try:
        first = next(iter(drivers.values()), None)
        if first is not None:
            try:
                first.open_port()
            except GripperPortError as e:
                port_rec.problem("port_opens", str(e).split(";")[0],
                                 "plug the U2D2 in, add your user to dialout (sudo usermod -aG "
                                 "dialout $USER), and stop any other program on the port "
                                 f"(fuser -v {port}; systemctl stop yor-supervise)")
                for rec in servo_recs.values():
                    rec.skip_all(SERVO_CHECKS)
                return
            latency = bus.latency_timer_ms
            port_rec.ok("port_opens", f"{port} opened at {BAUDRATE} baud")
            if latency is not None and latency > 1:
                port_rec.info("port_opens", f"FTDI latency timer {latency} ms (1 ms wanted: "
                                            "udev rule, or echo 1 > /sys/bus/usb-serial/devices/"
                                            f"{os.path.basename(os.path.realpath(port))}"
                                            "/latency_timer)")
        for side, driver in drivers.items():
            driver.open_port()
            _check_servo(side, driver, arms, servo_recs[side])
    finally:
        for driver in drivers.values():
            driver.disconnect()


def _check_servo(side: str, d: GripperDriver, arms: ArmsConfig, rec: Record) -> None:
    key = f"arms.{side}_gripper_id"
    rec.summary.update({"id": d.dxl_id})
    try:
        model = d.ping()
    except GripperTimeoutError:
        rec.problem("ping", f"no answer from Dynamixel ID {d.dxl_id} ({key}) at {BAUDRATE} baud",
                    "check the servo's 12 V power and its daisy-chain cable to the U2D2, its ID "
                    f"(Dynamixel Wizard: scan) and baud rate ({BAUDRATE})")
        rec.skip_all(SERVO_CHECKS[1:])
        return
    except GripperCommError as e:
        rec.problem("ping", str(e).split(":")[0] + " (corrupt replies)",
                    "check the bus wiring and the baud rate, and that no two servos share "
                    f"ID {d.dxl_id} (Dynamixel Wizard: scan)")
        rec.skip_all(SERVO_CHECKS[1:])
        return
    except GripperModelError as e:
        rec.ok("ping", f"ID {d.dxl_id} answers")
        rec.problem("model", str(e), f"fit an {EXPECTED_MODEL} as the {side} gripper's servo")
        rec.skip_all(SERVO_CHECKS[2:])
        return
    except GripperError as e:  # refused firmware read, port failure
        rec.problem("ping", str(e), "power-cycle the grippers and run yor doctor again")
        rec.skip_all(SERVO_CHECKS[1:])
        return
    rec.summary.update({"model": model.name, "model_number": model.number,
                        "firmware_version": d.firmware_version})
    rec.ok("ping", f"ID {d.dxl_id} answers (firmware {d.firmware_version})")
    if model.name != EXPECTED_MODEL:
        rec.problem("model", f"ID {d.dxl_id} is a {model.name} (model {model.number}), "
                             f"expected an {EXPECTED_MODEL}",
                    f"the gripper's current and speed limits are the {EXPECTED_MODEL}'s: fit one "
                    "(or check the ID: another servo answers on it)")
    else:
        rec.ok("model", f"{model.name} (model {model.number})")
    try:
        state = d.read_state()
        # Item reads the driver has no public reader for (read-only transactions).
        watchdog = d._read(g.ADDR_BUS_WATCHDOG, 1, "bus watchdog")[0]
        mode = d._read(g.ADDR_OPERATING_MODE, 1, "operating mode")[0]
        vmax = int.from_bytes(d._read(g.ADDR_MAX_VOLTAGE_LIMIT, 2, "max voltage limit"),
                              "little") * g.VOLTAGE_V_PER_UNIT
        vmin = int.from_bytes(d._read(g.ADDR_MIN_VOLTAGE_LIMIT, 2, "min voltage limit"),
                              "little") * g.VOLTAGE_V_PER_UNIT
    except GripperError as e:
        rec.problem("hardware_error", f"reading the control table failed: {e}",
                    "check the bus wiring, then run yor doctor again")
        rec.skip_all(SERVO_CHECKS[3:])
        return
    rec.summary.update({
        "hardware_errors": list(state.hardware_errors), "torque_enabled": state.torque_enabled,
        "bus_watchdog_raw": watchdog, "operating_mode": mode,
        "voltage_v": round(state.voltage_v, 2), "voltage_limits_v": [round(vmin, 2),
                                                                     round(vmax, 2)],
        "temperature_c": state.temperature_c, "position_rad": round(state.position_rad, 4)})
    # 4. hardware error
    if state.hardware_errors:
        rec.problem("hardware_error",
                    f"ID {d.dxl_id} latched hardware error(s) {', '.join(state.hardware_errors)} "
                    "(its torque is off)",
                    "remove the cause (overload: a blocked jaw; overheating: let it cool; "
                    "input_voltage: the 12 V supply), then yor reset under yor supervise "
                    "(it reboots the servo) or power-cycle the grippers")
    else:
        rec.ok("hardware_error", f"none (torque {'on' if state.torque_enabled else 'off'})")
    # 5. Bus Watchdog
    want_ms = arms.gripper_bus_watchdog_ms
    if watchdog == g.BUS_WATCHDOG_ERROR:
        rec.info("bus_watchdog", "fired: the last host stopped talking with torque on (the jaw "
                                 "stopped in place); yor supervise clears it on connect")
    elif watchdog == 0:
        rec.ok("bus_watchdog", f"off (yor supervise sets {want_ms} ms on connect)")
    elif watchdog * g.BUS_WATCHDOG_UNIT_MS == want_ms:
        rec.ok("bus_watchdog", f"{want_ms} ms as configured (armed by the last host)")
    else:
        rec.info("bus_watchdog", f"{watchdog * g.BUS_WATCHDOG_UNIT_MS} ms; yor supervise sets "
                                 f"arms.gripper_bus_watchdog_ms = {want_ms} ms on connect")
    # 6. operating mode
    name = MODE_NAMES.get(mode, f"mode {mode}")
    if mode == g.MODE_CURRENT_BASED_POSITION:
        rec.ok("operating_mode", f"{name} ({mode})")
    else:
        rec.info("operating_mode", f"{name} ({mode}); yor supervise sets current-based "
                                   f"position ({g.MODE_CURRENT_BASED_POSITION}) on connect")
    # 7. supply
    v = state.voltage_v
    if not vmin <= v <= vmax:
        rec.problem("supply", f"ID {d.dxl_id} input {v:.1f} V outside its limits "
                              f"{vmin:.1f}..{vmax:.1f} V",
                    "check the grippers' 12 V supply and its cable to the U2D2's power hub")
    else:
        rec.ok("supply", f"{v:.1f} V (limits {vmin:.1f}..{vmax:.1f} V), "
                         f"{state.temperature_c:.0f} degC")
