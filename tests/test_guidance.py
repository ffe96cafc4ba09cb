"""LOS guidance (shiptrack.control.guidance) against hand-worked geometry and kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.control.guidance import (
    LineOfSight,
    heading_filter_rate,
    leg_errors,
    next_leg,
    steady_cross_track_offset,
)


def test_leg_errors_on_a_leg_to_the_north_east():
    # Leg from (0, 0) to (10, 10): pi_p = 45 deg.  The point (10, 0) is
    # 10/sqrt2 along and 10/sqrt2 to port (west of the leg's direction): y_e < 0.
    along, cross, pi_p = leg_errors([0, 0], [10, 10], [10, 0])
    assert pi_p == pytest.approx(math.pi / 4)
    assert along == pytest.approx(10 / math.sqrt(2))
    assert cross == pytest.approx(-10 / math.sqrt(2))


def test_leg_errors_sign_convention_east_of_a_northbound_leg_is_positive():
    along, cross, pi_p = leg_errors([5, 3], [105, 3], [45, 5])
    assert (along, cross, pi_p) == pytest.approx((40.0, 2.0, 0.0))
    _, cross_w, _ = leg_errors([5, 3], [105, 3], [45, 1])
    assert cross_w == pytest.approx(-2.0)


def test_leg_errors_westbound_leg():
    along, cross, pi_p = leg_errors([0, 0], [0, -20], [1, -5])
    assert pi_p == pytest.approx(-math.pi / 2)
    assert along == pytest.approx(5.0)
    # Heading west, starboard is north: x = +1 is 1 m to starboard.
    assert cross == pytest.approx(1.0)


def test_repeated_waypoint_is_refused():
    with pytest.raises(ValueError, match="two distinct waypoints"):
        leg_errors([1, 1], [1, 1], [0, 0])


WAYPOINTS = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 50.0], [104.0, 50.0], [200.0, 50.0]])


@pytest.mark.parametrize(("position", "expected"), [
    ([0.0, 0.0], 0),
    ([89.0, 3.0], 0),     # 11 m to go on leg 0, radius 10: stay
    ([91.0, -7.0], 1),    # 9 m to go (wide of the waypoint): switch
    ([101.0, 39.5], 1),   # leg 1: 10.5 m to go
    # 9.5 m to go on leg 1; leg 2 (4 m long) is then already inside the radius
    # (its along-track distance to go, 4 m, is < 10), so both switch at once.
    ([101.0, 40.5], 3),
    ([300.0, 50.0], 3),   # past the end: the last leg is never left
])
def test_along_track_switching(position, expected):
    assert next_leg(WAYPOINTS, 0, position, radius=10.0) == expected


def test_switching_never_goes_back():
    assert next_leg(WAYPOINTS, 1, [0.0, 0.0], radius=10.0) == 1


def _fly(law: LineOfSight, *, speed=2.0, current=(0.0, 0.3), t_final=1500.0, dt=0.1):
    """Kinematics on the leg (0,0)->(1e5,0): heading held at psi_d, speed through water."""
    x, y, z = 0.0, 20.0, 0.0
    vc_x, vc_y = current
    for _ in range(int(t_final / dt)):
        _, cross, pi_p = leg_errors([0, 0], [1e5, 0], [x, y])
        psi = law.heading(pi_p, cross, z)
        z += dt * law.rate(cross, z)
        x += dt * (speed * math.cos(psi) + vc_x)
        y += dt * (speed * math.sin(psi) + vc_y)
    return leg_errors([0, 0], [1e5, 0], [x, y])[1], z


def test_plain_los_keeps_the_closed_form_offset_under_a_cross_current():
    delta, speed, vc = 15.0, 2.0, 0.3
    cross, _ = _fly(LineOfSight("los", lookahead=delta), speed=speed, current=(0.1, vc))
    expected = steady_cross_track_offset(delta, speed, vc)
    assert expected == pytest.approx(delta * math.tan(math.asin(0.15)))
    assert abs(expected) > 2.0
    assert cross == pytest.approx(expected, abs=1e-3)


def test_ilos_removes_the_offset():
    cross, y_int = _fly(LineOfSight("ilos", lookahead=15.0, kappa=0.5), current=(0.1, 0.3),
                        t_final=3000.0)
    assert abs(cross) < 1e-2
    # At rest the integral alone gives the crab: atan(kappa y_int / Delta) = asin(Vc/U).
    assert math.atan(0.5 * y_int / 15.0) == pytest.approx(math.asin(0.3 / 2.0), abs=1e-3)


def test_alos_removes_the_offset_and_estimates_the_crab_angle():
    cross, beta_hat = _fly(LineOfSight("alos", lookahead=15.0, gamma=0.002), current=(0.1, 0.3),
                           t_final=3000.0)
    assert abs(cross) < 1e-2
    # Heading pi_p - beta_hat points the through-water velocity against the cross-current.
    assert beta_hat == pytest.approx(math.asin(0.3 / 2.0), abs=1e-3)


def test_no_current_no_offset_for_every_law():
    for law in (LineOfSight("los"), LineOfSight("ilos"), LineOfSight("alos", gamma=0.002)):
        cross, _ = _fly(law, current=(0.0, 0.0), t_final=1500.0)
        assert abs(cross) < 1e-2, law.kind


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match="lookahead"):
        LineOfSight("los", lookahead=0.0)
    with pytest.raises(ValueError, match="kind"):
        LineOfSight("pure-pursuit")
    with pytest.raises(ValueError, match="radius"):
        next_leg(WAYPOINTS, 0, [0, 0], radius=-1.0)
    with pytest.raises(ValueError, match="slower"):
        steady_cross_track_offset(10.0, 1.0, 1.5)


def test_heading_filter_turns_the_short_way_across_pi():
    # From 170 deg to -170 deg is +20 deg, not -340 deg.
    rate = heading_filter_rate(math.radians(170), math.radians(-170), 0.0, 0.5)
    assert rate == pytest.approx(0.5 * math.radians(20))
    # Integrated, the filter converges to the command on the circle.
    psi_f = 0.0
    for _ in range(4000):
        psi_f += 0.01 * heading_filter_rate(psi_f, 3.0, 0.0, 0.5)
    assert psi_f == pytest.approx(3.0, abs=1e-6)
