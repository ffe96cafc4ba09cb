"""The sea state as one block: current, wind, waves and the paper's random force.

:class:`Environment` assembles the optional parts (each a frozen parameter
object with its own seed, in :mod:`.current`, :mod:`.wind`, :mod:`.waves` and
:mod:`shiptrack.world.disturbance`); :meth:`Environment.realise` draws one
realisation, a pure function of the parameters and ``t_final``, whose
:meth:`~EnvironmentRealisation.force` and
:meth:`~EnvironmentRealisation.current_velocity` are then deterministic
functions of time and state.  The names of the parts are re-exported here.

* Random force: :class:`shiptrack.world.disturbance.RandomHeldForce`, the paper's
  bounded zero-mean force (Figure 2), reused as is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.world.current import ConstantCurrent, CurrentRealisation, GaussMarkovCurrent
from shiptrack.world.disturbance import RandomHeldForce
from shiptrack.world.sea import GRAVITY, RHO_AIR, RHO_WATER
from shiptrack.world.waves import (
    HullBox,
    WaveRealisation,
    Waves,
    box_froude_krylov,
    dnv_peak_enhancement,
    drift_force,
    jonswap,
    pierson_moskowitz,
    wave_force,
)
from shiptrack.world.wind import (
    Wind,
    WindCoefficients,
    WindRealisation,
    npd_wind_spectrum,
    wind_force,
)

__all__ = [
    "ConstantCurrent",
    "GaussMarkovCurrent",
    "CurrentRealisation",
    "npd_wind_spectrum",
    "WindCoefficients",
    "Wind",
    "WindRealisation",
    "wind_force",
    "jonswap",
    "pierson_moskowitz",
    "dnv_peak_enhancement",
    "HullBox",
    "Waves",
    "WaveRealisation",
    "box_froude_krylov",
    "wave_force",
    "drift_force",
    "Environment",
    "EnvironmentRealisation",
    "RHO_WATER",
    "RHO_AIR",
    "GRAVITY",
]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class EnvironmentRealisation:
    """One realised sea state: deterministic functions of time and ship state."""

    current: CurrentRealisation | None
    wind: WindRealisation | None
    waves: WaveRealisation | None
    wind_coefficients: WindCoefficients | None
    hull: HullBox | None
    drift_coefficient: float
    first_order: bool
    force_breaks: Array
    force_values: Array

    @property
    def breakpoints(self) -> Array:
        """Times where the force is discontinuous (random-force switches), s."""
        return self.force_breaks[1:-1] if self.force_breaks.size > 2 else np.zeros(0)

    def current_velocity(self, t: float) -> Array:
        """Earth-frame current ``[V_x, V_y]`` at ``t``, m/s."""
        return np.zeros(2) if self.current is None else self.current.velocity(t)

    def components(
        self, t: float, eta: ArrayLike, nu: ArrayLike, hold_time: float | None = None
    ) -> dict[str, Array]:
        """Each body-frame force (N, N, N m) at time ``t`` and state ``eta, nu``.

        The random force is piecewise constant and right-continuous: at a
        breakpoint it takes the next hold's value.  An integrator that works on
        one piece between breakpoints passes ``hold_time``, any time inside the
        piece, so that the piece's own value is used up to its end point.
        """
        eta = np.asarray(eta, dtype=float)
        out = {"wind": np.zeros(3), "wave": np.zeros(3), "drift": np.zeros(3),
               "random": np.zeros(3)}
        if self.wind is not None and self.wind_coefficients is not None:
            out["wind"] = wind_force(self.wind_coefficients, eta[2], nu, self.wind.velocity(t))
        if self.waves is not None and self.hull is not None:
            if self.first_order:
                out["wave"] = wave_force(self.hull, self.waves, t, eta)
            if self.drift_coefficient > 0:
                out["drift"] = drift_force(self.hull, self.waves, eta[2], self.drift_coefficient)
        if self.force_values.size:
            at = t if hold_time is None else hold_time
            i = int(np.searchsorted(self.force_breaks, at, side="right")) - 1
            out["random"] = self.force_values[min(max(i, 0), len(self.force_values) - 1)]
        return out

    def force(
        self, t: float, eta: ArrayLike, nu: ArrayLike, hold_time: float | None = None
    ) -> Array:
        """Total environmental body-frame force (current excluded: it acts through damping).

        ``hold_time``: see :meth:`components`.
        """
        return sum(self.components(t, eta, nu, hold_time).values())


@dataclass(frozen=True, eq=False)
class Environment:
    """Everything the sea does to the ship.  Each part is optional.

    Parameters
    ----------
    current : ConstantCurrent or GaussMarkovCurrent, optional
    wind : Wind, optional
        Needs ``wind_coefficients``.
    waves : Waves, optional
        Needs ``hull``.
    random_force : RandomHeldForce, optional
        The paper's bounded random force (body frame).
    wind_coefficients : WindCoefficients, optional
        The ship's wind-load data (e.g. from :mod:`shiptrack.world.vessel_library`).
    hull : HullBox, optional
        The ship's wave-load box (e.g. from :mod:`shiptrack.world.vessel_library`).
    """

    current: ConstantCurrent | GaussMarkovCurrent | None = None
    wind: Wind | None = None
    waves: Waves | None = None
    random_force: RandomHeldForce | None = None
    wind_coefficients: WindCoefficients | None = None
    hull: HullBox | None = None

    def __post_init__(self) -> None:
        if self.wind is not None and self.wind_coefficients is None:
            raise ValueError("wind needs wind_coefficients (the vessel's areas and coefficients)")
        if self.waves is not None and self.hull is None:
            raise ValueError("waves need hull (the vessel's length, beam and draft)")

    def realise(self, t_final: float) -> EnvironmentRealisation:
        """Draw one realisation covering ``[0, t_final]`` s."""
        if self.random_force is not None:
            breaks, values = self.random_force.segments(t_final)
        else:
            breaks, values = np.array([0.0, t_final]), np.zeros((0, 3))
        g = GRAVITY if self.hull is None else self.hull.g
        return EnvironmentRealisation(
            current=None if self.current is None else self.current.realise(t_final),
            wind=None if self.wind is None else self.wind.realise(t_final),
            waves=None if self.waves is None else self.waves.realise(t_final, g),
            wind_coefficients=self.wind_coefficients,
            hull=self.hull,
            drift_coefficient=0.0 if self.waves is None else self.waves.drift_coefficient,
            first_order=bool(self.waves is not None and self.waves.first_order),
            force_breaks=breaks,
            force_values=values,
        )
