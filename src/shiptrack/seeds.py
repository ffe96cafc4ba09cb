"""Deterministic per-run seeds for batches (pure numpy)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["derive_seeds"]


def derive_seeds(seed: int, n: int) -> NDArray[np.uint64]:
    """Seeds of runs ``0 .. n-1`` of a batch, derived from one batch seed.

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
