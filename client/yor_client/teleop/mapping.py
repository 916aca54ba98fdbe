"""Teleoperation inputs -> what the robot should do, as a step function with explicit time.

:class:`QuestMapper` is YOR's Quest mapping (one for the app's ZeroMQ text and the WebXR page):

- X (left) / A (right) toggles that arm's clutch. While engaged, the controller's motion since the
  clutch engaged, re-expressed in the EE frame (:func:`~yor_client.teleop.quest.retarget`),
  moves that arm's EE target relative to the top of the lift; disengaged, the arm holds. YOR's
  H is written for an EE frame with x forward, y left and z up at the home pose; this robot's EE
  site points down there (:func:`quat_down`), so the retargeting runs in the site frame turned by
  :func:`ee_alignment` -- at home the controller's forward, left and up move the EE forward,
  left and up, and its turns turn the EE about the same axes.
- Y / B sends that arm to its home pose (and disengages its clutch).
- Index trigger >= ``trigger_close`` closes that gripper; below ``trigger_open`` it opens.
- Right thumbstick: base vx (vertical axis) and vy (minus the horizontal axis); left thumbstick
  horizontal: base yaw rate (negated). A deadzone, rescaled (``deadzone`` -> 0, full -> 1).
- Both hand triggers pressed together toggle base / lift mode. In lift mode the left hand trigger
  raises the lift and the right one lowers it, and the base is stopped.
- Left menu toggles recording; while recording the base runs at ``recording_speed_fraction``.

A frame older than ``stale_s`` (or none yet): every arm holds (clutches released: engaging again
needs a new press), the base and the lift stop. :class:`Intent` is the result; a
:class:`~yor_client.teleop.session.TeleopSession` turns it into requests.

Pure: no sockets, no clock (``now`` is passed in), numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Final, Literal

import numpy as np
import numpy.typing as npt

from yor_client.poses import pose_to_pq, pq_to_pose, quat_matrix
from yor_client.teleop.quest import QuestFrame, controller_pose, retarget

__all__ = ["SIDES", "ArmIntent", "Intent", "QuestMapper", "TeleopLimits", "deadzone",
           "ee_alignment", "quat_down"]

SIDES: Final[tuple[str, str]] = ("left", "right")
Pose = npt.NDArray[np.float64]


def quat_down(side: str) -> tuple[float, float, float, float]:
    """EE z down, EE x outward (+y for the left arm), as (w, x, y, z) in the lift-top frame."""
    s = 1.0 if side == "left" else -1.0
    r = np.array([[0.0, s, 0.0], [s, 0.0, 0.0], [0.0, 0.0, -1.0]])
    t = np.eye(4)
    t[:3, :3] = r
    _, q = pose_to_pq(t)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def ee_alignment(side: str) -> Pose:
    """The fixed 4x4 rotation from ``side``'s EE site frame to the frame YOR's retargeting is
    written for (x forward, y left, z up when the EE is at :func:`quat_down`): EE_H = EE A."""
    t = np.eye(4)
    t[:3, :3] = quat_matrix(np.asarray(quat_down(side))).T
    return t


@dataclass(frozen=True)
class TeleopLimits:
    """What the operator's inputs are scaled to (the robot's supervisor caps them again).

    Defaults: the base at 0.25 m/s (the teleop speed of YOR's paper) and 0.6 rad/s, the lift at
    35 mm/s (its speed), the jaw limits and grip current of ``config/robot.toml``'s ``[arms]``,
    the EE homes 0.30 m ahead of the lift top, 0.25 m to each side, 10 cm below, pointing down
    (chosen in the model: a 10 cm cube around it reachable without touching the park rests).
    ``arm_slack_m`` / ``arm_slack_rad``: an EE target the operator drags a little past the arm's
    reach goes to the nearest pose within them (``arm_pose``'s slack) instead of stopping the
    arm at the last reachable one."""

    base_speed_mps: float = 0.25
    base_yaw_rate_radps: float = 0.6
    recording_speed_fraction: float = 0.5
    lift_speed_mps: float = 0.035
    deadzone: float = 0.05
    trigger_close: float = 0.5
    trigger_open: float = 0.4
    gripper_open_rad: float = 1.2
    gripper_closed_rad: float = -0.1
    grip_current_ma: float = 600.0
    stale_s: float = 0.1
    arm_slack_m: float = 0.02
    arm_slack_rad: float = math.radians(3.0)
    home_pos_m: dict[str, tuple[float, float, float]] = field(default_factory=lambda: {
        "left": (0.30, 0.25, -0.10), "right": (0.30, -0.25, -0.10)})

    def __post_init__(self) -> None:
        for name in ("base_speed_mps", "base_yaw_rate_radps", "lift_speed_mps", "stale_s",
                     "grip_current_ma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"teleop limits: {name} = {v!r} must be a positive number")
        for name in ("recording_speed_fraction", "trigger_close", "trigger_open"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= 1):
                raise ValueError(f"teleop limits: {name} = {v!r} must be in (0, 1]")
        for name in ("arm_slack_m", "arm_slack_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"teleop limits: {name} = {v!r} must be a number >= 0")
        if not 0 <= self.deadzone < 1:
            raise ValueError(f"teleop limits: deadzone = {self.deadzone!r} must be in [0, 1)")
        if self.trigger_open > self.trigger_close:
            raise ValueError(f"teleop limits: trigger_open = {self.trigger_open} above "
                             f"trigger_close = {self.trigger_close}")


def deadzone(x: float, dz: float) -> float:
    """``x`` in [-1, 1] with |x| <= dz as 0 and the rest rescaled to reach 1 at 1."""
    a = abs(x)
    if a <= dz:
        return 0.0
    return math.copysign(min(1.0, (a - dz) / (1.0 - dz)), x)


@dataclass(frozen=True)
class ArmIntent:
    """``track``: go to ``pos``/``quat`` (lift-top frame, wxyz); ``hold``: stay; ``home``: the
    home pose (sent once); ``idle``: nothing asked (no clutch yet)."""

    mode: Literal["idle", "hold", "track", "home"] = "idle"
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Intent:
    """One step's result. ``live``: a fresh frame (False: everything stopped or holding)."""

    live: bool
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    omega_radps: float = 0.0
    lift_mps: float = 0.0
    arms: dict[str, ArmIntent] = field(default_factory=dict)
    grippers_closed: dict[str, bool] = field(default_factory=dict)
    mode: Literal["base", "lift"] = "base"
    recording: bool = False
    events: tuple[str, ...] = ()


@dataclass
class _Clutch:
    c0: Pose
    ee0: Pose


class QuestMapper:
    """The Quest mapping (module docstring). ``step(frame, frame_stamp_s, now, ee)``: ``frame``
    the newest controller frame (or None), stamped on arrival with the caller's monotonic clock;
    ``ee`` each arm's measured EE pose (lift-top frame) as ``(pos, quat_wxyz)`` or None."""

    def __init__(self, limits: TeleopLimits | None = None) -> None:
        self.limits = limits or TeleopLimits()
        self._prev: QuestFrame | None = None
        self._clutch: dict[str, _Clutch] = {}
        self._closed: dict[str, bool] = {"left": False, "right": False}
        self._mode: Literal["base", "lift"] = "base"
        self._recording = False
        self._was_live = False

    @property
    def engaged(self) -> tuple[str, ...]:
        return tuple(s for s in SIDES if s in self._clutch)

    def _rose(self, frame: QuestFrame, side: str, button: str) -> bool:
        now = getattr(frame.hand(side), button)
        before = False if self._prev is None else getattr(self._prev.hand(side), button)
        return bool(now and not before)

    def step(self, frame: QuestFrame | None, frame_stamp_s: float, now: float,
             ee: dict[str, tuple[npt.ArrayLike, npt.ArrayLike] | None]) -> Intent:
        lim = self.limits
        events: list[str] = []
        fresh = frame is not None and now - frame_stamp_s <= lim.stale_s
        if not fresh or frame is None:
            if self._was_live:
                events.append("input stale: arms hold, base and lift stop")
            self._was_live = False
            self._clutch.clear()
            if frame is not None:  # a button held across the gap is then not a new press
                self._prev = frame
            return Intent(live=False, arms={s: ArmIntent("hold") for s in SIDES},
                          grippers_closed=dict(self._closed), mode=self._mode,
                          recording=self._recording, events=tuple(events))
        if not self._was_live:
            events.append("input live")
        self._was_live = True
        arms: dict[str, ArmIntent] = {}
        # Both hand triggers pressed together: base <-> lift mode.
        both = frame.left.hand_trigger >= lim.trigger_close and \
            frame.right.hand_trigger >= lim.trigger_close
        both_before = self._prev is not None and \
            self._prev.left.hand_trigger >= lim.trigger_close and \
            self._prev.right.hand_trigger >= lim.trigger_close
        if both and not both_before:
            self._mode = "lift" if self._mode == "base" else "base"
            events.append(f"mode {self._mode}")
        if self._rose(frame, "left", "menu"):
            self._recording = not self._recording
            events.append("recording " + ("on" if self._recording else "off"))
        for side in SIDES:
            hand = frame.hand(side)
            if self._rose(frame, side, "secondary"):
                self._clutch.pop(side, None)
                p = lim.home_pos_m[side]
                arms[side] = ArmIntent("home", pos=p, quat=quat_down(side))
                events.append(f"{side} arm home")
            elif self._rose(frame, side, "primary"):
                if side in self._clutch:
                    self._clutch.pop(side)
                    events.append(f"{side} clutch released")
                else:
                    meas = ee.get(side)
                    if meas is None:
                        events.append(f"{side} clutch refused: no measured EE pose yet")
                    else:
                        self._clutch[side] = _Clutch(c0=controller_pose(hand),
                                                     ee0=pq_to_pose(*meas) @ ee_alignment(side))
                        events.append(f"{side} clutch engaged")
            if side in arms:
                pass
            elif side in self._clutch:
                cl = self._clutch[side]
                target = retarget(cl.ee0, cl.c0, controller_pose(hand)) @ ee_alignment(side).T
                pos, quat = pose_to_pq(target)
                arms[side] = ArmIntent("track", pos=_t3(pos), quat=_t4(quat))
            else:
                arms[side] = ArmIntent("hold")
            # The jaw: a little hysteresis so a trigger resting at the threshold does not chatter.
            if hand.index_trigger >= lim.trigger_close:
                self._closed[side] = True
            elif hand.index_trigger < lim.trigger_open:
                self._closed[side] = False
        vx = vy = om = lift = 0.0
        if self._mode == "base":
            scale = lim.base_speed_mps * (lim.recording_speed_fraction if self._recording
                                          else 1.0)
            vx = deadzone(frame.right.stick_y, lim.deadzone) * scale
            vy = -deadzone(frame.right.stick_x, lim.deadzone) * scale
            om = -deadzone(frame.left.stick_x, lim.deadzone) * lim.base_yaw_rate_radps
        else:
            up = frame.left.hand_trigger >= lim.trigger_close
            down = frame.right.hand_trigger >= lim.trigger_close
            lift = lim.lift_speed_mps * ((1.0 if up else 0.0) - (1.0 if down else 0.0))
        self._prev = frame
        return Intent(live=True, vx_mps=vx + 0.0, vy_mps=vy + 0.0, omega_radps=om + 0.0,
                      lift_mps=lift, arms=arms, grippers_closed=dict(self._closed),
                      mode=self._mode, recording=self._recording, events=tuple(events))


def _t3(v: npt.ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64)
    return (float(a[0]), float(a[1]), float(a[2]))


def _t4(v: npt.ArrayLike) -> tuple[float, float, float, float]:
    a = np.asarray(v, dtype=np.float64)
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


def stopped(intent: Intent) -> Intent:
    """``intent`` with the base and the lift stopped and every arm holding (a dead-man)."""
    return replace(intent, live=False, vx_mps=0.0, vy_mps=0.0, omega_radps=0.0, lift_mps=0.0,
                   arms={s: ArmIntent("hold") for s in SIDES})
