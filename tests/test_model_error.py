"""Model error: deterministic scaling and seeded random perturbation of the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.control.controller import AtanTracking
from shiptrack.control.sampled import SampledController
from shiptrack.model.model_error import random_plant, scale_plant
from shiptrack.model.plant import Plant
from shiptrack.model.vessel import monohull_32m
from shiptrack.sim.sampled_loop import LoopOptions, simulate_sampled
from shiptrack.world import vessel_library as lib
from shiptrack.world.reference import paper_reference


def test_scale_plant_per_entry_and_diagonal_factors():
    v = monohull_32m()
    p = scale_plant(v, M_scale=1.2, D_scale=[0.5, 1.0, 2.0])
    np.testing.assert_allclose(p.M, 1.2 * v.M)
    np.testing.assert_allclose(np.diag(p.D), np.diag(v.D) * [0.5, 1.0, 2.0])
    cs2 = lib.load("cybership2").plant()
    q = scale_plant(cs2, M_scale=[1.1, 0.9, 1.3])
    S = np.diag(np.sqrt([1.1, 0.9, 1.3]))
    np.testing.assert_allclose(q.M, S @ cs2.M @ S, rtol=1e-14)  # symmetric, m_ii scaled by f_i
    np.testing.assert_allclose(q.D_abs, cs2.D_abs)
    with pytest.raises(ValueError, match="symmetric"):
        scale_plant(v, M_scale=[[1, 2, 1], [1, 1, 1], [1, 1, 1]])
    # coupling the nominal model lacks
    add = np.zeros((3, 3))
    add[1, 2] = add[2, 1] = 5e4
    r = scale_plant(v, M_add=add)
    assert r.M[1, 2] == 5e4 and not np.allclose(r.M, v.M)


def test_random_plant_is_seeded_keeps_structure_and_symmetry():
    cs2 = lib.load("cybership2").plant()
    a, b, c = (random_plant(cs2, 0.2, s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.M, b.M)
    assert not np.array_equal(a.M, c.M)
    np.testing.assert_allclose(a.M, a.M.T, rtol=1e-15)
    np.testing.assert_array_equal(a.M == 0, cs2.M == 0)  # zeros stay zero
    np.testing.assert_array_equal(a.D_abs == 0, cs2.D_abs == 0)
    assert np.all(np.sign(a.D) == np.sign(cs2.D))  # lognormal factors never flip signs


@pytest.mark.parametrize("dist", ["lognormal", "uniform", "normal"])
def test_random_factors_have_the_requested_spread(dist):
    v = monohull_32m()
    f = np.array([random_plant(v, 0.2, s, distribution=dist).M[0, 0] / v.M[0, 0]
                  for s in range(2000)])
    x = np.log(f) if dist == "lognormal" else f - 1
    n = f.size
    assert abs(x.mean()) < 4.5 * 0.2 / math.sqrt(n)
    assert x.std(ddof=1) == pytest.approx(0.2, rel=4.5 * math.sqrt(0.5 / n) + 0.02)
    if dist == "uniform":
        a = math.sqrt(3) * 0.2
        assert f.min() >= 1 - a and f.max() <= 1 + a


def test_random_plant_validation():
    v = monohull_32m()
    with pytest.raises(ValueError, match="distribution"):
        random_plant(v, 0.1, 0, distribution="cauchy")
    with pytest.raises(ValueError, match="rel_std"):
        random_plant(v, 1.5, 0)
    with pytest.raises(ValueError, match="seed"):
        random_plant(v, 0.1, -1)
    with pytest.raises(ValueError, match="1/sqrt"):
        random_plant(v, 0.7, 0, distribution="uniform")


def test_model_error_is_rejected_better_at_higher_gain():
    """Nominal controller, plant with M x 1.3 and D x 0.7: bounded error that shrinks with |k2|."""
    v = monohull_32m()
    plant = scale_plant(v, M_scale=1.3, D_scale=0.7)
    opts = LoopOptions(t_final=40.0)
    rms = {}
    for k2 in (-1e4, -3e6):
        c = SampledController(AtanTracking(v, k2), paper_reference(), 0.1)
        r = simulate_sampled(c, plant, [5, 5, 0.5], [0, 0, 0], options=opts)
        assert r.success and r.stats["plant"] != r.stats["nominal"]
        rms[k2] = np.max(r.rms_error(25.0)[:2])
    exact = simulate_sampled(c, v, [5, 5, 0.5], [0, 0, 0], options=opts)
    assert np.max(exact.rms_error(25.0)[:2]) < rms[-3e6] < 0.1
    assert rms[-3e6] < 0.5 * rms[-1e4]
    assert isinstance(plant, Plant)
