"""Thrust allocation as a loop block: the controller's ``tau`` to per-thruster commands.

The blocks of the :class:`shiptrack.blocks.Allocator` protocol: frozen
parameter objects with explicit state, ``initial_state()`` and
``step(state, tau, t) -> (command, new_state)``, called once per controller
tick by the sampled loop (:mod:`shiptrack.sim.sampled_loop`).  The command is a
:class:`~shiptrack.world.propulsion.ThrusterCommand` (thrust N and angle rad
per thruster), which :class:`~shiptrack.world.propulsion.ThrusterDynamics`
turns into shaft speeds, angles and the force on the hull.

* :class:`PseudoInverseAllocation`: the weighted pseudo-inverse at the
  layout's fixed angles (Fossen 2021 ch. 11.2; MSS ``allocPseudoinverse.m``),
  clipped to each thruster's thrust limits and thrust-rate limit from its
  previous command (:class:`~shiptrack.control.allocation.PseudoInverseAllocator`).
* :class:`QPAllocation`: the constrained QP of
  :class:`~shiptrack.control.allocation.QPAllocator` (thrust limits and
  rates, azimuth slew and rudder angle by linearising ``B(alpha)`` about the
  last commanded angles, a slack on the demand, a penalty on change), solved by DAQP, warm
  started from the previous tick's active set, which the state carries.

The state holds the last commanded thrusts and angles: the rate and slew
limits bind the allocator's own commands, before any thruster model clips
anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.blocks import StepReport
from shiptrack.control.allocation import (
    AllocatorState,
    PseudoInverseAllocator,
    QPAllocator,
)
from shiptrack.world.propulsion import ThrusterCommand
from shiptrack.world.thrusters import ThrusterLayout, layout_force

__all__ = ["AllocationState", "PseudoInverseAllocation", "QPAllocation", "ALLOCATION_TYPES",
           "allocated_force"]

Array = NDArray[np.float64]

#: The words of ``allocation.type``.
ALLOCATION_TYPES = ("pinv", "qp")

#: DAQP's constraint-sense bits (``daqp.solve`` docstring: 1 active, 2 at the lower bound).
_ACTIVE, _LOWER = 1, 2


@dataclass(frozen=True, eq=False)
class AllocationState:
    """The allocator's state between ticks.

    Attributes
    ----------
    thrust : ndarray (r,)
        Last commanded thrust per thruster, N.
    angles : ndarray (r,)
        Last commanded angle per thruster, rad (fixed thrusters: their angle).
    sense : ndarray (r + azimuths,) of int32
        The QP's active set at the last solution, DAQP's sense flags (the warm
        start of the next tick); zeros for the pseudo-inverse.
    cold_starts : int
        Ticks so far whose warm-started solve failed and was solved again cold.
    """

    thrust: Array
    angles: Array
    sense: NDArray[np.int32]
    cold_starts: int = 0


def _tau(tau: ArrayLike) -> Array:
    t = np.asarray(tau, dtype=float).reshape(-1)
    if t.shape != (3,):
        raise ValueError(f"tau must be 3 numbers (N, N, N m), got shape {t.shape}")
    return t


@dataclass(frozen=True, eq=False)
class PseudoInverseAllocation:
    """Weighted pseudo-inverse at fixed angles, clipped to thrust and thrust-rate limits.

    ``f = clip(W^-1 B^T (B W^-1 B^T)^+ tau, max(f_min, f_0 - fdot h),
    min(f_max, f_0 + fdot h))`` with ``B`` at the layout's initial angles
    (azimuths stay there) and ``f_0`` the previous command.  ``weights``: one
    number > 0 per thruster (a larger weight uses it less); default all 1.
    """

    layout: ThrusterLayout
    period: float
    weights: tuple[float, ...] | None = None
    _solver: PseudoInverseAllocator = field(init=False, repr=False)

    def __post_init__(self):
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period)
                and self.period > 0):
            raise ValueError(f"period must be a finite number > 0 s, got {self.period!r}")
        object.__setattr__(self, "_solver", PseudoInverseAllocator(self.layout, self.weights))

    def initial_state(self) -> AllocationState:
        """Zero thrust at the layout's angles."""
        r = len(self.layout.thrusters)
        return AllocationState(thrust=np.zeros(r), angles=self.layout.angles(),
                               sense=np.zeros(r, dtype=np.int32))

    def step(self, state: AllocationState, tau: ArrayLike, t: float
             ) -> tuple[ThrusterCommand, AllocationState]:
        """One tick: the clipped pseudo-inverse of ``tau`` (N, N, N m)."""
        tau = _tau(tau)
        if not np.all(np.isfinite(tau)):
            return ThrusterCommand(state.thrust.copy(), state.angles.copy()), state
        out = self._solver.allocate(tau, state.angles)
        fdot = np.array([th.thrust_rate for th in self.layout.thrusters])
        with np.errstate(invalid="ignore"):
            f = np.clip(out.thrust, state.thrust - fdot * self.period,
                        state.thrust + fdot * self.period)
        lo, hi = self.layout.thrust_limits()
        f = np.clip(f, lo, hi)
        new = AllocationState(thrust=f, angles=state.angles.copy(), sense=state.sense)
        return ThrusterCommand(thrust=f.copy(), angle=state.angles.copy()), new

    def describe(self) -> dict[str, Any]:
        return {"type": "pinv", "weights": None if self.weights is None else list(self.weights)}


@dataclass(frozen=True, eq=False)
class QPAllocation:
    """The constrained QP allocation (:class:`~shiptrack.control.allocation.QPAllocator`).

    Parameters are those of ``QPAllocator`` with ``dt`` the controller
    ``period``: ``slack_weight`` (``w_s``), ``thrust_weights`` (``w_i``),
    ``change_weight`` (``w_c``), ``angle_weight`` (``w_a``), ``rudder_weight`` (a
    rudder's ``w_a``), ``cost`` (``"thrust"``:
    fixed ``w_i``; ``"power"``: power-aware ``w_i`` about the last commands,
    :func:`~shiptrack.control.allocation.power_weights`).  Each tick solves
    one QP with DAQP, warm started from the last active set (the state's
    ``sense``); a failed warm start is solved again cold (counted in the
    report as ``n_cold_restarts``).
    """

    layout: ThrusterLayout
    period: float
    slack_weight: float = 1e8
    thrust_weights: tuple[float, ...] | None = None
    change_weight: float = 0.0
    angle_weight: float = 1e-3
    rudder_weight: float = 1.0
    cost: str = "thrust"
    _solver: QPAllocator = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "_solver", QPAllocator(
            self.layout, self.period, slack_weight=self.slack_weight,
            thrust_weights=self.thrust_weights, change_weight=self.change_weight,
            angle_weight=self.angle_weight, rudder_weight=self.rudder_weight,
            cost=self.cost))

    def initial_state(self) -> AllocationState:
        """Zero thrust at the layout's angles, no active set."""
        r = len(self.layout.thrusters)
        n = r + len(self.layout.steered_index)
        return AllocationState(thrust=np.zeros(r), angles=self.layout.angles(),
                               sense=np.zeros(n, dtype=np.int32))

    def step(self, state: AllocationState, tau: ArrayLike, t: float
             ) -> tuple[ThrusterCommand, AllocationState]:
        """One tick: solve the QP for ``tau`` (N, N, N m) about the last commands."""
        import daqp  # the `alloc` extra; imported on first use

        tau = _tau(tau)
        if not np.all(np.isfinite(tau)):
            return ThrusterCommand(state.thrust.copy(), state.angles.copy()), state
        last = AllocatorState(thrust=state.thrust, angles=state.angles)
        cold = 0

        def solve(p):
            nonlocal cold
            n = p.q.size
            empty = np.zeros((0, n))
            x, _, flag, _ = daqp.solve(p.H, p.q, empty, p.upper, p.lower, state.sense.copy())
            if flag < 1:  # the warm start failed: solve again from no active set
                cold += 1
                x, _, flag, _ = daqp.solve(p.H, p.q, empty, p.upper, p.lower,
                                           np.zeros(n, dtype=np.int32))
                if flag < 1:
                    raise RuntimeError(f"DAQP failed (exit flag {flag}) at t = {t:.6g} s on "
                                       f"tau = {tau!r}")
            return np.asarray(x, dtype=float)

        x, p = self._solver.solve_tick(tau, last, solve)
        cold += state.cold_starts
        z = np.clip(np.asarray(x, dtype=float), p.lower, p.upper)
        scale = np.maximum(np.abs(p.upper - p.lower), 1.0)
        at_lo = z <= p.lower + 1e-12 * scale
        at_hi = z >= p.upper - 1e-12 * scale
        sense = np.where(at_lo, _ACTIVE | _LOWER, np.where(at_hi, _ACTIVE, 0)).astype(np.int32)
        sense[p.lower == p.upper] = 0  # a fixed variable: no warm start on it
        out = self._solver.commands(z, p, tau, AllocatorState(state.thrust, state.angles))
        new = AllocationState(thrust=out.thrust.copy(), angles=out.angles.copy(), sense=sense,
                              cold_starts=cold)
        return ThrusterCommand(thrust=out.thrust.copy(), angle=out.angles.copy()), new

    def report(self, state: AllocationState) -> StepReport:
        return StepReport(counters={"n_cold_restarts": state.cold_starts})

    def describe(self) -> dict[str, Any]:
        return {"type": "qp", "slack_weight": self.slack_weight,
                "change_weight": self.change_weight, "angle_weight": self.angle_weight,
                "rudder_weight": self.rudder_weight,
                "cost": self.cost, "thrust_weights": (None if self.thrust_weights is None
                                   else list(self.thrust_weights))}


def allocated_force(layout: ThrusterLayout, command: ThrusterCommand) -> Array:
    """``B(alpha_c) f_c`` (N, N, N m): the force the commands would give, if met (a
    rudder's by the sign of its thrust, :func:`~shiptrack.world.thrusters.layout_force`)."""
    return layout_force(layout, command.thrust, command.angle)
