"""The atan-shaped tracking controller and its filters: paper eqs (10)-(25), corrected.

Notation (paper section 3):

* ``e = eta - eta_d`` is the tracking error; the heading error ``e_3`` is
  wrapped to ``[-pi, pi)`` before it enters ``Atan(e)`` and ``C_e``.
* ``f`` is the filter variable of eq (12).  We carry ``theta = Atan(f)``
  instead of ``f``: it is bounded, ``f = tan(theta)``, ``C_f = cos^2(theta)``,
  and ``|theta| -> pi/2`` is the filter singularity.
* ``alpha = -Atan(f) - Atan(e) + eta_d'`` so that ``eta' = s + alpha``.
* ``k = C_f^{-1} k2`` with a scalar ``k2 < 0`` (eq 17).

Errata applied (``docs/paper-errata.md``): the ``M_eta`` factor in (14), the
``eta_d''`` inside the ``M_eta(...)`` bracket of (14) and (16), the negative
sign of ``k2``, and the well-conditioned realisation of the filter (24)-(25).

As in :mod:`shiptrack.model.dynamics`, vectors are the last axis: each function also
takes stacks of samples (``psi`` (n,), ``e`` (n, 3), ...).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.dynamics import (
    coriolis_earth_christoffel,
    damping_earth,
    mass_earth,
    matvec,
    rotation,
)
from shiptrack.world.reference import tracking_error

__all__ = [
    "tracking_error",
    "atan_error",
    "filtered_error",
    "virtual_velocity",
    "control_law",
    "filter_rate",
    "output_filter_rate",
    "output_filter_theta",
    "output_filter_initial",
    "lyapunov",
    "lyapunov_rate",
]

Array = NDArray[np.float64]


def atan_error(x: ArrayLike) -> tuple[Array, Array]:
    """``Atan(x)`` of eq (11) and the diagonal of ``C_x = diag(1/(1+x_i^2))`` of eq (15)."""
    x = np.asarray(x)
    return np.arctan(x), 1.0 / (1.0 + x * x)


def filtered_error(e: ArrayLike, e_dot: ArrayLike, theta: ArrayLike) -> Array:
    """Filtered regulation error ``s = Atan(e) + Atan(f) + e'``, eq (10)."""
    return np.arctan(e) + np.asarray(theta) + np.asarray(e_dot)


def virtual_velocity(e: ArrayLike, theta: ArrayLike, eta_d_dot: ArrayLike) -> Array:
    """``alpha = -Atan(f) - Atan(e) + eta_d'``: the velocity at which ``s = 0``."""
    return -np.asarray(theta) - np.arctan(e) + np.asarray(eta_d_dot)


def control_law(
    M: ArrayLike,
    D: ArrayLike,
    psi: float,
    e: ArrayLike,
    theta: ArrayLike,
    k2: float,
    eta_d_dot: ArrayLike,
    eta_d_ddot: ArrayLike,
) -> Array:
    """Body-frame command ``tau`` of control law (16), corrected.

    ``tau = J^T(psi) tau_eta`` with

    ``tau_eta = -k Atan(f) - Atan(e) - M_eta (C_e(-Atan f - Atan e)
    + C_f(-Atan f + Atan e) - eta_d'') + C_eta(alpha) alpha + D_eta alpha``

    and ``k Atan(f) = k2 theta / cos^2(theta)``.  The paper prints ``eta_d'``
    where ``eta_d''`` belongs inside the ``M_eta(...)`` bracket.  It uses only
    ``e``, ``theta`` and the reference: no velocity.

    Parameters
    ----------
    M, D : array_like
        3x3 inertia and damping (kg, kg m^2; kg/s, kg m^2/s).
    psi : float
        Measured heading, rad.
    e : array_like
        Tracking error with wrapped heading (:func:`tracking_error`).
    theta : array_like
        Filter state ``Atan(f)``, rad-like, ``|theta_i| < pi/2``.
    k2 : float
        Scalar gain of eq (17); must be negative for stability.
    eta_d_dot, eta_d_ddot : array_like
        Reference velocity and acceleration, earth frame.

    Returns
    -------
    ndarray, shape (3,)
        ``[tau_u, tau_v, tau_r]`` in N, N, N m.
    """
    theta = np.asarray(theta)
    Ae, Ce = atan_error(e)
    Cf = np.cos(theta) ** 2
    alpha = -theta - Ae + np.asarray(eta_d_dot)
    M_eta = mass_earth(M, psi)
    bracket = Ce * (-theta - Ae) + Cf * (-theta + Ae) - np.asarray(eta_d_ddot)
    tau_eta = (
        -k2 * theta / Cf
        - Ae
        - matvec(M_eta, bracket)
        + matvec(coriolis_earth_christoffel(M, psi, alpha), alpha)
        + matvec(damping_earth(D, psi), alpha)
    )
    return matvec(np.swapaxes(rotation(psi), -1, -2), tau_eta)


def filter_rate(e: ArrayLike, e_dot: ArrayLike, theta: ArrayLike, k2: float) -> Array:
    """Full-state filter (12) written for ``theta = Atan(f)``.

    ``f' = -Atan f + Atan e + k s`` with ``k = C_f^{-1} k2`` gives
    ``theta' = C_f f' = C_f (Atan e - theta) + k2 s``.  Needs the velocity ``e'``.
    """
    theta = np.asarray(theta)
    Ae = np.arctan(e)
    s = Ae + theta + np.asarray(e_dot)
    return np.cos(theta) ** 2 * (Ae - theta) + k2 * s


def output_filter_theta(xi: ArrayLike, e_lift: ArrayLike, k2: float) -> Array:
    """``theta = Atan(f) = xi + k2 e``, from eq (24) ``f = Tan(xi + k2 e)``.

    ``e_lift`` must be continuous in time: use the unwrapped heading error here
    (with ``xi(0)`` from :func:`output_filter_initial` on the same lift).
    """
    return np.asarray(xi) + k2 * np.asarray(e_lift)


def output_filter_initial(e_lift0: ArrayLike, k2: float) -> Array:
    """``xi(0) = -k2 e(0)`` of eq (25), so that ``f(0) = 0`` as in eq (12)."""
    return -k2 * np.asarray(e_lift0)


def output_filter_rate(e: ArrayLike, theta: ArrayLike, k2: float) -> Array:
    """Output-feedback filter (25), corrected: uses no velocity.

    ``xi' = -C_f theta + C_f Atan(e) + k2 (Atan(e) + theta)``, with
    ``theta = xi + k2 e`` and ``C_f = cos^2(theta)``.  Derived from (23), which
    the paper miscites as (29).  Equal to ``theta' - k2 e'`` of
    :func:`filter_rate`, so both forms give the same trajectory.
    """
    theta = np.asarray(theta)
    Ae = np.arctan(e)
    return np.cos(theta) ** 2 * (Ae - theta) + k2 * (Ae + theta)


def lyapunov(
    M_eta: ArrayLike, s: ArrayLike, e: ArrayLike, theta: ArrayLike
) -> float | Array:
    """Lyapunov function ``V`` of eq (13).

    ``V = 1/2 s^T M_eta s + sum_i [e_i atan e_i - 1/2 log(1+e_i^2)
    + f_i atan f_i - 1/2 log(1+f_i^2)]``; with ``f = tan theta`` the last two
    terms are ``theta tan theta + log cos theta``, which we evaluate directly.
    A float for one sample, an array of shape (n,) for stacked samples.
    """
    s = np.asarray(s)
    e = np.asarray(e)
    theta = np.asarray(theta)
    V_e = e * np.arctan(e) - 0.5 * np.log1p(e * e)
    V_f = theta * np.tan(theta) + np.log(np.cos(theta))
    V = 0.5 * np.sum(s * matvec(M_eta, s), axis=-1) + V_e.sum(-1) + V_f.sum(-1)
    return float(V) if np.ndim(V) == 0 else V


def lyapunov_rate(
    M: ArrayLike,
    D: ArrayLike,
    psi: float,
    s: ArrayLike,
    e: ArrayLike,
    theta: ArrayLike,
    k2: float,
    eta_d_dot: ArrayLike,
    tau_w_eta: ArrayLike = (0.0, 0.0, 0.0),
) -> float:
    """Closed-loop ``V'`` of eq (14) with control law (16), corrected.

    ``V' = -|Atan e|^2 - |Atan f|^2
    + s^T [M_eta (C_e + k2 I) - C_chr(alpha) - D_eta] s + s^T tau_eta_w``.

    The paper drops the ``M_eta`` factor in the quadratic term; this formula
    matches a numerical derivative of :func:`lyapunov` along trajectories.
    """
    s = np.asarray(s)
    theta = np.asarray(theta)
    Ae, Ce = atan_error(e)
    alpha = -theta - Ae + np.asarray(eta_d_dot)
    Q = (
        mass_earth(M, psi) @ np.diag(Ce + k2)
        - coriolis_earth_christoffel(M, psi, alpha)
        - damping_earth(D, psi)
    )
    return float(-Ae @ Ae - theta @ theta + s @ Q @ s + s @ np.asarray(tau_w_eta))
