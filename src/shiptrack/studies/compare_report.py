"""``comparison.md``: the tables and the verdict of a comparison (``shiptrack compare``).

Sections (:func:`sections`).  The controllers are reported in two groups that are
never pooled: **output feedback** (what a ship can run: the law sees the
measured pose only) and **oracles** (the ``*-fullstate`` names: the law sees the
true velocity, and in the sampled loop the true pose).  Each group has a metrics
table (the reference's column first, then the group's controllers), a paired
table against the reference and its own verdict with its own count.

Rules (:mod:`shiptrack.studies.rules`).  Percentages only where the reference's
mean is above the physical floor of the metric's unit, absolute differences
otherwise; the 1 % rule on unrounded numbers, printed so that the table shows
the side of the rule each number is on; means over the runs that ended ok, and
the failure rate with the failed seeds in the table and the text.

Windows.  Every table row says which samples its metric reads
(:func:`shiptrack.sim.metrics.window_of`): ``t >= T s`` (after
``report.transient``) or the whole run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shiptrack.studies import rules

__all__ = ["OUTPUT", "ORACLE", "is_oracle", "group_of", "Section", "sections", "unit",
           "window_text", "metrics_table", "paired_table", "verdict_lines", "failure_lines",
           "convention_text", "gains_lines", "render", "largest", "kind_of"]

#: The two groups, in the order they are reported.
OUTPUT, ORACLE = "output feedback", "oracles"
_ORACLE_SUFFIX = "-fullstate"


def is_oracle(name: str) -> bool:
    """A full-state law on the true state: it sees the true velocity, so it is an oracle.

    The ``*-fullstate`` names, and a plugin controller named alone whose spec
    says ``inputs = "state"`` (with no observer it gets the true state); an
    ``OBSERVER+CONTROLLER`` pair is output feedback.
    """
    if name.endswith(_ORACLE_SUFFIX):
        return True
    if "+" in name:
        return False
    from shiptrack import plugins

    if plugins.find("controller", name) is None:
        return False
    try:
        return plugins.load("controller", name).inputs == "state"
    except plugins.PluginError:
        return False


def group_of(name: str) -> str:
    """:data:`ORACLE` for a full-state name, :data:`OUTPUT` otherwise."""
    return ORACLE if is_oracle(name) else OUTPUT


@dataclass(frozen=True)
class Section:
    """One group of a comparison and the numbers of its tables.

    Attributes
    ----------
    group : str
        :data:`OUTPUT` or :data:`ORACLE`.
    names : tuple of str
        The reference first, then the group's other controllers in the order given.
    metrics_table : int
    paired_table : int or None
        None when the group holds the reference alone.
    """

    group: str
    names: tuple[str, ...]
    metrics_table: int
    paired_table: int | None

    @property
    def others(self) -> tuple[str, ...]:
        """The group's controllers other than the reference."""
        return self.names[1:]


def sections(names: Sequence[str], reference: str, first_table: int = 1) -> list[Section]:
    """The groups of ``names``, tables numbered from ``first_table`` (empty groups left out)."""
    out, k = [], first_table
    for group in (OUTPUT, ORACLE):
        members = tuple(n for n in names if group_of(n) == group and n != reference)
        if not members and group_of(reference) != group:
            continue
        out.append(Section(group, (reference, *members), k, k + 1 if members else None))
        k += 2 if members else 1
    return out


def shown(col: str) -> str:
    """A metric column as the tables print it (``rms_tau_late_r``; its unit apart)."""
    from shiptrack.sim.metrics import display_name

    return display_name(col)


def unit(col: str) -> str:
    """The display unit of a metric column (``"N m"``)."""
    from shiptrack.sim.metrics import unit_of

    return unit_of(col)


def window_text(col: str, transient: float) -> str:
    """``"t ≥ 5 s"`` for a column read after the transient, ``"whole run"`` otherwise."""
    from shiptrack.sim.metrics import window_of

    return f"t ≥ {transient:g} s" if window_of(col) == "late" else "whole run"


def _failures(rows, name: str) -> rules.Failures:
    mine = rows[rows["controller"] == name]
    return rules.failures(mine["status"], mine["seed"])


def metrics_table(comp: Any, stats, names: Sequence[str], columns: Sequence[str]) -> list[str]:
    """Markdown lines: one row per metric (its unit and window), one column per controller.

    The first row is the failure rate (``"2 of 20 (10 %)"``).  A cell is ``mean ±
    h`` over the runs that ended ok (the 95 % interval is ``mean - h .. mean + h``),
    ``mean`` alone for one exact run, ``mean (n = 1)`` for one random run, ``—``
    when no run defines it; ``(n = k)`` follows when fewer runs define the metric
    than ended ok.
    """
    by = {(r.controller, r.metric): r for r in stats.itertuples()}
    lines = ["| metric | unit | window | " + " | ".join(f"`{n}`" for n in names) + " |",
             "|---|---|---|" + "---:|" * len(names),
             "| runs failed | | | " + " | ".join(_failures(comp.rows, n).rate_text()
                                                  for n in names) + " |"]
    for col in columns:
        cells = []
        for n in names:
            r = by[(n, col)]
            if r.n == 0:
                cells.append("—")
                continue
            cell = rules.fmt(r.mean)
            if math.isfinite(r.lo) and r.hi != r.lo:
                cell += f" ± {rules.fmt((r.hi - r.lo) / 2)}"
            elif not math.isfinite(r.lo):
                cell += " (n = 1)"
            if r.n < r.runs_ok and math.isfinite(r.lo):
                cell += f" (n = {r.n})"
            cells.append(cell)
        lines.append(f"| `{shown(col)}` | {unit(col)} | {window_text(col, comp.transient)} | "
                     + " | ".join(cells) + " |")
    return lines


def _effect(r, col: str) -> str:
    """The effect of a paired row: ``"+12.3 %"`` or ``"ref < 0.001 m"`` (below the floor)."""
    if rules.relative(r.ref_mean, unit(col)):
        return rules.fmt_pct(100.0 * r.mean / r.ref_mean)
    return f"ref < {rules.floor_text(unit(col))}"


def _difference(r, col: str) -> str:
    """The mean difference, printed on the rule's side when the rule reads it (below the floor)."""
    u = unit(col)
    at = None if rules.relative(r.ref_mean, u) else rules.threshold(r.ref_mean, u)
    return rules.fmt_signed(r.mean, at)


def kind_of(r, col: str) -> str:
    """The rule (:func:`shiptrack.studies.rules.classify`) on a paired row; "tie" without runs."""
    return rules.classify(r.lo, r.hi, r.mean, r.ref_mean, unit(col)) if r.n else "tie"


def paired_table(comp: Any, diffs, others: Sequence[str], columns: Sequence[str]) -> list[str]:
    """Markdown lines: paired differences ``controller - reference``, ``d [lo, hi] (effect)``.

    The effect is the percentage of the reference's mean, or ``ref < FLOOR`` where
    that mean is below the unit's floor (then ``d`` is the absolute difference).
    One exact run prints ``d (effect)``; no paired run prints ``—``.
    """
    by = {(r.controller, r.metric): r for r in diffs.itertuples()}
    lines = ["| metric | unit | window | " + " | ".join(f"`{n}`" for n in others) + " |",
             "|---|---|---|" + "---:|" * len(others)]
    for col in columns:
        cells = []
        for n in others:
            r = by[(n, col)]
            if r.n == 0:
                cells.append("—")
                continue
            cell = _difference(r, col)
            if math.isfinite(r.lo) and r.hi != r.lo:
                cell += f" [{rules.fmt_signed(r.lo)}, {rules.fmt_signed(r.hi)}]"
            elif not math.isfinite(r.lo):
                cell += " (n = 1)"
            cells.append(cell + f" ({_effect(r, col)})")
        lines.append(f"| `{shown(col)}` | {unit(col)} | {window_text(col, comp.transient)} | "
                     + " | ".join(cells) + " |")
    return lines


def verdict_lines(comp: Any, diffs, section: Section, columns: Sequence[str]) -> list[str]:
    """The verdict of one section, built from its paired table: one bullet per metric.

    Each bullet cites the section's paired table and sorts every other controller
    of the section into: the reference wins against it, loses against it, or no
    clear difference (:func:`kind_of`), with the difference and its effect.  A
    last bullet counts them, for this section only.
    """
    ref, cite = comp.reference, f"Table {section.paired_table}"
    by = {(r.controller, r.metric): r for r in diffs.itertuples()}
    lines = []
    tally = {"win": 0, "loss": 0, "tie": 0}
    for col in columns:
        groups: dict[str, list[str]] = {"win": [], "loss": [], "tie": []}
        for n in section.others:
            r = by[(n, col)]
            kind = kind_of(r, col)
            tally[kind] += 1
            if kind == "tie":
                groups[kind].append(f"`{n}`")
            else:
                groups[kind].append(f"`{n}` ({_difference(r, col)} {unit(col)}, "
                                    f"{_effect(r, col)})")
        parts = []
        if groups["win"]:
            parts.append(f"wins against {', '.join(groups['win'])}")
        if groups["loss"]:
            parts.append(f"loses against {', '.join(groups['loss'])}")
        if groups["tie"]:
            parts.append(f"shows no clear difference from {', '.join(groups['tie'])}")
        lines.append(f"- `{shown(col)}` ({cite}): {ref} " + "; ".join(parts) + ".")
    total = sum(tally.values())
    lines.append(f"- Count ({cite}): of {total} comparisons, {ref} wins {tally['win']}, "
                 f"loses {tally['loss']}, no clear difference in {tally['tie']}.")
    return lines


def failure_lines(comp: Any, section: Section) -> list[str]:
    """One sentence per controller of the section with runs that did not end ok."""
    lines = []
    for n in section.names:
        f = _failures(comp.rows, n)
        if f.count:
            lines.append(
                f"- Runs failed (Table {section.metrics_table}): `{n}` failed "
                f"{f.rate_text()}: {f.seeds_text()}; its means are over its {f.ok} ok runs "
                f"and its paired differences over the seeds where {comp.reference} ended ok "
                "too.")
    return lines


def largest(diffs, columns: Sequence[str], kind: str):
    """The paired row of the largest win (``kind="win"``) or loss, by the unrounded percentage.

    Only rows with a percentage (reference above the floor) compete; exact ties
    go to the first controller, then metric, by name.  None when there is none.
    """
    rows = [r for r in diffs.itertuples() if r.metric in columns
            and kind_of(r, r.metric) == kind and rules.relative(r.ref_mean, unit(r.metric))]
    if not rows:
        return None
    sign = -1.0 if kind == "win" else 1.0
    return min(rows, key=lambda r: (sign * r.mean / r.ref_mean, r.controller, r.metric))


def convention_text(comp: Any) -> str:
    """How to read the tables and the verdict (one paragraph)."""
    ref = comp.reference
    floors = ", ".join(rules.floor_text(u) for u in ("m", "rad", "N", "N m"))
    return (
        f"Every metric is a cost (lower is better: less error, force or wear).  "
        f"Output-feedback controllers (the law sees the measured pose only) and oracles "
        f"(the `*-fullstate` laws, which see the true velocity) are reported in separate "
        f"sections and counted separately; an oracle's row says what knowing the state "
        f"buys, not what a ship can run.  The metrics tables give the mean over the runs "
        f"that ended ok and the half-width of its 95 % interval (Student's t), and the "
        f"failure rate of each controller (the failed seeds are named under the tables).  "
        f"The paired tables give, per seed, the controller's value minus {ref}'s on the "
        f"same seeds (over the seeds where both ended ok): mean [95 % interval] "
        f"(effect).  The effect is the mean as a percentage of {ref}'s mean where that "
        f"mean is above the physical floor of the unit ({floors}; times a second for an "
        f"integral over time), and otherwise `ref < FLOOR`: the difference is then read "
        f"as an absolute number with its unit.  A positive difference is a win for "
        f"{ref}.  The verdict counts a win (loss) when the whole interval is above "
        f"(below) 0 and the mean difference is at least {rules.MIN_EFFECT_PCT:g} % of "
        f"{ref}'s mean (of the floor, where the mean is below it), on the unrounded "
        f"numbers; a percentage is printed with the decimals it needs to show on which "
        f"side of {rules.MIN_EFFECT_PCT:g} % it lies (+0.96 % is no clear difference).  "
        f"The window column says which samples a metric reads: `t ≥ T s`, after the "
        f"transient (report.transient; the RMS errors and the `*_late` force metrics), or "
        f"the whole run (the IAE, and `peak_tau_*`, the whole-run peak force).  A metric "
        f"is named by its measure and axis, its unit in the unit column; its column in "
        f"`comparison.csv` adds the unit (`rms_tau_late_r` is `rms_tau_late_r_N_m`).  The "
        f"largest win and loss compare percentages only."
        + ("  The scenario has no randomness: each controller ran once, and the numbers "
           "are exact (no interval)." if comp.plan.deterministic else ""))


_GROUP_NOTE = {
    OUTPUT: "Controllers that see what a ship measures (position and heading; an "
            "observer estimates the velocity).",
    ORACLE: "The full-state laws see the true velocity (and, in the sampled loop, the true "
            "pose at each tick): an upper bound on what an observer could give them, not a "
            "design a ship can run.  Not counted with the output-feedback rows.",
}


def gains_lines(comp: Any) -> list[str]:
    """The table of the gains each controller ran with (empty without ``comp.gains``)."""
    gains = getattr(comp, "gains", None) or {}
    if not gains:
        return []
    lines = ["Gains each controller ran with: its controller.tuning word (\"tuned\": the "
             "stored gains of `shiptrack tune`, docs/tuning.md; \"bandwidth\": the rule of "
             "docs/baselines.md; \"scenario\": the scenario's keys) and the free parameters "
             "(comparison.csv's `tuning` and `gains` columns).", "",
             "| controller | tuning | gains |", "|---|---|---|"]
    for n in comp.names:
        if n in gains:
            g = gains[n]
            text = "; ".join(f"{k} = {_short(v)}" for k, v in g["gains"].items())
            lines.append(f"| {n} | {g['tuning']} | {text} |")
    return [*lines, ""]


def _short(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def render(comp: Any, stats, diffs, columns: Sequence[str], verdict_columns: Sequence[str],
           first_table: int = 1, heading: str = "#", figures: Sequence[str] = (),
           out: str = "DIR") -> str:
    """``comparison.md``: the command, the seeds, per section the tables and the verdict.

    Parameters
    ----------
    comp : Comparison
    stats, diffs : pandas.DataFrame
        :func:`shiptrack.studies.compare.intervals` and
        :func:`shiptrack.studies.compare.paired` of ``comp.rows`` on ``columns``.
    columns : sequence of str
        Metric columns of the tables.
    verdict_columns : sequence of str
        The columns the verdicts judge (empty: tables only).
    first_table : int
        The number of the first table (the verdicts cite the numbers).
    heading : str
        The Markdown heading of the comparison (``"#"``, ``"##"``).
    figures : sequence of str
        Image paths to show under the command.
    out : str
        The ``--out`` of the command shown.
    """
    verdict_cols = list(verdict_columns)
    lines = [
        f"{heading} Comparison: {comp.source}", "",
        f"Regenerate: `{comp.command(out)}`", "",
        *[f"![{Path(f).stem}]({f})" for f in figures], *([""] if figures else []),
        f"Seeds: {comp.plan.note}.  Runs: "
        + "; ".join(f"{n} {comp.how[n]}" for n in comp.names) + ".", "",
        convention_text(comp), "",
        *gains_lines(comp),
    ]
    for sec in sections(comp.names, comp.reference, first_table):
        title = sec.group[0].upper() + sec.group[1:]
        lines += [f"{heading}# {title}", "", _GROUP_NOTE[sec.group], "",
                  f"**Table {sec.metrics_table}** ({comp.source}, {sec.group}: metrics, mean "
                  "± 95 % half-width over the runs that ended ok)", "",
                  *metrics_table(comp, stats, sec.names, columns), ""]
        fails = failure_lines(comp, sec)
        if fails:
            lines += [*fails, ""]
        if sec.paired_table is None:
            continue
        lines += [f"**Table {sec.paired_table}** ({comp.source}, {sec.group}: paired "
                  f"differences, controller − {comp.reference})", "",
                  *paired_table(comp, diffs, sec.others, columns), ""]
        if verdict_cols:
            lines += [f"{heading}## Verdict: {sec.group}", "",
                      *verdict_lines(comp, diffs, sec, verdict_cols), ""]
    return "\n".join(lines)
