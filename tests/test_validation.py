"""One validation layer for the TOML file, ``--set`` and the Python API (issue 13).

Each case of the issue's reliability findings is here: what used to end in a
traceback, a hang or an out-of-memory crash is now an error that names the key (or
the file) and what would be valid; ``shiptrack run`` exits 2 with one line.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from shiptrack import load_scenario, scenario_from_dict
from shiptrack.cli import main
from shiptrack.io.schema import (
    LIMITS,
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_NAME,
    ScenarioError,
    limits_markdown,
)
from shiptrack.sim.compiled.batch import MAX_RUNS, monte_carlo
from shiptrack.sim.engine import simulate
from shiptrack.sim.options import SimulationOptions
from shiptrack.world.disturbance import MAX_SEGMENTS, RandomHeldForce

DOCS = Path(__file__).resolve().parents[1] / "docs"
SAMPLED = "realistic-monohull"


def refused(capsys, tmp_path: Path, *argv: str) -> str:
    """Run ``shiptrack run ARGV``; assert exit 2 with one ``shiptrack: error:`` line; return it."""
    code = main(["run", *argv, "--no-figures", "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("shiptrack: error: ")
    assert "Traceback" not in captured.err
    assert not (tmp_path / "out").exists()  # refused before anything was written
    return lines[0]


def write(tmp_path: Path, text: str | bytes, name: str = "s.toml") -> str:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return str(path)


# --- integers as text ----------------------------------------------------------------


def test_a_400_digit_integer_in_a_file_names_the_key(capsys, tmp_path):
    path = write(tmp_path, "[controller]\nk2 = " + "9" * 400 + "\n")
    line = refused(capsys, tmp_path, path)
    assert "controller.k2: an integer of 400 digits is too large" in line
    assert "2^63 - 1" in line


def test_a_400_digit_integer_in_set_names_the_key(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set", "disturbance.seed=" + "1" * 400)
    assert line.startswith("shiptrack: error: disturbance.seed: an integer of 400 digits")


def test_a_5000_digit_number_is_refused_before_parsing(capsys, tmp_path):
    path = write(tmp_path, "[controller]\nk2 = -" + "9" * 5000 + "\n")
    line = refused(capsys, tmp_path, path)
    assert f"{path}: line 2: a number of more than 1000 digits" in line
    line = refused(capsys, tmp_path, "paper-fig1", "--set", "controller.k2=" + "9" * 5000)
    assert "controller.k2: line 1: a number of more than 1000 digits" in line


def test_an_integer_value_from_python_is_bounded():
    with pytest.raises(ScenarioError, match=r"^disturbance\.seed: an integer of 31 digits"):
        scenario_from_dict({"disturbance.seed": 10**30})


# --- encodings -----------------------------------------------------------------------


def test_latin1_file_is_refused_as_not_utf8(capsys, tmp_path):
    path = write(tmp_path, '[meta]\nname = "Se\xf1or"\n'.encode("latin-1"))
    line = refused(capsys, tmp_path, path)
    assert f"{path}: is not UTF-8 text: byte 0xf1 on line 2" in line
    assert "save the file as UTF-8" in line


def test_utf16_file_is_refused_saying_so(capsys, tmp_path):
    path = write(tmp_path, '[meta]\nname = "x"\n'.encode("utf-16"))  # with its BOM
    assert "is UTF-16 (or UTF-32) text" in refused(capsys, tmp_path, path)
    path = write(tmp_path, '[meta]\nname = "x"\n'.encode("utf-16-le"), "nobom.toml")
    assert "holds a NUL byte on line 1" in refused(capsys, tmp_path, path)


def test_utf8_with_a_bom_is_read():
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        path = write(Path(folder), '\ufeff[meta]\nname = "bom ok"\n')
        assert load_scenario(path).name == "bom ok"


# --- nesting -------------------------------------------------------------------------


def test_arrays_nested_1000_deep_in_a_file_are_refused(capsys, tmp_path):
    path = write(tmp_path, "[initial]\neta = " + "[" * 1000 + "]" * 1000 + "\n")
    line = refused(capsys, tmp_path, path)
    assert f"{path}: line 2: arrays or tables nested deeper than {MAX_DEPTH} levels" in line


def test_arrays_nested_1000_deep_in_set_are_refused(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set",
                   "initial.eta=" + "[" * 1000 + "]" * 1000)
    assert f"initial.eta: line 1: arrays or tables nested deeper than {MAX_DEPTH}" in line


def test_brackets_inside_strings_and_comments_do_not_count(tmp_path):
    deep = "[" * 100
    path = write(tmp_path, f'[meta]\nname = "{deep}"  # {deep}\ndescription = \'{deep}\'\n')
    sc = load_scenario(path)
    assert sc.name == deep


def test_nesting_from_python_is_refused_without_recursion():
    value: list = [1.0]
    for _ in range(5000):
        value = [value]
    with pytest.raises(ScenarioError, match=r"^initial\.eta: expected a list of 3 numbers"):
        scenario_from_dict({"initial.eta": value})


# --- files that are not regular files, and size --------------------------------------


def test_dev_zero_is_refused_without_reading_it(capsys, tmp_path):
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero here")
    line = refused(capsys, tmp_path, "/dev/zero")
    assert "/dev/zero: is a character device, not a regular file" in line


def test_a_directory_is_refused(capsys, tmp_path):
    folder = tmp_path / "d.toml"
    folder.mkdir()
    assert "is a directory, not a regular file" in refused(capsys, tmp_path, str(folder))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    start = time.perf_counter()
    proc = subprocess.run(  # a subprocess, so that a regression fails instead of hanging
        [sys.executable, "-m", "shiptrack", "run", str(fifo), "--no-figures",
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        f"shiptrack: error: {fifo}: is a FIFO (named pipe), not a regular file; give a "
        ".toml file")
    assert time.perf_counter() - start < 60


def test_a_file_over_the_size_cap_is_refused(capsys, tmp_path):
    path = write(tmp_path, "#" * (MAX_FILE_BYTES + 1))
    line = refused(capsys, tmp_path, path)
    assert f"{path}: is {MAX_FILE_BYTES + 1} bytes; the cap is 1e6 bytes" in line


def test_a_vessel_file_goes_through_the_same_reader(capsys, tmp_path):
    vessel = write(tmp_path, "[vessel]\nname = 'x\xe9'\n".encode("latin-1"), "v.toml")
    path = write(tmp_path, '[vessel]\nfile = "v.toml"\n')
    line = refused(capsys, tmp_path, path)
    assert f"vessel.file: {Path(vessel).resolve()}: is not UTF-8 text" in line


# --- meta.name: a bounded label, never a path ----------------------------------------


def test_a_10_mb_name_in_set_is_refused_quickly(capsys, tmp_path):
    start = time.perf_counter()
    line = refused(capsys, tmp_path, "paper-fig1", "--set", 'meta.name="' + "n" * 10**7 + '"')
    assert line.startswith("shiptrack: error: meta.name: a value of 10000002 characters")
    assert len(line) < 300
    assert time.perf_counter() - start < 10


def test_a_name_over_its_cap_names_the_key(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set", f'meta.name="{"n" * 201}"')
    assert (f"meta.name: a string of 201 characters is too long; expected a string of at "
            f"most {MAX_NAME} characters") in line
    assert load_scenario("paper-fig1", {"meta.name": "n" * MAX_NAME}).name == "n" * MAX_NAME


def test_meta_name_is_never_used_as_a_path(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "work").mkdir()
    path = write(tmp_path / "work", '[meta]\nname = "../../escaped"\n[simulation]\n'
                 't_final = 0.5\noutput_dt = 0.1\nengine = "reference"\n', "mine.toml")
    monkeypatch.chdir(tmp_path / "work")
    assert main(["run", path, "--no-figures", "-q"]) == 0
    assert (tmp_path / "work" / "out" / "mine" / "summary.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]
    assert not (tmp_path.parent / "escaped").exists()


# --- --set is exactly one TOML value -------------------------------------------------


def test_set_with_a_second_line_is_refused(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set",
                   "controller.k2=-10\nsimulation.t_final = 1")
    assert "controller.k2: value '-10\\nsimulation.t_final = 1' is not exactly one TOML " \
        "value: it goes on to set 'simulation'" in line


def test_set_with_a_second_table_is_refused(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set", "controller.k2=-10\n[x]")
    assert "controller.k2: value " in line and "is not exactly one TOML value" in line


def test_set_with_one_value_over_several_lines_is_accepted():
    sc = load_scenario("paper-fig1", ["initial.eta=[1.0,\n 2.0,\n 0.5]  # a comment"])
    np.testing.assert_array_equal(sc.eta0, [1.0, 2.0, 0.5])


# --- work caps -----------------------------------------------------------------------


def test_max_step_1e_300_is_refused_with_the_estimate_and_cap(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set", "simulation.max_step=1e-300")
    assert ("simulation.max_step: integrator steps it forces, simulation.t_final / max_step "
            "= 6e+301; the cap is 2e6 (docs/scenarios.md, Limits)") in line


def test_output_dt_over_the_sample_cap(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set", "simulation.output_dt=1e-300")
    assert "simulation.output_dt: output samples, simulation.t_final / output_dt = 6e+301; " \
        "the cap is 2e6" in line


def test_disturbance_segments_over_the_cap(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig2", "--set", "disturbance.hold=1e-9")
    assert "disturbance.hold: disturbance segments, simulation.t_final / hold = 6e+10; the " \
        "cap is 1e6" in line


def test_gnss_rate_1e4_for_1e4_s_is_refused(capsys, tmp_path):
    line = refused(capsys, tmp_path, SAMPLED, "--set", "gnss.rate=1e4",
                   "--set", "simulation.t_final=1e4")
    assert "gnss.rate: sensor samples, simulation.t_final * rate = 1e+08; the cap is 1e6" in line


def test_controller_rate_1e4_for_1e6_s_is_refused(capsys, tmp_path):
    line = refused(capsys, tmp_path, SAMPLED, "--set", "controller.rate=1e4",
                   "--set", "simulation.t_final=1e6", "--set", "simulation.output_dt=1")
    assert "controller.rate: controller ticks, simulation.t_final * rate = 1e+10; the cap " \
        "is 1e6" in line


def test_sea_state_work_over_the_cap_names_waves(capsys, tmp_path):
    # 9e4 s at 10 Hz: 9e5 ticks (under the cap) + 1.8e6 sensor samples, x 300 components.
    line = refused(capsys, tmp_path, SAMPLED, "--set", "simulation.t_final=9e4")
    assert "waves.hs: sea-state evaluations, 300 components x 2.7e+06 ticks and sensor " \
        "samples = 8.1e+08; the cap is 5e8" in line
    # Without waves and gusts the same horizon is within every cap (checked, not run).
    sc = load_scenario(SAMPLED, {"simulation.t_final": 9e4, "waves.hs": 0.0,
                                 "wind.gusts": False})
    assert sc.options.t_final == 9e4


def test_caps_are_checked_before_allocating():
    tracemalloc.start()
    try:
        with pytest.raises(ScenarioError, match="controller.rate"):
            load_scenario(SAMPLED, {"controller.rate": 1e4, "simulation.t_final": 1e6,
                                    "simulation.output_dt": 1.0})
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50e6


# --- fast engine tolerance -----------------------------------------------------------


def test_atol_1e_300_on_the_fast_engine_is_refused(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set", 'simulation.engine="fast"',
                   "--set", "simulation.atol=1e-300")
    assert "simulation.atol: expected a number >= 1e-20 and <= 1 (finite), got 1e-300" in line


def test_atol_at_its_bound_runs_on_the_reference_engine():
    sc = load_scenario("paper-fig1", {"simulation.atol": 1e-20, "simulation.t_final": 0.2,
                                      "simulation.engine": "reference"})
    assert simulate(sc).status.value == "ok"


def test_atol_at_its_bound_runs_on_the_fast_engine():
    from shiptrack.sim.compiled.policy import compiled

    if not compiled():
        pytest.skip("the compiled kernels are not in numba's cache (compiling takes 12-40 s)")
    sc = load_scenario("paper-fig1", {"simulation.atol": 1e-20, "simulation.rtol": 1e-14,
                                      "simulation.t_final": 0.5, "simulation.engine": "fast"})
    result = simulate(sc)
    assert result.stats["method"] == "radau5-compiled"
    assert result.status.value == "ok"


# --- model error ---------------------------------------------------------------------


def test_d_scale_1e308_names_the_key_and_range(capsys, tmp_path):
    line = refused(capsys, tmp_path, SAMPLED, "--set", "model_error.d_scale=1e308")
    assert ("model_error.d_scale: expected a number or a list of 3 numbers >= 0.001 and "
            "<= 1000 (finite), got 1e+308") in line


def test_a_scaled_plant_that_overflows_names_the_scale():
    """A damping that would overflow when scaled is now implausible before it is scaled
    (issue 17: D entries at most 1e15), so the error names vessel.d; a plausible damping
    scaled past the plausible damping rate names the scale."""
    with pytest.raises(ScenarioError, match=r"^vessel\.d: a damping entry of 1e\+306"):
        load_scenario(SAMPLED, {"vessel.d": [1e306, 1e306, 1e306],
                                "model_error.d_scale": 1e3})
    with pytest.raises(ScenarioError, match=r"^model_error\.d_scale: the damping rate"):
        load_scenario(SAMPLED, {"vessel.d": [1e8, 1.0, 1.0], "model_error.d_scale": 1e3})


# --- the caps are documented ---------------------------------------------------------


def test_every_cap_is_documented_in_a_limits_section():
    text = (DOCS / "scenarios.md").read_text()
    assert "\n## Limits\n" in text
    assert limits_markdown() in text, "regenerate: shiptrack.io.schema.limits_markdown()"
    names = {what for what, *_ in LIMITS}
    assert {"output samples", "disturbance segments", "controller ticks", "sensor samples",
            "sea-state work", "forced steps", "file size", "nesting"} <= names
    assert "monte_carlo(base, n)` takes 1 <= n <= 1e5" in text
    assert MAX_RUNS == 100_000


# --- the Python API ------------------------------------------------------------------


def test_load_scenario_none_is_a_type_error_naming_source():
    with pytest.raises(TypeError, match=r"^source must be a built-in scenario name"):
        load_scenario(None)  # type: ignore[arg-type]


@pytest.mark.parametrize("overrides", [{1: 2}, "controller.k2=-10", 5])
def test_bad_overrides_are_a_type_error_naming_overrides(overrides):
    with pytest.raises(TypeError, match=r"^overrides"):
        load_scenario("paper-fig1", overrides)


def test_scenario_from_dict_checks_its_argument():
    with pytest.raises(TypeError, match=r"^flat must be a dict"):
        scenario_from_dict(None)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"^flat: keys must be"):
        scenario_from_dict({("controller", "k2"): 1.0})  # type: ignore[dict-item]


def test_simulate_none_is_a_type_error():
    with pytest.raises(TypeError, match=r"^simulate needs a Scenario .* got NoneType$"):
        simulate(None)
    with pytest.raises(TypeError, match=r"without .*options"):
        simulate(object())


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"t_final": True}, "t_final"), ({"rtol": 5}, "rtol"), ({"output_dt": 1e-300}, "output_dt"),
    ({"atol": 1e-300}, "atol"), ({"t_final": 2e6}, "t_final"), ({"max_step": 1e-300}, "max_step"),
    ({"atol": "1e-8"}, "atol"), ({"method": None}, "method"),
])
def test_simulation_options_refuse_what_the_scenario_layer_refuses(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}: "):
        SimulationOptions(**kwargs)


def test_simulation_options_accept_numpy_scalars():
    opts = SimulationOptions(t_final=np.float32(5.0), rtol=np.float64(1e-6), atol=np.int64(1))
    assert type(opts.t_final) is float and opts.t_final == 5.0 and opts.atol == 1.0


def test_numpy_scalars_tuples_and_arrays_are_values():
    sc = scenario_from_dict({
        "controller.k2": np.float32(-10.0), "disturbance.seed": np.int64(3),
        "disturbance.magnitude": np.array([1.0, 2.0, 3.0]), "initial.eta": (1, 2, 0.5),
        "initial.nu": np.zeros(3), "vessel.m": np.diag([120e3, 177.9e3, 636e5]),
        "simulation.t_final": np.int32(5),
    })
    cfg = sc.config
    assert cfg["controller.k2"] == -10.0 and type(cfg["controller.k2"]) is float
    assert cfg["disturbance.seed"] == 3 and type(cfg["disturbance.seed"]) is int
    assert cfg["initial.eta"] == [1.0, 2.0, 0.5]
    assert cfg["disturbance.magnitude"] == [1.0, 2.0, 3.0]
    assert cfg["vessel.m"] == [120e3, 177.9e3, 636e5]
    assert sc.options.t_final == 5.0
    sampled = scenario_from_dict({"simulation.loop": "sampled", "wind.gusts": np.bool_(False),
                                  "controller.rate": np.float32(20.0)})
    assert sampled.config["wind.gusts"] is False
    assert sampled.config["controller.rate"] == 20.0
    sc2 = load_scenario("paper-fig1", {"initial.eta": np.array([0.0, 1.0, 0.1])})
    np.testing.assert_array_equal(sc2.eta0, [0.0, 1.0, 0.1])


def test_a_too_large_array_is_refused_with_a_short_message():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({"initial.eta": np.zeros(10**6)})
    assert str(info.value) == ("initial.eta: expected a list of 3 numbers of magnitude <= "
                               "[1e+07, 1e+07, 1000] (finite), in m, m, rad, got an array of "
                               "shape (1000000,)")


def test_random_held_force_refuses_too_many_segments_before_allocating():
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"gives 1e\+09 segments; the cap is 1e6"):
            RandomHeldForce([1.0, 1.0, 1.0], hold=1e-9).segments(1.0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1e6
    assert len(RandomHeldForce(1.0, 1.0).segments(MAX_SEGMENTS)[1]) == MAX_SEGMENTS


def test_random_held_force_checks_its_arguments():
    with pytest.raises(TypeError, match="^hold must be a number"):
        RandomHeldForce(1.0, hold="0.1")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^seed must be an integer >= 0"):
        RandomHeldForce(1.0, hold=0.1, seed=-1)
    with pytest.raises(ValueError, match="^t_final must be a finite time"):
        RandomHeldForce(1.0, hold=0.1).segments(float("inf"))
    assert RandomHeldForce(1.0, 0.1, seed=np.uint32(4)).seed == 4


def test_monte_carlo_refuses_a_huge_n_at_once():
    base = load_scenario("paper-fig2", {"simulation.t_final": 1.0})
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"^n = 1e\+12 runs; it must be in \[1, 1e5\]"):
        monte_carlo(base, 10**12)
    assert time.perf_counter() - start < 1.0
    with pytest.raises(TypeError, match="^n must be an integer"):
        monte_carlo(base, 2.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^n = 0 runs"):
        monte_carlo(base, 0)
    with pytest.raises(ValueError, match="^seed must be an integer >= 0"):
        monte_carlo(base, 2, seed=-1)
    assert len(monte_carlo(base, np.int64(2))) == 2


def test_a_long_unknown_key_is_named_shortened(capsys, tmp_path):
    line = refused(capsys, tmp_path, "paper-fig1", "--set", "k" * 10**5 + "=1")
    assert line.startswith("shiptrack: error: kkk")
    assert "...kkk" in line and "k: unknown key" in line
    assert len(line) < 500
    line = refused(capsys, tmp_path, "paper-fig1", "--set", "foo.bar=1")
    assert line.startswith("shiptrack: error: foo.bar: unknown key 'foo.bar'")


def test_a_key_with_control_characters_is_named_on_one_line(capsys, tmp_path):
    """Found by scripts/fuzz_campaign.py: an unknown key holding a newline gave two lines."""
    from shiptrack.cli import main

    path = tmp_path / "s.toml"
    path.write_text('"\\n\\u00d7\\t" = 1\n')
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "\\n" in err


def test_unknown_key_suggests_the_nearest(tmp_path):
    """An unknown key names the nearest valid one (difflib), wherever it is given."""
    from shiptrack.io.schema import did_you_mean
    from shiptrack.studies import sweep

    with pytest.raises(ScenarioError, match=r"unknown key 'controller\.k3' \(did you mean "
                                            r"'controller\.k2'\?\); valid keys in \[controller\]"):
        load_scenario("paper-fig1", {"controller.k3": 1.0})
    with pytest.raises(ScenarioError, match=r"\(did you mean 'gnss\.noise_std'\?\)"):
        load_scenario("realistic-monohull", ["gnss.noise=0.1"])
    path = tmp_path / "s.toml"
    path.write_text('[simulation]\nengin = "fast"\n')
    with pytest.raises(ScenarioError, match=r"\(did you mean 'simulation\.engine'\?\)"):
        load_scenario(path)
    spec = tmp_path / "spec.toml"
    spec.write_text('base = "paper-fig1"\n[grid]\n"controler.k2" = [-1.0, -2.0]\n')
    with pytest.raises(ScenarioError, match=r"unknown scenario key 'controler\.k2' \(did you "
                                            r"mean 'controller\.k2'\?\)"):
        sweep.expand(spec)
    assert did_you_mean("foo.bar") == ""  # nothing near: no guess
