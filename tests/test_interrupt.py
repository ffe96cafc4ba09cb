"""Ctrl-C during batches: acted on between chunks, finished runs kept (issues 9 and 13)."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

import shiptrack
from shiptrack.sim.compiled.batch import monte_carlo, simulate_batch
from shiptrack.sim.compiled.chunking import Chunks, DeferredInterrupt


def _ctrl_c_after_first_chunk():
    calls = []

    def hook(done, total):
        calls.append(done)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # as a user's Ctrl-C during the chunk

    return hook, calls


def test_continuous_batch_stops_between_chunks_and_keeps_finished_runs():
    base = shiptrack.load_scenario("paper-fig2", {"simulation.t_final": 5.0})
    runs = monte_carlo(base, 12, seed=3)
    full = simulate_batch(runs, threads=2)
    assert full.completed.all() and not full.interrupted
    hook, calls = _ctrl_c_after_first_chunk()
    part = simulate_batch(runs, threads=2, progress=hook)
    assert part.interrupted and calls == [2]  # the first chunk is one run per thread
    assert part.completed.tolist() == [True, True] + [False] * 10
    np.testing.assert_array_equal(part.y_end[:2], full.y_end[:2])
    assert part.status[:2] == full.status[:2] and part.status[2:] == [None] * 10
    assert np.isnan(part.t_end[2:]).all()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_chunks_are_sized_from_the_measured_speed():
    chunks = Chunks(1000, threads=2, target_s=0.5)
    assert chunks.size == 2  # first chunk: one run per thread
    chunks._record(2, 0.01)  # 200 runs/s -> 100 runs in 0.5 s
    assert chunks.size == 64  # capped at 32 per thread
    chunks._record(64, 64.0)  # 1 run/s -> never fewer than one per thread
    assert chunks.size == 2
    chunks = Chunks(10, threads=2, size=3)
    assert [len(r) for r in chunks] == [3, 3, 3, 1]
    with pytest.raises(ValueError, match="chunk_size"):
        Chunks(10, threads=2, size=0)


def test_a_second_ctrl_c_while_one_is_held_raises_at_once():
    with pytest.raises(KeyboardInterrupt), DeferredInterrupt() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.hit
        os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_robustness_writes_what_finished_before_ctrl_c(tmp_path, monkeypatch, capsys):
    """Ctrl-C during the second table's sweep: the page holds the first table, is written,
    and the command exits 130; the next run resumes (the finished table is not rerun)."""
    from shiptrack.cli import main
    from shiptrack.studies import robustness, sweep

    real = sweep.run
    calls = []

    def ctrl_c_on_second(spec, out, **kwargs):
        calls.append(out)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)  # as a user's Ctrl-C during the sweep
        return real(spec, out, **kwargs)

    monkeypatch.setattr(sweep, "run", ctrl_c_on_second)
    out, work = tmp_path / "rob.md", tmp_path / "work"
    args = ["robustness", "--quick", "--out", str(out), "--workers", "1", "--work", str(work)]
    assert main(args) == 130
    text = out.read_text()
    total = len(robustness.specs(quick=True))
    assert total >= 2
    assert f"Interrupted (Ctrl-C): 1 of {total} tables finished" in text
    first, second = robustness.QUICK[:2]
    assert f"#### {robustness.TABLES[first]}" in text
    assert f"#### {robustness.TABLES[second]}" not in text
    assert robustness.check_page(text) == []  # what it states, it states from the table
    stamp = [p.stat().st_mtime_ns for p in (work / first / "parts").glob("*.parquet")]
    monkeypatch.setattr(sweep, "run", real)
    assert main(args) == 0
    assert [p.stat().st_mtime_ns for p in (work / first / "parts").glob("*.parquet")] == stamp
    assert "Interrupted" not in out.read_text()


def test_sweep_ctrl_c_line_points_to_resume(tmp_path, monkeypatch, capsys):
    """The sweep's Ctrl-C line gives the command that continues it (--resume)."""
    from shiptrack.cli import main
    from shiptrack.studies import sweep

    def ctrl_c(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "run", ctrl_c)
    spec, out = tmp_path / "my spec.toml", tmp_path / "out"
    spec.write_text('base = "paper-fig1"\n')
    assert main(["sweep", str(spec), "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert err.startswith("shiptrack: interrupted (Ctrl-C); the chunks already committed in ")
    assert f"`shiptrack sweep '{spec}' --out {out} --resume` runs only the missing ones" in err
    assert "run folder" not in err
