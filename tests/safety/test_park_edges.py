"""The park poses and the at-rest check (host/yor_host/safety/park.py) at their edges (found by
mutation testing, scripts/mutation.py): the seat presses into the rest, away from the approach;
a measurement of the wrong shape is refused whichever of q and qd it is; "within" the tolerance
includes it."""

from __future__ import annotations

import numpy as np
import pytest

from yor_host.safety.park import (
    PARK_TOLERANCE_RAD,
    allowed_rest_contacts,
    approach_pose,
    park_error,
    park_pose,
    seat_pose,
)


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_seat_lies_past_the_park_pose_on_the_side_away_from_the_approach(side: str) -> None:
    park, seat, approach = park_pose(side), seat_pose(side), approach_pose(side)
    pressed = np.flatnonzero(np.abs(seat - park) > 1e-9)
    assert pressed.tolist() == [1, 2, 4]  # J2, J3 and J5 lean the arm on the pads
    for j in pressed:
        assert np.sign(seat[j] - park[j]) == -np.sign(approach[j] - park[j]), j
    # Without a rest the arm would reach the seat: out of the park tolerance, so it is found.
    assert park_error(side, seat, np.zeros(6)) != ""


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_measurement_of_the_wrong_shape_is_refused_whichever_it_is(side: str) -> None:
    q, qd = park_pose(side), np.zeros(6)
    assert park_error(side, q, qd) == ""
    assert "no valid measurement" in park_error(side, q[:5], qd)
    assert "no valid measurement" in park_error(side, q, qd[:5])
    assert "no valid measurement" in park_error(side, q, [*qd[:5], float("nan")])


def test_a_joint_exactly_at_the_tolerance_is_within_it() -> None:
    q = park_pose("left")
    q[1] += PARK_TOLERANCE_RAD
    err = abs(float(q[1] - park_pose("left")[1]))
    assert park_error("left", q, np.zeros(6), tolerance_rad=err) == ""
    assert "joint 2" in park_error("left", q, np.zeros(6), tolerance_rad=err * (1 - 1e-9))


def test_only_the_arms_own_contacts_with_its_own_rest_are_allowed_whichever_order() -> None:
    pairs = ["left_park_rest|left_link6", "left_link5|left_park_rest",  # the park's own contacts
             "right_link1|left_park_rest", "left_park_rest|right_link2",  # the other arm on it
             "left_link2|left_link4", "right_park_rest|left_link6"]  # self-collision, other rest
    assert allowed_rest_contacts("left", pairs) == pairs[2:]
    assert allowed_rest_contacts("right", ["right_link3|right_park_rest"]) == []
