"""Animation of a run: a top-down view of the hull, its reference, the track, forces and time.

``result.animate()`` returns a :class:`RunAnimation` (a matplotlib
``FuncAnimation`` that a notebook shows inline, as JavaScript/HTML), and
``shiptrack animate RUN_DIR --out run.gif`` (or ``.mp4``) writes one from a run
folder (:mod:`shiptrack.io.run_folder`).  docs/animation.md.

The view is the one of the track figure (:mod:`shiptrack.sim.plotting`): east
``y`` to the right, north ``x`` up (Fossen 2021, NED: ``x`` north, ``y`` east,
heading ``psi`` from north towards east, so a positive ``psi`` turns the bow
clockwise on the map).  A body-frame point ``p_b = [x_b, y_b]`` (``x_b``
forward, ``y_b`` starboard, from the origin ``CO`` the pose ``eta = [x, y,
psi]`` refers to) is drawn at ``[x, y] + R(psi) p_b`` with
``R(psi) = [[cos psi, -sin psi], [sin psi, cos psi]]``, the position block of
the paper's kinematic matrix ``J(psi)`` of eq (1)
(:func:`shiptrack.model.dynamics.rotation`).

Each frame shows

* the hull: the outline :data:`HULL_SHAPE` scaled to the vessel's length ``L``
  and beam ``B`` (its ``[dimensions]``) at the pose, ``CO`` at mid-length;
* the reference as a ghost hull at ``eta_d`` (dashed outline), and its whole
  path (faint);
* the track so far (every output sample up to the frame);
* the applied force ``tau`` in the body frame: a surge arrow along the hull's
  axis and a sway arrow across it, from ``CO``, each ``ARROW_LENGTH * L`` long
  at its axis's scale (the actuator limit ``actuators.limit`` where finite, else
  the run's peak ``|tau|``), and the yaw moment as an arc about ``CO`` of
  ``ARC_SPAN`` degrees at its scale (clockwise on the map for ``tau_r > 0``);
* with a thruster layout, one arrow per thruster at its position ``(l_x,
  l_y)``, along the force it delivers (``thrust_k`` of the run along the
  thruster's direction at ``angle_k``: ``[1, 0]`` for a main propeller,
  ``[0, 1]`` for a tunnel thruster, ``[cos a, sin a]`` for an azimuth;
  the first two entries of its configuration column, Fossen 2021 ch. 11.2),
  ``THRUSTER_ARROW * L`` long at the thruster's largest thrust
  ``kt_forward n_max^2``;
* the waypoints of a mission (``mission.waypoints``), where the run has them;
* the time.

Frames are decimated to a stated rate: frame ``i`` shows the run at
``t_i = t_0 + i * speed / fps`` (:func:`frame_times`), drawn from the output
sample nearest to ``t_i`` (:func:`frame_samples`); the video lasts
``n_frames / fps`` seconds.  GIF is written with pillow (a matplotlib
dependency), MP4 with the ffmpeg that the ``animation`` extra's
``imageio-ffmpeg`` carries.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.animation import FuncAnimation

from shiptrack.atomic import atomic_write
from shiptrack.progress import ProgressHook

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "AnimationData", "Animator", "RunAnimation", "MissingExtra", "animate", "write",
    "frame_times", "frame_samples", "body_to_plot", "hull_outline", "thruster_direction",
    "time_label", "render_frames", "FORMATS", "HULL_SHAPE", "DEFAULT_FPS", "DEFAULT_SPEED",
    "ARROW_LENGTH", "THRUSTER_ARROW", "ARC_SPAN", "vessel_record", "parse_waypoints",
]

Array = np.ndarray

#: Output formats by file suffix, and the writer each uses.
FORMATS = {".gif": "pillow", ".mp4": "ffmpeg"}
#: Frames per second of the video (``--fps``).
DEFAULT_FPS = 10.0
#: Seconds of run per second of video (``--speed``, a real-time factor).
DEFAULT_SPEED = 10.0
#: Length of a force arrow at its axis's scale, as a fraction of the hull's length.
ARROW_LENGTH = 0.6
#: Length of a thruster's arrow at its largest thrust, as a fraction of the hull's length.
THRUSTER_ARROW = 0.3
#: Span of the yaw-moment arc at the yaw axis's scale, degrees.
ARC_SPAN = 150.0
#: Radius of the yaw-moment arc, as a fraction of the hull's length.
ARC_RADIUS = 0.3

#: The hull's outline in the body frame: ``[x_b / L, y_b / B]`` (x forward, y starboard,
#: from ``CO`` at mid-length), stern to bow along the port side (y < 0) and back along
#: starboard.  It spans exactly ``[-1/2, 1/2]`` on both axes: ``L`` long, ``B`` wide.
HULL_SHAPE = np.array([
    (-0.50, -0.40), (-0.46, -0.50), (0.15, -0.50), (0.30, -0.44), (0.42, -0.28),
    (0.50, 0.00),
    (0.42, 0.28), (0.30, 0.44), (0.15, 0.50), (-0.46, 0.50), (-0.50, 0.40),
])


class MissingExtra(ImportError):
    """A format needs a package that is not installed; the message names the extra."""


# --- geometry ------------------------------------------------------------------------


def body_to_plot(eta: Sequence[float], points: Any) -> Array:
    """Body-frame points ``[x_b, y_b]`` (m) as plot coordinates ``[east, north]`` (m).

    ``[x, y] + R(psi) p_b`` (``R`` the position block of ``J(psi)`` of eq (1)),
    then swapped to ``(y, x)``: the plot's horizontal axis is east, its vertical
    axis north.
    """
    x, y, psi = (float(v) for v in eta[:3])
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    c, s = math.cos(psi), math.sin(psi)
    north = x + c * p[:, 0] - s * p[:, 1]
    east = y + s * p[:, 0] + c * p[:, 1]
    return np.column_stack([east, north])


def hull_outline(eta: Sequence[float], length: float, beam: float) -> Array:
    """The hull's polygon at pose ``eta`` in plot coordinates ``[east, north]`` (m)."""
    return body_to_plot(eta, HULL_SHAPE * np.array([length, beam]))


def thruster_direction(kind: str, angle: float) -> Array:
    """Unit body-frame direction ``[x_b, y_b]`` of a thruster's force at ``angle`` (rad).

    The first two entries of its configuration column (Fossen 2021 ch. 11.2;
    :mod:`shiptrack.world.thrusters`): main propeller and rudder-propeller
    ``[1, 0]``, tunnel ``[0, 1]``, azimuth ``[cos a, sin a]``.
    """
    if kind == "tunnel":
        return np.array([0.0, 1.0])
    if kind == "azimuth":
        return np.array([math.cos(angle), math.sin(angle)])
    return np.array([1.0, 0.0])


def time_label(t: float) -> str:
    """The time text of a frame."""
    return f"t = {t:.1f} s"


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number > 0, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def frame_times(t0: float, t_end: float, fps: float = DEFAULT_FPS,
                speed: float = DEFAULT_SPEED) -> Array:
    """The run time (s) each frame shows: ``t_0 + i * speed / fps`` up to ``t_end``.

    ``fps`` frames per second of video, ``speed`` seconds of run per second of
    video; ``floor((t_end - t_0) fps / speed) + 1`` frames (one frame for a run
    of one sample).

    Raises
    ------
    ValueError
        For ``fps`` or ``speed`` not a finite number > 0.
    """
    fps, speed = _positive("fps", fps), _positive("speed", speed)
    span = max(float(t_end) - float(t0), 0.0)
    n = int(math.floor(span * fps / speed + 1e-9)) + 1
    return float(t0) + np.arange(n) * (speed / fps)


def frame_samples(t: Array, times: Array) -> Array:
    """Index of the output sample nearest to each frame time (ties: the earlier)."""
    t = np.asarray(t, dtype=float)
    j = np.clip(np.searchsorted(t, times), 1, max(len(t) - 1, 1))
    if len(t) == 1:
        return np.zeros(len(times), dtype=int)
    earlier = (times - t[j - 1]) <= (t[j] - times)
    return np.where(earlier, j - 1, j).astype(int)


# --- what an animation needs of a run --------------------------------------------------


def vessel_record(config: Mapping[str, Any]):
    """The library record of a run's vessel, from its resolved scenario keys.

    ``vessel.file`` when given, else ``vessel.preset``; ``(record, None)``, or
    ``(None, reason)`` when neither names a readable vessel.
    """
    from shiptrack.world import vessel_library

    file = config.get("vessel.file") or ""
    preset = config.get("vessel.preset") or ""
    try:
        if file:
            return vessel_library.load_file(file), None
        if preset:
            return vessel_library.load(str(preset)), None
    except (KeyError, ValueError, OSError) as exc:
        return None, f"its vessel could not be read ({exc})"
    return None, "the run names no library vessel (vessel.preset or vessel.file)"


def parse_waypoints(value: Any, key: str = "mission.waypoints") -> Array:
    """Waypoints as an (m, 2) array of ``[x, y]`` (m, north and east).

    Accepts rows of 2 or 3 numbers (``[x, y]`` or ``[x, y, psi]``) or tables
    with ``x`` and ``y``.

    Raises
    ------
    ValueError
        Naming ``key``, for anything else or a non-finite coordinate.
    """
    rows = []
    try:
        for row in value:
            if isinstance(row, Mapping):
                rows.append((float(row["x"]), float(row["y"])))
            else:
                r = [float(v) for v in row]
                if len(r) not in (2, 3):
                    raise ValueError
                rows.append((r[0], r[1]))
    except (TypeError, ValueError, KeyError):
        raise ValueError(f"{key} must be a list of [x, y] or [x, y, psi] rows (m, m, rad) "
                         f"or of tables with x and y, got {value!r}") from None
    arr = np.array(rows, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{key} must hold finite coordinates, got {value!r}")
    return arr


def _block(columns: Mapping[str, Any], names: Sequence[str], what: str) -> Array:
    missing = [n for n in names if n not in columns]
    if missing:
        raise ValueError(f"the run has no {what} column(s) {missing}: is it a shiptrack run?")
    return np.column_stack([np.asarray(columns[n], dtype=float) for n in names])


def _scale(limit: Any, values: Array) -> Array:
    """Per-axis scale: the actuator limit where finite and > 0, else the run's peak ``|value|``."""
    peak = np.nanmax(np.abs(values), axis=0) if values.size else np.zeros(values.shape[1])
    peak = np.where(np.isfinite(peak) & (peak > 0), peak, 1.0)
    if limit is None:
        return peak
    try:
        lim = np.broadcast_to(np.asarray(limit, dtype=float), peak.shape)
    except (TypeError, ValueError):
        return peak
    return np.where(np.isfinite(lim) & (lim > 0), lim, peak)


@dataclass(frozen=True)
class AnimationData:
    """What an animation draws: the run's pose, reference, force, thrusters and mission.

    Build it with :meth:`of` (a result) or :meth:`from_columns` (a run folder's
    signals and scenario keys, :func:`shiptrack.io.run_folder.read_run`).

    Attributes
    ----------
    t : ndarray (n,)
        Time, s.
    eta, eta_d : ndarray (n, 3)
        Pose and reference pose ``[x, y, psi]`` (m, m, rad).
    tau : ndarray (n, 3)
        The force applied to the hull, body frame (N, N, N m).
    length, beam : float
        The hull's length and beam, m.
    tau_scale : ndarray (3,)
        The force each arrow's full length stands for (N, N, N m).
    title : str
    thrust, angle : ndarray (n, K) or None
        Each thruster's thrust (N) and angle (rad), with a layout.
    thruster_xy : ndarray (K, 2) or None
        Each thruster's body-frame position ``(l_x, l_y)``, m.
    thruster_kinds : tuple of str
        ``"main"``, ``"tunnel"``, ``"azimuth"`` or ``"rudder"``.
    thrust_scale : ndarray (K,) or None
        Each thruster's largest thrust ``kt_forward n_max^2``, N.
    waypoints : ndarray (m, 2) or None
        ``[x, y]`` of each waypoint, m.
    notes : tuple of str
        What could not be drawn, and why.
    """

    t: Array
    eta: Array
    eta_d: Array
    tau: Array
    length: float
    beam: float
    tau_scale: Array
    title: str = "run"
    thrust: Array | None = None
    angle: Array | None = None
    thruster_xy: Array | None = None
    thruster_kinds: tuple[str, ...] = ()
    thrust_scale: Array | None = None
    waypoints: Array | None = None
    notes: tuple[str, ...] = field(default=())

    @classmethod
    def of(cls, result: Any, *, length: float | None = None, beam: float | None = None,
           waypoints: Any = None) -> AnimationData:
        """The data of a ``SimulationResult`` or ``SampledResult`` (an ``AnimationData``
        is returned as it is)."""
        if isinstance(result, AnimationData):
            return result
        from shiptrack.sim.plotting import PlotData

        config = getattr(getattr(result, "scenario", None), "config", None) or {}
        stats = getattr(result, "stats", {}) or {}
        return cls.from_columns(result.columns(), config, thruster_names=stats.get("thrusters"),
                                title=PlotData.of(result).title, length=length, beam=beam,
                                waypoints=waypoints)

    @classmethod
    def from_columns(
        cls, columns: Mapping[str, Any], config: Mapping[str, Any], *,
        thruster_names: Sequence[str] | None = None, title: str = "run",
        length: float | None = None, beam: float | None = None, waypoints: Any = None,
    ) -> AnimationData:
        """From a run's signals (names of :data:`shiptrack.sim.signals.SIGNALS`) and keys.

        Parameters
        ----------
        columns : mapping of str to array
            ``t``, ``x``, ``y``, ``psi``, ``x_d``, ``y_d``, ``psi_d``, ``tau_u``,
            ``tau_v``, ``tau_r``; with a layout, ``thrust_<k>`` and ``angle_<k>``.
        config : mapping
            The run's resolved scenario keys (``vessel.*``, ``actuators.limit``,
            ``mission.waypoints``).
        thruster_names : sequence of str, optional
            The layout's thruster names in the run's order (``stats["thrusters"]``).
        length, beam : float, optional
            The hull's size (m), instead of the vessel's ``[dimensions]``.
        waypoints : array_like, optional
            Waypoints to draw instead of the run's ``mission.waypoints``.

        Raises
        ------
        ValueError
            For missing pose columns, a bad ``length``/``beam``, or a vessel with
            no dimensions and no ``length`` and ``beam`` given.
        """
        t = np.asarray(columns["t"], dtype=float) if "t" in columns else None
        if t is None or t.ndim != 1 or t.size == 0:
            raise ValueError("the run has no time column 't' (or no samples)")
        eta = _block(columns, ("x", "y", "psi"), "pose")
        eta_d = _block(columns, ("x_d", "y_d", "psi_d"), "reference")
        tau = _block(columns, ("tau_u", "tau_v", "tau_r"), "force")
        notes: list[str] = []
        record, why = vessel_record(config)
        hull = getattr(record, "hull", None)
        if length is None or beam is None:
            if hull is None:
                name = config.get("vessel.name") or "the run's vessel"
                reason = why or f"vessel {name!r} has no [dimensions] (length, beam)"
                raise ValueError(f"the hull's size is unknown: {reason}; give length and beam "
                                 "(m; shiptrack animate --length L --beam B)")
            length = hull.length if length is None else length
            beam = hull.beam if beam is None else beam
        length, beam = _positive("length", length), _positive("beam", beam)
        tau_scale = _scale(config.get("actuators.limit"), tau)
        thrusters = cls._thrusters(columns, record, thruster_names, notes)
        if waypoints is None:
            stored = config.get("mission.waypoints")  # [] without a mission
            empty = stored is None or (isinstance(stored, (list, tuple)) and not stored)
            wp = None if empty else parse_waypoints(stored)
        else:
            wp = parse_waypoints(waypoints, "waypoints")
        return cls(t=t, eta=eta, eta_d=eta_d, tau=tau, length=length, beam=beam,
                   tau_scale=tau_scale, title=title, waypoints=wp, notes=tuple(notes),
                   **thrusters)

    @staticmethod
    def _thrusters(columns: Mapping[str, Any], record: Any,
                   names: Sequence[str] | None, notes: list[str]) -> dict[str, Any]:
        k = 0
        while f"thrust_{k + 1}" in columns and f"angle_{k + 1}" in columns:
            k += 1
        if k == 0:
            return {}
        layout = getattr(record, "layout", None)
        if layout is None:
            notes.append(f"thruster arrows left out: the run has {k} thrusters but its "
                         "vessel's layout could not be read")
            return {}
        by_name = {t.name: t for t in layout.thrusters}
        if names is not None and len(names) == k and all(n in by_name for n in names):
            units = [by_name[n] for n in names]
        elif len(layout.thrusters) == k:
            units = list(layout.thrusters)
        else:
            notes.append(f"thruster arrows left out: the run has {k} thrusters, the vessel's "
                         f"layout {len(layout.thrusters)}")
            return {}
        from shiptrack.world.thrusters import (
            AzimuthThruster,
            MainPropeller,
            RudderPropeller,
            TunnelThruster,
        )

        kinds = {MainPropeller: "main", TunnelThruster: "tunnel", AzimuthThruster: "azimuth",
                 RudderPropeller: "rudder"}
        return {
            "thrust": np.column_stack([np.asarray(columns[f"thrust_{j + 1}"], float)
                                       for j in range(k)]),
            "angle": np.column_stack([np.asarray(columns[f"angle_{j + 1}"], float)
                                      for j in range(k)]),
            "thruster_xy": np.array([(u.l_x, u.l_y) for u in units], dtype=float),
            "thruster_kinds": tuple(kinds.get(type(u), "main") for u in units),
            "thrust_scale": np.array([u.shaft.kt_forward * u.shaft.n_max ** 2 for u in units],
                                     dtype=float),
        }


# --- drawing -----------------------------------------------------------------------------


def _extent(data: AnimationData) -> tuple[tuple[float, float], tuple[float, float]]:
    """Square plot limits (east, north) holding the track, the reference and the waypoints."""
    pts = [data.eta[:, [1, 0]], data.eta_d[:, [1, 0]]]
    if data.waypoints is not None:
        pts.append(data.waypoints[:, [1, 0]])
    p = np.concatenate(pts)
    p = p[np.all(np.isfinite(p), axis=1)]
    if not p.size:
        p = np.zeros((1, 2))
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) * 1.05 + 0.8 * data.length
    return (centre[0] - half, centre[0] + half), (centre[1] - half, centre[1] + half)


class Animator:
    """The artists of an animation in one Axes, and :meth:`update` to draw frame ``i``.

    Attributes (matplotlib artists, for tests and for styling): ``hull`` and
    ``ghost`` (``Polygon``), ``track`` (``Line2D``), ``tau_arrows`` (a
    ``Quiver`` of two arrows, surge then sway, in data units), ``yaw_arc``
    (``Arc``), ``thruster_arrows`` (a ``Quiver``, one arrow per thruster, or
    None), ``waypoint_marks`` (``Line2D`` or None), ``time_text`` and
    ``force_text`` (``Text``).
    """

    def __init__(self, data: AnimationData, ax: Axes, *, fps: float = DEFAULT_FPS,
                 speed: float = DEFAULT_SPEED) -> None:
        from matplotlib.patches import Arc, Polygon

        self.data, self.ax = data, ax
        self.fps, self.speed = _positive("fps", fps), _positive("speed", speed)
        self.times = frame_times(data.t[0], data.t[-1], self.fps, self.speed)
        self.samples = frame_samples(data.t, self.times)
        L = data.length
        ax.plot(data.eta_d[:, 1], data.eta_d[:, 0], "--", color="tab:orange", lw=0.8,
                alpha=0.5, zorder=1, label="reference path")
        self.waypoint_marks = None
        if data.waypoints is not None:
            (self.waypoint_marks,) = ax.plot(
                data.waypoints[:, 1], data.waypoints[:, 0], "D:", color="tab:green", ms=6,
                lw=1.0, zorder=1.5, label="waypoints")
        (self.track,) = ax.plot([], [], "-", color="k", lw=1.2, zorder=2, label="track")
        self.ghost = Polygon(hull_outline(data.eta_d[0], L, data.beam), closed=True,
                             fill=False, ec="tab:orange", ls="--", lw=1.2, zorder=4.5,
                             label="reference")
        self.hull = Polygon(hull_outline(data.eta[0], L, data.beam), closed=True,
                            fc="0.75", ec="k", lw=1.0, zorder=4, label="ship")
        ax.add_patch(self.ghost)
        ax.add_patch(self.hull)
        zeros = np.zeros(2)
        self.tau_arrows = ax.quiver(zeros, zeros, zeros, zeros, color=["tab:red", "tab:blue"],
                                    angles="xy", scale_units="xy", scale=1.0, width=0.006,
                                    zorder=6)
        self.yaw_arc = Arc((0.0, 0.0), 2 * ARC_RADIUS * L, 2 * ARC_RADIUS * L, theta1=0.0,
                           theta2=0.0, color="tab:purple", lw=2.0, zorder=6)
        ax.add_patch(self.yaw_arc)
        self.thruster_arrows = None
        if data.thrust is not None:
            kz = np.zeros(data.thrust.shape[1])
            self.thruster_arrows = ax.quiver(kz, kz, kz, kz, color="tab:cyan", angles="xy",
                                             scale_units="xy", scale=1.0, width=0.004,
                                             zorder=5)
        self.time_text = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top",
                                 fontsize=10, family="monospace")
        self.force_text = ax.text(0.02, 0.02, "", transform=ax.transAxes, va="bottom",
                                  fontsize=7, family="monospace")
        (xl, yl) = _extent(data)
        ax.set_xlim(*xl)
        ax.set_ylim(*yl)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("y, east (m)")
        ax.set_ylabel("x, north (m)")
        ax.grid(alpha=0.3)
        from shiptrack.sim.plotting import label

        ax.set_title(f"{label(data.title)}\n{self.speed:g}x real time", fontsize=9)
        self._legend()

    def _legend(self) -> None:
        from matplotlib.lines import Line2D

        handles, _ = self.ax.get_legend_handles_labels()
        arrows = [Line2D([], [], color="tab:red", lw=2, label="surge force"),
                  Line2D([], [], color="tab:blue", lw=2, label="sway force"),
                  Line2D([], [], color="tab:purple", lw=2, label="yaw moment")]
        if self.thruster_arrows is not None:
            arrows.append(Line2D([], [], color="tab:cyan", lw=2, label="thrusters"))
        self.ax.legend(handles=handles + arrows, loc="best", fontsize=7, framealpha=0.8)

    @property
    def n_frames(self) -> int:
        """Frames of the animation."""
        return len(self.times)

    def tau_vectors(self, k: int) -> tuple[Array, Array]:
        """Surge and sway arrows of sample ``k``: tails (2, 2) and vectors (2, 2), plot coords."""
        d = self.data
        a = ARROW_LENGTH * d.length
        body = np.array([[a * d.tau[k, 0] / d.tau_scale[0], 0.0],
                         [0.0, a * d.tau[k, 1] / d.tau_scale[1]]])
        co = body_to_plot(d.eta[k], np.zeros((1, 2)))
        tips = body_to_plot(d.eta[k], body)
        return np.repeat(co, 2, axis=0), tips - co

    def update(self, i: int) -> list:
        """Draw frame ``i`` (of :attr:`n_frames`); returns the artists it changed."""
        d = self.data
        k = int(self.samples[i])
        eta = d.eta[k]
        self.hull.set_xy(hull_outline(eta, d.length, d.beam))
        self.ghost.set_xy(hull_outline(d.eta_d[k], d.length, d.beam))
        self.track.set_data(d.eta[: k + 1, 1], d.eta[: k + 1, 0])
        tails, vectors = self.tau_vectors(k)
        self.tau_arrows.set_offsets(tails)
        self.tau_arrows.set_UVC(vectors[:, 0], vectors[:, 1])
        # yaw: an arc from the bow's direction on the map (90 deg - psi, counter-clockwise
        # from east), clockwise for a positive (bow-to-starboard) moment
        bow = 90.0 - math.degrees(eta[2])
        sweep = -ARC_SPAN * float(np.clip(d.tau[k, 2] / d.tau_scale[2], -2.0, 2.0))
        self.yaw_arc.set_center((eta[1], eta[0]))
        self.yaw_arc.theta1, self.yaw_arc.theta2 = min(bow, bow + sweep), max(bow, bow + sweep)
        changed = [self.hull, self.ghost, self.track, self.tau_arrows, self.yaw_arc,
                   self.time_text, self.force_text]
        if self.thruster_arrows is not None:
            tails, vectors = self.thruster_vectors(k)
            self.thruster_arrows.set_offsets(tails)
            self.thruster_arrows.set_UVC(vectors[:, 0], vectors[:, 1])
            changed.append(self.thruster_arrows)
        self.time_text.set_text(time_label(d.t[k]))
        self.force_text.set_text(_force_text(d.tau[k]))
        return changed

    def thruster_vectors(self, k: int) -> tuple[Array, Array]:
        """Each thruster's arrow at sample ``k``: tails (K, 2) and vectors (K, 2), plot coords."""
        d = self.data
        assert d.thrust is not None and d.thruster_xy is not None and d.thrust_scale is not None
        eta = d.eta[k]
        tails = body_to_plot(eta, d.thruster_xy)
        a = THRUSTER_ARROW * d.length
        ends = np.array([
            d.thruster_xy[j] + a * d.thrust[k, j] / d.thrust_scale[j]
            * thruster_direction(d.thruster_kinds[j], d.angle[k, j])
            for j in range(len(d.thruster_xy))])
        return tails, body_to_plot(eta, ends) - tails


def _force_text(tau: Array) -> str:
    from shiptrack.sim.plotting import engineering_prefix

    parts = []
    for name, value, unit in (("tau_u", tau[0], "N"), ("tau_v", tau[1], "N"),
                              ("tau_r", tau[2], "N m")):
        factor, prefix = engineering_prefix([value])
        parts.append(f"{name} {value / factor:7.2f} {prefix}{unit}")
    return "\n".join(parts)


class RunAnimation(FuncAnimation):
    """A run's animation: a ``matplotlib.animation.FuncAnimation`` of :func:`animate`.

    Attributes
    ----------
    animator : Animator
        Its artists; ``animator.update(i)`` draws frame ``i``.
    n_frames : int
    fps, speed : float
        Frames per second of video; seconds of run per second of video.
    duration : float
        Seconds of video, ``n_frames / fps``.

    A notebook shows it inline (``_repr_html_``: ``to_jshtml``, frames embedded
    as PNG, up to matplotlib's ``animation.embed_limit``, 20 MB by default);
    ``anim.write("run.gif")`` (or ``.mp4``) writes it (:func:`write`).
    """

    def __init__(self, animator: Animator) -> None:
        self.animator = animator
        self.fps, self.speed = animator.fps, animator.speed
        self.n_frames = animator.n_frames
        self.duration = self.n_frames / self.fps
        super().__init__(_figure_of(animator.ax), animator.update, frames=animator.n_frames,
                         interval=1000.0 / animator.fps, blit=False, repeat=True,
                         cache_frame_data=False)

    def _repr_html_(self) -> str:
        return self.to_jshtml(fps=self.fps)

    def write(self, path: str | os.PathLike[str], *, dpi: float = 100,
              progress: ProgressHook | None = None) -> Path:
        """Write it as GIF or MP4 (:func:`write`)."""
        return write(self, path, dpi=dpi, progress=progress)


def _figure_of(ax: Any):
    try:
        return ax.get_figure(root=True)
    except TypeError:
        return ax.get_figure()


def animate(result: Any, *, fps: float = DEFAULT_FPS, speed: float = DEFAULT_SPEED,
            ax: Axes | None = None, length: float | None = None, beam: float | None = None,
            waypoints: Any = None, figsize: tuple[float, float] = (6.4, 6.4)):
    """The animation of a run (``result.animate(...)`` calls this).

    Parameters
    ----------
    result : SimulationResult, SampledResult or AnimationData
        The run.
    fps : float, default 10
        Frames per second of the video.
    speed : float, default 10
        Seconds of run per second of video (a real-time factor): frame ``i``
        shows ``t_0 + i * speed / fps`` (:func:`frame_times`).
    ax : matplotlib Axes, optional
        Draw into these; by default a new bare figure (no pyplot window: a
        notebook shows the animation, not a still).
    length, beam : float, optional
        The hull's size (m) where the vessel has no ``[dimensions]``.
    waypoints : array_like, optional
        ``[x, y]`` rows to draw (default: the run's ``mission.waypoints``).
    figsize : (float, float)
        Inches, for a new figure (at the default 100 dpi, 640 x 640 pixels).

    Returns
    -------
    RunAnimation
        A ``FuncAnimation``: ``anim.write("run.mp4")``, ``anim.to_jshtml()``,
        ``anim.animator.update(i)`` to draw frame ``i``.

    Raises
    ------
    ValueError
        For ``fps`` or ``speed`` not a finite number > 0, or a hull of unknown size.
    """
    data = AnimationData.of(result, length=length, beam=beam, waypoints=waypoints)
    if ax is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize, dpi=100)
        FigureCanvasAgg(fig)
        fig.subplots_adjust(left=0.12, right=0.97, bottom=0.08, top=0.92)
        ax = fig.add_subplot()
    animator = Animator(data, ax, fps=fps, speed=speed)
    animator.update(0)
    return RunAnimation(animator)


def _imageio_ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError:
        raise MissingExtra(
            "writing MP4 needs the 'animation' extra (imageio-ffmpeg, which carries ffmpeg): "
            "pip install 'shiptrack[animation]'; or write a .gif, which needs only pillow"
        ) from None
    return imageio_ffmpeg


def render_frames(animator: Animator, *, dpi: float = 100) -> Iterator[Array]:
    """Each frame as an (h, w, 3) uint8 RGB array, drawn by Agg with blitting.

    The static part (axes, grid, labels, legend, reference path, waypoints) is
    drawn once; each frame restores it and draws only the moving artists (the
    hull, the ghost, the track, the arrows and the texts): one draw per frame
    instead of matplotlib's two full draws.  The figure's canvas, dpi and the
    artists' ``animated`` flags are restored afterwards.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = _figure_of(animator.ax)
    old_canvas, old_dpi = fig.canvas, fig.dpi
    moving = animator.update(0)
    flags = [a.get_animated() for a in moving]
    canvas = FigureCanvasAgg(fig)
    try:
        fig.set_dpi(dpi)
        for a in moving:
            a.set_animated(True)
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for i in range(animator.n_frames):
            canvas.restore_region(background)
            for a in sorted(animator.update(i), key=lambda a: a.get_zorder()):
                fig.draw_artist(a)  # in zorder, as a full draw would
            yield np.array(canvas.buffer_rgba())[:, :, :3]
    finally:
        for a, flag in zip(moving, flags):
            a.set_animated(flag)
        fig.set_dpi(old_dpi)
        fig.set_canvas(old_canvas)


def _write_gif(tmp: Path, frames: Iterator[Array], fps: float, step) -> None:
    from PIL import Image

    images = []
    for i, rgb in enumerate(frames):
        # fast octree: 8 ms a 640 x 640 frame here, median cut 48 ms
        images.append(Image.fromarray(rgb).quantize(colors=255, method=Image.Quantize.FASTOCTREE))
        step(i)
    images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                   duration=round(1000.0 / fps), loop=0, disposal=1)


def _write_mp4(tmp: Path, frames: Iterator[Array], fps: float, step) -> None:
    ffmpeg = _imageio_ffmpeg()
    writer = None
    try:
        for i, rgb in enumerate(frames):
            h, w = rgb.shape[:2]
            if h % 2 or w % 2:  # yuv420p needs an even size: pad with white
                rgb = np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)), constant_values=255)
            if writer is None:
                writer = ffmpeg.write_frames(
                    str(tmp), (rgb.shape[1], rgb.shape[0]), fps=fps, codec="libx264",
                    pix_fmt_in="rgb24", pix_fmt_out="yuv420p", macro_block_size=1,
                    ffmpeg_log_level="error", output_params=["-f", "mp4"])
                writer.send(None)  # start ffmpeg
            writer.send(np.ascontiguousarray(rgb))
            step(i)
    finally:
        if writer is not None:
            writer.close()


def write(anim: Any, path: str | os.PathLike[str], *, dpi: float = 100,
          progress: ProgressHook | None = None) -> Path:
    """Write an animation of :func:`animate` as GIF (pillow) or MP4 (ffmpeg), atomically.

    The format is the suffix of ``path`` (:data:`FORMATS`): GIF frames last
    ``round(1000 / fps)`` ms each (the format counts in hundredths of a second),
    MP4 is H.264 (yuv420p) at ``fps``.  Frames are drawn by
    :func:`render_frames`.  The file appears whole or not at all: frames go to
    a temporary name beside it, renamed when complete.  ``progress(done,
    total)`` is called after each frame.

    Parameters
    ----------
    anim : RunAnimation
        From :func:`animate` (or ``result.animate()``).
    path : str or path
        ``*.gif`` or ``*.mp4``.
    dpi : float, default 100
        Pixels per inch of the frames (the default figure is 6.4 in square).

    Raises
    ------
    ValueError
        For a suffix other than ``.gif`` or ``.mp4``, or a bad ``dpi``.
    MissingExtra
        For MP4 without imageio-ffmpeg (``pip install 'shiptrack[animation]'``).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"the output's suffix must be one of {sorted(FORMATS)} (GIF with "
                         f"pillow, MP4 with the animation extra), got {path.name!r}")
    dpi = _positive("dpi", dpi)
    if suffix == ".mp4":
        _imageio_ffmpeg()  # before any frame is drawn
    animator: Animator = anim.animator
    n = animator.n_frames

    def step(i: int) -> None:
        if progress is not None:
            progress(i + 1, n)

    def write_to(tmp: Path) -> None:
        frames = render_frames(animator, dpi=dpi)
        (_write_gif if suffix == ".gif" else _write_mp4)(tmp, frames, animator.fps, step)

    atomic_write(path, write_to, keep_suffix=True)
    return path
