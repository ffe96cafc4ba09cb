"""Missions on the compiled sampled loop: the tabulated reference in the kernels
(``sampled_kernels.reference_table``) against ``Tabulated.evaluate``, and mission
scenarios readable against compiled (docs/missions.md, "Engines")."""

from __future__ import annotations

import numpy as np
import pytest

import shiptrack

K = pytest.importorskip("shiptrack.sim.compiled.sampled_kernels")


@pytest.fixture(scope="module")
def tables():
    """The two built-in missions' references: a quintic path, a cubic set-point table."""
    survey = shiptrack.load_scenario("survey-lawnmower").reference
    box = shiptrack.load_scenario("dp-box").reference
    assert survey.interpolation == "quintic" and box.interpolation == "cubic"
    return {"survey": survey, "box": box}


@pytest.mark.parametrize("name", ["survey", "box"])
def test_compiled_table_equals_the_readable_evaluation(tables, name):
    """At random times over the table and 20 s beyond both ends, at every 37th node and at
    the two end nodes, the compiled ``reference`` (the header in a block at an offset, the
    table after other numbers) equals ``Tabulated.evaluate`` within 1e-12 relative to each
    quantity's largest value (the same polynomial, the same interval search; outside the
    table the end pose at rest)."""
    ref = tables[name]
    off, at = 7, 40
    head, table = K.reference_pack(ref, at)
    par = np.concatenate((np.full(at, 3.0), table))
    par[off:off + 15] = head
    rng = np.random.default_rng(5)
    t = np.concatenate((rng.uniform(ref.t[0] - 20.0, ref.t_end + 20.0, 400),
                        ref.t[::37], ref.t[[0, -1]], [ref.t[0] - 1.0, ref.t_end + 1.0]))
    got = np.empty((t.size, 9))
    out = np.empty(9)
    for i, ti in enumerate(t):
        K.reference(ti, par, out, off)
        got[i] = out
    e, v, a = ref.evaluate_many(t)
    for cols, want in ((slice(0, 3), e), (slice(3, 6), v), (slice(6, 9), a)):
        scale = np.abs(want).max(axis=0) + 1e-300
        assert np.all(np.abs(got[:, cols] - want) <= 1e-12 * scale), name
    beyond = (t < ref.t[0]) | (t > ref.t_end)
    assert beyond.sum() > 10 and np.all(got[beyond, 3:] == 0.0)
    np.testing.assert_array_equal(got[t > ref.t_end, :3],
                                  np.broadcast_to(ref.eta[-1], (np.sum(t > ref.t_end), 3)))


def test_sinusoid_and_line_headers_are_unchanged():
    """A Sinusoid packs as before (no table), so the other scenarios' parameters do not
    change."""
    from shiptrack.world.reference import paper_reference

    ref = paper_reference()
    head, table = K.reference_pack(ref, 100)
    assert table.size == 0
    np.testing.assert_array_equal(head, K.reference_params(ref))


def _run(name, engine, over=None):
    sc = shiptrack.load_scenario(name, overrides={
        "simulation.t_final": 60.0, "simulation.engine": engine, **(over or {})})
    res = shiptrack.simulate(sc)
    assert res.success, res.message
    return res


@pytest.mark.parametrize("name, over", [
    pytest.param("survey-lawnmower", {}, id="survey"),
    pytest.param("dp-box", {}, id="dp-box-thrusters"),
])
def test_a_mission_runs_compiled_as_it_runs_readable(name, over):
    """60 s of a mission on both engines, same sea and noise (survey-lawnmower: the atan
    law's own table, ``A_REF``; dp-box: PID's, ``F_REF``, with the passive observer and
    the QP allocation on the supply vessel's thrusters): positions within 1e-6 m,
    heading within 1e-8 rad, and the recorded reference equal to rounding (the compiled
    loop evaluates the table with the readable arithmetic)."""
    a = _run(name, "fast", over)
    b = _run(name, "reference", over)
    assert a.stats["engine"] == "compiled" and b.stats["engine"] == "readable"
    assert np.max(np.abs(a.eta[:, :2] - b.eta[:, :2])) < 1e-6
    assert np.max(np.abs(a.eta[:, 2] - b.eta[:, 2])) < 1e-8
    np.testing.assert_allclose(a.eta_d, b.eta_d, rtol=0, atol=1e-9)


def test_auto_picks_the_compiled_engine_for_a_mission():
    from shiptrack.sim.compiled.coverage import unsupported

    for name in ("survey-lawnmower", "dp-box"):
        assert unsupported(shiptrack.load_scenario(name)) is None, name


def test_a_batch_of_missions_with_tables_of_different_lengths():
    """Two survey missions at different speeds (tables of different lengths, so the
    batch pads the parameter rows) in one batch: each run bit-identical to its single
    compiled run."""
    from shiptrack.sim.compiled.sampled import pack_run, stack_runs
    from shiptrack.sim.compiled.sampled_batch import _run as run_args
    from shiptrack.sim.compiled.sampled_batch import simulate_sampled_batch

    probs = [shiptrack.load_scenario("survey-lawnmower", overrides={
        "simulation.t_final": 20.0, "mission.speed": speed}) for speed in (2.0, 1.5)]
    sizes = [pack_run(**run_args(p))["par"].size for p in probs]
    assert sizes[0] != sizes[1]
    stacked = stack_runs([pack_run(**run_args(p)) for p in probs])
    assert stacked["par"].shape == (2, max(sizes))
    batch = simulate_sampled_batch(probs, store="runs")
    for prob, run in zip(probs, batch.runs, strict=True):
        single = shiptrack.simulate(prob)
        assert single.stats["engine"] == "compiled"
        np.testing.assert_array_equal(run.eta, single.eta)
