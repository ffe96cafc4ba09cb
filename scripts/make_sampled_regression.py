"""Store the readable sampled loop's outputs as regression data (issue 8).

Run once, at the commit *before* the loop was rebuilt from blocks (c4bedbf or
its parent cc3101f; the loop code is the same)::

    git worktree add /tmp/before cc3101f
    PYTHONPATH=/tmp/before/src python scripts/make_sampled_regression.py

It writes ``tests/data/sampled_regression.npz``: for each case of
:data:`CASES` (a built-in scenario plus ``--set`` overrides), the per-tick
arrays of ``SampledResult`` and the run's status.  ``tests/test_regression.py``
checks that every engine still reproduces them.  The file records the commit
it was made at, so that a later regeneration cannot pass silently.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from shiptrack import load_scenario, simulate

#: name -> (built-in scenario, overrides).  Built-ins in full, plus variants that
#: exercise every sampled block: latency, dropouts, bias, random walk, sensor rates
#: other than the controller's, hold and stop policies, the explicit gain form,
#: a Gauss-Markov current, the paper's random force, and model error.
CASES: dict[str, tuple[str, list[str]]] = {
    "realistic-monohull": ("realistic-monohull", []),
    "realistic-cybership2": ("realistic-cybership2", []),
    "monohull-sensor-faults": ("realistic-monohull", [
        "simulation.t_final=40.0", "gnss.latency=0.25", "gnss.dropout=0.2",
        "gnss.bias=0.3", "gnss.random_walk=0.01", "gnss.rate=5.0",
        "compass.latency=0.1", "compass.dropout=0.1", "compass.random_walk=0.001",
        "compass.rate=20.0",
    ]),
    "cybership2-hold-gauss-markov": ("realistic-cybership2", [
        "simulation.t_final=40.0", 'controller.dropout_policy="hold"', "controller.rate=20.0",
        "gnss.dropout=0.3", 'current.type="gauss-markov"', "current.speed=0.05",
        "current.speed_std=0.02", "current.time_constant=20.0", "current.seed=7",
    ]),
    "monohull-model-error": ("realistic-monohull", [
        "simulation.t_final=40.0", "model_error.m_scale=1.3", "model_error.d_scale=0.7",
        "model_error.rel_std=0.1", "model_error.seed=5", "wind.gusts=false",
    ]),
    # The paper's random force at a gain whose sampled loop is not chaotic.  (At the
    # paper's k2 = -5e6 and 20 Hz the sampled loop amplifies a 1e-7 m perturbation to
    # 0.5 m within 10 s -- rtol 1e-8 against 1e-11 -- so no engine can be compared
    # with stored outputs there; tests/test_compiled_sampled.py checks it statistically.)
    "fig2-sampled": ("paper-fig2", [
        'simulation.loop="sampled"', "simulation.t_final=20.0", "controller.k2=-10.0",
    ]),
    "monohull-explicit": ("realistic-monohull", [
        "simulation.t_final=20.0", 'controller.gain_form="explicit"',
    ]),
    "monohull-stop": ("realistic-monohull", [
        "simulation.t_final=20.0", "controller.k2=-10.0", 'controller.singular_policy="stop"',
    ]),
}

FIELDS = ("t", "eta", "nu", "eta_d", "e", "position_measured", "heading_measured",
          "eta_used", "theta", "tau_command", "tau_applied", "tau_env", "current",
          "saturated")


def main(out: str = "tests/data/sampled_regression.npz") -> None:
    import shiptrack

    src = Path(shiptrack.__file__).resolve().parents[2]
    commit = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, object] = {"commit": commit, "cases": {}}
    for name, (base, overrides) in CASES.items():
        res = simulate(load_scenario(base, overrides))
        for f in FIELDS:
            arrays[f"{name}/{f}"] = np.asarray(getattr(res, f))
        meta["cases"][name] = {  # type: ignore[index]
            "base": base, "overrides": overrides, "status": res.status.value,
            "message": res.message, "nfev": int(res.stats["nfev"]),
            "n_clipped": int(res.stats["n_clipped"]),
            "wall_time_s": res.wall_time,
        }
        print(f"{name}: {res.status.value}, {res.t.size} ticks, {res.wall_time:.1f} s",
              file=sys.stderr)
    arrays["meta"] = np.array(json.dumps(meta))
    tmp = Path(out).with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
