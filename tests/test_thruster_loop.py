"""Thrusters and allocation in the readable sampled loop (issue 20).

The thruster block against closed forms written here (shaft speed, slew,
thrust, energy by quadrature), the allocation in the loop against the
unclipped weighted pseudo-inverse (an independent feasibility test), the
allocator's commands against the rate and slew limits, the scenario keys'
refusals, the 200 s supply-vessel DP run, energy against the power signal,
and the QP against the clipped pseudo-inverse while the thrusters saturate.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import shiptrack
from shiptrack.io.scenario import builtin_text
from shiptrack.io.schema import ScenarioError
from shiptrack.sim import metrics, signals
from shiptrack.world import vessel_library
from shiptrack.world.propulsion import ThrusterCommand, ThrusterDynamics, lag_response
from shiptrack.world.thrusters import lag_rate_step, supply_vessel_layout

pytest.importorskip("daqp")

SUPPLY = "realistic-supply-dp"


# --------------------------------------------------------------------------- the block
def test_lag_response_matches_the_scalar_law_including_the_hold_start():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        x0, tg = rng.normal(size=2) * 3
        T = float(rng.choice([0.0, rng.uniform(0.1, 2.0)]))
        r = float(rng.choice([math.inf, rng.uniform(0.1, 5.0)]))
        for s in (0.0, float(rng.uniform(0, 3))):
            got = lag_response(np.array([x0]), np.array([tg]), np.array([T]), np.array([r]), s)
            want = lag_rate_step(x0, tg, T, r, s) if s > 0 else x0
            if s == 0.0 and T == 0.0 and math.isinf(r):
                want = tg  # no lag, no rate limit: the target over the whole hold, s = 0 too
            assert got[0] == pytest.approx(want, abs=1e-12)


def test_supply_segment_against_the_exponential_and_k_n_abs_n():
    """n(s) = n_c + (n_0 - n_c) exp(-s / 1 s); T = K n|n|; tau = B f, by hand."""
    dyn = ThrusterDynamics(supply_vessel_layout())
    K = np.array([3.2] * 4 + [31.2] * 2) * 3600.0                 # N/(rev/s)^2
    n0 = np.array([1.0, -2.0, 0.5, 3.0, -1.0, 2.0])
    f_c = np.array([1e5, 5e4, -1.5e5, 2e5, 4e5, -6e5])
    n_c = np.sign(f_c) * np.sqrt(np.abs(f_c) / K)
    state = dyn.initial_state().__class__(speed=n0, angle=np.zeros(6))
    seg = dyn.segment(state, ThrusterCommand(f_c, np.zeros(6)), 0.1)
    for s in (0.0, 0.03, 0.1):
        n = n_c + (n0 - n_c) * math.exp(-s)
        assert np.allclose(seg.speed(s), n, rtol=1e-13)
        T = K * n * np.abs(n)
        assert np.allclose(seg.thrust(s), T, rtol=1e-12)
        tau = np.array([T[4] + T[5], T[:4].sum(),
                        30 * T[0] + 22 * T[1] - 22 * T[2] - 30 * T[3] - 8 * T[4] + 8 * T[5]])
        assert np.allclose(seg(s), tau, rtol=1e-12, atol=1e-6)
    # the zero crossings of n (shafts 2, 3, 5, 6 change sign): kinks at T ln((n0 - nc)/-nc)
    cross = np.log((n0 - n_c) / -n_c)
    want = np.sort(cross[(n0 * n_c < 0) & (cross < 0.1)])
    assert np.allclose(seg.kinks, want)


def test_energy_is_the_quadrature_of_the_power_and_power_is_2_pi_kq_n3():
    from scipy.integrate import quad

    rec = vessel_library.load("supply-vessel-dp")
    dyn = ThrusterDynamics(rec.layout)
    state = dyn.initial_state().__class__(speed=np.array([1.0, -2, 0.5, 3, -1, 2]),
                                          angle=np.zeros(6))
    seg = dyn.segment(state, ThrusterCommand(np.array([1e5, 5e4, -1.5e5, 2e5, 4e5, -6e5]),
                                             np.zeros(6)), 0.7)
    kq = np.array([0.952] * 4 + [16.4] * 2) * 3600.0
    assert np.allclose(seg.power(0.2), 2 * math.pi * kq * np.abs(seg.speed(0.2)) ** 3)
    for i in range(6):
        want = quad(lambda s, i=i: seg.power(s)[i], 0.0, 0.7, epsabs=0, epsrel=1e-12, limit=200)[0]
        assert seg.energy()[i] == pytest.approx(want, rel=1e-9)


# --------------------------------------------------------------------------- keys
def test_layout_with_actuators_is_exit_2_naming_the_key():
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario(SUPPLY, overrides={"actuators.limit": [1e5, 1e5, 1e6]})
    assert err.value.where == "actuators.limit" and "layout" in err.value.problem
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario(SUPPLY, overrides={"actuators.time_constant": 3.0})
    assert err.value.where == "actuators.time_constant"
    out = subprocess.run([sys.executable, "-m", "shiptrack", "run", SUPPLY, "--set",
                          "actuators.rate_limit=1e5", "--out", "/nonexistent/never"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "actuators.rate_limit" in out.stderr


def test_allocation_keys_are_validated_and_need_a_layout():
    for key, value in (("allocation.type", "lsq"), ("allocation.change_weight", -1.0),
                       ("allocation.slack_weight", 0.0), ("allocation.thrust_weight", 0.0)):
        with pytest.raises(ScenarioError) as err:
            shiptrack.load_scenario(SUPPLY, overrides={key: value})
        assert err.value.where == key
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario("realistic-monohull", overrides={"allocation.type": "pinv"})
    assert err.value.where == "allocation.type" and "no [[thrusters]]" in err.value.problem


def test_the_compiled_engine_runs_layouts():
    """Thruster layouts run on the compiled sampled loop (issue 20), under "fast" and "auto"."""
    from shiptrack.sim.engine import sampled_engine

    sc = shiptrack.load_scenario(SUPPLY, overrides={"simulation.engine": "fast"})
    assert sampled_engine(sc) == ("compiled", None)
    pytest.importorskip("numba")
    assert sampled_engine(shiptrack.load_scenario(SUPPLY)) == ("compiled", None)


def test_the_layout_budget_is_what_the_tuning_rule_sees():
    sc = shiptrack.load_scenario(SUPPLY)
    lo, hi = vessel_library.load("supply-vessel-dp").force_budget()
    # by hand: 2 x 798.72 kN surge, 4 x 200 kN sway, yaw 200 kN (30 + 22) 2 + 798.72 kN 8 2
    assert np.allclose(hi, [2 * 798720.0, 800e3, 200e3 * 104 + 798720.0 * 16])
    assert np.allclose(sc.config["actuators.limit"], np.minimum(-lo, hi))
    from shiptrack.control import tuning

    nominal = sc.vessel
    omega = tuning.default_bandwidth(nominal, np.minimum(-lo, hi), law="pid", zeta=float(
        sc.config["controller.damping"]), rate_limit=[math.inf] * 3,
        time_constant=[1.0] * 3, period=0.1)
    assert np.allclose(sc.config["controller.bandwidth"], omega)


# --------------------------------------------------------------------------- runs
@pytest.fixture(scope="module")
def supply_run():
    """The readable loop's 200 s run (the compiled loop is checked against it in
    tests/test_compiled_allocation.py)."""
    sc = shiptrack.load_scenario(SUPPLY, overrides={"simulation.engine": "reference"})
    return shiptrack.simulate(sc)


@pytest.mark.slow
def test_supply_dp_runs_200_s(supply_run):
    r = supply_run
    assert r.success, r.message
    assert r.t[-1] == pytest.approx(200.0)
    assert r.stats["engine"] == "readable"
    assert r.stats["thrusters"] == list(supply_vessel_layout().names)
    # station kept: within 3 m and 3 deg over the last 100 s (0.5 m GNSS noise, Hs 2 m)
    late = r.t >= 100
    assert np.max(np.abs(r.e[late, :2])) < 3.0 and np.max(np.abs(r.e[late, 2])) < 0.05
    cols = r.columns()
    for name in ("tau_alloc_u", "alloc_err_r", "power", "thrust_1", "shaft_speed_6",
                 "angle_3", "power_2", "thrust_cmd_4", "angle_cmd_1"):
        assert name in cols and signals.signal(name).units == r.units[name]
    assert "thrust_7" not in cols
    df = r.to_pandas()
    assert df.attrs["units"]["shaft_speed_1"] == "rev/s"


@pytest.mark.slow
def test_energy_equals_the_integral_of_the_power_signal(supply_run):
    r = supply_run
    p = r.columns()["power"]
    energy = metrics.evaluate(r, ["energy"])["energy_total_J"]
    assert energy == pytest.approx(float(np.sum(r.stats["energy"])))
    # the trapezoid of the 10 Hz power samples against the loop's Gauss-Legendre integral
    # of the closed-form power: equal to the trapezoid rule's error (h^2 P''/12)
    assert np.trapezoid(p, r.t) == pytest.approx(energy, rel=2e-3)


@pytest.mark.slow
def test_feasible_demands_are_allocated_within_1_percent(supply_run):
    """Ticks where the unclipped weighted pseudo-inverse is inside the thrust limits are
    feasible (an independent test); there the QP's B f_c meets the demand to 1 %."""
    r = supply_run
    from shiptrack.world.thrusters import configuration_matrix

    layout = supply_vessel_layout()
    B = configuration_matrix(layout)
    lo, hi = layout.thrust_limits()
    f = (B.T @ np.linalg.solve(B @ B.T, r.tau_command.T)).T
    feasible = np.all((f >= lo) & (f <= hi), axis=1) & (np.linalg.norm(r.tau_command, axis=1)
                                                         > 0)
    assert feasible.sum() > 0.5 * len(r.t)
    err = np.linalg.norm(r.tau_command - r.thrusters["tau_allocated"], axis=1)
    rel = err[feasible] / np.linalg.norm(r.tau_command[feasible], axis=1)
    assert np.max(rel) < 0.01


def test_azimuth_commands_respect_thrust_rate_and_slew_over_a_run():
    """realistic-supply-azimuth-dp: 1.6e5 N/s on every thrust, 0.2 rad/s on the azimuths."""
    sc = shiptrack.load_scenario("realistic-supply-azimuth-dp",
                                 overrides={"simulation.t_final": 30.0})
    r = shiptrack.simulate(sc)
    assert r.success, r.message
    h, rate, slew = r.stats["period"], 1.6e5, 0.2
    f, a = r.thrusters["thrust_cmd"], r.thrusters["angle_cmd"]
    lo, hi = sc.sampled.thrusters.layout.thrust_limits()
    assert np.all(f >= lo - 1e-9) and np.all(f <= hi + 1e-9)
    assert np.max(np.abs(np.diff(f, axis=0))) <= rate * h * (1 + 1e-9)
    assert np.all(np.abs(f[0]) <= rate * h * (1 + 1e-9))         # from rest
    assert np.max(np.abs(np.diff(f, axis=0))) > 0.99 * rate * h  # the limit binds
    assert np.max(np.abs(np.diff(a[:, 4:], axis=0))) <= slew * h * (1 + 1e-9)
    assert np.any(np.abs(np.diff(a[:, 4:], axis=0)) > 0.5 * slew * h)  # the azimuths turn
    assert np.all(a[:, :4] == 0.0)
    # the delivered angle follows the commanded one at the slew rate (a pure slew)
    assert np.max(np.abs(np.diff(r.thrusters["angle"][:, 4:], axis=0))) <= slew * h * (1 + 1e-9)
    assert r.stats["allocation"]["type"] == "qp"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_qp_beats_the_clipped_pseudo_inverse_while_saturating(seed):
    """The budget-normalised RMS of demand minus allocated force, paired on one sea."""
    out = {}
    for kind in ("qp", "pinv"):
        sc = shiptrack.load_scenario(SUPPLY, overrides={
            "allocation.type": kind, "simulation.t_final": 20.0, "gnss.seed": 100 + seed,
            "compass.seed": 200 + seed, "wind.seed": 300 + seed, "waves.seed": 400 + seed})
        r = shiptrack.simulate(sc)
        assert r.success, r.message
        budget = np.asarray(sc.config["actuators.limit"], dtype=float)
        err = (r.tau_command - r.thrusters["tau_allocated"]) / budget
        out[kind] = (float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))), r)
    assert np.any(out["qp"][1].saturated) and np.any(out["pinv"][1].saturated)
    assert out["qp"][0] < 0.97 * out["pinv"][0]


def test_a_failing_allocator_ends_the_run_with_a_status_not_an_exception():
    from shiptrack.sim.sampled_loop import LoopOptions, simulate_sampled

    class Failing:
        def initial_state(self):
            return 0

        def step(self, state, tau, t):
            if t > 0.25:
                raise RuntimeError("no solution")
            return ThrusterCommand(np.zeros(6), np.zeros(6)), state

    sc = shiptrack.load_scenario(SUPPLY)
    s = sc.sampled
    r = simulate_sampled(s.controller, s.plant, sc.eta0, sc.nu0, sensors=s.sensors,
                         options=LoopOptions(t_final=1.0), reference=sc.reference,
                         observer=s.observer, allocator=Failing(), thrusters=s.thrusters)
    assert r.status.value == "solver_failed" and "allocation failed at t = 0.3 s" in r.message
    assert r.thrusters["thrust"].shape == (len(r.t), 6)
    with pytest.raises(ValueError, match="actuators"):
        simulate_sampled(s.controller, s.plant, sc.eta0, sc.nu0, reference=sc.reference,
                         actuators=object(), allocator=Failing(), thrusters=s.thrusters)


def test_a_fully_actuated_law_on_an_underactuated_layout_is_exit_2(tmp_path):
    """The scenario's PID on a vessel declared underactuated: refused naming the law's key
    (only LOS path following flies such a vessel, docs/missions.md)."""
    text = (vessel_library._vessel_dir() / "supply-vessel-dp.toml").read_text()
    head = text[:text.index("\n[[thrusters]]") + 1].replace(
        '[vessel]\n', '[vessel]\nunderactuated = true\n', 1)
    tables = "".join(f'[[thrusters]]\ntype = "main"\nname = "m{i}"\nl_x = -38.0\nl_y = {y}\n'
                     "kt_forward = 31.2\nmax_rpm = 160.0\n\n"
                     for i, y in enumerate((8.0, -8.0)))
    path = tmp_path / "twin.toml"
    path.write_text(head + tables)
    assert vessel_library.load_file(path).actuators is None   # no per-axis model stands for it
    file = tmp_path / "twin-dp.toml"
    file.write_text(builtin_text(SUPPLY).replace('preset = "supply-vessel-dp"',
                                                 f'file = "{path.as_posix()}"'))
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario(str(file))
    assert err.value.where == "controller.type" and "underactuated" in err.value.problem
