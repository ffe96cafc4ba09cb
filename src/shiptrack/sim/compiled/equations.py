"""The equations both compiled engines evaluate, each written once.

The continuous engine (:mod:`shiptrack.sim.compiled.kernels`) and the
sampled-data engine (:mod:`shiptrack.sim.compiled.sampled_kernels`) share the
body-frame arithmetic of control law (16), the rotation ``J(psi)`` of eq (1),
the Coriolis term ``C(nu) nu`` and the ``M^-1`` product of the plant (1), the
closed-form reference and the heading wrap.  Each is one function here.  So is
the evaluation of a tabulated reference (a mission's
:class:`~shiptrack.world.mission.Tabulated`), :func:`reference_table`.

Every function is ``numba.njit(cache=True, inline="always")`` on scalars (a
3x3 matrix comes as a 1-D parameter array and the offset of its row-major
entries, since the two engines pack their matrices at different offsets):
numba splices the function's IR into the caller before type inference, so a
caller compiles to the same flat code, with no call, as when the arithmetic
was written out in it.  The floating-point operations and their order are
those the engines had written out (no ``fastmath``), so the engines' results
are bit-identical to the flat kernels'.  :func:`reference_table` is the one
exception: a binary search and loops over an array, it is an ordinary (called)
``numba.njit(cache=True)`` function that writes into an output array.

numba's on-disk cache of a caller is invalidated only when the caller's own
source file changes, not when an inlined function from this file changes.
:mod:`shiptrack.sim.compiled.cache` therefore stamps each engine's compile
marker with this file too, and :func:`shiptrack.sim.compiled.cache.ensure_fresh`
flushes the engine's numba cache when the marker for the current stamps is
missing.

The module imports only :mod:`math`, :mod:`numpy` and :mod:`numba`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "wrap_angle",
    "reference_position",
    "reference_axis",
    "earth_to_body",
    "body_to_earth",
    "mat3_vec",
    "coriolis_force",
    "coriolis_apply",
    "plant_acceleration_body",
    "law16_alpha",
    "law16_axis",
    "law16_body",
    "reference_table",
]

_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def wrap_angle(a: float) -> float:
    """Angle wrapped to ``[-pi, pi)``, rad (``shiptrack.model.dynamics.wrap_angle``).

    The heading component of the tracking error ``e = eta - eta_d`` is wrapped
    before it enters law (16) and filter (12) (as
    :func:`shiptrack.control.control_law.tracking_error` does).
    """
    return a - _TWO_PI * math.floor((a + math.pi) / _TWO_PI)


@njit(cache=True, inline="always")
def reference_position(t: float, c0: float, c1: float, a: float, w: float, ph: float) -> float:
    """One axis of the reference ``eta_d(t) = c0 + c1 t + a sin(w t + ph)``.

    The closed form covers :class:`~shiptrack.world.reference.Sinusoid`
    (``c1 = 0``) and :class:`~shiptrack.world.reference.Line` (``a = w = 0``).
    The same value as the first output of :func:`reference_axis`.
    """
    return c0 + c1 * t + a * math.sin(w * t + ph)


@njit(cache=True, inline="always")
def reference_axis(
    t: float, c0: float, c1: float, a: float, w: float, ph: float
) -> tuple[float, float, float, float]:
    """One axis of the reference and its first three time derivatives.

    Parameters
    ----------
    t : float
        Time, s.
    c0, c1, a, w, ph : float
        ``eta_d(t) = c0 + c1 t + a sin(w t + ph)`` (see :func:`reference_position`).

    Returns
    -------
    tuple of float
        ``(eta_d, eta_d', eta_d'', eta_d''')``.  ``eta_d'`` and ``eta_d''``
        enter law (16); ``eta_d'''`` the time derivative of its Jacobian.
    """
    arg = w * t + ph
    sn = math.sin(arg)
    cs = math.cos(arg)
    return c0 + c1 * t + a * sn, c1 + a * w * cs, -a * w * w * sn, -a * w * w * w * cs


@njit(cache=True, inline="always")
def earth_to_body(c: float, s: float, x: float, y: float) -> tuple[float, float]:
    """The horizontal part of ``J(psi)^T [x, y, .]`` (eq (1)'s rotation, transposed).

    ``c = cos psi``, ``s = sin psi``; returns ``(c x + s y, -s x + c y)``.  The
    third component is unchanged by the rotation.
    """
    return c * x + s * y, -s * x + c * y


@njit(cache=True, inline="always")
def body_to_earth(c: float, s: float, u: float, v: float) -> tuple[float, float]:
    """The horizontal part of ``eta' = J(psi) nu`` (eq (1)): ``(c u - s v, s u + c v)``."""
    return c * u - s * v, s * u + c * v


@njit(cache=True, inline="always")
def mat3_vec(
    m: np.ndarray, off: int, x0: float, x1: float, x2: float
) -> tuple[float, float, float]:
    """``A x`` for the row-major 3x3 ``A = m[off:off + 9]``.

    The engines' matrix products: the plant's ``M^-1 (...)`` and ``D nu`` of
    eq (1), the controller's ``M`` and ``D`` products of law (16).  Each row
    is summed left to right, ``A_i0 x0 + A_i1 x1 + A_i2 x2``.
    """
    return (
        m[off] * x0 + m[off + 1] * x1 + m[off + 2] * x2,
        m[off + 3] * x0 + m[off + 4] * x1 + m[off + 5] * x2,
        m[off + 6] * x0 + m[off + 7] * x1 + m[off + 8] * x2,
    )


@njit(cache=True, inline="always")
def coriolis_force(
    u: float, v: float, r: float, m: np.ndarray, off: int
) -> tuple[float, float, float]:
    """The Coriolis term ``C(nu) nu`` of eq (1) (physical sign), N, N, N m.

    For the symmetric rigid-body-plus-added mass ``M = m[off:off + 9]``
    (row-major) and ``p = (M nu)``, ``C(nu) nu = [-p_2 r, p_1 r, p_2 u - p_1 v]``
    (1-based indices).
    """
    m0, m1, _ = mat3_vec(m, off, u, v, r)
    return -(m1 * r), m0 * r, m1 * u - m0 * v


@njit(cache=True, inline="always")
def coriolis_apply(
    u: float, v: float, r: float, x0: float, x1: float, x2: float, m: np.ndarray, off: int
) -> tuple[float, float, float]:
    """The Coriolis matrix of eq (1) at ``nu`` applied to another vector: ``C(nu) x``.

    ``C(nu) = [[0, 0, -p_2], [0, 0, p_1], [p_2, -p_1, 0]]`` with ``p = M nu`` (the
    full product, as :func:`coriolis_force`), so ``C(nu) x = [-p_2 x_3, p_1 x_3,
    p_2 x_1 - p_1 x_2]`` (1-based).  The sampled engine's backstepping law uses it
    with ``x = nu_r`` (``C(nu) nu_r``); ``x = nu`` gives :func:`coriolis_force`.
    """
    m0, m1, _ = mat3_vec(m, off, u, v, r)
    return -(m1 * x2), m0 * x2, m1 * x0 - m0 * x1


@njit(cache=True, inline="always")
def plant_acceleration_body(
    f0: float, f1: float, f2: float, u: float, v: float, r: float,
    d0: float, d1: float, d2: float, m: np.ndarray, m_off: int, minv_off: int,
) -> tuple[float, float, float]:
    """Body acceleration of eq (1): ``nu' = M^-1 (f - C(nu) nu - d)``.

    Parameters
    ----------
    f0, f1, f2 : float
        Total body force (command plus disturbance and environment), N, N, N m.
    u, v, r : float
        Body velocity ``nu``, m/s, m/s, rad/s.
    d0, d1, d2 : float
        The damping force: ``D nu`` (eq (1)) or the sampled engine's nonlinear
        ``D(nu_r) nu_r`` on the velocity relative to the current.
    m : ndarray
        Parameter vector holding ``M`` at ``m_off`` and ``M^-1`` at
        ``minv_off`` (row-major 3x3 each).

    Returns
    -------
    tuple of float
        ``nu'``, m/s^2, m/s^2, rad/s^2.
    """
    c0, c1, c2 = coriolis_force(u, v, r, m, m_off)
    return mat3_vec(m, minv_off, f0 - c0 - d0, f1 - c1 - d1, f2 - c2 - d2)


@njit(cache=True, inline="always")
def law16_alpha(th: float, A: float, vd: float) -> float:
    """One axis of ``alpha = -theta - Atan e + eta_d'`` of law (16) (``theta = Atan f``)."""
    return -th - A + vd


@njit(cache=True, inline="always")
def law16_axis(
    e: float, th: float, vd: float, ad: float, k_high: float
) -> tuple[float, float, float, float, float, float]:
    """The per-axis (earth-frame) terms of law (16) for one axis.

    Parameters
    ----------
    e : float
        Tracking error of the axis (the heading wrapped, :func:`wrap_angle`).
    th : float
        Filter variable ``theta = Atan f`` of the axis.
    vd, ad : float
        ``eta_d'`` and ``eta_d''`` of the axis.
    k_high : float
        Gain of the high-gain term ``k theta / C_f`` (``k2``; 0 where the
        sampled engine's implicit form replaces the term).

    Returns
    -------
    tuple of float
        ``(Atan e, C_e, C_f, g, alpha, b)`` with ``C_e = 1 / (1 + e^2)`` and
        ``C_f = cos^2 theta`` (eqs (11), (15)), ``g = k theta / C_f + Atan e``,
        ``alpha`` (:func:`law16_alpha`) and the bracket of (16)
        ``b = C_e (-theta - Atan e) + C_f (-theta + Atan e) - eta_d''``.
    """
    A = math.atan(e)
    Ce = 1.0 / (1.0 + e * e)
    cf = math.cos(th)
    Cf = cf * cf
    g = k_high * th / Cf + A
    a = law16_alpha(th, A, vd)
    b = Ce * (-th - A) + Cf * (-th + A) - ad
    return A, Ce, Cf, g, a, b


@njit(cache=True, inline="always")
def law16_body(
    c: float, s: float, e0: float, e1: float, e2: float, th0: float, th1: float, th2: float,
    vd0: float, vd1: float, vd2: float, ad0: float, ad1: float, ad2: float, k_high: float,
    Mc: np.ndarray, mc_off: int, Dc: np.ndarray, dc_off: int,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Body-frame command of control law (16), and what the callers reuse from it.

    With ``beta = J^T alpha``, ``G = J^T (k theta / C_f + Atan e)`` and
    ``B = J^T bracket`` (the ``M_eta(...)`` bracket of (16)),

    ``tau = -G - M_c (B + beta_3 S beta) + C_c(beta) beta + D_c beta``

    (derivation in :mod:`shiptrack.sim.compiled.kernels`).  No 3x3 matrix
    product is formed.  ``C_c(beta) beta`` enters term by term, the third
    component as ``+ q_1 beta_1 - q_2 beta_2`` (``q = M_c beta``, 1-based)
    rather than grouped as in :func:`coriolis_force`: the engines' rounding.

    Parameters
    ----------
    c, s : float
        ``cos psi``, ``sin psi`` of the (measured) heading.
    e0, e1, e2 : float
        Tracking error ``eta - eta_d``, the heading wrapped (:func:`wrap_angle`).
    th0, th1, th2 : float
        Filter variable ``theta = Atan f``.
    vd0, vd1, vd2, ad0, ad1, ad2 : float
        ``eta_d'`` and ``eta_d''``.
    k_high : float
        Gain of the high-gain term ``k2 theta / C_f`` (0: left out, for the
        sampled engine's implicit form).
    Mc, Dc : ndarray
        The controller's ``M`` at ``Mc[mc_off:mc_off + 9]`` and ``D`` at
        ``Dc[dc_off:dc_off + 9]`` (row-major).
    mc_off, dc_off : int
        Offsets of those matrices.

    Returns
    -------
    tuple of float
        ``(tau0, tau1, tau2, A0, A1, A2, Cf0, Cf1, Cf2)``: the command (N, N,
        N m), ``Atan e`` and ``C_f = cos^2 theta`` (eqs (11), (15)).
    """
    A0, Ce0, Cf0, g0, a0, b0 = law16_axis(e0, th0, vd0, ad0, k_high)
    A1, Ce1, Cf1, g1, a1, b1 = law16_axis(e1, th1, vd1, ad1, k_high)
    A2, Ce2, Cf2, g2, a2, b2 = law16_axis(e2, th2, vd2, ad2, k_high)
    # body frame
    G0, G1 = earth_to_body(c, s, g0, g1)
    be0, be1 = earth_to_body(c, s, a0, a1)
    be2 = a2
    bb0, bb1 = earth_to_body(c, s, b0, b1)
    B0 = bb0 - be2 * be1  # B + beta_3 S beta
    B1 = bb1 + be2 * be0
    B2 = b2
    # -G - M_c (B + beta_3 S beta) + C_c(beta) beta + D_c beta
    q0, q1, _ = mat3_vec(Mc, mc_off, be0, be1, be2)
    mb0, mb1, mb2 = mat3_vec(Mc, mc_off, B0, B1, B2)
    db0, db1, db2 = mat3_vec(Dc, dc_off, be0, be1, be2)
    tau0 = -G0 - mb0 - q1 * be2 + db0
    tau1 = -G1 - mb1 + q0 * be2 + db1
    tau2 = -g2 - mb2 + q1 * be0 - q0 * be1 + db2
    return tau0, tau1, tau2, A0, A1, A2, Cf0, Cf1, Cf2


@njit(cache=True)
def reference_table(t: float, par: np.ndarray, o: int, n: int, out: np.ndarray) -> None:
    """A :class:`~shiptrack.world.mission.Tabulated` reference at ``t`` into ``out``:
    ``eta_d, eta_d', eta_d''`` in ``out[0:3], out[3:6], out[6:9]`` (as
    :func:`shiptrack.sim.compiled.sampled_kernels.reference`).  The table of ``n`` nodes
    is at ``par[o:]``: the times ``t_0..t_n-1``, then the interpolant's coefficients
    ``c[k, j, axis]``, ``(n - 1) x 6 x 3``, row-major.

    The same arithmetic, in the same order, as ``Tabulated.evaluate_many``: the interval
    ``k`` of ``searchsorted(t_i, t, "right") - 1`` clipped to ``[0, n - 2]`` (binary
    search), ``tau = clip((t - t_k) / h, 0, 1)``, the polynomial ``sum_j c_j tau^j`` and
    its first two derivatives by Horner's rule, divided by ``h`` and ``h^2``; outside
    ``[t_0, t_n-1]`` the end pose at rest.

    Both compiled loops call it: the sampled loop's
    :func:`~shiptrack.sim.compiled.sampled_kernels.reference` and the continuous loop's
    :func:`~shiptrack.sim.compiled.kernels.reference_at`.  The table is packed by
    :func:`shiptrack.sim.compiled.params.reference_table_numbers`.
    """
    lo = 0
    hi = n
    while lo < hi:  # the first node later than t
        mid = (lo + hi) // 2
        if par[o + mid] <= t:
            lo = mid + 1
        else:
            hi = mid
    k = min(max(lo - 1, 0), n - 2)
    tk = par[o + k]
    h = par[o + k + 1] - tk
    tau = min(max((t - tk) / h, 0.0), 1.0)
    outside = t < par[o] or t > par[o + n - 1]
    c = o + n + 18 * k
    for i in range(3):
        p = par[c + 15 + i]
        for j in range(4, -1, -1):
            p = p * tau + par[c + 3 * j + i]
        dp = 5 * par[c + 15 + i]
        for j in range(4, 0, -1):
            dp = dp * tau + j * par[c + 3 * j + i]
        ddp = 20 * par[c + 15 + i]
        for j in range(4, 1, -1):
            ddp = ddp * tau + j * (j - 1) * par[c + 3 * j + i]
        out[i] = p
        out[3 + i] = 0.0 if outside else dp / h
        out[6 + i] = 0.0 if outside else ddp / (h * h)
