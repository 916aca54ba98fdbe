"""``yor teleop quest|web|keyboard|gamepad`` (and ``cert``): teleoperating the running robot,
each as a client of its network interface (docs/teleop.md).

- ``yor teleop quest --host H [--port P]`` subscribes to YOR's Quest app (or any publisher of
  its text) at H:P (the app's port: 5555) and runs the Quest mapping
  (``yor_client.teleop.mapping``);
- ``yor teleop keyboard``: keys in this terminal (``yor_client.teleop.keyboard``), for the
  simulator;
- ``yor teleop gamepad [--device PATH]``: a gamepad through evdev, LB the dead-man
  (``yor_client.teleop.gamepad``); ``--replay FILE`` plays a recorded event stream instead.
- ``yor teleop web [--bind ADDR] [--port P] [--cert DIR]``: the WebXR page and its WebSocket
  over HTTPS on one port (``yor_client.teleop.web``), opened in the Quest browser, through the
  same Quest mapping; ``yor teleop cert [--out DIR] [--host NAME ...]`` makes its self-signed
  certificate (the page refuses to start without one).

Each holds one lease as ``--source`` (a teleop source) on ``--subsystems`` of the running
``yor supervise`` (``--robot`` its address; default: robot.toml's ``[api]``), renewed only by the
teleop loop's own commands. A stale input, a released dead-man, a dead device or a dead teleop
process: the arms hold, the base and the lift stop. Runs until Ctrl-C (or ``--for`` seconds, or
Esc on the keyboard) and reports what it did: one line, or one object under ``--json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from yor_host.cli.common import (
    EXIT_OK,
    CliError,
    Subparsers,
    add_common,
    emit,
    load_robot,
    progress,
)

__all__ = ["register"]


def _limits(args: argparse.Namespace) -> Any:
    from yor_client.teleop.mapping import TeleopLimits

    arms = load_robot(args).arms
    return TeleopLimits(base_speed_mps=args.base_speed, gripper_open_rad=arms.gripper_open_rad,
                        gripper_closed_rad=arms.gripper_closed_rad,
                        grip_current_ma=arms.grip_current_ma)


def _ms_percentile(ages_s: list[float], q: float) -> float | None:
    from yor_host.runtime.loop import percentile

    return None if not ages_s else round(percentile(sorted(ages_s), q) * 1000.0, 3)


def _drive(args: argparse.Namespace, latest: Any, mapper: Any, what: str,
           should_stop: Any = None, wait_newer: Any = None) -> dict[str, Any]:
    """The session against the running robot with ``latest`` as its input, until Ctrl-C,
    ``--for`` or ``should_stop()``; the result's counts."""
    from yor_client.errors import ClientError
    from yor_client.teleop.session import StepTimes, TeleopSession, run

    from yor_host.cli.remote import _client

    # The session's events (clutch, home, refusals) go to stderr also under --json: it is the
    # log of a long-running command, and stdout keeps only the one JSON result.
    say = progress(True)
    if not (args.rate_hz > 0 and args.lease_timeout > 0):
        raise CliError(f"--rate-hz {args.rate_hz} and --lease-timeout {args.lease_timeout} must "
                       "be positive")
    subsystems = [s.strip() for s in args.subsystems.split(",") if s.strip()]
    end = None if args.duration is None else time.monotonic() + args.duration
    times = StepTimes()
    try:
        with _client(args) as client:
            session = TeleopSession(client, args.source, subsystems, limits=mapper.limits,
                                    lease_timeout_s=args.lease_timeout, say=say)
            session.start()
            say(f"teleop: {what}; Ctrl-C ends")
            steps = run(session, latest, mapper, rate_hz=args.rate_hz, times=times,
                        wait_newer=wait_newer,
                        should_stop=lambda: (should_stop is not None and should_stop()) or (
                            end is not None and time.monotonic() >= end))
    except ClientError as e:
        raise CliError(str(e)) from e
    return {"ok": True, "steps": steps, "requests": times.sent, "refusals": session.refusals,
            "input_age_p50_ms": _ms_percentile(times.input_age_s, 50),
            "input_age_p99_ms": _ms_percentile(times.input_age_s, 99)}


def _summary(obj: dict[str, Any]) -> str:
    return (f"teleop ended: {obj['steps']} steps, {obj['requests']} requests, "
            f"{sum(obj['refusals'].values())} refused")


def cmd_teleop_quest(args: argparse.Namespace) -> int:
    from yor_client.teleop.mapping import QuestMapper
    from yor_client.teleop.sources import QuestSubscriber

    args.host = args.robot  # _client reads --host as the robot's address
    with QuestSubscriber(args.headset, args.port) as quest:
        obj = _drive(args, quest.latest, QuestMapper(_limits(args)),
                     f"listening to {quest.endpoint} (topic oculus_controller)",
                     wait_newer=quest.wait_newer)
        obj.update(quest_messages=quest.received, quest_errors=quest.errors,
                   quest_last_error=quest.last_error)
    emit(args, obj, _summary(obj) + f"; {obj['quest_messages']} Quest messages "
                                    f"({obj['quest_errors']} unreadable)")
    return EXIT_OK


def cmd_teleop_keyboard(args: argparse.Namespace) -> int:
    from yor_client.teleop.jog import JogMapper
    from yor_client.teleop.keyboard import TerminalKeyboard

    args.host = args.robot  # _client reads --host as the robot's address
    try:
        kb = TerminalKeyboard().start()
    except OSError as e:
        raise CliError(str(e)) from e
    try:
        obj = _drive(args, kb.latest, JogMapper(_limits(args)),
                     "keys: w/s a/d q/e base, r/f lift, 1/2 arm, i/k j/l u/o EE, g grip, "
                     "h home, space stop, Esc quit", should_stop=lambda: kb.quit)
    finally:
        kb.close()
    emit(args, obj, _summary(obj))
    return EXIT_OK


def cmd_teleop_gamepad(args: argparse.Namespace) -> int:
    from yor_client.teleop.gamepad import (
        EvdevGamepad,
        GamepadError,
        GamepadState,
        find_gamepad,
        load_recording,
    )
    from yor_client.teleop.jog import JogMapper

    args.host = args.robot  # _client reads --host as the robot's address
    mapper = JogMapper(_limits(args))
    try:
        if args.replay:
            ranges, events = load_recording(args.replay)
            pad = GamepadState(ranges)
            t0 = time.monotonic()
            cursor = iter(events)
            pending = [next(cursor, None)]

            def latest() -> tuple[Any, float]:
                now = time.monotonic()
                while pending[0] is not None and pending[0].t <= now - t0:
                    ev = pending[0]
                    pad.feed(ev.type, ev.code, ev.value)
                    pending[0] = next(cursor, None)
                return pad.reading(), now

            last = events[-1].t if events else 0.0
            obj = _drive(args, latest, mapper, f"replaying {args.replay} ({len(events)} events)",
                         should_stop=lambda: time.monotonic() - t0 > last + 0.5)
        else:
            dev = EvdevGamepad(args.device or find_gamepad()).start()
            try:
                obj = _drive(args, dev.latest, mapper, f"gamepad {dev.name!r}: hold LB to move")
            finally:
                dev.close()
            obj["device_error"] = dev.error
    except GamepadError as e:
        raise CliError(str(e)) from e
    emit(args, obj, _summary(obj))
    return EXIT_OK


WEB_PORT = 8443


def _web_modules() -> None:
    import importlib.util

    missing = [m for m in ("websockets", "cryptography") if importlib.util.find_spec(m) is None]
    if missing:
        raise CliError(f"yor teleop web needs {' and '.join(missing)} (robot dependencies; "
                       f"pip install {' '.join(missing)})")


def _web_dir(given: Path | None) -> Path:
    from yor_host.core.resources import config_dir

    return given if given is not None else config_dir() / "web"


def cmd_teleop_cert(args: argparse.Namespace) -> int:
    import socket

    from yor_client.teleop.web import WebMessageError, make_certificate

    _web_modules()
    out = _web_dir(args.out)
    hosts = args.hosts
    if not hosts:
        name = socket.gethostname()
        hosts = [name, f"{name}.local", "localhost", "127.0.0.1", "::1"]
    try:
        cert, key = make_certificate(out, hosts, days=args.days, force=args.force)
    except WebMessageError as e:
        raise CliError(f"--{'out' if e.field == 'dir' else e.field}: {e.reason}") from e
    emit(args, {"ok": True, "cert": str(cert), "key": str(key), "hosts": hosts,
                "days": args.days},
         f"certificate {cert} and key {key} (0600) for {', '.join(hosts)}, {args.days} days")
    return EXIT_OK


def cmd_teleop_web(args: argparse.Namespace) -> int:
    import secrets
    import ssl

    from yor_client.teleop.mapping import QuestMapper
    from yor_client.teleop.web import (
        CERT_NAME,
        KEY_NAME,
        StatusTap,
        WebTeleopServer,
        certificate_hosts,
        is_loopback,
    )

    args.host = args.robot  # _client reads --host as the robot's address
    _web_modules()
    if not 0 < args.port < 65536:
        raise CliError(f"--port {args.port} outside 1..65535")
    d = _web_dir(args.cert)
    cert, key = d / CERT_NAME, d / KEY_NAME
    if not (cert.is_file() and key.is_file()):
        raise CliError(f"--cert: no certificate in {d} ({CERT_NAME}, {KEY_NAME}): make one with "
                       "'yor teleop cert' (WebXR needs https)")
    if key.stat().st_mode & 0o077:
        raise CliError(f"--cert: {key} is readable by others (chmod 600 {key})")
    try:
        hosts = certificate_hosts(cert)
        tap = StatusTap(QuestMapper(_limits(args)))
        token = secrets.token_urlsafe(16)  # per run: only who has the printed URL drives
        web = WebTeleopServer(cert, key, args.bind, args.port, token=token, status=tap.status)
    except (ValueError, ssl.SSLError) as e:
        raise CliError(f"--cert: {cert} / {key} unreadable ({e}): 'yor teleop cert --force' "
                       "makes new ones") from e
    if is_loopback(args.bind):
        urls = [f"https://127.0.0.1:{args.port}/"]
    elif args.bind in ("0.0.0.0", "::"):
        urls = [f"https://{'[' + h + ']' if ':' in h else h}:{args.port}/" for h in hosts
                if not is_loopback(h)]
        if not urls:
            raise CliError(f"--bind {args.bind}: the certificate names only loopback addresses "
                           f"({', '.join(hosts)}), which a headset cannot open: 'yor teleop "
                           "cert --force --host NAME-OR-IP ...'")
    else:
        if args.bind not in hosts:
            raise CliError(f"--bind {args.bind}: not among the certificate's names "
                           f"({', '.join(hosts)}): 'yor teleop cert --force --host "
                           f"{args.bind} ...'")
        urls = [f"https://{args.bind}:{args.port}/"]
    try:
        web.start()
    except OSError as e:
        raise CliError(f"--bind {args.bind} --port {args.port}: {e}") from e
    # On stderr under --json too: without this URL (its key) no page can drive the robot.
    progress(True)(f"teleop web: open {' or '.join(u + '#k=' + token for u in urls)} in the "
                   "Quest browser (a self-signed certificate: accept it once)")
    try:
        obj = _drive(args, web.latest, tap, f"serving the WebXR page on {args.bind}:{web.port}",
                     wait_newer=web.wait_newer)
    finally:
        web.stop()
    obj.update(urls=urls, web_messages=web.received, web_errors=web.errors,
               web_last_error=web.last_error, web_connections=web.connections)
    emit(args, obj, _summary(obj) + f"; {obj['web_messages']} page messages "
                                    f"({obj['web_errors']} refused)")
    return EXIT_OK


def _robot_options(sp: argparse.ArgumentParser, source: str) -> None:
    add_common(sp)
    sp.add_argument("--robot", help="the robot's address (default: api.bind in robot.toml)")
    sp.add_argument("--server-key", type=Path, help="the robot's public key (server.key)")
    sp.add_argument("--client-key", type=Path, help="this client's secret key (NAME.key_secret)")
    sp.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for each reply")
    sp.add_argument("--source", default=source, help=f"the source name (default: {source})")
    sp.add_argument("--subsystems", default="base,lift,arm_left,arm_right,gripper_left,"
                    "gripper_right", help="the lease's subsystems (comma-separated)")
    sp.add_argument("--rate-hz", type=float, default=60.0, help="the teleop loop's rate")
    sp.add_argument("--lease-timeout", type=float, default=0.3,
                    help="s without a teleop command before the robot stops (default 0.3)")
    sp.add_argument("--base-speed", type=float, default=0.25,
                    help="m/s at full input (default 0.25; the supervisor caps it again)")
    sp.add_argument("--for", dest="duration", type=float, help="end after this many seconds")


def register(sub: Subparsers) -> None:
    t = sub.add_parser("teleop", help="teleoperate the running robot (a client of its network "
                                      "interface)")
    tsub = t.add_subparsers(dest="teleop_cmd", required=True)
    q = tsub.add_parser("quest", help="YOR's Quest app: subscribe to the headset's publisher")
    q.add_argument("--host", dest="headset", required=True,
                   help="the headset's (or any publisher's) address")
    q.add_argument("--port", type=int, default=5555, help="its port (the app's: 5555)")
    _robot_options(q, "quest")
    q.set_defaults(func=cmd_teleop_quest)
    k = tsub.add_parser("keyboard", help="keys in this terminal (for the simulator)")
    _robot_options(k, "teleop")
    k.set_defaults(func=cmd_teleop_keyboard)
    g = tsub.add_parser("gamepad", help="a gamepad through evdev (hold LB: the dead-man)")
    g.add_argument("--device", help="/dev/input/eventN (default: the first gamepad found)")
    g.add_argument("--replay", type=Path, help="a recorded event stream (JSON lines) instead")
    _robot_options(g, "gamepad")
    g.set_defaults(func=cmd_teleop_gamepad)
    w = tsub.add_parser("web", help="the WebXR page (HTTPS + WebSocket) for the Quest browser")
    w.add_argument("--bind", default="127.0.0.1",
                   help="the address to serve on (default 127.0.0.1; 0.0.0.0 for the LAN)")
    w.add_argument("--port", type=int, default=WEB_PORT, help=f"its port (default {WEB_PORT})")
    w.add_argument("--cert", type=Path, help="the certificate's directory (default: the "
                   "configuration directory's web/, as yor teleop cert writes it)")
    _robot_options(w, "quest")
    w.set_defaults(func=cmd_teleop_web)
    c = tsub.add_parser("cert", help="a self-signed certificate for yor teleop web")
    c.add_argument("--out", type=Path, help="where to write (default: the configuration "
                   "directory's web/)")
    c.add_argument("--host", dest="hosts", action="append", default=None,
                   help="a name or IP address the page is opened at (repeat; default: this "
                   "machine's name, NAME.local, localhost, 127.0.0.1, ::1)")
    c.add_argument("--days", type=int, default=825, help="validity in days (default 825)")
    c.add_argument("--force", action="store_true", help="replace an existing certificate")
    add_common(c)
    c.set_defaults(func=cmd_teleop_cert)
