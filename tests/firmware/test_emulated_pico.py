"""The emulated Pico (sim/hil_sim/pico.py): MicroPython on a pty, rebooting on the same port."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

serial = pytest.importorskip("serial")
pico = pytest.importorskip("hil_sim.pico")

try:
    pico.find_micropython()
except pico.MicroPythonNotFoundError as exc:  # pragma: no cover - yor-sim is not installed
    pytest.skip(str(exc), allow_module_level=True)

TIMEOUT_S = 5.0


class Console:
    """A serial port read up to expected tokens; what arrives after a token is kept for later."""

    def __init__(self, port: str) -> None:
        self.ser = serial.Serial(port, 115200, timeout=0.05)
        self.pending = b""

    def __enter__(self) -> Console:
        return self

    def __exit__(self, *exc: object) -> None:
        self.ser.close()

    def write(self, data: bytes) -> None:
        self.ser.write(data)

    def expect(self, token: bytes, timeout_s: float = TIMEOUT_S) -> bytes:
        """Everything up to and including the next ``token``."""
        deadline = time.monotonic() + timeout_s
        while token not in self.pending:
            if time.monotonic() > deadline:
                raise AssertionError(f"no {token!r} in {timeout_s} s; got {self.pending[-400:]!r}")
            self.pending += self.ser.read(256)
        end = self.pending.index(token) + len(token)
        out, self.pending = self.pending[:end], self.pending[end:]
        return out


def test_bare_repl_answers_on_the_pty_port(sim_path: Path) -> None:
    with pico.EmulatedPico(sim_path=sim_path) as board, Console(board.port) as ser:
        assert board.port.startswith("/dev/pts/")
        ser.write(b"\r")  # pyserial flushes input on open: the banner may be gone
        ser.expect(b">>> ")
        ser.write(b"print(6 * 7)\r")
        # The unix port ends lines with a bare \n where a Pico sends \r\n.
        ser.expect(b"42\n>>> ")
        assert board.phase == "repl" and board.resets == 0


def test_main_py_runs_at_boot_then_the_repl_takes_over(tmp_path: Path, sim_path: Path) -> None:
    board = pico.EmulatedPico(tmp_path / "flash", sim_path=sim_path, env={"YOR_SIM_SEED": "7"})
    # main.py is written after the first boot, so that boot is a bare REPL and the soft reset
    # (Ctrl-D) below runs main.py with the port already open: no output is lost to the flush
    # pyserial does on open.
    board.start()
    (board.flash_dir / "lib").mkdir()
    (board.flash_dir / "lib" / "helper.py").write_text("NAME = 'from lib'\n")
    (board.flash_dir / "main.py").write_text(
        "import os, sys, helper\n"
        "print('BOOT', helper.NAME, os.getenv('YOR_SIM_SEED'), os.getcwd())\n"
        "print('PATH', sys.path)\n"
    )
    with board, Console(board.port) as ser:
        ser.write(b"\x04")
        out = ser.expect(b"PATH")
        out += ser.expect(b">>> ")
        assert f"BOOT from lib 7 {board.flash_dir}".encode() in out
        assert str(sim_path).encode() in out and b"'lib'" in out
        assert board.wait_for_phase("repl", TIMEOUT_S)
        assert board.resets == 1 and board.exit_codes == [0, 0]
    assert board.log_path == tmp_path / "flash.log"
    assert "boot 1 main" in board.log_path.read_text()


def test_exit_42_reboots_on_the_same_port(sim_path: Path) -> None:
    with pico.EmulatedPico(sim_path=sim_path) as board:
        # Counts boots in the flash: resets twice from main.py, then returns to the REPL.
        (board.flash_dir / "main.py").write_text(
            "try:\n"
            "    n = int(open('boots').read())\n"
            "except OSError:\n"
            "    n = 0\n"
            "open('boots', 'w').write(str(n + 1))\n"
            "print('boot', n)\n"
            "if n < 2:\n"
            "    import machine\n"
            "    machine.reset()\n"
        )
        port = board.port
        with Console(port) as ser:
            ser.write(b"\x04")  # Ctrl-D at the first (bare) REPL: a soft reset runs main.py
            out = ser.expect(b"boot 2")
            assert b"boot 0" in out and b"boot 1" in out
            ser.expect(b">>> ")
            assert board.wait_for_resets(3, TIMEOUT_S)
            assert board.exit_codes[:3] == [0, 42, 42]
            ser.write(b"import machine; machine.reset()\r")  # from the REPL too
            assert board.wait_for_resets(4, TIMEOUT_S)
            assert b"boot 3" in ser.expect(b"boot 3")
        assert board.port == port
        assert os.path.exists(port)
    assert not os.path.exists(port)  # stop() closed the pty


def test_a_crash_in_main_prints_its_traceback_then_the_repl(sim_path: Path) -> None:
    with pico.EmulatedPico(sim_path=sim_path) as board:
        (board.flash_dir / "main.py").write_text("raise ValueError('boom in main')\n")
        with Console(board.port) as ser:
            ser.write(b"\x04")
            # As on a Pico, the traceback goes to the serial port, not to a log.
            assert b"ValueError: boom in main" in ser.expect(b"boom in main")
            ser.expect(b">>> ")
            assert board.wait_for_phase("repl", TIMEOUT_S)
        assert board.exit_codes == [0, 1] and board.resets == 1


def test_install_firmware_copies_main_and_lib_but_not_tests(tmp_path: Path) -> None:
    src = tmp_path / "fw"
    for rel, text in {
        "main.py": "print('m')\n",
        "lib/board_rp2.py": "B = 1\n",
        "lib/lift/__init__.py": "",
        "lib/lift/app.py": "A = 2\n",
        "lib/lift/__pycache__/app.cpython-311.pyc": "junk",
        "tests/test_x.py": "def test_x():\n    pass\n",
    }.items():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_text(text)
    board = pico.EmulatedPico(tmp_path / "flash")
    copied = board.install_firmware(src)
    assert sorted(p.as_posix() for p in copied) == [
        "lib/board_rp2.py",
        "lib/lift/__init__.py",
        "lib/lift/app.py",
        "main.py",
    ]
    for rel in copied:
        assert (board.flash_dir / rel).read_bytes() == (src / rel).read_bytes()
    assert not (board.flash_dir / "tests").exists()
    with pytest.raises(pico.PicoError, match="not a firmware directory"):
        board.install_firmware(tmp_path / "empty")


def test_missing_micropython_names_the_simulator_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(pico.MicroPythonNotFoundError, match=r"pip install -e \./sim \(the yor-sim"):
        pico.find_micropython()
