"""``yor demo remote``'s processes: its child processes (started in sessions of their own,
always stopped), the ground-truth recorder, and the client that is killed (:func:`mover_main`)."""

from __future__ import annotations

import contextlib
import json
import math
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from yor_host.core.errors import YorError


class RemoteDemoError(YorError, RuntimeError):
    """A step of the remote demo failed: a process died, a step timed out."""


# -- processes ------------------------------------------------------------------------------------
class Processes:
    """The demo's child processes: started in sessions of their own, stopped at the end whatever
    happens (SIGTERM, then SIGKILL after a grace period)."""

    def __init__(self, workdir: Path, say: Callable[[str], None]) -> None:
        self.workdir = workdir
        self.say = say
        self.procs: dict[str, subprocess.Popen[str]] = {}
        self.logs: dict[str, Path] = {}
        self.killed: set[str] = set()  # ended on purpose: not an error

    def start(self, name: str, argv: list[str], env: dict[str, str], *,
              stdout_pipe: bool = False, stdin_pipe: bool = False) -> subprocess.Popen[str]:
        log = self.workdir / f"{name}.log"
        self.logs[name] = log
        with log.open("w") as f:
            p = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE if stdout_pipe else f,
                                 stderr=f, stdin=subprocess.PIPE if stdin_pipe else
                                 subprocess.DEVNULL, text=True, start_new_session=True)
        self.procs[name] = p
        return p

    def log_tail(self, name: str, chars: int = 1500) -> str:
        try:
            return self.logs[name].read_text()[-chars:]
        except (KeyError, OSError):
            return ""

    def check(self, *names: str) -> None:
        """RemoteDemoError naming a process that has ended (with the tail of its log)."""
        for name in names or tuple(self.procs):
            p = self.procs.get(name)
            if p is not None and name not in self.killed and p.poll() is not None:
                raise RemoteDemoError(f"`{name}` ended (exit code {p.returncode}) during the "
                                      f"demo; its log {self.logs[name]}:\n{self.log_tail(name)}")

    def kill9(self, name: str) -> float:
        """SIGKILL ``name``; the monotonic time it was sent."""
        p = self.procs[name]
        self.killed.add(name)
        t = time.monotonic()
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        return t

    def stop(self, name: str, grace_s: float = 10.0) -> None:
        self.killed.add(name)
        p = self.procs.get(name)
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)

    def stop_all(self) -> None:
        # The clients and runtimes first, the simulator last (it removes its endpoints file).
        for name in sorted(self.procs, key=lambda n: n == "sim"):
            with contextlib.suppress(Exception):
                self.stop(name)
        for p in self.procs.values():
            if p.stdout is not None:
                p.stdout.close()
            if p.stdin is not None:
                with contextlib.suppress(OSError):
                    p.stdin.close()


def _read_line(p: subprocess.Popen[str], timeout_s: float, what: str) -> str:
    assert p.stdout is not None
    ready, _, _ = select.select([p.stdout], [], [], timeout_s)
    if not ready:
        raise RemoteDemoError(f"timed out after {timeout_s:g} s waiting for {what}")
    line = p.stdout.readline()
    if not line:
        raise RemoteDemoError(f"{what}: the process ended (exit code {p.wait(5)})")
    return line


def until(pred: Callable[[], bool], timeout_s: float, what: str, *,
          check: Callable[[], None] = lambda: None, period_s: float = 0.02) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        check()
        if time.monotonic() > end:
            raise RemoteDemoError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(period_s)


# -- ground truth ---------------------------------------------------------------------------------
class TruthRecorder:
    """Every ground-truth message of ``yor sim`` (hil_sim.truth) in a background thread;
    ``record()`` keeps them for a window, each with its ``t_s`` (``yor sim``'s
    ``time.monotonic()``, the clock this process reads too)."""

    def __init__(self, url: str) -> None:
        from hil_sim.truth import TruthSubscriber

        self._sub = TruthSubscriber(url)
        self._lock = threading.Lock()
        self._latest: Any = None
        self._latest_local = 0.0
        self._window: list[tuple[float, Any]] | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="truth", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last_t = None
        while not self._stop.is_set():
            try:
                tr = self._sub.latest(1.0)
            except Exception as e:  # a timeout: kept for latest() to report
                self.error = e
                continue
            if tr.t_s == last_t:
                time.sleep(0.002)
                continue
            last_t = tr.t_s
            now = time.monotonic()
            with self._lock:
                self._latest, self._latest_local = tr, now
                if self._window is not None:
                    # yor sim's time.monotonic() at the snapshot: this machine's one clock.
                    self._window.append((float(tr.t_s), tr))

    def latest(self, max_age_s: float = 1.0) -> Any:
        end = time.monotonic() + max_age_s + 2.0
        while True:
            with self._lock:
                if self._latest is not None and time.monotonic() - self._latest_local < max_age_s:
                    return self._latest
            if time.monotonic() > end:
                raise RemoteDemoError(f"no ground truth from `yor sim` for {max_age_s:g} s "
                                      f"({self.error})")
            time.sleep(0.005)

    def next(self, timeout_s: float = 2.0) -> Any:
        """The first message stamped after this call."""
        t0 = time.monotonic()
        end = t0 + timeout_s
        while time.monotonic() < end:
            with self._lock:
                if self._latest is not None and self._latest_local > t0:
                    return self._latest
            time.sleep(0.002)
        raise RemoteDemoError(f"no ground truth from `yor sim` for {timeout_s:g} s ({self.error})")

    @contextlib.contextmanager
    def record(self) -> Iterator[list[tuple[float, Any]]]:
        buf: list[tuple[float, Any]] = []
        with self._lock:
            self._window = buf
        try:
            yield buf
        finally:
            with self._lock:
                self._window = None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(3.0)
        with contextlib.suppress(Exception):
            self._sub.close()


def _pose7(v: Sequence[float]) -> np.ndarray:
    """4x4 from [x, y, z, qw, qx, qy, qz]."""
    x, y, z, w, i, j, k = (float(a) for a in v)
    n = math.sqrt(w * w + i * i + j * j + k * k) or 1.0
    w, i, j, k = w / n, i / n, j / n, k / n
    t = np.eye(4)
    t[:3, :3] = [[1 - 2 * (j * j + k * k), 2 * (i * j - k * w), 2 * (i * k + j * w)],
                 [2 * (i * j + k * w), 1 - 2 * (i * i + k * k), 2 * (j * k - i * w)],
                 [2 * (i * k - j * w), 2 * (j * k + i * w), 1 - 2 * (i * i + j * j)]]
    t[:3, 3] = (x, y, z)
    return t


def world_t_lift_top(tr: Any, side: str = "left") -> np.ndarray:
    """The lift_top frame in the world, from one EE site seen in both frames."""
    out: np.ndarray = _pose7(tr.ee_world[side]) @ np.linalg.inv(_pose7(tr.ee_lift_top[side]))
    return out


def quat_down(side: str) -> list[float]:
    """EE z down, EE x outward (+y for the left arm), as wxyz in the lift_top frame."""
    from hil_sim.grip_demo import _quat_down

    return [float(v) for v in _quat_down(side)]


# -- the killed client ----------------------------------------------------------------------------
class LeaseKeeper:
    """Renews a client's lease every third of its timeout in a thread of its own (the client's
    own renewal stops at the first refusal, and a runtime too busy to answer in time refuses
    "busy" while the lease lives on). Ends when the lease is gone or at ``stop()``."""

    def __init__(self, client: Any, timeout_s: float) -> None:
        self.client = client
        self.period_s = timeout_s / 3.0
        self.errors = 0
        self.gone = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lease-keeper", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from yor_client.errors import ClientError

        while not self._stop.wait(self.period_s):
            if not self.client.lease:
                continue
            try:
                self.client.renew()
            except ClientError as e:
                self.errors += 1
                if "not a live lease" in str(e):
                    self.gone = str(e)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


def acquire(client: Any, subsystems: Sequence[str], timeout_s: float) -> LeaseKeeper:
    """A lease as the operator source ``cli`` and its keeper (see :class:`LeaseKeeper`)."""
    client.acquire("cli", list(subsystems), timeout_s=timeout_s, renew=False)
    return LeaseKeeper(client, timeout_s)


def command_device(cmd: Sequence[Any]) -> str:
    """The subsystem a mover command (``[method, *args]``) moves."""
    method = str(cmd[0])
    if method.startswith("base"):
        return "base"
    if method.startswith("lift"):
        return "lift"
    if method.startswith("arm"):
        return f"arm_{cmd[1]}"
    if method == "gripper":
        return f"gripper_{cmd[1]}"
    raise ValueError(f"mover command {method!r}: not a motion command")


def mover_main(argv: Sequence[str] | None = None) -> int:
    """The client that is killed (``python -c 'from hil_sim.remote_procs import mover_main;
    mover_main()' SPEC``): acquires a lease, sends the commands in SPEC, prints one JSON line
    and waits (its lease renewed in the background) until it is killed."""
    from yor_client.client import RobotClient

    spec = json.loads((argv if argv is not None else sys.argv[1:])[0])
    kw: dict[str, Any] = {}
    if spec.get("server_key"):
        kw = {"server_key": spec["server_key"], "client_key": spec["client_key"]}
    with RobotClient(spec.get("host", "127.0.0.1"), ports=spec["ports"], timeout_s=2.0,
                     **kw) as c:
        from yor_client.errors import RefusedError

        acquire(c, spec["subsystems"], float(spec.get("lease_timeout_s", 0.5)))
        accepted: list[str] = []
        refused: list[str] = []
        for cmd in spec["commands"]:
            dev = command_device(cmd)
            end = time.monotonic() + 10.0
            while True:
                try:
                    getattr(c, cmd[0])(*cmd[1:])
                    accepted.append(dev)
                    break
                except RefusedError as e:
                    if time.monotonic() > end:
                        refused.append(f"{dev}: {e}")
                        break
                    # Dropped out meanwhile (a loaded machine): reset and enable it again.
                    with contextlib.suppress(RefusedError):
                        c.reset(source="cli")
                    with contextlib.suppress(RefusedError):
                        c.enable([dev], source="cli")
                    time.sleep(0.2)
        print(json.dumps({"event": "commanded", "accepted": accepted, "refused": refused}),
              flush=True)
        time.sleep(3600.0)
    return 0


