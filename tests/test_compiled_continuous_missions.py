"""A mission's tabulated reference on the compiled continuous loop (issue 21, item 2).

The continuous loop's kernels evaluate a :class:`~shiptrack.world.mission.Tabulated`
reference with the sampled loop's table kernel
(:func:`shiptrack.sim.compiled.equations.reference_table`), from a table appended to
the parameter vector after ``N_PARAMS`` (:func:`shiptrack.sim.compiled.params.
pack_reference`).  Checked here: a whole 60 s mission run against the readable
continuous loop (``simulate_reference``: scipy BDF on the readable right-hand side, the
table through ``Tabulated.evaluate``); ``simulation.engine = "fast"`` runs it; a batch of
two different missions (tables of different lengths, rows zero-padded) and a sinusoid
gives each run its own single-run result, bit for bit.  The kernels themselves (rhs,
Jacobian, controller step on a table) are checked against the readable forms in
``tests/test_fast.py`` (the ``mission`` kernel case).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from shiptrack.io.scenario import load_scenario  # noqa: E402
from shiptrack.sim.compiled import kernels as K  # noqa: E402
from shiptrack.sim.compiled import simulate_batch, simulate_fast  # noqa: E402
from shiptrack.sim.compiled.params import pack_params  # noqa: E402
from shiptrack.sim.continuous import simulate_reference  # noqa: E402
from shiptrack.sim.engine import simulate  # noqa: E402
from shiptrack.sim.result import Status  # noqa: E402
from shiptrack.world.mission import Tabulated  # noqa: E402

#: paper-fig1's vessel (the OCR'd 32 m monohull) on a small path mission: an L of 60 m and
#: 40 m at 2 m/s, one 10 m turn, starting 1.4 m and 0.1 rad off the path.  k2 = -10 with
#: full-state feedback: both engines integrate the theta filter form, and the readable
#: BDF run takes seconds (at the paper's -3e6 it takes minutes).
MISSION = """
[vessel]
preset = "monohull-32m-ocr"
[mission]
waypoints = {waypoints}
speed = {speed}
accel = 0.1
lateral_accel = 0.1
turn_radius = 10.0
[controller]
k2 = -10.0
feedback = "full-state"
[initial]
eta = [1.0, -1.0, 0.1]
nu = [0.0, 0.0, 0.0]
[simulation]
t_final = {t_final}
rtol = 1e-9
atol = 1e-11
output_dt = 0.1
"""


def mission(tmp_path, name, waypoints, speed=2.0, t_final=60.0):
    path = tmp_path / f"{name}.toml"
    path.write_text(MISSION.format(waypoints=waypoints, speed=speed, t_final=t_final))
    return load_scenario(str(path))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    sc = mission(tmp_path_factory.mktemp("m"), "l", "[[0.0, 0.0], [60.0, 0.0], [60.0, 40.0]]")
    return sc, simulate_fast(sc), simulate_reference(sc)


def test_a_continuous_mission_runs_compiled_as_it_runs_readable(runs):
    """60 s of the mission, compiled (Radau IIA) against readable (BDF): the positions
    within 1e-6 m and the heading within 1e-6 rad at every common sample (measured
    3.0e-8 m and 7.2e-10 rad), theta within 1e-4, the reference (compiled table kernel
    against ``Tabulated.evaluate``) within 1e-12 relative, the command within 1e-4 of its
    largest value; and the ship does track the path (|e| under 1e-3 m after 10 s), so the
    agreement is not that of two runs at rest."""
    sc, fast, ref = runs
    assert type(sc.reference) is Tabulated and sc.reference.t.size > 100
    assert fast.stats["method"] == "radau5-compiled"
    assert fast.status is Status.OK and ref.status is Status.OK
    _, ia, ib = np.intersect1d(fast.t, ref.t, return_indices=True)
    assert ia.size == ref.t.size == 601
    np.testing.assert_allclose(fast.eta[ia, :2], ref.eta[ib, :2], rtol=0, atol=1e-6)
    np.testing.assert_allclose(fast.eta[ia, 2], ref.eta[ib, 2], rtol=0, atol=1e-6)
    np.testing.assert_allclose(fast.theta[ia], ref.theta[ib], rtol=0, atol=1e-4)
    scale = np.abs(ref.eta_d).max(axis=0)
    assert np.all(np.abs(fast.eta_d[ia] - ref.eta_d[ib]) <= 1e-12 * scale)
    np.testing.assert_allclose(fast.tau[ia], ref.tau[ib], rtol=0,
                               atol=1e-4 * np.abs(ref.tau).max())
    # the reference moves 60 m along x, then turns north; the ship follows it
    assert ref.eta_d[-1, 0] > 50.0 and ref.eta_d[-1, 1] > 2.0
    assert np.abs(ref.e[ref.t > 10.0]).max() < 1e-3


def test_engine_fast_runs_a_continuous_mission(tmp_path, runs):
    """``simulation.engine = "fast"`` on a continuous-loop mission loads (it used to be
    exit 2 naming simulation.engine) and runs the compiled loop, giving the compiled run."""
    _, fast, _ = runs
    path = tmp_path / "l.toml"
    path.write_text(MISSION.format(waypoints="[[0.0, 0.0], [60.0, 0.0], [60.0, 40.0]]",
                                   speed=2.0, t_final=60.0))
    sc = load_scenario(str(path), ['simulation.engine="fast"'])
    assert sc.options.engine == "fast"
    got = simulate(sc)
    assert got.stats["method"] == "radau5-compiled"
    np.testing.assert_array_equal(got.eta, fast.eta)


def test_a_batch_of_two_missions_gives_each_run_its_own_result(tmp_path, runs):
    """Two missions with tables of different lengths (an L at 2 m/s, a zig-zag at 1.5 m/s)
    and paper-fig1's sinusoid in one batch: the parameter rows are zero-padded to the
    longest table, and each row is its scenario's single run bit for bit; the two
    missions' runs differ (each flew its own table)."""
    a = mission(tmp_path, "a", "[[0.0, 0.0], [30.0, 0.0], [30.0, 20.0]]", t_final=20.0)
    b = mission(tmp_path, "b", "[[0.0, 0.0], [20.0, 10.0], [40.0, 0.0], [60.0, 10.0]]",
                speed=1.5, t_final=20.0)
    fig1 = load_scenario("paper-fig1", ["simulation.t_final=20.0", "simulation.output_dt=0.1",
                                        "controller.k2=-10.0"])
    sizes = [pack_params(s.vessel, s.reference, -1.0).size for s in (a, b, fig1)]
    assert sizes[0] != sizes[1] and sizes[2] == K.N_PARAMS
    batch = simulate_batch([a, b, fig1], store="grid", threads=1)
    assert list(batch.status) == [Status.OK] * 3
    singles = [simulate_fast(s) for s in (a, b, fig1)]
    for i, single in enumerate(singles):
        t, Y = batch.samples(i)
        np.testing.assert_array_equal(t, single.t)
        np.testing.assert_array_equal(Y[:, :3], single.eta)
        np.testing.assert_array_equal(Y[:, 3:6], single.nu)
    assert np.abs(singles[0].eta[-1, :2] - singles[1].eta[-1, :2]).max() > 1.0
    for run, sc in zip(singles[:2], (a, b), strict=True):  # each tracks its own table
        np.testing.assert_allclose(run.eta_d, sc.reference.evaluate_many(run.t)[0],
                                   rtol=1e-12, atol=1e-12)
        assert np.abs(run.e[run.t > 10.0]).max() < 1e-2


def test_no_function_of_the_compiled_continuous_loop_is_longer_than_150_lines():
    """``kernels.py`` reads as its algorithm: ``integrate`` and ``jacobian`` are split into
    named helper kernels, none over 150 lines (decorators counted, as
    ``tests/test_compiled_blocks.py`` counts the sampled loop's)."""
    import ast
    from pathlib import Path

    path = Path(K.__file__)
    lengths = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            lengths[node.name] = node.end_lineno - first + 1
    assert {"integrate", "jacobian", "_attempt_step", "_law_axis_partials"} <= set(lengths)
    assert max(lengths.values()) <= 150, sorted(lengths.items(), key=lambda kv: -kv[1])[:3]
