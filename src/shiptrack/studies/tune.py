"""``shiptrack tune``: one tuning procedure for every controller (issue 18, item 1).

A controller name of ``shiptrack controllers`` (:data:`shiptrack.studies.compare.CONTROLLERS`)
is tuned on a scenario by the stated cost of ``shiptrack design``
(:func:`shiptrack.studies.design.run_cost`: RMS error in settling bands under the
scenario as given, the same in the noise-only variant, force against the budget,
the filter's singular share, failures), on seeded tuning runs, under the
scenario's own thrusters (saturation, rate limit, lag) and controller rate, and
judged on held-out seeds against the bandwidth rule (``controller.tuning =
"bandwidth"``, :mod:`shiptrack.control.tuning`) by paired intervals.

The free parameters (:func:`free_parameters`; ``docs/tuning.md``):

* the atan law (``atan-output``, ``atan-tuned``): ``k2`` (and optionally the rate) by
  :func:`shiptrack.studies.design.design` itself, at the scenario's rate;
* PD, PID, backstepping: the bandwidth per axis ``controller.bandwidth[i]``
  (log-spaced, :data:`BANDWIDTH_BOUNDS`) and the damping ``controller.damping``
  (:data:`DAMPING_BOUNDS`);
* an observer: its bandwidth, as one factor on the rule's per-axis value
  (:data:`OBSERVER_FACTOR_BOUNDS`; the EKF's process noise follows it);
* NMPC: its error weight, as one factor on ``nmpc.error_scale``
  (:data:`NMPC_FACTOR_BOUNDS`), a reduced form: the readable loop only;
* LOS path following (``controller.type = "los"``): the lookahead distance
  ``guidance.lookahead`` (:data:`LOOKAHEAD_LENGTHS` ship lengths), the law's adaptation
  gain (ALOS ``guidance.gamma``, :data:`GAMMA_BOUNDS`; ILOS ``guidance.kappa``,
  :data:`KAPPA_BOUNDS`; plain LOS has none) and the heading autopilot's
  ``guidance.heading_bandwidth`` (:data:`HEADING_BANDWIDTH_BOUNDS`), from the scenario's
  own values; its error term is the cross-track RMS (:func:`path_cost`).

The search: the rule's point; a coarse grid (one common factor on the rule's
bandwidth, :data:`GRID_FACTORS`, times :data:`OBSERVER_GRID` for an observer) run by
:func:`shiptrack.sweep.run` into ``DIR/sweeps/`` (in process without ``DIR``);
``samples`` scrambled Sobol points of the box around the rule (:func:`_samples`,
seeded, so a rerun gives the same points); then a bounded refinement, one coordinate at a time
(:func:`scipy.optimize.minimize_scalar`, ``method="bounded"``) around the best
point; the minimum of the mean tuning cost over every evaluation is the tuned
point.  The tuned and the rule's gains then run on the held-out seeds
(:func:`shiptrack.studies.design.seed_sets`, disjoint from the tuning seeds).

Force budget.  ``actuators.limit`` where finite (the sampled loop); in the
continuous loop (no thrusters) the whole-run peak force per axis of
``atan-output`` on the scenario as given (its own ``k2``), so that a baseline is
tuned under the force the paper's law spends.  There the budget is a constraint, not
only a cost term: a point whose whole-run peak force exceeds it on any axis in any
tuning run (by more than :data:`BUDGET_TOLERANCE`) is infeasible, ranked after every
feasible point by its excess (:func:`objective`), and never chosen while a feasible point
exists.  In the sampled loop the thrusters' saturation holds the applied force to
``actuators.limit`` by construction, and the budget stays a cost term (the time at the
limits).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.io.schema import ScenarioError, show
from shiptrack.studies import design as _d

__all__ = ["TuneOptions", "Param", "free_parameters", "tune", "write_report", "markdown",
           "stored_entry", "tune_for_compare", "main_tune", "BANDWIDTH_BOUNDS", "DAMPING_BOUNDS",
           "OBSERVER_FACTOR_BOUNDS", "NMPC_FACTOR_BOUNDS", "GRID_FACTORS", "OBSERVER_GRID",
           "FORMAT", "TERMS", "BUDGET_TOLERANCE", "INFEASIBLE", "objective", "over_budget",
           "stored_markdown", "write_stored_markdown", "STORED_SCENARIOS",
           "LOOKAHEAD_LENGTHS", "GAMMA_BOUNDS", "KAPPA_BOUNDS", "HEADING_BANDWIDTH_BOUNDS",
           "path_cost"]

FORMAT = "shiptrack-tune/1"
#: Bounds of a per-axis bandwidth, rad/s (log-spaced search).
BANDWIDTH_BOUNDS = (0.01, 10.0)
#: Bounds of ``controller.damping`` (inside the schema's 0.3-1.2 and backstepping's
#: 0.25 < zeta < 1.25).
DAMPING_BOUNDS = (0.5, 1.2)
#: Bounds of the factor on the rule's observer bandwidth.
OBSERVER_FACTOR_BOUNDS = (0.05, 20.0)
#: Bounds of the factor on the NMPC's ``nmpc.error_scale``.
NMPC_FACTOR_BOUNDS = (0.1, 10.0)
#: Bounds of the LOS lookahead distance ``guidance.lookahead``, in ship lengths (the
#: vessel's ``[dimensions]`` length): Fossen (2021, Sec. 12.4.2) gives 1.5 to 2.5 ship
#: lengths as the usual choice; a longer one (MSS's Otter ALOS example of Fossen 2023, at
#: 5 lengths) trades convergence for a quieter heading and rounder corners, so the search
#: runs to 10 (docs/tuning.md).
LOOKAHEAD_LENGTHS = (1.5, 10.0)
#: Bounds of the ALOS gain ``guidance.gamma``, 1/(m s) (log-spaced).  Linearised on a leg,
#: ``y_e' = -U (y_e / Delta + beta_hat - beta)``, ``beta_hat' = gamma y_e`` has natural
#: frequency ``sqrt(gamma U)`` and damping ``sqrt(U / gamma) / (2 Delta)`` (Fossen 2023):
#: at 2 m/s, 0.014 to 0.32 rad/s.
GAMMA_BOUNDS = (1e-4, 5e-2)
#: Bounds of the ILOS gain ``guidance.kappa`` (log-spaced).  Linearised, ``y_e' = -U (y_e +
#: kappa y_int) / Delta``, ``y_int' = y_e / Delta`` has damping ``sqrt(U / kappa) / 2``
#: (Fossen 2021, Sec. 12.4.3): 0.35 to 7 at 2 m/s.
KAPPA_BOUNDS = (0.01, 4.0)
#: Bounds of the heading autopilot's ``guidance.heading_bandwidth``, rad/s (log-spaced):
#: below 0.5 the Otter's Munk moment swamps the autopilot (docs/missions.md: 0.3 lost the
#: leg); at most 5, so that ``omega h <= 0.5`` at the usual 10 Hz.
HEADING_BANDWIDTH_BOUNDS = (0.5, 5.0)
#: Span of the coarse grid's common factor on the rule's bandwidth (log-spaced, ``grid``
#: values).
GRID_FACTORS = (0.25, 8.0)
#: Factors on the rule's observer bandwidth of the coarse grid.
OBSERVER_GRID = (0.25, 1.0, 4.0)
#: Relative excess of a whole-run peak force over the continuous loop's budget that still
#: counts as inside it (round-off of the budget's own run).
BUDGET_TOLERANCE = 1e-6
#: Added to the cost of a point outside the budget, so that every feasible point ranks first
#: (the cost of a feasible point is at most a few hundred: ``ERROR_CAP`` and the weights).
INFEASIBLE = 1e4
#: The cost terms of :func:`shiptrack.studies.design.run_cost`.
TERMS = ("cost", "E_d", "E_n", "F", "S", "X")
_METRICS = ["rms_e", "peak_tau", "time_saturated", "rms_tau_late"]
_RMS = ("rms_e_x_m", "rms_e_y_m", "rms_e_psi_rad")


@dataclass(frozen=True)
class TuneOptions:
    """Sizes of a tuning.

    Attributes
    ----------
    tuning_seeds, held_out_seeds : int
        Seeds per evaluated point in the tuning and the held-out set (a scenario
        without randomness runs once either way).
    grid : int
        Values of the coarse grid's common bandwidth factor.
    refine : int
        Largest number of cost evaluations per coordinate of the refinement
        (0: the grid only).
    t_final : float or None
        A shorter horizon for the tuning runs (s; NMPC); the held-out runs use the
        scenario's.
    samples : int
        Scrambled Sobol points (:func:`_samples`) after the grid (0: none), so that
        a point whose axes differ in ratio from the rule's can win (the grid moves
        every axis by one factor).
    passes : int
        Sweeps of the coordinate refinement over every parameter (it stops early when
        a sweep improves nothing); more than one lets coupled axes move in turn.
    """

    tuning_seeds: int = 4
    held_out_seeds: int = 8
    grid: int = 6
    refine: int = 4
    t_final: float | None = None
    passes: int = 1
    samples: int = 16

    def check(self) -> None:
        """Raise :class:`ScenarioError` naming the option that is out of range."""
        _d.check_counts(self, (("tuning_seeds", "--seeds", 1), ("held_out_seeds", "--held-out", 1),
                               ("grid", "--grid", 2), ("refine", "--refine", 0),
                               ("passes", "--passes", 1), ("samples", "--samples", 0)))
        if self.t_final is not None and not (isinstance(self.t_final, (int, float))
                                             and math.isfinite(self.t_final)
                                             and self.t_final > 0):
            raise ScenarioError("--t-final", f"must be a number of seconds > 0, got "
                                f"{show(self.t_final)}")


@dataclass(frozen=True)
class Param:
    """One free parameter: a scenario key, or one axis of it, or a factor on a vector.

    ``axis`` is the index into a 3-vector key (None: the whole key); ``base``, where
    given, makes the parameter a factor on that vector.  ``log``: searched in
    ``log10``.
    """

    key: str
    axis: int | None
    low: float
    high: float
    log: bool
    base: tuple[float, float, float] | None = None

    @property
    def name(self) -> str:
        """``key[axis]``, ``key (factor)`` or ``key``."""
        if self.axis is not None:
            return f"{self.key}[{self.axis}]"
        return f"{self.key} (factor)" if self.base is not None else self.key

    def to_x(self, v: float) -> float:
        return math.log10(v) if self.log else v

    def of_x(self, x: float) -> float:
        v = 10.0 ** x if self.log else x
        return float(min(max(v, self.low), self.high))


def free_parameters(cfg: Mapping[str, Any]) -> list[Param]:
    """The free parameters of the law and observer of a scenario loaded at the rule.

    ``cfg`` is the scenario's config with ``controller.tuning = "bandwidth"`` (it
    records the rule's ``controller.bandwidth`` and ``observer.bandwidth``).
    """
    kind, obs = cfg["controller.type"], cfg["observer.type"]
    if kind == "los":
        out = _los_parameters(cfg)
        if obs != "none":
            out.append(Param("observer.bandwidth", None, *OBSERVER_FACTOR_BOUNDS, True,
                             tuple(float(x) for x in cfg["observer.bandwidth"])))
        return out
    if kind == "atan":
        return [Param("controller.k2", None, -math.inf, 0.0, False)]
    if kind == "nmpc":
        out = [Param("nmpc.error_scale", None, *NMPC_FACTOR_BOUNDS, True,
                     tuple(float(x) for x in np.broadcast_to(cfg["nmpc.error_scale"], 3)))]
    else:
        out = [Param("controller.bandwidth", i, *BANDWIDTH_BOUNDS, True) for i in range(3)]
        out.append(Param("controller.damping", None, *DAMPING_BOUNDS, False))
    if obs != "none":
        out.append(Param("observer.bandwidth", None, *OBSERVER_FACTOR_BOUNDS, True,
                         tuple(float(x) for x in cfg["observer.bandwidth"])))
    return out


def _hull_length(cfg: Mapping[str, Any]) -> float:
    """The vessel's ``[dimensions]`` length, m; :class:`ScenarioError` naming
    ``guidance.lookahead`` when the vessel has none."""
    from shiptrack.world import vessel_library

    file, preset = cfg.get("vessel.file") or "", cfg.get("vessel.preset") or ""
    try:
        record = (vessel_library.load_file(file) if file
                  else vessel_library.load(str(preset)) if preset else None)
    except (KeyError, ValueError, OSError):
        record = None
    hull = getattr(record, "hull", None)
    length = float(getattr(hull, "length", math.nan)) if hull is not None else math.nan
    if not (math.isfinite(length) and length > 0):
        raise ScenarioError("guidance.lookahead", "tuning LOS needs the vessel's length (its "
                            "bounds are 1.5 to 10 ship lengths) and the vessel has no "
                            "[dimensions] length; use a library vessel with one")
    return length


def _los_parameters(cfg: Mapping[str, Any]) -> list[Param]:
    """LOS's free parameters: lookahead, the law's adaptation gain, heading bandwidth."""
    law = cfg.get("guidance.law")
    gain = {"alos": [Param("guidance.gamma", None, *GAMMA_BOUNDS, True)],
            "ilos": [Param("guidance.kappa", None, *KAPPA_BOUNDS, True)], "los": []}
    if law not in gain:
        raise ScenarioError("guidance.law", f"tune knows no search space for LOS law "
                            f"{show(law)}; valid: \"los\", \"ilos\", \"alos\"")
    length = _hull_length(cfg)
    out = [Param("guidance.lookahead", None, LOOKAHEAD_LENGTHS[0] * length,
                 LOOKAHEAD_LENGTHS[1] * length, True), *gain[law]]
    out.append(Param("guidance.heading_bandwidth", None, *HEADING_BANDWIDTH_BOUNDS, True))
    return out


def path_cost(row: Mapping[str, Any], *, bands: tuple[float, float], t_final: float,
              budget: Any) -> dict[str, float]:
    """The cost of one seed of a path follower (``controller.type = "los"``).

    As :func:`shiptrack.studies.design.run_cost` with the pose error replaced by the
    cross-track error (LOS has no time reference, so ``e_x`` measures the schedule, not
    the path): ``E_d = min(cross_track_rms / report.settle_position, ERROR_CAP)``
    (``ERROR_CAP`` for a run that did not end ``ok``), ``E_n = 0`` (no noise-only
    variant), ``F``, ``S`` and ``X`` as design's, with design's weights.
    """
    if row.get("status") != "ok":
        e = _d.ERROR_CAP
    else:
        ct = _d._num(row, "cross_track_rms_m") / bands[0]
        e = min(ct, _d.ERROR_CAP) if math.isfinite(ct) else _d.ERROR_CAP
    f = _d._force_term(row, t_final, budget)
    s = _d._singular_term(row, t_final)
    x = float(row.get("status") != "ok")
    w = _d.WEIGHTS
    cost = w["disturbance"] * e + w["force"] * f + w["singular"] * s + w["failure"] * x
    return {"cost": cost, "E_d": e, "E_n": 0.0, "F": f, "S": s, "X": x}


# --------------------------------------------------------------------------- points


def _value(p: Param, point: Mapping[str, Any]) -> float:
    """The parameter's value in ``point`` (a factor: relative to ``base``)."""
    v = point[p.key]
    if p.axis is not None:
        return float(v[p.axis])
    if p.base is not None:
        return float(np.asarray(v, float)[0] / p.base[0])
    return float(v)


def _with(p: Param, point: Mapping[str, Any], value: float) -> dict[str, Any]:
    out = dict(point)
    value = float(min(max(value, p.low), p.high))
    if p.axis is not None:
        vec = [float(x) for x in out[p.key]]
        vec[p.axis] = value
        out[p.key] = vec
    elif p.base is not None:
        out[p.key] = [value * b for b in p.base]
    else:
        out[p.key] = value
    return out


def _key(point: Mapping[str, Any]) -> str:
    def r(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            return [r(x) for x in v]
        return float(f"{float(v):.10g}")
    return json.dumps({k: r(v) for k, v in sorted(point.items())})


def _rounded(point: Mapping[str, Any]) -> dict[str, Any]:
    return json.loads(_key(point))


@dataclass
class _Ctx:
    s: Any                      # design._Setup of the controller's scenario (cost inputs)
    fixed: dict[str, Any]       # the user's --set and the controller's overrides
    variants: dict[str, dict]
    n_tune: int
    n_held: int
    deterministic: bool
    evaluated: dict[str, dict]
    constrained: bool = False   # the peak-force budget is a constraint (continuous loop)
    path: bool = False          # a path follower (LOS): path_cost, the cross-track error


def over_budget(rows: list[Mapping[str, Any]], budget: Any) -> float:
    """The largest relative excess of a whole-run peak force over ``budget`` (0: inside).

    Over every row (seed) and axis: ``max(0, peak_tau / budget - 1)``; a run that did not
    end ``ok`` or has no finite peak counts as ``inf`` (its force is unknown).
    """
    worst = 0.0
    for r in rows:
        if r.get("status") != "ok":
            return math.inf
        for c, b in zip(("peak_tau_u_N", "peak_tau_v_N", "peak_tau_r_N_m"), budget,
                        strict=True):
            if not (math.isfinite(b) and b > 0):
                continue
            peak = _d._num(r, c)
            if not math.isfinite(peak):
                return math.inf
            worst = max(worst, peak / b - 1.0)
    return worst


def objective(p: Mapping[str, Any]) -> float:
    """What the search minimises: the mean tuning cost inside the budget, else
    :data:`INFEASIBLE` plus the excess (capped), so every feasible point ranks first."""
    excess = float(p.get("over_budget", 0.0))
    if excess <= BUDGET_TOLERANCE:
        return float(p["cost"]["mean"])
    return INFEASIBLE + min(excess, INFEASIBLE) + float(p["cost"]["mean"])


def _summarise(ctx: _Ctx, point: dict[str, Any], by_variant: dict[str, list[dict]]) -> dict:
    """Per-seed costs (design.run_cost) and summaries of one point's rows."""
    rows = {v: {int(r["seed_index"]): r for r in rs} for v, rs in by_variant.items()}
    per = []
    for i in sorted(rows["disturbed"]):
        d = rows["disturbed"][i]
        n = rows["noise"][i] if "noise" in rows else None
        if ctx.path:
            c = path_cost(d, bands=ctx.s.bands, t_final=ctx.s.t_final, budget=ctx.s.budget)
        else:
            c = _d.run_cost(d, n, bands=ctx.s.bands, t_final=ctx.s.t_final,
                            budget=ctx.s.budget)
        c.update({m: _d._num(d, m) for m in _RMS})
        c["error_m"] = (_d._num(d, "cross_track_rms_m") if ctx.path else
                        math.hypot(_d._num(d, "rms_e_x_m"), _d._num(d, "rms_e_y_m")))
        c["force_N"] = math.hypot(_d._num(d, "rms_tau_late_u_N"), _d._num(d, "rms_tau_late_v_N"))
        c["ok"] = d.get("status") == "ok"
        c["seed_index"] = i
        per.append(c)
    out = {"gains": _rounded(point), "per_seed": per,
           "over_budget": over_budget([rows["disturbed"][i] for i in sorted(rows["disturbed"])],
                                      ctx.s.budget) if ctx.constrained else 0.0}
    for t in TERMS:
        out[t] = _d._ci([p[t] for p in per])
    for m in (*_RMS, "error_m", "force_N"):
        vals = [p[m] for p in per if p["ok"] and math.isfinite(p[m])]
        out[m] = _d._ci(vals)
    return out


def _spec(ctx: _Ctx, variant: dict, point: dict | None, grid: dict | None, seed: int,
          seeds: int) -> dict[str, Any]:
    fixed = {**ctx.fixed, **variant, **(point or {})}
    spec = {"base": _d._base_for_spec(ctx.s.source), "seeds": int(seeds), "seed": int(seed),
            "metrics": list(_METRICS) + (["cross_track"] if ctx.path else []),
            "set": {k: v for k, v in fixed.items() if k not in (grid or {})}}
    if grid:
        spec["grid"] = grid
    return spec


def _evaluate(ctx: _Ctx, point: dict[str, Any], *, held_out: bool = False) -> dict:
    """The cost of one point on the tuning (or held-out) seeds, run in process."""
    k = _key(point) + ("#held" if held_out else "")
    if k in ctx.evaluated:
        return ctx.evaluated[k]
    seed, n = ((_d.HELD_OUT_SEED, ctx.n_held) if held_out else (_d.TUNING_SEED, ctx.n_tune))
    try:
        rows = {name: _d._rows_in_process(_spec(ctx, v, point, None, seed, n))
                for name, v in ctx.variants.items()}
    except ScenarioError as exc:  # gains the law or observer refuses (e.g. passivity)
        rows = {name: [{"status": "refused", "seed_index": i} for i in range(n)]
                for name in ctx.variants}
        ctx.evaluated[k] = {**_summarise(ctx, point, rows), "refused": str(exc)[:300]}
        return ctx.evaluated[k]
    ctx.evaluated[k] = _summarise(ctx, point, rows)
    return ctx.evaluated[k]


def _grid(ctx: _Ctx, params: list[Param], rule: dict[str, Any], n: int,
          out: Path | None) -> list[dict]:
    """The coarse grid: a common factor on the rule's bandwidth (x the observer's factors)."""
    main = params[0]
    factors = np.geomspace(*GRID_FACTORS, n)
    if main.key == "controller.bandwidth":
        base = np.asarray(rule["controller.bandwidth"], float)
        values = [[float(np.clip(f * b, *BANDWIDTH_BOUNDS)) for b in base] for f in factors]
    elif main.key == "guidance.lookahead":  # los: log-spaced over its bounds
        values = [float(x) for x in np.geomspace(main.low, main.high, n)]
    else:  # nmpc: factors on its error weight, inside its bounds
        values = [[f * b for b in main.base]
                  for f in np.geomspace(NMPC_FACTOR_BOUNDS[0] * 2, NMPC_FACTOR_BOUNDS[1] / 2, n)]
    grid: dict[str, list] = {main.key: values}
    obs = next((p for p in params if p.key == "observer.bandwidth"), None)
    if obs is not None:
        grid["observer.bandwidth"] = [[f * b for b in obs.base] for f in OBSERVER_GRID]
    for key in list(grid):  # the values the law or observer accepts (at the rule elsewhere)
        ok = [v for v in grid[key] if _accepted(ctx, {**rule, key: v})]
        if not ok:
            raise ScenarioError(key, "no value of the coarse grid is accepted by the law "
                                "or observer; " + ", ".join(map(show, grid[key])))
        grid[key] = ok
    points = []
    rows: dict[str, list[dict]] = {}
    try:
        for name, v in ctx.variants.items():
            spec = _spec(ctx, v, {k: x for k, x in rule.items() if k not in grid}, grid,
                         _d.TUNING_SEED, ctx.n_tune)
            rows[name] = (_d._rows_sweep(spec, out / "sweeps" / f"grid-{name}")
                          if out is not None else _d._rows_in_process(spec))
    except ScenarioError:  # a combination refused: the grid point by point
        from itertools import product

        combos = [dict(zip(grid, c, strict=True)) for c in product(*grid.values())]
        return [_evaluate(ctx, {**rule, **c}) for c in combos]
    by: dict[str, dict[str, list]] = {}
    pts: dict[str, dict] = {}
    for name, rs in rows.items():
        for r in rs:
            over = json.loads(r["overrides"]) if "overrides" in r else r
            pt = {**rule, **{k: over[k] for k in grid}}
            k = _key(pt)
            pts[k] = pt
            by.setdefault(k, {}).setdefault(name, []).append(r)
    for k, pt in pts.items():
        if k not in ctx.evaluated:
            ctx.evaluated[k] = _summarise(ctx, pt, by[k])
        points.append(ctx.evaluated[k])
    return points


def _samples(ctx: _Ctx, params: list[Param], rule: dict[str, Any], n: int) -> list[dict]:
    """``n`` scrambled Sobol points (:class:`scipy.stats.qmc.Sobol`, seed
    ``design.TUNING_SEED``) of the box around the rule, each evaluated.

    Per parameter: a bandwidth axis log-uniform over the rule's value times
    :data:`GRID_FACTORS`; the damping uniform over :data:`DAMPING_BOUNDS`; a factor
    (observer, NMPC) log-uniform over :data:`OBSERVER_GRID`'s span (NMPC: its
    bounds).  Values are clipped to each parameter's bounds.
    """
    from scipy.stats import qmc

    if n <= 0:
        return []
    u = qmc.Sobol(d=len(params), scramble=True, seed=_d.TUNING_SEED).random(n)
    out = []
    for row in u:
        point = dict(rule)
        for p, x in zip(params, row, strict=True):
            if p.key == "controller.bandwidth":
                lo, hi = (math.log10(float(rule[p.key][p.axis]) * f) for f in GRID_FACTORS)
                value = 10.0 ** (lo + x * (hi - lo))
            elif not p.log:
                value = p.low + x * (p.high - p.low)
            else:
                span = (OBSERVER_GRID[0], OBSERVER_GRID[-1]) if p.key.startswith(
                    "observer") else (p.low, p.high)
                lo, hi = math.log10(span[0]), math.log10(span[1])
                value = 10.0 ** (lo + x * (hi - lo))
            point = _with(p, point, value)
        out.append(_evaluate(ctx, point))
    return out


def _accepted(ctx: _Ctx, point: dict[str, Any]) -> bool:
    """Whether the scenario loads with these gains (the law's and observer's own checks)."""
    try:
        _load(ctx.s.source, {**ctx.fixed, **point})
    except ScenarioError:
        return False
    return True


def _refine(ctx: _Ctx, params: list[Param], best: dict, n: int, passes: int = 1
            ) -> list[dict]:
    """Bounded refinement of each coordinate in turn around the best point, ``passes``
    sweeps at most (stopping after a sweep that improves nothing)."""
    from scipy.optimize import minimize_scalar

    log = []
    point = dict(best["gains"])
    span = math.log10(GRID_FACTORS[1] / GRID_FACTORS[0])
    for sweep in range(passes):
        start = objective(_evaluate(ctx, point))
        for p in params:
            x0 = p.to_x(_value(p, point))
            if p.log:
                step = span / 4
                lo = max(p.to_x(p.low), x0 - step)
                hi = min(p.to_x(p.high), x0 + step)
            else:
                lo, hi = p.low, p.high
            if not hi > lo:
                continue
            before = len(ctx.evaluated)

            def f(x: float, p: Param = p, point: dict = point) -> float:
                return objective(_evaluate(ctx, _with(p, point, p.of_x(x))))

            res = minimize_scalar(f, bounds=(lo, hi), method="bounded",
                                  options={"xatol": 0.01 if p.log else 0.02, "maxiter": n})
            cand = _evaluate(ctx, _with(p, point, p.of_x(float(res.x))))
            if objective(cand) < objective(_evaluate(ctx, point)):
                point = dict(cand["gains"])
            log.append({"parameter": p.name, "pass": sweep + 1, "bounds_x": [lo, hi],
                        "log10": p.log, "x": float(res.x), "value": _value(p, point),
                        "evaluations": len(ctx.evaluated) - before})
        if not objective(_evaluate(ctx, point)) < start:
            break
    return log


# --------------------------------------------------------------------------- the tuning


def _load(source: str, over: Mapping[str, Any]) -> Any:
    from shiptrack.io.scenario import load_scenario

    return load_scenario(source, dict(over))


def _budget(s: Any, source: str, user: Mapping[str, Any]) -> Any:
    """The continuous loop's budget: atan-output's whole-run peak force per axis."""
    if s.sampled:
        return s
    from shiptrack.sim.engine import simulate
    from shiptrack.sim.metrics import evaluate

    sc = _load(source, {k: v for k, v in user.items()})
    m = evaluate(simulate(sc))
    peak = tuple(float(m[c]) for c in ("peak_tau_u_N", "peak_tau_v_N", "peak_tau_r_N_m"))
    return dataclasses.replace(
        s, budget=peak, budget_source="atan-output's whole-run peak force per axis on the "
        "scenario as given (its own controller.k2; the continuous loop has no thrusters)")


def _paired(a: dict, b: dict) -> dict[str, dict]:
    pa = {p["seed_index"]: p for p in a["per_seed"]}
    pb = {p["seed_index"]: p for p in b["per_seed"]}
    both = sorted(set(pa) & set(pb))
    out = {t: _d._ci([pa[i][t] - pb[i][t] for i in both]) for t in TERMS}
    for m in _RMS:
        out[m] = _d._ci([pa[i][m] - pb[i][m] for i in both
                         if pa[i]["ok"] and pb[i]["ok"]])
    return out


def _verdict(diff: dict, same: bool) -> str:
    c = diff["cost"]
    if same:
        return "same gains"
    if c["n"] == 1:
        return "tuned better" if c["mean"] < 0 else ("tuned worse" if c["mean"] > 0
                                                     else "no difference")
    if math.isfinite(c["hi"]) and c["hi"] < 0:
        return "tuned better"
    if math.isfinite(c["lo"]) and c["lo"] > 0:
        return "tuned worse"
    return "no clear difference"


def _public(p: dict) -> dict:
    return {k: v for k, v in p.items() if k != "per_seed"}


def tune(source: str, controller: str, overrides: Mapping[str, Any] | None = None,
         out: str | Path | None = None, options: TuneOptions | None = None,
         progress: Callable[[float, float], None] | None = None) -> dict[str, Any]:
    """Tune ``controller``'s free parameters on a scenario by the design cost.

    Parameters
    ----------
    source : str
        A built-in scenario name or a scenario file.
    controller : str
        A name of ``shiptrack controllers``.
    overrides : mapping, optional
        The user's ``--set`` keys (a key the controller name sets is refused).
    out : str or path, optional
        Where the grid sweeps go (``out/sweeps/``); None runs them in process.
    options : TuneOptions, optional
    progress : callable, optional
        ``progress(done, total)`` after each of 5 stages.

    Returns
    -------
    dict
        The content of ``tune.json`` (:func:`write_report`): the tuned ``gains``
        (scenario keys), the rule's, the held-out comparison with paired
        intervals, every evaluation and the cost's definition.

    Notes
    -----
    The steps: the problem, the keys the name fixes (:func:`_problem`); the atan law
    goes to :func:`_tune_atan`; else the rule's gains (:func:`_rule_gains`), the coarse
    grid, Sobol samples and a refinement from the best point (:func:`_grid`,
    :func:`_samples`, :func:`_refine`), the tuned and the rule's gains on held-out seeds
    (:func:`_held_out_context`) and the report (:func:`_tune_result`).
    """
    opt = options or TuneOptions()
    opt.check()
    hook = progress or (lambda d, t: None)
    start = time.perf_counter()
    user = dict(overrides or {})
    base, loop, fixed, rule_sc = _problem(source, controller, user, opt)
    cfg = rule_sc.config
    params = free_parameters(cfg)
    hook(1, 5)
    if cfg["controller.type"] == "atan":
        return _tune_atan(source, controller, user, fixed, out, opt, hook, start, rule_sc)
    rule = _rule_gains(cfg, params)
    fixed["controller.tuning"] = "scenario"
    s = _budget(_d.cost_setup(source, fixed, rule_sc), source, user)
    path = cfg["controller.type"] == "los"
    variants = {"disturbed": {}} if path else _d._variants(s)
    keys, _, _ = _d.seed_sets(s, variants, opt.tuning_seeds, opt.held_out_seeds)
    det = not keys
    ctx = _Ctx(s, fixed, variants, 1 if det else opt.tuning_seeds,
               1 if det else opt.held_out_seeds, det, {}, constrained=not s.sampled,
               path=path)
    rule_eval = _evaluate(ctx, rule)
    grid = _grid(ctx, params, rule, opt.grid, Path(out) if out is not None else None)
    hook(2, 5)
    sampled = _samples(ctx, params, rule, opt.samples)
    best = min([rule_eval, *grid, *sampled], key=objective)
    refinement = _refine(ctx, params, best, opt.refine, opt.passes) if opt.refine > 0 else []
    hook(3, 5)
    tuning_points = [p for k, p in ctx.evaluated.items()
                     if not k.endswith("#held") and "refused" not in p]
    refused = [{"gains": p["gains"], "why": p["refused"]} for p in ctx.evaluated.values()
               if "refused" in p]
    chosen = min(tuning_points, key=objective)
    ctx_h = _held_out_context(ctx, fixed, user, base, opt)
    held = {"tuned": _evaluate(ctx_h, chosen["gains"], held_out=True),
            "rule": _evaluate(ctx_h, rule, held_out=True)}
    hook(4, 5)
    result = _tune_result(source, controller, user, opt, base=base, loop=loop, cfg=cfg,
                          params=params, rule=rule, ctx=ctx, keys=keys, chosen=chosen,
                          held=held, refinement=refinement, tuning_points=tuning_points,
                          refused=refused)
    result["wall_s"] = time.perf_counter() - start
    hook(5, 5)
    return result


def _problem(source: str, controller: str, user: Mapping[str, Any],
             opt: TuneOptions) -> tuple[Any, str, dict[str, Any], Any]:
    """``(base, loop, fixed, rule_sc)``: the scenario with the user's keys, its loop
    (``"sampled"`` or ``"continuous"``), the keys every tuning run fixes (the user's, the
    controller name's, the tuning horizon) and the scenario at the bandwidth rule's gains.

    Raises :class:`ScenarioError` for an unknown name, one that does not run on the
    scenario's loop, or a ``--set`` key the name sets.
    """
    from shiptrack.studies.compare import check_names, spec_of

    check_names([controller])
    spec = spec_of(controller)
    clash = sorted(set(user) & (set(spec.overrides) | {"controller.tuning"}))
    if clash:
        raise ScenarioError(f"--set {clash[0]}", f"is set by the controller name {controller} "
                            "and the tuning; leave it out")
    base = _load(source, user)
    loop = "sampled" if base.sampled is not None else "continuous"
    check_names([controller], loop)
    fixed = {**user, **{k: v for k, v in spec.overrides.items() if k != "controller.tuning"}}
    if opt.t_final is not None:
        fixed["simulation.t_final"] = float(opt.t_final)
    rule_sc = _load(source, {**fixed, "controller.tuning": "bandwidth"})
    return base, loop, fixed, rule_sc


def _rule_gains(cfg: Mapping[str, Any], params: list[Param]) -> dict[str, Any]:
    """The bandwidth rule's value of each free parameter, as scenario keys."""
    rule: dict[str, Any] = {}
    for p in params:
        if p.key == "controller.bandwidth":
            rule[p.key] = [float(x) for x in cfg["controller.bandwidth"]]
        elif p.key == "controller.damping" or p.key.startswith("guidance."):
            rule[p.key] = float(cfg[p.key])  # LOS: the scenario's own guidance values
        elif p.base is not None:
            rule[p.key] = list(p.base)
    return rule


def _held_out_context(ctx: _Ctx, fixed: Mapping[str, Any], user: Mapping[str, Any],
                      base: Any, opt: TuneOptions) -> _Ctx:
    """The context of the held-out runs: the scenario's own horizon (the user's, when
    given) in place of a shorter tuning horizon ``opt.t_final``."""
    if opt.t_final is None:
        return ctx
    fixed_h = {k: v for k, v in fixed.items() if k != "simulation.t_final"}
    if "simulation.t_final" in user:  # the user's horizon, not the tuning's
        fixed_h["simulation.t_final"] = user["simulation.t_final"]
    ctx_h = dataclasses.replace(ctx, fixed=fixed_h, evaluated={})
    ctx_h.s = dataclasses.replace(ctx.s, t_final=float(base.options.t_final))
    return ctx_h


def _tune_result(source: str, controller: str, user: Mapping[str, Any], opt: TuneOptions, *,
                 base: Any, loop: str, cfg: Mapping[str, Any], params: list[Param],
                 rule: dict[str, Any], ctx: _Ctx, keys: list[str], chosen: dict,
                 held: dict[str, dict], refinement: list, tuning_points: list[dict],
                 refused: list[dict]) -> dict[str, Any]:
    """The content of ``tune.json`` (``wall_s`` left None for the caller to set): the
    paired held-out differences, the verdict and the Pareto front of the tuning points
    included."""
    from shiptrack.studies.compare_report import is_oracle

    s, det = ctx.s, ctx.deterministic
    same = _key(chosen["gains"]) == _key(rule)
    diff = _paired(held["tuned"], held["rule"])
    verdict = _verdict(diff, same)
    front = _d.pareto_front([(p["error_m"]["mean"], p["force_N"]["mean"])
                             for p in tuning_points])
    return {
        "format": FORMAT, "scenario": str(source), "controller": controller,
        "oracle": is_oracle(controller), "overrides": user, "loop": loop,
        "vessel": base.vessel.name, "fingerprint": _fingerprint(base),
        "law": cfg["controller.type"], "observer": cfg["observer.type"],
        "parameters": [{"name": p.name, "key": p.key, "axis": p.axis, "low": p.low,
                        "high": p.high, "log10": p.log, "base": p.base} for p in params],
        "gains": chosen["gains"], "rule_gains": _rounded(rule),
        "within_bounds": _within(params, chosen["gains"]),
        "predicted": _public(chosen), "held_out": {k: _public(v) for k, v in held.items()},
        "paired": diff, "verdict": verdict,
        "within_budget": chosen.get("over_budget", 0.0) <= BUDGET_TOLERANCE,
        "cost": _cost_doc(s, ctx),
        "seeds": {"keys": keys, "tuning_batch_seed": _d.TUNING_SEED,
                  "held_out_batch_seed": _d.HELD_OUT_SEED, "tuning": ctx.n_tune,
                  "held_out": ctx.n_held, "deterministic": det, "disjoint": True,
                  "tuning_t_final_s": opt.t_final},
        "search": {"grid_factors": [float(x) for x in np.geomspace(*GRID_FACTORS, opt.grid)],
                   "sobol_samples": opt.samples, "passes": opt.passes,
                   "observer_grid": list(OBSERVER_GRID), "refinement": refinement,
                   "evaluations": len(tuning_points), "refused": refused},
        "options": dataclasses.asdict(opt),
        "evaluations": [_public(p) for p in tuning_points],
        "path": [[p["force_N"]["mean"], p["error_m"]["mean"]] for p in tuning_points],
        "pareto_front": front,
        "command": command(source, controller, user, opt),
        "wall_s": None,
    }


def _within(params: list[Param], gains: Mapping[str, Any]) -> bool:
    return all(p.low - 1e-12 <= _value(p, gains) <= p.high + 1e-12 for p in params
               if p.key in gains)


def _fingerprint(sc: Any) -> str:
    from shiptrack.io.tuned import fingerprint

    return fingerprint(sc.config)


def _cost_doc(s: Any, ctx: _Ctx) -> dict[str, Any]:
    return {"weights": dict(_d.WEIGHTS), "error_cap": _d.ERROR_CAP,
            "bands": {"position_m": s.bands[0], "heading_rad": s.bands[1]},
            "force_budget": [None if not math.isfinite(b) else b for b in s.budget],
            "force_budget_source": s.budget_source,
            "budget_is_constraint": bool(ctx.constrained),
            "noise_variant": _d.NOISE_ONLY if "noise" in ctx.variants else None,
            "t_final_s": s.t_final, "transient_s": float(s.scenario.report.transient),
            "error": ("cross_track_rms_m / report.settle_position (path_cost)" if ctx.path
                      else "pose error in the settling bands (design.run_cost)")}


def _tune_atan(source, controller, user, fixed, out, opt, hook, start, rule_sc) -> dict:
    """The atan law: :func:`shiptrack.studies.design.design` at the scenario's rate."""
    dopt = _d.DesignOptions(tuning_seeds=max(opt.tuning_seeds, 2),
                            held_out_seeds=max(opt.held_out_seeds, 2),
                            grid=max(opt.grid, 3), rates=1, refine=opt.refine)
    d = _d.design(source, {k: v for k, v in fixed.items() if k != "controller.tuning"},
                  None if out is None else Path(out) / "design", dopt)
    hook(3, 5)
    s = _budget(_d.cost_setup(source, fixed, rule_sc), source, user)
    variants = _d._variants(s)
    keys, _, _ = _d.seed_sets(s, variants, opt.tuning_seeds, opt.held_out_seeds)
    det = not keys
    ctx = _Ctx(s, {**fixed, "controller.tuning": "scenario"}, variants,
               1 if det else opt.tuning_seeds, 1 if det else opt.held_out_seeds, det, {})
    tuned = {"controller.k2": float(d["recommended_k2"])}
    rule = {"controller.k2": float(rule_sc.config["controller.k2"])}
    pts = [_evaluate(ctx, rule), _evaluate(ctx, tuned)]
    held = {"tuned": _evaluate(ctx, tuned, held_out=True),
            "rule": _evaluate(ctx, rule, held_out=True)}
    hook(4, 5)
    same = _key(tuned) == _key(rule)
    diff = _paired(held["tuned"], held["rule"])
    result = {
        "format": FORMAT, "scenario": str(source), "controller": controller, "oracle": False,
        "overrides": user, "loop": "sampled" if s.sampled else "continuous",
        "vessel": rule_sc.vessel.name, "fingerprint": _fingerprint(rule_sc),
        "law": "atan", "observer": "none",
        "parameters": [{"name": "controller.k2", "key": "controller.k2", "axis": None,
                        "low": d["search"]["k2_range"][1], "high": d["search"]["k2_range"][0],
                        "log10": True, "base": None}],
        "gains": _rounded(tuned), "rule_gains": _rounded(rule),
        "within_bounds": d["search"]["k2_range"][1] <= tuned["controller.k2"]
        <= d["search"]["k2_range"][0],
        "predicted": _public(pts[1]), "held_out": {k: _public(v) for k, v in held.items()},
        "paired": diff, "verdict": _verdict(diff, same), "cost": _cost_doc(s, ctx),
        "seeds": {"keys": keys, "tuning_batch_seed": _d.TUNING_SEED,
                  "held_out_batch_seed": _d.HELD_OUT_SEED, "tuning": ctx.n_tune,
                  "held_out": ctx.n_held, "deterministic": det, "disjoint": True,
                  "tuning_t_final_s": None},
        "search": {"by": "shiptrack design (studies/design.py) at the scenario's rate: "
                   "its grid on log10|k2| inside the certified range and its bounded "
                   "refinement, by the same cost", "design": {
                       k: d[k] for k in ("certified_k2_max", "empirical_k2_max",
                                         "recommended_k2")},
                   "evaluations": len(d["evaluations"])},
        "options": dataclasses.asdict(opt),
        "evaluations": [_public(p) for p in pts],
        "path": [[p["force_N"]["mean"], p["error_m"]["mean"]] for p in pts],
        "pareto_front": [], "command": command(source, controller, user, opt),
        "wall_s": time.perf_counter() - start,
    }
    hook(5, 5)
    return result


def command(source: str, controller: str, user: Mapping[str, Any], opt: TuneOptions,
            out: str = "DIR") -> str:
    """The ``shiptrack tune`` command line of a tuning."""
    from shiptrack.studies.compare import _toml

    parts = ["shiptrack", "tune", str(source), "--controller", controller,
             "--seeds", str(opt.tuning_seeds), "--held-out", str(opt.held_out_seeds),
             "--grid", str(opt.grid), "--refine", str(opt.refine)]
    if opt.passes != 1:
        parts += ["--passes", str(opt.passes)]
    if opt.samples != TuneOptions.samples:
        parts += ["--samples", str(opt.samples)]
    if opt.t_final is not None:
        parts += ["--t-final", f"{opt.t_final:g}"]
    for k, v in user.items():
        parts += ["--set", f"'{k}={_toml(v)}'"]
    return " ".join(parts + ["--out", out])


def tune_for_compare(source: str, names: list[str], overrides: Mapping[str, Any] | None = None,
                     ) -> dict[str, dict[str, Any]]:
    """``compare --tune``: each name tuned on ``source`` with compare's small budget.

    :data:`shiptrack.studies.compare.TUNE_BUDGET` (2 tuning and 4 held-out seeds, a grid
    of 4, 2 refinement evaluations per parameter).  Left out (they keep their gains):
    the names whose tuning is what they are (``atan-tuned``) and NMPC, whose readable
    runs take about a minute each.  Returns ``{name: {"gains", "path", "verdict"}}``.
    """
    from shiptrack.studies.compare import FIXED_TUNING, TUNE_BUDGET, check_names, spec_of

    out = {}
    user = dict(overrides or {})
    for n in check_names(list(names)):
        if n in FIXED_TUNING or spec_of(n).overrides.get("controller.type") == "nmpc":
            continue
        d = tune(source, n, user, None, TuneOptions(**TUNE_BUDGET))
        out[n] = {"gains": d["gains"], "path": d["path"], "verdict": d["verdict"]}
    return out


def stored_entry(d: Mapping[str, Any]) -> dict[str, Any]:
    """The entry of ``shiptrack/tuned/<scenario>.json`` for one tuning (:mod:`~shiptrack.io.tuned`).

    The gains, the command, seeds and cost that produced them, and the held-out evidence.
    """
    ho = d["held_out"]
    return {"gains": d["gains"], "rule_gains": d["rule_gains"], "command": d["command"],
            "seeds": d["seeds"], "cost": d["cost"], "options": d["options"],
            "held_out": {"tuned_cost": ho["tuned"]["cost"], "rule_cost": ho["rule"]["cost"],
                         "paired_cost": d["paired"]["cost"], "verdict": d["verdict"],
                         **{f"tuned_{m}": ho["tuned"][m] for m in _RMS},
                         **{f"rule_{m}": ho["rule"][m] for m in _RMS}},
            "predicted_cost": d["predicted"]["cost"], "path": d["path"],
            "within_bounds": d["within_bounds"],
            "within_budget": d.get("within_budget", True),
            "over_budget": d["predicted"].get("over_budget", 0.0)}


# --------------------------------------------------------------------------- the report


def _fmt(x: Any) -> str:
    return _d._fmt(x)


def _iv(c: Mapping[str, Any]) -> str:
    return _d._iv(c)


def markdown(d: Mapping[str, Any]) -> str:
    """``tune.md`` from the content of ``tune.json``."""
    lines = [f"# Tuning of {d['controller']} on {d['scenario']}", "",
             f"Vessel {d['vessel']}, {d['loop']} loop, law {d['law']}, observer "
             f"{d['observer']}" + (f", overrides {d['overrides']}" if d["overrides"] else "")
             + ".", "", "## Gains", "",
             "| key | rule (bandwidth; NMPC: its nmpc.* values; LOS: the scenario's "
             "guidance.*) | tuned |", "|---|---|---|"]
    for k in sorted(set(d["gains"]) | set(d["rule_gains"])):
        lines.append(f"| {k} | {d['rule_gains'].get(k, '')} | {d['gains'].get(k, '')} |")
    lines += ["", "Free parameters: " + ", ".join(
        f"{p['name']} in [{_fmt(p['low'])}, {_fmt(p['high'])}]"
        + (" (log)" if p["log10"] else "") for p in d["parameters"])
        + f"; tuned point within the bounds: {d['within_bounds']}.", "",
        "## The cost", "",
        "Per seed `J = E_d + E_n + F + S + 10 X` (studies/design.py `run_cost`, "
        "docs/design.md): RMS error after "
        f"{_fmt(d['cost']['transient_s'])} s in settling bands "
        f"({_fmt(d['cost']['bands']['position_m'])} m, "
        f"{_fmt(d['cost']['bands']['heading_rad'])} rad), the noise-only variant"
        + ("" if d["cost"]["noise_variant"] else " (not used: no noisy sensor)")
        + f", force against the budget {d['cost']['force_budget']} "
        f"({d['cost']['force_budget_source']}), the singular share, failures."
        + (" Path following: E_d is the cross-track RMS in the position band (tune.py "
           "`path_cost`), E_n = 0." if str(d["cost"].get("error", "")).startswith("cross")
           else ""), "",
        "## Held-out seeds (mean [95 % interval])", "",
        "| gains | cost | E_d | E_n | F | rms e_x (m) | rms e_y (m) | rms e_psi (rad) |",
        "|---|---|---|---|---|---|---|---|"]
    for name in ("tuned", "rule"):
        h = d["held_out"][name]
        lines.append(f"| {name} | " + " | ".join(_iv(h[t]) for t in
                                                 ("cost", "E_d", "E_n", "F", *_RMS)) + " |")
    p = d["paired"]
    lines += ["", f"Paired, tuned minus rule, on {d['seeds']['held_out']} held-out seeds: cost "
              f"{_iv(p['cost'])}, rms e_x {_iv(p['rms_e_x_m'])} m: **{d['verdict']}**.", "",
              f"Search: {d['search'].get('evaluations')} tuning evaluations "
              f"({d['seeds']['tuning']} seeds each, batch seed "
              f"{d['seeds']['tuning_batch_seed']}; held-out batch seed "
              f"{d['seeds']['held_out_batch_seed']}, disjoint"
              + (", tuning horizon " f"{_fmt(d['seeds']['tuning_t_final_s'])} s"
                 if d["seeds"].get("tuning_t_final_s") else "")
              + (", the scenario has no randomness: one exact run per point, the held-out "
                 "run is the same run" if d["seeds"]["deterministic"] else "") + ").",
              "", f"Command: `{d['command']}`; wall time {_fmt(d['wall_s'])} s.", ""]
    return "\n".join(lines)


def _figure(d: Mapping[str, Any], out: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from shiptrack.atomic import atomic_write

    fig = Figure(figsize=(6.5, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ev = d["evaluations"]
    xs = [e["force_N"]["mean"] for e in ev]
    ys = [e["error_m"]["mean"] for e in ev]
    ax.plot(xs, ys, ".-", color="0.5", lw=0.7, label="tuning evaluations, in order")
    t, r = d["predicted"], d["evaluations"][0]
    ax.plot(r["force_N"]["mean"], r["error_m"]["mean"], "bs", label="rule (bandwidth)")
    ax.plot(t["force_N"]["mean"], t["error_m"]["mean"], "r*", ms=14, label="tuned")
    pos = [v for v in ys if v is not None and v > 0]
    if len(pos) > 1 and max(pos) / min(pos) > 30:
        ax.set_yscale("log")
    ax.set_xlabel("RMS horizontal force after the transient (N)")
    ax.set_ylabel("RMS position error after the transient (m)")
    ax.set_title(f"{d['controller']} on {d['scenario']}: tuning path", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = out / "tune-path.png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))
    return path


def write_report(d: Mapping[str, Any], out: str | Path, *, figures: bool = True) -> list[Path]:
    """Write ``tune.json``, ``tune.md`` and ``tune-path.png`` into ``out`` (atomically)."""
    from shiptrack.atomic import atomic_write

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    safe = _d._json_safe(dict(d))
    text = json.dumps(safe, indent=1) + "\n"
    atomic_write(out / "tune.json", lambda tmp: tmp.write_text(text))
    md = markdown(safe)
    atomic_write(out / "tune.md", lambda tmp: tmp.write_text(md))
    written = [out / "tune.json", out / "tune.md"]
    if figures:
        written.append(_figure(safe, out))
    return written


def main_tune(args: Any) -> int:
    """``shiptrack tune``: run :func:`tune` and write the report (exit 0)."""
    import logging

    from shiptrack.io.scenario import parse_override
    from shiptrack.progress import bar

    log = logging.getLogger("shiptrack.cli")
    overrides = dict(parse_override(o) for o in args.overrides)
    opt = TuneOptions(tuning_seeds=args.seeds, held_out_seeds=args.held_out, grid=args.grid,
                      refine=args.refine, t_final=args.t_final, passes=args.passes,
                      samples=args.samples)
    opt.check()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / "tune.json").exists():
        raise ScenarioError("--out", f"{out} is not empty and holds no tune.json; choose "
                            "another --out")
    with bar(f"tuning {args.controller} on {args.scenario}", 5, unit="stages") as hook:
        d = tune(args.scenario, args.controller, overrides, out, opt, progress=hook)
    files = write_report(d, out, figures=not args.no_figures)
    log.info(f"{args.controller} on {args.scenario}: tuned {d['gains']} (rule "
             f"{d['rule_gains']}); held-out cost {d['held_out']['tuned']['cost']['mean']:.4g} "
             f"against the rule's {d['held_out']['rule']['cost']['mean']:.4g}: {d['verdict']}")
    log.info(f"wrote {', '.join(p.name for p in files)} into {out}/ in {d['wall_s']:.1f} s")
    return 0



# --------------------------------------------------------------------------- docs/tuning.md

#: The built-in scenarios whose stored gains docs/tuning.md tabulates.
STORED_SCENARIOS = ("paper-fig1", "paper-fig2", "realistic-cybership2", "realistic-monohull")


def _gains_text(g: Mapping[str, Any]) -> str:
    def vec(v: Any) -> str:
        return "[" + ", ".join(f"{float(x):.3g}" for x in v) + "]"

    parts = []
    if "controller.k2" in g:
        parts.append(f"k2 {float(g['controller.k2']):.4g}")
    if "controller.bandwidth" in g:
        parts.append(f"bandwidth {vec(g['controller.bandwidth'])}")
    if "controller.damping" in g:
        parts.append(f"damping {float(g['controller.damping']):.4g}")
    if "observer.bandwidth" in g:
        parts.append(f"observer bw {vec(g['observer.bandwidth'])}")
    if "nmpc.error_scale" in g:
        parts.append(f"nmpc.error_scale {vec(g['nmpc.error_scale'])}")
    for k in ("guidance.lookahead", "guidance.gamma", "guidance.kappa",
              "guidance.heading_bandwidth"):
        if k in g:
            parts.append(f"{k[len('guidance.'):]} {float(g[k]):.4g}")
    return "; ".join(parts)


def stored_markdown(names: tuple[str, ...] = STORED_SCENARIOS) -> str:
    """The stored-gains tables of ``docs/tuning.md``, from ``shiptrack/tuned/*.json``.

    Per scenario and controller: the rule's and the tuned gains, the held-out cost of
    each (mean) with the paired difference tuned minus rule and its 95 % interval, the
    verdict, whether the tuned point is inside the peak-force budget where that is a
    constraint, and the held-out RMS e_x and e_y.  ``tests/test_tune.py`` checks that
    the page holds this text.
    """
    from shiptrack.io.tuned import stored

    def num(c: Mapping[str, Any], key: str = "mean") -> str:
        v = c.get(key)
        return "n/a" if v is None or not math.isfinite(float(v)) else f"{float(v):.4g}"

    out = []
    for name in names:
        data = stored(name)
        if data is None:
            continue
        rows = data["controllers"]
        opts = {json.dumps(e["options"], sort_keys=True) for e in rows.values()}
        out += [f"### {name}", "",
                "| controller | rule | tuned | held-out cost: rule | tuned | paired "
                "(tuned - rule) [95 %] | verdict | inside the budget | rms e_x, e_y "
                "rule -> tuned (m) |", "|---|---|---|---|---|---|---|---|---|"]
        for ctrl, e in rows.items():
            h = e["held_out"]
            p = h["paired_cost"]
            if e["cost"].get("budget_is_constraint"):
                budget = "yes" if e.get("within_budget", True) else "**no**"
            elif str(e["cost"].get("force_budget_source", "")).startswith("atan-output's"):
                budget = "n/a (its peak is the budget)"
            else:
                budget = "n/a (the thrusters saturate)"
            out.append(
                f"| {ctrl} | {_gains_text(e['rule_gains'])} | {_gains_text(e['gains'])} "
                f"| {num(h['rule_cost'])} | {num(h['tuned_cost'])} | {num(p)} "
                f"[{num(p, 'lo')}, {num(p, 'hi')}] | {h['verdict']} | {budget} "
                f"| {num(h['rule_rms_e_x_m'])}, {num(h['rule_rms_e_y_m'])} -> "
                f"{num(h['tuned_rms_e_x_m'])}, {num(h['tuned_rms_e_y_m'])} |")
        out.append("")
        for o in sorted(opts):
            seeds = json.loads(o)
            out.append(f"Options: tuning seeds {seeds['tuning_seeds']}, held-out "
                       f"{seeds['held_out_seeds']}, grid {seeds['grid']}, refine "
                       f"{seeds['refine']}, Sobol points {seeds.get('samples', 0)}, passes "
                       f"{seeds.get('passes', 1)}, tuning horizon "
                       f"{'the scenario' if seeds['t_final'] is None else seeds['t_final']}"
                       f"{' s' if seeds['t_final'] is not None else ''}.")
        out.append("")
    return "\n".join(out)


def write_stored_markdown(path: str | Path) -> None:
    """Replace the text between ``<!-- stored-gains:begin -->`` and ``<!-- stored-gains:end -->``
    of ``path`` (``docs/tuning.md``) with :func:`stored_markdown` (atomic write)."""
    path = Path(path)
    text = path.read_text()
    begin, end = "<!-- stored-gains:begin -->", "<!-- stored-gains:end -->"
    i, j = text.index(begin) + len(begin), text.index(end)
    new = text[:i] + "\n" + stored_markdown() + text[j:]
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(new)
    tmp.replace(path)
