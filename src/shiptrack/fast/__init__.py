"""Alias of :mod:`shiptrack.sim.compiled`, kept while code moves (issue 8).

``import shiptrack.fast``, ``from shiptrack.fast import simulate_batch`` and
``import shiptrack.fast.kernels`` give the very module objects of
:mod:`shiptrack.sim.compiled` (not copies), so numba compiles and caches each
kernel once.  New code should import :mod:`shiptrack.sim.compiled` or the names
re-exported by :mod:`shiptrack`.  Nothing inside shiptrack imports this alias.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from typing import Any

from shiptrack.seeds import derive_seeds
from shiptrack.sim import compiled as _compiled
from shiptrack.sim.compiled import available, unsupported
from shiptrack.sim.engine import simulate_auto

__all__ = [*_compiled.__all__, "simulate_auto"]

_TARGETS = {"api", "batch", "compile", "kernels", "params", "policy", "seeds"}


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Resolves ``shiptrack.fast.NAME`` to the module that now holds it."""

    def __init__(self) -> None:
        self._specs: dict[str, Any] = {}

    def find_spec(self, fullname: str, path: Any = None, target: Any = None):
        prefix, _, name = fullname.rpartition(".")
        if prefix == __name__ and name in _TARGETS:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        name = spec.name.rpartition(".")[2]
        target = "shiptrack.seeds" if name == "seeds" else f"shiptrack.sim.compiled.{name}"
        module = importlib.import_module(target)
        self._specs[module.__name__] = module.__spec__
        return module

    def exec_module(self, module) -> None:
        # The target is already executed.  The import system has just set its
        # __spec__ to the alias's (no origin); give it back its own, which
        # find_spec() and the compile marker read.
        module.__spec__ = self._specs.pop(module.__name__, module.__spec__)



if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _AliasFinder())


def __getattr__(name: str) -> Any:
    return getattr(_compiled, name)


_ = (available, derive_seeds, unsupported)
