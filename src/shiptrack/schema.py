"""The scenario file's keys: names, types, defaults, units and checks.

This table is the single source of truth for what a scenario TOML may hold.
:mod:`shiptrack.scenario` validates against it and ``docs/scenarios.md``
documents every key in it (a test checks that the two agree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["Key", "KEYS", "ScenarioError", "check_value"]


class ScenarioError(ValueError):
    """Bad scenario input.  ``str(err)`` is one line naming the key or file."""

    def __init__(self, where: str, problem: str) -> None:
        self.where = where
        self.problem = problem
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class Key:
    """One scenario key.

    ``kind`` is one of ``float``, ``int``, ``str``, ``vec3`` (3 numbers),
    ``vec3s`` (a number or 3 numbers), ``mat3`` (3 numbers or a 3x3 nested list).
    ``low`` and ``high`` bound every number; ``strict`` makes ``low`` exclusive.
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

    def valid(self) -> str:
        """A phrase saying what values are valid, for error messages."""
        if self.choices:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        what = {
            "float": "a number",
            "int": "an integer",
            "str": "a string",
            "vec3": "a list of 3 numbers",
            "vec3s": "a number or a list of 3 numbers",
            "mat3": "a list of 3 numbers or a 3x3 nested list",
        }[self.kind]
        if self.low is not None:
            what += f" {'>' if self.strict else '>='} {self.low:g}"
        if self.high is not None:
            what += f" and <= {self.high:g}"
        if self.kind != "str":
            what += " (finite)"
        return what + (f", in {self.unit}" if self.unit else "")


def _k(name, kind, default, unit, doc, **kw) -> Key:
    return Key(name, kind, default, unit, doc, **kw)


REFERENCE_TYPES = ("paper", "sinusoid", "line")

KEYS: dict[str, Key] = {
    k.name: k
    for k in [
        _k("meta.name", "str", "", "", "Scenario name, for labels."),
        _k("meta.description", "str", "", "", "One-line description."),
        _k("vessel.preset", "str", "monohull-32m", "",
           "Preset vessel; `m` and `d`, when given, replace its inertia and damping.",
           choices=("monohull-32m", "monohull-32m-ocr")),
        _k("vessel.m", "mat3", None, "kg, kg, kg m^2",
           "Inertia incl. added mass: [m11, m22, m33] or a symmetric 3x3 matrix.",
           low=0.0, strict=True),
        _k("vessel.d", "mat3", None, "kg/s, kg/s, kg m^2/s",
           "Linear damping: [d11, d22, d33] or a 3x3 matrix.", low=0.0, strict=True),
        _k("reference.type", "str", "paper", "",
           '"paper": [10 sin 0.3t, 10 cos 0.3t, 0.5 sin 0.3t]; "sinusoid": '
           "offset + amplitude sin(omega t + phase) per axis; "
           '"line": start + velocity t.', choices=REFERENCE_TYPES),
        _k("reference.amplitude", "vec3s", 0.0, "m, m, rad", "Sinusoid amplitude."),
        _k("reference.omega", "vec3s", 0.0, "rad/s", "Sinusoid angular frequency."),
        _k("reference.phase", "vec3s", 0.0, "rad", "Sinusoid phase."),
        _k("reference.offset", "vec3s", 0.0, "m, m, rad", "Sinusoid offset."),
        _k("reference.start", "vec3", [0.0, 0.0, 0.0], "m, m, rad", "Line pose at t = 0."),
        _k("reference.velocity", "vec3", [0.0, 0.0, 0.0], "m/s, m/s, rad/s",
           "Line velocity, earth frame."),
        _k("controller.k2", "float", -3e6, "1/s (scalar gain of eq 17)",
           "Gain, k = C_f^-1 k2. Must be < 0 to converge; >= 0 is accepted to "
           "show the paper's sign erratum."),
        _k("controller.feedback", "str", "output", "",
           '"output": filter (24)-(25), position and heading only; '
           '"full-state": filter (12) with the true velocity.',
           choices=("output", "full-state")),
        _k("initial.eta", "vec3", [5.0, 5.0, 0.5], "m, m, rad", "Initial pose [x, y, psi]."),
        _k("initial.nu", "vec3", [0.0, 0.0, 0.0], "m/s, m/s, rad/s",
           "Initial body velocity [u, v, r]."),
        _k("disturbance.magnitude", "vec3s", 0.0, "N, N, N m",
           "Bound of the uniform random body-frame force per axis; 0 means none.",
           low=0.0),
        _k("disturbance.hold", "float", 0.1, "s", "Hold time of each random draw.",
           low=0.0, strict=True),
        _k("disturbance.seed", "int", 0, "", "Seed of the disturbance stream.", low=0),
        _k("simulation.t_final", "float", 60.0, "s", "End time.", low=0.0, strict=True,
           high=1e6),
        _k("simulation.rtol", "float", 1e-8, "", "Relative tolerance.",
           low=1e-14, high=0.1),
        _k("simulation.atol", "float", 1e-10, "", "Absolute tolerance.",
           low=0.0, strict=True, high=1.0),
        _k("simulation.output_dt", "float", 0.01, "s",
           "Spacing of output samples; the output always holds 0 and t_final.",
           low=0.0, strict=True),
        _k("simulation.method", "str", "BDF", "", "solve_ivp method.",
           choices=("LSODA", "BDF", "Radau", "RK45", "DOP853")),
        _k("simulation.filter_form", "str", "auto", "",
           'Filter realisation: "xi" (literal eq 25), "theta" (well-conditioned '
           'theta = Atan f), or "auto" (xi for output feedback with |k2| <= 100).',
           choices=("auto", "theta", "xi")),
        _k("simulation.divergence_bound", "float", 1e4, "m",
           "End the run as diverged past this position error.", low=0.0, strict=True),
        _k("simulation.max_step", "float", math.inf, "s",
           "Largest integrator step (inf: none).", low=0.0, strict=True),
        _k("report.settle_position", "float", 0.05, "m",
           "Band for the x and y settling times.", low=0.0, strict=True),
        _k("report.settle_heading", "float", 0.01, "rad",
           "Band for the psi settling time.", low=0.0, strict=True),
        _k("report.transient", "float", 20.0, "s",
           "Peak errors after this time are reported as peak_error_after_transient.",
           low=0.0),
    ]
}


def _number(key: Key, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
    if key.kind == "int":
        if not isinstance(value, int):
            raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
    elif not math.isfinite(value) and not (key.name == "simulation.max_step" and value == math.inf):
        raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
    low_bad = key.low is not None and (value <= key.low if key.strict else value < key.low)
    high_bad = key.high is not None and value > key.high
    if low_bad or high_bad:
        raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
    return value


def check_value(key: Key, value: Any) -> Any:
    """Validate one value against its key; return it normalised (lists as lists)."""
    if key.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
        if key.choices and value not in key.choices:
            raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
        return value
    if key.kind in ("float", "int"):
        return _number(key, value)
    if key.kind == "vec3s" and not isinstance(value, list):
        return [float(_number(key, value))] * 3
    if key.kind == "mat3" and isinstance(value, list) and value and all(
        isinstance(row, list) for row in value
    ):
        if len(value) != 3 or any(len(row) != 3 for row in value):
            raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
        probe = Key(key.name, "float", None, key.unit, "")
        return [[float(_number(probe, v)) for v in row] for row in value]
    if not isinstance(value, list) or len(value) != 3:
        raise ScenarioError(key.name, f"expected {key.valid()}, got {value!r}")
    return [float(_number(key, v)) for v in value]


def markdown_table() -> str:
    """The key reference table of ``docs/scenarios.md`` (kept in sync by a test)."""
    lines = ["| key | type | default | unit | valid | meaning |", "|---|---|---|---|---|---|"]
    for key in KEYS.values():
        default = "(from preset)" if key.default is None else repr(key.default)
        default = default.replace("'", '"')
        lines.append(
            f"| `{key.name}` | {key.kind} | `{default}` | {key.unit or '-'} | "
            f"{key.valid()} | {key.doc} |"
        )
    return "\n".join(lines) + "\n"
