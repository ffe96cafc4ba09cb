"""Gain selection for ``k2``: the paper's eqs (17)-(18) and corrected sufficient bounds.

With the ``M_eta`` factor restored (erratum to eq 14), the closed loop gives

``V' = -|Atan e|^2 - |Atan f|^2 + s^T Q s + s^T tau_eta_w``,
``Q = M_eta (C_e + k2 I) - C_chr(alpha) - D_eta``,

so ``V' < 0`` whenever the symmetric part of ``Q`` is negative definite over the
reachable set ``|Atan e_i|, |Atan f_i| < pi/2``, ``||eta_d'|| <= max``.  The bounds
below are sufficient, not necessary: numerically the paper's scenario converges
for every ``k2 <= -1.5`` (``docs/paper-errata.md``).

In eqs (17)-(19) the symbol printed as "tau" is pi: ``||alpha|| <= ||Atan f|| +
||Atan e|| + ||eta_d'||`` with each atan below pi/2 per axis.
"""

from __future__ import annotations

import math

import numpy as np

from shiptrack.model.vessel import Vessel

__all__ = [
    "coriolis_constant",
    "k2_eq17",
    "k2_eq18",
    "k2_sufficient_generic",
    "k2_sufficient_block",
    "k2_sufficient",
]


def coriolis_constant(vessel: Vessel) -> float:
    """``C_M`` of Property 4 for the Christoffel form: ``|m11 - m22| / sqrt(3)``.

    Valid for diagonal ``M`` (the paper's assumption).
    """
    m11, m22, _ = vessel.m
    return abs(m11 - m22) / math.sqrt(3.0)


def k2_eq17(vessel: Vessel, max_ref_speed: float, k1: float = 1.0) -> float:
    """``k2`` of eq (17) as printed (with "tau" read as pi): ``-1 - k1 - C_M (pi + max||eta_d'||)``.

    The paper's derivation drops the ``M_eta`` factor, so this value does not
    by itself guarantee ``V' < 0``; it is negative, unlike the printed ``+3e6``.
    Eq (19) with pi is itself not a valid bound: ``||alpha||`` can reach
    ``sqrt(3) pi/2 * 2 + ||eta_d'||``, so ``||C_chr(alpha)||`` exceeds
    ``C_M (pi + max||eta_d'||)`` by up to ~29 % (``tests/test_gain_sign.py::
    test_eq19_needs_sqrt3_pi_not_pi``); :func:`k2_sufficient_generic` uses ``sqrt(3) pi``.
    """
    if k1 <= 0:
        raise ValueError(f"k1 must be > 0, got {k1}")
    return -1.0 - k1 - coriolis_constant(vessel) * (math.pi + max_ref_speed)


def k2_eq18(
    vessel: Vessel, max_ref_speed: float, tau_w_max: float, eps: float, k1: float = 1.0
) -> float:
    """``k2`` of eq (18): eq (17) minus ``tau_w,max^2 / (4 eps)``."""
    if eps <= 0:
        raise ValueError(f"eps must be > 0, got {eps}")
    return k2_eq17(vessel, max_ref_speed, k1) - tau_w_max**2 / (4.0 * eps)


def k2_sufficient_generic(vessel: Vessel, max_ref_speed: float) -> float:
    """Norm-based sufficient bound with ``M_eta`` kept (NOTES):

    ``k2 <= -(sqrt(m_max m_min) + C_M abar - d_min) / m_min``,
    ``abar = sqrt(3) pi + max||eta_d'||``.
    """
    m, d = vessel.m, vessel.d
    abar = math.sqrt(3.0) * math.pi + max_ref_speed
    return -(math.sqrt(m.max() * m.min()) + coriolis_constant(vessel) * abar - d.min()) / m.min()


def k2_sufficient_block(vessel: Vessel, max_ref_speed: float) -> float:
    """Tighter bound from the surge/sway and yaw blocks (NOTES), the smaller of

    ``-1/2 - sqrt(m22/m11)/2 - (|Delta| (pi + max||eta_d'||)/2 - d11) / m11`` and
    ``-1 + d33/m33``.
    """
    m11, m22, m33 = vessel.m
    d11, _, d33 = vessel.d
    delta = abs(m11 - m22)
    xy = -0.5 - math.sqrt(m22 / m11) / 2 - (delta * (math.pi + max_ref_speed) / 2 - d11) / m11
    yaw = -1.0 + d33 / m33
    return min(xy, yaw)


def k2_sufficient(vessel: Vessel, max_ref_speed: float) -> float:
    """The less conservative of the two sufficient bounds (the larger value)."""
    if not vessel.is_diagonal:
        raise ValueError("the closed-form bounds assume diagonal M and D")
    return max(
        k2_sufficient_generic(vessel, max_ref_speed), k2_sufficient_block(vessel, max_ref_speed)
    )


def quadratic_form_max_eig(
    vessel: Vessel, k2: float, psi: float, Ce: np.ndarray, alpha: np.ndarray
) -> float:
    """Largest eigenvalue of the symmetric part of ``Q`` at one state (for checks)."""
    from shiptrack.model.dynamics import coriolis_earth_christoffel, damping_earth, mass_earth

    Q = (
        mass_earth(vessel.M, psi) @ np.diag(Ce + k2)
        - coriolis_earth_christoffel(vessel.M, psi, alpha)
        - damping_earth(vessel.D, psi)
    )
    return float(np.linalg.eigvalsh(0.5 * (Q + Q.T)).max())
