"""Heading wrap-around (erratum: the paper does not wrap e_3)."""

from __future__ import annotations

import numpy as np
import pytest

from shiptrack import load_scenario
from shiptrack.sim.continuous import simulate_reference


@pytest.mark.parametrize(
    ("k2", "feedback", "form"),
    [(-3e6, "output", "auto"), (-10.0, "output", "xi"), (-10.0, "full-state", "theta")],
)
def test_two_pi_heading_offset_does_not_turn_a_circle(k2, feedback, form):
    """Start at psi = 0.5 + 2 pi: the ship settles at psi_d + 2 pi without a full turn."""
    sc = load_scenario("paper-fig1", {
        "initial.eta": [5.0, 5.0, 0.5 + 2 * np.pi], "controller.k2": k2,
        "controller.feedback": feedback, "simulation.filter_form": form,
        "simulation.t_final": 40.0, "simulation.output_dt": 0.05,
    })
    r = simulate_reference(sc)
    assert r.success, r.message
    # Never more than a small fraction of a turn away from where it started.
    assert np.abs(r.eta[:, 2] - r.eta[0, 2]).max() < 1.5
    # The wrapped error converges, and the ship's heading equals psi_d + 2 pi.
    assert abs(r.e[-1, 2]) < 1e-3
    assert r.eta[-1, 2] - r.eta_d[-1, 2] == pytest.approx(2 * np.pi, abs=1e-3)
    # Same trajectory as the start without the offset (heading is periodic).
    ref = simulate_reference(load_scenario("paper-fig1", {
        "controller.k2": k2, "controller.feedback": feedback,
        "simulation.filter_form": form, "simulation.t_final": 40.0,
        "simulation.output_dt": 0.05,
    }))
    np.testing.assert_allclose(r.eta[:, :2], ref.eta[:, :2], atol=1e-5)
