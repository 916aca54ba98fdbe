"""`yor firmware check` and `yor firmware flash`: compile, test and deploy the lift firmware."""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Collection, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, cast

from yor_host.core.errors import ToolError
from yor_host.core.resources import package_path

CHECKS = ("compile", "tests_cpython", "tests_micropython", "test_counts", "mypy_board")
"""Every check, in the order ``check()`` runs them."""

SUMMARY_RE = re.compile(r"^(\d+) passed, (\d+) failed$")
"""The runner's last line (firmware/pico_lift/tests/runner.py)."""

SIM_HINT = "pip install -e ./sim (the yor-sim distribution in this repository)"
DEV_HINT = "pip install 'yor[dev]'"
MPREMOTE_HINT = "pip install mpremote (the robot's install, pip install ., brings it)"

Progress = Callable[[str], None]


class FirmwareToolError(ToolError):
    """A firmware tool could not do what was asked; the message says what and why."""


class ToolMissingError(FirmwareToolError):
    """An external program (mpy-cross, micropython, mpremote) is not installed."""


class FlashError(FirmwareToolError):
    """Deploying the firmware failed."""


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def default_firmware_dir() -> Path:
    """The lift firmware as shipped: ``yor_firmware`` package data (``pico_lift``), found by the
    one resolver; raises :class:`yor_host.core.errors.ResourceNotFoundError` if it is missing."""
    return package_path("yor_firmware", "pico_lift")


def find_tool(name: str, hint: str) -> str:
    """A program next to the running interpreter (the venv's bin), else on PATH."""
    beside = Path(sys.executable).parent / name
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    found = shutil.which(name)
    if found:
        return found
    raise ToolMissingError(f"'{name}' not found next to {sys.executable} or on PATH: {hint}")


def firmware_files(firmware_dir: Path) -> list[Path]:
    """Files that go onto the board, relative: main.py and lib/**.py (never tests)."""
    files = [Path("main.py")] if (firmware_dir / "main.py").is_file() else []
    lib = firmware_dir / "lib"
    if lib.is_dir():
        for path in sorted(lib.rglob("*.py")):
            rel = path.relative_to(firmware_dir)
            if "__pycache__" not in rel.parts:
                files.append(rel)
    return files


def _tail(text: str, lines: int = 20) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


# -- check -----------------------------------------------------------------------------------------


@dataclass
class CheckOutcome:
    """One check: passed or not, its counts and what went wrong."""

    name: str
    passed: bool
    messages: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    tests: list[str] = field(default_factory=list)
    """For test runs: ``PASS module.name`` / ``FAIL module.name`` lines in the order run."""
    duration_s: float = 0.0


@dataclass
class CheckResult:
    """Every check that ran; ``passed`` only when all of them passed."""

    firmware_dir: str
    checks: list[CheckOutcome]
    duration_s: float = 0.0

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(c.passed for c in self.checks)

    def outcome(self, name: str) -> CheckOutcome:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` object: snake_case keys, durations in seconds."""
        checks = []
        for c in self.checks:
            d = asdict(c)
            del d["tests"]  # long; the counts and the failures' messages say what matters
            d["duration_s"] = round(c.duration_s, 3)
            checks.append(d)
        return {
            "firmware_dir": self.firmware_dir,
            "passed": self.passed,
            "duration_s": round(self.duration_s, 3),
            "checks": checks,
        }


def check(
    firmware_dir: str | os.PathLike[str] | None = None,
    *,
    only: Collection[str] | None = None,
    timeout_s: float = 300.0,
    progress: Progress | None = None,
) -> CheckResult:
    """Check the firmware without a Pico (docs/design.md; ARCHITECTURE "Firmware checks").

    - ``compile``: every .py under the tree compiles with ``mpy-cross -march=armv6m``;
    - ``tests_cpython`` / ``tests_micropython``: ``tests/runner.py`` under each interpreter
      reports no failure;
    - ``test_counts``: both ran the same, non-empty list of tests;
    - ``mypy_board``: ``mypy --config-file <fw>/mypy.ini <fw>/lib/board_rp2.py``.
    ``only`` selects checks by name (``test_counts`` needs both test runs). ``timeout_s`` bounds
    each subprocess.
    """
    say = progress or _stderr
    fw = Path(firmware_dir) if firmware_dir is not None else default_firmware_dir()
    fw = fw.resolve()
    selected = [c for c in CHECKS if only is None or c in only]
    unknown = set(only or ()) - set(CHECKS)
    if unknown:
        raise ValueError(f"unknown check(s) {sorted(unknown)}; known: {', '.join(CHECKS)}")
    started = time.monotonic()
    outcomes: list[CheckOutcome] = []
    runs: dict[str, CheckOutcome] = {}
    for name in selected:
        t0 = time.monotonic()
        say(f"firmware check: {name} ...")
        if name == "compile":
            outcome = _check_compile(fw, timeout_s)
        elif name in ("tests_cpython", "tests_micropython"):
            outcome = _check_tests(fw, name, timeout_s)
            runs[name] = outcome
        elif name == "test_counts":
            outcome = _check_counts(runs)
        else:
            outcome = _check_mypy(fw, timeout_s)
        outcome.duration_s = time.monotonic() - t0
        say(
            f"firmware check: {name} {'ok' if outcome.passed else 'FAILED'}"
            + "".join(f"\n  {m}" for m in outcome.messages if not outcome.passed)
        )
        outcomes.append(outcome)
    return CheckResult(str(fw), outcomes, time.monotonic() - started)


def _check_compile(fw: Path, timeout_s: float) -> CheckOutcome:
    outcome = CheckOutcome("compile", passed=False)
    try:
        mpy_cross = find_tool("mpy-cross", DEV_HINT)
    except ToolMissingError as exc:
        outcome.messages.append(f"not checked: {exc}")
        return outcome
    sources = sorted(p.relative_to(fw) for p in fw.rglob("*.py") if "__pycache__" not in p.parts)
    if not sources:
        outcome.messages.append(f"no .py files under {fw}")
        return outcome

    with tempfile.TemporaryDirectory(prefix="yor-mpy-") as out_dir:

        def compile_one(index_rel: tuple[int, Path]) -> str | None:
            index, rel = index_rel
            argv = [mpy_cross, "-march=armv6m", "-o", f"{out_dir}/{index}.mpy", str(rel)]
            try:
                r = subprocess.run(argv, cwd=fw, capture_output=True, text=True, timeout=timeout_s)
            except subprocess.TimeoutExpired:
                return f"{rel}: mpy-cross timed out after {timeout_s:.0f} s"
            if r.returncode != 0:
                return f"{rel}: {_tail(r.stderr + r.stdout, 6)}"
            return None

        with ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 2)) as pool:
            errors = [e for e in pool.map(compile_one, enumerate(sources)) if e]
    outcome.messages.extend(errors)
    outcome.counts = {"files": len(sources), "failed": len(errors)}
    outcome.passed = not errors
    return outcome


def _check_tests(fw: Path, name: str, timeout_s: float) -> CheckOutcome:
    outcome = CheckOutcome(name, passed=False)
    runner = fw / "tests" / "runner.py"
    if not runner.is_file():
        outcome.messages.append(f"not checked: missing {runner}")
        return outcome
    env = dict(os.environ)
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # keep __pycache__ out of the firmware tree
    if name == "tests_cpython":
        argv = [sys.executable, "runner.py"]
    else:
        try:
            argv = [find_tool("micropython", SIM_HINT), "runner.py"]
        except ToolMissingError as exc:
            outcome.messages.append(f"not checked: {exc}")
            return outcome
        # Only the firmware's lib: no ~/.micropython/lib, no simulator modules.
        env["MICROPYPATH"] = str(fw / "lib")
    try:
        r = subprocess.run(
            argv, cwd=runner.parent, env=env, capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        outcome.messages.append(f"{argv[0]} runner.py timed out after {timeout_s:.0f} s")
        return outcome
    lines = r.stdout.splitlines()
    outcome.tests = [ln for ln in lines if ln.startswith(("PASS ", "FAIL "))]
    summary = next((ln.strip() for ln in reversed(lines) if ln.strip()), "")
    m = SUMMARY_RE.match(summary)
    if m is None:
        outcome.messages.append(
            f"runner printed no 'N passed, N failed' line (exit {r.returncode}):\n"
            + _tail(r.stdout + "\n" + r.stderr)
        )
        return outcome
    passed, failed = int(m.group(1)), int(m.group(2))
    outcome.counts = {"passed": passed, "failed": failed}
    if failed:
        outcome.messages.extend(_failure_blocks(lines))
    if passed == 0:
        outcome.messages.append("no test ran")
    if r.returncode != 0 and not failed and passed:
        outcome.messages.append(f"runner exited {r.returncode}: {_tail(r.stderr, 6)}")
    outcome.passed = failed == 0 and passed > 0 and r.returncode == 0
    return outcome


def _failure_blocks(lines: list[str]) -> list[str]:
    """Each FAIL line with the traceback printed after it (up to the next PASS/FAIL)."""
    blocks: list[str] = []
    current: list[str] | None = None
    for line in lines:
        if line.startswith(("PASS ", "FAIL ")) or SUMMARY_RE.match(line):
            if current is not None:
                blocks.append("\n".join(current))
            current = [line[5:]] if line.startswith("FAIL ") else None
        elif current is not None:
            current.append(line)
    if current is not None:
        blocks.append("\n".join(current))
    return blocks


def _check_counts(runs: dict[str, CheckOutcome]) -> CheckOutcome:
    outcome = CheckOutcome("test_counts", passed=False)
    cp, mp = runs.get("tests_cpython"), runs.get("tests_micropython")
    if cp is None or mp is None:
        outcome.messages.append("not checked: needs both tests_cpython and tests_micropython")
        return outcome
    n_cp, n_mp = len(cp.tests), len(mp.tests)
    outcome.counts = {"cpython": n_cp, "micropython": n_mp}
    names_cp = {t[5:] for t in cp.tests}
    names_mp = {t[5:] for t in mp.tests}
    if n_cp == 0 or n_mp == 0:
        outcome.messages.append(f"no tests ran (cpython {n_cp}, micropython {n_mp})")
    elif n_cp != n_mp or names_cp != names_mp:
        outcome.messages.append(f"CPython ran {n_cp} tests, MicroPython {n_mp}")
        for t in sorted(names_cp - names_mp):
            outcome.messages.append(f"only under CPython: {t}")
        for t in sorted(names_mp - names_cp):
            outcome.messages.append(f"only under MicroPython: {t}")
    else:
        outcome.passed = True
    return outcome


STUB_DISTS = ("micropython-rp2-rpi_pico-stubs", "micropython-stdlib-stubs")


def make_stub_dirs(root: Path) -> dict[str, str]:
    """Symlink the installed stubs into the layout firmware/pico_lift/mypy.ini expects.

    Returns the environment for mypy: YOR_MPY_STUBS (board modules: machine, rp2, ...) and
    YOR_MPY_TYPESHED (MicroPython's stdlib/ and stubs/ as mypy's typeshed).
    """
    stubs, typeshed = root / "stubs", root / "typeshed"
    stubs.mkdir()
    typeshed.mkdir()
    for dist_name in STUB_DISTS:
        dist = importlib.metadata.distribution(dist_name)
        for top in sorted({Path(str(f)).parts[0] for f in dist.files or []}):
            src = Path(str(dist.locate_file(top)))
            if top in ("stdlib", "stubs"):
                (typeshed / top).symlink_to(src)
            elif top.endswith(".pyi") or (src.is_dir() and not top.endswith(".dist-info")):
                if top != "__pycache__":
                    (stubs / top).symlink_to(src)
    return {"YOR_MPY_STUBS": str(stubs), "YOR_MPY_TYPESHED": str(typeshed)}


def _check_mypy(fw: Path, timeout_s: float) -> CheckOutcome:
    outcome = CheckOutcome("mypy_board", passed=False)
    config, board = fw / "mypy.ini", fw / "lib" / "board_rp2.py"
    if not config.is_file():
        outcome.messages.append("not checked: missing mypy.ini")
        return outcome
    if not board.is_file():
        outcome.messages.append("not checked: missing lib/board_rp2.py")
        return outcome
    env = dict(os.environ)
    stub_tmp = None
    if not {"YOR_MPY_STUBS", "YOR_MPY_TYPESHED"} <= set(env):
        stub_tmp = tempfile.TemporaryDirectory(prefix="yor-mpy-stubs-")
        try:
            env.update(make_stub_dirs(Path(stub_tmp.name)))
        except importlib.metadata.PackageNotFoundError as e:
            stub_tmp.cleanup()
            outcome.messages.append(f"not checked: MicroPython stubs not installed ({e}): "
                                    f"{DEV_HINT}")
            return outcome
    needed = sorted(
        set(re.findall(r"\$(\w+)", config.read_text())) - {"MYPY_CONFIG_FILE_DIR"} - set(env)
    )
    if needed:
        outcome.messages.append(
            "not checked: mypy.ini uses unset "
            + ", ".join(f"${n}" for n in needed)
            + " (stub directories; mypy.ini says how to make them)"
        )
        return outcome
    if importlib.util.find_spec("mypy") is None:
        outcome.messages.append(f"not checked: mypy is not installed: {DEV_HINT}")
        return outcome
    # From two levels up, as `mypy --config-file firmware/pico_lift/mypy.ini ...` at the repo root.
    cwd = fw.parent.parent
    argv = [
        sys.executable,
        "-m",
        "mypy",
        "--config-file",
        str(config.relative_to(cwd)),
        str(board.relative_to(cwd)),
    ]
    try:
        r = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout_s,
                           env=env)
    except subprocess.TimeoutExpired:
        outcome.messages.append(f"mypy timed out after {timeout_s:.0f} s")
        return outcome
    finally:
        if stub_tmp is not None:
            stub_tmp.cleanup()
    errors = [ln for ln in r.stdout.splitlines() if ": error:" in ln]
    outcome.counts = {"errors": len(errors)}
    if r.returncode != 0:
        outcome.messages.extend(errors or [_tail(r.stdout + r.stderr)])
    outcome.passed = r.returncode == 0
    return outcome


# -- flash -----------------------------------------------------------------------------------------


@dataclass
class FlashedFile:
    path: str
    """Path on the board, relative to its root (``lib/lift/app.py``)."""
    size_bytes: int
    sha256: str
    verified_by: str
    """``"sha256"`` when the board hashed its copy, ``"size"`` when it has no hashlib."""


@dataclass
class FlashResult:
    port: str
    firmware_dir: str
    files: list[FlashedFile]
    maintenance_requested: bool
    """True when the board ran the lift firmware and was asked into maintenance first."""
    reset: bool
    duration_s: float

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["duration_s"] = round(self.duration_s, 3)
        return d


def mpremote_command() -> list[str]:
    """How to run mpremote: this interpreter's module, else the program on PATH."""
    if importlib.util.find_spec("mpremote") is not None:
        return [sys.executable, "-m", "mpremote"]
    try:
        return [find_tool("mpremote", MPREMOTE_HINT)]
    except ToolMissingError as exc:
        raise FlashError(str(exc)) from None


def lift_protocol() -> ModuleType:
    """The firmware's own protocol module: installed ``yor_lift_fw``, else this checkout's."""
    try:
        from yor_lift_fw import protocol

        return cast(ModuleType, protocol)
    except ImportError:
        pass
    lib = default_firmware_dir() / "lib" / "lift"
    name = "yor_lift_fw"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            name, lib / "__init__.py", submodule_search_locations=[str(lib)]
        )
        if spec is None or spec.loader is None:
            raise FlashError(f"cannot load the lift protocol from {lib}")
        package = importlib.util.module_from_spec(spec)
        sys.modules[name] = package
        spec.loader.exec_module(package)
    return importlib.import_module(f"{name}.protocol")


def request_maintenance(port: str, timeout_s: float = 1.5) -> bool:
    """Ask a board running the lift firmware for maintenance (design.md "Maintenance escape" 3).

    Sends one MAINT frame (``MAINT_MAGIC``; no session needed) and waits for its ACK. True when
    the board acknowledged with OK: it then stops the motor, writes its flag file and resets into
    maintenance. False when nothing answered in the lift protocol (other firmware, a board at its
    REPL, or none). Only call this on a board that did not answer at its REPL: the frame's bytes
    typed into a REPL could act as control keys (Ctrl-A, Ctrl-D).
    """
    import serial

    protocol = lift_protocol()
    seq = int.from_bytes(os.urandom(2), "little")
    frame = protocol.encode_frame(
        protocol.MAINT, seq, struct.pack(protocol.MAINT_FMT, protocol.MAINT_MAGIC)
    )
    reader = protocol.FrameReader()
    deadline = time.monotonic() + timeout_s
    try:
        with serial.Serial(port, 115200, timeout=0.05, write_timeout=1.0) as ser:
            ser.reset_input_buffer()
            ser.write(frame)
            while time.monotonic() < deadline:
                for msg_type, _seq, payload in reader.feed(ser.read(256)):
                    if msg_type != protocol.ACK:
                        continue
                    acked_type, acked_seq, result, _detail = protocol.unpack_ack(payload)
                    if acked_type == protocol.MAINT and acked_seq == seq:
                        if result != protocol.OK:
                            raise FlashError(
                                f"{port}: the lift refused maintenance: "
                                f"{protocol.RESULT_NAMES.get(result, result)}"
                            )
                        return True
    except serial.SerialException as exc:
        raise FlashError(f"{port}: cannot open: {exc}") from exc
    return False


REPL_PROBE = b"\r\x03\x03\x02"
"""Ctrl-C twice (interrupt a running program) then Ctrl-B (leave a raw REPL): a REPL answers
with its banner and ``>>> ``. To the lift firmware these bytes are garbage before a delimiter."""


def repl_answers(port: str, timeout_s: float) -> bool:
    """True when a MicroPython REPL answers on the port within the timeout (polling; a board
    that is rebooting may make the port vanish for a while)."""
    import serial

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with serial.Serial(port, 115200, timeout=0.05, write_timeout=1.0) as ser:
                ser.write(REPL_PROBE)
                seen = b""
                window = min(0.6, max(0.05, deadline - time.monotonic()))
                until = time.monotonic() + window
                while time.monotonic() < until:
                    seen = (seen + ser.read(512))[-2048:]
                    if b">>> " in seen:
                        return True
        except (serial.SerialException, OSError):
            time.sleep(0.1)
        if time.monotonic() >= deadline:
            return False


def _remote_verify_script(paths: Sequence[str]) -> str:
    """MicroPython code printing ``YORV path size sha256|-`` per file (``-``: no hashlib)."""
    return "\n".join(
        [
            "import os",
            "try:",
            " import hashlib, binascii",
            "except ImportError:",
            " hashlib = None",
            f"for p in {list(paths)!r}:",
            " try:",
            "  n = os.stat(p)[6]",
            " except OSError:",
            "  print('YORV', p, -1, '-')",
            "  continue",
            " h = '-'",
            " if hashlib:",
            "  s = hashlib.sha256()",
            "  with open(p, 'rb') as f:",
            "   while True:",
            "    b = f.read(512)",
            "    if not b:",
            "     break",
            "    s.update(b)",
            "  h = binascii.hexlify(s.digest()).decode()",
            " print('YORV', p, n, h)",
        ]
    )


def flash(
    port: str,
    firmware_dir: str | os.PathLike[str] | None = None,
    *,
    maintenance: Callable[[str, float], bool] | None = request_maintenance,
    reset: bool = True,
    timeout_s: float = 20.0,
    probe_s: float = 1.0,
    progress: Progress | None = None,
) -> FlashResult:
    """Deploy the firmware (main.py, lib/**.py; never tests) with mpremote and verify it.

    If no REPL answers, the board may be running the lift firmware with its REPL locked: it is
    asked for maintenance (``maintenance(port, timeout)``, default ``request_maintenance``; None
    skips this) and flash waits up to ``timeout_s`` for the REPL to come back. Files are copied
    with ``mpremote connect PORT resume fs cp``, then the board hashes its copies and they are
    compared with the local files; finally the board is reset (``reset=False`` skips this).
    ``probe_s`` is how long a REPL gets to answer at first. Progress lines go to ``progress``
    (default: stderr). Raises FlashError on any failure.
    """
    say = progress or _stderr
    started = time.monotonic()
    fw = Path(firmware_dir) if firmware_dir is not None else default_firmware_dir()
    files = firmware_files(fw)
    if not (fw / "main.py").is_file():
        raise FlashError(f"{fw} has no main.py: not a firmware directory")
    mpremote = mpremote_command()
    if not os.path.exists(port):
        raise FlashError(f"port {port} does not exist (is the board plugged in?)")

    asked = False
    say(f"flash: looking for a REPL on {port}")
    if not repl_answers(port, min(probe_s, timeout_s)):
        if maintenance is None:
            raise FlashError(f"{port}: no MicroPython REPL answers")
        say("flash: no REPL; asking the lift firmware for maintenance")
        asked = maintenance(port, min(2.0, timeout_s))
        if not asked:
            raise FlashError(
                f"{port}: neither a MicroPython REPL nor the lift firmware answers; "
                "hold MAINT (GP9) low while plugging the board in, then retry"
            )
        say("flash: maintenance acknowledged; waiting for the board to come back")
        if not repl_answers(port, timeout_s):
            raise FlashError(f"{port}: no REPL {timeout_s:.0f} s after the maintenance reset")

    def run(*args: str, timeout: float = timeout_s) -> subprocess.CompletedProcess[str]:
        argv = [*mpremote, "connect", port, "resume", *args]
        try:
            return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            what = " ".join(args[:3])
            raise FlashError(f"mpremote {what} timed out after {timeout:.0f} s") from None

    remote_dirs = sorted({str(p.parent) for p in files if str(p.parent) != "."}, key=len)
    for d in remote_dirs:
        r = run("fs", "mkdir", f":{d}")
        if r.returncode != 0 and "exist" not in (r.stderr + r.stdout).lower():
            raise FlashError(f"mpremote fs mkdir :{d} failed: {_tail(r.stderr + r.stdout, 6)}")

    local: dict[str, tuple[int, str]] = {}
    for rel in files:
        data = (fw / rel).read_bytes()
        local[rel.as_posix()] = (len(data), hashlib.sha256(data).hexdigest())
        say(f"flash: {rel.as_posix()} ({len(data)} B)")
        r = run("fs", "cp", str(fw / rel), f":{rel.as_posix()}")
        if r.returncode != 0:
            raise FlashError(
                f"copying {rel.as_posix()} failed: {_tail(r.stderr + r.stdout, 6) or 'no output'}"
            )

    say("flash: verifying")
    r = run("exec", _remote_verify_script(list(local)))
    if r.returncode != 0:
        raise FlashError(f"verification failed to run: {_tail(r.stderr + r.stdout, 6)}")
    remote: dict[str, tuple[int, str]] = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0] == "YORV":
            remote[parts[1]] = (int(parts[2]), parts[3])
    flashed: list[FlashedFile] = []
    bad: list[str] = []
    for path, (size, digest) in local.items():
        rsize, rdigest = remote.get(path, (-1, "-"))
        by = "sha256" if rdigest != "-" else "size"
        if rsize != size or (by == "sha256" and rdigest != digest):
            why = "hash differs" if rsize == size else f"board has {rsize} B"
            bad.append(f"{path} ({size} B here: {why})")
        flashed.append(FlashedFile(path, size, digest, by))
    if bad:
        raise FlashError("the board's copy differs: " + "; ".join(bad))

    if reset:
        say("flash: resetting the board")
        try:
            run("exec", "--no-follow", "import machine; machine.reset()", timeout=10.0)
        except FlashError:
            pass  # the board resets under mpremote's feet: a lost connection is expected
    say(f"flash: done, {len(flashed)} files verified")
    return FlashResult(port, str(fw), flashed, asked, reset, time.monotonic() - started)
