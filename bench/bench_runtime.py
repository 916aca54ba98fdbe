"""CPU time and memory of ``yor supervise`` with every loop at its rate, against ``yor sim``.

    python bench/bench_runtime.py [--seconds S] [--json] [--plain] [--mapping M]

Starts ``yor sim`` (its own process: the emulated Pico, eight SPARKs, both PiPERs in MuJoCo, the
grippers' U2D2) and ``yor supervise --sim`` (its own process, every subsystem, the network
interface on free loopback ports, its own lock file), then measures the supervise process from
outside over two windows of ``--seconds`` each:

- ``idle``: every subsystem DISABLED (the loops run, the supervisor holds every device in its
  stop and watches its feedback, the state published at 100 Hz) -- ``yor supervise`` with no
  client;
- ``active``: a client (this process, over the network interface) holds a lease on every
  subsystem, has reset and enabled them, and commands the base (0.05 m/s back and forth at
  50 Hz) and the lift (homing); the arms and grippers hold.

CPU from ``/proc/<pid>/stat`` (utime + stime) over the window, per thread from
``/proc/<pid>/task/<tid>/stat`` with the thread's name (``comm``); the resident memory
``VmRSS`` and its peak ``VmHWM``. ``control`` is what the issue's 0.15 core-s/s goal is about:
with ``[nav] mapping_process = true`` (the shipped configuration, ``--mapping process``) the
whole supervise process, and ``mapping`` the mapping worker's process (its pid found among the
supervise process's children, ``mapper_pid``); with ``--mapping threads`` (the configuration
copy set to false: mapping and the cost map as threads of supervise, as before the worker) the
process less its ``mapping`` and ``costmap`` threads, ``mapping`` their share. ``--mapping both``
runs the two one after the other, each with its own simulator, and reports both.

``loops`` (named child only): each loop's statistics over the window, from the runtime's own
:class:`FixedRateLoop` records (the child dumps them on request, outside the CPU window):
``period_p50_s`` / ``period_p99_s`` / ``period_max_s`` of the periods the window saw, its
``overruns`` and ``missed_deadlines``. A loaded machine makes the loops miss deadlines (fewer
steps, so less CPU, not a cheaper runtime): ``loop_cpu_us_per_step`` is each loop thread's CPU
per step and ``control_at_rate_core_s_per_s`` the control figure with every loop thread at its
target rate (its CPU per step times its rate; the other threads as measured).

Python 3.11 does not give its threads OS names, so the supervise process is started through
this file (``--child``), which names every thread after its Python name
(``prctl(PR_SET_NAME)``, 15 characters) and then runs ``yor_host.cli.main(["supervise",
"--sim", ...])`` -- the same code as the ``yor`` entry point; ``--plain`` runs the entry point
itself (threads reported by id only). ``--prelude FILE`` runs a Python file in the child before
it starts: a proposed change (a monkeypatch) measured before it is made, reported as such.

References, measured the same way in the same run: ``reference_idle_python`` (a Python process
asleep), ``reference_loop_200hz`` (a process running one :class:`FixedRateLoop` at 200 Hz with
an empty step: the floor of one loop thread). A benchmark, not a test: nothing asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
TICK = os.sysconf("SC_CLK_TCK")
PRELUDE_ENV = "YOR_BENCH_PRELUDE"
LOOPS_ENV = "YOR_BENCH_LOOPS"  # the child's loop-statistics file (requested by a .req file)
LOOPS_THREAD = "bench-loops"


# -- the child: yor supervise with named threads ----------------------------------------------
def name_os_threads() -> None:
    """Give every Python thread started from now on its name at the OS level (``comm``)."""
    import ctypes
    import threading

    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_name = 15

    def set_name(name: str) -> None:
        libc.prctl(pr_set_name, name.encode("utf-8", "replace")[:15], 0, 0, 0)

    inner = threading.Thread._bootstrap_inner  # type: ignore[attr-defined]

    def named(self: threading.Thread) -> None:
        set_name(self.name)
        inner(self)

    threading.Thread._bootstrap_inner = named  # type: ignore[attr-defined]


def serve_loop_stats(path: Path) -> None:
    """In the child: once the runtime starts, dump its loops' records to ``path`` whenever
    ``path.req`` appears (its text is echoed as ``tag``)."""
    import threading

    from yor_host.runtime import robot

    start = robot.RobotRuntime.start

    def serve(rt: Any) -> None:
        req = path.with_suffix(".req")
        while True:
            time.sleep(0.02)
            if not req.exists():
                continue
            tag = req.read_text()
            req.unlink()
            loops = {}
            for loop in rt.loops:
                st = loop.stats()
                loops[loop.name] = {"iterations": st.iterations, "overruns": st.overruns,
                                    "missed_deadlines": st.missed_deadlines,
                                    "target_period_s": st.target_period_s,
                                    "periods": list(loop._periods),  # this window's, by count
                                    "steps": list(loop._steps)}
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps({"tag": tag, "loops": loops}))
            tmp.replace(path)

    def started(self: Any, *args: Any, **kwargs: Any) -> None:
        start(self, *args, **kwargs)
        threading.Thread(target=serve, args=(self,), daemon=True, name=LOOPS_THREAD).start()

    robot.RobotRuntime.start = started


def child(argv: Sequence[str]) -> int:
    name_os_threads()
    loops = os.environ.get(LOOPS_ENV)
    if loops:
        serve_loop_stats(Path(loops))
    prelude = os.environ.get(PRELUDE_ENV)
    if prelude:  # --prelude: a proposed change, measured before it is made
        exec(compile(Path(prelude).read_text(), prelude, "exec"), {"__name__": "__prelude__"})
    from yor_host.cli import main

    return main(list(argv))


# -- /proc ---------------------------------------------------------------------------------------
def cpu_s(pid: int, tid: int | None = None) -> float:
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    try:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime


def threads(pid: int) -> dict[int, str]:
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out[int(task.name)] = (task / "comm").read_text().strip()
        except OSError:
            pass
    return out


def memory_mb(pid: int) -> dict[str, float]:
    vals: dict[str, float] = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(("VmRSS:", "VmHWM:")):
            k, v = line.split(":")
            vals[k] = round(int(v.split()[0]) / 1024.0, 1)
    return {"rss_mb": vals.get("VmRSS", float("nan")), "rss_peak_mb": vals.get("VmHWM",
                                                                                 float("nan"))}


def mapper_pid(sup: int) -> int | None:
    """The mapping worker among the supervise process's children."""
    for tid in threads(sup):
        try:
            kids = Path(f"/proc/{sup}/task/{tid}/children").read_text().split()
        except OSError:
            continue
        for kid in kids:
            try:
                cmd = Path(f"/proc/{kid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"yor_host.runtime.mapper" in cmd:
                return int(kid)
    return None


def loop_snapshot(path: Path | None, tag: str) -> dict[str, Any] | None:
    if path is None:
        return None
    req = path.with_suffix(".req")
    req.write_text(tag)
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        try:
            data: dict[str, Any] = json.loads(path.read_text())
            if data["tag"] == tag:
                loops: dict[str, Any] = data["loops"]
                return loops
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.02)
    return None


def window_loops(a: dict[str, Any] | None, b: dict[str, Any] | None) -> dict[str, Any] | None:
    """Each loop's periods and overruns between two snapshots."""
    if a is None or b is None:
        return None
    out: dict[str, Any] = {}
    for name, end in b.items():
        begin = a.get(name, {"iterations": 0, "overruns": 0, "missed_deadlines": 0})
        n = end["iterations"] - begin["iterations"]
        periods = sorted(end["periods"][-n:]) if n > 0 else []
        steps = sorted(end["steps"][-n:]) if n > 0 else []

        def pct(q: float, p: list[float] = periods) -> float | None:
            return round(p[min(len(p) - 1, int(q / 100.0 * len(p)))], 5) if p else None

        out[name] = {"target_period_s": end["target_period_s"], "iterations": n,
                     "overruns": end["overruns"] - begin["overruns"],
                     "missed_deadlines": end["missed_deadlines"] - begin["missed_deadlines"],
                     "period_p50_s": pct(50), "period_p99_s": pct(99),
                     "period_max_s": round(periods[-1], 5) if periods else None,
                     "step_p50_s": pct(50, steps), "step_p99_s": pct(99, steps)}
    return out


def measure(pids: dict[str, int], seconds: float, work: Any = None,
            loops_file: Path | None = None) -> dict[str, Any]:
    """Core-seconds per second of each process (and of each thread of ``pids['supervise']``)
    over one window; ``work()`` is called every 20 ms meanwhile (the client's commands)."""
    sup = pids["supervise"]
    pids = dict(pids)
    worker = mapper_pid(sup)
    if worker is not None:
        pids["mapper"] = worker
    snap0 = loop_snapshot(loops_file, f"{time.monotonic()}-begin")
    names0 = threads(sup)
    t0 = {tid: cpu_s(sup, tid) for tid in names0}
    p0 = {k: cpu_s(p) for k, p in pids.items()}
    w0 = time.monotonic()
    end = w0 + seconds
    k = 0
    while time.monotonic() < end:
        if work is not None:
            work(k)
        k += 1
        time.sleep(0.02)
    wall = time.monotonic() - w0
    names = {**names0, **threads(sup)}
    per_thread: dict[str, float] = {}
    for tid, name in names.items():
        used = (cpu_s(sup, tid) - t0.get(tid, 0.0)) / wall
        label = name if name not in per_thread else f"{name} ({tid})"
        per_thread[label] = round(used, 4)
    procs = {k: round((cpu_s(p) - p0[k]) / wall, 4) for k, p in pids.items()}
    bench = sum(v for n, v in per_thread.items() if n.split(" (")[0] == LOOPS_THREAD)
    loops = window_loops(snap0, loop_snapshot(loops_file, f"{time.monotonic()}-end"))
    if worker is not None:  # the mapping worker: control is the whole supervise process
        mapping: float | None = procs["mapper"]
        control = procs["supervise"] - bench
    else:
        mapping_threads = ("mapping", "costmap")
        threaded = [v for n, v in per_thread.items() if n.split(" (")[0] in mapping_threads]
        mapping = sum(threaded) if threaded else None
        control = procs["supervise"] - bench - sum(threaded)
    # A loaded machine makes the loops miss deadlines (fewer steps, less CPU): each loop
    # thread's CPU per step, and what it would use at its target rate.
    per_step: dict[str, float] = {}
    at_rate: dict[str, float] = {}
    for name, st in (loops or {}).items():
        spent = per_thread.get(name)
        if spent is not None and st["iterations"] > 0:
            per_step[name] = round(1e6 * spent * wall / st["iterations"], 1)
            at_rate[name] = round(spent * wall / st["iterations"] / st["target_period_s"], 4)
    control_at_rate = (control + sum(at_rate.values())
                       - sum(per_thread[n] for n in at_rate)) if at_rate else None
    return {"seconds": round(wall, 2), "process_core_s_per_s": procs["supervise"],
            "control_core_s_per_s": round(control, 4),
            "control_at_rate_core_s_per_s": (None if control_at_rate is None
                                             else round(control_at_rate, 4)),
            "loop_cpu_us_per_step": per_step, "loop_at_rate_core_s_per_s": at_rate,
            "mapping_core_s_per_s": None if mapping is None else round(mapping, 4),
            "mapping_in": "process" if worker is not None else "threads",
            "mapper_pid": worker, "mapper_pid_after": mapper_pid(sup),
            "per_thread_core_s_per_s": dict(sorted(per_thread.items(),
                                                   key=lambda kv: -kv[1])),
            "references_core_s_per_s": {k: v for k, v in procs.items()
                                        if k not in ("supervise", "mapper")},
            "loops": loops, "loadavg_1min": round(os.getloadavg()[0], 2),
            **memory_mb(sup)}


# -- the run -------------------------------------------------------------------------------------
def free_ports(n: int) -> list[int]:
    """Ports outside the kernel's ephemeral range (``yor sim``, started next, binds port 0)."""
    from hil_sim.remote_checks import free_ports as outside_ephemeral

    return outside_ephemeral(n)


def config_with_ports(tmp: Path, ports: list[int], mapping: str = "process") -> Path:
    from yor_host.config.loader import default_config_path

    text = Path(default_config_path()).read_text()
    flag = "true" if mapping == "process" else "false"
    text, n = re.subn(r"(?m)^mapping_process = \w+$", f"mapping_process = {flag}", text)
    if n != 1:
        raise SystemExit(f"cannot set [nav] mapping_process in {default_config_path()}")
    for key, port in zip(("request_port", "state_port", "estop_port"), ports, strict=True):
        text, n = re.subn(rf"(?m)^{key} = \d+$", f"{key} = {port}", text)
        if n != 1:
            raise SystemExit(f"cannot set [api] {key} in {default_config_path()}")
    path = tmp / "robot.toml"
    path.write_text(text)
    return path


REF_LOOP = ("from yor_host.runtime.loop import FixedRateLoop\n"
            "import time\n"
            "FixedRateLoop('ref', 0.005, lambda t: None).start()\n"
            "time.sleep(1e6)\n")


def nav_of(client: Any) -> dict[str, Any] | None:
    """The state's navigation member (clouds received, the mapping worker's state)."""
    import msgspec

    try:
        nav: dict[str, Any] | None = msgspec.to_builtins(client.state(timeout_s=2.0).nav)
    except Exception as e:  # report, do not fail the run
        return {"error": str(e)[:200]}
    return nav


def wait_for_file(path: Path, proc: subprocess.Popen[bytes], timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > end or proc.poll() is not None:
            raise SystemExit(f"{what} did not start")
        time.sleep(0.1)


def run(seconds: float, plain: bool, warmup_s: float, prelude: str | None = None,
        mapping: str = "process") -> dict[str, Any]:
    from yor_client.client import RobotClient

    from yor_host.runtime.endpoints import SIM_ENDPOINTS_ENV

    tmp = Path(tempfile.mkdtemp(prefix="yor-bench-rt-"))
    env = dict(os.environ, **{SIM_ENDPOINTS_ENV: str(tmp / "sim.json")})
    env.pop(PRELUDE_ENV, None)
    ports = free_ports(3)
    cfg = config_with_ports(tmp, ports, mapping)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    out: dict[str, Any] = {"api_ports": ports, "mapping": mapping}
    loops_file = None if plain else tmp / "loops.json"
    try:
        # --config: its SLAM and depth go to this supervise's API ports (the mapping's input).
        procs["sim"] = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--config",
                                         str(cfg)], env=env,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for_file(tmp / "sim.json", procs["sim"], 60, "yor sim")
        args = ["supervise", "--sim", "--config", str(cfg), "--lock", str(tmp / "supervise.lock"),
                "--status-every", "3600"]
        cmd = ([sys.executable, "-m", "yor_host.cli", *args] if plain else
               [sys.executable, str(Path(__file__).resolve()), "--child", *args])
        log = (tmp / "supervise.log").open("wb")
        sup_env = dict(env, **({PRELUDE_ENV: str(Path(prelude).resolve())} if prelude else {}))
        if loops_file is not None:
            sup_env[LOOPS_ENV] = str(loops_file)
        procs["supervise"] = subprocess.Popen(cmd, env=sup_env, stdout=log, stderr=log)
        procs["reference_idle_python"] = subprocess.Popen(
            [sys.executable, "-c", "import time; time.sleep(1e6)"])
        procs["reference_loop_200hz"] = subprocess.Popen([sys.executable, "-c", REF_LOOP])
        client = RobotClient("127.0.0.1", ports=dict(zip(("request", "state", "estop"), ports,
                                                         strict=True)), timeout_s=2.0)
        client.connect()
        try:
            client.state(timeout_s=90.0)  # a loaded machine: the devices take a while
            time.sleep(warmup_s)  # devices found, the base verified, the grippers connected
            pids = {k: p.pid for k, p in procs.items() if k != "sim"}
            out["idle"] = measure(pids, seconds, loops_file=loops_file)
            out["idle"]["nav"] = nav_of(client)
            subs = sorted(client.state(timeout_s=2.0).subsystems)
            out["subsystems"] = subs
            errors: dict[str, str] = {}
            try:
                client.acquire("cli", [s for s in subs if s != "nav"], timeout_s=2.0)
            except Exception as e:  # report, and measure what runs
                errors["lease"] = str(e)[:200]
            end = time.monotonic() + 20.0
            while time.monotonic() < end:  # faults latched while the simulator started
                errors = {k: v for k, v in errors.items() if k == "lease"}
                try:
                    client.reset()
                except Exception as e:
                    errors["reset"] = str(e)[:200]
                for s in subs:
                    if s != "nav" and client.state(timeout_s=2.0).subsystems[s].state != "enabled":
                        try:
                            client.enable([s])
                        except Exception as e:
                            errors[s] = str(e)[:200]
                if set(errors) <= {"lease"}:
                    break
                time.sleep(1.0)
            out["enable_errors"] = errors
            st = client.state(timeout_s=2.0)
            out["states_active"] = {n: s.state for n, s in st.subsystems.items()}

            def work(k: int) -> None:
                try:
                    v = 0.05 if (k // 100) % 2 == 0 else -0.05
                    if "base" in subs:
                        client.base_velocity(v, 0.0, 0.0)
                    if "lift" in subs and k % 25 == 0:
                        client.lift_home()
                except Exception as e:
                    out.setdefault("command_errors", []).append(str(e)[:120])
                    del out["command_errors"][:-5]

            out["active"] = measure(pids, seconds, work, loops_file)
            out["active"]["nav"] = nav_of(client)
        finally:
            client.close()
        out["machine"] = {"cpus": os.cpu_count(), "python": sys.version.split()[0],
                          "loadavg_1min": os.getloadavg()[0]}
        out["thread_names"] = "plain (by id)" if plain else "named (prctl, --child)"
        out["prelude"] = prelude
    finally:
        for name in ("supervise", "reference_idle_python", "reference_loop_200hz", "sim"):
            p = procs.get(name)
            if p is None:
                continue
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
    return out


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        return child(argv[1:])
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=8.0, help="seconds before the idle window")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plain", action="store_true",
                    help="run the yor entry point itself (threads not named)")
    ap.add_argument("--prelude", metavar="FILE",
                    help="a Python file run in the supervise process before it starts (to "
                         "measure a proposed change); not with --plain")
    ap.add_argument("--mapping", choices=("process", "threads", "both"), default="process",
                    help="[nav] mapping_process in the configuration copy: the mapping worker "
                         "(process, as shipped), threads of supervise (as before it), or both "
                         "runs one after the other")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the simulator is stopped too
    if args.prelude and args.plain:
        ap.error("--prelude needs the named child (not --plain)")
    modes = ("threads", "process") if args.mapping == "both" else (args.mapping,)
    runs = {m: run(args.seconds, args.plain, args.warmup, args.prelude, m) for m in modes}
    if args.json:
        print(json.dumps(runs[modes[0]] if len(modes) == 1 else runs, indent=1))
        return 0
    for mode, out in runs.items():
        print(f"-- mapping in {mode}")
        report(out)
    return 0


def report(out: dict[str, Any]) -> None:
    for phase in ("idle", "active"):
        p = out[phase]
        mapping = p["mapping_core_s_per_s"]
        where = (f"worker pid {p['mapper_pid']}" if p["mapping_in"] == "process" else "threads")
        print(f"{phase}: yor supervise {p['process_core_s_per_s']:.3f} core-s/s (control "
              f"{p['control_core_s_per_s']:.3f}, mapping "
              f"{'not running' if mapping is None else f'{mapping:.3f} ({where})'}); RSS "
              f"{p['rss_mb']} MB (peak {p['rss_peak_mb']}); load average {p['loadavg_1min']}")
        print("  threads: " + ", ".join(f"{n} {v:.3f}" for n, v in
                                        p["per_thread_core_s_per_s"].items() if v > 0))
        if p.get("control_at_rate_core_s_per_s") is not None:
            print(f"  at every loop's target rate: control "
                  f"{p['control_at_rate_core_s_per_s']:.3f} core-s/s; per step: "
                  + ", ".join(f"{n} {v:g} us" for n, v in p["loop_cpu_us_per_step"].items()))
        print("  references: " + ", ".join(f"{n} {v:.3f}" for n, v in
                                           p["references_core_s_per_s"].items()))
        for name, st in (p.get("loops") or {}).items():
            print(f"  loop {name}: period p50 {st['period_p50_s']} s, p99 {st['period_p99_s']} s,"
                  f" max {st['period_max_s']} s (target {st['target_period_s']:g} s), step p99 "
                  f"{st['step_p99_s']} s; {st['overruns']} overruns, {st['missed_deadlines']} "
                  "missed deadlines")
        print(f"  nav: {p.get('nav')}")
    if out.get("enable_errors"):
        print(f"enable errors: {out['enable_errors']}")
    print(f"subsystems when active: {out.get('states_active')}")


if __name__ == "__main__":
    sys.exit(main())
