"""Figures of merit of a run: settling times, errors and control effort.

Every number is labelled with its unit in its key (``x_m``, ``psi_rad``,
``tau_r_Nm``), so a ``summary.json`` can be read without the docs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shiptrack.sim import labelled, metrics, thruster_metrics
from shiptrack.sim.metrics import settling_time
from shiptrack.sim.result import SimulationResult

__all__ = ["settling_time", "summarize", "settling_text", "SETTLED_DWELL"]

#: Least fraction of the run an error must end inside its band for the run's
#: printout to call it settled: an error that enters the band at 198.8 s of a
#: 200 s run was inside it for 1.2 s, and "settled at 198.8 s" would mean "never".
SETTLED_DWELL = 0.1


def settling_text(t_settle: float | None, t_start: float, t_end: float) -> str:
    """A settling time as ``shiptrack run`` prints it: ``"5.500"`` or ``"not settled"``.

    ``"not settled"`` when the error never ended inside its band (``t_settle`` is
    ``None``), or entered it for good in the last :data:`SETTLED_DWELL` of the run
    (``"not settled (in band from 198.800 s)"``).  ``summary.json`` keeps the
    settling time itself (the metric's definition, :func:`settling_time`).
    """
    if t_settle is None or not math.isfinite(t_settle):
        return "not settled"
    if t_end - t_settle < SETTLED_DWELL * (t_end - t_start):
        return f"not settled (in band from {t_settle:.3f} s)"
    return f"{t_settle:.3f}"

_ERR = ("x_m", "y_m", "psi_rad")
_TAU = ("tau_u_N", "tau_v_N", "tau_r_Nm")


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _axes(values: np.ndarray, names: tuple[str, ...]) -> dict[str, float | None]:
    return {name: _finite(v) for name, v in zip(names, values, strict=True)}


def summarize(result: SimulationResult) -> dict[str, Any]:
    """Summary of a run as plain JSON-ready data.

    Keys: ``status``, ``message``, ``t_end_s``, ``settling_time_s`` (per axis,
    ``None`` if never settled), ``final_error``, ``peak_error``,
    ``peak_error_after_transient`` (``t >= report.transient``), ``peak_control``,
    ``rms_control``, ``wall_time_s``, ``solver``, ``metrics`` (every column of
    :data:`shiptrack.sim.metrics.METRICS`, unit in the name), ``loop``, ``engine``
    (in words), ``units`` and ``scenario``.
    """
    sc = result.scenario
    bands, transient = metrics.report_settings(result)
    scores = metrics.evaluate(result)  # the registry's values, reused below

    def picked(name: str, keys: tuple[str, ...]) -> dict[str, float | None]:
        return dict(zip(keys, (scores[c] for c in metrics.METRICS[name].columns()),
                        strict=True))

    t, e = result.t, result.e
    late = t >= transient
    with np.errstate(all="ignore"):
        out: dict[str, Any] = {
            "status": result.status.value,
            "success": result.success,
            "message": result.message,
            "t_end_s": float(t[-1]),
            "settling_band": {"x_m": bands[0], "y_m": bands[1], "psi_rad": bands[2]},
            "settling_time_s": picked("settling_time", ("x", "y", "psi")),
            "final_error": _axes(e[-1], _ERR),
            "peak_error": _axes(np.abs(e).max(axis=0), _ERR),
            "transient_s": transient,
            "peak_error_after_transient": (
                _axes(np.abs(e[late]).max(axis=0), _ERR) if late.any() else None
            ),
            "peak_control": picked("peak_tau", _TAU),
            "rms_control": picked("rms_tau", _TAU),
            "rms_error_after_transient": picked("rms_e", _ERR) if late.any() else None,
            "wall_time_s": result.wall_time,
            "solver": {k: _plain(v) for k, v in result.stats.items()},
        }
    out["metrics"] = scores
    per = thruster_metrics.per_thruster(result)
    if per is not None:   # a run with a thruster layout: one record per thruster
        out["thrusters"] = {"units": dict(thruster_metrics.THRUSTER_METRIC_UNITS),
                            "per_thruster": per}
    out["loop"] = labelled.loop_of(result)
    out["engine"] = labelled.engine_label(result)
    out["units"] = dict(result.units)
    if sc is not None:
        out["vessel"] = {"name": sc.vessel.name, "source": sc.vessel.source}
        out["scenario"] = {k: _jsonable(v) for k, v in sc.config.items()}
    return out


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as plain Python numbers and lists, inf/nan as None."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value
