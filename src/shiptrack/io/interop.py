"""``shiptrack export-bag``, ``export-nmea`` and ``replay``: the command-line side of the logs.

The work is in :mod:`shiptrack.io.rosbag`, :mod:`shiptrack.io.nmea` and
:mod:`shiptrack.io.replay`; this module checks arguments, prints what was done
and returns the exit code (docs/interop.md).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from shiptrack.io.schema import ScenarioError

__all__ = ["main_interop", "read_log", "MCAP_MAGIC"]

log = logging.getLogger("shiptrack.cli")

#: The first bytes of an MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _origin(text: str | None, default: Any = None):
    from shiptrack.io.geodesy import DEFAULT_ORIGIN, parse_origin

    if text is None:
        return DEFAULT_ORIGIN if default is None else default
    try:
        return parse_origin(text)
    except ValueError as exc:
        raise ScenarioError("--origin", str(exc)) from None


def _need(module: str) -> None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ScenarioError(module, "is not installed; pip install 'shiptrack[interop]'")


def read_log(path: Path, *, topics: dict[str, str] | None = None, origin=None):
    """A bag (a ``.mcap`` file or a rosbag2 folder) or an NMEA log, by what the path holds."""
    path = Path(path)
    if not path.exists():
        raise ScenarioError(str(path), "no such file or folder")
    if path.is_dir():
        _need("rosbags")
        from shiptrack.io.rosbag import read_bag

        return read_bag(path, topics=topics, origin=origin)
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head == MCAP_MAGIC or path.suffix.lower() == ".mcap":
        _need("rosbags")
        _need("mcap")
        from shiptrack.io.rosbag import read_bag

        return read_bag(path, topics=topics, origin=origin)
    if head.startswith(b"SQLite format") or path.suffix.lower() == ".db3":
        raise ScenarioError(str(path), "is a rosbag2 sqlite3 storage file; give its bag folder "
                            "(the one holding metadata.yaml)")
    if topics:
        raise ScenarioError("--topic", f"{path} is an NMEA log, which has no topics")
    from shiptrack.io.nmea import read_nmea

    return read_nmea(path, origin=origin)


def _topics(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, eq, topic = item.partition("=")
        if not eq or key not in ("gnss", "imu", "tau_cmd") or not topic.startswith("/"):
            raise ScenarioError("--topic", f"{item!r}: expected STREAM=/topic with STREAM one "
                                "of gnss, imu, tau_cmd")
        out[key] = topic
    return out


def _check_out(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        try:
            ours = "observer" in json.loads((out / "summary.json").read_text())
        except (OSError, ValueError, TypeError):
            ours = False
        if not ours:
            raise ScenarioError("--out", f"{out} is not empty and holds no replay; pass --force "
                                "or choose another --out")


def main_interop(args) -> int:
    """Run ``export-bag``, ``export-nmea`` or ``replay``; the exit code (0)."""
    if args.command == "export-bag":
        _need("rosbags")
        from shiptrack.io.rosbag import export_bag

        counts = export_bag(args.run_dir, args.out, fmt=args.format,
                            origin=_origin(args.origin), force=args.force)
        log.info(f"wrote {args.out}: " + ", ".join(f"{t} {n}" for t, n in counts.items()))
        return 0
    if args.command == "export-nmea":
        from shiptrack.io.nmea import export_nmea

        counts = export_nmea(args.run_dir, args.out, origin=_origin(args.origin),
                             force=args.force)
        log.info(f"wrote {args.out}: " + ", ".join(f"{t} {n}" for t, n in counts.items()))
        return 0
    from shiptrack.io.nmea import describe_counts
    from shiptrack.io.replay import replay, replay_observer, write_replay

    _check_out(args.out, args.force)
    origin = _origin(args.origin) if args.origin is not None else None
    mlog = read_log(args.log, topics=_topics(args.topic), origin=origin)
    if any(k.startswith(("read:", "skipped:")) for k in mlog.counts):
        log.info(f"{args.log}: {describe_counts(mlog.counts)}")
    observer, model, keys = replay_observer(mlog, args.observer, scenario=args.scenario,
                                            overrides=args.overrides)
    result = replay(mlog, observer, actuator_model=model, zero_force=args.zero_force,
                    observer_type=args.observer, source_keys=keys)
    paths = write_replay(result, args.out)
    s = result.summary
    log.info(f"replay {args.observer}: {s['ticks']} ticks of {s['period_s']:g} s, "
             f"t {s['t_start_s']:.6g}..{s['t_end_s']:.6g} s; measurements used "
             + ", ".join(f"{k} {v}" for k, v in s["measurements_used"].items())
             + f"; force {s['force']}")
    log.info(f"  wrote {args.out}/ ({', '.join(p.name for p in paths)})")
    return 0
