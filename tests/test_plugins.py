"""Plugin controllers through entry points (issue 19): discovery, parameters, every command.

The example package ``examples/shiptrack-example-pd`` (controller ``my-pd``) must be
installed: ``.ci/run`` installs it (``pip install -e examples/shiptrack-example-pd``).
These tests fail, not skip, without it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shiptrack import plugins
from shiptrack.blocks import Estimate
from shiptrack.cli import main
from shiptrack.io.scenario import load_scenario
from shiptrack.io.schema import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
INSTALL = "pip install -e examples/shiptrack-example-pd (.ci/run does)"
SHORT = {"simulation.t_final": 4.0, "report.transient": 1.0}


def test_the_example_plugin_is_installed_and_found_without_importing_it():
    found = plugins.installed("controller")
    assert "my-pd" in found, f"the example plugin is not installed: {INSTALL}"
    info = found["my-pd"]
    from importlib import metadata

    assert info.package == "shiptrack-example-pd"
    assert info.version == metadata.version("shiptrack-example-pd")
    assert info.value == "shiptrack_example_pd:SPEC"


def test_discovery_and_parameter_checks_import_no_numba():
    code = ("import sys, shiptrack; from shiptrack import plugins; "
            "plugins.installed('controller'); "
            "sc = shiptrack.load_scenario('realistic-monohull', {'controller.type': 'my-pd', "
            "'controller.params.omega': 0.2}); "
            "print(type(sc.sampled.controller).__name__, 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["PlainPD", "False"]


def test_params_are_checked_as_built_in_keys_are():
    sc = load_scenario("realistic-monohull", {"controller.type": "my-pd",
                                              "controller.params.omega": [0.1, 0.2, 0.3]})
    assert sc.config["controller.params.omega"] == [0.1, 0.2, 0.3]
    assert sc.config["controller.params.zeta"] == 1.0  # the declared default, recorded
    ctrl = sc.sampled.controller
    assert np.allclose(ctrl.kp, [0.01, 0.04, 0.09]) and np.allclose(ctrl.kd, [0.2, 0.4, 0.6])
    assert ctrl.period == pytest.approx(1.0 / sc.config["controller.rate"])
    with pytest.raises(ScenarioError) as err:  # the bound of the plugin's schema
        load_scenario("realistic-monohull", {"controller.type": "my-pd",
                                             "controller.params.zeta": 5.0})
    assert str(err.value) == ("controller.params.zeta: expected a number >= 0.3 and <= 2 "
                              "(finite), got 5.0")
    with pytest.raises(ScenarioError, match="unknown parameter.*its parameters: omega, zeta"):
        load_scenario("realistic-monohull", {"controller.type": "my-pd",
                                             "controller.params.kp": 1.0})
    with pytest.raises(ScenarioError, match='controller.type = "pd" is built in and takes no'):
        load_scenario("realistic-monohull", {"controller.type": "pd",
                                             "controller.params.omega": 1.0})
    with pytest.raises(ScenarioError, match="sampled-data loop"):
        load_scenario("paper-fig1", {"controller.type": "my-pd"})


def test_an_unknown_plugin_exits_2_listing_the_installed_names(tmp_path, capsys):
    rc = main(["run", "realistic-monohull", "--set", 'controller.type="no-such-law"',
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "controller.type: unknown controller 'no-such-law'; installed:" in err
    assert '"atan", "pd"' in err and '"my-pd" (plugin, shiptrack-example-pd' in err
    rc = main(["run", "realistic-monohull", "--set", 'controller.type="my-pd"',
               "--set", "controller.params.omega=-1", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "controller.params.omega: expected a number or a list of 3 numbers > 0" in (
        capsys.readouterr().err)


def test_a_scenario_file_runs_the_plugin_through_shiptrack_run(tmp_path, capsys):
    scenario = tmp_path / "mine.toml"
    scenario.write_text('[meta]\nname = "mine"\n[simulation]\nloop = "sampled"\n'
                        't_final = 3.0\n[controller]\ntype = "my-pd"\n'
                        '[controller.params]\nomega = [0.2, 0.2, 0.3]\nzeta = 0.9\n')
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    from importlib import metadata

    assert summary["provenance"]["plugins"] == [{
        "name": "my-pd", "role": "controller", "package": "shiptrack-example-pd",
        "version": metadata.version("shiptrack-example-pd")}]
    assert summary["scenario"]["controller.params.omega"] == [0.2, 0.2, 0.3]
    assert summary["provenance"]["engine"].startswith("compiled sampled-data loop")


def test_the_plugin_runs_on_the_compiled_loop_as_on_the_readable_one():
    """Its compiled form runs on the compiled loop (the engine line says compiled), and the
    two loops agree: the same law, the same sensor streams, the loops differ only in the
    integrator between ticks (the issue's bound: 1e-6 m over 60 s; this 4 s run too)."""
    import shiptrack

    sc = load_scenario("realistic-monohull", {"controller.type": "my-pd", **SHORT})
    res = shiptrack.simulate(sc)
    assert res.status.value == "ok"
    assert res.stats["engine"] == "compiled"
    assert "engine_reason" not in res.stats or not res.stats["engine_reason"]
    ref = shiptrack.simulate(load_scenario("realistic-monohull", {
        "controller.type": "my-pd", "simulation.engine": "reference", **SHORT}))
    assert ref.stats["engine"] == "readable"
    np.testing.assert_array_equal(res.t, ref.t)
    assert np.abs(res.eta[:, :2] - ref.eta[:, :2]).max() < 1e-6
    scale = np.abs(ref.tau_command).max(axis=0)
    assert (np.abs(res.tau_command - ref.tau_command) / scale).max() < 1e-6


def test_compare_takes_plugins_and_observer_plus_controller_pairs(tmp_path):
    from shiptrack.studies.compare import CONTROLLERS, compare, spec_of

    assert spec_of("passive+pd").overrides == CONTROLLERS["passive-pd"].overrides
    assert spec_of("ekf+my-pd").overrides == {"observer.type": "ekf",
                                              "controller.type": "my-pd"}
    with pytest.raises(ScenarioError, match="not a full-state controller"):
        spec_of("ekf+atan")
    with pytest.raises(ScenarioError, match="unknown observer"):
        spec_of("kalman+pd")
    comp = compare("realistic-monohull", ["atan-output", "my-pd", "ekf+my-pd"], seeds=2,
                   overrides={"simulation.t_final": 6.0, "report.transient": 1.0},
                   out=tmp_path, figures=False)
    df = comp.rows
    assert list(df["status"]) == ["ok"] * 6
    groups = df.groupby("controller")["group"].first().to_dict()
    assert groups == {"atan-output": "output feedback", "my-pd": "oracles",
                      "ekf+my-pd": "output feedback"}
    assert comp.how["my-pd"] == comp.how["ekf+my-pd"] == "compiled batch"
    # the pairs are paired: the same seed keys per seed index for every controller
    keys = [k for k in comp.plan.keys]
    first = df[df["seed"] == 0][keys].drop_duplicates()
    assert len(first) == 1
    assert (tmp_path / "comparison.md").exists()


def test_compare_cli_runs_the_plugin(tmp_path, capsys):
    rc = main(["compare", "realistic-monohull", "--controllers", "atan-output,my-pd",
               "--seeds", "2", "--set", "simulation.t_final=4.0", "--set",
               "report.transient=1.0", "--out", str(tmp_path), "--no-figures"])
    assert rc == 0
    text = (tmp_path / "comparison.csv").read_text()
    assert text.count("\nmy-pd,") == 2


def test_a_sweep_spec_sets_a_plugin_and_its_params(tmp_path):
    import pandas as pd

    import shiptrack.sweep as sweep

    spec = tmp_path / "spec.toml"
    spec.write_text('base = "realistic-monohull"\nseeds = 1\nmetrics = ["rms_e"]\n[set]\n'
                    '"simulation.t_final" = 4.0\n"report.transient" = 1.0\n'
                    '"controller.type" = "my-pd"\n[grid]\n'
                    '"controller.params.omega" = [0.1, 0.3]\n')
    sweep.run(str(spec), tmp_path / "out", workers=1, progress=False)
    df = pd.concat(pd.read_parquet(p) for p in sorted((tmp_path / "out" / "parts").glob("*")))
    assert sorted(df["controller.params.omega"]) == [0.1, 0.3]
    assert list(df["status"]) == ["ok", "ok"]
    # each run is the shiptrack run of its overrides: recompute one alone
    import shiptrack
    from shiptrack.sim.metrics import evaluate

    row = df[df["controller.params.omega"] == 0.3].iloc[0]
    alone = shiptrack.simulate(load_scenario("realistic-monohull", json.loads(row["overrides"])))
    assert evaluate(alone)["rms_e_x_m"] == pytest.approx(row["rms_e_x_m"], rel=1e-12)
    assert df["rms_e_x_m"].nunique() == 2  # the parameter reached the law


def test_check_block_passes_the_example_and_lists_what_it_checked(capsys):
    assert main(["check-block", "my-pd"]) == 0
    out = capsys.readouterr().out
    assert "plugin controller 'my-pd': package shiptrack-example-pd" in out
    assert "parameter schema: 4 bounds refused" in out
    assert "compiled form: equals the readable step on 20 random inputs" in out


@pytest.mark.parametrize("name", ["atan", "pd", "pid", "backstepping", "passive", "ekf",
                                  "high-gain"])
def test_check_block_passes_every_built_in_block(name):
    from shiptrack.io.check_block import check_block

    lines = check_block(name)
    assert any(line.startswith("purity") for line in lines)


def test_check_block_of_an_unknown_name_exits_2(capsys):
    assert main(["check-block", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown block 'nope'; controllers:" in err and "observers:" in err


def test_shiptrack_controllers_lists_the_plugin_with_its_package_and_version(capsys):
    from importlib import metadata

    assert main(["controllers"]) == 0
    out = capsys.readouterr().out
    version = metadata.version("shiptrack-example-pd")
    assert "my-pd" in out and f"package shiptrack-example-pd {version}" in out
    assert "OBSERVER+CONTROLLER" in out


# -- an observer plugin, installed through a (test) entry point -------------------------


def _rotation(psi):
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class DifferenceObserver:
    """Pose as measured (held over dropouts); velocity from the last two poses."""

    def __init__(self, period, blend):
        self.period, self.blend = period, blend

    def initial_state(self):
        return np.full(6, np.nan)  # last pose, last body velocity

    def update(self, state, measurement, command, t):
        last = state[:3]
        eta = last.copy()
        if measurement.position is not None:
            eta[:2] = measurement.position
        if measurement.heading is not None:
            eta[2] = measurement.heading
        eta = np.where(np.isnan(eta), 0.0, eta)
        if np.all(np.isfinite(last)):
            diff = eta - last
            diff[2] = (diff[2] + np.pi) % (2 * np.pi) - np.pi
            nu = self.blend * (_rotation(eta[2]).T @ diff / self.period) + (
                1 - self.blend) * np.where(np.isnan(state[3:]), 0.0, state[3:])
        else:
            nu = np.zeros(3)
        return Estimate(eta=eta, nu=nu), np.concatenate([eta, nu])


@pytest.fixture
def observer_plugin(monkeypatch):
    import types
    from importlib import metadata

    from shiptrack.blocks import BlockSpec, Param

    module = types.ModuleType("shiptrack_test_observer")
    module.SPEC = BlockSpec(
        "diff-obs", "observer", lambda v, r, period, p: DifferenceObserver(period, p["blend"]),
        (Param("blend", "float", 0.5, "", "weight of the newest difference", low=0.0,
               strict=True, high=1.0),))
    monkeypatch.setitem(sys.modules, module.__name__, module)
    ep = metadata.EntryPoint("diff-obs", f"{module.__name__}:SPEC", "shiptrack.observers")
    real = plugins._entry_points
    monkeypatch.setattr(plugins, "_entry_points", lambda group: (
        [*real(group), ep] if group == "shiptrack.observers" else real(group)))
    plugins.refresh()
    yield
    monkeypatch.undo()
    plugins.refresh()


def test_an_observer_plugin_feeds_built_in_and_plugin_controllers(observer_plugin, tmp_path):
    import shiptrack
    from shiptrack.studies.compare import compare

    sc = load_scenario("realistic-monohull", {"controller.type": "pd", "observer.type":
                                              "diff-obs", "observer.params.blend": 0.7,
                                              **SHORT})
    assert isinstance(sc.sampled.observer, DifferenceObserver)
    assert sc.sampled.observer.blend == 0.7
    res = shiptrack.simulate(sc)
    assert res.status.value == "ok"
    assert 'the plugin observer "diff-obs" (unknown unknown) has no compiled form' in (
        res.stats["engine_reason"])
    with pytest.raises(ScenarioError, match=r"observer.params.blend: expected a number > 0"):
        load_scenario("realistic-monohull", {"controller.type": "pd", "observer.type":
                                             "diff-obs", "observer.params.blend": 0.0})
    with pytest.raises(ScenarioError, match="is the built-in passive observer's"):
        load_scenario("realistic-monohull", {"controller.type": "pd", "observer.type":
                                             "diff-obs", "observer.k2": 1.0})
    comp = compare("realistic-monohull", ["diff-obs+pd", "diff-obs+my-pd"], seeds=1,
                   overrides=SHORT, out=None)
    assert list(comp.rows["status"]) == ["ok", "ok"]
    assert set(comp.rows["group"]) == {"output feedback"}
    from shiptrack.io.check_block import check_block

    assert any(line.startswith("purity") for line in check_block("diff-obs"))
