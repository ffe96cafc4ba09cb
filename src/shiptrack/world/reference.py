"""Reference trajectories ``eta_d(t)`` with analytic first and second derivatives.

The control law (16) needs ``eta_d``, ``eta_d'`` and ``eta_d''``.  Every
reference is a frozen dataclass with one method, :meth:`Reference.evaluate`,
which returns all three at a time ``t`` (s).  Units: m, m, rad and their rates.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.dynamics import wrap_angle

__all__ = ["Reference", "Sinusoid", "Line", "paper_reference", "tracking_error"]

Array = NDArray[np.float64]


def _vector3(value, name: str) -> Array:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    arr.setflags(write=False)
    return arr


class Reference(abc.ABC):
    """A twice-differentiable reference trajectory ``eta_d(t) = [x_d, y_d, psi_d]``."""

    @abc.abstractmethod
    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        """Return ``(eta_d, eta_d', eta_d'')`` at time ``t`` (s), each shape (3,)."""

    def evaluate_many(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """``(eta_d, eta_d', eta_d'')`` at each time of ``t`` (n,), each shape (n, 3).

        The default calls :meth:`evaluate` once per time; the built-ins override it
        with the same formulas on the whole stack.
        """
        refs = [self.evaluate(float(ti)) for ti in np.asarray(t, dtype=float).reshape(-1)]
        return tuple(np.array([r[k] for r in refs]).reshape(-1, 3) for k in range(3))

    @property
    def max_speed(self) -> float:
        """An upper bound on ``||eta_d'||`` over all time (used by gain bounds)."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class Sinusoid(Reference):
    """Per-axis sinusoids ``eta_d,i = offset_i + amplitude_i sin(omega_i t + phase_i)``.

    Parameters
    ----------
    amplitude : array_like
        m, m, rad.
    omega : array_like
        Angular frequency, rad/s.
    phase : array_like
        rad.
    offset : array_like
        m, m, rad.
    """

    amplitude: Array
    omega: Array
    phase: Array = (0.0, 0.0, 0.0)
    offset: Array = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("amplitude", "omega", "phase", "offset"):
            object.__setattr__(self, name, _vector3(getattr(self, name), name))

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        arg = self.omega * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        a, w = self.amplitude, self.omega
        return self.offset + a * s, a * w * c, -a * w * w * s

    def evaluate_many(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        if type(self).evaluate is not Sinusoid.evaluate:  # a subclass with its own formula
            return super().evaluate_many(t)
        tc = np.asarray(t, dtype=float).reshape(-1, 1)
        arg = self.omega * tc + self.phase
        s, c = np.sin(arg), np.cos(arg)
        a, w = self.amplitude, self.omega
        return self.offset + a * s, a * w * c, -a * w * w * s

    @property
    def max_speed(self) -> float:
        return float(np.linalg.norm(self.amplitude * self.omega))


@dataclass(frozen=True, eq=False)
class Line(Reference):
    """Constant-velocity straight line ``eta_d(t) = start + velocity t``.

    Parameters
    ----------
    start : array_like
        ``[x, y, psi]`` at t = 0 (m, m, rad).
    velocity : array_like
        ``[x', y', psi']`` (m/s, m/s, rad/s), earth frame.
    """

    start: Array
    velocity: Array

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector3(self.start, "start"))
        object.__setattr__(self, "velocity", _vector3(self.velocity, "velocity"))

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        return self.start + self.velocity * t, self.velocity.copy(), np.zeros(3)

    def evaluate_many(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        if type(self).evaluate is not Line.evaluate:  # a subclass with its own formula
            return super().evaluate_many(t)
        tc = np.asarray(t, dtype=float).reshape(-1, 1)
        n = tc.shape[0]
        return (self.start + self.velocity * tc, np.tile(self.velocity, (n, 1)),
                np.zeros((n, 3)))

    @property
    def max_speed(self) -> float:
        return float(np.linalg.norm(self.velocity))


def paper_reference() -> Sinusoid:
    """The paper's section-4 reference ``[10 sin 0.3t, 10 cos 0.3t, 0.5 sin 0.3t]``."""
    return Sinusoid(
        amplitude=[10.0, 10.0, 0.5], omega=[0.3, 0.3, 0.3], phase=[0.0, np.pi / 2, 0.0]
    )


def tracking_error(eta: ArrayLike, eta_d: ArrayLike) -> Array:
    """Tracking error ``e = eta - eta_d`` with the heading error wrapped to ``[-pi, pi)``.

    The paper does not wrap ``e_3``; without it a 2 pi heading offset makes the
    ship turn a full extra circle (erratum E9).
    """
    e = np.array(np.asarray(eta) - np.asarray(eta_d), dtype=np.result_type(eta, eta_d, float))
    e[..., 2] = wrap_angle(e[..., 2])
    return e
