"""The output-feedback controller as a sampled-data step function.

A ship's computer runs the controller at a fixed period ``h`` on sampled
position and heading, and holds each command until the next sample.  This
module gives that controller as one frozen parameter object,
:class:`SampledController`, and an explicit state, :class:`ControllerState`:

    state = ctrl.initial_state()
    for t, measurement in samples:
        command, state = ctrl.step(state, measurement, t)

Nothing is hidden and nothing is mutated; ``step`` is a pure function of its
arguments.  It never raises for bad data: missing channels are predicted, a
filter that reaches its singularity is projected back (or the controller
stops, see ``singular_policy``), and the status says what happened.

Discretisation of the filter (paper eqs 23-25, corrected; ``docs/realism.md``)
--------------------------------------------------------------------------------
The output-feedback filter is ``xi' = C_f (Atan e - theta) + k2 (Atan e + theta)``
with ``theta = xi + k2 e = Atan f`` and ``C_f = cos^2 theta``.  Only samples
``e_n = e(t_n)`` are known.  Over ``[t_n, t_n+1]`` we

* interpolate ``e`` linearly between the samples (so ``e' = delta_n =
  (e_n+1 - e_n) / h`` and ``Atan e`` is linear between ``a_n`` and ``a_n+1``),
* freeze ``C_f`` at ``c_n = cos^2 theta_n``.

In ``theta`` the filter is then the scalar linear ODE per axis

    theta' = lam theta + b0 + b1 (t - t_n) / h,
    lam = k2 - c_n,  b0 = (c_n + k2) a_n + k2 delta_n,  b1 = (c_n + k2)(a_n+1 - a_n),

which is integrated exactly (an exponential integrator):

    theta_n+1 = exp(lam h) theta_n + h phi1(lam h) b0 + h phi2(lam h) b1,
    phi1(z) = (e^z - 1) / z,  phi2(z) = (e^z - 1 - z) / z^2.

This is the exact solution of eq (25) for the interpolated ``e`` and frozen
``C_f``; it uses no velocity (``k2 delta_n`` is the change of variables
``theta = xi + k2 e`` applied to the interpolated ``e``, not a velocity
measurement).  For ``k2 < 0`` it is unconditionally stable: at ``k2 = -3e6`` and
10 Hz (``lam h = -3e5``) ``exp(lam h) = 0`` and the update is the limit
``theta_n+1 = -(b0 + b1) / lam ~ -(a_n+1 + delta_n)``, the quasi-steady value the
continuous filter reaches in microseconds.  Forward Euler would multiply the
error by ``|1 + k2 h| = 3e5`` per step.  The local error is ``O(h^2)`` (frozen
``C_f``), so the filter alone is first order, like the zero-order hold.

Sample-rate-consistent high-gain term (``gain_form="implicit"``)
----------------------------------------------------------------
The command of law (16) holds the high-gain term ``-k2 theta / C_f = K theta``
with ``K = |k2| / C_f`` (earth frame, per axis).  Against the earth-frame
inertia ``M_eta`` this is a velocity feedback with bandwidth ``K / m``: for the
32 m monohull at ``k2 = -3e6`` that is 25 rad/s in surge at ``theta = 0`` and
far more as ``C_f -> 0``.  Held for ``h = 0.1 s`` (``K h / m >> 2``) the literal
term makes the sampled loop unstable (``gain_form="explicit"`` shows it).
Backward-Euler emulation of ``M_eta s' = -K s + ...`` over one period gives the
held force ``K_eff theta`` with

    K_eff = (K^-1 + h M_eta^-1)^-1 = (diag(C_f / |k2|) + h M_eta^-1)^-1,

the series combination of the design gain ``K`` and the sample-rate inertia
gain ``M_eta / h``.  ``K_eff -> K`` as ``h -> 0`` (the continuous law) and
``K_eff -> M_eta / h`` as ``K -> inf`` (a one-step, dead-beat velocity
correction).  It needs no division by ``C_f``, so it is finite even at the
singularity.  For ``k2 >= 0`` there is no such form and the literal term is used.

Singularity, dropouts and heading
---------------------------------
* The sampled filter can step past ``|theta| = pi/2`` where ``f = tan theta``
  is singular: the continuous loop is kept off it only by the plant responding
  within microseconds, which a held command cannot do (a 3 m/s initial velocity
  error puts the quasi-steady ``theta`` beyond ``pi/2``).  ``"clip"`` (default)
  projects ``theta`` onto ``|theta_i| <= pi/2 - singular_margin`` and counts the
  step in ``n_clipped``; ``"stop"`` sets the status ``filter_singular`` and the
  controller commands zero from then on.
* Dropouts: a missing channel is *predicted* (default): the pose advances with
  the controller's own virtual velocity ``alpha = eta_d' - theta - Atan e``
  (the velocity at which ``s = 0``), which is bounded (``|alpha - eta_d'| < pi``
  per axis) and keeps the filter coasting (``theta' ~ C_f (Atan e - theta)``).
  ``"hold"`` repeats the last value instead; the filter then sees the ship stop
  (``e' = -eta_d'``), a velocity spike that a high-gain filter amplifies.
* Heading: compass samples in ``[-pi, pi)`` are unwrapped against the previous
  (measured or predicted) heading, ``psi_n = psi_n-1 + wrap(psi_meas - psi_n-1)``,
  so the filter sees a continuous ``e_3``.  ``Atan`` and ``C_e`` use the wrapped
  heading error, as in :func:`shiptrack.control.control_law.tracking_error`.

Saturation
----------
The filter uses only measurements, never the command, so actuator saturation
cannot make its state inconsistent (there is nothing to wind up): under
saturation it keeps estimating ``Atan f`` from the measured motion, and the
controller simply asks for more than it gets.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.blocks import Measurement, StepReport
from shiptrack.control import control_law as law
from shiptrack.control.controller import AtanTracking
from shiptrack.model.dynamics import mass_earth, rotation, wrap_angle
from shiptrack.world.reference import Reference

__all__ = [
    "Measurement",
    "ControllerState",
    "ControllerStatus",
    "SampledController",
    "filter_step",
    "implicit_gain",
    "sampled_command",
    "phi_functions",
    "DROPOUT_POLICIES",
    "SINGULAR_POLICIES",
    "GAIN_FORMS",
]

Array = NDArray[np.float64]

DROPOUT_POLICIES: tuple[str, ...] = ("predict", "hold")
SINGULAR_POLICIES: tuple[str, ...] = ("clip", "stop")
GAIN_FORMS: tuple[str, ...] = ("implicit", "explicit")


class ControllerStatus(enum.StrEnum):
    """State of a :class:`SampledController`.  Only ``OK`` commands thrust."""

    WAITING = "waiting"  # no complete measurement yet: command is zero
    OK = "ok"
    FILTER_SINGULAR = "filter_singular"  # singular_policy="stop" tripped
    NON_FINITE = "non_finite"  # a non-finite value reached the filter


def _frozen(a: ArrayLike) -> Array:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ControllerState:
    """Explicit state of the sampled controller (returned by every step).

    Attributes
    ----------
    status : ControllerStatus
    t : float
        Time of the last step, s (``nan`` before the first).
    eta : ndarray (3,)
        Pose used at the last step, ``[x, y, psi]`` (m, m, rad); ``psi`` is
        unwrapped (continuous), and predicted where a channel was missing.
    e_lift : ndarray (3,)
        ``eta - eta_d`` with the continuous heading error, at the last step.
    theta : ndarray (3,)
        Filter variable ``Atan f`` (rad-like), ``|theta_i| < pi/2``.
    n_steps, n_clipped, n_position_missing, n_heading_missing : int
        Counters: steps taken, steps where ``theta`` was projected off the
        singularity, steps with a predicted position / heading.
    """

    status: ControllerStatus = ControllerStatus.WAITING
    t: float = math.nan
    eta: Array = field(default_factory=lambda: _frozen(np.full(3, np.nan)))
    e_lift: Array = field(default_factory=lambda: _frozen(np.full(3, np.nan)))
    theta: Array = field(default_factory=lambda: _frozen(np.zeros(3)))
    n_steps: int = 0
    n_clipped: int = 0
    n_position_missing: int = 0
    n_heading_missing: int = 0

    def xi(self, k2: float) -> Array:
        """Output-feedback filter state of eq (25), ``xi = theta - k2 e`` (ill-conditioned)."""
        return self.theta - k2 * self.e_lift


def phi_functions(z: ArrayLike) -> tuple[Array, Array, Array]:
    """``exp(z)``, ``phi1(z) = (e^z - 1)/z`` and ``phi2(z) = (e^z - 1 - z)/z^2``.

    Series for ``|z| < 1e-3`` avoid cancellation; ``expm1`` is used otherwise.
    Overflow for large positive ``z`` (``k2 > 0``) gives ``inf``, which the
    caller reports.
    """
    z = np.asarray(z, dtype=float)
    small = np.abs(z) < 1e-3
    zs = np.where(small, 1.0, z)
    with np.errstate(over="ignore", invalid="ignore"):
        em1 = np.expm1(z)
        p1 = np.where(small, 1.0 + z / 2 + z * z / 6 + z**3 / 24, em1 / zs)
        p2 = np.where(small, 0.5 + z / 6 + z * z / 24 + z**3 / 120, (em1 - z) / (zs * zs))
        return np.exp(z), p1, p2


def _wrapped(e_lift: ArrayLike) -> Array:
    """Copy of ``e_lift`` with the heading error wrapped to ``[-pi, pi)``."""
    e = np.array(e_lift, dtype=float)
    e[2] = wrap_angle(e[2])
    return e


def filter_step(
    theta: ArrayLike, e_prev: ArrayLike, e_new: ArrayLike, h: float, k2: float
) -> Array:
    """Advance ``theta = Atan f`` of filter (25) over one sample interval.

    Exact integration of the filter for ``e`` interpolated linearly between
    the samples and ``C_f`` frozen at ``theta`` (module docstring).

    Parameters
    ----------
    theta : array_like (3,)
        Filter variable at ``t_n``.
    e_prev, e_new : array_like (3,)
        Tracking errors ``eta - eta_d`` at ``t_n`` and ``t_n + h`` with a
        continuous (unwrapped) heading error; m, m, rad.
    h : float
        Interval, s (> 0).
    k2 : float
        Gain of eq (17), 1/s.

    Returns
    -------
    ndarray (3,)
        ``theta`` at ``t_n + h``.
    """
    theta = np.asarray(theta, dtype=float)
    e_prev = np.asarray(e_prev, dtype=float)
    e_new = np.asarray(e_new, dtype=float)
    a0, a1 = np.arctan(_wrapped(e_prev)), np.arctan(_wrapped(e_new))
    c = np.cos(theta) ** 2
    delta = (e_new - e_prev) / h
    E, p1, p2 = phi_functions((k2 - c) * h)
    b0 = (c + k2) * a0 + k2 * delta
    b1 = (c + k2) * (a1 - a0)
    with np.errstate(over="ignore", invalid="ignore"):
        return E * theta + h * p1 * b0 + h * p2 * b1


def implicit_gain(M: ArrayLike, psi: float, theta: ArrayLike, k2: float, h: float) -> Array:
    """Sample-rate-consistent gain ``K_eff = (diag(C_f/|k2|) + h M_eta^-1)^-1``.

    Earth frame, kg/s.  Symmetric positive definite for ``k2 < 0`` and
    ``h > 0``; tends to ``diag(|k2| / C_f)`` as ``h -> 0``.  See the module
    docstring.
    """
    if not k2 < 0:
        raise ValueError(f"implicit_gain needs k2 < 0, got {k2}")
    Cf = np.cos(np.asarray(theta, dtype=float)) ** 2
    M_eta_inv = np.linalg.inv(mass_earth(M, psi))
    return np.linalg.inv(np.diag(Cf / -k2) + h * M_eta_inv)


def sampled_command(
    M: ArrayLike,
    D: ArrayLike,
    psi: float,
    e: ArrayLike,
    theta: ArrayLike,
    k2: float,
    eta_d_dot: ArrayLike,
    eta_d_ddot: ArrayLike,
    h: float,
    gain_form: str = "implicit",
) -> Array:
    """Body-frame command of law (16) for a command held over ``h`` seconds.

    ``"explicit"`` is law (16) verbatim (:func:`shiptrack.control.control_law.control_law`).
    ``"implicit"`` replaces its high-gain term ``-k2 theta / C_f`` by
    ``K_eff theta`` (:func:`implicit_gain`); all other terms are unchanged.
    Units: N, N, N m.
    """
    if gain_form == "explicit" or not k2 < 0:
        return law.control_law(M, D, psi, e, theta, k2, eta_d_dot, eta_d_ddot)
    rest = law.control_law(M, D, psi, e, theta, 0.0, eta_d_dot, eta_d_ddot)
    high = implicit_gain(M, psi, theta, k2, h) @ np.asarray(theta, dtype=float)
    return rest + rotation(psi).T @ high


@dataclass(frozen=True, eq=False)
class SampledController:
    """Output-feedback tracking controller (16) + filter (25) at a fixed period.

    Parameters
    ----------
    controller : AtanTracking
        Nominal model (``controller.vessel``) and gain ``k2``.  Its feedback
        mode is ignored: the sampled controller is output feedback.
    reference : Reference
        Desired trajectory ``eta_d(t)`` with its derivatives.
    period : float
        Sample and command-hold period ``h``, s (e.g. 0.1 for 10 Hz).
    gain_form : {"implicit", "explicit"}
        High-gain term of the command (module docstring).  Default ``"implicit"``.
    dropout_policy : {"predict", "hold"}
        What replaces a missing channel.  Default ``"predict"``.
    singular_policy : {"clip", "stop"}
        What to do when ``|theta_i|`` reaches ``pi/2 - singular_margin``.
    singular_margin : float
        Distance kept from the singularity, rad, in ``(0, 0.5]``.
    """

    controller: AtanTracking
    reference: Reference
    period: float
    gain_form: str = "implicit"
    dropout_policy: str = "predict"
    singular_policy: str = "clip"
    singular_margin: float = 1e-3

    def __post_init__(self) -> None:
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period)
                and self.period > 0):
            raise ValueError(f"period must be a finite time > 0 s, got {self.period!r}")
        for name, choices in (("gain_form", GAIN_FORMS), ("dropout_policy", DROPOUT_POLICIES),
                              ("singular_policy", SINGULAR_POLICIES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        if not 0 < self.singular_margin <= 0.5:
            raise ValueError(
                f"singular_margin must be in (0, 0.5] rad, got {self.singular_margin!r}"
            )

    @property
    def k2(self) -> float:
        """Gain of eq (17), 1/s."""
        return self.controller.k2

    @property
    def rate(self) -> float:
        """Sample rate, Hz."""
        return 1.0 / self.period

    def initial_state(self) -> ControllerState:
        """The state before the first sample: waiting, ``theta = 0``."""
        return ControllerState()

    def describe(self) -> dict[str, object]:
        """Static parameters, for ``result.stats`` (:func:`shiptrack.blocks.describe`)."""
        return dict(
            type="atan", period=self.period, k2=self.k2, gain_form=self.gain_form,
            dropout_policy=self.dropout_policy, singular_policy=self.singular_policy,
            nominal=self.controller.vessel.name,
        )

    def report(self, state: ControllerState) -> StepReport:
        """Status, recorded signals and counters of ``state`` (a ``blocks.StepReport``).

        Signals: ``eta_used`` (the pose the step used, m, m, rad) and ``theta``
        (``Atan f`` after the step).  A ``"stop"`` at the singularity ends the
        run as ``filter_singular``, a non-finite value as ``diverged``.
        """
        counters = dict(n_clipped=state.n_clipped, n_position_missing=state.n_position_missing,
                        n_heading_missing=state.n_heading_missing)
        signals = {"eta_used": state.eta, "theta": state.theta}
        if state.status is ControllerStatus.FILTER_SINGULAR:
            return StepReport(
                "filter_singular",
                f"filter singularity at t = {state.t:.6g} s: |Atan f| reached pi/2 - "
                f"{self.singular_margin:g} (singular_policy='stop')", signals, counters)
        if state.status is ControllerStatus.NON_FINITE:
            return StepReport(
                "diverged", f"controller produced a non-finite value at t = {state.t:.6g} s",
                signals, counters)
        return StepReport(state.status.value, "", signals, counters)

    # -- the step ---------------------------------------------------------------
    def _pose(self, state: ControllerState, meas: Measurement, t: float):
        """Measured-or-predicted pose with unwrapped heading; which channels were missing."""
        pos, hdg = meas.position, meas.heading
        pos_ok = pos is not None and np.all(np.isfinite(np.asarray(pos, dtype=float)))
        hdg_ok = hdg is not None and math.isfinite(float(hdg))
        if state.status is ControllerStatus.WAITING:
            if not (pos_ok and hdg_ok):
                return None, not pos_ok, not hdg_ok
            return np.array([*np.asarray(pos, dtype=float)[:2], float(hdg)]), False, False
        if self.dropout_policy == "predict":
            eta_d_dot = self.reference.evaluate(state.t)[1]
            velocity = law.virtual_velocity(_wrapped(state.e_lift), state.theta, eta_d_dot)
            guess = state.eta + (t - state.t) * velocity
        else:
            guess = np.array(state.eta)
        eta = guess.copy()
        if pos_ok:
            eta[:2] = np.asarray(pos, dtype=float)[:2]
        if hdg_ok:
            eta[2] = guess[2] + wrap_angle(float(hdg) - guess[2])
        return eta, not pos_ok, not hdg_ok

    def step(
        self, state: ControllerState, measurement: Measurement, t: float
    ) -> tuple[Array, ControllerState]:
        """One controller sample: measurement in, command and new state out.

        Parameters
        ----------
        state : ControllerState
            From :meth:`initial_state` or the previous step.
        measurement : Measurement
            Sample at time ``t``; missing channels are ``None``.
        t : float
            Sample time, s; must increase from step to step.

        Returns
        -------
        command : ndarray (3,)
            Body-frame ``[tau_u, tau_v, tau_r]`` (N, N, N m) to hold until the
            next step.  Zero while waiting for a first full measurement or
            after a stop.
        state : ControllerState
            The new state.
        """
        zero = np.zeros(3)
        if state.status in (ControllerStatus.FILTER_SINGULAR, ControllerStatus.NON_FINITE):
            return zero, replace(state, n_steps=state.n_steps + 1)
        if state.status is not ControllerStatus.WAITING and not t > state.t:
            raise ValueError(f"step times must increase: got t = {t} after {state.t}")
        eta, pos_missing, hdg_missing = self._pose(state, measurement, t)
        counts = dict(
            n_steps=state.n_steps + 1,
            n_position_missing=state.n_position_missing + int(pos_missing),
            n_heading_missing=state.n_heading_missing + int(hdg_missing),
        )
        if eta is None:
            return zero, replace(state, **counts)
        eta_d, eta_d_dot, eta_d_ddot = self.reference.evaluate(t)
        e_lift = eta - eta_d
        k2 = self.k2
        if state.status is ControllerStatus.WAITING:
            theta = np.zeros(3)  # f(0) = 0, i.e. xi(0) = -k2 e(0), eq (25)
        else:
            theta = filter_step(state.theta, state.e_lift, e_lift, t - state.t, k2)
        if not np.all(np.isfinite(theta)) or not np.all(np.isfinite(e_lift)):
            bad = replace(state, status=ControllerStatus.NON_FINITE, t=t, **counts)
            return zero, bad
        limit = math.pi / 2 - self.singular_margin
        clipped = bool(np.any(np.abs(theta) > limit))
        status = ControllerStatus.OK
        if clipped:
            if self.singular_policy == "stop":
                status = ControllerStatus.FILTER_SINGULAR
            theta = np.clip(theta, -limit, limit)
        new = ControllerState(
            status=status, t=float(t), eta=_frozen(eta), e_lift=_frozen(e_lift),
            theta=_frozen(theta), n_clipped=state.n_clipped + int(clipped), **counts,
        )
        if status is not ControllerStatus.OK:
            return zero, new
        v = self.controller.vessel
        command = sampled_command(
            v.M, v.D, eta[2], _wrapped(e_lift), theta, k2, eta_d_dot, eta_d_ddot,
            self.period, self.gain_form,
        )
        if not np.all(np.isfinite(command)):
            return zero, replace(new, status=ControllerStatus.NON_FINITE)
        return command, new
