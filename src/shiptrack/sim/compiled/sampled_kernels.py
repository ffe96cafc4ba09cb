"""Compiled code of the sampled-data loop: blocks, an explicit Runge-Kutta pair, drivers.

This module is the compiled twin of :func:`shiptrack.sim.sampled_loop.simulate_sampled`.
Every function is ``numba.njit(cache=True)`` over plain float64 arrays and
can be called from Python, so that each block can be compared with its
readable form.  The Python glue (:mod:`shiptrack.sim.compiled.sampled`)
realises the random streams with the blocks' own ``realise()`` methods and
packs them into the arrays documented below.

The equations the sampled path shares with the continuous engine -- control
law (16) in the body frame (:func:`shiptrack.sim.compiled.equations.law16_body`),
``J(psi)``, ``C(nu) nu`` and the ``M^-1`` product of eq (1), the closed-form
reference and :func:`wrap_angle` -- come from
:mod:`shiptrack.sim.compiled.equations` (numba ``inline="always"``, so they
are compiled into the callers here with no call and unchanged rounding); the
rest of the sampled path's compiled code lives in this file.  numba's
on-disk cache is invalidated only when a function's *own* source file
changes, so the compile marker is stamped with ``equations.py`` too and
:func:`shiptrack.sim.compiled.cache.ensure_fresh` flushes this module's
numba cache when the marker for the current stamps is missing.  The module
imports only :mod:`math`, :mod:`numpy`, :mod:`numba` and
:mod:`shiptrack.sim.compiled.equations`.

Blocks (readable form in brackets)
----------------------------------
* :func:`plant_acceleration` -- ``nu' = M^-1 (tau - C(nu) nu - D(nu_r) nu_r)``
  with ``nu_r = nu - J^T [V_c, 0]`` and
  ``D(nu_r) = D + sum_j |nu_r,j| D_abs[j] + nu_r,j^2 D_sq[j]``
  [``Plant.acceleration``].
* :func:`wind_speed`, :func:`wind_force` -- NPD gust speed
  ``U(t) = U0 + sum a_i cos(2 pi f_i t + p_i)`` and the ship-at-rest wind load
  [``WindRealisation.speed``, ``wind_force``].  The apparent-wind angle is not
  formed: ``q cos g = -rho |a| a_u / 2``, ``q sin g = -rho |a| a_v / 2`` and
  ``q sin 2g = rho a_u a_v`` (no ``atan2``, no ``cos``/``sin``).
* :func:`wave_force` -- first-order Froude-Krylov force on the box
  [``wave_force``/``box_froude_krylov``] with three sine/cosine pairs per
  component: the phase ``w t + p - k (x cos b + y sin b)``, ``q_x L/2`` and
  ``q_y B/2``; ``L sinc(q L / 2 pi) = 2 sin(q L/2) / q`` and the sine moment
  ``G(q) = 2 sin(q L/2) / q^2 - L cos(q L/2) / q`` share them.  ``cos chi``
  and ``sin chi`` (``chi = b - psi``) come once per call from ``cos psi``,
  ``sin psi`` by the angle-difference formula.  The pairs are computed by
  :func:`sincos` (Cody-Waite reduction, fdlibm polynomials), which is plain
  arithmetic, so LLVM vectorises the component loop.
* :func:`drift_force` -- ``F = c rho g / 2 W sum a_j^2 (1 - e^{-2 k_j T})``
  along the waves, ``W = L |sin chi| + B |cos chi|`` [``drift_force``].
* :func:`current_velocity` -- ``np.interp`` of speed and direction
  [``CurrentRealisation.velocity``].
* :func:`actuator_segment`, :func:`actuator_value` -- the closed-form
  saturation, rate limit and lag of one hold period [``Actuators.segment``,
  ``ActuatorSegment.__call__``].
* :func:`filter_step` -- exact (exponential-integrator) step of filter (25)
  for linearly interpolated ``e`` and frozen ``C_f``
  [``shiptrack.control.sampled.filter_step``].
* :func:`sampled_command` -- control law (16) in the body frame, with the
  high-gain term ``-k2 theta / C_f`` replaced by
  ``K_eff theta = (diag(C_f/|k2|) + h M_eta^-1)^-1 theta`` in the implicit
  form [``sampled_command``, ``implicit_gain``].
* :func:`controller_step` -- one sample of the output-feedback controller:
  dropout policies predict/hold, heading unwrapping, singular policies
  clip/stop, non-finite handling [``SampledController.step``].
* :func:`sensor_latest` -- newest valid sample available by a tick
  [``SensorRealisation.latest``].

Integrator
----------
:func:`rk_step_adaptive` is an explicit embedded Runge-Kutta pair with
scipy's step-size control (``scipy.integrate._ivp.rk``: safety 0.9, factor
in ``[0.2, 10]``, no increase right after a rejection; the DOP853 error norm
``|h| e5^2 / sqrt(n (e5^2 + 0.01 e3^2))`` or the RMS norm of the single
embedded estimate).  The Butcher tableau comes in as arrays (``tab_A``,
``tab_B``, ``tab_C``, ``tab_E5``, ``tab_E3``), taken by the glue from scipy at
import time, so DOP853, RK45 and RK23 share one code path.  The step size is
kept from piece to piece and from tick to tick; only the very first step is
chosen by the Hairer-Norsett-Wanner rule (:func:`initial_step`).  A step
clipped to land on a cut keeps the longer, unclipped proposal; the first
step of a tick (the new command's transient) is capped by the proposal made
after the first step of the previous tick, which cuts the rejections there
by about 40 %.  Steps land
exactly on every tick, actuator ramp end (kink), random-force switch and
sensor sample instant; the true state at a sample instant is recorded when a
step lands on it (exact, no dense output).

Packed run
----------
One run is described by row ``r`` of the arrays ``par`` (scalars, offsets
``P_*``), ``wave`` (4, n: ``w``, ``k``, ``a 2 rho g Z``, phase), ``wind``
(3, n: ``2 pi f``, amplitude, phase), ``cur`` (3, n: times, speed,
direction), ``rfb`` (switch times), ``rfv`` (n, 3: held forces) and ``sens``
(3 sensors x 7 rows x n: times, available, noise0, noise1, bias0, bias1,
valid).  Results go to ``out`` (ticks x :data:`N_COLS`), ``info`` (int64,
``I_*``) and ``finfo`` (float64, ``F_*``).  :func:`run_one` runs one row;
:func:`run_batch` runs many in parallel (``numba.prange``), each exactly as
:func:`run_one` would, so results are bit-identical to single runs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from shiptrack.sim.compiled.equations import (
    body_to_earth,
    earth_to_body,
    law16_alpha,
    law16_body,
    plant_acceleration_body,
    reference_axis,
    wrap_angle,
)

# -- status and end codes ------------------------------------------------------------

#: Run status codes (the :class:`~shiptrack.sim.result.Status` values).
STATUS_OK = 0
STATUS_FILTER_SINGULAR = 1
STATUS_DIVERGED = 2
STATUS_SOLVER_FAILED = 3

#: Why a run ended (selects the message).
END_T_FINAL = 0
END_SINGULAR = 1
END_CONTROLLER_NONFINITE = 2
END_SPEED = 3
END_POSITION = 4
END_STEP_TOO_SMALL = 5
END_STATE_NONFINITE = 6

#: Controller status codes (``ControllerStatus``).
CS_WAITING = 0
CS_OK = 1
CS_FILTER_SINGULAR = 2
CS_NON_FINITE = 3

#: Controller state vector: status, t, eta (3), e_lift (3), theta (3), counters (4).
C_STATUS = 0
C_T = 1
C_ETA = 2
C_ELIFT = 5
C_THETA = 8
C_NSTEPS = 11
C_NCLIPPED = 12
C_NPOSMISS = 13
C_NHDGMISS = 14
N_CSTATE = 15

# -- parameter vector ----------------------------------------------------------------
P_M = 0
P_MINV = 9
P_D = 18
P_DABS = 27
P_DSQ = 54
P_MC = 81
P_DC = 90
P_K2 = 99
P_H = 100
P_GAIN = 101  # 0 implicit, 1 explicit
P_DROP = 102  # 0 predict, 1 hold
P_SING = 103  # 0 clip, 1 stop
P_MARGIN = 104
P_REF = 105  # c0 (3), c1 (3), amplitude (3), omega (3), phase (3)
P_ACT = 120  # flag, limit (3), rate limit (3), time constant (3)
P_WIND = 130  # flag, U0, cos d, sin d, cx, cy, cn, A_F, A_L, L_oa, rho_air, n
P_WAVE = 142  # first-order flag, n, cos b, sin b, L, B, drift flag, drift pre, drift sum
P_NCUR = 151
P_NRF = 152  # number of held force values
P_NRFB = 153  # number of switch times in rfb
P_SENS = 154  # per sensor: present, n samples, dim, wraps
P_TFINAL = 166
P_RTOL = 167
P_ATOL = 168
P_DIVB = 169
P_SPEEDB = 170
P_NTICKS = 171
P_Y0 = 172
P_CUTCAP = 178
P_ORDER = 179  # error-estimator order of the pair
P_DOP = 180  # 1: DOP853 error norm, 0: RMS of the single estimate
P_REFR = 181  # the recorded reference (tracking error, divergence bound): as P_REF
N_PAR = 196

#: Output columns of ``out`` (as SAMPLED_COLUMNS, saturation as 0/1 at the end).
O_T = 0
O_ETA = 1
O_NU = 4
O_ETAD = 7
O_E = 10
O_POS = 13
O_HDG = 15
O_GYRO = 16
O_USED = 17
O_THETA = 20
O_CMD = 23
O_APPLIED = 26
O_ENV = 29
O_CUR = 32
O_SAT = 34
N_COLS = 37

#: Integer results.
I_STATUS = 0
I_END = 1
I_NTICKS = 2
I_NCLIPPED = 3
I_NPOSMISS = 4
I_NHDGMISS = 5
I_NFEV = 6
I_NSTEPS = 7
I_NREJECT = 8
N_INFO = 9

#: Float results: time saturated (3), time rate limited (3), message times (3).
F_TSAT = 0
F_TRATE = 3
F_T0 = 6
F_T1 = 7
F_T2 = 8
N_FINFO = 9

_TWO_OVER_PI = 0.6366197723675814
# pi/2 split in three 33-bit parts (fdlibm's pio2_1, pio2_2, pio2_3): n * part is exact
# for |n| < 2^20, so the reduction is accurate for |x| < 1.6e6 rad.
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


# -- elementary kernels --------------------------------------------------------------


@njit(cache=True, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` within about one ulp for ``|x| < 1.6e6`` rad.

    Cody-Waite reduction ``x = n pi/2 + r`` with a three-part ``pi/2`` and
    fdlibm's minimax polynomials on ``|r| <= pi/4`` (``__kernel_sin``,
    ``__kernel_cos``), the quadrant chosen by selects.  Branch-free
    arithmetic, so a loop of calls vectorises; NaN and inf give NaN.
    """
    n = math.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
    r = r if math.isfinite(x) else math.nan
    z = r * r
    sn = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cs = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    q = np.int64(n) if math.isfinite(n) else np.int64(0)
    odd = (q & 1) == 1
    s = cs if odd else sn
    c = sn if odd else cs
    s = -s if (q & 2) == 2 else s
    c = -c if ((q + 1) & 2) == 2 else c
    return s, c


@njit(cache=True)
def reference(t: float, par: np.ndarray, out: np.ndarray, off: int = P_REF) -> None:
    """``eta_d, eta_d', eta_d''`` at ``t`` (s) into ``out[0:3], out[3:6], out[6:9]``.

    ``eta_d,i = c0_i + c1_i t + a_i sin(w_i t + p_i)`` covers
    :class:`~shiptrack.world.reference.Sinusoid` (``c1 = 0``) and
    :class:`~shiptrack.world.reference.Line` (``a = w = 0``).  m, m, rad.
    ``off``: ``P_REF`` (the controller's) or ``P_REFR`` (the recorded one).
    """
    for i in range(3):
        r, vd, ad, _ = reference_axis(t, par[off + i], par[off + 3 + i], par[off + 6 + i],
                                      par[off + 9 + i], par[off + 12 + i])
        out[i] = r
        out[3 + i] = vd
        out[6 + i] = ad


# -- plant and environment -----------------------------------------------------------


@njit(cache=True)
def plant_acceleration(
    u: float, v: float, r: float, t0: float, t1: float, t2: float,
    cx: float, cy: float, c: float, s: float, par: np.ndarray,
) -> tuple[float, float, float]:
    """Body acceleration ``nu'`` of the true ship (m/s^2, m/s^2, rad/s^2).

    ``nu' = M^-1 (tau - C(nu) nu - D(nu_r) nu_r)``, ``nu_r = nu - nu_c``,
    ``nu_c = [J(psi)^T [V_cx, V_cy, 0]]`` (Fossen 2011, ch. 8), with
    ``C(nu)`` of eq (1) (physical sign) and the nonlinear damping
    ``D(nu_r) = D + sum_j |nu_r,j| D_abs[j] + nu_r,j^2 D_sq[j]``.

    Parameters
    ----------
    u, v, r : float
        Body velocity, m/s, m/s, rad/s.
    t0, t1, t2 : float
        Total body force (control + environment), N, N, N m.
    cx, cy : float
        Earth-frame current, m/s.
    c, s : float
        ``cos psi`` and ``sin psi``.
    par : ndarray
        Packed parameters (``P_M``, ``P_MINV``, ``P_D``, ``P_DABS``, ``P_DSQ``).
    """
    cu, cv = earth_to_body(c, s, cx, cy)
    ur = u - cu
    vr = v - cv
    rr = r
    au = abs(ur)
    av = abs(vr)
    ar = abs(rr)
    uu = ur * ur
    vv = vr * vr
    rq = rr * rr
    dm0 = 0.0
    dm1 = 0.0
    dm2 = 0.0
    for i in range(3):
        d0 = (par[P_D + 3 * i] + au * par[P_DABS + 3 * i] + av * par[P_DABS + 9 + 3 * i]
              + ar * par[P_DABS + 18 + 3 * i] + uu * par[P_DSQ + 3 * i]
              + vv * par[P_DSQ + 9 + 3 * i] + rq * par[P_DSQ + 18 + 3 * i])
        d1 = (par[P_D + 3 * i + 1] + au * par[P_DABS + 3 * i + 1]
              + av * par[P_DABS + 9 + 3 * i + 1] + ar * par[P_DABS + 18 + 3 * i + 1]
              + uu * par[P_DSQ + 3 * i + 1] + vv * par[P_DSQ + 9 + 3 * i + 1]
              + rq * par[P_DSQ + 18 + 3 * i + 1])
        d2 = (par[P_D + 3 * i + 2] + au * par[P_DABS + 3 * i + 2]
              + av * par[P_DABS + 9 + 3 * i + 2] + ar * par[P_DABS + 18 + 3 * i + 2]
              + uu * par[P_DSQ + 3 * i + 2] + vv * par[P_DSQ + 9 + 3 * i + 2]
              + rq * par[P_DSQ + 18 + 3 * i + 2])
        df = d0 * ur + d1 * vr + d2 * rr
        if i == 0:
            dm0 = df
        elif i == 1:
            dm1 = df
        else:
            dm2 = df
    # eq (1) with the Coriolis term C(nu) nu of the true velocity
    return plant_acceleration_body(t0, t1, t2, u, v, r, dm0, dm1, dm2, par, P_M, P_MINV)


@njit(cache=True)
def current_velocity(t: float, par: np.ndarray, cur: np.ndarray) -> tuple[float, float]:
    """Earth-frame current ``[V_x, V_y]`` at ``t`` (m/s), as ``CurrentRealisation.velocity``.

    Speed and direction are interpolated linearly on the grid ``cur[0]``
    (``np.interp``: constant beyond the ends); ``n = 0`` means no current.
    """
    n = int(par[P_NCUR])
    if n == 0:
        return 0.0, 0.0
    if n == 1:
        d = cur[2, 0]
        return cur[1, 0] * math.cos(d), cur[1, 0] * math.sin(d)
    x = cur[0]
    if t <= x[0]:
        sp = cur[1, 0]
        d = cur[2, 0]
    elif t >= x[n - 1]:
        sp = cur[1, n - 1]
        d = cur[2, n - 1]
    else:
        lo = 0
        hi = n - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if x[mid] <= t:
                lo = mid
            else:
                hi = mid
        dx = x[lo + 1] - x[lo]
        sp = (cur[1, lo + 1] - cur[1, lo]) / dx * (t - x[lo]) + cur[1, lo]
        d = (cur[2, lo + 1] - cur[2, lo]) / dx * (t - x[lo]) + cur[2, lo]
    return sp * math.cos(d), sp * math.sin(d)


@njit(cache=True)
def wind_speed(t: float, par: np.ndarray, wind: np.ndarray, scratch: np.ndarray) -> float:
    """Gust speed ``U(t) = U0 + sum_i a_i cos(2 pi f_i t + p_i)``, m/s (NPD gusts).

    ``scratch`` (n,) holds the terms (a vectorised loop), summed in four parts.
    """
    n = int(par[P_WIND + 11])
    for i in range(n):
        scratch[i] = wind[1, i] * sincos(wind[0, i] * t + wind[2, i])[1]
    a0 = a1 = a2 = a3 = 0.0
    m = n - n % 4
    for i in range(0, m, 4):
        a0 += scratch[i]
        a1 += scratch[i + 1]
        a2 += scratch[i + 2]
        a3 += scratch[i + 3]
    for i in range(m, n):
        a0 += scratch[i]
    return par[P_WIND + 1] + ((a0 + a1) + (a2 + a3))


@njit(cache=True)
def wind_force(
    speed: float, u: float, v: float, c: float, s: float, par: np.ndarray
) -> tuple[float, float, float]:
    """Ship-at-rest wind load (Fossen 2021, sec. 10.1), body frame, N, N, N m.

    ``X = -c_x cos(g) q A_F``, ``Y = -c_y sin(g) q A_L``,
    ``N = -c_n sin(2g) q A_L L_oa`` with ``q = rho_a V_rw^2 / 2`` and ``g`` the
    angle the apparent wind ``a = J^T W - nu`` comes from; evaluated as
    ``q cos g = -rho_a |a| a_u / 2`` etc.  ``speed`` is ``U(t)``, ``c, s`` are
    ``cos psi, sin psi``.
    """
    wx = speed * par[P_WIND + 2]
    wy = speed * par[P_WIND + 3]
    bx, by = earth_to_body(c, s, wx, wy)
    au = bx - u
    av = by - v
    rho = par[P_WIND + 10]
    mag = math.sqrt(au * au + av * av)
    h = 0.5 * rho * mag
    return (
        par[P_WIND + 4] * h * au * par[P_WIND + 7],
        par[P_WIND + 5] * h * av * par[P_WIND + 8],
        -par[P_WIND + 6] * rho * au * av * par[P_WIND + 8] * par[P_WIND + 9],
    )


@njit(cache=True)
def wave_force(
    t: float, x: float, y: float, c: float, s: float, par: np.ndarray, wave: np.ndarray,
    scratch: np.ndarray,
) -> tuple[float, float, float]:
    """First-order Froude-Krylov wave force on the hull box, body frame (N, N, N m).

    Per component ``j`` (``chi = b - psi``, ``q_x = k cos chi``,
    ``q_y = k sin chi``, phase ``phi = w t + p - k (x cos b + y sin b)``,
    ``A = a 2 rho g (1 - e^{-k T}) / k``):

    ``X_j = -A sin(phi) I_B(q_y) sin(q_x L/2)``,
    ``Y_j = -A sin(phi) I_L(q_x) sin(q_y B/2)``,
    ``N_j = A cos(phi) [G_L(q_x) sin(q_y B/2) - G_B(q_y) sin(q_x L/2)]``,

    ``I_L(q) = 2 sin(q L/2) / q`` (``L`` at ``q = 0``) and
    ``G_L(q) = 2 sin(q L/2)/q^2 - L cos(q L/2)/q`` (series
    ``q L^3/12 - q^3 L^5/480`` for ``|q L/2| < 1e-3``): three sine/cosine
    pairs per component.  ``scratch`` (9, n) holds the per-component terms.
    """
    n = int(par[P_WAVE + 1])
    cb = par[P_WAVE + 2]
    sb = par[P_WAVE + 3]
    L = par[P_WAVE + 4]
    B = par[P_WAVE + 5]
    cchi = cb * c + sb * s
    schi = sb * c - cb * s
    dist = x * cb + y * sb
    hl = 0.5 * L
    hb = 0.5 * B
    # 1) the three sine/cosine pairs per component (branch-free: vectorised)
    for j in range(n):
        k = wave[1, j]
        sp, cp = sincos(wave[0, j] * t + wave[3, j] - k * dist)
        sx, cx = sincos(k * cchi * hl)
        sy, cy = sincos(k * schi * hb)
        scratch[0, j] = sp
        scratch[1, j] = cp
        scratch[2, j] = sx
        scratch[3, j] = cx
        scratch[4, j] = sy
        scratch[5, j] = cy
    # 2) per-component force terms (selects only: vectorised)
    L3 = L * L * L / 12.0
    L5 = L * L * L * L * L / 480.0
    B3 = B * B * B / 12.0
    B5 = B * B * B * B * B / 480.0
    for j in range(n):
        k = wave[1, j]
        qx = k * cchi
        qy = k * schi
        sp = scratch[0, j]
        cp = scratch[1, j]
        sx = scratch[2, j]
        cx = scratch[3, j]
        sy = scratch[4, j]
        cy = scratch[5, j]
        qxs = qx if qx != 0.0 else 1.0
        qys = qy if qy != 0.0 else 1.0
        IL = 2.0 * sx / qxs if qx != 0.0 else L
        IB = 2.0 * sy / qys if qy != 0.0 else B
        sxl = abs(qx * hl) < 1e-3
        syl = abs(qy * hb) < 1e-3
        qxs = 1.0 if sxl else qx
        qys = 1.0 if syl else qy
        GL = (qx * L3 - qx * qx * qx * L5) if sxl else (2.0 * sx / (qxs * qxs) - L * cx / qxs)
        GB = (qy * B3 - qy * qy * qy * B5) if syl else (2.0 * sy / (qys * qys) - B * cy / qys)
        A = wave[2, j]
        scratch[6, j] = -A * sp * IB * sx
        scratch[7, j] = -A * sp * IL * sy
        scratch[8, j] = A * cp * (GL * sy - GB * sx)
    # 3) sums, four partial sums per axis
    X0 = X1 = X2 = X3 = 0.0
    Y0 = Y1 = Y2 = Y3 = 0.0
    N0 = N1 = N2 = N3 = 0.0
    m = n - n % 4
    for j in range(0, m, 4):
        X0 += scratch[6, j]
        X1 += scratch[6, j + 1]
        X2 += scratch[6, j + 2]
        X3 += scratch[6, j + 3]
        Y0 += scratch[7, j]
        Y1 += scratch[7, j + 1]
        Y2 += scratch[7, j + 2]
        Y3 += scratch[7, j + 3]
        N0 += scratch[8, j]
        N1 += scratch[8, j + 1]
        N2 += scratch[8, j + 2]
        N3 += scratch[8, j + 3]
    for j in range(m, n):
        X0 += scratch[6, j]
        Y0 += scratch[7, j]
        N0 += scratch[8, j]
    return (X0 + X1) + (X2 + X3), (Y0 + Y1) + (Y2 + Y3), (N0 + N1) + (N2 + N3)


@njit(cache=True)
def drift_force(c: float, s: float, par: np.ndarray) -> tuple[float, float]:
    """Mean wave drift ``[F cos chi, F sin chi]`` (N), body frame, ``chi = b - psi``.

    ``F = c_d rho g / 2 (L |sin chi| + B |cos chi|) sum_j a_j^2 (1 - e^{-2 k_j T})``
    (wall reflection, Faltinsen 1990 ch. 5); the constant factor and the sum
    are packed (``P_WAVE + 7``, ``P_WAVE + 8``).
    """
    cb = par[P_WAVE + 2]
    sb = par[P_WAVE + 3]
    cchi = cb * c + sb * s
    schi = sb * c - cb * s
    width = par[P_WAVE + 4] * abs(schi) + par[P_WAVE + 5] * abs(cchi)
    F = par[P_WAVE + 7] * width * par[P_WAVE + 8]
    return F * cchi, F * schi


@njit(cache=True)
def environment_force(
    t: float, x: float, y: float, u: float, v: float, c: float, s: float,
    par: np.ndarray, wave: np.ndarray, wind: np.ndarray, scratch: np.ndarray,
) -> tuple[float, float, float]:
    """Wind + first-order waves + mean drift, body frame (N, N, N m); the held
    random force and the current (damping) are added by the caller."""
    X = 0.0
    Y = 0.0
    N = 0.0
    if par[P_WIND] != 0.0:
        U = wind_speed(t, par, wind, scratch[9])
        X, Y, N = wind_force(U, u, v, c, s, par)
    if par[P_WAVE] != 0.0:
        wx, wy, wn = wave_force(t, x, y, c, s, par, wave, scratch)
        X += wx
        Y += wy
        N += wn
    if par[P_WAVE + 6] != 0.0:
        dx, dy = drift_force(c, s, par)
        X += dx
        Y += dy
    return X, Y, N


@njit(cache=True)
def random_force_index(t: float, rfb: np.ndarray, nb: int, nv: int) -> int:
    """Index of the held random force acting at ``t`` (``searchsorted(..., 'right') - 1``,
    clipped to ``[0, nv - 1]``); -1 when there is none."""
    if nv == 0:
        return -1
    i = 0
    while i < nb and rfb[i] <= t:
        i += 1
    i -= 1
    return min(max(i, 0), nv - 1)


# -- actuators -----------------------------------------------------------------------


@njit(cache=True)
def actuator_segment(
    applied: np.ndarray, command: np.ndarray, dt: float, par: np.ndarray, seg: np.ndarray
) -> None:
    """Closed-form hold period of the thrusters (``Actuators.segment``).

    Writes ``seg[0]`` start (applied force clipped to the limits),
    ``seg[1]`` target ``clip(command)``, ``seg[2]`` ramp end
    ``max(|gap| - R T, 0) / R`` (s; 0 for ``R = inf``), ``seg[3]`` signed
    ramp slope (N/s), ``seg[4]`` saturated (1.0 where ``|command| > limit``).
    """
    for i in range(3):
        lim = par[P_ACT + 1 + i]
        R = par[P_ACT + 4 + i]
        T = par[P_ACT + 7 + i]
        a = min(max(applied[i], -lim), lim)
        tgt = min(max(command[i], -lim), lim)
        if math.isnan(command[i]):
            tgt = command[i]
        gap = tgt - a
        if math.isinf(R):
            ramp = 0.0
        else:
            ramp = max(abs(gap) - R * T, 0.0) / R
            if math.isnan(ramp):
                ramp = 0.0
        if ramp > 0:
            sg = 1.0 if gap > 0 else (-1.0 if gap < 0 else 0.0)
            slope = sg * (0.0 if math.isinf(R) else R)
        else:
            slope = 0.0
        seg[0, i] = a
        seg[1, i] = tgt
        seg[2, i] = ramp
        seg[3, i] = slope
        seg[4, i] = 1.0 if abs(command[i]) > lim else 0.0


@njit(cache=True)
def actuator_value(sv: float, seg: np.ndarray, par: np.ndarray) -> tuple[float, float, float]:
    """Applied force ``sv`` seconds into the hold period (``ActuatorSegment.__call__``).

    A ramp at the rate limit until the ramp end, then the exponential
    approach ``target - (target - tau_ramp_end) exp(-(s - s_ramp)/T)``
    (a step for ``T = 0``), clipped to the limits.  N, N, N m.
    """
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    for i in range(3):
        start = seg[0, i]
        tgt = seg[1, i]
        re = seg[2, i]
        sl = seg[3, i]
        T = par[P_ACT + 7 + i]
        lim = par[P_ACT + 1 + i]
        if sv < re:
            val = start + sl * sv
        else:
            after = max(sv - re, 0.0)
            decay = math.exp(-after / T) if T > 0 else 0.0
            val = tgt - (tgt - (start + sl * re)) * decay
        val = min(max(val, -lim), lim)
        if i == 0:
            v0 = val
        elif i == 1:
            v1 = val
        else:
            v2 = val
    return v0, v1, v2


# -- controller ----------------------------------------------------------------------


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
    (``P_DROP = 0``) or held (1); compass headings are unwrapped against the
    guess; ``theta`` comes from :func:`filter_step` (filter 25) and is
    clipped to ``pi/2 - margin`` (``P_SING = 0``) or stops the controller (1);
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
        if par[P_DROP] == 0.0:
            reference(cs[C_T], par, ref)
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
    reference(t, par, ref)
    e_lift = np.empty(3)
    for i in range(3):
        e_lift[i] = eta[i] - ref[i]
    k2 = par[P_K2]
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
    limit = math.pi / 2 - par[P_MARGIN]
    clipped = False
    for i in range(3):
        if abs(theta[i]) > limit:
            clipped = True
    status = CS_OK
    if clipped:
        if par[P_SING] != 0.0:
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
    sampled_command(par[P_MC:P_MC + 9], par[P_DC:P_DC + 9], eta[2], ew, theta, k2,
                    ref[3:6], ref[6:9], par[P_H], par[P_GAIN] != 0.0, command)
    if not (math.isfinite(command[0]) and math.isfinite(command[1])
            and math.isfinite(command[2])):
        command[0] = 0.0
        command[1] = 0.0
        command[2] = 0.0
        cs[C_STATUS] = CS_NON_FINITE


# -- sensors -------------------------------------------------------------------------


@njit(cache=True)
def sensor_latest(available: np.ndarray, valid: np.ndarray, n: int, t: float, after: int) -> int:
    """Newest valid sample with ``available <= t + 1e-9`` and index > ``after``; -1 if none."""
    lo = 0
    hi = n
    tt = t + 1e-9
    while lo < hi:
        mid = (lo + hi) // 2
        if available[mid] <= tt:
            lo = mid + 1
        else:
            hi = mid
    for k in range(lo - 1, after, -1):
        if valid[k] != 0.0:
            return k
    return -1


@njit(cache=True)
def sensor_value(sens: np.ndarray, k: int, dim: int, wraps: bool, truth: np.ndarray,
                 out: np.ndarray) -> None:
    """``y_k = truth + b_k + w_k`` (wrapped to ``[-pi, pi)`` for a compass) (``Sensor.read``)."""
    for i in range(dim):
        val = truth[i] + sens[4 + i, k] + sens[2 + i, k]
        out[i] = wrap_angle(val) if wraps else val


# -- right-hand side and integrator ---------------------------------------------------


@njit(cache=True)
def rhs(
    t: float, y: np.ndarray, dy: np.ndarray, t_seg: float, seg: np.ndarray, held: np.ndarray,
    rf: np.ndarray, par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """Plant derivative ``[J(psi) nu, nu']`` into ``dy``: eq (1) with environment.

    The applied force is :func:`actuator_value` at ``t - t_seg`` (or ``held``
    without actuators); ``rf`` is the held random force of the piece.
    """
    c = math.cos(y[2])
    s = math.sin(y[2])
    u = y[3]
    v = y[4]
    r = y[5]
    if par[P_ACT] != 0.0:
        a0, a1, a2 = actuator_value(t - t_seg, seg, par)
    else:
        a0 = held[0]
        a1 = held[1]
        a2 = held[2]
    e0, e1, e2 = environment_force(t, y[0], y[1], u, v, c, s, par, wave, wind, scratch)
    e0 += rf[0]
    e1 += rf[1]
    e2 += rf[2]
    cx, cy = current_velocity(t, par, cur)
    n0, n1, n2 = plant_acceleration(u, v, r, a0 + e0, a1 + e1, a2 + e2, cx, cy, c, s, par)
    dy[0], dy[1] = body_to_earth(c, s, u, v)
    dy[2] = r
    dy[3] = n0
    dy[4] = n1
    dy[5] = n2


@njit(cache=True)
def initial_step(
    t0: float, y0: np.ndarray, f0: np.ndarray, length: float, order: float, rtol: float,
    atol: float, t_seg: float, seg: np.ndarray, held: np.ndarray, rf: np.ndarray,
    par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray, scratch: np.ndarray,
) -> float:
    """First step size (Hairer, Norsett, Wanner I, sec. II.4; ``select_initial_step``).

    Uses one extra right-hand-side evaluation.  ``length`` is the piece length, s.
    """
    if length == 0.0:
        return 0.0
    n = y0.size
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol + abs(y0[i]) * rtol
        d0 += (y0[i] / sc) ** 2
        d1 += (f0[i] / sc) ** 2
    d0 = math.sqrt(d0 / n)
    d1 = math.sqrt(d1 / n)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, length)
    y1 = y0 + h0 * f0
    f1 = np.empty(n)
    rhs(t0 + h0, y1, f1, t_seg, seg, held, rf, par, wave, wind, cur, scratch)
    d2 = 0.0
    for i in range(n):
        sc = atol + abs(y0[i]) * rtol
        d2 += ((f1[i] - f0[i]) / sc) ** 2
    d2 = math.sqrt(d2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1.0))
    return min(100 * h0, h1, length)


@njit(cache=True)
def rk_step_adaptive(
    t: float, y: np.ndarray, f: np.ndarray, h_abs: float, t_bound: float,
    tab_A: np.ndarray, tab_B: np.ndarray, tab_C: np.ndarray, tab_E5: np.ndarray,
    tab_E3: np.ndarray, dop: bool, order: float, rtol: float, atol: float, K: np.ndarray,
    y_new: np.ndarray, ytmp: np.ndarray, work: np.ndarray,
    t_seg: float, seg: np.ndarray, held: np.ndarray, rf: np.ndarray,
    par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """One accepted step of the embedded pair, with scipy's step-size control.

    From ``(t, y)`` with ``f = y'(t)``, tries ``h = min(h_abs, t_bound - t)``
    and shrinks it until the error norm is below 1.  Writes ``y_new`` and
    ``K[-1] = y'(t_new)`` (first-same-as-last) and in ``work``: ``[0]`` the
    step taken, ``[1]`` the proposed next ``h_abs``, ``[2]`` 1.0 on failure
    (step below 10 ulp of ``t``), ``[3]`` rejections, ``[4]`` evaluations,
    ``[5]`` the new time (exactly ``t_bound`` for a step clipped to it).
    """
    S = tab_B.size
    n = y.size
    exponent = -1.0 / (order + 1.0)
    step_rejected = False
    nrej = 0
    nfev = 0
    work[2] = 0.0
    min_step = 10.0 * abs(np.nextafter(t, math.inf) - t)
    if h_abs < min_step:
        h_abs = min_step
    while True:
        if h_abs < min_step:
            work[2] = 1.0
            work[3] = nrej
            work[4] = nfev
            return
        t_new = t + h_abs
        if t_new > t_bound:
            t_new = t_bound
        h = t_new - t
        h_abs = abs(h)
        for i in range(n):
            K[0, i] = f[i]
        for s in range(1, S):
            for i in range(n):
                acc = 0.0
                for j in range(s):
                    acc += K[j, i] * tab_A[s, j]
                ytmp[i] = y[i] + acc * h
            rhs(t + tab_C[s] * h, ytmp, K[s], t_seg, seg, held, rf, par, wave, wind, cur,
                scratch)
        for i in range(n):
            acc = 0.0
            for j in range(S):
                acc += K[j, i] * tab_B[j]
            y_new[i] = y[i] + h * acc
        rhs(t + h, y_new, K[S], t_seg, seg, held, rf, par, wave, wind, cur, scratch)
        nfev += S
        e5 = 0.0
        e3 = 0.0
        for i in range(n):
            sc = atol + max(abs(y[i]), abs(y_new[i])) * rtol
            a5 = 0.0
            a3 = 0.0
            for j in range(S + 1):
                a5 += K[j, i] * tab_E5[j]
                a3 += K[j, i] * tab_E3[j]
            e5 += (a5 / sc) ** 2
            e3 += (a3 / sc) ** 2
        if dop:
            if e5 == 0.0 and e3 == 0.0:
                err = 0.0
            else:
                err = h_abs * e5 / math.sqrt((e5 + 0.01 * e3) * n)
        else:
            err = h_abs * math.sqrt(e5 / n)
        if err < 1.0:
            if err == 0.0:
                factor = 10.0
            else:
                factor = min(10.0, 0.9 * err ** exponent)
            if step_rejected:
                factor = min(1.0, factor)
            work[0] = h
            work[5] = t_new
            work[1] = h_abs * factor
            work[3] = nrej
            work[4] = nfev
            return
        fac = 0.9 * err ** exponent
        h_abs *= fac if fac > 0.2 else 0.2  # NaN error: the smallest factor
        step_rejected = True
        nrej += 1


@njit(cache=True)
def _insert_sorted(buf: np.ndarray, m: int, x: float) -> int:
    """Insert ``x`` into the sorted ``buf[:m]`` unless present; returns the new length."""
    i = m
    while i > 0 and buf[i - 1] > x:
        i -= 1
    if i > 0 and buf[i - 1] == x:
        return m
    for j in range(m, i, -1):
        buf[j] = buf[j - 1]
    buf[i] = x
    return m + 1


@njit(cache=True)
def _record_samples(
    par: np.ndarray, sens: np.ndarray, rec: np.ndarray, nxt: np.ndarray, tnow: float,
    y: np.ndarray, tol: float,
) -> None:
    """Record ``x, y, psi, r`` of the true state ``y`` (at ``tnow``, s) for every sensor
    sample not yet recorded whose instant is ``<= tnow + tol``."""
    for si in range(3):
        if par[P_SENS + 4 * si] == 0.0:
            continue
        ns = int(par[P_SENS + 4 * si + 1])
        k = nxt[si]
        while k < ns and sens[si, 0, k] <= tnow + tol:
            rec[si, k, 0] = y[0]
            rec[si, k, 1] = y[1]
            rec[si, k, 2] = y[2]
            rec[si, k, 3] = y[5]
            k += 1
        nxt[si] = k


# -- drivers -------------------------------------------------------------------------


@njit(cache=True)
def run_one(
    r: int, par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray,
    rfb: np.ndarray, rfv: np.ndarray, sens: np.ndarray, tab_A: np.ndarray,
    tab_B: np.ndarray, tab_C: np.ndarray, tab_E5: np.ndarray, tab_E3: np.ndarray,
    out: np.ndarray, info: np.ndarray, finfo: np.ndarray,
) -> None:
    """Run the sampled-data loop of row ``r`` (the loop of ``simulate_sampled``).

    Per tick ``t_n = n h``: read the newest available sensor samples, step
    the controller, record the row, build the actuator segment, then
    integrate the plant to ``t_n+1`` piece by piece between the cut points
    (ramp ends, random-force switches, sensor sample instants).  Ends with
    the same statuses as the readable loop: filter singular (stop policy),
    diverged (non-finite controller value, speed bound as a terminal event,
    position error bound), solver failed (step below 10 ulp, non-finite
    state).  Writes ``out[r]`` rows, ``info[r]`` and ``finfo[r]``.
    """
    p = par[r]
    wv = wave[r]
    wd = wind[r]
    cu = cur[r]
    fb = rfb[r]
    fv = rfv[r]
    sn = sens[r]
    o = out[r]
    n_state = 6
    S = tab_B.size
    dop = p[P_DOP] != 0.0
    order = p[P_ORDER]
    rtol = p[P_RTOL]
    atol = p[P_ATOL]
    h = p[P_H]
    n_ticks = int(p[P_NTICKS])
    nb = int(p[P_NRFB])
    nv = int(p[P_NRF])
    has_act = p[P_ACT] != 0.0
    speed_bound = p[P_SPEEDB]
    scratch = np.empty((10, max(int(p[P_WAVE + 1]), int(p[P_WIND + 11]), 1)))
    K = np.empty((S + 1, n_state))
    y = p[P_Y0:P_Y0 + 6].copy()
    y_new = np.empty(n_state)
    ytmp = np.empty(n_state)
    f = np.empty(n_state)
    work = np.zeros(6)
    cs = np.zeros(N_CSTATE)
    cs[C_STATUS] = CS_WAITING
    for i in range(C_T, C_THETA):
        cs[i] = math.nan
    command = np.zeros(3)
    applied = np.zeros(3)
    seg = np.zeros((5, 3))
    rf = np.zeros(3)
    ref = np.empty(9)
    ns_max = 1
    for si in range(3):
        ns_max = max(ns_max, int(p[P_SENS + 4 * si + 1]))
    rec = np.zeros((3, ns_max, 4))
    nxt = np.zeros(3, dtype=np.int64)
    last = np.full(3, -1, dtype=np.int64)
    truth = np.empty(2)
    val = np.empty(2)
    cuts = np.empty(int(p[P_CUTCAP]))
    time_sat = np.zeros(3)
    time_rate = np.zeros(3)
    nfev = 0
    nsteps = 0
    nrej = 0
    h_abs = -1.0  # no step size yet
    h_tick = -1.0  # proposal after the first step of the previous tick
    status = STATUS_OK
    end = END_T_FINAL
    ft0 = 0.0
    ft1 = 0.0
    ft2 = 0.0
    _record_samples(p, sn, rec, nxt, 0.0, y, 1e-9)
    n_rec = 0
    for n in range(n_ticks):
        t = n * h
        # -- sensors
        pos_ok = False
        hdg_ok = False
        px = math.nan
        py = math.nan
        hdg = math.nan
        gyro = math.nan
        for si in range(3):
            present = p[P_SENS + 4 * si] != 0.0
            if not present:
                if si == 0:
                    pos_ok = True
                    px = y[0]
                    py = y[1]
                elif si == 1:
                    hdg_ok = True
                    hdg = wrap_angle(y[2])
                continue
            ns = int(p[P_SENS + 4 * si + 1])
            k = sensor_latest(sn[si, 1], sn[si, 6], ns, t, last[si])
            if k < 0:
                continue
            last[si] = k
            dim = int(p[P_SENS + 4 * si + 2])
            if si == 0:
                truth[0] = rec[si, k, 0]
                truth[1] = rec[si, k, 1]
            elif si == 1:
                truth[0] = rec[si, k, 2]
            else:
                truth[0] = rec[si, k, 3]
            sensor_value(sn[si], k, dim, p[P_SENS + 4 * si + 3] != 0.0, truth, val)
            if si == 0:
                pos_ok = math.isfinite(val[0]) and math.isfinite(val[1])
                px = val[0]
                py = val[1]
            elif si == 1:
                hdg_ok = math.isfinite(val[0])
                hdg = val[0]
            else:
                gyro = val[0]
        # -- controller
        controller_step(cs, pos_ok, px, py, hdg_ok, hdg, t, p, command)
        reference(t, p, ref, P_REFR)
        c = math.cos(y[2])
        s = math.sin(y[2])
        row = o[n]
        row[O_T] = t
        for i in range(3):
            row[O_ETA + i] = y[i]
            row[O_NU + i] = y[3 + i]
            row[O_ETAD + i] = ref[i]
            row[O_E + i] = y[i] - ref[i]
            row[O_USED + i] = cs[C_ETA + i]
            row[O_THETA + i] = cs[C_THETA + i]
            row[O_CMD + i] = command[i]
        row[O_E + 2] = wrap_angle(row[O_E + 2])
        row[O_POS] = px
        row[O_POS + 1] = py
        row[O_HDG] = hdg
        row[O_GYRO] = gyro
        if has_act:
            actuator_segment(applied, command, h, p, seg)
            a0, a1, a2 = actuator_value(0.0, seg, p)
            row[O_APPLIED] = a0
            row[O_APPLIED + 1] = a1
            row[O_APPLIED + 2] = a2
            for i in range(3):
                row[O_SAT + i] = seg[4, i]
        else:
            for i in range(3):
                row[O_APPLIED + i] = command[i]
                row[O_SAT + i] = 0.0
        ri = random_force_index(t, fb, nb, nv)
        for i in range(3):
            rf[i] = 0.0 if ri < 0 else fv[ri, i]
        e0, e1, e2 = environment_force(t, y[0], y[1], y[3], y[4], c, s, p, wv, wd, scratch)
        row[O_ENV] = e0 + rf[0]
        row[O_ENV + 1] = e1 + rf[1]
        row[O_ENV + 2] = e2 + rf[2]
        cx, cy = current_velocity(t, p, cu)
        row[O_CUR] = cx
        row[O_CUR + 1] = cy
        n_rec = n + 1
        st = int(cs[C_STATUS])
        if st == CS_FILTER_SINGULAR:
            status = STATUS_FILTER_SINGULAR
            end = END_SINGULAR
            ft0 = t
            break
        if st == CS_NON_FINITE:
            status = STATUS_DIVERGED
            end = END_CONTROLLER_NONFINITE
            ft0 = t
            break
        if n == n_ticks - 1:
            break
        t1 = (n + 1) * h
        # -- cut points
        m = 0
        if has_act:
            for i in range(3):
                time_sat[i] += h * seg[4, i]
                time_rate[i] += min(seg[2, i], h)
                if seg[2, i] > 0 and seg[2, i] < h:
                    m = _insert_sorted(cuts, m, seg[2, i] + t)
        for i in range(nb):
            if fb[i] > t and fb[i] < t1 and i > 0 and i < nb - 1:
                m = _insert_sorted(cuts, m, fb[i])
        for si in range(3):
            if p[P_SENS + 4 * si] == 0.0:
                continue
            ns = int(p[P_SENS + 4 * si + 1])
            for k in range(nxt[si], ns):
                tk = sn[si, 0, k]
                if tk >= t1 - 1e-9:
                    break
                if tk > t + 1e-9:
                    m = _insert_sorted(cuts, m, tk)
        # -- integrate piece by piece
        fail = False
        too_fast = False
        need_f = True
        # the first step of a tick starts where the last tick's first step left off
        # (the new command's transient), not larger
        first_step = True
        if h_tick > 0.0 and h_abs > h_tick:
            h_abs = h_tick
        a = t
        for piece in range(m + 1):
            b = t1 if piece == m else cuts[piece]
            if b - a <= 1e-14:
                if b > a:
                    a = b
                continue
            # a random-force switch at a: new held force, new derivative
            ri_new = random_force_index(a, fb, nb, nv)
            if ri_new != ri:
                ri = ri_new
                for i in range(3):
                    rf[i] = 0.0 if ri < 0 else fv[ri, i]
                need_f = True
            if need_f:
                rhs(a, y, f, t, seg, command, rf, p, wv, wd, cu, scratch)
                nfev += 1
                need_f = False
            if h_abs < 0:
                h_abs = initial_step(a, y, f, b - a, order, rtol, atol, t, seg, command, rf,
                                     p, wv, wd, cu, scratch)
                nfev += 1
            g_prev = speed_bound - math.hypot(y[3], y[4])
            ta = a
            while ta < b:
                h_try = h_abs
                rk_step_adaptive(ta, y, f, h_abs, b, tab_A, tab_B, tab_C, tab_E5, tab_E3, dop,
                                 order, rtol, atol, K, y_new, ytmp, work, t, seg, command,
                                 rf, p, wv, wd, cu, scratch)
                nfev += int(work[4])
                nrej += int(work[3])
                if work[2] != 0.0:
                    fail = True
                    end = END_STEP_TOO_SMALL
                    break
                nsteps += 1
                ta_new = work[5]
                # a step clipped to the piece end keeps the longer proposal
                clipped = work[0] < h_try and work[3] == 0.0
                h_abs = max(work[1], h_try) if clipped else work[1]
                if first_step:
                    h_tick = work[1]
                    first_step = False
                for i in range(n_state):
                    y[i] = y_new[i]
                    f[i] = K[S, i]
                ta = ta_new
                g_new = speed_bound - math.hypot(y[3], y[4])
                if (g_prev <= 0.0 and g_new >= 0.0) or (g_prev >= 0.0 and g_new <= 0.0):
                    too_fast = True
                    break
                g_prev = g_new
            if fail or too_fast:
                break
            finite = True
            for i in range(n_state):
                if not math.isfinite(y[i]):
                    finite = False
            if not finite:
                fail = True
                end = END_STATE_NONFINITE
                break
            _record_samples(p, sn, rec, nxt, b, y, 1e-12 if piece < m else 1e-9)
            a = b
        if fail:
            status = STATUS_SOLVER_FAILED
            ft0 = a
            ft1 = b
            break
        if too_fast:
            status = STATUS_DIVERGED
            end = END_SPEED
            ft0 = t
            ft1 = t1
            break
        _record_samples(p, sn, rec, nxt, t1, y, 1e-9)
        if has_act:
            a0, a1, a2 = actuator_value(h, seg, p)
            applied[0] = a0
            applied[1] = a1
            applied[2] = a2
        reference(t1, p, ref, P_REFR)
        if abs(y[0] - ref[0]) > p[P_DIVB] or abs(y[1] - ref[1]) > p[P_DIVB]:
            status = STATUS_DIVERGED
            end = END_POSITION
            ft0 = t1
            break
    info[r, I_STATUS] = status
    info[r, I_END] = end
    info[r, I_NTICKS] = n_rec
    info[r, I_NCLIPPED] = int(cs[C_NCLIPPED])
    info[r, I_NPOSMISS] = int(cs[C_NPOSMISS])
    info[r, I_NHDGMISS] = int(cs[C_NHDGMISS])
    info[r, I_NFEV] = nfev
    info[r, I_NSTEPS] = nsteps
    info[r, I_NREJECT] = nrej
    for i in range(3):
        finfo[r, F_TSAT + i] = time_sat[i]
        finfo[r, F_TRATE + i] = time_rate[i]
    finfo[r, F_T0] = ft0
    finfo[r, F_T1] = ft1
    finfo[r, F_T2] = ft2


@njit(cache=True, parallel=True)
def run_batch(
    par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray, rfb: np.ndarray,
    rfv: np.ndarray, sens: np.ndarray, tab_A: np.ndarray, tab_B: np.ndarray,
    tab_C: np.ndarray, tab_E5: np.ndarray, tab_E3: np.ndarray, out: np.ndarray,
    info: np.ndarray, finfo: np.ndarray,
) -> None:
    """Run every row of the packed arrays in parallel (``numba.prange``).

    Each run is :func:`run_one` on its own row with its own work arrays, so
    the results are bit-identical to single runs and independent of the
    number of threads; outputs are preallocated by the caller, so a batch
    can be run in chunks of rows.
    """
    for r in prange(par.shape[0]):
        run_one(r, par, wave, wind, cur, rfb, rfv, sens, tab_A, tab_B, tab_C, tab_E5,
                tab_E3, out, info, finfo)
