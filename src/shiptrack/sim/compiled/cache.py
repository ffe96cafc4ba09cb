"""The compile marker: whether numba's cache holds the kernels, answered without numba.

The marker is a small file written after the kernels are compiled into
numba's cache (:func:`mark_compiled`).  Its name hashes everything that
invalidates numba's cache (the source stamp of the engine's kernel module,
numba's install, the Python version, ``NUMBA_CACHE_DIR``), so a stale marker is
never trusted.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

__all__ = ["marker_path", "mark_compiled", "KERNEL_MODULES", "GROUPS"]

#: The compiled engines and the module that holds each one's numba functions; each
#: has its own marker, stamped with its module's source.
KERNEL_MODULES = {
    "continuous": "shiptrack.sim.compiled.kernels",
    "sampled": "shiptrack.sim.compiled.sampled_kernels",
}
GROUPS: tuple[str, ...] = tuple(KERNEL_MODULES)


def _stamp(path: str | None) -> str:
    if path is None:
        return "-"
    st = os.stat(path)
    return f"{path}:{st.st_mtime_ns}:{st.st_size}"


def marker_path(group: str = "continuous") -> Path | None:
    """Where the compile marker of ``group`` lives, or None when there is no writable place.

    ``group`` is ``"continuous"`` (the Radau IIA path) or ``"sampled"`` (the
    sampled-data loop); see :data:`KERNEL_MODULES`.

    Beside numba's own cache: inside ``NUMBA_CACHE_DIR`` when it is set, else
    in ``shiptrack/sim/compiled/__pycache__`` (numba's in-tree cache), else in the
    user cache directory (``$XDG_CACHE_HOME/shiptrack`` or ``~/.cache/shiptrack``).
    """
    kernels = importlib.util.find_spec(KERNEL_MODULES[group])
    numba = importlib.util.find_spec("numba")
    if kernels is None or numba is None or kernels.origin is None:
        return None
    cache_dir = os.environ.get("NUMBA_CACHE_DIR", "")
    key = "|".join((_stamp(kernels.origin), _stamp(numba.origin), sys.version, cache_dir))
    tag = "compiled" if group == "continuous" else f"compiled-{group}"
    name = f"shiptrack-{tag}-{hashlib.sha256(key.encode()).hexdigest()[:20]}"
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


def mark_compiled(group: str = "continuous") -> None:
    """Record that ``group``'s kernels are in numba's cache (after a compile or a load)."""
    path = marker_path(group)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:
        pass  # no marker: compiled() then asks numba's cache every time
