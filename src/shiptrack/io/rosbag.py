"""A run as a ROS 2 bag (MCAP or rosbag2 sqlite3) with standard messages, and a bag read back.

Written with ``rosbags`` (pure Python, its own type store of ROS 2 Humble's
message definitions; no ROS installation), read back by ``rosbags`` (a rosbag2
folder) or ``mcap`` (a single ``.mcap`` file, decoded by ``rosbags``).  Frames
follow ROS REP 103 and REP 105: the world frame ``map`` is ENU (x east, y north,
z up) and the body frame ``base_link`` is FLU (x forward, y port, z up), whereas
shiptrack's earth frame is NED (x north, y east, heading ``psi`` clockwise from
north) and its body frame FRD (y starboard, z down).  The conversions
(:func:`ned_to_enu_pose`, :func:`frd_to_flu`) are:

- position: ``(x_enu, y_enu) = (y, x)``;
- yaw about ``z`` up, from east: ``yaw = pi/2 - psi`` (quaternion
  ``(0, 0, sin(yaw/2), cos(yaw/2))``, roll and pitch zero: a 3-DOF model);
- body vectors: ``(x, y, z)_FLU = (x, -y, -z)_FRD``, so a surge force stays, a sway
  force and a yaw moment change sign (and ``v``, ``r``).

GNSS positions go out as ``sensor_msgs/NavSatFix`` latitude, longitude and WGS 84
height about an origin (:mod:`shiptrack.io.geodesy`, default
:data:`~shiptrack.io.geodesy.DEFAULT_ORIGIN`).  Each message is stamped (header and
log time) at the tick that received it: ``start_time_ns + round(t * 1e9)``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.io.geodesy import DEFAULT_ORIGIN, geodetic_to_ned, ned_to_geodetic
from shiptrack.io.schema import ScenarioError

__all__ = ["TOPICS", "WORLD_FRAME", "BODY_FRAME", "export_bag", "read_bag", "bag_format",
           "ned_to_enu_pose", "enu_to_ned_heading", "frd_to_flu", "default_start_ns"]

#: Topic name and message type of each stream.
TOPICS: dict[str, tuple[str, str]] = {
    "odom": ("/shiptrack/odom", "nav_msgs/msg/Odometry"),
    "reference": ("/shiptrack/reference", "nav_msgs/msg/Odometry"),
    "tau_cmd": ("/shiptrack/tau_cmd", "geometry_msgs/msg/WrenchStamped"),
    "tau_applied": ("/shiptrack/tau_applied", "geometry_msgs/msg/WrenchStamped"),
    "tau_env": ("/shiptrack/tau_env", "geometry_msgs/msg/WrenchStamped"),
    "gnss": ("/shiptrack/gnss/fix", "sensor_msgs/msg/NavSatFix"),
    "imu": ("/shiptrack/imu", "sensor_msgs/msg/Imu"),
    "scenario": ("/shiptrack/scenario", "std_msgs/msg/String"),
}
WORLD_FRAME, BODY_FRAME = "map", "base_link"
_FORMATS = ("mcap", "sqlite3")


def ned_to_enu_pose(x, y, psi):
    """NED pose ``(x north, y east, psi)`` to ENU ``(x_enu, y_enu, yaw)`` (m, m, rad)."""
    return y, x, np.pi / 2 - np.asarray(psi, dtype=float)


def enu_to_ned_heading(qz, qw):
    """Heading ``psi`` (rad, wrapped to ``[-pi, pi)``) of a yaw-only ENU quaternion."""
    from shiptrack.model.dynamics import wrap_angle

    return wrap_angle(np.pi / 2 - 2.0 * np.arctan2(qz, qw))


def frd_to_flu(vec):
    """A body-frame ``[x, y, z-axis]`` triple (surge, sway, yaw) from FRD to FLU, and back."""
    a, b, c = vec
    return a, -b, -c


def bag_format(out: Path, fmt: str | None) -> str:
    """``"mcap"`` or ``"sqlite3"``: ``fmt``, else from the extension (``.mcap``, ``.db3``)."""
    if fmt is not None:
        if fmt not in _FORMATS:
            raise ScenarioError("--format", f"{fmt!r}; valid: {', '.join(_FORMATS)}")
        return fmt
    suffix = Path(out).suffix.lower()
    if suffix == ".mcap":
        return "mcap"
    if suffix in (".db3", ".sqlite3", ""):
        return "sqlite3"
    raise ScenarioError("--out", f"cannot infer the bag format from {suffix!r}: name the file "
                        "*.mcap, a rosbag2 folder (no extension), or pass --format")


def default_start_ns(attrs: dict[str, Any]) -> int:
    """The run's ``created_utc`` (provenance) in ns since the epoch; 2000-01-01 without one."""
    text = attrs.get("created_utc")
    try:
        when = _dt.datetime.fromisoformat(str(text))
        if when.tzinfo is None:
            when = when.replace(tzinfo=_dt.UTC)
    except (TypeError, ValueError):
        when = _dt.datetime(2000, 1, 1, tzinfo=_dt.UTC)
    return int(round(when.timestamp())) * 1_000_000_000


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


class _Messages:
    """Builders of the standard messages from shiptrack's signals (frames converted)."""

    def __init__(self, ts) -> None:
        self.T = ts.types
        self.ts = ts

    def header(self, stamp_ns: int, frame: str):
        time = self.T["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000),
                                                      nanosec=int(stamp_ns % 1_000_000_000))
        return self.T["std_msgs/msg/Header"](stamp=time, frame_id=frame)

    def vec(self, a: float, b: float, c: float):
        return self.T["geometry_msgs/msg/Vector3"](x=float(a), y=float(b), z=float(c))

    def quat(self, yaw: float):
        return self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                      w=math.cos(yaw / 2))

    def odometry(self, stamp: int, x: float, y: float, psi: float, u: float, v: float,
                 r: float):
        T = self.T
        ex, ey, yaw = ned_to_enu_pose(x, y, psi)
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(ex), y=float(ey), z=0.0),
            orientation=self.quat(float(yaw)))
        twist = T["geometry_msgs/msg/Twist"](linear=self.vec(*frd_to_flu((u, v, 0.0))),
                                              angular=self.vec(0.0, 0.0, -r))
        return T["nav_msgs/msg/Odometry"](
            header=self.header(stamp, WORLD_FRAME), child_frame_id=BODY_FRAME,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                           covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist,
                                                             covariance=np.zeros(36)))

    def wrench(self, stamp: int, tau):
        fu, fv, mr = frd_to_flu(tau)
        w = self.T["geometry_msgs/msg/Wrench"](force=self.vec(fu, fv, 0.0),
                                               torque=self.vec(0.0, 0.0, mr))
        return self.T["geometry_msgs/msg/WrenchStamped"](header=self.header(stamp, BODY_FRAME),
                                                         wrench=w)

    def navsat(self, stamp: int, lat: float, lon: float, alt: float):
        T = self.T
        status = T["sensor_msgs/msg/NavSatStatus"](
            status=T["sensor_msgs/msg/NavSatStatus"].STATUS_FIX,
            service=T["sensor_msgs/msg/NavSatStatus"].SERVICE_GPS)
        return T["sensor_msgs/msg/NavSatFix"](
            header=self.header(stamp, "gnss"), status=status, latitude=float(lat),
            longitude=float(lon), altitude=float(alt), position_covariance=np.zeros(9),
            position_covariance_type=T["sensor_msgs/msg/NavSatFix"].COVARIANCE_TYPE_UNKNOWN)

    def imu(self, stamp: int, psi: float, r: float, var_psi: float = 0.0,
            var_r: float = 0.0):
        """Heading (orientation) and yaw rate; a missing one has covariance[0] = -1 (REP 145).

        A present one's covariance (row-major 3x3, FLU axes) carries the sensor's
        white-noise variance ``var_psi`` (rad^2) or ``var_r`` ((rad/s)^2) at the
        z-z entry ``[8]``; the unmeasured axes are 0.
        """
        none = np.zeros(9)
        none[0] = -1.0
        has_psi, has_r = math.isfinite(psi), math.isfinite(r)
        cov_psi, cov_r = np.zeros(9), np.zeros(9)
        cov_psi[8], cov_r[8] = float(var_psi), float(var_r)
        yaw = math.pi / 2 - psi if has_psi else 0.0
        return self.T["sensor_msgs/msg/Imu"](
            header=self.header(stamp, BODY_FRAME),
            orientation=self.quat(yaw) if has_psi else
            self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=cov_psi if has_psi else none,
            angular_velocity=self.vec(0.0, 0.0, -r if has_r else 0.0),
            angular_velocity_covariance=cov_r if has_r else none.copy(),
            linear_acceleration=self.vec(0.0, 0.0, 0.0),
            linear_acceleration_covariance=none.copy())

    def string(self, text: str):
        return self.T["std_msgs/msg/String"](data=text)


def export_bag(run_dir: str | Path, out: str | Path, *, fmt: str | None = None,
               origin: tuple[float, float] = DEFAULT_ORIGIN, start_ns: int | None = None,
               force: bool = False) -> dict[str, int]:
    """Write the run folder ``run_dir`` as a ROS 2 bag at ``out``; return messages per topic.

    ``out`` ending in ``.mcap`` (format ``mcap``) is one MCAP file (rosbag2's MCAP
    storage, which Foxglove and ``ros2 bag`` open); otherwise a rosbag2 folder
    (``metadata.yaml`` and the ``.db3`` or ``.mcap`` storage file).  The bag is
    written beside ``out`` and renamed into place, so ``out`` is never half written.

    Raises
    ------
    ScenarioError
        A folder that is not a complete run; ``out`` exists and ``force`` is false.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from shiptrack.io.run_folder import read_run

    run = read_run(run_dir)
    out = Path(out)
    kind = bag_format(out, fmt)
    single = kind == "mcap" and out.suffix.lower() == ".mcap"
    if out.exists() and not force:
        raise ScenarioError("--out", f"{out} exists; pass --force to replace it")
    start = default_start_ns(run.attrs) if start_ns is None else int(start_ns)
    ts = _typestore()
    msgs = _Messages(ts)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    bag = tmp / (out.stem if single else out.name)
    counts: dict[str, int] = {}
    meta = json.dumps({
        "scenario": run.scenario, "origin_deg": list(origin), "start_time_ns": start,
        "frames": {"world": f"{WORLD_FRAME} (ENU, REP 103)",
                   "body": f"{BODY_FRAME} (FLU, REP 103)",
                   "shiptrack": "NED earth frame, FRD body frame; psi = pi/2 - yaw"},
        "run": {k: run.attrs.get(k) for k in ("status", "message", "loop", "engine",
                                              "shiptrack_version", "created_utc")},
        "topics": {k: v[0] for k, v in TOPICS.items()},
    }, default=str)
    try:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        with Writer(bag, version=8, storage_plugin=plugin) as writer:
            writer.set_custom_data("shiptrack", meta)
            conns: dict[str, Any] = {}

            def put(key: str, stamp: int, msg) -> None:
                if key not in conns:
                    conns[key] = writer.add_connection(TOPICS[key][0], TOPICS[key][1],
                                                       typestore=ts)
                writer.write(conns[key], stamp, ts.serialize_cdr(msg, TOPICS[key][1]))
                counts[TOPICS[key][0]] = counts.get(TOPICS[key][0], 0) + 1

            _write_streams(run, msgs, put, start, origin, meta)
        if single:
            (storage,) = bag.glob("*.mcap")
            os.replace(storage, out)
        else:
            if out.exists():
                shutil.rmtree(out) if out.is_dir() else out.unlink()
            os.replace(bag, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return counts


def _write_streams(run, msgs: _Messages, put, start: int, origin, meta: str) -> None:
    """Every stream of the run, tick by tick, in time order."""
    c = run.columns
    t = c["t"]
    stamps = start + np.round(t * 1e9).astype(np.int64)
    put("scenario", int(stamps[0]), msgs.string(meta))
    pose = run.block("x", "y", "psi", "u", "v", "r")
    ref = run.block("x_d", "y_d", "psi_d")
    forces = {key: run.block(*(f"{p}_{a}" for a in "uvr"))
              for key, p in (("tau_cmd", "tau_cmd"), ("tau_applied", "tau"),
                             ("tau_env", "tau_env"))}
    gnss = run.block("x_meas", "y_meas")
    if gnss is not None:
        ok = np.all(np.isfinite(gnss), axis=1)
        lat, lon, alt = ned_to_geodetic(gnss[:, 0], gnss[:, 1], 0.0, origin=origin)
    psi_m = c.get("psi_meas")
    r_m = c.get("r_meas")
    var = {n: float(run.config.get(f"{n}.noise_std", 0.0) or 0.0) ** 2
           for n in ("compass", "gyro")}  # the recorded scenario's white-noise variances
    for k in range(len(t)):
        s = int(stamps[k])
        if pose is not None:
            put("odom", s, msgs.odometry(s, *pose[k]))
        if ref is not None:
            put("reference", s, msgs.odometry(s, *ref[k], 0.0, 0.0, 0.0))
        for key, block in forces.items():
            if block is not None and np.all(np.isfinite(block[k])):
                put(key, s, msgs.wrench(s, block[k]))
        if gnss is not None and ok[k]:
            put("gnss", s, msgs.navsat(s, lat[k], lon[k], alt[k]))
        psi = float(psi_m[k]) if psi_m is not None else math.nan
        r = float(r_m[k]) if r_m is not None else math.nan
        if math.isfinite(psi) or math.isfinite(r):
            put("imu", s, msgs.imu(s, psi, r, var["compass"], var["gyro"]))


def _iter_bag(path: Path, topics: set[str]):
    """``(topic, msgtype, raw CDR)`` of each message on ``topics``, in log-time order."""
    if path.is_file():
        from mcap.reader import make_reader

        with open(path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(topics=sorted(topics)):
                yield channel.topic, schema.name, message.data
        return
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _, raw in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, raw


def read_bag(path: str | Path, *, topics: dict[str, str] | None = None,
             origin: tuple[float, float] | None = None):
    """A bag's GNSS, heading, yaw rate and commands as a ``MeasurementLog``.

    ``topics`` renames streams (``{"gnss": "/fix", "imu": "/imu", "tau_cmd": ...}``)
    for a bag from elsewhere.  The origin is ``origin``, else the one the bag
    records (``/shiptrack/scenario``), else its first fix.  Times are header
    stamps from the recorded start, else from the earliest stamp.

    Raises
    ------
    ScenarioError
        Naming the file: not a bag, truncated or unreadable (the cause), or with
        neither a GNSS nor an IMU topic.
    """
    from shiptrack.io.replay import MeasurementLog

    path = Path(path)
    names = {k: v[0] for k, v in TOPICS.items()}
    names.update(topics or {})
    if not path.exists():
        raise ScenarioError(str(path), "no such bag file or folder")
    ts = _typestore()
    streams: dict[str, list] = {k: [] for k in ("gnss", "imu", "tau_cmd", "scenario")}
    by_topic = {names[k]: k for k in streams}
    try:
        for topic, msgtype, raw in _iter_bag(path, set(by_topic)):
            streams[by_topic[topic]].append(ts.deserialize_cdr(raw, msgtype))
    except ScenarioError:
        raise
    except Exception as exc:  # noqa: BLE001 - any decoding failure of a foreign file is bad input
        raise ScenarioError(str(path), f"not a readable ROS 2 bag ({type(exc).__name__}: "
                            f"{exc}); truncated or corrupt?") from None
    meta: dict[str, Any] = {}
    if streams["scenario"]:
        with contextlib.suppress(ValueError):
            meta = json.loads(streams["scenario"][0].data)
    if not streams["gnss"] and not streams["imu"]:
        raise ScenarioError(str(path), f"has neither the GNSS topic {names['gnss']} "
                            f"(sensor_msgs/NavSatFix) nor the IMU topic {names['imu']} "
                            "(sensor_msgs/Imu); name them with --topic gnss=... imu=...")

    def stamp(msg) -> int:
        return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)

    all_stamps = [stamp(m) for k in ("gnss", "imu", "tau_cmd") for m in streams[k]]
    start = int(meta.get("start_time_ns", min(all_stamps)))
    if origin is None:
        rec = meta.get("origin_deg")
        fixes = streams["gnss"]
        origin = (tuple(rec) if rec else (float(fixes[0].latitude), float(fixes[0].longitude))
                  if fixes else DEFAULT_ORIGIN)
    fixes = [m for m in streams["gnss"] if m.status.status >= 0]
    g_t = np.array([(stamp(m) - start) * 1e-9 for m in fixes])
    if fixes:
        n, e, _ = geodetic_to_ned([m.latitude for m in fixes], [m.longitude for m in fixes],
                                  [m.altitude for m in fixes], origin=origin)
        gnss = np.column_stack((n, e))
    else:
        gnss = np.zeros((0, 2))
    heads = [m for m in streams["imu"] if m.orientation_covariance[0] != -1.0]
    rates = [m for m in streams["imu"] if m.angular_velocity_covariance[0] != -1.0]
    cmds = streams["tau_cmd"]
    command = (np.array([frd_to_flu((m.wrench.force.x, m.wrench.force.y, m.wrench.torque.z))
                         for m in cmds], dtype=float).reshape(-1, 3) if cmds else None)
    counts = {"fixes": len(streams["gnss"]), "fixes_without_fix": len(streams["gnss"])
              - len(fixes), "imu": len(streams["imu"]), "commands": len(cmds)}
    return MeasurementLog(
        source=str(path), gnss_t=g_t, gnss=gnss,
        heading_t=np.array([(stamp(m) - start) * 1e-9 for m in heads]),
        heading=np.array([float(enu_to_ned_heading(m.orientation.z, m.orientation.w))
                          for m in heads]),
        yaw_rate_t=np.array([(stamp(m) - start) * 1e-9 for m in rates]),
        yaw_rate=np.array([-float(m.angular_velocity.z) for m in rates]),
        command_t=np.array([(stamp(m) - start) * 1e-9 for m in cmds]) if cmds else None,
        command=command, command_topic=f"topic {names['tau_cmd']}",
        scenario=meta.get("scenario"), origin=tuple(origin), start_time_ns=start,
        counts=counts)
