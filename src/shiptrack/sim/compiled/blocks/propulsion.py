"""Compiled form of a layout's thrusters over a hold, its own module.

The readable form is :class:`shiptrack.world.propulsion.ThrusterDynamics` and its
:class:`~shiptrack.world.propulsion.ThrusterSegment`: per thruster the shaft-speed
command ``n_c = sign(f_c) sqrt(|f_c| / K_T)`` clipped to the rpm limits, the shaft
speed and the azimuth angle in the closed form of the first-order, rate-limited law
(:func:`lag_value`, the scalar twin of
:func:`~shiptrack.world.propulsion.lag_response`), thrust ``T = K_T n|n|``, the force
``B(alpha) T`` (columns ``[1, 0, -l_y]``, ``[0, 1, l_x]``, ``[cos a, sin a,
l_x sin a - l_y cos a]``; Fossen 2021 ch. 11.2, ``thrConfig.m``; a rudder-propeller's
``b(delta) = [1 - kappa (C_D0 + C_L delta^2), kappa C_L delta, -l_y b_x + l_x b_y]`` for
forward thrust and ``[1, 0, -l_y]`` astern,
:meth:`~shiptrack.world.thrusters.RudderPropeller.force_column`), shaft power
``2 pi K_Q |n|^3``, the hold's kinks (ramp ends, shaft zero crossings) and its
energy by 8-point Gauss-Legendre per smooth piece.

Packed forms (:func:`pack`): ``params`` holds :data:`NT` numbers per thruster
(``T_*`` offsets); a hold's segment ``seg`` is ``(4, r)``: start speed (rev/s),
target speed, start angle (rad), target angle.  Every function works on
preallocated arrays and allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shiptrack.world.thrusters import (
    AzimuthThruster,
    MainPropeller,
    RudderPropeller,
    TunnelThruster,
)

__all__ = ["NT", "pack", "lag_value", "ramp_end", "zero_crossing", "begin_segment",
           "state_at", "force_at", "command_force", "power_at", "kinks", "energy", "GL_X",
           "GL_W"]

# per thruster, offsets in a block of NT numbers
T_TN = 0      # shaft time constant, s
T_ACC = 1     # shaft acceleration limit, rev/s^2 (inf: none)
T_NMIN = 2    # reverse speed limit (<= 0), rev/s
T_NMAX = 3    # forward speed limit, rev/s
T_KTF = 4     # thrust coefficients, N/(rev/s)^2
T_KTR = 5
T_KQF = 6     # torque coefficients, N m/(rev/s)^2 (NaN: none)
T_KQR = 7
T_AT = 8      # angle time constant, s (a rudder's rudder_time_constant)
T_AR = 9      # angle rate limit, rad/s (0: fixed thruster; a rudder's rudder_rate)
T_LX = 10     # position, m
T_LY = 11
T_KIND = 12   # 0 main, 1 tunnel, 2 azimuth, 3 rudder behind a propeller
T_FREE = 13   # azimuth: 1 free rotation
T_AMIN = 14   # azimuth angle range, rad (a rudder: -/+ rudder_max)
T_AMAX = 15
T_KAPPA = 16  # rudder: slipstream gain kappa = A_R / A_p
T_CL = 17     # rudder: lift slope C_L,delta, 1/rad
T_CD = 18     # rudder: drag coefficient C_D0
NT = 19

#: Gauss-Legendre nodes and weights on [0, 1] (those of ``shiptrack.world.propulsion``).
_X, _W = np.polynomial.legendre.leggauss(8)
GL_X = 0.5 * (_X + 1.0)
GL_W = 0.5 * _W


def pack(dynamics) -> np.ndarray:
    """``params`` of a :class:`~shiptrack.world.propulsion.ThrusterDynamics` (NT per thruster)."""
    th = dynamics.layout.thrusters
    out = np.zeros(NT * len(th))
    for i, t in enumerate(th):
        b = out[NT * i:NT * (i + 1)]
        s = t.shaft
        b[T_TN], b[T_ACC], b[T_NMIN], b[T_NMAX] = s.time_constant, s.accel_max, s.n_min, s.n_max
        b[T_KTF], b[T_KTR] = s.kt_forward, s.kt_reverse
        b[T_KQF] = math.nan if s.kq_forward is None else s.kq_forward
        b[T_KQR] = math.nan if s.kq_reverse is None else s.kq_reverse
        b[T_LX], b[T_LY] = t.l_x, t.l_y
        if isinstance(t, AzimuthThruster):
            b[T_KIND], b[T_AT], b[T_AR] = 2.0, t.angle_time_constant, t.angle_rate
            b[T_FREE] = 1.0 if t.free_rotation else 0.0
            b[T_AMIN], b[T_AMAX] = t.angle_min, t.angle_max
        elif isinstance(t, RudderPropeller):
            b[T_KIND], b[T_AT], b[T_AR] = 3.0, t.rudder_time_constant, t.rudder_rate
            b[T_AMIN], b[T_AMAX] = -t.rudder_max, t.rudder_max
            b[T_KAPPA], b[T_CL], b[T_CD] = t.slipstream_gain, t.lift_slope, t.drag_coefficient
        elif isinstance(t, TunnelThruster):
            b[T_KIND] = 1.0
        elif isinstance(t, MainPropeller):
            b[T_KIND] = 0.0
        else:
            raise TypeError(f"thrusters: the compiled loop runs main, tunnel, azimuth and "
                            f"rudder thrusters, got {type(t).__name__} ({t.name})")
    return out


@njit(cache=True, inline="always")
def lag_value(x0: float, target: float, T: float, r: float, s: float) -> float:
    """``x(s)`` of ``x' = clip((target - x)/T, -r, r)`` from ``x0`` [``lag_response``].

    A ramp at ``r`` while ``|target - x| > r T``, then ``target - e exp(-(s - t_r)/T)``;
    ``T = 0`` a pure slew stopping at the target (with ``r = inf``: the target at once);
    ``r = 0`` never moves.
    """
    e = target - x0
    mag = abs(e)
    if mag == 0.0:
        return x0
    sign = 1.0 if e > 0 else -1.0
    r_inf = math.isinf(r)
    band = math.inf if r_inf else r * T
    if r_inf:
        t_ramp = 0.0
    elif r == 0.0:
        t_ramp = math.inf
    else:
        t_ramp = max(mag - band, 0.0) / r
    if T == 0.0 or (t_ramp > 0.0 and s <= t_ramp):
        return x0 + sign * min(math.inf if r_inf else r * s, mag)
    e0 = min(mag, band)
    return target - sign * e0 * math.exp(-max(s - t_ramp, 0.0) / (T if T > 0 else 1.0))


@njit(cache=True, inline="always")
def ramp_end(x0: float, target: float, T: float, r: float) -> float:
    """When the ramp of :func:`lag_value` ends, s (0: no ramp) [``_ramp_end``]."""
    mag = abs(target - x0)
    if math.isinf(r) or mag == 0.0 or r == 0.0:
        return 0.0
    return max(mag - r * T, 0.0) / r


@njit(cache=True, inline="always")
def zero_crossing(x0: float, target: float, T: float, r: float) -> float:
    """When :func:`lag_value` crosses 0 towards a target of the other sign (inf: never), s
    [``_zero_crossing``]: ``|x0| / r`` in the ramp, ``t_r + T ln((x_r - target)/-target)``
    in the lag."""
    if not x0 * target < 0.0:
        return math.inf
    tr = ramp_end(x0, target, T, r)
    if tr > 0.0 and abs(x0) / r <= tr:
        return abs(x0) / r
    x_r = x0
    if tr > 0.0:
        x_r = x0 + (1.0 if target > x0 else -1.0) * r * tr
    if T > 0.0 and x_r * target < 0.0:
        return tr + T * math.log((x_r - target) / -target)
    return math.inf


@njit(cache=True)
def begin_segment(params: np.ndarray, r: int, speed: np.ndarray, angle: np.ndarray,
                  thrust_cmd: np.ndarray, angle_cmd: np.ndarray, seg: np.ndarray) -> None:
    """The hold's segment ``seg`` (4, r) from the state and the held commands
    [``ThrusterDynamics.segment``: ``speed_command``, ``angle_command``]."""
    for i in range(r):
        b = NT * i
        f = thrust_cmd[i]
        if f >= 0:
            n = math.sqrt(f / params[b + T_KTF])
        elif params[b + T_KTR] > 0:
            n = -math.sqrt(-f / params[b + T_KTR])
        else:
            n = 0.0
        seg[0, i] = speed[i]
        seg[1, i] = min(max(n, params[b + T_NMIN]), params[b + T_NMAX])
        seg[2, i] = angle[i]
        a = angle[i]
        if params[b + T_KIND] >= 2.0:
            if params[b + T_KIND] == 2.0 and params[b + T_FREE] != 0.0:
                d = angle_cmd[i] - a
                a = a + ((d + math.pi) % (2.0 * math.pi) - math.pi)
            else:
                a = min(max(angle_cmd[i], params[b + T_AMIN]), params[b + T_AMAX])
        seg[3, i] = a


@njit(cache=True, inline="always")
def _speed(params: np.ndarray, b: int, seg: np.ndarray, i: int, s: float) -> float:
    n = lag_value(seg[0, i], seg[1, i], params[b + T_TN], params[b + T_ACC], s)
    return min(max(n, params[b + T_NMIN]), params[b + T_NMAX])


@njit(cache=True, inline="always")
def _angle(params: np.ndarray, b: int, seg: np.ndarray, i: int, s: float) -> float:
    return lag_value(seg[2, i], seg[3, i], params[b + T_AT], params[b + T_AR], s)


@njit(cache=True)
def state_at(params: np.ndarray, r: int, seg: np.ndarray, s: float, speed: np.ndarray,
             angle: np.ndarray, thrust: np.ndarray) -> None:
    """Shaft speeds (rev/s), angles (rad) and thrusts ``K_T n|n|`` (N) at ``s`` of the hold
    [``ThrusterSegment.speed``, ``.angle``, ``.thrust``]."""
    for i in range(r):
        b = NT * i
        n = _speed(params, b, seg, i, s)
        speed[i] = n
        angle[i] = _angle(params, b, seg, i, s)
        thrust[i] = (params[b + T_KTF] if n >= 0 else params[b + T_KTR]) * n * abs(n)


@njit(cache=True)
def force_at(params: np.ndarray, r: int, seg: np.ndarray, s: float) -> tuple[float, float, float]:
    """``B(alpha(s)) T(n(s))`` (N, N, N m) [``ThrusterSegment.__call__``]."""
    X = 0.0
    Y = 0.0
    N = 0.0
    for i in range(r):
        b = NT * i
        n = _speed(params, b, seg, i, s)
        f = (params[b + T_KTF] if n >= 0 else params[b + T_KTR]) * n * abs(n)
        kind = params[b + T_KIND]
        a = _angle(params, b, seg, i, s) if kind >= 2.0 else 0.0
        c0, c1, c2 = _column(params, b, f, a)
        X += c0 * f
        Y += c1 * f
        N += c2 * f
    return X, Y, N


@njit(cache=True, inline="always")
def _column(params: np.ndarray, b: int, f: float, a: float) -> tuple[float, float, float]:
    """The force per thrust of the thruster at ``params[b:]`` for thrust ``f`` at angle ``a``
    [``ThrusterDynamics.force``: ``configuration_matrix``, ``RudderPropeller.force_column``]."""
    kind = params[b + T_KIND]
    lx = params[b + T_LX]
    ly = params[b + T_LY]
    if kind == 0.0:
        return 1.0, 0.0, -ly
    if kind == 1.0:
        return 0.0, 1.0, lx
    if kind == 2.0:
        c = math.cos(a)
        sn = math.sin(a)
        return c, sn, lx * sn - ly * c
    if f <= 0.0:                      # a rudder astern: no inflow, no rudder force
        return 1.0, 0.0, -ly
    k = params[b + T_KAPPA]
    cl = params[b + T_CL]
    bx = 1.0 - k * (params[b + T_CD] + cl * a * a)
    by = k * cl * a
    return bx, by, -ly * bx + lx * by


@njit(cache=True)
def command_force(params: np.ndarray, r: int, thrust: np.ndarray, angle: np.ndarray
                  ) -> tuple[float, float, float]:
    """The force the commands would give if met, ``sum_i col_i(f_i, alpha_i) f_i`` (N, N,
    N m) [``ThrusterDynamics.force`` of the commands, the loop's ``tau_allocated``]."""
    X = 0.0
    Y = 0.0
    N = 0.0
    for i in range(r):
        b = NT * i
        f = thrust[i]
        c0, c1, c2 = _column(params, b, f, angle[i])
        X += c0 * f
        Y += c1 * f
        N += c2 * f
    return X, Y, N


@njit(cache=True, inline="always")
def _power(params: np.ndarray, b: int, n: float) -> float:
    k = params[b + T_KQF] if n >= 0 else params[b + T_KQR]
    return 2.0 * math.pi * k * abs(n) ** 3


@njit(cache=True)
def power_at(params: np.ndarray, r: int, seg: np.ndarray, s: float, out: np.ndarray) -> None:
    """Shaft power ``2 pi K_Q |n|^3`` at ``s``, W per thruster (NaN without ``K_Q``)."""
    for i in range(r):
        b = NT * i
        out[i] = _power(params, b, _speed(params, b, seg, i, s))


@njit(cache=True)
def kinks(params: np.ndarray, r: int, seg: np.ndarray, dt: float, out: np.ndarray) -> int:
    """The times in ``(0, dt)`` where the force is not smooth, sorted and distinct, into
    ``out`` (room for ``3 r``); their number [``ThrusterSegment.kinks``]."""
    m = 0
    for i in range(r):
        b = NT * i
        for k in range(3):
            if k == 0:
                x = ramp_end(seg[0, i], seg[1, i], params[b + T_TN], params[b + T_ACC])
            elif k == 1:
                x = ramp_end(seg[2, i], seg[3, i], params[b + T_AT], params[b + T_AR])
            else:
                x = zero_crossing(seg[0, i], seg[1, i], params[b + T_TN], params[b + T_ACC])
            if not (x > 0.0 and x < dt):
                continue
            j = m
            while j > 0 and out[j - 1] > x:
                j -= 1
            if j > 0 and out[j - 1] == x:
                continue
            for q in range(m, j, -1):
                out[q] = out[q - 1]
            out[j] = x
            m += 1
    return m


@njit(cache=True)
def energy(params: np.ndarray, r: int, seg: np.ndarray, dt: float, cuts: np.ndarray,
           out: np.ndarray) -> None:
    """``int_0^dt P_i(s) ds`` per thruster added to ``out``, J (8-point Gauss-Legendre on
    each smooth piece between the kinks; ``cuts``: room for ``3 r`` numbers)
    [``ThrusterSegment.energy``]."""
    m = kinks(params, r, seg, dt, cuts)
    for i in range(r):
        b = NT * i
        total = 0.0
        a = 0.0
        for p in range(m + 1):
            e = dt if p == m else cuts[p]
            for g in range(8):
                total += (e - a) * GL_W[g] * _power(params, b, _speed(params, b, seg, i,
                                                                    a + (e - a) * GL_X[g]))
            a = e
        out[i] += total
