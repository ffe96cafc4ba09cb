"""Compiled form of the QP thrust allocation, its own module, with its box-QP solver.

The readable form is :class:`shiptrack.control.allocators.QPAllocation` (the QP of
:meth:`shiptrack.control.allocation.QPAllocator.qp`, solved by DAQP).  :func:`step`
builds the same QP each tick -- thrust over ``f_scale`` and the azimuth and rudder
angle changes, the budget-scaled slack on the demand substituted, ``B(alpha)``
linearised about the last commanded angles (a rudder's forward column ``b(delta)`` and
``f_0 b'(delta)``, its thrust kept on the side of its last command; the module
docstring of :mod:`shiptrack.control.allocation`), thrust limits and rates and slew
limits as simple bounds, the thrust cost fixed or power-aware
(:func:`shiptrack.control.allocation.power_weights`) -- and solves it with
:func:`box_qp`, a primal active-set method for a strictly convex QP with simple
bounds (Nocedal and Wright 2006, *Numerical Optimization*, 2nd ed., Algorithm 16.3,
with the working set of bounds: each iteration solves the equality-constrained
subproblem on the free variables by Cholesky, takes the longest feasible step
towards its solution and adds the blocking bound, or, at the subproblem's
solution, drops the bound with the most negative multiplier).  It is warm started
from the last tick's working set (kept in the state), allocates nothing (the
workspace is part of the state) and is exact up to rounding once the working set
is right, like DAQP's dual active set.

Layout of ``params`` (:func:`pack`): a header (``H_*``), then :data:`NQ` numbers
per thruster (``Q_*``), then the per-axis force budget ``tau_scale`` (3).  State:
the last commanded thrusts (r, N) and angles (r, rad), the working set (n =
r + azimuths + rudders: -1 at the lower bound, +1 at the upper, 2 fixed, 0 free), two
counters
(``n_iteration_limit``: solves that hit the iteration limit or met a subproblem matrix
that is not positive definite, e.g. ``angle_weight = 0`` on an idle azimuth, where DAQP
fails; such a tick keeps the feasible start, the last commands clipped to the tick's
bounds; ``n_iterations``: all iterations) and the workspace (with the rudders' sides
and the best of the further solves of an idle rudder-propeller, :func:`step`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

__all__ = ["step", "build", "box_qp", "pack", "form", "state_size", "MAX_ITER_BASE"]

H_R = 0        # number of thrusters r
H_NAZ = 1      # number of steered thrusters (azimuths and rudders)
H_DT = 2       # tick, s
H_WS = 3       # slack weight
H_WC = 4       # change weight
H_WA = 5       # angle weight
H_POWER = 6    # 1: power-aware thrust weights
H_PBAR = 7     # mean full power (power-aware weights), W
H_EPS = 8      # floor of |f_0| / f_scale (power-aware weights)
H_WR = 9       # rudder weight (a rudder's w_a)
H_FLOOR = 10   # RUDDER_FLOOR: a rudder's linearisation thrust, at least, over f_scale
H_STOL = 11    # SIDE_TOL: a rudder's thrust within it of zero (over f_scale) is idle
N_HEAD = 12

Q_KIND = 0     # 0 main, 1 tunnel, 2 azimuth, 3 rudder behind a propeller
Q_LX = 1
Q_LY = 2
Q_LO = 3       # thrust limits, N
Q_HI = 4
Q_FS = 5       # f_scale, N
Q_FDOT = 6     # thrust-rate limit, N/s (inf: none)
Q_W = 7        # thrust weight (base of the power-aware weight)
Q_CF = 8       # power coefficients c = 2 pi K_Q / K_T^1.5 (forward, reverse)
Q_CR = 9
Q_FREE = 10    # azimuth: 1 free rotation
Q_AMIN = 11
Q_AMAX = 12
Q_RATE = 13    # azimuth slew-rate limit (a rudder's rudder_rate), rad/s
Q_KAPPA = 14   # rudder: slipstream gain kappa = A_R / A_p
Q_CL = 15      # rudder: lift slope, 1/rad
Q_CD = 16      # rudder: drag coefficient C_D0
NQ = 17

#: Iteration limit of :func:`box_qp`: ``MAX_ITER_BASE + 4 n``.
MAX_ITER_BASE = 50


def state_size(r: int, n_az: int) -> int:
    """Length of the compiled state for ``r`` thrusters, ``n_az`` of them steered
    (azimuths and rudders)."""
    n = r + n_az
    return 2 * r + n + 2 + 2 * n * n + 8 * n + 3 * n + 3 * r + 5 * n


@njit(cache=True, inline="always")
def _offsets(r: int, n: int) -> tuple:
    s_w = 2 * r
    s_fail = s_w + n
    s_iter = s_fail + 1
    o = s_iter + 1
    return s_w, s_fail, s_iter, o


@njit(cache=True)
def box_qp(H: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, z: np.ndarray,
           W: np.ndarray, n: int, L: np.ndarray, rhs: np.ndarray, g: np.ndarray,
           idx: np.ndarray, max_iter: int) -> int:
    """Minimise ``0.5 z'Hz + q'z`` subject to ``lo <= z <= hi`` (``H`` positive definite).

    ``z`` is the start (made feasible here) and the solution; ``W`` the working set in
    and out (-1 at ``lo``, +1 at ``hi``, 2 fixed: ``lo == hi``, 0 free).  ``L``
    (n x n), ``rhs``, ``g`` (n) and ``idx`` (n, float) are workspace.  Returns the
    number of iterations, or ``-1`` at the iteration limit (``z`` is then feasible but
    maybe not optimal), ``-2`` when a subproblem's matrix is not positive definite.
    """
    for i in range(n):
        if lo[i] == hi[i]:
            W[i] = 2.0
            z[i] = lo[i]
        elif W[i] == -1.0:
            z[i] = lo[i]
        elif W[i] == 1.0:
            z[i] = hi[i]
        else:
            W[i] = 0.0
            z[i] = min(max(z[i], lo[i]), hi[i])
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(q[i]))
        for j in range(n):
            scale = max(scale, abs(H[i, j]))
    tol = 1e-14 * scale
    for it in range(max_iter):
        nf = 0
        for i in range(n):
            if W[i] == 0.0:
                idx[nf] = i
                nf += 1
        # the subproblem on the free variables: H_FF z_F = -(q_F + H_FB z_B)
        for a in range(nf):
            i = int(idx[a])
            acc = -q[i]
            for j in range(n):
                if W[j] != 0.0:
                    acc -= H[i, j] * z[j]
            rhs[a] = acc
            for b in range(a + 1):
                L[a, b] = H[i, int(idx[b])]
        for a in range(nf):  # Cholesky, lower triangle in place
            for b in range(a + 1):
                acc = L[a, b]
                for k in range(b):
                    acc -= L[a, k] * L[b, k]
                if a == b:
                    if not acc > 0.0:
                        return -2
                    L[a, a] = math.sqrt(acc)
                else:
                    L[a, b] = acc / L[b, b]
        for a in range(nf):  # forward, then backward substitution
            acc = rhs[a]
            for k in range(a):
                acc -= L[a, k] * rhs[k]
            rhs[a] = acc / L[a, a]
        for a in range(nf - 1, -1, -1):
            acc = rhs[a]
            for k in range(a + 1, nf):
                acc -= L[k, a] * rhs[k]
            rhs[a] = acc / L[a, a]
        # the longest feasible step towards the subproblem's solution
        alpha = 1.0
        block = -1
        side = 0.0
        for a in range(nf):
            i = int(idx[a])
            d = rhs[a] - z[i]
            if rhs[a] < lo[i] and d < 0.0:
                s = (lo[i] - z[i]) / d
                if s < alpha:
                    alpha, block, side = s, i, -1.0
            elif rhs[a] > hi[i] and d > 0.0:
                s = (hi[i] - z[i]) / d
                if s < alpha:
                    alpha, block, side = s, i, 1.0
        for a in range(nf):
            i = int(idx[a])
            z[i] = rhs[a] if block < 0 else z[i] + alpha * (rhs[a] - z[i])
        if block >= 0:
            W[block] = side
            z[block] = lo[block] if side < 0 else hi[block]
            continue
        # the subproblem's solution: drop the bound with the most negative multiplier
        worst = -tol
        drop = -1
        for i in range(n):
            if W[i] == -1.0 or W[i] == 1.0:
                acc = q[i]
                for j in range(n):
                    acc += H[i, j] * z[j]
                lam = acc if W[i] == -1.0 else -acc
                g[i] = lam
                if lam < worst:
                    worst = lam
                    drop = i
        if drop < 0:
            return it + 1
        W[drop] = 0.0
    return -1


@njit(cache=True)
def build(state: np.ndarray, y: np.ndarray, params: np.ndarray, side: np.ndarray,
          H: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, z: np.ndarray,
          w: np.ndarray, A: np.ndarray) -> None:
    """The tick's QP into ``H``, ``q``, ``lo``, ``hi`` and the feasible start ``z``
    [``QPAllocator.qp``]; ``side`` per thruster (read for rudders: +1 ahead, -1 astern,
    0 open); ``w`` (n) and ``A`` (3 x n) are workspace."""
    r = int(params[H_R])
    naz = int(params[H_NAZ])
    n = r + naz
    dt = params[H_DT]
    ws = params[H_WS]
    wc = params[H_WC]
    ts = params[N_HEAD + NQ * r:N_HEAD + NQ * r + 3]
    k = 0
    for i in range(r):
        b = N_HEAD + NQ * i
        f0 = min(max(state[i], params[b + Q_LO]), params[b + Q_HI])
        a0 = state[r + i]
        fs = params[b + Q_FS]
        kind = params[b + Q_KIND]
        lx = params[b + Q_LX]
        ly = params[b + Q_LY]
        fdot = params[b + Q_FDOT]
        f_lo = max(params[b + Q_LO], f0 - fdot * dt)
        f_hi = min(params[b + Q_HI], f0 + fdot * dt)
        if kind == 0.0:
            c0, c1, c2 = 1.0, 0.0, -ly
        elif kind == 1.0:
            c0, c1, c2 = 0.0, 1.0, lx
        else:
            wk = params[H_WA]
            if kind == 2.0:
                ca = math.cos(a0)
                sa = math.sin(a0)
                c0, c1, c2 = ca, sa, lx * sa - ly * ca
                g0, g1, g2 = -sa * f0, ca * f0, (lx * ca + ly * sa) * f0
            elif side[i] < 0.0:   # a rudder astern: no rudder force, f <= 0
                wk = params[H_WR]
                c0, c1, c2 = 1.0, 0.0, -ly
                g0, g1, g2 = 0.0, 0.0, 0.0
                f_hi = min(f_hi, 0.0)
            else:                 # ahead or open: b(delta_0), f_lin b'(delta_0)
                wk = params[H_WR]
                kap = params[b + Q_KAPPA]
                cl = params[b + Q_CL]
                c0 = 1.0 - kap * (params[b + Q_CD] + cl * a0 * a0)
                c1 = kap * cl * a0
                c2 = -ly * c0 + lx * c1
                kc = kap * cl * max(f0, params[H_FLOOR] * fs)
                g0, g1, g2 = -2.0 * kc * a0, kc, 2.0 * ly * kc * a0 + lx * kc
                if side[i] > 0.0:
                    f_lo = max(f_lo, 0.0)
            A[0, r + k] = g0 / ts[0]
            A[1, r + k] = g1 / ts[1]
            A[2, r + k] = g2 / ts[2]
            dmax = params[b + Q_RATE] * dt
            dn = dmax if dmax > 0 else 1.0
            w[r + k] = wk / dn ** 2
            dlo = -dmax
            dhi = dmax
            if params[b + Q_FREE] == 0.0:
                dlo = max(dlo, params[b + Q_AMIN] - a0)
                dhi = min(dhi, params[b + Q_AMAX] - a0)
            lo[r + k] = dlo
            hi[r + k] = dhi
            z[r + k] = min(max(0.0, dlo), dhi)
            k += 1
        A[0, i] = c0 * fs / ts[0]
        A[1, i] = c1 * fs / ts[1]
        A[2, i] = c2 * fs / ts[2]
        lo[i] = f_lo / fs
        hi[i] = f_hi / fs
        z[i] = f0 / fs
        if params[H_POWER] != 0.0:
            c = params[b + Q_CF] if f0 >= 0 else params[b + Q_CR]
            w[i] = params[b + Q_W] * c * fs ** 2 / math.sqrt(
                max(abs(f0), params[H_EPS] * fs)) / params[H_PBAR]
        else:
            w[i] = params[b + Q_W]
    for i in range(n):
        acc = 0.0
        for a in range(3):
            acc += A[a, i] * (y[a] / ts[a])
        q[i] = -ws * acc
        for j in range(n):
            acc = 0.0
            for a in range(3):
                acc += A[a, i] * A[a, j]
            H[i, j] = ws * acc
    for i in range(r):
        H[i, i] += w[i] + wc
        q[i] -= wc * z[i]   # z holds x0 here
    for kk in range(naz):
        H[r + kk, r + kk] += w[r + kk]
    for i in range(n):      # the form DAQP takes: 1/2 z'(2H)z + (2q)'z
        q[i] *= 2.0
        for j in range(n):
            H[i, j] *= 2.0


@njit(cache=True, inline="always")
def _objective(H: np.ndarray, q: np.ndarray, z: np.ndarray, n: int) -> float:
    acc = 0.0
    for i in range(n):
        zi = z[i]
        acc += q[i] * zi
        for j in range(n):
            acc += 0.5 * zi * H[i, j] * z[j]
    return acc


@njit(cache=True)
def step(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
         out_command: np.ndarray, out_state: np.ndarray) -> None:
    """One tick [``QPAllocation.step``, ``QPAllocator.solve_tick``]: ``y`` the demand
    ``tau`` (N, N, N m); ``out_command`` the thrusts (r, N) then the angles (r, rad); a
    non-finite demand repeats the last commands.  An idle rudder-propeller put astern by
    the first solve gets the two further solves of ``solve_tick`` (all idle ones ahead;
    those astern astern), the lower objective kept."""
    r = int(params[H_R])
    naz = int(params[H_NAZ])
    n = r + naz
    s_w, s_fail, s_iter, o = _offsets(r, n)
    for i in range(state.size):
        out_state[i] = state[i]
    if not (math.isfinite(y[0]) and math.isfinite(y[1]) and math.isfinite(y[2])):
        for i in range(2 * r):
            out_command[i] = state[i]
        return
    H = out_state[o:o + n * n].reshape((n, n))
    o += n * n
    L = out_state[o:o + n * n].reshape((n, n))
    o += n * n
    q = out_state[o:o + n]
    lo = out_state[o + n:o + 2 * n]
    hi = out_state[o + 2 * n:o + 3 * n]
    z = out_state[o + 3 * n:o + 4 * n]
    rhs = out_state[o + 4 * n:o + 5 * n]
    g = out_state[o + 5 * n:o + 6 * n]
    idx = out_state[o + 6 * n:o + 7 * n]
    w = out_state[o + 7 * n:o + 8 * n]      # the thrust weights (first r), then the angles'
    A = out_state[o + 8 * n:o + 11 * n].reshape((3, n))
    o += 11 * n
    side = out_state[o:o + r]               # each thruster's side (rudders), this solve
    first = out_state[o + r:o + 2 * r]      # the sides of the first solve
    neg = out_state[o + 2 * r:o + 3 * r]    # 1: an idle rudder the first solve put astern
    o += 3 * r
    zb = out_state[o:o + n]                 # the best further solve: z, bounds, working set
    lob = out_state[o + n:o + 2 * n]
    hib = out_state[o + 2 * n:o + 3 * n]
    Wb = out_state[o + 3 * n:o + 4 * n]
    W0 = out_state[o + 4 * n:o + 5 * n]     # the last tick's working set (every warm start)
    W = out_state[s_w:s_w + n]
    max_iter = MAX_ITER_BASE + 4 * n
    for i in range(n):
        W0[i] = W[i]
    idle = False
    for i in range(r):
        b = N_HEAD + NQ * i
        f0 = min(max(state[i], params[b + Q_LO]), params[b + Q_HI])
        tol = params[H_STOL] * params[b + Q_FS]
        side[i] = 1.0 if f0 > tol else (-1.0 if f0 < -tol else 0.0)
        first[i] = side[i]
    build(state, y, params, side, H, q, lo, hi, z, w, A)
    it = box_qp(H, q, lo, hi, z, W, n, L, rhs, g, idx, max_iter)
    failed = it < 0
    total = max(it, 0)
    for i in range(r):
        neg[i] = 0.0
        if (params[N_HEAD + NQ * i + Q_KIND] == 3.0 and first[i] == 0.0
                and z[i] < -params[H_STOL]):
            neg[i] = 1.0
            idle = True
    if idle:
        best = math.inf
        for variant in range(2):
            for i in range(r):
                side[i] = first[i]
                if params[N_HEAD + NQ * i + Q_KIND] == 3.0 and first[i] == 0.0:
                    side[i] = -1.0 if (variant == 1 and neg[i] != 0.0) else 1.0
                W[i] = W0[i]
            for i in range(r, n):
                W[i] = W0[i]
            build(state, y, params, side, H, q, lo, hi, z, w, A)
            it = box_qp(H, q, lo, hi, z, W, n, L, rhs, g, idx, max_iter)
            failed = failed or it < 0
            total += max(it, 0)
            value = _objective(H, q, z, n)
            if value < best:
                best = value
                for i in range(n):
                    zb[i] = z[i]
                    lob[i] = lo[i]
                    hib[i] = hi[i]
                    Wb[i] = W[i]
        for i in range(n):
            z[i] = zb[i]
            lo[i] = lob[i]
            hi[i] = hib[i]
            W[i] = Wb[i]
    if failed:
        out_state[s_fail] += 1.0
    else:
        out_state[s_iter] += total
    k = 0
    for i in range(r):
        b = N_HEAD + NQ * i
        f = min(max(z[i], lo[i]), hi[i]) * params[b + Q_FS]
        out_command[i] = f
        out_state[i] = f
        a = state[r + i]
        if params[b + Q_KIND] >= 2.0:
            a += min(max(z[r + k], lo[r + k]), hi[r + k])
            k += 1
        out_command[r + i] = a
        out_state[r + i] = a


def pack(block: Any) -> np.ndarray:
    """``params`` of a :class:`~shiptrack.control.allocators.QPAllocation` (module docstring),
    from its :class:`~shiptrack.control.allocation.QPAllocator`'s own scales and weights."""
    from shiptrack.control.allocation import POWER_FLOOR, RUDDER_FLOOR, SIDE_TOL
    from shiptrack.world.thrusters import (
        AzimuthThruster,
        MainPropeller,
        RudderPropeller,
        TunnelThruster,
    )

    solver = block._solver
    w, f_scale, tau_scale, power = solver._scales
    L = block.layout
    r = len(L.thrusters)
    lo, hi = L.thrust_limits()
    head = np.zeros(N_HEAD)
    head[H_R], head[H_NAZ], head[H_DT] = r, len(L.steered_index), solver.dt
    head[H_WS], head[H_WC], head[H_WA] = (solver.slack_weight, solver.change_weight,
                                          solver.angle_weight)
    head[H_WR], head[H_FLOOR], head[H_STOL] = solver.rudder_weight, RUDDER_FLOOR, SIDE_TOL
    if power is not None:
        head[H_POWER] = 1.0
        head[H_PBAR] = float(np.mean(power[0] * f_scale ** 1.5))
        head[H_EPS] = POWER_FLOOR
    per = np.zeros((r, NQ))
    for i, t in enumerate(L.thrusters):
        row = per[i]
        if isinstance(t, AzimuthThruster):
            row[Q_KIND], row[Q_RATE] = 2.0, t.angle_rate
            row[Q_FREE] = 1.0 if t.free_rotation else 0.0
            row[Q_AMIN], row[Q_AMAX] = t.angle_min, t.angle_max
        elif isinstance(t, RudderPropeller):
            row[Q_KIND], row[Q_RATE] = 3.0, t.rudder_rate
            row[Q_AMIN], row[Q_AMAX] = -t.rudder_max, t.rudder_max
            row[Q_KAPPA], row[Q_CL], row[Q_CD] = (t.slipstream_gain, t.lift_slope,
                                                  t.drag_coefficient)
        elif isinstance(t, TunnelThruster):
            row[Q_KIND] = 1.0
        elif not isinstance(t, MainPropeller):
            raise TypeError(f"allocation: the compiled QP allocates main, tunnel, azimuth "
                            f"and rudder thrusters, got {type(t).__name__} ({t.name})")
        row[Q_LX], row[Q_LY] = t.l_x, t.l_y
        row[Q_LO], row[Q_HI], row[Q_FS] = lo[i], hi[i], f_scale[i]
        row[Q_FDOT], row[Q_W] = t.thrust_rate, w[i]
        if power is not None:
            row[Q_CF], row[Q_CR] = power[0][i], power[1][i]
    return np.ascontiguousarray(np.concatenate([head, per.ravel(), tau_scale]))


def form(block: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a ``QPAllocation``: :func:`step`, its
    params, its state (the readable first commands, an empty working set, zero counters and
    workspace), the counters ``n_iteration_limit`` and ``n_iterations``."""
    from shiptrack.blocks import CompiledForm

    L = block.layout
    r = len(L.thrusters)
    n_az = len(L.steered_index)
    size = state_size(r, n_az)
    first = block.initial_state()
    state = np.zeros(size)
    state[:r] = first.thrust
    state[r:2 * r] = first.angles
    _, s_fail, s_iter, _ = _offsets(r, r + n_az)
    return CompiledForm(step, pack(block), size, initial_state=state,
                        counters={"n_iteration_limit": s_fail, "n_iterations": s_iter})
