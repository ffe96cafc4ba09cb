"""One mechanism for every compiled block (issue 19): generated drivers, keyed on sources.

The compiled sampled loop takes its controller and observer from the blocks' compiled
forms (``shiptrack.blocks.CompiledForm``), a built-in's (``shiptrack.sim.compiled.blocks``)
exactly as a plugin's, through a small driver generated per pair
(``shiptrack.sim.compiled.generated``).  These tests check that

* the loop has no privileged switch on block types and no function over 150 lines;
* the driver's name changes with the source of every module it is built from, so a
  changed block, or a module a plugin kernel imports (numba issue 1833: numba would
  keep the stale machine code), is compiled again and never runs stale;
* a plugin compiled form written here runs on the compiled loop and agrees with its
  readable form.
"""

from __future__ import annotations

import ast
import importlib
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

from shiptrack import load_scenario, simulate  # noqa: E402
from shiptrack.sim.compiled import generated  # noqa: E402

SRC = Path(__file__).resolve().parents[1] / "src" / "shiptrack" / "sim" / "compiled"
#: The compiled sampled loop: its kernels, the driver template, the blocks' compiled forms.
LOOP = [SRC / "sampled_kernels.py", SRC / "sampled_driver.py", SRC / "generated.py",
        SRC / "sampled.py", *sorted((SRC / "blocks").glob("*.py"))]


def _functions(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            yield node.name, node.end_lineno - first + 1


def test_no_function_of_the_compiled_sampled_loop_is_longer_than_150_lines():
    lengths = {f"{p.name}:{name}": n for p in LOOP for name, n in _functions(p)}
    assert len(lengths) > 60
    assert max(lengths.values()) <= 150, sorted(lengths.items(), key=lambda kv: -kv[1])[:3]


def test_the_loop_has_no_switch_on_block_types():
    import re

    for path in (SRC / "sampled_kernels.py", SRC / "sampled_driver.py"):
        text = path.read_text()
        for word in ("CT_ATAN", "CT_PD", "OT_EKF", "OT_PASSIVE", "P_CTYPE", "P_OTYPE",
                     "ctype", "otype"):
            assert not re.search(rf"\b{word}\b", text), (path.name, word)


def test_builtin_blocks_map_to_their_own_modules():
    from shiptrack.sim.compiled.blocks import builtin_module

    sc = load_scenario("realistic-monohull", {"simulation.t_final": 1.0})
    assert builtin_module(sc.sampled.controller) == ("shiptrack.sim.compiled.blocks.atan", ())
    sc = load_scenario("realistic-monohull", {"controller.type": "pid",
                                              "controller.tuning": "bandwidth",
                                              "observer.type": "ekf"})
    assert builtin_module(sc.sampled.controller) == (
        "shiptrack.sim.compiled.blocks.fullstate", ("pid",))
    assert builtin_module(sc.sampled.observer) == ("shiptrack.sim.compiled.blocks.ekf", ())


def _write_plugin(root: Path, gain: float, kernel: bool = True) -> None:
    pkg = root / "st19_plugin"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    # the kernel's gain lives in a module the kernel imports: numba issue 1833's case
    (pkg / "gains.py").write_text(textwrap.dedent(f"""
        from numba import njit

        @njit(cache=True)
        def gain():
            return {gain!r}
        """))
    if not kernel:
        return  # the kernel's own file unchanged: numba would load its stale cache
    (pkg / "kernel.py").write_text(textwrap.dedent("""
        import math

        from numba import njit

        from st19_plugin.gains import gain

        @njit(cache=True)
        def step(state, y, t, params, out_command, out_state):
            # a P law on the earth-frame error, turned to the body frame
            c, s = math.cos(y[2]), math.sin(y[2])
            k = gain()
            ex, ey = y[6] - y[0], y[7] - y[1]
            out_command[0] = params[0] * k * (c * ex + s * ey) - params[1] * y[3]
            out_command[1] = params[0] * k * (-s * ex + c * ey) - params[1] * y[4]
            out_command[2] = 0.0
        """))


class _PLaw:
    inputs = "state"

    def __init__(self, reference, period, gain):
        self.reference, self.period, self.gain = reference, period, gain

    def initial_state(self):
        return np.zeros(0)

    def step(self, state, y, t):
        eta_d = self.reference.evaluate(t)[0]
        c, s = np.cos(y.eta[2]), np.sin(y.eta[2])
        ex, ey = eta_d[0] - y.eta[0], eta_d[1] - y.eta[1]
        k = 2e3 * self.gain
        return np.array([k * (c * ex + s * ey) - 5e4 * y.nu[0],
                         k * (-s * ex + c * ey) - 5e4 * y.nu[1], 0.0]), state

    def compiled(self):
        from shiptrack.blocks import CompiledForm

        kernel = importlib.import_module("st19_plugin.kernel")
        return CompiledForm(kernel.step, np.array([2e3, 5e4]), 0)


@pytest.mark.slow
def test_a_changed_plugin_module_gives_a_new_driver_and_never_runs_stale(tmp_path,
                                                                          monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    _write_plugin(tmp_path, 1.0)
    base = load_scenario("realistic-monohull", {"simulation.t_final": 5.0,
                                                "report.transient": 1.0})
    from shiptrack.sim.compiled.sampled import simulate_sampled_compiled
    from shiptrack.sim.sampled_loop import simulate_sampled

    def run(gain, engine):
        law = _PLaw(base.reference, base.sampled.controller.period, gain)
        s = base.sampled
        kw = dict(sensors=s.sensors, actuators=s.actuators, environment=s.environment,
                  options=s.options, reference=base.reference)
        f = simulate_sampled_compiled if engine == "fast" else simulate_sampled
        return f(law, s.plant, base.eta0, base.nu0, **kw)

    kernel = importlib.import_module("st19_plugin.kernel")
    first = generated.driver(kernel.step, None, True)
    one = run(1.0, "fast")
    assert np.abs(one.eta[:, :2] - run(1.0, "reference").eta[:, :2]).max() < 1e-6
    # change the module the kernel imports, in a new process's view: a new source
    _write_plugin(tmp_path, 3.0, kernel=False)
    for name in [m for m in sys.modules if m.startswith("st19_plugin")]:
        del sys.modules[name]
    importlib.invalidate_caches()
    kernel = importlib.import_module("st19_plugin.kernel")
    second = generated.driver(kernel.step, None, True)
    assert second.__name__ != first.__name__
    three = run(3.0, "fast")
    assert np.abs(three.eta[:, :2] - run(3.0, "reference").eta[:, :2]).max() < 1e-6
    assert np.abs(three.eta[:, :2] - one.eta[:, :2]).max() > 1e-3  # the change ran


def test_the_driver_key_covers_every_source_it_is_built_from():
    closure = generated.source_closure("shiptrack.sim.compiled.blocks.atan")
    assert {"shiptrack.sim.compiled.blocks.atan", "shiptrack.sim.compiled.sampled_kernels",
            "shiptrack.sim.compiled.equations"} <= set(closure)
    assert not any(m.startswith(("numpy", "numba")) for m in closure)
    from shiptrack.sim.compiled.blocks import atan

    src = generated.driver_source(generated.kernel_name(atan.step), None, False)
    assert "from shiptrack.sim.compiled.blocks.atan import step as CONTROLLER" in src
    assert "STATE_INPUTS = False" in src and "HAS_OBSERVER = False" in src
    ast.parse(src)
    with pytest.raises(TypeError, match="numba njit function"):
        generated.kernel_name(lambda *a: None)


def test_example_plugin_runs_compiled_in_a_batch_bit_identical_to_single_runs():
    from shiptrack.sim.compiled.sampled import simulate_sampled_compiled, simulate_sampled_many

    runs = []
    for seed in (1, 2):
        sc = load_scenario("realistic-monohull", {"controller.type": "my-pd",
                                                  "simulation.t_final": 3.0,
                                                  "gnss.seed": seed})
        s = sc.sampled
        runs.append(dict(controller=s.controller, plant=s.plant, eta0=sc.eta0, nu0=sc.nu0,
                         sensors=s.sensors, actuators=s.actuators, environment=s.environment,
                         options=s.options, reference=sc.reference))
    # a mixed batch: the plugin and the built-in atan law (two drivers)
    atan = load_scenario("realistic-monohull", {"simulation.t_final": 3.0})
    runs.append(dict(runs[0], controller=atan.sampled.controller))
    many = simulate_sampled_many(runs, parallel=True)
    for run, res in zip(runs, many, strict=True):
        kw = dict(run)
        alone = simulate_sampled_compiled(kw.pop("controller"), kw.pop("plant"),
                                          kw.pop("eta0"), kw.pop("nu0"), **kw)
        np.testing.assert_array_equal(res.eta, alone.eta)
        np.testing.assert_array_equal(res.tau_command, alone.tau_command)
    assert not np.array_equal(many[0].eta, many[2].eta)
    assert simulate(load_scenario("realistic-monohull", {
        "controller.type": "my-pd", "simulation.t_final": 1.0})).stats["engine"] == "compiled"


def test_a_compiled_form_that_breaks_its_own_sizes_is_refused_naming_them():
    import dataclasses

    from shiptrack.blocks import CompiledForm
    from shiptrack.sim.compiled import sampled_kernels as K
    from shiptrack.sim.compiled.sampled import pack_blocks

    sc = load_scenario("realistic-monohull", {"controller.type": "my-pd"})
    law = sc.sampled.controller
    good = law.compiled()

    class Bad(type(law)):
        form = None

        def compiled(self):
            return self.form

    bad = Bad(**{f.name: getattr(law, f.name) for f in dataclasses.fields(law)})
    p = np.zeros(K.N_PAR)
    Bad.form = dataclasses.replace(good, state_size=2)
    with pytest.raises(TypeError, match=r"state_size = 2 floats, got shape \(0,\)"):
        pack_blocks(p, bad)
    Bad.form = CompiledForm(good.function, good.params, 0, signals={"x": (0, 1)})
    with pytest.raises(TypeError, match="each inside its state"):
        pack_blocks(p, bad)
    Bad.form = dataclasses.replace(good, function=lambda *a: None)
    with pytest.raises(TypeError, match="numba njit function"):
        from shiptrack.sim.compiled.generated import driver

        driver(pack_blocks(p, bad)["pair"][0], None, True)


class _DividingLaw:
    """Commands ``1 / params[0]`` from t = 0.5 s on, with ``params[0] = 0``: a float
    division by zero inside a compiled block (numba raises ZeroDivisionError)."""

    inputs = "state"

    def __init__(self, reference, period):
        self.reference, self.period = reference, period

    def initial_state(self):
        return np.zeros(0)

    def step(self, state, y, t):
        return np.zeros(3) if t < 0.5 else np.array([1.0 / 0.0, 0.0, 0.0]), state

    def compiled(self):
        from shiptrack.blocks import CompiledForm

        kernel = importlib.import_module("st_div_plugin.kernel")
        return CompiledForm(kernel.step, np.array([0.0]), 0)


def test_an_exception_in_a_compiled_block_ends_the_run_with_a_reason(tmp_path, monkeypatch):
    """The tick is a C callback, which cannot pass an exception on: without the tick's own
    catch numba prints it and the run goes on, reported ok (found with a stale cache)."""
    pkg = tmp_path / "st_div_plugin"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kernel.py").write_text(textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def step(state, y, t, params, out_command, out_state):
            out_command[0] = 0.0
            out_command[1] = 0.0
            out_command[2] = 0.0
            if t >= 0.5:
                out_command[0] = 1.0 / params[0]
        """))
    monkeypatch.syspath_prepend(str(tmp_path))
    from shiptrack.sim.compiled.sampled import simulate_sampled_compiled
    from shiptrack.sim.result import Status

    base = load_scenario("realistic-monohull", {"simulation.t_final": 2.0})
    s = base.sampled
    law = _DividingLaw(base.reference, s.controller.period)
    r = simulate_sampled_compiled(law, s.plant, base.eta0, base.nu0, sensors=s.sensors,
                                  actuators=s.actuators, environment=s.environment,
                                  options=s.options, reference=base.reference)
    assert r.status == Status.SOLVER_FAILED
    assert "compiled block" in r.message and "raised an exception at t = 0.5 s" in r.message
    assert r.t[-1] == pytest.approx(0.5)
