"""Reading back a run folder written by ``shiptrack run`` (:func:`shiptrack.io.output.write_run`).

The folder's ``timeseries.nc`` holds every column at full float64 precision with
its units (``timeseries.csv`` rounds to 12 digits), the scenario's resolved keys
(the ``scenario`` attribute, JSON) and the provenance; ``summary.json`` is
written last, so a folder without it holds an interrupted run and is refused.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.io.output import SUMMARY
from shiptrack.io.schema import ScenarioError

__all__ = ["RunFolder", "read_run", "scenario_keys"]


@dataclass(frozen=True)
class RunFolder:
    """The signals of one run folder.

    Attributes
    ----------
    path : Path
    columns : dict of str to ndarray (n,)
        Every column of ``timeseries.nc`` (``t`` first), SI units and radians.
    units : dict of str to str
    scenario : dict or None
        The scenario's resolved keys (``{"section.key": value}``), when recorded.
    attrs : dict
        The NetCDF global attributes (status, engine, provenance, ...).
    """

    path: Path
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    scenario: dict[str, Any] | None
    attrs: dict[str, Any] = field(default_factory=dict)

    def block(self, *names: str) -> np.ndarray | None:
        """The named columns stacked (n, k), or None when one is missing."""
        if not all(n in self.columns for n in names):
            return None
        return np.column_stack([self.columns[n] for n in names])


def read_run(path: str | Path) -> RunFolder:
    """Read a run folder.

    Raises
    ------
    ScenarioError
        Naming the folder: not a folder, no ``summary.json`` (an interrupted run),
        no readable ``timeseries.nc``.
    """
    path = Path(path)
    if not path.is_dir():
        raise ScenarioError("RUN_DIR", f"{path} is not a run folder (write one with "
                            "'shiptrack run SCENARIO --out DIR')")
    if not (path / SUMMARY).is_file():
        raise ScenarioError("RUN_DIR", f"{path} has no {SUMMARY}: not a complete run "
                            "(interrupted, or not written by 'shiptrack run')")
    nc_path = path / "timeseries.nc"
    import netCDF4

    try:
        with netCDF4.Dataset(nc_path, "r") as nc:
            columns = {name: np.asarray(var[:].filled(np.nan) if np.ma.isMaskedArray(var[:])
                                        else var[:], dtype=float)
                       for name, var in nc.variables.items()}
            units = {name: str(getattr(var, "units", "")) for name, var in nc.variables.items()}
            attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
    except (OSError, RuntimeError) as exc:
        raise ScenarioError("RUN_DIR", f"{nc_path}: not a readable NetCDF file ({exc})") from None
    if "t" not in columns:
        raise ScenarioError("RUN_DIR", f"{nc_path}: has no time coordinate 't'")
    scenario = None
    if isinstance(attrs.get("scenario"), str):
        try:
            scenario = json.loads(attrs["scenario"])
        except ValueError:
            scenario = None
    return RunFolder(path=path, columns=columns, units=units, scenario=scenario, attrs=attrs)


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
