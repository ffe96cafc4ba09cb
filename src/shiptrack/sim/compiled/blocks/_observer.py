"""What the compiled observers share: the layout of their state and parameters, the
innovation, the first lines of an update.

The compiled observers (:mod:`shiptrack.sim.compiled.blocks.passive`,
:mod:`~shiptrack.sim.compiled.blocks.ekf`, :mod:`~shiptrack.sim.compiled.blocks.highgain`)
have the array signature of :mod:`shiptrack.blocks` (``CompiledForm``):
``update(state, y, command, t, params, out_estimate, out_state)`` with
``y = [x, y, psi, r]`` (NaN: missing) and ``out_estimate = [x, y, psi, u, v, r]``.

Parameters (``OB_*``): the observer's nominal ``M``, ``M^-1``, ``D`` (row-major),
its period, then each observer's own entries from ``OB_OWN``.  State (``OS_*``):
a started flag, (unused), the last estimate ``eta`` (3) and ``nu`` (3), the count of
ticks with a missing channel (``observer.n_predicted``), then the observer's own
state from ``OS_X``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from shiptrack.sim.compiled.equations import wrap_angle

__all__ = ["innovation", "begin", "finish", "pack_model", "diag3", "scratch"]

OB_M = 0
OB_MINV = 9
OB_D = 18
OB_H = 27
OB_OWN = 28

OS_FLAG = 0
OS_T = 1
OS_ETA = 2
OS_NU = 5
OS_NPRED = 8
OS_X = 9


@intrinsic
def scratch(typingctx, n, dtype):
    """``scratch(n, dtype)`` in a numba function: a pointer to ``n`` uninitialised items
    of ``dtype`` (``np.float64``, ``np.int64``, ``np.bool_``) on the calling function's
    stack, valid until it returns; ``numba.carray(scratch(9, np.float64), (3, 3))``
    views it as an array.

    An LLVM ``alloca`` in the caller's entry block (``cgutils.alloca_once``), so a
    call inside a loop reuses the same memory: unlike ``np.empty`` it allocates
    nothing on the heap (no NRT ``MemInfo``), which a real-time step must not do
    (issue 22).  ``n`` must be a literal integer; never return the view.
    """
    if not isinstance(n, types.IntegerLiteral) or not isinstance(dtype, types.NumberClass):
        return None
    size = n.literal_value
    item = dtype.instance_type

    def codegen(context, builder, signature, args):
        return cgutils.alloca_once(builder, context.get_data_type(item), size=size)

    return types.CPointer(item)(n, dtype), codegen


@njit(cache=True)
def innovation(ym: np.ndarray, have: np.ndarray, yh0: float, yh1: float, yh2: float,
               out: np.ndarray) -> None:
    """``y - y_hat`` with the heading wrapped, 0 in missing rows (``_innovation``)."""
    out[0] = ym[0] - yh0 if have[0] else 0.0
    out[1] = ym[1] - yh1 if have[1] else 0.0
    out[2] = wrap_angle(ym[2] - yh2) if have[2] else 0.0


@njit(cache=True)
def begin(state: np.ndarray, y: np.ndarray, out_state: np.ndarray, ym: np.ndarray,
          have: np.ndarray) -> bool:
    """Copy the state, read the measurement ``ym`` and its present rows ``have`` (finite
    values; a missing one counts in ``OS_NPRED``); whether the observer had started."""
    for i in range(state.size):
        out_state[i] = state[i]
    for i in range(3):
        ym[i] = y[i]
        have[i] = math.isfinite(ym[i])
    if not (have[0] and have[1] and have[2]):
        out_state[OS_NPRED] += 1
    started = out_state[OS_FLAG] != 0.0
    out_state[OS_FLAG] = 1.0
    return started


@njit(cache=True)
def finish(est: np.ndarray, out_state: np.ndarray) -> None:
    """Keep the estimate ``[eta, nu]`` in the state."""
    for i in range(6):
        out_state[OS_ETA + i] = est[i]


def diag3(value: Any, name: str) -> np.ndarray:
    """A gain given as a number, 3 numbers or a diagonal 3x3 matrix: its 3 diagonal entries."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full(3, float(a))
    if a.shape == (3,):
        return a
    if a.shape == (3, 3) and np.array_equal(a, np.diag(np.diag(a))):
        return np.diag(a).copy()
    raise TypeError(f"{name}: the compiled loop takes diagonal gains, got shape {a.shape}")


def pack_model(p: np.ndarray, observer: Any) -> None:
    """The observer's nominal model (when it has one) and its period into ``p``."""
    vessel = getattr(observer, "vessel", None)
    if vessel is not None:
        p[OB_M:OB_M + 9] = np.asarray(vessel.M, dtype=float).ravel()
        p[OB_MINV:OB_MINV + 9] = np.asarray(vessel.M_inv, dtype=float).ravel()
        p[OB_D:OB_D + 9] = np.asarray(vessel.D, dtype=float).ravel()
    p[OB_H] = observer.period
