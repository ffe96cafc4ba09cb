"""Scenarios: TOML files validated into typed objects.

A scenario names a vessel, a reference, a controller, an initial state, a
disturbance and simulation options.  Every key is listed, with its type, unit
and default, in :data:`shiptrack.io.schema.KEYS` and in ``docs/scenarios.md``.

>>> from shiptrack import load_scenario, simulate
>>> sc = load_scenario("paper-fig1", overrides={"simulation.t_final": 5.0})
>>> sc.controller.k2
-3000000.0
"""

from __future__ import annotations

import math
import os
import re
import stat
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.control.controller import AtanTracking
from shiptrack.io import plausibility
from shiptrack.io.plugin_blocks import block_type, resolve_params
from shiptrack.io.schema import (
    GUST_COMPONENTS,
    KEYS,
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_SEA_WORK,
    MAX_SENSOR_SAMPLES,
    MAX_TICKS,
    PARAM_SECTIONS,
    VESSEL_NAMES,
    WAVE_COMPONENTS,
    ScenarioError,
    check_value,
    did_you_mean,
    is_param_key,
    show,
)
from shiptrack.model.vessel import Vessel
from shiptrack.sim.continuous import SimulationOptions
from shiptrack.sim.options import EXPLICIT_METHODS as COMPILED_SAMPLED_METHODS
from shiptrack.sim.options import (
    MAX_FORCED_STEPS,
    MAX_SAMPLES,
    OptionError,
    cap_text,
    forced_steps,
    output_samples,
)
from shiptrack.world import vessel_library
from shiptrack.world.disturbance import (
    MAX_SEGMENTS,
    Disturbance,
    NoDisturbance,
    RandomHeldForce,
    segment_count,
)
from shiptrack.world.reference import Line, Reference, Sinusoid, paper_reference

__all__ = [
    "Scenario",
    "ReportOptions",
    "load_scenario",
    "scenario_from_dict",
    "builtin_names",
    "builtin_text",
    "parse_override",
    "read_toml_file",
    "parse_toml",
]

#: Longest run of digits (and ``_``) outside strings in a TOML text: integers as text.
MAX_DIGITS = 1000
_LIMITS = "(docs/scenarios.md, Limits)"
#: Strings, comments, brackets and long digit runs of a TOML text, for :func:`_scan_toml`.
_TOKENS = re.compile(
    r'"""(?:\\.|[^\\])*?"""|\'\'\'.*?\'\'\'|"(?:\\.|[^"\\\n])*"|\'[^\'\n]*\''
    r"|#[^\n]*|[\[\]{}]|[0-9_]{" + str(MAX_DIGITS + 1) + "}", re.S)

_REFERENCE_KEYS = {
    "paper": set(),
    "sinusoid": {"amplitude", "omega", "phase", "offset"},
    "line": {"start", "velocity"},
}


@dataclass(frozen=True)
class ReportOptions:
    """How summaries measure a run (see :mod:`shiptrack.io.report`).

    Parameters
    ----------
    settle_position : float
        Band for the x and y settling times, m.
    settle_heading : float
        Band for the psi settling time, rad.
    transient : float
        Peak errors after this time are reported separately, s.
    """

    settle_position: float = 0.05
    settle_heading: float = 0.01
    transient: float = 20.0


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything one simulation needs.

    Parameters
    ----------
    vessel : Vessel
        The plant (and, here, the controller's model).
    reference : Reference
        ``eta_d(t)``.
    controller : AtanTracking
        Gain and feedback mode.
    eta0, nu0 : array_like
        Initial pose (m, m, rad) and body velocity (m/s, m/s, rad/s).
    disturbance : Disturbance
        Body-frame environmental force.
    options : SimulationOptions
        Integration settings.
    report : ReportOptions
        Settling bands for summaries.
    name : str
        Label.
    config : dict
        The resolved flat ``{key: value}`` table, when built from TOML.
    sampled : SampledSetup or None
        The sampled-data loop (``simulation.loop = "sampled"``); ``None`` runs
        the continuous loop.
    law : object or None
        The full-state baseline of ``controller.type`` (a
        :mod:`shiptrack.control.baselines` law), which then runs instead of
        ``controller`` (the atan law, kept for its parameters); ``None`` for
        ``controller.type = "atan"``.
    """

    vessel: Vessel
    reference: Reference
    controller: AtanTracking
    eta0: np.ndarray
    nu0: np.ndarray
    disturbance: Disturbance = field(default_factory=NoDisturbance)
    options: SimulationOptions = field(default_factory=SimulationOptions)
    report: ReportOptions = field(default_factory=ReportOptions)
    name: str = ""
    config: dict[str, Any] = field(default_factory=dict)
    sampled: Any = None
    law: Any = None

    def __post_init__(self) -> None:
        for name in ("eta0", "nu0"):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be 3 finite numbers, got {arr}")
            object.__setattr__(self, name, arr)

    # --- a short summary, not the fields (the config alone is 100+ keys) ---------------

    def _loop_text(self) -> str:
        if self.sampled is not None:
            method = self.config.get("simulation.method", "")
            rate = self.sampled.controller.rate
            return f"sampled at {rate:g} Hz" + (f" ({method} between ticks)" if method else "")
        o = self.options
        return f"continuous ({o.method}, rtol {o.rtol:g})"

    def _headline(self) -> dict[str, str]:
        """The few facts the repr and the HTML summary lead with (words, not fields)."""
        from shiptrack.sim.labelled import controller_label

        return {"vessel": self.vessel.name, "controller": controller_label(self),
                "reference": type(self.reference).__name__, "loop": self._loop_text(),
                "t_final": f"{self.options.t_final:g} s", "engine": self.options.engine}

    def __repr__(self) -> str:
        """One line: name, vessel, controller, reference, loop, t_final, engine.

        Not the fields: ``scenario.config`` holds every key (the HTML summary in a
        notebook lists those that differ from their defaults).
        """
        h = self._headline()
        words = ", ".join(f"{k}={v!r}" for k, v in h.items() if k != "t_final")
        return f"Scenario({self.name or 'unnamed'!r}, {words}, t_final={h['t_final']})"

    def _shown_keys(self) -> dict[str, Any]:
        """The config keys that differ from their defaults and apply to this loop."""
        sampled = self.sampled is not None
        shown = {}
        for key, value in self.config.items():
            spec = KEYS.get(key)
            if spec is None:  # a plugin's parameter: always the user's
                if is_param_key(key):
                    shown[key] = value
                continue
            if key == "meta.name":
                continue  # the title
            if spec.sampled and not sampled:
                continue  # a sampled-loop key on a continuous scenario
            if sampled and key in CONTINUOUS_ONLY:
                continue
            if _same(value, spec.default):
                continue
            shown[key] = value
        return shown

    def _repr_html_(self) -> str:
        """A notebook's summary: the headline, then the keys set away from their defaults
        that this loop uses (no continuous-loop options on a sampled scenario)."""
        import html

        h = self._headline()
        rows = [f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                f"<td style='text-align:left'>{html.escape(str(v))}</td></tr>"
                for k, v in h.items()]
        keys = self._shown_keys()
        rows += [f"<tr><td style='text-align:left'><code>{html.escape(k)}</code></td>"
                 f"<td style='text-align:left'>{html.escape(show(v))}</td></tr>"
                 for k, v in keys.items()]
        return (f"<div><strong>Scenario {html.escape(self.name or 'unnamed')}</strong>"
                f"<table>{''.join(rows[:len(h)])}</table>"
                f"<details><summary>{len(keys)} keys set away from their defaults"
                f"</summary><table>{''.join(rows[len(h):])}</table></details></div>")


#: Keys of the continuous loop only (the sampled loop integrates between ticks with
#: its own explicit method and never reads them).
CONTINUOUS_ONLY = frozenset({"simulation.filter_form", "simulation.max_step"})


def _same(value: Any, default: Any) -> bool:
    """Whether a config value equals a key's default (numbers and lists alike)."""
    if default is None or value is None:
        return value is default
    try:
        return bool(np.array_equal(np.broadcast_to(np.asarray(value, dtype=float), (3,))
                                   if np.ndim(value) == 0 and np.ndim(default) == 1
                                   else np.asarray(value, dtype=float),
                                   np.asarray(default, dtype=float)))
    except (TypeError, ValueError):
        return value == default


def builtin_names() -> list[str]:
    """Names of the built-in scenarios."""
    root = resources.files("shiptrack") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of built-in scenario ``name``."""
    if name not in builtin_names():
        raise ScenarioError(
            "scenario", f"unknown scenario {name!r}; built-ins: {', '.join(builtin_names())}"
        )
    return (resources.files("shiptrack") / "scenarios" / f"{name}.toml").read_text()


def _scan_toml(text: str, where: str) -> None:
    """Refuse, before parsing, nesting deeper than :data:`MAX_DEPTH` and over-long numbers.

    ``tomllib`` recurses once per ``[`` or ``{`` (1,000 levels exhaust Python's
    stack) and converts digit runs with ``int()``; strings and comments are skipped.
    """
    depth = 0
    for match in _TOKENS.finditer(text):
        token = match.group()
        if token in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                line = text.count("\n", 0, match.start()) + 1
                raise ScenarioError(
                    where, f"line {line}: arrays or tables nested deeper than {MAX_DEPTH} "
                    f"levels {_LIMITS}; a scenario value needs at most 2 (a 3x3 matrix)")
        elif token in "]}":
            depth = max(0, depth - 1)
        elif token[0] in "0123456789_":
            line = text.count("\n", 0, match.start()) + 1
            raise ScenarioError(
                where, f"line {line}: a number of more than {MAX_DIGITS} digits {_LIMITS}; "
                "integers are at most 2^63 - 1, and a float is written like 1e30")


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """``tomllib.loads(text)`` after :func:`_scan_toml`; every failure a :class:`ScenarioError`.

    Parameters
    ----------
    text : str
        TOML text.
    where : str
        What the error names: the file, or the key of a ``--set``.
    """
    _scan_toml(text, where)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(where, f"invalid TOML: {exc}") from None
    except (ValueError, RecursionError, MemoryError) as exc:  # int() limits; a deep stack
        raise ScenarioError(where, f"invalid TOML: {type(exc).__name__}: {exc}") from None


def _file_kind(mode: int) -> str:
    for test, what in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return "not a regular file"


def _decode(data: bytes, where: str) -> str:
    """UTF-8 text (a byte-order mark is allowed); anything else is refused, saying why."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ScenarioError(
            where, "is UTF-16 (or UTF-32) text, by its byte-order mark; scenario and vessel "
            "files are UTF-8: save it as UTF-8")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(
            where, f"is not UTF-8 text: byte 0x{data[exc.start]:02x} on line {line} (offset "
            f"{exc.start}) is not valid UTF-8; save the file as UTF-8") from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise ScenarioError(
            where, f"holds a NUL byte on line {line}: it is binary, or UTF-16 without a "
            "byte-order mark; save it as UTF-8 text")
    return text


def read_toml_file(path: str | os.PathLike[str]) -> str:
    """The text of a scenario or vessel file, read safely.

    Only a regular file (checked with ``stat`` before opening, and again on the open
    descriptor, which is opened non-blocking: a FIFO, a device such as ``/dev/zero``
    or a directory is refused, never read), of at most :data:`MAX_FILE_BYTES` bytes
    (a bounded read), decoded as UTF-8 with an optional byte-order mark.

    Raises
    ------
    ScenarioError
        Naming the file and what is wrong with it.
    """
    where = str(path)
    try:
        info = os.stat(path)
    except OSError as exc:
        raise ScenarioError(where, f"cannot read file ({exc.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        raise ScenarioError(where, f"is {_file_kind(info.st_mode)}, not a regular file; give "
                            "a .toml file")
    too_big = f"the cap is {cap_text(MAX_FILE_BYTES)} bytes {_LIMITS}"
    if info.st_size > MAX_FILE_BYTES:
        raise ScenarioError(where, f"is {info.st_size} bytes; {too_big}")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise ScenarioError(where, f"cannot read file ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as handle:
        mode = os.fstat(handle.fileno()).st_mode
        if not stat.S_ISREG(mode):  # replaced between stat and open
            raise ScenarioError(where, f"is {_file_kind(mode)}, not a regular file")
        try:
            data = handle.read(MAX_FILE_BYTES + 1)
        except OSError as exc:
            raise ScenarioError(where, f"cannot read file ({exc.strerror})") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(where, f"is more than {MAX_FILE_BYTES} bytes; {too_big}")
    return _decode(data, where)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``KEY=VALUE`` where VALUE is exactly one TOML value (never evaluated as code).

    Raises
    ------
    ScenarioError
        For a missing ``=``, an unknown key, or a VALUE that is not exactly one TOML
        value (a second line that sets another key, say), naming the key.
    """
    if not isinstance(text, str):
        raise TypeError(f"an override must be a 'KEY=VALUE' string, got {show(text)}")
    if "=" not in text:
        raise ScenarioError("--set", f"expected KEY=VALUE, got {show(text)}")
    key, raw = (part.strip() for part in text.split("=", 1))
    if key not in KEYS and not is_param_key(key):
        raise ScenarioError(_label(key) if key else "--set", _unknown_key_hint(key))
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(key, f"a value of {len(raw)} characters; the cap is "
                            f"{cap_text(MAX_FILE_BYTES)} {_LIMITS}")
    hint = ('; strings need quotes, e.g. controller.feedback="output", and each --set '
            "gives one key")
    _scan_toml(raw, key)
    try:
        doc = tomllib.loads(f"v = {raw}")
    except (tomllib.TOMLDecodeError, ValueError, RecursionError) as exc:
        raise ScenarioError(
            key, f"value {show(raw)} is not a TOML literal ({exc}){hint}") from None
    if set(doc) != {"v"}:
        extra = ", ".join(sorted(show(k) for k in doc if k != "v"))
        raise ScenarioError(
            key, f"value {show(raw)} is not exactly one TOML value: it goes on to set {extra}"
            "; give each key its own --set")
    return key, doc["v"]


def _label(key: str) -> str:
    """A user-given key as an error names it: as given, or shortened when long."""
    return key if len(key) <= 80 else show(key)[1:-1]


def _unknown_key_hint(key: str) -> str:
    key = _label(key)
    section = key.split(".", 1)[0]
    same = sorted(k for k in KEYS if k.startswith(section + "."))
    valid = ", ".join(same) if same else ", ".join(sorted({k.split(".")[0] for k in KEYS}))
    where = f" in [{section}]" if same else " sections"
    return f"unknown key {key!r}{did_you_mean(key)}; valid keys{where}: {valid}"


def _flatten(data: dict[str, Any], where: str) -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ScenarioError(
                f"{where}{_label(section)}", "expected a [section] table; "
                f"sections: {', '.join(sorted({k.split('.')[0] for k in KEYS}))}"
            )
        for name, value in table.items():
            key = f"{section}.{name}"
            if name == "params" and section in PARAM_SECTIONS and isinstance(value, dict):
                for param, v in value.items():  # [controller.params]: a plugin's parameters
                    flat[f"{key}.{param}"] = v
                continue
            if key not in KEYS:
                raise ScenarioError(_label(key), _unknown_key_hint(key))
            flat[key] = value
    return flat


def _overrides(overrides: Any) -> dict[str, Any]:
    """``overrides`` of :func:`load_scenario` as a ``{key: value}`` dict, types checked."""
    if overrides is None:
        return {}
    if isinstance(overrides, Mapping):
        bad = [k for k in overrides if not isinstance(k, str)]
        if bad:
            raise TypeError(f"overrides: keys must be 'section.key' strings, got {show(bad[0])}")
        return dict(overrides)
    if isinstance(overrides, (list, tuple)):
        return dict(parse_override(item) for item in overrides)
    raise TypeError("overrides must be a dict {'section.key': value} or a list of "
                    f"'KEY=VALUE' strings, got {type(overrides).__name__}")


def load_scenario(
    source: str | Path, overrides: dict[str, Any] | list[str] | None = None
) -> Scenario:
    """Load a scenario from a built-in name or a TOML file, then apply overrides.

    Parameters
    ----------
    source : str or Path
        A built-in name (see :func:`builtin_names`) or a path to a ``.toml`` file
        (a regular UTF-8 file of at most 1 MB: :func:`read_toml_file`).
    overrides : dict or list of str, optional
        ``{"controller.k2": -10.0}`` or ``["controller.k2=-10"]`` (each exactly one
        TOML value).  Values may be numpy scalars, tuples or arrays too.  An
        override of ``vessel.file`` replaces the source's ``vessel.preset`` (and one
        of ``vessel.preset`` its ``vessel.file``); both in the overrides is an error.

    Raises
    ------
    ScenarioError
        For an unknown name, an unreadable or malformed file, or any bad key or
        value.  The message names the file or key and what would be valid.
    TypeError
        For a ``source`` that is not a string or path, or ``overrides`` that are not
        a dict with string keys or a list of strings.
    """
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError("source must be a built-in scenario name or the path of a .toml file "
                        f"(str or os.PathLike), got {show(source)}")
    if not str(source):
        raise ScenarioError("scenario", "empty name; give a built-in "
                            f"({', '.join(builtin_names())}) or a .toml file")
    path = Path(source)
    if str(source) in builtin_names():
        text, where = builtin_text(str(source)), str(source)
    elif path.suffix == ".toml" or path.exists():
        text, where = read_toml_file(path), str(path)
    else:
        raise ScenarioError(
            "scenario", f"{show(str(source))} is neither a built-in "
            f"({', '.join(builtin_names())}) nor a .toml file"
        )
    data = parse_toml(text, where)
    extra = _overrides(overrides)
    flat = _flatten(data, f"{where}: ")
    vessel_file = flat.get("vessel.file")
    if isinstance(vessel_file, str) and vessel_file and where == str(path):
        # A vessel file named inside a scenario file is relative to that file's folder.
        flat["vessel.file"] = str((path.parent / vessel_file).resolve())
    for key, value in extra.items():
        if key not in KEYS and not is_param_key(key):
            raise ScenarioError(_label(key), _unknown_key_hint(key))
        flat[key] = value
    # An override of the vessel's source replaces the file's: --set vessel.file=... on a
    # scenario with a preset runs that file (and vessel.preset=... a file's vessel).
    for key, other in (("vessel.file", "vessel.preset"), ("vessel.preset", "vessel.file")):
        if key in extra and other not in extra and extra[key] not in ("", None):
            flat.pop(other, None)
    if "meta.name" not in flat and str(source) in builtin_names():
        flat["meta.name"] = str(source)
    return scenario_from_dict(flat)


def scenario_from_dict(flat: Mapping[str, Any]) -> Scenario:
    """Validate a flat ``{"section.key": value}`` table into a :class:`Scenario`.

    Values may be numpy scalars, tuples or arrays wherever numbers and lists are
    valid.  The estimated work (samples, steps, segments, ticks, sensor samples,
    sea-state evaluations) is checked against the caps of ``docs/scenarios.md``
    (Limits) before anything is allocated.

    Raises
    ------
    ScenarioError
        Naming the key and what would be valid.
    TypeError
        For a ``flat`` that is not a mapping with string keys.
    """
    if not isinstance(flat, Mapping):
        raise TypeError("flat must be a dict {'section.key': value}, got "
                        f"{type(flat).__name__}")
    cfg = {}
    params: dict[str, Any] = {}  # a plugin's [controller.params], checked once its type is known
    for key, value in flat.items():
        if not isinstance(key, str):
            raise TypeError(f"flat: keys must be 'section.key' strings, got {show(key)}")
        if is_param_key(key):
            params[key] = value
            continue
        if key not in KEYS:
            raise ScenarioError(_label(key), _unknown_key_hint(key))
        cfg[key] = (block_type(key, value) if key in ("controller.type", "observer.type")
                    else check_value(KEYS[key], value))
    given = set(cfg)
    for key, spec in KEYS.items():
        cfg.setdefault(key, spec.default)
    resolve_params(cfg, params)

    loop = cfg["simulation.loop"]
    if loop == "continuous":
        stray = sorted(k for k in given if KEYS[k].sampled)
        if stray:
            raise ScenarioError(
                stray[0], 'is used only by the sampled-data loop; set simulation.loop = "sampled"'
            )
    elif cfg["controller.feedback"] != "output" and "controller.feedback" in given:
        raise ScenarioError(
            "controller.feedback", 'the sampled-data loop is output feedback; use "output"'
        )
    _check_work(cfg)
    vessel, record, overridden = _vessel(cfg, given)
    from shiptrack.io.realistic import check_layout_keys

    check_layout_keys(cfg, given, record)  # a [[thrusters]] layout replaces [actuators]
    plausibility.check_disturbance(cfg["disturbance.magnitude"], vessel.M)
    if loop == "sampled":
        _check_scaled_plant(cfg, vessel)
        plausibility.check_initial_speed(cfg["initial.nu"])
    cfg["vessel.m"] = vessel.M.tolist() if not vessel.is_diagonal else vessel.m.tolist()
    cfg["vessel.d"] = vessel.D.tolist() if not vessel.is_diagonal else vessel.d.tolist()
    reference = _reference(cfg, given)
    from shiptrack.io.realistic import controller_choice

    law, omega_b, k2 = controller_choice(cfg, given, record, vessel, reference)
    controller = AtanTracking(vessel, k2, cfg["controller.feedback"])
    options = _options(cfg)
    if (loop == "sampled" and cfg["simulation.engine"] == "fast"
            and "simulation.method" in given
            and cfg["simulation.method"] not in COMPILED_SAMPLED_METHODS):
        raise ScenarioError(
            "simulation.method", f"{cfg['simulation.method']!r} is a method of the readable "
            'sampled loop only; with simulation.engine = "fast" use one of '
            f"{', '.join(COMPILED_SAMPLED_METHODS)} (or leave it out: DOP853)"
        )
    mag = np.asarray(cfg["disturbance.magnitude"], dtype=float)
    disturbance: Disturbance
    if np.any(mag > 0):
        try:
            disturbance = RandomHeldForce(
                mag, float(cfg["disturbance.hold"]), int(cfg["disturbance.seed"])
            )
        except (ValueError, TypeError) as exc:
            raise ScenarioError("disturbance", str(exc)) from None
    else:
        disturbance = NoDisturbance()
    report = ReportOptions(
        cfg["report.settle_position"], cfg["report.settle_heading"], cfg["report.transient"]
    )
    cfg["vessel.name"] = vessel.name
    sampled = None
    if loop == "sampled":
        from shiptrack.io.realistic import sampled_setup

        sampled = sampled_setup(
            cfg, record=record, nominal=vessel, overridden=overridden, reference=reference,
            controller=controller, disturbance=disturbance,
            method=cfg["simulation.method"] if "simulation.method" in given else None,
            law=law, omega_b=omega_b,
        )
        # Record the method the loop uses between ticks, not the continuous loop's default.
        cfg["simulation.method"] = sampled.options.method
    return Scenario(
        vessel=vessel, reference=reference, controller=controller,
        eta0=np.array(cfg["initial.eta"]), nu0=np.array(cfg["initial.nu"]),
        disturbance=disturbance, options=options, report=report,
        name=cfg["meta.name"], config=dict(sorted(cfg.items())), sampled=sampled, law=law,
    )


def _vessel_record(cfg: dict[str, Any], given: set[str]) -> vessel_library.VesselRecord:
    """The library record: ``vessel.file`` when given, else ``vessel.preset``."""
    file = cfg["vessel.file"]
    if not file:
        return vessel_library.load(cfg["vessel.preset"])
    if "vessel.preset" in given:
        raise ScenarioError(
            "vessel.file", "give vessel.file (your own vessel file) or vessel.preset (a "
            "library vessel), not both"
        )
    path = Path(file)
    if not path.is_file():
        raise ScenarioError(
            "vessel.file", f"no vessel file at {str(path)!r} (a relative path in a scenario "
            "file resolves against that file's folder, one given with --set against the "
            f"working directory); library vessels are vessel.preset: {', '.join(VESSEL_NAMES)}"
        )
    try:
        # The library parses the file again; read it safely first (regular, bounded, UTF-8).
        parse_toml(read_toml_file(path), str(path))
    except ScenarioError as exc:
        raise ScenarioError("vessel.file", f"{exc.where}: {exc.problem}") from None
    try:
        return vessel_library.load_file(path)
    except vessel_library.LibraryError as exc:
        raise ScenarioError("vessel.file", str(exc)) from None


def _vessel(cfg: dict[str, Any], given: set[str]) -> tuple[Vessel, Any, bool]:
    """The controller's nominal vessel, its library record, and whether m/d were given."""
    record = _vessel_record(cfg, given)
    if cfg["vessel.file"]:
        cfg["vessel.preset"] = ""  # the summary must not name a preset that was not used
    base = record.vessel()
    M = np.array(cfg["vessel.m"]) if cfg["vessel.m"] is not None else base.M
    D = np.array(cfg["vessel.d"]) if cfg["vessel.d"] is not None else base.D
    changed = [k.split(".")[1] for k in ("vessel.m", "vessel.d") if k in given]
    name = base.name + (f" ({' and '.join(changed)} overridden)" if changed else "")
    # Check each override against the preset's other matrix, so the error names its key.
    for key, trial in (("vessel.m", {"M": M, "D": base.D}), ("vessel.d", {"M": base.M, "D": D})):
        try:
            Vessel(**trial)
        except ValueError as exc:
            raise ScenarioError(key, str(exc)) from None
    vessel = Vessel(M=M, D=D, name=name, source=base.source if not changed else "user supplied")
    origin = "vessel.file" if cfg["vessel.file"] else "vessel.preset"
    plausibility.check_matrices(
        vessel.M, vessel.D, m_key="vessel.m" if "vessel.m" in given else origin,
        d_key="vessel.d" if "vessel.d" in given else (
            "vessel.m" if "vessel.m" in given else origin))
    return vessel, record, bool(changed)


def _mission(cfg: dict[str, Any], given: set[str]) -> Reference:
    """The reference of a ``[mission]`` table (docs/missions.md), built offline."""
    from shiptrack.io.schema import MISSION_KEYS
    from shiptrack.world.mission import (
        MissionError,
        path_reference,
        plan_path,
        setpoint_reference,
    )

    clash = sorted(k for k in given if k.startswith("reference."))
    mine = sorted(k for k in given if k.startswith("mission."))
    if clash:
        raise ScenarioError(clash[0], f"a scenario with a [mission] ({', '.join(mine)}) has "
                            "the mission as its reference; give [mission] or [reference], "
                            f"not both ({', '.join(clash)})")
    kind = cfg["mission.type"]
    # Recorded, not a choice of reference.type: the summary must not name the "paper"
    # default for a run that flew a mission.
    cfg["reference.type"] = "mission"
    for key in sorted(given):
        section, name = key.split(".", 1)
        if section == "mission" and name not in (
                "type", "waypoints", "arrival_radius", "arrival_heading") and (
                name not in MISSION_KEYS[kind]):
            raise ScenarioError(key, f'not used by mission.type = "{kind}" (it takes '
                                f"{', '.join(sorted(MISSION_KEYS[kind]))})")
    points = cfg["mission.waypoints"]
    if "mission.waypoints" not in given or len(points) < 2:
        raise ScenarioError("mission.waypoints", f"{', '.join(mine)} make the scenario a "
                            "mission, which needs at least 2 waypoints, e.g. mission.waypoints "
                            "= [[0.0, 0.0], [100.0, 0.0]]")
    t_final = float(cfg["simulation.t_final"])

    def check_rows(duration: float, key: str) -> None:
        from shiptrack.io.schema import MAX_TABLE_ROWS
        from shiptrack.world.mission import TABLE_DT

        rows = max(t_final, duration) / TABLE_DT + 1
        if rows > MAX_TABLE_ROWS:
            what = ("mission.waypoints, mission.speed, mission.accel, mission.lateral_accel "
                    "and mission.turn_radius" if kind == "path" else
                    "mission.waypoints and mission.hold")
            raise _over("simulation.t_final" if t_final >= duration else key,
                        f"rows of the mission's reference table (the mission takes "
                        f"{duration:.4g} s by {what}, the run {t_final:.4g} s, one row per "
                        f"{TABLE_DT:g} s)", rows, MAX_TABLE_ROWS)

    try:
        if kind == "path":
            by_waypoint = cfg["mission.heading"] == "waypoints"
            if any(len(p) == 3 for p in points) and not by_waypoint:
                raise ScenarioError("mission.waypoints", 'with mission.heading = "path" the '
                                    "heading follows the path; give [x, y] points, or set "
                                    'mission.heading = "waypoints" for [x, y, psi]')
            plan = plan_path([p[:2] for p in points], cfg["mission.speed"],
                             cfg["mission.accel"], cfg["mission.lateral_accel"],
                             cfg["mission.turn_radius"])
            check_rows(plan.duration, "mission.speed")
            headings = None
            if by_waypoint:
                first = points[1][:2]
                psi = math.atan2(first[1] - points[0][1], first[0] - points[0][0])
                headings = []
                for p in points:
                    psi = p[2] if len(p) == 3 else psi
                    headings.append(psi)
            return path_reference(plan, t_final, headings=headings)
        sp, psi = [], 0.0
        for i, p in enumerate(points):
            if i and p[:2] == points[i - 1][:2] and (len(p) < 3 or p[2] == sp[-1][2]):
                raise ScenarioError("mission.waypoints", f"set-points {i - 1} and {i} are "
                                    "the same pose; give distinct consecutive set-points")
            psi = p[2] if len(p) == 3 else psi
            sp.append([p[0], p[1], psi])
        speed, accel = cfg["mission.speed"], cfg["mission.accel"]
        check_rows(cfg["mission.hold"] * len(sp), "mission.hold")
        return setpoint_reference(sp, cfg["mission.hold"], t_final, cfg["mission.bandwidth"],
                                  cfg["mission.damping"], [speed, speed, cfg["mission.yaw_rate"]],
                                  [accel, accel, cfg["mission.yaw_accel"]])
    except MissionError as exc:
        raise ScenarioError(exc.key, exc.problem) from None


def _reference(cfg: dict[str, Any], given: set[str]) -> Reference:
    if any(k.startswith("mission.") for k in given):
        return _mission(cfg, given)
    kind = cfg["reference.type"]
    for key in sorted(given):
        section, name = key.split(".", 1)
        if section == "reference" and name != "type" and name not in _REFERENCE_KEYS[kind]:
            allowed = ", ".join(sorted(_REFERENCE_KEYS[kind])) or "no other keys"
            raise ScenarioError(
                key, f'not used by reference.type = "{kind}" (it takes {allowed})'
            )
    if kind == "paper":
        reference = paper_reference()
        # Record the parameters the run really uses, not the unused sinusoid defaults.
        for name in ("amplitude", "omega", "phase", "offset"):
            cfg[f"reference.{name}"] = getattr(reference, name).tolist()
        return reference
    if kind == "sinusoid":
        plausibility.check_reference_speed(cfg["reference.amplitude"], cfg["reference.omega"])
        return Sinusoid(
            amplitude=cfg["reference.amplitude"], omega=cfg["reference.omega"],
            phase=cfg["reference.phase"], offset=cfg["reference.offset"],
        )
    return Line(start=cfg["reference.start"], velocity=cfg["reference.velocity"])


def _options(cfg: dict[str, Any]) -> SimulationOptions:
    t_final, dt = float(cfg["simulation.t_final"]), float(cfg["simulation.output_dt"])
    if dt > t_final:
        raise ScenarioError(
            "simulation.output_dt", f"must be <= simulation.t_final = {t_final:g} s, got {dt:g}"
        )
    if cfg["simulation.filter_form"] == "xi" and cfg["controller.feedback"] != "output":
        raise ScenarioError(
            "simulation.filter_form", '"xi" is the output-feedback filter (25); it needs '
            'controller.feedback = "output" (use "theta" or "auto")'
        )
    if cfg["simulation.engine"] == "fast" and cfg["simulation.loop"] == "continuous":
        for key, value, allowed in (
            ("simulation.method", cfg["simulation.method"], ("BDF",)),
            ("simulation.filter_form", cfg["simulation.filter_form"], ("auto", "theta")),
        ):
            if value not in allowed:
                raise ScenarioError(
                    key, f'{value!r} is a reference-engine option; the compiled path '
                    'integrates the theta form with its own Radau IIA method. Use '
                    'simulation.engine = "reference" (or "auto", which picks it) for '
                    f'{value!r}, or {" / ".join(map(repr, allowed))} with "fast"'
                )
    try:
        return SimulationOptions(
            engine=cfg["simulation.engine"],
            t_final=t_final, rtol=float(cfg["simulation.rtol"]),
            atol=float(cfg["simulation.atol"]), output_dt=dt, method=cfg["simulation.method"],
            filter_form=cfg["simulation.filter_form"],
            divergence_bound=float(cfg["simulation.divergence_bound"]),
            max_step=float(cfg["simulation.max_step"]),
        )
    except OptionError as exc:  # the library's own check, named by its key here
        raise ScenarioError(f"simulation.{exc.name}", exc.problem) from None


def _over(key: str, what: str, estimate: float, cap: float) -> ScenarioError:
    """The error of a work estimate over its documented cap."""
    return ScenarioError(key, f"{what} = {estimate:.3g}; the cap is {cap_text(cap)} {_LIMITS}")


def _check_work(cfg: dict[str, Any]) -> None:
    """Refuse, before any allocation, a scenario whose estimated work passes a cap.

    Every estimate uses only validated keys; the error names the key to change,
    the estimate and the cap (:data:`shiptrack.io.schema.LIMITS`).
    """
    t_final = float(cfg["simulation.t_final"])
    dt = float(cfg["simulation.output_dt"])
    if dt <= t_final and output_samples(t_final, dt) > MAX_SAMPLES:
        raise _over("simulation.output_dt", "output samples, simulation.t_final / output_dt",
                    output_samples(t_final, dt), MAX_SAMPLES)
    steps = forced_steps(t_final, float(cfg["simulation.max_step"]))
    if steps > MAX_FORCED_STEPS:
        raise _over("simulation.max_step", "integrator steps it forces, simulation.t_final / "
                    "max_step", steps, MAX_FORCED_STEPS)
    if np.any(np.asarray(cfg["disturbance.magnitude"]) > 0):
        try:
            segments = segment_count(t_final, float(cfg["disturbance.hold"]))
        except ValueError:  # t_final / hold overflows: past every cap
            segments = math.inf
        if segments > MAX_SEGMENTS:
            raise _over("disturbance.hold", "disturbance segments, simulation.t_final / hold",
                        segments, MAX_SEGMENTS)
    if cfg["simulation.loop"] != "sampled":
        return
    period = 1.0 / float(cfg["controller.rate"])
    if period > t_final:  # one tick, with buffers sized for a period past the run
        raise ScenarioError(
            "controller.rate", f"a period of {period:.3g} s is longer than the run "
            f"(simulation.t_final = {t_final:g} s); the rate must be at least "
            f"1 / t_final = {1.0 / t_final:.3g} Hz")
    ticks = math.floor(t_final * float(cfg["controller.rate"])) + 1
    if ticks > MAX_TICKS:
        raise _over("controller.rate", "controller ticks, simulation.t_final * rate", ticks,
                    MAX_TICKS)
    samples = 0
    for sensor in ("gnss", "compass") + (("gyro",) if cfg["gyro.enabled"] else ()):
        n = math.floor(t_final * float(cfg[f"{sensor}.rate"])) + 1
        if n > MAX_SENSOR_SAMPLES:
            raise _over(f"{sensor}.rate", "sensor samples, simulation.t_final * rate", n,
                        MAX_SENSOR_SAMPLES)
        samples += n
    components = (WAVE_COMPONENTS if cfg["waves.hs"] > 0 else 0) + (
        GUST_COMPONENTS if cfg["wind.mean_speed"] > 0 and cfg["wind.gusts"] else 0)
    work = components * (ticks + samples)
    if work > MAX_SEA_WORK:
        key = "waves.hs" if cfg["waves.hs"] > 0 else "wind.gusts"
        raise _over(key, f"sea-state evaluations, {components} components x "
                    f"{ticks + samples:.3g} ticks and sensor samples", work, MAX_SEA_WORK)


def _check_scaled_plant(cfg: dict[str, Any], vessel: Vessel) -> None:
    """The plant's ``M x m_scale`` and ``D x d_scale`` must stay finite (no overflow)."""
    for key, matrix in (("model_error.m_scale", vessel.M), ("model_error.d_scale", vessel.D)):
        biggest = float(np.abs(np.asarray(matrix, dtype=float)).max())
        factor = float(np.max(cfg[key]))
        if not math.isfinite(biggest * factor):
            raise ScenarioError(
                key, f"{factor:g} scales the plant's {key[-7].upper()} (entries up to "
                f"{biggest:.3g}) past the largest float; use a smaller scale or matrix")
    # The plant's matrices as model_error scales them (X -> S X S, S = diag(sqrt(scale)):
    # model.model_error.scale_plant), under the same bounds.
    sm = np.sqrt(np.broadcast_to(np.asarray(cfg["model_error.m_scale"], dtype=float), 3))
    sd = np.sqrt(np.broadcast_to(np.asarray(cfg["model_error.d_scale"], dtype=float), 3))
    plausibility.check_matrices(sm[:, None] * vessel.M * sm, sd[:, None] * vessel.D * sd,
                                m_key="model_error.m_scale", d_key="model_error.d_scale")
