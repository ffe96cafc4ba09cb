"""Plain LOS against adaptive LOS on ``otter-waypoints`` over random current directions.

For each of ``N`` current directions (uniform on [0, 2 pi), drawn from
``numpy.random.default_rng(SEED)``; 0.3 m/s as the scenario), runs the built-in
scenario twice, ``guidance.law = "los"`` and ``"alos"``, and measures the
cross-track error of each leg from the recorded track, independently of the
controller's own errors: for leg ``k`` from waypoint ``k`` to ``k + 1``, the
samples whose along-track distance is in ``[SKIP, L_k - END]`` (past the turn
onto the leg, before the switch), on the first pass only, give ``y_e`` by the
geometry of Fossen (2021) Sec. 12.4.1, written out here.  Prints per direction the
two RMS values and their ratio, then the median ratio, the fraction of directions where ALOS's RMS
is below plain LOS's, the worst ratio and ALOS's steady mean |y_e| (legs past
``STEADY`` m).

Usage::

    PYTHONPATH=src python scripts/los_current_study.py [N] [SEED] [--jobs J] [--set KEY=VALUE]

``--set`` (repeatable) overrides a scenario key for every run, the value read as
TOML, e.g. ``--set mission.speed=2.0 --set guidance.anti_windup=false``.

(docs/missions.md, "Path following (LOS)").  Each run is one readable
sampled-loop run of 680 s simulated (about a minute of CPU here).
"""

from __future__ import annotations

import argparse
import math
import tomllib
from concurrent.futures import ProcessPoolExecutor

import numpy as np

SKIP = 50.0     # m past the start of a leg (the turn onto it)
END = 10.0      # m before its end (the switching radius)
STEADY = 150.0  # m past the start: the steady part of a leg for the mean |y_e|


def cross_track(x: np.ndarray, y: np.ndarray, waypoints: np.ndarray, skip: float
                ) -> np.ndarray:
    """``y_e`` of every sample inside a leg's window ``[skip, L - END]``, all legs.

    Only the first pass of each leg: the samples (in time order) before the vessel
    first goes past the window's end, so that a vessel drifting back over a leg
    with the current after the course is done (LOS stops it at the last waypoint,
    and the run may go on to ``simulation.t_final``) is not counted.
    """
    out = []
    for (x0, y0), (x1, y1) in zip(waypoints[:-1], waypoints[1:], strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        c, s = (x1 - x0) / length, (y1 - y0) / length
        along = c * (x - x0) + s * (y - y0)
        cross = -s * (x - x0) + c * (y - y0)
        near = np.abs(cross) < 30.0
        inside = (along >= skip) & (along <= length - END) & near
        past = np.nonzero((along > length - END) & near)[0]
        if past.size:
            inside[past[0]:] = False
        out.append(cross[inside])
    return np.concatenate(out)


def one(args: tuple[str, float, dict]) -> tuple[float, float, float]:
    """``(rms, steady mean |y_e|, samples)`` of one law under one current direction."""
    from shiptrack import simulate
    from shiptrack.io.scenario import load_scenario

    law, direction, extra = args
    sc = load_scenario("otter-waypoints", {**extra, "guidance.law": law,
                                           "current.direction": direction,
                                           "simulation.output_dt": 0.5})
    res = simulate(sc)
    if res.status.value != "ok":
        raise RuntimeError(f"{law} at {direction:.3f} rad ended {res.status.value}")
    wp = np.array(sc.config["mission.waypoints"], dtype=float)[:, :2]
    x, y = res.eta[:, 0], res.eta[:, 1]
    ye = cross_track(x, y, wp, SKIP)
    steady = cross_track(x, y, wp, STEADY)
    return float(np.sqrt(np.mean(ye**2))), float(np.mean(np.abs(steady))), float(ye.size)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("n", nargs="?", type=int, default=100, help="current directions")
    parser.add_argument("seed", nargs="?", type=int, default=0, help="seed of the directions")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario override for every run (value as TOML)")
    opts = parser.parse_args()
    extra = {}
    for item in opts.set:
        key, _, value = item.partition("=")
        extra[key.strip()] = tomllib.loads(f"v = {value}")["v"]
    directions = np.random.default_rng(opts.seed).uniform(0.0, 2.0 * math.pi, opts.n)
    tasks = [(law, float(d), extra) for d in directions for law in ("los", "alos")]
    with ProcessPoolExecutor(opts.jobs) as pool:
        got = list(pool.map(one, tasks))
    ratios, steady = [], []
    print(f"{'direction deg':>14} {'LOS rms m':>10} {'ALOS rms m':>11} {'ratio':>7}")
    for i, d in enumerate(directions):
        (los, _, _), (alos, mean_abs, _) = got[2 * i], got[2 * i + 1]
        ratios.append(alos / los)
        steady.append(mean_abs)
        print(f"{math.degrees(d):14.1f} {los:10.3f} {alos:11.3f} {alos / los:7.3f}")
    ratios = np.array(ratios)
    print(f"N = {opts.n} directions (seed {opts.seed}), 0.3 m/s current"
          + (f", {extra}" if extra else ""))
    print(f"median ratio ALOS/LOS of cross-track RMS: {np.median(ratios):.3f}")
    print(f"ALOS below LOS in {np.mean(ratios < 1.0):.0%}; worst ratio {ratios.max():.3f}")
    print(f"ALOS steady mean |y_e| (legs past {STEADY:g} m): max {max(steady):.3f} m")


if __name__ == "__main__":
    main()
