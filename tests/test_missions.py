"""Missions (docs/missions.md): paths, speed profiles, the reference model, validation,
metrics, and a mission through the loops and through compare."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shiptrack.io.scenario import load_scenario, scenario_from_dict
from shiptrack.io.schema import ScenarioError
from shiptrack.world.mission import (
    BUMP_AREA,
    mission_metrics,
    path_errors,
    path_reference,
    plan_path,
    project,
    reference_model,
    setpoint_reference,
)

WP = [[0.0, 0.0], [150.0, 0.0], [150.0, 60.0], [60.0, 120.0]]
SPEED, ACCEL, LAT, RADIUS = 2.0, 0.05, 0.1, 15.0


@pytest.fixture(scope="module")
def plan():
    return plan_path(WP, SPEED, ACCEL, LAT, RADIUS)


@pytest.fixture(scope="module")
def ref(plan):
    return path_reference(plan, 10.0)


def test_bump_area_is_its_integral():
    x = np.linspace(0.0, 1.0, 200_001)
    assert np.trapezoid(64 * x**3 * (1 - x) ** 3, x) == pytest.approx(BUMP_AREA, rel=1e-9)


def test_path_is_continuous_up_to_curvature_across_joins(plan):
    """Position, tangent and curvature (and its slope) agree on both sides of every join."""
    eps = 1e-7
    for seg in plan.segments[1:]:
        s0 = seg[1]
        p0, c0, k0, d0 = plan.at([s0 - eps])
        p1, c1, k1, d1 = plan.at([s0 + eps])
        assert np.hypot(*(p1 - p0)[0]) < 3 * eps
        assert abs(c1[0] - c0[0]) < 1e-6
        assert abs(k1[0] - k0[0]) < 1e-6
        assert abs(d1[0] - d0[0]) < 1e-6
    # the tangent is the derivative of the position (central differences, independent)
    s = np.linspace(1.0, plan.length - 1.0, 4001)
    h = 1e-4
    pp, _, _, _ = plan.at(s + h)
    pm, _, _, _ = plan.at(s - h)
    _, chi, kap, _ = plan.at(s)
    tangent = (pp - pm) / (2 * h)
    assert np.abs(tangent - np.column_stack([np.cos(chi), np.sin(chi)])).max() < 1e-6
    _, cp, _, _ = plan.at(s + h)
    _, cm, _, _ = plan.at(s - h)
    assert np.abs((cp - cm) / (2 * h) - kap).max() < 1e-6


def test_turns_end_on_the_next_leg_and_cut_corners_by_the_stated_distance(plan):
    wp = np.array(WP)
    for j, seg in enumerate(s for s in plan.segments if s[0] == "turn"):
        turn = seg[3]
        end = turn.position(np.array([turn.length]))[0]
        leg = wp[j + 2] - wp[j + 1]
        rel = end - wp[j + 1]
        assert abs(rel[0] * leg[1] - rel[1] * leg[0]) / np.hypot(*leg) < 1e-9  # on the leg
        assert float(turn.heading(np.array([turn.length]))[0]) == pytest.approx(
            math.atan2(leg[1], leg[0]), abs=1e-12)
        # the corner-cutting distance: the nearest path point to the waypoint (Brent)
        from scipy.optimize import minimize_scalar

        def dist(x, j=j):
            return float(np.hypot(*(plan.at([x])[0][0] - wp[j + 1])))

        best = minimize_scalar(dist, bounds=(seg[1], seg[1] + seg[2]), method="bounded",
                               options={"xatol": 1e-9})
        assert best.fun == pytest.approx(plan.corner_cut[j], abs=1e-8)
    # the path starts and ends on the first and last waypoints
    assert np.allclose(plan.at([0.0])[0][0], wp[0]) and np.allclose(
        plan.at([plan.length])[0][0], wp[-1], atol=1e-9)


def test_reference_speed_equals_the_profile_and_respects_the_limits(plan, ref):
    t = np.linspace(0.0, plan.duration, 20_001)
    eta, v, a = ref.evaluate_many(t)
    s, u, du = plan.speed(t)
    assert np.abs(np.hypot(v[:, 0], v[:, 1]) - u).max() < 1e-6
    # finite differences of the interpolated position give the same speed (independent)
    h = 1e-3
    ep, _, _ = ref.evaluate_many(t[1:-1] + h)
    em, _, _ = ref.evaluate_many(t[1:-1] - h)
    fd = np.hypot(*((ep - em)[:, :2] / (2 * h)).T)
    assert np.abs(fd - u[1:-1]).max() < 1e-5
    _, _, kap, _ = plan.at(s)
    assert u.max() <= SPEED * (1 + 1e-12)
    assert (u**2 * np.abs(kap)).max() <= LAT * (1 + 1e-9)
    assert np.abs(du).max() <= ACCEL * (1 + 1e-9)
    assert np.abs(du).max() >= ACCEL * 0.999  # the ramps use the limit
    # the reference's acceleration is continuous: no jump between neighbouring samples
    dt = t[1] - t[0]
    assert np.abs(np.diff(a, axis=0)).max() < 50 * dt * 0.05
    # the time parameterisation: ds/dt = U (arc length, |p'(s)| = 1)
    assert np.abs(np.gradient(s, t)[5:-5] - u[5:-5]).max() < 1e-4


def test_headings_per_waypoint_blend_smoothly_and_are_reached_at_the_waypoints(plan):
    heads = [0.0, 1.0, -3.0, 3.0]
    ref = path_reference(plan, 10.0, headings=heads)
    t = np.linspace(0.0, plan.duration, 40_001)
    eta, v, a = ref.evaluate_many(t)
    s, _, _ = plan.speed(t)
    for k, b in enumerate(plan.leg_bounds[1:-1], start=1):  # the middle of each turn
        i = int(np.argmin(np.abs(s - b)))
        expected = heads[0] + sum(math.remainder(heads[j + 1] - heads[j], 2 * math.pi)
                                  for j in range(k))
        assert eta[i, 2] == pytest.approx(expected, abs=1e-3)
    # 0 -> 1 (+1), 1 -> -3 (+2.283, the short way), -3 -> 3 (-0.283, through pi): 3 in all
    assert eta[-1, 2] == pytest.approx(1.0 + (2 * math.pi - 4.0) + (6.0 - 2 * math.pi),
                                       abs=1e-9)
    dt = t[1] - t[0]
    # psi_d' and psi_d'' are the derivatives of psi_d (central differences), continuous
    assert np.abs(np.gradient(eta[:, 2], dt)[2:-2] - v[2:-2, 2]).max() < 1e-5
    assert np.abs(np.gradient(v[:, 2], dt)[2:-2] - a[2:-2, 2]).max() < 1e-5
    assert np.abs(np.diff(a[:, 2])).max() < 1e-4
    sc = scenario_from_dict({**MISSION, "mission.heading": "waypoints",
                             "mission.waypoints": [[0.0, 0.0, 0.5], [8.0, 0.0], [8.0, 6.0, 2.0]]})
    assert sc.reference.evaluate(0.0)[0][2] == pytest.approx(0.5)
    assert sc.reference.evaluate(1e4)[0][2] == pytest.approx(2.0)


def test_tabulated_bounds_are_the_suprema_of_the_interpolant(ref):
    t = np.linspace(0.0, ref.t_end, 200_001)
    _, v, a = ref.evaluate_many(t)
    dense = (np.linalg.norm(v, axis=1).max(), np.abs(v[:, 2]).max(),
             np.linalg.norm(a, axis=1).max())
    exact = (ref.max_speed, ref.max_yaw_rate, ref.max_accel)
    for d, e in zip(dense, exact, strict=True):
        assert d <= e * (1 + 1e-12) and e <= d * (1 + 1e-4)
    assert ref.max_yaw_rate == pytest.approx(math.sqrt(LAT * RADIUS) / RADIUS, rel=1e-6)
    from shiptrack.control.certificate import ReferenceBounds

    b = ReferenceBounds.of(ref)
    assert (b.max_speed, b.max_yaw_rate, b.max_accel) == exact
    from shiptrack.control.certificate import certify
    from shiptrack.world import vessel_library

    cert = certify(vessel_library.load("cybership2").vessel(), ref, n_grid=256)
    assert cert.bounds == b and cert.threshold < 0


def test_reference_model_matches_its_closed_form_step_response():
    """Linear regime (limits far away): w^3 / (s + w)^3 for zeta = 1, and scipy's
    simulation of w^3 / ((s + w)(s^2 + 2 zeta w s + w^2)) for zeta = 0.6.  The scheme is
    second order (docs/missions.md): the error is below (w h)^2 and quarters when the
    step halves."""
    from scipy import signal

    w = 0.3
    for zeta in (1.0, 0.6):
        errors = []
        for h in (0.1, 0.05):
            t = np.arange(0.0, 40.0 + 1e-9, h)
            eta, v, a = reference_model(lambda _t: [2.0, -1.0, 0.5], t, [0.0, 0.0, 0.0], w,
                                        zeta, 1e3, 1e3)
            if zeta == 1.0:
                x = w * t
                expected = 1 - np.exp(-x) * (1 + x + x**2 / 2)
            else:
                sys = signal.lti([w**3], np.polymul([1, w], [1, 2 * zeta * w, w * w]))
                _, expected = signal.step(sys, T=t)
            err = max(np.abs(eta[:, i] - r * expected).max() / abs(r)
                      for i, r in enumerate((2.0, -1.0, 0.5)))
            assert err < (w * h) ** 2
            errors.append(err)
        assert 3.5 < errors[0] / errors[1] < 4.5


def test_reference_model_respects_its_saturation_and_stays_smooth():
    ref = setpoint_reference([[0.0, 0.0, 0.0], [40.0, -40.0, 1.0]], hold=10.0, t_final=300.0,
                             omega=0.2, zeta=1.0, v_max=[0.3, 0.2, 0.01],
                             a_max=[0.02, 0.03, 0.001])
    t = np.linspace(0.0, 300.0, 30_001)
    eta, v, a = ref.evaluate_many(t)
    for i, (vm, am) in enumerate(((0.3, 0.02), (0.2, 0.03), (0.01, 0.001))):
        assert np.abs(v[:, i]).max() <= vm * (1 + 1e-6)
        assert np.abs(v[:, i]).max() >= vm * 0.98  # the limit is reached, not avoided
        assert np.abs(a[:, i]).max() <= am * (1 + 1e-6)
    # the acceleration is continuous: Lipschitz with the model's largest jerk,
    # w^3 |step| + (2 zeta + 1) (w^2 v_max + w a_max) (largest over the axes)
    w = 0.2
    jerk = w**3 * 40.0 + 3 * (w * w * 0.3 + w * 0.03)
    assert (np.abs(np.diff(a, axis=0)) / (t[1] - t[0])).max() <= jerk
    assert ref.max_accel <= math.sqrt(0.02**2 + 0.03**2 + 0.001**2) * (1 + 1e-12)
    assert np.allclose(eta[-1], [40.0, -40.0, 1.0], atol=1e-3)


def test_reference_model_turns_the_short_way_across_pi():
    a, b = math.radians(170.0), math.radians(-170.0)
    ref = setpoint_reference([[0.0, 0.0, a], [0.0, 0.0, b]], hold=5.0, t_final=200.0,
                             omega=0.3, zeta=1.0, v_max=[1, 1, 0.1], a_max=[1, 1, 0.05])
    psi = ref.evaluate_many(np.linspace(0.0, 200.0, 2001))[0][:, 2]
    assert psi[-1] == pytest.approx(a + math.radians(20.0), abs=1e-4)  # through +pi
    assert np.all(np.diff(psi) >= -1e-12)  # never the long way round
    assert float(np.abs(np.diff(psi)).max()) < 0.01  # continuous: no 2 pi jump


def test_cross_and_along_track_errors_against_hand_geometry():
    """An L-shaped path, north then east: a point 3 m east of the northbound leg is 3 m
    to starboard; 2 m west, -2 m; a point 4 m south of the eastbound leg (starboard of
    east is south) is +4 m; along-track is the arc length minus the reference's."""
    p = plan_path([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]], 2.0, 0.05, 0.1, 10.0)
    T = 100.0 - p.segments[1][3].start[0]  # the tangent length of the one turn
    pts = np.array([[50.0, 3.0], [30.0, -2.0], [96.0, 70.0]])
    s, e_c = project(p, pts)
    assert e_c == pytest.approx([3.0, -2.0, 4.0], abs=1e-9)
    arc = p.length - 30.0  # the point (96, 70) projects to (100, 70): 30 m before the end
    assert s == pytest.approx([50.0, 30.0, arc], abs=1e-9)
    e2, ea, _ = path_errors(p, pts, s_d=[45.0, 30.0, arc])
    assert e2 == pytest.approx([3.0, -2.0, 4.0], abs=1e-6)
    assert ea == pytest.approx([5.0, 0.0, 0.0], abs=1e-6)
    assert 0 < T < 100
    # the metric: a ship held 3 m to starboard on the first leg
    ref = path_reference(p, 10.0)
    t = np.linspace(0.0, 20.0, 201)
    e, _, _ = ref.evaluate_many(t)
    ship = e + [0.0, 3.0, 0.0]
    m = mission_metrics(ref, t, ship, transient=0.0, radius=1.0, heading_band=0.1)
    assert m["cross_track_rms"] == pytest.approx(3.0, abs=1e-9)
    assert m["along_track_rms"] == pytest.approx(0.0, abs=1e-6)
    assert math.isnan(m["time_to_complete"])


MISSION = {
    "vessel.preset": "cybership2",
    "mission.waypoints": [[0.0, 0.0], [8.0, 0.0], [8.0, 6.0]],
    "mission.speed": 0.3, "mission.accel": 0.05, "mission.lateral_accel": 0.05,
    "mission.turn_radius": 1.0,
    "initial.eta": [0.0, 0.0, 0.0], "controller.k2": -3.0,
    "simulation.t_final": 30.0,
}


@pytest.mark.parametrize("change, key", [
    ({"mission.waypoints": [[0.0, 0.0]]}, "mission.waypoints"),
    ({"mission.waypoints": [[0.0, 0.0], [0.0, 0.0], [5.0, 0.0]]}, "mission.waypoints"),
    ({"mission.turn_radius": 5.0}, "mission.turn_radius"),
    ({"reference.type": "line"}, "reference.type"),
    ({"mission.hold": 10.0}, "mission.hold"),
    ({"mission.waypoints": [[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]]}, "mission.waypoints"),
    ({"mission.waypoints": "north"}, "mission.waypoints"),
    ({"mission.speed": 1e-6}, "mission.speed"),
    # (simulation.engine = "fast" on a continuous-loop mission is no longer refused: the
    # compiled continuous loop reads the table, tests/test_compiled_continuous_missions.py)
])
def test_bad_missions_name_the_key(change, key):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({**MISSION, **change})
    assert err.value.where == key


def test_cli_exit_2_and_did_you_mean(tmp_path, capsys):
    from shiptrack.cli import main

    path = tmp_path / "m.toml"
    path.write_text('[mission]\nwaypoints = [[0.0, 0.0], [10.0, 0.0]]\nsped = 1.0\n')
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "did you mean 'mission.speed'" in capsys.readouterr().err
    path.write_text('[mission]\nwaypoints = [[0.0, 0.0], [10.0, 0.0], [10.0, 3.0]]\n'
                    'turn_radius = 50.0\n')
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "mission.turn_radius" in capsys.readouterr().err


def test_a_mission_flies_on_both_loops(tmp_path):
    from shiptrack import simulate
    from shiptrack.sim.metrics import evaluate
    from shiptrack.sim.plotting import PlotData, write_figures

    sc = scenario_from_dict(MISSION)
    res = simulate(sc)
    assert res.status.value == "ok"
    assert np.abs(res.e[-50:, :2]).max() < 0.05
    sampled = scenario_from_dict({**MISSION, "simulation.loop": "sampled",
                                  "simulation.t_final": 20.0})
    res2 = simulate(sampled)
    assert res2.status.value == "ok"
    assert np.abs(res2.e[:, :2]).max() < 0.1
    m = evaluate(res2)
    assert 0 <= m["cross_track_rms_m"] <= m["cross_track_max_m"] < 0.1
    assert m["corner_error_position_m"] is None  # a path, not set-points
    data = PlotData.of(res2)
    assert data.waypoints.shape == (3, 2) and len(data.switches) == 2
    assert set(data.leg[data.leg >= 0]) <= {0, 1}
    names = {p.name for p in write_figures(data, tmp_path)}
    assert {"track.png", "cross-track.png"} <= names


def test_builtin_missions_load_with_their_stated_numbers():
    survey = load_scenario("survey-lawnmower")
    plan = survey.reference.mission
    assert plan.turn_speed == pytest.approx(math.sqrt(0.1 * 20.0))
    assert plan.corner_cut == pytest.approx(np.full(4, plan.corner_cut[0]))
    assert 9.0 < plan.corner_cut[0] < 11.0  # "cuts its corner by 10 m"
    assert plan.duration < survey.options.t_final
    box = load_scenario("dp-box")
    sp = box.reference.mission.setpoints
    assert sp.shape == (5, 3) and box.reference.mission.duration == box.options.t_final


def test_compare_against_names_the_row():
    from shiptrack.studies.compare import compare

    with pytest.raises(ScenarioError) as err:
        compare("paper-fig1", ["atan-output", "pd-fullstate"], against="pid-fullstate",
                overrides={"simulation.t_final": 1.0})
    assert err.value.where == "--against"
    comp = compare("paper-fig1", ["atan-output", "pd-fullstate"], against="pd-fullstate",
                   overrides={"simulation.t_final": 1.0}, figures=False)
    assert comp.reference == "pd-fullstate"
    assert "--against pd-fullstate" in comp.command()


def test_a_mission_through_a_sweep(tmp_path):
    """A grid over mission.speed on a continuous-loop mission file: every point runs, and
    its rows carry the mission metrics (the ship stays on the path)."""
    import shiptrack.sweep as sweep

    lines = ["[vessel]", 'preset = "cybership2"', "[mission]",
             "waypoints = [[0.0, 0.0], [8.0, 0.0], [8.0, 6.0]]", "accel = 0.05",
             "lateral_accel = 0.05", "turn_radius = 1.0", "[controller]", "k2 = -3.0",
             "[initial]", "eta = [0.0, 0.0, 0.0]", "[simulation]", "t_final = 8.0",
             "output_dt = 0.1", "[report]", "transient = 1.0"]
    (tmp_path / "m.toml").write_text("\n".join(lines) + "\n")
    (tmp_path / "s.toml").write_text(
        'base = "m.toml"\nseeds = 1\nmetrics = ["cross_track", "along_track"]\n'
        '[grid]\n"mission.speed" = [0.2, 0.3]\n')
    sweep.run(tmp_path / "s.toml", tmp_path / "out", workers=1, progress=False)
    df = sweep.load(tmp_path / "out").sort_values("mission.speed")
    assert list(df["mission.speed"]) == [0.2, 0.3]
    assert (df["status"] == "ok").all()
    assert (df["cross_track_rms_m"] < 0.05).all() and (df["along_track_rms_m"] < 0.05).all()
