"""Outputs a new user gets (issue 9): units in the files, provenance, one vocabulary,
short reprs, progress, Ctrl-C, and output folders that are never silently overwritten."""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import shiptrack
from shiptrack import cli
from shiptrack.io.output import LOCK, MARKER, SUMMARY, atomic_write, lock_folder
from shiptrack.sim import labelled, signals

SHORT = {"simulation.t_final": 5.0}


@pytest.fixture(scope="module")
def continuous():
    return shiptrack.simulate(shiptrack.load_scenario("paper-fig1", SHORT))


@pytest.fixture(scope="module")
def sampled():
    return shiptrack.simulate(shiptrack.load_scenario("realistic-monohull", {
        "simulation.t_final": 20.0, "simulation.engine": "fast"}))


def _run(args: list[str], capsys) -> tuple[int, str, str]:
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


# -- one vocabulary -------------------------------------------------------------------

def test_both_loops_use_one_vocabulary_with_the_same_units(continuous, sampled):
    c, s = continuous.columns(), sampled.columns()
    assert set(c) <= set(signals.SIGNALS) and set(s) <= set(signals.SIGNALS)
    shared = set(c) & set(s)
    # The pose, velocity, reference, error, filter variable, applied and environmental
    # forces are named alike in both loops.
    for name in ("t", "x", "psi", "r", "x_d", "e_psi", "theta_x", "tau_u", "tau_r",
                 "tau_env_u", "tau_env_r"):
        assert name in shared, name
    assert continuous.units["tau_r"] == sampled.units["tau_r"] == "N m"
    for name in set(c) - shared:
        assert signals.SIGNALS[name].loops == {"continuous"}, name
    for name in set(s) - shared:
        assert signals.SIGNALS[name].loops == {"sampled"}, name
        assert "sampled loop only" in signals.SIGNALS[name].long_name


def test_no_column_is_all_nan_and_r_meas_only_with_a_gyro(sampled):
    """realistic-monohull has no gyro: its r_meas column was NaN in every row."""
    assert "gyro" not in sampled.stats["sensors"]
    cols = sampled.columns()
    assert "r_meas" not in cols
    for name, values in cols.items():
        assert not np.all(np.isnan(values)), name
    from dataclasses import replace

    from shiptrack.world.sensors import YawRateGyro

    base = shiptrack.load_scenario("realistic-monohull", {
        "simulation.t_final": 5.0, "simulation.engine": "fast"})
    sensors = replace(base.sampled.sensors, gyro=YawRateGyro(noise_std=0.001, seed=6))
    with_gyro = shiptrack.simulate(replace(base, sampled=replace(base.sampled, sensors=sensors)))
    assert "r_meas" in with_gyro.columns()
    assert np.isfinite(with_gyro.columns()["r_meas"]).any()


def test_to_pandas_is_indexed_by_time(continuous):
    df = continuous.to_pandas()
    assert df.index.name == "t"
    np.testing.assert_array_equal(df.index.to_numpy(), continuous.t)
    np.testing.assert_array_equal(df["e_x"].to_numpy(), continuous.e[:, 0])
    assert df.attrs["units"]["t"] == "s" and df.attrs["units"]["tau_r"] == "N m"
    assert df.attrs["engine"] == labelled.engine_label(continuous)


# -- NetCDF and provenance ------------------------------------------------------------

def test_netcdf_has_units_on_every_variable_and_reads_back(tmp_path, sampled):
    path = tmp_path / "run.nc"
    labelled.write_netcdf(sampled, path)
    ds = xr.open_dataset(path)
    assert set(ds.data_vars) == set(sampled.columns()) - {"t"}
    for name in [*ds.data_vars, "t"]:
        assert ds[name].attrs["units"] == signals.SIGNALS[name].units, name
        assert ds[name].attrs["long_name"], name
    np.testing.assert_array_equal(ds["t"].to_numpy(), sampled.t)
    np.testing.assert_array_equal(ds["x_meas"].to_numpy(), sampled.position_measured[:, 0])
    ref = sampled.to_xarray()
    for key in ("status", "engine", "shiptrack_version", "numba_version", "scenario"):
        assert ds.attrs[key] == ref.attrs[key], key
    assert json.loads(ds.attrs["scenario"])["gnss.noise_std"] == sampled.scenario.config[
        "gnss.noise_std"]
    ds.close()


def test_summary_and_netcdf_carry_the_provenance(tmp_path, capsys):
    code, _, _ = _run(["run", "paper-fig1", "--set", "simulation.t_final=2", "--no-figures",
                       "--out", str(tmp_path / "r")], capsys)
    assert code == 0
    summary = json.loads((tmp_path / "r" / SUMMARY).read_text())
    prov = summary["provenance"]
    assert prov["shiptrack_version"] == metadata.version("shiptrack") == shiptrack.__version__
    for dep in ("numpy", "scipy", "numba"):
        assert prov["dependencies"][dep] == metadata.version(dep)
    stamp = dt.datetime.fromisoformat(prov["created_utc"])
    assert stamp.utcoffset() == dt.timedelta(0)
    assert abs((dt.datetime.now(dt.UTC) - stamp).total_seconds()) < 600
    assert prov["engine"] == summary["engine"]
    assert summary["scenario"]["controller.k2"] == -3e6
    ds = xr.open_dataset(tmp_path / "r" / "timeseries.nc")
    assert ds.attrs["created_utc"] == prov["created_utc"]
    assert ds.attrs["shiptrack_version"] == prov["shiptrack_version"]
    assert ds.attrs["engine"] == summary["engine"]
    ds.close()


def test_version_has_one_source():
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert f'version = "{shiptrack.__version__}"' in text
    init = Path(shiptrack.__file__).read_text()
    assert shiptrack.__version__ not in init  # read from the metadata, not repeated


# -- reprs ----------------------------------------------------------------------------

def test_repr_is_short_and_html_summarises(continuous, sampled):
    for result in (continuous, sampled):
        text = repr(result)
        assert len(text) < 400, len(text)
        assert "status='ok'" in text and "engine=" in text
        page = result._repr_html_()
        assert "<table>" in page and "ok" in page and labelled.engine_label(result) in page


def test_sampled_engine_line_and_plant_label(tmp_path, capsys):
    code, out, _ = _run(["run", "realistic-monohull", "--set", "simulation.t_final=5",
                         "--set", 'simulation.engine="fast"', "--no-figures",
                         "--out", str(tmp_path / "s")], capsys)
    assert code == 0
    assert "engine: compiled sampled-data loop (DOP853 between ticks)" in out
    assert "?" not in out
    summary = json.loads((tmp_path / "s" / SUMMARY).read_text())
    assert summary["solver"]["plant"] == "monohull-32m"  # no "(scaled)" with factors of 1
    scaled = shiptrack.load_scenario("realistic-monohull", {"model_error.m_scale": 1.2})
    assert scaled.sampled.plant.name.endswith("(scaled)")


# -- output folders ---------------------------------------------------------------------

def test_default_out_is_named_after_the_file_and_refuses_foreign_folders(
        tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = shiptrack.io.scenario.builtin_text("paper-fig1")
    Path("mine.toml").write_text(text.replace("t_final = 60.0", "t_final = 1.0"))
    assert _run(["run", "mine.toml", "--no-figures"], capsys)[0] == 0
    assert (tmp_path / "out" / "mine" / SUMMARY).exists()
    marker = json.loads((tmp_path / "out" / "mine" / MARKER).read_text())
    assert marker["source"] == str((tmp_path / "mine.toml").resolve())
    # The same file again overwrites its own folder.
    assert _run(["run", "mine.toml", "--no-figures"], capsys)[0] == 0
    # A different file with the same stem, elsewhere, is refused.
    Path("other").mkdir()
    Path("other/mine.toml").write_text(Path("mine.toml").read_text())
    code, _, err = _run(["run", "other/mine.toml", "--no-figures", "--out", "out/mine"], capsys)
    assert code == 2 and "--out" in err and "--force" in err
    # A folder shiptrack did not write is refused, and --force overrides.
    Path("foreign").mkdir()
    Path("foreign/notes.txt").write_text("mine")
    code, _, err = _run(["run", "mine.toml", "--no-figures", "--out", "foreign"], capsys)
    assert code == 2 and "not written by 'shiptrack run'" in err
    assert _run(["run", "mine.toml", "--no-figures", "--out", "foreign", "--force"],
                capsys)[0] == 0
    assert Path("foreign/notes.txt").read_text() == "mine"  # --force never deletes


def test_unwritable_out_fails_before_simulating(tmp_path, capsys, monkeypatch):
    import shiptrack.sim.engine as engine

    def boom(*a, **k):
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(engine, "simulate", boom)
    (tmp_path / "file").write_text("")
    code, _, err = _run(["run", "paper-fig1", "--out", str(tmp_path / "file" / "sub")], capsys)
    # An I/O failure: exit 3 (README), one line naming the path and --out.
    assert code == 3 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert f"{tmp_path / 'file' / 'sub'}: --out: cannot write there: Not a directory" in err
    # A folder it may not write (permission; root ignores chmod, so the probe is refused).
    import errno

    real = Path.write_bytes

    def refuse(self, data):
        if self.name.startswith(".write-test-"):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", refuse)
    code, _, err = _run(["run", "paper-fig1", "--out", str(tmp_path / "ro")], capsys)
    assert code == 3 and "--out: cannot write there: Permission denied" in err


def test_quiet_prints_nothing_and_help_on_every_subcommand(tmp_path, capsys):
    code, out, err = _run(["-q", "run", "paper-fig1", "--set", "simulation.t_final=1",
                           "--no-figures", "--out", str(tmp_path / "q")], capsys)
    assert code == 0 and out == "" and err == ""
    code, out, _ = _run(["run", "paper-fig1", "-v", "--set", "simulation.t_final=1",
                         "--no-figures", "--out", str(tmp_path / "q")], capsys)
    assert code == 0 and "engine:" in out
    for sub in ("run", "compile", "scenarios", "show", "bench", "robustness"):
        with pytest.raises(SystemExit):
            cli.main([sub, "--help"])
        text = capsys.readouterr().out
        description = text.split("\n\n")[1]
        assert len(description) > 20 and not description.startswith("positional"), sub
    with pytest.raises(SystemExit):
        cli.main(["robustness", "--help"])
    assert "--out FILE writes them" in capsys.readouterr().out


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")

    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, fail)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


# -- progress and Ctrl-C ----------------------------------------------------------------

def test_readable_sampled_run_reports_progress_in_simulated_seconds():
    scenario = shiptrack.load_scenario("realistic-monohull", {
        "simulation.t_final": 10.0, "simulation.engine": "reference"})
    calls: list[tuple[float, float]] = []
    result = shiptrack.simulate(scenario, progress=lambda d, t: calls.append((d, t)))
    assert result.success
    done = [d for d, _ in calls]
    assert len(calls) >= 50 and done == sorted(done)
    assert calls[-1] == (10.0, 10.0) and all(t == 10.0 for _, t in calls)


def test_progress_bar_drawn_only_when_asked(tmp_path, monkeypatch):
    from shiptrack import progress

    monkeypatch.setenv("SHIPTRACK_PROGRESS", "always")
    log = tmp_path / "bar.txt"
    with open(log, "w") as fh, progress.bar("simulating x", 10.0, unit="s", stream=fh) as hook:
        for k in range(11):
            hook(float(k), 10.0)
    assert "simulating x" in log.read_text()
    monkeypatch.setenv("SHIPTRACK_PROGRESS", "auto")  # a file is not a terminal
    with open(log, "w") as fh, progress.bar("simulating y", 10.0, stream=fh) as hook:
        hook(5.0, 10.0)
    assert log.read_text() == ""
    progress.set_quiet(True)
    try:
        monkeypatch.setenv("SHIPTRACK_PROGRESS", "always")
        assert not progress.enabled()
    finally:
        progress.set_quiet(False)


@pytest.mark.slow
def test_ctrl_c_exits_130_with_one_line_and_no_complete_looking_folder(tmp_path):
    """A real SIGINT to ``shiptrack run`` during a long readable sampled-data run."""
    out = tmp_path / "run"
    out.mkdir()
    (out / MARKER).write_text(json.dumps({"source": "builtin:realistic-monohull"}))
    (out / SUMMARY).write_text('{"status": "ok"}')  # an earlier run's: kept, untouched
    env = {**os.environ, "SHIPTRACK_PROGRESS": "never"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "shiptrack", "run", "realistic-monohull", "--out", str(out),
         "--set", 'simulation.engine="reference"', "--set", "simulation.t_final=3000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    time.sleep(6.0)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr
    assert len(stderr.strip().splitlines()) == 1 and "interrupted" in stderr
    # Interrupted while simulating: the earlier run's files are untouched, and no new
    # file (complete or half-written) was started.
    assert json.loads((out / SUMMARY).read_text()) == {"status": "ok"}
    assert sorted(p.name for p in out.iterdir() if p.name != LOCK) == sorted([MARKER, SUMMARY])


def test_an_interrupted_write_never_looks_complete(tmp_path, continuous, monkeypatch):
    """Ctrl-C while writing: the old summary.json is gone before the first new file."""
    from shiptrack.io import output

    out = tmp_path / "run"
    output.write_run(continuous, out, figures=False)
    assert (out / SUMMARY).exists()

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(output, "write_netcdf", interrupted)
    with pytest.raises(KeyboardInterrupt):
        output.write_run(continuous, out, figures=False)
    assert not (out / SUMMARY).exists()
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]


def test_sampled_batch_progress_true_draws_a_bar(monkeypatch, capsys):
    from shiptrack.sim.compiled.batch import simulate_batch

    monkeypatch.setenv("SHIPTRACK_PROGRESS", "always")
    runs = [shiptrack.load_scenario("realistic-monohull", {
        "simulation.t_final": 2.0, "gnss.seed": k}) for k in range(3)]
    batch = simulate_batch(runs, progress=True)
    assert len(batch.status) == 3
    assert "sampled batch" in capsys.readouterr().err


def test_sampled_summary_records_the_method_between_ticks():
    """summary.json's scenario said simulation.method = "BDF" for sampled runs."""
    sc = shiptrack.load_scenario("realistic-monohull")
    assert sc.config["simulation.method"] == sc.sampled.options.method == "DOP853"
    sc = shiptrack.load_scenario("realistic-monohull", {"simulation.method": "RK45"})
    assert sc.config["simulation.method"] == "RK45"


# -- failures that are not bad input; isolation of output folders --------------------------

def test_a_second_run_into_a_locked_folder_fails_clearly(tmp_path, capsys):
    out = tmp_path / "busy"
    with lock_folder(out):
        code, _, err = _run(["run", "paper-fig1", "--set", "simulation.t_final=1",
                             "--no-figures", "--out", str(out)], capsys)
    assert code == 2 and "being written by another shiptrack run" in err
    assert f"pid {os.getpid()}" in err
    # Released with its holder: the next run goes ahead.
    assert _run(["run", "paper-fig1", "--set", "simulation.t_final=1", "--no-figures",
                 "--out", str(out)], capsys)[0] == 0


def test_two_concurrent_processes_into_one_folder(tmp_path):
    """Two real ``shiptrack run`` processes: one writes, the other is refused."""
    out = tmp_path / "shared"
    env = {**os.environ, "SHIPTRACK_PROGRESS": "never"}
    cmd = [sys.executable, "-m", "shiptrack", "run", "realistic-monohull", "--no-figures",
           "--out", str(out), "--set", 'simulation.engine="reference"',
           "--set", "simulation.t_final=40"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=env)
    deadline = time.monotonic() + 30
    while not (out / LOCK).exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    first_out, first_err = first.communicate(timeout=300)
    assert first.returncode == 0, first_err
    assert second.returncode == 2, second.stderr
    assert "being written by another shiptrack run" in second.stderr
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["t_end_s"] == 40.0


def test_symlinks_in_the_output_folder_are_not_followed(tmp_path, capsys):
    out = tmp_path / "out"
    assert _run(["run", "paper-fig1", "--set", "simulation.t_final=1", "--no-figures",
                 "--out", str(out)], capsys)[0] == 0
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / "timeseries.csv").unlink()
    (out / "timeseries.csv").symlink_to(victim)
    (out / ".timeseries.nc.tmp-999").symlink_to(victim)
    assert _run(["run", "paper-fig1", "--set", "simulation.t_final=1", "--no-figures",
                 "--out", str(out)], capsys)[0] == 0
    assert victim.read_text() == "precious"
    assert not (out / "timeseries.csv").is_symlink()
    assert (out / "timeseries.csv").read_text().startswith("t,x,y,psi")


def test_disk_errors_exit_3_naming_the_path(tmp_path, capsys, monkeypatch):
    import errno

    from shiptrack.io import output

    def full(result, path, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(output, "write_netcdf", full)
    code, _, err = _run(["run", "paper-fig1", "--set", "simulation.t_final=1", "--no-figures",
                         "--out", str(tmp_path / "o")], capsys)
    assert code == 3
    assert "timeseries.nc" in err and "No space left on device" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_internal_errors_exit_4_with_the_traceback_in_a_log(tmp_path, capsys, monkeypatch):
    import shiptrack.sim.engine as engine

    def bug(*a, **k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(engine, "simulate", bug)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    code, _, err = _run(["run", "paper-fig1", "--no-figures", "--out", str(tmp_path / "o")],
                        capsys)
    assert code == 4 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    logs = list((tmp_path / "cache" / "shiptrack" / "logs").glob("shiptrack-error-*.log"))
    assert len(logs) == 1 and str(logs[0]) in err
    assert "ZeroDivisionError: a bug" in logs[0].read_text()
    assert "Traceback" in logs[0].read_text()
    code, _, err = _run(["run", "paper-fig1", "-v", "--no-figures", "--out",
                         str(tmp_path / "o")], capsys)
    assert code == 4 and "Traceback" in err


@pytest.mark.parametrize("name", [r"$\frac{", "a\\u0000b", "$x$ and $$", "n" * 200])
def test_user_text_in_figure_titles_is_escaped(tmp_path, capsys, name):
    """Mathtext and NUL bytes in meta.name made the figures fail (issue 13)."""
    from shiptrack.sim.plotting import MAX_LABEL, label

    code, _, err = _run(["run", "paper-fig1", "--set", "simulation.t_final=1",
                         "--set", f'meta.name="{name}"', "--out", str(tmp_path / "f")], capsys)
    assert code == 0, err
    assert {"errors.png", "track.png", "controls.png"} <= {p.name for p in
                                                           (tmp_path / "f").iterdir()}
    assert len(label(name)) <= MAX_LABEL + 4 and "\x00" not in label(name)


def test_baseline_runs_are_described_as_what_ran(tmp_path, capsys):
    """A baseline run used to print the atan law's "k2 = ..., output feedback"."""
    code, out, _ = _run(["run", "realistic-monohull", "--set", 'controller.type="pd"',
                         "--set", 'observer.type="ekf"', "--set", "simulation.t_final=5",
                         "--no-figures", "--out", str(tmp_path / "pd")], capsys)
    assert code == 0
    assert "pd law (bandwidth" in out and "ExtendedKalmanFilter estimates" in out
    assert "k2 =" not in out
    from shiptrack.sim.plotting import PlotData

    sc = shiptrack.load_scenario("realistic-monohull", {"controller.type": "pd",
                                                        "simulation.t_final": 2.0})
    title = PlotData.of(shiptrack.simulate(sc)).title
    assert "pd law on the true state" in title and "k2" not in title
