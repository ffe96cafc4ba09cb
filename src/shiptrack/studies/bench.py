"""``shiptrack bench``: measure the fast path against scipy and C/CVODE, in one process.

:func:`run_bench` measures, on this machine and in this process:

* single runs of ``paper-fig1`` (k2 = -3e6) and its k2 = -10 variant, 60 s, at
  ``rtol = atol = 1e-8`` and ``1e-10``: the compiled fast path
  (:mod:`shiptrack.sim.compiled`), a naive ``scipy.integrate.solve_ivp`` LSODA on the readable
  engine's own right-hand side, and, where gcc and SUNDIALS'
  development files are present, the C/CVODE reference ``bench/
  closed_loop_cvode.c``; wall time min and median over repeats, right-hand
  side evaluations, position error against a tight reference, ratios;
* right-hand-side and controller-step latency, ns, from Python and inside a
  compiled loop, next to C;
* batch throughput, runs/s, on 1 core and on all cores, for a Figure-2-style
  Monte-Carlo batch (k2 = -3e6, random initial poses, seeded held
  disturbances), and the same batch on C/CVODE;
* end-to-end wall time of ``shiptrack run paper-fig1`` (cold: fresh numba
  cache; warm) next to the import floor, each in a fresh interpreter.

It prints a table and returns (and optionally writes) a JSON-ready dict.  The
targets of issue 4 are evaluated in ``result["targets"]``.  Nothing here is
imported by the library itself.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["run_bench", "BenchConfig", "readable_rhs", "paper_problem", "scipy_baseline",
           "work_precision", "equal_error_ratio", "singular_study"]

C_SOURCE = "closed_loop_cvode.c"
SUNDIALS_LIBS = (
    "-lsundials_cvode", "-lsundials_nvecserial", "-lsundials_sunmatrixdense",
    "-lsundials_sunlinsoldense", "-lm",
)


@dataclass(frozen=True)
class BenchConfig:
    """Sizes of one benchmark run (``quick`` shrinks everything)."""

    t_final: float = 60.0
    repeats: int = 15
    scipy_repeats: int = 3
    scipy_budget_s: float = 60.0
    batch_runs: int = 1000
    batch_repeats: int = 2
    batch_blocks: int = 5
    batch_t_final: float = 60.0
    c_batch_runs: int = 1000
    latency_calls: int = 200_000
    end_to_end: bool = True
    e2e_cold: bool = True
    e2e_repeats: int = 3
    e2e_cold_repeats: int = 3
    realistic_repeats: int = 5
    realistic_readable: bool = True
    realistic_batch_runs: int = 1000
    realistic_scaling_runs: int = 48
    realistic_scaling_passes: int = 5
    realistic_t_final: float | None = None

    @classmethod
    def quick(cls) -> BenchConfig:
        return cls(
            t_final=5.0, repeats=3, scipy_repeats=1, scipy_budget_s=10.0, batch_runs=8,
            batch_repeats=1, batch_blocks=2, batch_t_final=1.0, c_batch_runs=8,
            latency_calls=20_000, end_to_end=True, e2e_cold=False, e2e_repeats=1,
            realistic_repeats=1, realistic_batch_runs=4, realistic_scaling_runs=4,
            realistic_scaling_passes=1, realistic_t_final=5.0,
        )

    @classmethod
    def realistic_only(cls) -> BenchConfig:
        """The realistic (sampled-loop) section alone, at full size."""
        return cls(end_to_end=False)


# ---------------------------------------------------------------------------
# the naive scipy baseline: solve_ivp LSODA on the readable engine's RHS
# ---------------------------------------------------------------------------


def paper_problem(k2: float, t_final: float):
    """The paper's Figure-1 set-up as a :class:`~shiptrack.io.scenario.Scenario` (OCR reading)."""
    from shiptrack.control.controller import AtanTracking
    from shiptrack.io.scenario import Scenario
    from shiptrack.model.vessel import monohull_32m_ocr
    from shiptrack.sim.continuous import SimulationOptions
    from shiptrack.world.reference import paper_reference

    v = monohull_32m_ocr()
    return Scenario(vessel=v, reference=paper_reference(), controller=AtanTracking(v, k2),
                    eta0=np.array([5.0, 5.0, 0.5]), nu0=np.zeros(3),
                    options=SimulationOptions(t_final=t_final))


def readable_rhs(problem) -> Callable[[float, Any], Any]:
    """The readable engine's own right-hand side (theta form) for ``problem``.

    The naive baseline integrates exactly what :func:`shiptrack.sim.continuous.
    simulate_reference` integrates, so the closed-loop equations are not written
    again here.  The disturbance is ``f.tau_w`` (zero).
    """
    from shiptrack.sim.continuous import _ClosedLoop

    loop = _ClosedLoop(problem, "theta")

    def f(t: float, y):
        return loop.rhs(t, y)

    f.tau_w = loop.tau_w  # type: ignore[attr-defined]
    return f


class _Deadline(Exception):
    pass


def scipy_baseline(
    problem, y0: np.ndarray, t_final: float, grid: np.ndarray, rtol: float, atol: float,
    budget_s: float,
) -> tuple[np.ndarray | None, int, float]:
    """``solve_ivp(method="LSODA")`` on :func:`readable_rhs`, no Jacobian (scipy's own).

    Returns ``(Y on grid or None if over budget, nfev, wall seconds)``.
    """
    from scipy.integrate import solve_ivp

    f = readable_rhs(problem)
    deadline = time.perf_counter() + budget_s
    calls = [0]

    def timed(t, y):
        calls[0] += 1
        if calls[0] % 2000 == 0 and time.perf_counter() > deadline:
            raise _Deadline
        return f(t, y)

    start = time.perf_counter()
    try:
        sol = solve_ivp(timed, (0.0, t_final), y0, method="LSODA", t_eval=grid, rtol=rtol,
                        atol=atol)
    except _Deadline:
        return None, calls[0], time.perf_counter() - start
    wall = time.perf_counter() - start
    return (sol.y.T if sol.success else None), int(sol.nfev), wall


# ---------------------------------------------------------------------------
# C / CVODE reference
# ---------------------------------------------------------------------------


#: A folder holding ``closed_loop_cvode.c``, for a bench run outside a checkout.
BENCH_DIR_ENV = "SHIPTRACK_BENCH_DIR"

#: What ``shiptrack bench`` says when it cannot find the C source.
NO_C_SOURCE = (
    "skipped (the C/CVODE reference bench/closed_loop_cvode.c is not installed with the "
    "package; the C/CVODE columns and targets are left out): to include it, run "
    "'shiptrack bench' from a source checkout of shiptrack (its bench/ folder), or set "
    f"{BENCH_DIR_ENV} to a folder holding closed_loop_cvode.c; building it needs gcc and "
    "SUNDIALS (Debian: apt-get install -y libsundials-dev)")


def _bench_dir() -> Path | None:
    """``bench/`` with the C source: ``$SHIPTRACK_BENCH_DIR``, next to the package (a
    source checkout) or in the working directory."""
    here = Path(__file__).resolve()
    env = os.environ.get(BENCH_DIR_ENV)
    candidates = ([Path(env)] if env else []) + [root / "bench"
                                                 for root in (here.parents[3], Path.cwd())]
    for d in candidates:
        if (d / C_SOURCE).is_file():
            return d
    return None


def build_cvode(workdir: Path) -> tuple[Path | None, str]:
    """Compile the C/CVODE reference with gcc; ``(binary or None, reason)``."""
    src_dir = _bench_dir()
    if src_dir is None:
        return None, NO_C_SOURCE
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        return None, "no C compiler (gcc) on PATH"
    exe = workdir / "closed_loop_cvode"
    cmd = [gcc, "-O3", "-o", str(exe), str(src_dir / C_SOURCE), *SUNDIALS_LIBS]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["?"])[0]
        return None, f"build failed (is libsundials-dev installed?): {first}"
    return exe, "built with " + " ".join(Path(c).name if i == 0 else c for i, c in enumerate(cmd))


def _write_c_input(path: Path, runs, grid, rtol, atol, bound, repeats, store) -> None:
    with open(path, "wb") as fh:
        np.array([len(runs), grid.size, repeats, int(store)], dtype="<i8").tofile(fh)
        np.array([rtol, atol, bound], dtype="<f8").tofile(fh)
        np.asarray(grid, dtype="<f8").tofile(fh)
        for p, y0, breaks, forces in runs:
            np.asarray(p, "<f8").tofile(fh)
            np.asarray(y0, "<f8").tofile(fh)
            np.array([len(forces)], dtype="<i8").tofile(fh)
            np.asarray(breaks, "<f8").tofile(fh)
            np.asarray(forces, "<f8").ravel().tofile(fh)


def run_cvode(exe: Path, workdir: Path, runs, grid, rtol, atol, bound=1e4, repeats=1,
              store=True) -> dict[str, Any]:
    """Run the C reference on packed runs; timings, per-run outcomes and run 0's samples."""
    inp, outp = workdir / "in.bin", workdir / "out.bin"
    _write_c_input(inp, runs, grid, rtol, atol, bound, repeats, store)
    proc = subprocess.run([str(exe), "run", str(inp), str(outp)], capture_output=True, text=True,
                          check=True)
    info = json.loads(proc.stdout)
    raw = outp.read_bytes()
    rec = np.dtype([("i", "<i8", 6), ("f", "<f8", 10)])
    outc = np.frombuffer(raw[: rec.itemsize * len(runs)], dtype=rec)
    info["status"] = outc["i"][:, 0].copy()
    info["nfev"] = outc["i"][:, 1].copy()
    info["njev"] = outc["i"][:, 2].copy()
    info["nsteps"] = outc["i"][:, 4].copy()
    info["t_end"] = outc["f"][:, 0].copy()
    info["y_end"] = outc["f"][:, 1:].copy()
    if store:
        n_out = int(outc["i"][0, 5])
        samples = np.frombuffer(raw[rec.itemsize * len(runs):], dtype="<f8").reshape(n_out, 10)
        info["t"], info["Y"] = samples[:, 0].copy(), samples[:, 1:].copy()
    return info


def cvode_micro(exe: Path, calls: int) -> dict[str, float]:
    proc = subprocess.run([str(exe), "micro", str(calls)], capture_output=True, text=True,
                          check=True)
    return json.loads(proc.stdout)


# ---------------------------------------------------------------------------
# fast-path measurements
# ---------------------------------------------------------------------------


def _times(fn: Callable[[], Any], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def _summary(times: list[float]) -> dict[str, float]:
    return {"min_s": min(times), "median_s": statistics.median(times), "repeats": len(times)}


def _paper_arrays(k2: float, t_final: float):
    from shiptrack.model.vessel import monohull_32m_ocr
    from shiptrack.sim.compiled.params import initial_state, pack_params
    from shiptrack.world.reference import paper_reference

    p = pack_params(monohull_32m_ocr(), paper_reference(), k2)
    y0 = initial_state([5.0, 5.0, 0.5], [0.0, 0.0, 0.0])
    return p, y0, np.array([0.0, t_final]), np.zeros((1, 3))


def _single_runs(cfg: BenchConfig, exe: Path | None, workdir: Path, log) -> list[dict]:
    from shiptrack.sim.compiled.api import integrate_arrays
    from shiptrack.sim.compiled.params import pack_options
    from shiptrack.sim.continuous import output_grid

    grid = output_grid(cfg.t_final, 0.01)
    rows = []
    for k2 in (-3e6, -10.0):
        p, y0, breaks, forces = _paper_arrays(k2, cfg.t_final)
        tight = integrate_arrays(p, y0, breaks, forces, grid, pack_options(1e-14, 1e-14))[2]
        for tol in (1e-8, 1e-10):
            opts = pack_options(tol, tol)
            row: dict[str, Any] = {"scenario": "paper-fig1", "k2": k2, "rtol": tol, "atol": tol}
            code, t, Y, st = integrate_arrays(p, y0, breaks, forces, grid, opts)
            times = _times(
                functools.partial(integrate_arrays, p, y0, breaks, forces, grid, opts),
                cfg.repeats,
            )
            row["fast"] = {**_summary(times), "nfev": int(st[0]), "njev": int(st[1]),
                           "steps": int(st[3]), "status": code,
                           "pos_err_m": float(np.abs(Y[:, :2] - tight[:, :2]).max())}
            scipy_times, nfev, Ys = [], 0, None
            for _ in range(cfg.scipy_repeats):
                Ys, nfev, wall = scipy_baseline(paper_problem(k2, cfg.t_final), y0,
                                                cfg.t_final, grid, tol, tol,
                                                cfg.scipy_budget_s)
                scipy_times.append(wall)
                if Ys is None:
                    break
            row["scipy_lsoda_python"] = {
                **_summary(scipy_times), "nfev": nfev, "completed": Ys is not None,
                "pos_err_m": None if Ys is None else float(np.abs(Ys[:, :2] - tight[:, :2]).max()),
            }
            if exe is not None:
                c = run_cvode(exe, workdir, [(p, y0, breaks, forces)], grid, tol, tol,
                              repeats=cfg.repeats)
                row["c_cvode"] = {
                    "min_s": c["min_s"], "median_s": c["median_s"], "repeats": c["repeats"],
                    "grid_points": int(grid.size),
                    "nfev": int(c["nfev"][0]), "njev": int(c["njev"][0]),
                    "steps": int(c["nsteps"][0]), "status": int(c["status"][0]),
                    "pos_err_m": float(np.abs(c["Y"][:, :2] - tight[: len(c["Y"]), :2]).max()),
                }
                # the same run on a 1 s grid (61 points): output cost out of the ratio
                coarse = output_grid(cfg.t_final, 1.0)
                c1 = run_cvode(exe, workdir, [(p, y0, breaks, forces)], coarse, tol, tol,
                               repeats=cfg.repeats, store=False)
                f1 = min(_times(functools.partial(integrate_arrays, p, y0, breaks, forces,
                                                  coarse, opts), cfg.repeats))
                row["grid_1s"] = {"points": int(coarse.size), "fast_min_s": f1,
                                  "c_cvode_min_s": c1["min_s"], "speedup_vs_c": c1["min_s"] / f1}
            fast_t = row["fast"]["min_s"]
            row["speedup_vs_scipy"] = (row["scipy_lsoda_python"]["min_s"] / fast_t
                                       if Ys is not None else None)
            row["speedup_vs_c"] = row["c_cvode"]["min_s"] / fast_t if "c_cvode" in row else None
            rows.append(row)
            log(_single_line(row))
    return rows


def _latency(cfg: BenchConfig, exe: Path | None) -> dict[str, Any]:
    from numba import njit

    from shiptrack.sim.compiled import kernels as K

    p, y0, _, _ = _paper_arrays(-3e6, 60.0)
    y = np.array([5, 5, 0.5, 0.1, 0.2, 0.01, 0.1, 0.2, 0.3])
    tw, dy, tau = np.zeros(3), np.empty(9), np.empty(3)
    eta, th = y[:3].copy(), y[6:].copy()
    n = cfg.latency_calls

    @njit
    def loop_rhs(n, y, p, tw, dy):
        acc = 0.0
        for i in range(n):
            K.rhs(i * 1e-6, y, p, tw, dy)
            acc += dy[0]
        return acc

    @njit
    def loop_ctrl(n, eta, th, p, tau):
        acc = 0.0
        for i in range(n):
            K.controller_step(i * 1e-6, eta, th, p, tau)
            acc += tau[0]
        return acc

    @njit
    def loop_jac(n, y, p):
        J = np.empty((9, 9))
        w = np.empty(K.N_WORK)
        acc = 0.0
        for i in range(n):
            K.jacobian(i * 1e-6, y, p, J, w)
            acc += J[0, 2]
        return acc

    loop_rhs(10, y, p, tw, dy)
    loop_ctrl(10, eta, th, p, tau)
    loop_jac(10, y, p)

    def per_call(fn, calls, reps=5):
        return 1e9 * min(_times(fn, reps)) / calls

    out: dict[str, Any] = {
        "rhs_compiled_ns": per_call(lambda: loop_rhs(n, y, p, tw, dy), n),
        "jacobian_compiled_ns": per_call(lambda: loop_jac(n // 4, y, p), n // 4),
        "controller_compiled_ns": per_call(lambda: loop_ctrl(n, eta, th, p, tau), n),
    }
    m = max(1000, n // 20)
    rhs, ctrl = K.rhs, K.controller_step

    def py_rhs():
        for _ in range(m):
            rhs(1.0, y, p, tw, dy)

    def py_ctrl():
        for _ in range(m):
            ctrl(1.0, eta, th, p, tau)

    out["rhs_from_python_ns"] = per_call(py_rhs, m)
    out["controller_from_python_ns"] = per_call(py_ctrl, m)
    if exe is not None:
        c = cvode_micro(exe, n * 5)
        out["c_rhs_ns"], out["c_jacobian_ns"], out["c_controller_ns"] = (
            c["rhs_ns"], c["jac_ns"], c["controller_ns"])
        out["controller_compiled_over_c"] = out["controller_compiled_ns"] / c["controller_ns"]
    return out


def fig2_batch(n: int, t_final: float, seed: int = 2024):
    """The benchmark batch: ``paper-fig1`` vessel and reference, k2 = -3e6, Figure-2 style.

    Random initial pose ``[U(-10, 10) m, U(-10, 10) m, U(-1, 1) rad]``, at rest,
    and a :class:`~shiptrack.world.disturbance.RandomHeldForce` of +-2e6 N, +-2e6 N,
    +-2e7 N m held 0.1 s, seeded per run (:func:`shiptrack.sim.compiled.monte_carlo`).
    """
    import dataclasses

    from shiptrack.control.controller import AtanTracking
    from shiptrack.io.scenario import Scenario
    from shiptrack.model.vessel import monohull_32m_ocr
    from shiptrack.sim.compiled import monte_carlo
    from shiptrack.sim.continuous import SimulationOptions
    from shiptrack.world.reference import paper_reference

    v = monohull_32m_ocr()
    base = Scenario(vessel=v, reference=paper_reference(),
                    controller=AtanTracking(v, -3e6, "output"), eta0=np.array([5.0, 5.0, 0.5]),
                    nu0=np.zeros(3),
                    options=SimulationOptions(t_final=t_final, rtol=1e-8, atol=1e-8))
    runs = monte_carlo(base, n, seed=seed, magnitude=(2e6, 2e6, 2e7), hold=0.1)
    return [dataclasses.replace(r, name=f"mc-{i}") for i, r in enumerate(runs)]


def _batch(cfg: BenchConfig, exe: Path | None, workdir: Path, log) -> dict[str, Any]:
    import numba

    from shiptrack.sim.compiled.batch import _pack, run_packed

    runs = fig2_batch(cfg.batch_runs, cfg.batch_t_final)
    y0, p, breaks, forces, nseg, grid, opts = _pack(runs, t_stat=20.0)
    small = run_packed(y0[:2], p[:2], breaks[:2], forces[:2], nseg[:2], grid, opts[:2])
    del small  # compiles / loads the parallel kernel
    out: dict[str, Any] = {"runs": cfg.batch_runs, "t_final_s": cfg.batch_t_final,
                           "k2": -3e6, "hold_s": 0.1, "segments_per_run": int(nseg[0]),
                           "rtol": 1e-8, "atol": 1e-8}
    cores = numba.config.NUMBA_NUM_THREADS
    configs = sorted({1, cores})
    n = y0.shape[0]
    edges = np.linspace(0, n, max(1, min(cfg.batch_blocks, n)) + 1).astype(int)
    walls: dict[int, list[float]] = {t: [] for t in configs}
    codes: dict[int, np.ndarray] = {}
    steps: dict[int, np.ndarray] = {}
    nfev: dict[int, np.ndarray] = {}
    # The machine's speed drifts by 10-30 % over tens of seconds (other tenants,
    # clocks).  So the batch runs in blocks, each block on 1 thread and then on all,
    # and a configuration's time is the sum over the blocks: a slow spell hits both.
    # Best of cfg.batch_repeats such passes, as for single runs.
    for _ in range(cfg.batch_repeats):
        total = dict.fromkeys(configs, 0.0)
        parts: dict[int, list] = {t: [] for t in configs}
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sl = slice(lo, hi)
            for threads in configs:
                res = run_packed(y0[sl], p[sl], breaks[sl], forces[sl], nseg[sl], grid,
                                 opts[sl], threads=threads)
                total[threads] += res.wall_time
                parts[threads].append(res)
        for threads in configs:
            walls[threads].append(total[threads])
            codes[threads] = np.concatenate([r.status_code for r in parts[threads]])
            steps[threads] = np.concatenate([r.stats[:, 3] for r in parts[threads]])
            nfev[threads] = np.concatenate([r.stats[:, 0] for r in parts[threads]])
    for threads in configs:
        best = min(walls[threads])
        out[f"fast_{threads}_threads"] = {
            "wall_s": best, "all_wall_s": walls[threads], "blocks": len(edges) - 1,
            "runs_per_s": n / best, "ok": int((codes[threads] == 0).sum()),
            "filter_singular": int((codes[threads] == 1).sum()),
            "mean_steps": float(steps[threads].mean()),
            "mean_nfev": float(nfev[threads].mean()),
        }
        log(f"  batch fast, {threads} thread(s): {n / best:9.1f} runs/s "
            f"(best of {len(walls[threads])}: "
            + ", ".join(f"{n / x:.1f}" for x in walls[threads]) + ")")
    if len(configs) > 1:
        same = np.array_equal(codes[configs[0]], codes[configs[-1]])
        out["same_statuses_on_1_and_all_threads"] = bool(same)
    out["cores"] = cores
    one = out["fast_1_threads"]["runs_per_s"]
    out["speedup_all_cores"] = out[f"fast_{cores}_threads"]["runs_per_s"] / one
    nc = min(cfg.c_batch_runs, cfg.batch_runs)
    if exe is not None and nc > 0:
        packed = [(p[i], y0[i], breaks[i, : nseg[i] + 1], forces[i, : nseg[i]])
                  for i in range(nc)]
        c = run_cvode(exe, workdir, packed, grid, 1e-8, 1e-8, repeats=1, store=False)
        out["c_cvode_1_thread"] = {
            "runs": nc, "wall_s": c["min_s"], "runs_per_s": nc / c["min_s"],
            "ok": int((c["status"] == 0).sum()), "mean_nfev": float(np.mean(c["nfev"])),
            "mean_steps": float(np.mean(c["nsteps"])),
        }
        out["per_core_fast_over_c"] = one / out["c_cvode_1_thread"]["runs_per_s"]
        log(f"  batch C/CVODE, 1 thread: {nc / c['min_s']:9.1f} runs/s ({nc} runs)")
    return out


# ---------------------------------------------------------------------------
# end to end
# ---------------------------------------------------------------------------

_FLOOR = (
    "import numpy, scipy.integrate, matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot"
)
_COMPILE = [sys.executable, "-m", "shiptrack.sim.compiled.compile", "--quiet"]


def _wall(cmd: list[str], env: dict[str, str]) -> tuple[float, int]:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, env=env)
    return time.perf_counter() - start, proc.returncode


def _end_to_end(cfg: BenchConfig, workdir: Path) -> dict[str, Any]:
    """Wall time of fresh interpreters: the import floor and ``shiptrack run paper-fig1``.

    ``cli`` is the command as users type it (default engine ``auto``); the
    targets apply to it.  ``cli_fast`` and ``cli_reference`` pin the engine,
    for comparison.  Cold runs use an empty ``NUMBA_CACHE_DIR``, as right
    after install: ``cli`` and ``cli_fast`` then compile the continuous engine in
    the foreground before they simulate (``engine = "auto"`` depends on the
    scenario alone, issue 13), so the cold time includes the one-off compile and
    has no target.  ``cli``'s cold time is the best of ``cfg.e2e_cold_repeats``
    such first runs, each with its own empty cache (all are kept).  Warm runs
    follow once the cache is complete.  Without
    ``cfg.e2e_cold`` (quick mode) only warm runs are timed, with numba's
    default cache.
    """
    py = sys.executable
    base_env = dict(os.environ, MPLBACKEND="Agg")
    out: dict[str, Any] = {"python": py, "cold_cache": "empty NUMBA_CACHE_DIR"}
    floors = [_wall([py, "-c", _FLOOR], base_env)[0] for _ in range(max(3, cfg.e2e_repeats))]
    out["import_floor_s"] = min(floors)
    out["import_floor_all_s"] = floors
    floor = out["import_floor_s"]
    run = [py, "-m", "shiptrack.cli", "run", "paper-fig1"]
    commands = {
        "cli": [*run, "--out", str(workdir / "e2e")],
        "cli_fast": [*run, "--set", 'simulation.engine="fast"', "--out", str(workdir / "e2e-f")],
        "cli_reference": [*run, "--set", 'simulation.engine="reference"',
                          "--out", str(workdir / "e2e-r")],
    }
    for name, cmd in commands.items():
        cold, codes = None, []
        env = dict(base_env)
        colds: list[float] = []
        if cfg.e2e_cold and name != "cli_reference":
            # Each cold run gets its own empty cache, as right after install.
            for k in range(cfg.e2e_cold_repeats if name == "cli" else 1):
                env["NUMBA_CACHE_DIR"] = str(workdir / f"numba-cache-{name}-{k}")
                wall, rc = _wall(cmd, env)
                colds.append(wall)
                codes.append(rc)
                subprocess.run(_COMPILE, env=env, capture_output=True)  # cache complete
            cold = min(colds)
        warm = [_wall(cmd, env) for _ in range(cfg.e2e_repeats)]
        codes += [c for _, c in warm]
        best = min(w for w, _ in warm)
        out[name] = {
            "command": "shiptrack " + " ".join(cmd[3:-2]),
            "cold_s": cold, "cold_all_s": colds, "warm_s": best,
            "warm_all_s": [w for w, _ in warm],
            "exit_codes": codes,
            "cold_over_floor": None if cold is None else cold / floor,
            "warm_over_floor": best / floor,
        }
    return out


# ---------------------------------------------------------------------------
# realistic: the sampled-data loop, readable against compiled, and its batches
# ---------------------------------------------------------------------------

REALISTIC = ("realistic-monohull", "realistic-cybership2")


def _realistic_problem(name: str, cfg: BenchConfig, engine: str, t_final: float | None = None):
    from shiptrack.io.scenario import load_scenario

    sets = [f'simulation.engine="{engine}"']
    horizon = t_final if t_final is not None else cfg.realistic_t_final
    if horizon is not None:
        sets.append(f"simulation.t_final={horizon}")
    return load_scenario(name, sets)


def _realistic_single(cfg: BenchConfig, log) -> list[dict[str, Any]]:
    """Each built-in realistic scenario, warm, in this process: compiled against readable.

    Both at their own horizon (monohull 200 s, CyberShip II 120 s) and, for
    CyberShip II, stretched to 200 s, the horizon of the target; and
    ``realistic-supply-dp`` (thrusters and QP allocation) over 200 s, compiled
    only, for issue 20's target of under 0.3 s.
    """
    from shiptrack.sim.engine import simulate

    rows = []
    cases = [(name, None) for name in REALISTIC]
    if cfg.realistic_t_final is None:
        cases.append(("realistic-cybership2", 200.0))
        cases.append(("realistic-supply-dp", 200.0))
    for name, horizon in cases:
        fast_pb = _realistic_problem(name, cfg, "fast", horizon)
        simulate(fast_pb)  # warm: load the kernels
        times = []
        for _ in range(cfg.realistic_repeats):
            r = simulate(fast_pb)
            times.append(r.wall_time)
        row: dict[str, Any] = {
            "scenario": name, "t_final_s": float(r.t[-1]),
            "compiled": {**_summary(times), "nfev": int(r.stats["nfev"]),
                         "steps": int(r.stats["n_steps"]),
                         "us_per_rhs": 1e6 * min(times) / max(int(r.stats["nfev"]), 1)},
        }
        if cfg.realistic_readable and (horizon is None):
            ref = simulate(_realistic_problem(name, cfg, "reference", horizon))
            row["readable"] = {"min_s": ref.wall_time, "nfev": int(ref.stats["nfev"]),
                               "us_per_rhs": 1e6 * ref.wall_time / max(ref.stats["nfev"], 1)}
            row["speedup"] = ref.wall_time / min(times)
            row["max_position_gap_m"] = float(np.abs(r.eta[:, :2] - ref.eta[:, :2]).max())
            m = r.t <= 60.0
            row["max_position_gap_60s_m"] = float(np.abs(r.eta[m, :2] - ref.eta[m, :2]).max())
        rows.append(row)
        extra = (f", readable {row['readable']['min_s']:.2f} s, {row['speedup']:.0f}x, "
                 f"gap {row['max_position_gap_m']:.1e} m" if "readable" in row else "")
        log(f"  {name} ({row['t_final_s']:g} s): compiled {1e3 * row['compiled']['min_s']:.1f} ms "
            f"({row['compiled']['nfev']} RHS, {row['compiled']['us_per_rhs']:.2f} us each)"
            + extra)
    return rows


def _realistic_batch(cfg: BenchConfig, log) -> dict[str, Any]:
    """``monte_carlo`` runs of realistic-monohull: throughput, and 1 against all cores."""
    import numba

    from shiptrack.sim.compiled.batch import monte_carlo, simulate_batch

    base = _realistic_problem("realistic-monohull", cfg, "fast")
    runs = monte_carlo(base, cfg.realistic_batch_runs, seed=2026)
    simulate_batch(runs[:2])  # warm the batch driver
    cores = numba.config.NUMBA_NUM_THREADS
    res = simulate_batch(runs, t_stat=60.0 if base.options.t_final > 60 else 0.0)
    out: dict[str, Any] = {
        "runs": len(runs), "seed": 2026, "t_final_s": base.options.t_final, "cores": cores,
        "wall_s": res.wall_time, "runs_per_s": len(runs) / res.wall_time,
        "ok": int(res.success.sum()),
        "rms_x_after_60s_m": {"median": float(np.nanmedian(res.rms_error[:, 0])),
                              "p05": float(np.nanpercentile(res.rms_error[:, 0], 5)),
                              "p95": float(np.nanpercentile(res.rms_error[:, 0], 95))},
    }
    log(f"  batch: {len(runs)} monte_carlo runs of {base.options.t_final:g} s in "
        f"{res.wall_time:.1f} s on {cores} cores ({out['runs_per_s']:.1f} runs/s, "
        f"{out['ok']} ok)")
    sub = runs[:cfg.realistic_scaling_runs]
    one, all_ = [], []
    for _ in range(cfg.realistic_scaling_passes):  # interleaved, so drift hits both
        one.append(simulate_batch(sub, threads=1).wall_time)
        all_.append(simulate_batch(sub, threads=cores).wall_time)
    ratios = [a / b for a, b in zip(one, all_, strict=True)]
    out["scaling"] = {"runs": len(sub), "passes": len(ratios), "one_core_s": one,
                      "all_cores_s": all_, "speedups": ratios,
                      "median_speedup": float(np.median(ratios))}
    log(f"  batch scaling, {len(sub)} runs, {len(ratios)} interleaved passes: 1 -> {cores} "
        f"cores median {out['scaling']['median_speedup']:.2f}x")
    return out


def run_realistic(cfg: BenchConfig, log) -> dict[str, Any]:
    """The realistic section: single runs and batches of the sampled-data loop."""
    from shiptrack.sim.compiled import sampled

    load = sampled.warm_up()
    log(f"realistic (sampled loop): compiled kernels ready in {load:.2f} s")
    return {"kernel_load_s": load, "single": _realistic_single(cfg, log),
            "batch": _realistic_batch(cfg, log)}


# ---------------------------------------------------------------------------
# work-precision: time against error for the fast path, C/CVODE and scipy
# ---------------------------------------------------------------------------

#: Nominal tolerances (``rtol = atol``) of the work-precision sweep.
WP_RTOLS = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
#: Tolerance of the reference solution the sweep's errors are measured against.
WP_REFERENCE_TOL = 1e-14
WP_ENGINES = ("fast", "c_cvode", "scipy_lsoda_python")
WP_LABELS = {"fast": "fast path (Radau5, numba)", "c_cvode": "C/CVODE BDF",
             "scipy_lsoda_python": "scipy LSODA, Python RHS"}


def equal_error_ratio(slow: list[dict], fast: list[dict], level: float) -> float | None:
    """``time_slow / time_fast`` at position error ``level``, interpolated on log-log.

    Each curve is a list of ``{"err_m", "min_s"}`` points; the time at ``level``
    is the piecewise-linear interpolation of ``log time`` against ``log error``
    over the points sorted by error.  ``None`` where ``level`` is outside
    either curve's range of errors (no extrapolation).
    """

    a, b = _time_at(slow, level), _time_at(fast, level)
    return None if a is None or b is None else a / b


def _time_at(curve: list[dict], level: float) -> float | None:
    """Wall time of ``curve`` at error ``level`` (log-log interpolation; None outside)."""
    pts = sorted((c["err_m"], c["min_s"]) for c in curve if c.get("err_m") and c.get("min_s"))
    if not pts or not pts[0][0] <= level <= pts[-1][0]:
        return None
    e, t = np.log([q[0] for q in pts]), np.log([q[1] for q in pts])
    return float(np.exp(np.interp(np.log(level), e, t)))


def _wp_levels(curves: dict[str, list[dict]]) -> list[float]:
    """Error decades (1e-k m) inside the fast path's range and at least one other's."""
    fast = [c["err_m"] for c in curves["fast"]]
    lo, hi = np.log10(min(fast)), np.log10(max(fast))
    out = []
    for k in range(int(np.floor(hi)), int(np.ceil(lo)) - 1, -1):
        if lo <= k <= hi:
            out.append(float(10.0 ** k))
    return out


def work_precision(
    k2s: tuple[float, ...] = (-10.0, -3e6),
    rtols: tuple[float, ...] = WP_RTOLS,
    *,
    t_final: float = 60.0,
    repeats: int = 15,
    passes: int = 3,
    scipy_budget_s: float = 60.0,
    exe: Path | None = None,
    workdir: Path | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Error against wall time of paper-fig1 for the three implementations.

    For each ``k2`` and each ``rtol = atol`` in ``rtols``: the fast path, the
    C/CVODE reference ``exe`` (when given) and the scipy LSODA baseline, all on
    the 0.01 s grid, in this process.  The sweep over ``rtols`` is made
    ``passes`` times; each pass times the fast path and C ``repeats`` times at
    each tolerance, one after the other, and a point's time is the minimum over
    all passes (a slow spell of a shared machine then hits every point, not all
    the repeats of one).  scipy runs once per pass where a run takes under 5 s;
    after the first run over ``scipy_budget_s`` (stopped) it is skipped at
    tighter tolerances.  The error is the largest position error (x, y, m) on
    the grid against the fast path at ``WP_REFERENCE_TOL``.  ``equal_error``
    holds the ratios of wall time at equal error (:func:`equal_error_ratio`) at
    each error decade the fast path's curve spans; ``equal_rtol`` the ratios at
    equal nominal tolerance.
    """
    from shiptrack.sim.compiled.api import integrate_arrays
    from shiptrack.sim.compiled.params import pack_options
    from shiptrack.sim.continuous import output_grid

    grid = output_grid(t_final, 0.01)
    out: dict[str, Any] = {
        "scenario": "paper-fig1", "t_final_s": t_final, "grid_points": int(grid.size),
        "rtols": list(rtols), "reference_tol": WP_REFERENCE_TOL, "repeats": repeats,
        "passes": passes, "scipy_budget_s": scipy_budget_s,
        "error": "max |x|, |y| error on the grid, m", "cases": [],
    }
    for k2 in k2s:
        p, y0, breaks, forces = _paper_arrays(k2, t_final)
        tight = integrate_arrays(p, y0, breaks, forces, grid,
                                 pack_options(WP_REFERENCE_TOL, WP_REFERENCE_TOL))[2]

        def err(Y, tight=tight):
            return float(np.abs(Y[:, :2] - tight[: len(Y), :2]).max())

        fast: dict[float, dict] = {}
        cc: dict[float, dict] = {}
        sc: dict[float, dict] = {}
        for pas in range(passes):
            stopped = False
            for tol in rtols:
                opts = pack_options(tol, tol)
                if pas == 0:
                    code, _, Y, st = integrate_arrays(p, y0, breaks, forces, grid, opts)
                    fast[tol] = {"rtol": tol, "min_s": np.inf, "err_m": err(Y),
                                 "steps": int(st[3]), "nfev": int(st[0]), "status": code}
                times = _times(functools.partial(integrate_arrays, p, y0, breaks, forces, grid,
                                                 opts), repeats)
                fast[tol]["min_s"] = min(fast[tol]["min_s"], min(times))
                if exe is not None and workdir is not None:
                    c = run_cvode(exe, workdir, [(p, y0, breaks, forces)], grid, tol, tol,
                                  repeats=repeats)
                    if pas == 0:
                        cc[tol] = {"rtol": tol, "min_s": c["min_s"], "err_m": err(c["Y"]),
                                   "steps": int(c["nsteps"][0]), "nfev": int(c["nfev"][0]),
                                   "status": int(c["status"][0])}
                    cc[tol]["min_s"] = min(cc[tol]["min_s"], c["min_s"])
                prev = sc.get(tol)
                if stopped or (prev is not None and (not prev["completed"]
                                                     or prev["min_s"] > 5.0)):
                    stopped = stopped or (prev is not None and not prev["completed"])
                    continue
                Ys, nfev, wall = scipy_baseline(paper_problem(k2, t_final), y0, t_final, grid,
                                                tol, tol, scipy_budget_s)
                if Ys is None:
                    sc[tol] = {"rtol": tol, "min_s": None, "err_m": None, "completed": False,
                               "stopped_after_s": wall}
                    stopped = True
                elif prev is None:
                    sc[tol] = {"rtol": tol, "min_s": wall, "err_m": err(Ys), "nfev": nfev,
                               "completed": True, "runs": 1}
                else:
                    prev["min_s"] = min(prev["min_s"], wall)
                    prev["runs"] += 1
        curves = {"fast": [fast[t] for t in rtols], "c_cvode": [cc[t] for t in rtols if t in cc],
                  "scipy_lsoda_python": [sc[t] for t in rtols if t in sc]}
        for tol in rtols:
            f, c, s = fast[tol], cc.get(tol), sc.get(tol)
            line = f"  k2={k2:<8g} rtol={tol:<6g} fast {_ms(f['min_s'])} ms ({f['err_m']:.1e} m)"
            if c:
                line += f" | C {_ms(c['min_s'])} ms ({c['err_m']:.1e} m)"
            if s:
                line += (f" | scipy {_ms(s['min_s'])} ms ({s['err_m']:.1e} m)" if s["completed"]
                         else f" | scipy > {scipy_budget_s:g} s (stopped)")
            log(line)
        done = {e: [c for c in v if c.get("min_s")] for e, v in curves.items()}
        equal: list[dict[str, Any]] = []
        for level in _wp_levels(done):
            equal.append({
                "err_m": level,
                "c_over_fast": equal_error_ratio(done["c_cvode"], done["fast"], level),
                "scipy_over_fast": equal_error_ratio(done["scipy_lsoda_python"], done["fast"],
                                                     level),
            })
        nominal = []
        for tol in rtols:
            f, c, s = fast[tol], cc.get(tol), sc.get(tol)
            nominal.append({
                "rtol": tol, "c_over_fast": c["min_s"] / f["min_s"] if c else None,
                "scipy_over_fast": s["min_s"] / f["min_s"] if s and s["completed"] else None,
                "err_c_over_fast": c["err_m"] / f["err_m"] if c else None,
            })
        out["cases"].append({"k2": k2, "curves": curves, "equal_error": equal,
                             "equal_rtol": nominal})
    return out


def plot_work_precision(wp: dict[str, Any], path: str | Path) -> None:
    """The work-precision figure: wall time against position error, one panel per k2."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = wp["cases"]
    fig, axes = plt.subplots(1, len(cases), figsize=(5.2 * len(cases), 4.2), squeeze=False)
    markers = {"fast": "o", "c_cvode": "s", "scipy_lsoda_python": "^"}
    for ax, case in zip(axes[0], cases, strict=True):
        for eng in WP_ENGINES:
            pts = [c for c in case["curves"][eng] if c.get("min_s")]
            if not pts:
                continue
            ax.loglog([c["err_m"] for c in pts], [1e3 * c["min_s"] for c in pts],
                      marker=markers[eng], label=WP_LABELS[eng])
            for c in pts:
                ax.annotate(f"{c['rtol']:.0e}".replace("e-0", "e-"),
                            (c["err_m"], 1e3 * c["min_s"]), textcoords="offset points",
                            xytext=(3, 3), fontsize=6, color="0.4")
        ax.set_xlabel("largest position error on the 0.01 s grid (m)")
        ax.set_ylabel("wall time, min of repeats (ms)")
        ax.set_title(f"paper-fig1, {wp['t_final_s']:g} s, k2 = {case['k2']:g}")
        ax.grid(True, which="major", alpha=0.3)
        ax.invert_xaxis()
        ax.legend(fontsize=7)
    fig.suptitle(f"Work-precision, rtol = atol from {max(wp['rtols']):g} to {min(wp['rtols']):g} "
                 f"(labels); reference: fast path at {wp['reference_tol']:g}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_work_precision(wp: dict[str, Any]) -> str:
    """The equal-error ratios of ``wp`` as a Markdown table (as in docs/performance.md)."""
    lines = ["| k2 | position error (m) | fast path (ms) | C/CVODE / fast | scipy / fast |",
             "|---|---|---|---|---|"]
    for case in wp["cases"]:
        fast = [c for c in case["curves"]["fast"] if c.get("min_s")]
        for row in case["equal_error"]:
            ms = 1e3 * (_time_at(fast, row["err_m"]) or float("nan"))
            lines.append(f"| {case['k2']:g} | {row['err_m']:.0e} | {ms:.2f} | "
                         f"{_ratio(row['c_over_fast'])} | {_ratio(row['scipy_over_fast'])} |")
    return "\n".join(lines)


def _ratio(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}x"


# ---------------------------------------------------------------------------
# why monte_carlo runs end filter_singular
# ---------------------------------------------------------------------------


def _reference_velocity_body(run) -> np.ndarray:
    """``J(psi0)^T eta_d'(0)``: the body-frame velocity of the reference at t = 0."""
    _, vd, _ = run.reference.evaluate(0.0)
    c, s = np.cos(run.eta0[2]), np.sin(run.eta0[2])
    return np.array([c * vd[0] + s * vd[1], -s * vd[0] + c * vd[1], vd[2]])


def singular_study(
    n: int = 1000, t_final: float = 10.0, seeds: tuple[int, ...] = (2024, 1, 2),
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Fraction of :func:`fig2_batch`-style runs that end ``filter_singular``, by factor.

    Each case is ``n`` runs of ``monte_carlo`` on the benchmark batch's base
    (paper-fig1 vessel and reference, output feedback, rtol = atol = 1e-8,
    ``t_final`` s) with one factor changed: the disturbance magnitude (a
    multiple of the batch's (2e6 N, 2e6 N, 2e7 N m)), ``k2``, the initial
    heading or position spread, or an initial velocity equal to the
    reference's (``nu0 = J(psi0)^T eta_d'(0)`` instead of rest).  Each case
    records the fraction, the latest time a singular run ended, the filter
    axis that reached pi/2 (count per axis) and, per seed, whether the
    singular runs are the same runs as with no disturbance.
    """
    import dataclasses

    from shiptrack.sim.compiled import monte_carlo, simulate_batch

    base = fig2_batch(1, t_final)[0]
    mag = np.array((2e6, 2e6, 2e7))
    cases: list[dict[str, Any]] = []
    undisturbed: dict[int, np.ndarray] = {}

    def run(label: str, seed: int, **kw) -> None:
        nu_ref = kw.pop("nu_ref", False)
        scale = kw.pop("scale", 1.0)
        runs = monte_carlo(base, n, seed=seed, magnitude=tuple(scale * mag), hold=0.1, **kw)
        if nu_ref:
            runs = [dataclasses.replace(r, nu0=_reference_velocity_body(r)) for r in runs]
        b = simulate_batch(runs, store="final", t_stat=0.0)
        sing = b.status_code == 1
        axis = np.argmax(np.abs(b.y_end[sing, 6:]), axis=1)
        row: dict[str, Any] = {
            "case": label, "seed": seed, "runs": n, "t_final_s": t_final,
            "disturbance_scale": scale, "k2": kw.get("k2", -3e6),
            "position_spread_m": kw.get("position_spread", 10.0),
            "heading_spread_rad": kw.get("heading_spread", 1.0),
            "nu0": "reference velocity" if nu_ref else "rest",
            "filter_singular": int(sing.sum()), "fraction": float(sing.mean()),
            "diverged": int((b.status_code == 2).sum()),
            "latest_singular_t_s": float(b.t_end[sing].max()) if sing.any() else None,
            "singular_axis_counts": {k: int((axis == i).sum())
                                     for i, k in enumerate(("x", "y", "psi"))},
        }
        if scale == 0.0 and label == "disturbance":
            undisturbed[seed] = sing
        elif seed in undisturbed and label == "disturbance":
            row["same_runs_as_undisturbed"] = bool(np.array_equal(sing, undisturbed[seed]))
        cases.append(row)
        log(f"  {label:<14} seed {seed:<5} {row['filter_singular']:4d}/{n} singular "
            f"(scale {scale:g}, k2 {row['k2']:g}, heading +-{row['heading_spread_rad']:g}, "
            f"position +-{row['position_spread_m']:g}, nu0 {row['nu0']}), latest at "
            f"{row['latest_singular_t_s']}")

    for seed in seeds:
        for scale in (0.0, 1.0, 16.0):
            run("disturbance", seed, scale=scale)
    for k2 in (-10.0, -1e3, -1e5):
        run("k2", seeds[0], k2=k2)
    for hs in (0.25, 0.5):
        run("heading", seeds[0], heading_spread=hs)
    for ps in (2.5, 20.0):
        run("position", seeds[0], position_spread=ps)
    run("nu0", seeds[0], nu_ref=True)
    return {"runs": n, "t_final_s": t_final, "seeds": list(seeds), "cases": cases}


def format_singular(study: dict[str, Any]) -> str:
    """The cases of :func:`singular_study` as a Markdown table (as in docs/performance.md)."""
    lines = ["| changed | seed | disturbance | k2 | initial heading | initial position "
             "| initial velocity | filter_singular | latest end (s) | axis at pi/2 (x/y/psi) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in study["cases"]:
        same = c.get("same_runs_as_undisturbed")
        dist = f"{c['disturbance_scale']:g}x" + (" (same runs as 0x)" if same else "")
        late = "-" if c["latest_singular_t_s"] is None else f"{c['latest_singular_t_s']:.2g}"
        ax = c["singular_axis_counts"]
        lines.append(
            f"| {c['case']} | {c['seed']} | {dist} | {c['k2']:g} "
            f"| +-{c['heading_spread_rad']:g} rad | +-{c['position_spread_m']:g} m "
            f"| {c['nu0']} | {c['filter_singular']}/{c['runs']} "
            f"| {late} | {ax['x']}/{ax['y']}/{ax['psi']} |")
    return "\n".join(lines)


def run_work_precision(cfg: BenchConfig, log, *, png: str | Path | None) -> dict[str, Any]:
    """``shiptrack bench --only work-precision``: the sweep, the single runs, the figure.

    Also the filter_singular study (:func:`singular_study`), whose numbers
    docs/performance.md quotes.
    """
    from shiptrack.sim.compiled.api import warm_up

    res: dict[str, Any] = {"jit_load_s": warm_up()}
    with tempfile.TemporaryDirectory(prefix="shiptrack-bench-") as tmp:
        workdir = Path(tmp)
        exe, why = build_cvode(workdir)
        res["c_reference"] = {"available": exe is not None, "detail": why}
        log(f"C/CVODE reference: {why}")
        log("single runs:")
        res["single"] = _single_runs(cfg, exe, workdir, log)
        log("work-precision:")
        res["work_precision"] = work_precision(
            t_final=cfg.t_final, repeats=cfg.repeats, scipy_budget_s=cfg.scipy_budget_s,
            passes=3 if cfg.t_final >= 60.0 else 1,
            rtols=WP_RTOLS if cfg.t_final >= 60.0 else (1e-6, 1e-8, 1e-10),
            exe=exe, workdir=workdir, log=log)
    if png is not None:
        plot_work_precision(res["work_precision"], png)
        res["work_precision"]["png"] = str(png)
    log("filter_singular study:")
    res["filter_singular"] = singular_study(
        n=cfg.batch_runs, t_final=min(10.0, cfg.batch_t_final), log=log)
    return res


# ---------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f} s"


def _ms(x: float | None) -> str:
    return "      -" if x is None else f"{1e3 * x:8.3f}"


def _single_line(row: dict) -> str:
    f, s, c = row["fast"], row["scipy_lsoda_python"], row.get("c_cvode")
    parts = [f"  k2={row['k2']:<8g} rtol={row['rtol']:<6g}",
             f"fast {_ms(f['min_s'])} ms (err {f['pos_err_m']:.1e} m)",
             f"scipy {_ms(s['min_s']) if s['completed'] else '   >budget'} ms"]
    if c:
        parts.append(f"C/CVODE {_ms(c['min_s'])} ms (err {c['pos_err_m']:.1e} m)")
    return " | ".join(parts)


def _targets(res: dict) -> dict[str, Any]:
    t: dict[str, Any] = {}
    for row in res.get("single", []):
        key = f"k2={row['k2']:g},rtol={row['rtol']:g}"
        if row["rtol"] == 1e-8:
            if row["speedup_vs_c"] is not None:
                t[f"single {key}: >= 2x faster than C/CVODE"] = row["speedup_vs_c"] >= 2.0
            if row["speedup_vs_scipy"] is not None:
                t[f"single {key}: >= 25x faster than scipy"] = row["speedup_vs_scipy"] >= 25.0
        elif row["speedup_vs_c"] is not None:
            t[f"tight {key}: no slower than C/CVODE"] = row["speedup_vs_c"] >= 1.0
    b = res.get("batch")
    if b and b["cores"] >= 2:
        t["batch: >= 1.7x from 1 to 2 cores"] = b["speedup_all_cores"] >= 1.7
    if b and "per_core_fast_over_c" in b:
        t["batch: per-core throughput >= 2x C/CVODE"] = b["per_core_fast_over_c"] >= 2.0
    lat = res.get("latency")
    if lat:
        t["controller step from Python <= 1 us"] = lat["controller_from_python_ns"] <= 1000.0
    if lat and "controller_compiled_over_c" in lat:
        t["controller step compiled <= 2x C"] = lat["controller_compiled_over_c"] <= 2.0
    real = res.get("realistic")
    if real:
        for row in real["single"]:
            if row["t_final_s"] >= 199.0 and row["scenario"] == "realistic-supply-dp":
                # Issue 20: thrusters, allocation and the sea state, median of the repeats.
                t["realistic realistic-supply-dp (200 s) compiled warm median < 0.3 s"] = (
                    row["compiled"]["median_s"] < 0.3)
            elif row["t_final_s"] >= 199.0:
                t[f"realistic {row['scenario']} (200 s) compiled warm < 0.2 s"] = (
                    row["compiled"]["min_s"] < 0.2)
            if "speedup" in row:
                t[f"realistic {row['scenario']}: compiled >= 100x the readable loop"] = (
                    row["speedup"] >= 100.0)
                # The gap is read over the first 60 s, or the whole run when shorter
                # (5 s under --quick): the target says which.
                window = min(60.0, row["t_final_s"])
                t[f"realistic {row['scenario']}: positions within 1e-5 m over "
                  f"{'the whole ' if window < 60.0 else ''}{window:g} s"
                  f"{' run' if window < 60.0 else ''}"] = row["max_position_gap_60s_m"] <= 1e-5
        b = real["batch"]
        if b["runs"] >= 1000:
            t["realistic batch: 1000 monohull runs < 3 min"] = b["wall_s"] < 180.0
        if b["cores"] >= 2 and b["scaling"]["passes"] >= 5:
            t["realistic batch: median 1 -> 2 core speed-up >= 1.6x"] = (
                b["scaling"]["median_speedup"] >= 1.6)
    e2e = res.get("end_to_end")
    if e2e:
        cli = e2e["cli"]
        # No cold target: a cold run compiles the engine in the foreground once (issue
        # 13: the engine depends on the scenario alone), which the old target predates.
        t["end-to-end shiptrack run paper-fig1 warm <= 2x floor"] = cli["warm_over_floor"] <= 2.0
    return t


def format_table(res: dict) -> str:
    """The single-run table of ``res`` as Markdown."""
    lines = [
        "| k2 | rtol=atol | fast path (ms, min/median) | scipy LSODA py (ms) "
        "| C/CVODE (ms, min/median) | fast vs scipy | fast vs C | pos. error fast / C (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in res["single"]:
        f, s, c = row["fast"], row["scipy_lsoda_python"], row.get("c_cvode")
        cs = f"{1e3 * c['min_s']:.3f} / {1e3 * c['median_s']:.3f}" if c else "n/a"
        ss = f"{1e3 * s['min_s']:.1f}" if s["completed"] else f"> {s['min_s']:.0f} s (stopped)"
        vs = f"{row['speedup_vs_scipy']:.0f}x" if row["speedup_vs_scipy"] else "-"
        vc = f"{row['speedup_vs_c']:.2f}x" if row["speedup_vs_c"] else "-"
        ce = f"{c['pos_err_m']:.1e}" if c else "-"
        lines.append(
            f"| {row['k2']:g} | {row['rtol']:g} | {1e3 * f['min_s']:.3f} / "
            f"{1e3 * f['median_s']:.3f} | {ss} | {cs} | {vs} | {vc} | "
            f"{f['pos_err_m']:.1e} / {ce} |"
        )
    return "\n".join(lines)


def run_bench(quick: bool = False, out: str | None = None, *,
              log: Callable[[str], None] = print, only: str | None = None,
              png: str | Path | None = None) -> dict[str, Any]:
    """Run the benchmark, print a table, write JSON to ``out``; return the result dict.

    Parameters
    ----------
    quick : bool
        Small sizes (5 s runs, 8-run batch, warm end-to-end only...), for tests.
    out : str, optional
        Path of the JSON file to write.
    log : callable
        Where progress and the table go (default ``print``).
    only : {None, "realistic", "work-precision", "nmpc", "step"}
        ``"realistic"``: the sampled-loop section alone (about 2-4 min).
        ``"step"``: p50 and p99 latency of one real-time step, compiled and
        readable (:mod:`shiptrack.studies.step_bench`, about 1 min).
        ``"nmpc"``: the NMPC law's solve time per tick and constraint violations
        at horizons 20 and 40 (:mod:`shiptrack.studies.nmpc_bench`, about 2 min).
        ``"work-precision"``: the single runs, the work-precision sweep
        (:func:`work_precision`) and the filter_singular study
        (:func:`singular_study`), about 5-8 min.
    png : str or Path, optional
        With ``only="work-precision"``: where to draw the figure (default
        ``work-precision.png`` in the ``images/`` folder next to ``out`` if there
        is one, else next to ``out``; none without ``out``).

    Returns
    -------
    dict
        Keys: ``machine``, ``config``, ``jit_load_s``, ``c_reference``,
        ``single``, ``latency``, ``batch``, ``end_to_end``, ``targets``,
        ``table``.
    """
    if only not in (None, "realistic", "work-precision", "nmpc", "step"):
        raise ValueError('only must be None, "realistic", "work-precision", "nmpc" or "step", '
                         f'got {only!r}')
    if only == "step":  # the real-time step (shiptrack.sim.realtime)
        from shiptrack.studies.step_bench import run_step_bench

        res = run_step_bench(quick=quick, log=log)
        log("")
        log(res["table"])
        if out is not None:
            Path(out).write_text(json.dumps({"step": res}, indent=2, default=_json_default))
            log(f"wrote {out}")
        return {"step": res, "targets": res["targets"]}
    if only == "nmpc":  # CasADi, no numba
        from shiptrack.studies.nmpc_bench import run_nmpc_bench

        res = run_nmpc_bench(t_final=10.0 if quick else 100.0, log=log)
        log("")
        log(res["table"])
        if out is not None:
            Path(out).write_text(json.dumps({"nmpc": res}, indent=2, default=_json_default))
            log(f"wrote {out}")
        return {"nmpc": res}
    import numba
    import scipy

    cfg = (BenchConfig.quick() if quick else BenchConfig.realistic_only() if only == "realistic"
           else BenchConfig())
    res: dict[str, Any] = {
        "machine": {
            "platform": platform.platform(), "processor": platform.processor(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
        },
        "quick": quick,
        "config": cfg.__dict__.copy(),
    }
    if only == "realistic":
        return _finish(res, cfg, log, out, realistic_only=True)
    if only == "work-precision":
        if png is None and out is not None:
            images = Path(out).parent / "images"
            png = (images if images.is_dir() else Path(out).parent) / "work-precision.png"
        res.update(run_work_precision(cfg, log, png=png))
        res["table"] = format_table(res)
        res["work_precision_table"] = format_work_precision(res["work_precision"])
        res["filter_singular_table"] = format_singular(res["filter_singular"])
        log("")
        log(res["table"])
        log("")
        log(res["work_precision_table"])
        if out is not None:
            Path(out).write_text(json.dumps(res, indent=2, default=_json_default))
            log(f"wrote {out}")
        return res
    from shiptrack.sim.compiled.api import warm_up

    res["jit_load_s"] = warm_up()
    log(f"shiptrack bench ({'quick' if quick else 'full'}): kernels ready in "
        f"{res['jit_load_s']:.2f} s")
    with tempfile.TemporaryDirectory(prefix="shiptrack-bench-") as tmp:
        workdir = Path(tmp)
        exe, why = build_cvode(workdir)
        res["c_reference"] = {"available": exe is not None, "detail": why}
        log(f"C/CVODE reference: {why}")
        log("single runs (paper-fig1, 60 s):" if not quick else "single runs (quick):")
        res["single"] = _single_runs(cfg, exe, workdir, log)
        res["latency"] = _latency(cfg, exe)
        log("latency: " + ", ".join(f"{k} {v:.1f}" for k, v in res["latency"].items()))
        res["batch"] = _batch(cfg, exe, workdir, log)
        if cfg.end_to_end:
            res["end_to_end"] = _end_to_end(cfg, workdir)
            e = res["end_to_end"]
            log(f"end to end: floor {e['import_floor_s']:.2f} s; " + "; ".join(
                f"{k} cold {_s(e[k]['cold_s'])} warm {_s(e[k]['warm_s'])}"
                for k in ("cli", "cli_fast", "cli_reference")))
    return _finish(res, cfg, log, out)


def _finish(res: dict[str, Any], cfg: BenchConfig, log, out: str | None, *,
            realistic_only: bool = False) -> dict[str, Any]:
    res["realistic"] = run_realistic(cfg, log)
    res["targets"] = _targets(res)
    res["table"] = "" if realistic_only else format_table(res)
    log("")
    log(res["table"])
    log("")
    for name, ok in res["targets"].items():
        log(f"  [{'met' if ok else 'NOT met'}] {name}")
    if out is not None:
        Path(out).write_text(json.dumps(res, indent=2, default=_json_default))
        log(f"wrote {out}")
    return res


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


if __name__ == "__main__":  # pragma: no cover
    import argparse

    ap = argparse.ArgumentParser(prog="python -m shiptrack.studies.bench")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    run_bench(a.quick, a.out)
