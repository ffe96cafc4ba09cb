"""Draw a run's figures in a helper process, overlapping the simulation.

``shiptrack run`` spends about half of a warm run importing matplotlib and
drawing three PNGs, and most of the rest importing numpy, numba and loading
the compiled kernels: work that shares no data until the result exists.  So
the command starts this worker first (:meth:`FigureWorker.start`); the worker
imports matplotlib on the second core while the main process loads the
scenario and simulates, receives the finished result over a pipe, draws, and
replies with the file names or the error.

The worker is a fresh interpreter (``python -m shiptrack.figure_worker``), not
a fork, so it is safe on every platform and next to threads.  The payload is
a pickle written by the parent into the child's stdin: a private pipe between
two processes of the same program, never a file or user input.  If the
worker cannot be started or dies, :meth:`FigureWorker.write` draws in the
calling process instead, so no figure is lost.  ``SHIPTRACK_FIGURE_WORKER=0``
turns the worker off.
"""

from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

if TYPE_CHECKING:
    from shiptrack.result import SimulationResult

__all__ = ["FigureWorker", "main"]

_HEADER = struct.Struct("<Q")


def _send(stream: BinaryIO, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _receive(stream: BinaryIO) -> object:
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise EOFError("the other process closed the pipe")
    (size,) = _HEADER.unpack(header)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the other process closed the pipe mid-message")
    return pickle.loads(data)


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
                [sys.executable, "-m", "shiptrack.figure_worker"],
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
        self._pending = (result, Path(out_dir))
        if self._proc is None:
            return
        try:
            _send(self._proc.stdin, self._pending)
            self._proc.stdin.close()
        except (OSError, pickle.PicklingError, TypeError, AttributeError):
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
        from shiptrack.output import write_figures

        if self._pending is None:
            raise RuntimeError("collect() called before submit()")
        result, out_dir = self._pending
        if self._proc is None:
            return write_figures(result, out_dir)
        try:
            reply = _receive(self._proc.stdout)
        except (EOFError, OSError, pickle.UnpicklingError):
            self._abandon()
            return write_figures(result, out_dir)  # the helper died: draw here
        self._proc.wait()
        kind, payload = reply
        if kind == "ok":
            return [out_dir / name for name in payload]
        if kind == "oserror":
            errno, strerror, filename = payload
            raise OSError(errno, strerror, filename)
        raise RuntimeError(f"drawing the figures failed: {payload}")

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
    import shiptrack.plotting  # noqa: F401  (matplotlib: the import that overlaps the run)
    from shiptrack.output import write_figures

    try:
        result, out_dir = _receive(stdin)
    except EOFError:
        return 0  # the parent needed no figures after all
    try:
        paths = write_figures(result, out_dir)
    except OSError as exc:
        _send(stdout, ("oserror", (exc.errno, exc.strerror, exc.filename)))
        return 1
    except Exception as exc:  # reported to the parent, which raises it
        _send(stdout, ("error", f"{type(exc).__name__}: {exc}"))
        return 1
    _send(stdout, ("ok", [p.name for p in paths]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
