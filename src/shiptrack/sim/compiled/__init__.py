"""Compiled fast path for the closed loop: single runs and parallel batches.

The reference simulator :func:`shiptrack.sim.continuous.simulate_reference` is readable numpy/scipy.
This package computes the same closed loop (paper eqs 1, 12, 16 with the
corrections of ``docs/paper-errata.md``, in the well-conditioned ``theta``
filter form) with ``numba``-compiled kernels and a compiled Radau IIA
integrator whose inner loop never returns to Python, and runs many
simulations in parallel over the machine's cores.

Public functions
----------------
:func:`simulate_fast`
    One scenario, returns a :class:`~shiptrack.sim.result.SimulationResult`.
:func:`simulate_batch`
    Many scenarios in one call, in parallel; returns a :class:`BatchResult`.
:func:`monte_carlo`
    Scenarios in the style of the paper's Figure 2 with seeded random initial
    poses and disturbances (:func:`derive_seeds` gives the per-run seeds).
:func:`available`
    Whether numba can be imported (the fast path needs it).

numba is imported on first use only, so ``import shiptrack.sim.compiled`` is cheap
and works without numba; the kernels are compiled once and cached on disk
(``cache=True``), never per run.
"""

from __future__ import annotations

import importlib.util
from typing import TYPE_CHECKING, Any

from shiptrack.seeds import derive_seeds
from shiptrack.sim.compiled.coverage import unsupported

if TYPE_CHECKING:
    from shiptrack.sim.compiled.api import is_compiled, simulate_fast, warm_up
    from shiptrack.sim.compiled.batch import BatchResult, monte_carlo, simulate_batch

__all__ = [
    "available",
    "simulate_fast",
    "unsupported",
    "is_compiled",
    "simulate_batch",
    "monte_carlo",
    "BatchResult",
    "derive_seeds",
    "warm_up",
]

_LAZY = {
    "simulate_fast": "shiptrack.sim.compiled.api",
    "is_compiled": "shiptrack.sim.compiled.api",
    "warm_up": "shiptrack.sim.compiled.api",
    "simulate_batch": "shiptrack.sim.compiled.batch",
    "monte_carlo": "shiptrack.sim.compiled.batch",
    "BatchResult": "shiptrack.sim.compiled.batch",
}


def available() -> bool:
    """True when numba is installed, so that the fast path can run."""
    return importlib.util.find_spec("numba") is not None


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        if not available():
            raise ImportError(
                "shiptrack.sim.compiled needs numba (pip install numba); "
                "use shiptrack.sim.continuous for the reference simulator"
            )
        module = importlib.import_module(_LAZY[name])
        return getattr(module, name)
    raise AttributeError(f"module 'shiptrack.sim.compiled' has no attribute {name!r}")
