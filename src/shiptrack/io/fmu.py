"""``shiptrack export-fmu``: a scenario's plant or controller as an FMI 2.0 co-simulation FMU.

:func:`export_fmu` writes, with pythonfmu's builder, an FMU whose Python is
:mod:`shiptrack.io.fmu_slaves` (the readable sampled loop's own functions): the
scenario's resolved keys go into its resources, its model description carries the
units and meanings of the signal vocabulary (:mod:`shiptrack.sim.signals`) and the
outputs' ``InitialUnknowns`` (fmpy's validation passes).  The FMU needs a host that
can start Python with shiptrack and pythonfmu installed (fmpy, a Python master):
it is not a self-contained C FMU (``docs/fmi.md``).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["export_fmu", "gain_keys", "BLOCKS", "LAYOUT_BLOCKS", "FMI_MISSING"]

#: The blocks an FMU can hold: ``block: (class in fmu_slaves, what it is)``.
BLOCKS = {
    "plant": ("PlantSlave", "the vessel with its environment, actuators and sensors (noise on, "
              "the scenario's seeds): inputs tau_cmd, outputs eta, nu, the applied force and "
              "the measurements"),
    "controller": ("ControllerSlave", "the controller with its observer: inputs the measured "
                   "position and heading and the reference, output the commanded tau, "
                   "parameters the gains"),
}
#: The blocks' descriptions with a thruster layout (``{r}``: the number of thrusters): the
#: allocator is the controller's, the thrusters' dynamics the plant's (docs/fmi.md).
LAYOUT_BLOCKS = {
    "plant": ("the vessel with its environment, its {r} thrusters (shaft and angle dynamics) "
              "and sensors (noise on, the scenario's seeds): inputs the per-thruster commands "
              "thrust_cmd_k and angle_cmd_k, outputs eta, nu, the delivered force, each "
              "thruster's thrust, shaft speed, angle, power and energy, and the measurements"),
    "controller": ("the controller with its observer and the thrust allocation: inputs the "
                   "measured position and heading and the reference, outputs the demand "
                   "tau_cmd and the allocator's commands thrust_cmd_k and angle_cmd_k to the "
                   "{r} thrusters, parameters the gains"),
}
#: References the FMU's script holds to its own module dict: the instantiations one
#: process may make (pythonfmu 0.7.0's shim drops one reference per instantiation).
KEEP_REFERENCES = 100_000
FMI_MISSING = ("export-fmu needs pythonfmu (and fmpy to check or run the FMU): "
               "pip install 'shiptrack[fmi]'")

#: The gains each built-in controller type exposes as FMU parameters.
_CONTROLLER_GAINS = {
    "atan": ("controller.k2",),
    "pd": ("controller.bandwidth", "controller.damping"),
    "pid": ("controller.bandwidth", "controller.damping"),
    "backstepping": ("controller.bandwidth", "controller.damping"),
    "nmpc": ("nmpc.terminal_weight", "nmpc.force_scale", "nmpc.error_scale",
             "nmpc.velocity_scale"),
}
_OBSERVER_GAINS = {
    "passive": ("observer.bandwidth", "observer.k2", "observer.k3", "observer.k4"),
    "ekf": ("observer.bandwidth",),
    "high-gain": ("observer.bandwidth",),
}


def gain_keys(flat: dict[str, Any]) -> list[tuple[str, int | None, str, str]]:
    """The controller FMU's parameters: ``(key, component or None, unit, meaning)``.

    The scenario keys of the controller's and the observer's gains (a 3-vector
    gives one parameter per component, ``key[1]``..``key[3]``); a plugin's numeric
    ``controller.params.*`` / ``observer.params.*`` keys.
    """
    from shiptrack.io.schema import KEYS

    keys = list(_CONTROLLER_GAINS.get(flat.get("controller.type", "atan"), ()))
    keys += _OBSERVER_GAINS.get(flat.get("observer.type", "none"), ())
    keys += sorted(k for k in flat if k.startswith(("controller.params.", "observer.params.")))
    out: list[tuple[str, int | None, str, str]] = []
    for key in keys:
        value = flat.get(key)
        spec = KEYS.get(key)
        unit = spec.unit if spec is not None and spec.unit not in ("", "-") else "1"
        doc = spec.doc if spec is not None else f"plugin parameter {key}"
        if isinstance(value, bool) or value is None:
            continue
        if isinstance(value, (int, float)):
            out.append((key, None, unit, doc))
        elif isinstance(value, (list, tuple)) and len(value) == 3 and all(
                isinstance(v, (int, float)) for v in value):
            units = [u.strip() for u in unit.split(",")] if "," in unit else [unit] * 3
            out.extend((key, i, units[i] or "1", f"{doc} (component {i + 1})")
                       for i in range(3))
    return out


def _plain(value: Any) -> Any:
    """A scenario value as JSON (numpy scalars and arrays as numbers and lists)."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value  # inf and nan: JSON's Infinity and NaN, which json reads back


def export_fmu(source: str | Path, block: str, out: str | Path,
               overrides: dict[str, Any] | list[str] | None = None) -> Path:
    """Write the ``block`` (``"plant"`` or ``"controller"``) of a scenario as an FMU at ``out``.

    Parameters
    ----------
    source : str or Path
        A built-in scenario name or a ``.toml`` file, as for
        :func:`~shiptrack.io.scenario.load_scenario`: a sampled-data scenario
        (``simulation.loop = "sampled"``), with per-axis actuators or a thruster
        layout (``[[thrusters]]``: the allocator goes into the controller FMU, the
        thrusters' dynamics into the plant FMU, :data:`LAYOUT_BLOCKS`).
    block : {"plant", "controller"}
    out : path
        The ``.fmu`` file to write (replaced if it exists).
    overrides : dict or list of str, optional
        As for ``load_scenario``; stored in the FMU with the scenario's text, which the
        FMU loads again (so it builds exactly the blocks ``load_scenario`` builds).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ValueError
        For an unknown block or a scenario that is not sampled.
    ScenarioError
        For a bad scenario (as ``load_scenario``).
    ImportError
        Without pythonfmu (:data:`FMI_MISSING`).
    """
    from shiptrack.io.scenario import (
        _overrides,
        builtin_names,
        builtin_text,
        load_scenario,
        read_toml_file,
    )

    if block not in BLOCKS:
        raise ValueError(f"block must be one of {', '.join(BLOCKS)}, got {block!r}")
    scenario = load_scenario(source, overrides)
    setup = scenario.sampled
    if setup is None:
        raise ValueError("scenario: an FMU holds a block of the sampled-data loop; set "
                         "simulation.loop = \"sampled\"")
    try:
        from pythonfmu import FmuBuilder
    except ImportError as exc:
        raise ImportError(FMI_MISSING) from exc
    from shiptrack.blocks import inputs_of
    from shiptrack.io.fmu_slaves import CONFIG_FILE, HOST_NOTE, SCENARIO_FILE
    from shiptrack.provenance import version

    extra = {k: _plain(v) for k, v in _overrides(overrides).items()}
    if str(source) in builtin_names():
        text = builtin_text(str(source))
        extra.setdefault("meta.name", str(source))
    else:
        path = Path(source)
        text = read_toml_file(path)
        vessel_file = scenario.config.get("vessel.file")
        if isinstance(vessel_file, str) and vessel_file and "vessel.file" not in extra:
            extra["vessel.file"] = str(Path(vessel_file).resolve())  # relative to the file
    flat = {k: _plain(v) for k, v in scenario.config.items() if v is not None}
    out = Path(out)
    cls, what = BLOCKS[block]
    thrusters = setup.thrusters
    if thrusters is not None:
        what = LAYOUT_BLOCKS[block].format(r=len(thrusters.names))
    name = "".join(p.capitalize() for p in str(scenario.name).replace("_", "-").split("-"))
    model_name = f"Shiptrack{name}{block.capitalize()}"
    config = {
        "overrides": extra, "block": block, "model_name": model_name,
        "period": float(setup.controller.period), "t_final": float(setup.options.t_final),
        "gyro": setup.sensors.gyro is not None,
        "state_inputs": setup.observer is None and inputs_of(setup.controller) == "state",
        "thrusters": None if thrusters is None else list(thrusters.names),
        "thruster_angles": (None if thrusters is None
                            else [float(a) for a in thrusters.initial_state().angle]),
        "gains": [[key, index, unit, doc, float(flat[key] if index is None else flat[key][index])]
                  for key, index, unit, doc in gain_keys(flat)] if block == "controller" else [],
        "shiptrack_version": version(),
        "description": (f"shiptrack {block} of scenario {scenario.name}: {what}. "
                        f"Step it at the controller period {setup.controller.period:g} s. "
                        + HOST_NOTE),
    }
    with tempfile.TemporaryDirectory(prefix="shiptrack-fmu-") as tmp:
        folder = Path(tmp)
        script = folder / f"{model_name}.py"
        script.write_text(
            f'"""shiptrack {block} FMU of {scenario.name} (generated by shiptrack export-fmu)."""'
            f"\n\nfrom shiptrack.io.fmu_slaves import {cls} as _Base\n\n"
            "# pythonfmu's shim (0.7.0, findClass) releases a borrowed reference to this\n"
            "# module's dict on each instantiation, so a second instance in one process\n"
            "# finds the dict freed; these references keep it alive.\n"
            f"_KEEP_GLOBALS = [globals()] * {KEEP_REFERENCES}\n\n\n"
            f"class {model_name}(_Base):\n    \"\"\"{what}.\"\"\"\n",
            encoding="utf-8")
        resources = folder / "files"
        resources.mkdir()
        (resources / CONFIG_FILE).write_text(json.dumps(config, indent=1), encoding="utf-8")
        (resources / SCENARIO_FILE).write_text(text, encoding="utf-8")
        docs = folder / "documentation"
        docs.mkdir()
        (docs / "index.html").write_text(
            f"<html><body><h1>{model_name}</h1><p>{config['description']}</p>"
            "<p>See shiptrack's docs/fmi.md.</p></body></html>\n", encoding="utf-8")
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.exists():
            out.unlink()
        built = FmuBuilder.build_FMU(script, dest=out,
                                     project_files=[resources / CONFIG_FILE,
                                                    resources / SCENARIO_FILE],
                                     documentation_folder=docs)
    return Path(built)
