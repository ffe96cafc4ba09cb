"""Deterministic per-run seeds for batches (pure numpy): the project's one seed derivation.

Everything random in shiptrack takes an integer seed.  A batch, a comparison or
a sweep derives every run's seeds from one batch seed with
``numpy.random.SeedSequence``: run ``i``'s seeds depend only on the batch seed
and ``i`` (and, for :func:`derive_key_seeds`, the key's name), never on the
number of runs, the threads or the order of execution.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["derive_seeds", "derive_key_seeds"]


def derive_seeds(seed: int, n: int) -> NDArray[np.uint64]:
    """Seeds of runs ``0`` to ``n - 1`` of a batch, derived from one batch seed.

    Run ``i`` gets the first 64-bit word of ``SeedSequence(seed,
    spawn_key=(i,))``, the child that ``SeedSequence(seed).spawn`` would give
    it.  The seed of run ``i`` depends only on ``seed`` and ``i``: it does not
    change with ``n``, with the thread count, or with the order of execution.

    Parameters
    ----------
    seed : int
        Batch seed, >= 0.
    n : int
        Number of runs.

    Returns
    -------
    ndarray of uint64, shape (n,)
    """
    if seed < 0 or n < 0:
        raise ValueError(f"seed and n must be >= 0, got seed={seed}, n={n}")
    return np.array(
        [
            np.random.SeedSequence(seed, spawn_key=(i,)).generate_state(1, np.uint64)[0]
            for i in range(n)
        ],
        dtype=np.uint64,
    )


def derive_key_seeds(seed: int, n: int, keys: Sequence[str]) -> dict[str, NDArray[np.int64]]:
    """Seeds of runs ``0`` to ``n - 1`` for each named seed key (``"gnss.seed"``, ...).

    Run ``i``'s seed for ``key`` is the first 64-bit word of ``SeedSequence(seed,
    spawn_key=(i, crc32(key)))`` shifted right by one bit, so that it fits a TOML
    integer and a run can be repeated alone with ``--set key=value``.  A key's
    seeds do not depend on which other keys are derived (the key's name, not its
    position, picks the stream), and differ from :func:`derive_seeds` (whose
    streams have a one-element spawn key).

    Returns
    -------
    dict of str to ndarray of int64, shape (n,)
    """
    if seed < 0 or n < 0:
        raise ValueError(f"seed and n must be >= 0, got seed={seed}, n={n}")
    out = {}
    for key in keys:
        tag = zlib.crc32(key.encode())
        out[key] = np.array(
            [int(np.random.SeedSequence(seed, spawn_key=(i, tag)).generate_state(1, np.uint64)[0]
                 >> np.uint64(1)) for i in range(n)],
            dtype=np.int64,
        )
    return out
