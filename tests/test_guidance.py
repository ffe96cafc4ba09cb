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


def test_ilos_integral_bound_is_the_crab_angle_bound():
    law = LineOfSight("ilos", lookahead=15.0, kappa=0.5, max_crab=0.3)
    bound = law.integral_bound
    # At |y_int| = bound and y_e = 0 the heading correction atan(kappa y_int / Delta) is max_crab.
    assert math.atan(0.5 * bound / 15.0) == pytest.approx(0.3, abs=1e-12)
    assert law.heading(0.0, 0.0, bound) == pytest.approx(-0.3, abs=1e-12)
    assert LineOfSight("alos").integral_bound == LineOfSight("los").integral_bound == math.inf
    for crab in (0.0, math.pi / 2, -0.1, math.nan):
        with pytest.raises(ValueError, match="max_crab"):
            LineOfSight("ilos", max_crab=crab)


def test_ilos_integral_stays_bounded_under_a_persistent_error():
    """Without the projection y_int grows as t^(1/3) under a fixed y_e; with it, it stops at
    the bound (the path follower steps the law, PathFollowing.step)."""
    from shiptrack.blocks import Estimate
    from shiptrack.control.path_following import PathFollowing

    law = LineOfSight("ilos", lookahead=10.0, kappa=0.5, max_crab=0.2)
    ctrl = PathFollowing([[0.0, 0.0], [1e6, 0.0]], 2.0, law, np.diag([100.0, 100.0, 50.0]),
                         np.diag([50.0, 50.0, 20.0]), period=0.5)
    state = ctrl.initial_state()
    unbounded = 0.0
    for k in range(4000):                  # held 5 m to starboard of the leg for 2000 s
        _, state = ctrl.step(state, Estimate([0.0, 5.0, 0.0], [2.0, 0.0, 0.0]), 0.5 * k)
        unbounded += 0.5 * law.rate(5.0, unbounded)
        assert abs(state.z) <= law.integral_bound
    assert state.z == pytest.approx(law.integral_bound, rel=1e-12)
    assert unbounded > 2.0 * law.integral_bound   # what Borhaug's form alone reaches


WRAP_CASES = [0.0, -0.0, math.pi, -math.pi, math.nextafter(math.pi, 0.0),
              math.nextafter(math.pi, 4.0), math.nextafter(-math.pi, 0.0),
              math.nextafter(-math.pi, -4.0), 3 * math.pi, -3 * math.pi, 2 * math.pi,
              -2 * math.pi, 1e-300, 0.5, -2.5, 7.0, -7.0, 100.0, -1e4, 1e6]


def _old_ssa(angle: float) -> float:
    """The ``_ssa`` that path_following.py and blocks/los.py had: Python's floored ``%``."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@pytest.mark.parametrize("angle", WRAP_CASES)
def test_wrap_angle_forms_agree_with_the_old_ssa(angle):
    """The readable and compiled ``wrap_angle`` (that replace ``_ssa``) are the same map to
    [-pi, pi), to rounding of the argument's size, and both send +-pi to -pi."""
    from shiptrack.model.dynamics import wrap_angle
    from shiptrack.sim.compiled.equations import wrap_angle as wrap_compiled

    readable = float(wrap_angle(angle))
    compiled = wrap_compiled(angle)
    assert readable == compiled                      # the same formula, bit for bit
    tol = 4 * math.ulp(max(abs(angle), math.pi))
    gap = abs(readable - _old_ssa(angle))
    assert min(gap, abs(gap - 2 * math.pi)) <= tol   # equal on the circle
    assert -math.pi - tol <= readable <= math.pi + tol
    # the two ends of a turn: the image of the same point on the circle, i.e. -pi
    if angle in (math.pi, -math.pi, 3 * math.pi, -3 * math.pi):
        assert readable == -math.pi and _old_ssa(angle) == -math.pi
    if -math.pi <= angle < math.pi and angle + math.pi < 2 * math.pi:
        assert readable == angle                     # exact inside its range (the old form
        #                                              rounded: (a + pi) - pi)


def test_wrap_angle_just_below_pi_gives_minus_pi_less_an_ulp():
    """The one edge where the forms differ: a = pi - ulp, where a + pi rounds up to 2 pi.
    The old ``_ssa`` gives exactly -pi, ``wrap_angle`` a - 2 pi, one ulp below -pi: the same
    point on the circle (both are within 1e-15 rad of pi - ulp, modulo 2 pi)."""
    from shiptrack.model.dynamics import wrap_angle

    a = math.nextafter(math.pi, 0.0)
    assert _old_ssa(a) == -math.pi
    assert float(wrap_angle(a)) == a - 2 * math.pi < -math.pi
    assert float(wrap_angle(a)) + 2 * math.pi == pytest.approx(a, abs=1e-15)
