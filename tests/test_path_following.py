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
from shiptrack.sim.sampled_loop import LoopOptions, simulate_sampled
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


@pytest.mark.parametrize("kind", ["los", "ilos", "alos"])
def test_compiled_form_matches_the_readable_block(vessel, kind):
    """The compiled loop runs PathFollowing's compiled form (sim/compiled/blocks/los.py)."""
    from shiptrack.sim.compiled.sampled import simulate_sampled_compiled

    law = LineOfSight(kind, lookahead=40.0, kappa=0.4, gamma=0.0004)
    controller = PathFollowing(
        [[0.0, 0.0], [400.0, 0.0], [400.0, 300.0], [0.0, 300.0]], SPEED, law, vessel.M,
        vessel.D, period=0.5, radius=30.0, heading_bandwidth=0.2, speed_bandwidth=0.1,
        reference=Line(np.zeros(3), np.array([SPEED, 0.0, 0.0])))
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
