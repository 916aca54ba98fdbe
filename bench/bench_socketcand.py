"""CPU per frame and frames per second through the simulator's socketcand server, for the host's
socketcand client (``yor_host.hal.socketcand_bus.SocketcandBus``) beside python-can's own.

    python bench/bench_socketcand.py [--frames N] [--rtt N] [--drain-s S] [--rate FPS]
                                     [--client yor|python-can|both] [--json]

The server (``hil_sim.socketcand.SocketcandServer``) and a device on its backing virtual bus run
in a child process (``--serve``), as ``yor sim`` does; this process runs only the client under
test, so its CPU is the client's. Both clients, one after the other, use the same server in the
same run. The device obeys command frames on the bus (IDs 0x1F0000xx) so that everything goes
over the one socketcand connection:

- client → bus: the client sends N 8-byte extended frames as fast as it can (``send(msg,
  timeout=1.0)``); ``tx_cpu_us_per_frame`` is this thread's CPU time (``time.thread_time``) per
  frame, ``client_to_bus_fps`` the rate until the device has counted them all.
- bus → client: the device sends N frames at once; ``rx_cpu_us_per_frame``: this thread's CPU
  per frame received (``recv(timeout=1.0)``: its ``select``/``recv`` syscalls and parsing).
- drain: the runtime's pattern. The device sends ``--rate`` frames/s (default 5300, what
  ``yor supervise --sim`` receives) for ``--drain-s`` seconds while the client drains every
  5 ms with ``recv(timeout=0.0)`` until nothing is left (as ``hal.canbus.drain``);
  ``drain_core_s_per_s``: the CPU of that thread per second, ``drain_cpu_us_per_frame``.
- round trip: the client sends one frame, the device answers, the client waits for it.

A benchmark, nothing asserted. The load average is printed with the results: on a shared machine
compare the two clients of one run, not runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import threading
import time
import uuid
from typing import Any

import can

CMD_BURST = 0x1F000001  # data: u32 N -> the device sends N frames at once
CMD_PACE = 0x1F000002  # data: u32 frames/s, u32 ms -> paced frames for that long
CMD_COUNT = 0x1F000003  # -> reply REPLY_COUNT with u32 frames counted (TEST_ID), then reset
REPLY_COUNT = 0x1F0000FF
TEST_ID = 0x0205B801
ECHO_ID = 0x0205B8EE
PAYLOAD = bytes(range(8))


# -- the child: server + device ---------------------------------------------------------------
def serve() -> None:
    from hil_sim.socketcand import SocketcandServer

    name = f"bench-{uuid.uuid4().hex}"
    backing = can.Bus(interface="virtual", channel=name)
    device = can.Bus(interface="virtual", channel=name)
    counted = 0
    frame = can.Message(arbitration_id=TEST_ID, is_extended_id=True, data=PAYLOAD)

    def pace(rate: int, ms: int) -> None:
        period = 0.005
        owed = 0.0
        start = next_t = time.monotonic()
        while time.monotonic() - start < ms / 1e3:
            owed += rate * period
            while owed >= 1.0:
                device.send(frame)
                owed -= 1.0
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    with SocketcandServer(buses={"swerve": backing}, client_queue_frames=200_000,
                          rawmode_grace_s=0.0) as server:
        print(server.port, flush=True)
        while True:
            m = device.recv(timeout=0.5)
            if m is None:
                if sys.stdin.closed:
                    break
                continue
            ident = m.arbitration_id
            if ident == TEST_ID:
                counted += 1
            elif ident == ECHO_ID:
                device.send(m)
            elif ident == CMD_BURST:
                for _ in range(int.from_bytes(m.data[:4], "little")):
                    device.send(frame)
            elif ident == CMD_PACE:
                threading.Thread(target=pace, args=(int.from_bytes(m.data[:4], "little"),
                                                    int.from_bytes(m.data[4:8], "little")),
                                 daemon=True).start()
            elif ident == CMD_COUNT:
                device.send(can.Message(arbitration_id=REPLY_COUNT, is_extended_id=True,
                                        data=counted.to_bytes(4, "little")))
                counted = 0
            elif ident == 0x1F0000EE:  # stop
                break


# -- the parent: one client at a time ---------------------------------------------------------
def open_client(kind: str, port: int) -> can.BusABC:
    if kind == "yor":
        from yor_host.hal.socketcand_bus import SocketcandBus

        return SocketcandBus("swerve", "127.0.0.1", port)
    return can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="swerve")


def command(bus: can.BusABC, ident: int, data: bytes = b"") -> None:
    bus.send(can.Message(arbitration_id=ident, is_extended_id=True, data=data), timeout=1.0)


def wait_for(bus: can.BusABC, ident: int, timeout: float = 10.0) -> can.Message | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = bus.recv(timeout=0.2)
        if m is not None and m.arbitration_id == ident:
            return m
    return None


def run_client(kind: str, port: int, n: int, n_rtt: int, drain_s: float,
               rate: float) -> dict[str, float]:
    result: dict[str, float] = {}
    client = open_client(kind, port)
    try:
        frame = can.Message(arbitration_id=TEST_ID, is_extended_id=True, data=PAYLOAD)
        command(client, CMD_COUNT)
        wait_for(client, REPLY_COUNT)

        # client -> bus
        t0 = time.perf_counter()
        c0 = time.thread_time()
        for _ in range(n):
            client.send(frame, timeout=1.0)
        result["tx_cpu_us_per_frame"] = 1e6 * (time.thread_time() - c0) / n
        counted = 0
        deadline = time.monotonic() + 30.0
        while counted < n and time.monotonic() < deadline:
            command(client, CMD_COUNT)
            reply = wait_for(client, REPLY_COUNT)
            counted += int.from_bytes(reply.data, "little") if reply is not None else 0
        result["client_to_bus_fps"] = counted / (time.perf_counter() - t0)
        result["client_to_bus_received"] = counted

        # bus -> client
        command(client, CMD_BURST, n.to_bytes(4, "little"))
        got = 0
        t0 = time.perf_counter()
        c0 = time.thread_time()
        while got < n:
            m = client.recv(timeout=5.0)
            if m is None:
                break
            got += m.arbitration_id == TEST_ID
        result["rx_cpu_us_per_frame"] = 1e6 * (time.thread_time() - c0) / max(got, 1)
        result["bus_to_client_fps"] = got / (time.perf_counter() - t0)
        result["bus_to_client_received"] = got

        # drain, paced as the runtime's feedback
        command(client, CMD_PACE, int(rate).to_bytes(4, "little")
                + int(drain_s * 1e3).to_bytes(4, "little"))
        got = 0
        w0 = next_t = time.monotonic()
        c0 = time.thread_time()
        while time.monotonic() - w0 < drain_s:
            while client.recv(timeout=0.0) is not None:
                got += 1
            next_t += 0.005
            time.sleep(max(0.0, next_t - time.monotonic()))
        cpu = time.thread_time() - c0
        wall = time.monotonic() - w0
        while client.recv(timeout=0.2) is not None:
            pass
        result["drain_fps"] = got / wall
        result["drain_core_s_per_s"] = cpu / wall
        result["drain_cpu_us_per_frame"] = 1e6 * cpu / max(got, 1)

        # round trip
        echo = can.Message(arbitration_id=ECHO_ID, is_extended_id=True, data=PAYLOAD)
        rtts = []
        for _ in range(n_rtt):
            t0 = time.perf_counter()
            client.send(echo, timeout=1.0)
            if wait_for(client, ECHO_ID, 2.0) is None:
                break
            rtts.append(time.perf_counter() - t0)
        rtts.sort()
        if rtts:
            result["rtt_median_ms"] = 1e3 * rtts[len(rtts) // 2]
            result["rtt_p99_ms"] = 1e3 * rtts[int(len(rtts) * 0.99)]
    finally:
        client.shutdown()
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20_000)
    ap.add_argument("--rtt", type=int, default=500, help="round trips to time")
    ap.add_argument("--drain-s", type=float, default=3.0, help="seconds of the paced drain")
    ap.add_argument("--rate", type=float, default=5300.0, help="frames/s in the paced drain")
    ap.add_argument("--client", choices=("yor", "python-can", "both"), default="both")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve:
        serve()
        return
    # python-can's client warns each time a TCP read ends mid-frame, which at full rate is often.
    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
    kinds = ["yor", "python-can"] if args.client == "both" else [args.client]

    child = subprocess.Popen([sys.executable, __file__, "--serve"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    result: dict[str, Any] = {"frames": args.frames, "loadavg_1min": os.getloadavg()[0]}
    try:
        assert child.stdout is not None
        port = int(child.stdout.readline())
        for kind in kinds:
            result[kind] = run_client(kind, port, args.frames, args.rtt, args.drain_s,
                                      args.rate)
    finally:
        child.terminate()
        child.wait(timeout=10)
    result["loadavg_1min_end"] = os.getloadavg()[0]

    if args.json:
        print(json.dumps(result))
        return
    print(f"{'':26s}" + "".join(f"{k:>14s}" for k in kinds))
    for k in result[kinds[0]]:
        cells = "".join(f"{result[kind].get(k, float('nan')):>14,.3f}" for kind in kinds)
        print(f"{k:26s}{cells}")
    print(f"frames {args.frames}, load average {result['loadavg_1min']:.2f} -> "
          f"{result['loadavg_1min_end']:.2f}")


if __name__ == "__main__":
    main()
