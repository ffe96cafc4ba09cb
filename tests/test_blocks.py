"""Any controller or observer that satisfies the protocols runs in the sampled loop (issue 8).

The controllers here are written in the test, in plain Python, with nothing from
shiptrack but the protocol's signal types: the loop must run them unchanged.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack import Line, load_scenario, simulate_sampled
from shiptrack.blocks import Controller, Estimate, Measurement, Observer, StepReport
from shiptrack.model.dynamics import rotation
from shiptrack.sim.sampled_loop import LoopOptions
from shiptrack.world.vessel_library import load

REF = Line(start=[0.0, 0.0, 0.0], velocity=[1.0, 0.0, 0.0])


class EarthPD:
    """A ten-line PD law on measured pose, differentiated between samples."""

    period = 0.1

    def __init__(self, kp, kd):
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)

    def initial_state(self):
        return None  # no previous sample yet

    def step(self, state, y: Measurement, t):
        eta = np.array([*y.position, y.heading])
        e = eta - REF.evaluate(t)[0]
        de = np.zeros(3) if state is None else (e - state) / self.period
        tau_earth = -self.kp * e - self.kd * de
        return rotation(eta[2]).T @ tau_earth, e


def _run(controller, t_final=60.0, **kw):
    rec = load("monohull-32m")
    return simulate_sampled(controller, rec.plant(), [3.0, -2.0, 0.1], [1.0, 0.0, 0.0],
                            reference=REF, options=LoopOptions(t_final=t_final), **kw)


def test_a_python_pd_law_defined_in_a_test_tracks_the_line():
    pd = EarthPD(kp=[2e5, 4e5, 2e7], kd=[1.5e6, 3e6, 1.5e8])
    assert isinstance(pd, Controller)
    res = _run(pd)
    assert res.status.value == "ok", res.message
    assert res.t[-1] == pytest.approx(60.0)
    start, end = np.abs(res.e[0]), np.abs(res.e[-1])
    assert start[0] > 2.5 and start[1] > 1.5
    assert np.all(end[:2] < 0.05 * start[:2]), end  # converged
    # The loop applied the law's own commands: the first one is -kp e0 in the body frame.
    e0 = res.e[0]
    np.testing.assert_allclose(res.tau_command[0], rotation(0.1).T @ (-pd.kp * e0), rtol=1e-12)
    # No atan signals: the recorded theta is NaN, and the stats carry no k2.
    assert np.all(np.isnan(res.theta)) and "k2" not in res.stats
    assert res.stats["controller"] == {"type": "EarthPD"}


class TrueStatePD(EarthPD):
    """A full-state law: asks the loop for an Estimate, uses the velocity directly."""

    inputs = "state"

    def step(self, state, y: Estimate, t):
        eta, nu = np.asarray(y.eta), np.asarray(y.nu)
        eta_d, eta_d_dot, _ = REF.evaluate(t)
        e, de = eta - eta_d, rotation(eta[2]) @ nu - eta_d_dot
        return rotation(eta[2]).T @ (-self.kp * e - self.kd * de), state


class DirtyDerivative:
    """An observer: pose from the sensors, earth velocity by a first-order filter."""

    def __init__(self, h, tf=0.5):
        self.h, self.tf = h, tf

    def initial_state(self):
        return (None, np.zeros(3))

    def update(self, state, m, command, t):
        eta = np.array([*m.position, m.heading])
        prev, v = state
        if prev is not None:
            a = self.h / (self.tf + self.h)
            v = (1 - a) * v + a * (eta - prev) / self.h
        nu = rotation(eta[2]).T @ v
        return Estimate(eta, nu), (eta, v)

    def report(self, state):
        return StepReport(signals={"velocity_earth": state[1]}, counters={"updates": 1})


def test_a_full_state_law_without_observer_gets_the_true_state():
    law = TrueStatePD(kp=[2e5, 4e5, 2e7], kd=[1.5e6, 3e6, 1.5e8])
    res = _run(law, t_final=2.0)
    # The first command uses the true initial velocity, which no sensor measures.
    eta0, nu0 = np.array([3.0, -2.0, 0.1]), np.array([1.0, 0.0, 0.0])
    de = rotation(0.1) @ nu0 - REF.evaluate(0.0)[1]
    expected = rotation(0.1).T @ (-law.kp * (eta0 - REF.evaluate(0.0)[0]) - law.kd * de)
    np.testing.assert_allclose(res.tau_command[0], expected, rtol=1e-12)


def test_an_observer_feeds_a_full_state_law_and_its_signals_are_recorded():
    obs = DirtyDerivative(h=0.1)
    assert isinstance(obs, Observer)
    law = TrueStatePD(kp=[2e5, 4e5, 2e7], kd=[1.5e6, 3e6, 1.5e8])
    res = _run(law, observer=obs)
    assert res.status.value == "ok", res.message
    assert np.all(np.abs(res.e[-1, :2]) < 0.2)
    v = res.signals["observer.velocity_earth"]
    assert v.shape == (res.t.size, 3)
    # The filtered velocity follows the true earth velocity after the transient.
    true_v = np.array([rotation(p) @ n for p, n in zip(res.eta[:, 2], res.nu)])
    late = res.t > 30
    assert np.max(np.abs(v[late, :2] - true_v[late, :2])) < 0.05
    assert res.stats["observer.updates"] == 1


class Stopper(EarthPD):
    """Ends the run through its report after 1 s."""

    def step(self, state, y, t):
        return np.zeros(3), t

    def report(self, state):
        if state is not None and state >= 1.0:
            return StepReport("diverged", f"gave up at t = {state:g} s")
        return StepReport()


def test_a_controller_report_ends_the_run_with_its_status_and_message():
    res = _run(Stopper([0, 0, 0], [0, 0, 0]))
    assert res.status.value == "diverged"
    assert res.message == "gave up at t = 1 s"
    assert res.t[-1] == pytest.approx(1.0)


def test_a_bad_command_shape_is_a_result_not_a_crash():
    class Bad(EarthPD):
        def step(self, state, y, t):
            return np.zeros(2), state

    res = _run(Bad([0, 0, 0], [0, 0, 0]))
    assert res.status.value == "diverged" and "shape" in res.message


def test_the_loop_needs_a_reference_when_the_controller_has_none():
    rec = load("monohull-32m")
    with pytest.raises(ValueError, match="reference"):
        simulate_sampled(EarthPD([0, 0, 0], [0, 0, 0]), rec.plant(), [0, 0, 0], [0, 0, 0])


def test_the_shipped_atan_controller_reports_through_the_protocol():
    sc = load_scenario("realistic-monohull", ["simulation.t_final=5.0"])
    ctrl = sc.sampled.controller
    assert isinstance(ctrl, Controller)
    rep = ctrl.report(ctrl.initial_state())
    assert rep.status == "waiting" and set(rep.signals) == {"eta_used", "theta"}
    assert ctrl.describe()["k2"] == -1.5
    assert math.isclose(ctrl.period, 0.1)
