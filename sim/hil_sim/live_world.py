"""`yor sim`'s one simulated robot: base, lift, arms and grippers coupled every tick in real time.

The emulated devices stay what they are (the SPARKs on the
:class:`hil_sim.swerve_plant.SwervePlant`, the Pico's firmware on its lift plant in the
MicroPython process, the PiPERs in the MuJoCo :class:`hil_sim.piper.world.ArmWorld`, the
Dynamixels on their pty); :class:`LiveWorld` makes them one robot. Every step (1 ms of the
wall clock, :class:`LiveWorldThread`; a longer one in slices of 1 ms):

1. the base's controllers and plant run up to now (:meth:`EmulatedBase.step`);
2. the ArmWorld's planar base joints follow the plant's true pose: their stiff position servos
   (``base_x``/``base_y``/``base_yaw`` in yor.xml) get the plant's pose plus its velocity times the
   servo's kv/kp (a velocity feed-forward: no lag while the base moves steadily); the lift's
   servo follows the emulated Pico's plant travel the same way (read from the truth file the
   firmware's simulated hardware writes every 20 ms, ``YOR_SIM_TRUTH_PATH``). The first reading
   of each puts the MuJoCo joint there at once;
3. the grippers' servos drive the MuJoCo jaws (:class:`hil_sim.jaw_coupling.JawCoupling`: jaw
   torque from the servo's control table; a jaw stalled on the box is the servo's object);
4. the arms' controllers and the physics run up to now (:meth:`EmulatedArms.step`);
5. every 10 ms a ground-truth snapshot (:class:`hil_sim.truth.Truth`) is taken and published.

The box is put on the table in front of the robot's start (``BOX_POS``: where the grip demo
grasps it, :mod:`hil_sim.grip_demo`), so a client can grasp it with both grippers and raise it.

:class:`SensorFeed` is the robot's sensors as the runtime sees them: the simulated SLAM
(:mod:`hil_sim.slam_sim`, 120 Hz, the navigation demos' noise model) on the plant's true pose and
the depth camera (:mod:`hil_sim.depth_camera`, the navigation demos' 96 x 54 rays, 10 Hz) in a
:class:`hil_sim.nav_world.NavWorld` (the room, the box where it is, the tally obstacles or none),
the camera moving with the base and the lift; sent as sensor source ``"sim"`` to the running
`yor supervise` through ``RobotClient.send_slam`` / ``send_cloud``. It retries quietly until the
runtime answers and keeps running when it goes away (a new socket per connection: nothing stale
is delivered to a runtime that comes back). The obstacles exist only for the camera (and the
runtime's navigation): neither the base plant nor the MuJoCo world collides with them.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np

from hil_sim.grip_demo import BOX_POS
from hil_sim.jaw_coupling import SIDES, JawCoupling
from hil_sim.piper.bus import EmulatedArms
from hil_sim.realtime import RealTimeStepper
from hil_sim.spark.base import EmulatedBase
from hil_sim.truth import Truth

TRUTH_PERIOD_S = 0.01  # 100 Hz
SAMPLE_PERIOD_S = 0.002  # the sensors' view of the world: 500 Hz
LIFT_READ_PERIOD_S = 0.01  # the Pico's truth file (rewritten every 20 ms)
PERIOD_S = 0.001  # one step per millisecond of the wall clock
SLICE_S = 0.001  # the longest step of base, coupling and arms together
LIFT_BIAS_TAU_S = 0.2  # the lift servo's integral term (its sag under load, a few mm)
LIFT_BIAS_MAX_M = 0.01
MAX_LAG_S = 0.05


@dataclass(frozen=True)
class LiftReading:
    """The lift plant's state as the emulated Pico reports it."""

    position_m: float  # travel from the bottom end stop
    velocity_mps: float
    duty_frac: float  # signed motor duty, 0 with the bridge disabled


class LiftSource(Protocol):
    def read(self) -> LiftReading | None: ...


class PicoTruthFile:
    """The emulated Pico's plant truth: the JSON file its simulated hardware (``hil_sim/mp/
    simhw.py``) writes atomically at ``YOR_SIM_TRUTH_PATH``. ``read`` parses it only when it
    changed; None until it first exists."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._stamp: int | None = None
        self._last: LiftReading | None = None
        self.errors = 0

    def read(self) -> LiftReading | None:
        try:
            stamp = os.stat(self.path).st_mtime_ns
            if stamp == self._stamp:
                return self._last
            body = json.loads(self.path.read_text())
            self._last = LiftReading(float(body["position_m"]), float(body["velocity_mps"]),
                                     float(body["duty_frac"]))
            self._stamp = stamp
        except FileNotFoundError:
            pass
        except (OSError, ValueError, KeyError, TypeError):
            self.errors += 1
        return self._last


@dataclass(frozen=True)
class WorldSample:
    """What the sensors need of the world at one instant (taken every step)."""

    t_sim: float  # the world's simulated time [s]
    t_wall: float  # time.monotonic() when taken
    x_m: float
    y_m: float
    yaw_rad: float
    lift_m: float  # the lift plant's travel
    box_qpos: tuple[float, ...]  # the box's free joint: x, y, z, qw, qx, qy, qz


def _quat(mat: Any) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(mat, dtype=np.float64).reshape(-1))
    return [float(v) for v in q]


class LiveWorld:
    """The coupled robot, with explicit time (``step(now_s)``); see the module docstring.

    ``lift``: where the lift plant's travel comes from (None: the MuJoCo lift stays where it is).
    ``publish``: called with every ground-truth snapshot (in this world's thread).
    ``box_pos``: where the box is put on the table (None: where the scene has it), turned by
    ``box_yaw_rad`` about the vertical.
    """

    def __init__(self, base: EmulatedBase, arms: EmulatedArms, jaws: JawCoupling,
                 lift: LiftSource | None = None, *,
                 publish: Callable[[Truth], None] | None = None,
                 box_pos: Sequence[float] | None = BOX_POS,
                 box_yaw_rad: float = 0.0,
                 clock: Callable[[], float] = time.monotonic,
                 step_base: bool = True) -> None:
        self.base = base
        # The plant's pose at the last step's end and the one this step goes to (step_base
        # False): (t from, t to, (x, y, yaw unwrapped)).
        self._base_from: tuple[float, float, float] | None = None
        self._base_to: tuple[float, float, tuple[float, float, float]] | None = None
        # False: the base (its SPARKs and plant) is stepped by a thread of its own
        # (EmulatedBaseThread, ``yor sim``): its status frames then keep their real-time rates
        # even when the arms' physics falls behind; this world only reads the plant's pose.
        self.step_base = step_base
        self.arms = arms
        self.jaws = jaws
        self.lift = lift
        self.publish = publish
        self.clock = clock
        self.overruns: Callable[[], int] = lambda: 0
        """How often the real-time runner slipped (set by :class:`LiveWorldThread`)."""
        w = arms.world
        m, d = w.model, w.data

        def named(kind: mujoco.mjtObj, name: str) -> int:
            i = int(mujoco.mj_name2id(m, kind, name))
            if i < 0:
                raise ValueError(f"the world has no {kind.name} {name!r}")
            return i

        self._base_qpos = [int(m.jnt_qposadr[named(mujoco.mjtObj.mjOBJ_JOINT, j)])
                           for j in ("base_x", "base_y", "base_yaw")]
        self._base_dof = [int(m.jnt_dofadr[named(mujoco.mjtObj.mjOBJ_JOINT, j)])
                          for j in ("base_x", "base_y", "base_yaw")]
        self._base_act = [named(mujoco.mjtObj.mjOBJ_ACTUATOR, a)
                          for a in ("base_x", "base_y", "base_yaw")]
        self._lift_act = named(mujoco.mjtObj.mjOBJ_ACTUATOR, "lift")
        # A position servo: force = kp (ctrl - q) - kv qdot, so ctrl = q* + (kv / kp) qdot* tracks
        # a target moving at qdot* without lag.
        self._base_lead_s = [-float(m.actuator_biasprm[a][2]) / float(m.actuator_gainprm[a][0])
                             for a in self._base_act]
        self._lift_lead_s = (-float(m.actuator_biasprm[self._lift_act][2])
                             / float(m.actuator_gainprm[self._lift_act][0]))
        box_j = named(mujoco.mjtObj.mjOBJ_JOINT, "box")
        self._box_qpos = int(m.jnt_qposadr[box_j])
        self._box_dof = int(m.jnt_dofadr[box_j])
        self._box_body = named(mujoco.mjtObj.mjOBJ_BODY, "box")
        self._ee_site = {s: named(mujoco.mjtObj.mjOBJ_SITE, f"{s}_ee") for s in SIDES}
        self._top_site = named(mujoco.mjtObj.mjOBJ_SITE, "lift_top")
        self._wheel_radius_m = 0.5 * base.plant.params.wheel_diameter_m
        with arms.lock:
            if box_pos is not None:
                b = self._box_qpos
                d.qpos[b:b + 3] = [float(v) for v in box_pos]
                half = 0.5 * box_yaw_rad
                d.qpos[b + 3:b + 7] = (math.cos(half), 0.0, 0.0, math.sin(half))
                d.qvel[self._box_dof:self._box_dof + 6] = 0.0
            self._place_base()
            mujoco.mj_forward(m, d)
        self._lift_placed = False
        self._lift_bias = 0.0
        self.lift_reading: LiftReading | None = None
        self._next_lift = -math.inf
        self._next_truth = -math.inf
        self._next_sample = -math.inf
        self.latest: Truth | None = None
        self.sample: WorldSample | None = None
        self.truths = 0

    # -- time ------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        if not self.step_base:
            return self.arms.time_s
        return min(self.base.time_s, self.arms.time_s)

    def step(self, now_s: float) -> None:
        """Run the base, the coupling and the arms' world up to ``now_s`` (see the module
        docstring), in slices of at most ``SLICE_S``: a catch-up after the thread was held up
        still serves the SPARKs' frames every simulated millisecond, not once at its end."""
        t = self.time_s
        if not self.step_base:  # the plant runs on its own thread: its pose is taken now, and
            # a catch-up's slices get it interpolated from the last one (a stiff servo handed
            # the whole jump in its first slice would yank the MuJoCo base, and what it holds)
            plant = self.base.plant
            x, y, _ = plant.pose
            self._base_to = (t, now_s, (x, y, plant.yaw_unwrapped_rad))
        while now_s - t > SLICE_S + 1e-9:
            t += SLICE_S
            self._step(t)
        self._step(now_s)
        self._base_from = self._base_to[2] if self._base_to is not None else None

    def _step(self, now_s: float) -> None:
        if self.step_base:
            self.base.step(now_s)
        arms = self.arms
        with arms.lock:
            self._follow_base(now_s)
            if self.lift is not None and now_s >= self._next_lift:
                self._next_lift = now_s + LIFT_READ_PERIOD_S
                r = self.lift.read()
                if r is not None:
                    self.lift_reading = r
                    self._follow_lift(r)
            self.jaws.update()
        arms.step(now_s)
        fresh: Truth | None = None
        with arms.lock:
            t = arms.time_s
            wall = self.clock()
            if t >= self._next_sample:  # for the sensors (the SLAM interpolates between them)
                self._next_sample = t + SAMPLE_PERIOD_S
                pose = self.base.plant.pose
                b = self._box_qpos
                r = self.lift_reading
                self.sample = WorldSample(
                    t, wall, pose.x_m, pose.y_m, pose.yaw_rad,
                    r.position_m if r is not None else arms.world.lift_travel_m,
                    tuple(arms.world.data.qpos[b:b + 7].tolist()))
            if wall >= self._next_truth:  # 100 Hz of the wall clock, even if the world slips
                self._next_truth = max(self._next_truth + TRUTH_PERIOD_S, wall - TRUTH_PERIOD_S)
                truth = self.truth()
                self.latest = truth
                self.truths += 1
                fresh = truth
        if fresh is not None and self.publish is not None:
            self.publish(fresh)  # outside the lock: the socket never holds up the arms

    # -- coupling --------------------------------------------------------------------------
    def _place_base(self) -> None:
        """The MuJoCo base at the plant's pose, with its velocity (set-up)."""
        d = self.arms.world.data
        plant = self.base.plant
        x, y, _ = plant.pose
        tw = plant.twist_world
        for qa, da, v, qd in zip(self._base_qpos, self._base_dof,
                                 (x, y, plant.yaw_unwrapped_rad), tw, strict=True):
            d.qpos[qa] = v
            d.qvel[da] = qd
        self._follow_base()

    def _follow_base(self, t_s: float | None = None) -> None:
        d = self.arms.world.data
        plant = self.base.plant
        tw = plant.twist_world
        to = self._base_to
        if t_s is not None and to is not None and self._base_from is not None and to[1] > to[0]:
            f = min(1.0, max(0.0, (t_s - to[0]) / (to[1] - to[0])))
            pose = [a + f * (b - a) for a, b in zip(self._base_from, to[2], strict=True)]
        else:
            x, y, _ = plant.pose
            pose = [x, y, plant.yaw_unwrapped_rad]
        for a, lead, v, qd in zip(self._base_act, self._base_lead_s, pose, tw, strict=True):
            d.ctrl[a] = v + lead * qd

    def _follow_lift(self, r: LiftReading) -> None:
        w = self.arms.world
        lo, hi = w.lift_range_m
        travel = min(hi, max(lo, r.position_m))
        if not self._lift_placed:
            w.set_lift_travel(travel, teleport=True)
            self._lift_placed = True
        # An integral term takes out the servo's sag under the lift's load (only near the
        # target: no wind-up while it catches up with a jump).
        err = travel - w.lift_travel_m
        if abs(err) < LIFT_BIAS_MAX_M:
            self._lift_bias = min(LIFT_BIAS_MAX_M, max(-LIFT_BIAS_MAX_M, self._lift_bias + err
                                                       * LIFT_READ_PERIOD_S / LIFT_BIAS_TAU_S))
        w.data.ctrl[self._lift_act] = min(hi, max(lo, travel + self._lift_lead_s
                                                   * r.velocity_mps + self._lift_bias))

    # -- ground truth ----------------------------------------------------------------------
    def truth(self) -> Truth:
        """A snapshot of the world now (the caller holds the arms' lock)."""
        w = self.arms.world
        d = w.data
        plant = self.base.plant
        pose = plant.pose
        tb = plant.twist_body
        top_p = d.site_xpos[self._top_site]
        top_r = d.site_xmat[self._top_site].reshape(3, 3)
        ee_world: dict[str, list[float]] = {}
        ee_top: dict[str, list[float]] = {}
        qd_max: dict[str, float] = {}
        for s in SIDES:
            i = self._ee_site[s]
            p = d.site_xpos[i]
            r = d.site_xmat[i].reshape(3, 3)
            ee_world[s] = [float(v) for v in p] + _quat(r)
            ee_top[s] = [float(v) for v in top_r.T @ (p - top_p)] + _quat(top_r.T @ r)
            qd_max[s] = float(np.max(np.abs(w.qd(s))))  # type: ignore[arg-type]
        lr = self.lift_reading
        b = self._box_qpos
        return Truth(
            t_s=self.clock(),
            base_pose=[pose.x_m, pose.y_m, pose.yaw_rad],
            base_twist=[tb.vx_mps, tb.vy_mps, tb.wz_radps],
            lift_height_m=lr.position_m if lr is not None else w.lift_travel_m,
            ee_world=ee_world,
            ee_lift_top=ee_top,
            arm_qd_max_radps=qd_max,
            gripper_rad={s: self.jaws.jaw(s) for s in SIDES},
            gripper_torque_on=dict(self.jaws.torque_on),
            box_pos_m=[float(v) for v in d.xpos[self._box_body]],
            frames_received={"base": self.base.frames_in,
                             "arm_left": self.arms.arms["left"].stats.frames_in,
                             "arm_right": self.arms.arms["right"].stats.frames_in},
            lift_pwm_duty=lr.duty_frac if lr is not None else 0.0,
            base_drive_speed_mps=max(abs(v) for v in plant.wheel_speeds_radps)
            * self._wheel_radius_m,
            sim_time_s=w.time_s,
            box_quat_wxyz=[float(v) for v in d.qpos[b + 3:b + 7]],
            lift_velocity_mps=lr.velocity_mps if lr is not None else 0.0,
            overruns=self.overruns(),
        )


class LiveWorldThread(RealTimeStepper):
    """Runs a :class:`LiveWorld` in real time on a daemon thread (``yor sim``): a step every
    millisecond; when a step falls behind by more than ``max_lag_s`` the simulated clock slips
    (``overruns``, also in the ground truth)."""

    def __init__(self, world: LiveWorld, period_s: float = PERIOD_S,
                 clock: Callable[[], float] = time.monotonic,
                 max_lag_s: float = MAX_LAG_S) -> None:
        super().__init__(world, period_s, name="live-world", clock=clock, max_lag_s=max_lag_s)
        self.world = world
        world.overruns = lambda: self.overruns


# -- the sensors, to the runtime ------------------------------------------------------------------
SLAM_RATE_HZ = 120.0
DEPTH_RATE_HZ = 10.0
SENSOR_SOURCE = "sim"
RETRY_S = 1.0
REFUSAL_NOTE_S = 30.0
AGE_MAX_S = 1.0  # the runtime's api.sensor_age_max_s default: older ones are not sent


@dataclass
class SensorStats:
    slam_sent: int = 0
    clouds_sent: int = 0
    refused: int = 0
    stale: int = 0  # not sent: older than AGE_MAX_S (the world fell behind the wall clock)
    timeouts: int = 0
    connections: int = 0
    connected: bool = False
    last_error: str = ""
    capture_s_max: float = 0.0
    cpu_s: float = 0.0  # the feed thread's CPU time so far


class SensorFeed:
    """The simulated SLAM and depth camera on ``world``'s truth, sent to the runtime's API by a
    client from ``connect`` (a ``RobotClient`` not yet connected; a new one per connection); see
    the module docstring. ``obstacles``: the NavWorld's set ("tally" or "none"); ``scene_extra``
    adds to the NavWorld's scene (the recycling task's bin and pillar)."""

    def __init__(self, world: LiveWorld, connect: Callable[[], Any], *, seed: int = 0,
                 obstacles: str = "tally", slam_rate_hz: float = SLAM_RATE_HZ,
                 depth_rate_hz: float = DEPTH_RATE_HZ, retry_s: float = RETRY_S,
                 say: Callable[[str], None] | None = None,
                 scene_extra: Callable[[mujoco.MjSpec], None] | None = None) -> None:
        from hil_sim.depth_camera import DepthCameraParams
        from hil_sim.nav_world import NavWorld
        from hil_sim.slam_sim import SimulatedSlam, SlamNoise

        self.world = world
        self.connect = connect
        self.say = say or (lambda s: print(s, file=sys.stderr, flush=True))
        self.retry_s = retry_s
        # The navigation demos' models: their SLAM noise, their camera (96 x 54 rays) at 10 Hz.
        self.slam = SimulatedSlam(SlamNoise(rate_hz=slam_rate_hz), seed)
        self.nav = NavWorld(seed, obstacles=obstacles, scene_extra=scene_extra)
        if not (math.isfinite(depth_rate_hz) and depth_rate_hz >= 0.0):
            raise ValueError(f"depth_rate_hz = {depth_rate_hz!r} must be >= 0 (0: no depth)")
        self.camera = self.nav.camera(DepthCameraParams(rate_hz=depth_rate_hz or DEPTH_RATE_HZ))
        self.rng = np.random.default_rng(seed + 7)
        m = self.nav.model
        self._box_qpos = int(m.jnt_qposadr[m.joint("box").id])
        self.slam_period_s = 1.0 / slam_rate_hz
        self.depth_period_s = 1.0 / depth_rate_hz if depth_rate_hz > 0.0 else math.inf
        self.stats = SensorStats()
        self._client: Any = None
        self._next_try = -math.inf
        self._next_refusal_note = -math.inf
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def start(self) -> SensorFeed:
        self._thread = threading.Thread(target=self._run, name="sim-sensors", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self._drop()

    def __enter__(self) -> SensorFeed:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- sending -------------------------------------------------------------------------------
    def _drop(self) -> None:
        if self._client is not None:
            try:
                self._client.close()
            finally:
                self._client = None

    def _send(self, fn: Callable[[Any], object]) -> bool:
        """One sensor message; False when there is no runtime to send it to (dropped)."""
        from yor_client.errors import ClientError, ClientTimeout, RefusedError

        now = time.monotonic()
        st = self.stats
        if self._client is None:
            if now < self._next_try:
                return False
            self._client = self.connect()
            self._client.connect()
        try:
            fn(self._client)
        except RefusedError as e:
            st.refused += 1
            st.last_error = str(e)
            if now >= self._next_refusal_note:  # quietly: one line per REFUSAL_NOTE_S at most
                self._next_refusal_note = now + REFUSAL_NOTE_S
                self.say(f"sensors: the runtime refused ({st.refused} so far): {e}")
            return True
        except ClientTimeout as e:
            st.timeouts += 1
            self._drop()  # a fresh socket next time: nothing queued reaches a later runtime
            self._next_try = now + self.retry_s
            if st.connected:
                st.connected = False
                self.say(f"sensors: the runtime's API went away ({e}); retrying every "
                         f"{self.retry_s:g} s")
            return False
        except ClientError as e:
            st.last_error = str(e)
            self._drop()
            self._next_try = now + self.retry_s
            return False
        if not st.connected:
            st.connected = True
            st.connections += 1
            self.say(f"sensors: SLAM {1.0 / self.slam_period_s:g} Hz and depth "
                     f"{1.0 / self.depth_period_s:g} Hz to the runtime at "
                     f"{self._client.endpoints['request']}")
        return True

    def _sim_now(self, s: WorldSample) -> float:
        """The world's simulated time now (the sample's plus the world clock's time since)."""
        return s.t_sim + (self.world.clock() - s.t_wall)

    def _slam(self, s: WorldSample) -> None:
        from yor_host.kinematics.se2 import SE2

        for sp in self.slam.step(s.t_sim, SE2(s.x_m, s.y_m, s.yaw_rad)):
            p = sp.pose
            age = max(0.0, self._sim_now(s) - sp.stamp)
            if age > AGE_MAX_S:  # the world fell behind (a starved thread): too old to send
                self.stats.stale += 1
                continue
            half = 0.5 * p.theta
            pos = [p.x, p.y, 0.0]
            quat = [math.cos(half), 0.0, 0.0, math.sin(half)]

            def send(c: Any, pos: list[float] = pos, quat: list[float] = quat,
                     age: float = age, ok: bool = sp.ok, closure: bool = sp.loop_closure) -> None:
                c.send_slam(pos, quat, age_s=age, ok=ok, loop_closure=closure,
                            source=SENSOR_SOURCE)

            if self._send(send):
                self.stats.slam_sent += 1
            else:
                return  # no runtime: the rest of this batch would wait for a timeout each

    def capture(self, s: WorldSample) -> tuple[Any, Any]:
        """The camera's cloud (N, 3, float32, optical frame) and base_T_camera at ``s``."""
        nav = self.nav
        b = self._box_qpos
        nav.data.qpos[b:b + 7] = s.box_qpos
        lift = min(nav.lift_travel_max_m, max(0.0, s.lift_m))
        nav.set_robot(s.x_m, s.y_m, s.yaw_rad, lift)
        points, _ = self.camera.capture(nav.data, self.rng)
        return points.astype(np.float32), self.camera.pose_in_body(nav.data)

    def _depth(self, s: WorldSample) -> None:
        if self._client is None and time.monotonic() < self._next_try:
            return  # nobody to send it to: not worth the rays
        if self._sim_now(s) - s.t_sim > AGE_MAX_S:
            self.stats.stale += 1
            return
        t0 = time.perf_counter()
        points, base_t_cam = self.capture(s)
        self.stats.capture_s_max = max(self.stats.capture_s_max, time.perf_counter() - t0)
        age = max(0.0, self._sim_now(s) - s.t_sim)
        if age > AGE_MAX_S:
            self.stats.stale += 1
            return

        def send(c: Any) -> None:
            c.send_cloud(points, base_t_cam, age_s=age, source=SENSOR_SOURCE)

        if self._send(send):
            self.stats.clouds_sent += 1

    def _run(self) -> None:
        next_slam = next_depth = time.monotonic()
        if not math.isfinite(self.depth_period_s):
            next_depth = math.inf  # no depth clouds: SLAM only
        cpu0 = time.thread_time()
        try:
            while not self._stop.is_set():
                self.stats.cpu_s = time.thread_time() - cpu0
                now = time.monotonic()
                s = self.world.sample
                if s is not None:
                    if now >= next_slam:
                        next_slam = max(next_slam + self.slam_period_s, now - 0.1)
                        self._slam(s)
                    if now >= next_depth:
                        next_depth = max(next_depth + self.depth_period_s, now - 0.1)
                        self._depth(s)
                wait = min(next_slam, next_depth) - time.monotonic()
                self._stop.wait(max(0.0005, wait))
        except BaseException as exc:  # surfaced to the owner via .error
            self.error = exc
            raise


__all__ = [
    "BOX_POS", "DEPTH_RATE_HZ", "SLAM_RATE_HZ", "LiftReading", "LiftSource", "LiveWorld",
    "LiveWorldThread", "PicoTruthFile", "SensorFeed", "SensorStats", "WorldSample",
]
