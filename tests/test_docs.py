"""The docs say what the code does: key table in sync, examples run."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import pytest

import shiptrack
from shiptrack.io.schema import KEYS, markdown_table
from shiptrack.sim import signals
from shiptrack.sim.result import COLUMNS

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_scenarios_doc_has_the_generated_key_table():
    text = (DOCS / "scenarios.md").read_text()
    assert markdown_table() in text, "regenerate the table: shiptrack.io.schema.markdown_table()"
    for key in KEYS:
        assert f"`{key}`" in text


def test_scenarios_doc_lists_every_output_column():
    text = (DOCS / "scenarios.md").read_text()
    assert signals.markdown_table() in text, (
        "regenerate the column table: shiptrack.sim.signals.markdown_table()")
    for column in COLUMNS:
        assert f"`{column}`" in text, column


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_quickstart_examples_run(tmp_path, monkeypatch, capsys):
    """Runs each code block of docs/quickstart.md, checking the printed claims."""
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    blocks = _python_blocks(DOCS / "quickstart.md")
    assert len(blocks) == 3
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "quickstart.md", "exec"), namespace)  # our own docs, not input
    out = capsys.readouterr().out
    assert "ok reached t_final" in out
    assert "N m" in out
    assert f"rad {shiptrack.__version__}" in out
    assert "SimulationResult('paper-fig1', status='ok'" in out
    assert "filter_singular" in out
    assert "controller.k2: expected a number" in out
    # The error messages the page quotes are what the code prints ("..." elides).
    quoted = re.findall(r"print\((?:bad\.message|err)\)\s+# (.*)", "".join(blocks))
    assert len(quoted) == 2
    for quote in quoted:
        fragments = [f.strip() for f in quote.split("...") if f.strip()]
        assert fragments and all(f in out for f in fragments), (quote, out)
    assert (tmp_path / "errors.png").exists()
    assert (tmp_path / "run.gif").exists()
    settle = namespace["summary"]["settling_time_s"]
    assert settle["x"] == pytest.approx(5.53, abs=0.02)


def test_errata_doc_names_only_existing_tests():
    """Every ``tests/x.py::name`` in docs/paper-errata.md is a test function that exists."""
    import ast

    root = DOCS.parent
    text = (DOCS / "paper-errata.md").read_text()
    nodes = set(re.findall(r"(tests/[\w/]+\.py)::(\w+)", text))
    assert len(nodes) >= 30
    for path, name in nodes:
        tree = ast.parse((root / path).read_text())
        names = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        assert name in names, f"{path}::{name} named in paper-errata.md does not exist"


def _section(path: Path, heading: str) -> str:
    text = path.read_text()
    start = text.index(heading)
    end = text.find("\n## ", start + len(heading))
    return text[start:end if end > 0 else None]


def test_the_sampled_performance_figures_come_from_the_stored_bench_run():
    """Every figure of the compiled sampled-loop table is the JSON's, rounded as printed."""
    import json

    sec = _section(DOCS / "performance.md", "## The sampled-data loop, compiled")
    run = json.loads((DOCS / "bench-2026-12-14-realistic.json").read_text())["realistic"]
    rows = {(r["scenario"], r["t_final_s"]): r for r in run["single"]}
    mono, cs2 = rows[("realistic-monohull", 200.0)], rows[("realistic-cybership2", 120.0)]
    for row in (mono, cs2):
        assert f"{row['readable']['min_s']:.1f} s" in sec
        assert f"{row['compiled']['min_s']:.3f} s" in sec
        assert f"{row['speedup']:.0f}x" in sec
        assert f"{row['readable']['nfev']:,} / {row['compiled']['nfev']:,}" in sec
        assert f"{row['max_position_gap_m']:.1e} m" in sec
    b = run["batch"]
    assert f"took {b['wall_s']:.1f} s on {b['cores']} cores" in sec
    assert f"{b['scaling']['median_speedup']:.2f}x" in sec
    assert b["runs"] == 1000 and b["ok"] == 1000
    assert f"{b['rms_x_after_60s_m']['median']:.2f} m" in sec


def test_the_sampled_performance_example_runs(capsys):
    blocks = _python_blocks(DOCS / "performance.md")
    example = next(b for b in blocks if "monte_carlo(base" in b)
    exec(compile(example, "performance.md", "exec"), {})  # our own docs, not input
    out = capsys.readouterr().out.split()
    assert out[0] == "compiled" and out[1] == "20"


def test_the_realism_quick_use_example_runs(capsys):
    (block,) = _python_blocks(DOCS / "realism.md")
    exec(compile(block, "realism.md", "exec"), {})  # our own docs, not input
    assert capsys.readouterr().out.startswith("ok [")


# ---- docs/performance.md: the issue-9 run (fixed C reference, work-precision, filter_singular)

WORK_PRECISION_RUN = DOCS / "bench-2026-12-15-work-precision.json"


def _subsection(path: Path, heading: str) -> str:
    """From ``heading`` to the next heading of any level."""
    text = path.read_text()
    start = text.index(heading)
    end = text.find("\n#", start + len(heading))
    return text[start:end if end > 0 else None]


def _work_precision_run() -> dict:
    import json

    return json.loads(WORK_PRECISION_RUN.read_text())


def test_the_performance_usage_example_and_its_filter_singular_remedy_run(capsys):
    """The "Using it" example runs as written, and so does the remedy shown for its
    filter_singular runs, which needs the example's ``runs``."""
    pytest.importorskip("numba")
    blocks = _python_blocks(DOCS / "performance.md")
    example = next(b for b in blocks if "monte_carlo(scenario" in b)
    remedy = next(b for b in blocks if "moving_with_the_reference" in b)
    namespace: dict = {}
    exec(compile(example, "performance.md", "exec"), namespace)  # our own docs, not input
    exec(compile(remedy, "performance.md", "exec"), namespace)
    lines = capsys.readouterr().out.splitlines()
    assert re.fullmatch(r"(\d+) of 100 runs ended filter_singular", lines[0])
    assert int(lines[0].split()[0]) > 0  # the batch shows the problem ...
    assert lines[1] == "0 of 100 runs ended filter_singular"  # ... and the remedy removes it


def test_the_rebased_single_run_table_is_the_work_precision_runs():
    from shiptrack.studies.bench import format_table

    run = _work_precision_run()
    sec = _section(DOCS / "performance.md", "### Results")
    assert format_table(run) in sec
    g = next(r for r in run["single"] if r["k2"] == -10.0 and r["rtol"] == 1e-8)["grid_1s"]
    assert f"the fast path took {1e3 * g['fast_min_s']:.3f} ms" in sec
    assert f"{1e3 * g['c_cvode_min_s']:.3f} ms ({g['speedup_vs_c']:.2f}x)" in sec
    assert all(r["c_cvode"]["grid_points"] == 6001 for r in run["single"])


def _range(values, fmt):
    values = [v for v in values if v is not None]
    return fmt.format(min(values)) + "-" + fmt.format(max(values)) + "x"


def test_the_work_precision_section_comes_from_its_json():
    from shiptrack.studies.bench import format_work_precision

    run = _work_precision_run()
    wp = run["work_precision"]
    sec = _subsection(DOCS / "performance.md", "### Work-precision")
    assert format_work_precision(wp) in sec
    assert wp["rtols"] == [1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12]
    assert wp["reference_tol"] == 1e-14 and wp["t_final_s"] == 60.0
    assert f"made\n{wp['passes']} times" in sec and f"{wp['repeats']} times per" in sec
    cases = {c["k2"]: c for c in wp["cases"]}
    for k2 in (-10.0, -3e6):
        case = cases[k2]
        assert _range([r["err_c_over_fast"] for r in case["equal_rtol"]], "{:.2g}") in sec
        assert _range([r["c_over_fast"] for r in case["equal_error"]], "{:.1f}") in sec
        assert _range([r["c_over_fast"] for r in case["equal_rtol"]], "{:.1f}") in sec
    scipy = [r["scipy_over_fast"] for c in wp["cases"] for r in c["equal_error"]]
    assert _range(scipy, "{:.0f}") in sec
    stopped = [x for x in cases[-3e6]["curves"]["scipy_lsoda_python"] if not x["completed"]]
    assert f"stopped at rtol = {stopped[0]['rtol']:g}" in sec
    assert (DOCS / "images" / "work-precision.png").stat().st_size > 10_000
    # the same ranges, quoted in "What mattered"
    errs = [r["err_c_over_fast"] for c in wp["cases"] for r in c["equal_rtol"]]
    assert _range(errs, "{:.2g}") in _section(DOCS / "performance.md", "## Options compared")


def test_the_filter_singular_explanation_comes_from_its_json():
    from shiptrack.model.vessel import monohull_32m_ocr
    from shiptrack.studies.bench import format_singular

    fs = _work_precision_run()["filter_singular"]
    sec = _subsection(DOCS / "performance.md", "### Why some Monte-Carlo runs end")
    assert format_singular(fs) in sec
    cases = fs["cases"]

    def one(label, **kw):
        (c,) = [c for c in cases if c["case"] == label and all(c[k] == v for k, v in kw.items())]
        return c

    base = one("disturbance", seed=2024, disturbance_scale=1.0)
    assert base["runs"] == 1000 and base["filter_singular"] == 121  # the batch's count
    assert f"{1e6 * base['latest_singular_t_s']:.2f} us" in sec
    for c in cases:  # the disturbance changes nothing: the same runs, every seed
        if c["case"] == "disturbance" and c["disturbance_scale"] != 0.0:
            assert c["same_runs_as_undisturbed"] is True
    fractions = [100 * c["fraction"] for c in cases
                 if c["case"] == "disturbance" and c["disturbance_scale"] == 1.0]
    assert ", ".join(f"{x:.1f}" for x in fractions) + " %" in sec
    k1e3, k1e5, k10 = one("k2", k2=-1e3), one("k2", k2=-1e5), one("k2", k2=-10.0)
    assert f"{1e3 * k1e3['latest_singular_t_s']:.2f} ms" in sec
    assert f"{1e6 * k1e5['latest_singular_t_s']:.1f} us" in sec
    assert f"{k10['filter_singular']} of 1000, by\n  {k10['latest_singular_t_s']:.3f} s" in sec
    assert one("nu0")["filter_singular"] == 0 and one("heading", heading_spread_rad=0.25)[
        "filter_singular"] == 0
    assert f"({base['singular_axis_counts']['y']} of {base['filter_singular']})" in sec
    m = monohull_32m_ocr().M
    assert round(m[1, 1] / m[0, 0]) == 15 and "15 times" in sec


def test_the_slow_single_run_is_named_with_the_sweeps_figure():
    run = _work_precision_run()
    sec = _section(DOCS / "performance.md", "### Results")
    case = next(c for c in run["work_precision"]["cases"] if c["k2"] == -10.0)
    f = next(x for x in case["curves"]["fast"] if x["rtol"] == 1e-10)
    c = next(x for x in case["curves"]["c_cvode"] if x["rtol"] == 1e-10)
    single = next(r for r in run["single"] if r["k2"] == -10.0 and r["rtol"] == 1e-10)
    assert f"fast path's {1e3 * single['fast']['min_s']:.3f} ms there is" in sec
    assert (f"{1e3 * f['min_s']:.3f} ms in the work-precision sweep below (C "
            f"{1e3 * c['min_s']:.3f} ms, {c['min_s'] / f['min_s']:.2f}x)") in sec


def test_the_off_curve_work_precision_point_is_named():
    case = next(c for c in _work_precision_run()["work_precision"]["cases"] if c["k2"] == -3e6)
    f = {x["rtol"]: x["min_s"] for x in case["curves"]["fast"]}
    sec = _subsection(DOCS / "performance.md", "### Work-precision")
    assert f"{1e3 * f[1e-11]:.2f} ms, more than the {1e3 * f[1e-12]:.2f} ms at 1e-12" in sec


def test_realism_not_modelled_list_matches_the_observers():
    """docs/realism.md, Not modelled: the observers and the passive wave filter exist (for
    the baselines); what is not modelled is an observer in front of the atan law."""
    from shiptrack import load_scenario
    from shiptrack.io.schema import ScenarioError

    text = (DOCS / "realism.md").read_text()
    listed = text.split("## Not modelled", 1)[1]
    assert "a wave filter or observer in front of the controller" not in listed
    assert "observer in front of the paper's law" in listed
    for observer in ("passive", "ekf", "high-gain"):
        sc = load_scenario("realistic-monohull", {"controller.type": "pd",
                                                   "observer.type": observer})
        assert sc.sampled.observer is not None
    wave = load_scenario("realistic-monohull", {"controller.type": "pd",
                                                "observer.type": "passive",
                                                "observer.wave_filter": True})
    assert wave.config["observer.wave_filter"] is True
    with pytest.raises(ScenarioError, match="observer.type"):
        load_scenario("realistic-monohull", {"observer.type": "passive"})  # atan
