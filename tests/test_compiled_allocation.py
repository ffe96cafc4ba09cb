"""Compiled allocation and thruster kernels against their readable forms and DAQP (issue 20).

The compiled QP (:mod:`shiptrack.sim.compiled.blocks.qp_allocation`, a primal active set
written for it) is checked against DAQP (a dual active set, exact up to rounding)
on the same QP matrices, tick by tick over a run of random feasible and infeasible
demands, and on the commands it gives against the readable ``QPAllocation`` from the
same state; the pseudo-inverse and the thruster kernels against their readable
forms on random inputs.  The power-aware weights against the power written from
``P = 2 pi K_Q |n|^3`` with ``n = sqrt(f / K_T)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import shiptrack
from shiptrack.control.allocation import AllocatorState, power_weights
from shiptrack.control.allocators import PseudoInverseAllocation, QPAllocation
from shiptrack.world import thrusters as th
from shiptrack.world.propulsion import ThrusterCommand, ThrusterDynamics, ThrusterState
from shiptrack.world.vessel_library import load

daqp = pytest.importorskip("daqp")
pytest.importorskip("numba")

from shiptrack.sim.compiled.blocks import compiled_form  # noqa: E402
from shiptrack.sim.compiled.blocks import propulsion as cprop  # noqa: E402
from shiptrack.sim.compiled.blocks import qp_allocation as cqp  # noqa: E402

SUPPLY = load("supply-vessel-dp").layout   # with the assumed kq_forward (power model)


def _osv_like() -> th.ThrusterLayout:
    """Two tunnels forward and two azimuths aft, one with a limited angle range."""
    per = th.per_rpm2
    tun = th.Shaft(kt_forward=per(3.0), kt_reverse=per(3.0), n_max=250 / 60, n_min=-250 / 60,
                   kq_forward=per(0.9))
    az = th.Shaft(kt_forward=per(20.0), kt_reverse=per(12.0), n_max=180 / 60, n_min=-180 / 60,
                  time_constant=1.0, accel_max=1.0, kq_forward=per(10.0), kq_reverse=per(8.0))
    return th.ThrusterLayout((
        th.TunnelThruster("bow1", 35.0, 0.0, tun, thrust_rate=1.0e5),
        th.TunnelThruster("bow2", 30.0, 0.0, tun, thrust_rate=1.0e5),
        th.AzimuthThruster("az-port", -35.0, -7.0, az, angle_rate=math.radians(10),
                           thrust_rate=2.0e5, angle_time_constant=0.5),
        th.AzimuthThruster("az-stbd", -35.0, 7.0, az, angle_rate=math.radians(10),
                           thrust_rate=2.0e5, angle_min=-2.0, angle_max=2.0),
    ))


OSV = _osv_like()
LAYOUTS = [pytest.param(SUPPLY, "power", id="supply-power"),
           pytest.param(SUPPLY, "thrust", id="supply-thrust"),
           pytest.param(OSV, "power", id="osv-power")]


def _demands(layout, rng, k):
    """Alternating feasible (``B f``, ``f`` in 60 % of the limits) and infeasible (1.2 to 3
    times the budget) demands."""
    lo, hi = layout.thrust_limits()
    B = th.configuration_matrix(layout)
    _, b_hi = th.force_budget(layout)
    out = []
    for i in range(k):
        if i % 3 == 2:
            out.append(rng.choice([-1, 1], 3) * rng.uniform(1.2, 3.0, 3) * b_hi)
        else:
            out.append(B @ rng.uniform(0.6 * lo, 0.6 * hi))
    return out


def _daqp(p):
    n = p.q.size
    x, _, flag, _ = daqp.solve(p.H, p.q, np.zeros((0, n)), p.upper, p.lower,
                               np.zeros(n, dtype=np.int32))
    assert flag >= 1
    return np.clip(np.asarray(x), p.lower, p.upper)


def _rel(a, b):
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


@pytest.mark.parametrize("layout, cost", LAYOUTS)
def test_compiled_qp_agrees_with_daqp_tick_by_tick(layout, cost):
    """Over 60 ticks of random demands (a third infeasible: the slack case), from the same
    state each tick: the compiled solution ``z`` within 1e-6 relative of DAQP's on the
    readable QP matrices, its commands within every bound, and the compiled commands
    (thrusts, angles) within 1e-6 relative of the readable block's."""
    block = QPAllocation(layout, 0.1, cost=cost)
    cf = compiled_form(block)
    r = len(layout.thrusters)
    rng = np.random.default_rng(3)
    cstate = np.asarray(cf.initial_state, float).copy()
    rstate = block.initial_state()
    out_cmd = np.empty(2 * r)
    out_state = np.empty(cf.state_size)
    worst_z = worst_cmd = 0.0
    for k, tau in enumerate(_demands(layout, rng, 60)):
        p = block._solver.qp(tau, AllocatorState(rstate.thrust, rstate.angles))
        z_ref = _daqp(p)
        cf.function(cstate, tau, 0.1 * k, cf.params, out_cmd, out_state)
        thrust, angle = out_cmd[:r].copy(), out_cmd[r:].copy()
        z = np.concatenate([thrust / p.f_scale,
                            (angle - rstate.angles)[list(layout.azimuth_index)]])
        worst_z = max(worst_z, _rel(z, z_ref))
        assert np.all(z >= p.lower - 1e-12) and np.all(z <= p.upper + 1e-12)
        cmd, rstate = block.step(rstate, tau, 0.1 * k)
        worst_cmd = max(worst_cmd, _rel(np.concatenate([thrust, angle]),
                                        np.concatenate([cmd.thrust, cmd.angle])))
        # continue both from the readable state (the same QP every tick)
        cstate = out_state.copy()
        cstate[:r], cstate[r:2 * r] = rstate.thrust, rstate.angles
    assert worst_z < 1e-6, worst_z
    assert worst_cmd < 1e-6, worst_cmd
    assert cstate[cf.counters["n_iteration_limit"]] == 0


def test_compiled_qp_meets_a_feasible_demand_and_keeps_its_state_on_nan():
    """A feasible demand from rest is met to 1e-6 relative (zero change penalty); a
    non-finite demand repeats the last commands and leaves the state as it was."""
    block = QPAllocation(SUPPLY, 0.1, cost="power")
    cf = compiled_form(block)
    r = len(SUPPLY.thrusters)
    B = th.configuration_matrix(SUPPLY)
    tau = B @ (0.3 * SUPPLY.thrust_limits()[1] * np.array([1, -1, 0.5, 0.2, 0.4, -0.3]))
    cmd = np.empty(2 * r)
    st = np.empty(cf.state_size)
    cf.function(np.asarray(cf.initial_state, float), tau, 0.0, cf.params, cmd, st)
    assert _rel(B @ cmd[:r], tau) < 1e-6
    st2 = np.empty_like(st)
    cmd2 = np.empty(2 * r)
    cf.function(st, np.array([np.nan, 0.0, 0.0]), 0.1, cf.params, cmd2, st2)
    np.testing.assert_array_equal(cmd2, cmd)
    np.testing.assert_array_equal(st2, st)


def test_box_qp_against_the_kkt_conditions_of_a_random_box_qp():
    """A random strictly convex box QP (not an allocation one): the solution satisfies the
    KKT conditions (gradient 0 on free variables, multipliers >= 0 at the bounds)."""
    rng = np.random.default_rng(1)
    n = 7
    for _ in range(20):
        M = rng.normal(size=(n, n))
        H = M @ M.T + 0.1 * np.eye(n)
        q = rng.normal(size=n) * 3
        lo, hi = -rng.uniform(0.1, 1, n), rng.uniform(0.1, 1, n)
        z, W = np.zeros(n), np.zeros(n)
        it = cqp.box_qp(H, q, lo, hi, z, W, n, np.empty((n, n)), np.empty(n), np.empty(n),
                        np.empty(n), 100)
        assert it > 0
        g = H @ z + q
        free = (z > lo + 1e-12) & (z < hi - 1e-12)
        assert np.all(np.abs(g[free]) < 1e-10 * np.abs(q).max())
        assert np.all(g[np.isclose(z, lo, atol=1e-12)] > -1e-10)
        assert np.all(g[np.isclose(z, hi, atol=1e-12)] < 1e-10)


def test_power_weights_match_the_shaft_power_at_the_last_thrust():
    """``w_i x_i^2`` at ``x_i = f0_i / f_scale,i`` is the shaft power ``2 pi K_Q n^3`` of that
    thrust (``n = sqrt(|f0| / K_T)``) over the mean full power (module docstring)."""
    lo, hi = SUPPLY.thrust_limits()
    fs = np.maximum(-lo, hi)
    f0 = np.array([0.5, -0.8, 0.3, 0.9, 0.6, -0.2]) * fs
    kt = np.array([t.shaft.kt_forward for t in SUPPLY.thrusters])
    kq = np.array([t.shaft.kq_forward for t in SUPPLY.thrusters])
    power = 2 * math.pi * kq * np.sqrt(np.abs(f0) / kt) ** 3
    p_max = 2 * math.pi * kq * np.sqrt(fs / kt) ** 3
    c = 2 * math.pi * kq / kt ** 1.5
    w = power_weights(f0, fs, c, c, np.ones(6))
    np.testing.assert_allclose(w * (f0 / fs) ** 2, power / p_max.mean(), rtol=1e-12)


def test_compiled_pinv_equals_the_readable_block():
    block = PseudoInverseAllocation(OSV, 0.1)
    cf = compiled_form(block)
    r = len(OSV.thrusters)
    rng = np.random.default_rng(5)
    st = block.initial_state()
    cst = np.asarray(cf.initial_state, float)
    cmd = np.empty(2 * r)
    nxt = np.empty(cf.state_size)
    for k, tau in enumerate(_demands(OSV, rng, 30)):
        rc, st = block.step(st, tau, 0.1 * k)
        cf.function(cst, tau, 0.1 * k, cf.params, cmd, nxt)
        np.testing.assert_allclose(cmd[:r], rc.thrust, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(cmd[r:], rc.angle)
        cst = nxt.copy()


@pytest.mark.parametrize("layout", [SUPPLY, OSV], ids=["supply", "osv"])
def test_compiled_thruster_segment_equals_the_readable_one(layout):
    """Random states and commands (shafts across zero, azimuths slewing past their band):
    speed, angle, thrust, force and power at random instants, the kinks, the energy and
    the end state against :class:`ThrusterSegment`, to 1e-12 relative."""
    dyn = ThrusterDynamics(layout)
    params = cprop.pack(dyn)
    r = len(layout.thrusters)
    lo, hi = layout.thrust_limits()
    n_lo = np.array([t.shaft.n_min for t in layout.thrusters])
    n_hi = np.array([t.shaft.n_max for t in layout.thrusters])
    rng = np.random.default_rng(11)
    seg_c = np.empty((4, r))
    sp, an, tr, pw = (np.empty(r) for _ in range(4))
    cuts = np.empty(3 * r)
    for _ in range(25):
        state = ThrusterState(speed=rng.uniform(n_lo, n_hi), angle=rng.uniform(-3, 3, r)
                              * np.array([isinstance(t, th.AzimuthThruster)
                                          for t in layout.thrusters]))
        if isinstance(layout.thrusters[-1], th.AzimuthThruster):
            state.angle[-1] = rng.uniform(-2, 2)
        cmd = ThrusterCommand(thrust=rng.uniform(lo, hi), angle=rng.uniform(-4, 4, r))
        dt = 0.1 if rng.uniform() < 0.5 else 3.0
        seg = dyn.segment(state, cmd, dt)
        cprop.begin_segment(params, r, state.speed, state.angle, cmd.thrust, cmd.angle, seg_c)
        np.testing.assert_allclose(seg_c[1], seg.speed_target, rtol=1e-14)
        np.testing.assert_allclose(seg_c[3], seg.angle_target, rtol=1e-14, atol=1e-15)
        for s in np.concatenate([rng.uniform(0, dt, 4), [0.0, dt]]):
            cprop.state_at(params, r, seg_c, s, sp, an, tr)
            np.testing.assert_allclose(sp, seg.speed(s), rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(an, seg.angle(s), rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(tr, seg.thrust(s), rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(cprop.force_at(params, r, seg_c, s), seg(s),
                                       rtol=1e-12, atol=1e-6)
            cprop.power_at(params, r, seg_c, s, pw)
            np.testing.assert_allclose(pw, seg.power(s), rtol=1e-12, atol=1e-9)
        m = cprop.kinks(params, r, seg_c, dt, cuts)
        np.testing.assert_allclose(cuts[:m], seg.kinks, rtol=1e-12)
        e = np.zeros(r)
        cprop.energy(params, r, seg_c, dt, cuts, e)
        np.testing.assert_allclose(e, seg.energy(), rtol=1e-12)


# --------------------------------------------------------------------------- the loops
@pytest.mark.parametrize("name, over", [
    pytest.param("realistic-supply-dp", {}, id="supply-qp"),
    pytest.param("realistic-supply-dp", {"allocation.type": "pinv"}, id="supply-pinv"),
    pytest.param("realistic-supply-azimuth-dp", {}, id="azimuth-qp"),
])
def test_compiled_loop_agrees_with_the_readable_loop(name, over):
    """10 s from the 7 m offset (the thrusters saturate), on the same sea and noise: both
    loops integrate the same closed-form thruster force with the same embedded pair, cut
    points and step-size control, so they differ only by rounding, amplified by the closed
    loop; the QP solutions themselves differ by about 1e-8 relative (DAQP against the box
    active set on a Hessian of condition about 1e8).  Positions agree within 1e-6 m and
    headings within 1e-8 rad (measured 1e-10 m with azimuths, 1e-14 m without), every
    thruster signal within 1e-6 of its largest value, the energy within 1e-8 relative and
    the time at the thrust limits exactly."""
    res = {}
    for engine in ("fast", "reference"):
        sc = shiptrack.load_scenario(name, overrides={
            "simulation.t_final": 10.0, "simulation.engine": engine, **over})
        res[engine] = shiptrack.simulate(sc)
        assert res[engine].success, res[engine].message
    a, b = res["fast"], res["reference"]
    assert a.stats["engine"] == "compiled" and b.stats["engine"] == "readable"
    assert np.max(np.abs(a.eta[:, :2] - b.eta[:, :2])) < 1e-6
    assert np.max(np.abs(a.eta[:, 2] - b.eta[:, 2])) < 1e-8
    assert set(a.thrusters) == set(b.thrusters)
    for key, want in b.thrusters.items():
        scale = max(np.max(np.abs(want)), 1.0)
        assert np.max(np.abs(a.thrusters[key] - want)) < 1e-6 * scale, key
    np.testing.assert_allclose(a.stats["energy"], b.stats["energy"], rtol=1e-8)
    np.testing.assert_array_equal(a.stats["time_at_limit"], b.stats["time_at_limit"])
    np.testing.assert_array_equal(a.saturated, b.saturated)
    assert a.stats["thrusters"] == b.stats["thrusters"]
    assert a.stats["allocation"] == b.stats["allocation"]


def test_a_batch_of_layout_runs_is_bit_identical_to_single_runs():
    """The batch path (``simulate_sampled_batch``: QP and pseudo-inverse runs, and a run
    without a layout, each group with its own tick) against single compiled runs."""
    from shiptrack.sim.compiled.sampled_batch import simulate_sampled_batch

    probs = [shiptrack.load_scenario("realistic-supply-dp", overrides={
        "simulation.t_final": 5.0, "gnss.seed": seed, "allocation.type": kind})
        for seed, kind in ((1, "qp"), (2, "pinv"), (3, "qp"))]
    probs.append(shiptrack.load_scenario("realistic-monohull",
                                         overrides={"simulation.t_final": 2.0}))
    batch = simulate_sampled_batch(probs, store="runs")
    for prob, run in zip(probs, batch.runs, strict=True):
        single = shiptrack.simulate(prob)
        assert single.stats["engine"] == "compiled"
        np.testing.assert_array_equal(run.eta, single.eta)
        assert run.thrusters.keys() == single.thrusters.keys()
        for key, value in single.thrusters.items():
            np.testing.assert_array_equal(run.thrusters[key], value)
