"""Observers: sampled position and heading in, pose and velocity estimates out.

Each is a frozen :class:`shiptrack.blocks.Observer` with an explicit state.  At
every controller tick ``t_n`` the loop calls ``update(state, y_n, tau, t_n)``
with the newest :class:`~shiptrack.blocks.Measurement` ``y_n`` and ``tau``, the
force the controller expects over ``[t_n-1, t_n)``: its command through its own copy
of the thrusters (``actuator_model``), averaged over the tick, or the command itself
when it has none; never the plant's applied force.  It gets the estimate at ``t_n``.
All three
take position (GNSS) and heading (compass) only; a missing channel (a dropout)
is predicted, never corrected.  Heading estimates are continuous (not
wrapped); every heading innovation is wrapped to ``[-pi, pi)``.

* :class:`PassiveObserver`: the nonlinear passive observer of Fossen and
  Strand (1999), with its wave filter optional;
* :class:`ExtendedKalmanFilter`: a discrete EKF on the 3-DOF model with earth-fixed
  bias states;
* :class:`HighGainObserver`: a dirty-derivative filter, the naive reference.

Their default gains come from one observer bandwidth per axis
(:func:`shiptrack.control.tuning.observer_bandwidth`; the rules are in each
class and in ``docs/baselines.md``).  The first call initialises the estimate
from the measurement (pose measured, velocity zero) and returns it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.blocks import Estimate, Measurement, StepReport
from shiptrack.model.dynamics import coriolis, rotation, wrap_angle
from shiptrack.model.vessel import Vessel

__all__ = [
    "PassiveObserver",
    "ExtendedKalmanFilter",
    "HighGainObserver",
    "passive_gains",
    "passive_least_bandwidth",
    "check_passive_gains",
    "passive_loop_polynomials",
    "passive_spr_margin",
    "PassiveGainError",
    "PASSIVE_WAVE_MARGIN",
    "PASSIVE_RATIO_MARGIN",
    "SPR_GRID",
    "ekf_process_std",
    "ekf_bias_std",
    "EKF_BIAS_RATIO",
    "EKF_BIAS_TIME",
    "model_jacobian",
    "ekf_substeps",
    "N_SUB",
    "EKF_STEP_RATE",
    "OBSERVERS",
]

Array = NDArray[np.float64]

#: Fixed RK4 substeps per controller period of the passive observer (and of the EKF
#: before issue 22; the EKF now takes :func:`ekf_substeps`).
N_SUB = 10


def _axes(value: ArrayLike, name: str, *, positive: bool = True) -> Array:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        raise ValueError(f"{name} must be a number or 3 finite numbers > 0, got {value!r}")
    arr.setflags(write=False)
    return arr


def _period(h: float) -> float:
    h = float(h)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"period must be a finite time > 0 s, got {h!r}")
    return h


def _measured(meas: Measurement) -> tuple[Array, Array]:
    """``(y, have)``: ``[x, y, psi]`` (NaN where missing) and which rows are present."""
    y = np.full(3, np.nan)
    if meas.position is not None:
        y[:2] = np.asarray(meas.position, dtype=float)
    if meas.heading is not None:
        y[2] = float(meas.heading)
    have = np.isfinite(y)
    return y, have


def _innovation(y: Array, have: Array, y_hat: Array) -> Array:
    """``y - y_hat`` with the heading wrapped, 0 in missing rows."""
    out = np.where(have, y - y_hat, 0.0)
    out[2] = wrap_angle(out[2]) if have[2] else 0.0
    return out


def _rk4(f, x: Array, h: float, n: int) -> Array:
    dt = h / n
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _report(eta: Array, nu: Array, counters: dict[str, int] | None = None) -> StepReport:
    ok = bool(np.all(np.isfinite(eta)) and np.all(np.isfinite(nu)))
    return StepReport(
        status="ok" if ok else "diverged",
        message="" if ok else "the observer's estimate is not finite",
        signals={"eta": eta, "nu": nu}, counters=counters or {})


# -- passive nonlinear observer ---------------------------------------------------------------

#: With the wave filter: the cut-off ``omega_c = K2`` is at least this many times the
#: wave frequency ``w0``, and the bias zero ``K3/K4`` at most ``w0`` over it (Fossen and
#: Strand 1999; Fossen 2021, ch. 13: ``1/T_b << K3/K4 < w0 < omega_c``; the factor buys
#: the phase that the notch takes below ``w0``, about 55 deg at ``zeta_n = 1``,
#: ``lam = 0.1``).
PASSIVE_WAVE_MARGIN = 5.0
#: Without the wave filter: ``K3/K4`` at most ``K2`` over this (the exact SPR bound is
#: ``K3/K4 < K2``; a factor 2 keeps ``Re H(jw) >= K4 w^2 K2 / 2 / |...|^2`` away from 0).
PASSIVE_RATIO_MARGIN = 2.0
#: Frequencies (rad/s) on which strict positive realness is checked: 1e-4 .. 1e3, 1000
#: points per decade.
SPR_GRID: Array = np.logspace(-4.0, 3.0, 7001)


class PassiveGainError(ValueError):
    """Passive-observer gains that break a condition of Fossen and Strand (1999).

    ``key`` names the gain (``"K2"``, ``"K3"``, ``"K4"``) or the design input
    (``"omega"``, ``"wave_frequency"``) at fault, ``axis`` the axis (0, 1, 2) and
    ``condition`` the condition broken, in words.
    """

    def __init__(self, key: str, axis: int, condition: str, message: str) -> None:
        super().__init__(message)
        self.key, self.axis, self.condition = key, axis, condition


def passive_loop_polynomials(K2: float, K3: float, K4: float, T_b: float,
                             wave: tuple[float, float, float] | None = None
                             ) -> tuple[Array, Array]:
    """Numerator and denominator (highest power first) of ``H(s) = h_B(s) h_0(s)``, one axis.

    The passive observer's error dynamics (Fossen and Strand 1999, sec. 3; Fossen
    2021, *Handbook*, 2nd ed., ch. 13, the passive observer) split, per axis at
    ``R = I``, into the velocity error ``M nu~' = -D nu~ - z~`` (strictly passive,
    ``D > 0``) and the map from the earth-fixed velocity error ``R nu~`` to
    ``z~ = K4 y~ - b~``:

    ``h_0(s) = y~ / (R nu~) = 1 / (s + K2)`` (no wave filter), or, with the wave
    filter (``w0``, ``lam``, ``zeta_n``) and its gains
    ``K1 = [-2 (zeta_n - lam) K2 / w0, 2 w0 (zeta_n - lam)]``,
    ``h_0(s) = (s^2 + 2 lam w0 s + w0^2) / ((s^2 + 2 zeta_n w0 s + w0^2)(s + K2))``
    (a notch at ``w0`` and a cut-off at ``omega_c = K2``);

    ``h_B(s) = z~ / y~ = K4 (s + 1/T_b + K3/K4) / (s + 1/T_b)``.

    The interconnection is passive, and the error converges exponentially, when
    ``H = h_B h_0`` is strictly positive real (their Theorem 1, by the
    Kalman-Yakubovich-Popov lemma).  The denominators are Fossen's MSS
    ``ExPassiveObs.m`` forms.
    """
    c = 1.0 / T_b
    num = np.array([K4, K4 * c + K3])
    den = np.polymul([1.0, c], [1.0, K2])
    if wave is not None:
        w0, lam, zn = wave
        num = np.polymul(num, [1.0, 2 * lam * w0, w0**2])
        den = np.polymul(den, [1.0, 2 * zn * w0, w0**2])
    return num, den


def passive_spr_margin(K2: float, K3: float, K4: float, T_b: float,
                       wave: tuple[float, float, float] | None = None,
                       grid: ArrayLike | None = None) -> tuple[float, float]:
    """``(min Re H(jw) / K4 over the grid, lim w^2 Re H(jw) / K4)`` for one axis.

    ``H`` of :func:`passive_loop_polynomials` (Hurwitz for positive parameters, of
    relative degree 1).  It is strictly positive real when both are > 0 (Re ``H`` > 0
    on :data:`SPR_GRID`, and, the high-frequency condition for relative degree 1,
    ``lim w^2 Re H(jw) = K4 (a1 - b1) > 0`` with ``a1``, ``b1`` the second
    coefficients of the monic denominator and numerator).
    """
    num, den = passive_loop_polynomials(K2, K3, K4, T_b, wave)
    w = SPR_GRID if grid is None else np.asarray(grid, dtype=float)
    s = 1j * w
    re = (np.polyval(num, s) / np.polyval(den, s)).real / K4
    tail = den[1] - num[1] / num[0]
    return float(re.min()), float(tail)


def check_passive_gains(K2: ArrayLike, K3: ArrayLike, K4: ArrayLike, T_b: ArrayLike,
                        wave: tuple[float, float, float] | None = None) -> None:
    """Refuse gains that break Fossen and Strand's (1999) conditions (:class:`PassiveGainError`).

    Per axis: ``K2, K3, K4 > 0``; ``1/T_b < K3/K4`` (the bias is estimated, not
    left to drift); without the wave filter ``K3/K4 < K2``, with it
    ``K3/K4 < w0 < K2 = omega_c`` (their ordering
    ``1/T_b << K3/K4 < w0 < omega_c``); and ``H`` strictly positive real
    (:func:`passive_spr_margin` > 0), which the orderings alone do not ensure
    with the wave filter.
    """
    g = {k: np.broadcast_to(np.asarray(v, dtype=float), (3,))
         for k, v in (("K2", K2), ("K3", K3), ("K4", K4), ("T_b", T_b))}
    axes = ("surge", "sway", "yaw")

    def fail(key: str, i: int, condition: str, detail: str) -> None:
        raise PassiveGainError(key, i, condition,
                               f"passive observer {key} on the {axes[i]} axis breaks "
                               f"{condition}: {detail}")

    for i in range(3):
        k2, k3, k4, tb = (float(g[k][i]) for k in ("K2", "K3", "K4", "T_b"))
        for key, val in (("K2", k2), ("K3", k3), ("K4", k4), ("T_b", tb)):
            if not (math.isfinite(val) and val > 0):
                fail(key, i, f"{key} > 0", f"{key} = {val!r}")
        ratio = k3 / k4
        if not ratio > 1.0 / tb:
            fail("K3", i, "1/T_b < K3/K4", f"K3/K4 = {ratio:.6g} 1/s, 1/T_b = {1 / tb:.6g} 1/s")
        if wave is None:
            if not ratio < k2:
                fail("K3", i, "K3/K4 < K2", f"K3/K4 = {ratio:.6g} 1/s, K2 = {k2:.6g} 1/s")
        else:
            w0 = wave[0]
            if not ratio < w0:
                fail("K3", i, "K3/K4 < w0 (the wave frequency)",
                     f"K3/K4 = {ratio:.6g} 1/s, w0 = {w0:.6g} rad/s")
            if not w0 < k2:
                fail("K2", i, "w0 < omega_c = K2 (the cut-off above the waves)",
                     f"K2 = {k2:.6g} rad/s, w0 = {w0:.6g} rad/s")
        low, tail = passive_spr_margin(k2, k3, k4, tb, wave)
        if not (low > 0 and tail > 0):
            fail("K3" if tail > 0 else "K2", i,
                 "strict positive realness of H(s) = h_B(s) h_0(s)",
                 f"min Re H(jw)/K4 = {low:.3g} on 1e-4..1e3 rad/s, "
                 f"lim w^2 Re H(jw)/K4 = {tail:.3g}")


def _placement(m: Array, delta: Array, c: Array, w: Array, zeta: float
               ) -> tuple[Array, Array, Array, Array]:
    """Step 1 of :func:`passive_gains`: ``K2, K3, K4`` by pole placement, and where they
    break ``K2, K3, K4 > 0`` or ``K3/K4 > c``."""
    p2, p1, p0 = (2 * zeta + 1) * w, (2 * zeta + 1) * w**2, w**3
    K2 = p2 - c - delta
    K4 = m * (p1 - K2 * c - K2 * delta - c * delta)
    K3 = m * (p0 - K2 * c * delta) - K4 * c
    bad = (K2 <= 0) | (K3 <= 0) | (K4 <= 0) | (K3 / np.where(K4 > 0, K4, 1.0) <= c)
    return K2, K3, K4, bad


def passive_least_bandwidth(vessel: Vessel, zeta: float = 1.0, T_b: ArrayLike = 1000.0, *,
                            wave_frequency: float | None = None,
                            margin: float = 1.05) -> Array:
    """The least bandwidth per axis (rad/s) that :func:`passive_gains` accepts, times
    ``margin``.

    Per axis, bisection (50 halvings of ``log w`` between 1e-6 and 1e3 rad/s) on
    whether :func:`passive_gains` (with the same ``zeta``, ``T_b`` and wave filter)
    refuses that axis, the other axes held at 1e3 rad/s (accepted on every library
    vessel).  Below it the pole placement's ``K2, K3, K4 > 0``, ``K3/K4 > 1/T_b`` or
    the orderings and strict positive realness fail; the acceptance is taken to be
    monotone in ``w`` above it (the characteristic polynomial's coefficients grow as
    ``w``, ``w^2``, ``w^3``).  The bandwidth rule
    (:func:`shiptrack.io.realistic.observer_block`) raises a noise-rule bandwidth below
    it to it.
    """
    high = 1e3
    lo, hi = np.full(3, math.log(1e-6)), np.full(3, math.log(high))
    for axis in range(3):
        for _ in range(50):
            mid = 0.5 * (lo[axis] + hi[axis])
            w = np.full(3, high)
            w[axis] = math.exp(mid)
            try:
                passive_gains(vessel, w, zeta, T_b, wave_frequency=wave_frequency)
                bad = False
            except PassiveGainError as exc:
                bad = exc.axis == axis
                if not bad:
                    raise
            lo[axis], hi[axis] = (mid, hi[axis]) if bad else (lo[axis], mid)
    return margin * np.exp(hi)


def passive_gains(vessel: Vessel, omega: ArrayLike, zeta: float = 1.0,
                  T_b: ArrayLike = 1000.0, *, wave_frequency: float | None = None,
                  wave_damping: float = 0.1, notch_damping: float = 1.0) -> dict[str, Array]:
    """Gains ``K2`` (1/s), ``K3`` (N/(m s), ...), ``K4`` (N/m, ...) of the passive observer.

    1. Pole placement of the estimation error per axis without the wave filter,
       at rest (``R = I``) with the diagonal ``m``, ``d`` and ``c = 1/T_b``: the
       errors ``eta~' = nu~ - K2 eta~``, ``b~' = -c b~ - K3 eta~``,
       ``m nu~' = -d nu~ + b~ - K4 eta~`` have the characteristic polynomial
       ``(s + K2)(s + c)(s + d/m) + (K4/m)(s + c) + K3/m``, matched to
       ``s^3 + p2 s^2 + p1 s + p0 = (s + w)(s^2 + 2 zeta w s + w^2)``:
       ``K2 = p2 - c - d/m``,  ``K4 = m (p1 - K2 c - K2 d/m - c d/m)``,
       ``K3 = m (p0 - K2 c d/m) - K4 c``.
    2. Without the wave filter, ``K3`` is lowered to ``K4 K2 /``
       :data:`PASSIVE_RATIO_MARGIN` where the placement gives a larger ``K3/K4``
       (it gives ``K3/K4 < K2``, the SPR condition, only for ``d/m < 2 w``
       about, and ``K3/K4 <= K2/2`` for ``d/m <= w``; beyond, the poles move).
    3. With the wave filter (``wave_frequency = w0``), the structure of Fossen
       and Strand (1999): ``K2 = omega_c = max(K2, m_w w0)`` with
       ``m_w =`` :data:`PASSIVE_WAVE_MARGIN`, ``K4`` scaled by the same factor as
       ``K2`` (the mid-band velocity gain ``K4/omega_c`` of the placement kept),
       and ``K3/K4 = min(K3/K4, w0 / m_w)``; the notch gains ``K1`` follow from
       ``omega_c``, ``w0``, ``lam``, ``zeta_n`` (:attr:`PassiveObserver.K1`).

    Every result passes :func:`check_passive_gains` (the orderings and the
    numerical SPR check); a bandwidth for which no gain does raises
    :class:`PassiveGainError` naming ``omega`` (too low for the vessel's
    damping) or the condition.
    """
    w = _axes(omega, "omega")
    T = _axes(T_b, "T_b")
    if not (math.isfinite(zeta) and zeta > 0):
        raise ValueError(f"zeta must be > 0, got {zeta!r}")
    m, d = np.diag(vessel.M), np.diag(vessel.D)
    c, delta = 1.0 / T, d / m
    K2, K3, K4, bad = _placement(m, delta, c, w, zeta)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise PassiveGainError(
            "omega", i, "K2, K3, K4 > 0 and K3/K4 > 1/T_b",
            f"observer bandwidth {w.tolist()} rad/s is too low for this vessel's damping "
            f"(d/m = {delta.round(4).tolist()} 1/s) and T_b = {T.tolist()} s: the passive "
            "observer needs K2, K3, K4 > 0 and K3/K4 > 1/T_b")
    ratio = K3 / K4
    wave = None
    if wave_frequency is None:
        ratio = np.minimum(ratio, K2 / PASSIVE_RATIO_MARGIN)
    else:
        w0 = float(wave_frequency)
        if not (math.isfinite(w0) and w0 > 0):
            raise ValueError(f"wave_frequency must be > 0 rad/s, got {wave_frequency!r}")
        wave = (w0, float(wave_damping), float(notch_damping))
        K2c = np.maximum(K2, PASSIVE_WAVE_MARGIN * w0)
        K4 = K4 * K2c / K2
        K2 = K2c
        ratio = np.minimum(ratio, w0 / PASSIVE_WAVE_MARGIN)
    K3 = ratio * K4
    check_passive_gains(K2, K3, K4, T, wave)
    return {"K2": K2, "K3": K3, "K4": K4}


@dataclass(frozen=True)
class PassiveState:
    """State of :class:`PassiveObserver`: ``x = [xi (6), eta_hat (3), b_hat (3), nu_hat (3)]``.

    ``y`` is the last measurement (heading unwrapped; NaN where it was missing).
    """

    x: Array
    started: bool = False
    n_predicted: int = 0
    y: Array = field(default_factory=lambda: np.full(3, np.nan))


@dataclass(frozen=True, eq=False)
class PassiveObserver:
    """The nonlinear passive observer of Fossen and Strand (1999).

    Source: T. I. Fossen and J. P. Strand, "Passive nonlinear observer design
    for ships using Lyapunov methods: full-scale experiments with a supply
    vessel", Automatica 35(1), 3-16, 1999; also Fossen (2011), *Handbook of
    Marine Craft Hydrodynamics and Motion Control*, sec. 11.4.1:

    ``xi' = A_w xi + K1 y~``  (wave filter, optional)
    ``eta_hat' = R(y_psi) nu_hat + K2 y~``
    ``b_hat' = -T_b^-1 b_hat + K3 y~``
    ``M nu_hat' = -D nu_hat - C(nu_hat) nu_hat + R^T b_hat + tau + R^T K4 y~``
    ``y~ = y - (eta_hat + C_w xi)``  (heading part wrapped)

    with ``R = R(y_psi)`` at the measured heading.  The wave filter, per axis,
    is ``xi_1' = xi_2``, ``xi_2' = -w0^2 xi_1 - 2 lam w0 xi_2``, ``eta_w = xi_2``,
    with the paper's gains ``K1 = [-2 (zeta_n - lam) w_c / w0, 2 w0 (zeta_n - lam)]``
    and ``w_c = K2``.  Two departures from the paper: the model term
    ``-C(nu_hat) nu_hat`` (the paper leaves it out, for station keeping at low
    speed; without it the slowly varying bias cannot absorb the Coriolis force of
    a ship that turns at speed, and the estimate keeps an error of about
    0.1 m/s on the paper's reference; ``coriolis=False`` gives the paper's
    form), and ``K2, K3, K4`` come from pole placement, bounded by Fossen and Strand's
    conditions and checked for strict positive realness (:func:`passive_gains`).

    Discretisation: over each period ``[t_n-1, t_n]`` the ODE is integrated by
    :data:`N_SUB` fixed RK4 substeps with the command held and the measurement
    interpolated linearly between ``y_n-1`` and ``y_n`` (a first-order hold,
    heading unwrapped; ``R`` at the interpolated heading).  Holding ``y_n``
    over the whole period instead would inject ``K2 h eta'`` of false
    innovation (0.3 m at 3 m/s and 10 Hz).  A channel missing at ``t_n`` gives
    ``y~ = 0`` in its rows (prediction only) and, for the heading,
    ``R(psi_hat)``; one missing at ``t_n-1`` but present at ``t_n`` is held at
    ``y_n`` over the period.

    Parameters
    ----------
    vessel : Vessel
        The nominal model (``M``, linear ``D``).
    period : float
        Controller period ``h``, s.
    omega_0 : array_like (3,)
        Observer bandwidth per axis, rad/s.
    zeta : float
        Damping of the placed poles.
    T_b : array_like (3,)
        Bias time constants, s.
    wave_filter : bool
        Estimate and remove first-order wave motion.
    wave_frequency : float
        Wave-filter peak frequency ``w0``, rad/s (``2 pi / waves.tp``).
    wave_damping, notch_damping : float
        ``lam`` and ``zeta_n`` of the wave filter (0.1 and 1.0, the paper's values).
    coriolis : bool
        Include ``-C(nu_hat) nu_hat`` in the model (default; the paper omits it).
    gains : mapping, optional
        ``{"K2": ..., "K3": ..., "K4": ...}`` (each a number or 3 numbers) instead
        of :func:`passive_gains`; refused (:class:`PassiveGainError`, naming the
        gain and the condition) where they break :func:`check_passive_gains`
        with the wave filter as configured.
    """

    vessel: Vessel
    period: float
    omega_0: Array
    zeta: float = 1.0
    T_b: Array = 1000.0
    wave_filter: bool = False
    wave_frequency: float = 0.8
    wave_damping: float = 0.1
    notch_damping: float = 1.0
    coriolis: bool = True
    gains: Any = None

    name = "passive"

    def __post_init__(self) -> None:
        object.__setattr__(self, "period", _period(self.period))
        object.__setattr__(self, "omega_0", _axes(self.omega_0, "omega_0"))
        object.__setattr__(self, "T_b", _axes(self.T_b, "T_b"))
        if not (math.isfinite(self.wave_frequency) and self.wave_frequency > 0):
            raise ValueError(f"wave_frequency must be > 0 rad/s, got {self.wave_frequency!r}")
        if not self.notch_damping > self.wave_damping > 0:
            raise ValueError("the wave filter needs notch_damping > wave_damping > 0")
        wave = self.wave_frequency if self.wave_filter else None
        if self.gains is None:
            gains = passive_gains(self.vessel, self.omega_0, self.zeta, self.T_b,
                                  wave_frequency=wave, wave_damping=self.wave_damping,
                                  notch_damping=self.notch_damping)
        else:
            given = dict(self.gains)
            if set(given) != {"K2", "K3", "K4"}:
                raise ValueError(f"gains must have the keys K2, K3, K4, got {sorted(given)}")
            gains = {k: np.array(_axes(v, k, positive=False)) for k, v in given.items()}
            check_passive_gains(gains["K2"], gains["K3"], gains["K4"], self.T_b,
                                None if wave is None else
                                (wave, self.wave_damping, self.notch_damping))
        for key, value in gains.items():
            value = np.array(value, dtype=float)
            value.setflags(write=False)
            object.__setattr__(self, key, value)

    @property
    def K1(self) -> Array:
        """Wave-filter gains (2, 3): rows for ``xi_1`` and ``xi_2`` of each axis."""
        w0, lam, zn = self.wave_frequency, self.wave_damping, self.notch_damping
        return np.vstack((-2 * (zn - lam) * self.K2 / w0, np.full(3, 2 * w0 * (zn - lam))))

    def initial_state(self) -> PassiveState:
        return PassiveState(x=np.zeros(15))

    def rate(self, x: Array, y: Array, have: Array, tau: Array) -> Array:
        """``x'`` for the measurement ``y`` (rows ``have``) and command ``tau``."""
        xi, eta, b, nu = x[:6], x[6:9], x[9:12], x[12:15]
        xi1, xi2 = xi[:3], xi[3:]
        eta_w = xi2 if self.wave_filter else np.zeros(3)
        yt = _innovation(y, have, eta + eta_w)
        R = rotation(y[2] if have[2] else eta[2])
        out = np.empty(15)
        if self.wave_filter:
            w0, lam = self.wave_frequency, self.wave_damping
            K1 = self.K1
            out[:3] = xi2 + K1[0] * yt
            out[3:6] = -w0**2 * xi1 - 2 * lam * w0 * xi2 + K1[1] * yt
        else:
            out[:6] = 0.0
        out[6:9] = R @ nu + self.K2 * yt
        out[9:12] = -b / self.T_b + self.K3 * yt
        force = -self.vessel.D @ nu + R.T @ b + tau + R.T @ (self.K4 * yt)
        if self.coriolis:
            force = force - coriolis(self.vessel.M, nu) @ nu
        out[12:15] = self.vessel.M_inv @ force
        return out

    def update(self, state: PassiveState, measurement: Measurement, command: ArrayLike,
               t: float) -> tuple[Estimate, PassiveState]:
        y, have = _measured(measurement)
        missing = int(not have.all())
        if not state.started:
            x = np.zeros(15)
            x[6:9] = np.where(have, y, 0.0)
            return (Estimate(eta=x[6:9].copy(), nu=x[12:15].copy(), b=x[9:12].copy()),
                    PassiveState(x, True, missing, y))
        if have[2] and np.isfinite(state.y[2]):
            y[2] = state.y[2] + wrap_angle(y[2] - state.y[2])  # unwrapped against the last
        y0 = np.where(np.isfinite(state.y) & have, state.y, y)  # held where no y_n-1
        tau = np.asarray(command, dtype=float)
        dt = self.period / N_SUB
        dy = y - y0

        def f(s: Array, frac: float) -> Array:  # the measurement at fraction frac of h
            return self.rate(s, y0 + frac * dy, have, tau)

        x = state.x
        for i in range(N_SUB):  # RK4, the measurement interpolated at each stage's time
            a = i / N_SUB
            k1 = f(x, a)
            k2 = f(x + 0.5 * dt * k1, a + 0.5 / N_SUB)
            k3 = f(x + 0.5 * dt * k2, a + 0.5 / N_SUB)
            k4 = f(x + dt * k3, a + 1.0 / N_SUB)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return (Estimate(eta=x[6:9].copy(), nu=x[12:15].copy(), b=x[9:12].copy()),
                PassiveState(x, True, state.n_predicted + missing, y))

    def report(self, state: PassiveState) -> StepReport:
        return _report(state.x[6:9], state.x[12:15], {"n_predicted": state.n_predicted})

    def describe(self) -> dict[str, Any]:
        return {"type": self.name, "omega_0": self.omega_0.tolist(), "zeta": self.zeta,
                "T_b": self.T_b.tolist(), "K2": self.K2.tolist(), "K3": self.K3.tolist(),
                "K4": self.K4.tolist(), "wave_filter": self.wave_filter,
                "wave_frequency": self.wave_frequency, "coriolis": self.coriolis,
                "n_sub": N_SUB}


# -- extended Kalman filter ---------------------------------------------------------------------

#: Bias bandwidth over the EKF's velocity bandwidth (:func:`ekf_bias_std`).
EKF_BIAS_RATIO = 0.5
#: Bias time constant of the EKF's bias model, s: ``inf``, the random walk ``b' = w_b``
#: (a Wiener process, Fossen 2021; the first-order Markov ``b' = -b/T_b + w_b``
#: with a finite ``bias_time`` is the alternative).  At ``T_b = 1000 s`` the estimate of a
#: constant force keeps a steady offset (about 12 % of its horizontal part, at rest on
#: monohull-32m-ocr, ``tests/test_observer_theory.py``); the random walk has none.
EKF_BIAS_TIME = math.inf


def model_jacobian(vessel: Vessel, x: ArrayLike, T_b: ArrayLike | None = None) -> Array:
    """``A = df/dx`` of :meth:`ExtendedKalmanFilter.f`: (6, 6) for ``[eta, nu]``, (9, 9) with ``b``.

    ``f = [R(psi) nu, M^-1 (tau - C(nu) nu - D nu + R(psi)^T b), -T_b^-1 b]``.
    ``d(R nu)/dpsi = R S(1) nu``; with ``p = (M nu)_{1,2}``,
    ``C(nu) nu = [-p2 r, p1 r, p2 u - p1 v]`` (:func:`shiptrack.model.dynamics.coriolis`);
    ``d(R^T b)/dpsi = -S(1) R^T b``, ``d(R^T b)/db = R^T``; ``tau`` enters
    additively and drops out.  A 9-vector ``x`` is ``[eta, nu, b]``; ``T_b``
    (3, s; ``inf``: a random walk) its bias time constants.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    psi, nu = x[2], x[3:6]
    u, v, r = nu
    M = vessel.M
    p1, p2 = M[0] @ nu, M[1] @ nu
    R = rotation(psi)
    S1 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    A = np.zeros((n, n))
    A[:3, 2] = R @ S1 @ nu
    A[:3, 3:6] = R
    dC = np.empty((3, 3))
    dC[0] = -r * M[1] - p2 * np.array([0.0, 0.0, 1.0])
    dC[1] = r * M[0] + p1 * np.array([0.0, 0.0, 1.0])
    dC[2] = u * M[1] - v * M[0] + np.array([p2, -p1, 0.0])
    A[3:6, 3:6] = -vessel.M_inv @ (dC + vessel.D)
    if n == 9:
        b = x[6:9]
        A[3:6, 2] = vessel.M_inv @ (-S1 @ R.T @ b)
        A[3:6, 6:9] = vessel.M_inv @ R.T
        T = np.broadcast_to(np.inf if T_b is None else np.asarray(T_b, dtype=float), (3,))
        A[6:9, 6:9] = np.diag(-1.0 / T)
    elif n != 6:
        raise ValueError(f"x must have 6 or 9 entries, got {n}")
    return A


#: Largest ``dt * rho(M^-1 D)`` of one EKF prediction substep (:func:`ekf_substeps`).
EKF_STEP_RATE = 0.25


def ekf_substeps(vessel: Vessel, period: float) -> int:
    """RK4 substeps of the EKF's prediction per period: the least ``n >= 1`` with
    ``(period / n) rho(M^-1 D) <= EKF_STEP_RATE``.

    ``rho(M^-1 D)`` (1/s, the spectral radius) is the fastest rate of the
    linearised velocity dynamics at rest.  At ``z = dt rho <= 0.25`` one RK4 step
    of the state and the fourth-order series ``sum (dt A)^k / k!`` of its
    transition matrix have a local relative truncation error of about
    ``z^5 / 120 <= 8e-6`` (the first neglected term of ``exp(dt A)``), far below
    the correction a measurement makes.  Every built-in scenario (period 0.1 s,
    ``rho`` 0.09-1.04 1/s) gets one substep.
    """
    h = _period(period)
    A = np.asarray(vessel.M_inv, dtype=float) @ np.asarray(vessel.D, dtype=float)
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    return max(1, math.ceil(h * rho / EKF_STEP_RATE - 1e-12))


def ekf_process_std(position_std: float, heading_std: float, period: float,
                    bandwidth: ArrayLike) -> Array:
    """Velocity random-walk intensities (m/s/sqrt(s), ..., rad/s/sqrt(s)) for a bandwidth.

    For a double integrator ``x'' = w`` (white, intensity ``q``) measured as
    ``y = x + v`` (white, intensity ``r``), the steady-state Kalman filter's
    error poles have ``omega_n = (q / r)^(1/4)`` and damping ``1/sqrt(2)``.  A
    sampled measurement of std ``sigma`` at period ``h`` is ``r = sigma^2 h``,
    so ``q = sigma^2 h omega^4`` and the std is ``sigma sqrt(h) omega^2``.
    """
    w = _axes(bandwidth, "bandwidth")
    sigma = np.array([position_std, position_std, heading_std], dtype=float)
    return sigma * math.sqrt(_period(period)) * w**2


def ekf_bias_std(vessel: Vessel, position_std: float, heading_std: float, period: float,
                 bandwidth: ArrayLike, ratio: float = EKF_BIAS_RATIO) -> Array:
    """Bias random-walk intensities (N/sqrt(s), N/sqrt(s), N m/sqrt(s)) for a bandwidth.

    The bias enters as a force, ``m x''' = b'`` per axis (diagonal ``m = M_ii``):
    for a triple integrator ``x''' = w/m`` (white ``w``, intensity ``q_b``)
    measured as ``y = x + v`` (intensity ``r = sigma^2 h``), the steady-state
    Kalman filter's error poles are the third-order Butterworth pattern of
    radius ``(q_b / (m^2 r))^(1/6)``.  Setting it to ``ratio * omega``
    (:data:`EKF_BIAS_RATIO`, so the bias mode is slower than the velocity's):
    ``q_b = m^2 sigma^2 h (ratio omega)^6``, std ``m sigma sqrt(h) (ratio omega)^3``.
    """
    w = _axes(bandwidth, "bandwidth") * float(ratio)
    sigma = np.array([position_std, position_std, heading_std], dtype=float)
    return np.diag(vessel.M) * sigma * math.sqrt(_period(period)) * w**3


@dataclass(frozen=True)
class EkfState:
    """State of :class:`ExtendedKalmanFilter`: ``x = [eta, nu, b]`` (9) and its covariance ``P``."""

    x: Array
    P: Array
    started: bool = False
    n_predicted: int = 0


@dataclass(frozen=True, eq=False)
class ExtendedKalmanFilter:
    """Discrete extended Kalman filter on the 3-DOF model with earth-fixed bias, GNSS and compass.

    Source: the EKF for ships of Fossen (2021), *Handbook of Marine Craft
    Hydrodynamics and Motion Control*, 2nd ed., ch. 13 (the discrete-time EKF),
    on his control plant model without the wave states:

    ``eta' = R(psi) nu``,
    ``M nu' = tau - C(nu) nu - D nu + R(psi)^T b + w_nu``,
    ``b' = -T_b^-1 b + w_b``  (earth-fixed bias: current, wind, mean wave drift),

    with measurement ``y = [x, y, psi] + v``.  The bias is earth-fixed, so a
    constant current or wind force stays constant while the ship turns; by
    default a random walk (``T_b = inf``, :data:`EKF_BIAS_TIME`), with a finite
    ``bias_time`` Fossen's first-order Markov model.

    Discretisation: Fossen (2021, ch. 13, the discrete-time EKF) predicts with
    Euler, ``x_k+1^- = x_k + h f(x_k, u_k)``, ``Phi_k = I + h A_k``, ``Q_d = h Q``;
    here with fourth-order steps.  Over each period ``h``, with ``n = n_sub``
    substeps of ``dt = h / n`` and the command held: ``x`` by ``n`` RK4 steps;
    ``P <- F P F^T + Q``, ``F`` the product over the substeps of
    ``I + dtA + (dtA)^2/2 + (dtA)^3/6 + (dtA)^4/24`` (RK4 applied to the
    linearisation, so ``F`` is the Jacobian of the RK4 step of a linear model;
    ``A`` from :func:`model_jacobian` at each substep's start);
    ``Q = h diag(0, 0, 0, process_std^2, bias_std^2)`` (Fossen's ``Q_d = h Q``).
    ``n_sub`` defaults to :func:`ekf_substeps`: one substep on every built-in
    scenario.  Until issue 22 it was :data:`N_SUB` = 10, whose ten 9 x 9 series
    per tick made the compiled real-time step cost 19 us (``docs/fmi.md``).
    With ``A`` frozen over the period, one substep's ``F`` is ``exp(hA)`` to the
    series' truncation ``(h ||A||)^5 / 120`` and ``F P F^T + hQ`` is Van Loan's
    exact discrete covariance to first order in ``h`` in its noise term
    (``tests/test_ekf_discretisation.py``, CyberShip II at 0.1 s,
    ``h ||A|| <= 0.13``: within 1.0e-5 of ``max |P|``, the transition's part
    1.9e-9).  On ``realistic-cybership2`` (EKF + PD, 60 s) the estimate moves by at
    most 0.11 mm from ten substeps' and its RMS error is at or below theirs in every
    state.
    Correction with the rows that arrived (Joseph form), the heading innovation
    wrapped.  First call: ``x = [y, 0, 0]``,
    ``P = diag(sigma_y^2, initial_velocity_std^2, initial_bias_std^2)``.

    Parameters
    ----------
    vessel : Vessel
    period : float
        s.
    position_std, heading_std : float
        Measurement std the filter assumes, m and rad (> 0).
    process_std : array_like (3,)
        Velocity random-walk intensity, m/s/sqrt(s), m/s/sqrt(s), rad/s/sqrt(s)
        (:func:`ekf_process_std` from a bandwidth).
    initial_velocity_std : array_like (3,)
        m/s, m/s, rad/s.
    bias_std : array_like (3,), optional
        Bias random-walk intensity, N/sqrt(s), N/sqrt(s), N m/sqrt(s); default
        :func:`ekf_bias_std` at the velocity bandwidth that ``process_std``
        stands for (``(process_std / (sigma sqrt(h)))^(1/2)``).
    bias_time : array_like (3,)
        ``T_b``, s (> 0; ``inf``: random walk).
    initial_bias_std : array_like (3,), optional
        N, N, N m; default ``M_ii`` times 0.1 m/s^2, 0.1 m/s^2, 0.01 rad/s^2.
    n_sub : int, optional
        Prediction substeps per period (>= 1); default :func:`ekf_substeps`.
    """

    vessel: Vessel
    period: float
    position_std: float
    heading_std: float
    process_std: Array
    initial_velocity_std: Array = (1.0, 1.0, 0.1)
    bias_std: Array | None = None
    bias_time: Array = EKF_BIAS_TIME
    initial_bias_std: Array | None = None
    n_sub: int | None = None

    name = "ekf"

    def __post_init__(self) -> None:
        object.__setattr__(self, "period", _period(self.period))
        for key in ("position_std", "heading_std"):
            value = float(getattr(self, key))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, key, value)
        object.__setattr__(self, "process_std", _axes(self.process_std, "process_std"))
        object.__setattr__(self, "initial_velocity_std",
                           _axes(self.initial_velocity_std, "initial_velocity_std"))
        if self.bias_std is None:
            sigma = np.array([self.position_std, self.position_std, self.heading_std])
            omega = np.sqrt(self.process_std / (sigma * math.sqrt(self.period)))
            bias = ekf_bias_std(self.vessel, self.position_std, self.heading_std,
                                self.period, omega)
        else:
            bias = self.bias_std
        object.__setattr__(self, "bias_std", _axes(bias, "bias_std"))
        T = np.array(self.bias_time, dtype=float).reshape(-1)
        T = np.repeat(T, 3) if T.size == 1 else T
        if T.shape != (3,) or np.any(np.isnan(T)) or np.any(T <= 0):
            raise ValueError(f"bias_time must be a number or 3 numbers > 0 s (inf: a random "
                             f"walk), got {self.bias_time!r}")
        T.setflags(write=False)
        object.__setattr__(self, "bias_time", T)
        ibs = (np.diag(self.vessel.M) * np.array([0.1, 0.1, 0.01])
               if self.initial_bias_std is None else self.initial_bias_std)
        object.__setattr__(self, "initial_bias_std", _axes(ibs, "initial_bias_std"))
        n_sub = ekf_substeps(self.vessel, self.period) if self.n_sub is None else self.n_sub
        if isinstance(n_sub, bool) or not float(n_sub).is_integer() or n_sub < 1:
            raise ValueError("n_sub must be an integer >= 1 (prediction substeps per "
                             f"period), got {self.n_sub!r}")
        object.__setattr__(self, "n_sub", int(n_sub))

    def f(self, x: Array, tau: Array) -> Array:
        """``x' = [R(psi) nu, M^-1 (tau - C(nu) nu - D nu + R(psi)^T b), -T_b^-1 b]``."""
        nu, b = x[3:6], x[6:9]
        M = self.vessel.M
        R = rotation(x[2])
        acc = self.vessel.M_inv @ (tau - coriolis(M, nu) @ nu - self.vessel.D @ nu + R.T @ b)
        return np.concatenate((R @ nu, acc, -b / self.bias_time))

    def jacobian(self, x: Array) -> Array:
        """``df/dx`` (9, 9) at ``x`` (:func:`model_jacobian`)."""
        return model_jacobian(self.vessel, x, self.bias_time)

    def predict(self, x: Array, P: Array, tau: Array) -> tuple[Array, Array]:
        """``(x, P)`` one period on, command ``tau`` held."""
        dt = self.period / self.n_sub
        F = np.eye(9)
        eye = np.eye(9)
        for _ in range(self.n_sub):
            hA = dt * self.jacobian(x)
            hA2 = hA @ hA
            F = (eye + hA + hA2 / 2 + hA2 @ hA / 6 + hA2 @ hA2 / 24) @ F
            x = _rk4(lambda s: self.f(s, tau), x, dt, 1)
        Q = np.diag(self.period * np.concatenate((np.zeros(3), self.process_std**2,
                                                  self.bias_std**2)))
        return x, F @ P @ F.T + Q

    def correct(self, x: Array, P: Array, y: Array, have: Array) -> tuple[Array, Array]:
        """Kalman update with the measured rows ``have`` of ``[x, y, psi]``."""
        rows = np.flatnonzero(have)
        if rows.size == 0:
            return x, P
        n = x.size
        H = np.zeros((rows.size, n))
        H[np.arange(rows.size), rows] = 1.0
        sig = np.array([self.position_std, self.position_std, self.heading_std])[rows]
        Rm = np.diag(sig**2)
        innov = _innovation(y, have, x[:3])[rows]
        S = H @ P @ H.T + Rm
        K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S, P symmetric)
        I_KH = np.eye(n) - K @ H
        P = I_KH @ P @ I_KH.T + K @ Rm @ K.T
        return x + K @ innov, 0.5 * (P + P.T)

    def initial_state(self) -> EkfState:
        return EkfState(x=np.zeros(9), P=np.eye(9))

    def update(self, state: EkfState, measurement: Measurement, command: ArrayLike,
               t: float) -> tuple[Estimate, EkfState]:
        y, have = _measured(measurement)
        missing = int(not have.all())
        if not state.started:
            x = np.zeros(9)
            x[:3] = np.where(have, y, 0.0)
            var = np.array([self.position_std, self.position_std, self.heading_std]) ** 2
            P = np.diag(np.concatenate((np.where(have, var, 1e6), self.initial_velocity_std**2,
                                        self.initial_bias_std**2)))
        else:
            x, P = self.predict(state.x, state.P, np.asarray(command, dtype=float))
            x, P = self.correct(x, P, y, have)
        new = EkfState(x, P, True, state.n_predicted + missing)
        return Estimate(eta=x[:3].copy(), nu=x[3:6].copy(), b=x[6:9].copy()), new

    def report(self, state: EkfState) -> StepReport:
        return _report(state.x[:3], state.x[3:6], {"n_predicted": state.n_predicted})

    def describe(self) -> dict[str, Any]:
        return {"type": self.name, "position_std": self.position_std,
                "heading_std": self.heading_std, "process_std": self.process_std.tolist(),
                "bias_std": self.bias_std.tolist(),
                "bias_time": [None if math.isinf(t) else float(t) for t in self.bias_time],
                "states": ["x", "y", "psi", "u", "v", "r", "b_x", "b_y", "b_psi"],
                "n_sub": self.n_sub}


# -- dirty derivative ---------------------------------------------------------------------------


@dataclass(frozen=True)
class HighGainState:
    """State of :class:`HighGainObserver`: low-pass ``p``, last pose ``y``, its rate ``eta_dot``."""

    p: Array
    y: Array
    eta_dot: Array
    started: bool = False
    n_predicted: int = 0


@dataclass(frozen=True, eq=False)
class HighGainObserver:
    """The naive reference: the measured pose and its dirty derivative.

    ``eta_hat`` is the measured pose (heading unwrapped against the previous
    one) and ``nu_hat = R(psi)^T eta_dot_hat`` with ``eta_dot_hat`` the measured
    pose through ``s omega / (s + omega)`` per axis, i.e. ``omega (y - p)`` with
    the low-pass ``p' = omega (y - p)`` (Khalil, *Nonlinear Systems*, 2002,
    sec. 14.5, in its first-order, dirty-derivative form).

    Discretisation: exact for a first-order hold of the samples (``y`` linear
    between ``y_n-1`` and ``y_n``): with ``a = exp(-omega h)``,

    ``p_n = a p_n-1 + (1 - a) y_n-1 + (y_n - y_n-1) (1 - (1 - a)/(omega h))``,

    ``eta_dot_n = omega (y_n - p_n)`` (a ramp's rate exactly, once settled).  A
    missing channel is predicted, ``y_n = y_n-1 + h eta_dot_n-1``.

    Parameters
    ----------
    period : float
        s.
    omega : array_like (3,)
        Filter bandwidth per axis, rad/s.
    """

    period: float
    omega: Array

    name = "high-gain"

    def __post_init__(self) -> None:
        object.__setattr__(self, "period", _period(self.period))
        object.__setattr__(self, "omega", _axes(self.omega, "omega"))

    def initial_state(self) -> HighGainState:
        z = np.zeros(3)
        return HighGainState(z, z, z)

    def update(self, state: HighGainState, measurement: Measurement, command: ArrayLike,
               t: float) -> tuple[Estimate, HighGainState]:
        y_meas, have = _measured(measurement)
        missing = int(not have.all())
        h, w = self.period, self.omega
        if not state.started:
            y = np.where(have, y_meas, 0.0)
            new = HighGainState(y.copy(), y, np.zeros(3), True, missing)
        else:
            pred = state.y + h * state.eta_dot
            y = np.where(have, y_meas, pred)
            if have[2]:
                y[2] = state.y[2] + wrap_angle(y_meas[2] - state.y[2])
            a = np.exp(-w * h)
            p = a * state.p + (1 - a) * state.y + (y - state.y) * (1 - (1 - a) / (w * h))
            new = HighGainState(p, y, w * (y - p), True, state.n_predicted + missing)
        nu = rotation(new.y[2]).T @ new.eta_dot
        return Estimate(eta=new.y.copy(), nu=nu), new

    def report(self, state: HighGainState) -> StepReport:
        nu = rotation(state.y[2]).T @ state.eta_dot
        return _report(state.y, nu, {"n_predicted": state.n_predicted})

    def describe(self) -> dict[str, Any]:
        return {"type": self.name, "omega": self.omega.tolist(), "period": self.period}


#: The observers by their ``observer.type`` name.
OBSERVERS: dict[str, type] = {"passive": PassiveObserver, "ekf": ExtendedKalmanFilter,
                              "high-gain": HighGainObserver}
