"""The network interface over loopback: request round trips beside a bare ZeroMQ echo, and the
state stream's rate and loss.

    python bench/bench_api.py [--iterations N] [--seconds S] [--json]

- ``reference_req_rep_echo``: a bare pyzmq REQ/REP echo of the same bytes a request carries, on
  tcp://127.0.0.1, in the same run: the floor the interface is measured against;
- ``lease_renew``: ``RobotClient.renew()`` — encode, DEALER->ROUTER, decode, lease and replay
  checks, the reply back and decoded;
- ``lift_height``: ``RobotClient.lift_height()`` through ``SupervisorLink.submit`` into the real
  supervisor (the lift's checks, under the runtime's lock) — the full path of a command up to
  the supervisor's slot (the runtime's loop then sends it on its next step);
- ``state``: a raw SUB socket (every message kept) for S seconds: messages per second and the
  fraction of sequence numbers missing.

The robot is the API tests' live rig (tests/api/api_rig.py): the real lift firmware core and
plant in lock-step, under the real supervisor, stepped at 50 Hz paced to wall time, served by
the real ApiServer. Median and p99 per call (bench/timing.py). A benchmark: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zmq

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO / "tests" / "api"))

from api_rig import LiftRobot  # noqa: E402
from timing import measure  # noqa: E402
from yor_client import messages as m  # noqa: E402
from yor_client.client import RobotClient  # noqa: E402


def reference_echo(iterations: int, payload: list[bytes]) -> dict[str, float]:
    ctx = zmq.Context.instance()
    rep = ctx.socket(zmq.REP)
    port = rep.bind_to_random_port("tcp://127.0.0.1")
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            if rep.poll(50):
                rep.send_multipart(rep.recv_multipart())

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    req = ctx.socket(zmq.REQ)
    req.connect(f"tcp://127.0.0.1:{port}")

    def once(_i: int) -> None:
        req.send_multipart(payload)
        req.recv_multipart()

    out = measure(once, iterations, warmup=200, unit="us")
    stop.set()
    t.join()
    req.close(linger=0)
    rep.close(linger=0)
    return out


def state_stream(endpoint: str, seconds: float) -> dict[str, float]:
    sub = zmq.Context.instance().socket(zmq.SUB)
    sub.setsockopt(zmq.SUBSCRIBE, b"state")
    sub.connect(endpoint)
    time.sleep(0.3)  # the subscription reaches the publisher
    while sub.poll(0):  # what queued meanwhile is not part of the measured window
        sub.recv_multipart()
    seqs: list[int] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if sub.poll(100):
            seqs.append(m.decode_state(sub.recv_multipart()[1:]).seq)
    elapsed = time.monotonic() - t0
    sub.close(linger=0)
    expected = seqs[-1] - seqs[0] + 1 if seqs else 0
    return {"rate_hz": len(seqs) / elapsed, "received": len(seqs), "expected": expected,
            "loss": 1.0 - len(seqs) / expected if expected else 1.0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=3000)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    results: dict[str, Any] = {}
    with LiftRobot(lease_timeout_s=2.0).start(home=True) as robot:
        with RobotClient(**robot.client_kwargs()) as c:
            c.acquire("cli", ["lift"], timeout_s=2.0)
            c.enable(["lift"])
            sample = m.encode(m.LiftHeight(seq=1, stamp_s=0.0, lease=c.lease, height_m=0.7))
            results["reference_req_rep_echo"] = reference_echo(args.iterations, sample)
            results["lease_renew"] = measure(lambda _i: c.renew(), args.iterations,
                                             warmup=200, unit="us")
            results["lift_height"] = measure(lambda _i: c.lift_height(0.62), args.iterations,
                                             warmup=200, unit="us")
            results["state"] = state_stream(robot.server.endpoints["state"], args.seconds)
            results["state"]["configured_hz"] = robot.cfg.api.state_rate_hz
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for name, r in results.items():
            print(f"{name:<24} " + "  ".join(f"{k} {v:.3f}" if isinstance(v, float) else
                                            f"{k} {v}" for k, v in r.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
