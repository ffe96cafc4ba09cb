"""The sampled-data setup of a scenario: sensors, actuators, sea state, model error.

:func:`sampled_setup` turns the validated scenario table into the objects of
:mod:`shiptrack.sim.sampled_loop`; :func:`shiptrack.simulate` runs them when
``simulation.loop = "sampled"``.  Every choice is explicit in the table (see
``docs/scenarios.md``); nothing falls back silently.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shiptrack.control import tuning
from shiptrack.control.allocators import PseudoInverseAllocation, QPAllocation
from shiptrack.control.baselines import (
    Backstepping,
    PDFeedForward,
    PIDFeedForward,
    SampledFullState,
)
from shiptrack.control.controller import AtanTracking
from shiptrack.control.guidance import LineOfSight
from shiptrack.control.nmpc import CASADI_MISSING, NMPCController, require_casadi
from shiptrack.control.observers import (
    ExtendedKalmanFilter,
    HighGainObserver,
    PassiveGainError,
    PassiveObserver,
    ekf_process_std,
    passive_least_bandwidth,
)
from shiptrack.control.path_following import PathFollowing
from shiptrack.control.sampled import SampledController
from shiptrack.control.windup import SurgeYawBudget
from shiptrack.io import plugin_blocks
from shiptrack.io.schema import KEYS, ScenarioError
from shiptrack.model.model_error import random_plant, scale_plant
from shiptrack.model.plant import Plant
from shiptrack.model.vessel import Vessel
from shiptrack.sim.sampled_loop import LoopOptions
from shiptrack.world.actuators import Actuators
from shiptrack.world.disturbance import Disturbance, RandomHeldForce
from shiptrack.world.environment import (
    ConstantCurrent,
    Environment,
    GaussMarkovCurrent,
    Waves,
    Wind,
)
from shiptrack.world.propulsion import ThrusterDynamics
from shiptrack.world.reference import Reference
from shiptrack.world.sensors import Compass, Gnss, SensorSuite, YawRateGyro
from shiptrack.world.thrusters import LayoutError, ThrusterLayout
from shiptrack.world.vessel_library import VesselRecord, layout_thrust

__all__ = ["SampledSetup", "sampled_setup", "layout_actuators", "check_layout_keys",
           "ACTUATOR_KEYS", "bandwidth", "full_state_law", "observer_block",
           "passive_observer", "controller_choice", "nmpc_controller", "los_controller",
           "EKF_POSITION_STD_FLOOR", "EKF_HEADING_STD_FLOOR", "PASSIVE_BIAS_TIME"]

KEYS_DEFAULT = {k: KEYS[k].default for k in ("observer.k2", "observer.k3", "observer.k4",
                                               "observer.wave_filter")}

#: Least measurement std the EKF assumes (exact sensors would make its R zero), m and rad.
EKF_POSITION_STD_FLOOR = 1e-3
EKF_HEADING_STD_FLOOR = 1e-4
#: Bias time constant ``T_b`` of the passive observer, s (Fossen and Strand: 1000 s).
PASSIVE_BIAS_TIME = 1000.0


@dataclass(frozen=True, eq=False)
class SampledSetup:
    """Everything :func:`shiptrack.sim.sampled_loop.simulate_sampled` needs besides the start."""

    #: The atan law, a baseline, the NMPC law or a plugin's block (any ``Controller``).
    controller: SampledController | SampledFullState | NMPCController | Any
    plant: Plant
    sensors: SensorSuite
    actuators: Actuators | None
    environment: Environment
    options: LoopOptions
    observer: Any = None
    #: Provenance of the plugin blocks it runs (:func:`shiptrack.io.plugin_blocks.plugins_used`).
    plugins: tuple[dict[str, str], ...] = ()
    #: With a ``[[thrusters]]`` layout: the allocation block (``allocation.type``) and the
    #: thrusters' dynamics, which replace ``actuators`` (then None).
    allocator: Any = None
    thrusters: ThrusterDynamics | None = None


def _sensor(cls, cfg: dict[str, Any], name: str):
    return cls(
        rate=cfg[f"{name}.rate"], latency=cfg[f"{name}.latency"],
        noise_std=cfg[f"{name}.noise_std"], bias=cfg[f"{name}.bias"],
        random_walk=cfg[f"{name}.random_walk"], dropout=cfg[f"{name}.dropout"],
        seed=int(cfg[f"{name}.seed"]),
    )


def _plant(cfg: dict[str, Any], record: VesselRecord, nominal: Vessel, overridden: bool) -> Plant:
    plant = Plant.from_vessel(nominal) if overridden else record.plant()
    scales = (cfg["model_error.m_scale"], cfg["model_error.d_scale"])
    if any(np.any(np.asarray(f, dtype=float) != 1.0) for f in scales):  # else not "(scaled)"
        plant = scale_plant(plant, *scales)
    if cfg["model_error.rel_std"] > 0:
        plant = random_plant(plant, cfg["model_error.rel_std"], int(cfg["model_error.seed"]))
    return plant


def _environment(
    cfg: dict[str, Any], record: VesselRecord, disturbance: Disturbance
) -> Environment:
    current = None
    if cfg["current.type"] == "constant":
        current = ConstantCurrent(cfg["current.speed"], cfg["current.direction"])
    elif cfg["current.type"] == "gauss-markov":
        current = GaussMarkovCurrent(
            mean_speed=cfg["current.speed"], direction=cfg["current.direction"],
            speed_std=cfg["current.speed_std"], time_constant=cfg["current.time_constant"],
            seed=int(cfg["current.seed"]),
        )
    wind = None
    if cfg["wind.mean_speed"] > 0:
        if record.wind is None:
            raise ScenarioError(
                "wind.mean_speed", f"vessel {record.name!r} has no wind coefficients; "
                "set wind.mean_speed = 0 or pick a library vessel with a [wind] table"
            )
        wind = Wind(cfg["wind.mean_speed"], cfg["wind.direction"], gusts=cfg["wind.gusts"],
                    seed=int(cfg["wind.seed"]))
    waves = None
    if cfg["waves.hs"] > 0:
        if record.hull is None:
            raise ScenarioError(
                "waves.hs", f"vessel {record.name!r} has no hull dimensions for wave loads; "
                "set waves.hs = 0 or pick a library vessel with a [hull] table"
            )
        waves = Waves(hs=cfg["waves.hs"], tp=cfg["waves.tp"], direction=cfg["waves.direction"],
                      gamma=cfg["waves.gamma"] or None, seed=int(cfg["waves.seed"]))
    return Environment(
        current=current, wind=wind, waves=waves,
        random_force=disturbance if isinstance(disturbance, RandomHeldForce) else None,
        wind_coefficients=record.wind, hull=record.hull,
    )


def _actuators(cfg: dict[str, Any]) -> Actuators | None:
    limit = np.asarray(cfg["actuators.limit"], dtype=float)
    rate = np.asarray(cfg["actuators.rate_limit"], dtype=float)
    lag = np.asarray(cfg["actuators.time_constant"], dtype=float)
    if np.all(np.isinf(limit)) and np.all(np.isinf(rate)) and np.all(lag == 0):
        return None
    return Actuators(limit=limit, rate_limit=rate, time_constant=lag)


#: The keys of a scenario's [actuators] table, which a thruster layout replaces.
ACTUATOR_KEYS = ("actuators.limit", "actuators.rate_limit", "actuators.time_constant")


def layout_actuators(layout: ThrusterLayout) -> dict[str, Any]:
    """The per-axis ``actuators.*`` values a layout stands for (what the tuning rules see):
    :func:`shiptrack.world.vessel_library.layout_thrust` (the symmetric force budget, no
    rate limit, the slowest shaft's lag)."""
    act = layout_thrust(layout)
    if act is None:
        raise ValueError("the layout has no authority both ways on some axis (underactuated); "
                         "the sampled loop does not run such layouts yet")
    return {"actuators.limit": act.limit.tolist(),
            "actuators.rate_limit": float("inf"),      # as the key's default: none
            "actuators.time_constant": act.time_constant.tolist()}


def check_layout_keys(cfg: dict[str, Any], given: set[str], record: VesselRecord) -> None:
    """Refuse, naming the key, what a vessel's layout (or its absence) rules out; record
    the layout's per-axis budget in ``actuators.*`` (:func:`layout_actuators`).

    With a layout: an ``actuators.*`` key other than the value the layout gives
    (the recorded value of a summary passes).  Without one: any ``allocation.*``
    key.
    """
    vkey = "vessel.file" if cfg["vessel.file"] else "vessel.preset"
    if record.layout is None:
        for key in sorted(given):
            if key.startswith("allocation."):
                raise ScenarioError(key, f"{vkey} {record.name!r} has no [[thrusters]] layout; "
                                    "allocation runs only for a vessel file with one "
                                    "(docs/thrusters.md), e.g. vessel.preset = "
                                    '"supply-vessel-dp"')
        return
    if cfg["simulation.loop"] != "sampled":
        return
    if layout_thrust(record.layout) is None:  # underactuated: no per-axis model stands for it
        kind = cfg["controller.type"]
        if kind != "los":
            raise ScenarioError("controller.type", f"{kind!r} is a fully actuated law (it "
                                f"needs a sway force); {vkey} {record.name!r} is declared "
                                "underactuated (its thrusters give no force both ways on "
                                'some axis): use controller.type = "los" (path following '
                                "of a [mission], docs/missions.md)")
        for key in ACTUATOR_KEYS:
            if key in given:
                raise ScenarioError(key, f"{vkey} {record.name!r} has a [[thrusters]] layout, "
                                    "whose thrusters replace [actuators]; remove [actuators]")
        return
    try:
        derived = layout_actuators(record.layout)
    except ValueError as exc:
        raise ScenarioError(vkey, f"{record.name!r}: {exc}") from None
    for key in ACTUATOR_KEYS:
        if key in given and not np.array_equal(np.broadcast_to(np.asarray(cfg[key], float), 3),
                                               np.broadcast_to(np.asarray(derived[key], float), 3)):
            raise ScenarioError(key, f"{vkey} {record.name!r} has a [[thrusters]] layout, whose "
                                "force budget replaces [actuators]; give one or the other (a "
                                "vessel file with [thrust] limits, or remove [actuators])")
    cfg.update(derived)


def _allocation(cfg: dict[str, Any], record: VesselRecord, period: float):
    """``(allocator, thrusters)`` of a vessel's layout and the ``allocation.*`` keys."""
    layout = record.layout
    where = "vessel.file" if cfg["vessel.file"] else "vessel.preset"
    try:
        thrusters = ThrusterDynamics(layout)
    except LayoutError as exc:
        raise ScenarioError(where, str(exc)) from None
    per = layout.weights or (1.0,) * len(layout.thrusters)  # the file's thrusters[i].weight
    if cfg["allocation.type"] == "pinv":
        return PseudoInverseAllocation(layout, period, weights=layout.weights), thrusters
    weights = tuple(float(cfg["allocation.thrust_weight"]) * w for w in per)
    cost = cfg["allocation.cost"]
    if cost == "auto":  # the power model needs every shaft's torque coefficient
        cost = ("power" if all(t.shaft.kq_forward is not None for t in layout.thrusters)
                else "thrust")
    try:
        allocator = QPAllocation(
            layout, period, slack_weight=float(cfg["allocation.slack_weight"]),
            thrust_weights=weights, change_weight=float(cfg["allocation.change_weight"]),
            angle_weight=float(cfg["allocation.angle_weight"]),
            rudder_weight=float(cfg["allocation.rudder_weight"]), cost=cost)
    except ValueError as exc:
        key = "allocation.cost" if "cost" in str(exc) else "allocation"
        raise ScenarioError(key, str(exc)) from None
    return allocator, thrusters


def sampled_setup(
    cfg: dict[str, Any], *, record: VesselRecord, nominal: Vessel, overridden: bool,
    reference: Reference, controller: AtanTracking, disturbance: Disturbance,
    method: str | None = None, law: Any = None, omega_b: np.ndarray | None = None,
) -> SampledSetup:
    """Build the sampled-data loop from a validated scenario table.

    ``nominal`` is the controller's model; the plant is the library vessel's
    full model (with its nonlinear damping) unless ``vessel.m``/``vessel.d``
    were overridden, then scaled and perturbed by ``model_error.*``.  With a
    full-state ``law`` (``controller.type`` not ``"atan"``) the controller is
    :class:`~shiptrack.control.baselines.SampledFullState` and the observer that
    of ``observer.type`` (:func:`observer_block`, from ``omega_b``).
    """
    period = 1.0 / cfg["controller.rate"]
    observer = None
    try:
        if plugin_blocks.is_plugin("controller", cfg["controller.type"]):
            ctrl = plugin_blocks.build_block(cfg, "controller", nominal, reference, period)
            observer = observer_block(cfg, omega_b, nominal, period, reference)
        elif isinstance(law, PathFollowing):  # LOS path following: a sampled block already
            ctrl = law
            observer = observer_block(cfg, omega_b, nominal, period, reference)
        elif isinstance(law, NMPCController):  # a sampled-data law already; its own
            ctrl = law                        # thruster copy is its actuator_model
            observer = observer_block(cfg, omega_b, nominal, period, reference)
        elif law is not None:
            # the controller's own copy of the thrusters (the observer's expected force)
            ctrl = SampledFullState(law, period, actuator_model=_actuators(cfg),
                                    bias_feedforward=cfg["controller.bias_feedforward"])
            observer = observer_block(cfg, omega_b, nominal, period, reference)
        else:
            ctrl = SampledController(
                AtanTracking(nominal, controller.k2, "output"), reference,
                period=period, gain_form=cfg["controller.gain_form"],
                dropout_policy=cfg["controller.dropout_policy"],
                singular_policy=cfg["controller.singular_policy"],
                singular_margin=cfg["controller.singular_margin"],
            )
        loop = {"t_final": cfg["simulation.t_final"], "rtol": cfg["simulation.rtol"],
                "atol": cfg["simulation.atol"],
                "divergence_bound": cfg["simulation.divergence_bound"]}
        if method is not None:  # else the loop's non-stiff default (the plant is not stiff)
            loop["method"] = method
        sensors = SensorSuite(gnss=_sensor(Gnss, cfg, "gnss"),
                              compass=_sensor(Compass, cfg, "compass"),
                              gyro=(_sensor(YawRateGyro, cfg, "gyro") if cfg["gyro.enabled"]
                                    else None))
        allocator = thrusters = None
        actuators = _actuators(cfg)
        if record.layout is not None:  # the layout replaces the per-axis thrusters
            allocator, thrusters = _allocation(cfg, record, period)
            actuators = None
        return SampledSetup(
            controller=ctrl, plant=_plant(cfg, record, nominal, overridden),
            sensors=sensors, actuators=actuators,
            environment=_environment(cfg, record, disturbance), options=LoopOptions(**loop),
            observer=observer, plugins=tuple(plugin_blocks.plugins_used(cfg)),
            allocator=allocator, thrusters=thrusters,
        )
    except ScenarioError:
        raise
    except (ValueError, TypeError) as exc:  # a component's own check, e.g. an odd combination
        raise ScenarioError("scenario (sampled loop)", str(exc)) from None


def bandwidth(cfg: dict[str, Any], record: VesselRecord | None, nominal: Vessel) -> np.ndarray:
    """``controller.bandwidth`` per axis, rad/s; 0 on an axis: the rule's default there.

    The default is :func:`shiptrack.control.tuning.default_bandwidth` for the
    law of ``controller.type`` (the atan law and NMPC at PD's) and ``controller.damping``:
    the force budget of the scenario's ``actuators.limit`` (sampled loop) where
    finite, else the vessel file's ``[thrust] limit``, else none; in the sampled
    loop also the scenario's ``actuators.rate_limit`` and ``actuators.time_constant``
    (the thrusters the plant has) and the period ``1 / controller.rate``.
    """
    given = np.asarray(cfg["controller.bandwidth"], dtype=float)
    limits = None
    if record is not None and record.actuators is not None:
        limits = np.asarray(record.actuators.limit, dtype=float)
    rate_limit = time_constant = period = None
    if cfg["simulation.loop"] == "sampled":
        own = np.asarray(cfg["actuators.limit"], dtype=float)
        if np.any(np.isfinite(own)):
            limits = own if limits is None else np.where(np.isfinite(own), own, limits)
        rate_limit = cfg["actuators.rate_limit"]
        time_constant = cfg["actuators.time_constant"]
        period = 1.0 / float(cfg["controller.rate"])
    kind = cfg["controller.type"]
    # The atan law, NMPC and plugins take PD's bandwidth (NMPC and plugins for their
    # observer's bandwidth).
    law = kind if kind in ("pd", "pid", "backstepping") else "pd"
    try:
        default = tuning.default_bandwidth(
            nominal, limits, law=law,
            zeta=float(cfg["controller.damping"]), rate_limit=rate_limit,
            time_constant=time_constant, period=period)
    except ValueError as exc:
        raise ScenarioError("controller.bandwidth", f"the default bandwidth: {exc}") from None
    return np.where(given > 0, given, default)


def full_state_law(cfg: dict[str, Any], omega_b: np.ndarray, nominal: Vessel,
                   reference: Reference) -> Any:
    """The law of ``controller.type`` (not ``"atan"``) with gains from ``omega_b``.

    PID gets the controller's copy of the thrusters' limits for its anti-windup:
    the scenario's ``actuators.limit`` in the sampled loop (none in the
    continuous loop, which has no thrusters).
    """
    kind, zeta = cfg["controller.type"], float(cfg["controller.damping"])
    try:
        if kind == "pd":
            return PDFeedForward(nominal, reference, **tuning.pd_gains(omega_b, zeta))
        if kind == "pid":
            limit = (cfg["actuators.limit"] if cfg["simulation.loop"] == "sampled"
                     else np.inf)
            return PIDFeedForward(nominal, reference, **tuning.pid_gains(omega_b, zeta),
                                  limit=limit)
        return Backstepping(nominal, reference,
                            **tuning.backstepping_gains(nominal, omega_b, zeta))
    except ValueError as exc:
        raise ScenarioError("controller.bandwidth", f"controller.type = {kind!r}: {exc}") from None


def observer_block(cfg: dict[str, Any], omega_b: np.ndarray, nominal: Vessel,
                   period: float, reference: Reference | None = None) -> Any:
    """The observer of ``observer.type`` (None for ``"none"``), gains from its bandwidth.

    ``observer.bandwidth`` (0 on an axis: the noise rule of
    :func:`shiptrack.control.tuning.observer_bandwidth` there, from the GNSS and
    compass noise std and ``actuators.limit``; the passive observer's raised to
    :func:`~shiptrack.control.observers.passive_least_bandwidth`).  The EKF assumes the
    scenario's sensor noise std with floors :data:`EKF_POSITION_STD_FLOOR`,
    :data:`EKF_HEADING_STD_FLOOR`; the
    passive observer's wave filter is tuned to ``2 pi / waves.tp``, and its gains
    are ``observer.k2``, ``observer.k3``, ``observer.k4`` where > 0
    (:func:`passive_observer`; refused for another observer).  A plugin observer
    is built from its ``observer.params`` (:func:`shiptrack.io.plugin_blocks.build_block`).
    """
    kind = cfg["observer.type"]
    if cfg["observer.wave_filter"] is None:  # unset: on for the passive observer in waves
        cfg["observer.wave_filter"] = kind == "passive" and float(cfg["waves.hs"]) > 0
    if kind == "none":
        return None
    if plugin_blocks.is_plugin("observer", kind):
        for key in ("observer.k2", "observer.k3", "observer.k4", "observer.wave_filter"):
            default = False if key == "observer.wave_filter" else KEYS_DEFAULT[key]
            if np.any(np.asarray(cfg[key]) != default):
                raise ScenarioError(key, f'is the built-in passive observer\'s; plugin '
                                    f'observer.type = "{kind}" takes [observer.params]')
        return plugin_blocks.build_block(cfg, "observer", nominal, reference, period)
    given = np.asarray(cfg["observer.bandwidth"], dtype=float)
    noise = (float(cfg["gnss.noise_std"]), float(cfg["gnss.noise_std"]),
             float(cfg["compass.noise_std"]))
    rule = tuning.observer_bandwidth(omega_b, noise, tuning.unknown_acceleration(
        nominal, cfg["actuators.limit"]))
    if kind == "passive" and np.any(given <= 0):  # its gains need a bandwidth above the
        wave = (2 * np.pi / float(cfg["waves.tp"]) if cfg["observer.wave_filter"]  # damping
                else None)
        rule = np.maximum(rule, passive_least_bandwidth(
            nominal, float(cfg["controller.damping"]), PASSIVE_BIAS_TIME,
            wave_frequency=wave))
    omega_o = np.where(given > 0, given, rule)
    cfg["observer.bandwidth"] = omega_o.tolist()
    if cfg["observer.wave_filter"] and kind != "passive":
        raise ScenarioError("observer.wave_filter", 'the wave filter is part of observer.type '
                            f'= "passive"; {kind!r} has none')
    given_gains = {key: np.broadcast_to(np.asarray(cfg[f"observer.{key.lower()}"], dtype=float),
                                        (3,)) for key in ("K2", "K3", "K4")}
    if kind != "passive":
        for key, value in given_gains.items():
            if np.any(value > 0):
                raise ScenarioError(f"observer.{key.lower()}", "the gains K2, K3, K4 are "
                                    f'the passive observer\'s; observer.type = {kind!r}')
    try:
        if kind == "passive":
            return passive_observer(cfg, given_gains, nominal, period, omega_o)
        if kind == "ekf":
            pos = max(float(cfg["gnss.noise_std"]), EKF_POSITION_STD_FLOOR)
            hdg = max(float(cfg["compass.noise_std"]), EKF_HEADING_STD_FLOOR)
            return ExtendedKalmanFilter(nominal, period, pos, hdg,
                                        ekf_process_std(pos, hdg, period, omega_o))
        return HighGainObserver(period, omega_o)
    except ScenarioError:
        raise
    except PassiveGainError as exc:
        wave = " (with observer.wave_filter at w0 = 2 pi / waves.tp)" if cfg[
            "observer.wave_filter"] else ""
        raise ScenarioError("observer.bandwidth",
                            f"observer.type = {kind!r}{wave}: {exc}") from None
    except ValueError as exc:
        raise ScenarioError("observer.bandwidth", f"observer.type = {kind!r}: {exc}") from None


def passive_observer(cfg: dict[str, Any], given: dict[str, np.ndarray], nominal: Vessel,
                     period: float, omega_o: np.ndarray) -> PassiveObserver:
    """The passive observer: gains from ``omega_o``, replaced per axis where
    ``observer.k2``, ``observer.k3``, ``observer.k4`` are > 0 (those then checked,
    :class:`~shiptrack.control.observers.PassiveGainError` naming the key)."""
    options = {"wave_filter": bool(cfg["observer.wave_filter"]),
               "wave_frequency": 2 * np.pi / float(cfg["waves.tp"])}
    args = (nominal, period, omega_o, float(cfg["controller.damping"]), PASSIVE_BIAS_TIME)
    if not any(np.any(v > 0) for v in given.values()):
        return PassiveObserver(*args, **options)
    if all(np.all(v > 0) for v in given.values()):  # all given: no rule needed
        gains = dict(given)
    else:
        rule = PassiveObserver(*args, **options)
        gains = {key: np.where(value > 0, value, getattr(rule, key))
                 for key, value in given.items()}
    try:
        return PassiveObserver(*args, **options, gains=gains)
    except PassiveGainError as exc:
        key = f"observer.{exc.key.lower()}" if exc.key in gains else "observer.bandwidth"
        raise ScenarioError(key, f'observer.type = "passive": {exc}') from None


def controller_choice(cfg: dict[str, Any], given: set[str], record: VesselRecord | None,
                      nominal: Vessel, reference: Reference) -> tuple[Any, np.ndarray, float]:
    """``(law, omega_b, k2)``: the full-state law (None for the atan law), bandwidth, gain.

    Resolves ``controller.type``, ``controller.tuning`` (``"tuned"``: the stored gains
    of :mod:`shiptrack.io.tuned` first), ``controller.bandwidth``
    and ``observer.type``, records in ``cfg`` what the run uses (the bandwidth per
    axis, the tuned ``k2``), and refuses, naming the key: an observer with the
    atan law or with the continuous loop, and a baseline on the compiled
    continuous engine (which runs the atan law only).
    """
    kind = cfg["controller.type"]
    loop = cfg["simulation.loop"]
    if cfg["controller.bias_feedforward"]:
        _check_bias_feedforward(cfg)
    if plugin_blocks.is_plugin("controller", kind):
        return _plugin_choice(cfg, record, nominal, loop)
    if kind == "los":
        return _los_choice(cfg, given, record, nominal, reference)
    if kind == "nmpc":  # its nmpc.* keys are inert for other laws (as controller.k2 is for
        _check_nmpc(cfg, loop)  # a baseline), so one --set serves every controller of compare
    if cfg["observer.type"] != "none":
        if kind == "atan":
            raise ScenarioError("observer.type", 'the atan law is output feedback and takes no '
                                'observer; set controller.type = "pd", "pid", "backstepping" '
                                'or "nmpc"')
        if loop != "sampled":
            raise ScenarioError("observer.type", "observers run in the sampled-data loop; set "
                                'simulation.loop = "sampled" (the continuous loop feeds a '
                                "baseline the true state)")
    if kind != "atan" and loop == "continuous" and cfg["simulation.engine"] == "fast":
        raise ScenarioError("simulation.engine", f'controller.type = "{kind}" runs on the '
                            'readable continuous loop only; use "auto" or "reference"')
    if cfg["controller.tuning"] == "tuned":  # the stored gains replace the scenario's
        from shiptrack.io.tuned import apply

        apply(cfg)
    omega_b = bandwidth(cfg, record, nominal)
    cfg["controller.bandwidth"] = omega_b.tolist()
    k2 = float(cfg["controller.k2"])
    if kind == "atan":
        if cfg["controller.tuning"] == "bandwidth":
            k2 = tuning.atan_k2_for_bandwidth(nominal, omega_b)
            cfg["controller.k2"] = k2
        return None, omega_b, k2
    if kind == "nmpc":
        return nmpc_controller(cfg, nominal, reference), omega_b, k2
    return full_state_law(cfg, omega_b, nominal, reference), omega_b, k2


#: The laws ``controller.bias_feedforward`` adds the observer's bias estimate to, and the
#: observers that estimate one (``Estimate.b``).
BIAS_FEEDFORWARD_LAWS = ("pd", "backstepping")
BIAS_OBSERVERS = ("passive", "ekf")


def _check_bias_feedforward(cfg: dict[str, Any]) -> None:
    """Refuse ``controller.bias_feedforward`` without a law and an observer it works with."""
    kind, obs = cfg["controller.type"], cfg["observer.type"]
    if kind not in BIAS_FEEDFORWARD_LAWS:
        why = (" (PID's integral already estimates the bias)" if kind == "pid" else "")
        raise ScenarioError("controller.bias_feedforward", f'controller.type = "{kind}" takes '
                            f"no bias feed-forward{why}; it is for "
                            f'{" and ".join(repr(k) for k in BIAS_FEEDFORWARD_LAWS)}, or set it '
                            "false")
    if obs not in BIAS_OBSERVERS:
        raise ScenarioError("controller.bias_feedforward", f'observer.type = "{obs}" estimates '
                            "no bias; the feed-forward needs "
                            f'{" or ".join(repr(k) for k in BIAS_OBSERVERS)} (docs/missions.md)')


def _plugin_choice(cfg: dict[str, Any], record: VesselRecord | None, nominal: Vessel,
                   loop: str) -> tuple[Any, np.ndarray, float]:
    """``controller_choice`` of a plugin controller: sampled loop, an observer only if full-state.

    The block itself is built by :func:`sampled_setup`; ``controller.bandwidth``
    is resolved (for an observer's default bandwidth) as for the atan law.
    """
    kind = cfg["controller.type"]
    if loop != "sampled":
        raise ScenarioError("controller.type", f'plugin controller "{kind}" runs in the '
                            'sampled-data loop; set simulation.loop = "sampled"')
    spec = plugin_blocks._spec("controller", kind)
    if cfg["observer.type"] != "none" and spec.inputs != "state":
        raise ScenarioError("observer.type", f'plugin controller "{kind}" takes measurements '
                            '(its inputs = "measurement"), not an estimate; set observer.type '
                            '= "none"')
    omega_b = bandwidth(cfg, record, nominal)
    cfg["controller.bandwidth"] = omega_b.tolist()
    return None, omega_b, float(cfg["controller.k2"])


def _los_choice(cfg: dict[str, Any], given: set[str], record: VesselRecord | None,
                nominal: Vessel, reference: Reference) -> tuple[Any, np.ndarray, float]:
    """``controller_choice`` of ``controller.type = "los"``: checks, then the block.

    Refused, naming the key: the continuous loop, no ``[mission]``, a set-point
    mission.  An observer (any that gives a state estimate) feeds it; its
    default bandwidth is the rule's, as for a baseline.
    """
    if cfg["simulation.loop"] != "sampled":
        raise ScenarioError("controller.type", '"los" path following is a sampled-data '
                            'controller block; set simulation.loop = "sampled"')
    if not any(k.startswith("mission.") for k in given):
        raise ScenarioError("mission.waypoints", 'controller.type = "los" follows the '
                            "waypoints of a [mission]; give one, e.g. mission.waypoints = "
                            "[[0.0, 0.0], [300.0, 0.0]] (docs/missions.md)")
    if cfg["mission.type"] != "path":
        raise ScenarioError("mission.type", 'controller.type = "los" follows the legs of a '
                            f'path mission; mission.type = "{cfg["mission.type"]}" has '
                            'set-points, which need a DP controller (e.g. "pd")')
    omega_b = np.zeros(3)
    if cfg["observer.type"] != "none":  # the observer's default bandwidth follows PD's rule
        omega_b = bandwidth(cfg, record, nominal)
    layout = None if record is None else record.layout
    return (los_controller(cfg, nominal, reference, layout=layout), omega_b,
            float(cfg["controller.k2"]))


def los_budget(cfg: dict[str, Any], layout: ThrusterLayout | None) -> SurgeYawBudget | None:
    """The surge-yaw budget LOS saturates to (``guidance.anti_windup``): the layout's
    (:meth:`~shiptrack.control.windup.SurgeYawBudget.from_layout`), else the box of
    finite per-axis ``actuators.limit`` on surge and yaw, else none."""
    if not cfg["guidance.anti_windup"]:
        return None
    if layout is not None:
        return SurgeYawBudget.from_layout(layout)
    limit = np.broadcast_to(np.asarray(cfg["actuators.limit"], dtype=float), 3)[[0, 2]]
    if np.all(np.isfinite(limit)):
        return SurgeYawBudget.box(-limit, limit)
    return None


def los_controller(cfg: dict[str, Any], nominal: Vessel, reference: Reference, *,
                   layout: ThrusterLayout | None = None) -> PathFollowing:
    """The :class:`~shiptrack.control.path_following.PathFollowing` block of the
    ``guidance.*`` keys on the ``[mission]``'s waypoints and speed, tuned on the
    nominal ``M`` and ``D`` at ``controller.rate``, saturating to the budget of
    :func:`los_budget`; it records the loop's error against ``reference`` (the
    mission's time-parameterised path)."""
    try:
        law = LineOfSight(cfg["guidance.law"], lookahead=cfg["guidance.lookahead"],
                          kappa=cfg["guidance.kappa"], gamma=cfg["guidance.gamma"],
                          max_crab=cfg["guidance.max_crab"])
        return PathFollowing(
            [p[:2] for p in cfg["mission.waypoints"]], cfg["mission.speed"], law,
            nominal.M, nominal.D, 1.0 / cfg["controller.rate"],
            radius=cfg["guidance.radius"], heading_bandwidth=cfg["guidance.heading_bandwidth"],
            speed_bandwidth=cfg["guidance.speed_bandwidth"],
            filter_gain=cfg["guidance.filter_gain"], reference=reference,
            budget=los_budget(cfg, layout))
    except ValueError as exc:
        raise ScenarioError("guidance", str(exc)) from None


def _check_nmpc(cfg: dict[str, Any], loop: str) -> None:
    """Refuse, naming the key, what ``controller.type = "nmpc"`` cannot run."""
    if loop != "sampled":
        raise ScenarioError("controller.type", '"nmpc" is a sampled-data law (one optimal-'
                            'control problem per controller period); set simulation.loop = '
                            '"sampled"')
    if cfg["simulation.engine"] == "fast":
        raise ScenarioError("simulation.engine", 'controller.type = "nmpc" runs on the readable '
                            "sampled loop only (CasADi cannot run inside numba); use \"auto\" "
                            'or "reference"')
    try:
        require_casadi()
    except ImportError:
        raise ScenarioError("controller.type", CASADI_MISSING) from None


def nmpc_controller(cfg: dict[str, Any], nominal: Vessel, reference: Reference
                    ) -> NMPCController:
    """The NMPC law of the ``nmpc.*`` keys, constrained by the scenario's thrusters.

    Records the force scale it resolves (``nmpc.force_scale``) in ``cfg``.
    """
    try:
        law = NMPCController(
            nominal, reference, 1.0 / cfg["controller.rate"], _actuators(cfg),
            horizon=int(cfg["nmpc.horizon"]), error_scale=cfg["nmpc.error_scale"],
            velocity_scale=cfg["nmpc.velocity_scale"], force_scale=cfg["nmpc.force_scale"],
            terminal_weight=float(cfg["nmpc.terminal_weight"]),
            max_iterations=int(cfg["nmpc.max_iterations"]), qp_solver=cfg["nmpc.qp_solver"])
    except ValueError as exc:
        raise ScenarioError("nmpc", str(exc)) from None
    cfg["nmpc.force_scale"] = np.asarray(law.force_scale).tolist()
    return law
