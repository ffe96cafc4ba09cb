"""The paper's Figures 1 and 2, reproduced with the corrected design (section 4)."""

from __future__ import annotations

import numpy as np
import pytest

from shiptrack import load_scenario, simulate
from shiptrack.io.report import settling_time


@pytest.fixture(scope="module")
def fig1():
    return simulate(load_scenario("paper-fig1"))


def test_figure1_converges_to_roundoff(fig1):
    """Figure 1 (k2 = -3e6, OCR parameters): errors below 1e-6 after 40 s."""
    assert fig1.success, fig1.message
    late = fig1.t >= 40.0
    assert np.abs(fig1.e[late]).max() < 1e-6


def test_figure1_settles_within_5cm_by_8s(fig1):
    """x and y within 5 cm by 8 s, psi within 0.01 rad (NOTES: ~5.5 s, 4.3 s, 4 s)."""
    t_x = settling_time(fig1.t, fig1.e[:, 0], 0.05)
    t_y = settling_time(fig1.t, fig1.e[:, 1], 0.05)
    t_psi = settling_time(fig1.t, fig1.e[:, 2], 0.01)
    assert t_x is not None and t_x <= 8.0
    assert t_y is not None and t_y <= 8.0
    assert t_psi is not None and t_psi <= 8.0
    # The measured values match the notes' independent run to within a sample or two.
    assert t_x == pytest.approx(5.5, abs=0.2)
    assert t_y == pytest.approx(4.3, abs=0.2)
    assert t_psi == pytest.approx(4.0, abs=0.2)


def test_figure1_decays_exponentially(fig1):
    """Between 2 s and 15 s log|e_x| falls linearly: the convergence is exponential."""
    window = (fig1.t >= 2.0) & (fig1.t <= 15.0)
    slope, _ = np.polyfit(fig1.t[window], np.log(np.abs(fig1.e[window, 0])), 1)
    residual = np.log(np.abs(fig1.e[window, 0])) - np.polyval(
        np.polyfit(fig1.t[window], np.log(np.abs(fig1.e[window, 0])), 1), fig1.t[window]
    )
    assert slope < -0.5
    assert np.abs(residual).max() < 1.0


@pytest.fixture(scope="module")
def fig2():
    return simulate(load_scenario("paper-fig2"))


def test_figure2_errors_bounded(fig2):
    """Figure 2: under +-2e6 held 0.1 s, k2 = -5e6, errors stay small after 20 s.

    NOTES saw about 0.13 m, 0.07 m and 0.006 rad; this run (seed 1) measured
    0.118 m, 0.081 m and 0.0036 rad.  Bounds leave margin for the seed.
    """
    assert fig2.success, fig2.message
    late = fig2.t >= 20.0
    peak = np.abs(fig2.e[late]).max(axis=0)
    assert peak[0] < 0.2 and peak[1] < 0.2 and peak[2] < 0.01
    # ... and the disturbance really acted: bounded away from zero.
    assert peak[0] > 0.01 and peak[1] > 0.01
    assert np.abs(fig2.tau_w).max(axis=0) == pytest.approx([2e6, 2e6, 2e6], rel=0.01)


def _short_fig2(seed: int):
    return simulate(load_scenario(
        "paper-fig2", {"simulation.t_final": 3.0, "disturbance.seed": seed}
    ))


def test_figure2_reproducible_by_seed():
    """The same seed gives the same run bit for bit; another seed does not."""
    a, b, c = _short_fig2(7), _short_fig2(7), _short_fig2(8)
    np.testing.assert_array_equal(a.eta, b.eta)
    np.testing.assert_array_equal(a.tau_w, b.tau_w)
    assert np.abs(a.eta - c.eta).max() > 1e-4
