"""The ``shiptrack`` command line: a thin layer over the library.

Exit codes: 0 for a run that ended ``ok``, 1 for a run that ended with another
status, 2 for bad input (one line on stderr naming the key or file, no traceback).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main"]

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="shiptrack",
        description="Output-feedback tracking control of surface ships: simulate, plot, check.",
    )
    from shiptrack import __version__

    parser.add_argument("--version", action="version", version=f"shiptrack {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="simulate a scenario and write CSV, JSON and figures")
    run.add_argument("scenario", help="built-in name (see 'shiptrack scenarios') or a .toml path")
    run.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override a key with a TOML literal, e.g. --set controller.k2=-10 "
        "--set 'controller.feedback=\"full-state\"'",
    )
    run.add_argument("--out", type=Path, default=None,
                     help="output directory (default: out/<scenario name>)")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sub.add_parser("compile", help="compile the fast paths into numba's cache now (about 40 s "
                   "once; shiptrack run otherwise does it in the background)")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    show = sub.add_parser("show", help="print a built-in scenario's TOML")
    show.add_argument("name")
    bench = sub.add_parser("bench", help="benchmark the compiled path against scipy and C/CVODE")
    bench.add_argument("--quick", action="store_true", help="a short run (for tests)")
    bench.add_argument("--out", default=None, help="JSON file to write")
    bench.add_argument("--only", choices=("realistic",), default=None,
                       help="run one section: realistic = the sampled-data loop, readable "
                       "against compiled, and its batches (about 3 min)")
    rob = sub.add_parser("robustness",
                         help="measure the k2 trade-off (noise, disturbance, saturation, model "
                         "error) and write docs/robustness.md's tables")
    rob.add_argument("--quick", action="store_true", help="a small sweep (for tests)")
    rob.add_argument("--out", default=None, help="markdown file to write")
    rob.add_argument("--workers", type=int, default=None,
                     help="threads of the compiled batch (default: all cores)")
    return parser


def _engine_line(scenario, result) -> str:
    """Which simulator ran, and why (the ``auto`` engine picks one)."""
    method = result.stats.get("method", "?")
    if scenario.sampled is not None:
        if result.stats.get("engine") == "compiled":
            return f"compiled sampled-data loop ({method} between ticks)"
        line = f"readable sampled-data loop (scipy {scenario.sampled.options.method} between ticks)"
        why = result.stats.get("engine_reason")
        return line + (f"; {why}" if why else "")
    if method == "radau5-compiled":
        return "compiled Radau IIA (fast path)"
    line = f"reference (scipy {method})"
    if scenario.options.engine == "auto":
        from shiptrack.sim.compiled import available, unsupported

        why = unsupported(scenario)
        if why is not None:
            line += f"; the fast path does not cover this scenario: {why}"
        elif not available():
            line += "; numba is not installed, so the fast path is off"
        else:
            from shiptrack.sim.compiled.policy import compiling

            line += "; the fast path is not compiled yet" + (
                " (an earlier run is compiling it in the background)" if compiling() else "")
    return line


def _run(args: argparse.Namespace) -> int:
    from shiptrack.io.scenario import load_scenario

    start = time.perf_counter()
    scenario = load_scenario(args.scenario, args.overrides)
    out = args.out if args.out is not None else Path("out") / (scenario.name or "run")
    if out.exists() and not out.is_dir():
        from shiptrack.io.schema import ScenarioError

        raise ScenarioError("--out", f"{out} exists and is not a directory")
    from shiptrack.io.figure_worker import FigureWorker

    # The helper imports matplotlib on another core while this process simulates.
    worker = None if args.no_figures else FigureWorker.start()
    try:
        return _run_with(args, start, scenario, out, worker)
    finally:
        if worker is not None:
            worker.close()


def _run_with(args: argparse.Namespace, start: float, scenario, out: Path, worker) -> int:
    from shiptrack.sim.engine import simulate

    result = simulate(scenario)
    from shiptrack.io.output import write_run

    summary = write_run(result, out, figures=not args.no_figures, worker=worker)
    total = time.perf_counter() - start
    e = summary["final_error"]
    settle = summary["settling_time_s"]
    print(f"{scenario.name or args.scenario}: {result.status.value}: {result.message}")
    print(
        f"  vessel {scenario.vessel.name}, k2 = {scenario.controller.k2:.6g}, "
        f"{scenario.controller.feedback} feedback, t_end = {summary['t_end_s']:.6g} s"
    )
    print(
        "  settling time (s): "
        + ", ".join(f"{k} {f'{v:.3f}' if v is not None else 'never'}" for k, v in settle.items())
    )
    print(
        f"  final error: x {e['x_m']:.3e} m, y {e['y_m']:.3e} m, psi {e['psi_rad']:.3e} rad"
    )
    print(f"  engine: {_engine_line(scenario, result)}")
    print(f"  wrote {out}/ (timeseries.csv, summary.json"
          f"{', figures' if not args.no_figures else ''}) in {total:.2f} s")
    if scenario.options.engine == "auto":
        from shiptrack.sim.compiled.policy import compile_if_missing

        # After the outputs, so that this run does not share the CPU with the compiler.
        if compile_if_missing(scenario):
            print("  compiling the fast path in the background (12-40 s, once); "
                  "later runs use it")
    return EXIT_OK if result.success else EXIT_RUN_FAILED


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``shiptrack`` command; returns the exit code."""
    args = _build_parser().parse_args(argv)
    from shiptrack.io.schema import ScenarioError

    try:
        if args.command == "run":
            return _run(args)
        from shiptrack.io.scenario import builtin_names, builtin_text, load_scenario

        if args.command == "compile":
            from shiptrack.sim.compiled.compile import main as compile_main

            return compile_main([])
        if args.command == "bench":
            from shiptrack.studies.bench import run_bench

            run_bench(quick=args.quick, out=args.out, only=args.only)
            return EXIT_OK
        if args.command == "robustness":
            from shiptrack.studies.robustness import main_robustness

            if args.workers is not None and args.workers < 1:
                raise ScenarioError("--workers", f"must be >= 1, got {args.workers}")
            main_robustness(args.quick, args.out, args.workers)
            return EXIT_OK
        if args.command == "scenarios":
            for name in builtin_names():
                sc = load_scenario(name)
                print(f"{name:24s} {sc.config.get('meta.description', '')}")
            return EXIT_OK
        print(builtin_text(args.name), end="")
        return EXIT_OK
    except ScenarioError as exc:
        print(f"shiptrack: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"shiptrack: error: {exc.filename or 'output'}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
