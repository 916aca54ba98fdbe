"""Command to CAN frame: how long from a client's ``base_velocity`` to the first frame on the base's
bus carrying that setpoint, over loopback, beside references in the same run.

    python bench/bench_latency.py [--commands N] [--json] [--tick-only]

Chosen: ``yor sim`` in its own process (the eight emulated SPARKs answer the base's verification
and feed back, as on the robot), and in this process what ``yor supervise --sim`` runs -- the
:class:`~yor_host.runtime.robot.RobotRuntime` on the simulator's endpoints with every loop, and
its network interface (``api_for``: the ApiServer on free loopback ports; the base's start-up
verification skipped, it is not on the path measured) -- with a
:class:`yor_client.client.RobotClient` on 127.0.0.1. In one process the bus write can be seen the
instant it happens: the base bus's ``send`` is tapped (the time after the write returned, frame
id and bytes recorded); a second socketcand client would add the relay's own hop to every number.
The client's side shares this interpreter (its thread waits in ZeroMQ, GIL released).

Per command, from rest (every drive's setpoint 0): ``t_send`` (before the client encodes), the
supervisor's accept of the nonzero command (``Supervisor.submit`` returning; tapped), the start of
the base loop's step that carried it (the loop's step tapped), and ``t_frame``, the first drive
VELOCITY_SETPOINT frame with a nonzero setpoint. Reported (p50, p99, max in ms):

- ``api_to_frame``: t_send -> t_frame, the whole path: the ZeroMQ hop, decode, the lease checks,
  the supervisor, the wait for the base's next tick (100 Hz: up to 10 ms), its step, the driver's
  encode and the bus write;
- ``api_to_accept``: t_send -> the supervisor's accept (the request's way in);
- ``tick_wait``: accept -> the step that carried it (waiting for the tick);
- ``not_waiting``: api_to_frame less tick_wait (what is not the tick's period);
- ``process_to_frame`` / ``process_to_accept`` / ``process_round_trip``: the same from a
  ``RobotClient`` in a process of its own (this file with ``--child-client``: teleop and policies
  are other processes on the robot), its instant of sending read on CLOCK_MONOTONIC as the taps
  are; after the in-process client's lease is released;
- ``direct_to_frame``: ``RobotRuntime.submit`` -> frame (no network), the same way;
- ``reference_zmq_echo``: a DEALER -> ROUTER echo of a request's bytes on 127.0.0.1 (the floor of
  one ZeroMQ round trip); ``api_round_trip``: the client's request -> its reply.

A base command from the network is stepped on arrival (``api.runtime_link.STEP_ON_ARRIVAL``:
the supervisor's step for the base alone, in the server's thread, under the runtime's lock), so
``tick_wait`` is ~0 on the API path; ``direct_to_frame`` (``RobotRuntime.submit``, which waits for
the tick) is the reference in the same run. ``--tick-only`` turns stepping on arrival off (the
network's commands wait for the base's tick too). A benchmark: nothing asserted; the numbers
depend on the machine's load (reported).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import zmq

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

from yor_client import messages as m  # noqa: E402
from yor_client.client import RobotClient  # noqa: E402
from yor_client.errors import ClientError  # noqa: E402

from yor_host.commands import Source  # noqa: E402
from yor_host.config import load_config  # noqa: E402
from yor_host.config.loader import with_overrides  # noqa: E402
from yor_host.core.errors import YorError  # noqa: E402
from yor_host.hal import spark_frames as sf  # noqa: E402
from yor_host.kinematics.swerve import ChassisSpeeds  # noqa: E402
from yor_host.runtime.endpoints import SIM_ENDPOINTS_ENV, read_sim_endpoints  # noqa: E402
from yor_host.runtime.robot import RobotRuntime  # noqa: E402

SPEED_MPS = 0.02  # small: one tick's acceleration limit away from rest


def stats_ms(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    v = sorted(values)
    n = len(v)

    def pct(q: float) -> float:
        return round(v[min(n - 1, max(0, int(q / 100.0 * n + 0.999999) - 1))] * 1e3, 3)

    return {"n": n, "p50_ms": pct(50), "p99_ms": pct(99), "max_ms": round(v[-1] * 1e3, 3)}


class Taps:
    """What the base's bus wrote (time after the write, id, bytes), the supervisor's accepts of
    nonzero base commands, and the base loop's step starts."""

    def __init__(self, rt: RobotRuntime) -> None:
        self.frames: list[tuple[float, int, bytes]] = []
        self.accepts: list[float] = []
        self.ticks: list[float] = []
        self.cond = threading.Condition()
        bus = rt._buses["base"]
        send = bus.send

        def tapped_send(msg: Any, timeout: float | None = None) -> Any:
            r = send(msg, timeout)
            t = time.monotonic()
            with self.cond:
                self.frames.append((t, msg.arbitration_id, bytes(msg.data)))
                del self.frames[:-2000]
                self.cond.notify_all()
            return r

        bus.send = tapped_send  # type: ignore[method-assign]
        send_many = bus.send_many

        def tapped_send_many(msgs: list[Any], timeout: float | None = None) -> Any:
            reasons = send_many(msgs, timeout)
            t = time.monotonic()
            with self.cond:
                self.frames.extend((t, m.arbitration_id, bytes(m.data))
                                   for m, why in zip(msgs, reasons, strict=True) if not why)
                del self.frames[:-2000]
                self.cond.notify_all()
            return reasons

        bus.send_many = tapped_send_many  # type: ignore[method-assign]
        sup = rt.supervisor
        submit = sup.submit

        def tapped_submit(source: Any, subsystem: str, command: Any, *a: Any, **k: Any) -> Any:
            r = submit(source, subsystem, command, *a, **k)
            if subsystem == "base" and isinstance(command, ChassisSpeeds) and command.vx_mps:
                self.accepts.append(time.monotonic())
                del self.accepts[:-2000]
            return r

        sup.submit = tapped_submit  # type: ignore[method-assign]
        loop = next(lp for lp in rt.loops if lp.name == "base")
        step = loop._step

        def tapped_step(now: float) -> None:
            self.ticks.append(time.monotonic())
            del self.ticks[:-2000]
            step(now)

        loop._step = tapped_step
        self.drive_ids = {sf.arbitration_id("VELOCITY_SETPOINT", mc.drive_id): mc.drive_id
                          for mc in rt.swerve_cfg.modules}

    def drive_setpoints_after(self, t: float) -> list[tuple[float, float]]:
        """The drives' setpoints written after ``t``, oldest first (scanned from the newest)."""
        out = []
        with self.cond:
            frames = self.frames[-400:]
        for ft, arb, data in reversed(frames):
            if ft <= t:
                break
            if arb in self.drive_ids:
                out.append((ft, float(sf.decode("VELOCITY_SETPOINT", data)["SETPOINT"])))
        out.reverse()
        return out

    def wait(self, pred: Callable[[], Any], timeout_s: float) -> Any:
        end = time.monotonic() + timeout_s
        with self.cond:
            while True:
                r = pred()
                if r or time.monotonic() > end:
                    return r
                self.cond.wait(0.005)


def one_path(taps: Taps, send: Callable[[float], float | None], n: int, period_s: float,
             rng: random.Random, recover: Callable[[], None]) -> dict[str, list[Any]]:
    """``n`` samples; a command refused (the base faulted: on a loaded machine its feedback can
    go stale) is counted in ``faults``, the base reset and enabled again (``recover``)."""
    out: dict[str, list[Any]] = {"to_frame": [], "to_accept": [], "tick_wait": [],
                                 "not_waiting": [], "missed": [], "faults": []}
    for _ in range(n):
        try:
            if not sample(taps, send, period_s, rng, out):
                recover()  # the base stopped (a fault while it ran): reset and enable it
        except (YorError, ClientError) as e:
            out["faults"].append(str(e)[:160])
            try:
                recover()
            except (YorError, ClientError) as e2:
                out["faults"].append(f"recovery: {str(e2)[:160]}")
                time.sleep(0.5)
    return out


def sample(taps: Taps, send: Callable[[float], float | None], period_s: float,
           rng: random.Random,
           out: dict[str, list[Any]]) -> bool:
    """One command from rest to its first frame; False when a frame did not come (missed)."""
    send(0.0)
    t_zero = time.monotonic()
    # At rest: four zero drive setpoints written after the zero command.
    if not taps.wait(lambda t=t_zero: sum(1 for _t, v in taps.drive_setpoints_after(t)
                                          if v == 0.0) >= 8, 1.0):
        out["missed"].append(1.0)
        return False
    time.sleep(rng.uniform(0.0, period_s))  # not in step with the base's tick
    t0 = time.monotonic()
    sent_at = send(SPEED_MPS)  # a client in another process says when it sent
    if sent_at is not None:
        t0 = sent_at
    first = taps.wait(lambda t=t0: next((ft for ft, v in taps.drive_setpoints_after(t)
                                         if v != 0.0), None), 1.0)
    if first is None:
        out["missed"].append(1.0)
        return False
    accept = next((a for a in taps.accepts if a >= t0), None)
    tick = max((tk for tk in taps.ticks if tk <= first), default=first)
    out["to_frame"].append(first - t0)
    if accept is not None:
        out["to_accept"].append(accept - t0)
        wait = max(0.0, tick - accept)
        out["tick_wait"].append(wait)
        out["not_waiting"].append(first - t0 - wait)
    return True


def client_child(endpoints_json: str) -> int:
    """``--child-client``: the client in a process of its own (as teleop or a policy is on the
    robot). A line ``v`` on stdin: ``base_velocity(v, 0, 0)``, then the instant just before it
    (CLOCK_MONOTONIC, the same clock as the parent's taps) and the round trip on stdout; ``reset``
    resets and enables the base; end of input ends it."""
    eps = json.loads(endpoints_json)
    with RobotClient("127.0.0.1", endpoints=eps, timeout_s=2.0) as client:
        client.acquire("cli", ["base"], timeout_s=2.0)
        print("ready", flush=True)
        for line in sys.stdin:
            word = line.strip()
            try:
                if word == "reset":
                    client.reset()
                    client.enable(["base"])
                    print("ok", flush=True)
                    continue
                t0 = time.monotonic()
                client.base_velocity(float(word), 0.0, 0.0)
                print(f"{t0!r} {time.monotonic() - t0!r}", flush=True)
            except ClientError as e:
                print(f"error {str(e)[:160]}", flush=True)
    return 0


class ChildClient:
    """The parent's end of :func:`client_child`."""

    def __init__(self, endpoints: dict[str, str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--child-client",
             json.dumps(endpoints)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if self._line() != "ready":
            raise SystemExit("the client process did not start")
        self.round_trips: list[float] = []

    def _line(self) -> str:
        assert self.proc.stdout is not None
        return self.proc.stdout.readline().strip()

    def _ask(self, word: str) -> str:
        assert self.proc.stdin is not None
        self.proc.stdin.write(word + "\n")
        self.proc.stdin.flush()
        reply = self._line()
        if reply.startswith("error"):
            raise ClientError(reply[6:])
        return reply

    def send(self, v: float) -> float:
        t0, rt = (float(x) for x in self._ask(repr(v)).split())
        self.round_trips.append(rt)
        return t0

    def recover(self) -> None:
        time.sleep(0.2)
        self._ask("reset")

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(10)


def zmq_echo(iterations: int, payload: list[bytes]) -> list[float]:
    ctx = zmq.Context.instance()
    router = ctx.socket(zmq.ROUTER)
    port = router.bind_to_random_port("tcp://127.0.0.1")
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            if router.poll(50):
                router.send_multipart(router.recv_multipart())

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    dealer = ctx.socket(zmq.DEALER)
    dealer.connect(f"tcp://127.0.0.1:{port}")
    times = []
    for i in range(iterations + 100):
        t0 = time.monotonic()
        dealer.send_multipart(payload)
        dealer.recv_multipart()
        if i >= 100:
            times.append(time.monotonic() - t0)
    stop.set()
    t.join()
    dealer.close(linger=0)
    router.close(linger=0)
    return times


@contextlib.contextmanager
def yor_sim(*args: str, prefix: str = "yor-bench-") -> Iterator[None]:
    """``yor sim`` in its own process (private endpoints file in ``$YOR_SIM_ENDPOINTS``), until
    its endpoints are written; stopped (SIGTERM, then SIGKILL) on the way out, its directory
    removed."""
    with tempfile.TemporaryDirectory(prefix=prefix) as d:
        with _yor_sim(Path(d), args):
            yield


@contextlib.contextmanager
def _yor_sim(tmp: Path, args: tuple[str, ...]) -> Iterator[None]:
    os.environ[SIM_ENDPOINTS_ENV] = str(tmp / "sim.json")
    sim = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", *args],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 60
        while not (tmp / "sim.json").exists():
            if time.monotonic() > end or sim.poll() is not None:
                raise SystemExit("yor sim did not start")
            time.sleep(0.1)
        yield
    finally:
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(15)
        except subprocess.TimeoutExpired:
            sim.kill()


def run(n: int, tick_only: bool, seed: int) -> dict[str, Any]:
    from yor_host.api.runtime_link import api_for

    rng = random.Random(seed)
    out: dict[str, Any] = {}
    with yor_sim(prefix="yor-bench-lat-"):
        cfg = with_overrides(load_config(), {"api.request_port": 0, "api.state_port": 0,
                                             "api.estop_port": 0})
        # verify_base=False: the base's start-up verification (parameter reads with timeouts)
        # is not on the measured path, and on a loaded machine it can fail for minutes.
        rt = RobotRuntime(cfg, endpoints=read_sim_endpoints(), verify_base=False)
        taps = Taps(rt)  # accepts are timed when the supervisor's submit returns
        server = api_for(rt, cfg)
        if tick_only:
            server.link.step_on_arrival = frozenset()
        server.start()
        rt.start()
        try:
            rt.buses_waiting(10.0)
            end = time.monotonic() + 40
            while not rt.state()["base"]["verified"]:
                if time.monotonic() > end:
                    raise SystemExit("the base was not verified: " +
                                     rt.state()["base"]["verification_problem"])
                time.sleep(0.2)
            end = time.monotonic() + 20
            while True:  # a fault latched while the simulator started (stale statuses)
                time.sleep(0.5)
                try:
                    rt.reset()
                    rt.enable("base")
                    break
                except YorError as e:
                    if time.monotonic() > end:
                        raise SystemExit(f"the base could not be enabled: {e}") from e
            period = cfg.base.control_period_s
            out["base_period_ms"] = period * 1e3
            def recover_direct() -> None:
                time.sleep(0.2)
                rt.reset()
                rt.enable("base")

            direct = one_path(taps, lambda v: rt.submit(Source.TELEOP, "base",
                                                        ChassisSpeeds(v, 0.0, 0.0)),
                              n, period, rng, recover_direct)
            eps = server.endpoints
            with RobotClient("127.0.0.1", endpoints=dict(eps), timeout_s=2.0) as client:
                client.acquire("cli", ["base"], timeout_s=2.0)
                rts: list[float] = []

                def via_api(v: float) -> None:
                    t0 = time.monotonic()
                    client.base_velocity(v, 0.0, 0.0)
                    rts.append(time.monotonic() - t0)

                def recover_api() -> None:
                    time.sleep(0.2)
                    client.reset()
                    client.enable(["base"])

                api = one_path(taps, via_api, n, period, rng, recover_api)
                sample = m.encode(m.BaseVelocity(seq=1, stamp_s=0.0, lease=client.lease,
                                                 vx_mps=SPEED_MPS, vy_mps=0.0, omega_radps=0.0))
                echo = zmq_echo(max(n, 1000), sample)
                try:
                    client.base_velocity(0.0, 0.0, 0.0)
                except ClientError:
                    pass  # the base faulted meanwhile: it is in its stop anyway
            # The same from a client process of its own (its lease once the one above is gone).
            child = ChildClient(dict(eps))
            try:
                other = one_path(taps, child.send, n, period, rng, child.recover)
                child.send(0.0)
            finally:
                child.close()
            out.update({
                "api_to_frame": stats_ms(api["to_frame"]),
                "api_to_accept": stats_ms(api["to_accept"]),
                "tick_wait": stats_ms(api["tick_wait"]),
                "not_waiting": stats_ms(api["not_waiting"]),
                "api_round_trip": stats_ms(rts),
                "process_to_frame": stats_ms(other["to_frame"]),
                "process_to_accept": stats_ms(other["to_accept"]),
                "process_round_trip": stats_ms(child.round_trips),
                "direct_to_frame": stats_ms(direct["to_frame"]),
                "direct_not_waiting": stats_ms(direct["not_waiting"]),
                "reference_zmq_echo": stats_ms(echo),
                "missed": {"api": len(api["missed"]), "direct": len(direct["missed"]),
                           "process": len(other["missed"])},
                "faults": {"api": len(api["faults"]), "direct": len(direct["faults"]),
                           "process": len(other["faults"]),
                           "first": (api["faults"] + direct["faults"] + other["faults"])[:3]},
                "step_on_arrival": sorted(server.link.step_on_arrival),
                "loadavg_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
            })
        finally:
            server.stop()
            rt.stop()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--commands", type=int, default=1000, help="per path (direct, API)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--tick-only", action="store_true",
                    help="network commands wait for the base's tick (no stepping on arrival)")
    ap.add_argument("--child-client", metavar="ENDPOINTS", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_client:
        return client_child(args.child_client)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the simulator is stopped too
    out = run(args.commands, args.tick_only, args.seed)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"base loop period {out['base_period_ms']:.1f} ms; load {out['loadavg_1min']} on "
          f"{out['cpus']} cpus; stepped on arrival: {out['step_on_arrival']}")
    for k, v in out.items():
        if isinstance(v, dict) and "n" in v:
            print(f"{k:<20} " + "  ".join(f"{a} {b}" for a, b in v.items()))
    print(f"missed: {out['missed']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
