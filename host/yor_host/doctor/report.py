"""What ``yor doctor`` reports: one :class:`Check` per check and device, one :class:`Problem`
(with its fix) per thing to repair, gathered in a :class:`DoctorReport`.

Every device check records through a :class:`Record` bound to its device name (``lift``,
``base``, ``arm_left``, ``arm_right``, ``grippers``), so the checks never build report lines
themselves and the text and JSON forms stay one format.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

Status = Literal["ok", "problem", "info", "skipped"]

STOPPED: str = "not checked: an earlier check failed"


@dataclass(frozen=True)
class Problem:
    """Something to fix before running: which device, which check, what is wrong, how to fix."""

    device: str
    check: str
    message: str
    fix: str

    def line(self) -> str:
        return f"{self.device}: {self.message} — {self.fix}"


@dataclass(frozen=True)
class Check:
    """One check's outcome: ``ok``, ``problem`` (listed in problems too), ``info``, ``skipped``."""

    device: str
    check: str
    status: Status
    detail: str


@dataclass
class DoctorReport:
    """The outcome of ``run_doctor``; ``ok`` is True when there are no problems."""

    problems: list[Problem] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    devices: dict[str, dict[str, object]] = field(default_factory=dict)
    duration_s: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict[str, object]:
        """One JSON object for ``yor doctor --json``."""
        return {
            "ok": self.ok,
            "problems": [asdict(p) for p in self.problems],
            "checks": [asdict(c) for c in self.checks],
            "devices": self.devices,
            "duration_s": round(self.duration_s, 3),
        }

    def text(self) -> str:
        """The readable summary: every check, then one line per problem with its fix."""
        n = len(self.problems)
        head = "yor doctor: all checks passed" if self.ok else (
            f"yor doctor: {n} problem{'s' if n != 1 else ''}")
        lines = [head]
        order: dict[str, int] = {}
        for c in self.checks:  # grouped by device (arms are checked side by side)
            order.setdefault(c.device, len(order))
        rows = _fold_skipped(sorted(self.checks, key=lambda c: order[c.device]))
        dev_w = max((len(c.device) for c in rows), default=0)
        width = max((len(c.check) for c in rows), default=0)
        for c in rows:
            lines.append(f"  {c.device:<{dev_w}}  {c.check:<{width}}  {c.status:<8} {c.detail}")
        if self.problems:
            lines.append("to fix:")
            lines.extend(f"  {p.line()}" for p in self.problems)
        return "\n".join(lines)


def _fold_skipped(checks: list[Check]) -> list[Check]:
    """Consecutive checks of one device skipped for the same reason as one row
    (``port_opens..homed``), so a device that is not there takes two lines, not ten."""
    out: list[Check] = []
    run: list[Check] = []

    def flush() -> None:
        if len(run) > 1:
            out.append(Check(run[0].device, f"{run[0].check}..{run[-1].check}", "skipped",
                             run[0].detail))
        else:
            out.extend(run)
        run.clear()

    for c in checks:
        if run and not (c.status == "skipped" and c.device == run[0].device
                        and c.detail == run[0].detail):
            flush()
        if c.status == "skipped":
            run.append(c)
        else:
            out.append(c)
    flush()
    return out


class Record:
    """Collects one device's checks and problems into the report."""

    def __init__(self, report: DoctorReport, device: str) -> None:
        self.report = report
        self.device = device
        self.summary: dict[str, object] = report.devices.setdefault(device, {})

    def ok(self, check: str, detail: str) -> None:
        self.report.checks.append(Check(self.device, check, "ok", detail))

    def info(self, check: str, detail: str) -> None:
        self.report.checks.append(Check(self.device, check, "info", detail))

    def skipped(self, check: str, detail: str = STOPPED) -> None:
        self.report.checks.append(Check(self.device, check, "skipped", detail))

    def problem(self, check: str, message: str, fix: str) -> None:
        self.report.checks.append(Check(self.device, check, "problem", message))
        self.report.problems.append(Problem(self.device, check, message, fix))

    def skip_all(self, checks: tuple[str, ...], detail: str = STOPPED) -> None:
        for check in checks:
            self.skipped(check, detail)


def finite(value: float, digits: int = 4) -> float | None:
    """``value`` rounded for JSON, None when it is not finite (JSON has no inf/NaN)."""
    return round(value, digits) if math.isfinite(value) else None
