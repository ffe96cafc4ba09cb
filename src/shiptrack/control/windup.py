"""The surge-yaw force budget of a path follower and the anti-windup of its integrals.

:class:`~shiptrack.control.path_following.PathFollowing` commands
``tau = [tau_u, 0, tau_r]``.  What its thrusters can give in the
``(tau_u, tau_r)`` plane is, for fixed thrusters with thrust ``f_i`` in
``[f_min,i, f_max,i]`` and configuration columns ``b_i`` (Fossen 2021, Sec. 11.2),
the zonotope

``T = {sum_i b_i f_i} = {c + sum_i g_i s_i : |s_i| <= 1}``,
``c = sum_i b_i (f_min,i + f_max,i) / 2``, ``g_i = b_i (f_max,i - f_min,i) / 2``

(``b_i`` restricted to the surge and yaw rows).  Its support function is
``h(n) = n . c + sum_i |n . g_i|``, so ``T = {tau : n . tau <= h(n)}`` over the
normals of its edges (perpendicular to each ``g_i``); :class:`SurgeYawBudget`
keeps those half-planes, and the axis-aligned ones, as the controller's model of
the saturation.

Saturation with yaw priority (:meth:`SurgeYawBudget.saturate`): the yaw moment is
clipped to the budget's yaw extent, then the surge force to the interval the
budget leaves at that yaw moment.  Steering has priority over speed: a path
follower that loses its heading loses the path, one that loses speed only arrives
later.

Anti-windup by conditional integration (clamping; Astrom and Hagglund 2006,
*Advanced PID Control*, ISA, ch. 3, "Integrator windup", where back-calculation
and conditional integration are the two schemes): :func:`clamped_integral` does
not integrate an error when the command is saturated and the integration would
drive the demand further past the limit, so the integral stays where the
unsaturated loop left it.  Clamping needs no tracking gain, and its arithmetic
is one comparison, the same in the compiled form.

The layouts a zonotope covers exactly are fixed thrusters: main propellers,
tunnel thrusters and azimuths that do not turn (``angle_rate = 0``).  A layout
with turning azimuths or rudders gets the axis-aligned box of
:func:`shiptrack.world.thrusters.force_budget`, an outer bound.  A tunnel
thruster's sway force is not asked to vanish here (``tau_v = 0`` is not imposed),
so for a layout with sway-producing thrusters the budget is the projection of
the attainable set onto the plane, an outer bound too: the anti-windup then acts
later than the allocator saturates, never earlier.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from shiptrack.world.thrusters import (
    AzimuthThruster,
    MainPropeller,
    ThrusterLayout,
    TunnelThruster,
    force_budget,
)

__all__ = ["SurgeYawBudget", "clamped_integral"]

Array = np.ndarray

#: Below this |normal component| a half-plane does not bound that axis.
_EPS = 1e-12


def clamped_integral(integral: float, increment: float, excess: float) -> float:
    """The integral after one tick of conditional integration (clamping).

    The command holds ``-K_i * integral`` (``K_i > 0``, the sign of
    :class:`~shiptrack.control.path_following.PathFollowing`'s autopilot), so
    ``increment`` (``h e``) moves the demand by ``-K_i * increment``.  With
    ``excess = demand - applied`` (0 when not saturated), the increment is dropped
    when ``excess * increment < 0``, i.e. when it would move the demand further
    beyond the limit (Astrom and Hagglund 2006, ch. 3, conditional integration);
    else it is added.
    """
    if excess * increment < 0.0:
        return integral
    return integral + increment


@dataclass(frozen=True, eq=False)
class SurgeYawBudget:
    """The attainable ``(tau_u, tau_r)`` of a vessel (N, N m): a zonotope (module docstring).

    Parameters
    ----------
    center : array_like, shape (2,)
        ``c``, N and N m.
    generators : array_like, shape (k, 2)
        ``g_i``, one row each, N and N m.

    Attributes
    ----------
    normals : ndarray, shape (m, 2)
        Unit normals of the half-planes ``n . tau <= offset``: ``+-e_u``, ``+-e_r``,
        then ``+-`` the perpendicular of each non-zero generator.
    offsets : ndarray, shape (m,)
        ``h(n)``, the support function at each normal.
    yaw : tuple of float
        ``(tau_r,min, tau_r,max)``, the budget's yaw extent, N m.
    """

    center: Any
    generators: Any
    normals: Array = field(init=False, repr=False)
    offsets: Array = field(init=False, repr=False)
    yaw: tuple[float, float] = field(init=False)

    def __post_init__(self) -> None:
        c = np.array(self.center, dtype=float).reshape(-1)
        g = np.array(self.generators, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"center must be 2 finite numbers [tau_u (N), tau_r (N m)], got "
                             f"{self.center!r}")
        if g.ndim != 2 or g.shape[1] != 2 or g.shape[0] < 1 or not np.all(np.isfinite(g)):
            raise ValueError(f"generators must be k >= 1 finite rows [tau_u, tau_r], got shape "
                             f"{g.shape}")
        normals = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]
        for gu, gr in g:
            size = math.hypot(gu, gr)
            if size > _EPS and abs(gu) > _EPS * size and abs(gr) > _EPS * size:
                normals += [[-gr / size, gu / size], [gr / size, -gu / size]]
        n = np.array(normals)
        offsets = n @ c + np.abs(n @ g.T).sum(axis=1)
        span = np.abs(g).sum(axis=0)
        if not c[0] + span[0] > 0.0:
            raise ValueError("the budget must give some forward surge force (a path follower "
                             f"moves ahead): tau_u in [{c[0] - span[0]:g}, "
                             f"{c[0] + span[0]:g}] N")
        for key, value in (("center", c), ("generators", g), ("normals", n),
                           ("offsets", offsets)):
            value.setflags(write=False)
            object.__setattr__(self, key, value)
        object.__setattr__(self, "yaw", (float(c[1] - span[1]), float(c[1] + span[1])))

    @classmethod
    def box(cls, tau_min: ArrayLike, tau_max: ArrayLike) -> SurgeYawBudget:
        """The box ``tau_min <= [tau_u, tau_r] <= tau_max`` (N, N m), e.g. per-axis limits."""
        lo = np.asarray(tau_min, dtype=float).reshape(-1)
        hi = np.asarray(tau_max, dtype=float).reshape(-1)
        if lo.shape != (2,) or hi.shape != (2,) or not np.all(hi >= lo):
            raise ValueError(f"tau_min and tau_max must be [tau_u, tau_r] with tau_min <= "
                             f"tau_max, got {tau_min!r} and {tau_max!r}")
        half = (hi - lo) / 2.0
        return cls((lo + hi) / 2.0, [[half[0], 0.0], [0.0, half[1]]])

    @classmethod
    def from_layout(cls, layout: ThrusterLayout) -> SurgeYawBudget:
        """The budget of a thruster layout: its zonotope if every thruster is fixed, else
        the axis-aligned box of :func:`~shiptrack.world.thrusters.force_budget` (module
        docstring)."""
        fixed = all(isinstance(t, (MainPropeller, TunnelThruster))
                    or (isinstance(t, AzimuthThruster) and t.angle_rate == 0.0)
                    for t in layout.thrusters)
        if not fixed:
            lo, hi = force_budget(layout)
            return cls.box(lo[[0, 2]], hi[[0, 2]])
        f_lo, f_hi = layout.thrust_limits()
        cols = np.array([t.column(getattr(t, "angle", 0.0))[[0, 2]] for t in layout.thrusters])
        center = ((f_lo + f_hi) / 2.0) @ cols
        return cls(center, cols * ((f_hi - f_lo) / 2.0)[:, None])

    def surge_range(self, tau_r: float) -> tuple[float, float]:
        """The interval of ``tau_u`` (N) the budget leaves at yaw moment ``tau_r`` (N m).

        ``tau_r`` inside :attr:`yaw`; each half-plane with a surge component
        bounds ``tau_u`` by ``(offset - n_r tau_r) / n_u``, rows in order (the
        compiled form, ``sim/compiled/blocks/los.py``, runs the same loop).  An
        interval that rounding leaves empty becomes its midpoint.
        """
        lo, hi = -math.inf, math.inf
        for (nu_, nr_), b in zip(self.normals.tolist(), self.offsets.tolist(), strict=True):
            bound = (b - nr_ * tau_r) / nu_ if abs(nu_) > _EPS else 0.0
            if nu_ > _EPS:
                hi = min(hi, bound)
            elif nu_ < -_EPS:
                lo = max(lo, bound)
        if lo > hi:
            lo = hi = 0.5 * (lo + hi)
        return lo, hi

    def saturate(self, tau_u: float, tau_r: float) -> tuple[float, float]:
        """``(tau_u, tau_r)`` inside the budget, yaw first (module docstring)."""
        r = min(max(tau_r, self.yaw[0]), self.yaw[1])
        lo, hi = self.surge_range(r)
        return min(max(tau_u, lo), hi), r

    def contains(self, tau_u: float, tau_r: float, tol: float = 1e-9) -> bool:
        """Whether ``(tau_u, tau_r)`` is attainable, within ``tol`` (N, N m)."""
        return bool(np.all(self.normals @ [tau_u, tau_r] <= self.offsets + tol))

    def pack(self) -> Array:
        """``[yaw_min, yaw_max, m, n_u,0, n_r,0, h_0, ...]``, the compiled form's layout."""
        rows = np.column_stack([self.normals, self.offsets]).ravel()
        return np.concatenate([[self.yaw[0], self.yaw[1], float(len(self.offsets))], rows])
