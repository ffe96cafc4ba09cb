"""Which engine runs a problem: the one place that chooses (issue 8).

Every engine sits below this module and none of them imports it:

==========================  =============================================================
engine                      module
==========================  =============================================================
continuous, readable        :func:`shiptrack.sim.continuous.simulate_reference`
continuous, compiled        :func:`shiptrack.sim.compiled.api.simulate_fast`
sampled, readable           :func:`shiptrack.sim.sampled_loop.simulate_sampled`
sampled, compiled           :func:`shiptrack.sim.compiled.sampled.simulate_sampled_compiled`
==========================  =============================================================

``simulation.engine`` picks one: ``"reference"`` the readable engine,
``"fast"`` the compiled one, ``"auto"`` (default) the compiled one when it covers
every block of the scenario (:func:`shiptrack.sim.compiled.coverage.unsupported`),
else the readable one.  The choice depends on the scenario alone, never on the
state of numba's cache, so a command writes the same bytes on a cold and on a
warm cache: the first run that needs a compiled engine compiles it in the
foreground (once per install, 15-80 s; one line says so;
:func:`shiptrack.sim.compiled.policy.ensure_compiled`).
``result.stats["method"]`` (continuous) or ``result.stats["engine"]``
(sampled) records which ran.

The problem is any object with the attributes of
:class:`shiptrack.io.scenario.Scenario` (``vessel``, ``reference``,
``controller``, ``eta0``, ``nu0``, ``disturbance``, ``options`` and, for the
sampled loop, ``sampled``); the engines read only those.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

__all__ = ["simulate", "simulate_auto", "sampled_engine", "readable_only",
           "unsupported_sampled"]

#: What :func:`simulate` reads of its problem (see the module docstring).
_PROBLEM_ATTRIBUTES = ("vessel", "reference", "controller", "eta0", "nu0", "disturbance",
                       "options")


def simulate(scenario: Any, *, progress: Callable[[float, float], None] | None = None) -> Any:
    """Simulate a scenario and return a labelled result: the one entry point.

    Parameters
    ----------
    scenario : Scenario
        From :func:`shiptrack.load_scenario` or :func:`shiptrack.scenario_from_dict`.
    progress : callable, optional
        ``progress(t, t_final)`` in simulated seconds, for runs long enough to
        need it (the readable sampled-data loop, ticks at a time); the compiled
        engines take well under a second per run and call it once at the end.

    With ``engine = "auto"`` (the default) or ``"fast"``, a scenario the compiled
    engine covers runs on it; the first such call after install compiles it in
    the foreground (15-30 s for the continuous loop, 25-45 s for the sampled-data
    loop, once; one line on the ``shiptrack`` logger, or stderr, says so) and
    numba caches it for later processes.

    Returns
    -------
    SimulationResult or SampledResult
        The continuous loop gives a :class:`~shiptrack.sim.result.SimulationResult`,
        the sampled-data loop (``simulation.loop = "sampled"``) a
        :class:`~shiptrack.sim.sampled_loop.SampledResult`.  Neither raises for a
        run that goes wrong: the status and message say what happened.

    Raises
    ------
    TypeError
        For a ``scenario`` without the attributes of a Scenario (``None``, say), or
        a ``progress`` that is not callable.
    """
    missing = [name for name in _PROBLEM_ATTRIBUTES if not hasattr(scenario, name)]
    if missing:
        raise TypeError(
            "simulate needs a Scenario (from shiptrack.load_scenario or scenario_from_dict), "
            f"got {type(scenario).__name__}" + ("" if scenario is None else
                                                 f" without {', '.join(missing)}"))
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be callable(t, t_final) or None, got "
                        f"{type(progress).__name__}")
    if getattr(scenario, "sampled", None) is not None:
        result = _simulate_sampled(scenario, progress)
    else:
        result = _simulate_continuous(scenario)
    if progress is not None:
        progress(float(result.t[-1]), float(result.t[-1]))
    return result


def _simulate_continuous(scenario: Any) -> Any:
    engine = scenario.options.engine
    if getattr(scenario, "law", None) is not None:  # a full-state baseline: readable only
        if engine == "fast":
            raise TypeError("the compiled continuous loop runs the atan law only; "
                            f"{type(scenario.law).__name__} runs on the readable loop "
                            '(simulation.engine = "auto" or "reference")')
        from shiptrack.sim.continuous_fullstate import simulate_fullstate

        return simulate_fullstate(scenario)
    if engine == "fast":
        from shiptrack.sim.compiled.coverage import unsupported

        if unsupported(scenario) is None:  # else simulate_fast raises, saying why
            from shiptrack.sim.compiled.policy import ensure_compiled

            ensure_compiled("continuous")  # first: before numba sees the kernel modules
        from shiptrack.sim.compiled.api import simulate_fast

        return simulate_fast(scenario)
    if engine == "auto":
        return simulate_auto(scenario)
    from shiptrack.sim.continuous import simulate_reference

    return simulate_reference(scenario)


def simulate_auto(scenario: Any) -> Any:
    """``simulation.engine = "auto"`` for the continuous loop.

    The compiled path when it covers ``scenario``
    (:func:`shiptrack.sim.compiled.coverage.unsupported`) and numba is installed,
    else the readable reference: the scenario alone decides, not the state of
    numba's cache.  The first call in a process loads the compiled engine from
    numba's cache, or compiles it in the foreground (15-30 s, once per install;
    one line says so): :func:`shiptrack.sim.compiled.policy.ensure_compiled`.
    The two engines agree to about 1e-6 m at the default tolerances.
    """
    from shiptrack.sim.compiled import available
    from shiptrack.sim.compiled.coverage import unsupported

    if unsupported(scenario) is None and available():
        from shiptrack.sim.compiled.policy import ensure_compiled

        ensure_compiled("continuous")  # first: before numba sees the kernel modules
        from shiptrack.sim.compiled.api import simulate_fast

        return simulate_fast(scenario)
    from shiptrack.sim.continuous import simulate_reference

    return simulate_reference(scenario)


def readable_only(scenario: Any) -> str | None:
    """Why ``scenario.sampled`` must run on the readable loop whatever the compiled one covers.

    None: a thruster layout (``scenario.sampled.thrusters``, with its allocator) runs on
    the compiled loop too (its blocks' compiled forms in
    :mod:`shiptrack.sim.compiled.blocks`), so nothing is readable-only here;
    :func:`shiptrack.sim.compiled.coverage.unsupported` decides.
    """
    return None


def unsupported_sampled(scenario: Any) -> str | None:
    """Why the compiled sampled loop cannot run ``scenario``: :func:`readable_only`, then
    :func:`shiptrack.sim.compiled.coverage.unsupported`; None when it can."""
    why = readable_only(scenario)
    if why is not None:
        return why
    from shiptrack.sim.compiled.coverage import unsupported

    return unsupported(scenario)


def sampled_engine(scenario: Any) -> tuple[str, str | None]:
    """Which engine runs ``scenario.sampled``: ``("compiled" | "readable", why)``.

    ``why`` says why the readable loop runs under ``engine = "auto"`` (a block
    the compiled loop does not cover, or numba not installed); it is None
    otherwise.  The answer depends on the scenario alone, not on numba's cache
    (a compiled engine not cached yet is compiled in the foreground when it
    runs).  ``engine = "fast"`` on a problem the compiled loop does not cover
    raises ``TypeError`` with the reason.
    """
    engine = scenario.options.engine
    if engine == "reference":
        return "readable", None
    why = unsupported_sampled(scenario)
    if engine == "fast":
        if why is not None:
            raise TypeError(f"the compiled sampled loop does not cover this run: {why}")
        return "compiled", None
    if why is not None:
        return "readable", f"the compiled loop does not cover it: {why}"
    from shiptrack.sim.compiled import available

    if not available():
        return "readable", "numba is not installed, so the compiled loop is off"
    return "compiled", None


def _simulate_sampled(scenario: Any, progress: Callable[[float, float], None] | None) -> Any:
    """The sampled-data loop of ``scenario.sampled`` on the engine ``options.engine`` picks.

    The result is labelled with the scenario; ``stats["engine"]`` says which
    engine ran and ``stats["engine_reason"]`` why the readable one did under
    ``"auto"``.
    """
    setup = scenario.sampled
    which, why = sampled_engine(scenario)
    # both loops get the observer (the compiled one covers the built-in observers)
    extra: dict[str, Any] = {"observer": getattr(setup, "observer", None)}
    if getattr(setup, "thrusters", None) is not None:  # a thruster layout, both loops
        extra.update(allocator=setup.allocator, thrusters=setup.thrusters)
    if which == "compiled":
        from shiptrack.sim.compiled.policy import ensure_compiled
        from shiptrack.sim.compiled.sampled import simulate_sampled_compiled as run

        # loaded from numba's cache, or compiled now (once): the loop and this scenario's
        # controller and observer
        ensure_compiled("sampled", problem=scenario)
    else:
        from shiptrack.sim.sampled_loop import simulate_sampled as run

        extra["progress"] = progress
    result = run(
        setup.controller, setup.plant, scenario.eta0, scenario.nu0, sensors=setup.sensors,
        actuators=setup.actuators, environment=setup.environment, options=setup.options,
        reference=scenario.reference, **extra,
    )
    if why is not None:
        result.stats["engine_reason"] = why
    return replace(result, scenario=scenario)
