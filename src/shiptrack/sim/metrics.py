"""The metric registry: every figure of merit a run is scored by, with its unit.

One table (:data:`METRICS`) names each metric, its SI unit and its definition;
:func:`evaluate` computes them for a result of either loop.  ``summary.json``,
``shiptrack compare`` and sweeps read the same table, so a metric means the same
thing everywhere.  Per-axis metrics are named ``<name>_<axis>_<unit>`` (e.g.
``iae_x_m_s``, ``rms_e_psi_rad``), so a column says its unit.

Integrals are taken with the trapezoidal rule over the result's samples (the
output grid of the continuous loop, the controller ticks of the sampled loop).
"Error" is the true tracking error ``e = eta - eta_d`` with ``e_psi`` wrapped
to ``[-pi, pi)``; "force" is the force the thrusters apply (``result.tau``);
"command" is the commanded force (``tau_command`` in the sampled loop, equal to
``tau`` in the continuous loop, which has no thrusters).

Windows.  Each metric says which samples it reads (:attr:`Metric.window`):
``"late"``, the samples at ``t >= report.transient`` (the RMS errors, the
``*_late`` force metrics, the velocity-estimate error), or ``"run"``, every
sample (the integrals, the settling time, the whole-run peak and RMS force).
The ``*_late`` force metrics exist so that a force can be read over the same
window as the RMS error it buys (``shiptrack compare``); the whole-run ones stay
because ``docs/design.md``'s budget is on the whole-run peak.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Metric", "METRICS", "evaluate", "names", "unit_of", "settling_time",
           "report_settings", "window_of", "WINDOWS", "AXES"]

Array = NDArray[np.float64]

#: The three axes of error metrics (m, m, rad) and of force metrics (N, N, N m).
AXES = ("x", "y", "psi")
_FORCE_AXES = ("u", "v", "r")
_ERR_UNIT = ("m", "m", "rad")
_FORCE_UNIT = ("N", "N", "N m")
#: What each window of :attr:`Metric.window` covers, in words.
WINDOWS = {"late": "t >= report.transient", "run": "the whole run"}


@dataclass(frozen=True)
class Metric:
    """One figure of merit.

    Attributes
    ----------
    name : str
        Base name (``"iae"``).
    units : tuple of str
        Unit per axis (``("m s", "m s", "rad s")``), as written in the column
        names (spaces as ``_``, ``/`` as ``_per_``).
    definition : str
        What it is, in words and symbols.
    compute : callable
        ``compute(ctx) -> ndarray (3,)`` (see :class:`_Context`); NaN where it
        is undefined for a run.
    axes : tuple of str
        The axis names of its columns.
    window : str
        The samples it reads: ``"late"`` (``t >= report.transient``) or
        ``"run"`` (every sample); :data:`WINDOWS`.
    """

    name: str
    units: tuple[str, ...]
    definition: str
    compute: Callable[[Any], Array]
    axes: tuple[str, ...] = AXES
    window: str = "run"

    def __post_init__(self) -> None:
        if self.window not in WINDOWS:
            raise ValueError(f"Metric {self.name!r}: window must be one of "
                             f"{', '.join(WINDOWS)}, got {self.window!r}")

    def columns(self) -> list[str]:
        """Column names, one per axis: ``<name>_<axis>_<unit>``."""
        return [f"{self.name}_{a}_{u.replace(' ', '_').replace('/', '_per_')}"
                for a, u in zip(self.axes, self.units, strict=True)]


@dataclass(frozen=True)
class _Context:
    """What the metrics read from a result (computed once per run)."""

    t: Array
    e: Array
    tau: Array
    command: Array
    late: NDArray[np.bool_]
    bands: tuple[float, float, float]
    time_saturated: Array
    nu: Array
    nu_hat: Array | None
    #: With a thruster layout: demand minus allocated and minus delivered force (n, 3),
    #: energy and time at the thrust limit per thruster (J, s); None without one.
    alloc_error: Array | None = None
    delivery_error: Array | None = None
    energy: Array | None = None
    time_at_limit: Array | None = None
    #: The mission figures of :func:`shiptrack.world.mission.mission_metrics` (NaN
    #: without a mission).
    mission: dict[str, float] | None = None


def _of_layout(value: Array | None, fn: Callable[[Array], Array], size: int = 3) -> Array:
    return np.full(size, np.nan) if value is None else np.asarray(fn(value), dtype=float)


def _trapz(y: Array, t: Array) -> Array:
    if t.size < 2:
        return np.zeros(y.shape[1:])
    return np.trapezoid(y, t, axis=0)


def _rms(y: Array, mask: NDArray[np.bool_]) -> Array:
    return np.sqrt(np.mean(y[mask] ** 2, axis=0)) if mask.any() else np.full(3, np.nan)


def settling_time(t: Array, error: Array, band: float) -> float | None:
    """First time after which ``|error| <= band`` for the rest of the samples.

    Returns ``None`` when the last sample is outside the band (never settled).
    """
    outside = np.flatnonzero(np.abs(error) > band)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == t.size - 1:
        return None
    return float(t[outside[-1] + 1])


def _settling(t: Array, e: Array, bands: tuple[float, float, float]) -> Array:
    times = (settling_time(t, e[:, j], bands[j]) for j in range(3))
    return np.array([np.nan if s is None else s for s in times])


def _peak(y: Array, mask: NDArray[np.bool_]) -> Array:
    return np.max(np.abs(y[mask]), axis=0) if mask.any() else np.full(3, np.nan)


def _total_variation(x: Array) -> Array:
    return np.sum(np.abs(np.diff(x, axis=0)), axis=0) if len(x) > 1 else np.zeros(3)


def _mission(c: _Context, *names: str) -> Array:
    return np.array([np.nan if c.mission is None else c.mission[n] for n in names])


def _velocity_error(c: _Context) -> Array:
    if c.nu_hat is None:
        return np.full(3, np.nan)
    return _rms(c.nu_hat - c.nu, c.late & np.all(np.isfinite(c.nu_hat), axis=1))


#: Every metric, in the order of the columns.
METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("iae", ("m s", "m s", "rad s"), "integral of |e| over the run",
           lambda c: _trapz(np.abs(c.e), c.t)),
    Metric("ise", ("m2 s", "m2 s", "rad2 s"), "integral of e^2 over the run",
           lambda c: _trapz(c.e**2, c.t)),
    Metric("itae", ("m s2", "m s2", "rad s2"), "integral of t |e| over the run",
           lambda c: _trapz(c.t[:, None] * np.abs(c.e), c.t)),
    Metric("rms_e", _ERR_UNIT, "RMS of e over the samples at t >= report.transient",
           lambda c: _rms(c.e, c.late), window="late"),
    Metric("settling_time", ("s", "s", "s"),
           "first time after which |e| stays within the band (report.settle_position, "
           "report.settle_heading); NaN if the last sample is outside",
           lambda c: _settling(c.t, c.e, c.bands)),
    Metric("peak_tau", _FORCE_UNIT, "largest |force| applied by the thrusters over the whole run",
           lambda c: np.max(np.abs(c.tau), axis=0), _FORCE_AXES),
    Metric("rms_tau", _FORCE_UNIT, "RMS of the applied force over the run",
           lambda c: np.sqrt(np.mean(c.tau**2, axis=0)), _FORCE_AXES),
    Metric("energy_tau", ("N2 s", "N2 s", "N2 m2 s"),
           "control energy: integral of the applied force squared",
           lambda c: _trapz(c.tau**2, c.t), _FORCE_AXES),
    Metric("tv_command", _FORCE_UNIT,
           "total variation of the command over the whole run, sum of "
           "|tau_cmd[k+1] - tau_cmd[k]| (thruster wear)",
           lambda c: _total_variation(c.command), _FORCE_AXES),
    Metric("peak_tau_late", _FORCE_UNIT,
           "largest |force| applied by the thrusters at t >= report.transient",
           lambda c: _peak(c.tau, c.late), _FORCE_AXES, "late"),
    Metric("rms_tau_late", _FORCE_UNIT,
           "RMS of the applied force over the samples at t >= report.transient",
           lambda c: _rms(c.tau, c.late), _FORCE_AXES, "late"),
    Metric("tv_command_late", _FORCE_UNIT,
           "total variation of the command over the samples at t >= report.transient",
           lambda c: _total_variation(c.command[c.late]) if c.late.any() else np.full(3, np.nan),
           _FORCE_AXES, "late"),
    Metric("time_saturated", ("s", "s", "s"),
           "time the command exceeded the thruster limit (0 without thrusters)",
           lambda c: c.time_saturated, _FORCE_AXES),
    Metric("rms_nu_error", ("m/s", "m/s", "rad/s"),
           "RMS of the observer's velocity estimate minus the true nu at "
           "t >= report.transient (NaN without an observer)",
           _velocity_error, _FORCE_AXES, "late"),
    Metric("rms_alloc_error", _FORCE_UNIT,
           "RMS over the run of the allocation error, demanded minus allocated force "
           "tau_cmd - B(alpha_c) f_c (NaN without a thruster layout)",
           lambda c: _of_layout(c.alloc_error, lambda e: np.sqrt(np.mean(e**2, axis=0))),
           _FORCE_AXES),
    Metric("rms_delivery_error", _FORCE_UNIT,
           "RMS over the run of the demanded minus the delivered force, tau_cmd - tau "
           "(thruster dynamics included; NaN without a thruster layout)",
           lambda c: _of_layout(c.delivery_error, lambda e: np.sqrt(np.mean(e**2, axis=0))),
           _FORCE_AXES),
    Metric("energy", ("J",), "energy the thrusters' shafts drew over the run, the integral "
           "of 2 pi K_Q |n|^3 summed over thrusters (NaN without a thruster layout)",
           lambda c: _of_layout(c.energy, lambda e: [np.sum(e)], 1), ("total",)),
    Metric("time_at_limit", ("s",), "longest time any one thruster's commanded thrust sat "
           "at its limit (per thruster: stats time_at_limit; NaN without a thruster layout)",
           lambda c: _of_layout(c.time_at_limit, lambda e: [np.max(e)], 1), ("max",)),
    Metric("cross_track", ("m", "m"), "RMS and largest |cross-track error| from a path "
           "mission's path (the signed distance to its nearest point) over the samples at "
           "report.transient <= t <= the mission's duration (NaN without a path mission)",
           lambda c: _mission(c, "cross_track_rms", "cross_track_max"), ("rms", "max"),
           window="late"),
    Metric("along_track", ("m",), "RMS of the along-track error s* - s_d (the arc length of "
           "the nearest path point minus the reference's) over the same samples (NaN without "
           "a path mission)", lambda c: _mission(c, "along_track_rms"), ("rms",),
           window="late"),
    Metric("time_to_complete", ("s",), "first time after which the ship stays within "
           "mission.arrival_radius and mission.arrival_heading of the last waypoint (NaN: "
           "never, or no mission)", lambda c: _mission(c, "time_to_complete"), ("mission",)),
    Metric("corner_error", ("m", "rad"), "largest pose error from a set-point at the end of "
           "its hold, over the set-points (NaN without a set-point mission, or a run that "
           "ends before the last hold does)",
           lambda c: _mission(c, "corner_position_max", "corner_heading_max"),
           ("position", "heading")),
)}


def names() -> list[str]:
    """Every metric column name, in order."""
    return [col for m in METRICS.values() for col in m.columns()]


def display_name(column: str) -> str:
    """A metric column as the reports print it: ``<metric>_<axis>``, the unit apart.

    ``rms_tau_late_r_N_m`` is shown ``rms_tau_late_r`` beside a unit column "N m"
    (an underscore is no way to write a unit); the column names themselves keep
    the unit, since stored sweeps and CSV files use them.
    """
    for m in METRICS.values():
        for axis, col in zip(m.axes, m.columns(), strict=True):
            if col == column:
                return f"{m.name}_{axis}"
    raise KeyError(f"{column!r} is not a metric column; valid: {', '.join(names())}")


def column_of(text: str) -> str:
    """The metric column a report names: a column itself, or its :func:`display_name`."""
    for m in METRICS.values():
        for axis, col in zip(m.axes, m.columns(), strict=True):
            if text in (col, f"{m.name}_{axis}"):
                return col
    raise KeyError(f"{text!r} is not a metric column or its display name; valid: "
                   f"{', '.join(names())}")


def unit_of(column: str) -> str:
    """The unit of a metric column (``"m s"`` for ``iae_x_m_s``)."""
    for m in METRICS.values():
        for col, unit in zip(m.columns(), m.units, strict=True):
            if col == column:
                return unit
    raise KeyError(f"{column!r} is not a metric column; valid: {', '.join(names())}")


def window_of(column: str) -> str:
    """The window of a metric column: ``"late"`` or ``"run"`` (:attr:`Metric.window`)."""
    for m in METRICS.values():
        if column in m.columns():
            return m.window
    raise KeyError(f"{column!r} is not a metric column; valid: {', '.join(names())}")


def report_settings(result: Any) -> tuple[tuple[float, float, float], float]:
    """The settling bands (m, m, rad) and the transient (s) a run is scored with.

    Its scenario's ``report`` table, else 0.05 m, 0.05 m, 0.01 rad and 0 s.
    """
    rep = getattr(getattr(result, "scenario", None), "report", None)
    if rep is None:
        return (0.05, 0.05, 0.01), 0.0
    return (rep.settle_position, rep.settle_position, rep.settle_heading), rep.transient


def _context(result: Any) -> _Context:
    bands, transient = report_settings(result)
    t = np.asarray(result.t, dtype=float)
    command = np.asarray(getattr(result, "tau_command", result.tau), dtype=float)
    tsat = np.asarray(result.stats.get("time_saturated", np.zeros(3)), dtype=float)
    signals = getattr(result, "signals", {}) or {}
    nu_hat = signals.get("estimate.nu")
    thr = getattr(result, "thrusters", None) or {}
    layout: dict[str, Any] = {}
    if thr:
        layout = dict(alloc_error=command - thr["tau_allocated"],
                      delivery_error=command - np.asarray(result.tau, dtype=float),
                      energy=np.asarray(result.stats["energy"], dtype=float),
                      time_at_limit=np.asarray(result.stats["time_at_limit"], dtype=float))
    mission = None
    scenario = getattr(result, "scenario", None)
    plan = getattr(getattr(scenario, "reference", None), "mission", None)
    if plan is not None:
        from shiptrack.world.mission import mission_metrics

        cfg = getattr(scenario, "config", {}) or {}
        mission = mission_metrics(scenario.reference, t, np.asarray(result.eta, dtype=float),
                                  transient, float(cfg.get("mission.arrival_radius", 1.0)),
                                  float(cfg.get("mission.arrival_heading", 0.0349066)))
    return _Context(
        mission=mission,
        t=t, e=np.asarray(result.e, dtype=float), tau=np.asarray(result.tau, dtype=float),
        command=command, late=t >= transient, bands=bands, time_saturated=tsat,
        nu=np.asarray(result.nu, dtype=float),
        nu_hat=None if nu_hat is None else np.asarray(nu_hat, dtype=float), **layout,
    )


def evaluate(result: Any, which: list[str] | None = None) -> dict[str, float | None]:
    """Metric columns of one run: ``{column: value}`` (None where undefined).

    Parameters
    ----------
    result : SimulationResult or SampledResult
    which : list of str, optional
        Base names from :data:`METRICS` (default: all).
    """
    unknown = [w for w in (which or []) if w not in METRICS]
    if unknown:
        raise ValueError(f"unknown metric(s) {unknown}; valid: {', '.join(METRICS)}")
    ctx = _context(result)
    out: dict[str, float | None] = {}
    with np.errstate(all="ignore"):
        for name in which or list(METRICS):
            metric = METRICS[name]
            values = np.asarray(metric.compute(ctx), dtype=float).reshape(-1)
            for col, v in zip(metric.columns(), values, strict=True):
                out[col] = float(v) if math.isfinite(v) else None
    return out
