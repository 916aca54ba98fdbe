"""``yor policy run``: the robot side of the remote policy path; ``yor policy train`` and ``yor
policy serve``: a policy trained on a workstation's CPU and served to it.

``yor policy train DIR --out MODEL [--epochs N] [--seed S] [--json]`` fits
:mod:`yor_client.train`'s behaviour-cloning MLP to the LeRobot dataset at DIR (per epoch a line
on stderr; the result: ``episodes``, ``frames``, ``train_loss``, ``val_loss``, ``epochs``,
``seconds`` and the held-out errors in the robot's units). ``yor policy serve MODEL [--bind
tcp://127.0.0.1:5770] [--for S] [--json]`` serves it as a :class:`yor_client.policy.PolicyServer`
(loopback by default) until SIGINT/SIGTERM: a line when it listens, a summary when it stops.

The loop of ``yor policy run`` is :class:`yor_host.record.policy_runner.PolicyRunner`; this
command is its command line.

``yor policy run --server tcp://HOST:PORT [--task TEXT] [--chunk 10] [--context 3] [--rate 30]
[--for S] [--server-timeout S] [--allow-missing] [--json]`` connects to the running runtime as
a client of its network interface, takes a lease as the ``policy`` source (``--source``; the
configuration's ``[api] policy_sources``) for every part the robot has (arms, grippers, the lift,
``nav`` for the base's position controller) and, at ``--rate`` Hz, sends the policy server
(:class:`yor_client.policy.PolicyServer` on the workstation) an observation -- the last
``--context`` measured states in the 19-D layout (the base in the run's world frame: the
odometry pose when it started; during the first steps the oldest is repeated to fill it), their
stamps, the task text, no images -- and executes the
19-D action chunks it answers through :class:`yor_host.record.execute.Executor`.

**Overlap.** Action i of a chunk is for the i-th control step after the one its observation
was sent at. The next observation is sent while the current chunk still has ``lead`` actions to
run, ``lead`` = the measured round trip in control periods, rounded up, plus one (2 over
loopback at 30 Hz: 8 of a 10-action chunk run before the next request, its answer arrives
before the last two ran); the new chunk replaces what is left of the current one, skipping its
own actions whose step passed while it was in flight (a chunk whose every step passed is
dropped as late).

**A silent server.** While no chunk has an action for this step, the last action stands (sent
again each step: the targets hold, the supervisor's watchdog is fed); when the observation has
waited ``--server-timeout`` s (0.25 by default: within the supervisor's
``safety.policy_timeout_s``) the robot holds -- the lease's stop: the arms hold where they are,
the base and the lift stop -- a line says so, and a fresh observation is sent each step until a
server answers (a line says when it resumed).

**Bad chunks** (unreadable, non-finite, wrong shape, more than ``--chunk`` actions, an action
the 19-D layout refuses, or the server's ``policy_error``) are refused with the field named;
nothing of them is executed. A refusal by the robot of one command is a line (once per
component and limit) and the next action goes on.

Output: one line per event (``--json``: an object with ``event`` = ``hold``, ``resumed``,
``chunk_refused``, ``late_chunk``, ``refused``), then the summary (``ok``, ``steps``,
``chunks``, ``actions``, ``chunks_refused``, ``late_chunks``, ``refusals``,
``server_timeouts``, ``late_steps``, ``round_trip_ms`` p50/p99, ``parts``, ``absent``).
"""

from __future__ import annotations

import argparse
import json
import signal
import time
from pathlib import Path
from typing import Any

from yor_host.cli.common import EXIT_FAIL, EXIT_OK, CliError, Subparsers, emit, load_robot, progress
from yor_host.cli.remote import _client, _connection, _remote

MAX_RATE_HZ = 200.0
MAX_FOR_S = 86400.0


def _say(args: argparse.Namespace, obj: dict[str, Any], text: str) -> None:
    print(json.dumps(obj, sort_keys=True) if args.json else text, flush=True)


def _check_args(args: argparse.Namespace) -> None:
    from yor_client.policy import MAX_CHUNK, MAX_CONTEXT

    if not args.server.startswith("tcp://"):
        raise CliError(f"--server {args.server!r}: a tcp://HOST:PORT URL")
    if not 1 <= args.chunk <= MAX_CHUNK:
        raise CliError(f"--chunk {args.chunk}: must be in 1..{MAX_CHUNK}")
    if not 1 <= args.context <= MAX_CONTEXT:
        raise CliError(f"--context {args.context}: must be in 1..{MAX_CONTEXT}")
    if not 0.0 < args.rate <= MAX_RATE_HZ:
        raise CliError(f"--rate {args.rate}: must be in (0, {MAX_RATE_HZ:g}] Hz")
    if args.duration is not None and not 0.0 < args.duration <= MAX_FOR_S:
        raise CliError(f"--for {args.duration}: must be in (0, {MAX_FOR_S:g}] s")
    if not 0.0 < args.server_timeout <= 10.0:
        raise CliError(f"--server-timeout {args.server_timeout}: must be in (0, 10] s")


@_remote
def cmd_policy_run(args: argparse.Namespace) -> int:
    from yor_client.policy import PolicyClient

    from yor_host.record import RecordError
    from yor_host.record.policy_runner import NoPartsError, PolicyRunner, summary_text

    _check_args(args)
    cfg = load_robot(args)
    pc = PolicyClient(args.server)
    try:
        with _client(args) as client:
            runner = PolicyRunner(
                client, pc, source=args.source, task=args.task, chunk=args.chunk,
                context=args.context, rate_hz=args.rate, server_timeout_s=args.server_timeout,
                allow_missing=args.allow_missing, grip_current_ma=cfg.arms.grip_current_ma,
                gripper_travel_rad=cfg.arms.gripper_travel_rad,
                state_timeout_s=max(args.timeout, 2.0),
                on_event=lambda obj, text: _say(args, obj, text))
            try:
                runner.setup()
            except NoPartsError as e:
                raise CliError(str(e)) from e
            except RecordError as e:
                raise CliError(f"{e} (--allow-missing runs a partial robot)") from e
            summary = runner.run(args.duration)
    finally:
        pc.close()
    _say(args, summary, summary_text(summary, args.rate))
    return EXIT_OK if summary["actions"] > 0 else EXIT_FAIL


def cmd_policy_train(args: argparse.Namespace) -> int:
    from yor_client.train import TrainError, TrainOptions, combine, load_demonstrations, train

    out = Path(args.out)
    if not out.parent.is_dir():
        raise CliError(f"--out {args.out}: its directory {out.parent} does not exist")
    try:
        opts = TrainOptions(epochs=args.epochs, seed=args.seed, context=args.context,
                            chunk=args.chunk, hidden=tuple(args.hidden), batch=args.batch,
                            lr=args.lr, patience=args.patience, actions=args.actions,
                            noise=args.noise,
                            environment=not args.no_environment)
        opts.check()
    except TrainError as e:
        raise CliError(f"--{e.field.replace('_', '-')} {e.limit}") from e
    say = progress(not args.json)

    def epoch_line(row: dict[str, float]) -> None:
        say(f"epoch {row['epoch']:.0f}: train loss {row['train_loss']:.5f}, val loss "
            f"{row['val_loss']:.5f} (best {row['best_val_loss']:.5f}), {row['seconds']:.2f} s")

    try:
        data: Any = (args.dataset[0] if len(args.dataset) == 1 else combine(
            [load_demonstrations(d, environment=opts.environment) for d in args.dataset]))
        policy, res = train(data, opts, progress=epoch_line)
        policy.save(out)
    except TrainError as e:
        raise CliError(str(e)) from e
    obj = {"ok": True, "out": str(out), **res.as_dict()}
    err = res.val_errors
    emit(args, obj, f"{out}: {res.episodes} episodes ({res.train_episodes} trained, "
                    f"{res.val_episodes} held out), {res.frames} frames; {res.epochs} epochs "
                    f"(best {res.best_epoch}{', stopped early' if res.stopped_early else ''}), "
                    f"train loss {res.train_loss:.5f}, val loss {res.val_loss:.5f} (from "
                    f"{res.initial_val_loss:.5f}); held-out error EE {err['ee_mm']} mm, base "
                    f"{err['base_mm']} mm, yaw {err['yaw_deg']} deg, lift {err['lift_mm']} mm, "
                    f"gripper {err['gripper_rad']} rad; {res.seconds:.1f} s")
    return EXIT_OK


def cmd_policy_serve(args: argparse.Namespace) -> int:
    import zmq
    from yor_client.policy import PolicyServer
    from yor_client.train import BCPolicy, TrainError

    if not args.bind.startswith("tcp://"):
        raise CliError(f"--bind {args.bind!r}: a tcp://HOST:PORT URL")
    if args.duration is not None and not 0.0 < args.duration <= MAX_FOR_S:
        raise CliError(f"--for {args.duration}: must be in (0, {MAX_FOR_S:g}] s")
    try:
        model = BCPolicy.load(args.model)
    except TrainError as e:
        raise CliError(str(e)) from e
    try:
        server = PolicyServer(model, args.bind)
    except zmq.ZMQError as e:
        raise CliError(f"--bind {args.bind}: {e}") from e
    stop = {"now": False}

    def on_signal(_sig: int, _frame: Any) -> None:
        stop["now"] = True

    old = signal.signal(signal.SIGTERM, on_signal)
    env = list(model.environment_names)
    _say(args, {"event": "serving", "url": server.url, "model": str(args.model),
                "context": model.context, "chunk": model.chunk, "environment": env,
                "dataset_fingerprint": model.fingerprint},
         f"serving {args.model} on {server.url}: {model.context} states"
         f"{' + ' + ', '.join(env) if env else ''} -> {model.chunk} actions "
         f"(dataset {model.fingerprint})")
    t0 = time.monotonic()
    try:
        with server:
            while not stop["now"] and (args.duration is None
                                       or time.monotonic() - t0 < args.duration):
                server.serve_once(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
    obj = {"ok": True, "served": server.served, "errors": server.errors,
           "last_error": server.last_error, "seconds": round(time.monotonic() - t0, 3)}
    _say(args, obj, f"served {server.served} observations, {server.errors} refused"
                    f"{': last ' + server.last_error if server.errors else ''}")
    return EXIT_OK


def register(sub: Subparsers) -> None:
    p = sub.add_parser("policy", help="run a remote policy on the robot (19-D action chunks); "
                                      "train one on a dataset and serve it")
    psub = p.add_subparsers(dest="action", required=True)
    r = psub.add_parser("run", help="send observations to a policy server, execute its chunks")
    _connection(r)
    r.set_defaults(source="policy")
    r.add_argument("--server", required=True, help="the policy server, tcp://HOST:PORT")
    r.add_argument("--task", default="", help="the task text sent with every observation")
    r.add_argument("--chunk", type=int, default=10,
                   help="the longest chunk executed (default 10, as the paper)")
    r.add_argument("--context", type=int, default=3,
                   help="states per observation (default 3, as the paper)")
    r.add_argument("--rate", type=float, default=30.0, help="control rate, Hz (default 30)")
    r.add_argument("--for", dest="duration", type=float, default=None,
                   help="seconds to run (default: until interrupted)")
    r.add_argument("--server-timeout", type=float, default=0.25,
                   help="seconds without a chunk before the robot holds (default 0.25)")
    r.add_argument("--allow-missing", action="store_true",
                   help="run a robot without some parts (placeholders in the observation)")
    r.set_defaults(func=cmd_policy_run)

    t = psub.add_parser("train", help="behaviour cloning on a LeRobot dataset (numpy, CPU)")
    t.add_argument("dataset", metavar="DIR", nargs="+",
                   help="the LeRobot v3.0 dataset (several: their episodes together)")
    t.add_argument("--out", required=True, metavar="MODEL", help="the model file (.npz)")
    t.add_argument("--epochs", type=int, default=100, help="at most this many (default 100)")
    t.add_argument("--seed", type=int, default=0, help="the split's, the init's and the "
                                                       "batches' seed (default 0)")
    t.add_argument("--context", type=int, default=1,
                   help="states in (default 1: the newest; docs/recording.md, Training)")
    t.add_argument("--chunk", type=int, default=10, help="actions out (default 10)")
    t.add_argument("--hidden", type=int, nargs="+", default=[256, 256], metavar="N",
                   help="hidden layer widths (default 256 256)")
    t.add_argument("--batch", type=int, default=256, help="minibatch (default 256)")
    t.add_argument("--lr", type=float, default=1e-3, help="Adam's step (default 0.001)")
    t.add_argument("--patience", type=int, default=10,
                   help="epochs without a better held-out loss before stopping (default 10)")
    t.add_argument("--actions", choices=["mixed", "relative", "absolute"], default="mixed",
                   help="the action representation (default mixed: docs/recording.md)")
    t.add_argument("--noise", type=float, default=0.3,
                   help="the state noise while training, times NOISE_SCALE_M per component "
                        "(default 0.3; 0: none): docs/recording.md, Training")
    t.add_argument("--no-environment", action="store_true",
                   help="ignore the dataset's observation.environment_state")
    t.add_argument("--json", action="store_true", help="the result as one JSON object")
    t.set_defaults(func=cmd_policy_train)

    sv = psub.add_parser("serve", help="serve a trained model as the policy server")
    sv.add_argument("model", metavar="MODEL", help="a model file from yor policy train")
    sv.add_argument("--bind", default="tcp://127.0.0.1:5770",
                    help="where to listen (default tcp://127.0.0.1:5770; port 0: any)")
    sv.add_argument("--for", dest="duration", type=float, default=None,
                    help="seconds to serve (default: until interrupted)")
    sv.add_argument("--json", action="store_true", help="one JSON object per line")
    sv.set_defaults(func=cmd_policy_serve)
