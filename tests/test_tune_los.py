"""``shiptrack tune`` on LOS path following (issue 21 follow-up): the guidance.* search space."""

from __future__ import annotations

import math

import pytest

from shiptrack.io.scenario import load_scenario
from shiptrack.io.schema import ScenarioError
from shiptrack.sim.engine import simulate
from shiptrack.sim.metrics import evaluate
from shiptrack.studies import tune as tu

#: A short otter-waypoints (the first leg; the compiled sampled loop, well under a second a run).
SHORT = {"simulation.t_final": 60.0, "report.transient": 10.0}
#: The Otter's length, m (src/shiptrack/vessels/otter.toml [dimensions]; otter.py's L).
OTTER_LENGTH = 2.0


@pytest.fixture(scope="module")
def alos():
    """alos-fullstate tuned on the short otter-waypoints with a tiny budget."""
    return tu.tune("otter-waypoints", "alos-fullstate", SHORT, None,
                   tu.TuneOptions(tuning_seeds=1, held_out_seeds=1, grid=2, refine=1,
                                  samples=1))


def _cross_track(gains: dict) -> tuple[float, dict]:
    """An independent run of the scenario with ``gains``: its cross-track RMS and metrics."""
    m = evaluate(simulate(load_scenario("otter-waypoints", {**SHORT, **gains})))
    return float(m["cross_track_rms_m"]), m


def test_los_space_per_law_from_the_keys():
    names = {law: [p.key for p in tu.free_parameters(
        load_scenario("otter-waypoints", {"guidance.law": law}).config)]
        for law in ("los", "ilos", "alos")}
    assert names == {
        "los": ["guidance.lookahead", "guidance.heading_bandwidth"],
        "ilos": ["guidance.lookahead", "guidance.kappa", "guidance.heading_bandwidth"],
        "alos": ["guidance.lookahead", "guidance.gamma", "guidance.heading_bandwidth"]}
    p = tu.free_parameters(load_scenario("otter-waypoints").config)[0]
    # 1.5 to 10 ship lengths of the 2 m Otter.
    assert (p.low, p.high, p.log) == (1.5 * OTTER_LENGTH, 10 * OTTER_LENGTH, True)


def test_tuned_gains_inside_bounds_and_no_worse_than_the_start(alos):
    d = alos
    assert d["law"] == "los" and d["cost"]["error"].startswith("cross_track")
    bounds = {p["key"]: (p["low"], p["high"]) for p in d["parameters"]}
    assert set(bounds) == {"guidance.lookahead", "guidance.gamma", "guidance.heading_bandwidth"}
    assert bounds["guidance.gamma"] == tu.GAMMA_BOUNDS
    assert bounds["guidance.heading_bandwidth"] == tu.HEADING_BANDWIDTH_BOUNDS
    for e in [*d["evaluations"], d["predicted"]]:
        for k, (lo, hi) in bounds.items():
            assert lo <= e["gains"][k] <= hi, (k, e["gains"])
    assert d["within_bounds"] is True
    # The start point is the scenario's own guidance values.
    assert d["rule_gains"] == {"guidance.lookahead": 10.0, "guidance.gamma": 0.005,
                               "guidance.heading_bandwidth": 2.5}
    assert d["evaluations"][0]["gains"] == d["rule_gains"]
    # Independent re-runs (load_scenario + simulate + evaluate) of both gain sets.
    ct_tuned, _ = _cross_track(d["gains"])
    ct_start, _ = _cross_track(d["rule_gains"])
    assert math.isfinite(ct_tuned) and math.isfinite(ct_start)
    assert ct_tuned <= ct_start
    # The report's cross-track error is the runs' own (full-state LOS ignores the sensors'
    # seeds, and the current is constant, so the seeded runs are these runs).
    assert math.isclose(d["held_out"]["tuned"]["error_m"]["mean"], ct_tuned, rel_tol=1e-6)
    assert math.isclose(d["held_out"]["rule"]["error_m"]["mean"], ct_start, rel_tol=1e-6)
    # The objective's error term is that RMS in the position band (report.settle_position).
    band = load_scenario("otter-waypoints").config["report.settle_position"]
    assert math.isclose(d["held_out"]["tuned"]["E_d"]["mean"], ct_tuned / band, rel_tol=1e-6)
    assert d["held_out"]["tuned"]["cost"]["mean"] <= d["held_out"]["rule"]["cost"]["mean"]
    assert d["verdict"] in ("tuned better", "same gains")


def test_markdown_names_the_cross_track_objective(alos):
    text = tu.markdown({**alos, "wall_s": 1.0})
    assert "cross-track RMS" in text and "guidance.lookahead" in text


def test_invalid_combinations_are_refused():
    # A fully actuated law on the underactuated Otter: refused before any run.
    with pytest.raises(ScenarioError, match="controller.type|underactuated"):
        tu.tune("otter-waypoints", "pd-fullstate", SHORT, None,
                tu.TuneOptions(tuning_seeds=1, held_out_seeds=1, grid=2, refine=0, samples=0))
    with pytest.raises(ScenarioError, match="no-such-controller|controller"):
        tu.tune("otter-waypoints", "no-such-controller", SHORT)
    cfg = dict(load_scenario("otter-waypoints").config)
    # A law tune has no space for (the schema refuses it in a scenario; the space says so too).
    with pytest.raises(ScenarioError, match=r"guidance\.law.*valid"):
        tu.free_parameters({**cfg, "guidance.law": "xlos"})
    # No vessel length: the lookahead's bounds (ship lengths) are unknown.
    with pytest.raises(ScenarioError, match=r"guidance\.lookahead.*length"):
        tu.free_parameters({**cfg, "vessel.preset": "", "vessel.file": ""})
