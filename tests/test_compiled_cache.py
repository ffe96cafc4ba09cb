"""The compile marker and :func:`ensure_fresh`: no stale machine code from the shared equations.

numba invalidates a function's disk cache only when its own source file
changes; both engines inline :mod:`shiptrack.sim.compiled.equations`.  The
marker is therefore stamped with that file too, and ``ensure_fresh`` flushes
an engine's numba cache when the marker for the current stamps is missing.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from shiptrack.sim.compiled import cache

EQUATIONS = "shiptrack.sim.compiled.equations"


@pytest.mark.parametrize("group", cache.GROUPS)
def test_marker_is_stamped_with_the_shared_equations(group, monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert cache.source_modules(group) == (cache.KERNEL_MODULES[group], EQUATIONS)
    before = cache.marker_path(group)
    assert before is not None and before.parent == tmp_path
    assert cache.marker_path(group) == before  # deterministic
    real = cache._stamp

    def touched(name):
        def stamp(path):
            return real(path) + ("+edited" if path and path.endswith(name) else "")
        return stamp

    engine_file = Path(importlib.util.find_spec(cache.KERNEL_MODULES[group]).origin).name
    for edited in ("equations.py", engine_file):
        monkeypatch.setattr(cache, "_stamp", touched(edited))
        after = cache.marker_path(group)
        assert after is not None and after.parent == tmp_path
        assert after.name != before.name, f"an edit of {edited} must change the marker"
    monkeypatch.setattr(cache, "_stamp", touched("no-such-file.py"))
    assert cache.marker_path(group) == before


def test_the_two_engines_have_different_markers(monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert cache.marker_path("continuous") != cache.marker_path("sampled")


FAKE_ENGINE = '''
class _Cache:
    def __init__(self, index):
        self._cache_file = type("F", (), {"_index_path": index})()
        self.flushed = 0

    def flush(self):
        self.flushed += 1


class _Dispatcher:
    def __init__(self, name, module, index):
        self.py_func = type("P", (), {"__module__": module, "__name__": name})()
        self._cache = _Cache(index)


INDEX = {index!r}
own = _Dispatcher("own", __name__, INDEX)
own2 = _Dispatcher("own2", __name__, INDEX)
never_cached = _Dispatcher("never_cached", __name__, INDEX + ".missing")
imported = _Dispatcher("imported", "somewhere.else", INDEX)
not_a_dispatcher = 3.0
'''


@pytest.fixture
def fake_group(monkeypatch, tmp_path):
    """A group ``fake`` whose kernel module holds fake dispatchers (no numba)."""
    src = tmp_path / "src"
    src.mkdir()
    index = tmp_path / "f.nbi"
    index.write_bytes(b"")
    text = FAKE_ENGINE.replace("{index!r}", repr(str(index)))
    (src / "fake_engine_for_cache_test.py").write_text(text)
    monkeypatch.syspath_prepend(str(src))
    monkeypatch.setitem(cache.KERNEL_MODULES, "fake", "fake_engine_for_cache_test")
    monkeypatch.setattr(cache, "SHARED_MODULES", ())  # checking them would import numba
    monkeypatch.setattr(cache, "_CHECKED", set())
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delitem(sys.modules, "fake_engine_for_cache_test", raising=False)
    return importlib.import_module("fake_engine_for_cache_test")


def test_ensure_fresh_flushes_the_engine_when_the_marker_is_missing(fake_group):
    m = fake_group
    assert not cache.marker_path("fake").exists()
    assert cache.ensure_fresh("fake") is True
    assert (m.own._cache.flushed, m.own2._cache.flushed) == (1, 1)
    assert m.imported._cache.flushed == 0  # the shared module's own cache is numba's business
    assert m.never_cached._cache.flushed == 0  # no index: nothing to flush, no file created
    assert cache.ensure_fresh("fake") is False  # once per process
    assert m.own._cache.flushed == 1


def test_ensure_fresh_trusts_a_present_marker(fake_group):
    m = fake_group
    cache.mark_compiled("fake")
    assert cache.marker_path("fake").exists()
    assert cache.ensure_fresh("fake") is False
    assert m.own._cache.flushed == 0 and m.own2._cache.flushed == 0


@pytest.mark.parametrize(
    ("group", "names"),
    [("continuous", {"integrate", "integrate_many", "rhs", "jacobian", "controller_step"}),
     ("sampled", {"integrate_hold", "read_sensors", "rhs", "plant_acceleration",
                  "sampled_command", "update", "pd_step"})],
)
def test_ensure_fresh_covers_every_dispatcher_of_the_real_engines(group, names):
    # the kernel module and its EXTRA_MODULES (the sampled loop's built-in blocks)
    module = importlib.import_module(cache.KERNEL_MODULES[group])
    found = {d.py_func.__name__ for name in cache.engine_modules(group)
             for d in cache._dispatchers(importlib.import_module(name))}
    assert names <= found
    equations = importlib.import_module(EQUATIONS)
    shared = {d.py_func.__name__ for d in cache._dispatchers(equations)}
    assert {"law16_body", "wrap_angle", "coriolis_force"} <= shared
    # the engine modules import the shared kernels; those are not flushed as the engine's
    assert not any(d.py_func.__module__ != module.__name__ for d in cache._dispatchers(module))


def test_cache_module_and_cold_policy_import_no_numba(tmp_path):
    code = textwrap.dedent("""
        import sys
        from shiptrack.sim.compiled import cache, policy
        print(callable(cache.ensure_fresh), policy.compiled(), policy.compiled("sampled"),
              "numba" in sys.modules)
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty")}
    out = subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=60,
                         capture_output=True, text=True)
    # ensure_fresh exists; both engines read as not compiled (no marker in the empty
    # cache dir); and answering that did not import numba.
    assert out.stdout.split() == ["True", "False", "False", "False"]


# -- the real thing: numba, an inlined shared kernel, a source edit ------------------

TOY_EQUATIONS = '''
from numba import njit


@njit(cache=True, inline="always")
def g(x):
    return x + {add}
'''

TOY_ENGINE = '''
import os

from numba import njit

from toy_equations_for_cache_test import g


@njit(cache=True)
def f(x):
    return 2.0 * g(x)


FAILS = [int(os.environ.get("TOY_LOAD_FAILS", "0"))]


def warm_up():
    """policy.ensure_compiled's hook; fails TOY_LOAD_FAILS times, as a bad load would."""
    f(1.0)
    if FAILS[0] > 0:
        FAILS[0] -= 1
        raise RuntimeError("simulated failure to load from the cache")
'''

DRIVER = '''
import json
import sys

from shiptrack.sim.compiled import cache

cache.KERNEL_MODULES["toy"] = "toy_engine_for_cache_test"
cache.SHARED_MODULES = ("toy_equations_for_cache_test",)
flushed = cache.ensure_fresh("toy") if sys.argv[1] == "fresh" else None
marker = cache.marker_path("toy")
had_marker = marker.exists()
import toy_engine_for_cache_test as eng

value = eng.f(1.0)
cache.mark_compiled("toy")
print(json.dumps({"flushed": flushed, "value": value, "had_marker": had_marker,
                  "hits": sum(eng.f.stats.cache_hits.values())}))
'''


def test_ensure_fresh_recompiles_after_an_edit_of_the_inlined_equations(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    eq = src / "toy_equations_for_cache_test.py"
    eq.write_text(TOY_EQUATIONS.format(add="1.0"))
    (src / "toy_engine_for_cache_test.py").write_text(TOY_ENGINE)
    (tmp_path / "driver.py").write_text(DRIVER)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache"),
           "PYTHONPATH": os.pathsep.join([str(src), os.environ.get("PYTHONPATH", "")]),
           "PYTHONDONTWRITEBYTECODE": "1"}

    def run(mode):
        out = subprocess.run([sys.executable, str(tmp_path / "driver.py"), mode], env=env,
                             check=True, capture_output=True, text=True, timeout=120)
        return json.loads(out.stdout.strip().splitlines()[-1])

    first = run("fresh")
    assert first["value"] == 4.0 and first["flushed"] is True and not first["had_marker"]
    assert run("fresh") == {"flushed": False, "value": 4.0, "had_marker": True, "hits": 1}

    st = eq.stat()
    eq.write_text(TOY_EQUATIONS.format(add="10.0"))  # a different size and mtime
    os.utime(eq, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))

    stale = run("plain")  # what numba alone does: the caller's cache is still trusted
    assert not stale["had_marker"]  # the edit changed the marker's name
    assert stale["value"] == 4.0, "numba now tracks inlined sources; ensure_fresh may go"

    eq.write_text(TOY_EQUATIONS.format(add="100.0"))
    os.utime(eq, ns=(st.st_atime_ns, st.st_mtime_ns + 2 * 10**9))
    fresh = run("fresh")
    assert fresh["flushed"] is True and fresh["value"] == 202.0 and fresh["hits"] == 0
    again = run("fresh")  # the marker is back: the recompiled code is loaded, not flushed
    assert again == {"flushed": False, "value": 202.0, "had_marker": True, "hits": 1}


# -- repair: a corrupt or partial cache, no writable cache folder, stale locks --------

REPAIR_DRIVER = '''
import json
import sys

from shiptrack.sim.compiled import cache, policy

mode = sys.argv[1]
if mode.startswith("nodisk"):  # numba can write no cache folder (as for a read-only install)
    from numba.core import caching

    def refuse(self):
        raise PermissionError(13, "Permission denied", self.get_cache_path())

    caching._CacheLocator.ensure_cache_path = refuse
if mode == "nodisk-plain":
    try:
        import toy_engine_for_cache_test  # noqa: F401
    except RuntimeError as exc:
        print(json.dumps({"error": str(exc)}))
    raise SystemExit(0)
cache.KERNEL_MODULES["toy"] = "toy_engine_for_cache_test"
cache.SHARED_MODULES = ("toy_equations_for_cache_test",)
cache.ENTRY_POINTS["toy"] = (("toy_engine_for_cache_test", "f"),)
policy._WARM_UP["toy"] = "toy_engine_for_cache_test"
policy.COMPILE_SECONDS["toy"] = "1 s"
state = policy.ensure_compiled("toy")
assert policy.ensure_compiled("toy") == state  # once per process
import toy_engine_for_cache_test as eng

print(json.dumps({"state": state, "value": eng.f(1.0), "disk": cache.disk_cache("toy"),
                  "hits": sum(eng.f.stats.cache_hits.values()),
                  "marker": cache.marker_path("toy").exists()}))
'''


@pytest.fixture
def toy(tmp_path):
    """Run REPAIR_DRIVER on a toy engine with its own NUMBA_CACHE_DIR: ``(run, cache dir)``."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "toy_equations_for_cache_test.py").write_text(TOY_EQUATIONS.format(add="1.0"))
    (src / "toy_engine_for_cache_test.py").write_text(TOY_ENGINE)
    (tmp_path / "driver.py").write_text(REPAIR_DRIVER)
    numba_cache = tmp_path / "numba-cache"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(numba_cache),
           "PYTHONPATH": os.pathsep.join([str(src), os.environ.get("PYTHONPATH", "")]),
           "PYTHONDONTWRITEBYTECODE": "1"}

    def run(mode="plain", **extra):
        out = subprocess.run([sys.executable, str(tmp_path / "driver.py"), mode],
                             env={**env, **extra}, check=True, capture_output=True, text=True,
                             timeout=120)
        return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr.strip().splitlines()

    return run, numba_cache


def _toy_files(numba_cache, suffix):
    return sorted(numba_cache.rglob(f"toy_engine_for_cache_test.f-*{suffix}"))


@pytest.mark.parametrize("damage", ["truncate data", "garbage index", "delete data"])
def test_a_corrupt_or_partial_cache_is_discarded_and_rebuilt_with_one_line(toy, damage):
    run, numba_cache = toy
    first, lines = run()
    assert first == {"state": "compiled", "value": 4.0, "disk": True, "hits": 0,
                     "marker": True}
    assert len(lines) == 1 and "compiling the compiled toy once (about 1 s)" in lines[0]
    warm, lines = run()
    assert warm["state"] == "loaded" and warm["hits"] == 1 and lines == []
    (data,), (index,) = _toy_files(numba_cache, ".nbc"), _toy_files(numba_cache, ".nbi")
    if damage == "truncate data":
        data.write_bytes(data.read_bytes()[:100])
    elif damage == "garbage index":
        index.write_bytes(b"this is not a numba index")
    else:
        data.unlink()
    repaired, lines = run()
    assert repaired == {"state": "repaired", "value": 4.0, "disk": True, "hits": 0,
                        "marker": True}
    corrupt = [line for line in lines if "corrupt or incomplete" in line]
    assert len(corrupt) == 1 and "discarded it" in corrupt[0], lines
    again, lines = run()  # rebuilt for good: loaded, silently
    assert again["state"] == "loaded" and again["hits"] == 1 and lines == []


def test_a_failed_load_is_retried_once_on_a_fresh_compile(toy):
    run, _ = toy
    run()
    state, lines = run(TOY_LOAD_FAILS="1")
    assert state["state"] == "repaired" and state["value"] == 4.0
    assert any("simulated failure to load" in line and "discarded the cache" in line
               for line in lines)
    with pytest.raises(subprocess.CalledProcessError) as err:  # fails afresh: a real error
        run(TOY_LOAD_FAILS="2")
    assert "simulated failure to load" in err.value.stderr


def test_a_deleted_marker_means_one_foreground_compile_then_warm_runs(toy):
    run, numba_cache = toy
    run()
    (marker,) = numba_cache.glob("shiptrack-compiled-toy-*")
    marker.unlink()
    state, lines = run()  # cannot tell a stale cache: flushed, compiled in the foreground
    assert state["state"] == "compiled" and state["hits"] == 0 and state["marker"]
    assert any("compiling the compiled toy once" in line for line in lines)
    assert run()[0]["state"] == "loaded"


def test_no_writable_cache_folder_compiles_in_process_with_one_line(toy):
    run, numba_cache = toy
    plain, _ = run("nodisk-plain")  # what numba alone does: the engine cannot be imported
    assert "cannot cache function" in plain["error"]
    for _ in range(2):  # every run compiles (there is no cache), and says so
        state, lines = run("nodisk")
        assert state == {"state": "compiled without a disk cache", "value": 4.0,
                         "disk": False, "hits": 0, "marker": False}
        notice = [line for line in lines if "no writable cache folder" in line]
        assert len(notice) == 1, lines
        assert any("without a disk cache" in line for line in lines)
    assert not list(numba_cache.rglob("*.nb[ic]"))
