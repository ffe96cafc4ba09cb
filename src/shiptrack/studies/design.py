"""``shiptrack design``: choose k2 (and the controller rate) for a scenario (issue 12, items 4-5).

The design puts three things side by side for one scenario:

* the **certified** range ``k2 <= certified_k2_max``
  (:func:`shiptrack.control.certificate.certify`, with its proven margin).  The
  certificate covers the nominal continuous loop (law 16 on the exact model, eq 14); for
  a sampled scenario (held commands, thruster limits, sensor noise) the threshold only
  bounds the search, and the gain found there is tuned and its performance measured,
  not certified;
* the **empirical** threshold: the one stored in ``vessels/thresholds.json`` for the
  vessel and reference kind (:func:`shiptrack.studies.threshold.stored_threshold`), or a
  fresh bisection (:func:`shiptrack.studies.threshold.empirical_threshold`) when none is
  stored for this vessel and reference;
* the **recommended** gain: the minimiser of a stated cost (:data:`WEIGHTS`,
  :func:`run_cost`) over a seeded tuning set, searched inside the certified range of
  the nominal continuous loop.

The cost of one seed (dimensionless; each term is documented in ``docs/design.md``)::

    J = w_d E_d + w_n E_n + w_f F + w_s S + w_x X

* ``E_d``: RMS tracking error after ``report.transient`` under the scenario as given
  (disturbance, sea, sensors), ``hypot(rms_x, rms_y) / report.settle_position + rms_psi
  / report.settle_heading``: the error in units of the scenario's own settling bands.
* ``E_n``: the same with every environmental force off (``waves.hs = 0``,
  ``wind.mean_speed = 0``, ``current.type = "none"``) and the sensors kept: the noise
  amplification of the filter under the scenario's sensor model.  Only for a sampled
  scenario with a noisy sensor; otherwise 0 (and said so).
* ``F``: force against the thruster limits, from the disturbed run: the mean over axes of
  the fraction of the horizon the command spent beyond the limit (``time_saturated /
  t_final``) plus the mean over axes of ``max(0, peak_tau / budget - 1)``.  The budget is
  ``actuators.limit`` where finite (the applied force never exceeds it, so that part is
  then 0), else twice the scenario's disturbance bound per axis (a continuous scenario
  with a random held force), else there is no budget.
* ``S``: the filter's time at its singularity: the share of controller ticks at which
  ``theta`` was held off ``pi/2`` (sampled loop, ``ticks_clipped`` of the sweep rows), or
  the share of the horizon lost when a continuous run ended ``filter_singular``; the mean
  over the variants.
* ``X``: the share of the seed's runs that did not end ``ok``; such a run's error term is
  :data:`ERROR_CAP`.

Every evaluation is a batch of runs built by the sweep machinery
(:mod:`shiptrack.studies.sweep`): the coarse grid (k2, or k2 x rate for a sampled
scenario) through :func:`shiptrack.sweep.run` into ``DIR/sweeps/``, the bounded
refinement (:func:`scipy.optimize.minimize_scalar` on ``log10 |k2|``) and the held-out
check in process through the same expansion and chunk runner.  Tuning and held-out seeds
are derived with :func:`shiptrack.seeds.derive_key_seeds` from two different batch seeds
and checked disjoint.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.io.schema import ScenarioError, show

__all__ = ["WEIGHTS", "ERROR_CAP", "NOISE_ONLY", "PAPER_K2", "DesignOptions", "design",
           "run_cost", "pareto_front", "write_report", "main_design", "cost_setup", "seed_sets",
           "check_counts"]

#: Weights of the cost terms (:func:`run_cost`).
WEIGHTS = {"disturbance": 1.0, "noise": 1.0, "force": 1.0, "singular": 1.0, "failure": 10.0}
#: Error term (in settling bands) of a run that did not end ``ok``, and the largest one kept.
ERROR_CAP = 100.0
#: Overrides of the noise-only variant: every environmental force off, sensors kept.
NOISE_ONLY = {"waves.hs": 0.0, "wind.mean_speed": 0.0, "current.type": "none"}
#: The paper's Figure-1 gain with the sign corrected (``docs/paper-errata.md``); for a
#: ``paper-*`` scenario the paper's gain is the scenario's own.
PAPER_K2 = -3e6
#: Gains above the certified threshold (as multiples of it) added to the grid for the
#: trade-off figure; never recommended.
UNCERTIFIED_FACTORS = (0.25, 0.5)
#: What the certificate covers (``design.json``'s ``certified.covers``, and design.md).
COVERS = ("the nominal continuous loop: law (16) on the exact model, no sampling, thruster "
          "limits or sensor noise (eq 14)")
#: Batch seeds of the tuning and the held-out set.
TUNING_SEED, HELD_OUT_SEED = 1201, 1202
_METRICS = ["rms_e", "peak_tau", "time_saturated"]
_NOISE_KEYS = ("gnss.noise_std", "compass.noise_std", "gyro.noise_std")


@dataclass(frozen=True)
class DesignOptions:
    """Sizes of a design.

    Attributes
    ----------
    tuning_seeds, held_out_seeds : int
        Seeds per gain in the tuning and the held-out set.
    grid : int
        Gains on the coarse ``log10 |k2|`` grid (per controller rate).
    rates : int
        Controller rates tried for a sampled scenario (1 or 3: half, same, double).
    refine : int
        Largest number of cost evaluations of the bounded refinement.
    """

    tuning_seeds: int = 6
    held_out_seeds: int = 12
    grid: int = 8
    rates: int = 3
    refine: int = 8

    def check(self) -> None:
        """Raise :class:`ScenarioError` naming the option that is out of range."""
        check_counts(self, (("tuning_seeds", "--seeds", 2), ("held_out_seeds", "--held-out", 2),
                            ("grid", "--grid", 3), ("refine", "refine", 0)))
        if self.rates not in (1, 3):
            raise ScenarioError("--rates", f"must be 1 or 3, got {show(self.rates)}")


def check_counts(options: Any, table: Sequence[tuple[str, str, int]]) -> None:
    """Each ``(attribute, flag, least)`` of ``table`` an integer >= least, else refused.

    Raises :class:`ScenarioError` naming the flag (shared with :mod:`shiptrack.studies.tune`).
    """
    for name, flag, low in table:
        v = getattr(options, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ScenarioError(flag, f"must be an integer >= {low}, got {show(v)}")


# --------------------------------------------------------------------------- the cost


def _num(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return math.nan
    return v


def _error_term(row: Mapping[str, Any], bands: tuple[float, float]) -> float:
    if row.get("status") != "ok":
        return ERROR_CAP
    e = (math.hypot(_num(row, "rms_e_x_m"), _num(row, "rms_e_y_m")) / bands[0]
         + _num(row, "rms_e_psi_rad") / bands[1])
    return min(e, ERROR_CAP) if math.isfinite(e) else ERROR_CAP


def _singular_term(row: Mapping[str, Any], t_final: float) -> float:
    clipped = _num(row, "ticks_clipped")
    if math.isfinite(clipped):
        return clipped
    if row.get("status") == "filter_singular":
        t_end = _num(row, "t_end_s")
        return max(0.0, 1.0 - t_end / t_final) if math.isfinite(t_end) else 1.0
    return 0.0


def _force_term(row: Mapping[str, Any], t_final: float, budget: Sequence[float]) -> float:
    sat = [_num(row, c) for c in ("time_saturated_u_s", "time_saturated_v_s",
                                  "time_saturated_r_s")]
    sat_part = float(np.mean([s / t_final if math.isfinite(s) else 0.0 for s in sat]))
    peaks = [_num(row, c) for c in ("peak_tau_u_N", "peak_tau_v_N", "peak_tau_r_N_m")]
    over = [max(0.0, p / b - 1.0) if math.isfinite(p) and math.isfinite(b) and b > 0 else 0.0
            for p, b in zip(peaks, budget, strict=True)]
    return sat_part + float(np.mean(over))


def run_cost(disturbed: Mapping[str, Any], noise: Mapping[str, Any] | None, *,
             bands: tuple[float, float], t_final: float,
             budget: Sequence[float]) -> dict[str, float]:
    """The cost of one seed, and its terms (module docstring; ``docs/design.md``).

    Parameters
    ----------
    disturbed : mapping
        The seed's sweep row (``status``, ``t_end_s``, ``ticks_clipped`` and the
        ``rms_e``, ``peak_tau``, ``time_saturated`` columns) under the scenario as given.
    noise : mapping or None
        The same seed's row in the noise-only variant (None: no such variant).
    bands : (float, float)
        ``report.settle_position`` (m) and ``report.settle_heading`` (rad).
    t_final : float
        The horizon, s.
    budget : sequence of 3 floats
        Force budget per axis (N, N, N m; ``inf``: none).

    Returns
    -------
    dict
        ``cost`` and the weighted terms' raw values ``E_d``, ``E_n``, ``F``, ``S``, ``X``.
    """
    rows = [disturbed] + ([noise] if noise is not None else [])
    e_d = _error_term(disturbed, bands)
    e_n = _error_term(noise, bands) if noise is not None else 0.0
    f = _force_term(disturbed, t_final, budget)
    s = float(np.mean([_singular_term(r, t_final) for r in rows]))
    x = float(np.mean([r.get("status") != "ok" for r in rows]))
    w = WEIGHTS
    cost = (w["disturbance"] * e_d + w["noise"] * e_n + w["force"] * f + w["singular"] * s
            + w["failure"] * x)
    return {"cost": cost, "E_d": e_d, "E_n": e_n, "F": f, "S": s, "X": x}


def _ci(values: Sequence[float]) -> dict[str, float]:
    """Mean and 95 % t interval of ``values`` (NaN-free)."""
    from scipy import stats

    v = np.asarray(values, dtype=float)
    n = int(v.size)
    mean = float(np.mean(v)) if n else math.nan
    if n < 2:
        return {"n": n, "mean": mean, "lo": math.nan, "hi": math.nan}
    half = float(stats.t.ppf(0.975, n - 1) * np.std(v, ddof=1) / math.sqrt(n))
    return {"n": n, "mean": mean, "lo": mean - half, "hi": mean + half}


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points (both coordinates minimised), by the first.

    A point is dominated when another is no worse in both coordinates and better in one.
    """
    pts = [(float(a), float(b)) for a, b in points]
    keep = []
    for i, (a, b) in enumerate(pts):
        if not (math.isfinite(a) and math.isfinite(b)):
            continue
        dominated = any((c <= a and d <= b and (c < a or d < b))
                        for j, (c, d) in enumerate(pts) if j != i
                        and math.isfinite(c) and math.isfinite(d))
        if not dominated:
            keep.append(i)
    return sorted(keep, key=lambda i: pts[i])


# --------------------------------------------------------------------------- the scenario


@dataclass(frozen=True)
class _Setup:
    source: str
    overrides: dict[str, Any]
    scenario: Any
    sampled: bool
    k2_default: float
    rate_default: float | None
    noise: bool
    bands: tuple[float, float]
    t_final: float
    budget: tuple[float, float, float]
    budget_source: str
    paper_k2: float


def _setup(source: str, overrides: Mapping[str, Any]) -> _Setup:
    from shiptrack.io.scenario import load_scenario

    sc = load_scenario(source, dict(overrides))
    cfg = sc.config or {}
    if cfg.get("controller.type", "atan") != "atan":
        raise ScenarioError("controller.type", f"design tunes the atan law's k2; got "
                            f"{show(cfg['controller.type'])}")
    if cfg.get("controller.tuning", "scenario") != "scenario":
        raise ScenarioError("controller.tuning", 'design sets controller.k2 itself; needs '
                            '"scenario"')
    return cost_setup(source, overrides, sc)


def cost_setup(source: str, overrides: Mapping[str, Any], sc: Any) -> _Setup:
    """What :func:`run_cost` needs of a loaded scenario (any law): bands, horizon, budget.

    Shared with :mod:`shiptrack.studies.tune`.  The force budget is
    ``actuators.limit`` where finite, else twice ``disturbance.magnitude``, else none.
    """
    cfg = sc.config or {}
    sampled = sc.sampled is not None
    rate = float(cfg.get("controller.rate", 10.0)) if sampled else None
    noise = sampled and any(float(cfg.get(k, 0.0) or 0.0) > 0 for k in _NOISE_KEYS
                            if not k.startswith("gyro.") or cfg.get("gyro.enabled"))
    limit = cfg.get("actuators.limit") if sampled else None
    if limit is not None and np.all(np.isfinite(np.broadcast_to(np.asarray(limit, float), 3))):
        budget = tuple(float(x) for x in np.broadcast_to(np.asarray(limit, float), 3))
        why = "actuators.limit"
    elif hasattr(sc.disturbance, "magnitude"):
        budget = tuple(2.0 * float(x) for x in np.abs(np.asarray(sc.disturbance.magnitude)))
        why = "2 x disturbance.magnitude (no thruster limits)"
    else:
        budget, why = (math.inf,) * 3, "none (no thruster limits, no disturbance bound)"
    name = str(cfg.get("meta.name", sc.name or ""))
    k2 = float(sc.controller.k2)
    return _Setup(source=source, overrides=dict(overrides), scenario=sc, sampled=sampled,
                  k2_default=k2, rate_default=rate, noise=noise,
                  bands=(float(sc.report.settle_position), float(sc.report.settle_heading)),
                  t_final=float(sc.options.t_final), budget=budget, budget_source=why,
                  paper_k2=k2 if name.startswith("paper-") else PAPER_K2)


def _base_for_spec(source: str) -> str:
    p = Path(source)
    return str(p.resolve()) if p.suffix == ".toml" and p.exists() else source


def _variants(s: _Setup) -> dict[str, dict[str, Any]]:
    out = {"disturbed": {}}
    if s.noise:
        out["noise"] = dict(NOISE_ONLY)
    return out


def _spec(s: _Setup, variant: dict[str, Any], k2s: Sequence[float],
          rates: Sequence[float] | None, seeds: int, seed: int) -> dict[str, Any]:
    grid: dict[str, list] = {"controller.k2": [float(k) for k in k2s]}
    if rates is not None:
        grid["controller.rate"] = [float(r) for r in rates]
    fixed = {k: v for k, v in {**s.overrides, **variant}.items()
             if k not in grid}
    return {"base": _base_for_spec(s.source), "seeds": int(seeds), "seed": int(seed),
            "metrics": list(_METRICS), "set": fixed, "grid": grid}


def _rows_in_process(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows of a sweep spec run here (the sweep's own expansion and chunk runner)."""
    from shiptrack.studies import sweep as _sw

    sw = _sw.expand(spec)
    runs = sw.runs()
    got = _sw._run_chunk(sw.base, [(r.run_id, r.point, r.seed_index, r.overrides)
                                   for r in runs], sw.metrics, _sw._cores(), False)
    rows = []
    for run, row in zip(runs, got["rows"], strict=True):
        rows.append({**row, **{k: run.overrides[k] for k in sw.varied},
                     "_seeds": {k: run.overrides[k] for k in sw.all_seed_keys
                                if k in run.overrides}})
    return rows


def _rows_sweep(spec: dict[str, Any], folder: Path) -> list[dict[str, Any]]:
    """Rows of a sweep spec run by :func:`shiptrack.sweep.run` into ``folder``."""
    from shiptrack.studies import sweep as sweeps  # shiptrack.sweep's implementation

    if folder.exists():
        shutil.rmtree(folder)
    sweeps.run(spec, folder, progress=False)
    df = sweeps.load(folder)
    rows = df.to_dict("records")
    for r in rows:
        over = json.loads(r["overrides"])
        r["_seeds"] = {k: v for k, v in over.items() if k.endswith(".seed")}
    return rows


def _costs(s: _Setup, rows: dict[str, list[dict]], rate_key: bool) -> dict[tuple, dict]:
    """Per (k2, rate) point: per-seed costs and their summary."""
    by: dict[str, dict[tuple, dict]] = {}
    for variant, rs in rows.items():
        for r in rs:
            key = (float(r["controller.k2"]),
                   float(r["controller.rate"]) if rate_key else s.rate_default)
            by.setdefault(variant, {}).setdefault(key, {})[int(r["seed_index"])] = r
    out = {}
    for key, seeds in by["disturbed"].items():
        per = []
        for i in sorted(seeds):
            noise = by["noise"][key][i] if "noise" in by else None
            per.append({"seed_index": i, **run_cost(seeds[i], noise, bands=s.bands,
                                                     t_final=s.t_final, budget=s.budget),
                        "seeds": seeds[i]["_seeds"]})
        summary = {t: _ci([p[t] for p in per]) for t in ("cost", "E_d", "E_n", "F", "S", "X")}
        out[key] = {"k2": key[0], "rate": key[1], "per_seed": per, **summary}
    return out


# --------------------------------------------------------------------------- the thresholds


def _certified(s: _Setup) -> dict[str, Any]:
    from shiptrack.control.certificate import certify
    from shiptrack.control.gains import k2_sufficient_block, k2_sufficient_generic

    cert = certify(s.scenario.vessel, s.scenario.reference)
    return {"k2_max": cert.threshold, "margin": cert.margin, "grid_value": cert.grid_value,
            "method": "control.certificate.certify (worst case of sym Q, heading grid "
            f"{cert.n_grid} + Lipschitz margin)",
            "block": k2_sufficient_block(s.scenario.vessel, s.scenario.reference),
            "generic": k2_sufficient_generic(s.scenario.vessel, s.scenario.reference),
            "covers": COVERS,
            "reference": {"max_speed": cert.bounds.max_speed,
                          "max_yaw_rate": cert.bounds.max_yaw_rate}}


def _stored_matches(s: _Setup, entry: Mapping[str, Any]) -> bool:
    """The stored entry was measured for this reference: the same proven rate bounds."""
    from shiptrack.control.certificate import ReferenceBounds
    from shiptrack.world.reference import UncoveredReference

    ref = entry.get("reference") or {}
    try:
        b = ReferenceBounds.of(s.scenario.reference)
    except UncoveredReference:
        return False
    return all(math.isclose(getattr(b, k), float(ref.get(k, math.nan)), rel_tol=1e-9,
                            abs_tol=1e-12) for k in ("max_speed", "max_yaw_rate", "max_accel"))


def _empirical(s: _Setup, certified: float) -> dict[str, Any]:
    import dataclasses

    from shiptrack.studies import threshold as th

    kind = str((s.scenario.config or {}).get("reference.type", "paper"))
    entry = th.stored_threshold(s.scenario.vessel.name, kind)
    if entry is not None and _stored_matches(s, entry):
        return {"k2_max": float(entry["empirical"]), "failed_at": float(entry["empirical_failed"]),
                "margin": abs(float(entry["empirical_failed"]) - float(entry["empirical"])),
                "source": f"stored: vessels/thresholds.json ({s.scenario.vessel.name}, {kind} "
                          "reference; scripts/measure_thresholds.py)",
                "protocol": entry.get("protocol")}
    # A fresh, shorter bisection for a vessel or reference that has no stored threshold.
    from shiptrack.control.controller import AtanTracking
    from shiptrack.io.scenario import Scenario
    from shiptrack.sim.options import SimulationOptions

    base_p = th.PROTOCOLS.get(s.scenario.vessel.name, th.Protocol())
    p = dataclasses.replace(base_p, n_starts=8)
    ref = s.scenario.reference
    base = Scenario(vessel=s.scenario.vessel, reference=ref,
                    controller=AtanTracking(s.scenario.vessel, -1.0, "output"),
                    eta0=ref.evaluate(0.0)[0], nu0=np.zeros(3),
                    options=SimulationOptions(t_final=p.t_final, rtol=p.rtol, atol=p.atol,
                                              output_dt=0.5), name="design-threshold")
    r = th.empirical_threshold(base, p, k2_good=min(certified, -1e-3), k2_bad=0.0,
                               rel_tol=0.02)
    return {"k2_max": r.converged, "failed_at": r.failed, "margin": abs(r.failed - r.converged),
            "source": "fresh bisection (no stored threshold for this vessel and reference): "
                      "studies.threshold.empirical_threshold, 8 starts, 2 % tolerance",
            "protocol": dataclasses.asdict(p)}


# --------------------------------------------------------------------------- the design


def design(source: str, overrides: Mapping[str, Any] | None = None,
           out: str | Path | None = None, options: DesignOptions | None = None,
           progress: Callable[[float, float], None] | None = None) -> dict[str, Any]:
    """Design k2 (and the controller rate of a sampled scenario) for a scenario.

    Parameters
    ----------
    source : str
        A built-in scenario name or a scenario file.
    overrides : mapping, optional
        Scenario keys set on every run (``--set``).
    out : str or path, optional
        Where the grid sweeps go (``out/sweeps/``); None runs them in process.
    options : DesignOptions, optional
    progress : callable, optional
        ``progress(done, total)`` after each stage (7 stages).

    Returns
    -------
    dict
        The content of ``design.json`` (:func:`write_report`).

    Notes
    -----
    The steps, one helper each: the certified and the empirical threshold
    (:func:`_certified`, :func:`_empirical`), the search range (:func:`_search_range`),
    the coarse grid (:func:`_grid_points`), the rate and a bounded refinement of k2
    (:func:`_refine`), the held-out comparison (:func:`_held_out`, :func:`_paired`), the
    analytic bound (:func:`_ultimate_bound`), the Pareto front (:func:`_pareto`) and the
    report (:func:`_design_result`).
    """
    opt = options or DesignOptions()
    opt.check()
    hook = progress or (lambda d, t: None)
    start = time.perf_counter()
    s = _setup(source, overrides or {})
    stages = 7
    hook(0, stages)

    certified = _certified(s)
    hook(1, stages)
    empirical = _empirical(s, certified["k2_max"])
    hook(2, stages)

    search = _search_range(s, certified["k2_max"], opt)
    variants = _variants(s)

    # Seeds: two batch seeds, checked disjoint.
    keys = seed_sets(s, variants, opt.tuning_seeds, opt.held_out_seeds)[0]

    # 1. The coarse grid, through shiptrack.sweep.run.
    points = _grid_points(s, variants, search, opt, out)
    hook(3, stages)

    # 2. The rate, then a bounded refinement of log10|k2| at that rate.
    chosen, evaluated, refine = _refine(s, variants, points, certified["k2_max"],
                                        search.rates, opt)
    hook(4, stages)

    # 3. Held-out seeds: tuned, paper, default, paired.
    gains = {"recommended": (chosen["k2"], chosen["rate"]),
             "paper": (s.paper_k2, s.rate_default),
             "default": (s.k2_default, s.rate_default)}
    held = _held_out(s, variants, gains, search.rates, opt)
    hook(5, stages)
    paired = _paired(held, gains)

    # 4. Predicted performance: the tuning set, and the analytic bound (continuous loop).
    ultimate = _ultimate_bound(s, chosen["k2"], certified["k2_max"])

    # 5. Pareto front over every tuning evaluation.
    all_points, second, front = _pareto(s, points, evaluated)
    hook(6, stages)

    result = _design_result(s, opt, certified=certified, empirical=empirical, search=search,
                            refine=refine, keys=keys, chosen=chosen, gains=gains, held=held,
                            paired=paired, ultimate=ultimate,
                            pareto=(all_points, second, front))
    result["wall_s"] = time.perf_counter() - start
    hook(7, stages)
    return result


@dataclass(frozen=True)
class _SearchRange:
    """The gains and rates a design searches (:func:`_search_range`)."""

    rates: list[float] | None
    k2_lo: float
    grid_k2: list[float]
    extra_k2: list[float]


def _search_range(s: _Setup, cert_k2: float, opt: DesignOptions) -> _SearchRange:
    """The search range: the certified range, down to where k2 stops mattering.

    A sampled scenario's lower end is the deadbeat gain at the fastest rate tried
    (:func:`shiptrack.control.gains.k2_deadbeat`), a continuous one's 1e7 times the
    certified threshold.  The coarse grid is ``opt.grid`` gains evenly spaced in
    ``log10 |k2|``; two uncertified gains above the certified threshold
    (:data:`UNCERTIFIED_FACTORS`) are run for the trade-off only.
    """
    from shiptrack.control.gains import k2_deadbeat

    rates = None
    if s.sampled:
        r0 = s.rate_default
        rates = [r0 / 2, r0, 2 * r0] if opt.rates == 3 else [r0]
        k2_lo = k2_deadbeat(s.scenario.vessel, 1.0 / max(rates))
    else:
        k2_lo = cert_k2 * 1e7
    x_hi = math.log10(abs(cert_k2))
    x_lo = math.log10(abs(k2_lo))
    grid_x = np.linspace(x_hi, x_lo, opt.grid)
    grid_k2 = [-(10.0 ** x) for x in grid_x]
    # Two uncertified gains above the certified threshold, for the trade-off only.
    extra_k2 = [cert_k2 * f for f in UNCERTIFIED_FACTORS]
    return _SearchRange(rates=rates, k2_lo=k2_lo, grid_k2=grid_k2, extra_k2=extra_k2)


def _grid_points(s: _Setup, variants: Mapping[str, dict[str, Any]], search: _SearchRange,
                 opt: DesignOptions, out: str | Path | None) -> dict[tuple, dict]:
    """The coarse grid's costs on the tuning seeds, one point per gain (and rate).

    Run through :func:`shiptrack.sweep.run` into ``out/sweeps/grid-<variant>`` when
    ``out`` is given, else in process.
    """
    grid_rows = {}
    for name, v in variants.items():
        spec = _spec(s, v, search.extra_k2 + search.grid_k2, search.rates, opt.tuning_seeds,
                     TUNING_SEED)
        grid_rows[name] = (_rows_sweep(spec, Path(out) / "sweeps" / f"grid-{name}")
                           if out is not None else _rows_in_process(spec))
    return _costs(s, grid_rows, search.rates is not None)


def _refine(s: _Setup, variants: Mapping[str, dict[str, Any]], points: dict[tuple, dict],
            cert_k2: float, rates: list[float] | None,
            opt: DesignOptions) -> tuple[dict, dict[float, dict], dict | None]:
    """The rate of the cheapest certified grid point, then a bounded refinement of
    ``log10 |k2|`` at that rate between its grid neighbours.

    Returns ``(chosen, evaluated, refine)``: the cheapest of the grid's best point and the
    refinement's evaluations, those evaluations by gain, and the refinement's record
    (None when it did not run).
    """
    from scipy.optimize import minimize_scalar

    best = min((p for p in points.values() if p["k2"] <= cert_k2),
               key=lambda p: p["cost"]["mean"])
    rate = best["rate"]
    at_rate = sorted((p for p in points.values() if p["rate"] == rate and p["k2"] <= cert_k2),
                     key=lambda p: p["k2"], reverse=True)
    i = next(j for j, p in enumerate(at_rate) if p is best)
    lo_x = math.log10(abs(at_rate[max(i - 1, 0)]["k2"]))
    hi_x = math.log10(abs(at_rate[min(i + 1, len(at_rate) - 1)]["k2"]))
    evaluated: dict[float, dict] = {}

    def f(x: float) -> float:
        k2 = -(10.0 ** x)
        if k2 > cert_k2:
            k2 = cert_k2
        if k2 not in evaluated:
            rows = {name: _rows_in_process(_spec(s, v, [k2], [rate] if rates else None,
                                                 opt.tuning_seeds, TUNING_SEED))
                    for name, v in variants.items()}
            evaluated[k2] = next(iter(_costs(s, rows, rates is not None).values()))
        return evaluated[k2]["cost"]["mean"]

    refine = None
    if opt.refine > 0 and hi_x > lo_x:
        res = minimize_scalar(f, bounds=(lo_x, hi_x), method="bounded",
                              options={"xatol": 0.02, "maxiter": opt.refine})
        refine = {"bounds_log10_abs_k2": [lo_x, hi_x], "evaluations": len(evaluated),
                  "x": float(res.x), "message": str(res.message)}
    candidates = [best] + list(evaluated.values())
    chosen = min(candidates, key=lambda p: p["cost"]["mean"])
    return chosen, evaluated, refine


def _held_out(s: _Setup, variants: Mapping[str, dict[str, Any]],
              gains: Mapping[str, tuple[float, float | None]], rates: list[float] | None,
              opt: DesignOptions) -> dict[str, dict]:
    """Each named ``(k2, rate)`` of ``gains`` on the held-out seeds (a repeated gain is
    run once and shared)."""
    held: dict[str, dict] = {}
    done_keys: dict[tuple, str] = {}
    for name, (k2, r) in gains.items():
        key = (k2, r)
        if key in done_keys:
            held[name] = held[done_keys[key]]
            continue
        rows = {vn: _rows_in_process(_spec(s, v, [k2], [r] if rates else None,
                                           opt.held_out_seeds, HELD_OUT_SEED))
                for vn, v in variants.items()}
        held[name] = next(iter(_costs(s, rows, rates is not None).values()))
        done_keys[key] = name
    return held


def _paired(held: Mapping[str, dict],
            gains: Mapping[str, tuple[float, float | None]]) -> dict[str, dict]:
    """The recommended gain's paired differences (same held-out seed) against the paper's
    and the scenario's gain: mean and 95 % interval (:func:`_ci`) of each cost term."""
    paired = {}
    for other in ("paper", "default"):
        a = {p["seed_index"]: p for p in held["recommended"]["per_seed"]}
        b = {p["seed_index"]: p for p in held[other]["per_seed"]}
        both = sorted(set(a) & set(b))
        paired[other] = {
            "k2": gains[other][0], "rate": gains[other][1],
            "same_gain": gains[other] == gains["recommended"],
            **{t: _ci([a[i][t] - b[i][t] for i in both]) for t in ("cost", "E_d", "E_n", "F",
                                                                   "S", "X")}}
    return paired


def _ultimate_bound(s: _Setup, k2: float, cert_k2: float) -> dict[str, Any] | None:
    """The analytic ultimate error bound at ``k2`` under the scenario's constant
    disturbance (:func:`shiptrack.control.gains.ultimate_error_bound`); None for a
    sampled scenario or a disturbance without a magnitude."""
    from shiptrack.control.gains import ultimate_error_bound

    if s.sampled or not hasattr(s.scenario.disturbance, "magnitude"):
        return None
    tau = float(np.linalg.norm(s.scenario.disturbance.magnitude))
    ub = ultimate_error_bound(s.scenario.vessel, k2, cert_k2, tau)
    return {"tau_w_max": tau, "error_bound": ub.error if math.isfinite(ub.error)
            else None, "eps": ub.eps if math.isfinite(ub.eps) else None}


def _pareto(s: _Setup, points: dict[tuple, dict],
            evaluated: dict[float, dict]) -> tuple[list[dict], str, list[int]]:
    """``(all_points, second, front)``: every tuning evaluation (grid, then refinement),
    the second objective (``E_n`` with noise, else ``F``) and the indices of the
    non-dominated points in ``(E_d, second)`` (:func:`pareto_front`)."""
    all_points = list(points.values()) + [p for p in evaluated.values()
                                          if (p["k2"], p["rate"]) not in points]
    second = "E_n" if s.noise else "F"
    coords = [(p["E_d"]["mean"], p[second]["mean"]) for p in all_points]
    return all_points, second, pareto_front(coords)


def _point_summary(p: dict, cert_k2: float) -> dict:
    """One evaluated point as reported: gain, rate, certified or not, and the cost terms."""
    return {"k2": p["k2"], "rate_hz": p["rate"], "certified": p["k2"] <= cert_k2,
            **{t: p[t] for t in ("cost", "E_d", "E_n", "F", "S", "X")}}


def _design_result(s: _Setup, opt: DesignOptions, *, certified: dict, empirical: dict,
                   search: _SearchRange, refine: dict | None, keys: list[str], chosen: dict,
                   gains: Mapping[str, tuple[float, float | None]], held: Mapping[str, dict],
                   paired: dict, ultimate: dict | None,
                   pareto: tuple[list[dict], str, list[int]]) -> dict[str, Any]:
    """The content of ``design.json`` (``wall_s`` left None for the caller to set)."""
    cert_k2 = certified["k2_max"]
    all_points, second, front = pareto

    def summary(p: dict) -> dict:
        return _point_summary(p, cert_k2)

    rec = {"k2": chosen["k2"], "rate_hz": chosen["rate"],
           "at_certified_bound": bool(math.isclose(chosen["k2"], cert_k2, rel_tol=1e-9)),
           "margin_to_certified": chosen["k2"] / certified["k2_max"],
           "margin_to_empirical": chosen["k2"] / empirical["k2_max"],
           "predicted": summary(chosen), "held_out": summary(held["recommended"]),
           "paired_vs": paired, "predicted_ultimate_bound": ultimate}
    return {
        "format": "shiptrack-design/1",
        "scenario": s.source, "overrides": s.overrides,
        "vessel": s.scenario.vessel.name,
        "reference": str((s.scenario.config or {}).get("reference.type", "paper")),
        "loop": "sampled" if s.sampled else "continuous",
        "certified_k2_max": certified["k2_max"], "certified": certified,
        "empirical_k2_max": empirical["k2_max"], "empirical": empirical,
        "recommended_k2": chosen["k2"],
        "recommended_rate_hz": chosen["rate"] if s.sampled else None,
        "recommended": rec,
        "comparison": {name: summary(held[name]) | {"k2": gains[name][0],
                                                      "rate_hz": gains[name][1]}
                       for name in gains},
        "cost": {"weights": dict(WEIGHTS), "error_cap": ERROR_CAP,
                 "bands": {"position_m": s.bands[0], "heading_rad": s.bands[1]},
                 "force_budget": [None if not math.isfinite(b) else b for b in s.budget],
                 "force_budget_source": s.budget_source,
                 "noise_variant": NOISE_ONLY if s.noise else None,
                 "t_final_s": s.t_final, "transient_s": float(s.scenario.report.transient)},
        "search": {"k2_range": [certified["k2_max"], search.k2_lo],
                   "k2_low_source": ("gains.k2_deadbeat at the fastest rate" if s.sampled
                                     else "1e7 x the certified threshold"),
                   "grid_k2": search.grid_k2, "uncertified_k2": search.extra_k2,
                   "rates_hz": search.rates, "refinement": refine},
        "seeds": {"keys": keys, "tuning_batch_seed": TUNING_SEED,
                  "held_out_batch_seed": HELD_OUT_SEED, "tuning": opt.tuning_seeds,
                  "held_out": opt.held_out_seeds, "disjoint": True},
        "evaluations": [summary(p) for p in all_points],
        "pareto": {"x": "E_d", "y": second, "front": [summary(all_points[i]) for i in front]},
        "wall_s": None,
    }


def seed_sets(s: _Setup, variants: Mapping[str, dict[str, Any]], tuning: int,
              held_out: int) -> tuple[list[str], dict, dict]:
    """The seed keys of every variant and the tuning and held-out tables, checked disjoint.

    Both come from :func:`shiptrack.seeds.derive_key_seeds`, with the batch seeds
    :data:`TUNING_SEED` and :data:`HELD_OUT_SEED` (as the sweep's own expansion
    derives them); shared with :mod:`shiptrack.studies.tune`.
    """
    from shiptrack.seeds import derive_key_seeds

    keys = sorted({k for v in variants for k in _seed_keys(s, variants[v])})
    tune_tab = derive_key_seeds(TUNING_SEED, tuning, keys)
    held_tab = derive_key_seeds(HELD_OUT_SEED, held_out, keys)
    for k in keys:
        if set(tune_tab[k].tolist()) & set(held_tab[k].tolist()):
            raise RuntimeError(f"tuning and held-out seeds of {k} overlap")
    return keys, tune_tab, held_tab


def _seed_keys(s: _Setup, variant: dict[str, Any]) -> list[str]:
    from shiptrack.io.scenario import load_scenario
    from shiptrack.sim.compiled.batch import seed_keys

    sc = load_scenario(s.source, {**s.overrides, **variant})
    return [k for k in seed_keys(sc) if k not in s.overrides]


# --------------------------------------------------------------------------- the report


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _fmt(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.4g}"


def _iv(d: dict) -> str:
    return f"{_fmt(d['mean'])} [{_fmt(d['lo'])}, {_fmt(d['hi'])}]"


def _coverage(d: dict[str, Any]) -> str:
    """What "certified" means in this report: the certificate covers the nominal continuous
    loop only; a sampled loop's gain is tuned and measured."""
    if d["loop"] == "sampled":
        return ("The certificate covers the nominal continuous loop only (law 16 on the exact "
                "model, no sampling, thruster limits or sensor noise).  For this sampled loop "
                "certified_k2_max bounds the search; the recommended gain is tuned, and its "
                "performance below is measured on seeds, not certified.")
    return ("The certificate covers this continuous loop's nominal dynamics (law 16 on the "
            "exact model): sym Q < 0 for every k2 <= certified_k2_max (eq 14).  The "
            "disturbance enters through the predicted ultimate bound; the performance below "
            "is measured on seeds.")


def markdown(d: dict[str, Any]) -> str:
    """``design.md`` from the content of ``design.json``."""
    rec = d["recommended"]
    rate = (f", controller rate {_fmt(d['recommended_rate_hz'])} Hz" if d["loop"] == "sampled"
            else "")
    lines = [f"# Design of k2: {d['scenario']}", "",
             f"Vessel {d['vessel']}, {d['reference']} reference, {d['loop']} loop"
             + (f", overrides {d['overrides']}" if d["overrides"] else "") + ".", "",
             "## Thresholds and the recommendation", "",
             "| | k2 | margin | source |", "|---|---|---|---|",
             f"| certified_k2_max | {_fmt(d['certified_k2_max'])} | "
             f"{_fmt(d['certified']['margin'])} (proven) | {d['certified']['method']} |",
             f"| empirical_k2_max | {_fmt(d['empirical_k2_max'])} | "
             f"{_fmt(d['empirical']['margin'])} (fails at {_fmt(d['empirical']['failed_at'])}) "
             f"| {d['empirical']['source']} |",
             f"| recommended_k2 | {_fmt(d['recommended_k2'])}{rate} | "
             f"{_fmt(rec['margin_to_certified'])} x certified, "
             f"{_fmt(rec['margin_to_empirical'])} x empirical | minimum of the cost below |",
             "", f"Closed forms: block {_fmt(d['certified']['block'])}, generic "
             f"{_fmt(d['certified']['generic'])}.", "", _coverage(d), "",
             "## The cost", "",
             "Per seed, `J = E_d + E_n + F + S + 10 X` (weights "
             f"{d['cost']['weights']}): `E_d` the RMS error after "
             f"{_fmt(d['cost']['transient_s'])} s under the scenario as given, in settling "
             f"bands ({_fmt(d['cost']['bands']['position_m'])} m, "
             f"{_fmt(d['cost']['bands']['heading_rad'])} rad); `E_n` the same with the "
             "environment off and the sensors kept"
             + ("" if d["cost"]["noise_variant"] else " (not used: no noisy sensor)")
             + "; `F` the share of time at the thruster limits plus the peak force over "
             f"the budget ({d['cost']['force_budget_source']}); `S` the filter's share of "
             "time at its singularity; `X` the share of runs not ok.  See docs/design.md.",
             "", "## Performance (mean [95 % interval] over seeds)", "",
             "| gain | k2 | rate (Hz) | set | cost | E_d | E_n | F | S |",
             "|---|---|---|---|---|---|---|---|---|",
             f"| recommended | {_fmt(rec['k2'])} | {_fmt(rec['rate_hz'])} | tuning (predicted) | "
             + " | ".join(_iv(rec["predicted"][t]) for t in ("cost", "E_d", "E_n", "F", "S"))
             + " |"]
    for name, c in d["comparison"].items():
        lines.append(f"| {name} | {_fmt(c['k2'])} | {_fmt(c['rate_hz'])} | held-out | "
                     + " | ".join(_iv(c[t]) for t in ("cost", "E_d", "E_n", "F", "S")) + " |")
    lines += ["", f"Paired differences on the {d['seeds']['held_out']} held-out seeds "
              "(recommended minus the other; negative: the recommendation is better):", "",
              "| against | k2 | cost | E_d | E_n | verdict |", "|---|---|---|---|---|---|"]
    for other, p in rec["paired_vs"].items():
        c = p["cost"]
        if p["same_gain"]:
            verdict = "same gain"
        elif c["hi"] is not None and c["hi"] < 0:
            verdict = "recommended better"
        elif c["lo"] is not None and c["lo"] > 0:
            verdict = "recommended worse"
        else:
            verdict = "no clear difference"
        lines.append(f"| {other} | {_fmt(p['k2'])} | {_iv(c)} | {_iv(p['E_d'])} | "
                     f"{_iv(p['E_n'])} | {verdict} |")
    ub = rec.get("predicted_ultimate_bound")
    if ub is not None:
        lines += ["", "Predicted ultimate bound at the recommendation (gains.ultimate_error_"
                  f"bound, ||tau_w|| <= {_fmt(ub['tau_w_max'])}): "
                  + (f"{_fmt(ub['error_bound'])} m" if ub["error_bound"] is not None
                     else "none certified (no eps works at this gain and disturbance)") + "."]
    lines += ["", f"## Trade-off: {d['pareto']['x']} against {d['pareto']['y']}", "",
              "Non-dominated gains of the tuning evaluations:", "",
              "| k2 | rate (Hz) | E_d | " + d["pareto"]["y"] + " | cost |", "|---|---|---|---|---|"]
    for p in d["pareto"]["front"]:
        lines.append(f"| {_fmt(p['k2'])} | {_fmt(p['rate_hz'])} | {_fmt(p['E_d']['mean'])} | "
                     f"{_fmt(p[d['pareto']['y']]['mean'])} | {_fmt(p['cost']['mean'])} |")
    lines += ["", "Figures: design-cost.png (bounds, thresholds and the cost over k2), "
              "design-tradeoff.png (the Pareto front), design-heldout.png (the three gains "
              "on held-out seeds).", "",
              f"Tuning seeds: batch seed {d['seeds']['tuning_batch_seed']} "
              f"({d['seeds']['tuning']} per gain); held-out: batch seed "
              f"{d['seeds']['held_out_batch_seed']} ({d['seeds']['held_out']}), disjoint.  "
              f"Wall time {_fmt(d['wall_s'])} s.", ""]
    return "\n".join(lines)


def _figures(d: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shiptrack.atomic import atomic_write

    written = []

    def save(fig, name):
        path = out / name
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
        plt.close(fig)
        written.append(path)

    ev = d["evaluations"]
    fig, ax = plt.subplots(figsize=(8, 4.8))
    rates = sorted({e["rate_hz"] for e in ev}, key=lambda r: -1 if r is None else r)
    for r in rates:
        pts = sorted((e for e in ev if e["rate_hz"] == r), key=lambda e: -e["k2"])
        x = [abs(e["k2"]) for e in pts]
        ax.plot(x, [e["cost"]["mean"] for e in pts], "o-",
                label="cost" + (f", {r:g} Hz" if r is not None else ""))
        ax.fill_between(x, [e["cost"]["lo"] if e["cost"]["lo"] is not None else np.nan
                            for e in pts],
                        [e["cost"]["hi"] if e["cost"]["hi"] is not None else np.nan
                         for e in pts], alpha=0.15)
    marks = [("generic", d["certified"]["generic"], "0.6", ":"),
             ("block", d["certified"]["block"], "0.4", ":"),
             ("certified", d["certified_k2_max"], "g", "--"),
             ("empirical", d["empirical_k2_max"], "orange", "--"),
             ("recommended", d["recommended_k2"], "r", "-")]
    for label, k, color, ls in marks:
        if k is not None and k < 0:
            ax.axvline(abs(k), color=color, ls=ls, label=f"{label} k2 = {k:.4g}")
    ax.axvspan(abs(d["certified_k2_max"]), ax.get_xlim()[1], color="g", alpha=0.05)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("|k2| (k2 < 0; shaded: certified range of the nominal continuous loop)")
    ax.set_ylabel("cost J (dimensionless, mean over tuning seeds)")
    ax.set_title(f"design of k2: {d['scenario']}")
    ax.legend(fontsize=7)
    save(fig, "design-cost.png")

    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    xs = [e["E_d"]["mean"] for e in ev]
    y = d["pareto"]["y"]
    ys = [e[y]["mean"] for e in ev]
    sc = ax.scatter(xs, ys, c=[math.log10(abs(e["k2"])) for e in ev], cmap="viridis", s=20)
    fig.colorbar(sc, ax=ax, label="log10 |k2|")
    front = d["pareto"]["front"]
    ax.plot([p["E_d"]["mean"] for p in front], [p[y]["mean"] for p in front], "k-",
            lw=1, label="Pareto front")
    rec = d["recommended"]["predicted"]
    ax.plot(rec["E_d"]["mean"], rec[y]["mean"], "r*", ms=14, label="recommended")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("E_d: disturbance-rejection RMS error (settling bands)")
    ax.set_ylabel("E_n: noise-only RMS error (settling bands)" if y == "E_n"
                  else "F: force against the budget (dimensionless)")
    ax.set_title("trade-off over the tuning evaluations")
    ax.legend(fontsize=8)
    save(fig, "design-tradeoff.png")

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    names = list(d["comparison"])
    vals = [d["comparison"][n]["cost"] for n in names]
    mean = [v["mean"] for v in vals]
    err = [[v["mean"] - (v["lo"] if v["lo"] is not None else v["mean"]) for v in vals],
           [(v["hi"] if v["hi"] is not None else v["mean"]) - v["mean"] for v in vals]]
    ax.bar(range(len(names)), mean, yerr=err, capsize=6,
           color=["tab:red", "tab:blue", "tab:gray"][:len(names)])
    ax.set_xticks(range(len(names)),
                  [f"{n}\nk2 = {d['comparison'][n]['k2']:.3g}" for n in names])
    ax.set_ylabel("cost J on held-out seeds (mean, 95 % interval)")
    ax.set_yscale("log")
    ax.set_title("recommended, paper and default gains, held-out seeds")
    save(fig, "design-heldout.png")
    return written


def write_report(d: dict[str, Any], out: str | Path, *, figures: bool = True) -> list[Path]:
    """Write ``design.json``, ``design.md`` and the figures into ``out`` (atomically)."""
    from shiptrack.atomic import atomic_write

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    safe = _json_safe(d)
    written = []
    text = json.dumps(safe, indent=1) + "\n"
    atomic_write(out / "design.json", lambda tmp: tmp.write_text(text))
    written.append(out / "design.json")
    md = markdown(safe)
    atomic_write(out / "design.md", lambda tmp: tmp.write_text(md))
    written.append(out / "design.md")
    if figures:
        written += _figures(safe, out)
    return written


def _prepare_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / "design.json").exists():
        raise ScenarioError("--out", f"{out} is not empty and holds no design.json; choose "
                            "another --out")


def main_design(args: Any) -> int:
    """``shiptrack design``: run :func:`design` and write the report (exit 0)."""
    import logging

    from shiptrack.io.scenario import parse_override
    from shiptrack.progress import bar

    log = logging.getLogger("shiptrack.cli")
    overrides = dict(parse_override(o) for o in args.overrides)
    opt = DesignOptions(tuning_seeds=args.seeds, held_out_seeds=args.held_out, grid=args.grid,
                        rates=args.rates)
    opt.check()
    out = Path(args.out)
    _prepare_out(out)
    with bar(f"designing k2 for {args.scenario}", 7, unit="stages") as hook:
        d = design(args.scenario, overrides, out, opt, progress=hook)
    files = write_report(d, out, figures=not args.no_figures)
    rate = (f" at {d['recommended_rate_hz']:g} Hz" if d["recommended_rate_hz"] is not None
            else "")
    log.info(f"{args.scenario}: certified k2 <= {d['certified_k2_max']:.4g}, empirical "
             f"k2 <= {d['empirical_k2_max']:.4g}, recommended k2 = {d['recommended_k2']:.4g}"
             f"{rate} (held-out cost {d['recommended']['held_out']['cost']['mean']:.4g})")
    log.info(f"wrote {', '.join(p.name for p in files)} into {out}/ in {d['wall_s']:.1f} s")
    return 0
