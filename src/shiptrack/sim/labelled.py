"""Results as labelled data: pandas, xarray (CF-style units), and short reprs.

Both result types (:class:`~shiptrack.sim.result.SimulationResult` and
:class:`~shiptrack.sim.sampled_loop.SampledResult`) delegate here, so that the
two loops are labelled by one vocabulary (:data:`shiptrack.sim.signals.SIGNALS`).
pandas and xarray are imported when used.
"""

from __future__ import annotations

import html
import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from shiptrack.sim.signals import SIGNALS, signal

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr

__all__ = ["engine_label", "controller_label", "to_pandas", "to_xarray", "write_netcdf",
           "dataset_spec", "short_repr", "html_repr", "loop_of", "key_figures"]


def loop_of(result: Any) -> str:
    """``"sampled"`` or ``"continuous"``."""
    return "sampled" if hasattr(result, "tau_command") else "continuous"


def engine_label(result: Any) -> str:
    """Which engine produced ``result``, in words (from ``result.stats``)."""
    stats = result.stats
    method = stats.get("method", "?")
    if loop_of(result) == "sampled":
        if stats.get("engine") == "fmu":
            return f"readable sampled-data loop with the FMU plant {stats.get('plant', '?')}"
        if stats.get("engine") == "compiled":
            return f"compiled sampled-data loop ({method} between ticks)"
        return f"readable sampled-data loop (scipy {method} between ticks)"
    if method == "radau5-compiled":
        return "compiled Radau IIA (fast path)"
    return f"reference (scipy {method})"


def controller_label(scenario: Any, *, short: bool = False) -> str:
    """The controller (and observer) of a scenario, in words, for messages and titles."""
    law = getattr(scenario, "law", None)
    sampled = getattr(scenario, "sampled", None)
    plugin = [p for p in getattr(sampled, "plugins", ()) if p["role"] == "controller"]
    if plugin:
        observer = getattr(sampled, "observer", None)
        fed = (f"{type(observer).__name__} estimates" if observer is not None else
               "true state" if getattr(sampled.controller, "inputs", "") == "state" else
               "measurements")
        return (f"plugin {plugin[0]['name']} law on the {fed}" if short else
                f"plugin {plugin[0]['name']} law ({plugin[0]['package']} "
                f"{plugin[0]['version']}) on the {fed}")
    if law is None:
        ctrl = scenario.controller
        if short:
            rate = (f", sampled at {sampled.controller.rate:g} Hz" if sampled is not None
                    else f", {ctrl.feedback} feedback")
            return f"k2 = {ctrl.k2:.3g}{rate}"
        return f"atan law, k2 = {ctrl.k2:.6g}, {ctrl.feedback} feedback"
    kind = law.describe().get("type", type(law).__name__)
    observer = getattr(sampled, "observer", None)
    seen = f"{type(observer).__name__} estimates" if observer is not None else "true state"
    if short:
        return f"{kind} law on the {seen}"
    if kind == "nmpc":
        about = law.describe()
        return (f"nmpc law (horizon {about['horizon']} periods, {about['solver']}) "
                f"on the {seen}")
    if kind in ("los", "ilos", "alos"):  # PathFollowing: no bandwidth, a lookahead
        about = law.describe()
        return (f"{kind} path following (lookahead {about['lookahead']:g} m, "
                f"{about['speed']:g} m/s) on the {seen}")
    bandwidth = np.atleast_1d(scenario.config.get("controller.bandwidth", np.nan))
    width = ", ".join(f"{b:.3g}" for b in bandwidth)
    return f"{kind} law (bandwidth {width} rad/s) on the {seen}"


def _frame_table(result: Any) -> tuple[np.ndarray, list[str], np.ndarray] | None:
    """``(t, names, values)`` when ``result`` keeps its signals in one table, else None.

    A :class:`~shiptrack.sim.result.SimulationResult` from
    :meth:`~shiptrack.sim.result.SimulationResult.from_table` (the compiled
    engine) holds every column in one (n, ncols) array laid out as its
    ``units``; ``values`` is the view of every column but ``t``, from which
    pandas builds its frame as one block, without a copy.
    """
    table = getattr(result, "_table", None)
    table = table() if callable(table) else None
    if table is None:
        return None
    names = list(result.units)
    if names[0] != "t" or table.shape[1] != len(names):
        return None
    return table[:, 0], names[1:], table[:, 1:]


#: Column labels of the frames built from a table, by their names: built once (pandas
#: takes ~0.2 ms to build an Index of 25 strings), handed out as views.
_COLUMN_INDEX: dict[tuple[str, ...], Any] = {}


def _column_index(names: list[str]) -> Any:
    """A ``pandas.Index`` of ``names``: a view of a cached one (its own ``name``)."""
    import pandas as pd

    key = tuple(names)
    index = _COLUMN_INDEX.get(key)
    if index is None:
        index = _COLUMN_INDEX[key] = pd.Index(list(key))
    return index.view()


def to_pandas(result: Any) -> pd.DataFrame:
    """The time series as a DataFrame indexed by time ``t`` (s).

    ``df.attrs`` holds ``units`` (every column and the index), ``status``,
    ``message``, ``loop`` and ``engine``.
    """
    import pandas as pd

    block = _frame_table(result)
    if block is not None:
        t, names, values = block
        df = pd.DataFrame(values, index=pd.Index(np.ascontiguousarray(t), name="t", copy=False),
                          columns=_column_index(names), copy=False)
        cols: Any = names
    else:
        cols = dict(result.columns())
        t = cols.pop("t")
        df = pd.DataFrame(cols, index=pd.Index(t, name="t"), copy=False)
    df.attrs.update(
        units={"t": SIGNALS["t"].units, **{n: signal(n).units for n in cols}},
        status=result.status.value, message=result.message, loop=loop_of(result),
        engine=engine_label(result),
    )
    return df


def _attr(value: Any) -> Any:
    """A NetCDF attribute value: numbers and strings as they are, the rest as JSON."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, (int, float, str)) and not (
            isinstance(value, float) and not math.isfinite(value)):
        return value
    return json.dumps(value, default=str, allow_nan=True)


def dataset_spec(
    result: Any, *, provenance: dict[str, Any] | None = None,
) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, dict[str, str]]], dict[str, Any]]:
    """What :func:`to_xarray` and :func:`write_netcdf` write: one source for both.

    Returns
    -------
    t : ndarray
        The coordinate, s.
    variables : dict
        ``{name: (values, {"units", "long_name"})}`` for every column but ``t``.
    attrs : dict
        Global attributes: ``title``, ``Conventions``, ``status``, ``message``,
        ``loop``, ``engine``, the provenance (:func:`shiptrack.provenance.provenance`,
        one attribute per entry, dependency versions as ``<name>_version``) and,
        when the run came from a scenario, ``scenario`` (its resolved keys as JSON).
    """
    from shiptrack.provenance import provenance as _provenance

    cols = dict(result.columns())
    t = cols.pop("t")
    variables = {
        name: (values, {"units": signal(name).units, "long_name": signal(name).long_name})
        for name, values in cols.items()
    }
    prov = dict(provenance) if provenance is not None else _provenance(engine_label(result))
    deps = prov.pop("dependencies", {}) or {}
    attrs: dict[str, Any] = {
        "title": f"shiptrack run: {getattr(result.scenario, 'name', None) or 'unnamed'}",
        "Conventions": "CF-1.10",
        "status": result.status.value, "message": result.message, "loop": loop_of(result),
        "engine": engine_label(result),
        **{k: _attr(v) for k, v in prov.items()},
        **{f"{k}_version": v or "not installed" for k, v in deps.items()},
    }
    config = getattr(result.scenario, "config", None)
    if config is not None:
        attrs["scenario"] = json.dumps(
            {k: (str(v) if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in dict(config).items()}, default=str, allow_nan=False)
    return t, variables, attrs


_TIME_ATTRS = {"units": "s", "long_name": SIGNALS["t"].long_name, "axis": "T"}


def to_xarray(result: Any, *, provenance: dict[str, Any] | None = None) -> xr.Dataset:
    """The time series as an ``xarray.Dataset`` on the coordinate ``t`` (s).

    Every variable has CF-style ``units`` and ``long_name`` attributes; the
    dataset's attributes are those of :func:`dataset_spec`.
    """
    import xarray as xr

    t, variables, attrs = dataset_spec(result, provenance=provenance)
    ds = xr.Dataset({name: ("t", v, a) for name, (v, a) in variables.items()},
                    coords={"t": ("t", t, dict(_TIME_ATTRS))})
    ds.attrs.update(attrs)
    return ds


def write_netcdf(result: Any, path: Any, *, provenance: dict[str, Any] | None = None) -> None:
    """Write :func:`dataset_spec` as NetCDF-4 to ``path`` (what ``to_xarray`` holds).

    Written with the netCDF4 library directly: importing xarray would add about
    0.5 s to every ``shiptrack run``.  ``xarray.open_dataset(path)`` reads it back
    equal to :func:`to_xarray`.
    """
    import netCDF4

    t, variables, attrs = dataset_spec(result, provenance=provenance)
    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        nc.createDimension("t", t.size)
        var = nc.createVariable("t", "f8", ("t",))
        var[:] = t
        var.setncatts(_TIME_ATTRS)
        for name, (values, a) in variables.items():
            var = nc.createVariable(name, "f8", ("t",), fill_value=np.nan)
            var[:] = np.asarray(values, dtype=float)
            var.setncatts(a)
        nc.setncatts(attrs)


def key_figures(result: Any) -> dict[str, Any]:
    """Status, end time, samples, final and RMS error: what a repr shows."""
    e = np.asarray(result.e)
    with np.errstate(all="ignore"):
        final = e[-1] if e.size else np.full(3, np.nan)
        rms = np.sqrt(np.mean(e**2, axis=0)) if e.size else np.full(3, np.nan)
    return {
        "status": result.status.value, "message": result.message,
        "t_end_s": float(result.t[-1]) if len(result.t) else math.nan,
        "samples": len(result.t), "final_error": final, "rms_error": rms,
        "engine": engine_label(result), "wall_time_s": result.wall_time,
    }


def _triple(v: np.ndarray) -> str:
    return f"({v[0]:.3g} m, {v[1]:.3g} m, {v[2]:.3g} rad)"


def short_repr(result: Any) -> str:
    """One line: type, scenario, status, end time, samples, final error, engine."""
    k = key_figures(result)
    name = getattr(result.scenario, "name", None)
    return (
        f"{type(result).__name__}({f'{name!r}, ' if name else ''}status={k['status']!r}, "
        f"t_end={k['t_end_s']:.6g} s, samples={k['samples']}, "
        f"final_error={_triple(k['final_error'])}, engine={k['engine']!r})"
    )


def html_repr(result: Any) -> str:
    """A small HTML table for notebooks: status, message, key figures, engine."""
    k = key_figures(result)
    name = getattr(result.scenario, "name", None) or ""
    rows = [
        ("status", k["status"]), ("message", k["message"]),
        ("t_end", f"{k['t_end_s']:.6g} s"), ("samples", str(k["samples"])),
        ("final error (x, y, psi)", _triple(k["final_error"])),
        ("RMS error (x, y, psi)", _triple(k["rms_error"])),
        ("engine", k["engine"]), ("wall time", f"{k['wall_time_s']:.3g} s"),
    ]
    body = "".join(
        f"<tr><th style='text-align:left'>{html.escape(a)}</th>"
        f"<td style='text-align:left'>{html.escape(str(b))}</td></tr>"
        for a, b in rows
    )
    title = html.escape(f"{type(result).__name__} {name}".strip())
    return f"<table><caption>{title}</caption>{body}</table>"
