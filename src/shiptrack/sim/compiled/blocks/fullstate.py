"""Compiled forms of the full-state baselines (PD, PID, backstepping), their own module.

The readable forms are :class:`shiptrack.control.baselines.PDFeedForward`,
``PIDFeedForward`` and ``Backstepping``, run by ``SampledFullState`` (the command
from the estimate, the PID integral by explicit Euler over the period).  Each law has
its compiled form here, with the array signature of :mod:`shiptrack.blocks`
(``CompiledForm``): ``step(state, y, t, params, out_command, out_state)``,
``y = [eta (3), nu (3), eta_d (3), eta_d' (3), eta_d'' (3)]``.  The laws evaluate
their own reference from ``params`` (the same closed form as the loop's), so they do
not read the reference part of ``y``.

``e = eta - eta_d`` (heading wrapped), ``eta' = R(psi) nu``, gains diagonal, nominal
``M``, ``D``:

* :func:`pd_step` [``PDFeedForward``], :func:`pid_step` [``PIDFeedForward``]:
  ``a = eta_d'' - Kd (eta' - eta_d') - Kp e (- Ki z)``,
  ``nu_r' = R^T (a - R S(r) nu) = R^T a - S(r) nu``,
  ``tau = M nu_r' + C(nu) nu + D nu``; ``z' = e`` (PID; else 0), and with the
  anti-windup ``z' = e - R M^-1 (sat(tau) - tau) / (Ki T_t)``
  (``PIDFeedForward.rate``; nominal ``M^-1``) (Fossen 2011, sec. 12.2.1).
* :func:`backstepping_step` [``Backstepping``]: ``eta_r' = eta_d' - Lam e``,
  ``nu_r = R^T eta_r'``, ``z2 = nu - nu_r``,
  ``nu_r' = R^T (eta_d'' - Lam (eta' - eta_d')) - S(r) nu_r``,
  ``tau = M nu_r' + C(nu) nu_r + D nu_r - R^T Kp e - Kd z2`` (Fossen 2011, sec. 13.3).

The rotation, ``C(nu) x`` and the matrix products are those of
:mod:`shiptrack.sim.compiled.equations`.  State: ``[z (3), end code]``; a non-finite
estimate or command gives a zero command and the end code
``END_ESTIMATE_NONFINITE`` / ``END_COMMAND_NONFINITE`` (``SampledFullState.step``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from shiptrack.sim.compiled.blocks._observer import diag3
from shiptrack.sim.compiled.equations import (
    body_to_earth,
    coriolis_apply,
    coriolis_force,
    earth_to_body,
    mat3_vec,
    wrap_angle,
)
from shiptrack.sim.compiled.sampled_kernels import (
    END_COMMAND_NONFINITE,
    END_ESTIMATE_NONFINITE,
    END_T_FINAL,
    reference,
    reference_pack,
)

__all__ = ["pd_step", "pid_step", "backstepping_step", "pd_law", "backstepping_law",
           "pack", "form"]

#: Parameter layout: nominal M, D, M^-1 (row-major), the period, the diagonal gains
#: lam, kp, kd, ki, PID's anti-windup (flag, limits (3), tracking times (3)), reference.
F_M = 0
F_D = 9
F_MINV = 18
F_H = 27
F_LAM = 28
F_KP = 31
F_KD = 34
F_KI = 37
F_AW = 40
F_AWLIM = 41
F_AWTT = 44
F_REF = 47
N_FPAR = 62
#: State: the integral z (3), the loop's end code.
S_END = 3
N_FSTATE = 4


@njit(cache=True)
def pd_law(t: float, eta: np.ndarray, nu: np.ndarray, z: np.ndarray, par: np.ndarray,
           integral: bool, tau: np.ndarray, zdot: np.ndarray) -> None:
    """``tau`` and ``z'`` of the PD (``integral`` False) or PID law (module docstring)."""
    ref = np.empty(9)
    reference(t, par, ref, F_REF)
    c = math.cos(eta[2])
    s = math.sin(eta[2])
    u = nu[0]
    v = nu[1]
    r = nu[2]
    e0 = eta[0] - ref[0]
    e1 = eta[1] - ref[1]
    e2 = wrap_angle(eta[2] - ref[2])
    ed0, ed1 = body_to_earth(c, s, u, v)  # eta' = R nu
    ed2 = r
    for i in range(3):
        zdot[i] = 0.0
    a0 = ref[6] - par[F_KD] * (ed0 - ref[3]) - par[F_KP] * e0
    a1 = ref[7] - par[F_KD + 1] * (ed1 - ref[4]) - par[F_KP + 1] * e1
    a2 = ref[8] - par[F_KD + 2] * (ed2 - ref[5]) - par[F_KP + 2] * e2
    if integral:
        a0 -= par[F_KI] * z[0]
        a1 -= par[F_KI + 1] * z[1]
        a2 -= par[F_KI + 2] * z[2]
        zdot[0] = e0
        zdot[1] = e1
        zdot[2] = e2
    ab0, ab1 = earth_to_body(c, s, a0, a1)
    # nu_r' = R^T a - S(r) nu
    q0 = ab0 + r * v
    q1 = ab1 - r * u
    q2 = a2
    m0, m1, m2 = mat3_vec(par, F_M, q0, q1, q2)
    c0, c1, c2 = coriolis_force(u, v, r, par, F_M)
    d0, d1, d2 = mat3_vec(par, F_D, u, v, r)
    tau[0] = m0 + c0 + d0
    tau[1] = m1 + c1 + d1
    tau[2] = m2 + c2 + d2
    if integral and par[F_AW] != 0.0:
        # back-calculation: z' = e - R M^-1 (sat(tau) - tau) / (Ki T_t)
        x0 = min(max(tau[0], -par[F_AWLIM]), par[F_AWLIM]) - tau[0]
        x1 = min(max(tau[1], -par[F_AWLIM + 1]), par[F_AWLIM + 1]) - tau[1]
        x2 = min(max(tau[2], -par[F_AWLIM + 2]), par[F_AWLIM + 2]) - tau[2]
        b0, b1, b2 = mat3_vec(par, F_MINV, x0, x1, x2)
        w0, w1 = body_to_earth(c, s, b0, b1)
        zdot[0] = e0 - w0 / (par[F_KI] * par[F_AWTT])
        zdot[1] = e1 - w1 / (par[F_KI + 1] * par[F_AWTT + 1])
        zdot[2] = e2 - b2 / (par[F_KI + 2] * par[F_AWTT + 2])


@njit(cache=True)
def backstepping_law(t: float, eta: np.ndarray, nu: np.ndarray, par: np.ndarray,
                     tau: np.ndarray) -> None:
    """``tau`` of the backstepping law (module docstring)."""
    ref = np.empty(9)
    reference(t, par, ref, F_REF)
    c = math.cos(eta[2])
    s = math.sin(eta[2])
    u = nu[0]
    v = nu[1]
    r = nu[2]
    e0 = eta[0] - ref[0]
    e1 = eta[1] - ref[1]
    e2 = wrap_angle(eta[2] - ref[2])
    ed0, ed1 = body_to_earth(c, s, u, v)  # eta' = R nu
    ed2 = r
    er0 = ref[3] - par[F_LAM] * e0  # eta_r' = eta_d' - Lam z1
    er1 = ref[4] - par[F_LAM + 1] * e1
    er2 = ref[5] - par[F_LAM + 2] * e2
    nr0, nr1 = earth_to_body(c, s, er0, er1)  # nu_r = R^T eta_r'
    nr2 = er2
    g0 = ref[6] - par[F_LAM] * (ed0 - ref[3])
    g1 = ref[7] - par[F_LAM + 1] * (ed1 - ref[4])
    g2 = ref[8] - par[F_LAM + 2] * (ed2 - ref[5])
    gb0, gb1 = earth_to_body(c, s, g0, g1)
    # nu_r' = R^T (...) - S(r) nu_r, S(r) x = [-r x_2, r x_1, 0]
    a0 = gb0 + r * nr1
    a1 = gb1 - r * nr0
    a2 = g2
    m0, m1, m2 = mat3_vec(par, F_M, a0, a1, a2)
    c0, c1, c2 = coriolis_apply(u, v, r, nr0, nr1, nr2, par, F_M)
    d0, d1, d2 = mat3_vec(par, F_D, nr0, nr1, nr2)
    k0, k1 = earth_to_body(c, s, par[F_KP] * e0, par[F_KP + 1] * e1)  # R^T Kp z1
    k2 = par[F_KP + 2] * e2
    tau[0] = m0 + c0 + d0 - k0 - par[F_KD] * (u - nr0)
    tau[1] = m1 + c1 + d1 - k1 - par[F_KD + 1] * (v - nr1)
    tau[2] = m2 + c2 + d2 - k2 - par[F_KD + 2] * (r - nr2)


@njit(cache=True)
def _begin(state: np.ndarray, y: np.ndarray, out_command: np.ndarray,
           out_state: np.ndarray) -> bool:
    """Copy the state; False (zero command, ``END_ESTIMATE_NONFINITE``) for a non-finite
    estimate."""
    for i in range(N_FSTATE):
        out_state[i] = state[i]
    out_state[S_END] = END_T_FINAL
    for i in range(6):
        if not math.isfinite(y[i]):
            for j in range(3):
                out_command[j] = 0.0
            out_state[S_END] = END_ESTIMATE_NONFINITE
            return False
    return True


@njit(cache=True)
def _finish(par: np.ndarray, zdot: np.ndarray, out_command: np.ndarray,
            out_state: np.ndarray) -> None:
    """``z += h z'``; a non-finite command: zero, ``z`` kept, ``END_COMMAND_NONFINITE``."""
    if not (math.isfinite(out_command[0]) and math.isfinite(out_command[1])
            and math.isfinite(out_command[2])):
        for j in range(3):
            out_command[j] = 0.0
        out_state[S_END] = END_COMMAND_NONFINITE
        return
    h = par[F_H]
    for i in range(3):
        out_state[i] = out_state[i] + h * zdot[i]


@njit(cache=True)
def pd_step(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
            out_command: np.ndarray, out_state: np.ndarray) -> None:
    """Compiled form of ``SampledFullState(PDFeedForward)``."""
    if not _begin(state, y, out_command, out_state):
        return
    zdot = np.empty(3)
    pd_law(t, y[0:3], y[3:6], state[0:3], params, False, out_command, zdot)
    _finish(params, zdot, out_command, out_state)


@njit(cache=True)
def pid_step(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
             out_command: np.ndarray, out_state: np.ndarray) -> None:
    """Compiled form of ``SampledFullState(PIDFeedForward)``."""
    if not _begin(state, y, out_command, out_state):
        return
    zdot = np.empty(3)
    pd_law(t, y[0:3], y[3:6], state[0:3], params, True, out_command, zdot)
    _finish(params, zdot, out_command, out_state)


@njit(cache=True)
def backstepping_step(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
                      out_command: np.ndarray, out_state: np.ndarray) -> None:
    """Compiled form of ``SampledFullState(Backstepping)``."""
    if not _begin(state, y, out_command, out_state):
        return
    zdot = np.zeros(3)
    backstepping_law(t, y[0:3], y[3:6], params, out_command)
    _finish(params, zdot, out_command, out_state)


def pack(controller: Any, kind: str) -> np.ndarray:
    """``params`` of the step of a ``SampledFullState`` whose law is ``kind`` (``F_*``)."""
    law = controller.law
    p = np.zeros(N_FPAR)
    p[F_M:F_M + 9] = np.asarray(law.vessel.M, dtype=float).ravel()
    p[F_D:F_D + 9] = np.asarray(law.vessel.D, dtype=float).ravel()
    p[F_H] = controller.period
    head, table = reference_pack(law.reference, N_FPAR)  # a table: after N_FPAR
    p[F_REF:F_REF + 15] = head
    p[F_KP:F_KP + 3] = diag3(law.kp, "kp")
    p[F_KD:F_KD + 3] = diag3(law.kd, "kd")
    if kind == "backstepping":
        p[F_LAM:F_LAM + 3] = diag3(law.lam, "lam")
    if kind == "pid":
        p[F_KI:F_KI + 3] = diag3(law.ki, "ki")
        if law.anti_windup:
            p[F_AW] = 1.0
            p[F_AWLIM:F_AWLIM + 3] = law.limit
            p[F_AWTT:F_AWTT + 3] = law.tracking_time
            p[F_MINV:F_MINV + 9] = np.asarray(law.vessel.M_inv, dtype=float).ravel()
    return np.concatenate((p, table))


def form(controller: Any, kind: str) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a ``SampledFullState`` whose law is
    ``kind`` (``"pd"``, ``"pid"`` or ``"backstepping"``)."""
    from shiptrack.blocks import CompiledForm

    function = {"pd": pd_step, "pid": pid_step, "backstepping": backstepping_step}[kind]
    signals = {"z": (0, 3)} if kind == "pid" else {}
    return CompiledForm(function, pack(controller, kind), N_FSTATE,
                        initial_state=np.zeros(N_FSTATE), status=S_END, signals=signals)
