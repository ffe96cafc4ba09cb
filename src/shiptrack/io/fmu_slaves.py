"""The Python side of shiptrack's FMI 2.0 co-simulation FMUs (pythonfmu slaves).

An FMU that :func:`shiptrack.io.fmu.export_fmu` writes holds a two-line script
(a subclass of :class:`PlantSlave` or :class:`ControllerSlave`), the scenario as
JSON (``resources/shiptrack_fmu.json``: its resolved keys) and pythonfmu's shim,
which starts Python in the host and imports the script.  So it runs in a host
that can start Python with shiptrack (and pythonfmu) installed: fmpy, Python
masters, a C host whose process embeds that Python; not in a pure C host
(the Open Simulation Platform's cosim without Python).  Everything the slaves
compute is the readable sampled loop's own code
(:mod:`shiptrack.sim.sampled_loop`), so the coupled FMUs reproduce
``simulate_sampled`` step for step:

* :class:`PlantSlave` (``--block plant``): the vessel with its environment,
  actuators and sensors (noise on, the scenario's seeds).  ``doStep(t, dt)`` holds
  the input ``tau_cmd`` over ``[t, t + dt]`` through the actuators
  (``ActuatorSet.segment``) and integrates the plant with
  :func:`~shiptrack.sim.sampled_loop.integrate_hold`; the outputs after it are
  the true ``eta``, ``nu``, the applied force and the newest sensor samples at
  ``t + dt`` (``_read_sensors``, NaN: no new sample), exactly what the sampled loop
  reads at the tick.  With a thruster layout its inputs are the per-thruster
  commands ``thrust_cmd_k``, ``angle_cmd_k`` instead, held through the thrusters'
  dynamics (``ThrusterDynamics.segment``), and it also outputs each thruster's
  thrust, shaft speed, angle, power and energy.
* :class:`ControllerSlave` (``--block controller``): the controller with its
  observer.  ``doStep(t, dt)`` samples the inputs (the measurement at ``t`` and the
  reference at ``t``), runs :func:`~shiptrack.sim.sampled_loop.control_tick` and
  outputs the command to hold over ``[t, t + dt)``: a discrete controller with a
  zero-order hold.  With a thruster layout it also runs the scenario's allocator
  (``allocator.step``, as the sampled loop does after the tick) and outputs the
  per-thruster commands: the actuator commands cross the interface, as between
  a DP controller and its thrusters (``docs/fmi.md``).  Couple it Gauss-Seidel,
  controller before plant, at the controller period (``DefaultExperiment.stepSize``).

Communication points within ``1e-9`` periods of a multiple ``n h`` of the
controller period are taken as ``n h`` exactly, so a master that accumulates
``t + h`` meets the sensors' sample times as the sampled loop does.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.default_experiment import DefaultExperiment

__all__ = ["PlantSlave", "ControllerSlave", "CONFIG_FILE", "SCENARIO_FILE", "HOST_NOTE",
           "REFERENCE_INPUTS"]

#: The FMU's settings inside its resources (overrides, gains, period...).
CONFIG_FILE = "shiptrack_fmu.json"
#: The scenario's TOML text inside its resources.
SCENARIO_FILE = "scenario.toml"
#: What the FMU needs of its host (in its description and documentation).
HOST_NOTE = ("Runs in a host that can start Python with shiptrack and pythonfmu installed "
             "(fmpy, Python masters); not in a pure C host.")

#: The reference inputs of the controller FMU: ``(name, unit, meaning)``.
REFERENCE_INPUTS: tuple[tuple[str, str, str], ...] = tuple(
    (f"{axis}{suffix}", unit, f"{what} of the reference, {name}")
    for suffix, units, what in (("", ("m", "m", "rad"), "pose eta_d"),
                                ("_dot", ("m/s", "m/s", "rad/s"), "velocity eta_d'"),
                                ("_ddot", ("m/s2", "m/s2", "rad/s2"), "acceleration eta_d''"))
    for axis, unit, name in zip(("x_d", "y_d", "psi_d"), units,
                                ("north x", "east y", "heading psi"), strict=True)
)


def _snap(t: float, h: float) -> float:
    """``t`` on the controller grid ``n h`` when within 1e-9 periods of it."""
    n = round(t / h)
    return n * h if abs(t - n * h) <= 1e-9 * h else t


class _Slave(Fmi2Slave):
    """Shared parts: the scenario from the resources, named values, units in the XML."""

    block = ""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        path = Path(self.resources) / CONFIG_FILE
        self._config: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
        self.modelName = self._config["model_name"]
        self.description = self._config["description"]
        self.author = "shiptrack"
        self.version = self._config.get("shiptrack_version")
        self._values: dict[str, float] = {}
        self._units: dict[str, str] = {}
        h = float(self._config["period"])
        self._h = h
        self.default_experiment = DefaultExperiment(
            start_time=0.0, stop_time=float(self._config["t_final"]), step_size=h)

    def _real(self, name: str, causality: Fmi2Causality, description: str, unit: str,
              start: float = 0.0, variability: Fmi2Variability | None = None) -> None:
        self._values[name] = float(start)
        self._units[name] = unit
        kwargs: dict[str, Any] = dict(causality=causality, description=description,
                                      getter=lambda: self._values[name])
        if causality == Fmi2Causality.output:
            kwargs["variability"] = Fmi2Variability.continuous
            kwargs["initial"] = Fmi2Initial.calculated
        else:
            kwargs["setter"] = lambda v: self._values.__setitem__(name, float(v))
            kwargs["start"] = float(start)
            kwargs["variability"] = variability or Fmi2Variability.continuous
        self.register_variable(Real(name, **kwargs), nested=False)

    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's model description, plus units and the outputs' InitialUnknowns.

        Each Real carries the unit of the signal vocabulary
        (:data:`shiptrack.sim.signals.SIGNALS`), declared in ``UnitDefinitions``; the
        outputs (``initial = "calculated"``) are listed in ``InitialUnknowns``, which
        FMI 2.0 requires and pythonfmu leaves out (fmpy's validation checks it).
        """
        root = super().to_xml(model_options or {})
        units = sorted(set(self._units.values()))
        defs = Element("UnitDefinitions")
        for unit in units:
            SubElement(defs, "Unit", dict(name=unit))
        root.insert(list(root).index(root.find("CoSimulation")) + 1, defs)
        outputs = []
        for i, sv in enumerate(root.find("ModelVariables"), start=1):
            real = sv.find("Real")
            if real is not None and sv.get("name") in self._units:
                real.set("unit", self._units[sv.get("name")])
            if sv.get("causality") == "output":
                outputs.append(i)
        structure = root.find("ModelStructure")
        if outputs:
            initial = SubElement(structure, "InitialUnknowns")
            for i in outputs:
                SubElement(initial, "Unknown", dict(index=str(i)))
        return root

    def _scenario(self, overrides: dict[str, Any] | None = None) -> Any:
        from shiptrack.io.scenario import load_scenario

        extra = dict(self._config["overrides"])
        extra.update(overrides or {})
        return load_scenario(Path(self.resources) / SCENARIO_FILE, extra)

    def _set_outputs(self, names: tuple[str, ...], values: Any) -> None:
        for name, value in zip(names, values, strict=True):
            self._values[name] = float(value)


def _sig(name: str, thruster: str | None = None) -> tuple[str, str]:
    """``(description, unit)`` of a signal of the vocabulary (``thrust_3``: its family),
    with the thruster's name for a per-thruster signal."""
    from shiptrack.sim.signals import signal

    s = signal(name)
    what = (s.long_name.replace(" (sampled loop only, with a thruster layout)", "")
            .replace(" (sampled loop only)", ""))
    return (what if thruster is None else f"{what} ({thruster})"), s.units


def _per_thruster(family: str, names: list[str]) -> tuple[str, ...]:
    """The FMU variables ``family_1 .. family_r`` of a layout's thrusters, in its order."""
    return tuple(f"{family}_{k}" for k in range(1, len(names) + 1))


_ETA_NU = ("x", "y", "psi", "u", "v", "r")
_TAU_CMD = ("tau_cmd_u", "tau_cmd_v", "tau_cmd_r")
_TAU = ("tau_u", "tau_v", "tau_r")
#: The plant FMU's per-thruster output families (with a thruster layout).
_THRUSTER_OUTPUTS = ("thrust", "shaft_speed", "angle", "power", "energy")


class PlantSlave(_Slave):
    """The vessel, its environment, actuators and sensors as a co-simulation slave.

    Per-axis actuators: inputs ``tau_cmd_u, tau_cmd_v, tau_cmd_r`` (N, N, N m).
    A thruster layout (``[[thrusters]]``, r thrusters in the layout's order): inputs
    the allocator's commands ``thrust_cmd_1..r`` (N) and ``angle_cmd_1..r`` (rad),
    held over the step, through the thrusters' shaft and angle dynamics
    (:class:`~shiptrack.world.propulsion.ThrusterDynamics`); extra outputs per
    thruster ``thrust_k`` (N), ``shaft_speed_k`` (rev/s), ``angle_k`` (rad),
    ``power_k`` (W) and ``energy_k`` (J, the shaft energy since the start), and the
    total ``power`` (W).  Outputs in both cases: ``x, y, psi, u, v, r``, the applied
    (delivered) ``tau_u, tau_v, tau_r`` and the measurements ``x_meas, y_meas,
    psi_meas`` (and ``r_meas`` with a gyro; NaN: no new sample).  Parameter
    ``t_horizon``: the length of the seeded realisations of the sea and the sensors
    (s; the scenario's ``simulation.t_final``, which the native run uses).
    """

    block = "plant"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        names = self._config.get("thrusters")
        self._thruster_names: list[str] = list(names or [])
        if names:
            angles = self._config["thruster_angles"]
            self._inputs = _per_thruster("thrust_cmd", names) + _per_thruster("angle_cmd", names)
            for name, thruster in zip(self._inputs[:len(names)], names):
                self._real(name, Fmi2Causality.input, *_sig(name, thruster))
            for k, (name, thruster) in enumerate(zip(self._inputs[len(names):], names)):
                self._real(name, Fmi2Causality.input, *_sig(name, thruster), start=angles[k])
        else:
            self._inputs = _TAU_CMD
            for name in _TAU_CMD:
                self._real(name, Fmi2Causality.input, *_sig(name))
        self._meas = ("x_meas", "y_meas", "psi_meas") + (
            ("r_meas",) if self._config.get("gyro") else ())
        for name in _ETA_NU + _TAU + self._meas:
            self._real(name, Fmi2Causality.output, *_sig(name))
        self._thruster_out: dict[str, tuple[str, ...]] = {}
        if names:
            for family in _THRUSTER_OUTPUTS:
                self._thruster_out[family] = _per_thruster(family, names)
                for name, thruster in zip(self._thruster_out[family], names):
                    what, unit = ((f"shaft energy of thruster k since the start, the integral "
                                   f"of its shaft power ({thruster})", "J")
                                  if family == "energy" else _sig(name, thruster))
                    self._real(name, Fmi2Causality.output, what, unit)
            self._real("power", Fmi2Causality.output, *_sig("power"))
        self._real("t_horizon", Fmi2Causality.parameter,
                   "length of the seeded realisations of the sea and the sensors", "s",
                   float(self._config["t_final"]), Fmi2Variability.fixed)

    def exit_initialization_mode(self) -> None:
        from shiptrack.model.plant import Plant
        from shiptrack.sim.sampled_loop import LoopOptions, _History
        from shiptrack.world.environment import Environment

        horizon = self._values["t_horizon"]
        scenario = self._scenario({"simulation.t_final": horizon})
        setup = scenario.sampled
        layout = None if setup is None or setup.thrusters is None else list(setup.thrusters.names)
        if setup is None or layout != (self._thruster_names or None):
            raise ValueError("the plant FMU's scenario changed: a sampled scenario with "
                             f"thrusters {self._thruster_names or 'none'} was exported, its "
                             f"resources give {layout or 'none'}")
        self._setup = setup
        self._plant = (setup.plant if isinstance(setup.plant, Plant)
                       else Plant.from_vessel(setup.plant))
        self._opts = setup.options or LoopOptions(t_final=horizon)
        self._env = (setup.environment or Environment()).realise(self._opts.t_final)
        sensors = setup.sensors
        self._reals = {n: (None if getattr(sensors, n) is None
                           else getattr(sensors, n).realise(self._opts.t_final))
                       for n in ("gnss", "compass", "gyro")}
        self._last = {"gnss": -1, "compass": -1, "gyro": -1}
        self._max_latency = max(
            [getattr(sensors, n).latency + 2.0 / getattr(sensors, n).rate
             for n in ("gnss", "compass", "gyro") if getattr(sensors, n) is not None] + [0.0])
        self._y = np.concatenate((np.asarray(scenario.eta0, float),
                                  np.asarray(scenario.nu0, float)))
        self._history = _History(self._y.copy())
        act = setup.actuators
        self._applied = np.zeros(3) if act is None else act.initial_state()
        if setup.thrusters is not None:
            self._tstate = setup.thrusters.initial_state()
            self._energy = np.zeros(len(self._thruster_names))
            self._publish_thrusters()
        else:
            self._set_outputs(_TAU, self._applied)
        self._publish(0.0)

    def _publish(self, t: float) -> None:
        from shiptrack.sim.sampled_loop import _read_sensors

        meas, self._last = _read_sensors(self._setup.sensors, self._reals, self._last, t,
                                         self._history, self._y)
        self._set_outputs(_ETA_NU, self._y)
        pos = (math.nan, math.nan) if meas.position is None else meas.position
        hdg = math.nan if meas.heading is None else meas.heading
        values = [pos[0], pos[1], hdg]
        if "r_meas" in self._meas:
            values.append(math.nan if meas.yaw_rate is None else meas.yaw_rate)
        self._set_outputs(self._meas, values)

    def _publish_thrusters(self) -> None:
        """The thrusters' outputs at their state now: thrust, speed, angle, power, the
        force they deliver (the start of a hold from this state, ``s = 0``)."""
        from shiptrack.world.propulsion import ThrusterCommand

        dyn, state = self._setup.thrusters, self._tstate
        now = dyn.segment(state, ThrusterCommand(np.zeros(state.speed.size), state.angle), 0.0)
        power = now.power(0.0)
        out = self._thruster_out
        self._set_outputs(out["thrust"], now.thrust(0.0))
        self._set_outputs(out["shaft_speed"], now.speed(0.0))
        self._set_outputs(out["angle"], now.angle(0.0))
        self._set_outputs(out["power"], power)
        self._set_outputs(out["energy"], self._energy)
        self._values["power"] = float(np.sum(power))
        self._set_outputs(_TAU, now(0.0))

    def _command(self, step_size: float) -> tuple[Any, np.ndarray]:
        """The hold of this step: the actuators' (or thrusters') segment, the held command."""
        values = np.array([self._values[n] for n in self._inputs])
        if self._setup.thrusters is not None:
            from shiptrack.world.propulsion import ThrusterCommand

            r = len(self._thruster_names)
            cmd = ThrusterCommand(thrust=values[:r], angle=values[r:])
            return self._setup.thrusters.segment(self._tstate, cmd, step_size), np.zeros(3)
        act = self._setup.actuators
        return (None if act is None else act.segment(self._applied, values, step_size)), values

    def do_step(self, current_time: float, step_size: float) -> bool:
        from shiptrack.sim.sampled_loop import integrate_hold

        h = self._h
        t = _snap(current_time, h)
        t1 = _snap(current_time + step_size, h)
        try:
            seg, command = self._command(step_size)
        except ValueError as exc:  # a non-finite thrust command
            self.log(f"plant step [{t:.6g}, {t1:.6g}] s refused its inputs: {exc}")
            return False
        y, _, failed, too_fast = integrate_hold(self._plant, self._env, self._opts, seg,
                                                command, self._y, t, t1, self._history)
        if failed or too_fast:
            self.log(f"plant step [{t:.6g}, {t1:.6g}] s failed: "
                     f"{failed or 'speed bound exceeded'}")
            return False
        self._y = y
        self._history.prune(t1 - self._max_latency - h)
        if self._setup.thrusters is not None:
            self._energy = self._energy + seg.energy()
            self._tstate = seg.end
            self._publish_thrusters()
        elif seg is not None:
            self._applied = seg.end
            self._set_outputs(_TAU, self._applied)
        else:
            self._set_outputs(_TAU, command)
        self._publish(t1)
        return True


class _InputReference:
    """A reference trajectory whose values at the tick are the FMU's inputs.

    Keeps the last two ticks' values (the atan law's ``predict`` policy reads the
    previous tick's velocity); asking for another time raises, naming the fix.
    """

    def __init__(self) -> None:
        self._at: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def set(self, t: float, values: list[float]) -> None:
        v = np.asarray(values, dtype=float)
        self._at[t] = (v[0:3].copy(), v[3:6].copy(), v[6:9].copy())
        for old in sorted(self._at)[:-2]:
            del self._at[old]

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        found = self._at.get(float(t))
        if found is None:
            raise ValueError(f"the controller asked for the reference at t = {t!r} s, which is "
                             "not a tick it was given; set the parameter "
                             "use_reference_inputs = false to use the scenario's reference")
        return tuple(a.copy() for a in found)  # type: ignore[return-value]


def _with_reference(block: Any, reference: Any) -> Any:
    """The block tracking ``reference`` instead of its own (``reference`` or ``law.reference``)."""
    import dataclasses

    if dataclasses.is_dataclass(block):
        names = {f.name for f in dataclasses.fields(block)}
        if "reference" in names:
            return dataclasses.replace(block, reference=reference)
        if "law" in names:
            return dataclasses.replace(block, law=_with_reference(block.law, reference))
    raise ValueError(f"{type(block).__name__}: cannot feed its reference from the FMU's "
                     "inputs; set use_reference_inputs = false")


class ControllerSlave(_Slave):
    """The controller with its observer (and allocator) as a co-simulation slave.

    Inputs the measurement ``x_meas, y_meas, psi_meas`` (and ``r_meas`` with a gyro;
    NaN: no new sample), the reference ``x_d, y_d, psi_d`` with its first and
    second derivatives (:data:`REFERENCE_INPUTS`) and, for a full-state law without
    an observer (LOS path following), the true state ``x, y, psi, u, v, r`` (the
    plant FMU's outputs, as the sampled loop gives it); output the command ``tau_cmd_u,
    tau_cmd_v, tau_cmd_r`` (with a thruster layout: the demand) and, with a thruster
    layout, the scenario's allocator's commands to the r thrusters ``thrust_cmd_1..r``
    (N) and ``angle_cmd_1..r`` (rad), which the plant FMU takes; parameters the
    scenario's gains (their scenario keys, ``controller.k2``...) and
    ``use_reference_inputs`` (false: the scenario's own reference trajectory).
    """

    block = "controller"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._meas = ("x_meas", "y_meas", "psi_meas") + (
            ("r_meas",) if self._config.get("gyro") else ())
        for name in self._meas:
            self._real(name, Fmi2Causality.input, *_sig(name))
        for name, unit, what in REFERENCE_INPUTS:
            self._real(name, Fmi2Causality.input, what, unit)
        # a full-state law without an observer (LOS path following) gets the true state,
        # as in the sampled loop: the plant FMU's x ... r outputs
        self._truth = _ETA_NU if self._config.get("state_inputs") else ()
        for name in self._truth:
            what, unit = _sig(name)
            self._real(name, Fmi2Causality.input, f"{what}: the true state, which a "
                       "full-state law without an observer takes", unit)
        for name in _TAU_CMD:
            self._real(name, Fmi2Causality.output, *_sig(name))
        names = self._config.get("thrusters")
        self._thruster_names: list[str] = list(names or [])
        self._commands: tuple[str, ...] = ()
        if names:  # the allocation stack is the controller's: per-thruster commands out
            self._commands = _per_thruster("thrust_cmd", names) + _per_thruster("angle_cmd",
                                                                                names)
            for name, thruster in zip(self._commands, names + names):
                self._real(name, Fmi2Causality.output, *_sig(name, thruster))
        self._gains: dict[str, tuple[str, int | None, float]] = {}
        for key, index, unit, what, value in self._config["gains"]:
            name = key if index is None else f"{key}[{index + 1}]"
            self._gains[name] = (key, index, float(value))
            self._real(name, Fmi2Causality.parameter, what, unit, float(value),
                       Fmi2Variability.fixed)
        self.use_reference_inputs = True
        self.register_variable(Boolean(
            "use_reference_inputs", causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed, start=True,
            description="true: track the reference inputs; false: the scenario's reference"))

    def exit_initialization_mode(self) -> None:
        from shiptrack.sim.sampled_loop import control_initial

        # Only a gain set away from its start value is passed on (as a scenario key): the
        # others stay as the scenario gives them (a bandwidth rule, stored tuned gains).
        starts: dict[str, list[float]] = {}
        overrides: dict[str, Any] = {}
        for key, index, start in self._gains.values():
            if index is not None:
                starts.setdefault(key, [math.nan] * 3)[index] = start
        for name, (key, index, start) in self._gains.items():
            if self._values[name] == start:
                continue
            if index is None:
                overrides[key] = self._values[name]
            else:
                vec = list(overrides.get(key, starts[key]))
                vec[index] = self._values[name]
                overrides[key] = vec
        setup = self._scenario(overrides).sampled
        self._reference = _InputReference() if self.use_reference_inputs else None
        controller, observer = setup.controller, setup.observer
        if self._reference is not None:
            controller = _with_reference(controller, self._reference)
        self._controller, self._observer = controller, observer
        self._state = control_initial(controller, observer)
        self._allocator = None
        if self._thruster_names:
            names = None if setup.thrusters is None else list(setup.thrusters.names)
            if names != self._thruster_names:
                raise ValueError("the controller FMU's scenario changed: thrusters "
                                 f"{self._thruster_names} were exported, its resources "
                                 f"give {names or 'none'}")
            self._allocator = setup.allocator
            self._astate = self._allocator.initial_state()
            self._set_outputs(self._commands, np.concatenate((self._astate.thrust,
                                                              self._astate.angles)))

    def do_step(self, current_time: float, step_size: float) -> bool:
        from shiptrack.blocks import Measurement
        from shiptrack.sim.sampled_loop import control_tick

        t = _snap(current_time, self._h)
        v = self._values
        if self._reference is not None:
            self._reference.set(t, [v[name] for name, _, _ in REFERENCE_INPUTS])
        pos = np.array([v["x_meas"], v["y_meas"]])
        hdg, rate = v["psi_meas"], v.get("r_meas", math.nan)
        meas = Measurement(pos if np.all(np.isfinite(pos)) else None,
                           hdg if math.isfinite(hdg) else None,
                           rate if math.isfinite(rate) else None)
        truth = np.array([v[name] for name in self._truth]) if self._truth else None
        command, _, self._state, report, oreport = control_tick(
            self._controller, self._observer, self._state, meas, t, truth=truth)
        if command.shape != (3,):
            self.log(f"controller returned a command of shape {command.shape} at t = {t:.6g} s")
            return False
        self._set_outputs(_TAU_CMD, command)
        if self._allocator is not None:
            try:
                alloc, self._astate = self._allocator.step(self._astate, command, t)
            except (RuntimeError, ValueError, ArithmeticError) as exc:  # e.g. the QP solver
                self.log(f"allocation failed at t = {t:.6g} s: {exc}")
                return False
            self._set_outputs(self._commands, np.concatenate((alloc.thrust, alloc.angle)))
        return True
