"""The sampled-data controller and loop: discretisation, stability, convergence, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shiptrack.control import control_law as law
from shiptrack.control.controller import AtanTracking
from shiptrack.control.sampled import (
    ControllerStatus,
    Measurement,
    SampledController,
    filter_step,
    implicit_gain,
    phi_functions,
    sampled_command,
)
from shiptrack.io.scenario import Scenario
from shiptrack.model.vessel import monohull_32m, monohull_32m_ocr
from shiptrack.sim.continuous import SimulationOptions
from shiptrack.sim.engine import simulate
from shiptrack.sim.result import Status
from shiptrack.sim.sampled_loop import LoopOptions, simulate_sampled
from shiptrack.world.reference import Line, Sinusoid, paper_reference
from shiptrack.world.sensors import Compass, Gnss, SensorSuite

ETA0 = np.array([5.0, 5.0, 0.5])


def controller(k2, period, vessel=None, **kw):
    v = vessel or monohull_32m_ocr()
    return SampledController(AtanTracking(v, k2), paper_reference(), period, **kw)


# -- the discretisation ------------------------------------------------------------


def test_phi_functions_match_definitions_and_are_continuous_at_the_series_switch():
    z = np.array([-50.0, -1.0, -1e-2, 0.3, 2.0])
    E, p1, p2 = phi_functions(z)
    np.testing.assert_allclose(E, np.exp(z), rtol=1e-15)
    np.testing.assert_allclose(p1, (np.exp(z) - 1) / z, rtol=1e-12)
    np.testing.assert_allclose(p2, (np.exp(z) - 1 - z) / z**2, rtol=1e-9)
    # the series branch (|z| < 1e-3) agrees with the expm1 formulas at the switch
    for z0 in (0.999e-3, -0.999e-3):
        _, s1, s2 = phi_functions(np.array([z0]))
        assert abs(s1[0] - math.expm1(z0) / z0) < 1e-13
        assert abs(s2[0] - (math.expm1(z0) - z0) / z0**2) < 1e-11
    assert phi_functions(np.array([0.0]))[1][0] == 1.0
    assert phi_functions(np.array([0.0]))[2][0] == 0.5


def test_filter_step_is_the_exact_solution_of_the_frozen_linear_filter():
    """One step equals a tight numerical solution of eq (25) with e linear in t and C_f frozen."""
    rng = np.random.default_rng(1)
    for k2 in (-0.5, -2.0, -40.0):
        theta0 = rng.uniform(-1, 1, 3)
        e0, e1 = rng.normal(0, 2, 3), rng.normal(0, 2, 3)
        h = 0.1
        c = np.cos(theta0) ** 2

        # the step interpolates Atan e (not e) linearly between the samples
        def rhs_lin(t, th, e0=e0, e1=e1, h=h, c=c, k2=k2):
            a = np.arctan(e0) + (np.arctan(e1) - np.arctan(e0)) * t / h
            return c * (a - th) + k2 * (a + th) + k2 * (e1 - e0) / h

        ref_lin = solve_ivp(rhs_lin, (0, h), theta0, method="DOP853", rtol=1e-13,
                            atol=1e-14).y[:, -1]
        got = filter_step(theta0, e0, e1, h, k2)
        np.testing.assert_allclose(got, ref_lin, atol=1e-11)


def test_filter_step_at_huge_gain_is_the_quasi_steady_limit():
    e0, e1, h, k2 = np.array([1.0, -2.0, 0.3]), np.array([1.2, -2.1, 0.31]), 0.1, -3e6
    got = filter_step(np.array([0.4, -0.2, 0.1]), e0, e1, h, k2)
    a1, delta = np.arctan(e1), (e1 - e0) / h
    # theta -> -(b0 + b1)/lam = -((c + k2) a1 + k2 delta)/(k2 - c); |correction| ~ 1/|k2|
    np.testing.assert_allclose(got, -(a1 + delta), atol=2e-6)
    assert np.all(np.isfinite(got))


def _smooth_error(t):
    t = np.asarray(t, dtype=float)
    e = np.stack([0.5 * np.sin(0.3 * t) + 0.2, 0.4 * np.cos(0.2 * t), 0.1 * np.sin(0.5 * t)], -1)
    e_dot = np.stack([0.15 * np.cos(0.3 * t), -0.08 * np.sin(0.2 * t), 0.05 * np.cos(0.5 * t)],
                     -1)
    return e, e_dot


E_DDOT_MAX = np.array([0.045, 0.016, 0.025])  # max |e''| of _smooth_error per axis


def _continuous_filter(k2, t_end):
    """theta of the continuous filter driven by the smooth e(t), integrated with Radau."""

    def rhs(t, th):
        e, e_dot = _smooth_error(t)
        a = np.arctan(e)
        return np.cos(th) ** 2 * (a - th) + k2 * (a + th + e_dot)

    def jac(t, th):
        e, _ = _smooth_error(t)
        a = np.arctan(e)
        return np.diag(-np.sin(2 * th) * (a - th) - np.cos(th) ** 2 + k2)

    return solve_ivp(rhs, (0, t_end), np.zeros(3), method="Radau", jac=jac, rtol=1e-10,
                     atol=1e-12, dense_output=True).sol


@pytest.mark.parametrize("k2", [-3e6, -1e3])
def test_discrete_filter_is_stable_and_accurate_at_10_hz(k2):
    """At k2 = -3e6 and 10 Hz (k2 h = -3e5) the filter tracks the continuous one.

    After the first microseconds the continuous theta sits on -(Atan e + e'); the
    sampled filter uses the backward difference for e', so its error is h |e''| / 2 to
    first order.  Forward Euler would grow by |1 + k2 h| = 3e5 per step.
    """
    T, h = 10.0, 0.1
    cont = _continuous_filter(k2, T)
    t = np.arange(0, T + 1e-9, h)
    e, _ = _smooth_error(t)
    theta = np.zeros(3)
    errs = []
    for n in range(1, t.size):
        theta = filter_step(theta, e[n - 1], e[n], h, k2)
        errs.append(np.abs(theta - cont(t[n])))
    errs = np.array(errs)
    bound = 0.5 * h * E_DDOT_MAX * 1.05 + 1e-5
    assert np.all(errs[5:] <= bound), (errs[5:].max(0), bound)
    # and it is first order: the same experiment at h / 4 has a quarter of the error
    h4 = h / 4
    t4 = np.arange(0, T + 1e-9, h4)
    e4, _ = _smooth_error(t4)
    theta, errs4 = np.zeros(3), []
    for n in range(1, t4.size):
        theta = filter_step(theta, e4[n - 1], e4[n], h4, k2)
        errs4.append(np.abs(theta - cont(t4[n])))
    ratio = np.max(errs[5:], axis=0) / np.max(np.array(errs4)[20:], axis=0)
    assert np.all((ratio > 3.0) & (ratio < 5.0)), ratio


def test_forward_euler_would_explode_where_the_exponential_step_does_not():
    h, k2 = 0.1, -3e6
    e, _ = _smooth_error(np.arange(0, 1.01, h))
    th_euler, th_exp = np.zeros(3), np.zeros(3)
    for n in range(1, 4):
        a, delta = np.arctan(e[n - 1]), (e[n] - e[n - 1]) / h
        th_euler = th_euler + h * (np.cos(th_euler) ** 2 * (a - th_euler)
                                   + k2 * (a + th_euler + delta))
        th_exp = filter_step(th_exp, e[n - 1], e[n], h, k2)
    assert np.max(np.abs(th_euler)) > 1e9
    assert np.max(np.abs(th_exp)) < 1.0


def test_implicit_gain_limits():
    v = monohull_32m_ocr()
    theta = np.array([0.3, -0.5, 0.1])
    K = np.diag(3e6 / np.cos(theta) ** 2)
    # h -> 0: the continuous design gain
    np.testing.assert_allclose(implicit_gain(v.M, 0.7, theta, -3e6, 1e-9), K, rtol=1e-3,
                               atol=1e-3 * 3e6)
    # k2 -> -inf: M_eta / h, the dead-beat gain (also at the singularity, no division by C_f)
    from shiptrack.model.dynamics import mass_earth

    np.testing.assert_allclose(implicit_gain(v.M, 0.7, np.full(3, np.pi / 2), -3e6, 0.1),
                               mass_earth(v.M, 0.7) / 0.1, rtol=1e-12)
    G = implicit_gain(v.M, 0.7, theta, -3e6, 0.1)
    np.testing.assert_allclose(G, G.T, rtol=1e-10)
    assert np.linalg.eigvalsh(G).min() > 0


def test_sampled_command_reduces_to_law_16_as_h_goes_to_zero_and_when_explicit():
    v = monohull_32m()
    args = (v.M, v.D, 0.4, np.array([0.5, -0.3, 0.05]), np.array([0.2, -0.1, 0.03]), -3e6,
            np.array([3.0, 0.1, 0.15]), np.array([0.0, -0.9, 0.0]))
    exact = law.control_law(*args)
    np.testing.assert_allclose(sampled_command(*args, 0.1, "explicit"), exact, rtol=1e-14)
    np.testing.assert_allclose(sampled_command(*args, 1e-10, "implicit"), exact, rtol=1e-4)


# -- the step function -------------------------------------------------------------


def test_step_waits_for_a_full_first_measurement_and_then_initialises_f_to_zero():
    c = controller(-2.0, 0.1)
    s = c.initial_state()
    cmd, s = c.step(s, Measurement(position=None, heading=0.5), 0.0)
    assert s.status is ControllerStatus.WAITING and np.all(cmd == 0)
    cmd, s = c.step(s, Measurement(position=[5.0, 5.0], heading=0.5), 0.1)
    assert s.status is ControllerStatus.OK
    np.testing.assert_array_equal(s.theta, 0.0)  # f(0) = 0
    ref = paper_reference().evaluate(0.1)
    e = law.tracking_error(np.array([5.0, 5.0, 0.5]), ref[0])
    v = c.controller.vessel
    np.testing.assert_allclose(cmd, sampled_command(v.M, v.D, 0.5, e, np.zeros(3), -2.0,
                                                    ref[1], ref[2], 0.1), rtol=1e-14)
    # xi of eq (25): xi(0) = -k2 e(0)
    np.testing.assert_allclose(s.xi(-2.0), 2.0 * s.e_lift)


def test_step_is_pure_and_its_state_is_read_only():
    c = controller(-10.0, 0.1)
    s0 = c.initial_state()
    _, s1 = c.step(s0, Measurement([5.0, 5.0], 0.5), 0.0)
    m = Measurement([5.1, 4.9], 0.49)
    a = c.step(s1, m, 0.1)
    b = c.step(s1, m, 0.1)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1].theta, b[1].theta)
    with pytest.raises(ValueError):
        a[1].theta[0] = 1.0
    with pytest.raises(ValueError, match="increase"):
        c.step(a[1], m, 0.1)


def test_heading_branch_does_not_matter():
    """Compass readings wrapped to [-pi, pi) or on any other branch give identical commands."""
    ref = Sinusoid(amplitude=[1, 1, 0], omega=[0.1, 0.1, 0], offset=[0, 0, 0])
    c = SampledController(AtanTracking(monohull_32m(), -5.0), ref, 0.1)
    psi = 3.0 + 0.35 * np.arange(40) * 0.1 * 3  # crosses pi several times
    sa, sb = c.initial_state(), c.initial_state()
    for n, p in enumerate(psi):
        t = 0.1 * n
        xy = [0.1 * n, 0.0]
        ca, sa = c.step(sa, Measurement(xy, float(np.angle(np.exp(1j * p)))), t)
        cb, sb = c.step(sb, Measurement(xy, p + 6 * np.pi), t)
        np.testing.assert_allclose(ca, cb, rtol=1e-9, atol=1e-6)
    # the unwrapped heading the controller used is continuous: it followed psi, not a branch
    assert abs(sa.eta[2] - psi[-1]) < 1e-9


@pytest.mark.parametrize("policy", ["predict", "hold"])
def test_dropouts_never_crash_and_count(policy):
    c = controller(-3e6, 0.1, dropout_policy=policy)
    s = c.initial_state()
    _, s = c.step(s, Measurement([5.0, 5.0], 0.5), 0.0)
    for n in range(1, 30):
        cmd, s = c.step(s, Measurement(None, None), 0.1 * n)
        assert np.all(np.isfinite(cmd))
        assert np.all(np.abs(s.theta) < np.pi / 2)
    assert s.n_position_missing == 29 and s.n_heading_missing == 29
    assert s.status is ControllerStatus.OK


def test_prediction_advances_with_the_virtual_velocity():
    c = controller(-2.0, 0.1)
    s = c.initial_state()
    _, s = c.step(s, Measurement([5.0, 5.0], 0.5), 0.0)
    _, s1 = c.step(s, Measurement(None, None), 0.1)
    alpha = law.virtual_velocity(law.tracking_error(s.eta, paper_reference().evaluate(0)[0]),
                                 s.theta, paper_reference().evaluate(0.0)[1])
    np.testing.assert_allclose(s1.eta, s.eta + 0.1 * alpha, rtol=1e-14)
    c_hold = controller(-2.0, 0.1, dropout_policy="hold")
    _, sh = c_hold.step(s, Measurement(None, None), 0.1)
    np.testing.assert_array_equal(sh.eta, s.eta)


def test_stop_policy_reports_the_singularity_and_then_commands_zero():
    c = controller(-3e6, 0.1, singular_policy="stop")
    s = c.initial_state()
    _, s = c.step(s, Measurement([5.0, 5.0], 0.5), 0.0)
    # a 3 m/s velocity error puts the quasi-steady theta beyond pi/2
    cmd, s = c.step(s, Measurement([5.0, 5.0], 0.5), 0.1)
    assert s.status is ControllerStatus.FILTER_SINGULAR and np.all(cmd == 0)
    cmd, s = c.step(s, Measurement([5.0, 5.0], 0.5), 0.2)
    assert np.all(cmd == 0)


@pytest.mark.parametrize(
    "kw, match",
    [({"period": 0.0}, "period"), ({"period": math.inf}, "period"),
     ({"gain_form": "magic"}, "gain_form"), ({"dropout_policy": "guess"}, "dropout_policy"),
     ({"singular_policy": "ignore"}, "singular_policy"), ({"singular_margin": 0.0}, "margin")],
)
def test_bad_parameters_are_rejected_by_name(kw, match):
    args = dict(controller=AtanTracking(monohull_32m(), -2.0), reference=paper_reference(),
                period=0.1)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        SampledController(**args)


# -- the closed loop -----------------------------------------------------------------


def _continuous(k2, T, vessel):
    sc = Scenario(vessel=vessel, reference=paper_reference(),
                  controller=AtanTracking(vessel, k2, "output"), eta0=ETA0, nu0=np.zeros(3),
                  options=SimulationOptions(t_final=T, output_dt=1 / 160, filter_form="theta",
                                            rtol=1e-10, atol=1e-12))
    r = simulate(sc)
    assert r.success
    return r


def _gap(res, cont):
    ec = np.stack([np.interp(res.t, cont.t, cont.eta[:, j]) for j in range(3)], -1)
    return np.max(np.abs(res.eta - ec), axis=0)


def test_sampled_loop_converges_to_the_continuous_loop_with_first_order():
    """Max deviation from shiptrack.sim.continuous (output feedback, theta form) vs the period.

    Zero-order hold and the frozen-C_f filter step are both first order, so the
    fitted slope of log(error) against log(h) should be 1.
    """
    v, k2, T = monohull_32m_ocr(), -2.0, 10.0
    cont = _continuous(k2, T, v)
    hs = np.array([0.1, 0.05, 0.025, 0.0125])
    errs = []
    for h in hs:
        r = simulate_sampled(controller(k2, h, v), v, ETA0, np.zeros(3),
                             options=LoopOptions(t_final=T))
        assert r.success
        errs.append(np.max(_gap(r, cont)[:2]))
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 0.9 < order < 1.1, (order, errs)
    assert errs[-1] < 0.02


def test_sampled_loop_is_stable_at_k2_minus_3e6_and_10_hz():
    v = monohull_32m_ocr()
    r = simulate_sampled(controller(-3e6, 0.1, v), v, ETA0, np.zeros(3),
                         options=LoopOptions(t_final=40.0))
    assert r.success, r.message
    assert np.all(np.isfinite(r.tau_command))
    assert np.max(r.rms_error(25.0)[:2]) < 0.01  # m
    assert r.rms_error(25.0)[2] < 2e-3  # rad
    assert r.stats["n_clipped"] <= 2  # only the first step, from the 3 m/s initial mismatch
    assert np.max(np.abs(r.theta[5:])) < 1.2
    # peak command of the paper's Figure 1 order (MN), not the 1e12 N of the literal law
    assert np.max(np.abs(r.tau_command[:, :2])) < 1e7


def test_at_k2_minus_3e6_the_gap_to_the_continuous_loop_shrinks_with_the_rate():
    v, T = monohull_32m_ocr(), 6.0
    cont = _continuous(-3e6, T, v)
    gaps = [_gap(simulate_sampled(controller(-3e6, h, v), v, ETA0, np.zeros(3),
                                  options=LoopOptions(t_final=T)), cont) for h in (0.1, 0.025)]
    assert np.all(gaps[1] < gaps[0])
    assert 3.0 < gaps[0][2] / gaps[1][2] < 5.5  # heading: first order in h


def test_literal_high_gain_term_is_unstable_when_sampled():
    v = monohull_32m_ocr()
    r = simulate_sampled(controller(-3e6, 0.1, v, gain_form="explicit"), v, ETA0, np.zeros(3),
                         options=LoopOptions(t_final=2.0))
    assert r.status is Status.DIVERGED
    assert "speed" in r.message or "position" in r.message


def test_loop_survives_gnss_dropouts_and_heading_wrap():
    v = monohull_32m()
    # a steadily turning reference heading: the compass wraps every ~21 s
    ref = Line(start=[0.0, 0.0, 3.0], velocity=[1.0, 0.0, 0.3])
    c = SampledController(AtanTracking(v, -1e4), ref, 0.1)
    sensors = SensorSuite(gnss=Gnss(rate=10.0, dropout=0.3, seed=3),
                          compass=Compass(rate=10.0, dropout=0.1, seed=4))
    r = simulate_sampled(c, v, [0.5, -0.5, 3.0], [1.0, 0.0, 0.3], sensors=sensors,
                         options=LoopOptions(t_final=30.0))
    assert r.success, r.message
    assert 0.2 < r.stats["n_position_missing"] / r.stats["n_ticks"] < 0.4
    assert np.all(np.abs(r.heading_measured[np.isfinite(r.heading_measured)]) <= np.pi)
    assert r.eta[-1, 2] - r.eta[0, 2] > 2 * np.pi  # it really turned through the wrap
    assert np.max(r.rms_error(15.0)[:2]) < 0.05
    assert r.rms_error(15.0)[2] < 0.01


def test_prediction_beats_holding_through_gnss_outages():
    v = monohull_32m()
    ref = paper_reference()
    sensors = SensorSuite(gnss=Gnss(rate=10.0, dropout=0.5, burst_length=5.0, seed=7))
    out = {}
    for policy in ("predict", "hold"):
        c = SampledController(AtanTracking(v, -50.0), ref, 0.1, dropout_policy=policy)
        r = simulate_sampled(c, v, ETA0, np.zeros(3), sensors=sensors,
                             options=LoopOptions(t_final=25.0))
        out[policy] = r
    assert out["predict"].success
    rp = np.max(out["predict"].rms_error(15.0)[:2])
    rh = np.max(out["hold"].rms_error(15.0)[:2]) if out["hold"].success else np.inf
    assert rp < rh


def test_realism_doc_example_runs(capsys):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "realism.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1
    namespace: dict = {}
    exec(compile(blocks[0], "realism.md", "exec"), namespace)  # our own docs
    assert capsys.readouterr().out.startswith("ok ")
    assert namespace["state"].n_position_missing == 1
    assert np.all(np.isfinite(namespace["command"]))
