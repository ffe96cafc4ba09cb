"""Atomic file writes: a temporary name in the same folder, fsync, rename.

A reader (or a later run) never sees half a file, and an interrupted write
leaves the old file as it was.  Used by every file shiptrack writes.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write"]


def atomic_write(path: Path, write: Callable[[Path], None], *, keep_suffix: bool = False) -> None:
    """Call ``write(tmp)`` on a temporary path beside ``path``, fsync it, rename it to ``path``.

    On any exception (Ctrl-C included) the temporary file is removed and
    ``path`` is left as it was.  Symbolic links are never followed: a link at
    ``path`` is replaced by the file, not written through, and a leftover at the
    temporary name is removed first.  ``keep_suffix``: the temporary name ends
    in ``path``'s suffix too, for a writer that takes the format from the name.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    if keep_suffix:  # for writers that take the format from the name (ffmpeg)
        tmp = tmp.with_name(tmp.name + path.suffix)
    try:
        tmp.unlink(missing_ok=True)  # removes a link itself, never its target
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
