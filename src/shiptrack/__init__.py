"""shiptrack: output-feedback trajectory tracking of surface ships.

The public API is what this module re-exports.  The equations of the founding
paper live one per function in :mod:`shiptrack.model` (eqs 1-3) and
:mod:`shiptrack.control_law` (eqs 10-25); see ``docs/paper-errata.md``.
"""

from shiptrack.controller import AtanTracking
from shiptrack.disturbance import NoDisturbance, RandomHeldForce
from shiptrack.reference import Line, Sinusoid, paper_reference
from shiptrack.report import summarize
from shiptrack.result import SimulationResult, Status
from shiptrack.scenario import Scenario, builtin_names, load_scenario, scenario_from_dict
from shiptrack.schema import ScenarioError
from shiptrack.simulate import SimulationOptions, simulate
from shiptrack.vessel import Vessel, monohull_32m, monohull_32m_ocr, preset

__version__ = "0.1.0"

__all__ = [
    "AtanTracking",
    "Line",
    "NoDisturbance",
    "RandomHeldForce",
    "Scenario",
    "ScenarioError",
    "SimulationOptions",
    "SimulationResult",
    "Sinusoid",
    "Status",
    "Vessel",
    "builtin_names",
    "load_scenario",
    "monohull_32m",
    "monohull_32m_ocr",
    "paper_reference",
    "preset",
    "scenario_from_dict",
    "simulate",
    "summarize",
]
