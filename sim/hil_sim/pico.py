"""An emulated Raspberry Pi Pico: the MicroPython unix port as a process on a pseudo-terminal."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Self

from hil_sim.pty_port import close_fds, open_raw_pty
from yor_host.core.errors import DeviceError
from yor_host.core.resources import package_path
from yor_host.firmware_tools import SIM_HINT, firmware_files

RESET_EXIT_CODE = 42
"""Exit status of the simulated ``machine.reset()`` and of a watchdog expiry (hil_sim/mp)."""

SIM_MP_DIR = package_path("hil_sim", "mp")
"""The simulated ``machine``, ``rp2``, ``simhw``: first on MICROPYPATH, shadowing the built-ins."""


class PicoError(DeviceError):
    """The emulated Pico could not be set up or started."""


class MicroPythonNotFoundError(PicoError):
    """The MicroPython unix port binary is not installed."""


def find_micropython() -> str:
    """Path of the MicroPython unix port: the running interpreter's bin directory, then PATH."""
    candidates = [Path(sys.executable).parent / "micropython"]
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    found = shutil.which("micropython")
    if found:
        return found
    raise MicroPythonNotFoundError(
        f"the MicroPython unix port ('micropython') was not found in {candidates[0].parent} "
        f"or on PATH; it comes with the simulator: {SIM_HINT}"
    )


class EmulatedPico:
    """A Pico as a process on a pty: ``.port`` is opened like ``/dev/ttyACM0``.

    The flash directory plays the board's filesystem (the process runs with it as its cwd and
    MICROPYPATH ``<hil_sim/mp>:lib``, so imports resolve as on a Pico, whose ``sys.path`` is
    ``['', '/lib']``). A boot runs ``main.py`` when it exists. When ``main.py`` returns or raises,
    a bare REPL takes its place (as the Pico drops to its REPL); when the REPL exits (Ctrl-D,
    ``machine.reset()``) or ``main.py`` exits with any other status (``RESET_EXIT_CODE`` from
    ``machine.reset()`` or the watchdog, a crash), the board reboots on the same pty, counted in
    ``.resets``. Why two processes rather than ``micropython -i main.py``: with ``-i`` the unix
    port catches ``SystemExit`` from the script and enters the REPL, so a reset from main.py
    would be lost.

    The pty master stays open across reboots, and so does a slave descriptor held here, so the
    port never disappears (a real Pico's USB port does, briefly) and nothing the client writes
    between two processes is lost: the next process reads it. Output nobody reads stays in the
    pty's buffer; a firmware that writes a lot with no client attached will block once it fills.
    """

    def __init__(
        self,
        flash_dir: str | os.PathLike[str] | None = None,
        *,
        env: Mapping[str, str] | None = None,
        micropython: str | None = None,
        sim_path: str | os.PathLike[str] | None = None,
        heap_size: str | None = None,
        reboot_delay_s: float = 0.05,
        log_path: str | os.PathLike[str] | None = None,
    ) -> None:
        """``env`` is added to the process environment (e.g. YOR_SIM_PLANT, YOR_SIM_SEED,
        YOR_SIM_ESTOP); ``sim_path`` replaces ``hil_sim/mp`` (tests); ``heap_size`` is passed as
        ``-X heapsize=`` (e.g. ``"190K"``, about what a Pico leaves free); ``reboot_delay_s`` is
        the pause before a reboot, which keeps a crash loop from spinning a core."""
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if flash_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="yor-pico-")
            root = Path(self._tmp.name)
            self.flash_dir = root / "flash"
            self.flash_dir.mkdir()
            self.log_path = Path(log_path) if log_path else root / "pico.log"
        else:
            self.flash_dir = Path(flash_dir).resolve()
            self.flash_dir.mkdir(parents=True, exist_ok=True)
            self.log_path = (
                Path(log_path) if log_path else self.flash_dir.parent / f"{self.flash_dir.name}.log"
            )
        self.env = dict(env or {})
        self.micropython = micropython
        self.sim_path = Path(sim_path).resolve() if sim_path else SIM_MP_DIR
        self.heap_size = heap_size
        self.reboot_delay_s = reboot_delay_s
        self.resets = 0
        """Reboots since ``start()`` (not the first boot, nor main.py dropping to the REPL)."""
        self.exit_codes: list[int] = []
        """Exit status of every process that ended, in order."""
        self.phase = "off"
        """``"main"`` while main.py runs, ``"repl"`` while the bare REPL runs, ``"off"``."""
        self._master: int | None = None
        self._slave: int | None = None
        self._port: str | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: BinaryIO | None = None
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._changed = threading.Condition(self._lock)
        self._monitor: threading.Thread | None = None

    # -- filesystem -------------------------------------------------------------------------------

    def install_firmware(self, src_dir: str | os.PathLike[str]) -> list[Path]:
        """Copy a firmware tree's main.py and lib/**.py (not tests) into the flash directory, as
        ``yor firmware flash`` would, but offline. Returns the copied paths, relative."""
        src = Path(src_dir)
        files = firmware_files(src)
        if not files:
            raise PicoError(f"{src} holds no main.py and no lib/*.py: not a firmware directory")
        for rel in files:
            dest = self.flash_dir / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / rel, dest)
        return files

    # -- lifecycle --------------------------------------------------------------------------------

    @property
    def port(self) -> str:
        """The pty slave path (``/dev/pts/N``): open it as the board's USB serial port."""
        if self._port is None:
            raise PicoError("the emulated Pico is not started")
        return self._port

    @property
    def running(self) -> bool:
        return self._monitor is not None and self._monitor.is_alive()

    def start(self) -> Self:
        if self._master is not None:
            raise PicoError("the emulated Pico is already started")
        if self.micropython is None:
            self.micropython = find_micropython()
        self.hang_path.unlink(missing_ok=True)  # a stale firmware-hang request (hook below)
        self._master, self._slave, self._port = open_raw_pty()
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab", buffering=0)  # closed in stop()
        self._stopping.clear()
        self.resets = 0
        self.exit_codes = []
        self._spawn("main")
        self._monitor = threading.Thread(target=self._run, name="emulated-pico", daemon=True)
        self._monitor.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Kill the process (SIGTERM, then SIGKILL) and close the pty. Safe to call twice."""
        self._stopping.set()
        with self._lock:
            proc = self._proc
        if proc is not None:
            _terminate(proc, timeout_s)
        if self._monitor is not None:
            self._monitor.join(timeout_s)
            self._monitor = None
        with self._lock:
            late = self._proc  # spawned by the monitor while stop() was starting
        if late is not None and late is not proc:
            _terminate(late, timeout_s)
        with self._lock:
            self.phase = "off"
            self._proc = None
            self._changed.notify_all()
        close_fds(self._master, self._slave)
        self._master = self._slave = None
        log = self._log
        self._log = None
        if log is not None:
            log.close()

    def close(self) -> None:
        """Stop and remove the temporary flash directory, if this object made one."""
        self.stop()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Self:
        return self.start() if self._master is None else self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def wait_for_resets(self, count: int, timeout_s: float) -> bool:
        """Block until ``.resets >= count`` or the timeout passes; True when reached."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self.resets < count:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(remaining)
        return True

    def wait_for_phase(self, phase: str, timeout_s: float) -> bool:
        """Block until the board is in ``phase`` (``"main"``, ``"repl"``); True when reached."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self.phase != phase:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(remaining)
        return True

    # -- fault injection: a hung firmware (the YOR firmware-hang hook) -------------------------

    @property
    def hang_path(self) -> Path:
        """The request file ``hil_sim/mp/simhw.py`` looks for (``YOR_SIM_HANG_PATH``)."""
        return self.flash_dir.parent / f"{self.flash_dir.name}.hang"

    def hang_firmware(self) -> None:
        """Make the running firmware stop servicing its loop, within one truth period (20 ms):
        stuck inside a hardware access, the PWM keeping its last duty, until the hardware
        watchdog resets the board (``simhw.hang``). One shot: the next boot runs normally."""
        self.hang_path.write_text("hang\n")

    # -- internals --------------------------------------------------------------------------------

    def _argv(self, phase: str) -> list[str]:
        assert self.micropython is not None
        argv = [self.micropython]
        if self.heap_size:
            argv += ["-X", f"heapsize={self.heap_size}"]
        if phase == "main":
            argv.append("main.py")
        return argv

    def _spawn(self, phase: str) -> None:
        """Start a process for ``phase``; "main" falls back to the bare REPL without main.py."""
        if phase == "main" and not (self.flash_dir / "main.py").is_file():
            phase = "repl"
        env = dict(os.environ)
        env.update(self.env)
        env["MICROPYPATH"] = f"{self.sim_path}{os.pathsep}lib"
        env.setdefault("YOR_SIM_HANG_PATH", str(self.hang_path))  # firmware-hang hook
        log = self._log
        if log is not None:
            stamp = time.strftime("%H:%M:%S")
            log.write(f"--- {stamp} boot {self.resets} {phase} ---\n".encode())
        proc = subprocess.Popen(
            self._argv(phase),
            stdin=self._master,
            stdout=self._master,
            stderr=log,
            cwd=self.flash_dir,
            env=env,
            close_fds=True,
            start_new_session=True,  # our signals (Ctrl-C in a terminal) must not reach it
        )
        with self._lock:
            self._proc = proc
            self.phase = phase
            self._changed.notify_all()

    def _run(self) -> None:
        """Monitor thread: wait for the process to end, then drop to the REPL or reboot."""
        while not self._stopping.is_set():
            with self._lock:
                proc = self._proc
            if proc is None:
                return
            try:
                code = proc.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                continue
            if self._stopping.is_set():
                return
            with self._lock:
                self.exit_codes.append(code)
                phase = self.phase
            if phase == "main" and code in (0, 1):
                # main.py returned or raised: the Pico shows its REPL; no reboot.
                next_phase = "repl"
            else:
                next_phase = "main"
                if self._stopping.wait(self.reboot_delay_s):
                    return
                with self._lock:
                    self.resets += 1
            try:
                self._spawn(next_phase)
            except OSError as exc:  # pragma: no cover - the binary vanished under us
                if self._log is not None:
                    self._log.write(f"--- spawn failed: {exc} ---\n".encode())
                with self._lock:
                    self._proc = None
                    self.phase = "off"
                    self._changed.notify_all()
                return


def _terminate(proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=timeout_s)
