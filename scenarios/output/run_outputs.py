"""What ``dobdrive run`` writes beside its summary, while the runs go: the rerun recording (a file, a live
stream, or both) and the full-rate trace as a Parquet file (``--trace FILE.parquet``).

Both are engine sinks (:mod:`dobdrive.agent.engine`): they see every sample, in blocks,
as it is simulated, so a run of a day is written without its trace in memory.
Neither is the run: an output that fails (a full disk, a viewer that cannot be
reached) is one line, the runs go on, their results are printed, and the
command ends with status 3; an older file at the same path is
never touched (each file is written under a temporary name and renamed at the
end).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from dobdrive.agent.engine import Trace
from dobdrive.agent.errors import RecordingError, ScenarioError
from dobdrive.scenarios.output.files import atomic_temporary, publish

__all__ = ["TRACE_FILE_BLOCK_S", "TraceFile", "RunOutputs", "open_live", "announce_web"]

TRACE_FILE_BLOCK_S = 160.0  # simulated time per Parquet row group [s] (16,000 rows at 10 ms)


class TraceFile:
    """Every sample of the runs into one Parquet file: a row per sample and run.

    Columns: ``run`` (the controller's label), ``time_s``, every channel of
    :class:`dobdrive.agent.engine.Trace` (``lateral_deviation_m``, ``steering_rad``, ...,
    in its units), ``curvature_1pm`` (the road's at the sample's arc length) and,
    when the host has a world, the CG pose ``pose_x``, ``pose_y`` [m] and
    ``pose_heading`` [rad].  Written in row groups of :data:`TRACE_FILE_BLOCK_S`
    as the runs go, to a temporary file renamed by :meth:`close`.
    """

    def __init__(self, path) -> None:
        self.path = Path(path)
        self._temporary = atomic_temporary(self.path, ".parquet.tmp")
        self._writer = None
        self.rows = 0
        self.failure: str | None = None

    def sink(self, label: str) -> "_TraceSink":
        return _TraceSink(self, label)

    def write(self, table) -> None:
        """One row group (nothing more once a write has failed)."""
        if self.failure is not None:
            return
        import pyarrow.parquet as pq

        try:
            if self._writer is None:
                self._writer = pq.ParquetWriter(self._temporary, table.schema)
            self._writer.write_table(table)
            self.rows += table.num_rows
        except Exception as exc:  # noqa: BLE001 - a full disk (OSError), or pyarrow's own error for it
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        import re

        code = getattr(exc, "errno", None) or next(iter(re.findall(r"\[errno (\d+)\]", str(exc))), None)
        reason = os.strerror(int(code)) if code else (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        kept = "; the older file is intact" if self.path.exists() else "; no file written"
        self.failure = f"trace: cannot write {str(self.path)!r} ({reason}){kept}"
        self._close_writer()

    def _close_writer(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.close()
            except Exception as exc:  # noqa: BLE001 - the footer did not fit either
                if self.failure is None:
                    self._fail(exc)

    def close(self) -> list[str]:
        """Finish the file and rename it into place; the failure lines (empty when it was written)."""
        self._close_writer()
        if self.failure is None and self.rows == 0:
            self.failure = f"trace: nothing to write into {str(self.path)!r}"
        if self.failure is not None:
            self.abort()
            return [self.failure]
        publish(self._temporary, self.path)
        self._temporary = None
        return []

    def abort(self) -> None:
        """Drop the unfinished file."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.close()
            except Exception:  # noqa: BLE001 - it is removed anyway
                pass
        if self._temporary and os.path.exists(self._temporary):
            os.unlink(self._temporary)
        self._temporary = None


class _TraceSink:
    """The engine's sink of one run into a :class:`TraceFile`."""

    def __init__(self, file: TraceFile, label: str) -> None:
        self.file = file
        self.label = label
        self.block = 1
        self._sent = 0

    def start(self, case) -> None:
        self.dt = case.dt
        self.road = case.road
        self.block = max(1, int(round(TRACE_FILE_BLOCK_S / case.dt)))
        self._sent = 0

    def samples(self, trace, start: int, stop: int) -> None:
        import pyarrow as pa

        if stop <= start:
            return
        names = list(Trace.CHANNELS) + (list(Trace.POSE) if trace.pose_x is not None else [])
        columns = {"run": pa.array([self.label] * (stop - start), pa.string()),
                   "time_s": np.arange(start, stop) * self.dt}
        columns.update({name: trace.window(name, start, stop) for name in names})
        columns["curvature_1pm"] = np.asarray(self.road.curvature_at(columns["arc_length_m"]), dtype=float)
        self.file.write(pa.table(columns))
        self._sent = stop

    def unsent_from(self) -> int:
        return self._sent

    def finish(self) -> None:
        pass


def open_live(args, scenario, record, controllers=()):
    """The rerun recording ``run`` writes while it goes: a file (``--rerun``), a stream (``--view`` spawns a viewer,
    ``--connect URL`` streams into one that runs), or both; None when none is asked for."""
    if not (args.view or args.connect or record or getattr(args, "web", False)):
        return None
    from dobdrive.scenarios.output.recording import LiveRecording, free_port, spawn_viewer

    url = None
    if getattr(args, "web", False):
        url = f"rerun+http://127.0.0.1:{args.web_ports[1]}/proxy"  # the server RunOutputs started
    elif args.view:
        if not _has_display():
            raise RecordingError("view: no display (DISPLAY is not set); stream to a viewer elsewhere with --connect URL, "
                                 "or write --rerun FILE.rrd and draw it with `dobdrive view FILE.rrd --png out.png`")
        port = free_port()
        viewer = spawn_viewer(port)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        print(f"view: streaming into the rerun viewer at {url} (pid {viewer.pid}; it stays open after the run)",
              file=sys.stderr)
    elif args.connect:
        url = args.connect
        if not url.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ScenarioError(f"connect: {url!r} must be a rerun URL (rerun+http://HOST:PORT/proxy)")
    controllers = list(controllers) or list(args.controller or [scenario.controller])
    return LiveRecording(url, scenario, file_path=record, spatial_hz=args.spatial_hz,
                         planned_samples=len(controllers) * scenario.steps, controllers=controllers)


def announce_web(address: tuple[int, int]) -> None:
    """Where to open the web viewer, here and through an SSH tunnel (stderr)."""
    from dobdrive.scenarios.output.recording import web_url

    web, grpc = address
    print(f"web: open {web_url(web, grpc)} in a browser (rerun's web viewer, on 127.0.0.1 only)\n"
          f"web: from another machine: ssh -L {web}:127.0.0.1:{web} -L {grpc}:127.0.0.1:{grpc} USER@THIS_HOST, "
          f"then open the same URL there", file=sys.stderr, flush=True)


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class RunOutputs:
    """The outputs of one ``dobdrive run`` (recording, stream, trace file), their sinks and their failures."""

    def __init__(self, args, scenario, record, trace_path, controllers=()) -> None:
        self.web_server = None  # --web: rerun's web viewer (its page and the gRPC proxy the run streams into)
        self.web_address = getattr(args, "web_ports", None)
        if getattr(args, "web", False):
            from dobdrive.scenarios.output.recording import serve_web

            self.web_server = serve_web(*self.web_address)
            announce_web(self.web_address)
        try:
            self.live = open_live(args, scenario, record, controllers)
        except BaseException:
            self.stop_web()
            raise
        self.trace = None
        try:
            self.trace = TraceFile(trace_path) if trace_path else None
        except BaseException:
            self.abort()
            raise
        self._told = []
        if self.live is not None and self.live.stream_error:  # one line at once: the runs go on without it
            print(f"dobdrive: {self.live.stream_error}", file=sys.stderr, flush=True)
            self._told.append(self.live.stream_error)

    @property
    def records(self) -> bool:
        """True when the runs are recorded (a file or a stream): the other vehicles are then sampled too."""
        return self.live is not None

    def sinks(self, controller: str, delay_s: float) -> list:
        return [self.live.sink(controller, delay_s) if self.live is not None else None,
                self.trace.sink(controller) if self.trace is not None else None]

    def close(self) -> list[str]:
        """Finish every output; the failure lines not printed yet.  Interrupted while it publishes (a second
        SIGTERM), what is not published yet is dropped: no temporary file stays behind."""
        failures = []
        try:
            if self.live is not None:
                failures += self.live.close()
            if self.trace is not None:
                failures += self.trace.close()
        except BaseException:
            self.abort()
            raise
        return [line for line in failures if line not in self._told]

    @property
    def recording_written(self) -> bool:
        live = self.live
        return live is not None and live.file_path is not None and not any(f.startswith("rerun:") for f in live.failures)

    @property
    def trace_written(self) -> bool:
        return self.trace is not None and self.trace.failure is None

    def stop_web(self) -> None:
        """Stop the ``--web`` server (a run that was interrupted, or failed to start)."""
        server, self.web_server = self.web_server, None
        if server is not None:
            from dobdrive.scenarios.output.recording import stop_receiver

            stop_receiver(server, settle_s=0.0)

    def abort(self) -> None:
        if getattr(self, "live", None) is not None:
            self.live.abort()
        if getattr(self, "trace", None) is not None:
            self.trace.abort()
        self.stop_web()
