"""Compiled form of the atan output-feedback controller (law 16 + filter 25), its own module.

The readable form is :class:`shiptrack.control.sampled.SampledController` (with
:class:`shiptrack.control.controller.AtanTracking`); this module is its compiled form
for the compiled sampled loop (:mod:`shiptrack.sim.compiled.sampled_kernels`), with
the array signature of :mod:`shiptrack.blocks` (``CompiledForm``):
``step(state, y, t, params, out_command, out_state)``, ``y = [x, y, psi, r,
eta_d (3), eta_d' (3), eta_d'' (3)]`` (NaN: a missing channel).  The law evaluates
its own reference from ``params`` (it needs ``eta_d'`` at the previous sample as
well, to predict a missing channel), so it does not read the reference part of ``y``.

* :func:`filter_step` -- exact (exponential-integrator) step of filter (25)
  for linearly interpolated ``e`` and frozen ``C_f``
  [``shiptrack.control.sampled.filter_step``].
* :func:`sampled_command` -- control law (16) in the body frame, with the
  high-gain term ``-k2 theta / C_f`` replaced by
  ``K_eff theta = (diag(C_f/|k2|) + h M_eta^-1)^-1 theta`` in the implicit
  form [``sampled_command``, ``implicit_gain``].
* :func:`controller_step` -- one sample: dropout policies predict/hold, heading
  unwrapping, singular policies clip/stop, non-finite handling
  [``SampledController.step``].
* :func:`step` -- the compiled form: :func:`controller_step` on a copy of the
  state, and the loop's end code in ``state[C_END]``.

State (``C_*``): status (``CS_*``), the time, pose and continuous error of the last
sample, ``theta``, counters, the end code.  Parameters (``A_*``): the nominal ``M``,
``D`` (row-major), ``k2``, the period, the gain form, the dropout and singular
policies, the singular margin, the reference (``c0, c1, a, w, p``, 3 each).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from shiptrack.sim.compiled.equations import earth_to_body, law16_alpha, law16_body, wrap_angle
from shiptrack.sim.compiled.sampled_kernels import (
    END_CONTROLLER_NONFINITE,
    END_SINGULAR,
    END_T_FINAL,
    reference,
    reference_pack,
)

__all__ = ["filter_step", "sampled_command", "controller_step", "step", "pack",
           "initial_state", "form"]

#: Controller states (``state[C_STATUS]``).
CS_WAITING = 0
CS_OK = 1
CS_FILTER_SINGULAR = 2
CS_NON_FINITE = 3

#: State layout.
C_STATUS = 0
C_T = 1
C_ETA = 2
C_ELIFT = 5
C_THETA = 8
C_NSTEPS = 11
C_NCLIPPED = 12
C_NPOSMISS = 13
C_NHDGMISS = 14
C_END = 15  # the loop's end code after the step (END_T_FINAL: go on)
N_CSTATE = 16

#: Parameter layout.
A_M = 0
A_D = 9
A_K2 = 18
A_H = 19
A_GAIN = 20  # 0 implicit, 1 explicit
A_DROP = 21  # 0 predict, 1 hold
A_SING = 22  # 0 clip, 1 stop
A_MARGIN = 23
A_REF = 24  # c0 (3), c1 (3), amplitude (3), omega (3), phase (3)
N_APAR = 39


@njit(cache=True)
def filter_step(
    theta: np.ndarray, e_prev: np.ndarray, e_new: np.ndarray, h: float, k2: float,
    out: np.ndarray,
) -> None:
    """Exact step of filter (25) in ``theta = Atan f`` over one sample interval.

    With ``e`` linear between the samples and ``C_f = cos^2 theta_n`` frozen,
    per axis ``theta' = lam theta + b0 + b1 (t - t_n)/h``, ``lam = k2 - c``,
    ``b0 = (c + k2) a_n + k2 delta``, ``b1 = (c + k2)(a_n+1 - a_n)``, so

    ``theta_n+1 = e^{lam h} theta_n + h phi1(lam h) b0 + h phi2(lam h) b1``

    (``a = Atan e`` with wrapped heading, ``delta = (e_n+1 - e_n)/h``; series
    for ``|lam h| < 1e-3``).  ``e_prev``, ``e_new`` carry the continuous
    heading error; ``h`` in s, ``k2`` in 1/s.
    """
    for i in range(3):
        ep = e_prev[i]
        en = e_new[i]
        if i == 2:
            ep = wrap_angle(ep)
            en = wrap_angle(en)
        a0 = math.atan(ep)
        a1 = math.atan(en)
        cth = math.cos(theta[i])
        c = cth * cth
        delta = (e_new[i] - e_prev[i]) / h
        z = (k2 - c) * h
        if abs(z) < 1e-3:
            p1 = 1.0 + z / 2 + z * z / 6 + z ** 3 / 24
            p2 = 0.5 + z / 6 + z * z / 24 + z ** 3 / 120
        else:
            em1 = math.expm1(z)
            p1 = em1 / z
            p2 = (em1 - z) / (z * z)
        E = math.exp(z)
        b0 = (c + k2) * a0 + k2 * delta
        b1 = (c + k2) * (a1 - a0)
        out[i] = E * theta[i] + h * p1 * b0 + h * p2 * b1


@njit(cache=True)
def _solve3(A: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """``x = A^-1 b`` for a 3x3 ``A`` (Gaussian elimination with partial pivoting)."""
    M = A.copy()
    r = b.copy()
    for k in range(3):
        p = k
        for i in range(k + 1, 3):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if p != k:
            for j in range(3):
                tmp = M[k, j]
                M[k, j] = M[p, j]
                M[p, j] = tmp
            tmp = r[k]
            r[k] = r[p]
            r[p] = tmp
        for i in range(k + 1, 3):
            f = M[i, k] / M[k, k]
            for j in range(k, 3):
                M[i, j] -= f * M[k, j]
            r[i] -= f * r[k]
    for i in range(2, -1, -1):
        acc = r[i]
        for j in range(i + 1, 3):
            acc -= M[i, j] * x[j]
        x[i] = acc / M[i, i]


@njit(cache=True)
def sampled_command(
    Mc: np.ndarray, Dc: np.ndarray, psi: float, e: np.ndarray, theta: np.ndarray, k2: float,
    vd: np.ndarray, ad: np.ndarray, h: float, explicit: bool, out: np.ndarray,
) -> None:
    """Body-frame command of law (16) for a command held ``h`` seconds (N, N, N m).

    ``tau = J^T tau_eta``, ``tau_eta = -k2 theta/C_f - Atan e - M_eta (C_e(-theta
    - Atan e) + C_f(-theta + Atan e) - eta_d'') + C_eta(alpha) alpha + D_eta alpha``,
    ``alpha = -theta - Atan e + eta_d'``, evaluated in the body frame as
    ``-G - M (B + beta_3 S beta) + C(beta) beta + D beta`` (``beta = J^T alpha``;
    :func:`shiptrack.sim.compiled.equations.law16_body`, shared with
    :mod:`shiptrack.sim.compiled.kernels`).  Implicit form (``explicit``
    False and ``k2 < 0``): the high-gain term is replaced by
    ``K_eff theta``, ``K_eff = (diag(C_f/|k2|) + h M_eta^-1)^-1``.  ``Mc``,
    ``Dc`` are the controller's row-major 3x3 matrices; ``e`` has a wrapped
    heading.
    """
    implicit = (not explicit) and k2 < 0
    kk = 0.0 if implicit else k2
    c = math.cos(psi)
    s = math.sin(psi)
    tau0, tau1, tau2, _, _, _, Cf0, Cf1, Cf2 = law16_body(
        c, s, e[0], e[1], e[2], theta[0], theta[1], theta[2], vd[0], vd[1], vd[2],
        ad[0], ad[1], ad[2], kk, Mc, 0, Dc, 0,
    )
    out[0] = tau0
    out[1] = tau1
    out[2] = tau2
    if implicit:
        # M_eta^-1 = J M^-1 J^T; K_eff theta = (diag(C_f/|k2|) + h M_eta^-1)^-1 theta
        Mm = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                Mm[i, j] = Mc[3 * i + j]
        Mi = np.empty((3, 3))
        col = np.zeros(3)
        xcol = np.empty(3)
        for j in range(3):
            col[:] = 0.0
            col[j] = 1.0
            _solve3(Mm, col, xcol)
            for i in range(3):
                Mi[i, j] = xcol[i]
        J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        Ka = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for a in range(3):
                    for b in range(3):
                        acc += J[i, a] * Mi[a, b] * J[j, b]
                Ka[i, j] = h * acc
            Ka[i, i] += (Cf0 if i == 0 else Cf1 if i == 1 else Cf2) / -k2
        hi = np.empty(3)
        _solve3(Ka, theta, hi)
        hb0, hb1 = earth_to_body(c, s, hi[0], hi[1])
        out[0] += hb0
        out[1] += hb1
        out[2] += hi[2]


@njit(cache=True)
def controller_step(
    cs: np.ndarray, pos_ok: bool, px: float, py: float, hdg_ok: bool, hdg: float, t: float,
    par: np.ndarray, command: np.ndarray,
) -> None:
    """One sample of the output-feedback controller (``SampledController.step``).

    Updates the state ``cs`` (layout ``C_*``) in place and writes the
    body-frame command (N, N, N m; zero while waiting, stopped or non-finite).
    A missing channel is predicted with ``alpha = eta_d' - theta - Atan e``
    (``A_DROP = 0``) or held (1); compass headings are unwrapped against the
    guess; ``theta`` comes from :func:`filter_step` (filter 25) and is
    clipped to ``pi/2 - margin`` (``A_SING = 0``) or stops the controller (1);
    the command is :func:`sampled_command` (law 16).
    """
    command[0] = 0.0
    command[1] = 0.0
    command[2] = 0.0
    st = int(cs[C_STATUS])
    if st == CS_FILTER_SINGULAR or st == CS_NON_FINITE:
        cs[C_NSTEPS] += 1
        return
    ref = np.empty(9)
    eta = np.empty(3)
    cs[C_NSTEPS] += 1
    cs[C_NPOSMISS] += 0 if pos_ok else 1
    cs[C_NHDGMISS] += 0 if hdg_ok else 1
    if st == CS_WAITING:
        if not (pos_ok and hdg_ok):
            return
        eta[0] = px
        eta[1] = py
        eta[2] = hdg
    else:
        guess = np.empty(3)
        if par[A_DROP] == 0.0:
            reference(cs[C_T], par, ref, A_REF)
            dt = t - cs[C_T]
            for i in range(3):
                ew = cs[C_ELIFT + i]
                if i == 2:
                    ew = wrap_angle(ew)
                vel = law16_alpha(cs[C_THETA + i], math.atan(ew), ref[3 + i])
                guess[i] = cs[C_ETA + i] + dt * vel
        else:
            for i in range(3):
                guess[i] = cs[C_ETA + i]
        eta[0] = px if pos_ok else guess[0]
        eta[1] = py if pos_ok else guess[1]
        eta[2] = guess[2] + wrap_angle(hdg - guess[2]) if hdg_ok else guess[2]
    reference(t, par, ref, A_REF)
    e_lift = np.empty(3)
    for i in range(3):
        e_lift[i] = eta[i] - ref[i]
    k2 = par[A_K2]
    theta = np.zeros(3)
    if st != CS_WAITING:
        filter_step(cs[C_THETA:C_THETA + 3], cs[C_ELIFT:C_ELIFT + 3], e_lift, t - cs[C_T],
                    k2, theta)
    finite = True
    for i in range(3):
        if not (math.isfinite(theta[i]) and math.isfinite(e_lift[i])):
            finite = False
    if not finite:
        cs[C_STATUS] = CS_NON_FINITE
        cs[C_T] = t
        return
    limit = math.pi / 2 - par[A_MARGIN]
    clipped = False
    for i in range(3):
        if abs(theta[i]) > limit:
            clipped = True
    status = CS_OK
    if clipped:
        if par[A_SING] != 0.0:
            status = CS_FILTER_SINGULAR
        for i in range(3):
            theta[i] = min(max(theta[i], -limit), limit)
    cs[C_STATUS] = status
    cs[C_T] = t
    for i in range(3):
        cs[C_ETA + i] = eta[i]
        cs[C_ELIFT + i] = e_lift[i]
        cs[C_THETA + i] = theta[i]
    cs[C_NCLIPPED] += 1 if clipped else 0
    if status != CS_OK:
        return
    ew = e_lift.copy()
    ew[2] = wrap_angle(ew[2])
    sampled_command(par[A_M:A_M + 9], par[A_D:A_D + 9], eta[2], ew, theta, k2,
                    ref[3:6], ref[6:9], par[A_H], par[A_GAIN] != 0.0, command)
    if not (math.isfinite(command[0]) and math.isfinite(command[1])
            and math.isfinite(command[2])):
        command[0] = 0.0
        command[1] = 0.0
        command[2] = 0.0
        cs[C_STATUS] = CS_NON_FINITE


@njit(cache=True)
def step(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
         out_command: np.ndarray, out_state: np.ndarray) -> None:
    """The compiled form (``shiptrack.blocks``): one sample of :func:`controller_step`.

    A channel is present where its value in ``y`` is finite; ``out_state[C_END]`` is
    ``END_SINGULAR`` (the stop policy), ``END_CONTROLLER_NONFINITE`` or ``END_T_FINAL``.
    """
    for i in range(N_CSTATE):
        out_state[i] = state[i]
    px = y[0]
    py = y[1]
    hdg = y[2]
    pos_ok = math.isfinite(px) and math.isfinite(py)
    hdg_ok = math.isfinite(hdg)
    controller_step(out_state, pos_ok, px, py, hdg_ok, hdg, t, params, out_command)
    st = int(out_state[C_STATUS])
    out_state[C_END] = (END_SINGULAR if st == CS_FILTER_SINGULAR else
                        END_CONTROLLER_NONFINITE if st == CS_NON_FINITE else END_T_FINAL)


def pack(controller: Any) -> np.ndarray:
    """``params`` of :func:`step` for a ``SampledController`` (layout ``A_*``)."""
    p = np.zeros(N_APAR)
    vessel = controller.controller.vessel
    p[A_M:A_M + 9] = np.asarray(vessel.M, dtype=float).ravel()
    p[A_D:A_D + 9] = np.asarray(vessel.D, dtype=float).ravel()
    p[A_K2] = controller.k2
    p[A_H] = controller.period
    p[A_GAIN] = 0.0 if controller.gain_form == "implicit" else 1.0
    p[A_DROP] = 0.0 if controller.dropout_policy == "predict" else 1.0
    p[A_SING] = 0.0 if controller.singular_policy == "clip" else 1.0
    p[A_MARGIN] = controller.singular_margin
    head, table = reference_pack(controller.reference, N_APAR)  # a table: after N_APAR
    p[A_REF:A_REF + 15] = head
    return np.concatenate((p, table))


def initial_state() -> np.ndarray:
    """The state before the first sample: waiting, no last sample (NaN)."""
    s = np.zeros(N_CSTATE)
    s[C_STATUS] = CS_WAITING
    s[C_T:C_THETA] = math.nan
    return s


def form(controller: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a ``SampledController``."""
    from shiptrack.blocks import CompiledForm

    return CompiledForm(step, pack(controller), N_CSTATE, initial_state=initial_state(),
                        status=C_END, signals={"eta_used": (C_ETA, 3), "theta": (C_THETA, 3)},
                        counters={"n_clipped": C_NCLIPPED, "n_position_missing": C_NPOSMISS,
                                  "n_heading_missing": C_NHDGMISS})
