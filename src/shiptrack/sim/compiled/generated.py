"""The compiled sampled loop's driver for one controller and observer pair, generated.

numba cannot cache a function that closes over another compiled function, and a
function passed as an argument specialises its caller (each pair would compile the
whole loop again).  So for each pair of compiled forms (``shiptrack.blocks.CompiledForm``,
built-in or a plugin's) :func:`driver` writes a small module from the template
:mod:`shiptrack.sim.compiled.sampled_driver`: its header imports the two kernels by
their module and name, and numba compiles its ``run_one`` and ``run_batch`` on first
use and caches them on disk (``cache=True``).  The rest of the loop is compiled once,
in :mod:`shiptrack.sim.compiled.sampled_kernels`, whatever the blocks.

The module is named by a hash of its own source and of the sources of every module it
is built from (:func:`source_closure`: the kernels' modules, the loop's, the shared
equations, and what each of them imports from its own package, plugins included),
numba's version and Python's.  numba invalidates a function's cache only when its own
file changes (numba issue 1833), so a changed block would otherwise leave a stale
driver; here a changed block gives a new module, compiled afresh, and never runs
stale code.  For the same reason a plugin kernel's own numba cache is flushed when a
module it imports from its package changed (:func:`_refresh_kernel`; the built-in
blocks' caches are kept fresh by :func:`shiptrack.sim.compiled.cache.ensure_fresh`).

The modules live in ``$NUMBA_CACHE_DIR/shiptrack-generated`` (else the user cache
directory, else a temporary one), written atomically (a temporary file, then a
rename), and never rewritten.
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["driver", "driver_source", "source_closure", "kernel_name", "generated_dir"]

_BEGIN = "# -- generated header: begin --"
_END = "# -- generated header: end --"
_TEMPLATE = "shiptrack.sim.compiled.sampled_driver"
#: Drivers imported in this process, by module name.
_LOADED: dict[str, ModuleType] = {}
_TMP: list[str] = []


def kernel_name(function: Any) -> tuple[str, str]:
    """``(module, name)`` by which a compiled form's function is imported.

    Raises
    ------
    TypeError
        When it is not a numba ``njit`` function defined at the top level of an
        importable module (the driver imports it by that name).
    """
    py_func = getattr(function, "py_func", None)
    if py_func is None or not callable(getattr(function, "compile", None)):
        raise TypeError(f"a compiled form's function must be a numba njit function, got "
                        f"{type(function).__name__}")
    module, name = py_func.__module__, py_func.__name__
    try:
        found = getattr(importlib.import_module(module), name, None)
    except ImportError:
        found = None
    if found is not function:
        raise TypeError(f"a compiled form's function must be defined at the top level of an "
                        f"importable module: {module}.{name} is not")
    return module, name


def _imports(tree: ast.AST, package: str | None) -> list[str]:
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = importlib.util.resolve_name("." * node.level + (node.module or ""),
                                                   package or "")
            else:
                base = node.module or ""
            names.append(base)
            for alias in node.names:  # ``from pkg import module``
                names.append(f"{base}.{alias.name}")
    return names


def source_closure(module: str, _seen: dict[str, str] | None = None) -> dict[str, str]:
    """``{module: source}`` of ``module`` and of every module it imports, recursively,
    from its own top-level package or from shiptrack (not numpy, numba, the standard
    library)."""
    seen: dict[str, str] = {} if _seen is None else _seen
    if module in seen:
        return seen
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return seen
    source = Path(spec.origin).read_text(encoding="utf-8")
    seen[module] = source
    roots = {module.split(".")[0], "shiptrack"}
    package = module if spec.submodule_search_locations else module.rpartition(".")[0]
    for name in _imports(ast.parse(source), package):
        if name.split(".")[0] in roots and name not in seen:
            try:
                source_closure(name, seen)
            except (ImportError, ValueError):
                continue  # ``from pkg import attribute``: not a module
    return seen


def driver_source(controller: tuple[str, str], observer: tuple[str, str] | None,
                  state_inputs: bool) -> str:
    """The driver module's source for the kernels ``(module, name)``."""
    spec = importlib.util.find_spec(_TEMPLATE)
    template = Path(spec.origin).read_text(encoding="utf-8")
    head, rest = template.split(_BEGIN, 1)
    _, tail = rest.split(_END, 1)
    obs = observer or ("shiptrack.sim.compiled.sampled_kernels", "no_observer")
    header = (f"{_BEGIN}\nfrom {controller[0]} import {controller[1]} as CONTROLLER\n"
              f"from {obs[0]} import {obs[1]} as OBSERVER\n\n"
              f"STATE_INPUTS = {bool(state_inputs)}\nHAS_OBSERVER = {observer is not None}\n"
              f"{_END}")
    note = ('"""Generated by shiptrack.sim.compiled.generated from its template '
            f'{_TEMPLATE}: the driver for the controller {controller[0]}.{controller[1]} '
            f'and the observer {obs[0]}.{obs[1]}; do not edit."""\n\n')
    return note + head.split('"""', 2)[2].lstrip("\n") + header + tail


def generated_dir() -> Path:
    """Where the generated drivers live (created if need be)."""
    root = os.environ.get("NUMBA_CACHE_DIR", "")
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    candidates = ([Path(root) / "shiptrack-generated"] if root else []) + [
        Path(xdg) / "shiptrack" / "generated"]
    for directory in candidates:
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(directory, os.W_OK):
            return directory
    if not _TMP:
        _TMP.append(tempfile.mkdtemp(prefix="shiptrack-generated-"))
    return Path(_TMP[0])


def _key(source: str, modules: dict[str, str]) -> str:
    import numba

    h = hashlib.sha256()
    for part in (source, numba.__version__, sys.version,
                 *(f"{name}\n{modules[name]}" for name in sorted(modules))):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:24]


def _write_atomic(path: Path, text: str) -> None:
    if path.exists():
        return
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _refresh_kernel(function: Any, module: str, name: str, directory: Path) -> None:
    """Flush a plugin kernel's numba cache when a module it imports changed (numba 1833)."""
    if module == "shiptrack" or module.startswith("shiptrack."):
        return  # the built-in blocks: shiptrack.sim.compiled.cache.ensure_fresh
    closure = source_closure(module)
    stamp = hashlib.sha256("\0".join(f"{k}\n{closure[k]}" for k in sorted(closure))
                           .encode()).hexdigest()
    marker = directory / "kernels" / f"{module}.{name}.stamp"
    try:
        if marker.exists() and marker.read_text() == stamp:
            return
        cache = getattr(function, "_cache", None)
        if cache is not None and callable(getattr(cache, "flush", None)):
            cache.flush()
        marker.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic_replace(marker, stamp)
    except OSError:
        return


def _write_atomic_replace(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        handle.write(text)
    os.replace(tmp, path)


def driver(controller: Any, observer: Any, state_inputs: bool) -> ModuleType:
    """The driver module (``run_one``, ``run_batch``) for two compiled functions.

    Parameters
    ----------
    controller : numba dispatcher
        The controller's compiled ``step``.
    observer : numba dispatcher or None
        The observer's compiled ``update`` (None: no observer).
    state_inputs : bool
        The controller takes ``[eta, nu]`` (an observer's estimate or the true
        state), else measurements.
    """
    cname = kernel_name(controller)
    oname = None if observer is None else kernel_name(observer)
    source = driver_source(cname, oname, state_inputs)
    closure = source_closure(_TEMPLATE)
    for mod in {cname[0], *(() if oname is None else (oname[0],))}:
        source_closure(mod, closure)
    module_name = f"shiptrack_sampled_driver_{_key(source, closure)}"
    if module_name in _LOADED:
        return _LOADED[module_name]
    directory = generated_dir()
    _refresh_kernel(controller, *cname, directory)
    if observer is not None:
        _refresh_kernel(observer, *oname, directory)
    path = directory / f"{module_name}.py"
    _write_atomic(path, source)
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    _LOADED[module_name] = module
    return module
