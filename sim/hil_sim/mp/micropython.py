"""Stand-in for MicroPython's built-in ``micropython`` module, for CPython only.

The unix port never loads this file: ``micropython`` is not an extensible built-in, so its own
module (with the real ``kbd_intr``) always wins. Under CPython the firmware's board module needs
``const`` and ``kbd_intr``; the last ``kbd_intr`` argument is kept in ``kbd_intr_char`` for tests
(3 = Ctrl-C raises KeyboardInterrupt, -1 = disabled, as after ``lock_repl``).
"""

kbd_intr_char = 3


def const(value):
    return value


def kbd_intr(chr: int) -> None:
    global kbd_intr_char
    kbd_intr_char = chr


def opt_level(level=None):
    return 0 if level is None else None


def schedule(func, arg) -> None:
    func(arg)


def heap_lock() -> int:
    return 0


def heap_unlock() -> int:
    return 0


def mem_info(verbose=None) -> None:
    return None


def native(f):
    return f


def viper(f):
    return f
