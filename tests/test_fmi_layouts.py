"""FMI co-simulation of vessels with a thruster layout, and ``shiptrack run --plant-fmu``.

The split (docs/fmi.md): the controller FMU holds the controller, its observer and
the thrust allocation, and outputs the per-thruster commands ``thrust_cmd_k``,
``angle_cmd_k``; the plant FMU takes them and holds the thrusters' shaft and angle
dynamics.  The reference is shiptrack's own readable sampled run of
``realistic-supply-dp`` (six fixed thrusters, QP allocation, passive observer,
noise on, the scenario's seeds) over 20 s; a fixed-step master written here with
fmpy's low-level API couples the two FMUs, the plant FMU imported back runs under
the scenario's controller side, and ``shiptrack run --plant-fmu`` writes a run
folder: all must reproduce the native positions within 1e-6 m.  A 5 s run of
``realistic-osv-dp`` (two azimuths) checks the angle commands' path.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

import shiptrack  # noqa: E402
from shiptrack.cli import main  # noqa: E402
from shiptrack.io.fmu import export_fmu  # noqa: E402
from shiptrack.sim.fmu_plant import simulate_scenario_fmu_plant  # noqa: E402
from shiptrack.world.thrusters import configuration_matrix  # noqa: E402

SCENARIO = "realistic-supply-dp"
T_FINAL = 20.0
OVERRIDES = {"simulation.t_final": T_FINAL, "simulation.engine": "reference"}
REF = ["x_d", "y_d", "psi_d", "x_d_dot", "y_d_dot", "psi_d_dot",
       "x_d_ddot", "y_d_ddot", "psi_d_ddot"]
MEAS = ["x_meas", "y_meas", "psi_meas"]
STATE = ["x", "y", "psi", "u", "v", "r"]


def _k(family: str, r: int) -> list[str]:
    return [f"{family}_{k}" for k in range(1, r + 1)]


@pytest.fixture(scope="module")
def scenario():
    return shiptrack.load_scenario(SCENARIO, OVERRIDES)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmu-layout")
    return {block: export_fmu(SCENARIO, block, folder / f"{block}.fmu", OVERRIDES)
            for block in ("plant", "controller")}


@pytest.fixture(scope="module")
def native(scenario):
    run = shiptrack.simulate(scenario)
    assert run.success and run.stats["engine"] == "readable"
    assert run.t[-1] == pytest.approx(T_FINAL)
    return run


class _Slave:
    """One FMU instance through fmpy's FMU2Slave, its value references by name."""

    def __init__(self, path, name: str):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def get(self, names):
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def set(self, names, values):
        self.fmu.setReal([self.vr[n] for n in names], [float(v) for v in values])

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def _master(fmus, scenario, n_ticks: int, r: int) -> dict[str, np.ndarray]:
    """A fixed-step Gauss-Seidel master at the controller period, controller first:
    the controller's per-thruster commands are the plant's inputs."""
    plant, ctrl = _Slave(fmus["plant"], "plant"), _Slave(fmus["controller"], "controller")
    h = float(scenario.sampled.controller.period)
    commands = _k("thrust_cmd", r) + _k("angle_cmd", r)
    rec: dict[str, list] = {k: [] for k in ("eta", "tau", "thrust", "angle", "cmd", "tau_cmd")}
    try:
        for n in range(n_ticks):
            t = n * h
            rec["eta"].append(plant.get(["x", "y", "psi"]))
            rec["tau"].append(plant.get(["tau_u", "tau_v", "tau_r"]))
            rec["thrust"].append(plant.get(_k("thrust", r)))
            rec["angle"].append(plant.get(_k("angle", r)))
            ctrl.set(MEAS, plant.get(MEAS))
            if "x" in ctrl.vr:  # a full-state law without an observer: the true state
                ctrl.set(STATE, plant.get(STATE))
            ctrl.set(REF, np.concatenate(scenario.reference.evaluate(t)))
            ctrl.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            rec["cmd"].append(ctrl.get(commands))
            rec["tau_cmd"].append(ctrl.get(["tau_cmd_u", "tau_cmd_v", "tau_cmd_r"]))
            plant.set(commands, rec["cmd"][-1])
            if n < n_ticks - 1:
                plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        rec["energy"] = [plant.get(_k("energy", r))]
    finally:
        plant.close()
        ctrl.close()
    return {k: np.array(v) for k, v in rec.items()}


def test_fmpy_validates_both_fmus_and_the_interface_is_per_thruster(fmus, scenario):
    for path in fmus.values():
        assert validate_fmu(str(path)) == []
    names = scenario.sampled.thrusters.names
    r = len(names)
    md = read_model_description(str(fmus["plant"]))
    by = {v.name: v for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == _k("thrust_cmd", r) + _k("angle_cmd", r)
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    for family, unit in (("thrust", "N"), ("shaft_speed", "rev/s"), ("angle", "rad"),
                         ("power", "W"), ("energy", "J")):
        for k, name in enumerate(_k(family, r)):
            assert name in outputs and by[name].unit == unit
            assert names[k] in by[name].description  # the thruster's own name
    assert {"x", "y", "psi", "u", "v", "r", "tau_u", "tau_v", "tau_r", "power"} <= outputs
    assert by["thrust_cmd_1"].unit == "N" and by["angle_cmd_1"].unit == "rad"
    assert np.allclose([float(by[n].start) for n in _k("angle_cmd", r)],
                       scenario.sampled.thrusters.layout.angles(), rtol=0, atol=0)
    assert {u.variable.name for u in md.initialUnknowns} == outputs
    assert "thrusters" in md.description and "not in a pure C host" in md.description
    ctrl = read_model_description(str(fmus["controller"]))
    cout = [v.name for v in ctrl.modelVariables if v.causality == "output"]
    assert cout == ["tau_cmd_u", "tau_cmd_v", "tau_cmd_r"] + _k("thrust_cmd", r) + _k(
        "angle_cmd", r)
    assert "allocation" in ctrl.description
    assert not set(STATE) & {v.name for v in ctrl.modelVariables}  # it has an observer


def test_a_master_coupling_the_fmus_reproduces_the_native_run(fmus, scenario, native):
    layout = scenario.sampled.thrusters.layout
    r = len(layout.thrusters)
    got = _master(fmus, scenario, native.t.size, r)
    thr = native.thrusters
    assert np.max(np.abs(got["eta"][:, :2] - native.eta[:, :2])) <= 1e-6
    assert np.max(np.abs(got["eta"][:, 2] - native.eta[:, 2])) <= 1e-6
    scale = np.max(np.abs(thr["thrust_cmd"]))
    assert np.max(np.abs(got["cmd"][:, :r] - thr["thrust_cmd"])) <= 1e-9 * scale
    assert np.max(np.abs(got["cmd"][:, r:] - thr["angle_cmd"])) <= 1e-12
    assert np.max(np.abs(got["tau_cmd"] - native.tau_command)) <= 1e-9 * np.max(
        np.abs(native.tau_command))
    assert np.max(np.abs(got["thrust"] - thr["thrust"])) <= 1e-9 * scale
    # the delivered force is B(alpha) T of the FMU's own thrust and angle outputs
    # (an independent product with the layout's configuration matrix) and is the
    # native run's applied force
    forces = np.array([configuration_matrix(layout, a) @ f
                       for a, f in zip(got["angle"], got["thrust"], strict=True)])
    assert np.allclose(got["tau"], forces, rtol=1e-12, atol=1e-6)
    assert np.max(np.abs(got["tau"] - native.tau_applied)) <= 1e-9 * np.max(
        np.abs(native.tau_applied))
    assert np.max(np.abs(got["tau"][1:] - got["tau"][0])) > 1e3  # the thrusters spun up
    assert np.allclose(got["energy"][0], native.stats["energy"], rtol=1e-9, atol=0)


def test_the_plant_fmu_as_the_loops_plant_reproduces_the_native_run(fmus, scenario, native):
    run = simulate_scenario_fmu_plant(scenario, fmus["plant"])
    assert run.success and run.stats["engine"] == "fmu"
    assert run.t.size == native.t.size
    assert np.max(np.abs(run.eta[:, :2] - native.eta[:, :2])) <= 1e-6
    assert np.max(np.abs(run.nu - native.nu)) <= 1e-6
    assert run.stats["thrusters"] == native.stats["thrusters"]
    for key, value in native.thrusters.items():
        scale = max(1.0, float(np.max(np.abs(value))))
        assert np.max(np.abs(run.thrusters[key] - value)) <= 1e-9 * scale, key
    assert np.allclose(run.stats["energy"], native.stats["energy"], rtol=1e-9, atol=0)
    assert np.array_equal(run.stats["time_at_limit"], native.stats["time_at_limit"])


def _csv(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(row[k]) for row in rows]) for k in rows[0]}


def test_run_with_plant_fmu_writes_a_run_folder_of_the_native_run(fmus, native, tmp_path):
    out = tmp_path / "run"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["run", SCENARIO, "--set", f"simulation.t_final={T_FINAL}",
                     "--plant-fmu", str(fmus["plant"]), "--out", str(out), "--no-figures"])
    assert code == 0, err.getvalue()
    cols = _csv(out / "timeseries.csv")
    assert np.allclose(cols["t"], native.t, rtol=0, atol=1e-9)
    assert max(np.max(np.abs(cols["x"] - native.eta[:, 0])),
               np.max(np.abs(cols["y"] - native.eta[:, 1]))) <= 1e-6
    assert np.max(np.abs(cols["psi"] - native.eta[:, 2])) <= 1e-6
    scale = np.max(np.abs(native.thrusters["thrust"]))
    assert np.max(np.abs(cols["thrust_1"] - native.thrusters["thrust"][:, 0])) <= 1e-9 * scale
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and "FMU plant" in summary["engine"]


def test_run_with_plant_fmu_refuses_bad_input(fmus, tmp_path):
    cyber = export_fmu("realistic-cybership2", "plant", tmp_path / "cyber.fmu",
                       {"simulation.t_final": 1.0})
    (tmp_path / "text.fmu").write_text("not an archive")
    with zipfile.ZipFile(tmp_path / "empty.fmu", "w") as z:
        z.writestr("readme.txt", "no model description")
    cases = [
        (["--plant-fmu", str(fmus["plant"]), "--engine", "fast"], "--engine", "readable"),
        (["--plant-fmu", str(tmp_path / "missing.fmu")], "missing.fmu", "does not exist"),
        (["--plant-fmu", str(tmp_path / "text.fmu")], "text.fmu", "not a zip"),
        (["--plant-fmu", str(tmp_path / "empty.fmu")], "empty.fmu", "modelDescription.xml"),
        (["--plant-fmu", str(fmus["controller"])], "controller.fmu", "no output x, y, psi"),
        (["--plant-fmu", str(cyber)], "cyber.fmu", "no input thrust_cmd_1"),
    ]
    for extra, where, cause in cases:
        out = tmp_path / "never"
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(["run", SCENARIO, "--out", str(out), "--no-figures", *extra])
        line = err.getvalue()
        assert code == 2, (extra, line)
        assert where in line and cause in line, line
        assert line.count("\n") == 1  # one line, no traceback
        assert not out.exists()  # refused before anything is written


@pytest.mark.parametrize("name", ["realistic-osv-dp", "otter-waypoints",
                                  "realistic-supply-azimuth-dp"])
def test_every_layout_scenario_exports(name, tmp_path):
    sc = shiptrack.load_scenario(name)
    r = len(sc.sampled.thrusters.names)
    for block in ("plant", "controller"):
        path = export_fmu(name, block, tmp_path / f"{block}.fmu")
        assert validate_fmu(str(path)) == []
        md = read_model_description(str(path))
        role = "input" if block == "plant" else "output"
        got = [v.name for v in md.modelVariables
               if v.causality == role and v.name.startswith(("thrust_cmd_", "angle_cmd_"))]
        assert got == _k("thrust_cmd", r) + _k("angle_cmd", r)


def test_azimuth_angle_commands_cross_the_interface(tmp_path):
    """realistic-osv-dp: two azimuths whose angle commands the QP moves."""
    name, ov = "realistic-osv-dp", {"simulation.t_final": 5.0, "simulation.engine": "reference"}
    sc = shiptrack.load_scenario(name, ov)
    fmus = {b: export_fmu(name, b, tmp_path / f"{b}.fmu", ov) for b in ("plant", "controller")}
    native = shiptrack.simulate(sc)
    assert native.success
    r = len(sc.sampled.thrusters.names)
    got = _master(fmus, sc, native.t.size, r)
    assert np.max(np.abs(got["eta"][:, :2] - native.eta[:, :2])) <= 1e-6
    assert np.max(np.abs(got["cmd"][:, r:] - native.thrusters["angle_cmd"])) <= 1e-9
    assert np.max(np.abs(got["angle"] - native.thrusters["angle"])) <= 1e-9
    moved = np.ptp(native.thrusters["angle"], axis=0)
    assert np.max(moved) > 1e-3  # an azimuth turned, so the angle path was exercised


def test_a_full_state_law_without_observer_gets_the_true_state(tmp_path):
    """otter-waypoints: LOS path following (full state, no observer) on two propellers;
    its controller FMU takes the plant FMU's x ... r, as the loop gives it the truth."""
    name, ov = "otter-waypoints", {"simulation.t_final": 5.0, "simulation.engine": "reference"}
    sc = shiptrack.load_scenario(name, ov)
    fmus = {b: export_fmu(name, b, tmp_path / f"{b}.fmu", ov) for b in ("plant", "controller")}
    md = read_model_description(str(fmus["controller"]))
    assert [v.name for v in md.modelVariables if v.name in STATE and v.causality == "input"
            ] == STATE
    native = shiptrack.simulate(sc)
    assert native.success
    got = _master(fmus, sc, native.t.size, len(sc.sampled.thrusters.names))
    assert np.max(np.abs(got["eta"][:, :2] - native.eta[:, :2])) <= 1e-6
    assert np.hypot(*(native.eta[-1, :2] - native.eta[0, :2])) > 1.0  # it got under way
