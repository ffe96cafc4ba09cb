"""The compiled sampled loop's tick for one controller and observer pair, generated.

numba cannot cache a function that closes over another compiled function, and a
numba function passed as an argument specialises its caller (each pair would compile
the whole loop again).  So for each pair of compiled forms
(``shiptrack.blocks.CompiledForm``, built-in or a plugin's) :func:`driver` writes a
small module from the template :mod:`shiptrack.sim.compiled.sampled_driver`: its
header imports the two kernels by their module and name, and numba compiles its
``tick``, a C callback (``numba.cfunc``) of one fixed signature, on first use and
caches it on disk (``cache=True``).  The loop
(:func:`shiptrack.sim.compiled.sampled_kernels.run_one`, ``run_batch``) takes the tick
as a first-class function of that signature, so it is compiled once, whatever the
blocks, and a new pair compiles only its tick.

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


def _imports(tree: ast.Module, package: str | None) -> list[str]:
    """The modules a module imports at its top level (all a numba function can see)."""
    names: list[str] = []
    for node in tree.body:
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


#: Sources read in this process: ``{(file, mtime_ns, size): (source, imports)}``.
_SOURCES: dict[tuple[str, int, int], tuple[str, list[str]]] = {}


def _follows(name: str, root: str) -> bool:
    """Whether the closure of a module of the package ``root`` follows an import of ``name``:
    the package's own modules, and shiptrack's compiled code."""
    return name.split(".")[0] == root or name.startswith("shiptrack.sim.compiled.")


def source_closure(module: str, _seen: dict[str, str] | None = None) -> dict[str, str]:
    """``{module: source}`` of ``module`` and of every module it imports at its top level,
    recursively, from its own top-level package or from shiptrack's compiled code
    (:mod:`shiptrack.sim.compiled`; not numpy, numba, the standard library)."""
    seen: dict[str, str] = {} if _seen is None else _seen
    if module in seen:
        return seen
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        spec = None  # ``from pkg import attribute``: not a module
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return seen
    st = os.stat(spec.origin)
    key = (spec.origin, st.st_mtime_ns, st.st_size)  # an edited file is read again
    if key not in _SOURCES:
        source = Path(spec.origin).read_text(encoding="utf-8")
        package = module if spec.submodule_search_locations else module.rpartition(".")[0]
        _SOURCES[key] = (source, _imports(ast.parse(source), package))
    source, imported = _SOURCES[key]
    seen[module] = source
    root = module.split(".")[0]
    for name in imported:
        if name not in seen and _follows(name, root):
            source_closure(name, seen)
    return seen


def driver_source(controller: tuple[str, str], observer: tuple[str, str] | None,
                  state_inputs: bool, allocator: tuple[str, str] | None = None,
                  bias_at: int = -1) -> str:
    """The driver module's source for the kernels ``(module, name)``; ``bias_at``: the
    index of the observer's bias estimate in its state, fed forward (-1: none)."""
    spec = importlib.util.find_spec(_TEMPLATE)
    template = Path(spec.origin).read_text(encoding="utf-8")
    head, rest = template.split(_BEGIN, 1)
    _, tail = rest.split(_END, 1)
    obs = observer or ("shiptrack.sim.compiled.sampled_kernels", "no_observer")
    alloc = allocator or ("shiptrack.sim.compiled.sampled_kernels", "no_allocator")
    header = (f"{_BEGIN}\nfrom {controller[0]} import {controller[1]} as CONTROLLER\n"
              f"from {obs[0]} import {obs[1]} as OBSERVER\n"
              f"from {alloc[0]} import {alloc[1]} as ALLOCATOR\n\n"
              f"STATE_INPUTS = {bool(state_inputs)}\nHAS_OBSERVER = {observer is not None}\n"
              f"HAS_ALLOCATOR = {allocator is not None}\nBIAS_AT = {int(bias_at)}\n{_END}")
    note = ('"""Generated by shiptrack.sim.compiled.generated from its template '
            f'{_TEMPLATE}: the driver for the controller {controller[0]}.{controller[1]} '
            f'and the observer {obs[0]}.{obs[1]}'
            + ("" if allocator is None else f' and the allocator {alloc[0]}.{alloc[1]}')
            + '; do not edit."""\n\n')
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


def driver(controller: Any, observer: Any, state_inputs: bool,
           allocator: Any = None, bias_at: int = -1) -> ModuleType:
    """The generated module (its ``tick``) for two compiled functions.

    Parameters
    ----------
    controller : numba dispatcher
        The controller's compiled ``step``.
    observer : numba dispatcher or None
        The observer's compiled ``update`` (None: no observer).
    state_inputs : bool
        The controller takes ``[eta, nu]`` (an observer's estimate or the true
        state), else measurements.
    allocator : numba dispatcher or None
        The allocator's compiled ``step`` (a thruster layout; None: none).
    bias_at : int
        Index of the observer's bias estimate ``b_hat`` in its state, which the tick
        feeds forward, ``command -= R(psi_hat)^T b_hat`` (a controller with
        ``bias_feedforward``; -1: none).
    """
    cname = kernel_name(controller)
    oname = None if observer is None else kernel_name(observer)
    aname = None if allocator is None else kernel_name(allocator)
    source = driver_source(cname, oname, state_inputs, aname, bias_at)
    closure = source_closure(_TEMPLATE)
    for mod in {cname[0], *(() if oname is None else (oname[0],)),
                *(() if aname is None else (aname[0],))}:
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
