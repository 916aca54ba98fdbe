"""``yor record``: episodes from the running robot as a LeRobot v3.0 dataset.

``yor record --out DIR --task TEXT [--episodes N] [--seconds S] [--camera NAME[=URL] ...]
[--size PX] [--allow-missing] [--codec C] [--json]`` connects to the running runtime (``yor
supervise``, ``yor supervise --sim``) as a client of its network interface -- it only reads the
state stream and holds no lease, so it commands nothing -- and records N episodes of S seconds
at 30 Hz (:mod:`yor_host.record.recorder`), back to back, each exported as it ends
(:mod:`yor_host.record.dataset`: static frames dropped, an episode that lost SLAM tracking
discarded). The action is the next frame's measured state (the recorder's observer mode: the
operator's commands do not pass through here).

Images: ``--camera NAME`` adds the video feature ``observation.images.NAME``; ``head`` is the
camera process's image topic (``[camera] image_bind:image_port``); with a ``yor sim --cameras``
running, ``head``, ``wrist_left`` and ``wrist_right`` are its rendered cameras (their topics in
its endpoints file); any other name needs its URL (``--camera wrist_left=tcp://127.0.0.1:5760``),
a PUB socket sending the camera process's image messages
(``yor_host.camera.process.ImagePublisher``). A frame waits until every camera has
sent an image; each is centre-cropped and resized to ``--size`` (256) px. A camera silent for
``--image-stale`` s (0.5) during an episode discards that episode (the reason names it).

Output: one line per episode (under ``--json`` one object: ``episode``, ``saved``,
``episode_index``, ``frames``, ``recorded``, ``dropped_static``, ``late_frames``,
``waiting_images``, ``absent``, ``reason``), then a summary (``ok``, ``out``,
``episodes_recorded``, ``episodes_discarded``, ``frames``). A robot whose state stops for
``--stale`` s (default 1) ends the run with an error, keeping the episodes already exported.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from yor_host.cli.common import (
    EXIT_FAIL,
    EXIT_OK,
    CliError,
    Subparsers,
    load_robot,
    positive_int,
    progress,
)
from yor_host.cli.remote import _client, _connection, _remote

MAX_SECONDS = 3600.0
SIZES_PX = (64, 4096)


# -- the simulator's cameras (sim/hil_sim/cameras.py, `yor sim --cameras`) --
SIM_CAMERA_PREFIX = "camera_"  # its endpoints file's device camera_<name>: a PUB socket's URL


def _sim_camera_url(name: str) -> str:
    """Camera ``name``'s URL in a running `yor sim`'s endpoints file, "" without one."""
    from yor_host.core.errors import ConfigError
    from yor_host.runtime.endpoints import SimNotRunningError, read_sim_devices

    try:
        dev = read_sim_devices().get(SIM_CAMERA_PREFIX + name)
    except (SimNotRunningError, ConfigError):
        return ""
    url = dev.get("endpoint") if isinstance(dev, dict) and dev.get("kind") == "zmq" else None
    return url if isinstance(url, str) else ""
# -- (end of the simulator's cameras) --


def _cameras(args: argparse.Namespace) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for spec in args.camera:
        name, _, url = spec.partition("=")
        if not name.isidentifier():
            raise CliError(f"--camera {spec!r}: the name must be an identifier (head, "
                           f"wrist_left, ...)")
        if not url:
            url = _sim_camera_url(name)  # a running `yor sim --cameras` names its cameras
        if not url:
            if name != "head":
                raise CliError(f"--camera {name}: give its URL (--camera {name}=tcp://HOST:PORT"
                               f"); only head has a configured one (or a running `yor sim "
                               f"--cameras`)")
            cam = load_robot(args).camera
            host = f"[{cam.image_bind}]" if ":" in cam.image_bind else cam.image_bind
            url = f"tcp://{host}:{cam.image_port}"
        if any(n == name for n, _ in out):
            raise CliError(f"--camera {name}: given twice")
        out.append((name, url))
    return out


def _line(obj: dict[str, Any]) -> str:
    if obj["saved"]:
        text = (f"episode {obj['episode']}: saved as {obj['episode_index']}, {obj['frames']} "
                f"frames ({obj['recorded']} recorded, {obj['dropped_static']} static dropped, "
                f"{obj['late_frames']} late)")
    else:
        text = f"episode {obj['episode']}: discarded ({obj['reason']})"
    if obj["absent"]:
        text += f" [placeholders for {', '.join(obj['absent'])}]"
    return text


@_remote
def cmd_record(args: argparse.Namespace) -> int:
    from yor_host.camera.subscriber import ImageSubscriber
    from yor_host.record import RecordError
    from yor_host.record.dataset import DatasetWriter, yor_features
    from yor_host.record.recorder import Recorder

    if not 0.0 < args.seconds <= MAX_SECONDS:
        raise CliError(f"--seconds {args.seconds}: must be in (0, {MAX_SECONDS:g}]")
    if not SIZES_PX[0] <= args.size <= SIZES_PX[1] or args.size % 2:
        raise CliError(f"--size {args.size}: an even number of pixels in {SIZES_PX[0]}.."
                       f"{SIZES_PX[1]}")
    for name in ("stale", "image_stale"):
        if not 0.0 < getattr(args, name) <= 60.0:
            raise CliError(f"--{name.replace('_', '-')} {getattr(args, name)}: must be in "
                           f"(0, 60] s")
    if not args.task.strip():
        raise CliError("--task: empty (name what the episodes do)")
    cams = _cameras(args)
    say = progress(not args.json)
    names = [n for n, _ in cams]
    writer = DatasetWriter(args.out, yor_features(names, args.size), codec=args.codec)
    rec = Recorder(cameras=names, size_px=args.size, image_stale_s=args.image_stale,
                   missing="placeholder" if args.allow_missing else "error")
    subs = [ImageSubscriber(n, u) for n, u in cams]
    saved = discarded = frames = 0
    finished = False
    try:
        with _client(args) as client:
            for e in range(args.episodes):
                first = client.state(timeout_s=max(args.timeout, args.stale))
                t0 = time.monotonic()
                rec.start(t0, args.task)
                say(f"episode {e}: recording {args.seconds:g} s")
                seq, seen = first.seq, t0
                while True:
                    now = time.monotonic()
                    if now - t0 >= args.seconds:
                        break
                    s = client.latest
                    if s is not None and s.seq != seq:
                        seq, seen = s.seq, now
                    elif now - seen > args.stale:
                        raise CliError(f"no state from the robot for {now - seen:.1f} s "
                                       f"(--stale {args.stale:g} s); {saved} episodes kept")
                    try:
                        rec.step(now, s, images={sb.name: sb.latest for sb in subs},
                                 image_times={sb.name: sb.received_at for sb in subs})
                    except RecordError as e:
                        raise CliError(f"{e}; {saved} episodes kept in {args.out}") from e
                    time.sleep(max(0.0, rec.next_due_s - time.monotonic()))
                late, waiting, absent = rec.late_frames, rec.waiting_images, list(rec.absent)
                res = writer.add_episode(rec.stop())
                saved += res.saved
                discarded += not res.saved
                frames += res.length if res.saved else 0
                obj = {"episode": e, **res.as_dict(), "late_frames": late,
                       "waiting_images": waiting, "absent": absent}
                print(json.dumps(obj, sort_keys=True) if args.json else _line(obj), flush=True)
        finished = True
    finally:
        if rec.recording:
            rec.discard()
        for sb in subs:
            sb.close()
        writer.finalize()
    summary = {"ok": finished, "out": str(args.out), "episodes_recorded": saved,
               "episodes_discarded": discarded, "frames": frames}
    text = (f"{saved} episodes ({frames} frames) in {args.out}"
            + (f", {discarded} discarded" if discarded else ""))
    print(json.dumps(summary, sort_keys=True) if args.json else text, flush=True)
    return EXIT_OK if saved > 0 else EXIT_FAIL


def register(sub: Subparsers) -> None:
    p = sub.add_parser("record", help="record episodes from the running robot as a LeRobot "
                                      "v3.0 dataset (30 Hz, the 19-D action)")
    _connection(p)
    p.add_argument("--out", type=Path, required=True, help="the new dataset's directory")
    p.add_argument("--task", required=True, help="the task text of every episode")
    p.add_argument("--episodes", type=positive_int, default=1, help="episodes (default 1)")
    p.add_argument("--seconds", type=float, default=10.0,
                   help=f"seconds per episode (default 10, at most {MAX_SECONDS:g})")
    p.add_argument("--camera", action="append", default=[], metavar="NAME[=URL]",
                   help="a video feature from an image topic (head: the camera process's; "
                        "head, wrist_left, wrist_right: a running yor sim --cameras)")
    p.add_argument("--size", type=int, default=256, help="image side in px (default 256)")
    p.add_argument("--allow-missing", action="store_true",
                   help="record a robot without some parts (placeholders, listed per episode)")
    p.add_argument("--codec", default="libx264", help="PyAV video encoder (default libx264)")
    p.add_argument("--stale", type=float, default=1.0,
                   help="seconds without a new state before giving up (default 1)")
    p.add_argument("--image-stale", type=float, default=0.5,
                   help="seconds without a new image that discard an episode (default 0.5)")
    p.set_defaults(func=cmd_record)
