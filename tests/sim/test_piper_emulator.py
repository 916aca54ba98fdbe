"""Emulated PiPER arms (hil_sim.piper) driven over python-can virtual buses: by the
vendor's piper-sdk itself (enable, joint feedback, its own joint command and MIT frames) and by
the project's PiperDriver with gravity from the host's model (yor_host.arm.model), in lockstep
with explicit simulated time."""

from __future__ import annotations

import itertools
import statistics
import time
from collections import Counter
from collections.abc import Callable, Iterator

import can
import numpy as np
import pytest

from hil_sim.piper import (
    ARM_JOINT_LIMITS_RAD,
    ArmWorld,
    EmulatedArms,
    EmulatedArmsThread,
    PiperEmulatorError,
)
from hil_sim.piper.arm import LIMIT_SOFTNESS_RAD
from yor_host.arm.model import Arm, YorModel
from yor_host.hal import piper_frames as pf
from yor_host.hal.piper import PiperDriver
from yor_host.safety import park

_channels = itertools.count()
PERIOD = 0.005  # the host's 200 Hz control period
LIFT = 0.30
KP = np.array([100.0, 100.0, 100.0, 30.0, 30.0, 30.0])
KD = np.array([3.0, 3.0, 3.0, 0.5, 0.5, 0.5])
Z = [0.0] * 6


def channel(tag: str) -> str:
    return f"yor_test_piper_emu_{tag}_{next(_channels)}"


@pytest.fixture(scope="module")
def host_model() -> YorModel:
    return YorModel.load()


class Rig:
    """Both emulated arms on their own virtual channels; a PiperDriver per arm on the other end
    of each, run in lockstep: every 5 ms the drivers read feedback, ``control`` sends, and the
    emulator runs to the next period."""

    def __init__(self, model: YorModel, **emu_kwargs: object) -> None:
        self.model = model
        self.emu_bus: dict[str, can.BusABC] = {}
        self.host_bus: dict[str, can.BusABC] = {}
        self.drv: dict[str, PiperDriver] = {}
        for arm in ("left", "right"):
            ch = channel(arm)
            self.emu_bus[arm] = can.Bus(interface="virtual", channel=ch)
            self.host_bus[arm] = can.Bus(interface="virtual", channel=ch)
            self.drv[arm] = PiperDriver(self.host_bus[arm], arm, ARM_JOINT_LIMITS_RAD)
        self.world = ArmWorld(lift_travel_m=LIFT)
        self.emu = EmulatedArms(self.emu_bus["left"], self.emu_bus["right"], self.world,
                                **emu_kwargs)
        self.t = 0.0

    @property
    def left(self) -> PiperDriver:
        return self.drv["left"]

    def run(self, seconds: float, control: Callable[[], None] | None = None,
            each: Callable[[], None] | None = None) -> None:
        for _ in range(round(seconds / PERIOD)):
            for d in self.drv.values():
                d.service(self.t)
            if control is not None:
                control()
            self.t += PERIOD
            self.emu.step(self.t)
            if each is not None:
                each()

    def enable_mit(self, arm: str = "left") -> None:
        d = self.drv[arm]
        d.set_mode_mit(self.t)
        d.enable(self.t)
        self.run(0.15)
        assert d.state.all_enabled

    def stiffness(self, q_ref: np.ndarray, arm: Arm = "left",
                  kp: np.ndarray = KP, kd: np.ndarray = KD) -> Callable[[], None]:
        """tau = g(q) + kp (q_ref - q) - kd qd: gravity from the host's model, sent as MIT."""
        d = self.drv[arm]

        def send() -> None:
            q = np.array(d.state.q)
            g = self.model.gravity_torques(arm, q, LIFT)
            d.send_mit(self.t, q_ref.tolist(), Z, kp.tolist(), kd.tolist(), g.tolist())
        return send

    def q(self, arm: str = "left") -> np.ndarray:
        return np.array(self.drv[arm].state.q)

    def ee(self, arm: str = "left") -> np.ndarray:
        return self.world.site_pos(f"{arm}_ee")

    def close(self) -> None:
        for b in (*self.emu_bus.values(), *self.host_bus.values()):
            b.shutdown()


@pytest.fixture
def rig(host_model: YorModel) -> Iterator[Rig]:
    r = Rig(host_model)
    yield r
    r.close()


def capture(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append(m)
    return out


# -- the vendor's SDK drives the emulator -------------------------------------------------


def test_sdk_enables_reads_feedback_and_moves_in_joint_mode() -> None:
    piper_sdk = pytest.importorskip("piper_sdk")
    name = channel("sdk")
    iface = piper_sdk.C_PiperInterface_V2(can_name=name, judge_flag=False, can_auto_init=False)
    iface.CreateCanBus(name, bustype="virtual", judge_flag=False)
    emu_bus = can.Bus(interface="virtual", channel=name)
    arms = EmulatedArms(emu_bus, None)
    thread = EmulatedArmsThread(arms).start()
    try:
        iface.ConnectPort()  # also sends the SDK's PiperInit queries: ignored, counted
        iface.MotionCtrl_2(0x01, 0x01, 50, 0x00)  # CAN control, move J, 50 %
        deadline = time.monotonic() + 3.0
        while not iface.EnablePiper():  # the SDK's own check: bit 6 of 0x261..0x266
            assert time.monotonic() < deadline, "the SDK's EnablePiper never succeeded"
            time.sleep(0.01)
        assert iface.GetArmEnableStatus() == [True] * 6
        with arms.lock:
            q_emu = arms.world.q("left")
        js = iface.GetArmJointMsgs().joint_state
        q_sdk = np.array([js.joint_1, js.joint_2, js.joint_3, js.joint_4, js.joint_5, js.joint_6])
        assert np.abs(q_sdk - np.degrees(q_emu) * 1000).max() < 50  # mdeg; 5 ms old at most
        st = iface.GetArmStatus().arm_status
        assert (st.ctrl_mode, st.arm_status, st.mode_feed) == (0x01, 0x00, 0x01)

        target = [10_000, 80_000, -60_000, 5_000, 20_000, -10_000]  # 0.001 deg
        iface.JointCtrl(*target)
        deadline = time.monotonic() + 3.0
        while True:
            js = iface.GetArmJointMsgs().joint_state
            got = [js.joint_1, js.joint_2, js.joint_3, js.joint_4, js.joint_5, js.joint_6]
            if max(abs(a - b) for a, b in zip(got, target, strict=True)) < 500:
                break
            assert time.monotonic() < deadline, f"arm did not reach {target}: at {got}"
            time.sleep(0.02)
        time.sleep(0.05)
        assert iface.GetArmStatus().arm_status.motion_status == 0x00  # reached
        stats = arms["left"].stats
        assert stats.joint_target_frames == 3
        assert stats.unknown_frames >= 1  # 0x472/0x475/0x4AF parameter queries of PiperInit

        # MIT through the SDK: its frames pass the emulator's checksum check and act.
        iface.MotionCtrl_2(0x01, 0x04, 0, 0xAD)
        time.sleep(0.02)
        q_hold = [t / 1000 * np.pi / 180 for t in target]
        for _ in range(20):
            for j in range(6):
                iface.JointMitCtrl(j + 1, q_hold[j], 0.0, 100.0 if j < 3 else 30.0,
                                   2.0 if j < 3 else 0.5, 0.0)
            time.sleep(0.005)
        deadline = time.monotonic() + 3.0  # the emulator's thread may lag on a loaded machine
        while stats.mit_frames < 120 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stats.bad_checksum == 0
        assert stats.mit_frames == 120
        time.sleep(0.02)
        assert iface.GetArmStatus().arm_status.mode_feed == 0x04
        assert thread.error is None
    finally:
        thread.stop()
        iface.DisconnectPort()
        emu_bus.shutdown()


# -- the project's driver in MIT mode --------------------------------------------------------


def test_mit_stiffness_with_model_gravity_holds_pose(rig: Rig) -> None:
    rig.enable_mit()
    q0 = rig.q()
    hold = rig.stiffness(q0)
    rig.run(1.0, hold)  # settle from the enable transient
    q_start = rig.q()
    worst = 0.0

    def track() -> None:
        nonlocal worst
        worst = max(worst, float(np.abs(rig.world.q("left") - q_start).max()))
    rig.run(2.0, hold, track)
    assert worst < 1e-3, f"drift {worst * 1e3:.3f} mrad over 2 s"
    assert np.abs(rig.q() - q0).max() < 5e-3
    assert rig.emu["left"].stats.torque_saturations == [0] * 6
    assert rig.emu["left"].stats.mit_frames == 6 * round(3.0 / PERIOD)
    assert rig.left.state.errors() == []


def test_zero_gains_and_zero_feedforward_let_the_arm_fall(rig: Rig) -> None:
    """Enabled, but commanding zero torque: nothing holds the arm. This is why the supervisor
    never stops an arm with zero torque (nor by disabling it, next test): it holds pose."""
    rig.enable_mit()
    ee0 = rig.ee()
    q0 = rig.q()

    def zero_torque() -> None:
        rig.left.send_mit(rig.t, q0.tolist(), Z, Z, Z, Z)
    rig.run(1.0, zero_torque)
    assert rig.left.state.all_enabled  # the arm says it is enabled...
    drop = ee0[2] - rig.ee()[2]
    assert drop > 0.05, f"EE dropped only {drop:.3f} m"  # ...and falls
    assert np.abs(rig.q() - q0).max() > 0.3


def test_disable_is_a_damped_fall_not_a_hold(rig: Rig) -> None:
    rig.enable_mit()
    q0 = rig.q()
    rig.run(0.5, rig.stiffness(q0))
    ee0 = rig.ee()
    rig.left.disable(rig.t)
    peak_speed = 0.0

    def track() -> None:
        nonlocal peak_speed
        peak_speed = max(peak_speed, float(np.abs(rig.world.qd("left")).max()))
    rig.run(1.5, None, track)
    assert not any(rig.left.state.enabled)
    assert ee0[2] - rig.ee()[2] > 0.05  # it falls
    assert peak_speed < 5.0  # damped: no free swing


@pytest.mark.parametrize("on_rest", [True, False])
def test_disable_on_the_park_rest_stays_and_above_it_falls(rig: Rig, on_rest: bool) -> None:
    """The rest (yor_host.safety.park) carries a disabled arm: leaned onto it by the stiffness law
    and disabled, the EE moves < 5 mm in 5 s; the same disable at the approach pose (just above
    the rest) falls."""
    q = park.seat_pose("left") if on_rest else park.approach_pose("left")
    rig.world.set_arm_pose("left", park.park_pose("left") if on_rest else q)
    rig.enable_mit()
    rig.run(1.0, rig.stiffness(q))
    ee0 = rig.ee()
    rig.left.disable(rig.t)
    drift = 0.0

    def track() -> None:
        nonlocal drift
        drift = max(drift, float(np.linalg.norm(rig.ee() - ee0)))
    rig.run(5.0, None, track)
    assert not any(rig.left.state.enabled)
    if on_rest:
        assert drift < 0.005
        assert not any(rig.left.state.status.joint_limit)  # not resting on a stop
    else:
        assert drift > 0.02


def test_estop_is_a_damped_fall_and_resume_disables(rig: Rig) -> None:
    rig.enable_mit()
    q0 = rig.q()
    hold = rig.stiffness(q0)
    rig.run(0.5, hold)
    ee0 = rig.ee()
    rig.left.emergency_stop(rig.t)
    rig.run(1.0, hold)  # MIT commands keep coming: ignored while e-stopped
    assert rig.left.state.arm_status == pf.ArmStatus.EMERGENCY_STOP
    assert ee0[2] - rig.ee()[2] > 0.05
    assert rig.emu["left"].stats.ignored_commands >= 6 * 190
    rig.left.resume(rig.t)
    rig.run(0.15)
    assert rig.left.state.arm_status == pf.ArmStatus.NORMAL
    assert not any(rig.left.state.enabled)
    assert rig.left.state.status is not None
    assert rig.left.state.status.ctrl_mode == pf.CtrlMode.STANDBY


def test_bad_checksum_mit_frame_is_ignored_and_counted(rig: Rig) -> None:
    rig.enable_mit()
    q0 = rig.q()
    hold = rig.stiffness(q0)
    rig.run(0.5, hold)
    emu = rig.emu["left"]
    frames_before = emu.stats.mit_frames
    # A command that would throw J1 by 1 rad, with its checksum nibble corrupted.
    good = pf.encode_mit(1, q0[0] + 1.0, 0.0, 300.0, 2.0, 0.0)
    bad = bytearray(good.data)
    bad[7] ^= 0x05
    assert pf.decode_mit(good.arb_id, bytes(bad)).checksum_ok is False
    rig.host_bus["left"].send(pf.to_message(good.arb_id, bytes(bad)))
    rig.run(0.3)  # no further commands: the hold command stays in force
    assert emu.stats.bad_checksum == 1
    assert emu.stats.mit_frames == frames_before
    assert abs(rig.q()[0] - q0[0]) < 5e-3
    # The same frame with its checksum intact moves the joint.
    rig.host_bus["left"].send(good.message())
    rig.run(0.5)
    assert abs(rig.q()[0] - q0[0]) > 0.5


def test_push_yields_under_stiffness_and_returns(rig: Rig) -> None:
    rig.enable_mit()
    q0 = rig.q()
    hold = rig.stiffness(q0)
    rig.run(1.0, hold)
    ee0 = rig.ee()
    peak = 0.0

    def track() -> None:
        nonlocal peak
        peak = max(peak, float(np.linalg.norm(rig.ee() - ee0)))
    push = rig.emu.push("left", "ee", (0.0, 0.0, -10.0), 0.3)
    assert push.target == "left_ee"
    rig.run(0.3, hold, track)
    assert peak > 0.02, f"the arm yielded only {peak * 1e3:.1f} mm"
    rig.run(1.5, hold)
    back = float(np.linalg.norm(rig.ee() - ee0))
    assert back < 0.005, f"the arm returned to {back * 1e3:.1f} mm of its pose"
    assert np.abs(rig.q() - q0).max() < 0.02
    assert not any(rig.emu["left"].joint_limit_flags())
    assert rig.emu["left"].stats.torque_saturations == [0] * 6
    # The other arm is untouched by the push (a body of the right arm by name works too).
    assert rig.emu.world.push("right", "link6", (1.0, 0.0, 0.0), 0.01).target == "right_link6"
    with pytest.raises(PiperEmulatorError):
        rig.emu.push("left", "no_such_thing", (1.0, 0.0, 0.0), 0.1)


# -- feedback, modes, status codes -----------------------------------------------------------


def test_feedback_rates_over_one_simulated_second(host_model: YorModel) -> None:
    rig = Rig(host_model)
    try:
        rig.run(0.5)  # start-up
        capture(rig.host_bus["left"])
        capture(rig.host_bus["right"])
        rig.emu.advance(1.0)
        for arm in ("left", "right"):
            counts = Counter(m.arbitration_id for m in capture(rig.host_bus[arm]))
            assert counts[pf.ID_ARM_STATUS] == 200
            for i in (*pf.ID_JOINT_FEEDBACK, *pf.ID_HIGH_SPEED):
                assert counts[i] == 200, (arm, hex(i), counts[i])
            for i in pf.ID_LOW_SPEED:
                assert counts[i] == 10, (arm, hex(i), counts[i])
            assert counts[pf.ID_GRIPPER_FEEDBACK] == 0
            assert sum(counts.values()) == 200 * 10 + 60
    finally:
        rig.close()


def test_per_motor_enable_and_low_speed_enabled_bit(rig: Rig) -> None:
    rig.left.enable(rig.t, motor=2)
    rig.run(0.15)
    assert rig.left.state.enabled == [False, True, False, False, False, False]
    rig.left.enable(rig.t)
    rig.run(0.15)
    assert rig.left.state.all_enabled
    rig.left.disable(rig.t, motor=5)
    rig.run(0.15)
    assert rig.left.state.enabled == [True, True, True, True, False, True]
    assert not any(rig.drv["right"].state.enabled)  # the other bus, the other arm


def test_motion_commands_outside_their_mode_are_ignored(rig: Rig) -> None:
    rig.left.enable(rig.t)
    rig.run(0.15)
    q0 = rig.q()
    emu = rig.emu["left"]
    far = (q0 + 0.5).tolist()
    rig.left.send_mit(rig.t, far, Z, KP.tolist(), KD.tolist(), Z)  # standby: ignored
    rig.left.send_joint_targets(rig.t, list(q0 + 0.3))
    rig.run(0.3)
    assert emu.stats.ignored_commands == 9
    assert np.abs(rig.q() - q0).max() < 5e-3  # enabled motors hold
    rig.left.set_mode_joint(rig.t, 50)
    rig.left.send_mit(rig.t, far, Z, KP.tolist(), KD.tolist(), Z)  # J mode: MIT ignored
    rig.run(0.1)
    assert emu.stats.ignored_commands == 15
    rig.host_bus["left"].send(pf.encode_mode(pf.CtrlMode.CAN, pf.MoveMode.P, 50).message())
    rig.run(0.05)
    assert emu.stats.unsupported_modes == 1
    assert emu.move_mode == pf.MoveMode.J  # unchanged


def test_joint_mode_target_beyond_limits_is_clamped_and_reported(rig: Rig) -> None:
    rig.left.set_mode_joint(rig.t, 100)
    rig.left.enable(rig.t)
    rig.run(0.15)
    mdeg = [round(np.degrees(q) * 1000) for q in rig.q()]
    mdeg[4] = 80_000  # J5 beyond the arm's 70 deg
    for enc in pf.encode_joint_targets_mdeg(mdeg):
        rig.host_bus["left"].send(enc.message())
    rig.run(1.0)
    st = rig.left.state.status
    assert st is not None and st.arm_status == pf.ArmStatus.TARGET_EXCEEDS_LIMIT
    assert abs(rig.q()[4] - np.radians(70.0)) < np.radians(1.0)
    assert st.motion_status == pf.MotionStatus.REACHED
    rig.left.send_joint_targets(rig.t, list(rig.q()))  # an in-range target clears it
    rig.run(0.05)
    assert rig.left.state.arm_status == pf.ArmStatus.NORMAL


def test_a_joint_resting_on_its_end_within_the_constraints_softness_sets_no_limit_bit(
        rig: Rig) -> None:
    """MuJoCo's joint limit is soft: an unpowered wrist on its end stop rests a few mrad past the
    range (seen: -1.222 rad against -1.22), where a real joint's stop holds it; that is not the
    firmware's angle limit. Past the softness it is."""
    emu = rig.emu["left"]
    q = np.zeros(6)
    q[4] = emu.limits_lo[4] - 0.002
    assert not emu.joint_limit_flags(q).any()
    q[4] = emu.limits_lo[4] - LIMIT_SOFTNESS_RAD * 1.01
    assert list(emu.joint_limit_flags(q)) == [False, False, False, False, True, False]
    q[4] = emu.limits_hi[4] + LIMIT_SOFTNESS_RAD * 1.01
    assert list(emu.joint_limit_flags(q)) == [False, False, False, False, True, False]


def test_joint_beyond_its_range_sets_the_limit_bit(rig: Rig) -> None:
    q = rig.world.q("left")
    q[3] = 1.9  # J4 beyond +-100 deg
    rig.world.set_arm_pose("left", q)
    rig.run(0.01)  # one status frame out, then read
    st = rig.left.state.status
    assert st is not None
    assert st.joint_limit == (False, False, False, True, False, False)
    assert "joint 4 angle limit" in rig.left.state.errors()


def test_injected_comm_error(rig: Rig) -> None:
    rig.enable_mit()
    rig.emu["left"].inject_comm_error(3)
    rig.run(0.3)
    st = rig.left.state.status
    assert st is not None and st.arm_status == pf.ArmStatus.JOINT_COMM_ERROR
    assert st.joint_comm_error == (False, False, True, False, False, False)
    assert rig.left.state.frame_age(rig.t, pf.ID_HIGH_SPEED[2]) > 0.25  # motor 3 silent
    assert rig.left.state.frame_age(rig.t, pf.ID_HIGH_SPEED[1]) <= PERIOD + 1e-9
    assert rig.left.is_stale(rig.t, 0.2)


def test_gripper_command_is_acknowledged(rig: Rig) -> None:
    rig.left.send_gripper(rig.t, 0.035, 1.0)
    rig.run(0.01)
    g = rig.left.state.gripper
    assert g is not None and g.enabled and abs(g.width - 0.035) < 1e-6
    assert rig.emu["left"].stats.gripper_frames == 1


def test_lift_travel_is_settable(rig: Rig) -> None:
    rig.drv["right"].enable(rig.t)  # standby, enabled: the arm holds its pose
    rig.run(0.1)
    ee0, top0 = rig.ee("right"), rig.world.site_pos("lift_top")
    rig.world.set_lift_travel(0.5)
    rig.run(1.5)
    assert abs(rig.world.lift_travel_m - 0.5) < 0.005
    assert abs(rig.world.site_pos("lift_top")[2] - top0[2] - 0.2) < 0.005
    assert abs(rig.ee("right")[2] - ee0[2] - 0.2) < 0.01  # the arm rides up with the lift
    with pytest.raises(PiperEmulatorError):
        rig.world.set_lift_travel(0.9)


def test_step_cost(rig: Rig, capsys: pytest.CaptureFixture[str]) -> None:
    """One 1 ms emulator tick for both arms, both enabled in MIT mode with commands flowing."""
    rig.enable_mit("left")
    rig.enable_mit("right")
    hl, hr = rig.stiffness(rig.q("left"), "left"), rig.stiffness(rig.q("right"), "right")

    def both() -> None:
        hl()
        hr()
    rig.run(0.2, both)
    samples = []
    for _ in range(1000):
        t0 = time.perf_counter()
        rig.emu.advance(0.001)
        samples.append(time.perf_counter() - t0)
    samples.sort()
    med, p99 = statistics.median(samples), samples[int(0.99 * len(samples))]
    with capsys.disabled():
        print(f"\nemulator tick (both arms, 1 ms simulated): median {med * 1e6:.0f} us, "
              f"p99 {p99 * 1e6:.0f} us")
    assert med < 1e-3  # keeps up with real time
