"""The network interface's 100 Hz state message is read from the runtime directly
(yor_host.api.runtime_link.measure_locked, RuntimeLink.state): byte for byte what the runtime's
``state()`` snapshot gives through the reference path, against the simulator's devices."""

from __future__ import annotations

import time

import msgspec
import numpy as np
from runtime_rig import start_devices
from yor_client import messages as m

from yor_host.api.link import SupervisorLink
from yor_host.api.runtime_link import link_for, measured_of
from yor_host.config import load_config
from yor_host.runtime.robot import RobotRuntime


def test_the_state_message_read_directly_equals_the_snapshots_byte_for_byte() -> None:
    cfg = load_config()
    devs = start_devices()
    rt = RobotRuntime(cfg, lift_transport=devs.lift.open, can_buses=devs.host_buses)
    try:
        with rt:
            link = link_for(rt, cfg)
            end = time.monotonic() + 30.0
            while True:
                with rt.lock:  # the loops wait: both paths read the same instant
                    direct, reference = measured_of(rt), measured_of(rt, rt.state())
                if set(direct.arms) == {"left", "right"} and direct.base and direct.lift:
                    break
                assert time.monotonic() < end, ("arms, base and lift measured", direct)
                time.sleep(0.05)
            assert m.encode(m.RobotState(stamp_s=0.0, seq=0, **msgspec.structs.asdict(direct))) \
                == m.encode(m.RobotState(stamp_s=0.0, seq=0, **msgspec.structs.asdict(reference)))
            # The torque both paths share, from the arm's last MIT command at its measured
            # (q, qd), computed here on its own: kp (q_ref - q) + kd (qd_ref - qd) + tau_ff.
            with rt.lock:
                direct = measured_of(rt)
                for side, arm in direct.arms.items():
                    sub = rt.wiring.arms[side]
                    mit, st = sub.last_mit, sub.driver.state
                    expected = (np.asarray(mit.kp) * (np.asarray(mit.q_ref) - np.asarray(st.q))
                                + np.asarray(mit.kd) * (np.asarray(mit.qd_ref)
                                                        - np.asarray(st.qd))
                                + np.asarray(mit.tau_ff))
                    np.testing.assert_allclose(arm.tau, expected, rtol=1e-12, atol=1e-12)
                    np.testing.assert_array_equal(arm.q, np.asarray(st.q, dtype=np.float64))
            with rt.lock:  # RuntimeLink.state (one lock) against SupervisorLink.state's path
                ours, theirs = link.state(), SupervisorLink.state(link)
            ours.stamp_s = theirs.stamp_s = 0.0
            ours.seq = theirs.seq = 0
            assert m.encode(ours) == m.encode(theirs)
            assert ours.arms and ours.base is not None and set(ours.subsystems) >= {
                "lift", "base", "arm_left", "arm_right", "nav"}
    finally:
        rt.stop()
        devs.close()


def test_the_state_message_lists_the_world_holds_and_the_reach_the_runtime_runs() -> None:
    """What a client needs to see that a hold or a reach ended (a held target refused, a reach
    given up): the runtime's own lists, on both of the state message's paths."""
    from types import SimpleNamespace

    from yor_host.api.runtime_link import measured_from

    rt = SimpleNamespace(nav_stack=None, holds=SimpleNamespace(holding=("left",)),
                         reach=SimpleNamespace(active=("left", "right")))
    got = measured_from(rt, (None, None, None, {}, {}))  # type: ignore[arg-type]
    assert got.world_holds == ["left"] and got.reaching == ["left", "right"]
    rt.holds.holding, rt.reach.active = (), ()
    got = measured_from(rt, (None, None, None, {}, {}))  # type: ignore[arg-type]
    assert got.world_holds == [] and got.reaching == []
    ref = measured_of(rt, {"nav": None})  # type: ignore[arg-type]  # the snapshot's path
    assert ref.world_holds == [] and ref.reaching == []
