"""Sampled-data closed loop: a continuous ship, a discrete controller, held commands.

:func:`simulate_sampled` runs the loop a ship's computer runs:

1. at each tick ``t_n = n h`` read the newest sensor samples that have
   arrived (``t_k + latency <= t_n``); a sensor with no new valid sample
   gives a missing channel;
2. step the :class:`~shiptrack.sampled.SampledController`;
3. hold its command over ``[t_n, t_n + h)``, through the actuators
   (saturation, rate limit, lag: :mod:`shiptrack.actuators`, in closed form);
4. integrate the :class:`~shiptrack.plant.Plant` with ``scipy.integrate.solve_ivp``
   (DOP853 by default; the controller is outside the ODE, so it is not
   stiff), split at the actuator ramp ends and the random-force switches so
   that the integrator only sees smooth pieces.

Samples a sensor takes between ticks measure the true state at their own
instants (dense output of the integrator), so latency and sensor rates
different from the controller's are exact.  The run never raises for a run
that goes wrong: it ends with a :class:`~shiptrack.result.Status` and a message.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from shiptrack import control_law as law
from shiptrack.actuators import Actuators
from shiptrack.environment import Environment
from shiptrack.model import rotation, wrap_angle
from shiptrack.plant import Plant
from shiptrack.result import Status
from shiptrack.sampled import ControllerStatus, Measurement, SampledController
from shiptrack.sensors import SensorSuite
from shiptrack.vessel import Vessel

__all__ = ["LoopOptions", "SampledResult", "simulate_sampled", "SAMPLED_COLUMNS"]

Array = NDArray[np.float64]

#: Output columns and units of :meth:`SampledResult.columns`.
SAMPLED_COLUMNS: dict[str, str] = {
    "t": "s",
    "x": "m", "y": "m", "psi": "rad",
    "u": "m/s", "v": "m/s", "r": "rad/s",
    "x_d": "m", "y_d": "m", "psi_d": "rad",
    "e_x": "m", "e_y": "m", "e_psi": "rad",
    "x_meas": "m", "y_meas": "m", "psi_meas": "rad", "r_meas": "rad/s",
    "x_used": "m", "y_used": "m", "psi_used": "rad",
    "theta_x": "rad", "theta_y": "rad", "theta_psi": "rad",
    "tau_cmd_u": "N", "tau_cmd_v": "N", "tau_cmd_r": "N m",
    "tau_u": "N", "tau_v": "N", "tau_r": "N m",
    "tau_env_u": "N", "tau_env_v": "N", "tau_env_r": "N m",
    "current_x": "m/s", "current_y": "m/s",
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
        Commanded force and the force the actuators apply just after the tick
        (N, N, N m): ``clip(command)`` without lag or rate limit.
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
        ``period``, ``k2``, ``gain_form``, ``dropout_policy``.
    wall_time : float
        Seconds spent.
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

    #: Column units, as :data:`SAMPLED_COLUMNS`.
    units = SAMPLED_COLUMNS

    @property
    def success(self) -> bool:
        """True when the run reached ``t_final``."""
        return self.status is Status.OK

    @property
    def tau(self) -> Array:
        """The force the actuators apply at each tick (N, N, N m): ``tau_applied``."""
        return self.tau_applied

    def plot(self, kind: str = "errors"):
        """Plot the run: ``"errors"``, ``"track"`` or ``"controls"`` (commanded and applied)."""
        from shiptrack import plotting

        return plotting.plot(self, kind)

    def rms_error(self, t_from: float = 0.0) -> Array:
        """RMS of the true tracking error over ticks with ``t >= t_from`` (m, m, rad)."""
        m = self.t >= t_from
        return np.sqrt(np.mean(self.e[m] ** 2, axis=0)) if m.any() else np.full(3, np.nan)

    def columns(self) -> dict[str, Array]:
        """All signals as named 1-D arrays, keyed as in :data:`SAMPLED_COLUMNS`."""
        cols: dict[str, Array] = {"t": self.t}
        blocks = {
            ("x", "y", "psi"): self.eta, ("u", "v", "r"): self.nu,
            ("x_d", "y_d", "psi_d"): self.eta_d, ("e_x", "e_y", "e_psi"): self.e,
            ("x_meas", "y_meas"): self.position_measured,
            ("x_used", "y_used", "psi_used"): self.eta_used,
            ("theta_x", "theta_y", "theta_psi"): self.theta,
            ("tau_cmd_u", "tau_cmd_v", "tau_cmd_r"): self.tau_command,
            ("tau_u", "tau_v", "tau_r"): self.tau_applied,
            ("tau_env_u", "tau_env_v", "tau_env_r"): self.tau_env,
            ("current_x", "current_y"): self.current,
        }
        for names, block in blocks.items():
            for j, name in enumerate(names):
                cols[name] = block[:, j]
        cols["psi_meas"] = self.heading_measured
        cols["r_meas"] = self.yaw_rate_measured
        return {name: cols[name] for name in SAMPLED_COLUMNS}

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame``; units in ``df.attrs["units"]``."""
        import pandas as pd

        df = pd.DataFrame(self.columns())
        df.attrs.update(units=dict(SAMPLED_COLUMNS), status=self.status.value,
                        message=self.message)
        return df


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


def simulate_sampled(
    controller: SampledController,
    plant: Plant | Vessel,
    eta0: ArrayLike,
    nu0: ArrayLike,
    *,
    sensors: SensorSuite | None = None,
    actuators: Actuators | None = None,
    environment: Environment | None = None,
    options: LoopOptions | None = None,
) -> SampledResult:
    """Simulate the sampled-data output-feedback loop.

    Parameters
    ----------
    controller : SampledController
        The discrete controller (nominal model, gain, period, reference).
    plant : Plant or Vessel
        The true ship (a ``Vessel`` means no model error).
    eta0, nu0 : array_like (3,)
        Initial pose (m, m, rad) and body velocity (m/s, m/s, rad/s).
    sensors : SensorSuite, optional
        ``None``: ideal GNSS and compass at the controller rate.
    actuators : Actuators, optional
        ``None``: the command is applied exactly.
    environment : Environment, optional
        ``None``: calm water.
    options : LoopOptions, optional

    Returns
    -------
    SampledResult
    """
    start = time.perf_counter()
    opts = options or LoopOptions()
    plant = plant if isinstance(plant, Plant) else Plant.from_vessel(plant)
    sensors = sensors or SensorSuite()
    env = (environment or Environment()).realise(opts.t_final)
    h = controller.period
    n_ticks = math.floor(opts.t_final / h * (1 + 1e-12)) + 1
    reals = {
        name: (None if getattr(sensors, name) is None
               else getattr(sensors, name).realise(opts.t_final))
        for name in ("gnss", "compass", "gyro")
    }
    last = {"gnss": -1, "compass": -1, "gyro": -1}
    max_latency = max([getattr(sensors, n).latency + 2.0 / getattr(sensors, n).rate
                       for n in ("gnss", "compass", "gyro") if getattr(sensors, n) is not None]
                      + [0.0])

    y = np.concatenate((np.asarray(eta0, dtype=float), np.asarray(nu0, dtype=float)))
    if y.shape != (6,) or not np.all(np.isfinite(y)):
        raise ValueError("eta0 and nu0 must be 3 finite numbers each")
    history = _History(y.copy())
    cstate = controller.initial_state()
    applied = np.zeros(3) if actuators is None else actuators.initial_state()

    rec = {name: [] for name in ("t", "eta", "nu", "eta_d", "e", "pos", "hdg", "gyro",
                                 "used", "theta", "cmd", "applied", "env", "cur", "sat")}
    time_sat, time_rate = np.zeros(3), np.zeros(3)
    nfev = 0
    status, message = Status.OK, "reached t_final"

    def rhs_factory(t_seg0: float, seg, held: Array):
        def rhs(t: float, s: Array) -> Array:
            eta, nu = s[:3], s[3:]
            tau = seg(t - t_seg0) if seg is not None else held
            tau_total = tau + env.force(t, eta, nu)
            nu_dot = plant.acceleration(nu, tau_total, env.current_velocity(t), eta[2])
            return np.concatenate((rotation(eta[2]) @ nu, nu_dot))
        return rhs

    def speed_event(t: float, s: Array) -> float:
        return opts.speed_bound - math.hypot(s[3], s[4])

    speed_event.terminal = True  # type: ignore[attr-defined]

    for n in range(n_ticks):
        t = n * h
        meas, last = _read_sensors(sensors, reals, last, t, history, y)
        command, cstate = controller.step(cstate, meas, t)
        eta_d = controller.reference.evaluate(t)[0]
        rec["t"].append(t)
        rec["eta"].append(y[:3].copy())
        rec["nu"].append(y[3:].copy())
        rec["eta_d"].append(eta_d)
        rec["e"].append(law.tracking_error(y[:3], eta_d))
        rec["pos"].append(np.full(2, np.nan) if meas.position is None else meas.position)
        rec["hdg"].append(np.nan if meas.heading is None else meas.heading)
        rec["gyro"].append(np.nan if meas.yaw_rate is None else meas.yaw_rate)
        rec["used"].append(np.array(cstate.eta))
        rec["theta"].append(np.array(cstate.theta))
        rec["cmd"].append(command)
        seg = None if actuators is None else actuators.segment(applied, command, h)
        rec["applied"].append(command.copy() if seg is None else seg(0.0))
        rec["env"].append(env.force(t, y[:3], y[3:]))
        rec["cur"].append(env.current_velocity(t))
        sat = (np.zeros(3, bool) if actuators is None else np.abs(command) > actuators.limit)
        rec["sat"].append(sat)

        if cstate.status is ControllerStatus.FILTER_SINGULAR:
            status = Status.FILTER_SINGULAR
            message = (f"filter singularity at t = {t:.6g} s: |Atan f| reached pi/2 - "
                       f"{controller.singular_margin:g} (singular_policy='stop')")
            break
        if cstate.status is ControllerStatus.NON_FINITE:
            status = Status.DIVERGED
            message = f"controller produced a non-finite value at t = {t:.6g} s"
            break
        if n == n_ticks - 1:
            break

        t1 = (n + 1) * h
        if seg is None:
            cuts = np.zeros(0)
        else:
            cuts = seg.kinks + t
            time_sat += h * seg.saturated
            time_rate += seg.rate_limited_time
        inside = (env.breakpoints > t) & (env.breakpoints < t1)
        cuts = np.concatenate((cuts, env.breakpoints[inside]))
        edges = np.concatenate(([t], np.unique(cuts), [t1]))
        rhs = rhs_factory(t, seg, command)
        failed = None
        too_fast = False
        for a, b in zip(edges[:-1], edges[1:]):
            if b - a <= 1e-14:
                continue
            try:
                with np.errstate(all="ignore"):
                    sol = solve_ivp(rhs, (a, b), y, method=opts.method, rtol=opts.rtol,
                                    atol=opts.atol, dense_output=True, events=speed_event)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
                failed = f"solver raised {exc!r} on [{a:.6g}, {b:.6g}] s"
                break
            nfev += sol.nfev
            if sol.status == 1:
                y = sol.y[:, -1]
                too_fast = True
                break
            if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
                failed = f"solver failed on [{a:.6g}, {b:.6g}] s: {sol.message}"
                break
            history.add(a, b, sol.sol)
            y = sol.y[:, -1]
        if failed:
            status, message = Status.SOLVER_FAILED, failed
            break
        if too_fast:
            status = Status.DIVERGED
            message = (f"diverged in t = [{t:.6g}, {t1:.6g}] s: speed exceeded "
                       f"{opts.speed_bound:g} m/s")
            break
        history.prune(t1 - max_latency - h)
        if actuators is not None:
            applied = seg.end
        err = np.abs(y[:2] - controller.reference.evaluate(t1)[0][:2])
        if np.max(err) > opts.divergence_bound:
            status = Status.DIVERGED
            message = (f"diverged at t = {t1:.6g} s: position error exceeded "
                       f"{opts.divergence_bound:g} m")
            break

    stats = dict(
        n_ticks=len(rec["t"]), n_clipped=cstate.n_clipped,
        n_position_missing=cstate.n_position_missing,
        n_heading_missing=cstate.n_heading_missing,
        time_saturated=time_sat, time_rate_limited=time_rate, nfev=nfev, period=h,
        k2=controller.k2, gain_form=controller.gain_form,
        dropout_policy=controller.dropout_policy, singular_policy=controller.singular_policy,
        plant=plant.name, nominal=controller.controller.vessel.name,
    )
    arr = {k: np.array(v) for k, v in rec.items()}
    return SampledResult(
        t=arr["t"], eta=arr["eta"], nu=arr["nu"], eta_d=arr["eta_d"], e=arr["e"],
        position_measured=arr["pos"], heading_measured=arr["hdg"],
        yaw_rate_measured=arr["gyro"], eta_used=arr["used"], theta=arr["theta"],
        tau_command=arr["cmd"], tau_applied=arr["applied"], tau_env=arr["env"],
        current=arr["cur"], saturated=arr["sat"], status=status, message=message,
        stats=stats, wall_time=time.perf_counter() - start,
    )
