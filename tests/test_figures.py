"""The paper's Figures 1 and 2, reproduced with the corrected design (section 4), and the
figures that draw a run (``shiptrack.sim.plotting``)."""

from __future__ import annotations

import importlib.util
import math
import warnings
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
from matplotlib.figure import Figure  # noqa: E402

from shiptrack import load_scenario, simulate  # noqa: E402
from shiptrack.io.report import settling_time  # noqa: E402
from shiptrack.sim import plotting  # noqa: E402
from shiptrack.sim.plotting import PlotData, engineering_prefix, plot, write_figures  # noqa: E402


@pytest.fixture(scope="module")
def fig1():
    return simulate(load_scenario("paper-fig1"))


def test_figure1_converges_to_roundoff(fig1):
    """Figure 1 (k2 = -3e6, OCR parameters): errors below 1e-6 after 40 s."""
    assert fig1.success, fig1.message
    late = fig1.t >= 40.0
    assert np.abs(fig1.e[late]).max() < 1e-6


def test_figure1_settles_within_5cm_by_8s(fig1):
    """x and y within 5 cm by 8 s, psi within 0.01 rad (NOTES: ~5.5 s, 4.3 s, 4 s)."""
    t_x = settling_time(fig1.t, fig1.e[:, 0], 0.05)
    t_y = settling_time(fig1.t, fig1.e[:, 1], 0.05)
    t_psi = settling_time(fig1.t, fig1.e[:, 2], 0.01)
    assert t_x is not None and t_x <= 8.0
    assert t_y is not None and t_y <= 8.0
    assert t_psi is not None and t_psi <= 8.0
    # The measured values match the notes' independent run to within a sample or two.
    assert t_x == pytest.approx(5.5, abs=0.2)
    assert t_y == pytest.approx(4.3, abs=0.2)
    assert t_psi == pytest.approx(4.0, abs=0.2)


def test_figure1_decays_exponentially(fig1):
    """Between 2 s and 15 s log|e_x| falls linearly: the convergence is exponential."""
    window = (fig1.t >= 2.0) & (fig1.t <= 15.0)
    slope, _ = np.polyfit(fig1.t[window], np.log(np.abs(fig1.e[window, 0])), 1)
    residual = np.log(np.abs(fig1.e[window, 0])) - np.polyval(
        np.polyfit(fig1.t[window], np.log(np.abs(fig1.e[window, 0])), 1), fig1.t[window]
    )
    assert slope < -0.5
    assert np.abs(residual).max() < 1.0


@pytest.fixture(scope="module")
def fig2():
    return simulate(load_scenario("paper-fig2"))


def test_figure2_errors_bounded(fig2):
    """Figure 2: under +-2e6 held 0.1 s, k2 = -5e6, errors stay small after 20 s.

    NOTES saw about 0.13 m, 0.07 m and 0.006 rad; this run (seed 1) measured
    0.118 m, 0.081 m and 0.0036 rad.  Bounds leave margin for the seed.
    """
    assert fig2.success, fig2.message
    late = fig2.t >= 20.0
    peak = np.abs(fig2.e[late]).max(axis=0)
    assert peak[0] < 0.2 and peak[1] < 0.2 and peak[2] < 0.01
    # ... and the disturbance really acted: bounded away from zero.
    assert peak[0] > 0.01 and peak[1] > 0.01
    assert np.abs(fig2.tau_w).max(axis=0) == pytest.approx([2e6, 2e6, 2e6], rel=0.01)


def _short_fig2(seed: int):
    return simulate(load_scenario(
        "paper-fig2", {"simulation.t_final": 3.0, "disturbance.seed": seed}
    ))


def test_figure2_reproducible_by_seed():
    """The same seed gives the same run bit for bit; another seed does not."""
    a, b, c = _short_fig2(7), _short_fig2(7), _short_fig2(8)
    np.testing.assert_array_equal(a.eta, b.eta)
    np.testing.assert_array_equal(a.tau_w, b.tau_w)
    assert np.abs(a.eta - c.eta).max() > 1e-4


# --- the figures: ax=, pyplot figures, units, bands, the track, options -----------------

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def short():
    return simulate(load_scenario("paper-fig1", {"simulation.t_final": 10.0}))


def _lines(ax):
    """The labelled lines of ``ax`` and, for a linear error panel, of its heading axis."""
    lines = {line.get_label(): line for line in ax.get_lines()}
    twin = _heading_axis(ax)
    if twin is not None:
        lines.update({line.get_label(): line for line in twin.get_lines()})
    return lines


def _heading_axis(ax):
    """The heading's own axis, the twin of an error panel (None if it has none)."""
    twins = [a for a in _figure_axes(ax) if a is not ax and a.get_label() == plotting.HEADING_AXIS
             and a.get_position().bounds == ax.get_position().bounds]
    return twins[0] if twins else None


def _figure_axes(ax):
    fig = ax.figure
    return fig.axes if fig is not None else []


def _span_y(ax, patch):
    """The (low, high) data extent of an axhspan patch, whatever its class."""
    y = ax.transData.inverted().transform(patch.get_verts())[:, 1]
    return float(y.min()), float(y.max())


def _synthetic(tau, tau_command=None, band=(0.05, 0.05, 0.01)):
    n = tau.shape[0]
    t = np.linspace(0.0, 1.0, n)
    e = np.column_stack([np.exp(-t), -np.exp(-t), 0.1 * np.exp(-t)])
    eta = np.column_stack([np.cos(t), np.sin(t), t])
    return PlotData(t=t, e=e, eta=eta, eta_d=eta + 0.01, tau=tau, title="synthetic",
                    tau_command=tau_command,
                    settle_band=None if band is None else np.asarray(band, float))


def test_plot_draws_into_the_given_axes(short):
    fig = Figure()
    lin, log = fig.subplots(2, 1)
    assert short.plot("errors", ax=[lin, log]) is fig
    step = plotting._stride(short.t.size).step
    lines = _lines(lin)
    np.testing.assert_array_equal(lines["x - x_d (m)"].get_ydata(), short.e[::step, 0])
    np.testing.assert_array_equal(lines["psi - psi_d (rad)"].get_xdata(), short.t[::step])
    assert len(log.get_lines()) >= 3 and log.get_yscale() == "log"

    one = Figure().subplots()
    assert plot(short, "errors", ax=one) is one.figure  # the linear panel alone
    assert {"x - x_d (m)", "y - y_d (m)", "psi - psi_d (rad)"} <= set(_lines(one))
    # The heading on its own axis: metres on the left, radians on the right.
    assert {line.get_label() for line in one.get_lines()} == {"x - x_d (m)", "y - y_d (m)"}
    assert [line.get_label() for line in _heading_axis(one).get_lines()] == ["psi - psi_d (rad)"]

    track = Figure().subplots()
    short.plot("track", ax=track)
    np.testing.assert_array_equal(_lines(track)["ship"].get_xdata(), short.eta[::step, 1])

    controls = Figure().subplots(3, 1)  # a numpy array of Axes, as plt.subplots gives
    short.plot("controls", ax=controls)
    for j, ax in enumerate(controls):
        (line,) = ax.get_lines()
        assert line.get_xdata().size == short.t.size  # every sample of the controls
        factor = engineering_prefix(short.tau[:, j])[0]
        np.testing.assert_allclose(line.get_ydata(), short.tau[:, j] / factor)


def test_plot_without_ax_returns_a_pyplot_figure(short):
    before = set(plt.get_fignums())
    fig = short.plot("errors")
    try:
        assert fig.number in plt.get_fignums() and fig.number not in before
        assert fig.canvas.manager is not None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Agg: "non-interactive, cannot be shown"
            fig.show()  # a bare Figure raises AttributeError here
            plt.show()
    finally:
        plt.close(fig)


def test_write_figures_leaves_no_pyplot_figure(short, tmp_path):
    before = plt.get_fignums()
    paths = write_figures(short, tmp_path)
    assert [p.name for p in paths] == ["errors.png", "track.png", "controls.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert plt.get_fignums() == before


@pytest.mark.parametrize(("kind", "ax"), [
    ("track", "two"), ("controls", "one"), ("errors", "three"), ("errors", "text"),
    ("controls", "not-axes"),
])
def test_ax_that_does_not_fit_the_kind_is_a_valueerror(short, kind, ax):
    axes = Figure().subplots(3, 1)
    given = {"one": axes[0], "two": list(axes[:2]), "three": axes, "text": "ax",
             "not-axes": [axes[0], axes[1], 3]}[ax]
    with pytest.raises(ValueError, match=rf"^ax for kind '{kind}' must"):
        plot(short, kind, ax=given)
    assert all(not a.get_lines() for a in axes)  # nothing was drawn before the check


def test_engineering_prefix_per_axis():
    assert engineering_prefix([0.0, -2e6]) == (1e6, "M")
    assert engineering_prefix([999.0]) == (1.0, "")
    assert engineering_prefix([1000.0]) == (1e3, "k")
    assert engineering_prefix([np.nan, np.inf, 5e3]) == (1e3, "k")
    assert engineering_prefix([]) == (1.0, "")
    tau = np.column_stack([np.linspace(0, 2e6, 50), np.linspace(0, -4.5e3, 50),
                           np.linspace(0, 3e7, 50)])
    fig = plot(_synthetic(tau), "controls", ax=Figure().subplots(3, 1))
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["tau_u (MN)", "tau_v (kN)", "tau_r (MN m)"]
    for ax, factor, j in zip(axes, (1e6, 1e3, 1e6), range(3), strict=True):
        np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), tau[:, j] / factor)
    fig.canvas.draw()
    assert [ax.yaxis.get_offset_text().get_text() for ax in axes] == ["", "", ""]
    # A nearly constant 2e6 N force: matplotlib would print a "+2e6" offset.
    flat = np.column_stack([2e6 + np.linspace(0, 10, 50), np.full(50, 300.0),
                            np.full(50, 40.0)])
    fig = plot(_synthetic(flat), "controls", ax=Figure().subplots(3, 1))
    fig.canvas.draw()
    assert fig.axes[0].get_ylabel() == "tau_u (MN)"
    assert fig.axes[1].get_ylabel() == "tau_v (N)" and fig.axes[2].get_ylabel() == "tau_r (N m)"
    assert [ax.yaxis.get_offset_text().get_text() for ax in fig.axes] == ["", "", ""]


def test_controls_prefix_covers_the_command_too():
    tau = np.full((20, 3), 500.0)
    command = np.full((20, 3), 500.0)
    command[0] = 3e6  # the command peaks where the applied force does not
    fig = plot(_synthetic(tau, command), "controls", ax=Figure().subplots(3, 1))
    ax = fig.axes[0]
    assert ax.get_ylabel() == "tau_u (MN)"
    lines = _lines(ax)
    np.testing.assert_allclose(lines["commanded"].get_ydata(), command[:, 0] / 1e6)
    np.testing.assert_allclose(lines["applied"].get_ydata(), tau[:, 0] / 1e6)


def test_heading_in_degrees(short):
    step = plotting._stride(short.t.size).step
    fig = short.plot("errors", ax=Figure().subplots(2, 1), heading_unit="deg")
    lin = fig.axes[0]
    lines = _lines(lin)
    np.testing.assert_allclose(lines["psi - psi_d (deg)"].get_ydata(),
                               np.degrees(short.e[::step, 2]))
    np.testing.assert_array_equal(lines["x - x_d (m)"].get_ydata(), short.e[::step, 0])
    assert lin.get_ylabel() == "position error (m)"
    assert _heading_axis(lin).get_ylabel() == "heading error (deg)"
    assert fig.axes[1].get_ylabel() == "|error| (m, deg)"
    psi = _heading_axis(lin)
    (head,) = [p for p in psi.patches if p.get_gid() == "settling-band-heading"]
    low, high = _span_y(psi, head)
    assert high == pytest.approx(math.degrees(0.01)) and low == pytest.approx(-high)
    # SI stays the default.
    rad = short.plot("errors", ax=Figure().subplots(2, 1))
    np.testing.assert_array_equal(_lines(rad.axes[0])["psi - psi_d (rad)"].get_ydata(),
                                  short.e[::step, 2])


def test_settling_bands_drawn_from_the_scenario():
    run = simulate(load_scenario("paper-fig1", {
        "simulation.t_final": 2.0, "report.settle_position": 0.2,
        "report.settle_heading": 0.03,
    }))
    np.testing.assert_array_equal(PlotData.of(run).settle_band, [0.2, 0.2, 0.03])
    fig = run.plot("errors", ax=Figure().subplots(2, 1))
    lin, log, psi = fig.axes
    assert psi is _heading_axis(lin)
    bands = {p.get_gid(): _span_y(a, p) for a in (lin, psi) for p in a.patches}
    assert [p.get_gid() for p in lin.patches] == ["settling-band-position"]
    assert [p.get_gid() for p in psi.patches] == ["settling-band-heading"]
    assert bands["settling-band-position"] == pytest.approx((-0.2, 0.2))
    assert bands["settling-band-heading"] == pytest.approx((-0.03, 0.03))
    edges = {line.get_gid(): line.get_ydata()[0] for line in log.get_lines() if line.get_gid()}
    assert edges == pytest.approx({"settling-band-position": 0.2, "settling-band-heading": 0.03})
    labels = [t.get_text() for t in lin.get_legend().get_texts()]
    assert "settling band x, y (±0.2 m)" in labels and "settling band psi (±0.03 rad)" in labels

    off = run.plot("errors", ax=Figure().subplots(2, 1), band=False)
    assert not off.axes[0].patches and not [x for x in off.axes[1].get_lines() if x.get_gid()]
    assert not _heading_axis(off.axes[0]).patches
    data = _synthetic(np.zeros((10, 3)), band=None)  # no scenario: no band
    none = plot(data, "errors", ax=Figure().subplots(2, 1))
    assert not none.axes[0].patches


def test_track_reference_on_top_and_legend_off_the_approach(fig1):
    fig = fig1.plot("track", ax=Figure(figsize=(6, 6)).subplots())
    ax = fig.axes[0]
    lines = _lines(ax)
    assert lines["reference"].get_zorder() > lines["ship"].get_zorder()
    fig.canvas.draw()
    box = ax.get_legend().get_window_extent()
    approach = fig1.t <= 8.0  # start to settled (x settles at 5.5 s)
    points = ax.transData.transform(np.column_stack([fig1.eta[approach, 1],
                                                     fig1.eta[approach, 0]]))
    assert not box.contains(*points[0])  # the start marker
    inside = (points[:, 0] >= box.x0) & (points[:, 0] <= box.x1) & \
             (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1)
    assert not inside.any()


@pytest.mark.parametrize(("kind", "options", "error", "match"), [
    ("errors", {"heading_unit": "degrees"}, ValueError,
     r"heading_unit must be one of \('rad', 'deg'\), got 'degrees'"),
    ("errors", {"band": "yes"}, ValueError, r"band must be True or False"),
    ("errors", {"units": "kN"}, TypeError, r"no option 'units'; its options are \['band'"),
    ("track", {"heading_unit": "deg"}, TypeError, r"'track' takes no option 'heading_unit'"),
    ("bars", {}, ValueError, r"kind must be one of \['controls', 'errors', 'track'\]"),
])
def test_bad_options_are_named(short, kind, options, error, match):
    before = plt.get_fignums()
    with pytest.raises(error, match=match):
        short.plot(kind, **options)
    assert plt.get_fignums() == before  # checked before any figure was made


def _readme_script():
    spec = importlib.util.spec_from_file_location(
        "make_readme_figure", ROOT / "scripts" / "make_readme_figure.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_figure_plots_a_fresh_run(fig1):
    """The README figure's script draws paper-fig1 as a fresh simulate() computes it."""
    script = _readme_script()
    assert script.SCENARIO == "paper-fig1"
    assert script.OUT == ROOT / "docs" / "images" / "paper-fig1-errors.png"
    assert "(docs/images/paper-fig1-errors.png)" in (ROOT / "README.md").read_text()
    result, fig = script.readme_figure()
    try:
        lin, log, psi = fig.axes
        assert psi is _heading_axis(lin)
        step = plotting._stride(fig1.t.size).step
        lines, log_lines = _lines(lin), _lines(log)
        for j, name in enumerate(("x - x_d (m)", "y - y_d (m)", "psi - psi_d (rad)")):
            t, y = lines[name].get_data()
            np.testing.assert_allclose(t, fig1.t[::step], rtol=0, atol=1e-12)
            # atol: the fixture and the script may run different engines (1e-6 m apart).
            np.testing.assert_allclose(y, fig1.e[::step, j], rtol=0, atol=1e-5)
            np.testing.assert_allclose(log_lines[name].get_ydata(), np.abs(y))
        assert lines["x - x_d (m)"].get_ydata()[0] == pytest.approx(5.0)  # eta0 x = 5, x_d(0) = 0
        bands = {p.get_gid(): _span_y(a, p) for a in (lin, psi) for p in a.patches}
        report = fig1.scenario.report
        assert bands["settling-band-position"][1] == pytest.approx(report.settle_position)
        assert bands["settling-band-heading"][1] == pytest.approx(report.settle_heading)
    finally:
        plt.close(fig)
    assert script.OUT.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")


def test_heading_on_its_own_axis_and_legend_off_the_data(fig1):
    """errors: the heading error fills an axis of its own, the legend covers no data."""
    fig = fig1.plot("errors", ax=Figure(figsize=(8, 6)).subplots(2, 1))
    lin = fig.axes[0]
    psi = _heading_axis(lin)
    assert psi.get_ylabel() == "heading error (rad)" and lin.get_ylabel() == "position error (m)"
    # The heading axis is scaled to the heading error: its trace spans most of the axis
    # (on the metres axis a 0.5 rad error beside 5 m would span a twentieth of it).
    span = np.ptp(fig1.e[:, 2])
    low, high = psi.get_ylim()
    assert span / (high - low) > 0.5
    assert np.ptp(fig1.e[:, :2]) / np.ptp(lin.get_ylim()) > 0.5
    fig.canvas.draw()
    legend = lin.get_legend().get_window_extent()
    for panel in fig.axes:
        assert not legend.overlaps(panel.get_window_extent())  # above the panels
    assert legend.y1 < lin.title.get_window_extent().y0 + 1  # under the title
    assert {t.get_text() for t in lin.get_legend().get_texts()} >= {
        "x - x_d (m)", "y - y_d (m)", "psi - psi_d (rad)"}


def test_controls_draw_the_finite_actuator_limits():
    """controls: +/-actuators.limit on each channel where it is finite, in the axis' unit."""
    tau = np.column_stack([np.linspace(-2e5, 2e5, 30), np.zeros(30), np.linspace(0, 5e5, 30)])
    command = 6.0 * tau
    data = _synthetic(tau, command)
    data = PlotData(**{**vars(data), "tau_limit": np.array([2.5e5, np.inf, 6.4e5])})
    fig = plot(data, "controls", ax=Figure().subplots(3, 1))
    factors = [engineering_prefix(np.concatenate([tau[:, j], command[:, j]]))[0]
               for j in range(3)]
    for ax, limit, factor in zip(fig.axes, (2.5e5, np.inf, 6.4e5), factors, strict=True):
        drawn = sorted(line.get_ydata()[0] for line in ax.get_lines()
                       if line.get_gid() == "thrust-limit")
        if np.isfinite(limit):
            assert drawn == pytest.approx([-limit / factor, limit / factor])
        else:
            assert drawn == []
    assert fig.axes[0].get_ylabel() == "tau_u (MN)"
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "actuator limit (±0.25 MN)" in labels
    # No actuators (the continuous loop): nothing drawn.
    bare = plot(_synthetic(tau), "controls", ax=Figure().subplots(3, 1))
    assert not [x for ax in bare.axes for x in ax.get_lines() if x.get_gid() == "thrust-limit"]


def test_tau_limit_taken_from_the_scenario_actuators():
    sc = load_scenario("realistic-monohull")
    from types import SimpleNamespace
    fake = SimpleNamespace(scenario=sc)
    np.testing.assert_array_equal(plotting._tau_limit(fake), sc.config["actuators.limit"])
    assert plotting._tau_limit(SimpleNamespace(scenario=load_scenario("paper-fig1"))) is None
