"""Derived signals of a compiled continuous run, in compiled code (issue 9).

:func:`derived_table` turns the integrator's samples ``(t, Y)``, ``Y = [eta,
nu, theta]`` (the ``theta`` filter form), into the whole output table of
:class:`~shiptrack.sim.result.SimulationResult`: one preallocated ``(n,
N_COLUMNS)`` float64 array (column-major, as
:func:`shiptrack.sim.compiled.api.derived_arrays` allocates it, so that every
column is contiguous; the kernel writes its transpose) whose columns are those
of :data:`shiptrack.sim.result.COLUMNS`, in that order::

    t | x y psi | u v r | x_d y_d psi_d | e_x e_y e_psi | theta_x theta_y theta_psi |
    tau_u tau_v tau_r | tau_env_u tau_env_v tau_env_r | xi_x xi_y xi_psi | V

It computes what :meth:`SimulationResult.from_states` computes in numpy (the
readable engine's post-processing): the reference ``eta_d``, the tracking
error ``e = eta - eta_d`` with ``e_3`` wrapped to ``[-pi, pi)``, the command of
control law (16), the piecewise-constant disturbance at each sample (the
segment of ``numpy.searchsorted(breaks, t, side="right") - 1``), ``xi = theta -
k2 (eta - eta_d)`` of eq (25) (unwrapped error, as there) and the Lyapunov
function ``V`` of eq (13) on the filtered error ``s`` of eq (10).

The reference (:func:`shiptrack.sim.compiled.kernels.reference_at`: the closed form
or a mission's table), the wrap and law (16) are the shared inlined bodies of
:mod:`shiptrack.sim.compiled.equations`
(:func:`~shiptrack.sim.compiled.equations.reference_axis`,
:func:`~shiptrack.sim.compiled.equations.reference_table`,
:func:`~shiptrack.sim.compiled.equations.wrap_angle`,
:func:`~shiptrack.sim.compiled.equations.law16_body`, with
:mod:`shiptrack.sim.compiled.kernels`' parameter layout): the integrator's
right-hand side and this table evaluate one source.  Only ``V`` of eq (13),
which no integrator needs, is written here (:func:`lyapunov13`).  Results agree
with ``from_states`` to rounding (``tests/test_compiled_derived.py``).

Cost: about a fifth to a third of the integrator's time on ``paper-fig1``
(6001 samples); ``scripts/measure_postprocessing.py`` measures it.

Cache: numba invalidates :func:`derived_table`'s disk cache when this file
changes, not when ``equations.py`` or the layout constants of ``kernels.py``
change.  :mod:`shiptrack.sim.compiled.cache` therefore counts this module as
part of the continuous engine (:data:`~shiptrack.sim.compiled.cache.EXTRA_MODULES`):
its source stamps the engine's compile marker, and
:func:`~shiptrack.sim.compiled.cache.ensure_fresh` flushes its dispatchers
with the integrator's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shiptrack.sim.compiled.equations import (
    body_to_earth,
    earth_to_body,
    law16_body,
    mat3_vec,
    wrap_angle,
)
from shiptrack.sim.compiled.kernels import P_DC, P_K2, P_MC, reference_at

__all__ = [
    "derived_table", "lyapunov13", "N_COLUMNS", "C_T", "C_ETA", "C_NU", "C_ETA_D", "C_E",
    "C_THETA", "C_TAU", "C_TAU_W", "C_XI", "C_V",
]

#: First column of each block of the table (the order of ``result.COLUMNS``).
C_T, C_ETA, C_NU, C_ETA_D, C_E, C_THETA, C_TAU, C_TAU_W, C_XI, C_V = (
    0, 1, 4, 7, 10, 13, 16, 19, 22, 25
)
#: Number of columns of the table.
N_COLUMNS = 26


@njit(cache=True, inline="always")
def lyapunov13(
    c: float, s: float, e0: float, e1: float, e2: float, A0: float, A1: float, A2: float,
    th0: float, th1: float, th2: float, s0: float, s1: float, s2: float,
    Mc: np.ndarray, mc_off: int,
) -> float:
    """Lyapunov function ``V`` of eq (13) at one sample.

    ``V = 1/2 s^T M_eta s + sum_i [e_i Atan e_i - 1/2 log(1 + e_i^2)
    + theta_i tan theta_i + log cos theta_i]``, the ``f`` terms written with
    ``f = tan theta`` as :func:`shiptrack.control.control_law.lyapunov` does,
    and ``M_eta = J M J^T`` of eq (3) applied as ``(J^T s)^T M (J^T s)``.

    Two logarithms instead of six: ``sum_i log(1 + e_i^2) = log1p(x)`` with
    ``x = prod_i (1 + e_i^2) - 1`` expanded (exact to rounding also for tiny
    ``e``), and ``sum_i log cos theta_i = log(prod_i cos theta_i)`` (the
    product is rounded at a relative ``2 eps``, which is the absolute accuracy
    of each ``log cos theta_i`` anyway).  ``tan theta = sin theta / cos
    theta``, so that the compiler evaluates one ``sincos`` per axis, whose
    cosine law (16) has computed already (``C_f``).  The result agrees with
    the numpy formula to a few ``eps`` relative to the terms' size.

    Parameters
    ----------
    c, s : float
        ``cos psi``, ``sin psi``.
    e0, e1, e2 : float
        Tracking error, heading wrapped.
    A0, A1, A2 : float
        ``Atan e``.
    th0, th1, th2 : float
        Filter variable ``theta`` (``|theta| < pi/2``).
    s0, s1, s2 : float
        Filtered error ``s = Atan e + theta + e'`` of eq (10), earth frame.
    Mc : ndarray
        Holds the controller's ``M`` at ``Mc[mc_off:mc_off + 9]`` (row-major).
    mc_off : int
        Offset of ``M``.
    """
    b0, b1 = earth_to_body(c, s, s0, s1)
    q0, q1, q2 = mat3_vec(Mc, mc_off, b0, b1, s2)
    quad = b0 * q0 + b1 * q1 + s2 * q2
    x0 = e0 * e0
    x1 = e1 * e1
    x2 = e2 * e2
    x01 = x0 * x1
    # prod (1 + x_i) - 1, expanded so that small x_i keep their digits
    x = (x0 + x1 + x2) + (x01 + x0 * x2 + x1 * x2) + x01 * x2
    v_e = (e0 * A0 + e1 * A1 + e2 * A2) - 0.5 * math.log1p(x)
    c0 = math.cos(th0)
    c1 = math.cos(th1)
    c2 = math.cos(th2)
    v_f = ((th0 * (math.sin(th0) / c0) + th1 * (math.sin(th1) / c1)
            + th2 * (math.sin(th2) / c2)) + math.log(c0 * c1 * c2))
    return 0.5 * quad + v_e + v_f


@njit(cache=True, error_model="numpy")
def derived_table(
    t: np.ndarray, Y: np.ndarray, p: np.ndarray, breaks: np.ndarray, forces: np.ndarray,
    out: np.ndarray,
) -> None:
    """Fill the output table from the samples ``t`` (n,), ``Y`` (n, 9), into ``out``.

    Parameters
    ----------
    t : ndarray (n,)
        Sample times, s.  Any order; non-decreasing (as :func:`~.kernels.integrate`
        writes them) is the fast case of the disturbance lookup.
    Y : ndarray (n, 9)
        States ``[eta, nu, theta]`` (``theta`` filter form).
    p : ndarray (N_PARAMS + table,)
        Packed parameters (:mod:`shiptrack.sim.compiled.kernels` layout): reference,
        ``k2`` and the controller's ``M``, ``D``.
    breaks : ndarray (m + 1,)
        Disturbance breakpoints, s.
    forces : ndarray (m, 3)
        Body-frame disturbance of each segment, N, N, N m.
    out : ndarray (N_COLUMNS, n), C-ordered
        Output: row ``j`` is column ``j`` of :data:`shiptrack.sim.result.COLUMNS`.
        The transpose ``table.T`` of the column-major (n, N_COLUMNS) table of
        :meth:`~shiptrack.sim.result.SimulationResult.from_table`: always C-ordered,
        also for n = 1, so that numba compiles one specialisation.

    Notes
    -----
    Compiled with numpy's error model, so a division by zero gives ``inf`` or
    ``nan`` as in ``from_states`` (numpy, errors ignored) instead of raising.
    """
    n = t.shape[0]
    nb = breaks.shape[0]
    nf = forces.shape[0]
    k2 = p[P_K2]
    j = 0  # last break <= t[i]: numpy.searchsorted(breaks, t[i], "right") - 1
    for i in range(n):
        ti = t[i]
        # disturbance of the segment holding t (the later one at a breakpoint); first,
        # so that the rest of the body is one basic block (sin and cos of an angle then
        # compile to one sincos)
        while j + 1 < nb and breaks[j + 1] <= ti:
            j += 1
        while j > 0 and breaks[j] > ti:
            j -= 1
        seg = min(j, nf - 1)
        x = Y[i, 0]
        y = Y[i, 1]
        psi = Y[i, 2]
        u = Y[i, 3]
        v = Y[i, 4]
        r = Y[i, 5]
        th0 = Y[i, 6]
        th1 = Y[i, 7]
        th2 = Y[i, 8]
        # reference eta_d, eta_d', eta_d'' (closed form, or a mission's table)
        r0, r1, r2, vd0, vd1, vd2, ad0, ad1, ad2 = reference_at(ti, p)
        # tracking error, lifted (for xi) and wrapped (for law 16 and V)
        l0 = x - r0
        l1 = y - r1
        l2 = psi - r2
        e2 = wrap_angle(l2)
        # control law (16)
        c = math.cos(psi)
        s = math.sin(psi)
        tau0, tau1, tau2, A0, A1, A2, _, _, _ = law16_body(
            c, s, l0, l1, e2, th0, th1, th2, vd0, vd1, vd2, ad0, ad1, ad2, k2, p, P_MC, p, P_DC,
        )
        # V of eq (13) on s = Atan e + theta + e' (eq 10), e' = J nu - eta_d'
        xd, yd = body_to_earth(c, s, u, v)
        V = lyapunov13(c, s, l0, l1, e2, A0, A1, A2, th0, th1, th2,
                       A0 + th0 + (xd - vd0), A1 + th1 + (yd - vd1), A2 + th2 + (r - vd2),
                       p, P_MC)
        out[C_T, i] = ti
        out[C_ETA, i] = x
        out[C_ETA + 1, i] = y
        out[C_ETA + 2, i] = psi
        out[C_NU, i] = u
        out[C_NU + 1, i] = v
        out[C_NU + 2, i] = r
        out[C_ETA_D, i] = r0
        out[C_ETA_D + 1, i] = r1
        out[C_ETA_D + 2, i] = r2
        out[C_E, i] = l0
        out[C_E + 1, i] = l1
        out[C_E + 2, i] = e2
        out[C_THETA, i] = th0
        out[C_THETA + 1, i] = th1
        out[C_THETA + 2, i] = th2
        out[C_TAU, i] = tau0
        out[C_TAU + 1, i] = tau1
        out[C_TAU + 2, i] = tau2
        out[C_TAU_W, i] = forces[seg, 0]
        out[C_TAU_W + 1, i] = forces[seg, 1]
        out[C_TAU_W + 2, i] = forces[seg, 2]
        out[C_XI, i] = th0 - k2 * l0
        out[C_XI + 1, i] = th1 - k2 * l1
        out[C_XI + 2, i] = th2 - k2 * l2
        out[C_V, i] = V
