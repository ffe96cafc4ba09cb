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

Usage: python scripts/allocation_comparison.py [--seeds 20] [--t-final 60] [--engine fast]
       [--cost power] [--change-weight 0] [--feasible]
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
    if feasible:
        m.update(_feasible_errors(sc, r))
    return m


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
    args = ap.parse_args(argv)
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
