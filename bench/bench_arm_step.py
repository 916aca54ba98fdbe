"""Cost of one 200 Hz arm control step for both arms, its parts, and one Mink IK solve.

    python bench/bench_arm_step.py [--iterations N] [--ik-iterations N] [--json]

- ``gravity``: `YorModel.gravity_torques` for one arm;
- ``trajectory``: one `JointTrajectory.step()` (a Ruckig sample) for one arm;
- ``stiffness``: one `stiffness_command` (with feed-forward saturation checks) for one arm;
- ``step_both_arms``: `ArmController.step` for the left and the right arm (gravity + Ruckig +
  stiffness), the arms moving between random targets (a new Ruckig plan whenever one finishes,
  its cost included);
- ``supervised_step_both_arms``: the whole host step as on the robot: feedback frames read,
  ``Supervisor.step`` for both arms (watchdogs, targets, Ruckig, gravity, stiffness) and 12 MIT
  frames encoded and sent (on python-can's in-process ``virtual`` bus, whose deep copy per frame
  is part of the cost: see ``virtual_bus_send_12_frames``);
- ``supervised_step_both_arms_without_transport``: the same step with the frames handed to the
  bus and python-can's in-process delivery run after the timed part (SocketCAN on the robot
  does no such copy): the issue's "gravity, Ruckig, supervisor, frame encoding";
- ``noise_reference``: a fixed workload that uses no project code (struct packing, small numpy
  operations, a Python loop: ~40 us), timed right after each supervised step in the same
  iterations. It never changes, so when its p99 rises the machine was noisy, not the step
  slower (this machine has 2 shared cores);
- ``replan``: `JointTrajectory.set_target` from the current motion (Ruckig calculate + range
  check), the cost a new target adds to the step it arrives in;
- ``ik_solve``: one `ArmIK.solve` to a reachable target (FK of a random in-limit configuration,
  seeded within 0.3 rad), the whole iteration loop; ``ik_iteration``: per mink differential-IK
  iteration (the total over all solves / the iterations they took); ``ik_unreachable``: a solve
  to a target 2 m away, until the stall is detected.
Median and p99 per call (time.perf_counter_ns). A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import measure, summarize

from yor_host.arm.controller import ArmController
from yor_host.arm.ik import ArmIK, IKTarget
from yor_host.arm.model import YorModel
from yor_host.arm.stiffness import StiffnessGains, stiffness_command
from yor_host.arm.trajectory import JointTrajectory
from yor_host.config.arms import JointLimits

DT = 0.005
GAINS = StiffnessGains(np.array([20.0, 30.0, 25.0, 10.0, 10.0, 5.0]),
                       np.array([1.0, 1.5, 1.0, 0.5, 0.5, 0.3]))
HOME = np.array([0.0, 1.2, -1.0, 0.0, 0.3, 0.0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=20_000)
    ap.add_argument("--ik-iterations", type=int, default=2_000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    lim = JointLimits.piper()
    lo, hi = np.array(lim.q_min), np.array(lim.q_max)
    rng = np.random.default_rng(5)
    yor = YorModel.load()
    goals = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), size=(512, 6))

    qs = rng.uniform(lo, hi, size=(256, 6))

    def gravity(i: int) -> object:
        return yor.gravity_torques("left", qs[i % 256])

    tr = JointTrajectory(DT, lim)
    tr.reset(HOME)

    def traj(i: int) -> object:
        if tr.done:
            tr.set_target(goals[i % 512])
        return tr.step()

    g_sat = np.array([0.5, 11.0, -4.0, 0.1, 0.2, 0.0])

    def stiff(i: int) -> object:
        q = qs[i % 256]
        return stiffness_command(q, np.zeros(6), q, np.zeros(6), g_sat, GAINS)

    ctls = {arm: ArmController.from_model(yor, arm, GAINS, limits=lim, dt=DT)
            for arm in ("left", "right")}
    meas = {arm: HOME.copy() for arm in ctls}
    zero = np.zeros(6)
    for arm, c in ctls.items():
        c.hold(0.0, HOME, zero)
        c.set_joint_target(goals[0 if arm == "left" else 1])
    k = [2]
    saturated = [0]

    tick = [0]

    def step_both(i: int) -> object:
        tick[0] += 1
        now = tick[0] * DT  # own counter: `measure` restarts i after its warm-up
        for arm, c in ctls.items():
            if c.traj.done:
                c.set_joint_target(goals[k[0] % 512])
                k[0] += 1
            cmd = c.step(now, meas[arm], zero)
            meas[arm] = cmd.q_des  # a perfect arm
            saturated[0] += bool(cmd.saturation)
        return None

    tr2 = JointTrajectory(DT, lim)
    tr2.reset(HOME)
    tr2.set_target(goals[0])

    def replan(i: int) -> object:
        tr2.step()
        try:
            tr2.set_target(goals[i % 512])
        except ValueError:
            pass
        return None

    results: dict[str, object] = {
        "gravity": measure(gravity, a.iterations),
        "trajectory": measure(traj, a.iterations),
        "stiffness": measure(stiff, a.iterations),
        "step_both_arms": measure(step_both, a.iterations),
        "replan": measure(replan, a.iterations // 4),
    }
    steps_saturated = saturated[0]

    ik = ArmIK(yor, "left")
    cases = []
    for _ in range(a.ik_iterations):
        q_true = rng.uniform(lo, hi)
        cases.append((ik.fk(q_true), np.clip(q_true + rng.uniform(-0.3, 0.3, 6), lo, hi)))
    iters = [0]
    failed = [0]

    def ik_solve(i: int) -> object:
        t, seed = cases[i % len(cases)]
        r = ik.solve(t, seed)
        iters[0] += r.iterations
        failed[0] += not r.converged
        return r

    for i in range(50):
        ik_solve(i)  # warm-up
    iters[0] = failed[0] = 0
    t0 = time.perf_counter_ns()
    results["ik_solve"] = measure(ik_solve, len(cases), warmup=0)
    total_ns = time.perf_counter_ns() - t0
    results["ik_iteration"] = {"mean_us": total_ns / 1000.0 / max(1, iters[0]),
                               "iterations_per_solve_mean": iters[0] / len(cases)}
    results["ik_not_converged"] = failed[0]
    home = ik.fk(HOME)
    far = IKTarget(home.pos + np.array([2.0, 0.0, 0.0]), home.quat_wxyz)
    results["ik_unreachable"] = measure(lambda i: ik.solve(far, HOME), 200, warmup=10)
    results["steps_with_ff_saturation"] = steps_saturated
    results["supervised_step_both_arms"], results["noise_reference"] = supervised_step(
        a.iterations)
    (results["supervised_step_both_arms_without_transport"],
     results["noise_reference_2"]) = supervised_step(a.iterations, transport=False)
    results["virtual_bus_send_12_frames"] = virtual_send_cost(a.iterations)
    if a.json:
        print(json.dumps(results))
    else:
        for name, r in results.items():
            if isinstance(r, dict) and "median_us" in r:
                print(f"{name:<16} median {r['median_us']:8.1f} us   p99 {r['p99_us']:8.1f} us"
                      f"   max {r['max_us']:8.1f} us")
            else:
                print(f"{name:<16} {r}")
    return 0


def virtual_send_cost(iterations: int) -> dict[str, float]:
    """What python-can's in-process ``virtual`` interface alone costs for the 12 MIT frames of a
    step (it deep-copies every message per receiver); on the robot SocketCAN sends instead."""
    import can

    from yor_host.hal import piper_frames as pf

    tx = can.Bus(interface="virtual", channel="bench-arm-send")
    rx = can.Bus(interface="virtual", channel="bench-arm-send")
    msgs = [pf.encode_mit(j, 0.1, 0.0, 50.0, 1.0, 0.5).message() for j in range(1, 7)] * 2
    samples: list[int] = []
    clock = time.perf_counter_ns
    try:
        for i in range(iterations):
            t0 = clock()
            for m in msgs:
                tx.send(m)
            samples.append(clock() - t0)
            if i % 16 == 0:
                while rx.recv(0) is not None:
                    pass
    finally:
        tx.shutdown()
        rx.shutdown()
    return summarize(samples)


_REF_STRUCT = struct.Struct(">Q")
_REF_A = np.linspace(0.1, 0.6, 6)


def noise_reference() -> float:
    """A fixed ~40 us workload of the step's kinds of work, with no project code in it."""
    acc = 0.0
    for k in range(12):
        acc += len(_REF_STRUCT.pack((k * 2654435761) & 0xFFFFFFFFFFFFFFFF))
    a = _REF_A
    for _ in range(8):
        b = np.array((a, a, a))
        acc += float(np.isfinite(b).all()) + float(np.abs(a).max())
    for k in range(300):
        acc += math.sqrt(k) * 0.5
    return acc


class _HandOffBus:
    """The host's bus with its transport taken out of the timing: `send` hands the frame over
    (appends it), `flush` forwards everything to the real bus afterwards, so the emulated arm
    still gets every frame, in order, before its next physics step. `recv` is the real bus's."""

    def __init__(self, bus: Any) -> None:
        self.real = bus
        self.pending: list[Any] = []

    def send(self, msg: Any, timeout: float | None = None) -> None:
        self.pending.append(msg)

    def recv(self, timeout: float | None = None) -> Any:
        return self.real.recv(timeout)

    def flush(self) -> None:
        for m in self.pending:
            self.real.send(m)
        self.pending.clear()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)


def supervised_step(iterations: int, transport: bool = True
                    ) -> tuple[dict[str, float], dict[str, float]]:
    """The host's whole 200 Hz step for both arms as the robot runs it: read the feedback
    frames, ``Supervisor.step`` (watchdogs, targets, Ruckig, gravity, stiffness, saturation) and
    the 12 MIT frames encoded (clamped) and sent — timed without the emulator's physics, which
    runs between the timed steps to keep the feedback real. ``transport=False``: the frames are
    handed to the bus but python-can's in-process delivery (a deep copy and a queue per frame,
    which SocketCAN does not do) runs after the timed part (the issue's "frame encoding")."""
    import logging

    from hil_sim.arms_demo import ArmsSim
    from yor_host.commands import ArmCommand, Source

    logging.getLogger("yor_host.safety").setLevel(logging.ERROR)
    sim = ArmsSim()
    try:
        sim.bring_up()
        handoff = []
        if not transport:
            for d in sim.drivers.values():
                d.bus = _HandOffBus(d.bus)
                handoff.append(d.bus)
        targets = [ArmCommand.joint(q) for q in ((0.2, 1.2, -1.0, 0.0, 0.3, 0.0),
                                                 (-0.2, 1.5, -1.3, 0.2, -0.2, 0.3))]
        samples: list[int] = []
        reference: list[int] = []
        clock = time.perf_counter_ns
        for i in range(iterations):
            sim.t += sim.period
            sim.arms.step(sim.t)  # physics: not timed
            cmd = targets[(i // 400) % 2]
            t0 = clock()
            for d in sim.drivers.values():
                d.service(sim.t)
            for side in ("left", "right"):
                sim.sup.submit(Source.TELEOP, f"arm_{side}", cmd, sim.t)
            sim.sup.step(sim.t)
            t1 = clock()
            noise_reference()
            reference.append(clock() - t1)
            for b in handoff:
                b.flush()
            samples.append(t1 - t0)
        return summarize(samples), summarize(reference)
    finally:
        sim.close()


if __name__ == "__main__":
    sys.exit(main())
