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
