"""The thrusters of a layout as a loop block: shaft speeds, azimuth and rudder angles over a hold.

:class:`ThrusterDynamics` is the plant-side block between the allocation
(:mod:`shiptrack.control.allocators`) and the hull.  Its state is each
thruster's shaft speed ``n`` (rev/s) and angle ``alpha`` (rad; 0 for fixed
thrusters); a tick's command is each thruster's thrust ``f_c`` (N) and angle
``alpha_c`` (rad), held for the period ``h``.  Over the hold:

* the shaft speed command is ``n_c = sign(f_c) sqrt(|f_c| / K_T)``
  (:meth:`~shiptrack.world.thrusters.Shaft.speed_for_thrust`, the inverse of
  ``T = K_T n |n|``), and the shaft speed follows its first-order,
  acceleration-limited law in closed form
  (:func:`~shiptrack.world.thrusters.lag_rate_step`: ``n(s) = n_c* + (n_0 -
  n_c*) exp(-s/T_n)`` without an acceleration limit);
* an azimuth's angle follows its slew-limited law in closed form (a ramp at
  ``angle_rate``, then the lag; a pure slew for ``angle_time_constant = 0``),
  and so does a rudder's angle ``delta`` (``rudder_rate``,
  ``rudder_time_constant``, the command clipped to ``|delta| <= rudder_max``);
* the force on the hull is ``tau(s) = B(alpha(s)) T(n(s))`` with ``T(n) =
  K_T n |n|`` (Fossen 2021, ch. 11.2; ``thrConfig.m``); a rudder-propeller's
  column is ``b(delta(s))`` for forward thrust and ``[1, 0, -l_y]`` astern
  (:meth:`~shiptrack.world.thrusters.RudderPropeller.force_column`: lift and
  drag in the slipstream, inflow ``u_a = 0``; the force stays continuous at
  ``T = 0``, where the shaft's zero crossing is already a kink).

The loop evaluates :meth:`ThrusterSegment.__call__` at every stage of its
integrator, so the thruster states are integrated with the plant exactly (their
closed form), and it splits the integration at the ramp ends
(:attr:`ThrusterSegment.kinks`).  Power is ``P = 2 pi K_Q |n|^3`` per shaft
(:meth:`~shiptrack.world.thrusters.Shaft.power`); the energy of a hold is its
integral, by Gauss-Legendre quadrature on each smooth piece
(:meth:`ThrusterSegment.energy`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.world.thrusters import (
    AzimuthThruster,
    RudderPropeller,
    ThrusterLayout,
    force_budget,
    layout_force,
)

__all__ = ["ThrusterDynamics", "ThrusterState", "ThrusterCommand", "ThrusterSegment",
           "lag_response"]

Array = NDArray[np.float64]

#: Gauss-Legendre nodes and weights on [0, 1] for the energy of one smooth piece.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


@dataclass(frozen=True, eq=False)
class ThrusterState:
    """Shaft speed (rev/s) and angle (rad) of each thruster, in the layout's order."""

    speed: Array
    angle: Array


@dataclass(frozen=True, eq=False)
class ThrusterCommand:
    """One tick's commands: thrust (N) and angle (rad) per thruster, in the layout's order."""

    thrust: Array
    angle: Array


def lag_response(x0: Array, target: Array, time_constant: Array, rate_max: Array,
                 s: float) -> Array:
    """Vectorised :func:`~shiptrack.world.thrusters.lag_rate_step` at time ``s`` of a hold.

    ``x' = clip((target - x)/T, -r, r)`` from ``x0``: a ramp at ``r`` while
    ``|target - x| > r T``, then ``target - e exp(-(s - t_ramp)/T)``; ``T = 0``
    a pure slew that stops at the target, and with ``r = inf`` as well the target
    at once.
    """
    e = target - x0
    mag = np.abs(e)
    sign = np.sign(e)
    T, r = time_constant, rate_max
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        band = np.where(np.isinf(r), np.inf, r * T)          # |gap| below which the lag governs
        t_ramp = np.where(np.isinf(r) | (r == 0), 0.0, np.maximum(mag - band, 0.0) / r)
        t_ramp = np.where(r == 0, np.inf, t_ramp)            # rate 0: the value never moves
        ramp = x0 + sign * np.minimum(np.where(np.isinf(r), np.inf, r * s), mag)
        e0 = np.minimum(mag, band)                           # the gap when the lag takes over
        decay = np.exp(-np.maximum(s - t_ramp, 0.0) / np.where(T > 0, T, 1.0))
        lag = target - sign * e0 * decay
    out = np.where((T == 0.0) | ((t_ramp > 0) & (s <= t_ramp)), ramp, lag)
    return np.where(mag == 0.0, x0, out)


def _ramp_end(x0: Array, target: Array, time_constant: Array, rate_max: Array) -> Array:
    """When the rate-limited ramp of :func:`lag_response` ends (0: no ramp), s."""
    mag = np.abs(target - x0)
    r, T = rate_max, time_constant
    with np.errstate(invalid="ignore", divide="ignore"):
        tr = np.maximum(mag - np.where(np.isinf(r), 0.0, r * T), 0.0) / np.where(r == 0, 1.0, r)
    return np.where(np.isinf(r) | (mag == 0) | (r == 0), 0.0, tr)


def _zero_crossing(x0: Array, target: Array, time_constant: Array, rate_max: Array) -> Array:
    """When :func:`lag_response` from ``x0`` crosses 0 towards a target of the other sign
    (``inf``: never), s.  In the ramp: ``|x0| / r``; in the lag, from ``x_r`` at the
    ramp end ``t_r``: ``t_r + T ln((x_r - target) / -target)``."""
    out = np.full(x0.shape, np.inf)
    crosses = (x0 * target < 0)
    tr = _ramp_end(x0, target, time_constant, rate_max)
    with np.errstate(invalid="ignore", divide="ignore"):
        in_ramp = crosses & (tr > 0) & (np.abs(x0) / rate_max <= tr)
        out = np.where(in_ramp, np.abs(x0) / rate_max, out)
        x_r = np.where(tr > 0, x0 + np.sign(target - x0) * rate_max * tr, x0)
        lag = crosses & ~in_ramp & (time_constant > 0) & (x_r * target < 0)
        t_lag = tr + time_constant * np.log((x_r - target) / -target)
        out = np.where(lag, t_lag, out)
    return out


@dataclass(frozen=True, eq=False)
class ThrusterSegment:
    """The thrusters over one hold of ``dt`` s (closed form; see the module docstring)."""

    dynamics: ThrusterDynamics
    start: ThrusterState
    speed_target: Array
    angle_target: Array
    dt: float

    def speed(self, s: float) -> Array:
        """Shaft speeds at ``s`` in ``[0, dt]``, rev/s (clipped to the rpm limits)."""
        d = self.dynamics
        n = lag_response(self.start.speed, self.speed_target, d._shaft_T, d._shaft_a, s)
        return np.clip(n, d._n_min, d._n_max)

    def angle(self, s: float) -> Array:
        """Angles at ``s``, rad (fixed thrusters: their angle)."""
        d = self.dynamics
        return lag_response(self.start.angle, self.angle_target, d._angle_T, d._angle_r, s)

    def thrust(self, s: float) -> Array:
        """Thrust ``T = K_T n |n|`` at ``s``, N per thruster."""
        n = self.speed(s)
        k = np.where(n >= 0, self.dynamics._kt_f, self.dynamics._kt_r)
        return k * n * np.abs(n)

    def power(self, s: float) -> Array:
        """Shaft power ``2 pi K_Q |n|^3`` at ``s``, W per thruster (NaN without ``K_Q``)."""
        n = self.speed(s)
        k = np.where(n >= 0, self.dynamics._kq_f, self.dynamics._kq_r)
        return 2.0 * math.pi * k * np.abs(n) ** 3

    def __call__(self, s: float) -> Array:
        """The force on the hull ``B(alpha(s)) T(n(s))`` (N, N, N m), body frame."""
        return self.dynamics.force(self.thrust(s), self.angle(s))

    @property
    def end(self) -> ThrusterState:
        """The thrusters' state at ``dt``: the next hold's start."""
        return ThrusterState(speed=self.speed(self.dt), angle=self.angle(self.dt))

    @property
    def kinks(self) -> Array:
        """Times in ``(0, dt)`` where the force is not smooth, sorted: a shaft's ramp end or
        zero crossing (``T = K n|n|`` has a jump in its second derivative at ``n = 0``), an
        angle's slew end."""
        d = self.dynamics
        times = []
        for x0, tgt, T, r in ((self.start.speed, self.speed_target, d._shaft_T, d._shaft_a),
                              (self.start.angle, self.angle_target, d._angle_T, d._angle_r)):
            times.append(_ramp_end(x0, tgt, T, r))
        times.append(_zero_crossing(self.start.speed, self.speed_target, d._shaft_T,
                                    d._shaft_a))
        k = np.concatenate(times)
        return np.unique(k[(k > 0) & (k < self.dt)])

    def energy(self) -> Array:
        """``int_0^dt P_i(s) ds`` per thruster, J (8-point Gauss-Legendre per smooth piece)."""
        edges = np.concatenate(([0.0], self.kinks, [self.dt]))
        total = np.zeros(self.start.speed.size)
        for a, b in zip(edges[:-1], edges[1:]):
            for x, w in zip(_GL_X, _GL_W):
                total += (b - a) * w * self.power(a + (b - a) * x)
        return total


def _angle_dynamics(t) -> tuple[float, float]:
    """``(time constant, rate limit)`` of a thruster's angle (a fixed one: ``(0, 0)``)."""
    if isinstance(t, AzimuthThruster):
        return t.angle_time_constant, t.angle_rate
    if isinstance(t, RudderPropeller):
        return t.rudder_time_constant, t.rudder_rate
    return 0.0, 0.0


@dataclass(frozen=True, eq=False)
class ThrusterDynamics:
    """The thrusters of a :class:`~shiptrack.world.thrusters.ThrusterLayout` as a block.

    ``initial_state()`` is every shaft at rest at the layout's initial angles;
    ``segment(state, command, dt)`` is the hold (:class:`ThrusterSegment`).
    A rudder's angle is its ``angle`` (rad); its force is that of
    :func:`~shiptrack.world.thrusters.layout_force` (slipstream inflow only).
    A shaft without ``kq_*`` has NaN power.
    """

    layout: ThrusterLayout
    _arrays: tuple = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.layout, ThrusterLayout):
            raise TypeError(f"layout must be a ThrusterLayout, got {type(self.layout).__name__}")
        th = self.layout.thrusters
        nan = float("nan")
        arrays = dict(
            _shaft_T=np.array([t.shaft.time_constant for t in th]),
            _shaft_a=np.array([t.shaft.accel_max for t in th]),
            _n_min=np.array([t.shaft.n_min for t in th]),
            _n_max=np.array([t.shaft.n_max for t in th]),
            _kt_f=np.array([t.shaft.kt_forward for t in th]),
            _kt_r=np.array([t.shaft.kt_reverse for t in th]),
            _kq_f=np.array([nan if t.shaft.kq_forward is None else t.shaft.kq_forward
                            for t in th]),
            _kq_r=np.array([nan if t.shaft.kq_reverse is None else t.shaft.kq_reverse
                            for t in th]),
            # a fixed thruster: an angle that never moves (rate 0, no lag)
            _angle_T=np.array([_angle_dynamics(t)[0] for t in th]),
            _angle_r=np.array([_angle_dynamics(t)[1] for t in th]),
        )
        for name, value in arrays.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_arrays", tuple(arrays))

    @property
    def names(self) -> tuple[str, ...]:
        """Thruster names, in the layout's order."""
        return self.layout.names

    @property
    def budget(self) -> tuple[Array, Array]:
        """The layout's per-axis force budget ``(tau_min, tau_max)`` (N, N, N m;
        :func:`~shiptrack.world.thrusters.force_budget`)."""
        return force_budget(self.layout)

    def initial_state(self) -> ThrusterState:
        """Shafts at rest, angles at the layout's initial angles."""
        return ThrusterState(speed=np.zeros(len(self.layout.thrusters)),
                             angle=self.layout.angles())

    def force(self, thrust: ArrayLike, angle: ArrayLike) -> Array:
        """``B(alpha) f`` (N, N, N m) for thrusts ``f`` (N) at angles ``alpha`` (rad); a
        rudder's column by the sign of its thrust
        (:func:`~shiptrack.world.thrusters.layout_force`)."""
        return layout_force(self.layout, thrust, angle)

    def speed_command(self, thrust: ArrayLike) -> Array:
        """The shaft speed for each commanded thrust (inverse of ``K_T n|n|``), rev/s."""
        return np.array([t.shaft.speed_for_thrust(float(f))
                         for t, f in zip(self.layout.thrusters, np.asarray(thrust, float))])

    def angle_command(self, state: ThrusterState, angle: ArrayLike) -> Array:
        """Each azimuth's angle target in the frame of its angle (shorter way, or clipped);
        each rudder's command clipped to ``[-rudder_max, rudder_max]``."""
        out = np.asarray(state.angle, dtype=float).copy()
        a = np.asarray(angle, dtype=float)
        for i, t in enumerate(self.layout.thrusters):
            if isinstance(t, AzimuthThruster):
                out[i] = t.angle_target(float(state.angle[i]), float(a[i]))
            elif isinstance(t, RudderPropeller):
                out[i] = min(max(float(a[i]), -t.rudder_max), t.rudder_max)
        return out

    def at_limit(self, command: ThrusterCommand) -> NDArray[np.bool_]:
        """Whether each commanded thrust is at (or past) its shaft's thrust limit."""
        lo, hi = self.layout.thrust_limits()
        f = np.asarray(command.thrust, dtype=float)
        tol = 1e-9 * np.maximum(hi, -lo)
        return (f >= hi - tol) | ((lo < 0) & (f <= lo + tol))

    def segment(self, state: ThrusterState, command: ThrusterCommand, dt: float
                ) -> ThrusterSegment:
        """The thrusters over a hold of ``dt`` s for a held ``command``."""
        f = np.asarray(command.thrust, dtype=float)
        r = len(self.layout.thrusters)
        if f.shape != (r,) or not np.all(np.isfinite(f)):
            raise ValueError(f"command.thrust must be {r} finite numbers (N), got {f!r}")
        return ThrusterSegment(dynamics=self, start=state, speed_target=self.speed_command(f),
                               angle_target=self.angle_command(state, command.angle),
                               dt=float(dt))
