"""Python glue of the compiled sampled-data loop: coverage, packing, single and batch runs.

:func:`simulate_sampled_compiled` has the signature, defaults and result of
:func:`shiptrack.sim.sampled_loop.simulate_sampled` and runs the same loop
in compiled code (:mod:`shiptrack.sim.compiled.sampled_kernels`):

* every random block is realised here, in Python, with its own
  ``realise()`` (sensors, current, wind, waves) or ``segments()`` (the held
  random force), so both loops use the very same seeded streams;
* the realisations and all parameters are packed into plain float64 arrays
  (:func:`pack_run`, :func:`stack_runs`), one row per run;
* the kernels run the loop tick by tick, with an explicit embedded
  Runge-Kutta pair between ticks whose Butcher tableau is taken from
  ``scipy.integrate`` at import time (``options.method``: ``"DOP853"``,
  ``"RK45"`` or ``"RK23"``).

:func:`covers` says whether the compiled loop implements every block; it
uses exact types, so a user subclass that overrides a method is never run
on the compiled path silently.  The blocks: the atan law
(:class:`~shiptrack.control.sampled.SampledController`), the full-state
baselines (``SampledFullState`` of ``PDFeedForward``, ``PIDFeedForward``,
``Backstepping``) and the observers (``PassiveObserver``,
``ExtendedKalmanFilter``, ``HighGainObserver``), read from their dataclass
fields by :func:`pack_fullstate` and :func:`pack_observer`.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate._ivp import dop853_coefficients
from scipy.integrate._ivp.rk import RK23, RK45

from shiptrack.blocks import describe
from shiptrack.control.controller import AtanTracking
from shiptrack.control.sampled import SampledController
from shiptrack.model.plant import Plant
from shiptrack.model.vessel import Vessel
from shiptrack.sim.compiled.cache import ensure_fresh, mark_compiled
from shiptrack.sim.options import EXPLICIT_METHODS, step_budget_message
from shiptrack.sim.result import Status
from shiptrack.sim.sampled_loop import LoopOptions, SampledResult
from shiptrack.world.actuators import Actuators
from shiptrack.world.disturbance import NoDisturbance, RandomHeldForce
from shiptrack.world.environment import (
    ConstantCurrent,
    Environment,
    EnvironmentRealisation,
    GaussMarkovCurrent,
    HullBox,
    Waves,
    Wind,
    WindCoefficients,
)
from shiptrack.world.mission import Tabulated
from shiptrack.world.reference import Line, Sinusoid
from shiptrack.world.sensors import Compass, Gnss, SensorRealisation, SensorSuite, YawRateGyro

#: The references the compiled loop evaluates (by exact type; a Tabulated one from its
#: table, appended to the parameters: ``sampled_kernels.reference_pack``).
_REFERENCES = (Sinusoid, Line, Tabulated)

__all__ = [
    "covers",
    "uncovered_run",
    "unsupported_problem",
    "is_compiled",
    "warm_up",
    "METHODS",
    "tableau",
    "pack_plant",
    "pack_blocks",
    "append_tables",
    "pack_actuators",
    "pack_environment",
    "pack_sensor",
    "pack_run",
    "stack_runs",
    "run_packed",
    "tick_of",
    "unpack_result",
    "simulate_sampled_compiled",
    "simulate_sampled_many",
]

Array = NDArray[np.float64]

#: ``options.method`` values the compiled loop integrates with (explicit pairs).
METHODS: tuple[str, ...] = EXPLICIT_METHODS


_MARKED = False


def _cache_index_exists(dispatcher: Any) -> bool:
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    index = getattr(cache_file, "_index_path", None)
    return bool(index) and os.path.exists(index)


def is_compiled() -> bool:
    """True when the loop (``run_one``, compiled once for every controller and observer
    pair: :data:`shiptrack.sim.compiled.cache.ENTRY_POINTS`) is in numba's disk cache.

    A pair's small tick (:mod:`shiptrack.sim.compiled.generated`) is compiled on its
    first run, in about a second; ``run_batch`` on the first batch.
    """
    from shiptrack.sim.compiled.cache import ENTRY_POINTS

    k = _kernels()
    return all(_cache_index_exists(getattr(k, name)) for _, name in ENTRY_POINTS["sampled"])


def warm_up(problem: Any = None, batch: bool = False) -> float:
    """Load (or compile, on the very first call) the sampled kernels; returns seconds taken.

    Runs ``problem``'s sampled blocks (a scenario the compiled loop covers) for two
    ticks, or, without one, a one-second loop with every loop block (sensors with
    latency and a gyro, thrusters, current, wind, waves, the random force) and the
    atan law: through the single-run loop ``run_one``, or ``run_batch`` with ``batch``.
    So the first run compiles the loop (once for every pair) and the tick of its own
    controller and observer only; other pairs' ticks and ``run_batch`` are compiled on
    their first use (each on its own, and cached).
    """
    import dataclasses

    from shiptrack.world.environment import ConstantCurrent, Environment, Waves, Wind
    from shiptrack.world.vessel_library import load

    start = time.perf_counter()
    ensure_fresh("sampled")
    setup = getattr(problem, "sampled", None)
    if setup is not None and unsupported_problem(problem) is None:
        opts = dataclasses.replace(setup.options, t_final=2 * setup.controller.period)
        run = dict(controller=setup.controller, plant=setup.plant, eta0=problem.eta0,
                   nu0=problem.nu0, sensors=setup.sensors, actuators=setup.actuators,
                   environment=setup.environment, options=opts, reference=problem.reference,
                   observer=getattr(setup, "observer", None))
        if getattr(setup, "thrusters", None) is not None:
            run.update(allocator=setup.allocator, thrusters=setup.thrusters)
    else:
        rec = load("monohull-32m")
        ctrl = SampledController(AtanTracking(rec.vessel(), -1.5), Line([0, 0, 0], [1, 0, 0]),
                                 0.1)
        env = Environment(current=ConstantCurrent(0.1, 0.0), wind=Wind(5.0, 1.0, seed=1),
                          waves=Waves(hs=1.0, tp=6.0, seed=2, n_components=4),
                          random_force=RandomHeldForce(1e3, 0.5, 3),
                          wind_coefficients=rec.wind, hull=rec.hull)
        sensors = SensorSuite(gnss=Gnss(noise_std=0.1, latency=0.05, seed=4),
                              compass=Compass(noise_std=0.01, seed=5),
                              gyro=YawRateGyro(noise_std=0.001, seed=6))
        run = dict(controller=ctrl, plant=rec.plant(), eta0=[1.0, 0.0, 0.0],
                   nu0=[0.0, 0.0, 0.0], sensors=sensors, actuators=Actuators(1e5, 1e5, 0.5),
                   environment=env, options=LoopOptions(t_final=1.0))
    if batch:
        simulate_sampled_many([run, run], parallel=True)
    else:
        kw = dict(run)
        simulate_sampled_compiled(kw.pop("controller"), kw.pop("plant"), kw.pop("eta0"),
                                  kw.pop("nu0"), **kw)
    return time.perf_counter() - start


def unsupported_problem(problem: Any) -> str | None:
    """Why the compiled loop cannot run ``problem.sampled`` (a scenario's blocks), or None."""
    setup = problem.sampled
    parts = ("controller", "plant", "sensors", "actuators", "environment", "options")
    missing = [name for name in parts if not hasattr(setup, name)]
    if missing:
        return (f"scenario.sampled is not a sampled-loop set-up ({type(setup).__name__} has "
                f"no {', '.join(missing)})")
    why = uncovered_run(setup.controller, setup.plant, setup.sensors, setup.actuators,
                        setup.environment, problem.reference, getattr(setup, "observer", None),
                        allocator=getattr(setup, "allocator", None),
                        thrusters=getattr(setup, "thrusters", None))
    if why is None and setup.options.method not in METHODS:
        why = (f"simulation.method = {setup.options.method!r} is an implicit solve_ivp method of "
               f"the readable loop; the compiled loop integrates with {', '.join(METHODS)}")
    return why


def _kernels():
    from shiptrack.sim.compiled import sampled_kernels

    return sampled_kernels


def _tableau(method: str) -> tuple[Array, Array, Array, Array, Array, int, bool]:
    if method == "DOP853":
        n = dop853_coefficients.N_STAGES
        return (np.ascontiguousarray(dop853_coefficients.A[:n, :n]),
                np.ascontiguousarray(dop853_coefficients.B),
                np.ascontiguousarray(dop853_coefficients.C[:n]),
                np.ascontiguousarray(dop853_coefficients.E5),
                np.ascontiguousarray(dop853_coefficients.E3), 7, True)
    cls = {"RK45": RK45, "RK23": RK23}[method]
    E = np.ascontiguousarray(cls.E, dtype=float)
    return (np.ascontiguousarray(cls.A, dtype=float), np.ascontiguousarray(cls.B, dtype=float),
            np.ascontiguousarray(cls.C, dtype=float), E, np.zeros_like(E),
            int(cls.error_estimator_order), False)


#: Butcher tableaux ``(A, B, C, E5, E3, error order, DOP853 norm)``, from scipy at import time.
_TABLEAUX = {m: _tableau(m) for m in METHODS}


def tableau(method: str) -> tuple[Array, Array, Array, Array, Array, int, bool]:
    """Butcher tableau of an explicit pair, from ``scipy.integrate`` (not copied).

    Returns ``(A, B, C, E5, E3, error_estimator_order, dop853_norm)``; for
    RK45 and RK23 ``E5`` is scipy's ``E`` and ``E3`` is zero.
    """
    if method not in _TABLEAUX:
        raise ValueError(f"the compiled loop integrates with {METHODS}, got {method!r}")
    return _TABLEAUX[method]


def _form(block: Any) -> Any:
    from shiptrack.sim.compiled.blocks import compiled_form

    return compiled_form(block)


def _builtin(block: Any) -> bool:
    from shiptrack.sim.compiled.blocks import builtin_module

    return builtin_module(block) is not None


def _block_reason(block: Any, role: str) -> str | None:
    """Why ``block`` (a controller or observer) has no compiled form the loop can run."""
    from shiptrack.blocks import inputs_of

    readable_only = getattr(type(block), "readable_only", None)
    if isinstance(readable_only, str) and readable_only:  # e.g. the NMPC law (CasADi)
        return readable_only
    if _builtin(block):
        model = getattr(block, "vessel", None)
        if model is None and role == "controller":
            law = getattr(block, "law", None) or getattr(block, "controller", None)
            model = getattr(law, "vessel", None)
        if model is not None and type(model) is not Vessel:
            what = "the nominal model" if role == "controller" else "the observer's model"
            return f"{what} must be a Vessel, got {type(model).__name__}"
    elif getattr(block, "compiled", None) is None:
        if role == "controller":
            if type(block).__module__ == "shiptrack.control.baselines":
                law = getattr(block, "law", None)
                return ("controller.law must be exactly one of PDFeedForward, PIDFeedForward, "
                        f"Backstepping, got {type(law).__name__}")
            if type(block).__module__ == "shiptrack.control.sampled":
                return ("controller.controller must be AtanTracking, got "
                        f"{type(getattr(block, 'controller', None)).__name__}")
            return (f"the controller {type(block).__name__} has no compiled form (compiled(), "
                    "shiptrack.blocks.CompiledForm); the built-ins are SampledController, "
                    "SampledFullState")
        return (f"the observer must be exactly one of PassiveObserver, ExtendedKalmanFilter, "
                f"HighGainObserver, or have a compiled form, got {type(block).__name__}")
    if role == "controller":
        if type(block).__module__ == "shiptrack.control.sampled":
            law = block.controller
            if type(law) is not AtanTracking:
                return f"controller.controller must be AtanTracking, got {type(law).__name__}"
        inputs_of(block)  # a clear error for a bad ``inputs``
        ref = getattr(block, "reference", None)
        if ref is not None and type(ref) not in _REFERENCES:
            return ("the compiled loop supports Sinusoid, Line and Tabulated references, got "
                    f"{type(ref).__name__}")
        model = getattr(block, "actuator_model", None)
        if model is not None and type(model) is not Actuators:
            return f"controller.actuator_model must be Actuators, got {type(model).__name__}"
    return None


def thrusters_reason(allocator: Any, thrusters: Any) -> str | None:
    """Why the compiled loop cannot run a thruster layout's blocks, or None.

    The thrusters must be exactly :class:`~shiptrack.world.propulsion.ThrusterDynamics`
    (main, tunnel, azimuth and rudder thrusters, at most ``R_MAX``), the allocator a
    built-in one (:class:`~shiptrack.control.allocators.QPAllocation`,
    :class:`~shiptrack.control.allocators.PseudoInverseAllocation`, by exact type) or a
    block with ``compiled()`` (the controller's signature: demand in, thrusts then angles
    out).
    """
    from shiptrack.world.propulsion import ThrusterDynamics

    if (allocator is None) != (thrusters is None):
        return "allocator and thrusters: give both (a thruster layout) or neither"
    if thrusters is None:
        return None
    if type(thrusters) is not ThrusterDynamics:
        return f"thrusters must be ThrusterDynamics, got {type(thrusters).__name__}"
    k = _kernels()
    if len(thrusters.names) > k.R_MAX:
        return (f"the compiled loop runs layouts of at most {k.R_MAX} thrusters, got "
                f"{len(thrusters.names)}")
    if not _builtin(allocator) and getattr(allocator, "compiled", None) is None:
        return (f"the allocator {type(allocator).__name__} has no compiled form; the built-ins "
                "are QPAllocation, PseudoInverseAllocation")
    if getattr(allocator, "layout", thrusters.layout) is not thrusters.layout:
        return "the allocator and the thrusters must share one layout"
    return None


def uncovered_run(
    controller: Any, plant: Any, sensors: Any = None, actuators: Any = None,
    environment: Any = None, reference: Any = None, observer: Any = None, *,
    allocator: Any = None, thrusters: Any = None,
) -> str | None:
    """:func:`covers`, plus the recorded ``reference`` (Sinusoid, Line or Tabulated), the
    observer and a thruster layout's blocks (:func:`thrusters_reason`).

    An observer is covered when it has a compiled form (a built-in one of
    :mod:`shiptrack.control.observers` by exact type, or a block with
    ``compiled()``) and the controller takes the state (``inputs = "state"``), the
    only kind that takes an estimate.
    """
    from shiptrack.blocks import inputs_of

    reason = covers(controller, plant, sensors, actuators, environment)
    if reason is None and observer is not None:
        reason = _block_reason(observer, "observer")
        if reason is None and inputs_of(controller) != "state":
            reason = (f"an observer ({type(observer).__name__}) feeds a full-state "
                      f"controller; {type(controller).__name__} takes measurements")
    if reason is None and reference is not None and type(reference) not in _REFERENCES:
        reason = ("the recorded reference must be a Sinusoid, Line or Tabulated, got "
                  f"{type(reference).__name__}")
    if reason is None:
        reason = thrusters_reason(allocator, thrusters)
    if reason is None and thrusters is not None and actuators is not None:
        reason = "actuators: a thruster layout (allocator, thrusters) replaces the actuators"
    return reason


def covers(
    controller: Any, plant: Any, sensors: Any = None, actuators: Any = None,
    environment: Any = None,
) -> str | None:
    """None when the compiled loop runs every block, else a one-line reason.

    The controller needs a compiled form: a built-in block by its exact type
    (:mod:`shiptrack.sim.compiled.blocks`), or a block with ``compiled()`` (a
    plugin's), run the same way.  The loop's other blocks by exact type
    (``type(x) is Gnss``): the compiled loop re-implements their methods, so a
    subclass with its own method must run on the readable loop.  A controller class
    with a ``readable_only`` string (the NMPC law of :mod:`shiptrack.control.nmpc`,
    which calls CasADi) gives that string as the reason.
    """
    reason = _block_reason(controller, "controller")
    if reason is not None:
        return reason
    if type(plant) not in (Plant, Vessel):
        return f"plant must be a Plant or Vessel, got {type(plant).__name__}"
    if sensors is not None:
        if type(sensors) is not SensorSuite:
            return f"sensors must be a SensorSuite, got {type(sensors).__name__}"
        for name, cls in (("gnss", Gnss), ("compass", Compass), ("gyro", YawRateGyro)):
            value = getattr(sensors, name)
            if value is not None and type(value) is not cls:
                return f"sensors.{name} must be exactly {cls.__name__}, got {type(value).__name__}"
    if actuators is not None and type(actuators) is not Actuators:
        return f"actuators must be Actuators, got {type(actuators).__name__}"
    if environment is not None:
        if type(environment) is not Environment:
            return f"environment must be an Environment, got {type(environment).__name__}"
        checks = (
            ("current", (ConstantCurrent, GaussMarkovCurrent)),
            ("wind", (Wind,)),
            ("waves", (Waves,)),
            ("random_force", (RandomHeldForce, NoDisturbance)),
            ("wind_coefficients", (WindCoefficients,)),
            ("hull", (HullBox,)),
        )
        for name, classes in checks:
            value = getattr(environment, name)
            if value is not None and type(value) not in classes:
                allowed = " or ".join(c.__name__ for c in classes)
                return f"environment.{name} must be exactly {allowed}, got {type(value).__name__}"
    return None


def pack_plant(p: Array, plant: Plant) -> None:
    """Write the true ship's ``M``, ``M^-1``, ``D``, ``D_abs``, ``D_sq`` into ``p`` (row-major)."""
    k = _kernels()
    p[k.P_M:k.P_M + 9] = plant.M.ravel()
    p[k.P_MINV:k.P_MINV + 9] = plant.M_inv.ravel()
    p[k.P_D:k.P_D + 9] = plant.D.ravel()
    p[k.P_DABS:k.P_DABS + 27] = plant.D_abs.ravel()
    p[k.P_DSQ:k.P_DSQ + 27] = plant.D_sq.ravel()


def _initial(form: Any, block: Any) -> Array:
    """The compiled form's first state, checked: ``state_size`` floats."""
    state = form.initial_state if form.initial_state is not None else block.initial_state()
    arr = np.zeros(0) if state is None else np.asarray(state, dtype=float)
    if arr.shape != (int(form.state_size),):
        raise TypeError(f"{type(block).__name__}: a compiled form's first state must be "
                        f"state_size = {form.state_size} floats, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def pack_thrusters(p: Array, allocator: Any, thrusters: Any) -> dict[str, Any]:
    """A thruster layout's blocks, packed: the thrusters into ``p`` (``P_THR``, ``P_TPAR``)
    and the allocator's compiled form (``apar``, ``aini``, ``aform``); empty without."""
    from shiptrack.sim.compiled.blocks import propulsion

    k = _kernels()
    if thrusters is None:
        return dict(aform=None, apar=np.zeros(0), aini=np.zeros(0), n_thr=0)
    r = len(thrusters.names)
    lo, hi = thrusters.budget
    p[k.P_THR], p[k.P_THR + 1] = 1.0, r
    p[k.P_THR + 2:k.P_THR + 5] = lo
    p[k.P_THR + 5:k.P_THR + 8] = hi
    tp = propulsion.pack(thrusters)
    p[k.P_TPAR:k.P_TPAR + tp.size] = tp
    aform = _form(allocator)
    apar = np.ascontiguousarray(np.asarray(aform.params, dtype=float).ravel())
    aini = _initial(aform, allocator) if aform.initial_state is not None else None
    if aini is None or aini.size < 2 * r:
        raise TypeError(f"{type(allocator).__name__}: an allocator's compiled state must start "
                        f"with its last thrusts and angles (2 r = {2 * r} numbers)")
    return dict(aform=aform, apar=apar, aini=aini, n_thr=r)


def pack_blocks(p: Array, controller: Any, observer: Any = None) -> dict[str, Any]:
    """The controller's and the observer's compiled forms, packed for the driver.

    Writes the period, the controller's reference (``P_CREF``, its input ``y``) and its
    copy of the thrusters (``P_CACT``) into ``p``; returns ``ptab``, the table of a
    tabulated reference, which the caller appends to ``p`` (at ``N_PAR``, setting
    ``p[P_NTAB]``: :func:`append_tables`), ``cform``, ``oform`` (None
    without an observer), their ``cpar``, ``opar``, ``cini``, ``oini``, ``blk``
    (``B_*``) and ``pair`` (the two functions and whether the controller takes the
    state: what selects the tick, :mod:`shiptrack.sim.compiled.generated`).
    """
    from shiptrack.blocks import inputs_of

    k = _kernels()
    cform = _form(controller)
    oform = None if observer is None else _form(observer)
    p[k.P_H] = controller.period
    head, ptab = k.reference_pack(getattr(controller, "reference", None), k.N_PAR)
    p[k.P_CREF:k.P_CREF + 15] = head
    model = getattr(controller, "actuator_model", None)
    if model is not None:
        p[k.P_CACT] = 1.0
        p[k.P_CACT + 1:k.P_CACT + 4] = model.limit
        p[k.P_CACT + 4:k.P_CACT + 7] = model.rate_limit
        p[k.P_CACT + 7:k.P_CACT + 10] = model.time_constant
    blk = np.zeros(k.N_BLK, dtype=np.int64)
    cpar = np.ascontiguousarray(np.asarray(cform.params, dtype=float).ravel())
    opar = (np.zeros(0) if oform is None else
            np.ascontiguousarray(np.asarray(oform.params, dtype=float).ravel()))
    cini = _initial(cform, controller)
    oini = np.zeros(0) if oform is None else _initial(oform, observer)
    blk[k.B_NCP], blk[k.B_NOP], blk[k.B_NCS], blk[k.B_NOS] = (cpar.size, opar.size,
                                                              cini.size, oini.size)
    blk[k.B_CSTATUS] = -1 if cform.status is None else int(cform.status)
    sig = [start + i for start, n in cform.signals.values() for i in range(n)]
    if len(sig) > k.N_SIG or any(not 0 <= i < cini.size for i in sig):
        raise TypeError(f"{type(controller).__name__}: a compiled form records at most "
                        f"{k.N_SIG} signals, each inside its state; got {dict(cform.signals)}")
    blk[k.B_NSIG] = len(sig)
    blk[k.B_HASOBS] = 0 if oform is None else 1
    blk[k.B_SIG:k.B_SIG + len(sig)] = sig
    pair = (cform.function, None if oform is None else oform.function,
            inputs_of(controller) == "state")
    bias_at = -1  # the observer's b_hat in its state, fed forward by the tick
    if getattr(controller, "bias_feedforward", False):
        if oform is None or oform.bias is None:
            raise TypeError(f"{type(controller).__name__}: bias_feedforward needs an observer "
                            "whose compiled form has a bias estimate (passive, ekf)")
        bias_at = int(oform.bias)
        if not 0 <= bias_at <= oini.size - 3:
            raise TypeError(f"the observer's compiled form puts its bias at {bias_at}, outside "
                            f"its state of {oini.size}")
    return dict(cform=cform, oform=oform, cpar=cpar, opar=opar, cini=cini, oini=oini,
                blk=blk, pair=pair, ptab=ptab, bias_at=bias_at)


def pack_actuators(p: Array, actuators: Actuators | None) -> None:
    """Write the thrusters' limits, rate limits and lags into ``p`` (flag 0: none)."""
    k = _kernels()
    p[k.P_ACT] = 0.0
    if actuators is not None:
        p[k.P_ACT] = 1.0
        p[k.P_ACT + 1:k.P_ACT + 4] = actuators.limit
        p[k.P_ACT + 4:k.P_ACT + 7] = actuators.rate_limit
        p[k.P_ACT + 7:k.P_ACT + 10] = actuators.time_constant


def pack_environment(
    p: Array, env: EnvironmentRealisation
) -> tuple[Array, Array, Array, Array, Array]:
    """Write a realised environment's scalars into ``p``; return its arrays.

    Returns ``(wave (4, n), wind (3, n), cur (3, n), rfb (n + 1,), rfv (n, 3))``
    (layouts in :mod:`shiptrack.sim.compiled.sampled_kernels`).  The wave
    row 2 is ``a 2 rho g (1 - e^{-k T}) / k`` and the drift sum
    ``sum a^2 (1 - e^{-2 k T})`` is formed here, with numpy, as the readable
    :func:`~shiptrack.world.environment.drift_force` does.
    """
    k = _kernels()
    wind = np.zeros((3, 0))
    if env.wind is not None and env.wind_coefficients is not None:
        w, wc = env.wind, env.wind_coefficients
        p[k.P_WIND] = 1.0
        p[k.P_WIND + 1] = w.mean_speed
        p[k.P_WIND + 2] = math.cos(w.direction)
        p[k.P_WIND + 3] = math.sin(w.direction)
        p[k.P_WIND + 4:k.P_WIND + 7] = (wc.cx, wc.cy, wc.cn)
        p[k.P_WIND + 7:k.P_WIND + 11] = (wc.frontal_area, wc.lateral_area, wc.length,
                                         wc.rho_air)
        p[k.P_WIND + 11] = w.frequency.size
        wind = np.array([2 * np.pi * w.frequency, w.amplitude, w.phase]).reshape(3, -1)

    wave = np.zeros((4, 0))
    if env.waves is not None and env.hull is not None:
        sea, hull = env.waves, env.hull
        rg = hull.rho * hull.g
        Z = -np.expm1(-sea.k * hull.draft) / sea.k
        wave = np.array([sea.omega, sea.k, sea.amplitude * (2.0 * rg * Z), sea.phase])
        p[k.P_WAVE] = 1.0 if env.first_order else 0.0
        p[k.P_WAVE + 1] = sea.k.size
        p[k.P_WAVE + 2] = math.cos(sea.direction)
        p[k.P_WAVE + 3] = math.sin(sea.direction)
        p[k.P_WAVE + 4] = hull.length
        p[k.P_WAVE + 5] = hull.beam
        if env.drift_coefficient > 0:
            p[k.P_WAVE + 6] = 1.0
            p[k.P_WAVE + 7] = env.drift_coefficient * 0.5 * hull.rho * hull.g
            r2 = -np.expm1(-2.0 * sea.k * hull.draft)
            p[k.P_WAVE + 8] = float(sea.amplitude**2 @ r2)

    cur = np.zeros((3, 0))
    if env.current is not None:
        c = env.current
        cur = np.array([c.times, c.speed, c.direction], dtype=float)
    p[k.P_NCUR] = cur.shape[1]

    rfb = np.asarray(env.force_breaks, dtype=float)
    rfv = np.asarray(env.force_values, dtype=float).reshape(-1, 3)
    p[k.P_NRF] = rfv.shape[0]
    p[k.P_NRFB] = rfb.size
    return wave, wind, cur, rfb, rfv


def pack_sensor(real: SensorRealisation, sens: Array) -> None:
    """Write one sensor realisation into ``sens`` (7, n): times, available, noise, bias, valid."""
    n = real.times.size
    sens[0, :n] = real.times
    sens[1, :n] = real.available
    dim = real.noise.shape[1]
    sens[2:2 + dim, :n] = real.noise.T
    sens[4:4 + dim, :n] = real.bias.T
    sens[6, :n] = real.valid


def append_tables(p: Array, *tables: Array) -> Array:
    """``p`` (``N_PAR`` numbers) with the tables of its tabulated references appended in
    order (their headers already point there) and ``p[P_NTAB]`` their length."""
    k = _kernels()
    out = np.concatenate((p[:k.N_PAR], *tables))
    out[k.P_NTAB] = out.size - k.N_PAR
    return out


def pack_run(
    controller: SampledController,
    plant: Plant | Vessel,
    eta0: ArrayLike,
    nu0: ArrayLike,
    *,
    sensors: SensorSuite | None = None,
    actuators: Actuators | None = None,
    environment: Environment | None = None,
    options: LoopOptions | None = None,
    reference: Sinusoid | Line | Tabulated | None = None,
    observer: Any = None,
    allocator: Any = None,
    thrusters: Any = None,
) -> dict[str, Any]:
    """Realise the random blocks and pack one run into arrays for the kernels.

    Arguments as :func:`simulate_sampled_compiled`.  Returns a dict with
    ``par`` (scalars, layout ``P_*`` of the kernels), ``wave``, ``wind``,
    ``cur``, ``rfb``, ``rfv``, ``sens`` (one run's arrays, unpadded),
    ``method`` and the blocks (for the result's stats).
    """
    k = _kernels()
    reason = uncovered_run(controller, plant, sensors, actuators, environment, reference,
                           observer, allocator=allocator, thrusters=thrusters)
    if reason is not None:
        raise TypeError(f"the compiled sampled loop does not cover this run: {reason}")
    if reference is None:
        reference = getattr(controller, "reference", None)
        if reference is None:
            raise TypeError("the compiled loop records the error against a reference: give "
                            "reference= (the controller has none)")
    opts = options or LoopOptions()
    if opts.method not in METHODS:
        raise ValueError(f"the compiled loop integrates with an explicit pair {METHODS}; "
                         f"options.method = {opts.method!r} is on the readable loop only")
    plant = plant if isinstance(plant, Plant) else Plant.from_vessel(plant)
    sensors = sensors or SensorSuite()
    env_params = environment or Environment()
    env = env_params.realise(opts.t_final)
    h = controller.period
    n_ticks = math.floor(opts.t_final / h * (1 + 1e-12)) + 1
    y0 = np.concatenate((np.asarray(eta0, dtype=float), np.asarray(nu0, dtype=float)))
    if y0.shape != (6,) or not np.all(np.isfinite(y0)):
        raise ValueError("eta0 and nu0 must be 3 finite numbers each")

    p = np.zeros(k.N_PAR)
    pack_plant(p, plant)
    blocks = pack_blocks(p, controller, observer)
    pack_actuators(p, actuators)
    thr = pack_thrusters(p, allocator, thrusters)
    blocks["blk"][k.B_NAP], blocks["blk"][k.B_NAS] = thr["apar"].size, thr["aini"].size
    blocks["pair"] = (*blocks["pair"], None if thr["aform"] is None else thr["aform"].function,
                      blocks["bias_at"])
    tables = [blocks["ptab"]]
    if reference is getattr(controller, "reference", None):
        p[k.P_REFR:k.P_REFR + 15] = p[k.P_CREF:k.P_CREF + 15]  # one table for both
    else:
        head, rtab = k.reference_pack(reference, k.N_PAR + blocks["ptab"].size)
        p[k.P_REFR:k.P_REFR + 15] = head
        tables.append(rtab)
    wave, wind, cur, rfb, rfv = pack_environment(p, env)

    reals = []
    cut_cap = 4 + rfb.size + 3 * thr["n_thr"]
    for i, name in enumerate(("gnss", "compass", "gyro")):
        sensor = getattr(sensors, name)
        if sensor is None:
            reals.append(None)
            continue
        real = sensor.realise(opts.t_final)
        reals.append(real)
        off = k.P_SENS + 4 * i
        p[off:off + 4] = (1.0, real.times.size, sensor.dim, 1.0 if sensor.wraps else 0.0)
        cut_cap += int(math.ceil(h * sensor.rate)) + 2
    ns = max([1] + [r.times.size for r in reals if r is not None])
    sens = np.zeros((3, 7, ns))
    for i, real in enumerate(reals):
        if real is not None:
            pack_sensor(real, sens[i])

    *_, order, dop = tableau(opts.method)
    p[k.P_TFINAL] = opts.t_final
    p[k.P_RTOL] = opts.rtol
    p[k.P_ATOL] = opts.atol
    p[k.P_DIVB] = opts.divergence_bound
    p[k.P_SPEEDB] = opts.speed_bound
    p[k.P_NTICKS] = n_ticks
    p[k.P_Y0:k.P_Y0 + 6] = y0
    p[k.P_CUTCAP] = cut_cap
    p[k.P_ORDER] = order
    p[k.P_DOP] = 1.0 if dop else 0.0
    p = append_tables(p, *tables)
    return dict(par=p, wave=wave, wind=wind, cur=cur, rfb=rfb, rfv=rfv, sens=sens,
                method=opts.method, n_ticks=n_ticks, controller=controller, plant=plant,
                options=opts, observer=observer, **blocks, **thr, allocator=allocator,
                thrusters=thrusters,
                sensors=[n for n, r in zip(("gnss", "compass", "gyro"), reals, strict=True)
                         if r is not None])


def stack_runs(packs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack packed runs into zero-padded batch arrays (one row per run) and outputs.

    All runs must use the same integration method and the same controller and
    observer kernels (one tick).  The outputs ``out`` (NaN-filled), ``info``,
    ``finfo`` and the blocks' final states ``cfin``, ``ofin`` are preallocated here.
    """
    k = _kernels()
    if not packs:
        raise ValueError("no runs to stack")
    methods = {pk["method"] for pk in packs}
    if len(methods) != 1:
        raise ValueError(f"all runs of a batch must use one method, got {sorted(methods)}")
    pairs = {_pair_key(pk) for pk in packs}
    if len(pairs) != 1:
        raise ValueError("all runs of a batch must use one controller and observer kernel "
                         "(simulate_sampled_many groups them)")
    n = len(packs)

    def pad(name: str, shape_tail: tuple[int, ...]) -> Array:
        arrs = [np.asarray(pk[name], dtype=float) for pk in packs]
        width = max([a.shape[-1] if a.ndim else 0 for a in arrs] + [1])
        out = np.zeros((n, *shape_tail, width))
        for i, a in enumerate(arrs):
            out[i, ..., :a.shape[-1]] = a
        return out

    rfv_len = max([pk["rfv"].shape[0] for pk in packs] + [1])
    rfv = np.zeros((n, rfv_len, 3))
    for i, pk in enumerate(packs):
        rfv[i, :pk["rfv"].shape[0]] = pk["rfv"]
    n_ticks = max(pk["n_ticks"] for pk in packs)
    cini, oini, aini = pad("cini", ()), pad("oini", ()), pad("aini", ())
    r_max = max(pk["n_thr"] for pk in packs)
    n_cols = k.N_COLS + (3 + k.N_THR_COLS * r_max if r_max else 0)
    return dict(
        par=pad("par", ()),  # rows differ in length by their reference tables
        wave=pad("wave", (4,)), wind=pad("wind", (3,)), cur=pad("cur", (3,)),
        rfb=pad("rfb", ()), rfv=rfv, sens=pad("sens", (3, 7)),
        cpar=pad("cpar", ()), opar=pad("opar", ()), cini=cini, oini=oini,
        apar=pad("apar", ()), aini=aini, afin=np.full(aini.shape, np.nan),
        blk=np.stack([pk["blk"] for pk in packs]),
        method=packs[0]["method"], pair=packs[0]["pair"],
        out=np.full((n, n_ticks, n_cols), np.nan),
        info=np.zeros((n, k.N_INFO), dtype=np.int64),
        finfo=np.zeros((n, k.N_FINFO)),
        cfin=np.full(cini.shape, np.nan), ofin=np.full(oini.shape, np.nan),
    )


def _pair_key(pack: dict[str, Any]) -> tuple[int, int, bool, int, int]:
    cfun, ofun, state_inputs, afun, bias_at = pack["pair"]
    return id(cfun), id(ofun), state_inputs, id(afun), bias_at


def tick_of(batch: dict[str, Any]) -> Any:
    """The generated tick (a numba ``cfunc``) of a batch's controller and observer kernels."""
    from shiptrack.sim.compiled.generated import driver

    return driver(*batch["pair"]).tick


def run_packed(batch: dict[str, Any], parallel: bool = True, rows: slice | None = None) -> None:
    """Run the rows of ``batch`` (from :func:`stack_runs`), filling its outputs in place.

    ``parallel`` uses the ``prange`` driver; otherwise the rows run one by one
    with the single-run driver.  Both give bit-identical results.  ``rows``
    (a slice, default all) runs a chunk: row slices of the C-contiguous
    arrays are views, so the chunk's results land in the batch's outputs.
    """
    global _MARKED
    ensure_fresh("sampled")  # once per process: no stale cache of the inlined equations
    k = _kernels()
    tick = tick_of(batch)
    A, B, C, E5, E3, _, _ = tableau(batch["method"])
    sel = slice(None) if rows is None else rows
    names = ("par", "wave", "wind", "cur", "rfb", "rfv", "sens")
    args = (*(batch[n][sel] for n in names), A, B, C, E5, E3,
            *(batch[n][sel] for n in ("cpar", "opar", "cini", "oini", "blk", "out", "info",
                                      "finfo", "cfin", "ofin", "apar", "aini", "afin")))
    if parallel:
        import numba

        with numba.parallel_chunksize(1):  # one run per thread at a time: runs differ in cost
            k.run_batch(tick, *args)
    else:
        for r in range(args[0].shape[0]):
            k.run_one(tick, r, *args)
    if not _MARKED and is_compiled():
        # The kernels are in numba's cache now (compiled or loaded): auto may use them.
        mark_compiled("sampled")
        _MARKED = True


def _message(code: int, f: Array, controller: SampledController, opts: LoopOptions) -> str:
    k = _kernels()
    t0, t1 = float(f[k.F_T0]), float(f[k.F_T1])
    if code == k.END_SINGULAR:
        return (f"filter singularity at t = {t0:.6g} s: |Atan f| reached pi/2 - "
                f"{controller.singular_margin:g} (singular_policy='stop')")
    if code == k.END_CONTROLLER_NONFINITE:
        return f"controller produced a non-finite value at t = {t0:.6g} s"
    if code == k.END_SPEED:
        return (f"diverged in t = [{t0:.6g}, {t1:.6g}] s: speed exceeded "
                f"{opts.speed_bound:g} m/s")
    if code == k.END_POSITION:
        return (f"diverged at t = {t0:.6g} s: position error exceeded "
                f"{opts.divergence_bound:g} m")
    if code == k.END_STEP_TOO_SMALL:
        return (f"solver failed on [{t0:.6g}, {t1:.6g}] s: Required step size is less "
                "than spacing between numbers.")
    if code == k.END_STEP_BUDGET:
        return step_budget_message(t0, t1, float(f[k.F_T2]))
    if code == k.END_STATE_NONFINITE:
        return f"solver failed on [{t0:.6g}, {t1:.6g}] s: the state became non-finite"
    if code == k.END_OBSERVER_NONFINITE:
        return "the observer's estimate is not finite"
    if code == k.END_ESTIMATE_NONFINITE:
        return f"non-finite state estimate at t = {t0:.6g} s"
    if code == k.END_BLOCK_ERROR:
        return (f"a compiled block (controller, observer or allocator) raised an exception "
                f"at t = {t0:.6g} s, e.g. a division by zero; numba cannot say which or "
                "why: run the readable loop (simulation.engine = \"reference\") to see it")
    if code == k.END_COMMAND_NONFINITE:
        return f"non-finite command at t = {t0:.6g} s"
    return "reached t_final"


_STATUS = {0: Status.OK, 1: Status.FILTER_SINGULAR, 2: Status.DIVERGED, 3: Status.SOLVER_FAILED}


def unpack_result(batch: dict[str, Any], r: int, pack: dict[str, Any],
                  wall_time: float = 0.0) -> SampledResult:
    """The :class:`SampledResult` of row ``r`` of a run batch (``pack``: its :func:`pack_run`)."""
    k = _kernels()
    info, fin = batch["info"][r], batch["finfo"][r]
    n = int(info[k.I_NTICKS])
    o = batch["out"][r, :n]
    ctrl, opts = pack["controller"], pack["options"]
    cform, oform = pack["cform"], pack["oform"]
    about = describe(ctrl)
    stats = {key: v for key, v in about.items() if key != "type"}
    cfin, ofin = batch["cfin"][r], batch["ofin"][r]
    counters = {"n_clipped": 0}  # a law without a filter clips nothing
    counters.update({name: int(cfin[i]) for name, i in cform.counters.items()})
    if oform is not None:
        counters.update({f"observer.{name}": int(ofin[i]) for name, i in oform.counters.items()})
    stats.update(
        n_ticks=n, **counters,
        time_saturated=fin[k.F_TSAT:k.F_TSAT + 3].copy(),
        time_rate_limited=fin[k.F_TRATE:k.F_TRATE + 3].copy(),
        nfev=int(info[k.I_NFEV]), period=ctrl.period, engine="compiled",
        plant=pack["plant"].name, controller=about, method=pack["method"],
        n_steps=int(info[k.I_NSTEPS]), n_rejected=int(info[k.I_NREJECT]),
        sensors=list(pack["sensors"]),
    )

    def cols(a: int, b: int) -> Array:
        return np.ascontiguousarray(o[:, a:b])

    signals: dict[str, Array] = {}
    col = k.O_SIG
    for name, (_, width) in cform.signals.items():
        signals[name] = cols(col, col + width) if width > 1 else o[:, col].copy()
        col += width
    nan3 = np.full((n, 3), np.nan)
    observer = pack.get("observer")
    if observer is not None:
        # the observer reports its estimate (observer.*) and the loop records the
        # estimate the controller got (estimate.*): the same values
        stats["observer"] = describe(observer)
        for name, a in (("eta", k.O_EST_ETA), ("nu", k.O_EST_NU)):
            signals[f"observer.{name}"] = cols(a, a + 3)
        for name, a in (("eta", k.O_EST_ETA), ("nu", k.O_EST_NU)):
            signals[f"estimate.{name}"] = cols(a, a + 3)
    thr_arrays = _unpack_thrusters(batch, r, pack, o, stats)
    return SampledResult(
        t=o[:, k.O_T].copy(), eta=cols(k.O_ETA, k.O_ETA + 3), nu=cols(k.O_NU, k.O_NU + 3),
        eta_d=cols(k.O_ETAD, k.O_ETAD + 3), e=cols(k.O_E, k.O_E + 3),
        position_measured=cols(k.O_POS, k.O_POS + 2), heading_measured=o[:, k.O_HDG].copy(),
        yaw_rate_measured=o[:, k.O_GYRO].copy(),
        eta_used=signals.get("eta_used", nan3).copy(), theta=signals.get("theta", nan3).copy(),
        tau_command=cols(k.O_CMD, k.O_CMD + 3),
        tau_applied=cols(k.O_APPLIED, k.O_APPLIED + 3), tau_env=cols(k.O_ENV, k.O_ENV + 3),
        current=cols(k.O_CUR, k.O_CUR + 2), saturated=o[:, k.O_SAT:k.O_SAT + 3] != 0.0,
        status=_STATUS[int(info[k.I_STATUS])],
        message=_message(int(info[k.I_END]), fin, ctrl, opts),
        stats=stats, wall_time=wall_time, signals=signals, thrusters=thr_arrays,
    )


def _unpack_thrusters(batch: dict[str, Any], r: int, pack: dict[str, Any], o: Array,
                      stats: dict[str, Any]) -> dict[str, Array]:
    """A thruster run's ``result.thrusters`` arrays and stats (as the readable loop's)."""
    k = _kernels()
    n_thr = pack["n_thr"]
    if not n_thr:
        return {}
    fin = batch["finfo"][r]
    afin = batch["afin"][r]
    allocator, aform = pack["allocator"], pack["aform"]
    stats.update(thrusters=list(pack["thrusters"].names),
                 energy=fin[k.F_ENERGY:k.F_ENERGY + n_thr].copy(),
                 time_at_limit=fin[k.F_TLIM:k.F_TLIM + n_thr].copy(),
                 allocation=describe(allocator),
                 **{f"allocation.{name}": int(afin[i]) for name, i in aform.counters.items()})
    base = k.O_THR + 3
    out = {"tau_allocated": np.ascontiguousarray(o[:, k.O_THR:k.O_THR + 3])}
    for name, block in (("thrust_cmd", k.THR_TCMD), ("angle_cmd", k.THR_ACMD),
                        ("thrust", k.THR_THRUST), ("shaft_speed", k.THR_SPEED),
                        ("angle", k.THR_ANGLE), ("power", k.THR_POWER)):
        a = base + block * n_thr
        out[name] = np.ascontiguousarray(o[:, a:a + n_thr])
    return out


def simulate_sampled_compiled(
    controller: SampledController,
    plant: Plant | Vessel,
    eta0: ArrayLike,
    nu0: ArrayLike,
    *,
    sensors: SensorSuite | None = None,
    actuators: Actuators | None = None,
    environment: Environment | None = None,
    options: LoopOptions | None = None,
    reference: Sinusoid | Line | Tabulated | None = None,
    observer: Any = None,
    allocator: Any = None,
    thrusters: Any = None,
) -> SampledResult:
    """Compiled twin of :func:`shiptrack.sim.sampled_loop.simulate_sampled`.

    Same arguments, defaults and result; ``stats`` has the same keys with
    ``engine="compiled"``, plus ``method``, ``n_steps`` and ``n_rejected``.
    Raises ``TypeError`` when :func:`uncovered_run` gives a reason (a block
    the compiled loop does not implement, by exact type, or a reference other
    than Sinusoid/Line/Tabulated), ``ValueError`` for an implicit ``options.method`` or
    non-finite initial conditions.

    Parameters
    ----------
    controller : SampledController or SampledFullState
        The atan law, or a full-state law of :mod:`shiptrack.control.baselines`
        (``PDFeedForward``, ``PIDFeedForward``, ``Backstepping``).
    plant : Plant or Vessel
    eta0, nu0 : array_like (3,)
        Initial pose (m, m, rad) and body velocity (m/s, m/s, rad/s).
    sensors, actuators, environment, options : optional
        As for ``simulate_sampled``.
    reference : Sinusoid, Line or Tabulated, optional
        Trajectory the recorded error and the divergence bound use; default
        ``controller.reference``.
    observer : PassiveObserver, ExtendedKalmanFilter or HighGainObserver, optional
        Feeds its estimate to a ``SampledFullState`` (without one, the law gets
        the true state); the estimate is recorded as ``signals["estimate.eta"]``,
        ``signals["estimate.nu"]`` (and ``observer.eta``, ``observer.nu``).
    allocator, thrusters : optional
        A thruster layout, as for ``simulate_sampled``: a ``QPAllocation`` or
        ``PseudoInverseAllocation`` (or an allocator with ``compiled()``) and its
        ``ThrusterDynamics``; recorded in ``result.thrusters`` and ``stats``.

    Returns
    -------
    SampledResult
    """
    start = time.perf_counter()
    pack = pack_run(controller, plant, eta0, nu0, sensors=sensors, actuators=actuators,
                    environment=environment, options=options, reference=reference,
                    observer=observer, allocator=allocator, thrusters=thrusters)
    batch = stack_runs([pack])
    run_packed(batch, parallel=False)
    return unpack_result(batch, 0, pack, wall_time=time.perf_counter() - start)


def simulate_sampled_many(
    runs: Sequence[dict[str, Any]], parallel: bool = True
) -> list[SampledResult]:
    """Several compiled runs in parallel batches, one per controller and observer kernel pair.

    ``runs`` holds keyword dicts for :func:`pack_run` (``controller``,
    ``plant``, ``eta0``, ``nu0`` and optionally ``sensors``, ``actuators``,
    ``environment``, ``options``, ``reference``, ``observer``).  Each result is bit-identical to
    :func:`simulate_sampled_compiled` of the same run; they come back in the order of ``runs``.
    """
    start = time.perf_counter()
    packs = []
    for run in runs:
        kw = dict(run)
        args = (kw.pop("controller"), kw.pop("plant"), kw.pop("eta0"), kw.pop("nu0"))
        packs.append(pack_run(*args, **kw))
    groups: dict[tuple, list[int]] = {}
    for i, pk in enumerate(packs):
        groups.setdefault((_pair_key(pk), pk["method"]), []).append(i)
    done: list[tuple[dict[str, Any], int]] = [None] * len(packs)  # type: ignore[list-item]
    for rows in groups.values():
        batch = stack_runs([packs[i] for i in rows])
        run_packed(batch, parallel=parallel)
        for j, i in enumerate(rows):
            done[i] = (batch, j)
    wall = time.perf_counter() - start
    return [unpack_result(b, j, packs[i], wall_time=wall) for i, (b, j) in enumerate(done)]
