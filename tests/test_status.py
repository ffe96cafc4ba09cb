"""Runs that go wrong end with a status and a reason, never an exception."""

from __future__ import annotations

import numpy as np

from shiptrack import Status, load_scenario
from shiptrack.sim.continuous import simulate_reference
from shiptrack.world.reference import Sinusoid


def test_divergence_ends_with_diverged_status():
    """A slightly positive k2 (no singularity yet) drives the ship away: 'diverged'."""
    r = simulate_reference(load_scenario("paper-fig1", {
        "controller.k2": 1e-3, "simulation.t_final": 60.0,
        "simulation.divergence_bound": 100.0,
    }))
    assert r.status is Status.DIVERGED and not r.success
    assert "100 m" in r.message and "k2 < 0" in r.message
    assert abs(np.abs(r.e[-1, :2]).max() - 100.0) < 1e-6
    assert r.t[-1] < 60.0


def test_start_beyond_divergence_bound_is_diverged_at_t0():
    r = simulate_reference(load_scenario("paper-fig1", {"simulation.divergence_bound": 1.0}))
    assert r.status is Status.DIVERGED
    assert r.t[-1] == 0.0


class _BrokenReference(Sinusoid):
    """A user reference that turns non-finite after 1 s."""

    def evaluate(self, t):
        eta_d, v, a = super().evaluate(t)
        if t > 1.0:
            return eta_d * np.nan, v, a
        return eta_d, v, a


def test_solver_failure_is_a_result():
    sc = load_scenario("paper-fig1", {"simulation.t_final": 3.0, "controller.k2": -10.0})
    ref = _BrokenReference(amplitude=[10, 10, 0.5], omega=0.3, phase=[0, np.pi / 2, 0])
    from dataclasses import replace

    r = simulate_reference(replace(sc, reference=ref))
    assert r.status is Status.SOLVER_FAILED
    assert r.message.startswith("solver failed") or "raised" in r.message
    assert r.t[-1] <= 1.0 + 1e-9
    assert np.all(np.isfinite(r.eta))


def test_filter_singularity_status_for_printed_gain():
    r = simulate_reference(load_scenario("paper-fig1-as-printed"))
    assert r.status is Status.FILTER_SINGULAR
    assert np.abs(r.theta[-1]).max() >= np.pi / 2 - 1e-3
    assert r.t[-1] < 1e-5
