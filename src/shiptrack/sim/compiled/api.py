"""Single-run fast path: :func:`simulate_fast`, a drop-in for :func:`shiptrack.simulate`."""

from __future__ import annotations

import functools
import os
import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shiptrack.sim.compiled import derived as _d
from shiptrack.sim.compiled import kernels as _k
from shiptrack.sim.compiled.cache import ensure_fresh, mark_compiled
from shiptrack.sim.compiled.coverage import unsupported_continuous as unsupported
from shiptrack.sim.compiled.params import scenario_arrays
from shiptrack.sim.continuous import output_grid
from shiptrack.sim.result import SimulationResult, Status

if TYPE_CHECKING:
    from shiptrack.sim.problem import Problem

__all__ = [
    "simulate_fast", "unsupported", "is_compiled", "integrate_arrays", "derived_arrays",
    "result_of", "status_of", "warm_up", "METHOD",
]

Array = NDArray[np.float64]

_MARKED = False

#: ``stats["method"]`` of fast-path results.
METHOD = "radau5-compiled"

_STATUS = {
    _k.STATUS_OK: Status.OK,
    _k.STATUS_FILTER_SINGULAR: Status.FILTER_SINGULAR,
    _k.STATUS_DIVERGED: Status.DIVERGED,
    _k.STATUS_SOLVER_FAILED: Status.SOLVER_FAILED,
}


def status_of(code: int) -> Status:
    """The :class:`~shiptrack.sim.result.Status` of an integrator status code."""
    return _STATUS[int(code)]


def _message(status: Status, t_end: float, k2: float, bound: float) -> str:
    """Human-readable reason, worded as :func:`shiptrack.simulate` words it."""
    advice = ""
    if k2 >= 0:
        advice = (
            f" k2 = {k2:+.6g} is not negative: the design needs k2 < 0 (eq 17 gives a "
            "negative k2; the paper's printed k2 = +3e6 has the wrong sign, see "
            "docs/paper-errata.md)."
        )
    if status is Status.OK:
        return "reached t_final"
    if status is Status.FILTER_SINGULAR:
        return (
            f"filter singularity at t = {t_end:.6g} s: |Atan f| reached pi/2 "
            "(f = tan(theta) is singular)." + advice
        )
    if status is Status.DIVERGED:
        return f"diverged at t = {t_end:.6g} s: position error exceeded {bound:g} m." + advice
    return f"solver failed at t = {t_end:.6g} s: step size too small or non-finite state." + advice


def integrate_arrays(
    p: Array, y0: Array, breaks: Array, forces: Array, grid: Array, opts: Array
) -> tuple[int, Array, Array, NDArray[np.int64]]:
    """Run the compiled integrator on packed arrays (see :mod:`shiptrack.sim.compiled.params`).

    Returns
    -------
    status : int
        Integrator status code.
    t : ndarray (n,)
        Sample times: 0, the grid points reached, and an event time if any.
    Y : ndarray (n, 9)
        States ``[eta, nu, theta]`` at ``t``.
    stats : ndarray of int64 (N_STATS,)
        Counters, named by ``kernels.STAT_NAMES``.
    """
    ensure_fresh("continuous")  # once per process: no stale cache of the inlined equations
    m = grid.size
    out_t = np.empty(m + 1)
    out_y = np.empty((m + 1, _k.N_STATE))
    stats = np.zeros(_k.N_STATS, dtype=np.int64)
    err_max = np.zeros(3)
    status = _k.integrate(
        y0, p, breaks, forces, forces.shape[0], grid, opts, out_t, out_y, stats, err_max, True
    )
    global _MARKED
    if not _MARKED:  # the kernels are in numba's cache now (compiled or loaded)
        mark_compiled()
        _MARKED = True
    n = int(stats[_k.S_NOUT])
    return int(status), out_t[:n], out_y[:n], stats


def derived_arrays(t: Array, Y: Array, p: Array, breaks: Array, forces: Array) -> Array:
    """The output table of samples ``(t, Y)``: every signal of ``result.COLUMNS``.

    Runs :func:`shiptrack.sim.compiled.derived.derived_table` (reference,
    wrapped error, command of law (16), disturbance, ``xi`` of eq (25), ``V`` of
    eq (13)) into a new column-major (Fortran-ordered) array: each column
    contiguous, as :meth:`SimulationResult.from_table` wants it.

    Parameters
    ----------
    t : ndarray (n,)
        Sample times, s, non-decreasing.
    Y : ndarray (n, 9)
        States ``[eta, nu, theta]`` (``theta`` filter form).
    p, breaks, forces : ndarray
        As for :func:`integrate_arrays`.

    Returns
    -------
    ndarray (n, N_COLUMNS)
        The table, columns in the order of :data:`~shiptrack.sim.result.COLUMNS`.
    """
    ensure_fresh("continuous")  # derived.py is part of the continuous engine's cache
    table = np.empty((t.shape[0], _d.N_COLUMNS), order="F")
    _d.derived_table(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(Y, dtype=float),
                     p, breaks, forces, table.T)  # (N_COLUMNS, n), C-ordered
    return table


def result_of(
    scenario: Problem, t: Array, Y: Array, p: Array, breaks: Array, forces: Array,
    status: Status, stats: dict, start: float,
) -> SimulationResult:
    """Wrap raw samples ``[eta, nu, theta]`` as a :class:`SimulationResult`.

    The derived signals (reference, wrapped error, command of law (16), the
    disturbance, ``xi`` and ``V``) are computed in compiled code
    (:func:`derived_arrays`), from the shared inlined equations of law (16) the
    integrator evaluates; the result's fields are views into that one table
    (:meth:`SimulationResult.from_table`).  They agree with the readable
    engine's :meth:`SimulationResult.from_states` to rounding.
    """
    ctrl = scenario.controller
    message = _message(status, float(t[-1]), ctrl.k2, scenario.options.divergence_bound)
    table = derived_arrays(t, Y, p, breaks, forces)
    return SimulationResult.from_table(
        scenario, table, status=status, message=message,
        stats={**stats, "filter_form": "theta"}, wall_time=time.perf_counter() - start,
    )


@functools.lru_cache(maxsize=16)
def _grid(t_final: float, output_dt: float) -> Array:
    """:func:`~shiptrack.sim.continuous.output_grid`, kept: the integrator only reads it."""
    return output_grid(t_final, output_dt)


def simulate_fast(scenario: Problem) -> SimulationResult:
    """Simulate a scenario on the compiled fast path.

    The same closed loop as :func:`shiptrack.simulate` (plant (1), control law
    (16), filter (12) or (24)-(25) in the ``theta`` realisation, wrapped
    heading error, the same terminal events), integrated by the compiled
    Radau IIA method of :func:`shiptrack.sim.compiled.kernels.integrate`.  ``options.method``
    and ``options.filter_form`` are not used: the fast path always integrates
    the ``theta`` form, which for output feedback is the same trajectory as
    the literal ``xi`` filter (``xi`` is reported from ``theta - k2 e``).

    Parameters
    ----------
    scenario : Problem
        Its reference must be a :class:`~shiptrack.world.reference.Sinusoid`,
        :class:`~shiptrack.world.reference.Line` or a mission's
        :class:`~shiptrack.world.mission.Tabulated`, and it must not be a sampled-data
        scenario (see :func:`unsupported`).

    Raises
    ------
    TypeError
        For a scenario the fast path does not cover (:func:`unsupported`).

    Returns
    -------
    SimulationResult
        As from :func:`shiptrack.simulate`, with ``stats["method"] =
        "radau5-compiled"``.  Unlike the reference, every grid point is
        sampled, also those that fall on a disturbance breakpoint.
    """
    start = time.perf_counter()
    why = unsupported(scenario)
    if why is not None:
        raise TypeError(why)
    p, y0, breaks, forces, opts = scenario_arrays(scenario)
    grid = _grid(float(scenario.options.t_final), float(scenario.options.output_dt))
    code, t, Y, counters = integrate_arrays(p, y0, breaks, forces, grid, opts)
    stats: dict = {name: int(counters[i]) for i, name in enumerate(_k.STAT_NAMES[:-1])}
    stats.update(method=METHOD, filter_form="theta")
    return result_of(scenario, t, Y, p, breaks, forces, status_of(code), stats, start)


def warm_up() -> float:
    """Load (or compile, on the very first call) the kernels; returns seconds taken.

    Runs the compiled integrator once on a tiny problem, so that a later timed
    run measures no compilation.
    """
    start = time.perf_counter()
    ensure_fresh("continuous")
    p = np.zeros(_k.N_PARAMS)
    for off in (_k.P_M, _k.P_MINV, _k.P_D, _k.P_MC, _k.P_DC):
        p[off:off + 9] = np.eye(3).ravel()
    p[_k.P_K2] = -2.0
    breaks = np.array([0.0, 0.01])
    forces = np.zeros((1, 3))
    grid = np.array([0.0, 0.01])
    opts = np.array([1e-6, 1e-6, 1e300, 1e4, 0.0, 1e4, np.inf])
    y0 = np.zeros(_k.N_STATE)
    _, t, Y, _ = integrate_arrays(p, y0, breaks, forces, grid, opts)
    derived_arrays(t, Y, p, breaks, forces)
    return time.perf_counter() - start


def is_compiled() -> bool:
    """True when the compiled engine is in numba's on-disk cache (no JIT needed).

    Looks for the cache indexes of :func:`shiptrack.sim.compiled.kernels.integrate`
    and :func:`shiptrack.sim.compiled.derived.derived_table` (numba keeps them in
    ``__pycache__`` beside the modules, or under ``NUMBA_CACHE_DIR``).  A stale
    index (after the source changed) makes numba recompile once; that only
    happens after an upgrade.
    """
    for dispatcher in (_k.integrate, _d.derived_table):
        cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
        index = getattr(cache_file, "_index_path", None)
        if not (index and os.path.exists(index)):
            return False
    return True
