"""dp-box (docs/missions.md): the DP laws that reach every corner, and why the atan law cannot.

* ``bias_feedforward`` (``tau = law - R(psi_hat)^T b_hat``, Loria, Fossen and Panteley
  2000) against hand-worked rotations, and its theory: on the nominal model under a
  constant earth-frame force ``b``, PD with computed torque settles at
  ``e = M^-1 b / Kp`` per axis (heading 0, diagonal ``M`` in surge), and with ``b``
  fed forward at ``e = 0``;
* the observers hand their bias state to the estimate;
* readable against compiled for PD with the passive observer's bias fed forward;
* the built-in dp-box configurations that meet the target (corners within 1 m and
  2 degrees, the reference model within its limits), one compiled run each;
* the atan law's lightly damped mode: the paper's law linearised about rest, with the
  supply vessel's 1 s thruster lag, against an independent per-axis model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.blocks import Estimate
from shiptrack.control.baselines import (
    PDFeedForward,
    PIDFeedForward,
    SampledFullState,
    bias_feedforward,
)
from shiptrack.control.control_law import control_law, output_filter_rate
from shiptrack.io.scenario import ScenarioError, load_scenario
from shiptrack.model.dynamics import coriolis
from shiptrack.world.reference import Line

TARGET_POSITION = 1.0  # m (issue 21)
TARGET_HEADING = math.radians(2.0)


def test_bias_feedforward_is_the_body_frame_bias():
    # R(pi/2)^T maps earth north (x) to body -y (port) and earth east (y) to body +x
    np.testing.assert_allclose(bias_feedforward(math.pi / 2, [1.0, 0.0, 5.0]), [0.0, -1.0, 5.0],
                               atol=1e-15)
    np.testing.assert_allclose(bias_feedforward(math.pi / 2, [0.0, 2.0, 0.0]), [2.0, 0.0, 0.0],
                               atol=1e-15)
    c, s = math.cos(0.3), math.sin(0.3)
    np.testing.assert_allclose(bias_feedforward(0.3, [3.0, -4.0, 1.0]),
                               [3 * c - 4 * s, -3 * s - 4 * c, 1.0], rtol=1e-15)
    with pytest.raises(ValueError, match="passive"):
        bias_feedforward(0.0, None)


def _supply():
    sc = load_scenario("dp-box", overrides={"simulation.t_final": 10.0})
    return sc.vessel


def test_sampled_full_state_subtracts_the_rotated_bias_and_refuses_pid():
    vessel = _supply()
    ref = Line(start=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0))
    law = PDFeedForward(vessel, ref, kp=0.03, kd=0.35)
    plain = SampledFullState(law, 0.1)
    fed = SampledFullState(law, 0.1, bias_feedforward=True)
    eta, nu, b = np.array([1.0, -2.0, 0.4]), np.array([0.1, 0.0, 0.01]), np.array([2e4, -3e4, 1e5])
    t0, _ = plain.step(plain.initial_state(), Estimate(eta, nu), 0.0)
    t1, _ = fed.step(fed.initial_state(), Estimate(eta, nu, b), 0.0)
    c, s = math.cos(0.4), math.sin(0.4)
    np.testing.assert_allclose(t0 - t1, [c * b[0] + s * b[1], -s * b[0] + c * b[1], b[2]],
                               rtol=1e-12)
    with pytest.raises(ValueError, match="bias"):
        fed.step(fed.initial_state(), Estimate(eta, nu), 0.0)
    with pytest.raises(ValueError, match="PID"):
        SampledFullState(PIDFeedForward(vessel, ref, kp=0.03, kd=0.35, ki=0.001), 0.1,
                         bias_feedforward=True)


def _settle(block: SampledFullState, b: np.ndarray, b_hat: np.ndarray | None,
            t_end: float = 600.0) -> np.ndarray:
    """The nominal model ``M nu' + C nu + D nu = tau + R^T b`` under the block, RK4 in the
    hold; the final pose."""
    v = block.law.vessel
    eta, nu = np.zeros(3), np.zeros(3)
    state = block.initial_state()
    h = block.period

    def f(x, tau):
        e, n = x[:3], x[3:]
        c, s = math.cos(e[2]), math.sin(e[2])
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        force = tau + R.T @ b - coriolis(v.M, n) @ n - v.D @ n
        return np.concatenate((R @ n, v.M_inv @ force))

    x = np.concatenate((eta, nu))
    for k in range(int(round(t_end / h))):
        tau, state = block.step(state, Estimate(x[:3], x[3:], b_hat), k * h)
        k1 = f(x, tau)
        k2 = f(x + 0.5 * h * k1, tau)
        k3 = f(x + 0.5 * h * k2, tau)
        k4 = f(x + h * k3, tau)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:3]


def test_pd_settles_at_the_bias_over_its_stiffness_and_the_feedforward_removes_it():
    """Theory: computed torque leaves ``e'' + Kd e' + Kp e = M^-1 R^T b`` (earth frame), so a
    constant surge-only bias gives ``e_x = b_x / (M_11 Kp)``; fed forward, ``e = 0``."""
    vessel = _supply()
    ref = Line(start=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0))
    w = 0.1768  # the rule's PD bandwidth on supply-vessel-dp (docs/baselines.md)
    law = PDFeedForward(vessel, ref, kp=w * w, kd=2 * w)
    b = np.array([1.0e5, 0.0, 0.0])  # N, earth x (north)
    plain = _settle(SampledFullState(law, 0.1), b, None)
    expected = b[0] / (vessel.M[0, 0] * w * w)  # 0.468 m
    assert plain[0] == pytest.approx(expected, rel=1e-3)
    assert abs(plain[1]) < 1e-6 and abs(plain[2]) < 1e-8
    fed = _settle(SampledFullState(law, 0.1, bias_feedforward=True), b, b)
    assert np.all(np.abs(fed) < 1e-6)


def test_the_observers_hand_their_bias_to_the_estimate():
    sc = load_scenario("dp-box", overrides={"controller.type": "pd",
                                            "controller.bias_feedforward": True,
                                            "simulation.t_final": 10.0})
    obs = sc.sampled.observer
    from shiptrack.blocks import Measurement

    state = obs.initial_state()
    for k in range(3):
        est, state = obs.update(state, Measurement(position=[0.2 * k, 0.0], heading=0.01 * k),
                                [1e5, 0.0, 0.0], 0.1 * k)
    np.testing.assert_array_equal(est.b, state.x[9:12])  # x = [xi, eta_hat, b_hat, nu_hat]
    ekf = load_scenario("dp-box", overrides={"controller.type": "pd", "observer.type": "ekf",
                                             "simulation.t_final": 10.0}).sampled.observer
    state = ekf.initial_state()
    for k in range(3):
        est, state = ekf.update(state, Measurement(position=[0.2 * k, 0.0], heading=0.0),
                                [1e5, 0.0, 0.0], 0.1 * k)
    np.testing.assert_array_equal(est.b, state.x[6:9])  # x = [eta, nu, b]


@pytest.mark.parametrize("change", [{"controller.type": "pid"},
                                    {"controller.type": "pd", "observer.type": "high-gain"},
                                    {"controller.type": "pd", "observer.type": "none"},
                                    {"controller.type": "atan", "observer.type": "none"}])
def test_bias_feedforward_refuses_what_it_cannot_run(change):
    with pytest.raises(ScenarioError) as err:
        load_scenario("dp-box", overrides={**change, "controller.bias_feedforward": True})
    assert err.value.where == "controller.bias_feedforward"


def test_bias_feedforward_is_a_sampled_loop_key():
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper-fig1", overrides={"controller.type": "pd",
                                               "controller.bias_feedforward": True})
    assert err.value.where == "controller.bias_feedforward" and "sampled" in str(err.value)


#: The configurations of dp-box that reach every corner (docs/missions.md, dp-box).
MEETS_TARGET = {
    "pid (as shipped)": {},
    "pd + passive bias feed-forward": {"controller.type": "pd",
                                       "controller.bias_feedforward": True},
}


@pytest.mark.parametrize("name", sorted(MEETS_TARGET))
def test_dp_box_reaches_every_corner_within_1_m_and_2_degrees(name):
    pytest.importorskip("numba")
    from shiptrack import simulate
    from shiptrack.sim.metrics import evaluate

    sc = load_scenario("dp-box", overrides={**MEETS_TARGET[name],
                                            "simulation.engine": "fast"})
    r = simulate(sc)
    assert r.status == "ok" and r.stats["engine"] == "compiled"
    m = evaluate(r, ["corner_error"])
    assert m["corner_error_position_m"] < TARGET_POSITION
    assert m["corner_error_heading_rad"] < TARGET_HEADING


def test_dp_box_reference_stays_within_its_limits():
    """The reference model's velocity and acceleration per axis, at the table's 0.1 s nodes
    and half-way between them, within ``mission.speed``, ``accel``, ``yaw_rate``,
    ``yaw_accel``."""
    sc = load_scenario("dp-box")
    cfg = sc.config
    t = np.arange(0.0, sc.options.t_final, 0.05)
    _, v, a = (np.array(x) for x in zip(*(sc.reference.evaluate(ti) for ti in t), strict=True))
    assert np.abs(v[:, :2]).max() <= cfg["mission.speed"] * (1 + 1e-9)
    assert np.abs(a[:, :2]).max() <= cfg["mission.accel"] * (1 + 1e-9)
    assert np.abs(v[:, 2]).max() <= cfg["mission.yaw_rate"] * (1 + 1e-9)
    assert np.abs(a[:, 2]).max() <= cfg["mission.yaw_accel"] * (1 + 1e-9)


def test_pd_with_the_bias_fed_forward_compiled_equals_readable():
    pytest.importorskip("numba")
    from shiptrack import simulate

    over = {"controller.type": "pd", "controller.bias_feedforward": True,
            "simulation.t_final": 20.0}
    fast = simulate(load_scenario("dp-box", overrides={**over, "simulation.engine": "fast"}))
    slow = simulate(load_scenario("dp-box", overrides={**over,
                                                       "simulation.engine": "reference"}))
    assert fast.stats["engine"] == "compiled" and slow.stats["engine"] != "compiled"
    np.testing.assert_array_equal(fast.t, slow.t)
    assert np.abs(fast.eta - slow.eta).max() < 1e-6
    assert np.abs(fast.tau - slow.tau).max() < 1e-6 * np.abs(slow.tau).max()


def _lagged_atan_jacobian(vessel, k2: float, lag: float) -> np.ndarray:
    """Jacobian about rest of ``[eta, nu, xi, tau]``: the nominal plant, the paper's law (16)
    with filter (24)-(25) on the pose, and a first-order lag ``tau' = (tau_law - tau) / T``."""
    zero = np.zeros(3)

    def f(x):
        eta, nu, xi, tau = x[:3], x[3:6], x[6:9], x[9:]
        theta = xi + k2 * eta  # reference at rest at the origin: e = eta
        c, s = math.cos(eta[2]), math.sin(eta[2])
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        nu_dot = vessel.M_inv @ (tau - coriolis(vessel.M, nu) @ nu - vessel.D @ nu)
        law = control_law(vessel.M, vessel.D, eta[2], eta, theta, k2, zero, zero)
        return np.concatenate((R @ nu, nu_dot, output_filter_rate(eta, theta, k2),
                               (law - tau) / lag))

    n, eps = 12, 1e-6
    J = np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = eps
        J[:, j] = (f(d) - f(-d)) / (2 * eps)
    return J


def _per_axis(k2: float, lag: float) -> np.ndarray:
    """The hand linearisation of one axis of a heavy hull (``M >> 1``, ``D / M -> 0``):
    ``e'' = a``, ``theta = xi + k2 e``, ``xi' = (e - theta) + k2 (e + theta)``, the law's
    acceleration ``2 theta`` through the lag, ``a' = (2 theta - a) / T``."""
    return np.linalg.eigvals(np.array([
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [1.0 + k2 * k2, 0.0, k2 - 1.0, 0.0],
        [2.0 * k2 / lag, 0.0, 2.0 / lag, -1.0 / lag]]))


def test_the_atan_law_loses_its_damping_through_the_thruster_lag():
    """Why k2 beyond -1.5 breaks up on dp-box: the law's mode near 1 rad/s (fixed by the unit
    slopes of Atan e and Atan f) is damped by 0.07 1/s at k2 = -1.5 through the supply
    vessel's 1 s thruster lag, undamped at k2 = -2 and unstable beyond, whatever the
    sample rate; without the lag every pole is at -1 or left of it."""
    vessel = _supply()
    for k2, sign in ((-1.5, -1), (-3.0, 1), (-5.0, 1)):
        ours = _per_axis(k2, 1.0)
        worst = ours[np.argmax(ours.real)]
        assert 0.8 < abs(worst.imag) < 1.3 and np.sign(worst.real) == sign
        full = np.linalg.eigvals(_lagged_atan_jacobian(vessel, k2, 1.0))
        top = full[np.argmax(full.real)]
        # each surge/sway/yaw axis holds the same mode; the hull's D / M moves it a little
        assert abs(top.real - worst.real) < 0.03 and abs(abs(top.imag) - abs(worst.imag)) < 0.05
    assert abs(_per_axis(-2.0, 1.0).real.max()) < 1e-9  # the Hopf point
    assert _per_axis(-5.0, 1e-9).real.max() < -1.0 + 1e-6  # no lag: stable, |k2| any


def test_compare_rows_run_the_law_they_are_named_for_on_dp_box():
    """dp-box's own law is PID on the passive observer: an ``atan-*`` row must still run the
    atan law with no observer, a ``*-fullstate`` row the true state, a ``*-bias`` row the
    feed-forward (before, ``atan-tuned`` only overrode controller.tuning and ran the PID)."""
    from shiptrack.control.sampled import SampledController
    from shiptrack.studies.compare import CONTROLLERS

    short = {"simulation.t_final": 10.0}
    for name in ("atan-output", "atan-tuned"):
        assert CONTROLLERS[name].overrides["controller.type"] == "atan"
        sc = load_scenario("dp-box", overrides={**short, **CONTROLLERS[name].overrides})
        assert type(sc.sampled.controller) is SampledController and sc.sampled.observer is None
    assert load_scenario("dp-box", overrides={
        **short, **CONTROLLERS["atan-output"].overrides}).config["controller.k2"] == -1.5
    for name in ("pd-fullstate", "backstepping-fullstate", "pid-fullstate"):
        sc = load_scenario("dp-box", overrides={**short, **CONTROLLERS[name].overrides})
        assert sc.sampled.observer is None and sc.sampled.controller.law.name == name[:-10]
    for name, observer in (("passive-pd-bias", "PassiveObserver"),
                           ("ekf-pd-bias", "ExtendedKalmanFilter")):
        sc = load_scenario("dp-box", overrides={**short, **CONTROLLERS[name].overrides})
        assert sc.sampled.controller.bias_feedforward and sc.sampled.controller.law.name == "pd"
        assert type(sc.sampled.observer).__name__ == observer
