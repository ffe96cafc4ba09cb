"""Thrust allocation: from the controller's ``tau`` to each thruster's force and angle.

The blocks of the sampled loops are :mod:`shiptrack.control.allocators`; see
``docs/thrusters.md``.

Two allocators over a :class:`~shiptrack.world.thrusters.ThrusterLayout`
(``tau = B(alpha) f``, Fossen 2021 ch. 11.2):

* :class:`PseudoInverseAllocator`: the weighted least-norm solution
  ``f = W^-1 B^T (B W^-1 B^T)^-1 tau`` (Fossen 2021 ch. 11.2; MSS
  ``allocPseudoinverse.m``) at fixed angles, then clipped to each
  thruster's thrust limits (the clipped result no longer meets ``tau``);
* :class:`QPAllocator`: a box-constrained quadratic programme per tick,
  solved by DAQP (Arnstrom, Bemporad, Axehill 2022, "A dual active-set
  solver for embedded quadratic programming using recursive LDL^T
  updates", IEEE TAC 67(8)).  With ``x = f / f_scale`` (thrust over each
  thruster's largest thrust) and ``d`` the azimuth angle changes over the
  tick, the demand is met through a slack ``s = S^-1 (tau_d - B(alpha_0)
  F x - G d)`` (``S``: the layout's per-axis force budget, ``G``: the
  configuration matrix linearised about the current angles, column
  ``f_0,i dB_i/dalpha``, Johansen and Fossen 2013, "Control allocation -
  A survey", Automatica 49(5) sec. 2.2):

      minimise   w_s |s|^2 + sum_i w_i x_i^2 + w_c |x - x_0|^2 + sum_k w_a,k (d_k / (r_k dt))^2
      subject to max(f_min, f_0 - fdot dt) <= f <= min(f_max, f_0 + fdot dt)
                 |d_k| <= r_k dt,   alpha_0 + d inside the azimuth's angle range.

  The slack is substituted, so only simple bounds remain.  A large
  ``w_s`` makes the solution meet a feasible demand up to a relative
  error of order ``w_i / w_s``; an infeasible one in least squares (in
  the budget-scaled norm).  An azimuth at zero thrust has ``G`` column 0
  and keeps its angle that tick (the linearisation sees no gain).

Rudders behind propellers are steered the same way: a rudder is an effector
whose force direction depends on an angle, as an azimuth's does (Johansen and
Fossen 2013 treat rudders with azimuths among the nonlinear effector models;
section numbers not checked here), and its force per thrust comes from the
lift and drag of the rudder in the propeller race (Fossen 2021): with the
slipstream inflow of :class:`~shiptrack.world.thrusters.RudderPropeller`
(``u_a = 0``) its force is ``b(delta) f`` for forward thrust ``f > 0``, linear in
``f`` along the direction ``b(delta) = [1 - kappa (C_D0 + C_L delta^2), kappa
C_L delta, ...]``, so it enters the QP as an azimuth does: column ``b(delta_0)``
in ``B``, column ``f_lin b'(delta_0)`` in ``G``, its angle change ``d`` bounded
by ``rudder_rate dt`` and by ``|delta_0 + d| <= rudder_max``.  The product
``f b(delta)`` is linearised about ``(f_lin, delta_0)`` with ``f_lin = max(f_0,
RUDDER_FLOOR f_scale)``: about the last thrust, but never about zero, where the
angle would have no gain and an idle rudder could never be turned towards the
direction the next thrust needs (the error of the linearisation, ``(f - f_lin)
b'(delta_0) d``, is of the same order as about ``f_0``).  Astern (``f < 0``) the
rudder sees no inflow and gives no force (column ``[1, 0, -l_y]``, ``G`` column
0): the rudder keeps its angle while the propeller runs astern.  The force is
not smooth in ``f`` at 0, so a tick keeps each rudder-propeller's thrust on the
side of its last command (``f_0 > 0``: ahead, ``f >= 0``; ``f_0 < 0``: astern,
``f <= 0``).  From ``f_0 = 0`` the whole range is open with the forward column;
when that solution puts an open rudder-propeller astern, the QP is solved with
the open ones ahead and with those astern fixed astern, and the lower objective
is kept (:meth:`QPAllocator.solve_tick`), so every command is linearised on the
side it lands on.  Changing direction therefore takes a tick at zero thrust.
The linearisation ignores the curvature of ``b`` (the drag's ``delta^2``) and
the cross term, and with two rudders and a tunnel the layout is redundant, so
undamped angle steps can cycle between two angles that the linearisation at
each one predicts to be better (measured on CyberShip II with ``w_a = 1e-3``: a
2-cycle at the rate limit, 0.6 and 0.8 % off two of 12 held demands of
tests/test_rudder.py, against 1e-4 or less with the default); a rudder's ``w_a,k`` is
therefore ``rudder_weight`` (default 1), which damps the step, while the
azimuths keep ``angle_weight``.  A penalty on the change ``d`` leaves the fixed
point of a held demand where it was (exact, ``d = 0``).

The thrust weights ``w_i`` are either fixed (``cost = "thrust"``: the given
``thrust_weights``) or power-aware (``cost = "power"``).  The shaft power at
thrust ``f`` is ``P_i(f) = 2 pi K_Q |n|^3 = c_i |f|^{3/2}`` with
``c_i = 2 pi K_Q / K_T^{3/2}`` (from ``T = K_T n|n|`` and ``Q = K_Q n|n|``;
the power cost ``sum_i c_i |f_i|^{3/2}`` of Johansen, Fossen and Berge 2004,
"Constrained nonlinear control allocation with singularity avoidance using
sequential quadratic programming", IEEE TCST 12(1), eq. (4)).  The QP keeps a
quadratic cost by matching it to the power curve at the last commanded thrust
``f_0``: ``c_i |f|^{3/2} ~ c_i f^2 / |f_0|^{1/2}``, exact at ``f = f_0`` (one
iteratively reweighted least-squares step per tick, whose fixed point is the
power-optimal allocation; :func:`power_weights`).  In the normalised thrust
``x = f/f_scale`` that is

    w_i = t_i c_i f_scale,i^2 / sqrt(max(|f_0,i|, eps f_scale,i)) / P_bar,

with ``t_i`` the ``thrust_weights``, ``eps = 0.01`` (a floor that keeps the
weight of an idle thruster finite: at rest every weight is ``t_i P_max,i /
(sqrt(eps) P_bar)``, proportional to the thruster's full power
``P_max,i = c_i f_scale,i^{3/2}``) and ``P_bar`` the mean of the ``P_max,i``
(so that the weights are of order 1, as the thrust cost's).  ``c_i`` uses the
forward coefficients for ``f_0 >= 0``, the reverse ones (default: forward)
below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.world.thrusters import (
    AzimuthThruster,
    RudderPropeller,
    ThrusterLayout,
    allocation_matrix,
    force_budget,
    layout_force,
)

__all__ = ["PseudoInverseAllocator", "QPAllocator", "AllocatorState", "Allocation",
           "AllocationQP", "ALLOCATION_SIGNALS", "ALLOCATION_COSTS", "POWER_FLOOR",
           "RUDDER_FLOOR", "SIDE_TOL", "power_coefficients", "power_weights", "rudder_sides"]

Array = NDArray[np.float64]

#: Named allocation outputs and their units (rows: surge, sway, yaw).
ALLOCATION_SIGNALS: dict[str, str] = {
    "tau_demanded": "N, N, N m",
    "tau_allocated": "N, N, N m",
    "allocation_error": "N, N, N m",
    "thrust": "N (one per thruster)",
    "angle": "rad (one per thruster; 0 for fixed thrusters)",
}


#: The words of ``QPAllocator.cost`` (``allocation.cost``).
ALLOCATION_COSTS = ("thrust", "power")
#: ``eps`` of the power-aware weights: the floor of ``|f_0|`` as a fraction of ``f_scale``.
POWER_FLOOR = 0.01
#: The thrust a rudder's angle is linearised about, at least, as a fraction of ``f_scale``:
#: ``f_lin = max(f_0, RUDDER_FLOOR f_scale)`` (module docstring).
RUDDER_FLOOR = 0.1
#: A rudder-propeller's thrust within ``SIDE_TOL f_scale`` of zero counts as zero (idle):
#: the side of the next tick, and an idle one put astern, are decided on this margin, so
#: rounding (``1e-25`` against ``0``) decides nothing.
SIDE_TOL = 1e-9


def power_coefficients(layout: ThrusterLayout) -> tuple[Array, Array]:
    """``(c_forward, c_reverse)`` per thruster: ``P = c |f|^{3/2}`` W for thrust ``f`` N.

    ``c = 2 pi K_Q / K_T^{3/2}`` (``T = K_T n|n|``, ``P = 2 pi K_Q |n|^3``); the
    reverse coefficients default to the forward ones (``kq_reverse`` not given, or
    no reverse thrust).

    Raises
    ------
    ValueError
        When a thruster's shaft has no ``kq_forward`` (no power model).
    """
    cf, cr = [], []
    for t in layout.thrusters:
        s = t.shaft
        if s.kq_forward is None:
            raise ValueError(f"cost = 'power' needs kq_forward on every thruster; "
                             f"{t.name!r} has none (use cost = 'thrust')")
        c = 2.0 * math.pi * s.kq_forward / s.kt_forward ** 1.5
        kq_r = s.kq_forward if s.kq_reverse is None else s.kq_reverse
        cf.append(c)
        cr.append(2.0 * math.pi * kq_r / s.kt_reverse ** 1.5 if s.kt_reverse > 0 else c)
    return np.array(cf), np.array(cr)


def power_weights(f0: Array, f_scale: Array, c_forward: Array, c_reverse: Array,
                  base: Array) -> Array:
    """The power-aware ``w_i`` on ``x_i = f_i / f_scale,i`` about the last thrusts ``f0``.

    ``w_i = base_i c_i f_scale,i^2 / sqrt(max(|f0_i|, eps f_scale,i)) / P_bar``,
    ``P_bar = mean_j c_forward,j f_scale,j^{3/2}``, ``eps`` = :data:`POWER_FLOOR`
    (module docstring): ``w_i x_i^2`` is the power ``c_i |f_i|^{3/2}`` over
    ``P_bar`` where ``f_i = f0_i``, a quadratic in ``f_i`` elsewhere.
    """
    c = np.where(f0 >= 0, c_forward, c_reverse)
    p_bar = float(np.mean(c_forward * f_scale ** 1.5))
    return base * c * f_scale ** 2 / np.sqrt(np.maximum(np.abs(f0), POWER_FLOOR * f_scale)) \
        / p_bar


def _tau(tau: ArrayLike) -> Array:
    t = np.asarray(tau, dtype=float).reshape(-1)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"tau must be 3 finite numbers (N, N, N m), got {tau!r}")
    return t


def rudder_sides(layout: ThrusterLayout, thrust: ArrayLike) -> Array:
    """Each thruster's side for the next tick: the sign of its last thrust (+1 ahead, -1
    astern, 0 within ``SIDE_TOL f_scale`` of zero: open), read for rudder-propellers only."""
    lo, hi = layout.thrust_limits()
    tol = SIDE_TOL * np.maximum(-lo, hi)
    f = np.asarray(thrust, dtype=float)
    return np.where(f > tol, 1.0, np.where(f < -tol, -1.0, 0.0))


def _angle_gain(t, a0: float, f0: float, side: float, f_scale: float) -> Array:
    """The ``G`` column of a steered thruster: ``f_0 dB_i/dalpha`` at ``alpha_0`` (an
    azimuth); for a rudder ``f_lin b'(delta_0)`` ahead or open, ``f_lin = max(f_0,
    RUDDER_FLOOR f_scale)``, and 0 astern."""
    if isinstance(t, RudderPropeller):
        if side < 0:
            return np.zeros(3)
        return t.force_per_thrust_derivative(a0) * max(f0, RUDDER_FLOOR * f_scale)
    return t.column_derivative(a0) * f0


def _rate(t) -> float:
    """A steered thruster's angle-rate limit, rad/s."""
    return t.rudder_rate if isinstance(t, RudderPropeller) else t.angle_rate


@dataclass(frozen=True)
class AllocatorState:
    """The thrusters' last commanded thrust (N) and angle (rad), one per thruster."""

    thrust: Array
    angles: Array


@dataclass(frozen=True)
class Allocation:
    """One tick's allocation: commands and the named signals of :data:`ALLOCATION_SIGNALS`."""

    thrust: Array
    angles: Array
    tau_demanded: Array
    tau_allocated: Array
    status: str = "optimal"

    @property
    def allocation_error(self) -> Array:
        """``tau_demanded - tau_allocated`` (N, N, N m)."""
        return self.tau_demanded - self.tau_allocated

    def signals(self) -> dict[str, tuple[Array, str]]:
        """``{name: (value, unit)}`` for every name in :data:`ALLOCATION_SIGNALS`."""
        values = {"tau_demanded": self.tau_demanded, "tau_allocated": self.tau_allocated,
                  "allocation_error": self.allocation_error, "thrust": self.thrust,
                  "angle": self.angles}
        return {k: (values[k], unit) for k, unit in ALLOCATION_SIGNALS.items()}

    def state(self) -> AllocatorState:
        return AllocatorState(thrust=self.thrust.copy(), angles=self.angles.copy())


@dataclass(frozen=True)
class PseudoInverseAllocator:
    """Weighted pseudo-inverse at fixed angles, clipped (Fossen 2021 ch. 11.2).

    ``weights``: one positive number per thruster (``W``; a larger weight
    uses that thruster less); default all ones.
    """

    layout: ThrusterLayout
    weights: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            if w.shape != (len(self.layout.thrusters),) or not np.all(w > 0):
                raise ValueError(f"weights must be {len(self.layout.thrusters)} numbers > 0, "
                                 f"got {self.weights!r}")

    def allocate(self, tau: ArrayLike, angles: ArrayLike | None = None) -> Allocation:
        """``f = clip(W^-1 B^T (B W^-1 B^T)^+ tau)`` at ``angles`` (default the layout's).

        ``B`` is :func:`~shiptrack.world.thrusters.allocation_matrix` (a rudder's forward
        column at its angle); ``tau_allocated`` the true force
        (:func:`~shiptrack.world.thrusters.layout_force`).
        """
        tau = _tau(tau)
        a = self.layout.angles() if angles is None else np.asarray(angles, dtype=float)
        B = allocation_matrix(self.layout, a)
        w_inv = 1.0 / (np.ones(B.shape[1]) if self.weights is None
                       else np.asarray(self.weights, dtype=float))
        f = w_inv * (B.T @ np.linalg.pinv((B * w_inv) @ B.T) @ tau)
        lo, hi = self.layout.thrust_limits()
        f = np.clip(f, lo, hi)
        return Allocation(thrust=f, angles=a.copy(), tau_demanded=tau,
                          tau_allocated=layout_force(self.layout, f, a))


class AllocationQP(NamedTuple):
    """``min 0.5 z'Hz + q'z`` s.t. ``lower <= z <= upper``; ``z = [x, d]``.

    ``x``: thrust over ``f_scale`` (one per thruster); ``d``: angle change of
    each azimuth and rudder (rad, in :attr:`ThrusterLayout.steered_index` order).
    """

    H: Array
    q: Array
    lower: Array
    upper: Array
    f_scale: Array


@dataclass(frozen=True)
class QPAllocator:
    """Constrained allocation, one QP per tick (see the module docstring).

    Attributes
    ----------
    layout : ThrusterLayout
    dt : float
        Tick (the controller's sample period), s.
    slack_weight : float
        ``w_s`` on the budget-scaled slack (dimensionless).
    thrust_weights : tuple of float or None
        ``w_i`` on each normalised thrust (default all 1); with ``cost = "power"``
        a factor ``t_i`` of the power-aware weights (module docstring).
    change_weight : float
        ``w_c`` on the normalised thrust change (0: none).
    angle_weight : float
        ``w_a`` on an azimuth's angle change over its largest tick value.
    rudder_weight : float
        ``w_a`` of a rudder's angle change over its largest tick value (a larger
        default than the azimuths': the damping that keeps the linearised rudder
        steps from cycling, module docstring); > 0: astern a rudder's angle has no
        gain, and a zero weight would leave the QP without a unique solution.
    cost : str
        ``"thrust"`` (fixed ``w_i``) or ``"power"`` (power-aware ``w_i`` about the
        last commands, :func:`power_weights`; needs ``kq_forward`` on every shaft).
    """

    layout: ThrusterLayout
    dt: float
    slack_weight: float = 1e8
    thrust_weights: tuple[float, ...] | None = None
    change_weight: float = 0.0
    angle_weight: float = 1e-3
    rudder_weight: float = 1.0
    cost: str = "thrust"
    _scales: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a finite number > 0 s, got {self.dt!r}")
        for key in ("slack_weight", "change_weight", "angle_weight", "rudder_weight"):
            v = getattr(self, key)
            strict = key in ("slack_weight", "rudder_weight")
            if not (math.isfinite(v) and v >= 0) or (strict and v <= 0):
                low = "> 0" if strict else ">= 0"
                raise ValueError(f"{key} must be a finite number {low}, got {v!r}")
        r = len(self.layout.thrusters)
        w = np.ones(r) if self.thrust_weights is None else np.asarray(self.thrust_weights, float)
        if w.shape != (r,) or not np.all(w > 0):
            raise ValueError(f"thrust_weights must be {r} numbers > 0, got {self.thrust_weights!r}")
        if self.cost not in ALLOCATION_COSTS:
            raise ValueError(f"cost must be one of {', '.join(map(repr, ALLOCATION_COSTS))}, "
                             f"got {self.cost!r}")
        power = power_coefficients(self.layout) if self.cost == "power" else None
        lo, hi = self.layout.thrust_limits()
        f_scale = np.maximum(-lo, hi)
        b_lo, b_hi = force_budget(self.layout)
        tau_scale = np.maximum(np.maximum(-b_lo, b_hi), 1.0)   # 1 on an axis with no authority
        object.__setattr__(self, "_scales", (w, f_scale, tau_scale, power))

    def initial_state(self) -> AllocatorState:
        """Zero thrust at the layout's initial angles."""
        return AllocatorState(thrust=np.zeros(len(self.layout.thrusters)),
                              angles=self.layout.angles())

    def qp(self, tau: ArrayLike, state: AllocatorState, sides: ArrayLike | None = None
           ) -> AllocationQP:
        """The tick's QP in the form DAQP and Clarabel take (for checks against another solver).

        ``sides`` (one per thruster, read for rudders only; default
        :func:`rudder_sides` of the last thrusts): +1 ahead (column ``b(delta_0)``,
        ``f >= 0``), -1 astern (column ``[1, 0, -l_y]``, no angle gain, ``f <= 0``),
        0 open (column ``b(delta_0)``, the whole thrust range).
        """
        tau = _tau(tau)
        w, f_scale, tau_scale, power = self._scales
        L = self.layout
        lo, hi = L.thrust_limits()
        r = len(L.thrusters)
        for key in ("thrust", "angles"):
            v = np.asarray(getattr(state, key), dtype=float)
            if v.shape != (r,) or not np.all(np.isfinite(v)):
                raise ValueError(f"state.{key} must be {r} finite numbers (one per thruster), "
                                 f"got {getattr(state, key)!r}")
        f0 = np.clip(np.asarray(state.thrust, dtype=float), lo, hi)
        a0 = np.asarray(state.angles, dtype=float)
        side = rudder_sides(L, f0) if sides is None else np.asarray(sides, dtype=float)
        B0 = allocation_matrix(L, a0)
        az = L.steered_index
        for i, t in enumerate(L.thrusters):
            if isinstance(t, RudderPropeller) and side[i] < 0:
                B0[:, i] = t.column()           # astern: no rudder force
        G = np.column_stack([_angle_gain(L.thrusters[i], a0[i], f0[i], side[i], f_scale[i])
                             for i in az]) if az else np.zeros((3, 0))
        A = np.hstack([B0 * f_scale, G]) / tau_scale[:, None]
        b = tau / tau_scale
        rates = np.array([_rate(L.thrusters[i]) for i in az])
        d_max = rates * self.dt
        d_norm = np.where(d_max > 0, d_max, 1.0)
        x0 = f0 / f_scale
        if power is not None:
            w = power_weights(f0, f_scale, power[0], power[1], w)
        H = self.slack_weight * A.T @ A
        H[:r, :r] += np.diag(w) + self.change_weight * np.eye(r)
        w_a = np.array([self.rudder_weight if isinstance(L.thrusters[i], RudderPropeller)
                        else self.angle_weight for i in az])
        H[r:, r:] += np.diag(w_a / d_norm ** 2)
        q = -self.slack_weight * A.T @ b
        q[:r] -= self.change_weight * x0
        fdot = np.array([t.thrust_rate for t in L.thrusters])
        f_lo = np.maximum(lo, f0 - fdot * self.dt)
        f_hi = np.minimum(hi, f0 + fdot * self.dt)
        for i, t in enumerate(L.thrusters):   # a rudder-propeller keeps its thrust's side
            if isinstance(t, RudderPropeller):
                if side[i] > 0:
                    f_lo[i] = max(f_lo[i], 0.0)
                elif side[i] < 0:
                    f_hi[i] = min(f_hi[i], 0.0)
        x_lo, x_hi = f_lo / f_scale, f_hi / f_scale
        d_lo, d_hi = -d_max.copy(), d_max.copy()
        a_min, a_max = L.angle_limits()
        for k, i in enumerate(az):
            t = L.thrusters[i]
            if not (isinstance(t, AzimuthThruster) and t.free_rotation):
                d_lo[k] = max(d_lo[k], a_min[i] - a0[i])
                d_hi[k] = min(d_hi[k], a_max[i] - a0[i])
        return AllocationQP(H=2.0 * H, q=2.0 * q, lower=np.concatenate([x_lo, d_lo]),
                            upper=np.concatenate([x_hi, d_hi]), f_scale=f_scale)

    def commands(self, z: ArrayLike, problem: AllocationQP, tau: ArrayLike,
                 state: AllocatorState) -> Allocation:
        """Turn a QP solution ``z`` into thrusts and angles (clipped to the bounds exactly)."""
        z = np.clip(np.asarray(z, dtype=float), problem.lower, problem.upper)
        r = len(self.layout.thrusters)
        f = z[:r] * problem.f_scale
        angles = np.asarray(state.angles, dtype=float).copy()
        for k, i in enumerate(self.layout.steered_index):
            angles[i] += z[r + k]
        return Allocation(thrust=f, angles=angles, tau_demanded=_tau(tau),
                          tau_allocated=layout_force(self.layout, f, angles))

    def allocate(self, tau: ArrayLike, state: AllocatorState) -> Allocation:
        """Solve the tick's QP with DAQP; ``Allocation.state()`` is the next tick's state.

        ``tau_allocated`` is the true (not linearised) force of the commands,
        :func:`~shiptrack.world.thrusters.layout_force`.
        """
        import daqp  # the `alloc` extra; imported on first use

        def solve(p: AllocationQP) -> Array:
            n = p.q.size
            x, _, flag, _ = daqp.solve(p.H, p.q, np.zeros((0, n)), p.upper, p.lower,
                                       np.zeros(n, dtype=np.int32))
            if flag < 1:
                raise RuntimeError(f"DAQP failed (exit flag {flag}) on tau = {tau!r}")
            return np.asarray(x, dtype=float)

        z, p = self.solve_tick(tau, state, solve)
        return self.commands(z, p, tau, state)

    def solve_tick(self, tau: ArrayLike, state: AllocatorState, solve
                   ) -> tuple[Array, AllocationQP]:
        """The tick's solution ``(z, problem)``, with the rudder-propellers' sides settled.

        ``solve(problem)`` returns the minimiser of one :class:`AllocationQP`.  The
        first QP has each rudder-propeller on the side of its last thrust, an idle one
        (``f_0 = 0``) open with its forward column.  When that puts an idle one astern,
        the forward column was wrong for it: the QP is solved twice more, once with
        every idle one ahead (``f >= 0``) and once with those astern in the first
        solution astern (``f <= 0``, no rudder force) and the others ahead, and the one
        with the lower objective ``1/2 z'Hz + q'z`` is kept (the two have the same
        constant term).  Comparing the objectives keeps an idle rudder from staying
        idle for ever: ahead, it can still be turned.
        """
        L = self.layout
        p = self.qp(tau, state)
        z = solve(p)
        lo, hi = L.thrust_limits()
        side = rudder_sides(L, np.clip(np.asarray(state.thrust, dtype=float), lo, hi))
        idle = [i for i, t in enumerate(L.thrusters)
                if isinstance(t, RudderPropeller) and side[i] == 0]
        if not any(z[i] < -SIDE_TOL for i in idle):
            return z, p
        best = None
        for astern in ((), tuple(i for i in idle if z[i] < -SIDE_TOL)):
            trial = side.copy()
            for i in idle:
                trial[i] = -1.0 if i in astern else 1.0
            pt = self.qp(tau, state, trial)
            zt = np.clip(solve(pt), pt.lower, pt.upper)
            value = 0.5 * zt @ pt.H @ zt + pt.q @ zt
            if best is None or value < best[0]:
                best = (value, zt, pt)
        return best[1], best[2]
