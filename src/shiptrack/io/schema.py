"""The scenario file's keys: names, types, defaults, units and checks.

This table is the single source of truth for what a scenario TOML may hold.
:mod:`shiptrack.io.scenario` validates against it and ``docs/scenarios.md``
documents every key in it (a test checks that the two agree).
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from shiptrack.sim.options import (
    ATOL_RANGE,
    MAX_FORCED_STEPS,
    MAX_SAMPLES,
    RTOL_RANGE,
    T_FINAL_MAX,
    cap_text,
)
from shiptrack.world.disturbance import MAX_SEGMENTS

__all__ = ["Key", "KEYS", "ScenarioError", "did_you_mean", "param_key", "is_param_key",
           "PARAM_SECTIONS",
           "check_value", "show", "plain", "LIMITS",
           "limits_markdown", "MAX_FILE_BYTES", "MAX_DEPTH", "MAX_STRING", "MAX_NAME",
           "MAX_TICKS", "MAX_SENSOR_SAMPLES", "MAX_SEA_WORK", "MAX_INT"]

#: Largest scenario or vessel file, bytes (read with a bounded read).
MAX_FILE_BYTES = 1_000_000
#: Deepest nesting of ``[ ]`` and ``{ }`` in a TOML text (a 3x3 matrix needs 2).
MAX_DEPTH = 16
#: Longest string value, characters (``meta.name``: :data:`MAX_NAME`).
MAX_STRING = 4096
#: Longest ``meta.name``: a label for titles and messages, never a path.
MAX_NAME = 200
#: Largest integer value in magnitude (int64); bigger ones are refused, not rounded.
MAX_INT = 2**63 - 1
#: Most controller ticks of the sampled-data loop, ``t_final * controller.rate``
#: (each is one row of 37 doubles in the compiled loop's output).
MAX_TICKS = 1_000_000
#: Most samples of one sensor, ``t_final * rate`` (errors are drawn for all up front).
MAX_SENSOR_SAMPLES = 1_000_000
#: Most sea-state component evaluations, (wave + gust components) x (ticks + sensor
#: samples), a lower bound of the integrator's right-hand-side calls.
MAX_SEA_WORK = 500_000_000
#: Fewest and most waypoints of ``mission.waypoints``.
MIN_WAYPOINTS = 2
MAX_WAYPOINTS = 1000
#: Most rows of a mission's reference table (one per 0.1 s of the longer of the run and
#: the mission; :data:`shiptrack.world.mission.TABLE_DT`).
MAX_TABLE_ROWS = 200_001
#: Components of the sea state the scenario layer builds (Waves and Wind defaults).
WAVE_COMPONENTS = 100
GUST_COMPONENTS = 200

#: Plausibility bounds: past them the 3-DOF model of a surface ship stops meaning
#: anything, and a run would only overflow or grind.  Generous on purpose: a 1 m model
#: ship and a supertanker are both well inside.
PLAUSIBLE_POSITION = 1e7        # m, |x|, |y| of a pose (a local NED frame)
PLAUSIBLE_HEADING = 1e3         # rad, |psi| of a pose (about 160 turns)
PLAUSIBLE_SPEED = 100.0         # m/s, |u|, |v| (and the sampled loop's speed bound)
PLAUSIBLE_YAW_RATE = 10.0       # rad/s, |r|
PLAUSIBLE_OMEGA = 100.0         # rad/s, a reference sinusoid's angular frequency
PLAUSIBLE_INERTIA = (1e-3, 1e15)  # kg, kg m^2: eigenvalues of M
PLAUSIBLE_DAMPING = 1e15        # kg/s, kg m^2/s: |entries| of D
PLAUSIBLE_DAMPING_RATE = 1e3    # 1/s: largest damping rate, eigenvalue of M^-1 D
PLAUSIBLE_ACCELERATION = 1e3    # m/s^2 (rad/s^2): a force bound divided by its inertia
PLAUSIBLE_GAIN = 1e15           # 1/s, |controller.k2| (eq 18's printed example needs 1e13)

#: ``(what, quantity, bound, keys)`` of every plausibility bound, in the docs' order.
PLAUSIBILITY: tuple[tuple[str, str, str, str], ...] = (
    ("pose", "`abs(x)`, `abs(y)`; `abs(psi)`",
     f"{PLAUSIBLE_POSITION:g} m; {PLAUSIBLE_HEADING:g} rad",
     "`initial.eta`, `reference.amplitude`, `reference.offset`, `reference.start`, "
     "`mission.waypoints`"),
    ("velocity", "`abs(u)`, `abs(v)`; `abs(r)`",
     f"{PLAUSIBLE_SPEED:g} m/s; {PLAUSIBLE_YAW_RATE:g} rad/s",
     "`initial.nu` (and `hypot(u, v)` below the sampled loop's speed bound), "
     "`reference.velocity`, `reference.amplitude * omega`"),
    ("reference frequency", "`reference.omega`", f"{PLAUSIBLE_OMEGA:g} rad/s",
     "`reference.omega`"),
    ("inertia", "eigenvalues of `M` (kg, kg m^2)",
     f"[{PLAUSIBLE_INERTIA[0]:g}, {PLAUSIBLE_INERTIA[1]:g}]", "`vessel.m`, `vessel.file`"),
    ("damping", "`abs(D)` entries (kg/s, kg m^2/s)", f"{PLAUSIBLE_DAMPING:g}",
     "`vessel.d`, `vessel.file`"),
    ("damping rate", "largest real part of the eigenvalues of `M^-1 D` (plant's, with "
     "model error)", f"{PLAUSIBLE_DAMPING_RATE:g} 1/s",
     "`vessel.d` (or `vessel.m`, `vessel.file`), `model_error.d_scale`"),
    ("gain", "`abs(controller.k2)`", f"{PLAUSIBLE_GAIN:g} 1/s", "`controller.k2`"),
    ("disturbance", "`disturbance.magnitude` over the inertia of its axis",
     f"{PLAUSIBLE_ACCELERATION:g} m/s^2 (rad/s^2)", "`disturbance.magnitude`"),
)

#: ``(what, estimate, cap, keys)`` of every documented limit, in the docs' order.
LIMITS: tuple[tuple[str, str, float, str], ...] = (
    ("file size", "bytes of a scenario or vessel file", MAX_FILE_BYTES, "the file"),
    ("nesting", "depth of `[ ]` and `{ }` in a TOML text or `--set` value", MAX_DEPTH,
     "the file, or the `--set` key"),
    ("string length", "characters of any string value", MAX_STRING, "every string key"),
    ("name length", "characters of `meta.name` (a label, never a path)", MAX_NAME,
     "`meta.name`"),
    ("integers", "magnitude of an integer value (int64)", MAX_INT, "every number key"),
    ("output samples", "`simulation.t_final / simulation.output_dt`", MAX_SAMPLES,
     "`simulation.output_dt`"),
    ("forced steps", "`simulation.t_final / simulation.max_step`", MAX_FORCED_STEPS,
     "`simulation.max_step`"),
    ("disturbance segments", "`simulation.t_final / disturbance.hold` (when the force is on)",
     MAX_SEGMENTS, "`disturbance.hold`"),
    ("controller ticks", "`simulation.t_final * controller.rate` (sampled loop)", MAX_TICKS,
     "`controller.rate`"),
    ("sensor samples", "`simulation.t_final * gnss.rate`, and the same for `compass` "
     "(and `gyro` when `gyro.enabled`)",
     MAX_SENSOR_SAMPLES, "`gnss.rate`, `compass.rate`, `gyro.rate`"),
    ("mission table", "rows of a mission's reference table, max(simulation.t_final, the "
     "mission's duration) / 0.1 s", MAX_TABLE_ROWS,
     "`simulation.t_final`, `mission.hold`, `mission.speed`, `mission.accel`"),
    ("sea-state work", f"(wave components ({WAVE_COMPONENTS}) when `waves.hs > 0` + gust "
     f"components ({GUST_COMPONENTS}) when wind gusts are on) x (ticks + GNSS, compass "
     "and gyro samples)", MAX_SEA_WORK, "`waves.hs` or `wind.gusts`"),
)


def limits_markdown() -> str:
    """The limits table of ``docs/scenarios.md`` (kept in sync by a test)."""
    lines = ["| limit | what is counted | cap | error names |", "|---|---|---|---|"]
    for what, counted, cap, keys in LIMITS:
        text = "2^63 - 1" if cap == MAX_INT else (
            f"{cap:,}" if cap < 1e5 else cap_text(cap))
        lines.append(f"| {what} | {counted} | {text} | {keys} |")
    lines += ["", "Plausibility bounds (a value past one is exit 2 naming the key):", "",
              "| bound | quantity | at most | error names |", "|---|---|---|---|"]
    lines += [f"| {what} | {quantity} | {bound} | {keys} |"
              for what, quantity, bound, keys in PLAUSIBILITY]
    return "\n".join(lines) + "\n"


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 3, 80, 80, 40
_REPR.maxlist = _REPR.maxtuple = 6


def show(value: Any) -> str:
    """A short ``repr`` of user input for messages: bounded in length and depth."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape}"
    return _REPR.repr(value)


def plain(value: Any, depth: int = 0) -> Any:
    """``value`` with numpy scalars as Python ones and tuples and arrays as lists.

    Only as deep as a scenario value goes (a 3x3 matrix): anything deeper, or an
    array of more than 9 numbers, is returned as it is, for :func:`check_value` to refuse.
    """
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        if value.ndim > 2 or value.size > 9:
            return value
        return plain(value.tolist(), depth)
    if isinstance(value, (list, tuple)) and depth < 2 and len(value) <= 9:
        return [plain(v, depth + 1) for v in value]
    return value


def _one_line(text: str) -> str:
    """``text`` with control characters escaped (a user's key may hold a newline)."""
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in str(text))


class ScenarioError(ValueError):
    """Bad scenario input.  ``str(err)`` is one line naming the key or file.

    Control characters in the key or the message (text a user typed) are escaped,
    so the line stays one line.
    """

    def __init__(self, where: str, problem: str) -> None:
        self.where = where
        self.problem = problem
        super().__init__(f"{_one_line(where)}: {_one_line(problem)}")


@dataclass(frozen=True)
class Key:
    """One scenario key.

    ``kind`` is one of ``float``, ``int``, ``str``, ``vec3`` (3 numbers),
    ``vec3s`` (a number or 3 numbers), ``mat3`` (3 numbers or a 3x3 nested list),
    ``bool``.  ``low`` and ``high`` bound every number; ``strict`` makes ``low``
    exclusive; ``allow_inf`` admits ``inf`` (e.g. "no actuator limit").
    ``abs_max`` bounds ``|value|`` where the model stops meaning anything (a
    plausibility bound, documented in Limits): one number, or one per component
    of a 3-vector (their units differ, e.g. m/s and rad/s).
    ``sampled`` marks keys that only the sampled-data loop uses.
    """

    name: str
    kind: str
    default: Any
    unit: str
    doc: str
    low: float | None = None
    high: float | None = None
    strict: bool = False
    choices: tuple[str, ...] | None = None
    allow_inf: bool = False
    sampled: bool = False
    max_len: int = MAX_STRING
    abs_max: float | tuple[float, float, float] | None = None

    def valid(self) -> str:
        """A phrase saying what values are valid, for error messages."""
        if self.choices:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        what = {
            "float": "a number",
            "int": "an integer",
            "str": f"a string of at most {self.max_len} characters",
            "vec3": "a list of 3 numbers",
            "vec3s": "a number or a list of 3 numbers",
            "mat3": "a list of 3 numbers or a 3x3 nested list",
            "bool": "true or false",
            "points": f"a list of {MIN_WAYPOINTS} to {MAX_WAYPOINTS} points [x, y] or [x, y, psi]",
        }[self.kind]
        if self.low is not None:
            what += f" {'>' if self.strict else '>='} {self.low:g}"
        if self.high is not None:
            what += f" and <= {self.high:g}"
        if self.abs_max is not None:
            bound = self.abs_max
            what += (f" of magnitude <= {bound:g}" if isinstance(bound, (int, float)) else
                     " of magnitude <= [" + ", ".join(f"{b:g}" for b in bound) + "]")
        if self.kind not in ("str", "bool"):
            what += " (inf allowed)" if self.allow_inf else " (finite)"
        if self.kind == "points":
            what += f" of magnitude <= {PLAUSIBLE_POSITION:g} m (psi <= {PLAUSIBLE_HEADING:g} rad)"
        return what + (f", in {self.unit}" if self.unit else "")


def _k(name, kind, default, unit, doc, **kw) -> Key:
    return Key(name, kind, default, unit, doc, **kw)


_POSE = (PLAUSIBLE_POSITION, PLAUSIBLE_POSITION, PLAUSIBLE_HEADING)
_VELOCITY = (PLAUSIBLE_SPEED, PLAUSIBLE_SPEED, PLAUSIBLE_YAW_RATE)


REFERENCE_TYPES = ("paper", "sinusoid", "line")
#: The kinds of ``mission.type`` (docs/missions.md).
MISSION_TYPES = ("path", "setpoints")
#: The ``mission.*`` keys each kind reads (every kind reads type, waypoints, arrival_*).
MISSION_KEYS = {
    "path": {"speed", "accel", "lateral_accel", "turn_radius", "heading"},
    "setpoints": {"hold", "bandwidth", "damping", "speed", "accel", "yaw_rate", "yaw_accel"},
}
CONTROLLER_TYPES = ("atan", "pd", "backstepping", "pid", "nmpc", "los")
#: The LOS guidance laws of controller.type = "los" (docs/missions.md).
GUIDANCE_LAWS = ("los", "ilos", "alos")
#: The fully actuated laws of controller.type: they need a sway force, refused on a vessel
#: declared underactuated (vessel.underactuated).
FULLY_ACTUATED_TYPES = ("atan", "pd", "backstepping", "pid", "nmpc")
#: QP solvers of controller.type = "nmpc" (bundled with CasADi).
NMPC_QP_SOLVERS = ("hpipm", "qrqp")
OBSERVER_TYPES = ("none", "passive", "ekf", "high-gain")
#: The words of ``controller.tuning`` (and of ``shiptrack compare --tuning``).
TUNING_CHOICES = ("scenario", "bandwidth", "tuned")
VESSEL_NAMES = (
    "monohull-32m", "monohull-32m-ocr", "cybership2", "pettersen-nijmeijer-model-ship",
    "supply-vessel", "supply-vessel-dp", "supply-vessel-azimuth",
    "osv", "cybership2-layout", "otter",
)


def _s(name, kind, default, unit, doc, **kw) -> Key:
    """A key of the sampled-data loop only (issue 3: sensors, actuators, sea)."""
    return Key(name, kind, default, unit, doc, sampled=True, **kw)


_SENSOR_KEYS = [
    key
    for sensor, unit, what in (
        ("gnss", "m", "GNSS position"), ("compass", "rad", "Compass heading")
    )
    for key in (
        _s(f"{sensor}.rate", "float", 10.0, "Hz", f"{what} sample rate.", low=0.0, strict=True,
           high=1e4),
        _s(f"{sensor}.latency", "float", 0.0, "s", f"{what} delay.", low=0.0, high=60.0),
        _s(f"{sensor}.noise_std", "float", 0.0, unit, f"{what} white-noise std.", low=0.0),
        _s(f"{sensor}.bias", "float", 0.0, unit, f"{what} constant bias."),
        _s(f"{sensor}.random_walk", "float", 0.0, f"{unit}/sqrt(s)",
           f"{what} bias random-walk intensity.", low=0.0),
        _s(f"{sensor}.dropout", "float", 0.0, "", f"{what} probability of a missing sample.",
           low=0.0, high=0.99),
        _s(f"{sensor}.seed", "int", 0, "", f"{what} noise and dropout seed.", low=0),
    )
]

#: The yaw-rate gyro (``YawRateGyro``, body-frame ``r``): absent unless ``gyro.enabled``
#: (an absent GNSS or compass would be ideal; an absent gyro is none, so it needs a switch).
_GYRO_KEYS = [
    _s("gyro.enabled", "bool", False, "",
       "Fit a yaw-rate gyro (body-frame r, rad/s): recorded as `r_meas`, exported as the "
       "Imu angular velocity and NMEA ROT. false (default): no gyro, the other `gyro.*` "
       "keys are unused. Neither the atan law nor the observers read it."),
    _s("gyro.rate", "float", 10.0, "Hz", "Gyro sample rate.", low=0.0, strict=True,
       high=1e4),
    _s("gyro.latency", "float", 0.0, "s", "Gyro delay.", low=0.0, high=60.0),
    _s("gyro.noise_std", "float", 0.0, "rad/s", "Gyro white-noise std.", low=0.0),
    _s("gyro.bias", "float", 0.0, "rad/s", "Gyro constant bias."),
    _s("gyro.random_walk", "float", 0.0, "rad/s/sqrt(s)",
       "Gyro bias random-walk intensity.", low=0.0),
    _s("gyro.dropout", "float", 0.0, "", "Gyro probability of a missing sample.",
       low=0.0, high=0.99),
    _s("gyro.seed", "int", 0, "", "Gyro noise and dropout seed.", low=0),
]

KEYS: dict[str, Key] = {
    k.name: k
    for k in [
        _k("meta.name", "str", "", "",
           "Scenario name, a label for titles and messages (never a path: the output "
           "folder is named after the file).", max_len=MAX_NAME),
        _k("meta.description", "str", "", "", "One-line description."),
        _k("vessel.preset", "str", "monohull-32m", "",
           "Vessel from the library (src/shiptrack/vessels/); `m` and `d`, when given, "
           "replace its inertia and damping.", choices=VESSEL_NAMES),
        _k("vessel.file", "str", "", "",
           "Path of your own vessel file, in the library's format (see Vessel files "
           "below), instead of a preset; a relative path resolves against the scenario "
           "file's folder (from --set or a table: the working directory). \"\": none."),
        _k("vessel.m", "mat3", None, "kg, kg, kg m^2",
           "Inertia incl. added mass: [m11, m22, m33] or a symmetric 3x3 matrix.",
           low=0.0, strict=True),
        _k("vessel.d", "mat3", None, "kg/s, kg/s, kg m^2/s",
           "Linear damping: [d11, d22, d33] or a 3x3 matrix.", low=0.0, strict=True),
        _k("reference.type", "str", "paper", "",
           '"paper": [10 sin 0.3t, 10 cos 0.3t, 0.5 sin 0.3t]; "sinusoid": '
           "offset + amplitude sin(omega t + phase) per axis; "
           '"line": start + velocity t.', choices=REFERENCE_TYPES),
        _k("reference.amplitude", "vec3s", 0.0, "m, m, rad", "Sinusoid amplitude.",
           abs_max=_POSE),
        _k("reference.omega", "vec3s", 0.0, "rad/s", "Sinusoid angular frequency.",
           abs_max=PLAUSIBLE_OMEGA),
        _k("reference.phase", "vec3s", 0.0, "rad", "Sinusoid phase."),
        _k("reference.offset", "vec3s", 0.0, "m, m, rad", "Sinusoid offset.", abs_max=_POSE),
        _k("reference.start", "vec3", [0.0, 0.0, 0.0], "m, m, rad", "Line pose at t = 0.",
           abs_max=_POSE),
        _k("reference.velocity", "vec3", [0.0, 0.0, 0.0], "m/s, m/s, rad/s",
           "Line velocity, earth frame.", abs_max=_VELOCITY),
        _k("mission.type", "str", "path", "",
           'A mission replaces [reference] (docs/missions.md): "path": a smooth path through '
           "the waypoints (straight legs, curvature-bump turns) flown at a speed profile, "
           'heading along the path; "setpoints": DP set-points (x, y, psi) each held for '
           "mission.hold, smoothed by a third-order reference model.", choices=MISSION_TYPES),
        _k("mission.waypoints", "points", [], "m, m, rad",
           "Waypoints [x, y] (path) or set-points [x, y, psi] (setpoints; a missing psi keeps "
           "the previous one, the first 0). Any mission key makes the mission the reference.",
           abs_max=_POSE),
        _k("mission.speed", "float", 2.0, "m/s",
           "path: cruise speed; setpoints: velocity limit of the reference model in x and y.",
           low=0.0, strict=True, high=PLAUSIBLE_SPEED),
        _k("mission.accel", "float", 0.05, "m/s^2",
           "path: longitudinal acceleration limit; setpoints: acceleration limit in x and y.",
           low=0.0, strict=True, high=PLAUSIBLE_ACCELERATION),
        _k("mission.lateral_accel", "float", 0.1, "m/s^2",
           "path: lateral acceleration limit U^2 kappa; the turns are flown at "
           "min(speed, sqrt(lateral_accel turn_radius)).", low=0.0, strict=True,
           high=PLAUSIBLE_ACCELERATION),
        _k("mission.turn_radius", "float", 50.0, "m",
           "path: smallest radius of curvature of a turn (at its middle); a turn through "
           "delta needs about delta turn_radius of each leg (docs/missions.md).",
           low=0.0, strict=True, high=PLAUSIBLE_POSITION),
        _k("mission.heading", "str", "path", "",
           'path: "path": the heading follows the path; "waypoints": blended smoothly from '
           "each waypoint's psi to the next's over the leg (waypoints [x, y, psi]; a missing "
           "psi keeps the previous one, the first the first leg's direction).",
           choices=("path", "waypoints")),
        _k("mission.hold", "float", 120.0, "s",
           "setpoints: time each set-point is commanded before the next.", low=0.0,
           strict=True, high=T_FINAL_MAX),
        _k("mission.bandwidth", "float", 0.1, "rad/s",
           "setpoints: natural frequency w of the reference model.", low=0.0, strict=True,
           high=10.0),
        _k("mission.damping", "float", 1.0, "",
           "setpoints: damping ratio zeta of the reference model.", low=0.3, high=3.0),
        _k("mission.yaw_rate", "float", 0.05, "rad/s",
           "setpoints: yaw-rate limit of the reference model.", low=0.0, strict=True,
           high=PLAUSIBLE_YAW_RATE),
        _k("mission.yaw_accel", "float", 0.005, "rad/s^2",
           "setpoints: yaw-acceleration limit of the reference model.", low=0.0, strict=True,
           high=PLAUSIBLE_ACCELERATION),
        _k("mission.arrival_radius", "float", 1.0, "m",
           "Band of the mission metrics: a set-point (or the last waypoint) is reached when "
           "the position error is within it.", low=0.0, strict=True),
        _k("mission.arrival_heading", "float", 0.0349066, "rad",
           "Heading band of the mission metrics (2 degrees).", low=0.0, strict=True),
        _k("controller.k2", "float", -3e6, "1/s (scalar gain of eq 17)",
           "Gain, k = C_f^-1 k2. Must be < 0 to converge; >= 0 is accepted to "
           "show the paper's sign erratum.", abs_max=PLAUSIBLE_GAIN),
        _k("controller.feedback", "str", "output", "",
           '"output": filter (24)-(25), position and heading only; '
           '"full-state": filter (12) with the true velocity.',
           choices=("output", "full-state")),
        _k("controller.type", "str", "atan", "",
           '"atan": the paper\'s law (controller.k2, controller.feedback); full-state '
           'baselines (docs/baselines.md): "pd" (PD with computed-torque feed-forward), '
           '"pid" (with integral action), "backstepping" (Fossen 2011, sec. 13.3), "nmpc" '
           '(nonlinear MPC, the nmpc.* keys; sampled loop only, needs the mpc extra). A '
           'baseline gets the true state, or with observer.type the estimate. Or the name '
           'of an installed plugin controller (shiptrack controllers; sampled loop only), '
           'its parameters in [controller.params] (docs/plugins.md). "los": LOS path '
           'following of the [mission] waypoints (the [guidance] keys; sampled loop only; '
           'commands no sway force, the one law for an underactuated vessel: '
           'docs/missions.md).',
           choices=CONTROLLER_TYPES),
        _k("controller.tuning", "str", "scenario", "",
           '"scenario": the atan law uses controller.k2 and a baseline controller.bandwidth '
           '(0: the rule); "bandwidth": the atan law\'s k2 too comes from controller.bandwidth '
           'by the rule of docs/baselines.md; "tuned": the gains `shiptrack tune` stored for '
           "this built-in scenario and controller replace controller.k2, controller.bandwidth, "
           "controller.damping, observer.bandwidth and the nmpc weights (docs/tuning.md).",
           choices=TUNING_CHOICES),
        _k("controller.bandwidth", "vec3s", 0.0, "rad/s",
           "Closed-loop bandwidth per axis the gains are tuned to; 0 on an axis: the "
           "rule's default there (the law's force budget, the thrusters' rate limit and lag, "
           "the sample rate: docs/baselines.md).", low=0.0, high=100.0),
        _k("controller.damping", "float", 1.0, "",
           "Damping ratio of the tuned closed-loop poles.", low=0.3, high=1.2),
        _k("observer.type", "str", "none", "",
           '"none": a baseline gets the true state; sampled loop only: "passive" (Fossen '
           'and Strand 1999), "ekf" (extended Kalman filter), "high-gain" (dirty '
           "derivative), fed by GNSS and compass. Not with controller.type = \"atan\" "
           "(output feedback already). Or the name of an installed plugin observer, its "
           "parameters in [observer.params] (docs/plugins.md).", choices=OBSERVER_TYPES),
        _k("initial.eta", "vec3", [5.0, 5.0, 0.5], "m, m, rad", "Initial pose [x, y, psi].",
           abs_max=_POSE),
        _k("initial.nu", "vec3", [0.0, 0.0, 0.0], "m/s, m/s, rad/s",
           "Initial body velocity [u, v, r].", abs_max=_VELOCITY),
        _k("disturbance.magnitude", "vec3s", 0.0, "N, N, N m",
           "Bound of the uniform random body-frame force per axis; 0 means none.",
           low=0.0),
        _k("disturbance.hold", "float", 0.1, "s", "Hold time of each random draw.",
           low=0.0, strict=True),
        _k("disturbance.seed", "int", 0, "", "Seed of the disturbance stream.", low=0),
        _k("simulation.t_final", "float", 60.0, "s", "End time.", low=0.0, strict=True,
           high=T_FINAL_MAX),
        _k("simulation.rtol", "float", 1e-8, "", "Relative tolerance.",
           low=RTOL_RANGE[0], high=RTOL_RANGE[1]),
        _k("simulation.atol", "float", 1e-10, "", "Absolute tolerance.",
           low=ATOL_RANGE[0], high=ATOL_RANGE[1]),
        _k("simulation.output_dt", "float", 0.01, "s",
           "Spacing of output samples; the output always holds 0 and t_final.",
           low=0.0, strict=True),
        _k("simulation.method", "str", "BDF", "",
           "solve_ivp method of the reference engine.",
           choices=("LSODA", "BDF", "Radau", "RK45", "DOP853")),
        _k("simulation.filter_form", "str", "auto", "",
           'Filter realisation: "xi" (literal eq 25), "theta" (well-conditioned '
           'theta = Atan f), or "auto" (xi for output feedback with |k2| <= 100).',
           choices=("auto", "theta", "xi")),
        _k("simulation.engine", "str", "auto", "",
           '"reference": the readable engine (scipy; for the sampled loop, any blocks); "fast": '
           "the compiled engine (numba: Radau IIA for the continuous loop, an explicit "
           "Runge-Kutta pair for the sampled loop; compiling takes 15-80 s once, "
           'docs/performance.md); "auto": fast whenever it covers the scenario (compiled in '
           "the foreground on first use), else reference: the scenario alone decides. "
           "Continuous loop: the method and the xi filter form are reference options (auto "
           'runs the reference for a method other than BDF or filter_form = "xi"; "fast" '
           "rejects them). Sampled loop: fast takes method DOP853 (default), RK45 or RK23. "
           "The summary records which engine ran.",
           choices=("reference", "fast", "auto")),
        _k("simulation.divergence_bound", "float", 1e4, "m",
           "End the run as diverged past this position error.", low=0.0, strict=True),
        _k("simulation.max_step", "float", math.inf, "s",
           "Largest integrator step (inf: none).", low=0.0, strict=True, allow_inf=True),
        _k("simulation.loop", "str", "continuous", "",
           '"continuous": the paper\'s continuous-time loop; "sampled": a computer at '
           "controller.rate with sensors, actuators, sea state and model error.",
           choices=("continuous", "sampled")),
        _s("controller.rate", "float", 10.0, "Hz", "Sample and command-hold rate.",
           low=0.0, strict=True, high=1e4),
        _s("controller.gain_form", "str", "implicit", "",
           'High-gain term of the held command: "implicit" (backward-Euler emulation, '
           'stable at any k2) or "explicit" (the literal law (16)).',
           choices=("implicit", "explicit")),
        _s("controller.dropout_policy", "str", "predict", "",
           'Missing sample: "predict" with the virtual velocity alpha, or "hold" the last.',
           choices=("predict", "hold")),
        _s("controller.singular_policy", "str", "clip", "",
           'When |theta_i| reaches pi/2 - singular_margin: "clip" (project and count) or '
           '"stop" (end as filter_singular).', choices=("clip", "stop")),
        _s("controller.singular_margin", "float", 1e-3, "rad",
           "Distance kept from the filter singularity.", low=0.0, strict=True, high=0.5),
        _s("guidance.law", "str", "alos", "",
           'LOS guidance law of controller.type = "los": "los" (plain, no crab-angle '
           'compensation), "ilos" (integral LOS), "alos" (adaptive LOS, Fossen 2023).',
           choices=GUIDANCE_LAWS),
        _s("guidance.lookahead", "float", 10.0, "m", "Lookahead distance Delta.",
           low=0.0, strict=True, high=PLAUSIBLE_POSITION),
        _s("guidance.kappa", "float", 0.1, "", "ILOS integral gain kappa.",
           low=0.0, strict=True, high=1e3),
        _s("guidance.gamma", "float", 0.0006, "1/(m s)", "ALOS adaptation gain gamma.",
           low=0.0, strict=True, high=1e3),
        _s("guidance.radius", "float", 10.0, "m",
           "Switching radius: the next leg starts when the along-track distance left on "
           "the leg is below it.", low=0.0, strict=True, high=PLAUSIBLE_POSITION),
        _s("guidance.heading_bandwidth", "float", 0.3, "rad/s",
           "Natural frequency of the heading autopilot (pole placement on M33, D33).",
           low=0.0, strict=True, high=100.0),
        _s("guidance.speed_bandwidth", "float", 0.2, "rad/s",
           "Bandwidth of the surge speed loop (pole placement on M11, D11).",
           low=0.0, strict=True, high=100.0),
        _s("guidance.filter_gain", "float", 0.5, "1/s",
           "Gain K_f of the heading-command filter that smooths the step at each switch.",
           low=0.0, strict=True, high=100.0),
        _s("guidance.anti_windup", "bool", True, "",
           "Saturate the LOS command to the thrusters' surge-yaw budget (yaw first) and "
           "integrate the heading and surge integrals conditionally (no windup in "
           "saturation); false: unlimited command and integrals (docs/missions.md)."),
        _s("guidance.max_crab", "float", 0.7853981633974483, "rad",
           "Largest crab angle the ILOS integral compensates: abs(y_int) <= lookahead "
           "tan(max_crab) / kappa (below pi/2).", low=0.0, strict=True, high=1.57),
        _s("nmpc.horizon", "int", 40, "periods",
           'Prediction horizon N of controller.type = "nmpc", in controller periods.',
           low=2, high=400),
        _s("nmpc.error_scale", "vec3s", [1.0, 1.0, 0.1], "m, m, rad",
           "Acceptable pose error (Bryson's rule: the cost divides the error by it).",
           low=0.0, strict=True),
        _s("nmpc.velocity_scale", "vec3s", [1.0, 1.0, 0.1], "m/s, m/s, rad/s",
           "Acceptable earth-frame velocity error (Bryson's rule).", low=0.0, strict=True),
        _s("nmpc.force_scale", "vec3s", 0.0, "N, N, N m",
           "Acceptable force deviation from the reference feed-forward; 0 on an axis: "
           "actuators.limit there, or m_ii nmpc.error_scale (1 rad/s)^2 where unlimited.",
           low=0.0),
        _s("nmpc.terminal_weight", "float", 10.0, "",
           "Weight of the terminal cost, in stages.", low=0.0, strict=True, high=1e6),
        _s("nmpc.max_iterations", "int", 20, "",
           "SQP iterations per tick (an iteration count, never a time limit).",
           low=1, high=1000),
        _s("nmpc.qp_solver", "str", "hpipm", "",
           "QP solver of each SQP iteration (both bundled with CasADi).",
           choices=NMPC_QP_SOLVERS),
        _s("observer.bandwidth", "vec3s", 0.0, "rad/s",
           "Observer bandwidth per axis; 0 on an axis: the noise rule there (the steady-state "
           "Kalman filter of a double integrator: sqrt(a / sigma) for the GNSS or compass noise "
           "std sigma and a tenth of the thrusters' authority a, between 1 and 5 times "
           "controller.bandwidth; 5 times it with noise-free sensors).",
           low=0.0, high=1000.0),
        _s("controller.bias_feedforward", "bool", False, "",
           'Add the observer\'s bias estimate, tau = law - R(psi_hat)^T b_hat (Loria, Fossen '
           'and Panteley 2000): for controller.type = "pd" or "backstepping" fed by '
           'observer.type = "passive" or "ekf" (docs/missions.md, dp-box).'),
        _s("observer.wave_filter", "bool", None, "",
           'Wave filter of observer.type = "passive", tuned to 2 pi / waves.tp; unset: on '
           "for the passive observer when waves.hs > 0, off otherwise."),
        *[_s(f"observer.{gain}", "vec3s", 0.0, unit,
             f'Gain {gain.upper()} of observer.type = "passive" per axis ({what}); 0 on an '
             "axis: the bandwidth rule's. Refused where the gains break Fossen and Strand's "
             "conditions or strict positive realness (docs/baselines.md).", low=0.0)
          for gain, unit, what in (
              ("k2", "1/s", "position innovation; the cut-off omega_c with the wave filter"),
              ("k3", "N/(m s), N/(m s), N m/(rad s)", "bias"),
              ("k4", "N/m, N/m, N m/rad", "velocity"))],
        *_SENSOR_KEYS,
        *_GYRO_KEYS,
        _s("actuators.limit", "vec3s", math.inf, "N, N, N m",
           "Saturation per axis (inf: none).", low=0.0, strict=True, allow_inf=True),
        _s("actuators.rate_limit", "vec3s", math.inf, "N/s, N/s, N m/s",
           "Rate limit per axis (inf: none).", low=0.0, strict=True, allow_inf=True),
        _s("actuators.time_constant", "vec3s", 0.0, "s",
           "First-order thruster lag per axis (0: none).", low=0.0, high=1e3),
        _s("allocation.type", "str", "qp", "",
           'Thrust allocation of a vessel with a [[thrusters]] layout (docs/thrusters.md): '
           '"qp" (constrained QP per tick, DAQP: thrust limits and rates, azimuth slew, a '
           'slack on the demand) or "pinv" (weighted pseudo-inverse at fixed angles, '
           "clipped). Refused for a vessel without a layout.", choices=("qp", "pinv")),
        _s("allocation.slack_weight", "float", 1e8, "",
           'Weight w_s of the budget-scaled slack on the demand, allocation.type = "qp" '
           "(larger: the demand met more closely; the residual is about 1/w_s of the budget).",
           low=0.0, strict=True, high=1e12),
        _s("allocation.change_weight", "float", 0.0, "",
           'Weight w_c on the change of the normalised thrusts from the last tick, '
           'allocation.type = "qp" (0: none; a feasible demand is then met).',
           low=0.0, high=1e6),
        _s("allocation.angle_weight", "float", 1e-3, "",
           'Weight w_a on the azimuth angle changes over their largest tick value, '
           'allocation.type = "qp".', low=0.0, high=1e6),
        _s("allocation.rudder_weight", "float", 1.0, "",
           "Weight on each rudder's angle change over its largest tick value, "
           'allocation.type = "qp" (damps the linearised rudder steps, docs/thrusters.md; '
           "> 0: astern a rudder's angle has no effect, and 0 leaves its angle undetermined).",
           low=0.0, strict=True, high=1e6),
        _s("allocation.thrust_weight", "float", 1.0, "",
           'Weight w_i of every normalised thrust f_i / f_max,i, allocation.type = "qp" (one '
           "value for all thrusters).", low=0.0, strict=True, high=1e6),
        _s("allocation.cost", "str", "auto", "",
           'Thrust cost of allocation.type = "qp" (docs/thrusters.md): "power" (each '
           "thruster's shaft power c_i abs(f_i)^1.5, as a quadratic matched to it at the last "
           'command; needs kq_forward on every thruster), "thrust" (w_i (f_i / f_max,i)^2), '
           'or "auto" ("power" when every thruster has kq_forward, else "thrust"; the run '
           "records which).", choices=("auto", "power", "thrust")),
        _s("current.type", "str", "none", "",
           '"none", "constant", or "gauss-markov" (first-order Gauss-Markov speed).',
           choices=("none", "constant", "gauss-markov")),
        _s("current.speed", "float", 0.0, "m/s", "Current (mean) speed.", low=0.0, high=10.0),
        _s("current.direction", "float", 0.0, "rad",
           "Direction the current flows towards, from north (x)."),
        _s("current.speed_std", "float", 0.05, "m/s", "Gauss-Markov speed std.", low=0.0),
        _s("current.time_constant", "float", 300.0, "s", "Gauss-Markov time constant.",
           low=0.0, strict=True),
        _s("current.seed", "int", 0, "", "Gauss-Markov seed.", low=0),
        _s("wind.mean_speed", "float", 0.0, "m/s",
           "1-hour mean wind speed at 10 m (0: no wind).", low=0.0, high=80.0),
        _s("wind.direction", "float", 0.0, "rad", "Direction the wind blows towards."),
        _s("wind.gusts", "bool", True, "", "Add NPD (Froya) spectrum gusts."),
        _s("wind.seed", "int", 0, "", "Gust phases seed.", low=0),
        _s("waves.hs", "float", 0.0, "m", "Significant wave height (0: no waves).",
           low=0.0, high=20.0),
        _s("waves.tp", "float", 7.0, "s", "JONSWAP peak period.", low=0.0, strict=True,
           high=30.0),
        _s("waves.direction", "float", 0.0, "rad", "Direction the waves travel towards."),
        _s("waves.gamma", "float", 0.0, "",
           "JONSWAP peak enhancement (0: DNV-RP-C205 default from Hs and Tp).",
           low=0.0, high=10.0),
        _s("waves.seed", "int", 0, "", "Wave component phases seed.", low=0),
        _s("model_error.m_scale", "vec3s", 1.0, "",
           "Plant M = nominal M times this, per axis.", low=1e-3, high=1e3),
        _s("model_error.d_scale", "vec3s", 1.0, "",
           "Plant D = nominal D times this, per axis.", low=1e-3, high=1e3),
        _s("model_error.rel_std", "float", 0.0, "",
           "Extra seeded lognormal relative error on every M and D entry (0: none).",
           low=0.0, high=0.5),
        _s("model_error.seed", "int", 0, "", "Model-error seed.", low=0),
        _k("report.settle_position", "float", 0.05, "m",
           "Band for the x and y settling times.", low=0.0, strict=True),
        _k("report.settle_heading", "float", 0.01, "rad",
           "Band for the psi settling time.", low=0.0, strict=True),
        _k("report.transient", "float", 20.0, "s",
           "Peak errors after this time are reported as peak_error_after_transient.",
           low=0.0),
    ]
}


#: Sections whose ``params`` table holds a plugin's parameters (``[controller.params]``).
PARAM_SECTIONS = ("controller", "observer")


def is_param_key(key: str) -> bool:
    """Whether ``key`` is a plugin parameter: ``controller.params.NAME`` (or observer)."""
    parts = key.split(".")
    return len(parts) == 3 and parts[0] in PARAM_SECTIONS and parts[1] == "params" and bool(
        parts[2])


def param_key(role: str, param: Any) -> Key:
    """The :class:`Key` ``{role}.params.{name}`` of a plugin's ``shiptrack.blocks.Param``.

    A plugin parameter is checked by :func:`check_value` as every built-in key
    is: the same messages and bounds.
    """
    return Key(f"{role}.params.{param.name}", param.kind, param.default, param.unit,
               param.doc, low=param.low, high=param.high, strict=param.strict,
               choices=param.choices, allow_inf=param.allow_inf, sampled=True)


def _bad(key: Key, value: Any) -> ScenarioError:
    return ScenarioError(key.name, f"expected {key.valid()}, got {show(value)}")


def _number(key: Key, value: Any) -> float:
    value = plain(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _bad(key, value)
    if isinstance(value, int) and abs(value) > MAX_INT:
        bits = value.bit_length()  # str() refuses more than 4300 digits
        digits = str(len(str(abs(value)))) if bits < 14000 else f"about {int(bits * 0.30103)}"
        raise ScenarioError(
            key.name, f"an integer of {digits} digits is too large (at most 2^63 - 1); "
            f"expected {key.valid()}")
    if key.kind == "int":
        if not isinstance(value, int):
            raise _bad(key, value)
    elif not math.isfinite(value) and not (key.allow_inf and value == math.inf):
        raise _bad(key, value)
    low_bad = key.low is not None and (value <= key.low if key.strict else value < key.low)
    high_bad = key.high is not None and value > key.high
    if key.kind in ("float", "int") and isinstance(key.abs_max, (int, float)):
        high_bad = high_bad or abs(value) > key.abs_max
    if low_bad or high_bad:
        raise _bad(key, value)
    return value


def check_value(key: Key, value: Any) -> Any:
    """Validate one value against its key; return it normalised (lists as lists).

    numpy scalars, tuples and arrays are accepted wherever numbers and lists are.
    """
    value = plain(value)
    if key.kind == "bool":
        if not isinstance(value, bool):
            raise _bad(key, value)
        return value
    if key.kind == "str":
        if not isinstance(value, str):
            raise _bad(key, value)
        if len(value) > key.max_len:
            raise ScenarioError(
                key.name, f"a string of {len(value)} characters is too long; expected "
                f"{key.valid()}")
        if key.choices and value not in key.choices:
            raise _bad(key, value)
        return value
    if key.kind in ("float", "int"):
        return _number(key, value)
    if key.kind == "points":
        return _points(key, value)
    if key.kind == "vec3s" and not isinstance(value, list):
        return _plausible(key, [float(_number(key, value))] * 3)
    if key.kind == "mat3" and isinstance(value, list) and value and all(
        isinstance(row, list) for row in value
    ):
        if len(value) != 3 or any(len(row) != 3 for row in value):
            raise _bad(key, value)
        probe = Key(key.name, "float", None, key.unit, "")
        return [[float(_number(probe, v)) for v in row] for row in value]
    if not isinstance(value, list) or len(value) != 3:
        raise _bad(key, value)
    return _plausible(key, [float(_number(key, v)) for v in value])


def _points(key: Key, value: Any) -> list[list[float]]:
    """A list of points ``[x, y]`` or ``[x, y, psi]`` (``mission.waypoints``), checked."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise _bad(key, value)
    if not MIN_WAYPOINTS <= len(value) <= MAX_WAYPOINTS:
        raise ScenarioError(key.name, f"{len(value)} points; expected {key.valid()}")
    probe = Key(key.name, "float", None, key.unit, "")
    out = []
    for i, point in enumerate(value):
        point = plain(point)
        if not isinstance(point, list) or len(point) not in (2, 3):
            raise ScenarioError(key.name, f"point {i} is {show(point)}; expected "
                                f"{key.valid()}")
        numbers = [float(_number(probe, v)) for v in point]
        for j, v in enumerate(numbers):
            bound = PLAUSIBLE_HEADING if j == 2 else PLAUSIBLE_POSITION
            if abs(v) > bound:
                raise ScenarioError(key.name, f"point {i} component {j} = {v:.6g} is past the "
                                    f"plausible magnitude {bound:g} (docs/scenarios.md, "
                                    "Limits)")
        out.append(numbers)
    return out


def _plausible(key: Key, values: list[float]) -> list[float]:
    """``values`` after the key's plausibility bound (:attr:`Key.abs_max`), per component."""
    if key.abs_max is None:
        return values
    bounds = [key.abs_max] * 3 if isinstance(key.abs_max, (int, float)) else key.abs_max
    units = [u.strip() for u in key.unit.split(",")] if "," in key.unit else [key.unit] * 3
    for i, (v, b) in enumerate(zip(values, bounds, strict=True)):
        if abs(v) > b:
            raise ScenarioError(
                key.name, f"component {i} = {v:.6g} {units[i]} is past the plausible "
                f"magnitude {b:g} {units[i]} (where the 3-DOF ship model stops meaning "
                f"anything; docs/scenarios.md, Limits); expected {key.valid()}")
    return values


def markdown_table() -> str:
    """The key reference table of ``docs/scenarios.md`` (kept in sync by a test)."""
    lines = ["| key | type | default | unit | valid | meaning |", "|---|---|---|---|---|---|"]
    for key in KEYS.values():
        if key.name == "controller.rate":
            lines.append("| **sampled-data loop only** (`simulation.loop = \"sampled\"`) |"
                         " | | | | |")
        default = "(from preset)" if key.default is None else repr(key.default)
        if isinstance(key.default, bool):
            default = str(key.default).lower()
        default = default.replace("'", '"')
        lines.append(
            f"| `{key.name}` | {key.kind} | `{default}` | {key.unit or '-'} | "
            f"{key.valid()} | {key.doc} |"
        )
    return "\n".join(lines) + "\n"


def did_you_mean(key: str) -> str:
    """``" (did you mean 'controller.k2'?)"`` for the nearest scenario key, or ``""``.

    The nearest by :func:`difflib.get_close_matches` (ratio at least 0.6), over the
    whole keys (``controller.k3`` gives ``controller.k2``) and, failing that, over
    the names within the same section (``gnss.noise`` gives ``gnss.noise_std``).
    """
    import difflib

    text = str(key)[:200]
    best = difflib.get_close_matches(text, list(KEYS), n=1, cutoff=0.6)
    if not best and "." in text:
        section, name = text.split(".", 1)
        names = [k.split(".", 1)[1] for k in KEYS if k.startswith(section + ".")]
        near = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
        best = [f"{section}.{near[0]}"] if near else []
    return f" (did you mean {best[0]!r}?)" if best else ""
