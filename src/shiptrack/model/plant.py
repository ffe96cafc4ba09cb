"""The *true* ship for sampled-data simulation: eq (1) with current and nonlinear damping.

The controller uses a nominal :class:`~shiptrack.model.vessel.Vessel`; the simulated
ship is a :class:`Plant`, which may differ from it (``shiptrack.model.model_error``)
and may have what the paper's model leaves out:

* a general symmetric positive-definite ``M`` (e.g. CyberShip II's sway-yaw
  coupling ``m23 = m x_g - Y_rdot``);
* a linear damping ``D`` whose symmetric part need not be positive definite
  (CyberShip II's published linear ``D`` is not: ``d23 = -Y_r = 7.25`` dominates
  ``d22 d33``), plus nonlinear damping
  ``D_n(nu) = sum_j |nu_j| D_abs[j] + sum_j nu_j^2 D_sq[j]``
  (the form identified for CyberShip II by Skjetne, Smogeli and Fossen 2004);
* an ocean current entering through the relative velocity.

Body-frame model (Fossen 2011, Handbook of Marine Craft Hydrodynamics and
Motion Control, Wiley, ch. 8: currents enter the hydrodynamic terms through
``nu_r = nu - nu_c``):

    eta' = J(psi) nu
    M nu' + C(nu) nu + D(nu_r) nu_r = tau + tau_env,
    nu_c = [J(psi)^T [V_cx, V_cy, 0]]_{1,2}, with zero yaw component.

Only damping sees the relative velocity: ``M`` is not split into rigid-body
and added mass here, so the added-mass Coriolis term cannot be moved to
``nu_r`` (for the rigid-body part, with ``C_RB`` written independently of the
linear velocity, the two forms are identical for an irrotational constant
current; Fossen 2011, ch. 8).  With ``nu_c = 0`` this is exactly
:func:`shiptrack.model.dynamics.body_acceleration`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shiptrack.model.dynamics import coriolis, rotation
from shiptrack.model.vessel import Vessel

__all__ = ["Plant", "current_in_body", "damping_force"]

Array = NDArray[np.float64]


def _mat3(value: ArrayLike, name: str) -> Array:
    arr = np.array(value, dtype=float)
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite diagonal entries or a 3x3 matrix")
    return arr


def _stack3(value: ArrayLike | None, name: str) -> Array:
    if value is None:
        return np.zeros((3, 3, 3))
    arr = np.array(value, dtype=float)
    if arr.shape != (3, 3, 3) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a (3, 3, 3) array of finite numbers, got {arr.shape}")
    return arr


def current_in_body(psi: float, current: ArrayLike) -> Array:
    """Body-frame current ``nu_c = [u_c, v_c, 0]`` from the earth-frame ``[V_x, V_y]`` (m/s)."""
    c = np.asarray(current, dtype=float)
    return rotation(psi).T @ np.array([c[0], c[1], 0.0])


@dataclass(frozen=True, eq=False)
class Plant:
    """The simulated ship.

    Parameters
    ----------
    M : array_like
        Inertia incl. added mass (3 diagonal entries or symmetric 3x3), kg, kg m^2.
    D : array_like
        Linear damping (3 diagonal entries or 3x3), kg/s, kg m^2/s.  Any
        finite matrix: a non-dissipative symmetric part is allowed (and
        reported by :attr:`linear_damping_dissipative`).
    D_abs : array_like (3, 3, 3), optional
        ``D_abs[j]`` multiplies ``|nu_j|`` (kg/m, kg m/rad ...).
    D_sq : array_like (3, 3, 3), optional
        ``D_sq[j]`` multiplies ``nu_j^2``.
    name, source : str
        Label and provenance.
    """

    M: Array
    D: Array
    D_abs: Array | None = None
    D_sq: Array | None = None
    name: str = "plant"
    source: str = "user supplied"
    M_inv: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        M = _mat3(self.M, "M")
        if not np.allclose(M, M.T, rtol=1e-12, atol=0.0):
            raise ValueError("M must be symmetric")
        if np.linalg.eigvalsh(M).min() <= 0:
            raise ValueError(
                f"M must be positive definite, got eigenvalues {np.linalg.eigvalsh(M)}"
            )
        arrays = {
            "M": M, "D": _mat3(self.D, "D"),
            "D_abs": _stack3(self.D_abs, "D_abs"), "D_sq": _stack3(self.D_sq, "D_sq"),
            "M_inv": np.linalg.inv(M),
        }
        for name, arr in arrays.items():
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_vessel(cls, vessel: Vessel) -> Plant:
        """The plant equal to a nominal vessel (no model error, linear damping)."""
        return cls(M=vessel.M, D=vessel.D, name=vessel.name, source=vessel.source)

    @property
    def linear_damping_dissipative(self) -> bool:
        """Whether ``(D + D^T)/2 > 0``, the paper's Property 6 for the linear part."""
        return bool(np.linalg.eigvalsh(0.5 * (self.D + self.D.T)).min() > 0)

    def damping(self, nu_r: ArrayLike) -> Array:
        """Total damping matrix ``D(nu_r) = D + sum_j |nu_j| D_abs[j] + nu_j^2 D_sq[j]``."""
        nu_r = np.asarray(nu_r)
        return (
            self.D
            + np.tensordot(np.abs(nu_r), self.D_abs, axes=1)
            + np.tensordot(nu_r * nu_r, self.D_sq, axes=1)
        )

    def acceleration(
        self, nu: ArrayLike, tau: ArrayLike, current: ArrayLike = (0.0, 0.0), psi: float = 0.0
    ) -> Array:
        """``nu' = M^-1 (tau - C(nu) nu - D(nu_r) nu_r)``, body frame.

        ``tau`` is the total body force (N, N, N m); ``current`` the earth-frame
        current ``[V_x, V_y]`` (m/s) and ``psi`` the heading (rad) that rotates it.
        """
        nu = np.asarray(nu, dtype=float)
        rhs = np.asarray(tau, dtype=float) - coriolis(self.M, nu) @ nu
        rhs = rhs + damping_force(self, nu, current, psi)
        return self.M_inv @ rhs

    def nominal(self, name: str | None = None) -> Vessel:
        """The ``Vessel`` with this ``M`` and linear ``D`` (raises if ``D`` is not dissipative)."""
        return Vessel(M=self.M, D=self.D, name=name or self.name, source=self.source)


def damping_force(plant: Plant, nu: ArrayLike, current: ArrayLike, psi: float) -> Array:
    """Hydrodynamic damping force ``-D(nu_r) nu_r`` with ``nu_r = nu - nu_c`` (N, N, N m).

    Zero when the ship moves with the water (``nu = nu_c``), whatever the current.
    """
    nu_r = np.asarray(nu, dtype=float) - current_in_body(psi, current)
    return -plant.damping(nu_r) @ nu_r
