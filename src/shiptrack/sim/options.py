"""Options of the continuous loop (:class:`SimulationOptions`), below every engine."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

__all__ = ["EXPLICIT_METHODS", "SimulationOptions", "XI_FORM_MAX_GAIN", "SINGULAR_MARGIN",
           "METHODS", "FILTER_FORMS", "ENGINES"]

#: Largest ``|k2|`` at which ``filter_form="auto"`` integrates the literal xi form.
XI_FORM_MAX_GAIN = 100.0
#: The run ends as ``filter_singular`` when ``|theta_i| >= pi/2 - SINGULAR_MARGIN``.
SINGULAR_MARGIN = 1e-6
METHODS = ("LSODA", "BDF", "Radau", "RK45", "DOP853")
FILTER_FORMS = ("auto", "theta", "xi")
ENGINES = ("auto", "reference", "fast")
#: The explicit Runge-Kutta pairs the compiled sampled loop integrates the plant with.
EXPLICIT_METHODS = ("DOP853", "RK45", "RK23")


@dataclass(frozen=True)
class SimulationOptions:
    """Integration settings.

    Parameters
    ----------
    t_final : float
        End time, s.
    rtol, atol : float
        Relative and absolute tolerances of ``solve_ivp``.
    output_dt : float
        Spacing of output samples, s.  The output always holds 0 and ``t_final``.
    method : str
        ``solve_ivp`` method; a stiff one (LSODA, BDF, Radau) for large ``|k2|``.
    filter_form : {"auto", "theta", "xi"}
        Realisation of the filter state (see the module docstring).
    divergence_bound : float
        The run ends as ``diverged`` when a position error exceeds this, m.
    max_step : float
        Largest integrator step, s (``inf``: no limit).
    engine : {"auto", "reference", "fast"}
        ``"reference"``: this module (:func:`simulate_reference`); ``"fast"``:
        the compiled path (:func:`shiptrack.sim.compiled.simulate_fast`); ``"auto"``
        (default): the compiled path when it is already compiled and covers the
        scenario, else this module (:func:`shiptrack.sim.engine.simulate_auto`).
        ``result.stats["method"]`` says which ran.  ``method`` and
        ``filter_form = "xi"`` are options of the reference engine only.
    """

    t_final: float = 60.0
    rtol: float = 1e-8
    atol: float = 1e-10
    output_dt: float = 0.01
    method: str = "BDF"
    filter_form: str = "auto"
    divergence_bound: float = 1e4
    max_step: float = math.inf
    engine: str = "auto"

    def __post_init__(self) -> None:
        for name in ("t_final", "rtol", "atol", "output_dt", "divergence_bound"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not self.max_step > 0:
            raise ValueError(f"max_step must be > 0, got {self.max_step!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.filter_form not in FILTER_FORMS:
            raise ValueError(
                f"filter_form must be one of {FILTER_FORMS}, got {self.filter_form!r}"
            )
