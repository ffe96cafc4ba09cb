"""The tuning rule (issue 10): each law's linearised poles are where the rule says,
the default bandwidth is recomputed independently per built-in vessel, and the
numbers in docs/baselines.md are the code's."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from shiptrack.control import tuning
from shiptrack.control.baselines import Backstepping, PDFeedForward, PIDFeedForward
from shiptrack.control.controller import AtanTracking
from shiptrack.model.dynamics import body_acceleration, rotation
from shiptrack.world import vessel_library
from shiptrack.world.reference import Line

DOC = Path(__file__).resolve().parents[1] / "docs" / "baselines.md"
VESSELS = vessel_library.available()
#: The vessels with a per-axis thruster model (an underactuated layout, the Otter's, has none).
THRUSTED = [n for n in VESSELS if vessel_library.load(n).actuators is not None]
AT_REST = Line(start=[0.0, 0.0, 0.0], velocity=[0.0, 0.0, 0.0])


def _jacobian(fun, y, eps=1e-6):
    J = np.empty((y.size, y.size))
    for j in range(y.size):
        dy = np.zeros(y.size)
        dy[j] = eps
        J[:, j] = (fun(y + dy) - fun(y - dy)) / (2 * eps)
    return J


def _closed_loop_jacobian(vessel, law):
    """Jacobian of [eta, nu]' of the exact-model loop about the reference at rest."""
    def f(y):
        tau = law.command(0.0, y[:3], y[3:], np.zeros(0))
        nu_dot = body_acceleration(vessel.M, vessel.D, y[3:], tau)
        return np.concatenate((rotation(y[2]) @ y[3:], nu_dot))
    return _jacobian(f, np.zeros(6))


def _per_axis_poly(J, i):
    return np.poly(J[np.ix_([i, i + 3], [i, i + 3])])


@pytest.mark.parametrize("zeta", [0.7, 1.0])
def test_pd_rule_puts_the_linearised_poles_at_the_bandwidth(zeta):
    vessel = vessel_library.load("monohull-32m-ocr").vessel()
    w = np.array([0.8, 0.3, 0.5])
    J = _closed_loop_jacobian(vessel, PDFeedForward(vessel, AT_REST, **tuning.pd_gains(w, zeta)))
    for i in range(3):
        assert np.allclose(_per_axis_poly(J, i), [1, 2 * zeta * w[i], w[i] ** 2], rtol=1e-6)


def test_pid_rule_is_a_triple_root_at_zeta_one():
    g = tuning.pid_gains([0.5, 1.0, 2.0])
    for i, w in enumerate([0.5, 1.0, 2.0]):
        assert np.allclose(np.roots([1, g["kd"][i], g["kp"][i], g["ki"][i]]), -w, atol=1e-4 * w)


@pytest.mark.parametrize("zeta", [0.7, 1.0])
@pytest.mark.parametrize("name", THRUSTED)
def test_backstepping_rule_puts_the_linearised_poles_at_the_bandwidth(name, zeta):
    record = vessel_library.load(name)
    vessel = record.vessel()
    w = tuning.default_bandwidth(vessel, record.actuators.limit)
    gains = tuning.backstepping_gains(vessel, w, zeta)
    if name in ("cybership2", "cybership2-layout") and zeta < 1:
        # Less damping than CyberShip II's coupled D allows: refused, not run unstable
        # (cybership2-layout is the same hull with its thruster layout).
        with pytest.raises(ValueError, match="D \\+ Kd"):
            Backstepping(vessel, AT_REST, **gains)
        return
    J = _closed_loop_jacobian(vessel, Backstepping(vessel, AT_REST, **gains))
    if vessel.is_diagonal:
        for i in range(3):
            assert np.allclose(_per_axis_poly(J, i), [1, 2 * zeta * w[i], w[i] ** 2], rtol=1e-6)
    else:  # coupled sway-yaw: the rule uses the diagonal; the poles move, but stay stable
        got = np.linalg.eigvals(J)
        assert np.all(got.real < 0)
        # the product of the poles' magnitudes (det J) within 30 % of the placed one
        assert np.prod(np.abs(got)) == pytest.approx(np.prod(w**2), rel=0.3)


@pytest.mark.parametrize("name", VESSELS)
def test_atan_linearisation_is_the_closed_loop_jacobian(name):
    """tuning.atan_linearisation against the readable continuous loop's own right-hand side."""
    from shiptrack.sim.continuous import SimulationOptions, _ClosedLoop

    vessel = vessel_library.load(name).vessel()
    k2 = -7.0
    problem = type("P", (), {"vessel": vessel, "controller": AtanTracking(vessel, k2, "full-state"),
                             "reference": AT_REST, "options": SimulationOptions()})()
    loop = _ClosedLoop(problem, "theta")
    J = _jacobian(lambda y: loop.rhs(0.0, y), np.zeros(9))
    want = np.sort_complex(np.concatenate([np.linalg.eigvals(A) for A in
                                           tuning.atan_linearisation(vessel, k2)]))
    got = np.sort_complex(np.linalg.eigvals(J))
    if vessel.is_diagonal:
        assert np.allclose(got, want, rtol=1e-5, atol=1e-6)
    else:
        assert np.all(got.real < 0)


@pytest.mark.parametrize("name", VESSELS)
def test_atan_k2_for_bandwidth_reaches_the_target(name):
    vessel = vessel_library.load(name).vessel()
    for target in (0.7, 0.9):
        k2 = tuning.atan_k2_for_bandwidth(vessel, target)
        rates = tuning.atan_decay_rates(vessel, k2)
        if k2 == tuning.ATAN_K2_RANGE[0]:
            assert rates.min() >= target
        else:
            assert rates.min() == pytest.approx(target, rel=1e-6)
            assert tuning.atan_decay_rates(vessel, k2 * 0.99).min() < target
    # The ceiling: no k2 gets the slowest pole much past 1 rad/s.
    k2 = tuning.atan_k2_for_bandwidth(vessel, 5.0)
    assert 0.99 < tuning.atan_decay_rates(vessel, k2).min() < 2.0


def _law(kind, vessel, w, zeta=1.0):
    if kind == "pd":
        return PDFeedForward(vessel, AT_REST, **tuning.pd_gains(w, zeta))
    if kind == "pid":
        return PIDFeedForward(vessel, AT_REST, **tuning.pid_gains(w, zeta))
    return Backstepping(vessel, AT_REST, **tuning.backstepping_gains(vessel, w, zeta))


@pytest.mark.parametrize("kind", tuning.BANDWIDTH_LAWS)
@pytest.mark.parametrize("name", THRUSTED)
def test_force_budget_holds_for_each_laws_own_command(name, kind):
    """At the rule's bandwidth each law's own command (the real law, not the rule's
    formula) for the stated pose step and velocity error from rest stays within
    LIMIT_FRACTION of every limit, and the pose step meets it exactly where the force
    budget is the cap that binds (bisection on the law's command)."""
    record = vessel_library.load(name)
    vessel, limit = record.vessel(), np.asarray(record.actuators.limit)
    w = tuning.default_bandwidth(vessel, limit, law=kind)
    caps = tuning.bandwidth_caps(vessel, limit, law=kind)
    law = _law(kind, vessel, w)
    z = np.zeros(law.n_z)
    for j in range(3):
        step = np.zeros(3)
        step[j] = tuning.STEP[j]
        vel = np.zeros(3)
        vel[j] = tuning.VELOCITY_STEP[j]
        pose = np.abs(law.command(0.0, step, np.zeros(3), z)) / limit
        speed = np.abs(law.command(0.0, np.zeros(3), vel, z)) / limit
        assert pose.max() <= tuning.LIMIT_FRACTION * (1 + 1e-9)
        assert speed.max() <= tuning.LIMIT_FRACTION * (1 + 1e-9)
        if caps["force"][j] == w[j] and kind != "backstepping":
            def peak(x, j=j, step=step):
                wj = w.copy()
                wj[j] = x
                return np.max(np.abs(_law(kind, vessel, wj).command(0.0, step, np.zeros(3),
                                                                   z)) / limit)
            lo, hi = 1e-6, tuning.BANDWIDTH_CAP
            for _ in range(60):
                mid = math.sqrt(lo * hi)
                lo, hi = (mid, hi) if peak(mid) <= tuning.LIMIT_FRACTION else (lo, mid)
            assert w[j] == pytest.approx(lo, rel=1e-9)
    assert np.all(tuning.default_bandwidth(vessel, None, law=kind) == 1.0)


def _crossover(kind, zeta=1.0):
    """Gain crossover and phase margin of the law's loop on the double integrator (w = 1),
    by root finding on |L(j x)| = 1 (independent of tuning.crossover_ratio)."""
    from scipy.optimize import brentq

    g = tuning.pid_gains(1.0, zeta) if kind == "pid" else dict(tuning.pd_gains(1.0, zeta),
                                                              ki=np.zeros(3))
    kp, kd, ki = g["kp"][0], g["kd"][0], g["ki"][0]

    def L(x):
        s = 1j * x
        return (kd * s**2 + kp * s + ki) / s**3
    x = brentq(lambda x: abs(L(x)) - 1.0, 1e-3, 1e3, xtol=1e-14)
    return x, math.pi + np.angle(L(x))


@pytest.mark.parametrize("zeta", [0.7, 1.0])
@pytest.mark.parametrize("kind", ["pd", "pid"])
def test_crossover_and_phase_margin_of_the_rule(kind, zeta):
    x, pm = _crossover(kind, zeta)
    assert tuning.crossover_ratio(kind, zeta) == pytest.approx(x, rel=1e-9)
    assert tuning.nominal_phase_margin(kind, zeta) == pytest.approx(pm, rel=1e-9)
    assert tuning.crossover_ratio("backstepping", zeta) == tuning.crossover_ratio("pd", zeta)
    if zeta == 1.0:  # the numbers the docstrings state
        assert math.degrees(pm) == pytest.approx(76.35 if kind == "pd" else 71.25, abs=0.01)
    # with both phase budgets spent, at least 40 degrees are left at zeta = 1 (35 at 0.7)
    left = math.degrees(pm - tuning.LAG_PHASE - tuning.DELAY_PHASE)
    assert left > (40.0 if zeta == 1.0 else 35.0)


@pytest.mark.parametrize("kind", ["pd", "pid"])
def test_lag_sample_and_rate_caps_spend_their_stated_budgets(kind):
    """Where the lag cap binds, atan(omega_c T) is LAG_PHASE; where the sample cap binds,
    omega_c h is DELAY_PHASE; at the rate cap the step command, as a sinusoid at the
    crossover, slews at the rate limit (omega_c times the law's own command)."""
    record = vessel_library.load("monohull-32m")
    vessel, act = record.vessel(), record.actuators
    x, _ = _crossover(kind)
    T, h = 0.7, 0.05
    caps = tuning.bandwidth_caps(vessel, act.limit, law=kind, rate_limit=act.rate_limit,
                                 time_constant=[T, T, T], period=h)
    assert np.allclose(np.arctan(x * caps["lag"] * T), tuning.LAG_PHASE, rtol=1e-9)
    assert np.allclose(x * caps["sample"] * h, tuning.DELAY_PHASE, rtol=1e-9)
    # omega_s / k_s with the stated k_s (PID 110, PD 74)
    k_s = 2 * math.pi / h / caps["sample"][0]
    assert k_s == pytest.approx(110.0 if kind == "pid" else 74.1, rel=2e-3)
    assert 1 / (caps["lag"][0] * T) == pytest.approx(8.39 if kind == "pid" else 5.65, rel=2e-3)
    w = caps["rate"]
    law = _law(kind, vessel, w)
    slew = []
    for j in range(3):
        step = np.zeros(3)
        step[j] = tuning.STEP[j]
        vel = np.zeros(3)
        vel[j] = tuning.VELOCITY_STEP[j]
        for y in ((step, np.zeros(3)), (np.zeros(3), vel)):
            slew.append(x * w[j] * np.abs(law.command(0.0, *y, np.zeros(law.n_z))))
    slew = np.array(slew)  # rows: axis j, pose / velocity; columns: thruster i
    assert np.all(slew <= np.asarray(act.rate_limit) * (1 + 1e-9) + 1e-6 * np.max(slew))
    # tight on every axis (diagonal M): the binding one of the two reaches the limit
    for j in range(3):
        assert slew[2 * j:2 * j + 2, j].max() == pytest.approx(act.rate_limit[j], rel=0.25)


def test_bad_inputs_of_the_rule_are_refused():
    vessel = vessel_library.load("monohull-32m").vessel()
    with pytest.raises(ValueError, match="law must be one of"):
        tuning.default_bandwidth(vessel, None, law="lqr")
    with pytest.raises(ValueError, match="time_constant"):
        tuning.default_bandwidth(vessel, None, time_constant=[-1, 0, 0])
    with pytest.raises(ValueError, match="period"):
        tuning.default_bandwidth(vessel, None, period=0.0)
    with pytest.raises(ValueError, match="rate_limit"):
        tuning.default_bandwidth(vessel, None, rate_limit=[0, 1, 1])


def test_observer_bandwidth_is_five_times_the_controllers():
    assert np.allclose(tuning.observer_bandwidth([0.1, 0.2, 1.0]), [0.5, 1.0, 5.0])


def test_docs_hold_the_generated_defaults_table():
    text = DOC.read_text()
    assert tuning.defaults_markdown() in text, (
        "regenerate the table: shiptrack.control.tuning.defaults_markdown()")
    for number in (f"{tuning.OBSERVER_FACTOR:g}", f"{tuning.LIMIT_FRACTION:g}",
                   f"{tuning.BACKSTEPPING_LAMBDA_RATIO:g}"):
        assert number in text
