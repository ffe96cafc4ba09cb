"""How ``shiptrack compare`` reports (issue 18, item 5), on constructed tables.

Each rule is checked on numbers made up for it, so that the expected verdict is
known by hand: the physical floors of percentages, the 1 % rule on unrounded
values (0.96 % against 1.04 %), the largest-loss tie-break, oracles kept apart,
failure rates with their seeds, the metric windows, the "N m" unit, and the
Pareto figure.  ``comparison_doc.check`` must accept every generated page and
reject the same page edited to say something its tables do not.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

from shiptrack.sim.metrics import display_name
from shiptrack.studies import compare_report as cr
from shiptrack.studies import comparison_doc, rules
from shiptrack.studies.compare import (
    VERDICT_METRICS,
    Comparison,
    SeedPlan,
    markdown,
    paired,
    pareto_figure,
    pareto_points,
)

COLS = list(VERDICT_METRICS)


def _comparison(values: dict[str, list[dict[str, float]]], *, exact: bool = False,
                statuses: dict[str, list[str]] | None = None, base: float = 1e3,
                transient: float = 5.0) -> Comparison:
    """A comparison whose rows are ``values[name][seed]`` (every other metric ``base``)."""
    names = list(values)
    rows = []
    for n in names:
        for k, over in enumerate(values[n]):
            status = (statuses or {}).get(n, ["ok"] * len(values[n]))[k]
            row = {"controller": n, "seed": k, "group": cr.group_of(n), "status": status}
            row.update({c: base for c in COLS})
            row.update(over)
            rows.append(row)
    seeds = len(next(iter(values.values())))
    plan = (SeedPlan((), [{}], True, False, 0, "the scenario has no randomness", None) if exact
            else SeedPlan(("gnss.seed",), [{}] * seeds, False, True, 0,
                          f"{seeds} seeds per controller", seeds))
    return Comparison("synthetic", names, "atan-output", plan, {}, pd.DataFrame(rows),
                      how={n: "by hand" for n in names}, transient=transient)


def _page(comp: Comparison) -> str:
    return markdown(comp, COLS)


def _bullet(text: str, metric: str, table: int) -> str:
    return next(line for line in text.splitlines()
                if line.startswith(f"- `{display_name(metric)}` (Table {table}):"))


# --------------------------------------------------------------------------- the rules


def test_floors_and_thresholds_by_hand():
    assert rules.floor_of("m") == 1e-3 and rules.floor_of("rad") == 1e-4
    assert rules.floor_of("N") == 1.0 and rules.floor_of("N m") == 1.0
    with pytest.raises(KeyError, match="no physical floor for the unit 'furlong'"):
        rules.floor_of("furlong")
    assert not rules.relative(7.5e-10, "m") and rules.relative(2e-3, "m")
    assert not rules.relative(1e-3, "m")  # "above" the floor, strictly
    assert rules.threshold(7.5e-10, "m") == pytest.approx(1e-5)  # 1 % of the floor
    assert rules.threshold(2.0, "m") == pytest.approx(0.02)  # 1 % of the mean
    # Below the floor the rule reads the absolute difference against 1 % of the floor.
    assert rules.classify(0.5, 0.6, 0.55, 7.5e-10, "m") == "win"
    assert rules.classify(2e-6, 3e-6, 2.5e-6, 7.5e-10, "m") == "tie"  # 2.5 um < 10 um
    assert rules.classify(-0.2, -0.1, -0.15, 1.0, "N") == "loss"
    assert rules.classify(-0.1, 0.2, 0.05, 1.0, "m") == "tie"  # interval across 0
    assert rules.classify(math.nan, math.nan, 0.5, 1.0, "m") == "tie"  # one random run


def test_every_metric_unit_has_a_floor():
    from shiptrack.sim.metrics import METRICS

    units = {u for m in METRICS.values() for u in m.units}
    assert units <= set(rules.FLOORS), sorted(units - set(rules.FLOORS))


def test_the_one_percent_rule_reads_unrounded_values_and_prints_its_side():
    # 0.96 % rounds to "+1.0 %" at one decimal: it must print "+0.96 %" and be a tie.
    assert rules.classify(0.96, 0.96, 0.96, 100.0, "m") == "tie"
    assert rules.fmt_pct(0.96) == "+0.96 %"
    assert rules.classify(1.04, 1.04, 1.04, 100.0, "m") == "win"
    assert rules.fmt_pct(1.04) == "+1.0 %"
    assert rules.fmt_pct(0.996) == "+0.996 %"  # "+1.0" and "+1.00" would both mislead
    assert rules.fmt_pct(-0.999) == "-0.999 %" and rules.fmt_pct(-1.0) == "-1.0 %"
    assert rules.fmt_pct(35.14) == "+35.1 %" and rules.fmt_pct(32900.0) == "+3.29e+04 %"
    # An absolute difference keeps its side of 1 % of the floor (1e-5 m) the same way.
    assert rules.fmt_signed(9.99996e-6, 1e-5) == "+9.99996e-06"
    assert rules.fmt_signed(0.5919) == "+0.5919"
    comp = _comparison({"atan-output": [{"rms_e_x_m": 100.0, "rms_e_y_m": 100.0}],
                        "atan-tuned": [{"rms_e_x_m": 100.96, "rms_e_y_m": 101.04}]},
                       exact=True)
    text = _page(comp)
    cells = comparison_doc.parse_tables(text)[2].cells
    assert cells[("atan-tuned", "rms_e_x_m")] == "+0.96 (+0.96 %)"
    assert cells[("atan-tuned", "rms_e_y_m")] == "+1.04 (+1.0 %)"
    assert "shows no clear difference from `atan-tuned`" in _bullet(text, "rms_e_x_m", 2)
    assert "wins against `atan-tuned` (+1.04 m, +1.0 %)" in _bullet(text, "rms_e_y_m", 2)
    assert comparison_doc.check(text) == []
    # The page as the old rule printed it (+1.0 % called a tie) fails the check.
    bad = text.replace("+0.96 (+0.96 %)", "+0.96 (+1.0 %)")
    assert any("says tie against atan-tuned" in p for p in comparison_doc.check(bad))


def test_percentages_only_above_the_floor():
    # paper-fig1's case: atan-output's RMS y error is 7.5e-10 m, pd's 0.59 m.
    comp = _comparison({"atan-output": [{"rms_e_y_m": 7.529e-10, "rms_e_psi_rad": 2e-4}],
                        "atan-tuned": [{"rms_e_y_m": 0.5919, "rms_e_psi_rad": 3e-4}]},
                       exact=True)
    text = _page(comp)
    cells = comparison_doc.parse_tables(text)[2].cells
    assert cells[("atan-tuned", "rms_e_y_m")] == "+0.5919 (ref < 0.001 m)"
    assert cells[("atan-tuned", "rms_e_psi_rad")] == "+0.0001 (+50.0 %)"  # 2e-4 > 1e-4 rad
    assert "e+" not in cells[("atan-tuned", "rms_e_y_m")]  # no "+7.86e+10 %"
    assert "`atan-tuned` (+0.5919 m, ref < 0.001 m)" in _bullet(text, "rms_e_y_m", 2)
    assert comparison_doc.check(text) == []
    d = paired(comp.rows, "atan-output", ["rms_e_y_m"], exact=True).iloc[0]
    assert math.isnan(d["pct"]) and d["mean"] == pytest.approx(0.5919 - 7.529e-10)
    # A percentage slipped in against the sub-floor mean fails the check.
    bad = text.replace("+0.5919 (ref < 0.001 m)", "+0.5919 (+7.86e+10 %)")
    assert any("below the floor" in p for p in comparison_doc.check(bad))
    # ... and so does a missing percentage against a mean above the floor.
    bad = text.replace("+0.0001 (+50.0 %)", "+0.0001 (ref < 0.0001 rad)")
    assert any("no percentage" in p for p in comparison_doc.check(bad))


def test_largest_loss_breaks_printed_ties_on_the_unrounded_value():
    """paper-fig1's peak surge force: -90.02 % and -90.00 % both print "-90.0 %"; the old
    summary took the first name alphabetically, the smaller loss."""
    ref = 4.32e6
    comp = _comparison({"atan-output": [{"peak_tau_u_N": ref}],
                        "ekf-pd": [{"peak_tau_u_N": ref - 3.888e6}],  # -90.000 %
                        "passive-pd": [{"peak_tau_u_N": ref - 3.889e6}]},  # -90.023 %
                       exact=True)
    diffs = paired(comp.rows, "atan-output", COLS, exact=True)
    worst = cr.largest(diffs, COLS, "loss")
    assert (worst.controller, worst.metric) == ("passive-pd", "peak_tau_u_N")
    [sec] = [s for s in cr.sections(comp.names, "atan-output") if s.paired_table]
    [line] = comparison_doc._summary_lines(comp, diffs, sec, COLS)
    assert "Largest loss: against `passive-pd` on `peak_tau_u` (-90.0 %)." in line
    text = _page(comp) + "\n" + line + "\n"
    assert comparison_doc.check(text) == []
    # Naming a loss that is not the largest, even at the printed precision, fails.
    comp2 = _comparison({"atan-output": [{"peak_tau_u_N": ref}],
                         "ekf-pd": [{"peak_tau_u_N": ref - 3.0e6}],
                         "passive-pd": [{"peak_tau_u_N": ref - 3.889e6}]}, exact=True)
    bad = _page(comp2) + "\n" + line.replace("`passive-pd`", "`ekf-pd`") + "\n"
    assert any("largest loss is passive-pd" in p for p in comparison_doc.check(bad))


def test_oracles_are_a_section_of_their_own_and_never_pooled():
    names = ["atan-output", "atan-tuned", "pd-fullstate", "passive-pd", "pid-fullstate"]
    comp = _comparison({n: [{"rms_e_x_m": 1.0 if n == "atan-output" else 2.0}] for n in names},
                       exact=True)
    secs = cr.sections(names, "atan-output")
    assert [(s.group, s.names, s.metrics_table, s.paired_table) for s in secs] == [
        ("output feedback", ("atan-output", "atan-tuned", "passive-pd"), 1, 2),
        ("oracles", ("atan-output", "pd-fullstate", "pid-fullstate"), 3, 4)]
    assert set(comp.rows.loc[comp.rows["controller"].str.endswith("-fullstate"), "group"]) \
        == {"oracles"}
    text = _page(comp)
    tables = comparison_doc.parse_tables(text)
    assert tables[2].columns == ["atan-tuned", "passive-pd"] and tables[2].group == \
        "output feedback"
    assert tables[4].columns == ["pd-fullstate", "pid-fullstate"] and tables[4].group == \
        "oracles"
    n = len(COLS)
    for t in (2, 4):  # each table counts its own two controllers on every metric
        assert (f"- Count (Table {t}): of {2 * n} comparisons, atan-output wins 2, loses 0, "
                f"no clear difference in {2 * n - 2}.") in text
    assert "## Oracles" in text and "Not counted with the output-feedback rows" in text
    assert comparison_doc.check(text) == []
    # An oracle column moved into the output-feedback table fails the check.
    bad = text.replace("`passive-pd`", "`pd-fullstate`", 2)
    assert any("an oracle" in p for p in comparison_doc.check(bad))
    # Without output-feedback baselines the reference's own table stands alone.
    alone = cr.sections(["atan-output", "pd-fullstate"], "atan-output")
    assert [(s.group, s.paired_table) for s in alone] == [("output feedback", None),
                                                          ("oracles", 3)]


def test_failure_rate_seeds_and_means_over_ok_runs():
    x = [1.0, 2.0, 3.0, 4.0, 5.0]
    comp = _comparison({"atan-output": [{"rms_e_x_m": 1.0} for _ in x],
                        "passive-pd": [{"rms_e_x_m": v} for v in x]},
                       statuses={"passive-pd": ["ok", "diverged", "ok", "filter_singular",
                                                "ok"]})
    f = rules.failures(comp.rows[comp.rows["controller"] == "passive-pd"]["status"])
    assert (f.count, f.ok, f.rate) == (2, 3, 0.4)
    assert f.rate_text() == "2 of 5 (40 %)"
    assert f.seeds_text() == "diverged at seed 1; filter_singular at seed 3"
    text = _page(comp)
    t1 = comparison_doc.parse_tables(text)[1]
    assert t1.runs == {"atan-output": (5, 5), "passive-pd": (3, 5)}
    assert t1.cells[("passive-pd", "rms_e_x_m")].startswith("3 ± ")  # mean of 1, 3, 5
    assert ("- Runs failed (Table 1): `passive-pd` failed 2 of 5 (40 %): diverged at seed 1; "
            "filter_singular at seed 3; its means are over its 3 ok runs") in text
    # The paired difference is over seeds 0, 2, 4: d = 0, 2, 4, mean 2.
    assert comparison_doc.parse_tables(text)[2].cells[("passive-pd", "rms_e_x_m")] \
        .startswith("+2 [")
    assert comparison_doc.check(text) == []
    sentence = next(line for line in text.splitlines() if line.startswith("- Runs failed"))
    assert any("no sentence says so" in p
               for p in comparison_doc.check(text.replace(sentence, "")))
    assert any("failed 2 of 5" in p
               for p in comparison_doc.check(text.replace("at seed 3", "at seeds 3, 4")))
    with pytest.raises(ValueError, match="5 statuses but 4 seeds"):
        rules.failures(["ok"] * 5, [0, 1, 2, 3])


def test_windows_and_units_are_stated_per_row():
    comp = _comparison({"atan-output": [{}], "atan-tuned": [{}]}, exact=True, transient=20.0)
    text = _page(comp)
    t1 = comparison_doc.parse_tables(text)[1]
    assert t1.windows["rms_e_x_m"] == "t ≥ 20 s" and t1.windows["rms_tau_late_u_N"] == \
        "t ≥ 20 s"
    assert t1.windows["peak_tau_late_r_N_m"] == "t ≥ 20 s"
    assert t1.windows["iae_x_m_s"] == "whole run" and t1.windows["peak_tau_u_N"] == "whole run"
    assert t1.units["rms_tau_late_r_N_m"] == "N m"  # the column name keeps its "_N_m"
    assert "N_m)" not in text and "| N_m |" not in text
    assert "after the transient" in text and "whole-run peak force" in text


# --------------------------------------------------------------------------- the Pareto figure


def test_pareto_points_are_the_rms_of_the_vectors_with_intervals(tmp_path):
    ux, vy = [3.0, 6.0], [4.0, 8.0]  # |(3, 4)| = 5, |(6, 8)| = 10
    comp = _comparison({
        "atan-output": [{"rms_tau_late_u_N": u, "rms_tau_late_v_N": v, "rms_e_x_m": 0.3,
                         "rms_e_y_m": 0.4} for u, v in zip(ux, vy, strict=True)],
        "pd-fullstate": [{"rms_tau_late_u_N": 30.0, "rms_tau_late_v_N": 40.0,
                          "rms_e_x_m": 0.6, "rms_e_y_m": 0.8}] * 2})
    pts = pareto_points(comp)
    assert pts["atan-output"].force[0] == pytest.approx(7.5)
    h = 12.706204736174698 * np.std([5.0, 10.0], ddof=1) / math.sqrt(2)  # t(0.975, 1)
    assert pts["atan-output"].force[2] == pytest.approx(7.5 + h)
    assert pts["atan-output"].error[0] == pytest.approx(0.5)
    assert pts["pd-fullstate"].force[:1] == (50.0,) and pts["pd-fullstate"].n == 2
    path = pareto_figure(comp, tmp_path / "p.png")
    assert path.stat().st_size > 1000
    # The hook for tuning paths: points per controller, the compared point marked.
    path2 = pareto_figure(comp, tmp_path / "q.png",
                          paths={"atan-output": [(20.0, 2.0), (10.0, 1.0)]})
    assert path2.stat().st_size > 1000
    with pytest.raises(ValueError, match="paths for controllers not compared: \\['nope'\\]"):
        pareto_figure(comp, tmp_path / "r.png", paths={"nope": [(1.0, 1.0)]})


def test_check_reads_its_own_floors_not_the_cells():
    comp = _comparison({"atan-output": [{"rms_e_y_m": 5e-4}], "atan-tuned": [{}]}, exact=True)
    text = _page(comp)
    assert "(ref < 0.001 m)" in text
    bad = text.replace("(ref < 0.001 m)", "(ref < 1 m)")
    assert any("the stated floor is 0.001 m" in p for p in comparison_doc.check(bad))
    assert re.search(r"physical floor of the unit \(0\.001 m, 0\.0001 rad, 1 N, 1 N m", text)


def test_check_refuses_a_page_in_the_old_format():
    """The page of de9567a's format (one pooled table pair, no unit or window column)."""
    old = ("**Table 2** (paper-fig1: paired differences, controller − atan-output)\n\n"
           "| metric | `pd-fullstate` |\n|---|---:|\n"
           "| `rms_e_y_m` (m) | +0.5919 (+7.86e+10 %) |\n\n"
           "- `rms_e_y_m` (Table 2): atan-output wins against `pd-fullstate` (+0.5919 m, "
           "+7.86e+10 %).\n")
    problems = comparison_doc.check(old)
    assert any("not a caption of the current format" in p for p in problems)
    assert any("cites no paired-differences table" in p for p in problems)
