"""``yor demo teleop``: a teleoperated task in simulation, from a scripted operator.

Four processes: ``yor sim`` (the emulated devices, the ground truth), ``yor supervise --sim``
(the runtime), ``yor teleop quest`` (the teleop client, unchanged: a client of the runtime's
network interface holding one lease as the ``quest`` source), and this process -- the operator:
a scripted headset publishing YOR's Quest app text at 90 Hz on 127.0.0.1 (what the app sends),
which ``yor teleop quest --host 127.0.0.1 --port P`` subscribes to. The operator only moves the
controllers and presses their buttons; everything reaches the robot through the Quest mapping,
the teleop session's lease and the supervisor.

The task (the lift put ``HOME_ABOVE_GRASP_M`` above the grasp's height first, as a tool would:
``lift_height`` by the ``cli`` source, then its lease released):

1. Y and B: both arms to their teleop home; both hand triggers (lift mode), the right one held
   until the lift is at the grasp's height (``LIFT_GRASP_M``), both again (base mode); X and A:
   both clutches engaged;
2. latency: ``LATENCY_EVENTS`` small steps of the left controller (5 mm, alternately up and
   down), each from rest; the time from the headset's publish to the first MIT frame on the left
   arm's bus with a changed position, velocity or torque field (:data:`MitRef`; a second
   socketcand client on that bus, in this process) is ``teleop_latency_ms`` (p50, p99, max);
3. both controllers moved (at 5 cm/s) so the EEs rise straight up to the pre-grasp's height
   (the open jaws beside the box's walls clear their top edges before they go over them), then
   over to the box's pre-grasp poses, then down to the grasp; both index triggers: the jaws
   close on the box; both EEs raised 5 cm;
4. the right thumbstick back: the base carries the box 1 m away from the table (closed on the
   ground truth's base pose; forward, the simulated world's base would run into the table the
   box came from); both hand triggers: lift mode; the right hand trigger: the lift lowers it.

Measured on the simulator's ground truth: ``ee_tracking_error_mm`` per arm (the EE site in the
lift-top frame against the target the operator meant, at rest after each move: the inverse of
the mapping's retargeting), ``base_travel_m``, ``box_travel_m``, ``box_lowered_mm``,
``box_slip_mm`` (the box against the two EEs' midpoint, from the grip to the end) and
``task_succeeded`` (the box raised, carried within ``CARRY_TOLERANCE_M`` of the base's travel,
lowered, and never slipping beyond ``MAX_SLIP_M``). The private configuration raises the arms'
feedback timeout as ``yor demo hold`` does (``arm_feedback_timeout_s`` in the result).
"""

from __future__ import annotations

import json
import math
import signal
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import zmq
from yor_client.poses import quat_matrix
from yor_client.teleop.mapping import SIDES, TeleopLimits, ee_alignment
from yor_client.teleop.quest import TOPIC, H, QuestFrame, QuestHand, format_quest

from hil_sim import grip_demo as gd
from hil_sim.hold_demo import ARM_FEEDBACK_TIMEOUT_S, arm_timeout_template
from hil_sim.remote_demo import LIFT_GRASP_M, RemoteDemo, _cleanup, _sigterm_raises
from hil_sim.remote_procs import RemoteDemoError, ee_distances, world_t_lift_top

__all__ = ["MitWatch", "ScriptedHeadset", "TeleopResult", "controller_offset", "operator_hand",
           "run_teleop_demo", "teleop_lines"]

HEADSET_HZ: Final[float] = 90.0
LATENCY_EVENTS: Final[int] = 20
LATENCY_STEP_M: Final[float] = 0.005
MOVE_SPEED_MPS: Final[float] = 0.05  # the operator's hands
CARRY_M: Final[float] = 1.0
CARRY_TOLERANCE_M: Final[float] = 0.05
LOWER_S: Final[float] = 1.5  # the lift down at 35 mm/s: ~5 cm
# The arms go home with the lift this far above the grasp's height, then the operator lowers it:
# at the grasp's height the home pose's wrist camera is 26 mm from the box's side wall, and the
# home move's overshoot (~4 deg in J2/J3 at its end, measured) knocked it into the wall (the box
# pushed 6 cm); 5 cm higher it clears by 70 mm, the overshoot by 46 mm.
HOME_ABOVE_GRASP_M: Final[float] = 0.05
LIFT_LEAD_M: Final[float] = 0.002  # the trigger released this far above the wanted height
# The box against the two EEs' midpoint, from the grip to the end: held from above by the jaws'
# friction, it sways in the grip while the base accelerates to 0.25 m/s and stops (20.8 mm
# measured in a run that carried it 1.0 m); a box that drops falls to the floor, tens of cm.
MAX_SLIP_M: Final[float] = 0.04
SETTLE_S: Final[float] = 1.0
AT_TOL_M: Final[float] = 0.004
GRASP_TOL_M: Final[float] = 0.010
HOME_PRESSES: Final[int] = 4
# The controllers at rest, in the app's (Unity) frame: in front of the operator's chest.
REST_POS: Final[dict[str, tuple[float, float, float]]] = {
    "left": (-0.2, 1.1, 0.3), "right": (0.2, 1.1, 0.3)}
IDENTITY_XYZW: Final[tuple[float, float, float, float]] = (0.0, 0.0, 0.0, 1.0)
# What the operator (source ``cli``) resets and enables again if a dropout latched it meanwhile
# (a loaded machine), as the other demos do; the teleop lease is left to the teleop client.
NEED: Final[tuple[str, ...]] = ("arm_left", "arm_right", "gripper_left", "gripper_right")


def controller_offset(side: str, ee0_quat_wxyz: Any, delta_lift_top: Any
                      ) -> tuple[float, float, float]:
    """The controller displacement (Unity frame, orientation unchanged) that moves ``side``'s EE,
    whose clutch engaged with orientation ``ee0_quat_wxyz``, by ``delta_lift_top`` (m, lift-top
    frame): the inverse of the retargeting (EE0 A) H^-1 (C0^-1 C) H A^-1 (A the mapping's
    :func:`~yor_client.teleop.mapping.ee_alignment`) for a pure translation d of the controller
    (right-handed), whose EE displacement is R_ee0 A H^-1 d, so d = H A^T R_ee0^T delta; Unity's
    z is the right-handed one negated."""
    r = quat_matrix(np.asarray(ee0_quat_wxyz, dtype=np.float64)) @ ee_alignment(side)[:3, :3]
    d = H @ r.T @ np.asarray(delta_lift_top, dtype=np.float64)
    return (float(d[0]), float(d[1]), float(-d[2]))


def operator_hand(side: str, offset: tuple[float, float, float] = (0.0, 0.0, 0.0), **kw: Any
          ) -> QuestHand:
    base = REST_POS[side]
    fields: dict[str, Any] = dict(primary=False, secondary=False, menu=False, stick_click=False,
                                  index_trigger=0.0, hand_trigger=0.0, stick_x=0.0, stick_y=0.0,
                                  position_m=tuple(b + o for b, o in zip(base, offset,
                                                                         strict=True)),
                                  quat_xyzw=IDENTITY_XYZW)
    fields.update(kw)
    return QuestHand(**fields)


class ScriptedHeadset:
    """YOR's Quest app, scripted: a ZeroMQ PUB on 127.0.0.1 sending the current frame as the
    app's text at ``rate_hz``; :meth:`set` changes it and publishes at once (the event's time)."""

    def __init__(self, rate_hz: float = HEADSET_HZ) -> None:
        self.sock: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.PUB)
        self.port: int = int(self.sock.bind_to_random_port("tcp://127.0.0.1"))
        self.period_s = 1.0 / rate_hz
        self.lock = threading.Lock()
        self.frame = QuestFrame(left=operator_hand("left"), right=operator_hand("right"))
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="headset", daemon=True)
        self._thread.start()

    def _publish(self) -> None:
        self.sock.send_multipart([TOPIC, format_quest(self.frame).encode()])
        self.sent += 1

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            with self.lock:
                self._publish()

    def set(self, left: QuestHand | None = None, right: QuestHand | None = None) -> float:
        with self.lock:
            self.frame = QuestFrame(left=left or self.frame.left,
                                    right=right or self.frame.right)
            t = time.monotonic()
            self._publish()
        return t

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close(linger=0)


# What of a joint's MIT frame carries the arm's response to a new target: the raw position,
# velocity and torque fields (q_u, qd_u, tau_u). The torque field carries the reference's
# acceleration (the controller's inertial feed-forward), which moves on the tick a plan starts,
# while its jerk-limited velocity and position cross a field's step ~15-20 ms later.
MitRef = tuple[int, int, int]


def mit_response(data: bytes) -> MitRef:
    """The (q_u, qd_u, tau_u) fields of an MIT frame's 8 bytes."""
    from yor_host.hal.piper_frames import unpack_mit

    q_u, qd_u, _kp, _kd, tau_u, _crc = unpack_mit(data)
    return q_u, qd_u, tau_u


class MitWatch:
    """MIT frames of one arm as they appear (``feed``: time, joint index, :data:`MitRef`):
    whether they are steady, and the first that changed after an instant."""

    def __init__(self, keep: int = 3000) -> None:
        self.keep = keep
        self.frames: list[tuple[float, int, MitRef]] = []
        self.cond = threading.Condition()

    def feed(self, t: float, joint: int, ref: MitRef) -> None:
        with self.cond:
            self.frames.append((t, joint, ref))
            del self.frames[:-self.keep]
            self.cond.notify_all()

    def steady(self, since: float, joints: int = 6) -> dict[int, MitRef] | None:
        """Each joint's reference when every frame since ``since`` carried the same one."""
        with self.cond:
            recent = [f for f in self.frames if f[0] >= since]
        seen: dict[int, set[MitRef]] = {}
        for _t, j, ref in recent:
            seen.setdefault(j, set()).add(ref)
        if len(seen) < joints or any(len(v) != 1 for v in seen.values()):
            return None
        return {j: next(iter(v)) for j, v in seen.items()}

    def wait_steady(self, window_s: float = 0.25, timeout_s: float = 5.0,
                    poll_s: float = 0.3) -> dict[int, MitRef] | None:
        """The references once the last ``window_s`` of frames are steady (polled every
        ``poll_s``); None if they are not within ``timeout_s``."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            time.sleep(poll_s)
            steady = self.steady(time.monotonic() - window_s)
            if steady is not None:
                return steady
        return None

    def first_change(self, after: float, steady: dict[int, MitRef],
                     timeout_s: float) -> float | None:
        end = time.monotonic() + timeout_s
        with self.cond:
            while time.monotonic() < end:
                for t, j, ref in self.frames[-200:]:
                    if t > after and ref != steady.get(j):
                        return t
                self.cond.wait(0.005)
        return None


@contextmanager
def mit_tap(url: str) -> Iterator[MitWatch]:
    """A second socketcand client on an arm's bus (it sees every frame the runtime sends there)
    feeding a :class:`MitWatch` with the MIT frames, stamped on arrival."""
    from yor_host.hal.canbus import open_bus
    from yor_host.hal.piper_frames import ID_MIT_CTRL

    watch = MitWatch()
    bus = open_bus(url)
    ids = {arb: i for i, arb in enumerate(ID_MIT_CTRL)}
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            try:
                msg = bus.recv(0.1)
            except Exception:  # the channel went away
                return
            if msg is None:
                continue
            j = ids.get(msg.arbitration_id)
            if j is not None:
                watch.feed(time.monotonic(), j, mit_response(bytes(msg.data)))

    thread = threading.Thread(target=run, name="mit-tap", daemon=True)
    thread.start()
    try:
        yield watch
    finally:
        stop.set()
        thread.join(2.0)
        bus.shutdown()


@dataclass
class TeleopResult:
    ok: bool = False
    task_succeeded: bool = False
    seed: int = 0
    arm_feedback_timeout_s: float = ARM_FEEDBACK_TIMEOUT_S
    teleop_latency_ms: dict[str, float] = field(default_factory=dict)
    teleop_latency_p50_ms: float | None = None
    teleop_latency_p99_ms: float | None = None
    latency_events: int = 0
    latency_missed: int = 0
    ee_tracking_error_mm: dict[str, float] = field(default_factory=dict)
    ee_tracking_error_by_pose_mm: dict[str, dict[str, float]] = field(default_factory=dict)
    box_raised_mm: float = 0.0
    base_travel_m: float = 0.0
    box_travel_m: float = 0.0
    box_lowered_mm: float = 0.0
    lift_lowered_mm: float = 0.0
    box_slip_mm: float = 0.0
    teleop: dict[str, Any] = field(default_factory=dict)
    headset_frames: int = 0
    wall_time_s: float = 0.0
    workdir: str = ""
    errors: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _ms(xs: list[float]) -> dict[str, float]:
    s = sorted(x * 1000.0 for x in xs)
    if not s:
        return {}
    p99 = s[min(len(s) - 1, math.ceil(0.99 * len(s)) - 1)]
    return {"n": len(s), "p50": round(statistics.median(s), 2), "p99": round(p99, 2),
            "max": round(s[-1], 2)}


class TeleopDemo(RemoteDemo):
    """The demo (module docstring), on :class:`hil_sim.remote_demo.RemoteDemo`'s processes."""

    def __init__(self, workdir: Path, say: Callable[[str], None], seed: int = 0) -> None:
        # The arms' feedback timeout raised as in `yor demo hold` (hil_sim.hold_demo), and the
        # jaws' opening (the index trigger released) at the grip demo's approach opening: the
        # shipped full opening (1.2 rad) swings the moving jaw onto the box's wall.
        template = arm_timeout_template(workdir)
        text = template.read_text()
        old = "gripper_open_rad = 1.2"
        if old not in text:
            raise RemoteDemoError(f"the shipped robot.toml has no {old!r} to change")
        template.write_text(text.replace(old, f"gripper_open_rad = {gd.OPEN_RAD!r}", 1))
        super().__init__(workdir, say, seed, template)
        self.tele = TeleopResult(seed=seed)
        self.headset: ScriptedHeadset | None = None
        self.offsets: dict[str, tuple[float, float, float]] = {s: (0.0, 0.0, 0.0) for s in SIDES}
        self.ee0: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.limits = TeleopLimits()
        self._trigger: dict[str, float] = {s: 0.0 for s in SIDES}

    # -- the operator's hands ----------------------------------------------------------------
    def _hands(self, **per_side: dict[str, Any]) -> tuple[QuestHand, QuestHand]:
        return (operator_hand("left", self.offsets["left"], **per_side.get("left", {})),
                operator_hand("right", self.offsets["right"], **per_side.get("right", {})))

    def _show(self, **per_side: dict[str, Any]) -> float:
        assert self.headset is not None
        left, right = self._hands(**per_side)
        return self.headset.set(left, right)

    def _press(self, button: str, sides: tuple[str, ...] = SIDES) -> None:
        """A press of ``button`` on each of ``sides`` (held 0.2 s, then released)."""
        self._show(**{s: {button: True} for s in sides})
        time.sleep(0.2)
        self._show()
        time.sleep(0.2)

    def _move_to(self, c: Any, targets: dict[str, list[float]], what: str,
                 tol_m: float = AT_TOL_M) -> None:
        """Both hands moved (straight, at MOVE_SPEED_MPS) so each EE goes to its target in the
        lift-top frame; waits for the measured EEs there and records the error on the truth."""
        start = dict(self.offsets)
        goal = {s: controller_offset(s, self.ee0[s][1], np.asarray(targets[s]) - self.ee0[s][0])
                for s in SIDES}
        dist = max(float(np.linalg.norm(np.subtract(goal[s], start[s]))) for s in SIDES)
        n = max(1, math.ceil(dist / MOVE_SPEED_MPS * HEADSET_HZ))
        trig = {s: {"index_trigger": self._trigger[s]} for s in SIDES}
        for k in range(1, n + 1):
            f = k / n
            for s in SIDES:
                (a0, a1, a2), (b0, b1, b2) = start[s], goal[s]
                self.offsets[s] = (a0 + f * (b0 - a0), a1 + f * (b1 - a1), a2 + f * (b2 - a2))
            self._show(**trig)
            time.sleep(1.0 / HEADSET_HZ)
            self._check()

        def at(st: Any) -> bool:
            return all(s in st.arms and float(np.linalg.norm(np.asarray(st.arms[s].ee_pos)
                                                             - targets[s])) < tol_m
                       for s in SIDES)

        self._wait(c, at, 30.0, f"both EEs at {what}", need=NEED,
                   describe=lambda st: ee_distances(st, targets))
        time.sleep(SETTLE_S)
        assert self.truth is not None
        tr = self.truth.next()
        err = {s: float(np.linalg.norm(np.asarray(tr.ee_lift_top[s][:3]) - targets[s])) * 1000.0
               for s in SIDES}
        self.tele.ee_tracking_error_by_pose_mm[what] = err
        self.say(f"EEs at {what}: tracking error on the simulator's EE sites left "
                 f"{err['left']:.2f} mm, right {err['right']:.2f} mm")

    # -- the run -------------------------------------------------------------------------------
    def run_teleop(self) -> TeleopResult:
        r = self.tele
        t0 = time.monotonic()
        try:
            self.start_sim(sensors=False)
            self.start_supervise()
            from yor_client.client import RobotClient

            from hil_sim.remote_procs import acquire
            from yor_host.runtime.endpoints import read_sim_endpoints

            with RobotClient("127.0.0.1", ports=self.ports, timeout_s=2.0) as c:
                self.enable_all(c)
                self.keeper = acquire(c, ["lift"], 5.0)
                self.lift_target_m = LIFT_GRASP_M + HOME_ABOVE_GRASP_M
                self.step_lift(c)
                self.keeper.stop()
                self.keeper = None
                c.release()
                self.headset = ScriptedHeadset()
                self.procs.start("teleop", self._yor(
                    "teleop", "quest", "--host", "127.0.0.1", "--port", str(self.headset.port),
                    "--robot", "127.0.0.1", "--lease-timeout", "0.5", "--json"), self.env,
                    stdout_pipe=True)
                urls = read_sim_endpoints(self.endpoints_file)
                with mit_tap(urls.arm_buses["left"]) as watch:
                    self._task(c, watch)
            r.ok = not r.errors
        except Exception as e:  # reported; the processes are stopped below
            r.errors.append(f"{type(e).__name__}: {e}")
        finally:
            self._stop_teleop()  # its report (refusals, rates) also when the task failed
            if self.headset is not None:
                r.headset_frames = self.headset.sent
                self.headset.close()
            r.wall_time_s = time.monotonic() - t0
            self.close()
        self._judge()
        return r

    def _stop_teleop(self) -> None:
        p = self.procs.procs.get("teleop")
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGINT)
        try:
            out, _ = p.communicate(timeout=10.0)
        except Exception:
            return
        for line in reversed((out or "").splitlines()):
            if line.startswith("{"):
                self.tele.teleop = json.loads(line)
                break

    def _task(self, c: Any, watch: MitWatch) -> None:
        r = self.tele
        assert self.truth is not None
        time.sleep(1.0)  # the teleop client connected, its lease taken
        self.procs.check("teleop")
        home = {s: list(self.limits.home_pos_m[s]) for s in SIDES}

        def at_home(st: Any) -> bool:
            return all(s in st.arms and float(np.linalg.norm(
                np.asarray(st.arms[s].ee_pos) - home[s])) < AT_TOL_M for s in SIDES)

        # Pressed again until the arms go: a press before the teleop client has subscribed
        # (ZeroMQ drops what a PUB sends before a SUB is connected) or took its lease is lost.
        for attempt in range(1, HOME_PRESSES + 1):
            self.say(f"operator: Y and B (both arms home), press {attempt}")
            self._press("secondary")
            try:
                self._wait(c, at_home, 15.0, "both arms at their teleop home", need=NEED,
                           resend=lambda: self._press("secondary"))
                break
            except RemoteDemoError:
                if attempt == HOME_PRESSES:
                    raise
        time.sleep(SETTLE_S)
        self._lift_down_to(c, LIFT_GRASP_M)
        st = c.latest
        self.ee0 = {s: (np.asarray(st.arms[s].ee_pos), np.asarray(st.arms[s].ee_quat))
                    for s in SIDES}
        self.say("operator: X and A (both clutches)")
        self._press("primary")
        self._latency(watch)
        # The box, relative to the lift top (the grip demo's grasp, the lift at its height).
        tr = self.world_lift_at_rest()
        box = {"lt": np.linalg.inv(world_t_lift_top(tr)) @ np.array([*tr.box_pos_m, 1.0])}
        self.say(f"box at {np.round(tr.box_pos_m, 3).tolist()} in the world, "
                 f"{np.round(box['lt'][:3], 3).tolist()} from the lift top; base at "
                 f"{np.round(tr.base_pose, 3).tolist()} (x, y m, yaw rad)")

        def targets(dz: float) -> dict[str, list[float]]:
            b = box["lt"]
            return {s: [float(b[0]), (1.0 if s == "left" else -1.0)
                        * (gd.WALL_Y_M + gd.GRASP_OUTWARD_M) + float(b[1]),
                        float(b[2]) + gd.WALL_TOP_M - gd.GRASP_DEPTH_M + dz] for s in SIDES}

        # Up first, then over: on a straight line from the home pose the open jaws' tips cross
        # the walls' top edges a millimetre above them and drag the box along.
        pre = targets(gd.PREGRASP_HEIGHT_M)
        self._move_to(c, {s: [float(self.ee0[s][0][0]), float(self.ee0[s][0][1]), pre[s][2]]
                          for s in SIDES}, "above the walls")
        self._move_to(c, pre, "the pre-grasp")
        # The operator looks again before going down: a box nudged on the way (a jaw brushing
        # a wall) is followed, so the jaws straddle the walls where they are now.
        for _ in range(2):
            tr = self.truth.next()
            now_lt = np.linalg.inv(world_t_lift_top(tr)) @ np.array([*tr.box_pos_m, 1.0])
            if float(np.linalg.norm(now_lt[:3] - box["lt"][:3])) < 0.003:
                break
            box["lt"] = now_lt
            self._move_to(c, targets(gd.PREGRASP_HEIGHT_M), "the pre-grasp again")
        # The open jaws (the teleop's full opening) may touch the wall on the way down: the
        # operator closes them within a centimetre of the grasp.
        self._move_to(c, targets(0.0), "the grasp", tol_m=GRASP_TOL_M)
        self.say("operator: both index triggers (the jaws close)")
        self._trigger = {s: 1.0 for s in SIDES}
        self._show(**{s: {"index_trigger": 1.0} for s in SIDES})
        time.sleep(1.5)
        z0 = float(self.truth.next().box_pos_m[2])
        with self.truth.record() as buf:
            self._move_to(c, targets(gd.LIFT_HEIGHT_M), "raised")
            raised = float(self.truth.next().box_pos_m[2])
            r.box_raised_mm = (raised - z0) * 1000.0
            self._carry(c)
            self._lower(c)
        self._measure(buf, z0)

    def _latency(self, watch: MitWatch) -> None:
        r = self.tele
        lat: list[float] = []
        missed = 0
        trig = {s: {"index_trigger": self._trigger[s]} for s in SIDES}
        for k in range(LATENCY_EVENTS):
            self._check()
            steady = watch.wait_steady()
            if steady is None:
                missed += 1
                continue
            dz = LATENCY_STEP_M if k % 2 == 0 else 0.0
            base = self.offsets["left"]
            self.offsets["left"] = (base[0], base[1] + (dz if dz else -LATENCY_STEP_M), base[2])
            t_event = self._show(**trig)
            t_frame = watch.first_change(t_event, steady, 1.0)
            if t_frame is None:
                missed += 1
            else:
                lat.append(t_frame - t_event)
        r.teleop_latency_ms = _ms(lat)
        r.teleop_latency_p50_ms = r.teleop_latency_ms.get("p50")
        r.teleop_latency_p99_ms = r.teleop_latency_ms.get("p99")
        r.latency_events, r.latency_missed = len(lat), missed
        self.say(f"teleop latency (headset event -> MIT frame on the left arm's bus): "
                 f"{r.teleop_latency_ms}, {missed} missed")
        # Back where the clutch engaged (the EE at its home again).
        self.offsets["left"] = (0.0, 0.0, 0.0)
        self._show(**trig)
        time.sleep(SETTLE_S)

    def _carry(self, c: Any) -> None:
        assert self.truth is not None
        self.say("operator: right thumbstick back (the base carries the box 1 m)")
        x0 = np.asarray(self.truth.next().base_pose[:2])
        trig = {s: {"index_trigger": 1.0} for s in SIDES}
        end = time.monotonic() + 30.0
        while True:
            self._check()
            st = c.latest
            if st is not None and st.subsystems["base"].state != "enabled":
                # A dropout (a loaded machine): the operator resets and enables it again.
                self.say(f"the base is {st.subsystems['base'].state}: enabling it again")
                self.enable_all(c, ["base"])
            moved = float(np.linalg.norm(np.asarray(self.truth.next().base_pose[:2]) - x0))
            # Slower for the last 10 cm (the operator eases off).
            stick = -1.0 if moved < CARRY_M - 0.10 else -0.3
            if moved >= CARRY_M - 0.01 or time.monotonic() > end:
                break
            self._show(left=trig["left"], right={**trig["right"], "stick_y": stick})
            time.sleep(1.0 / HEADSET_HZ)
        self._show(**trig)
        time.sleep(SETTLE_S)

    def _lift_mode(self, trig: dict[str, dict[str, Any]]) -> None:
        """Both hand triggers pressed together and released: base <-> lift mode."""
        self._show(**{s: {**trig[s], "hand_trigger": 1.0} for s in SIDES})
        time.sleep(0.2)
        self._show(**trig)
        time.sleep(0.2)

    def _lift_down_to(self, c: Any, height_m: float) -> None:
        """Lift mode; the right hand trigger held until the measured lift is at ``height_m``
        (released ``LIFT_LEAD_M`` early: it stops within that); base mode again."""
        trig = {s: {"index_trigger": self._trigger[s]} for s in SIDES}
        self.say(f"operator: both hand triggers (lift mode), the right one until the lift is at "
                 f"{height_m:.3f} m, both again (base mode)")
        self._lift_mode(trig)
        end = time.monotonic() + 30.0
        while True:
            st = c.latest
            if st is not None and st.lift is not None and (
                    st.lift.height_m <= height_m + LIFT_LEAD_M):
                break
            if time.monotonic() > end:
                raise RemoteDemoError(f"timed out after 30 s lowering the lift to {height_m} m")
            self._show(left=trig["left"], right={**trig["right"], "hand_trigger": 1.0})
            time.sleep(1.0 / HEADSET_HZ)
            self._check()
        self._show(**trig)
        time.sleep(SETTLE_S)
        self._lift_mode(trig)

    def _lower(self, c: Any) -> None:
        # The operator sees the lift enabled first (a dropout on a loaded machine: reset, enable).
        self._wait(c, lambda st: st.subsystems["lift"].state == "enabled", 30.0,
                   "the lift enabled", need=("lift",))
        assert self.truth is not None
        h0 = float(self.truth.next().lift_height_m)
        self.say("operator: both hand triggers (lift mode), then the right one (lift down)")
        trig = {s: {"index_trigger": 1.0} for s in SIDES}
        both = {s: {"index_trigger": 1.0, "hand_trigger": 1.0} for s in SIDES}
        self._show(**both)
        time.sleep(0.2)
        self._show(**trig)
        time.sleep(0.2)
        end = time.monotonic() + LOWER_S
        while time.monotonic() < end:
            self._show(left=trig["left"], right={"index_trigger": 1.0, "hand_trigger": 1.0})
            time.sleep(1.0 / HEADSET_HZ)
        self._show(**trig)
        time.sleep(SETTLE_S)
        self.tele.lift_lowered_mm = (h0 - float(self.truth.next().lift_height_m)) * 1000.0

    def _measure(self, buf: list[tuple[float, Any]], z0: float) -> None:
        r = self.tele
        if len(buf) < 2:
            raise RemoteDemoError("no ground truth recorded during the carry")
        first, last = buf[0][1], buf[-1][1]

        def rel(t: Any) -> np.ndarray:
            mid = 0.5 * (np.asarray(t.ee_world["left"][:3]) + np.asarray(t.ee_world["right"][:3]))
            out: np.ndarray = np.asarray(t.box_pos_m) - mid
            return out

        rel0 = rel(first)
        r.box_slip_mm = max(float(np.linalg.norm(rel(t) - rel0)) for _, t in buf) * 1000.0
        b0, b1 = np.asarray(first.base_pose[:2]), np.asarray(last.base_pose[:2])
        r.base_travel_m = float(np.linalg.norm(b1 - b0))
        r.box_travel_m = float(np.linalg.norm(np.asarray(last.box_pos_m[:2])
                                              - np.asarray(first.box_pos_m[:2])))
        top = max(float(t.box_pos_m[2]) for _, t in buf)
        r.box_lowered_mm = (top - float(last.box_pos_m[2])) * 1000.0
        self.say(f"carried: base {r.base_travel_m:.3f} m, box {r.box_travel_m:.3f} m, lowered "
                 f"{r.box_lowered_mm:.1f} mm, slip at most {r.box_slip_mm:.1f} mm")

    def _judge(self) -> None:
        r = self.tele
        errs = [e for pose in r.ee_tracking_error_by_pose_mm.values() for e in pose.values()]
        if r.ee_tracking_error_by_pose_mm:
            r.ee_tracking_error_mm = {s: max(p[s] for p in r.ee_tracking_error_by_pose_mm.values())
                                      for s in SIDES}
        checks = [
            (r.box_raised_mm >= gd.MIN_GAIN_M * 1000.0 * 0.5,
             f"box raised {r.box_raised_mm:.1f} mm (at least {gd.MIN_GAIN_M * 500:.0f} mm)"),
            (abs(r.box_travel_m - CARRY_M) <= CARRY_TOLERANCE_M,
             f"box carried {r.box_travel_m:.3f} m ({CARRY_M:g} +- {CARRY_TOLERANCE_M:g} m)"),
            (r.box_lowered_mm >= 20.0 and r.lift_lowered_mm >= 20.0,
             f"box lowered {r.box_lowered_mm:.1f} mm, the lift {r.lift_lowered_mm:.1f} mm (at "
             "least 20 each)"),
            (r.box_slip_mm <= MAX_SLIP_M * 1000.0,
             f"box slipped {r.box_slip_mm:.1f} mm (at most {MAX_SLIP_M * 1000:.0f})"),
        ]
        r.problems += [text for ok, text in checks if not ok]
        r.task_succeeded = r.ok and bool(errs) and all(ok for ok, _ in checks)


def run_teleop_demo(say: Callable[[str], None] = lambda s: None, seed: int = 0,
                    keep: bool = False) -> TeleopResult:
    wd = Path(tempfile.mkdtemp(prefix="yor-teleop-"))
    demo = TeleopDemo(wd, say, seed)
    try:
        with _sigterm_raises():
            r = demo.run_teleop()
    finally:
        demo.close()
    _cleanup(r, wd, keep=keep)  # type: ignore[arg-type]
    return r


def teleop_lines(obj: dict[str, Any]) -> list[str]:
    lat = obj["teleop_latency_ms"]
    lines = [f"teleoperated task: {'succeeded' if obj['task_succeeded'] else 'FAILED'}",
             f"  latency headset -> MIT frame: p50 {lat.get('p50')} ms, p99 {lat.get('p99')} "
             f"ms over {obj['latency_events']} events ({obj['latency_missed']} missed)",
             "  EE tracking error (max over poses): " + ", ".join(
                 f"{s} {v:.2f} mm" for s, v in obj["ee_tracking_error_mm"].items()),
             f"  box raised {obj['box_raised_mm']:.1f} mm, carried {obj['box_travel_m']:.3f} m "
             f"(base {obj['base_travel_m']:.3f} m), lowered {obj['box_lowered_mm']:.1f} mm, "
             f"slip {obj['box_slip_mm']:.1f} mm"]
    lines += [f"error: {e}" for e in obj["errors"]] + [f"problem: {p}" for p in obj["problems"]]
    return lines

