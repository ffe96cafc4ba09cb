"""The EKF's discretisation since issue 22: one prediction substep per period.

``ExtendedKalmanFilter.n_sub`` (default :func:`~shiptrack.control.observers.ekf_substeps`,
one on every built-in scenario; ten before issue 22) sets the RK4 substeps of the state
and the fourth-order series of the transition matrix ``F``.  Checked here:

* against an independent computation: for the linearisation frozen at the period's
  start (what one substep assumes), ``scipy.linalg.expm`` gives the exact transition
  ``Phi = exp(hA)`` and, by Van Loan's method (Van Loan 1978, "Computing integrals
  involving the matrix exponential"), the exact discrete process noise ``Q_d``; the
  predicted covariance ``F P F^T + h Q`` is compared with ``Phi P Phi^T + Q_d``;
* estimation accuracy on ``realistic-cybership2`` (EKF + PD, 60 s, noise on): the
  estimate's RMS error with one substep is no worse than with ten;
* the compiled kernels (structured products, Cholesky, stack scratch) equal the
  readable ``predict`` and ``correct`` on random states, every pattern of missing
  channels, one and ten substeps, and allocate nothing on the heap per update.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from shiptrack import load_scenario, simulate
from shiptrack.control.observers import (
    EKF_STEP_RATE,
    N_SUB,
    ExtendedKalmanFilter,
    ekf_process_std,
    ekf_substeps,
)


@pytest.fixture(scope="module")
def ekf() -> ExtendedKalmanFilter:
    sc = load_scenario("realistic-cybership2", {"controller.type": "pd",
                                                "observer.type": "ekf"})
    return sc.sampled.observer


def _state(rng: np.random.Generator) -> np.ndarray:
    """A plausible ``[eta, nu, b]`` of CyberShip II in transit and turning."""
    return np.concatenate((rng.normal(0, 1, 2), [rng.uniform(-math.pi, math.pi)],
                           [0.1 + 0.05 * rng.standard_normal(), 0.02 * rng.standard_normal(),
                            0.1 * rng.standard_normal()],
                           0.3 * rng.standard_normal(3)))


def _covariance(rng: np.random.Generator) -> np.ndarray:
    L = np.diag([1e-2, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2, 0.2, 0.2, 0.05]) @ rng.normal(size=(9, 9))
    return L @ L.T + 1e-6 * np.eye(9)


def test_default_substeps_follow_the_stated_rule(ekf):
    v = ekf.vessel  # CyberShip II's nominal model
    rho = float(np.max(np.abs(np.linalg.eigvals(v.M_inv @ v.D))))
    for h in (0.05, 0.1, 0.5, 1.0, 3.0):
        n = ekf_substeps(v, h)
        assert h / n * rho <= EKF_STEP_RATE * (1 + 1e-12)
        assert n == 1 or h / (n - 1) * rho > EKF_STEP_RATE  # the least such n
    assert ekf_substeps(v, 0.1) == 1 and ekf_substeps(v, 1.0) == 3  # rho = 0.509 1/s


def test_n_sub_is_validated(ekf):
    assert ekf.n_sub == 1 and ekf.describe()["n_sub"] == 1
    assert dataclasses.replace(ekf, n_sub=10).describe()["n_sub"] == 10
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="n_sub must be an integer >= 1"):
            dataclasses.replace(ekf, n_sub=bad)


def test_one_substep_matches_van_loan_for_the_frozen_linearisation(ekf):
    """``F P F^T + hQ`` against ``exp(hA) P exp(hA)^T + Q_d`` (Van Loan) with ``A`` at the
    period's start: ``F`` is ``exp(hA)`` to its fifth-order term (``(h ||A||)^5 / 120``)
    and Fossen's ``hQ`` is ``Q_d`` to first order in ``h``."""
    rng = np.random.default_rng(22)
    h = ekf.period
    G = np.zeros((9, 6))
    G[3:, :] = np.eye(6)
    Qc = np.diag(np.concatenate((ekf.process_std**2, ekf.bias_std**2)))
    zero = np.zeros(3)  # the command drops out of A and of the covariance
    for _ in range(20):
        x, P = _state(rng), _covariance(rng)
        A = ekf.jacobian(x)
        Phi = expm(h * A)
        van_loan = expm(h * np.block([[-A, G @ Qc @ G.T], [np.zeros((9, 9)), A.T]]))
        Qd = van_loan[9:, 9:].T @ van_loan[:9, 9:]
        exact = Phi @ P @ Phi.T + Qd
        _, predicted = ekf.predict(x, P, zero)
        scale = np.max(np.abs(exact))
        hA = h * np.linalg.norm(A, 2)
        # the transition: P without noise, to the series' truncation (2 (hA)^5/120 ||P||)
        _, no_noise = dataclasses.replace(ekf, process_std=[1e-300] * 3,
                                          bias_std=[1e-300] * 3).predict(x, P, zero)
        bound_f = 2 * hA**5 / 120 * np.linalg.norm(P, 2) * math.exp(2 * hA)
        assert np.max(np.abs(no_noise - Phi @ P @ Phi.T)) <= bound_f
        # the noise: hQ vs Q_d, first order (h^2 ||A|| ||Qc||)
        bound_q = h * hA * np.max(Qc) * math.exp(2 * hA)
        assert np.max(np.abs(predicted - exact)) <= bound_f + bound_q
        assert np.max(np.abs(predicted - exact)) <= 1e-4 * scale  # measured: 1.0e-5


def _estimation_error(n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    sc = load_scenario("realistic-cybership2", {"controller.type": "pd",
                                                "observer.type": "ekf",
                                                "simulation.t_final": 60.0,
                                                "simulation.engine": "fast"})
    observer = dataclasses.replace(sc.sampled.observer, n_sub=n_sub)
    sc = dataclasses.replace(sc, sampled=dataclasses.replace(sc.sampled, observer=observer))
    run = simulate(sc)
    assert run.success and run.stats["engine"] == "compiled"
    late = run.t >= 10.0
    eta_hat = np.asarray(run.signals["estimate.eta"], dtype=float)[late]
    nu_hat = np.asarray(run.signals["estimate.nu"], dtype=float)[late]
    err = np.column_stack((eta_hat[:, :2] - run.eta[late, :2],
                           np.remainder(eta_hat[:, 2] - run.eta[late, 2] + math.pi,
                                        2 * math.pi) - math.pi,
                           nu_hat - run.nu[late]))
    return err, eta_hat


def test_estimation_accuracy_on_a_realistic_run_is_not_worse():
    """realistic-cybership2, EKF + PD, 60 s (sensor noise, waves, current, wind): RMS of
    the estimate's error over t >= 10 s per state, one substep against ten."""
    err1, eta1 = _estimation_error(1)
    err10, eta10 = _estimation_error(N_SUB)
    rms1 = np.sqrt(np.mean(err1**2, axis=0))
    rms10 = np.sqrt(np.mean(err10**2, axis=0))
    # measured with one substep: 2.165, 4.825 mm, 4.519 mrad, 3.721, 4.345 mm/s,
    # 12.12 mrad/s, at or below ten's in every state (allowed: 0.1 % above)
    assert np.all(rms1 <= rms10 * 1.001), (rms1, rms10)
    # the estimates move by a small part of their own error (measured 0.11 mm, early)
    assert np.max(np.abs(eta1[:, :2] - eta10[:, :2])) <= 0.1 * np.min(rms10[:2])


@pytest.mark.parametrize("n_sub", [1, N_SUB])
def test_compiled_predict_and_correct_equal_the_readable_ones(ekf, n_sub):
    pytest.importorskip("numba")
    from shiptrack.sim.compiled.blocks import ekf as cekf

    est = dataclasses.replace(ekf, n_sub=n_sub, bias_time=[1000.0, 500.0, np.inf])
    par = cekf.pack(est)
    rng = np.random.default_rng(n_sub)
    tau = np.array([0.5, -0.2, 0.1])
    for trial in range(8):
        x, P = _state(rng), _covariance(rng)
        xr, Pr = est.predict(x, P, tau)
        xc, Pc = x.copy(), P.copy()
        cekf.ekf_predict(xc, Pc, tau, est.period, n_sub, par)
        np.testing.assert_allclose(xc, xr, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(Pc, Pr, rtol=0, atol=1e-13 * np.max(np.abs(Pr)))
        have = np.array([bool(trial & 1), bool(trial & 2), bool(trial & 4)])
        y = np.where(have, xr[:3] + 0.01 * rng.standard_normal(3), np.nan)
        xr2, Pr2 = est.correct(xr, Pr, y, have)
        cekf.ekf_correct(xc, Pc, y, have, par)
        np.testing.assert_allclose(xc, xr2, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(Pc, Pr2, rtol=0, atol=1e-12 * np.max(np.abs(Pr2)))
        assert np.array_equal(Pc, Pc.T)


def test_compiled_update_allocates_nothing(ekf):
    """numba's runtime counts its heap allocations: none per compiled EKF update."""
    pytest.importorskip("numba")
    from numba import njit
    from numba.core.runtime import _nrt_python as nrt

    from shiptrack.sim.compiled.blocks import ekf as cekf

    @njit
    def run(state, out_state, y, command, par, out_est, n):
        for i in range(n):
            cekf.update(state, y, command, 0.1 * i, par, out_est, out_state)
            state[:] = out_state

    par = cekf.pack(ekf)
    state = np.zeros(cekf.N_ESTATE)
    args = (np.empty_like(state), np.array([0.1, 0.2, 0.05, np.nan]),
            np.array([0.5, 0.0, 0.1]), par, np.empty(6))
    run(state, *args, 3)  # compiled, started
    was = nrt.memsys_stats_enabled()
    nrt.memsys_enable_stats()
    try:
        counts = []
        for n in (0, 1000):  # the call's own (one per array argument), then per update
            before = nrt.memsys_get_stats_alloc()
            run(state, *args, n)
            counts.append(nrt.memsys_get_stats_alloc() - before)
    finally:
        if not was:
            nrt.memsys_disable_stats()
    assert counts[1] == counts[0] <= 6
    assert np.all(np.isfinite(state[cekf.OS_X:cekf.N_ESTATE]))


def test_the_rule_gives_more_substeps_for_a_slow_computer(ekf):
    est = ExtendedKalmanFilter(ekf.vessel, 1.0, 0.01, 0.01, ekf_process_std(0.01, 0.01, 1.0, 0.5))
    assert est.n_sub == 3
