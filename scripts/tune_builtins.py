"""Regenerate the stored tuned gains, ``src/shiptrack/tuned/<scenario>.json`` (issue 18).

    .venv/bin/python scripts/tune_builtins.py                 # every row of PLAN
    .venv/bin/python scripts/tune_builtins.py paper-fig1      # one scenario
    .venv/bin/python scripts/tune_builtins.py realistic-monohull --controllers pd-fullstate

Runs :func:`shiptrack.studies.tune.tune` for each built-in scenario and controller of
:data:`PLAN` with the options stated there (a scenario without randomness runs once per
point whatever the seeds say), and merges each entry (the gains, the command, seeds and
cost that produced them, the held-out evidence, the tuning path) into the scenario's
file, with the scenario's fingerprint (:func:`shiptrack.io.tuned.fingerprint`).  The
runs are deterministic, so a rerun writes the same gains; ``tests/test_tune.py``
re-checks one row.  NMPC (``--nmpc``, :data:`NMPC_PLAN`) runs about 60 s per 200 s
in the readable loop, so it is tuned in a reduced form on realistic-monohull only
(docs/tuning.md says what that leaves).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from shiptrack.io.scenario import load_scenario
from shiptrack.io.tuned import FORMAT, fingerprint
from shiptrack.studies.tune import TuneOptions, stored_entry, tune, write_stored_markdown

OUT = Path(__file__).resolve().parents[1] / "src" / "shiptrack" / "tuned"
DOC = Path(__file__).resolve().parents[1] / "docs" / "tuning.md"  # its stored-gains tables
_SAMPLED = ("atan-output", "pd-fullstate", "pid-fullstate", "backstepping-fullstate",
            "passive-pd", "ekf-pd", "passive-backstepping", "highgain-pd")
_CONTINUOUS = ("atan-output", "pd-fullstate", "pid-fullstate", "backstepping-fullstate")
#: (controllers, options) per built-in scenario.  The sampled scenarios run on the
#: compiled engine (about 0.1-0.2 s a run); paper-fig1 is deterministic (one run per
#: point, about 1 s), so it affords 32 Sobol points and 3 refinement passes: its
#: peak-force budget is a constraint, and its coupled axes (the 0.5 rad initial heading
#: error turns surge and yaw demands into sway force) need points off the rule's ratios.
#: paper-fig2's full-state baselines run on the readable continuous loop, about 10 s of
#: CPU a run with its 0.1 s held random force: 2 seeds, a grid of 4, 8 Sobol points and
#: one refinement step (some 8 minutes per controller).
PLAN = {
    "realistic-monohull": (_SAMPLED, TuneOptions(4, 8, 6, 4)),
    "realistic-cybership2": (_SAMPLED, TuneOptions(4, 8, 6, 4)),
    "paper-fig1": (_CONTINUOUS, TuneOptions(1, 1, 6, 6, passes=3, samples=32)),
    "paper-fig2": (_CONTINUOUS, TuneOptions(2, 2, 4, 1, samples=8)),
}

#: NMPC in the reduced form of docs/tuning.md (one factor on nmpc.error_scale, 1 tuning
#: seed over a 100 s horizon, a grid of 3, no Sobol points, no refinement, 2 held-out
#: seeds of 200 s): about 7 minutes of CPU per row on the readable loop,
#: realistic-monohull only.
NMPC_PLAN = {"realistic-monohull": (("nmpc-fullstate", "ekf-nmpc"),
                                    TuneOptions(1, 2, 3, 0, 100.0, samples=0))}


def _write(name: str, entries: dict) -> Path:
    path = OUT / f"{name}.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    fp = fingerprint(load_scenario(name).config)
    if data.get("fingerprint") != fp:
        data = {}
    controllers = {**data.get("controllers", {}), **entries}
    data = {"format": FORMAT, "scenario": name, "fingerprint": fp,
            "generated_by": "scripts/tune_builtins.py",
            "controllers": dict(sorted(controllers.items()))}
    OUT.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)  # atomic: an interrupted regeneration leaves the old file whole
    return path


def main() -> None:
    from shiptrack.studies.design import _json_safe

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=list(PLAN))
    ap.add_argument("--controllers", default=None, help="comma-separated subset")
    ap.add_argument("--nmpc", action="store_true", help="also NMPC_PLAN (minutes per row)")
    args = ap.parse_args()
    for name in args.scenarios:
        names, opt = PLAN[name]
        todo = [(n, opt) for n in names]
        if args.nmpc and name in NMPC_PLAN:
            todo += [(n, NMPC_PLAN[name][1]) for n in NMPC_PLAN[name][0]]
        if args.controllers:
            todo = [(n, o) for n, o in todo if n in args.controllers.split(",")]
        for n, opt in todo:
            t0 = time.perf_counter()
            d = tune(name, n, {}, None, opt)
            entry = _json_safe(stored_entry(d))
            path = _write(name, {n: entry})
            write_stored_markdown(DOC)
            print(f"{name:22s} {n:24s} {json.dumps(d['gains'])} held-out cost "
                  f"{d['held_out']['tuned']['cost']['mean']:.4g} vs rule "
                  f"{d['held_out']['rule']['cost']['mean']:.4g}: {d['verdict']} "
                  f"({time.perf_counter() - t0:.0f} s) -> {path.name}", flush=True)


if __name__ == "__main__":
    main()
