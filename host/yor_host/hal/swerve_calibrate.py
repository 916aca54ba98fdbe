"""``yor swerve calibrate``: the four azimuth zeros read from the absolute encoders.

With the base off the floor (or on it, unpowered) and all four wheels pointed straight forward
by hand or with a jig (bevel gears all facing the same side), each module's absolute encoder
reading *is* its zero: ``azimuth_offset_rad`` in base.toml is that reading (module angle =
reading - offset, see :mod:`yor_host.hal.swerve`). :func:`measure_offsets` listens to the
controllers' STATUS_5 (the duty-cycle absolute encoder) for ``listen_s``, never enabling
anything (no heartbeat goes out: the controllers stay disabled), and takes the circular mean of
each module's readings; it refuses when a module did not answer, when its readings spread more
than ``max_spread_rad`` (a wheel still moving or a bad encoder), or when its azimuth reports
the encoder is turning.

:func:`offsets_text` writes the readings into a copy of base.toml's *text* (only the four
``azimuth_offset_rad`` lines change; the comments and every other setting stay), and
:func:`verify_offsets` reads the encoders again through the new file: every module angle must be
within ``tolerance_rad`` of zero. ``yor swerve calibrate`` writes the result to the robot's
configuration directory (``base.toml`` there overrides the shipped copy, see
:func:`yor_host.hal.swerve_config.default_swerve_config_path`), never into site-packages.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import can

from yor_host.core.clock import Clock, RealClock
from yor_host.core.errors import DeviceError
from yor_host.hal.swerve import SwerveDriver
from yor_host.hal.swerve_config import SwerveConfig, load_swerve_config_text
from yor_host.kinematics.se2 import wrap_angle

LISTEN_S = 0.5  # STATUS_5 comes every 20 ms when configured: ~25 readings per module
MAX_SPREAD_RAD = math.radians(1.0)  # readings of a still, healthy encoder agree far better
VERIFY_TOLERANCE_RAD = math.radians(0.5)
MOVING_RADPS = 0.05


class CalibrationError(DeviceError):
    """A module that cannot be calibrated (no reading, moving, noisy); the message says which."""


@dataclass
class ModuleReading:
    module: str
    azimuth_id: int
    offset_rad: float | None = None  # the circular mean of the readings (the new zero)
    spread_rad: float = 0.0  # the largest distance of a reading from that mean
    samples: int = 0
    problem: str = ""


@dataclass
class Calibration:
    modules: list[ModuleReading] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(m.problem == "" for m in self.modules)

    @property
    def problems(self) -> list[str]:
        return [f"{m.module} azimuth (ID {m.azimuth_id}): {m.problem}" for m in self.modules
                if m.problem]

    def offsets(self) -> dict[str, float]:
        if not self.ok:
            raise CalibrationError("; ".join(self.problems))
        return {m.module: float(m.offset_rad) for m in self.modules
                if m.offset_rad is not None}

    def to_dict(self) -> dict[str, object]:
        return {"ok": self.ok, "problems": self.problems,
                "modules": [{"module": m.module, "azimuth_id": m.azimuth_id,
                             "offset_rad": m.offset_rad, "spread_rad": m.spread_rad,
                             "samples": m.samples} for m in self.modules]}


def _raw_readings(bus: can.BusABC, cfg: SwerveConfig, clock: Clock, listen_s: float,
                  period_s: float = 0.005) -> tuple[list[list[float]], list[bool]]:
    """Absolute readings per module (the encoder's own frame: no host offset) while listening;
    and whether each azimuth reported turning."""
    zero = dataclasses.replace(cfg, modules=tuple(
        dataclasses.replace(m, azimuth_offset_rad=0.0) for m in cfg.modules))
    drv = SwerveDriver(bus, zero, feedback_timeout_s=1.0)
    readings: list[list[float]] = [[] for _ in cfg.modules]
    moving = [False] * len(cfg.modules)
    last_seen: list[float] = [-math.inf] * len(cfg.modules)
    end = clock.now() + listen_s
    while True:
        now = clock.now()
        drv.sparks.service(now)
        for i, mod in enumerate(drv.modules):
            st = mod.azimuth.status
            enc = st.duty_cycle_encoder
            arrival = st.arrival_s("STATUS_5")
            if enc is None or arrival <= last_seen[i] or not math.isfinite(enc.position):
                continue
            last_seen[i] = arrival
            readings[i].append(float(enc.position))
            moving[i] = moving[i] or abs(enc.velocity) > MOVING_RADPS
        if now >= end:
            return readings, moving
        clock.sleep(period_s)


def _circular_mean(values: Sequence[float]) -> tuple[float, float]:
    s = sum(math.sin(v) for v in values)
    c = sum(math.cos(v) for v in values)
    mean = math.atan2(s, c) % (2.0 * math.pi)  # base.toml's offsets are in [0, 2 pi)
    spread = max(abs(wrap_angle(v - mean)) for v in values)
    return mean, spread


def measure_offsets(bus: can.BusABC, cfg: SwerveConfig, *, clock: Clock | None = None,
                    listen_s: float = LISTEN_S,
                    max_spread_rad: float = MAX_SPREAD_RAD) -> Calibration:
    """Each module's zero from its absolute encoder (see the module docstring)."""
    clk: Clock = clock if clock is not None else RealClock()
    readings, moving = _raw_readings(bus, cfg, clk, listen_s)
    out = Calibration()
    for mod, values, turning in zip(cfg.modules, readings, moving, strict=True):
        r = ModuleReading(mod.name, mod.azimuth_id, samples=len(values))
        if not values:
            r.problem = (f"no absolute-encoder reading (STATUS_5) in {listen_s:.2f} s: check "
                         "the controller is powered, on the bus and configured (yor swerve "
                         "verify), and the encoder cable")
        else:
            r.offset_rad, r.spread_rad = _circular_mean(values)
            if turning:
                r.problem = "the module is turning: hold the wheel still, pointed forward"
            elif r.spread_rad > max_spread_rad:
                r.problem = (f"readings spread {math.degrees(r.spread_rad):.2f} deg (limit "
                             f"{math.degrees(max_spread_rad):.2f} deg): hold the wheel still; "
                             "a noisy encoder or a loose magnet")
        out.modules.append(r)
    return out


_MODULE_TABLE = re.compile(r"^\[modules\.(?P<name>[A-Za-z0-9_]+)\]\s*$")
_OFFSET_LINE = re.compile(r"^(?P<head>\s*azimuth_offset_rad\s*=\s*)(?P<value>[^#\n]*?)"
                          r"(?P<tail>\s*(#.*)?)$")


def offsets_text(text: str, offsets: dict[str, float], source: str = "base.toml") -> str:
    """base.toml's text with each module's ``azimuth_offset_rad`` set to ``offsets[module]``;
    everything else unchanged. The result is validated (it must load)."""
    lines = text.splitlines(keepends=True)
    current = ""
    done: set[str] = set()
    for i, line in enumerate(lines):
        m = _MODULE_TABLE.match(line.rstrip("\n"))
        if m:
            current = m.group("name")
            continue
        if line.lstrip().startswith("["):
            current = ""
            continue
        o = _OFFSET_LINE.match(line.rstrip("\n"))
        if o and current in offsets:
            nl = "\n" if line.endswith("\n") else ""
            lines[i] = f"{o.group('head')}{offsets[current]:.6f}{o.group('tail')}{nl}"
            done.add(current)
    missing = sorted(set(offsets) - done)
    if missing:
        raise CalibrationError(f"{source}: no azimuth_offset_rad line for module(s) "
                               f"{', '.join(missing)} (each [modules.NAME] table needs one)")
    new = "".join(lines)
    load_swerve_config_text(new, source)  # refuses anything the loader refuses
    return new


def verify_offsets(bus: can.BusABC, cfg: SwerveConfig, *, clock: Clock | None = None,
                   listen_s: float = 0.2,
                   tolerance_rad: float = VERIFY_TOLERANCE_RAD) -> list[str]:
    """Problems (empty: calibrated) of the module angles read through ``cfg``'s offsets: with
    the wheels still pointed forward, each must be within ``tolerance_rad`` of zero."""
    clk: Clock = clock if clock is not None else RealClock()
    readings, _ = _raw_readings(bus, cfg, clk, listen_s)
    problems = []
    for mod, values in zip(cfg.modules, readings, strict=True):
        if not values:
            problems.append(f"{mod.name}: no reading while verifying")
            continue
        mean, _ = _circular_mean(values)
        angle = wrap_angle(mean - mod.azimuth_offset_rad)
        if abs(angle) > tolerance_rad:
            problems.append(f"{mod.name}: module angle {math.degrees(angle):.2f} deg after "
                            f"calibration (limit {math.degrees(tolerance_rad):.2f} deg)")
    return problems


__all__ = ["Calibration", "CalibrationError", "ModuleReading", "measure_offsets",
           "offsets_text", "verify_offsets"]
