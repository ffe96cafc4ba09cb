"""Batch simulation: N closed-loop runs in one call, in parallel over the cores.

:func:`simulate_batch` packs N scenarios (each with its own vessel,
reference, gain, initial state, disturbance and tolerances, on one common
output grid) into preallocated arrays and integrates them with a
``numba.prange`` loop over runs, each run entirely in compiled code
(:func:`shiptrack.sim.compiled.kernels.integrate`).  Piecewise-constant
disturbances are handled inside the compiled loop, not by restarting an
integrator per segment.

:func:`monte_carlo` builds the scenarios of a Figure-2-style Monte-Carlo
study with per-run seeds from :func:`shiptrack.seeds.derive_seeds`.
"""

from __future__ import annotations

import dataclasses
import numbers
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from shiptrack.control.controller import AtanTracking
from shiptrack.seeds import derive_key_seeds, derive_seeds
from shiptrack.sim.compiled import kernels as _k
from shiptrack.sim.compiled.api import status_of, unsupported
from shiptrack.sim.compiled.cache import ensure_fresh
from shiptrack.sim.compiled.chunking import Chunks, DeferredInterrupt
from shiptrack.sim.compiled.kernels import N_STATE
from shiptrack.sim.compiled.params import initial_state, pack_options, pack_params
from shiptrack.sim.compiled.sampled_batch import (
    STATUS_NOT_RUN,
    SampledBatchResult,
    simulate_sampled_batch,
)
from shiptrack.sim.continuous import output_grid
from shiptrack.sim.result import Status
from shiptrack.world.disturbance import RandomHeldForce

if TYPE_CHECKING:
    from shiptrack.sim.problem import Problem

__all__ = ["BatchResult", "simulate_batch", "monte_carlo", "run_packed", "MAX_RUNS"]

Array = NDArray[np.float64]

#: Most runs of one :func:`monte_carlo` study (each run is a scenario object in memory).
MAX_RUNS = 100_000


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Outcome of :func:`simulate_batch`, one row per run.

    Attributes
    ----------
    status_code : ndarray of int8 (N,)
        0 ok, 1 filter_singular, 2 diverged, 3 solver_failed, -1 not run.
    t_end : ndarray (N,)
        Time of the last sample, s (``t_final`` for a run that finished).
    y_end : ndarray (N, 9)
        Last state ``[eta, nu, theta]``.
    err_max : ndarray (N, 3)
        Largest ``|e_x|``, ``|e_y|`` (m) and wrapped ``|e_psi|`` (rad) over the
        grid samples at ``t >= t_stat``.
    stats : ndarray of int64 (N, 8)
        Integrator counters: nfev, njev, nlu, nsteps, naccept, nreject,
        segments, samples.
    grid : ndarray (m,)
        The common output grid.
    T, Y : ndarray (N, m + 1), (N, m + 1, 9), or None
        All sample times and states when ``store="grid"``: row ``k`` of run
        ``i`` is valid for ``k < n_out[i]``; sample 0 is t = 0, then the grid
        points reached, then an event time if one ended the run.
    n_out : ndarray of int64 (N,)
        Valid samples per run (1 when only the final state is kept).
    wall_time : float
        Seconds for the compiled batch (packing excluded).
    threads : int
        Threads used.
    completed : ndarray of bool (N,)
        The runs that ran (all, unless Ctrl-C stopped the batch).
    interrupted : bool
        Whether Ctrl-C stopped the batch early (status code -1: not run).
    """

    status_code: NDArray[np.int8]
    t_end: Array
    y_end: Array
    err_max: Array
    stats: NDArray[np.int64]
    grid: Array
    T: Array | None
    Y: Array | None
    n_out: NDArray[np.int64]
    wall_time: float
    threads: int
    completed: NDArray[np.bool_] | None = None
    interrupted: bool = False

    @property
    def status(self) -> list[Status | None]:
        """Per-run :class:`~shiptrack.sim.result.Status` (None: not run, after Ctrl-C)."""
        return [None if c == STATUS_NOT_RUN else status_of(c) for c in self.status_code]

    @property
    def n(self) -> int:
        """Number of runs."""
        return int(self.status_code.shape[0])

    @property
    def success(self) -> NDArray[np.bool_]:
        """Per-run ``status == ok``."""
        return self.status_code == _k.STATUS_OK

    def samples(self, i: int) -> tuple[Array, Array]:
        """``(t, Y)`` of run ``i`` (needs ``store="grid"``)."""
        if self.Y is None or self.T is None:
            raise ValueError('samples need simulate_batch(..., store="grid")')
        k = int(self.n_out[i])
        return self.T[i, :k], self.Y[i, :k]


def run_packed(
    y0: Array, p: Array, breaks: Array, forces: Array, nseg: NDArray[np.int64], grid: Array,
    opts: Array, *, store: bool = False, threads: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> BatchResult:
    """Integrate N packed runs in parallel (the array-level API).

    Parameters
    ----------
    y0 : ndarray (N, 9)
        Initial states ``[eta, nu, theta]``.
    p : ndarray (N, N_PARAMS + longest table)
        Parameter vectors (:func:`shiptrack.sim.compiled.params.pack_params`), each
        zero-padded to the longest: a mission's table follows ``N_PARAMS``.
    breaks : ndarray (N, S + 1)
        Breakpoints, padded; run ``i`` uses ``breaks[i, :nseg[i] + 1]``.
    forces : ndarray (N, S, 3)
        Segment forces, padded likewise.
    nseg : ndarray of int64 (N,)
        Segments per run.
    grid : ndarray (m,)
        Common output grid, starting at 0.
    opts : ndarray (N, N_OPTIONS)
        Options per run (:func:`shiptrack.sim.compiled.params.pack_options`).
    store : bool
        Keep every sample (memory ``N (m + 1) 9`` doubles) or only the last.
    threads : int, optional
        Threads to use; default all of numba's (the machine's cores).
    progress : callable, optional
        ``progress(done, total)`` after every chunk of runs.

    Returns
    -------
    BatchResult
        On Ctrl-C, the runs finished so far (``completed``), with
        ``interrupted = True``; the others have status code -1.
    """
    ensure_fresh("continuous")  # before the first kernel call (numba's cache may be stale)
    n = y0.shape[0]
    m = grid.size
    rows = m + 1 if store else 1
    out_t = np.empty((n, rows))
    out_y = np.empty((n, rows, N_STATE))
    stats = np.zeros((n, _k.N_STATS), dtype=np.int64)
    err_max = np.zeros((n, 3))
    status = np.zeros(n, dtype=np.int8)
    status[:] = STATUS_NOT_RUN
    old = numba.get_num_threads()
    use = old if threads is None else max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(use)
    done = 0
    try:
        start = time.perf_counter()
        # In chunks of about 0.5 s, so that Ctrl-C acts soon and keeps the finished runs.
        with DeferredInterrupt() as stop, numba.parallel_chunksize(1):
            for chunk in Chunks(n, use):
                lo, hi = chunk.start, chunk.stop
                _k.integrate_many(
                    y0[lo:hi], p[lo:hi], breaks[lo:hi], forces[lo:hi], nseg[lo:hi], grid,
                    opts[lo:hi], out_t[lo:hi], out_y[lo:hi], stats[lo:hi], err_max[lo:hi],
                    status[lo:hi], store,
                )
                done = hi
                if progress is not None:
                    progress(done, n)
                if stop.hit:
                    break
        wall = time.perf_counter() - start
    finally:
        numba.set_num_threads(old)
    n_out = stats[:, _k.S_NOUT].copy()
    last = np.maximum(n_out - 1, 0) if store else np.zeros(n, dtype=np.int64)
    idx = np.arange(n)
    completed = np.zeros(n, dtype=bool)
    completed[:done] = True
    return BatchResult(
        status_code=status, t_end=np.where(completed, out_t[idx, last], np.nan),
        y_end=np.where(completed[:, None], out_y[idx, last], np.nan), err_max=err_max,
        stats=stats, grid=grid, T=out_t if store else None,
        Y=out_y if store else None, n_out=n_out,
        wall_time=wall, threads=use, completed=completed, interrupted=done < n,
    )


def _pack(scenarios: Sequence[Problem], t_stat: float):
    """Padded per-run arrays and the common grid of a list of scenarios."""
    first = scenarios[0].options
    for sc in scenarios:
        if sc.options.t_final != first.t_final or sc.options.output_dt != first.output_dt:
            raise ValueError("all scenarios of a batch need the same t_final and output_dt")
    n = len(scenarios)
    segs = [sc.disturbance.segments(sc.options.t_final) for sc in scenarios]
    s_max = max(len(f) for _, f in segs)
    breaks = np.zeros((n, s_max + 1))
    forces = np.zeros((n, s_max, 3))
    nseg = np.zeros(n, dtype=np.int64)
    y0 = np.empty((n, N_STATE))
    cache: dict[tuple[int, int, int, float], Array] = {}
    rows = []
    for sc in scenarios:
        ctrl = sc.controller
        key = (id(sc.vessel), id(ctrl.vessel), id(sc.reference), ctrl.k2)
        if key not in cache:
            cache[key] = pack_params(sc.vessel, sc.reference, ctrl.k2, model=ctrl.vessel)
        rows.append(cache[key])
    # a mission's table follows N_PARAMS: rows are zero-padded to the longest table
    p = np.zeros((n, max(row.size for row in rows)))
    opts = np.empty((n, len(pack_options(1e-8, 1e-8))))
    for i, (sc, (b, f)) in enumerate(zip(scenarios, segs, strict=True)):
        k = len(f)
        nseg[i] = k
        breaks[i, : k + 1] = b
        breaks[i, k + 1:] = b[-1]
        forces[i, :k] = f
        p[i, :rows[i].size] = rows[i]
        y0[i] = initial_state(sc.eta0, sc.nu0)
        o = sc.options
        opts[i] = pack_options(o.rtol, o.atol, o.max_step, o.divergence_bound, t_stat=t_stat)
    return y0, p, breaks, forces, nseg, output_grid(first.t_final, first.output_dt), opts


def simulate_batch(
    scenarios: Sequence[Problem],
    *,
    store: str = "final",
    threads: int | None = None,
    t_stat: float = 0.0,
    chunk_size: int | None = None,
    progress: Callable[[int, int], None] | bool | None = None,
) -> BatchResult | SampledBatchResult:
    """Simulate many scenarios in one call, in parallel.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Continuous-loop scenarios: any vessels, references (Sinusoid, Line or a
        mission's Tabulated; the parameter rows are zero-padded to the longest table),
        gains, initial states, disturbances and tolerances, all with the same
        ``t_final`` and ``output_dt``.  Or sampled-data scenarios
        (``simulation.loop = "sampled"``): any mix of seeds, gains, controller
        rates, horizons, sensor and sea settings.  Not both in one call.
    store : {"final", "grid"}
        ``"final"``: keep the last state (continuous) or per-run statistics
        (sampled) only; ``"grid"``: keep every sample of every run.
    threads : int, optional
        Number of threads (default: all cores numba sees).
    t_stat : float
        Error statistics are taken over samples at ``t >= t_stat`` (s).
    chunk_size, progress :
        Sampled batches only: runs per chunk; both: ``progress(done, total)``
        called after each chunk (:func:`shiptrack.sim.compiled.sampled_batch.
        simulate_sampled_batch`, which also stops cleanly on Ctrl-C).
        ``progress=True`` draws a bar on a terminal (:func:`shiptrack.progress.bar`).

    Returns
    -------
    BatchResult or SampledBatchResult
        Row ``i`` equals the single run of ``scenarios[i]``
        (:func:`shiptrack.sim.compiled.simulate_fast`, or the compiled sampled
        loop), bit for bit: the runs are independent.
    """
    if store not in ("final", "grid"):
        raise ValueError(f'store must be "final" or "grid", got {store!r}')
    sampled = [getattr(sc, "sampled", None) is not None for sc in scenarios]
    if any(sampled):
        if not all(sampled):
            first = sampled.index(False)
            raise TypeError(f"scenario {first}: a batch is all sampled-data or all continuous "
                            "scenarios; this one is continuous and scenario "
                            f"{sampled.index(True)} is sampled")
        if progress is True:
            from shiptrack.progress import bar

            with bar("sampled batch", len(scenarios), unit="runs") as hook:
                return simulate_batch(scenarios, store=store, threads=threads, t_stat=t_stat,
                                      chunk_size=chunk_size, progress=hook)
        return simulate_sampled_batch(
            scenarios, store="summary" if store == "final" else "runs", threads=threads,
            t_stat=t_stat, chunk_size=chunk_size, progress=progress or None)
    if len(scenarios) == 0:
        raise ValueError("simulate_batch needs at least one scenario")
    for i, sc in enumerate(scenarios):
        why = unsupported(sc)
        if why is not None:
            raise TypeError(f"scenario {i}: {why}")
    y0, p, breaks, forces, nseg, grid, opts = _pack(scenarios, t_stat)
    if progress is True:
        from shiptrack.progress import bar

        with bar("batch", len(scenarios), unit="runs") as hook:
            return run_packed(y0, p, breaks, forces, nseg, grid, opts,
                              store=store == "grid", threads=threads, progress=hook)
    return run_packed(
        y0, p, breaks, forces, nseg, grid, opts, store=store == "grid", threads=threads,
        progress=progress or None,
    )


def monte_carlo(
    base: Problem,
    n: int,
    *,
    seed: int = 0,
    position_spread: float | None = None,
    heading_spread: float | None = None,
    magnitude: Sequence[float] = (2e6, 2e6, 2e7),
    hold: float = 0.1,
    k2: float | None = None,
) -> list[Problem]:
    """Scenarios for a Monte-Carlo study in the style of the paper's Figure 2.

    A sampled-data ``base`` (``simulation.loop = "sampled"``) gets new seeds for
    every random block instead: each of :data:`SAMPLED_SEED_KEYS` that the base
    uses (GNSS, compass, gyro, Gauss-Markov current, wind, waves, the random
    force) is drawn per run by :func:`shiptrack.seeds.derive_key_seeds`, and the
    scenario's ``config`` records them, so that run ``i`` can be repeated alone
    with ``shiptrack run BASE --set gnss.seed=...``.  Its initial pose is the
    base's, offset by uniform spreads only where they are given; ``magnitude``,
    ``hold`` and ``k2`` are not used (set them on the base).  The plant of a
    ``model_error.rel_std`` draw is not redrawn.

    Run ``i`` starts at rest at ``eta0 = [U(-a, a), U(-a, a), U(-b, b)]``
    (``a = position_spread`` m, ``b = heading_spread`` rad) and is disturbed by
    :class:`~shiptrack.world.disturbance.RandomHeldForce` ``(magnitude, hold,
    seed=derive_seeds(seed, n)[i])``.  The initial pose comes from the
    independent stream ``SeedSequence(seed, spawn_key=(i, 1))``.  Everything
    about run ``i`` depends only on ``seed`` and ``i``.

    Parameters
    ----------
    base : Problem
        Vessel, reference, controller and options shared by all runs.
    n : int
        Number of runs.
    seed : int
        Batch seed.
    position_spread, heading_spread : float, optional
        Half-widths of the uniform initial pose, m and rad (continuous default
        10 m and 1 rad; sampled default 0: the base's pose).
    magnitude : sequence of 3 floats
        Disturbance bound per axis, N, N, N m.
    hold : float
        Disturbance hold time, s.
    k2 : float, optional
        Gain for every run (default: the base controller's).

    Raises
    ------
    TypeError, ValueError
        For an ``n`` that is not an integer in ``[1, MAX_RUNS]`` (checked before
        anything is built), or a ``seed`` that is not an integer >= 0.
    """
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise TypeError(f"n must be an integer number of runs, got {type(n).__name__} {n!r:.40}")
    if not 1 <= n <= MAX_RUNS:
        raise ValueError(f"n = {n:.3g} runs; it must be in [1, {MAX_RUNS:.0e}]".replace("e+0", "e")
                         + " (docs/scenarios.md, Limits)")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r:.40}")
    n, seed = int(n), int(seed)
    if getattr(base, "sampled", None) is not None:
        return _monte_carlo_sampled(base, n, seed, position_spread or 0.0, heading_spread or 0.0)
    position_spread = 10.0 if position_spread is None else position_spread
    heading_spread = 1.0 if heading_spread is None else heading_spread
    seeds = derive_seeds(seed, n)
    ctrl = base.controller
    if k2 is not None and k2 != ctrl.k2:
        ctrl = AtanTracking(ctrl.vessel, float(k2), ctrl.feedback)
    spread = np.array([position_spread, position_spread, heading_spread], dtype=float)
    out = []
    for i in range(n):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(i, 1))))
        eta0 = rng.uniform(-1.0, 1.0, 3) * spread
        dist = RandomHeldForce(np.asarray(magnitude, dtype=float), hold, seed=int(seeds[i]))
        out.append(
            dataclasses.replace(base, controller=ctrl, eta0=eta0, nu0=np.zeros(3),
                                disturbance=dist)
        )
    return out


#: The scenario key of each random block of the sampled loop, and where the block sits
#: in the loop's set-up (``scenario.sampled``); :func:`monte_carlo` reseeds them per run.
SEEDED_BLOCKS = {
    "gnss.seed": ("sensors", "gnss"), "compass.seed": ("sensors", "compass"),
    "gyro.seed": ("sensors", "gyro"), "current.seed": ("environment", "current"),
    "wind.seed": ("environment", "wind"), "waves.seed": ("environment", "waves"),
    "disturbance.seed": ("environment", "random_force"),
}
SAMPLED_SEED_KEYS = tuple(SEEDED_BLOCKS)


def seed_keys(scenario: Problem) -> list[str]:
    """The seed keys of the random blocks ``scenario`` has: those :func:`monte_carlo` reseeds.

    A sampled scenario's keys of :data:`SEEDED_BLOCKS` whose block exists and takes a
    seed (a constant current, say, has none); a continuous one's ``disturbance.seed``
    when its disturbance is random.  ``shiptrack compare`` and sweeps derive the same
    keys per run.
    """
    s = getattr(scenario, "sampled", None)
    if s is None:
        return ["disturbance.seed"] if hasattr(scenario.disturbance, "seed") else []
    return [key for key, (part, name) in SEEDED_BLOCKS.items()
            if hasattr(getattr(getattr(s, part), name), "seed")]


def _monte_carlo_sampled(
    base: Problem, n: int, seed: int, position_spread: float, heading_spread: float
) -> list[Problem]:
    s = base.sampled
    present = {key: SEEDED_BLOCKS[key] for key in seed_keys(base)}
    keyed = derive_key_seeds(seed, n, tuple(present))
    spread = np.array([position_spread, position_spread, heading_spread], dtype=float)
    out = []
    for i in range(n):
        seeds = {key: int(keyed[key][i]) for key in present}
        parts: dict[str, dict] = {"sensors": {}, "environment": {}}
        for key, (part, name) in present.items():
            block = getattr(getattr(s, part), name)
            parts[part][name] = dataclasses.replace(block, seed=seeds[key])
        new_env = dataclasses.replace(s.environment, **parts["environment"])
        sampled = dataclasses.replace(
            s, sensors=dataclasses.replace(s.sensors, **parts["sensors"]), environment=new_env)
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(i, 1))))
        eta0 = np.asarray(base.eta0, dtype=float) + rng.uniform(-1.0, 1.0, 3) * spread
        changes: dict = dict(sampled=sampled, eta0=eta0)
        if new_env.random_force is not None:
            changes["disturbance"] = new_env.random_force
        config = getattr(base, "config", None)
        if isinstance(config, dict):
            changes["config"] = {**config, **seeds, "initial.eta": eta0.tolist()}
        out.append(dataclasses.replace(base, **changes))
    return out
