"""Ocean current: constant or first-order Gauss-Markov (acts through the damping).

SI units and radians; directions are earth-frame angles of where the flow goes
(``shiptrack.world.sea``).

Source
------
* Current: Fossen (2011), *Handbook of Marine Craft Hydrodynamics and Motion
  Control*, Wiley, ch. 8 ("ocean current forces and moments"): the speed is a
  first-order Gauss-Markov process ``V_c' + V_c / T = w`` kept in
  ``[0, inf)``; the current enters through the relative velocity in the
  damping (:mod:`shiptrack.model.plant`).  Here discretised exactly on a grid:
  ``x_k+1 = phi x_k + sigma sqrt(1 - phi^2) n_k``, ``phi = exp(-dt / T)``,
  so ``sigma`` is the stationary standard deviation; linear in between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shiptrack.world.sea import check_finite, check_seed, unit_vector

__all__ = ["ConstantCurrent", "GaussMarkovCurrent", "CurrentRealisation"]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CurrentRealisation:
    """Earth-frame current speed and direction on a grid, linear in between."""

    times: Array
    speed: Array
    direction: Array

    def velocity(self, t: float) -> Array:
        """``[V_x, V_y]`` at ``t`` (m/s)."""
        if self.times.size == 1:
            return self.speed[0] * unit_vector(self.direction[0])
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
        check_finite(self.speed, "speed", low=0.0)
        check_finite(self.direction, "direction")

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
        check_finite(self.mean_speed, "mean_speed", low=0.0)
        check_finite(self.direction, "direction")
        check_finite(self.speed_std, "speed_std", low=0.0)
        check_finite(self.direction_std, "direction_std", low=0.0)
        for name in ("time_constant", "direction_time_constant", "dt"):
            check_finite(getattr(self, name), name, low=0.0, strict=True)
        check_seed(self.seed)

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
