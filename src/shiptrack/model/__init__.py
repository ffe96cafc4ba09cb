"""The ship: eqs (1)-(3) and Properties 1-6 (:mod:`.dynamics`), vessels, the true plant.

``from shiptrack.model import coriolis`` keeps working: this package re-exports
:mod:`shiptrack.model.dynamics`, where the paper's model equations live.
"""

from shiptrack.model.dynamics import *  # noqa: F403
from shiptrack.model.dynamics import __all__ as __all__  # noqa: F401
