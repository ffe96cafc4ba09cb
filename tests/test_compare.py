"""``shiptrack compare`` and ``docs/comparison.md`` (issue 10, items 5-6).

A comparison row is the separate run of the same overrides and seeds, number for
number; every controller runs the same seeds; the intervals are the textbook t
intervals; bad names and keys exit 2; and every verdict sentence of the committed
``docs/comparison.md`` holds in the table it cites (and a perturbed table fails).
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import shiptrack
from shiptrack.cli import main
from shiptrack.sim.metrics import column_of, display_name, evaluate
from shiptrack.sim.metrics import names as metric_names
from shiptrack.studies import comparison_doc
from shiptrack.studies.compare import (
    CONTROLLERS,
    VERDICT_METRICS,
    _ci,
    compare,
    intervals,
    paired,
)
from shiptrack.studies.rules import classify

DOC = Path(__file__).resolve().parents[1] / "docs" / "comparison.md"
SHORT_SAMPLED = ["simulation.t_final=15.0", "report.transient=5.0"]
SHORT_CONTINUOUS = ["simulation.t_final=3.0", "simulation.output_dt=0.05",
                    "report.transient=1.0"]


def _same(a, b) -> bool:
    """Equal numbers, or both undefined (None / NaN)."""
    undefined = [x is None or (isinstance(x, float) and math.isnan(x)) for x in (a, b)]
    return all(undefined) or (not any(undefined) and a == b)


@pytest.fixture(scope="module")
def sampled_comparison():
    return compare("realistic-monohull", ["atan-output", "ekf-pd"], seeds=2,
                   overrides=SHORT_SAMPLED)


def test_compare_equals_separate_runs(sampled_comparison, tmp_path, capsys):
    """Each row is the run of the name's overrides and the row's seeds, metric for metric."""
    comp = sampled_comparison
    rows = comp.rows[comp.rows["controller"] == "ekf-pd"]
    assert len(rows) == 2
    for _, row in rows.iterrows():
        seeds = [f"{k}={int(row[k])}" for k in comp.plan.keys]
        sets = SHORT_SAMPLED + CONTROLLERS["ekf-pd"].set_args() + seeds
        alone = evaluate(shiptrack.simulate(shiptrack.load_scenario("realistic-monohull", sets)))
        for col in metric_names():
            assert _same(row[col], alone[col]), (row["seed"], col, row[col], alone[col])
    # ... and the 'shiptrack run' of the same --set arguments writes the same metrics.
    row = rows.iloc[1]
    argv = ["run", "realistic-monohull", "--no-figures", "--out", str(tmp_path / "run")]
    for item in SHORT_SAMPLED + CONTROLLERS["ekf-pd"].set_args() + [
            f"{k}={int(row[k])}" for k in comp.plan.keys]:
        argv += ["--set", item]
    assert main(argv) == 0
    capsys.readouterr()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    for col in metric_names():
        assert _same(row[col], summary["metrics"][col]), col


def test_every_controller_runs_the_same_seeds(sampled_comparison):
    comp = sampled_comparison
    keys = list(comp.plan.keys)
    assert {"gnss.seed", "compass.seed", "wind.seed", "waves.seed"} <= set(keys)
    table = comp.rows.set_index(["controller", "seed"])[keys]
    assert (table.loc["atan-output"].to_numpy() == table.loc["ekf-pd"].to_numpy()).all()
    assert len(set(map(tuple, table.loc["ekf-pd"].to_numpy()))) == 2  # two different seeds
    # They are monte_carlo's seeds of the same base.
    base = shiptrack.load_scenario("realistic-monohull", SHORT_SAMPLED)
    for k, sc in enumerate(shiptrack.monte_carlo(base, 2, seed=0)):
        assert [sc.config[key] for key in keys] == list(table.loc[("ekf-pd", k)])


def test_a_scenario_without_randomness_runs_once(tmp_path):
    comp = compare("paper-fig1", ["atan-output", "pd-fullstate"], seeds=5,
                   overrides=SHORT_CONTINUOUS)
    assert comp.plan.deterministic and len(comp.rows) == 2
    assert "no randomness" in comp.plan.note and "--seeds 5 ignored" in comp.plan.note
    # The continuous disturbance is paired too: disturbance.seed per seed, same for both.
    comp2 = compare("paper-fig2", ["atan-output", "atan-fullstate"], seeds=2,
                    overrides=SHORT_CONTINUOUS)
    assert comp2.plan.keys == ("disturbance.seed",)
    seeds = comp2.rows.pivot(index="seed", columns="controller", values="disturbance.seed")
    assert (seeds["atan-output"] == seeds["atan-fullstate"]).all()
    assert seeds["atan-output"].nunique() == 2


def test_intervals_and_paired_differences_match_a_hand_computation():
    # mean 2.5, s = sqrt(5/3), t(0.975, 3) = 3.182446305284263 (tables): h = t s / 2
    n, mean, lo, hi = _ci(np.array([1.0, 2.0, 3.0, 4.0]), exact=False)
    h = 3.182446305284263 * math.sqrt(5.0 / 3.0) / 2.0
    assert n == 4 and mean == 2.5
    assert lo == pytest.approx(2.5 - h, rel=1e-12) and hi == pytest.approx(2.5 + h, rel=1e-12)
    assert _ci(np.array([7.0]), exact=True) == (1, 7.0, 7.0, 7.0)
    assert math.isnan(_ci(np.array([7.0]), exact=False)[2])
    df = pd.DataFrame({
        "controller": ["atan-output"] * 3 + ["pd-fullstate"] * 3,
        "seed": [0, 1, 2] * 2,
        "status": ["ok"] * 5 + ["diverged"],
        "rms_e_x_m": [1.0, 2.0, 4.0, 2.0, 2.5, 100.0],
    })
    st = intervals(df, ["rms_e_x_m"]).set_index("controller")
    assert st.loc["pd-fullstate", "runs_ok"] == 2 and st.loc["pd-fullstate", "mean"] == 2.25
    # Paired over seeds 0 and 1 (seed 2 of pd-fullstate diverged): d = [1.0, 0.5].
    d = paired(df, "atan-output", ["rms_e_x_m"]).iloc[0]
    h = 12.706204736174698 * math.sqrt(0.125) / math.sqrt(2.0)  # t(0.975, 1)
    assert d["n"] == 2 and d["mean"] == 0.75
    assert d["lo"] == pytest.approx(0.75 - h, rel=1e-12)
    assert d["ref_mean"] == 1.5 and d["pct"] == 50.0
    # classify(lo, hi, mean, reference mean, unit): 1 % of a 2 m mean is 0.02 m.
    assert classify(0.1, 0.2, 0.15, 2.0, "m") == "win"
    assert classify(-0.2, -0.1, -0.15, 2.0, "m") == "loss"
    assert classify(-0.1, 0.2, 0.05, 2.0, "m") == "tie"
    assert classify(0.01, 0.015, 0.0125, 2.0, "m") == "tie"  # 0.6 %: below the 1 % rule


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_compare_command_writes_the_table_and_figures(tmp_path, capsys):
    """A tiny real compare through the CLI: an output-feedback baseline and an oracle."""
    argv = ["compare", "paper-fig2", "--controllers", "atan-output,atan-fullstate,atan-tuned",
            "--seeds", "2", "--out", str(tmp_path)]
    for item in SHORT_CONTINUOUS:
        argv += ["--set", item]
    code, out, _ = run_cli(capsys, *argv)
    assert code == 0, out
    with open(tmp_path / "comparison.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    header = list(rows[0])
    assert header[:3] == ["controller", "seed", "group"] and "rms_e_x_m" in header
    assert set(metric_names()) <= set(header)
    assert "rms_tau_r_N_m" in header  # column names keep their unit spelling
    assert {r["controller"]: r["group"] for r in rows} == {
        "atan-output": "output feedback", "atan-tuned": "output feedback",
        "atan-fullstate": "oracles"}
    md = (tmp_path / "comparison.md").read_text()
    tables = comparison_doc.parse_tables(md)
    assert [(t.group, t.kind, t.columns) for t in tables.values()] == [
        ("output feedback", "metrics", ["atan-output", "atan-tuned"]),
        ("output feedback", "paired", ["atan-tuned"]),
        ("oracles", "metrics", ["atan-output", "atan-fullstate"]),
        ("oracles", "paired", ["atan-fullstate"])]
    assert "### Verdict: output feedback" in md and "### Verdict: oracles" in md
    assert tables[1].windows["rms_tau_late_u_N"] == "t ≥ 1 s"  # report.transient=1.0
    assert tables[1].units["rms_tau_late_r_N_m"] == "N m"
    assert comparison_doc.check(md) == []
    for name in ("errors", "commands", "xy", "pareto"):
        assert (tmp_path / f"comparison-{name}.png").stat().st_size > 1000


def test_controllers_lists_every_name(capsys):
    code, out, _ = run_cli(capsys, "controllers")
    assert code == 0
    for name in ("atan-output", "atan-fullstate", "pd-fullstate", "backstepping-fullstate",
                 "passive-pd", "passive-backstepping", "ekf-pd", "highgain-pd"):
        assert re.search(rf"^{name} ", out, re.M), name
    assert 'controller.type="pd"' in out


@pytest.mark.parametrize("argv, needle", [
    (["--controllers", "atan-output,nope"], "unknown controller 'nope'; valid: atan-output"),
    (["--controllers", "atan-output,ekf-pd"], "ekf-pd does not apply"),
    (["--controllers", "atan-output,atan-output"], "named twice"),
    (["--controllers", "atan-output", "--set", "bogus.key=1"], "bogus.key"),
    (["--controllers", "atan-output", "--set", "controller.k2=oops"], "controller.k2"),
    (["--controllers", "pd-fullstate", "--set", 'controller.type="pid"'],
     "set by the controller name pd-fullstate"),
    (["--controllers", "atan-output", "--seeds", "0"], "--seeds"),
])
def test_bad_names_and_keys_exit_2(tmp_path, capsys, argv, needle):
    code, _, err = run_cli(capsys, "compare", "paper-fig1", *argv, "--out", str(tmp_path))
    assert code == 2
    assert needle in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "comparison.csv").exists()


def test_unknown_names_list_every_valid_name(capsys, tmp_path):
    code, _, err = run_cli(capsys, "compare", "paper-fig1", "--controllers", "pid",
                           "--out", str(tmp_path))
    assert code == 2
    assert all(name in err for name in CONTROLLERS)


# --------------------------------------------------------------------------- the document


@pytest.fixture(scope="module")
def tiny_doc(tmp_path_factory) -> str:
    """The generator's page on one short scenario at 2 seeds: output feedback and oracles."""
    out = tmp_path_factory.mktemp("doc") / "comparison.md"
    return comparison_doc.generate(
        out, seeds=2, studies={"paper-fig2": ("atan-output", "atan-tuned", "atan-fullstate",
                                              "pd-fullstate")},
        overrides=SHORT_CONTINUOUS, log=lambda *_: None)


def test_the_generator_writes_a_page_its_checker_accepts(tiny_doc):
    text = tiny_doc
    assert comparison_doc.check(text) == []  # generate() refuses a page that fails it
    summary = [line for line in text.splitlines() if line.startswith("- **paper-fig2**")]
    assert [re.search(r"\(Table \d+, ([^)]+)\)", line).group(1) for line in summary] == [
        "output feedback", "oracles"]
    assert "![comparison-paper-fig2-pareto](images/comparison-paper-fig2-pareto.png)" in text
    tables = comparison_doc.parse_tables(text)
    assert [t.group for t in tables.values()] == ["output feedback"] * 2 + ["oracles"] * 2
    # Units are written "N m": the tables and sentences show a metric without its
    # column's unit suffix (the convention sentence names one column to say so).
    assert "_N_m" not in text.replace("`rms_tau_late_r_N_m`", "")
    assert "| `rms_tau_late_r` | N m |" in text
    assert tables[1].units["rms_tau_late_r_N_m"] == "N m"  # read back as the column


def test_display_names_map_back_to_the_columns():
    assert display_name("rms_tau_late_r_N_m") == "rms_tau_late_r"
    assert display_name("iae_psi_rad_s") == "iae_psi"
    for col in metric_names():
        assert column_of(display_name(col)) == col and column_of(col) == col
    assert len({display_name(c) for c in metric_names()}) == len(metric_names())
    with pytest.raises(KeyError, match="not a metric column"):
        column_of("rms_tau_late_q")


def test_the_doc_covers_four_scenarios_at_20_seeds_with_commands():
    text = DOC.read_text()
    for scenario in comparison_doc.STUDIES:
        section = text.split(f"## Comparison: {scenario}\n", 1)[1].split("\n## Comparison", 1)[0]
        assert f"`shiptrack compare {scenario} --controllers" in section
        seeds = re.search(r"--seeds (\d+)", section)
        assert seeds and int(seeds.group(1)) >= 20
        assert ("20 seeds per controller" in section or "no randomness" in section)
        images = re.findall(r"\]\((images/[^)]+)\)", section)
        assert any(i.endswith("-pareto.png") for i in images)
        for image in images:
            assert (DOC.parent / image).is_file(), image
    assert "python -m shiptrack.studies.comparison_doc" in text


def test_every_verdict_claim_holds_in_the_table_it_cites():
    text = DOC.read_text()
    assert comparison_doc.check(text) == []
    bullets = [line for line in text.splitlines() if line.startswith("- `")]
    assert len(bullets) >= 4 * len(VERDICT_METRICS)
    assert "### Oracles" in text and "N_m" not in text.replace("_N_m`", "")


def _first_win(text: str) -> tuple[str, str, str]:
    """``(table number, metric, controller)`` of the first claimed win."""
    m = re.search(r"^- `([^`]+)` \(Table (\d+)\): \S+ wins against `([^`]+)`", text, re.M)
    assert m is not None
    return m.group(2), m.group(1), m.group(3)


def test_a_perturbed_table_fails_the_check(tiny_doc):
    text = tiny_doc
    number, metric, name = _first_win(text)
    tables = comparison_doc.parse_tables(text)
    cell = tables[int(number)].cells[(name, column_of(metric))]
    # Make the win a loss in the table: every number of the cell negated.
    flipped = re.sub(r"(?<![\de.])([+-])(?=\d)", lambda m: "-" if m.group(1) == "+" else "+",
                     cell)
    assert flipped != cell
    row_start = f"| `{metric}` |"
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines)
              if line.startswith(row_start) and cell in line
              and i > text[: text.index(f"**Table {number}**")].count("\n"))
    lines[at] = lines[at].replace(cell, flipped, 1)
    problems = comparison_doc.check("\n".join(lines))
    assert any("says win" in p for p in problems), problems
    # A count that does not add up, and a quoted number that is not the table's, fail too.
    count = re.search(r"^- Count \(Table \d+\): of (\d+) comparisons", text, re.M)
    bad = text.replace(count.group(0), count.group(0).replace(count.group(1),
                                                               str(int(count.group(1)) + 1)))
    assert comparison_doc.check(bad)
    quoted = re.search(r"wins against `[^`]+` \(([+-][^ ]+) ", text)
    bad = text.replace(quoted.group(0), quoted.group(0).replace(quoted.group(1), "+1234"), 1)
    assert comparison_doc.check(bad)
    # A summary that pools the oracles into the output-feedback count fails.
    line = next(x for x in text.splitlines() if x.startswith("- **paper-fig2** (Table 2"))
    fam = re.search(r"tracking error: wins (\d+), loses (\d+) of (\d+)", line)
    pooled = line.replace(fam.group(0), f"tracking error: wins {fam.group(1)}, loses "
                                         f"{fam.group(2)} of {2 * int(fam.group(3))}")
    assert any("tracking error says" in p for p in comparison_doc.check(text.replace(line,
                                                                                     pooled)))


def test_commands_figure_draws_a_chattering_trace_thin_and_under():
    """The comparison's command figure: the chattering command under the smooth ones."""
    from types import SimpleNamespace

    from matplotlib.figure import Figure

    from shiptrack.studies.compare import CHATTER, _colors, commands_figure, roughness

    t = np.linspace(0.0, 10.0, 101)
    smooth = np.column_stack([np.sin(t), np.cos(t), np.sin(2 * t)]) * 2e5
    chatter = np.where(np.arange(t.size) % 2 == 0, 1.2e6, -1.2e6)[:, None] * np.ones(3)
    runs = {"a": SimpleNamespace(t=t, tau=smooth, tau_command=smooth),
            "b": SimpleNamespace(t=t, tau=chatter, tau_command=chatter)}
    comp = SimpleNamespace(names=["a", "b"], reference="a", runs=runs)
    # Independent values: a sign flip every sample steps the whole range each time.
    assert roughness(chatter[:, 0]) == pytest.approx(1.0)
    assert roughness(smooth[:, 0]) < CHATTER
    assert roughness(np.full(5, 3.0)) == 0.0
    fig = commands_figure(comp, _colors(comp.names, "a"), "title")
    assert isinstance(fig, Figure)
    for ax in fig.axes:
        lines = {line.get_gid(): line for line in ax.get_lines()}
        assert lines["b"].get_zorder() < lines["a"].get_zorder()
        assert lines["b"].get_linewidth() < lines["a"].get_linewidth()
        assert lines["b"].get_alpha() < 1.0 and lines["a"].get_alpha() in (None, 1.0)
        np.testing.assert_allclose(lines["b"].get_ydata(), chatter[:, 0] / 1e6)
    labels = [x.get_text() for x in fig.axes[0].get_legend().get_texts()]
    assert labels == ["a", "b (chatters)"]
