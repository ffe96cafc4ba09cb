"""Sensors: sample statistics match their settings (statistical bounds), timing, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.control.controller import AtanTracking
from shiptrack.control.sampled import SampledController
from shiptrack.model.vessel import monohull_32m
from shiptrack.sim.sampled_loop import LoopOptions, simulate_sampled
from shiptrack.world.reference import Line
from shiptrack.world.sensors import Compass, Gnss, SensorSuite, YawRateGyro, dropout_mask

N_SIGMA = 4.5  # two-sided bounds: a false failure has probability ~7e-6 per check


def test_rate_and_sample_times():
    s = Gnss(rate=5.0)
    r = s.realise(10.0)
    assert r.times.size == 51
    np.testing.assert_allclose(np.diff(r.times), 0.2, rtol=1e-13)
    assert r.times[0] == 0.0 and r.times[-1] == pytest.approx(10.0)
    # measured rate over a long run
    r = Compass(rate=12.5).realise(400.0)
    assert (r.times.size - 1) / (r.times[-1] - r.times[0]) == pytest.approx(12.5, rel=1e-12)


def test_gnss_noise_mean_and_variance_match_settings():
    s = Gnss(rate=10.0, noise_std=0.5, bias=[1.0, -2.0], seed=11)
    r = s.realise(3000.0)  # 30001 samples
    n = r.times.size
    y = np.array([s.read(r, k, [100.0, 200.0]) for k in range(n)])
    err = y - [100.0, 200.0]
    mean_bound = N_SIGMA * 0.5 / math.sqrt(n)
    np.testing.assert_array_less(np.abs(err.mean(0) - [1.0, -2.0]), mean_bound)
    var = err.var(0, ddof=1)
    var_bound = N_SIGMA * math.sqrt(2.0 / (n - 1)) * 0.25
    np.testing.assert_array_less(np.abs(var - 0.25), var_bound)
    # the axes are independent
    assert abs(np.corrcoef(err.T)[0, 1]) < N_SIGMA / math.sqrt(n)


def test_random_walk_increments_have_variance_sigma2_dt():
    s = Gnss(rate=4.0, random_walk=0.02, seed=5)  # m/sqrt(s)
    r = s.realise(20000.0)
    inc = np.diff(r.bias, axis=0)
    n = inc.shape[0]
    expected = 0.02**2 * 0.25
    np.testing.assert_array_less(np.abs(inc.var(0, ddof=1) - expected),
                                 N_SIGMA * math.sqrt(2.0 / (n - 1)) * expected)
    np.testing.assert_array_equal(r.bias[0], 0.0)  # W(0) = 0
    np.testing.assert_array_equal(r.noise, 0.0)


def test_compass_wraps_and_its_noise_is_unbiased_on_the_circle():
    s = Compass(rate=10.0, noise_std=math.radians(0.5), bias=0.01, seed=2)
    r = s.realise(2000.0)
    truth = math.pi - 0.002  # readings cross the branch cut
    y = np.array([s.read(r, k, [truth])[0] for k in range(r.times.size)])
    assert np.all((y >= -math.pi) & (y < math.pi))
    assert np.any(y < 0) and np.any(y > 0)
    err = np.angle(np.exp(1j * (y - truth)))
    n = y.size
    assert abs(err.mean() - 0.01) < N_SIGMA * math.radians(0.5) / math.sqrt(n)
    assert abs(err.std(ddof=1) / math.radians(0.5) - 1) < N_SIGMA * math.sqrt(0.5 / n)


@pytest.mark.parametrize("p", [0.05, 0.3])
def test_independent_dropout_fraction_matches(p):
    r = Gnss(rate=10.0, dropout=p, seed=9).realise(4000.0)
    n = r.valid.size
    frac = 1 - r.valid.mean()
    assert abs(frac - p) < N_SIGMA * math.sqrt(p * (1 - p) / n)


def test_bursty_dropouts_have_the_set_fraction_and_mean_burst_length():
    p, L = 0.2, 8.0
    kept = dropout_mask(200_000, p, L, np.random.default_rng(4))
    n = kept.size
    lam = 1 - 1 / L - p / ((1 - p) * L)  # second eigenvalue of the two-state chain
    sd = math.sqrt(p * (1 - p) / n * (1 + lam) / (1 - lam))
    assert abs((1 - kept.mean()) - p) < N_SIGMA * sd
    drops = ~kept
    starts = np.flatnonzero(drops[1:] & ~drops[:-1])
    ends = np.flatnonzero(~drops[1:] & drops[:-1])
    m = min(starts.size, ends.size)
    lengths = ends[-m:] - starts[:m] if ends[0] > starts[0] else ends[1:m] - starts[: m - 1]
    # burst lengths are geometric with mean L and sd sqrt(L (L - 1))
    assert abs(lengths.mean() - L) < N_SIGMA * math.sqrt(L * (L - 1) / lengths.size)


def test_latency_delays_availability():
    s = Gnss(rate=10.0, latency=0.25)
    r = s.realise(5.0)
    np.testing.assert_allclose(r.available, r.times + 0.25)
    assert r.latest(0.2) is None
    assert r.latest(0.25) == 0
    assert r.latest(1.0) == 7  # 0.7 + 0.25 <= 1.0 < 0.8 + 0.25


def test_seeds_streams_and_prefixes():
    a = Gnss(noise_std=1.0, random_walk=0.1, dropout=0.2, seed=1).realise(100.0)
    b = Gnss(noise_std=1.0, random_walk=0.1, dropout=0.2, seed=1).realise(100.0)
    c = Gnss(noise_std=1.0, random_walk=0.1, dropout=0.2, seed=2).realise(100.0)
    np.testing.assert_array_equal(a.noise, b.noise)
    assert not np.array_equal(a.noise, c.noise)
    # changing the dropout rate does not change the noise or the walk
    d = Gnss(noise_std=1.0, random_walk=0.1, dropout=0.5, seed=1).realise(100.0)
    np.testing.assert_array_equal(a.noise, d.noise)
    np.testing.assert_array_equal(a.bias, d.bias)
    # a longer run extends a shorter one
    e = Gnss(noise_std=1.0, random_walk=0.1, dropout=0.2, seed=1).realise(250.0)
    np.testing.assert_array_equal(e.noise[: a.noise.shape[0]], a.noise)
    np.testing.assert_array_equal(e.valid[: a.valid.size], a.valid)


@pytest.mark.parametrize(
    "kw, match",
    [({"rate": 0.0}, "rate"), ({"latency": -1.0}, "latency"), ({"dropout": 1.0}, "dropout"),
     ({"noise_std": -0.1}, "noise_std"), ({"noise_std": [1, 2, 3]}, "noise_std"),
     ({"burst_length": 0.5}, "burst_length"), ({"seed": -1}, "seed"),
     ({"random_walk": math.nan}, "random_walk")],
)
def test_bad_settings_are_rejected_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        Gnss(**kw)


def test_gyro_measures_yaw_rate():
    g = YawRateGyro(noise_std=0.0, bias=0.001)
    r = g.realise(1.0)
    assert g.read(r, 3, g.truth([1, 2, 3], [0.1, 0.2, 0.05]))[0] == pytest.approx(0.051)


def test_in_the_loop_latency_and_rates_are_exact():
    """With a 0.2 s latency, the GNSS reading at tick t is the true position at t - 0.2."""
    v = monohull_32m()
    ref = Line(start=[0, 0, 0], velocity=[1.0, 0.0, 0.0])
    c = SampledController(AtanTracking(v, -5.0), ref, 0.1)
    sensors = SensorSuite(gnss=Gnss(rate=10.0, latency=0.2), compass=Compass(rate=5.0),
                          gyro=YawRateGyro(rate=10.0))
    r = simulate_sampled(c, v, [0.5, 0.3, 0.05], [1.0, 0.0, 0.0], sensors=sensors,
                         options=LoopOptions(t_final=6.0))
    assert r.success
    k = np.flatnonzero(np.isfinite(r.position_measured[:, 0]))
    assert k[0] == 2  # first sample arrives at t = 0.2
    np.testing.assert_allclose(r.position_measured[k], r.eta[k - 2, :2], atol=1e-12)
    # the 5 Hz compass gives a value every other tick; the others are predicted
    fresh = np.isfinite(r.heading_measured)
    assert fresh.sum() == 31 and np.all(fresh[::2])
    np.testing.assert_allclose(r.yaw_rate_measured, r.nu[:, 2], atol=1e-12)
