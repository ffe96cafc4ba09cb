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
