"""The compiled forms of the built-in controllers and observers, one module per block.

Each module holds one block's compiled form beside the names of its readable form:
:mod:`~shiptrack.sim.compiled.blocks.atan` (``SampledController``),
:mod:`~shiptrack.sim.compiled.blocks.fullstate` (``SampledFullState`` of
``PDFeedForward``, ``PIDFeedForward``, ``Backstepping``),
:mod:`~shiptrack.sim.compiled.blocks.passive`, :mod:`~shiptrack.sim.compiled.blocks.ekf`,
:mod:`~shiptrack.sim.compiled.blocks.highgain` (the observers of
:mod:`shiptrack.control.observers`), :mod:`~shiptrack.sim.compiled.blocks.los` (LOS path
following, :class:`shiptrack.control.path_following.PathFollowing`),
:mod:`~shiptrack.sim.compiled.blocks.qp_allocation` and
:mod:`~shiptrack.sim.compiled.blocks.pinv_allocation` (the allocators of
:mod:`shiptrack.control.allocators`: ``step(state, tau, t, params, out_command,
out_state)``, the controller's signature with the demand as input and thrusts and
angles as output); :mod:`~shiptrack.sim.compiled.blocks.propulsion` holds the
thrusters' kernels (:class:`shiptrack.world.propulsion.ThrusterDynamics` over a hold).
Each gives a :class:`shiptrack.blocks.CompiledForm`
with the array signature of :mod:`shiptrack.blocks`, the same a plugin's ``compiled()``
gives, and the compiled sampled loop runs both the same way
(:mod:`shiptrack.sim.compiled.generated`).  They live here, on the engines' floor,
and not in :mod:`shiptrack.control` because they are built from the shared equation
kernels of :mod:`shiptrack.sim.compiled.equations` (floor 4; ``docs/architecture.md``).

:func:`compiled_form` is the one place that maps a block to its compiled form: a
built-in block by its exact type (:data:`BUILTIN`: class -> module; a subclass with
its own methods runs on the readable loop), any other block by its own
``compiled()``.  Adding a built-in block adds its module and one line of
:data:`BUILTIN`; nothing in the loop changes.  Importing this package imports no
numba; :func:`compiled_form` imports the block's module.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["BUILTIN", "builtin_module", "compiled_form"]

#: ``(readable module, class name) -> (compiled module, extra argument of its form())``.
BUILTIN: dict[tuple[str, str], tuple[str, tuple[Any, ...]]] = {
    ("shiptrack.control.sampled", "SampledController"): ("atan", ()),
    ("shiptrack.control.observers", "PassiveObserver"): ("passive", ()),
    ("shiptrack.control.observers", "ExtendedKalmanFilter"): ("ekf", ()),
    ("shiptrack.control.observers", "HighGainObserver"): ("highgain", ()),
    ("shiptrack.control.allocators", "QPAllocation"): ("qp_allocation", ()),
    ("shiptrack.control.allocators", "PseudoInverseAllocation"): ("pinv_allocation", ()),
    ("shiptrack.control.path_following", "PathFollowing"): ("los", ()),
}
#: The full-state laws ``SampledFullState`` runs: law class name -> kind of ``fullstate``.
FULLSTATE_LAWS = {"PDFeedForward": "pd", "PIDFeedForward": "pid", "Backstepping": "backstepping"}


def _key(obj: Any) -> tuple[str, str]:
    cls = type(obj)
    return cls.__module__, cls.__qualname__


def builtin_module(block: Any) -> tuple[str, tuple[Any, ...]] | None:
    """``(module name, form arguments)`` of a built-in block's compiled form, or None."""
    key = _key(block)
    if key == ("shiptrack.control.baselines", "SampledFullState"):
        mod, law = _key(block.law)
        kind = FULLSTATE_LAWS.get(law) if mod == "shiptrack.control.baselines" else None
        return None if kind is None else (f"{__name__}.fullstate", (kind,))
    found = BUILTIN.get(key)
    return None if found is None else (f"{__name__}.{found[0]}", found[1])


def compiled_form(block: Any) -> Any:
    """The :class:`shiptrack.blocks.CompiledForm` of a controller or observer, or None.

    A built-in block (exact type) gets its module's ``form``; another block its own
    ``compiled()`` (a plugin's); a block with neither has none (readable loop only).
    """
    found = builtin_module(block)
    if found is not None:
        module, args = found
        return importlib.import_module(module).form(block, *args)
    compiled = getattr(block, "compiled", None)
    return None if compiled is None else compiled()
