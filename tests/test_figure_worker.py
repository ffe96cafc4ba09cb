"""The figure helper process of ``shiptrack run``: same files, errors reach the caller,
and a dead or disabled helper falls back to drawing in-process."""

from __future__ import annotations

import pytest

from shiptrack import load_scenario
from shiptrack.io.figure_worker import FigureWorker
from shiptrack.io.output import FIGURES, write_run
from shiptrack.sim.continuous import simulate_reference

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def result():
    return simulate_reference(load_scenario("paper-fig1", {"simulation.t_final": 2.0}))


def _check_pngs(directory):
    for name in FIGURES.values():
        data = (directory / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name


def test_helper_draws_every_figure(result, tmp_path):
    worker = FigureWorker.start()
    assert not worker.in_process
    summary = write_run(result, tmp_path, worker=worker)
    assert summary["figures"] == list(FIGURES.values())
    _check_pngs(tmp_path)


def test_helper_errors_reach_the_caller_as_oserror(result, tmp_path):
    worker = FigureWorker.start()
    worker.submit(result, tmp_path / "no" / "such" / "dir")
    with pytest.raises(OSError) as info:
        worker.collect()
    assert "no/such/dir" in str(info.value.filename)


def test_dead_helper_falls_back_to_drawing_here(result, tmp_path):
    worker = FigureWorker.start()
    worker._proc.kill()
    worker._proc.wait()
    summary = write_run(result, tmp_path, worker=worker)
    assert summary["figures"] == list(FIGURES.values())
    _check_pngs(tmp_path)


def test_helper_can_be_switched_off(result, tmp_path, monkeypatch):
    monkeypatch.setenv("SHIPTRACK_FIGURE_WORKER", "0")
    worker = FigureWorker.start()
    assert worker.in_process
    write_run(result, tmp_path, worker=worker)
    _check_pngs(tmp_path)


def test_unused_helper_is_stopped_when_closed():
    worker = FigureWorker.start()
    proc = worker._proc
    worker.close()
    assert proc.returncode is not None


def test_helper_exits_cleanly_when_the_pipe_closes():
    worker = FigureWorker.start()
    proc = worker._proc
    proc.stdin.close()  # no result will come
    assert proc.wait(timeout=60) == 0
    worker.close()


def test_wire_format_is_data_only(result):
    """Header JSON + .npz: arrays round-trip exactly, and pickled objects are refused."""
    import io

    import numpy as np

    from shiptrack.io import figure_worker as fw
    from shiptrack.sim.plotting import PlotData

    data = PlotData.of(result)
    arrays = {k: v for k, v in vars(data).items() if isinstance(v, np.ndarray)}
    buf = io.BytesIO()
    fw._send(buf, {"title": data.title}, arrays)
    header, back = fw._receive(io.BytesIO(buf.getvalue()))
    assert header == {"title": data.title} and set(back) == set(arrays)
    for k, v in arrays.items():
        np.testing.assert_array_equal(back[k], v)
    evil = io.BytesIO()
    fw._send(evil, {}, {"x": np.array([object()], dtype=object)})
    with pytest.raises(ValueError, match="allow_pickle"):
        fw._receive(io.BytesIO(evil.getvalue()))


def test_settling_band_crosses_the_wire_and_is_drawn(result):
    """PlotData carries the scenario's bands to the helper, which draws them."""
    import io

    import numpy as np
    from matplotlib.figure import Figure

    from shiptrack.io import figure_worker as fw
    from shiptrack.sim.plotting import PlotData, plot

    data = PlotData.of(result)
    report = result.scenario.report
    np.testing.assert_array_equal(
        data.settle_band, [report.settle_position, report.settle_position, report.settle_heading])
    arrays = {k: v for k, v in vars(data).items() if isinstance(v, np.ndarray)}
    assert "settle_band" in arrays
    buf = io.BytesIO()
    fw._send(buf, {"title": data.title}, arrays)
    header, back = fw._receive(io.BytesIO(buf.getvalue()))
    received = PlotData(**back, title=header["title"])  # as the helper's main() builds it
    fig = plot(received, "errors", ax=Figure().subplots(2, 1))
    gids = {p.get_gid() for a in (fig.axes[0], fig.axes[2]) for p in a.patches}  # [2]: heading
    assert gids == {"settling-band-position", "settling-band-heading"}
    assert fig.axes[0].get_title() == data.title
