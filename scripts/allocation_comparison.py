"""QP allocation against the clipped pseudo-inverse on realistic-supply-dp (issue 20).

Paired runs over seeds: each seed sets the GNSS, compass, wind and wave seeds
(:func:`shiptrack.seeds`-free, plain offsets), and both allocators run the same
sea and sensor noise.  Reported per metric: the mean of QP and of pinv, and the
mean paired difference QP - pinv with its 95 % t interval (Student t, n - 1
degrees of freedom).  While the thrusters saturate (the start's 7 m offset),
the RMS allocation error (demand minus B(alpha_c) f_c) is the figure of the
issue's target; the delivered error and the energy come with it.

Usage: python scripts/allocation_comparison.py [--seeds 20] [--t-final 60]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def run(allocation: str, seed: int, t_final: float) -> dict:
    import shiptrack
    from shiptrack.sim import metrics

    over = {"allocation.type": allocation, "simulation.t_final": t_final,
            "gnss.seed": 100 + seed, "compass.seed": 200 + seed, "wind.seed": 300 + seed,
            "waves.seed": 400 + seed}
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
    return m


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
    args = ap.parse_args(argv)
    rows = {"qp": [], "pinv": []}
    start = time.time()
    for seed in range(args.seeds):
        for kind in rows:
            rows[kind].append(run(kind, seed, args.t_final))
        print(f"seed {seed} done ({time.time() - start:.0f} s)", file=sys.stderr, flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    print(f"realistic-supply-dp, {args.seeds} seeds, t_final = {args.t_final:g} s; "
          "paired difference QP - pinv, mean [95 % t interval]")
    for key in rows["qp"][0]:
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
