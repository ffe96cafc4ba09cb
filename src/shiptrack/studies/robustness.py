"""The noise / disturbance / model-error trade-off of ``k2``, as sweeps (issues 3 and 11).

``shiptrack robustness [--quick] [--out FILE.md] [--workers N] [--work DIR]`` runs the
sweep specs shipped in ``shiptrack/sweeps/robustness-*.toml`` (one per table, every
cell 30 seeds) through :func:`shiptrack.sweep.run`, each into ``DIR/<table>/``
(resumable: a finished table is not run again, an interrupted one continues), and
renders ``docs/robustness.md``: per table and cell the mean and the bootstrap 95 %
interval of the mean (:func:`shiptrack.studies.sweep_report.summarize`).

Every stated finding is a :class:`Finding`: a sentence generated from the table
values, the cells it reads (:class:`Ref`) and the comparisons it asserts
(:class:`Claim`).  A finding whose comparison does not hold in the numbers is not
stated.  :func:`check_page` parses a rendered page's tables back, regenerates the
findings from them and reports every difference, so a page whose table or sentence
was edited by hand fails it (``tests/test_robustness.py``).
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from shiptrack.studies import rules

__all__ = ["TABLES", "Cell", "Ref", "Claim", "Finding", "spec", "specs", "run_tables",
           "render", "parse_tables", "findings", "check_page", "failure_problems",
           "main_robustness"]

#: The tables in page order: spec stem (``sweeps/robustness-<stem>.toml``) and title.
TABLES: dict[str, str] = {
    "noise-0m": "noise 0 m",
    "noise-5cm": "noise 0.05 m",
    "noise-50cm": "noise 0.5 m",
    "force-2e5": "force 2e5 N",
    "force-2e6": "force 2e6 N",
    "force-2e7": "force 2e7 N",
    "monohull-no-limits": "monohull: no limits",
    "monohull-thrust-limits": "monohull: thrust limits",
    "monohull-model-error": "monohull: model error",
    "monohull-limits-model-error": "monohull: limits + model error",
    "monohull-sea-state": "monohull: full sea state, 0.5 m GNSS",
    "monohull-beam-current": "monohull: beam current",
    "cybership2": "CyberShip II in a basin",
}
#: ``--quick``: these tables, 2 gains, 2 seeds, short runs (seconds, for tests).
QUICK = ("noise-50cm", "monohull-thrust-limits")
_QUICK_SET = {"paper-fig1": (4.0, 2.0), "realistic-monohull": (8.0, 4.0)}

#: Column key -> (header, metric column of the sweep, scale to the shown unit).
COLUMNS: dict[str, tuple[str, str, float]] = {
    "x": ("RMS e_x (m)", "rms_e_x_m", 1.0),
    "y": ("RMS e_y (m)", "rms_e_y_m", 1.0),
    "psi": ("RMS e_psi (rad)", "rms_e_psi_rad", 1.0),
    "clipped": ("ticks clipped (%)", "ticks_clipped", 100.0),
    "sat_u": ("saturated u (s)", "time_saturated_u_s", 1.0),
    "sat_v": ("saturated v (s)", "time_saturated_v_s", 1.0),
    "sat_r": ("saturated r (s)", "time_saturated_r_s", 1.0),
}
_HEADER_KEY = {h: k for k, (h, _, _) in COLUMNS.items()}
_UNIT = {"x": "m", "y": "m", "psi": "rad", "clipped": "%", "sat_u": "s", "sat_v": "s",
         "sat_r": "s"}


# --------------------------------------------------------------------------- specs


def spec(stem: str) -> dict[str, Any]:
    """The shipped spec of table ``stem`` as a dict (``docs/sweeps.md``)."""
    from shiptrack.io.scenario import parse_toml

    name = f"robustness-{stem}.toml"
    text = resources.files("shiptrack").joinpath("sweeps", name).read_text()
    return parse_toml(text, name)


def specs(quick: bool = False) -> dict[str, dict[str, Any]]:
    """The specs to run, by table stem (``quick``: the tiny set of :data:`QUICK`)."""
    if not quick:
        return {stem: spec(stem) for stem in TABLES}
    out = {}
    for stem in QUICK:
        s = spec(stem)
        t_final, transient = _QUICK_SET[s["base"]]
        s["seeds"] = 2
        s["set"] = {**s.get("set", {}), "simulation.t_final": t_final,
                    "report.transient": transient}
        s["grid"] = {"controller.k2": [-1.5, -10.0]}
        out[stem] = s
    return out


def run_tables(quick: bool = False, workers: int | None = None,
               work: str | Path = "out/robustness",
               done: Callable[[str, Any], None] | None = None) -> dict[str, Any]:
    """Run every table's sweep into ``work/<stem>/`` (resuming); return the loaded frames.

    ``done(stem, frame)`` is called after each table.  A Ctrl-C propagates
    (``KeyboardInterrupt``) after the tables that finished are in the folder; the
    interrupted table's committed chunks stay there for the next call.
    """
    from shiptrack.io.schema import ScenarioError
    from shiptrack.studies.sweep import load
    from shiptrack.studies.sweep import run as run_sweep

    frames = {}
    for stem, s in specs(quick).items():
        folder = Path(work) / stem
        try:
            info = run_sweep(s, folder, workers=workers, resume=True)
        except ScenarioError as exc:
            if exc.where == "--out":
                raise ScenarioError("--work", f"{exc.problem.split('; choose')[0]}; delete "
                                    f"{folder} (it holds an older spec) or choose another "
                                    "--work") from None
            raise
        frames[stem] = load(folder)
        frames[stem].attrs["info"] = info
        if done is not None:
            done(stem, frames[stem])
    return frames


# --------------------------------------------------------------------------- cells


@dataclass(frozen=True)
class Cell:
    """One table cell: mean and 95 % interval of the mean, in the shown unit."""

    mean: float
    lo: float
    hi: float

    def below(self, other: Cell) -> bool:
        """Clearly below: this interval ends before ``other``'s begins."""
        return self.hi < other.lo

    def overlaps(self, other: Cell) -> bool:
        return not (self.below(other) or other.below(self))


def _num(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.3g}"


def _cell_text(c: Cell) -> str:
    if c.lo == c.hi == c.mean:
        return _num(c.mean)
    return f"{_num(c.mean)} [{_num(c.lo)}, {_num(c.hi)}]"


def _parse_cell(text: str) -> Cell:
    m = re.fullmatch(r"\s*(\S+)(?:\s*\[(\S+),\s*(\S+)\])?\s*", text)
    if m is None:
        raise ValueError(f"not a table cell: {text!r}")
    mean = float(m.group(1))
    lo, hi = (float(m.group(2)), float(m.group(3))) if m.group(2) else (mean, mean)
    return Cell(mean, lo, hi)


@dataclass
class Table:
    """A parsed table: its rows by ``k2``, each ``{column key: Cell}``, the runs ok (``(ok,
    total)`` per row) and, per row with failed runs, the sentence naming their seeds."""

    title: str
    rows: dict[float, dict[str, Cell]] = field(default_factory=dict)
    ok: dict[float, tuple[int, int]] = field(default_factory=dict)
    failed: dict[float, str] = field(default_factory=dict)
    #: The run length its spec sentence states (``simulation.t_final``), s; None if none.
    t_final: float | None = None

    @property
    def gains(self) -> list[float]:
        return list(self.rows)


Tables = dict[str, Table]


def _rounded(c: Cell) -> Cell:
    """The cell as the page shows it (3 significant digits)."""
    return _parse_cell(_cell_text(c))


def _table_from_frame(stem: str, df) -> Table:
    import numpy as np

    from shiptrack.studies.sweep_report import bootstrap_ci

    table = Table(TABLES[stem])
    for point, g in df.groupby("point", sort=True):
        k2 = float(g["controller.k2"].iloc[0])
        fails = rules.failures(g["status"], g["seed_index"])
        ok = g[g["status"] == "ok"]  # the means are over the runs that ended ok (as compare)
        row = {}
        for key, (_, col, scale) in COLUMNS.items():
            x = scale * ok[col].to_numpy(dtype=float)
            x = x[np.isfinite(x)]
            if x.size == 0:
                continue
            if np.all(x == x[0]):
                row[key] = _rounded(Cell(float(x[0]), float(x[0]), float(x[0])))
            else:
                lo, hi = bootstrap_ci(x, seed=int(point))  # as sweep-report's summary
                row[key] = _rounded(Cell(float(x.mean()), lo, hi))
        table.rows[k2] = row
        table.ok[k2] = (fails.ok, fails.runs)
        if fails.count:
            table.failed[k2] = fails.seeds_text()
    return table


# --------------------------------------------------------------------------- findings


@dataclass(frozen=True)
class Ref:
    """One cited cell: table stem, row ``k2``, column key."""

    table: str
    k2: float
    column: str

    def cell(self, tables: Tables) -> Cell:
        return tables[self.table].rows[self.k2][self.column]

    def text(self, tables: Tables) -> str:
        return f"{_cell_text(self.cell(tables))} {_UNIT[self.column]}"


@dataclass(frozen=True)
class Claim:
    """A comparison a finding asserts: ``a`` clearly below ``b`` (``op="<"``), or the two
    intervals overlap (``op="~"``), or ``a``'s whole interval at or above a number
    (``op=">="``, ``b`` a float)."""

    a: Ref
    op: str
    b: Ref | float

    def holds(self, tables: Tables) -> bool:
        a = self.a.cell(tables)
        if self.op == ">=":
            return a.lo >= float(self.b)
        if self.op == "<=":
            return a.hi <= float(self.b)
        b = self.b.cell(tables)
        return a.below(b) if self.op == "<" else a.overlaps(b)


@dataclass(frozen=True)
class Finding:
    """A stated finding: its title, the sentence (a template filled from the cells it
    cites, ``{0}``, ``{1}``, ... for ``cites[0]``, ``cites[1]``, ...), the cells, and
    the comparisons it asserts (all must hold for it to be stated)."""

    title: str
    template: str
    cites: tuple[Ref, ...]
    claims: tuple[Claim, ...]

    def holds(self, tables: Tables) -> bool:
        return all(c.holds(tables) for c in self.claims)

    def text(self, tables: Tables) -> str:
        sentence = self.template.format(*(r.text(tables) for r in self.cites))
        where: dict[str, dict[str, list[str]]] = {}
        for r in self.cites:
            cols = where.setdefault(r.table, {})
            cols.setdefault(COLUMNS[r.column][0], [])
            k = f"{r.k2:g}"
            if k not in cols[COLUMNS[r.column][0]]:
                cols[COLUMNS[r.column][0]].append(k)
        cited = "; ".join(
            f"table *{TABLES[t]}*, " + ", ".join(f"{h} at k2 = {', '.join(ks)}"
                                                 for h, ks in cols.items())
            for t, cols in where.items())
        if any(abs(r.k2) >= 1e6 for r in self.cites):
            cited += "; the rows at |k2| >= 1e6 run the sampled law's mixed gain (note below)"
        return f"**{self.title}.** {sentence} (Cites: {cited}.)"


def _g(k2: float) -> str:
    return f"{k2:g}"


def _have(tables: Tables, *stems: str) -> bool:
    return all(s in tables for s in stems)


def _best(tables: Tables, stem: str, col: str = "x") -> float:
    rows = tables[stem].rows
    return min(rows, key=lambda k: rows[k][col].mean)


def _noise(tables: Tables) -> Iterable[Finding]:
    t = "noise-50cm"
    if not _have(tables, t):
        return
    gains = tables[t].gains
    low = gains[0]
    if len(gains) >= 3:
        mid, far = gains[1], gains[2:]
        floor = min(tables[t].rows[k]["clipped"].lo for k in far)
        first = far[0]
        cites = (Ref(t, low, "clipped"), Ref(t, mid, "clipped"),
                 *(Ref(t, k, "clipped") for k in far))
        claims = (Claim(cites[0], "<", cites[1]), Claim(cites[1], "<", cites[2]),
                  *(Claim(Ref(t, k, "clipped"), ">=", floor) for k in far))
        f = Finding(
            "Noise drives the filter into its singularity",
            f"With 0.5 m GNSS noise the share of ticks at which `theta` is clipped off "
            f"`|theta_i| = pi/2` rises from {{0}} at k2 = {_g(low)} to {{1}} at {_g(mid)} "
            f"and at least {_num(floor)} % from {_g(first)} on ("
            + ", ".join(f"{{{i + 2}}}" for i in range(len(far))) + ").",
            cites, claims)
        if f.holds(tables):
            yield f
    if _have(tables, "noise-5cm"):
        yield from _noise_window(tables)


def _sigma(stem: str) -> float:
    return float(spec(stem)["set"]["gnss.noise_std"])


def _noise_window(tables: Tables) -> Iterable[Finding]:
    """The gains that match the best under each noise level, and |k2| sigma there."""
    good_ks, bad_ks = [], []
    for stem in ("noise-5cm", "noise-50cm"):
        rows = tables[stem].rows
        best = _best(tables, stem)
        ref = Ref(stem, best, "x")
        good = [k for k in rows if rows[k]["x"].overlaps(rows[best]["x"]) and k != best]
        bad = [k for k in rows if k not in good and k != best]
        sigma = _sigma(stem)
        good_ks += [abs(k) * sigma for k in [best, *good]]
        bad_ks += [abs(k) * sigma for k in bad]
        cites = (ref, *(Ref(stem, k, "x") for k in good), *(Ref(stem, k, "x") for k in bad))
        within = (f"the interval of k2 = {', '.join(_g(k) for k in good)} overlaps it ("
                  + ", ".join(f"{{{i + 1}}}" for i in range(len(good))) + ")"
                  if good else "no other gain's interval overlaps it")
        n = 1 + len(good)
        worse = (f"; {', '.join(_g(k) for k in bad)} are clearly worse ("
                 + ", ".join(f"{{{n + i}}}" for i in range(len(bad))) + ")" if bad else "")
        yield Finding(
            f"The best gains at {sigma:g} m GNSS noise",
            f"With {sigma:g} m GNSS noise the lowest x RMS error is at k2 = {_g(best)} "
            f"({{0}}); {within}{worse}.", cites,
            tuple(Claim(Ref(stem, k, "x"), "~", ref) for k in good)
            + tuple(Claim(ref, "<", Ref(stem, k, "x")) for k in bad))
    if not bad_ks or max(good_ks) >= min(bad_ks):
        return  # no single |k2| sigma separates the good gains from the bad ones
    yield Finding(
        "A rule of thumb for |k2| sigma",
        f"Across both noise tables every gain within the best interval has "
        f"`|k2| sigma_GNSS` <= {max(good_ks):.3g} rad, and every gain clearly worse has "
        f"`|k2| sigma_GNSS` >= {min(bad_ks):.3g} rad.", (), ())


def _disturbance(tables: Tables) -> Iterable[Finding]:
    t = "force-2e6"
    if not _have(tables, t):
        return
    gains = tables[t].gains
    chain = [k for k in (-1.5, -10.0, -3e6) if k in gains]
    if len(chain) >= 2:
        cites = tuple(Ref(t, k, "x") for k in chain)
        f = Finding(
            "Disturbances want high gain",
            "Under the random force of 2e6 N held 0.1 s (ideal sensors) the x RMS error "
            "falls from " + ", to ".join(f"{{{i}}} at k2 = {_g(k)}"
                                         for i, k in enumerate(chain)) + ".",
            cites, tuple(Claim(b, "<", a) for a, b in zip(cites, cites[1:], strict=False)))
        if f.holds(tables):
            yield f
    if _have(tables, "noise-50cm"):
        bn, bf = _best(tables, "noise-50cm"), _best(tables, t)
        if bn == bf:
            return
        cites = (Ref("noise-50cm", bn, "x"), Ref(t, bn, "x"), Ref(t, bf, "x"),
                 Ref("noise-50cm", bf, "x"))
        f = Finding(
            "No swept gain does both",
            f"The best gain under 0.5 m noise, k2 = {_g(bn)} ({{0}}), gives {{1}} under the "
            f"2e6 N force, clearly worse than {{2}} at k2 = {_g(bf)}, the best there; and "
            f"k2 = {_g(bf)} gives {{3}} under the noise.",
            cites, (Claim(cites[2], "<", cites[1]), Claim(cites[0], "<", cites[3])))
        if f.holds(tables):
            yield f


def _lowest(tables: Tables, stem: str, col: str, title: str, what: str) -> Finding | None:
    """``col`` is clearly lowest at one gain; and, if so, whether it grows with |k2|."""
    rows = tables[stem].rows
    best = _best(tables, stem, col)
    others = [k for k in rows if k != best]
    cites = (Ref(stem, best, col), *(Ref(stem, k, col) for k in others))
    claims = [Claim(cites[0], "<", r) for r in cites[1:]]
    text = (f"{what} is clearly lowest at k2 = {_g(best)} ({{0}}); at "
            f"{', '.join(_g(k) for k in others)} it is "
            + ", ".join(f"{{{i + 1}}}" for i in range(len(others))))
    gains = list(rows)
    steps = list(zip(gains, gains[1:], strict=False))
    if all(rows[a][col].below(rows[b][col]) for a, b in steps):
        text += ": it grows with |k2|."
        claims += [Claim(Ref(stem, a, col), "<", Ref(stem, b, col)) for a, b in steps]
    else:
        pairs = [(a, b) for i, a in enumerate(gains) for b in gains[i + 1:]]
        drop = next(((a, b) for a, b in pairs if rows[b][col].below(rows[a][col])), None)
        rise = next(((a, b) for a, b in pairs if rows[a][col].below(rows[b][col])), None)
        if drop is not None and rise is not None:
            (a, b), (c, d) = drop, rise
            ia, ib, ic, id_ = (0 if k == best else 1 + others.index(k) for k in (a, b, c, d))
            text += (f", so it is not monotonic in |k2| (k2 = {_g(b)} is clearly below "
                     f"k2 = {_g(a)}, k2 = {_g(d)} clearly above k2 = {_g(c)}).")
            claims += [Claim(cites[ib], "<", cites[ia]), Claim(cites[ic], "<", cites[id_])]
        else:
            text += "."
    f = Finding(title, text, cites, tuple(claims))
    return f if f.holds(tables) else None


def _saturation(tables: Tables) -> Iterable[Finding]:
    t = "monohull-thrust-limits"
    if not _have(tables, t):
        return
    f = _lowest(tables, t, "x", "Thrust limits: the best gain",
                "With the 32 m monohull's thrust limits (calm water, ideal sensors) the x RMS "
                "error")
    if f is not None:
        yield f
    gains = tables[t].gains
    lo, hi = gains[0], gains[-1]
    cites = (Ref(t, lo, "sat_u"), Ref(t, hi, "sat_u"), Ref(t, lo, "sat_r"), Ref(t, hi, "sat_r"))
    length = _t_final(t, tables)
    f = Finding(
        "High gain sits on the limits",
        f"The surge command is saturated {{0}} of the {length:g} s run at k2 = {_g(lo)} "
        f"and {{1}} at {_g(hi)}; the yaw command {{2}} and {{3}}.",
        cites, (Claim(cites[0], "<", cites[1]), Claim(cites[2], "<=", length),
                Claim(cites[3], "<=", length)))
    if f.holds(tables):
        yield f


def _t_final(stem: str, tables: Tables | None = None) -> float:
    """The run length of table ``stem``: the one its page states (a ``--quick`` page's
    short runs), else that of the shipped spec."""
    from shiptrack.io.scenario import load_scenario

    if tables is not None and stem in tables and tables[stem].t_final is not None:
        return float(tables[stem].t_final)
    s = spec(stem)
    return float(load_scenario(s["base"], s.get("set", {})).options.t_final)


def _model_error(tables: Tables) -> Iterable[Finding]:
    t = "monohull-model-error"
    if not _have(tables, t, "monohull-no-limits"):
        return
    gains = tables[t].gains
    worst_clean = max(gains, key=lambda k: tables["monohull-no-limits"].rows[k]["x"].hi)
    least_err = min(gains, key=lambda k: tables[t].rows[k]["x"].lo)
    cites = (*(Ref(t, k, "x") for k in gains), Ref("monohull-no-limits", worst_clean, "x"))
    f = Finding(
        "Model error leaves an along-track error",
        "With the plant's M x 1.3 and D x 0.7 (unlimited thrust, calm water) the x RMS error "
        "is " + ", ".join(f"{{{i}}} at k2 = {_g(k)}" for i, k in enumerate(gains))
        + f"; without model error it is at most {{{len(gains)}}} (the law has no integral "
        "action).",
        cites, (Claim(cites[-1], "<", Ref(t, least_err, "x")),))
    if f.holds(tables):
        yield f
    f = _lowest(tables, t, "x", "Model error, unlimited thrust: the best gain",
                "With model error and unlimited thrust the x RMS error")
    if f is not None:
        yield f
    if _have(tables, "monohull-limits-model-error"):
        f = _lowest(tables, "monohull-limits-model-error", "x",
                    "Model error and thrust limits",
                    "With model error and the thrust limits the x RMS error")
        if f is not None:
            yield f


def _sea_state(tables: Tables) -> Iterable[Finding]:
    t = "monohull-sea-state"
    if not _have(tables, t):
        return
    f = _lowest(tables, t, "x", "All together",
                "In `realistic-monohull` as shipped (0.5 m GNSS, 0.5 deg compass, limits, "
                "Hs 1.5 m, 0.5 m/s head current, 10 m/s wind; RMS after 40 s) the x RMS error")
    if f is not None:
        yield f


def _beam_current(tables: Tables) -> Iterable[Finding]:
    t = "monohull-beam-current"
    if not _have(tables, t):
        return
    from shiptrack.io.scenario import load_scenario

    s = spec(t)
    sc = load_scenario(s["base"], s.get("set", {}))
    rows = tables[t].rows
    gains = list(rows)
    least_y = min(gains, key=lambda k: rows[k]["y"].lo)
    least_v = min(gains, key=lambda k: rows[k]["sat_v"].lo)
    floor_y, floor_v = rows[least_y]["y"].lo, rows[least_v]["sat_v"].lo
    d22, speed = float(sc.vessel.D[1, 1]), float(sc.config["current.speed"])
    limit = float(sc.sampled.actuators.limit[1])
    cites = (Ref(t, least_y, "y"), Ref(t, least_v, "sat_v"))
    yield Finding(
        "What no gain fixes",
        f"The controller tracks the full pose, heading included, so it cannot crab into a "
        f"beam current: {speed:g} m/s across the track needs `d22 x {speed:g} = "
        f"{d22 * speed / 1e3:.3g} kN` of sway force against a {limit / 1e3:.3g} kN thruster. "
        f"At every swept gain the cross-track RMS error is at least {_num(floor_y)} m "
        f"(least at k2 = {_g(least_y)}: {{0}}) and sway is saturated at least "
        f"{_num(floor_v)} s of {_t_final(t, tables):g} s (least at k2 = {_g(least_v)}: {{1}}).",
        cites, tuple(Claim(Ref(t, k, "y"), ">=", floor_y) for k in gains)
        + tuple(Claim(Ref(t, k, "sat_v"), ">=", floor_v) for k in gains)
        + ((Claim(cites[0], ">=", 1.0),) if d22 * speed > limit else ()))


def _cybership(tables: Tables) -> Iterable[Finding]:
    t = "cybership2"
    if not _have(tables, t):
        return
    from shiptrack.io.scenario import load_scenario

    sigma = float(load_scenario("realistic-cybership2").config["gnss.noise_std"])
    k = tables[t].gains[0]
    cites = (Ref(t, k, "x"), Ref(t, k, "y"), Ref(t, k, "psi"), Ref(t, k, "clipped"))
    yield Finding(
        "CyberShip II",
        f"On CyberShip II in a basin (`realistic-cybership2`: {sigma * 1e3:g} mm position "
        f"noise, Froude-scaled sea state, its non-diagonal M and D) k2 = {_g(k)} tracks to "
        f"{{0}} / {{1}} / {{2}} RMS with {{3}} of ticks clipped: there `|k2| sigma` is "
        f"{abs(k) * sigma:.2g} rad.", cites, ())


#: The finding generators, in page order.
GENERATORS = (_noise, _disturbance, _saturation, _model_error, _sea_state, _beam_current,
              _cybership)


def findings(tables: Tables) -> list[Finding]:
    """Every finding whose comparisons hold in ``tables``."""
    return [f for gen in GENERATORS for f in gen(tables) if f.holds(tables)]


def deadbeat_note(tables: Tables) -> str:
    """What law the sampled loop runs at the largest swept gains (``gains.deadbeat_fraction``)."""
    from shiptrack.control.gains import deadbeat_fraction, k2_deadbeat
    from shiptrack.io.scenario import load_scenario

    bases: dict[str, list[str]] = {}
    for stem in tables:
        bases.setdefault(spec(stem)["base"], []).append(stem)
    gains = sorted({k for t in tables.values() for k in t.gains})[:2]
    lines = []
    for base in bases:
        sc = load_scenario(base, {"simulation.loop": "sampled", "controller.rate": 10.0})
        h = sc.sampled.controller.period
        v = sc.vessel
        parts = []
        for k2 in gains:
            frac = deadbeat_fraction(v, k2, h)
            parts.append(f"at k2 = {k2:g}: " + ", ".join(f"{100 * f:.3g} %" for f in frac))
        lines.append(f"- `{base}` ({v.name}, h = {h:g} s, modes in increasing eigenvalue of "
                     f"M): {'; '.join(parts)}; every mode is within 0.1 % of dead-beat only "
                     f"from k2 = {k2_deadbeat(v, h):.3g}.")
    return ("**What the largest gains run in the sampled loop.** The sampled law's gain "
            "`K_eff` is the fraction `1/(1 + mu/(h|k2|))` of the dead-beat gain `mu/h` along "
            "each eigenvalue `mu` of M ([gains.md](gains.md)); near 0 `k2` sets the command, "
            "near 1 the period `h` does. So the rows at the largest |k2| are not the paper's "
            "continuous law at that gain but this mixed law:\n\n" + "\n".join(lines))


# --------------------------------------------------------------------------- the page


INTRO = """# Robustness: what k2 works on a real ship

See [realism.md](realism.md) for the sensor, actuator and sea models,
[scenarios.md](scenarios.md) for the keys and [sweeps.md](sweeps.md) for the sweep specs.

All runs use the sampled-data output-feedback loop at 10 Hz (the controller sees only
sampled, possibly noisy GNSS position and compass heading).  Every gain swept is below
-1, the paper's convergence condition (`tests/test_gain_sign.py`).  Tracking RMS errors
are of the true pose, over the samples after the transient named under each table.
"ticks clipped" is the share of controller ticks at which the filter variable
`theta = Atan f` had to be held off its singularity `|theta_i| = pi/2`
(`controller.singular_policy = "clip"`); with `"stop"` each of those runs would end as
`filter_singular` at the first such tick.  Rows where nearly every tick clips are
chaotic: read them as "unusable", not as precise figures.

**How to read the tables.** Each table is one sweep spec shipped with the package
(`shiptrack/sweeps/robustness-*.toml`), each row one gain, each cell the mean over the
seeds of that row and, in brackets, the percentile-bootstrap 95 % interval of that
mean (2,000 resamples, as `shiptrack sweep-report`), over the runs that ended `ok`.
A cell without brackets had the same value at every seed (the table has no random
input).  "runs failed" is each row's failure rate: the runs that did not end `ok`
(diverged, filter_singular), which are left out of the means, as `shiptrack compare`
leaves them out; the sentence under a table names their status and seed indices.
"Clearly below" in a finding means the two intervals do not overlap.  Every run
is a plain set of overrides: `shiptrack.sweep.load(DIR)` gives its row and
`shiptrack.sweep.rerun_command(row, base)` the `shiptrack run` command that repeats it.
"""


def _table_md(stem: str, table: Table, s: dict[str, Any]) -> list[str]:
    cols = [k for k in COLUMNS if any(k in r for r in table.rows.values())]
    if all(r.get(k, Cell(0, 0, 0)).hi == 0 for r in table.rows.values()
           for k in ("sat_u", "sat_v", "sat_r")):
        cols = [k for k in cols if not k.startswith("sat_")]
    lines = [f"#### {table.title}", "",
             "| k2 | runs failed | " + " | ".join(COLUMNS[k][0] for k in cols) + " |",
             "|---|---|" + "---|" * len(cols)]
    for k2, row in table.rows.items():
        ok, n = table.ok[k2]
        lines.append(f"| {k2:g} | {_rate_text(ok, n)} | "
                     + " | ".join(_cell_text(row[k]) if k in row else "n/a" for k in cols)
                     + " |")
    if table.failed:
        lines += ["", _failed_sentence(table)]
    fixed = s.get("set", {})
    shown = ", ".join(f"`{k}={v}`" for k, v in fixed.items()) or "nothing"
    transient = fixed.get("report.transient")
    if transient is None:
        from shiptrack.io.scenario import load_scenario

        transient = load_scenario(s["base"]).report.transient
    lines += ["", f"Spec `robustness-{stem}.toml`: scenario `{s['base']}` with {shown}; "
              f"{s['seeds']} seeds per row (sweep seed {s.get('seed', 0)}); RMS over "
              f"t >= {transient:g} s.", ""]
    return lines


def _rate_text(ok: int, n: int) -> str:
    """``"18 of 30 (60 %)"``: as :meth:`shiptrack.studies.rules.Failures.rate_text`."""
    return rules.Failures(n, (("failed", tuple(range(n - ok))),)).rate_text()


def _failed_sentence(table: Table) -> str:
    parts = [f"k2 = {k2:g}: {_rate_text(*table.ok[k2])}, {text}"
             for k2, text in table.failed.items()]
    return ("Runs failed (left out of the means): " + "; ".join(parts) + ".")


def render(tables: Tables, quick: bool, wall: float | None, command: str,
           finished: int | None = None, work: str | Path = "out/robustness") -> str:
    """The page: intro, findings generated from ``tables``, the tables (``work``: the
    folder the sweeps ran into, as the page names it)."""
    all_specs = specs(quick)
    lines = [INTRO.rstrip(), ""]
    took = f" in {wall:.0f} s on {_cores()} cores" if wall is not None else ""
    lines += [f"This page is generated: `{command}`{took} (runs the sweeps into "
              f"`{Path(work).as_posix()}/<table>/`, resumable, then renders).", ""]
    if finished is not None:
        lines += [f"**Interrupted (Ctrl-C): {finished} of {len(all_specs)} tables finished; "
                  "the page below holds only those.  Run the same command again to "
                  "continue.**", ""]
    parsed = parse_tables(_tables_section(tables, all_specs))
    lines += ["## Findings", "",
              "Each sentence below is generated from the tables and names the cells it "
              "reads; one whose comparison does not hold in the numbers is not stated "
              "(`tests/test_robustness.py` checks them against the tables).", ""]
    lines += [f"{i}. {f.text(parsed)}" for i, f in enumerate(findings(parsed), 1)]
    lines += ["", deadbeat_note(parsed), ""]
    lines += [_tables_section(tables, all_specs)]
    return "\n".join(lines).rstrip() + "\n"


def _tables_section(tables: Tables, all_specs: dict[str, dict]) -> str:
    lines = ["## Tables", ""]
    for stem, table in tables.items():
        lines += _table_md(stem, table, all_specs[stem])
    return "\n".join(lines)


def _cores() -> int:
    from shiptrack.studies.sweep import _cores as cores

    return cores()


def parse_tables(text: str) -> Tables:
    """The tables of a rendered page (from its ``## Tables`` section), by spec stem."""
    stems = {title: stem for stem, title in TABLES.items()}
    section = text.split("\n## Tables\n", 1)[-1]
    out: Tables = {}
    for block in re.split(r"^#### ", section, flags=re.M)[1:]:
        title, _, body = block.partition("\n")
        table = Table(title.strip())
        rows = [ln for ln in body.splitlines() if ln.startswith("|")]
        header = [h.strip() for h in rows[0].strip("|").split("|")]
        for line in rows[2:]:
            cells = [c.strip() for c in line.strip("|").split("|")]
            k2 = float(cells[0])
            rate = re.fullmatch(r"(\d+) of (\d+) \([\d.e+-]+ %\)", cells[1])
            if header[1] != "runs failed" or rate is None:
                raise ValueError(f"table {title.strip()!r}, k2 = {cells[0]}: the second "
                                 f"column must be 'runs failed', 'F of N (P %)'; got "
                                 f"{header[1]!r}, {cells[1]!r}")
            failed, n = int(rate.group(1)), int(rate.group(2))
            table.ok[k2] = (n - failed, n)
            table.rows[k2] = {_HEADER_KEY[h]: _parse_cell(c)
                              for h, c in zip(header[2:], cells[2:], strict=True) if c != "n/a"}
        length = re.search(r"`simulation\.t_final=([^`]+)`", body)
        table.t_final = float(length.group(1)) if length else None
        note = re.search(r"^Runs failed \(left out of the means\): (.*)\.$", body, flags=re.M)
        for part in (note.group(1).split("; k2 = ") if note else []):
            k2_text, _, rest = part.removeprefix("k2 = ").partition(": ")
            table.failed[float(k2_text)] = rest.split(", ", 1)[1] if ", " in rest else rest
        out[stems[table.title]] = table
    return out


def check_page(text: str) -> list[str]:
    """Problems of a rendered page: every finding regenerated from its own tables must
    be there, word for word, with its comparisons holding, and no other finding; every
    row with failed runs has them named, seed by seed, under its table."""
    tables = parse_tables(text)
    want = findings(tables)
    problems = []
    for f in want:
        if not f.holds(tables):  # findings() keeps only those that hold
            problems.append(f"does not hold: {f.title}")
    stated = re.findall(r"^\d+\. (\*\*.*)$", text.split("\n## Findings\n", 1)[-1]
                        .split("\n## Tables\n", 1)[0], flags=re.M)
    expected = [f.text(tables) for f in want]
    for s in stated:
        if s not in expected:
            problems.append(f"stated but not generated from the tables: {s[:120]}")
    for e in expected:
        if e not in stated:
            problems.append(f"generated from the tables but not stated: {e[:120]}")
    note = deadbeat_note(tables)
    if note not in text:
        problems.append("the dead-beat note differs from gains.deadbeat_fraction")
    return problems + failure_problems(tables)


def failure_problems(tables: Tables) -> list[str]:
    """Rows whose failed runs are not named, seed by seed, under their table."""
    problems = []
    for stem, table in tables.items():
        for k2, (ok, n) in table.ok.items():
            named = table.failed.get(k2)
            seeds = re.findall(r"\d+", re.sub(r"\S+ at seeds? ", "", named or ""))
            if len(seeds) != n - ok:
                problems.append(f"table {TABLES.get(stem, stem)}, k2 = {k2:g}: {n - ok} runs "
                                f"failed, the sentence under the table names {len(seeds)} "
                                "seeds")
    return problems


def main_robustness(quick: bool, out: str | None, workers: int | None = None,
                    work: str | None = None) -> str:
    """Run the sweeps, render the page, print it and write it to ``out`` if given.

    On Ctrl-C the tables that finished are rendered, printed and written (marked as
    interrupted), then ``KeyboardInterrupt`` is raised (exit 130); the interrupted
    table's committed chunks stay in ``work`` for the next run.
    """
    command = "shiptrack robustness" + (" --quick" if quick else "") + (
        f" --out {out}" if out else "") + (f" --work {work}" if work else "")
    work = work or ("out/robustness-quick" if quick else "out/robustness")
    start = time.perf_counter()
    finished: dict[str, Table] = {}

    def done(stem: str, frame) -> None:
        finished[stem] = _table_from_frame(stem, frame)

    interrupted = False
    try:
        run_tables(quick, workers, work, done)
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - start
    text = render(finished, quick, None if interrupted else wall, command,
                  len(finished) if interrupted else None, work)
    print(text, end="")
    if out:
        from shiptrack.io.output import atomic_write

        atomic_write(Path(out), lambda tmp: tmp.write_text(text))
    if interrupted:
        raise KeyboardInterrupt  # exit 130, after writing what finished
    return text
