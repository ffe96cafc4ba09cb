"""Sea state: current, wind, first-order waves with mean drift, and the paper's random force.

Everything is SI and radians.  Directions are earth-frame angles (rad,
measured like ``psi`` from the x axis towards y) of where the water, air or
waves are *going to*.  Every random component is a frozen parameter object
with its own seed; :meth:`Environment.realise` draws one realisation, a pure
function of the parameters and ``t_final``, whose :meth:`force` and
:meth:`current` are then deterministic functions of time and state.

Sources
-------
* Current: Fossen (2011), *Handbook of Marine Craft Hydrodynamics and Motion
  Control*, Wiley, ch. 8 ("ocean current forces and moments"): the speed is a
  first-order Gauss-Markov process ``V_c' + V_c / T = w`` kept in
  ``[0, inf)``; the current enters through the relative velocity in the
  damping (:mod:`shiptrack.model.plant`).  Here discretised exactly on a grid:
  ``x_k+1 = phi x_k + sigma sqrt(1 - phi^2) n_k``, ``phi = exp(-dt / T)``,
  so ``sigma`` is the stationary standard deviation; linear in between.
* Wind gusts: the NPD / Frøya spectrum of NORSOK N-003 and DNV-RP-C205
  (2010/2019, sec. 2.3), for the 1-hour mean speed ``U0`` at 10 m:
  ``S(f) = 320 (U0/10)^2 (z/10)^0.45 / (1 + f~^n)^(5/(3n))`` m^2/s^2/Hz,
  ``f~ = 172 f (z/10)^(2/3) (U0/10)^(-3/4)``, ``n = 0.468``.  Wind loads use
  the ship-at-rest coefficient model of Fossen (2021, 2nd ed., sec. 10.1):
  ``X = -c_x cos(g) q A_F``, ``Y = -c_y sin(g) q A_L``,
  ``N = -c_n sin(2g) q A_L L_oa``, ``q = rho_a V_rw^2 / 2``, with ``g`` the
  angle the apparent wind comes *from*, relative to the bow (0: head wind).
  Fossen's typical ranges: ``c_x`` 0.50-0.90, ``c_y`` 0.70-0.95, ``c_n``
  0.05-0.20.
* Waves: JONSWAP of DNV-RP-C205 (sec. 3.5.5; also ITTC 1984 / Hasselmann et
  al. 1973): ``S(w) = A_g S_PM(w) g^exp(-(w - w_p)^2 / (2 s^2 w_p^2))``,
  ``S_PM = 5/16 Hs^2 w_p^4 w^-5 exp(-5/4 (w/w_p)^-4)``, ``A_g = 1 - 0.287 ln g``,
  ``s = 0.07`` (``w <= w_p``) or ``0.09``; ``g`` from DNV's rule
  (:func:`dnv_peak_enhancement`) unless given.  Realised as a sum of
  ``n_components`` long-crested cosines with seeded phases and seeded
  frequencies inside equal bins, amplitudes ``sqrt(2 S(w_j) dw)``.
  First-order forces: the Froude-Krylov force of the incident wave on a
  wall-sided box of the ship's length, beam and draft (deep water,
  diffraction neglected; e.g. Newman 1977, *Marine Hydrodynamics*, ch. 6;
  Faltinsen 1990, *Sea Loads on Ships and Offshore Structures*, ch. 3), in
  closed form (:func:`box_froude_krylov`).  Mean drift: the wall-reflection
  formula ``F = 1/2 rho g a^2 R^2 W`` along the wave direction (Faltinsen
  1990, ch. 5), projected width ``W = L |sin chi| + B |cos chi|``, reflected
  energy ``R^2 = 1 - exp(-2 k T)`` (Wiegel 1960 power transmission under a
  barrier), summed over components.  Both are engineering approximations:
  use a vessel's RAOs and QTFs where you have them.
* Random force: :class:`shiptrack.world.disturbance.RandomHeldForce`, the paper's
  bounded zero-mean force (Figure 2), reused as is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.dynamics import rotation
from shiptrack.world.disturbance import RandomHeldForce

__all__ = [
    "ConstantCurrent",
    "GaussMarkovCurrent",
    "CurrentRealisation",
    "npd_wind_spectrum",
    "WindCoefficients",
    "Wind",
    "WindRealisation",
    "wind_force",
    "jonswap",
    "pierson_moskowitz",
    "dnv_peak_enhancement",
    "HullBox",
    "Waves",
    "WaveRealisation",
    "box_froude_krylov",
    "wave_force",
    "drift_force",
    "Environment",
    "EnvironmentRealisation",
    "RHO_WATER",
    "RHO_AIR",
    "GRAVITY",
]

Array = NDArray[np.float64]
RHO_WATER = 1025.0  # kg/m^3, sea water
RHO_AIR = 1.226  # kg/m^3, at 15 C
GRAVITY = 9.81  # m/s^2


def _finite(value: float, name: str, *, low: float | None = None, strict: bool = False) -> None:
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if strict else value >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise ValueError(f"{name} must be a finite number{bound}, got {value!r}")


def _seed(seed: int) -> None:
    if not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")


def _unit(direction: float) -> Array:
    return np.array([math.cos(direction), math.sin(direction)])


# -- current -------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CurrentRealisation:
    """Earth-frame current speed and direction on a grid, linear in between."""

    times: Array
    speed: Array
    direction: Array

    def velocity(self, t: float) -> Array:
        """``[V_x, V_y]`` at ``t`` (m/s)."""
        if self.times.size == 1:
            return self.speed[0] * _unit(self.direction[0])
        s = np.interp(t, self.times, self.speed)
        d = np.interp(t, self.times, self.direction)
        return s * np.array([math.cos(d), math.sin(d)])


@dataclass(frozen=True)
class ConstantCurrent:
    """A uniform, constant current.

    Parameters
    ----------
    speed : float
        m/s (>= 0).
    direction : float
        Direction the water flows towards, rad (earth frame).
    """

    speed: float = 0.0
    direction: float = 0.0

    def __post_init__(self) -> None:
        _finite(self.speed, "speed", low=0.0)
        _finite(self.direction, "direction")

    def realise(self, t_final: float) -> CurrentRealisation:
        return CurrentRealisation(
            np.array([0.0]), np.array([self.speed]), np.array([self.direction])
        )


@dataclass(frozen=True)
class GaussMarkovCurrent:
    """Slowly varying current: speed and direction as first-order Gauss-Markov processes.

    Parameters
    ----------
    mean_speed : float
        m/s (>= 0).
    direction : float
        Mean direction the water flows towards, rad.
    speed_std : float
        Stationary standard deviation of the speed, m/s (>= 0).
    time_constant : float
        Correlation time of the speed, s (> 0).
    direction_std : float
        Stationary standard deviation of the direction, rad (>= 0).
    direction_time_constant : float
        Correlation time of the direction, s (> 0).
    dt : float
        Grid spacing of the realisation, s (> 0); should be << the time constants.
    seed : int
        Seed (>= 0).
    """

    mean_speed: float = 0.5
    direction: float = 0.0
    speed_std: float = 0.05
    time_constant: float = 300.0
    direction_std: float = 0.0
    direction_time_constant: float = 600.0
    dt: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        _finite(self.mean_speed, "mean_speed", low=0.0)
        _finite(self.direction, "direction")
        _finite(self.speed_std, "speed_std", low=0.0)
        _finite(self.direction_std, "direction_std", low=0.0)
        for name in ("time_constant", "direction_time_constant", "dt"):
            _finite(getattr(self, name), name, low=0.0, strict=True)
        _seed(self.seed)

    @staticmethod
    def _ar1(rng: np.random.Generator, n: int, dt: float, tc: float, std: float) -> Array:
        phi = math.exp(-dt / tc)
        w = rng.standard_normal(n)
        x = np.empty(n)
        x[0] = std * w[0]  # stationary start
        q = std * math.sqrt(1.0 - phi * phi)
        for k in range(1, n):
            x[k] = phi * x[k - 1] + q * w[k]
        return x

    def realise(self, t_final: float) -> CurrentRealisation:
        n = math.ceil(t_final / self.dt) + 2
        times = np.arange(n) * self.dt
        s_ss, d_ss = np.random.SeedSequence(self.seed).spawn(2)
        speed = self.mean_speed + self._ar1(
            np.random.Generator(np.random.PCG64(s_ss)), n, self.dt, self.time_constant,
            self.speed_std)
        direction = self.direction + self._ar1(
            np.random.Generator(np.random.PCG64(d_ss)), n, self.dt,
            self.direction_time_constant, self.direction_std)
        return CurrentRealisation(times, np.maximum(speed, 0.0), direction)


# -- wind ----------------------------------------------------------------------------


def npd_wind_spectrum(f: ArrayLike, mean_speed: float, height: float = 10.0) -> Array:
    """NPD (Frøya) gust spectrum ``S(f)``, m^2/s^2/Hz, of NORSOK N-003 / DNV-RP-C205.

    ``f`` in Hz; ``mean_speed`` is the 1-hour mean at 10 m (m/s); ``height`` in m.
    """
    f = np.asarray(f, dtype=float)
    u = mean_speed / 10.0
    zr = height / 10.0
    n = 0.468
    ft = 172.0 * f * zr ** (2.0 / 3.0) * u ** -0.75 if mean_speed > 0 else np.inf * f
    with np.errstate(invalid="ignore", over="ignore"):
        s = 320.0 * u * u * zr**0.45 / (1.0 + ft**n) ** (5.0 / (3.0 * n))
    return np.nan_to_num(s, nan=0.0)


@dataclass(frozen=True)
class WindCoefficients:
    """Per-vessel wind-load parameters (Fossen 2021, sec. 10.1, ship-at-rest model).

    Parameters
    ----------
    frontal_area : float
        Projected frontal area above water ``A_F``, m^2.
    lateral_area : float
        Projected lateral area above water ``A_L``, m^2.
    length : float
        Length overall ``L_oa``, m.
    cx, cy, cn : float
        Non-dimensional coefficients (typical 0.5-0.9, 0.7-0.95, 0.05-0.2).
    rho_air : float
        Air density, kg/m^3.
    """

    frontal_area: float
    lateral_area: float
    length: float
    cx: float = 0.7
    cy: float = 0.825
    cn: float = 0.125
    rho_air: float = RHO_AIR

    def __post_init__(self) -> None:
        for name in ("frontal_area", "lateral_area", "length", "rho_air"):
            _finite(getattr(self, name), name, low=0.0, strict=True)
        for name in ("cx", "cy", "cn"):
            _finite(getattr(self, name), name, low=0.0)


def wind_force(coeff: WindCoefficients, psi: float, nu: ArrayLike, wind: ArrayLike) -> Array:
    """Body-frame wind force ``[X, Y, N]`` (N, N, N m) on a ship with velocity ``nu``.

    ``wind`` is the earth-frame air velocity ``[W_x, W_y]`` (m/s).  Uses the
    apparent wind (air velocity relative to the ship).
    """
    nu = np.asarray(nu, dtype=float)
    w = rotation(psi).T @ np.array([wind[0], wind[1], 0.0])
    a_u, a_v = w[0] - nu[0], w[1] - nu[1]
    q = 0.5 * coeff.rho_air * (a_u * a_u + a_v * a_v)
    gamma = math.atan2(-a_v, -a_u)
    return np.array([
        -coeff.cx * math.cos(gamma) * q * coeff.frontal_area,
        -coeff.cy * math.sin(gamma) * q * coeff.lateral_area,
        -coeff.cn * math.sin(2 * gamma) * q * coeff.lateral_area * coeff.length,
    ])


@dataclass(frozen=True, eq=False)
class WindRealisation:
    """Mean wind plus a sum of gust cosines ``U(t) = U0 + sum a_i cos(2 pi f_i t + p_i)``."""

    mean_speed: float
    direction: float
    frequency: Array
    amplitude: Array
    phase: Array

    def speed(self, t: float) -> float:
        """Wind speed at ``t``, m/s (gusts along the mean direction)."""
        return self.mean_speed + float(
            self.amplitude @ np.cos(2 * np.pi * self.frequency * t + self.phase)
        )

    def velocity(self, t: float) -> Array:
        """Earth-frame air velocity ``[W_x, W_y]`` at ``t``, m/s."""
        return self.speed(t) * _unit(self.direction)


@dataclass(frozen=True)
class Wind:
    """Mean wind with NPD (Frøya) gusts.

    Parameters
    ----------
    mean_speed : float
        1-hour mean speed at 10 m, m/s (>= 0).
    direction : float
        Direction the wind blows towards, rad (earth frame).
    gusts : bool
        Add gusts from :func:`npd_wind_spectrum` (else a steady wind).
    height : float
        Reference height of the wind load, m (> 0).
    n_components : int
        Number of gust cosines (>= 1).
    f_min, f_max : float
        Frequency band of the gusts, Hz (0 < f_min < f_max).  Gusts slower than
        ``f_min`` are part of the mean.
    seed : int
        Seed (>= 0).
    """

    mean_speed: float = 10.0
    direction: float = 0.0
    gusts: bool = True
    height: float = 10.0
    n_components: int = 200
    f_min: float = 1.0 / 600.0
    f_max: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        _finite(self.mean_speed, "mean_speed", low=0.0)
        _finite(self.direction, "direction")
        _finite(self.height, "height", low=0.0, strict=True)
        _finite(self.f_min, "f_min", low=0.0, strict=True)
        _finite(self.f_max, "f_max", low=self.f_min, strict=True)
        if not (isinstance(self.n_components, int) and self.n_components >= 1):
            raise ValueError(f"n_components must be an integer >= 1, got {self.n_components!r}")
        _seed(self.seed)

    def band_edges(self) -> Array:
        """Log-spaced bin edges of the gust components, Hz."""
        return np.geomspace(self.f_min, self.f_max, self.n_components + 1)

    def realise(self, t_final: float = 0.0) -> WindRealisation:
        if not self.gusts or self.mean_speed == 0:
            z = np.zeros(0)
            return WindRealisation(self.mean_speed, self.direction, z, z, z)
        rng = np.random.Generator(np.random.PCG64(self.seed))
        edges = self.band_edges()
        df = np.diff(edges)
        f = edges[:-1] + rng.random(self.n_components) * df
        amp = np.sqrt(2.0 * npd_wind_spectrum(f, self.mean_speed, self.height) * df)
        phase = rng.uniform(0.0, 2 * np.pi, self.n_components)
        return WindRealisation(self.mean_speed, self.direction, f, amp, phase)


# -- waves ---------------------------------------------------------------------------


def pierson_moskowitz(omega: ArrayLike, hs: float, tp: float) -> Array:
    """Pierson-Moskowitz spectrum ``S_PM(w)`` (m^2 s/rad), DNV-RP-C205 sec. 3.5.5."""
    w = np.asarray(omega, dtype=float)
    wp = 2 * np.pi / tp
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        s = 5.0 / 16.0 * hs * hs * wp**4 * w**-5.0 * np.exp(-1.25 * (w / wp) ** -4.0)
    return np.where(w > 0, np.nan_to_num(s, nan=0.0, posinf=0.0), 0.0)


def jonswap(omega: ArrayLike, hs: float, tp: float, gamma: float | None = None) -> Array:
    """JONSWAP spectrum ``S_J(w)`` (m^2 s/rad) of DNV-RP-C205 sec. 3.5.5.

    ``omega`` in rad/s, ``hs`` significant wave height (m), ``tp`` peak period
    (s), ``gamma`` peak-enhancement factor (``None``: :func:`dnv_peak_enhancement`).
    The normalising factor ``A_g = 1 - 0.287 ln g`` makes ``int S dw ~ Hs^2/16``.
    """
    if gamma is None:
        gamma = dnv_peak_enhancement(hs, tp)
    w = np.asarray(omega, dtype=float)
    wp = 2 * np.pi / tp
    sigma = np.where(w <= wp, 0.07, 0.09)
    peak = gamma ** np.exp(-0.5 * ((w - wp) / (sigma * wp)) ** 2)
    return (1.0 - 0.287 * math.log(gamma)) * pierson_moskowitz(w, hs, tp) * peak


def dnv_peak_enhancement(hs: float, tp: float) -> float:
    """DNV-RP-C205's ``gamma``: 5 for ``Tp/sqrt(Hs) <= 3.6``, 1 for ``>= 5``,
    ``exp(5.75 - 1.15 Tp/sqrt(Hs))`` in between."""
    r = tp / math.sqrt(hs)
    if r <= 3.6:
        return 5.0
    if r >= 5.0:
        return 1.0
    return math.exp(5.75 - 1.15 * r)


@dataclass(frozen=True)
class HullBox:
    """Wall-sided box standing in for the underwater hull (wave loads).

    Parameters
    ----------
    length, beam, draft : float
        m (> 0).
    rho : float
        Water density, kg/m^3.
    g : float
        Gravity, m/s^2.
    """

    length: float
    beam: float
    draft: float
    rho: float = RHO_WATER
    g: float = GRAVITY

    def __post_init__(self) -> None:
        for name in ("length", "beam", "draft", "rho", "g"):
            _finite(getattr(self, name), name, low=0.0, strict=True)


def _sine_moment(q: Array, L: float) -> Array:
    """``G(q) = int_{-L/2}^{L/2} x sin(q x) dx``, with its series near ``q = 0``."""
    q = np.asarray(q, dtype=float)
    x = q * L / 2
    small = np.abs(x) < 1e-3
    qs = np.where(small, 1.0, q)
    exact = 2 * np.sin(x) / (qs * qs) - L * np.cos(x) / qs
    return np.where(small, q * L**3 / 12 - q**3 * L**5 / 480, exact)


def box_froude_krylov(hull: HullBox, k: ArrayLike, chi: ArrayLike) -> Array:
    """Complex Froude-Krylov force per unit wave amplitude on a box, body frame.

    For an incident wave ``zeta = Re{a exp(i(w t + p - k . x))}`` travelling at
    ``chi`` relative to the bow (0: following sea, pi: head sea), the force is
    ``Re{a F exp(i(w t + p - k . x_ship))}`` with ``F`` (shape (..., 3), N/m,
    N/m, N m/m):

    ``X = 2 i rho g Z I_B(k sin chi) sin(k cos chi L/2)``,
    ``Y = 2 i rho g Z I_L(k cos chi) sin(k sin chi B/2)``,
    ``N = 2 rho g Z [G_L(k cos chi) sin(k sin chi B/2) - G_B(k sin chi) sin(k cos chi L/2)]``,

    ``Z = (1 - exp(-k T)) / k``, ``I_L(q) = L sinc(q L / 2 pi)`` and ``G`` from
    :func:`_sine_moment`.  Derived by integrating the incident pressure
    ``rho g a exp(k z)`` over the four wetted sides (outward normals).
    """
    k = np.asarray(k, dtype=float)
    chi = np.asarray(chi, dtype=float)
    L, B, T = hull.length, hull.beam, hull.draft
    qx, qy = k * np.cos(chi), k * np.sin(chi)
    Z = -np.expm1(-k * T) / k
    rg = hull.rho * hull.g
    sx, sy = np.sin(qx * L / 2), np.sin(qy * B / 2)
    IB = B * np.sinc(qy * B / (2 * np.pi))
    IL = L * np.sinc(qx * L / (2 * np.pi))
    X = 2j * rg * Z * IB * sx
    Y = 2j * rg * Z * IL * sy
    N = 2 * rg * Z * (_sine_moment(qx, L) * sy - _sine_moment(qy, B) * sx) + 0j
    return np.stack([X, Y, N], axis=-1)


@dataclass(frozen=True, eq=False)
class WaveRealisation:
    """Long-crested sea: components ``a_j cos(w_j t + p_j - k_j (x cos b + y sin b))``."""

    omega: Array
    k: Array
    amplitude: Array
    phase: Array
    direction: float

    def elevation(self, t: float, xy: ArrayLike = (0.0, 0.0)) -> float:
        """Surface elevation at earth point ``xy`` and time ``t``, m."""
        kx = self.k * (xy[0] * math.cos(self.direction) + xy[1] * math.sin(self.direction))
        return float(self.amplitude @ np.cos(self.omega * t + self.phase - kx))

    @property
    def m0(self) -> float:
        """Zeroth spectral moment of the realisation, ``sum a_j^2 / 2`` (m^2)."""
        return float(0.5 * self.amplitude @ self.amplitude)


@dataclass(frozen=True)
class Waves:
    """JONSWAP sea state realised as a sum of seeded components.

    Parameters
    ----------
    hs : float
        Significant wave height, m (> 0).
    tp : float
        Peak period, s (> 0).
    direction : float
        Direction the waves travel towards, rad (earth frame).
    gamma : float or None
        Peak enhancement (>= 1); ``None``: DNV rule.
    n_components : int
        Number of cosines (>= 1).
    omega_min, omega_max : float or None
        Band in rad/s; default ``[0.5, 4] * 2 pi / tp``.
    drift_coefficient : float
        Multiplies the mean drift force (>= 0; 0 turns it off).
    first_order : bool
        Include the first-order (wave-frequency) force.
    seed : int
        Seed (>= 0).
    """

    hs: float = 1.5
    tp: float = 7.0
    direction: float = 0.0
    gamma: float | None = None
    n_components: int = 100
    omega_min: float | None = None
    omega_max: float | None = None
    drift_coefficient: float = 1.0
    first_order: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        _finite(self.hs, "hs", low=0.0, strict=True)
        _finite(self.tp, "tp", low=0.0, strict=True)
        _finite(self.direction, "direction")
        if self.gamma is not None:
            _finite(self.gamma, "gamma", low=1.0)
        if not (isinstance(self.n_components, int) and self.n_components >= 1):
            raise ValueError(f"n_components must be an integer >= 1, got {self.n_components!r}")
        lo, hi = self.band
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ValueError(f"need 0 < omega_min < omega_max, got {lo!r}, {hi!r}")
        _finite(self.drift_coefficient, "drift_coefficient", low=0.0)
        _seed(self.seed)

    @property
    def band(self) -> tuple[float, float]:
        """Frequency band, rad/s."""
        wp = 2 * math.pi / self.tp
        lo = 0.5 * wp if self.omega_min is None else self.omega_min
        hi = 4.0 * wp if self.omega_max is None else self.omega_max
        return lo, hi

    def spectrum(self, omega: ArrayLike) -> Array:
        """This sea state's JONSWAP ``S(w)``, m^2 s/rad."""
        return jonswap(omega, self.hs, self.tp, self.gamma)

    def realise(self, t_final: float = 0.0, g: float = GRAVITY) -> WaveRealisation:
        lo, hi = self.band
        rng = np.random.Generator(np.random.PCG64(self.seed))
        edges = np.linspace(lo, hi, self.n_components + 1)
        dw = np.diff(edges)
        w = edges[:-1] + rng.random(self.n_components) * dw
        amp = np.sqrt(2.0 * self.spectrum(w) * dw)
        phase = rng.uniform(0.0, 2 * np.pi, self.n_components)
        return WaveRealisation(w, w * w / g, amp, phase, self.direction)


def wave_force(hull: HullBox, sea: WaveRealisation, t: float, eta: ArrayLike) -> Array:
    """First-order (Froude-Krylov) wave force on the box, body frame (N, N, N m)."""
    eta = np.asarray(eta, dtype=float)
    chi = sea.direction - eta[2]
    F = box_froude_krylov(hull, sea.k, np.full_like(sea.k, chi))
    kx = sea.k * (eta[0] * math.cos(sea.direction) + eta[1] * math.sin(sea.direction))
    phasor = sea.amplitude * np.exp(1j * (sea.omega * t + sea.phase - kx))
    return np.real(phasor @ F)


def drift_force(hull: HullBox, sea: WaveRealisation, psi: float, coefficient: float = 1.0) -> Array:
    """Mean wave-drift force, body frame (N, N, 0): ``sum 1/2 rho g a^2 R^2 W`` along the waves."""
    chi = sea.direction - psi
    width = hull.length * abs(math.sin(chi)) + hull.beam * abs(math.cos(chi))
    r2 = -np.expm1(-2.0 * sea.k * hull.draft)
    F = coefficient * 0.5 * hull.rho * hull.g * width * float(sea.amplitude**2 @ r2)
    return np.array([F * math.cos(chi), F * math.sin(chi), 0.0])


# -- the composite ---------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class EnvironmentRealisation:
    """One realised sea state: deterministic functions of time and ship state."""

    current: CurrentRealisation | None
    wind: WindRealisation | None
    waves: WaveRealisation | None
    wind_coefficients: WindCoefficients | None
    hull: HullBox | None
    drift_coefficient: float
    first_order: bool
    force_breaks: Array
    force_values: Array

    @property
    def breakpoints(self) -> Array:
        """Times where the force is discontinuous (random-force switches), s."""
        return self.force_breaks[1:-1] if self.force_breaks.size > 2 else np.zeros(0)

    def current_velocity(self, t: float) -> Array:
        """Earth-frame current ``[V_x, V_y]`` at ``t``, m/s."""
        return np.zeros(2) if self.current is None else self.current.velocity(t)

    def components(self, t: float, eta: ArrayLike, nu: ArrayLike) -> dict[str, Array]:
        """Each body-frame force (N, N, N m) at time ``t`` and state ``eta, nu``."""
        eta = np.asarray(eta, dtype=float)
        out = {"wind": np.zeros(3), "wave": np.zeros(3), "drift": np.zeros(3),
               "random": np.zeros(3)}
        if self.wind is not None and self.wind_coefficients is not None:
            out["wind"] = wind_force(self.wind_coefficients, eta[2], nu, self.wind.velocity(t))
        if self.waves is not None and self.hull is not None:
            if self.first_order:
                out["wave"] = wave_force(self.hull, self.waves, t, eta)
            if self.drift_coefficient > 0:
                out["drift"] = drift_force(self.hull, self.waves, eta[2], self.drift_coefficient)
        if self.force_values.size:
            i = int(np.searchsorted(self.force_breaks, t, side="right")) - 1
            out["random"] = self.force_values[min(max(i, 0), len(self.force_values) - 1)]
        return out

    def force(self, t: float, eta: ArrayLike, nu: ArrayLike) -> Array:
        """Total environmental body-frame force (current excluded: it acts through damping)."""
        return sum(self.components(t, eta, nu).values())


@dataclass(frozen=True, eq=False)
class Environment:
    """Everything the sea does to the ship.  Each part is optional.

    Parameters
    ----------
    current : ConstantCurrent or GaussMarkovCurrent, optional
    wind : Wind, optional
        Needs ``wind_coefficients``.
    waves : Waves, optional
        Needs ``hull``.
    random_force : RandomHeldForce, optional
        The paper's bounded random force (body frame).
    wind_coefficients : WindCoefficients, optional
        The ship's wind-load data (e.g. from :mod:`shiptrack.world.vessel_library`).
    hull : HullBox, optional
        The ship's wave-load box (e.g. from :mod:`shiptrack.world.vessel_library`).
    """

    current: ConstantCurrent | GaussMarkovCurrent | None = None
    wind: Wind | None = None
    waves: Waves | None = None
    random_force: RandomHeldForce | None = None
    wind_coefficients: WindCoefficients | None = None
    hull: HullBox | None = None

    def __post_init__(self) -> None:
        if self.wind is not None and self.wind_coefficients is None:
            raise ValueError("wind needs wind_coefficients (the vessel's areas and coefficients)")
        if self.waves is not None and self.hull is None:
            raise ValueError("waves need hull (the vessel's length, beam and draft)")

    def realise(self, t_final: float) -> EnvironmentRealisation:
        """Draw one realisation covering ``[0, t_final]`` s."""
        if self.random_force is not None:
            breaks, values = self.random_force.segments(t_final)
        else:
            breaks, values = np.array([0.0, t_final]), np.zeros((0, 3))
        g = GRAVITY if self.hull is None else self.hull.g
        return EnvironmentRealisation(
            current=None if self.current is None else self.current.realise(t_final),
            wind=None if self.wind is None else self.wind.realise(t_final),
            waves=None if self.waves is None else self.waves.realise(t_final, g),
            wind_coefficients=self.wind_coefficients,
            hull=self.hull,
            drift_coefficient=0.0 if self.waves is None else self.waves.drift_coefficient,
            first_order=bool(self.waves is not None and self.waves.first_order),
            force_breaks=breaks,
            force_values=values,
        )
