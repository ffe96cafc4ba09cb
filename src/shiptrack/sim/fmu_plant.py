"""A co-simulation FMU as the plant of the sampled loop (FMI 2.0, through fmpy).

A co-simulation FMU has only ``doStep``, not the acceleration
(``PlantModel.acceleration``) that the loop's integrators call, so it runs on its
own loop path, readable only: :func:`simulate_fmu_plant` steps the FMU once per
controller period, with the command held over the step, and runs the controller
side with :func:`shiptrack.sim.sampled_loop.control_tick` (the sampled loop's own
tick: observer, controller, the force the observer is fed).  At each tick ``t_n``:

1. read the FMU's outputs: the pose and velocity ``x, y, psi, u, v, r`` and, when
   the FMU has them, the measurements ``x_meas, y_meas, psi_meas`` (``r_meas``;
   NaN: no new sample); without them the controller gets the true position and
   wrapped heading (ideal sensors, as ``simulate_sampled`` without sensors);
2. the controller side's tick;
3. set the inputs ``tau_cmd_u, tau_cmd_v, tau_cmd_r`` and ``doStep(t_n, h)``.

With a thruster layout (``allocator=`` and ``thrusters=``, as for
``simulate_sampled``) the controller side also allocates, as the sampled loop
does: step 3 sets the allocator's per-thruster commands ``thrust_cmd_1..r`` (N)
and ``angle_cmd_1..r`` (rad) instead, the inputs of shiptrack's plant FMU of such
a scenario, whose thrusters' dynamics are inside the FMU; its ``thrust_k``,
``shaft_speed_k``, ``angle_k``, ``power_k`` and ``energy_k`` outputs, where it has
them, fill ``result.thrusters`` and ``stats["energy"]``.

The FMU of any tool fits if its variables have these names (``names=`` maps
others).  The sea, actuators and sensors are the FMU's business: shiptrack's plant
FMU (:func:`shiptrack.io.fmu.export_fmu`, ``--block plant``) carries the scenario's,
and the loop then reproduces ``simulate_sampled`` (``tests/test_fmi.py``).
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.blocks import Measurement, describe
from shiptrack.model.dynamics import wrap_angle
from shiptrack.sim.result import Status
from shiptrack.sim.sampled_loop import (
    SampledResult,
    _record_tick,
    control_initial,
    control_tick,
)

__all__ = ["simulate_fmu_plant", "simulate_scenario_fmu_plant", "check_plant_fmu",
           "read_description", "PLANT_NAMES"]

#: The variables the loop reads and writes: role -> FMU variable names.
PLANT_NAMES: dict[str, tuple[str, ...]] = {
    "inputs": ("tau_cmd_u", "tau_cmd_v", "tau_cmd_r"),
    "state": ("x", "y", "psi", "u", "v", "r"),
    "measurement": ("x_meas", "y_meas", "psi_meas", "r_meas"),
    "applied": ("tau_u", "tau_v", "tau_r"),
}
FMPY_MISSING = "an FMU plant needs fmpy: pip install 'shiptrack[fmi]'"


def read_description(path: str | Path) -> Any:
    """The model description of an FMI 2.0 co-simulation FMU, through fmpy.

    Raises
    ------
    ValueError
        Naming ``path`` and the cause: missing, not a file, not a zip archive, no or a
        malformed ``modelDescription.xml``, not FMI 2.0 co-simulation.
    ImportError
        Without fmpy.
    """
    import zipfile

    try:
        from fmpy import read_model_description
    except ImportError as exc:
        raise ImportError(FMPY_MISSING) from exc
    path = Path(path)
    if not path.exists():
        raise ValueError(f"fmu: {path} does not exist")
    if not path.is_file():
        raise ValueError(f"fmu: {path} is not a file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"fmu: {path} is not an FMU (not a zip archive)")
    try:
        md = read_model_description(str(path))
    except KeyError:
        raise ValueError(f"fmu: {path} has no modelDescription.xml") from None
    except (SyntaxError, ValueError, zipfile.BadZipFile) as exc:  # lxml's: SyntaxErrors
        raise ValueError(f"fmu: {path}: its modelDescription.xml is not valid: "
                         f"{exc}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise ValueError(f"fmu: {path} is not an FMI 2.0 co-simulation FMU "
                         f"(fmiVersion {md.fmiVersion}, co-simulation: "
                         f"{md.coSimulation is not None})")
    return md


def check_plant_fmu(path: str | Path, scenario: Any) -> None:
    """Check, without instantiating it, that ``path`` can be the plant of ``scenario``.

    It must be an FMI 2.0 co-simulation FMU (:func:`read_description`) with the
    state outputs ``x, y, psi, u, v, r`` and the inputs the scenario's controller side
    sets: ``tau_cmd_u, tau_cmd_v, tau_cmd_r``, or with a thruster layout of r
    thrusters ``thrust_cmd_1..r`` and ``angle_cmd_1..r``.

    Raises
    ------
    ValueError
        Naming ``path`` and the cause (the missing variables).
    """
    path = Path(path)
    causality = {v.name: v.causality for v in read_description(path).modelVariables}
    thrusters = getattr(getattr(scenario, "sampled", None), "thrusters", None)
    if thrusters is None:
        inputs = list(PLANT_NAMES["inputs"])
    else:
        ks = range(1, len(thrusters.names) + 1)
        inputs = [f"thrust_cmd_{k}" for k in ks] + [f"angle_cmd_{k}" for k in ks]
    what = ("" if thrusters is None else
            f" (the scenario has a layout of {len(thrusters.names)} thrusters, whose "
            "per-thruster commands the loop sets)")
    for role, names in (("output", PLANT_NAMES["state"]), ("input", inputs)):
        missing = [n for n in names if causality.get(n) != role]
        if missing:
            raise ValueError(f"fmu: {path} has no {role} {', '.join(missing)}: a plant FMU "
                             f"needs the outputs {', '.join(PLANT_NAMES['state'])} and the "
                             f"inputs {', '.join(inputs)}{what}")


class _CoSimFMU:
    """An FMI 2.0 co-simulation FMU opened with fmpy, its value references by name."""

    def __init__(self, path: str | Path, instance: str = "plant") -> None:
        try:
            from fmpy import extract
            from fmpy.fmi2 import FMU2Slave
        except ImportError as exc:
            raise ImportError(FMPY_MISSING) from exc
        path = Path(path)
        md = read_description(path)
        self.refs = {v.name: v.valueReference for v in md.modelVariables}
        self.path = path
        self._dir = extract(str(path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._dir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=instance)
        self.fmu.instantiate()

    def vrs(self, names: tuple[str, ...]) -> list[int]:
        return [self.refs[n] for n in names]

    def close(self) -> None:
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)


class _Allocation:
    """The controller side's thrust allocation against a plant FMU with thrusters.

    ``allocator`` turns each tick's demand into per-thruster commands, set as the
    FMU's ``thrust_cmd_k``, ``angle_cmd_k``; ``thrusters`` (the layout the allocator
    allocates for) gives the names, ``B(alpha_c) f_c`` and the thrust limits of the
    record; the FMU's ``thrust_k``... outputs are read where it has them (NaN else).
    """

    _READ = ("thrust", "shaft_speed", "angle", "power")

    def __init__(self, allocator: Any, thrusters: Any, plant: _CoSimFMU) -> None:
        self.allocator, self.thrusters = allocator, thrusters
        self.state = allocator.initial_state()
        r = len(thrusters.names)
        ks = range(1, r + 1)
        names = [f"thrust_cmd_{k}" for k in ks] + [f"angle_cmd_{k}" for k in ks]
        missing = [n for n in names if n not in plant.refs]
        if missing:
            raise ValueError(f"fmu: {plant.path} has no variable {', '.join(missing)} (the "
                             f"per-thruster commands of a layout of {r} thrusters)")
        self.vr_in = plant.vrs(tuple(names))
        self.vr_read = {f: plant.vrs(tuple(f"{f}_{k}" for k in ks)) for f in self._READ
                        if all(f"{f}_{k}" in plant.refs for k in ks)}
        energy = tuple(f"energy_{k}" for k in ks)
        self.vr_energy = plant.vrs(energy) if all(n in plant.refs for n in energy) else None
        self.rec: dict[str, list] = {k: [] for k in ("tau_allocated", "thrust_cmd",
                                                     "angle_cmd", *self._READ)}
        self.time_limit = np.zeros(r)

    def step(self, fmu: Any, command: np.ndarray, t: float) -> Any:
        """Allocate ``command`` at ``t``, record the tick, return the thruster command."""
        tcmd, self.state = self.allocator.step(self.state, command, t)
        rec = self.rec
        rec["tau_allocated"].append(np.asarray(self.thrusters.force(tcmd.thrust, tcmd.angle)))
        rec["thrust_cmd"].append(np.array(tcmd.thrust, dtype=float))
        rec["angle_cmd"].append(np.array(tcmd.angle, dtype=float))
        r = len(self.thrusters.names)
        for family in self._READ:
            vr = self.vr_read.get(family)
            rec[family].append(np.array(fmu.getReal(vr)) if vr else np.full(r, np.nan))
        return tcmd

    def hold(self, fmu: Any, tcmd: Any, h: float) -> None:
        """Set the commands for the hold that follows (and count the time at the limit)."""
        self.time_limit += h * self.thrusters.at_limit(tcmd)
        fmu.setReal(self.vr_in, [float(v) for v in np.concatenate((tcmd.thrust, tcmd.angle))])

    def stats(self, fmu: Any) -> dict[str, Any]:
        from shiptrack.blocks import report_of

        r = len(self.thrusters.names)
        energy = (np.array(fmu.getReal(self.vr_energy)) if self.vr_energy
                  else np.full(r, np.nan))
        return dict(thrusters=list(self.thrusters.names), energy=energy,
                    time_at_limit=self.time_limit, allocation=describe(self.allocator),
                    **{f"allocation.{k}": v for k, v in
                       report_of(self.allocator, self.state).counters.items()})

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        r = len(self.thrusters.names)
        return {k: (np.array(v[:n], dtype=float) if v else
                    np.zeros((0, 3 if k == "tau_allocated" else r)))
                for k, v in self.rec.items()}


def _names(names: Mapping[str, tuple[str, ...]] | None, refs: Mapping[str, int],
           path: Path, layout: bool = False) -> dict[str, tuple[str, ...]]:
    out = {k: tuple(v) for k, v in PLANT_NAMES.items()}
    for role, given in (names or {}).items():
        if role not in PLANT_NAMES:
            raise ValueError(f"names: unknown role {role!r}; valid: {', '.join(PLANT_NAMES)}")
        if len(given) != len(PLANT_NAMES[role]):
            raise ValueError(f"names[{role!r}]: give {len(PLANT_NAMES[role])} names, in the "
                             f"order {PLANT_NAMES[role]}")
        out[role] = tuple(given)
    for role in ("state",) if layout else ("inputs", "state"):
        missing = [n for n in out[role] if n not in refs]
        if missing:
            raise ValueError(f"fmu: {path} has no variable {', '.join(missing)} "
                             f"({role}; map others with names={{{role!r}: ...}})")
    return out


def simulate_fmu_plant(
    fmu: str | Path, controller: Any, *, observer: Any = None, reference: Any = None,
    t_final: float = 60.0, divergence_bound: float = 1e4,
    names: Mapping[str, tuple[str, ...]] | None = None,
    parameters: Mapping[str, float] | None = None,
    allocator: Any = None, thrusters: Any = None,
) -> SampledResult:
    """Run the sampled loop with a co-simulation FMU as the plant (module docstring).

    Parameters
    ----------
    fmu : path
        An FMI 2.0 co-simulation FMU.
    controller, observer
        The blocks (:mod:`shiptrack.blocks`); a full-state law without an observer
        gets the FMU's true state.
    reference : ReferenceTrajectory, optional
        What the tracking error is measured against (default ``controller.reference``).
    t_final : float
        End time, s; ticks ``n h <= t_final`` with ``h = controller.period``.
    divergence_bound : float
        The run ends as ``diverged`` when a position error exceeds this, m.
    names : mapping, optional
        The FMU's variable names per role of :data:`PLANT_NAMES`, where they differ.
    parameters : mapping, optional
        Real start values to set before initialisation (``{name: value}``).
    allocator, thrusters : Allocator, ThrusterDynamics, optional
        A thruster layout, given together (as for ``simulate_sampled``): the
        allocator runs on the controller side each tick and its commands are the
        FMU's inputs ``thrust_cmd_k``, ``angle_cmd_k``; ``thrusters`` is the layout it
        allocates for (names, ``B(alpha)``, thrust limits; its dynamics are the FMU's).

    Returns
    -------
    SampledResult
        ``engine = "fmu"``; ``tau_env`` and ``current`` are NaN (inside the FMU);
        ``tau_applied`` is the FMU's ``tau_u, tau_v, tau_r`` when it has them, else
        the command.  A failed ``doStep`` (or allocation) ends the run as
        ``solver_failed``.  With a layout, ``result.thrusters`` and the thruster
        stats as ``simulate_sampled`` records them (NaN where the FMU lacks an output).
    """
    start = time.perf_counter()
    h = float(controller.period)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"controller.period must be a finite time > 0 s, got {h!r}")
    if not (isinstance(t_final, (int, float)) and math.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final must be a finite number > 0, got {t_final!r}")
    reference = reference if reference is not None else getattr(controller, "reference", None)
    if reference is None:
        raise ValueError("reference: pass the trajectory to track (reference=...)")
    if (allocator is None) != (thrusters is None):
        raise ValueError("allocator and thrusters: give both (a thruster layout) or neither")
    plant = _CoSimFMU(fmu)
    try:
        layout = None if allocator is None else _Allocation(allocator, thrusters, plant)
        return _run(plant, controller, observer, reference, h, float(t_final),
                    float(divergence_bound), names, parameters, start, layout)
    finally:
        plant.close()


def _run(plant: _CoSimFMU, controller: Any, observer: Any, reference: Any, h: float,
         t_final: float, divergence_bound: float, names: Any, parameters: Any,
         start: float, layout: _Allocation | None = None) -> SampledResult:
    from fmpy.fmi1 import FMICallException

    nm = _names(names, plant.refs, plant.path, layout is not None)
    fmu = plant.fmu
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for name, value in (parameters or {}).items():
        if name not in plant.refs:
            raise ValueError(f"parameters: the FMU has no variable {name!r}")
        fmu.setReal([plant.refs[name]], [float(value)])
    fmu.exitInitializationMode()
    meas_names = tuple(n for n in nm["measurement"] if n in plant.refs)
    has_meas = all(n in plant.refs for n in nm["measurement"][:3])
    applied_names = nm["applied"] if all(n in plant.refs for n in nm["applied"]) else ()
    vr_in = [] if layout is not None else plant.vrs(nm["inputs"])
    vr_state = plant.vrs(nm["state"])
    vr_meas, vr_applied = plant.vrs(meas_names), plant.vrs(applied_names)

    control = control_initial(controller, observer)
    n_ticks = math.floor(t_final / h * (1 + 1e-12)) + 1
    rec: dict[str, list] = {k: [] for k in ("t", "eta", "nu", "eta_d", "e", "pos", "hdg",
                                            "gyro", "cmd", "applied")}
    status, message = Status.OK, "reached t_final"
    report = None
    sig_rec: dict[str, list] = {}
    for n in range(n_ticks):
        t = n * h
        y = np.array(fmu.getReal(vr_state), dtype=float)
        if has_meas:
            m = dict(zip(meas_names, fmu.getReal(vr_meas), strict=True))
            x_m, y_m, p_m = (m[k] for k in nm["measurement"][:3])
            r_m = m.get(nm["measurement"][3], math.nan)
            pos = (np.array([x_m, y_m]) if math.isfinite(x_m) and math.isfinite(y_m)
                   else None)
            meas = Measurement(pos, p_m if math.isfinite(p_m) else None,
                               r_m if math.isfinite(r_m) else None)
        else:
            meas = Measurement(y[:2].copy(), float(wrap_angle(y[2])), None)
        command, _, control, report, oreport = control_tick(controller, observer, control,
                                                            meas, t, truth=y)
        eta_d = reference.evaluate(t)[0]
        _record_tick(rec, t, y, eta_d, meas, command)
        for key, value in ({} if report is None else report.signals).items():
            sig_rec.setdefault(key, []).append(np.array(value, dtype=float))
        rec["applied"].append(np.array(fmu.getReal(vr_applied)) if vr_applied
                              else np.array(command, dtype=float))
        ending = next((r for r in (oreport, report) if r is not None and r.ends_run), None)
        if ending is not None:
            status, message = Status(ending.status), ending.message
            break
        if command.shape != (3,):
            status, message = Status.DIVERGED, (f"controller returned a command of shape "
                                                f"{command.shape} at t = {t:.6g} s")
            break
        if np.max(np.abs(y[:2] - eta_d[:2])) > divergence_bound:
            status, message = Status.DIVERGED, (f"diverged at t = {t:.6g} s: position error "
                                                f"exceeded {divergence_bound:g} m")
            break
        tcmd = None
        if layout is not None:
            try:
                tcmd = layout.step(fmu, command, t)
            except (RuntimeError, ValueError, ArithmeticError) as exc:  # e.g. the QP solver
                status = Status.SOLVER_FAILED
                message = f"allocation failed at t = {t:.6g} s: {exc}"
                break
        if n == n_ticks - 1:
            break
        if layout is not None:
            layout.hold(fmu, tcmd, h)
        else:
            fmu.setReal(vr_in, [float(c) for c in command])
        try:
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException as exc:
            status, message = Status.SOLVER_FAILED, (f"the FMU's doStep failed on "
                                                     f"[{t:.6g}, {t + h:.6g}] s: {exc}")
            break
    n_rec = len(rec["t"])
    arr = {k: np.array(v, dtype=float) for k, v in rec.items()}
    about = describe(controller)
    stats = {k: v for k, v in about.items() if k != "type"}
    stats.update(n_ticks=n_rec, period=h, engine="fmu", plant=str(plant.path.name),
                 controller=about, sensors=["fmu"] if has_meas else [],
                 **({} if report is None else dict(report.counters)))
    if observer is not None:
        stats["observer"] = describe(observer)
    if layout is not None:
        stats.update(layout.stats(fmu))
    signals = {k: np.array(v) for k, v in sig_rec.items() if len(v) == n_rec}
    nan3 = np.full((n_rec, 3), np.nan)
    return SampledResult(
        t=arr["t"], eta=arr["eta"], nu=arr["nu"], eta_d=arr["eta_d"], e=arr["e"],
        position_measured=arr["pos"], heading_measured=arr["hdg"],
        yaw_rate_measured=arr["gyro"], eta_used=signals.get("eta_used", nan3),
        theta=signals.get("theta", nan3.copy()),
        tau_command=arr["cmd"], tau_applied=arr["applied"], tau_env=nan3.copy(),
        current=np.full((n_rec, 2), np.nan), saturated=np.zeros((n_rec, 3), bool),
        status=status, message=message, stats=stats, wall_time=time.perf_counter() - start,
        signals=signals, thrusters={} if layout is None else layout.arrays(n_rec),
    )


def simulate_scenario_fmu_plant(scenario: Any, fmu: str | Path, **kwargs: Any) -> SampledResult:
    """:func:`simulate_fmu_plant` with a sampled scenario's controller, observer,
    reference, ``t_final`` and, with a thruster layout, its allocator (the FMU replaces
    its plant, sea, actuators or thrusters' dynamics, and sensors).  An FMU with a
    ``t_horizon`` parameter (shiptrack's plant FMU) gets ``t_final`` there unless
    ``parameters`` sets it: its seeded sea and sensors are then realised over the
    run's length, as the native run's are."""
    setup = getattr(scenario, "sampled", None)
    if setup is None:
        raise ValueError("scenario: an FMU plant runs in the sampled loop; set "
                         "simulation.loop = \"sampled\"")
    kwargs.setdefault("t_final", setup.options.t_final)
    # shiptrack's plant FMU realises its sea and sensors over t_horizon: the run's
    # length, as the native loop realises over its t_final
    if "t_horizon" in {v.name for v in read_description(fmu).modelVariables}:
        kwargs["parameters"] = {"t_horizon": kwargs["t_final"], **(kwargs.get("parameters")
                                                                   or {})}
    kwargs.setdefault("divergence_bound", setup.options.divergence_bound)
    if getattr(setup, "thrusters", None) is not None:
        kwargs.setdefault("allocator", setup.allocator)
        kwargs.setdefault("thrusters", setup.thrusters)
    return simulate_fmu_plant(fmu, setup.controller, observer=setup.observer,
                              reference=scenario.reference, **kwargs)
