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

NAMES = ["cybership2", "monohull-32m", "monohull-32m-ocr", "pettersen-nijmeijer-model-ship",
         "supply-vessel"]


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
    assert r.hull is not None and r.wind is not None and r.actuators is not None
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
    L, g, mass = 76.2, 9.8, 6000e3
    T, Tinv = np.diag([1, 1, 1 / L]), np.diag([1, 1, L])
    Mbis = np.array([[1.1274, 0, 0], [0, 1.8902, -0.0744], [0, -0.0744, 0.1278]])
    Dbis = np.array([[0.0358, 0, 0], [0, 0.1183, -0.0124], [0, -0.0041, 0.0308]])
    np.testing.assert_allclose(r.M, (mass * Tinv @ Tinv) @ (T @ Mbis @ Tinv), rtol=1e-13)
    np.testing.assert_allclose(r.D, (mass * Tinv @ Tinv) @ (math.sqrt(g / L) * T @ Dbis @ Tinv),
                               rtol=1e-13)
    assert not r.is_diagonal and r.linear_damping_dissipative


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
