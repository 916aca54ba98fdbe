"""``yor swerve verify`` / ``configure``: the eight SPARKs checked against and set from base.toml.

``verify(bus, cfg, timeout_s)`` asks every configured CAN ID for its firmware version and reads
back every expected parameter (READ_PARAMETER_n_AND_m remote requests), while listening to the
statuses it sends; it never enables anything (no heartbeat). A controller passes when it answers
on a firmware generation the driver speaks (major >= ``firmware.major_min``), is the right
controller type, has no active or sticky fault, sends the statuses the driver relies on, and
every parameter reads back as configured. Everything else is one line naming the module, the
role, the CAN ID and the problem, e.g. ``FL drive (ID 1): parameter 13 (P 0) = 0.5, expected 0.04
(drive.kp in base.toml): run yor swerve configure``.

Controller type: parameter 155 *Product Id*, read as REV's product number, 2158 = SPARK MAX
(REV-11-2158), 2159 = SPARK Flex (REV-11-2159) [unconfirmed encoding; the emulator uses the same
table]. (GET_MOTOR_INTERFACE cannot tell a SPARK MAX from a SPARK Flex on a Dock.)

``configure(bus, cfg, persist=True)`` refuses a controller that fails the firmware or type check,
writes every parameter of its role (checking each result code and the value echoed back),
enables its status frames, reads everything back, and persists.

Requests go out at most one outstanding per controller (all eight in parallel), retried, with an
overall deadline: a silent controller costs its retries, never a hang.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import can

from yor_host.core.clock import Clock, RealClock
from yor_host.hal import spark_frames as sf
from yor_host.hal.spark import SparkBus, SparkController, read_pair_frame
from yor_host.hal.swerve_config import FEEDBACK_STATUS, Role, SwerveConfig

PRODUCT_ID_PARAM: Final[int] = sf.parameter("Product Id").id
CAN_ID_PARAM: Final[int] = sf.parameter("CAN ID").id
# REV product numbers as parameter 155 reads them [unconfirmed encoding].
PRODUCT_IDS: Final[dict[int, str]] = {2158: "SPARK_MAX", 2159: "SPARK_FLEX"}
TYPE_NAMES: Final[dict[str, str]] = {"SPARK_MAX": "SPARK MAX", "SPARK_FLEX": "SPARK Flex"}
UPDATE_HINT: Final[str] = "firmware 24.x or no answer: update to 25+ with REV Hardware Client"
CONFIGURE_HINT: Final[str] = "run yor swerve configure"


# -- request engine ---------------------------------------------------------------------------


@dataclass
class _Op:
    """One request to one controller: ``send`` returns the rx sequence, ``done(seq)`` says
    whether its reply is in. ``skip`` is checked before sending (a failed prerequisite).

    Retries back off: the n-th resend waits ``retry_s * backoff ** (n - 1)`` (50, 100, 200 ms
    by default), so a reply that is late (a loaded host, a bridge over TCP) is still taken; a
    silent controller fails after 0.75 s (four tries) instead of hammering the bus."""

    what: str
    send: Callable[[], int]
    done: Callable[[int], bool]
    skip: Callable[[], bool] = lambda: False
    retry_s: float = 0.05
    max_tries: int = 4
    backoff: float = 2.0
    tries: int = 0
    seq: int = -1
    sent_at: float = -math.inf
    state: str = "pending"  # pending, sent, done, failed, skipped


def _run(sparks: SparkBus, clock: Clock, queues: list[deque[_Op]], timeout_s: float,
         period_s: float, until: Callable[[], bool] = lambda: True,
         min_s: float = 0.0) -> float:
    """Run every queue (one outstanding op each) until all are finished, ``until()`` holds and
    ``min_s`` passed, or ``timeout_s``. Returns the time taken; unfinished ops become failed."""
    start = clock.now()
    while True:
        now = clock.now()
        sparks.service(now)
        busy = False
        for q in queues:
            while q:
                op = q[0]
                if op.state == "pending" and op.skip():
                    op.state = "skipped"
                    q.popleft()
                    continue
                if op.state == "sent" and op.done(op.seq):
                    op.state = "done"
                    q.popleft()
                    continue
                wait = op.retry_s * op.backoff ** max(op.tries - 1, 0)
                if op.state == "pending" or now - op.sent_at >= wait:
                    if op.tries >= op.max_tries:
                        op.state = "failed"
                        q.popleft()
                        continue
                    op.seq = op.send()
                    op.tries += 1
                    op.sent_at = now
                    op.state = "sent"
                break
            busy = busy or bool(q)
        elapsed = now - start
        if not busy and elapsed >= min_s and until():
            return elapsed
        if elapsed >= timeout_s:
            for q in queues:
                for op in q:
                    op.state = "failed"
                q.clear()
            return elapsed
        clock.sleep(period_s)


def _fw_op(ctrl: SparkController) -> _Op:
    def done(seq: int) -> bool:
        return ctrl.firmware is not None and ctrl.firmware.seq > seq

    return _Op("GET_FIRMWARE_VERSION", ctrl.request_firmware_version, done)


def _read_op(ctrl: SparkController, wanted: list[int],
             skip: Callable[[], bool] = lambda: False) -> _Op:
    def send() -> int:
        return ctrl.request_parameter(wanted[0])

    def done(seq: int) -> bool:
        return all(ctrl.parameter_after(p, seq) is not None for p in wanted)

    return _Op(read_pair_frame(wanted[0]), send, done, skip)


def _write_op(ctrl: SparkController, param_id: int, raw: int) -> _Op:
    def send() -> int:
        return ctrl.write_parameter_raw(param_id, raw)

    def done(seq: int) -> bool:
        return ctrl.write_result_after(param_id, seq) is not None

    return _Op(f"write parameter {param_id}", send, done)


def _statuses_op(ctrl: SparkController, mask: int, enabled: int) -> _Op:
    def send() -> int:
        return ctrl.set_statuses_enabled(mask, enabled)

    def done(seq: int) -> bool:
        r = ctrl.statuses_enabled_result
        return r is not None and r.seq > seq

    return _Op("SET_STATUSES_ENABLED", send, done)


def _persist_op(ctrl: SparkController) -> _Op:
    def done(seq: int) -> bool:
        r = ctrl.persist_result
        return r is not None and r.seq > seq

    # REV: persisting "may take up to a second"; one try, no blind repeat of a flash write
    return _Op("PERSIST_PARAMETERS", ctrl.persist, done, retry_s=1.5, max_tries=1)


def _clear_op(ctrl: SparkController) -> _Op:
    def send() -> int:
        ctrl.clear_faults()
        return ctrl.rx_seq

    return _Op("CLEAR_FAULTS", send, lambda seq: True, retry_s=0.0, max_tries=1)


def _controller(sparks: SparkBus, device_id: int, role: Role, name: str) -> SparkController:
    existing = sparks.controller(device_id)
    if existing is not None:
        return existing
    return SparkController(sparks, device_id, role.value, name)


def _spark_bus(bus: can.BusABC | SparkBus) -> SparkBus:
    return bus if isinstance(bus, SparkBus) else SparkBus(bus)


def _format(param_id: int, raw: int) -> str:
    value = sf.unpack_parameter_value(param_id, raw)
    if isinstance(value, float):
        return f"{value:.6g}"
    return repr(value)


def _same(param_id: int, expected: int, actual: int) -> bool:
    if expected == actual:
        return True
    if sf.parameter(param_id).type is sf.ParamType.FLOAT32:
        a = sf.unpack_parameter_value(param_id, expected)
        b = sf.unpack_parameter_value(param_id, actual)
        assert isinstance(a, float) and isinstance(b, float)
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)
    return False


# -- reports ----------------------------------------------------------------------------------


@dataclass
class ControllerReport:
    """What verify or configure found for one controller; ``problems`` are full lines."""

    module: str
    role: str
    device_id: int
    expected_type: str
    answered: bool = False
    firmware: str | None = None
    controller_type: str | None = None
    faults: tuple[str, ...] = ()
    sticky_faults: tuple[str, ...] = ()
    parameters_checked: int = 0
    parameters_wrong: list[dict[str, Any]] = field(default_factory=list)
    parameters_written: int = 0
    persisted: bool = False
    problems: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.module} {self.role} (ID {self.device_id})"

    @property
    def ok(self) -> bool:
        return not self.problems

    def problem(self, text: str) -> None:
        self.problems.append(f"{self.label}: {text}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "module": self.module, "role": self.role, "device_id": self.device_id,
            "expected_type": self.expected_type, "ok": self.ok, "answered": self.answered,
            "firmware": self.firmware, "controller_type": self.controller_type,
            "faults": list(self.faults), "sticky_faults": list(self.sticky_faults),
            "parameters_checked": self.parameters_checked,
            "parameters_wrong": list(self.parameters_wrong),
            "parameters_written": self.parameters_written, "persisted": self.persisted,
            "problems": list(self.problems),
        }


@dataclass
class VerifyReport:
    """The whole base: ``ok`` only when every controller passed and no stranger answered."""

    action: str  # "verify" or "configure"
    controllers: list[ControllerReport]
    other_problems: list[str] = field(default_factory=list)
    duration_s: float = 0.0

    @property
    def problems(self) -> list[str]:
        return [p for c in self.controllers for p in c.problems] + list(self.other_problems)

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        """A readable summary: one line per controller, then every problem."""
        out = []
        for c in self.controllers:
            state = "ok" if c.ok else f"{len(c.problems)} problem(s)"
            fw = c.firmware or "?"
            kind = TYPE_NAMES.get(c.controller_type or "", c.controller_type or "?")
            out.append(f"{c.label}: {state} (firmware {fw}, {kind}, "
                       f"{c.parameters_checked} parameters checked)")
        out += self.problems
        verdict = "passed" if self.ok else f"FAILED ({len(self.problems)} problem(s))"
        out.append(f"swerve {self.action} {verdict} in {self.duration_s:.2f} s")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"action": self.action, "ok": self.ok, "duration_s": round(self.duration_s, 3),
                "problems": self.problems,
                "controllers": [c.to_dict() for c in self.controllers]}


# -- checks -----------------------------------------------------------------------------------


@dataclass
class _Target:
    module: str
    role: Role
    ctrl: SparkController
    report: ControllerReport
    start_seq: int
    expected: dict[int, int]
    keys: dict[int, str]

    def fresh_firmware(self) -> int | None:
        fw = self.ctrl.firmware
        return None if fw is None or fw.seq <= self.start_seq else fw.major

    def read_ops(self, gate: Callable[[], bool]) -> list[_Op]:
        firsts = sorted({p - p % 2 for p in self.expected})
        return [_read_op(self.ctrl, [p for p in (f, f + 1) if p in self.expected], gate)
                for f in firsts]


def _targets(sparks: SparkBus, cfg: SwerveConfig) -> list[_Target]:
    out = []
    for module, role, device in cfg.controllers():
        name = f"{module} {role.value} (ID {device})"
        ctrl = _controller(sparks, device, role, name)
        c = cfg.controller(role)
        expected = cfg.expected_parameters(role, module)
        expected.setdefault(PRODUCT_ID_PARAM, 0)  # read for the type check, not compared
        keys = {s.param_id: s.key for s in cfg.parameter_settings(role)}
        keys[CAN_ID_PARAM] = f"modules.{module}.{role.value}_id"
        report = ControllerReport(module, role.value, device, c.controller)
        out.append(_Target(module, role, ctrl, report, ctrl.rx_seq, expected, keys))
    return out


def _firmware_ok(t: _Target, cfg: SwerveConfig, heard_since: float, window_s: float) -> bool:
    """Firmware and presence checks; False when nothing further can be checked."""
    r, st = t.report, t.ctrl.status
    fw = t.ctrl.firmware if t.fresh_firmware() is not None else None
    heard = st.last_frame_s >= heard_since
    r.answered = heard or fw is not None
    if fw is not None:
        r.firmware = str(fw)
    if not r.answered:
        r.problem(f"silent: no frame at all within {window_s:.2f} s (check power, CAN wiring "
                  f"and termination, and the CAN ID; {UPDATE_HINT})")
        return False
    if fw is None:
        legacy = st.status0 is None and (st.legacy_status0 is not None or st.unknown_frames)
        what = (" and it sends only pre-25 status frames" if legacy else "")
        r.problem(f"no reply to GET_FIRMWARE_VERSION{what}: {UPDATE_HINT}")
        return False
    if fw.major < cfg.firmware_major_min:
        r.problem(f"firmware {fw} is older than {cfg.firmware_major_min}: the driver speaks "
                  f"only the 25+ frame set ({UPDATE_HINT})")
        return False
    return True


def _type_ok(t: _Target) -> bool:
    r = t.report
    got = t.ctrl.parameter_after(PRODUCT_ID_PARAM, t.start_seq)
    if got is None:
        r.problem(f"no reply reading parameter {PRODUCT_ID_PARAM} (Product Id): cannot tell "
                  f"a SPARK MAX from a SPARK Flex")
        return False
    kind = PRODUCT_IDS.get(int(got.raw))
    r.controller_type = kind or f"product {got.raw}"
    if kind != r.expected_type:
        actual = TYPE_NAMES.get(kind or "", f"an unknown product ({got.raw})")
        r.problem(f"answers as a {actual}, expected a {TYPE_NAMES[r.expected_type]} for the "
                  f"{r.module} {r.role}: CAN IDs swapped or mis-set? (set it to ID "
                  f"{r.device_id} with REV Hardware Client; parameters not compared)")
        return False
    return True


def _status_checks(t: _Target, cfg: SwerveConfig, since: float,
                   allow_sticky_faults: bool) -> None:
    r, st = t.report, t.ctrl.status
    needed = ("STATUS_0", "STATUS_1", FEEDBACK_STATUS[cfg.controller(t.role).feedback_sensor])
    for name in needed:
        if st.arrival_s(name) < since:
            r.problem(f"{name} not received (the driver relies on it; status frames not "
                      f"enabled? {CONFIGURE_HINT})")
    s1 = st.status1
    if s1 is not None and s1.arrival_s >= since:
        r.faults, r.sticky_faults = s1.faults, s1.sticky_faults
        if s1.faults:
            r.problem(f"active fault(s) {', '.join(s1.faults)}: find and remove the cause")
        if s1.sticky_faults and not allow_sticky_faults:
            r.problem(f"sticky (latched) fault(s) {', '.join(s1.sticky_faults)}: find the "
                      "cause, then clear them (yor swerve configure --clear-faults)")
    s0 = st.status0
    if s0 is not None and s0.primary_heartbeat_lock:
        r.problem("locked to the roboRIO heartbeat (0x01011840): it ignores the Secondary "
                  "Heartbeat until power-cycled; remove whatever sends it")


def _parameter_checks(t: _Target) -> None:
    r = t.report
    missing = []
    for pid, raw in sorted(t.expected.items()):
        if pid == PRODUCT_ID_PARAM:
            continue
        p = sf.parameter(pid)
        got = t.ctrl.parameter_after(pid, t.start_seq)
        if got is None:
            missing.append(f"{pid} ({p.name})")
            continue
        r.parameters_checked += 1
        if not _same(pid, raw, got.raw):
            key = t.keys.get(pid, "base.toml")
            r.parameters_wrong.append({"param_id": pid, "name": p.name, "key": key,
                                       "expected": sf.unpack_parameter_value(pid, raw),
                                       "actual": got.value})
            r.problem(f"parameter {pid} ({p.name}) = {_format(pid, got.raw)}, expected "
                      f"{_format(pid, raw)} ({key} in base.toml): {CONFIGURE_HINT}")
    if missing and r.parameters_checked == 0:
        r.problem("no reply to any parameter read (READ_PARAMETER_n_AND_m remote requests)")
    elif missing:
        r.problem(f"no reply reading parameter(s) {', '.join(missing)}")


def _strangers(sparks: SparkBus, cfg: SwerveConfig, since: float) -> list[str]:
    return [f"unexpected SPARK on ID {dev}: not in base.toml (a controller with a wrong CAN ID? "
            f"set it with REV Hardware Client)"
            for dev, t in sorted(sparks.seen.items())
            if t >= since and dev not in cfg.device_ids]


# -- verify -----------------------------------------------------------------------------------


def verify(bus: can.BusABC | SparkBus, swerve_cfg: SwerveConfig, timeout_s: float = 2.0, *,
           clock: Clock | None = None, listen_s: float = 0.3, period_s: float = 0.005,
           allow_sticky_faults: bool = False) -> VerifyReport:
    """Check the eight controllers against ``swerve_cfg`` (see the module docstring).

    ``listen_s``: how long at least to listen to statuses (STATUS_1 comes every 100 ms when
    configured, 250 ms by default); ``timeout_s`` bounds the whole run.
    """
    clk: Clock = clock if clock is not None else RealClock()
    sparks = _spark_bus(bus)
    targets = _targets(sparks, swerve_cfg)
    since = clk.now()
    queues: list[deque[_Op]] = []
    for t in targets:
        fw_op = _fw_op(t.ctrl)

        def gate(op: _Op = fw_op, t: _Target = t) -> bool:
            major = t.fresh_firmware()
            return op.state != "done" or not isinstance(major, int) or (
                major < swerve_cfg.firmware_major_min)

        queues.append(deque([fw_op, *t.read_ops(gate)]))

    def statuses_in() -> bool:
        return all(t.ctrl.status.arrival_s("STATUS_1") >= since for t in targets
                   if t.ctrl.status.last_frame_s >= since)

    elapsed = _run(sparks, clk, queues, timeout_s, period_s, until=statuses_in, min_s=listen_s)
    for t in targets:  # one line per root cause: no status/parameter lines for a wrong node
        if _firmware_ok(t, swerve_cfg, since, elapsed) and _type_ok(t):
            _status_checks(t, swerve_cfg, since, allow_sticky_faults)
            _parameter_checks(t)
    return VerifyReport("verify", [t.report for t in targets],
                        _strangers(sparks, swerve_cfg, since), elapsed)


# -- configure --------------------------------------------------------------------------------


def configure(bus: can.BusABC | SparkBus, swerve_cfg: SwerveConfig, persist: bool = True, *,
              clock: Clock | None = None, timeout_s: float = 10.0, period_s: float = 0.005,
              clear_faults: bool = False) -> VerifyReport:
    """Write every parameter of base.toml to every controller, check each result code, enable
    the status frames, read everything back and (``persist``) save it to flash.

    Each controller first passes the firmware and type checks (a 24.x controller or one that
    answers as the wrong type is refused: writing drive settings into an azimuth would be
    worse than nothing). ``clear_faults`` also clears the sticky faults afterwards.
    """
    clk: Clock = clock if clock is not None else RealClock()
    sparks = _spark_bus(bus)
    targets = _targets(sparks, swerve_cfg)
    since = clk.now()
    # Phase 1: firmware and type (Product Id).
    queues: list[deque[_Op]] = []
    for t in targets:
        queues.append(deque([_fw_op(t.ctrl), _read_op(t.ctrl, [PRODUCT_ID_PARAM])]))
    elapsed = _run(sparks, clk, queues, timeout_s, period_s)
    ready = [t for t in targets
             if _firmware_ok(t, swerve_cfg, since, elapsed) and _type_ok(t)]
    # Phase 2: writes, statuses, persist (after a read-back), in parallel per controller.
    queues = []
    writes: dict[int, list[tuple[_Op, int, int]]] = {}
    for t in ready:
        ctrl = t.ctrl
        q: deque[_Op] = deque()
        writes[id(t)] = []
        for s in swerve_cfg.parameter_settings(t.role):
            op = _write_op(ctrl, s.param_id, s.raw)
            q.append(op)
            writes[id(t)].append((op, s.param_id, s.raw))
        mask, enabled = swerve_cfg.status_enable(t.role)
        q.append(_statuses_op(ctrl, mask, enabled))
        t.start_seq = ctrl.rx_seq  # read-backs must be newer than the writes
        q.extend(t.read_ops(lambda: False))
        queues.append(q)
    elapsed += _run(sparks, clk, queues, timeout_s, period_s)
    for t in ready:
        r, ctrl = t.report, t.ctrl
        for op, pid, raw in writes[id(t)]:
            p = sf.parameter(pid)
            got = ctrl.write_result_after(pid, op.seq) if op.state == "done" else None
            if got is None:
                r.problem(f"no reply to the write of parameter {pid} ({p.name})")
            elif not got.ok:
                r.problem(f"write of parameter {pid} ({p.name}) = {_format(pid, raw)} refused: "
                          f"{got.result}")
            elif not _same(pid, raw, got.raw):
                r.problem(f"parameter {pid} ({p.name}) reads {_format(pid, got.raw)} after "
                          f"writing {_format(pid, raw)}")
            else:
                r.parameters_written += 1
        ser = ctrl.statuses_enabled_result
        if ser is None or ser.result_code != 0:
            r.problem("SET_STATUSES_ENABLED " + ("not answered" if ser is None else
                                                 f"refused (result code {ser.result_code})"))
        _parameter_checks(t)
    # Phase 3: persist only what read back right; then optionally clear sticky faults.
    queues = []
    for t in ready:
        q = deque()
        if persist and t.report.ok:
            q.append(_persist_op(t.ctrl))
        if clear_faults:
            q.append(_clear_op(t.ctrl))
        queues.append(q)
    elapsed += _run(sparks, clk, queues, timeout_s, period_s)
    for t in ready:
        res = t.ctrl.persist_result
        if persist and t.report.ok:
            if res is None or res.seq <= t.start_seq:
                t.report.problem("no reply to PERSIST_PARAMETERS: the settings are active but "
                                 "would be lost at power-off")
            elif res.result_code != 0:
                t.report.problem(f"PERSIST_PARAMETERS failed (result code {res.result_code})")
            else:
                t.report.persisted = True
    return VerifyReport("configure", [t.report for t in targets],
                        _strangers(sparks, swerve_cfg, since), elapsed)


def clear_faults(bus: can.BusABC | SparkBus, swerve_cfg: SwerveConfig) -> None:
    """CLEAR_FAULTS to every configured controller (sticky bits; active conditions stay)."""
    sparks = _spark_bus(bus)
    for module, role, device in swerve_cfg.controllers():
        _controller(sparks, device, role, f"{module} {role.value} (ID {device})").clear_faults()
