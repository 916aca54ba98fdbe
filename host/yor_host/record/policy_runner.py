"""The robot side of the remote policy path as a reusable loop: :class:`PolicyRunner`.

``yor policy run`` (:mod:`yor_host.cli.policy`) is this loop behind a command line; a
simulator's trial runner calls it in-process and supplies the environment state (an object's
pose from the simulator's ground truth; on a robot a detector would)::

    with RobotClient(...) as client:
        pc = PolicyClient("tcp://127.0.0.1:5770")
        runner = PolicyRunner(client, pc, task="recycle the box",
                              grip_current_ma=cfg.arms.grip_current_ma,
                              environment=lambda: world.box_and_bin(),
                              environment_names=["box.x_m", ...], on_event=print_event)
        summary = runner.run(60.0, stop=done.is_set)   # the summary dict of yor policy run
        pc.close()

:meth:`PolicyRunner.run` reads the robot's state, takes a lease as ``source`` (``policy``) for
every part the robot has (arms, grippers, the lift, ``nav`` for the base's position
controller), and at ``rate_hz`` sends the policy server an observation -- the last ``context``
measured states in the 19-D layout (the base in the run's world frame: the odometry pose when
it started; during the first steps the oldest is repeated to fill it), their stamps, the task
text, the environment (``environment()`` when the observation is sent: (E,), or None), no
images -- and executes the 19-D action chunks it answers through
:class:`yor_host.record.execute.Executor`, each EE target with ``arm_slack``
(``POLICY_ARM_SLACK``: a learned target a little beyond the arm's reach with its EE pointing
down, as near a grasp, goes to the nearest pose the IK finds instead of being refused).
Overlap, the silent server's hold and the refusal of bad chunks: :mod:`yor_host.cli.policy`'s
docstring (the behaviour is the command's).

Events go to ``on_event(obj, text)``: ``obj`` a dict with ``event`` = ``hold``, ``resumed``,
``chunk_refused``, ``late_chunk``, ``refused`` (the command's ``--json`` line), ``text`` its
sentence. The summary (``ok``, ``steps``, ``chunks``, ``actions``, ``chunks_refused``,
``late_chunks``, ``refusals``, ``server_timeouts``, ``late_steps``, ``round_trip_ms`` p50/p99,
``parts``, ``absent``) is returned. The lease stays with the client (its ``release``, or
leaving its ``with``, ends it: the subsystems get their stop).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from yor_host.kinematics.se2 import SE2
from yor_host.record import RecordError

__all__ = ["EventFn", "NoPartsError", "PolicyRunner", "percentile_ms", "summary_text"]

#: The EE targets' slack under a policy (position m, rotation rad; the runtime's limits are 0.03 m
#: and 0.1 rad): within it, the nearest pose the IK finds is taken for an unreachable target.
POLICY_ARM_SLACK: Final[tuple[float, float]] = (0.02, math.radians(3.0))

EventFn = Callable[[dict[str, Any], str], None]
EnvironmentFn = Callable[[], "npt.ArrayLike | None"]


class NoPartsError(RecordError):
    """The robot has no part a 19-D action commands."""


def percentile_ms(values: list[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    return round(1000.0 * s[min(len(s) - 1, math.ceil(q * len(s)) - 1)], 3)


def summary_text(summary: dict[str, Any], rate_hz: float) -> str:
    """The summary's sentence (``yor policy run``'s last line)."""
    rtt = summary["round_trip_ms"]
    return (f"{summary['steps']} steps at {rate_hz:g} Hz: {summary['chunks']} chunks, "
            f"{summary['actions']} actions executed, {summary['chunks_refused']} chunks "
            f"refused, {summary['refusals']} commands refused, {summary['server_timeouts']} "
            f"holds; round trip p50 {rtt['p50']} ms, p99 {rtt['p99']} ms")


def _ignore(obj: dict[str, Any], text: str) -> None:
    return None


class PolicyRunner:
    """The loop of ``yor policy run`` (the module docstring). ``client``: a connected
    ``RobotClient`` (no lease yet); ``policy_client``: a ``yor_client.policy.PolicyClient``."""

    def __init__(self, client: Any, policy_client: Any, *, source: str = "policy",
                 task: str = "", chunk: int = 10, context: int = 3, rate_hz: float = 30.0,
                 server_timeout_s: float = 0.25, allow_missing: bool = False,
                 grip_current_ma: float, gripper_travel_rad: tuple[float, float] | None = None,
                 state_timeout_s: float = 2.0,
                 environment: EnvironmentFn | None = None,
                 environment_names: Sequence[str] = (),
                 on_event: EventFn | None = None,
                 arm_slack: tuple[float, float] = POLICY_ARM_SLACK) -> None:
        self.client = client
        self.arm_slack = arm_slack
        self.pc = policy_client
        self.source = source
        self.task = task
        self.chunk = chunk
        self.context = context
        self.rate_hz = rate_hz
        self.server_timeout_s = server_timeout_s
        self.missing = "placeholder" if allow_missing else "error"
        self.grip_current_ma = grip_current_ma
        self.gripper_travel_rad = gripper_travel_rad
        self.state_timeout_s = state_timeout_s
        self.environment = environment
        self.environment_names = list(environment_names)
        self.on_event: EventFn = on_event or _ignore
        self.parts: list[str] = []
        self.absent: list[str] = []
        self._world: SE2 | None = None
        self._executor: Any = None

    def _say(self, obj: dict[str, Any], text: str) -> None:
        self.on_event(obj, text)

    def _environment(self) -> npt.NDArray[np.float64] | None:
        if self.environment is None:
            return None
        env = self.environment()
        return None if env is None else np.asarray(env, dtype=np.float64)

    def setup(self) -> None:
        """Read the state, take the lease, make the executor (:meth:`run` does it when not
        done). Raises :class:`NoPartsError` when the robot has no part a 19-D action commands,
        :class:`~yor_host.record.RecordError` (from ``from_state``) when it lacks one and
        ``allow_missing`` is off: nothing acquired then."""
        from yor_host.record.action import from_state, odom_pose
        from yor_host.record.execute import Executor, present_parts

        s = self.client.state(timeout_s=self.state_timeout_s)
        parts = present_parts(s)
        if not parts:
            raise NoPartsError("the robot has no part a 19-D action commands")
        world = odom_pose(s) or SE2()
        _, absent = from_state(s, world, missing=self.missing)
        self.parts, self.absent = parts, absent
        self.client.acquire(self.source, parts)
        self._world = world
        self._executor = Executor(self.client, world, grip_current_ma=self.grip_current_ma,
                                  gripper_travel_rad=self.gripper_travel_rad,
                                  arm_slack=self.arm_slack)

    def run(self, duration_s: float | None = None,
            stop: Callable[[], bool] | None = None) -> dict[str, Any]:
        """Run for ``duration_s`` (None: until ``stop()`` is true) and return the summary
        (:meth:`setup` first, when not done)."""
        from yor_client.policy import ActionChunk, Observation

        from yor_host.record.action import from_state
        from yor_host.record.execute import check_chunk

        if self._executor is None:
            self.setup()
        client, pc = self.client, self.pc
        ex, world = self._executor, self._world
        assert world is not None
        parts, absent = self.parts, self.absent
        period = 1.0 / self.rate_hz
        missing = self.missing
        stats = {"steps": 0, "chunks": 0, "actions": 0, "chunks_refused": 0, "late_chunks": 0,
                 "refusals": 0, "server_timeouts": 0, "late_steps": 0}
        rtts: list[float] = []
        said: set[tuple[str, str, str]] = set()
        ctx: deque[tuple[float, Any]] = deque(maxlen=self.context)
        queue: list[Any] = []  # the actions left of the current chunk, this step first
        last: Any = None
        obs_seq, sent_step, sent_at = 0, 0, 0.0
        holding, lead = False, 1
        inbox: tuple[Any, Any, float] | None = None
        stamp_seen = -math.inf
        t0 = time.monotonic()
        k = 0
        while ((duration_s is None or time.monotonic() - t0 < duration_s)
               and not (stop is not None and stop())):
            st = client.latest
            if st is not None and st.stamp_s > stamp_seen:  # a new measurement
                stamp_seen = st.stamp_s
                vec, _ = from_state(st, world, missing=missing)
                ctx.append((st.stamp_s, vec))
            # 1. the answer to the pending observation, if it came (by now or while the
            # last step waited for this one)
            if inbox is None and pc.pending >= 0:
                inbox = _receive(pc, 0.0)
            ans = None
            if inbox is not None:
                ans, err, arrived = inbox
                inbox = None
                rtts.append(arrived - sent_at)
                lead = 1 + math.ceil((arrived - sent_at) / period)
                if err is not None:
                    stats["chunks_refused"] += 1
                    self._say({"event": "chunk_refused", "field": err.field,
                               "limit": err.limit, "step": k},
                              f"step {k}: chunk refused, nothing executed: {err}")
            if ans is not None:
                if not isinstance(ans, ActionChunk):
                    stats["chunks_refused"] += 1
                    self._say({"event": "chunk_refused", "field": ans.field,
                               "limit": ans.limit, "step": k},
                              f"step {k}: the policy server answered an error: {ans.message}")
                else:
                    try:
                        if ans.actions.shape[0] > self.chunk:
                            raise RecordError(f"actions: {ans.actions.shape[0]} actions, "
                                              f"above --chunk {self.chunk}")
                        chunk = check_chunk(ans.actions, self.chunk)
                    except RecordError as e:
                        stats["chunks_refused"] += 1
                        self._say({"event": "chunk_refused", "field": "actions",
                                   "limit": str(e), "step": k},
                                  f"step {k}: chunk refused, nothing executed: {e}")
                    else:
                        skip = k - sent_step - 1
                        if skip >= len(chunk):
                            stats["late_chunks"] += 1
                            self._say({"event": "late_chunk", "step": k, "skip": skip},
                                      f"step {k}: chunk dropped, every step of it passed")
                        else:
                            stats["chunks"] += 1
                            queue = list(chunk[max(0, skip):])
                            if holding:
                                holding = False
                                self._say({"event": "resumed", "step": k},
                                          f"step {k}: the policy server answered: resumed")
            # 2. the next observation, while the chunk still has `lead` actions to run
            if pc.pending < 0 and len(queue) <= lead and ctx:
                obs_seq += 1
                held = [ctx[0]] * (self.context - len(ctx)) + list(ctx)  # padded at start
                env = self._environment()
                pc.send(Observation(
                    seq=obs_seq, stamp_s=time.monotonic(), task=self.task,
                    state=np.array([v for _, v in held]),
                    state_stamps_s=np.array([t for t, _ in held]), absent=absent,
                    environment=env,
                    environment_names=self.environment_names if env is not None else []))
                sent_step, sent_at = k, time.monotonic()
            # 3. this step's action
            if queue:
                last = queue.pop(0)
                self._execute(ex, last, k, stats, said)
            elif pc.pending >= 0 and time.monotonic() - sent_at > self.server_timeout_s:
                pc.abandon()
                if not holding:
                    holding = True
                    last = None
                    stats["server_timeouts"] += 1
                    ex.hold()
                    self._say({"event": "hold", "step": k,
                               "waited_s": round(time.monotonic() - sent_at, 3),
                               "limit_s": self.server_timeout_s},
                              f"step {k}: no chunk from the policy server within "
                              f"{self.server_timeout_s:g} s: holding (arms hold, base and "
                              f"lift stopped)")
            elif last is not None and not holding:
                self._execute(ex, last, k, stats, said)  # the last targets stand
            k += 1
            stats["steps"] = k
            due = t0 + k * period
            left = due - time.monotonic()
            if left < -period:
                behind = int(-left // period)
                stats["late_steps"] += behind
                k += behind
                del queue[:behind]  # their steps passed: the chunk stays aligned in time
            else:  # wait for the step, receiving the answer the moment it comes
                end = time.monotonic() + max(0.0, left)
                if inbox is None and pc.pending >= 0:
                    inbox = _receive(pc, max(0.0, left))
                time.sleep(max(0.0, end - time.monotonic()))
        rtt = {"p50": percentile_ms(rtts, 0.5), "p99": percentile_ms(rtts, 0.99), "n": len(rtts)}
        return {"ok": True, **stats, "parts": parts, "absent": absent, "round_trip_ms": rtt}

    def _execute(self, ex: Any, action: Any, k: int, stats: dict[str, int],
                 said: set[tuple[str, str, str]]) -> None:
        res = ex.execute(action)
        stats["actions"] += 1
        for r in res.refusals:
            stats["refusals"] += 1
            key = (r.component, r.field, r.limit)
            if key in said:
                continue
            said.add(key)
            self._say({"event": "refused", "step": k, **r.as_dict()},
                      f"step {k}: {r.component} refused ({r.message}); further refusals of it "
                      f"counted")


def _receive(pc: Any, timeout_s: float) -> tuple[Any, Any, float] | None:
    """(answer, None, arrival time) or (None, the MessageError, arrival time) when the pending
    observation's answer came within ``timeout_s``; None otherwise."""
    from yor_client.errors import MessageError

    try:
        ans = pc.poll(timeout_s)
    except MessageError as e:
        return None, e, time.monotonic()
    return None if ans is None else (ans, None, time.monotonic())
