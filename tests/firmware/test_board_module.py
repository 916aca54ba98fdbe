"""The lift Pico's board module (firmware/pico_lift/lib/board_rp2.py) on the simulated hardware.

Under CPython with hil_sim/mp's machine/rp2/simhw, under the MicroPython unix port (subprocess),
type-checked against the rp2 stubs with mypy, and compiled with ``mpy-cross -march=armv6m``.
"""

import importlib
import importlib.metadata
import io
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from yor_host.core.resources import package_path
from yor_host.firmware_tools import make_stub_dirs

REPO = Path(__file__).resolve().parents[2]
MP_DIR = package_path("hil_sim", "mp")
FW_DIR = REPO / "firmware" / "pico_lift"
LIB_DIR = FW_DIR / "lib"
BIN_DIR = Path(sys.executable).parent
MY_FILES = [LIB_DIR / "board_rp2.py"] + [
    MP_DIR / n for n in ("machine.py", "rp2.py", "simhw.py", "micropython.py")
]


def load(name: str) -> ModuleType:
    """Import *name* with hil_sim/mp, then the firmware lib, first on sys.path."""
    for path in (str(LIB_DIR), str(MP_DIR)):
        if path in sys.path:
            sys.path.remove(path)
        sys.path.insert(0, path)
    rp2 = sys.modules.get("rp2")
    if rp2 is not None and Path(getattr(rp2, "__file__", "") or "").parent != MP_DIR:
        del sys.modules["rp2"]  # the stubs' rp2 folder imports as an empty namespace package
    return importlib.import_module(name)


board_rp2: Any = load("board_rp2")
simhw: Any = load("simhw")
machine: Any = load("machine")
micropython: Any = load("micropython")


class Clock:
    """Stand-in for time.ticks_us: advanced by hand, in µs."""

    def __init__(self) -> None:
        self.us = 1_000_000

    def __call__(self) -> int:
        return self.us


class ScriptedPlant:
    """Test double with the LiftPlant interface: counts set by the test, steps recorded."""

    def __init__(self) -> None:
        self.counts = 5000
        self.steps: list[tuple[float, float, bool]] = []
        self.position_m = 0.25
        self.velocity_mps = 0.0

    def step(self, dt_s: float, duty_frac: float, enabled: bool) -> None:
        self.steps.append((dt_s, duty_frac, enabled))

    def encoder_counts(self) -> int:
        return self.counts


@dataclass
class Sim:
    board: Any
    plant: ScriptedPlant
    clock: Clock


@pytest.fixture
def sim() -> Iterator[Sim]:
    """A fresh board on a scripted plant and a hand-driven clock."""
    plant, clock = ScriptedPlant(), Clock()
    simhw.init(plant=plant, estop_open=False, maint_held=False, clock=clock)
    yield Sim(board_rp2.Board(), plant, clock)
    simhw.init()


def test_board_starts_with_the_motor_disabled_and_pwm_at_20khz(sim: Sim) -> None:
    board = sim.board
    assert simhw.drive() == (0.0, False)
    assert simhw.pin_read(board_rp2.R_EN_PIN) == 0 and simhw.pin_read(board_rp2.L_EN_PIN) == 0
    for pin in (board_rp2.RPWM_PIN, board_rp2.LPWM_PIN):
        assert simhw.pwm_freq(pin) == 20_000
        assert simhw.pwm_duty(pin) == 0
    assert board_rp2.RPWM_PIN >> 1 == board_rp2.LPWM_PIN >> 1 == 2  # one slice, channels A/B
    assert board_rp2.ENC_B_PIN == board_rp2.ENC_A_PIN + 1  # in_(pins, 2)
    assert board_rp2.quadrature_pio.offset[0] == 0
    assert board.read_counts() == 0


@pytest.mark.parametrize(
    ("duty", "rpwm", "lpwm", "drive"),
    [
        (5000, 32767, 0, 0.5),
        (-2500, 0, 16383, -0.25),
        (10000, 65535, 0, 1.0),
        (25000, 65535, 0, 1.0),  # clamped to DUTY_FULL
        (-25000, 0, 65535, -1.0),
        (0, 0, 0, 0.0),  # enabled with duty 0: brake
    ],
)
def test_set_drive_maps_signed_duty_to_rpwm_or_lpwm(
    sim: Sim, duty: int, rpwm: int, lpwm: int, drive: float
) -> None:
    board = sim.board
    board.set_drive(duty, True)
    assert simhw.pwm_duty(board_rp2.RPWM_PIN) == rpwm
    assert simhw.pwm_duty(board_rp2.LPWM_PIN) == lpwm
    frac, enabled = simhw.drive()
    assert enabled
    assert frac == pytest.approx(drive, abs=1 / 6250)  # TOP + 1 = 6250 steps at 20 kHz


def test_set_drive_disabled_coasts_with_both_enables_low(sim: Sim) -> None:
    board = sim.board
    board.set_drive(8000, True)
    board.set_drive(8000, False)
    assert simhw.drive() == (0.0, False)
    assert simhw.pin_read(board_rp2.R_EN_PIN) == simhw.pin_read(board_rp2.L_EN_PIN) == 0
    assert simhw.pwm_duty(board_rp2.RPWM_PIN) == 0


def test_plant_advances_on_tick_deltas_with_the_drive_in_force(sim: Sim) -> None:
    board = sim.board
    plant = sim.plant
    clock = sim.clock
    plant.steps.clear()
    board.set_drive(10000, True)
    clock.us += 10_000
    board.read_counts()
    dt, duty, enabled = plant.steps[-1]
    assert dt == pytest.approx(0.010)
    assert (duty, enabled) == (1.0, True)
    clock.us += 50  # below simhw.MIN_STEP_US: no new step
    n = len(plant.steps)
    board.read_counts()
    assert len(plant.steps) == n


def test_read_counts_is_signed_and_relative_to_board_start(sim: Sim) -> None:
    board = sim.board
    plant = sim.plant
    plant.counts += 1234
    assert board.read_counts() == 1234
    plant.counts -= 1234 + 70_000
    assert board.read_counts() == -70_000


def test_read_counts_is_fresh_although_the_fifo_holds_stale_words(sim: Sim) -> None:
    board = sim.board
    plant = sim.plant
    board.read_counts()
    plant.counts += 42
    sm = board._sm
    assert sm.rx_fifo() == 4
    assert sm.get() != 42  # one word alone is from before the change
    plant.counts += 8
    assert board.read_counts() == 50


def test_estop_and_maint_inputs(sim: Sim) -> None:
    board = sim.board
    assert not board.estop_input() and not board.maintenance_pin_held()
    simhw.set_estop(True)
    simhw.set_maint(True)
    assert board.estop_input() and board.maintenance_pin_held()


def test_open_estop_loop_cuts_motor_power(sim: Sim) -> None:
    board = sim.board
    plant = sim.plant
    clock = sim.clock
    board.set_drive(10000, True)
    simhw.set_estop(True)
    clock.us += 5_000
    board.read_counts()
    assert plant.steps[-1][2] is False
    assert simhw.truth()["motor_powered"] is False


def test_watchdog_is_clamped_and_resets_the_board_when_starved(sim: Sim) -> None:
    board = sim.board
    clock = sim.clock
    board.start_watchdog(60_000)
    assert simhw._wdt_timeout_us == 8_300_000
    clock.us += 8_200_000
    board.feed_watchdog()
    clock.us += 8_400_000
    with pytest.raises(SystemExit) as exc:
        board.feed_watchdog()
    assert exc.value.code == machine.RESET_EXIT_CODE == 42
    board.start_watchdog(0)
    assert simhw._wdt_timeout_us == 1000


def test_reset_exits_with_the_reset_code(sim: Sim) -> None:
    board = sim.board
    with pytest.raises(SystemExit) as exc:
        board.reset()
    assert exc.value.code == 42


def test_repl_lock_and_unlock_set_kbd_intr(sim: Sim) -> None:
    board = sim.board
    board.lock_repl()
    assert micropython.kbd_intr_char == -1
    board.unlock_repl()
    assert micropython.kbd_intr_char == 3


class PipeStdin:
    """sys.stdin stand-in over a pipe; ``.buffer`` is unbuffered like MicroPython's."""

    def __init__(self) -> None:
        r, self.w = os.pipe()
        self.buffer = io.FileIO(r, "rb")

    def fileno(self) -> int:
        return self.buffer.fileno()


def test_usb_read_never_blocks_and_is_capped_per_call(
    sim: Sim, monkeypatch: pytest.MonkeyPatch
) -> None:
    board = sim.board
    stdin = PipeStdin()
    monkeypatch.setattr(sys, "stdin", stdin)
    assert board.usb_read() == b""
    data = bytes(range(256)) + b"\x03tail" * 10
    os.write(stdin.w, data)
    first = board.usb_read()
    assert first == data[: board_rp2.USB_READ_MAX]
    assert board.usb_read() == data[board_rp2.USB_READ_MAX :]
    assert board.usb_read() == b""
    os.close(stdin.w)
    stdin.buffer.close()


def test_usb_write_goes_to_stdout_buffer(sim: Sim, monkeypatch: pytest.MonkeyPatch) -> None:
    board = sim.board
    out = io.TextIOWrapper(io.BytesIO())
    monkeypatch.setattr(sys, "stdout", out)
    board.usb_write(b"\x00frame\x00")
    assert out.buffer.getvalue() == b"\x00frame\x00"


def test_truth_reports_the_plant_in_si_units(sim: Sim) -> None:
    plant = sim.plant
    truth = simhw.truth()
    assert truth["position_m"] == 0.25
    assert truth["encoder_counts"] == plant.counts
    assert {"velocity_mps", "duty_frac", "bridge_enabled", "estop_open"} <= truth.keys()


# --- mypy against the rp2 stubs -------------------------------------------------------------

def test_board_module_type_checks_against_the_rp2_stubs(tmp_path: Path) -> None:
    pytest.importorskip("mypy", reason="mypy is not installed")
    try:
        env = dict(os.environ, **make_stub_dirs(tmp_path))
    except importlib.metadata.PackageNotFoundError as e:
        pytest.skip(f"MicroPython stubs not installed: {e}")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "--config-file",
            str(FW_DIR / "mypy.ini"),
            "--cache-dir",
            str(tmp_path / "cache"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "no issues found in 1 source file" in result.stdout


# --- MicroPython: unix port and mpy-cross ---------------------------------------------------


def _tool(name: str) -> str:
    path = BIN_DIR / name
    found = str(path) if path.is_file() else shutil.which(name)
    if not found:
        pytest.skip(f"{name} not installed")
    return found


UNIX_PORT_SCRIPT = """
import json, time, board_rp2, simhw, machine, micropython
assert hasattr(micropython, "kbd_intr")
b = board_rp2.Board()
out = {"c0": b.read_counts(), "estop": b.estop_input(), "maint": b.maintenance_pin_held()}
b.set_drive(6000, True)
time.sleep_ms(300)
out["c1"] = b.read_counts()
b.set_drive(0, True)
out["drive"] = list(simhw.drive())
out["usb"] = list(b.usb_read())
b.lock_repl(); b.unlock_repl()
b.start_watchdog(20000); b.feed_watchdog()
print(json.dumps(out))
b.reset()
"""


def test_board_runs_under_the_micropython_unix_port(tmp_path: Path) -> None:
    micropython_bin = _tool("micropython")
    script = tmp_path / "check_board.py"
    script.write_text(UNIX_PORT_SCRIPT)
    paths = [str(MP_DIR), str(LIB_DIR)]
    env = dict(
        os.environ,
        MICROPYPATH=os.pathsep.join(paths),
        YOR_SIM_ESTOP="1",
        YOR_SIM_MAINT="1",
        YOR_SIM_SEED="7",
        YOR_SIM_PLANT=json.dumps({"initial_position_m": 0.3}),
    )
    result = subprocess.run(
        [micropython_bin, str(script)],
        capture_output=True,
        text=True,
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=60,
    )
    assert result.returncode == 42, result.stdout + result.stderr  # machine.reset()
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["c0"] == 0
    assert out["estop"] is True and out["maint"] is True
    assert out["c1"] == 0  # e-stop open: no motor power
    assert out["drive"] == [0.0, True]
    assert out["usb"] == []

    env["YOR_SIM_ESTOP"] = "0"
    result = subprocess.run(
        [micropython_bin, str(script)],
        capture_output=True,
        text=True,
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=60,
    )
    assert result.returncode == 42, result.stdout + result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["estop"] is False
    assert out["c1"] > 100  # 0.3 s at 60 % duty moves the lift up several mm (20 counts/mm)


WDT_SCRIPT = """
import sys, time, board_rp2
b = board_rp2.Board()
print("watchdog" if b.reset_was_watchdog() else "power-on")
if sys.argv[-1] == "starve":
    b.start_watchdog(1)
    time.sleep_ms(5)
    b.feed_watchdog()
"""


def test_a_watchdog_reset_is_reported_on_the_next_boot_only(tmp_path: Path) -> None:
    script = tmp_path / "wdt.py"
    script.write_text(WDT_SCRIPT)
    env = dict(
        os.environ,
        MICROPYPATH=os.pathsep.join([str(MP_DIR), str(LIB_DIR)]),
        YOR_SIM_RESET_CAUSE_FILE=str(tmp_path / "cause"),
        YOR_SIM_WDT_EXACT="1",  # the 1 ms watchdog as asked (the emulator's floor is 1 s)
    )
    runs = []
    for arg in ("starve", "run", "run"):
        result = subprocess.run(
            [_tool("micropython"), str(script), arg],
            capture_output=True,
            text=True,
            env=env,
            stdin=subprocess.DEVNULL,
            timeout=60,
        )
        runs.append((result.returncode, result.stdout.strip()))
    assert runs == [(42, "power-on"), (0, "watchdog"), (0, "power-on")]


def _mpy_sources() -> list[Path]:
    files = set(MY_FILES) | set(MP_DIR.glob("*.py")) | set(LIB_DIR.rglob("*.py"))
    if (FW_DIR / "main.py").is_file():
        files.add(FW_DIR / "main.py")
    return sorted(f for f in files if "__pycache__" not in f.parts)


@pytest.mark.parametrize("source", _mpy_sources(), ids=lambda p: str(p.relative_to(REPO)))
def test_mpy_cross_armv6m_compiles(source: Path, tmp_path: Path) -> None:
    result = subprocess.run(
        [_tool("mpy-cross"), "-march=armv6m", str(source), "-o", str(tmp_path / "out.mpy")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
