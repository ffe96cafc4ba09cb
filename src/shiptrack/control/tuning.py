"""One tuning procedure for every law and observer: gains from a closed-loop bandwidth.

Every law's default gains come from one number per axis, the closed-loop
bandwidth ``omega_b`` (rad/s), and a damping ratio ``zeta`` (default 1).  The
rule is the same for every law: its closed loop, linearised about zero
tracking error on the nominal model, has the characteristic polynomial

* second order (PD, backstepping): ``s^2 + 2 zeta omega_b s + omega_b^2``;
* third order (PID): ``(s + omega_b)(s^2 + 2 zeta omega_b s + omega_b^2)``,

per axis, so that at ``zeta = 1`` every pole is at ``-omega_b``.  The paper's
atan law cannot be placed like this (its slowest pole tends to 1 rad/s as
``|k2|`` grows, fixed by the unit slope of ``Atan``); :func:`atan_k2_for_bandwidth`
gives the smallest ``|k2|`` whose slowest linearised pole reaches ``omega_b``.

The default ``omega_b`` is :func:`default_bandwidth`: per axis the least of the
caps of :func:`bandwidth_caps`, which honour the constraints by construction --
the force budget applied to the law's own gains (a pose step and a velocity
error), the thrusters' rate limit, their first-order lag and the one-tick sample
delay (each of the last two may cost a stated phase at the law's crossover,
:data:`LAG_PHASE` and :data:`DELAY_PHASE`).  The observers' bandwidth follows the
measurement noise (:func:`observer_bandwidth`): the steady-state Kalman filter of a
double integrator per axis, between once and :data:`OBSERVER_FACTOR` times the
controller's bandwidth, and :data:`OBSERVER_FACTOR` times it with noise-free sensors.
``docs/baselines.md`` states the numbers for each built-in vessel;
``tests/test_tuning.py`` checks every cap and pole, ``tests/test_rule_stability.py``
the loops with lag and delay.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.vessel import Vessel

__all__ = [
    "pd_gains",
    "pid_gains",
    "backstepping_gains",
    "BACKSTEPPING_LAMBDA_RATIO",
    "atan_linearisation",
    "atan_decay_rates",
    "atan_k2_for_bandwidth",
    "ATAN_K2_RANGE",
    "default_bandwidth",
    "bandwidth_caps",
    "gain_coefficients",
    "crossover_ratio",
    "nominal_phase_margin",
    "BANDWIDTH_LAWS",
    "STEP",
    "VELOCITY_STEP",
    "LAG_PHASE",
    "DELAY_PHASE",
    "BANDWIDTH_CAP",
    "LIMIT_FRACTION",
    "OBSERVER_FACTOR",
    "OBSERVER_FACTOR_MIN",
    "UNKNOWN_ACCEL_FRACTION",
    "observer_bandwidth",
    "unknown_acceleration",
    "defaults_markdown",
    "TABLE_PERIOD",
]

Array = NDArray[np.float64]

#: The step of the bandwidth rule: 1 m, 1 m, 0.1 rad.
STEP: tuple[float, float, float] = (1.0, 1.0, 0.1)
#: The command that step may ask for, as a fraction of the thruster limit.
LIMIT_FRACTION = 0.5
#: Largest default bandwidth, rad/s.
BANDWIDTH_CAP = 1.0
#: The velocity error whose command must fit the same budget (m/s, m/s, rad/s): 0.05 m/s
#: (0.1 knot) and 0.005 rad/s (0.3 deg/s), the pose step crossed in 20 s.
VELOCITY_STEP: tuple[float, float, float] = (0.05, 0.05, 0.005)
#: Phase the thrusters' first-order lag may cost at the crossover, rad (20 deg).
LAG_PHASE = math.radians(20.0)
#: Phase the one-tick sample delay may cost at the crossover, rad (10 deg).
DELAY_PHASE = math.radians(10.0)
#: The laws :func:`default_bandwidth` knows.
BANDWIDTH_LAWS = ("pd", "pid", "backstepping")
#: Largest observer bandwidth over controller bandwidth (the usual 3-10 times
#: separation), and the observers' bandwidth with noise-free sensors.
OBSERVER_FACTOR = 5.0
#: Least observer bandwidth over controller bandwidth under the noise rule (an observer
#: no slower than the loop it feeds).
OBSERVER_FACTOR_MIN = 1.0
#: Share of the thrusters' authority per axis (``limit / M_ii``) taken as the
#: acceleration the observer does not know (model error, the unmodelled environment),
#: the process noise of :func:`observer_bandwidth`.
UNKNOWN_ACCEL_FRACTION = 0.1
#: ``Lam = ratio * omega_b`` in the backstepping rule.
BACKSTEPPING_LAMBDA_RATIO = 0.5
#: ``k2`` searched by :func:`atan_k2_for_bandwidth`: from -1.5 (the least gain at
#: which the paper's scenario converges, docs/paper-errata.md) to -1e8.
ATAN_K2_RANGE: tuple[float, float] = (-1.5, -1e8)


def _axes(value: ArrayLike, name: str) -> Array:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be a number or 3 numbers > 0, got {value!r}")
    return arr


def _zeta(zeta: float) -> float:
    if not (math.isfinite(zeta) and zeta > 0):
        raise ValueError(f"zeta must be a finite number > 0, got {zeta!r}")
    return float(zeta)


def pd_gains(omega_b: ArrayLike, zeta: float = 1.0) -> dict[str, Array]:
    """``kp = omega_b^2``, ``kd = 2 zeta omega_b``: the poles of ``e'' + kd e' + kp e = 0``.

    At ``zeta = 1`` both are at ``-omega_b``.

    Returns ``{"kp": (3,) 1/s^2, "kd": (3,) 1/s}``.
    """
    w, z = _axes(omega_b, "omega_b"), _zeta(zeta)
    return {"kp": w**2, "kd": 2.0 * z * w}


def pid_gains(omega_b: ArrayLike, zeta: float = 1.0) -> dict[str, Array]:
    """Roots of ``s^3 + kd s^2 + kp s + ki`` at ``(s + w)(s^2 + 2 zeta w s + w^2)``.

    ``kd = (2 zeta + 1) w``, ``kp = (2 zeta + 1) w^2``, ``ki = w^3``; at
    ``zeta = 1`` a triple root at ``-w``: ``kp = 3 w^2``, ``kd = 3 w``, ``ki = w^3``.
    """
    w, z = _axes(omega_b, "omega_b"), _zeta(zeta)
    return {"kp": (2 * z + 1) * w**2, "kd": (2 * z + 1) * w, "ki": w**3}


def backstepping_gains(vessel: Vessel, omega_b: ArrayLike, zeta: float = 1.0) -> dict[str, Array]:
    """Backstepping gains whose linearised closed loop has poles at ``s^2 + 2 zeta w s + w^2``.

    About ``z = 0`` at rest (``psi = 0``, ``nu = 0``), per axis with the
    diagonal ``m = M_ii``, ``d = D_ii``: ``z1' = z2 - lam z1``,
    ``m z2' = -(d + kd) z2 - kp z1``, whose characteristic polynomial is
    ``s^2 + (lam + kappa) s + lam kappa + kp/m`` with ``kappa = (d + kd)/m``.
    Matching it with ``lam = BACKSTEPPING_LAMBDA_RATIO * w`` (the kinematic loop
    at half the bandwidth; ``lam = w`` would leave ``kp = 0`` at ``zeta = 1``):

    ``lam = w/2``, ``kappa = (2 zeta - 1/2) w``, ``kd = m kappa - d``,
    ``kp = m (w^2 - lam kappa) = m w^2 (5/4 - zeta)``.

    Needs ``1/4 < zeta < 5/4`` (``kappa > 0``, ``kp > 0``).  For a coupled ``M``
    (``m23 != 0``) the rule uses the diagonal; the poles then move a little
    (``tests/test_tuning.py`` bounds how far).

    Returns ``{"lam": 1/s, "kp": N/m.., "kd": N s/m..}``.
    """
    w, z = _axes(omega_b, "omega_b"), _zeta(zeta)
    if not 0.25 < z < 1.25:
        raise ValueError(f"the backstepping rule needs 0.25 < zeta < 1.25, got {z:g}")
    m, d = np.diag(vessel.M), np.diag(vessel.D)
    lam = BACKSTEPPING_LAMBDA_RATIO * w
    kappa = 2 * z * w - lam
    return {"lam": lam, "kp": m * (w**2 - lam * kappa), "kd": m * kappa - d}


def atan_linearisation(vessel: Vessel, k2: float) -> Array:
    """Per-axis matrices ``A_i`` (3, 3, 3) of the atan loop linearised about ``e = 0``.

    Closed loop of law (16) and filter (12) on the exact model (the output
    filter (24)-(25) is the same trajectory), in ``x = [e, theta, s]`` with
    ``s = e' + Atan e + theta`` (eq 10):

    ``e' = s - Atan e - theta``,  ``theta' = C_f (Atan e - theta) + k2 s``,
    ``M_eta s' = M_eta (C_e + k2) s - (k2 / C_f) theta - Atan e - D_eta s``
    ``- (C(eta') eta' - C(alpha) alpha)``.

    About ``e = theta = s = 0`` at rest and ``psi = 0``, with the diagonal
    ``m``, ``d`` (``C_e = C_f = 1``, the Coriolis difference second order):

    ``A_i = [[-1, -1, 1], [1, -1, k2], [-1/m_i, -k2/m_i, 1 + k2 - d_i/m_i]]``.
    """
    m, d = np.diag(vessel.M), np.diag(vessel.D)
    A = np.zeros((3, 3, 3))
    for i in range(3):
        A[i] = [[-1.0, -1.0, 1.0], [1.0, -1.0, k2],
                [-1.0 / m[i], -k2 / m[i], 1.0 + k2 - d[i] / m[i]]]
    return A


def atan_decay_rates(vessel: Vessel, k2: float) -> Array:
    """Slowest decay rate per axis, ``min |Re lambda(A_i)|`` (rad/s; 0 if unstable)."""
    out = np.empty(3)
    for i, A in enumerate(atan_linearisation(vessel, k2)):
        re = np.linalg.eigvals(A).real
        out[i] = 0.0 if re.max() >= 0 else float(-re.max())
    return out


def atan_k2_for_bandwidth(vessel: Vessel, omega_b: ArrayLike, n_grid: int = 400) -> float:
    """The ``k2`` whose linearised atan loop has its slowest pole at ``min(omega_b)``.

    ``g(k2) = min_i atan_decay_rates(vessel, k2)_i`` is evaluated on
    ``n_grid`` points log-spaced over :data:`ATAN_K2_RANGE`; the answer is the
    first (smallest ``|k2|``) crossing ``g(k2) = min(omega_b)``, refined by
    bisection to 1e-10 relative; ``-1.5`` when ``g(-1.5)`` already reaches it.
    The atan law's slowest pole cannot pass about 1 rad/s (the unit slope of
    ``Atan e`` and ``Atan f``); when no ``k2`` in the range reaches
    ``min(omega_b)``, the ``k2`` of largest ``g`` on the grid.  One ``k2``
    serves all three axes, so the slowest axis's target governs it.
    """
    target = float(np.min(_axes(omega_b, "omega_b")))
    lo, hi = ATAN_K2_RANGE
    grid = -np.logspace(math.log10(-lo), math.log10(-hi), n_grid)

    def g(k2: float) -> float:
        return float(np.min(atan_decay_rates(vessel, k2)))

    values = np.array([g(k2) for k2 in grid])
    above = np.flatnonzero(values >= target)
    if above.size == 0:
        return float(grid[int(np.argmax(values))])
    j = int(above[0])
    if j == 0:
        return float(grid[0])
    a, b = float(grid[j - 1]), float(grid[j])  # g(a) < target <= g(b)
    while abs(b - a) > 1e-10 * abs(b):
        mid = 0.5 * (a + b)
        if g(mid) >= target:
            b = mid
        else:
            a = mid
    return b


def gain_coefficients(law: str, zeta: float = 1.0) -> tuple[float, float, float]:
    """``(c_p, c_d, c_i)`` of ``law``'s rule: ``kp = c_p w^2``, ``kd = c_d w``, ``ki = c_i w^3``.

    In acceleration units (the force is ``M`` times them): PD ``(1, 2 zeta, 0)``;
    PID ``(2 zeta + 1, 2 zeta + 1, 1)`` (:func:`pid_gains`); backstepping
    ``(1, 2 zeta, 0)``: about rest its command for a pose error ``e`` is
    ``-(kp + lam (d + kd)) e = -m w^2 e`` and for a velocity error ``v`` it is
    ``-(m lam + kd) v = -(2 zeta w m - d) v``, the same loop as PD's
    (``-(m kd - d) v`` under computed torque), so the same coefficients.
    """
    if law not in BANDWIDTH_LAWS:
        raise ValueError(f"law must be one of {', '.join(map(repr, BANDWIDTH_LAWS))}, "
                         f"got {law!r}")
    z = _zeta(zeta)
    if law == "pid":
        return 2 * z + 1, 2 * z + 1, 1.0
    return 1.0, 2 * z, 0.0


def crossover_ratio(law: str, zeta: float = 1.0) -> float:
    """``omega_c / omega_b``: the gain crossover of ``law``'s loop over its bandwidth.

    Breaking the loop at the force, the computed-torque laws see the double
    integrator (the feed-forward cancels ``M`` and ``D``), so the loop is
    ``L(s) = (c_d w s + c_p w^2) / s^2`` (PD, backstepping) or
    ``L(s) = (c_d w s^2 + c_p w^2 s + c_i w^3) / s^3`` (PID), with the
    coefficients of :func:`gain_coefficients`.  With ``x = omega / w`` and
    ``y = x^2``, ``|L(j omega)| = 1`` is ``y^2 - c_d^2 y - c_p^2 = 0`` (PD) or
    ``y^3 - c_d^2 y^2 - (c_p^2 - 2 c_d c_i) y - c_i^2 = 0`` (PID); the ratio
    is ``sqrt`` of its largest real root (PD at ``zeta = 1``: 2.058; PID: 3.055).
    """
    cp, cd, ci = gain_coefficients(law, zeta)
    if ci == 0:
        y = 0.5 * (cd**2 + math.sqrt(cd**4 + 4 * cp**2))
    else:
        roots = np.roots([1.0, -cd**2, -(cp**2 - 2 * cd * ci), -ci**2])
        y = float(max(r.real for r in roots if abs(r.imag) < 1e-9 * max(1.0, abs(r))))
    return math.sqrt(y)


def nominal_phase_margin(law: str, zeta: float = 1.0) -> float:
    """Phase margin of ``law``'s loop :func:`crossover_ratio` without lag or delay, rad.

    ``pi + arg L(j omega_c)``: PD at ``zeta = 1`` 76.3 deg, PID 71.2 deg.
    """
    cp, cd, ci = gain_coefficients(law, zeta)
    x = crossover_ratio(law, zeta)
    s = 1j * x
    L = (cd * s**2 + cp * s + ci) / s**3 if ci else (cd * s + cp) / s**2
    return math.pi + float(np.angle(L))


def bandwidth_caps(
    vessel: Vessel, limits: ArrayLike | None = None, *, law: str = "pd", zeta: float = 1.0,
    rate_limit: ArrayLike | None = None, time_constant: ArrayLike | None = None,
    period: float | None = None,
) -> dict[str, Array]:
    """Each cap of the bandwidth rule per axis, rad/s (``inf`` where it does not apply).

    With ``kp = c_p w^2``, ``kd = c_d w`` (:func:`gain_coefficients`),
    ``omega_c = c_c w`` (:func:`crossover_ratio`), ``s = STEP``,
    ``v = VELOCITY_STEP``, ``f = LIMIT_FRACTION`` and for every thruster ``i``
    that axis ``j`` drives (``M_ij != 0``):

    * ``"force"``: the law's command for a pose step ``s_j`` from rest,
      ``|M_ij| c_p w^2 s_j`` (the peak of the step's response, at its start),
      is at most ``f limit_i``: ``w <= sqrt(f limit_i / (c_p |M_ij| s_j))``;
    * ``"velocity"``: its command for a velocity error ``v_j``,
      ``|M_ij| c_d w v_j`` (the feed-forward's ``- D v`` left out, which
      overstates it), is at most ``f limit_i``;
    * ``"rate"``: either command, as a sinusoid at the crossover, slews at
      most at the rate limit (the describing function of a rate limiter: a
      sinusoid ``A sin(omega t)`` passes it unchanged iff ``A omega <= R``):
      ``c_c w |M_ij| c_p w^2 s_j <= R_i`` and ``c_c w |M_ij| c_d w v_j <= R_i``;
    * ``"lag"``: the first-order lag ``1/(T s + 1)`` of the thrusters costs
      ``atan(omega_c T)`` of phase at the crossover, at most :data:`LAG_PHASE`:
      ``w <= 1 / (k_T T)`` with ``k_T = c_c / tan(LAG_PHASE)``
      (PID 8.39, PD and backstepping 5.65 at ``zeta = 1``), ``T`` the
      largest lag of the thrusters axis ``j`` drives;
    * ``"sample"``: the one-tick delay ``h`` (the zero-order hold's ``h/2``
      plus as much again for a measurement latency or computation) costs
      ``omega_c h`` at most :data:`DELAY_PHASE`: ``w <= omega_s / k_s`` with
      ``omega_s = 2 pi / h`` and ``k_s = 2 pi c_c / DELAY_PHASE`` (PID 110,
      PD and backstepping 74);
    * ``"ceiling"``: :data:`BANDWIDTH_CAP`.

    With both phase budgets spent the loop keeps
    ``nominal_phase_margin - LAG_PHASE - DELAY_PHASE`` (PID 41 deg, PD 46 deg).
    ``limits``, ``rate_limit`` (N/s, ...), ``time_constant`` (s) and ``period``
    (s) may be ``None`` (or ``inf``, 0 for the lag): that cap does not apply.
    """
    cp, cd, _ = gain_coefficients(law, zeta)
    cc = crossover_ratio(law, zeta)
    lim = _limits(limits, "limits")
    rate = _limits(rate_limit, "rate_limit")
    if time_constant is None:
        lag = np.zeros(3)
    else:
        lag = np.array(time_constant, dtype=float).reshape(-1)
        lag = np.repeat(lag, 3) if lag.size == 1 else lag
        if lag.shape != (3,) or not np.all(np.isfinite(lag)) or np.any(lag < 0):
            raise ValueError(f"time_constant must be 3 finite numbers >= 0 s, got "
                             f"{time_constant!r}")
    M = np.abs(np.asarray(vessel.M, dtype=float))
    inf = np.full(3, math.inf)
    caps = {key: inf.copy() for key in ("force", "velocity", "rate", "lag", "sample")}
    caps["ceiling"] = np.full(3, BANDWIDTH_CAP)
    for j in range(3):
        s, v = STEP[j], VELOCITY_STEP[j]
        for i in range(3):
            if M[i, j] == 0:
                continue
            if math.isfinite(lim[i]):
                caps["force"][j] = min(caps["force"][j],
                                       math.sqrt(LIMIT_FRACTION * lim[i] / (cp * M[i, j] * s)))
                caps["velocity"][j] = min(caps["velocity"][j],
                                          LIMIT_FRACTION * lim[i] / (cd * M[i, j] * v))
            if math.isfinite(rate[i]):
                caps["rate"][j] = min(caps["rate"][j],
                                      (rate[i] / (cc * cp * M[i, j] * s)) ** (1 / 3),
                                      math.sqrt(rate[i] / (cc * cd * M[i, j] * v)))
            if lag[i] > 0:
                caps["lag"][j] = min(caps["lag"][j], math.tan(LAG_PHASE) / (cc * lag[i]))
    if period is not None:
        h = float(period)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"period must be a finite time > 0 s, got {period!r}")
        caps["sample"][:] = DELAY_PHASE / (cc * h)
    return caps


def _limits(value: ArrayLike | None, name: str) -> Array:
    if value is None:
        return np.full(3, math.inf)
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be 3 numbers > 0 (inf: none), got {value!r}")
    return arr


def default_bandwidth(
    vessel: Vessel, limits: ArrayLike | None = None, *, law: str = "pd", zeta: float = 1.0,
    rate_limit: ArrayLike | None = None, time_constant: ArrayLike | None = None,
    period: float | None = None,
) -> Array:
    """The default closed-loop bandwidth of ``law`` per axis, rad/s: the least of its caps.

    ``min`` over :func:`bandwidth_caps`: the force budget applied to the law's
    own gains (a pose step and a velocity error each ask at most
    :data:`LIMIT_FRACTION` of every thruster's limit), the rate limit, the
    thrusters' lag, the sample delay and :data:`BANDWIDTH_CAP` (1 rad/s).

    ``limits`` (N, N, N m), ``rate_limit`` (N/s, N/s, N m/s) and
    ``time_constant`` (s) are those of the thrusters the loop has, ``period``
    (s) its sample period (``None``: a continuous loop); ``law`` is ``"pd"``,
    ``"pid"`` or ``"backstepping"`` (the atan law is tuned at PD's).  With no
    limits, rate limits, lag or sampling, 1 rad/s.
    """
    caps = bandwidth_caps(vessel, limits, law=law, zeta=zeta, rate_limit=rate_limit,
                          time_constant=time_constant, period=period)
    return np.min(np.stack(list(caps.values())), axis=0)


def observer_bandwidth(omega_b: ArrayLike, noise_std: ArrayLike | None = None,
                       accel_std: ArrayLike | None = None) -> Array:
    """The observers' default bandwidth per axis, rad/s, tied to the measurement noise.

    Per axis, the natural frequency of the steady-state Kalman filter of a double
    integrator: position ``p'' = w`` with an unknown acceleration of std ``a`` held
    over each sample period ``h`` (spectral density ``q = a^2 h``), measured as ``p +
    v`` with noise std ``sigma`` per sample (density ``r = sigma^2 h``).  Its error
    poles solve ``s^2 + sqrt(2) omega s + omega^2`` with ``omega = (q / r)^(1/4) =
    sqrt(a / sigma)`` (the period cancels; the continuous form of Kalata's tracking
    index, Kalata 1984; Simon 2006, *Optimal State Estimation*, sec. 8.2), clipped
    to between :data:`OBSERVER_FACTOR_MIN` and :data:`OBSERVER_FACTOR` times the
    controller's ``omega_b``.  Noise-free sensors (or no ``noise_std``):
    :data:`OBSERVER_FACTOR` times ``omega_b``.

    Parameters
    ----------
    omega_b : float or (3,) array_like
        The controller's bandwidth per axis, rad/s.
    noise_std : (3,) array_like, optional
        Measurement noise std per axis (m, m, rad); 0 on an axis: noise-free.
    accel_std : (3,) array_like, optional
        The unknown acceleration's std per axis (m/s^2, m/s^2, rad/s^2;
        :func:`unknown_acceleration`); ``inf``: unbounded (the upper clip).
    """
    w = _axes(omega_b, "omega_b")
    high = OBSERVER_FACTOR * w
    if noise_std is None:
        return high
    sigma = np.broadcast_to(np.asarray(noise_std, dtype=float), (3,))
    a = np.broadcast_to(np.asarray(np.inf if accel_std is None else accel_std,
                                   dtype=float), (3,))
    if np.any(~(sigma >= 0)) or np.any(~(a > 0)):
        raise ValueError(f"noise_std must be >= 0 and accel_std > 0 per axis, got "
                         f"{sigma.tolist()!r}, {a.tolist()!r}")
    with np.errstate(divide="ignore", invalid="ignore"):
        kalman = np.where(sigma > 0, np.sqrt(a / np.where(sigma > 0, sigma, 1.0)), np.inf)
    return np.clip(kalman, OBSERVER_FACTOR_MIN * w, high)


def unknown_acceleration(vessel: Vessel, limits: ArrayLike | None) -> Array:
    """The noise rule's unknown acceleration per axis: :data:`UNKNOWN_ACCEL_FRACTION`
    of the thrusters' authority ``limit_i / M_ii`` (m/s^2, m/s^2, rad/s^2; ``inf``
    where the axis has no finite limit)."""
    if limits is None:
        return np.full(3, np.inf)
    lim = np.broadcast_to(np.asarray(limits, dtype=float), (3,))
    return UNKNOWN_ACCEL_FRACTION * np.abs(lim) / np.diag(np.asarray(vessel.M, dtype=float))


#: The sample period the defaults table of ``docs/baselines.md`` assumes (10 Hz, s).
TABLE_PERIOD = 0.1


def defaults_markdown() -> str:
    """The default-gains table of ``docs/baselines.md`` for every library vessel (a test checks it).

    Per vessel, with the thrusters of its file (limit, rate limit, lag) and a
    10 Hz loop (:data:`TABLE_PERIOD`): the default bandwidth per axis of the
    second-order laws (PD, backstepping) and of PID, their gains at
    ``zeta = 1``, the tuned atan ``k2`` (at PD's bandwidth) and the observer
    bandwidth (from PD's).
    """
    from shiptrack.world import vessel_library

    def fmt(values: ArrayLike) -> str:
        return ", ".join(f"{v:.4g}" for v in np.asarray(values, dtype=float))

    lines = ["| vessel | thrust limit (N, N, N m); rate limit (N/s, ...); lag (s) "
             "| omega_b PD, backstepping (rad/s) | omega_b PID (rad/s) "
             "| PD kp (1/s^2); kd (1/s) | PID kp; kd; ki (1/s^3) "
             "| backstepping lam (1/s); kp; kd | atan k2 (tuned) "
             "| observer bandwidth, noise-free sensors (rad/s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in vessel_library.available():
        record = vessel_library.load(name)
        vessel = record.vessel()
        act = record.actuators
        if act is None:
            thrust = {}
            shown = "none"
        else:
            thrust = {"rate_limit": act.rate_limit, "time_constant": act.time_constant}
            shown = f"{fmt(act.limit)}; {fmt(act.rate_limit)}; {fmt(act.time_constant)}"
        limit = None if act is None else act.limit
        w = default_bandwidth(vessel, limit, period=TABLE_PERIOD, **thrust)
        w_pid = default_bandwidth(vessel, limit, law="pid", period=TABLE_PERIOD, **thrust)
        pd, pid, bs = pd_gains(w), pid_gains(w_pid), backstepping_gains(vessel, w)
        lines.append(
            f"| {name} | {shown} | {fmt(w)} | {fmt(w_pid)} "
            f"| {fmt(pd['kp'])}; {fmt(pd['kd'])} "
            f"| {fmt(pid['kp'])}; {fmt(pid['kd'])}; {fmt(pid['ki'])} "
            f"| {fmt(bs['lam'])}; {fmt(bs['kp'])}; {fmt(bs['kd'])} "
            f"| {atan_k2_for_bandwidth(vessel, w):.4g} | {fmt(observer_bandwidth(w))} |")
    return "\n".join(lines) + "\n"
