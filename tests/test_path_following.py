"""LOS path following (shiptrack.control.path_following) in the readable sampled loop.

A 32 m monohull (the paper's, linear damping) follows a straight leg at 3 m/s
in a 0.4 m/s cross-current.  Plain LOS settles off the path, ILOS and ALOS on it
(Fossen 2021, Sec. 12.4; Fossen 2023); the command never has a sway part.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.blocks import Estimate
from shiptrack.control.guidance import LineOfSight
from shiptrack.control.path_following import PathFollowing
from shiptrack.control.windup import SurgeYawBudget
from shiptrack.sim.sampled_loop import LoopOptions, simulate_sampled
from shiptrack.world.actuators import Actuators
from shiptrack.world.current import ConstantCurrent
from shiptrack.world.environment import Environment
from shiptrack.world.reference import Line
from shiptrack.world.vessel_library import load

SPEED = 3.0
WAYPOINTS = [[0.0, 0.0], [5000.0, 0.0]]


@pytest.fixture(scope="module")
def vessel():
    return load("monohull-32m").vessel()


def _run(vessel, kind, **gains):
    law = LineOfSight(kind, lookahead=60.0, **gains)
    controller = PathFollowing(
        WAYPOINTS, SPEED, law, vessel.M, vessel.D, period=0.5, radius=20.0,
        heading_bandwidth=0.2, speed_bandwidth=0.1,
        reference=Line(np.zeros(3), np.array([SPEED, 0.0, 0.0])))
    env = Environment(current=ConstantCurrent(speed=0.4, direction=math.pi / 2))
    return simulate_sampled(controller, vessel, [0.0, 30.0, 0.0], [SPEED, 0.0, 0.0],
                            environment=env, options=LoopOptions(t_final=900.0, rtol=1e-6,
                                                                 atol=1e-6))


@pytest.fixture(scope="module")
def runs(vessel):
    return {kind: _run(vessel, kind, **gains) for kind, gains in
            [("los", {}), ("ilos", {"kappa": 0.4}), ("alos", {"gamma": 0.0004})]}


def _late_cross(result):
    late = result.t > 700.0
    return result.eta[late, 1]   # the leg runs north along y = 0: y_e is the east position


def test_runs_complete_and_command_no_sway(runs):
    for kind, result in runs.items():
        assert result.status == "ok", (kind, result.message)
        assert np.all(result.tau_command[:, 1] == 0.0), kind


def test_plain_los_keeps_an_offset_downstream(runs):
    offset = _late_cross(runs["los"])
    # The current pushes east (+y); plain LOS settles east of the path by metres.
    assert np.all(offset > 2.0)
    assert np.ptp(offset) < 0.5   # settled


@pytest.mark.parametrize("kind", ["ilos", "alos"])
def test_integral_and_adaptive_los_remove_the_offset(runs, kind):
    cross = _late_cross(runs[kind])
    assert np.mean(np.abs(cross)) < 0.2 * np.mean(np.abs(_late_cross(runs["los"])))
    assert np.mean(np.abs(cross)) < 0.5


def test_surge_speed_is_held(runs):
    late = runs["alos"].t > 300.0
    assert np.mean(runs["alos"].nu[late, 0]) == pytest.approx(SPEED, rel=0.01)


def test_reported_cross_track_error_matches_the_geometry(runs):
    result = runs["alos"]
    reported = result.signals["cross_track_error"]
    # Reported at each tick from the state the controller saw (the true state here).
    assert reported == pytest.approx(result.eta[:, 1], abs=1e-9)


def test_switches_legs_and_stops_after_the_last_waypoint(vessel):
    controller = PathFollowing([[0.0, 0.0], [300.0, 0.0], [300.0, 300.0]], SPEED,
                               LineOfSight("los", lookahead=40.0), vessel.M, vessel.D,
                               period=0.5, radius=30.0)
    state = controller.initial_state()
    _, state = controller.step(state, Estimate([280.0, 1.0, 0.0], [SPEED, 0, 0]), 0.0)
    assert state.leg == 1
    command, state = controller.step(state, Estimate([300.0, 310.0, 1.5], [SPEED, 0, 0]), 1.0)
    assert state.done
    # Past the end the speed command is zero: the surge loop brakes.
    assert command[0] < 0.0


def test_bad_waypoints_are_refused(vessel):
    with pytest.raises(ValueError, match="same point"):
        PathFollowing([[0, 0], [0, 0], [1, 1]], SPEED, LineOfSight(), vessel.M, vessel.D, 0.5)
    with pytest.raises(ValueError, match="speed"):
        PathFollowing(WAYPOINTS, -1.0, LineOfSight(), vessel.M, vessel.D, 0.5)


# ---------------------------------------------------------------- anti-windup (issue 21)
def _saturated(vessel, budget, *, surge_limit, yaw_limit, psi0, t_final):
    """From rest on a 5 km leg north, the plant's force limited per axis (the loop's
    Actuators); the controller saturates to ``budget`` (None: no anti-windup)."""
    controller = PathFollowing(
        WAYPOINTS, SPEED, LineOfSight("los", lookahead=60.0), vessel.M, vessel.D, period=0.5,
        heading_bandwidth=0.2, speed_bandwidth=0.1, budget=budget,
        reference=Line(np.zeros(3), np.array([SPEED, 0.0, 0.0])))
    return simulate_sampled(controller, vessel, [0.0, 0.0, psi0], [0.0, 0.0, 0.0],
                            actuators=Actuators(limit=[surge_limit, math.inf, yaw_limit]),
                            options=LoopOptions(t_final=t_final))


def _settling_time(t, x, target, tol):
    """The last time ``|x - target| > tol`` (0 if never)."""
    bad = np.nonzero(np.abs(x - target) > tol)[0]
    return float(t[bad[-1]]) if bad.size else 0.0


@pytest.fixture(scope="module")
def surge_runs(vessel):
    """Surge force limited to 1.05 D11 U_d: the start from rest saturates for about 17 s."""
    limit = 1.05 * vessel.D[0, 0] * SPEED
    box = SurgeYawBudget.box([-limit, -1e12], [limit, 1e12])
    return {name: _saturated(vessel, budget, surge_limit=lim, yaw_limit=math.inf, psi0=0.0,
                             t_final=200.0)
            for name, budget, lim in [("windup", None, limit), ("anti-windup", box, limit),
                                      ("unlimited", None, math.inf)]}


def test_surge_integral_stays_bounded_and_the_speed_recovers_sooner(vessel, surge_runs):
    peak = {k: np.max(np.abs(r.signals["speed_integral"])) for k, r in surge_runs.items()}
    # The force limit makes the speed lag, and without anti-windup the integral of the speed
    # error keeps growing: above the peak of the loop with no limit at all (its linear
    # transient).  With conditional integration it stays below that peak.
    assert peak["windup"] > peak["unlimited"] > peak["anti-windup"]
    settle = {k: _settling_time(r.t, r.nu[:, 0], SPEED, 0.01 * SPEED)
              for k, r in surge_runs.items()}
    # Recovery: the wound-up integral holds the speed above 1.01 U_d, at the top speed the
    # limit allows (1.05 U_d), until it unwinds; the clamped one settles in less than half.
    assert settle["anti-windup"] < 0.5 * settle["windup"]
    overshoot = {k: np.max(r.nu[:, 0]) - SPEED for k, r in surge_runs.items()}
    assert overshoot["anti-windup"] < 0.7 * overshoot["windup"]
    # The command never leaves the budget with anti-windup; without, it does.
    limit = 1.05 * vessel.D[0, 0] * SPEED
    assert np.max(surge_runs["anti-windup"].tau_command[:, 0]) <= limit + 1e-6
    assert np.max(surge_runs["windup"].tau_command[:, 0]) > limit


@pytest.fixture(scope="module")
def heading_runs(vessel):
    """Starting 90 degrees off the leg with the yaw moment limited to 4e5 N m (the autopilot
    asks for 5e6 N m)."""
    box = SurgeYawBudget.box([-1e12, -4e5], [1e12, 4e5])
    return {name: _saturated(vessel, budget, surge_limit=math.inf, yaw_limit=4e5,
                             psi0=math.pi / 2, t_final=250.0)
            for name, budget in [("windup", None), ("anti-windup", box)]}


def test_heading_integral_stays_bounded_and_the_turn_does_not_overshoot_the_leg(heading_runs):
    peak = {k: np.max(np.abs(r.signals["heading_integral"])) for k, r in heading_runs.items()}
    assert peak["anti-windup"] < 0.2 * peak["windup"]
    # It sets off east (+y) and turns back onto the leg; the wound-up heading integral carries
    # it far across to the west side, the clamped one barely.
    far_side = {k: -np.min(r.eta[:, 1]) for k, r in heading_runs.items()}
    assert far_side["windup"] > 50.0
    assert far_side["anti-windup"] < 0.15 * far_side["windup"]
    assert np.max(np.abs(heading_runs["anti-windup"].tau_command[:, 2])) <= 4e5


@pytest.mark.parametrize("kind", ["los", "ilos", "alos", "ilos-saturated"])
def test_compiled_form_matches_the_readable_block(vessel, kind):
    """The compiled loop runs PathFollowing's compiled form (sim/compiled/blocks/los.py);
    "ilos-saturated": a yaw and surge budget that binds in the turns and an ILOS integral
    held at its bound, so the saturation, the clamping and the projection all run."""
    from shiptrack.sim.compiled.sampled import simulate_sampled_compiled

    saturated = kind == "ilos-saturated"
    law = LineOfSight(kind.split("-")[0], lookahead=40.0, kappa=0.4, gamma=0.0004,
                      max_crab=0.02 if saturated else math.pi / 4)
    budget = SurgeYawBudget.box([-8e4, -2e6], [8e4, 2e6]) if saturated else None
    controller = PathFollowing(
        [[0.0, 0.0], [400.0, 0.0], [400.0, 300.0], [0.0, 300.0]], SPEED, law, vessel.M,
        vessel.D, period=0.5, radius=30.0, heading_bandwidth=0.2, speed_bandwidth=0.1,
        reference=Line(np.zeros(3), np.array([SPEED, 0.0, 0.0])), budget=budget)
    env = Environment(current=ConstantCurrent(speed=0.4, direction=math.pi / 3))
    args = (controller, vessel, [0.0, 30.0, 0.0], [SPEED, 0.0, 0.0])
    kw = {"environment": env, "options": LoopOptions(t_final=400.0, rtol=1e-8, atol=1e-8)}
    readable = simulate_sampled(*args, **kw)
    compiled = simulate_sampled_compiled(*args, **kw)
    assert readable.status == compiled.status == "ok"
    assert readable.signals["leg"][-1] >= 2            # it turned two corners
    assert np.max(np.abs(readable.eta[:, :2] - compiled.eta[:, :2])) < 1e-6
    assert np.max(np.abs(readable.signals["leg"] - compiled.signals["leg"])) == 0
    assert readable.signals["cross_track_error"] == pytest.approx(
        compiled.signals["cross_track_error"], abs=1e-6)
    for name in ("heading_integral", "speed_integral", "guidance_state"):
        assert readable.signals[name] == pytest.approx(compiled.signals[name], abs=1e-6), name
    if saturated:   # what the case is for
        assert np.max(np.abs(readable.tau_command[:, 2])) == pytest.approx(2e6)
        assert np.max(np.abs(readable.signals["guidance_state"])) == pytest.approx(
            law.integral_bound)
