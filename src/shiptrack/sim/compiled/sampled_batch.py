"""Batches of sampled-data runs: chunked, parallel over the cores, interruptible (issue 8).

:func:`simulate_sampled_batch` runs many sampled scenarios (any mix of seeds,
gains, controller rates, horizons, sensor and sea settings) through the
compiled loop (:mod:`shiptrack.sim.compiled.sampled_kernels`).  The runs go in
chunks: each chunk is packed into preallocated arrays, run in parallel with
``numba.prange`` (one run per thread at a time), and returns to Python.  Between
chunks the batch

* calls ``progress(done, total)``, and
* checks for Ctrl-C: a SIGINT received during a chunk is held until the chunk
  ends (chunks take about 0.5 s), then the batch stops and returns what it has,
  with ``interrupted = True`` and ``completed`` marking the runs that finished.

Each run's result is bit-identical to the same run alone
(:func:`shiptrack.sim.compiled.sampled.simulate_sampled_compiled`): the runs
are independent and each thread works only on its own row.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shiptrack.sim.compiled.chunking import Chunks, DeferredInterrupt
from shiptrack.sim.compiled.sampled import simulate_sampled_many
from shiptrack.sim.result import Status
from shiptrack.sim.sampled_loop import SampledResult

__all__ = ["SampledBatchResult", "simulate_sampled_batch", "STATUS_NOT_RUN"]

Array = NDArray[np.float64]

#: ``status_code`` of a run that an interruption left out.
STATUS_NOT_RUN = -1
_CODES = {Status.OK: 0, Status.FILTER_SINGULAR: 1, Status.DIVERGED: 2, Status.SOLVER_FAILED: 3}
_STATUSES = {v: k for k, v in _CODES.items()}


@dataclass(frozen=True, eq=False)
class SampledBatchResult:
    """Outcome of a batch of sampled-data runs, one row per run, SI units.

    Attributes
    ----------
    status_code : ndarray of int8 (N,)
        0 ok, 1 filter_singular, 2 diverged, 3 solver_failed, -1 not run.
    completed : ndarray of bool (N,)
        The runs that ran (all, unless the batch was interrupted).
    t_end : ndarray (N,)
        Time of the last tick, s.
    rms_error, max_error : ndarray (N, 3)
        RMS and largest ``|e|`` of the true tracking error over the ticks at
        ``t >= t_stat`` (m, m, rad; heading wrapped); NaN when there are none.
    final_error : ndarray (N, 3)
        ``e`` at the last tick (m, m, rad).
    rms_command : ndarray (N, 3)
        RMS of the commanded force over the ticks at ``t >= t_stat`` (N, N, N m).
    time_saturated : ndarray (N, 3)
        Seconds each axis's command exceeded the thruster limit.
    n_clipped, nfev : ndarray of int64 (N,)
        Ticks where the filter was projected off its singularity; right-hand
        sides evaluated.
    t_stat : float
        Start of the statistics window, s.
    runs : list of SampledResult or None
        Every run's full time series when ``store="runs"`` (None where a run
        did not run).
    interrupted : bool
        Whether Ctrl-C stopped the batch early.
    wall_time : float
        Seconds for the whole batch (packing included).
    threads, chunk_size : int
    """

    status_code: NDArray[np.int8]
    completed: NDArray[np.bool_]
    t_end: Array
    rms_error: Array
    max_error: Array
    final_error: Array
    rms_command: Array
    time_saturated: Array
    n_clipped: NDArray[np.int64]
    nfev: NDArray[np.int64]
    t_stat: float
    runs: list[SampledResult | None] | None
    interrupted: bool
    wall_time: float
    threads: int
    chunk_size: int
    units: dict[str, str] = field(default_factory=lambda: dict(
        t_end="s", rms_error="m, m, rad", max_error="m, m, rad", final_error="m, m, rad",
        rms_command="N, N, N m", time_saturated="s", t_stat="s", wall_time="s"))

    @property
    def n(self) -> int:
        """Number of runs."""
        return int(self.status_code.shape[0])

    @property
    def status(self) -> list[Status | None]:
        """Per-run :class:`~shiptrack.sim.result.Status` (None: not run)."""
        return [_STATUSES.get(int(c)) for c in self.status_code]

    @property
    def success(self) -> NDArray[np.bool_]:
        """Per-run ``status == ok``."""
        return self.status_code == 0


def _summarise(res: SampledResult, t_stat: float) -> tuple:
    m = res.t >= t_stat
    if m.any():
        rms = np.sqrt(np.mean(res.e[m] ** 2, axis=0))
        peak = np.max(np.abs(res.e[m]), axis=0)
        cmd = np.sqrt(np.mean(res.tau_command[m] ** 2, axis=0))
    else:
        rms = peak = cmd = np.full(3, np.nan)
    return (_CODES[res.status], float(res.t[-1]), rms, peak, res.e[-1].copy(), cmd,
            np.asarray(res.stats["time_saturated"], dtype=float),
            int(res.stats["n_clipped"]), int(res.stats["nfev"]))


def _run(problem: Any) -> dict[str, Any]:
    """The keyword arguments of one compiled run of ``problem``'s sampled blocks."""
    s = problem.sampled
    return dict(controller=s.controller, plant=s.plant, eta0=problem.eta0, nu0=problem.nu0,
                sensors=s.sensors, actuators=s.actuators, environment=s.environment,
                options=s.options, reference=problem.reference,
                observer=getattr(s, "observer", None),
                allocator=getattr(s, "allocator", None), thrusters=getattr(s, "thrusters", None))


def simulate_sampled_batch(
    problems: Sequence[Any],
    *,
    store: str = "summary",
    threads: int | None = None,
    t_stat: float = 0.0,
    chunk_size: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SampledBatchResult:
    """Run many sampled-data problems in parallel chunks.

    Parameters
    ----------
    problems : sequence of Scenario
        Each with ``sampled`` set (``simulation.loop = "sampled"``) and blocks
        the compiled loop covers
        (:func:`shiptrack.sim.compiled.sampled.unsupported_problem`).
    store : {"summary", "runs"}
        ``"summary"``: per-run statistics only (memory O(N));
        ``"runs"``: also every run's :class:`SampledResult`.
    threads : int, optional
        numba threads (default: all cores numba sees).
    t_stat : float
        Start of the window of the RMS and peak statistics, s.
    chunk_size : int, optional
        Runs per chunk (default: sized from the measured speed so that a chunk
        takes about 0.5 s, between one and 32 runs per thread, so that Ctrl-C
        acts within about half a second; :class:`~shiptrack.sim.compiled.
        chunking.Chunks`).
    progress : callable, optional
        ``progress(done, total)`` after every chunk.

    Returns
    -------
    SampledBatchResult
    """
    import numba

    from shiptrack.sim.compiled.sampled import unsupported_problem

    if store not in ("summary", "runs"):
        raise ValueError(f'store must be "summary" or "runs", got {store!r}')
    n = len(problems)
    if n == 0:
        raise ValueError("a batch needs at least one scenario")
    for i, pb in enumerate(problems):
        if getattr(pb, "sampled", None) is None:
            raise TypeError(f"scenario {i}: not a sampled-data scenario (simulation.loop)")
        why = unsupported_problem(pb)
        if why is not None:
            raise TypeError(f"scenario {i}: the compiled sampled loop does not cover it: {why}")
    old = numba.get_num_threads()
    use = old if threads is None else max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
    chunks = Chunks(n, use, chunk_size)
    code = np.full(n, STATUS_NOT_RUN, dtype=np.int8)
    t_end = np.full(n, np.nan)
    rms, peak, final, cmd, tsat = (np.full((n, 3), np.nan) for _ in range(5))
    clipped = np.zeros(n, dtype=np.int64)
    nfev = np.zeros(n, dtype=np.int64)
    runs: list[SampledResult | None] | None = [None] * n if store == "runs" else None
    done = 0
    start = time.perf_counter()
    numba.set_num_threads(use)
    try:
        with DeferredInterrupt() as stop:
            for chunk in chunks:
                results = simulate_sampled_many([_run(problems[i]) for i in chunk])
                for i, res in zip(chunk, results, strict=True):
                    (code[i], t_end[i], rms[i], peak[i], final[i], cmd[i], tsat[i],
                     clipped[i], nfev[i]) = _summarise(res, t_stat)
                    if runs is not None:  # labelled with its scenario, as a single run is
                        runs[i] = dataclasses.replace(res, scenario=problems[i])
                done = chunk.stop
                if progress is not None:
                    progress(done, n)
                if stop.hit:
                    break
    finally:
        numba.set_num_threads(old)
    return SampledBatchResult(
        status_code=code, completed=code != STATUS_NOT_RUN, t_end=t_end, rms_error=rms,
        max_error=peak, final_error=final, rms_command=cmd, time_saturated=tsat,
        n_clipped=clipped, nfev=nfev, t_stat=float(t_stat), runs=runs,
        interrupted=done < n, wall_time=time.perf_counter() - start, threads=use,
        chunk_size=chunks.size,
    )
