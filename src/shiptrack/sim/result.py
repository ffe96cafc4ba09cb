"""Labelled simulation results: time series with units, a status and a message."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shiptrack.control import control_law as law
from shiptrack.model.dynamics import mass_earth, matvec, rotation
from shiptrack.sim import labelled
from shiptrack.sim.signals import CONTINUOUS, SIGNALS

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr
    from matplotlib.figure import Figure

    from shiptrack.sim.problem import Problem

__all__ = ["Status", "SimulationResult", "COLUMNS"]

Array = NDArray[np.float64]


class Status(enum.StrEnum):
    """How a run ended.  Only ``OK`` means it reached ``t_final``."""

    OK = "ok"
    FILTER_SINGULAR = "filter_singular"
    DIVERGED = "diverged"
    SOLVER_FAILED = "solver_failed"


#: Output columns of :meth:`SimulationResult.columns` and their units (:data:`SIGNALS`).
COLUMNS: dict[str, str] = {
    name: sig.units for name, sig in SIGNALS.items() if CONTINUOUS in sig.loops
}

_NAMES = tuple(COLUMNS)
#: Each array field and its first column in a table laid out as :data:`COLUMNS`
#: (:meth:`SimulationResult.from_table`); every block field spans three columns.
_FIELD_COLUMNS: dict[str, int] = {
    "t": _NAMES.index("t"), "eta": _NAMES.index("x"), "nu": _NAMES.index("u"),
    "eta_d": _NAMES.index("x_d"), "e": _NAMES.index("e_x"),
    "theta": _NAMES.index("theta_x"), "tau": _NAMES.index("tau_u"),
    "tau_w": _NAMES.index("tau_env_u"), "xi": _NAMES.index("xi_x"), "V": _NAMES.index("V"),
}
_SCALAR_FIELDS = ("t", "V")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A closed-loop run sampled on the output grid.

    Attributes
    ----------
    t : ndarray (n,)
        Time, s.
    eta, nu : ndarray (n, 3)
        Plant pose ``[x, y, psi]`` (m, m, rad; psi continuous, not wrapped) and
        body velocity ``[u, v, r]`` (m/s, m/s, rad/s).
    eta_d : ndarray (n, 3)
        Reference pose.
    e : ndarray (n, 3)
        Tracking error ``eta - eta_d`` with ``e_psi`` wrapped to ``[-pi, pi)``.
    tau, tau_w : ndarray (n, 3)
        Control command and disturbance, body frame (N, N, N m).
    theta : ndarray (n, 3)
        Filter variable ``Atan(f)``.
    xi : ndarray (n, 3)
        Output-feedback filter state of eq (25), ``xi = theta - k2 e``.
    V : ndarray (n,)
        Lyapunov function (13).
    status : Status
        How the run ended; ``success`` is ``status == OK``.
    message : str
        A human-readable reason.
    stats : dict
        Solver statistics: ``nfev``, ``njev``, ``nlu``, ``segments``,
        ``method``, ``filter_form``.
    wall_time : float
        Wall-clock seconds spent in :func:`shiptrack.simulate`.
    scenario : Problem
        What was simulated.
    """

    t: Array
    eta: Array
    nu: Array
    eta_d: Array
    e: Array
    tau: Array
    tau_w: Array
    theta: Array
    xi: Array
    V: Array
    status: Status
    message: str
    stats: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    scenario: Problem | None = None

    #: Column units, as :data:`COLUMNS`.
    units = COLUMNS

    @property
    def tau_env(self) -> Array:
        """The environmental force ``tau_w`` (N, N, N m), named as in the sampled loop."""
        return self.tau_w

    @property
    def success(self) -> bool:
        """True when the run reached ``t_final`` (``status == "ok"``)."""
        return self.status is Status.OK

    @classmethod
    def from_states(
        cls, scenario: Problem, t: Array, Y: Array, *, forces: Array, breaks: Array,
        status: Status, message: str, stats: dict[str, Any], wall_time: float,
    ) -> SimulationResult:
        """Build a result from raw closed-loop states ``Y = [eta, nu, z]`` (n, 9)."""
        ctrl, ref = scenario.controller, scenario.reference
        form = stats["filter_form"]
        eta, nu, z = Y[:, :3], Y[:, 3:6], Y[:, 6:9]
        # The reference, the control law and V are evaluated on the whole stack of
        # samples at once (a reference without evaluate_many, sample by sample).
        if hasattr(ref, "evaluate_many"):
            eta_d, eta_d_dot, eta_d_ddot = ref.evaluate_many(t)
        else:
            refs = [ref.evaluate(float(ti)) for ti in t]
            eta_d, eta_d_dot, eta_d_ddot = (np.array([r[k] for r in refs]).reshape(-1, 3)
                                            for k in range(3))
        seg = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(forces) - 1)
        tau_w = forces[seg]
        e_lift = eta - eta_d
        e = law.tracking_error(eta, eta_d)
        theta = z.copy() if form == "theta" else z + ctrl.k2 * e_lift
        xi = theta - ctrl.k2 * e_lift
        with np.errstate(all="ignore"):
            tau = np.asarray(ctrl.command(eta[:, 2], e, theta, eta_d_dot, eta_d_ddot))
            e_dot = matvec(rotation(eta[:, 2]), nu) - eta_d_dot
            s = law.filtered_error(e, e_dot, theta)
            V = np.asarray(law.lyapunov(mass_earth(ctrl.vessel.M, eta[:, 2]), s, e, theta))
        return cls(
            t=t, eta=eta, nu=nu, eta_d=eta_d, e=e, tau=tau, tau_w=tau_w, theta=theta,
            xi=xi, V=V, status=status, message=message, stats=stats,
            wall_time=wall_time, scenario=scenario,
        )

    @classmethod
    def from_table(
        cls, scenario: Problem, table: Array, *, status: Status, message: str,
        stats: dict[str, Any], wall_time: float,
    ) -> SimulationResult:
        """Wrap an output table (n, len(COLUMNS)), columns as :data:`COLUMNS`, without a copy.

        The compiled engine writes every signal (eqs (1), (13), (16), (25); see
        :func:`shiptrack.sim.compiled.derived.derived_table`) into one
        column-major (Fortran-ordered) float64 array, so that each column is
        contiguous; each field is a view into it (``t = table[:, 0]``, ``eta =
        table[:, 1:4]``, ...), and :meth:`columns` and :meth:`to_pandas` read the
        table itself (pandas takes its columns as one block, without a copy).

        Raises
        ------
        ValueError
            For a table that is not a Fortran-ordered float64 array of
            ``len(COLUMNS)`` columns.
        """
        if (not isinstance(table, np.ndarray) or table.ndim != 2
                or table.shape[1] != len(COLUMNS) or table.dtype != np.float64
                or not table.flags.f_contiguous):
            raise ValueError(
                f"table must be a Fortran-ordered float64 array (n, {len(COLUMNS)}), got "
                f"{getattr(table, 'dtype', type(table).__name__)} {np.shape(table)}")
        fields = {
            name: table[:, j] if name in _SCALAR_FIELDS else table[:, j:j + 3]
            for name, j in _FIELD_COLUMNS.items()
        }
        result = cls(**fields, status=status, message=message, stats=stats,
                     wall_time=wall_time, scenario=scenario)
        object.__setattr__(result, "_block", table)  # the fields are frozen views of it
        return result

    def _table(self) -> Array | None:
        """The one (n, len(COLUMNS)) array every field is a view of, or None.

        The table of :meth:`from_table`; after ``dataclasses.replace`` (a new
        object, same arrays) found again by checking each field's base and
        offset.  None for a result whose fields are separate arrays
        (:meth:`from_states`).
        """
        block = self.__dict__.get("_block")
        if block is not None:
            return block
        base = self.t.base
        n = len(self.t)
        if not (isinstance(base, np.ndarray) and base.shape == (n, len(COLUMNS))
                and base.dtype == np.float64):
            return None
        start = base.__array_interface__["data"][0]
        for name, j in _FIELD_COLUMNS.items():
            arr = getattr(self, name)
            shape = (n,) if name in _SCALAR_FIELDS else (n, 3)
            if (arr.base is not base or arr.shape != shape
                    or arr.strides != base.strides[:arr.ndim]
                    or arr.__array_interface__["data"][0] != start + j * base.strides[1]):
                return None
        return base

    def columns(self) -> dict[str, Array]:
        """All signals as named 1-D arrays, in the order and units of :data:`COLUMNS`.

        Views, not copies: of the fields, or of the result's table
        (:meth:`from_table`).
        """
        table = self._table()
        if table is not None:
            return {name: table[:, j] for j, name in enumerate(_NAMES)}
        cols: dict[str, Array] = {"t": self.t}
        blocks = {
            ("x", "y", "psi"): self.eta, ("u", "v", "r"): self.nu,
            ("x_d", "y_d", "psi_d"): self.eta_d, ("e_x", "e_y", "e_psi"): self.e,
            ("theta_x", "theta_y", "theta_psi"): self.theta,
            ("tau_u", "tau_v", "tau_r"): self.tau,
            ("tau_env_u", "tau_env_v", "tau_env_r"): self.tau_w,
            ("xi_x", "xi_y", "xi_psi"): self.xi,
        }
        for names, block in blocks.items():
            for j, name in enumerate(names):
                cols[name] = block[:, j]
        cols["V"] = self.V
        return {name: cols[name] for name in COLUMNS}

    def to_pandas(self) -> pd.DataFrame:
        """The time series as a ``pandas.DataFrame`` indexed by time ``t`` (s).

        Units are in ``df.attrs["units"]``; status, message and engine in ``df.attrs``.
        """
        return labelled.to_pandas(self)

    def to_xarray(self) -> xr.Dataset:
        """The time series as an ``xarray.Dataset`` with ``units`` and ``long_name``."""
        return labelled.to_xarray(self)

    def __repr__(self) -> str:
        return labelled.short_repr(self)

    def _repr_html_(self) -> str:
        return labelled.html_repr(self)

    def plot(self, kind: str = "errors", *, ax: Any = None, **options: Any) -> Figure:
        """Plot the run: ``"errors"`` (paper Figure 1/2 style), ``"track"`` or ``"controls"``.

        ``ax`` draws into given axes; ``options`` are those of
        :func:`shiptrack.sim.plotting.plot`.
        """
        from shiptrack.sim import plotting
        return plotting.plot(self, kind, ax=ax, **options)

    def animate(self, *, fps: float = 10.0, speed: float = 10.0, **options: Any):
        """A top-down animation of the run: hull, reference ghost, track, forces, time.

        Returns a ``matplotlib.animation.FuncAnimation`` (a notebook shows it
        inline; ``.write("run.gif")`` or ``.write("run.mp4")`` writes it);
        ``options`` are those of :func:`shiptrack.sim.animation.animate`.
        docs/animation.md.
        """
        from shiptrack.sim import animation
        return animation.animate(self, fps=fps, speed=speed, **options)
