"""Pack a scenario into the flat float64 arrays the compiled kernels take.

Pure numpy: importing this module does not import numba.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shiptrack.world.mission import Tabulated
from shiptrack.world.reference import Line, Reference, Sinusoid

if TYPE_CHECKING:
    from shiptrack.model.vessel import Vessel
    from shiptrack.sim.problem import Problem

__all__ = [
    "pack_params", "pack_reference", "reference_table_numbers", "initial_state",
    "pack_options", "scenario_arrays", "N_OPTIONS", "N_PARAMS",
]

Array = NDArray[np.float64]

# Same layout as shiptrack.sim.compiled.kernels (kept here so packing needs no numba).
_P_M, _P_MINV, _P_D, _P_K2 = 0, 9, 18, 27
_P_C0, _P_C1, _P_AMP, _P_OMEGA, _P_PHASE = 28, 31, 34, 37, 40
_P_MC, _P_DC = 43, 52
N_PARAMS = 61
#: Options vector (see :func:`shiptrack.sim.compiled.kernels.integrate`):
#: ``[rtol, atol, max_step, divergence_bound, first_step, max_steps, t_stat]``.
N_OPTIONS = 7
#: Default cap on integrator steps per run.
MAX_STEPS = 10_000_000


def reference_table_numbers(ref: Tabulated) -> Array:
    """The table of a ``Tabulated`` reference as
    :func:`shiptrack.sim.compiled.equations.reference_table` reads it: its ``n`` times,
    then its interpolant's coefficients ``(n - 1, 6, 3)``, flattened (row-major)."""
    return np.concatenate((np.asarray(ref.t, dtype=float),
                           np.asarray(ref._coef, dtype=float).ravel()))


def pack_reference(reference: Reference, out: Array) -> Array:
    """Write the reference's numbers into ``out[P_C0:P_PHASE + 3]``; return its table.

    A :class:`Sinusoid` or :class:`Line`: the coefficients of ``eta_d = c0 + c1 t +
    a sin(omega t + phase)`` per axis, and an empty table.  A
    :class:`~shiptrack.world.mission.Tabulated` reference (a mission; by exact type):
    ``[NaN, N_PARAMS, n]`` at ``P_C0`` (the marker, where its table starts in ``p``, its
    number of nodes), zeros in the other slots, and the table of
    :func:`reference_table_numbers`, which :func:`pack_params` appends after
    ``N_PARAMS`` (:func:`shiptrack.sim.compiled.kernels.reference_at` reads it).

    Raises
    ------
    TypeError
        For another reference (the compiled path evaluates only these).
    """
    if type(reference) is Tabulated:
        out[_P_C0:_P_PHASE + 3] = 0.0
        out[_P_C0] = math.nan
        out[_P_C0 + 1] = float(N_PARAMS)
        out[_P_C0 + 2] = float(reference.t.size)
        return reference_table_numbers(reference)
    if isinstance(reference, Sinusoid):
        out[_P_C0:_P_C0 + 3] = reference.offset
        out[_P_C1:_P_C1 + 3] = 0.0
        out[_P_AMP:_P_AMP + 3] = reference.amplitude
        out[_P_OMEGA:_P_OMEGA + 3] = reference.omega
        out[_P_PHASE:_P_PHASE + 3] = reference.phase
    elif isinstance(reference, Line):
        out[_P_C0:_P_C0 + 3] = reference.start
        out[_P_C1:_P_C1 + 3] = reference.velocity
        out[_P_AMP:_P_PHASE + 3] = 0.0
    else:
        raise TypeError(
            "the fast path supports Sinusoid, Line and Tabulated references, got "
            f"{type(reference).__name__}"
        )
    return np.zeros(0)


def pack_params(
    vessel: Vessel, reference: Reference, k2: float, model: Vessel | None = None
) -> Array:
    """The kernels' parameter vector ``p`` for one closed loop (see :mod:`.kernels`).

    Parameters
    ----------
    vessel : Vessel
        The plant of eq (1).
    reference : Reference
        A :class:`Sinusoid`, :class:`Line` or
        :class:`~shiptrack.world.mission.Tabulated`.
    k2 : float
        Gain of eq (17).
    model : Vessel, optional
        The controller's model of the vessel; defaults to ``vessel``.

    Returns
    -------
    ndarray
        ``N_PARAMS`` numbers, then a tabulated reference's table (none for the closed
        forms): length ``N_PARAMS`` plus :func:`reference_table_numbers`' length.
    """
    model = vessel if model is None else model
    p = np.zeros(N_PARAMS)
    p[_P_MC:_P_MC + 9] = np.asarray(model.M, dtype=float).ravel()
    p[_P_DC:_P_DC + 9] = np.asarray(model.D, dtype=float).ravel()
    p[_P_M:_P_M + 9] = np.asarray(vessel.M, dtype=float).ravel()
    p[_P_MINV:_P_MINV + 9] = np.asarray(vessel.M_inv, dtype=float).ravel()
    p[_P_D:_P_D + 9] = np.asarray(vessel.D, dtype=float).ravel()
    p[_P_K2] = float(k2)
    table = pack_reference(reference, p)
    return np.concatenate((p, table)) if table.size else p


def initial_state(eta0: Array, nu0: Array) -> Array:
    """Closed-loop state at t = 0 in the theta form: ``[eta0, nu0, 0]`` (``f(0) = 0``)."""
    return np.concatenate((np.asarray(eta0, float), np.asarray(nu0, float), np.zeros(3)))


def pack_options(
    rtol: float,
    atol: float,
    max_step: float = math.inf,
    divergence_bound: float = 1e4,
    *,
    first_step: float = 0.0,
    max_steps: int = MAX_STEPS,
    t_stat: float = math.inf,
) -> Array:
    """The integrator's options vector.

    ``max_step = inf`` means no limit, ``first_step = 0`` an automatic first
    step; error maxima are accumulated over samples at ``t >= t_stat``.
    """
    return np.array(
        [
            rtol, atol, max_step if math.isfinite(max_step) else 1e300, divergence_bound,
            first_step, float(max_steps), t_stat,
        ],
        dtype=float,
    )


def scenario_arrays(scenario: Problem) -> tuple[Array, Array, Array, Array, Array]:
    """``(p, y0, breaks, forces, options)`` for one scenario."""
    opts = scenario.options
    ctrl = scenario.controller
    p = pack_params(scenario.vessel, scenario.reference, ctrl.k2, model=ctrl.vessel)
    y0 = initial_state(scenario.eta0, scenario.nu0)
    breaks, forces = scenario.disturbance.segments(opts.t_final)
    o = pack_options(opts.rtol, opts.atol, opts.max_step, opts.divergence_bound)
    return p, y0, np.ascontiguousarray(breaks, float), np.ascontiguousarray(forces, float), o
