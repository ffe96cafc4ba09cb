"""What an engine simulates: a :class:`Problem`, the blocks of one closed loop plus options.

The engines read only these attributes.  :class:`shiptrack.io.scenario.Scenario`
(floor 5, built from TOML files) satisfies the protocol, and so does any object
a user assembles by hand; the engines never import the file layer.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from shiptrack.blocks import PiecewiseDisturbance, ReferenceTrajectory
    from shiptrack.control.controller import AtanTracking
    from shiptrack.model.vessel import Vessel
    from shiptrack.sim.options import SimulationOptions

__all__ = ["Problem"]


class Problem(Protocol):
    """The blocks and options of one run.

    Attributes
    ----------
    vessel : Vessel
        The nominal ship model (the plant of the continuous loop).
    reference : ReferenceTrajectory
        ``eta_d(t)`` and its derivatives.
    controller : AtanTracking
        The continuous-loop controller (gain ``k2``, feedback mode).
    eta0, nu0 : ndarray (3,)
        Initial pose (m, m, rad) and body velocity (m/s, m/s, rad/s).
    disturbance : PiecewiseDisturbance
        Body-frame force, constant between breakpoints.
    options : SimulationOptions
        Tolerances, horizon, engine.
    sampled : object or None
        The sampled-data loop's blocks (controller, plant, sensors, actuators,
        environment, options) when the run is sampled, else ``None``.
    name : str
        Label for results and outputs.
    """

    vessel: Vessel
    reference: ReferenceTrajectory
    controller: AtanTracking
    eta0: np.ndarray
    nu0: np.ndarray
    disturbance: PiecewiseDisturbance
    options: SimulationOptions
    sampled: Any
    name: str
