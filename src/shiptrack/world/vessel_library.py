"""Vessel library: ship models as data files with citations and units.

Each vessel is a TOML file in ``shiptrack/vessels/`` (``available()`` lists
them).  A file holds what its source publishes, in one of three forms:

* ``"matrices"``: ``[model] M, D`` (3 diagonal entries or 3x3), SI;
* ``"hydrodynamic-coefficients"``: ``[coefficients]`` in SNAME notation
  (mass, ``Iz``, ``xg``, added-mass derivatives, linear and nonlinear damping
  derivatives), turned into matrices as in Skjetne, Smogeli and Fossen (2004):
  ``M = [[m - Xudot, 0, 0], [0, m - Yvdot, m xg - Yrdot], [0, m xg - Nvdot, Iz - Nrdot]]``,
  ``D = -[[Xu, 0, 0], [0, Yv, Yr], [0, Nv, Nr]]`` plus
  ``D_n(nu) = -[[X|u|u |u| + Xuuu u^2, 0, 0], [0, Y|v|v |v| + Y|r|v |r|, Y|v|r |v| + Y|r|r |r|],
  [0, N|v|v |v| + N|r|v |r|, N|v|r |v| + N|r|r |r|]]``;
* ``"bis"``: Fossen's non-dimensional Bis system, ``M = m S Mbis S``,
  ``D = m sqrt(g/L) S Dbis S``, ``S = diag(1, 1, L)`` (MSS ``supply.m``).

plus ``[dimensions]`` (a wave-load box), ``[wind]`` (wind-load coefficients),
``[thrust]`` (limits, rate limits, lag) or a ``[[thrusters]]`` layout
(:mod:`shiptrack.world.thrusters`, with ``vessel.underactuated``; not both),
and ``[assumed]`` (which of those are assumptions rather than source data).  :func:`load` returns a
:class:`VesselRecord`; ``record.vessel()`` is the controller's nominal
:class:`~shiptrack.model.vessel.Vessel` and ``record.plant()`` the true
:class:`~shiptrack.model.plant.Plant`.

Where the paper's diagonal-M assumption fails
---------------------------------------------
CyberShip II and the supply vessel have a sway-yaw coupled ``M`` (``m23 !=
0``) and a coupled, non-symmetric ``D``.  The paper writes ``M`` diagonal and
uses it in ``C(nu)`` and eq (3).  The corrected model and controller in this
package use ``M_eta = J M J^T`` and the Christoffel ``C_eta`` built from
``dM_eta/dpsi = J (S M - M S) J^T`` (:mod:`shiptrack.model.dynamics`), which are exact
for any symmetric positive-definite ``M``, so Properties 1, 2, 3 and 5 hold
and the control law (16) applies unchanged.  Property 6 needs the symmetric
part of ``D`` to be positive definite; CyberShip II's *linear* ``D`` is not,
so its nominal model uses ``D(nu)`` at a stated operating point
(``[nominal]``), and the plant keeps the full nonlinear damping.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.plant import Plant
from shiptrack.model.vessel import Vessel
from shiptrack.world.actuators import Actuators
from shiptrack.world.environment import HullBox, WindCoefficients
from shiptrack.world.thrusters import (
    LayoutError,
    ThrusterLayout,
    force_budget,
    force_rate_budget,
    parse_layout,
)

__all__ = [
    "VesselRecord", "available", "load", "load_file", "FORMS", "FILE_SECTIONS", "LibraryError",
    "layout_thrust",
]

Array = NDArray[np.float64]
FORMS: tuple[str, ...] = ("matrices", "hydrodynamic-coefficients", "bis")


class LibraryError(ValueError):
    """A vessel file is missing a field or holds a bad value; the message names both."""


def _get(data: dict, dotted: str, where: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise LibraryError(f"{where}: missing {dotted!r}")
        node = node[part]
    return node


def _number(value: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LibraryError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def _matrix(value: Any, key: str, where: str) -> Array:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise LibraryError(f"{where}: {key} must be 3 numbers or a 3x3 list") from None
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise LibraryError(f"{where}: {key} must be 3 numbers or a 3x3 list, got {value!r}")
    return arr


_REQUIRED_COEFFICIENTS = (
    "mass", "Iz", "xg", "Xudot", "Yvdot", "Yrdot", "Nvdot", "Nrdot", "Xu", "Yv", "Yr", "Nv", "Nr")
_NONLINEAR_COEFFICIENTS = (
    "Xuu", "Xuuu", "Yvv", "Yrv", "Yvr", "Yrr", "Nvv", "Nrv", "Nvr", "Nrr")


def _from_coefficients(c: dict, where: str) -> tuple[Array, Array, Array, Array]:
    for k in _REQUIRED_COEFFICIENTS:
        if k not in c:
            raise LibraryError(f"{where}: missing 'coefficients.{k}'")
    g = {k: _number(c[k], f"coefficients.{k}", where) for k in _REQUIRED_COEFFICIENTS}
    nl = {k: _number(c.get(k, 0.0), f"coefficients.{k}", where)
          for k in _NONLINEAR_COEFFICIENTS}
    if g["mass"] <= 0:
        raise LibraryError(f"{where}: coefficients.mass must be > 0 kg, got {g['mass']!r}")
    m = g["mass"]
    M = np.array([
        [m - g["Xudot"], 0.0, 0.0],
        [0.0, m - g["Yvdot"], m * g["xg"] - g["Yrdot"]],
        [0.0, m * g["xg"] - g["Nvdot"], g["Iz"] - g["Nrdot"]],
    ])
    D = -np.array([[g["Xu"], 0, 0], [0, g["Yv"], g["Yr"]], [0, g["Nv"], g["Nr"]]], dtype=float)
    D_abs = np.zeros((3, 3, 3))
    D_sq = np.zeros((3, 3, 3))
    D_abs[0][0, 0] = -nl["Xuu"]
    D_sq[0][0, 0] = -nl["Xuuu"]
    D_abs[1][1, 1], D_abs[1][1, 2] = -nl["Yvv"], -nl["Yvr"]
    D_abs[1][2, 1], D_abs[1][2, 2] = -nl["Nvv"], -nl["Nvr"]
    D_abs[2][1, 1], D_abs[2][1, 2] = -nl["Yrv"], -nl["Yrr"]
    D_abs[2][2, 1], D_abs[2][2, 2] = -nl["Nrv"], -nl["Nrr"]
    return M, D, D_abs, D_sq


def _from_bis(b: dict, where: str) -> tuple[Array, Array]:
    for key in FILE_SECTIONS["bis"]:
        if key not in b:
            raise LibraryError(f"{where}: missing 'bis.{key}'")
    m, L, g = (_number(b[k], f"bis.{k}", where) for k in ("mass", "length", "g"))
    for key, value, unit in (("mass", m, "kg"), ("length", L, "m"), ("g", g, "m/s^2")):
        if value <= 0:
            raise LibraryError(f"{where}: bis.{key} must be > 0 {unit}, got {value!r}")
    S = np.diag([1.0, 1.0, L])
    Mbis = _matrix(b["Mbis"], "bis.Mbis", where)
    Dbis = _matrix(b["Dbis"], "bis.Dbis", where)
    return m * S @ Mbis @ S, m * math.sqrt(g / L) * S @ Dbis @ S


@dataclass(frozen=True, eq=False)
class VesselRecord:
    """One library vessel: model matrices, provenance, units and load data.

    Attributes
    ----------
    name, title, citation, notes : str
    form : str
        How the file gives the model (see the module docstring).
    units : dict
        Unit strings of every field.
    M, D : ndarray (3, 3)
        Inertia incl. added mass (kg, kg m, kg m^2) and linear damping.
    D_abs, D_sq : ndarray (3, 3, 3)
        Nonlinear damping (``D_n(nu) = sum_j |nu_j| D_abs[j] + nu_j^2 D_sq[j]``).
    nominal_damping : str
        ``"linear"`` or ``"operating-point"``: which ``D`` the nominal
        :meth:`vessel` carries.
    operating_point : ndarray (3,) or None
        ``nu`` at which ``"operating-point"`` evaluates ``D(nu)``, m/s, m/s, rad/s.
    hull : HullBox or None
    wind : WindCoefficients or None
    actuators : Actuators or None
        Thrust limits, rate limits and lag: the ``[thrust]`` table, or for a vessel
        with a layout the per-axis model it stands for (:func:`layout_thrust`), which
        the tuning rules read.
    layout : ThrusterLayout or None
        The ``[[thrusters]]`` layout (the sampled loop allocates over it;
        docs/thrusters.md).
    assumed : tuple of str
        Fields that are assumptions, not source data.
    path : str
        File the record came from.
    """

    name: str
    title: str
    citation: str
    notes: str
    form: str
    units: dict[str, str]
    M: Array
    D: Array
    D_abs: Array = field(default_factory=lambda: np.zeros((3, 3, 3)))
    D_sq: Array = field(default_factory=lambda: np.zeros((3, 3, 3)))
    nominal_damping: str = "linear"
    operating_point: Array | None = None
    hull: HullBox | None = None
    wind: WindCoefficients | None = None
    actuators: Actuators | None = None
    assumed: tuple[str, ...] = ()
    path: str = ""
    layout: ThrusterLayout | None = None

    def force_budget(self) -> tuple[Array, Array] | None:
        """Per-axis ``(tau_min, tau_max)`` of the ``[[thrusters]]`` layout (N, N, N m).

        The axis-aligned extent of the attainable set
        (:func:`shiptrack.world.thrusters.force_budget`); ``None`` without a layout.
        """
        return None if self.layout is None else force_budget(self.layout)

    @property
    def is_diagonal(self) -> bool:
        """True when ``M`` and ``D`` are diagonal (the paper's assumption)."""
        off = ~np.eye(3, dtype=bool)
        return bool(np.all(self.M[off] == 0) and np.all(self.D[off] == 0))

    @property
    def linear_damping_dissipative(self) -> bool:
        """Property 6 for the linear ``D``: ``(D + D^T)/2 > 0``."""
        return bool(np.linalg.eigvalsh(0.5 * (self.D + self.D.T)).min() > 0)

    def damping(self, nu: ArrayLike) -> Array:
        """``D(nu)``: linear plus nonlinear damping at body velocity ``nu``."""
        return self.plant().damping(nu)

    def plant(self) -> Plant:
        """The true ship: ``M``, linear and nonlinear ``D``."""
        return Plant(M=self.M, D=self.D, D_abs=self.D_abs, D_sq=self.D_sq, name=self.name,
                     source=self.citation)

    def vessel(self, damping: str | None = None) -> Vessel:
        """The controller's nominal model.

        ``damping``: ``"linear"`` (the file's linear ``D``; raises for a
        non-dissipative one), ``"operating-point"`` (``D(nu)`` at
        :attr:`operating_point`) or ``None`` (the file's ``[nominal]`` choice).
        """
        damping = damping or self.nominal_damping
        if damping == "linear":
            D = self.D
            if not self.linear_damping_dissipative:
                raise ValueError(
                    f"{self.name}: the linear D is not dissipative (Property 6 fails: "
                    f"eigenvalues of (D+D^T)/2 = {np.linalg.eigvalsh(0.5 * (D + D.T)).round(4)}); "
                    "use damping='operating-point'"
                )
        elif damping == "operating-point":
            if self.operating_point is None:
                raise ValueError(f"{self.name}: no [nominal] operating_point in {self.path}")
            D = self.damping(self.operating_point)
        else:
            raise ValueError(f"damping must be 'linear' or 'operating-point', got {damping!r}")
        return Vessel(M=self.M, D=D, name=self.name, source=self.citation)


def layout_thrust(layout: ThrusterLayout) -> Actuators | None:
    """The per-axis thrusters a layout stands for, for the tuning rules (docs/thrusters.md).

    ``limit``: the symmetric force budget ``min(-tau_min, tau_max)`` per axis
    (:func:`~shiptrack.world.thrusters.force_budget`); ``rate_limit``: the
    per-axis rate the thrust-rate limits allow
    (:func:`~shiptrack.world.thrusters.force_rate_budget`; ``inf`` where a thruster
    without ``thrust_rate`` drives the axis); ``time_constant``: the slowest
    shaft's, on every axis.  None for a layout
    with no authority both ways on some axis (an underactuated one): no per-axis
    model stands for it.
    """
    lo, hi = force_budget(layout)
    if not np.all(np.minimum(-lo, hi) > 0):
        return None
    return Actuators(limit=np.minimum(-lo, hi), rate_limit=force_rate_budget(layout),
                     time_constant=max(t.shaft.time_constant for t in layout.thrusters))


def _vessel_dir():
    return resources.files("shiptrack") / "vessels"


def available() -> list[str]:
    """Names of the library vessels (file stems), sorted."""
    return sorted(p.name[:-5] for p in _vessel_dir().iterdir() if p.name.endswith(".toml"))


def load(name: str) -> VesselRecord:
    """Load library vessel ``name``; ``KeyError`` lists the valid names."""
    if name not in available():
        raise KeyError(f"unknown library vessel {name!r}; valid: {', '.join(available())}")
    path = _vessel_dir() / f"{name}.toml"
    return _parse(tomllib.loads(path.read_text(encoding="utf-8")), str(path))


def load_file(path: str | Path) -> VesselRecord:
    """Load a vessel file in the library format from ``path``.

    The file goes through the same checks as the built-ins (:func:`load`).

    Parameters
    ----------
    path : str or Path
        A TOML file in the format of ``shiptrack/vessels/*.toml``
        (documented, key by key, in ``docs/scenarios.md``).

    Raises
    ------
    LibraryError
        When the file cannot be read, is not TOML, or holds a missing, unknown
        or bad key; the message names the file and the key.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LibraryError(f"{path}: cannot read vessel file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise LibraryError(f"{path}: not UTF-8 text ({exc.reason})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise LibraryError(f"{path}: not valid TOML: {exc}") from None
    return _parse(data, str(path))


#: Every key a vessel file may hold, by section (``None``: any key, e.g. ``[units]``).
#: ``[model]``, ``[bis]`` and ``[coefficients]`` belong to one ``vessel.form`` each.
FILE_SECTIONS: dict[str, tuple[str, ...] | None] = {
    "vessel": ("name", "title", "citation", "notes", "form", "underactuated"),
    "units": None,
    "model": ("M", "D"),
    "bis": ("mass", "length", "g", "Mbis", "Dbis"),
    "coefficients": _REQUIRED_COEFFICIENTS + _NONLINEAR_COEFFICIENTS,
    "nominal": ("damping", "operating_point"),
    "dimensions": ("length", "beam", "draft"),
    "wind": ("frontal_area", "lateral_area", "length", "cx", "cy", "cn", "rho_air"),
    "thrust": ("limit", "rate_limit", "time_constant"),
    "assumed": ("fields",),
}
_FORM_SECTION = {"matrices": "model", "bis": "bis", "hydrodynamic-coefficients": "coefficients"}
_NOMINAL_DAMPING = ("linear", "operating-point")


def _check_keys(data: dict, where: str) -> None:
    """Unknown sections and keys are errors, not silently ignored."""
    for section, table in data.items():
        if section == "thrusters":     # [[thrusters]]: checked by thrusters.parse_layout
            continue
        if section not in FILE_SECTIONS:
            raise LibraryError(
                f"{where}: unknown section [{section}]; valid: "
                + ", ".join(f"[{s}]" for s in FILE_SECTIONS) + ", [[thrusters]]"
            )
        if not isinstance(table, dict):
            raise LibraryError(f"{where}: {section} must be a [{section}] table")
        allowed = FILE_SECTIONS[section]
        for key in table:
            if allowed is not None and key not in allowed:
                raise LibraryError(
                    f"{where}: unknown key {section}.{key}; valid keys in [{section}]: "
                    + ", ".join(allowed)
                )


def _text(data: dict, dotted: str, where: str, required: bool = True) -> str:
    section, key = dotted.split(".")
    if not required and key not in data.get(section, {}):
        return ""
    value = _get(data, dotted, where)
    if not isinstance(value, str) or (required and not value.strip()):
        raise LibraryError(f"{where}: {dotted} must be a non-empty string, got {value!r}")
    return value


def _section_object(cls: type, data: dict, section: str, where: str,
                    required: tuple[str, ...] = ()) -> Any:
    """Build ``cls(**data[section])``, naming the section and key on error."""
    table = data[section]
    for key in required:
        if key not in table:
            raise LibraryError(f"{where}: missing '{section}.{key}'")
    try:
        return cls(**table)
    except (TypeError, ValueError) as exc:
        raise LibraryError(f"{where}: {section}.{exc}") from None


def _parse(data: dict, where: str) -> VesselRecord:
    """Validate one vessel file's table (built-in or user) into a :class:`VesselRecord`."""
    _check_keys(data, where)
    form = _get(data, "vessel.form", where)
    if form not in FORMS:
        raise LibraryError(f"{where}: vessel.form must be one of {FORMS}, got {form!r}")
    for other_form, section in _FORM_SECTION.items():
        if other_form != form and section in data:
            raise LibraryError(
                f"{where}: [{section}] is for vessel.form = {other_form!r}; this file has "
                f"form = {form!r}, which reads [{_FORM_SECTION[form]}]"
            )
    name = _text(data, "vessel.name", where)
    title = _text(data, "vessel.title", where)
    citation = _text(data, "vessel.citation", where)
    notes = _text(data, "vessel.notes", where, required=False)
    units = _get(data, "units", where)
    for key in ("M", "D"):
        _text(data, f"units.{key}", where)
    for key, value in units.items():
        if not isinstance(value, str):
            raise LibraryError(f"{where}: units.{key} must be a string, got {value!r}")
    D_abs = D_sq = np.zeros((3, 3, 3))
    if form == "matrices":
        M = _matrix(_get(data, "model.M", where), "model.M", where)
        D = _matrix(_get(data, "model.D", where), "model.D", where)
        m_key = "model.M"
    elif form == "bis":
        M, D = _from_bis(_get(data, "bis", where), where)
        m_key = "bis.Mbis"
    else:
        M, D, D_abs, D_sq = _from_coefficients(_get(data, "coefficients", where), where)
        m_key = "coefficients (mass, Iz, xg and the added-mass derivatives)"
    try:
        Plant(M=M, D=D, D_abs=D_abs, D_sq=D_sq)
    except ValueError as exc:
        raise LibraryError(f"{where}: {m_key}: the inertia matrix {exc}") from None
    nominal = data.get("nominal", {})
    damping = nominal.get("damping", "linear")
    if damping not in _NOMINAL_DAMPING:
        raise LibraryError(
            f"{where}: nominal.damping must be one of {_NOMINAL_DAMPING}, got {damping!r}"
        )
    op = nominal.get("operating_point")
    if op is not None:
        if not isinstance(op, list) or len(op) != 3:
            raise LibraryError(
                f"{where}: nominal.operating_point must be 3 numbers (m/s, m/s, rad/s), "
                f"got {op!r}"
            )
        op = np.array([_number(v, "nominal.operating_point", where) for v in op])
    hull = wind = act = None
    if "dimensions" in data:
        hull = _section_object(HullBox, data, "dimensions", where, ("length", "beam", "draft"))
    if "wind" in data:
        wind = _section_object(WindCoefficients, data, "wind", where,
                               ("frontal_area", "lateral_area", "length"))
    if "thrust" in data:
        act = _section_object(Actuators, data, "thrust", where)
    layout = None
    underactuated = data["vessel"].get("underactuated", False)
    if not isinstance(underactuated, bool):
        raise LibraryError(f"{where}: vessel.underactuated must be true or false, "
                           f"got {underactuated!r}")
    if "thrusters" in data:
        if "thrust" in data:
            raise LibraryError(
                f"{where}: thrust: give either the per-axis [thrust] limits or a "
                "[[thrusters]] layout (whose force budget replaces them), not both")
        try:
            layout = parse_layout(data["thrusters"], underactuated=underactuated, name=name)
        except LayoutError as exc:
            raise LibraryError(f"{where}: {exc}") from None
        act = layout_thrust(layout)
    fields = data.get("assumed", {}).get("fields", [])
    if not isinstance(fields, list) or not all(isinstance(f, str) for f in fields):
        raise LibraryError(f"{where}: assumed.fields must be a list of strings, got {fields!r}")
    record = VesselRecord(
        name=name, title=title, citation=citation, notes=notes, form=form,
        units=dict(units), M=M, D=D, D_abs=D_abs, D_sq=D_sq,
        nominal_damping=damping, operating_point=op,
        hull=hull, wind=wind, actuators=act, assumed=tuple(fields), path=where,
        layout=layout,
    )
    try:
        record.vessel()
    except ValueError as exc:
        key = "nominal.operating_point" if damping == "operating-point" else "nominal.damping"
        hint = ("" if damping == "operating-point" else
                '; set [nominal] damping = "operating-point" with an operating_point '
                "where D(nu) is dissipative")
        raise LibraryError(f"{where}: {key}: {exc}{hint}") from None
    return record
