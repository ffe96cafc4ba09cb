"""When the compiled path runs: coverage, the compile marker, and ``engine = "auto"``.

Pure Python: importing this module does not import numba, so a run that is
going to use the reference simulator (cold cache, or a scenario the compiled
path does not cover) never pays numba's import and cache-loading time (about
0.3-0.5 s).

The marker is a small file written after the kernels are compiled into
numba's cache (:func:`mark_compiled`).  Its name hashes everything that
invalidates the compiled code (the source stamps of the engine's kernel module
and of the shared :mod:`shiptrack.sim.compiled.equations`, numba's install, the
Python version, ``NUMBA_CACHE_DIR``), so a stale marker is never trusted; when
it exists, :func:`compiled` still asks numba's own cache
(:func:`shiptrack.sim.compiled.api.is_compiled`) before saying yes.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from shiptrack.sim.compiled.cache import mark_compiled, marker_path
from shiptrack.sim.compiled.coverage import unsupported

if TYPE_CHECKING:
    from shiptrack.sim.problem import Problem

__all__ = [
    "unsupported", "compiled", "mark_compiled", "marker_path", "compiling",
    "release_compile_lock", "compile_in_background", "compile_if_missing",
]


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


#: A compile lock older than this is stale (a compile takes about 12 s).
_LOCK_MAX_AGE_S = 600.0


def _lock_path() -> Path | None:
    marker = marker_path()
    return None if marker is None else marker.with_name(marker.name + ".compiling")


def _lock_pid(lock: Path | None) -> int | None:
    """The pid in a compile lock younger than ``_LOCK_MAX_AGE_S``, else None."""
    if lock is None:
        return None
    try:
        pid = int(lock.read_text().strip() or 0)
        age = time.time() - lock.stat().st_mtime
    except (OSError, ValueError):
        return None
    if pid <= 0 or age > _LOCK_MAX_AGE_S:  # a crashed compiler's pid may be reused
        return None
    return pid


def release_compile_lock(pid: int) -> None:
    """Remove the compile lock if process ``pid`` holds it (the compiler, when done)."""
    lock = _lock_path()
    if lock is not None and _lock_pid(lock) == pid:
        try:
            lock.unlink()
        except OSError:
            pass


def compiling() -> bool:
    """True while a compiler started by :func:`compile_in_background` is still running."""
    pid = _lock_pid(_lock_path())
    if pid is None:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def compile_in_background() -> subprocess.Popen | None:
    """Compile the kernels into numba's cache in a detached child process.

    The child runs ``python -m shiptrack.sim.compiled.compile --quiet``
    (:func:`shiptrack.sim.compiled.api.warm_up`, then :func:`mark_compiled`) and
    exits; the caller does not wait for it.  Returns None, starting nothing,
    while an earlier one is still compiling (its pid is kept beside the marker).
    """
    if compiling():
        return None
    proc = subprocess.Popen(
        [sys.executable, "-m", "shiptrack.sim.compiled.compile", "--quiet"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    lock = _lock_path()
    if lock is not None:
        try:
            lock.parent.mkdir(parents=True, exist_ok=True)
            lock.write_text(f"{proc.pid}\n")
        except OSError:
            pass
    return proc


def compile_if_missing(scenario: Problem) -> bool:
    """Start :func:`compile_in_background` when ``scenario`` could use a cold fast path.

    ``shiptrack run`` calls this after it has written its outputs, so the
    first run after install does not share the CPU with the compiler.  Does
    nothing (returns False) when numba is missing, the scenario is not covered
    (:func:`unsupported`), the kernels are already compiled, a compiler is
    already running, or ``SHIPTRACK_NO_BACKGROUND_COMPILE`` is set.
    """
    group = "continuous" if getattr(scenario, "sampled", None) is None else "sampled"
    if (os.environ.get("SHIPTRACK_NO_BACKGROUND_COMPILE")
            or importlib.util.find_spec("numba") is None
            or unsupported(scenario) is not None or compiled(group)):
        return False
    return compile_in_background() is not None
