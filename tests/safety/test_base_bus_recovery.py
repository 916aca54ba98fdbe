"""After a bus-off long enough for the SPARKs to lose the heartbeat and brake, the base's stop sends
only the disable: when the bus recovers mid-stop, the controllers stay disabled instead of being
re-enabled and driven along the deceleration ramp (#12 item 8). Lock-step: the emulated SPARKs and
plant behind a fault-injecting bus."""

from __future__ import annotations

import itertools

from hil_sim.fault_matrix_base import BaseTrialSim
from yor_host.config import load_config
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.safety.supervisor import State

CFG = load_config()


def test_a_bus_off_recovery_mid_stop_never_reenables_the_drives() -> None:
    sim = BaseTrialSim(CFG, seed=2)
    try:
        sim.calibrate()
        assert sim.verify().ok
        sim.spin(0.1)
        sim.sup.enable("base", sim.t)
        sim.command = ChassisSpeeds(0.25, 0.0, 0.0)  # the teleop cap
        sim.spin(1.5)
        assert sim.true_speed()[0] > 0.2
        assert sim.faulty is not None
        sim.faulty.bus_off = True
        sim.spin(0.15)  # the heartbeat is gone: the SPARKs disable; feedback stale: latched
        assert sim.controllers_disabled()
        assert sim.sup.state("base") is State.FAULT
        sim.faulty.clear()  # the bus is back while the host's ramp (from 0.25 m/s) is not over
        enabled_after = []
        speeds = []
        for _ in range(round(0.5 / sim.period)):
            sim.tick()
            enabled_after.append(not sim.controllers_disabled())
            speeds.append(sim.true_speed()[0])
        assert not any(enabled_after), "a controller was re-enabled after the bus recovered"
        # Braked, not driven along the ramp: the speed only falls, to rest.
        assert all(b <= a + 1e-4 for a, b in itertools.pairwise(speeds)), speeds
        assert speeds[-1] < 0.01
        assert sim.sup.state("base") is State.FAULT  # latched: reset and enable to go again
    finally:
        sim.close()
