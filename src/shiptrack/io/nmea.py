"""NMEA 0183 logs: GGA, RMC, HDT, VTG (and ROT) read as measurements; a run written as NMEA.

Reading (:func:`read_nmea`) checks every sentence's checksum (the XOR of the
characters between ``$`` and ``*``, two hex digits; NMEA 0183 v4.11, sec. 5.2.1)
and that of its TAG block (``\\c:TIME*hh\\``, NMEA 0183 v4.10 sec. 7.9), and
counts what it skips: a sentence with a wrong or missing checksum, an unknown
type (a real log carries GSV, GSA, ...), a malformed one, one without a fix
(GGA quality 0, RMC status V), a heading before any time is known.  Only a file
with no usable sentence, or one that is not text, is refused.

Time stamps: a TAG block's ``c:`` (UNIX time, seconds, or milliseconds when it
has 13 digits or more) when the line has one; else a GGA's or RMC's UTC time of
day on the date of the log's first RMC (1970-01-01 without one; a time of day
that jumps back by more than 12 h starts a new day); a sentence without a time
of its own (HDT, VTG, ROT) takes the time of the latest timed line.  One
position per time: an RMC with the time of the GGA before it is counted as a
duplicate.

Units: latitude and longitude (degrees and minutes) about an origin
(:mod:`shiptrack.io.geodesy`) to north-east metres; HDT heading (degrees true) to
``psi`` (rad, clockwise from north); ROT (degrees per minute, positive to
starboard) to ``r`` (rad/s); VTG and RMC speed and course over ground are kept
in the counts only (no observer takes them).

Writing (:func:`export_nmea`): per controller tick with a new GNSS fix a GGA and
an RMC, with a new heading an HDT, with a new gyro sample a ROT, each line with a
TAG block ``c:`` in milliseconds; latitude and longitude with 7 decimals of
minutes (1.9e-4 m north, 1.9e-4 m cos(lat) east), the WGS 84 height with 3
decimals (the geoid separation field 0), the heading with 3 decimals of a degree
(1.7e-5 rad), the rate of turn with 3 decimals of a degree per minute.  The
origin goes first as the proprietary sentence ``$PSTK,ORIGIN,LAT,LON``, which
:func:`read_nmea` uses and other readers skip.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.atomic import atomic_write
from shiptrack.io.geodesy import DEFAULT_ORIGIN, geodetic_to_ned, ned_to_geodetic
from shiptrack.io.schema import ScenarioError

__all__ = ["checksum", "sentence", "read_nmea", "export_nmea", "KNOWN"]

#: The sentence types read.
KNOWN = ("GGA", "RMC", "HDT", "VTG", "ROT")
_MAX_BYTES = 512 * 1024 * 1024


def checksum(body: str) -> str:
    """The NMEA checksum of ``body`` (the text between ``$`` and ``*``): two hex digits."""
    value = 0
    for ch in body.encode("ascii", errors="replace"):
        value ^= ch
    return f"{value:02X}"


def sentence(body: str, stamp_ms: int | None = None) -> str:
    """``$body*hh`` (no line end), with a TAG block ``\\c:stamp_ms*hh\\`` when given."""
    line = f"${body}*{checksum(body)}"
    if stamp_ms is not None:
        tag = f"c:{int(stamp_ms)}"
        line = f"\\{tag}*{checksum(tag)}\\" + line
    return line


def _latlon(value: float, positive: str, negative: str, width: int) -> tuple[str, str]:
    hemi = positive if value >= 0 else negative
    value = abs(value)
    deg = int(value)
    minutes = round((value - deg) * 60.0, 7)
    if minutes >= 60.0:
        deg, minutes = deg + 1, 0.0
    return f"{deg:0{width}d}{minutes:010.7f}", hemi


def _utc(stamp_ns: int) -> _dt.datetime:
    return _dt.datetime(1970, 1, 1, tzinfo=_dt.UTC) + _dt.timedelta(microseconds=stamp_ns
                                                                    // 1000)


def export_nmea(run_dir: str | Path, out: str | Path, *,
                origin: tuple[float, float] = DEFAULT_ORIGIN, start_ns: int | None = None,
                force: bool = False) -> dict[str, int]:
    """Write a run folder's sensor samples as an NMEA 0183 log; return sentences per type.

    Raises
    ------
    ScenarioError
        A folder that is not a complete run, or one without sensor columns (a
        continuous-loop run); ``out`` exists and ``force`` is false.
    """
    from shiptrack.io.rosbag import default_start_ns
    from shiptrack.io.run_folder import read_run

    run = read_run(run_dir)
    out = Path(out)
    if out.exists() and not force:
        raise ScenarioError("--out", f"{out} exists; pass --force to replace it")
    c = run.columns
    if "x_meas" not in c or "psi_meas" not in c:
        raise ScenarioError("RUN_DIR", f"{run.path} has no sensor columns (x_meas, psi_meas): "
                            "a continuous-loop run; export a sampled-loop run")
    start = default_start_ns(run.attrs) if start_ns is None else int(start_ns)
    stamps = start + np.round(c["t"] * 1e9).astype(np.int64)
    ok = np.isfinite(c["x_meas"]) & np.isfinite(c["y_meas"])
    lat, lon, alt = ned_to_geodetic(c["x_meas"], c["y_meas"], 0.0, origin=origin)
    lines = [sentence(f"PSTK,ORIGIN,{origin[0]:.9f},{origin[1]:.9f}")]
    counts = {"GGA": 0, "RMC": 0, "HDT": 0, "ROT": 0}
    r_meas = c.get("r_meas")
    for k, s in enumerate(stamps):
        ms = int(round(int(s) / 1e6))
        when = _utc(int(s))
        hms = f"{when:%H%M%S}.{when.microsecond // 1000:03d}"
        if ok[k]:
            la, ns = _latlon(float(lat[k]), "N", "S", 2)
            lo, ew = _latlon(float(lon[k]), "E", "W", 3)
            lines.append(sentence(f"GPGGA,{hms},{la},{ns},{lo},{ew},1,12,0.8,"
                                  f"{float(alt[k]):.3f},M,0.000,M,,", ms))
            lines.append(sentence(f"GPRMC,{hms},A,{la},{ns},{lo},{ew},,,{when:%d%m%y},,,A", ms))
            counts["GGA"] += 1
            counts["RMC"] += 1
        psi = float(c["psi_meas"][k])
        if math.isfinite(psi):
            lines.append(sentence(f"HEHDT,{math.degrees(psi) % 360.0:.3f},T", ms))
            counts["HDT"] += 1
        r = float(r_meas[k]) if r_meas is not None else math.nan
        if math.isfinite(r):
            lines.append(sentence(f"TIROT,{math.degrees(r) * 60.0:.3f},A", ms))
            counts["ROT"] += 1
    text = "\r\n".join(lines) + "\r\n"
    atomic_write(out, lambda tmp: tmp.write_bytes(text.encode("ascii")))
    return counts


def _is_text(data: bytes) -> bool:
    if b"\x00" in data:
        return False
    if not data:
        return True
    odd = sum(1 for b in data if b > 126 or (b < 32 and b not in (9, 10, 13)))
    return odd <= 0.3 * len(data)


def _split_tag(line: str) -> tuple[str | None, str, str | None]:
    """``(tag text or None, sentence, problem or None)`` of one line."""
    if not line.startswith("\\"):
        return None, line, None
    end = line.find("\\", 1)
    if end < 0:
        return None, line, "malformed"
    tag, rest = line[1:end], line[end + 1:]
    body, star, given = tag.rpartition("*")
    if not star or checksum(body) != given.strip().upper():
        return None, rest, "bad_tag_checksum"
    return body, rest, None


def _tag_time(tag: str | None) -> float | None:
    for part in (tag or "").split(","):
        if part.startswith("c:"):
            try:
                value = float(part[2:])
            except ValueError:
                return None
            return value / 1000.0 if len(part[2:].split(".")[0]) >= 13 else value
    return None


def _dm(text: str, hemi: str, width: int, neg: str) -> float:
    deg = float(text[:width])
    minutes = float(text[width:])
    if not (0.0 <= minutes < 60.0) or not text[:width].isdigit():
        raise ValueError(text)
    value = deg + minutes / 60.0
    if hemi not in ("N", "S", "E", "W"):
        raise ValueError(hemi)
    return -value if hemi == neg else value


def _tod(text: str) -> float:
    if len(text) < 6 or not text[:6].isdigit():
        raise ValueError(text)
    h, m, s = int(text[:2]), int(text[2:4]), float(text[4:])
    if h > 23 or m > 59 or not 0.0 <= s < 61.0:
        raise ValueError(text)
    return 3600.0 * h + 60.0 * m + s


#: A GNSS fix ``(t, lat, lon, h)``: s, degrees, degrees, m above the ellipsoid.
_Fix = tuple[float, float, float, float]


def read_nmea(path: str | Path, *, origin: tuple[float, float] | None = None):
    """An NMEA 0183 log as a :class:`~shiptrack.io.replay.MeasurementLog` (with counts).

    ``log.counts`` has ``read:TYPE`` for each sentence used and ``skipped:REASON``
    (``bad_checksum``, ``no_checksum``, ``bad_tag_checksum``, ``unknown:TYPE``,
    ``malformed:TYPE``, ``no_fix:TYPE``, ``untimed:TYPE``, ``duplicate:RMC``,
    ``not_nmea``) for each line skipped.  The origin is ``origin``, else the log's
    ``$PSTK,ORIGIN`` sentence, else its first fix.

    The steps: the file's lines (:func:`_read_lines`), each line checked and split
    (:func:`_parse_line`), the log's date (:func:`_base_day`), the sentences decoded
    in time order (:func:`_decode_sentences`) and the measurements put in the local
    frame (:func:`_measurement_log`).

    Raises
    ------
    ScenarioError
        Naming the file: unreadable, not text, or with no usable sentence.
    """
    path = Path(path)
    counts: dict[str, int] = {}

    def count(key: str) -> None:
        counts[key] = counts.get(key, 0) + 1

    parsed = []  # (tag time, type, fields)
    for raw in _read_lines(path):
        line = raw.strip()
        if not line:
            continue
        entry = _parse_line(line, count)
        if entry is not None:
            parsed.append(entry)
    rec_origin = next((f for _, k, f in parsed if k == "ORIGIN"), None)
    fixes, heads, rates = _decode_sentences(parsed, _base_day(parsed), count)
    if not fixes and not heads and not rates:
        raise ScenarioError(str(path), "holds no usable GGA, RMC, HDT or ROT sentence ("
                            + (", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
                               or "empty") + ")")
    if origin is None:
        origin = rec_origin if rec_origin is not None else (
            (fixes[0][1], fixes[0][2]) if fixes else DEFAULT_ORIGIN)
    return _measurement_log(path, fixes, heads, rates, origin, counts)


def _read_lines(path: Path) -> list[str]:
    """The lines of an NMEA file (read as Latin-1), refused naming the file when it is
    missing, a folder, larger than :data:`_MAX_BYTES` or not text."""
    try:
        if path.stat().st_size > _MAX_BYTES:
            raise ScenarioError(str(path), f"larger than {_MAX_BYTES // 2**20} MiB")
        data = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(str(path), "no such NMEA file") from None
    except IsADirectoryError:
        raise ScenarioError(str(path), "is a folder, not an NMEA log") from None
    if not _is_text(data):
        raise ScenarioError(str(path), "is not a text file (NMEA 0183 is ASCII lines)")
    return data.decode("latin-1").splitlines()


def _parse_line(line: str, count: Callable[[str], None]) -> tuple | None:
    """One stripped, non-empty line as ``(tag time, type, fields)``, or None (counted).

    Checks the TAG block and the sentence's checksum (NMEA 0183 v4.11 sec. 5.2.1) and
    keeps the types of :data:`KNOWN`; ``$PSTK,ORIGIN,LAT,LON`` gives
    ``(None, "ORIGIN", (lat, lon))``.  What is skipped is counted as
    ``skipped:REASON`` through ``count``.
    """
    tag, text, problem = _split_tag(line)
    if problem is not None:
        count(f"skipped:{problem}")
        return None
    if not text.startswith(("$", "!")):
        count("skipped:not_nmea")
        return None
    body, star, given = text[1:].rpartition("*")
    if not star:
        count("skipped:no_checksum")
        return None
    if checksum(body) != given.strip().upper():
        count("skipped:bad_checksum")
        return None
    fields = body.split(",")
    address = fields[0]
    kind = "PSTK" if address == "PSTK" else address[2:] if len(address) == 5 else address
    if kind == "PSTK":
        if len(fields) == 4 and fields[1] == "ORIGIN":
            try:
                recorded = (float(fields[2]), float(fields[3]))
                count("read:PSTK")
                return (None, "ORIGIN", recorded)
            except ValueError:
                count("skipped:malformed:PSTK")
        else:
            count("skipped:unknown:PSTK")
        return None
    if kind not in KNOWN:
        count(f"skipped:unknown:{kind or '?'}")
        return None
    return (_tag_time(tag), kind, fields)


def _base_day(parsed: list[tuple]) -> float:
    """The UNIX time (s) of the midnight of the log's first dated RMC; 0 without one."""
    for _, kind, fields in parsed:
        if kind == "RMC" and len(fields) >= 10 and len(fields[9]) == 6 and fields[9].isdigit():
            d = fields[9]
            try:
                day = _dt.date(2000 + int(d[4:]), int(d[2:4]), int(d[:2]))
            except ValueError:
                continue
            return (day - _dt.date(1970, 1, 1)).days * 86400.0
    return 0.0


def _decode_sentences(parsed: list[tuple], base_day: float, count: Callable[[str], None]
                      ) -> tuple[list[_Fix], list[tuple[float, float]], list[tuple[float, float]]]:
    """The fixes ``(t, lat, lon, h)``, headings ``(t, psi)`` and yaw rates ``(t, r)``.

    A sentence's time is its TAG block's, else (GGA, RMC) its time of day on the log's
    date, a jump back by more than 12 h starting a new day, else (HDT, ROT, VTG) the
    latest timed line's.  Each sentence is counted ``read:TYPE`` or ``skipped:REASON``.
    """
    fixes: list[_Fix] = []
    heads: list[tuple[float, float]] = []
    rates: list[tuple[float, float]] = []
    now: float | None = None
    day, last_tod = 0.0, None
    for tag_t, kind, fields in parsed:
        if kind == "ORIGIN":
            continue
        try:
            t = tag_t
            if kind in ("GGA", "RMC"):
                tod = _tod(fields[1])
                if last_tod is not None and tod < last_tod - 43200.0:
                    day += 86400.0
                last_tod = tod
                if t is None:
                    t = base_day + day + tod
                fix = (_gga_fix(fields, t, count) if kind == "GGA"
                       else _rmc_fix(fields, t, fixes, count))
                now = t
                if fix is None:
                    continue
                fixes.append(fix)
            else:
                if t is None:
                    t = now
                if t is None:
                    count(f"skipped:untimed:{kind}")
                    continue
                if kind == "HDT":
                    heads.append((t, _hdt_heading(fields)))
                elif kind == "ROT":
                    rate = _rot_rate(fields)
                    if rate is None:
                        count("skipped:no_fix:ROT")
                        continue
                    rates.append((t, rate))
                else:  # VTG: speed and course over ground, no observer takes them
                    _check_vtg(fields)
            count(f"read:{kind}")
        except (ValueError, IndexError):
            count(f"skipped:malformed:{kind}")
    return fixes, heads, rates


def _gga_fix(fields: list[str], t: float, count: Callable[[str], None]) -> _Fix | None:
    """A GGA's fix ``(t, lat, lon, h)``, ``h`` the height above the ellipsoid (altitude
    plus geoid separation, m); None (counted ``no_fix``) for quality 0; ValueError when
    malformed."""
    if len(fields) < 12:
        raise ValueError("fields")
    if fields[6] in ("", "0"):
        count("skipped:no_fix:GGA")
        return None
    lat = _dm(fields[2], fields[3], 2, "S")
    lon = _dm(fields[4], fields[5], 3, "W")
    h = (float(fields[9]) if fields[9] else 0.0) + (
        float(fields[11]) if fields[11] else 0.0)
    return (t, lat, lon, h)


def _rmc_fix(fields: list[str], t: float, fixes: list[_Fix],
             count: Callable[[str], None]) -> _Fix | None:
    """An RMC's fix ``(t, lat, lon, h)``, ``h`` the previous fix's (RMC has no height);
    None (counted) for status V or the time of the previous fix; ValueError when
    malformed."""
    if len(fields) < 10:
        raise ValueError("fields")
    if fields[2] != "A":
        count("skipped:no_fix:RMC")
        return None
    lat = _dm(fields[3], fields[4], 2, "S")
    lon = _dm(fields[5], fields[6], 3, "W")
    h = fixes[-1][3] if fixes else 0.0
    if fixes and abs(fixes[-1][0] - t) < 1e-6:
        count("skipped:duplicate:RMC")
        return None
    return (t, lat, lon, h)


def _hdt_heading(fields: list[str]) -> float:
    """An HDT's true heading, degrees to rad; ValueError when malformed."""
    if len(fields) < 3 or fields[2] not in ("T", ""):
        raise ValueError("fields")
    return math.radians(float(fields[1]))


def _rot_rate(fields: list[str]) -> float | None:
    """A ROT's rate of turn, degrees per minute to rad/s (positive to starboard); None
    when its status is not A; ValueError when malformed."""
    if len(fields) < 3:
        raise ValueError("fields")
    if fields[2] != "A":
        return None
    return math.radians(float(fields[1])) / 60.0


def _check_vtg(fields: list[str]) -> None:
    """A VTG's course and speed over ground parse (ValueError if not); neither is kept."""
    if len(fields) < 9:
        raise ValueError("fields")
    float(fields[1] or 0.0)
    float(fields[5] or 0.0)


def _measurement_log(path: Path, fixes: list[_Fix],
                     heads: list[tuple[float, float]], rates: list[tuple[float, float]],
                     origin: tuple[float, float], counts: dict[str, int]):
    """The :class:`~shiptrack.io.replay.MeasurementLog`: fixes to north-east metres
    about ``origin`` (:func:`shiptrack.io.geodesy.geodetic_to_ned`), headings wrapped,
    every time relative to the earliest stamp."""
    from shiptrack.io.replay import MeasurementLog
    from shiptrack.model.dynamics import wrap_angle

    stamps = [f[0] for f in fixes] + [x[0] for x in heads] + [x[0] for x in rates]
    start = min(stamps)
    if fixes:
        arr = np.array(fixes)
        n, e, _ = geodetic_to_ned(arr[:, 1], arr[:, 2], arr[:, 3], origin=origin)
        gnss_t, gnss = arr[:, 0] - start, np.column_stack((n, e))
    else:
        gnss_t, gnss = np.zeros(0), np.zeros((0, 2))

    def series(items: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
        if not items:
            return np.zeros(0), np.zeros(0)
        a = np.array(items)
        return a[:, 0] - start, a[:, 1]

    head_t, head = series(heads)
    rate_t, rate = series(rates)
    return MeasurementLog(
        source=str(path), gnss_t=gnss_t, gnss=gnss, heading_t=head_t,
        heading=np.asarray(wrap_angle(head), dtype=float), yaw_rate_t=rate_t, yaw_rate=rate,
        command=None, command_t=None, command_topic="NMEA 0183 carries no commanded forces",
        scenario=None, origin=(float(origin[0]), float(origin[1])),
        start_time_ns=int(round(start * 1e6)) * 1000, counts=counts)


def describe_counts(counts: dict[str, Any]) -> str:
    """One line: the sentences read and those skipped, by kind."""
    read = ", ".join(f"{k[5:]} {v}" for k, v in sorted(counts.items()) if k.startswith("read:"))
    skipped = ", ".join(f"{k[8:]} {v}" for k, v in sorted(counts.items())
                        if k.startswith("skipped:"))
    return f"read {read or 'nothing'}; skipped {skipped or 'nothing'}"
