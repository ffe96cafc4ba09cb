"""The observers' bandwidth rule tied to the measurement noise, and the wave filter's
default in waves (issue 18, item 3; ``docs/baselines.md``).

The rule (:func:`shiptrack.control.tuning.observer_bandwidth`) claims to be the
natural frequency of the steady-state Kalman filter of a double integrator; here that
filter is computed independently from the continuous algebraic Riccati equation
(:func:`scipy.linalg.solve_continuous_are`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from shiptrack.control import tuning
from shiptrack.control.observers import PassiveGainError, passive_gains, passive_least_bandwidth
from shiptrack.io.scenario import load_scenario
from shiptrack.world import vessel_library

DOC = Path(__file__).resolve().parents[1] / "docs" / "baselines.md"


def _kalman_natural_frequency(a: float, sigma: float, h: float) -> tuple[float, float]:
    """``(omega_n, zeta)`` of the steady-state Kalman filter of ``p'' = w``, ``y = p + v``:
    ``w`` of density ``a^2 h`` (std ``a`` held over a period ``h``), ``v`` of density
    ``sigma^2 h``."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    C = np.array([[1.0, 0.0]])
    Q = np.diag([0.0, a * a * h])
    R = np.array([[sigma * sigma * h]])
    P = solve_continuous_are(A.T, C.T, Q, R)  # the filter's Riccati equation (duality)
    L = P @ C.T / R[0, 0]
    poly = np.poly(A - L @ C)  # s^2 + 2 zeta w s + w^2
    w = math.sqrt(poly[2])
    return w, poly[1] / (2 * w)


@pytest.mark.parametrize("a, sigma, h", [(0.2, 0.5, 0.1), (0.03, 0.5, 0.1),
                                         (1e-3, 0.0087, 0.05), (0.05, 0.007, 0.2)])
def test_the_rule_is_the_kalman_filters_natural_frequency(a, sigma, h):
    w, zeta = _kalman_natural_frequency(a, sigma, h)
    assert zeta == pytest.approx(1 / math.sqrt(2), rel=1e-6)
    omega_b = np.full(3, w / 3.0)  # the clip [1, 5] x omega_b leaves w inside
    got = tuning.observer_bandwidth(omega_b, [sigma] * 3, [a] * 3)
    assert np.allclose(got, w, rtol=1e-6)


def test_the_rule_clips_to_once_and_five_times_the_controllers():
    wb = np.array([0.1, 0.2, 0.3])
    # Noise-free sensors (or no noise given): five times.
    assert np.allclose(tuning.observer_bandwidth(wb, [0.0, 0.0, 0.0], [1.0] * 3), 5 * wb)
    assert np.allclose(tuning.observer_bandwidth(wb), 5 * wb)
    # Huge noise: no slower than the controller; a small one: at most five times.
    assert np.allclose(tuning.observer_bandwidth(wb, [1e6] * 3, [1e-3] * 3), wb)
    assert np.allclose(tuning.observer_bandwidth(wb, [1e-9] * 3, [1.0] * 3), 5 * wb)
    # No thruster limit: the unknown acceleration is unbounded, the upper clip.
    vessel = vessel_library.load("monohull-32m").vessel()
    a = tuning.unknown_acceleration(vessel, None)
    assert np.all(np.isinf(a))
    assert np.allclose(tuning.observer_bandwidth(wb, [0.5] * 3, a), 5 * wb)
    with pytest.raises(ValueError, match="noise_std"):
        tuning.observer_bandwidth(wb, [-1.0] * 3, [1.0] * 3)


def test_unknown_acceleration_is_a_tenth_of_the_authority():
    vessel = vessel_library.load("monohull-32m").vessel()
    lim = np.array([250e3, 50e3, 6.4e5])
    got = tuning.unknown_acceleration(vessel, lim)
    assert np.allclose(got, tuning.UNKNOWN_ACCEL_FRACTION * lim / np.diag(vessel.M))


@pytest.mark.parametrize("wave", [None, 2 * np.pi / 6.0])
def test_passive_least_bandwidth_is_the_gain_designs_threshold(wave):
    """At 1.001 x the returned threshold (margin 1) the gain design accepts every axis;
    at 0.99 x on one axis it refuses that axis."""
    for name in vessel_library.available():
        vessel = vessel_library.load(name).vessel()
        w0 = passive_least_bandwidth(vessel, 1.0, 1000.0, wave_frequency=wave, margin=1.0)
        passive_gains(vessel, w0 * 1.001, 1.0, 1000.0, wave_frequency=wave)
        for axis in range(3):
            w = w0 * 1.5
            w[axis] = w0[axis] * 0.99
            with pytest.raises(PassiveGainError) as err:
                passive_gains(vessel, w, 1.0, 1000.0, wave_frequency=wave)
            assert err.value.axis == axis, name


def test_realistic_monohull_rule_numbers_stated_in_the_doc():
    """docs/baselines.md: the sway axis of the passive observer 0.237 -> 0.290 rad/s."""
    sc = load_scenario("realistic-monohull", {"controller.type": "pd",
                                              "observer.type": "passive",
                                              "controller.tuning": "bandwidth"})
    cfg = sc.config
    noise_rule = tuning.observer_bandwidth(
        cfg["controller.bandwidth"], [0.5, 0.5, 0.00872665],
        tuning.unknown_acceleration(sc.vessel, cfg["actuators.limit"]))
    ekf = load_scenario("realistic-monohull", {"controller.type": "pd", "observer.type": "ekf",
                                               "controller.tuning": "bandwidth"}).config
    assert np.allclose(ekf["observer.bandwidth"], noise_rule)
    assert f"{noise_rule[1]:.3f}" == "0.237"
    assert f"{cfg['observer.bandwidth'][1]:.3f}" == "0.290"
    assert noise_rule[1] < cfg["observer.bandwidth"][1]
    text = " ".join(DOC.read_text().split())
    assert "0.237 -> 0.290 rad/s" in text


@pytest.mark.parametrize("scenario, observer, over, expected", [
    ("realistic-monohull", "passive", {}, True),
    ("realistic-monohull", "passive", {"waves.hs": 0.0}, False),
    ("realistic-monohull", "passive", {"observer.wave_filter": False}, False),
    ("realistic-monohull", "ekf", {}, False),
    ("realistic-cybership2", "passive", {}, True),
])
def test_the_wave_filter_is_on_by_default_in_waves(scenario, observer, over, expected):
    sc = load_scenario(scenario, {"controller.type": "pd", "observer.type": observer, **over})
    assert sc.config["observer.wave_filter"] is expected
    if observer == "passive":
        assert sc.sampled.observer.wave_filter is expected
