"""Contract checks for every reference trajectory and disturbance (Gymnasium-style)."""

from __future__ import annotations

import numpy as np
import pytest

from shiptrack.model.vessel import Vessel, monohull_32m, monohull_32m_ocr, preset
from shiptrack.world.disturbance import NoDisturbance, RandomHeldForce
from shiptrack.world.reference import Line, Sinusoid, paper_reference

REFERENCES = [
    paper_reference(),
    Sinusoid(amplitude=[3.0, -2.0, 0.4], omega=[0.1, 0.7, 1.3], phase=[0.2, 1.0, -2.0],
             offset=[1.0, 2.0, 0.5]),
    Line(start=[1.0, -2.0, 0.3], velocity=[1.5, -0.5, 0.02]),
]


@pytest.mark.parametrize("ref", REFERENCES, ids=lambda r: type(r).__name__)
def test_reference_derivatives_match_finite_differences(ref):
    """eta_d' and eta_d'' are the derivatives of eta_d (central differences, h = 1e-4)."""
    h = 1e-4
    for t in np.linspace(0.0, 50.0, 37):
        p, v, a = ref.evaluate(t)
        pp, vp, _ = ref.evaluate(t + h)
        pm, vm, _ = ref.evaluate(t - h)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-6)
        assert np.linalg.norm(v) <= ref.max_speed + 1e-12


def test_paper_reference_is_the_printed_one():
    t = np.linspace(0, 30, 11)
    for ti in t:
        p, _, _ = paper_reference().evaluate(ti)
        np.testing.assert_allclose(
            p, [10 * np.sin(0.3 * ti), 10 * np.cos(0.3 * ti), 0.5 * np.sin(0.3 * ti)],
            atol=1e-12,
        )


@pytest.mark.parametrize(
    "kwargs", [{"amplitude": [1, 2], "omega": 1.0}, {"amplitude": 1.0, "omega": np.nan}]
)
def test_sinusoid_rejects_bad_shapes(kwargs):
    with pytest.raises(ValueError, match="must be 3 finite numbers"):
        Sinusoid(**kwargs)


def test_presets_carry_both_readings():
    np.testing.assert_array_equal(monohull_32m().m, [120e3, 177.9e3, 636e5])
    np.testing.assert_array_equal(monohull_32m().d, [215e2, 147e3, 802e4])
    np.testing.assert_array_equal(monohull_32m_ocr().m, [120e3, 1779e3, 636e5])
    np.testing.assert_array_equal(monohull_32m_ocr().d, [215e2, 497e2, 802e4])
    assert "177.9e3" in monohull_32m().source and "1779e3" in monohull_32m_ocr().source
    with pytest.raises(KeyError, match="monohull-32m"):
        preset("nope")


@pytest.mark.parametrize(
    ("M", "D", "match"),
    [
        ([1.0, -2.0, 3.0], [1.0, 1.0, 1.0], "positive definite"),
        ([1.0, 2.0, 3.0], [1.0, 0.0, 1.0], "Property 6"),
        ([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [1.0, 1.0, 1.0], "symmetric"),
        ([1.0, 2.0], [1.0, 1.0, 1.0], "3 diagonal entries"),
        ([1.0, np.inf, 3.0], [1.0, 1.0, 1.0], "finite"),
    ],
)
def test_vessel_validation(M, D, match):
    with pytest.raises(ValueError, match=match):
        Vessel(M=M, D=D)


def test_random_force_statistics_and_hold():
    """Uniform in [-mag, mag] per axis: bounded, mean ~0, variance mag^2/3; piecewise constant."""
    mag = np.array([2e6, 1e6, 3e7])
    dist = RandomHeldForce(mag, hold=0.1, seed=3)
    breaks, forces = dist.segments(2000.0)
    assert forces.shape == (20000, 3)
    np.testing.assert_allclose(np.diff(breaks), 0.1, rtol=1e-9)
    assert np.all(np.abs(forces) <= mag)
    n = forces.shape[0]
    np.testing.assert_allclose(forces.mean(axis=0), 0.0, atol=float(4 * mag.max() / np.sqrt(3 * n)))
    np.testing.assert_allclose(forces.var(axis=0), mag**2 / 3, rtol=0.03)
    assert dist.bound == pytest.approx(np.linalg.norm(mag))


def test_random_force_is_seeded_and_prefix_stable():
    a = RandomHeldForce([1.0, 1.0, 1.0], 0.5, seed=11)
    _, short = a.segments(10.0)
    _, long = a.segments(60.0)
    np.testing.assert_array_equal(short, long[: short.shape[0]])
    _, other = RandomHeldForce([1.0, 1.0, 1.0], 0.5, seed=12).segments(10.0)
    assert not np.array_equal(short, other)


def test_last_segment_ends_at_t_final():
    breaks, forces = RandomHeldForce(1.0, 0.3, seed=0).segments(1.0)
    np.testing.assert_allclose(breaks, [0.0, 0.3, 0.6, 0.9, 1.0])
    assert forces.shape == (4, 3)
    b0, f0 = NoDisturbance().segments(5.0)
    np.testing.assert_array_equal(b0, [0.0, 5.0])
    np.testing.assert_array_equal(f0, np.zeros((1, 3)))


@pytest.mark.parametrize(("mag", "hold"), [([-1.0, 0, 0], 0.1), (1.0, 0.0), (1.0, np.nan)])
def test_random_force_validation(mag, hold):
    with pytest.raises(ValueError):
        RandomHeldForce(mag, hold)


def test_shipped_components_satisfy_the_interfaces():
    """Every shipped implementation conforms to its role's protocol (blocks.py)."""
    from shiptrack import blocks as interfaces
    from shiptrack import load_scenario

    sc = load_scenario("realistic-cybership2")
    assert isinstance(sc.sampled.controller, interfaces.DiscreteController)
    for ref in REFERENCES:
        assert isinstance(ref, interfaces.ReferenceTrajectory)
    assert isinstance(RandomHeldForce(1.0, 0.1), interfaces.PiecewiseDisturbance)
    assert isinstance(NoDisturbance(), interfaces.PiecewiseDisturbance)
    assert not isinstance(object(), interfaces.DiscreteController)


def test_evaluate_many_equals_evaluate_and_respects_a_subclass():
    import numpy as np

    from shiptrack.world.reference import Line, Sinusoid, paper_reference

    class Shifted(Sinusoid):
        def evaluate(self, t):
            eta_d, v, a = super().evaluate(t)
            return eta_d + 1.0, v, a

    t = np.linspace(0.0, 37.0, 41)
    refs = (paper_reference(), Line([1.0, 2.0, 0.3], [0.5, -1.0, 0.01]),
            Shifted(amplitude=[1, 2, 0.5], omega=0.3))
    for ref in refs:
        many = ref.evaluate_many(t)
        for i, ti in enumerate(t):
            one = ref.evaluate(float(ti))
            for k in range(3):
                np.testing.assert_allclose(many[k][i], one[k], rtol=1e-15, atol=1e-15)
