"""Compiled form of the extended Kalman filter on ``[eta, nu, b]``, its own module.

The readable form is :class:`shiptrack.control.observers.ExtendedKalmanFilter`.
:func:`model_rhs` and :func:`model_jacobian` are its model and analytic Jacobian,
:func:`ekf_predict` the RK4 prediction (``F`` the product of the substeps'
fourth-order Taylor matrices), :func:`ekf_correct` the Joseph update, :func:`update`
the compiled form (signature in :mod:`shiptrack.sim.compiled.blocks._observer`).
Own state from ``OS_X``: ``x`` (9) and ``P`` (81, row-major).

The same equations as the readable form, in another order of the same sums
(results equal to rounding), arranged for a real-time step (issue 22):

* no heap allocation per call: scratch arrays live on the stack
  (:func:`~shiptrack.sim.compiled.blocks._observer.scratch`), and the 1 to 3
  measured rows' ``S`` is solved by Cholesky in place of ``np.linalg.solve``;
* the products use the Jacobian's zeros (:func:`jacobian_times`: of its 81 entries
  31 can be nonzero) and ``F``'s: its columns ``x, y`` stay ``e_x, e_y`` and its
  bias rows stay diagonal, since ``A``'s columns ``x, y`` are zero and its bias
  rows diagonal; the series ``T F`` is evaluated by Horner's rule,
  ``F + dtA (F + dtA/2 (F + dtA/3 (F + dtA/4 F)))``.

The substeps per period are the readable form's ``n_sub`` (``PE_NSUB``; one on every
built-in scenario since issue 22, :func:`shiptrack.control.observers.ekf_substeps`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import carray, njit

from shiptrack.sim.compiled.blocks._observer import (
    OB_D,
    OB_H,
    OB_M,
    OB_MINV,
    OS_X,
    begin,
    diag3,
    finish,
    innovation,
    pack_model,
    scratch,
)
from shiptrack.sim.compiled.equations import (
    body_to_earth,
    earth_to_body,
    mat3_vec,
    plant_acceleration_body,
)

__all__ = ["model_rhs", "model_jacobian", "jacobian_times", "ekf_predict", "ekf_correct",
           "update", "pack", "form"]

#: Parameters from ``OB_OWN``: RK4 substeps, measurement stds (x, y, psi), process stds
#: (u, v, r), initial velocity stds, bias process stds, inverse bias time constants
#: ``1/T_b`` (0: random walk), initial bias stds.
PE_NSUB = 28
PE_SIG = 29
PE_PROC = 32
PE_IVS = 35
PE_BPROC = 38
PE_BINV = 41
PE_IBS = 44
N_EPAR = 47
#: EKF states ``[eta, nu, b]``.
N_EKF = 9
N_ESTATE = OS_X + N_EKF + N_EKF * N_EKF


@njit(cache=True)
def model_rhs(x: np.ndarray, dx: np.ndarray, tau: np.ndarray, par: np.ndarray) -> None:
    """The EKF's model ``[R(psi) nu, M^-1 (tau - C(nu) nu - D nu + R(psi)^T b), -b/T_b]``
    (the observer's nominal ``M``, ``D``) with the shared eq (1) bodies
    [``ExtendedKalmanFilter.f``]."""
    o = 0  # the observer's own parameter array
    c = math.cos(x[2])
    s = math.sin(x[2])
    u = x[3]
    v = x[4]
    r = x[5]
    dx[0], dx[1] = body_to_earth(c, s, u, v)
    dx[2] = r
    d0, d1, d2 = mat3_vec(par, o + OB_D, u, v, r)
    f0, f1 = earth_to_body(c, s, x[6], x[7])
    a0, a1, a2 = plant_acceleration_body(tau[0] + f0, tau[1] + f1, tau[2] + x[8], u, v, r,
                                         d0, d1, d2, par, o + OB_M, o + OB_MINV)
    dx[3] = a0
    dx[4] = a1
    dx[5] = a2
    for i in range(3):
        dx[6 + i] = -par[o + PE_BINV + i] * x[6 + i]


@njit(cache=True)
def model_jacobian(x: np.ndarray, par: np.ndarray, A: np.ndarray) -> None:
    """``A = df/dx`` (9, 9) of :func:`model_rhs` [``observers.model_jacobian``].

    ``d(R nu)/dpsi = R S(1) nu``, ``d(R nu)/dnu = R``; with ``p = (M nu)_{1,2}``
    the rows of ``d(C(nu) nu)/dnu`` are ``-r M_2 - p_2 e_3``, ``r M_1 + p_1 e_3``,
    ``u M_2 - v M_1 + [p_2, -p_1, 0]``; ``A_nu,nu = -M^-1 (dC + D)``;
    ``A_nu,psi = M^-1 (-S(1) R^T b)``, ``A_nu,b = M^-1 R^T``, ``A_b,b = -diag(1/T_b)``.
    """
    o = 0  # the observer's own parameter array
    n = N_EKF
    c = math.cos(x[2])
    s = math.sin(x[2])
    u = x[3]
    v = x[4]
    r = x[5]
    m = par[o + OB_M:o + OB_M + 9]
    p1, p2, _ = mat3_vec(m, 0, u, v, r)
    for i in range(n):
        for j in range(n):
            A[i, j] = 0.0
    # R S(1) nu = R [-v, u, 0]
    A[0, 2], A[1, 2] = body_to_earth(c, s, -v, u)
    A[0, 3] = c
    A[0, 4] = -s
    A[1, 3] = s
    A[1, 4] = c
    A[2, 5] = 1.0
    dC = carray(scratch(9, np.float64), (3, 3))
    for j in range(3):
        dC[0, j] = -r * m[3 + j]
        dC[1, j] = r * m[j]
        dC[2, j] = u * m[3 + j] - v * m[j]
    dC[0, 2] -= p2
    dC[1, 2] += p1
    dC[2, 0] += p2
    dC[2, 1] -= p1
    for i in range(3):
        for j in range(3):
            dC[i, j] += par[o + OB_D + 3 * i + j]
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += par[o + OB_MINV + 3 * i + k] * dC[k, j]
            A[3 + i, 3 + j] = -acc
    # R^T b = [c b1 + s b2, -s b1 + c b2, b3]; its psi-derivative [-s b1 + c b2, -c b1 - s b2, 0]
    g0 = -s * x[6] + c * x[7]
    g1 = -c * x[6] - s * x[7]
    for i in range(3):
        mi0 = par[o + OB_MINV + 3 * i]
        mi1 = par[o + OB_MINV + 3 * i + 1]
        mi2 = par[o + OB_MINV + 3 * i + 2]
        A[3 + i, 2] = mi0 * g0 + mi1 * g1
        A[3 + i, 6] = mi0 * c - mi1 * s
        A[3 + i, 7] = mi0 * s + mi1 * c
        A[3 + i, 8] = mi2
        A[6 + i, 6 + i] = -par[o + PE_BINV + i]


@njit(cache=True)
def jacobian_times(A: np.ndarray, X: np.ndarray, c: float, F: np.ndarray,
                   out: np.ndarray) -> None:
    """``out = F + c A X`` (9 x 9) for a Jacobian ``A`` of :func:`model_jacobian`.

    Only ``A``'s possible nonzeros enter (31 of 81): rows ``x, y``: columns ``psi,
    u, v``; row ``psi``: ``r``; rows ``nu``: ``psi`` to ``b``; rows ``b``: their
    diagonal.  Row by row (``out_i = F_i + c sum_k A_ik X_k``, each entry summed over
    ``k`` in order), so the loops over a row's columns vectorise.  ``out`` must be
    neither ``X`` nor ``F``.
    """
    for i in range(2):
        a2, a3, a4 = A[i, 2], A[i, 3], A[i, 4]
        for j in range(9):
            out[i, j] = F[i, j] + c * (a2 * X[2, j] + a3 * X[3, j] + a4 * X[4, j])
    a5 = A[2, 5]
    for j in range(9):
        out[2, j] = F[2, j] + c * (a5 * X[5, j])
    for i in range(3, 6):
        for j in range(9):
            out[i, j] = A[i, 2] * X[2, j]
        for k in range(3, 9):
            aik = A[i, k]
            for j in range(9):
                out[i, j] += aik * X[k, j]
        for j in range(9):
            out[i, j] = F[i, j] + c * out[i, j]
    for i in range(6, 9):
        aii = A[i, i]
        for j in range(9):
            out[i, j] = F[i, j] + c * (aii * X[i, j])


@njit(cache=True, inline="always")
def transition_times(F: np.ndarray, X: np.ndarray, out: np.ndarray) -> None:
    """``out = F X`` for the EKF's transition matrix ``F``, row by row.

    ``F``'s columns ``x, y`` are ``e_x, e_y`` and its bias rows are diagonal (as every
    product of :func:`jacobian_times` keeps them), so only those entries are read.
    """
    n = N_EKF
    for i in range(6):
        for j in range(n):
            out[i, j] = F[i, 2] * X[2, j]
        for k in range(3, n):
            fik = F[i, k]
            for j in range(n):
                out[i, j] += fik * X[k, j]
        if i < 2:
            for j in range(n):
                out[i, j] += X[i, j]
    for i in range(6, n):
        fii = F[i, i]
        for j in range(n):
            out[i, j] = fii * X[i, j]


@njit(cache=True)
def ekf_predict(x: np.ndarray, P: np.ndarray, tau: np.ndarray, h: float, nsub: int,
                par: np.ndarray) -> None:
    """``(x, P)`` one period on, in place [``ExtendedKalmanFilter.predict``].

    Per substep ``dt = h / nsub``: ``F <- (I + dtA + (dtA)^2/2 + (dtA)^3/6 +
    (dtA)^4/24) F`` with ``A`` at the substep's start (Horner's rule on
    :func:`jacobian_times`), then one RK4 step of ``x``; finally
    ``P <- F P F^T + Q``, ``Q = h diag(0, 0, 0, process_std^2, bias_std^2)``, with
    ``F``'s identity columns ``x, y`` and diagonal bias rows (``A``'s columns
    ``x, y`` are zero and its bias rows diagonal, so every product keeps them).
    Allocates nothing.
    """
    n = N_EKF
    o = 0  # the observer's own parameter array
    dt = h / nsub
    F = carray(scratch(81, np.float64), (n, n))
    A = carray(scratch(81, np.float64), (n, n))
    Y = carray(scratch(81, np.float64), (n, n))
    Z = carray(scratch(81, np.float64), (n, n))
    k1 = carray(scratch(9, np.float64), (n,))
    k2 = carray(scratch(9, np.float64), (n,))
    k3 = carray(scratch(9, np.float64), (n,))
    k4 = carray(scratch(9, np.float64), (n,))
    tmp = carray(scratch(9, np.float64), (n,))
    for i in range(n):
        for j in range(n):
            F[i, j] = 1.0 if i == j else 0.0
    for step in range(nsub):
        model_jacobian(x, par, A)
        # T F = F + dtA (F + dtA/2 (F + dtA/3 (F + dtA/4 F))); at the first substep
        # F = I, and its innermost level is I + dtA/4
        if step == 0:
            for i in range(n):
                for j in range(n):
                    Y[i, j] = (1.0 if i == j else 0.0) + dt / 4.0 * A[i, j]
        else:
            jacobian_times(A, F, dt / 4.0, F, Y)
        jacobian_times(A, Y, dt / 3.0, F, Z)
        jacobian_times(A, Z, dt / 2.0, F, Y)
        jacobian_times(A, Y, dt, F, Z)
        for i in range(n):
            for j in range(n):
                F[i, j] = Z[i, j]
        model_rhs(x, k1, tau, par)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * dt * k1[i]
        model_rhs(tmp, k2, tau, par)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * dt * k2[i]
        model_rhs(tmp, k3, tau, par)
        for i in range(n):
            tmp[i] = x[i] + dt * k3[i]
        model_rhs(tmp, k4, tau, par)
        for i in range(n):
            x[i] = x[i] + dt / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
    transition_times(F, P, Y)  # W = F P
    # P = W F^T = F W^T (symmetric), row by row on Z = W^T
    for i in range(n):
        for j in range(n):
            Z[i, j] = Y[j, i]
    transition_times(F, Z, P)
    for i in range(n):  # exactly symmetric (the upper triangle)
        for j in range(i + 1, n):
            P[j, i] = P[i, j]
    for i in range(3):
        sd = par[o + PE_PROC + i]
        P[3 + i, 3 + i] += h * (sd * sd)
        sb = par[o + PE_BPROC + i]
        P[6 + i, 6 + i] += h * (sb * sb)


@njit(cache=True)
def ekf_correct(x: np.ndarray, P: np.ndarray, ym: np.ndarray, have: np.ndarray,
                par: np.ndarray) -> None:
    """Kalman update with the measured rows of ``[x, y, psi]``, Joseph form, in place
    [``ExtendedKalmanFilter.correct``]: ``S = H P H^T + R_m``, ``K = P H^T S^-1``,
    ``P = (I - KH) P (I - KH)^T + K R_m K^T``, symmetrised; heading innovation wrapped.

    Written for all three channels (loops of fixed length): a missing channel's row
    and column of ``S`` are those of the identity and its row of ``H P`` is zero, so
    its gain column is exactly zero and every product it enters adds exact zeros;
    the measured rows' ``S`` (positive definite: ``R_m > 0``) by its Cholesky
    factor.  Allocates nothing.
    """
    n = N_EKF
    o = 0  # the observer's own parameter array
    if not (have[0] or have[1] or have[2]):
        return
    yt = carray(scratch(3, np.float64), (3,))
    innovation(ym, have, x[0], x[1], x[2], yt)
    var = carray(scratch(3, np.float64), (3,))
    S = carray(scratch(9, np.float64), (3, 3))
    HP = carray(scratch(27, np.float64), (3, n))
    Kt = carray(scratch(27, np.float64), (3, n))  # K^T = S^-1 H P
    KR = carray(scratch(27, np.float64), (3, n))  # (K R_m)^T
    w = carray(scratch(3, np.float64), (3,))
    inv = carray(scratch(3, np.float64), (3,))
    for a in range(3):
        sd = par[o + PE_SIG + a]
        var[a] = sd * sd
        for b in range(3):
            S[a, b] = P[a, b] if have[a] and have[b] else (1.0 if a == b else 0.0)
        if have[a]:
            S[a, a] += var[a]
        for j in range(n):
            HP[a, j] = P[a, j] if have[a] else 0.0
    for a in range(3):  # S = L L^T, L in S's lower triangle; inv[a] = 1 / L_aa
        for b in range(a + 1):
            acc = S[a, b]
            for c in range(b):
                acc -= S[a, c] * S[b, c]
            if a == b:
                S[a, a] = math.sqrt(acc)
                inv[a] = 1.0 / S[a, a]
            else:
                S[a, b] = acc * inv[b]
    for j in range(n):  # L L^T Kt[:, j] = HP[:, j]
        for a in range(3):
            acc = HP[a, j]
            for c in range(a):
                acc -= S[a, c] * Kt[c, j]
            Kt[a, j] = acc * inv[a]
        for a in range(2, -1, -1):
            acc = Kt[a, j]
            for c in range(a + 1, 3):
                acc -= S[c, a] * Kt[c, j]
            Kt[a, j] = acc * inv[a]
    # x + K innov
    for i in range(n):
        x[i] = x[i] + (Kt[0, i] * yt[0] + Kt[1, i] * yt[1] + Kt[2, i] * yt[2])
    # P <- (I - KH) P = P - K (HP), in place (HP keeps the rows it needs)
    for i in range(n):
        for j in range(n):
            P[i, j] = P[i, j] - (Kt[0, i] * HP[0, j] + Kt[1, i] * HP[1, j]
                                 + Kt[2, i] * HP[2, j])
    # P <- P (I - KH)^T + K R_m K^T = P - (P H^T - K R_m) K^T, row by row
    # (w: the row's measured columns less K R_m's row)
    for a in range(3):
        for i in range(n):
            KR[a, i] = Kt[a, i] * var[a]
    for i in range(n):
        for a in range(3):
            w[a] = P[i, a] - KR[a, i]
        for j in range(n):
            P[i, j] = P[i, j] - (w[0] * Kt[0, j] + w[1] * Kt[1, j] + w[2] * Kt[2, j])
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@njit(cache=True)
def update(state: np.ndarray, y: np.ndarray, command: np.ndarray, t: float,
           params: np.ndarray, out_estimate: np.ndarray, out_state: np.ndarray) -> None:
    """One tick [``ExtendedKalmanFilter.update``]: predict with ``command`` (the force the
    controller expects over the period that just ended), correct with the present rows;
    the first takes the measured pose, its variance (1e6 where missing) and zero
    velocity and bias."""
    ym = carray(scratch(3, np.float64), (3,))
    have = carray(scratch(3, np.bool_), (3,))
    started = begin(state, y, out_state, ym, have)
    X = out_state[OS_X:]
    o = 0
    n = N_EKF
    x = X[0:n]
    P = X[n:n + n * n].reshape((n, n))
    if not started:
        for i in range(3):
            x[i] = ym[i] if have[i] else 0.0
            x[3 + i] = 0.0
            x[6 + i] = 0.0
        for i in range(n):
            for j in range(n):
                P[i, j] = 0.0
        for i in range(3):
            sd = params[o + PE_SIG + i]
            P[i, i] = sd * sd if have[i] else 1e6
            iv = params[o + PE_IVS + i]
            P[3 + i, 3 + i] = iv * iv
            ib = params[o + PE_IBS + i]
            P[6 + i, 6 + i] = ib * ib
    else:
        ekf_predict(x, P, command, params[OB_H], int(params[o + PE_NSUB]), params)
        ekf_correct(x, P, ym, have, params)
    for i in range(6):
        out_estimate[i] = x[i]
    finish(out_estimate, out_state)


def pack(observer: Any) -> np.ndarray:
    """``params`` of :func:`update` for an ``ExtendedKalmanFilter``."""
    p = np.zeros(N_EPAR)
    pack_model(p, observer)
    p[PE_NSUB] = observer.n_sub
    p[PE_SIG:PE_SIG + 3] = (observer.position_std, observer.position_std, observer.heading_std)
    p[PE_PROC:PE_PROC + 3] = diag3(observer.process_std, "process_std")
    p[PE_IVS:PE_IVS + 3] = diag3(observer.initial_velocity_std, "initial_velocity_std")
    p[PE_BPROC:PE_BPROC + 3] = diag3(observer.bias_std, "bias_std")
    p[PE_BINV:PE_BINV + 3] = 1.0 / np.asarray(observer.bias_time, dtype=float)
    p[PE_IBS:PE_IBS + 3] = diag3(observer.initial_bias_std, "initial_bias_std")
    return p


def form(observer: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of an ``ExtendedKalmanFilter``."""
    from shiptrack.blocks import CompiledForm
    from shiptrack.sim.compiled.blocks._observer import OS_NPRED

    return CompiledForm(update, pack(observer), N_ESTATE, initial_state=np.zeros(N_ESTATE),
                        counters={"n_predicted": OS_NPRED}, bias=OS_X + 6)
