"""LOS path following as a sampled controller block: guidance, heading autopilot, surge speed.

The baseline for an underactuated vessel (no sway force, as on a USV with two
fixed propellers): it commands only surge force and yaw moment,
``tau = [tau_u, 0, tau_r]``, and leaves the sway to the hull.  Per tick:

1. waypoint switching and the errors of the active leg
   (:func:`shiptrack.control.guidance.next_leg`, :func:`~shiptrack.control.guidance.leg_errors`);
2. the desired heading from a LOS law (plain, integral or adaptive:
   :class:`~shiptrack.control.guidance.LineOfSight`), smoothed by the heading
   filter (:func:`~shiptrack.control.guidance.heading_filter_rate`);
3. a PID heading autopilot with model feed-forward, designed by pole
   placement on the yaw axis of the nominal model
   ``M_33 r' + D_33 r = tau_r`` (Fossen 2021, Sec. 15.3):
   ``tau_r = M_33 r_d' + D_33 r_d - K_p e - K_d (r - r_d) - K_i int e``,
   ``e = ssa(psi - psi_f)``,
   with ``K_p = M_33 w^2``, ``K_d = max(2 zeta w M_33 - D_33, 0)``, ``K_i = K_p w / 10``;
4. a PI surge speed controller with feed-forward on ``M_11 u' + D_11 u = tau_u``:
   ``tau_u = D_11 U_d - K_pu (u - U_d) - K_iu int (u - U_d)`` with
   ``K_pu = max(2 w_u M_11 - D_11, 0)``, ``K_iu = M_11 w_u^2``.

With a ``budget`` (:class:`~shiptrack.control.windup.SurgeYawBudget`, the
attainable ``(tau_u, tau_r)`` of the vessel's thrusters) the command is
saturated to it, the yaw moment first, and both integrals are integrated
conditionally (clamping, Astrom and Hagglund 2006, ch. 3): a tick whose error
would drive a saturated demand further past its limit is not integrated
(:func:`~shiptrack.control.windup.clamped_integral`).  Without one the command
and the integrals are as above, unlimited.

The guidance state (the active leg, the LOS integral or crab estimate, the
filtered heading and the two integrals) is explicit, in :class:`PathState`, and
advanced by explicit Euler over the period, as in
:class:`shiptrack.control.baselines.SampledFullState`; the ILOS integral is then
projected onto its bound (:attr:`~shiptrack.control.guidance.LineOfSight.integral_bound`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shiptrack.blocks import Estimate, StepReport
from shiptrack.control.guidance import LineOfSight, heading_filter_rate, leg_errors, next_leg
from shiptrack.control.windup import SurgeYawBudget, clamped_integral
from shiptrack.model.dynamics import wrap_angle

__all__ = ["PathFollowing", "PathState"]

Array = np.ndarray


@dataclass(frozen=True)
class PathState:
    """State of :class:`PathFollowing` (all SI: m, rad, s)."""

    leg: int = 0
    z: float = 0.0            # LOS guidance state (ILOS integral, m s; ALOS crab estimate, rad)
    psi_f: float = math.nan   # filtered heading command, rad (NaN: not started)
    int_psi: float = 0.0      # integral of the heading error, rad s
    int_u: float = 0.0        # integral of the surge speed error, m
    cross: float = 0.0        # last cross-track error, m
    along: float = 0.0        # last along-track error, m
    done: bool = False        # past the last waypoint
    status: str = "ok"
    message: str = ""


@dataclass(frozen=True, eq=False)
class PathFollowing:
    """LOS path following through waypoints: a :class:`shiptrack.blocks.Controller`.

    Parameters
    ----------
    waypoints : array_like, shape (n, 2)
        Waypoints, m (NED, x north, y east); at least two, no two consecutive equal.
    speed : float
        Cruise speed through the water ``U_d``, m/s (> 0).
    guidance : LineOfSight
        The LOS law (plain, integral or adaptive).
    M, D : array_like, shape (3, 3)
        The nominal model's mass (with added mass) and linear damping; the
        autopilot uses ``M_11``, ``M_33``, ``D_11``, ``D_33``.
    period : float
        Sample and hold period, s.
    radius : float
        Switching radius (along-track test), m.
    heading_bandwidth : float
        Closed-loop natural frequency ``w`` of the heading autopilot, rad/s.
    speed_bandwidth : float
        ``w_u`` of the surge speed loop, rad/s.
    filter_gain : float
        ``K_f`` of the heading filter, 1/s.
    damping : float
        ``zeta`` of the heading autopilot.
    reference : object, optional
        A :class:`shiptrack.blocks.ReferenceTrajectory` the loop records the
        position error against (a time-parameterised path through the same
        waypoints); path following itself has no time reference.
    actuator_model : object, optional
        The controller's copy of the thrusters, as for the other baselines.
    budget : SurgeYawBudget, optional
        The attainable ``(tau_u, tau_r)`` (e.g.
        ``SurgeYawBudget.from_layout(layout)``): saturation of the command and
        anti-windup of both integrals (module docstring).  ``None``: neither.
    """

    waypoints: Any
    speed: float
    guidance: LineOfSight
    M: Any
    D: Any
    period: float
    radius: float = 10.0
    heading_bandwidth: float = 0.3
    speed_bandwidth: float = 0.2
    filter_gain: float = 0.5
    damping: float = 1.0
    reference: Any = None
    actuator_model: Any = None
    budget: SurgeYawBudget | None = None

    inputs = "state"

    def __post_init__(self) -> None:
        wp = np.array(self.waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[0] < 2 or wp.shape[1] != 2 or not np.all(np.isfinite(wp)):
            raise ValueError(f"waypoints must be n >= 2 finite [x, y] pairs (m), got shape "
                             f"{wp.shape}")
        lengths = np.hypot(*np.diff(wp, axis=0).T)
        if np.any(lengths == 0):
            k = int(np.argmin(lengths))
            raise ValueError(f"waypoints {k} and {k + 1} are the same point {wp[k].tolist()}")
        wp.setflags(write=False)
        object.__setattr__(self, "waypoints", wp)
        for name in ("speed", "period", "radius", "heading_bandwidth", "speed_bandwidth",
                     "filter_gain", "damping"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        for name in ("M", "D"):
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != (3, 3):
                raise ValueError(f"{name} must be a 3x3 matrix, got shape {value.shape}")
            object.__setattr__(self, name, value)
        if not isinstance(self.guidance, LineOfSight):
            raise TypeError(f"guidance must be a LineOfSight, got {type(self.guidance).__name__}")
        if self.budget is not None and not isinstance(self.budget, SurgeYawBudget):
            raise TypeError(f"budget must be a SurgeYawBudget or None, got "
                            f"{type(self.budget).__name__}")

    @property
    def rate(self) -> float:
        """Sample rate ``1 / period``, Hz (as the other controller blocks have)."""
        return 1.0 / self.period

    # Gains (pole placement on the decoupled surge and yaw models).
    @property
    def heading_gains(self) -> tuple[float, float, float]:
        """``(K_p, K_d, K_i)`` of the heading autopilot (N m/rad, N m s/rad, N m/(rad s))."""
        w, m33, d33 = self.heading_bandwidth, self.M[2, 2], self.D[2, 2]
        kp = m33 * w**2
        return kp, max(2.0 * self.damping * w * m33 - d33, 0.0), kp * w / 10.0

    @property
    def speed_gains(self) -> tuple[float, float]:
        """``(K_pu, K_iu)`` of the surge speed loop (N s/m, N/m)."""
        w, m11, d11 = self.speed_bandwidth, self.M[0, 0], self.D[0, 0]
        return max(2.0 * w * m11 - d11, 0.0), m11 * w**2

    def initial_state(self) -> PathState:
        return PathState()

    def step(self, state: PathState, y: Estimate, t: float) -> tuple[Array, PathState]:
        """The command ``[tau_u, 0, tau_r]`` to hold over ``[t, t + h)`` and the next state."""
        if state.status != "ok":
            return np.zeros(3), state
        eta = np.asarray(y.eta, dtype=float)
        nu = np.asarray(y.nu, dtype=float)
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))):
            return np.zeros(3), replace(state, status="diverged",
                                        message=f"non-finite state estimate at t = {t:.6g} s")
        h = self.period
        wp = self.waypoints
        leg = next_leg(wp, state.leg, eta[:2], self.radius)
        along, cross, pi_p = leg_errors(wp[leg], wp[leg + 1], eta[:2])
        length = float(np.hypot(*(wp[leg + 1] - wp[leg])))
        done = state.done or (leg == len(wp) - 2 and along >= length)
        z = state.z if leg == state.leg else (0.0 if self.guidance.kind == "ilos" else state.z)
        psi_d = self.guidance.heading(pi_p, cross, z)
        psi_f = eta[2] if math.isnan(state.psi_f) else state.psi_f
        r_d = heading_filter_rate(psi_f, psi_d, 0.0, self.filter_gain)
        e_psi = float(wrap_angle(eta[2] - psi_f))
        kp, kd, ki = self.heading_gains
        m33, d33 = self.M[2, 2], self.D[2, 2]
        # r_d' of the filter, psi_d held over the tick: d/dt K_f ssa(psi_d - psi_f) = -K_f r_d.
        tau_r = m33 * (-self.filter_gain * r_d) + d33 * r_d - kp * e_psi - kd * (nu[2] - r_d) \
            - ki * state.int_psi
        u_d = 0.0 if done else self.speed
        kpu, kiu = self.speed_gains
        e_u = nu[0] - u_d
        tau_u = self.D[0, 0] * u_d - kpu * e_u - kiu * state.int_u
        if not (math.isfinite(tau_u) and math.isfinite(tau_r)):
            return np.zeros(3), replace(state, status="diverged",
                                        message=f"non-finite command at t = {t:.6g} s")
        if self.budget is None:
            int_psi, int_u = state.int_psi + h * e_psi, state.int_u + h * e_u
        else:  # saturation (yaw first) and conditional integration
            sat_u, sat_r = self.budget.saturate(tau_u, tau_r)
            int_psi = clamped_integral(state.int_psi, h * e_psi, tau_r - sat_r)
            int_u = clamped_integral(state.int_u, h * e_u, tau_u - sat_u)
            tau_u, tau_r = sat_u, sat_r
        bound = self.guidance.integral_bound
        z_next = min(max(z + h * self.guidance.rate(cross, z), -bound), bound)
        new = PathState(
            leg=leg, z=z_next, psi_f=float(wrap_angle(psi_f + h * r_d)), int_psi=int_psi,
            int_u=int_u, cross=cross, along=along, done=done)
        return np.array([tau_u, 0.0, tau_r]), new

    def report(self, state: PathState) -> StepReport:
        return StepReport(status=state.status, message=state.message, signals={
            "cross_track_error": state.cross, "along_track_error": state.along,
            "leg": float(state.leg), "guidance_state": state.z,
            "heading_command": state.psi_f, "heading_integral": state.int_psi,
            "speed_integral": state.int_u})

    def describe(self) -> dict[str, Any]:
        kp, kd, ki = self.heading_gains
        kpu, kiu = self.speed_gains
        return {"type": self.guidance.kind, "law": f"path following, "
                f"{self.guidance.kind.upper()} guidance",
                "lookahead": self.guidance.lookahead, "speed": self.speed,
                "radius": self.radius, "period": self.period, "inputs": self.inputs,
                "heading_gains": [kp, kd, ki], "speed_gains": [kpu, kiu],
                "anti_windup": self.budget is not None,
                "waypoints": self.waypoints.tolist()}
