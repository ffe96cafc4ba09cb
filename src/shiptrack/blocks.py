"""The blocks of a closed loop: one protocol per role, and the signals between them.

A loop (:mod:`shiptrack.sim.sampled_loop`, :mod:`shiptrack.sim.continuous`) is an
assembly of blocks.  It calls them only through these protocols, so any object
that satisfies a protocol plugs in, a user's ten-line PD law as well as the
shipped atan controller, with no change to shiptrack.  Blocks are frozen
parameter objects; all state is explicit, passed in and returned (as in
Gymnasium's ``step`` or diffrax's solver state), never hidden in the object.

=============================  ===================================================
role                           shipped implementation
=============================  ===================================================
:class:`PlantModel`            :class:`shiptrack.model.plant.Plant`
:class:`SensorSet`             :class:`shiptrack.world.sensors.SensorSuite`
:class:`Controller`            :class:`shiptrack.control.sampled.SampledController`
:class:`Observer`              :class:`shiptrack.control.observers.PassiveObserver`,
                               ``ExtendedKalmanFilter``, ``HighGainObserver``
:class:`ActuatorSet`           :class:`shiptrack.world.actuators.Actuators`
:class:`Allocator`             :class:`shiptrack.control.allocators.QPAllocation`,
                               ``PseudoInverseAllocation``
:class:`ThrusterSet`           :class:`shiptrack.world.propulsion.ThrusterDynamics`
:class:`Surroundings`          :class:`shiptrack.world.environment.Environment`
:class:`ReferenceTrajectory`   :class:`shiptrack.world.reference.Sinusoid`, ``Line``
:class:`PiecewiseDisturbance`  :class:`shiptrack.world.disturbance.RandomHeldForce`
=============================  ===================================================

Signals between blocks, SI units and radians throughout:

* sensors -> observer or controller: :class:`Measurement` (position m, heading
  rad, yaw rate rad/s; ``None`` marks a missing sample);
* observer -> controller, or the true state when a full-state controller runs
  without an observer: :class:`Estimate` (``eta`` m, m, rad; ``nu`` m/s, m/s, rad/s);
* controller -> actuators: the body-frame command ``[tau_u, tau_v, tau_r]``
  (N, N, N m), held for one period; with a thruster layout, controller ->
  allocator (the same command) -> thrusters: a thrust (N) and an angle (rad)
  per thruster, held for one period.

A controller or observer may also describe itself and report on its state
(:meth:`Controller.report`, returning a :class:`StepReport`): the loop records
the reported signals per tick, counts the counters, and ends the run when the
report says so.  Without ``report`` the block is taken to be always ``ok``.

Plugins (``docs/plugins.md``).  An installed package may add a controller or an
observer through an entry point of the group ``shiptrack.controllers`` or
``shiptrack.observers`` whose object is a :class:`BlockSpec`: the block's name,
role, parameter schema (a tuple of :class:`Param`) and ``build``.
:mod:`shiptrack.plugins` finds them; ``controller.type`` / ``observer.type``
name them and ``[controller.params]`` / ``[observer.params]`` set their
parameters, checked against the schema.

Compiled form.  A block may also supply ``compiled()``, returning a
:class:`CompiledForm`: a numba function on arrays, with the signatures

* controller: ``step(state: float64[:], y: float64[:], t: float64,
  params: float64[:], out_command: float64[:], out_state: float64[:]) -> None``,
  where ``y`` is ``[x, y, psi, u, v, r, eta_d (3), eta_d' (3), eta_d'' (3)]``
  (15 numbers: the :class:`Estimate`, then ``reference.evaluate(t)``) for
  ``inputs = "state"``, or ``[x, y, psi, r, eta_d (3), eta_d' (3), eta_d'' (3)]``
  (13 numbers; NaN marks a missing channel) for ``inputs = "measurement"``;
  ``out_command`` has 3 numbers (N, N, N m) and ``out_state`` ``state_size``;
* observer: ``update(state: float64[:], y: float64[:], command: float64[:],
  t: float64, params: float64[:], out_estimate: float64[:],
  out_state: float64[:]) -> None`` with ``y = [x, y, psi, r]`` (NaN: missing)
  and ``out_estimate = [x, y, psi, u, v, r]``.

The readable state of a block with a compiled form is a 1-D float array of
``state_size`` numbers, and the compiled function writes its outputs and
nothing else.  :func:`check_controller` checks that the two forms agree on
random inputs (relative 1e-9).  The compiled sampled loop and its batches run a
block's compiled form, a plugin's exactly as a built-in's
(``shiptrack.sim.compiled.generated``: one small tick function per controller and
observer pair, compiled once and cached, keyed on the sources of the blocks' modules,
so a changed plugin is compiled again and never runs stale; the loop itself is
compiled once for every pair); a block without one runs on
the readable loop, and the engine line says so.  ``compiled()`` is called only when
a compiled form is needed, so a plugin's numba module is imported then and not
before.

This module imports nothing from shiptrack but :mod:`shiptrack.checker` (which
imports nothing from shiptrack): every floor may use it.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack import checker as _checker
from shiptrack.checker import ContractError

__all__ = [
    "Measurement",
    "Estimate",
    "StepReport",
    "Controller",
    "Observer",
    "PlantModel",
    "SensorSet",
    "ActuatorSet",
    "Surroundings",
    "ReferenceTrajectory",
    "PiecewiseDisturbance",
    "DiscreteController",
    "report_of",
    "describe",
    "END_STATUSES",
    "Param",
    "BlockSpec",
    "CompiledForm",
    "ROLES",
    "PARAM_KINDS",
    "ContractError",
    "check_controller",
    "check_observer",
    "check_spec",
]

Array = NDArray[np.float64]

#: Statuses a :class:`StepReport` may give to end a run (values of
#: :class:`shiptrack.sim.result.Status`).
END_STATUSES: tuple[str, ...] = ("filter_singular", "diverged", "solver_failed")


@dataclass(frozen=True)
class Measurement:
    """One controller sample.  ``None`` marks a missing channel (a dropout).

    Parameters
    ----------
    position : array_like or None
        Earth-frame ``[x, y]``, m (GNSS).
    heading : float or None
        Compass heading, rad, any branch (e.g. wrapped to ``[-pi, pi)``).
    yaw_rate : float or None
        Gyro yaw rate, rad/s.
    """

    position: ArrayLike | None = None
    heading: float | None = None
    yaw_rate: float | None = None


@dataclass(frozen=True)
class Estimate:
    """Pose and body velocity, estimated by an observer or true.

    Parameters
    ----------
    eta : array_like (3,)
        ``[x, y, psi]``, m, m, rad (earth frame).
    nu : array_like (3,)
        ``[u, v, r]``, m/s, m/s, rad/s (body frame).
    b : array_like (3,) or None
        The observer's estimate of the slowly varying earth-frame bias force ``b``
        of Fossen's control plant model, ``M nu' + C(nu) nu + D nu = tau + R^T(psi) b``
        (N, N, N m; Fossen 2021, ch. 13; Fossen and Strand 1999): what a
        full-state law with ``bias_feedforward`` cancels.  None (the default) for
        an observer without a bias state and for the true state.
    """

    eta: ArrayLike
    nu: ArrayLike
    b: ArrayLike | None = None


@dataclass(frozen=True)
class StepReport:
    """What a controller or observer says about its state after a step.

    Parameters
    ----------
    status : str
        ``"ok"`` to go on (``"waiting"`` too: no command yet); one of
        :data:`END_STATUSES` ends the run with that status.
    message : str
        Why the run ends (with ``status`` in :data:`END_STATUSES`).
    signals : mapping of str to array_like
        Per-tick values to record, e.g. ``{"theta": ..., "eta_used": ...}``.
    counters : mapping of str to int
        Running counts; the last report's values go into ``result.stats``.
    """

    status: str = "ok"
    message: str = ""
    signals: Mapping[str, ArrayLike] = field(default_factory=dict)
    counters: Mapping[str, int] = field(default_factory=dict)

    @property
    def ends_run(self) -> bool:
        """Whether the loop must stop after this step."""
        return self.status in END_STATUSES


@runtime_checkable
class Controller(Protocol):
    """A sampled-data controller: one ``step`` per period ``period`` (s).

    ``step(state, y, t)`` takes the state and the controller's input at time
    ``t`` and returns the body-frame command (N, N, N m) to hold for ``period``
    seconds and the new state; it must not mutate anything.  The input is a
    :class:`Measurement` when the controller's ``inputs`` is ``"measurement"``
    (the default, an output-feedback law), or an :class:`Estimate` when it is
    ``"state"`` (a full-state law: the loop's observer gives it, or, without an
    observer, the true state).

    Optional members the loops use when present: ``inputs`` (str),
    ``report(state) -> StepReport``, ``describe() -> dict`` (static
    parameters for ``result.stats``) and ``actuator_model`` (an
    :class:`ActuatorSet`, the controller's copy of the thrusters, from which
    the loop forms an observer's input force).
    """

    period: float

    def initial_state(self) -> Any: ...

    def step(self, state: Any, y: Any, t: float) -> tuple[Array, Any]: ...


#: The name the first protocol had; the same role.
DiscreteController = Controller


@runtime_checkable
class Observer(Protocol):
    """Turns sampled measurements into an :class:`Estimate` for a full-state controller.

    ``update(state, measurement, command, t)`` is called at every controller
    tick with the newest :class:`Measurement` and the force the controller
    expects over the period that just ended (N, N, N m), and returns the
    estimate at ``t`` and the new state.  That force is the controller's
    command passed through the controller's own copy of the thrusters (its
    ``actuator_model``: saturation, rate limit, lag), run from that model's
    state, which the loop keeps, and averaged over the period; the command
    itself when the controller has no ``actuator_model``; never the plant's
    applied force (that would be an oracle).  Optional: ``report(state) ->
    StepReport`` and ``describe()``.
    """

    def initial_state(self) -> Any: ...

    def update(
        self, state: Any, measurement: Measurement, command: Array, t: float
    ) -> tuple[Estimate, Any]: ...


@runtime_checkable
class PlantModel(Protocol):
    """The true ship: body acceleration from the total force.

    ``acceleration(nu, tau, current, psi)`` is ``nu'`` (m/s^2, m/s^2, rad/s^2)
    for the body velocity ``nu``, the total body force ``tau`` (N, N, N m), the
    earth-frame current ``[V_x, V_y]`` (m/s) and the heading ``psi`` (rad).
    """

    name: str

    def acceleration(
        self, nu: ArrayLike, tau: ArrayLike, current: ArrayLike = ..., psi: float = ...
    ) -> Array: ...


@runtime_checkable
class SensorSet(Protocol):
    """The ship's sensors: ``gnss``, ``compass`` and ``gyro``, each optional.

    Each present sensor has ``rate`` (Hz), ``latency`` (s), ``realise(t_final)``
    (its seeded error sequence) and ``read(realisation, k, truth)``; ``None``
    means ideal (GNSS and compass) or absent (gyro).
    """

    gnss: Any
    compass: Any
    gyro: Any


@runtime_checkable
class ActuatorSet(Protocol):
    """Thrusters: the applied force over one hold period for a held command.

    ``segment(applied, command, dt)`` returns an object that is callable on
    ``s`` in ``[0, dt]`` (the applied force, N, N, N m) with ``end``,
    ``kinks`` (times where the force is not smooth), ``saturated`` and
    ``rate_limited_time``; ``limit`` is the per-axis magnitude limit.
    """

    limit: Any

    def initial_state(self) -> Array: ...

    def segment(self, applied: ArrayLike, command: ArrayLike, dt: float) -> Any: ...


@runtime_checkable
class Allocator(Protocol):
    """Thrust allocation: the controller's body-frame ``tau`` to per-thruster commands.

    ``step(state, tau, t)`` takes the state and the demanded force ``tau``
    (N, N, N m) at tick ``t`` and returns ``(command, new_state)``: ``command``
    has ``thrust`` (N, one per thruster) and ``angle`` (rad, one per thruster;
    fixed thrusters keep theirs), in the order of the :class:`ThrusterSet`'s
    layout; pure, like a controller's ``step``.  Optional: ``report(state)``
    and ``describe()``.  Shipped: :class:`shiptrack.control.allocators.QPAllocation`,
    :class:`shiptrack.control.allocators.PseudoInverseAllocation`.
    """

    def initial_state(self) -> Any: ...

    def step(self, state: Any, tau: Array, t: float) -> tuple[Any, Any]: ...


@runtime_checkable
class ThrusterSet(Protocol):
    """A thruster layout's dynamics: shaft speeds and angles over one hold.

    ``segment(state, command, dt)`` returns an object callable on ``s`` in
    ``[0, dt]`` (the force on the hull ``B(alpha(s)) T(n(s))``, N, N, N m)
    with ``end`` (the next state), ``kinks``, ``thrust(s)``, ``speed(s)``,
    ``angle(s)``, ``power(s)`` and ``energy()``; ``force(thrust, angle)`` is
    ``B(alpha) f``; ``at_limit(command)`` flags commands at a thrust limit;
    ``budget`` is the per-axis ``(tau_min, tau_max)`` of the layout (N, N, N m).
    Shipped: :class:`shiptrack.world.propulsion.ThrusterDynamics`.
    """

    names: Any

    def initial_state(self) -> Any: ...

    def segment(self, state: Any, command: Any, dt: float) -> Any: ...


@runtime_checkable
class Surroundings(Protocol):
    """The sea around the ship: ``realise(t_final)`` gives one seeded realisation.

    The realisation has ``force(t, eta, nu)`` (body frame, N, N, N m; current
    excluded), ``current_velocity(t)`` (earth frame, m/s) and ``breakpoints``
    (times where the force jumps, s).
    """

    def realise(self, t_final: float) -> Any: ...


@runtime_checkable
class ReferenceTrajectory(Protocol):
    """``eta_d(t)`` and its first two derivatives (m, m, rad and rates)."""

    def evaluate(self, t: float) -> tuple[Array, Array, Array]: ...


@runtime_checkable
class PiecewiseDisturbance(Protocol):
    """A body-frame force that is constant between breakpoints (N, N, N m)."""

    def segments(self, t_final: float) -> tuple[Array, Array]: ...


_OK = StepReport()


def report_of(block: Any, state: Any) -> StepReport:
    """``block.report(state)`` when the block has one, else a plain ``ok``."""
    report = getattr(block, "report", None)
    if report is None:
        return _OK
    out = report(state)
    if not isinstance(out, StepReport):
        raise TypeError(
            f"{type(block).__name__}.report must return a shiptrack.blocks.StepReport, "
            f"got {type(out).__name__}"
        )
    return out


def describe(block: Any) -> dict[str, Any]:
    """``block.describe()`` when the block has one, else its class name."""
    fn = getattr(block, "describe", None)
    return dict(fn()) if fn is not None else {"type": type(block).__name__}


def inputs_of(controller: Any) -> Literal["measurement", "state"]:
    """What the controller's ``step`` takes: ``"measurement"`` (default) or ``"state"``."""
    kind = getattr(controller, "inputs", "measurement")
    if kind not in ("measurement", "state"):
        raise ValueError(
            f"{type(controller).__name__}.inputs must be 'measurement' or 'state', got {kind!r}"
        )
    return kind


#: The roles a plugin may fill, and their entry-point groups.
ROLES: dict[str, str] = {"controller": "shiptrack.controllers",
                         "observer": "shiptrack.observers"}

#: Kinds of a :class:`Param` (those of ``shiptrack.io.schema.Key``).
PARAM_KINDS = ("float", "int", "str", "bool", "vec3", "vec3s")


@dataclass(frozen=True)
class Param:
    """One parameter of a plugin block, declared as a scenario key is.

    ``[controller.params] NAME = value`` (or ``observer.params``) sets it; the
    scenario layer checks it exactly as a built-in key
    (``shiptrack.io.schema.Key``): the same messages, bounds and exit code 2.

    Parameters
    ----------
    name : str
        The key under ``[controller.params]`` (a lowercase identifier).
    kind : str
        One of :data:`PARAM_KINDS`: ``"float"``, ``"int"``, ``"str"``,
        ``"bool"``, ``"vec3"`` (3 numbers), ``"vec3s"`` (a number or 3 numbers).
    default : object
        The value when the scenario does not set it (it must be valid).
    unit : str
        SI unit, e.g. ``"rad/s"`` (empty: none).
    doc : str
        One line: what it is.
    low, high : float, optional
        Bounds of every number (``low`` exclusive with ``strict``).
    strict : bool
    choices : tuple of str, optional
        The valid strings of a ``"str"`` parameter.
    allow_inf : bool
        Admit ``inf``.
    """

    name: str
    kind: str
    default: Any
    unit: str = ""
    doc: str = ""
    low: float | None = None
    high: float | None = None
    strict: bool = False
    choices: tuple[str, ...] | None = None
    allow_inf: bool = False


@dataclass(frozen=True)
class BlockSpec:
    """What a plugin's entry point gives: a controller or observer, by name.

    Parameters
    ----------
    name : str
        ``controller.type`` / ``observer.type`` value (lowercase letters,
        digits and ``-``; not a built-in name).
    role : str
        ``"controller"`` or ``"observer"`` (:data:`ROLES`).
    build : callable
        ``build(vessel, reference, period, params)`` returns the block: a
        :class:`Controller` (its ``period`` equal to ``period``) or an
        :class:`Observer`.  ``vessel`` is the controller's nominal model
        (``shiptrack.model.vessel.Vessel``: ``M``, ``D``), ``reference`` a
        :class:`ReferenceTrajectory`, ``period`` the controller period (s) and
        ``params`` a dict ``{name: value}`` of every :class:`Param`, checked.
    params : tuple of Param
        The parameter schema.
    inputs : str
        A controller's input: ``"state"`` (full state, from an observer or the
        truth) or ``"measurement"``; the built block's ``inputs`` must agree.
    description : str
        One line for ``shiptrack controllers``.
    """

    name: str
    role: str
    build: Callable[..., Any]
    params: tuple[Param, ...] = ()
    inputs: str = "state"
    description: str = ""

    def defaults(self) -> dict[str, Any]:
        """``{name: default}`` of every parameter."""
        return {p.name: p.default for p in self.params}


@dataclass(frozen=True)
class CompiledForm:
    """A block's compiled form: a numba function with the documented array signature.

    Parameters
    ----------
    function : callable
        The controller's ``step`` or the observer's ``update`` (module
        docstring: the signatures): a numba ``njit`` function (``cache=True``
        recommended), defined at the top level of an importable module, which the
        compiled loop imports by its module and name.
    params : ndarray
        Its ``params: float64[:]`` argument.
    state_size : int
        Length of the state array.
    initial_state : ndarray, optional
        The compiled form's first state (``state_size`` numbers); default the
        block's ``initial_state()`` as a float array.
    status : int, optional
        Index in the state of an end code the step writes (0: go on; the codes of
        ``shiptrack.sim.compiled.sampled_kernels.END_*``); default none (the block
        never ends a run).
    signals : mapping of str to (int, int), optional
        Per-tick signals read from the state after each step: ``{name: (start,
        length)}`` (at most 9 numbers in all), recorded as ``result.signals[name]``.
    counters : mapping of str to int, optional
        ``{name: index}`` of counters in the final state, for ``result.stats``
        (an observer's as ``observer.NAME``).
    bias : int, optional
        An observer's: index in its state of its bias estimate ``b_hat`` (3
        numbers, the earth-frame force of ``Estimate.b``), which the loop feeds
        forward for a controller with ``bias_feedforward``; default none.
    """

    function: Callable[..., None]
    params: Any
    state_size: int
    initial_state: Any = None
    status: int | None = None
    signals: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    counters: Mapping[str, int] = field(default_factory=dict)
    bias: int | None = None


def check_controller(obj: Any, *, trials: int = 20, seed: int = 0) -> list[str]:
    """Check ``obj`` against the :class:`Controller` contract; the checks that passed.

    Modelled on Gymnasium's ``utils/env_checker.py``: the members and their
    types, the command's shape (3,) and dtype (float) and finiteness on random
    valid inputs, purity (the same state and input give the same outputs, a
    call in between changes nothing, and the state passed in is not mutated),
    and, when the block has ``compiled()``, that its compiled form equals the
    readable one on the same random inputs (relative 1e-9).  numba is imported
    only for that last check (by the block's ``compiled()``).

    Raises
    ------
    ContractError
        The first failure, naming the member (``err.member``) and what would
        be valid (``err.message``).
    """
    return _checker.check_controller(obj, sys.modules[__name__], trials=trials, seed=seed)


def check_observer(obj: Any, *, trials: int = 20, seed: int = 0) -> list[str]:
    """Check ``obj`` against the :class:`Observer` contract (as :func:`check_controller`).

    Raises
    ------
    ContractError
        The first failure, naming the member and what would be valid.
    """
    return _checker.check_observer(obj, sys.modules[__name__], trials=trials, seed=seed)


def check_spec(spec: Any) -> list[str]:
    """Check a plugin's :class:`BlockSpec`: name, role, ``build`` and the parameter schema.

    The schema: each :class:`Param` of a known kind, unique names, bounds in
    order, and a default that is valid (its kind, bounds and choices).

    Raises
    ------
    ContractError
        Naming the member (``name``, ``params.NAME.default``...).
    """
    return _checker.check_spec(spec, sys.modules[__name__])
