"""Compiled form of the dirty-derivative (high-gain) observer, its own module.

The readable form is :class:`shiptrack.control.observers.HighGainObserver`: per axis
``p' = w (y - p)``, ``eta_dot = w (y - p)``, exact for a first-order hold of ``y``
over the period.  :func:`update` is the compiled form (signature in
:mod:`shiptrack.sim.compiled.blocks._observer`).  Own state from ``OS_X``:
``[p, y, eta_dot]`` (9).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from shiptrack.sim.compiled.blocks._observer import (
    OB_H,
    OS_X,
    begin,
    diag3,
    finish,
    pack_model,
)
from shiptrack.sim.compiled.equations import earth_to_body, wrap_angle

__all__ = ["update", "pack", "form"]

#: Parameters from ``OB_OWN``: ``omega`` per axis, rad/s.
PH_OMEGA = 28
N_HPAR = 31
N_HSTATE = OS_X + 9


@njit(cache=True)
def update(state: np.ndarray, y: np.ndarray, command: np.ndarray, t: float,
           params: np.ndarray, out_estimate: np.ndarray, out_state: np.ndarray) -> None:
    """One tick [``HighGainObserver.update``]; a missing channel is predicted with the
    last derivative; the first takes the measured pose (0 where missing)."""
    ym = np.empty(3)
    have = np.empty(3, dtype=np.bool_)
    started = begin(state, y, out_state, ym, have)
    X = out_state[OS_X:]
    h = params[OB_H]
    p = X[0:3]
    yl = X[3:6]
    ed = X[6:9]
    if not started:
        for i in range(3):
            yl[i] = ym[i] if have[i] else 0.0
            p[i] = yl[i]
            ed[i] = 0.0
    else:
        yn = np.empty(3)
        for i in range(3):
            yn[i] = ym[i] if have[i] else yl[i] + h * ed[i]
        if have[2]:
            yn[2] = yl[2] + wrap_angle(ym[2] - yl[2])
        for i in range(3):
            w = params[PH_OMEGA + i]
            a = math.exp(-w * h)
            p[i] = a * p[i] + (1 - a) * yl[i] + (yn[i] - yl[i]) * (1 - (1 - a) / (w * h))
            yl[i] = yn[i]
            ed[i] = w * (yn[i] - p[i])
    c = math.cos(yl[2])
    s = math.sin(yl[2])
    for i in range(3):
        out_estimate[i] = yl[i]
    out_estimate[3], out_estimate[4] = earth_to_body(c, s, ed[0], ed[1])
    out_estimate[5] = ed[2]
    finish(out_estimate, out_state)


def pack(observer: Any) -> np.ndarray:
    """``params`` of :func:`update` for a ``HighGainObserver``."""
    p = np.zeros(N_HPAR)
    pack_model(p, observer)
    p[PH_OMEGA:PH_OMEGA + 3] = diag3(observer.omega, "omega")
    return p


def form(observer: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a ``HighGainObserver``."""
    from shiptrack.blocks import CompiledForm
    from shiptrack.sim.compiled.blocks._observer import OS_NPRED

    return CompiledForm(update, pack(observer), N_HSTATE, initial_state=np.zeros(N_HSTATE),
                        counters={"n_predicted": OS_NPRED})
