"""The ``shiptrack`` command line: a thin layer over the library.

Exit codes: 0 for a run that ended ``ok``, 1 for a run that ended with another
status, 2 for bad input (one line on stderr naming the key or file, no traceback),
3 for an I/O or environment failure (disk full, permission; the line names the path),
4 for an internal error (a bug: one line, the traceback in a log file under
``~/.cache/shiptrack/logs``, or on stderr with ``-v``), 130 for Ctrl-C (one line).
Messages go through the ``shiptrack`` logger to stdout (``-q``: errors only, ``-v``:
debugging detail); progress bars go to stderr on a terminal (:mod:`shiptrack.progress`).
"""

from __future__ import annotations

import argparse
import logging
import os
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["main"]

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_ENVIRONMENT, EXIT_INTERNAL, EXIT_INTERRUPTED = 3, 4, 130

log = logging.getLogger("shiptrack.cli")

_Command = Callable[..., argparse.ArgumentParser]
"""``command(name, summary, details="")`` of :func:`_build_parser`: adds one subcommand's parser."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _common() -> argparse.ArgumentParser:
    """``-q``/``-v``, accepted before or after the subcommand."""
    common = argparse.ArgumentParser(add_help=False)
    group = common.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                       help="print only errors (no progress bars, no summary)")
    group.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                       help="also print debugging detail")
    return common


def _engine_flag(parser: argparse.ArgumentParser) -> None:
    """``--engine``: the ``simulation.engine`` key of every run (see :func:`_apply_engine`)."""
    from shiptrack.sim.options import ENGINES

    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help="the engine of every run, the key simulation.engine: 'fast' the "
                        "compiled path, 'reference' the readable scipy loop, 'auto' (the "
                        "default) the compiled path where it covers the scenario")


def _apply_engine(args: argparse.Namespace) -> None:
    """Turn ``--engine E`` into the override ``simulation.engine="E"`` (a different
    ``--set simulation.engine=...`` beside it is an error naming both)."""
    engine = getattr(args, "engine", None)
    if engine is None:
        return
    from shiptrack.io.scenario import parse_override
    from shiptrack.io.schema import ScenarioError

    for text in args.overrides:
        key, value = parse_override(text)
        if key == "simulation.engine" and value != engine:
            raise ScenarioError("--engine", f"{engine!r} and --set simulation.engine={value!r} "
                                "disagree; give one")
    args.overrides.append(f'simulation.engine="{engine}"')


def _build_parser() -> argparse.ArgumentParser:
    """The ``shiptrack`` parser: the top-level options, then one ``_add_*_parser`` helper
    per subcommand (:func:`_interop_commands` for the three interop ones), in the order
    ``shiptrack --help`` lists them.

    Each helper receives ``command(name, summary, details="")``, which adds a subcommand
    with the shared ``-q``/``-v`` options and a description built from its summary, and
    adds that subcommand's arguments.
    """
    common = _common()
    parser = _Parser(
        prog="shiptrack", parents=[common],
        description="Output-feedback tracking control of surface ships: simulate, plot, "
        "benchmark.  Exit codes: 0 ok, 1 a run or a check failed (a run ended without "
        "reaching t_final, check-block found a broken contract, bench --check missed a "
        "target), 2 bad input, 3 I/O or environment failure, 4 internal error, 130 "
        "interrupted (Ctrl-C).",
    )
    from shiptrack import __version__

    parser.add_argument("--version", action="version", version=f"shiptrack {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser,
                                metavar="COMMAND")

    def command(name: str, summary: str, details: str = "") -> argparse.ArgumentParser:
        return sub.add_parser(name, help=summary, parents=[common],
                              description=summary[0].upper() + summary[1:] + "."
                              + (f"  {details}" if details else ""))

    _add_run_parser(command)
    _add_compile_parser(command)
    _add_export_fmu_parser(command)
    _add_scenarios_parser(command)
    _add_show_parser(command)
    _add_bench_parser(command)
    _add_robustness_parser(command)
    _add_sweep_parser(command)
    _add_sweep_report_parser(command)
    _add_compare_parser(command)
    _add_design_parser(command)
    _add_tune_parser(command)
    _add_check_block_parser(command)
    _interop_commands(command)
    _add_animate_parser(command)
    _add_controllers_parser(command)
    return parser


def _add_run_parser(command: _Command) -> None:
    """``shiptrack run``: simulate one scenario into an output folder."""
    run = command(
        "run", "simulate a scenario and write CSV, NetCDF, JSON and figures",
        "Writes timeseries.csv, timeseries.nc (units and provenance), summary.json and "
        "PNG figures into --out (default out/<scenario>, named after the file or the "
        "built-in).  Refuses to overwrite a folder it did not write, or one written from "
        "another scenario, unless --force.",
    )
    run.add_argument("scenario", help="built-in name (see 'shiptrack scenarios') or a .toml path")
    run.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override a key with a TOML literal, e.g. --set controller.k2=-10 "
        "--set 'controller.feedback=\"full-state\"'",
    )
    run.add_argument("--out", type=Path, default=None,
                     help="output directory (default: out/<scenario file stem or built-in name>)")
    run.add_argument("--force", action="store_true",
                     help="overwrite an output folder written from another scenario, or not "
                     "by shiptrack")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    _engine_flag(run)
    run.add_argument("--plant-fmu", type=Path, default=None, metavar="FMU",
                     help="an FMI 2.0 co-simulation FMU as the plant (e.g. from 'shiptrack "
                     "export-fmu SCENARIO --block plant'): the scenario's controller, observer "
                     "and allocator step it at the controller period, on the readable "
                     "sampled loop only (not --engine fast; docs/fmi.md)")


def _add_compile_parser(command: _Command) -> None:
    """``shiptrack compile``: fill numba's cache (no arguments)."""
    command("compile", "compile the fast paths into numba's cache now",
            "About 12 s for the continuous loop and 20-30 s for the sampled-data loop, once "
            "per install; otherwise the first run that needs it compiles it in the "
            "foreground. Also repairs a corrupt cache.")


def _add_export_fmu_parser(command: _Command) -> None:
    """``shiptrack export-fmu``: a scenario's plant or controller as an FMU."""
    fmu = command(
        "export-fmu", "write a scenario's plant or controller as an FMI 2.0 co-simulation FMU",
        "--block controller: the controller with its observer (inputs the measured position "
        "and heading and the reference, output the commanded tau, parameters the gains); "
        "--block plant: the vessel with its environment, actuators and sensors (input tau, "
        "outputs eta, nu and the measurements).  With a thruster layout the controller FMU "
        "also allocates and outputs per-thruster commands (thrust_cmd_k, angle_cmd_k), which "
        "the plant FMU, holding the thrusters' dynamics, takes.  The FMU runs its Python in "
        "the host: it needs a host that can start Python with shiptrack installed (fmpy, "
        "Python masters), not a pure C host (docs/fmi.md).  Needs the fmi extra.",
    )
    fmu.add_argument("scenario", help="built-in name (see 'shiptrack scenarios') or a .toml path")
    fmu.add_argument("--block", choices=("controller", "plant"), required=True,
                     help="what the FMU holds")
    fmu.add_argument("--out", type=Path, required=True, help="the .fmu file to write")
    fmu.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a scenario key (as for run)")


def _add_scenarios_parser(command: _Command) -> None:
    """``shiptrack scenarios``: list the built-ins (no arguments)."""
    command("scenarios", "list the built-in scenarios with their descriptions")


def _add_show_parser(command: _Command) -> None:
    """``shiptrack show``: print a built-in scenario's TOML."""
    show = command("show", "print a built-in scenario's TOML",
                   "Save it to a file, edit it, and run it with 'shiptrack run FILE'.")
    show.add_argument("name", help="a built-in scenario name (see 'shiptrack scenarios')")


def _add_bench_parser(command: _Command) -> None:
    """``shiptrack bench``: the benchmark and its targets."""
    bench = command("bench", "benchmark the compiled path against scipy and C/CVODE",
                    "Prints the figures and whether each target is met; --out writes them as "
                    "JSON; --check exits 1 when a target is missed.  The C/CVODE reference "
                    "is built from bench/closed_loop_cvode.c of a source checkout (or "
                    "$SHIPTRACK_BENCH_DIR) with gcc and SUNDIALS, and skipped, saying so, "
                    "without them.")
    bench.add_argument("--quick", action="store_true", help="a short run (for tests)")
    bench.add_argument("--out", default=None, help="JSON file to write")
    bench.add_argument("--check", action="store_true",
                       help="exit 1 when a target is missed (each is printed [met] or "
                       "[NOT met]); without it the exit is 0 once the figures are printed")
    bench.add_argument("--only", choices=("realistic", "work-precision", "nmpc", "step"),
                       default=None,
                       help="run one section: realistic = the sampled-data loop, readable "
                       "against compiled, and its batches (about 3 min); work-precision = "
                       "error against time for the fast path, C/CVODE and scipy over rtol "
                       "1e-6..1e-12; nmpc = the NMPC law's solve time per tick and "
                       "constraint violations at horizons 20 and 40 (the mpc extra); "
                       "step = p50 and p99 latency of one real-time step "
                       "(shiptrack.sim.realtime), compiled "
                       "and readable, for atan + filter, EKF + PD and EKF + NMPC")


def _add_robustness_parser(command: _Command) -> None:
    """``shiptrack robustness``: the k2 trade-off sweeps and tables."""
    rob = command("robustness",
                  "measure the k2 trade-off: noise, disturbance, saturation, model error",
                  "Runs the sweep specs shipped in shiptrack/sweeps/robustness-*.toml "
                  "(resumable, into --work) and prints the tables, with intervals, and the "
                  "findings generated from them; --out FILE writes them (docs/robustness.md "
                  "is generated with --out docs/robustness.md).")
    rob.add_argument("--quick", action="store_true", help="a tiny set of sweeps (for tests)")
    rob.add_argument("--out", default=None, help="markdown file to write (default: print only)")
    rob.add_argument("--workers", type=int, default=None,
                     help="sweep worker processes (default: all cores)")
    rob.add_argument("--work", default=None, help="folder of the sweeps, one per table "
                     "(default: out/robustness, out/robustness-quick with --quick)")


def _add_sweep_parser(command: _Command) -> None:
    """``shiptrack sweep``: run (or resume) a sweep spec."""
    swp = command("sweep", "run a sweep spec: a grid or random samples of keys, times seeds",
                  "The spec (TOML, docs/sweeps.md) names a base scenario, a [grid] and/or "
                  "[random] keys and a number of seeds per point.  Each finished chunk of runs "
                  "is committed atomically as a Parquet part in --out; a sweep killed at any "
                  "point continues with --resume, running only what is missing.  Read the "
                  "result with shiptrack.sweep.load(DIR).")
    swp.add_argument("spec", help="the sweep spec, a .toml file")
    swp.add_argument("--out", type=Path, required=True, help="the sweep's folder")
    swp.add_argument("--workers", type=int, default=None,
                     help="local worker processes (default: the cores); each runs cores // "
                     "workers numba threads")
    swp.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                     help="run the chunks on a Dask distributed cluster (pip install -e "
                     "'.[dask]')")
    swp.add_argument("--resume", action="store_true",
                     help="continue the sweep in --out (same spec): run only the missing runs")


def _add_sweep_report_parser(command: _Command) -> None:
    """``shiptrack sweep-report``: statistics and figures of a finished sweep."""
    srep = command("sweep-report", "summarise a finished sweep: statistics, heat maps, bands",
                   "Writes DIR/report/: summary.csv and summary.md (mean, std, quantiles, "
                   "bootstrap 95 % intervals and failure rate per point) and figures (heat "
                   "maps for a two-key grid, lines with bands for one key, histograms for "
                   "random samples).")
    srep.add_argument("dir", type=Path, help="the sweep's folder (shiptrack sweep --out)")
    srep.add_argument("--metric", action="append", default=None,
                      help="metric to draw (base name such as rms_e, or a column); repeatable; "
                      "default rms_e")


def _add_compare_parser(command: _Command) -> None:
    """``shiptrack compare``: several controllers on one scenario, same seeds."""
    cmp_ = command("compare", "run several controllers on one scenario with the same seeds",
                   "Each controller name (shiptrack controllers) is a documented set of "
                   "scenario overrides, so each row equals a separate 'shiptrack run' with "
                   "them.  Every controller runs the same seeds; --seeds N runs N derived "
                   "seeds each (a scenario without randomness runs once).  Writes "
                   "comparison.csv (one row per controller and seed), comparison.md (mean and "
                   "95 % intervals, paired differences against atan-output or --against, a "
                   "verdict) and "
                   "overlaid error, command and x-y figures into --out.  Exit 0 once they are "
                   "written, also when some runs ended not ok (the tables count them).")
    cmp_.add_argument("scenario", help="built-in name (see 'shiptrack scenarios') or a .toml path")
    cmp_.add_argument("--controllers", required=True, metavar="NAME,NAME,...",
                      help="comma-separated controller names (see 'shiptrack controllers')")
    cmp_.add_argument("--seeds", type=int, default=None, metavar="N",
                      help="seeds per controller, the same for every controller (default: "
                      "one run on the scenario's own seeds)")
    cmp_.add_argument("--batch-seed", type=int, default=0, metavar="S",
                      help="the seed the per-run seeds are derived from (default 0)")
    cmp_.add_argument("--set", dest="overrides", action="append", default=[],
                      metavar="KEY=VALUE", help="override a key for every controller, as in "
                      "'shiptrack run'")
    cmp_.add_argument("--tuning", default=None, choices=("tuned", "bandwidth", "scenario"),
                      help="the gains every controller runs with, the words of "
                      "controller.tuning: 'tuned' (the stored gains of shiptrack tune), "
                      "'bandwidth' (the rule), 'scenario' (the scenario's keys); default: "
                      "'tuned' for each controller with stored gains for this scenario, else "
                      "the name's own (docs/tuning.md)")
    cmp_.add_argument("--tune", action="store_true",
                      help="tune every controller on this scenario first (shiptrack tune with "
                      "a small budget: 2 tuning and 4 held-out seeds, grid 4, 2 refinement "
                      "evaluations per parameter; NMPC keeps its nmpc.* weights)")
    cmp_.add_argument("--against", default=None, metavar="NAME",
                      help="the controller the paired differences and the verdict are taken "
                      "against, one of --controllers (default: atan-output when compared, "
                      "else the first name)")
    cmp_.add_argument("--out", type=Path, required=True, help="output directory")
    _engine_flag(cmp_)
    cmp_.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _add_design_parser(command: _Command) -> None:
    """``shiptrack design``: choose k2 (and the controller rate) by the design cost."""
    des = command("design", "choose k2 (and a sampled scenario's controller rate) by a stated cost",
                  "Writes design.json (certified_k2_max, empirical_k2_max, recommended_k2 with "
                  "margins, tuning and held-out performance, paired differences against the "
                  "paper's and the scenario's gain), design.md and figures (bounds and cost, "
                  "trade-off, held-out) into --out; the grid sweeps go to --out/sweeps.  "
                  "docs/design.md.")
    des.add_argument("scenario", help="built-in name (see 'shiptrack scenarios') or a .toml path")
    des.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a key on every run, as in 'shiptrack run'")
    des.add_argument("--out", type=Path, required=True, help="output directory")
    _engine_flag(des)
    des.add_argument("--seeds", type=int, default=6, metavar="N",
                     help="tuning seeds per gain (default 6)")
    des.add_argument("--held-out", type=int, default=12, metavar="N",
                     help="held-out seeds per compared gain (default 12)")
    des.add_argument("--grid", type=int, default=8, metavar="N",
                     help="gains on the coarse log|k2| grid (default 8)")
    des.add_argument("--rates", type=int, default=3, choices=(1, 3),
                     help="controller rates of a sampled scenario: 3 (half, same, double; "
                     "default) or 1")
    des.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _add_tune_parser(command: _Command) -> None:
    """``shiptrack tune``: tune one controller's free parameters."""
    tun = command("tune", "tune one controller's free parameters on a scenario by the design cost",
                  "Tunes a controller name of 'shiptrack controllers' (the atan law: k2 by "
                  "'shiptrack design'; PD, PID, backstepping: the bandwidth per axis and the "
                  "damping; an observer: its bandwidth; NMPC: its error weight) by the cost "
                  "of docs/design.md on seeded tuning runs, under the scenario's thrusters "
                  "and rate, and compares the tuned gains with the bandwidth rule's on "
                  "held-out seeds.  Writes tune.json (the gains as scenario keys, the "
                  "evidence), tune.md and tune-path.png into --out; docs/tuning.md.")
    tun.add_argument("scenario", help="built-in name (see 'shiptrack scenarios') or a .toml path")
    tun.add_argument("--controller", required=True, metavar="NAME",
                     help="a controller name (see 'shiptrack controllers')")
    tun.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a key on every run, as in 'shiptrack run'")
    tun.add_argument("--out", type=Path, required=True, help="output directory")
    _engine_flag(tun)
    tun.add_argument("--seeds", type=int, default=4, metavar="N",
                     help="tuning seeds per point (default 4)")
    tun.add_argument("--held-out", type=int, default=8, metavar="N",
                     help="held-out seeds for the tuned and the rule's gains (default 8)")
    tun.add_argument("--grid", type=int, default=6, metavar="N",
                     help="values of the coarse grid's bandwidth factor (default 6)")
    tun.add_argument("--refine", type=int, default=4, metavar="N",
                     help="cost evaluations per parameter in the refinement (default 4)")
    tun.add_argument("--passes", type=int, default=1, metavar="N",
                     help="sweeps of the refinement over every parameter (default 1)")
    tun.add_argument("--samples", type=int, default=16, metavar="N",
                     help="scrambled Sobol points around the rule after the grid (default 16)")
    tun.add_argument("--t-final", type=float, default=None, metavar="S",
                     help="a shorter horizon for the tuning runs (s; NMPC)")
    tun.add_argument("--no-figures", action="store_true", help="skip the PNG figure")


def _add_check_block_parser(command: _Command) -> None:
    """``shiptrack check-block``: check a controller or observer against its contract."""
    chk = command("check-block", "check a controller or observer against its contract",
                  "Builds the block NAME (built-in or an installed plugin, shiptrack "
                  "controllers) as a scenario does, with its parameters' defaults, and checks "
                  "its members, shapes, dtypes, finite outputs on random valid inputs, purity, "
                  "its parameter schema and, when it has one, that its compiled form equals its "
                  "readable form (docs/plugins.md). Exit 1 when a check fails, naming the member.")
    chk.add_argument("name", metavar="NAME", help="controller.type or observer.type value")
    chk.add_argument("--scenario", default="realistic-monohull",
                     help="scenario that supplies the vessel, reference and period "
                     "(default realistic-monohull)")
    chk.add_argument("--trials", type=int, default=20, help="random inputs (default 20)")
    chk.add_argument("--seed", type=int, default=0, help="seed of the random inputs")


def _add_animate_parser(command: _Command) -> None:
    """``shiptrack animate``: a run folder as a GIF or MP4."""
    ani = command("animate", "animate a run folder as a GIF or MP4",
                  "A top-down view (north up, east right) of the hull drawn to the vessel's "
                  "length and beam at its heading, the reference as a ghost hull, the track so "
                  "far, the applied force (and, with a thruster layout, each thruster's), the "
                  "mission's waypoints and the time.  Frame i shows t0 + i * speed / fps.  GIF "
                  "needs only pillow; MP4 needs the animation extra (pip install "
                  "'shiptrack[animation]').  docs/animation.md.")
    ani.add_argument("run_dir", metavar="RUN_DIR", type=Path,
                     help="a run folder written by 'shiptrack run --out'")
    ani.add_argument("--out", type=Path, required=True,
                     help="the file to write: .gif (pillow) or .mp4 (the animation extra)")
    ani.add_argument("--fps", type=float, default=10.0,
                     help="frames per second of the video (default 10)")
    ani.add_argument("--speed", type=float, default=10.0,
                     help="seconds of run per second of video, a real-time factor (default 10)")
    ani.add_argument("--dpi", type=float, default=100.0,
                     help="pixels per inch of the 6.4 x 6.4 in frame (default 100: 640 x 640)")
    ani.add_argument("--length", type=float, default=None, metavar="M",
                     help="the hull's length, m (default: the vessel's [dimensions])")
    ani.add_argument("--beam", type=float, default=None, metavar="M",
                     help="the hull's beam, m (default: the vessel's [dimensions])")


def _add_controllers_parser(command: _Command) -> None:
    """``shiptrack controllers``: list the controller names (no arguments)."""
    command("controllers", "list the controller names of 'shiptrack compare'",
            "Each name is a set of scenario overrides; the list gives them, the loops the "
            "name applies to and what it is.")


def _interop_commands(command) -> None:
    """``export-bag``, ``export-nmea`` and ``replay`` (docs/interop.md; the interop extra)."""
    origin = ("latitude,longitude of the local frame's origin, degrees WGS 84 (default "
              "63.4389,10.3995, the NTNU basin in Trondheim)")
    bag = command("export-bag", "write a run folder as a ROS 2 bag (MCAP or rosbag2 sqlite3)",
                  "Standard messages: nav_msgs/Odometry of the ship and the reference, "
                  "geometry_msgs/WrenchStamped of the commanded, applied and environmental "
                  "forces, sensor_msgs/NavSatFix of the GNSS, sensor_msgs/Imu of the compass "
                  "and gyro, the scenario as a std_msgs/String; frames map (ENU) and "
                  "base_link (FLU) of REP 103 (docs/interop.md).")
    bag.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a 'shiptrack run' folder")
    bag.add_argument("--out", type=Path, required=True,
                     help="FILE.mcap (one MCAP file), or a rosbag2 folder (FILE.db3 or no "
                     "extension: sqlite3)")
    bag.add_argument("--format", choices=("mcap", "sqlite3"), default=None,
                     help="storage, when the extension does not say")
    bag.add_argument("--origin", default=None, metavar="LAT,LON", help=origin)
    bag.add_argument("--force", action="store_true", help="replace --out if it exists")
    nmea = command("export-nmea", "write a run folder's GNSS, compass and gyro as NMEA 0183",
                   "GGA and RMC per GNSS fix, HDT per heading, ROT per gyro sample, each with "
                   "a TAG block time stamp (docs/interop.md).")
    nmea.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a 'shiptrack run' folder")
    nmea.add_argument("--out", type=Path, required=True, help="the .nmea file to write")
    nmea.add_argument("--origin", default=None, metavar="LAT,LON", help=origin)
    nmea.add_argument("--force", action="store_true", help="replace --out if it exists")
    rep = command("replay", "feed a recorded bag's or NMEA log's measurements through an observer",
                  "Reads GNSS, heading, yaw rate and (from a bag) the commanded forces, runs "
                  "the observer offline as the sampled loop does, and writes its estimates "
                  "like a run into --out (timeseries.csv, timeseries.nc, summary.json).  The "
                  "gains are the recorded scenario's, or --scenario's, with --set on top.  "
                  "Exit 2 for a log without commanded forces and a model-based observer "
                  "(ekf, passive) unless --zero-force (docs/interop.md).")
    rep.add_argument("log", type=Path, metavar="BAG_OR_NMEA",
                     help="a .mcap file, a rosbag2 folder, or an NMEA 0183 log")
    rep.add_argument("--observer", required=True, choices=("ekf", "passive", "high-gain"),
                     help="the observer to run")
    rep.add_argument("--out", type=Path, required=True, help="output directory")
    rep.add_argument("--scenario", default=None,
                     help="built-in name or .toml path giving the vessel and gains (default: "
                     "the one the bag records; required for NMEA)")
    rep.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a key, e.g. --set "
                     "'observer.bandwidth=[0.5,0.5,1.0]'")
    rep.add_argument("--origin", default=None, metavar="LAT,LON",
                     help="origin of the local frame (default: the log's recorded one, else "
                     "its first fix)")
    rep.add_argument("--topic", action="append", default=[], metavar="STREAM=TOPIC",
                     help="a bag's topic for gnss, imu or tau_cmd (default /shiptrack/...)")
    rep.add_argument("--zero-force", action="store_true",
                     help="feed a model-based observer zero force when the log has no "
                     "commands (a model error: say so when reporting)")
    rep.add_argument("--force", action="store_true",
                     help="write into a non-empty --out not written by replay")


def _engine_line(scenario, result) -> str:
    """Which simulator ran, and why (the ``auto`` engine picks one)."""
    from shiptrack.sim.labelled import engine_label

    line = engine_label(result)
    if scenario.sampled is not None:
        why = result.stats.get("engine_reason")
        return line + (f"; {why}" if why else "")
    if result.stats.get("method") == "radau5-compiled":
        return line
    if scenario.options.engine == "auto":
        from shiptrack.sim.compiled import available, unsupported

        why = unsupported(scenario)
        if why is not None:
            line += f"; the fast path does not cover this scenario: {why}"
        elif not available():
            line += "; numba is not installed, so the fast path is off"
    return line


def _source(arg: str) -> tuple[str, str]:
    """``(identity, default folder name)`` of the scenario argument."""
    from shiptrack.io.scenario import builtin_names

    path = Path(arg)
    if arg in builtin_names() and not path.exists():
        return f"builtin:{arg}", arg
    return str(path.resolve()), path.stem or "run"


def _prepare_out(out: Path, source: str, force: bool) -> None:
    """Check ``out`` before simulating: ours to overwrite (else ScenarioError, exit 2),
    and writable (else OSError naming it, exit 3: an I/O failure)."""
    from shiptrack.io.output import LOCK, MARKER, read_marker
    from shiptrack.io.schema import ScenarioError

    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    if out.is_dir() and any(p.name != LOCK for p in out.iterdir()) and not force:
        marker = read_marker(out)
        if marker is None:
            raise ScenarioError(
                "--out", f"{out} is not empty and was not written by 'shiptrack run' (no "
                f"{MARKER}); pass --force to overwrite it, or choose another --out")
        if marker.get("source") != source:
            raise ScenarioError(
                "--out", f"{out} holds the outputs of {marker.get('source')}, not of {source}; "
                "pass --force to overwrite them, or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:  # an I/O failure (exit 3, README), not bad input
        raise OSError(exc.errno, f"--out: cannot write there: {exc.strerror or exc}",
                      str(out)) from None


def _run(args: argparse.Namespace) -> int:
    from shiptrack.io.scenario import load_scenario

    start = time.perf_counter()
    scenario = load_scenario(args.scenario, args.overrides)
    if getattr(args, "plant_fmu", None) is not None:
        _check_plant_fmu(args.plant_fmu, scenario)
    source, stem = _source(args.scenario)
    out = args.out if args.out is not None else Path("out") / stem
    _prepare_out(out, source, args.force)
    from shiptrack.io.figure_worker import FigureWorker
    from shiptrack.io.output import FolderBusy, lock_folder
    from shiptrack.io.schema import ScenarioError

    try:
        with lock_folder(out):
            # The helper imports matplotlib on another core while this process simulates.
            worker = None if args.no_figures else FigureWorker.start()
            try:
                return _run_with(args, start, scenario, out, worker, source)
            finally:
                if worker is not None:
                    worker.close()
    except FolderBusy as exc:
        raise ScenarioError("--out", str(exc)) from None


def _run_with(args: argparse.Namespace, start: float, scenario, out: Path, worker,
              source: str) -> int:
    from shiptrack.progress import bar
    from shiptrack.sim.engine import simulate

    name = scenario.name or args.scenario
    from shiptrack.studies.threshold import gain_advice

    advice = gain_advice(scenario)  # k2 outside the certified range (docs/gains.md)
    if advice is not None:
        (log.warning if advice[0] == "warning" else log.info)(advice[1])
    from shiptrack.sim.work import estimate

    work = estimate(scenario)
    if work.long:  # long legitimate work: say so before it starts
        log.info(f"{name}: {work.describe()}")
    with bar(f"simulating {name}", scenario.options.t_final, unit="s") as progress:
        result = (simulate(scenario, progress=progress)
                  if getattr(args, "plant_fmu", None) is None
                  else _fmu_plant_run(scenario, args.plant_fmu))
    from shiptrack.io.output import write_run

    summary = write_run(result, out, figures=not args.no_figures, worker=worker, source=source)
    total = time.perf_counter() - start
    e = summary["final_error"]
    settle = summary["settling_time_s"]
    log.info(f"{name}: {result.status.value}: {result.message}")
    from shiptrack.sim.labelled import controller_label

    log.info(f"  vessel {scenario.vessel.name}, {controller_label(scenario)}, "
             f"t_end = {summary['t_end_s']:.6g} s")
    from shiptrack.io.report import settling_text

    t0, t_end = float(result.t[0]), float(summary["t_end_s"])
    log.info("  settling time (s): "
             + ", ".join(f"{k} {settling_text(v, t0, t_end)}" for k, v in settle.items()))
    log.info(
        f"  final error: x {e['x_m']:.3e} m, y {e['y_m']:.3e} m, psi {e['psi_rad']:.3e} rad"
    )
    for rec in (summary.get("thrusters") or {}).get("per_thruster", []):
        log.info("  " + _thruster_line(rec))
    log.info(f"  engine: {_engine_line(scenario, result)}")
    log.info(f"  wrote {out}/ (timeseries.csv, timeseries.nc, summary.json"
             f"{', figures' if not args.no_figures else ''}) in {total:.2f} s")
    # No background compiler: a run that needs the compiled engine compiled it in the
    # foreground (sim/compiled/policy.py ensure_compiled), so the engine, and the bytes
    # written, depend on the scenario alone, not on the state of numba's cache.
    return EXIT_OK if result.success else EXIT_RUN_FAILED


def _check_plant_fmu(path: Path, scenario) -> None:
    """``run --plant-fmu``: a sampled scenario on the readable loop and an FMU that fits
    it (else ScenarioError, exit 2, naming the option or the file and the cause)."""
    from shiptrack.io.schema import ScenarioError
    from shiptrack.sim.fmu_plant import check_plant_fmu

    if scenario.sampled is None:
        raise ScenarioError("--plant-fmu", "an FMU plant runs in the sampled-data loop; the "
                            "scenario's simulation.loop is not \"sampled\"")
    if scenario.options.engine == "fast":
        raise ScenarioError("--engine", "fast (the compiled loop) cannot step a --plant-fmu "
                            "FMU, which runs on the readable loop only; give --engine "
                            "reference or auto, or leave --engine out")
    try:
        check_plant_fmu(path, scenario)
    except ImportError as exc:  # fmpy missing: the environment, exit 3
        raise OSError(2, str(exc), "fmpy") from None
    except ValueError as exc:
        raise ScenarioError("--plant-fmu", str(exc).removeprefix("fmu: ")) from None


def _fmu_plant_run(scenario, path: Path):
    """The scenario's controller side against the plant FMU at ``path`` (a run result)."""
    from dataclasses import replace

    from shiptrack.sim.fmu_plant import simulate_scenario_fmu_plant

    return replace(simulate_scenario_fmu_plant(scenario, path), scenario=scenario)


def _animate(args: argparse.Namespace) -> int:
    """``shiptrack animate``: a run folder as GIF or MP4 (exit 2 for a bad folder, an
    unknown suffix, a bad option or a missing extra)."""
    from shiptrack.io.schema import ScenarioError

    suffix = args.out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ScenarioError("--out", f"must end in .gif or .mp4, got {str(args.out)!r}")
    for name in ("fps", "speed", "dpi"):
        value = getattr(args, name)
        if not (value > 0 and value < float("inf")):
            raise ScenarioError(f"--{name}", f"must be a finite number > 0, got {value!r}")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ScenarioError("--out", "writing MP4 needs the 'animation' extra "
                                "(imageio-ffmpeg, which carries ffmpeg): pip install "
                                "'shiptrack[animation]'; or write a .gif, which needs only "
                                "pillow") from None
    if not args.out.parent.is_dir():
        raise OSError(2, "--out: no such folder", str(args.out.parent))
    start = time.perf_counter()
    from shiptrack.io.run_folder import RunFolderError, animation_data

    try:
        data = animation_data(args.run_dir, length=args.length, beam=args.beam)
    except RunFolderError as exc:
        raise ScenarioError("RUN_DIR", str(exc)) from None
    except ValueError as exc:
        raise ScenarioError(str(args.run_dir), str(exc)) from None
    for note in data.notes:
        log.info(f"  {note}")
    from shiptrack.progress import bar
    from shiptrack.sim.animation import animate, write

    anim = animate(data, fps=args.fps, speed=args.speed)
    with bar(f"animating {args.out.name}", anim.n_frames, unit="frames") as progress:
        write(anim, args.out, dpi=args.dpi, progress=progress)
    span = float(data.t[-1] - data.t[0])
    log.info(f"wrote {args.out}: {anim.n_frames} frames at {anim.fps:g} fps, "
             f"{anim.duration:.1f} s of video for {span:.1f} s of run ({anim.speed:g}x real "
             f"time), in {time.perf_counter() - start:.1f} s")
    return EXIT_OK


def _thruster_line(rec: dict) -> str:
    """One thruster's figures of summary.json for the run's printout (units in the text)."""
    parts = [f"thruster {rec['name']}: at its limit {rec['time_at_limit_s']:.1f} s"]
    if rec.get("energy_J") is not None:
        parts.append(f"energy {rec['energy_J'] / 1e6:.3g} MJ, "
                     f"peak power {rec['peak_power_W'] / 1e3:.4g} kW")
    if rec.get("angle_min_rad") is not None:
        parts.append(f"angle {rec['angle_min_rad']:.3f} to {rec['angle_max_rad']:.3f} rad, "
                     f"turned {rec['angle_travel_rad']:.3g} rad")
    if rec.get("angle_time_at_limit_s"):
        parts.append(f"angle at its limit {rec['angle_time_at_limit_s']:.1f} s")
    return "; ".join(parts)


def _setup_logging(args: argparse.Namespace) -> None:
    """Messages of the ``shiptrack`` logger to stdout: INFO, WARNING with -q, DEBUG with -v."""
    from shiptrack.progress import set_quiet

    quiet, verbose = getattr(args, "quiet", False), getattr(args, "verbose", False)
    logger = logging.getLogger("shiptrack")
    for handler in list(logger.handlers):
        logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("%(message)s"))
    logger.addHandler(handler)
    logger.propagate = False
    logger.setLevel(logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO)
    set_quiet(quiet)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``shiptrack`` command; returns the exit code."""
    try:
        args = _build_parser().parse_args(argv)
    except KeyboardInterrupt:
        return _interrupted()
    _setup_logging(args)
    from shiptrack.io.schema import ScenarioError

    try:
        _apply_engine(args)
        if args.command == "run":
            return _run(args)
        from shiptrack.io.scenario import builtin_names, builtin_text, load_scenario

        if args.command == "compile":
            from shiptrack.sim.compiled.compile import main as compile_main

            return compile_main(["--quiet"] if getattr(args, "quiet", False) else [])
        if args.command == "bench":
            from shiptrack.progress import bar
            from shiptrack.studies.bench import run_bench

            with bar("benchmarking (figures print as each section ends)"):
                res = run_bench(quick=args.quick, out=args.out, only=args.only)
            missed = [name for name, ok in (res.get("targets") or {}).items() if not ok]
            if args.check and missed:
                print(f"shiptrack: bench --check: {len(missed)} target(s) NOT met: "
                      + "; ".join(missed), file=sys.stderr)
                return EXIT_RUN_FAILED
            return EXIT_OK
        if args.command == "robustness":
            from shiptrack.studies.robustness import main_robustness

            if args.workers is not None and args.workers < 1:
                raise ScenarioError("--workers", f"must be >= 1, got {args.workers}")
            main_robustness(args.quick, args.out, args.workers, args.work)
            return EXIT_OK
        if args.command == "sweep":
            from shiptrack.studies.sweep import run as run_sweep

            done = run_sweep(args.spec, args.out, workers=args.workers,
                             scheduler=args.scheduler, resume=args.resume)
            log.info(f"sweep: {done['ran']} runs in {done['wall_s']:.1f} s "
                     f"({done['runs_per_s']:.2f} runs/s), {done['skipped']} already committed, "
                     f"{done['failed']} not ok; {done['runs']} runs in {args.out}/")
            return EXIT_OK
        if args.command == "sweep-report":
            from shiptrack.studies.sweep_report import report

            rep = report(args.dir, args.metric)
            print(rep["markdown"], end="")
            log.info(f"wrote {', '.join(str(p) for p in rep['files'])}")
            return EXIT_OK
        if args.command in ("export-bag", "export-nmea", "replay"):
            from shiptrack.io.interop import main_interop

            return main_interop(args)
        if args.command == "animate":
            return _animate(args)
        if args.command == "check-block":
            from shiptrack.blocks import ContractError
            from shiptrack.io.check_block import check_block

            try:
                lines = check_block(args.name, args.scenario, trials=args.trials,
                                    seed=args.seed)
            except ContractError as exc:
                print(f"shiptrack: check-block {args.name}: FAILED: {exc}", file=sys.stderr)
                return EXIT_RUN_FAILED
            for line in lines:
                print(f"ok  {line}")
            log.info(f"check-block {args.name}: every check passed")
            return EXIT_OK
        if args.command in ("compare", "controllers"):
            from shiptrack.studies.compare import main_compare

            if args.command == "compare" and args.tune:
                if args.tuning is not None:
                    raise ScenarioError("--tune", "tunes the gains itself; leave --tuning out")
                from shiptrack.io.scenario import parse_override
                from shiptrack.studies.tune import tune_for_compare

                args.tuned_here = tune_for_compare(
                    args.scenario, str(args.controllers).split(","),
                    dict(parse_override(o) for o in args.overrides))

            return main_compare(args)
        if args.command == "tune":
            from shiptrack.studies.tune import main_tune

            return main_tune(args)
        if args.command == "design":
            from shiptrack.studies.design import main_design

            return main_design(args)
        if args.command == "export-fmu":
            return _export_fmu(args)
        if args.command == "scenarios":
            for name in builtin_names():
                sc = load_scenario(name)
                print(f"{name:24s} {sc.config.get('meta.description', '')}")
            return EXIT_OK
        print(builtin_text(args.name), end="")
        return EXIT_OK
    except KeyboardInterrupt:
        return _interrupted(args)
    except ScenarioError as exc:
        print(f"shiptrack: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        where = exc.filename if exc.filename is not None else "(no path)"
        print(f"shiptrack: error: {where}: {exc.strerror or exc} (I/O or environment "
              "failure, not bad input)", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except Exception as exc:  # a bug: one line here, the traceback in a log file
        return _internal_error(exc, getattr(args, "verbose", False))


def _export_fmu(args: argparse.Namespace) -> int:
    """``shiptrack export-fmu``: build the FMU, print where it is and how long it took."""
    from shiptrack.io.fmu import FMI_MISSING, export_fmu
    from shiptrack.io.schema import ScenarioError

    if args.out.suffix != ".fmu":
        raise ScenarioError("--out", f"must name a .fmu file, got {str(args.out)!r}")
    start = time.perf_counter()
    try:
        path = export_fmu(args.scenario, args.block, args.out, args.overrides)
    except ImportError:
        print(f"shiptrack: error: {FMI_MISSING}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except ValueError as exc:
        print(f"shiptrack: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {path} ({args.block}, {time.perf_counter() - start:.2f} s)")
    return EXIT_OK


def _log_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "shiptrack" / "logs"


def _internal_error(exc: BaseException, verbose: bool) -> int:
    """An unexpected exception: one line, the traceback to a log file (or, with -v, stderr)."""
    import tempfile
    import traceback

    text = "".join(traceback.format_exception(exc))
    if verbose:
        print(text, file=sys.stderr, end="")
    where = None
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    for folder in (_log_dir(), Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"shiptrack-error-{stamp}-{os.getpid()}.log"
            path.write_text(f"shiptrack {' '.join(sys.argv[1:])}\n{text}")
            where = path
            break
        except OSError:
            continue
    detail = f"; traceback in {where}" if where is not None else ""
    print(f"shiptrack: internal error: {type(exc).__name__}: {exc}{detail} (please report "
          "it; -v prints the traceback)", file=sys.stderr)
    return EXIT_INTERNAL


def _interrupted(args: argparse.Namespace | None = None) -> int:
    """Ctrl-C: one line on stderr saying how to go on, exit 130 (completed files stay)."""
    command = getattr(args, "command", None)
    if command == "sweep":
        again = f"shiptrack sweep {shlex.quote(str(args.spec))} --out {shlex.quote(str(args.out))}"
        text = (f"the chunks already committed in {args.out} are kept; `{again} --resume` "
                "runs only the missing ones")
    elif command == "robustness":
        text = ("the tables that finished are printed (and written with --out); run the same "
                "command again to continue: each table's sweep resumes where it stopped")
    else:
        text = ("files already completed are kept, and a run folder without summary.json is "
                "incomplete")
    print(f"shiptrack: interrupted (Ctrl-C); {text}", file=sys.stderr)
    return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
