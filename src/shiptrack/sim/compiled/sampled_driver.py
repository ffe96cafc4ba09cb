"""Template of the compiled sampled loop's tick: one copy per controller and observer.

:mod:`shiptrack.sim.compiled.generated` writes a module from this file for each pair
of a controller's and an observer's compiled forms (``shiptrack.blocks.CompiledForm``),
replacing the header between the two ``generated header`` lines with imports of the
two kernels (``CONTROLLER``, ``OBSERVER``, by their modules and names) and three
constants (``STATE_INPUTS``: the controller takes ``[eta, nu]``, else measurements;
``HAS_OBSERVER``; ``BIAS_AT``: where the observer's state holds its bias estimate,
which the tick feeds forward into the command, -1: none).  numba compiles its
:func:`tick`, a C callback (``numba.cfunc``, signature
:data:`shiptrack.sim.compiled.sampled_kernels.TICK_SIGNATURE`) and caches it: only
this small function depends on the blocks.  The loop itself
(:func:`shiptrack.sim.compiled.sampled_kernels.run_one` and ``run_batch``: sensors,
the record of a tick, thrusters, environment, plant, the embedded Runge-Kutta pair)
takes the tick as a first-class function argument, so it is compiled once, for
every pair.

One tick at ``t``: the observer's update (with the force the controller expected
over the period that just ended), the controller's input and step, the end code the
controller reports, the bias feed-forward (``BIAS_AT``), the allocator's step (with a
thruster layout: ``ALLOCATOR``, ``HAS_ALLOCATOR``), and the force the controller expects
over the next period.

:func:`tick_packed` is the same tick with its 18 arguments after ``t`` packed into
two arrays (the pointers, the integers): the real-time step
(:mod:`shiptrack.sim.realtime`) calls it from Python, where each argument that
crosses costs (3 instead of 19 arguments: about 1 us less a call through cffi).
Both call :func:`tick_body`, compiled into each.

The header below makes the template importable on its own (a controller that
commands nothing, no observer); its tick is never compiled from here.
"""

from __future__ import annotations

import math

from numba import carray, cfunc, njit, types

# -- generated header: begin --
from shiptrack.sim.compiled.sampled_kernels import no_allocator as ALLOCATOR
from shiptrack.sim.compiled.sampled_kernels import no_controller as CONTROLLER
from shiptrack.sim.compiled.sampled_kernels import no_observer as OBSERVER

STATE_INPUTS = False
HAS_OBSERVER = False
HAS_ALLOCATOR = False
BIAS_AT = -1
# -- generated header: end --

from shiptrack.sim.compiled.sampled_kernels import (  # noqa: E402
    END_BLOCK_ERROR,
    END_OBSERVER_NONFINITE,
    END_T_FINAL,
    IO_CMD,
    IO_CY,
    IO_ESEG,
    IO_EST,
    IO_EXPECTED,
    IO_MEAS,
    IO_REF,
    IO_TAUOBS,
    IO_THR,
    IO_Y,
    N_IO,
    N_PAR,
    P_H,
    P_NTAB,
    R_MAX,
    TICK_SIGNATURE,
    controller_input,
    expected_force,
)

__all__ = ["tick", "tick_packed", "tick_body", "PACKED_SIGNATURE", "N_PACKED_POINTERS",
           "N_PACKED_INTEGERS"]

#: :func:`tick_packed`'s signature: ``end = tick_packed(t, pointers, integers)``.
PACKED_SIGNATURE = types.int64(types.float64, types.CPointer(types.CPointer(types.float64)),
                               types.CPointer(types.int64))
#: Lengths of :func:`tick_packed`'s two arrays.
N_PACKED_POINTERS = 11
N_PACKED_INTEGERS = 7


@njit(cache=True)
def tick_body(t, p_, cp_, ncp, op_, nop, cs_, cs_next_, ncs, ob_, ob_next_, nos, io_,
              cstatus, ap_, nap, as_, as_next_, nas):  # pragma: no cover (numba)
    """One tick of the blocks at ``t``; returns the end code (``END_T_FINAL``: go on).

    Arguments are pointers (with lengths) to the run's parameters ``p``, the
    controller's and the observer's parameters and states (``*_next``: scratch for
    the new state, copied back) and the tick's inputs and outputs ``io`` (``IO_*``:
    the measurement and the true state in; the estimate, the command and the
    expected force out); ``cstatus`` is the index of the controller's end code in its
    state (-1: none); ``ap``, ``as``, ``as_next`` the allocator's parameters and states
    (its commands go to ``io[IO_THR:]``).
    """
    p = carray(p_, (N_PAR + int(p_[P_NTAB]),))  # with its reference tables
    cp = carray(cp_, (ncp,))
    op = carray(op_, (nop,))
    cs = carray(cs_, (ncs,))
    cs_next = carray(cs_next_, (ncs,))
    ob = carray(ob_, (nos,))
    ob_next = carray(ob_next_, (nos,))
    io = carray(io_, (N_IO,))
    ap = carray(ap_, (nap,))
    als = carray(as_, (nas,))
    als_next = carray(as_next_, (nas,))
    meas = io[IO_MEAS:IO_MEAS + 4]
    est = io[IO_EST:IO_EST + 6]
    command = io[IO_CMD:IO_CMD + 3]
    tau_obs = io[IO_TAUOBS:IO_TAUOBS + 3]
    end = END_T_FINAL
    if HAS_OBSERVER:
        # the force expected over the period that just ended
        OBSERVER(ob, meas, tau_obs, t, op, est, ob_next)
        for i in range(nos):
            ob[i] = ob_next[i]
        for i in range(6):
            if not math.isfinite(est[i]):
                end = END_OBSERVER_NONFINITE
    elif STATE_INPUTS:
        for i in range(6):
            est[i] = io[IO_Y + i]
    cy = io[IO_CY:IO_CY + (15 if STATE_INPUTS else 13)]
    controller_input(t, p, STATE_INPUTS, est, meas, io[IO_REF:IO_REF + 9], cy)
    CONTROLLER(cs, cy, t, cp, command, cs_next)
    for i in range(ncs):
        cs[i] = cs_next[i]
    if cstatus >= 0 and end == END_T_FINAL:
        end = int(cs[cstatus])
    if BIAS_AT >= 0 and end == END_T_FINAL:
        # the observer's bias estimate fed forward: command -= R(psi_hat)^T b_hat
        # (SampledFullState with bias_feedforward, baselines.bias_feedforward)
        c = math.cos(est[2])
        s = math.sin(est[2])
        b0 = ob[BIAS_AT]
        b1 = ob[BIAS_AT + 1]
        b2 = ob[BIAS_AT + 2]
        if not (math.isfinite(b0) and math.isfinite(b1) and math.isfinite(b2)):
            end = END_OBSERVER_NONFINITE
        command[0] -= c * b0 + s * b1
        command[1] -= -s * b0 + c * b1
        command[2] -= b2
    if HAS_ALLOCATOR:
        # the demand to thrusts and angles, held over the period
        ALLOCATOR(als, command, t, ap, io[IO_THR:IO_THR + 2 * R_MAX], als_next)
        for i in range(nas):
            als[i] = als_next[i]
    if HAS_OBSERVER:
        expected_force(p, p[P_H], command, io[IO_EXPECTED:IO_EXPECTED + 3],
                       io[IO_ESEG:IO_ESEG + 15].reshape((5, 3)), tau_obs)
    return end


@cfunc(TICK_SIGNATURE, cache=True)
def tick(t, p_, cp_, ncp, op_, nop, cs_, cs_next_, ncs, ob_, ob_next_, nos, io_,
         cstatus, ap_, nap, as_, as_next_, nas):  # pragma: no cover (numba)
    """One tick of the blocks at ``t`` (:func:`tick_body`, the loop's C callback).

    An exception a block raises (a C callback cannot pass it on) ends the run with
    ``END_BLOCK_ERROR``.
    """
    try:
        return tick_body(t, p_, cp_, ncp, op_, nop, cs_, cs_next_, ncs, ob_, ob_next_, nos,
                         io_, cstatus, ap_, nap, as_, as_next_, nas)
    except Exception:  # noqa: BLE001 (numba catches no narrower class)
        return END_BLOCK_ERROR


@cfunc(PACKED_SIGNATURE, cache=True)
def tick_packed(t, ptr, n):  # pragma: no cover (numba)
    """:func:`tick` with its arguments after ``t`` in two arrays, in their order:
    ``ptr`` = ``p, cp, op, cs, cs_next, ob, ob_next, io, ap, as, as_next`` (11) and
    ``n`` = ``ncp, nop, ncs, nos, cstatus, nap, nas`` (7)."""
    try:
        return tick_body(t, ptr[0], ptr[1], n[0], ptr[2], n[1], ptr[3], ptr[4], n[2],
                         ptr[5], ptr[6], n[3], ptr[7], n[4], ptr[8], n[5], ptr[9], ptr[10],
                         n[6])
    except Exception:  # noqa: BLE001 (as in tick)
        return END_BLOCK_ERROR
