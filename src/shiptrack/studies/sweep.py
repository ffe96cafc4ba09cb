"""Parameter sweeps: a TOML spec expanded into runs, run in chunks, stored without loss (issue 11).

A sweep spec (``docs/sweeps.md``) names a base scenario, a ``[grid]`` of
scenario keys (a Cartesian product), ``[random]`` samples of keys drawn from
distributions, and a number of ``seeds`` per point.  :func:`expand` turns it
into runs; a run's identity is ``(point, seed index)`` and its id is
``point * seeds + seed index``.  Every seed key of the base's random blocks
(``gnss.seed``, ``waves.seed``, ... :data:`shiptrack.sim.compiled.batch.SAMPLED_SEED_KEYS`,
or ``disturbance.seed`` of the continuous loop) is derived per seed index with
:func:`shiptrack.seeds.derive_key_seeds`, so every run is a plain set of
overrides that ``shiptrack run BASE --set KEY=VALUE ...`` repeats alone.

:func:`run` validates every point through
:func:`shiptrack.io.scenario.load_scenario` before anything runs, writes the
manifest (the expanded spec and its hash) atomically, then runs the missing
chunks, through local worker processes or a Dask cluster, each chunk as one
compiled batch (:func:`shiptrack.sim.compiled.batch.simulate_batch`).  Each
finished chunk is committed as one Parquet part with
:func:`shiptrack.atomic.atomic_write` (temporary name, fsync, rename), so a
sweep killed at any point (``kill -9`` included) and restarted with
``resume=True`` runs only the chunks that have no part.  :func:`load` reads the
parts back as one pandas DataFrame, one row per run.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import hashlib
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.atomic import atomic_write
from shiptrack.io.schema import KEYS, ScenarioError, did_you_mean, is_param_key, show
from shiptrack.progress import bar

__all__ = [
    "Sweep", "Run", "expand", "read_spec", "run", "load", "load_timeseries",
    "rerun_command", "DISTRIBUTIONS", "FORMAT",
]

log = logging.getLogger("shiptrack.sweep")

#: The manifest's format tag.
FORMAT = "shiptrack-sweep/1"
MANIFEST = "manifest.json"
PARTS = "parts"
TIMESERIES = "timeseries"
#: Top-level keys of a spec.
SPEC_KEYS = ("base", "seeds", "seed", "grid", "random", "set", "metrics", "timeseries", "chunk")
#: Each distribution of ``[random]`` and its parameters.
DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "log-uniform": ("low", "high"),
    "choice": ("values",),
}
#: Status of a run whose chunk raised (the message says why); the others are
#: :class:`shiptrack.sim.result.Status` values.
STATUS_ERROR = "error"
@dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Attributes
    ----------
    run_id : int
        ``point * seeds + seed_index``.
    point, seed_index : int
        Its grid/random point and its seed index.
    overrides : dict
        Every key it sets on the base: the fixed ``[set]`` keys, the point's
        values and the derived seeds.
    """

    run_id: int
    point: int
    seed_index: int
    overrides: dict[str, Any]


@dataclass(frozen=True)
class Sweep:
    """An expanded sweep spec.

    Attributes
    ----------
    base : str
        A built-in scenario name, or the absolute path of a scenario file.
    base_sha256 : str
        Hash of the base's TOML text.
    fixed : dict
        ``[set]``: keys set on every run.
    varied : list of str
        The ``[grid]`` keys, then the ``[random]`` keys, in spec order.
    sections : dict of str to str
        Which section (``grid`` or ``random``) each varied key comes from.
    points : list of list
        The values of the varied keys at each point.
    seeds : int
        Seed indices per point.
    seed : int
        The sweep seed the per-run seeds derive from.
    seed_keys : list of list of str
        The derived seed keys of each point (the base's random blocks, less the
        keys the spec sets).
    metrics : list of str
        Metric base names kept (:data:`shiptrack.sim.metrics.METRICS`).
    timeseries : bool
        Whether per-run time series are written (NetCDF).
    chunk : int
        Runs per chunk (one Parquet part each).
    spec : dict
        The spec as given (normalised: dotted keys).
    """

    base: str
    base_sha256: str
    fixed: dict[str, Any]
    varied: list[str]
    sections: dict[str, str]
    points: list[list[Any]]
    seeds: int
    seed: int
    seed_keys: list[list[str]]
    metrics: list[str]
    timeseries: bool
    chunk: int
    spec: dict[str, Any] = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        """Number of runs: points times seeds."""
        return len(self.points) * self.seeds

    @property
    def n_chunks(self) -> int:
        """Number of chunks (Parquet parts)."""
        return -(-self.n_runs // self.chunk)

    @property
    def all_seed_keys(self) -> list[str]:
        """Every derived seed key of any point, sorted."""
        return sorted({k for keys in self.seed_keys for k in keys})

    def expanded(self) -> dict[str, Any]:
        """Everything that decides the runs, as plain JSON data (hashed into the manifest)."""
        return {
            "base": self.base, "base_sha256": self.base_sha256, "fixed": self.fixed,
            "varied": self.varied, "sections": self.sections, "points": self.points,
            "seeds": self.seeds, "seed": self.seed, "seed_keys": self.seed_keys,
            "metrics": self.metrics, "timeseries": self.timeseries, "chunk": self.chunk,
        }

    @property
    def hash(self) -> str:
        """sha256 of :meth:`expanded` as canonical JSON."""
        text = json.dumps(self.expanded(), sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def derived_seeds(self) -> dict[str, np.ndarray]:
        """Per seed key, the seeds of seed indices ``0 .. seeds-1``."""
        from shiptrack.seeds import derive_key_seeds

        return derive_key_seeds(self.seed, self.seeds, self.all_seed_keys)

    def runs(self, ids: Sequence[int] | None = None) -> list[Run]:
        """The runs (all, or those of ``ids``), in id order."""
        derived = self.derived_seeds()
        out = []
        for rid in range(self.n_runs) if ids is None else sorted(ids):
            point, s = divmod(int(rid), self.seeds)
            over = dict(self.fixed)
            over.update(zip(self.varied, self.points[point], strict=True))
            over.update({k: int(derived[k][s]) for k in self.seed_keys[point]})
            out.append(Run(int(rid), point, s, over))
        return out

    def chunk_ids(self, chunk: int) -> range:
        """The run ids of chunk ``chunk``."""
        return range(chunk * self.chunk, min((chunk + 1) * self.chunk, self.n_runs))


# --------------------------------------------------------------------------- the spec


def _flatten_spec(table: Any, where: str, leaf: Callable[[Any], bool]) -> dict[str, Any]:
    """``{"controller": {"k2": v}}`` and ``{"controller.k2": v}`` alike as dotted keys."""
    if not isinstance(table, dict):
        raise ScenarioError(where, f"expected a table, got {show(table)}")
    out: dict[str, Any] = {}
    for name, value in table.items():
        key = f"{where}.{name}"
        if isinstance(value, dict) and not leaf(value):
            for sub, v in _flatten_spec(value, key, leaf).items():
                out[sub] = v
        else:
            out[key] = value
    return out


def _strip(key: str, section: str) -> str:
    return key[len(section) + 1:]


def _check_scenario_key(key: str, where: str) -> None:
    if key not in KEYS and not is_param_key(key):  # a plugin's params: checked on load
        section = key.split(".", 1)[0]
        same = sorted(k for k in KEYS if k.startswith(section + "."))
        hint = (f"valid keys in [{section}]: {', '.join(same)}" if same else
                f"valid sections: {', '.join(sorted({k.split('.')[0] for k in KEYS}))}")
        raise ScenarioError(where, f"unknown scenario key {key!r}{did_you_mean(key)}; {hint}")


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _draw(key: str, dist: Any, samples: int, seed: int) -> list[Any]:
    """``samples`` values of ``key`` from its distribution (own stream per key name)."""
    where = f"random.{key}"
    if not isinstance(dist, dict) or "distribution" not in dist:
        raise ScenarioError(where, "expected a table with 'distribution' "
                            f"({', '.join(DISTRIBUTIONS)}) and its parameters, got {show(dist)}")
    name = dist["distribution"]
    if name not in DISTRIBUTIONS:
        raise ScenarioError(f"{where}.distribution", f"unknown distribution {show(name)}; "
                            f"valid: {', '.join(DISTRIBUTIONS)}")
    params = {k: v for k, v in dist.items() if k != "distribution"}
    need = DISTRIBUTIONS[name]
    extra = sorted(set(params) - set(need))
    missing = [k for k in need if k not in params]
    if extra or missing:
        what = (f"unknown parameter(s) {', '.join(extra)}" if extra else
                f"missing {', '.join(missing)}")
        raise ScenarioError(where, f"{what}; {name} takes {', '.join(need)}")
    rng = np.random.Generator(np.random.PCG64(
        np.random.SeedSequence(seed, spawn_key=(zlib.crc32(key.encode()),))))
    if name == "choice":
        values = params["values"]
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"{where}.values", f"expected a non-empty list, got {show(values)}")
        return [values[int(i)] for i in rng.integers(0, len(values), samples)]
    for k in need:
        v = params[k]
        if not _is_number(v) or not math.isfinite(v):
            raise ScenarioError(f"{where}.{k}", f"expected a finite number, got {show(v)}")
    if name == "normal":
        if params["std"] < 0:
            raise ScenarioError(f"{where}.std", f"must be >= 0, got {show(params['std'])}")
        return [float(x) for x in rng.normal(params["mean"], params["std"], samples)]
    lo, hi = float(params["low"]), float(params["high"])
    if not lo < hi:
        raise ScenarioError(where, f"needs low < high, got low = {lo:g}, high = {hi:g}")
    if name == "uniform":
        return [float(x) for x in rng.uniform(lo, hi, samples)]
    if lo <= 0:
        raise ScenarioError(f"{where}.low", f"log-uniform needs low > 0, got {lo:g}")
    return [float(x) for x in np.exp(rng.uniform(math.log(lo), math.log(hi), samples))]


def _int_key(spec: dict, key: str, default: int, low: int, where: str | None = None) -> int:
    v = spec.get(key, default)
    if not _is_int(v) or v < low:
        raise ScenarioError(where or key, f"expected an integer >= {low}, got {show(v)}")
    return int(v)


def _resolve_base(base: Any, folder: Path | None) -> tuple[str, str]:
    """``(base, sha256 of its text)``: a built-in name, or an absolute file path."""
    from shiptrack.io.scenario import builtin_names, builtin_text, read_toml_file

    if not isinstance(base, str) or not base:
        raise ScenarioError("base", "expected a built-in scenario name "
                            f"({', '.join(builtin_names())}) or a .toml file, got {show(base)}")
    if base in builtin_names():
        text = builtin_text(base)
    else:
        path = Path(base).expanduser()
        if not path.is_absolute() and folder is not None and (folder / path).exists():
            path = folder / path
        if not path.exists():
            raise ScenarioError("base", f"{show(base)} is neither a built-in "
                                f"({', '.join(builtin_names())}) nor an existing .toml file")
        path = path.resolve()
        text = read_toml_file(path)
        base = str(path)
    return base, hashlib.sha256(text.encode()).hexdigest()


def _default_chunk(n_runs: int) -> int:
    """Runs per chunk: about 32 chunks, 1 to 50 runs each (a function of the spec only)."""
    return max(1, min(50, -(-n_runs // 32)))


def read_spec(source: str | os.PathLike[str] | Mapping[str, Any]) -> tuple[dict, Path | None]:
    """The spec as a dict, and the folder relative base files are found in.

    Parameters
    ----------
    source : str, path or mapping
        A spec file (TOML), or the spec itself as a dict.
    """
    if isinstance(source, Mapping):
        return dict(source), None
    from shiptrack.io.scenario import parse_toml, read_toml_file

    path = Path(source)
    if not path.exists():
        raise ScenarioError("SPEC", f"{show(str(source))}: no such sweep spec file")
    return parse_toml(read_toml_file(path), str(path)), path.resolve().parent


def expand(source: str | os.PathLike[str] | Mapping[str, Any], *, validate: bool = True) -> Sweep:
    """Expand a sweep spec into its points and seeds (deterministic: same spec, same runs).

    Parameters
    ----------
    source : str, path or mapping
        The spec file (``docs/sweeps.md``) or its dict.
    validate : bool
        Load every point's scenario through
        :func:`shiptrack.io.scenario.load_scenario` (every key and value gets the
        usual checks; the derived seeds are integers in ``[0, 2**63)``, valid for
        every seed key) and find the seed keys of its random blocks.

    Raises
    ------
    ScenarioError
        Naming the spec key: an unknown key, an empty grid, a bad distribution,
        a bad value.

    Notes
    -----
    The steps, in the order their errors are raised: the spec's keys and base, the
    ``[set]`` keys (:func:`_fixed_keys`), the ``[grid]`` (:func:`_grid_keys`), the
    ``[random]`` draws (:func:`_random_keys`), each key varied or set once
    (:func:`_sections`), the points (:func:`_points`), the metrics
    (:func:`_metric_names`), and each point's scenario and seed keys
    (:func:`_point_seed_keys`).
    """
    spec, folder = read_spec(source)
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise ScenarioError(unknown[0], f"unknown sweep spec key; valid: {', '.join(SPEC_KEYS)}")
    if "base" not in spec:
        raise ScenarioError("base", "missing: the built-in scenario name or file to sweep")
    base, base_sha = _resolve_base(spec["base"], folder)
    seeds = _int_key(spec, "seeds", 1, 1)
    seed = _int_key(spec, "seed", 0, 0)

    fixed = _fixed_keys(spec)
    grid = _grid_keys(spec)
    rand = _random_keys(spec)
    sections = _sections(grid, rand, fixed)
    varied = list(sections)
    points = _points(grid, rand, seeds)

    metrics = _metric_names(spec)
    timeseries = spec.get("timeseries", False)
    if not isinstance(timeseries, bool):
        raise ScenarioError("timeseries", f"expected true or false, got {show(timeseries)}")
    chunk = _int_key(spec, "chunk", _default_chunk(len(points) * seeds), 1)

    if validate:
        seed_keys = _point_seed_keys(base, fixed, varied, sections, points)
    else:
        seed_keys = [[] for _ in points]
    normal = {k: v for k, v in spec.items()}
    return Sweep(base=base, base_sha256=base_sha, fixed=fixed, varied=varied,
                 sections=sections, points=points, seeds=seeds, seed=seed,
                 seed_keys=seed_keys, metrics=list(metrics), timeseries=timeseries,
                 chunk=chunk, spec=normal)


def _fixed_keys(spec: dict) -> dict[str, Any]:
    """The ``[set]`` table: the scenario keys every run sets, each checked a scenario key."""
    fixed = {_strip(k, "set"): v for k, v in
             _flatten_spec(spec.get("set", {}), "set", lambda v: False).items()}
    for key in fixed:
        _check_scenario_key(key, f"set.{key}")
    return fixed


def _grid_keys(spec: dict) -> dict[str, list]:
    """The ``[grid]`` table: each scenario key with its non-empty list of values."""
    grid: dict[str, list] = {}
    if "grid" in spec:
        flat = _flatten_spec(spec["grid"], "grid", lambda v: False)
        if not flat:
            raise ScenarioError("grid", "empty: give at least one scenario key with a list of "
                                "values, or leave [grid] out")
        for where, values in flat.items():
            key = _strip(where, "grid")
            _check_scenario_key(key, where)
            if not isinstance(values, list):
                raise ScenarioError(where, f"expected a list of values, got {show(values)}")
            if not values:
                raise ScenarioError(where, "empty list of values")
            grid[key] = values
    return grid


def _random_keys(spec: dict) -> dict[str, list]:
    """The ``[random]`` table: each scenario key with its ``random.samples`` values,
    drawn from its distribution with ``random.seed`` (:func:`_draw`)."""
    rand: dict[str, list] = {}
    if "random" in spec:
        table = spec["random"]
        if not isinstance(table, dict):
            raise ScenarioError("random", f"expected a table, got {show(table)}")
        samples = _int_key(table, "samples", -1, 1, "random.samples")
        rseed = _int_key(table, "seed", 0, 0, "random.seed")
        dists = {k: v for k, v in table.items() if k not in ("samples", "seed")}
        flat = _flatten_spec(dists, "random", lambda v: "distribution" in v)
        if not flat:
            raise ScenarioError("random", "no keys: give at least one scenario key with a "
                                "distribution, or leave [random] out")
        for where, dist in flat.items():
            key = _strip(where, "random")
            _check_scenario_key(key, where)
            rand[key] = _draw(key, dist, samples, rseed)
    return rand


def _sections(grid: Mapping[str, list], rand: Mapping[str, list],
              fixed: Mapping[str, Any]) -> dict[str, str]:
    """Each varied key's section (``"grid"`` or ``"random"``), grid keys first; a key
    varied twice, or both varied and set, is refused."""
    sections = {k: "grid" for k in grid}
    for key in rand:
        if key in sections:
            raise ScenarioError(f"random.{key}", "also in [grid]; a key is varied once")
        sections[key] = "random"
    for key in fixed:
        if key in sections:
            raise ScenarioError(f"set.{key}", f"also in [{sections[key]}]; a key is set once")
    return sections


def _points(grid: Mapping[str, list], rand: Mapping[str, list], seeds: int) -> list[list]:
    """The points: every grid combination times every random sample, values in the order
    of :func:`_sections`; more than ``MAX_RUNS`` runs with the seeds is refused."""
    from shiptrack.sim.compiled.batch import MAX_RUNS

    grid_points = list(product(*grid.values())) if grid else [()]
    rand_points = list(zip(*rand.values())) if rand else [()]
    points = [list(g) + list(r) for g in grid_points for r in rand_points]
    if len(points) * seeds > MAX_RUNS:
        raise ScenarioError("seeds", f"{len(points)} points x {seeds} seeds = "
                            f"{len(points) * seeds} runs; at most {MAX_RUNS} per sweep")
    return points


def _metric_names(spec: dict) -> list[str]:
    """The ``metrics`` key: a name or a non-empty list of names of
    :data:`shiptrack.sim.metrics.METRICS` (default all)."""
    from shiptrack.sim.metrics import METRICS

    metrics = spec.get("metrics", list(METRICS))
    if isinstance(metrics, str):
        metrics = [metrics]
    if not isinstance(metrics, list) or not metrics:
        raise ScenarioError("metrics", f"expected a non-empty list of metric names, got "
                            f"{show(metrics)}; valid: {', '.join(METRICS)}")
    for m in metrics:
        if m not in METRICS:
            raise ScenarioError("metrics", f"unknown metric {show(m)}; valid: "
                                f"{', '.join(METRICS)}")
    return metrics


def _point_seed_keys(base: str, fixed: Mapping[str, Any], varied: list[str],
                     sections: dict[str, str], points: list[list]) -> list[list[str]]:
    """Each point's scenario loaded (a bad value is refused naming its spec key,
    :func:`_spec_error`) and its seed keys that the spec does not set (equal lists
    shared)."""
    from shiptrack.io.scenario import load_scenario
    from shiptrack.sim.compiled.batch import seed_keys as seed_keys_of  # imports numba

    seed_keys: list[list[str]] = []
    given = set(fixed) | set(varied)
    cache: dict[str, list[str]] = {}
    for i, values in enumerate(points):
        over = {**fixed, **dict(zip(varied, values, strict=True))}
        try:
            sc = load_scenario(base, over)
        except ScenarioError as exc:
            raise _spec_error(exc, sections, fixed, i, over) from None
        keys = [k for k in seed_keys_of(sc) if k not in given]
        seed_keys.append(cache.setdefault(json.dumps(keys), keys))
    return seed_keys


def _spec_error(exc: ScenarioError, sections: dict[str, str], fixed: dict, point: int,
                over: dict) -> ScenarioError:
    """A scenario error of one point, named by the spec key it came from."""
    key = exc.where
    if key in sections:
        return ScenarioError(f"{sections[key]}.{key}", f"{exc.problem} (value "
                             f"{show(over.get(key))})")
    if key in fixed:
        return ScenarioError(f"set.{key}", exc.problem)
    varied = ", ".join(f"{k}={show(over[k])}" for k in sections)
    return ScenarioError(key, f"{exc.problem} (at point {point}: {varied})" if varied
                         else exc.problem)


# --------------------------------------------------------------------------- one chunk

#: Serialises chunks inside one process (numba's workqueue layer is not thread-safe).
_CHUNK_LOCK = threading.Lock()


def run_chunk(base: str, base_sha256: str, runs: Sequence[tuple[int, int, int, dict]],
              metrics: Sequence[str], threads: int | Mapping[str, int] = 1,
              timeseries: bool = False) -> dict[str, Any]:
    """Simulate one chunk of runs as one compiled batch; return its rows (plain data).

    Runs in a worker process (local or Dask).  Each run gets the same result as
    it would alone (the compiled batch's rows are independent), so the chunking
    and the executor change no number.

    Parameters
    ----------
    base, base_sha256 : str
        The base scenario and the hash of its text (a file must be the same on
        every worker).
    runs : sequence of (run_id, point, seed_index, overrides)
    metrics : sequence of str
        Metric base names.
    threads : int or mapping of host to int
        numba threads for the batch (a mapping: per Dask worker host).
    timeseries : bool
        Also return every run's time series.

    Returns
    -------
    dict
        ``rows`` (one dict per run: ids, status, message, ``t_end_s``, metrics)
        and ``series`` (None, or ``{run_id: {name: ndarray}}``).
    """
    from shiptrack.io.scenario import builtin_names, read_toml_file

    if base not in builtin_names():
        text = read_toml_file(base)
        if hashlib.sha256(text.encode()).hexdigest() != base_sha256:
            raise RuntimeError(f"{base} differs from the file the sweep was expanded from")
    if isinstance(threads, Mapping):
        threads = _dask_threads(threads)
    with _CHUNK_LOCK:
        return _run_chunk(base, runs, list(metrics), max(1, int(threads)), timeseries)


def _dask_threads(table: Mapping[str, int]) -> int:
    try:
        from distributed import get_worker

        return int(table.get(get_worker().address, 1))
    except (ImportError, ValueError):
        return 1


def _run_chunk(base: str, runs, metrics: list[str], threads: int,
               timeseries: bool) -> dict[str, Any]:
    from shiptrack.io.scenario import load_scenario

    rows: list[dict[str, Any] | None] = [None] * len(runs)
    results: list[Any] = [None] * len(runs)
    groups: dict[tuple, list[int]] = {}
    scenarios: list[Any] = [None] * len(runs)
    for j, (rid, point, s, over) in enumerate(runs):
        try:
            sc = load_scenario(base, over)
        except Exception as exc:  # validated before the sweep; kept as a row all the same
            rows[j] = _row(rid, point, s, STATUS_ERROR, f"{type(exc).__name__}: {exc}",
                           None, metrics)
            continue
        scenarios[j] = sc
        sampled = getattr(sc, "sampled", None) is not None
        key = (True,) if sampled else (False, sc.options.t_final, sc.options.output_dt)
        groups.setdefault(key, []).append(j)
    for key, members in groups.items():
        try:
            got = _simulate_group([scenarios[j] for j in members], threads, sampled=key[0])
        except Exception:  # one bad run must not take the chunk down: run them alone
            got = []
            for j in members:
                try:
                    got.extend(_simulate_group([scenarios[j]], threads, sampled=key[0]))
                except Exception as exc:
                    got.append(exc)
        for j, res in zip(members, got, strict=True):
            rid, point, s, _ = runs[j]
            if isinstance(res, BaseException):
                rows[j] = _row(rid, point, s, STATUS_ERROR, f"{type(res).__name__}: {res}",
                               None, metrics)
            else:
                rows[j] = _row(rid, point, s, res.status.value, res.message, res, metrics)
                results[j] = res
    series = None
    if timeseries:
        series = {int(runs[j][0]): _series(res) for j, res in enumerate(results)
                  if res is not None}
    return {"rows": rows, "series": series}


def _simulate_group(scenarios: list, threads: int, *, sampled: bool) -> list:
    """Results of a list of scenarios of one loop (and one grid, continuous)."""
    from shiptrack.sim.compiled.batch import simulate_batch

    if sampled:
        from shiptrack.sim.compiled.policy import ensure_compiled
        from shiptrack.sim.engine import unsupported_sampled as unsupported  # thrusters too

        if any(unsupported(sc) is not None for sc in scenarios):  # NMPC, a plugin block
            from shiptrack.sim.engine import simulate

            return [simulate(sc) for sc in scenarios]

        ensure_compiled("sampled")
        batch = simulate_batch(scenarios, store="grid", threads=threads)
        if batch.interrupted or batch.runs is None or any(r is None for r in batch.runs):
            raise KeyboardInterrupt
        # The batch's runs carry no scenario; the metrics read its report options
        # (report.transient, the settling bands) from it, as for a run alone.
        return [r if getattr(r, "scenario", None) is not None else
                dataclasses.replace(r, scenario=sc) for r, sc in zip(batch.runs, scenarios,
                                                                     strict=True)]
    from shiptrack.sim.compiled import unsupported

    if any(unsupported(sc) is not None for sc in scenarios):
        from shiptrack.sim.engine import simulate

        return [simulate(sc) for sc in scenarios]
    from shiptrack.sim.compiled import kernels as _k
    from shiptrack.sim.compiled.api import result_of
    from shiptrack.sim.compiled.params import scenario_arrays
    from shiptrack.sim.compiled.policy import ensure_compiled
    from shiptrack.sim.result import Status

    ensure_compiled("continuous")
    start = time.perf_counter()
    batch = simulate_batch(scenarios, store="grid", threads=threads)
    if batch.interrupted:
        raise KeyboardInterrupt
    out = []
    for i, sc in enumerate(scenarios):
        t, Y = batch.samples(i)
        p, _, breaks, forces, _ = scenario_arrays(sc)
        stats = {name: int(batch.stats[i, k]) for k, name in enumerate(_k.STAT_NAMES[:-1])}
        status = batch.status[i] or Status.SOLVER_FAILED
        out.append(result_of(sc, t, Y, p, breaks, forces, status, stats, start))
    return out


def _row(rid: int, point: int, s: int, status: str, message: str, result: Any,
         metrics: list[str]) -> dict[str, Any]:
    """One run's row: ids, status, message, ``t_end_s``, ``ticks_clipped`` and its metrics.

    ``ticks_clipped`` is the share of controller ticks at which the filter was held off
    its singularity (sampled loop; None for the continuous loop or a run that did not run).
    """
    from shiptrack.sim.metrics import METRICS, evaluate

    row: dict[str, Any] = {"run_id": rid, "point": point, "seed_index": s, "status": status,
                           "message": str(message)[:500]}
    if result is None:
        row["t_end_s"] = row["ticks_clipped"] = None
        row.update({col: None for m in metrics for col in METRICS[m].columns()})
    else:
        row["t_end_s"] = float(result.t[-1]) if len(result.t) else None
        ticks = result.stats.get("n_ticks")
        row["ticks_clipped"] = (result.stats.get("n_clipped", 0) / ticks
                                if ticks else None)  # sampled loop only
        row.update(evaluate(result, metrics))
    return row


def _series(result: Any) -> dict[str, np.ndarray]:
    """The time series kept per run: t, eta, e, tau applied and commanded."""
    tau = np.asarray(result.tau, dtype=float)
    return {"t": np.asarray(result.t, dtype=float), "eta": np.asarray(result.eta, dtype=float),
            "e": np.asarray(result.e, dtype=float), "tau": tau,
            "tau_command": np.asarray(getattr(result, "tau_command", tau), dtype=float)}


# --------------------------------------------------------------------------- storage


def _column_type(values: list[Any]):
    import pyarrow as pa

    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(_is_int(v) for v in values):
        return pa.int64()
    if all(_is_number(v) for v in values):
        return pa.float64()
    if all(isinstance(v, str) for v in values):
        return pa.string()
    return None  # written as JSON text


def _schema(sweep: Sweep):
    """The Arrow schema of every part (the same for all, whatever a chunk holds)."""
    import pyarrow as pa

    from shiptrack.sim.metrics import METRICS

    fields = [pa.field("run_id", pa.int64()), pa.field("point", pa.int64()),
              pa.field("seed_index", pa.int64())]
    for j, key in enumerate(sweep.varied):
        kind = _column_type([p[j] for p in sweep.points])
        fields.append(pa.field(key, kind if kind is not None else pa.string()))
    fields += [pa.field(k, pa.int64()) for k in sweep.all_seed_keys]
    fields += [pa.field("status", pa.string()), pa.field("message", pa.string()),
               pa.field("t_end_s", pa.float64()), pa.field("ticks_clipped", pa.float64())]
    fields += [pa.field(col, pa.float64()) for m in sweep.metrics for col in METRICS[m].columns()]
    fields.append(pa.field("overrides", pa.string()))
    return pa.schema(fields)


def _table(sweep: Sweep, rows: list[dict[str, Any]], runs: dict[int, Run]):
    import pyarrow as pa

    schema = _schema(sweep)
    json_keys = {key for j, key in enumerate(sweep.varied)
                 if _column_type([p[j] for p in sweep.points]) is None}
    columns: dict[str, list] = {f.name: [] for f in schema}
    for row in sorted(rows, key=lambda r: r["run_id"]):
        run = runs[row["run_id"]]
        full = dict(row)
        for key in sweep.varied:
            v = run.overrides[key]
            full[key] = json.dumps(v) if key in json_keys else v
        for key in sweep.all_seed_keys:
            full[key] = run.overrides.get(key) if key in sweep.seed_keys[run.point] else None
        full["overrides"] = json.dumps(run.overrides)
        for name in columns:
            columns[name].append(full.get(name))
    return pa.table(columns, schema=schema)


def _part_path(out: Path, chunk: int) -> Path:
    return out / PARTS / f"part-{chunk:06d}.parquet"


def _commit(out: Path, sweep: Sweep, chunk: int, result: dict[str, Any],
            runs: dict[int, Run]) -> None:
    """Write a chunk's time series (if any), then its Parquet part, each atomically."""
    import pyarrow.parquet as pq

    ids = sorted(r["run_id"] for r in result["rows"])
    if ids != list(sweep.chunk_ids(chunk)):
        raise RuntimeError(f"chunk {chunk} returned runs {ids[:3]}..., not its own")
    if sweep.timeseries and result.get("series") is not None:
        (out / TIMESERIES).mkdir(exist_ok=True)
        ds = _dataset(sweep, result["series"], result["rows"])
        atomic_write(out / TIMESERIES / f"part-{chunk:06d}.nc",
                     lambda tmp: ds.to_netcdf(tmp, engine="netcdf4"))
    table = _table(sweep, result["rows"], runs)
    atomic_write(_part_path(out, chunk), lambda tmp: pq.write_table(table, tmp))


def _dataset(sweep: Sweep, series: dict[int, dict[str, np.ndarray]], rows: list[dict]):
    """One chunk's time series as an xarray Dataset (dims run, sample, axis), SI units."""
    import xarray as xr

    ids = sorted(series)
    n = max((series[i]["t"].size for i in ids), default=0)
    pad = {name: np.full((len(ids), n) + series[ids[0]][name].shape[1:], np.nan)
           for name in (series[ids[0]] if ids else {})}
    for j, rid in enumerate(ids):
        for name, arr in series[rid].items():
            pad[name][j, : arr.shape[0]] = arr
    units = {"t": "s", "eta": "m, m, rad", "e": "m, m, rad", "tau": "N, N, N m",
             "tau_command": "N, N, N m"}
    what = {"t": "time of the sample (NaN past a run's end)", "eta": "pose [x, y, psi]",
            "e": "tracking error eta - eta_d, heading wrapped",
            "tau": "force applied by the thrusters", "tau_command": "commanded force"}
    data = {}
    for name, arr in pad.items():
        dims = ("run", "sample") if arr.ndim == 2 else ("run", "sample", "axis")
        data[name] = xr.Variable(dims, arr, attrs={"units": units[name],
                                                   "long_name": what[name]})
    status = {r["run_id"]: r["status"] for r in rows}
    return xr.Dataset(data, coords={"run": ("run", np.array(ids, dtype=np.int64)),
                                    "axis": ("axis", ["x", "y", "psi"]),
                                    "status": ("run", [status[i] for i in ids])},
                      attrs={"sweep_hash": sweep.hash, "base": sweep.base})


def _read_manifest(out: Path) -> dict[str, Any] | None:
    path = out / MANIFEST
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ScenarioError("--out", f"{path} is unreadable ({exc}); not a sweep folder") from None


def _committed(out: Path, sweep: Sweep) -> dict[int, set[int]]:
    """``{chunk: run ids}`` of the committed parts (unreadable parts are left out)."""
    import pyarrow.parquet as pq

    done: dict[int, set[int]] = {}
    folder = out / PARTS
    if not folder.is_dir():
        return done
    for path in sorted(folder.glob("part-*.parquet")):
        try:
            chunk = int(path.stem.split("-")[1])
            ids = set(pq.read_table(path, columns=["run_id"]).column(0).to_pylist())
        except Exception:  # a damaged part is recomputed, never trusted
            log.warning(f"shiptrack: {path} is unreadable; its chunk runs again")
            continue
        if ids == set(sweep.chunk_ids(chunk)):
            done[chunk] = ids
        else:
            log.warning(f"shiptrack: {path} does not hold its chunk's runs; it runs again")
    return done


def _manifest(sweep: Sweep) -> dict[str, Any]:
    from shiptrack.provenance import version

    return {"format": FORMAT, "hash": sweep.hash, "n_runs": sweep.n_runs,
            "n_chunks": sweep.n_chunks, "shiptrack": version(), "expanded": sweep.expanded(),
            "spec": sweep.spec}


def _from_manifest(manifest: dict[str, Any]) -> Sweep:
    e = manifest["expanded"]
    return Sweep(base=e["base"], base_sha256=e["base_sha256"], fixed=e["fixed"],
                 varied=e["varied"], sections=e["sections"], points=e["points"],
                 seeds=e["seeds"], seed=e["seed"], seed_keys=e["seed_keys"],
                 metrics=e["metrics"], timeseries=e["timeseries"], chunk=e["chunk"],
                 spec=manifest.get("spec", {}))


def _prepare(out: Path, sweep: Sweep, resume: bool) -> None:
    """Check ``out`` against the spec; write the manifest first (atomically)."""
    from shiptrack.io.output import LOCK

    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    manifest = _read_manifest(out) if out.is_dir() else None
    if manifest is not None:
        if manifest.get("format") != FORMAT:
            raise ScenarioError("--out", f"{out}/{MANIFEST} is not a {FORMAT} manifest")
        if manifest.get("hash") != sweep.hash:
            raise ScenarioError("--out", f"{out} holds another sweep (manifest hash "
                                f"{str(manifest.get('hash'))[:12]}, this spec "
                                f"{sweep.hash[:12]}); choose another --out")
        if not resume:
            raise ScenarioError("--out", f"{out} already holds this sweep; pass --resume to "
                                "run what is missing, or choose another --out")
        return
    if out.is_dir() and any(p.name != LOCK for p in out.iterdir()):
        raise ScenarioError("--out", f"{out} is not empty and holds no sweep manifest; "
                            "choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_manifest(sweep), indent=1, default=str)  # TOML dates as text
    atomic_write(out / MANIFEST, lambda tmp: tmp.write_text(text))


def _clean_temporaries(out: Path) -> None:
    """Remove the temporary files a killed sweep left (never a committed part)."""
    for folder in (out / PARTS, out / TIMESERIES):
        if folder.is_dir():
            for p in folder.glob(".part-*.tmp-*"):
                with contextlib.suppress(OSError):
                    p.unlink()


# --------------------------------------------------------------------------- executors


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _worker_init(parent: int, threads: int) -> None:
    """Local worker: die with the parent, ignore Ctrl-C (the parent handles it), numba threads."""
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(1)
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # numba's threads inherit it


class _Local:
    """A pool of worker processes: ``workers`` processes of ``threads`` numba threads each."""

    def __init__(self, workers: int, threads: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.threads = threads
        self.pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init, initargs=(os.getpid(), threads))

    def submit(self, args: tuple) -> Any:
        return self.pool.submit(run_chunk, *args[:4], self.threads, *args[4:-1])

    def as_completed(self, futures: list) -> Iterator[Any]:
        from concurrent.futures import as_completed

        return as_completed(futures)

    def close(self, abort: bool) -> None:
        if abort:
            for p in list(getattr(self.pool, "_processes", {}).values()):
                with contextlib.suppress(Exception):
                    p.terminate()
        self.pool.shutdown(wait=not abort, cancel_futures=True)


class _Dask:
    """Chunks as tasks on a Dask distributed cluster; parts committed from this side."""

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ScenarioError("--scheduler", "needs dask[distributed]: pip install -e "
                                "'.[dask]'") from None
        try:
            self.client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ScenarioError("--scheduler", f"cannot reach {address}: {exc}") from None
        try:
            self.client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            self.client.close()
            raise ScenarioError("--scheduler", f"no worker joined {address} in 60 s") from None
        self.threads = self._threads()

    def _threads(self) -> dict[str, int]:
        """numba threads per worker: its host's cores over the task slots on that host."""
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        cores = self.client.run(_cores)
        slots: dict[str, int] = {}
        for w in info.values():
            slots[w["host"]] = slots.get(w["host"], 0) + int(w.get("nthreads", 1))
        return {addr: max(1, int(cores.get(addr, 1)) // max(1, slots.get(w["host"], 1)))
                for addr, w in info.items()}

    def submit(self, args: tuple) -> Any:
        key = f"shiptrack-sweep-{args[-1]}"
        return self.client.submit(run_chunk, *args[:4], self.threads, *args[4:-1],
                                  key=key, pure=False, retries=2)

    def as_completed(self, futures: list) -> Iterator[Any]:
        from distributed import as_completed

        return as_completed(futures)

    def close(self, abort: bool) -> None:
        with contextlib.suppress(Exception):
            self.client.close()


def run(spec: str | os.PathLike[str] | Mapping[str, Any], out: str | os.PathLike[str], *,
        workers: int | None = None, scheduler: str | None = None, resume: bool = False,
        progress: bool = True) -> dict[str, Any]:
    """Run a sweep into ``out``: one Parquet part per chunk, committed atomically.

    Parameters
    ----------
    spec : str, path or mapping
        The sweep spec (``docs/sweeps.md``).
    out : str or path
        The sweep's folder: ``manifest.json``, ``parts/part-NNNNNN.parquet``
        and, with ``timeseries = true``, ``timeseries/part-NNNNNN.nc``.
    workers : int, optional
        Local worker processes (default: the cores); each runs ``cores //
        workers`` numba threads, so workers times threads never exceed the cores.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask distributed scheduler: the chunks run there.
    resume : bool
        Continue a sweep in ``out`` (same spec): only the chunks without a
        committed part run.
    progress : bool
        Draw the bar on a terminal.

    Returns
    -------
    dict
        ``runs`` (total), ``ran`` (this call), ``skipped`` (already committed),
        ``wall_s``, ``runs_per_s``, ``failed`` (runs of this call not ``ok``).

    Raises
    ------
    ScenarioError
        For a bad spec (naming its key), a bad ``workers``, or an ``out`` that holds
        another sweep (or this one, without ``resume``).
    """
    from shiptrack.io.output import FolderBusy, lock_folder

    _refuse_in_worker_bootstrap()
    sweep = expand(spec)
    out = Path(out)
    cores = _cores()
    if scheduler is None:
        workers = cores if workers is None else workers
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= cores:
            raise ScenarioError("--workers", f"must be an integer in [1, {cores}] (the cores), "
                                f"got {show(workers)}")
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    try:
        with lock_folder(out):
            return _run_locked(sweep, out, workers or 1, cores, scheduler, resume, progress)
    except FolderBusy as exc:
        raise ScenarioError("--out", str(exc)) from None


#: What a script needs so that the workers (which import it) do not sweep again.
GUARD_ADVICE = ('guard the script\'s top level with `if __name__ == "__main__":` '
                "(docs/sweeps.md, In Python)")


def _refuse_in_worker_bootstrap() -> None:
    """Refuse a sweep started while a spawned worker imports the main script.

    The local workers are started with multiprocessing's ``spawn``: each imports
    the parent's main script first.  A script without the ``__main__`` guard would
    start the sweep again in every worker (and find the folder locked by its own
    parent); this names the cause instead.
    """
    import multiprocessing

    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise RuntimeError("shiptrack.sweep.run was called while a sweep worker process was "
                           "importing the main script (the workers import it to start): "
                           + GUARD_ADVICE)


def _run_locked(sweep: Sweep, out: Path, workers: int, cores: int, scheduler: str | None,
                resume: bool, progress: bool) -> dict[str, Any]:
    _prepare(out, sweep, resume)
    _clean_temporaries(out)
    (out / PARTS).mkdir(exist_ok=True)
    done = _committed(out, sweep)
    todo = [c for c in range(sweep.n_chunks) if c not in done]
    skipped = sum(len(v) for v in done.values())
    start = time.perf_counter()
    ran = failed = 0
    if todo:
        # Compile (or load) the engine here once, so the workers only load it.
        if scheduler is None:
            _warm(sweep)
        executor = (_Dask(scheduler) if scheduler is not None
                    else _Local(min(workers, len(todo)), max(1, cores // workers)))
        abort = True
        chunk_runs = {c: sweep.runs(sweep.chunk_ids(c)) for c in todo}
        try:
            futures = {}
            for c in todo:
                args = (sweep.base, sweep.base_sha256,
                        [(r.run_id, r.point, r.seed_index, r.overrides) for r in chunk_runs[c]],
                        sweep.metrics, sweep.timeseries, f"{sweep.hash[:16]}-{c}")
                futures[executor.submit(args)] = c
            with (bar("sweep", sweep.n_runs, unit="runs", done=skipped) if progress
                  else _null_bar()) as hook:
                for fut in executor.as_completed(list(futures)):
                    c = futures[fut]
                    result = _result(fut)
                    _commit(out, sweep, c, result, {r.run_id: r for r in chunk_runs[c]})
                    ran += len(result["rows"])
                    failed += sum(r["status"] != "ok" for r in result["rows"])
                    hook(skipped + ran, sweep.n_runs)
            abort = False
        finally:
            executor.close(abort)
    wall = time.perf_counter() - start
    return {"runs": sweep.n_runs, "ran": ran, "skipped": skipped, "failed": failed,
            "wall_s": wall, "runs_per_s": ran / wall if wall > 0 and ran else 0.0,
            "out": str(out)}


def _result(fut: Any) -> dict[str, Any]:
    """A chunk's result; a worker that died starting says what usually causes it."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        return fut.result()
    except BrokenProcessPool as exc:
        raise RuntimeError(f"a sweep worker process died ({exc}); if the sweep was started "
                           f"from a script, {GUARD_ADVICE}; the worker's own error, if any, "
                           "is printed above") from None


@contextlib.contextmanager
def _null_bar() -> Iterator[Callable[[float, float], None]]:
    yield lambda done, total: None


def _warm(sweep: Sweep) -> None:
    """Load (or compile, once) the compiled engines the sweep's runs need."""
    from shiptrack.io.scenario import load_scenario
    from shiptrack.sim.compiled.policy import ensure_compiled
    from shiptrack.sim.engine import unsupported_sampled

    groups = set()
    for values in {json.dumps(p) for p in sweep.points}:
        over = {**sweep.fixed, **dict(zip(sweep.varied, json.loads(values), strict=True))}
        sc = load_scenario(sweep.base, over)
        if sc.sampled is not None and unsupported_sampled(sc) is not None:
            continue  # the readable loop runs it (a plugin block, thrusters): nothing to compile
        groups.add("sampled" if sc.sampled is not None else "continuous")
        if len(groups) == 2:
            break
    for g in sorted(groups):
        ensure_compiled(g)


# --------------------------------------------------------------------------- reading back


def load(out: str | os.PathLike[str], *, partial: bool = False):
    """A sweep folder as one pandas DataFrame, one row per run, sorted by ``run_id``.

    Columns: ``run_id``, ``point``, ``seed_index``, one per varied key (named
    by the key, e.g. ``controller.k2``), one per derived seed key
    (``gnss.seed``, ...), ``status`` (``ok``, ``diverged``, ...; ``error`` when the
    run raised), ``message``, ``t_end_s``, the metric columns (units in their
    names) and ``overrides`` (JSON: every key the run sets on the base).
    ``df.attrs`` holds the manifest.

    Parameters
    ----------
    out : str or path
        The sweep's folder.
    partial : bool
        Return the committed rows of an unfinished sweep instead of raising.

    Raises
    ------
    ScenarioError
        For a folder without a sweep manifest, or an unfinished sweep (unless
        ``partial``).
    """
    import pyarrow as pa

    out = Path(out)
    manifest = _read_manifest(out) if out.is_dir() else None
    if manifest is None or manifest.get("format") != FORMAT:
        raise ScenarioError(str(out), f"not a sweep folder (no {MANIFEST})")
    sweep = _from_manifest(manifest)
    done = _committed(out, sweep)
    import pyarrow.parquet as pq

    tables = [pq.read_table(_part_path(out, c)) for c in sorted(done)]
    table = pa.concat_tables(tables) if tables else _schema(sweep).empty_table()
    df = table.to_pandas()
    df = df.sort_values("run_id", kind="stable").reset_index(drop=True)
    missing = sweep.n_runs - len(df)
    if df["run_id"].duplicated().any():
        raise RuntimeError(f"{out}: duplicated run ids")  # parts hold disjoint chunks
    if missing and not partial:
        raise ScenarioError(str(out), f"unfinished sweep: {missing} of {sweep.n_runs} runs "
                            "missing; run 'shiptrack sweep SPEC --out DIR --resume'")
    for key in sweep.all_seed_keys:
        df[key] = df[key].astype("Int64")
    df.attrs["manifest"] = manifest
    df.attrs["missing"] = missing
    return df


def load_timeseries(out: str | os.PathLike[str]):
    """The per-run time series of a sweep (``timeseries = true``) as one xarray Dataset.

    Dimensions ``run`` (the run ids), ``sample`` and ``axis``; every variable
    has ``units``.  Samples past a run's end are NaN.
    """
    import xarray as xr

    folder = Path(out) / TIMESERIES
    paths = sorted(folder.glob("part-*.nc")) if folder.is_dir() else []
    if not paths:
        raise ScenarioError(str(out), "no time series (set timeseries = true in the spec)")
    parts = []
    for p in paths:
        with xr.open_dataset(p, engine="netcdf4") as ds:
            parts.append(ds.load())
    return xr.concat(parts, dim="run", join="outer").sortby("run")


def rerun_command(row: Mapping[str, Any], base: str | None = None) -> str:
    """The ``shiptrack run`` command that repeats one row of :func:`load` alone.

    Parameters
    ----------
    row : mapping
        A row of :func:`load` (``df.iloc[i]``): its ``overrides`` are used.
    base : str, optional
        The base scenario (default: the manifest's, from ``row`` if it has none).
    """
    import shlex

    over = json.loads(row["overrides"])
    if base is None:
        raise ValueError("base is needed (df.attrs['manifest']['expanded']['base'])")
    sets = " ".join(f"--set {shlex.quote(f'{k}={_toml(v)}')}" for k, v in over.items())
    return f"shiptrack run {shlex.quote(base)} {sets}".rstrip()


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else
                                                 ("inf" if v > 0 else "-inf"))
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return str(v)
