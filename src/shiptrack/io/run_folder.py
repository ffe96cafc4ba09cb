"""Reading a run folder of ``shiptrack run`` back: its signals, scenario keys and summary.

A run folder (:mod:`shiptrack.io.output`) holds ``timeseries.nc`` (every
signal, with units, and the run's resolved scenario keys as the JSON attribute
``scenario``), ``timeseries.csv`` and ``summary.json`` (written last: a folder
without it holds an interrupted run).  :func:`read_run` reads the NetCDF file
and the summary; :func:`animation_data` turns them into what
:mod:`shiptrack.sim.animation` draws (the vessel, its hull and its thruster
layout found again from the keys ``vessel.file`` / ``vessel.preset``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.io.output import SUMMARY
from shiptrack.io.schema import ScenarioError

__all__ = ["RunFolder", "RunFolderError", "read_run", "animation_data", "scenario_keys",
           "TIMESERIES"]

#: The file of a run folder that holds the signals and the scenario keys.
TIMESERIES = "timeseries.nc"


class RunFolderError(ScenarioError):
    """A folder is not a complete run folder of ``shiptrack run``; the message says why.

    A :class:`~shiptrack.io.schema.ScenarioError` of the argument ``RUN_DIR`` (exit 2).
    """

    def __init__(self, problem: str) -> None:
        super().__init__("RUN_DIR", problem)


@dataclass(frozen=True)
class RunFolder:
    """A run read back from its folder.

    Attributes
    ----------
    path : Path
    columns : dict of str to ndarray
        Every signal of ``timeseries.nc`` (names and units of
        :data:`shiptrack.sim.signals.SIGNALS`), ``t`` included; NaN where the
        file has its fill value (NaN, :func:`shiptrack.sim.labelled.write_netcdf`).
    config : dict
        The run's resolved scenario keys (``vessel.preset``, ``actuators.limit``, ...).
    summary : dict
        ``summary.json``.
    name : str
        The scenario's name (``meta.name``), or the folder's.
    units : dict of str to str
        The unit of every column.
    attrs : dict
        The NetCDF global attributes (status, engine, provenance, ...).
    """

    path: Path
    columns: dict[str, np.ndarray]
    config: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    name: str = ""
    units: dict[str, str] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def scenario(self) -> dict[str, Any] | None:
        """The scenario's resolved keys (``{"section.key": value}``), or None when not recorded."""
        return self.config or None

    def block(self, *names: str) -> np.ndarray | None:
        """The named columns stacked (n, k), or None when one is missing."""
        if not all(n in self.columns for n in names):
            return None
        return np.column_stack([self.columns[n] for n in names])

    @property
    def thruster_names(self) -> list[str] | None:
        """The layout's thruster names in the run's order (``summary.json``), or None."""
        names = (self.summary.get("solver") or {}).get("thrusters")
        return list(names) if isinstance(names, list) else None


def read_run(path: str | os.PathLike[str]) -> RunFolder:
    """Read the run folder ``path`` (``shiptrack run --out``).

    Raises
    ------
    RunFolderError
        When ``path`` is not a folder, has no ``timeseries.nc`` or no
        ``summary.json`` (an interrupted run), or either is unreadable.
    """
    path = Path(path)
    if not path.is_dir():
        raise RunFolderError(f"{path} is not a folder (give the --out folder of 'shiptrack run')")
    nc_path, summary_path = path / TIMESERIES, path / SUMMARY
    if not nc_path.is_file():
        missing = TIMESERIES if summary_path.is_file() else f"{TIMESERIES} or {SUMMARY}"
        raise RunFolderError(f"{path} is not a run folder: it has no {missing} (written by "
                             "'shiptrack run')")
    if not summary_path.is_file():
        raise RunFolderError(f"{path} holds an incomplete run: it has no {SUMMARY} (the run "
                             "was interrupted or is still being written)")
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as exc:
        raise RunFolderError(f"{summary_path} cannot be read: {exc}") from None
    import netCDF4

    try:
        with netCDF4.Dataset(nc_path, "r") as nc:
            nc.set_auto_mask(False)
            columns = {name: np.array(var[:], dtype=float) for name, var in nc.variables.items()
                       if var.dimensions == ("t",)}
            units = {name: str(getattr(nc.variables[name], "units", "")) for name in columns}
            attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
    except (OSError, RuntimeError) as exc:
        raise RunFolderError(f"{nc_path} cannot be read: {exc}") from None
    try:
        config = json.loads(attrs.get("scenario", "{}"))
    except ValueError as exc:
        raise RunFolderError(f"{nc_path}: its 'scenario' attribute is not JSON: {exc}") from None
    if "t" not in columns:
        raise RunFolderError(f"{nc_path} has no time variable 't': not a shiptrack run")
    name = str(config.get("meta.name") or path.resolve().name)
    return RunFolder(path=path, columns=columns, config=dict(config), summary=summary,
                     name=name, units=units, attrs=attrs)


def animation_data(run: RunFolder | str | os.PathLike[str], **options: Any):
    """The :class:`~shiptrack.sim.animation.AnimationData` of a run folder.

    ``options``: ``length``, ``beam``, ``waypoints`` of
    :meth:`~shiptrack.sim.animation.AnimationData.from_columns`.
    """
    from shiptrack.sim.animation import AnimationData

    run = run if isinstance(run, RunFolder) else read_run(run)
    vessel = run.config.get("vessel.name") or ""
    title = f"{run.name}, {vessel}" if vessel else run.name
    status = run.summary.get("status")
    if status not in (None, "ok"):
        title += f" [{status}]"
    return AnimationData.from_columns(run.columns, run.config,
                                      thruster_names=run.thruster_names, title=title, **options)


def scenario_keys(config: dict[str, Any]) -> dict[str, Any]:
    """The keys of a recorded (resolved) scenario that rebuild it with the same blocks.

    A run records every key it resolved (``Scenario.config``), defaults and derived
    entries included; :func:`shiptrack.io.scenario.scenario_from_dict` takes the
    schema's keys that differ from their defaults (a default key given explicitly can
    be refused, e.g. an ``allocation.*`` key on a vessel without a thruster layout).
    The observer and the controller's actuator model come out with the same numbers
    (``tests/test_interop_bag.py`` replays a run to 1e-9 m).
    """
    from shiptrack.io.scenario import _same
    from shiptrack.io.schema import KEYS

    out = {}
    # a run records the preset's M and D as vessel.m and vessel.d; given again they would
    # mark the vessel "overridden" (and its plant the nominal one): keep them only when
    # the recorded run had them overridden (its vessel.name says so)
    own = "overridden)" in str(config.get("vessel.name", ""))
    for key, value in config.items():
        if key in ("vessel.m", "vessel.d") and not own and (
                config.get("vessel.preset") or config.get("vessel.file")):
            continue
        if key in KEYS:
            if not _same(value, KEYS[key].default):
                out[key] = value
        elif key.startswith(("controller.params.", "observer.params.")):
            out[key] = value
    return out
