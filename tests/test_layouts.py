"""Built-in thruster layouts, their validation, budgets, per-thruster metrics and figure.

Expected numbers are written by hand from the sources (MSS ``osv.m`` and
``SIMosv.m``, the Python Vehicle Simulator's ``otter.py``, Skjetne et al. 2004 for
CyberShip II, MSS ``SIMsupply.m``), never produced by the code under test.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import shiptrack
from shiptrack.io.report import summarize
from shiptrack.io.scenario import builtin_text
from shiptrack.io.schema import ScenarioError
from shiptrack.sim import plotting, thruster_metrics
from shiptrack.world import vessel_library as lib
from shiptrack.world.thrusters import configuration_matrix, force_budget, force_rate_budget

C28, S28 = math.cos(math.radians(28.0)), math.sin(math.radians(28.0))
S60 = math.sin(math.radians(60.0))

#: B(alpha) of every built-in layout at its initial angles, column by column, by hand
#: from the standard columns: main [1, 0, -l_y], tunnel [0, 1, l_x], azimuth at a
#: [cos a, sin a, l_x sin a - l_y cos a] (a rudder counts as its propeller).
HAND_COLUMNS = {
    "supply-vessel-dp": [[0, 1, 30], [0, 1, 22], [0, 1, -22], [0, 1, -30],
                         [1, 0, -8], [1, 0, 8]],
    # azimuths at 0 at (-38.1, +/-8): [1, 0, -l_y]
    "supply-vessel-azimuth": [[0, 1, 30], [0, 1, 22], [0, 1, -22], [0, 1, -30],
                              [1, 0, -8], [1, 0, 8]],
    # osv.m: tunnels at l_x = 37, 35; azimuths at (-41.5, +7) at -28 deg, (-41.5, -7) at +28
    "osv": [[0, 1, 37], [0, 1, 35],
            [C28, -S28, -41.5 * -S28 - 7 * C28], [C28, S28, -41.5 * S28 + 7 * C28]],
    # otter.py: l_y = -0.395 (port), +0.395 (starboard)
    "otter": [[1, 0, 0.395], [1, 0, -0.395]],
    # CyberShip II: mains with rudders at (-0.499, -/+0.078), bow tunnel at l_x = 0.466
    "cybership2-layout": [[1, 0, 0.078], [1, 0, -0.078], [0, 1, 0.466]],
}
RANKS = {"supply-vessel-dp": 3, "supply-vessel-azimuth": 3, "osv": 3, "otter": 2,
         "cybership2-layout": 3}


def test_every_builtin_layout_has_hand_columns():
    with_layout = {n for n in lib.available() if lib.load(n).layout is not None}
    assert with_layout == set(HAND_COLUMNS)


@pytest.mark.parametrize("name", sorted(HAND_COLUMNS))
def test_configuration_matrix_against_hand_columns(name):
    layout = lib.load(name).layout
    np.testing.assert_allclose(configuration_matrix(layout), np.array(HAND_COLUMNS[name]).T,
                               rtol=0, atol=1e-12)
    assert layout.rank == RANKS[name]
    assert layout.underactuated == (name == "otter")


def test_osv_azimuth_columns_at_the_ends_of_their_range():
    layout = lib.load("osv").layout
    a = math.radians(60.0)
    B = configuration_matrix(layout, [0.0, 0.0, a, -a])
    np.testing.assert_allclose(B[:, 2], [0.5, S60, -41.5 * S60 - 7 * 0.5], atol=1e-12)
    np.testing.assert_allclose(B[:, 3], [0.5, -S60, 41.5 * S60 + 7 * 0.5], atol=1e-12)


def test_thrust_limits_from_the_sources():
    lo, hi = lib.load("osv").layout.thrust_limits()
    np.testing.assert_allclose(hi, [300e3, 300e3, 420e3, 655e3], rtol=1e-12)   # osv.m K_max
    np.testing.assert_allclose(lo, -hi, rtol=1e-12)
    lo, hi = lib.load("otter").layout.thrust_limits()
    g = 9.81
    np.testing.assert_allclose(hi, [0.5 * 24.4 * g] * 2, rtol=1e-9)    # otter.py n_max
    np.testing.assert_allclose(lo, [-0.5 * 13.6 * g] * 2, rtol=1e-9)   # otter.py n_min
    lo, hi = lib.load("cybership2-layout").layout.thrust_limits()
    n = 2000.0 / 60.0
    np.testing.assert_allclose(hi[:2], [3.65034e-3 * n * n] * 2, rtol=1e-9)
    np.testing.assert_allclose(lo[:2], [-5.10256e-3 * n * n] * 2, rtol=1e-9)


def test_osv_model_is_osv_m_reduced_to_surge_sway_yaw():
    """Rows/columns 1, 2, 6 of osv.m's M = MRB + MA and of its Dmtrx D, by hand."""
    L, B, T, rho = 83.0, 18.0, 5.0, 1025.0
    m = rho * 0.65 * L * B * T
    xg, R66 = -4.5, 0.25 * L
    M = np.array([[m + 0.0006e9, 0, 0],
                  [0, m + 0.0020e9, m * xg - 0.0091e9],
                  [0, m * xg - 0.0091e9, m * (R66**2 + xg**2) + 1.2416e9]])
    A11 = 2.7 * rho * (m / rho) ** (5 / 3) / L**2      # addedMassSurge.m
    D = np.diag([(m + A11) / 100.0, M[1, 1] / 100.0, M[2, 2] / 1.0])
    r = lib.load("osv")
    np.testing.assert_allclose(r.M, M, rtol=1e-12)
    np.testing.assert_allclose(r.D, D, rtol=1e-12)


def test_otter_model_is_otter_py_reduced_to_surge_sway_yaw():
    m_hull, m_p, g = 55.0, 25.0, 9.81
    xg = (m_hull * 0.2 + m_p * 0.05) / (m_hull + m_p)
    Ig = m_hull * 0.5**2 + m_hull * xg**2 + m_p * 0.05**2        # R66 = L/4 = 0.5 m
    m66 = Ig + (m_hull + m_p) * xg**2 + 1.7 * Ig
    M = np.array([[80 + 0.1 * m_hull, 0, 0], [0, 80 + 1.5 * m_hull, 80 * xg], [0, 80 * xg, m66]])
    r = lib.load("otter")
    np.testing.assert_allclose(r.M, M, rtol=1e-12)
    np.testing.assert_allclose(r.D, np.diag([24.4 * g / (6 * 0.5144), M[1, 1], m66]),
                               rtol=1e-12)
    # otter.py's nonlinear yaw damping -10 D66 |r| r
    yaw_rate = 0.2
    np.testing.assert_allclose(r.damping([0.0, 0.0, yaw_rate])[2, 2],
                               m66 + 10 * m66 * yaw_rate, rtol=1e-12)


def test_osv_force_and_rate_budgets_by_hand():
    layout = lib.load("osv").layout
    f = np.array([300e3, 300e3, 420e3, 655e3])
    # yaw arm of an azimuth over +/-60 deg: |l_x sin a - l_y cos a| peaks at an end
    arm = 41.5 * S60 + 7 * 0.5
    hi = [f[2] + f[3], 2 * 300e3 + (f[2] + f[3]) * S60, 300e3 * (37 + 35) + (f[2] + f[3]) * arm]
    lo, top = force_budget(layout)
    np.testing.assert_allclose(top, hi, rtol=1e-12)
    np.testing.assert_allclose(lo, -np.array(hi), rtol=1e-12)
    rate = 0.1 * f          # SIMosv.m: normalised thrust rate 0.1/s
    expected = [rate[2] + rate[3], 2 * rate[0] + (rate[2] + rate[3]) * S60,
                rate[0] * (37 + 35) + (rate[2] + rate[3]) * arm]
    np.testing.assert_allclose(force_rate_budget(layout), expected, rtol=1e-12)
    act = lib.load("osv").actuators          # what the tuning rules read
    np.testing.assert_allclose(act.limit, hi, rtol=1e-12)
    np.testing.assert_allclose(act.rate_limit, expected, rtol=1e-12)
    # a layout without thrust-rate limits: no rate limit on any axis
    assert np.all(np.isinf(lib.load("supply-vessel-dp").actuators.rate_limit))


# --------------------------------------------------------------------------- validation
OSV_FILE = lib._vessel_dir() / "osv.toml"


def _bad_vessel(tmp_path, old: str, new: str, name: str = "bad.toml"):
    text = OSV_FILE.read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def _scenario_for(tmp_path, vessel_path):
    file = tmp_path / "sc.toml"
    file.write_text(builtin_text("realistic-osv-dp").replace(
        'preset = "osv"', f'file = "{vessel_path.as_posix()}"', 1))
    return file


BAD = [
    ("thrust_rate = 3.0e4", "thrust_rate = -3.0e4", "thrusters[0].thrust_rate"),
    ("max_rpm = 140.0", "max_rpm = 0.0", "thrusters[0].max_rpm"),
    ("angle_rate = 0.3", "angle_rate = 0.3\nslew = 2.0", "thrusters[2].slew"),
    ("angle_max = 1.0471975511965976", "angle_max = -1.2", "thrusters[2].angle_min"),
    ("l_x = 37.0", "l_x = inf", "thrusters[0].l_x"),
    ("kt_forward = 15.306122448979592    # 300e3 N / (140 RPM)^2\nkq_forward = 6.730148555487011\n"
     "max_rpm = 140.0\ntime_constant = 1.0\nthrust_rate = 3.0e4",
     "kt_forward = -15.3\nmax_rpm = 140.0", "thrusters[0].kt_forward"),
    ("thrust_rate = 3.0e4", "thrust_rate = 3.0e4\nweight = 0.0", "thrusters[0].weight"),
]


@pytest.mark.parametrize("old,new,key", BAD)
def test_bad_layout_keys_are_refused_naming_the_file_and_key(tmp_path, old, new, key):
    path = _bad_vessel(tmp_path, old, new)
    with pytest.raises(lib.LibraryError) as err:
        lib.load_file(path)
    assert str(path) in str(err.value) and key in str(err.value)
    with pytest.raises(ScenarioError) as err:
        shiptrack.load_scenario(str(_scenario_for(tmp_path, path)))
    assert err.value.where == "vessel.file" and key in err.value.problem


def test_rank_below_3_needs_the_underactuated_declaration(tmp_path):
    """osv.toml without its azimuths: two tunnels span sway and yaw only."""
    text = OSV_FILE.read_text()
    path = tmp_path / "tunnels.toml"
    path.write_text(text[:text.index("[[thrusters]]\ntype = \"azimuth\"")]
                    + '[assumed]\nfields = ["wind"]\n')
    with pytest.raises(lib.LibraryError) as err:
        lib.load_file(path)
    assert str(path) in str(err.value) and "vessel.underactuated" in str(err.value)
    declared = tmp_path / "declared.toml"
    declared.write_text(path.read_text().replace('form = "matrices"',
                                                 'form = "matrices"\nunderactuated = true', 1))
    assert lib.load_file(declared).layout.rank == 2


def test_bad_layout_and_layout_with_thrust_are_exit_2_naming_file_and_key(tmp_path):
    bad = _bad_vessel(tmp_path, "thrust_rate = 3.0e4", "thrust_rate = 0.0")
    both = _bad_vessel(tmp_path, "[assumed]", "[thrust]\nlimit = [1e6, 1e6, 1e7]\n\n[assumed]",
                       name="both.toml")
    for vessel, key in ((bad, "thrusters[0].thrust_rate"), (both, "thrust")):
        scenario = _scenario_for(tmp_path, vessel)
        out = subprocess.run([sys.executable, "-m", "shiptrack", "run", str(scenario),
                              "--out", str(tmp_path / "never")], capture_output=True, text=True)
        assert out.returncode == 2, out.stderr
        assert str(vessel) in out.stderr and key in out.stderr
    out = subprocess.run([sys.executable, "-m", "shiptrack", "run", "realistic-osv-dp", "--set",
                          "actuators.limit=[1e6,1e6,1e7]", "--out", str(tmp_path / "never")],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "actuators.limit" in out.stderr


def test_the_scenario_records_the_layouts_budget_for_the_rule():
    from shiptrack.control.tuning import default_bandwidth

    sc = shiptrack.load_scenario("realistic-osv-dp",
                                 overrides={"controller.bandwidth": [0.0, 0.0, 0.0]})
    rec = lib.load("osv")
    lo, hi = force_budget(rec.layout)
    np.testing.assert_allclose(sc.config["actuators.limit"], np.minimum(-lo, hi), rtol=1e-12)
    w = default_bandwidth(rec.vessel(), np.minimum(-lo, hi), law="pid",
                          rate_limit=force_rate_budget(rec.layout), time_constant=1.0,
                          period=0.1)
    np.testing.assert_allclose(sc.config["controller.bandwidth"], w, rtol=1e-12)


# --------------------------------------------------------------------------- metrics, figure
@pytest.fixture(scope="module")
def supply_run():
    """12 s of realistic-supply-dp: the start's offset saturates thrusters at once."""
    sc = shiptrack.load_scenario("realistic-supply-dp", overrides={"simulation.t_final": 12.0})
    return shiptrack.simulate(sc)


@pytest.fixture(scope="module")
def osv_run():
    sc = shiptrack.load_scenario("realistic-osv-dp", overrides={"simulation.t_final": 8.0})
    return shiptrack.simulate(sc)


def test_per_thruster_metrics_against_hand_computations(supply_run):
    r = supply_run
    per = thruster_metrics.per_thruster(r)
    layout = r.scenario.sampled.thrusters.layout
    assert [p["name"] for p in per] == list(layout.names)
    h = 1.0 / r.scenario.config["controller.rate"]
    cmd = r.thrusters["thrust_cmd"]
    limits = [200e3] * 4 + [31.2 * 160.0**2] * 2          # SIMsupply.m: K n_max^2, both ways
    counted = []
    for k, p in enumerate(per):
        at = np.abs(cmd[:, k]) >= limits[k] * (1 - 1e-9)
        counted.append(h * np.count_nonzero(at))
        assert p["time_at_limit_s"] == pytest.approx(counted[-1], rel=1e-12)
        assert p["thrust_max_N"] == pytest.approx(limits[k], rel=1e-12)
        power = r.thrusters["power"][:, k]
        trapz = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(r.t)))
        assert p["energy_J"] == pytest.approx(trapz, rel=0.01)
        assert p["mean_power_W"] == pytest.approx(p["energy_J"] / r.t[-1], rel=1e-12)
        assert p["peak_power_W"] == pytest.approx(power.max(), rel=1e-12)
        assert p["angle_min_rad"] is None
    assert max(counted) > 1.0        # the check sees saturated thrusters
    summary = summarize(r)          # what summary.json holds
    assert summary["thrusters"]["per_thruster"] == per
    assert summary["thrusters"]["units"]["energy_J"] == "J"


def test_azimuth_angle_metrics(osv_run):
    per = thruster_metrics.per_thruster(osv_run)
    angle = osv_run.thrusters["angle"]
    for k in (2, 3):
        a = angle[:, k]
        assert per[k]["type"] == "azimuth"
        assert per[k]["angle_min_rad"] == a.min() and per[k]["angle_max_rad"] == a.max()
        assert per[k]["angle_travel_rad"] == pytest.approx(np.abs(np.diff(a)).sum(), rel=1e-12)
        assert -math.radians(60) - 1e-12 <= a.min() and a.max() <= math.radians(60) + 1e-12
    assert per[0]["angle_travel_rad"] is None


def test_controls_figure_draws_each_thruster_against_its_limits(osv_run):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = osv_run
    fig = plotting.plot(r, "controls")
    try:
        axes = fig.axes
        assert len(axes) == 3 + 4 + 1
        limits_kN = [300.0, 300.0, 420.0, 655.0]            # osv.m K_max, in kN
        for k, ax in enumerate(axes[3:7]):
            lim = sorted(line.get_ydata()[0] for line in ax.get_lines()
                         if line.get_gid() == "thruster-limit")
            np.testing.assert_allclose(lim, [-limits_kN[k], limits_kN[k]], rtol=1e-12)
            assert "(kN)" in ax.get_ylabel()
            delivered = [ln for ln in ax.get_lines() if ln.get_label() == "delivered"][0]
            np.testing.assert_allclose(delivered.get_ydata(), r.thrusters["thrust"][:, k] / 1e3,
                                       rtol=1e-12)
            commanded = [ln for ln in ax.get_lines() if ln.get_label() == "commanded"][0]
            np.testing.assert_allclose(commanded.get_ydata(),
                                       r.thrusters["thrust_cmd"][:, k] / 1e3, rtol=1e-12)
        angle_ax = axes[7]
        ends = sorted({round(float(ln.get_ydata()[0]), 9) for ln in angle_ax.get_lines()
                       if ln.get_gid() == "angle-limit"})
        assert ends == [-60.0, 60.0]
        traces = [ln for ln in angle_ax.get_lines() if ln.get_label() == "azimuth-port"]
        np.testing.assert_allclose(traces[0].get_ydata(),
                                   np.degrees(r.thrusters["angle"][:, 3]), rtol=1e-12)
    finally:
        plt.close(fig)
    # given axes: the three force panels alone, or all of them; anything else is refused
    fig, ax = plt.subplots(3, 1)
    plotting.plot(r, "controls", ax=ax)
    plt.close(fig)
    fig, ax = plt.subplots(8, 1)
    plotting.plot(r, "controls", ax=ax)
    assert sum(ln.get_gid() == "thruster-limit" for a in ax[3:7] for ln in a.get_lines()) == 8
    plt.close(fig)
    fig, ax = plt.subplots(5, 1)
    with pytest.raises(ValueError, match="thruster layout"):
        plotting.plot(r, "controls", ax=ax)
    plt.close(fig)


def test_a_run_without_a_layout_has_no_thruster_panels():
    sc = shiptrack.load_scenario("realistic-monohull", overrides={"simulation.t_final": 1.0})
    r = shiptrack.simulate(sc)
    assert plotting.PlotData.of(r).thrusters is None
    assert thruster_metrics.per_thruster(r) is None


# --------------------------------------------------------------------------- compare, tune
def test_tune_costs_the_layouts_budget():
    """tune's force budget (studies.design.cost_setup) is the layout's attainable set."""
    from shiptrack.studies.design import cost_setup

    sc = shiptrack.load_scenario("realistic-osv-dp")
    setup = cost_setup("realistic-osv-dp", {}, sc)
    lo, hi = force_budget(lib.load("osv").layout)
    assert setup.budget_source == "actuators.limit"
    np.testing.assert_allclose(setup.budget, np.minimum(-lo, hi), rtol=1e-12)


def test_compare_runs_a_thruster_scenario(tmp_path):
    import csv

    out = subprocess.run([sys.executable, "-m", "shiptrack", "compare", "realistic-osv-dp",
                          "--controllers", "atan-output,passive-pd", "--set",
                          "simulation.t_final=1.5", "--out", str(tmp_path), "--no-figures", "-q"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader((tmp_path / "comparison.csv").open()))
    assert [r["controller"] for r in rows] == ["atan-output", "passive-pd"]
    assert all(r["status"] == "ok" and float(r["t_end_s"]) == 1.5 for r in rows)
    assert all(float(r["energy_total_J"]) > 0 for r in rows)   # the layout's shaft energy


# --------------------------------------------------------------------------- rudder
def test_rudder_behind_a_propeller_closed_forms():
    """The rudder of cybership2-layout: its inflow is the actuator disk's far slipstream
    (momentum theory: T = rho A V_disk (V_inf - u_a), V_disk = (u_a + V_inf)/2), the lift
    is linear in the angle at that speed, and the angle ramps at its rate to its limit."""
    rudder = lib.load("cybership2-layout").layout.thrusters[0]
    n, u_a = 25.0, 0.3                                   # rev/s, m/s
    T = rudder.shaft.thrust(n)
    assert T == pytest.approx(3.65034e-3 * n * n, rel=1e-12)
    v_inf = math.sqrt(rudder.inflow_speed_sq(T, u_a))
    area = math.pi * rudder.propeller_diameter ** 2 / 4
    assert rudder.rho * area * 0.5 * (u_a + v_inf) * (v_inf - u_a) == pytest.approx(T, rel=1e-12)
    delta = 0.2
    q = 0.5 * 1025.0 * 0.0026 * v_inf ** 2
    tau = rudder.generalized_force(n, delta, u_a)
    assert tau[1] == pytest.approx(q * math.pi * delta, rel=1e-12)       # lift slope pi / rad
    assert tau[2] == pytest.approx(0.078 * tau[0] - 0.499 * tau[1], rel=1e-12)
    # angle: 0.5 rad/s to the 35 deg limit
    assert rudder.rudder_step(0.0, 1.0, 0.4) == pytest.approx(0.2, rel=1e-12)
    assert rudder.rudder_step(0.0, 1.0, 5.0) == pytest.approx(math.radians(35), rel=1e-12)


def test_a_layout_without_azimuths_has_no_angle_panel(supply_run):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traces = plotting.PlotData.of(supply_run).thrusters
    assert traces.azimuths == () and traces.panels == 6
    fig = plotting.plot(supply_run, "controls")
    try:
        assert len(fig.axes) == 3 + 6
        limits = [sorted(ln.get_ydata()[0] for ln in ax.get_lines()
                         if ln.get_gid() == "thruster-limit") for ax in fig.axes[3:]]
        # SIMsupply.m: 200 kN tunnels, 31.2 * 160^2 N = 798.72 kN mains, both ways
        np.testing.assert_allclose(limits, [[-200, 200]] * 4 + [[-798.72, 798.72]] * 2,
                                   rtol=1e-12)
    finally:
        plt.close(fig)


def test_thruster_traces_cross_to_the_figure_worker_as_plain_arrays(osv_run, tmp_path):
    """The figure helper gets no pickle: the traces go as a header and arrays, and back."""
    import io

    traces = plotting.PlotData.of(osv_run).thrusters
    header, arrays = traces.to_message()
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as npz:
        back = plotting.ThrusterTraces.from_message(header, {k: npz[k] for k in npz.files})
    assert back.names == traces.names and back.kinds == traces.kinds
    for field in ("thrust", "thrust_command", "thrust_min", "thrust_max", "angle",
                  "angle_command", "angle_min", "angle_max"):
        np.testing.assert_array_equal(getattr(back, field), getattr(traces, field))
    assert plotting.ThrusterTraces.from_message({}, {}) is None


def test_run_prints_each_thruster():
    from shiptrack.cli import _thruster_line

    rec = {"name": "az", "time_at_limit_s": 1.25, "energy_J": 2.5e6, "peak_power_W": 3.0e5,
           "angle_min_rad": -0.5, "angle_max_rad": 0.25, "angle_travel_rad": 4.0}
    assert _thruster_line(rec) == ("thruster az: at its limit 1.2 s; energy 2.5 MJ, peak power "
                                   "300 kW; angle -0.500 to 0.250 rad, turned 4 rad")
    rec.update(energy_J=None, angle_min_rad=None)
    assert _thruster_line(rec) == "thruster az: at its limit 1.2 s"


def test_per_thruster_weights_reach_both_allocators(tmp_path):
    """``weight`` in a thruster's table: the pseudo-inverse is the weighted least-norm
    solution ``W^-1 B^T (B W^-1 B^T)^-1 tau`` (computed here), and the QP's thrust weight
    is ``allocation.thrust_weight`` times the file's weight."""
    path = _bad_vessel(tmp_path, 'name = "bow-tunnel-1"', 'name = "bow-tunnel-1"\nweight = 4.0',
                       name="weighted.toml")
    layout = lib.load_file(path).layout
    assert layout.weights == (4.0, 1.0, 1.0, 1.0)
    assert lib.load_file(OSV_FILE).layout.weights is None
    sc = shiptrack.load_scenario(str(_scenario_for(tmp_path, path)),
                                 {"allocation.thrust_weight": 2.0})
    assert sc.sampled.allocator.thrust_weights == (8.0, 2.0, 2.0, 2.0)
    pinv = shiptrack.load_scenario(str(_scenario_for(tmp_path, path)),
                                   {"allocation.type": "pinv"}).sampled.allocator
    B = configuration_matrix(layout)
    w_inv = 1.0 / np.array([4.0, 1.0, 1.0, 1.0])
    tau = np.array([2.0e4, 3.0e4, 1.0e5])
    expected = w_inv * (B.T @ np.linalg.solve((B * w_inv) @ B.T, tau))
    got = pinv._solver.allocate(tau).thrust
    np.testing.assert_allclose(got, expected, rtol=1e-10)
    plain = shiptrack.load_scenario(str(_scenario_for(tmp_path, OSV_FILE)),
                                    {"allocation.type": "pinv"}).sampled.allocator
    assert abs(got[0]) < abs(plain._solver.allocate(tau).thrust[0])  # used less
