"""``shiptrack tune`` and the stored tuned gains (issue 18, item 1)."""

from __future__ import annotations

import json
import math
from importlib import resources

import numpy as np
import pytest

from shiptrack.cli import main
from shiptrack.io import tuned
from shiptrack.io.scenario import load_scenario
from shiptrack.io.schema import ScenarioError
from shiptrack.studies import design as des
from shiptrack.studies import tune as tu

#: A short realistic-monohull problem (the compiled sampled loop, a few seconds).
SHORT = {"simulation.t_final": 60.0, "report.transient": 20.0}


def _stored_files() -> list[str]:
    folder = resources.files("shiptrack").joinpath("tuned")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


@pytest.fixture(scope="module")
def small():
    """pd-fullstate tuned on a short realistic-monohull with a small budget."""
    return tu.tune("realistic-monohull", "pd-fullstate", SHORT, None,
                   tu.TuneOptions(tuning_seeds=2, held_out_seeds=4, grid=3, refine=2))


def test_tuner_beats_the_rule_on_held_out_seeds_inside_the_bounds(small):
    d = small
    params = d["parameters"]
    assert [p["name"] for p in params] == ["controller.bandwidth[0]", "controller.bandwidth[1]",
                                           "controller.bandwidth[2]", "controller.damping"]
    # Every evaluated point, and the tuned one, inside the stated bounds.
    for e in [*d["evaluations"], d["predicted"]]:
        bw, z = e["gains"]["controller.bandwidth"], e["gains"]["controller.damping"]
        assert all(tu.BANDWIDTH_BOUNDS[0] <= w <= tu.BANDWIDTH_BOUNDS[1] for w in bw)
        assert tu.DAMPING_BOUNDS[0] <= z <= tu.DAMPING_BOUNDS[1]
    assert d["within_bounds"] is True
    # The first evaluation is the rule's point: the tuned cost is the least of all.
    assert d["evaluations"][0]["gains"] == d["rule_gains"]
    assert d["predicted"]["cost"]["mean"] == min(e["cost"]["mean"] for e in d["evaluations"])
    # On held-out seeds: the paired difference recomputed from the per-seed costs.
    a = d["held_out"]["tuned"]["cost"]["mean"]
    b = d["held_out"]["rule"]["cost"]["mean"]
    assert math.isclose(d["paired"]["cost"]["mean"], a - b, rel_tol=1e-9, abs_tol=1e-12)
    assert d["paired"]["cost"]["hi"] < 0 and d["verdict"] == "tuned better"
    # The cost is design's: the same weights and the scenario's thruster limits as budget.
    assert d["cost"]["weights"] == des.WEIGHTS
    assert d["cost"]["force_budget"] == [250e3, 50e3, 6.4e5]


def test_tuning_and_held_out_seeds_are_disjoint(small):
    from shiptrack.seeds import derive_key_seeds

    s = small["seeds"]
    assert s["keys"] and s["tuning_batch_seed"] != s["held_out_batch_seed"]
    a = derive_key_seeds(s["tuning_batch_seed"], s["tuning"], s["keys"])
    b = derive_key_seeds(s["held_out_batch_seed"], s["held_out"], s["keys"])
    for k in s["keys"]:
        assert not set(a[k].tolist()) & set(b[k].tolist())


def test_free_parameters_per_law():
    def names(over):
        return [p.name for p in tu.free_parameters(
            load_scenario("realistic-monohull", {**over, "controller.tuning": "bandwidth"}).config)]

    assert names({"controller.type": "pid"})[-1] == "controller.damping"
    assert names({"controller.type": "pd", "observer.type": "ekf"})[-1] == \
        "observer.bandwidth (factor)"
    assert names({"controller.type": "nmpc"}) == ["nmpc.error_scale (factor)"]
    p = tu.Param("controller.bandwidth", 1, 0.01, 10.0, True)
    assert p.of_x(5.0) == 10.0 and p.of_x(-9.0) == 0.01  # clipped to its bounds
    assert math.isclose(p.of_x(p.to_x(0.3)), 0.3)


def test_tuned_word_without_stored_gains_names_the_key(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[meta]\nname = "mine"\n[controller]\ntype = "pd"\ntuning = "tuned"\n'
                    '[simulation]\nt_final = 5.0\n')
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(path))
    assert exc.value.where == "controller.tuning" and "shiptrack tune" in str(exc.value)
    # A built-in with another problem (--set) has another fingerprint: refused too.
    with pytest.raises(ScenarioError) as exc:
        load_scenario("realistic-monohull", {"controller.type": "pd",
                                             "controller.tuning": "tuned",
                                             "gnss.noise_std": 0.1})
    assert exc.value.where == "controller.tuning"
    assert main(["-q", "run", str(path), "--out", str(tmp_path / "o")]) == 2
    with pytest.raises(ScenarioError) as exc:
        load_scenario("realistic-monohull", {"controller.tuning": "best"})
    assert exc.value.where == "controller.tuning" and "tuned" in str(exc.value)


@pytest.mark.parametrize("name", _stored_files())
def test_stored_gains_schema_and_provenance(name):
    data = tuned.stored(name)
    assert data["format"] == tuned.FORMAT and data["scenario"] == name
    cfg = load_scenario(name).config
    assert data["fingerprint"] == tuned.fingerprint(cfg)
    assert data["controllers"]
    for ctrl, e in data["controllers"].items():
        assert set(e["gains"]) <= set(tuned.TUNED_KEYS), ctrl
        assert e["command"].startswith(f"shiptrack tune {name} --controller {ctrl} ")
        assert e["seeds"]["tuning_batch_seed"] == des.TUNING_SEED
        assert e["seeds"]["held_out_batch_seed"] == des.HELD_OUT_SEED
        assert e["cost"]["weights"] == des.WEIGHTS and e["within_bounds"] is True
        assert e["held_out"]["verdict"] in ("tuned better", "tuned worse",
                                            "no clear difference", "same gains")
        assert all(len(p) == 2 for p in e["path"])
        # controller.tuning = "tuned" runs exactly these gains.
        from shiptrack.studies.compare import CONTROLLERS

        over = {k: v for k, v in CONTROLLERS[ctrl].overrides.items()
                if k != "controller.tuning"}
        got = load_scenario(name, {**over, "controller.tuning": "tuned"}).config
        for k, v in e["gains"].items():
            assert np.allclose(np.asarray(got[k], float), np.asarray(v, float),
                               rtol=1e-12), (ctrl, k)


def test_one_stored_row_is_recomputed():
    """pd-fullstate on realistic-monohull, rerun with the stored options: the same gains.

    The runs are seeded, so the search visits the same points; the tolerance is the
    refinement's (``xatol`` 0.01 in log10 bandwidth, 0.02 in damping).
    """
    data = tuned.stored("realistic-monohull")
    if data is None or "pd-fullstate" not in data["controllers"]:
        pytest.skip("no stored row for pd-fullstate on realistic-monohull")
    e = data["controllers"]["pd-fullstate"]
    d = tu.tune("realistic-monohull", "pd-fullstate", {}, None, tu.TuneOptions(**e["options"]))
    assert np.allclose(np.log10(d["gains"]["controller.bandwidth"]),
                       np.log10(e["gains"]["controller.bandwidth"]), atol=0.01)
    assert abs(d["gains"]["controller.damping"] - e["gains"]["controller.damping"]) <= 0.02
    assert d["command"] == e["command"]


def test_compare_tuning_words():
    from shiptrack.studies.compare import compare, controller_overrides

    cfg = load_scenario("realistic-monohull").config
    over, word = controller_overrides("pd-fullstate", None, cfg)
    assert word == ("tuned" if tuned.entry(cfg, "pd-fullstate") else "bandwidth")
    # every atan-* row sets its law and "no observer" itself (issue 21: on a scenario whose
    # own controller is not atan, e.g. dp-box's PID, the row still runs the atan law)
    law = {"controller.type": "atan", "observer.type": "none"}
    assert controller_overrides("atan-tuned", "tuned", cfg) == (
        {**law, "controller.tuning": "bandwidth"}, "bandwidth")
    assert controller_overrides("atan-output", "scenario", cfg) == (law, "scenario")
    assert controller_overrides("pd-fullstate", "scenario", cfg)[0]["controller.tuning"] == \
        "scenario"
    with pytest.raises(ScenarioError) as exc:
        compare("realistic-monohull", ["pd-fullstate"], tuning="best")
    assert exc.value.where == "--tuning"
    # --tuning bandwidth records the rule's gains in the rows.
    comp = compare("realistic-monohull", ["pd-fullstate"], tuning="bandwidth",
                   overrides={"simulation.t_final": 20.0, "report.transient": 5.0})
    row = comp.rows.iloc[0]
    assert row["tuning"] == "bandwidth"
    rule = load_scenario("realistic-monohull", {"controller.type": "pd",
                                                "controller.tuning": "bandwidth"}).config
    assert json.loads(row["gains"])["controller.bandwidth"] == pytest.approx(
        rule["controller.bandwidth"], rel=1e-12)
    assert "--tuning bandwidth" in comp.command()


def test_cli_tune_tiny_budget(tmp_path):
    out = tmp_path / "t"
    argv = ["-q", "tune", "realistic-monohull", "--controller", "pd-fullstate", "--out",
            str(out), "--set", "simulation.t_final=30.0", "--set", "report.transient=10.0",
            "--seeds", "1", "--held-out", "2", "--grid", "2", "--refine", "0"]
    assert main(argv) == 0
    d = json.loads((out / "tune.json").read_text())
    assert d["format"] == tu.FORMAT and set(d["gains"]) == {"controller.bandwidth",
                                                            "controller.damping"}
    assert (out / "tune.md").exists() and (out / "tune-path.png").exists()
    assert (out / "sweeps" / "grid-disturbed" / "manifest.json").exists()
    assert main(["-q", "tune", "realistic-monohull", "--controller", "pd-fullstate",
                 "--out", str(tmp_path / "u"), "--grid", "1"]) == 2
    assert main(["-q", "tune", "realistic-monohull", "--controller", "nope",
                 "--out", str(tmp_path / "v")]) == 2


def test_the_sweep_runs_a_law_the_compiled_loop_does_not_cover():
    """NMPC in a sweep chunk (how tune evaluates it): the readable loop, not an error row."""
    pytest.importorskip("casadi")
    from shiptrack.studies.sweep import _simulate_group

    sc = load_scenario("realistic-monohull", {"controller.type": "nmpc",
                                              "simulation.t_final": 0.3})
    (res,) = _simulate_group([sc], 1, sampled=True)
    assert res.status.value == "ok" and math.isclose(float(res.t[-1]), 0.3)


def test_compare_tune_tunes_a_changed_scenario_first(tmp_path):
    """``compare --tune`` on a scenario without stored gains: tuned, run and recorded."""
    import csv

    out = tmp_path / "c"
    argv = ["-q", "compare", "realistic-monohull", "--controllers", "pd-fullstate",
            "--set", "simulation.t_final=30.0", "--set", "report.transient=10.0",
            "--out", str(out), "--no-figures"]
    assert main([*argv, "--tuning", "tuned"]) == 2  # no stored gains for this problem
    assert main([*argv, "--tune", "--tuning", "bandwidth"]) == 2
    assert main([*argv, "--tune"]) == 0
    (row,) = list(csv.DictReader((out / "comparison.csv").open()))
    assert row["tuning"] == "tuned here (compare --tune)"
    rule = load_scenario("realistic-monohull", {"controller.type": "pd",
                                                "controller.tuning": "bandwidth",
                                                **SHORT}).config["controller.bandwidth"]
    assert json.loads(row["gains"])["controller.bandwidth"] != pytest.approx(rule)
    text = (out / "comparison.md").read_text()
    assert "--tune" in text and "tuned here" in text


def test_the_fingerprint_counts_the_problem_not_the_controller_or_new_default_keys():
    from shiptrack.io.schema import KEYS

    cfg = dict(load_scenario("realistic-monohull").config)
    fp = tuned.fingerprint(cfg)
    assert tuned.fingerprint({**cfg, "controller.k2": -7.0, "observer.type": "ekf",
                              "gnss.seed": 99, "simulation.output_dt": 1.0}) == fp
    at_default = next(k for k, v in cfg.items() if k.startswith("current.")
                      and k in KEYS and v == KEYS[k].default)
    assert tuned.fingerprint({k: v for k, v in cfg.items() if k != at_default}) == fp
    assert tuned.fingerprint({**cfg, "gnss.noise_std": 0.25}) != fp
    assert tuned.fingerprint({**cfg, "actuators.limit": [1e5, 5e4, 6.4e5]}) != fp


def test_over_budget_and_the_objective_rank_feasible_points_first():
    budget = (10.0, 20.0, math.inf)
    inside = {"status": "ok", "peak_tau_u_N": 10.0, "peak_tau_v_N": 5.0, "peak_tau_r_N_m": 1e9}
    over = {**inside, "peak_tau_v_N": 30.0}
    assert tu.over_budget([inside], budget) == 0.0
    assert tu.over_budget([inside, over], budget) == pytest.approx(0.5)
    assert tu.over_budget([{**inside, "status": "diverged"}], budget) == math.inf
    cheap_but_over = {"cost": {"mean": 0.1}, "over_budget": 0.5}
    dear_but_inside = {"cost": {"mean": 50.0}, "over_budget": 0.0}
    barely = {"cost": {"mean": 51.0}, "over_budget": tu.BUDGET_TOLERANCE / 2}
    ranked = sorted([cheap_but_over, dear_but_inside, barely], key=tu.objective)
    assert ranked == [dear_but_inside, barely, cheap_but_over]
    # An infeasible point: INFEASIBLE plus its excess (capped) plus its cost.
    assert tu.objective({"cost": {"mean": 9.0}, "over_budget": 0.1}) == pytest.approx(
        tu.INFEASIBLE + 0.1 + 9.0)
    assert tu.objective({"cost": {"mean": 1.0}, "over_budget": math.inf}) == pytest.approx(
        2 * tu.INFEASIBLE + 1.0)


@pytest.mark.parametrize("ctrl", ["pd-fullstate", "pid-fullstate", "backstepping-fullstate"])
def test_paper_fig1_stored_baselines_track_inside_atan_outputs_peak_force(ctrl):
    """Issue 18's done-when: on paper-fig1 every full-state baseline, tuned under the
    peak-force budget atan-output spends, tracks to under 0.1 m RMS in x and y.

    Checked by fresh runs, not by the stored numbers: atan-output's whole-run peak per
    axis (the scenario as given), then the stored gains' run."""
    from shiptrack.sim.engine import simulate
    from shiptrack.sim.metrics import evaluate
    from shiptrack.studies.compare import CONTROLLERS

    cols = ("peak_tau_u_N", "peak_tau_v_N", "peak_tau_r_N_m")
    budget = np.array([evaluate(simulate(load_scenario("paper-fig1")))[c] for c in cols])
    e = tuned.stored("paper-fig1")["controllers"][ctrl]
    assert e["cost"]["budget_is_constraint"] is True and e["within_budget"] is True
    assert np.allclose(e["cost"]["force_budget"], budget, rtol=1e-9)
    over = {k: v for k, v in CONTROLLERS[ctrl].overrides.items() if k != "controller.tuning"}
    m = evaluate(simulate(load_scenario("paper-fig1", {**over, "controller.tuning": "tuned"})))
    peaks = np.array([m[c] for c in cols])
    assert np.all(peaks <= budget * (1 + tu.BUDGET_TOLERANCE)), (peaks / budget).tolist()
    assert m["rms_e_x_m"] < 0.1 and m["rms_e_y_m"] < 0.1


def test_tuning_doc_holds_the_generated_stored_gains_tables():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "tuning.md").read_text()
    assert tu.stored_markdown() in text, (
        "regenerate: shiptrack.studies.tune.write_stored_markdown('docs/tuning.md')")
