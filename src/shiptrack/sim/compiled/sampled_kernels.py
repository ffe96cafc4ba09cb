"""Compiled code of the sampled-data loop that no controller or observer depends on.

This module, with the blocks' compiled forms (:mod:`shiptrack.sim.compiled.blocks`,
a plugin's ``compiled()``) and the driver generated for each controller and observer
pair (:mod:`shiptrack.sim.compiled.generated` from the template
:mod:`shiptrack.sim.compiled.sampled_driver`), is the compiled twin of
:func:`shiptrack.sim.sampled_loop.simulate_sampled`.  Nothing here depends on the
controller or the observer, so it is compiled once for every pair.  Every function
is ``numba.njit(cache=True)`` over plain float64 arrays and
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
* :func:`actuator_segment`, :func:`actuator_value`, :func:`actuator_mean` -- the
  closed-form saturation, rate limit and lag of one hold period, and its exact
  mean [``Actuators.segment``, ``ActuatorSegment.__call__``, ``.mean``]; for the
  plant's thrusters (``P_ACT``) and for the controller's copy of them
  (``P_CACT``), whose mean over the tick is the force the observer is fed.
* :func:`sensor_latest` -- newest valid sample available by a tick
  [``SensorRealisation.latest``].
* :func:`read_sensors` -- the newest samples of every sensor at a tick, NaN
  where missing [``SensorSuite.read``].

Tick (the driver's calls, in order)
-----------------------------------
:func:`read_sensors`; the observer's ``update`` (the force the controller
expected over the period that just ended, :func:`expected_force`); the
controller's ``step`` on its input :func:`controller_input`; :func:`begin_hold`
(the row and the thrusters' segment); :func:`cut_points`; :func:`integrate_hold`
(the plant, piece by piece); :func:`end_hold` (the samples at the tick's end, the
position bound).  :func:`loop_buffers` allocates a run's work arrays,
:func:`finish_run` writes its results, :func:`status_of` maps an end code to a
status.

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
``P_*``; after ``N_PAR`` the tables of its tabulated references, ``P_NTAB`` numbers,
so rows are zero-padded to the longest), ``wave`` (4, n: ``w``, ``k``,
``a 2 rho g Z``, phase), ``wind`` (3, n: ``2 pi f``, amplitude, phase), ``cur`` (3, n: times, speed,
direction), ``rfb`` (switch times), ``rfv`` (n, 3: held forces) and ``sens``
(3 sensors x 7 rows x n: times, available, noise0, noise1, bias0, bias1,
valid).  The controller's and the observer's compiled forms get their own
parameters and states (rows of ``cpar``, ``opar``, ``cini``, ``oini``; sizes,
end-code index and recorded signals in ``blk``, ``B_*``).  Results go to ``out``
(ticks x :data:`N_COLS`), ``info`` (int64, ``I_*``), ``finfo`` (float64, ``F_*``)
and the blocks' final states (``cfin``, ``ofin``: their counters).  The driver's
``run_one`` runs one row; ``run_batch`` runs many in parallel (``numba.prange``),
each exactly as ``run_one`` would, so results are bit-identical to single runs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange, types

from shiptrack.sim.compiled.blocks.propulsion import NT as _NT
from shiptrack.sim.compiled.blocks.propulsion import begin_segment as thruster_begin_segment
from shiptrack.sim.compiled.blocks.propulsion import command_force as thruster_command_force
from shiptrack.sim.compiled.blocks.propulsion import energy as thruster_energy
from shiptrack.sim.compiled.blocks.propulsion import force_at as thruster_force
from shiptrack.sim.compiled.blocks.propulsion import kinks as thruster_kinks
from shiptrack.sim.compiled.blocks.propulsion import power_at as thruster_power
from shiptrack.sim.compiled.blocks.propulsion import state_at as thruster_state
from shiptrack.sim.compiled.equations import (
    body_to_earth,
    earth_to_body,
    plant_acceleration_body,
    reference_axis,
    reference_table,
    wrap_angle,
)
from shiptrack.sim.compiled.params import reference_table_numbers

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
END_OBSERVER_NONFINITE = 7  # the observer's estimate is not finite
END_ESTIMATE_NONFINITE = 8  # a full-state law got a non-finite estimate
END_COMMAND_NONFINITE = 9  # a full-state law's command is not finite
END_STEP_BUDGET = 10  # a tick used up its plant-evaluation budget (a stiff plant)
#: A compiled block (controller, observer or allocator) raised an exception in the tick,
#: e.g. a float division by zero: a C callback cannot pass the exception on, so the tick
#: catches it and ends the run with this code (else numba prints it and the run goes on).
END_BLOCK_ERROR = 11

#: The per-tick plant-evaluation budget, ``BASE + PER_SECOND * h``: the values of
#: :mod:`shiptrack.sim.options` (repeated here, because numba's cache would not see a
#: change in another file; tests/test_step_budget.py checks that they are equal).
TICK_EVALUATIONS_BASE = 20_000
TICK_EVALUATIONS_PER_SECOND = 100_000

# -- parameter vector ----------------------------------------------------------------
P_M = 0
P_MINV = 9
P_D = 18
P_DABS = 27
P_DSQ = 54
P_H = 100  # the controller period, s
P_CREF = 105  # the controller's reference, for its input y: c0, c1, amplitude, omega, phase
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
P_REFR = 181  # the recorded reference (tracking error, divergence bound): as P_CREF
#: The controller's own copy of the thrusters (the observer's expected force), laid out
#: as ``P_ACT``: flag, limit (3), rate limit (3), time constant (3).
P_CACT = 196
#: A thruster layout (with an allocator; ``P_ACT`` is then 0): flag, number of thrusters
#: ``r``, the per-axis budget ``tau_min`` (3) and ``tau_max`` (3), N, N, N m (a demand
#: outside it is recorded as saturated); then, from ``P_TPAR``, the thrusters' kernel
#: parameters (:mod:`shiptrack.sim.compiled.blocks.propulsion`, ``NT`` per thruster).
P_THR = 206
P_TPAR = 214
#: The most thrusters a layout may have in the compiled loop.
R_MAX = 12
#: How many numbers follow ``N_PAR`` in a run's parameters: the tables of its tabulated
#: references (:func:`reference`), appended to the row (0: none).
P_NTAB = P_TPAR + _NT * R_MAX
N_PAR = P_NTAB + 1

#: Per-run integers of the blocks (``blk``): the lengths of the controller's and the
#: observer's parameters and states, the index of the controller's end code in its
#: state (-1: none), the number of recorded signals and their indices in the state.
B_NCP = 0
B_NOP = 1
B_NCS = 2
B_NOS = 3
B_CSTATUS = 4
B_NSIG = 5
B_HASOBS = 6
B_SIG = 7
N_SIG = 9
B_NAP = B_SIG + N_SIG  # the allocator's parameters and state (0: none)
B_NAS = B_NAP + 1
N_BLK = B_NAS + 1

#: The tick's inputs and outputs (``io``): the measurement ``[x, y, psi, r]`` (NaN:
#: missing), the true state, the estimate fed to the controller, its command, the
#: force the observer is fed, the controller's copy of the thrusters' force, scratch
#: (their segment, the controller's input ``y``, the reference).
IO_MEAS = 0
IO_Y = 4
IO_EST = 10
IO_CMD = 16
IO_TAUOBS = 19
IO_EXPECTED = 22
IO_ESEG = 25
IO_CY = 40
IO_REF = 55
IO_THR = 64  # the allocator's commands: thrusts (r, N), then angles (r, rad)
N_IO = IO_THR + 2 * R_MAX

#: The C signature of a controller, observer and allocator's tick (the generated
#: ``shiptrack.sim.compiled.sampled_driver.tick``): ``end = tick(t, p, cp, ncp, op, nop,
#: cs, cs_next, ncs, ob, ob_next, nos, io, cstatus, ap, nap, as, as_next, nas)``;
#: pointers to float64 arrays and their lengths.  Every tick has this one type, so the
#: loop is compiled once.
_F = types.CPointer(types.float64)
TICK_SIGNATURE = types.int64(types.float64, _F, _F, types.int64, _F, types.int64, _F, _F,
                             types.int64, _F, _F, types.int64, _F, types.int64,
                             _F, types.int64, _F, _F, types.int64)

#: Output columns of ``out`` (as SAMPLED_COLUMNS, saturation as 0/1).
O_T = 0
O_ETA = 1
O_NU = 4
O_ETAD = 7
O_E = 10
O_POS = 13
O_HDG = 15
O_GYRO = 16
O_SIG = 17  # the controller's signals (B_SIG), N_SIG columns
O_CMD = 26
O_APPLIED = 29
O_ENV = 32
O_CUR = 35
O_SAT = 37
O_EST_ETA = 40  # the estimate fed to a full-state law (eta, nu; NaN without an observer)
O_EST_NU = 43
N_COLS = 46
#: With a thruster layout, ``out`` has more columns from ``O_THR``: the allocated
#: ``B(alpha_c) f_c`` (3), then ``r`` each of the commanded thrust and angle, the
#: thrust, shaft speed, angle and power at the tick (``THR_*`` blocks of ``r``).
O_THR = N_COLS
THR_TCMD = 0
THR_ACMD = 1
THR_THRUST = 2
THR_SPEED = 3
THR_ANGLE = 4
THR_POWER = 5
N_THR_COLS = 6

#: Integer results.
I_STATUS = 0
I_END = 1
I_NTICKS = 2
I_NFEV = 3
I_NSTEPS = 4
I_NREJECT = 5
N_INFO = 6

#: Float results: time saturated (3), time rate limited (3), message times (3).
F_TSAT = 0
F_TRATE = 3
F_T0 = 6
F_T1 = 7
F_T2 = 8
F_ENERGY = 9  # per thruster: energy (J), then the time its command sat at its limit (s)
F_TLIM = F_ENERGY + R_MAX
N_FINFO = F_TLIM + R_MAX

#: The loop's scalars between its pieces (``ws``): the step size, the proposal after
#: the first step of the last tick, evaluations, steps, rejections, message times.
W_HABS = 0
W_HTICK = 1
W_NFEV = 2
W_NSTEPS = 3
W_NREJ = 4
W_FT0 = 5
W_FT1 = 6
W_FT2 = 7
N_WS = 8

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
def reference(t: float, par: np.ndarray, out: np.ndarray, off: int = P_CREF) -> None:
    """``eta_d, eta_d', eta_d''`` at ``t`` (s) into ``out[0:3], out[3:6], out[6:9]``.

    ``eta_d,i = c0_i + c1_i t + a_i sin(w_i t + p_i)`` covers
    :class:`~shiptrack.world.reference.Sinusoid` (``c1 = 0``) and
    :class:`~shiptrack.world.reference.Line` (``a = w = 0``).  m, m, rad.
    A block whose first number is NaN is a
    :class:`~shiptrack.world.mission.Tabulated` reference: the next two are the offset
    of its table in ``par`` and its number of nodes (:func:`reference_table`,
    :func:`reference_pack`).
    ``off``: ``P_CREF`` (the controller's), ``P_REFR`` (the recorded one), or a block's
    own offset in its parameters.
    """
    if math.isnan(par[off]):
        reference_table(t, par, int(par[off + 1]), int(par[off + 2]), out)
        return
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
    applied: np.ndarray, command: np.ndarray, dt: float, par: np.ndarray, seg: np.ndarray,
    act: int = P_ACT,
) -> None:
    """Closed-form hold period of the thrusters (``Actuators.segment``).

    ``act`` is the parameter block: ``P_ACT`` (the plant's thrusters) or
    ``P_CACT`` (the controller's copy of them).

    Writes ``seg[0]`` start (applied force clipped to the limits),
    ``seg[1]`` target ``clip(command)``, ``seg[2]`` ramp end
    ``max(|gap| - R T, 0) / R`` (s; 0 for ``R = inf``), ``seg[3]`` signed
    ramp slope (N/s), ``seg[4]`` saturated (1.0 where ``|command| > limit``).
    """
    for i in range(3):
        lim = par[act + 1 + i]
        R = par[act + 4 + i]
        T = par[act + 7 + i]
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
def actuator_value(sv: float, seg: np.ndarray, par: np.ndarray,
                   act: int = P_ACT) -> tuple[float, float, float]:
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
        T = par[act + 7 + i]
        lim = par[act + 1 + i]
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


@njit(cache=True)
def actuator_mean(dt: float, seg: np.ndarray, par: np.ndarray,
                  act: int = P_ACT) -> tuple[float, float, float]:
    """The force averaged over the hold, exact (``ActuatorSegment.mean``), N, N, N m.

    Per axis, ``r = min(ramp end, dt)``: ``start r + slope r^2 / 2`` for the
    ramp, ``target L - g T (1 - exp(-L/T))`` for the lag over ``L = dt - r``
    (``g = target - tau(r)``), divided by ``dt`` and clipped to the limits.
    """
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    for i in range(3):
        start = seg[0, i]
        tgt = seg[1, i]
        sl = seg[3, i]
        T = par[act + 7 + i]
        lim = par[act + 1 + i]
        r = min(seg[2, i], dt)
        rest = dt - r
        g = tgt - (start + sl * r)
        lag = g * T * -math.expm1(-rest / T) if T > 0 else 0.0
        total = start * r + 0.5 * sl * r * r + tgt * rest - lag
        val = min(max(total / dt, -lim), lim)
        if i == 0:
            v0 = val
        elif i == 1:
            v1 = val
        else:
            v2 = val
    return v0, v1, v2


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
    elif par[P_THR] != 0.0:
        a0, a1, a2 = thruster_force(par[P_TPAR:], int(par[P_THR + 1]), seg[5:9], t - t_seg)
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
    if not h0 > 0.0:  # a derivative that overflows (or NaN): the step will fail, not raise
        h0 = 1e-6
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


# -- blocks' inputs, the per-tick record, the hold between ticks -----------------------


def reference_params(ref: object) -> np.ndarray:
    """The 15 numbers of :func:`reference` for a ``Sinusoid`` or ``Line`` (zeros: None).

    ``c0 (3), c1 (3), amplitude (3), omega (3), phase (3)``.  A ``Tabulated`` reference
    needs room for its table: :func:`reference_pack`.
    """
    from shiptrack.world.reference import Line, Sinusoid

    if ref is None:
        return np.zeros(15)
    if type(ref) is Sinusoid:
        return np.concatenate((ref.offset, np.zeros(3), ref.amplitude, ref.omega, ref.phase))
    if type(ref) is Line:
        return np.concatenate((ref.start, ref.velocity, np.zeros(9)))
    raise TypeError(f"the compiled loop evaluates Sinusoid, Line and Tabulated references, "
                    f"got {type(ref).__name__} (a Tabulated one: reference_pack)")


def reference_pack(ref: object, at: int) -> tuple[np.ndarray, np.ndarray]:
    """The 15 numbers of :func:`reference` and the table to append, for a reference whose
    table (if any) will start at index ``at`` of the same parameter array.

    ``Sinusoid``, ``Line``, None: :func:`reference_params` and no table.  A
    :class:`~shiptrack.world.mission.Tabulated` reference (by exact type): ``[NaN, at, n,
    0...]`` and :func:`reference_table_numbers`.
    """
    from shiptrack.world.mission import Tabulated

    if type(ref) is Tabulated:
        head = np.zeros(15)
        head[0], head[1], head[2] = math.nan, float(at), float(ref.t.size)
        return head, reference_table_numbers(ref)
    return reference_params(ref), np.zeros(0)


@njit(cache=True)
def no_controller(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
                  out_command: np.ndarray, out_state: np.ndarray) -> None:  # pragma: no cover
    """A controller of the compiled-form signature that commands nothing (the template's)."""
    for i in range(3):
        out_command[i] = 0.0


@njit(cache=True)
def no_allocator(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
                 out_command: np.ndarray, out_state: np.ndarray) -> None:  # pragma: no cover
    """The allocator of a run without a thruster layout (never called: ``HAS_ALLOCATOR``
    is False)."""
    return


@njit(cache=True)
def no_observer(state: np.ndarray, y: np.ndarray, command: np.ndarray, t: float,
                params: np.ndarray, out_estimate: np.ndarray,
                out_state: np.ndarray) -> None:  # pragma: no cover
    """The observer of a run without one (never called: ``HAS_OBSERVER`` is False)."""
    for i in range(6):
        out_estimate[i] = math.nan


@njit(cache=True)
def status_of(end: int) -> int:
    """The run status (``STATUS_*``) of an end code (``END_*``)."""
    if end == END_T_FINAL:
        return STATUS_OK
    if end == END_SINGULAR:
        return STATUS_FILTER_SINGULAR
    if (end == END_STEP_TOO_SMALL or end == END_STATE_NONFINITE or end == END_STEP_BUDGET
            or end == END_BLOCK_ERROR):
        return STATUS_SOLVER_FAILED
    return STATUS_DIVERGED


@njit(cache=True, inline="always")
def read_sensors(p: np.ndarray, sn: np.ndarray, rec: np.ndarray, last: np.ndarray,
                 y: np.ndarray, t: float, meas: np.ndarray) -> None:
    """The newest sensor samples available at tick ``t`` into ``meas = [x, y, psi, r]``.

    NaN marks a channel with no new valid sample (a dropout, or not yet
    available); an absent GNSS or compass is ideal (the true position, the
    wrapped true heading); an absent gyro gives NaN.  ``rec`` holds the true state
    recorded at each sample instant, ``last`` the index of each sensor's last
    sample read [``SensorSuite.read``].
    """
    truth = np.empty(2)
    val = np.empty(2)
    for i in range(4):
        meas[i] = math.nan
    for si in range(3):
        if p[P_SENS + 4 * si] == 0.0:
            if si == 0:
                meas[0] = y[0]
                meas[1] = y[1]
            elif si == 1:
                meas[2] = wrap_angle(y[2])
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
            meas[0] = val[0]
            meas[1] = val[1]
        elif si == 1:
            meas[2] = val[0]
        else:
            meas[3] = val[0]


@njit(cache=True)
def controller_input(t: float, p: np.ndarray, state_inputs: bool, est: np.ndarray,
                     meas: np.ndarray, ref: np.ndarray, cy: np.ndarray) -> None:
    """The controller's ``y`` (``shiptrack.blocks``): ``[eta, nu]`` or ``[x, y, psi, r]``,
    then ``eta_d, eta_d', eta_d''`` of the controller's reference (``P_CREF``) at ``t``."""
    reference(t, p, ref, P_CREF)
    n = 6 if state_inputs else 4
    for i in range(n):
        cy[i] = est[i] if state_inputs else meas[i]
    for i in range(9):
        cy[n + i] = ref[i]


@njit(cache=True)
def expected_force(p: np.ndarray, h: float, command: np.ndarray, expected: np.ndarray,
                   eseg: np.ndarray, tau_obs: np.ndarray) -> None:
    """The force the observer is fed over the next period: ``command`` through the
    controller's copy of the thrusters (``P_CACT``, from its state ``expected``),
    averaged over the tick; ``command`` itself without one."""
    if p[P_CACT] != 0.0:
        actuator_segment(expected, command, h, p, eseg, P_CACT)
        tau_obs[0], tau_obs[1], tau_obs[2] = actuator_mean(h, eseg, p, P_CACT)
        expected[0], expected[1], expected[2] = actuator_value(h, eseg, p, P_CACT)
    else:
        for i in range(3):
            tau_obs[i] = command[i]


@njit(cache=True, inline="always")
def begin_hold(
    row: np.ndarray, t: float, y: np.ndarray, meas: np.ndarray, command: np.ndarray,
    p: np.ndarray, wv: np.ndarray, wd: np.ndarray, cu: np.ndarray, fb: np.ndarray,
    fv: np.ndarray, scratch: np.ndarray, applied: np.ndarray, seg: np.ndarray,
    rf: np.ndarray, ref: np.ndarray,
) -> int:
    """Record tick ``t``'s row (all but the blocks' columns) and start the hold.

    Writes the true state, the recorded reference (``P_REFR``) and tracking error
    (heading wrapped), the measurements, the command, the thrusters' segment
    ``seg`` for the hold (with actuators) and the force they apply at ``t``, the
    environment's force and the current; ``rf`` gets the held random force.
    Returns the random force's index.
    """
    reference(t, p, ref, P_REFR)
    c = math.cos(y[2])
    s = math.sin(y[2])
    row[O_T] = t
    for i in range(3):
        row[O_ETA + i] = y[i]
        row[O_NU + i] = y[3 + i]
        row[O_ETAD + i] = ref[i]
        row[O_E + i] = y[i] - ref[i]
        row[O_CMD + i] = command[i]
    row[O_E + 2] = wrap_angle(row[O_E + 2])
    row[O_POS] = meas[0]
    row[O_POS + 1] = meas[1]
    row[O_HDG] = meas[2]
    row[O_GYRO] = meas[3]
    if p[P_ACT] != 0.0:
        actuator_segment(applied, command, p[P_H], p, seg)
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
    ri = random_force_index(t, fb, int(p[P_NRFB]), int(p[P_NRF]))
    for i in range(3):
        rf[i] = 0.0 if ri < 0 else fv[ri, i]
    e0, e1, e2 = environment_force(t, y[0], y[1], y[3], y[4], c, s, p, wv, wd, scratch)
    row[O_ENV] = e0 + rf[0]
    row[O_ENV + 1] = e1 + rf[1]
    row[O_ENV + 2] = e2 + rf[2]
    cx, cy = current_velocity(t, p, cu)
    row[O_CUR] = cx
    row[O_CUR + 1] = cy
    return ri


@njit(cache=True, inline="always")
def cut_points(t: float, t1: float, p: np.ndarray, seg: np.ndarray, fb: np.ndarray,
               sn: np.ndarray, nxt: np.ndarray, cuts: np.ndarray, time_sat: np.ndarray,
               time_rate: np.ndarray) -> int:
    """The sorted cut points inside the hold ``(t, t1)`` into ``cuts``; their number.

    Thruster ramp ends (kinks), random-force switches and sensor sample instants not
    yet recorded; also adds the hold's saturated and rate-limited time.
    """
    h = p[P_H]
    m = 0
    if p[P_ACT] != 0.0:
        for i in range(3):
            time_sat[i] += h * seg[4, i]
            time_rate[i] += min(seg[2, i], h)
            if seg[2, i] > 0 and seg[2, i] < h:
                m = _insert_sorted(cuts, m, seg[2, i] + t)
    nb = int(p[P_NRFB])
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
    return m


@njit(cache=True, inline="always")
def integrate_hold(
    t: float, t1: float, m: int, ri: int, y: np.ndarray, f: np.ndarray, K: np.ndarray,
    y_new: np.ndarray, ytmp: np.ndarray, work: np.ndarray, ws: np.ndarray,
    seg: np.ndarray, command: np.ndarray, rf: np.ndarray, p: np.ndarray, wv: np.ndarray,
    wd: np.ndarray, cu: np.ndarray, fb: np.ndarray, fv: np.ndarray, sn: np.ndarray,
    rec: np.ndarray, nxt: np.ndarray, cuts: np.ndarray, tab_A: np.ndarray,
    tab_B: np.ndarray, tab_C: np.ndarray, tab_E5: np.ndarray, tab_E3: np.ndarray,
    scratch: np.ndarray,
) -> int:
    """Integrate the plant over the hold ``[t, t1]`` piece by piece between the ``m`` cuts.

    Within the tick's evaluation budget; the step size, its proposal after a tick's
    first step and the counters are kept in ``ws`` (``W_*``).  Returns
    ``END_T_FINAL``, or the end code of a solver failure (step below 10 ulp,
    budget used up, non-finite state) or of the speed bound (a terminal event),
    with the times of its message in ``ws[W_FT0:W_FT2 + 1]``.
    """
    n_state = 6
    S = tab_B.size
    dop = p[P_DOP] != 0.0
    order = p[P_ORDER]
    rtol = p[P_RTOL]
    atol = p[P_ATOL]
    nb = int(p[P_NRFB])
    nv = int(p[P_NRF])
    speed_bound = p[P_SPEEDB]
    h_abs = ws[W_HABS]
    nfev_limit = ws[W_NFEV] + TICK_EVALUATIONS_BASE + TICK_EVALUATIONS_PER_SECOND * p[P_H]
    nfev_tick = ws[W_NFEV]
    end = END_T_FINAL
    need_f = True
    # the first step of a tick starts where the last tick's first step left off
    # (the new command's transient), not larger
    first_step = True
    if ws[W_HTICK] > 0.0 and h_abs > ws[W_HTICK]:
        h_abs = ws[W_HTICK]
    a = t
    b = t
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
            ws[W_NFEV] += 1
            need_f = False
        if h_abs < 0:
            h_abs = initial_step(a, y, f, b - a, order, rtol, atol, t, seg, command, rf,
                                 p, wv, wd, cu, scratch)
            ws[W_NFEV] += 1
        g_prev = speed_bound - math.hypot(y[3], y[4])
        ta = a
        while ta < b:
            h_try = h_abs
            rk_step_adaptive(ta, y, f, h_abs, b, tab_A, tab_B, tab_C, tab_E5, tab_E3, dop,
                             order, rtol, atol, K, y_new, ytmp, work, t, seg, command,
                             rf, p, wv, wd, cu, scratch)
            ws[W_NFEV] += int(work[4])
            ws[W_NREJ] += int(work[3])
            if work[2] != 0.0:
                end = END_STEP_TOO_SMALL
                break
            ws[W_NSTEPS] += 1
            if ws[W_NFEV] > nfev_limit:
                end = END_STEP_BUDGET
                ws[W_FT2] = ws[W_NFEV] - nfev_tick
                break
            ta_new = work[5]
            # a step clipped to the piece end keeps the longer proposal
            clipped = work[0] < h_try and work[3] == 0.0
            h_abs = max(work[1], h_try) if clipped else work[1]
            if first_step:
                ws[W_HTICK] = work[1]
                first_step = False
            for i in range(n_state):
                y[i] = y_new[i]
                f[i] = K[S, i]
            ta = ta_new
            g_new = speed_bound - math.hypot(y[3], y[4])
            if (g_prev <= 0.0 and g_new >= 0.0) or (g_prev >= 0.0 and g_new <= 0.0):
                end = END_SPEED
                break
            g_prev = g_new
        if end != END_T_FINAL:
            break
        for i in range(n_state):
            if not math.isfinite(y[i]):
                end = END_STATE_NONFINITE
        if end != END_T_FINAL:
            break
        _record_samples(p, sn, rec, nxt, b, y, 1e-12 if piece < m else 1e-9)
        a = b
    ws[W_HABS] = h_abs
    if end == END_STEP_BUDGET or end == END_SPEED:
        ws[W_FT0] = t
        ws[W_FT1] = t1
    elif end != END_T_FINAL:
        ws[W_FT0] = a
        ws[W_FT1] = b
    return end


@njit(cache=True, inline="always")
def end_hold(t1: float, y: np.ndarray, seg: np.ndarray, applied: np.ndarray, p: np.ndarray,
             sn: np.ndarray, rec: np.ndarray, nxt: np.ndarray, ref: np.ndarray,
             ws: np.ndarray) -> int:
    """After the hold: record the samples at ``t1``, the thrusters' force at its end, and
    check the position error bound (``END_POSITION``, at ``t1``; else ``END_T_FINAL``)."""
    _record_samples(p, sn, rec, nxt, t1, y, 1e-9)
    if p[P_ACT] != 0.0:
        a0, a1, a2 = actuator_value(p[P_H], seg, p)
        applied[0] = a0
        applied[1] = a1
        applied[2] = a2
    reference(t1, p, ref, P_REFR)
    if abs(y[0] - ref[0]) > p[P_DIVB] or abs(y[1] - ref[1]) > p[P_DIVB]:
        ws[W_FT0] = t1
        return END_POSITION
    return END_T_FINAL


@njit(cache=True, inline="always")
def begin_thrusters(row: np.ndarray, p: np.ndarray, command: np.ndarray, io: np.ndarray,
                    tst: np.ndarray, seg: np.ndarray) -> None:
    """With a thruster layout: the hold's thruster segment (``seg[5:9]``, from the state
    ``tst[0]`` speeds, ``tst[1]`` angles and the allocator's commands in ``io``) and the
    tick's row: the force at ``t`` (applied), the demand outside the budget (saturated),
    the allocated force and the per-thruster columns (from ``O_THR``)
    [``simulate_sampled``'s thruster branch, ``_record_thrusters``]."""
    r = int(p[P_THR + 1])
    tp = p[P_TPAR:]
    tc = io[IO_THR:IO_THR + r]
    ac = io[IO_THR + r:IO_THR + 2 * r]
    ts = seg[5:9]
    thruster_begin_segment(tp, r, tst[0], tst[1], tc, ac, ts)
    a0, a1, a2 = thruster_force(tp, r, ts, 0.0)
    row[O_APPLIED] = a0
    row[O_APPLIED + 1] = a1
    row[O_APPLIED + 2] = a2
    for i in range(3):
        sat = command[i] > p[P_THR + 5 + i] or command[i] < p[P_THR + 2 + i]
        row[O_SAT + i] = 1.0 if sat else 0.0
    if row.size < O_THR + 3 + N_THR_COLS * r:
        return
    # the allocated force B(alpha_c) f_c, at the commanded angles
    X, Y, N = thruster_command_force(tp, r, tc, ac)
    row[O_THR] = X
    row[O_THR + 1] = Y
    row[O_THR + 2] = N
    base = O_THR + 3
    thruster_state(tp, r, ts, 0.0, tst[2], tst[3], tst[4])
    thruster_power(tp, r, ts, 0.0, tst[5])
    for i in range(r):
        row[base + THR_TCMD * r + i] = tc[i]
        row[base + THR_ACMD * r + i] = ac[i]
        row[base + THR_THRUST * r + i] = tst[4, i]
        row[base + THR_SPEED * r + i] = tst[2, i]
        row[base + THR_ANGLE * r + i] = tst[3, i]
        row[base + THR_POWER * r + i] = tst[5, i]


@njit(cache=True, inline="always")
def thruster_cuts(t: float, p: np.ndarray, command: np.ndarray, io: np.ndarray,
                  seg: np.ndarray, kb: np.ndarray, cuts: np.ndarray, m: int,
                  time_sat: np.ndarray, tacc: np.ndarray) -> int:
    """With a thruster layout, before the hold ``(t, t + h)``: its kinks added to the ``m``
    sorted ``cuts`` (returns the new number), its energy and the time each command sits
    at its thrust limit added to ``tacc[0]``, ``tacc[1]``, the demand's saturated time to
    ``time_sat`` [``simulate_sampled``: ``seg.kinks``, ``seg.energy()``, ``at_limit``]."""
    h = p[P_H]
    r = int(p[P_THR + 1])
    tp = p[P_TPAR:]
    ts = seg[5:9]
    for i in range(3):
        sat = command[i] > p[P_THR + 5 + i] or command[i] < p[P_THR + 2 + i]
        time_sat[i] += h * (1.0 if sat else 0.0)
    nk = thruster_kinks(tp, r, ts, h, kb)
    for j in range(nk):
        m = _insert_sorted(cuts, m, kb[j] + t)
    thruster_energy(tp, r, ts, h, kb, tacc[0])
    for i in range(r):
        b = _NT * i
        hi = tp[b + 4] * tp[b + 3] ** 2
        lo = -tp[b + 5] * tp[b + 2] ** 2
        tol = 1e-9 * max(hi, -lo)
        f = io[IO_THR + i]
        if f >= hi - tol or (lo < 0 and f <= lo + tol):
            tacc[1, i] += h
    return m


@njit(cache=True, inline="always")
def loop_buffers(p: np.ndarray, n_stages: int) -> tuple:
    """The work arrays of one run: ``(y, f, K, y_new, ytmp, work, ws, scratch, rec, nxt,
    last, cuts)`` (the state from ``P_Y0``; no step size yet: ``ws[W_HABS] = -1``)."""
    y = p[P_Y0:P_Y0 + 6].copy()
    f = np.empty(6)
    K = np.empty((n_stages + 1, 6))
    y_new = np.empty(6)
    ytmp = np.empty(6)
    work = np.zeros(6)
    ws = np.zeros(N_WS)
    ws[W_HABS] = -1.0
    ws[W_HTICK] = -1.0
    scratch = np.empty((10, max(int(p[P_WAVE + 1]), int(p[P_WIND + 11]), 1)))
    ns_max = 1
    for si in range(3):
        ns_max = max(ns_max, int(p[P_SENS + 4 * si + 1]))
    rec = np.zeros((3, ns_max, 4))
    nxt = np.zeros(3, dtype=np.int64)
    last = np.full(3, -1, dtype=np.int64)
    cuts = np.empty(int(p[P_CUTCAP]))
    return y, f, K, y_new, ytmp, work, ws, scratch, rec, nxt, last, cuts


@njit(cache=True, inline="always")
def finish_run(r: int, status: int, end: int, n_rec: int, ws: np.ndarray,
               time_sat: np.ndarray, time_rate: np.ndarray, tacc: np.ndarray,
               info: np.ndarray, finfo: np.ndarray) -> None:
    """Write row ``r`` of ``info`` (``I_*``) and ``finfo`` (``F_*``)."""
    info[r, I_STATUS] = status
    info[r, I_END] = end
    info[r, I_NTICKS] = n_rec
    info[r, I_NFEV] = int(ws[W_NFEV])
    info[r, I_NSTEPS] = int(ws[W_NSTEPS])
    info[r, I_NREJECT] = int(ws[W_NREJ])
    for i in range(3):
        finfo[r, F_TSAT + i] = time_sat[i]
        finfo[r, F_TRATE + i] = time_rate[i]
    for i in range(tacc.shape[1]):
        finfo[r, F_ENERGY + i] = tacc[0, i]
        finfo[r, F_TLIM + i] = tacc[1, i]
    finfo[r, F_T0] = ws[W_FT0]
    finfo[r, F_T1] = ws[W_FT1]
    finfo[r, F_T2] = ws[W_FT2]


# -- the loop: one run, a batch (the blocks' tick is a first-class function) -------------


@njit(cache=True)
def run_one(
    tick: Any, r: int, par: np.ndarray, wave: np.ndarray, wind: np.ndarray,
    cur: np.ndarray, rfb: np.ndarray, rfv: np.ndarray, sens: np.ndarray,
    tab_A: np.ndarray, tab_B: np.ndarray, tab_C: np.ndarray, tab_E5: np.ndarray,
    tab_E3: np.ndarray, cpar: np.ndarray, opar: np.ndarray, cini: np.ndarray,
    oini: np.ndarray, blk: np.ndarray, out: np.ndarray, info: np.ndarray,
    finfo: np.ndarray, cfin: np.ndarray, ofin: np.ndarray, apar: np.ndarray,
    aini: np.ndarray, afin: np.ndarray,
) -> None:
    """Run the sampled-data loop of row ``r`` (the loop of ``simulate_sampled``).

    Per tick ``t_n = n h``: read the newest sensor samples (:func:`read_sensors`),
    call the blocks' ``tick`` (the generated C callback of the controller and observer
    pair, :data:`TICK_SIGNATURE`: observer, controller, expected force), record the
    row and the controller's signals (:func:`begin_hold`), then integrate the plant to
    ``t_n+1`` piece by piece between the cut points (:func:`cut_points`,
    :func:`integrate_hold`, :func:`end_hold`).  Ends with the readable loop's
    statuses: a block's end code, the speed or position bound, a solver failure.
    Writes ``out[r]``, ``info[r]``, ``finfo[r]`` and the blocks' final states
    ``cfin[r]``, ``ofin[r]``, ``afin[r]``.  With a thruster layout (``P_THR``) the tick
    also runs the allocator (``apar``, ``aini``: its parameters and first state), whose
    commands the thrusters follow over the hold (:func:`begin_thrusters`,
    :func:`thruster_cuts`; the force ``B(alpha(s)) T(n(s))`` in :func:`rhs`).
    """
    p = par[r]
    fb = rfb[r]
    fv = rfv[r]
    sn = sens[r]
    b = blk[r]
    cp = cpar[r, :b[B_NCP]].copy()
    op = opar[r, :b[B_NOP]].copy()
    cs = cini[r, :b[B_NCS]].copy()
    cs_next = np.empty(b[B_NCS])
    ob = oini[r, :b[B_NOS]].copy()
    ob_next = np.empty(b[B_NOS])
    ap = apar[r, :b[B_NAP]].copy()
    als = aini[r, :b[B_NAS]].copy()
    als_next = np.empty(b[B_NAS])
    has_obs = b[B_HASOBS] != 0
    has_thr = p[P_THR] != 0.0
    n_thr = int(p[P_THR + 1])
    h = p[P_H]
    n_ticks = int(p[P_NTICKS])
    y, f, K, y_new, ytmp, work, ws, scratch, rec, nxt, last, cuts = loop_buffers(
        p, tab_B.size)
    io = np.zeros(N_IO)
    io[IO_EST:IO_EST + 6] = math.nan
    command = io[IO_CMD:IO_CMD + 3]
    meas = io[IO_MEAS:IO_MEAS + 4]
    applied = np.zeros(3)
    seg = np.zeros((9, max(3, n_thr)))
    tst = np.zeros((6, max(1, n_thr)))  # speeds, angles, then scratch
    kb = np.empty(3 * max(1, n_thr))
    tacc = np.zeros((2, n_thr))
    if has_thr:
        for i in range(n_thr):
            tst[1, i] = als[n_thr + i] if als.size >= 2 * n_thr else 0.0
    rf = np.zeros(3)
    ref = np.empty(9)
    time_sat = np.zeros(3)
    time_rate = np.zeros(3)
    end = END_T_FINAL
    n_rec = 0
    _record_samples(p, sn, rec, nxt, 0.0, y, 1e-9)  # the true state at samples due at t = 0
    for n in range(n_ticks):
        t = n * h
        read_sensors(p, sn, rec, last, y, t, meas)
        for i in range(6):
            io[IO_Y + i] = y[i]
        end = tick(t, p.ctypes, cp.ctypes, cp.size, op.ctypes, op.size, cs.ctypes,
                   cs_next.ctypes, cs.size, ob.ctypes, ob_next.ctypes, ob.size, io.ctypes,
                   b[B_CSTATUS], ap.ctypes, ap.size, als.ctypes, als_next.ctypes, als.size)
        row = out[r, n]
        ri = begin_hold(row, t, y, meas, command, p, wave[r], wind[r], cur[r], fb, fv,
                        scratch, applied, seg, rf, ref)
        if has_thr:
            begin_thrusters(row, p, command, io, tst, seg)
        for j in range(b[B_NSIG]):
            row[O_SIG + j] = cs[b[B_SIG + j]]
        if has_obs:
            for i in range(6):
                row[O_EST_ETA + i] = io[IO_EST + i]
        n_rec = n + 1
        if end != END_T_FINAL:
            ws[W_FT0] = t
            break
        if n == n_ticks - 1:
            break
        t1 = (n + 1) * h
        m = cut_points(t, t1, p, seg, fb, sn, nxt, cuts, time_sat, time_rate)
        if has_thr:
            m = thruster_cuts(t, p, command, io, seg, kb, cuts, m, time_sat, tacc)
        end = integrate_hold(t, t1, m, ri, y, f, K, y_new, ytmp, work, ws, seg, command, rf,
                             p, wave[r], wind[r], cur[r], fb, fv, sn, rec, nxt, cuts, tab_A,
                             tab_B, tab_C, tab_E5, tab_E3, scratch)
        if end == END_T_FINAL:
            end = end_hold(t1, y, seg, applied, p, sn, rec, nxt, ref, ws)
            if has_thr:  # the thrusters' state at the hold's end: the next hold's start
                thruster_state(p[P_TPAR:], n_thr, seg[5:9], h, tst[2], tst[3], tst[4])
                for i in range(n_thr):
                    tst[0, i] = tst[2, i]
                    tst[1, i] = tst[3, i]
        if end != END_T_FINAL:
            break
    finish_run(r, status_of(end), end, n_rec, ws, time_sat, time_rate, tacc, info, finfo)
    for i in range(cs.size):
        cfin[r, i] = cs[i]
    for i in range(ob.size):
        ofin[r, i] = ob[i]
    for i in range(als.size):
        afin[r, i] = als[i]


@njit(cache=True, parallel=True)
def run_batch(
    tick: Any, par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray,
    rfb: np.ndarray, rfv: np.ndarray, sens: np.ndarray, tab_A: np.ndarray,
    tab_B: np.ndarray, tab_C: np.ndarray, tab_E5: np.ndarray, tab_E3: np.ndarray,
    cpar: np.ndarray, opar: np.ndarray, cini: np.ndarray, oini: np.ndarray,
    blk: np.ndarray, out: np.ndarray, info: np.ndarray, finfo: np.ndarray,
    cfin: np.ndarray, ofin: np.ndarray, apar: np.ndarray, aini: np.ndarray,
    afin: np.ndarray,
) -> None:
    """Every row in parallel (``numba.prange``), each exactly as :func:`run_one`, so the
    results are bit-identical to single runs and independent of the number of threads."""
    for r in prange(par.shape[0]):
        run_one(tick, r, par, wave, wind, cur, rfb, rfv, sens, tab_A, tab_B, tab_C, tab_E5,
                tab_E3, cpar, opar, cini, oini, blk, out, info, finfo, cfin, ofin, apar, aini,
                afin)
