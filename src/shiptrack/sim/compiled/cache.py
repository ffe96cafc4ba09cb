"""The compile marker: whether numba's cache holds the kernels, answered without numba.

The marker is a small file written after the kernels are compiled into
numba's cache (:func:`mark_compiled`).  Its name hashes everything that
invalidates the compiled code (the source stamps of the engine's kernel
module *and* of the shared equations module, numba's install, the Python
version, ``NUMBA_CACHE_DIR``), so a stale marker is never trusted.

numba invalidates a function's disk cache only when the function's *own*
source file changes.  Both engines inline the shared equation kernels of
:mod:`shiptrack.sim.compiled.equations` (numba ``inline="always"``), so a
change to that file alone would leave numba loading stale machine code for
the engines.  :func:`ensure_fresh` closes that gap: called once per process
before an engine's first kernel call, it flushes numba's cache of every
dispatcher of the engine's modules when the marker for the current stamps is
missing, so numba recompiles them from the current sources (and the caller
then writes the new marker).

An engine's compiled code may span more than its kernel module: the
continuous engine's derived signals (:mod:`shiptrack.sim.compiled.derived`)
inline the shared equations and read ``kernels``' parameter layout, so that
module is listed in :data:`EXTRA_MODULES`: its source stamps the engine's
marker too, and its dispatchers are flushed with the kernel module's.

With the marker present, :func:`ensure_fresh` checks the cache instead
(:func:`check_cache`): an index or data file that numba cannot read (truncated,
overwritten) or an index entry whose data file is gone makes numba crash, or
recompile silently, on every later run; such a cache is discarded
(:func:`discard`) and rebuilt, with one warning line that says so.  Where numba
finds no writable cache folder at all, :func:`install_fallback_locator` lets it
import the kernels anyway and :func:`ensure_fresh` gives them no disk cache:
they are compiled in the process, with one warning line.

Importing this module does not import numba (:mod:`shiptrack.sim.compiled.policy`
relies on that); :func:`ensure_fresh` imports the engine's module only when
it has to flush.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import logging
import os
import sys
from pathlib import Path
from typing import Any

__all__ = [
    "marker_path", "mark_compiled", "ensure_fresh", "source_modules", "engine_modules",
    "stamped_modules", "KERNEL_MODULES", "EXTRA_MODULES", "SHARED_MODULES", "GROUPS",
    "ENTRY_POINTS", "check_cache", "discard", "install_fallback_locator", "disk_cache",
]

log = logging.getLogger("shiptrack.compiled")

#: The compiled engines and the module that holds each one's numba functions.
KERNEL_MODULES = {
    "continuous": "shiptrack.sim.compiled.kernels",
    "sampled": "shiptrack.sim.compiled.sampled_kernels",
}
#: Modules whose numba functions every engine inlines (``inline="always"``): each
#: engine's marker is stamped with their sources as well as with its own module's.
SHARED_MODULES: tuple[str, ...] = ("shiptrack.sim.compiled.equations",)
#: Further modules of an engine, compiled from its kernel module's constants and the
#: shared equations: stamped into its marker and flushed with its kernel module.
EXTRA_MODULES: dict[str, tuple[str, ...]] = {
    "continuous": ("shiptrack.sim.compiled.derived",),
    # the built-in blocks' compiled forms (they call the loop's reference and the shared
    # equations); the generated drivers of a pair are named by their sources instead
    # (shiptrack.sim.compiled.generated)
    "sampled": tuple(f"shiptrack.sim.compiled.blocks.{name}" for name in
                     ("_observer", "atan", "fullstate", "passive", "ekf", "highgain",
                      "propulsion", "qp_allocation", "pinv_allocation")),
}
GROUPS: tuple[str, ...] = tuple(KERNEL_MODULES)
#: The numba functions an engine's warm path loads from numba's cache (the others are
#: compiled into them): with the marker present, each must have a cache entry.
ENTRY_POINTS: dict[str, tuple[tuple[str, str], ...]] = {
    "continuous": (("shiptrack.sim.compiled.kernels", "integrate"),
                   ("shiptrack.sim.compiled.derived", "derived_table")),
    # the loop, compiled once for every controller and observer pair (run_batch calls
    # run_one, so a batch compiles it too)
    "sampled": (("shiptrack.sim.compiled.sampled_kernels", "run_one"),),
}

#: Groups :func:`ensure_fresh` has already checked in this process.
_CHECKED: set[str] = set()
#: Groups compiled without a disk cache in this process (no writable cache folder).
_NO_DISK: set[str] = set()


def source_modules(group: str = "continuous") -> tuple[str, ...]:
    """``group``'s kernel module and the shared modules it inlines (its own first)."""
    return (KERNEL_MODULES[group], *SHARED_MODULES)


def engine_modules(group: str = "continuous") -> tuple[str, ...]:
    """The modules that define ``group``'s numba dispatchers (what :func:`ensure_fresh`
    flushes): its kernel module, then :data:`EXTRA_MODULES`."""
    return (KERNEL_MODULES[group], *EXTRA_MODULES.get(group, ()))


def stamped_modules(group: str = "continuous") -> tuple[str, ...]:
    """Every module whose source ``group``'s compiled code is built from (the marker's
    stamps): :func:`source_modules`, then :data:`EXTRA_MODULES`."""
    return (*source_modules(group), *EXTRA_MODULES.get(group, ()))


def _stamp(path: str | None) -> str:
    if path is None:
        return "-"
    st = os.stat(path)
    return f"{path}:{st.st_mtime_ns}:{st.st_size}"


def marker_path(group: str = "continuous") -> Path | None:
    """Where the compile marker of ``group`` lives, or None when there is no writable place.

    ``group`` is ``"continuous"`` (the Radau IIA path) or ``"sampled"`` (the
    sampled-data loop); see :data:`KERNEL_MODULES`.  The name hashes the
    source stamps of :func:`stamped_modules` (the engine's module,
    :data:`SHARED_MODULES` and :data:`EXTRA_MODULES`).

    Beside numba's own cache: inside ``NUMBA_CACHE_DIR`` when it is set, else
    in ``shiptrack/sim/compiled/__pycache__`` (numba's in-tree cache), else in the
    user cache directory (``$XDG_CACHE_HOME/shiptrack`` or ``~/.cache/shiptrack``).
    """
    specs = [importlib.util.find_spec(name) for name in stamped_modules(group)]
    numba = importlib.util.find_spec("numba")
    if numba is None or any(spec is None or spec.origin is None for spec in specs):
        return None
    kernels = specs[0]
    cache_dir = os.environ.get("NUMBA_CACHE_DIR", "")
    stamps = [_stamp(spec.origin) for spec in specs]
    key = "|".join((*stamps, _stamp(numba.origin), sys.version, cache_dir))
    tag = "compiled" if group == "continuous" else f"compiled-{group}"
    name = f"shiptrack-{tag}-{hashlib.sha256(key.encode()).hexdigest()[:20]}"
    if cache_dir:
        candidates = [Path(cache_dir)]
    else:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        candidates = [Path(kernels.origin).parent / "__pycache__", Path(xdg) / "shiptrack"]
    for directory in candidates:
        probe = directory if directory.exists() else directory.parent
        if probe.is_dir() and os.access(probe, os.W_OK):
            return directory / name
    return None


def mark_compiled(group: str = "continuous") -> None:
    """Record that ``group``'s kernels are in numba's cache (after a compile or a load).

    Does nothing where the kernels run without a disk cache (:func:`disk_cache`).
    """
    path = marker_path(group)
    if path is None or group in _NO_DISK:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:
        pass  # no marker: compiled() then asks numba's cache every time


def _dispatchers(module: object) -> list:
    """The numba dispatchers defined in ``module`` (not those it imports), by name."""
    name = getattr(module, "__name__", None)
    found = []
    for _name, obj in sorted(vars(module).items()):
        py_func = getattr(obj, "py_func", None)
        if getattr(py_func, "__module__", None) != name:
            continue
        if callable(getattr(getattr(obj, "_cache", None), "flush", None)):
            found.append(obj)
    return found


def ensure_fresh(group: str = "continuous") -> bool:
    """Make numba's disk cache of ``group``'s kernels safe to load, once per process.

    Call once per process before the first kernel call of the engine
    (:func:`shiptrack.sim.compiled.api.integrate_arrays`,
    :func:`shiptrack.sim.compiled.sampled.run_packed` and the ``warm_up``
    functions do).  In that order:

    * Where numba found no writable cache folder (its last resort is
      :func:`install_fallback_locator`'s), the engine's functions get no disk
      cache at all (numba's ``NullCache``): they are compiled in this process,
      and one warning line says so (:func:`disk_cache` is then False).
    * When the marker for the current source stamps (:func:`marker_path`) does
      not exist, every numba dispatcher defined in the engine's modules
      (:func:`engine_modules`: :data:`KERNEL_MODULES`, then :data:`EXTRA_MODULES`)
      gets its cache flushed (``dispatcher._cache.flush()``: numba empties its
      cache index), so numba recompiles them from the current sources, those of
      the inlined :mod:`shiptrack.sim.compiled.equations` included; the caller
      then writes the marker (:func:`mark_compiled`).
    * With the marker present (or where no marker can be written), the cache is
      checked (:func:`check_cache`); what numba could not load (a truncated or
      overwritten file, an index entry whose data file is gone, an entry point
      without a cache entry) is discarded (:func:`discard`), with one warning
      line, and numba rebuilds it on the first call.

    Later calls in the same process do nothing.

    Returns
    -------
    bool
        True when it flushed or discarded anything.
    """
    if group in _CHECKED:
        return False
    _CHECKED.add(group)
    if not _give_no_disk_cache(group):
        return False
    path = marker_path(group)
    if path is not None and not path.exists():
        dispatchers = [d for name in engine_modules(group)
                       for d in _dispatchers(importlib.import_module(name))]
        for dispatcher in dispatchers:
            index = getattr(getattr(dispatcher._cache, "_cache_file", None), "_index_path",
                            None)
            if index is not None and not os.path.exists(index):
                continue  # nothing cached (an inlined helper never compiled on its own)
            try:
                dispatcher._cache.flush()
            except OSError:
                # an unwritable cache cannot be flushed: do not load from it in this process
                from numba.core.caching import NullCache

                dispatcher._cache = NullCache()
        return True
    problems = check_cache(group)
    if not problems:
        return False
    where = _cache_dir(problems[0][0])
    log.warning(
        f"shiptrack: numba's cache of the compiled {group} engine in {where} is corrupt or "
        f"incomplete ({problems[0][1]}{f'; {len(problems) - 1} more' if len(problems) > 1 else ''}"
        "): discarded it; it is compiled again now and cached for later runs")
    discard(group, [d for d, _ in problems])
    return True


def disk_cache(group: str = "continuous") -> bool:
    """False when ``group``'s kernels run without numba's disk cache in this process.

    That is where numba found no writable cache folder (``NUMBA_CACHE_DIR``, the
    package's ``__pycache__``, the user cache directory): :func:`ensure_fresh`
    then compiles the engine in the process, every run.
    """
    return group not in _NO_DISK


#: numba's last-resort cache locator, once :func:`install_fallback_locator` made it.
_FALLBACK: Any = None


def install_fallback_locator() -> None:
    """Let numba import ``cache=True`` functions where it finds no writable cache folder.

    numba refuses to define a ``cache=True`` function when none of its cache
    locators finds a writable folder (``RuntimeError: cannot cache function``),
    so the compiled engines could not even be imported.  This appends a last
    locator to numba's list that always accepts; :func:`ensure_fresh` then gives
    the functions it placed no disk cache at all.  Call it before the kernel
    modules are imported (:func:`shiptrack.sim.compiled.policy.ensure_compiled`
    does); it imports numba, and a second call does nothing.
    """
    global _FALLBACK
    if _FALLBACK is not None:
        return
    import tempfile

    from numba.core import caching

    class NoDiskLocator(caching._CacheLocator):
        """numba's last resort here: a folder that is never written (see ensure_fresh)."""

        def __init__(self, py_func: Any, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._path = os.path.join(tempfile.gettempdir(), "shiptrack-no-numba-cache")

        def ensure_cache_path(self) -> None:
            raise OSError("numba has no writable cache folder")

        def get_cache_path(self) -> str:
            return self._path

        def get_source_stamp(self) -> str:
            return "no-disk-cache"

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> NoDiskLocator:
            return cls(py_func, py_file)

    caching.CacheImpl._locator_classes.append(NoDiskLocator)
    _FALLBACK = NoDiskLocator


def _stamped_dispatchers(group: str) -> list:
    """The numba dispatchers of every module ``group``'s compiled code is built from."""
    return [d for name in stamped_modules(group)
            for d in _dispatchers(importlib.import_module(name))]


def _give_no_disk_cache(group: str) -> bool:
    """``NullCache`` for ``group``'s functions that numba placed with the fallback locator.

    Returns False (and warns once) when it did: there is no disk cache to check.
    """
    if _FALLBACK is None:
        return True
    from numba.core.caching import NullCache

    placed = [d for d in _stamped_dispatchers(group)
              if isinstance(getattr(getattr(d._cache, "_impl", None), "_locator", None),
                            _FALLBACK)]
    for dispatcher in placed:
        dispatcher._cache = NullCache()
    if not placed:
        return True
    _NO_DISK.add(group)
    log.warning(
        f"shiptrack: numba finds no writable cache folder (NUMBA_CACHE_DIR, the package's "
        f"__pycache__, the user cache directory): the compiled {group} engine is compiled in "
        "this process, without a disk cache, on every run")
    return False


def _cache_file(dispatcher: Any) -> Any:
    """numba's ``IndexDataCacheFile`` of ``dispatcher``, or None (no disk cache, a fake)."""
    f = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    needed = ("_index_path", "_load_index", "_load_data")
    return f if all(hasattr(f, name) for name in needed) else None


def _cache_dir(dispatcher: Any) -> str:
    f = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    index = getattr(f, "_index_path", None)
    return os.path.dirname(index) if index else "(unknown folder)"


def check_cache(group: str = "continuous") -> list[tuple[Any, str]]:
    """What of numba's disk cache of ``group`` numba could not load, and why.

    Reads every cache index of the engine's functions (:func:`stamped_modules`)
    and every data file an index names, as numba reads them (unpickling,
    without rebuilding the machine code), and checks that each function of
    :data:`ENTRY_POINTS` has an entry.  numba itself crashes on an unreadable
    file (``UnpicklingError: pickle data was truncated``), on every later run.

    Returns
    -------
    list of (dispatcher, str)
        Each function whose cache is bad, with the reason (``"kernels.integrate-
        1174.py311.1.nbc is unreadable (UnpicklingError: ...)"``); empty when
        the cache is sound.
    """
    problems: list[tuple[Any, str]] = []
    for dispatcher in _stamped_dispatchers(group):
        why = _unreadable(dispatcher)
        if why is not None:
            problems.append((dispatcher, why))
    seen = {id(d) for d, _ in problems}
    for module_name, name in ENTRY_POINTS.get(group, ()):
        try:
            dispatcher = getattr(importlib.import_module(module_name), name)
        except (ImportError, AttributeError):
            continue
        f = _cache_file(dispatcher)
        if f is None or id(dispatcher) in seen:
            continue
        if not os.path.exists(f._index_path) or not f._load_index():
            problems.append((dispatcher, f"{name} has no cache entry"))
    return problems


def _unreadable(dispatcher: Any) -> str | None:
    """Why numba could not load ``dispatcher``'s cache files, or None."""
    f = _cache_file(dispatcher)
    if f is None or not os.path.exists(f._index_path):
        return None
    try:
        overloads = f._load_index()
    except Exception as exc:  # noqa: BLE001 - whatever numba would raise
        return f"{os.path.basename(f._index_path)} is unreadable ({type(exc).__name__}: {exc})"
    for data_name in dict(overloads).values():
        try:
            f._load_data(data_name)
        except FileNotFoundError:
            return f"{data_name} is missing"
        except Exception as exc:  # noqa: BLE001
            return f"{data_name} is unreadable ({type(exc).__name__}: {exc})"
    return None


def discard(group: str = "continuous", dispatchers: list | None = None) -> None:
    """Empty numba's disk cache of ``dispatchers`` (default: all of ``group``'s).

    Each index is rewritten empty (numba's ``flush``) and the data files of the
    function are removed, so numba compiles it afresh on its next call and
    caches the new code.  A function whose cache cannot be rewritten gets no
    disk cache in this process (numba's ``NullCache``).  The marker is kept: the
    cache still belongs to the current sources.
    """
    import glob

    if dispatchers is None:
        dispatchers = _stamped_dispatchers(group)
    for dispatcher in dispatchers:
        f = _cache_file(dispatcher)
        if f is None:
            continue
        try:
            dispatcher._cache.flush()
            base = os.path.basename(f._index_path)[: -len(".nbi")]
            for data in glob.glob(os.path.join(glob.escape(os.path.dirname(f._index_path)),
                                               glob.escape(base) + ".*.nbc")):
                os.unlink(data)
        except OSError:
            from numba.core.caching import NullCache

            dispatcher._cache = NullCache()
