"""Animation of a run (issue 23 item 2): the artists' data in chosen frames against the run.

Every expected value is computed here from the run's signals and the vessel's
file (length, beam, thruster positions and coefficients read with tomllib),
with the rotation written out: a body point ``(a, b)`` (forward, starboard) of
a ship at ``(x, y, psi)`` lies at north ``x + a cos psi - b sin psi``, east
``y + a sin psi + b cos psi`` (the position block of the paper's ``J(psi)``,
eq (1)), drawn at ``(east, north)``.  Short runs on the readable engines (no
numba compile), few frames.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from matplotlib.animation import FuncAnimation

from shiptrack.cli import main
from shiptrack.io.output import write_run
from shiptrack.io.run_folder import RunFolderError, animation_data, read_run
from shiptrack.io.scenario import load_scenario
from shiptrack.sim import animation as A
from shiptrack.sim.engine import simulate

REF = ['simulation.engine="reference"']


def _vessel_file(name: str) -> dict:
    text = (resources.files("shiptrack") / "vessels" / f"{name}.toml").read_text()
    return tomllib.loads(text)


def _run(name: str, t_final: float, tmp_path_factory, *extra: str):
    result = simulate(load_scenario(name, [*REF, f"simulation.t_final={t_final}", *extra]))
    folder = tmp_path_factory.mktemp(name)
    write_run(result, folder, figures=False)
    return result, folder


@pytest.fixture(scope="module")
def mono(tmp_path_factory):
    return _run("realistic-monohull", 6.0, tmp_path_factory)


@pytest.fixture(scope="module")
def supply(tmp_path_factory):
    return _run("realistic-supply-dp", 2.0, tmp_path_factory)


@pytest.fixture(scope="module")
def azimuth(tmp_path_factory):
    return _run("realistic-supply-azimuth-dp", 2.0, tmp_path_factory)


def _to_plot(x, y, psi, a, b):
    """Body points (a forward, b starboard) at pose (x, y, psi) as (east, north)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    north = x + a * math.cos(psi) - b * math.sin(psi)
    east = y + a * math.sin(psi) + b * math.cos(psi)
    return np.column_stack([east, north])


def _nearest(t, when):
    return int(np.argmin(np.abs(np.asarray(t) - when)))


# --- frames and decimation -----------------------------------------------------------------


def test_frame_times_are_decimated_to_the_stated_rate():
    times = A.frame_times(0.0, 20.0, fps=4.0, speed=1.5)
    n = math.floor(20.0 * 4.0 / 1.5) + 1          # 54 frames of 1.5/4 s of run each
    assert len(times) == n
    assert np.allclose(np.diff(times), 1.5 / 4.0)
    assert times[-1] <= 20.0 < times[-1] + 1.5 / 4.0
    assert len(A.frame_times(0.0, 200.0, 10.0, 10.0)) == 201
    for bad in ({"fps": 0.0}, {"speed": -1.0}, {"fps": math.inf}, {"speed": math.nan}):
        name = next(iter(bad))
        with pytest.raises(ValueError, match=name):
            A.frame_times(0.0, 1.0, **bad)


def test_frame_samples_pick_the_nearest_output_sample():
    t = np.arange(0.0, 2.05, 0.1)
    times = np.array([0.0, 0.04, 0.06, 0.30000000000000004, 2.0, 2.5])
    assert list(A.frame_samples(t, times)) == [_nearest(t, w) for w in times]


# --- the artists against the run ------------------------------------------------------------


@pytest.fixture(scope="module")
def mono_anim(mono):
    result, _ = mono
    anim = result.animate(fps=5.0, speed=2.0)
    yield anim
    anim.animator.ax.figure.clf()


def test_hull_ghost_track_time_in_chosen_frames(mono, mono_anim):
    result, _ = mono
    dims = _vessel_file("monohull-32m")["dimensions"]
    L, B = dims["length"], dims["beam"]
    animator = mono_anim.animator
    assert isinstance(mono_anim, FuncAnimation) and isinstance(mono_anim, A.RunAnimation)
    assert mono_anim.n_frames == math.floor(6.0 * 5.0 / 2.0) + 1 == animator.n_frames
    assert mono_anim.duration == pytest.approx(16 / 5.0)
    for i in (0, 7, animator.n_frames - 1):
        animator.update(i)
        k = _nearest(result.t, result.t[0] + i * 2.0 / 5.0)
        x, y, psi = result.eta[k]
        hull = animator.hull.get_xy()[:-1]        # matplotlib closes the polygon
        assert np.allclose(hull, _to_plot(x, y, psi, A.HULL_SHAPE[:, 0] * L,
                                          A.HULL_SHAPE[:, 1] * B), atol=1e-9)
        # its size, measured along and across the heading: L long, B wide
        d = hull - np.array([y, x])
        along = d[:, 0] * math.sin(psi) + d[:, 1] * math.cos(psi)
        across = d[:, 0] * math.cos(psi) - d[:, 1] * math.sin(psi)
        assert along.max() - along.min() == pytest.approx(L)
        assert across.max() - across.min() == pytest.approx(B)
        assert along.max() == pytest.approx(L / 2)  # the bow, ahead of CO
        xd, yd, psid = result.eta_d[k]
        assert np.allclose(animator.ghost.get_xy()[:-1],
                           _to_plot(xd, yd, psid, A.HULL_SHAPE[:, 0] * L,
                                    A.HULL_SHAPE[:, 1] * B), atol=1e-9)
        east, north = animator.track.get_data()
        assert len(east) == k + 1
        assert np.array_equal(east, result.eta[: k + 1, 1])
        assert np.array_equal(north, result.eta[: k + 1, 0])
        assert animator.time_text.get_text() == f"t = {result.t[k]:.1f} s"


def test_force_arrows_and_yaw_arc_match_tau(mono, mono_anim):
    result, _ = mono
    L = _vessel_file("monohull-32m")["dimensions"]["length"]
    limit = np.array([250e3, 50e3, 6.4e5])         # [actuators] limit of realistic-monohull
    animator = mono_anim.animator
    for i in (3, 11):
        animator.update(i)
        k = _nearest(result.t, result.t[0] + i * 2.0 / 5.0)
        x, y, psi = result.eta[k]
        tau = result.tau[k]
        q = animator.tau_arrows
        assert np.allclose(q.get_offsets(), [[y, x], [y, x]])
        surge = 0.6 * L * tau[0] / limit[0]
        sway = 0.6 * L * tau[1] / limit[1]
        expected = np.array([[surge * math.sin(psi), surge * math.cos(psi)],
                             [sway * math.cos(psi), -sway * math.sin(psi)]])
        assert np.allclose(np.column_stack([q.U, q.V]), expected, rtol=1e-12, atol=1e-9)
        arc = animator.yaw_arc
        assert arc.center == pytest.approx((y, x))
        span = 150.0 * min(abs(tau[2]) / limit[2], 2.0)
        assert arc.theta2 - arc.theta1 == pytest.approx(span)
        bow = 90.0 - math.degrees(psi)
        # clockwise on the map (towards smaller angles) for a positive moment
        assert (arc.theta2 if tau[2] > 0 else arc.theta1) == pytest.approx(bow)


@pytest.mark.parametrize("case, vessel", [("supply", "supply-vessel-dp"),
                                          ("azimuth", "supply-vessel-azimuth")])
def test_one_arrow_per_thruster_at_its_position_and_angle(case, vessel, request):
    result, folder = request.getfixturevalue(case)
    spec = _vessel_file(vessel)
    L = spec["dimensions"]["length"]
    units = spec["thrusters"]
    animator = A.Animator(animation_data(folder), _axes(), fps=10.0, speed=1.0)  # the folder
    names = list(result.stats["thrusters"])
    assert [u["name"] for u in units] == names
    for i in (0, animator.n_frames - 1):
        animator.update(i)
        k = _nearest(result.t, result.t[0] + i * 0.1)
        x, y, psi = result.eta[k]
        q = animator.thruster_arrows
        lx = np.array([u["l_x"] for u in units])
        ly = np.array([u["l_y"] for u in units])
        assert np.allclose(q.get_offsets(), _to_plot(x, y, psi, lx, ly), atol=1e-9)
        for j, u in enumerate(units):
            thrust = result.thrusters["thrust"][k, j]
            alpha = result.thrusters["angle"][k, j]
            t_max = u["kt_forward"] * u["max_rpm"] ** 2  # N/RPM^2 * RPM^2
            size = 0.3 * L * thrust / t_max
            a, b = {"tunnel": (0.0, 1.0), "main": (1.0, 0.0),
                    "azimuth": (math.cos(alpha), math.sin(alpha))}[u["type"]]
            tip = _to_plot(x, y, psi, lx[j] + size * a, ly[j] + size * b)[0]
            assert np.allclose([q.U[j], q.V[j]], tip - q.get_offsets()[j], atol=1e-9)
    if case == "azimuth":  # the angles move: the test sees more than angle 0
        assert np.ptp(result.thrusters["angle"]) > 1e-3


# --- waypoints ----------------------------------------------------------------------------


def test_waypoints_of_a_mission_table_are_drawn(mono, tmp_path):
    result, _ = mono
    rows = [[0.0, 0.0], [60.0, 10.0, 0.3], [120.0, -5.0]]
    config = {**result.scenario.config, "mission.waypoints": rows}
    scenario = dataclasses.replace(result.scenario, config=config)
    synthetic = dataclasses.replace(result, scenario=scenario)
    write_run(synthetic, tmp_path, figures=False)   # stored with the run's scenario keys
    assert read_run(tmp_path).config["mission.waypoints"] == rows
    data = animation_data(tmp_path)
    animator = A.Animator(data, _axes())
    east, north = animator.waypoint_marks.get_data()
    assert list(east) == [0.0, 10.0, -5.0] and list(north) == [0.0, 60.0, 120.0]
    lo, hi = animator.ax.get_ylim()
    assert lo < 0.0 and hi > 120.0                # the view holds them
    tables = [{"x": 1.0, "y": 2.0}, {"x": 3.0, "y": 4.0, "psi": 0.0}]
    assert np.array_equal(A.parse_waypoints(tables), [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ValueError, match="mission.waypoints"):
        A.AnimationData.from_columns(result.columns(),
                                     {**result.scenario.config, "mission.waypoints": [[1.0]]})
    plain = A.Animator(A.AnimationData.of(result), _axes())
    assert plain.waypoint_marks is None
    empty = {**result.scenario.config, "mission.waypoints": []}   # the key's default
    assert A.AnimationData.from_columns(result.columns(), empty).waypoints is None


def _axes():
    from matplotlib.figure import Figure

    return Figure().add_subplot()


def test_a_hull_of_unknown_size_asks_for_length_and_beam(mono):
    result, _ = mono
    with pytest.raises(ValueError, match="length and beam"):
        A.AnimationData.from_columns(result.columns(), {})
    data = A.AnimationData.from_columns(result.columns(), {}, length=10.0, beam=3.0)
    assert (data.length, data.beam) == (10.0, 3.0)
    with pytest.raises(ValueError, match="beam"):
        A.AnimationData.from_columns(result.columns(), {}, length=10.0, beam=-1.0)


def test_continuous_loop_result_animates():
    result = simulate(load_scenario("paper-fig1", [*REF, "simulation.t_final=2"]))
    anim = result.animate(fps=2.0, speed=1.0)
    assert anim.n_frames == 5
    animator = anim.animator
    animator.update(4)
    k = _nearest(result.t, 2.0)
    assert animator.time_text.get_text() == f"t = {result.t[k]:.1f} s"
    html = anim._repr_html_()                      # what a notebook shows inline
    assert "<script" in html and html.count("data:image/png;base64") == 5


# --- files ----------------------------------------------------------------------------------


def test_gif_and_mp4_hold_the_stated_frames(mono_anim, tmp_path):
    from PIL import Image

    n, fps = mono_anim.n_frames, mono_anim.fps
    calls = []
    gif = mono_anim.write(tmp_path / "run.gif", progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (n, n) and len(calls) == n
    with Image.open(gif) as im:
        assert im.n_frames == n
        assert im.size == (640, 640)
        assert im.info["duration"] == 1000 / fps
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    mp4 = A.write(mono_anim, tmp_path / "run.mp4", dpi=51)  # odd size: padded to even
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(mp4))
    assert frames == n and seconds == pytest.approx(n / fps)
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    reader.close()
    assert meta["fps"] == fps and all(side % 2 == 0 for side in meta["size"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.gif", "run.mp4"]  # no temp


def test_mp4_without_the_extra_names_it(mono_anim, tmp_path, monkeypatch, capsys, mono):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)   # import fails
    with pytest.raises(A.MissingExtra, match=r"shiptrack\[animation\]"):
        A.write(mono_anim, tmp_path / "run.mp4")
    assert not list(tmp_path.iterdir())
    _, folder = mono
    code = main(["animate", str(folder), "--out", str(tmp_path / "run.mp4")])
    err = capsys.readouterr().err
    assert code == 2 and "shiptrack[animation]" in err and "imageio-ffmpeg" in err


def test_unknown_suffix_is_refused(mono_anim, tmp_path):
    with pytest.raises(ValueError, match=r"\.gif.*\.mp4"):
        A.write(mono_anim, tmp_path / "run.avi")


# --- the command line ----------------------------------------------------------------------


def test_cli_writes_a_gif_and_says_how_long(mono, tmp_path, capsys):
    from PIL import Image

    result, folder = mono
    out = tmp_path / "run.gif"
    code = main(["animate", str(folder), "--out", str(out), "--fps", "4", "--speed", "3"])
    text = capsys.readouterr().out
    n = math.floor(6.0 * 4 / 3) + 1
    assert code == 0
    assert f"{n} frames at 4 fps, {n / 4:.1f} s of video for 6.0 s of run (3x real time)" in text
    with Image.open(out) as im:
        assert im.n_frames == n


def test_cli_exit_codes(mono, tmp_path, capsys):
    _, folder = mono
    cases = [
        (["animate", str(tmp_path / "nowhere"), "--out", str(tmp_path / "a.gif")], 2,
         "not a folder"),
        (["animate", str(tmp_path), "--out", str(tmp_path / "a.gif")], 2, "timeseries.nc"),
        (["animate", str(folder), "--out", str(tmp_path / "a.avi")], 2, ".gif or .mp4"),
        (["animate", str(folder), "--out", str(tmp_path / "a.gif"), "--fps", "0"], 2, "--fps"),
        (["animate", str(folder), "--out", str(tmp_path / "no" / "a.gif")], 3, "no such folder"),
    ]
    for argv, code, words in cases:
        assert main(argv) == code, argv
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err
    incomplete = tmp_path / "incomplete"
    incomplete.mkdir()
    (incomplete / "timeseries.nc").write_bytes((Path(folder) / "timeseries.nc").read_bytes())
    with pytest.raises(RunFolderError, match="incomplete"):
        read_run(incomplete)


def test_cli_draws_a_progress_bar_of_frames(mono, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SHIPTRACK_PROGRESS", "always")
    _, folder = mono
    assert main(["animate", str(folder), "--out", str(tmp_path / "p.gif"), "--speed", "6"]) == 0
    err = capsys.readouterr().err
    assert "animating p.gif" in err and "frames" in err
