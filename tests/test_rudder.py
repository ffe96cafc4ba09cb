"""Rudders behind propellers in the loops and the allocation (issue 20, items 1 and 6).

The force per thrust ``b(delta)`` against :meth:`RudderPropeller.generalized_force` (the
momentum-theory model, tested in ``test_layouts.py``) and its derivative against central
differences; the thruster block's rudder angle against the ramp written by hand; the
QP allocation on CyberShip II's layout (two propellers with rudders and a bow tunnel):
feasible demands built from thrusts and rudder angles inside the limits met within 1 %
with zero change penalty, the commands inside the rudder angle and rate limits tick by
tick, astern thrust giving no rudder force; the compiled QP, pseudo-inverse and thruster
kernels against the readable forms; both loops on ``realistic-cybership2-rudder``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import shiptrack
from shiptrack.control.allocation import SIDE_TOL, AllocatorState
from shiptrack.control.allocators import PseudoInverseAllocation, QPAllocation
from shiptrack.sim import thruster_metrics
from shiptrack.world import thrusters as th
from shiptrack.world.propulsion import ThrusterCommand, ThrusterDynamics, ThrusterState
from shiptrack.world.vessel_library import load

pytest.importorskip("daqp")

CS2 = load("cybership2-layout").layout
SCENARIO = "realistic-cybership2-rudder"
H = 0.1


def _rudders(layout):
    return [i for i, t in enumerate(layout.thrusters) if isinstance(t, th.RudderPropeller)]


# --------------------------------------------------------------------------- the model
def test_force_per_thrust_is_the_momentum_theory_force_over_the_thrust():
    """``b(delta) T`` equals ``generalized_force(n, delta, u_a = 0)`` ahead; astern the
    rudder sees no inflow (``[T, 0, -l_y T]``); ``b'`` against central differences."""
    rudder = CS2.thrusters[0]
    rng = np.random.default_rng(1)
    for _ in range(50):
        n = rng.uniform(0.5, 1.0) * rudder.shaft.n_max
        delta = rng.uniform(-rudder.rudder_max, rudder.rudder_max)
        T = rudder.shaft.thrust(n)
        np.testing.assert_allclose(rudder.force_per_thrust(delta) * T,
                                   rudder.generalized_force(n, delta), rtol=1e-12, atol=1e-15)
        d = 1e-6
        fd = (rudder.force_per_thrust(delta + d) - rudder.force_per_thrust(delta - d)) / (2 * d)
        np.testing.assert_allclose(rudder.force_per_thrust_derivative(delta), fd, rtol=1e-7,
                                   atol=1e-9)
        n_astern = -rng.uniform(0.1, 1.0) * abs(rudder.shaft.n_min)
        Ta = rudder.shaft.thrust(n_astern)
        np.testing.assert_allclose(rudder.generalized_force(n_astern, delta),
                                   [Ta, 0.0, -rudder.l_y * Ta], rtol=1e-12)
        np.testing.assert_allclose(rudder.force_column(Ta, delta) * Ta,
                                   rudder.generalized_force(n_astern, delta), rtol=1e-12)
    # kappa = A_R / A_p: the far-wake dynamic pressure of the actuator disk is T / A_p
    a_p = math.pi * rudder.propeller_diameter ** 2 / 4
    T = rudder.shaft.thrust_max
    q = 0.5 * rudder.rho * rudder.rudder_area * rudder.inflow_speed_sq(T, 0.0)
    assert q == pytest.approx(rudder.rudder_area / a_p * T, rel=1e-12)
    assert rudder.slipstream_gain == pytest.approx(rudder.rudder_area / a_p, rel=1e-15)


def test_layout_force_sums_the_thrusters_generalized_forces():
    rng = np.random.default_rng(2)
    lo, hi = CS2.thrust_limits()
    for _ in range(30):
        f = rng.uniform(lo, hi)
        a = rng.uniform(-0.6, 0.6, 3) * np.array([1, 1, 0])
        want = np.zeros(3)
        for i, t in enumerate(CS2.thrusters):
            n = t.shaft.speed_for_thrust(f[i])
            want += (t.generalized_force(n, a[i]) if isinstance(t, th.RudderPropeller)
                     else t.column() * t.shaft.thrust(n))
        np.testing.assert_allclose(th.layout_force(CS2, f, a), want, rtol=1e-10, atol=1e-12)


def test_the_loop_block_runs_the_rudder_angle_at_its_rate_to_its_limit():
    """A rudder commanded past its limit: ``delta(s) = delta_0 + 0.5 s`` up to 35 deg; the
    force at each instant is the momentum-theory force of the shaft speed and angle there."""
    dyn = ThrusterDynamics(CS2)
    rudder = CS2.thrusters[1]
    state = ThrusterState(speed=np.array([10.0, 20.0, 5.0]), angle=np.array([0.0, 0.3, 0.0]))
    seg = dyn.segment(state, ThrusterCommand(np.array([1.0, 3.0, -0.5]),
                                             np.array([-2.0, 2.0, 0.0])), 1.0)
    t_ramp = (rudder.rudder_max - 0.3) / 0.5
    assert seg.angle(0.4)[1] == pytest.approx(0.3 + 0.5 * 0.4, rel=1e-14)
    assert seg.angle(0.9)[1] == pytest.approx(rudder.rudder_max, rel=1e-14)
    assert seg.angle(0.9)[0] == pytest.approx(-0.45, rel=1e-14)
    assert seg.angle(1.0)[2] == 0.0
    assert t_ramp in list(seg.kinks) or any(abs(k - t_ramp) < 1e-12 for k in seg.kinks)
    for s in (0.0, 0.37, 1.0):
        n, a = seg.speed(s), seg.angle(s)
        want = (CS2.thrusters[0].generalized_force(n[0], a[0])
                + rudder.generalized_force(n[1], a[1])
                + CS2.thrusters[2].column() * CS2.thrusters[2].shaft.thrust(n[2]))
        np.testing.assert_allclose(seg(s), want, rtol=1e-12, atol=1e-15)


# --------------------------------------------------------------------------- allocation
def _feasible(rng, k):
    """Demands inside the attainable set by construction: the true force of thrusts and
    rudder angles inside the limits (rudder propellers ahead, 20 to 80 % of their thrust;
    the tunnel both ways, rudders within 70 % of their range)."""
    lo, hi = CS2.thrust_limits()
    out = []
    for _ in range(k):
        f = np.array([rng.uniform(0.2, 0.8) * hi[0], rng.uniform(0.2, 0.8) * hi[1],
                      rng.uniform(0.8 * lo[2], 0.8 * hi[2])])
        a = np.array([rng.uniform(-0.7, 0.7) * t.rudder_max for t in CS2.thrusters[:2]] + [0])
        out.append(th.layout_force(CS2, f, a))
    return out


def _check_limits(prev: np.ndarray, angle: np.ndarray, thrust: np.ndarray, prev_f: np.ndarray):
    for i in _rudders(CS2):
        t = CS2.thrusters[i]
        assert abs(angle[i]) <= t.rudder_max * (1 + 1e-12)
        assert abs(angle[i] - prev[i]) <= t.rudder_rate * H * (1 + 1e-9) + 1e-15
        # a tick never crosses zero thrust (a thrust within SIDE_TOL of zero is idle)
        idle = abs(prev_f[i]) <= SIDE_TOL * max(-t.shaft.thrust_min, t.shaft.thrust_max)
        assert idle or prev_f[i] * thrust[i] >= 0.0
    assert angle[2] == 0.0


def test_feasible_demands_are_met_within_1_percent_and_commands_respect_the_limits():
    """Each demand held for 4 s from the last commands (zero change penalty): the true
    force of the commands within 1 % (norm) of the demand; every tick's rudder commands
    inside ``|delta| <= rudder_max`` and ``|delta_k - delta_{k-1}| <= rudder_rate h``."""
    block = QPAllocation(CS2, H, change_weight=0.0)
    rng = np.random.default_rng(7)
    state = block.initial_state()
    worst = 0.0
    for tau in _feasible(rng, 12):
        for k in range(40):
            prev_a, prev_f = state.angles.copy(), state.thrust.copy()
            cmd, state = block.step(state, tau, H * k)
            _check_limits(prev_a, cmd.angle, cmd.thrust, prev_f)
        err = np.linalg.norm(th.layout_force(CS2, cmd.thrust, cmd.angle) - tau)
        worst = max(worst, err / np.linalg.norm(tau))
    assert worst < 0.01, worst


def test_a_sway_demand_is_met_with_the_rudders_and_astern_gives_no_rudder_force():
    """A sway force beyond the bow tunnel's 1.5 N needs rudder lift: the rudders turn (at
    their rate) and the demand is met; a pure astern demand keeps the rudder-propellers
    astern and their rudders give nothing (the force is ``[T, 0, -l_y T]``)."""
    block = QPAllocation(CS2, H)
    hi = CS2.thrust_limits()[1]
    f = np.array([0.6 * hi[0], 0.6 * hi[1], 0.9 * hi[2]])
    a = np.array([0.4, 0.4, 0.0])
    tau = th.layout_force(CS2, f, a)
    assert tau[1] > 1.5 * 1.3
    state = block.initial_state()
    for k in range(60):
        cmd, state = block.step(state, tau, H * k)
    assert np.linalg.norm(th.layout_force(CS2, cmd.thrust, cmd.angle) - tau) \
        < 1e-3 * np.linalg.norm(tau)
    # the rudders' lift carries what the tunnel cannot
    mains = th.layout_force(CS2, cmd.thrust * [1, 1, 0], cmd.angle)
    assert mains[1] >= tau[1] - CS2.thrust_limits()[1][2] - 1e-9 > 0.0
    assert np.max(cmd.angle[:2]) > 0.1
    astern = np.array([-3.0, 0.0, 0.0])
    for k in range(30):
        cmd, state = block.step(state, astern, H * k)
    assert np.all(cmd.thrust[:2] < 0)
    np.testing.assert_allclose(th.layout_force(CS2, cmd.thrust, cmd.angle),
                               [cmd.thrust[0] + cmd.thrust[1], cmd.thrust[2],
                                0.078 * cmd.thrust[0] - 0.078 * cmd.thrust[1]
                                + 0.466 * cmd.thrust[2]], rtol=1e-12, atol=1e-12)
    assert np.linalg.norm(th.layout_force(CS2, cmd.thrust, cmd.angle) - astern) < 0.03


def test_the_pseudo_inverse_keeps_the_rudders_amidships():
    block = PseudoInverseAllocation(CS2, H)
    cmd, _ = block.step(block.initial_state(), np.array([2.0, 0.5, 0.1]), 0.0)
    np.testing.assert_array_equal(cmd.angle, 0.0)
    # B = [b(0), b(0), tunnel]: b_x = 1 - kappa C_D0 on each main; the demand is met
    np.testing.assert_allclose(th.layout_force(CS2, cmd.thrust, cmd.angle), [2.0, 0.5, 0.1],
                               rtol=1e-12, atol=1e-12)


def test_a_zero_rudder_weight_is_refused_naming_the_key():
    """Astern a rudder's angle has no gain: with no weight on its change the QP has no
    unique solution (DAQP fails), so 0 is refused."""
    from shiptrack.io.schema import ScenarioError

    with pytest.raises(ValueError, match="rudder_weight must be a finite number > 0"):
        QPAllocation(CS2, H, rudder_weight=0.0)
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario(SCENARIO, overrides={"allocation.rudder_weight": 0.0})
    assert err.value.where == "allocation.rudder_weight"


# --------------------------------------------------------------------------- metrics
def test_rudder_metrics_against_the_signals():
    class _Result:   # the fields per_thruster reads, written by hand
        t = np.arange(6) * H
        stats = {"thrusters": list(CS2.names), "energy": [np.nan] * 3,
                 "time_at_limit": [0.0, 0.0, 0.0]}
        thrusters = {"power": np.full((6, 3), np.nan), "thrust": np.ones((6, 3)),
                     "angle": np.array([[0, 0, 0], [0.05, -0.05, 0], [0.1, -0.1, 0],
                                        [0.05, -0.15, 0], [0.0, -0.2, 0], [0, -0.2, 0]]),
                     "angle_cmd": np.array([[0.05, -0.05, 0], [0.1, -0.1, 0],
                                            [0.05, -0.6108652381980153, 0],
                                            [0.0, -0.6108652381980153, 0],
                                            [0.6108652381980153, -0.2, 0], [0, -0.2, 0]])}

        class scenario:  # noqa: N801
            class sampled:  # noqa: N801
                thrusters = ThrusterDynamics(CS2)

    per = thruster_metrics.per_thruster(_Result())
    assert per[0]["type"] == "rudder" and per[2]["type"] == "tunnel"
    assert per[0]["angle_min_rad"] == 0.0 and per[0]["angle_max_rad"] == 0.1
    assert per[1]["angle_travel_rad"] == pytest.approx(0.2, rel=1e-12)
    assert per[0]["angle_time_at_limit_s"] == pytest.approx(1 * H, rel=1e-12)
    assert per[1]["angle_time_at_limit_s"] == pytest.approx(2 * H, rel=1e-12)
    assert per[2]["angle_time_at_limit_s"] is None and per[2]["angle_min_rad"] is None


# --------------------------------------------------------------------------- the loops
@pytest.fixture(scope="module")
def readable_run():
    sc = shiptrack.load_scenario(SCENARIO, overrides={"simulation.t_final": 12.0,
                                                      "simulation.engine": "reference"})
    return shiptrack.simulate(sc)


def test_the_readable_loop_runs_the_rudder_layout_inside_the_limits(readable_run):
    res = readable_run
    assert res.success, res.message
    assert res.stats["engine"] == "readable"
    cmd_a = res.thrusters["angle_cmd"]
    cmd_f = res.thrusters["thrust_cmd"]
    for k in range(1, cmd_a.shape[0]):
        _check_limits(cmd_a[k - 1], cmd_a[k], cmd_f[k], cmd_f[k - 1])
    assert np.max(np.abs(cmd_a[:, :2])) > 0.05          # the rudders are used
    # the delivered angle follows the command at the rudder rate
    ang = res.thrusters["angle"]
    assert np.max(np.abs(np.diff(ang[:, :2], axis=0))) <= 0.5 * H * (1 + 1e-9)
    per = thruster_metrics.per_thruster(res)
    assert per[0]["angle_min_rad"] == pytest.approx(np.min(ang[:, 0]), abs=0)
    assert per[1]["angle_travel_rad"] == pytest.approx(np.abs(np.diff(ang[:, 1])).sum())


def test_the_controls_figure_draws_the_rudder_angles_against_their_limits(readable_run):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shiptrack.sim import plotting

    traces = plotting.PlotData.of(readable_run).thrusters
    assert traces.steered == (0, 1) and traces.panels == 4
    fig = plotting.plot(readable_run, "controls")
    try:
        ax = fig.axes[-1]
        limits = sorted({round(float(ln.get_ydata()[0]), 9) for ln in ax.get_lines()
                         if ln.get_gid() == "angle-limit"})
        assert limits == [-35.0, 35.0]
        assert "rudder" in ax.get_ylabel()
    finally:
        plt.close(fig)


def test_shiptrack_run_runs_the_builtin_rudder_scenario(tmp_path):
    out = subprocess.run([sys.executable, "-m", "shiptrack", "run", SCENARIO, "--set",
                          "simulation.t_final=3.0", "--set", 'simulation.engine="reference"',
                          "--out", str(tmp_path / "run")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "thruster main-port" in out.stdout
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    per = summary["thrusters"]["per_thruster"]
    assert [p["type"] for p in per] == ["rudder", "rudder", "tunnel"]
    assert per[0]["angle_max_rad"] is not None
    assert summary["thrusters"]["units"]["angle_time_at_limit_s"] == "s"


# --------------------------------------------------------------------------- compiled
def test_compiled_qp_agrees_with_the_readable_block_on_the_rudder_layout():
    """Tick by tick from the readable state (feasible demands and 2x-budget ones): the
    compiled commands within 1e-6 relative of the readable block's (DAQP), inside the
    bounds of the readable QP."""
    pytest.importorskip("numba")
    from shiptrack.sim.compiled.blocks import compiled_form

    block = QPAllocation(CS2, H)
    cf = compiled_form(block)
    r = 3
    rng = np.random.default_rng(4)
    _, b_hi = th.force_budget(CS2)
    demands = _feasible(rng, 40)
    demands[2::3] = [rng.choice([-1, 1], 3) * 2.0 * b_hi for _ in demands[2::3]]
    demands[5] = np.array([-3.0, 0.5, 0.0])           # astern
    rstate = block.initial_state()
    cstate = np.asarray(cf.initial_state, float).copy()
    out_cmd, out_state = np.empty(2 * r), np.empty(cf.state_size)
    worst = 0.0
    for k, tau in enumerate(demands):
        p = block._solver.qp(tau, AllocatorState(rstate.thrust, rstate.angles))
        cf.function(cstate, tau, H * k, cf.params, out_cmd, out_state)
        z = np.concatenate([out_cmd[:r] / p.f_scale, (out_cmd[r:] - rstate.angles)[:2]])
        assert np.all(z >= p.lower - 1e-12) and np.all(z <= p.upper + 1e-12)
        cmd, rstate = block.step(rstate, tau, H * k)
        want = np.concatenate([cmd.thrust, cmd.angle])
        worst = max(worst, float(np.linalg.norm(out_cmd - want) / np.linalg.norm(want)))
        cstate = out_state.copy()
        cstate[:r], cstate[r:2 * r] = rstate.thrust, rstate.angles
    assert worst < 1e-6, worst
    assert cstate[cf.counters["n_iteration_limit"]] == 0


def test_compiled_pinv_and_thruster_kernels_equal_the_readable_ones():
    pytest.importorskip("numba")
    from shiptrack.sim.compiled.blocks import compiled_form
    from shiptrack.sim.compiled.blocks import propulsion as cprop

    block = PseudoInverseAllocation(CS2, H)
    cf = compiled_form(block)
    cmd = np.empty(6)
    cf.function(np.asarray(cf.initial_state, float), np.array([2.0, 0.5, 0.1]), 0.0,
                cf.params, cmd, np.empty(cf.state_size))
    rc, _ = block.step(block.initial_state(), np.array([2.0, 0.5, 0.1]), 0.0)
    np.testing.assert_allclose(cmd[:3], rc.thrust, rtol=1e-12)
    dyn = ThrusterDynamics(CS2)
    params = cprop.pack(dyn)
    rng = np.random.default_rng(9)
    n_lo = np.array([t.shaft.n_min for t in CS2.thrusters])
    n_hi = np.array([t.shaft.n_max for t in CS2.thrusters])
    lo, hi = CS2.thrust_limits()
    seg_c = np.empty((4, 3))
    sp, an, tr = np.empty(3), np.empty(3), np.empty(3)
    cuts = np.empty(9)
    for _ in range(25):
        state = ThrusterState(speed=rng.uniform(n_lo, n_hi),
                              angle=rng.uniform(-0.6, 0.6, 3) * np.array([1, 1, 0]))
        command = ThrusterCommand(rng.uniform(lo, hi), rng.uniform(-1.0, 1.0, 3))
        dt = 0.1 if rng.uniform() < 0.5 else 2.0
        seg = dyn.segment(state, command, dt)
        cprop.begin_segment(params, 3, state.speed, state.angle, command.thrust,
                            command.angle, seg_c)
        np.testing.assert_allclose(seg_c[3], seg.angle_target, rtol=1e-14, atol=1e-15)
        for s in np.concatenate([rng.uniform(0, dt, 4), [0.0, dt]]):
            cprop.state_at(params, 3, seg_c, s, sp, an, tr)
            np.testing.assert_allclose(an, seg.angle(s), rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(cprop.force_at(params, 3, seg_c, s), seg(s),
                                       rtol=1e-12, atol=1e-12)
        m = cprop.kinks(params, 3, seg_c, dt, cuts)
        np.testing.assert_allclose(cuts[:m], seg.kinks, rtol=1e-12)
        np.testing.assert_allclose(cprop.command_force(params, 3, command.thrust,
                                                       command.angle),
                                   dyn.force(command.thrust, command.angle), rtol=1e-12,
                                   atol=1e-12)


def test_the_compiled_loop_agrees_with_the_readable_loop(readable_run):
    """The same 12 s on the compiled loop (engine "fast"): positions and headings within
    1e-6 (m, rad), every thruster signal within 1e-6 of its largest value, the time at the
    thrust limits exactly.  Measured 5.3e-8 m and 5.3e-8 rad: the compiled QP's commands
    differ from DAQP's by up to 3.4e-9 relative tick by tick (the test above), and the
    output-feedback loop of the 24 kg model amplifies that (the heading tolerance of
    test_compiled_allocation.py's supply runs, 1e-8 rad, is not met here)."""
    pytest.importorskip("numba")
    sc = shiptrack.load_scenario(SCENARIO, overrides={"simulation.t_final": 12.0,
                                                      "simulation.engine": "fast"})
    a, b = shiptrack.simulate(sc), readable_run
    assert a.success, a.message
    assert a.stats["engine"] == "compiled"
    assert np.max(np.abs(a.eta[:, :2] - b.eta[:, :2])) < 1e-6
    assert np.max(np.abs(a.eta[:, 2] - b.eta[:, 2])) < 1e-6
    for key, want in b.thrusters.items():
        if key == "power":   # no kq_* in cybership2-layout: NaN in both
            assert np.all(np.isnan(want)) and np.all(np.isnan(a.thrusters[key]))
            continue
        scale = max(np.max(np.abs(want)), 1.0)
        assert np.max(np.abs(a.thrusters[key] - want)) < 1e-6 * scale, key
    np.testing.assert_array_equal(a.stats["time_at_limit"], b.stats["time_at_limit"])


def test_a_batch_of_rudder_runs_is_bit_identical_to_single_runs():
    """The batch path (``simulate_sampled_batch``) runs the rudder layout as single
    compiled runs do (two seeds)."""
    pytest.importorskip("numba")
    from shiptrack.sim.compiled.sampled_batch import simulate_sampled_batch

    probs = [shiptrack.load_scenario(SCENARIO, overrides={"simulation.t_final": 4.0,
                                                          "gnss.seed": seed})
             for seed in (1, 2)]
    batch = simulate_sampled_batch(probs, store="runs")
    for prob, run in zip(probs, batch.runs, strict=True):
        single = shiptrack.simulate(prob)
        assert single.stats["engine"] == "compiled"
        np.testing.assert_array_equal(run.eta, single.eta)
        for key, value in single.thrusters.items():
            np.testing.assert_array_equal(run.thrusters[key], value)
    assert not np.array_equal(batch.runs[0].eta, batch.runs[1].eta)
