"""``shiptrack.simulate`` on the sampled-data loop against an independent oracle.

The oracle, ``independent_impl.simulate_sampled_oracle``, is written from
docs/realism.md, docs/scenarios.md and the component docstrings and imports nothing
from shiptrack (see the notes above it in ``tests/independent_impl.py``).  shiptrack
is used only at the boundary: ``load_scenario`` gives the plain numbers (vessel
matrices, gains, rates, noise levels, seeds, limits), which :func:`_spec` copies by
attribute into the oracle's dataclasses, and ``simulate`` gives the run to compare.

Numerics differ on purpose: the oracle integrates the plant and the thrusters (as ODE
states with ramp-end events) with Radau at rtol = atol = 1e-11, split at every sensor
sample instant, while the library uses DOP853, a closed-form thruster response and
dense output for delayed samples.  The library is run at ``simulation.rtol = atol =
1e-11`` as well, so that what is left is a difference of semantics, not of tolerance.

Tolerances.  Over 10-20 s and all cases below the measured gaps are at most 1.0e-9 m
in position (CyberShip II; 1e-13 to 2e-10 m elsewhere), 9e-10 rad in heading, 2e-9 m/s
in velocity, 8e-10 in theta and 5e-9 (relative to the largest command per axis) in the
commanded and applied forces (see each test).  The bounds, 1e-6 m / rad / m/s, 1e-6 in
theta and 1e-6 relative in force, keep a margin of >= 200x over those numbers and are
still ten times tighter than 1e-5 m.  At the scenario's default tolerances (rtol 1e-8,
atol 1e-10) the gaps stay below 5.2e-9 m, including the random force (the test at the end
found the loop's old end-of-piece lookup bug).  A semantic error is far larger:
one tick of sensor latency, a missed dropout, a wrong seed stream or a missing lag
moves positions by centimetres to metres (the sensors alone contribute 0.2-0.5 m of
noise here).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import independent_impl as ind
from shiptrack import load_scenario, simulate

TIGHT = ['simulation.engine="reference"', "simulation.rtol=1e-11", "simulation.atol=1e-11"]
CALM = ["waves.hs=0.0", "wind.gusts=false"]
NO_THRUSTER_LIMITS = ["actuators.limit=inf", "actuators.rate_limit=inf",
                      "actuators.time_constant=0.0"]

POS_TOL = 1e-6  # m
PSI_TOL = 1e-6  # rad
NU_TOL = 1e-6  # m/s, rad/s
THETA_TOL = 1e-6
FORCE_REL_TOL = 1e-6  # of the largest |command| per axis


def _floats(a):
    return tuple(float(x) for x in np.ravel(a))


def _spec(sc, **overrides) -> ind.SampledSpec:
    """The oracle's parameters, read by attribute from ``load_scenario``'s objects."""
    s = sc.sampled
    ctrl = s.controller
    ref = ctrl.reference
    if hasattr(ref, "velocity"):
        oref = ind.LineRef(_floats(ref.start), _floats(ref.velocity))
    else:
        oref = ind.SinusoidRef(_floats(ref.amplitude), _floats(ref.omega), _floats(ref.phase),
                               _floats(ref.offset))

    def sensor(x):
        if x is None:
            return None
        assert getattr(x, "burst_length", None) is None  # only independent dropouts here
        return ind.SensorSpec(rate=float(x.rate), latency=float(x.latency),
                              noise_std=_floats(x.noise_std), bias=_floats(x.bias),
                              random_walk=_floats(x.random_walk), dropout=float(x.dropout),
                              seed=int(x.seed))

    a = s.actuators
    act = None if a is None else ind.ActuatorSpec(_floats(a.limit), _floats(a.rate_limit),
                                                  _floats(a.time_constant))
    env = s.environment
    cur, current = env.current, None
    if cur is not None and hasattr(cur, "mean_speed"):
        current = ind.CurrentSpec("gauss-markov", cur.mean_speed, cur.direction, cur.speed_std,
                                  cur.time_constant, cur.direction_std,
                                  cur.direction_time_constant, cur.dt, cur.seed)
    elif cur is not None:
        current = ind.CurrentSpec("constant", cur.speed, cur.direction)
    wind = None
    if env.wind is not None:
        w, c = env.wind, env.wind_coefficients
        wind = ind.WindSpec(w.mean_speed, w.direction, c.frontal_area, c.lateral_area, c.length,
                            c.cx, c.cy, c.cn, c.rho_air, w.gusts, w.height, w.n_components,
                            w.f_min, w.f_max, w.seed)
    waves = None
    if env.waves is not None:
        w, hb = env.waves, env.hull
        waves = ind.WaveSpec(w.hs, w.tp, w.direction, w.gamma, w.n_components, w.omega_min,
                             w.omega_max, w.drift_coefficient, w.first_order, w.seed,
                             hb.length, hb.beam, hb.draft, hb.rho, hb.g)
    rf = env.random_force
    rforce = None if rf is None else ind.RandomForceSpec(_floats(rf.magnitude), rf.hold, rf.seed)
    nominal, plant = ctrl.controller.vessel, s.plant
    fields = dict(
        M_nominal=np.array(nominal.M, dtype=float), D_nominal=np.array(nominal.D, dtype=float),
        k2=float(ctrl.k2), period=float(ctrl.period), ref=oref,
        M=np.array(plant.M, dtype=float), D=np.array(plant.D, dtype=float),
        D_abs=np.array(plant.D_abs, dtype=float), D_sq=np.array(plant.D_sq, dtype=float),
        eta0=_floats(sc.eta0), nu0=_floats(sc.nu0), t_final=float(s.options.t_final),
        gnss=sensor(s.sensors.gnss), compass=sensor(s.sensors.compass), actuators=act,
        current=current, wind=wind, waves=waves, random_force=rforce,
        gain_form=ctrl.gain_form, dropout_policy=ctrl.dropout_policy,
        singular_policy=ctrl.singular_policy, singular_margin=float(ctrl.singular_margin),
    )
    fields.update(overrides)
    return ind.SampledSpec(**fields)


def _gaps(r, o) -> dict:
    """Largest differences between the library run ``r`` and the oracle run ``o``."""
    assert r.t.shape == o.t.shape
    assert np.array_equal(r.t, o.t)
    scale = np.maximum(np.abs(r.tau_command).max(axis=0), 1.0)
    env_scale = np.maximum(np.abs(r.tau_env).max(axis=0), 1.0)
    return {
        "pos": np.abs(r.eta[:, :2] - o.eta[:, :2]).max(),
        "psi": np.abs(r.eta[:, 2] - o.eta[:, 2]).max(),
        "nu": np.abs(r.nu - o.nu).max(),
        "theta": np.abs(r.theta - o.theta).max(),
        "cmd": (np.abs(r.tau_command - o.tau_command) / scale).max(),
        "applied": (np.abs(r.tau_applied - o.tau_applied) / scale).max(),
        "env": (np.abs(r.tau_env - o.tau_env) / env_scale).max(),
        "current": np.abs(r.current - o.current).max(),
        "used": np.nanmax(np.abs(r.eta_used - o.eta_used)),
    }


def _assert_agree(r, o):
    """The loop, the sensors the controller received and its counters agree."""
    assert r.status.value == "ok", r.message
    g = _gaps(r, o)
    assert g["pos"] < POS_TOL, g
    assert g["psi"] < PSI_TOL, g
    assert g["nu"] < NU_TOL, g
    assert g["theta"] < THETA_TOL, g
    assert g["cmd"] < FORCE_REL_TOL, g
    assert g["applied"] < FORCE_REL_TOL, g
    assert g["env"] < FORCE_REL_TOL, g
    assert g["current"] < 1e-9, g
    assert g["used"] < POS_TOL, g
    assert np.array_equal(np.isnan(r.eta_used), np.isnan(o.eta_used))  # waiting ticks
    # the same samples arrive at the same ticks (dropouts, latency, rates), with the same
    # values (noise, bias, random walk from the documented seed recipe)
    assert np.array_equal(np.isnan(r.position_measured), np.isnan(o.position_measured))
    assert np.array_equal(np.isnan(r.heading_measured), np.isnan(o.heading_measured))
    pos_gap = np.nan_to_num(np.abs(r.position_measured - o.position_measured))
    hdg_gap = np.nan_to_num(np.abs(r.heading_measured - o.heading_measured))
    assert pos_gap.max() < POS_TOL and hdg_gap.max() < PSI_TOL
    for key in ("n_clipped", "n_position_missing", "n_heading_missing"):
        assert r.stats[key] == o.stats[key], key
    np.testing.assert_allclose(r.stats["time_saturated"], o.stats["time_saturated"], atol=1e-9)
    np.testing.assert_allclose(r.stats["time_rate_limited"], o.stats["time_rate_limited"],
                               atol=1e-6)
    return g


def test_sensors_noise_latency_bias_walk_dropouts():
    """GNSS at 4 Hz with 0.33 s latency, 0.2 m noise, 0.3 m bias, 0.05 m/sqrt(s) random
    walk and 30 % dropouts; compass at 25 Hz with 0.07 s latency, 0.01 rad bias, random
    walk and 20 % dropouts; controller at 10 Hz, so samples fall between ticks and
    several compass samples arrive per tick.  Calm water, no thruster limits.

    Measured: 9e-14 m, 6e-16 rad, theta 4e-14 (calm water and a linear plant); the
    same ticks without a GNSS sample and the same clipped steps in both.
    """
    sc = load_scenario("realistic-monohull", TIGHT + CALM + NO_THRUSTER_LIMITS + [
        "simulation.t_final=20.0", "wind.mean_speed=0.0", 'current.type="none"',
        "gnss.rate=4.0", "gnss.latency=0.33", "gnss.noise_std=0.2", "gnss.bias=0.3",
        "gnss.random_walk=0.05", "gnss.dropout=0.3",
        "compass.rate=25.0", "compass.latency=0.07", "compass.bias=0.01",
        "compass.random_walk=0.001", "compass.dropout=0.2",
    ])
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    _assert_agree(r, o)
    # the case exercises what it claims
    assert r.stats["n_position_missing"] > 50 and r.stats["n_heading_missing"] > 0
    assert r.stats["n_clipped"] > 0
    noise = np.nanmax(np.abs(r.position_measured - r.eta[:, :2]))
    assert noise > 0.5  # noise + bias + walk + latency, far above the tolerance


def test_thrusters_current_mean_wind_and_model_error():
    """The built-in thrusters (250 kN / 50 kN / 640 kN m, rate limits, 1 s lag), a 0.5 m/s
    constant current against the transit, 10 m/s mean wind (no gusts), no waves, and a
    plant with ``M x [1.3, 0.8, 1.1]`` (``S M S``) and ``D x 0.7``; 0.5 m GNSS noise.

    The plant matrices are checked against the documented scaling of the nominal ones and
    the oracle integrates those, not the library's plant.  Measured: 1.5e-11 m; every
    axis saturated and on its rate limit part of the time.

    ``tau_applied`` is the thrusters' force at the tick (their state), which with a lag
    is not ``clip(command)`` as the ``SampledResult`` docstring says; both loops agree on
    the former.
    """
    m_scale, d_scale = [1.3, 0.8, 1.1], 0.7
    sc = load_scenario("realistic-monohull", TIGHT + CALM + [
        "simulation.t_final=20.0", f"model_error.m_scale={m_scale}",
        f"model_error.d_scale={d_scale}",
    ])
    nominal = sc.sampled.controller.controller.vessel
    S = np.diag(np.sqrt(m_scale))
    M_true = S @ np.array(nominal.M, dtype=float) @ S
    D_true = d_scale * np.array(nominal.D, dtype=float)
    np.testing.assert_allclose(sc.sampled.plant.M, M_true, rtol=1e-14, atol=0)
    np.testing.assert_allclose(sc.sampled.plant.D, D_true, rtol=1e-14, atol=0)
    assert not np.any(sc.sampled.plant.D_abs) and not np.any(sc.sampled.plant.D_sq)
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc, M=M_true, D=D_true))
    _assert_agree(r, o)
    assert np.all(r.stats["time_saturated"] > 1.0)
    assert np.all(r.stats["time_rate_limited"] > 0.1)
    lim = np.array(sc.sampled.actuators.limit, dtype=float)
    assert np.abs(r.tau_applied - np.clip(r.tau_command, -lim, lim)).max() > 1e3  # lag shows
    assert np.all(np.abs(r.tau_applied) <= lim)


def test_cybership2_nonlinear_damping_coupled_mass_gauss_markov_current():
    """CyberShip II (sway-yaw coupled M, non-symmetric linear D, nonlinear damping in the
    plant, D at the operating point in the controller), Gauss-Markov current, mean wind,
    thrust limits with 0.2 s lag, 7 mm position noise, and a seeded lognormal model
    error (rel_std 0.1, read from the plant).  Measured: 9.5e-10 m, 9.1e-10 rad,
    2e-9 m/s, commands 4.6e-9 relative."""
    sc = load_scenario("realistic-cybership2", TIGHT + CALM + [
        "simulation.t_final=20.0", "model_error.rel_std=0.1", "model_error.seed=4",
    ])
    assert np.any(sc.sampled.plant.D_abs) and sc.sampled.plant.M[1, 2] != 0
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    _assert_agree(r, o)
    assert np.ptp(r.current[:, 0]) > 1e-4  # the current does vary


def test_paper_scenario_high_gain_hold_policy():
    """``paper-fig1`` (k2 = -3e6, the OCR reading, the paper's circle) on the sampled loop,
    ``dropout_policy = "hold"`` with 20 % GNSS dropouts, 1 cm / 0.002 rad noise and 0.1 s
    compass latency: the implicit gain and the clipping are active on most steps.
    Measured: 1.6e-11 m, theta 7.4e-11, 66 clipped steps."""
    sc = load_scenario("paper-fig1", TIGHT + [
        'simulation.loop="sampled"', "simulation.t_final=20.0",
        'controller.dropout_policy="hold"', "gnss.dropout=0.2", "gnss.noise_std=0.01",
        "compass.noise_std=0.002", "compass.latency=0.1",
    ])
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    _assert_agree(r, o)
    assert r.stats["n_clipped"] > 10 and r.stats["n_position_missing"] > 10


def test_heading_wrap_explicit_gain_slow_controller_mixed_thrusters():
    """A reference that turns at 0.4 rad/s (the heading crosses +-pi several times in
    20 s; compass in [-pi, pi), 30 % compass dropouts, 0.05 rad bias) with the literal
    high-gain term (``gain_form = "explicit"``, stable at k2 = -1.5), a 4 Hz controller
    fed by a 10 Hz GNSS with 0.25 s latency and a 7 Hz compass with 0.6 s latency, and
    thrusters that differ per axis: surge rate-limited without lag (a ramp, then the
    target), sway a lag without rate limit, yaw rate-limited without lag.
    Measured: 1.0e-10 m (the pose used: 1.4e-10 m)."""
    sc = load_scenario("realistic-monohull", TIGHT + CALM + [
        "simulation.t_final=20.0", "reference.velocity=[1.0, 0.5, 0.4]",
        "compass.bias=0.05", "compass.dropout=0.3", 'controller.gain_form="explicit"',
        "controller.rate=4.0", "gnss.rate=10.0", "gnss.latency=0.25", "compass.rate=7.0",
        "compass.latency=0.6", "actuators.limit=[2.5e5, 5e4, inf]",
        "actuators.time_constant=[0.0, 0.5, 0.0]", "actuators.rate_limit=[1e5, inf, 2e7]",
    ])
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    _assert_agree(r, o)
    assert np.ptp(r.eta[:, 2]) > 2 * math.pi  # turned more than a full circle
    assert np.nanmax(r.heading_measured) < math.pi and np.nanmin(r.heading_measured) >= -math.pi
    ramp = r.stats["time_rate_limited"]
    assert ramp[0] > 1.0 and ramp[1] == 0.0 and ramp[2] > 0.1, ramp


def test_sea_state_gusts_and_waves():
    """The built-in ``realistic-monohull`` unchanged (NPD gusts, JONSWAP Hs 1.5 m with
    first-order Froude-Krylov force and mean drift, current, thrusters, 0.5 m GNSS noise)
    over 10 s.  The oracle integrates the incident pressure over the box numerically.
    Measured: 3e-11 m (the oracle needs ~14 s for 20 s here, hence 10 s)."""
    sc = load_scenario("realistic-monohull", TIGHT + ["simulation.t_final=10.0"])
    assert sc.sampled.environment.waves is not None and sc.sampled.environment.wind.gusts
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    _assert_agree(r, o)
    assert np.abs(r.tau_env[:, 1]).max() > 1e4  # the sea does push


RANDOM_FORCE = ["simulation.t_final=10.0", 'simulation.engine="reference"',
                "disturbance.magnitude=[2e4, 1e4, 1e5]", "disturbance.hold=0.35"]


def test_random_force_tight_tolerance():
    """The paper's random held force (switching every 0.35 s, between ticks) at
    rtol = atol = 1e-11: the runs agree (measured 1.7e-10 m)."""
    sc = load_scenario("realistic-monohull", TIGHT + CALM + RANDOM_FORCE)
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    _assert_agree(r, o)


def test_random_force_default_tolerance():
    """At the scenario's default tolerances (rtol 1e-8, atol 1e-10) the calm-water runs
    without a random force agree with the oracle to ~1e-10 m; with it they should too.
    Bound 1e-8 m (50x the 2e-10 m measured with the force held per piece)."""
    sc = load_scenario("realistic-monohull", CALM + RANDOM_FORCE)
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    assert r.status.value == "ok"
    assert _gaps(r, o)["pos"] < 1e-8


def test_compiled_sampled_engine_when_available():
    """The compiled sampled loop, once ``simulation.engine = "fast"`` accepts
    ``simulation.loop = "sampled"`` (skipped while the scenario layer refuses it): one
    case with sensor latency and dropouts, thrusters, current, mean wind and the random
    force, held to the same bounds as the readable loop."""
    from shiptrack import ScenarioError

    try:
        sc = load_scenario("realistic-monohull", CALM + [
            'simulation.engine="fast"', "simulation.rtol=1e-11", "simulation.atol=1e-11",
            "simulation.t_final=10.0", "gnss.latency=0.15", "gnss.dropout=0.2",
            "compass.rate=25.0", "compass.dropout=0.2", "disturbance.magnitude=[2e4, 1e4, 1e5]",
            "disturbance.hold=0.35",
        ])
    except ScenarioError as exc:
        pytest.skip(f"the compiled engine does not run the sampled loop yet: {exc}")
    r = simulate(sc)
    o = ind.simulate_sampled_oracle(_spec(sc))
    _assert_agree(r, o)
