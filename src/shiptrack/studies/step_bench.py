"""``shiptrack bench --only step``: latency of one real-time step (:mod:`shiptrack.sim.realtime`).

:func:`run_step_bench` builds the step of three pairs on ``realistic-cybership2``
and times :meth:`~shiptrack.sim.realtime.ReadableStep.step` (and
:meth:`~shiptrack.sim.realtime.CompiledStep.step` where the pair has compiled
forms) called from Python, one call at a time, with ``time.perf_counter_ns``:

* ``atan + filter``: the paper's output-feedback law (eqs 16, 25), compiled and readable;
* ``EKF + PD``: the PD baseline on the extended Kalman filter's estimate, compiled
  and readable;
* ``EKF + NMPC``: the NMPC law on the EKF's estimate, readable only (CasADi; needs
  the ``mpc`` extra, else left out with the reason).

The live source is synthetic and the same for every pair: at tick ``t_n = n h`` the
reference pose plus seeded Gaussian noise of the scenario's GNSS and compass
standard deviations.  The first :data:`WARMUP` steps are left out of the
percentiles (the first NMPC step builds its program).  Each pair and engine is timed
in :data:`ROUNDS` rounds (from the blocks' first states each time; NMPC once) and the
round with the lowest p50 gives the figures (all rounds are in ``rows[i]["rounds"]``):
on a shared machine a round that another job disturbed shifts the whole distribution.
The figures depend on the machine and its load.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["run_step_bench", "format_step", "PAIRS", "TARGET_P99_US", "WARMUP", "ROUNDS"]

#: Issue 22's target: p99 of a compiled step under 5 us (atan + filter, EKF + PD).
TARGET_P99_US = 5.0
#: Steps left out of the percentiles.
WARMUP = 20
#: Rounds of timing per pair and engine; the figures are those of the round with the
#: lowest p50 (the one the machine's other jobs disturbed least: ``timeit``'s rule).
ROUNDS = 5
#: ``label: (overrides of realistic-cybership2, engines)``.
PAIRS: dict[str, tuple[dict[str, Any], tuple[str, ...]]] = {
    "atan + filter": ({}, ("compiled", "readable")),
    "EKF + PD": ({"controller.type": "pd", "observer.type": "ekf"}, ("compiled", "readable")),
    "EKF + NMPC": ({"controller.type": "nmpc", "observer.type": "ekf", "nmpc.horizon": 20},
                   ("readable",)),
}
SCENARIO = "realistic-cybership2"


def _source(scenario: Any, n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Tick times and measurements ``[x, y, psi, nan]``: the reference plus seeded noise."""
    setup = scenario.sampled
    h = float(setup.controller.period)
    rng = np.random.default_rng(seed)
    gnss, compass = setup.sensors.gnss, setup.sensors.compass
    sd_pos = np.broadcast_to(np.asarray(0.0 if gnss is None else gnss.noise_std, float), (2,))
    sd_hdg = float(np.ravel(0.0 if compass is None else compass.noise_std)[0])
    t = np.arange(n) * h
    meas = np.full((n, 4), math.nan)
    for i, ti in enumerate(t):
        eta_d = scenario.reference.evaluate(ti)[0]
        meas[i, :2] = eta_d[:2] + sd_pos * rng.standard_normal(2)
        meas[i, 2] = math.remainder(eta_d[2] + sd_hdg * rng.standard_normal(), 2 * math.pi)
    return t, meas


def _time_steps(stepper: Any, t: np.ndarray, meas: np.ndarray) -> np.ndarray:
    """Nanoseconds of each ``stepper.step`` call (the timer wraps the call only)."""
    rows = [list(m) for m in meas]  # the source's samples, built before the clock runs
    out = np.empty(t.size)
    clock = time.perf_counter_ns
    step = stepper.step
    for i in range(t.size):
        ti, row = float(t[i]), rows[i]
        a = clock()
        step(ti, row)
        out[i] = clock() - a
    return out


def _summary(ns: np.ndarray) -> dict[str, float]:
    us = ns[WARMUP:] / 1e3
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(np.max(us)), "steps": int(us.size)}


def run_step_bench(*, quick: bool = False, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Time the real-time step of :data:`PAIRS`; returns rows, targets and a table.

    Parameters
    ----------
    quick : bool
        Fewer steps (for tests): 300 per compiled or readable pair, 30 for NMPC
        (else 20 000, 1 000 and 300), per round.
    log : callable
        Where progress goes.

    Returns
    -------
    dict
        ``rows`` (``pair``, ``engine``, ``p50_us``, ``p99_us``, ``max_us``,
        ``steps``, or ``skipped`` with the reason), ``targets`` (``{name: bool}``:
        compiled p99 under :data:`TARGET_P99_US`), ``table`` (markdown).
    """
    from shiptrack.io.scenario import load_scenario
    from shiptrack.sim.realtime import realtime_step

    n_for = ({"compiled": 300, "readable": 300, "nmpc": 30} if quick
             else {"compiled": 20_000, "readable": 1_000, "nmpc": 300})
    rows: list[dict[str, Any]] = []
    for label, (overrides, engines) in PAIRS.items():
        try:
            scenario = load_scenario(SCENARIO, overrides)
        except Exception as exc:  # e.g. NMPC without CasADi (the mpc extra)
            rows.append({"pair": label, "engine": engines[0], "skipped": str(exc)})
            continue
        for engine in engines:
            n = n_for["nmpc" if "NMPC" in label else engine] + WARMUP
            t, meas = _source(scenario, n)
            start = time.perf_counter()
            stepper = realtime_step(scenario, engine=engine)
            build = time.perf_counter() - start
            rounds = []
            for _ in range(1 if "NMPC" in label else ROUNDS):
                stepper.reset()
                rounds.append(_summary(_time_steps(stepper, t, meas)))
            best = min(rounds, key=lambda r: r["p50_us"])
            row = {"pair": label, "engine": engine, "build_s": build, **best,
                   "rounds": rounds}
            rows.append(row)
            log(f"step {label} ({engine}): p50 {row['p50_us']:.2f} us, "
                f"p99 {row['p99_us']:.2f} us over {row['steps']} steps")
    targets = {f"step p99 < {TARGET_P99_US:g} us ({r['pair']}, compiled)":
               r["p99_us"] < TARGET_P99_US
               for r in rows if r.get("engine") == "compiled" and "p99_us" in r}
    res = {"scenario": SCENARIO, "rows": rows, "targets": targets, "warmup": WARMUP}
    res["table"] = format_step(res)
    return res


def format_step(res: dict[str, Any]) -> str:
    """The markdown table of :func:`run_step_bench`'s rows."""
    lines = ["| pair | engine | p50 (us) | p99 (us) | max (us) | steps |",
             "|---|---|---:|---:|---:|---:|"]
    for r in res["rows"]:
        if "skipped" in r:
            lines.append(f"| {r['pair']} | {r['engine']} | skipped: {r['skipped']} | | | |")
            continue
        lines.append(f"| {r['pair']} | {r['engine']} | {r['p50_us']:.2f} | {r['p99_us']:.2f} "
                     f"| {r['max_us']:.1f} | {r['steps']} |")
    return "\n".join(lines)
