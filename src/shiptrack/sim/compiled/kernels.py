"""Compiled code of the fast path: closed-loop kernels, Radau IIA integrator, batch driver.

Every function here is a ``numba.njit(cache=True)`` function of plain float64
arrays: the right-hand side :func:`rhs`, its analytic Jacobian and time
derivative :func:`jacobian`, the controller step :func:`controller_step`, the
integrator :func:`integrate` and the parallel batch driver
:func:`integrate_many`.  The integrator calls the kernels without touching the
Python interpreter.  They compute the mathematics of
:mod:`shiptrack.sim.continuous` in its ``"theta"`` filter form, ``y = [eta, nu,
theta]`` with ``theta = Atan f``: the plant (1), the corrected control law
(16) and the filter (12) written for ``theta``,
``theta' = C_f (Atan e - theta) + k2 s``.  For output feedback, filter (25) in
the variable ``theta = xi + k2 e`` of eq (24) is the same ODE, so both
feedback modes share these kernels.  ``e = eta - eta_d`` with ``e_3`` wrapped
to ``[-pi, pi)``, as :func:`shiptrack.control.control_law.tracking_error` does.

Body-frame form of (16)
-----------------------
With ``beta = J^T alpha``, ``G = J^T (k2 theta / C_f + Atan e)`` and
``B = J^T bracket`` (the ``M_eta(...)`` bracket of (16)), the identities
``J^T M_eta = M J^T``, ``J^T D_eta = D J^T`` and ``J^T C_eta(alpha) alpha =
C(beta) beta - beta_3 M S beta`` (eq 3 with ``J' = J S r``; it equals the
Christoffel form's ``C_chr(alpha) alpha``, notes on eq 3) give

``tau = -G - M (B + beta_3 S beta) + C(beta) beta + D beta``

with the controller's ``M`` and ``D``, and then eq (1),
``nu' = M^{-1} (tau + tau_w - C(nu) nu - D nu)`` with the plant's.  No 3x3
matrix product is formed at run time.

Parameter vector
----------------
``p`` (length :data:`N_PARAMS`) packs the plant's ``M``, ``M^{-1}``, ``D``
(row-major 3x3 each, offsets :data:`P_M`, :data:`P_MINV`, :data:`P_D`), the
gain ``k2`` (:data:`P_K2`), the reference and the controller's ``M``, ``D``
(:data:`P_MC`, :data:`P_DC`).  The closed form ``eta_d(t) = c0 + c1 t + a
sin(omega t + phase)`` per axis covers
:class:`~shiptrack.world.reference.Sinusoid` (``c1 = 0``) and
:class:`~shiptrack.world.reference.Line` (``a = 0``) with one code path.  A
mission's :class:`~shiptrack.world.mission.Tabulated` reference has ``NaN`` at
:data:`P_C0`, then the offset of its table in ``p`` (:data:`N_PARAMS`) and its
number of nodes; the table (the node times, then the quintic or cubic
interpolant's coefficients) follows :data:`N_PARAMS`, and a batch pads its rows
with zeros to the longest table.  :func:`reference_at` evaluates either, the
table through the sampled loop's kernel
:func:`shiptrack.sim.compiled.equations.reference_table` (the same arithmetic as
``Tabulated.evaluate``).

The equations shared with the sampled-data engine -- the body-frame law
(16) (:func:`shiptrack.sim.compiled.equations.law16_body`), ``J(psi)``,
``C(nu) nu`` and the ``M^-1`` product of eq (1), the closed-form reference
and the heading wrap -- are written once, in
:mod:`shiptrack.sim.compiled.equations`, as numba ``inline="always"``
functions on scalars; this module keeps what only the continuous loop needs
(filter (12), the analytic Jacobian, the integrator).  numba splices an
inlined function into its caller before typing, so :func:`rhs` and
:func:`jacobian` still compile to flat functions with no call, with the
floating-point operations in the order they had when written out here
(results bit-identical).  :func:`jacobian` reads as its derivation: the axes'
partial derivatives of law (16) and filter (12) (:func:`_law_axis_partials`),
the command's (:func:`_command_jacobian`), the plant's
(:func:`_plant_jacobian`) and the kinematics' (:func:`_kinematics_jacobian`),
each inlined.

numba's on-disk cache (``cache=True``) is invalidated when a function's own
source file changes, not when a function it inlines from another file
changes.  The compile marker is therefore stamped with ``equations.py`` too,
and :func:`shiptrack.sim.compiled.cache.ensure_fresh` flushes this module's
numba cache before its first use in a process when the marker for the
current stamps is missing.  The integrator, the kernels and the batch
driver stay together in this module.

Integrator: Radau IIA of order 5
--------------------------------
:func:`integrate` runs one closed-loop simulation entirely in compiled code
(``numba.njit(cache=True)``): no Python call per step, per Newton iteration or
per disturbance segment.  The method is the three-stage Radau IIA collocation
method (order 5, stiffly accurate, L-stable) in the form of Hairer and
Wanner's RADAU5 (*Solving Ordinary Differential Equations II*, sec. IV.8;
constants as in ``scipy.integrate.Radau``):

* simplified Newton iterations on the transformed stage system, with one real
  and one complex 9x9 LU of ``mu/h I - J``, the analytic Jacobian of
  :func:`shiptrack.sim.compiled.kernels.jacobian`, and RADAU5's reuse rules (keep
  ``J`` while Newton contracts fast, keep the LU while ``h`` changes by less
  than 20 %); the contraction estimate carries over between steps, so a good
  extrapolated start converges in one iteration;
* the embedded error estimate filtered through ``(mu/h I - J)^{-1}``, which
  stays reliable on the stiff filter mode (eigenvalue ~ ``k2``), with RADAU5's
  mapping of the user tolerances onto it (``rtol' = 0.1 rtol^(2/3)``);
* Gustafsson's predictive step-size control;
* the cubic collocation polynomial as dense output, for the output grid, the
  next step's Newton start and the terminal events.

The disturbance is piecewise constant (:meth:`Disturbance.segments`).  A step
never crosses a breakpoint: it is clipped to land on it, the next segment's
force is loaded, and integration goes on with the same Jacobian (the force is
additive, so the Jacobian does not change) and the step size from before the
clip.  Nothing restarts at a breakpoint.

Terminal events are those of :func:`shiptrack.simulate`: filter singularity
(``max |theta_i| >= pi/2 - 1e-6``) and divergence (position error above the
bound).  They are checked after every accepted step and located by bisection
on the dense output.  Before an event ends the run, the step is redone with
10x, 100x and 1000x smaller steps: in the initial boundary layer (duration
~1/|k2|) ``theta`` can come within 1e-2 of pi/2, and one large step through
it can overshoot the threshold although the solution does not reach it.

:func:`integrate` reads as the algorithm's outline: each step above is a
helper (``_bounded_step``, ``_attempt_step`` with ``_newton_start``,
``_factor_iteration_matrices``, ``_newton_iteration``, ``_error_estimate``;
``_accept_step``, ``_first_event``, ``_sample_grid``, ...) declared
``inline="always"``, so
numba splices it into :func:`integrate` before typing and the integrator
still compiles to one function with no call per step (besides :func:`rhs`,
:func:`jacobian` and the small LU routines).  The split changed no
floating-point operation and no order of operations: results are
bit-identical to the flat integrator's (checked again after the step itself
and :func:`jacobian` were split: paper-fig1's 6001 samples are the same bit for
bit).  It is not free: every array
argument of an inlined call costs an atomic reference-count pair per call,
which numba does not prune across the helpers' loops; the helpers called
per sample or per stage therefore take scalars.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from shiptrack.sim.compiled.equations import (
    body_to_earth,
    earth_to_body,
    law16_axis,
    law16_body,
    mat3_vec,
    plant_acceleration_body,
    reference_axis,
    reference_position,
    reference_table,
    wrap_angle,
)

__all__ = [
    "N_STATE",
    "N_PARAMS",
    "N_WORK",
    "P_M",
    "P_MINV",
    "P_D",
    "P_K2",
    "P_C0",
    "P_C1",
    "P_AMP",
    "P_OMEGA",
    "P_PHASE",
    "P_MC",
    "P_DC",
    "rhs",
    "jacobian",
    "controller_step",
    "integrate",
    "integrate_many",
    "STATUS_OK",
    "STATUS_FILTER_SINGULAR",
    "STATUS_DIVERGED",
    "STATUS_SOLVER_FAILED",
    "N_OPTIONS",
    "N_STATS",
    "STAT_NAMES",
]

#: Closed-loop state size: ``[x, y, psi, u, v, r, theta_x, theta_y, theta_psi]``.
N_STATE = 9
P_M = 0
P_MINV = 9
P_D = 18
P_K2 = 27
P_C0 = 28
P_C1 = 31
P_AMP = 34
P_OMEGA = 37
P_PHASE = 40
P_MC = 43
P_DC = 52
#: Length of the parameter vector ``p`` before a tabulated reference's table.
N_PARAMS = 61
#: Shape of the scratch array of :func:`jacobian`.
N_WORK = (21, 7)


@njit(cache=True)
def _table_reference(t, p):
    """A tabulated reference at ``t`` as nine numbers (:func:`reference_at`): the table
    kernel :func:`~shiptrack.sim.compiled.equations.reference_table` into a fresh array.

    Not inlined, so that the closed-form path of the callers carries no array but ``p``
    (an array argument of an inlined call costs a reference-count pair per call).
    """
    buf = np.empty(9)
    reference_table(t, p, int(p[P_C0 + 1]), int(p[P_C0 + 2]), buf)
    return buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6], buf[7], buf[8]


@njit(cache=True, inline="always")
def reference_at(t, p):
    """The reference at ``t``: ``(r0, r1, r2, vd0, vd1, vd2, ad0, ad1, ad2)``.

    ``eta_d`` (m, m, rad), ``eta_d'`` and ``eta_d''`` (earth frame).  The closed form
    ``eta_d,i = c0_i + c1_i t + a_i sin(w_i t + p_i)``
    (:func:`~shiptrack.sim.compiled.equations.reference_axis`: ``Sinusoid``, ``Line``),
    or, when ``p[P_C0]`` is NaN, a :class:`~shiptrack.world.mission.Tabulated`
    reference (a mission) whose table of ``p[P_C0 + 2]`` nodes starts at
    ``p[P_C0 + 1]`` (:func:`shiptrack.sim.compiled.params.pack_reference`), evaluated by
    the sampled loop's kernel :func:`~shiptrack.sim.compiled.equations.reference_table`
    (:func:`_table_reference`).
    """
    if math.isnan(p[P_C0]):
        return _table_reference(t, p)
    r0, vd0, ad0, _ = reference_axis(t, p[P_C0], p[P_C1], p[P_AMP], p[P_OMEGA], p[P_PHASE])
    r1, vd1, ad1, _ = reference_axis(t, p[P_C0 + 1], p[P_C1 + 1], p[P_AMP + 1],
                                     p[P_OMEGA + 1], p[P_PHASE + 1])
    r2, vd2, ad2, _ = reference_axis(t, p[P_C0 + 2], p[P_C1 + 2], p[P_AMP + 2],
                                     p[P_OMEGA + 2], p[P_PHASE + 2])
    return r0, r1, r2, vd0, vd1, vd2, ad0, ad1, ad2


@njit(cache=True, inline="always")
def _reference_pose(t, p):
    """``eta_d`` at ``t`` alone (m, m, rad), as :func:`reference_at`'s first three
    numbers (for the events and the error maxima)."""
    if math.isnan(p[P_C0]):
        r0, r1, r2, _, _, _, _, _, _ = _table_reference(t, p)
        return r0, r1, r2
    return (reference_position(t, p[P_C0], p[P_C1], p[P_AMP], p[P_OMEGA], p[P_PHASE]),
            reference_position(t, p[P_C0 + 1], p[P_C1 + 1], p[P_AMP + 1], p[P_OMEGA + 1],
                               p[P_PHASE + 1]),
            reference_position(t, p[P_C0 + 2], p[P_C1 + 2], p[P_AMP + 2], p[P_OMEGA + 2],
                               p[P_PHASE + 2]))


@njit(cache=True, inline="always")
def _control_law(t, eta0, eta1, psi, th0, th1, th2, p):
    """Control law (16) in the body frame, and what :func:`rhs` reuses from it.

    The reference at ``t`` (:func:`reference_at`), the wrapped error and
    :func:`~shiptrack.sim.compiled.equations.law16_body` with this module's parameter
    layout.  Inlined (numba ``inline="always"``)
    into :func:`rhs` and :func:`controller_step`, so both evaluate the same
    arithmetic with no call.
    Returns ``(tau0, tau1, tau2, A0, A1, A2, Cf0, Cf1, Cf2, vd0, vd1, vd2, c, s)``:
    the command, ``Atan e``, ``C_f``, ``eta_d'`` and ``cos psi``, ``sin psi``.
    """
    # reference eta_d, eta_d', eta_d''
    r0, r1, r2, vd0, vd1, vd2, ad0, ad1, ad2 = reference_at(t, p)
    # law (16) on the tracking error, heading wrapped
    c = math.cos(psi)
    s = math.sin(psi)
    tau0, tau1, tau2, A0, A1, A2, Cf0, Cf1, Cf2 = law16_body(
        c, s, eta0 - r0, eta1 - r1, wrap_angle(psi - r2), th0, th1, th2,
        vd0, vd1, vd2, ad0, ad1, ad2, p[P_K2], p, P_MC, p, P_DC,
    )
    return tau0, tau1, tau2, A0, A1, A2, Cf0, Cf1, Cf2, vd0, vd1, vd2, c, s


@njit(cache=True)
def rhs(t: float, y: np.ndarray, p: np.ndarray, tau_w: np.ndarray, dy: np.ndarray) -> None:
    """Closed-loop derivative ``y' = F(t, y)`` into ``dy``: eqs (1), (16), (12).

    Parameters
    ----------
    t : float
        Time, s.
    y : ndarray (9,)
        ``[eta, nu, theta]``.
    p : ndarray (N_PARAMS + table,)
        Packed parameters (module docstring).
    tau_w : ndarray (3,)
        Body-frame disturbance of the current segment, N, N, N m.
    dy : ndarray (9,)
        Output.
    """
    k2 = p[P_K2]
    u = y[3]
    v = y[4]
    r = y[5]
    th0 = y[6]
    th1 = y[7]
    th2 = y[8]
    tau0, tau1, tau2, A0, A1, A2, Cf0, Cf1, Cf2, vd0, vd1, vd2, c, s = _control_law(
        t, y[0], y[1], y[2], th0, th1, th2, p
    )
    xd, yd = body_to_earth(c, s, u, v)
    # plant (1): M nu' = tau + tau_w - C(nu) nu - D nu
    d0, d1, d2 = mat3_vec(p, P_D, u, v, r)
    n0, n1, n2 = plant_acceleration_body(tau0 + tau_w[0], tau1 + tau_w[1], tau2 + tau_w[2],
                                         u, v, r, d0, d1, d2, p, P_M, P_MINV)
    dy[0] = xd
    dy[1] = yd
    dy[2] = r
    dy[3] = n0
    dy[4] = n1
    dy[5] = n2
    # filter (12) for theta: theta' = C_f (Atan e - theta) + k2 (Atan e + theta + e')
    dy[6] = Cf0 * (A0 - th0) + k2 * (A0 + th0 + xd - vd0)
    dy[7] = Cf1 * (A1 - th1) + k2 * (A1 + th1 + yd - vd1)
    dy[8] = Cf2 * (A2 - th2) + k2 * (A2 + th2 + r - vd2)


@njit(cache=True, inline="always")
def _coriolis_jacobian(p, off, w0, w1, w2, out):
    """``out = d(C(w) w)/dw`` (3x3) for ``M = p[off:off + 9]`` (row-major, symmetric).

    ``C(w) w = [-(M w)_2 w_3, (M w)_1 w_3, (M w)_2 w_1 - (M w)_1 w_2]`` (eq 1's
    Coriolis term, physical sign; 1-based indices).  Used for the plant's
    ``C(nu) nu`` and the control law's ``C(beta) beta`` in :func:`jacobian`.
    """
    m0 = p[off] * w0 + p[off + 1] * w1 + p[off + 2] * w2
    m1 = p[off + 3] * w0 + p[off + 4] * w1 + p[off + 5] * w2
    out[0, 0] = -w2 * p[off + 3]
    out[0, 1] = -w2 * p[off + 4]
    out[0, 2] = -w2 * p[off + 5] - m1
    out[1, 0] = w2 * p[off]
    out[1, 1] = w2 * p[off + 1]
    out[1, 2] = w2 * p[off + 2] + m0
    out[2, 0] = w0 * p[off + 3] + m1 - w1 * p[off]
    out[2, 1] = w0 * p[off + 4] - w1 * p[off + 1] - m0
    out[2, 2] = w0 * p[off + 5] - w1 * p[off + 2]


@njit(cache=True, inline="always")
def _law_axis_partials(i, e, th, vdi, adi, k2, c, s, jac, dG, dbe, dB, gv, av, bv):
    """Axis ``i`` of law (16) and filter (12): its partial derivatives in ``e_i``, ``theta_i``.

    Writes column ``i`` (d/de_i) and ``3 + i`` (d/dtheta_i) of ``dG``, ``dbe`` and ``dB``
    (the earth-frame ``g_i``, ``alpha_i``, ``b_i`` of :func:`~.equations.law16_axis`
    rotated by column ``i`` of ``J^T``), the axis' ``g_i, alpha_i, b_i`` into ``gv, av,
    bv`` and the filter row's ``d theta_i'/de_i`` and ``d theta_i'/dtheta_i`` into
    ``jac`` (see :func:`jacobian`).
    """
    Ae, Ce, Cf, gi, ai, bi = law16_axis(e, th, vdi, adi, k2)
    s2 = math.sin(2.0 * th)
    gv[i] = gi
    av[i] = ai
    bv[i] = bi
    g_e = Ce
    g_t = k2 * (1.0 + 2.0 * th * math.tan(th)) / Cf
    b_e = -2.0 * e * Ce * Ce * (-th - Ae) - Ce * Ce + Cf * Ce
    b_t = -Ce - s2 * (Ae - th) - Cf
    # column i of J^T: (c, -s, 0), (s, c, 0), (0, 0, 1)
    if i == 0:
        j0, j1, j2 = c, -s, 0.0
    elif i == 1:
        j0, j1, j2 = s, c, 0.0
    else:
        j0, j1, j2 = 0.0, 0.0, 1.0
    dG[0, i] = j0 * g_e
    dG[1, i] = j1 * g_e
    dG[2, i] = j2 * g_e
    dG[0, 3 + i] = j0 * g_t
    dG[1, 3 + i] = j1 * g_t
    dG[2, 3 + i] = j2 * g_t
    dbe[0, i] = -j0 * Ce
    dbe[1, i] = -j1 * Ce
    dbe[2, i] = -j2 * Ce
    dbe[0, 3 + i] = -j0
    dbe[1, 3 + i] = -j1
    dbe[2, 3 + i] = -j2
    dB[0, i] = j0 * b_e
    dB[1, i] = j1 * b_e
    dB[2, i] = j2 * b_e
    dB[0, 3 + i] = j0 * b_t
    dB[1, 3 + i] = j1 * b_t
    dB[2, 3 + i] = j2 * b_t
    # filter rows: d theta_i' / d e_i and d theta_i
    jac[6 + i, i] = (Cf + k2) * Ce
    jac[6 + i, 6 + i] = -s2 * (Ae - th) - Cf + k2


@njit(cache=True, inline="always")
def _command_jacobian(p, c, s, gv, av, bv, dG, dbe, dB, K, dtau):
    """``dtau/d(eta, theta)`` of law (16) into ``dtau`` (3 x 7), from the axes' partials.

    ``K = dtau/dbeta = dC_c(beta)beta/dbeta + D_c - M_c (beta_3 S + (S beta) e_3^T)``
    into ``K``; ``dtau = -dG - M_c dB + K dbeta`` for columns 0-5 (``e``, ``theta``),
    column 6 the ``e_psi`` part of ``psi``, and column 2 also the rotation of ``G``,
    ``beta`` and ``B`` by ``psi`` (``d(J^T w)/dpsi = [W_2, -W_1, 0]``).
    """
    G0, G1 = earth_to_body(c, s, gv[0], gv[1])
    be0, be1 = earth_to_body(c, s, av[0], av[1])
    be2 = av[2]
    B0, B1 = earth_to_body(c, s, bv[0], bv[1])
    # K = d tau / d beta: first d(C_c(beta) beta)/d beta
    _coriolis_jacobian(p, P_MC, be0, be1, be2, K)
    for a in range(3):
        mc0 = p[P_MC + 3 * a]
        mc1 = p[P_MC + 3 * a + 1]
        K[a, 0] += p[P_DC + 3 * a] - mc1 * be2
        K[a, 1] += p[P_DC + 3 * a + 1] + mc0 * be2
        K[a, 2] += p[P_DC + 3 * a + 2] + mc0 * be1 - mc1 * be0
    # dtau / d(eta, theta) through e and theta
    for a in range(3):
        for col in range(6):
            acc = -dG[a, col]
            for m in range(3):
                acc += -p[P_MC + 3 * a + m] * dB[m, col] + K[a, m] * dbe[m, col]
            dtau[a, col] = acc
        dtau[a, 6] = dtau[a, 2]
    # psi also rotates G, beta and B
    dtau[0, 2] += -G1 - (p[P_MC] * B1 - p[P_MC + 1] * B0) + K[0, 0] * be1 - K[0, 1] * be0
    dtau[1, 2] += G0 - (p[P_MC + 3] * B1 - p[P_MC + 4] * B0) + K[1, 0] * be1 - K[1, 1] * be0
    dtau[2, 2] += -(p[P_MC + 6] * B1 - p[P_MC + 7] * B0) + K[2, 0] * be1 - K[2, 1] * be0


@njit(cache=True, inline="always")
def _plant_jacobian(p, u, v, r, dtau, Q, jac):
    """Rows 3-5 of the Jacobian: ``dnu'/d(eta, theta) = M^{-1} dtau`` and ``dnu'/dnu =
    -M^{-1} (dC(nu)nu/dnu + D)`` (the plant's ``M``, ``D`` of eq (1); ``Q`` scratch)."""
    for a in range(3):
        for col in range(6):
            acc = 0.0
            for m in range(3):
                acc += p[P_MINV + 3 * a + m] * dtau[m, col]
            jac[3 + a, col if col < 3 else col + 3] = acc
    _coriolis_jacobian(p, P_M, u, v, r, Q)
    for a in range(3):
        for b in range(3):
            acc = 0.0
            for m in range(3):
                acc -= p[P_MINV + 3 * a + m] * (Q[m, b] + p[P_D + 3 * m + b])
            jac[3 + a, 3 + b] = acc


@njit(cache=True, inline="always")
def _kinematics_jacobian(c, s, u, v, k2, jac):
    """The entries of the kinematics ``eta' = J(psi) nu`` (eq 1) and of the filter's
    ``k2 e'`` term (12) in ``jac``: ``d/dpsi`` and ``d/dnu``."""
    xd, yd = body_to_earth(c, s, u, v)
    jac[0, 2] = -yd
    jac[1, 2] = xd
    jac[0, 3] = c
    jac[0, 4] = -s
    jac[1, 3] = s
    jac[1, 4] = c
    jac[2, 5] = 1.0
    jac[6, 2] = -k2 * yd
    jac[7, 2] = k2 * xd
    jac[6, 3] = k2 * c
    jac[6, 4] = -k2 * s
    jac[7, 3] = k2 * s
    jac[7, 4] = k2 * c
    jac[8, 5] = k2


@njit(cache=True)
def jacobian(
    t: float, y: np.ndarray, p: np.ndarray, jac: np.ndarray, work: np.ndarray
) -> None:
    """Analytic Jacobian ``dF/dy`` (9, 9) of :func:`rhs`, into ``jac``.

    The disturbance is additive in (1) and piecewise constant, so the
    Jacobian does not depend on it.  ``work`` is scratch space of shape
    :data:`N_WORK`.  (The Radau IIA integrator needs no ``dF/dt``, so none is
    computed.)

    Derivation: the chain rule through the body-frame form of the module
    docstring.  ``e_i`` and ``theta_i`` enter ``g_i``, ``alpha_i`` and the
    bracket ``b_i`` of axis ``i`` only (:func:`_law_axis_partials`); ``psi`` also
    rotates every body-frame vector, ``d(J^T w)/dpsi = [W_2, -W_1, 0]`` for
    ``W = J^T w``; the heading wrap is locally the identity.  With ``K =
    dtau/dbeta = dC_c(beta)beta/dbeta + D_c - M_c (beta_3 S + (S beta) e_3^T)``,
    ``dtau = -dG - M_c dB + K dbeta`` (:func:`_command_jacobian`) and ``dnu' =
    M^{-1} dtau`` (:func:`_plant_jacobian`); the kinematics and the filter's
    ``k2 e'`` term last (:func:`_kinematics_jacobian`).
    """
    k2 = p[P_K2]
    psi = y[2]
    c = math.cos(psi)
    s = math.sin(psi)
    dG = work[0:3]
    dbe = work[3:6]
    dB = work[6:9]
    dtau = work[15:18]  # columns 0-5: d/d(eta, theta); column 6: the e_psi part of psi
    gv = work[18]
    av = work[19]
    bv = work[20]
    work[0:9, :] = 0.0
    jac[:, :] = 0.0
    r0, r1, r2, vd0, vd1, vd2, ad0, ad1, ad2 = reference_at(t, p)
    _law_axis_partials(0, y[0] - r0, y[6], vd0, ad0, k2, c, s, jac, dG, dbe, dB, gv, av, bv)
    _law_axis_partials(1, y[1] - r1, y[7], vd1, ad1, k2, c, s, jac, dG, dbe, dB, gv, av, bv)
    _law_axis_partials(2, wrap_angle(psi - r2), y[8], vd2, ad2, k2, c, s, jac, dG, dbe, dB,
                       gv, av, bv)
    _command_jacobian(p, c, s, gv, av, bv, dG, dbe, dB, work[9:12], dtau)
    _plant_jacobian(p, y[3], y[4], y[5], dtau, work[12:15], jac)
    _kinematics_jacobian(c, s, y[3], y[4], k2, jac)


@njit(cache=True)
def controller_step(
    t: float, eta: np.ndarray, theta: np.ndarray, p: np.ndarray, tau: np.ndarray
) -> None:
    """Body-frame command ``tau`` of control law (16), corrected, into ``tau`` (3,).

    Uses only the measured pose ``eta``, the filter variable ``theta = Atan f``
    and the reference at ``t``: no velocity (the output-feedback property).
    The same arithmetic as in :func:`rhs` (both inline :func:`_control_law`).
    """
    tau0, tau1, tau2 = _control_law(t, eta[0], eta[1], eta[2], theta[0], theta[1], theta[2],
                                    p)[:3]
    tau[0] = tau0
    tau[1] = tau1
    tau[2] = tau2


STATUS_OK = 0
STATUS_FILTER_SINGULAR = 1
STATUS_DIVERGED = 2
STATUS_SOLVER_FAILED = 3

# options vector layout (see shiptrack.sim.compiled.params.pack_options)
O_RTOL = 0
O_ATOL = 1
O_MAX_STEP = 2
O_BOUND = 3
O_FIRST_STEP = 4
O_MAX_STEPS = 5
O_T_STAT = 6
N_OPTIONS = 7

# stats vector layout (int64)
S_NFEV = 0
S_NJEV = 1
S_NLU = 2
S_NSTEP = 3
S_NACCEPT = 4
S_NREJECT = 5
S_NSEG = 6
S_NOUT = 7
N_STATS = 8
#: Names of the counters in ``stats``, in order.
STAT_NAMES = ("nfev", "njev", "nlu", "nsteps", "naccept", "nreject", "segments", "samples")

SINGULAR_MARGIN = 1e-6
_HALF_PI = 0.5 * math.pi
_EPS = float(np.finfo(np.float64).eps)

# Radau IIA (order 5) constants, as in scipy.integrate._ivp.radau
_S6 = 6.0 ** 0.5
_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
_E = np.array([-13.0 - 7.0 * _S6, -13.0 + 7.0 * _S6, -1.0]) / 3.0
_MU_REAL = 3.0 + 3.0 ** (2.0 / 3.0) - 3.0 ** (1.0 / 3.0)
_MU_COMPLEX = (3.0 + 0.5 * (3.0 ** (1.0 / 3.0) - 3.0 ** (2.0 / 3.0))) - 0.5j * (
    3.0 ** (5.0 / 6.0) + 3.0 ** (7.0 / 6.0)
)
_T = np.array(
    [
        [0.09443876248897524, -0.14125529502095421, 0.03002919410514742],
        [0.25021312296533332, 0.20412935229379994, -0.38294211275726192],
        [1.0, 1.0, 0.0],
    ]
)
_TI = np.array(
    [
        [4.17871859155190428, 0.32768282076106237, 0.52337644549944951],
        [-4.17871859155190428, -0.32768282076106237, 0.47662355450055044],
        [0.50287263494578682, -2.57192694985560522, 0.59603920482822492],
    ]
)
# dense output: y(t_old + x h) = y_old + Z^T P [x, x^2, x^3]
_P = np.array(
    [
        [13.0 / 3.0 + 7.0 * _S6 / 3.0, -23.0 / 3.0 - 22.0 * _S6 / 3.0, 10.0 / 3.0 + 5.0 * _S6],
        [13.0 / 3.0 - 7.0 * _S6 / 3.0, -23.0 / 3.0 + 22.0 * _S6 / 3.0, 10.0 / 3.0 - 5.0 * _S6],
        [1.0 / 3.0, -8.0 / 3.0, 10.0 / 3.0],
    ]
)
_NEWTON_MAXITER = 7
_MIN_FACTOR = 0.2  # largest decrease of h per rejection
_MAX_FACTOR = 10.0  # largest increase of h per step
_THET = 1e-2  # recompute J when the Newton contraction rate exceeds this
_CONFIRM_RETRIES = 3  # an event is retried with 10x, 100x, 1000x smaller steps


@njit(cache=True)
def _lu_factor(A, piv) -> bool:
    """In-place LU with partial pivoting (real or complex); False if singular.

    The diagonal of ``U`` is stored inverted, so that :func:`_lu_solve` multiplies.
    """
    n = A.shape[0]
    for k in range(n):
        m = k
        amax = abs(A[k, k])
        for i in range(k + 1, n):
            a = abs(A[i, k])
            if a > amax:
                amax = a
                m = i
        piv[k] = m
        if amax == 0.0:
            return False
        if m != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[m, j]
                A[m, j] = tmp
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            lik = A[i, k] * inv
            A[i, k] = lik
            for j in range(k + 1, n):
                A[i, j] -= lik * A[k, j]
        A[k, k] = inv
    return True


@njit(cache=True)
def _lu_solve(LU, piv, b) -> None:
    """Solve ``A x = b`` in place from :func:`_lu_factor`'s output."""
    n = LU.shape[0]
    for k in range(n):
        m = piv[k]
        if m != k:
            tmp = b[k]
            b[k] = b[m]
            b[m] = tmp
    for i in range(1, n):
        acc = b[i]
        for j in range(i):
            acc -= LU[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= LU[i, j] * b[j]
        b[i] = acc * LU[i, i]


@njit(cache=True)
def _event(t, y, p, bound, which) -> float:
    """Event function ``which`` of :mod:`shiptrack.sim.continuous`: 0 singular, 1 diverged."""
    if which == 0:
        return (_HALF_PI - SINGULAR_MARGIN) - max(abs(y[6]), abs(y[7]), abs(y[8]))
    r0, r1, _ = _reference_pose(t, p)
    return bound - max(abs(y[0] - r0), abs(y[1] - r1))


@njit(cache=True)
def _track(t, y, p, err_max) -> None:
    """Update the running maxima of ``|e_i|`` (heading wrapped) with the sample ``(t, y)``."""
    r0, r1, r2 = _reference_pose(t, p)
    e0 = abs(y[0] - r0)
    e1 = abs(y[1] - r1)
    e2 = abs(wrap_angle(y[2] - r2))
    if e0 > err_max[0]:
        err_max[0] = e0
    if e1 > err_max[1]:
        err_max[1] = e1
    if e2 > err_max[2]:
        err_max[2] = e2


# ---- the steps of integrate ------------------------------------------------
# Each helper below is numba ``inline="always"``: numba splices its IR into the
# caller before type inference, so :func:`integrate` still compiles to one
# function with no call per step.  Every helper keeps the operations and their
# order exactly as they were in the flat integrator (results are bit-identical).
# Each array argument of an inlined call still costs an atomic incref/decref
# pair per call that numba's reference-count pruning does not remove here, so
# helpers called per grid sample or per stage take scalars
# (:func:`_dense_output`), and :func:`integrate` calls the event and sampling
# helpers only on steps that have an event or a grid time.


@njit(cache=True, inline="always")
def _initial_step(t, y, f, p, tau_w, rtol, atol, ytmp, ftmp, stats):
    """Starting step size (Hairer, Norsett and Wanner, *Solving ODEs I*, sec. II.4).

    From the weighted norms ``d0 = ||y||``, ``d1 = ||f(t, y)||`` and
    ``d2 = ||f(t + h0, y + h0 f) - f|| / h0`` (one extra evaluation of
    :func:`rhs`): ``h0 = 0.01 d0 / d1``, ``h1 = (0.01 / max(d1, d2))^(1/6)``
    (the order 5 of the method), and the step ``min(100 h0, h1)``.

    Parameters
    ----------
    t : float
        Initial time.
    y, f : ndarray (9,)
        Initial state and its derivative.
    p, tau_w : ndarray
        Parameters and the segment's disturbance, passed to :func:`rhs`.
    rtol, atol : float
        The integrator's (mapped) tolerances.
    ytmp, ftmp : ndarray (9,)
        Scratch.
    stats : ndarray of int64
        Counters; ``nfev`` is incremented.

    Returns
    -------
    float
        The first step size.
    """
    n = N_STATE
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol + abs(y[i]) * rtol
        d0 += (y[i] / sc) ** 2
        d1 += (f[i] / sc) ** 2
    d0 = math.sqrt(d0 / n)
    d1 = math.sqrt(d1 / n)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    if not h0 > 0.0:  # a derivative that overflows (or NaN): the step will fail, not raise
        h0 = 1e-6
    for i in range(n):
        ytmp[i] = y[i] + h0 * f[i]
    rhs(t + h0, ytmp, p, tau_w, ftmp)
    stats[S_NFEV] += 1
    d2 = 0.0
    for i in range(n):
        sc = atol + abs(y[i]) * rtol
        d2 += ((ftmp[i] - f[i]) / sc) ** 2
    d2 = math.sqrt(d2 / n) / h0
    if max(d1, d2) <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 6.0)
    return min(100.0 * h0, h1)


@njit(cache=True, inline="always")
def _dense_output(y_old_i, qd0, qd1, qd2, x, x2, x3):
    """Collocation polynomial of the last step (dense output, Hairer and Wanner II, sec. IV.8).

    One component of ``y_old + Qd [x, x^2, x^3]``: the cubic ``u`` through
    ``u(0) = y_old`` and ``u(c_i) = y_old + Z_i`` at the nodes ``c_i`` of the
    step from ``t_old`` with size ``h``, at ``t = t_old + x h``; ``Qd = Z^T P``
    comes from :func:`_store_step`.  Scalar arguments: it is called per
    component, sample and stage, where array arguments would cost reference
    counting.

    Parameters
    ----------
    y_old_i : float
        Component ``i`` of the state at ``t_old``.
    qd0, qd1, qd2 : float
        Row ``i`` of ``Qd``.
    x, x2, x3 : float
        ``(t - t_old) / h`` and its square and cube; ``x > 1`` extrapolates
        (the Newton start).

    Returns
    -------
    float
        Component ``i`` of ``u(t_old + x h)``.
    """
    return y_old_i + qd0 * x + qd1 * x2 + qd2 * x3


@njit(cache=True, inline="always")
def _newton_start(have_sol, h, h_sol, y, y_old, Qd, Z):
    """Starting stage increments ``Z_i`` of the simplified Newton iteration.

    The last step's collocation polynomial extrapolated to the new nodes,
    ``Z_i = u(t + c_i h) - y`` (Hairer and Wanner II, sec. IV.8, "starting
    values"), or ``Z = 0`` when there is no previous polynomial (first step,
    after an event retry).

    Parameters
    ----------
    have_sol : bool
        Whether ``y_old``, ``Qd`` and ``h_sol`` describe the last step.
    h, h_sol : float
        The new step and the last step.
    y, y_old : ndarray (9,)
        States at the start of the new and of the last step.
    Qd : ndarray (9, 3)
        The last step's dense-output coefficients (:func:`_dense_output`).
    Z : ndarray (3, 9)
        Output: one row per stage.
    """
    if have_sol:
        for st in range(3):
            x = 1.0 + _C[st] * h / h_sol
            x2 = x * x
            x3 = x2 * x
            for i in range(N_STATE):
                Z[st, i] = _dense_output(y_old[i], Qd[i, 0], Qd[i, 1], Qd[i, 2], x, x2,
                                         x3) - y[i]
    else:
        Z[:, :] = 0.0


@njit(cache=True, inline="always")
def _factor_iteration_matrices(h, J, LUr, pivr, LUc, pivc):
    """Form and factorise the real and complex iteration matrices (Hairer and Wanner II, IV.8).

    The transformation ``W = T^{-1} Z`` block-diagonalises the Newton system
    of the three-stage method into ``(mu_r / h I - J)`` (real) and
    ``(mu_c / h I - J)`` (complex, ``mu_c = alpha - i beta``), ``mu`` being the
    eigenvalues of the inverse Radau matrix.  Both are LU-factorised in place
    by :func:`_lu_factor`.

    Parameters
    ----------
    h : float
        Step size.
    J : ndarray (9, 9)
        Jacobian ``dF/dy``.
    LUr, pivr, LUc, pivc : ndarray
        Output: real and complex factors and their pivots.

    Returns
    -------
    bool
        False when a matrix is singular (the complex one is then not factorised).
    """
    mr = _MU_REAL / h
    mc = _MU_COMPLEX / h
    for i in range(N_STATE):
        for j in range(N_STATE):
            LUr[i, j] = -J[i, j]
            LUc[i, j] = -J[i, j]
        LUr[i, i] += mr
        LUc[i, i] += mc
    return _lu_factor(LUr, pivr) and _lu_factor(LUc, pivc)


@njit(cache=True, inline="always")
def _newton_iteration(t, y, h, p, tau_w, LUr, pivr, LUc, pivc, scale, newton_tol, faccon,
                      Z, W, F, ytmp, wr, wc, stats):
    """Simplified Newton iteration on the transformed stage system (Hairer and Wanner II, IV.8).

    Solves the collocation equations ``Z_i = h sum_j a_ij F(t + c_j h, y + Z_j)``
    for the stage increments ``Z`` (3, 9).  In the variables ``W = T^{-1} Z`` each
    iteration is one real and one complex solve with the factors of
    :func:`_factor_iteration_matrices`.  The iteration stops as converged when
    ``faccon ||dW|| <= newton_tol`` (``faccon = rate / (1 - rate)`` with the
    observed contraction rate), and as failed when the rate reaches 1, when
    the predicted error after the remaining iterations exceeds ``newton_tol``,
    after ``_NEWTON_MAXITER`` iterations, or on a non-finite derivative.

    Parameters
    ----------
    t : float
        Start of the step.
    y : ndarray (9,)
        State at ``t``.
    h : float
        Step size.
    p, tau_w : ndarray
        Parameters and the segment's disturbance, passed to :func:`rhs`.
    LUr, pivr, LUc, pivc : ndarray
        Factors of the iteration matrices for this ``h``.
    scale : ndarray (9,)
        Weights ``atol + |y| rtol`` of the norm of ``dW``.
    newton_tol : float
        Convergence tolerance.
    faccon : float
        ``rate / (1 - rate)`` carried over from the last iteration.
    Z : ndarray (3, 9)
        Starting values in, solution out.
    W, F, ytmp, wr, wc : ndarray
        Scratch.
    stats : ndarray of int64
        Counters; ``nfev`` is incremented.

    Returns
    -------
    converged : bool
    n_iter : int
        Iterations done.
    rate : float
        Last contraction-rate estimate (0 after one iteration).
    faccon : float
        Updated ``faccon``.
    """
    n = N_STATE
    mr = _MU_REAL / h
    mc = _MU_COMPLEX / h
    for st in range(3):
        for i in range(n):
            W[st, i] = (_TI[st, 0] * Z[0, i] + _TI[st, 1] * Z[1, i]
                        + _TI[st, 2] * Z[2, i])
    dw_old = 0.0
    rate = 0.0
    n_iter = 0
    converged = False
    for k in range(_NEWTON_MAXITER):
        n_iter = k + 1
        finite = True
        for st in range(3):
            for i in range(n):
                ytmp[i] = y[i] + Z[st, i]
            rhs(t + _C[st] * h, ytmp, p, tau_w, F[st])
            for i in range(n):
                if not math.isfinite(F[st, i]):
                    finite = False
        stats[S_NFEV] += 3
        if not finite:
            break
        for i in range(n):
            f0 = F[0, i]
            f1 = F[1, i]
            f2 = F[2, i]
            wr[i] = _TI[0, 0] * f0 + _TI[0, 1] * f1 + _TI[0, 2] * f2 - mr * W[0, i]
            wc[i] = ((_TI[1, 0] * f0 + _TI[1, 1] * f1 + _TI[1, 2] * f2)
                     + 1j * (_TI[2, 0] * f0 + _TI[2, 1] * f1 + _TI[2, 2] * f2)
                     - mc * (W[1, i] + 1j * W[2, i]))
        _lu_solve(LUr, pivr, wr)
        _lu_solve(LUc, pivc, wc)
        acc = 0.0
        for i in range(n):
            q0 = wr[i] / scale[i]
            q1 = wc[i].real / scale[i]
            q2 = wc[i].imag / scale[i]
            acc += q0 * q0 + q1 * q1 + q2 * q2
        dw = math.sqrt(acc / (3 * n))
        if k > 0:
            rate = dw / dw_old
            if rate >= 1.0:
                break
            faccon = rate / (1.0 - rate)
            if rate ** (_NEWTON_MAXITER - 1 - k) / (1.0 - rate) * dw > newton_tol:
                break
        for i in range(n):
            W[0, i] += wr[i]
            W[1, i] += wc[i].real
            W[2, i] += wc[i].imag
        for st in range(3):
            for i in range(n):
                Z[st, i] = (_T[st, 0] * W[0, i] + _T[st, 1] * W[1, i]
                            + _T[st, 2] * W[2, i])
        if dw == 0.0 or faccon * dw <= newton_tol:
            converged = True
            break
        dw_old = dw
    return converged, n_iter, rate, faccon


@njit(cache=True, inline="always")
def _rms_norm(v, scale):
    """Weighted root-mean-square norm ``sqrt(mean((v / scale)^2))`` of a state-sized vector."""
    acc = 0.0
    for i in range(N_STATE):
        q = v[i] / scale[i]
        acc += q * q
    return math.sqrt(acc / N_STATE)


@njit(cache=True, inline="always")
def _error_estimate(y, y_new, Z, f, h, LUr, pivr, rtol, atol, err_v, ze, scale):
    """Embedded error estimate of RADAU5 (Hairer and Wanner II, sec. IV.8).

    ``err = (mu_r / h I - J)^{-1} (f(t, y) + sum_i e_i Z_i / h)`` with RADAU5's
    weights ``e`` (:data:`_E`): the difference to an embedded third-order
    solution, filtered through the real iteration matrix so that it stays
    bounded on stiff components.  Returns its norm with the weights
    ``atol + max(|y|, |y_new|) rtol``; below 1 the step is accepted.

    Parameters
    ----------
    y, y_new : ndarray (9,)
        States at the start and at the end of the step.
    Z : ndarray (3, 9)
        Converged stage increments.
    f : ndarray (9,)
        ``F(t, y)``.
    h : float
        Step size.
    LUr, pivr : ndarray
        Factors of the real iteration matrix.
    rtol, atol : float
        The integrator's (mapped) tolerances.
    err_v : ndarray (9,)
        Output: the error vector.
    ze : ndarray (9,)
        Output: ``sum_i e_i Z_i / h`` (for :func:`_refined_error_estimate`).
    scale : ndarray (9,)
        Output: the norm's weights.

    Returns
    -------
    float
        Weighted RMS norm of the error vector.
    """
    for i in range(N_STATE):
        zi = (_E[0] * Z[0, i] + _E[1] * Z[1, i] + _E[2] * Z[2, i]) / h
        ze[i] = zi
        err_v[i] = f[i] + zi
        scale[i] = atol + max(abs(y[i]), abs(y_new[i])) * rtol
    _lu_solve(LUr, pivr, err_v)
    return _rms_norm(err_v, scale)


@njit(cache=True, inline="always")
def _refined_error_estimate(t, y, p, tau_w, LUr, pivr, err_v, ze, scale, ytmp, stats):
    """Error estimate redone with ``f(t, y + err)`` (Hairer and Wanner II, sec. IV.8).

    RADAU5's remedy for an estimate that overestimates on stiff problems: after
    a rejected step, an estimate above 1 is recomputed as
    ``(mu_r / h I - J)^{-1} (f(t, y + err) + sum_i e_i Z_i / h)``.

    Parameters
    ----------
    t : float
        Start of the step.
    y : ndarray (9,)
        State at ``t``.
    p, tau_w : ndarray
        Parameters and the segment's disturbance, passed to :func:`rhs`.
    LUr, pivr : ndarray
        Factors of the real iteration matrix.
    err_v : ndarray (9,)
        The first estimate in, the refined one out.
    ze, scale : ndarray (9,)
        From :func:`_error_estimate`.
    ytmp : ndarray (9,)
        Scratch.
    stats : ndarray of int64
        Counters; ``nfev`` is incremented.

    Returns
    -------
    float
        Weighted RMS norm of the refined error vector.
    """
    for i in range(N_STATE):
        ytmp[i] = y[i] + err_v[i]
    rhs(t, ytmp, p, tau_w, err_v)
    stats[S_NFEV] += 1
    for i in range(N_STATE):
        err_v[i] += ze[i]
    _lu_solve(LUr, pivr, err_v)
    return _rms_norm(err_v, scale)


@njit(cache=True, inline="always")
def _predictive_factor(err, err_old, h, h_old, safety):
    """Gustafsson's predictive step-size factor (Hairer and Wanner II, sec. IV.8).

    ``safety err^(-1/4) min(1, (h / h_old) (err_old / err)^(1/4))``, capped at
    :data:`_MAX_FACTOR`; without a previous accepted step (``h_old <= 0``) the
    classical ``safety err^(-1/4)``; :data:`_MAX_FACTOR` for ``err = 0``.

    Parameters
    ----------
    err, err_old : float
        Error norms of this step and of the last accepted one.
    h, h_old : float
        This step and the last accepted one (``h_old <= 0``: none).
    safety : float
        Safety factor (RADAU5: smaller after more Newton iterations).

    Returns
    -------
    float
        Factor for the next step size, at most :data:`_MAX_FACTOR`.
    """
    if err == 0.0:
        return _MAX_FACTOR
    factor = err ** -0.25
    if h_old > 0.0:
        factor *= min(1.0, h / h_old * (err_old / err) ** 0.25)
    return min(_MAX_FACTOR, safety * factor)


@njit(cache=True, inline="always")
def _rejected_step_size(err, err_old, h, h_old, safety):
    """Step size to retry a rejected step with (``err > 1`` or not finite).

    ``h`` times :func:`_predictive_factor`, but by no less than
    :data:`_MIN_FACTOR`; ``_MIN_FACTOR h`` when the error is not finite.
    """
    if math.isfinite(err):
        return h * max(_MIN_FACTOR, _predictive_factor(err, err_old, h, h_old, safety))
    return h * _MIN_FACTOR


@njit(cache=True, inline="always")
def _accepted_step_factor(err, err_old, h, h_old, safety, rejected, recompute_jac):
    """Factor of the step size after an accepted step (Hairer and Wanner II, sec. IV.8).

    :func:`_predictive_factor`, at most 1 right after a rejection, and exactly 1
    for a factor in ``[1, 1.2)`` unless the Jacobian is recomputed, so that the
    LU factors stay valid (RADAU5's rule).
    """
    factor = _predictive_factor(err, err_old, h, h_old, safety)
    if rejected:
        factor = min(1.0, factor)
    if not recompute_jac and 1.0 <= factor < 1.2:
        factor = 1.0
    return factor


@njit(cache=True, inline="always")
def _clip_to_breakpoint(t, h_abs, t_end_seg):
    """The step from ``t`` with size ``h_abs``, clipped to end on the segment's breakpoint.

    Returns
    -------
    t_new : float
        End of the step: ``t + h_abs``, or exactly ``t_end_seg`` if that is not later.
    h : float
        ``t_new - t``.
    clipped : bool
        Whether the step lands on the breakpoint.
    """
    t_new = t + h_abs
    clipped = t_new >= t_end_seg
    if clipped:
        t_new = t_end_seg
    return t_new, t_new - t, clipped


@njit(cache=True, inline="always")
def _store_step(y, y_new, y_old, Z, Qd):
    """Accept a step: ``y_old = y``, ``y = y_new``, and the dense-output coefficients.

    ``Qd = Z^T P`` (:data:`_P`), the coefficients of the step's collocation
    polynomial in :func:`_dense_output`.
    """
    for i in range(N_STATE):
        y_old[i] = y[i]
        for cc in range(3):
            Qd[i, cc] = _P[0, cc] * Z[0, i] + _P[1, cc] * Z[1, i] + _P[2, cc] * Z[2, i]
        y[i] = y_new[i]


@njit(cache=True, inline="always")
def _bisect_event(t_old, h, y_old, Qd, p, bound, ev, ytmp):
    """Locate the zero of event function ``ev`` in the last step by bisection on the dense output.

    The event is positive at ``t_old`` and not positive (or not finite) at
    ``t_old + h``.  Bisects ``x`` in ``[0, 1]`` for 80 halvings or down to a
    few ulps of ``t_old``.

    Returns
    -------
    float
        ``x_hi``: the smallest bracket end where the event was found; the event
        time is ``t_old + x_hi h``.
    """
    lo = 0.0
    hi = 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        x2 = mid * mid
        # the collocation polynomial of _dense_output, with this product order
        for i in range(N_STATE):
            ytmp[i] = y_old[i] + Qd[i, 0] * mid + Qd[i, 1] * x2 + Qd[i, 2] * x2 * mid
        if _event(t_old + mid * h, ytmp, p, bound, ev) > 0.0:
            lo = mid
        else:
            hi = mid
        if (hi - lo) * h <= 4.0 * _EPS * max(1.0, abs(t_old)):
            break
    return hi


@njit(cache=True, inline="always")
def _fired(g):
    """Whether an event function value ``g`` signals its event (``g <= 0`` or not finite)."""
    return g <= 0.0 or not math.isfinite(g)


@njit(cache=True, inline="always")
def _first_event(t, y, t_old, h, y_old, Qd, p, bound, ytmp):
    """The earliest terminal event in the step from ``t_old`` to ``t``, if any.

    Checks both event functions (:func:`_event`) at the end of the step and
    locates each one that fired with :func:`_bisect_event`.

    Returns
    -------
    which : int
        -1 for none, 0 filter singularity, 1 divergence.
    t_ev : float
        The event time (``inf`` for none).
    """
    which = -1
    t_ev = math.inf
    for ev in range(2):
        if _fired(_event(t, y, p, bound, ev)):
            hi = _bisect_event(t_old, h, y_old, Qd, p, bound, ev, ytmp)
            if t_old + hi * h < t_ev:
                t_ev = t_old + hi * h
                which = ev
    return which, t_ev


@njit(cache=True, inline="always")
def _sample_grid(t_lim, t, t_old, h, y, y_old, Qd, grid, gi, out_t, out_y, k_out, store,
                 track, t_stat, p, err_max):
    """Write the output-grid samples up to ``t_lim`` of the last step from its dense output.

    A grid time equal to the step's end takes the step's state ``y``; the
    others :func:`_dense_output`.  Updates the error maxima (:func:`_track`)
    when tracking.

    Returns
    -------
    gi : int
        Index of the next grid time.
    k_out : int
        Number of samples written so far.
    """
    m = grid.shape[0]
    while gi < m and grid[gi] <= t_lim:
        tg = grid[gi]
        gi += 1
        row = k_out if store else 0
        out_t[row] = tg
        if tg == t:
            for i in range(N_STATE):
                out_y[row, i] = y[i]
        else:
            x = (tg - t_old) / h
            x2 = x * x
            x3 = x2 * x
            for i in range(N_STATE):
                out_y[row, i] = _dense_output(y_old[i], Qd[i, 0], Qd[i, 1], Qd[i, 2], x, x2,
                                              x3)
        if track and tg >= t_stat:
            _track(tg, out_y[row], p, err_max)
        k_out += 1
    return gi, k_out


@njit(cache=True, inline="always")
def _sample_event(t_ev, t_old, h, y_old, Qd, out_t, out_y, k_out, store, track, t_stat, p,
                  err_max):
    """Write the event's sample from the dense output, unless a grid sample already has its time.

    Returns
    -------
    int
        Number of samples written so far.
    """
    row = k_out if store else 0
    if not (store and out_t[k_out - 1] == t_ev):
        out_t[row] = t_ev
        x = (t_ev - t_old) / h
        x2 = x * x
        x3 = x2 * x
        for i in range(N_STATE):
            out_y[row, i] = _dense_output(y_old[i], Qd[i, 0], Qd[i, 1], Qd[i, 2], x, x2, x3)
        if track and t_ev >= t_stat:
            _track(t_ev, out_y[row], p, err_max)
        k_out += 1
    return k_out


@njit(cache=True, inline="always")
def _all_finite(y):
    """Whether every component of the state is finite."""
    for i in range(N_STATE):
        if not math.isfinite(y[i]):
            return False
    return True


@njit(cache=True, inline="always")
def _first_sample(t, y, grid, out_t, out_y, track, t_stat, p, err_max):
    """Write the state at ``t = breaks[0]`` as sample 0; return the first grid index after it."""
    out_t[0] = t
    for i in range(N_STATE):
        out_y[0, i] = y[i]
    if track and t >= t_stat:
        _track(t, y, p, err_max)
    m = grid.shape[0]
    gi = 0
    while gi < m and grid[gi] <= t:
        gi += 1
    return gi


@njit(cache=True, inline="always")
def _next_segment(seg, t, y, p, breaks, forces, f, stats):
    """Load disturbance segment ``seg + 1`` at ``t``; ``f = F(t, y)`` with its force
    unless the segment is empty.  Returns ``(seg + 1, its end, its force)``."""
    seg += 1
    t_end_seg = breaks[seg + 1]
    tau_w = forces[seg]
    stats[S_NSEG] += 1
    if t_end_seg > t:
        rhs(t, y, p, tau_w, f)
        stats[S_NFEV] += 1
    return seg, t_end_seg, tau_w


@njit(cache=True, inline="always")
def _bounded_step(t, h_abs, h_old, max_step):
    """The step size proposal clamped to ``[min_step, max_step]``.

    ``min_step`` is ten ulps of ``t``.  A clamped proposal forgets the last step
    (``h_old = -1``: no predictive control on the next one).

    Returns
    -------
    h_abs, h_old, min_step : float
    """
    min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
    if h_abs > max_step:
        h_abs = max_step
        h_old = -1.0
    elif h_abs < min_step:
        h_abs = min_step
        h_old = -1.0
    return h_abs, h_old, min_step


@njit(cache=True, inline="always")
def _attempt_step(t, y, p, tau_w, t_end_seg, carry, tols, y_new, y_old, f, ytmp, ftmp, scale,
                  err_v, Z, W, F, Qd, J, jwork, LUr, pivr, LUc, pivc, wr, wc, stats):
    """One step from ``t``, retried with smaller steps until it is accepted or fails.

    ``carry`` is the integrator's state from the last step, ``(h_abs, h_old, err_old,
    faccon, have_sol, h_sol, lu_ok, h_lu, current_jac, min_step)``, and ``tols`` is
    ``(rtol, atol, newton_tol)`` (tuples: CPython passes a call of more than 30
    arguments as ``*args``, which numba cannot inline).

    Each try: the step clipped to the next breakpoint (:func:`_clip_to_breakpoint`);
    the Newton start (:func:`_newton_start`); the iteration matrices, factorised when
    ``h`` or ``J`` changed (:func:`_factor_iteration_matrices`); the simplified Newton
    iteration (:func:`_newton_iteration`), repeated once with a fresh Jacobian when it
    fails (then ``h`` is halved); the error estimate (:func:`_error_estimate`, refined
    after a rejection, :func:`_refined_error_estimate`); a rejection shrinks ``h``
    (:func:`_rejected_step_size`).  The new state is left in ``y_new``, the stages in
    ``Z``.

    Returns
    -------
    tuple
        ``(failed, rejected, clipped, h_want, h, t_new, n_iter, rate, err, safety,
        faccon, lu_ok, h_lu, current_jac)``: ``failed`` when ``h`` fell below
        ``min_step``; ``h_want`` the step before the clip to a breakpoint; ``h`` the
        step taken, to ``t_new``; the Newton iterations and contraction rate, the
        error norm and the safety factor of the accepted try; the LU and Jacobian
        state to carry on.
    """
    n = N_STATE
    h_abs, h_old, err_old, faccon, have_sol, h_sol, lu_ok, h_lu, current_jac, min_step = carry
    rtol, atol, newton_tol = tols
    rejected = False
    failed = False
    clipped = False
    h_want = h_abs
    n_iter = 0
    rate = 0.0
    err = 0.0
    h = h_abs
    t_new = t
    safety = 0.9
    while True:
        if h_abs < min_step:
            failed = True
            break
        h_want = h_abs
        t_new, h, clipped = _clip_to_breakpoint(t, h_abs, t_end_seg)
        h_abs = h
        stats[S_NSTEP] += 1
        for i in range(n):
            scale[i] = atol + abs(y[i]) * rtol
        faccon = max(faccon, _EPS) ** 0.8
        # stages: simplified Newton; once more with a fresh Jacobian if it fails
        converged = False
        while True:
            _newton_start(have_sol, h, h_sol, y, y_old, Qd, Z)
            if not lu_ok or h != h_lu:
                stats[S_NLU] += 1
                lu_ok = _factor_iteration_matrices(h, J, LUr, pivr, LUc, pivc)
                if not lu_ok:
                    break
                h_lu = h
            converged, n_iter, rate, faccon = _newton_iteration(
                t, y, h, p, tau_w, LUr, pivr, LUc, pivc, scale, newton_tol, faccon,
                Z, W, F, ytmp, wr, wc, stats,
            )
            if converged or current_jac:
                break
            jacobian(t, y, p, J, jwork)
            stats[S_NJEV] += 1
            current_jac = True
            lu_ok = False
        if not converged:
            h_abs = 0.5 * h
            lu_ok = False
            faccon = 1.0
            stats[S_NREJECT] += 1
            continue
        # the method is stiffly accurate: the last stage is the new state
        for i in range(n):
            y_new[i] = y[i] + Z[2, i]
        err = _error_estimate(y, y_new, Z, f, h, LUr, pivr, rtol, atol, err_v, ftmp, scale)
        if rejected and err > 1.0:
            err = _refined_error_estimate(t, y, p, tau_w, LUr, pivr, err_v, ftmp, scale,
                                          ytmp, stats)
        safety = 0.9 * (2 * _NEWTON_MAXITER + 1) / (2 * _NEWTON_MAXITER + n_iter)
        if err > 1.0 or not math.isfinite(err):
            h_abs = _rejected_step_size(err, err_old, h, h_old, safety)
            rejected = True
            stats[S_NREJECT] += 1
            continue
        break
    return (failed, rejected, clipped, h_want, h, t_new, n_iter, rate, err, safety, faccon,
            lu_ok, h_lu, current_jac)


@njit(cache=True, inline="always")
def _accept_step(t_new, h, h_want, err, err_old, h_old, safety, rejected, clipped, n_iter,
                 rate, y, y_new, y_old, Z, Qd, p, tau_w, f, J, jwork, stats):
    """Take the accepted step to ``t_new``: the next step size, the new state and its
    derivative, and a fresh Jacobian when Newton contracted slowly.

    The next ``h`` from :func:`_accepted_step_factor`; a step clipped to a breakpoint
    keeps the size from before the clip and forgets the step (no predictive control).
    :func:`_store_step` moves ``y`` to ``y_old`` and ``y_new`` to ``y`` and keeps the
    collocation polynomial in ``Qd``.

    Returns
    -------
    h_next, h_old, err_old : float
        The next proposal and the step and error of the predictive controller.
    recompute_jac : bool
        Whether ``J`` was recomputed at the new state.
    """
    stats[S_NACCEPT] += 1
    recompute_jac = n_iter > 2 and rate > _THET
    h_next = h * _accepted_step_factor(err, err_old, h, h_old, safety, rejected,
                                       recompute_jac)
    if clipped:
        # landed on a breakpoint: go on with the step size from before the clip
        h_next = max(h_next, h_want)
        h_old = -1.0
    else:
        h_old = h
        err_old = max(err, 1e-2)
    _store_step(y, y_new, y_old, Z, Qd)
    rhs(t_new, y, p, tau_w, f)
    stats[S_NFEV] += 1
    if recompute_jac:
        jacobian(t_new, y, p, J, jwork)
        stats[S_NJEV] += 1
    return h_next, h_old, err_old, recompute_jac


@njit(cache=True, inline="always")
def _step_back(t_old, y, y_old, p, tau_w, f, stats):
    """Return to the start of the last step (``y = y_old``, ``f = F(t_old, y)``), to
    redo it with smaller steps before an event ends the run."""
    for i in range(N_STATE):
        y[i] = y_old[i]
    rhs(t_old, y, p, tau_w, f)
    stats[S_NFEV] += 1


@njit(cache=True, inline="always")
def _finish(status, t, y, k_out, store, out_t, out_y, stats, stats_out, err_max, err_out):
    """Close a run: after a solver failure the last good state as the final sample; the
    counters and error maxima written to the caller's arrays once (:func:`integrate`)."""
    if status == STATUS_SOLVER_FAILED and math.isfinite(t):
        row = k_out if store else 0
        if not (store and out_t[k_out - 1] == t):
            out_t[row] = t
            for i in range(N_STATE):
                out_y[row, i] = y[i]
            k_out += 1
    stats[S_NOUT] = k_out if store else 1
    for i in range(N_STATS - 1):
        stats_out[i] += stats[i]
    stats_out[S_NOUT] = stats[S_NOUT]
    for i in range(3):
        err_out[i] = err_max[i]


@njit(cache=True)
def integrate(y0, p, breaks, forces, n_seg, grid, opts, out_t, out_y, stats_out, err_out,
              store) -> int:
    """Integrate the closed loop from ``breaks[0]`` to ``breaks[n_seg]``.

    Parameters
    ----------
    y0 : ndarray (9,)
        Initial state ``[eta, nu, theta]``.
    p : ndarray (N_PARAMS + table,)
        Packed parameters (:mod:`shiptrack.sim.compiled.kernels`).
    breaks, forces : ndarray (>= n_seg + 1,), (>= n_seg, 3)
        Disturbance breakpoints, s, increasing, and the body-frame force on each segment.
    n_seg : int
        Number of segments used (the arrays may be padded).
    grid : ndarray (m,)
        Output times, increasing, within ``[breaks[0], breaks[n_seg]]``.
    opts : ndarray (N_OPTIONS,)
        ``[rtol, atol, max_step, divergence_bound, first_step (0: auto),
        max_steps, t_stat]`` (:func:`shiptrack.sim.compiled.params.pack_options`).
    out_t, out_y : ndarray (m + 1,), (m + 1, 9)
        Samples when ``store``: ``t = breaks[0]``, the grid times after it, and
        the event time if an event ended the run.  Without ``store`` only row
        0 is used; it ends as the last sample.
    stats_out : ndarray of int64 (N_STATS,)
        Counters, incremented (:data:`STAT_NAMES`).
    err_out : ndarray (3,)
        Running maxima of ``|e_i|`` (heading wrapped) over the samples at
        ``t >= t_stat``, updated in place when ``t_stat`` is finite.
    store : bool
        Keep every sample, or only the last.

    Returns
    -------
    int
        ``STATUS_OK``, ``STATUS_FILTER_SINGULAR``, ``STATUS_DIVERGED`` or
        ``STATUS_SOLVER_FAILED``.

    Notes
    -----
    One step (Hairer and Wanner II, sec. IV.8), each part an inlined helper: the
    step size bounded (:func:`_bounded_step`), tried and retried until accepted
    (:func:`_attempt_step`), taken (:func:`_accept_step`); the terminal events
    (:func:`_first_event`), confirmed with smaller steps (:func:`_step_back`); the
    samples on the output grid and at an event (:func:`_sample_grid`,
    :func:`_sample_event`).
    """
    n = N_STATE
    # RADAU5 maps the user tolerances onto its third-order error estimate
    rtol = 0.1 * opts[O_RTOL] ** (2.0 / 3.0)
    atol = rtol * opts[O_ATOL] / opts[O_RTOL]
    bound = opts[O_BOUND]
    t_stat = opts[O_T_STAT]
    track = t_stat < math.inf
    newton_tol = max(10.0 * _EPS / rtol, min(0.03, math.sqrt(rtol)))
    # counters and maxima are kept locally and written once at the end: in a
    # parallel batch, neighbouring runs' output rows share cache lines
    stats = np.zeros(N_STATS, dtype=np.int64)
    err_max = err_out.copy()
    y = y0.copy()
    y_new, y_old, f, ytmp = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    ftmp, scale, err_v, wr = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    Z, W, F, Qd = np.zeros((3, n)), np.empty((3, n)), np.empty((3, n)), np.zeros((n, 3))
    J, jwork, LUr = np.empty((n, n)), np.empty(N_WORK), np.empty((n, n))
    LUc, wc = np.empty((n, n), dtype=np.complex128), np.empty(n, dtype=np.complex128)
    pivr, pivc = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)

    seg, t, t_end_seg, tau_w = 0, breaks[0], breaks[1], forces[0]
    stats[S_NSEG] += 1
    rhs(t, y, p, tau_w, f)
    jacobian(t, y, p, J, jwork)
    stats[S_NFEV] += 1
    stats[S_NJEV] += 1
    gi = _first_sample(t, y, grid, out_t, out_y, track, t_stat, p, err_max)
    k_out, m = 1, grid.shape[0]
    h_abs = opts[O_FIRST_STEP]
    if h_abs <= 0.0:
        h_abs = _initial_step(t, y, f, p, tau_w, rtol, atol, ytmp, ftmp, stats)
    if _event(t, y, p, bound, 1) < 0.0:
        # as shiptrack.sim.continuous: an initial position error beyond the bound ends the run
        t_end_seg, n_seg = t, 0
    status = STATUS_OK if n_seg > 0 else STATUS_DIVERGED
    h_old, err_old, faccon, h_sol, t_old, h_lu, t_confirm = -1.0, -1.0, 1.0, 1.0, t, 0.0, -math.inf
    have_sol, lu_ok, current_jac, n_confirm = False, False, True, 0

    while status == STATUS_OK:
        if t >= t_end_seg:  # segments: a step never crosses a breakpoint
            if seg >= n_seg - 1:
                break
            seg, t_end_seg, tau_w = _next_segment(seg, t, y, p, breaks, forces, f, stats)
            if t_end_seg <= t:
                continue
        if stats[S_NSTEP] >= opts[O_MAX_STEPS]:
            status = STATUS_SOLVER_FAILED
            break
        h_abs, h_old, min_step = _bounded_step(t, h_abs, h_old, opts[O_MAX_STEP])
        (failed, rejected, clipped, h_want, h, t_new, n_iter, rate, err, safety, faccon,
         lu_ok, h_lu, current_jac) = _attempt_step(
            t, y, p, tau_w, t_end_seg, (h_abs, h_old, err_old, faccon, have_sol, h_sol, lu_ok,
                                        h_lu, current_jac, min_step), (rtol, atol, newton_tol),
            y_new, y_old, f, ytmp, ftmp, scale, err_v, Z, W, F, Qd, J, jwork, LUr, pivr, LUc,
            pivc, wr, wc, stats)
        if failed:
            status = STATUS_SOLVER_FAILED
            break
        t_old, t, h_sol, have_sol = t, t_new, h, True
        h_abs, h_old, err_old, current_jac = _accept_step(
            t_new, h, h_want, err, err_old, h_old, safety, rejected, clipped, n_iter, rate,
            y, y_new, y_old, Z, Qd, p, tau_w, f, J, jwork, stats)
        lu_ok = lu_ok and not current_jac
        # events, each confirmed with smaller steps before it ends the run: a large
        # step through a stiff transient can overshoot |theta| -> pi/2
        which, t_ev = -1, math.inf
        if _fired(_event(t, y, p, bound, 0)) or _fired(_event(t, y, p, bound, 1)):
            which, t_ev = _first_event(t, y, t_old, h, y_old, Qd, p, bound, ytmp)
        if which >= 0 and n_confirm < _CONFIRM_RETRIES and h > 1e3 * min_step:
            n_confirm, t_confirm, t = n_confirm + 1, t_ev, t_old
            _step_back(t, y, y_old, p, tau_w, f, stats)
            have_sol, lu_ok, current_jac, h_old, h_abs = False, False, False, -1.0, 0.1 * h
            continue
        if which < 0 and t > t_confirm:
            n_confirm = 0
        # outputs
        t_lim = t if which < 0 else t_ev
        if gi < m and grid[gi] <= t_lim:
            gi, k_out = _sample_grid(t_lim, t, t_old, h, y, y_old, Qd, grid, gi, out_t, out_y,
                                     k_out, store, track, t_stat, p, err_max)
        if which >= 0:
            k_out = _sample_event(t_ev, t_old, h, y_old, Qd, out_t, out_y, k_out, store,
                                  track, t_stat, p, err_max)
            status = STATUS_FILTER_SINGULAR if which == 0 else STATUS_DIVERGED
            break
        if not _all_finite(y):
            t = t_old
            for i in range(n):
                y[i] = y_old[i]
            status = STATUS_SOLVER_FAILED
            break
    _finish(status, t, y, k_out, store, out_t, out_y, stats, stats_out, err_max, err_out)
    return status


@njit(cache=True, parallel=True)
def integrate_many(y0, p, breaks, forces, nseg, grid, opts, out_t, out_y, stats, err_max, status,
                   store) -> None:
    """:func:`integrate` for N independent runs, in parallel (``prange`` over runs).

    Every array has one leading row per run and is preallocated by the caller
    (:func:`shiptrack.sim.compiled.batch.run_packed`); ``status[i]`` receives run
    ``i``'s status code.
    """
    for i in prange(y0.shape[0]):
        status[i] = integrate(
            y0[i], p[i], breaks[i], forces[i], nseg[i], grid, opts[i], out_t[i], out_y[i],
            stats[i], err_max[i], store,
        )
