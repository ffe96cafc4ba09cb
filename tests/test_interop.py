"""ROS 2 bags, MCAP and NMEA 0183 (issue 22 items 3 and 4; docs/interop.md).

Everything written by shiptrack (with rosbags) is read back by readers that share
no code with the writer: MCAP by ``mcap`` with ``mcap-ros2-support``'s CDR decoder,
rosbag2 sqlite3 by Python's ``sqlite3`` with the same decoder, NMEA by ``pynmea2``;
latitude and longitude are checked against ``pymap3d``; NMEA read by shiptrack is
produced by ``pynmeagps``'s writer.  One short sampled run (10 s of
realistic-cybership2, PD + EKF, readable engine, about 5 s) serves every test.
"""

from __future__ import annotations

import datetime
import json
import math
import re
import sqlite3

import numpy as np
import pytest

pytest.importorskip("rosbags")
mcap_reader = pytest.importorskip("mcap.reader")
mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")
pymap3d = pytest.importorskip("pymap3d")
pynmea2 = pytest.importorskip("pynmea2")

from shiptrack.cli import main  # noqa: E402
from shiptrack.io import geodesy, nmea, rosbag  # noqa: E402
from shiptrack.io.replay import replay, replay_observer  # noqa: E402

ORIGIN = (63.4389, 10.3995)
START_NS = 1_700_000_000_123_000_000


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 10 s sampled run written by write_run, its result, and its bags."""
    from shiptrack.io.output import write_run
    from shiptrack.io.scenario import load_scenario
    from shiptrack.sim.engine import simulate

    root = tmp_path_factory.mktemp("interop")
    sc = load_scenario("realistic-cybership2", {
        "controller.type": "pd", "observer.type": "ekf", "simulation.t_final": 10.0,
        "simulation.engine": "reference"})
    result = simulate(sc)
    assert result.success
    write_run(result, root / "run", figures=False)
    rosbag.export_bag(root / "run", root / "run.mcap", origin=ORIGIN, start_ns=START_NS)
    rosbag.export_bag(root / "run", root / "bag", fmt="sqlite3", origin=ORIGIN,
                      start_ns=START_NS)
    nmea.export_nmea(root / "run", root / "run.nmea", origin=ORIGIN, start_ns=START_NS)
    return root, result


# ---- frames, by hand ---------------------------------------------------------------

def test_frame_conversions_by_hand():
    # heading north (psi = 0) is ENU yaw pi/2; east (psi = pi/2) is yaw 0
    x_e, y_e, yaw = rosbag.ned_to_enu_pose(1.0, 2.0, 0.0)
    assert (x_e, y_e) == (2.0, 1.0) and yaw == pytest.approx(math.pi / 2)
    assert rosbag.ned_to_enu_pose(0.0, 0.0, math.pi / 2)[2] == pytest.approx(0.0)
    # a starboard force / clockwise moment is -y / -z in FLU
    assert rosbag.frd_to_flu((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    # quaternion of ENU yaw 0 (facing east) is heading pi/2; yaw pi/2 is north
    assert float(rosbag.enu_to_ned_heading(0.0, 1.0)) == pytest.approx(math.pi / 2)
    s = math.sin(math.pi / 4)
    assert float(rosbag.enu_to_ned_heading(s, s)) == pytest.approx(0.0, abs=1e-15)


def test_geodesy_against_pymap3d():
    rng = np.random.default_rng(1)
    n, e = rng.uniform(-5000, 5000, 50), rng.uniform(-5000, 5000, 50)
    lat, lon, h = geodesy.ned_to_geodetic(n, e, 0.0, origin=ORIGIN)
    lat2, lon2, h2 = pymap3d.ned2geodetic(n, e, np.zeros_like(n), ORIGIN[0], ORIGIN[1], 0.0)
    assert np.max(np.abs(lat - lat2)) < 1e-11 and np.max(np.abs(lon - lon2)) < 1e-11
    assert np.max(np.abs(h - h2)) < 1e-6
    # the tangent plane rises d^2 / (2 R) above the ellipsoid: ~2 m at 5 km
    assert np.all(h > 0) and np.max(h) < 5000**2 * 2 / (2 * 6.36e6) * 1.01
    back = geodesy.geodetic_to_ned(lat, lon, h, origin=ORIGIN)
    assert np.max(np.abs(back[0] - n)) < 1e-8 and np.max(np.abs(back[1] - e)) < 1e-8


def test_origin_parsing():
    assert geodesy.parse_origin("10.5,-20") == (10.5, -20.0)
    for bad in ("10", "a,b", "95,0", "0,200"):
        with pytest.raises(ValueError):
            geodesy.parse_origin(bad)


# ---- bags read back independently -----------------------------------------------------

def _check_messages(cols, msgs, scenario):
    """``msgs``: {topic: [(log time ns, decoded message)]} from an independent reader."""
    t = cols["t"]
    stamps = START_NS + np.round(t * 1e9).astype(np.int64)
    odom = msgs["/shiptrack/odom"]
    assert [lt for lt, _ in odom] == stamps.tolist()
    assert all(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == lt for lt, m in odom)
    assert odom[0][1].header.frame_id == "map" and odom[0][1].child_frame_id == "base_link"
    px = np.array([m.pose.pose.position.x for _, m in odom])
    py = np.array([m.pose.pose.position.y for _, m in odom])
    yaw = np.array([2 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w)
                    for _, m in odom])
    np.testing.assert_allclose(px, cols["y"], rtol=0, atol=1e-12)  # ENU x = east
    np.testing.assert_allclose(py, cols["x"], rtol=0, atol=1e-12)
    dpsi = np.angle(np.exp(1j * ((math.pi / 2 - yaw) - cols["psi"])))
    assert np.max(np.abs(dpsi)) < 1e-12
    np.testing.assert_allclose([m.twist.twist.linear.x for _, m in odom], cols["u"], atol=1e-12)
    np.testing.assert_allclose([m.twist.twist.linear.y for _, m in odom], -cols["v"], atol=1e-12)
    np.testing.assert_allclose([m.twist.twist.angular.z for _, m in odom], -cols["r"],
                               atol=1e-12)
    ref = msgs["/shiptrack/reference"]
    np.testing.assert_allclose([m.pose.pose.position.y for _, m in ref], cols["x_d"], atol=1e-12)
    for topic, prefix in (("/shiptrack/tau_cmd", "tau_cmd"), ("/shiptrack/tau_applied", "tau"),
                          ("/shiptrack/tau_env", "tau_env")):
        w = [m.wrench for _, m in msgs[topic]]
        np.testing.assert_allclose([x.force.x for x in w], cols[f"{prefix}_u"], atol=1e-12)
        np.testing.assert_allclose([x.force.y for x in w], -cols[f"{prefix}_v"], atol=1e-12)
        np.testing.assert_allclose([x.torque.z for x in w], -cols[f"{prefix}_r"], atol=1e-12)
    fixes = msgs["/shiptrack/gnss/fix"]
    have = np.isfinite(cols["x_meas"])
    assert len(fixes) == have.sum() and [lt for lt, _ in fixes] == stamps[have].tolist()
    lat, lon, _ = pymap3d.ned2geodetic(cols["x_meas"][have], cols["y_meas"][have],
                                       np.zeros(have.sum()), *ORIGIN, 0.0)
    np.testing.assert_allclose([m.latitude for _, m in fixes], lat, rtol=0, atol=1e-11)
    np.testing.assert_allclose([m.longitude for _, m in fixes], lon, rtol=0, atol=1e-11)
    imu = msgs["/shiptrack/imu"]
    hpsi = np.isfinite(cols["psi_meas"])
    assert len(imu) == hpsi.sum()
    heading = np.array([math.pi / 2 - 2 * math.atan2(m.orientation.z, m.orientation.w)
                        for _, m in imu])
    assert np.max(np.abs(np.angle(np.exp(1j * (heading - cols["psi_meas"][hpsi]))))) < 1e-12
    assert all(m.angular_velocity_covariance[0] == -1 for _, m in imu)  # no gyro in this run
    meta = json.loads(msgs["/shiptrack/scenario"][0][1].data)
    assert meta["scenario"] == scenario and meta["origin_deg"] == list(ORIGIN)
    assert meta["start_time_ns"] == START_NS


def _run_columns(root):
    from shiptrack.io.run_folder import read_run

    return read_run(root / "run")


def test_mcap_reads_back_through_mcap_ros2(run):
    root, _ = run
    rf = _run_columns(root)
    msgs: dict[str, list] = {}
    types = {}
    with open(root / "run.mcap", "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
            types[channel.topic] = schema.name
    assert types == {topic: kind for topic, kind in rosbag.TOPICS.values()}
    _check_messages(rf.columns, msgs, rf.scenario)


def test_sqlite3_reads_back_through_sqlite_and_mcap_ros2(run):
    from mcap_ros2._dynamic import generate_dynamic

    root, _ = run
    rf = _run_columns(root)
    (db,) = (root / "bag").glob("*.db3")
    assert (root / "bag" / "metadata.yaml").is_file()
    con = sqlite3.connect(db)
    topics = {i: (name, kind) for i, name, kind in
              con.execute("SELECT id, name, type FROM topics")}
    defs = {kind: text for kind, enc, text in con.execute(
        "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")}
    decoders = {kind: generate_dynamic(kind, defs[kind])[kind] for _, kind in topics.values()}
    msgs: dict[str, list] = {}
    for tid, stamp, data in con.execute(
            "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id"):
        name, kind = topics[tid]
        msgs.setdefault(name, []).append((stamp, decoders[kind](data)))
    con.close()
    assert {name: kind for name, kind in topics.values()} == dict(rosbag.TOPICS.values())
    _check_messages(rf.columns, msgs, rf.scenario)


@pytest.mark.parametrize("name", ["run.mcap", "bag"])
def test_replay_of_a_bag_reproduces_the_runs_estimates(run, name):
    # The EKF fed the bag's fixes (through lat/lon and back: ECEF rounding, ~1e-9 m),
    # headings and commanded forces (through the controller's actuator model, as the
    # loop does) gives the run's own estimates to 1e-7 (m, rad; m/s, rad/s): measured
    # 9e-10 m and 5e-9 m/s.
    root, result = run
    log = rosbag.read_bag(root / name)
    observer, model, _ = replay_observer(log, "ekf")
    rep = replay(log, observer, actuator_model=model, observer_type="ekf")
    c = rep.columns
    np.testing.assert_allclose(c["t"], result.t, rtol=0, atol=1e-9)
    eta = np.column_stack([c["x_hat"], c["y_hat"], c["psi_hat"]])
    nu = np.column_stack([c["u_hat"], c["v_hat"], c["r_hat"]])
    assert np.max(np.abs(eta - np.asarray(result.signals["estimate.eta"]))) < 1e-7
    assert np.max(np.abs(nu - np.asarray(result.signals["estimate.nu"]))) < 1e-7


def test_replay_cli_writes_a_run_like_folder(run, tmp_path, capsys):
    root, result = run
    out = tmp_path / "rep"
    assert main(["replay", str(root / "run.mcap"), "--observer", "ekf", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["units"]["x_hat"] == "m" and summary["units"]["r_hat"] == "rad/s"
    assert summary["measurements_used"]["gnss"] == int(np.isfinite(result.position_measured[:, 0])
                                                       .sum())
    import netCDF4

    with netCDF4.Dataset(out / "timeseries.nc") as nc:
        assert nc.variables["psi_hat"].units == "rad"
        x_hat = np.asarray(nc.variables["x_hat"][:])
    assert np.max(np.abs(x_hat - np.asarray(result.signals["estimate.eta"])[:, 0])) < 1e-7
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t" and "x_hat" in header


def test_bag_without_commands_is_refused_for_model_based_observers(run, tmp_path, capsys):
    root, _ = run
    args = ["replay", str(root / "run.mcap"), "--out", str(tmp_path / "o"),
            "--topic", "tau_cmd=/not/recorded"]
    assert main(args + ["--observer", "ekf"]) == 2
    err = capsys.readouterr().err
    assert "/not/recorded" in err and "run.mcap" in err
    assert not (tmp_path / "o" / "summary.json").exists()
    assert main(args + ["--observer", "passive"]) == 2
    assert main(args + ["--observer", "high-gain"]) == 0  # model-free


def test_truncated_bag_exits_2_and_keeps_what_was_written(run, tmp_path, capsys):
    root, _ = run
    out = tmp_path / "rep"
    assert main(["replay", str(root / "run.mcap"), "--observer", "ekf", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    data = (root / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    capsys.readouterr()
    assert main(["replay", str(cut), "--observer", "ekf", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cut.mcap" in err and "truncated or corrupt" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_export_bag_exit_codes(run, tmp_path, capsys):
    root, _ = run
    assert main(["export-bag", str(tmp_path), "--out", str(tmp_path / "x.mcap")]) == 2
    assert "summary.json" in capsys.readouterr().err
    assert main(["export-bag", str(root / "run"), "--out", str(root / "run.mcap")]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["export-bag", str(root / "run"), "--out", str(tmp_path / "x.bin")]) == 2
    assert main(["export-bag", str(root / "run"), "--out", str(tmp_path / "x.mcap"),
                 "--origin", "91,0"]) == 2
    assert main(["export-bag", str(root / "run"), "--out", str(tmp_path / "x.mcap"),
                 "--origin=-33.9,18.4"]) == 0  # a leading minus needs the = form
    assert rosbag.read_bag(tmp_path / "x.mcap").origin == (-33.9, 18.4)


# ---- NMEA 0183 ------------------------------------------------------------------------

def test_checksum_of_the_classic_example():
    # NMEA's own GGA example (NMEA 0183 v4.11, and every receiver manual): checksum 47
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    assert nmea.checksum(body) == "47"
    assert nmea.sentence(body) == f"${body}*47"
    assert pynmea2.parse(nmea.sentence(body), check=True).latitude == pytest.approx(48.1173)


FIXTURE = "\r\n".join([
    "$GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00*74",
    "$GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1*39",
    "$HEHDT,10.0,T*" + nmea.checksum("HEHDT,10.0,T"),            # before any time: untimed
    "\x07garbage line )(*&",
    "$GPGGA,120000.00,6326.3340,N,01023.9700,E,1,08,0.9,1.0,M,0.0,M,,*" + "00",  # bad sum
    nmea.sentence("GPGGA,120000.00,6326.3340,N,01023.9700,E,1,08,0.9,1.0,M,0.0,M,,"),
    nmea.sentence("GPRMC,120000.00,A,6326.3340,N,01023.9700,E,0.1,45.0,020126,,,A"),  # dup
    nmea.sentence("HEHDT,90.0,T"),
    nmea.sentence("GPVTG,45.0,T,,M,0.1,N,0.2,K,A"),
    nmea.sentence("TIROT,-12.0,A"),                               # to port, 12 deg/min
    "$GPGGA,120001.00,6326.3341,N,01023.9701,E,1,08,0.9,1.0,M,0.0,M,,",  # no checksum
    nmea.sentence("GPGGA,120001.00,6326.3341,N,01023.9701,E,0,08,0.9,1.0,M,0.0,M,,"),  # no fix
    nmea.sentence("GPRMC,120002.00,V,6326.3342,N,01023.9702,E,,,020126,,,N"),  # void
    nmea.sentence("GPRMC,120003.00,A,6326.3343,N,01023.9703,E,,,020126,,,A"),
    nmea.sentence("HEHDT,nope,T"),                                # malformed
    nmea.sentence("GPZDA,120003.00,02,01,2026,00,00"),
    "",
])


def test_fixture_log_counts_what_it_skips(tmp_path):
    path = tmp_path / "sea.nmea"
    path.write_bytes(FIXTURE.encode("latin-1"))
    log = nmea.read_nmea(path)
    assert log.counts == {
        "skipped:unknown:GSV": 1, "skipped:unknown:GSA": 1, "skipped:unknown:ZDA": 1,
        "skipped:untimed:HDT": 1, "skipped:not_nmea": 1, "skipped:bad_checksum": 1,
        "skipped:no_checksum": 1, "skipped:duplicate:RMC": 1, "skipped:no_fix:GGA": 1,
        "skipped:no_fix:RMC": 1, "skipped:malformed:HDT": 1,
        "read:GGA": 1, "read:RMC": 1, "read:HDT": 1, "read:VTG": 1, "read:ROT": 1,
    }
    assert log.yaw_rate_t.tolist() == [0.0]
    assert log.yaw_rate[0] == pytest.approx(-12.0 * math.pi / 180 / 60, rel=1e-15)
    # origin: the first fix; the second fix 3 s later (RMC at 12:00:03)
    np.testing.assert_allclose(log.gnss_t, [0.0, 3.0])
    assert np.allclose(log.gnss[0], 0.0, atol=1e-9)
    # 0.0003 minutes north = 0.0003 / 60 deg * 111.6 km/deg (pymap3d as reference)
    n, e, _ = pymap3d.geodetic2ned(63 + 26.3343 / 60, 10 + 23.9703 / 60, 0.0,
                                   63 + 26.3340 / 60, 10 + 23.9700 / 60, 0.0)
    np.testing.assert_allclose(log.gnss[1], [n, e], atol=1e-6)
    assert log.heading_t.tolist() == [0.0] and log.heading[0] == pytest.approx(math.pi / 2)


def test_unusable_files_exit_2(tmp_path, capsys):
    binary = tmp_path / "b.nmea"
    binary.write_bytes(bytes(range(256)) * 4)
    only = tmp_path / "gsv.nmea"
    only.write_text(FIXTURE.split("\r\n")[0] + "\r\n")
    for path, why in ((binary, "not a text file"), (only, "no usable")):
        assert main(["replay", str(path), "--observer", "high-gain", "--scenario",
                     "realistic-cybership2", "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert path.name in err and why in err


def _strip_tag(line: str) -> tuple[int | None, str]:
    m = re.match(r"^\\c:(\d+)\*([0-9A-F]{2})\\(.*)$", line)
    if m is None:
        return None, line
    assert nmea.checksum(f"c:{m.group(1)}") == m.group(2)
    return int(m.group(1)), m.group(3)


def test_written_nmea_parses_back_with_pynmea2(run):
    root, _ = run
    rf = _run_columns(root)
    c = rf.columns
    lines = (root / "run.nmea").read_text().splitlines()
    fixes, heads = [], []
    for line in lines:
        ms, text = _strip_tag(line)
        msg = pynmea2.parse(text, check=True)
        if isinstance(msg, pynmea2.types.talker.GGA):
            fixes.append((ms, msg.latitude, msg.longitude, float(msg.altitude)))
        elif isinstance(msg, pynmea2.types.talker.HDT):
            heads.append((ms, float(msg.heading)))
    have = np.isfinite(c["x_meas"])
    t_ms = (START_NS + np.round(c["t"] * 1e9).astype(np.int64)) // 10**6
    assert [f[0] for f in fixes] == t_ms[have].tolist()
    arr = np.array(fixes, dtype=float)
    n, e, _ = pymap3d.geodetic2ned(arr[:, 1], arr[:, 2], arr[:, 3], *ORIGIN, 0.0)
    # 7 decimals of a minute: 1.9e-4 m north, 0.8e-4 m east at 63.4 N (half a unit each)
    assert np.max(np.abs(n - c["x_meas"][have])) < 0.5e-7 / 60 * 111_500 * 1.01
    assert np.max(np.abs(e - c["y_meas"][have])) < 0.5e-7 / 60 * 50_000 * 1.01
    h = np.array([x[1] for x in heads])
    psi = np.degrees(c["psi_meas"][np.isfinite(c["psi_meas"])]) % 360
    assert np.max(np.abs((h - psi + 180) % 360 - 180)) <= 0.0005 + 1e-9


def test_pynmeagps_log_decodes_and_replays_as_the_samples_directly(tmp_path):
    from pynmeagps import GET, NMEAMessage

    from shiptrack.blocks import Measurement
    from shiptrack.io.scenario import load_scenario

    rng = np.random.default_rng(3)
    t0 = datetime.datetime(2026, 1, 2, 23, 59, 58, tzinfo=datetime.UTC)  # crosses midnight
    n_fix = 40
    lat = ORIGIN[0] + np.cumsum(rng.normal(0, 2e-6, n_fix))
    lon = ORIGIN[1] + np.cumsum(rng.normal(0, 4e-6, n_fix))
    hdg = (30.0 + np.cumsum(rng.normal(0, 0.5, n_fix))) % 360
    out = []
    for k in range(n_fix):
        when = t0 + datetime.timedelta(seconds=0.1 * k)
        out.append(NMEAMessage("GN", "GGA", GET, time=when.time(), lat=lat[k], NS="N",
                               lon=lon[k], EW="E", quality=1, numSV=12, HDOP=0.7, alt=0.0,
                               altUnit="M", sep=0.0, sepUnit="M").serialize())
        out.append(NMEAMessage("GN", "RMC", GET, time=when.time(), status="A", lat=lat[k],
                               NS="N", lon=lon[k], EW="E", date=when.date()).serialize())
        out.append(NMEAMessage("HE", "HDT", GET, headingT=round(hdg[k], 2),
                               headingTu="T").serialize())
    path = tmp_path / "gen.nmea"
    path.write_bytes(b"".join(out))
    log = nmea.read_nmea(path, origin=ORIGIN)
    assert log.counts["read:GGA"] == n_fix and log.counts["read:HDT"] == n_fix
    np.testing.assert_allclose(log.gnss_t, 0.1 * np.arange(n_fix), atol=1e-6)
    n, e, _ = pymap3d.geodetic2ned(lat, lon, np.zeros(n_fix), *ORIGIN, 0.0)
    # pynmeagps writes 5 decimals of a minute: half a unit is 0.93 cm north, 0.42 cm east
    assert np.max(np.abs(log.gnss[:, 0] - n)) < 0.5e-5 / 60 * 111_500 * 1.01
    assert np.max(np.abs(log.gnss[:, 1] - e)) < 0.5e-5 / 60 * 50_000 * 1.01
    assert np.max(np.abs(np.angle(np.exp(1j * (log.heading - np.radians(
        np.round(hdg, 2))))))) < 1e-12
    sc = load_scenario("realistic-cybership2", {"controller.type": "pd",
                                                "observer.type": "ekf"})
    observer, _, _ = replay_observer(log, "ekf", scenario="realistic-cybership2")
    assert repr(observer) == repr(sc.sampled.observer)
    rep = replay(log, observer, zero_force=True, observer_type="ekf")
    ekf = sc.sampled.observer  # the decoded samples fed directly, tick by tick
    state = ekf.initial_state()
    for k in range(n_fix):
        est, state = ekf.update(state, Measurement(log.gnss[k], float(log.heading[k])),
                                np.zeros(3), 0.1 * k)
        assert rep.columns["x_hat"][k] == est.eta[0] and rep.columns["v_hat"][k] == est.nu[1]
        assert rep.columns["psi_hat"][k] == est.eta[2]


def test_nmea_replay_cli_needs_a_scenario_and_forces(run, tmp_path, capsys):
    root, _ = run
    nm = str(root / "run.nmea")
    assert main(["replay", nm, "--observer", "ekf", "--out", str(tmp_path / "a")]) == 2
    assert "--scenario" in capsys.readouterr().err
    assert main(["replay", nm, "--observer", "ekf", "--scenario", "realistic-cybership2",
                 "--out", str(tmp_path / "a")]) == 2
    assert "commanded forces" in capsys.readouterr().err
    assert main(["replay", nm, "--observer", "ekf", "--scenario", "realistic-cybership2",
                 "--zero-force", "--out", str(tmp_path / "a")]) == 0
    assert "skipped duplicate:RMC" in capsys.readouterr().out


def test_replay_gains_are_the_recorded_scenarios_or_given(run):
    from shiptrack.io.scenario import load_scenario

    root, _ = run
    log = rosbag.read_bag(root / "run.mcap")
    base = {"controller.type": "pd", "simulation.t_final": 10.0,
            "simulation.engine": "reference"}
    # another observer type: its own bandwidth rule, as a scenario with it would give
    obs, _, _ = replay_observer(log, "passive")
    assert repr(obs) == repr(load_scenario("realistic-cybership2", {
        **base, "observer.type": "passive"}).sampled.observer)
    # gains given on the command line
    obs, _, _ = replay_observer(log, "ekf", overrides=["observer.bandwidth=[0.3,0.3,0.6]"])
    assert repr(obs) == repr(load_scenario("realistic-cybership2", {
        **base, "observer.type": "ekf", "observer.bandwidth": [0.3, 0.3, 0.6]}).sampled.observer)
