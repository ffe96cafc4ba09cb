"""The compiled sampled-data loop against its readable form, block by block and run by run.

``shiptrack.sim.compiled.sampled_kernels`` re-implements every block of
``shiptrack.sim.sampled_loop.simulate_sampled``; these tests compare each
compiled block with the readable one on seeded random inputs, whole runs
with the readable loop and with the stored regression data, and the
parallel batch driver with single runs (bit for bit).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

from shiptrack import load_scenario  # noqa: E402
from shiptrack.control.sampled import (  # noqa: E402
    ControllerStatus,
    Measurement,
    filter_step,
    sampled_command,
)
from shiptrack.model.plant import Plant  # noqa: E402
from shiptrack.sim.compiled import sampled as glue  # noqa: E402
from shiptrack.sim.compiled import sampled_kernels as K  # noqa: E402
from shiptrack.sim.compiled.blocks import atan as A  # noqa: E402
from shiptrack.sim.sampled_loop import simulate_sampled  # noqa: E402
from shiptrack.world.actuators import Actuators  # noqa: E402
from shiptrack.world.environment import (  # noqa: E402
    ConstantCurrent,
    Environment,
    GaussMarkovCurrent,
    HullBox,
    Waves,
    Wind,
    WindCoefficients,
)
from shiptrack.world.reference import Line, Sinusoid  # noqa: E402
from shiptrack.world.sensors import Compass, Gnss, SensorSuite, YawRateGyro  # noqa: E402

DATA = Path(__file__).parent / "data" / "sampled_regression.npz"


def _setup(name: str, overrides: list[str] | None = None):
    sc = load_scenario(name, overrides or [])
    s = sc.sampled
    return dict(controller=s.controller, plant=s.plant, eta0=sc.eta0, nu0=sc.nu0,
                sensors=s.sensors, actuators=s.actuators, environment=s.environment,
                options=s.options)


def _readable(run: dict):
    kw = dict(run)
    return simulate_sampled(kw.pop("controller"), kw.pop("plant"), kw.pop("eta0"),
                            kw.pop("nu0"), **kw)


def _compiled(run: dict):
    kw = dict(run)
    return glue.simulate_sampled_compiled(kw.pop("controller"), kw.pop("plant"),
                                          kw.pop("eta0"), kw.pop("nu0"), **kw)


def _spd(rng, scale):
    A = rng.normal(size=(3, 3))
    return (A @ A.T + 3 * np.eye(3)) * np.sqrt(np.outer(scale, scale))


# -- blocks --------------------------------------------------------------------------


def test_plant_acceleration_with_nonlinear_damping_and_current():
    rng = np.random.default_rng(1)
    for _ in range(20):
        plant = Plant(M=_spd(rng, [1e5, 2e5, 3e7]), D=rng.normal(size=(3, 3)) * 1e4,
                      D_abs=rng.normal(size=(3, 3, 3)) * 1e3,
                      D_sq=rng.normal(size=(3, 3, 3)) * 1e2)
        p = np.zeros(K.N_PAR)
        glue.pack_plant(p, plant)
        nu = rng.normal(size=3) * [2.0, 1.0, 0.1]
        tau = rng.normal(size=3) * [1e5, 1e5, 1e6]
        current = rng.normal(size=2)
        psi = rng.uniform(-10, 10)
        want = plant.acceleration(nu, tau, current, psi)
        got = K.plant_acceleration(*nu, *tau, *current, math.cos(psi), math.sin(psi), p)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def _env_params(env: Environment, t_final: float = 100.0):
    real = env.realise(t_final)
    p = np.zeros(K.N_PAR)
    wave, wind, cur, rfb, rfv = glue.pack_environment(p, real)
    scratch = np.empty((10, max(wave.shape[1], wind.shape[1], 1)))
    return real, p, wave, wind, cur, scratch


def test_wind_speed_and_force():
    coeff = WindCoefficients(frontal_area=26.0, lateral_area=110.0, length=32.0)
    real, p, wave, wind, cur, scratch = _env_params(
        Environment(wind=Wind(mean_speed=12.0, direction=2.1, seed=5), wind_coefficients=coeff))
    rng = np.random.default_rng(2)
    for _ in range(50):
        t = rng.uniform(0, 100)
        psi = rng.uniform(-7, 7)
        nu = rng.normal(size=3) * [3.0, 1.0, 0.1]
        speed = K.wind_speed(t, p, wind, scratch[9])
        assert speed == pytest.approx(real.wind.speed(t), rel=1e-13, abs=1e-12)
        want = real.components(t, np.array([0.0, 0.0, psi]), nu)["wind"]
        got = K.wind_force(speed, nu[0], nu[1], math.cos(psi), math.sin(psi), p)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    # the ship moving with the air: no apparent wind, no force
    c, s = math.cos(0.3), math.sin(0.3)
    w = 12.0 * np.array([math.cos(2.1), math.sin(2.1)])
    u, v = c * w[0] + s * w[1], -s * w[0] + c * w[1]
    assert K.wind_force(12.0, u, v, c, s, p) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


@pytest.mark.parametrize("band", [(None, None), (0.002, 3.0)])
def test_wave_and_drift_force(band):
    # (0.002, 3.0) rad/s puts low components on the series branch (|q L/2| < 1e-3)
    hull = HullBox(length=32.0, beam=6.5, draft=0.55)
    waves = Waves(hs=1.5, tp=6.0, direction=3.5342917, n_components=60, seed=7,
                  omega_min=band[0], omega_max=band[1])
    real, p, wave, wind, cur, scratch = _env_params(Environment(waves=waves, hull=hull))
    rng = np.random.default_rng(3)
    psis = list(rng.uniform(-7, 7, 30)) + [waves.direction, waves.direction - math.pi / 2]
    for psi in psis:  # the last two: head/following (q_y = 0) and beam seas
        t = rng.uniform(0, 100)
        x, y = rng.uniform(-500, 500, 2)
        comp = real.components(t, np.array([x, y, psi]), np.zeros(3))
        c, s = math.cos(psi), math.sin(psi)
        got = K.wave_force(t, x, y, c, s, p, wave, scratch)
        scale = np.abs(comp["wave"]).max()
        np.testing.assert_allclose(got, comp["wave"], rtol=1e-9, atol=1e-9 * scale)
        drift = K.drift_force(c, s, p)
        np.testing.assert_allclose(drift, comp["drift"][:2], rtol=1e-12,
                                   atol=1e-12 * np.abs(comp["drift"]).max())
        total = K.environment_force(t, x, y, 0.0, 0.0, c, s, p, wave, wind, scratch)
        np.testing.assert_allclose(total, real.force(t, [x, y, psi], np.zeros(3)),
                                   rtol=1e-9, atol=1e-9 * scale)


def test_sincos_matches_libm():
    x = np.concatenate((np.random.default_rng(4).uniform(-2000, 2000, 2000),
                        [0.0, -0.0, 1e-300, math.pi / 4, math.pi / 2, math.pi, 1e5]))
    for xi in x:
        s, c = K.sincos(xi)
        assert abs(s - math.sin(xi)) <= 4.5e-16 and abs(c - math.cos(xi)) <= 4.5e-16
    assert all(math.isnan(v) for v in K.sincos(math.nan) + K.sincos(math.inf))


@pytest.mark.parametrize("current", [
    ConstantCurrent(speed=0.5, direction=2.0),
    GaussMarkovCurrent(mean_speed=0.3, speed_std=0.1, time_constant=20.0, direction_std=0.3,
                       direction_time_constant=30.0, dt=1.0, seed=3),
])
def test_current_velocity(current):
    real, p, wave, wind, cur, scratch = _env_params(Environment(current=current), 50.0)
    for t in np.concatenate((np.random.default_rng(5).uniform(-5, 60, 60), [0.0, 3.0, 52.0])):
        np.testing.assert_allclose(K.current_velocity(t, p, cur), real.current_velocity(t),
                                   rtol=1e-13, atol=1e-15)


def test_actuator_segment_values_ends_kinks():
    rng = np.random.default_rng(6)
    for trial in range(40):
        limit = rng.uniform(1e4, 1e5, 3)
        rate = rng.uniform(1e4, 1e5, 3)
        T = rng.uniform(0.0, 1.0, 3)
        if trial % 4 == 1:
            rate[rng.integers(3)] = math.inf
        if trial % 4 == 2:
            T[rng.integers(3)] = 0.0
        if trial % 4 == 3:
            limit[rng.integers(3)] = math.inf
        act = Actuators(limit=limit, rate_limit=rate, time_constant=T)
        p = np.zeros(K.N_PAR)
        glue.pack_actuators(p, act)
        applied = rng.uniform(-1.2, 1.2, 3) * np.where(np.isinf(limit), 5e4, limit)
        command = rng.uniform(-2, 2, 3) * np.where(np.isinf(limit), 5e4, limit)
        dt = rng.choice([0.05, 0.1, 0.5])
        ref = act.segment(applied, command, dt)
        seg = np.zeros((5, 3))
        K.actuator_segment(applied, command, dt, p, seg)
        np.testing.assert_array_equal(seg[0], ref.start)
        np.testing.assert_array_equal(seg[1], ref.target)
        np.testing.assert_array_equal(seg[2], ref.ramp_end)
        np.testing.assert_array_equal(seg[3], ref.slope)
        np.testing.assert_array_equal(seg[4] != 0, ref.saturated)
        kinks = np.unique(seg[2][(seg[2] > 0) & (seg[2] < dt)])
        np.testing.assert_array_equal(kinks, ref.kinks)
        for sv in list(rng.uniform(0, dt, 10)) + [0.0, dt] + list(ref.kinks):
            np.testing.assert_allclose(K.actuator_value(sv, seg, p), ref(sv), rtol=1e-14,
                                       atol=1e-9)
        np.testing.assert_allclose(K.actuator_value(dt, seg, p), ref.end, rtol=1e-14, atol=1e-9)


def test_filter_step_matches_readable():
    rng = np.random.default_rng(7)
    for k2 in (-1.5, -3e6, 0.7, -0.9995, -1e-4):
        for _ in range(20):
            theta = rng.uniform(-1.5, 1.5, 3)
            e_prev = rng.normal(size=3) * [5, 5, 4]
            e_new = e_prev + rng.normal(size=3) * 0.3
            h = rng.choice([0.05, 0.1, 0.2])
            out = np.empty(3)
            A.filter_step(theta, e_prev, e_new, h, k2, out)
            want = filter_step(theta, e_prev, e_new, h, k2)
            np.testing.assert_allclose(out, want, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("gain_form", ["implicit", "explicit"])
def test_sampled_command_both_gain_forms(gain_form):
    rng = np.random.default_rng(8)
    for k2 in (-1.5, -3e6, 0.4):
        for _ in range(15):
            M = _spd(rng, [3e5, 4e5, 5e7])
            D = _spd(rng, [1e4, 2e4, 1e6])
            psi = rng.uniform(-7, 7)
            e = rng.normal(size=3) * [5, 5, 1]
            e[2] = math.remainder(e[2], 2 * math.pi)
            theta = rng.uniform(-1.5, 1.5, 3)
            vd, ad = rng.normal(size=3), rng.normal(size=3) * 0.1
            h = 0.1
            want = sampled_command(M, D, psi, e, theta, k2, vd, ad, h, gain_form)
            out = np.empty(3)
            A.sampled_command(M.ravel(), D.ravel(), psi, e, theta, k2, vd, ad, h,
                              gain_form == "explicit", out)
            np.testing.assert_allclose(out, want, rtol=1e-9, atol=1e-10 * np.abs(want).max())


_CS = {ControllerStatus.WAITING: A.CS_WAITING, ControllerStatus.OK: A.CS_OK,
       ControllerStatus.FILTER_SINGULAR: A.CS_FILTER_SINGULAR,
       ControllerStatus.NON_FINITE: A.CS_NON_FINITE}


@pytest.mark.parametrize("dropout_policy,singular_policy,gain_form,k2,reference", [
    ("predict", "clip", "implicit", -1.5, "line"),
    ("hold", "clip", "explicit", -1.5, "sinusoid"),
    ("predict", "stop", "implicit", -10.0, "line"),
    ("hold", "clip", "implicit", -3e6, "sinusoid"),
])
def test_controller_step_sequence(dropout_policy, singular_policy, gain_form, k2, reference):
    base = load_scenario("realistic-monohull").sampled.controller
    ref = base.reference if reference == "line" else Sinusoid(
        amplitude=[10.0, 10.0, 0.5], omega=[0.3, 0.3, 0.3], phase=[0.0, math.pi / 2, 0.0])
    ctrl = dataclasses.replace(
        base, reference=ref, dropout_policy=dropout_policy, singular_policy=singular_policy,
        gain_form=gain_form, controller=dataclasses.replace(base.controller, k2=k2))
    form = A.form(ctrl)  # the compiled form the loop runs (shiptrack.blocks.CompiledForm)
    p = form.params
    cs = form.initial_state.copy()
    assert cs.shape == (form.state_size,) and np.isnan(cs[A.C_T:A.C_THETA]).all()
    y = np.empty(13)
    state = ctrl.initial_state()
    rng = np.random.default_rng(9)
    offset = np.array([-8.0, 5.0, 0.4])
    command = np.empty(3)
    statuses = set()
    for n in range(120):
        t = n * ctrl.period
        true = ref.evaluate(t)[0] + offset * math.exp(-0.05 * t) + rng.normal(size=3) * 0.2
        pos = None if (n == 0 or rng.random() < 0.25) else true[:2]
        hdg = None if rng.random() < 0.25 else float(math.remainder(true[2] + 3.0, 2 * math.pi))
        want, state = ctrl.step(state, Measurement(pos, hdg), t)
        y[:2] = pos if pos is not None else np.nan  # NaN: a missing channel
        y[2] = hdg if hdg is not None else np.nan
        y[3:] = np.nan  # no gyro; the law evaluates its own reference
        new = np.empty(form.state_size)
        form.function(cs, y, t, p, command, new)
        cs = new
        statuses.add(state.status)
        assert int(cs[A.C_STATUS]) == _CS[state.status]
        assert cs[A.C_END] == (K.END_SINGULAR if state.status == ControllerStatus.FILTER_SINGULAR
                               else K.END_T_FINAL)
        scale = max(np.abs(want).max(), 1.0)
        np.testing.assert_allclose(command, want, rtol=1e-8, atol=1e-9 * scale)
        np.testing.assert_allclose(cs[A.C_THETA:A.C_THETA + 3], state.theta, rtol=1e-10,
                                   atol=1e-11)
        np.testing.assert_allclose(cs[A.C_ETA:A.C_ETA + 3], state.eta, rtol=1e-12, atol=1e-9)
        counts = (state.n_steps, state.n_clipped, state.n_position_missing,
                  state.n_heading_missing)
        assert tuple(int(c) for c in cs[A.C_NSTEPS:A.C_NSTEPS + 4]) == counts
    if singular_policy == "stop":
        assert ControllerStatus.FILTER_SINGULAR in statuses
    else:
        assert ControllerStatus.OK in statuses


def test_sensor_latest_and_read_with_compass_wrapping():
    gnss = Gnss(rate=5.0, latency=0.25, noise_std=0.5, bias=0.3, random_walk=0.01,
                dropout=0.3, seed=4)
    compass = Compass(rate=20.0, latency=0.1, noise_std=0.01, bias=0.05, random_walk=0.001,
                      dropout=0.2, burst_length=3.0, seed=5)
    rng = np.random.default_rng(10)
    for sensor in (gnss, compass):
        real = sensor.realise(30.0)
        n = real.times.size
        sens = np.zeros((7, n))
        glue.pack_sensor(real, sens)
        for _ in range(200):
            t = round(rng.uniform(0, 30), 1)
            after = int(rng.integers(-1, n))
            want = real.latest(t, after=after)
            got = K.sensor_latest(sens[1], sens[6], n, t, after)
            assert got == (-1 if want is None else want)
        out = np.empty(2)
        for k in rng.integers(0, n, 50):
            truth = (np.array([math.pi - 1e-3]) if sensor is compass
                     else rng.uniform(-100, 100, 2))
            K.sensor_value(sens, int(k), sensor.dim, sensor.wraps, truth, out)
            np.testing.assert_allclose(out[:sensor.dim], sensor.read(real, int(k), truth),
                                       rtol=0, atol=1e-15)
            if sensor is compass:
                assert -math.pi <= out[0] < math.pi


def test_covers_uses_exact_types():
    run = _setup("realistic-monohull")
    assert glue.covers(run["controller"], run["plant"], run["sensors"], run["actuators"],
                       run["environment"]) is None

    @dataclasses.dataclass(frozen=True, eq=False)
    class MyGnss(Gnss):
        def read(self, realisation, k, truth):  # pragma: no cover - never called
            return super().read(realisation, k, truth) * 0

    sensors = SensorSuite(gnss=MyGnss(), compass=Compass())
    reason = glue.covers(run["controller"], run["plant"], sensors, None, None)
    assert reason is not None and "MyGnss" in reason
    with pytest.raises(TypeError, match="MyGnss"):
        glue.simulate_sampled_compiled(run["controller"], run["plant"], run["eta0"],
                                       run["nu0"], sensors=sensors)
    with pytest.raises(ValueError, match="readable loop only"):
        glue.simulate_sampled_compiled(
            run["controller"], run["plant"], run["eta0"], run["nu0"],
            options=dataclasses.replace(run["options"], method="Radau"))


# -- whole runs ----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["realistic-monohull", "realistic-cybership2"])
def test_builtin_scenarios_match_readable_loop_over_60_s(name):
    run = _setup(name, ["simulation.t_final=60.0"])
    ref = _readable(run)
    res = _compiled(run)
    assert res.status is ref.status and res.message == ref.message
    np.testing.assert_array_equal(res.t, ref.t)
    assert np.abs(res.eta[:, :2] - ref.eta[:, :2]).max() < 1e-5
    assert np.abs(res.eta[:, 2] - ref.eta[:, 2]).max() < 1e-6
    np.testing.assert_array_equal(res.saturated, ref.saturated)
    np.testing.assert_array_equal(np.isnan(res.position_measured),
                                  np.isnan(ref.position_measured))
    assert set(ref.stats) <= set(res.stats) and res.stats["engine"] == "compiled"
    for key, value in ref.stats.items():
        if key in ("time_saturated", "time_rate_limited"):
            np.testing.assert_allclose(res.stats[key], value, rtol=1e-5, atol=1e-6)
        elif key not in ("engine", "nfev"):
            assert res.stats[key] == value, key
    assert set(res.signals) == set(ref.signals)
    np.testing.assert_allclose(res.signals["theta"], ref.signals["theta"], atol=1e-6)
    assert 0 < res.stats["nfev"] < ref.stats["nfev"]


def _random_overrides(seed: int, t_final: float) -> tuple[str, list[str]]:
    rng = np.random.default_rng(seed)
    base = ("realistic-monohull", "realistic-cybership2")[seed % 2]
    s = 1.0 if seed % 2 == 0 else 1.0 / 70.0  # length scale of the base scenario
    ov = [
        f"simulation.t_final={t_final}",
        f"controller.k2={-rng.uniform(0.8, 3.0):.4f}",
        f"controller.rate={rng.choice([5.0, 10.0, 20.0])}",
        f'controller.dropout_policy="{rng.choice(["predict", "hold"])}"',
        f'controller.gain_form="{"explicit" if rng.random() < 0.25 else "implicit"}"',
        f"gnss.rate={rng.choice([5.0, 10.0, 20.0])}",
        f"gnss.latency={rng.uniform(0.0, 0.3):.3f}",
        f"gnss.dropout={rng.uniform(0.0, 0.3):.3f}",
        f"gnss.bias={rng.uniform(-0.5, 0.5) * s:.5f}",
        f"gnss.random_walk={rng.uniform(0.0, 0.02) * s:.6f}",
        f"gnss.seed={int(rng.integers(1000))}",
        f"compass.rate={rng.choice([10.0, 20.0])}",
        f"compass.latency={rng.uniform(0.0, 0.2):.3f}",
        f"compass.dropout={rng.uniform(0.0, 0.2):.3f}",
        f"compass.bias={rng.uniform(-0.01, 0.01):.5f}",
        f"compass.random_walk={rng.uniform(0.0, 0.002):.5f}",
        f"compass.seed={int(rng.integers(1000))}",
        f"waves.hs={rng.uniform(0.5, 2.5) * s:.4f}",
        f"waves.tp={rng.uniform(5.0, 9.0) * math.sqrt(s):.4f}",
        f"waves.direction={rng.uniform(-math.pi, math.pi):.4f}",
        f"waves.seed={int(rng.integers(1000))}",
        f"wind.seed={int(rng.integers(1000))}",
        f"model_error.m_scale={rng.uniform(0.8, 1.25):.3f}",
        f"model_error.d_scale={rng.uniform(0.7, 1.4):.3f}",
        f"model_error.rel_std={rng.uniform(0.0, 0.1):.3f}",
        f"model_error.seed={int(rng.integers(1000))}",
    ]
    return base, ov


_FIG2_SAMPLED = ("paper-fig2", ['simulation.loop="sampled"', "simulation.t_final=5.0",
                                 "controller.k2=-10.0"])


@pytest.mark.parametrize("seed", [0, 1, 2, 3, "fig2"])
def test_randomised_scenarios_match_readable_loop(seed):
    # "fig2": the paper's random held force (switches inside the ticks), ideal sensors
    base, ov = _FIG2_SAMPLED if seed == "fig2" else _random_overrides(seed, 10.0)
    run = _setup(base, ov)
    ref = _readable(run)
    res = _compiled(run)
    assert res.status is ref.status and res.message == ref.message
    np.testing.assert_array_equal(res.t, ref.t)
    assert np.abs(res.eta[:, :2] - ref.eta[:, :2]).max() < 1e-5
    np.testing.assert_array_equal(np.isnan(res.position_measured),
                                  np.isnan(ref.position_measured))
    for key in ("n_clipped", "n_position_missing", "n_heading_missing"):
        assert res.stats[key] == ref.stats[key]


def test_fast_delayed_sensors_and_gyro():
    # samples between ticks (25, 40, 50 Hz at a 10 Hz controller) read after odd latencies:
    # the compiled loop records the true state when a step lands on a sample instant
    run = _setup("realistic-monohull", ["simulation.t_final=6.0"])
    run["sensors"] = SensorSuite(
        gnss=Gnss(rate=25.0, latency=0.13, noise_std=0.3, dropout=0.2, seed=11),
        compass=Compass(rate=50.0, latency=0.07, noise_std=0.005, seed=12),
        gyro=YawRateGyro(rate=40.0, latency=0.05, noise_std=0.001, bias=0.002, seed=13))
    ref = _readable(run)
    res = _compiled(run)
    assert res.status is ref.status
    assert np.abs(res.eta[:, :2] - ref.eta[:, :2]).max() < 1e-6
    for f in ("position_measured", "heading_measured", "yaw_rate_measured"):
        a, b = getattr(res, f), getattr(ref, f)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-8, err_msg=f)
    assert np.isfinite(res.yaw_rate_measured).sum() > 40


@pytest.mark.parametrize("method", ["DOP853", "RK45", "RK23"])
def test_defaults_and_other_pairs(method):
    # no sensors (ideal), no actuators (held command applied exactly), calm water
    run = _setup("realistic-monohull", ["simulation.t_final=5.0"])
    run.update(sensors=None, actuators=None, environment=None,
               options=dataclasses.replace(run["options"], method=method))
    ref = _readable(run)
    res = _compiled(run)
    assert res.status is ref.status and res.message == ref.message
    assert res.stats["method"] == method
    assert np.abs(res.eta[:, :2] - ref.eta[:, :2]).max() < 1e-5
    np.testing.assert_allclose(res.tau_applied, res.tau_command, rtol=0, atol=0)
    assert not res.saturated.any() and np.all(res.tau_env == 0.0)


def test_recorded_reference_and_observer():
    run = _setup("realistic-monohull", ["simulation.t_final=5.0"])
    run["reference"] = Line(start=[1.0, -2.0, 0.1], velocity=[1.5, 0.2, 0.0])
    ref = _readable(run)
    res = _compiled(run)
    np.testing.assert_allclose(res.eta_d, ref.eta_d, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(res.e, ref.e, rtol=0, atol=1e-6)
    assert np.abs(res.eta[:, :2] - ref.eta[:, :2]).max() < 1e-5
    run["observer"] = object()
    with pytest.raises(TypeError, match="observer"):
        _compiled(run)


@pytest.mark.parametrize("bound", ["speed_bound", "divergence_bound", "non_finite"])
def test_divergence_statuses_and_messages(bound):
    if bound == "non_finite":  # k2 > 0: exp(k2 h) overflows in the filter step
        run = _setup("realistic-monohull", ["simulation.t_final=2.0", "controller.k2=1e4"])
    else:
        run = _setup("realistic-monohull", ["simulation.t_final=20.0"])
        value = 2.05 if bound == "speed_bound" else 5.0
        run["options"] = dataclasses.replace(run["options"], **{bound: value})
    ref = _readable(run)
    res = _compiled(run)
    assert ref.status.value == "diverged"
    assert res.status is ref.status and res.message == ref.message
    np.testing.assert_array_equal(res.t, ref.t)


_STORED = np.load(DATA, allow_pickle=False)
_META = json.loads(str(_STORED["meta"]))


@pytest.mark.parametrize("name", sorted(_META["cases"]))
def test_stored_regression_data(name):
    """Same status, message, tick times, clip counts and saturation; positions close.

    Achieved (DOP853 at each case's tolerances): at most 3.3e-8 m
    (``realistic-cybership2``, rtol = 1e-8, positions up to 12 m), 5e-10 m for
    the 200 s monohull, 1e-12 m for the 20-40 s cases.  Not rounding-level:
    both loops integrate to the same tolerance with different step sequences
    (the readable loop restarts ``solve_ivp`` on every piece, the compiled one
    keeps its step size), so they agree to the integration error; 1e-7 m
    bounds that.  ``fig2-sampled`` differs more (2.1e-6 m) because the stored
    data carry the old loop's random-force lookup at piece ends, which the
    readable loop has since fixed (``tests/test_sampled_regression.py``); the
    compiled loop matches the fixed readable loop to about 1e-11 m.
    """
    case = _META["cases"][name]
    res = _compiled(_setup(case["base"], case["overrides"]))
    assert res.status.value == case["status"]
    assert res.message == case["message"]
    np.testing.assert_array_equal(res.t, _STORED[f"{name}/t"])
    gap = np.abs(res.eta[:, :2] - _STORED[f"{name}/eta"][:, :2]).max()
    assert gap < (5e-6 if name == "fig2-sampled" else 1e-7), gap
    assert res.stats["n_clipped"] == case["n_clipped"]
    np.testing.assert_array_equal(res.saturated, _STORED[f"{name}/saturated"])
    np.testing.assert_array_equal(np.isnan(res.position_measured),
                                  np.isnan(_STORED[f"{name}/position_measured"]))


def test_batch_driver_is_bit_identical_to_single_runs():
    runs = [_setup(*_random_overrides(seed, 6.0)) for seed in (10, 11, 12)]
    runs.append(_setup("realistic-monohull", ["simulation.t_final=4.0"]))
    singles = [_compiled(r) for r in runs]
    batch = glue.simulate_sampled_many(runs, parallel=True)
    fields = ("t", "eta", "nu", "eta_d", "e", "position_measured", "heading_measured",
              "yaw_rate_measured", "eta_used", "theta", "tau_command", "tau_applied",
              "tau_env", "current", "saturated")
    for one, many in zip(singles, batch):
        assert one.status is many.status and one.message == many.message
        for f in fields:
            np.testing.assert_array_equal(getattr(one, f), getattr(many, f), err_msg=f)
        assert one.stats["nfev"] == many.stats["nfev"]
    # the same batch in two chunks, into one set of preallocated outputs
    packs = [glue.pack_run(*(r[k] for k in ("controller", "plant", "eta0", "nu0")),
                           **{k: r[k] for k in ("sensors", "actuators", "environment",
                                                "options")}) for r in runs]
    chunked = glue.stack_runs(packs)
    glue.run_packed(chunked, rows=slice(0, 2))
    assert np.isnan(chunked["out"][2:]).all()
    glue.run_packed(chunked, rows=slice(2, None))
    for i, one in enumerate(singles):
        res = glue.unpack_result(chunked, i, packs[i])
        for f in fields:
            np.testing.assert_array_equal(getattr(one, f), getattr(res, f), err_msg=f)
