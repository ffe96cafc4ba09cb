"""Waves: JONSWAP sea states, first-order Froude-Krylov box forces and mean drift.

SI units and radians; directions are earth-frame angles of where the flow goes
(``shiptrack.world.sea``).

Source
------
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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.world.sea import GRAVITY, RHO_WATER, check_finite, check_seed

__all__ = [
    "jonswap", "pierson_moskowitz", "dnv_peak_enhancement", "HullBox", "Waves",
    "WaveRealisation", "box_froude_krylov", "wave_force", "drift_force",
]

Array = NDArray[np.float64]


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
            check_finite(getattr(self, name), name, low=0.0, strict=True)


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
        check_finite(self.hs, "hs", low=0.0, strict=True)
        check_finite(self.tp, "tp", low=0.0, strict=True)
        check_finite(self.direction, "direction")
        if self.gamma is not None:
            check_finite(self.gamma, "gamma", low=1.0)
        if not (isinstance(self.n_components, int) and self.n_components >= 1):
            raise ValueError(f"n_components must be an integer >= 1, got {self.n_components!r}")
        lo, hi = self.band
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ValueError(f"need 0 < omega_min < omega_max, got {lo!r}, {hi!r}")
        check_finite(self.drift_coefficient, "drift_coefficient", low=0.0)
        check_seed(self.seed)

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
