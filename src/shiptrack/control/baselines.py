"""Full-state baseline tracking laws: PD with feed-forward, PID, and backstepping.

Each law is a frozen parameter object with the same four members, so that the
continuous loop (:mod:`shiptrack.sim.continuous_fullstate`) and the sampled loop
(:class:`SampledFullState`) run any of them:

* ``command(t, eta, nu, z) -> tau``: body-frame force ``[tau_u, tau_v, tau_r]``
  (N, N, N m) from the pose ``eta`` (m, m, rad), the body velocity ``nu`` (m/s,
  m/s, rad/s) and the internal state ``z``;
* ``rate(t, eta, nu, z) -> z'``: the internal state's derivative (empty for PD
  and backstepping, the tracking error for PID);
* ``n_z``: the length of ``z``;
* ``describe()``: static parameters for ``result.stats``.

Model (Fossen 2011, *Handbook of Marine Craft Hydrodynamics and Motion Control*,
Wiley, eqs 7.19 and 6.43 in the horizontal plane): ``eta' = R(psi) nu``,
``M nu' + C(nu) nu + D nu = tau``, with ``C`` of
:func:`shiptrack.model.dynamics.coriolis` (skew-symmetric for symmetric ``M``)
and ``R' = R S(r)``, ``S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]]``.  The
tracking error is ``e = eta - eta_d`` with ``e_psi`` wrapped to ``[-pi, pi)``
(:func:`shiptrack.world.reference.tracking_error`).  The laws use the nominal
vessel's ``M`` and linear ``D``; the default gains come from one bandwidth by
:mod:`shiptrack.control.tuning` (``docs/baselines.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.blocks import Estimate, StepReport
from shiptrack.model.dynamics import coriolis, rotation
from shiptrack.model.vessel import Vessel
from shiptrack.world.reference import tracking_error

__all__ = [
    "PDFeedForward",
    "PIDFeedForward",
    "Backstepping",
    "SampledFullState",
    "skew_yaw",
    "bias_feedforward",
    "LAWS",
]

Array = NDArray[np.float64]


def skew_yaw(r: float) -> Array:
    """``S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]]``, so that ``R(psi)' = R(psi) S(r)`` (1/s)."""
    return np.array([[0.0, -r, 0.0], [r, 0.0, 0.0], [0.0, 0.0, 0.0]])


def _gain(value: ArrayLike, name: str, *, positive: bool = True) -> Array:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a number or 3 finite numbers, got {value!r}")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 on every axis, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _errors(reference: Any, t: float, eta: Array, nu: Array) -> tuple[Array, Array, Array, Array]:
    """``(e, e', eta_d', eta_d'')`` with ``e'`` = ``R nu - eta_d'`` (earth frame)."""
    eta_d, eta_d_dot, eta_d_ddot = reference.evaluate(t)
    e = tracking_error(eta, eta_d)
    e_dot = rotation(eta[2]) @ nu - eta_d_dot
    return e, e_dot, np.asarray(eta_d_dot, float), np.asarray(eta_d_ddot, float)


def _computed_torque(vessel: Vessel, eta: Array, nu: Array, a: Array) -> Array:
    """``tau`` that gives the earth-frame acceleration ``eta'' = a`` on the nominal model.

    ``eta'' = R nu' + R S(r) nu``, so ``nu' = R^T a - S(r) nu`` and
    ``tau = M nu' + C(nu) nu + D nu``.
    """
    R = rotation(eta[2])
    nu_dot = R.T @ a - skew_yaw(nu[2]) @ nu
    return vessel.M @ nu_dot + coriolis(vessel.M, nu) @ nu + vessel.D @ nu


def bias_feedforward(psi: float, b: ArrayLike | None) -> Array:
    """``R(psi)^T b``: the body-frame force of the earth-frame bias ``b`` (N, N, N m).

    The term a DP law subtracts to cancel the bias of the control plant model
    ``M nu' + C nu + D nu = tau + R^T(psi) b`` (Fossen 2021, ch. 13; Loria, Fossen
    and Panteley 2000).  ``psi`` is the estimated heading, rad.

    Raises
    ------
    ValueError
        When ``b`` is None (the estimate has no bias: an observer without a bias
        state, or the true state) or not 3 finite numbers.
    """
    if b is None:
        raise ValueError("bias_feedforward needs an estimate with a bias b: an observer with a "
                         'bias state (observer.type = "passive" or "ekf")')
    b = np.asarray(b, dtype=float).reshape(-1)
    if b.shape != (3,):
        raise ValueError(f"the bias estimate b must be 3 numbers, got shape {b.shape}")
    return rotation(psi).T @ b


@dataclass(frozen=True, eq=False)
class PDFeedForward:
    """PD tracking with model feed-forward (computed torque) in the earth frame.

    Source: the computed-torque (feedback linearisation) law of Fossen (2011),
    sec. 12.2.1 ("Decoupling in the NED frame"), with a PD law on the
    earth-frame error (also Spong, Hutchinson and Vidyasagar, *Robot Modeling
    and Control*, 2006, sec. 8.3):

    ``a = eta_d'' - Kd (eta' - eta_d') - Kp e``,  ``eta' = R(psi) nu``,

    ``nu_r' = R^T (a - R S(r) nu)``,  ``tau = M nu_r' + C(nu) nu + D nu``.

    On the exact model the closed loop is ``e'' + Kd e' + Kp e = 0`` per axis
    (``tests/test_baselines.py`` checks it numerically).

    Parameters
    ----------
    vessel : Vessel
        The nominal model (``M``, linear ``D``).
    reference : ReferenceTrajectory
        ``eta_d(t)`` and its first two derivatives.
    kp : array_like (3,)
        ``diag(Kp)``, 1/s^2.
    kd : array_like (3,)
        ``diag(Kd)``, 1/s.
    """

    vessel: Vessel
    reference: Any
    kp: Array
    kd: Array

    #: Length of the internal state ``z`` (none).
    n_z = 0
    name = "pd"

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _gain(self.kp, "kp"))
        object.__setattr__(self, "kd", _gain(self.kd, "kd"))

    def acceleration_demand(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """The earth-frame acceleration ``a`` the law asks for (m/s^2, m/s^2, rad/s^2)."""
        e, e_dot, _, eta_d_ddot = _errors(self.reference, t, np.asarray(eta, float),
                                          np.asarray(nu, float))
        return eta_d_ddot - self.kd * e_dot - self.kp * e

    def command(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """Body-frame command ``tau`` (N, N, N m)."""
        eta, nu = np.asarray(eta, float), np.asarray(nu, float)
        return _computed_torque(self.vessel, eta, nu, self.acceleration_demand(t, eta, nu, z))

    def rate(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """No internal state: an empty array."""
        return np.zeros(0)

    def describe(self) -> dict[str, Any]:
        return {"type": self.name, "kp": self.kp.tolist(), "kd": self.kd.tolist()}


@dataclass(frozen=True, eq=False)
class PIDFeedForward:
    """PID tracking with model feed-forward (computed torque) and back-calculation anti-windup.

    As :class:`PDFeedForward` with integral action (Fossen 2011, sec. 12.2.1,
    and the PID form of sec. 12.1):

    ``a = eta_d'' - Kd (eta' - eta_d') - Kp e - Ki z``  (``n_z = 3``),

    ``z' = e - (a_sat - a) / (Ki T_t)``,  ``a_sat - a = R(psi) M^-1 (sat(tau) - tau)``,

    where ``tau`` is the command and ``sat`` clips it to ``limit`` per body
    axis: the back-calculation anti-windup of Astrom and Hagglund (2006,
    *Advanced PID Control*, ISA, sec. 3.5; Astrom and Murray 2008, *Feedback
    Systems*, sec. 10.4), in the acceleration the law asks for: ``tau = M
    nu_r' + C(nu) nu + D nu`` with ``nu_r' = R^T a - S(r) nu``, so a command
    error ``sat(tau) - tau`` is exactly the acceleration error
    ``R M^-1 (sat(tau) - tau)``.  While the command is inside the limits
    ``z' = e`` and, on the exact model, the error obeys the third-order
    ``e^(3) + Kd e^(2) + Kp e^(1) + Ki e = 0`` per axis.  Beyond them the
    integral is driven back towards the value the saturated command could
    realise, at the tracking time ``T_t`` (default ``sqrt(Kd / Ki)``, Astrom
    and Hagglund's ``sqrt(T_i T_d)`` with ``T_i = Kp/Ki``, ``T_d = Kd/Kp``).
    Back-calculation rather than conditional integration: the limits are on
    body axes and the integral is on earth axes, so a per-axis "same sign"
    test has no clean meaning, while the back-calculated term maps through
    ``R M^-1`` exactly and unwinds at a stated rate instead of freezing.

    Parameters
    ----------
    vessel : Vessel
    reference : ReferenceTrajectory
    kp, kd, ki : array_like (3,)
        ``diag(Kp)`` (1/s^2), ``diag(Kd)`` (1/s), ``diag(Ki)`` (1/s^3).
    limit : array_like (3,), optional
        The controller's copy of the thrusters' limits (N, N, N m; ``inf``:
        none, the default, and then no anti-windup).
    tracking_time : array_like (3,), optional
        ``T_t`` per axis, s (> 0); default ``sqrt(kd / ki)``.
    """

    vessel: Vessel
    reference: Any
    kp: Array
    kd: Array
    ki: Array
    limit: Any = math.inf
    tracking_time: Any = None

    n_z = 3
    name = "pid"

    def __post_init__(self) -> None:
        for key in ("kp", "kd", "ki"):
            object.__setattr__(self, key, _gain(getattr(self, key), key))
        limit = np.array(self.limit, dtype=float).reshape(-1)
        limit = np.repeat(limit, 3) if limit.size == 1 else limit
        if limit.shape != (3,) or np.any(np.isnan(limit)) or np.any(limit <= 0):
            raise ValueError("limit must be a number or 3 numbers > 0 (inf: none), "
                             f"got {self.limit!r}")
        limit.setflags(write=False)
        object.__setattr__(self, "limit", limit)
        tt = np.sqrt(self.kd / self.ki) if self.tracking_time is None else self.tracking_time
        object.__setattr__(self, "tracking_time", _gain(tt, "tracking_time"))

    @property
    def anti_windup(self) -> bool:
        """Whether the law knows a finite limit on some axis (and so winds back)."""
        return bool(np.any(np.isfinite(self.limit)))

    def acceleration_demand(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """The earth-frame acceleration ``a`` the law asks for."""
        e, e_dot, _, eta_d_ddot = _errors(self.reference, t, np.asarray(eta, float),
                                          np.asarray(nu, float))
        return eta_d_ddot - self.kd * e_dot - self.kp * e - self.ki * np.asarray(z, float)

    def command(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """Body-frame command ``tau`` (N, N, N m)."""
        eta, nu = np.asarray(eta, float), np.asarray(nu, float)
        return _computed_torque(self.vessel, eta, nu, self.acceleration_demand(t, eta, nu, z))

    def rate(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """``z' = e - (a_sat - a) / (Ki T_t)`` (m, m, rad per s), heading error wrapped."""
        eta = np.asarray(eta, float)
        e = tracking_error(eta, self.reference.evaluate(t)[0])
        if not self.anti_windup:
            return e
        tau = self.command(t, eta, nu, z)
        excess = np.clip(tau, -self.limit, self.limit) - tau
        back = rotation(eta[2]) @ (self.vessel.M_inv @ excess)
        return e - back / (self.ki * self.tracking_time)

    def describe(self) -> dict[str, Any]:
        about = {"type": self.name, "kp": self.kp.tolist(), "kd": self.kd.tolist(),
                 "ki": self.ki.tolist()}
        if self.anti_windup:
            about["anti_windup"] = "back-calculation"
            about["limit"] = self.limit.tolist()
            about["tracking_time"] = self.tracking_time.tolist()
        return about


@dataclass(frozen=True, eq=False)
class Backstepping:
    """The standard backstepping (vectorial, MIMO) tracking controller for 3-DOF vessels.

    Source: Fossen (2011), *Handbook of Marine Craft Hydrodynamics and Motion
    Control*, sec. 13.3 (MIMO backstepping / passivity-based tracking, after
    Fossen and Grovlen 1998 and Slotine and Li 1987):

    ``z1 = e``,  ``eta_r' = eta_d' - Lam z1``,  ``nu_r = R^T eta_r'``,  ``z2 = nu - nu_r``,

    ``nu_r' = R^T (eta_d'' - Lam (R nu - eta_d')) - S(r) R^T eta_r'``  (``d/dt R^T eta_r'``),

    ``tau = M nu_r' + C(nu) nu_r + D nu_r - R^T Kp z1 - Kd z2``.

    With ``V = 1/2 z1^T Kp z1 + 1/2 z2^T M z2`` the exact-model closed loop is
    ``z1' = R z2 - Lam z1``, ``M z2' = -(C(nu) + D + Kd) z2 - R^T Kp z1`` and, as
    ``C(nu)`` is skew-symmetric, ``V' = -z1^T Kp Lam z1 - z2^T (D + Kd) z2 < 0``
    (``tests/test_baselines.py`` checks ``V'`` along runs).

    Parameters
    ----------
    vessel : Vessel
    reference : ReferenceTrajectory
    lam : array_like (3,)
        ``diag(Lam)``, 1/s.
    kp : array_like (3,)
        ``diag(Kp)``, N/m, N/m, N m/rad.
    kd : array_like (3,)
        ``diag(Kd)``, N s/m, N s/m, N m s/rad; may be negative on an axis as long
        as ``D + Kd`` stays positive definite (the tuning rule may ask for less
        damping than the hull has).
    """

    vessel: Vessel
    reference: Any
    lam: Array
    kp: Array
    kd: Array

    n_z = 0
    name = "backstepping"

    def __post_init__(self) -> None:
        object.__setattr__(self, "lam", _gain(self.lam, "lam"))
        object.__setattr__(self, "kp", _gain(self.kp, "kp"))
        kd = _gain(self.kd, "kd", positive=False)
        total = self.vessel.D + np.diag(kd)
        if np.linalg.eigvalsh(0.5 * (total + total.T)).min() <= 0:
            raise ValueError(f"kd = {kd.tolist()} makes D + Kd not positive definite")
        object.__setattr__(self, "kd", kd)

    def errors(self, t: float, eta: ArrayLike, nu: ArrayLike) -> tuple[Array, Array]:
        """``(z1, z2)``: the pose error (m, m, rad) and the body velocity error (m/s, ...)."""
        eta, nu = np.asarray(eta, float), np.asarray(nu, float)
        eta_d, eta_d_dot, _ = self.reference.evaluate(t)
        z1 = tracking_error(eta, eta_d)
        nu_r = rotation(eta[2]).T @ (eta_d_dot - self.lam * z1)
        return z1, nu - nu_r

    def lyapunov(self, t: float, eta: ArrayLike, nu: ArrayLike) -> float:
        """``V = 1/2 z1^T Kp z1 + 1/2 z2^T M z2`` (J)."""
        z1, z2 = self.errors(t, eta, nu)
        return float(0.5 * z1 @ (self.kp * z1) + 0.5 * z2 @ self.vessel.M @ z2)

    def command(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """Body-frame command ``tau`` (N, N, N m)."""
        eta, nu = np.asarray(eta, float), np.asarray(nu, float)
        eta_d, eta_d_dot, eta_d_ddot = self.reference.evaluate(t)
        R = rotation(eta[2])
        z1 = tracking_error(eta, eta_d)
        eta_r_dot = eta_d_dot - self.lam * z1
        nu_r = R.T @ eta_r_dot
        z2 = nu - nu_r
        eta_r_ddot = eta_d_ddot - self.lam * (R @ nu - eta_d_dot)
        nu_r_dot = R.T @ eta_r_ddot - skew_yaw(nu[2]) @ nu_r
        M, D = self.vessel.M, self.vessel.D
        return (M @ nu_r_dot + coriolis(M, nu) @ nu_r + D @ nu_r
                - R.T @ (self.kp * z1) - self.kd * z2)

    def rate(self, t: float, eta: ArrayLike, nu: ArrayLike, z: ArrayLike) -> Array:
        """No internal state: an empty array."""
        return np.zeros(0)

    def describe(self) -> dict[str, Any]:
        return {"type": self.name, "lam": self.lam.tolist(), "kp": self.kp.tolist(),
                "kd": self.kd.tolist()}


#: The full-state laws by their ``controller.type`` name.
LAWS: dict[str, type] = {"pd": PDFeedForward, "pid": PIDFeedForward,
                         "backstepping": Backstepping}


@dataclass(frozen=True)
class _Held:
    """State of :class:`SampledFullState`: the law's ``z`` and the last status."""

    z: Array
    status: str = "ok"
    message: str = ""


@dataclass(frozen=True, eq=False)
class SampledFullState:
    """A full-state law as a sampled-data controller block (:class:`shiptrack.blocks.Controller`).

    At each tick ``t_n`` it takes an :class:`~shiptrack.blocks.Estimate` (from
    an observer, or the true state), commands
    ``tau_n = law.command(t_n, eta, nu, z_n)`` for the hold, and advances the
    law's internal state by explicit Euler, ``z_n+1 = z_n + h law.rate(t_n,
    eta, nu, z_n)`` (for PID the integral of the error held over the period).

    The block may carry ``actuator_model``, the controller's own copy of the
    thrusters (saturation, rate limit, lag: an
    :class:`~shiptrack.world.actuators.Actuators`, normally equal to the
    scenario's): the sampled loop then feeds an observer the force the
    controller expects the thrusters to deliver, its command passed through
    that model and averaged over the tick, instead of the command itself
    (:func:`shiptrack.sim.sampled_loop.simulate_sampled`).  Never the plant's
    true applied force: that would be an oracle.

    With ``bias_feedforward`` the block adds the observer's bias estimate, fed
    forward: ``tau_n = law.command(...) - R(psi_hat)^T b_hat``, where ``b_hat``
    (``Estimate.b``) is the slowly varying earth-frame force of the observer's
    model ``M nu' + C nu + D nu = tau + R^T b`` (the passive observer and the
    EKF estimate it).  This is the DP law of Loria, Fossen and Panteley (2000,
    "A separation principle for dynamic positioning of ships", IEEE TCST 8(2),
    332-343) and Fossen (2021, ch. 12-13), ``tau = -K_p e - K_d nu_e - R^T b_hat``
    with the model feed-forward of the law: on the model, with ``b_hat = b``, the
    bias cancels and the error obeys the law's own bias-free closed loop, so a
    PD needs no integral against a mean current and wind.  PID is refused: its
    back-calculation anti-windup (``PIDFeedForward.rate``) sees the law's
    command, not the fed-forward sum, and its integral already estimates the bias.

    Parameters
    ----------
    law : PDFeedForward, PIDFeedForward or Backstepping
        Any object with ``command``, ``rate``, ``n_z`` and ``reference``.
    period : float
        Sample and hold period ``h``, s (``1 / controller.rate``).
    actuator_model : Actuators, optional
        The controller's copy of the thrusters (``None``: the observer gets the
        command).
    bias_feedforward : bool
        Subtract ``R(psi_hat)^T b_hat`` of the estimate (default False).  The
        estimate must carry ``b`` (an observer with a bias state); a step with
        ``Estimate.b = None`` raises ``ValueError``.
    """

    law: Any
    period: float
    actuator_model: Any = None
    bias_feedforward: bool = False

    inputs = "state"

    def __post_init__(self) -> None:
        h = float(self.period)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"period must be a finite time > 0 s, got {self.period!r}")
        object.__setattr__(self, "period", h)
        object.__setattr__(self, "bias_feedforward", bool(self.bias_feedforward))
        if self.bias_feedforward and getattr(self.law, "name", "") == "pid":
            raise ValueError("bias_feedforward is for the PD and backstepping laws: PID's "
                             "integral already estimates the bias, and its anti-windup sees "
                             "the law's command without the feed-forward")

    @property
    def reference(self) -> Any:
        """The law's reference trajectory (what the loop records the error against)."""
        return self.law.reference

    def initial_state(self) -> _Held:
        return _Held(z=np.zeros(int(self.law.n_z)))

    def step(self, state: _Held, y: Estimate, t: float) -> tuple[Array, _Held]:
        """The command to hold over ``[t, t + h)`` and the next state."""
        eta = np.asarray(y.eta, dtype=float)
        nu = np.asarray(y.nu, dtype=float)
        if state.status != "ok":
            return np.zeros(3), state
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))):
            return np.zeros(3), _Held(state.z, "diverged",
                                      f"non-finite state estimate at t = {t:.6g} s")
        command = np.asarray(self.law.command(t, eta, nu, state.z), dtype=float)
        if self.bias_feedforward:
            command = command - bias_feedforward(eta[2], y.b)
        z = state.z + self.period * np.asarray(self.law.rate(t, eta, nu, state.z), dtype=float)
        if not np.all(np.isfinite(command)):
            return np.zeros(3), _Held(state.z, "diverged",
                                      f"non-finite command at t = {t:.6g} s")
        return command, _Held(z)

    def report(self, state: _Held) -> StepReport:
        signals = {"z": state.z} if state.z.size else {}
        return StepReport(status=state.status, message=state.message, signals=signals)

    def describe(self) -> dict[str, Any]:
        about = dict(self.law.describe())
        about["period"] = self.period
        if self.bias_feedforward:
            about["bias_feedforward"] = "R(psi_hat)^T b_hat of the observer"
        if self.actuator_model is not None:
            about["observer_force"] = "expected (controller-side actuator model)"
        about["inputs"] = self.inputs
        return about
