"""Stacked evaluation: every model and control-law function on (n, 3) samples equals
the same function called sample by sample, and the vectorised complex-step
Jacobian equals the column-by-column one and a central finite difference."""

from __future__ import annotations

import numpy as np
import pytest

from shiptrack import load_scenario
from shiptrack.control import control_law as law
from shiptrack.model import dynamics as m
from shiptrack.sim.continuous import _ClosedLoop, complex_step_jacobian

rng = np.random.default_rng(7)
N = 6
M = np.array([[2.0e5, 1.0e3, -4.0e3], [1.0e3, 3.0e5, 2.0e4], [-4.0e3, 2.0e4, 8.0e7]])
D = np.array([[4.0e3, 0.0, 0.0], [0.0, 6.0e3, 9.0e2], [0.0, 7.0e2, 1.0e6]])
PSI = rng.uniform(-4, 4, N)
NU = rng.normal(size=(N, 3))
E = rng.normal(size=(N, 3))
THETA = rng.uniform(-1.2, 1.2, (N, 3))
VD = rng.normal(size=(N, 3))
AD = rng.normal(size=(N, 3))


def _each(fun, *stacked):
    return np.array([fun(*(a[i] for a in stacked)) for i in range(N)])


@pytest.mark.parametrize("fun", [m.rotation, lambda p: m.mass_earth(M, p),
                                 lambda p: m.mass_earth_derivative(M, p),
                                 lambda p: m.damping_earth(D, p)])
def test_matrix_functions_of_psi(fun):
    np.testing.assert_allclose(fun(PSI), _each(fun, PSI), rtol=1e-14, atol=0)


def test_coriolis_and_body_acceleration():
    np.testing.assert_allclose(m.coriolis(M, NU), _each(lambda v: m.coriolis(M, v), NU))
    tau = rng.normal(size=(N, 3)) * 1e5
    got = m.body_acceleration(M, D, NU, tau)
    np.testing.assert_allclose(got, _each(lambda v, t: m.body_acceleration(M, D, v, t), NU, tau),
                               rtol=1e-12)
    # and against an independent solve of eq (1)
    for i in range(N):
        rhs = tau[i] - m.coriolis(M, NU[i]) @ NU[i] - D @ NU[i]
        np.testing.assert_allclose(M @ got[i], rhs, rtol=1e-10, atol=1e-6)


def test_christoffel_coriolis():
    got = m.coriolis_earth_christoffel(M, PSI, VD)
    np.testing.assert_allclose(
        got, _each(lambda p, a: m.coriolis_earth_christoffel(M, p, a), PSI, VD), rtol=1e-13)


def test_control_law_error_and_lyapunov():
    tau = law.control_law(M, D, PSI, E, THETA, -3e6, VD, AD)
    each = _each(lambda p, e, th, v, a: law.control_law(M, D, p, e, th, -3e6, v, a),
                 PSI, E, THETA, VD, AD)
    np.testing.assert_allclose(tau, each, rtol=1e-12)
    eta = rng.normal(size=(N, 3)) * 5
    np.testing.assert_array_equal(law.tracking_error(eta, E),
                                  _each(law.tracking_error, eta, E))
    M_eta = m.mass_earth(M, PSI)
    V = law.lyapunov(M_eta, VD, E, THETA)
    assert V.shape == (N,)
    np.testing.assert_allclose(V, _each(law.lyapunov, M_eta, VD, E, THETA), rtol=1e-13)
    assert isinstance(law.lyapunov(M_eta[0], VD[0], E[0], THETA[0]), float)


@pytest.mark.parametrize("form", ["theta", "xi"])
def test_vectorised_complex_step_jacobian(form):
    sc = load_scenario("paper-fig1", {"controller.k2": -10.0})
    loop = _ClosedLoop(sc, form)
    y = np.concatenate((rng.normal(size=3), rng.normal(size=3), rng.uniform(-0.5, 0.5, 3)))
    J_vec = complex_step_jacobian(loop.rhs, 1.3, y, vectorized=True)
    J_col = complex_step_jacobian(loop.rhs, 1.3, y)
    np.testing.assert_allclose(J_vec, J_col, rtol=1e-13, atol=1e-13)
    h = 1e-6
    J_fd = np.column_stack([(loop.rhs(1.3, y + h * ej) - loop.rhs(1.3, y - h * ej)) / (2 * h)
                            for ej in np.eye(9)])
    np.testing.assert_allclose(J_vec, J_fd, rtol=1e-5, atol=1e-5)
    rows = np.array([y, y * 0.5, -y])
    np.testing.assert_allclose(loop.rhs(1.3, rows), [loop.rhs(1.3, r) for r in rows],
                               rtol=1e-14)
