"""Observers that meet their theory (issue 18, item 3).

* The passive observer (Fossen and Strand 1999): its gains keep both bounds
  ``1/T_b < K3/K4 < K2`` (``K3/K4 < w0 < omega_c = K2`` with the wave filter) and
  make ``H(s) = h_B(s) h_0(s)`` strictly positive real on every built-in vessel,
  with and without the wave filter.  ``H`` is computed here from the error
  dynamics' state-space matrices written out from the paper (not from
  ``passive_loop_polynomials``); the old pole-placement gains are restated to
  show that they broke it.
* The EKF's earth-fixed bias converges to a constant disturbance, against the
  independent expectation ``b = R(psi) tau_d`` (a body-fixed force at a fixed
  heading) or the earth-fixed force itself (a turning ship, the plant integrated
  by ``solve_ivp``).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import shiptrack
from shiptrack.blocks import Measurement
from shiptrack.control import tuning
from shiptrack.control.observers import (
    ExtendedKalmanFilter,
    PassiveGainError,
    PassiveObserver,
    check_passive_gains,
    ekf_process_std,
    passive_gains,
    passive_spr_margin,
)
from shiptrack.io.schema import ScenarioError
from shiptrack.model.dynamics import coriolis, rotation
from shiptrack.world import vessel_library

H = 0.1
T_B = 1000.0
GRID = np.logspace(-4, 3, 20001)
#: Wave frequencies: the class default 0.8 rad/s, Tp = 6 s (realistic-monohull), 7 s
#: (the schema default), 0.72 s (realistic-cybership2, model scale).
WAVE_FREQUENCIES = (0.8, 2 * np.pi / 6.0, 2 * np.pi / 7.0, 2 * np.pi / 0.72)


def _vessel_and_bandwidth(name):
    record = vessel_library.load(name)
    vessel = record.vessel()
    limit = None if record.actuators is None else record.actuators.limit
    return vessel, tuning.observer_bandwidth(tuning.default_bandwidth(vessel, limit))


def _error_matrices(i, K1, K2, K3, K4, T_b, wave):
    """``(A, B, C)`` of one axis of the error dynamics, from input ``R nu~`` to ``z~``.

    States ``[xi1~, xi2~, eta~, b~]`` (the wave states only with the wave filter):
    ``xi1~' = xi2~ - K1a y~``, ``xi2~' = -w0^2 xi1~ - 2 lam w0 xi2~ - K1b y~``,
    ``eta~' = R nu~ - K2 y~``, ``b~' = -b~/T_b - K3 y~``, ``y~ = eta~ + xi2~``,
    ``z~ = K4 y~ - b~`` (Fossen and Strand 1999, sec. 3).
    """
    if wave is None:
        cy = np.array([1.0, 0.0])  # y~ = eta~
        A = np.array([[-K2[i], 0.0], [-K3[i], -1.0 / T_b]])
        B = np.array([1.0, 0.0])
        C = np.array([K4[i], -1.0])
        return A, B, C, cy
    w0, lam = wave
    cy = np.array([0.0, 1.0, 1.0, 0.0])
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, 0], A[1, 1] = -w0**2, -2 * lam * w0
    A[3, 3] = -1.0 / T_b
    A -= np.outer([K1[0, i], K1[1, i], K2[i], K3[i]], cy)
    B = np.array([0.0, 0.0, 1.0, 0.0])
    C = K4[i] * cy - np.array([0.0, 0.0, 0.0, 1.0])
    return A, B, C, cy


def _response(A, B, C, w):
    """``C (jw I - A)^-1 B`` at each frequency ``w``."""
    n = A.shape[0]
    sI_A = 1j * np.asarray(w, dtype=float)[:, None, None] * np.eye(n) - A
    return np.linalg.solve(sI_A, np.broadcast_to(B, (len(w), n))[..., None])[..., 0] @ C


def _spr(obs):
    """Per axis ``(min Re H(jw) on GRID, w^2 Re H(jw) at 1e7 rad/s, the closed loop's
    largest real part)``; the closed loop adds ``m nu~' = -d nu~ - z~``."""
    wave = (obs.wave_frequency, obs.wave_damping) if obs.wave_filter else None
    m, d = np.diag(obs.vessel.M), np.diag(obs.vessel.D)
    out = []
    for i in range(3):
        A, B, C, _ = _error_matrices(i, obs.K1, obs.K2, obs.K3, obs.K4, obs.T_b[i], wave)
        n = A.shape[0]

        re = _response(A, B, C, GRID).real
        tail = 1e14 * _response(A, B, C, [1e7])[0].real
        Acl = np.zeros((n + 1, n + 1))
        Acl[:n, :n], Acl[:n, n] = A, B
        Acl[n, :n], Acl[n, n] = -C / m[i], -d[i] / m[i]
        out.append((re.min(), tail, np.linalg.eigvals(Acl).real.max()))
    return out


def _old_pole_placement(vessel, omega, zeta=1.0, T_b=T_B):
    """The gains before issue 18: the triple pole at ``omega``, nothing else."""
    m, d = np.diag(vessel.M), np.diag(vessel.D)
    c, delta = 1.0 / T_b, d / m
    w = np.broadcast_to(np.asarray(omega, dtype=float), (3,))
    p2, p1, p0 = (2 * zeta + 1) * w, (2 * zeta + 1) * w**2, w**3
    K2 = p2 - c - delta
    K4 = m * (p1 - K2 * c - K2 * delta - c * delta)
    K3 = m * (p0 - K2 * c * delta) - K4 * c
    return {"K2": K2, "K3": K3, "K4": K4}


@pytest.mark.parametrize("name", vessel_library.available())
@pytest.mark.parametrize("w0", (None, *WAVE_FREQUENCIES))
def test_passive_gains_are_strictly_positive_real_on_every_vessel(name, w0):
    vessel, omega = _vessel_and_bandwidth(name)
    obs = PassiveObserver(vessel, H, omega, T_b=T_B, wave_filter=w0 is not None,
                          wave_frequency=0.8 if w0 is None else w0)
    ratio = obs.K3 / obs.K4
    assert np.all(1 / T_B < ratio)
    if w0 is None:
        assert np.all(ratio < obs.K2)
    else:
        assert np.all(ratio < w0) and np.all(w0 < obs.K2)
    for axis, (low, tail, pole) in enumerate(_spr(obs)):
        assert low > 0 and tail > 0, (axis, low, tail)
        assert pole < 0, (axis, pole)  # passivity theorem: the error converges


def test_spr_margin_without_the_wave_filter_is_the_closed_form():
    """``Re H(jw)`` for ``H = K4 (s + c + rho) / ((s + c)(s + K2))``, ``rho = K3/K4``,
    ``c = 1/T_b``: ``K4 ((c + rho) c K2 + w^2 (K2 - rho)) / ((c^2 + w^2)(K2^2 + w^2))``,
    so SPR exactly when ``rho < K2``; and ``lim w^2 Re H / K4 = K2 - rho``."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        K2, rho, K4, T_b = rng.uniform(0.1, 5), rng.uniform(0.01, 6), 10 ** rng.uniform(0, 7), 500
        c = 1 / T_b
        w = GRID
        re = ((c + rho) * c * K2 + w**2 * (K2 - rho)) / ((c**2 + w**2) * (K2**2 + w**2))
        low, tail = passive_spr_margin(K2, rho * K4, K4, T_b, grid=GRID)
        assert low == pytest.approx(re.min(), rel=1e-9, abs=1e-15)
        assert tail == pytest.approx(K2 - rho, rel=1e-12)
        assert (low > 0) == (rho < K2) or abs(rho - K2) < 1e-3


def test_old_pole_placement_broke_spr_with_the_wave_filter():
    """Measured in issue 18: min Re H(jw) between -1e6 and -4e6 on monohull-32m at
    Tp = 6 s, and CyberShip II unstable (+0.0037) at the default w0 = 0.8 rad/s."""
    vessel, omega = _vessel_and_bandwidth("monohull-32m")
    old = _old_pole_placement(vessel, omega)
    w0 = 2 * np.pi / 6.0
    with pytest.raises(PassiveGainError, match="strict positive realness|K3/K4 < w0"):
        PassiveObserver(vessel, H, omega, T_b=T_B, wave_filter=True, wave_frequency=w0,
                        gains=old)
    bare = PassiveObserver(vessel, H, omega, T_b=T_B)  # no wave filter: old gains are fine
    fake = PassiveObserver(vessel, H, omega, T_b=T_B, wave_filter=True, wave_frequency=w0)
    object.__setattr__(fake, "K2", old["K2"])  # bypass the check to measure the old design
    object.__setattr__(fake, "K3", old["K3"])
    object.__setattr__(fake, "K4", old["K4"])
    lows = [low for low, _, _ in _spr(fake)]
    assert all(-5e6 < low < -1e5 for low in lows), lows
    assert np.allclose(bare.K2, old["K2"]) and np.allclose(bare.K4, old["K4"])

    cs2, omega = _vessel_and_bandwidth("cybership2")
    old = _old_pole_placement(cs2, omega)
    fake = PassiveObserver(cs2, H, omega, T_b=T_B, wave_filter=True, wave_frequency=0.8)
    new_poles = [pole for _, _, pole in _spr(fake)]
    for key, value in old.items():
        object.__setattr__(fake, key, value)
    old_poles = [pole for _, _, pole in _spr(fake)]
    assert old_poles[0] == pytest.approx(0.0037, abs=2e-4)  # unstable
    assert max(new_poles) < -0.04


@pytest.mark.parametrize("omega", [0.30, 0.35])
def test_both_ratio_bounds_without_the_wave_filter(omega):
    """Sway on monohull-32m: the placement alone gives K3/K4 above K2 (accepted before)."""
    vessel = vessel_library.load("monohull-32m").vessel()
    old = _old_pole_placement(vessel, omega)
    assert old["K3"][1] / old["K4"][1] > old["K2"][1]
    with pytest.raises(PassiveGainError, match=r"K3 on the sway axis breaks K3/K4 < K2"):
        check_passive_gains(old["K2"], old["K3"], old["K4"], T_B)
    g = passive_gains(vessel, omega, T_b=T_B)
    ratio = g["K3"] / g["K4"]
    assert np.all(1 / T_B < ratio) and np.all(ratio <= g["K2"] / 2 * (1 + 1e-12))
    obs = PassiveObserver(vessel, H, omega, T_b=T_B)
    assert all(low > 0 and pole < 0 for low, _, pole in _spr(obs))
    with pytest.raises(PassiveGainError, match="too low") as err:
        passive_gains(vessel, 1e-4)
    assert err.value.key == "omega"


def test_gains_that_break_a_condition_are_refused_naming_the_gain():
    vessel, omega = _vessel_and_bandwidth("monohull-32m")
    good = passive_gains(vessel, omega, T_b=T_B)
    cases = [
        ({**good, "K3": good["K4"] * 1e-4}, {}, "K3", "1/T_b < K3/K4"),
        ({**good, "K3": good["K4"] * good["K2"] * 1.5}, {}, "K3", "K3/K4 < K2"),
        ({**good, "K4": -good["K4"]}, {}, "K4", "K4 > 0"),
        ({**good, "K2": np.full(3, 0.5)}, {"wave_filter": True, "wave_frequency": 1.0},
         "K3", "K3/K4 < w0"),
        ({**good, "K3": good["K4"] * 0.1, "K2": np.full(3, 0.9)},
         {"wave_filter": True, "wave_frequency": 1.0}, "K2", "w0 < omega_c"),
        # the orderings hold, SPR does not: the notch's lag below w0 is not bought back
        ({**good, "K3": good["K4"] * 0.6, "K2": np.full(3, 1.5)},
         {"wave_filter": True, "wave_frequency": 1.0}, "K3", "strict positive realness"),
    ]
    for gains, extra, key, condition in cases:
        with pytest.raises(PassiveGainError, match=condition) as err:
            PassiveObserver(vessel, H, omega, T_b=T_B, gains=gains, **extra)
        assert err.value.key == key and condition in err.value.condition
    with pytest.raises(ValueError, match="K2, K3, K4"):
        PassiveObserver(vessel, H, omega, gains={"K2": 1.0})


def test_the_scenario_refuses_an_observer_bandwidth_that_breaks_the_conditions():
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario("realistic-monohull", {
            "controller.type": "pd", "observer.type": "passive",
            "observer.wave_filter": True, "observer.bandwidth": [1e-4, 1e-4, 1e-4]})
    assert err.value.where == "observer.bandwidth"
    assert "K3/K4 > 1/T_b" in err.value.problem and "wave_filter" in err.value.problem


# -- the EKF's bias ---------------------------------------------------------------------------

OCR = vessel_library.load("monohull-32m-ocr").vessel()


def _ekf(bias_time=np.inf):  # the default bias model, the random walk
    return ExtendedKalmanFilter(OCR, H, 0.01, 0.001, ekf_process_std(0.01, 0.001, H, 1.0),
                                bias_time=bias_time)


@pytest.mark.parametrize("bias_time, rel", [(np.inf, 1e-4), (T_B, 0.15)])
def test_ekf_bias_is_a_body_disturbance_rotated_to_the_earth_frame(bias_time, rel):
    """At rest at psi0 with the command ``-tau_d`` cancelling a body-fixed ``tau_d``:
    ``M nu' = tau + R^T b = 0`` needs ``b = R(psi0) tau_d``.  A Gauss-Markov bias
    (``T_b = 1000 s``) keeps a small steady offset, the random walk none."""
    psi0, tau_d = 0.7, np.array([8e3, -5e3, 2e5])
    obs = _ekf(bias_time)
    y = Measurement(np.array([3.0, -2.0]), psi0)
    state = obs.initial_state()
    for k in range(6000):
        _, state = obs.update(state, y, -tau_d, k * H)
    want = rotation(psi0) @ tau_d
    if np.isinf(bias_time):
        assert np.allclose(state.x[6:], want, rtol=rel, atol=0)
    else:  # the Markov model's steady offset (why the default is the random walk)
        assert np.linalg.norm(state.x[6:8] - want[:2]) < rel * np.linalg.norm(want[:2])
    if np.isinf(bias_time):
        assert np.allclose(state.x[3:6], 0.0, atol=1e-6)


def test_ekf_and_passive_biases_converge_to_an_earth_fixed_force_on_a_turning_ship():
    F = np.array([6e3, -4e3, 1.5e5])  # earth-fixed N, N, N m
    tau = np.array([3e4, 0.0, 4e5])  # the ship moves ahead and turns
    M, Minv, D = OCR.M, OCR.M_inv, OCR.D

    def plant(_, s):
        R = rotation(s[2])
        nu = s[3:]
        return np.concatenate((R @ nu, Minv @ (tau - coriolis(M, nu) @ nu - D @ nu + R.T @ F)))

    t = np.arange(0.0, 300.0 + 1e-9, H)
    sol = solve_ivp(plant, (0, t[-1]), np.zeros(6), t_eval=t, rtol=1e-11, atol=1e-11,
                    method="DOP853")
    assert np.ptp(sol.y[2]) > 2 * np.pi  # it turns: a body-fixed bias could not fit
    ekf = _ekf()
    passive = PassiveObserver(OCR, H, [1.0, 0.5, 0.5], T_b=T_B)
    es, ps = ekf.initial_state(), passive.initial_state()
    for k, tk in enumerate(t):
        y = Measurement(sol.y[:2, k], sol.y[2, k])
        est, es = ekf.update(es, y, tau, tk)
        _, ps = passive.update(ps, y, tau, tk)
    assert np.allclose(es.x[6:], F, rtol=1e-4)
    assert np.allclose(est.nu, sol.y[3:, -1], atol=1e-6)
    assert np.allclose(ps.x[9:12], F, rtol=0.02)  # Markov T_b = 1000 s: a small offset


def test_ekf_surge_velocity_error_with_current_and_wind():
    """Issue 18: ideal sensors, realistic-monohull's 0.5 m/s current and 10 m/s wind, PD at
    [0.3, 0.3, 0.2] rad/s: the EKF without bias kept 0.083 m/s of surge velocity error
    (the passive observer 0.0007 m/s); with the bias states 0.0012 m/s
    (``scripts/measure_observer_bias.py``)."""
    sc = shiptrack.load_scenario("realistic-monohull", {
        "controller.type": "pd", "observer.type": "ekf", "gnss.noise_std": 0.0,
        "compass.noise_std": 0.0, "waves.hs": 0.0, "simulation.t_final": 100.0,
        "simulation.engine": "reference", "controller.bandwidth": [0.3, 0.3, 0.2]})
    r = shiptrack.simulate(sc)
    assert r.success, r.message
    late = r.t >= 60.0
    err = r.signals["estimate.nu"][late, 0] - r.nu[late, 0]
    assert np.sqrt(np.mean(err**2)) < 0.005


def test_scenario_gains_are_used_and_refused_naming_their_key():
    # Without the wave filter (on by default in waves: tests/test_observer_rule.py).
    base = {"controller.type": "pd", "observer.type": "passive", "observer.wave_filter": False}
    sc = shiptrack.load_scenario("realistic-monohull", base)
    rule = sc.sampled.observer
    mine = shiptrack.load_scenario("realistic-monohull", {
        **base, "observer.k2": [0.0, 3.0, 0.0]}).sampled.observer
    assert mine.K2[1] == 3.0 and mine.K2[0] == rule.K2[0] and np.array_equal(mine.K3, rule.K3)
    # sway K3/K4 above the rule's K2: refused, naming observer.k3 and the condition
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario("realistic-monohull", {
            **base, "observer.k3": [0.0, 1.5 * rule.K2[1] * rule.K4[1], 0.0]})
    assert err.value.where == "observer.k3" and "K3/K4 < K2" in err.value.problem
    # with the wave filter (Tp = 6 s, w0 = 1.05 rad/s) a cut-off below the waves is refused
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario("realistic-monohull", {
            **base, "observer.wave_filter": True, "observer.k2": 1.0})
    assert err.value.where == "observer.k2" and "w0 < omega_c" in err.value.problem
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario("realistic-monohull", {
            "controller.type": "pd", "observer.type": "ekf", "observer.k4": 1.0})
    assert err.value.where == "observer.k4"


def test_ekf_bias_noise_rule_gives_the_stated_bias_bandwidth():
    """Steady-state discrete KF on ``m x''' = w_b`` (bias noise only): error poles of radius
    ``EKF_BIAS_RATIO * omega`` in the third-order Butterworth pattern."""
    import scipy.linalg

    from shiptrack.control.observers import EKF_BIAS_RATIO, ekf_bias_std

    sigma, omega, h = 0.05, 0.4, 0.01
    m = OCR.M[0, 0]
    qb = ekf_bias_std(OCR, sigma, sigma, h, omega)[0] ** 2
    F = scipy.linalg.expm(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / m], [0.0, 0.0, 0.0]]) * h)
    Q = np.diag([0.0, 0.0, qb * h])
    Hm = np.array([[1.0, 0.0, 0.0]])
    P = scipy.linalg.solve_discrete_are(F.T, Hm.T, Q, np.array([[sigma**2]]))
    K = P @ Hm.T @ np.linalg.inv(Hm @ P @ Hm.T + sigma**2)
    poles = np.log(np.linalg.eigvals((np.eye(3) - K @ Hm) @ F).astype(complex)) / h
    assert np.abs(poles) == pytest.approx([EKF_BIAS_RATIO * omega] * 3, rel=0.05)
    assert sorted(-poles.real / np.abs(poles)) == pytest.approx([0.5, 0.5, 1.0], abs=0.05)
