"""Template of the compiled sampled loop's driver: one copy per controller and observer.

:mod:`shiptrack.sim.compiled.generated` writes a module from this file for each pair
of a controller's and an observer's compiled forms (``shiptrack.blocks.CompiledForm``),
replacing the header between the two ``generated header`` lines with imports of the
two kernels (``CONTROLLER``, ``OBSERVER``, by their modules and names) and two
constants (``STATE_INPUTS``: the controller takes ``[eta, nu]``, else measurements;
``HAS_OBSERVER``).  numba then compiles and caches :func:`run_one` and
:func:`run_batch` of that module: only this small driver depends on the blocks.
Everything else of the loop (sensors, the record of a tick, thrusters, environment,
plant, the embedded Runge-Kutta pair) is compiled once, in
:mod:`shiptrack.sim.compiled.sampled_kernels`, for every pair.

Per tick ``t_n = n h``: read the newest sensor samples, update the observer (with
the force the controller expected over the period that just ended), step the
controller, record the row and the controller's signals, then integrate the plant
to ``t_n+1`` piece by piece (the loop of
:func:`shiptrack.sim.sampled_loop.simulate_sampled`).  Ends with the readable loop's
statuses: a block's end code, the speed or position bound, a solver failure.

The header below makes the template importable on its own (a controller that
commands nothing, no observer); its functions are never compiled from here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# -- generated header: begin --
from shiptrack.sim.compiled.sampled_kernels import no_controller as CONTROLLER
from shiptrack.sim.compiled.sampled_kernels import no_observer as OBSERVER

STATE_INPUTS = False
HAS_OBSERVER = False
# -- generated header: end --

from shiptrack.sim.compiled.sampled_kernels import (  # noqa: E402
    B_CSTATUS,
    B_NCP,
    B_NCS,
    B_NOP,
    B_NOS,
    B_NSIG,
    B_SIG,
    END_OBSERVER_NONFINITE,
    END_T_FINAL,
    O_EST_ETA,
    O_EST_NU,
    O_SIG,
    P_H,
    P_NTICKS,
    W_FT0,
    _record_samples,
    begin_hold,
    controller_input,
    cut_points,
    end_hold,
    expected_force,
    finish_run,
    integrate_hold,
    loop_buffers,
    read_sensors,
    status_of,
)

__all__ = ["run_one", "run_batch"]


@njit(cache=True)
def run_one(
    r: int, par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray,
    rfb: np.ndarray, rfv: np.ndarray, sens: np.ndarray, tab_A: np.ndarray,
    tab_B: np.ndarray, tab_C: np.ndarray, tab_E5: np.ndarray, tab_E3: np.ndarray,
    cpar: np.ndarray, opar: np.ndarray, cini: np.ndarray, oini: np.ndarray,
    blk: np.ndarray, out: np.ndarray, info: np.ndarray, finfo: np.ndarray,
    cfin: np.ndarray, ofin: np.ndarray,
) -> None:
    """Run the sampled-data loop of row ``r``: ``out[r]``, ``info[r]``, ``finfo[r]`` and
    the blocks' final states ``cfin[r]``, ``ofin[r]`` (layouts in
    :mod:`shiptrack.sim.compiled.sampled_kernels`; ``cpar``, ``opar``, ``cini``, ``oini``:
    the blocks' parameters and first states, ``blk`` their sizes)."""
    p = par[r]
    fb = rfb[r]
    fv = rfv[r]
    sn = sens[r]
    b = blk[r]
    cp = cpar[r, :b[B_NCP]]
    op = opar[r, :b[B_NOP]]
    cs = cini[r, :b[B_NCS]].copy()
    cs_next = np.empty(b[B_NCS])
    ob = oini[r, :b[B_NOS]].copy()
    ob_next = np.empty(b[B_NOS])
    h = p[P_H]
    n_ticks = int(p[P_NTICKS])
    y, f, K, y_new, ytmp, work, ws, scratch, rec, nxt, last, cuts = loop_buffers(
        p, tab_B.size)
    meas = np.empty(4)
    est = np.full(6, math.nan)
    cy = np.empty(15 if STATE_INPUTS else 13)
    command = np.zeros(3)
    applied = np.zeros(3)
    seg = np.zeros((5, 3))
    rf = np.zeros(3)
    ref = np.empty(9)
    time_sat = np.zeros(3)
    time_rate = np.zeros(3)
    expected = np.zeros(3)
    eseg = np.zeros((5, 3))
    tau_obs = np.zeros(3)
    end = END_T_FINAL
    n_rec = 0
    _record_samples(p, sn, rec, nxt, 0.0, y, 1e-9)  # the true state at samples due at t = 0
    for n in range(n_ticks):
        t = n * h
        read_sensors(p, sn, rec, last, y, t, meas)
        end = END_T_FINAL
        if HAS_OBSERVER:
            # the force expected over the period that just ended
            OBSERVER(ob, meas, tau_obs, t, op, est, ob_next)
            ob, ob_next = ob_next, ob
            for i in range(6):
                if not math.isfinite(est[i]):
                    end = END_OBSERVER_NONFINITE
        elif STATE_INPUTS:
            for i in range(6):
                est[i] = y[i]
        controller_input(t, p, STATE_INPUTS, est, meas, ref, cy)
        CONTROLLER(cs, cy, t, cp, command, cs_next)
        cs, cs_next = cs_next, cs
        if b[B_CSTATUS] >= 0 and end == END_T_FINAL:
            end = int(cs[b[B_CSTATUS]])
        if HAS_OBSERVER:
            expected_force(p, h, command, expected, eseg, tau_obs)
        row = out[r, n]
        ri = begin_hold(row, t, y, meas, command, p, wave[r], wind[r], cur[r], fb, fv,
                        scratch, applied, seg, rf, ref)
        for j in range(b[B_NSIG]):
            row[O_SIG + j] = cs[b[B_SIG + j]]
        if HAS_OBSERVER:
            for i in range(3):
                row[O_EST_ETA + i] = est[i]
                row[O_EST_NU + i] = est[3 + i]
        n_rec = n + 1
        if end != END_T_FINAL:
            ws[W_FT0] = t
            break
        if n == n_ticks - 1:
            break
        t1 = (n + 1) * h
        m = cut_points(t, t1, p, seg, fb, sn, nxt, cuts, time_sat, time_rate)
        end = integrate_hold(t, t1, m, ri, y, f, K, y_new, ytmp, work, ws, seg, command, rf,
                             p, wave[r], wind[r], cur[r], fb, fv, sn, rec, nxt, cuts, tab_A,
                             tab_B, tab_C, tab_E5, tab_E3, scratch)
        if end == END_T_FINAL:
            end = end_hold(t1, y, seg, applied, p, sn, rec, nxt, ref, ws)
        if end != END_T_FINAL:
            break
    status = status_of(end)
    finish_run(r, status, end, n_rec, ws, time_sat, time_rate, info, finfo)
    for i in range(cs.size):
        cfin[r, i] = cs[i]
    for i in range(ob.size):
        ofin[r, i] = ob[i]


@njit(cache=True, parallel=True)
def run_batch(
    par: np.ndarray, wave: np.ndarray, wind: np.ndarray, cur: np.ndarray, rfb: np.ndarray,
    rfv: np.ndarray, sens: np.ndarray, tab_A: np.ndarray, tab_B: np.ndarray,
    tab_C: np.ndarray, tab_E5: np.ndarray, tab_E3: np.ndarray, cpar: np.ndarray,
    opar: np.ndarray, cini: np.ndarray, oini: np.ndarray, blk: np.ndarray, out: np.ndarray,
    info: np.ndarray, finfo: np.ndarray, cfin: np.ndarray, ofin: np.ndarray,
) -> None:
    """Every row in parallel (``numba.prange``), each exactly as :func:`run_one`, so the
    results are bit-identical to single runs and independent of the number of threads."""
    for r in prange(par.shape[0]):
        run_one(r, par, wave, wind, cur, rfb, rfv, sens, tab_A, tab_B, tab_C, tab_E5,
                tab_E3, cpar, opar, cini, oini, blk, out, info, finfo, cfin, ofin)
