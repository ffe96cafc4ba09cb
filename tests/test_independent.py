"""shiptrack.sim.continuous against an independent implementation of the corrected closed loop.

``tests/independent_impl.py`` is written from the paper and NOTES only (scalar
body-frame equations, physical Coriolis sign, the corrected control law (16), filter
(12) in f form or (24)-(25) in xi form), integrated with Radau (rtol 1e-9, atol 1e-10,
complex-step Jacobian); shiptrack runs with its default BDF at rtol 1e-10, atol 1e-12.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import independent_impl as ind
from shiptrack.control.controller import AtanTracking
from shiptrack.io.scenario import Scenario
from shiptrack.model.vessel import Vessel, monohull_32m, monohull_32m_ocr
from shiptrack.sim.continuous import SimulationOptions, simulate_reference
from shiptrack.world.reference import Line, Sinusoid, paper_reference

T_FINAL = 10.0
CUSTOM = {"m": [2e5, 3e5, 5e7], "d": [3e4, 1e5, 5e6]}

SINE = {"amplitude": (5.0, 3.0, 0.3), "omega": (0.2, 0.4, 0.1), "phase": (0.3, 0.0, 1.0),
        "offset": (1.0, -2.0, 0.1)}
LINE = {"start": (0.0, 0.0, 0.2), "velocity": (1.5, 0.5, 0.02)}


def _vessel(name):
    if name == "ocr":
        return monohull_32m_ocr()
    if name == "related":
        return monohull_32m()
    return Vessel(M=CUSTOM["m"], D=CUSTOM["d"])


def _refs(name):
    """(shiptrack reference, independent reference) built from the same numbers."""
    if name == "paper":
        return paper_reference(), ind.paper_ref()
    if name == "sinusoid":
        return Sinusoid(**SINE), ind.SinusoidRef(**SINE)
    return Line(**LINE), ind.LineRef(**LINE)


START_A = ((5.0, 5.0, 0.5), (0.0, 0.0, 0.0))
START_B = ((-3.0, 8.0, -1.0), (0.5, -0.2, 0.01))

CASES = [
    ("ocr", "paper", -10.0, "output", START_A),
    ("related", "paper", -1e3, "full-state", START_B),
    ("custom", "paper", -3e6, "output", START_A),
    ("ocr", "sinusoid", -1e3, "output", START_B),
    ("related", "line", -10.0, "full-state", START_A),
    ("custom", "line", -1e3, "output", START_B),
    ("ocr", "line", -3e6, "full-state", START_B),
    ("related", "sinusoid", -3e6, "output", START_A),
]


def _ids(case):
    v, r, k2, fb, start = case
    return f"{v}-{r}-k2={k2:g}-{fb}-{'A' if start is START_A else 'B'}"


def _shiptrack(vessel, ref, k2, feedback, eta0, nu0, t_final=T_FINAL, rtol=1e-10, atol=1e-12):
    sc = Scenario(vessel=vessel, reference=ref, controller=AtanTracking(vessel, k2, feedback),
                  eta0=np.array(eta0), nu0=np.array(nu0),
                  options=SimulationOptions(t_final=t_final, rtol=rtol, atol=atol,
                                            output_dt=0.05))
    r = simulate_reference(sc)
    assert r.status.value == "ok", r.message
    return r


@pytest.mark.parametrize(("vname", "rname", "k2", "feedback", "start"), CASES,
                         ids=[_ids(c) for c in CASES])
def test_matches_independent_implementation(vname, rname, k2, feedback, start):
    """Plant (1) with physical Coriolis (NOTES), corrected control law (16) (M_eta factor,
    eta_d'' in the bracket, k2 < 0) and filter (12) / (24)-(25) with xi(0) = -k2 e(0):
    shiptrack.sim.continuous and the independent scalar implementation agree on eta(t) over
    10 s (sampled every 0.05 s) to 1e-5 m / rad and on theta(t) to 1e-5.

    Measured max |eta difference| over the 8 cases: 1.3e-7 (related-paper-k2=-1000,
    full state); max theta difference 2.1e-7.  Both bounds have a margin of ~50x.  The
    transient from max|e(0)| = 3-10 m down to < 0.1 m (measured <= 6.1e-2) is compared.
    """
    vessel = _vessel(vname)
    st_ref, ind_ref = _refs(rname)
    eta0, nu0 = start
    r = _shiptrack(vessel, st_ref, k2, feedback, eta0, nu0)
    eta_i, theta_i, _ = ind.simulate_independent(np.diag(vessel.M), np.diag(vessel.D), k2,
                                                 ind_ref, eta0, nu0, r.t, feedback=feedback)
    assert np.abs(r.eta_d - np.array([ind_ref(t)[0] for t in r.t])).max() < 1e-12
    assert np.abs(r.eta - eta_i).max() < 1e-5
    assert np.abs(r.theta - theta_i).max() < 1e-5
    assert np.abs(r.e[0]).max() > 2.9
    assert np.abs(r.e[-1]).max() < 0.1


def test_unwrapped_heading_turns_an_extra_circle():
    """Heading erratum (NOTES): "e3 is not wrapped in the paper. A 2 pi offset makes the
    ship turn a full extra circle."

    Start at psi0 = 0.5 + 2 pi, k2 = -10, output feedback, 20 s.  The independent
    implementation *without* the wrap (the paper as printed) drives psi - psi_d to 0:
    the ship turns through ~-2 pi.  With the wrap it settles at psi - psi_d = 2 pi (no
    turn), and agrees with shiptrack.sim.continuous (measured 4e-9; bound 1e-5).
    """
    v = monohull_32m_ocr()
    eta0 = (5.0, 5.0, 0.5 + 2 * math.pi)
    nu0 = (0.0, 0.0, 0.0)
    r = _shiptrack(v, paper_reference(), -10.0, "output", eta0, nu0, t_final=20.0)
    m, d = np.diag(v.M), np.diag(v.D)
    eta_w, _, _ = ind.simulate_independent(m, d, -10.0, ind.paper_ref(), eta0, nu0, r.t,
                                           wrap=True)
    eta_nw, _, _ = ind.simulate_independent(m, d, -10.0, ind.paper_ref(), eta0, nu0, r.t,
                                            wrap=False)
    psi_d = r.eta_d[:, 2]
    assert np.abs(r.eta - eta_w).max() < 1e-5
    assert eta_w[-1, 2] - psi_d[-1] == pytest.approx(2 * math.pi, abs=1e-4)
    assert abs(eta_nw[-1, 2] - psi_d[-1]) < 1e-3
    turned = eta_nw[:, 2] - psi_d  # heading error history without the wrap
    assert turned.max() - turned.min() > 2 * math.pi - 0.6
    assert (eta_w[:, 2] - psi_d).min() > 2 * math.pi - 1.0


@pytest.mark.parametrize("k2", [-10.0, -1e3, -3e6])
def test_fast_eigenvalue_is_about_k2(k2):
    """NOTES: "The fast eigenvalue is about k2 per second, so large |k2| is very stiff."

    Jacobian of the independent closed loop (complex step) on the reference (e = 0,
    e' = 0, f = 0) of the paper scenario, OCR set, full-state f form.  Linearising,
    ``s' ~ (C_e + k2 I - M^-1 D) s`` (NOTES' V'), so three eigenvalues lie near
    ``k2 + 1 - d_ii/m_ii`` (plus Coriolis coupling): measured -9.3 +- 0.98j, -8.6 at
    k2 = -10 and -2999999, -2999997, -2999974 at k2 = -3e6; asserted within
    ``2 + 1e-5 |k2|`` of k2.  The slow eigenvalues are O(1) (about -1 +- 1j), so the
    stiffness ratio |lambda_max| / |lambda_min| (measured 7.2, 756, 2.9e6) exceeds
    |k2| / 10: explicit RK45 would need steps ~1/|k2|.
    """
    v = monohull_32m_ocr()
    loop = ind.ClosedLoop(np.diag(v.M), np.diag(v.D), k2, ind.paper_ref(), "full-state")
    t = 1.3
    eta_d, eta_d1, _ = ind.paper_ref()(t)
    c, s = np.cos(eta_d[2]), np.sin(eta_d[2])
    nu = np.array([c * eta_d1[0] + s * eta_d1[1], -s * eta_d1[0] + c * eta_d1[1], eta_d1[2]])
    y = np.concatenate([eta_d, nu, np.zeros(3)])
    lam = np.linalg.eigvals(loop.jac(t, y))
    fast = np.sort(lam.real)[:3]
    assert np.all(np.abs(fast - k2) < 2 + 1e-5 * abs(k2)), (fast, k2)
    assert np.abs(lam).max() / np.abs(lam).min() > abs(k2) / 10
    assert np.all(lam.real < 0)


def test_cli_set_variation_matches_independent_implementation(tmp_path):
    """``shiptrack run ... --set`` (vessel, gain, start, feedback, reference) against the
    independent implementation, read back from timeseries.csv."""
    from shiptrack.cli import main

    out = tmp_path / "run"
    code = main([
        "run", "paper-fig1", "--no-figures", "--out", str(out),
        "--set", "vessel.m=[2e5, 3e5, 5e7]", "--set", "vessel.d=[3e4, 1e5, 5e6]",
        "--set", "controller.k2=-1e3", "--set", 'controller.feedback="full-state"',
        "--set", "initial.eta=[-3.0, 8.0, -1.0]", "--set", "initial.nu=[0.5, -0.2, 0.01]",
        "--set", 'reference.type="line"', "--set", "reference.start=[0.0, 0.0, 0.2]",
        "--set", "reference.velocity=[1.5, 0.5, 0.02]",
        "--set", "simulation.t_final=10.0", "--set", "simulation.output_dt=0.1",
        "--set", "simulation.rtol=1e-10", "--set", "simulation.atol=1e-12",
    ])
    assert code == 0
    data = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    eta_ind, _, _ = ind.simulate_independent(
        CUSTOM["m"], CUSTOM["d"], -1e3, ind.LineRef(**LINE), START_B[0], START_B[1],
        data["t"], feedback="full-state",
    )
    eta_cli = np.column_stack([data["x"], data["y"], data["psi"]])
    assert np.abs(eta_cli - eta_ind).max() < 1e-5
