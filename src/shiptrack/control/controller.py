"""The output-feedback tracking controller of the paper as one parameter object.

:class:`AtanTracking` bundles the gain ``k2`` and the feedback mode and exposes
the pieces the simulator (and later, a sampled-data loop) needs.  Its filter
state is explicit: ``theta = Atan(f)`` for full-state feedback, ``xi`` of eq
(25) for output feedback.  The equations themselves live in
:mod:`shiptrack.control.control_law`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.control import control_law as law
from shiptrack.model.vessel import Vessel

__all__ = ["AtanTracking", "FEEDBACK_MODES"]

Array = NDArray[np.float64]
Feedback = Literal["output", "full-state"]
FEEDBACK_MODES: tuple[str, ...] = ("output", "full-state")


@dataclass(frozen=True, eq=False)
class AtanTracking:
    """Tracking controller (16) with filter (12) or (24)-(25).

    Parameters
    ----------
    vessel : Vessel
        The model the controller uses (its nominal ``M`` and ``D``).
    k2 : float
        Scalar gain, ``k = C_f^{-1} k2`` (eq 17).  Must be negative for the
        Lyapunov argument; the printed ``+3e6`` is an erratum.  A positive or
        zero value is accepted so that its failure can be shown.
    feedback : {"output", "full-state"}
        ``"output"``: filter (24)-(25), fed by position and heading only.
        ``"full-state"``: filter (12), fed by the true velocity.
    """

    vessel: Vessel
    k2: float
    feedback: Feedback = "output"

    def __post_init__(self) -> None:
        if not math.isfinite(self.k2):
            raise ValueError(f"k2 must be a finite number (< 0), got {self.k2}")
        if self.feedback not in FEEDBACK_MODES:
            raise ValueError(
                f"feedback must be one of {FEEDBACK_MODES}, got {self.feedback!r}"
            )

    def initial_state(self, e_lift0: ArrayLike) -> Array:
        """Filter state at t = 0, giving ``f(0) = 0``: ``theta = 0`` or ``xi = -k2 e(0)``."""
        if self.feedback == "full-state":
            return np.zeros(3)
        return law.output_filter_initial(e_lift0, self.k2)

    def theta(self, state: ArrayLike, e_lift: ArrayLike) -> Array:
        """``theta = Atan(f)`` from the filter state (eq 24 for output feedback)."""
        if self.feedback == "full-state":
            return np.asarray(state, dtype=float)
        return law.output_filter_theta(state, e_lift, self.k2)

    def state_rate(
        self, state: ArrayLike, e: ArrayLike, e_lift: ArrayLike, e_dot: ArrayLike | None
    ) -> Array:
        """Derivative of the filter state: eq (12) or eq (25).

        ``e_dot`` is used only by full-state feedback and may be ``None`` for
        output feedback.
        """
        theta = self.theta(state, e_lift)
        if self.feedback == "full-state":
            if e_dot is None:
                raise ValueError("full-state feedback needs the velocity error e_dot")
            return law.filter_rate(e, e_dot, theta, self.k2)
        return law.output_filter_rate(e, theta, self.k2)

    def command(
        self, psi: float, e: ArrayLike, theta: ArrayLike, eta_d_dot: ArrayLike,
        eta_d_ddot: ArrayLike,
    ) -> Array:
        """Body-frame command ``tau`` of control law (16) (N, N, N m)."""
        return law.control_law(
            self.vessel.M, self.vessel.D, psi, e, theta, self.k2, eta_d_dot, eta_d_ddot
        )
