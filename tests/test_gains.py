"""Gain bounds: eqs (17)-(18) as printed and the corrected sufficient bounds."""

from __future__ import annotations

import numpy as np
import pytest

from shiptrack import monohull_32m, monohull_32m_ocr, paper_reference
from shiptrack.control import gains
from shiptrack.model.vessel import Vessel

VESSELS = [monohull_32m(), monohull_32m_ocr()]


def _reachable_states(vessel: Vessel, n: int, seed: int, max_speed: float):
    """Random (psi, C_e, alpha) in the set the Lyapunov argument must cover."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        psi = rng.uniform(-np.pi, np.pi)
        e = rng.standard_normal(3) * rng.choice([0.1, 1.0, 10.0])
        theta = rng.uniform(-np.pi / 2, np.pi / 2, 3)
        direction = rng.standard_normal(3)
        eta_d_dot = direction / np.linalg.norm(direction) * rng.uniform(0, max_speed)
        alpha = -theta - np.arctan(e) + eta_d_dot
        yield psi, 1.0 / (1.0 + e * e), alpha


@pytest.mark.parametrize("vessel", VESSELS, ids=lambda v: v.name)
def test_sufficient_bound_makes_quadratic_form_negative(vessel):
    """At k2 = k2_sufficient, sym(M_eta (C_e + k2 I) - C_chr(alpha) - D_eta) < 0.

    This is the quadratic term of the corrected eq (14)."""
    speed = paper_reference().max_speed
    k2 = gains.k2_sufficient(vessel, speed)
    worst = max(
        gains.quadratic_form_max_eig(vessel, k2, psi, Ce, alpha)
        for psi, Ce, alpha in _reachable_states(vessel, 3000, 1, speed)
    )
    assert worst < 0.0


@pytest.mark.parametrize("vessel", VESSELS, ids=lambda v: v.name)
def test_bounds_are_conservative(vessel):
    """At k2 = -1.5, which converges in simulation, the quadratic form is indefinite somewhere:
    the bounds are sufficient, not necessary (NOTES)."""
    speed = paper_reference().max_speed
    worst = max(
        gains.quadratic_form_max_eig(vessel, -1.5, psi, Ce, alpha)
        for psi, Ce, alpha in _reachable_states(vessel, 3000, 2, speed)
    )
    assert worst > 0.0
    assert gains.k2_sufficient(vessel, speed) < -1.5


def test_block_bound_matches_hand_computation():
    """OCR reading: xy block -1/2 - sqrt(m22/m11)/2 - (|D|(pi+a)/2 - d11)/m11, yaw -1 + d33/m33."""
    v = monohull_32m_ocr()
    a = 3.0
    m11, m22, m33, d11, d33 = 120e3, 1779e3, 636e5, 215e2, 802e4
    xy = -0.5 - np.sqrt(m22 / m11) / 2 - ((m22 - m11) * (np.pi + a) / 2 - d11) / m11
    assert gains.k2_sufficient_block(v, a) == pytest.approx(min(xy, -1 + d33 / m33), rel=1e-12)
    assert gains.coriolis_constant(v) == pytest.approx((m22 - m11) / np.sqrt(3), rel=1e-12)


def test_eq17_is_negative_and_printed_gains_violate_eq18():
    """Eq (17) yields a negative k2 (the printed +3e6 has the wrong sign), and the printed
    k2 = 5e6 with eps = 0.1 and tau_w,max = 2e6 does not satisfy eq (18)."""
    v = monohull_32m_ocr()
    speed = paper_reference().max_speed
    assert gains.k2_eq17(v, speed) < 0
    k2_18 = gains.k2_eq18(v, speed, tau_w_max=2e6, eps=0.1)
    assert k2_18 < -1e12  # tau_w^2/(4 eps) = 1e13 dominates
    # Neither the printed +5e6 nor its negative reaches the gain that (18) demands.
    assert 5e6 > k2_18 and -5e6 > k2_18


def test_invalid_arguments_raise():
    v = monohull_32m()
    with pytest.raises(ValueError, match="k1"):
        gains.k2_eq17(v, 3.0, k1=0.0)
    with pytest.raises(ValueError, match="eps"):
        gains.k2_eq18(v, 3.0, 2e6, eps=0.0)
