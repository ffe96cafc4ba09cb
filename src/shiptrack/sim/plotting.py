"""Figures of a run: tracking errors (paper Figures 1 and 2), x-y track, controls.

Two ways to get a figure:

* :func:`plot` (and ``result.plot``) for people: without ``ax`` it returns a
  pyplot-managed figure (``plt.show()`` and ``fig.show()`` work); with ``ax`` it
  draws into the given axes and returns their figure.
* :func:`write_figures` for ``shiptrack run``: bare ``matplotlib.figure.Figure``
  objects (no pyplot state, no GUI backend), written as PNG files.

Both use fixed margins: constrained layout cost more than half of the plotting
time.  matplotlib is imported by the plotting functions, not by this module, so
that :class:`PlotData` is cheap to use where nothing is drawn.

Units are SI inside (m, rad, N, N m); only the figures convert: forces and
moments get an engineering prefix chosen per axis from the data (N, kN, MN;
N m, kN m, MN m), and the heading error can be shown in degrees
(``heading_unit="deg"``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shiptrack.atomic import atomic_write
from shiptrack.sim.labelled import controller_label

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: Anything with the :data:`PLOTTED` arrays, ``status``, ``success`` and ``scenario``:
#: a ``SimulationResult`` or a ``SampledResult`` (not imported: the results import
#: this module for their ``plot`` method).
SimulationResult = Any

__all__ = [
    "write_figures", "FIGURES", "plot", "plot_errors", "plot_track", "plot_controls", "KINDS",
    "ThrusterTraces",
    "PlotData", "PLOTTED", "OPTIONS", "AXES", "HEADING_UNITS", "HEADING_AXIS", "engineering_prefix",
]


#: Most points drawn per line of the error and track plots; longer runs are strided
#: (the CSV keeps every sample, and the controls plot draws every sample).
MAX_POINTS = 1500


def _stride(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _decade_label(x: float, pos: int | None = None) -> str:
    """Plain-text decade label, ``1e-6``: mathtext labels cost half the figure's time."""
    return f"1e{round(math.log10(x)):d}" if x > 0 else ""


#: The arrays the figures draw (``tau_command`` only for sampled-data runs).  A
#: :class:`PlotData` also carries ``settle_band``, taken from the scenario.
PLOTTED = ("t", "e", "eta", "eta_d", "tau", "tau_command")

#: Valid values of the ``heading_unit`` option.
HEADING_UNITS = ("rad", "deg")

#: The options of each kind, with their defaults (see :func:`plot`).
OPTIONS: dict[str, dict[str, Any]] = {
    "errors": {"heading_unit": "rad", "band": True},
    "track": {},
    "controls": {},
}

#: How many Axes ``ax=`` must hold for each kind (see :func:`plot`).
AXES: dict[str, tuple[int, ...]] = {"errors": (1, 2), "track": (1,), "controls": (3,)}

_AXES_WORDS = {
    "errors": "one Axes (the linear panel) or a sequence of two (linear, then log |error|)",
    "track": "one Axes",
    "controls": "a sequence of three Axes (tau_u, tau_v, tau_r), or for a run with a "
                "thruster layout three plus one per thruster plus one for the azimuth angles "
                "(PlotData.thrusters.panels)",
}


@dataclass(frozen=True)
class PlotData:
    """What the figures need of a result: the :data:`PLOTTED` arrays, the band, the title.

    Plain arrays and a string, so that it can cross a process boundary as data
    (:mod:`shiptrack.io.figure_worker`); build it with :meth:`of`.

    Attributes
    ----------
    settle_band : numpy.ndarray or None
        The scenario's settling bands ``[x (m), y (m), psi (rad)]``
        (``report.settle_position`` twice, then ``report.settle_heading``);
        ``None`` when the result has no scenario.
    tau_limit : numpy.ndarray or None
        The actuators' saturation limits ``[tau_u (N), tau_v (N), tau_r (N m)]``
        (``actuators.limit``; ``inf`` where a channel is unlimited); ``None`` for a
        run without actuators (the continuous loop).
    """

    t: np.ndarray
    e: np.ndarray
    eta: np.ndarray
    eta_d: np.ndarray
    tau: np.ndarray
    title: str
    tau_command: np.ndarray | None = None
    settle_band: np.ndarray | None = None
    tau_limit: np.ndarray | None = None
    thrusters: ThrusterTraces | None = None
    #: A mission's waypoints (m, 2 columns x, y), None without a mission.
    waypoints: np.ndarray | None = None
    #: A path mission's path, densely sampled (m, columns x, y), and its switching points
    #: (the starts and ends of the turns, where one leg hands over to the next).
    path: np.ndarray | None = None
    switches: np.ndarray | None = None
    #: A path mission's cross-track error at each sample (m) and the leg it is on (-1:
    #: outside the mission's duration).
    cross_track: np.ndarray | None = None
    leg: np.ndarray | None = None

    @classmethod
    def of(cls, result: SimulationResult | PlotData) -> PlotData:
        """The plotted data of a result (a :class:`PlotData` is returned as it is)."""
        if isinstance(result, PlotData):
            return result
        arrays = {k: getattr(result, k, None) for k in PLOTTED}
        return cls(**{k: np.asarray(v) for k, v in arrays.items() if v is not None},
                   title=_title(result), settle_band=_settle_band(result),
                   tau_limit=_tau_limit(result), thrusters=ThrusterTraces.of(result),
                   **_mission_data(result))


@dataclass(frozen=True)
class ThrusterTraces:
    """Each thruster's signals and limits, for the controls figure of a run with a layout.

    Attributes
    ----------
    names, kinds : tuple of str
        In the layout's order; ``kinds`` from ``"main"``, ``"tunnel"``, ``"azimuth"``,
        ``"rudder"``.
    thrust, thrust_command : numpy.ndarray (n, r)
        Delivered thrust at each tick and the allocator's command, N.
    thrust_min, thrust_max : numpy.ndarray (r,)
        The thrust limits ``-K_T,r n_min^2`` and ``K_T,f n_max^2``, N.
    angle, angle_command : numpy.ndarray (n, r)
        Angle at each tick and its command, rad (drawn for azimuths and rudders only).
    angle_min, angle_max : numpy.ndarray (r,)
        An azimuth's angle range, rad (``-inf``/``inf``: free rotation), a rudder's
        ``-/+ rudder_max``.
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    thrust: np.ndarray
    thrust_command: np.ndarray
    thrust_min: np.ndarray
    thrust_max: np.ndarray
    angle: np.ndarray
    angle_command: np.ndarray
    angle_min: np.ndarray
    angle_max: np.ndarray

    @property
    def azimuths(self) -> tuple[int, ...]:
        """Indices of the azimuth thrusters."""
        return tuple(i for i, k in enumerate(self.kinds) if k == "azimuth")

    @property
    def rudders(self) -> tuple[int, ...]:
        """Indices of the rudder-propellers."""
        return tuple(i for i, k in enumerate(self.kinds) if k == "rudder")

    @property
    def steered(self) -> tuple[int, ...]:
        """Indices of the thrusters with a steered angle: azimuths and rudders."""
        return tuple(i for i, k in enumerate(self.kinds) if k in ("azimuth", "rudder"))

    @property
    def panels(self) -> int:
        """Axes the thruster part of the controls figure needs: one per thruster, plus
        one for the azimuth and rudder angles when there are any."""
        return len(self.names) + (1 if self.steered else 0)

    #: Prefix of the arrays in :meth:`to_message` (they share a namespace with PlotData's).
    PREFIX = "thrusters."

    def to_message(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Plain data for :mod:`shiptrack.io.figure_worker` (no pickle): a header of the
        names and kinds, and the arrays with :attr:`PREFIX`; :meth:`from_message` inverts it."""
        header = {"thruster_names": list(self.names), "thruster_kinds": list(self.kinds)}
        arrays = {self.PREFIX + k: v for k, v in vars(self).items() if isinstance(v, np.ndarray)}
        return header, arrays

    @classmethod
    def from_message(cls, header: dict[str, Any], arrays: dict[str, np.ndarray]
                     ) -> ThrusterTraces | None:
        """The traces :meth:`to_message` wrote (``None`` if it wrote none)."""
        if "thruster_names" not in header:
            return None
        fields = {k[len(cls.PREFIX):]: v for k, v in arrays.items() if k.startswith(cls.PREFIX)}
        return cls(names=tuple(header["thruster_names"]),
                   kinds=tuple(header["thruster_kinds"]), **fields)

    @classmethod
    def of(cls, result: Any) -> ThrusterTraces | None:
        """The traces of a run with a layout (its scenario's), else ``None``."""
        thr = getattr(result, "thrusters", None) or {}
        layout = getattr(getattr(getattr(getattr(result, "scenario", None), "sampled", None),
                                 "thrusters", None), "layout", None)
        if not thr or layout is None:
            return None
        units = layout.thrusters
        inf = np.inf
        return cls(
            names=tuple(t.name for t in units), kinds=tuple(t.kind for t in units),
            thrust=np.asarray(thr["thrust"], float),
            thrust_command=np.asarray(thr["thrust_cmd"], float),
            thrust_min=np.array([t.shaft.thrust_min for t in units]),
            thrust_max=np.array([t.shaft.thrust_max for t in units]),
            angle=np.asarray(thr["angle"], float),
            angle_command=np.asarray(thr["angle_cmd"], float),
            angle_min=np.where([t.kind == "main" or t.kind == "tunnel" for t in units], -inf,
                               layout.angle_limits()[0]),
            angle_max=np.where([t.kind == "main" or t.kind == "tunnel" for t in units], inf,
                               layout.angle_limits()[1]),
        )


def _mission_data(result: SimulationResult) -> dict[str, Any]:
    """The mission arrays of :class:`PlotData` (none without a mission)."""
    from shiptrack.world.mission import PathPlan, SetpointPlan, project

    plan = getattr(getattr(getattr(result, "scenario", None), "reference", None), "mission",
                   None)
    if isinstance(plan, SetpointPlan):
        return {"waypoints": np.asarray(plan.setpoints[:, :2])}
    if not isinstance(plan, PathPlan):
        return {}
    grid = np.linspace(0.0, plan.length, 2000)
    switches = plan.at(plan.switch_s)[0] if plan.switch_s.size else np.zeros((0, 2))
    t = np.asarray(result.t, dtype=float)
    s, e_c = project(plan, np.asarray(result.eta, dtype=float)[:, :2])
    leg = np.clip(np.searchsorted(plan.leg_bounds, s, side="right") - 1, 0,
                  plan.waypoints.shape[0] - 2)
    leg = np.where(t <= plan.duration, leg, -1)
    return {"waypoints": np.asarray(plan.waypoints), "path": plan.at(grid)[0],
            "switches": switches, "cross_track": e_c, "leg": leg}


def _tau_limit(result: SimulationResult) -> np.ndarray | None:
    sampled = getattr(getattr(result, "scenario", None), "sampled", None)
    limit = getattr(getattr(sampled, "actuators", None), "limit", None)
    return None if limit is None else np.asarray(limit, dtype=float).reshape(3)


def _settle_band(result: SimulationResult) -> np.ndarray | None:
    report = getattr(getattr(result, "scenario", None), "report", None)
    if report is None:
        return None
    return np.array([report.settle_position, report.settle_position, report.settle_heading],
                    dtype=float)


def _title(result: SimulationResult | PlotData) -> str:
    if isinstance(result, PlotData):
        return result.title
    sc = result.scenario
    name = label((sc.name or "run") if sc is not None else "run")
    k2 = f", {controller_label(sc, short=True)}" if sc is not None else ""
    vessel = f", {sc.vessel.name}" if sc is not None else ""
    status = "" if result.success else f" [{result.status.value}]"
    return f"{name}{vessel}{k2}{status}"


#: Longest user label drawn in a title (a longer one is cut, with an ellipsis).
MAX_LABEL = 80


def label(text: str) -> str:
    """User text (a scenario name) made safe to draw: literal ``$``, no control characters.

    matplotlib would read ``$...$`` as mathtext (and fail on bad mathtext), and a
    control character or a megabyte-long name has no place in a title.
    """
    clean = "".join(ch if ch.isprintable() else "?" for ch in str(text)[: MAX_LABEL + 1])
    if len(clean) > MAX_LABEL:
        clean = clean[: MAX_LABEL - 1] + "\u2026"
    return clean.replace("$", r"\$")


def engineering_prefix(values: Any) -> tuple[float, str]:
    """The SI prefix for an axis of forces or moments: ``(factor, prefix)``.

    ``factor`` is 1, 1e3 or 1e6 (prefix ``""``, ``"k"`` or ``"M"``), the largest one
    not above the largest finite ``|value|``: the plotted ``values / factor`` then
    peak between 1 and 1000 (below 1 N, or nothing finite: plain N).

    Examples
    --------
    >>> engineering_prefix([0.0, -2e6])
    (1000000.0, 'M')
    >>> engineering_prefix([350.0])
    (1.0, '')
    """
    a = np.abs(np.asarray(values, dtype=float))
    a = a[np.isfinite(a)]
    peak = float(a.max()) if a.size else 0.0
    for factor, prefix in ((1e6, "M"), (1e3, "k")):
        if peak >= factor:
            return factor, prefix
    return 1.0, ""


# --- drawing into axes --------------------------------------------------------------


#: The label of the heading's own y axis (a twin of the linear panel), to find it.
HEADING_AXIS = "heading error"


def _draw_errors(data: PlotData, axes: Sequence[Axes], *, heading_unit: str,
                 band: bool) -> None:
    """Tracking errors in the paper's style: x solid, y dash-dot, psi dotted.

    ``axes[0]`` is linear (as in the paper), x and y in metres on its left axis
    and the heading in rad (or deg) on a right axis of its own (a twin, labelled
    :data:`HEADING_AXIS`): on one axis a 0.1 rad heading error would be a flat
    line beside 5 m of position error.  ``axes[1]``, if given, shows ``|e|`` on a
    log scale so the exponential convergence is visible (decades of m and rad
    share it well).  The scenario's settling bands are shaded on the linear panel
    (the heading band on the heading axis) and drawn as dashed lines (the band's
    edge) on the log one.  The legend sits above the linear panel, off the data.
    """
    from matplotlib.ticker import FuncFormatter

    ax = axes[0]
    ax_log = axes[1] if len(axes) > 1 else None
    ax_psi = ax.twinx()
    ax_psi.set_label(HEADING_AXIS)
    deg = heading_unit == "deg"
    scale = np.array([1.0, 1.0, 180.0 / math.pi if deg else 1.0])
    hu = "deg" if deg else "rad"
    heading_color = "tab:brown"
    styles = (("x - x_d (m)", "-", ax, "k"), ("y - y_d (m)", "-.", ax, "k"),
              (f"psi - psi_d ({hu})", ":", ax_psi, heading_color))
    k = _stride(data.t.size)
    t, e = data.t[k], data.e[k] * scale
    if band and data.settle_band is not None:
        pos, head = float(data.settle_band[0]), float(data.settle_band[2]) * scale[2]
        for b, target, color, gid, text in (
            (pos, ax, "tab:blue", "settling-band-position", f"settling band x, y (±{pos:g} m)"),
            (head, ax_psi, "tab:orange", "settling-band-heading",
             f"settling band psi (±{head:.3g} {hu})"),
        ):
            target.axhspan(-b, b, color=color, alpha=0.18, lw=0, zorder=0.5, label=text, gid=gid)
            if ax_log is not None:
                ax_log.axhline(b, color=color, lw=1.0, ls="--", zorder=0.6, gid=gid)
    for j, (name, ls, target, color) in enumerate(styles):
        target.plot(t, e[:, j], ls, color=color, label=name)
        if ax_log is not None:
            with np.errstate(divide="ignore"):
                ax_log.semilogy(t, np.abs(e[:, j]), ls, color=color, label=name)
    ax.set_ylabel("position error (m)")
    ax_psi.set_ylabel(f"heading error ({hu})", color=heading_color)
    ax_psi.tick_params(axis="y", colors=heading_color)
    handles, labels = ax.get_legend_handles_labels()
    more = ax_psi.get_legend_handles_labels()
    # Above the panel, under the title: off the data, whatever the run.
    ax.legend(handles + more[0], labels + more[1], loc="lower center",
              bbox_to_anchor=(0.5, 1.0), ncol=3, fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    ax.set_title(data.title, fontsize=9, pad=36)
    if ax_log is None:
        ax.set_xlabel("time (s)")
        return
    ax_log.yaxis.set_major_formatter(FuncFormatter(_decade_label))
    ax_log.set_ylabel(f"|error| (m, {hu})")
    ax_log.set_xlabel("time (s)")
    ax_log.grid(alpha=0.3, which="both")


def _draw_track(data: PlotData, axes: Sequence[Axes]) -> None:
    """Ship track against the reference in the horizontal plane (east right, north up).

    The reference is drawn above the ship (so it stays visible once the ship is on
    it), and the legend goes where it covers the least data (``loc="best"``).
    """
    ax = axes[0]
    k = _stride(data.t.size)
    ax.plot(data.eta[k, 1], data.eta[k, 0], "-", color="k", lw=1.5, zorder=2, label="ship")
    ax.plot(data.eta_d[k, 1], data.eta_d[k, 0], "--", color="tab:orange", lw=1.5, zorder=3,
            label="reference")
    ax.plot(data.eta[0, 1], data.eta[0, 0], "o", color="k", zorder=4, label="start")
    if data.path is not None:
        ax.plot(data.path[:, 1], data.path[:, 0], "-", color="tab:blue", lw=0.8, zorder=1,
                label="path")
    if data.switches is not None and len(data.switches):
        ax.plot(data.switches[:, 1], data.switches[:, 0], "|", color="tab:blue", ms=8,
                zorder=4, label="switching points")
    if data.waypoints is not None:
        ax.plot(data.waypoints[:, 1], data.waypoints[:, 0], "s", mfc="none", color="tab:red",
                ms=7, zorder=5, label="waypoints")
    ax.set_xlabel("y, east (m)")
    ax.set_ylabel("x, north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    ax.set_title(data.title, fontsize=9)


def _draw_controls(data: PlotData, axes: Sequence[Axes]) -> None:
    """Surge and sway force and yaw moment against time, in N/kN/MN and N m/kN m/MN m.

    Where the actuators saturate a channel (a finite ``actuators.limit``), the
    limit is drawn as a pair of dash-dot red lines at ``+/-limit`` (gid
    ``"thrust-limit"``): a command beyond them is what the thrusters cannot give.
    """
    from matplotlib.ticker import ScalarFormatter

    names = (("tau_u", "N"), ("tau_v", "N"), ("tau_r", "N m"))
    commanded = data.tau_command
    limits = np.full(3, np.inf) if data.tau_limit is None else np.asarray(data.tau_limit, float)
    # Every sample: the command peaks in the first samples, and striding would hide them.
    for j, ax in enumerate(axes[:3]):
        columns = [data.tau[:, j]] if commanded is None else [data.tau[:, j], commanded[:, j]]
        factor, prefix = engineering_prefix(np.concatenate(columns))
        name, unit = names[j]
        if commanded is not None:
            ax.plot(data.t, commanded[:, j] / factor, "--", color="0.5", label="commanded")
        ax.plot(data.t, data.tau[:, j] / factor, color="k",
                label="applied" if commanded is not None else None)
        if np.isfinite(limits[j]) and limits[j] > 0:
            lim = limits[j] / factor
            ax.axhline(lim, color="tab:red", ls="-.", lw=1.0, zorder=1.5, gid="thrust-limit",
                       label=f"actuator limit (±{lim:.3g} {prefix}{unit})")
            ax.axhline(-lim, color="tab:red", ls="-.", lw=1.0, zorder=1.5, gid="thrust-limit")
        ax.set_ylabel(f"{name} ({prefix}{unit})")
        formatter = ax.yaxis.get_major_formatter()
        if isinstance(formatter, ScalarFormatter):
            formatter.set_useOffset(False)  # no "+2e6" offset text: the unit says it
        ax.grid(alpha=0.3)
        if np.isfinite(limits[j]) and limits[j] > 0:
            ax.legend(loc="upper right", fontsize=8)
    axes[2].set_xlabel("time (s)")
    if commanded is not None and axes[0].get_legend() is None:
        axes[0].legend(loc="upper right")
    axes[0].set_title(data.title, fontsize=9)
    if data.thrusters is not None and len(axes) > 3:
        _draw_thrusters(data.t, data.thrusters, axes[3:])


def _draw_thrusters(t: np.ndarray, tr: ThrusterTraces, axes: Sequence[Axes]) -> None:
    """Each thruster's thrust against its limits, then the steered angles against theirs.

    One Axes per thruster: the allocator's command (dashed grey) and the delivered
    thrust (black), in N/kN/MN, with the thrust limits ``thrust_max`` and ``thrust_min``
    as dash-dot red lines (gid ``"thruster-limit"``); then, with azimuths or rudders, one
    Axes of their angles in degrees (solid: the angle; dashed: its command), with a limited
    range's ends (a rudder's ``-/+ rudder_max``) as dash-dot lines (gid ``"angle-limit"``).
    """
    for k, ax in enumerate(axes[:len(tr.names)]):
        lo, hi = tr.thrust_min[k], tr.thrust_max[k]
        factor, prefix = engineering_prefix(np.array([lo, hi]))
        ax.plot(t, tr.thrust_command[:, k] / factor, "--", color="0.5", label="commanded")
        ax.plot(t, tr.thrust[:, k] / factor, color="k", label="delivered")
        for value in (hi, lo):
            if value != 0.0:
                ax.axhline(value / factor, color="tab:red", ls="-.", lw=1.0, zorder=1.5,
                           gid="thruster-limit")
        ax.set_ylabel(f"{label(tr.names[k])} ({prefix}N)", fontsize=8)
        ax.grid(alpha=0.3)
    if tr.steered:
        ax = axes[len(tr.names)]
        for k in tr.steered:
            (line,) = ax.plot(t, np.degrees(tr.angle[:, k]), label=label(tr.names[k]))
            ax.plot(t, np.degrees(tr.angle_command[:, k]), "--", color=line.get_color(), lw=0.8)
            for value in (tr.angle_min[k], tr.angle_max[k]):
                if np.isfinite(value):
                    ax.axhline(np.degrees(value), color=line.get_color(), ls="-.", lw=1.0,
                               gid="angle-limit")
        words = [w for w, idx in (("azimuth", tr.azimuths), ("rudder", tr.rudders)) if idx]
        ax.set_ylabel(f"{' / '.join(words)} angle (deg)", fontsize=8)
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[0].set_title("thrusters against their limits", fontsize=9)
    axes[-1].set_xlabel("time (s)")


# --- new figures with fixed margins -------------------------------------------------


def _layout_errors(fig: Figure) -> list[Axes]:
    fig.subplots_adjust(left=0.1, right=0.9, bottom=0.09, top=0.87, hspace=0.08)
    return list(fig.subplots(2, 1, sharex=True))


def _layout_track(fig: Figure) -> list[Axes]:
    fig.subplots_adjust(left=0.13, right=0.96, bottom=0.09, top=0.93)
    return [fig.subplots()]


def _layout_controls(fig: Figure, data: PlotData | None = None) -> list[Axes]:
    panels = 0 if data is None or data.thrusters is None else data.thrusters.panels
    if not panels:
        fig.subplots_adjust(left=0.12, right=0.97, bottom=0.09, top=0.94, hspace=0.12)
        return list(fig.subplots(3, 1, sharex=True))
    # a layout: the forces on the left, each thruster (and the azimuth angles) on the right
    fig.set_size_inches(14, max(6.0, 1.3 * panels))
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.07, top=0.95, wspace=0.25)
    grid = fig.add_gridspec(3 * panels, 2)
    tau = [fig.add_subplot(grid[j * panels:(j + 1) * panels, 0]) for j in range(3)]
    for ax in tau[1:]:
        ax.sharex(tau[0])
    thr = [fig.add_subplot(grid[3 * k:3 * (k + 1), 1], sharex=tau[0]) for k in range(panels)]
    return tau + thr


_DRAW: dict[str, Callable[..., None]] = {
    "errors": _draw_errors, "track": _draw_track, "controls": _draw_controls,
}
_LAYOUT: dict[str, tuple[tuple[float, float], Callable[[Figure], list[Axes]]]] = {
    "errors": ((8, 6), _layout_errors),
    "track": ((6, 6), _layout_track),
    "controls": ((8, 6), _layout_controls),
}


def _options(kind: str, options: dict[str, Any]) -> dict[str, Any]:
    """The defaults of ``kind`` updated with ``options``, checked."""
    valid = OPTIONS[kind]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise TypeError(
            f"plot kind {kind!r} takes no option {', '.join(map(repr, unknown))}; "
            f"its options are {sorted(valid) or 'none'}"
        )
    merged = {**valid, **options}
    if "heading_unit" in merged and merged["heading_unit"] not in HEADING_UNITS:
        raise ValueError(
            f"heading_unit must be one of {HEADING_UNITS}, got {merged['heading_unit']!r}"
        )
    if "band" in merged and not isinstance(merged["band"], (bool, np.bool_)):
        raise ValueError(f"band must be True or False, got {merged['band']!r}")
    return merged


def _given_axes(kind: str, ax: Any, data: PlotData | None = None) -> list[Axes]:
    """``ax`` as a list of Axes, checked against :data:`AXES`."""
    from matplotlib.axes import Axes

    if isinstance(ax, Axes):
        axes = [ax]
    elif isinstance(ax, np.ndarray):
        axes = list(ax.ravel())
    elif isinstance(ax, Sequence) and not isinstance(ax, (str, bytes)):
        axes = list(ax)
    else:
        raise ValueError(
            f"ax for kind {kind!r} must be {_AXES_WORDS[kind]}, got {type(ax).__name__}"
        )
    bad = [type(a).__name__ for a in axes if not isinstance(a, Axes)]
    if bad:
        raise ValueError(f"ax for kind {kind!r} must hold matplotlib Axes only, got {bad}")
    sizes = AXES[kind]
    if kind == "controls" and data is not None and data.thrusters is not None:
        sizes = (3, 3 + data.thrusters.panels)   # the forces, or with each thruster
    if len(axes) not in sizes:
        raise ValueError(
            f"ax for kind {kind!r} must be {_AXES_WORDS[kind]}, got {len(axes)} Axes"
        )
    return axes


def _figure_of(ax: Axes) -> Figure:
    try:
        return ax.get_figure(root=True)  # matplotlib >= 3.10: not a SubFigure
    except TypeError:
        return ax.get_figure()


def _new_figure(kind: str, data: PlotData, *, pyplot: bool, **options: Any) -> Figure:
    """A new figure of ``kind`` with fixed margins: pyplot-managed, or a bare Figure."""
    figsize, layout = _LAYOUT[kind]
    if pyplot:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=figsize)
    else:
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
    axes = layout(fig, data) if kind == "controls" else layout(fig)
    _DRAW[kind](data, axes, **options)
    return fig


# --- public -------------------------------------------------------------------------


def plot(result: SimulationResult | PlotData, kind: str = "errors", *, ax: Any = None,
         **options: Any) -> Figure:
    """Draw one figure of a run; ``result.plot(kind, ax=..., **options)`` calls this.

    Parameters
    ----------
    result : SimulationResult, SampledResult or PlotData
        The run.
    kind : {"errors", "track", "controls"}
        ``"errors"``: tracking errors in the paper's Figure 1/2 style, linear panel
        and ``|error|`` on a log scale, with the scenario's settling bands.
        ``"track"``: x-y track against the reference.  ``"controls"``: forces and
        moment against time (commanded and applied for sampled-data runs), each
        axis in N, kN or MN (N m, kN m or MN m) chosen from its data; a new figure
        of a run with a thruster layout adds a column with each thruster's thrust
        against its limits and the azimuth angles against their range.
    ax : matplotlib Axes or sequence of Axes, optional
        Draw into these instead of a new figure.  What each kind needs (a
        numpy array of Axes, as ``plt.subplots`` returns, is flattened):

        * ``"errors"``: one Axes (the linear panel only) or two (linear, then
          ``|error|``; the second is set to a log scale);
        * ``"track"``: one Axes (its aspect is set to equal);
        * ``"controls"``: three Axes (``tau_u``, ``tau_v``, ``tau_r``); for a run
          with a thruster layout, three or ``3 + PlotData.of(result).thrusters.panels``
          (then also one per thruster, its thrust against its limits, and one of
          the azimuth angles against their range: :class:`ThrusterTraces`).
    heading_unit : {"rad", "deg"}, default "rad"
        ``"errors"`` only: the unit of the heading error (and its band).
    band : bool, default True
        ``"errors"`` only: shade the scenario's settling bands
        (``report.settle_position`` for x and y, ``report.settle_heading`` for
        psi); nothing is drawn for a result without a scenario.

    Returns
    -------
    matplotlib.figure.Figure
        Without ``ax``, a new pyplot-managed figure (``plt.show()``, ``fig.show()``
        and ``plt.close(fig)`` work on it); with ``ax``, the figure that holds the
        given axes.

    Raises
    ------
    ValueError
        For an unknown ``kind``, an ``ax`` that is not what the kind needs, or a
        bad option value (``heading_unit`` not ``"rad"``/``"deg"``, ``band`` not a
        bool).
    TypeError
        For an option the kind does not take (see :data:`OPTIONS`).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {sorted(KINDS)}, got {kind!r}")
    opts = _options(kind, options)
    data = PlotData.of(result)
    if ax is None:
        return _new_figure(kind, data, pyplot=True, **opts)
    axes = _given_axes(kind, ax, data)
    _DRAW[kind](data, axes, **opts)
    return _figure_of(axes[0])


def plot_errors(result: SimulationResult | PlotData, *, ax: Any = None,
                heading_unit: str = "rad", band: bool = True) -> Figure:
    """Tracking errors: ``plot(result, "errors", ...)`` (see :func:`plot`)."""
    return plot(result, "errors", ax=ax, heading_unit=heading_unit, band=band)


def plot_track(result: SimulationResult | PlotData, *, ax: Any = None) -> Figure:
    """x-y track against the reference: ``plot(result, "track", ...)`` (see :func:`plot`)."""
    return plot(result, "track", ax=ax)


def plot_controls(result: SimulationResult | PlotData, *, ax: Any = None) -> Figure:
    """Forces and moment against time: ``plot(result, "controls", ...)`` (see :func:`plot`)."""
    return plot(result, "controls", ax=ax)


KINDS = {"errors": plot_errors, "track": plot_track, "controls": plot_controls}


#: The PNG files of a run, by figure kind.
FIGURES = {"errors": "errors.png", "track": "track.png", "controls": "controls.png"}


def cross_track_figure(data: PlotData) -> Figure:
    """A path mission's cross-track error against time, one panel per leg (m).

    The leg of a sample is the one whose share of the path (from the middle of the turn
    before it to the middle of the turn after it) holds the nearest path point.
    """
    from matplotlib.figure import Figure

    if data.cross_track is None or data.leg is None:
        raise ValueError("cross_track_figure needs a path mission's run")
    legs = [k for k in range(int(data.leg.max(initial=-1)) + 1) if np.any(data.leg == k)]
    fig = Figure(figsize=(7, 1.6 + 1.3 * max(len(legs), 1)), layout="constrained")
    axes = fig.subplots(max(len(legs), 1), 1, squeeze=False, sharey=True)[:, 0]
    for ax, k in zip(axes, legs, strict=False):
        m = data.leg == k
        ax.plot(data.t[m], data.cross_track[m], "-", color="k", lw=1.0)
        rms = float(np.sqrt(np.mean(data.cross_track[m] ** 2)))
        ax.set_ylabel(f"leg {k} (m)")
        ax.set_title(f"leg {k}: waypoint {k} to {k + 1}, RMS {rms:.3g} m", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(label(f"cross-track error per leg, {data.title}"), fontsize=9)
    return fig


def write_figures(result: SimulationResult | PlotData, out_dir: Path) -> list[Path]:
    """Tracking errors, x-y track and controls as PNG files, with the default options;
    with a path mission also ``cross-track.png`` (:func:`cross_track_figure`).

    Draws bare ``Figure`` objects (no pyplot, no GUI backend), so it is safe in a
    helper process and leaves no figure open.
    """
    data = PlotData.of(result)
    paths = []
    if data.cross_track is not None:
        fig = cross_track_figure(data)
        path = Path(out_dir) / "cross-track.png"
        atomic_write(path, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110, format="png"))
        paths.append(path)
    for kind, filename in FIGURES.items():
        fig = _new_figure(kind, data, pyplot=False, **OPTIONS[kind])
        path = Path(out_dir) / filename
        atomic_write(path, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110, format="png"))
        paths.append(path)
    return paths
