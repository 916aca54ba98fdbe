"""``yor supervise``: the process that runs on the robot's Raspberry Pi.

It runs the robot's runtime (:class:`yor_host.runtime.robot.RobotRuntime`): every configured
device opened (lift, base, both arms, the grippers when their subsystem exists) under ONE safety
supervisor, one fixed-rate loop per rate, a device that is missing or drops out reported and
retried while the rest runs on. On SIGINT/SIGTERM every device is left in its stop before the
process exits. One instance at a time (a lock file). An exception inside a loop latches a
software e-stop: a control loop that failed once is not trusted to carry on.

``--sim`` points every device at a running ``yor sim``'s endpoints
(:func:`yor_host.runtime.endpoints.read_sim_endpoints`), refusing when none runs.

Navigation runs in it on the grid of ``[nav.grid]`` (:meth:`NavSetup.from_config`): the fused
pose starts at the base's odometry origin (the map frame is where the base stood at start-up
until SLAM places it), the nav (50 Hz), cost map (10 Hz) and mapping (5 Hz) loops run, fed the
SLAM pose and depth clouds over the network interface.

The network interface (:mod:`yor_host.api`) is served from the running runtime
(:func:`yor_host.api.runtime_link.api_for`: the ``ApiServer`` over a link around the runtime's
supervisor, clock and lock), bound per ``[api]`` (loopback by default; any other address only
with CURVE). Every subsystem stays DISABLED (in its stop) until an operator enables it over the
network interface. On SIGINT/SIGTERM the server is stopped first (no new command can arrive),
then the runtime leaves every device in its stop.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from yor_host.config import RobotConfig
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.lock import SingleInstanceLock
from yor_host.runtime.robot import NavSetup, RobotRuntime
from yor_host.runtime.signals import ShutdownSignals

log = logging.getLogger(__name__)


@dataclass
class SuperviseResult:
    reason: str  # "signal", "loop failed", "time limit"
    loops: dict[str, dict[str, Any]] = field(default_factory=dict)
    transitions: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.reason in ("signal", "time limit")


def run_supervise(cfg: RobotConfig, lock_path: str | Path | None = None,
                  status_every_s: float = 5.0, max_run_s: float | None = None,
                  say: Callable[[str], None] = lambda s: None,
                  endpoints: Endpoints | None = None,
                  on_start: Callable[[RobotRuntime], None] | None = None,
                  serve_api: bool = True,
                  estop_file: str | Path | None = None) -> SuperviseResult:
    """Run the runtime until a signal (or ``max_run_s``), serving the network interface
    (unless ``serve_api`` is False). ``on_start``: called with the running runtime.
    ``estop_file``: where the e-stop latch is kept across restarts (default: the state
    directory's ``estop_latch.json``)."""
    from yor_host.runtime.estop_store import default_estop_file

    with SingleInstanceLock(lock_path), ShutdownSignals() as sig:
        rt = RobotRuntime(cfg, endpoints=endpoints, say=say, nav=NavSetup.from_config(cfg),
                          estop_file=estop_file if estop_file is not None
                          else default_estop_file())
        try:
            return _run(rt, cfg, sig, status_every_s, max_run_s, say, on_start, serve_api)
        finally:
            rt.stop()  # idempotent: already stopped unless something above raised


def _run(rt: RobotRuntime, cfg: RobotConfig, sig: ShutdownSignals, status_every_s: float,
         max_run_s: float | None, say: Callable[[str], None],
         on_start: Callable[[RobotRuntime], None] | None, serve_api: bool) -> SuperviseResult:
    from yor_host.api.runtime_link import api_for

    ep = rt.endpoints
    server = api_for(rt, cfg) if serve_api else None
    if server is not None:
        # Refused before any loop runs when it cannot bind (a port in use, a non-loopback
        # address without CURVE, CURVE without its keys): a ConfigError naming the rule.
        server.start()
        say("network interface: " + ", ".join(f"{k} {v}" for k, v in server.endpoints.items())
            + (" (CURVE)" if cfg.api.curve else ""))
    try:
        rt.start(freeze_gc=True)  # this process runs this one runtime for its whole life
        start = time.monotonic()
        say(f"supervising: {', '.join(rt.supervisor.subsystems())}; lift on {ep.lift_port} every "
            f"{cfg.safety.control_period_s * 1000:g} ms, base on {ep.base_bus}, arms on "
            f"{ep.arm_buses.get('left')} / {ep.arm_buses.get('right')}; SIGINT/SIGTERM stops")
        if rt.nav_stack is not None:
            g, shape = cfg.nav.grid, rt.nav_stack.shape
            say(f"navigation: grid {shape[1]} x {shape[0]} cells of "
                f"{cfg.nav.mapping.grid_cell_size:g} m from ({g.origin_x_m:g}, {g.origin_y_m:g}) "
                f"m (nav.grid), starting at the odometry origin; SLAM and depth over the network "
                f"interface from {cfg.api.sensor_sources}")
        for name, bus in rt.buses_waiting(1.0).items():
            say(f"{name}: not available ({bus}); retrying, the other subsystems run on")
        if on_start is not None:
            on_start(rt)
        reason = "signal"
        next_status = start + status_every_s
        while not sig.wait(0.1):
            if not all(loop.alive for loop in rt.loops):
                reason = "loop failed"
                break
            now = time.monotonic()
            if max_run_s is not None and now - start >= max_run_s:
                reason = "time limit"
                break
            if now >= next_status:
                next_status = now + status_every_s
                say(status_line(rt))
    finally:
        if server is not None:
            server.stop()  # first: no command arrives while the runtime stops
    if not rt.stop():
        # A step is stuck in a driver: nothing more is sent from here. Each device's own
        # watchdog stops it (the lift within lift.link_timeout_ms of our last frame).
        reason = "loop failed"
    result = SuperviseResult(reason)
    result.loops = rt.loop_stats()
    result.transitions = [f"{t.t_s - start:.3f} s {t.subsystem}: {t.old.value} -> "
                          f"{t.new.value} ({t.reason})" for t in rt.supervisor.transitions]
    say(f"stopped ({reason}); every device left in its stop")
    return result


def status_line(rt: RobotRuntime) -> str:
    st = rt.state()
    parts = []
    for name in rt.supervisor.subsystems():
        s = st[name]
        text = f"{name}: {s['state']}"
        if s["latched"]:
            text += f" (latched: {s['latched']})"
        if not s["device"]["present"]:
            text += f" [device absent: {s['device']['error']}]"
        parts.append(text)
    drv = rt.wiring.lift_driver
    if drv is not None:
        tel = drv.telemetry
        if tel is None:
            parts.append(f"lift: no telemetry ({drv.last_error or 'connecting'})")
        else:
            age = drv.telemetry_age_s(rt.clock.now())
            parts.append(f"lift {tel.state}, telemetry age {age * 1000:.0f} ms, faults "
                         f"{', '.join(tel.faults) or 'none'}")
    for name, ls in st["loops"].items():
        p99 = ls["period_p99_s"]
        parts.append(f"loop {name}: p99 {'-' if p99 is None else f'{p99 * 1000:.1f}'} ms, "
                     f"overruns {ls['overruns']}")
    return "; ".join(parts)
