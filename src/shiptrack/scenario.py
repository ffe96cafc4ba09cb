from dataclasses import dataclass, field
import numpy as np
from shiptrack.vessel import Vessel
from shiptrack.reference import Reference
from shiptrack.controller import AtanTracking
from shiptrack.disturbance import Disturbance, NoDisturbance
from shiptrack.simulate import SimulationOptions

@dataclass(frozen=True, eq=False)
class Scenario:
    vessel: Vessel
    reference: Reference
    controller: AtanTracking
    eta0: np.ndarray
    nu0: np.ndarray
    disturbance: Disturbance = field(default_factory=NoDisturbance)
    options: SimulationOptions = field(default_factory=SimulationOptions)
