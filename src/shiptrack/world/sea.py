"""What current, wind and waves share: physical constants, conventions and checks.

Everything is SI and radians.  Directions are earth-frame angles (rad,
measured like ``psi`` from the x axis towards y) of where the water, air or
waves are *going to*.  This module sits below :mod:`.current`, :mod:`.wind`,
:mod:`.waves` and :mod:`.environment`, which all use it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["RHO_WATER", "RHO_AIR", "GRAVITY", "check_finite", "check_seed", "unit_vector"]

RHO_WATER = 1025.0  # kg/m^3, sea water
RHO_AIR = 1.226  # kg/m^3, at 15 C
GRAVITY = 9.81  # m/s^2


def check_finite(
    value: float, name: str, *, low: float | None = None, strict: bool = False
) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is finite (and ``>``/``>= low``)."""
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if strict else value >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise ValueError(f"{name} must be a finite number{bound}, got {value!r}")


def check_seed(seed: int) -> None:
    """Raise ``ValueError`` unless ``seed`` is an integer >= 0."""
    if not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")


def unit_vector(direction: float) -> NDArray[np.float64]:
    """``[cos d, sin d]``: the earth-frame unit vector of direction ``d`` (rad)."""
    return np.array([math.cos(direction), math.sin(direction)])
