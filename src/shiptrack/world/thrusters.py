"""Thruster models and layouts: shafts, azimuths, rudders, configuration matrix.

Models with explicit state, for the allocation of
:mod:`shiptrack.control.allocation` and the loop block of
:mod:`shiptrack.world.propulsion`.  See ``docs/thrusters.md``.

Units
-----
SI inside: shaft speed ``n`` in rev/s, thrust in N, torque in N m, power in W,
angles in rad.  Sources (MSS ``SIMsupply.m``) give thrust coefficients per
RPM^2; :func:`per_rpm2` converts (``K [N/(rev/s)^2] = 3600 K [N/RPM^2]``).

Models (Fossen 2021, *Handbook of Marine Craft Hydrodynamics and Motion
Control*, 2nd ed.: its propeller and rudder models, and ch. 11.2 (allocation,
as ``SIMsupply.m`` cites it; other section and equation numbers not checked here);
MSS ``SIMsupply.m`` and ``thrConfig.m``)
------
* thrust ``T = K_T n |n|`` with ``K_T = kt_forward`` for ``n >= 0`` and
  ``kt_reverse`` for ``n < 0`` (Fossen 2021, ``K_T rho D^4`` lumped);
* torque ``Q = K_Q n |n|`` (likewise), power ``P = 2 pi n Q = 2 pi K_Q |n|^3 >= 0``;
* shaft speed ``n' = clip((n_c* - n) / T_n, -a, a)`` with ``n_c* = clip(n_c,
  n_min, n_max)`` and ``a`` the shaft acceleration limit (``inf``: none, as in
  ``SIMsupply.m``, ``ndot = (n_c - n)/T_n``);
* azimuth angle and rudder angle: the same first-order, rate-limited law on
  the angle (time constant 0 gives a pure slew at the rate limit);
* configuration matrix columns (``thrConfig.m``, Fossen 2021 ch. 11.2):
  main propeller ``[1, 0, -l_y]``, tunnel ``[0, 1, l_x]``, azimuth at
  ``alpha``: ``[cos a, sin a, l_x sin a - l_y cos a]``;
* rudder behind a propeller: see :class:`RudderPropeller`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LayoutError", "Shaft", "MainPropeller", "TunnelThruster", "AzimuthThruster",
    "RudderPropeller", "ThrusterLayout", "lag_rate_step", "lag_rate", "per_rpm2",
    "configuration_column", "configuration_matrix", "layout_force", "allocation_matrix",
    "force_budget", "force_rate_budget",
    "parse_layout",
    "supply_vessel_layout", "THRUSTER_KEYS",
]

Array = NDArray[np.float64]
RPM = 1.0 / 60.0  # rev/s per RPM


class LayoutError(ValueError):
    """A thruster or layout parameter is bad; the message names the key."""


def per_rpm2(k_rpm2: float) -> float:
    """Convert a coefficient per RPM^2 to per (rev/s)^2: ``K * 60^2``."""
    return float(k_rpm2) * 3600.0


# --------------------------------------------------------------------------- first-order law
def lag_rate(x: float, target: float, time_constant: float, rate_max: float) -> float:
    """Continuous rate ``x' = clip((target - x)/T, -r, r)`` (``T = 0``: ``r sign(target - x)``)."""
    e = target - x
    if time_constant == 0.0:
        return 0.0 if e == 0.0 else math.copysign(rate_max, e)
    return float(min(max(e / time_constant, -rate_max), rate_max))


def lag_rate_step(x: float, target: float, time_constant: float, rate_max: float,
                  dt: float) -> float:
    """Exact solution of :func:`lag_rate` after ``dt`` for a held ``target``.

    A ramp at ``rate_max`` while ``|target - x| > rate_max T`` (the rate limit
    binds), then the exponential ``target - e exp(-t/T)``.  With ``T = 0`` a
    pure slew that stops at the target.  The result lies between ``x`` and
    ``target``.
    """
    e = target - x
    if e == 0.0 or dt <= 0.0:
        return float(x)
    s = math.copysign(1.0, e)
    band = rate_max * time_constant          # |e| below which the lag governs
    t_ramp = (abs(e) - band) / rate_max if abs(e) > band else 0.0
    if dt <= t_ramp or time_constant == 0.0:
        step = min(rate_max * dt, abs(e))
        return float(x + s * step)
    e0 = abs(e) - rate_max * t_ramp if t_ramp > 0.0 else abs(e)   # = band after a ramp
    return float(target - s * e0 * math.exp(-(dt - t_ramp) / time_constant))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------- shaft
def _positive(name: str, value: float, *, allow_zero: bool = False, allow_inf: bool = False):
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and not math.isnan(value) and (allow_inf or math.isfinite(value))
          and (value >= 0 if allow_zero else value > 0))
    if not ok:
        low = ">= 0" if allow_zero else "> 0"
        raise LayoutError(f"{name} must be a number {low}" + (" (inf allowed)" if allow_inf else "")
                          + f", got {value!r}")


@dataclass(frozen=True)
class Shaft:
    """A propeller shaft: thrust and torque coefficients, speed limits and dynamics.

    Attributes
    ----------
    kt_forward, kt_reverse : float
        Thrust coefficients, N/(rev/s)^2 (``T = K_T n|n|``; reverse for ``n < 0``).
    n_max : float
        Largest forward shaft speed, rev/s (> 0).
    n_min : float
        Largest reverse speed as a negative number, rev/s (<= 0; 0: no reverse).
    time_constant : float
        Shaft-speed time constant ``T_n``, s (>= 0).
    accel_max : float
        Shaft acceleration limit, rev/s^2 (``inf``: none).
    kq_forward, kq_reverse : float or None
        Torque coefficients, N m/(rev/s)^2 (``Q = K_Q n|n|``); ``None``: the
        source gives none and :meth:`power` raises.
    """

    kt_forward: float
    kt_reverse: float
    n_max: float
    n_min: float
    time_constant: float = 0.0
    accel_max: float = math.inf
    kq_forward: float | None = None
    kq_reverse: float | None = None

    def __post_init__(self):
        _positive("kt_forward", self.kt_forward)
        _positive("kt_reverse", self.kt_reverse, allow_zero=True)
        _positive("n_max", self.n_max)
        if not (isinstance(self.n_min, (int, float)) and math.isfinite(self.n_min)
                and self.n_min <= 0):
            raise LayoutError(f"n_min must be a finite number <= 0 rev/s (the reverse limit), "
                              f"got {self.n_min!r}")
        _positive("time_constant", self.time_constant, allow_zero=True)
        _positive("accel_max", self.accel_max, allow_inf=True)
        for key in ("kq_forward", "kq_reverse"):
            if getattr(self, key) is not None:
                _positive(key, getattr(self, key), allow_zero=True)

    def thrust(self, n: float) -> float:
        """``T = K_T n |n|``, N."""
        k = self.kt_forward if n >= 0 else self.kt_reverse
        return float(k * n * abs(n))

    @property
    def thrust_max(self) -> float:
        """Largest forward thrust ``K_T,f n_max^2``, N."""
        return self.kt_forward * self.n_max ** 2

    @property
    def thrust_min(self) -> float:
        """Largest reverse thrust as a negative number ``-K_T,r n_min^2``, N."""
        return -self.kt_reverse * self.n_min ** 2

    def speed_for_thrust(self, thrust: float) -> float:
        """Inverse of :meth:`thrust`: ``n = sign(T) sqrt(|T|/K_T)``, clipped to the limits."""
        if thrust >= 0:
            n = math.sqrt(thrust / self.kt_forward)
        else:
            n = -math.sqrt(-thrust / self.kt_reverse) if self.kt_reverse > 0 else 0.0
        return float(min(max(n, self.n_min), self.n_max))

    def torque(self, n: float) -> float:
        """``Q = K_Q n |n|``, N m."""
        k = self.kq_forward if n >= 0 else self.kq_reverse
        if k is None:
            raise LayoutError("kq_forward/kq_reverse not given: no torque or power model")
        return float(k * n * abs(n))

    def power(self, n: float) -> float:
        """Shaft power ``P = 2 pi n Q = 2 pi K_Q |n|^3``, W (Fossen 2021)."""
        return float(2.0 * math.pi * n * self.torque(n))

    def command_clip(self, n_c: float) -> float:
        """The commanded speed clipped to ``[n_min, n_max]``."""
        return float(min(max(n_c, self.n_min), self.n_max))

    def speed_rate(self, n: float, n_c: float) -> float:
        """Continuous ``n' = clip((clip(n_c) - n)/T_n, -a, a)``, rev/s^2."""
        return lag_rate(n, self.command_clip(n_c), self.time_constant, self.accel_max)

    def step(self, n: float, n_c: float, dt: float) -> float:
        """Exact shaft speed after ``dt`` for a held command ``n_c``, rev/s.

        ``n(dt) = n_c* + (n - n_c*) exp(-dt/T_n)`` without an acceleration
        limit; with one, :func:`lag_rate_step`.  Clipped to the rpm limits.
        """
        target = self.command_clip(n_c)
        if self.time_constant == 0.0 and math.isinf(self.accel_max):
            return target
        out = lag_rate_step(n, target, self.time_constant, self.accel_max, dt)
        return float(min(max(out, self.n_min), self.n_max))


# --------------------------------------------------------------------------- thrusters
@dataclass(frozen=True)
class MainPropeller:
    """Fixed main propeller at ``(l_x, l_y)`` pushing along +x: column ``[1, 0, -l_y]``."""

    name: str
    l_x: float
    l_y: float
    shaft: Shaft
    thrust_rate: float = math.inf   # N/s, limit on the allocator's thrust change
    kind = "main"

    def column(self, alpha: float = 0.0) -> Array:
        return np.array([1.0, 0.0, -self.l_y])


@dataclass(frozen=True)
class TunnelThruster:
    """Tunnel thruster at ``(l_x, l_y)`` pushing along +y: column ``[0, 1, l_x]``."""

    name: str
    l_x: float
    l_y: float
    shaft: Shaft
    thrust_rate: float = math.inf
    kind = "tunnel"

    def column(self, alpha: float = 0.0) -> Array:
        return np.array([0.0, 1.0, self.l_x])


@dataclass(frozen=True)
class AzimuthThruster:
    """Azimuth thruster: thrust along angle ``alpha`` from +x (towards +y).

    Column ``[cos a, sin a, l_x sin a - l_y cos a]`` (``thrConfig.m``).  The
    angle follows :func:`lag_rate_step` towards its command with slew-rate
    limit ``angle_rate`` (rad/s) and time constant ``angle_time_constant``
    (0: pure slew), inside ``[angle_min, angle_max]`` (default: free
    rotation, the command taken along the shorter way round).
    """

    name: str
    l_x: float
    l_y: float
    shaft: Shaft
    angle_rate: float
    angle: float = 0.0                     # initial angle, rad
    angle_time_constant: float = 0.0
    angle_min: float = -math.inf
    angle_max: float = math.inf
    thrust_rate: float = math.inf
    kind = "azimuth"

    def __post_init__(self):
        _positive("angle_rate", self.angle_rate, allow_zero=True)
        _positive("angle_time_constant", self.angle_time_constant, allow_zero=True)
        if self.free_rotation != (math.isinf(self.angle_min) and math.isinf(self.angle_max)):
            raise LayoutError("angle_min and angle_max must be given together")
        if not self.free_rotation and not (self.angle_min < self.angle_max):
            raise LayoutError(f"angle_min must be < angle_max, got {self.angle_min!r} >= "
                              f"{self.angle_max!r}")
        if not self.free_rotation and not (self.angle_min <= self.angle <= self.angle_max):
            raise LayoutError(f"angle {self.angle!r} outside [angle_min, angle_max]")

    @property
    def free_rotation(self) -> bool:
        return math.isinf(self.angle_min) or math.isinf(self.angle_max)

    def column(self, alpha: float) -> Array:
        return np.array([math.cos(alpha), math.sin(alpha),
                         self.l_x * math.sin(alpha) - self.l_y * math.cos(alpha)])

    def column_derivative(self, alpha: float) -> Array:
        """``d column / d alpha = [-sin a, cos a, l_x cos a + l_y sin a]``."""
        return np.array([-math.sin(alpha), math.cos(alpha),
                         self.l_x * math.cos(alpha) + self.l_y * math.sin(alpha)])

    def angle_target(self, alpha: float, alpha_c: float) -> float:
        """The command in the frame of ``alpha``: shorter way round, or clipped to the range."""
        if self.free_rotation:
            return alpha + _wrap(alpha_c - alpha)
        return float(min(max(alpha_c, self.angle_min), self.angle_max))

    def angle_rate_of(self, alpha: float, alpha_c: float) -> float:
        """Continuous ``alpha'``, rad/s."""
        return lag_rate(alpha, self.angle_target(alpha, alpha_c), self.angle_time_constant,
                        self.angle_rate)

    def angle_step(self, alpha: float, alpha_c: float, dt: float) -> float:
        """Exact angle after ``dt`` for a held command (slew-limited ramp, then lag)."""
        return lag_rate_step(alpha, self.angle_target(alpha, alpha_c),
                             self.angle_time_constant, self.angle_rate, dt)


@dataclass(frozen=True)
class RudderPropeller:
    """A rudder in the slipstream of a fixed propeller at ``(l_x, l_y)``.

    Rudder angle ``delta`` (rad, positive deflects the rudder's force to +y)
    follows :func:`lag_rate_step` with rate limit ``rudder_rate`` inside
    ``[-rudder_max, rudder_max]``.  Forces, a stated simple form after Fossen
    (2021, lift and drag of a foil in the propeller race):

    * inflow speed at the rudder from momentum (actuator-disk) theory,
      ``U_R^2 = u_a^2 + 8 T / (rho pi D_p^2)`` for ``T > 0`` (``u_a``: the
      propeller's advance speed; ``U_R = |u_a|`` when ``T <= 0``);
    * lift ``L = 1/2 rho A_R C_L,delta delta U_R^2`` (linear lift slope),
      drag ``D_R = 1/2 rho A_R (C_D0 + C_L,delta delta^2) U_R^2``;
    * ``tau = [T - D_R, L, -l_y (T - D_R) + l_x L]``.

    :func:`configuration_matrix` (the rank check, :func:`force_budget`) uses
    the propeller's column ``[1, 0, -l_y]``.  In the loops and the allocators
    the inflow is the slipstream alone (``u_a = 0``, the bollard or low-speed
    case): then ``U_R^2 = 8 T/(rho pi D_p^2)`` and ``1/2 rho A_R U_R^2 =
    kappa T`` with ``kappa = A_R / A_p = 4 A_R / (pi D_p^2)`` (the actuator
    disk's far-wake dynamic pressure is ``T / A_p``), so the force is linear
    in the thrust along a direction set by the rudder angle:
    ``tau = b(delta) T`` for ``T > 0`` (:meth:`force_per_thrust`), and
    ``[1, 0, -l_y] T`` astern (no inflow over the rudder: no lift, no drag).
    """

    name: str
    l_x: float
    l_y: float
    shaft: Shaft
    rudder_max: float
    rudder_rate: float
    rudder_area: float
    propeller_diameter: float
    lift_slope: float = 2.0 * math.pi * 0.5      # C_L,delta per rad (aspect ratio ~ 1: ASSUMED)
    drag_coefficient: float = 0.01               # C_D0
    rudder_time_constant: float = 0.0
    rho: float = 1025.0
    thrust_rate: float = math.inf
    kind = "rudder"

    def __post_init__(self):
        if not (isinstance(self.rudder_max, (int, float)) and 0 < self.rudder_max <= math.pi / 2):
            raise LayoutError(f"rudder_max must be in (0, pi/2] rad, got {self.rudder_max!r}")
        _positive("rudder_rate", self.rudder_rate)
        _positive("rudder_area", self.rudder_area)
        _positive("propeller_diameter", self.propeller_diameter)
        _positive("lift_slope", self.lift_slope)
        _positive("drag_coefficient", self.drag_coefficient, allow_zero=True)
        _positive("rudder_time_constant", self.rudder_time_constant, allow_zero=True)

    def column(self, alpha: float = 0.0) -> Array:
        return np.array([1.0, 0.0, -self.l_y])

    def rudder_step(self, delta: float, delta_c: float, dt: float) -> float:
        """Exact rudder angle after ``dt`` for a held command, rad."""
        target = min(max(delta_c, -self.rudder_max), self.rudder_max)
        return lag_rate_step(delta, target, self.rudder_time_constant, self.rudder_rate, dt)

    def rudder_rate_of(self, delta: float, delta_c: float) -> float:
        target = min(max(delta_c, -self.rudder_max), self.rudder_max)
        return lag_rate(delta, target, self.rudder_time_constant, self.rudder_rate)

    def inflow_speed_sq(self, thrust: float, u_a: float) -> float:
        """``U_R^2`` (m^2/s^2), momentum theory (see the class docstring)."""
        extra = 8.0 * thrust / (self.rho * math.pi * self.propeller_diameter ** 2)
        return float(u_a * u_a + max(extra, 0.0))

    @property
    def slipstream_gain(self) -> float:
        """``kappa = A_R / A_p = 4 A_R / (pi D_p^2)``: the rudder's dynamic pressure
        ``1/2 rho A_R U_R^2`` over the thrust ``T`` when ``u_a = 0`` (dimensionless)."""
        return 4.0 * self.rudder_area / (math.pi * self.propeller_diameter ** 2)

    def force_per_thrust(self, delta: float) -> Array:
        """``b(delta)``: the force per newton of forward thrust with ``u_a = 0``.

        ``b = [1 - kappa (C_D0 + C_L delta^2), kappa C_L delta, -l_y b_x + l_x b_y]``
        (``kappa``: :attr:`slipstream_gain`; :meth:`generalized_force` divided by
        ``T``), dimensionless, dimensionless, m.
        """
        k = self.slipstream_gain
        bx = 1.0 - k * (self.drag_coefficient + self.lift_slope * delta * delta)
        by = k * self.lift_slope * delta
        return np.array([bx, by, -self.l_y * bx + self.l_x * by])

    def force_per_thrust_derivative(self, delta: float) -> Array:
        """``d b / d delta = kappa C_L [-2 delta, 1, 2 l_y delta + l_x]``."""
        kc = self.slipstream_gain * self.lift_slope
        return np.array([-2.0 * kc * delta, kc, 2.0 * self.l_y * kc * delta + self.l_x * kc])

    def force_column(self, thrust: float, delta: float) -> Array:
        """The force per thrust for a thrust of this sign: :meth:`force_per_thrust` for
        ``T > 0``, ``[1, 0, -l_y]`` for ``T <= 0`` (astern: no rudder force)."""
        return self.force_per_thrust(delta) if thrust > 0.0 else self.column()

    def generalized_force(self, n: float, delta: float, u_a: float = 0.0) -> Array:
        """``tau = [T - D_R, L, -l_y (T - D_R) + l_x L]`` (N, N, N m)."""
        T = self.shaft.thrust(n)
        q = 0.5 * self.rho * self.rudder_area * self.inflow_speed_sq(T, u_a)
        lift = q * self.lift_slope * delta
        drag = q * (self.drag_coefficient + self.lift_slope * delta * delta)
        fx = T - drag
        return np.array([fx, lift, -self.l_y * fx + self.l_x * lift])


Thruster = MainPropeller | TunnelThruster | AzimuthThruster | RudderPropeller


def configuration_column(thruster: Thruster, alpha: float = 0.0) -> Array:
    """The column of ``B`` for one thruster (azimuth at angle ``alpha``)."""
    return thruster.column(alpha)


# --------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class ThrusterLayout:
    """A vessel's thrusters, validated.

    ``underactuated = True`` admits a layout whose attainable directions span
    fewer than 3 dimensions (e.g. a single propeller and rudder).  ``weights``:
    one allocation weight ``> 0`` per thruster (the vessel file's ``weight``;
    ``None``: all 1), a factor on the QP's thrust weight ``w_i`` and the pseudo-inverse's
    ``W`` (a larger weight uses that thruster less).
    """

    thrusters: tuple
    underactuated: bool = False
    name: str = ""
    weights: tuple[float, ...] | None = None
    rank: int = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "thrusters", tuple(self.thrusters))
        if not self.thrusters:
            raise LayoutError("thrusters: a layout needs at least one thruster")
        if self.weights is not None:
            w = tuple(float(x) for x in self.weights)
            if len(w) != len(self.thrusters) or not all(math.isfinite(x) and x > 0 for x in w):
                raise LayoutError(f"thrusters.weight: one finite weight > 0 per thruster "
                                  f"({len(self.thrusters)}), got {self.weights!r}")
            object.__setattr__(self, "weights", w)
        for t in self.thrusters:
            if not isinstance(t, (MainPropeller, TunnelThruster, AzimuthThruster,
                                  RudderPropeller)):
                raise LayoutError(f"thrusters: {t!r} is not a thruster (MainPropeller, "
                                  "TunnelThruster, AzimuthThruster or RudderPropeller)")
        names = [t.name for t in self.thrusters]
        for name in names:
            if names.count(name) > 1:
                raise LayoutError(f"thrusters.name: duplicate name {name!r}")
        cols = []
        for t in self.thrusters:
            if isinstance(t, AzimuthThruster) and t.angle_rate > 0.0:
                if t.free_rotation or t.angle_max - t.angle_min >= math.pi:
                    cols += [t.column(0.0), t.column(math.pi / 2)]
                else:
                    cols += [t.column(t.angle_min), t.column(t.angle_max)]
            else:
                cols.append(t.column(getattr(t, "angle", 0.0)))
        rank = int(np.linalg.matrix_rank(np.array(cols).T, tol=1e-9))
        object.__setattr__(self, "rank", rank)
        if rank < 3 and not self.underactuated:
            raise LayoutError(
                f"vessel.underactuated: the thrusters span only {rank} of the 3 axes "
                "(surge, sway, yaw); declare vessel.underactuated = true or add thrusters")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.thrusters)

    @property
    def azimuth_index(self) -> tuple[int, ...]:
        return tuple(i for i, t in enumerate(self.thrusters) if isinstance(t, AzimuthThruster))

    @property
    def steered_index(self) -> tuple[int, ...]:
        """Thrusters whose angle the allocation steers: azimuths and rudders, in order."""
        return tuple(i for i, t in enumerate(self.thrusters)
                     if isinstance(t, (AzimuthThruster, RudderPropeller)))

    def angle_limits(self) -> tuple[Array, Array]:
        """``(angle_min, angle_max)`` per thruster, rad: an azimuth's range (``-inf``,
        ``inf``: free), a rudder's ``-/+ rudder_max``, ``(0, 0)`` for fixed thrusters."""
        lo, hi = [], []
        for t in self.thrusters:
            if isinstance(t, AzimuthThruster):
                lo.append(t.angle_min)
                hi.append(t.angle_max)
            elif isinstance(t, RudderPropeller):
                lo.append(-t.rudder_max)
                hi.append(t.rudder_max)
            else:
                lo.append(0.0)
                hi.append(0.0)
        return np.array(lo, dtype=float), np.array(hi, dtype=float)

    def angles(self) -> Array:
        """Initial angles (rad): the azimuths' ``angle``, 0 for the others."""
        return np.array([getattr(t, "angle", 0.0) if isinstance(t, AzimuthThruster) else 0.0
                         for t in self.thrusters])

    def thrust_limits(self) -> tuple[Array, Array]:
        """``(f_min, f_max)`` per thruster, N, from the shafts' rpm limits."""
        return (np.array([t.shaft.thrust_min for t in self.thrusters]),
                np.array([t.shaft.thrust_max for t in self.thrusters]))


def configuration_matrix(layout: ThrusterLayout, angles=None) -> Array:
    """``B(alpha)`` (3 x r): ``tau = B(alpha) f`` (Fossen 2021 ch. 11.2, ``thrConfig.m``).

    ``angles`` (rad, one per thruster; read only for azimuths) defaults to
    :meth:`ThrusterLayout.angles`.
    """
    a = layout.angles() if angles is None else np.asarray(angles, dtype=float)
    return np.column_stack([t.column(float(a[i])) for i, t in enumerate(layout.thrusters)])


def layout_force(layout: ThrusterLayout, thrust: ArrayLike, angles: ArrayLike) -> Array:
    """The force on the hull ``sum_i tau_i(f_i, alpha_i)`` (N, N, N m).

    ``B(alpha) f`` for mains, tunnels and azimuths; a rudder-propeller gives
    ``b(delta) f`` for ``f > 0`` and ``[1, 0, -l_y] f`` astern
    (:meth:`RudderPropeller.force_column`; inflow ``u_a = 0``).
    """
    f = np.asarray(thrust, dtype=float)
    a = np.asarray(angles, dtype=float)
    out = np.zeros(3)
    for i, t in enumerate(layout.thrusters):
        if isinstance(t, RudderPropeller):
            out += t.force_column(float(f[i]), float(a[i])) * f[i]
        else:
            out += t.column(float(a[i])) * f[i]
    return out


def allocation_matrix(layout: ThrusterLayout, angles=None) -> Array:
    """The force per thrust the allocators use (3 x r): :func:`configuration_matrix`
    with each rudder's forward column ``b(delta)`` (:meth:`RudderPropeller.force_per_thrust`)
    at its angle; exact for every thrust except a rudder's astern thrust."""
    a = layout.angles() if angles is None else np.asarray(angles, dtype=float)
    return np.column_stack([t.force_per_thrust(float(a[i])) if isinstance(t, RudderPropeller)
                            else t.column(float(a[i])) for i, t in enumerate(layout.thrusters)])


def _azimuth_extent(t: AzimuthThruster, axis: int, f_lo: float, f_hi: float) -> tuple[float, float]:
    """Min and max over the angle range and thrust range of ``column(a)[axis] f``."""
    if axis == 0:
        A, Bc = 1.0, 0.0          # cos a
    elif axis == 1:
        A, Bc = 0.0, 1.0          # sin a
    else:
        A, Bc = -t.l_y, t.l_x     # -l_y cos a + l_x sin a
    if t.angle_rate == 0.0:
        angles = [t.angle]                     # a fixed azimuth
    elif t.free_rotation:
        angles = [math.atan2(Bc, A), math.atan2(Bc, A) + math.pi]
    else:
        angles = [t.angle_min, t.angle_max]
        for a0 in (math.atan2(Bc, A), math.atan2(Bc, A) + math.pi):
            for k in range(-3, 4):
                a = a0 + 2 * math.pi * k
                if t.angle_min <= a <= t.angle_max:
                    angles.append(a)
    vals = [(A * math.cos(a) + Bc * math.sin(a)) * f for a in angles for f in (f_lo, f_hi)]
    return min(vals + [0.0]), max(vals + [0.0])


def force_budget(layout: ThrusterLayout) -> tuple[Array, Array]:
    """Axis-aligned extent of the attainable set ``{B(alpha) f}``: ``(tau_min, tau_max)``.

    Per axis ``j``: ``tau_max,j = sum_i max over the thruster's angle and thrust
    range of B_ji f_i`` (each thruster independently; so the extreme on one
    axis may need forces on the others).  An azimuth with ``angle_rate = 0``
    stays at its ``angle``.  N, N, N m.  A rudder counts as its
    propeller.  For the per-axis ``limit`` of today's ``[thrust]`` model take
    ``min(-tau_min, tau_max)``.
    """
    f_lo, f_hi = layout.thrust_limits()
    lo, hi = np.zeros(3), np.zeros(3)
    for i, t in enumerate(layout.thrusters):
        for j in range(3):
            if isinstance(t, AzimuthThruster):
                a, b = _azimuth_extent(t, j, f_lo[i], f_hi[i])
            else:
                c = t.column(0.0)[j]
                a, b = sorted((c * f_lo[i], c * f_hi[i]))
            lo[j] += a
            hi[j] += b
    return lo, hi


def force_rate_budget(layout: ThrusterLayout) -> Array:
    """Per-axis rate of the attainable force the thrust-rate limits allow, N/s, N/s, N m/s.

    ``R_j = sum_i max_alpha |B_ji(alpha)| fdot_i`` over each thruster's angle range
    (``fdot_i``: its ``thrust_rate``): the fastest the allocated force can change
    on axis ``j`` when every thruster slews its thrust at its limit (angles held;
    the attainable set's extent, as :func:`force_budget`, for thrust rates).
    ``inf`` on an axis that a thruster without a rate limit drives.
    """
    out = np.zeros(3)
    for t in layout.thrusters:
        rate = t.thrust_rate
        for j in range(3):
            if isinstance(t, AzimuthThruster):
                lo, hi = _azimuth_extent(t, j, -1.0, 1.0)
                reach = max(-lo, hi)
            else:
                reach = abs(t.column(0.0)[j])
            if reach > 1e-12:
                out[j] += reach * rate
    return out


# --------------------------------------------------------------------------- parser
_COMMON = ("type", "name", "l_x", "l_y", "kt_forward", "kt_reverse", "kq_forward",
           "kq_reverse", "max_rpm", "min_rpm", "time_constant", "shaft_accel", "thrust_rate",
           "weight")
#: Keys of one ``[[thrusters]]`` table, by ``type``.
THRUSTER_KEYS: dict[str, tuple[str, ...]] = {
    "main": _COMMON,
    "tunnel": _COMMON,
    "azimuth": _COMMON + ("angle", "angle_rate", "angle_time_constant", "angle_min",
                          "angle_max"),
    "rudder": _COMMON + ("rudder_max", "rudder_rate", "rudder_area", "propeller_diameter",
                         "lift_slope", "drag_coefficient", "rudder_time_constant"),
}
_REQUIRED = ("type", "name", "l_x", "l_y", "kt_forward", "max_rpm")
#: Sign limits of the keys, checked in the file's units before any conversion.
_LIMITS = (("kt_forward", "> 0"), ("kt_reverse", ">= 0"), ("kq_forward", ">= 0"),
           ("kq_reverse", ">= 0"), ("max_rpm", "> 0"),
           ("min_rpm", ">= 0 (the reverse limit as a positive number)"), ("shaft_accel", "> 0"),
           ("time_constant", ">= 0"), ("thrust_rate", "> 0 (omit it for no limit)"),
           ("weight", "> 0 (the allocation weight; default 1)"),
           ("angle_rate", ">= 0 (0: a fixed azimuth)"), ("angle_time_constant", ">= 0"),
           ("rudder_max", "> 0"), ("rudder_rate", "> 0"), ("rudder_area", "> 0"),
           ("propeller_diameter", "> 0"), ("lift_slope", "> 0"), ("drag_coefficient", ">= 0"),
           ("rudder_time_constant", ">= 0"))
_CLASSES = {"main": MainPropeller, "tunnel": TunnelThruster, "azimuth": AzimuthThruster,
            "rudder": RudderPropeller}


def _num(table: dict, key: str, prefix: str, default: Any = None) -> Any:
    if key not in table:
        if default is None:
            raise LayoutError(f"{prefix}.{key}: missing")
        return default
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
        raise LayoutError(f"{prefix}.{key} must be a number, got {v!r}")
    return float(v)


def _one(table: Any, i: int) -> Thruster:
    prefix = f"thrusters[{i}]"
    if not isinstance(table, dict):
        raise LayoutError(f"{prefix} must be a table ([[thrusters]])")
    kind = table.get("type")
    if kind not in THRUSTER_KEYS:
        raise LayoutError(f"{prefix}.type must be one of {tuple(THRUSTER_KEYS)}, got {kind!r}")
    for key in table:
        if key not in THRUSTER_KEYS[kind]:
            raise LayoutError(f"{prefix}.{key}: unknown key for type {kind!r}; valid: "
                              + ", ".join(THRUSTER_KEYS[kind]))
    for key in _REQUIRED:
        if key not in table:
            raise LayoutError(f"{prefix}.{key}: missing")
    name = table["name"]
    if not isinstance(name, str) or not name.strip():
        raise LayoutError(f"{prefix}.name must be a non-empty string, got {name!r}")
    for key in table:
        if key not in ("type", "name"):
            v = _num(table, key, prefix)
            if not math.isfinite(v):
                raise LayoutError(f"{prefix}.{key} must be a finite number, got {v!r}")
    for key, low in _LIMITS:
        if key in table:
            v = _num(table, key, prefix)
            if not (v > 0 or (low.startswith(">=") and v == 0)):
                raise LayoutError(f"{prefix}.{key} must be a number {low}, got {v!r}")
    kt_f = _num(table, "kt_forward", prefix)
    kq_f = table.get("kq_forward")
    try:
        shaft = Shaft(
            kt_forward=per_rpm2(kt_f),
            kt_reverse=per_rpm2(_num(table, "kt_reverse", prefix, kt_f)),
            n_max=_num(table, "max_rpm", prefix) * RPM,
            n_min=-_num(table, "min_rpm", prefix, _num(table, "max_rpm", prefix)) * RPM,
            time_constant=_num(table, "time_constant", prefix, 0.0),
            accel_max=_num(table, "shaft_accel", prefix, math.inf) * RPM,
            kq_forward=None if kq_f is None else per_rpm2(_num(table, "kq_forward", prefix)),
            kq_reverse=None if kq_f is None and "kq_reverse" not in table else per_rpm2(
                _num(table, "kq_reverse", prefix, _num(table, "kq_forward", prefix))),
        )
    except LayoutError as exc:
        raise LayoutError(f"{prefix}.{exc}") from None
    kwargs: dict[str, Any] = dict(
        name=name, l_x=_num(table, "l_x", prefix), l_y=_num(table, "l_y", prefix), shaft=shaft,
        thrust_rate=_num(table, "thrust_rate", prefix, math.inf))
    for key in THRUSTER_KEYS[kind]:
        if key not in _COMMON and key in table:
            kwargs[key] = _num(table, key, prefix)
    try:
        return _CLASSES[kind](**kwargs)
    except LayoutError as exc:
        raise LayoutError(f"{prefix}.{exc}") from None
    except TypeError as exc:   # a required type-specific key is missing
        missing = str(exc).split("argument")[-1].strip(": ")
        raise LayoutError(f"{prefix}: missing key {missing}") from None


def parse_layout(tables: Any, *, underactuated: bool = False, name: str = "") -> ThrusterLayout:
    """Build a :class:`ThrusterLayout` from a ``[[thrusters]]`` array of tables.

    File units: ``l_x``, ``l_y`` in m (x forward, y starboard, from the CO);
    ``kt_*``, ``kq_*`` per RPM^2 (N/RPM^2, N m/RPM^2) as MSS gives them;
    ``max_rpm``, ``min_rpm`` (the reverse limit as a positive number; default
    ``max_rpm``) in RPM; ``shaft_accel`` RPM/s; ``time_constant`` s;
    ``thrust_rate`` N/s; angles rad, rates rad/s; ``rudder_area`` m^2,
    ``propeller_diameter`` m.  Errors name ``thrusters[i].key``.
    """
    if not isinstance(tables, list):
        raise LayoutError("thrusters must be an array of tables ([[thrusters]])")
    thrusters = tuple(_one(t, i) for i, t in enumerate(tables))
    weights = (tuple(float(t.get("weight", 1.0)) for t in tables)
               if any("weight" in t for t in tables) else None)
    return ThrusterLayout(thrusters, underactuated=underactuated, name=name, weights=weights)


def supply_vessel_layout() -> ThrusterLayout:
    """The supply vessel's DP layout as in MSS ``SIMsupply.m`` (Fossen 2021 ch. 11.2).

    Four tunnel thrusters at ``l_x = 30, 22, -22, -30`` m (``l_y = 0``), K =
    3.2 N/RPM^2, 250 RPM (200 kN); two main propellers at ``(-L/2, +8)`` and
    ``(-L/2, -8)`` m, L = 76.2 m, K = 31.2 N/RPM^2, 160 RPM (799 kN); shaft time
    constant 1 s.  ``SIMsupply.m`` clips ``|n| <= n_max`` both ways and uses
    one K for both directions, as here; it gives no torque coefficient.
    """
    L = 76.2
    tables = [dict(type="tunnel", name=f"tunnel{i + 1}", l_x=x, l_y=0.0, kt_forward=3.2,
                   max_rpm=250.0, time_constant=1.0) for i, x in enumerate((30.0, 22.0, -22.0,
                                                                           -30.0))]
    tables += [dict(type="main", name=name, l_x=-L / 2, l_y=y, kt_forward=31.2, max_rpm=160.0,
                    time_constant=1.0) for name, y in (("main-starboard", 8.0),
                                                       ("main-port", -8.0))]
    return parse_layout(tables, name="supply-vessel")
