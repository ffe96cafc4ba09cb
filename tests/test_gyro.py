"""The scenario's yaw-rate gyro (``gyro.*`` keys, issue 22): recorded, bagged, NMEA'd.

One 10 s readable run of realistic-cybership2 with the gyro on (latency of one
controller period, bias, random walk, white noise, dropouts) serves every test.
The expected samples are rebuilt independently from ``YawRateGyro.realise`` with
the same parameters and the run's true yaw rate; the bag is read back with
``mcap`` + ``mcap-ros2-support`` (not the rosbags writer), the NMEA with
``pynmeagps`` (not shiptrack's reader).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from shiptrack.cli import main
from shiptrack.io.scenario import ScenarioError, load_scenario
from shiptrack.world.sensors import YawRateGyro

GYRO = {"gyro.enabled": True, "gyro.rate": 10.0, "gyro.latency": 0.1, "gyro.noise_std": 0.002,
        "gyro.bias": 0.001, "gyro.random_walk": 1e-4, "gyro.dropout": 0.2, "gyro.seed": 7}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from shiptrack.io.output import write_run
    from shiptrack.sim.engine import simulate

    root = tmp_path_factory.mktemp("gyro")
    sc = load_scenario("realistic-cybership2", {
        **GYRO, "simulation.t_final": 10.0, "simulation.engine": "reference"})
    result = simulate(sc)
    assert result.success
    write_run(result, root / "run", figures=False)
    return root, result


def test_default_scenario_has_no_gyro():
    assert load_scenario("realistic-cybership2").sampled.sensors.gyro is None
    # the other keys alone do not fit one
    sc = load_scenario("realistic-cybership2", {"gyro.noise_std": 0.01})
    assert sc.sampled.sensors.gyro is None


def test_gyro_keys_build_the_sensor_and_bad_values_name_the_key():
    g = load_scenario("realistic-cybership2", GYRO).sampled.sensors.gyro
    assert isinstance(g, YawRateGyro)
    assert (g.rate, g.latency, g.dropout, g.seed) == (10.0, 0.1, 0.2, 7)
    assert (g.noise_std[0], g.bias[0], g.random_walk[0]) == (0.002, 0.001, 1e-4)
    for key, bad in (("gyro.rate", 0.0), ("gyro.noise_std", -1.0), ("gyro.dropout", 1.0),
                     ("gyro.enabled", "maybe")):
        with pytest.raises(ScenarioError, match=re.escape(key)):
            load_scenario("realistic-cybership2", {**GYRO, key: bad})


def _expected(result):
    """r(t_k) + b_k + w_k of sample k, received one tick later (latency = period)."""
    g = YawRateGyro(rate=10.0, latency=0.1, noise_std=0.002, bias=0.001, random_walk=1e-4,
                    dropout=0.2, seed=7)
    real = g.realise(10.0)
    n = result.t.size
    assert real.times.size == n
    np.testing.assert_allclose(real.times, result.t, rtol=0, atol=1e-12)  # same instants
    want = np.full(n, np.nan)
    k = np.arange(n - 1)
    keep = real.valid[k]
    want[1:][keep] = (result.nu[k, 2] + real.bias[k, 0] + real.noise[k, 0])[keep]
    return want


def test_recorded_yaw_rate_is_truth_plus_the_realised_errors(run):
    _, result = run
    want = _expected(result)
    got = result.yaw_rate_measured
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    assert 25 < np.isfinite(got).sum() < 95  # dropouts happened, most samples kept
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert result.stats["sensors"] == ["gnss", "compass", "gyro"]


def test_bag_carries_the_gyro_as_imu_angular_velocity(run, tmp_path):
    mcap_reader = pytest.importorskip("mcap.reader")
    decoder = pytest.importorskip("mcap_ros2.decoder")
    pytest.importorskip("rosbags")
    root, result = run
    out = tmp_path / "run.mcap"
    assert main(["export-bag", str(root / "run"), "--out", str(out)]) == 0
    with open(out, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        imu = [(m.log_time, d) for s, c, m, d in reader.iter_decoded_messages(
            topics=["/shiptrack/imu"])]
    rates = [(t, d) for t, d in imu if d.angular_velocity_covariance[0] != -1.0]
    r = result.yaw_rate_measured
    assert len(rates) == np.isfinite(r).sum()
    wz = np.array([d.angular_velocity.z for _, d in rates])
    np.testing.assert_allclose(wz, -r[np.isfinite(r)], rtol=0, atol=0)  # FLU: z up (REP 103)
    cov = np.array([d.angular_velocity_covariance for _, d in rates])
    np.testing.assert_array_equal(cov[:, 8], 0.002**2)  # gyro.noise_std^2, (rad/s)^2
    np.testing.assert_array_equal(cov[:, :8], 0.0)
    # stamps: the ticks that received a sample, in order
    ticks = np.array([t for t, _ in rates], dtype=np.int64)
    dt = np.diff(ticks) / 1e9
    np.testing.assert_allclose(dt, np.diff(result.t[np.isfinite(r)]), rtol=0, atol=1e-9)


def test_nmea_rot_decodes_with_pynmeagps_to_the_samples(run, tmp_path):
    pynmeagps = pytest.importorskip("pynmeagps")
    root, result = run
    out = tmp_path / "run.nmea"
    assert main(["export-nmea", str(root / "run"), "--out", str(out)]) == 0
    rot = []
    for line in out.read_text().splitlines():
        text = re.sub(r"^\\c:\d+\*[0-9A-F]{2}\\", "", line)
        msg = pynmeagps.NMEAReader.parse(text, validate=pynmeagps.VALCKSUM)
        if msg.msgID == "ROT":
            assert msg.talker == "TI" and msg.valid == "A"
            rot.append(float(msg.rot))
    r = result.yaw_rate_measured
    want = np.degrees(r[np.isfinite(r)]) * 60.0  # degrees per minute, + to starboard
    assert len(rot) == want.size
    # three decimals of a degree per minute: half a unit
    assert np.max(np.abs(np.array(rot) - want)) <= 0.0005 + 1e-12


def test_compiled_loop_reads_the_same_gyro_samples(run):
    # the compiled loop realises the same YawRateGyro (same seed) and reads it with the
    # same latency and dropouts: the errors it records are the readable loop's to round-off;
    # the recorded values differ only by the two integrators' true r at the sample instants
    pytest.importorskip("numba")
    from shiptrack.sim.engine import simulate

    _, ref = run
    sc = load_scenario("realistic-cybership2", {
        **GYRO, "simulation.t_final": 10.0, "simulation.engine": "fast"})
    res = simulate(sc)
    assert res.success and res.stats["engine"] == "compiled"
    a, b = res.yaw_rate_measured, ref.yaw_rate_measured
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    err_a, err_b = a[1:] - res.nu[:-1, 2], b[1:] - ref.nu[:-1, 2]  # sample k read at tick k+1
    np.testing.assert_allclose(err_a, err_b, rtol=0, atol=1e-15)
    dr = np.abs(res.nu[:, 2] - ref.nu[:, 2]).max()
    assert dr < 1e-6
    assert np.nanmax(np.abs(a - b)) <= dr + 1e-15
