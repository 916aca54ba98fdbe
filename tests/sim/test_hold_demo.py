"""``yor demo hold`` (hil_sim.hold_demo): its report, and behind ``-m slow`` the whole run (three
processes) with ``--reach``: the EE held in the world while the base moves, then a world target
beyond the arm's reach from where the base stands reached by the whole body (``arm_pose_world``
through the runtime, on the simulator's ground truth)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from hil_sim.hold_demo import (
    REACH_SIDE_M,
    REACH_TOLERANCE_M,
    HoldDemo,
    HoldResult,
    ee_on_plant,
    hold_lines,
)
from yor_host.arm.model import YorModel


def _result(**reach: object) -> HoldResult:
    r = HoldResult(ee_world_deviation_mm={"left": 12.5}, ee_world_deviation_p95_mm={"left": 9.0},
                   ee_world_rotation_deg={"left": 0.4}, base_travel_m=0.64,
                   base_rotation_rad=0.8)
    r.reach = {"target_offset_m": REACH_SIDE_M, "reached": True, "seconds_to_reach": 1.7,
               "ee_error_mm": 7.8, "ee_error_min_mm": 5.7, "base_travel_m": 0.41,
               "right_ee_moved_mm": 67.3, "right_ee_final_mm": 4.2,
               "ee_error_on_plant_mm": 3.1, "right_ee_moved_on_plant_mm": 12.0, **reach}
    return r


def test_the_report_says_what_the_reach_did() -> None:
    lines = hold_lines(_result().to_dict())
    reach = [ln for ln in lines if "whole-body reach" in ln]
    assert reach == ["  whole-body reach 40 cm to the side: within 10 mm after 1.7 s; the EE "
                     "7.8 mm from its world target at the end (closest 5.7 mm), the base moved "
                     "0.41 m, the right EE at most 67.3 mm from where it was (4.2 mm at the end); "
                     "on the base plant's pose: the EE 3.1 mm from its target, the right EE at "
                     "most 12.0 mm"]
    assert not any("whole-body reach" in ln for ln in hold_lines(HoldResult().to_dict()))


def test_a_reach_that_never_came_to_rest_at_its_target_is_a_problem() -> None:
    demo = HoldDemo.__new__(HoldDemo)  # the judge alone: no processes
    demo.reach = True
    demo.hold = _result(reached=False, seconds_to_reach=None, ee_error_min_mm=31.0)
    demo._judge()
    assert any(p.startswith(f"the whole-body reach did not bring the EE within "
                            f"{REACH_TOLERANCE_M * 1000:g} mm") and "closest 31.0 mm" in p
               for p in demo.hold.problems), demo.hold.problems
    demo.hold = _result()
    demo._judge()
    assert not any("reach" in p for p in demo.hold.problems)
    demo.hold = _result(ee_error_mm=27.5)  # it came, then the base's stop carried it past
    demo._judge()
    assert any("came to rest 27.5 mm from it" in p for p in demo.hold.problems)


@pytest.mark.slow
def test_yor_demo_hold_with_the_reach_end_to_end() -> None:
    p = subprocess.run([sys.executable, "-m", "yor_host.cli", "demo", "hold", "--reach",
                        "--json"], capture_output=True, text=True, timeout=900)
    obj = json.loads(p.stdout)
    assert obj["ok"] and p.returncode == 0, (obj["errors"], obj["problems"])
    assert obj["base_travel_m"] > 0.3 and obj["samples"] > 100
    reach = obj["reach"]
    # Came within the tolerance of the world target (where it comes to rest after the base's
    # stop is a figure, 7-28 mm in the runs so far: a problem line, not asserted).
    assert reach["reached"] and reach["ee_error_min_mm"] < REACH_TOLERANCE_M * 1000
    assert reach["base_travel_m"] > 0.1  # the base moved for it: the arm alone could not


def test_the_ee_on_the_plant_is_the_lift_top_on_the_plants_pose_then_the_arm() -> None:
    top = YorModel.load().lift_top_in_base_m(0.3)
    ee = [0.30, 0.25, -0.10, 1.0, 0.0, 0.0, 0.0]  # relative to the lift top, its axes the base's
    want = top + np.array([0.30, 0.25, -0.10])
    at_origin = SimpleNamespace(base_pose=[0.0, 0.0, 0.0], lift_height_m=0.3,
                                ee_lift_top={"left": ee})
    assert ee_on_plant(at_origin, "left") == pytest.approx(want, abs=1e-12)
    turned = SimpleNamespace(base_pose=[1.0, 2.0, math.pi / 2], lift_height_m=0.3,
                             ee_lift_top={"left": ee})
    x, y, z = want
    assert ee_on_plant(turned, "left") == pytest.approx(np.array([1.0 - y, 2.0 + x, z]),
                                                        abs=1e-12)
    higher = SimpleNamespace(base_pose=[0.0, 0.0, 0.0], lift_height_m=0.4,
                             ee_lift_top={"left": ee})
    assert ee_on_plant(higher, "left")[2] - ee_on_plant(at_origin, "left")[2] == pytest.approx(
        0.1, abs=1e-9)  # the lift top rises with the travel
