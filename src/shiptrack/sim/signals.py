"""One vocabulary of output signals for both loops: names, units and meanings.

Every column that :meth:`SimulationResult.columns` (continuous loop) or
:meth:`SampledResult.columns` (sampled-data loop) writes is an entry of
:data:`SIGNALS`.  A name means the same thing, in the same unit, in both loops.
Signals that only one loop has say so in their ``long_name`` and ``loops``; a
loop never writes a column for a signal it does not have (no NaN columns).

The units are SI, with angles in radians (CF-style ``units`` strings), so the
same table labels the CSV header documentation, the NetCDF variables and the
pandas attributes.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Signal", "SIGNALS", "CONTINUOUS", "SAMPLED", "units_of", "markdown_table",
           "signal", "THRUSTER_FAMILIES"]

CONTINUOUS, SAMPLED = "continuous", "sampled"
_BOTH = frozenset({CONTINUOUS, SAMPLED})
_C, _S = frozenset({CONTINUOUS}), frozenset({SAMPLED})


@dataclass(frozen=True)
class Signal:
    """One output signal.

    Attributes
    ----------
    units : str
        SI unit (CF-style string: ``"m"``, ``"rad s-1"`` is written ``"rad/s"``).
    long_name : str
        What it is, in words.
    loops : frozenset of str
        The loops that have it: ``"continuous"``, ``"sampled"`` or both.
    """

    units: str
    long_name: str
    loops: frozenset[str] = _BOTH


def _axes(prefix: str, suffixes: tuple[str, ...], units: tuple[str, ...], what: str,
          loops: frozenset[str] = _BOTH) -> dict[str, Signal]:
    names = ("north x", "east y", "heading psi")
    return {
        f"{prefix}{s}": Signal(u, f"{what}, {n}", loops)
        for s, u, n in zip(suffixes, units, names, strict=True)
    }


_XYPSI = ("m", "m", "rad")
_FORCE = ("N", "N", "N m")

#: Every output signal, in column order.
SIGNALS: dict[str, Signal] = {
    "t": Signal("s", "time"),
    **_axes("", ("x", "y", "psi"), _XYPSI, "pose eta (psi continuous, not wrapped)"),
    "u": Signal("m/s", "body velocity nu, surge"),
    "v": Signal("m/s", "body velocity nu, sway"),
    "r": Signal("rad/s", "body velocity nu, yaw rate"),
    **_axes("", ("x_d", "y_d", "psi_d"), _XYPSI, "reference pose eta_d"),
    **_axes("", ("e_x", "e_y", "e_psi"), _XYPSI,
            "tracking error eta - eta_d (e_psi wrapped to [-pi, pi))"),
    **_axes("", ("theta_x", "theta_y", "theta_psi"), ("rad",) * 3,
            "filter variable theta = Atan(f) (eqs 9, 12)"),
    "tau_u": Signal("N", "force applied to the hull, body frame, surge"),
    "tau_v": Signal("N", "force applied to the hull, body frame, sway"),
    "tau_r": Signal("N m", "moment applied to the hull, body frame, yaw"),
    "tau_env_u": Signal("N", "environmental force (disturbance tau_w), body frame, surge"),
    "tau_env_v": Signal("N", "environmental force (disturbance tau_w), body frame, sway"),
    "tau_env_r": Signal("N m", "environmental moment (disturbance tau_w), body frame, yaw"),
    # continuous loop only
    **_axes("", ("xi_x", "xi_y", "xi_psi"), ("rad",) * 3,
            "output-feedback filter state xi = theta - k2 e of eq (25) (continuous loop only)",
            _C),
    "V": Signal("1", "Lyapunov function of eq (13), mixed units (continuous loop only)", _C),
    # sampled-data loop only
    "x_meas": Signal("m", "GNSS north position received at the tick; NaN: none "
                     "(sampled loop only)", _S),
    "y_meas": Signal("m", "GNSS east position received at the tick; NaN: none "
                     "(sampled loop only)", _S),
    "psi_meas": Signal("rad", "compass heading received at the tick, wrapped; NaN: none "
                       "(sampled loop only)", _S),
    "r_meas": Signal("rad/s", "gyro yaw rate received at the tick; NaN: none (sampled loop "
                     "only, written when the run has a gyro)", _S),
    **_axes("", ("x_used", "y_used", "psi_used"), _XYPSI,
            "pose the controller used (measured or predicted) (sampled loop only)", _S),
    "tau_cmd_u": Signal("N", "commanded force, body frame, surge (sampled loop only)", _S),
    "tau_cmd_v": Signal("N", "commanded force, body frame, sway (sampled loop only)", _S),
    "tau_cmd_r": Signal("N m", "commanded moment, body frame, yaw (sampled loop only)", _S),
    "current_x": Signal("m/s", "earth-frame current, north (sampled loop only)", _S),
    "current_y": Signal("m/s", "earth-frame current, east (sampled loop only)", _S),
    # a vessel with a [[thrusters]] layout (docs/thrusters.md): tau_cmd is the demand,
    # tau the force the thrusters deliver
    "tau_alloc_u": Signal("N", "allocated force B(alpha_c) f_c of the allocator's commands, "
                          "surge (sampled loop only, with a thruster layout)", _S),
    "tau_alloc_v": Signal("N", "allocated force B(alpha_c) f_c of the allocator's commands, "
                          "sway (sampled loop only, with a thruster layout)", _S),
    "tau_alloc_r": Signal("N m", "allocated moment B(alpha_c) f_c of the allocator's commands, "
                          "yaw (sampled loop only, with a thruster layout)", _S),
    "alloc_err_u": Signal("N", "allocation error tau_cmd - tau_alloc, surge (sampled loop only, "
                          "with a thruster layout)", _S),
    "alloc_err_v": Signal("N", "allocation error tau_cmd - tau_alloc, sway (sampled loop only, "
                          "with a thruster layout)", _S),
    "alloc_err_r": Signal("N m", "allocation error tau_cmd - tau_alloc, yaw (sampled loop only, "
                          "with a thruster layout)", _S),
    "power": Signal("W", "shaft power of all thrusters at the tick, sum of 2 pi K_Q |n|^3 "
                    "(sampled loop only, with a thruster layout)", _S),
    # one column per thruster k = 1, 2, ... in the layout's order (stats["thrusters"])
    "thrust_cmd_<k>": Signal("N", "thrust the allocator commands of thruster k (sampled loop "
                             "only, with a thruster layout)", _S),
    "angle_cmd_<k>": Signal("rad", "angle the allocator commands of thruster k (sampled loop "
                            "only, with a thruster layout)", _S),
    "thrust_<k>": Signal("N", "thrust K_T n|n| of thruster k at the tick (sampled loop only, "
                         "with a thruster layout)", _S),
    "shaft_speed_<k>": Signal("rev/s", "shaft speed n of thruster k at the tick (sampled loop "
                              "only, with a thruster layout)", _S),
    "angle_<k>": Signal("rad", "angle of thruster k at the tick, from x towards y (0: fixed "
                        "thruster; sampled loop only, with a thruster layout)", _S),
    "power_<k>": Signal("W", "shaft power 2 pi K_Q |n|^3 of thruster k at the tick (sampled "
                        "loop only, with a thruster layout)", _S),
}

#: The per-thruster families of :data:`SIGNALS` (``thrust_<k>`` names ``thrust_1``, ...).
THRUSTER_FAMILIES = tuple(name[:-4] for name in SIGNALS if name.endswith("_<k>"))


def signal(name: str) -> Signal:
    """The :class:`Signal` of a column name; ``thrust_3`` is the family ``thrust_<k>``."""
    if name in SIGNALS:
        return SIGNALS[name]
    head, _, k = name.rpartition("_")
    if head in THRUSTER_FAMILIES and k.isdigit() and int(k) >= 1:
        return SIGNALS[f"{head}_<k>"]
    raise KeyError(f"{name!r} is not a signal; valid: {', '.join(SIGNALS)}")


def units_of(names) -> dict[str, str]:
    """``{name: units}`` for the given signal names, in their order."""
    return {name: signal(name).units for name in names}


def markdown_table() -> str:
    """The column table of ``docs/scenarios.md`` (generated; a test checks it is there)."""
    rows = ["| column | unit | loops | meaning |", "|---|---|---|---|"]
    for name, sig in SIGNALS.items():
        loops = "both" if sig.loops == _BOTH else next(iter(sig.loops))
        rows.append(f"| `{name}` | {sig.units} | {loops} | {sig.long_name} |")
    return "\n".join(rows) + "\n"
