"""Per-thruster metrics of a run with a thruster layout (docs/thrusters.md).

The metric registry (:mod:`shiptrack.sim.metrics`) holds fixed columns, the same for
every run; a layout has as many thrusters as its vessel file gives, so their figures
are here, one record per thruster, in the layout's order:

* ``time_at_limit_s``: how long the allocator's commanded thrust sat at the
  thruster's thrust limit (``K_T,f n_max^2`` forward, ``-K_T,r n_min^2`` in
  reverse), summed over the ticks: ``h`` per tick at the limit (the loop's
  ``stats["time_at_limit"]``);
* ``energy_J``: the integral of the shaft power ``2 pi K_Q |n|^3`` over the run
  (``stats["energy"]``, by Gauss-Legendre quadrature on each smooth piece of each
  hold); ``mean_power_W`` is it over the run's length, ``peak_power_W`` the largest
  power at a tick (NaN without a torque coefficient);
* ``peak_thrust_N``: the largest ``|T|`` delivered at a tick;
* for an azimuth or a rudder, ``angle_min_rad``, ``angle_max_rad`` (the range its
  angle swept) and ``angle_travel_rad`` (the total angle turned, ``sum |alpha_{k+1} -
  alpha_k|`` over the ticks: wear of the slewing or steering gear); ``None`` for the
  other types;
* for a rudder, and an azimuth with a limited range, ``angle_time_at_limit_s``: how
  long the allocator's commanded angle sat at an end of the range (``-/+
  rudder_max``), ``h`` per tick (``h`` the spacing of the ticks); ``None`` otherwise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["per_thruster", "THRUSTER_METRIC_UNITS"]

#: Unit of each per-thruster figure.
THRUSTER_METRIC_UNITS: dict[str, str] = {
    "time_at_limit_s": "s", "energy_J": "J", "mean_power_W": "W", "peak_power_W": "W",
    "peak_thrust_N": "N", "thrust_max_N": "N", "thrust_min_N": "N",
    "angle_min_rad": "rad", "angle_max_rad": "rad", "angle_travel_rad": "rad",
    "angle_time_at_limit_s": "s",
}


def _layout_of(result: Any) -> Any:
    sampled = getattr(getattr(result, "scenario", None), "sampled", None)
    thrusters = getattr(sampled, "thrusters", None)
    return getattr(thrusters, "layout", None)


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _angle_time_at_limit(layout: Any, k: int, thr: dict, tick: np.ndarray) -> float | None:
    """Ticks whose commanded angle sits at an end of thruster ``k``'s range, times the
    tick spacing ``h`` (s, the median spacing of the rows ``tick``); ``None`` for free
    rotation or without the signals."""
    cmd = np.asarray(thr.get("angle_cmd", np.zeros((0, 0))), dtype=float)
    if layout is None or cmd.shape[0] < 2 or tick.size != cmd.shape[0]:
        return None
    lo, hi = layout.angle_limits()
    if not (math.isfinite(lo[k]) and math.isfinite(hi[k])):
        return None
    h = float(np.median(np.diff(tick)))
    tol = 1e-9 * max(abs(lo[k]), abs(hi[k]), 1.0)
    a = cmd[:, k]
    return float(h * np.count_nonzero((a >= hi[k] - tol) | (a <= lo[k] + tol)))


def per_thruster(result: Any) -> list[dict[str, Any]] | None:
    """One record per thruster of a run with a layout (see the module docstring).

    Parameters
    ----------
    result : SampledResult
        A sampled-data run whose ``result.thrusters`` holds the thruster signals.
        Thruster types and limits come from its scenario's layout when it has one.

    Returns
    -------
    list of dict or None
        ``None`` for a run without a layout.  Each record has ``name``, ``type``
        (``"main"``, ``"tunnel"``, ``"azimuth"``, ``"rudder"``; ``None`` without a
        scenario) and the figures of :data:`THRUSTER_METRIC_UNITS` (``None`` where
        undefined, e.g. power without ``kq_*``).
    """
    thr = getattr(result, "thrusters", None) or {}
    if not thr:
        return None
    stats = result.stats
    names = list(stats.get("thrusters", []))
    t = np.asarray(result.t, dtype=float)
    duration = float(t[-1] - t[0]) if t.size > 1 else 0.0
    layout = _layout_of(result)
    energy = np.asarray(stats.get("energy", np.full(len(names), np.nan)), dtype=float)
    at_limit = np.asarray(stats.get("time_at_limit", np.full(len(names), np.nan)), dtype=float)
    power = np.asarray(thr["power"], dtype=float)
    thrust = np.asarray(thr["thrust"], dtype=float)
    angle = np.asarray(thr["angle"], dtype=float)
    out = []
    for k, name in enumerate(names):
        unit = None if layout is None else layout.thrusters[k]
        kind = None if unit is None else unit.kind
        p = power[:, k] if power.size else np.array([np.nan])
        rec: dict[str, Any] = {
            "name": name, "type": kind,
            "time_at_limit_s": _number(at_limit[k]),
            "energy_J": _number(energy[k]),
            "mean_power_W": _number(energy[k] / duration) if duration > 0 else None,
            "peak_power_W": _number(np.max(p)) if np.all(np.isfinite(p)) else None,
            "peak_thrust_N": _number(np.max(np.abs(thrust[:, k]))) if thrust.size else None,
            "thrust_max_N": None if unit is None else _number(unit.shaft.thrust_max),
            "thrust_min_N": None if unit is None else _number(unit.shaft.thrust_min),
            "angle_min_rad": None, "angle_max_rad": None, "angle_travel_rad": None,
            "angle_time_at_limit_s": None,
        }
        if kind in ("azimuth", "rudder") and angle.size:
            a = angle[:, k]
            rec.update(angle_min_rad=_number(np.min(a)), angle_max_rad=_number(np.max(a)),
                       angle_travel_rad=_number(np.sum(np.abs(np.diff(a)))))
            rec["angle_time_at_limit_s"] = _angle_time_at_limit(layout, k, thr, t)

        out.append(rec)
    return out
