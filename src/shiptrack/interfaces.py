"""The roles every controller, observer and disturbance plays (structural types).

These protocols are what the simulators call, so that later baselines (PD,
backstepping, the Fossen-Strand passive observer, an EKF, a high-gain observer)
can be swapped in without touching the loops.  Implementations are frozen
parameter objects; all state is explicit, passed in and returned.

==============================  ============================================
role                            shipped implementation
==============================  ============================================
:class:`DiscreteController`     :class:`shiptrack.sampled.SampledController`
:class:`ReferenceTrajectory`    :class:`shiptrack.reference.Sinusoid`, ``Line``
:class:`PiecewiseDisturbance`   :class:`shiptrack.disturbance.RandomHeldForce`
==============================  ============================================
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["DiscreteController", "ReferenceTrajectory", "PiecewiseDisturbance"]

Array = NDArray[np.float64]


@runtime_checkable
class DiscreteController(Protocol):
    """A sampled-data controller (with its observer or filter inside).

    ``step`` takes the state and one measurement (``shiptrack.sampled.Measurement``:
    position, heading and optionally yaw rate, each possibly missing) at time ``t``
    and returns the body-frame command (N, N, N m) to hold for ``period`` seconds,
    and the new state.  It must not mutate anything.
    """

    period: float

    def initial_state(self) -> Any: ...

    def step(self, state: Any, measurement: Any, t: float) -> tuple[Array, Any]: ...


@runtime_checkable
class ReferenceTrajectory(Protocol):
    """``eta_d(t)`` and its first two derivatives (m, m, rad and rates)."""

    def evaluate(self, t: float) -> tuple[Array, Array, Array]: ...


@runtime_checkable
class PiecewiseDisturbance(Protocol):
    """A body-frame force that is constant between breakpoints (N, N, N m)."""

    def segments(self, t_final: float) -> tuple[Array, Array]: ...
