"""The surge-yaw force budget and conditional integration (shiptrack.control.windup).

The Otter's two fixed propellers at l_y = -+0.395 m give ``tau_u = T_p + T_s`` and
``tau_r = 0.395 (T_p - T_s)`` (columns ``[1, 0, -l_y]``), a 2 x 2 invertible map:
a demand is attainable exactly when the thrusts that give it, solved here by hand,
are inside ``[f_min, f_max]``; the budget's half-planes are checked against that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.control.windup import SurgeYawBudget, clamped_integral
from shiptrack.world.thrusters import force_budget
from shiptrack.world.vessel_library import load

ARM = 0.395


@pytest.fixture(scope="module")
def otter():
    layout = load("otter").layout
    f_lo, f_hi = layout.thrust_limits()
    return SurgeYawBudget.from_layout(layout), float(f_lo[0]), float(f_hi[0])


def _thrusts(tau_u, tau_r):
    """``(T_port, T_starboard)`` of a demand, by hand."""
    diff = tau_r / ARM
    return (tau_u + diff) / 2.0, (tau_u - diff) / 2.0


def test_otter_limits_are_otter_py_bollard_pulls(otter):
    _, f_lo, f_hi = otter
    assert f_hi == pytest.approx(119.68, abs=0.01)    # otter.toml: 24.4 g / 2
    assert f_lo == pytest.approx(-66.71, abs=0.01)    # 13.6 g / 2


def test_otter_budget_contains_exactly_the_attainable_demands(otter):
    budget, f_lo, f_hi = otter
    rng = np.random.default_rng(1)
    for tau_u, tau_r in rng.uniform([-200.0, -100.0], [300.0, 100.0], size=(400, 2)):
        tp, ts = _thrusts(tau_u, tau_r)
        inside = f_lo <= tp <= f_hi and f_lo <= ts <= f_hi
        assert budget.contains(tau_u, tau_r) == inside, (tau_u, tau_r)
    # the extremes by hand: full ahead, full astern, full differential
    assert budget.yaw == pytest.approx((-ARM * (f_hi - f_lo), ARM * (f_hi - f_lo)))
    assert budget.surge_range(0.0) == pytest.approx((2 * f_lo, 2 * f_hi))


def test_otter_surge_range_at_a_yaw_moment_by_hand(otter):
    budget, f_lo, f_hi = otter
    tau_r = 30.0                        # port pushes 30 / 0.395 = 75.9 N more than starboard
    diff = tau_r / ARM
    # the port propeller saturates first going ahead, the starboard one going astern
    assert budget.surge_range(tau_r) == pytest.approx((2 * f_lo + diff, 2 * f_hi - diff))


def test_saturate_keeps_an_attainable_demand_and_gives_yaw_priority(otter):
    budget, f_lo, f_hi = otter
    assert budget.saturate(100.0, 10.0) == (100.0, 10.0)
    # 2 m/s of surge drag (155 N) plus 30 N m: port would need 115.5 N ... and more
    tau_u, tau_r = budget.saturate(200.0, 30.0)
    assert tau_r == 30.0                                  # the yaw moment is kept
    tp, ts = _thrusts(tau_u, tau_r)
    assert tp == pytest.approx(f_hi) and f_lo < ts < f_hi  # port at full ahead
    # a yaw demand beyond the extent: clipped, then the only surge force left
    tau_u, tau_r = budget.saturate(50.0, 500.0)
    assert tau_r == pytest.approx(ARM * (f_hi - f_lo))
    assert _thrusts(tau_u, tau_r) == pytest.approx((f_hi, f_lo))


def test_saturated_demands_lie_on_the_boundary(otter):
    budget, f_lo, f_hi = otter
    rng = np.random.default_rng(2)
    for tau_u, tau_r in rng.uniform([-400.0, -60.0], [400.0, 60.0], size=(200, 2)):
        su, sr = budget.saturate(tau_u, tau_r)
        assert budget.contains(su, sr)
        if not budget.contains(tau_u, tau_r):
            tp, ts = _thrusts(su, sr)
            assert min(abs(tp - f_hi), abs(tp - f_lo), abs(ts - f_hi), abs(ts - f_lo)) < 1e-9


def test_box_saturation_is_a_clip_per_axis():
    box = SurgeYawBudget.box([-100.0, -20.0], [150.0, 20.0])
    assert box.yaw == (-20.0, 20.0)
    assert box.saturate(200.0, -50.0) == (150.0, -20.0)
    assert box.saturate(-300.0, 5.0) == (-100.0, 5.0)
    assert box.saturate(10.0, 5.0) == (10.0, 5.0)


def test_a_turning_azimuth_layout_gets_the_axis_aligned_force_budget():
    layout = load("supply-vessel-azimuth").layout
    budget = SurgeYawBudget.from_layout(layout)
    lo, hi = force_budget(layout)
    assert budget.yaw == pytest.approx((lo[2], hi[2]))
    assert budget.surge_range(0.0) == pytest.approx((lo[0], hi[0]))


@pytest.mark.parametrize("integral, increment, excess, expected", [
    (1.0, 0.5, 0.0, 1.5),     # not saturated: integrate
    (1.0, -0.5, 0.0, 0.5),
    (1.0, -0.5, 10.0, 1.0),   # demand above the limit; -K_i * (-0.5) would raise it: hold
    (1.0, 0.5, 10.0, 1.5),    # the increment lowers the demand, back toward the budget
    (1.0, 0.5, -10.0, 1.0),   # below the lower limit; +0.5 lowers it further: hold
    (1.0, -0.5, -10.0, 0.5),
])
def test_conditional_integration_by_hand(integral, increment, excess, expected):
    assert clamped_integral(integral, increment, excess) == expected


def test_bad_budgets_are_refused():
    with pytest.raises(ValueError, match="center"):
        SurgeYawBudget([0.0, math.nan], [[1.0, 0.0]])
    with pytest.raises(ValueError, match="generators"):
        SurgeYawBudget([0.0, 0.0], np.zeros((0, 2)))
    with pytest.raises(ValueError, match="forward surge"):
        SurgeYawBudget.box([-10.0, -1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="tau_min"):
        SurgeYawBudget.box([10.0, -1.0], [0.0, 1.0])
