"""Compiled form of the clipped pseudo-inverse thrust allocation, its own module.

The readable form is :class:`shiptrack.control.allocators.PseudoInverseAllocation`:
``f = clip(W^-1 B^T (B W^-1 B^T)^+ tau, max(f_min, f_0 - fdot h), min(f_max, f_0 +
fdot h))`` at the layout's fixed angles (Fossen 2021 ch. 11.2; MSS
``allocPseudoinverse.m``; rudders amidships, their forward column ``b(0)``,
:func:`~shiptrack.world.thrusters.allocation_matrix`).  The angles never change, so the
``r x 3`` matrix
``P = W^-1 B^T (B W^-1 B^T)^+`` is formed once, by the readable allocator's own
arithmetic (:func:`pack`), and :func:`step` is ``P tau`` and the two clips.

``params``: ``[r, h, P (r x 3, row-major), f_min (r), f_max (r), fdot (r)]``; the state
is the last commands: thrusts (r, N) and angles (r, rad).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

__all__ = ["step", "pack", "form"]


@njit(cache=True)
def step(state: np.ndarray, y: np.ndarray, t: float, params: np.ndarray,
         out_command: np.ndarray, out_state: np.ndarray) -> None:
    """One tick [``PseudoInverseAllocation.step``]: ``y`` the demand (N, N, N m);
    ``out_command`` thrusts (r, N) then angles (r, rad)."""
    r = int(params[0])
    h = params[1]
    P = params[2:2 + 3 * r]
    lo = params[2 + 3 * r:2 + 4 * r]
    hi = params[2 + 4 * r:2 + 5 * r]
    fdot = params[2 + 5 * r:2 + 6 * r]
    finite = math.isfinite(y[0]) and math.isfinite(y[1]) and math.isfinite(y[2])
    for i in range(r):
        f0 = state[i]
        if finite:
            f = P[3 * i] * y[0] + P[3 * i + 1] * y[1] + P[3 * i + 2] * y[2]
            step_ = fdot[i] * h
            if math.isfinite(step_):
                f = min(max(f, f0 - step_), f0 + step_)
            f = min(max(f, lo[i]), hi[i])
        else:
            f = f0
        out_command[i] = f
        out_state[i] = f
        out_command[r + i] = state[r + i]
        out_state[r + i] = state[r + i]


def pack(block: Any) -> np.ndarray:
    """``params`` of a ``PseudoInverseAllocation`` (module docstring)."""
    from shiptrack.world.thrusters import allocation_matrix

    L = block.layout
    r = len(L.thrusters)
    B = allocation_matrix(L, L.angles())
    w_inv = 1.0 / (np.ones(r) if block.weights is None else np.asarray(block.weights, float))
    P = w_inv[:, None] * (B.T @ np.linalg.pinv((B * w_inv) @ B.T))
    lo, hi = L.thrust_limits()
    fdot = np.array([t.thrust_rate for t in L.thrusters], dtype=float)
    return np.ascontiguousarray(np.concatenate([[r, block.period], P.ravel(), lo, hi, fdot]))


def form(block: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a ``PseudoInverseAllocation``."""
    from shiptrack.blocks import CompiledForm

    first = block.initial_state()
    state = np.concatenate([first.thrust, first.angles]).astype(float)
    return CompiledForm(step, pack(block), state.size, initial_state=state)
