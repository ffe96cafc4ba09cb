"""Replaying a recorded log (ROS 2 bag, MCAP, NMEA 0183) through an observer, offline.

A log gives time-stamped measurements in shiptrack's frame (a
:class:`MeasurementLog`: GNSS ``[x, y]`` north-east in m, compass heading in rad,
gyro yaw rate in rad/s, and, from a bag, the controller's commanded force).
:func:`replay` feeds them through the readable observer blocks of
:mod:`shiptrack.control.observers` exactly as the sampled loop does
(:func:`shiptrack.sim.sampled_loop.simulate_sampled`): at each tick ``t_k`` the
newest measurement of each channel that arrived since the previous tick
(``None`` when none did), and the force the controller expects over the period
that just ended (its command through its own actuator model, averaged over the
tick; the command itself without a model).  :func:`write_replay` writes the
estimates like a run: ``timeseries.csv``, ``timeseries.nc`` (units, long names)
and ``summary.json`` last, each atomically.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.atomic import atomic_write
from shiptrack.blocks import Measurement
from shiptrack.io.schema import ScenarioError
from shiptrack.sim.signals import SIGNALS, Signal

__all__ = ["MeasurementLog", "ReplayResult", "REPLAY_SIGNALS", "MODEL_FREE", "replay",
           "write_replay", "replay_observer"]

#: Observers that use no commanded force (the dirty-derivative observer).
MODEL_FREE = frozenset({"high-gain"})

#: A measurement arriving within this fraction of a period after a tick counts at that
#: tick (stamps rounded to ns in a bag, to ms in an NMEA TAG block).
TICK_SLACK = 1e-3

_S = frozenset({"replay"})
#: The columns of a replay, SI units and radians.
REPLAY_SIGNALS: dict[str, Signal] = {
    "t": SIGNALS["t"],
    "x_meas": Signal("m", "GNSS north position received at the tick; NaN: none", _S),
    "y_meas": Signal("m", "GNSS east position received at the tick; NaN: none", _S),
    "psi_meas": Signal("rad", "compass heading received at the tick; NaN: none", _S),
    "r_meas": Signal("rad/s", "gyro yaw rate received at the tick; NaN: none", _S),
    "tau_obs_u": Signal("N", "force fed to the observer over the period that just ended, "
                        "surge (the command through the controller's actuator model)", _S),
    "tau_obs_v": Signal("N", "force fed to the observer, sway", _S),
    "tau_obs_r": Signal("N m", "moment fed to the observer, yaw", _S),
    "x_hat": Signal("m", "estimated pose, north x (earth frame, NED)", _S),
    "y_hat": Signal("m", "estimated pose, east y", _S),
    "psi_hat": Signal("rad", "estimated heading psi (continuous, not wrapped)", _S),
    "u_hat": Signal("m/s", "estimated body velocity, surge", _S),
    "v_hat": Signal("m/s", "estimated body velocity, sway (starboard)", _S),
    "r_hat": Signal("rad/s", "estimated yaw rate (clockwise seen from above)", _S),
}


@dataclass(frozen=True)
class MeasurementLog:
    """Time-stamped measurements in shiptrack's frame (NED, body x forward, y starboard).

    Attributes
    ----------
    source : str
        The file it came from.
    gnss_t, heading_t, yaw_rate_t, command_t : ndarray
        Stamps, s from the log's start (``start_time_ns``).
    gnss : ndarray (n, 2)
        ``[x, y]`` north, east, m (from latitude and longitude about ``origin``).
    heading : ndarray (n,)
        Compass heading, rad, clockwise from north.
    yaw_rate : ndarray (n,)
        Gyro yaw rate, rad/s, clockwise.
    command : ndarray (n, 3) or None
        The commanded force ``[tau_u, tau_v, tau_r]`` (N, N, N m), one per controller
        tick; None for a log without it (NMEA, a bag without the topic).
    command_topic : str
        Where the commands are (or would be) in the log, for messages.
    scenario : dict or None
        The recorded scenario's resolved keys.
    origin : (float, float)
        Latitude and longitude of the local frame's origin, degrees.
    start_time_ns : int
        The absolute time of ``t = 0``, ns since the UNIX epoch.
    counts : dict
        What was read and what was skipped, by kind.
    """

    source: str
    gnss_t: np.ndarray
    gnss: np.ndarray
    heading_t: np.ndarray
    heading: np.ndarray
    yaw_rate_t: np.ndarray
    yaw_rate: np.ndarray
    command_t: np.ndarray | None = None
    command: np.ndarray | None = None
    command_topic: str = ""
    scenario: dict[str, Any] | None = None
    origin: tuple[float, float] = (0.0, 0.0)
    start_time_ns: int = 0
    counts: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class ReplayResult:
    """The observer's estimates at each tick, with what it was fed."""

    columns: dict[str, np.ndarray]
    summary: dict[str, Any]


def replay_observer(log: MeasurementLog, observer_type: str, *,
                    scenario: str | None = None, overrides: list[str] | None = None):
    """``(observer, actuator_model, scenario keys)`` for a replay.

    The scenario is ``scenario`` (a built-in name or a TOML file) when given, else the
    one the log records; ``overrides`` (``KEY=VALUE``) and ``observer.type =
    observer_type`` are applied on top, so the gains are the scenario's
    (``observer.bandwidth``, ``observer.k2``, ...) or those given.  The atan law
    takes no observer, so a scenario with it is rebuilt with ``controller.type =
    "pd"`` for the observer only (its actuator model is the same ``actuators.*``).

    Raises
    ------
    ScenarioError
        ``--scenario`` when there is neither, or any bad key.
    """
    from shiptrack.io.run_folder import scenario_keys
    from shiptrack.io.scenario import load_scenario, parse_override, scenario_from_dict

    extra = dict(parse_override(o) for o in (overrides or []))
    if scenario is not None:
        config = dict(load_scenario(scenario, {}).config)
    elif log.scenario is not None:
        config = dict(log.scenario)
    else:
        raise ScenarioError("--scenario", f"{log.source} records no scenario; give the one "
                            "that sets the vessel and the observer's gains (a built-in name "
                            "or a .toml file)")
    flat = scenario_keys(config)
    if config.get("observer.type") != observer_type:
        # the recorded observer's resolved gains belong to its type: another type gets
        # its own from its bandwidth rule (or from --set)
        for key in ("observer.bandwidth", "observer.k2", "observer.k3", "observer.k4",
                    "observer.wave_filter"):
            flat.pop(key, None)
    flat.update(extra)
    flat["observer.type"] = observer_type
    flat["simulation.loop"] = "sampled"
    if flat.get("controller.type", "atan") == "atan":  # output feedback takes no observer
        flat["controller.type"] = "pd"
    sc = scenario_from_dict(flat)
    if sc.sampled is None or sc.sampled.observer is None:
        raise ScenarioError("--observer", f"{observer_type!r} builds no observer here")
    model = getattr(sc.sampled.controller, "actuator_model", None)
    return sc.sampled.observer, model, flat


def _newest(times: np.ndarray, lo: float, hi: float) -> int | None:
    """Index of the last stamp in ``(lo, hi]``, or None."""
    j = int(np.searchsorted(times, hi, side="right")) - 1
    return j if j >= 0 and times[j] > lo else None


def replay(log: MeasurementLog, observer, *, actuator_model=None, zero_force: bool = False,
           observer_type: str = "", source_keys: dict[str, Any] | None = None) -> ReplayResult:
    """Feed ``log`` through ``observer`` (a :class:`shiptrack.blocks.Observer`).

    Ticks are the stamps of the commands (one per controller tick) when the log
    has them, else a grid of ``observer.period`` from the first measurement.  At
    tick ``t_k`` each channel gives its newest sample stamped in
    ``(t_k-1 + slack, t_k + slack]`` (slack :data:`TICK_SLACK` of a period);
    older ones in the same interval are counted as superseded.  The force fed at
    ``t_k`` is that of the sampled loop (module docstring); with ``zero_force``
    and no commands, zero.

    Raises
    ------
    ScenarioError
        A model-based observer and a log without commanded forces (naming the
        topic), unless ``zero_force``; a log with no measurement at all.
    """
    name = observer_type or type(observer).__name__
    if log.command is None and not zero_force and observer_type not in MODEL_FREE:
        raise ScenarioError(log.source, f"has no commanded forces ({log.command_topic}), which "
                            f"the {name} observer needs; replay with --observer high-gain, or "
                            "pass --zero-force to feed it zero force (a model error)")
    if len(log.gnss_t) + len(log.heading_t) == 0:
        raise ScenarioError(log.source, "holds no GNSS position and no heading to replay")
    h = float(observer.period)
    slack = TICK_SLACK * h
    if log.command is not None and len(log.command_t):
        ticks = np.asarray(log.command_t, dtype=float)
    else:
        first = min(float(a[0]) for a in (log.gnss_t, log.heading_t) if len(a))
        last = max(float(a[-1]) for a in (log.gnss_t, log.heading_t, log.yaw_rate_t) if len(a))
        ticks = first + h * np.arange(math.floor((last - first) / h + TICK_SLACK) + 1)
    n = len(ticks)
    cols = {k: np.full(n, np.nan) for k in REPLAY_SIGNALS}
    cols["t"] = ticks.copy()
    state = observer.initial_state()
    force = np.zeros(3)
    expected = None if actuator_model is None else actuator_model.initial_state()
    used = {"gnss": 0, "heading": 0, "yaw_rate": 0}
    channels = []
    for key, times, values in (("gnss", log.gnss_t, log.gnss),
                               ("heading", log.heading_t, log.heading),
                               ("yaw_rate", log.yaw_rate_t, log.yaw_rate)):
        order = np.argsort(np.asarray(times, dtype=float), kind="stable")
        channels.append((key, np.asarray(times, dtype=float)[order], np.asarray(values)[order]))
    prev = -math.inf
    for k, t in enumerate(ticks):
        got: dict[str, Any] = {}
        for key, times, values in channels:
            j = _newest(times, prev + slack, t + slack)
            if j is not None:
                got[key] = values[j]
                used[key] += 1
        prev = t
        meas = Measurement(position=None if "gnss" not in got else np.array(got["gnss"], float),
                           heading=None if "heading" not in got else float(got["heading"]),
                           yaw_rate=None if "yaw_rate" not in got else float(got["yaw_rate"]))
        estimate, state = observer.update(state, meas, force, float(t))
        cols["x_meas"][k], cols["y_meas"][k] = got.get("gnss", (np.nan, np.nan))
        cols["psi_meas"][k] = got.get("heading", np.nan)
        cols["r_meas"][k] = got.get("yaw_rate", np.nan)
        cols["tau_obs_u"][k], cols["tau_obs_v"][k], cols["tau_obs_r"][k] = force
        eta, nu = np.asarray(estimate.eta, float), np.asarray(estimate.nu, float)
        for j, a in enumerate(("x", "y", "psi")):
            cols[f"{a}_hat"][k] = eta[j]
        for j, a in enumerate(("u", "v", "r")):
            cols[f"{a}_hat"][k] = nu[j]
        if log.command is not None:
            command = np.asarray(log.command[k], dtype=float)
            if actuator_model is not None:
                seg = actuator_model.segment(expected, command, h)
                force, expected = np.asarray(seg.mean, float), seg.end
            else:
                force = command
    if len(log.yaw_rate_t) == 0:
        del cols["r_meas"]
    totals = {"gnss": len(log.gnss_t), "heading": len(log.heading_t),
              "yaw_rate": len(log.yaw_rate_t)}
    summary = {
        "source": log.source, "observer": observer_type or type(observer).__name__,
        "observer_parameters": _describe(observer), "ticks": n, "period_s": h,
        "t_start_s": float(ticks[0]) if n else math.nan,
        "t_end_s": float(ticks[-1]) if n else math.nan,
        "start_time_ns": int(log.start_time_ns), "origin_deg": list(log.origin),
        "force": ("commanded, through the controller's actuator model" if
                  log.command is not None and actuator_model is not None else
                  "commanded" if log.command is not None else "zero (--zero-force)"),
        "measurements_used": used,
        "measurements_superseded": {k: totals[k] - used[k] for k in used},
        "log_counts": dict(log.counts),
        "units": {k: REPLAY_SIGNALS[k].units for k in cols},
        "scenario_keys": source_keys or {},
    }
    return ReplayResult(columns=cols, summary=summary)


def _describe(block) -> dict[str, Any]:
    describe = getattr(block, "describe", None)
    try:
        return json.loads(json.dumps(describe() if callable(describe) else {}, default=str))
    except (TypeError, ValueError):
        return {}


def write_replay(result: ReplayResult, out_dir: str | Path) -> list[Path]:
    """Write a replay into ``out_dir`` (created): CSV, NetCDF, then ``summary.json``.

    Each file is written atomically; ``summary.json`` is removed first and written
    last, so a folder without it holds an interrupted replay.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").unlink(missing_ok=True)
    cols = result.columns
    names = list(cols)
    data = np.column_stack([cols[k] for k in names])

    def csv(tmp: Path) -> None:
        np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")

    def netcdf(tmp: Path) -> None:
        import netCDF4

        with netCDF4.Dataset(tmp, "w", format="NETCDF4") as nc:
            nc.createDimension("t", len(cols["t"]))
            for k in names:
                var = nc.createVariable(k, "f8", ("t",), fill_value=None if k == "t" else np.nan)
                var[:] = cols[k]
                var.setncatts({"units": REPLAY_SIGNALS[k].units,
                               "long_name": REPLAY_SIGNALS[k].long_name})
            nc.setncatts({"title": f"shiptrack replay of {result.summary['source']}",
                          "Conventions": "CF-1.10", "observer": result.summary["observer"],
                          "summary": json.dumps(result.summary, default=str)})

    paths = [out / "timeseries.csv", out / "timeseries.nc", out / "summary.json"]
    atomic_write(paths[0], csv)
    atomic_write(paths[1], netcdf)
    text = json.dumps(result.summary, indent=2, default=str) + "\n"
    atomic_write(paths[2], lambda tmp: tmp.write_text(text))
    return paths
