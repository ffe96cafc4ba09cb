"""QP allocation against the clipped pseudo-inverse on realistic-supply-dp (issue 20).

Paired runs over seeds: each seed sets the GNSS, compass, wind and wave seeds
(:func:`shiptrack.seeds`-free, plain offsets), and both allocators run the same
sea and sensor noise.  Reported per metric: the mean of QP and of pinv, and the
mean paired difference QP - pinv with its 95 % t interval (Student t, n - 1
degrees of freedom).  While the thrusters saturate (the start's 7 m offset),
the RMS allocation error (demand minus B(alpha_c) f_c) is the figure of the
issue's target; the delivered error and the energy come with it.

Both run on the compiled sampled loop by default (``--engine fast``; ``reference``
runs the readable loop, about a hundred times slower).  ``--cost`` picks the QP's thrust
cost (``allocation.cost``: ``power``, the default, or ``thrust``), ``--change-weight`` its
change penalty ``w_c``; ``--feasible`` also reports the QP's relative allocation error
``|tau_cmd - B f_c| / |tau_cmd|`` on the ticks whose unclipped weighted pseudo-inverse lies
inside the thrust limits (feasible demands).

Per phase, the shaft energy is split between the ticks where any thruster is at a
limit and the rest.  ``--power-gap`` instead bounds what any exact allocator could
save: the true power-optimal allocation (SciPy SLSQP) against the pseudo-inverse on
the feasible demands of a pinv run.

Usage: python scripts/allocation_comparison.py [--seeds 20] [--t-final 60] [--engine fast]
       [--cost power] [--change-weight 0] [--feasible] [--power-gap]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def run(allocation: str, seed: int, t_final: float, engine: str = "fast",
        cost: str = "power", change_weight: float = 0.0, feasible: bool = False) -> dict:
    import shiptrack
    from shiptrack.sim import metrics

    over = {"allocation.type": allocation, "simulation.t_final": t_final,
            "gnss.seed": 100 + seed, "compass.seed": 200 + seed, "wind.seed": 300 + seed,
            "waves.seed": 400 + seed, "simulation.engine": engine}
    if allocation == "qp":
        over.update({"allocation.cost": cost, "allocation.change_weight": change_weight})
    sc = shiptrack.load_scenario("realistic-supply-dp", overrides=over)
    r = shiptrack.simulate(sc)
    if r.status.value != "ok":
        raise RuntimeError(f"{allocation} seed {seed}: {r.message}")
    m = metrics.evaluate(r, ["rms_alloc_error", "rms_delivery_error", "energy",
                             "time_at_limit", "rms_e"])
    budget = np.asarray(sc.config["actuators.limit"], dtype=float)
    err = (r.tau_command - r.thrusters["tau_allocated"]) / budget
    m["rms_alloc_error_budget_norm"] = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
    m["time_saturated_any_s"] = float(np.sum(np.any(r.saturated, axis=1)) * r.stats["period"])
    m.update(_phase_energy(r))
    if feasible:
        m.update(_feasible_errors(sc, r))
    return m


def _phase_energy(r) -> dict:
    """Shaft energy split by phase: ticks where any thruster is at a limit, and the rest.

    The power signal is held over each tick (``period`` s), so each phase's energy is
    the sum of its ticks' total power times the period.  The split lets the issue's
    "less power while thrusters saturate" be read apart from the station-keeping phase.
    """
    power = np.asarray(r.thrusters["power"], dtype=float).sum(axis=1)
    sat = np.any(r.saturated, axis=1)
    n = min(power.size, sat.size)
    power, sat = power[:n], sat[:n]
    dt = float(r.stats["period"])
    return {"energy_saturated_J": float(power[sat].sum() * dt),
            "energy_unsaturated_J": float(power[~sat].sum() * dt)}


def _feasible_errors(sc, r) -> dict:
    """Relative allocation error on the ticks whose unclipped pseudo-inverse is feasible."""
    from shiptrack.world.thrusters import configuration_matrix

    layout = sc.sampled.allocator.layout
    B = configuration_matrix(layout)
    lo, hi = layout.thrust_limits()
    P = B.T @ np.linalg.pinv(B @ B.T)
    f = r.tau_command @ P.T
    ok = np.all((f >= lo) & (f <= hi), axis=1)
    err = np.linalg.norm(r.tau_command - r.thrusters["tau_allocated"], axis=1)
    rel = err[ok] / np.maximum(np.linalg.norm(r.tau_command[ok], axis=1), 1e-300)
    return {"feasible_ticks": float(ok.sum()), "feasible_rel_err_max": float(rel.max()),
            "feasible_rel_err_median": float(np.median(rel))}


def power_gap(t_final: float, every: int = 10) -> dict:
    """How much power any allocator could save where the pseudo-inverse is feasible.

    Runs the pinv scenario once (seed 0), takes every ``every``-th demand whose
    unclipped pseudo-inverse lies inside the thrust limits, and solves the true
    power-optimal allocation ``min sum_i c_i |f_i|^{3/2}`` subject to ``B f = tau`` and
    the limits with SciPy's SLSQP (independent of shiptrack's QP).  The ratio of its
    power to the pseudo-inverse's bounds what any exact allocator can save on
    those demands.
    """
    from scipy.optimize import minimize

    import shiptrack
    from shiptrack.control.allocation import power_coefficients
    from shiptrack.world.thrusters import configuration_matrix

    sc = shiptrack.load_scenario("realistic-supply-dp", overrides={
        "allocation.type": "pinv", "simulation.t_final": t_final, "simulation.engine": "fast"})
    r = shiptrack.simulate(sc)
    layout = sc.sampled.allocator.layout
    B = configuration_matrix(layout)
    lo, hi = layout.thrust_limits()
    cf, cr = power_coefficients(layout)
    P = B.T @ np.linalg.pinv(B @ B.T)

    def power(f):
        return float(np.sum(np.where(f >= 0, cf, cr) * np.abs(f) ** 1.5))

    ratios = []
    for tau in r.tau_command[::every]:
        f = P @ tau
        if not np.all((f >= lo) & (f <= hi)) or power(f) <= 0:
            continue
        best = minimize(power, f, method="SLSQP", bounds=list(zip(lo, hi)),
                        constraints=[{"type": "eq", "fun": lambda x, t=tau: B @ x - t}],
                        options={"ftol": 1e-12, "maxiter": 500})
        if best.success:
            ratios.append(best.fun / power(f))
    v = np.array(ratios)
    return {"n": int(v.size), "median": float(np.median(v)), "min": float(v.min()),
            "max": float(v.max())}


def interval(d: np.ndarray) -> tuple[float, float, float]:
    from scipy import stats

    n = d.size
    half = stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / np.sqrt(n)
    return float(d.mean()), float(d.mean() - half), float(d.mean() + half)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--json", default=None, help="write the per-run metrics here")
    ap.add_argument("--engine", default="fast", choices=("fast", "reference"))
    ap.add_argument("--cost", default="power", choices=("power", "thrust"))
    ap.add_argument("--change-weight", type=float, default=0.0)
    ap.add_argument("--feasible", action="store_true")
    ap.add_argument("--power-gap", action="store_true",
                    help="only report the power-optimal / pinv power ratio on feasible demands")
    args = ap.parse_args(argv)
    if args.power_gap:
        g = power_gap(args.t_final)
        print(f"power-optimal / pseudo-inverse power on {g['n']} feasible demands of a "
              f"{args.t_final:g} s pinv run (SLSQP): median {g['median']:.6f}, "
              f"min {g['min']:.4f}, max {g['max']:.6f}")
        return 0
    rows = {"qp": [], "pinv": []}
    start = time.time()
    for seed in range(args.seeds):
        for kind in rows:
            rows[kind].append(run(kind, seed, args.t_final, args.engine, args.cost,
                                  args.change_weight, args.feasible and kind == "qp"))
        print(f"seed {seed} done ({time.time() - start:.0f} s)", file=sys.stderr, flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    print(f"realistic-supply-dp, {args.seeds} seeds, t_final = {args.t_final:g} s, engine "
          f"{args.engine}, QP cost {args.cost!r}, change weight {args.change_weight:g}; "
          f"paired difference QP - pinv, mean [95 % t interval] ({time.time() - start:.0f} s)")
    for key in rows["qp"][0]:
        if key.startswith("feasible_"):
            v = np.array([r[key] for r in rows["qp"]])
            print(f"{key:32s} qp max over seeds {v.max():.3g}, median {np.median(v):.3g}")
            continue
        qp = np.array([r[key] for r in rows["qp"]], dtype=float)
        pv = np.array([r[key] for r in rows["pinv"]], dtype=float)
        if not (np.all(np.isfinite(qp)) and np.all(np.isfinite(pv))):
            continue
        mean, lo, hi = interval(qp - pv)
        print(f"{key:32s} qp {qp.mean():12.5g}  pinv {pv.mean():12.5g}  "
              f"diff {mean:12.5g} [{lo:.5g}, {hi:.5g}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
