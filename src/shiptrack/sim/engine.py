"""Which engine runs a problem: the one place that chooses (issue 8).

Every engine sits below this module and none of them imports it:

==========================  ==================================================
engine                      module
==========================  ==================================================
continuous, readable        :func:`shiptrack.sim.continuous.simulate_reference`
continuous, compiled        :func:`shiptrack.sim.compiled.api.simulate_fast`
sampled, readable           :func:`shiptrack.sim.sampled_loop.simulate_sampled`
==========================  ==================================================

``simulation.engine`` picks one: ``"reference"`` the readable engine,
``"fast"`` the compiled one, ``"auto"`` (default) the compiled one when it is in
numba's cache and covers every block, else the readable one.
``result.stats["method"]`` (continuous) or ``result.stats["engine"]``
(sampled) records which ran.

The problem is any object with the attributes of
:class:`shiptrack.io.scenario.Scenario` (``vessel``, ``reference``,
``controller``, ``eta0``, ``nu0``, ``disturbance``, ``options`` and, for the
sampled loop, ``sampled``); the engines read only those.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

__all__ = ["simulate", "simulate_auto"]


def simulate(scenario: Any) -> Any:
    """Simulate a scenario and return a labelled result: the one entry point.

    Parameters
    ----------
    scenario : Scenario
        From :func:`shiptrack.load_scenario` or :func:`shiptrack.scenario_from_dict`.

    Returns
    -------
    SimulationResult or SampledResult
        The continuous loop gives a :class:`~shiptrack.sim.result.SimulationResult`,
        the sampled-data loop (``simulation.loop = "sampled"``) a
        :class:`~shiptrack.sim.sampled_loop.SampledResult`.  Neither raises for a
        run that goes wrong: the status and message say what happened.
    """
    if getattr(scenario, "sampled", None) is not None:
        return _simulate_sampled(scenario)
    engine = scenario.options.engine
    if engine == "fast":
        from shiptrack.sim.compiled.api import simulate_fast

        return simulate_fast(scenario)
    if engine == "auto":
        return simulate_auto(scenario)
    from shiptrack.sim.continuous import simulate_reference

    return simulate_reference(scenario)


def simulate_auto(scenario: Any) -> Any:
    """``simulation.engine = "auto"`` for the continuous loop.

    The compiled path when it is in numba's cache and covers ``scenario``, else
    the readable reference.  Never waits for the compiler and never starts one
    (``shiptrack run`` does, after a run that needed it:
    :func:`shiptrack.sim.compiled.policy.compile_if_missing`).  The two agree to
    about 1e-6 m at the default tolerances.
    """
    from shiptrack.sim.compiled.policy import compiled, unsupported

    if unsupported(scenario) is None and compiled():
        from shiptrack.sim.compiled.api import simulate_fast

        return simulate_fast(scenario)
    from shiptrack.sim.continuous import simulate_reference

    return simulate_reference(scenario)


def _simulate_sampled(scenario: Any) -> Any:
    """The sampled-data loop of ``scenario.sampled``, labelled with the scenario."""
    from shiptrack.sim.sampled_loop import simulate_sampled

    setup = scenario.sampled
    result = simulate_sampled(
        setup.controller, setup.plant, scenario.eta0, scenario.nu0, sensors=setup.sensors,
        actuators=setup.actuators, environment=setup.environment, options=setup.options,
        reference=scenario.reference,
    )
    return replace(result, scenario=scenario)
