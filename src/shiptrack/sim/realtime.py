"""A real-time step: the scenario's controller and observer against a live source.

A ship's computer does not run :func:`~shiptrack.sim.sampled_loop.simulate_sampled`:
it wakes once per controller period, reads the newest GNSS and compass samples,
and sends a force to the thrusters.  :class:`ReadableStep` and :class:`CompiledStep`
are that loop body, one period at a time::

    stepper = realtime_step(scenario, engine="compiled")
    while running:
        t, x, y, psi = source.wait_for_tick()        # the tick time and the newest samples
        tau = stepper.step(t, [x, y, psi, math.nan])  # N, N, N m, to the thrusters

Both run exactly what a tick of the sampled loop runs (steps 2-3 of
:mod:`shiptrack.sim.sampled_loop`: the observer's update with the force the
controller expected over the period that just ended, the controller's step, the
force it expects over the next period), so a recorded run replayed through them
gives its commands again:

- :class:`ReadableStep` calls :func:`shiptrack.sim.sampled_loop.control_tick`, the
  readable loop's own tick: any blocks, NMPC included.
- :class:`CompiledStep` calls the compiled sampled loop's tick for the pair (the
  numba C callback that :mod:`shiptrack.sim.compiled.generated` writes from
  :mod:`shiptrack.sim.compiled.sampled_driver`: the same kernels as
  ``simulate_sampled_compiled``; its ``tick_packed`` entry, which takes the
  arguments as two arrays) through ``cffi`` (else ``ctypes``) on arrays
  allocated once at construction.  A step writes the measurement into those arrays, calls the tick
  and returns a view of the command: no array is allocated per step (the view is
  the same object every step and is overwritten by the next one: copy it to keep
  it).

``shiptrack bench --only step`` measures their latency per step
(:mod:`shiptrack.studies.bench`, ``docs/fmi.md``).

The reference is the controller's own (``controller.reference``: a function of
``t``), so ``t`` must be the tick's time on the reference's clock, increasing by
the controller period (``period``); a full-state law needs an observer (a live
source gives measurements, not the true state).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shiptrack.blocks import Measurement, inputs_of, report_of
from shiptrack.sim.sampled_loop import ControlState, control_initial, control_tick

__all__ = ["ReadableStep", "CompiledStep", "realtime_step", "as_measurement"]

Array = NDArray[np.float64]


def as_measurement(measurement: Any) -> Measurement:
    """A :class:`~shiptrack.blocks.Measurement` from one, or from ``[x, y, psi]`` or
    ``[x, y, psi, r]`` (m, m, rad, rad/s; NaN marks a missing channel)."""
    if isinstance(measurement, Measurement):
        return measurement
    m = np.asarray(measurement, dtype=float)
    if m.shape not in ((3,), (4,)):
        raise ValueError("measurement: give a Measurement or [x, y, psi] or [x, y, psi, r] "
                         f"(m, m, rad, rad/s; NaN: missing), got shape {m.shape}")
    pos = None if not (math.isfinite(m[0]) and math.isfinite(m[1])) else m[:2].copy()
    hdg = float(m[2]) if math.isfinite(m[2]) else None
    rate = float(m[3]) if m.shape == (4,) and math.isfinite(m[3]) else None
    return Measurement(pos, hdg, rate)


def _check_blocks(controller: Any, observer: Any) -> None:
    if observer is None and inputs_of(controller) == "state":
        raise ValueError(f"observer: the full-state controller {type(controller).__name__} "
                         "needs an observer to run against a live source (it gets "
                         "measurements, not the true state)")


def _c_types() -> tuple[str, ...]:
    """The C types of the tick's arguments after ``t``, from ``TICK_SIGNATURE``
    (``sampled_kernels``), so that the call here follows the tick's signature."""
    from numba import types

    from shiptrack.sim.compiled.sampled_kernels import TICK_SIGNATURE

    names = {types.float64: "double", types.int64: "int64_t",
             types.CPointer(types.float64): "double*"}
    out = tuple(names[a] for a in TICK_SIGNATURE.args)
    if out[0] != "double" or TICK_SIGNATURE.return_type != types.int64:
        raise RuntimeError(f"the tick's signature changed: {TICK_SIGNATURE}")
    return out[1:]


def _caller(address: int, pointers: np.ndarray, integers: np.ndarray):
    """The compiled packed tick at ``address`` as a Python callable, and its arguments.

    ``tick_packed(t, pointers, integers)`` (:mod:`shiptrack.sim.compiled.sampled_driver`):
    the tick's arguments after ``t`` in two arrays, so that 3 arguments cross from
    Python instead of 19.  ``cffi`` where it is installed, else ``ctypes``.  Returns
    ``(function, arguments after t, "cffi" or "ctypes", what keeps them valid)``.
    """
    try:
        import cffi
    except ImportError:
        cffi = None
    if cffi is not None:
        ffi = cffi.FFI()
        function = ffi.cast("int64_t(*)(double, double**, int64_t*)", address)
        args = (ffi.cast("double**", pointers.ctypes.data),
                ffi.cast("int64_t*", integers.ctypes.data))
        return function, args, "cffi", ffi
    import ctypes

    proto = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_double, ctypes.c_void_p,
                             ctypes.c_void_p)
    return proto(address), (pointers.ctypes.data, integers.ctypes.data), "ctypes", None


class ReadableStep:
    """The controller and observer stepped one tick at a time, readable.

    Parameters
    ----------
    controller : Controller
        Any block of :class:`shiptrack.blocks.Controller` (its ``reference`` is the
        trajectory it tracks).
    observer : Observer, optional
        Required for a full-state law (``inputs = "state"``).

    Attributes
    ----------
    period : float
        The controller period, s: call :meth:`step` every ``period`` seconds.
    state : ControlState
        The blocks' states after the last step.
    ended : str or None
        The message of a block's report that would end a simulated run (a filter
        singularity, a non-finite value), else None; the blocks keep stepping
        (the atan law then commands zero).
    """

    def __init__(self, controller: Any, observer: Any = None) -> None:
        _check_blocks(controller, observer)
        self.controller = controller
        self.observer = observer
        self.period = float(controller.period)
        self.reset()

    def reset(self) -> None:
        """Back to the blocks' first states."""
        self.state: ControlState = control_initial(self.controller, self.observer)
        self.ended: str | None = None
        self.estimate: Any = None

    def step(self, t: float, measurement: Any) -> Array:
        """One tick at ``t`` (s): the newest samples in, the command out.

        Parameters
        ----------
        t : float
            The tick time, s (increasing by :attr:`period`).
        measurement : Measurement or array_like (3,) or (4,)
            The newest samples (:func:`as_measurement`; NaN or ``None``: no new sample).

        Returns
        -------
        ndarray (3,)
            The command ``[tau_u, tau_v, tau_r]`` (N, N, N m) to hold until the next tick.
        """
        command, u, self.state, report, oreport = control_tick(
            self.controller, self.observer, self.state, as_measurement(measurement), t)
        self.estimate = u if self.observer is not None else None
        ending = next((r for r in (oreport, report) if r is not None and r.ends_run), None)
        if ending is not None and self.ended is None:
            self.ended = ending.message
        return command

    def report(self) -> Any:
        """The controller's :class:`~shiptrack.blocks.StepReport` after the last step."""
        return report_of(self.controller, self.state.controller)


class CompiledStep:
    """The controller and observer stepped one tick at a time on their compiled forms.

    The compiled sampled loop's tick for the pair (see the module docstring), called
    through ``cffi`` where it is installed, else ``ctypes`` (:attr:`caller` says
    which), on arrays allocated here: :meth:`step` allocates no array.

    Parameters
    ----------
    controller, observer
        Blocks with compiled forms (``shiptrack.sim.compiled.blocks.compiled_form``:
        the built-ins, or a plugin's ``compiled()``).  The first construction for a
        pair compiles its tick (about a second, then cached on disk).

    Raises
    ------
    TypeError
        For a block without a compiled form (NMPC: use :class:`ReadableStep`).
    """

    def __init__(self, controller: Any, observer: Any = None) -> None:
        from shiptrack.sim.compiled import sampled as cs
        from shiptrack.sim.compiled import sampled_kernels as k
        from shiptrack.sim.compiled.cache import ensure_fresh
        from shiptrack.sim.compiled.generated import driver

        _check_blocks(controller, observer)
        for block, role in ((controller, "controller"), (observer, "observer")):
            if block is not None and cs._form(block) is None:
                raise TypeError(f"{role}: {type(block).__name__} has no compiled form; "
                                "use ReadableStep (shiptrack.sim.realtime)")
        self.controller = controller
        self.observer = observer
        self.period = float(controller.period)
        self._p = np.zeros(k.N_PAR)
        pack = cs.pack_blocks(self._p, controller, observer)
        self._p = cs.append_tables(self._p, pack["ptab"])  # a tabulated reference's table
        self._pack = pack
        ensure_fresh("sampled")
        self._cs = pack["cini"].copy()
        self._cs_next = np.empty_like(self._cs)
        self._ob = pack["oini"].copy()
        self._ob_next = np.empty_like(self._ob)
        self._io = np.zeros(k.N_IO)
        # the step returns the force demand and runs no allocator: the tick's allocator
        # parameters and states are empty (arrays of one entry to point at)
        self._ap = np.zeros(1)
        self._as = np.zeros(1)
        self._as_next = np.zeros(1)
        self._k = k
        sd = driver(*pack["pair"], bias_at=pack["bias_at"])  # the pair's generated module
        address = sd.tick_packed.address
        cpar, opar = pack["cpar"], pack["opar"]
        arguments = (self._p.ctypes.data, cpar.ctypes.data, cpar.size, opar.ctypes.data,
                     opar.size, self._cs.ctypes.data, self._cs_next.ctypes.data,
                     self._cs.size, self._ob.ctypes.data, self._ob_next.ctypes.data,
                     self._ob.size, self._io.ctypes.data, int(pack["blk"][k.B_CSTATUS]),
                     self._ap.ctypes.data, 0, self._as.ctypes.data, self._as_next.ctypes.data,
                     0)
        kinds = _c_types()  # the tick's order, split into its pointers and its integers
        if len(arguments) != len(kinds) or kinds.count("double*") != sd.N_PACKED_POINTERS:
            raise RuntimeError(f"the tick takes {len(kinds)} arguments after t, "
                               f"{kinds.count('double*')} of them pointers: repack them")
        self._pointers = np.array([a for a, c in zip(arguments, kinds) if c == "double*"],
                                  dtype=np.uintp)
        self._integers = np.array([a for a, c in zip(arguments, kinds) if c != "double*"],
                                  dtype=np.int64)
        self._tick, self._args, self.caller, self._keep = _caller(
            address, self._pointers, self._integers)
        # the measurement goes in through cffi's pointer where there is one (an item
        # assignment on it is cheaper than numpy's); the same memory as self._io
        if k.IO_MEAS != 0:
            raise RuntimeError("the tick's measurement must open its io array (IO_MEAS = 0)")
        self._in = (self._keep.cast("double*", self._io.ctypes.data)
                    if self.caller == "cffi" else self._io)
        self._command = self._io[k.IO_CMD:k.IO_CMD + 3]
        self._estimate = self._io[k.IO_EST:k.IO_EST + 6]
        self.reset()

    def reset(self) -> None:
        """Back to the blocks' first states."""
        k = self._k
        self._cs[:] = self._pack["cini"]
        self._ob[:] = self._pack["oini"]
        self._io[:] = 0.0
        self._io[k.IO_EST:k.IO_EST + 6] = math.nan
        self.end = k.END_T_FINAL

    @property
    def ended(self) -> str | None:
        """The end code a simulated run would stop with (``END_*`` of
        ``sampled_kernels``), as text, or None."""
        return None if self.end == self._k.END_T_FINAL else f"end code {self.end}"

    @property
    def estimate(self) -> Array:
        """The observer's estimate ``[eta, nu]`` after the last step (a view; NaN without one)."""
        return self._estimate

    def step(self, t: float, measurement: Any) -> Array:
        """One tick at ``t`` (s): the newest samples in, the command out.

        Parameters
        ----------
        t : float
            The tick time, s (increasing by :attr:`period`).
        measurement : sequence of 3 or 4 floats
            ``[x, y, psi]`` or ``[x, y, psi, r]`` (m, m, rad, rad/s; NaN: no new sample).

        Returns
        -------
        ndarray (3,)
            A view of the command ``[tau_u, tau_v, tau_r]`` (N, N, N m), the same array
            every step, overwritten by the next one.
        """
        io = self._in  # the tick's measurement [x, y, psi, r] (a cffi pointer or the array)
        io[0] = measurement[0]
        io[1] = measurement[1]
        io[2] = measurement[2]
        io[3] = measurement[3] if len(measurement) > 3 else math.nan
        end = self._tick(t, *self._args)
        if end != 0 and self.end == 0:
            self.end = end
        return self._command

    def controller_state(self) -> Array:
        """The compiled controller's state array after the last step (a copy)."""
        return self._cs.copy()


def realtime_step(scenario: Any, *, engine: str = "readable") -> ReadableStep | CompiledStep:
    """The step of a sampled scenario's controller and observer (``scenario.sampled``).

    Parameters
    ----------
    scenario : Scenario
        A scenario with ``simulation.loop = "sampled"``.
    engine : {"readable", "compiled"}
    """
    setup = getattr(scenario, "sampled", None)
    if setup is None:
        raise ValueError("scenario: the real-time step runs a sampled scenario's blocks; "
                         "set simulation.loop = \"sampled\"")
    if engine == "readable":
        return ReadableStep(setup.controller, setup.observer)
    if engine == "compiled":
        return CompiledStep(setup.controller, setup.observer)
    raise ValueError(f"engine must be 'readable' or 'compiled', got {engine!r}")
