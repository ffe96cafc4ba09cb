"""The NMPC baseline (issue 18, item 4): model, constraints, convergence, warm start, keys.

The prediction model's RK4 step is checked against an independent integration
of eq (1) with the thruster lag (scipy, Coriolis written out here); the
feed-forward against the reference's own derivative; every command of a run
with active constraints against the thrusters' bounds; a run on the nominal
model converges; the warm start is the shifted solution and saves iterations;
two runs give the same bytes; a missing CasADi and bad keys give clear errors.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

from shiptrack import load_scenario, scenario_from_dict, simulate  # noqa: E402
from shiptrack.blocks import Estimate  # noqa: E402
from shiptrack.control.nmpc import (  # noqa: E402
    CASADI_MISSING,
    NMPCController,
    reference_force,
    shift,
)
from shiptrack.io.schema import ScenarioError  # noqa: E402
from shiptrack.model.vessel import monohull_32m  # noqa: E402
from shiptrack.sim.engine import sampled_engine  # noqa: E402
from shiptrack.studies.nmpc_bench import violations  # noqa: E402
from shiptrack.world.actuators import Actuators  # noqa: E402
from shiptrack.world.reference import Line, paper_reference  # noqa: E402

VESSEL = monohull_32m()
THRUSTERS = {"actuators.limit": [250e3, 50e3, 6.4e5],
             "actuators.rate_limit": [100e3, 25e3, 3.2e5], "actuators.time_constant": 1.0}


def _line_scenario(**extra):
    """A 2 m/s transit from an offset, nominal plant, calm water, ideal sensors."""
    cfg = {"vessel.preset": "monohull-32m", "reference.type": "line",
           "reference.velocity": [2.0, 0.0, 0.0], "simulation.loop": "sampled",
           "simulation.t_final": 20.0, "controller.rate": 2.0, "gnss.rate": 2.0,
           "compass.rate": 2.0, "controller.type": "nmpc", "nmpc.horizon": 10,
           "initial.eta": [1.0, 0.5, 0.05], "initial.nu": [2.0, 0.0, 0.0], **THRUSTERS}
    cfg.update(extra)
    return scenario_from_dict(cfg)


def _independent_rhs(M, D, lag, scale):
    """eq (1), C(nu) of Fossen (2011, eq 6.43) for diagonal M, and the lag; x = [eta, nu, a]."""
    m11, m22 = M[0, 0], M[1, 1]

    def rhs(t, x, v):
        psi, (u, w, r), a = x[2], x[3:6], x[6:9]
        eta_dot = [u * np.cos(psi) - w * np.sin(psi), u * np.sin(psi) + w * np.cos(psi), r]
        C_nu = np.array([-m22 * w * r, m11 * u * r, m22 * w * u - m11 * u * w])
        tau = scale * a
        nu_dot = np.linalg.solve(M, tau - C_nu - D @ x[3:6])
        return np.concatenate((eta_dot, nu_dot, (v - a) / lag))
    return rhs


def test_the_rk4_step_matches_an_independent_integration_of_eq1_with_the_lag():
    from scipy.integrate import solve_ivp

    acts = Actuators(limit=[250e3, 50e3, 6.4e5], rate_limit=[100e3, 25e3, 3.2e5],
                     time_constant=[1.0, 1.5, 2.0])
    rng = np.random.default_rng(18)
    x = np.concatenate((rng.normal(size=3) * [5, 5, 1], rng.normal(size=3) * [2, 1, 0.2],
                        rng.uniform(-1, 1, 3)))
    v = rng.uniform(-1, 1, 3)
    errors = []
    for h in (0.1, 0.05):
        c = NMPCController(VESSEL, Line([0, 0, 0], [2, 0, 0]), h, acts, horizon=5)
        rhs = _independent_rhs(VESSEL.M, VESSEL.D, np.array([1.0, 1.5, 2.0]), c.force_scale)
        exact = solve_ivp(rhs, (0, h), x, args=(v,), rtol=1e-13, atol=1e-13,
                          method="DOP853").y[:, -1]
        step = np.asarray(c._model(casadi)(x, v)).reshape(-1)
        errors.append(np.max(np.abs(step - exact)))
    assert errors[0] < 1e-6
    # RK4's local error is O(h^5): halving h divides it by about 2^5 = 32.
    assert 20 < errors[0] / errors[1] < 45, errors


def test_without_lag_the_applied_force_is_the_command_and_a_remembers_it():
    acts = Actuators(limit=1e6, rate_limit=1e6, time_constant=0.0)
    c = NMPCController(VESSEL, Line([0, 0, 0], [2, 0, 0]), 0.1, acts, horizon=5)
    F = c._model(casadi)
    x = np.array([0, 0, 0, 1.0, 0, 0, 0.3, 0.3, 0.3])
    v = np.array([0.5, -0.2, 0.1])
    nxt = np.asarray(F(x, v)).reshape(-1)
    assert np.array_equal(nxt[6:], v)
    # Surge alone (v = r = 0 stays 0): m11 u' = s v - d11 u, exactly exponential.
    u_inf = c.force_scale[0] * 0.5 / VESSEL.D[0, 0]
    tc = VESSEL.M[0, 0] / VESSEL.D[0, 0]
    x1 = np.array([0, 0, 0, 1.0, 0, 0, 0, 0, 0])
    nxt = np.asarray(F(x1, [0.5, 0, 0])).reshape(-1)
    assert nxt[3] == pytest.approx(u_inf + (1.0 - u_inf) * np.exp(-0.1 / tc), rel=1e-9)


def test_the_feed_forward_holds_the_nominal_model_on_the_reference():
    from shiptrack.model.dynamics import body_acceleration

    ref = paper_reference()
    t = np.linspace(0.0, 20.0, 7)
    eta_d, eta_d_dot, eta_d_ddot = ref.evaluate_many(t)
    nu_d, tau_d = reference_force(VESSEL, eta_d, eta_d_dot, eta_d_ddot)
    dt = 1e-5
    for k, tk in enumerate(t):
        # nu_d' by central differences of nu_d = J(psi_d)^T eta_d' (independent of S(r)).
        plus = reference_force(VESSEL, *ref.evaluate_many([tk + dt]))[0][0]
        minus = reference_force(VESSEL, *ref.evaluate_many([tk - dt]))[0][0]
        nu_dot = (plus - minus) / (2 * dt)
        assert np.allclose(body_acceleration(VESSEL.M, VESSEL.D, nu_d[k], tau_d[k]), nu_dot,
                           rtol=1e-6, atol=1e-8)


def test_shift_drops_the_first_interval_and_repeats_the_last():
    nx, nu_, N = 2, 1, 3
    plan = np.arange(nx * (N + 1) + nu_ * N, dtype=float)  # x0 v0 x1 v1 x2 v2 x3
    out = shift(plan, nx, nu_)
    assert out.tolist() == [3, 4, 5, 6, 7, 8, 9, 10, 8, 9, 10]


def test_every_command_satisfies_the_thrusters_bounds_while_they_are_active():
    sc = load_scenario("realistic-monohull", overrides={
        "controller.type": "nmpc", "nmpc.horizon": 10, "simulation.t_final": 4.0})
    res = simulate(sc)
    assert res.status.value == "ok"
    law = sc.sampled.controller
    limit = np.asarray(law.actuators.limit)
    bad = violations(res.tau_command, res.tau_applied, limit, law.rate_bound, tol=1e-9)
    assert bad == {"input": 0, "rate": 0}
    # Not vacuous: the start (10 m behind, 5 m off) drives surge to its limit, and the
    # rate bound binds on surge and sway.
    assert np.any(np.isclose(np.abs(res.tau_command[:, 0]), limit[0], rtol=1e-6))
    gap = np.abs(res.tau_command - res.tau_applied)
    assert np.any(np.isclose(gap, law.rate_bound, rtol=1e-6), axis=0)[:2].all()
    # The thrusters never rate-limit: the lag model of the prediction holds.
    assert np.all(res.stats["time_rate_limited"] == 0)
    assert res.stats["nmpc_failed"] == 0


def test_it_converges_on_the_nominal_model():
    res = simulate(_line_scenario())
    assert res.status.value == "ok"
    e0, e = np.abs(res.e[0]), np.abs(res.e[-1])
    assert e[0] < 1e-3 and e[1] < 0.01 and e[2] < 1e-3   # from 1 m, 0.5 m, 0.05 rad
    assert np.all(e < 0.02 * e0)
    assert res.stats["nmpc_failed"] == 0 and res.stats["nmpc_unconverged"] == 0


def test_it_converges_on_the_papers_reference_without_thrust_limits():
    # paper-fig1's vessel, reference and start, sampled at 5 Hz with ideal sensors.
    sc = scenario_from_dict({
        "vessel.preset": "monohull-32m-ocr", "simulation.loop": "sampled",
        "simulation.t_final": 15.0, "controller.rate": 5.0, "gnss.rate": 5.0,
        "compass.rate": 5.0, "controller.type": "nmpc", "nmpc.horizon": 10})
    res = simulate(sc)
    assert res.status.value == "ok"
    assert np.abs(res.e[0]).tolist() == [5.0, 5.0, 0.5]
    assert np.all(np.abs(res.e[-1]) < [0.02, 0.02, 1e-3])
    # The force scale where unlimited: m_ii e_s (1 rad/s)^2.
    assert sc.sampled.controller.force_scale.tolist() == pytest.approx(
        (np.diag(sc.vessel.M) * [1.0, 1.0, 0.1]).tolist())


def test_the_warm_start_is_the_shifted_solution_and_saves_iterations():
    sc = _line_scenario()
    law = sc.sampled.controller
    s0 = law.initial_state()
    y = Estimate(sc.eta0, sc.nu0)
    _, s1 = law.step(s0, y, 0.0)
    assert s1.plan is not None and s0.plan is None      # the input state is not mutated
    y1 = Estimate(sc.eta0 + [1.0, 0, 0], sc.nu0)       # where the plan said the ship is
    x0 = np.concatenate((y1.eta, y1.nu, s1.applied / law.force_scale))
    p, ff = law._parameters(0.5, float(y1.eta[2]))
    guess = law.guess(s1, x0, ff)
    expected = shift(s1.plan, law.n_x, law.n_u)
    assert np.array_equal(guess[law.n_x:], expected[law.n_x:])
    assert np.array_equal(guess[:law.n_x], x0)
    _, warm = law.step(s1, y1, 0.5)
    _, cold = law.step(NMPCState_like(s1), y1, 0.5)
    assert warm.last_iterations < cold.last_iterations


def NMPCState_like(state):
    """The same state without its plan: a cold start at the same point."""
    from dataclasses import replace

    return replace(state, plan=None)


def test_a_failed_solve_falls_back_and_is_counted():
    sc = _line_scenario()
    law = sc.sampled.controller
    prog = law._program
    real = prog["solver"]

    class Broken:
        def __call__(self, **kw):
            n, m = kw["x0"].shape[0], prog["lbg"].shape[0]
            return {"x": np.full(n, np.nan), "g": np.full(m, np.nan)}

        def stats(self):
            return {"success": False, "iter_count": 3, "return_status": "broken"}

    y = Estimate(sc.eta0, sc.nu0)
    _, s1 = law.step(law.initial_state(), y, 0.0)
    try:
        prog["solver"] = Broken()
        cmd, s2 = law.step(s1, y, 0.5)
    finally:
        prog["solver"] = real
    assert s2.failed == 1 and s2.status == "ok"
    assert law.report(s2).counters["nmpc_failed"] == 1
    a0 = s1.applied / law.force_scale
    v1 = shift(s1.plan, law.n_x, law.n_u)[law.n_x:law.n_x + law.n_u]   # the warm start's input
    assert np.allclose(cmd, law.force_scale * law._project(v1, a0))
    assert np.all(np.isfinite(cmd))

    class Raising(Broken):
        def __call__(self, **kw):
            raise RuntimeError("evaluation failed")

    try:
        prog["solver"] = Raising()
        cmd3, s3 = law.step(s2, y, 1.0)
    finally:
        prog["solver"] = real
    assert s3.failed == 2 and np.all(np.isfinite(cmd3))


def test_two_runs_give_the_same_bytes():
    a = simulate(_line_scenario(**{"simulation.t_final": 3.0}))
    b = simulate(_line_scenario(**{"simulation.t_final": 3.0}))
    assert a.tau_command.tobytes() == b.tau_command.tobytes()
    assert a.eta.tobytes() == b.eta.tobytes()


def test_it_runs_on_the_readable_loop_and_says_why():
    sc = _line_scenario(**{"simulation.t_final": 1.0})
    which, why = sampled_engine(sc)
    assert which == "readable" and "CasADi cannot run inside numba" in why
    with pytest.raises(ScenarioError, match="simulation.engine"):
        _line_scenario(**{"simulation.engine": "fast"})


def test_without_casadi_choosing_nmpc_names_the_mpc_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)   # "import casadi" now raises ImportError
    with pytest.raises(ScenarioError, match=r"controller\.type.*shiptrack\[mpc\]"):
        _line_scenario()
    with pytest.raises(ImportError, match=r"shiptrack\[mpc\]"):
        NMPCController(VESSEL, Line([0, 0, 0], [2, 0, 0]), 0.1)
    assert "mpc" in CASADI_MISSING


def test_importing_shiptrack_and_loading_a_scenario_import_no_casadi():
    code = ("import sys, shiptrack, shiptrack.control.nmpc, shiptrack.studies.compare; "
            "shiptrack.load_scenario('paper-fig1'); print('casadi' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("extra, key", [
    ({"nmpc.horizon": 1}, "nmpc.horizon"),
    ({"nmpc.horizon": 2.5}, "nmpc.horizon"),
    ({"nmpc.error_scale": [1.0, 0.0, 0.1]}, "nmpc.error_scale"),
    ({"nmpc.velocity_scale": -1.0}, "nmpc.velocity_scale"),
    ({"nmpc.force_scale": -5.0}, "nmpc.force_scale"),
    ({"nmpc.terminal_weight": 0.0}, "nmpc.terminal_weight"),
    ({"nmpc.max_iterations": 0}, "nmpc.max_iterations"),
    ({"nmpc.qp_solver": "ipopt"}, "nmpc.qp_solver"),
])
def test_bad_nmpc_keys_are_refused_naming_the_key(extra, key):
    with pytest.raises(ScenarioError) as info:
        _line_scenario(**extra)
    assert key in str(info.value)


def test_nmpc_keys_are_inert_for_other_laws():
    sc = _line_scenario(**{"controller.type": "pd", "nmpc.horizon": 20})
    assert type(sc.sampled.controller).__name__ == "SampledFullState"


def test_nmpc_in_the_continuous_loop_is_refused():
    with pytest.raises(ScenarioError, match=r"controller\.type.*sampled"):
        scenario_from_dict({"controller.type": "nmpc"})


def test_the_keys_reach_the_controller_and_the_force_scale_is_recorded():
    sc = _line_scenario(**{"nmpc.horizon": 12, "nmpc.force_scale": [0.0, 1e4, 0.0],
                           "nmpc.terminal_weight": 3.0, "nmpc.qp_solver": "qrqp"})
    law = sc.sampled.controller
    assert (law.horizon, law.terminal_weight, law.qp_solver) == (12, 3.0, "qrqp")
    assert law.force_scale.tolist() == [250e3, 1e4, 6.4e5]     # 0: the thrust limit
    assert sc.config["nmpc.force_scale"] == [250e3, 1e4, 6.4e5]
    assert np.allclose(law.rate_bound, [100e3 * 1.0, 25e3 * 1.0, 3.2e5 * 1.0])


def test_compare_names_are_sampled_only_and_set_the_type():
    from shiptrack.studies.compare import CONTROLLERS, check_names

    # a *-fullstate row also says observer.type = "none" (a scenario's own observer, as
    # dp-box's passive one, would otherwise feed the oracle an estimate)
    assert CONTROLLERS["nmpc-fullstate"].overrides == {"controller.type": "nmpc",
                                                       "observer.type": "none"}
    assert CONTROLLERS["ekf-nmpc"].overrides["observer.type"] == "ekf"
    with pytest.raises(ScenarioError, match="sampled-data law"):
        check_names(["nmpc-fullstate"], loop="continuous")
    sc = _line_scenario(**{"observer.type": "ekf", "simulation.t_final": 1.0})
    assert type(sc.sampled.observer).__name__ == "ExtendedKalmanFilter"
    assert simulate(sc).status.value == "ok"


def test_violations_counts_each_axis_beyond_the_tolerance():
    limit, rate = np.array([10.0, 5.0, 1.0]), np.array([2.0, 2.0, 2.0])
    cmd = np.array([[10.0, -5.0, 1.0],          # on the bounds: fine
                    [10.001, 0.0, 0.0],         # surge over its limit by 1e-4
                    [0.0, 0.0, -1.0]])
    applied = np.array([[8.0, -3.0, 0.0],       # gaps 2, 2, 1: on the rate bound
                        [8.0, 0.0, 0.0],        # gap 2.001: over
                        [0.0, 0.0, 1.0]])       # gap 2: on it
    assert violations(cmd, applied, limit, rate, tol=1e-6) == {"input": 1, "rate": 1}
    assert violations(cmd, applied, limit, rate, tol=1e-3) == {"input": 0, "rate": 0}


def test_the_bench_reports_times_iterations_and_violations():
    from shiptrack.studies.nmpc_bench import run_nmpc_bench

    lines = []
    res = run_nmpc_bench((5,), t_final=1.0, log=lines.append)
    (row,) = res["runs"]
    assert row["ticks"] == 11 and row["status"] == "ok"
    assert row["violations"] == {"input": 0, "rate": 0}
    assert 0 < row["wall"]["p50_ms"] <= row["wall"]["p95_ms"] <= row["wall"]["max_ms"]
    assert row["sqp_iterations_per_tick"] >= 1
    assert "N =   5" in lines[0] and "violations: input 0, rate 0" in res["table"]
