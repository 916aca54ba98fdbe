"""The lift's PIO quadrature decoder: assembled by the simulated rp2, cross-checked, run in pioemu.

The simulated rp2 assembles the board module's own program; adafruit_pioasm assembles the same
program from pioasm text as a cross-check. Times are in state-machine cycles. The decoder's
worst-case loop is ``QUAD_LOOP_CYCLES``; any two encoder edges at least that far apart are
counted exactly, whatever their phase to the loop. pioemu runs ~50k cycles/s, so every waveform
here is a few thousand cycles at most.
"""

import bisect
import importlib
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import Any

import adafruit_pioasm
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pioemu import ShiftRegister, State, emulate

from yor_host.core.resources import package_path

REPO = Path(__file__).resolve().parents[2]
MP_DIR = package_path("hil_sim", "mp")
LIB_DIR = REPO / "firmware" / "pico_lift" / "lib"

UP = (0, 1, 3, 2)  # state s = B << 1 | A while counting up (A leads B)


def load_sim_modules() -> tuple[ModuleType, ModuleType]:
    """(board_rp2, rp2) with hil_sim/mp first on sys.path, so machine/rp2 are the simulated ones."""
    for path in (str(LIB_DIR), str(MP_DIR)):
        if path in sys.path:
            sys.path.remove(path)
        sys.path.insert(0, path)
    rp2 = sys.modules.get("rp2")
    if rp2 is not None and Path(getattr(rp2, "__file__", "") or "").parent != MP_DIR:
        del sys.modules["rp2"]  # e.g. the stubs' rp2 folder imported as a namespace package
    rp2 = importlib.import_module("rp2")
    assert Path(rp2.__file__ or "").parent == MP_DIR
    return importlib.import_module("board_rp2"), rp2


board_rp2, rp2 = load_sim_modules()
PROGRAM: Any = board_rp2.quadrature_pio
LOOP = board_rp2.QUAD_LOOP_CYCLES
IN_PINS_2 = 0x4002  # in pins, 2: the decoder's sampling instruction

PIOASM_TEXT = """
.program quadrature
    jmp publish   ; 0  00 -> 00
    jmp up        ; 1
    jmp down      ; 2
    jmp publish   ; 3
    jmp down      ; 4
    jmp publish   ; 5
    jmp publish   ; 6
    jmp up        ; 7
    jmp up        ; 8
    jmp publish   ; 9
    jmp publish   ; 10
    jmp down      ; 11
    jmp publish   ; 12
    jmp down      ; 13
    jmp up        ; 14
    jmp publish   ; 15
down:
    jmp x-- publish
    jmp publish
up:
    mov x, ~x
    jmp x-- up_done
up_done:
    mov x, ~x
publish:
    mov isr, x
    push noblock
    out isr, 2
    in pins, 2
    mov osr, isr
    mov pc, isr
.wrap
    nop
    nop
    nop
    nop
    nop
"""


# --- assembler ------------------------------------------------------------------------------


def test_program_assembles_to_the_same_opcodes_as_pioasm() -> None:
    ref = adafruit_pioasm.Program(PIOASM_TEXT)
    assert list(PROGRAM.opcodes) == list(ref.assembled)
    assert PROGRAM.wrap_top == ref.pio_kwargs["wrap"] == 26
    assert PROGRAM.wrap_target == 0
    assert PROGRAM.in_shiftdir == rp2.PIO.SHIFT_LEFT
    assert PROGRAM.out_shiftdir == rp2.PIO.SHIFT_RIGHT
    assert not PROGRAM.autopush and not PROGRAM.autopull


def test_program_fills_instruction_memory_so_it_loads_at_offset_0() -> None:
    assert len(PROGRAM.opcodes) == 32
    pio = rp2.PIO(1)
    pio.remove_program()
    pio.add_program(PROGRAM)
    assert PROGRAM.offset[1] == 0

    @rp2.asm_pio()  # type: ignore[untyped-decorator]
    def other() -> None:
        nop()  # type: ignore[name-defined]  # noqa: F821

    with pytest.raises(OSError):
        pio.add_program(other)
    pio.remove_program()
    pio.add_program(other)
    assert other.offset[1] == 31  # like the SDK: placed from the top of memory


# (MicroPython syntax, pioasm syntax, side-set count, side-set optional)
ENCODINGS = [
    ("jmp(x_dec, 5)", "jmp x--, 5", 0, False),
    ("jmp(not_osre, 17)", "jmp !osre, 17", 0, False),
    ("wait(1, gpio, 5)", "wait 1 gpio 5", 0, False),
    ("wait(0, pin, 1)", "wait 0 pin 1", 0, False),
    ("wait(1, irq, rel(4))", "wait 1 irq 4 rel", 0, False),
    ("in_(null, 32)", "in null, 32", 0, False),
    ("out(exec, 16)", "out exec, 16", 0, False),
    ("out(pindirs, 3)", "out pindirs, 3", 0, False),
    ("push()", "push", 0, False),
    ("push(iffull, noblock)", "push iffull noblock", 0, False),
    ("pull(ifempty, block)", "pull ifempty block", 0, False),
    ("pull(noblock)", "pull noblock", 0, False),
    ("mov(y, reverse(x))", "mov y, ::x", 0, False),
    ("mov(isr, status)", "mov isr, status", 0, False),
    ("mov(exec, x)", "mov exec, x", 0, False),
    ("irq(block, 2)", "irq wait 2", 0, False),
    ("irq(clear, 3)", "irq clear 3", 0, False),
    ("irq(rel(1))", "irq 1 rel", 0, False),
    ("set(pindirs, 3)", "set pindirs, 3", 0, False),
    ("nop()[31]", "nop [31]", 0, False),
    ("nop().side(2)[3]", "nop side 2 [3]", 2, False),
    ("set(pins, 1).side(1)", "set pins, 1 side 1", 2, False),
    ("nop().side(1)[3]", "nop side 1 [3]", 1, True),
    ("nop()[2]", "nop [2]", 1, True),
    ("out(pins, 1).delay(7)", "out pins, 1 [7]", 1, False),
]


@pytest.mark.parametrize(("mp", "text", "nside", "opt"), ENCODINGS)
def test_single_instruction_encodings_match_pioasm(
    mp: str, text: str, nside: int, opt: bool
) -> None:
    header = f".side_set {nside}{' opt' if opt else ''}\n" if nside else ""
    (expected,) = adafruit_pioasm.assemble(header + text)
    assert rp2.asm_pio_encode(mp, nside, opt) == expected


def test_asm_pio_encode_matches_the_micropython_docs_example() -> None:
    assert rp2.asm_pio_encode("set(0, 1)", 0) == 57345


def test_side_set_and_delay_in_a_decorated_program() -> None:
    @rp2.asm_pio(sideset_init=(rp2.PIO.OUT_LOW, rp2.PIO.OUT_LOW))  # type: ignore[untyped-decorator]
    def blink() -> None:  # PIO names are injected by asm_pio while this runs
        wrap_target()  # type: ignore[name-defined]  # noqa: F821
        set(x, 7).side(3)[7]  # type: ignore[call-overload,name-defined]  # noqa: F821
        label("loop")  # type: ignore[name-defined]  # noqa: F821
        jmp(x_dec, "loop").side(1)  # type: ignore[name-defined]  # noqa: F821
        nop()  # type: ignore[name-defined]  # noqa: F821  # no .side(): bits 0 (not optional)
        wrap()  # type: ignore[name-defined]  # noqa: F821

    ref = adafruit_pioasm.assemble(
        ".side_set 2\n.wrap_target\nset x, 7 side 3 [7]\n"
        "loop:\njmp x--, loop side 1\nnop side 0\n.wrap\n"
    )
    assert list(blink.opcodes) == list(ref)
    assert (blink.wrap_target, blink.wrap_top, blink.sideset_count) == (0, 2, 2)


@pytest.mark.parametrize(
    ("instr", "nside", "message"),
    [
        ("jmp('nowhere')", 0, "unknown label"),
        ("nop()[32]", 0, "delay"),
        ("nop()[8]", 2, "delay"),
        ("nop().side(1)", 0, "sideset_init"),
        ("nop().side(4)", 2, "side-set value"),
        ("in_(pins, 33)", 0, "bit count"),
        ("set(x, 32)", 0, "set data"),
        ("mov(pindirs, x)", 0, "mov destination"),
        ("wait(1, x, 0)", 0, "wait source"),
    ],
)
def test_assembler_rejects_invalid_instructions(instr: str, nside: int, message: str) -> None:
    with pytest.raises(rp2.PIOASMError, match=message):
        rp2.asm_pio_encode(instr, nside)


# --- pioemu harness -------------------------------------------------------------------------


class Waveform:
    """Encoder state s (B << 1 | A) against the SM clock; a change takes effect at its cycle."""

    def __init__(self, s0: int) -> None:
        self.times = [0]
        self.states = [s0]

    @property
    def end(self) -> int:
        return self.times[-1]

    def change(self, clock: int, s: int) -> None:
        assert clock > self.end, "changes must be in time order"
        self.times.append(clock)
        self.states.append(s)

    def steps(self, start: int, spacing: int, steps: Iterable[int]) -> int:
        """Apply +1/-1 steps *spacing* cycles apart from clock *start*; returns the net count."""
        net, clock = 0, start
        for step in steps:
            s = UP[(UP.index(self.states[-1]) + step) % 4]
            self.change(clock, s)
            net += step
            clock += spacing
        return net

    def source(self) -> Any:
        times, states = self.times, self.states

        def pins(clock: int) -> int:  # pioemu passes the clock when the annotation is int
            return states[bisect.bisect_right(times, clock) - 1]

        return pins


@dataclass
class Run:
    x: int  # X at the end (unsigned 32-bit)
    pushed: list[int]  # every word pushed, in order (the "CPU" drains the FIFO each cycle)
    samples: list[int]  # clocks at which in_(pins, 2) ran
    final: State


def _asm(instrs: Sequence[str]) -> list[int]:
    return [rp2.asm_pio_encode(i, 0) for i in instrs]


def run_decoder(wave: Waveform, cycles: int, *, drain: bool = True, x0: int = 0x1234) -> Run:
    """Run the board's prelude then the program for *cycles* SM cycles against *wave*."""
    shift = {
        "shift_isr_right": PROGRAM.in_shiftdir == 1,
        "shift_osr_right": PROGRAM.out_shiftdir == 1,
    }
    source = wave.source()
    prelude = _asm(board_rp2.QUAD_SM_PRELUDE)
    start = State(x_register=x0, input_shift_register=ShiftRegister(0xBEEF, 7))
    *_, (_, after) = emulate(
        prelude,
        stop_when=lambda _op, s: s.clock >= len(prelude),
        initial_state=start,
        input_source=source,
        **shift,
    )
    assert after.clock == len(prelude)
    state = replace(after, program_counter=0)  # the SM starts at the program's offset, 0
    pushed: list[int] = []
    samples: list[int] = []
    for before, state in emulate(  # noqa: B020  (the generator was built from the old state)
        PROGRAM.opcodes,
        stop_when=lambda _op, s: s.clock >= cycles,
        initial_state=state,
        input_source=source,
        wrap_target=PROGRAM.wrap_target,
        wrap_top=PROGRAM.wrap_top,
        **shift,
    ):
        if PROGRAM.opcodes[before.program_counter] == IN_PINS_2:
            samples.append(before.clock)
        if drain and state.receive_fifo:
            pushed.extend(state.receive_fifo)
            state.receive_fifo.clear()
    # pioemu stops silently on an opcode it does not know: make sure every cycle really ran.
    assert state.clock >= cycles, f"emulation stopped at cycle {state.clock} of {cycles}"
    return Run(state.x_register, pushed, samples, state)


def assert_count(run: Run, expected: int) -> None:
    word = expected & 0xFFFFFFFF
    assert run.x == word
    assert run.pushed[-1] == word


# --- behaviour ------------------------------------------------------------------------------


def test_loop_lengths_and_the_stated_minimum_edge_spacing() -> None:
    wave = Waveform(0)
    wave.steps(100, 60, [+1, +1, -1, -1, -1, +1])  # passes through X = 0 going down
    run = run_decoder(wave, 460)
    gaps = {b - a for a, b in zip(run.samples, run.samples[1:], strict=False)}
    assert gaps == {7, 8, 9, 10}  # no change 7, down 8 (9 through 0), up 10
    assert max(gaps) == LOOP == 10
    # At the SM clock the minimum spacing is 10 us: >= 20x margin on the encoder's ~2 kHz edges.
    assert LOOP * 10**6 // board_rp2.QUAD_SM_FREQ_HZ == 10
    assert LOOP / board_rp2.QUAD_SM_FREQ_HZ <= 1 / (20 * 2000)


def test_counts_up_then_down_exactly() -> None:
    wave = Waveform(0)
    net = wave.steps(20, 15, [+1] * 100 + [-1] * 140)
    run = run_decoder(wave, wave.end + 40)
    assert net == -40
    assert_count(run, -40)


@pytest.mark.parametrize("s0", [0, 1, 2, 3])
def test_initial_pin_state_is_not_counted(s0: int) -> None:
    wave = Waveform(s0)
    wave.steps(30, 12, [+1] * 9)
    run = run_decoder(wave, wave.end + 30)
    assert run.pushed[0] == 0  # the garbage X of before the prelude is gone
    assert_count(run, 9)


def test_edges_at_the_minimum_spacing_count_exactly_at_every_phase() -> None:
    pattern = [+1] * 20 + [-1, +1] * 6 + [-1] * 27 + [+1, +1, -1] * 3
    expected = sum(pattern)
    for phase in range(LOOP):
        wave = Waveform(2)
        wave.steps(30 + phase, LOOP, pattern)
        run = run_decoder(wave, wave.end + 2 * LOOP)
        assert_count(run, expected)


def test_edges_closer_than_the_minimum_can_be_lost() -> None:
    # The bound is tight: one cycle less and two edges can fall between two samples.
    wave = Waveform(0)
    wave.steps(30, LOOP - 1, [+1] * 60)
    run = run_decoder(wave, wave.end + 2 * LOOP)
    assert run.x < 60


@pytest.mark.parametrize("width", [1, 2, 5, 9, 25])
@pytest.mark.parametrize("channel", [1, 2])  # A, B
def test_a_glitch_that_goes_and_comes_back_nets_zero(width: int, channel: int) -> None:
    for s0 in range(4):
        wave = Waveform(s0)
        clock = 25
        for offset in range(LOOP):  # a pulse at every phase of the loop
            wave.change(clock + offset, wave.states[-1] ^ channel)
            wave.change(clock + offset + width, wave.states[-1] ^ channel)
            clock += width + 2 * LOOP
        run = run_decoder(wave, clock + LOOP)
        assert_count(run, 0)


def test_a_glitch_between_real_edges_while_moving_nets_zero() -> None:
    wave = Waveform(0)
    clock = 20
    for i in range(30):
        wave.steps(clock, 1, [+1])
        wave.change(clock + LOOP + i % 7, wave.states[-1] ^ (1 + i % 2))
        wave.change(clock + LOOP + i % 7 + 1 + i % 3, wave.states[-1] ^ (1 + i % 2))
        clock += 3 * LOOP
    run = run_decoder(wave, clock + LOOP)
    assert_count(run, 30)


def test_a_full_fifo_keeps_old_words_so_the_cpu_reads_level_plus_one() -> None:
    wave = Waveform(0)
    wave.steps(60, 20, [+1] * 12)
    run = run_decoder(wave, wave.end + 40, drain=False)
    fifo = list(run.final.receive_fifo)
    assert fifo == [0, 0, 0, 0]  # the first four pushes; later ones were dropped
    assert run.x == 12
    # board_rp2.read_counts: take the 4 waiting words, then one more, pushed after the read began.
    run.final.receive_fifo.clear()
    cycles = run.final.clock + LOOP
    last = None
    for _, state in emulate(
        PROGRAM.opcodes,
        stop_when=lambda _op, s: s.clock >= cycles,
        initial_state=run.final,
        input_source=wave.source(),
        shift_isr_right=False,
        shift_osr_right=True,
        wrap_target=PROGRAM.wrap_target,
        wrap_top=PROGRAM.wrap_top,
    ):
        if state.receive_fifo and last is None:
            last = state.receive_fifo[0]
    assert last == 12


@settings(max_examples=25)
@given(
    s0=st.integers(0, 3),
    moves=st.lists(
        st.tuples(st.sampled_from([+1, -1, 0]), st.integers(LOOP, 3 * LOOP)),
        min_size=1,
        max_size=40,
    ),
)
def test_any_valid_step_sequence_counts_exactly(s0: int, moves: list[tuple[int, int]]) -> None:
    wave = Waveform(s0)
    clock, net = 15, 0
    for step, gap in moves:
        if step:
            net += wave.steps(clock, 1, [step])
        clock += gap  # a 0 step is a pause of *gap* cycles
    run = run_decoder(wave, clock + LOOP)
    assert_count(run, net)
