"""Sweeps (issue 11): expansion, bad specs, kill -9 and resume, load(), the report.

The sweeps here are small (short runs, a few dozen at most) so that each takes seconds
once the compiled sampled loop is in numba's cache.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import shiptrack.sweep as sweep
from shiptrack.cli import main
from shiptrack.io.scenario import load_scenario
from shiptrack.io.schema import ScenarioError
from shiptrack.seeds import derive_key_seeds
from shiptrack.sim.engine import simulate
from shiptrack.sim.metrics import evaluate

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "sweeps.md"

SMALL = """
base = "realistic-monohull"
seeds = 3
metrics = ["rms_e", "iae", "peak_tau"]
[set]
"simulation.t_final" = 4.0
"report.transient" = 1.0
[grid]
"controller.k2" = [-1.5, -3.0]
"gnss.noise_std" = [0.05, 0.5]
"""


def _spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------- expansion


def test_grid_expansion_is_deterministic_and_complete(tmp_path):
    a = sweep.expand(_spec(tmp_path, SMALL))
    b = sweep.expand(_spec(tmp_path, SMALL, "again.toml"))
    assert a.hash == b.hash
    assert a.runs() == b.runs()
    assert a.n_runs == 2 * 2 * 3 and a.varied == ["controller.k2", "gnss.noise_std"]
    assert a.points == [[-1.5, 0.05], [-1.5, 0.5], [-3.0, 0.05], [-3.0, 0.5]]
    runs = a.runs()
    assert [r.run_id for r in runs] == list(range(12))
    assert [(r.point, r.seed_index) for r in runs[:4]] == [(0, 0), (0, 1), (0, 2), (1, 0)]


def test_seeds_are_derived_per_key_by_the_project_derivation(tmp_path):
    s = sweep.expand(_spec(tmp_path, SMALL))
    keys = s.seed_keys[0]
    # realistic-monohull: GNSS, compass, wind and waves are random blocks.
    assert set(keys) == {"gnss.seed", "compass.seed", "wind.seed", "waves.seed"}
    derived = derive_key_seeds(0, 3, keys)
    for r in s.runs():
        for k in keys:
            assert r.overrides[k] == int(derived[k][r.seed_index])
    # Common random numbers: seed index s has the same seeds at every point.
    runs = s.runs()
    assert {k: runs[0].overrides[k] for k in keys} == {k: runs[3].overrides[k] for k in keys}
    # The sweep seed changes them; a key the spec sets is not derived.
    other = sweep.expand(_spec(tmp_path, "seed = 5\n" + SMALL.replace(
        '[set]\n', '[set]\n"gnss.seed" = 9\n')))
    assert "gnss.seed" not in other.seed_keys[0]
    assert all(r.overrides["gnss.seed"] == 9 for r in other.runs())
    assert other.runs()[0].overrides["waves.seed"] != runs[0].overrides["waves.seed"]


def test_nested_tables_and_quoted_dotted_keys_are_the_same_spec(tmp_path):
    quoted = sweep.expand(_spec(tmp_path, SMALL))
    nested = sweep.expand(_spec(tmp_path, SMALL.replace(
        '[grid]\n"controller.k2" = [-1.5, -3.0]\n"gnss.noise_std" = [0.05, 0.5]\n',
        '[grid.controller]\nk2 = [-1.5, -3.0]\n[grid.gnss]\nnoise_std = [0.05, 0.5]\n'),
        "nested.toml"))
    assert nested.hash == quoted.hash


RANDOM = """
base = "realistic-monohull"
seeds = 2
[set]
"simulation.t_final" = 2.0
[grid]
"controller.rate" = [10.0, 20.0]
[random]
samples = 5
seed = 3
"controller.k2" = { distribution = "uniform", low = -10.0, high = -1.5 }
[random."gnss.noise_std"]
distribution = "log-uniform"
low = 0.01
high = 1.0
[random.controller.singular_policy]
distribution = "choice"
values = ["clip", "stop"]
[random.waves.hs]
distribution = "normal"
mean = 1.5
std = 0.2
"""


def test_random_expansion_is_deterministic_and_in_range(tmp_path):
    a = sweep.expand(_spec(tmp_path, RANDOM))
    b = sweep.expand(_spec(tmp_path, RANDOM, "b.toml"))
    assert a.runs() == b.runs() and a.hash == b.hash
    assert a.varied == ["controller.rate", "controller.k2", "gnss.noise_std",
                        "controller.singular_policy", "waves.hs"]
    assert len(a.points) == 2 * 5 and a.n_runs == 20
    k2 = np.array([p[1] for p in a.points])
    noise = np.array([p[2] for p in a.points])
    assert np.all((k2 >= -10.0) & (k2 < -1.5)) and np.all((noise >= 0.01) & (noise < 1.0))
    assert {p[3] for p in a.points} <= {"clip", "stop"}
    # Every grid point gets the same random samples.
    assert [p[1:] for p in a.points[:5]] == [p[1:] for p in a.points[5:]]
    # Another random seed draws other samples.
    c = sweep.expand(_spec(tmp_path, RANDOM.replace("seed = 3", "seed = 4"), "c.toml"))
    assert c.points != a.points


BAD = {
    "empty grid": ('base = "realistic-monohull"\n[grid]\n', "grid"),
    "empty list": ('base = "realistic-monohull"\n[grid]\n"controller.k2" = []\n',
                   "grid.controller.k2"),
    "unknown key": ('base = "realistic-monohull"\n[grid]\n"controller.k3" = [1.0]\n',
                    "grid.controller.k3"),
    "unknown nested key": ('base = "realistic-monohull"\n[grid.gnss]\nnoise = [1.0]\n',
                           "grid.gnss.noise"),
    "bad value": ('base = "realistic-monohull"\n[grid]\n"gnss.noise_std" = [0.1, -1.0]\n',
                  "grid.gnss.noise_std"),
    "not a list": ('base = "realistic-monohull"\n[grid]\n"controller.k2" = -1.5\n',
                   "grid.controller.k2"),
    "unknown distribution": ('base = "realistic-monohull"\n[random]\nsamples = 2\n'
                             '"controller.k2" = {distribution = "gamma", low = 1, high = 2}\n',
                             "random.controller.k2.distribution"),
    "low >= high": ('base = "realistic-monohull"\n[random]\nsamples = 2\n'
                    '"controller.k2" = {distribution = "uniform", low = -1, high = -2}\n',
                    "random.controller.k2"),
    "missing parameter": ('base = "realistic-monohull"\n[random]\nsamples = 2\n'
                          '"controller.k2" = {distribution = "normal", mean = -2}\n',
                          "random.controller.k2"),
    "log of <= 0": ('base = "realistic-monohull"\n[random]\nsamples = 2\n'
                    '"gnss.noise_std" = {distribution = "log-uniform", low = 0, high = 1}\n',
                    "random.gnss.noise_std.low"),
    "no samples": ('base = "realistic-monohull"\n[random]\n'
                   '"controller.k2" = {distribution = "uniform", low = -3, high = -2}\n',
                   "random.samples"),
    "unknown spec key": ('base = "realistic-monohull"\nseedz = 3\n', "seedz"),
    "bad seeds": ('base = "realistic-monohull"\nseeds = 0\n', "seeds"),
    "no base": ('seeds = 2\n', "base"),
    "unknown base": ('base = "no-such-scenario"\n', "base"),
    "unknown metric": ('base = "realistic-monohull"\nmetrics = ["rmse"]\n', "metrics"),
    "key twice": ('base = "realistic-monohull"\n[set]\n"controller.k2" = -2.0\n[grid]\n'
                  '"controller.k2" = [-1.5]\n', "set.controller.k2"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_spec_exits_2_naming_the_key(case, tmp_path, capsys):
    text, key = BAD[case]
    spec = _spec(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"shiptrack: error: {key}:"), err
    assert not (out / "manifest.json").exists()


def test_bad_workers_exit_2(tmp_path, capsys):
    spec = _spec(tmp_path, SMALL)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


# ----------------------------------------------------------------------------- running


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The SMALL sweep, run once with one local worker."""
    folder = tmp_path_factory.mktemp("small")
    spec = _spec(folder, SMALL)
    done = sweep.run(spec, folder / "out", workers=1)
    return spec, folder / "out", done


def test_load_one_row_per_run_with_keys_seeds_status_and_metrics(small):
    spec, out, done = small
    assert done["ran"] == 12 and done["skipped"] == 0
    df = sweep.load(out)
    assert isinstance(df, pd.DataFrame) and len(df) == 12
    assert list(df["run_id"]) == list(range(12))
    for col in ("point", "seed_index", "controller.k2", "gnss.noise_std", "gnss.seed",
                "waves.seed", "status", "t_end_s", "rms_e_x_m", "iae_psi_rad_s",
                "peak_tau_u_N", "overrides"):
        assert col in df.columns, col
    assert "ise_x_m2_s" not in df.columns  # only the metrics asked for
    assert set(df["status"]) == {"ok"}
    assert df["controller.k2"].dtype == np.float64
    assert np.all(np.isfinite(df["rms_e_x_m"]))


def test_a_row_is_repeated_alone_by_its_overrides(small):
    spec, out, _ = small
    df = sweep.load(out)
    row = df.iloc[7]
    over = json.loads(row["overrides"])
    alone = evaluate(simulate(load_scenario("realistic-monohull", over)), ["rms_e", "iae"])
    for col, v in alone.items():
        assert row[col] == pytest.approx(v, rel=1e-12, abs=1e-12), col
    cmd = sweep.rerun_command(row, "realistic-monohull")
    assert cmd.startswith("shiptrack run realistic-monohull --set ")
    assert f"--set gnss.seed={over['gnss.seed']}" in cmd


def test_rerun_without_resume_refuses_and_resume_does_nothing(small, tmp_path, capsys):
    spec, out, _ = small
    before = {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()}
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    done = sweep.run(spec, out, resume=True)
    assert done["ran"] == 0 and done["skipped"] == 12
    assert {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()} == before
    # Another spec into the same folder: refused, even with --resume.
    other = _spec(tmp_path, SMALL.replace("seeds = 3", "seeds = 4"))
    assert main(["sweep", str(other), "--out", str(out), "--resume"]) == 2
    assert "another sweep" in capsys.readouterr().err


def test_report_statistics_and_heat_map(small, capsys):
    _, out, _ = small
    assert main(["sweep-report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| controller.k2 | gnss.noise_std |" in text and "95 % CI" in text
    folder = out / "report"
    assert (folder / "heatmap-rms_e.png").stat().st_size > 10_000
    summary = pd.read_csv(folder / "summary.csv")
    assert len(summary) == 4 * 9  # 4 points x (rms_e, iae, peak_tau) x 3 axes
    df = sweep.load(out)
    g = df[df["point"] == 2]["rms_e_x_m"]
    row = summary[(summary["point"] == 2) & (summary["metric"] == "rms_e_x_m")].iloc[0]
    assert row["mean"] == pytest.approx(g.mean()) and row["std"] == pytest.approx(g.std())
    assert row["ci95_low"] <= row["mean"] <= row["ci95_high"]
    assert row["q05"] <= row["q50"] <= row["q95"] and row["failure_rate"] == 0


def test_failed_runs_are_rows_with_their_status(tmp_path):
    # 0.5 m noise at k2 = -1e4 drives the filter to its singularity at once
    # (docs/robustness.md): "clip" holds it off and runs on, "stop" ends the run.
    spec = _spec(tmp_path, """
base = "realistic-monohull"
seeds = 2
metrics = ["rms_e"]
[set]
"simulation.t_final" = 3.0
"gnss.noise_std" = 0.5
"controller.k2" = -10000.0
[grid]
"controller.singular_policy" = ["clip", "stop"]
""")
    sweep.run(spec, tmp_path / "out", workers=1)
    df = sweep.load(tmp_path / "out")
    assert len(df) == 4
    bad = df[df["controller.singular_policy"] == "stop"]
    assert set(bad["status"]) == {"filter_singular"} and all(bad["t_end_s"] < 3.0)
    assert all(bad["message"].str.len() > 0)
    assert set(df[df["controller.singular_policy"] == "clip"]["status"]) == {"ok"}
    assert main(["sweep-report", str(tmp_path / "out")]) == 0
    summary = pd.read_csv(tmp_path / "out" / "report" / "summary.csv")
    assert set(summary["failure_rate"]) == {0.0, 1.0}
    assert (tmp_path / "out" / "report" / "lines-rms_e.png").exists()


def test_random_sweep_report_draws_histograms_and_timeseries_read_back(tmp_path):
    import xarray as xr

    spec = _spec(tmp_path, """
base = "realistic-monohull"
seeds = 1
metrics = ["rms_e"]
timeseries = true
[set]
"simulation.t_final" = 2.0
"report.transient" = 0.0
[random]
samples = 4
"controller.k2" = { distribution = "uniform", low = -3.0, high = -1.5 }
""")
    sweep.run(spec, tmp_path / "out", workers=1)
    rep = sweep.report(tmp_path / "out")
    assert any(p.name == "hist-rms_e.png" for p in rep["files"])
    ds = sweep.load_timeseries(tmp_path / "out")
    assert isinstance(ds, xr.Dataset) and list(ds["run"].values) == [0, 1, 2, 3]
    assert ds["e"].attrs["units"] == "m, m, rad" and ds["t"].attrs["units"] == "s"
    assert ds["tau"].dims == ("run", "sample", "axis")
    df = sweep.load(tmp_path / "out")
    e = ds["e"].sel(run=2).values
    t = ds["t"].sel(run=2).values
    late = t >= 0.0
    assert np.sqrt(np.mean(e[late, 0] ** 2)) == pytest.approx(df.loc[2, "rms_e_x_m"], rel=1e-9)


def test_continuous_loop_sweep(tmp_path):
    spec = _spec(tmp_path, """
base = "paper-fig2"
seeds = 2
metrics = ["rms_e", "iae"]
[set]
"simulation.t_final" = 1.0
[grid]
"controller.k2" = [-3e6, -1e6]
""")
    s = sweep.expand(spec)
    assert s.seed_keys[0] == ["disturbance.seed"]
    sweep.run(spec, tmp_path / "out", workers=1)
    df = sweep.load(tmp_path / "out")
    assert len(df) == 4 and set(df["status"]) == {"ok"}
    over = json.loads(df.iloc[3]["overrides"])
    alone = evaluate(simulate(load_scenario("paper-fig2", over)), ["iae"])
    assert df.iloc[3]["iae_x_m_s"] == pytest.approx(alone["iae_x_m_s"], rel=1e-9)


def test_docs_examples_expand_and_the_runnable_one_runs(tmp_path):
    blocks = re.findall(r"```toml\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) >= 4
    for block in blocks:
        sweep.expand(tomllib.loads(block))  # every documented spec is valid
    example = next(b for b in blocks if b.startswith("# example"))
    spec = _spec(tmp_path, example, "example.toml")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "ex"), "--workers", "1"]) == 0
    assert len(sweep.load(tmp_path / "ex")) == 12
    assert main(["sweep-report", str(tmp_path / "ex")]) == 0
    assert (tmp_path / "ex" / "report" / "heatmap-rms_e.png").exists()


# ----------------------------------------------------------------------------- kill -9


KILL = """
base = "realistic-monohull"
seeds = 6
chunk = 1
metrics = ["rms_e", "iae"]
[set]
"simulation.t_final" = 40.0
"report.transient" = 5.0
[grid]
"controller.k2" = [-1.5, -3.0]
"gnss.noise_std" = [0.05, 0.5]
"""


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (Linux /proc)."""
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = (task / "children").read_text().split()
            except OSError:
                continue
            for k in map(int, kids):
                if k not in out:
                    out.add(k)
                    todo.append(k)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PDEATHSIG")
def test_sigkill_mid_sweep_then_resume_loses_and_repeats_nothing(tmp_path):
    spec = _spec(tmp_path, KILL)
    total = sweep.expand(spec).n_runs
    out = tmp_path / "killed"
    env = {**os.environ, "SHIPTRACK_PROGRESS": "never"}
    proc = subprocess.Popen([sys.executable, "-m", "shiptrack", "sweep", str(spec), "--out",
                             str(out), "--workers", "2"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    parts = out / "parts"
    deadline = time.monotonic() + 300
    workers: set[int] = set()
    while time.monotonic() < deadline:
        workers |= _children(proc.pid)
        n = len(list(parts.glob("part-*.parquet"))) if parts.is_dir() else 0
        if n >= 3:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    workers |= _children(proc.pid)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    committed = {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")}
    assert 3 <= len(committed) < total, "the kill must land mid-sweep"
    # The workers die with the sweep (PR_SET_PDEATHSIG), kill -9 included.
    assert workers
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)
    partial = sweep.load(out, partial=True)
    assert len(partial) == len(committed) and partial.attrs["missing"] == total - len(committed)
    with pytest.raises(ScenarioError, match="unfinished"):
        sweep.load(out)

    done = sweep.run(spec, out, resume=True, workers=2)
    assert done["skipped"] == len(committed) and done["ran"] == total - len(committed)
    # No committed part was rewritten.
    after = {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")}
    assert {k: after[k] for k in committed} == committed and len(after) == total
    assert not list(parts.glob(".*"))  # no temporary left

    clean = tmp_path / "clean"
    sweep.run(spec, clean, workers=1)
    a, b = sweep.load(out), sweep.load(clean)
    assert len(a) == total and a["run_id"].is_unique
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def _grid_summary(means, half_width):
    """A summary of a 2 x 2 grid over keys a and b, one metric column."""
    rows = []
    for point, (a, b) in enumerate([(1, 10), (1, 20), (2, 10), (2, 20)]):
        m = means[point]
        rows.append({"point": point, "a": a, "b": b, "metric": "rms_e_psi_rad", "runs": 3,
                     "n": 3, "mean": m, "ci95_low": m - half_width, "ci95_high": m + half_width,
                     "failure_rate": 0.0})
    return pd.DataFrame(rows)


def test_heat_map_colours_show_only_resolved_differences():
    """A panel whose means differ by less than their intervals (or printed digits) is one
    colour and says so; a resolved one spans its means and states the span."""
    from shiptrack.studies import sweep_report as sr

    # Issue 23: psi means 0.1172-0.1175 rad, all printed "0.117" (3 digits).
    flat = sr._heatmap_figure(_grid_summary([0.1172, 0.1173, 0.1174, 0.1175], 1e-5),
                              ["a", "b"], ["rms_e_psi_rad"])
    ax = flat.axes[0]
    norm = ax.images[0].norm
    assert norm.vmax - norm.vmin == pytest.approx(1e-3)  # one unit of the 3rd digit
    assert (norm.vmin + norm.vmax) / 2 == pytest.approx(0.11735)
    assert np.ptp(norm(ax.images[0].get_array())) == 0.0  # one colour
    texts = [t.get_text().split("\n")[0] for t in ax.texts]
    assert sorted(texts) == ["0.117"] * 4  # the numbers stay, as printed
    assert "no resolved difference: span 0.0003 < resolution 0.001" in ax.get_title()
    # The intervals wider than the span: not resolved either, the scale spans the width.
    wide = sr._heatmap_figure(_grid_summary([1.0, 1.5, 2.0, 2.5], 2.0), ["a", "b"],
                              ["rms_e_psi_rad"])
    norm = wide.axes[0].images[0].norm
    assert norm.vmax - norm.vmin == pytest.approx(4.0)
    assert "no resolved difference" in wide.axes[0].get_title()
    # Resolved: the scale spans the means exactly, the colour bar states the span.
    sharp = sr._heatmap_figure(_grid_summary([1.0, 1.5, 2.0, 2.5], 0.01), ["a", "b"],
                               ["rms_e_psi_rad"])
    ax = sharp.axes[0]
    norm = ax.images[0].norm
    assert (norm.vmin, norm.vmax) == pytest.approx((1.0, 2.5))
    assert "no resolved" not in ax.get_title()
    bar = sharp.axes[1]
    assert bar.get_ylabel() == "mean; means span 1.5"


def _doc_script() -> str:
    """The Python block of docs/sweeps.md's introduction (the first python block)."""
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)[0]


def _run_script(folder: Path, script: str) -> subprocess.CompletedProcess:
    example = next(b for b in re.findall(r"```toml\n(.*?)```", DOC.read_text(), re.S)
                   if b.startswith("# example"))
    (folder / "spec.toml").write_text(example)
    (folder / "sweep_example.py").write_text(script)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.run([sys.executable, "sweep_example.py"], cwd=folder, env=env,
                          capture_output=True, text=True, timeout=600)


def test_docs_python_example_runs_as_a_script_and_without_the_guard_says_why(tmp_path):
    """docs/sweeps.md's script, as given, with the spec it names; unguarded: the cause."""
    script = _doc_script()
    assert 'if __name__ == "__main__":' in script and "spec.toml" in script
    assert "of the issue" not in DOC.read_text()
    good = tmp_path / "good"
    good.mkdir()
    done = _run_script(good, script)
    assert done.returncode == 0, done.stderr
    assert "controller.k2" in done.stdout and "gnss.noise_std" in done.stdout
    assert len(sweep.load(good / "out" / "sweep")) == 12
    # The same lines without the guard: the workers import the script and would sweep
    # again; they stop naming the guard, not a folder "written by another run".
    body = script.split('if __name__ == "__main__":\n', 1)
    unguarded = body[0] + "".join(line[4:] + "\n" for line in body[1].splitlines())
    bad = tmp_path / "bad"
    bad.mkdir()
    failed = _run_script(bad, unguarded)
    assert failed.returncode != 0
    assert 'if __name__ == "__main__":' in failed.stderr
    assert "being written by another" not in failed.stderr
