"""Compile the fast path's kernels into numba's on-disk cache.

``python -m shiptrack.sim.compiled.compile`` (or ``shiptrack compile``) does it in the
foreground, about 12 s once per install; ``shiptrack run`` starts it detached
when the cache is empty (:func:`shiptrack.sim.compiled.api.compile_in_background`).
"""

from __future__ import annotations

import argparse
import os

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Compile (or load) the kernels; print the seconds taken unless ``--quiet``."""
    parser = argparse.ArgumentParser(prog="python -m shiptrack.sim.compiled.compile")
    parser.add_argument("--quiet", action="store_true", help="print nothing")
    args = parser.parse_args(argv)
    from shiptrack.sim.compiled import policy
    from shiptrack.sim.compiled.api import is_compiled, warm_up

    was_cached = is_compiled()
    try:
        seconds = warm_up()
    finally:
        policy.release_compile_lock(os.getpid())
    if not args.quiet:
        state = "loaded from the cache" if was_cached else "compiled into the cache"
        print(f"shiptrack fast path {state} in {seconds:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
