"""The noise / disturbance / model-error trade-off of ``k2``, measured (issue 3).

``shiptrack robustness [--quick] [--out FILE.md]`` runs seeded sweeps of the
sampled-data loop (built from the built-in scenarios with ``--set``-style
overrides, so every row can be rerun by hand) in parallel over the local cores
and writes the tables of ``docs/robustness.md``.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Case", "run_case", "sweep", "render", "main_robustness"]

COMPASS_HALF_DEG = math.radians(0.5)


@dataclass(frozen=True)
class Case:
    """One run: a built-in scenario plus overrides, and the time after which RMS counts."""

    table: str
    scenario: str
    overrides: tuple[tuple[str, Any], ...]
    rms_from: float


def run_case(case: Case) -> dict[str, Any]:
    """Simulate one case; return its figures (plain data, for a process pool)."""
    from shiptrack import load_scenario, simulate

    result = simulate(load_scenario(case.scenario, dict(case.overrides)))
    late = result.t >= case.rms_from
    rms = np.sqrt(np.mean(result.e[late] ** 2, axis=0)) if late.any() else np.full(3, np.nan)
    ticks = result.stats.get("n_ticks", 1)
    sat = result.stats.get("time_saturated", [0.0, 0.0, 0.0])
    return {
        "status": result.status.value,
        "rms": rms.tolist(),
        "clipped": result.stats.get("n_clipped", 0) / max(ticks, 1),
        "saturated_s": [float(s) for s in sat],
        "t_end": float(result.t[-1]),
    }


def _cases(quick: bool) -> list[Case]:
    gains = (-1.5, -10.0) if quick else (-1.5, -3.0, -10.0, -100.0, -1e4, -3e6)
    t_final, rms_from = (4.0, 2.0) if quick else (60.0, 20.0)
    base = (("simulation.loop", "sampled"), ("controller.rate", 10.0),
            ("simulation.t_final", t_final), ("simulation.output_dt", 0.1))
    cases = []
    for sigma in ((0.0, 0.5) if quick else (0.0, 0.05, 0.5)):
        for k2 in gains:
            sens = (("gnss.noise_std", sigma), ("compass.noise_std",
                    COMPASS_HALF_DEG if sigma else 0.0), ("gnss.seed", 1), ("compass.seed", 2))
            cases.append(Case(f"noise {sigma:g} m", "paper-fig1",
                              base + sens + (("controller.k2", k2),), rms_from))
    for mag in ((2e6,) if quick else (2e5, 2e6, 2e7)):
        for k2 in gains:
            dist = (("disturbance.magnitude", [mag, mag, 10 * mag]),
                    ("disturbance.hold", 0.1), ("disturbance.seed", 1))
            cases.append(Case(f"force {mag:g} N", "paper-fig1",
                              base + dist + (("controller.k2", k2),), rms_from))
    calm = (("current.type", "none"), ("wind.mean_speed", 0.0), ("waves.hs", 0.0),
            ("gnss.noise_std", 0.0), ("compass.noise_std", 0.0),
            ("simulation.t_final", 2 * t_final))
    variants = {
        "no limits": (("actuators.limit", math.inf), ("actuators.rate_limit", math.inf),
                      ("actuators.time_constant", 0.0)),
        "thrust limits": (),
        "model error": (("actuators.limit", math.inf), ("actuators.rate_limit", math.inf),
                        ("actuators.time_constant", 0.0), ("model_error.m_scale", 1.3),
                        ("model_error.d_scale", 0.7)),
        "limits + model error": (("model_error.m_scale", 1.3), ("model_error.d_scale", 0.7)),
        "full sea state, 0.5 m GNSS": (("simulation.t_final", 2 * t_final),),
    }
    for label, extra in variants.items():
        for k2 in gains:
            over = (calm if "sea state" not in label else ()) + extra + (("controller.k2", k2),)
            cases.append(Case(f"monohull: {label}", "realistic-monohull", over, 2 * rms_from))
    return cases


def sweep(quick: bool = False, workers: int | None = None) -> list[tuple[Case, dict]]:
    """Run every case, in parallel over ``workers`` processes (default: all cores)."""
    cases = _cases(quick)
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        return [(c, run_case(c)) for c in cases]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(zip(cases, pool.map(run_case, cases), strict=True))


INTRO = """# Robustness: what k2 works on a real ship

This page is generated: `shiptrack robustness --out docs/robustness.md` (a few minutes
on two cores; every run is seeded, so it is reproducible).  See
[realism.md](realism.md) for the sensor, actuator and sea models and
[scenarios.md](scenarios.md) for the keys.

All runs use the sampled-data output-feedback loop at 10 Hz (the controller sees only
sampled, possibly noisy GNSS position and compass heading).  Tracking RMS errors are
of the true pose.  "ticks clipped" is the share of controller ticks at which the filter
variable `theta = Atan f` had to be held off its singularity `|theta_i| = pi/2`
(`controller.singular_policy = "clip"`); with `"stop"` each of those runs would end as
`filter_singular` at the first such tick.

SUMMARY

## Tables
"""


def _fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else (f"{x:.3g}" if x >= 1e-3 else f"{x:.1e}")


def render(results: list[tuple[Case, dict]], command: str, wall: float) -> str:
    """Markdown tables, one per sweep, rows = k2."""
    tables: dict[str, list[tuple[Case, dict]]] = {}
    for case, res in results:
        tables.setdefault(case.table, []).append((case, res))
    lines = [f"Generated by `{command}` in {wall:.0f} s. Every row is one seeded run: "
             "`shiptrack run SCENARIO --set ...` with the overrides listed reproduces it.", ""]
    for title, rows in tables.items():
        lines += [f"#### {title}", "",
                  "| k2 | status | RMS e_x (m) | RMS e_y (m) | RMS e_psi (rad) | "
                  "ticks clipped | saturated u/v/r (s) |",
                  "|---|---|---|---|---|---|---|"]
        for case, res in rows:
            k2 = dict(case.overrides)["controller.k2"]
            rms = res["rms"]
            sat = "/".join(f"{s:.0f}" for s in res["saturated_s"])
            status = res["status"]
            if status != "ok":
                status = f"**{status}** at {res['t_end']:.3g} s"
            lines.append(f"| {k2:g} | {status} | {_fmt(rms[0])} | {_fmt(rms[1])} | "
                         f"{_fmt(rms[2])} | {100 * res['clipped']:.1f} % | {sat} |")
        first = rows[0][0]
        shown = [f"{k}={v}" for k, v in first.overrides if k != "controller.k2"]
        lines += ["", f"Scenario `{first.scenario}` with " + ", ".join(f"`{s}`" for s in shown)
                  + f"; RMS over t >= {first.rms_from:g} s.", ""]
    return "\n".join(lines)


def main_robustness(quick: bool, out: str | None, workers: int | None = None) -> str:
    """Run the sweeps, print the tables, and write them to ``out`` if given."""
    start = time.perf_counter()
    results = sweep(quick, workers)
    command = "shiptrack robustness" + (" --quick" if quick else "")
    text = render(results, command, time.perf_counter() - start)
    if not quick:
        text = INTRO + "\n" + text
    print(text)
    if out:
        with open(out, "w") as fh:
            fh.write(text + "\n")
    return text
