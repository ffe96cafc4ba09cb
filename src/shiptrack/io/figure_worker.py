"""Draw a run's figures in a helper process, overlapping the simulation.

``shiptrack run`` spends about half of a warm run importing matplotlib and
drawing three PNGs, and most of the rest importing numpy, numba and loading
the compiled kernels: work that shares no data until the result exists.  So
the command starts this worker first (:meth:`FigureWorker.start`); the worker
imports matplotlib on the second core while the main process loads the
scenario and simulates, receives the finished result over a pipe, draws, and
replies with the file names or the error.

The worker is a fresh interpreter (``python -m shiptrack.io.figure_worker``), not
a fork, so it is safe on every platform and next to threads.  The message is
data only: a JSON header (the title, the output directory) and the plotted
arrays, with the scenario's settling bands (``settle_band``), as an ``.npz`` read
with ``allow_pickle=False`` (:class:`shiptrack.sim.plotting.PlotData`).  If the
worker cannot be started or dies, :meth:`FigureWorker.write` draws in the
calling process instead, so no figure is lost.  ``SHIPTRACK_FIGURE_WORKER=0``
turns the worker off.
"""

from __future__ import annotations

import io
import json
import os
import struct
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np

if TYPE_CHECKING:
    from shiptrack.sim.result import SimulationResult

__all__ = ["FigureWorker", "main"]

# One message: two little-endian uint64 lengths, a UTF-8 JSON header and an .npz
# archive of plain float arrays (read with allow_pickle=False): data, never code.
_HEADER = struct.Struct("<QQ")


def _send(stream: BinaryIO, header: dict, arrays: dict[str, np.ndarray] | None = None) -> None:
    head = json.dumps(header).encode()
    buf = io.BytesIO()
    if arrays:
        np.savez(buf, **arrays)
    body = buf.getvalue()
    stream.write(_HEADER.pack(len(head), len(body)) + head + body)
    stream.flush()


def _read_exactly(stream: BinaryIO, size: int) -> bytes:
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the other process closed the pipe")
    return data


def _receive(stream: BinaryIO) -> tuple[dict, dict[str, np.ndarray]]:
    n_head, n_body = _HEADER.unpack(_read_exactly(stream, _HEADER.size))
    header = json.loads(_read_exactly(stream, n_head).decode())
    arrays: dict[str, np.ndarray] = {}
    if n_body:
        with np.load(io.BytesIO(_read_exactly(stream, n_body)), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    return header, arrays


class FigureWorker:
    """A helper process that writes the figures of one run.

    Use :meth:`start` before the simulation, :meth:`submit` once the result
    exists, and :meth:`collect` for the file names (or the error).
    """

    def __init__(self, proc: subprocess.Popen | None) -> None:
        self._proc = proc
        self._pending: tuple[SimulationResult, Path] | None = None

    @classmethod
    def start(cls) -> FigureWorker:
        """Start the helper interpreter; it imports matplotlib while the caller works.

        Never raises: without a helper (``SHIPTRACK_FIGURE_WORKER=0``, or the
        process could not start) the figures are drawn in this process.
        """
        if os.environ.get("SHIPTRACK_FIGURE_WORKER", "1") == "0":
            return cls(None)
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "shiptrack.io.figure_worker"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            )
        except OSError:
            return cls(None)
        return cls(proc)

    @property
    def in_process(self) -> bool:
        """True when no helper runs and the figures are drawn by the caller."""
        return self._proc is None

    def submit(self, result: SimulationResult, out_dir: Path) -> None:
        """Hand the result to the helper; returns at once (the helper draws meanwhile)."""
        from shiptrack.sim.plotting import PlotData

        self._pending = (result, Path(out_dir))
        if self._proc is None:
            return
        data = PlotData.of(result)
        arrays = {k: v for k, v in vars(data).items() if isinstance(v, np.ndarray)}
        header = {"out_dir": str(out_dir), "title": data.title}
        if data.thrusters is not None:   # a thruster layout: its traces as plain arrays
            extra, thr = data.thrusters.to_message()
            header.update(extra)
            arrays.update(thr)
        try:
            _send(self._proc.stdin, header, arrays)
            self._proc.stdin.close()
        except OSError:
            self._abandon()

    def collect(self) -> list[Path]:
        """Wait for the figures of :meth:`submit`; return their paths.

        Raises
        ------
        OSError
            When a figure file cannot be written (as :func:`write_figures` would).
        RuntimeError
            When drawing failed in the helper for another reason.
        """
        from shiptrack.sim.plotting import write_figures

        if self._pending is None:
            raise RuntimeError("collect() called before submit()")
        result, out_dir = self._pending
        if self._proc is None:
            return write_figures(result, out_dir)
        try:
            reply, _ = _receive(self._proc.stdout)
        except (EOFError, OSError, ValueError):
            self._abandon()
            return write_figures(result, out_dir)  # the helper died: draw here
        self._proc.wait()
        if reply["kind"] == "ok":
            return [out_dir / name for name in reply["files"]]
        if reply["kind"] == "oserror":
            raise OSError(reply["errno"], reply["strerror"], reply["filename"])
        raise RuntimeError(f"drawing the figures failed: {reply['message']}")

    def close(self) -> None:
        """Release the helper; one that never got a result is stopped at once."""
        self._abandon(kill=self._pending is None)

    def _abandon(self, kill: bool = False) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if kill and proc.poll() is None:
            proc.kill()  # it is only importing matplotlib: nothing to lose
        for stream in (proc.stdin, proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main() -> int:
    """The helper: import matplotlib, wait for one result on stdin, draw, reply on stdout."""
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    import matplotlib.figure  # noqa: F401  (the imports that overlap the run)
    import matplotlib.ticker  # noqa: F401

    from shiptrack.sim.plotting import PlotData, ThrusterTraces, write_figures

    try:
        header, arrays = _receive(stdin)
    except EOFError:
        return 0  # the parent needed no figures after all
    try:
        thrusters = ThrusterTraces.from_message(header, arrays)
        arrays = {k: v for k, v in arrays.items() if not k.startswith(ThrusterTraces.PREFIX)}
        data = PlotData(**arrays, title=str(header["title"]), thrusters=thrusters)
        paths = write_figures(data, Path(header["out_dir"]))
    except OSError as exc:
        _send(stdout, {"kind": "oserror", "errno": exc.errno, "strerror": exc.strerror,
                       "filename": None if exc.filename is None else str(exc.filename)})
        return 1
    except Exception as exc:  # reported to the parent, which raises it
        _send(stdout, {"kind": "error", "message": f"{type(exc).__name__}: {exc}"})
        return 1
    _send(stdout, {"kind": "ok", "files": [p.name for p in paths]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
