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
        self._previous: Any = None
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
                self._previous = self._latest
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

    def pair(self, max_age_s: float = 1.0) -> tuple[Any, Any]:
        """The two newest messages (previous, latest): rates between them (e.g. a jaw's)."""
        self.latest(max_age_s)  # fresh enough, or the error
        with self._lock:
            prev, latest = self._previous, self._latest
        return (latest if prev is None else prev), latest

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


def ee_distances(st: Any, targets: Any) -> str:
    """How far each arm's measured EE (a runtime state) is from its target (``targets``: side ->
    position, or (position, quaternion)), as a timed-out wait says it."""
    out = []
    for s, t in targets.items():
        p = t[0] if len(t) == 2 else t  # (position, quaternion), or a (3,) position
        if s not in st.arms:
            out.append(f"{s} arm not reported")
        else:
            d = float(np.linalg.norm(np.asarray(st.arms[s].ee_pos) - np.asarray(p)))
            out.append(f"{s} EE {1000.0 * d:.1f} mm from its target")
    return ", ".join(out)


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
    mover_main()' SPEC``). SPEC (JSON): ``ports``, ``subsystems`` (its lease, as the operator
    source ``cli``) and commands ``[method, *args]``: ``standing`` (sent at the start: the lift's
    far target), ``toggles`` (pairs: the first sent at the start, the other one at each ``go``:
    two arm targets, the jaws open and closed), ``on_go`` (a list of command lists, the n-th
    sent at the n-th ``go``, cyclically: the base's velocity, alternating its direction) and
    ``on_rest`` (sent at a ``rest`` line: the base at rest). So the caller decides when the short
    motions start and kills the process (or the runtime) while every device moves. After the
    start and after each line it prints one JSON line (``commanded`` / ``went`` / ``rested``: the
    devices whose commands were accepted, the refusals). A subsystem that latched a fault
    meanwhile (a loaded machine) is recovered as a whole: reset (the whole robot's), every
    subsystem of the lease enabled, everything standing sent again (a reset clears the
    supervisor's slots)."""
    from yor_client.client import RobotClient

    spec = json.loads((argv if argv is not None else sys.argv[1:])[0])
    kw: dict[str, Any] = {}
    if spec.get("server_key"):
        kw = {"server_key": spec["server_key"], "client_key": spec["client_key"]}
    with RobotClient(spec.get("host", "127.0.0.1"), ports=spec["ports"], timeout_s=2.0,
                     **kw) as c:
        lease_s = float(spec.get("lease_timeout_s", 0.5))
        acquire(c, spec["subsystems"], lease_s)
        mover = _Mover(c, spec, lease_s)
        print(json.dumps({"event": "commanded", **mover.send("start")}), flush=True)
        for line in sys.stdin:
            word = line.strip()
            if word in ("go", "rest"):
                print(json.dumps({"event": "went" if word == "go" else "rested",
                                  **mover.send(word)}), flush=True)
        time.sleep(3600.0)  # stdin closed: wait to be killed (the lease renewed meanwhile)
    return 0


class _Mover:
    """The commands of :func:`mover_main` and their recovery."""

    def __init__(self, c: Any, spec: dict[str, Any], lease_s: float) -> None:
        self.c = c
        self.lease_s = lease_s
        self.subsystems = list(spec["subsystems"])
        self.standing = [list(x) for x in spec.get("standing", [])]
        self.toggles = [[list(a), list(b)] for a, b in spec.get("toggles", [])]
        self.on_go = [[list(x) for x in cmds] for cmds in spec.get("on_go", [])]
        self.on_rest = [list(x) for x in spec.get("on_rest", [])]
        self.phase = [0] * len(self.toggles)
        self.gone = 0
        self.last: list[list[Any]] = []  # the newest go/rest commands (sent again on recovery)
        self.recoveries = 0

    def _standing(self) -> list[list[Any]]:
        return (self.standing + [pair[i] for pair, i in zip(self.toggles, self.phase,
                                                            strict=True)] + self.last)

    def _recover(self, lease_gone: bool) -> None:
        from yor_client.errors import ClientError

        self.recoveries += 1
        if lease_gone:  # ended while a recovery waited on a busy runtime: a new one (renewed by
            with contextlib.suppress(ClientError):  # the keeper, which renews the client's)
                self.c.acquire("cli", self.subsystems, timeout_s=self.lease_s, renew=False)
        with contextlib.suppress(ClientError):
            self.c.reset(source="cli")
        with contextlib.suppress(ClientError):
            self.c.enable(self.subsystems, source="cli")

    def send(self, what: str) -> dict[str, Any]:
        """``start``: the standing commands and the toggles' first halves; ``go``: the other
        half of every toggle and the next ``on_go``; ``rest``: ``on_rest``. After a refusal
        for a latched or not-enabled subsystem: recover and send everything standing again
        (for up to 10 s)."""
        from yor_client.errors import ClientError, RefusedError

        if what == "go":
            self.phase = [1 - i for i in self.phase]
            self.last = self.on_go[self.gone % len(self.on_go)] if self.on_go else []
            self.gone += 1
            cmds = [pair[i] for pair, i in zip(self.toggles, self.phase, strict=True)] + self.last
        elif what == "rest":
            self.last = self.on_rest
            cmds = list(self.on_rest)
        else:
            cmds = self._standing()
        end = time.monotonic() + 10.0
        while True:
            accepted: list[str] = []
            refused: list[str] = []
            recover = again = lease_gone = False
            for cmd in cmds:
                dev = command_device(cmd)
                try:
                    getattr(self.c, cmd[0])(*cmd[1:])
                    accepted.append(dev)
                except RefusedError as e:
                    text = str(e)
                    refused.append(f"{dev}: {text}")
                    if "not a live lease" in text:
                        lease_gone = recover = True
                    elif "not enabled" in text or "fault" in text or "e-stop" in text:
                        recover = True
                    elif "held its lock" in text or "older than the lease's freshest" in text:
                        again = True  # busy, or overtaken by a renewal: nothing done, again
                except ClientError as e:  # a timeout: sent again below
                    refused.append(f"{dev}: {type(e).__name__}: {e}")
                    again = True
            if not (recover or again) or time.monotonic() > end:
                return {"accepted": accepted, "refused": refused,
                        "recoveries": self.recoveries}
            if recover:
                self._recover(lease_gone)
                cmds = self._standing()
            time.sleep(0.05 if not recover else 0.2)
