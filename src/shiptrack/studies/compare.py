"""``shiptrack compare``: several controllers on one scenario, the same seeds, paired statistics.

Each controller name of :data:`CONTROLLERS` is a documented set of scenario
overrides, so that a comparison row is exactly the ``shiptrack run`` of the
scenario with those overrides (and the row's seeds) given as ``--set``: every run
is built by :func:`shiptrack.load_scenario` from the same source, the user's
``--set`` overrides, the controller's overrides and the seed keys, and nothing
else.

Seeds.  Seed ``k`` of every controller is the same set of seed keys, so the
runs are paired:

* a sampled-data scenario reseeds every random block it has (GNSS, compass,
  gyro, Gauss-Markov current, wind, waves, the random force), as
  :func:`shiptrack.monte_carlo` does: key ``K`` of seed ``k`` is
  ``derive_key_seeds(batch_seed, n, [K])[K][k]``
  (:func:`shiptrack.seeds.derive_key_seeds`);
* a continuous scenario with the random held force reseeds ``disturbance.seed``
  the same way (a per-key seed fits a TOML integer, so the row repeats alone
  with ``--set disturbance.seed=...``);
* a scenario without randomness (no random block: ``paper-fig1``) runs once per
  controller, whatever ``seeds`` says, and the result says so;
* without ``seeds`` every controller runs once on the scenario's own seeds.

Statistics (:func:`intervals`, :func:`paired`).  Over the runs that ended
``ok`` (the others are counted, with their seeds, as the controller's failure
rate): the mean and its 95 % confidence interval ``mean +- t(0.975, n - 1) s /
sqrt(n)`` (Student's t, ``s`` the sample standard deviation); and the paired
differences ``d_k = metric(controller, seed k) - metric(reference, seed k)`` over
the seeds where both ended ``ok``, with the same interval, and ``d`` as a
percentage of the reference's mean over those seeds where that mean is above the
physical floor of the unit (:mod:`shiptrack.studies.rules`).

Report (:mod:`shiptrack.studies.compare_report`).  The full-state names
(``*-fullstate``) are oracles: they see the true velocity.  They are reported
in a section of their own (``group`` in ``comparison.csv``), with their own
verdict and count, never pooled with the output-feedback controllers.  The reference is
``atan-output`` (the paper's design) when it is compared, else the first name.
A scenario without randomness has one exact run: its "interval" is the value.

Runs go through the compiled batch (:func:`shiptrack.simulate_batch`) when the
compiled loop covers them (every built-in sampled-data controller and
observer); the others run one by one through :func:`shiptrack.simulate` (the
continuous full-state laws, which are readable only).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shiptrack.atomic import atomic_write
from shiptrack.io.schema import ScenarioError
from shiptrack.seeds import derive_key_seeds
from shiptrack.studies import rules

__all__ = [
    "ControllerSpec", "CONTROLLERS", "REFERENCE", "Comparison", "controller_names", "spec_of",
    "check_actuation", "law_of", "underactuated_vessel",
    "check_names", "seed_plan", "build_scenarios", "compare", "run_compare", "intervals", "paired",
    "markdown", "write_figures", "pareto_points", "pareto_figure", "VERDICT_METRICS", "MAX_SEEDS",
    "LOWER_IS_BETTER", "MIN_EFFECT_PCT", "FIXED_TUNING", "TUNE_BUDGET", "controller_overrides",
]

#: The paper's design, the reference of the paired differences.
REFERENCE = "atan-output"
#: Most seeds per controller.
MAX_SEEDS = 10_000
#: Smallest difference the verdict calls a win or loss, in percent of the reference's mean
#: (of the unit's floor below it): :mod:`shiptrack.studies.rules`.
MIN_EFFECT_PCT = rules.MIN_EFFECT_PCT
#: Every metric of the registry is a cost: less error, less force, less wear.
LOWER_IS_BETTER = True
#: The metric columns the verdict judges (always defined for a run that ended ok).  The
#: errors and forces are read over the same window, after report.transient (``rms_e``,
#: ``rms_tau_late``, ``peak_tau_late``, ``tv_command_late``); the IAE and ``peak_tau``
#: (the whole-run peak force) read the whole run, and the tables say so.
VERDICT_METRICS = (
    "rms_e_x_m", "rms_e_y_m", "rms_e_psi_rad",
    "iae_x_m_s", "iae_y_m_s", "iae_psi_rad_s",
    "rms_tau_late_u_N", "rms_tau_late_v_N", "rms_tau_late_r_N_m",
    "peak_tau_late_u_N", "peak_tau_late_v_N", "peak_tau_late_r_N_m",
    "peak_tau_u_N", "peak_tau_v_N", "peak_tau_r_N_m",
    "tv_command_late_u_N", "tv_command_late_v_N", "tv_command_late_r_N_m",
)

_BOTH = ("continuous", "sampled")


@dataclass(frozen=True)
class ControllerSpec:
    """One controller name of ``shiptrack compare``.

    Attributes
    ----------
    name : str
        The name on the command line.
    overrides : dict
        The scenario keys it sets (``{"controller.type": "pd", ...}``).
    description : str
        What it is, in words.
    loops : tuple of str
        The loops it applies to: ``"continuous"`` and/or ``"sampled"``.
    why_not : str
        Why it does not apply to the other loop (empty when it applies to both).
    """

    name: str
    overrides: dict[str, Any]
    description: str
    loops: tuple[str, ...] = _BOTH
    why_not: str = ""

    def set_args(self) -> list[str]:
        """The overrides as ``--set`` arguments (``controller.type="pd"``)."""
        return [f"{k}={_toml(v)}" for k, v in self.overrides.items()]


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


_OBSERVER_WHY = ("an observer is a sampled-data notion (it is fed by the GNSS and compass of "
                 "the sampled loop); the continuous loop gives a full-state law the exact state")


_NMPC_WHY = ("NMPC is a sampled-data law: it solves one optimal-control problem per "
             "controller period, with the thrusters of the sampled loop as constraints")


_LOS_WHY = ("LOS path following is a sampled-data controller block (guidance, heading "
            "autopilot and surge loop at controller.rate)")


def _baseline(law: str, observer: str | None, what: str) -> ControllerSpec:
    over: dict[str, Any] = {"controller.type": law, "controller.tuning": "bandwidth",
                            "observer.type": "none" if observer is None else observer}
    name = f"{law}-fullstate"
    if observer is not None:
        name = f"{'highgain' if observer == 'high-gain' else observer}-{law}"
        return ControllerSpec(name, over, what, ("sampled",), _OBSERVER_WHY)
    return ControllerSpec(name, over, what)


#: What every ``atan-*`` row sets, whatever the scenario's own controller: the paper's law,
#: which takes no observer (on a scenario whose own law is a baseline, ``dp-box``'s PID on
#: the passive observer, a row that only overrode keys would run that baseline).
_ATAN = {"controller.type": "atan", "observer.type": "none"}


#: Every controller name, in the order ``shiptrack controllers`` lists them.
CONTROLLERS: dict[str, ControllerSpec] = {c.name: c for c in (
    ControllerSpec(
        "atan-output", dict(_ATAN),
        "the paper's atan law as the scenario sets it (controller.k2; output feedback: "
        "position and heading only)"),
    ControllerSpec(
        "atan-fullstate", {**_ATAN, "controller.feedback": "full-state"},
        "the atan law with filter (12) fed the true velocity (continuous loop only)",
        ("continuous",),
        "the sampled-data loop is output feedback only (controller.feedback)"),
    ControllerSpec(
        "atan-tuned", {**_ATAN, "controller.tuning": "bandwidth"},
        "the atan law with k2 from controller.bandwidth by the common tuning rule "
        "(docs/baselines.md), output feedback"),
    _baseline("pd", None, "PD with computed-torque feed-forward on the true state, gains from "
              "controller.bandwidth"),
    _baseline("pid", None, "PID with computed-torque feed-forward on the true state, gains "
              "from controller.bandwidth"),
    _baseline("backstepping", None, "Fossen's (2011) backstepping law on the true state, gains "
              "from controller.bandwidth"),
    _baseline("pd", "passive", "PD fed by the passive observer of Fossen and Strand (1999), "
              "from GNSS and compass"),
    _baseline("backstepping", "passive", "backstepping fed by the passive observer of Fossen "
              "and Strand (1999)"),
    _baseline("pd", "ekf", "PD fed by an extended Kalman filter on [eta, nu]"),
    _baseline("pd", "high-gain", "PD fed by a dirty-derivative (high-gain) observer: the "
              "naive reference"),
    *(ControllerSpec(
        f"{obs}-pd-bias", {**_baseline("pd", obs, "").overrides,
                           "controller.bias_feedforward": True},
        f"PD fed by the {what}, its bias estimate fed forward (tau = PD - R^T b_hat; Loria, "
        "Fossen and Panteley 2000): the DP design without integral action "
        "(controller.bias_feedforward, docs/missions.md)", ("sampled",), _OBSERVER_WHY)
      for obs, what in (("passive", "passive observer"), ("ekf", "extended Kalman filter"))),
    ControllerSpec(
        "nmpc-fullstate", {"controller.type": "nmpc", "observer.type": "none"},
        "nonlinear MPC on the true state (CasADi: multiple shooting, SQP; the nmpc.* keys; "
        "the thrusters' limits, rate limits and lag as constraints; the mpc extra)",
        ("sampled",), _NMPC_WHY),
    ControllerSpec(
        "ekf-nmpc", {"controller.type": "nmpc", "observer.type": "ekf"},
        "nonlinear MPC fed by an extended Kalman filter on [eta, nu] (the mpc extra)",
        ("sampled",), _NMPC_WHY),
    *(ControllerSpec(
        f"{law}-fullstate", {"controller.type": "los", "guidance.law": law,
                             "observer.type": "none"},
        f"LOS path following of the [mission], {what} guidance, on the true state (no sway "
        "force: the law for an underactuated vessel; the guidance.* keys, docs/missions.md)",
        ("sampled",), _LOS_WHY)
      for law, what in (("los", "plain"), ("ilos", "integral"), ("alos", "adaptive"))),
)}


#: Observer names of the ``OBSERVER+CONTROLLER`` syntax: ``observer.type`` values (and the
#: ``highgain`` spelling of the named specs).
_OBSERVER_ALIASES = {"highgain": "high-gain"}
#: Built-in full-state controller types an observer may feed.
_FULL_STATE = ("pd", "pid", "backstepping", "nmpc")


def _plugin_spec(name: str) -> ControllerSpec | None:
    """The spec of a plugin controller ``name`` alone (its true state, or measurements)."""
    from shiptrack import plugins

    info = plugins.find("controller", name)
    if info is None or name in _FULL_STATE or name == "atan":
        return None
    return ControllerSpec(name, {"controller.type": name},
                          f"plugin {info.package} {info.version}", ("sampled",),
                          "a plugin controller runs in the sampled-data loop")


def _paired_spec(name: str) -> ControllerSpec:
    """``OBSERVER+CONTROLLER``: any observer (built-in or plugin) with any full-state law."""
    from shiptrack import plugins
    from shiptrack.io.plugin_blocks import installed_text

    obs, _, law = name.partition("+")
    obs = _OBSERVER_ALIASES.get(obs, obs)
    builtin_obs = ("passive", "ekf", "high-gain")
    if obs not in builtin_obs and plugins.find("observer", obs) is None:
        raise ScenarioError("--controllers", f"{name!r:.80}: unknown observer {obs!r:.40}; "
                            f"OBSERVER+CONTROLLER takes an observer of {installed_text('observer')}"
                            " (not \"none\")")
    over: dict[str, Any] = {"observer.type": obs}
    if law in _FULL_STATE:
        over["controller.type"] = law
        if law != "nmpc":
            over["controller.tuning"] = "bandwidth"
    else:
        info = plugins.find("controller", law)
        if info is None or law == "atan":
            raise ScenarioError("--controllers", f"{name!r:.80}: {law!r:.40} is not a full-state "
                                f"controller; OBSERVER+CONTROLLER takes one of "
                                f"{', '.join(_FULL_STATE)} or a plugin controller with inputs "
                                f"\"state\" ("
                                f"{', '.join(plugins.names('controller')) or 'none installed'})")
        over["controller.type"] = law
    return ControllerSpec(name, over, f"{law} fed by the {obs} observer", ("sampled",),
                          _OBSERVER_WHY)


def spec_of(name: str) -> ControllerSpec:
    """The :class:`ControllerSpec` of a ``--controllers`` name.

    A name of :data:`CONTROLLERS`; an installed plugin controller's name (its
    ``controller.type``; a full-state plugin alone sees the true state, an
    oracle); or ``OBSERVER+CONTROLLER`` (``ekf+my-pd``, ``passive+pd``): the
    observer (``observer.type``: built-in or plugin) feeding the full-state
    controller (``pd``, ``pid``, ``backstepping``, ``nmpc`` or a plugin), the
    built-in laws tuned from ``controller.bandwidth`` as the named specs are
    (``passive+pd`` is ``passive-pd``).

    Raises
    ------
    ScenarioError
        Naming ``--controllers`` and what would be valid.
    """
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    if "+" in name:
        return _paired_spec(name)
    plugin = _plugin_spec(name)
    if plugin is None:
        from shiptrack import plugins

        extra = plugins.names("controller")
        raise ScenarioError("--controllers", f"unknown controller {name!r:.60}; valid: "
                            f"{', '.join([*CONTROLLERS, *extra])}, or OBSERVER+CONTROLLER "
                            "(e.g. ekf+pd)")
    return plugin


def controller_names() -> list[str]:
    """Every controller name, in order: the named specs, then the installed plugins."""
    from shiptrack import plugins

    return list(CONTROLLERS) + [n for n in plugins.names("controller") if n not in CONTROLLERS]


def law_of(name: str) -> str | None:
    """The built-in ``controller.type`` a ``--controllers`` name runs (the ``atan-*`` names:
    ``"atan"``); None for a plugin controller."""
    from shiptrack.io.schema import CONTROLLER_TYPES

    law = spec_of(name).overrides.get("controller.type", "atan")
    return law if law in CONTROLLER_TYPES else None


def underactuated_vessel(scenario: Any) -> str | None:
    """The name of ``scenario``'s vessel when its thruster layout is declared underactuated
    (``vessel.underactuated``, or no force both ways on some axis), else None."""
    from shiptrack.world import vessel_library

    cfg = scenario.config
    try:
        record = (vessel_library.load_file(cfg["vessel.file"]) if cfg["vessel.file"]
                  else vessel_library.load(cfg["vessel.preset"]))
    except (KeyError, vessel_library.LibraryError):
        return None
    layout = record.layout
    if layout is None:
        return None
    if layout.underactuated or vessel_library.layout_thrust(layout) is None:
        return record.name
    return None


def check_actuation(names: Sequence[str], scenario: Any) -> None:
    """Refuse a fully actuated law (atan, pd, pid, backstepping, nmpc) on an underactuated
    vessel, naming the controller and the reason (LOS path following runs on any vessel).

    Raises
    ------
    ScenarioError
        Naming ``--controllers``.
    """
    from shiptrack.io.schema import FULLY_ACTUATED_TYPES

    vessel = underactuated_vessel(scenario)
    if vessel is None:
        return
    for n in names:
        law = law_of(n)
        if law in FULLY_ACTUATED_TYPES:
            raise ScenarioError("--controllers", f"{n} is a fully actuated law ({law}: it "
                                f"commands a sway force), and vessel {vessel!r} is declared "
                                "underactuated (its thrusters give no sway force); compare "
                                "los-fullstate, ilos-fullstate or alos-fullstate on it")


def _loop_of(scenario: Any) -> str:
    return "sampled" if getattr(scenario, "sampled", None) is not None else "continuous"


def check_names(names: Sequence[str], loop: str | None = None) -> list[str]:
    """The names, checked: known, each once, and applicable to ``loop``.

    Raises
    ------
    ScenarioError
        Naming ``--controllers``, the bad name and the valid ones (or why the
        name does not apply to the loop).
    """
    valid = ", ".join(controller_names())
    names = [str(n).strip() for n in names]
    if not names or any(not n for n in names):
        raise ScenarioError("--controllers", f"give one or more comma-separated names; valid: "
                            f"{valid}, or OBSERVER+CONTROLLER (e.g. ekf+pd)")
    for n in names:
        spec_of(n)
    seen = set()
    for n in names:
        if n in seen:
            raise ScenarioError("--controllers", f"{n} is named twice")
        seen.add(n)
    if loop is not None:
        for n in names:
            spec = spec_of(n)
            if loop not in spec.loops:
                raise ScenarioError(
                    "--controllers", f"{n} does not apply to this scenario's {loop} loop "
                    f"(simulation.loop = \"{loop}\"): {spec.why_not}; it runs on the "
                    f"{' and '.join(spec.loops)} loop")
    return names


# --------------------------------------------------------------------------- seeds


@dataclass(frozen=True)
class SeedPlan:
    """The seeds every controller runs: ``sets[k]`` is seed ``k``'s ``{key: value}``.

    Attributes
    ----------
    keys : tuple of str
        The seed keys of the scenario's random blocks (empty: no randomness).
    sets : list of dict
        One ``{key: seed}`` per run (an empty dict for the one run of a
        scenario without randomness).
    deterministic : bool
        The scenario has no random block: one exact run per controller.
    derived : bool
        The seeds come from ``batch_seed`` (``--seeds N``), not from the scenario.
    batch_seed : int
    note : str
        One line saying which seeds ran.
    """

    keys: tuple[str, ...]
    sets: list[dict[str, int]]
    deterministic: bool
    derived: bool
    batch_seed: int
    note: str
    requested: int | None = None


def seed_plan(scenario: Any, seeds: int | None, batch_seed: int = 0) -> SeedPlan:
    """The paired seeds of a comparison on ``scenario`` (loaded with the user's overrides).

    Parameters
    ----------
    scenario : Scenario
    seeds : int or None
        Runs per controller (``--seeds``); None: the scenario's own seeds, once.
    batch_seed : int
        The seed the per-run seeds are derived from.
    """
    from shiptrack.sim.compiled.batch import seed_keys

    keys = tuple(seed_keys(scenario))
    if not keys:
        note = ("the scenario has no randomness: one exact run per controller"
                + (f" (--seeds {seeds} ignored)" if seeds not in (None, 1) else ""))
        return SeedPlan(keys, [{}], True, False, batch_seed, note, seeds)
    if seeds is None:
        own = {k: int(scenario.config[k]) for k in keys} if scenario.config else {}
        return SeedPlan(keys, [own], False, False, batch_seed,
                        "one run per controller on the scenario's own seeds", seeds)
    table = derive_key_seeds(batch_seed, seeds, keys)
    sets = [{k: int(table[k][i]) for k in keys} for i in range(seeds)]
    return SeedPlan(keys, sets, False, True, batch_seed,
                    f"{seeds} seeds per controller, the same for every controller (batch "
                    f"seed {batch_seed}; keys {', '.join(keys)})", seeds)


def _parse_overrides(overrides: Sequence[str] | Mapping[str, Any] | None) -> dict[str, Any]:
    from shiptrack.io.scenario import parse_override

    if overrides is None:
        return {}
    if isinstance(overrides, Mapping):
        return dict(overrides)
    return dict(parse_override(item) for item in overrides)


def build_scenarios(source: str, name: str, overrides: Mapping[str, Any],
                    plan: SeedPlan, controller: Mapping[str, Any] | None = None) -> list[Any]:
    """Controller ``name``'s scenarios, one per seed set of ``plan``.

    Each is ``load_scenario(source, {**overrides, **controller overrides,
    **seeds})``: the ``shiptrack run`` of the same ``--set`` arguments.
    ``controller``: the controller's overrides (default: the name's own,
    :func:`controller_overrides` gives them for a ``--tuning`` word).
    """
    from shiptrack.io.scenario import load_scenario

    own = spec_of(name).overrides if controller is None else controller
    return [load_scenario(source, {**overrides, **own, **seeds})
            for seeds in plan.sets]


#: Names whose tuning word is part of what they are (``--tuning`` leaves them alone).
FIXED_TUNING = {"atan-tuned": "bandwidth"}
#: The small budget of ``compare --tune`` (:class:`shiptrack.studies.tune.TuneOptions`).
TUNE_BUDGET = {"tuning_seeds": 2, "held_out_seeds": 4, "grid": 4, "refine": 2}


def controller_overrides(name: str, tuning: str | None, base_cfg: Mapping[str, Any]
                         ) -> tuple[dict[str, Any], str]:
    """A name's overrides under a ``--tuning`` word, and the word it runs with.

    ``tuning`` None: ``"tuned"`` where gains are stored for this scenario and name
    (:func:`shiptrack.io.tuned.entry`), else the name's own (``"bandwidth"`` for a
    baseline, ``"scenario"`` for ``atan-output``).  The names of
    :data:`FIXED_TUNING` keep their word.
    """
    from shiptrack.io.tuned import entry

    over = dict(spec_of(name).overrides)
    own = over.get("controller.tuning", "scenario")
    if name in FIXED_TUNING:
        return over, FIXED_TUNING[name]
    if tuning is None:
        word = "tuned" if entry(dict(base_cfg), name) is not None else own
    else:
        word = tuning
    if word != own or "controller.tuning" in over:
        over["controller.tuning"] = word
    return over, word


# --------------------------------------------------------------------------- runs


def _simulate(scenarios: list[Any], progress: Callable[[int, int], None] | None) -> tuple[
        list[Any], str]:
    """Results of one controller's runs, and how they ran ("compiled batch" or "one by one")."""
    from shiptrack.sim.engine import simulate
    from shiptrack.sim.engine import unsupported_sampled as unsupported  # thrusters: readable

    sampled = _loop_of(scenarios[0]) == "sampled"
    if sampled and all(unsupported(sc) is None for sc in scenarios):
        from shiptrack.sim.compiled import available

        if available():
            from shiptrack.sim.compiled.batch import simulate_batch
            from shiptrack.sim.compiled.policy import ensure_compiled

            ensure_compiled("sampled", problem=scenarios[0], batch=True)
            batch = simulate_batch(scenarios, store="grid", progress=progress)
            if batch.interrupted or batch.runs is None or any(r is None for r in batch.runs):
                raise KeyboardInterrupt
            # The batch's runs carry no scenario; the metrics read its report options.
            runs = [r if getattr(r, "scenario", None) is not None else
                    dataclasses.replace(r, scenario=sc)
                    for r, sc in zip(batch.runs, scenarios, strict=True)]
            return runs, "compiled batch"
    out = []
    for i, sc in enumerate(scenarios):
        out.append(simulate(sc))
        if progress is not None:
            progress(i + 1, len(scenarios))
    return out, "one by one (shiptrack.simulate)"


@dataclass
class Comparison:
    """What :func:`compare` computed.

    Attributes
    ----------
    source : str
        The scenario (built-in name or path).
    names : list of str
        The controllers, in the order given.
    reference : str
        The controller the paired differences are taken against.
    plan : SeedPlan
    overrides : dict
        The user's ``--set`` overrides.
    rows : pandas.DataFrame
        One row per controller and seed.
    runs : dict
        The first seed's result per controller (for the figures).
    how : dict
        How each controller's runs went (``"compiled batch"``, ``"one by one"``).
    wall_s : float
        Seconds for the simulations.
    transient : float
        ``report.transient`` of the scenario (s): the start of the ``t >= T`` window.
    """

    source: str
    names: list[str]
    reference: str
    plan: SeedPlan
    overrides: dict[str, Any]
    rows: Any
    runs: dict[str, Any] = field(default_factory=dict)
    how: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    transient: float = 0.0
    tuning: str | None = None
    tune: bool = False
    gains: dict[str, dict[str, Any]] = field(default_factory=dict)
    paths: dict[str, list] = field(default_factory=dict)

    def command(self, out: str = "DIR") -> str:
        """The ``shiptrack compare`` command line of this comparison."""
        parts = ["shiptrack", "compare", self.source, "--controllers", ",".join(self.names)]
        if self.plan.requested is not None:
            parts += ["--seeds", str(self.plan.requested)]
        if self.tuning is not None:
            parts += ["--tuning", self.tuning]
        if self.tune:
            parts += ["--tune"]
        if self.plan.batch_seed:
            parts += ["--batch-seed", str(self.plan.batch_seed)]
        if self.reference != (REFERENCE if REFERENCE in self.names else self.names[0]):
            parts += ["--against", self.reference]
        for k, v in self.overrides.items():
            parts += ["--set", f"'{k}={_toml(v)}'"]
        return " ".join(parts + ["--out", out])


def compare(
    scenario: str,
    names: Sequence[str],
    seeds: int | None = None,
    overrides: Sequence[str] | Mapping[str, Any] | None = None,
    out: str | Path | None = None,
    *,
    batch_seed: int = 0,
    figures: bool = True,
    progress: Callable[[int, int], None] | None = None,
    tuning: str | None = None,
    tuned_here: Mapping[str, Mapping[str, Any]] | None = None,
    against: str | None = None,
) -> Comparison:
    """Run every controller on the same scenario and seeds; write the outputs to ``out``.

    Parameters
    ----------
    scenario : str
        A built-in name or a ``.toml`` path.
    names : sequence of str
        Controller names (:data:`CONTROLLERS`).
    seeds : int, optional
        Seeds per controller (the same for every controller); None: one run on
        the scenario's own seeds.  A scenario without randomness runs once.
    overrides : list of str or dict, optional
        ``--set`` overrides applied to every controller's scenario (a key that a
        controller name sets is refused: the name sets it).
    out : path, optional
        Folder for ``comparison.csv``, ``comparison.md`` and the figures
        (``comparison-errors.png``, ``comparison-commands.png``,
        ``comparison-xy.png``, ``comparison-pareto.png``); None writes nothing.
    batch_seed : int
        Seed the per-run seeds are derived from.
    figures : bool
        Draw the figures.
    progress : callable, optional
        ``progress(done, total)`` in runs.
    tuning : {"tuned", "bandwidth", "scenario"}, optional
        The ``controller.tuning`` word every name runs with (:func:`controller_overrides`;
        None: ``"tuned"`` where gains are stored, else the name's own).  ``"tuned"``
        without stored gains for a name is refused, naming ``controller.tuning``.
    tuned_here : mapping, optional
        ``compare --tune``: per name, the ``gains`` (scenario keys) and tuning ``path``
        that :func:`shiptrack.studies.tune.tune_for_compare` found on this scenario
        (with :data:`TUNE_BUDGET`); those names run these gains.
    against : str, optional
        The controller the paired differences are taken against (``compare --against``),
        one of ``names``; None: ``atan-output`` when compared, else the first name.

    Returns
    -------
    Comparison
        Its ``rows``: a pandas DataFrame, one row per controller and seed:
        ``controller``, ``seed`` (the seed index), ``group`` (``"output
        feedback"`` or ``"oracles"``), the seed keys, ``status``,
        ``t_end_s``, ``engine``, ``tuning`` (the word), ``gains`` (JSON: the free
        parameters the controller ran with) and every metric column of
        :func:`shiptrack.sim.metrics.names` (NaN: undefined).

    Raises
    ------
    ScenarioError
        For an unknown or inapplicable name, a bad ``--set``, a ``--set`` of a
        key a name sets, or a bad ``seeds`` or ``batch_seed``.
    """
    import pandas as pd

    from shiptrack.io.scenario import load_scenario
    from shiptrack.sim.metrics import names as metric_names

    names = check_names(list(names))
    _check_counts(seeds, batch_seed)
    user = _parse_overrides(overrides)
    for n in names:
        clash = sorted(set(user) & set(spec_of(n).overrides))
        if clash:
            raise ScenarioError(f"--set {clash[0]}", f"is set by the controller name {n} "
                                "(shiptrack controllers); compare sets it per controller")
    base = load_scenario(scenario, user)
    names = check_names(names, _loop_of(base))
    check_actuation(names, base)
    plan = seed_plan(base, seeds, batch_seed)
    if plan.derived:
        clash = sorted(set(user) & set(plan.keys))
        if clash:
            raise ScenarioError(f"--set {clash[0]}", "--seeds derives every seed key per run; "
                                "leave it out, or drop --seeds to run the scenario's own seeds")
    if against is not None and against not in names:
        raise ScenarioError("--against", f"{str(against)!r:.60} is not among the compared "
                            f"controllers ({', '.join(names)}); give one of them")
    reference = against if against is not None else (
        REFERENCE if REFERENCE in names else names[0])
    from shiptrack.io.schema import TUNING_CHOICES

    if tuning is not None and tuning not in TUNING_CHOICES:
        raise ScenarioError("--tuning", f"must be one of {', '.join(TUNING_CHOICES)} (the "
                            f"words of controller.tuning), got {tuning!r:.40}")
    here = dict(tuned_here or {})
    if tuning is not None and here:
        raise ScenarioError("--tune", "tunes the gains itself; leave --tuning out")
    comp = Comparison(str(scenario), names, reference, plan, user, None,
                      transient=float(base.report.transient), tuning=tuning,
                      tune=bool(here))
    own, words = _name_overrides(comp, names, tuning, here, base.config)
    built = {n: build_scenarios(scenario, n, user, plan, own[n]) for n in names}
    start = time.perf_counter()
    rows = _run_all(comp, built, words, plan, progress)
    comp.wall_s = time.perf_counter() - start
    cols = ["controller", "seed", "group", *plan.keys, "status", "t_end_s", "engine",
            "tuning", "gains", *metric_names()]
    df = pd.DataFrame(rows, columns=cols)
    comp.rows = df
    if out is not None:
        write_outputs(comp, Path(out), figures=figures)
    return comp


def _check_counts(seeds: Any, batch_seed: Any) -> None:
    """``--seeds`` in ``[1, MAX_SEEDS]`` (or None) and ``--batch-seed >= 0``, as integers."""
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int)
                              or not 1 <= seeds <= MAX_SEEDS):
        raise ScenarioError("--seeds", f"must be an integer in [1, {MAX_SEEDS}], got {seeds!r:.40}")
    if isinstance(batch_seed, bool) or not isinstance(batch_seed, int) or batch_seed < 0:
        raise ScenarioError("--batch-seed", f"must be an integer >= 0, got {batch_seed!r:.40}")


def _name_overrides(comp: Comparison, names: Sequence[str], tuning: str | None,
                    here: Mapping[str, Mapping[str, Any]],
                    config: Mapping[str, Any]) -> tuple[dict[str, dict[str, Any]], dict[str, str]]:
    """Per name, the keys it runs with and its tuning word (:func:`controller_overrides`).

    A name tuned here (``compare --tune``) runs the gains found (``here``); a name run
    ``"tuned"`` reads its stored gains.  Either records its tuning path in
    ``comp.paths``.
    """
    from shiptrack.io.tuned import entry

    own: dict[str, dict[str, Any]] = {}
    words: dict[str, str] = {}
    for n in names:
        own[n], words[n] = controller_overrides(n, tuning, config)
        if n in here:
            own[n] = {**{k: v for k, v in spec_of(n).overrides.items()
                         if k != "controller.tuning"}, **here[n]["gains"],
                      "controller.tuning": "scenario"}
            words[n] = "tuned here (compare --tune)"
            comp.paths[n] = list(here[n]["path"])
        elif words[n] == "tuned":
            got = entry(dict(config), n)
            if got is not None and got.get("path"):
                comp.paths[n] = got["path"]
    return own, words


def _run_all(comp: Comparison, built: Mapping[str, list], words: Mapping[str, str],
             plan: Any, progress: Callable[[int, int], None] | None) -> list[dict[str, Any]]:
    """Run every name's scenarios; one row per run (controller, seed, seed keys, status,
    engine, tuning, gains and the metrics), with ``comp``'s per-name records filled."""
    from shiptrack.io.tuned import ran_gains
    from shiptrack.sim.labelled import engine_label
    from shiptrack.sim.metrics import evaluate
    from shiptrack.studies.compare_report import group_of

    total = sum(len(v) for v in built.values())
    rows: list[dict[str, Any]] = []
    done = 0
    for n, scenarios in built.items():
        def hook(k: int, _total: int, _base: int = done) -> None:
            if progress is not None:
                progress(_base + k, total)

        results, how = _simulate(scenarios, hook)
        comp.how[n] = how
        comp.runs[n] = results[0]
        comp.gains[n] = {"tuning": words[n], "gains": ran_gains(scenarios[0].config)}
        gains_text = json.dumps(comp.gains[n]["gains"], separators=(",", ":"))
        for k, (sc, res) in enumerate(zip(scenarios, results, strict=True)):
            row: dict[str, Any] = {"controller": n, "seed": k, "group": group_of(n)}
            row.update({key: int(sc.config[key]) for key in plan.keys})
            row.update(status=res.status.value, t_end_s=float(res.t[-1]),
                       engine=engine_label(res), tuning=words[n], gains=gains_text)
            row.update(evaluate(res))
            rows.append(row)
        done += len(results)
        if progress is not None:
            progress(done, total)
    return rows


def run_compare(
    scenario: str,
    names: Sequence[str],
    seeds: int | None = None,
    overrides: Sequence[str] | Mapping[str, Any] | None = None,
    out: str | Path | None = None,
    **options: Any,
):
    """:func:`compare`'s rows only: a pandas DataFrame, one row per controller and seed.

    Parameters and exceptions as :func:`compare` (``options``: ``batch_seed``,
    ``figures``, ``progress``).
    """
    return compare(scenario, names, seeds, overrides, out, **options).rows


# --------------------------------------------------------------------------- statistics


def _ci(values: np.ndarray, exact: bool) -> tuple[int, float, float, float]:
    """``(n, mean, lo, hi)``: the mean and its 95 % t interval (exact: the one value)."""
    from scipy import stats

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return 0, math.nan, math.nan, math.nan
    mean = float(np.mean(v))
    if exact and n == 1:
        return 1, mean, mean, mean
    if n < 2:
        return 1, mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, n - 1) * np.std(v, ddof=1) / math.sqrt(n))
    return n, mean, mean - half, mean + half


def _metric_columns(df) -> list[str]:
    from shiptrack.sim.metrics import names as metric_names

    return [c for c in metric_names() if c in df.columns]


def intervals(df, columns: Sequence[str] | None = None, *, exact: bool = False):
    """Mean and 95 % interval of each metric column per controller, over the runs that ended ok.

    Parameters
    ----------
    df : pandas.DataFrame
        Rows of :func:`run_compare`.
    columns : sequence of str, optional
        Metric columns (default: all of ``df``'s).
    exact : bool
        The runs are exact (a scenario without randomness): one run's interval
        is its value.

    Returns
    -------
    pandas.DataFrame
        Columns ``controller``, ``metric``, ``n``, ``mean``, ``lo``, ``hi``,
        ``runs_ok``, ``runs``.
    """
    import pandas as pd

    columns = list(columns) if columns is not None else _metric_columns(df)
    out = []
    for name, group in df.groupby("controller", sort=False):
        ok = group[group["status"] == "ok"]
        for col in columns:
            n, mean, lo, hi = _ci(ok[col].to_numpy(dtype=float, na_value=np.nan), exact)
            out.append(dict(controller=name, metric=col, n=n, mean=mean, lo=lo, hi=hi,
                            runs_ok=len(ok), runs=len(group)))
    return pd.DataFrame(out)


def paired(df, reference: str, columns: Sequence[str] | None = None, *, exact: bool = False):
    """Paired differences ``controller - reference`` per metric, over seeds where both ended ok.

    Returns
    -------
    pandas.DataFrame
        Columns ``controller``, ``metric``, ``n``, ``mean`` (of the differences),
        ``lo``, ``hi`` (its 95 % interval), ``ref_mean`` (the reference's mean
        over the same seeds) and ``pct`` (``100 mean / ref_mean``, NaN where
        ``ref_mean`` is not above the physical floor of the metric's unit:
        :func:`shiptrack.studies.rules.relative`).
    """
    import pandas as pd

    from shiptrack.sim.metrics import unit_of

    columns = list(columns) if columns is not None else _metric_columns(df)
    ok = df[df["status"] == "ok"]
    ref = ok[ok["controller"] == reference].set_index("seed")
    out = []
    for name in df["controller"].drop_duplicates():
        if name == reference:
            continue
        mine = ok[ok["controller"] == name].set_index("seed")
        both = mine.index.intersection(ref.index)
        for col in columns:
            a = mine.loc[both, col].to_numpy(dtype=float, na_value=np.nan)
            b = ref.loc[both, col].to_numpy(dtype=float, na_value=np.nan)
            keep = np.isfinite(a) & np.isfinite(b)
            n, mean, lo, hi = _ci(a[keep] - b[keep], exact)
            ref_mean = float(np.mean(b[keep])) if keep.any() else math.nan
            pct = (100.0 * mean / ref_mean if n and rules.relative(ref_mean, unit_of(col))
                   else math.nan)
            out.append(dict(controller=name, metric=col, n=n, mean=mean, lo=lo, hi=hi,
                            ref_mean=ref_mean, pct=pct))
    return pd.DataFrame(out, columns=["controller", "metric", "n", "mean", "lo", "hi",
                                      "ref_mean", "pct"])


# --------------------------------------------------------------------------- outputs


def _colors(names: Sequence[str], reference: str) -> dict[str, tuple[str, float, str]]:
    """``(color, linewidth, style)`` per controller: the reference black and thick."""
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
               "tab:pink", "tab:olive", "tab:cyan", "tab:gray"]
    out, i = {}, 0
    for n in names:
        if n == reference:
            out[n] = ("k", 2.0, "-")
        else:
            out[n] = (palette[i % len(palette)], 1.1, "-" if i < len(palette) else "--")
            i += 1
    return out


def write_figures(comp: Comparison, out: Path, prefix: str = "comparison-",
                  kinds: Sequence[str] = ("errors", "commands", "xy", "pareto"),
                  dpi: int = 90) -> list[Path]:
    """Overlaid errors, commands and x-y tracks of each controller's first seed, and the
    error-against-force Pareto figure over every ok run (:func:`pareto_figure`).

    Returns the paths written: ``{prefix}errors.png``, ``{prefix}commands.png``,
    ``{prefix}xy.png``, ``{prefix}pareto.png`` (those of ``kinds``).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from shiptrack.sim.plotting import label

    style = _colors(comp.names, comp.reference)
    seed_note = "" if comp.plan.deterministic else ", seed 0"
    title = label(f"{comp.source}: {len(comp.names)} controllers{seed_note}")
    paths = []

    def save(fig: Figure, name: str) -> None:
        if name not in kinds:
            return
        FigureCanvasAgg(fig)
        path = out / f"{prefix}{name}.png"
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
        paths.append(path)

    fig = Figure(figsize=(8, 7))
    axes = fig.subplots(3, 1, sharex=True)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.08, top=0.94, hspace=0.1)
    for n in comp.names:
        r = comp.runs[n]
        c, lw, ls = style[n]
        for j, ax in enumerate(axes):
            ax.plot(r.t, r.e[:, j], ls, color=c, lw=lw, label=label(n))
    for ax, text in zip(axes, ("x - x_d (m)", "y - y_d (m)", "psi - psi_d (rad)"), strict=True):
        ax.set_ylabel(text)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("time (s)")
    save(fig, "errors")

    save(commands_figure(comp, style, title), "commands")

    fig = Figure(figsize=(7, 7))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.13, right=0.96, bottom=0.09, top=0.93)
    ref_run = comp.runs[comp.reference]
    ax.plot(ref_run.eta_d[:, 1], ref_run.eta_d[:, 0], ":", color="0.4", lw=2.5,
            label="reference", zorder=5)
    for n in comp.names:
        r = comp.runs[n]
        c, lw, ls = style[n]
        ax.plot(r.eta[:, 1], r.eta[:, 0], ls, color=c, lw=lw, label=label(n))
    ax.plot(ref_run.eta[0, 1], ref_run.eta[0, 0], "o", color="k", label="start")
    ax.set_xlabel("y, east (m)")
    ax.set_ylabel("x, north (m)")
    tracks = np.concatenate([comp.runs[n].eta[:, :2] for n in comp.names] + [ref_run.eta_d[:, :2]])
    span = np.ptp(tracks[np.all(np.isfinite(tracks), axis=1)], axis=0)
    to_scale = span.min() > 0 and span.max() / span.min() < 5
    if to_scale:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    ax.set_title(title + ("" if to_scale else " (axes not to scale)"), fontsize=9)
    save(fig, "xy")
    if "pareto" in kinds:
        path = out / f"{prefix}pareto.png"
        pareto_figure(comp, path, paths=getattr(comp, "paths", None) or None, dpi=dpi)
        paths.append(path)
    return paths


#: A command whose mean step between samples exceeds this fraction of its range
#: chatters (a wave sampled n times a period steps 2 / n of its range, a tenth at 20
#: samples a period; one that flips sign every tick steps all of it).
CHATTER = 0.2


def roughness(values: np.ndarray) -> float:
    """Mean ``|step|`` between samples over the peak-to-peak range (0 for a constant).

    About ``2 / n`` for one period of a smooth wave in ``n`` samples, near 1 for a
    command that flips between its extremes every sample (see :data:`CHATTER`).
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    span = float(np.ptp(v)) if v.size > 1 else 0.0
    return float(np.mean(np.abs(np.diff(v)))) / span if span > 0 else 0.0


def commands_figure(comp: Comparison, style: Mapping[str, tuple[str, float, str]],
                    title: str) -> Any:
    """The commanded forces and moment of each controller's first seed (a bare Figure).

    Not over-plotted: in each channel the traces are stacked by :func:`roughness`,
    the smoothest on top, and a chattering one (roughness above :data:`CHATTER`) is
    drawn thin and translucent under the others, its legend entry marked
    ``(chatters)``: it would hide every other trace otherwise.
    """
    from matplotlib.figure import Figure

    from shiptrack.sim.plotting import engineering_prefix, label

    fig = Figure(figsize=(8, 7))
    axes = fig.subplots(3, 1, sharex=True)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.08, top=0.94, hspace=0.1)
    units = (("tau_u", "N"), ("tau_v", "N"), ("tau_r", "N m"))
    cmds = {n: np.asarray(getattr(comp.runs[n], "tau_command", comp.runs[n].tau))
            for n in comp.names}
    for j, ax in enumerate(axes):
        factor, pre = engineering_prefix(np.concatenate([v[:, j] for v in cmds.values()]))
        rough = {n: roughness(cmds[n][:, j]) for n in comp.names}
        order = sorted(comp.names, key=lambda n: -rough[n])  # roughest first, lowest
        for z, n in enumerate(order):
            c, lw, ls = style[n]
            chatters = rough[n] > CHATTER
            ax.plot(comp.runs[n].t, cmds[n][:, j] / factor, ls, color=c,
                    lw=0.5 if chatters else lw * 0.8, alpha=0.45 if chatters else 1.0,
                    zorder=2 + z, label=label(n) + (" (chatters)" if chatters else ""),
                    gid=n)
        ax.set_ylabel(f"{units[j][0]} commanded ({pre}{units[j][1]})")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    by_name = dict(zip([h.get_gid() for h in handles], zip(handles, labels, strict=True),
                       strict=True))
    ordered = [by_name[n] for n in comp.names]  # the legend in the controllers' order
    axes[0].legend([h for h, _ in ordered], [t for _, t in ordered], loc="upper right",
                   fontsize=7, ncol=2)
    axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("time (s)")
    return fig


@dataclass(frozen=True)
class ParetoPoint:
    """One controller on the error-against-force plane, over its ok runs.

    ``force`` is the RMS of the horizontal force vector, ``sqrt(rms_tau_late_u**2 +
    rms_tau_late_v**2)`` (N), and ``error`` the RMS of the position error vector,
    ``sqrt(rms_e_x**2 + rms_e_y**2)`` (m), both over ``t >= report.transient``:
    ``(mean, lo, hi)`` each, the mean over the runs and its 95 % interval (one
    exact run: the value; one random run: NaN bounds).
    """

    force: tuple[float, float, float]
    error: tuple[float, float, float]
    n: int


def pareto_points(comp: Comparison) -> dict[str, ParetoPoint]:
    """Each controller's :class:`ParetoPoint` (a controller without an ok run is left out)."""
    df = comp.rows
    out = {}
    for n in comp.names:
        ok = df[(df["controller"] == n) & (df["status"] == "ok")]
        if ok.empty:
            continue

        def col(c: str, rows=ok) -> np.ndarray:
            return rows[c].to_numpy(dtype=float, na_value=np.nan)

        force = np.hypot(col("rms_tau_late_u_N"), col("rms_tau_late_v_N"))
        error = np.hypot(col("rms_e_x_m"), col("rms_e_y_m"))
        keep = np.isfinite(force) & np.isfinite(error)
        if not keep.any():
            continue
        nf, fm, flo, fhi = _ci(force[keep], comp.plan.deterministic)
        _, em, elo, ehi = _ci(error[keep], comp.plan.deterministic)
        out[n] = ParetoPoint((fm, flo, fhi), (em, elo, ehi), nf)
    return out


def pareto_figure(comp: Comparison, path: Path,
                  paths: Mapping[str, Sequence[tuple[float, float]]] | None = None,
                  dpi: int = 90) -> Path:
    """The error-against-force figure of a comparison: one point per controller.

    Each controller's :class:`ParetoPoint` with its 95 % intervals as error bars;
    oracles (``*-fullstate``) hollow.  ``paths`` (optional) gives a tuning path per
    controller, ``[(force N, error m), ...]`` in the order the tuner visited them:
    it is drawn as a thin line through those points into the controller's point,
    which is then marked as the tuned point (``shiptrack tune`` will supply them).

    Returns
    -------
    Path
        ``path``, written atomically.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from shiptrack.sim.plotting import label
    from shiptrack.studies.compare_report import is_oracle

    points = pareto_points(comp)
    paths = dict(paths or {})
    unknown = sorted(set(paths) - set(comp.names))
    if unknown:
        raise ValueError(f"pareto_figure: paths for controllers not compared: {unknown}; "
                         f"compared: {', '.join(comp.names)}")
    style = _colors(comp.names, comp.reference)
    fig = Figure(figsize=(7, 5.5))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.11, top=0.92)
    xs, ys = [], []
    for n, p in points.items():
        c = style[n][0]
        (fm, flo, fhi), (em, elo, ehi) = p.force, p.error
        xerr = [[fm - flo], [fhi - fm]] if math.isfinite(flo) else None
        yerr = [[em - elo], [ehi - em]] if math.isfinite(elo) else None
        tuned = n in paths
        ax.errorbar([fm], [em], xerr=xerr, yerr=yerr, fmt="*" if tuned else "o",
                    ms=11 if tuned else (5 if n == comp.reference else 7), color=c,
                    mfc="none" if is_oracle(n) else c,
                    capsize=3, lw=1.0, zorder=4 if n == comp.reference else 3,
                    label=label(n + (" (oracle)" if is_oracle(n) else "")
                                + (", tuned" if tuned else "")))
        xs.append(fm)
        ys.append(em)
        if tuned:
            track = np.asarray(list(paths[n]) + [(fm, em)], dtype=float).reshape(-1, 2)
            ax.plot(track[:, 0], track[:, 1], "-", color=c, lw=0.8, alpha=0.7)
            ax.plot(track[:-1, 0], track[:-1, 1], ".", color=c, ms=4, alpha=0.7)
            xs += list(track[:, 0])
            ys += list(track[:, 1])
    for axis, values in (("x", xs), ("y", ys)):
        v = np.asarray([x for x in values if math.isfinite(x) and x > 0])
        if v.size >= 2 and v.max() / v.min() > 30:
            (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
    window = f"t >= {comp.transient:g} s"
    ax.set_xlabel(f"RMS horizontal force |(tau_u, tau_v)| (N), {window}")
    ax.set_ylabel(f"RMS position error |(e_x, e_y)| (m), {window}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=7)
    seeds = "one exact run" if comp.plan.deterministic else "mean and 95 % interval over ok runs"
    ax.set_title(label(f"{comp.source}: error against force ({seeds})"), fontsize=9)
    path = Path(path)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    return path


def markdown(comp: Comparison, columns: Sequence[str] | None = None, first_table: int = 1,
             heading: str = "#", figures: Sequence[str] = (), out: str = "DIR") -> str:
    """``comparison.md`` of ``comp`` (:func:`shiptrack.studies.compare_report.render`).

    ``columns``: the metric columns of the tables (default: every metric); the
    verdicts judge those of :data:`VERDICT_METRICS`.  The other parameters as
    :func:`~shiptrack.studies.compare_report.render`.
    """
    from shiptrack.studies.compare_report import render

    columns = list(columns) if columns is not None else _metric_columns(comp.rows)
    exact = comp.plan.deterministic
    stats = intervals(comp.rows, columns, exact=exact)
    diffs = paired(comp.rows, comp.reference, columns, exact=exact)
    return render(comp, stats, diffs, columns, [c for c in VERDICT_METRICS if c in columns],
                  first_table, heading, figures, out)


def write_outputs(comp: Comparison, out: Path, *, figures: bool = True) -> list[Path]:
    """``comparison.csv``, ``comparison.md`` and (``figures``) the figures, each atomically."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / "comparison.csv", out / "comparison.md"
    atomic_write(csv_path, lambda tmp: comp.rows.to_csv(tmp, index=False))
    text = markdown(comp) + "\n"
    atomic_write(md_path, lambda tmp: tmp.write_text(text))
    paths = [csv_path, md_path]
    if figures:
        paths += write_figures(comp, out)
    return paths


# --------------------------------------------------------------------------- command line


def list_text() -> str:
    """``shiptrack controllers``: one block per name (loops, what it is, its overrides)."""
    from shiptrack import plugins

    lines = []
    for spec in CONTROLLERS.values():
        over = " ".join(f"--set {a}" for a in spec.set_args()) or "(none: the scenario as it is)"
        lines.append(f"{spec.name:24s} {' + '.join(spec.loops):20s} {spec.description}")
        lines.append(f"{'':24s} {'':20s} overrides: {over}")
    for role in ("controller", "observer"):
        found = plugins.installed(role)
        lines.append("")
        lines.append(f"plugin {role}s (entry-point group shiptrack.{role}s; docs/plugins.md):"
                     if found else f"plugin {role}s: none installed (docs/plugins.md)")
        for name, info in found.items():
            what = (f"--set {role}.type=\"{name}\"" if role == "controller" else
                    f"OBSERVER+CONTROLLER, e.g. {name}+pd")
            lines.append(f"{name:24s} {'sampled':20s} package {info.package} {info.version} "
                         f"({info.value}); {what}")
    lines += ["", "OBSERVER+CONTROLLER pairs any observer (passive, ekf, high-gain or a plugin) "
              "with any full-state controller (pd, pid, backstepping, nmpc or a plugin), e.g. "
              "ekf+pd, passive+my-pd (sampled loop)."]
    return "\n".join(lines) + "\n"


def main_compare(args: Any) -> int:
    """The ``compare`` and ``controllers`` subcommands (:mod:`shiptrack.cli`); the exit code."""
    import logging

    log = logging.getLogger("shiptrack.compare")
    if args.command == "controllers":
        print(list_text(), end="")
        return 0
    from shiptrack.progress import bar

    names = [n for n in str(args.controllers).split(",")]
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    start = time.perf_counter()
    with bar(f"comparing on {args.scenario}", None, unit="runs") as hook:
        comp = compare(args.scenario, names, args.seeds, args.overrides, out,
                       batch_seed=args.batch_seed, figures=not args.no_figures, progress=hook,
                       tuning=getattr(args, "tuning", None),
                       tuned_here=getattr(args, "tuned_here", None),
                       against=getattr(args, "against", None))
    df = comp.rows
    log.info(f"{comp.source}: {len(comp.names)} controllers, {comp.plan.note}")
    stats = intervals(df, ["rms_e_x_m", "rms_e_y_m", "rms_e_psi_rad"],
                      exact=comp.plan.deterministic).set_index(["controller", "metric"])
    for n in comp.names:
        ok = int((df[df["controller"] == n]["status"] == "ok").sum())
        total = int((df["controller"] == n).sum())
        rms = ", ".join(f"{rules.fmt(stats.loc[(n, c), 'mean'])}" for c in
                        ("rms_e_x_m", "rms_e_y_m", "rms_e_psi_rad"))
        log.info(f"  {n:24s} {ok}/{total} ok; mean RMS error x, y, psi: {rms} m, m, rad "
                 f"({comp.how[n]})")
    log.info(f"  wrote {out}/ (comparison.csv, comparison.md"
             f"{', figures' if not args.no_figures else ''}) in "
             f"{time.perf_counter() - start:.1f} s")
    return 0
