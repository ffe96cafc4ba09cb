"""FMI 2.0 co-simulation: export (pythonfmu), fmpy's validation, a master, the FMU plant.

The reference is shiptrack's own readable sampled run of ``realistic-cybership2``
over 60 s (noise on, the scenario's seeds).  A fixed-step Gauss-Seidel master
written here with fmpy's low-level API (not shiptrack's) couples the exported plant
and controller FMUs; the plant FMU imported back as the loop's plant
(shiptrack.sim.fmu_plant) runs the scenario's controller against it.  Both must
reproduce the native positions within 1e-6 m.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

import shiptrack  # noqa: E402
from shiptrack.cli import main  # noqa: E402
from shiptrack.io.fmu import export_fmu  # noqa: E402
from shiptrack.sim.fmu_plant import simulate_scenario_fmu_plant  # noqa: E402

SCENARIO = "realistic-cybership2"
OVERRIDES = {"simulation.t_final": 60.0, "simulation.engine": "reference"}
REF = ["x_d", "y_d", "psi_d", "x_d_dot", "y_d_dot", "psi_d_dot",
       "x_d_ddot", "y_d_ddot", "psi_d_ddot"]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmu")
    return {block: export_fmu(SCENARIO, block, folder / f"{block}.fmu", OVERRIDES)
            for block in ("plant", "controller")}


@pytest.fixture(scope="module")
def scenario():
    return shiptrack.load_scenario(SCENARIO, OVERRIDES)


@pytest.fixture(scope="module")
def native(scenario):
    run = shiptrack.simulate(scenario)
    assert run.success and run.stats["engine"] == "readable"
    assert run.t[-1] == pytest.approx(60.0)
    return run


class _Slave:
    """One FMU instance through fmpy's FMU2Slave, its value references by name."""

    def __init__(self, path: Path, name: str, reals: dict[str, float] | None = None):
        md = read_model_description(str(path))
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for key, value in (reals or {}).items():
            self.set([key], [value])
        self.fmu.exitInitializationMode()

    def get(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, names, values):
        self.fmu.setReal([self.vr[n] for n in names], list(values))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def test_fmpy_validates_each_fmu(fmus):
    for path in fmus.values():
        assert validate_fmu(str(path)) == []


def test_the_model_description_carries_the_signal_vocabulary(fmus):
    from shiptrack.sim.signals import SIGNALS

    md = read_model_description(str(fmus["plant"]))
    by_name = {v.name: v for v in md.modelVariables}
    for name in ("x", "psi", "u", "r", "x_meas", "psi_meas", "tau_cmd_u", "tau_cmd_r"):
        assert by_name[name].unit == SIGNALS[name].units
        assert by_name[name].description
    assert [v.name for v in md.modelVariables if v.causality == "input"] == [
        "tau_cmd_u", "tau_cmd_v", "tau_cmd_r"]
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert {"x", "y", "psi", "u", "v", "r", "x_meas", "y_meas", "psi_meas"} <= outputs
    assert {u.variable.name for u in md.initialUnknowns} == outputs
    assert "Python" in md.description and "not in a pure C host" in md.description
    assert md.defaultExperiment.stepSize == "0.1"
    ctrl = read_model_description(str(fmus["controller"]))
    names = {v.name: v for v in ctrl.modelVariables}
    assert names["controller.k2"].causality == "parameter"
    assert float(names["controller.k2"].start) == -1.5  # the scenario's gain
    assert [v.name for v in ctrl.modelVariables if v.causality == "output"] == [
        "tau_cmd_u", "tau_cmd_v", "tau_cmd_r"]
    assert names["psi_d_ddot"].unit == "rad/s2"


def test_without_initial_unknowns_fmpy_refuses_the_fmu(fmus, tmp_path):
    """pythonfmu's own model description (no InitialUnknowns) fails fmpy's check: the
    section export_fmu adds is what makes it pass."""
    source = zipfile.ZipFile(fmus["plant"])
    bare = tmp_path / "bare.fmu"
    with zipfile.ZipFile(bare, "w") as out:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                start = text.index("<InitialUnknowns>")
                end = text.index("</InitialUnknowns>") + len("</InitialUnknowns>")
                data = (text[:start] + text[end:]).encode()
            out.writestr(item, data)
    problems = validate_fmu(str(bare))
    assert problems and any("InitialUnknowns" in p or "initial unknown" in p.lower()
                            for p in problems)


def test_a_cosimulation_master_reproduces_the_native_run(fmus, scenario, native):
    plant = _Slave(fmus["plant"], "plant")
    ctrl = _Slave(fmus["controller"], "controller")
    h = 0.1
    meas = ["x_meas", "y_meas", "psi_meas"]
    tau = ["tau_cmd_u", "tau_cmd_v", "tau_cmd_r"]
    eta, cmd = [], []
    try:
        for n in range(native.t.size):  # ticks n h, n = 0..600
            t = n * h
            eta.append(plant.get(["x", "y", "psi"]))
            ctrl.set(meas, plant.get(meas))
            ctrl.set(REF, np.concatenate(scenario.reference.evaluate(t)))
            ctrl.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            command = ctrl.get(tau)
            cmd.append(command)
            plant.set(tau, command)
            if n < native.t.size - 1:
                plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    finally:
        plant.close()
        ctrl.close()
    eta, cmd = np.array(eta), np.array(cmd)
    assert np.max(np.abs(eta[:, :2] - native.eta[:, :2])) <= 1e-6
    assert np.max(np.abs(eta[:, 2] - native.eta[:, 2])) <= 1e-6
    assert np.max(np.abs(cmd - native.tau_command)) <= 1e-6 * np.max(np.abs(native.tau_command))


def test_the_plant_fmu_as_the_loops_plant_reproduces_the_native_run(fmus, scenario, native):
    run = simulate_scenario_fmu_plant(scenario, fmus["plant"])
    assert run.success and run.stats["engine"] == "fmu"
    assert run.t.size == native.t.size
    assert np.max(np.abs(run.eta[:, :2] - native.eta[:, :2])) <= 1e-6
    assert np.max(np.abs(run.nu - native.nu)) <= 1e-6
    assert np.max(np.abs(run.tau_applied - native.tau_applied)) <= 1e-9
    assert np.allclose(run.position_measured, native.position_measured, rtol=0, atol=1e-9,
                       equal_nan=True)


def test_the_gain_parameter_reaches_the_law(fmus):
    """controller.k2 set on the FMU gives the command of the scenario with that gain."""
    k2 = -3.0
    sc = shiptrack.load_scenario(SCENARIO, {**OVERRIDES, "controller.k2": k2})
    ctrl = _Slave(fmus["controller"], "gain", {"controller.k2": k2})
    law = sc.sampled.controller
    state = law.initial_state()
    from shiptrack.blocks import Measurement

    nan = float("nan")
    samples = ([-0.49, 0.31, 0.21], [nan, nan, 0.22], [-0.46, 0.33, nan], [-0.45, 0.33, 0.23])
    try:
        for n, m in enumerate(samples):  # with dropouts: NaN in, None to the law
            t = 0.1 * n
            ctrl.set(["x_meas", "y_meas", "psi_meas"], m)
            ctrl.set(REF, np.concatenate(sc.reference.evaluate(t)))
            ctrl.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.1)
            pos = None if np.isnan(m[0]) else np.array(m[:2])
            hdg = None if np.isnan(m[2]) else m[2]
            expected, state = law.step(state, Measurement(pos, hdg), t)
            got = ctrl.get(["tau_cmd_u", "tau_cmd_v", "tau_cmd_r"])
            assert np.allclose(got, expected, rtol=1e-12, atol=0)
    finally:
        ctrl.close()
    assert law.k2 == k2 and law.dropout_policy == "predict"  # reads the last tick's reference
    assert state.n_position_missing == 1 and state.n_heading_missing == 1


def test_bad_input_is_refused(fmus, tmp_path):
    with pytest.raises(ValueError, match="sampled"):
        export_fmu("paper-fig1", "plant", tmp_path / "p.fmu")
    with pytest.raises(ValueError, match="block"):
        export_fmu(SCENARIO, "observer", tmp_path / "p.fmu")
    sc = shiptrack.load_scenario(SCENARIO, {"simulation.t_final": 1.0})
    with pytest.raises(ValueError, match="no variable x"):
        simulate_scenario_fmu_plant(sc, fmus["controller"])  # a controller is no plant
    err = io.StringIO()
    import contextlib

    with contextlib.redirect_stderr(err):
        assert main(["export-fmu", "paper-fig1", "--block", "plant",
                     "--out", str(tmp_path / "x.fmu")]) == 2
        assert main(["export-fmu", SCENARIO, "--block", "plant",
                     "--out", str(tmp_path / "x.zip")]) == 2
    assert "sampled" in err.getvalue() and "--out" in err.getvalue()


def test_the_cli_writes_an_fmu(tmp_path, capsys):
    out = tmp_path / "ctrl.fmu"
    assert main(["export-fmu", SCENARIO, "--block", "controller", "--out", str(out),
                 "--set", "controller.k2=-2.0"]) == 0
    assert "wrote" in capsys.readouterr().out
    md = read_model_description(str(out))
    k2 = next(v for v in md.modelVariables if v.name == "controller.k2")
    assert float(k2.start) == -2.0
