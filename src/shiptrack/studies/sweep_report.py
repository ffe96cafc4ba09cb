"""``shiptrack sweep-report DIR``: statistics per sweep point, heat maps, bands, histograms.

For every point of a finished sweep (:func:`shiptrack.studies.sweep.load`) and
every metric column: the number of finite values, mean, standard deviation,
the 5, 50 and 95 % quantiles and a bootstrap 95 % interval of the mean
(percentile bootstrap, :data:`N_BOOT` resamples, seeded, so the report is
reproducible), and the failure rate (runs whose status is not ``ok``).
Failed runs count in the failure rate; their metrics (where the run produced
any) count in the statistics like the others.

Figures: a heat map per axis of the chosen metric for a two-key grid (each cell
annotated with the mean and its interval; each panel's colour scale spans at least
the resolution of its means, so a panel whose cells differ by less than their
intervals or their printed digits shows one colour and says so), a line plot with the interval band
(and the 5-95 % quantile band) for one key, and histograms for ``[random]``
samples.  Everything goes to ``DIR/report/``: ``summary.csv``, ``summary.md``
and the PNG figures, each written atomically.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.atomic import atomic_write
from shiptrack.io.schema import ScenarioError

__all__ = ["summarize", "bootstrap_ci", "report", "N_BOOT"]

#: Bootstrap resamples per interval.
N_BOOT = 2000
#: Quantiles reported (fractions).
QUANTILES = (0.05, 0.5, 0.95)


def bootstrap_ci(values: np.ndarray, *, level: float = 0.95, n_boot: int = N_BOOT,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (finite ones).

    Returns ``(nan, nan)`` without finite values, ``(x, x)`` with one.
    """
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), float(x[0])
    rng = np.random.Generator(np.random.PCG64(seed))
    means = x[rng.integers(0, x.size, (n_boot, x.size))].mean(axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [a, 1.0 - a])
    return float(lo), float(hi)


def _metric_columns(df, manifest: dict) -> list[str]:
    from shiptrack.sim.metrics import METRICS

    return [c for m in manifest["expanded"]["metrics"] for c in METRICS[m].columns()
            if c in df.columns]


def summarize(df) -> Any:
    """Statistics per point: one row per (point, metric column).

    Parameters
    ----------
    df : pandas.DataFrame
        A sweep, as :func:`shiptrack.studies.sweep.load` returns it.

    Returns
    -------
    pandas.DataFrame
        Columns ``point``, the varied keys, ``metric``, ``runs``, ``n``
        (finite values), ``mean``, ``std``, ``q05``, ``q50``, ``q95``,
        ``ci95_low``, ``ci95_high``, ``failure_rate``.
    """
    import pandas as pd

    manifest = df.attrs["manifest"]
    varied = manifest["expanded"]["varied"]
    cols = _metric_columns(df, manifest)
    rows = []
    for point, g in df.groupby("point", sort=True):
        fail = float((g["status"] != "ok").mean())
        first = g.iloc[0]
        for col in cols:
            x = g[col].to_numpy(dtype=float)
            fin = x[np.isfinite(x)]
            lo, hi = bootstrap_ci(fin, seed=int(point))
            q = np.quantile(fin, QUANTILES) if fin.size else np.full(len(QUANTILES), np.nan)
            rows.append({
                "point": int(point), **{k: first[k] for k in varied}, "metric": col,
                "runs": len(g), "n": int(fin.size),
                "mean": float(fin.mean()) if fin.size else math.nan,
                "std": float(fin.std(ddof=1)) if fin.size > 1 else math.nan,
                "q05": float(q[0]), "q50": float(q[1]), "q95": float(q[2]),
                "ci95_low": lo, "ci95_high": hi, "failure_rate": fail,
            })
    return pd.DataFrame(rows)


def _fmt(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.4g}"


def _markdown(summary, varied: list[str], cols: list[str]) -> str:
    lines = []
    for col in cols:
        s = summary[summary["metric"] == col]
        lines += [f"### {col}", "",
                  "| " + " | ".join([*varied, "runs", "mean", "std", "q05", "q50", "q95",
                                     "95 % CI of mean", "failure rate"]) + " |",
                  "|" + "---|" * (len(varied) + 8)]
        for _, r in s.iterrows():
            cells = [str(r[k]) for k in varied] + [
                str(r["runs"]), _fmt(r["mean"]), _fmt(r["std"]), _fmt(r["q05"]),
                _fmt(r["q50"]), _fmt(r["q95"]),
                f"[{_fmt(r['ci95_low'])}, {_fmt(r['ci95_high'])}]",
                f"{100 * r['failure_rate']:.1f} %"]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _save(fig, path: Path) -> None:
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))


def _pick(cols: list[str], wanted: list[str] | None) -> list[str]:
    """The metric columns to draw: ``wanted`` (base names or columns), else ``rms_e``."""
    from shiptrack.sim.metrics import METRICS

    if not wanted:
        wanted = ["rms_e"] if any(c.startswith("rms_e_") for c in cols) else [cols[0]]
    out = []
    for w in wanted:
        if w in cols:
            out.append(w)
        elif w in METRICS and all(c in cols for c in METRICS[w].columns()):
            out.extend(METRICS[w].columns())
        else:
            raise ScenarioError("--metric", f"{w!r} is not a kept metric or column; kept: "
                                f"{', '.join(cols)}")
    return out


def _resolution(means: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """The smallest difference of the means a heat map's colours may show.

    The larger of the median width of the cells' 95 % intervals (a difference below
    it is not resolved by the seeds) and one unit of the cells' printed third
    significant figure (a difference below it the annotations themselves deny).
    """
    widths = (high - low)[np.isfinite(high - low)]
    width = float(np.median(widths)) if widths.size else 0.0
    finite = np.abs(means[np.isfinite(means)])
    peak = float(finite.max()) if finite.size else 0.0
    digit = 10.0 ** (math.floor(math.log10(peak)) - 2) if peak > 0 else 0.0
    return max(width, digit)


def _colour_range(grid: np.ndarray, resolution: float) -> tuple[float, float, bool]:
    """``(vmin, vmax, resolved)``: the colour scale of one heat-map panel.

    The scale spans the cells' means, widened symmetrically to at least
    ``resolution`` (:func:`_resolution`): a panel whose means differ by less than
    that (``resolved`` False) is drawn in one colour (:func:`_heatmap_figure`), so
    that the colours never show a difference the intervals or the printed values deny.
    """
    finite = grid[np.isfinite(grid)]
    if not finite.size:
        return 0.0, 1.0, False
    lo, hi = float(finite.min()), float(finite.max())
    resolved = (hi - lo) >= resolution and hi > lo
    if not resolved:
        mid, half = 0.5 * (lo + hi), 0.5 * max(resolution, hi - lo, abs(hi) * 1e-12, 1e-300)
        lo, hi = mid - half, mid + half
    return lo, hi, resolved


def _heatmap_figure(summary, keys: list[str], cols: list[str]):
    """The heat maps of a two-key grid, one panel per metric column (a bare Figure).

    Each panel has its own colour scale (the columns differ in unit), labelled with
    the span of the means it shows; a panel whose means differ by less than the
    resolution (:func:`_resolution`) is drawn in one colour and says so.
    """
    from matplotlib.figure import Figure

    kx, ky = keys[1], keys[0]
    xs = list(dict.fromkeys(summary[kx]))
    ys = list(dict.fromkeys(summary[ky]))
    fig = Figure(figsize=(5.2 * len(cols), 4.6), layout="constrained")
    for j, col in enumerate(cols):
        ax = fig.add_subplot(1, len(cols), j + 1)
        s = summary[summary["metric"] == col]
        grid = np.full((len(ys), len(xs)), np.nan)
        notes = {}
        for _, r in s.iterrows():
            a, b = ys.index(r[ky]), xs.index(r[kx])
            grid[a, b] = r["mean"]
            notes[a, b] = (f"{r['mean']:.3g}\n[{r['ci95_low']:.3g}, {r['ci95_high']:.3g}]"
                           + (f"\nfail {100 * r['failure_rate']:.0f} %"
                              if r["failure_rate"] > 0 else ""))
        resolution = _resolution(s["mean"].to_numpy(float), s["ci95_low"].to_numpy(float),
                                 s["ci95_high"].to_numpy(float))
        vmin, vmax, resolved = _colour_range(grid, resolution)
        middle = 0.5 * (vmin + vmax)
        # Unresolved: every cell the same colour (the annotations keep the numbers).
        shown = grid if resolved else np.where(np.isfinite(grid), middle, np.nan)
        im = ax.imshow(shown, origin="lower", aspect="auto", cmap="viridis",
                       vmin=vmin, vmax=vmax)
        for (a, b), text in notes.items():
            v = grid[a, b]
            light = math.isfinite(v) and v < middle and resolved
            ax.text(b, a, text, ha="center", va="center", fontsize=7,
                    color="white" if light else "black")
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        ax.set_yticks(range(len(ys)), [str(y) for y in ys])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        finite = grid[np.isfinite(grid)]
        span = float(finite.max() - finite.min()) if finite.size else math.nan
        verdict = ("" if resolved else
                   f"\nno resolved difference: span {span:.2g} < resolution {resolution:.2g}")
        ax.set_title(f"{col}: mean [95 % CI]{verdict}", fontsize=9)
        bar = fig.colorbar(im, ax=ax)
        bar.set_label(f"mean; means span {span:.3g}" if resolved else
                      f"mean; one colour within {resolution:.2g}", fontsize=8)
    return fig


def _heatmaps(summary, keys: list[str], cols: list[str], folder: Path) -> list[Path]:
    path = folder / f"heatmap-{_base(cols)}.png"
    _save(_heatmap_figure(summary, keys, cols), path)
    return [path]


def _base(cols: list[str]) -> str:
    return cols[0].rsplit("_", 2)[0] if len(cols) > 1 else cols[0]


def _lines(summary, key: str, cols: list[str], folder: Path) -> list[Path]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2 * len(cols), 4.0), layout="constrained")
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool)
                  for v in summary[key])
    for j, col in enumerate(cols):
        ax = fig.add_subplot(1, len(cols), j + 1)
        s = summary[summary["metric"] == col]
        x = s[key].to_numpy(dtype=float) if numeric else np.arange(len(s))
        order = np.argsort(x)
        x = x[order]
        v = {name: s[name].to_numpy(dtype=float)[order]
             for name in ("q05", "q95", "ci95_low", "ci95_high", "mean")}
        ax.fill_between(x, v["q05"], v["q95"], alpha=0.15, label="5-95 % of runs")
        ax.fill_between(x, v["ci95_low"], v["ci95_high"], alpha=0.4,
                        label="95 % CI of the mean")
        ax.plot(x, v["mean"], "o-", label="mean")
        if not numeric:
            ax.set_xticks(x, [str(v) for v in s[key].to_numpy()[order]])
        ax.set_xlabel(key)
        ax.set_ylabel(col)
        ax.legend(fontsize=7)
    path = folder / f"lines-{_base(cols)}.png"
    _save(fig, path)
    return [path]


def _histograms(df, cols: list[str], folder: Path) -> list[Path]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2 * len(cols), 3.8), layout="constrained")
    for j, col in enumerate(cols):
        ax = fig.add_subplot(1, len(cols), j + 1)
        x = df[col].to_numpy(dtype=float)
        x = x[np.isfinite(x)]
        ax.hist(x, bins=max(5, min(50, int(np.sqrt(max(x.size, 1))))))
        ax.set_xlabel(col)
        ax.set_ylabel("runs")
    path = folder / f"hist-{_base(cols)}.png"
    _save(fig, path)
    return [path]


def report(out: str | Path, metrics: list[str] | None = None) -> dict[str, Any]:
    """Write ``DIR/report/``: ``summary.csv``, ``summary.md`` and the figures.

    Parameters
    ----------
    out : str or path
        A finished sweep's folder.
    metrics : list of str, optional
        Metrics to draw (base names such as ``rms_e``, or columns); default ``rms_e``.

    Returns
    -------
    dict
        ``summary`` (the DataFrame of :func:`summarize`), ``markdown`` and
        ``files`` (paths written).
    """
    from shiptrack.studies.sweep import load

    df = load(out)
    manifest = df.attrs["manifest"]
    e = manifest["expanded"]
    varied = e["varied"]
    cols = _metric_columns(df, manifest)
    draw = _pick(cols, metrics)
    summary = summarize(df)
    folder = Path(out) / "report"
    folder.mkdir(exist_ok=True)
    files = [folder / "summary.csv", folder / "summary.md"]
    atomic_write(files[0], lambda tmp: summary.to_csv(tmp, index=False))
    text = (f"# Sweep report: {Path(e['base']).name}\n\n{len(df)} runs, "
            f"{summary['point'].nunique()} points x {e['seeds']} seeds; failure rate "
            f"{100 * float((df['status'] != 'ok').mean()):.1f} %.  Bootstrap 95 % "
            f"intervals of the mean ({N_BOOT} resamples).\n\n"
            + _markdown(summary, varied, draw))
    atomic_write(files[1], lambda tmp: tmp.write_text(text))
    grid_keys = [k for k in varied if e["sections"][k] == "grid"]
    random_keys = [k for k in varied if e["sections"][k] == "random"]
    by_axis = [draw[i:i + 3] for i in range(0, len(draw), 3)] if len(draw) % 3 == 0 else [draw]
    for group in by_axis:
        if not random_keys and len(grid_keys) == 2:
            files += _heatmaps(summary, grid_keys, group, folder)
        elif not random_keys and len(grid_keys) == 1:
            files += _lines(summary, grid_keys[0], group, folder)
        if random_keys or not grid_keys:
            files += _histograms(df, group, folder)
    return {"summary": summary, "markdown": text, "files": files}
