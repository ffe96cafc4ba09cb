"""The ``shiptrack`` command line: outputs, exit codes and bad-input messages."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib

import pytest

from shiptrack.cli import main
from shiptrack.io.scenario import builtin_names, builtin_text

SHORT = ["--set", "simulation.t_final=2.0", "--set", "simulation.output_dt=0.05"]


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_run_writes_csv_summary_and_figures(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "run", "paper-fig1", *SHORT, "--out", str(tmp_path))
    assert code == 0
    assert "paper-fig1: ok" in out
    with open(tmp_path / "timeseries.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for col in "t,x,y,psi,u,v,r,x_d,y_d,psi_d,tau_u,tau_v,tau_r,V".split(","):
        assert col in header
    t = [float(r[0]) for r in rows[1:]]
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0, abs=0)
    assert len(t) == 41  # 0, 0.05, ..., 2.0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "ok"
    assert summary["scenario"]["vessel.preset"] == "monohull-32m-ocr"
    assert summary["vessel"]["name"] == "monohull-32m-ocr"
    assert summary["scenario"]["simulation.t_final"] == 2.0
    for key in ("settling_time_s", "final_error", "peak_error", "peak_control",
                "rms_control", "wall_time_s", "units"):
        assert key in summary
    assert set(summary["final_error"]) == {"x_m", "y_m", "psi_rad"}
    assert summary["units"]["tau_r"] == "N m"
    for png in ("errors.png", "track.png", "controls.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_output_grid_includes_t_final_when_dt_does_not_divide(tmp_path, capsys):
    code, _, _ = run_cli(
        capsys, "run", "paper-fig1", "--set", "simulation.t_final=1.0",
        "--set", "simulation.output_dt=0.3", "--no-figures", "--out", str(tmp_path),
    )
    assert code == 0
    with open(tmp_path / "timeseries.csv") as fh:
        t = [float(r[0]) for r in list(csv.reader(fh))[1:]]
    assert t == pytest.approx([0.0, 0.3, 0.6, 0.9, 1.0], abs=1e-12)


def test_as_printed_gain_exits_1_and_explains_sign(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "run", "paper-fig1-as-printed", "--no-figures",
                           "--out", str(tmp_path))
    assert code == 1
    assert "filter_singular" in out and "k2 < 0" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "filter_singular"
    assert summary["t_end_s"] < 1e-3
    assert "wrong sign" in summary["message"]


def test_scenarios_lists_builtins(capsys):
    code, out, _ = run_cli(capsys, "scenarios")
    assert code == 0
    for name in ("paper-fig1", "paper-fig2", "paper-fig1-as-printed"):
        assert name in out
    assert set(builtin_names()) >= {"paper-fig1", "paper-fig2", "paper-fig1-as-printed"}


def test_show_prints_parseable_toml(capsys, tmp_path):
    code, out, _ = run_cli(capsys, "show", "paper-fig2")
    assert code == 0
    assert out == builtin_text("paper-fig2")
    data = tomllib.loads(out)
    assert data["controller"]["k2"] == -5e6
    assert data["disturbance"]["magnitude"] == [2e6, 2e6, 2e6]
    # A copy of the shown TOML runs as a file scenario.
    path = tmp_path / "copy.toml"
    path.write_text(out)
    code, _, _ = run_cli(capsys, "run", str(path), *SHORT, "--no-figures",
                         "--out", str(tmp_path / "o"))
    assert code == 0


BAD_INPUTS = [
    # (argv after "run paper-fig1", text that must appear in the message)
    (["--set", "controller.kk=1"], "controller.kk"),
    (["--set", "foo.bar=1"], "foo.bar"),
    (["--set", "controller.k2=\"big\""], "controller.k2"),
    (["--set", "controller.k2=nan"], "controller.k2"),
    (["--set", "controller.k2=inf"], "controller.k2"),
    (["--set", "controller.k2=true"], "controller.k2"),
    (["--set", "controller.feedback=\"observer\""], "controller.feedback"),
    (["--set", "controller.feedback=output"], "controller.feedback"),
    (["--set", "controller.k2"], "KEY=VALUE"),
    (["--set", "vessel.m=[-1.0, 2.0, 3.0]"], "vessel.m"),
    (["--set", "vessel.m=[1.0, 2.0]"], "vessel.m"),
    (["--set", "vessel.d=[1.0, 0.0, 3.0]"], "vessel.d"),
    (["--set", "vessel.m=[[1.0, 5.0, 0.0], [5.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"], "vessel.m"),
    (["--set", "vessel.preset=\"titanic\""], "vessel.preset"),
    (["--set", "initial.eta=[5, 5]"], "initial.eta"),
    (["--set", "initial.nu=[0, 0, nan]"], "initial.nu"),
    (["--set", "disturbance.hold=0"], "disturbance.hold"),
    (["--set", "disturbance.magnitude=-1.0"], "disturbance.magnitude"),
    (["--set", "disturbance.seed=1.5"], "disturbance.seed"),
    (["--set", "disturbance.seed=-3"], "disturbance.seed"),
    (["--set", "simulation.t_final=-1"], "simulation.t_final"),
    (["--set", "simulation.t_final=0"], "simulation.t_final"),
    (["--set", "simulation.rtol=0"], "simulation.rtol"),
    (["--set", "simulation.atol=-1e-9"], "simulation.atol"),
    (["--set", "simulation.output_dt=0"], "simulation.output_dt"),
    (["--set", "simulation.output_dt=100"], "simulation.output_dt"),
    (["--set", "simulation.method=\"Euler\""], "simulation.method"),
    (["--set", "simulation.filter_form=\"xi\"", "--set",
      "controller.feedback=\"full-state\""], "simulation.filter_form"),
    (["--set", "reference.omega=0.3"], "reference.omega"),
    (["--set", "reference.type=\"spiral\""], "reference.type"),
    (["--set", "report.settle_position=0"], "report.settle_position"),
]


@pytest.mark.parametrize(
    ("extra", "named"), BAD_INPUTS, ids=[f"{b[1]}-{i}" for i, b in enumerate(BAD_INPUTS)]
)
def test_bad_set_values_exit_2_naming_the_key(extra, named, capsys, tmp_path):
    code, out, err = run_cli(capsys, "run", "paper-fig1", *extra, "--out", str(tmp_path))
    assert code == 2
    assert named in err
    assert err.count("\n") == 1, err  # one line
    assert "Traceback" not in err
    assert not (tmp_path / "summary.json").exists()


def test_unknown_scenario_name(capsys):
    code, _, err = run_cli(capsys, "run", "paper-fig9")
    assert code == 2
    assert "paper-fig9" in err and "paper-fig1" in err


def test_show_unknown_name(capsys):
    code, _, err = run_cli(capsys, "show", "nope")
    assert code == 2 and "nope" in err and "paper-fig1" in err


def test_missing_file(capsys, tmp_path):
    code, _, err = run_cli(capsys, "run", str(tmp_path / "missing.toml"))
    assert code == 2 and "missing.toml" in err


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[controller\nk2 = -1", "invalid TOML"),
        ("[controller]\nk3 = -1.0\n", "controller.k3"),
        ("[vessel]\npreset = 3\n", "vessel.preset"),
        ("[simulation]\nt_final = \"long\"\n", "simulation.t_final"),
        ("controller = 5\n", "controller"),
        ("[initial]\neta = [1, 2, \"x\"]\n", "initial.eta"),
    ],
)
def test_bad_toml_files_exit_2(text, named, capsys, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, _, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"))
    assert code == 2
    assert named in err and "Traceback" not in err
    assert err.count("\n") == 1


def test_argparse_errors_exit_2(capsys):
    code = None
    with pytest.raises(SystemExit) as info:
        main(["frobnicate"])
    code = info.value.code
    assert code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_installed_command_exit_codes_without_traceback(tmp_path):
    """The real console entry point, in a subprocess, for every exit code."""
    exe = [sys.executable, "-m", "shiptrack.cli"]
    ok = subprocess.run(exe + ["run", "paper-fig1", *SHORT, "--no-figures", "--out",
                               str(tmp_path / "a")], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    failed = subprocess.run(exe + ["run", "paper-fig1-as-printed", "--no-figures", "--out",
                                   str(tmp_path / "b")], capture_output=True, text=True)
    assert failed.returncode == 1
    bad = subprocess.run(exe + ["run", "paper-fig1", "--set", "controller.k2=oops"],
                         capture_output=True, text=True)
    assert bad.returncode == 2
    assert "controller.k2" in bad.stderr and "Traceback" not in bad.stderr


def test_set_never_evaluates_python(capsys, tmp_path):
    """A Python expression as VALUE is rejected, not run."""
    marker = tmp_path / "pwned"
    expr = f"__import__('pathlib').Path('{marker}').touch()"
    code, _, err = run_cli(capsys, "run", "paper-fig1", "--set", f"controller.k2={expr}")
    assert code == 2 and "controller.k2" in err
    assert not marker.exists()


def test_version_and_python_m_shiptrack():
    import subprocess
    import sys

    import shiptrack

    out = subprocess.run([sys.executable, "-m", "shiptrack", "--version"], capture_output=True,
                         text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"shiptrack {shiptrack.__version__}"
    out = subprocess.run([sys.executable, "-m", "shiptrack", "scenarios"], capture_output=True,
                         text=True)
    assert out.returncode == 0 and "paper-fig1" in out.stdout


def test_settling_text_says_not_settled_for_a_last_moment_entry():
    from shiptrack.io.report import SETTLED_DWELL, settling_text

    assert SETTLED_DWELL == 0.1
    assert settling_text(None, 0.0, 200.0) == "not settled"
    assert settling_text(198.8, 0.0, 200.0) == "not settled (in band from 198.800 s)"
    assert settling_text(179.0, 0.0, 200.0) == "179.000"  # 21 s in band: a tenth and more
    assert settling_text(5.5, 0.0, 60.0) == "5.500"


def test_run_prints_not_settled_when_the_band_is_entered_at_the_end(tmp_path, capsys):
    """paper-fig1 settles x at 5.5 s (NOTES): in a 6 s run it is 0.5 s in band, not settled."""
    code, out, _ = run_cli(capsys, "run", "paper-fig1", "--set", "simulation.t_final=6.0",
                           "--set", "simulation.output_dt=0.05", "--no-figures",
                           "--out", str(tmp_path))
    assert code == 0
    line = next(x for x in out.splitlines() if "settling time (s)" in x)
    assert "x not settled (in band from 5.5" in line
    assert "y 4." in line and "psi 4." in line  # 1.7 s and 2 s of 6 s in band: settled
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["settling_time_s"]["x"] == pytest.approx(5.5, abs=0.2)  # the metric stays


def test_engine_flag_sets_simulation_engine(tmp_path, capsys):
    """--engine E is the key simulation.engine = E, on run (and compare, design, tune)."""
    from shiptrack.cli import _apply_engine, _build_parser

    short = ["--set", "simulation.t_final=0.5", "--no-figures"]
    code, out, _ = run_cli(capsys, "run", "paper-fig1", *short, "--engine", "reference",
                           "--out", str(tmp_path / "r"))
    assert code == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["scenario"]["simulation.engine"] == "reference"
    assert summary["engine"].startswith("reference (scipy")
    code, _, _ = run_cli(capsys, "run", "paper-fig1", *short, "--engine", "fast",
                         "--out", str(tmp_path / "f"))
    assert code == 0
    summary = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert summary["engine"] == "compiled Radau IIA (fast path)"
    # Disagreeing with --set simulation.engine: exit 2 naming both.
    code, _, err = run_cli(capsys, "run", "paper-fig1", *short, "--engine", "fast", "--set",
                           'simulation.engine="reference"', "--out", str(tmp_path / "x"))
    assert code == 2 and "--engine: 'fast' and --set simulation.engine='reference'" in err
    with pytest.raises(SystemExit) as exc:
        main(["run", "paper-fig1", "--engine", "compiled"])
    assert exc.value.code == 2 and "invalid choice: 'compiled'" in capsys.readouterr().err
    for argv in (["compare", "paper-fig1", "--controllers", "atan-output", "--out", "o"],
                 ["design", "paper-fig1", "--out", "o"],
                 ["tune", "paper-fig1", "--controller", "pd", "--out", "o"]):
        args = _build_parser().parse_args([*argv, "--engine", "reference"])
        _apply_engine(args)
        assert args.overrides == ['simulation.engine="reference"']
