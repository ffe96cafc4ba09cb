"""The compiled fast path agrees with the readable reference simulator.

Checks, on the project's own code:

* the compiled right-hand side, analytic Jacobian and controller step equal
  the reference ones (:mod:`shiptrack.sim.continuous`, :mod:`shiptrack.control.control_law`)
  to round-off, for diagonal and full ``M``, ``D``, model mismatch, Sinusoid,
  Line and a mission's Tabulated references, with a disturbance;
* whole runs agree with :func:`shiptrack.simulate` to ~1e-6 m on the paper
  scenario (k2 = -3e6 and -10), under the Figure-2 disturbance (k2 = -5e6)
  and on randomised scenarios, including the heading wrap and the terminal
  statuses;
* a batch gives bit-for-bit the single runs, for any thread count, and
  per-run seeds are deterministic.

No test asserts on time.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("numba")

from shiptrack.control import control_law as law  # noqa: E402
from shiptrack.control.controller import AtanTracking  # noqa: E402
from shiptrack.io.scenario import Scenario  # noqa: E402
from shiptrack.model.vessel import Vessel, monohull_32m, monohull_32m_ocr  # noqa: E402
from shiptrack.sim.compiled import derive_seeds, monte_carlo, simulate_batch, simulate_fast  # noqa: E402
from shiptrack.sim.compiled import kernels as K  # noqa: E402
from shiptrack.sim.compiled.params import pack_params, scenario_arrays  # noqa: E402
from shiptrack.sim.continuous import (  # noqa: E402
    SimulationOptions,
    _ClosedLoop,
    complex_step_jacobian,
    simulate_reference,
)
from shiptrack.sim.engine import simulate_auto  # noqa: E402
from shiptrack.sim.result import Status  # noqa: E402
from shiptrack.world.disturbance import NoDisturbance, RandomHeldForce  # noqa: E402
from shiptrack.world.mission import path_reference, plan_path  # noqa: E402
from shiptrack.world.reference import Line, Reference, paper_reference  # noqa: E402

OCR = monohull_32m_ocr()
FULL = Vessel(
    M=[[120e3, 1e3, 2e3], [1e3, 1779e3, 5e4], [2e3, 5e4, 636e5]],
    D=[[215e2, 1e2, 3e2], [-2e2, 497e2, 1e3], [1e2, 2e3, 802e4]],
)
LINE = Line(start=[1.0, 2.0, 0.3], velocity=[0.5, -0.2, 0.01])
#: A mission's tabulated reference: an L of 30 m and 20 m at 2 m/s (about 45 s; the
#: kernel tests' times up to 60 s also reach the end pose held at rest).
MISSION = path_reference(plan_path([[0.0, 0.0], [30.0, 0.0], [30.0, 20.0]], 2.0, 0.1, 0.1,
                                   10.0), 40.0)


def scenario(
    k2: float = -3e6,
    *,
    feedback: str = "full-state",
    vessel: Vessel = OCR,
    model: Vessel | None = None,
    reference: Reference | None = None,
    eta0=(5.0, 5.0, 0.5),
    disturbance=None,
    t_final: float = 3.0,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    **opts,
) -> Scenario:
    """A closed-loop scenario, by default the paper's Figure 1 with a short horizon."""
    ctrl = AtanTracking(model or vessel, k2, feedback)
    return Scenario(
        vessel=vessel,
        reference=paper_reference() if reference is None else reference,
        controller=ctrl,
        eta0=np.asarray(eta0, dtype=float),
        nu0=np.zeros(3),
        disturbance=NoDisturbance() if disturbance is None else disturbance,
        options=SimulationOptions(t_final=t_final, rtol=rtol, atol=atol, **opts),
    )


def common(a, b):
    """Indices of the sample times the two results share."""
    _, ia, ib = np.intersect1d(a.t, b.t, return_indices=True)
    return ia, ib


def assert_runs_agree(fast, ref, pos_tol: float = 1e-6) -> None:
    """Same status and end time; positions within ``pos_tol`` m; derived signals close."""
    assert fast.status == ref.status
    assert fast.t[-1] == pytest.approx(ref.t[-1], abs=1e-9)
    ia, ib = common(fast, ref)
    assert ia.size >= 0.9 * ref.t.size
    np.testing.assert_allclose(fast.eta[ia, :2], ref.eta[ib, :2], rtol=0, atol=pos_tol)
    np.testing.assert_allclose(fast.eta[ia, 2], ref.eta[ib, 2], rtol=0, atol=pos_tol)
    np.testing.assert_allclose(fast.theta[ia], ref.theta[ib], rtol=0, atol=100 * pos_tol)
    np.testing.assert_allclose(fast.e[ia], ref.e[ib], rtol=0, atol=pos_tol)
    np.testing.assert_array_equal(fast.eta_d[ia], ref.eta_d[ib])
    np.testing.assert_array_equal(fast.tau_w[ia], ref.tau_w[ib])
    scale = np.max(np.abs(ref.tau), axis=0)
    np.testing.assert_allclose(fast.tau[ia], ref.tau[ib], rtol=0, atol=1e-4 * scale.max())


# ---------------------------------------------------------------------------
# kernels against the reference formulas
# ---------------------------------------------------------------------------

KERNEL_CASES = [
    pytest.param(OCR, OCR, paper_reference(), id="diagonal-sinusoid"),
    pytest.param(FULL, FULL, LINE, id="full-line"),
    pytest.param(FULL, OCR, paper_reference(), id="model-mismatch"),
    pytest.param(monohull_32m(), monohull_32m(), LINE, id="related-papers-line"),
    pytest.param(FULL, OCR, MISSION, id="mission"),
]


def random_states(rng: np.random.Generator, n: int):
    for _ in range(n):
        y = rng.normal(size=9)
        y[2] = rng.uniform(-10.0, 10.0)  # exercises the heading wrap
        y[6:] = rng.uniform(-1.4, 1.4, 3)
        yield rng.uniform(0.0, 60.0), y, rng.uniform(-2e6, 2e6, 3)


@pytest.mark.parametrize(("plant", "model", "ref"), KERNEL_CASES)
def test_rhs_equals_reference_rhs(plant, model, ref):
    sc = scenario(-3e6, vessel=plant, model=model, reference=ref)
    loop = _ClosedLoop(sc, "theta")
    p = scenario_arrays(sc)[0]
    dy = np.empty(9)
    for t, y, tau_w in random_states(np.random.default_rng(1), 20):
        loop.tau_w = tau_w
        expected = loop.rhs(t, y)
        K.rhs(t, y, p, tau_w, dy)
        np.testing.assert_allclose(dy, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize(("plant", "model", "ref"), KERNEL_CASES)
@pytest.mark.parametrize("k2", [-10.0, -3e6])
def test_analytic_jacobian_equals_complex_step(plant, model, ref, k2):
    sc = scenario(k2, vessel=plant, model=model, reference=ref)
    loop = _ClosedLoop(sc, "theta")
    p = scenario_arrays(sc)[0]
    J = np.empty((9, 9))
    work = np.empty(K.N_WORK)
    for t, y, tau_w in random_states(np.random.default_rng(2), 10):
        loop.tau_w = tau_w
        expected = complex_step_jacobian(loop.rhs, t, y)
        K.jacobian(t, y, p, J, work)
        np.testing.assert_allclose(J, expected, rtol=1e-11, atol=1e-11 * np.abs(expected).max())


def test_analytic_jacobian_equals_central_differences_of_compiled_rhs():
    p = pack_params(FULL, paper_reference(), -50.0, model=OCR)
    rng = np.random.default_rng(3)
    J = np.empty((9, 9))
    fp, fm = np.empty(9), np.empty(9)
    tau_w = np.array([1e5, -2e5, 3e6])
    for t, y, _ in random_states(rng, 5):
        K.jacobian(t, y, p, J, np.empty(K.N_WORK))
        for j in range(9):
            h = 1e-6 * max(1.0, abs(y[j]))
            yp, ym = y.copy(), y.copy()
            yp[j] += h
            ym[j] -= h
            K.rhs(t, yp, p, tau_w, fp)
            K.rhs(t, ym, p, tau_w, fm)
            fd = (fp - fm) / (2 * h)
            np.testing.assert_allclose(J[:, j], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max() + 1e-9)


@pytest.mark.parametrize(("plant", "model", "ref"), KERNEL_CASES)
def test_controller_step_equals_control_law(plant, model, ref):
    sc = scenario(-3e6, vessel=plant, model=model, reference=ref)
    p = scenario_arrays(sc)[0]
    tau = np.empty(3)
    for t, y, _ in random_states(np.random.default_rng(4), 20):
        eta_d, eta_d_dot, eta_d_ddot = ref.evaluate(t)
        e = law.tracking_error(y[:3], eta_d)
        expected = law.control_law(
            model.M, model.D, y[2], e, y[6:], -3e6, eta_d_dot, eta_d_ddot
        )
        K.controller_step(t, y[:3], y[6:].copy(), p, tau)
        np.testing.assert_allclose(tau, expected, rtol=1e-11, atol=1e-9 * np.abs(expected).max())


def test_unsupported_reference_is_refused():
    class Circle(Reference):
        def evaluate(self, t):
            return np.zeros(3), np.zeros(3), np.zeros(3)

    # (a mission's Tabulated reference runs compiled since issue 21: the message names it)
    with pytest.raises(TypeError, match="Sinusoid, Line and Tabulated"):
        simulate_fast(scenario(reference=Circle()))


def test_a_subclassed_reference_runs_on_the_reference_engine():
    """A Sinusoid subclass with its own evaluate() is not what the kernels compute."""
    import shiptrack.sim.compiled as fast
    from shiptrack.world.reference import Sinusoid

    class Shifted(Sinusoid):
        def evaluate(self, t):
            eta_d, v, a = super().evaluate(t)
            return eta_d + 1.0, v, a

    sc = scenario(-10.0, reference=Shifted(amplitude=[10, 10, 0.5], omega=0.3,
                                           phase=[0, np.pi / 2, 0]), t_final=1.0)
    assert "Shifted" in fast.unsupported(sc)
    r = simulate_auto(sc)
    assert r.stats["method"] == "BDF"
    np.testing.assert_allclose(r.eta_d[0], sc.reference.evaluate(0.0)[0])


# ---------------------------------------------------------------------------
# whole runs against shiptrack.sim.continuous
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(("feedback", "k2"), [("full-state", -3e6), ("full-state", -10.0),
                                              ("output", -10.0), ("output", -100.0)])
def test_paper_scenario_agrees_with_reference(k2, feedback):
    """The compiled run (theta form, Radau IIA) against the readable one.

    For output feedback the readable engine integrates the literal xi filter of (25),
    which uses no velocity, up to ``XI_FORM_MAX_GAIN = 100``; the compiled engine always
    integrates the theta form.  So the output cases compare different realisations and
    different code.  (There was an ``output, -3e6`` case: at that gain both engines run
    the theta form, as for full-state feedback, so it repeated the full-state case.  The
    paper-gain output-feedback evidence is ``tests/test_evidence_output_feedback.py``.)

    Fails if the xi form of (25) is wrong (checked: ``(-Ae - theta)`` for ``(Ae - theta)``
    in ``control_law.output_filter_rate`` fails both output cases, at -100 with x off by
    2.8e-5 m at the second sample against atol 1e-6), which no ``-3e6`` case can see.
    """
    sc = scenario(k2, feedback=feedback, t_final=6.0, output_dt=0.05)
    if feedback == "output":
        # the reference integrates the literal xi filter at small |k2|: same trajectory
        sc = dataclasses.replace(sc, options=dataclasses.replace(sc.options, rtol=1e-11))
    fast, ref = simulate_fast(sc), simulate_reference(sc)
    assert fast.status is Status.OK
    assert fast.stats["method"] == "radau5-compiled"
    assert_runs_agree(fast, ref)
    ia, ib = common(fast, ref)
    # xi = theta - k2 e: a position difference d shows up as |k2| d
    np.testing.assert_allclose(fast.xi[ia], ref.xi[ib], rtol=0, atol=1e-6 * abs(k2) + 1e-4)
    np.testing.assert_allclose(fast.V[ia], ref.V[ib], rtol=1e-6, atol=1e-6)


def test_paper_fig2_disturbance_agrees_with_reference():
    sc = scenario(
        -5e6,
        feedback="output",
        disturbance=RandomHeldForce([2e6, 2e6, 2e6], 0.1, seed=1),
        t_final=1.0,
        rtol=1e-9,
        atol=1e-11,
    )
    fast, ref = simulate_fast(sc), simulate_reference(sc)
    assert fast.stats["segments"] == 10
    assert_runs_agree(fast, ref)
    # the fast path samples every grid point, also those on a breakpoint
    assert fast.t.size == 101


@pytest.mark.parametrize("case", range(4))
def test_randomised_scenarios_agree_with_reference(case):
    rng = np.random.default_rng(100 + case)
    k2 = -(10.0 ** rng.uniform(0.5, 6.5))
    vessel = (OCR, FULL, monohull_32m(), FULL)[case]
    ref = paper_reference() if case % 2 == 0 else LINE
    eta0 = rng.uniform(-1, 1, 3) * [10.0, 10.0, 1.0]
    dist = RandomHeldForce(rng.uniform(0, 2e6, 3), rng.uniform(0.05, 0.5), seed=case)
    sc = scenario(k2, vessel=vessel, reference=ref, eta0=eta0, disturbance=dist, t_final=1.5,
                  output_dt=0.05, rtol=1e-9, atol=1e-11)
    assert_runs_agree(simulate_fast(sc), simulate_reference(sc))


def test_heading_error_is_wrapped_like_the_reference():
    sc = scenario(-100.0, eta0=(5.0, 5.0, 0.5 + 2 * np.pi), t_final=3.0, output_dt=0.05)
    fast, ref = simulate_fast(sc), simulate_reference(sc)
    assert_runs_agree(fast, ref)
    assert fast.e[0, 2] == pytest.approx(0.5)
    # wrapped: the ship does not turn a full circle back to psi_d
    assert fast.eta[-1, 2] - fast.eta_d[-1, 2] == pytest.approx(2 * np.pi, abs=0.05)


def test_positive_gain_ends_in_filter_singularity_like_the_reference():
    sc = scenario(+3e6, t_final=0.01, rtol=1e-8, atol=1e-10)
    fast, ref = simulate_fast(sc), simulate_reference(sc)
    assert ref.status is Status.FILTER_SINGULAR
    assert fast.status is Status.FILTER_SINGULAR
    assert fast.t[-1] == pytest.approx(ref.t[-1], rel=1e-3)
    assert fast.t[-1] < 1e-5
    assert np.max(np.abs(fast.theta[-1])) == pytest.approx(np.pi / 2 - 1e-6, abs=1e-7)
    assert "k2" in fast.message and "singular" in fast.message


def test_divergence_bound_ends_the_run_like_the_reference():
    # at k2 = 0 (no convergence) the position error grows past a 6 m bound in ~3 s
    sc = scenario(0.0, t_final=10.0, rtol=1e-8, atol=1e-10, divergence_bound=6.0)
    fast, ref = simulate_fast(sc), simulate_reference(sc)
    assert ref.status is Status.DIVERGED
    assert fast.status is Status.DIVERGED
    assert fast.t[-1] == pytest.approx(ref.t[-1], abs=1e-6)
    assert np.abs(fast.e[-1, :2]).max() == pytest.approx(6.0, abs=1e-6)
    assert "diverged" in fast.message


def test_initial_error_beyond_the_bound_is_diverged_at_t0_like_the_reference():
    sc = scenario(-3e6, t_final=1.0, divergence_bound=4.0)
    fast, ref = simulate_fast(sc), simulate_reference(sc)
    assert ref.status is Status.DIVERGED and fast.status is Status.DIVERGED
    assert fast.t.tolist() == ref.t.tolist() == [0.0]


def test_sampled_scenarios_are_refused():
    sc = dataclasses.replace(scenario(), sampled=object())
    with pytest.raises(TypeError, match="sampled"):
        simulate_fast(sc)
    with pytest.raises(TypeError, match="scenario 0"):
        simulate_batch([sc])


# ---------------------------------------------------------------------------
# batches
# ---------------------------------------------------------------------------


def test_batch_equals_single_runs_for_any_thread_count():
    base = scenario(-3e6, t_final=0.5, rtol=1e-8, atol=1e-8, output_dt=0.05)
    runs = monte_carlo(base, 5, seed=7)
    two = simulate_batch(runs, store="grid", threads=2)
    one = simulate_batch(runs, store="grid", threads=1)
    final = simulate_batch(runs, store="final", t_stat=0.2)
    np.testing.assert_array_equal(one.n_out, two.n_out)
    for i in range(len(runs)):
        np.testing.assert_array_equal(one.samples(i)[1], two.samples(i)[1])
    for i, sc in enumerate(runs):
        single = simulate_fast(sc)
        t, Y = two.samples(i)
        np.testing.assert_array_equal(t, single.t)
        np.testing.assert_array_equal(Y[:, :3], single.eta)
        np.testing.assert_array_equal(Y[:, 6:], single.theta)
        np.testing.assert_array_equal(final.y_end[i, :3], single.eta[-1])
        assert final.status[i] is single.status
        late = single.t >= 0.2
        if single.success:
            np.testing.assert_allclose(
                final.err_max[i], np.abs(single.e[late]).max(axis=0), rtol=1e-12, atol=0
            )
            assert final.stats[i, 6] == single.stats["segments"] == 5
    assert final.Y is None
    # run 3 starts with a velocity error the filter cannot absorb: |Atan f| -> pi/2
    assert final.status[3] is Status.FILTER_SINGULAR and final.t_end[3] < 1e-6


def test_batch_mixes_gains_vessels_references_and_statuses():
    runs = [
        scenario(-3e6, t_final=0.5, output_dt=0.1, rtol=1e-8, atol=1e-8),
        scenario(-10.0, vessel=FULL, reference=LINE, t_final=0.5, output_dt=0.1),
        scenario(+3e6, t_final=0.5, output_dt=0.1, rtol=1e-8, atol=1e-10),
    ]
    b = simulate_batch(runs)
    assert b.status == [Status.OK, Status.OK, Status.FILTER_SINGULAR]
    for i, sc in enumerate(runs):
        single = simulate_fast(sc)
        np.testing.assert_array_equal(b.y_end[i, :3], single.eta[-1])
        assert b.t_end[i] == single.t[-1]


def test_batch_needs_a_common_grid():
    with pytest.raises(ValueError, match="same t_final"):
        simulate_batch([scenario(t_final=1.0), scenario(t_final=2.0)])


def test_seeds_are_deterministic_per_run():
    a = derive_seeds(42, 10)
    np.testing.assert_array_equal(a, derive_seeds(42, 10))
    np.testing.assert_array_equal(a[:4], derive_seeds(42, 4))  # independent of n
    assert len(set(a.tolist())) == 10
    assert not np.array_equal(a, derive_seeds(43, 10))
    base = scenario(t_final=1.0)
    r1, r2 = monte_carlo(base, 6, seed=5), monte_carlo(base, 3, seed=5)
    for x, y in zip(r1[:3], r2, strict=True):
        np.testing.assert_array_equal(x.eta0, y.eta0)
        np.testing.assert_array_equal(
            x.disturbance.segments(1.0)[1], y.disturbance.segments(1.0)[1]
        )
    assert np.all(np.abs(np.array([r.eta0 for r in r1])) <= [10.0, 10.0, 1.0])


@pytest.mark.parametrize(
    ("option", "value"), [("method", "LSODA"), ("filter_form", "xi")]
)
def test_auto_runs_reference_options_on_the_reference(option, value):
    import shiptrack.sim.compiled as fast

    sc = scenario(-10.0, feedback="output", t_final=0.5, output_dt=0.1, **{option: value})
    assert option in (fast.unsupported(sc) or "")
    r = simulate_auto(sc)
    assert r.stats["method"] == sc.options.method
    assert r.stats["filter_form"] == "xi"  # output feedback at |k2| <= 100
    with pytest.raises(TypeError, match=option):
        simulate_fast(sc)


def test_marker_names_the_cache_it_vouches_for(monkeypatch, tmp_path):
    """A marker is per NUMBA_CACHE_DIR: an empty cache directory is cold without numba."""
    from shiptrack.sim.compiled import policy

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "empty-cache"))
    path = policy.marker_path()
    assert path is not None and path.parent == tmp_path / "empty-cache"
    assert not policy.compiled()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "other"))
    assert policy.marker_path() != path


def test_near_singular_boundary_layer_is_not_taken_for_a_singularity():
    # Run 140 of the benchmark's Monte-Carlo batch: in the first 0.3 us theta_y
    # peaks at 1.5633, within 0.0075 of pi/2; one large step used to overshoot
    # the pi/2 - 1e-6 threshold and end the run as filter_singular.
    base = scenario(-3e6, feedback="output", t_final=4e-7, output_dt=2e-9, rtol=1e-8, atol=1e-8)
    sc = monte_carlo(base, 141, seed=2024, magnitude=(2e6, 2e6, 2e7), hold=0.1)[140]
    fast, ref = simulate_fast(sc), simulate_reference(sc)
    assert ref.status is Status.OK and fast.status is Status.OK
    np.testing.assert_allclose(
        np.abs(fast.theta).max(axis=0), np.abs(ref.theta).max(axis=0), rtol=0, atol=1e-5
    )


def test_cli_engine_fast_matches_reference(tmp_path, capsys):
    """``--set simulation.engine="fast"`` runs the compiled path and agrees with the reference."""
    from shiptrack.cli import main

    common = ["run", "paper-fig2", "--no-figures", "--set", "simulation.t_final=3.0"]
    ref_args = [*common, "--set", 'simulation.engine="reference"']
    assert main([*ref_args, "--out", str(tmp_path / "ref")]) == 0
    fast_args = [*common, "--set", 'simulation.engine="fast"']
    assert main([*fast_args, "--out", str(tmp_path / "fast")]) == 0
    ref = np.genfromtxt(tmp_path / "ref" / "timeseries.csv", delimiter=",", names=True)
    fast = np.genfromtxt(tmp_path / "fast" / "timeseries.csv", delimiter=",", names=True)
    assert ref.shape == fast.shape == (301,)
    for col in ("x", "y", "psi"):
        assert np.abs(ref[col] - fast[col]).max() < 1e-6
    summary = json.loads((tmp_path / "fast" / "summary.json").read_text())
    assert summary["solver"]["method"] == "radau5-compiled"
    assert "engine: compiled Radau IIA" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (['simulation.engine="fast"', 'simulation.method="LSODA"'], "simulation.method"),
        (['simulation.engine="fast"', 'simulation.filter_form="xi"',
          "controller.k2=-10.0"], "simulation.filter_form"),
        (['simulation.engine="fast"', 'simulation.loop="sampled"', 'simulation.method="BDF"'],
         "simulation.method"),
    ],
)
def test_engine_fast_refuses_what_it_does_not_implement(overrides, key, capsys):
    """No silent fallback: a reference-only option on the fast engine is bad input."""
    from shiptrack.cli import main

    args = ["run", "paper-fig1", "--no-figures"]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert key in err and err.count("\n") == 1 and "Traceback" not in err


def test_sampled_loop_runs_on_the_default_engine():
    from shiptrack import load_scenario, simulate

    sc = load_scenario("realistic-cybership2", {"simulation.t_final": 0.5})
    assert sc.options.engine == "auto" and sc.sampled is not None
    assert simulate(sc).success


def test_compile_command_reports_the_cache(capsys):
    from shiptrack.cli import main

    assert main(["compile"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].startswith("shiptrack compiled continuous loop (Radau IIA): ")
    assert lines[1].startswith("shiptrack compiled sampled-data loop: ")
    assert all(" in " in line and line.endswith(" s") for line in lines)
