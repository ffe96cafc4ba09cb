"""Sampled-data closed loop: a continuous ship, a discrete controller, held commands.

:func:`simulate_sampled` runs the loop a ship's computer runs:

1. at each tick ``t_n = n h`` read the newest sensor samples that have
   arrived (``t_k + latency <= t_n``); a sensor with no new valid sample
   gives a missing channel;
2. step the :class:`~shiptrack.control.sampled.SampledController`;
3. hold its command over ``[t_n, t_n + h)``, through the actuators
   (saturation, rate limit, lag: :mod:`shiptrack.world.actuators`, in closed form);
4. integrate the :class:`~shiptrack.model.plant.Plant` with ``scipy.integrate.solve_ivp``
   (DOP853 by default; the controller is outside the ODE, so it is not
   stiff), split at the actuator ramp ends and the random-force switches so
   that the integrator only sees smooth pieces.

Samples a sensor takes between ticks measure the true state at their own
instants (dense output of the integrator), so latency and sensor rates
different from the controller's are exact.  The run never raises for a run
that goes wrong: it ends with a :class:`~shiptrack.sim.result.Status` and a message.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.blocks import (
    ActuatorSet,
    Allocator,
    Controller,
    Estimate,
    Measurement,
    Observer,
    ReferenceTrajectory,
    ThrusterSet,
    describe,
    inputs_of,
    report_of,
)
from shiptrack.model.dynamics import rotation, wrap_angle
from shiptrack.model.plant import Plant
from shiptrack.model.vessel import Vessel
from shiptrack.sim import labelled
from shiptrack.sim.options import (
    BudgetExhausted,
    EvaluationBudget,
    step_budget_message,
    tick_evaluation_budget,
)
from shiptrack.sim.result import Status
from shiptrack.sim.signals import SAMPLED, SIGNALS, THRUSTER_FAMILIES, units_of
from shiptrack.world.environment import Environment
from shiptrack.world.reference import tracking_error
from shiptrack.world.sensors import SensorSuite

__all__ = ["LoopOptions", "SampledResult", "simulate_sampled", "SAMPLED_COLUMNS", "ControlState",
           "control_initial", "control_tick", "integrate_hold", "hold_edges"]

Array = NDArray[np.float64]

#: Output columns of :meth:`SampledResult.columns` and their units (:data:`SIGNALS`).
SAMPLED_COLUMNS: dict[str, str] = {
    name: sig.units for name, sig in SIGNALS.items() if SAMPLED in sig.loops
}


@dataclass(frozen=True)
class LoopOptions:
    """Settings of the sampled-data simulation.

    Parameters
    ----------
    t_final : float
        End time, s (> 0).  The last tick is the last ``n h <= t_final``.
    rtol, atol : float
        ``solve_ivp`` tolerances for the plant between samples.
    method : str
        ``solve_ivp`` method (explicit ones suffice: the plant is not stiff).
    divergence_bound : float
        The run ends as ``diverged`` when a position error exceeds this, m.
    speed_bound : float
        The run ends as ``diverged`` when the speed ``sqrt(u^2 + v^2)``
        exceeds this, m/s (a terminal integration event, so that a
        run with absurd forces stops at once).
    """

    t_final: float = 60.0
    rtol: float = 1e-9
    atol: float = 1e-9
    method: str = "DOP853"
    divergence_bound: float = 1e4
    speed_bound: float = 100.0

    def __post_init__(self) -> None:
        for name in ("t_final", "rtol", "atol", "divergence_bound", "speed_bound"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.method not in ("DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA"):
            raise ValueError(f"method must be a solve_ivp method name, got {self.method!r}")


@dataclass(frozen=True, eq=False)
class SampledResult:
    """A sampled-data run, one row per controller tick.

    Attributes
    ----------
    t : ndarray (n,)
        Tick times, s.
    eta, nu : ndarray (n, 3)
        True pose (m, m, rad; continuous heading) and body velocity.
    eta_d : ndarray (n, 3)
        Reference pose.
    e : ndarray (n, 3)
        True tracking error, heading wrapped to ``[-pi, pi)``.
    position_measured : ndarray (n, 2)
        GNSS value the controller received at the tick (NaN: none/dropout).
    heading_measured, yaw_rate_measured : ndarray (n,)
        Compass (wrapped) and gyro values received (NaN: none).
    eta_used : ndarray (n, 3)
        Pose the controller used (measured, or predicted for a missing
        channel; heading unwrapped).
    theta : ndarray (n, 3)
        Filter variable ``Atan f`` after the step.
    tau_command, tau_applied : ndarray (n, 3)
        Commanded force and the force the thrusters apply at the tick (N, N,
        N m): the actuator state at the start of the hold (with lag and rate
        limit), or the command itself when there are no actuators.
    tau_env : ndarray (n, 3)
        Environmental force at the tick (wind, waves, drift, random), body frame.
    current : ndarray (n, 2)
        Earth-frame current at the tick, m/s.
    saturated : ndarray (n, 3) of bool
        Command beyond the actuator limit on each axis.
    status : Status
    message : str
    stats : dict
        ``n_clipped`` (ticks where theta was projected off the singularity),
        ``n_position_missing``, ``n_heading_missing``, ``time_saturated``
        (s per axis), ``time_rate_limited`` (s per axis), ``nfev``,
        ``period``, ``engine`` (``"readable"`` or ``"compiled"``), the
        controller's counters and :func:`~shiptrack.blocks.describe` entries
        (for the atan law ``k2``, ``gain_form``, ``dropout_policy``, ...).
    wall_time : float
        Seconds spent.
    scenario : Scenario or None
        The scenario the run came from, when it came from one.
    signals : dict of str to ndarray (n, ...)
        Per-tick signals the controller (and, prefixed ``observer.``, the
        observer) reported (:class:`~shiptrack.blocks.StepReport`); NaN where a
        block reported nothing.  ``eta_used`` and ``theta`` are also fields.
        With an observer, ``estimate.eta`` and ``estimate.nu`` are the estimate
        the controller got at each tick.
    thrusters : dict of str to ndarray
        With a thruster layout (``thrusters=`` of :func:`simulate_sampled`), per
        tick: ``tau_allocated`` (n, 3), ``B(alpha_c) f_c`` of the allocator's
        commands (N, N, N m); and per thruster (n, r), in the layout's order
        (``stats["thrusters"]``): ``thrust_cmd`` (N) and ``angle_cmd`` (rad), the
        allocator's commands; ``thrust`` (N), ``shaft_speed`` (rev/s), ``angle``
        (rad) and ``power`` (W) at the tick.  ``tau_command`` is then the
        demand and ``tau_applied`` the force the thrusters deliver.  Empty
        without a layout.
    """

    t: Array
    eta: Array
    nu: Array
    eta_d: Array
    e: Array
    position_measured: Array
    heading_measured: Array
    yaw_rate_measured: Array
    eta_used: Array
    theta: Array
    tau_command: Array
    tau_applied: Array
    tau_env: Array
    current: Array
    saturated: NDArray[np.bool_]
    status: Status
    message: str
    stats: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    scenario: Any = None
    signals: dict[str, Array] = field(default_factory=dict)
    thrusters: dict[str, Array] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """True when the run reached ``t_final``."""
        return self.status is Status.OK

    @property
    def tau(self) -> Array:
        """The force the actuators apply at each tick (N, N, N m): ``tau_applied``."""
        return self.tau_applied

    def plot(self, kind: str = "errors", *, ax: Any = None, **options: Any):
        """Plot the run: ``"errors"``, ``"track"`` or ``"controls"`` (commanded and applied).

        ``ax`` draws into given axes; ``options`` are those of
        :func:`shiptrack.sim.plotting.plot`.
        """
        from shiptrack.sim import plotting
        return plotting.plot(self, kind, ax=ax, **options)

    def animate(self, *, fps: float = 10.0, speed: float = 10.0, **options: Any):
        """A top-down animation of the run: hull, reference ghost, track, forces, time.

        Returns a ``matplotlib.animation.FuncAnimation`` (a notebook shows it
        inline; ``.write("run.gif")`` or ``.write("run.mp4")`` writes it);
        ``options`` are those of :func:`shiptrack.sim.animation.animate`.
        docs/animation.md.
        """
        from shiptrack.sim import animation
        return animation.animate(self, fps=fps, speed=speed, **options)

    def rms_error(self, t_from: float = 0.0) -> Array:
        """RMS of the true tracking error over ticks with ``t >= t_from`` (m, m, rad)."""
        m = self.t >= t_from
        return np.sqrt(np.mean(self.e[m] ** 2, axis=0)) if m.any() else np.full(3, np.nan)

    def columns(self) -> dict[str, Array]:
        """All signals as named 1-D arrays, in the order and units of :data:`SIGNALS`.

        ``r_meas`` is written only when the run had a gyro (``stats["sensors"]``).
        """
        cols: dict[str, Array] = {"t": self.t}
        blocks = {
            ("x", "y", "psi"): self.eta, ("u", "v", "r"): self.nu,
            ("x_d", "y_d", "psi_d"): self.eta_d, ("e_x", "e_y", "e_psi"): self.e,
            ("theta_x", "theta_y", "theta_psi"): self.theta,
            ("tau_u", "tau_v", "tau_r"): self.tau_applied,
            ("tau_env_u", "tau_env_v", "tau_env_r"): self.tau_env,
            ("x_meas", "y_meas"): self.position_measured,
            ("x_used", "y_used", "psi_used"): self.eta_used,
            ("tau_cmd_u", "tau_cmd_v", "tau_cmd_r"): self.tau_command,
            ("current_x", "current_y"): self.current,
        }
        for names, block in blocks.items():
            for j, name in enumerate(names):
                cols[name] = block[:, j]
        cols["psi_meas"] = self.heading_measured
        if "gyro" in self.stats.get("sensors", ("gyro",)):
            cols["r_meas"] = self.yaw_rate_measured
        th = self.thrusters
        if th:
            alloc = th["tau_allocated"]
            for j, axis in enumerate("uvr"):
                cols[f"tau_alloc_{axis}"] = alloc[:, j]
                cols[f"alloc_err_{axis}"] = self.tau_command[:, j] - alloc[:, j]
            cols["power"] = np.sum(th["power"], axis=1)
            for family in THRUSTER_FAMILIES:
                for k in range(th[family].shape[1]):
                    cols[f"{family}_{k + 1}"] = th[family][:, k]
        out: dict[str, Array] = {}
        for name in SAMPLED_COLUMNS:
            if name.endswith("_<k>"):
                head = name[:-4]
                out.update({c: v for c, v in cols.items()
                            if c.startswith(head + "_") and c[len(head) + 1:].isdigit()})
            elif name in cols:
                out[name] = cols[name]
        return out

    @property
    def units(self) -> dict[str, str]:
        """Units of the columns this run writes (a subset of :data:`SAMPLED_COLUMNS`)."""
        return units_of(self.columns())

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame`` indexed by time ``t`` (s).

        Units are in ``df.attrs["units"]``; status and message in ``df.attrs``.
        """
        return labelled.to_pandas(self)

    def to_xarray(self):
        """The time series as an ``xarray.Dataset`` with ``units`` and ``long_name``."""
        return labelled.to_xarray(self)

    def __repr__(self) -> str:
        return labelled.short_repr(self)

    def _repr_html_(self) -> str:
        return labelled.html_repr(self)


class _History:
    """Dense plant trajectory for reading delayed sensor samples."""

    def __init__(self, y0: Array) -> None:
        self.y0 = y0
        self.pieces: list[tuple[float, float, Any]] = []

    def add(self, t0: float, t1: float, sol: Any) -> None:
        self.pieces.append((t0, t1, sol))

    def prune(self, t_keep: float) -> None:
        while len(self.pieces) > 1 and self.pieces[0][1] < t_keep:
            self.pieces.pop(0)

    def __call__(self, t: float, y_now: Array, t_now: float) -> Array:
        if t >= t_now - 1e-12:
            return y_now
        if t <= 0.0 or not self.pieces:
            return self.y0
        for t0, t1, sol in reversed(self.pieces):
            if t0 - 1e-12 <= t <= t1 + 1e-12:
                return sol(t)
        return self.pieces[0][2](self.pieces[0][0])


def _read_sensors(sensors, reals, last, t, history, y):
    """Measurement at tick ``t`` and the updated last-used indices."""
    out: dict[str, Any] = {}
    for name in ("gnss", "compass", "gyro"):
        sensor, real = getattr(sensors, name), reals[name]
        if sensor is None:
            if name == "gyro":
                continue
            out[name] = y[:2].copy() if name == "gnss" else float(wrap_angle(y[2]))
            continue
        k = real.latest(t, after=last[name])
        if k is None:
            continue
        last[name] = k
        yk = history(real.times[k], y, t)
        value = sensor.read(real, k, sensor.truth(yk[:3], yk[3:]))
        out[name] = value if name == "gnss" else float(value[0])
    return Measurement(out.get("gnss"), out.get("compass"), out.get("gyro")), last


@dataclass(frozen=True)
class ControlState:
    """The controller side's state between ticks (:func:`control_tick`).

    Attributes
    ----------
    controller, observer : Any
        The blocks' own states (``observer`` is ``None`` without an observer).
    expected : ndarray (3,)
        The state of the controller's copy of the thrusters (``actuator_model``),
        N, N, N m; zeros without one.
    observer_force : ndarray (3,)
        The force the observer is fed at the next tick: the force the controller
        expects over the period that just ended (N, N, N m).
    """

    controller: Any
    observer: Any
    expected: Array
    observer_force: Array


def expectation_model(controller: Controller, observer: Observer | None) -> ActuatorSet | None:
    """The controller's copy of the thrusters that forms the observer's input, or None."""
    return getattr(controller, "actuator_model", None) if observer is not None else None


def control_initial(controller: Controller, observer: Observer | None) -> ControlState:
    """The controller side's state before the first tick."""
    model = expectation_model(controller, observer)
    return ControlState(
        controller=controller.initial_state(),
        observer=None if observer is None else observer.initial_state(),
        expected=np.zeros(3) if model is None else model.initial_state(),
        observer_force=np.zeros(3),
    )


def control_tick(
    controller: Controller, observer: Observer | None, state: ControlState,
    measurement: Measurement, t: float, truth: Array | None = None,
) -> tuple[Array, Any, ControlState, Any, Any]:
    """One tick of the controller side at ``t``: the observer, the controller, the force
    the observer will be fed (steps 2 of the module docstring).

    The one implementation of the blocks' tick: :func:`simulate_sampled`, the
    real-time step (:mod:`shiptrack.sim.realtime`), the FMU-plant loop
    (:mod:`shiptrack.sim.fmu_plant`) and the controller FMU (:mod:`shiptrack.io.fmu`) all
    call it.

    Parameters
    ----------
    controller, observer : Controller, Observer or None
    state : ControlState
        From :func:`control_initial` or the previous tick.
    measurement : Measurement
        The newest samples at ``t`` (``None`` channels: none new).
    t : float
        The tick time, s.
    truth : ndarray (6,), optional
        The true ``[eta, nu]``: what a full-state law gets without an observer.

    Returns
    -------
    command : ndarray
        The controller's command (shape (3,) for a valid one), N, N, N m.
    y : Measurement or Estimate
        What the controller got.
    state : ControlState
        The new state.
    report, observer_report : StepReport or None
        The blocks' reports after the tick.
    """
    ostate, oreport = state.observer, None
    if observer is not None:
        estimate, ostate = observer.update(ostate, measurement, state.observer_force, t)
        oreport = report_of(observer, ostate)
        u = estimate
    elif inputs_of(controller) == "state":
        if truth is None:
            raise ValueError("truth: a full-state controller without an observer needs the "
                             "true state [eta, nu]; give an observer for a live source")
        u = Estimate(eta=truth[:3].copy(), nu=truth[3:].copy())
    else:
        u = measurement
    command, cstate = controller.step(state.controller, u, t)
    command = np.asarray(command, dtype=float)
    report = report_of(controller, cstate)
    model = expectation_model(controller, observer)
    expected = state.expected
    if model is not None and command.shape == (3,):
        expected_seg = model.segment(expected, command, float(controller.period))
        observer_force = expected_seg.mean
        expected = expected_seg.end
    else:
        observer_force = command
    return command, u, ControlState(cstate, ostate, expected, observer_force), report, oreport


def _rhs(plant: Plant, env: Any, t_seg0: float, seg: Any, held: Array, hold_time: float):
    """The plant's right-hand side on one smooth piece of a hold."""
    # hold_time lies inside the piece: the random force keeps the piece's own
    # value up to the piece's end point (where a right-continuous lookup at t
    # would already give the next hold's value).
    def rhs(t: float, s: Array) -> Array:
        eta, nu = s[:3], s[3:]
        tau = seg(t - t_seg0) if seg is not None else held
        tau_total = tau + env.force(t, eta, nu, hold_time)
        nu_dot = plant.acceleration(nu, tau_total, env.current_velocity(t), eta[2])
        return np.concatenate((rotation(eta[2]) @ nu, nu_dot))
    return rhs


def hold_edges(t: float, t1: float, seg: Any, env: Any) -> Array:
    """The cut points of a hold ``[t, t1]``: its ends, the actuators' (or thrusters')
    kinks and the random force's switches inside it, sorted."""
    cuts = np.zeros(0) if seg is None else seg.kinks + t
    inside = (env.breakpoints > t) & (env.breakpoints < t1)
    cuts = np.concatenate((cuts, env.breakpoints[inside]))
    return np.concatenate(([t], np.unique(cuts), [t1]))


def integrate_hold(
    plant: Plant, env: Any, opts: LoopOptions, seg: Any, command: Array, y: Array,
    t: float, t1: float, history: _History | None = None,
) -> tuple[Array, int, str | None, bool]:
    """Integrate the plant over one hold ``[t, t1]`` piece by piece (step 4).

    ``seg`` is the actuators' (or thrusters') force over the hold (callable on
    ``s = time - t``), ``None`` to hold ``command`` exactly.  Each smooth piece
    between :func:`hold_edges` is one ``solve_ivp`` call; its dense output is added
    to ``history`` (for sensor samples between ticks).

    Returns
    -------
    y : ndarray (6,)
        The state at ``t1`` (or where the run stopped).
    nfev : int
        Plant evaluations.
    failed : str or None
        Why the solver failed, if it did.
    too_fast : bool
        The speed bound (a terminal event) was crossed.
    """
    from scipy.integrate import solve_ivp  # here: importing shiptrack does not import scipy

    def speed_event(t: float, s: Array) -> float:
        return opts.speed_bound - math.hypot(s[3], s[4])

    speed_event.terminal = True  # type: ignore[attr-defined]
    edges = hold_edges(t, t1, seg, env)
    nfev = 0
    budget = EvaluationBudget(tick_evaluation_budget(t1 - t))
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a <= 1e-14:
            continue
        rhs = budget.counted(_rhs(plant, env, t, seg, command, 0.5 * (a + b)))
        try:
            with np.errstate(all="ignore"):
                sol = solve_ivp(rhs, (a, b), y, method=opts.method, rtol=opts.rtol,
                                atol=opts.atol, dense_output=True, events=speed_event)
        except BudgetExhausted:
            return y, nfev + budget.used, step_budget_message(t, t1, budget.used), False
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            return y, nfev, f"solver raised {exc!r} on [{a:.6g}, {b:.6g}] s", False
        nfev += sol.nfev
        if sol.status == 1:
            return sol.y[:, -1], nfev, None, True
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            return y, nfev, f"solver failed on [{a:.6g}, {b:.6g}] s: {sol.message}", False
        if history is not None:
            history.add(a, b, sol.sol)
        y = sol.y[:, -1]
    return y, nfev, None, False


def simulate_sampled(
    controller: Controller,
    plant: Plant | Vessel,
    eta0: ArrayLike,
    nu0: ArrayLike,
    *,
    sensors: SensorSuite | None = None,
    actuators: ActuatorSet | None = None,
    environment: Environment | None = None,
    options: LoopOptions | None = None,
    reference: ReferenceTrajectory | None = None,
    observer: Observer | None = None,
    progress: Callable[[float, float], None] | None = None,
    allocator: Allocator | None = None,
    thrusters: ThrusterSet | None = None,
) -> SampledResult:
    """Simulate a sampled-data loop assembled from blocks (:mod:`shiptrack.blocks`).

    Parameters
    ----------
    controller : Controller
        Any object with ``period``, ``initial_state()`` and ``step(state, y, t)``;
        e.g. :class:`~shiptrack.control.sampled.SampledController` (the paper's
        output-feedback law) or a user's own law.
    plant : Plant or Vessel
        The true ship (a ``Vessel`` means no model error).
    eta0, nu0 : array_like (3,)
        Initial pose (m, m, rad) and body velocity (m/s, m/s, rad/s).
    sensors : SensorSuite, optional
        ``None``: ideal GNSS and compass at the controller rate.
    actuators : ActuatorSet, optional
        ``None``: the command is applied exactly.
    environment : Environment, optional
        ``None``: calm water.
    options : LoopOptions, optional
    reference : ReferenceTrajectory, optional
        The trajectory the recorded tracking error ``e`` is measured against.
        Default: ``controller.reference`` when the controller has one.
    observer : Observer, optional
        Turns measurements into an :class:`~shiptrack.blocks.Estimate` for a
        controller with ``inputs = "state"``.  Without one, such a controller
        gets the true state.  At each tick it is fed the force over the
        period that just ended that the controller expects: when the
        controller has an ``actuator_model`` (its own copy of the thrusters),
        its command passed through that model from the model's own state
        (kept by the loop, started at zero) and averaged over the tick
        (:attr:`~shiptrack.world.actuators.ActuatorSegment.mean`, exact);
        otherwise the command.  Never the plant's applied force.
    progress : callable, optional
        ``progress(t, t_final)`` (simulated seconds) about every 1 % of the ticks
        (:func:`shiptrack.progress.bar` gives one).
    allocator, thrusters : Allocator, ThrusterSet, optional
        A thruster layout, given together and instead of ``actuators``
        (e.g. :class:`~shiptrack.control.allocators.QPAllocation` and
        :class:`~shiptrack.world.propulsion.ThrusterDynamics`).  Each tick the
        controller's command is the demand; the allocator turns it into a
        thrust and an angle per thruster, held over the period; the thrusters'
        shaft speeds and angles follow their closed-form dynamics inside the
        plant's integration (split at their ramp ends), and the hull gets
        ``B(alpha(s)) T(n(s))``.  Recorded in ``result.thrusters``; the energy
        (J per thruster, ``stats["energy"]``) is the integral of the shaft
        power over the run, and ``stats["time_at_limit"]`` the time each
        thruster's command sat at its thrust limit (s).

    Returns
    -------
    SampledResult
        Never raises for a run that goes wrong: the status and message say why
        it ended.  Signals that the controller's ``report`` gives (for the atan
        law ``eta_used`` and ``theta``) are recorded per tick in
        ``result.signals``.
    """
    start = time.perf_counter()
    reference, h, y = _check_inputs(controller, reference, allocator, thrusters, actuators,
                                    eta0, nu0)
    opts = options or LoopOptions()
    plant = plant if isinstance(plant, Plant) else Plant.from_vessel(plant)
    sensors = sensors or SensorSuite()
    feeds_state = inputs_of(controller) == "state"
    env = (environment or Environment()).realise(opts.t_final)
    n_ticks = math.floor(opts.t_final / h * (1 + 1e-12)) + 1
    reals, last, max_latency = _realise_sensors(sensors, opts.t_final)
    history = _History(y.copy())
    # The force the observer is fed: the controller's expectation of the thrusters (its
    # command through its own actuator model, averaged over the tick), kept as loop state
    # (ControlState); never the plant's applied force (an oracle).  Without a model: the
    # command.
    control = control_initial(controller, observer)
    applied = np.zeros(3) if actuators is None else actuators.initial_state()
    command = np.zeros(3)
    if thrusters is not None:
        astate = allocator.initial_state()
        tstate = thrusters.initial_state()
        budget_lo, budget_hi = thrusters.budget
        n_thr = len(thrusters.names)
        energy, time_limit = np.zeros(n_thr), np.zeros(n_thr)
        thr_rec: dict[str, list] = {k: [] for k in ("tau_allocated", "thrust_cmd", "angle_cmd",
                                                    "thrust", "shaft_speed", "angle", "power")}

    rec = {name: [] for name in ("t", "eta", "nu", "eta_d", "e", "pos", "hdg", "gyro",
                                 "cmd", "applied", "env", "cur", "sat")}
    signals: dict[str, list] = {}
    time_sat, time_rate = np.zeros(3), np.zeros(3)
    nfev = 0
    status, message = Status.OK, "reached t_final"
    report = report_of(controller, control.controller)
    oreport = None

    every = max(1, n_ticks // 100)
    for n in range(n_ticks):
        if progress is not None and n % every == 0:
            progress(n * h, opts.t_final)
        t = n * h
        meas, last = _read_sensors(sensors, reals, last, t, history, y)
        command, u, control, report, oreport = control_tick(
            controller, observer, control, meas, t, truth=y if feeds_state else None)
        _record_tick(rec, t, y, reference.evaluate(t)[0], meas, command)
        _record_signals(signals, n, report, oreport, u if observer is not None else None)
        tcmd = None
        if thrusters is not None and command.shape == (3,):
            try:
                tcmd, astate = allocator.step(astate, command, t)
            except (RuntimeError, ValueError, ArithmeticError) as exc:  # e.g. the QP solver
                status, message = Status.SOLVER_FAILED, f"allocation failed at t = {t:.6g} s: {exc}"
                _record_failed_allocation(rec, thr_rec, env, t, y, n_thr)
                break
            seg = thrusters.segment(tstate, tcmd, h)
            _record_thrusters(thr_rec, thrusters, tcmd, seg)
            sat = (command > budget_hi) | (command < budget_lo)
        else:
            seg = None if actuators is None else actuators.segment(applied, command, h)
            sat = (np.zeros(3, bool) if actuators is None else np.abs(command) > actuators.limit)
        rec["applied"].append(command.copy() if seg is None else seg(0.0))
        rec["env"].append(env.force(t, y[:3], y[3:]))
        rec["cur"].append(env.current_velocity(t))
        rec["sat"].append(sat)

        ending = _tick_ending(report, oreport, command, t)
        if ending is not None:
            status, message = ending
            break
        if n == n_ticks - 1:
            break

        t1 = (n + 1) * h
        if seg is None:
            pass
        elif tcmd is not None:
            time_sat += h * sat
            energy += seg.energy()
            time_limit += h * thrusters.at_limit(tcmd)
        else:
            time_sat += h * seg.saturated
            time_rate += seg.rate_limited_time
        y, used, failed, too_fast = integrate_hold(plant, env, opts, seg, command, y, t, t1,
                                                   history)
        nfev += used
        ending = _hold_ending(failed, too_fast, y, reference, t, t1, opts)
        if ending is not None:
            status, message = ending
            break
        history.prune(t1 - max_latency - h)
        if actuators is not None:
            applied = seg.end
        if tcmd is not None:
            tstate = seg.end

    n_rec = len(rec["t"])
    stats = _run_stats(controller, observer, report, oreport, sensors, n_ticks=n_rec,
                       time_saturated=time_sat, time_rate_limited=time_rate, nfev=nfev,
                       period=h, engine="readable", method=opts.method, plant=plant.name)
    thr_arrays: dict[str, Array] = {}
    if thrusters is not None:
        stats.update(thrusters=list(thrusters.names), energy=energy, time_at_limit=time_limit,
                     allocation=describe(allocator),
                     **{f"allocation.{k}": v
                        for k, v in report_of(allocator, astate).counters.items()})
        thr_arrays = _thruster_arrays(thr_rec, len(thrusters.names), n_rec)
    return _sampled_result(rec, signals, thr_arrays, status, message, stats, start)


def _sampled_result(rec: dict[str, list], signals: dict[str, list],
                    thr_arrays: dict[str, Array], status: Status, message: str,
                    stats: dict[str, Any], start: float) -> SampledResult:
    """The recorded rows as a :class:`SampledResult` (``start``: the run's start time)."""
    n_rec = len(rec["t"])
    arr = {k: np.array(v) for k, v in rec.items()}
    sig = {k: _stack(v, n_rec) for k, v in signals.items()}
    return SampledResult(
        t=arr["t"], eta=arr["eta"], nu=arr["nu"], eta_d=arr["eta_d"], e=arr["e"],
        position_measured=arr["pos"], heading_measured=arr["hdg"],
        yaw_rate_measured=arr["gyro"],
        eta_used=sig.get("eta_used", np.full((n_rec, 3), np.nan)),
        theta=sig.get("theta", np.full((n_rec, 3), np.nan)),
        tau_command=arr["cmd"], tau_applied=arr["applied"], tau_env=arr["env"],
        current=arr["cur"], saturated=arr["sat"], status=status, message=message,
        stats=stats, wall_time=time.perf_counter() - start, signals=sig, thrusters=thr_arrays,
    )


def _tick_ending(report: Any, oreport: Any, command: Array,
                 t: float) -> tuple[Status, str] | None:
    """``(status, message)`` when this tick ends the run: a block's report says so
    (the observer's first), or the command is not 3 numbers; else ``None``."""
    ending = next((r for r in (oreport, report) if r is not None and r.ends_run), None)
    if ending is not None:
        return Status(ending.status), ending.message
    if command.shape != (3,):
        return Status.DIVERGED, (f"controller returned a command of shape {command.shape} at "
                                 f"t = {t:.6g} s; it must be [tau_u, tau_v, tau_r]")
    return None


def _hold_ending(failed: str | None, too_fast: bool, y: Array, reference: Any, t: float,
                 t1: float, opts: LoopOptions) -> tuple[Status, str] | None:
    """``(status, message)`` when the hold ``[t, t1]`` ends the run: the integrator
    failed, the speed bound was passed, or the position error at ``t1`` exceeds
    ``opts.divergence_bound``; else ``None``."""
    if failed:
        return Status.SOLVER_FAILED, failed
    if too_fast:
        return Status.DIVERGED, (f"diverged in t = [{t:.6g}, {t1:.6g}] s: speed exceeded "
                                 f"{opts.speed_bound:g} m/s")
    err = np.abs(y[:2] - reference.evaluate(t1)[0][:2])
    if np.max(err) > opts.divergence_bound:
        return Status.DIVERGED, (f"diverged at t = {t1:.6g} s: position error exceeded "
                                 f"{opts.divergence_bound:g} m")
    return None


def _check_inputs(controller: Any, reference: Any, allocator: Any, thrusters: Any,
                  actuators: Any, eta0: ArrayLike, nu0: ArrayLike) -> tuple[Any, float, Array]:
    """The checks :func:`simulate_sampled` makes before it starts: ``(reference, h, y0)``.

    The reference defaults to ``controller.reference``; ``h`` is the controller's
    period; ``y0 = [eta0, nu0]``.  A thruster layout needs both ``allocator`` and
    ``thrusters`` and excludes ``actuators``.
    """
    if (allocator is None) != (thrusters is None):
        raise ValueError("allocator and thrusters: give both (a thruster layout) or neither")
    if thrusters is not None and actuators is not None:
        raise ValueError("actuators: a thruster layout (allocator, thrusters) replaces the "
                         "per-axis actuators; give one or the other")
    if reference is None:
        reference = getattr(controller, "reference", None)
    if reference is None:
        raise ValueError(
            "reference: pass the trajectory to track (reference=...); the controller "
            f"{type(controller).__name__} has no 'reference' attribute"
        )
    h = float(controller.period)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"controller.period must be a finite time > 0 s, got {h!r}")
    y = np.concatenate((np.asarray(eta0, dtype=float), np.asarray(nu0, dtype=float)))
    if y.shape != (6,) or not np.all(np.isfinite(y)):
        raise ValueError("eta0 and nu0 must be 3 finite numbers each")
    return reference, h, y


def _realise_sensors(sensors: SensorSuite, t_final: float) -> tuple[dict, dict, float]:
    """Each sensor's drawn errors over the run, the last-read sample indices (none yet),
    and how far back in time the loop must keep the state history for them (s)."""
    names = ("gnss", "compass", "gyro")
    reals = {name: (None if getattr(sensors, name) is None
                    else getattr(sensors, name).realise(t_final)) for name in names}
    last = {name: -1 for name in names}
    max_latency = max([getattr(sensors, n).latency + 2.0 / getattr(sensors, n).rate
                       for n in names if getattr(sensors, n) is not None] + [0.0])
    return reals, last, max_latency


def _record_tick(rec: dict[str, list], t: float, y: Array, eta_d: Array, meas: Any,
                 command: Array) -> None:
    """One tick's state, reference, tracking error, measurements and command."""
    rec["t"].append(t)
    rec["eta"].append(y[:3].copy())
    rec["nu"].append(y[3:].copy())
    rec["eta_d"].append(eta_d)
    rec["e"].append(tracking_error(y[:3], eta_d))
    rec["pos"].append(np.full(2, np.nan) if meas.position is None else meas.position)
    rec["hdg"].append(np.nan if meas.heading is None else meas.heading)
    rec["gyro"].append(np.nan if meas.yaw_rate is None else meas.yaw_rate)
    rec["cmd"].append(command)


def _record_signals(signals: dict[str, list], n: int, report: Any, oreport: Any,
                    estimate: Any) -> None:
    """Tick ``n``'s block signals: the controller's, the observer's (``observer.``), and
    the estimate the controller got (``estimate.eta``, ``estimate.nu``; ``None``: no
    observer).  A signal a block did not report this tick is recorded as ``None``."""
    for source, rep in (("", report), ("observer.", oreport)):
        for key, value in ({} if rep is None else rep.signals).items():
            signals.setdefault(source + key, [None] * n).append(np.array(value, dtype=float))
    if estimate is not None:  # metrics read estimate.nu
        for key in ("eta", "nu"):
            signals.setdefault(f"estimate.{key}", [None] * n).append(
                np.array(getattr(estimate, key), dtype=float))
    for column in signals.values():
        if len(column) < n + 1:
            column.append(None)


def _run_stats(controller: Any, observer: Any, report: Any, oreport: Any,
               sensors: SensorSuite, n_ticks: int, **figures: Any) -> dict[str, Any]:
    """``result.stats`` of a readable run: the controller's description and counters,
    the observer's (``observer.`` keys), the sensors present, and ``figures``."""
    counters = dict(report.counters)
    if oreport is not None:
        counters.update({f"observer.{k}": v for k, v in oreport.counters.items()})
    about = describe(controller)
    stats = {k: v for k, v in about.items() if k != "type"}
    stats.update(
        n_ticks=n_ticks, **counters, **figures, controller=about,
        sensors=[n for n in ("gnss", "compass", "gyro") if getattr(sensors, n) is not None],
    )
    if observer is not None:
        stats["observer"] = describe(observer)
    return stats


def _thruster_arrays(thr_rec: dict[str, list], r: int, n_rec: int) -> dict[str, Array]:
    """The recorded thruster signals as arrays of ``n_rec`` rows (``r`` thrusters)."""
    out = {k: (np.array(v) if v else np.zeros((0, 3 if k == "tau_allocated" else r)))
           for k, v in thr_rec.items()}
    return {k: v[:n_rec] for k, v in out.items()}


def _record_failed_allocation(rec: dict[str, list], thr_rec: dict[str, list], env: Any,
                              t: float, y: Array, n_thr: int) -> None:
    """The last tick's rows when the allocator failed: no force applied (NaN)."""
    rec["applied"].append(np.full(3, np.nan))
    rec["env"].append(env.force(t, y[:3], y[3:]))
    rec["cur"].append(env.current_velocity(t))
    rec["sat"].append(np.zeros(3, bool))
    for key in thr_rec:
        thr_rec[key].append(np.full(3 if key == "tau_allocated" else n_thr, np.nan))


def _record_thrusters(rec: dict[str, list], thrusters: Any, command: Any, seg: Any) -> None:
    """One tick's thruster signals: the commands, their allocated force, the state at s = 0."""
    rec["tau_allocated"].append(np.asarray(thrusters.force(command.thrust, command.angle)))
    rec["thrust_cmd"].append(np.asarray(command.thrust, dtype=float).copy())
    rec["angle_cmd"].append(np.asarray(command.angle, dtype=float).copy())
    rec["thrust"].append(seg.thrust(0.0))
    rec["shaft_speed"].append(seg.speed(0.0))
    rec["angle"].append(seg.angle(0.0))
    rec["power"].append(seg.power(0.0))


def _stack(values: list, n: int) -> Array:
    """Per-tick values as one array, NaN where a block reported nothing."""
    shape = next((np.shape(v) for v in values if v is not None), ())
    out = np.full((n, *shape), np.nan)
    for i, v in enumerate(values[:n]):
        if v is not None:
            out[i] = v
    return out
