"""The lift Pico's board module: the only firmware file that touches pins, PWM, PIO, WDT and REPL.

Pin map and wiring: docs/wiring.md. The interface (``Board``) is fixed by docs/design.md; the same
file runs on the Pico and, with the simulated ``machine``/``rp2`` of ``hil_sim/mp``, in the HIL
simulator and the tests.
"""

import machine
import micropython
import rp2
import select
import sys
from micropython import const

TYPE_CHECKING = False
if TYPE_CHECKING:  # the PIO assembler's names, for type checkers only (asm_pio injects them)
    from rp2.asm_pio import *  # noqa: F403
# ruff: noqa: F405  (those names, used in quadrature_pio)

ENC_A_PIN = const(2)  # ENC_B must be ENC_A + 1: the PIO reads both with in_(pins, 2)
ENC_B_PIN = const(3)
RPWM_PIN = const(4)  # PWM slice 2 A: drive up (+)
LPWM_PIN = const(5)  # PWM slice 2 B: drive down (-)
R_EN_PIN = const(6)
L_EN_PIN = const(7)
ESTOP_PIN = const(8)  # NC e-stop loop to GND, pull-up: high = loop open = stop
MAINT_PIN = const(9)  # MAINT jumper to GND, pull-up: low at boot = maintenance
# Optional bottom limit switch (docs/wiring.md): a normally-open contact to GND that closes in the
# last millimetre of travel, pull-up: low = at the bottom. None = not fitted (the default); set
# it (GP10 is free) when one is wired, and homing then takes the switch as its evidence.
BOTTOM_SWITCH_PIN: int | None = None
LED_PIN = const(25)

DUTY_FULL = const(10000)  # full-scale duty, same scale as lift.control (1/10000)
PWM_FREQ_HZ = const(20000)  # Hz, above hearing; both channels share slice 2's frequency
WDT_MAX_MS = const(8300)  # ms; the RP2040 watchdog tops out near 8.3 s
USB_READ_MAX = const(256)  # bytes returned by one usb_read() at most (bounds the loop time)

QUAD_SM_ID = const(0)  # PIO0, state machine 0
QUAD_SM_FREQ_HZ = const(1000000)  # Hz: clock divider 125 at the default 125 MHz system clock
QUAD_LOOP_CYCLES = const(10)  # SM cycles of the decoder's longest loop = minimum edge spacing
# 10 cycles at 1 MHz = 10 us between any two edges (A or B): a 100 kHz edge rate, 50x the lift
# encoder's ~2 kHz at full speed. Edges closer than this can merge into one double step
# (both bits changed), which the decoder ignores: the count then loses 2.
# Executed by the CPU before the state machine starts: X = 0, and ISR/OSR = the pins' state now,
# so the first loop compares against the real state (not 00) and cannot count a phantom edge.
QUAD_SM_PRELUDE = ("set(x, 0)", "mov(isr, null)", "in_(pins, 2)", "mov(osr, isr)")


@rp2.asm_pio(in_shiftdir=rp2.PIO.SHIFT_LEFT, out_shiftdir=rp2.PIO.SHIFT_RIGHT)
def quadrature_pio() -> None:
    """x4 quadrature decoder counting in X; publishes X to the RX FIFO on every loop.

    State s = B << 1 | A (``in_(pins, 2)`` with in_base = ENC_A). ISR holds old s; after
    ``in_(pins, 2)`` (shift left) it holds old << 2 | new, the index into the jump table at
    addresses 0..15. Counting up = A leads B: s goes 0 -> 1 -> 3 -> 2 -> 0. A change of both bits
    (a missed edge) and no change leave X alone. Loop lengths: no change 7 cycles, down 8 (9 when
    X wraps through 0), up 10 (QUAD_LOOP_CYCLES). ``mov(pc, isr)`` jumps to an absolute address,
    and unlike JMP targets it is not relocated when the program loads at an offset: the program is
    padded to all 32 instructions so the only place it can load is offset 0.
    The CPU runs QUAD_SM_PRELUDE first; execution then starts at address 0 (a no-change entry).
    """
    # 0..15: jump table, index = old << 2 | new
    jmp("publish")  # 0  00 -> 00
    jmp("up")  # 1  00 -> 01
    jmp("down")  # 2  00 -> 10
    jmp("publish")  # 3  00 -> 11 (missed edge)
    jmp("down")  # 4  01 -> 00
    jmp("publish")  # 5  01 -> 01
    jmp("publish")  # 6  01 -> 10 (missed edge)
    jmp("up")  # 7  01 -> 11
    jmp("up")  # 8  10 -> 00
    jmp("publish")  # 9  10 -> 01 (missed edge)
    jmp("publish")  # 10 10 -> 10
    jmp("down")  # 11 10 -> 11
    jmp("publish")  # 12 11 -> 00 (missed edge)
    jmp("down")  # 13 11 -> 01
    jmp("up")  # 14 11 -> 10
    jmp("publish")  # 15 11 -> 11
    label("down")  # 16: X -= 1 (jmp x_dec always decrements; both outcomes go on to publish)
    jmp(x_dec, "publish")
    jmp("publish")  # 17: X was 0 and is now 0xFFFFFFFF
    label("up")  # 18: X += 1 as ~(~X - 1)
    mov(x, invert(x))
    jmp(x_dec, "up_done")  # 19
    label("up_done")
    mov(x, invert(x))  # 20
    label("publish")
    mov(isr, x)  # 21
    push(noblock)  # 22: never stalls; a full FIFO keeps its old words (see read_counts)
    out(isr, 2)  # 23: ISR = new state (OSR's low 2 bits, OSR shifts right)
    in_(pins, 2)  # 24: ISR = old << 2 | new
    mov(osr, isr)  # 25: keep a copy: its low 2 bits are the next loop's old state
    mov(pc, isr)  # 26: into the jump table
    wrap()
    for _ in range(5):  # 27..31: never executed; fill the memory so the load offset is 0
        nop()


class Board:
    """Pins, PWM, PIO decoder, watchdog, REPL lock and USB serial of the lift Pico."""

    def __init__(self) -> None:
        """Configure every pin with the motor disabled (enables low before anything else)."""
        Pin = machine.Pin
        self._r_en = Pin(R_EN_PIN, Pin.OUT, value=0)
        self._l_en = Pin(L_EN_PIN, Pin.OUT, value=0)
        self._rpwm = machine.PWM(Pin(RPWM_PIN))
        self._lpwm = machine.PWM(Pin(LPWM_PIN))
        for pwm in (self._rpwm, self._lpwm):
            pwm.duty_u16(0)
            pwm.freq(PWM_FREQ_HZ)
        self._estop = Pin(ESTOP_PIN, Pin.IN, Pin.PULL_UP)
        self._maint = Pin(MAINT_PIN, Pin.IN, Pin.PULL_UP)
        self._bottom: machine.Pin | None = None
        if BOTTOM_SWITCH_PIN is not None:
            self._bottom = Pin(BOTTOM_SWITCH_PIN, Pin.IN, Pin.PULL_UP)
        self._led = Pin(LED_PIN, Pin.OUT, value=1)  # on: firmware running
        enc_a = Pin(ENC_A_PIN, Pin.IN, Pin.PULL_UP)
        Pin(ENC_B_PIN, Pin.IN, Pin.PULL_UP)
        rp2.PIO(0).remove_program()  # offset 0 must be free (leftovers of a soft reset)
        sm = rp2.StateMachine(QUAD_SM_ID, quadrature_pio, freq=QUAD_SM_FREQ_HZ, in_base=enc_a)
        for instr in QUAD_SM_PRELUDE:
            sm.exec(instr)
        sm.active(1)
        self._sm = sm
        self._wdt: machine.WDT | None = None
        self._poll: select.poll | None = None  # registered on first usb_read

    def maintenance_pin_held(self) -> bool:
        """True while the MAINT jumper pulls GP9 low (main.py asks at boot)."""
        return self._maint.value() == 0

    def read_counts(self) -> int:
        """Signed quadrature count since Board() (counts; + = A leads B = up).

        The program pushes X with ``noblock`` every loop. Once the 4-word RX FIFO is full further
        pushes are dropped, so the words waiting are the oldest, not the latest. Taking the
        waiting words plus one more returns a word pushed after this call began (the last get()
        waits at most one decoder loop, 10 us).
        """
        sm = self._sm
        value = 0
        for _ in range(sm.rx_fifo() + 1):
            value = sm.get()
        if value & 0x80000000:
            value -= 0x100000000
        return value

    def set_drive(self, duty: int, enable: bool) -> None:
        """Drive the BTS7960: *duty* in ±DUTY_FULL (+ = RPWM = up); enable=False coasts.

        enable=True with duty 0 brakes (both low sides on). The PWM of the idle direction is
        zeroed before the other one rises, and the enables drop before the PWMs on disable.
        """
        if not enable:
            self._r_en.value(0)
            self._l_en.value(0)
            self._rpwm.duty_u16(0)
            self._lpwm.duty_u16(0)
            return
        if duty > DUTY_FULL:
            duty = DUTY_FULL
        elif duty < -DUTY_FULL:
            duty = -DUTY_FULL
        # 10000 * 65535 < 2**30: stays a small int on the Pico
        level = (duty if duty >= 0 else -duty) * 65535 // DUTY_FULL
        if duty >= 0:
            self._lpwm.duty_u16(0)
            self._rpwm.duty_u16(level)
        else:
            self._rpwm.duty_u16(0)
            self._lpwm.duty_u16(level)
        self._r_en.value(1)
        self._l_en.value(1)

    def bottom_switch(self) -> bool | None:
        """True while the bottom limit switch is closed (GP low); None when none is fitted.

        Normally open, so a broken wire reads "not at the bottom": homing then faults instead of
        taking a stall for the end stop."""
        if self._bottom is None:
            return None
        return self._bottom.value() == 0

    def estop_input(self) -> bool:
        """True when the e-stop loop is open (pressed, or a broken wire): GP8 reads high."""
        return self._estop.value() == 1

    def start_watchdog(self, timeout_ms: int) -> None:
        """Start machine.WDT with *timeout_ms* clamped to 1..WDT_MAX_MS (it cannot be stopped)."""
        if timeout_ms > WDT_MAX_MS:
            timeout_ms = WDT_MAX_MS
        elif timeout_ms < 1:
            timeout_ms = 1
        self._wdt = machine.WDT(timeout=timeout_ms)

    def feed_watchdog(self) -> None:
        if self._wdt is not None:
            self._wdt.feed()

    def lock_repl(self) -> None:
        """Ctrl-C (0x03) on USB becomes data instead of KeyboardInterrupt (locks out mpremote)."""
        micropython.kbd_intr(-1)

    def unlock_repl(self) -> None:
        micropython.kbd_intr(3)

    def usb_read(self) -> bytes:
        """Bytes waiting on USB serial, at most USB_READ_MAX; b"" when none (never blocks)."""
        poll = self._poll
        if poll is None:
            poll = select.poll()
            poll.register(sys.stdin, select.POLLIN)
            self._poll = poll
        buf = bytearray()
        read = sys.stdin.buffer.read
        while len(buf) < USB_READ_MAX and poll.poll(0):
            b = read(1)
            if not b:
                break
            buf.extend(b)
        return bytes(buf)

    def usb_write(self, data: bytes) -> None:
        sys.stdout.buffer.write(data)

    def reset(self) -> None:
        machine.reset()

    def reset_was_watchdog(self) -> bool:
        """True when this boot follows a watchdog reset."""
        return machine.reset_cause() == machine.WDT_RESET
