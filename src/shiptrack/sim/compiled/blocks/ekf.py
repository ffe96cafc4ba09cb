"""Compiled form of the extended Kalman filter on ``[eta, nu, b]``, its own module.

The readable form is :class:`shiptrack.control.observers.ExtendedKalmanFilter`.
:func:`model_rhs` and :func:`model_jacobian` are its model and analytic Jacobian,
:func:`ekf_predict` the RK4 prediction (``F`` the product of the substeps'
fourth-order Taylor matrices), :func:`ekf_correct` the Joseph update, :func:`update`
the compiled form (signature in :mod:`shiptrack.sim.compiled.blocks._observer`).
Own state from ``OS_X``: ``x`` (9) and ``P`` (81, row-major).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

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
)
from shiptrack.sim.compiled.equations import (
    body_to_earth,
    earth_to_body,
    mat3_vec,
    plant_acceleration_body,
)

__all__ = ["model_rhs", "model_jacobian", "ekf_predict", "ekf_correct", "update", "pack",
           "form"]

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
    dC = np.empty((3, 3))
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
def _matmul(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """``out = A @ B`` for square matrices (a sum over k in order)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc


@njit(cache=True)
def ekf_predict(x: np.ndarray, P: np.ndarray, tau: np.ndarray, h: float, nsub: int,
                par: np.ndarray) -> None:
    """``(x, P)`` one period on, in place [``ExtendedKalmanFilter.predict``].

    Per substep ``dt = h / nsub``: ``F <- (I + hA + (hA)^2/2 + (hA)^3/6 +
    (hA)^4/24) F`` with ``A`` at the substep's start, then one RK4 step of ``x``;
    finally ``P <- F P F^T + Q``, ``Q = h diag(0, 0, 0, process_std^2, bias_std^2)``.
    """
    n = N_EKF
    o = 0  # the observer's own parameter array
    dt = h / nsub
    F = np.eye(n)
    A = np.empty((n, n))
    A2 = np.empty((n, n))
    A3 = np.empty((n, n))
    A4 = np.empty((n, n))
    T = np.empty((n, n))
    Fn = np.empty((n, n))
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    for _ in range(nsub):
        model_jacobian(x, par, A)
        for i in range(n):
            for j in range(n):
                A[i, j] = dt * A[i, j]
        _matmul(A, A, A2)
        _matmul(A2, A, A3)
        _matmul(A2, A2, A4)
        for i in range(n):
            for j in range(n):
                T[i, j] = ((1.0 if i == j else 0.0) + A[i, j] + A2[i, j] / 2
                           + A3[i, j] / 6 + A4[i, j] / 24)
        _matmul(T, F, Fn)
        F[:, :] = Fn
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
    _matmul(F, P, T)
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += T[i, k] * F[j, k]
            P[i, j] = acc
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
    ``P = (I - KH) P (I - KH)^T + K R_m K^T``, symmetrised; heading innovation wrapped."""
    n = N_EKF
    o = 0  # the observer's own parameter array
    rows = np.empty(3, dtype=np.int64)
    m = 0
    for i in range(3):
        if have[i]:
            rows[m] = i
            m += 1
    if m == 0:
        return
    yt = np.empty(3)
    innovation(ym, have, x[0], x[1], x[2], yt)
    var = np.empty(m)
    S = np.empty((m, m))
    HP = np.empty((m, n))
    for a in range(m):
        sd = par[o + PE_SIG + rows[a]]
        var[a] = sd * sd
        for b in range(m):
            S[a, b] = P[rows[a], rows[b]]
        S[a, a] += var[a]
        for j in range(n):
            HP[a, j] = P[rows[a], j]
    Kt = np.linalg.solve(S, HP)  # (m, n): K^T
    # x + K innov
    for i in range(n):
        acc = 0.0
        for a in range(m):
            acc += Kt[a, i] * yt[rows[a]]
        x[i] = x[i] + acc
    IKH = np.eye(n)
    for i in range(n):
        for a in range(m):
            IKH[i, rows[a]] -= Kt[a, i]
    T = np.empty((n, n))
    _matmul(IKH, P, T)
    Pn = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += T[i, k] * IKH[j, k]
            acc2 = 0.0
            for a in range(m):
                acc2 += Kt[a, i] * var[a] * Kt[a, j]
            Pn[i, j] = acc + acc2
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])


@njit(cache=True)
def update(state: np.ndarray, y: np.ndarray, command: np.ndarray, t: float,
           params: np.ndarray, out_estimate: np.ndarray, out_state: np.ndarray) -> None:
    """One tick [``ExtendedKalmanFilter.update``]: predict with ``command`` (the force the
    controller expects over the period that just ended), correct with the present rows;
    the first takes the measured pose, its variance (1e6 where missing) and zero
    velocity and bias."""
    ym = np.empty(3)
    have = np.empty(3, dtype=np.bool_)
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
    from shiptrack.control import observers as obs

    p = np.zeros(N_EPAR)
    pack_model(p, observer)
    p[PE_NSUB] = obs.N_SUB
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
