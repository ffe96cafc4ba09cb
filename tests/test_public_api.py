"""The public names of issue 8 import from shiptrack; shiptrack.fast stays an alias."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import shiptrack

NAMES = ("simulate", "load_scenario", "simulate_sampled", "LoopOptions", "SampledResult",
         "paper_reference", "vessel_library", "simulate_batch", "monte_carlo",
         "SimulationResult", "BatchResult", "SampledBatchResult", "Status", "Controller",
         "Observer", "Estimate", "Measurement", "derive_seeds")


@pytest.mark.parametrize("name", NAMES)
def test_name_imports_from_shiptrack(name):
    assert name in shiptrack.__all__
    assert getattr(shiptrack, name) is not None


def test_every_name_in_all_resolves():
    missing = [name for name in shiptrack.__all__ if getattr(shiptrack, name, None) is None]
    assert missing == []
    assert len(set(shiptrack.__all__)) == len(shiptrack.__all__)  # no name listed twice
    # Each is shiptrack's own object (defined in, or a module of, the package).
    foreign = [n for n in shiptrack.__all__
               if not (getattr(getattr(shiptrack, n), "__module__", None) or
                       getattr(getattr(shiptrack, n), "__name__", "")).startswith("shiptrack")]
    assert foreign == []


def test_the_fast_alias_gives_the_same_module_objects():
    import shiptrack.fast.kernels as alias_kernels

    import shiptrack.fast
    from shiptrack.fast import simulate_batch
    from shiptrack.sim.compiled import batch, kernels

    assert alias_kernels is kernels
    # The alias leaves the module its own spec (the compile marker reads its origin).
    assert kernels.__spec__.name == "shiptrack.sim.compiled.kernels"
    assert kernels.__spec__.origin.endswith("kernels.py")
    assert simulate_batch is batch.simulate_batch
    assert importlib.import_module("shiptrack.fast.policy") is importlib.import_module(
        "shiptrack.sim.compiled.policy")
    assert shiptrack.fast.simulate_auto is importlib.import_module(
        "shiptrack.sim.engine").simulate_auto


def test_importing_shiptrack_does_not_import_numba():
    code = ("import sys, shiptrack; shiptrack.load_scenario('paper-fig1'); "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_scenario_repr_is_short_and_html_shows_only_this_loops_keys():
    """issue 23: repr(scenario) was the dataclass' fields, up to 6,340 characters."""
    import re

    sampled = shiptrack.load_scenario("realistic-monohull", {"simulation.max_step": 0.5,
                                                             "gnss.noise_std": 0.25})
    text = repr(sampled)
    assert len(text) < 300 and "\n" not in text
    assert text.startswith("Scenario('realistic-monohull', vessel='monohull-32m', ")
    assert "loop='sampled at 10 Hz (DOP853 between ticks)'" in text
    assert "t_final=200 s" in text and "engine='auto'" in text
    assert "BDF" not in text and "filter_form" not in text and "config" not in text
    html = sampled._repr_html_()
    keys = re.findall(r"<code>([^<]+)</code>", html)
    assert "gnss.noise_std" in keys and "actuators.limit" in keys
    assert "simulation.max_step" not in keys and "simulation.filter_form" not in keys
    assert "BDF" not in html and "rtol" not in html.split("<details>")[0]
    assert "controller.rate" not in keys  # at its default (10 Hz): not listed
    continuous = shiptrack.load_scenario("paper-fig1", {"simulation.max_step": 0.5})
    text = repr(continuous)
    assert "loop='continuous (BDF, rtol 1e-08)'" in text and len(text) < 300
    keys = re.findall(r"<code>([^<]+)</code>", continuous._repr_html_())
    assert "simulation.max_step" in keys and "vessel.preset" in keys
    assert not [k for k in keys if shiptrack.io.schema.KEYS[k].sampled]
    bare = shiptrack.Scenario(vessel=continuous.vessel, reference=continuous.reference,
                              controller=continuous.controller, eta0=[0, 0, 0], nu0=[0, 0, 0])
    assert repr(bare).startswith("Scenario('unnamed', vessel='monohull-32m-ocr'")
    assert "0 keys set away" in bare._repr_html_()
