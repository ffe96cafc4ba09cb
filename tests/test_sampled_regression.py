"""Regression: the sampled loop reproduces the outputs stored before it was rebuilt (issue 8).

``tests/data/sampled_regression.npz`` was written by
``scripts/make_sampled_regression.py`` at the commit it records, with the
readable loop of that commit.  Every engine that runs sampled scenarios must
reproduce it: positions within 1e-9 m for the readable loop.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shiptrack import load_scenario, simulate

DATA = Path(__file__).parent / "data" / "sampled_regression.npz"
STORED = np.load(DATA, allow_pickle=False)
META = json.loads(str(STORED["meta"]))


def test_the_data_was_made_before_the_rebuild():
    # The commit the data was made at predates the block rebuild of the loop.
    assert META["commit"].startswith("cc3101f")
    assert len(META["cases"]) >= 8


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(META["cases"]))
def test_readable_loop_reproduces_stored_outputs(name):
    case = META["cases"][name]
    overrides = case["overrides"] + ['simulation.engine="reference"']
    res = simulate(load_scenario(case["base"], overrides))
    assert res.status.value == case["status"]
    assert res.message == case["message"]
    t = STORED[f"{name}/t"]
    assert res.t.shape == t.shape
    np.testing.assert_array_equal(res.t, t)
    np.testing.assert_allclose(res.eta[:, :2], STORED[f"{name}/eta"][:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.eta[:, 2], STORED[f"{name}/eta"][:, 2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.nu, STORED[f"{name}/nu"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.theta, STORED[f"{name}/theta"], rtol=0, atol=1e-8)
    scale = np.maximum(np.abs(STORED[f"{name}/tau_command"]).max(axis=0), 1.0)
    np.testing.assert_allclose(res.tau_command / scale, STORED[f"{name}/tau_command"] / scale,
                               rtol=0, atol=1e-8)
    np.testing.assert_array_equal(res.saturated, STORED[f"{name}/saturated"])
    np.testing.assert_array_equal(np.isnan(res.position_measured),
                                  np.isnan(STORED[f"{name}/position_measured"]))
