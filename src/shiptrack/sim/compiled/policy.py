"""When the compiled path runs: coverage, compiling in the foreground, the compile marker.

``engine = "auto"`` runs every scenario the compiled engine covers
(:func:`unsupported`) on it, whatever the state of numba's cache: the choice
depends on the scenario alone, so the same command writes the same bytes on a
cold and on a warm cache.  :func:`ensure_compiled` loads the engine from
numba's cache, or compiles it in the foreground the first time (one line says
so, and a spinner runs on a terminal), repairs a corrupt cache
(:func:`shiptrack.sim.compiled.cache.ensure_fresh`) and, where numba has no
writable cache folder, compiles in the process without one.

Importing this module does not import numba; :func:`compiled` answers whether the
cache holds an engine from the compile marker alone.  The marker is a small file
written after the kernels are compiled into numba's cache (:func:`mark_compiled`).
Its name hashes everything that invalidates the compiled code (the source stamps of
the engine's kernel module and of the shared :mod:`shiptrack.sim.compiled.equations`,
numba's install, the Python version, ``NUMBA_CACHE_DIR``), so a stale marker is never
trusted; when it exists, :func:`compiled` still asks numba's own cache
(:func:`shiptrack.sim.compiled.api.is_compiled`) before saying yes.

There is no background compiler: a cache filled behind a user's back would make
the first runs and the later ones differ in how long they take, not in what they
write, and it would leave a process running after the command ended.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
from contextlib import nullcontext
from typing import Any

from shiptrack.sim.compiled.cache import mark_compiled, marker_path
from shiptrack.sim.compiled.coverage import unsupported

__all__ = [
    "unsupported", "compiled", "mark_compiled", "marker_path", "ensure_compiled",
    "COMPILE_SECONDS",
]

log = logging.getLogger("shiptrack.compiled")

#: The engine modules whose ``warm_up()`` compiles (or loads) each group.
_WARM_UP = {
    "continuous": "shiptrack.sim.compiled.api",
    "sampled": "shiptrack.sim.compiled.sampled",
}
#: About how long a foreground compile takes, for the line that announces it.  Measured
#: on an empty ``NUMBA_CACHE_DIR`` on a 2-core VM (numba 0.68, Python 3.11, other jobs
#: running): ``time shiptrack run paper-fig1`` 14.0 s cold (13.7 s of CPU) against 1.5 s
#: warm; ``python -m shiptrack.sim.compiled.compile`` 78 s for the sampled-data loop
#: (44 s of CPU: one core compiles) before issue 19; since then (the loop compiled once
#: for every controller and observer, scripts/bench_compiled_blocks.py) a cold
#: ``shiptrack run realistic-monohull`` takes 26 s of CPU (57 s wall with the 2 cores
#: loaded 3.5x by other jobs; 39 s at load 1.6 before the tick pieces were inlined).
COMPILE_SECONDS = {"continuous": "15-30 s", "sampled": "25-45 s"}
_NAMES = {"continuous": "continuous loop (Radau IIA)", "sampled": "sampled-data loop"}
#: Groups :func:`ensure_compiled` made ready in this process.
_READY: dict[str, str] = {}


def compiled(group: str = "continuous") -> bool:
    """True when ``group``'s compiled engine is in numba's on-disk cache.

    ``group``: ``"continuous"`` or ``"sampled"``.  Without a marker
    (:func:`marker_path`) this answers False without importing numba; with one
    it confirms with the engine's ``is_compiled`` (numba's own cache index).
    Where no marker can be written it always asks numba.
    """
    if importlib.util.find_spec("numba") is None:
        return False
    path = marker_path(group)
    if path is not None and not path.exists():
        return False
    if group == "sampled":
        from shiptrack.sim.compiled import sampled

        return sampled.is_compiled()
    from shiptrack.sim.compiled import api

    return api.is_compiled()


def _notice(message: str) -> None:
    """One line for the user: through the ``shiptrack`` logger, else on stderr."""
    if logging.getLogger("shiptrack").hasHandlers():
        log.info(message)
    else:  # a library call with no logging set up: still say why it is slow
        print(message, file=sys.stderr, flush=True)


def ensure_compiled(group: str = "continuous", *, announce: bool = True, problem: Any = None,
                    batch: bool = False) -> str:
    """Make ``group``'s compiled engine ready in this process; compile it if need be.

    Loads the kernels from numba's disk cache, or compiles them in the
    foreground the first time (about :data:`COMPILE_SECONDS`; one line says so,
    and :func:`shiptrack.progress.bar` shows a spinner on a terminal), then
    writes the marker.  On the way :func:`shiptrack.sim.compiled.cache.ensure_fresh`
    discards a stale or corrupt cache (one line says so) and, where numba has no
    writable cache folder, gives the kernels no disk cache (one line says so):
    the engine is still the compiled one.  Should loading from the cache fail
    all the same, the cache is discarded and the kernels compiled afresh, once.
    Later calls in the same process return at once.

    Parameters
    ----------
    group : {"continuous", "sampled"}
        The engine.
    announce : bool
        Print the line that announces a foreground compile (``shiptrack compile``
        prints its own).
    problem : Scenario, optional
        ``"sampled"``: the scenario about to run, whose controller and observer
        driver is compiled (:func:`shiptrack.sim.compiled.sampled.warm_up`); default
        the atan law's.
    batch : bool
        ``"sampled"``: compile the batch driver (``run_batch``) instead of the
        single-run one.

    Returns
    -------
    str
        ``"loaded"`` (from the cache), ``"compiled"`` (into the cache),
        ``"repaired"`` (a corrupt cache discarded, then compiled) or ``"compiled
        without a disk cache"``; later calls return the first call's answer.
    """
    if group in _READY:
        return _READY[group]
    from shiptrack.progress import bar
    from shiptrack.sim.compiled import cache

    cache.install_fallback_locator()  # before the kernel modules are imported
    module = importlib.import_module(_WARM_UP[group])
    marker = marker_path(group)
    had_marker = marker is not None and marker.exists()
    repaired = cache.ensure_fresh(group) and had_marker  # else: flushed a stale cache
    cold = not cache.disk_cache(group) or bool(cache.check_cache(group))

    def warm() -> None:
        if group == "sampled":
            module.warm_up(problem=problem, batch=batch)
        else:
            module.warm_up()

    name = _NAMES.get(group, group)
    if cold and announce:
        _notice(f"shiptrack: compiling the compiled {name} once (about "
                f"{COMPILE_SECONDS.get(group, '10-40 s')}); later runs load it from "
                "numba's cache" if cache.disk_cache(group) else
                f"shiptrack: compiling the compiled {name} (about "
                f"{COMPILE_SECONDS.get(group, '10-40 s')}), without a disk cache")
    try:
        with bar(f"compiling the {name}") if cold else nullcontext():
            warm()
    except Exception as exc:
        if cold:
            raise  # compiled afresh: a genuine error, not the cache
        log.warning(f"shiptrack: loading the compiled {name} from numba's cache failed "
                    f"({type(exc).__name__}: {exc}): discarded the cache, compiling it "
                    f"again (about {COMPILE_SECONDS.get(group, '10-40 s')})")
        cache.discard(group)
        with bar(f"compiling the {name}"):
            warm()
        cold = repaired = True
    if not cache.disk_cache(group):
        state = "compiled without a disk cache"
    else:
        mark_compiled(group)
        state = "repaired" if repaired else "compiled" if cold else "loaded"
    _READY[group] = state
    return state
