"""Vessel parameters: the inertia ``M`` and damping ``D`` of eq (1), and presets."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Vessel", "PRESETS", "preset", "monohull_32m", "monohull_32m_ocr"]


def _as_matrix(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """Accept a length-3 diagonal or a 3x3 matrix; return a 3x3 float array."""
    arr = np.array(value, dtype=float)
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3):
        raise ValueError(
            f"{name} must be 3 diagonal entries or a 3x3 matrix, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class Vessel:
    """Rigid-body-plus-added-mass inertia ``M`` and linear damping ``D`` (eq 1).

    Parameters
    ----------
    M : array_like
        Inertia including added mass, kg and kg m^2: 3 diagonal entries
        ``[m11, m22, m33]`` or a symmetric positive-definite 3x3 matrix.
    D : array_like
        Linear damping, kg/s and kg m^2/s: 3 diagonal entries ``[d11, d22, d33]``
        or a 3x3 matrix whose symmetric part is positive definite (Property 6).
    name : str
        Label used in results, e.g. the preset name.
    source : str
        Where the numbers come from.
    """

    M: NDArray[np.float64]
    D: NDArray[np.float64]
    name: str = "custom"
    source: str = "user supplied"
    M_inv: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        M = _as_matrix(self.M, "M")
        D = _as_matrix(self.D, "D")
        if not np.allclose(M, M.T, rtol=1e-12, atol=0.0):
            raise ValueError("M must be symmetric")
        if np.linalg.eigvalsh(M).min() <= 0.0:
            raise ValueError(f"M must be positive definite, got diagonal {np.diag(M)}")
        if np.linalg.eigvalsh(0.5 * (D + D.T)).min() <= 0.0:
            raise ValueError(
                f"D must be positive definite (Property 6), got diagonal {np.diag(D)}"
            )
        M.setflags(write=False)
        D.setflags(write=False)
        M_inv = np.linalg.inv(M)
        M_inv.setflags(write=False)
        object.__setattr__(self, "M", M)
        object.__setattr__(self, "D", D)
        object.__setattr__(self, "M_inv", M_inv)

    @property
    def is_diagonal(self) -> bool:
        """True when ``M`` and ``D`` are diagonal, as the paper assumes."""
        return bool(
            np.count_nonzero(self.M - np.diag(np.diag(self.M))) == 0
            and np.count_nonzero(self.D - np.diag(np.diag(self.D))) == 0
        )

    @property
    def m(self) -> NDArray[np.float64]:
        """Diagonal of ``M``: ``[m11, m22, m33]`` (kg, kg, kg m^2)."""
        return np.diag(self.M).copy()

    @property
    def d(self) -> NDArray[np.float64]:
        """Diagonal of ``D``: ``[d11, d22, d33]`` (kg/s, kg/s, kg m^2/s)."""
        return np.diag(self.D).copy()

    def __repr__(self) -> str:
        return f"Vessel(name={self.name!r}, m={self.m.tolist()}, d={self.d.tolist()})"


def monohull_32m() -> Vessel:
    """32 m monohull, the reading used by the authors' related papers.

    ``m = [120e3, 177.9e3, 636e5]``, ``d = [215e2, 147e3, 802e4]`` (SI).

    Source: the founding paper, section 4 (mass 118e3 kg, coefficients from the
    Marintek Ship Motion program version 3.18), with ``m22`` and ``d22`` as the
    same group's related papers on this vessel give them (e.g. K. D. Do,
    Z. P. Jiang, J. Pan, "Robust adaptive path following of underactuated
    ships", Automatica 40, 2004): ``m22 = 177.9e3 kg``, ``d22 = 147e3 kg/s``.
    The founding paper's OCR reads ``1779e3`` and ``497e2``; see
    :func:`monohull_32m_ocr`.
    """
    return Vessel(
        M=[120e3, 177.9e3, 636e5],
        D=[215e2, 147e3, 802e4],
        name="monohull-32m",
        source="related papers of the same group: m22 = 177.9e3 kg, d22 = 147e3 kg/s",
    )


def monohull_32m_ocr() -> Vessel:
    """32 m monohull exactly as the founding paper's OCR'd section 4 reads.

    ``m = [120e3, 1779e3, 636e5]``, ``d = [215e2, 497e2, 802e4]`` (SI).

    Source: "Output feedback tracking control of surface ships", section 4.
    """
    return Vessel(
        M=[120e3, 1779e3, 636e5],
        D=[215e2, 497e2, 802e4],
        name="monohull-32m-ocr",
        source="founding paper section 4 as OCR'd: m22 = 1779e3 kg, d22 = 497e2 kg/s",
    )


PRESETS = {"monohull-32m": monohull_32m, "monohull-32m-ocr": monohull_32m_ocr}


def preset(name: str) -> Vessel:
    """Return the preset vessel ``name``; raise ``KeyError`` listing valid names."""
    try:
        return PRESETS[name]()
    except KeyError:
        valid = ", ".join(sorted(PRESETS))
        raise KeyError(f"unknown vessel preset {name!r}; valid: {valid}") from None
