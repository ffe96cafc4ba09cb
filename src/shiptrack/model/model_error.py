"""Model error: the controller keeps the nominal parameters, the plant gets perturbed ones.

Two ways to perturb a :class:`~shiptrack.model.plant.Plant` (or build one from a
nominal :class:`~shiptrack.model.vessel.Vessel`):

* :func:`scale_plant`: deterministic, per-entry factors for ``M`` and ``D``
  (a scalar, 3 diagonal factors, or a 3x3 array of factors).
* :func:`random_plant`: each entry of ``M``, ``D`` (and the nonlinear damping
  arrays) multiplied by an independent factor drawn from a seeded
  distribution with relative spread ``rel_std``:

  - ``"lognormal"`` (default): ``exp(rel_std z)``, ``z ~ N(0, 1)``; always
    positive, median 1, so no entry changes sign;
  - ``"uniform"``: ``U[1 - a, 1 + a]`` with ``a = sqrt(3) rel_std`` (same
    standard deviation), ``a < 1`` required;
  - ``"normal"``: ``1 + rel_std z`` (may flip signs for ``rel_std`` >~ 0.3).

  ``M`` stays symmetric (one factor per symmetric pair).  A draw that makes
  ``M`` indefinite raises ``ValueError`` naming the seed; it is not silently
  redrawn.

Zero entries stay zero (factors multiply), so structure is kept: a diagonal
nominal ``M`` stays diagonal.  Use ``M_add`` / ``D_add`` of :func:`scale_plant`
to add coupling the nominal model lacks.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.plant import Plant
from shiptrack.model.vessel import Vessel

__all__ = ["scale_plant", "random_plant", "DISTRIBUTIONS"]

Array = NDArray[np.float64]
DISTRIBUTIONS: tuple[str, ...] = ("lognormal", "uniform", "normal")


def _as_plant(model: Plant | Vessel) -> Plant:
    return model if isinstance(model, Plant) else Plant.from_vessel(model)


def _factors(value: ArrayLike, name: str) -> Array:
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full((3, 3), float(arr))
    elif arr.shape == (3,):
        if not np.all(arr > 0):
            raise ValueError(f"{name}: 3 diagonal factors must be > 0, got {value!r}")
        # diagonal factors f_i scale entry ij by sqrt(f_i f_j): X -> S X S, S = diag(sqrt f)
        arr = np.sqrt(np.outer(arr, arr))
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a number, 3 numbers or a 3x3 array, got {value!r}")
    return arr


def scale_plant(
    model: Plant | Vessel,
    M_scale: ArrayLike = 1.0,
    D_scale: ArrayLike = 1.0,
    *,
    M_add: ArrayLike | None = None,
    D_add: ArrayLike | None = None,
    name: str | None = None,
) -> Plant:
    """Plant with ``M_ij -> M_ij * M_scale_ij (+ M_add_ij)`` and likewise for ``D``.

    Parameters
    ----------
    model : Plant or Vessel
        The nominal model.
    M_scale, D_scale : float or array_like
        A scalar (all entries), 3 diagonal factors ``f`` (``M -> S M S`` with
        ``S = diag(sqrt f)``, so ``m_ii -> f_i m_ii`` and symmetry is kept), or
        a 3x3 array of per-entry factors (must be symmetric for ``M``).
    M_add, D_add : array_like (3, 3), optional
        Entries added after scaling (kg, kg m; kg/s, kg m/s ...).
    name : str, optional
        Label of the new plant.

    Returns
    -------
    Plant
        Nonlinear damping arrays are scaled by ``D_scale`` as well.
    """
    plant = _as_plant(model)
    fM, fD = _factors(M_scale, "M_scale"), _factors(D_scale, "D_scale")
    if not np.allclose(fM, fM.T):
        raise ValueError("M_scale must be symmetric so that M stays symmetric")
    M = plant.M * fM + (np.zeros((3, 3)) if M_add is None else np.asarray(M_add, dtype=float))
    D = plant.D * fD + (np.zeros((3, 3)) if D_add is None else np.asarray(D_add, dtype=float))
    return Plant(
        M=M, D=D, D_abs=plant.D_abs * fD, D_sq=plant.D_sq * fD,
        name=name or f"{plant.name} (scaled)",
        source=(f"{plant.source}; scaled M x {np.round(fM, 4).tolist()}, "
                f"D x {np.round(fD, 4).tolist()}"),
    )


def _draw(rng: np.random.Generator, shape, rel_std: float, distribution: str) -> Array:
    if distribution == "lognormal":
        return np.exp(rel_std * rng.standard_normal(shape))
    if distribution == "normal":
        return 1.0 + rel_std * rng.standard_normal(shape)
    a = math.sqrt(3.0) * rel_std
    return rng.uniform(1.0 - a, 1.0 + a, shape)


def random_plant(
    model: Plant | Vessel,
    rel_std: float,
    seed: int,
    *,
    distribution: str = "lognormal",
    perturb_M: bool = True,
    perturb_D: bool = True,
) -> Plant:
    """Plant with every parameter multiplied by a seeded random factor.

    Parameters
    ----------
    model : Plant or Vessel
        Nominal model.
    rel_std : float
        Relative spread of the factors (0.2 means about 20 %), in ``[0, 1)``.
    seed : int
        Seed of a ``numpy.random.PCG64`` stream (>= 0).
    distribution : {"lognormal", "uniform", "normal"}
        Distribution of the factors (module docstring).
    perturb_M, perturb_D : bool
        Which parameters to perturb.

    Returns
    -------
    Plant
    """
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}")
    if not (math.isfinite(rel_std) and 0 <= rel_std < 1):
        raise ValueError(f"rel_std must be in [0, 1), got {rel_std!r}")
    if distribution == "uniform" and math.sqrt(3.0) * rel_std >= 1:
        raise ValueError(f"uniform factors need rel_std < 1/sqrt(3) = 0.577, got {rel_std!r}")
    if not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    plant = _as_plant(model)
    rng = np.random.Generator(np.random.PCG64(seed))
    upper = np.triu(_draw(rng, (3, 3), rel_std, distribution))
    fM = upper + np.triu(upper, 1).T
    fD = _draw(rng, (3, 3), rel_std, distribution)
    f_abs = _draw(rng, (3, 3, 3), rel_std, distribution)
    f_sq = _draw(rng, (3, 3, 3), rel_std, distribution)
    if not perturb_M:
        fM = np.ones((3, 3))
    if not perturb_D:
        fD, f_abs, f_sq = np.ones((3, 3)), np.ones((3, 3, 3)), np.ones((3, 3, 3))
    try:
        return Plant(
            M=plant.M * fM, D=plant.D * fD, D_abs=plant.D_abs * f_abs, D_sq=plant.D_sq * f_sq,
            name=f"{plant.name} (perturbed, seed {seed})",
            source=f"{plant.source}; {distribution} factors, rel_std {rel_std:g}, seed {seed}",
        )
    except ValueError as exc:
        raise ValueError(
            f"random_plant: seed {seed} with rel_std {rel_std:g} gives an invalid plant: {exc}"
        ) from None
