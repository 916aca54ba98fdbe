"""``yor doctor``: the pre-flight check a builder runs first, one line per check, one line per
problem with its fix.

It checks every configured device, read-only — it never enables, moves or configures anything:

* ``lift``      the Pico at ``lift.port`` (:mod:`yor_host.doctor.lift`);
* ``base``      the eight SPARKs on ``base.bus`` (:mod:`yor_host.doctor.base`);
* ``arm_left`` / ``arm_right``  each PiPER on its bus (:mod:`yor_host.doctor.arms`);
* ``grippers``  the U2D2 and both gripper servos (:mod:`yor_host.doctor.grippers`).

While ``yor supervise`` holds the devices (its single-instance lock,
:func:`yor_host.runtime.lock.supervisor_pid`) the doctor opens none of them and says so: the
runtime's own view of them (supervisor states, latched faults, feedback) is what ``yor state``
shows, and the doctor's reads (parameter requests on the base's bus, pings on the grippers'
bus) would share the wire with its control loops.

Every wait is bounded and runs on the clock given (``now_fn``/``sleep_fn``: real time, or a
lock-step simulator's clock); a device problem is reported, never raised.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Final

from yor_host.config import RobotConfig
from yor_host.core.errors import YorError
from yor_host.doctor.arms import check_arms
from yor_host.doctor.base import check_base
from yor_host.doctor.bus import BusOpener
from yor_host.doctor.grippers import check_grippers
from yor_host.doctor.lift import check_lift
from yor_host.doctor.report import Check, DoctorReport, Problem, Record, Status
from yor_host.hal.swerve_config import SwerveConfig, load_swerve_config
from yor_host.runtime.devices import open_bus_quick
from yor_host.runtime.lock import default_lock_path, supervisor_pid

DEVICES: Final[tuple[str, ...]] = ("lift", "base", "arm_left", "arm_right", "grippers")
"""Every device the doctor checks, in the order it checks them."""
GROUPS: Final[dict[str, tuple[str, ...]]] = {
    **{d: (d,) for d in DEVICES}, "arms": ("arm_left", "arm_right"),
    "arm": ("arm_left", "arm_right"), "gripper": ("grippers",)}
"""Names ``--only`` accepts, and the devices each stands for."""
BASE_TIMEOUT_S: Final[float] = 5.0
"""The base's verify bound: it returns as soon as every answer is in (a healthy base: its
listening window), and a silent controller costs only its retries; the bound is for a slow bus."""


def select_devices(names: Iterable[str]) -> tuple[str, ...]:
    """The devices ``names`` (from ``--only``) stand for, in check order; ValueError naming an
    unknown one and the choices."""
    chosen: set[str] = set()
    for raw in names:
        name = raw.strip()
        if not name:
            continue
        if name not in GROUPS:
            raise ValueError(f"unknown device {name!r}; choose from {', '.join(GROUPS)}")
        chosen.update(GROUPS[name])
    return tuple(d for d in DEVICES if d in chosen)


class _FnClock:
    """The :class:`~yor_host.core.clock.Clock` over ``now_fn``/``sleep_fn``."""

    def __init__(self, now_fn: Callable[[], float], sleep_fn: Callable[[float], None]) -> None:
        self._now = now_fn
        self._sleep = sleep_fn

    def now(self) -> float:
        return self._now()

    def sleep(self, dt_s: float) -> None:
        self._sleep(dt_s)


def run_doctor(
    cfg: RobotConfig,
    now_fn: Callable[[], float] = time.monotonic,
    timeout_s: float | None = None,
    *,
    sleep_fn: Callable[[float], None] = time.sleep,
    only: Iterable[str] | None = None,
    swerve_cfg: SwerveConfig | None = None,
    bus_opener: BusOpener = open_bus_quick,
    lock_path: str | Path | None = None,
    unavailable: Mapping[str, str] | None = None,
) -> DoctorReport:
    """Check the devices ``only`` names (default: every device, :data:`DEVICES`).

    ``timeout_s`` bounds the wait for each device (default: the lift's handshake timeout plus
    two seconds, the base's verify :data:`BASE_TIMEOUT_S`); ``now_fn``/``sleep_fn`` are the clock
    the waits run on. ``swerve_cfg``: the base's controllers (default ``base.toml``);
    ``bus_opener`` opens a CAN bus URL; ``lock_path``: ``yor supervise``'s lock file;
    ``unavailable``: devices left out and why (``--sim`` without them), listed as skipped.
    """
    devices = DEVICES if only is None else select_devices(only)
    report = DoctorReport()
    start = now_fn()
    pid = supervisor_pid(lock_path)
    if pid is not None:
        who = f"PID {pid}" if pid else "a starting process"
        lock = Path(lock_path) if lock_path is not None else default_lock_path()
        rec = Record(report, "supervise")
        rec.summary.update({"pid": pid, "lock": str(lock)})
        rec.problem("devices_free",
                    f"yor supervise is running ({who}, lock {lock}) and holds the devices: "
                    f"yor doctor opened none of {', '.join(devices)}",
                    "read the runtime's view with yor state; to run the pre-flight check, stop "
                    "it first (systemctl stop yor-supervise)")
        report.duration_s = now_fn() - start
        return report
    clock = _FnClock(now_fn, sleep_fn)
    if "lift" in devices:
        check_lift(cfg.lift, Record(report, "lift"), now_fn, sleep_fn, timeout_s)
    if "base" in devices:
        rec = Record(report, "base")
        try:
            swerve = swerve_cfg if swerve_cfg is not None else load_swerve_config()
        except (YorError, OSError) as e:
            rec.problem("base_toml", f"base.toml does not load: {e}",
                        "fix the key it names in base.toml (yor swerve verify reads it too)")
        else:
            check_base(cfg, swerve, rec, clock,
                       timeout_s if timeout_s is not None else BASE_TIMEOUT_S, opener=bus_opener)
    urls = {"left": cfg.arms.left_bus, "right": cfg.arms.right_bus}
    arms = [(side, urls[side], Record(report, f"arm_{side}")) for side in ("left", "right")
            if f"arm_{side}" in devices]
    if arms:
        check_arms(arms, cfg.arms, clock, opener=bus_opener)
    if "grippers" in devices:
        check_grippers(cfg.arms, cfg.arms.gripper_port, Record(report, "grippers"),
                       {side: Record(report, f"gripper_{side}") for side in ("left", "right")})
    for device, why in (unavailable or {}).items():
        Record(report, device).skipped("present", why)
    report.duration_s = now_fn() - start
    return report


__all__ = ["DEVICES", "GROUPS", "Check", "DoctorReport", "Problem", "Status", "run_doctor",
           "select_devices"]
