"""LOS path following wired into scenarios: controller.type = "los", [guidance], otter-waypoints,
and compare's refusal of a fully actuated law on an underactuated vessel."""

from __future__ import annotations

import numpy as np
import pytest

from shiptrack.control.path_following import PathFollowing
from shiptrack.io.scenario import load_scenario, scenario_from_dict
from shiptrack.io.schema import ScenarioError

SHORT = {"simulation.t_final": 40.0, "simulation.output_dt": 0.5}

LOS = {
    "vessel.preset": "otter", "simulation.loop": "sampled", "controller.type": "los",
    "mission.waypoints": [[0.0, 0.0], [300.0, 0.0]], "mission.speed": 2.0,
    "initial.eta": [0.0, 0.0, 0.0], "simulation.t_final": 10.0,
}


@pytest.fixture(scope="module")
def short_run():
    from shiptrack import simulate

    sc = load_scenario("otter-waypoints", SHORT)
    return sc, simulate(sc).to_pandas()


def test_otter_waypoints_builds_alos_path_following_on_the_nominal_model():
    sc = load_scenario("otter-waypoints", SHORT)
    assert "10 Hz" in repr(sc)
    ctrl = sc.sampled.controller
    assert isinstance(ctrl, PathFollowing)
    assert ctrl.guidance.kind == "alos" and ctrl.guidance.gamma == 0.005
    assert ctrl.period == pytest.approx(0.1)  # controller.rate = 10 Hz
    np.testing.assert_array_equal(ctrl.waypoints, [[0, 0], [300, 0], [300, 300], [50, 500]])
    assert ctrl.speed == 2.0   # 1.5 m/s before the anti-windup (docs/missions.md)
    assert ctrl.budget is not None    # the propellers' surge-yaw budget (guidance.anti_windup)
    assert ctrl.budget.yaw == pytest.approx((-0.395 * (119.68 + 66.71), 0.395 * (119.68 + 66.71)),
                                            abs=0.01)
    # the autopilot's pole placement on the nominal yaw axis: K_p = M33 w^2, w = 2.5 rad/s
    m33 = sc.vessel.M[2, 2]
    assert ctrl.heading_gains[0] == pytest.approx(m33 * 2.5**2)
    assert sc.sampled.allocator is not None and sc.sampled.actuators is None  # the propellers
    assert ctrl.reference is sc.reference   # the loop records the error against the mission


def test_otter_waypoints_runs_with_no_sway_force(short_run):
    sc, df = short_run
    assert df.index[-1] == pytest.approx(40.0)
    assert np.all(df["tau_cmd_v"] == 0.0)     # the law commands no sway force
    # two fixed propellers, columns [1, 0, -l_y]: the allocated force has no sway either
    assert np.max(np.abs(df["tau_v"])) < 1e-9
    # on the first leg (north, 300 m) at about 2 m/s through the water plus the current's
    # north component 0.3 cos 30 deg = 0.26 m/s; it starts at rest, so short of 40 s x 2.26
    assert 60.0 < df["x"].iloc[-1] < 40 * 2.26
    assert np.max(np.abs(df["y"])) < 3.0


@pytest.mark.parametrize("change, key", [
    ({"guidance.law": "xlos"}, "guidance.law"),
    ({"guidance.lookahead": 0.0}, "guidance.lookahead"),
    ({"guidance.gamma": -1.0}, "guidance.gamma"),
    ({"mission.waypoints": None}, "mission.waypoints"),           # no [mission]
    ({"simulation.loop": "continuous"}, "controller.type"),
    ({"mission.type": "setpoints"}, "mission.type"),
    ({"controller.type": "pd"}, "controller.type"),               # fully actuated, otter
    ({"actuators.limit": [100.0, 100.0, 10.0]}, "actuators.limit"),
])
def test_bad_los_scenarios_name_the_key(change, key):
    flat = {**LOS, **change}
    if change.get("mission.waypoints", 0) is None:
        flat = {k: v for k, v in flat.items() if not k.startswith("mission.")}
    if key == "controller.type" and "simulation.loop" in change:
        flat = {k: v for k, v in flat.items() if not k.startswith("initial.")}
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(flat)
    assert err.value.where == key, err.value


def test_cli_exit_2_did_you_mean_guidance_key(tmp_path, capsys):
    from shiptrack.cli import main

    out = str(tmp_path / "o")
    assert main(["run", "otter-waypoints", "--set", "guidance.lookahed=5.0", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "guidance.lookahed" in err and "did you mean 'guidance.lookahead'" in err
    assert main(["run", "otter-waypoints", "--set", 'controller.type="atan"', "--out", out]) == 2
    assert "controller.type" in capsys.readouterr().err


@pytest.mark.parametrize("name, law", [("atan-output", "atan"), ("pd-fullstate", "pd"),
                                       ("ekf-nmpc", "nmpc"), ("ekf+backstepping", "backstepping")])
def test_compare_refuses_a_fully_actuated_law_on_the_otter(name, law):
    from shiptrack.studies.compare import compare

    with pytest.raises(ScenarioError) as err:
        compare("otter-waypoints", ["alos-fullstate", name], overrides=SHORT, figures=False)
    assert err.value.where == "--controllers"
    assert name in err.value.problem and law in err.value.problem
    assert "underactuated" in err.value.problem


def test_compare_cli_refusal_exit_2(tmp_path, capsys):
    from shiptrack.cli import main

    rc = main(["compare", "otter-waypoints", "--controllers", "alos-fullstate,pid-fullstate",
               "--out", str(tmp_path / "c")])
    assert rc == 2
    assert "pid-fullstate" in capsys.readouterr().err


def test_compare_runs_los_rows_on_the_otter():
    from shiptrack.studies.compare import compare

    comp = compare("otter-waypoints", ["los-fullstate", "alos-fullstate"],
                   overrides={"simulation.t_final": 5.0, "simulation.output_dt": 0.5},
                   figures=False)
    assert list(comp.rows["status"]) == ["ok", "ok"]
    assert comp.reference == "los-fullstate"


def test_los_takes_an_observer_estimate():
    from shiptrack.control.observers import ExtendedKalmanFilter

    sc = scenario_from_dict({**LOS, "observer.type": "ekf", "gnss.noise_std": 0.5,
                             "compass.noise_std": 0.01})
    assert isinstance(sc.sampled.controller, PathFollowing)
    assert isinstance(sc.sampled.observer, ExtendedKalmanFilter)


def test_tune_refuses_an_unknown_los_law_naming_the_key():
    """tune has a LOS space (tests/test_tune_los.py); a law it has none for is refused."""
    from shiptrack.studies.tune import free_parameters

    with pytest.raises(ScenarioError) as err:
        free_parameters({"controller.type": "los", "observer.type": "none",
                         "guidance.law": "xlos", "vessel.preset": "otter"})
    assert err.value.where == "guidance.law"


def test_otter_waypoints_compiled_matches_readable_over_60_s():
    """The compiled loop runs LOS (sim/compiled/blocks/los.py), the mission's table and the
    Otter's allocation: within 1e-6 m of the readable loop over 60 s (issue 21's test)."""
    from shiptrack import simulate

    runs = {e: simulate(load_scenario("otter-waypoints", {"simulation.t_final": 60.0,
                                                          "simulation.engine": e}))
            for e in ("reference", "fast")}
    assert runs["fast"].stats["engine"] == "compiled"
    assert runs["reference"].stats["engine"] != "compiled"
    assert all(r.status.value == "ok" for r in runs.values())
    gap = np.max(np.abs(runs["reference"].eta[:, :2] - runs["fast"].eta[:, :2]))
    assert gap < 1e-6
    assert np.max(np.abs(runs["fast"].tau_command[:, 1])) == 0.0
