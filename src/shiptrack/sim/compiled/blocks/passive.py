"""Compiled form of the passive observer (Fossen and Strand 1999), its own module.

The readable form is :class:`shiptrack.control.observers.PassiveObserver`.
:func:`passive_rhs` is ``x'`` of ``x = [xi (6), eta_hat, b_hat, nu_hat]``,
:func:`passive_rk4` its RK4 substeps over a period with the measurement held to first
order, :func:`update` the compiled form (signature in
:mod:`shiptrack.sim.compiled.blocks._observer`).  Own state from ``OS_X``: ``x`` (15)
and the last measurement ``y_n-1`` (3, NaN where missing).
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
    coriolis_force,
    earth_to_body,
    mat3_vec,
    wrap_angle,
)

__all__ = ["passive_rhs", "passive_rk4", "update", "pack", "form"]

#: Parameters from ``OB_OWN``: RK4 substeps, diagonal gains ``K2``, ``K3``, ``K4``, bias
#: time constants ``T_b``, wave-filter flag, ``K1`` (2 rows of 3), wave frequency ``w0``
#: and damping ``lam``, the Coriolis flag (1: the model has ``-C(nu_hat) nu_hat``).
PO_NSUB = 28
PO_K2 = 29
PO_K3 = 32
PO_K4 = 35
PO_TB = 38
PO_WAVE = 41
PO_K1 = 42
PO_W0 = 48
PO_LAM = 49
PO_COR = 50
N_PPAR = 51
N_PSTATE = OS_X + 18


@njit(cache=True)
def passive_rhs(x: np.ndarray, dx: np.ndarray, ym: np.ndarray, have: np.ndarray,
                tau: np.ndarray, par: np.ndarray, yt: np.ndarray) -> None:
    """``x'`` of the passive observer, ``x = [xi (6), eta_hat, b_hat, nu_hat]``
    [``PassiveObserver.rate``].

    ``y~ = y - (eta_hat + xi_2)`` (wave filter) or ``y - eta_hat``, heading wrapped,
    0 in missing rows; ``R = R(y_psi)``, or ``R(psi_hat)`` when the heading is missing;
    ``xi_1' = xi_2 + K1_1 y~``, ``xi_2' = -w0^2 xi_1 - 2 lam w0 xi_2 + K1_2 y~``,
    ``eta_hat' = R nu_hat + K2 y~``, ``b_hat' = -b_hat / T_b + K3 y~``,
    ``nu_hat' = M^-1 (-D nu_hat + R^T b_hat + tau + R^T (K4 y~) [- C(nu_hat) nu_hat])``.
    """
    o = 0  # the observer's own parameter array
    wave = par[o + PO_WAVE] != 0.0
    if wave:
        innovation(ym, have, x[6] + x[3], x[7] + x[4], x[8] + x[5], yt)
    else:
        innovation(ym, have, x[6], x[7], x[8], yt)
    psi = ym[2] if have[2] else x[8]
    c = math.cos(psi)
    s = math.sin(psi)
    if wave:
        w0 = par[o + PO_W0]
        lam = par[o + PO_LAM]
        for i in range(3):
            dx[i] = x[3 + i] + par[o + PO_K1 + i] * yt[i]
            dx[3 + i] = (-w0 ** 2 * x[i] - 2 * lam * w0 * x[3 + i]
                         + par[o + PO_K1 + 3 + i] * yt[i])
    else:
        for i in range(6):
            dx[i] = 0.0
    v0, v1 = body_to_earth(c, s, x[12], x[13])
    dx[6] = v0 + par[o + PO_K2] * yt[0]
    dx[7] = v1 + par[o + PO_K2 + 1] * yt[1]
    dx[8] = x[14] + par[o + PO_K2 + 2] * yt[2]
    for i in range(3):
        dx[9 + i] = -x[9 + i] / par[o + PO_TB + i] + par[o + PO_K3 + i] * yt[i]
    d0, d1, d2 = mat3_vec(par, o + OB_D, x[12], x[13], x[14])
    b0, b1 = earth_to_body(c, s, x[9], x[10])
    q0, q1 = earth_to_body(c, s, par[o + PO_K4] * yt[0], par[o + PO_K4 + 1] * yt[1])
    f0 = -d0 + b0 + tau[0] + q0
    f1 = -d1 + b1 + tau[1] + q1
    f2 = -d2 + x[11] + tau[2] + par[o + PO_K4 + 2] * yt[2]
    if par[o + PO_COR] != 0.0:
        c0, c1, c2 = coriolis_force(x[12], x[13], x[14], par, o + OB_M)
        f0 = f0 - c0
        f1 = f1 - c1
        f2 = f2 - c2
    a0, a1, a2 = mat3_vec(par, o + OB_MINV, f0, f1, f2)
    dx[12] = a0
    dx[13] = a1
    dx[14] = a2


@njit(cache=True)
def passive_rk4(x: np.ndarray, y0: np.ndarray, dy: np.ndarray, have: np.ndarray,
                tau: np.ndarray, h: float, nsub: int, par: np.ndarray) -> None:
    """``nsub`` classical RK4 substeps of :func:`passive_rhs` over ``h`` s, in place
    [``PassiveObserver.update``]: the command held, the measurement ``y0 + a dy``
    at each stage's fraction ``a`` of the period (a first-order hold)."""
    n = 15
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    yt = np.empty(3)
    ym = np.empty(3)
    dt = h / nsub
    for i_sub in range(nsub):
        a = i_sub / nsub
        for j in range(3):
            ym[j] = y0[j] + a * dy[j]
        passive_rhs(x, k1, ym, have, tau, par, yt)
        am = a + 0.5 / nsub
        for j in range(3):
            ym[j] = y0[j] + am * dy[j]
        for i in range(n):
            tmp[i] = x[i] + 0.5 * dt * k1[i]
        passive_rhs(tmp, k2, ym, have, tau, par, yt)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * dt * k2[i]
        passive_rhs(tmp, k3, ym, have, tau, par, yt)
        ae = a + 1.0 / nsub
        for j in range(3):
            ym[j] = y0[j] + ae * dy[j]
        for i in range(n):
            tmp[i] = x[i] + dt * k3[i]
        passive_rhs(tmp, k4, ym, have, tau, par, yt)
        for i in range(n):
            x[i] = x[i] + dt / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@njit(cache=True)
def update(state: np.ndarray, y: np.ndarray, command: np.ndarray, t: float,
           params: np.ndarray, out_estimate: np.ndarray, out_state: np.ndarray) -> None:
    """One tick [``PassiveObserver.update``]; the first takes the measured pose (0 in
    missing rows) and zero velocity.  ``command``: the force the controller expects
    over the period that just ended."""
    ym = np.empty(3)
    have = np.empty(3, dtype=np.bool_)
    started = begin(state, y, out_state, ym, have)
    X = out_state[OS_X:]
    yl = X[15:18]  # y_n-1, NaN where it was missing
    if not started:
        for i in range(15):
            X[i] = 0.0
        for i in range(3):
            X[6 + i] = ym[i] if have[i] else 0.0
    else:
        if have[2] and math.isfinite(yl[2]):
            ym[2] = yl[2] + wrap_angle(ym[2] - yl[2])  # unwrapped against the last
        y0 = np.empty(3)
        dy = np.empty(3)
        for i in range(3):
            y0[i] = yl[i] if (math.isfinite(yl[i]) and have[i]) else ym[i]
            dy[i] = ym[i] - y0[i]
        passive_rk4(X, y0, dy, have, command, params[OB_H], int(params[PO_NSUB]), params)
    for i in range(3):
        yl[i] = ym[i]
    for i in range(3):
        out_estimate[i] = X[6 + i]
        out_estimate[3 + i] = X[12 + i]
    finish(out_estimate, out_state)


def pack(observer: Any) -> np.ndarray:
    """``params`` of :func:`update` for a ``PassiveObserver``."""
    from shiptrack.control import observers as obs

    p = np.zeros(N_PPAR)
    pack_model(p, observer)
    p[PO_NSUB] = obs.N_SUB
    for name, off in (("K2", PO_K2), ("K3", PO_K3), ("K4", PO_K4), ("T_b", PO_TB)):
        p[off:off + 3] = diag3(getattr(observer, name), name)
    p[PO_COR] = 1.0 if getattr(observer, "coriolis", False) else 0.0
    if observer.wave_filter:
        p[PO_WAVE] = 1.0
        p[PO_K1:PO_K1 + 6] = np.asarray(observer.K1, dtype=float).reshape(6)
        p[PO_W0] = observer.wave_frequency
        p[PO_LAM] = observer.wave_damping
    return p


def form(observer: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a ``PassiveObserver``."""
    from shiptrack.blocks import CompiledForm
    from shiptrack.sim.compiled.blocks._observer import OS_NPRED

    return CompiledForm(update, pack(observer), N_PSTATE, initial_state=np.zeros(N_PSTATE),
                        counters={"n_predicted": OS_NPRED}, bias=OS_X + 9)
