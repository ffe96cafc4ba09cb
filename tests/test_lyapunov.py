"""Lyapunov function (13), its derivative (14) with control law (16), and appendix A.

The closed-loop vector field is assembled here from the plant (eq 1, physical Coriolis,
``shiptrack.model.dynamics``), the control law (16) (``control_law.control_law``) and the
full-state filter (12) written in ``theta = Atan(f)`` form by hand
(``theta' = cos^2(theta) (Atan e - theta) + k2 s``).  ``V'`` is then differentiated
numerically along that field and compared with the closed-form
``control_law.lyapunov_rate`` (NOTES, "Controller (eqs 10-22)").
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from shiptrack.control import control_law as law
from shiptrack.control.controller import AtanTracking
from shiptrack.io.scenario import Scenario
from shiptrack.model import dynamics as model
from shiptrack.model.vessel import monohull_32m, monohull_32m_ocr
from shiptrack.sim.continuous import SimulationOptions, simulate_reference
from shiptrack.world.disturbance import RandomHeldForce
from shiptrack.world.reference import paper_reference

REF = paper_reference()
VESSELS = {"monohull-32m": monohull_32m(), "monohull-32m-ocr": monohull_32m_ocr()}


def _closed_loop(vessel, k2: float, tau_w_body):
    """Closed-loop field ``x' = F(t, x)``, ``x = [eta, nu, theta]``, and ``V(t, x)``."""
    M, D = vessel.M, vessel.D
    tau_w_body = np.asarray(tau_w_body, dtype=float)

    def parts(t, x):
        eta, nu, th = x[:3], x[3:6], x[6:]
        ed, ed_dot, ed_ddot = REF.evaluate(t)
        e = eta - ed  # headings kept within (-pi, pi): no wrap needed
        eta_dot = model.rotation(eta[2]) @ nu
        s = np.arctan(e) + th + eta_dot - ed_dot  # eq (10)
        return eta, nu, th, e, eta_dot, s, ed_dot, ed_ddot

    def F(t, x):
        eta, nu, th, e, eta_dot, s, ed_dot, ed_ddot = parts(t, x)
        tau = law.control_law(M, D, eta[2], e, th, k2, ed_dot, ed_ddot)
        nu_dot = np.linalg.solve(M, tau + tau_w_body - model.coriolis(M, nu) @ nu - D @ nu)
        th_dot = np.cos(th) ** 2 * (np.arctan(e) - th) + k2 * s  # (12) with theta = atan f
        return np.concatenate([eta_dot, nu_dot, th_dot])

    def V(t, x):
        eta, nu, th, e, eta_dot, s, ed_dot, ed_ddot = parts(t, x)
        return law.lyapunov(model.mass_earth(M, eta[2]), s, e, th)

    return F, V, parts


def _dV_numeric(F, V, t, x, k2):
    """Directional derivative of V(t, x) along (1, F): 4th-order central difference."""
    f = F(t, x)
    h = 1e-4 / max(1.0, abs(k2))  # the fast time scale is 1/|k2|

    def g(a):
        return V(t + a, x + a * f)

    return (-g(2 * h) + 8 * g(h) - 8 * g(-h) + g(-2 * h)) / (12 * h)


def _random_states(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        t = rng.uniform(0.0, 20.0)
        eta = REF.evaluate(t)[0] + rng.normal(size=3) * [2.0, 2.0, 0.3]
        nu = rng.normal(size=3) * [2.0, 2.0, 0.2]
        th = rng.uniform(-1.2, 1.2, 3)
        yield t, np.concatenate([eta, nu, th]), rng.uniform(-2e6, 2e6, 3)


CASES = [(name, k2, dist) for name in VESSELS for k2 in (-1.5, -10.0, -1e3, -3e6)
         for dist in (False, True)]


@pytest.mark.parametrize(("name", "k2", "disturbed"), CASES)
def test_lyapunov_rate_matches_numerical_derivative(name, k2, disturbed):
    """Corrected eq (14) with (16): ``V' = -|Atan e|^2 - |Atan f|^2
    + s^T [M_eta (C_e + k2 I) - C_chr(alpha) - D_eta] s + s^T tau_eta_w`` (NOTES).

    ``lyapunov_rate`` equals the numerical directional derivative of ``lyapunov`` along
    the closed-loop field at random states (random t, e, nu, theta in (-1.2, 1.2),
    body disturbance uniform in +-2e6 mapped by ``tau_eta_w = J tau_w`` (eq 3)).  Measured
    worst error 2e-11 relative to ``|V'| + |Atan e|^2 + |theta|^2 + |s^T tau_eta_w|``;
    the bound is 1e-7.
    """
    vessel = VESSELS[name]
    for t, x, tw in _random_states(25, seed=CASES.index((name, k2, disturbed))):
        tw = tw if disturbed else np.zeros(3)
        F, V, parts = _closed_loop(vessel, k2, tw)
        num = _dV_numeric(F, V, t, x, k2)
        eta, nu, th, e, eta_dot, s, ed_dot, _ = parts(t, x)
        tw_eta = model.rotation(eta[2]) @ tw
        ana = law.lyapunov_rate(vessel.M, vessel.D, eta[2], s, e, th, k2, ed_dot, tw_eta)
        scale = abs(num) + np.arctan(e) @ np.arctan(e) + th @ th + abs(s @ tw_eta)
        assert abs(ana - num) <= 1e-7 * scale, (t, x, ana, num)


@pytest.mark.parametrize("name", list(VESSELS))
@pytest.mark.parametrize("k2", [-1.5, -10.0, -3e6])
def test_printed_quadratic_term_without_M_eta_does_not_match(name, k2):
    """Erratum: eq (14) drops the ``M_eta`` factor in ``s^T [M_eta (C_e + C_f k) ...] s``.

    The printed closed-loop rate ``-|Atan e|^2 - |Atan f|^2 + s^T[(C_e + k2 I) - C(alpha)
    - D_eta] s + s^T tau_eta_w`` misses the numerical ``V'`` by a relative 0.27 or more
    (measured 0.27 at k2 = -1.5, ~1 at |k2| >= 10), where the corrected formula is
    within 1e-10.
    """
    vessel = VESSELS[name]
    rel = []
    for t, x, tw in _random_states(20, seed=5):
        F, V, parts = _closed_loop(vessel, k2, tw)
        num = _dV_numeric(F, V, t, x, k2)
        eta, nu, th, e, eta_dot, s, ed_dot, _ = parts(t, x)
        Ae, Ce = law.atan_error(e)
        alpha = -th - Ae + ed_dot
        Q_printed = (np.diag(Ce + k2) - model.coriolis_earth_christoffel(vessel.M, eta[2], alpha)
                     - model.damping_earth(vessel.D, eta[2]))
        printed = -Ae @ Ae - th @ th + s @ Q_printed @ s + s @ (model.rotation(eta[2]) @ tw)
        rel.append(abs(printed - num) / abs(num))
    assert min(rel) > 0.3
    if abs(k2) >= 10:
        assert min(rel) > 0.7


def test_printed_inequality_14_is_violated_without_M_eta():
    """Erratum (14): without the ``M_eta`` factor the printed *inequality* can be false.

    At ``e = 0``, ``theta = 0`` (so ``C_e = I``) and ``k2 = -0.1``, the true rate minus the
    printed bound ``-|Atan e|^2 - |Atan f|^2 + s^T (C_e + k2 I - C(alpha)) s`` is
    ``s^T ((1 + k2)(M_eta - I) - D_eta) s``, positive definite here because
    ``(1 + k2)(m_ii - 1) > d_ii`` on every axis for both readings (the tightest is sway of
    monohull-32m: 0.9 * 177.9e3 > 147e3).  So "V' <= printed" fails.  At the paper's large
    |k2| the missing factor errs on the safe side, which is why the design still works
    once k2 < 0.
    """
    k2 = -0.1
    for vessel in VESSELS.values():
        gap = (1 + k2) * (np.diag(vessel.M) - 1) - np.diag(vessel.D)
        assert gap.min() > 0
        F, V, parts = _closed_loop(vessel, k2, np.zeros(3))
        rng = np.random.default_rng(2)
        for _ in range(10):
            t = rng.uniform(0, 20)
            ed, ed_dot, _ = REF.evaluate(t)
            nu = rng.normal(size=3) * [1.0, 1.0, 0.1]
            x = np.concatenate([ed, nu, np.zeros(3)])
            num = _dV_numeric(F, V, t, x, k2)
            _, _, th, e, _, s, _, _ = parts(t, x)
            C = model.coriolis_earth_christoffel(vessel.M, ed[2], ed_dot)  # alpha = eta_d'
            printed_bound = s @ ((1.0 + k2) * np.eye(3) - C) @ s
            assert num - printed_bound >= 0.999 * gap.min() * (s @ s) > 0


@pytest.mark.parametrize("k2", [-3e6, -1.5])
def test_V_decreases_monotonically_on_paper_scenario(k2):
    """NOTES: "V(t) decreases monotonically from k2 = -1.5 on" (eq 21, corrected).

    Paper scenario (OCR vessel, paper reference, eta0 = [5, 5, 0.5], nu0 = 0), 20 s.
    Every output step has ``V[i+1] - V[i] <= 1e-12 V[0]`` (measured max increase
    6e-18 V[0] at k2 = -3e6, 1e-16 V[0] at -1.5: integration noise once V ~ 1e-11), and
    while ``V > 1e-10 V[0]`` the decrease is strict, at least 0.3 % per 10 ms step
    (measured >= 0.4 %).
    """
    v = monohull_32m_ocr()
    sc = Scenario(vessel=v, reference=REF, controller=AtanTracking(v, k2, "output"),
                  eta0=np.array([5.0, 5.0, 0.5]), nu0=np.zeros(3),
                  options=SimulationOptions(t_final=20.0, rtol=1e-8, atol=1e-10))
    r = simulate_reference(sc)
    assert r.status.value == "ok"
    V = r.V
    assert V[0] > 1e6
    dV = np.diff(V)
    assert dV.max() <= 1e-12 * V[0]
    active = V[:-1] > 1e-10 * V[0]
    assert active.sum() > 100
    assert np.all(dV[active] / V[:-1][active] < -3e-3)
    assert V[-1] < 1e-8 * V[0]


def _V_x(x):
    return x * np.arctan(x) - 0.5 * np.log1p(x * x)


def test_appendix_A_Vx_is_proper():
    """Appendix A, Lemma 1 (A.1): ``V_x = x atan x - 1/2 log(1+x^2)``: ``V_x(0) = 0``,
    ``V_x > 0`` for ``x != 0``, ``V_x -> inf``.

    Checked against the independent form ``V_x(x) = int_0^x atan(t) dt`` (quad), which
    makes all three properties evident (atan has the sign of t), and for growth at large
    x (``V_x ~ pi/2 |x|``).  ``lyapunov`` with ``s = 0`` equals the sum of
    ``V_x(e_i) + V_x(tan theta_i)`` (eq 13 evaluated in the theta variable).
    """
    assert _V_x(0.0) == 0.0
    xs = np.concatenate([-np.logspace(-4, 6, 60), np.logspace(-4, 6, 60)])
    assert np.all(_V_x(xs) > 0)
    for x in [-7.0, -0.3, 0.01, 1.0, 4.5, 50.0]:
        assert _V_x(x) == pytest.approx(quad(np.arctan, 0.0, x, epsabs=0, epsrel=1e-13)[0],
                                        rel=1e-10)
    big = np.array([1e2, 1e4, 1e6])
    assert np.all(np.diff(_V_x(big)) > 0)
    assert _V_x(1e6) > 1e6  # grows like pi/2 |x|
    rng = np.random.default_rng(4)
    for _ in range(20):
        e = rng.normal(size=3) * 3
        th = rng.uniform(-1.5, 1.5, 3)
        expected = _V_x(e).sum() + _V_x(np.tan(th)).sum()
        assert law.lyapunov(np.eye(3), np.zeros(3), e, th) == pytest.approx(expected, rel=1e-11)
    # the quadratic part 1/2 s^T M_eta s
    s = np.array([0.3, -1.0, 0.2])
    Me = model.mass_earth(monohull_32m().M, 0.7)
    assert law.lyapunov(Me, s, np.zeros(3), np.zeros(3)) == pytest.approx(0.5 * s @ Me @ s)


def test_proof_atan_not_convex_and_ball_radius_cannot_shrink():
    """Erratum (proof of Theorem 1): "Atan(e) is convex" is false, and the disturbance
    ball ``|zeta| <= sqrt(eps / min(1, k1))`` cannot be shrunk "by selecting k1".

    atan is concave on x > 0: midpoint of (1, 3) gives ``atan 2 = 1.107 > (atan 1 +
    atan 3)/2 = 1.017`` (second derivative ``-2x/(1+x^2)^2`` changes sign at 0).
    Because ``min(1, k1) <= 1``, the radius is ``>= sqrt(eps)`` for every ``k1 > 0`` and
    constant for ``k1 >= 1``: only eps (hence, via (18), a larger |k2|) shrinks it.
    """
    x, y = 1.0, 3.0
    assert np.arctan((x + y) / 2) > (np.arctan(x) + np.arctan(y)) / 2 + 0.05
    xs = np.linspace(-5, 5, 1001)
    d2 = np.gradient(np.gradient(np.arctan(xs), xs), xs)
    assert d2[xs > 0.1].max() < 0 < d2[xs < -0.1].min()
    eps = 0.1
    k1 = np.logspace(-6, 9, 200)
    radius = np.sqrt(eps / np.minimum(1.0, k1))
    assert np.all(radius >= np.sqrt(eps) * (1 - 1e-15))
    assert_allclose(radius[k1 >= 1], np.sqrt(eps), rtol=1e-15)
    assert np.tan(radius.min()) == pytest.approx(np.tan(np.sqrt(eps)))  # e -> 0.327, not 0


def test_disturbance_error_is_empirical_and_scales_with_magnitude():
    """NOTES (Fig 2): the disturbance claim is empirical; errors scale ~linearly with the
    disturbance magnitude.

    Starting exactly on the reference (``e(0) = 0``, ``e'(0) = 0``, so V(0) = 0) with
    k2 = -5e6 and a held uniform force (hold 0.1 s, same seed), the error is driven only by
    the disturbance.  Halving the magnitude halves the peak error over 3 s to within 10 %
    (measured ratios 1.91, 1.97, 2.00 on 5 s; the residual is the s^T C s nonlinearity),
    and the peak stays at the centimetre level (< 0.1 m, < 0.01 rad).
    """
    v = monohull_32m_ocr()
    ed, ed_dot, _ = REF.evaluate(0.0)
    peaks = {}
    for mag in (2e6, 1e6):
        sc = Scenario(vessel=v, reference=REF, controller=AtanTracking(v, -5e6, "output"),
                      eta0=ed.copy(), nu0=model.rotation(ed[2]).T @ ed_dot,
                      disturbance=RandomHeldForce(magnitude=mag, hold=0.1, seed=1),
                      options=SimulationOptions(t_final=3.0, rtol=1e-8, atol=1e-10))
        r = simulate_reference(sc)
        assert r.status.value == "ok"
        assert abs(r.V[0]) < 1e-12
        peaks[mag] = np.abs(r.e).max(axis=0)
    ratio = peaks[2e6] / peaks[1e6]
    assert np.all((ratio > 1.8) & (ratio < 2.2)), ratio
    assert np.all(peaks[2e6] < [0.1, 0.1, 0.01])
    assert np.all(peaks[2e6] > [1e-3, 1e-3, 1e-4])


def test_printed_eta_d_dot_in_bracket_leaves_a_residual():
    """Erratum (14)/(16): inside the ``M_eta(...)`` bracket, ``eta_d'`` must be ``eta_d''``.

    With the printed bracket (``control_law`` called with eta_d' where eta_d'' belongs),
    the numerical V' differs from the corrected closed-form rate by exactly
    ``s^T M_eta (eta_d' - eta_d'')`` (derived: tau_eta changes by
    ``M_eta (eta_d' - eta_d'')``), checked to 1e-7 relative at random states (k2 = -10;
    there |residual| / |V'| is 0.002-0.18).  The residual is linear in s while the
    negative terms are quadratic, so near the reference it wins: at e = 0, theta = 0,
    |s| = 1e-3 the printed law gives V' > 0 (V grows) where the corrected law gives
    V' < 0.
    """
    vessel = VESSELS["monohull-32m-ocr"]
    k2 = -10.0
    F_ok, V, parts = _closed_loop(vessel, k2, np.zeros(3))

    def F_printed(tt, xx):
        eta, nu, th, e, eta_dot, s, ed_dot, ed_ddot = parts(tt, xx)
        tau = law.control_law(vessel.M, vessel.D, eta[2], e, th, k2, ed_dot, ed_dot)
        nu_dot = np.linalg.solve(vessel.M, tau - model.coriolis(vessel.M, nu) @ nu
                                 - vessel.D @ nu)
        th_dot = np.cos(th) ** 2 * (np.arctan(e) - th) + k2 * s
        return np.concatenate([eta_dot, nu_dot, th_dot])

    for t, x, _ in _random_states(20, seed=9):
        num = _dV_numeric(F_printed, V, t, x, k2)
        eta, nu, th, e, eta_dot, s, ed_dot, ed_ddot = parts(t, x)
        ana = law.lyapunov_rate(vessel.M, vessel.D, eta[2], s, e, th, k2, ed_dot)
        resid = s @ model.mass_earth(vessel.M, eta[2]) @ (ed_dot - ed_ddot)
        assert abs(num - (ana + resid)) <= 1e-7 * (abs(num) + abs(resid))
        assert abs(resid) > 1e-3 * abs(ana)
    # near the reference: s = 1e-3 along eta_d' - eta_d''
    t = 2.0
    ed, ed_dot, ed_ddot = REF.evaluate(t)
    direction = (ed_dot - ed_ddot) / np.linalg.norm(ed_dot - ed_ddot)
    eta_dot = ed_dot + 1e-3 * direction  # e = 0, theta = 0: s = e' = 1e-3 direction
    nu = model.rotation(ed[2]).T @ eta_dot
    x = np.concatenate([ed, nu, np.zeros(3)])
    assert _dV_numeric(F_printed, V, t, x, k2) > 0
    assert _dV_numeric(F_ok, V, t, x, k2) < 0
