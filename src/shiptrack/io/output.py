"""Writing a run to disk: ``timeseries.csv``, ``summary.json`` and PNG figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shiptrack.io.report import summarize
from shiptrack.sim.plotting import FIGURES, write_figures
from shiptrack.sim.result import SimulationResult

if TYPE_CHECKING:
    from shiptrack.io.figure_worker import FigureWorker

__all__ = ["write_timeseries", "write_summary", "write_figures", "write_run", "FIGURES"]

def write_timeseries(result: SimulationResult, path: Path) -> None:
    """CSV with a header of column names (units: ``result.units``)."""
    cols = result.columns()
    data = np.column_stack(list(cols.values()))
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.12g")


def write_summary(summary: dict[str, Any], path: Path) -> None:
    """``summary.json`` (the summary carries the units of every time-series column)."""
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")


def write_run(
    result: SimulationResult, out_dir: Path, *, figures: bool = True,
    extra: dict[str, Any] | None = None, worker: FigureWorker | None = None,
) -> dict[str, Any]:
    """Write everything for one run into ``out_dir`` (created); return the summary.

    With a :class:`~shiptrack.io.figure_worker.FigureWorker` (``shiptrack run``
    starts one), the figures are drawn by the helper process while this one
    writes the CSV and the summary.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    if figures and worker is not None:
        worker.submit(result, out_dir)
    write_timeseries(result, out_dir / "timeseries.csv")
    summary = summarize(result)
    summary.update(extra or {})
    if figures:
        paths = worker.collect() if worker is not None else write_figures(result, out_dir)
        summary["figures"] = [p.name for p in paths]
    write_summary(summary, out_dir / "summary.json")
    return summary
