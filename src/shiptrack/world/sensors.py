"""Sampled, noisy, biased, delayed and dropping sensors: GNSS, compass, yaw-rate gyro.

Every sensor is a frozen parameter object with its own seed.  A run first
*realises* it, :meth:`Sensor.realise`, which draws the whole error sequence at
once (a pure function of the parameters and ``t_final``), then reads
samples with :meth:`Sensor.read`.  Sample ``k`` is taken at ``t_k = k / rate``
and becomes available at ``t_k + latency``:

    y_k = h(eta(t_k), nu(t_k)) + b_k + w_k      (wrapped to [-pi, pi) for a compass)
    b_k = bias + random_walk * W(t_k)             (W: standard Wiener process, W(0) = 0)
    w_k ~ N(0, noise_std^2)                       (independent per sample and axis)

and is missing (a dropout) with probability ``dropout``: independently per
sample, or in bursts of mean length ``burst_length`` samples (a two-state
Gilbert-Elliott Markov chain with the same long-run fraction ``dropout``;
Gilbert 1960, Elliott 1963).

``noise_std`` is the standard deviation of one sample (a discrete white
sequence), not a spectral density; ``random_walk`` is in unit/sqrt(s), so the
bias drifts by ``random_walk * sqrt(T)`` (one sigma) over ``T`` seconds.

Each sensor uses three independent streams spawned from
``numpy.random.SeedSequence(seed)`` (noise, random walk, dropouts) of
``numpy.random.PCG64``, so changing the dropout rate does not change the
noise, and a longer run extends a shorter one's sequences.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.dynamics import wrap_angle

__all__ = [
    "Sensor",
    "Gnss",
    "Compass",
    "YawRateGyro",
    "SensorRealisation",
    "SensorSuite",
    "dropout_mask",
]

Array = NDArray[np.float64]


def _per_axis(value: ArrayLike, dim: int, name: str, *, nonneg: bool) -> Array:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, dim)
    if arr.shape != (dim,) or not np.all(np.isfinite(arr)) or (nonneg and np.any(arr < 0)):
        what = "finite numbers >= 0" if nonneg else "finite numbers"
        raise ValueError(f"{name} must be a number or {dim} {what}, got {value!r}")
    arr.setflags(write=False)
    return arr


def dropout_mask(
    n: int, probability: float, burst_length: float | None, rng: np.random.Generator
) -> NDArray[np.bool_]:
    """``True`` where a sample is *kept*.

    ``burst_length=None``: independent Bernoulli dropouts.  Otherwise a
    Gilbert-Elliott chain: a dropped sample is followed by another with
    probability ``1 - 1/L``, a kept one by a drop with probability
    ``p / ((1 - p) L)``; its stationary drop fraction is ``p`` and its mean
    burst length ``L``.  The chain starts in its stationary distribution.
    """
    u = rng.random(n)
    if probability == 0.0:
        return np.ones(n, dtype=bool)
    if burst_length is None:
        return u >= probability
    p_bad_good = 1.0 / burst_length
    p_good_bad = probability / ((1.0 - probability) * burst_length)
    kept = np.empty(n, dtype=bool)
    bad = u[0] < probability
    kept[0] = not bad
    for i in range(1, n):
        bad = (u[i] >= p_bad_good) if bad else (u[i] < p_good_bad)
        kept[i] = not bad
    return kept


@dataclass(frozen=True, eq=False)
class SensorRealisation:
    """One realisation of a sensor's sampling and errors up to ``t_final``.

    Attributes
    ----------
    times : ndarray (n,)
        Instants the samples measure, s.
    available : ndarray (n,)
        When each sample reaches the controller (``times + latency``), s.
    noise, bias : ndarray (n, dim)
        White noise ``w_k`` and bias ``b_k`` (constant + random walk).
    valid : ndarray (n,) of bool
        ``False`` for a dropout.
    """

    times: Array
    available: Array
    noise: Array
    bias: Array
    valid: NDArray[np.bool_]

    def latest(self, t: float, after: int = -1) -> int | None:
        """Index of the newest valid sample available by ``t`` with index > ``after``."""
        last = int(np.searchsorted(self.available, t + 1e-9, side="right")) - 1
        for k in range(last, after, -1):
            if self.valid[k]:
                return k
        return None


@dataclass(frozen=True, eq=False)
class Sensor(abc.ABC):
    """Common parameters of a sampled sensor (see the module docstring).

    Parameters
    ----------
    rate : float
        Sample rate, Hz (> 0).
    latency : float
        Delay from the measured instant to availability, s (>= 0).
    noise_std : float or array_like
        One-sample white-noise standard deviation, in the sensor's unit.
    bias : float or array_like
        Constant bias, in the sensor's unit.
    random_walk : float or array_like
        Bias random-walk intensity, unit/sqrt(s) (>= 0).
    dropout : float
        Long-run fraction of missing samples, in ``[0, 1)``.
    burst_length : float or None
        Mean dropout burst length in samples (>= 1), or ``None`` for
        independent dropouts.
    seed : int
        Seed of this sensor's streams (>= 0).
    """

    rate: float = 10.0
    latency: float = 0.0
    noise_std: ArrayLike = 0.0
    bias: ArrayLike = 0.0
    random_walk: ArrayLike = 0.0
    dropout: float = 0.0
    burst_length: float | None = None
    seed: int = 0

    dim: ClassVar[int] = 1
    unit: ClassVar[str] = ""
    wraps: ClassVar[bool] = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a finite frequency > 0 Hz, got {self.rate!r}")
        if not (math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"latency must be a finite time >= 0 s, got {self.latency!r}")
        if not (0.0 <= self.dropout < 1.0):
            raise ValueError(f"dropout must be a probability in [0, 1), got {self.dropout!r}")
        if self.burst_length is not None:
            ok = math.isfinite(self.burst_length) and self.burst_length >= 1
            if not ok or self.dropout / (1 - self.dropout) > self.burst_length:
                raise ValueError(
                    "burst_length must be None or a mean length >= max(1, dropout/(1-dropout)) "
                    f"samples, got {self.burst_length!r}"
                )
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name, nonneg in (("noise_std", True), ("bias", False), ("random_walk", True)):
            object.__setattr__(self, name, _per_axis(getattr(self, name), self.dim, name,
                                                     nonneg=nonneg))

    @abc.abstractmethod
    def truth(self, eta: ArrayLike, nu: ArrayLike) -> Array:
        """The true value this sensor measures, shape ``(dim,)``."""

    def sample_times(self, t_final: float) -> Array:
        """``t_k = k / rate`` for ``k = 0, 1, ...`` with ``t_k <= t_final``, s."""
        n = math.floor(t_final * self.rate * (1 + 1e-12)) + 1
        return np.arange(n) / self.rate

    def realise(self, t_final: float) -> SensorRealisation:
        """Draw the errors and dropouts of every sample up to ``t_final`` (s)."""
        times = self.sample_times(t_final)
        n = times.size
        noise_ss, walk_ss, drop_ss = np.random.SeedSequence(self.seed).spawn(3)
        noise = np.random.Generator(np.random.PCG64(noise_ss)).standard_normal((n, self.dim))
        steps = np.random.Generator(np.random.PCG64(walk_ss)).standard_normal((n, self.dim))
        steps[0] = 0.0
        walk = np.cumsum(steps, axis=0) * math.sqrt(1.0 / self.rate)
        valid = dropout_mask(n, self.dropout, self.burst_length,
                             np.random.Generator(np.random.PCG64(drop_ss)))
        return SensorRealisation(
            times=times, available=times + self.latency, noise=noise * self.noise_std,
            bias=self.bias + walk * self.random_walk, valid=valid,
        )

    def read(self, realisation: SensorRealisation, k: int, truth: ArrayLike) -> Array:
        """Sample ``k``'s value given the true value at ``realisation.times[k]``."""
        y = np.asarray(truth, dtype=float) + realisation.bias[k] + realisation.noise[k]
        return wrap_angle(y) if self.wraps else y


@dataclass(frozen=True, eq=False)
class Gnss(Sensor):
    """GNSS position fix ``[x, y]`` in the earth frame.

    Units: ``noise_std`` and ``bias`` in m, ``random_walk`` in m/sqrt(s).
    Typical values: 1-3 m (standalone GPS), 0.5 m (SBAS/DGNSS), 0.01-0.05 m (RTK).
    """

    dim: ClassVar[int] = 2
    unit: ClassVar[str] = "m"

    def truth(self, eta: ArrayLike, nu: ArrayLike) -> Array:
        return np.asarray(eta, dtype=float)[:2].copy()


@dataclass(frozen=True, eq=False)
class Compass(Sensor):
    """Compass (gyrocompass) heading ``psi``, wrapped to ``[-pi, pi)``.

    Units: ``noise_std`` and ``bias`` in rad, ``random_walk`` in rad/sqrt(s).
    Typical: 0.1-0.5 deg (gyrocompass), 1-2 deg (magnetic).
    """

    dim: ClassVar[int] = 1
    unit: ClassVar[str] = "rad"
    wraps: ClassVar[bool] = True

    def truth(self, eta: ArrayLike, nu: ArrayLike) -> Array:
        return np.asarray(eta, dtype=float)[2:3].copy()


@dataclass(frozen=True, eq=False)
class YawRateGyro(Sensor):
    """Rate gyro: yaw rate ``r`` (body frame).

    Units: ``noise_std`` and ``bias`` in rad/s, ``random_walk`` in rad/s/sqrt(s).
    Not used by the output-feedback controller; provided for baselines.
    """

    dim: ClassVar[int] = 1
    unit: ClassVar[str] = "rad/s"

    def truth(self, eta: ArrayLike, nu: ArrayLike) -> Array:
        return np.asarray(nu, dtype=float)[2:3].copy()


@dataclass(frozen=True, eq=False)
class SensorSuite:
    """The sensors of one ship.  ``None`` for GNSS or compass means ideal.

    An ideal sensor samples at the controller rate with no error, delay or
    dropout.
    """

    gnss: Gnss | None = None
    compass: Compass | None = None
    gyro: YawRateGyro | None = None

    def __post_init__(self) -> None:
        for name, cls in (("gnss", Gnss), ("compass", Compass), ("gyro", YawRateGyro)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                raise TypeError(f"{name} must be a {cls.__name__} or None, got {value!r}")
