"""``docs/comparison.md``: the paper's design against the baselines, generated, and its checker.

:func:`generate` runs :func:`shiptrack.studies.compare.compare` on four built-in
scenarios (:data:`STUDIES`) at :data:`SEEDS` seeds each and writes the document:
per scenario the command that regenerates it, figures, a metrics table, a
paired-differences table and a verdict whose every sentence is built by code
from the table it cites.  :func:`check` re-reads a document's tables and checks
every verdict sentence against them with its own reading of the rule (not the
generator's code), so that a hand edit of a number, or of a sentence, is caught.

Regenerate (about 10 minutes on two cores; the continuous full-state laws run
on the readable loop)::

    python -m shiptrack.studies.comparison_doc [--seeds 20] [--out docs/comparison.md]
"""

from __future__ import annotations

import math
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["STUDIES", "SEEDS", "FAMILIES", "generate", "check", "parse_tables", "main"]

#: Seeds per controller (the issue asks for 20 or more).
SEEDS = 20

_CONTINUOUS = ("atan-output", "atan-fullstate", "atan-tuned", "pd-fullstate", "pid-fullstate",
               "backstepping-fullstate")
_SAMPLED = ("atan-output", "atan-tuned", "pd-fullstate", "pid-fullstate",
            "backstepping-fullstate", "passive-pd", "passive-backstepping", "ekf-pd",
            "highgain-pd")

#: The scenarios of the document and the controllers compared on each.
STUDIES: dict[str, tuple[str, ...]] = {
    "paper-fig1": _CONTINUOUS,
    "paper-fig2": _CONTINUOUS,
    "realistic-monohull": _SAMPLED,
    "realistic-cybership2": _SAMPLED,
}

#: Metric families of the summary: a name and the base-name prefixes of its columns.
FAMILIES: dict[str, tuple[str, ...]] = {
    "tracking error": ("rms_e_", "iae_"),
    "force": ("rms_tau_", "peak_tau_"),
    "command variation": ("tv_command_",),
}

#: The rule the document states (and :func:`check` applies on its own).
_MIN_PCT = 1.0


def _family(metric: str) -> str:
    for name, prefixes in FAMILIES.items():
        if metric.startswith(prefixes):
            return name
    return "other"


def _summary_lines(comp, diffs, section, columns: Sequence[str]) -> list[str]:
    """One section's summary bullet: counts per family, the largest win and loss.

    The largest win and loss are taken on the unrounded percentages
    (:func:`shiptrack.studies.compare_report.largest`), among the rows whose
    reference is above the floor: a tie at the printed precision goes to the larger
    unrounded value, never to a name.
    """
    from shiptrack.studies.compare_report import _effect, kind_of, largest, shown

    ref = comp.reference
    table = diffs[diffs["metric"].isin(list(columns))
                  & diffs["controller"].isin(list(section.others))]
    kinds = [(r, kind_of(r, r.metric)) for r in table.itertuples()]
    parts = []
    for fam in FAMILIES:
        ks = [k for r, k in kinds if _family(r.metric) == fam]
        if ks:
            parts.append(f"{fam}: wins {ks.count('win')}, loses {ks.count('loss')} of "
                         f"{len(ks)}")
    against = "the oracles" if section.group == "oracles" else "the others"
    text = (f"- **{comp.source}** (Table {section.paired_table}, {section.group}): {ref} "
            f"against {against}, " + "; ".join(parts) + ".")
    for kind in ("win", "loss"):
        best = largest(table, columns, kind)
        if best is not None:
            text += (f"  Largest {kind}: against `{best.controller}` on `{shown(best.metric)}` "
                     f"({_effect(best, best.metric)}).")
    return [text]


def generate(out: Path = Path("docs/comparison.md"), images: Path | None = None,
             seeds: int = SEEDS, studies: dict[str, Sequence[str]] | None = None,
             overrides: Sequence[str] = (), log=print) -> str:
    """Run the comparisons, write the figures and ``out``; return the document's text.

    Parameters
    ----------
    out : Path
        The Markdown file.
    images : Path, optional
        Folder of the figures (default ``out``'s folder / ``images``), named
        ``comparison-<scenario>-errors.png``, ``-xy.png`` and ``-pareto.png``.
    seeds : int
        Seeds per controller.
    studies : dict, optional
        Scenario -> controller names (default :data:`STUDIES`).
    overrides : sequence of str
        ``--set`` overrides for every run (tests shorten the horizon with it).
    log : callable
        Where the progress lines go.
    """
    from shiptrack.atomic import atomic_write
    from shiptrack.studies.compare import (
        VERDICT_METRICS,
        compare,
        markdown,
        paired,
        write_figures,
    )
    from shiptrack.studies.compare_report import convention_text
    from shiptrack.studies.compare_report import sections as report_sections

    out = Path(out)
    images = Path(images) if images is not None else out.parent / "images"
    images.mkdir(parents=True, exist_ok=True)
    studies = dict(studies) if studies is not None else dict(STUDIES)
    parts, summary = [], []
    start = time.perf_counter()
    conventions = ""
    number = 1
    for scenario, names in studies.items():
        t0 = time.perf_counter()
        comp = compare(scenario, names, seeds, list(overrides))
        log(f"{scenario}: {len(comp.rows)} runs in {time.perf_counter() - t0:.1f} s")
        paths = write_figures(comp, images, prefix=f"comparison-{scenario}-",
                              kinds=("errors", "xy", "pareto"), dpi=72)
        rel = [Path(p).relative_to(out.parent).as_posix() if out.parent in Path(p).parents
               else str(p) for p in paths]
        parts.append(markdown(comp, VERDICT_METRICS, number, "##", rel,
                              out=f"out/compare-{scenario}"))
        diffs = paired(comp.rows, comp.reference, VERDICT_METRICS,
                       exact=comp.plan.deterministic)
        secs = report_sections(comp.names, comp.reference, number)
        for sec in secs:
            if sec.paired_table is not None:
                summary += _summary_lines(comp, diffs, sec, VERDICT_METRICS)
        number = max(max(s.metrics_table, s.paired_table or 0) for s in secs) + 1
        conventions = convention_text(comp).split("  The scenario has no randomness")[0]
    sections = parts
    cmd = "python -m shiptrack.studies.comparison_doc" + (
        f" --seeds {seeds}" if seeds != SEEDS else "")
    head = [
        "# The paper's design against the baselines",
        "",
        "Generated by `shiptrack.studies.comparison_doc` (do not edit by hand: "
        "`tests/test_compare.py` re-reads every table and checks every verdict sentence "
        f"against the table it cites).  Regenerate the whole page with `{cmd}` "
        f"(took {time.perf_counter() - start:.0f} s on the shared two-core machine); each "
        "section's `shiptrack compare` command regenerates its tables and figures.",
        "",
        "The controller names are the documented overrides of `shiptrack controllers` "
        "(docs/baselines.md for the laws, observers and the bandwidth tuning rule).  "
        "`atan-output` is the paper's design as each scenario sets it (its own k2).  Every "
        "`atan-*` row sets `controller.type = \"atan\"` and `observer.type = \"none\"`, and "
        "every `*-fullstate` row `observer.type = \"none\"`, whatever the scenario's own "
        "controller and observer; the "
        "baselines take their gains from the common bandwidth rule.  The error and track "
        "figures show each controller's first seed; the Pareto figure (error against "
        "force, after the transient) every ok run.",
        "",
        conventions + "  Families in the summary: "
        + "; ".join(f"{k}: {', '.join(p + '*' for p in v)}" for k, v in FAMILIES.items())
        + ".",
        "",
        "## Verdict",
        "",
        "Where the paper's design (`atan-output`) wins and loses, by metric family, with "
        "the largest win and loss (the other controller minus atan-output, as a "
        "percentage of atan-output's mean, among the metrics where that mean is above "
        "the floor), against the output-feedback controllers and, apart, against the "
        "oracles (full-state laws); the per-metric sentences are under each scenario.",
        "",
        *summary,
        "",
    ]
    text = "\n".join(head) + "\n" + "\n".join(sections)
    text = text.rstrip("\n") + "\n"
    problems = check(text)
    if problems:
        raise AssertionError("the generated document fails its own check:\n" + "\n".join(
            problems))
    atomic_write(out, lambda tmp: tmp.write_text(text))
    log(f"wrote {out} and {len(studies) * 3} figures in {images}/ "
        f"({time.perf_counter() - start:.0f} s)")
    return text


# --------------------------------------------------------------------------- the checker
#
# The checker reads the rules as the document states them, with its own code: it
# shares nothing with shiptrack.studies.rules or compare_report but the words.

#: The stated floors, per unit (the document's convention paragraph).
_FLOORS = {"m": 1e-3, "rad": 1e-4, "N": 1.0, "N m": 1.0, "m s": 1e-3, "rad s": 1e-4}
_GROUPS = ("output feedback", "oracles")


@dataclass
class Table:
    """One parsed table: ``kind`` "metrics" or "paired", its scenario, group and cells.

    ``runs[name]`` is ``(ok, total)`` from the "runs failed" row of a metrics table.
    """

    number: int
    scenario: str
    group: str
    kind: str
    columns: list[str]
    units: dict[str, str] = field(default_factory=dict)
    windows: dict[str, str] = field(default_factory=dict)
    cells: dict[tuple[str, str], str] = field(default_factory=dict)
    runs: dict[str, tuple[int, int]] = field(default_factory=dict)
    rates: dict[str, str] = field(default_factory=dict)


_CAPTION = re.compile(r"^\*\*Table (\d+)\*\* \((.+?), (output feedback|oracles): "
                      r"(metrics|paired differences)")
_ROW = re.compile(r"^\| `([^`]+)` \| ([^|]+) \| ([^|]+) \|(.*)\|$")
_FAILED = re.compile(r"^(\d+) of (\d+) \(([\d.e+-]+) %\)$")


def _column(text: str) -> str:
    """The metric column a page names (its display name, or the column of older pages);
    an unknown name is kept as it is, for the checks to report."""
    from shiptrack.sim.metrics import column_of

    try:
        return column_of(text)
    except KeyError:
        return text


def parse_tables(text: str) -> dict[int, Table]:
    """Every captioned table of a comparison document, by number."""
    lines = text.splitlines()
    tables: dict[int, Table] = {}
    i = 0
    while i < len(lines):
        m = _CAPTION.match(lines[i])
        if not m:
            i += 1
            continue
        kind = "metrics" if m.group(4) == "metrics" else "paired"
        j = i + 1
        while j < len(lines) and not lines[j].startswith("|"):
            j += 1
        header = [c.strip().strip("`") for c in lines[j].strip("|").split("|")]
        if header[:3] != ["metric", "unit", "window"]:
            raise ValueError(f"Table {m.group(1)}: the header starts {header[:3]}, not "
                             "metric | unit | window")
        table = Table(int(m.group(1)), m.group(2), m.group(3), kind, header[3:])
        j += 2  # the header and the alignment row
        while j < len(lines) and lines[j].startswith("|"):
            row = lines[j]
            cells = [c.strip() for c in row.strip("|").split("|")]
            if cells[0] == "runs failed":
                for name, c in zip(table.columns, cells[3:], strict=True):
                    f = _FAILED.match(c)
                    if f is None:
                        raise ValueError(f"Table {table.number}: cannot read the failure "
                                         f"rate {c!r}")
                    failed, total = int(f.group(1)), int(f.group(2))
                    table.runs[name] = (total - failed, total)
                    table.rates[name] = f.group(3)
            else:
                r = _ROW.match(row)
                if r is None:
                    raise ValueError(f"Table {table.number}: cannot read the row {row!r}")
                metric = _column(r.group(1))
                table.units[metric] = r.group(2).strip()
                table.windows[metric] = r.group(3).strip()
                for name, c in zip(table.columns, cells[3:], strict=True):
                    table.cells[(name, metric)] = c
            j += 1
        tables[table.number] = table
        i = j
    return tables


_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?"
_PAIRED_CELL = re.compile(
    rf"^(?P<d>{_NUM})(?: \[(?P<lo>{_NUM}), (?P<hi>{_NUM})\])?(?P<one> \(n = 1\))? "
    rf"\((?:(?P<pct>{_NUM}|nan) %|ref < (?P<floor>{_NUM}) (?P<funit>[^)]+))\)$")
_METRIC_CELL = re.compile(rf"^(?P<mean>{_NUM})(?: ± (?P<half>{_NUM}))?(?: \(n = (?P<n>\d+)\))?$")


@dataclass(frozen=True)
class _Cell:
    """A paired cell as printed: the difference, its interval, and the effect."""

    d_text: str
    d: float
    lo: float
    hi: float
    pct: float | None  # None: the reference is below the floor
    effect: str  # "+12.3 %" or "ref < 0.001 m"
    floor: float | None


def _paired_cell(cell: str) -> _Cell | None:
    """The parsed paired cell; None for "—"."""
    if cell == "—":
        return None
    m = _PAIRED_CELL.match(cell)
    if m is None:
        raise ValueError(f"cannot read the paired cell {cell!r}")
    d = float(m.group("d"))
    if m.group("lo") is not None:
        lo, hi = float(m.group("lo")), float(m.group("hi"))
    elif m.group("one"):
        lo = hi = math.nan  # one random run: no interval
    else:
        lo = hi = d  # one exact run
    if m.group("pct") is not None:
        return _Cell(m.group("d"), d, lo, hi, float(m.group("pct")), m.group("pct") + " %",
                     None)
    effect = f"ref < {m.group('floor')} {m.group('funit')}"
    return _Cell(m.group("d"), d, lo, hi, None, effect, float(m.group("floor")))


def _metric_mean(cell: str) -> float | None:
    if cell == "—":
        return None
    m = _METRIC_CELL.match(cell)
    if m is None:
        raise ValueError(f"cannot read the metrics cell {cell!r}")
    return float(m.group("mean"))


def _kind(c: _Cell) -> str:
    """The stated rule on the printed cell, read independently of the generator's code.

    With a percentage: a win when the interval is above 0 and the percentage at
    least 1 %; below the floor: when the interval is above 0 and the difference
    at least 1 % of the floor.  Mirror for a loss; anything else is a tie.
    """
    if math.isnan(c.lo) or math.isnan(c.hi):
        return "tie"
    if c.pct is not None:
        if math.isnan(c.pct):
            return "tie"
        size, need = c.pct, _MIN_PCT
    else:
        size, need = c.d, _MIN_PCT / 100.0 * c.floor
    if c.lo > 0 and size >= need:
        return "win"
    if c.hi < 0 and size <= -need:
        return "loss"
    return "tie"


_BULLET = re.compile(r"^- `(?P<metric>[^`]+)` \(Table (?P<t>\d+)\): (?P<ref>\S+) (?P<rest>.*)\.$")
_ITEM = re.compile(r"`(?P<name>[^`]+)`(?: \((?P<d>\S+) (?P<unit>[^,]+), "
                   r"(?P<effect>\S+ %|ref < [^)]+)\))?")
_LEADS = {"wins against ": "win", "loses against ": "loss",
          "shows no clear difference from ": "tie"}
_COUNT = re.compile(r"^- Count \(Table (\d+)\): of (\d+) comparisons, (\S+) wins (\d+), loses "
                    r"(\d+), no clear difference in (\d+)\.$")
_FAILED_LINE = re.compile(r"^- Runs failed \(Table (\d+)\): `([^`]+)` failed (\d+) of (\d+) "
                          r"\(([\d.e+-]+) %\): (?P<seeds>.*?); its means are over its (\d+) ok "
                          r"runs")
_SUMMARY = re.compile(r"^- \*\*(?P<scn>[^*]+)\*\* \(Table (?P<t>\d+), (?P<group>[^)]+)\): "
                      r"(?P<ref>\S+) against (?:the others|the oracles), (?P<fams>.*?)\."
                      r"(?:  Largest win: against `(?P<wn>[^`]+)` on `(?P<wm>[^`]+)` "
                      r"\((?P<wp>\S+ %)\)\.)?"
                      r"(?:  Largest loss: against `(?P<ln>[^`]+)` on `(?P<lm>[^`]+)` "
                      r"\((?P<lp>\S+ %)\)\.)?$")


def _is_oracle(name: str) -> bool:
    return name.endswith("-fullstate")


def _reference_mean(tables: dict[int, Table], paired_t: Table, name: str, ref: str,
                    metric: str) -> tuple[float | None, int | None]:
    """The reference's mean of the metrics table of the same scenario and group, when every
    run of both controllers ended ok (so that it is the mean over the paired seeds)."""
    for mt in tables.values():
        if mt.kind != "metrics" or mt.scenario != paired_t.scenario \
                or mt.group != paired_t.group or (ref, metric) not in mt.cells:
            continue
        for n in (name, ref):
            ok, total = mt.runs.get(n, (0, 1))
            if ok != total:
                return None, mt.number
        return _metric_mean(mt.cells[(ref, metric)]), mt.number
    return None, None


def _check_effect(problems: list, where: str, tables: dict[int, Table], paired_t: Table,
                  name: str, metric: str, ref: str, c: _Cell) -> None:
    """A percentage only above the stated floor, ``100 d / mean(ref)``; below it, none."""
    unit = paired_t.units[metric]
    floor = _FLOORS.get(unit)
    if c.floor is not None and floor is not None and c.floor != floor:
        problems.append(f"{where}: {name}: floor {c.floor:g} {unit}, the stated floor is "
                        f"{floor:g} {unit}")
    ref_mean, number = _reference_mean(tables, paired_t, name, ref, metric)
    floor = floor if floor is not None else c.floor
    if ref_mean is None or floor is None:
        return
    if c.pct is None and abs(ref_mean) > floor * (1 + 1e-3):
        problems.append(f"{where}: {name}: no percentage, but {ref}'s mean {ref_mean:g} "
                        f"{unit} is above the floor (Table {number})")
    if c.pct is not None:
        if abs(ref_mean) < floor * (1 - 1e-3):
            problems.append(f"{where}: {name}: a percentage of {ref}'s mean {ref_mean:g} "
                            f"{unit}, below the floor {floor:g} {unit} (Table {number})")
        elif ref_mean != 0 and math.isfinite(c.pct):
            want = 100.0 * c.d / ref_mean
            if abs(want - c.pct) > 0.01 * abs(want) + 0.15:
                problems.append(f"{where}: {name} on {metric}: {c.pct:+.4g} % is not 100 d / "
                                f"mean = {want:+.4g} % (Table {number})")


def check(text: str) -> list[str]:
    """Every problem of a comparison document's verdict (an empty list: all claims hold).

    Each per-metric sentence must sort every other controller of the table it
    cites into exactly one of wins / losses / no clear difference, by the stated
    rule applied to the table's paired cell (the printed numbers keep the rule's
    side); each quoted number must be that cell's; a percentage must be
    ``100 d / mean(reference)`` of the metrics table and appear only where that
    mean is above the stated floor of the unit (when every run ended ok).  An
    output-feedback table must hold no oracle (``*-fullstate``) and an oracle
    table only oracles besides the reference.  Each count sentence must equal the
    counts of its own table's cells, each "runs failed" sentence the table's
    failure rate, and each summary bullet the families' counts and the largest
    win and loss of its own table.
    """
    try:
        tables = parse_tables(text)
    except ValueError as exc:
        return [str(exc)]
    problems: list[str] = [
        f"{line[:60]}...: not a caption of the current format (\"**Table N** (SCENARIO, "
        f"output feedback|oracles: metrics|paired differences ...)\"); regenerate the page"
        for line in text.splitlines()
        if line.startswith("**Table ") and not _CAPTION.match(line)]
    for t in tables.values():
        names = t.columns[1:] if t.kind == "metrics" else t.columns
        for n in names:
            if _is_oracle(n) != (t.group == "oracles"):
                problems.append(f"Table {t.number} ({t.group}): holds {n}, "
                                f"{'an oracle' if _is_oracle(n) else 'not an oracle'}")
        for name, (ok, total) in t.runs.items():
            rate = 100.0 * (total - ok) / total if total else math.nan
            if f"{rate:.3g}" != t.rates[name]:
                problems.append(f"Table {t.number}: {name}'s failure rate "
                                f"{t.rates[name]} % is not {total - ok}/{total}")
    judged: dict[int, dict[tuple[str, str], str]] = {}
    for line in text.splitlines():
        m = _BULLET.match(line)
        if m:
            problems += _check_bullet(m, tables, judged)
            continue
        m = _COUNT.match(line)
        if m:
            number = int(m.group(1))
            kinds = list(judged.get(number, {}).values())
            want = (len(kinds), kinds.count("win"), kinds.count("loss"), kinds.count("tie"))
            got = tuple(int(m.group(k)) for k in (2, 4, 5, 6))
            if got != want:
                problems.append(f"Table {number}: count sentence says {got} (comparisons, "
                                f"wins, losses, ties), the sentences' cells give {want}")
            continue
        m = _FAILED_LINE.match(line)
        if m:
            t = tables.get(int(m.group(1)))
            name = m.group(2)
            if t is None or t.kind != "metrics" or name not in t.runs:
                problems.append(f"runs-failed sentence cites no metrics table with {name}")
                continue
            ok, total = t.runs[name]
            failed, runs = int(m.group(3)), int(m.group(4))
            seeds = re.findall(r"\d+", re.sub(r"\S+ at seeds? ", "", m.group("seeds")))
            if (failed, runs, int(m.group(7))) != (total - ok, total, ok) \
                    or m.group(5) != t.rates[name] or len(seeds) != failed:
                problems.append(f"Table {t.number}: {name} failed {failed} of {runs} "
                                f"({m.group(5)} %, {len(seeds)} seeds named, {m.group(7)} "
                                f"ok), the table says {total - ok} of {total} "
                                f"({t.rates[name]} %)")
    for t in tables.values():
        if t.kind != "metrics":
            continue
        for name, (ok, total) in t.runs.items():
            if ok < total and f"- Runs failed (Table {t.number}): `{name}` failed" not in text:
                problems.append(f"Table {t.number}: {name} has {total - ok} runs failed and "
                                "no sentence says so")
    for line in text.splitlines():
        m = _SUMMARY.match(line)
        if m:
            problems += _check_summary(m, tables, judged)
    return problems


def _check_bullet(m: re.Match, tables: dict[int, Table],
                  judged: dict[int, dict[tuple[str, str], str]]) -> list[str]:
    """Problems of one per-metric verdict sentence."""
    t = tables.get(int(m.group("t")))
    metric, ref = _column(m.group("metric")), m.group("ref")
    where = f"Table {m.group('t')}, {metric}"
    if t is None or t.kind != "paired":
        return [f"{where}: cites no paired-differences table"]
    problems, seen = [], []
    for part in m.group("rest").split("; "):
        lead = next((w for w in _LEADS if part.startswith(w)), None)
        if lead is None:
            problems.append(f"{where}: cannot read {part!r}")
            continue
        kind = _LEADS[lead]
        for item in _ITEM.finditer(part[len(lead):]):
            name = item.group("name")
            seen.append(name)
            cell = t.cells.get((name, metric))
            if cell is None:
                problems.append(f"{where}: no cell for {name}")
                continue
            got = _paired_cell(cell)
            actual = "tie" if got is None else _kind(got)
            judged.setdefault(t.number, {})[(name, metric)] = actual
            if actual != kind:
                problems.append(f"{where}: says {kind} against {name}, the table ({cell}) "
                                f"says {actual}")
            if got is None:
                continue
            _check_effect(problems, where, tables, t, name, metric, ref, got)
            if kind != "tie":
                if (item.group("d"), item.group("effect")) != (got.d_text, got.effect):
                    problems.append(f"{where}: quotes {item.group('d')}, "
                                    f"{item.group('effect')} for {name}; the table has "
                                    f"{got.d_text}, {got.effect}")
                if item.group("unit") != t.units[metric]:
                    problems.append(f"{where}: unit {item.group('unit')!r}, the table's is "
                                    f"{t.units[metric]!r}")
    if sorted(seen) != sorted(t.columns):
        problems.append(f"{where}: names {sorted(seen)}, the table has {sorted(t.columns)}")
    return problems


def _check_summary(m: re.Match, tables: dict[int, Table],
                   judged: dict[int, dict[tuple[str, str], str]]) -> list[str]:
    number = int(m.group("t"))
    t = tables.get(number)
    where = f"summary of {m.group('scn')} (Table {number})"
    if t is None or t.kind != "paired" or t.scenario != m.group("scn") \
            or t.group != m.group("group"):
        return [f"{where}: cites no paired table of that scenario and group"]
    kinds = judged.get(number, {})
    problems = []
    for part in m.group("fams").split("; "):
        fm = re.match(r"^(.+): wins (\d+), loses (\d+) of (\d+)$", part)
        if fm is None:
            problems.append(f"{where}: cannot read {part!r}")
            continue
        fam = fm.group(1)
        mine = [k for (_, metric), k in kinds.items() if _family(metric) == fam]
        want = (mine.count("win"), mine.count("loss"), len(mine))
        got = (int(fm.group(2)), int(fm.group(3)), int(fm.group(4)))
        if got != want:
            problems.append(f"{where}: {fam} says {got} (wins, losses, of), the table gives "
                            f"{want}")
    for kind, name, metric, pct, sign in (("win", "wn", "wm", "wp", 1.0),
                                          ("loss", "ln", "lm", "lp", -1.0)):
        cands = {}
        for (n, mt), k in kinds.items():
            got = _paired_cell(t.cells[(n, mt)])
            if k == kind and got is not None and got.pct is not None:
                cands[(n, mt)] = got
        if not cands:
            if m.group(name) is not None:
                problems.append(f"{where}: names a largest {kind} but there is none with a "
                                "percentage")
            continue
        best = max(sign * c.pct for c in cands.values())
        named = cands.get((m.group(name), _column(m.group(metric) or "")))
        # A tie at the printed precision may go either way: the generator breaks it
        # on the unrounded numbers, which the page does not print.
        if named is None or sign * named.pct != best or m.group(pct) != named.effect:
            top = sorted(f"{n} on {mt} ({c.effect})" for (n, mt), c in cands.items()
                         if sign * c.pct == best)
            problems.append(f"{where}: largest {kind} is {' or '.join(top)}, not "
                            f"{m.group(name)} on {m.group(metric)} ({m.group(pct)})")
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m shiptrack.studies.comparison_doc``: regenerate ``docs/comparison.md``."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=SEEDS)
    ap.add_argument("--out", type=Path, default=Path("docs/comparison.md"))
    args = ap.parse_args(argv)
    generate(args.out, seeds=args.seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
