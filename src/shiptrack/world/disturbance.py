"""Environmental disturbances ``tau_w(t)`` of eq (1), applied in the body frame.

The paper's Figure 2 uses a "random zero mean" force of magnitude 2e6 on each
axis.  :class:`RandomHeldForce` draws each axis uniformly in
``[-magnitude_i, magnitude_i]`` and holds it for ``hold`` seconds, so the force
is bounded (``||tau_w|| <= ||magnitude||``) as section 2 assumes.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Disturbance", "NoDisturbance", "RandomHeldForce"]

Array = NDArray[np.float64]


class Disturbance(abc.ABC):
    """A piecewise-constant body-frame force ``tau_w`` (N, N, N m)."""

    @abc.abstractmethod
    def segments(self, t_final: float) -> tuple[Array, Array]:
        """Return ``(breakpoints, forces)`` covering ``[0, t_final]``.

        ``breakpoints`` has shape (n + 1,), starts at 0 and ends at ``t_final``;
        ``forces[i]`` (shape (n, 3)) acts on ``[breakpoints[i], breakpoints[i+1])``.
        """

    @property
    def bound(self) -> float:
        """``tau_w,max`` of section 2: a bound on ``||tau_w(t)||``."""
        return 0.0


@dataclass(frozen=True)
class NoDisturbance(Disturbance):
    """``tau_w = 0`` (the paper's Figure 1)."""

    def segments(self, t_final: float) -> tuple[Array, Array]:
        return np.array([0.0, float(t_final)]), np.zeros((1, 3))


@dataclass(frozen=True, eq=False)
class RandomHeldForce(Disturbance):
    """Bounded zero-mean random force, held piecewise-constant (paper Figure 2).

    Parameters
    ----------
    magnitude : array_like
        Per-axis bound ``[N, N, N m]``; axis ``i`` is uniform in
        ``[-magnitude_i, magnitude_i]``.
    hold : float
        Hold time of each draw, s.
    seed : int
        Seed of the ``numpy.random.PCG64`` stream.  The same seed gives the same
        sequence bit for bit, and a longer run extends a shorter one's sequence.
    """

    magnitude: Array
    hold: float
    seed: int = 0

    def __post_init__(self) -> None:
        mag = np.array(self.magnitude, dtype=float).reshape(-1)
        if mag.size == 1:
            mag = np.repeat(mag, 3)
        if mag.shape != (3,) or not np.all(np.isfinite(mag)) or np.any(mag < 0):
            raise ValueError(f"magnitude must be 3 finite numbers >= 0, got {mag}")
        if not (math.isfinite(self.hold) and self.hold > 0):
            raise ValueError(f"hold must be a finite time > 0 s, got {self.hold}")
        mag.setflags(write=False)
        object.__setattr__(self, "magnitude", mag)

    def segments(self, t_final: float) -> tuple[Array, Array]:
        n = max(1, math.ceil(t_final / self.hold - 1e-9))
        rng = np.random.Generator(np.random.PCG64(self.seed))
        forces = rng.uniform(-1.0, 1.0, size=(n, 3)) * self.magnitude
        breaks = np.minimum(np.arange(n + 1) * self.hold, t_final)
        breaks[-1] = t_final
        return breaks, forces

    @property
    def bound(self) -> float:
        return float(np.linalg.norm(self.magnitude))
