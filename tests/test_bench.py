"""``shiptrack bench --quick`` runs and writes valid JSON with the expected keys.

No test asserts on a time: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import json

import pytest

pytest.importorskip("numba")

from shiptrack.studies.bench import paper_problem, readable_rhs, run_bench  # noqa: E402


def test_quick_bench_writes_json_with_expected_keys(tmp_path):
    out = tmp_path / "bench.json"
    lines: list[str] = []
    result = run_bench(quick=True, out=str(out), log=lines.append)
    data = json.loads(out.read_text())
    for key in ("machine", "config", "jit_load_s", "c_reference", "single", "latency", "batch",
                "end_to_end", "targets", "table"):
        assert key in data
    assert data["quick"] is True
    assert len(data["single"]) == 4
    assert {(r["k2"], r["rtol"]) for r in data["single"]} == {
        (-3e6, 1e-8), (-3e6, 1e-10), (-10.0, 1e-8), (-10.0, 1e-10)}
    for row in data["single"]:
        assert row["fast"]["status"] == 0
        assert row["fast"]["min_s"] > 0 and row["fast"]["nfev"] > 0
        assert row["fast"]["pos_err_m"] < 1e-5
        assert "scipy_lsoda_python" in row
        assert ("c_cvode" in row) == data["c_reference"]["available"]
    lat = data["latency"]
    for key in ("rhs_compiled_ns", "rhs_from_python_ns", "controller_compiled_ns",
                "controller_from_python_ns", "jacobian_compiled_ns"):
        assert lat[key] > 0
    batch = data["batch"]
    assert batch["fast_1_threads"]["runs_per_s"] > 0
    assert "speedup_all_cores" in batch
    assert data["end_to_end"]["import_floor_s"] > 0
    assert all(isinstance(v, bool) for v in data["targets"].values())
    assert "| k2 |" in data["table"] and any("|" in line for line in lines)
    assert result["table"] == data["table"]


def test_the_scipy_baseline_integrates_the_readable_engines_rhs():
    import numpy as np

    from shiptrack.sim.compiled import kernels as K
    from shiptrack.sim.compiled.params import pack_params

    problem = paper_problem(-3e6, 10.0)
    f = readable_rhs(problem)
    f.tau_w[:] = [1e5, -2e5, 3e6]
    p = pack_params(problem.vessel, problem.reference, -3e6)
    y = np.array([5.0, 5.0, 7.0, 0.1, 0.2, 0.01, 0.1, 0.2, 0.3])
    dy = np.empty(9)
    K.rhs(1.3, y, p, np.array(f.tau_w), dy)
    np.testing.assert_allclose(f(1.3, y), dy, rtol=1e-12, atol=1e-6)


# ---- the C/CVODE twin (bench/closed_loop_cvode.c) against the fast path ----------


@pytest.fixture(scope="module")
def c_twin(tmp_path_factory):
    """The C twin, built as the benchmark builds it; skips without gcc or SUNDIALS."""
    from shiptrack.studies.bench import build_cvode

    workdir = tmp_path_factory.mktemp("cvode")
    exe, why = build_cvode(workdir)
    if exe is None:
        pytest.skip(f"C/CVODE twin not built: {why}")
    return exe, workdir


@pytest.mark.parametrize("k2", [-10.0, -3e6])
def test_the_c_twin_matches_the_fast_path_on_the_grid(c_twin, k2):
    """paper-fig1, 60 s: the twin's samples are the fast path's grid, and its states agree.

    Against the fast path at rtol = atol = 1e-14: every state within 1e-6 at
    rtol = atol = 1e-10 (measured: 1.3e-7 at k2 = -10, 6e-9 at -3e6), positions
    within 1e-5 m at 1e-8 (measured 1.7e-6 m), on all 6001 points of the 0.01 s grid.
    """
    import numpy as np

    from shiptrack.sim.compiled.api import integrate_arrays
    from shiptrack.sim.compiled.params import pack_options
    from shiptrack.sim.continuous import output_grid
    from shiptrack.studies.bench import _paper_arrays, run_cvode

    exe, workdir = c_twin
    grid = output_grid(60.0, 0.01)
    p, y0, breaks, forces = _paper_arrays(k2, 60.0)
    code, t, Y, _ = integrate_arrays(p, y0, breaks, forces, grid, pack_options(1e-14, 1e-14))
    assert code == 0
    c = run_cvode(exe, workdir, [(p, y0, breaks, forces)], grid, 1e-10, 1e-10)
    assert int(c["status"][0]) == 0
    np.testing.assert_array_equal(c["t"], t)  # t = 0, then every grid point, nothing else
    assert np.abs(c["Y"] - Y).max() < 1e-6
    c8 = run_cvode(exe, workdir, [(p, y0, breaks, forces)], grid, 1e-8, 1e-8)
    np.testing.assert_array_equal(c8["t"], t)
    assert np.abs(c8["Y"][:, :2] - Y[:, :2]).max() < 1e-5


def test_the_c_twin_gives_the_fast_paths_statuses_events_and_end_states(c_twin):
    """60 Figure-2-style runs of 2 s (20 disturbance segments, 7 end filter_singular)."""
    import numpy as np

    from shiptrack.sim.compiled.batch import _pack, run_packed
    from shiptrack.studies.bench import fig2_batch, run_cvode

    exe, workdir = c_twin
    runs = fig2_batch(60, 2.0)
    y0, p, breaks, forces, nseg, grid, opts = _pack(runs, t_stat=0.0)
    fast = run_packed(y0, p, breaks, forces, nseg, grid, opts)
    packed = [(p[i], y0[i], breaks[i, : nseg[i] + 1], forces[i, : nseg[i]])
              for i in range(len(runs))]
    c = run_cvode(exe, workdir, packed, grid, 1e-10, 1e-10, store=False)
    np.testing.assert_array_equal(c["status"], fast.status_code)
    singular = fast.status_code == 1
    assert 0 < singular.sum() < len(runs)
    # the event: the same instant (about 0.3 us) to 1e-3 of itself
    np.testing.assert_allclose(c["t_end"][singular], fast.t_end[singular], rtol=1e-3)
    ok = ~singular
    np.testing.assert_array_equal(c["t_end"][ok], fast.t_end[ok])
    assert np.abs(c["y_end"][ok, :3] - fast.y_end[ok, :3]).max() < 1e-5


def test_equal_error_ratio_interpolates_time_on_log_log():
    from shiptrack.studies.bench import equal_error_ratio

    fast = [{"err_m": 1e-4, "min_s": 1e-3}, {"err_m": 1e-8, "min_s": 4e-3}]
    slow = [{"err_m": 1e-3, "min_s": 2e-3}, {"err_m": 1e-7, "min_s": 2e-2}]
    # slow at 1e-6: log-linear between (1e-3, 2e-3) and (1e-7, 2e-2): 2e-3 * 10**0.75
    # fast at 1e-6: 1e-3 * 4**0.5 = 2e-3
    assert equal_error_ratio(slow, fast, 1e-6) == pytest.approx(10 ** 0.75)
    assert equal_error_ratio(slow, fast, 1e-8) is None  # outside slow's range: no extrapolation
    assert equal_error_ratio(slow, fast, 1e-4) == pytest.approx(2e-3 * 10 ** 0.25 / 1e-3)


def test_quick_work_precision_writes_json_and_figure(tmp_path):
    out = tmp_path / "wp.json"
    png = tmp_path / "wp.png"
    run_bench(quick=True, out=str(out), only="work-precision", png=png, log=lambda s: None)
    data = json.loads(out.read_text())
    assert png.stat().st_size > 10_000
    wp = data["work_precision"]
    assert [c["k2"] for c in wp["cases"]] == [-10.0, -3e6]
    for case in wp["cases"]:
        fast = case["curves"]["fast"]
        assert [f["rtol"] for f in fast] == wp["rtols"]
        assert all(f["status"] == 0 and f["err_m"] < 1e-4 for f in fast)
        assert case["equal_error"], "the fast path spans at least one error decade"
        if data["c_reference"]["available"]:
            assert all(c["status"] == 0 for c in case["curves"]["c_cvode"])
    assert len(data["single"]) == 4
    assert {c["case"] for c in data["filter_singular"]["cases"]} >= {"disturbance", "nu0"}
    assert "| k2 | position error (m) |" in data["work_precision_table"]


def test_filter_singular_runs_come_from_the_initial_transient_not_the_disturbance():
    """The explanation in docs/performance.md, on 200 runs of 1 ms.

    The same runs end filter_singular with no disturbance and with 16 times the
    batch's, within the first 0.4 us; none does when the ship starts with the
    reference's velocity or with headings within +-0.25 rad.
    """
    import dataclasses

    import numpy as np

    from shiptrack.sim.compiled import monte_carlo, simulate_batch
    from shiptrack.studies.bench import _reference_velocity_body, fig2_batch

    base = fig2_batch(1, 1e-3)[0]
    mag = np.array((2e6, 2e6, 2e7))

    def singular(runs):
        b = simulate_batch(runs, store="final")
        return b.status_code == 1, b.t_end

    quiet, t_end = singular(monte_carlo(base, 200, seed=2024, magnitude=tuple(0 * mag)))
    loud, _ = singular(monte_carlo(base, 200, seed=2024, magnitude=tuple(16 * mag)))
    assert 10 <= quiet.sum() <= 40
    np.testing.assert_array_equal(quiet, loud)
    assert t_end[quiet].max() < 4e-7
    moving = [dataclasses.replace(r, nu0=_reference_velocity_body(r))
              for r in monte_carlo(base, 200, seed=2024)]
    assert not singular(moving)[0].any()
    assert not singular(monte_carlo(base, 200, seed=2024, heading_spread=0.25))[0].any()


def test_bench_check_exits_1_when_a_target_is_missed(monkeypatch, capsys):
    """--check: exit 1 naming the missed targets; without it (or all met) exit 0."""
    from shiptrack import cli
    from shiptrack.studies import bench

    targets = {"single k2=-3e+06,rtol=1e-08: >= 25x faster than scipy": True,
               "batch: >= 1.7x from 1 to 2 cores": False}
    monkeypatch.setattr(bench, "run_bench", lambda **k: {"targets": dict(targets)})
    assert cli.main(["bench", "--quick", "--check"]) == 1
    err = capsys.readouterr().err
    assert "bench --check: 1 target(s) NOT met: batch: >= 1.7x from 1 to 2 cores" in err
    assert cli.main(["bench", "--quick"]) == 0  # without --check: the figures only
    targets["batch: >= 1.7x from 1 to 2 cores"] = True
    assert cli.main(["bench", "--quick", "--check"]) == 0


def test_quick_agreement_target_names_the_run_length_it_reads():
    """The realistic agreement target reads the first 60 s, or the whole shorter run."""
    from shiptrack.studies.bench import _targets

    def res(t_final):
        return {"realistic": {"single": [{
            "scenario": "realistic-monohull", "t_final_s": t_final, "speedup": 150.0,
            "max_position_gap_60s_m": 2e-6, "compiled": {"min_s": 0.1}}],
            "batch": {"runs": 4, "cores": 1, "scaling": {"passes": 1}}}}

    quick = [k for k in _targets(res(5.0)) if "positions within" in k]
    assert quick == ["realistic realistic-monohull: positions within 1e-5 m over the whole "
                     "5 s run"]
    full = [k for k in _targets(res(200.0)) if "positions within" in k]
    assert full == ["realistic realistic-monohull: positions within 1e-5 m over 60 s"]


def test_c_reference_outside_a_checkout_is_skipped_by_name(tmp_path, monkeypatch):
    """Without bench/closed_loop_cvode.c: skipped, saying how to get it; with the env
    variable pointing at the source, found (from any working directory)."""
    from pathlib import Path

    from shiptrack.studies import bench

    checkout = Path(bench.__file__).resolve().parents[3] / "bench" / bench.C_SOURCE
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(bench.BENCH_DIR_ENV, raising=False)
    if checkout.is_file():  # an editable install: found next to the package
        assert bench._bench_dir() == checkout.parent
    monkeypatch.setattr(bench, "__file__", str(tmp_path / "a" / "b" / "c" / "bench.py"))
    assert bench._bench_dir() is None
    exe, why = bench.build_cvode(tmp_path)
    assert exe is None and why.startswith("skipped (the C/CVODE reference")
    assert "source checkout" in why and bench.BENCH_DIR_ENV in why
    assert "libsundials-dev" in why
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / bench.C_SOURCE).write_text("/* stand-in */\n")
    monkeypatch.setenv(bench.BENCH_DIR_ENV, str(tmp_path / "src"))
    assert bench._bench_dir() == tmp_path / "src"


def test_supply_dp_target_reads_the_median_of_a_200_s_compiled_run():
    """Issue 20's target: a compiled 200 s realistic-supply-dp run under 0.3 s (median)."""
    from shiptrack.studies.bench import _targets

    def res(median):
        return {"realistic": {"single": [{
            "scenario": "realistic-supply-dp", "t_final_s": 200.0,
            "compiled": {"min_s": 0.1, "median_s": median}}],
            "batch": {"runs": 4, "cores": 1, "scaling": {"passes": 1}}}}

    key = "realistic realistic-supply-dp (200 s) compiled warm median < 0.3 s"
    assert _targets(res(0.25)) == {key: True}
    assert _targets(res(0.35)) == {key: False}
