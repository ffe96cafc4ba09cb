"""The real-time step (shiptrack.sim.realtime): one tick of the sampled loop's blocks.

A recorded readable run of the sampled loop is the independent reference: replaying
its measurements through the step must give its commands again, readable bit for bit
(the same control_tick), compiled to rounding (the compiled loop's tick).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import shiptrack
from shiptrack.blocks import Measurement
from shiptrack.sim import realtime
from shiptrack.sim.realtime import CompiledStep, ReadableStep, as_measurement, realtime_step


def _scenario(t_final: float, **over):
    return shiptrack.load_scenario("realistic-cybership2", {
        "simulation.t_final": t_final, "simulation.engine": "reference", **over})


def _replay(stepper, run):
    meas = np.column_stack([run.position_measured, run.heading_measured,
                            run.yaw_rate_measured])
    return np.array([np.array(stepper.step(t, list(m))) for t, m in zip(run.t, meas)])


@pytest.fixture(scope="module")
def atan_run():
    sc = _scenario(4.0)
    run = shiptrack.simulate(sc)
    assert run.success and run.stats["engine"] == "readable"
    return sc, run


@pytest.fixture(scope="module")
def ekf_pd_run():
    sc = _scenario(3.0, **{"controller.type": "pd", "observer.type": "ekf"})
    run = shiptrack.simulate(sc)
    assert run.success and run.stats["engine"] == "readable"
    return sc, run


def test_readable_step_replays_the_sampled_run_exactly(atan_run):
    sc, run = atan_run
    cmd = _replay(realtime_step(sc), run)
    assert np.array_equal(cmd, run.tau_command)


def test_readable_step_with_an_observer_replays_the_run(ekf_pd_run):
    sc, run = ekf_pd_run
    stepper = realtime_step(sc)
    cmd = _replay(stepper, run)
    assert np.array_equal(cmd, run.tau_command)
    assert np.allclose(stepper.estimate.eta, run.signals["estimate.eta"][-1], rtol=0, atol=0)


def test_compiled_step_matches_the_readable_run(atan_run):
    sc, run = atan_run
    stepper = realtime_step(sc, engine="compiled")
    cmd = _replay(stepper, run)
    scale = np.max(np.abs(run.tau_command))
    assert np.max(np.abs(cmd - run.tau_command)) <= 1e-12 * scale
    stepper.reset()  # the first states again: the same commands
    assert np.max(np.abs(_replay(stepper, run) - cmd)) == 0.0


def test_compiled_ekf_pd_step_matches_the_readable_run(ekf_pd_run):
    sc, run = ekf_pd_run
    cmd = _replay(realtime_step(sc, engine="compiled"), run)
    scale = np.max(np.abs(run.tau_command))
    assert np.max(np.abs(cmd - run.tau_command)) <= 1e-9 * scale


def test_compiled_step_packs_every_argument_of_the_tick(ekf_pd_run):
    """The step calls ``tick_packed`` with the tick's arguments in ``TICK_SIGNATURE``'s
    order (19 since the allocator's five; the step once passed the first 14 only)."""
    from shiptrack.sim.compiled.generated import driver
    from shiptrack.sim.compiled.sampled_kernels import TICK_SIGNATURE

    kinds = realtime._c_types()
    assert len(kinds) + 1 == len(TICK_SIGNATURE.args) == 19
    stepper = realtime_step(ekf_pd_run[0], engine="compiled")
    sd = driver(*stepper._pack["pair"])
    assert len(stepper._args) == 2
    assert stepper._pointers.size == kinds.count("double*") == sd.N_PACKED_POINTERS
    assert stepper._integers.size == len(kinds) - sd.N_PACKED_POINTERS == sd.N_PACKED_INTEGERS
    assert stepper._pointers[7] == stepper._io.ctypes.data  # io, the eighth pointer
    assert stepper._integers[3] == stepper._ob.size  # nos, the fourth integer


def test_compiled_step_allocates_no_array(atan_run):
    sc, run = atan_run
    stepper = realtime_step(sc, engine="compiled")
    m = [float(run.position_measured[5, 0]), float(run.position_measured[5, 1]),
         float(run.heading_measured[5]), float("nan")]
    first = stepper.step(0.0, m)
    for n in range(1, 50):  # warm
        assert stepper.step(n * stepper.period, m) is first  # one array, overwritten

    def traced(call):
        tracemalloc.start()
        try:
            base, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for n in range(50, 2050):
                call(n * stepper.period)
            now, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        return now - base, peak - base

    kept, peak = traced(lambda t: stepper.step(t, m))
    # the bare ctypes call of the compiled tick, on the same arrays: its own marshalling
    # (ctypes' argument objects) is the floor a call from Python costs
    _, floor = traced(lambda t: stepper._tick(t, *stepper._args))
    # nothing kept but the loop's own int (an ndarray object alone is 112 bytes or more)
    assert kept < 112
    assert peak - floor < 112  # the step adds not one transient array to the call
    # the readable step allocates arrays every step (the check above would see them)
    readable = realtime_step(sc)
    tracemalloc.start()
    try:
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for n in range(20):
            readable.step(n * readable.period, m)
        _, rpeak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert rpeak - base > 512


def test_bad_input_is_refused():
    sc = _scenario(1.0, **{"controller.type": "pd"})  # a full-state law, no observer
    with pytest.raises(ValueError, match="observer"):
        ReadableStep(sc.sampled.controller)
    with pytest.raises(ValueError, match="observer"):
        CompiledStep(sc.sampled.controller)
    with pytest.raises(ValueError, match="measurement"):
        as_measurement([1.0, 2.0])
    with pytest.raises(ValueError, match="engine"):
        realtime_step(_scenario(1.0), engine="fast")
    assert as_measurement([1.0, float("nan"), 0.5]) == Measurement(None, 0.5, None)


def test_step_bench_reports_percentiles(monkeypatch):
    from shiptrack.studies import step_bench

    monkeypatch.setattr(step_bench, "PAIRS", {"atan + filter": ({}, ("compiled", "readable"))})
    res = step_bench.run_step_bench(quick=True, log=lambda s: None)
    rows = {r["engine"]: r for r in res["rows"]}
    for r in rows.values():
        assert 0 < r["p50_us"] <= r["p99_us"] <= r["max_us"]
        assert r["steps"] == 300
    assert list(res["targets"]) == ["step p99 < 5 us (atan + filter, compiled)"]
    assert "| atan + filter | compiled |" in res["table"]


def test_the_ctypes_fallback_gives_the_same_commands(atan_run, monkeypatch):
    sc, run = atan_run
    fast = realtime_step(sc, engine="compiled")
    monkeypatch.setitem(__import__("sys").modules, "cffi", None)  # import cffi fails
    slow = realtime_step(sc, engine="compiled")
    assert slow.caller == "ctypes"
    assert np.array_equal(_replay(slow, run), _replay(fast, run))
