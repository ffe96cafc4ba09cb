"""What the compiled engine covers: pure Python, no numba (floor 4, below the engines).

The compiled modules and :mod:`shiptrack.sim.engine` both ask :func:`unsupported`;
only the engine chooses.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shiptrack.sim.problem import Problem

__all__ = ["unsupported", "unsupported_continuous"]


def unsupported_continuous(scenario: Problem) -> str | None:
    """Why the compiled continuous loop cannot run ``scenario``, or None when it can."""
    if getattr(scenario, "sampled", None) is not None:
        return ("the scenario is a sampled-data loop (scenario.sampled), which the compiled "
                "continuous loop does not run; use shiptrack.simulate")
    return unsupported(scenario)


def _plugin_reason(setup: object) -> str | None:
    """Why a plugin block runs on the readable loop (``setup.plugins``: one without a
    compiled form), or None."""
    for info in getattr(setup, "plugins", ()):
        block = getattr(setup, info["role"], None)
        if getattr(block, "compiled", None) is None:
            return (f"the plugin {info['role']} \"{info['name']}\" ({info['package']} "
                    f"{info['version']}) has no compiled form")
    return None


def unsupported(scenario: Problem) -> str | None:
    """Why the fast path cannot run ``scenario``, or None when it can.

    Continuous loop: the compiled Radau IIA path covers a
    :class:`~shiptrack.world.reference.Sinusoid`,
    :class:`~shiptrack.world.reference.Line` or
    :class:`~shiptrack.world.mission.Tabulated` (a ``[mission]``) reference and any
    piecewise-constant
    disturbance, not the reference engine's own options (a ``solve_ivp`` method
    other than the default BDF, the literal ``xi`` filter form).

    Sampled-data loop (``scenario.sampled``): the compiled loop covers every
    built-in block, by exact type, and the explicit methods DOP853, RK45 and RK23
    (:func:`shiptrack.sim.compiled.sampled.unsupported_problem`): the atan law
    (:class:`~shiptrack.control.sampled.SampledController`), the full-state
    baselines (:class:`~shiptrack.control.baselines.SampledFullState` of
    ``PDFeedForward``, ``PIDFeedForward`` or ``Backstepping``) and the observers
    (``scenario.sampled.observer``: ``PassiveObserver``, ``ExtendedKalmanFilter``,
    ``HighGainObserver``), and any block with a compiled form (``compiled()``, a
    plugin's: ``scenario.sampled.plugins``), run the same way.  A user subclass of a
    built-in is never run compiled, nor is a plugin block without a compiled form
    (the reason names it).
    The continuous full-state loop (``scenario.law``) is readable only.
    """
    from shiptrack.world.mission import Tabulated
    from shiptrack.world.reference import Line, Sinusoid

    if getattr(scenario, "sampled", None) is not None:
        why = _plugin_reason(scenario.sampled)
        if why is not None:
            return why
        from shiptrack.sim.compiled.sampled import unsupported_problem

        return unsupported_problem(scenario)
    law = getattr(scenario, "law", None)
    if law is not None:
        return (f"the full-state law {type(law).__name__} runs on the readable continuous "
                "loop only (shiptrack.sim.continuous_fullstate)")
    if type(scenario.reference) not in (Sinusoid, Line, Tabulated):
        # Exact types: the compiled path re-implements these references (a Tabulated
        # one from its table), so a subclass with its own evaluate() must run on the
        # reference engine.
        return (
            "the fast path supports Sinusoid, Line and Tabulated references, got "
            f"{type(scenario.reference).__name__}"
        )
    opts = scenario.options
    if opts.method != "BDF":
        return (
            f"options.method = {opts.method!r} selects a solve_ivp method of the reference "
            'engine; the fast path has its own Radau IIA integrator (leave method = "BDF")'
        )
    if opts.filter_form == "xi":
        return (
            'options.filter_form = "xi" (the literal filter 25) is on the reference engine '
            'only; the fast path integrates the theta form ("auto" or "theta")'
        )
    return None
