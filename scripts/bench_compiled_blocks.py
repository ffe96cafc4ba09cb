"""Benchmark of the compiled blocks' one mechanism (issue 19): compile times and run times.

Run from the repository root (never as a timed test)::

    python scripts/bench_compiled_blocks.py [--base-src DIR --base-cache DIR]

It measures, each in fresh processes so that compile and load times are real:

* ``cold``: the first ``shiptrack run realistic-monohull`` from an empty
  ``NUMBA_CACHE_DIR`` (compile included; target <= 30 s), then the same run warm;
* ``plugin``: the extra time of the first run with the example plugin controller
  (``controller.type = "my-pd"``) on that cache: its kernel and its driver compiled
  (target <= 15 s), against its warm run;
* ``per_run`` (one process, warm): seconds per run of the plugin's compiled PD, the
  built-in compiled PD (``pd-fullstate``) and the plugin's readable form on
  ``realistic-monohull`` (targets: <= 1.5x the built-in, >= 50x faster than readable),
  and of ``realistic-monohull`` and ``realistic-cybership2`` (the atan law);
* ``agreement``: the plugin's readable and compiled positions over the first 60 s
  (target <= 1e-6 m);
* with ``--base-src`` (a checkout of the engine before the move, and a warm cache of
  it): the same per-run times of the two realistic scenarios on that engine, in
  alternating processes on this machine (target: new <= 1.1x old).

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

PER_RUN = r"""
import json, sys, time
import numpy as np
from shiptrack import load_scenario, simulate
cases = json.loads(sys.argv[1])
reps = int(sys.argv[2])
out = {}
for name, (base, over) in cases.items():
    sc = load_scenario(base, over)
    res = simulate(sc)  # load or compile
    assert res.stats["engine"] in ("compiled", "readable"), res.stats["engine"]
    times = []
    for _ in range(reps if res.stats["engine"] == "compiled" else 1):
        t0 = time.perf_counter()
        res = simulate(sc)
        times.append(time.perf_counter() - t0)
    out[name] = {"engine": res.stats["engine"], "median_s": float(np.median(times)),
                 "min_s": float(np.min(times)), "reps": len(times)}
print(json.dumps(out))
"""

AGREE = r"""
import json
import numpy as np
from shiptrack import load_scenario, simulate
over = {"controller.type": "my-pd", "simulation.t_final": 60.0}
fast = simulate(load_scenario("realistic-monohull", {**over, "simulation.engine": "fast"}))
slow = simulate(load_scenario("realistic-monohull", {**over, "simulation.engine": "reference"}))
assert fast.stats["engine"] == "compiled" and slow.stats["engine"] == "readable"
gap = float(np.abs(fast.eta[:, :2] - slow.eta[:, :2]).max())
print(json.dumps({"position_gap_m": gap, "heading_gap_rad":
                  float(np.abs(fast.eta[:, 2] - slow.eta[:, 2]).max())}))
"""


def _env(src: str | None, cache: str) -> dict[str, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    if src:
        env["PYTHONPATH"] = src
    return env


def _run(cmd: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:6])}... exited {out.returncode}:\n"
                           f"{out.stdout[-2000:]}\n{out.stderr[-4000:]}")
    return out


def _timed(cmd: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    _run(cmd, env)
    return time.perf_counter() - start


def _json(cmd: list[str], env: dict[str, str]) -> dict:
    return json.loads(_run(cmd, env).stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--src", default=None, help="PYTHONPATH of the engine to measure")
    parser.add_argument("--base-src", default=None, help="PYTHONPATH of the engine before")
    parser.add_argument("--base-cache", default=None, help="a warm NUMBA_CACHE_DIR of it")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=2, help="alternations new/old")
    parser.add_argument("--only", default="cold,plugin,per_run,agreement,base")
    args = parser.parse_args(argv)
    only = set(args.only.split(","))
    py = sys.executable
    report: dict[str, object] = {"python": sys.version.split()[0], "cpus": os.cpu_count()}
    cache = tempfile.mkdtemp(prefix="shiptrack-bench19-")
    env = _env(args.src, cache)
    with tempfile.TemporaryDirectory() as out:
        run = [py, "-m", "shiptrack", "run", "realistic-monohull", "--no-figures", "-q",
               "--force", "--out", out]
        if "cold" in only or "plugin" in only:
            cold = _timed(run, env)
            warm = _timed(run, env)
            report["cold"] = {"first_run_s": cold, "warm_run_s": warm, "target_s": 30.0}
        if "plugin" in only:
            plug = [*run, "--set", 'controller.type="my-pd"']
            first = _timed(plug, env)
            again = _timed(plug, env)
            report["plugin"] = {"first_run_s": first, "warm_run_s": again,
                                "extra_compile_s": first - again, "target_s": 15.0}
    cases = {
        "plugin-compiled": ["realistic-monohull", {"controller.type": "my-pd"}],
        "pd-fullstate-compiled": ["realistic-monohull", {"controller.type": "pd",
                                                         "controller.tuning": "bandwidth"}],
        "plugin-readable": ["realistic-monohull", {"controller.type": "my-pd",
                                                   "simulation.engine": "reference"}],
    }
    scen = {"realistic-monohull": ["realistic-monohull", {}],
            "realistic-cybership2": ["realistic-cybership2", {}]}
    if "per_run" in only:
        got = _json([py, "-c", PER_RUN, json.dumps(cases), str(args.reps)], env)
        c, b, r = (got[k]["median_s"] for k in cases)
        report["per_run"] = {**got, "plugin_vs_builtin": c / b, "readable_vs_plugin": r / c,
                             "targets": {"plugin_vs_builtin": "<= 1.5",
                                         "readable_vs_plugin": ">= 50"}}
    if "agreement" in only:
        report["agreement"] = {**_json([py, "-c", AGREE], env), "target_m": 1e-6}
    if "base" in only and args.base_src and args.base_cache:
        new_env, old_env = env, _env(args.base_src, args.base_cache)
        rows: dict[str, dict[str, list[float]]] = {k: {"new": [], "old": []} for k in scen}
        for _ in range(args.rounds):
            for label, e in (("new", new_env), ("old", old_env)):
                got = _json([py, "-c", PER_RUN, json.dumps(scen), str(args.reps)], e)
                for k in scen:
                    assert got[k]["engine"] == "compiled"
                    rows[k][label].append(got[k]["median_s"])
        report["new_vs_old"] = {k: {"new_s": min(v["new"]), "old_s": min(v["old"]),
                                    "ratio": min(v["new"]) / min(v["old"])}
                                for k, v in rows.items()}
        report["new_vs_old"]["target"] = "<= 1.1"
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
