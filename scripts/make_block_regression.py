"""Store built-in controller/observer runs as regression data before the compiled
blocks move to one mechanism (issue 19).

Run once, at the commit *before* the compiled sampled loop takes its controller and
observer kernels from the blocks' ``compiled()`` forms::

    PYTHONPATH=src python scripts/make_block_regression.py

For each case of :data:`CASES` (a controller of ``shiptrack compare``, by its
scenario overrides, on one of the two scenario files copied into ``tests/data/``,
so that later edits of the built-in scenarios do not move it) it runs the first
:data:`T_FINAL` seconds on the readable and on the compiled sampled loop and
stores, every :data:`DECIMATE`-th tick, the pose, the body velocity and the
command of each.  ``tests/test_block_regression.py`` reproduces them: within
1e-9 m on the readable loop and 1e-7 m on the compiled one.  The file records the
commit it was made at, so that a regeneration cannot pass silently.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from shiptrack import load_scenario, simulate

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
#: Seconds of each run, and the ticks kept (every DECIMATE-th, the last one included).
T_FINAL = 60.0
DECIMATE = 10
#: The scenario files (copies of the built-ins at the commit the data was made at).
SCENARIOS = ("realistic-monohull", "realistic-cybership2")
#: ``shiptrack compare`` names and their overrides (``shiptrack.studies.compare.CONTROLLERS``
#: at that commit): every built-in compiled controller and observer.
CONTROLLERS: dict[str, dict[str, object]] = {
    "atan-output": {},
    "pd-fullstate": {"controller.type": "pd", "controller.tuning": "bandwidth"},
    "pid-fullstate": {"controller.type": "pid", "controller.tuning": "bandwidth"},
    "backstepping-fullstate": {"controller.type": "backstepping",
                               "controller.tuning": "bandwidth"},
    "passive-pd": {"controller.type": "pd", "controller.tuning": "bandwidth",
                   "observer.type": "passive"},
    "ekf-pd": {"controller.type": "pd", "controller.tuning": "bandwidth",
               "observer.type": "ekf"},
    "highgain-pd": {"controller.type": "pd", "controller.tuning": "bandwidth",
                    "observer.type": "high-gain"},
    "passive-backstepping": {"controller.type": "backstepping",
                             "controller.tuning": "bandwidth", "observer.type": "passive"},
}
ENGINES = {"readable": "reference", "compiled": "fast"}
FIELDS = ("eta", "nu", "tau_command")


def overrides(name: str, engine: str) -> list[str]:
    """The ``--set`` overrides of controller ``name`` on ``engine`` (``"reference"``/``"fast"``)."""
    out = [f"{k}={json.dumps(v)}" for k, v in CONTROLLERS[name].items()]
    return out + [f"simulation.t_final={T_FINAL}", f"simulation.engine={json.dumps(engine)}"]


def scenario_file(base: str) -> Path:
    return DATA / f"blocks19-{base}.toml"


def keep(n: int) -> np.ndarray:
    """Indices of the kept ticks of a run of ``n`` ticks."""
    idx = np.arange(0, n, DECIMATE)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def main(out: str = str(DATA / "block_regression.npz")) -> None:
    src = Path(__file__).resolve().parents[1]
    commit = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, object] = {"commit": commit, "t_final": T_FINAL, "decimate": DECIMATE,
                               "cases": {}}
    for base in SCENARIOS:
        for name in CONTROLLERS:
            for label, engine in ENGINES.items():
                case = f"{base}/{name}/{label}"
                res = simulate(load_scenario(scenario_file(base), overrides(name, engine)))
                assert res.stats["engine"] == ("compiled" if engine == "fast" else "readable"), \
                    res.stats["engine"]
                idx = keep(res.t.size)
                arrays[f"{case}/t"] = res.t[idx]
                for f in FIELDS:
                    arrays[f"{case}/{f}"] = np.asarray(getattr(res, f))[idx]
                meta["cases"][case] = {  # type: ignore[index]
                    "scenario": base, "controller": name, "engine": engine,
                    "status": res.status.value, "message": res.message,
                    "n_ticks": int(res.t.size), "nfev": int(res.stats["nfev"]),
                }
                print(f"{case}: {res.status.value}, {res.t.size} ticks, "
                      f"{res.wall_time:.1f} s", file=sys.stderr, flush=True)
    arrays["meta"] = np.array(json.dumps(meta))
    tmp = Path(out).with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
