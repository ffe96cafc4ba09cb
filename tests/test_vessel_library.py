"""Vessel library: data files, citations, units, and the model properties for non-diagonal M."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.control.controller import AtanTracking
from shiptrack.io.scenario import Scenario
from shiptrack.model.dynamics import (
    coriolis_earth_christoffel,
    coriolis_earth_eq3,
    damping_earth,
    mass_earth,
    mass_earth_derivative,
)
from shiptrack.model.vessel import monohull_32m, monohull_32m_ocr
from shiptrack.sim.continuous import SimulationOptions, simulate_reference
from shiptrack.world import vessel_library as lib
from shiptrack.world.reference import Sinusoid

NAMES = ["cybership2", "cybership2-layout", "monohull-32m", "monohull-32m-ocr", "osv", "otter",
         "pettersen-nijmeijer-model-ship",
         "supply-vessel", "supply-vessel-azimuth", "supply-vessel-dp"]


def test_library_lists_every_vessel():
    assert lib.available() == NAMES
    with pytest.raises(KeyError, match="valid"):
        lib.load("titanic")


@pytest.mark.parametrize("name", NAMES)
def test_every_vessel_has_citation_units_and_a_valid_model(name):
    r = lib.load(name)
    assert r.name == name
    assert len(r.citation) > 40 and r.title
    assert {"M", "D"} <= set(r.units)
    # per-axis [thrust] limits, or those a fully actuated [[thrusters]] layout stands for;
    # an underactuated layout (the Otter's) has no per-axis model (layout_thrust: None)
    assert r.hull is not None and r.wind is not None
    underactuated = r.layout is not None and r.layout.underactuated
    assert (r.actuators is None) == underactuated
    v = r.vessel()
    assert np.all(np.linalg.eigvalsh(v.M) > 0)
    assert r.plant().M.shape == (3, 3)


def test_monohulls_match_the_presets_exactly():
    for name, preset in (("monohull-32m", monohull_32m), ("monohull-32m-ocr", monohull_32m_ocr)):
        v, p = lib.load(name).vessel(), preset()
        np.testing.assert_array_equal(v.M, p.M)
        np.testing.assert_array_equal(v.D, p.D)


def test_cybership2_matrices_from_its_published_coefficients():
    r = lib.load("cybership2")
    m, xg = 23.8, 0.046
    np.testing.assert_allclose(r.M, [[25.8, 0, 0], [0, 33.8, m * xg], [0, m * xg, 2.76]],
                               rtol=1e-14)
    np.testing.assert_allclose(r.D, [[0.72253, 0, 0], [0, 0.88965, 7.25], [0, -0.0313, 1.9]],
                               rtol=1e-14)
    assert not r.is_diagonal
    # independent transcription of the Skjetne et al. (2004) damping D(nu)
    u, v, w = 0.3, -0.2, 0.4
    d11 = 0.72253 + 1.32742 * abs(u) + 5.86643 * u * u
    d22 = 0.88965 + 36.47287 * abs(v) + 0.805 * abs(w)
    d23 = 7.25 + 0.845 * abs(v) + 3.45 * abs(w)
    d32 = -0.0313 - 3.95645 * abs(v) - 0.13 * abs(w)
    d33 = 1.9 - 0.08 * abs(v) + 0.75 * abs(w)
    np.testing.assert_allclose(r.damping([u, v, w]),
                               [[d11, 0, 0], [0, d22, d23], [0, d32, d33]], rtol=1e-12)


def test_cybership2_linear_damping_fails_property_6_and_the_nominal_uses_the_operating_point():
    r = lib.load("cybership2")
    assert not r.linear_damping_dissipative
    with pytest.raises(ValueError, match="Property 6"):
        r.vessel("linear")
    v = r.vessel()
    np.testing.assert_allclose(v.D, r.damping(r.operating_point))
    assert np.linalg.eigvalsh(0.5 * (v.D + v.D.T)).min() > 0


def test_supply_vessel_follows_the_mss_bis_scaling():
    """M = (m Tinv^2)(T Mbis Tinv), D = (m Tinv^2)(sqrt(g/L) T Dbis Tinv), as in supply.m."""
    r = lib.load("supply-vessel")
    L, g, mass = 76.2, 9.81, 6000e3
    T, Tinv = np.diag([1, 1, 1 / L]), np.diag([1, 1, L])
    Mbis = np.array([[1.1274, 0, 0], [0, 1.8902, -0.0744], [0, -0.0744, 0.1278]])
    Dbis = np.array([[0.0358, 0, 0], [0, 0.1183, -0.0124], [0, -0.0041, 0.0308]])
    np.testing.assert_allclose(r.M, (mass * Tinv @ Tinv) @ (T @ Mbis @ Tinv), rtol=1e-13)
    np.testing.assert_allclose(r.D, (mass * Tinv @ Tinv) @ (math.sqrt(g / L) * T @ Dbis @ Tinv),
                               rtol=1e-13)
    assert not r.is_diagonal and r.linear_damping_dissipative


def test_supply_vessel_uses_g_9_81_as_its_file_and_notes_say():
    """The file's g is MSS's current 9.81 (shiptrack's GRAVITY), and it is the g the D uses."""
    import tomllib

    from shiptrack.world.sea import GRAVITY

    path = lib._vessel_dir() / "supply-vessel.toml"
    data = tomllib.loads(path.read_text())
    assert data["bis"]["g"] == GRAVITY == 9.81
    r = lib.load("supply-vessel")
    assert "g = 9.81" in r.citation and "cd7fe65" in r.citation and "9.8)" in r.citation
    # D scales with sqrt(g): the older 9.8 would give D smaller by sqrt(9.8 / 9.81).
    older = dict(data, bis=dict(data["bis"], g=9.8))
    D_old = lib._parse(older, "older g").D
    np.testing.assert_allclose(D_old, r.D * math.sqrt(9.8 / 9.81), rtol=1e-14)
    assert f"{math.sqrt(9.8 / 9.81):.5f}" in r.notes
    assert not np.allclose(D_old, r.D, rtol=1e-5, atol=0)


def _m2c_3dof(M, nu):
    """MSS m2c's 3-DOF C(nu), written out here: (M nu)_1 -> m11 u, (M nu)_2 -> m22 v + m23 r."""
    M = 0.5 * (np.asarray(M) + np.asarray(M).T)
    u, v, r = nu
    a = M[1, 1] * v + M[1, 2] * r
    b = M[0, 0] * u
    return np.array([[0, 0, -a], [0, 0, b], [a, -b, 0]])


def _full_mnu_c(M, nu):
    """C(nu) from the full p = M nu: [[0, 0, -p2], [0, 0, p1], [p2, -p1, 0]]."""
    p = np.asarray(M) @ np.asarray(nu)
    return np.array([[0, 0, -p[1]], [0, 0, p[0]], [p[1], -p[0], 0]])


def test_coriolis_uses_the_full_M_nu_and_differs_from_m2c_when_m12_or_m13_is_nonzero():
    """What dynamics.coriolis and the supply-vessel notes state, computed independently."""
    from shiptrack.model.dynamics import coriolis

    rng = np.random.default_rng(9)
    supply = lib.load("supply-vessel").M
    for _ in range(5):
        nu = rng.normal(size=3) * [1.0, 0.5, 0.05]
        # supply vessel (m12 = m13 = 0): all three agree
        assert supply[0, 1] == supply[0, 2] == 0.0
        np.testing.assert_allclose(coriolis(supply, nu) @ nu, _full_mnu_c(supply, nu) @ nu,
                                   rtol=1e-13, atol=1e-6)
        np.testing.assert_allclose(coriolis(supply, nu) @ nu, _m2c_3dof(supply, nu) @ nu,
                                   rtol=1e-12, atol=1e-6)
    # an M with m12 and m13 non-zero: coriolis is the full-M form and not m2c's
    M = np.array([[100.0, 7.0, 3.0], [7.0, 150.0, -4.0], [3.0, -4.0, 80.0]])
    assert np.all(np.linalg.eigvalsh(M) > 0)
    nu = np.array([1.2, -0.4, 0.3])
    np.testing.assert_allclose(coriolis(M, nu) @ nu, _full_mnu_c(M, nu) @ nu, rtol=1e-14)
    gap = coriolis(M, nu) @ nu - _m2c_3dof(M, nu) @ nu
    # By hand: with q1 = m12 v + m13 r and q2 = m21 u (what m2c drops from (M nu)_1, _2),
    # the gap is [-q2 r, q1 r, q2 u - q1 v].
    u, v, w = nu
    q1, q2 = 7.0 * v + 3.0 * w, 7.0 * u
    np.testing.assert_allclose(gap, [-q2 * w, q1 * w, q2 * u - q1 * v], rtol=1e-13)
    assert np.max(np.abs(gap)) > 1.0


def test_supply_vessel_plant_adds_coriolis_to_the_linear_source_model():
    """supply.m is nu' = M^-1 (tau - D nu); shiptrack's plant subtracts C(nu) nu as well."""
    r = lib.load("supply-vessel")
    plant = r.plant()
    nu, tau = np.array([2.0, -0.5, 0.01]), np.array([1e5, -2e4, 3e6])
    linear = np.linalg.solve(r.M, tau - r.D @ nu)
    with_c = np.linalg.solve(r.M, tau - _full_mnu_c(r.M, nu) @ nu - r.D @ nu)
    np.testing.assert_allclose(plant.acceleration(nu, tau), with_c, rtol=1e-10)
    assert np.max(np.abs(plant.acceleration(nu, tau) - linear)) > 1e-4 * np.max(np.abs(linear))
    assert "adds C(nu) nu" in r.notes and "full M nu" in r.notes and "m2c" in r.notes


NON_DIAGONAL = [lib.load("cybership2"), lib.load("supply-vessel")]


@pytest.mark.parametrize("rec", NON_DIAGONAL, ids=lambda r: r.name)
def test_properties_1_2_3_5_6_hold_for_non_diagonal_M(rec):
    v = rec.vessel()
    M = v.M
    eig = np.linalg.eigvalsh(M)
    rng = np.random.default_rng(2)
    scale = np.array([1.0, 1.0, 0.3])
    for psi in rng.uniform(-7, 7, 25):
        Me = mass_earth(M, psi)
        # Property 1: symmetric positive definite
        np.testing.assert_allclose(Me, Me.T, rtol=1e-13, atol=1e-12 * eig.max())
        # Property 2: bounded, with the eigenvalues of M (J is orthogonal)
        np.testing.assert_allclose(np.linalg.eigvalsh(Me), eig, rtol=1e-9)
        a, b, s = rng.normal(size=(3, 3)) * scale
        # Property 3 for the Christoffel form
        np.testing.assert_allclose(coriolis_earth_christoffel(M, psi, a) @ b,
                                   coriolis_earth_christoffel(M, psi, b) @ a,
                                   rtol=1e-10, atol=1e-10 * eig.max())
        # C_chr(a) a equals the corrected eq-(3) C_eta(a) a
        np.testing.assert_allclose(coriolis_earth_christoffel(M, psi, a) @ a,
                                   coriolis_earth_eq3(M, psi, a) @ a,
                                   rtol=1e-9, atol=1e-10 * eig.max())
        # Property 5: s^T (dM_eta/dt - 2 C_eta(eta')) s = 0, dM_eta/dt = dM_eta/dpsi * psi'
        eta_dot = a
        Mdot = mass_earth_derivative(M, psi) * eta_dot[2]
        for C in (coriolis_earth_christoffel(M, psi, eta_dot),
                  coriolis_earth_eq3(M, psi, eta_dot)):
            assert abs(s @ (Mdot - 2 * C) @ s) < 1e-10 * eig.max() * (s @ s) * (1 + abs(a[2]))
        # Property 6 for the nominal damping
        assert s @ damping_earth(v.D, psi) @ s > 0
    # dM_eta/dpsi really is the derivative (complex step)
    h = 1e-30
    num = np.imag(mass_earth(M, 0.7 + 1j * h)) / h
    np.testing.assert_allclose(num, mass_earth_derivative(M, 0.7), rtol=1e-12,
                               atol=1e-14 * eig.max())


def test_corrected_controller_converges_on_cybership2_with_its_coupled_M():
    rec = lib.load("cybership2")
    v = rec.vessel()
    ref = Sinusoid(amplitude=[1.0, 1.0, 0.2], omega=[0.1, 0.1, 0.1], phase=[0, math.pi / 2, 0])
    sc = Scenario(vessel=v, reference=ref, controller=AtanTracking(v, -50.0, "full-state"),
                  eta0=np.array([0.3, 1.2, 0.1]), nu0=np.zeros(3),
                  options=SimulationOptions(t_final=40.0))
    r = simulate_reference(sc)
    assert r.success, r.message
    assert np.max(np.abs(r.e[-1])) < 1e-3
    # V decreases monotonically along the run (Lyapunov)
    assert np.all(np.diff(r.V) <= 1e-9 * r.V[0])


def test_bad_files_name_the_field(tmp_path):
    good = (lib._vessel_dir() / "pettersen-nijmeijer-model-ship.toml").read_text()
    p = tmp_path / "bad.toml"
    p.write_text(good.replace('form = "matrices"', 'form = "guess"'))
    with pytest.raises(lib.LibraryError, match="vessel.form"):
        lib.load_file(p)
    p.write_text(good.replace("M = [19.0, 35.2, 4.2]", "M = [19.0, 35.2]"))
    with pytest.raises(lib.LibraryError, match="model.M"):
        lib.load_file(p)
    p.write_text(good.replace("[units]", "[unitz]"))
    with pytest.raises(lib.LibraryError, match="units"):
        lib.load_file(p)
    p.write_text("not = [toml")
    with pytest.raises(lib.LibraryError, match="TOML"):
        lib.load_file(p)
