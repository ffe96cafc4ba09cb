"""The compile marker: whether numba's cache holds the kernels, answered without numba.

The marker is a small file written after the kernels are compiled into
numba's cache (:func:`mark_compiled`).  Its name hashes everything that
invalidates numba's cache (the source stamp of every compiled-kernel module,
numba's install, the Python version, ``NUMBA_CACHE_DIR``), so a stale marker is
never trusted.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

__all__ = ["marker_path", "mark_compiled", "KERNEL_MODULES"]

#: The modules whose numba functions are cached; each is stamped into the marker.
KERNEL_MODULES = ("shiptrack.sim.compiled.kernels", "shiptrack.sim.compiled.sampled_kernels")


def _stamp(path: str | None) -> str:
    if path is None:
        return "-"
    st = os.stat(path)
    return f"{path}:{st.st_mtime_ns}:{st.st_size}"


def marker_path() -> Path | None:
    """Where the compile marker lives, or None when there is no writable place.

    Beside numba's own cache: inside ``NUMBA_CACHE_DIR`` when it is set, else
    in ``shiptrack/sim/compiled/__pycache__`` (numba's in-tree cache), else in the
    user cache directory (``$XDG_CACHE_HOME/shiptrack`` or ``~/.cache/shiptrack``).
    """
    kernels = importlib.util.find_spec(KERNEL_MODULES[0])
    numba = importlib.util.find_spec("numba")
    if kernels is None or numba is None or kernels.origin is None:
        return None
    cache_dir = os.environ.get("NUMBA_CACHE_DIR", "")
    sources = [importlib.util.find_spec(m) for m in KERNEL_MODULES]
    stamps = [_stamp(spec.origin) for spec in sources if spec is not None]
    key = "|".join((*stamps, _stamp(numba.origin), sys.version, cache_dir))
    name = f"shiptrack-compiled-{hashlib.sha256(key.encode()).hexdigest()[:20]}"
    if cache_dir:
        candidates = [Path(cache_dir)]
    else:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        candidates = [Path(kernels.origin).parent / "__pycache__", Path(xdg) / "shiptrack"]
    for directory in candidates:
        probe = directory if directory.exists() else directory.parent
        if os.access(probe, os.W_OK):
            return directory / name
    return None


def mark_compiled() -> None:
    """Record that the kernels are in numba's cache (after a compile or a cache load)."""
    path = marker_path()
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:
        pass  # no marker: compiled() then asks numba's cache every time
