"""`yor demo hold`'s figures from the ground truth it recorded (hil_sim.hold_demo): the EE's
largest distance from where it was, per phase, the base's travel, and how fast the simulator's
world ran (a slow one is said in the problems). Synthetic truth: no processes."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from hil_sim.hold_demo import SIM_SLOW_BELOW, HoldDemo, hold_lines
from yor_host.arm.model import YorModel

TRAVEL_M = 0.36
TOP = YorModel.load().lift_top_in_base_m(TRAVEL_M)


def _truth(t: float, sim_t: float, ee_y: float, base_y: float) -> SimpleNamespace:
    """The EE at (0.5, ee_y, 0.9) in the world, in both frames (MuJoCo's world and, relative to
    the lift top, on the base plant's pose), the base at (0, base_y, 0)."""
    rel = [0.5 - TOP[0], ee_y - base_y - TOP[1], 0.9 - TOP[2], 1.0, 0.0, 0.0, 0.0]
    return SimpleNamespace(ee_world={"left": [0.5, ee_y, 0.9, 1.0, 0.0, 0.0, 0.0]},
                           ee_lift_top={"left": rel}, base_pose=[0.0, base_y, 0.0],
                           lift_height_m=TRAVEL_M, sim_time_s=sim_t)


@pytest.mark.parametrize("rate", [1.0, 0.4])
def test_the_figures_and_a_slow_simulator_said(tmp_path: Path, rate: float) -> None:
    demo = HoldDemo(tmp_path, lambda _s: None)
    ref = _truth(0.0, 0.0, 0.0, 0.0)
    # 2 s: the base 0.16 m to the right; the EE off by up to 6 mm in the first second only.
    buf = [(k / 100, _truth(k / 100, rate * k / 100, 0.006 * (k < 100) * k / 100,
                            -0.08 * k / 100)) for k in range(201)]
    marks = [("right", 0.0), ("back_left", 1.0), ("end", 2.01)]
    demo._measure(ref, buf, marks)
    r = demo.hold
    assert r.ee_world_deviation_mm["left"] == pytest.approx(5.94, abs=0.01)
    assert r.ee_world_deviation_on_plant_mm["left"] == pytest.approx(5.94, abs=0.01)
    assert r.phase_deviation_mm["right"] == pytest.approx(5.94, abs=0.01)
    assert r.phase_deviation_mm["back_left"] == pytest.approx(0.0, abs=1e-9)
    assert r.base_travel_m == pytest.approx(0.16, abs=1e-9)
    assert r.sim_real_time_factor == pytest.approx(rate)
    demo._judge()
    demo.close()
    slow = [p for p in r.problems if "real time" in p]
    assert bool(slow) == (rate < SIM_SLOW_BELOW), r.problems
    assert not any("goal" in p for p in r.problems)  # 5.9 mm: within the 10 mm goal
    assert f"{rate:.2f}x real time" in "\n".join(hold_lines(r.to_dict()))
