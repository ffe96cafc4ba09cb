"""Compile the fast path's kernels into numba's on-disk cache.

``python -m shiptrack.sim.compiled.compile`` (or ``shiptrack compile``) does it in the
foreground, once per install: 15-30 s for the continuous loop and 25-45 s for the
sampled-data loop on a 2-core machine.  Any run that needs an engine not cached yet
compiles it in the foreground as well
(:func:`shiptrack.sim.compiled.policy.ensure_compiled`); this fills the cache ahead,
e.g. in a container build.  A corrupt or partial cache is discarded and rebuilt, one
line saying so; where numba has no writable cache folder the kernels are compiled in
this process only, one line saying so.
"""

from __future__ import annotations

import argparse
import time

__all__ = ["main"]

_STATES = {
    "loaded": "loaded from the cache",
    "compiled": "compiled into the cache",
    "repaired": "cache repaired (a corrupt part discarded and compiled again)",
    "compiled without a disk cache": "compiled in this process (no writable cache folder)",
}


def main(argv: list[str] | None = None) -> int:
    """Compile (or load) both engines' kernels; print the seconds taken unless ``--quiet``.

    Parameters
    ----------
    argv : list of str, optional
        ``["--quiet"]`` prints nothing; ``["--only", "continuous"]`` (or
        ``"sampled"``) does one engine.

    Returns
    -------
    int
        0 (an error raises).
    """
    parser = argparse.ArgumentParser(prog="python -m shiptrack.sim.compiled.compile")
    parser.add_argument("--quiet", action="store_true", help="print nothing")
    parser.add_argument("--only", choices=("continuous", "sampled"), default=None,
                        help="compile one engine only")
    args = parser.parse_args(argv)
    from shiptrack.progress import set_quiet
    from shiptrack.sim.compiled import policy

    if args.quiet:
        set_quiet(True)

    groups = ("continuous", "sampled") if args.only is None else (args.only,)
    for group in groups:  # the continuous path first: auto uses it soonest
        start = time.perf_counter()
        state = policy.ensure_compiled(group, announce=False)
        seconds = time.perf_counter() - start
        if not args.quiet:
            print(f"shiptrack compiled {policy._NAMES[group]}: {_STATES[state]} in "
                  f"{seconds:.2f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
