"""``shiptrack robustness``: sweep specs shipped with the package, a page whose every
finding is generated from its tables and checked against them (issue 11, item 5)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from shiptrack.cli import main
from shiptrack.studies import robustness as rob
from shiptrack.studies.sweep import expand

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "robustness.md"


def _cited(text: str) -> list[rob.Ref]:
    tables = rob.parse_tables(text)
    return list(dict.fromkeys(r for f in rob.findings(tables) for r in f.cites))


def _perturb(text: str, ref: rob.Ref, factor: float = 1.5) -> str:
    """``text`` with the cell of ``ref`` scaled by ``factor`` (mean and interval)."""
    title = rob.TABLES[ref.table]
    head, _, rest = text.partition(f"\n#### {title}\n")
    lines = rest.split("\n")
    header = next(ln for ln in lines if ln.startswith("| k2 |"))
    col = [h.strip() for h in header.strip("|").split("|")].index(rob.COLUMNS[ref.column][0])
    for i, line in enumerate(lines):
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == f"{ref.k2:g}":
            cell = rob._parse_cell(cells[col])
            new = rob.Cell(cell.mean * factor, cell.lo * factor, cell.hi * factor)
            if cell.mean == 0:
                new = rob.Cell(1.0, 0.9, 1.1)
            cells[col] = rob._cell_text(new)
            lines[i] = "| " + " | ".join(cells) + " |"
            return head + f"\n#### {title}\n" + "\n".join(lines)
    raise AssertionError(f"no row k2 = {ref.k2:g} in {title}")


# --------------------------------------------------------------------------- the specs


def test_one_shipped_spec_per_table_with_at_least_20_seeds():
    folder = ROOT / "src" / "shiptrack" / "sweeps"
    assert sorted(p.name for p in folder.glob("robustness-*.toml")) == sorted(
        f"robustness-{s}.toml" for s in rob.TABLES)
    for stem in rob.TABLES:
        sweep = expand(rob.spec(stem))  # every point loads (keys and values checked)
        assert sweep.seeds >= 20, stem
        assert sweep.varied == ["controller.k2"], stem
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "sweeps/*.toml" in pyproject["tool"]["setuptools"]["package-data"]["shiptrack"]


# --------------------------------------------------------------------------- the committed page


def test_committed_page_states_exactly_the_findings_its_tables_support():
    text = PAGE.read_text()
    assert rob.check_page(text) == []
    tables = rob.parse_tables(text)
    assert set(tables) == set(rob.TABLES)
    for table in tables.values():
        assert all(n >= 20 for _, n in table.ok.values())
    stated = rob.findings(tables)
    assert len(stated) >= 5
    for f in stated:
        assert f.holds(tables)
        assert f.text(tables) in text
        for ref in f.cites:  # every cited cell is in the page
            assert ref.k2 in tables[ref.table].rows and ref.column in \
                tables[ref.table].rows[ref.k2]
    # the regeneration command, the time it took and the seeds are in the header
    assert "`shiptrack robustness --out docs/robustness.md` in " in text
    assert re.search(r"30 seeds per row \(sweep seed 0\)", text)


def test_the_page_credits_the_largest_gains_to_the_law_the_sampled_loop_runs():
    text = PAGE.read_text()
    assert rob.deadbeat_note(rob.parse_tables(text)) in text
    assert "71.4 %" in text  # gains.deadbeat_fraction(monohull, -3e6, 0.1) in surge
    assert "paper's -3e6" not in text


def test_check_fails_on_every_perturbed_cited_cell():
    text = PAGE.read_text()
    refs = _cited(text)
    assert refs
    for ref in refs:
        assert rob.check_page(_perturb(text, ref)) != [], ref


def test_check_fails_on_an_edited_sentence_and_on_a_claim_that_no_longer_holds():
    text = PAGE.read_text()
    tables = rob.parse_tables(text)
    f = next(f for f in rob.findings(tables) if any(c.op == "<" for c in f.claims))
    sentence = f.text(tables)
    assert rob.check_page(text.replace(sentence, sentence.replace("clearly", "slightly")
                                       + " Really.")) != []
    claim = next(c for c in f.claims if c.op == "<")
    # Make the larger side of a "<" claim equal to the smaller: the claim fails, the
    # finding is no longer generated, and the page's sentence is now unsupported.
    a = claim.a.cell(tables)
    bad = tables.copy()
    row = dict(bad[claim.b.table].rows[claim.b.k2])
    row[claim.b.column] = a
    bad[claim.b.table] = rob.Table(bad[claim.b.table].title,
                                   {**bad[claim.b.table].rows, claim.b.k2: row},
                                   bad[claim.b.table].ok)
    assert not claim.holds(bad) and not f.holds(bad)
    assert sentence not in [g.text(bad) for g in rob.findings(bad)]


def test_a_claim_false_in_the_numbers_is_not_stated():
    """The old page said the thrust-limited error grows with |k2|; it is stated only if
    every step up in |k2| is clearly worse."""
    text = PAGE.read_text()
    tables = rob.parse_tables(text)
    rows = tables["monohull-thrust-limits"].rows
    gains = list(rows)
    rising = all(rows[a]["x"].below(rows[b]["x"]) for a, b in zip(gains, gains[1:]))
    assert ("it grows with |k2|" in text.split("Thrust limits: the best gain")[-1].split("\n")[0]) \
        == rising


# --------------------------------------------------------------------------- running it


def test_quick_runs_end_to_end_and_resumes(tmp_path, capsys):
    out, work = tmp_path / "rob.md", tmp_path / "work"
    args = ["robustness", "--quick", "--out", str(out), "--workers", "1", "--work", str(work)]
    assert main(args) == 0
    text = out.read_text()
    assert "`shiptrack robustness --quick --out " in text
    # The page names the --work folder the sweeps ran into, and the quick runs' length.
    assert f"--work {work}`" in text and f"`{work.as_posix()}/<table>/`" in text
    assert "out/robustness/<table>" not in text
    tables = rob.parse_tables(text)
    assert tables["monohull-thrust-limits"].t_final == 8.0  # rob._QUICK_SET
    assert rob._t_final("monohull-thrust-limits", tables) == 8.0
    assert rob._t_final("monohull-thrust-limits") == 120.0  # the shipped spec
    assert set(re.findall(r"of the ([\d.]+) s run", text)) <= {"8"}
    assert "of 120 s" not in text and "of the 120 s run" not in text
    for stem in rob.QUICK:
        assert f"#### {rob.TABLES[stem]}" in text
        assert (work / stem / "manifest.json").exists()
    rows = re.findall(r"^\| (-?[\d.e+]+) \| (\d+) of (\d+) \([\d.]+ %\) \|", text, flags=re.M)
    assert len(rows) == 2 * len(rob.QUICK) and all(n == "2" for _, _, n in rows)
    assert rob.check_page(text) == []
    assert capsys.readouterr().out.strip() == text.strip()
    parts = sorted((work / rob.QUICK[0] / "parts").glob("*.parquet"))
    stamp = [p.stat().st_mtime_ns for p in parts]
    assert main(args) == 0  # resumes: nothing runs again
    assert [p.stat().st_mtime_ns for p in parts] == stamp
    assert rob.parse_tables(out.read_text()) == rob.parse_tables(text)


def test_bad_workers_exit_2(capsys):
    assert main(["robustness", "--quick", "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_quick_specs_are_tiny():
    quick = rob.specs(quick=True)
    assert list(quick) == list(rob.QUICK)
    for s in quick.values():
        sweep = expand(s)
        assert sweep.n_runs == 4
        assert s["set"]["simulation.t_final"] <= 8.0


@pytest.mark.parametrize("text", ["0.5", "0.512 [0.47, 0.56]", "1.7e-12 [1e-12, 2.5e-12]"])
def test_cells_round_trip(text):
    assert rob._cell_text(rob._parse_cell(text)) == text


def test_failed_runs_are_left_out_of_the_means_and_named_with_their_seeds():
    """As ``shiptrack compare``: means over the ok runs, the failure rate and the seeds."""
    import pandas as pd

    x = [1.0, 100.0, 3.0, 100.0, 5.0]
    df = pd.DataFrame({
        "point": [0] * 5 + [1] * 5, "seed_index": list(range(5)) * 2,
        "controller.k2": [-1.5] * 5 + [-3.0] * 5,
        "status": ["ok", "diverged", "ok", "filter_singular", "ok"] + ["ok"] * 5,
        "rms_e_x_m": x + [2.0] * 5, "rms_e_y_m": [1.0] * 10, "rms_e_psi_rad": [0.1] * 10,
        "ticks_clipped": [0.0] * 10, "time_saturated_u_s": [0.0] * 10,
        "time_saturated_v_s": [0.0] * 10, "time_saturated_r_s": [0.0] * 10})
    table = rob._table_from_frame("noise-50cm", df)
    assert table.ok == {-1.5: (3, 5), -3.0: (5, 5)}
    assert table.rows[-1.5]["x"].mean == 3.0  # mean of 1, 3, 5: the failed 100s are out
    assert table.failed == {-1.5: "diverged at seed 1; filter_singular at seed 3"}
    md = "\n".join(rob._table_md("noise-50cm", table, rob.spec("noise-50cm")))
    assert "| -1.5 | 2 of 5 (40 %) | 3 [" in md and "| -3 | 0 of 5 (0 %) | 2 |" in md
    assert ("Runs failed (left out of the means): k2 = -1.5: 2 of 5 (40 %), diverged at "
            "seed 1; filter_singular at seed 3.") in md
    parsed = rob.parse_tables("## Tables\n\n" + md)["noise-50cm"]
    assert parsed.ok == table.ok and parsed.failed == table.failed
    assert rob.failure_problems({"noise-50cm": parsed}) == []
    unnamed = rob.parse_tables("## Tables\n\n" + md.split("\nRuns failed")[0])
    assert rob.failure_problems(unnamed) == [
        "table noise 0.5 m, k2 = -1.5: 2 runs failed, the sentence under the table names "
        "0 seeds"]
