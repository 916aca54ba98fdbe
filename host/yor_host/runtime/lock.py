"""One ``yor supervise`` at a time: an advisory ``flock`` on a lock file holding the owner's PID.

Two supervisors would fight over the same devices (and each would believe it alone commands
them). The lock is ``fcntl.flock`` on an open file: the kernel drops it when the holder exits,
however it exits (kill -9 included), so a stale file never blocks a restart. The file is not
deleted on release: unlinking a locked path lets a third process lock a new file of the same
name while a second one still waits on the old inode.

Scope: one lock file per user (the default path depends on the user), so it stops the same user
from starting two supervisors; a second user is stopped by the devices themselves (the lift port
is opened exclusively).
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path
from types import TracebackType
from typing import Self

from yor_host.core.errors import YorError

LOCK_NAME = "yor-supervise.lock"


def default_lock_path() -> Path:
    """``$XDG_RUNTIME_DIR/yor-supervise.lock`` when that directory exists, else
    ``/tmp/yor-supervise-<uid>.lock``."""
    runtime = os.environ.get("XDG_RUNTIME_DIR", "")
    if runtime and os.path.isdir(runtime):
        return Path(runtime) / LOCK_NAME
    return Path("/tmp") / f"yor-supervise-{os.getuid()}.lock"


class LockHeldError(YorError, RuntimeError):
    """Another process holds the lock; ``pid`` is the PID it wrote (None when unreadable)."""

    def __init__(self, path: Path, pid: int | None) -> None:
        self.path = path
        self.pid = pid
        who = f"PID {pid}" if pid is not None else "a process whose PID is not recorded yet"
        hint = f"kill {pid}" if pid is not None else f"fuser -v {path}"
        super().__init__(
            f"another yor supervise is running ({who}, lock {path}): stop it first "
            f"(systemctl stop yor-supervise, or {hint})"
        )


def _read_pid(fd: int) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 64).decode("ascii", "replace").strip()
        pid = int(text.split()[0]) if text else 0
    except (OSError, ValueError, IndexError):
        return None
    return pid if pid > 0 else None


class DevicesHeldError(YorError, RuntimeError):
    """A tool that writes to devices refused: a running ``yor supervise`` holds them."""


def supervisor_pid(path: str | os.PathLike[str] | None = None) -> int | None:
    """The PID of the ``yor supervise`` holding the lock at ``path`` (default: the default lock
    path), 0 when it is held but the PID is not recorded yet, None when nothing holds it.

    Probes with a shared non-blocking ``flock``, released at once: it never blocks a supervisor
    starting at the same moment for longer than the probe.
    """
    p = Path(path) if path is not None else default_lock_path()
    try:
        fd = os.open(p, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW)
    except OSError:
        return None  # no lock file: no supervisor has run here since boot
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                return _read_pid(fd) or 0
            raise
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def refuse_while_supervised(tool: str, path: str | os.PathLike[str] | None = None) -> None:
    """Raise ``DevicesHeldError`` naming the running ``yor supervise`` if one holds the devices:
    a tool that writes to a device must not do so behind the supervisor's back."""
    pid = supervisor_pid(path)
    if pid is None:
        return
    p = Path(path) if path is not None else default_lock_path()
    who = f"PID {pid}" if pid else "a starting process"
    raise DevicesHeldError(
        f"{tool} refused: yor supervise is running ({who}, lock {p}) and holds the devices; "
        "command the robot through it (yor state, yor enable, yor base, yor arm, yor grippers) "
        "or stop it first (systemctl stop yor-supervise)")


class SingleInstanceLock:
    """``with SingleInstanceLock():`` holds the lock for the block or raises ``LockHeldError``.

    Non-blocking. ``acquire``/``release`` for use without ``with``; ``release`` is idempotent.
    The descriptor is close-on-exec, so programs this process starts do not keep the lock.
    """

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        self.path = Path(path) if path is not None else default_lock_path()
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def holder_pid(self) -> int | None:
        """The PID recorded in the lock file (whoever holds it now, or held it last)."""
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            return None
        try:
            return _read_pid(fd)
        finally:
            os.close(fd)

    def acquire(self) -> None:
        if self._fd is not None:
            return
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW,
                         0o644)
        except OSError as e:
            raise OSError(e.errno, f"cannot open the lock file {self.path}: {e.strerror}") from e
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            pid = _read_pid(fd)
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise LockHeldError(self.path, pid) from None
            raise
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        except OSError:
            os.close(fd)
            raise
        self._fd = fd

    def release(self) -> None:
        fd = self._fd
        if fd is None:
            return
        self._fd = None
        try:
            os.ftruncate(fd, 0)  # no PID left behind to mislead the next reader
        except OSError:
            pass
        os.close(fd)  # closing drops the flock

    def __enter__(self) -> Self:
        self.acquire()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()
