"""Stored tuned gains: ``controller.tuning = "tuned"`` (issue 18, item 1).

``shiptrack tune`` (:mod:`shiptrack.studies.tune`) finds a controller's free
parameters by the stated cost of ``docs/tuning.md``; ``scripts/tune_builtins.py``
runs it for every built-in scenario and controller that ``shiptrack compare``
covers and stores the result as package data, one file per scenario:
``shiptrack/tuned/<scenario>.json`` (format :data:`FORMAT`)::

    {"format": "shiptrack-tuned/1", "scenario": "realistic-monohull",
     "fingerprint": "<sha256 of the scenario's keys but the controller's>",
     "controllers": {"pd-fullstate": {"gains": {"controller.bandwidth": [...], ...},
                                      "command": "shiptrack tune ...", "seeds": {...},
                                      "cost": {...}, "held_out": {...}}, ...}}

A scenario reads them with ``controller.tuning = "tuned"``: the entry of its
``meta.name`` and controller name (:func:`controller_name`, the names of
``shiptrack controllers``) whose fingerprint (:func:`fingerprint`: every key but
the controller's own, the seeds and the output settings) equals the scenario's,
so that a user's scenario with the same name but other contents never picks up
gains tuned for another problem.  Its ``gains`` replace the scenario's values of
those keys (:data:`TUNED_KEYS`).  Where there is none, :func:`apply` refuses
naming ``controller.tuning`` and saying how to tune.
"""

from __future__ import annotations

import hashlib
import json
import math
from functools import lru_cache
from importlib import resources
from typing import Any

from shiptrack.io.schema import ScenarioError

__all__ = ["FORMAT", "TUNED_KEYS", "controller_name", "fingerprint", "stored", "entry",
           "apply", "ran_gains", "MISSING"]

#: Format tag of a stored file.
FORMAT = "shiptrack-tuned/1"
#: The keys a stored entry may set: the free parameters of the laws and observers.
TUNED_KEYS = ("controller.k2", "controller.rate", "controller.bandwidth", "controller.damping",
              "observer.bandwidth", "nmpc.error_scale", "nmpc.velocity_scale",
              "nmpc.force_scale", "nmpc.terminal_weight")
#: How to get tuned gains where none are stored.
MISSING = ('run `shiptrack tune SCENARIO --controller NAME --out DIR` and set the keys it '
           'writes, or `shiptrack compare --tune`; or set controller.tuning = "bandwidth" '
           '(the rule of docs/baselines.md) or "scenario"')
#: Keys left out of the fingerprint: the controller's own (what tuning chooses), the seeds
#: (the tuning draws its own), what names or records the run, and how it is output.
_NOT_FINGERPRINTED = ("controller.", "observer.", "nmpc.", "meta.")
_NOT_FINGERPRINTED_KEYS = ("vessel.name", "simulation.method", "simulation.engine",
                           "simulation.output_dt")


def controller_name(cfg: dict[str, Any]) -> str:
    """The ``shiptrack controllers`` name of a scenario's law and observer.

    ``atan-output`` (the atan law; the sampled loop is output feedback),
    ``atan-fullstate``, ``<law>-fullstate`` without an observer, else
    ``<observer>-<law>`` (``highgain`` for ``"high-gain"``), ``ekf-nmpc``.
    """
    kind, obs = cfg["controller.type"], cfg["observer.type"]
    if kind == "atan":
        return "atan-fullstate" if cfg["controller.feedback"] == "full-state" \
            and cfg["simulation.loop"] == "continuous" else "atan-output"
    if obs == "none":
        return f"{kind}-fullstate"
    return f"{'highgain' if obs == 'high-gain' else obs}-{kind}"


def _canon(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _canon(v) for k, v in sorted(x.items())}
    if isinstance(x, (list, tuple)):
        return [_canon(v) for v in x]
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    return repr(f) if not math.isfinite(f) else f


def fingerprint(cfg: dict[str, Any]) -> str:
    """SHA-256 of the scenario's keys but the controller's, the seeds and the output's.

    Only keys whose value differs from the schema's default count, so that a key added
    to the schema later (at a default that changes nothing) keeps the stored gains.
    """
    from shiptrack.io.schema import KEYS

    keep = {k: v for k, v in cfg.items()
            if not k.startswith(_NOT_FINGERPRINTED) and k not in _NOT_FINGERPRINTED_KEYS
            and not k.endswith(".seed")
            and (k not in KEYS or _canon(v) != _canon(KEYS[k].default))}
    text = json.dumps(_canon(keep), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


@lru_cache(maxsize=32)
def _read(name: str) -> str | None:
    try:
        path = resources.files("shiptrack").joinpath("tuned", f"{name}.json")
        return path.read_text() if path.is_file() else None
    except (OSError, ValueError):
        return None


def stored(name: str) -> dict[str, Any] | None:
    """The stored file of built-in scenario ``name`` (None: none stored)."""
    if not name or "/" in name or "\\" in name or name.startswith("."):
        return None
    text = _read(name)
    if text is None:
        return None
    data = json.loads(text)
    if data.get("format") != FORMAT:
        raise ValueError(f"shiptrack/tuned/{name}.json: format {data.get('format')!r}, "
                         f"expected {FORMAT!r}")
    return data


def entry(cfg: dict[str, Any], name: str | None = None) -> dict[str, Any] | None:
    """The stored entry for this scenario and controller (``name``: from ``cfg``), or None.

    None when no file is stored for ``meta.name``, its fingerprint differs from
    the scenario's (another problem under the same name), or it holds no entry
    for the controller.
    """
    data = stored(str(cfg.get("meta.name") or ""))
    if data is None or data.get("fingerprint") != fingerprint(cfg):
        return None
    return (data.get("controllers") or {}).get(name or controller_name(cfg))


def apply(cfg: dict[str, Any]) -> dict[str, Any]:
    """Set ``cfg``'s tuned keys from the stored entry; return the gains set.

    Raises
    ------
    ScenarioError
        Naming ``controller.tuning`` where no gains are stored for this scenario
        and controller, and saying how to get them (:data:`MISSING`).
    """
    name = controller_name(cfg)
    got = entry(cfg, name)
    if got is None:
        scen = cfg.get("meta.name") or "this scenario"
        raise ScenarioError("controller.tuning", f'"tuned": no stored gains for {name} on '
                            f"{scen!s:.60} (stored gains cover the built-in scenarios as "
                            f"shipped); {MISSING}")
    gains = dict(got["gains"])
    for key, value in gains.items():
        if key not in TUNED_KEYS:
            raise ValueError(f"stored gains of {name}: key {key!r} is not one of {TUNED_KEYS}")
        cfg[key] = value
    return gains


def ran_gains(cfg: dict[str, Any]) -> dict[str, Any]:
    """The free parameters a loaded scenario's controller runs with (its recorded config).

    The atan law: ``controller.k2`` and ``controller.rate`` (sampled loop); PD, PID,
    backstepping: ``controller.bandwidth`` and ``controller.damping``; NMPC: its
    ``nmpc.*`` weights and horizon; LOS path following: its ``guidance.*`` gains;
    with an observer also ``observer.bandwidth``.
    """
    kind = cfg["controller.type"]
    sampled = cfg["simulation.loop"] == "sampled"
    if kind == "atan":
        keys = ["controller.k2"] + (["controller.rate"] if sampled else [])
    elif kind == "los":
        keys = ["guidance.law", "guidance.lookahead", "guidance.kappa", "guidance.gamma",
                "guidance.heading_bandwidth", "guidance.speed_bandwidth"]
    elif kind == "nmpc":
        keys = ["nmpc.horizon", "nmpc.error_scale", "nmpc.velocity_scale", "nmpc.force_scale",
                "nmpc.terminal_weight"]
    else:
        keys = ["controller.bandwidth", "controller.damping"]
    if cfg.get("observer.type", "none") != "none":
        keys.append("observer.bandwidth")
    return {k: _canon(cfg[k]) for k in keys}
