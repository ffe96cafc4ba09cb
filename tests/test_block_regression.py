"""Regression: built-in controllers and observers are unchanged by the move of their
compiled forms to one mechanism (issue 19).

``tests/data/block_regression.npz`` was written by ``scripts/make_block_regression.py``
at the commit it records, before the compiled sampled loop took its controller and
observer kernels from the blocks' compiled forms (the integer type switch of
``sampled_kernels.run_one``).  Each case is a ``shiptrack compare`` controller on a
copy of ``realistic-monohull`` or ``realistic-cybership2`` (``tests/data/blocks19-*.toml``,
so later edits of the built-in scenarios do not move it), 60 s, every tenth tick kept.

The EKF's prediction took ten substeps per period when the data was made; since
issue 22 it takes :func:`shiptrack.control.observers.ekf_substeps` (one on these
scenarios, ``tests/test_ekf_discretisation.py``).  The EKF cases therefore rerun with
``n_sub = N_SUB`` (10), the discretisation they were stored with: the same code on
both loops (the compiled EKF's structured products included) must still give the
stored runs.

Tolerances (tests/TOLERANCES.md): the readable loop must reproduce its stored
positions within 1e-9 m, the bound of ``tests/test_sampled_regression.py`` (these runs
are not chaotic; positions are well-conditioned in the rounding); the compiled loop
within 1e-7 m of its own stored positions, the bound the issue sets for a rebuilt
compiled loop (its kernels may be ordered differently; the loop repeats bit for bit on
one machine, so on the machine that made the data the gap is 0).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from shiptrack import load_scenario, simulate
from shiptrack.control.observers import N_SUB, ExtendedKalmanFilter

DATA = Path(__file__).parent / "data" / "block_regression.npz"
STORED = np.load(DATA, allow_pickle=False)
META = json.loads(str(STORED["meta"]))
_SPEC = importlib.util.spec_from_file_location(
    "make_block_regression", Path(__file__).parents[1] / "scripts" / "make_block_regression.py")
MAKE = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(MAKE)

READABLE = sorted(c for c in META["cases"] if c.endswith("/readable"))
COMPILED = sorted(c for c in META["cases"] if c.endswith("/compiled"))


def test_the_data_was_made_before_the_move():
    # Regenerated on main after the fair-comparison observer defaults (issue 18), before
    # the move: the engine of 9644a8d is the monolithic one.
    assert META["commit"][:7] == "9644a8d"
    assert len(READABLE) == len(COMPILED) >= 12
    observers = {MAKE.CONTROLLERS[c["controller"]].get("observer.type")
                 for c in META["cases"].values()}
    assert {"passive", "ekf", "high-gain", None} <= observers


def _as_stored(sc):
    """``sc`` with its EKF on the ten substeps the data was stored with (issue 22)."""
    observer = sc.sampled.observer
    if not isinstance(observer, ExtendedKalmanFilter):
        return sc
    assert observer.n_sub == 1  # the default on these scenarios since issue 22
    sampled = dataclasses.replace(sc.sampled,
                                  observer=dataclasses.replace(observer, n_sub=N_SUB))
    return dataclasses.replace(sc, sampled=sampled)


def _check(case: str, tol: float) -> float:
    """Rerun ``case`` and check it against the stored run; its largest position gap (m)."""
    info = META["cases"][case]
    res = simulate(_as_stored(load_scenario(MAKE.scenario_file(info["scenario"]),
                                            MAKE.overrides(info["controller"],
                                                           info["engine"]))))
    assert res.stats["engine"] == ("compiled" if info["engine"] == "fast" else "readable")
    assert res.status.value == info["status"]
    assert res.t.size == info["n_ticks"]
    idx = MAKE.keep(res.t.size)
    np.testing.assert_array_equal(res.t[idx], STORED[f"{case}/t"])
    gap = np.abs(res.eta[idx, :2] - STORED[f"{case}/eta"][:, :2]).max()
    assert gap <= tol, f"{case}: position gap {gap:.3g} m > {tol:g} m"
    np.testing.assert_allclose(res.eta[idx, 2], STORED[f"{case}/eta"][:, 2], rtol=0, atol=tol)
    np.testing.assert_allclose(res.nu[idx], STORED[f"{case}/nu"], rtol=0, atol=10 * tol)
    scale = np.maximum(np.abs(STORED[f"{case}/tau_command"]).max(axis=0), 1.0)
    np.testing.assert_allclose(res.tau_command[idx] / scale,
                               STORED[f"{case}/tau_command"] / scale, rtol=0, atol=1e3 * tol)
    return float(gap)


@pytest.mark.parametrize("case", COMPILED)
def test_compiled_loop_reproduces_stored_runs(case):
    assert _check(case, 1e-7) <= 1e-7


@pytest.mark.slow
@pytest.mark.parametrize("case", READABLE)
def test_readable_loop_reproduces_stored_runs(case):
    assert _check(case, 1e-9) <= 1e-9
