"""Line-of-sight (LOS) guidance for path following along straight legs.

The alternative to trajectory tracking for an underactuated vessel (one whose
thrusters cannot push sideways, such as a USV with two fixed propellers): no
time-stamped reference, only a path, which the vessel follows at its own speed
by steering its heading.  Everything here is the geometry and the guidance laws
of Fossen (2021), *Handbook of Marine Craft Hydrodynamics and Motion Control*,
2nd ed., Sec. 12.4 (straight-line paths) and Fossen (2023), "An adaptive
line-of-sight (ALOS) guidance law for path following of aircraft and marine
craft", IEEE Trans. Control Syst. Technol. 31(6).  Positions are NED (x north,
y east, m), angles rad.

=========================================  ====================================
quantity                                   function
=========================================  ====================================
along-track / cross-track errors           :func:`leg_errors`
waypoint switching (along-track test)      :func:`next_leg`
plain LOS heading                          :meth:`LineOfSight.heading`
integral LOS (ILOS)                        ``LineOfSight(kind="ilos")``
adaptive LOS (ALOS)                        ``LineOfSight(kind="alos")``
=========================================  ====================================

The guidance laws are pure functions of the errors and an explicit guidance
state ``z`` (the integral of ILOS, the crab-angle estimate of ALOS); nothing is
hidden in an object, as for every block of :mod:`shiptrack.blocks`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from shiptrack.model.dynamics import wrap_angle

__all__ = ["LineOfSight", "heading_filter_rate", "leg_errors", "next_leg",
           "steady_cross_track_offset"]

Kind = Literal["los", "ilos", "alos"]


def leg_errors(
    p_from: ArrayLike, p_to: ArrayLike, position: ArrayLike
) -> tuple[float, float, float]:
    """Along-track and cross-track errors of ``position`` on the leg ``p_from -> p_to``.

    Fossen (2021), Sec. 12.4.1: with the path-tangential angle
    ``pi_p = atan2(y_to - y_from, x_to - x_from)``,

    ``[x_e, y_e] = R(pi_p)^T (p - p_from)``,

    so ``x_e`` (m) is the distance travelled along the leg from ``p_from`` and
    ``y_e`` (m) the signed distance off it, positive to starboard of the leg's
    direction (east of a leg heading north).

    Returns
    -------
    along, cross, pi_p : float
        ``x_e`` (m), ``y_e`` (m) and ``pi_p`` (rad, in ``(-pi, pi]``).
    """
    x0, y0 = (float(v) for v in np.asarray(p_from, dtype=float)[:2])
    x1, y1 = (float(v) for v in np.asarray(p_to, dtype=float)[:2])
    x, y = (float(v) for v in np.asarray(position, dtype=float)[:2])
    if x0 == x1 and y0 == y1:
        raise ValueError(f"a leg needs two distinct waypoints, got {p_from!r} twice")
    pi_p = math.atan2(y1 - y0, x1 - x0)
    c, s = math.cos(pi_p), math.sin(pi_p)
    dx, dy = x - x0, y - y0
    return c * dx + s * dy, -s * dx + c * dy, pi_p


def next_leg(waypoints: ArrayLike, leg: int, position: ArrayLike, radius: float) -> int:
    """The active leg after the along-track switching test (Fossen 2021, Sec. 12.4.1).

    Leg ``k`` runs from waypoint ``k`` to waypoint ``k + 1``.  The vessel moves on
    to leg ``k + 1`` when its along-track distance to the leg's end is below the
    switching radius: ``L_k - x_e < R``, with ``L_k`` the leg's length.  Unlike a
    circle of acceptance about the waypoint, this test also switches a vessel
    that passes the waypoint wide.  The last leg is never left.  Several legs may
    be passed in one call (a short leg inside the radius).

    Parameters
    ----------
    waypoints : array_like, shape (n, 2)
        Waypoints, m (NED).
    leg : int
        The active leg, ``0 <= leg <= n - 2``.
    position : array_like
        The vessel's position ``[x, y]``, m.
    radius : float
        Switching radius ``R``, m (> 0).
    """
    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[0] < 2 or wp.shape[1] < 2:
        raise ValueError(f"waypoints must have shape (n >= 2, 2), got {wp.shape}")
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a finite distance > 0 m, got {radius!r}")
    k = int(leg)
    if not 0 <= k <= wp.shape[0] - 2:
        raise ValueError(f"leg must be in 0..{wp.shape[0] - 2}, got {leg!r}")
    while k < wp.shape[0] - 2:
        along, _, _ = leg_errors(wp[k], wp[k + 1], position)
        length = float(np.hypot(*(wp[k + 1, :2] - wp[k, :2])))
        if length - along >= radius:
            break
        k += 1
    return k


@dataclass(frozen=True)
class LineOfSight:
    """A lookahead-based LOS guidance law: the desired heading from the cross-track error.

    ``kind`` selects the law, each with guidance state ``z`` (one number):

    * ``"los"``, plain LOS, Fossen (2021) Sec. 12.4.2:
      ``psi_d = pi_p - atan(y_e / Delta)``.  It steers the *heading* at the
      lookahead point, with no compensation of the crab angle (the angle between
      heading and course caused by sideslip and current), so a cross-current
      leaves a constant offset (:func:`steady_cross_track_offset`).  ``z`` is
      unused.
    * ``"ilos"``, integral LOS (Borhaug, Pavlov and Pettersen 2008; Fossen 2021
      Sec. 12.4.3): ``psi_d = pi_p - atan((y_e + kappa y_int) / Delta)`` with
      ``y_int' = Delta y_e / (Delta^2 + (y_e + kappa y_int)^2)``; ``z = y_int``
      (m s).  The integral removes the offset.  The law's own form slows the
      integration as ``y_e + kappa y_int`` grows, but does not bound it (under a
      persistent ``y_e`` it grows as ``t^(1/3)``), so the integral is projected
      onto ``|y_int| <= integral_bound = Delta tan(max_crab) / kappa`` after
      each step: the crab angle it compensates in steady state,
      ``atan(kappa y_int / Delta)``, stays within ``max_crab``.  Inside the
      bound the law is Borhaug's unchanged.
    * ``"alos"``, adaptive LOS (Fossen 2023; the law of MSS ``ALOSpsi.m``):
      ``psi_d = pi_p - beta_hat - atan(y_e / Delta)`` with
      ``beta_hat' = gamma Delta / sqrt(Delta^2 + y_e^2) y_e``; ``z = beta_hat``
      (rad), the estimate of the crab angle.

    Parameters
    ----------
    kind : {"los", "ilos", "alos"}
    lookahead : float
        Lookahead distance ``Delta``, m (> 0); the larger, the gentler the approach.
    kappa : float
        ILOS integral gain (> 0, dimensionless).
    gamma : float
        ALOS adaptation gain (> 0, 1/(m s)).
    max_crab : float
        Largest crab angle the ILOS integral compensates, rad, in ``(0, pi/2)``
        (default pi/4): sets :attr:`integral_bound`.
    """

    kind: Kind = "los"
    lookahead: float = 10.0
    kappa: float = 0.1
    gamma: float = 0.0006
    max_crab: float = math.pi / 4

    def __post_init__(self) -> None:
        if self.kind not in ("los", "ilos", "alos"):
            raise ValueError(f"kind must be 'los', 'ilos' or 'alos', got {self.kind!r}")
        for name in ("lookahead", "kappa", "gamma"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        crab = float(self.max_crab)
        if not 0.0 < crab < math.pi / 2:
            raise ValueError(f"max_crab must be an angle in (0, pi/2) rad, got {self.max_crab!r}")
        object.__setattr__(self, "max_crab", crab)

    @property
    def integral_bound(self) -> float:
        """The bound of ``|z|``: ``Delta tan(max_crab) / kappa`` (m s) for ILOS, ``inf``
        for plain and adaptive LOS (the caller clips ``z`` to ``[-bound, bound]``)."""
        if self.kind == "ilos":
            return self.lookahead * math.tan(self.max_crab) / self.kappa
        return math.inf

    def heading(self, pi_p: float, cross: float, z: float) -> float:
        """The desired heading ``psi_d`` (rad, not wrapped) for the cross-track error ``cross``."""
        delta = self.lookahead
        if self.kind == "ilos":
            return pi_p - math.atan((cross + self.kappa * z) / delta)
        if self.kind == "alos":
            return pi_p - z - math.atan(cross / delta)
        return pi_p - math.atan(cross / delta)

    def rate(self, cross: float, z: float) -> float:
        """``dz/dt``, the guidance state's rate (0 for plain LOS)."""
        delta = self.lookahead
        if self.kind == "ilos":
            return delta * cross / (delta**2 + (cross + self.kappa * z) ** 2)
        if self.kind == "alos":
            return self.gamma * delta / math.sqrt(delta**2 + cross**2) * cross
        return 0.0


def steady_cross_track_offset(lookahead: float, speed: float, cross_current: float) -> float:
    """The cross-track error plain LOS settles at under a steady cross-current.

    On a straight leg, with the vessel holding ``psi = psi_d`` and moving at
    ``speed`` through the water (m/s) in a current whose component across the
    leg is ``cross_current`` (m/s, positive to starboard of the leg), the
    cross-track rate is ``y_e' = speed sin(psi - pi_p) + cross_current``.  It is
    zero when ``sin(atan(y_e / Delta)) = cross_current / speed``, that is at

    ``y_e = Delta tan(asin(cross_current / speed))``.

    The offset that ILOS and ALOS remove; a kinematic closed form, independent
    of the guidance code.
    """
    ratio = float(cross_current) / float(speed)
    if not abs(ratio) < 1.0:
        raise ValueError(f"the cross-current ({cross_current!r} m/s) must be slower than the "
                         f"speed through the water ({speed!r} m/s)")
    return float(lookahead) * math.tan(math.asin(ratio))


def heading_filter_rate(psi_f: float, psi_d: float, r_d: float, gain: float) -> float:
    """Rate of the filtered heading command, smoothing the step at each switch.

    ``psi_f' = r_d + K_f ssa(psi_d - psi_f)`` (the LOS observer of MSS
    ``ALOSpsi.m`` / ``LOSobserver.m``; Fossen 2021, Sec. 12.4): a first-order
    filter on the circle, so the command turns through the short way, with
    ``r_d`` the guidance law's own heading rate (feed-forward; 0 when not
    known) and ``K_f`` (1/s, > 0) its bandwidth.
    """
    error = float(wrap_angle(psi_d - psi_f))
    return float(r_d) + float(gain) * error
