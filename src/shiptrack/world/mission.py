"""Missions: waypoint paths with speed profiles, DP set-points through a reference model.

A mission turns a list of waypoints into a reference trajectory ``eta_d(t)`` that every
tracking law flies (docs/missions.md).  Two kinds:

``"path"`` (trajectory tracking along a smooth path)
    Straight legs between the waypoints, joined at each inner waypoint by a turn whose
    curvature is a smooth bump, ``kappa(l) = kappa_m b(l / L)`` with
    ``b(x) = 64 x^3 (1 - x)^3`` (zero, with its first two derivatives, at both ends;
    peak 1 at the middle; ``int_0^1 b = 16/35``).  The curvature is then C2 in arc
    length, so the path is C4 and the heading ``chi(s)`` C3.  A clothoid (curvature
    linear in ``s``) is only C2: its curvature kinks where it meets the straight leg, so
    the heading acceleration ``psi_d'' = kappa' U^2`` of a path-aligned reference jumps
    there; the bump does not.  Compared with Skjetne's hybrid piecewise quintic the
    legs stay exactly straight (a survey line is a line) and the corner-cutting
    distance has a closed form in one quadrature.  ``kappa_m = 1 / turn_radius``; a
    turn of deflection ``Delta`` has length ``L = |Delta| / (kappa_m 16/35)``, starts
    on the incoming leg at the tangent length ``T = X + Y tan(|Delta| / 2)`` before the
    waypoint (``(X, Y)``: the end of the turn's first half in the frame of its start;
    by symmetry that end lies on the corner's bisector) and cuts the corner by
    ``sqrt((T - X)^2 + Y^2)``.

    The speed along the path: ``ds/dt = U(t)`` (the path is parameterised by arc
    length, so ``|p'(s)| = 1`` and ``ds/dt = U_d / |p'(s)| = U_d``).  Each turn is
    flown at one speed ``U_t = min(U_cruise, sqrt(a_lat turn_radius))``, so the lateral
    acceleration ``U^2 kappa`` never exceeds ``a_lat``; each straight speeds up to at
    most ``U_cruise`` and down again by quintic smoothstep ramps
    ``U = U_0 + (U_1 - U_0) h(tau)``, ``h = 10 tau^3 - 15 tau^4 + 6 tau^5`` over
    ``T_r = 15 |U_1 - U_0| / (8 a_long)`` (``max h' = 15/8``: the longitudinal
    acceleration peaks at exactly ``a_long``; ``h'`` and ``h''`` vanish at both ends,
    so acceleration and jerk are continuous).  A ramp covers ``T_r (U_0 + U_1) / 2``.
    The mission starts and ends at rest.  The heading is the path's tangent
    ``psi_d = chi(s)``: ``psi_d' = kappa U``, ``psi_d'' = kappa' U^2 + kappa U'``.

``"setpoints"`` (dynamic positioning)
    A set-point per waypoint ``[x, y, psi]``, each held for ``hold`` seconds, smoothed by
    the third-order reference model of Fossen (2021, sec. 12.1.3, eq 12.12): a first-order
    low-pass in cascade with a mass-damper-spring, per earth-frame axis,

        ``eta_d''' + (2 zeta + 1) w eta_d'' + (2 zeta + 1) w^2 eta_d' + w^3 eta_d = w^3 r``,

    i.e. ``w^3 / ((s + w)(s^2 + 2 zeta w s + w^2))``; for ``zeta = 1`` its step response
    is ``1 - e^{-w t} (1 + w t + (w t)^2 / 2)``.  Angle-aware in yaw: the heading error
    ``r_psi - psi_d`` is wrapped to ``[-pi, pi)``, so a set-point step from 170 to -170
    degrees turns 20 degrees, and ``psi_d`` itself stays continuous (unwrapped).
    Saturation (Fossen 2021, sec. 12.1.4) keeps the state viable rather than clipping it:
    the acceleration state ``a`` is confined to ``[a_lo, a_hi]``,
    ``a_hi = min(a_max, k (v_max - v))``, ``a_lo = max(-a_max, -k (v_max + v))``
    (``k = w``), by projecting the jerk at the bounds.  Then ``|a| <= a_max``, and
    ``v' = a <= k (v_max - v)`` keeps ``|v| <= v_max``, while ``a`` stays a continuous
    state (clipping ``v`` itself would make the acceleration jump).  Integrated offline
    on the table's grid (:func:`reference_model`: RK4 for the acceleration, its linear
    pieces integrated exactly, second order overall), and tabulated with the
    acceleration linear between the nodes.

Both are built offline into a :class:`Tabulated` reference: ``eta_d``, ``eta_d'`` and
``eta_d''`` on a fine time grid, joined by the quintic Hermite interpolant of those three
values at both ends of every interval (the path, sampled from its exact formulas), or by
the cubic whose acceleration is linear between the nodes (the set-points); both are C2
in time.  Its rate bounds are exact for the
interpolant the loops fly: per interval the speed, yaw rate and acceleration are
polynomials in time, and their suprema are found at the real roots of their derivatives
(:meth:`Tabulated.max_speed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.dynamics import wrap_angle
from shiptrack.world.reference import Reference

__all__ = ["Tabulated", "MissionError", "PathPlan", "plan_path", "path_reference",
           "reference_model", "setpoint_reference", "blended_heading", "path_errors", "project",
           "mission_metrics", "SetpointPlan", "BUMP_AREA",
           "TABLE_DT", "MAX_WAYPOINTS"]

Array = NDArray[np.float64]

#: ``int_0^1 64 x^3 (1 - x)^3 dx``: a turn's heading change over ``kappa_m L``.
BUMP_AREA = 16.0 / 35.0
#: Time step of a mission's table, s.
TABLE_DT = 0.1
#: Most waypoints of a mission.
MAX_WAYPOINTS = 1000
_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


class MissionError(ValueError):
    """A mission that cannot be built; ``key`` names the scenario key to change."""

    def __init__(self, key: str, problem: str) -> None:
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


# --------------------------------------------------------------------------- the table

def _hermite_coefficients(t: Array, y: Array, v: Array, a: Array) -> Array:
    """Coefficients ``c_0..c_5`` (in ``tau = (t - t_k) / h``) of the quintic Hermite
    interpolant of ``(y, y', y'')`` at both ends of each interval; shape (n-1, 6, m)."""
    h = np.diff(t)[:, None]
    y0, y1, v0, v1, a0, a1 = y[:-1], y[1:], h * v[:-1], h * v[1:], h * h * a[:-1], h * h * a[1:]
    c3 = -10 * y0 - 6 * v0 - 1.5 * a0 + 0.5 * a1 - 4 * v1 + 10 * y1
    c4 = 15 * y0 + 8 * v0 + 1.5 * a0 - a1 + 7 * v1 - 15 * y1
    c5 = -6 * y0 - 3 * v0 - 0.5 * a0 + 0.5 * a1 - 3 * v1 + 6 * y1
    return np.stack([y0, v0, 0.5 * a0, c3, c4, c5], axis=1)


def _cubic_coefficients(t: Array, y: Array, v: Array, a: Array) -> Array:
    """Coefficients (as :func:`_hermite_coefficients`) of the piecewise cubic with linear
    acceleration; the nodes must be its exact integrals (:func:`reference_model`).
    """
    h = np.diff(t)[:, None]
    c = np.zeros((t.size - 1, 6, y.shape[1]))
    c[:, 0], c[:, 1], c[:, 2] = y[:-1], h * v[:-1], 0.5 * h * h * a[:-1]
    c[:, 3] = h * h * (a[1:] - a[:-1]) / 6
    scale = 1.0 + np.abs(y).max() + np.abs(v).max() * (t[-1] - t[0])
    end = c.sum(axis=1)
    dend = (c[:, 1] + 2 * c[:, 2] + 3 * c[:, 3]) / h
    if np.abs(end - y[1:]).max() > 1e-9 * scale or np.abs(dend - v[1:]).max() > 1e-9 * (
            1.0 + np.abs(v).max()):
        raise ValueError('interpolation "cubic" needs nodes that integrate the linear '
                         "acceleration exactly; build them with Tabulated.from_acceleration")
    return c


def _poly_sup(coef: Array) -> float:
    """``max over tau in [0, 1]`` of ``sum_axes P_axis(tau)^2`` for polynomials ``P`` of
    coefficients ``coef`` (n, d+1, m), ascending powers: at the ends and at the real
    roots in ``[0, 1]`` of the derivative, interval by interval (intervals whose crude
    bound ``(sum |c|)^2`` cannot beat the best end value are skipped)."""
    ends0 = (coef[:, 0, :] ** 2).sum(-1)
    ends1 = (coef.sum(axis=1) ** 2).sum(-1)
    best = float(max(ends0.max(initial=0.0), ends1.max(initial=0.0)))
    crude = (np.abs(coef).sum(axis=1) ** 2).sum(-1)
    for k in np.nonzero(crude > best * (1 + 1e-12))[0]:
        sq = np.zeros(2 * coef.shape[1] - 1)
        for i in range(coef.shape[2]):
            sq += np.convolve(coef[k, :, i], coef[k, :, i])
        d = np.polynomial.polynomial.polyder(sq)
        nz = np.nonzero(np.abs(d) > 1e-300)[0]
        if nz.size == 0:
            continue
        roots = np.polynomial.polynomial.polyroots(d[: nz[-1] + 1]) if nz[-1] > 0 else []
        for r in np.atleast_1d(roots):
            if abs(r.imag) < 1e-9 and 0.0 <= r.real <= 1.0:
                best = max(best, float(np.polynomial.polynomial.polyval(r.real, sq)))
    return best


@dataclass(frozen=True, eq=False)
class Tabulated(Reference):
    """A reference built offline into a time table, interpolated by quintic Hermite pieces.

    Parameters
    ----------
    t : array_like
        Increasing times, s, shape (n,), n >= 2.
    eta, eta_dot, eta_ddot : array_like
        ``eta_d``, ``eta_d'``, ``eta_d''`` at ``t``, shape (n, 3) (m, m, rad and their
        rates; earth frame; ``psi_d`` unwrapped).
    kind : str
        What built it (``"path"``, ``"setpoints"``), for labels.
    mission : object, optional
        The plan it was built from (:class:`PathPlan`, or the set-points), for the
        mission metrics and figures.
    interpolation : {"quintic", "cubic"}
        ``"quintic"``: on ``[t_k, t_k+1]`` the quintic polynomial matching
        ``(eta, eta', eta'')`` at both ends (for a smooth trajectory sampled exactly:
        the path).  ``"cubic"``: the acceleration linear between the nodes, ``eta'`` and
        ``eta`` its exact integrals, so the nodes must be consistent
        (:func:`reference_model` integrates so); ``|eta''|`` then never exceeds its node
        values, which a quintic through a jerk step (a saturation engaging) overshoots
        by about the jump times the step.

    Notes
    -----
    Both interpolants are C2 in time (the acceleration is continuous).  Before ``t[0]``
    and after ``t[-1]`` the reference holds the end pose, at rest (both mission kinds
    start and end at rest).
    """

    t: Array
    eta: Array
    eta_dot: Array
    eta_ddot: Array
    kind: str = "table"
    mission: object = field(default=None, repr=False)
    interpolation: str = "quintic"

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=float).reshape(-1)
        if t.size < 2 or not np.all(np.diff(t) > 0) or not np.all(np.isfinite(t)):
            raise ValueError("t must hold at least 2 finite, increasing times")
        object.__setattr__(self, "t", t)
        for name in ("eta", "eta_dot", "eta_ddot"):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != (t.size, 3) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite, of shape ({t.size}, 3)")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        t.setflags(write=False)
        if self.interpolation == "quintic":
            coef = _hermite_coefficients(t, self.eta, self.eta_dot, self.eta_ddot)
        elif self.interpolation == "cubic":
            coef = _cubic_coefficients(t, self.eta, self.eta_dot, self.eta_ddot)
        else:
            raise ValueError('interpolation must be "quintic" or "cubic", got '
                             f"{self.interpolation!r}")
        coef.setflags(write=False)
        object.__setattr__(self, "_coef", coef)

    @property
    def t_end(self) -> float:
        """The last time of the table, s."""
        return float(self.t[-1])

    def evaluate(self, t: float) -> tuple[Array, Array, Array]:
        e, v, a = self.evaluate_many(np.array([t], dtype=float))
        return e[0], v[0], a[0]

    def evaluate_many(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        tt = np.asarray(t, dtype=float).reshape(-1)
        k = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, self.t.size - 2)
        h = (self.t[k + 1] - self.t[k])[:, None]
        tau = np.clip((tt - self.t[k])[:, None] / h, 0.0, 1.0)
        c = self._coef[k]  # (n, 6, 3)
        p = c[:, 5]
        for j in range(4, -1, -1):
            p = p * tau + c[:, j]
        dp = 5 * c[:, 5]
        for j in range(4, 0, -1):
            dp = dp * tau + j * c[:, j]
        ddp = 20 * c[:, 5]
        for j in range(4, 1, -1):
            ddp = ddp * tau + j * (j - 1) * c[:, j]
        outside = ((tt < self.t[0]) | (tt > self.t[-1]))[:, None]
        return (p, np.where(outside, 0.0, dp / h), np.where(outside, 0.0, ddp / (h * h)))

    def _derivative_coefficients(self, order: int, axes: slice) -> Array:
        """Coefficients in ``tau`` of the ``order``-th time derivative, per interval."""
        c = np.asarray(self._coef)[:, :, axes]
        h = np.diff(self.t)[:, None, None]
        for _ in range(order):
            c = np.stack([(j + 1) * c[:, j + 1] for j in range(c.shape[1] - 1)], axis=1) / h
        return c

    @cached_property
    def max_speed(self) -> float:
        """``sup_t ||eta_d'(t)||`` of the interpolant, exact (module docstring): per
        interval ``||eta_d'||^2`` is a polynomial of degree 8 in time, maximised at the
        ends or at a real root of its derivative."""
        return math.sqrt(_poly_sup(self._derivative_coefficients(1, slice(0, 3))))

    @cached_property
    def max_yaw_rate(self) -> float:
        """``sup_t |psi_d'(t)|`` of the interpolant, exact (as :attr:`max_speed`)."""
        return math.sqrt(_poly_sup(self._derivative_coefficients(1, slice(2, 3))))

    @cached_property
    def max_accel(self) -> float:
        """``sup_t ||eta_d''(t)||`` of the interpolant, exact (as :attr:`max_speed`)."""
        return math.sqrt(_poly_sup(self._derivative_coefficients(2, slice(0, 3))))


# --------------------------------------------------------------------------- the path

def _bump(x: Array) -> Array:
    return 64.0 * x**3 * (1 - x) ** 3


def _bump_d(x: Array) -> Array:
    return 192.0 * x**2 * (1 - x) ** 2 * (1 - 2 * x)


def _bump_integral(x: Array) -> Array:
    """``int_0^x b``, so that ``B(1) = 16/35``."""
    return 64.0 * (x**4 / 4 - 3 * x**5 / 5 + x**6 / 2 - x**7 / 7)


@dataclass(frozen=True)
class _Turn:
    """One turn: starts at ``start`` with heading ``chi0``, turns ``delta`` over ``length``."""

    start: Array
    chi0: float
    delta: float
    length: float

    @property
    def kappa_m(self) -> float:
        return self.delta / (BUMP_AREA * self.length)

    def heading(self, l: Array) -> Array:
        return self.chi0 + self.kappa_m * self.length * _bump_integral(l / self.length)

    def position(self, l: Array) -> Array:
        """``start + int_0^l [cos chi, sin chi]``, Gauss-Legendre on ``[0, l]`` (24 points:
        ``chi`` is a polynomial of degree 7 over a fraction of a radian per metre)."""
        l = np.asarray(l, dtype=float).reshape(-1, 1)
        nodes = 0.5 * l * (_GL_X + 1.0)
        chi = self.heading(nodes)
        w = 0.5 * l * _GL_W
        return self.start + np.stack([(w * np.cos(chi)).sum(1), (w * np.sin(chi)).sum(1)], -1)


@dataclass(frozen=True)
class PathPlan:
    """A path through waypoints with its speed plan (module docstring, ``"path"``).

    Attributes
    ----------
    waypoints : ndarray
        (n, 2), m.
    segments : list
        ``("line", s0, length, start, chi)`` or ``("turn", s0, length, _Turn)``, in order.
    length : float
        Total arc length, m.
    turn_speed : float
        ``U_t``, m/s.
    phases : list of tuple
        ``(t0, duration, s0, U0, U1)``: a smoothstep ramp from ``U0`` to ``U1`` (a
        constant speed when equal).
    switch_s : ndarray
        Arc length of each turn's start and end (the switching points between legs), m.
    corner_cut : ndarray
        Distance from each inner waypoint to the path, m.
    leg_bounds : ndarray
        Arc length where each leg's share of the path starts (the middle of the turns
        between them), m; ``len = n``, last = ``length``.
    """

    waypoints: Array
    segments: list
    length: float
    turn_speed: float
    phases: list
    switch_s: Array
    corner_cut: Array
    leg_bounds: Array

    @property
    def duration(self) -> float:
        """Time from the start to the arrival at rest at the last waypoint, s."""
        t0, d, *_ = self.phases[-1]
        return t0 + d

    def at(self, s: ArrayLike) -> tuple[Array, Array, Array, Array]:
        """``(p, chi, kappa, dkappa/ds)`` at arc lengths ``s`` (clipped to the path)."""
        s = np.clip(np.asarray(s, dtype=float).reshape(-1), 0.0, self.length)
        p = np.zeros((s.size, 2))
        chi, kap, dkap = np.zeros(s.size), np.zeros(s.size), np.zeros(s.size)
        starts = np.array([seg[1] for seg in self.segments])
        which = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(starts) - 1)
        for j in np.unique(which):
            m = which == j
            seg = self.segments[j]
            l = np.clip(s[m] - seg[1], 0.0, seg[2])
            if seg[0] == "line":
                _, _, _, start, c = seg
                p[m] = start + l[:, None] * np.array([math.cos(c), math.sin(c)])
                chi[m] = c
            else:
                turn: _Turn = seg[3]
                x = l / turn.length
                p[m] = turn.position(l)
                chi[m] = turn.heading(l)
                kap[m] = turn.kappa_m * _bump(x)
                dkap[m] = turn.kappa_m * _bump_d(x) / turn.length
        return p, chi, kap, dkap

    def speed(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """``(s, U, U')`` at times ``t`` (rest at both ends)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        s, u, du = np.zeros(t.size), np.zeros(t.size), np.zeros(t.size)
        t0s = np.array([ph[0] for ph in self.phases])
        which = np.clip(np.searchsorted(t0s, t, side="right") - 1, 0, len(t0s) - 1)
        for j in np.unique(which):
            m = which == j
            t0, d, s0, u0, u1 = self.phases[j]
            tau = np.clip((t[m] - t0) / d, 0.0, 1.0) if d > 0 else np.ones(m.sum())
            h = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
            hi = 2.5 * tau**4 - 3 * tau**5 + tau**6
            hd = 30 * tau**2 * (1 - tau) ** 2
            after = np.maximum(t[m] - (t0 + d), 0.0)
            s[m] = s0 + u0 * tau * d + (u1 - u0) * d * hi + u1 * after
            u[m] = u0 + (u1 - u0) * h
            du[m] = np.where(t[m] > t0 + d, 0.0, (u1 - u0) * hd / d if d > 0 else 0.0)
        before = t < 0
        s[before], u[before], du[before] = 0.0, 0.0, 0.0
        s = np.minimum(s, self.length)
        return s, u, du


def _ramp(u0: float, u1: float, accel: float) -> tuple[float, float]:
    """``(duration, distance)`` of a smoothstep ramp from ``u0`` to ``u1`` at ``accel``."""
    d = 15.0 * abs(u1 - u0) / (8.0 * accel)
    return d, d * 0.5 * (u0 + u1)


def _peak(free: float, u_in: float, u_out: float, cruise: float, accel: float) -> float | None:
    """The highest speed in ``[max(u_in, u_out), cruise]`` whose ramps fit in ``free`` m."""
    def need(up: float) -> float:
        return _ramp(u_in, up, accel)[1] + _ramp(up, u_out, accel)[1]

    lo = max(u_in, u_out)
    if need(lo) > free * (1 + 1e-12) + 1e-12:
        return None
    if need(cruise) <= free:
        return cruise
    hi = cruise
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if need(mid) <= free else (lo, mid)
    return lo


def plan_path(waypoints: ArrayLike, speed: float, accel: float, lateral_accel: float,
              turn_radius: float) -> PathPlan:
    """The smooth path through ``waypoints`` and its speed plan (module docstring).

    Parameters
    ----------
    waypoints : array_like
        (n, 2) positions, m, n >= 2, no two consecutive equal.
    speed : float
        Cruise speed ``U_cruise``, m/s.
    accel : float
        Longitudinal acceleration limit ``a_long``, m/s^2.
    lateral_accel : float
        Lateral acceleration limit ``a_lat``, m/s^2.
    turn_radius : float
        Smallest radius of curvature of the turns, ``1 / kappa_m``, m.

    Raises
    ------
    MissionError
        Too few or repeated waypoints (``mission.waypoints``), a turn longer than its
        legs allow (``mission.turn_radius``), a reversal, or a first or last leg too
        short to start or stop (``mission.accel``).

    Notes
    -----
    The steps: the legs (:func:`_legs`), one turn per inner waypoint
    (:func:`_corner_turns`), the straights left between the turns
    (:func:`_free_lengths`), the turn speed and each straight's peak speed
    (:func:`_turn_speed`), then the segments and speed phases in order
    (:func:`_assemble`).
    """
    wp, length, chi = _legs(waypoints)
    turns = _corner_turns(wp, chi, turn_radius)
    tl = [0.0] + [t[2] for t in turns] + [0.0]  # tangent length at each waypoint
    free = _free_lengths(length, tl, turn_radius)
    n_in = [0.0] + [1.0] * (len(length) - 1)
    n_out = [1.0] * (len(length) - 1) + [0.0]
    u_t, peaks = _turn_speed(free, n_in, n_out, bool(turns), speed, accel, lateral_accel,
                             turn_radius)
    return _assemble(wp, chi, tl, free, turns, n_in, n_out, u_t, peaks, accel)


def _legs(waypoints: ArrayLike) -> tuple[Array, Array, Array]:
    """``(wp, length, chi)``: the waypoints as an (n, 2) array, each leg's length (m) and
    course (rad, unwrapped); MissionError (``mission.waypoints``) for fewer than 2 or
    two equal consecutive waypoints."""
    wp = np.array(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[0] < 2 or wp.shape[1] != 2:
        raise MissionError("mission.waypoints", "a path needs at least 2 waypoints [x, y]")
    legs = np.diff(wp, axis=0)
    length = np.hypot(legs[:, 0], legs[:, 1])
    for i, L in enumerate(length):
        if L < 1e-6:
            raise MissionError("mission.waypoints", f"waypoints {i} and {i + 1} are the same "
                               f"point {wp[i].tolist()}; give distinct consecutive waypoints")
    chi = np.unwrap(np.arctan2(legs[:, 1], legs[:, 0]))
    return wp, length, chi


def _corner_turns(wp: Array, chi: Array,
                  turn_radius: float) -> list[tuple[float, float, float, float]]:
    """``(delta, L, T, cut)`` per inner waypoint: the turn angle (the short way), the
    turn's arc length, its tangent length and its corner cut (zeros for no turn).

    Adjusts ``chi`` in place so that each leg's course differs from the one before by
    ``delta``; MissionError (``mission.waypoints``) where the path turns back on itself.
    """
    turns: list[tuple[float, float, float, float]] = []  # (delta, L, T, cut) per inner wp
    for j in range(1, wp.shape[0] - 1):
        delta = float(wrap_angle(chi[j] - chi[j - 1]))
        if abs(abs(delta) - math.pi) < 1e-6:
            raise MissionError("mission.waypoints", f"the path turns back on itself at "
                               f"waypoint {j}; add a waypoint to turn through")
        chi[j:] += delta - (chi[j] - chi[j - 1])
        if abs(delta) < 1e-9:
            turns.append((0.0, 0.0, 0.0, 0.0))
            continue
        L = abs(delta) * turn_radius / BUMP_AREA
        half = _Turn(np.zeros(2), 0.0, abs(delta), L).position(np.array([0.5 * L]))[0]
        T = float(half[0] + half[1] * math.tan(0.5 * abs(delta)))
        turns.append((delta, L, T, math.hypot(T - half[0], half[1])))
    return turns


def _free_lengths(length: Array, tl: list[float], turn_radius: float) -> list[float]:
    """Each leg's straight between the turns' tangent lengths ``tl``, m; MissionError
    (``mission.turn_radius``) where the turns need more than the leg."""
    for i, L in enumerate(length):
        if tl[i] + tl[i + 1] > L * (1 + 1e-12):
            raise MissionError(
                "mission.turn_radius", f"a turn radius of {turn_radius:g} m needs "
                f"{tl[i] + tl[i + 1]:.4g} m of leg {i} (waypoint {i} to {i + 1}), which is "
                f"{L:.4g} m long; give a smaller turn radius or longer legs (mission."
                "waypoints)")
    return [length[i] - tl[i] - tl[i + 1] for i in range(len(length))]


def _turn_speed(free: list[float], n_in: list[float], n_out: list[float], has_turns: bool,
                speed: float, accel: float, lateral_accel: float,
                turn_radius: float) -> tuple[float, list[float]]:
    """``(u_t, peaks)``: every turn at ``u_t``, the largest speed up to
    ``min(U_cruise, sqrt(a_lat / kappa_m))`` whose ramps fit every straight (bisection),
    and each straight's peak speed (:func:`_peak`).

    MissionError (``mission.accel``) when no positive turn speed fits.
    """
    def fits(ut: float) -> list | None:
        peaks = []
        for i, f in enumerate(free):
            p = _peak(f, ut * n_in[i], ut * n_out[i], speed, accel)
            if p is None:
                return None
            peaks.append(p)
        return peaks

    u_t = min(speed, math.sqrt(lateral_accel * turn_radius)) if has_turns else 0.0
    peaks = fits(u_t)
    if peaks is None:
        lo, hi = 0.0, u_t
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if fits(mid) is not None else (lo, mid)
        u_t = lo
        peaks = fits(u_t)
        if peaks is None or u_t <= 1e-6 * speed:
            raise MissionError("mission.accel", "the first or last leg (mission.waypoints) "
                               f"is too short to start or stop at {accel:g} m/s^2 and reach "
                               "the turn speed that mission.speed, mission.lateral_accel and "
                               "mission.turn_radius set; give a larger mission.accel or "
                               "longer legs")
    return u_t, peaks


def _assemble(wp: Array, chi: Array, tl: list[float], free: list[float],
              turns: list[tuple[float, float, float, float]], n_in: list[float],
              n_out: list[float], u_t: float, peaks: list[float], accel: float) -> PathPlan:
    """The :class:`PathPlan`: per leg a line segment with its ramp up, cruise and ramp
    down phases, then the turn at its end (constant ``u_t``), with the switching points
    and the legs' shares of the path; MissionError (``mission.waypoints``) for a path
    with no length."""
    segments: list = []
    phases: list = []
    switch = []
    cuts = np.array([t[3] for t in turns])
    s = t = 0.0
    bounds = [0.0]
    for i in range(len(free)):
        e = np.array([math.cos(chi[i]), math.sin(chi[i])])
        start = wp[i] + tl[i] * e
        segments.append(("line", s, free[i], start, float(chi[i])))
        u_in, u_out, up = u_t * n_in[i], u_t * n_out[i], peaks[i]
        d1, x1 = _ramp(u_in, up, accel)
        d2, x2 = _ramp(up, u_out, accel)
        cruise = free[i] - x1 - x2
        for dur, s0, a, b in ((d1, s, u_in, up), (cruise / up if up > 0 else 0.0, s + x1, up, up),
                              (d2, s + free[i] - x2, up, u_out)):
            if dur > 0:
                phases.append((t, dur, s0, a, b))
                t += dur
        s += free[i]
        if i < len(turns):
            delta, L, T, _ = turns[i]
            if L > 0:
                switch.append(s)
                segments.append(("turn", s, L, _Turn(wp[i + 1] - T * e, float(chi[i]), delta, L)))
                phases.append((t, L / u_t, s, u_t, u_t))
                t += L / u_t
                bounds.append(s + 0.5 * L)
                s += L
                switch.append(s)
            else:
                bounds.append(s)
    bounds.append(s)
    if not phases:
        raise MissionError("mission.waypoints", "the path has no length")
    return PathPlan(wp, segments, s, u_t, phases, np.array(switch), cuts, np.array(bounds))


def blended_heading(plan: PathPlan, headings: ArrayLike, s: Array, u: Array, du: Array
                    ) -> tuple[Array, Array, Array]:
    """``(psi_d, psi_d', psi_d'')`` blended between per-waypoint headings along the path.

    Over leg ``i``'s share of the path, ``[b_i, b_i+1]`` (:attr:`PathPlan.leg_bounds`:
    from the middle of the turn at waypoint ``i`` to the middle of the turn at waypoint
    ``i + 1``), ``psi_d = psi_i + Delta_i h(sigma)``, ``sigma = (s - b_i) / l_i``,
    ``Delta_i = wrap(psi_i+1 - psi_i)`` (the short way), ``h`` the quintic smoothstep;
    ``psi_d' = Delta_i h'(sigma) U / l_i``, ``psi_d'' = Delta_i (h''(sigma) U^2 / l_i^2 +
    h'(sigma) U' / l_i)``.  ``h'`` and ``h''`` vanish at the ends: C2 across the legs.
    Each heading is reached where the path passes its waypoint (the middle of its turn).
    """
    psi = np.asarray(headings, dtype=float).reshape(-1)
    delta = wrap_angle(np.diff(psi))
    start = psi[0] + np.concatenate([[0.0], np.cumsum(delta)])
    b = plan.leg_bounds
    i = np.clip(np.searchsorted(b, s, side="right") - 1, 0, psi.size - 2)
    ell = np.maximum(b[i + 1] - b[i], 1e-300)
    sig = np.clip((s - b[i]) / ell, 0.0, 1.0)
    h = 10 * sig**3 - 15 * sig**4 + 6 * sig**5
    h1 = 30 * sig**2 * (1 - sig) ** 2
    h2 = 60 * sig * (1 - sig) * (1 - 2 * sig)
    d = delta[i]
    return start[i] + d * h, d * h1 * u / ell, d * (h2 * u * u / ell**2 + h1 * du / ell)


def path_reference(plan: PathPlan, t_final: float, dt: float = TABLE_DT,
                   headings: ArrayLike | None = None) -> Tabulated:
    """The :class:`Tabulated` reference of a :class:`PathPlan`.

    ``eta_d = [p(s), chi(s)]``, ``eta_d' = [U T, kappa U]``, ``eta_d'' = [U' T + U^2 kappa
    N, kappa' U^2 + kappa U']`` (``T = [cos chi, sin chi]``, ``N = [-sin chi, cos chi]``
    the starboard normal), on a grid of ``dt`` over ``[0, max(t_final, duration)]``; with
    ``headings`` (one per waypoint, rad) the heading is :func:`blended_heading` instead
    of the path's.
    """
    end = max(float(t_final), plan.duration)
    n = int(math.ceil(end / dt)) + 1
    t = np.linspace(0.0, (n - 1) * dt, n)
    s, u, du = plan.speed(t)
    p, chi, kap, dkap = plan.at(s)
    c, sn = np.cos(chi), np.sin(chi)
    if headings is None:
        psi, dpsi, ddpsi = chi, kap * u, dkap * u * u + kap * du
    else:
        psi, dpsi, ddpsi = blended_heading(plan, headings, s, u, du)
    eta = np.column_stack([p, psi])
    deta = np.column_stack([u * c, u * sn, dpsi])
    ddeta = np.column_stack([du * c - u * u * kap * sn, du * sn + u * u * kap * c, ddpsi])
    return Tabulated(t, eta, deta, ddeta, kind="path", mission=plan)


# --------------------------------------------------------------------------- DP set-points

@dataclass(frozen=True)
class SetpointPlan:
    """Set-points ``[x, y, psi]`` (n, 3), each commanded from ``k hold`` s."""

    setpoints: Array
    hold: float

    @property
    def duration(self) -> float:
        """The time the last set-point's hold ends, s."""
        return self.hold * self.setpoints.shape[0]

    def setpoint(self, t: ArrayLike) -> Array:
        """The commanded set-point at times ``t``, shape (n, 3)."""
        k = np.clip(np.floor(np.asarray(t, dtype=float) / self.hold).astype(int), 0,
                    self.setpoints.shape[0] - 1)
        return self.setpoints[k]


def _model_rhs(eta: float, v: float, a: float, e: float, w: float, zeta: float,
               vmax: float, amax: float) -> tuple[float, float, float]:
    """``(eta', v', a')`` of one axis of the saturating third-order model (module
    docstring); ``e = r - eta`` (wrapped in yaw by the caller)."""
    j = w**3 * e - (2 * zeta + 1) * w * w * v - (2 * zeta + 1) * w * a
    k = w
    barrier_hi, barrier_lo = k * (vmax - v), -k * (vmax + v)
    if a >= min(amax, barrier_hi):
        j = min(j, -k * a if barrier_hi < amax else 0.0)
    if a <= max(-amax, barrier_lo):
        j = max(j, -k * a if barrier_lo > -amax else 0.0)
    return v, a, j


def reference_model(setpoint, t: Array, start: ArrayLike, omega: ArrayLike, zeta: ArrayLike,
                    v_max: ArrayLike, a_max: ArrayLike) -> tuple[Array, Array, Array]:
    """Integrate the saturating third-order reference model on the grid ``t`` (RK4).

    Parameters
    ----------
    setpoint : callable
        ``setpoint(t) -> (3,)``: the commanded pose (held over each step of the grid,
        read at the step's start).
    t : ndarray
        Increasing grid, s.
    start : array_like
        ``eta_d(t[0])``, at rest.
    omega, zeta : array_like
        Natural frequency (rad/s) and damping ratio per axis.
    v_max, a_max : array_like
        Velocity and acceleration limits per axis (m/s, m/s, rad/s; m/s^2, m/s^2, rad/s^2).

    Returns
    -------
    tuple of ndarray
        ``(eta_d, eta_d', eta_d'')``, each (len(t), 3): the nodes of a ``"cubic"``
        :class:`Tabulated` table.  Each step takes the new acceleration from RK4 on the
        model, clipped to the saturation set at the new velocity, and integrates the
        acceleration's linear piece exactly (``v_1 = v + h (a + a_1) / 2``, ``eta_1 =
        eta + h v + h^2 (2 a + a_1) / 6``): the table is consistent, ``|a| <= a_max``
        everywhere, and ``|v| <= v_max`` everywhere as long as ``w h <= 2`` (the
        velocity's peak inside a step is at most ``v + h a / 2 <= v_max``).  The
        trapezoidal velocity makes the scheme second order: ``O((w h)^2)`` from the
        continuous model.
    """
    par = [np.broadcast_to(np.asarray(x, dtype=float), 3) for x in (omega, zeta, v_max, a_max)]
    out = np.zeros((3, t.size, 3))
    out[0, 0] = np.asarray(start, dtype=float)
    sp = np.array([setpoint(tk) for tk in t[:-1]], dtype=float).reshape(-1, 3)
    for i in range(3):
        w, z, vm, am = (float(p[i]) for p in par)
        x, v, a = float(out[0, 0, i]), 0.0, 0.0
        yaw = i == 2
        for n in range(t.size - 1):
            h = float(t[n + 1] - t[n])
            r = float(sp[n, i])

            def err(eta: float, r: float = r, yaw: bool = yaw) -> float:
                d = r - eta
                return d - 2 * math.pi * math.floor((d + math.pi) / (2 * math.pi)) if yaw else d

            k1 = _model_rhs(x, v, a, err(x), w, z, vm, am)
            x2, v2, a2 = x + 0.5 * h * k1[0], v + 0.5 * h * k1[1], a + 0.5 * h * k1[2]
            k2 = _model_rhs(x2, v2, a2, err(x2), w, z, vm, am)
            x3, v3, a3 = x + 0.5 * h * k2[0], v + 0.5 * h * k2[1], a + 0.5 * h * k2[2]
            k3 = _model_rhs(x3, v3, a3, err(x3), w, z, vm, am)
            x4, v4, a4 = x + h * k3[0], v + h * k3[1], a + h * k3[2]
            k4 = _model_rhs(x4, v4, a4, err(x4), w, z, vm, am)
            a1 = a + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            # the bounds at the new velocity v1 = v + h (a + a1) / 2, solved for a1
            hi = min(am, w * (vm - v - 0.5 * h * a) / (1 + 0.5 * w * h))
            lo = max(-am, -w * (vm + v + 0.5 * h * a) / (1 + 0.5 * w * h))
            a1 = min(max(a1, lo), hi)
            x += h * v + h * h * (2 * a + a1) / 6.0
            v += 0.5 * h * (a + a1)
            a = a1
            out[0, n + 1, i], out[1, n + 1, i], out[2, n + 1, i] = x, v, a
    return out[0], out[1], out[2]


def setpoint_reference(setpoints: ArrayLike, hold: float, t_final: float, omega: ArrayLike,
                       zeta: ArrayLike, v_max: ArrayLike, a_max: ArrayLike,
                       dt: float = TABLE_DT) -> Tabulated:
    """The :class:`Tabulated` reference of DP set-points through :func:`reference_model`.

    The model starts at rest on the first set-point; set-point ``k`` is commanded from
    ``k hold`` s; the table spans ``[0, max(t_final, n hold)]``.  The table keeps the
    model's acceleration at the nodes, linear between them (``"cubic"``), so the
    reference never exceeds ``a_max`` nor ``v_max``.
    """
    sp = np.array(setpoints, dtype=float)
    plan = SetpointPlan(sp, float(hold))
    end = max(float(t_final), plan.duration)
    n = int(math.ceil(end / dt)) + 1
    t = np.linspace(0.0, (n - 1) * dt, n)
    eta, v, a = reference_model(lambda tk: plan.setpoint(tk + 1e-9 * dt), t, sp[0], omega,
                                zeta, v_max, a_max)
    return Tabulated(t, eta, v, a, kind="setpoints", mission=plan, interpolation="cubic")


# --------------------------------------------------------------------------- errors

def path_errors(plan: PathPlan, xy: ArrayLike, s_d: ArrayLike | None = None,
                spacing: float = 0.05) -> tuple[Array, Array, Array]:
    """Cross-track and along-track errors of positions ``xy`` (n, 2) from the path.

    The nearest point of the path (sampled every ``spacing`` m, then refined on the
    segment between samples) gives the arc length ``s*`` of each position.  Cross-track
    error ``e_c``: the signed distance, positive to starboard of the path's direction
    (x north, y east)
    (Fossen 2021, eq 12.55, ``e = -(x - x_p) sin chi + (y - y_p) cos chi``); along-track
    error ``e_a = s* - s_d`` (ahead positive), when the reference's arc length ``s_d``
    is given (else NaN).

    Returns
    -------
    tuple of ndarray
        ``(e_c, e_a, s*)``, m.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = max(int(math.ceil(plan.length / spacing)), 2)
    grid = np.linspace(0.0, plan.length, n + 1)
    p, _, _, _ = plan.at(grid)
    seg = np.diff(p, axis=0)
    seg2 = np.maximum((seg**2).sum(1), 1e-300)
    e_c, s_star = np.zeros(xy.shape[0]), np.zeros(xy.shape[0])
    for i, q in enumerate(xy):
        lam = np.clip(((q - p[:-1]) * seg).sum(1) / seg2, 0.0, 1.0)
        near = p[:-1] + lam[:, None] * seg
        d2 = ((q - near) ** 2).sum(1)
        k = int(np.argmin(d2))
        s_star[i] = grid[k] + lam[k] * (grid[k + 1] - grid[k])
        tx, ty = seg[k] / math.sqrt(seg2[k])
        dx, dy = q - near[k]
        e_c[i] = -dx * ty + dy * tx
    e_a = s_star - np.asarray(s_d, dtype=float) if s_d is not None else np.full_like(e_c, np.nan)
    return e_c, e_a, s_star


def project(plan: PathPlan, xy: ArrayLike, spacing: float = 0.5) -> tuple[Array, Array]:
    """Arc length ``s*`` of the nearest path point of each position, and the cross-track
    error there (the faster form of :func:`path_errors`).

    The nearest sample of the path (every ``spacing`` m, a KD-tree) starts three Newton
    steps on ``f(s) = (q - p(s)) . T(s) = 0`` (``f' = -1 + (q - p) . kappa N``), so
    ``s*`` is the exact foot of the perpendicular.  Cross-track error: ``(q - p(s*))``
    along the starboard normal ``[-sin chi, cos chi]`` (Fossen 2021, eq 12.55).
    """
    from scipy.spatial import cKDTree

    q = np.asarray(xy, dtype=float).reshape(-1, 2)
    grid = np.linspace(0.0, plan.length, max(int(math.ceil(plan.length / spacing)), 2) + 1)
    p, _, _, _ = plan.at(grid)
    _, k = cKDTree(p).query(q)
    s = grid[k]
    for _ in range(3):
        pp, chi, kap, _ = plan.at(s)
        d = q - pp
        tx, ty = np.cos(chi), np.sin(chi)
        f = d[:, 0] * tx + d[:, 1] * ty
        fp = -1.0 + kap * (-d[:, 0] * ty + d[:, 1] * tx)
        s = np.clip(s - f / np.where(np.abs(fp) > 1e-9, fp, -1.0), 0.0, plan.length)
    pp, chi, _, _ = plan.at(s)
    d = q - pp
    return s, -d[:, 0] * np.sin(chi) + d[:, 1] * np.cos(chi)


def mission_metrics(reference: object, t: ArrayLike, eta: ArrayLike, transient: float,
                    radius: float, heading_band: float) -> dict[str, float]:
    """The mission figures of merit of a run (docs/missions.md); NaN where undefined.

    Parameters
    ----------
    reference : Tabulated
        A mission's reference (anything else gives NaN everywhere).
    t, eta : array_like
        Sample times (s) and true poses (n, 3).
    transient : float
        Cross- and along-track errors are read at ``transient <= t <= duration``, s.
    radius, heading_band : float
        Arrival bands, m and rad.

    Returns
    -------
    dict
        ``cross_track_rms``, ``cross_track_max``, ``along_track_rms`` (m; path missions),
        ``time_to_complete`` (s: the first time after which the ship stays within
        ``radius`` and ``heading_band`` of the last waypoint; NaN if it never does),
        ``corner_position_max`` (m) and ``corner_heading_max`` (rad): the largest pose
        error from a set-point at the end of its hold (set-point missions).
    """
    nan = math.nan
    out = dict(cross_track_rms=nan, cross_track_max=nan, along_track_rms=nan,
               time_to_complete=nan, corner_position_max=nan, corner_heading_max=nan)
    plan = getattr(reference, "mission", None)
    if not isinstance(plan, (PathPlan, SetpointPlan)):
        return out
    t = np.asarray(t, dtype=float)
    eta = np.asarray(eta, dtype=float)
    if isinstance(plan, PathPlan):
        last = np.array([*plan.waypoints[-1], float(reference.eta[-1, 2])])
        window = (t >= transient) & (t <= plan.duration)
        if window.any():
            s, e_c = project(plan, eta[window, :2])
            s_d = plan.speed(t[window])[0]
            out["cross_track_rms"] = float(np.sqrt(np.mean(e_c**2)))
            out["cross_track_max"] = float(np.max(np.abs(e_c)))
            out["along_track_rms"] = float(np.sqrt(np.mean((s - s_d) ** 2)))
    else:
        last = plan.setpoints[-1]
        pos, head = [], []
        for k, sp in enumerate(plan.setpoints):
            end = (k + 1) * plan.hold
            i = int(np.searchsorted(t, end, side="right")) - 1
            if i < 0 or t[-1] < end - 1e-9:
                pos, head = [], []
                break
            pos.append(float(np.hypot(*(eta[i, :2] - sp[:2]))))
            head.append(abs(float(wrap_angle(eta[i, 2] - sp[2]))))
        if pos:
            out["corner_position_max"] = max(pos)
            out["corner_heading_max"] = max(head)
    inside = (np.hypot(eta[:, 0] - last[0], eta[:, 1] - last[1]) <= radius) & (
        np.abs(wrap_angle(eta[:, 2] - last[2])) <= heading_band)
    outside = np.flatnonzero(~inside)
    if inside[-1]:
        out["time_to_complete"] = float(t[0] if outside.size == 0 else t[outside[-1] + 1])
    return out
