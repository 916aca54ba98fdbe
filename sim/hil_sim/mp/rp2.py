"""Simulated ``rp2`` module: a real PIO assembler and a plant-fed StateMachine.

MicroPython-compatible (unix port) and importable by CPython. ``asm_pio`` assembles a decorated
function into 16-bit PIO opcodes exactly as the Pico's ``rp2.asm_pio`` does (same names, same
constants); the opcodes are what the pioemu tests run. The simulated ``StateMachine`` does not
execute opcodes at run time (too slow): a state machine whose ``in_base`` is the encoder's A pin
delivers the plant's quantised encoder count through a 4-word RX FIFO model.
"""

import simhw

SYS_CLOCK_HZ = 125_000_000  # Hz, RP2040 default system clock (divider base for StateMachine freq)
FIFO_DEPTH = 4  # words per unjoined FIFO
_MEM_SIZE = 32  # instructions per PIO block


class PIOASMError(Exception):
    """Raised for a PIO program the assembler rejects; the message names the offending value."""


class PIO:
    """One PIO block (0 or 1): constants, instruction memory and state machine access."""

    IN_LOW = 0
    IN_HIGH = 1
    OUT_LOW = 2
    OUT_HIGH = 3
    SHIFT_LEFT = 0
    SHIFT_RIGHT = 1
    JOIN_NONE = 0
    JOIN_TX = 1
    JOIN_RX = 2
    IRQ_SM0 = 0x100
    IRQ_SM1 = 0x200
    IRQ_SM2 = 0x400
    IRQ_SM3 = 0x800

    def __init__(self, id: int) -> None:
        if id not in (0, 1):
            raise ValueError("PIO id must be 0 or 1, got %r" % (id,))
        self._id = id

    def add_program(self, program: "PIOProgram") -> None:
        """Load *program* (SDK placement: the highest free offset that fits)."""
        _load(self._id, program)

    def remove_program(self, program: "PIOProgram | None" = None) -> None:
        """Free *program*'s instructions, or every program of this block when None."""
        loaded = _loaded[self._id]
        for p in list(loaded):
            if program is None or p is program:
                del loaded[p]

    def state_machine(self, id: int, program: "PIOProgram | None" = None, *args, **kwargs):
        """StateMachine *id* (0..3) of this block."""
        if not 0 <= id <= 3:
            raise ValueError("state machine id must be 0..3, got %r" % (id,))
        return StateMachine(self._id * 4 + id, program, *args, **kwargs)

    def irq(self, handler=None, trigger=0xF00, hard=False):
        return None


class PIOProgram:
    """An assembled program: ``opcodes`` (list of 16-bit ints) plus its state machine config.

    ``wrap_target``/``wrap_top`` are instruction indices within the program; ``offset`` is where
    it was loaded per PIO block (``None`` until loaded); ``labels`` maps label -> index.
    """

    def __init__(self, opcodes, labels, cfg) -> None:
        self.opcodes = opcodes
        self.labels = labels
        self.wrap_target = cfg["wrap_target"]
        self.wrap_top = cfg["wrap_top"]
        self.sideset_count = cfg["sideset_count"]
        self.side_pindir = cfg["side_pindir"]
        self.out_init = cfg["out_init"]
        self.set_init = cfg["set_init"]
        self.sideset_init = cfg["sideset_init"]
        self.in_shiftdir = cfg["in_shiftdir"]
        self.out_shiftdir = cfg["out_shiftdir"]
        self.autopush = cfg["autopush"]
        self.autopull = cfg["autopull"]
        self.push_thresh = cfg["push_thresh"]
        self.pull_thresh = cfg["pull_thresh"]
        self.fifo_join = cfg["fifo_join"]
        self.offset: list = [None, None]  # per PIO block

    def __len__(self) -> int:
        return len(self.opcodes)


# --- assembler -------------------------------------------------------------------------------

# Operand constants, same values as MicroPython's rp2 module (see the rp2 stubs' asm_pio_rp2040).
_EXEC = 8  # sentinel for the `exec` destination: 4 for mov, 7 for out
_CONSTS = {
    "gpio": 0, "pins": 0, "x": 1, "y": 2, "null": 3, "pindirs": 4, "pc": 5, "status": 5,
    "isr": 6, "osr": 7, "exec": _EXEC,
    "not_x": 1, "x_dec": 2, "not_y": 3, "y_dec": 4, "x_not_y": 5, "pin": 6, "not_osre": 7,
    "noblock": 0x01, "block": 0x21, "clear": 0x40, "iffull": 0x40, "ifempty": 0x40,
}


def _invert(src: int) -> int:
    return src | 0x08


def _reverse(src: int) -> int:
    return src | 0x10


def _rel(index: int) -> int:
    return index | 0x10


def _bits(value, lo: int, hi: int, what: str) -> int:
    if not isinstance(value, int) or not lo <= value <= hi:
        raise PIOASMError("%s must be %d..%d, got %r" % (what, lo, hi, value))
    return value


class _Instr:
    """Handle returned by an instruction: ``.side(v)``, ``.delay(n)`` and ``[n]`` modify it."""

    def __init__(self, em: "_Emitter", index: int) -> None:
        self._em = em
        self._i = index

    def side(self, value: int) -> "_Instr":
        em = self._em
        if em.sideset_count == 0:
            raise PIOASMError("side(%r) used but the program has no sideset_init" % (value,))
        em.side[self._i] = _bits(value, 0, (1 << em.sideset_count) - 1, "side-set value")
        return self

    def delay(self, cycles: int) -> "_Instr":
        em = self._em
        self._em.delay[self._i] = _bits(cycles, 0, em.max_delay, "delay")
        return self

    def __getitem__(self, cycles: int) -> "_Instr":
        return self.delay(cycles)


class _Emitter:
    """Collects instructions in two passes (labels first, then encodings)."""

    def __init__(self, sideset_count: int, sideset_opt: bool = False) -> None:
        self.sideset_count = sideset_count
        self.sideset_opt = sideset_opt
        nbits = sideset_count + (1 if sideset_opt else 0)
        if nbits > 5:
            raise PIOASMError("at most 5 side-set bits, got %d" % nbits)
        self.max_delay = (1 << (5 - nbits)) - 1
        self.labels: dict = {}
        self.final = False
        self.begin(False)

    def begin(self, final: bool) -> None:
        self.final = final
        self.words: list = []
        self.delay: list = []
        self.side: list = []
        self.wrap_target = 0
        self.wrap_top = -1

    def emit(self, word: int) -> _Instr:
        if len(self.words) >= _MEM_SIZE:
            raise PIOASMError("program exceeds %d instructions" % _MEM_SIZE)
        self.words.append(word)
        self.delay.append(0)
        self.side.append(None)
        return _Instr(self, len(self.words) - 1)

    def address(self, label) -> int:
        if isinstance(label, int):
            return _bits(label, 0, 31, "jmp address")
        if label in self.labels:
            return self.labels[label]
        if self.final:
            raise PIOASMError("unknown label %r" % (label,))
        return 0

    def encode(self) -> list:
        n = self.sideset_count
        out = []
        for word, delay, side in zip(self.words, self.delay, self.side):  # noqa: B905 (MicroPython)
            field = delay
            if side is not None or (n and not self.sideset_opt):
                s = side or 0
                if self.sideset_opt:
                    s |= 1 << n if side is not None else 0
                    field |= s << (4 - n)
                else:
                    field |= s << (5 - n)
            out.append(word | (field << 8))
        return out

    # directives
    def d_label(self, name) -> None:
        if not self.final:
            if name in self.labels:
                raise PIOASMError("duplicate label %r" % (name,))
            self.labels[name] = len(self.words)

    def d_wrap_target(self) -> None:
        self.wrap_target = len(self.words)

    def d_wrap(self) -> None:
        if not self.words:
            raise PIOASMError("wrap() before any instruction")
        self.wrap_top = len(self.words) - 1

    def i_word(self, instr: int, label=None) -> _Instr:
        extra = 0 if label is None else self.address(label)
        return self.emit(_bits(instr, 0, 0xFFFF, "word") | extra)

    # instructions
    def i_nop(self) -> _Instr:
        return self.emit(0xA042)  # mov y, y

    def i_jmp(self, cond, label=None) -> _Instr:
        if label is None:
            cond, label = 0, cond
        elif cond is None:
            cond = 0
        _bits(cond, 0, 7, "jmp condition")
        return self.emit(0x0000 | cond << 5 | self.address(label))

    def i_wait(self, polarity: int, src, index: int) -> _Instr:
        _bits(polarity, 0, 1, "wait polarity")
        if src is self._irq_fn:
            code = 2
            _bits(index & ~0x10, 0, 7, "wait irq index")
        elif src == 0:  # gpio
            code = 0
        elif src == 6:  # pin
            code = 1
        else:
            raise PIOASMError("wait source must be gpio, pin or irq, got %r" % (src,))
        return self.emit(0x2000 | polarity << 7 | code << 5 | _bits(index, 0, 31, "wait index"))

    def i_in(self, src: int, count: int) -> _Instr:
        if src not in (0, 1, 2, 3, 6, 7):
            raise PIOASMError("in_ source must be pins/x/y/null/isr/osr, got %r" % (src,))
        return self.emit(0x4000 | src << 5 | (_bits(count, 1, 32, "in_ bit count") & 31))

    def i_out(self, dest: int, count: int) -> _Instr:
        if dest == _EXEC:
            dest = 7
        elif not 0 <= dest <= 6:
            raise PIOASMError("out destination invalid: %r" % (dest,))
        return self.emit(0x6000 | dest << 5 | (_bits(count, 1, 32, "out bit count") & 31))

    def _fifo(self, base: int, flags: tuple, what: str) -> _Instr:
        f = 0
        for a in flags:
            if a not in (0x01, 0x21, 0x40):
                raise PIOASMError("%s flag must be block, noblock or if-flag, got %r" % (what, a))
            f |= a
        block = 0x20 if (f & 0x20 or not f & 0x01) else 0
        return self.emit(base | (f & 0x40) | block)

    def i_push(self, *flags) -> _Instr:
        return self._fifo(0x8000, flags, "push")

    def i_pull(self, *flags) -> _Instr:
        return self._fifo(0x8080, flags, "pull")

    def i_mov(self, dest: int, src: int) -> _Instr:
        if dest == _EXEC:
            dest = 4
        elif dest not in (0, 1, 2, 5, 6, 7):
            raise PIOASMError("mov destination invalid on RP2040: %r" % (dest,))
        _bits(src, 0, 0x17, "mov source")
        if src & 7 == 4 or src & 0x18 == 0x18:
            raise PIOASMError("mov source invalid: %r" % (src,))
        return self.emit(0xA000 | dest << 5 | src)

    def i_irq(self, mode, index=None) -> _Instr:
        if index is None:
            mode, index = 0, mode
        if mode not in (0, 0x01, 0x21, 0x40):
            raise PIOASMError("irq mode must be block/noblock/clear, got %r" % (mode,))
        _bits(index & ~0x10, 0, 7, "irq index")
        return self.emit(0xC000 | (mode & 0x60) | index)

    def i_set(self, dest: int, data: int) -> _Instr:
        if dest not in (0, 1, 2, 4):
            raise PIOASMError("set destination must be pins/x/y/pindirs, got %r" % (dest,))
        return self.emit(0xE000 | dest << 5 | _bits(data, 0, 31, "set data"))

    def namespace(self) -> dict:
        self._irq_fn = self.i_irq  # one bound method object: `irq` is also wait()'s source
        ns: dict = dict(_CONSTS)
        ns.update({
            "invert": _invert, "reverse": _reverse, "rel": _rel,
            "label": self.d_label, "wrap_target": self.d_wrap_target, "wrap": self.d_wrap,
            "word": self.i_word, "nop": self.i_nop, "jmp": self.i_jmp, "wait": self.i_wait,
            "in_": self.i_in, "out": self.i_out, "push": self.i_push, "pull": self.i_pull,
            "mov": self.i_mov, "irq": self._irq_fn, "set": self.i_set,
        })
        return ns


def _run_with(f, ns: dict) -> None:
    """Call *f* with *ns* injected into its module globals, then restore them."""
    g = f.__globals__
    saved = {}
    for k in ns:
        if k in g:
            saved[k] = g[k]
    g.update(ns)
    try:
        f()
    finally:
        for k in ns:
            if k in saved:
                g[k] = saved[k]
            else:
                del g[k]


def _pin_count(init) -> int:
    if init is None:
        return 0
    if isinstance(init, (tuple, list)):
        return len(init)
    return 1


def asm_pio(*, out_init=None, set_init=None, sideset_init=None, side_pindir=False,
            in_shiftdir=0, out_shiftdir=0, autopush=False, autopull=False,
            push_thresh=32, pull_thresh=32, fifo_join=PIO.JOIN_NONE):
    """Decorator: assemble the decorated PIO function into a :class:`PIOProgram`."""
    nside = _pin_count(sideset_init)
    if _pin_count(set_init) > 5:
        raise PIOASMError("set_init: at most 5 pins")
    _bits(push_thresh, 1, 32, "push_thresh")
    _bits(pull_thresh, 1, 32, "pull_thresh")

    def assemble(f) -> PIOProgram:
        em = _Emitter(nside)
        for final in (False, True):
            em.begin(final)
            _run_with(f, em.namespace())
        if not em.words:
            raise PIOASMError("empty PIO program")
        top = em.wrap_top if em.wrap_top >= 0 else len(em.words) - 1
        cfg = {
            "wrap_target": em.wrap_target, "wrap_top": top, "sideset_count": nside,
            "side_pindir": side_pindir, "out_init": out_init, "set_init": set_init,
            "sideset_init": sideset_init, "in_shiftdir": in_shiftdir,
            "out_shiftdir": out_shiftdir, "autopush": autopush, "autopull": autopull,
            "push_thresh": push_thresh, "pull_thresh": pull_thresh, "fifo_join": fifo_join,
        }
        return PIOProgram(em.encode(), dict(em.labels), cfg)

    return assemble


def asm_pio_encode(instr: str, sideset_count: int, sideset_opt: bool = False) -> int:
    """Assemble one instruction given as text, e.g. ``asm_pio_encode("set(0, 1)", 0) == 57345``."""
    em = _Emitter(sideset_count, sideset_opt)
    em.begin(True)
    eval(instr, em.namespace())
    if len(em.words) != 1:
        raise PIOASMError("expected one instruction in %r" % (instr,))
    return em.encode()[0]


# --- instruction memory and state machines ---------------------------------------------------

_loaded: list = [{}, {}]  # per PIO block: program -> offset


def _load(pio: int, program: PIOProgram) -> int:
    loaded = _loaded[pio]
    if program in loaded:
        return loaded[program]
    used = 0
    for p, off in loaded.items():
        used |= ((1 << len(p)) - 1) << off
    mask = (1 << len(program)) - 1
    for off in range(_MEM_SIZE - len(program), -1, -1):  # like the SDK: from the top down
        if not used & (mask << off):
            loaded[program] = off
            program.offset[pio] = off
            return off
    raise OSError(12, "ENOMEM: no room for %d instructions in PIO%d" % (len(program), pio))


def _pin_id(pin) -> "int | None":
    if pin is None or isinstance(pin, int):
        return pin
    return pin._id


class StateMachine:
    """State machine 0..7 (PIO0: 0..3, PIO1: 4..7).

    Counts come from ``simhw.encoder_counts()`` when ``in_base`` is the encoder's A pin; X starts
    at 0 and ``exec("set(x, n)")`` re-bases it to n. The RX FIFO behaves as with a program that
    pushes with ``noblock`` every few µs: it is always full, and a full FIFO keeps its *old* words.
    """

    def __init__(self, id: int, program: "PIOProgram | None" = None, *args, **kwargs) -> None:
        if not 0 <= id <= 7:
            raise ValueError("state machine id must be 0..7, got %r" % (id,))
        self._id = id
        self._program: "PIOProgram | None" = None
        self._active = False
        self._rx: list = []
        self._tx: list = []
        self._encoder = False
        self._base = 0
        if program is not None:
            self.init(program, *args, **kwargs)

    def init(self, program: PIOProgram, freq: int = -1, *, in_base=None, out_base=None,
             set_base=None, jmp_pin=None, sideset_base=None, in_shiftdir=None,
             out_shiftdir=None, push_thresh=None, pull_thresh=None) -> None:
        if not isinstance(program, PIOProgram):
            raise TypeError("program must come from rp2.asm_pio, got %r" % (program,))
        if freq != -1:
            div = SYS_CLOCK_HZ / freq
            if not 1 <= div < 65536:
                raise ValueError("freq %r Hz out of range for a %d Hz clock" % (freq, SYS_CLOCK_HZ))
        self.freq_hz = SYS_CLOCK_HZ if freq == -1 else freq
        self.offset = _load(self._id // 4, program)
        self._program = program
        self._active = False
        self._rx = []
        self._tx = []
        self.in_base = _pin_id(in_base)
        self._encoder = self.in_base == simhw.ENC_A_PIN
        self._base = simhw.encoder_counts() if self._encoder else 0

    def active(self, value=None) -> bool:
        if value is not None:
            if self._program is None:
                raise ValueError("StateMachine %d has no program" % self._id)
            self._active = bool(value)
        return self._active

    def restart(self) -> None:
        self._rx = []

    def exec(self, instr) -> None:
        """Execute one instruction (text or opcode); only ``set x`` changes simulated state."""
        if self._program is None:
            raise ValueError("StateMachine %d has no program" % self._id)
        op = asm_pio_encode(instr, self._program.sideset_count) if isinstance(instr, str) else instr
        if op & 0xE0E0 == 0xE020 and self._encoder:  # set(x, n)
            self._base = simhw.encoder_counts() - (op & 0x1F)

    def _count(self) -> int:
        return (simhw.encoder_counts() - self._base) & 0xFFFFFFFF

    def _fill(self) -> None:
        if self._active and self._encoder:
            while len(self._rx) < FIFO_DEPTH:
                self._rx.append(self._count())

    def rx_fifo(self) -> int:
        """Words waiting in the RX FIFO (4 while the encoder program runs)."""
        self._fill()
        return len(self._rx)

    def tx_fifo(self) -> int:
        return len(self._tx)

    def get(self, buf=None, shift: int = 0) -> int:
        """Oldest RX word (unsigned 32-bit) >> *shift*; a Pico would block forever when empty."""
        if buf is not None:
            raise NotImplementedError("simulated StateMachine.get supports buf=None only")
        simhw.check_watchdog()
        self._fill()
        if not self._rx:
            raise RuntimeError("SM %d: get() on an empty RX FIFO would block forever" % self._id)
        value = self._rx.pop(0)
        self._fill()  # the program pushes again right after a word is taken
        return value >> shift

    def put(self, value: int, shift: int = 0) -> None:
        if len(self._tx) >= FIFO_DEPTH:
            raise RuntimeError("SM %d: put() on a full TX FIFO would block forever" % self._id)
        self._tx.append((value << shift) & 0xFFFFFFFF)

    def irq(self, handler=None, trigger=0, hard=False):
        return None
