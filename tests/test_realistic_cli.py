"""The sampled-data loop through scenarios and the CLI (issue 3)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from shiptrack import load_scenario, simulate
from shiptrack.cli import main

SHORT = ["--set", "simulation.t_final=20.0"]


@pytest.mark.parametrize("name", ["realistic-monohull", "realistic-cybership2"])
def test_realistic_scenarios_run_and_label_true_and_measured(name, tmp_path, capsys):
    code = main(["run", name, *SHORT, "--out", str(tmp_path)])
    assert code == 0, capsys.readouterr()
    with open(tmp_path / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    for col in ("x", "x_meas", "psi_meas", "x_used", "tau_cmd_v", "tau_v", "tau_env_u"):
        assert col in rows[0]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["loop"] == "sampled"
    assert summary["units"]["x_meas"] == "m" and summary["units"]["tau_cmd_r"] == "N m"
    assert len(summary["solver"]["time_saturated"]) == 3
    # The applied force never exceeds the configured limit.
    limit = np.array(summary["scenario"]["actuators.limit"])
    applied = np.array([[float(r["tau_u"]), float(r["tau_v"]), float(r["tau_r"])] for r in rows])
    assert np.all(np.abs(applied) <= limit * (1 + 1e-12))
    # Measurements are noisy: they differ from the truth by about the configured std.
    x = np.array([float(r["x"]) for r in rows])
    x_meas = np.array([float(r["x_meas"]) for r in rows])
    std = summary["scenario"]["gnss.noise_std"]
    ok = np.isfinite(x_meas)
    assert np.std(x_meas[ok] - x[ok]) == pytest.approx(std, rel=0.25)
    for png in ("errors.png", "track.png", "controls.png"):
        assert (tmp_path / png).exists()


def test_sampled_loop_without_noise_tracks_like_the_continuous_one():
    """Ideal sensors at 100 Hz on the paper scenario: close to the continuous loop."""
    over = {"simulation.t_final": 10.0, "controller.k2": -2.0}
    cont = simulate(load_scenario("paper-fig1", over))
    samp = simulate(load_scenario(
        "paper-fig1", {**over, "simulation.loop": "sampled", "controller.rate": 100.0}
    ))
    assert samp.success and cont.success
    i = np.searchsorted(cont.t, samp.t[-1])
    assert abs(samp.e[-1, 0] - cont.e[i, 0]) < 0.05


def test_model_error_changes_the_plant_not_the_controller():
    sc = load_scenario("realistic-cybership2", {"model_error.m_scale": 1.3})
    np.testing.assert_allclose(np.diag(sc.sampled.plant.M), 1.3 * np.diag(sc.vessel.M))
    np.testing.assert_allclose(sc.sampled.controller.controller.vessel.M, sc.vessel.M)


BAD_SAMPLED = [
    (["--set", "gnss.noise_std=-0.1"], "gnss.noise_std"),
    (["--set", "gnss.rate=0"], "gnss.rate"),
    (["--set", "gnss.dropout=1.0"], "gnss.dropout"),
    (["--set", "compass.latency=-1"], "compass.latency"),
    (["--set", "compass.seed=0.5"], "compass.seed"),
    (["--set", "controller.rate=0"], "controller.rate"),
    (["--set", 'controller.gain_form="magic"'], "controller.gain_form"),
    (["--set", 'controller.dropout_policy="guess"'], "controller.dropout_policy"),
    (["--set", "controller.singular_margin=1.0"], "controller.singular_margin"),
    (["--set", "actuators.limit=[1e5, -1, 1e5]"], "actuators.limit"),
    (["--set", "actuators.rate_limit=0"], "actuators.rate_limit"),
    (["--set", "actuators.time_constant=nan"], "actuators.time_constant"),
    (["--set", 'current.type="tidal"'], "current.type"),
    (["--set", "current.speed=-0.5"], "current.speed"),
    (["--set", "current.time_constant=0"], "current.time_constant"),
    (["--set", "wind.mean_speed=-3"], "wind.mean_speed"),
    (["--set", 'wind.gusts="yes"'], "wind.gusts"),
    (["--set", "waves.hs=-1"], "waves.hs"),
    (["--set", "waves.tp=0"], "waves.tp"),
    (["--set", "model_error.m_scale=0"], "model_error.m_scale"),
    (["--set", "model_error.rel_std=2"], "model_error.rel_std"),
    (["--set", 'simulation.loop="discrete"'], "simulation.loop"),
    (["--set", 'controller.feedback="full-state"'], "controller.feedback"),
    (["--set", 'vessel.preset="titanic"'], "vessel.preset"),
]


@pytest.mark.parametrize(
    ("extra", "named"), BAD_SAMPLED, ids=[f"{b[1]}-{i}" for i, b in enumerate(BAD_SAMPLED)]
)
def test_bad_sampled_values_exit_2_naming_the_key(extra, named, capsys, tmp_path):
    code = main(["run", "realistic-cybership2", *extra, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert named in err and "Traceback" not in err
    assert err.count("\n") == 1


def test_sampled_keys_in_the_continuous_loop_are_an_error(capsys):
    code = main(["run", "paper-fig1", "--set", "gnss.noise_std=0.5"])
    err = capsys.readouterr().err
    assert code == 2 and "gnss.noise_std" in err and "sampled" in err


def test_vessel_wind_data_reaches_the_environment():
    """The library vessel's wind coefficients and hull feed the wind and wave loads."""
    sc = load_scenario("realistic-cybership2", {"wind.mean_speed": 2.0})
    assert sc.sampled.environment.wind is not None
    assert sc.sampled.environment.wind_coefficients is not None
    assert sc.sampled.environment.hull is not None


def _bad_values(key):
    """Invalid TOML literals for a key, derived from its schema entry."""
    if key.kind == "bool":
        return ["1", '"true"']
    if key.kind == "str":
        return ["5", '"no-such-choice"'] if key.choices else ["5"]
    bad = ['"x"', "nan"]
    if key.low is not None:
        bad.append(repr(key.low - 1.0) if not key.strict else repr(float(key.low)))
    if key.high is not None:
        bad.append(repr(key.high * 2 + 1))
    if key.kind == "int":
        bad.append("1.5")
    return bad


def _every_new_key():
    from shiptrack.io.schema import KEYS

    new = [k for k in KEYS.values() if k.sampled or k.name in ("simulation.loop",
                                                               "simulation.engine")]
    return [(k.name, v) for k in new for v in _bad_values(k)]


@pytest.mark.parametrize(("name", "value"), _every_new_key())
def test_every_new_key_rejects_bad_values(name, value, capsys):
    """Issue 3: each new key's bad values exit 2 with the key named, on one line."""
    code = main(["run", "realistic-cybership2", "--set", f"{name}={value}"])
    err = capsys.readouterr().err
    assert code == 2, (name, value)
    assert name in err and err.count("\n") == 1 and "Traceback" not in err
