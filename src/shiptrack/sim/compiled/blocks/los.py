"""Compiled form of LOS path following (:class:`shiptrack.control.path_following.PathFollowing`).

The same arithmetic as the readable block, in the same order, on arrays (the
signature of :class:`shiptrack.blocks.CompiledForm`:
``step(state, y, t, params, out_command, out_state)``, ``y = [eta (3), nu (3), ...]``):
the along-track switching test and the leg's errors
(:func:`shiptrack.control.guidance.next_leg`, ``leg_errors``), the LOS law
(``LineOfSight.heading`` and ``rate``: plain, integral, adaptive), the heading filter
(``heading_filter_rate``), the PID heading autopilot and the PI surge loop, with
the saturation to the surge-yaw budget and the conditional integration of both
integrals when the block has a ``budget`` (``SurgeYawBudget.saturate``,
``clamped_integral`` of :mod:`shiptrack.control.windup`), and the projection of
the ILOS integral (``LineOfSight.integral_bound``).  The reference part of ``y``
is not read: path following has no time reference.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from shiptrack.sim.compiled.equations import wrap_angle
from shiptrack.sim.compiled.sampled_kernels import (
    END_COMMAND_NONFINITE,
    END_ESTIMATE_NONFINITE,
    END_T_FINAL,
)

__all__ = ["los_step", "pack", "form", "KINDS"]

#: Guidance law codes of ``P_KIND``.
KINDS = {"los": 0.0, "ilos": 1.0, "alos": 2.0}
#: Parameter layout.
P_N = 0           # number of waypoints
P_KIND = 1
P_DELTA = 2
P_KAPPA = 3
P_GAMMA = 4
P_RADIUS = 5
P_SPEED = 6
P_KF = 7
P_KP = 8
P_KD = 9
P_KI = 10
P_KPU = 11
P_KIU = 12
P_M33 = 13
P_D33 = 14
P_D11 = 15
P_H = 16
P_ZMAX = 17       # bound of |z| (inf: none)
P_AW = 18         # 1: saturate to the budget and clamp the integrals
P_WP = 19         # waypoints x0, y0, x1, y1, ...; then, with P_AW, the budget
#: The budget after the waypoints (``SurgeYawBudget.pack``): yaw min, yaw max, the
#: number m of half-planes, then m rows (n_u, n_r, offset).
B_YAW_LO = 0
B_YAW_HI = 1
B_M = 2
B_ROWS = 3
#: Below this |n_u| a half-plane does not bound the surge force (``windup._EPS``).
_EPS = 1e-12
#: State layout.
S_LEG = 0
S_Z = 1
S_PSI_F = 2       # NaN: not started
S_INT_PSI = 3
S_INT_U = 4
S_CROSS = 5
S_ALONG = 6
S_DONE = 7
S_END = 8
N_STATE = 9


@njit(cache=True)
def _saturate(par: np.ndarray, base: int, tau_u: float, tau_r: float) -> tuple[float, float]:
    """``SurgeYawBudget.saturate`` on the budget packed at ``par[base:]``: yaw first."""
    r = min(max(tau_r, par[base + B_YAW_LO]), par[base + B_YAW_HI])
    lo = -math.inf
    hi = math.inf
    for i in range(int(par[base + B_M])):
        row = base + B_ROWS + 3 * i
        n_u = par[row]
        bound = (par[row + 2] - par[row + 1] * r) / n_u if abs(n_u) > _EPS else 0.0
        if n_u > _EPS:
            hi = min(hi, bound)
        elif n_u < -_EPS:
            lo = max(lo, bound)
    if lo > hi:
        lo = 0.5 * (lo + hi)
        hi = lo
    return min(max(tau_u, lo), hi), r


@njit(cache=True)
def _clamped(integral: float, increment: float, excess: float) -> float:
    """``clamped_integral``: no step that drives a saturated demand further out."""
    if excess * increment < 0.0:
        return integral
    return integral + increment


@njit(cache=True)
def _leg(par: np.ndarray, k: int, x: float, y: float) -> tuple[float, float, float, float]:
    """``(along, cross, pi_p, length)`` of leg ``k`` (``leg_errors``)."""
    x0 = par[P_WP + 2 * k]
    y0 = par[P_WP + 2 * k + 1]
    x1 = par[P_WP + 2 * k + 2]
    y1 = par[P_WP + 2 * k + 3]
    pi_p = math.atan2(y1 - y0, x1 - x0)
    c = math.cos(pi_p)
    s = math.sin(pi_p)
    dx = x - x0
    dy = y - y0
    return c * dx + s * dy, -s * dx + c * dy, pi_p, math.hypot(x1 - x0, y1 - y0)


@njit(cache=True)
def los_step(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
             out_command: np.ndarray, out_state: np.ndarray) -> None:
    """Compiled form of ``PathFollowing.step``."""
    for i in range(N_STATE):
        out_state[i] = state[i]
    out_state[S_END] = END_T_FINAL
    for i in range(6):
        if not math.isfinite(y[i]):
            for j in range(3):
                out_command[j] = 0.0
            out_state[S_END] = END_ESTIMATE_NONFINITE
            return
    par = params
    n = int(par[P_N])
    px = y[0]
    py = y[1]
    psi = y[2]
    k0 = int(state[S_LEG])
    k = k0
    while k < n - 2:                     # next_leg: the along-track test
        along, _, _, length = _leg(par, k, px, py)
        if length - along >= par[P_RADIUS]:
            break
        k += 1
    along, cross, pi_p, length = _leg(par, k, px, py)
    done = state[S_DONE] != 0.0 or (k == n - 2 and along >= length)
    kind = par[P_KIND]
    z = state[S_Z]
    if k != k0 and kind == 1.0:
        z = 0.0
    delta = par[P_DELTA]
    if kind == 1.0:
        psi_d = pi_p - math.atan((cross + par[P_KAPPA] * z) / delta)
        zdot = delta * cross / (delta * delta + (cross + par[P_KAPPA] * z) ** 2)
    elif kind == 2.0:
        psi_d = pi_p - z - math.atan(cross / delta)
        zdot = par[P_GAMMA] * delta / math.sqrt(delta * delta + cross * cross) * cross
    else:
        psi_d = pi_p - math.atan(cross / delta)
        zdot = 0.0
    psi_f = psi if math.isnan(state[S_PSI_F]) else state[S_PSI_F]
    r_d = par[P_KF] * wrap_angle(psi_d - psi_f)
    e_psi = wrap_angle(psi - psi_f)
    tau_r = (par[P_M33] * (-par[P_KF] * r_d) + par[P_D33] * r_d - par[P_KP] * e_psi
             - par[P_KD] * (y[5] - r_d) - par[P_KI] * state[S_INT_PSI])
    u_d = 0.0 if done else par[P_SPEED]
    e_u = y[3] - u_d
    tau_u = par[P_D11] * u_d - par[P_KPU] * e_u - par[P_KIU] * state[S_INT_U]
    if not (math.isfinite(tau_u) and math.isfinite(tau_r)):
        for j in range(3):
            out_command[j] = 0.0
        out_state[S_END] = END_COMMAND_NONFINITE
        return
    h = par[P_H]
    if par[P_AW] != 0.0:                 # saturation (yaw first), conditional integration
        sat_u, sat_r = _saturate(par, P_WP + 2 * n, tau_u, tau_r)
        int_psi = _clamped(state[S_INT_PSI], h * e_psi, tau_r - sat_r)
        int_u = _clamped(state[S_INT_U], h * e_u, tau_u - sat_u)
        tau_u = sat_u
        tau_r = sat_r
    else:
        int_psi = state[S_INT_PSI] + h * e_psi
        int_u = state[S_INT_U] + h * e_u
    out_command[0] = tau_u
    out_command[1] = 0.0
    out_command[2] = tau_r
    out_state[S_LEG] = k
    out_state[S_Z] = min(max(z + h * zdot, -par[P_ZMAX]), par[P_ZMAX])
    out_state[S_PSI_F] = wrap_angle(psi_f + h * r_d)
    out_state[S_INT_PSI] = int_psi
    out_state[S_INT_U] = int_u
    out_state[S_CROSS] = cross
    out_state[S_ALONG] = along
    out_state[S_DONE] = 1.0 if done else 0.0


def pack(block: Any) -> np.ndarray:
    """``params`` of :func:`los_step` for a ``PathFollowing`` block (``P_*``)."""
    wp = np.asarray(block.waypoints, dtype=float)
    budget = np.zeros(0) if block.budget is None else block.budget.pack()
    p = np.zeros(P_WP + wp.size + budget.size)
    kp, kd, ki = block.heading_gains
    kpu, kiu = block.speed_gains
    p[P_N] = wp.shape[0]
    p[P_KIND] = KINDS[block.guidance.kind]
    p[P_DELTA] = block.guidance.lookahead
    p[P_KAPPA] = block.guidance.kappa
    p[P_GAMMA] = block.guidance.gamma
    p[P_RADIUS] = block.radius
    p[P_SPEED] = block.speed
    p[P_KF] = block.filter_gain
    p[P_KP], p[P_KD], p[P_KI] = kp, kd, ki
    p[P_KPU], p[P_KIU] = kpu, kiu
    p[P_M33], p[P_D33], p[P_D11] = block.M[2, 2], block.D[2, 2], block.D[0, 0]
    p[P_H] = block.period
    p[P_ZMAX] = block.guidance.integral_bound
    p[P_AW] = 0.0 if block.budget is None else 1.0
    p[P_WP:P_WP + wp.size] = wp.ravel()
    p[P_WP + wp.size:] = budget
    return p


def form(block: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a ``PathFollowing`` block."""
    from shiptrack.blocks import CompiledForm

    initial = np.zeros(N_STATE)
    initial[S_PSI_F] = math.nan
    return CompiledForm(
        function=los_step, params=pack(block), state_size=N_STATE, initial_state=initial,
        status=S_END,
        signals={"cross_track_error": (S_CROSS, 1), "along_track_error": (S_ALONG, 1),
                 "leg": (S_LEG, 1), "guidance_state": (S_Z, 1),
                 "heading_command": (S_PSI_F, 1), "heading_integral": (S_INT_PSI, 1),
                 "speed_integral": (S_INT_U, 1)})
