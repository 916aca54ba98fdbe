"""The pseudo-terminals the emulated serial devices (the Pico, the U2D2) present as their ports.

A host opens the slave's path (``/dev/pts/N``) exactly like ``/dev/ttyACM0`` or ``/dev/ttyUSB0``;
the emulator reads and writes the master end.
"""

from __future__ import annotations

import contextlib
import os
import tty


def open_raw_pty() -> tuple[int, int, str]:
    """A new pseudo-terminal, its slave in raw mode: (master fd, slave fd, the slave's path)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def close_fds(*fds: int | None) -> None:
    """Close every descriptor given (None skipped), ignoring one that is already closed."""
    for fd in fds:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)


__all__ = ["close_fds", "open_raw_pty"]
