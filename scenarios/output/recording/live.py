"""A recording written while the runs go (:class:`LiveRecording`): into a viewer or a server (a live stream),
into a file, or both, fed by one engine sink per run (:class:`_LiveSink`); :func:`probe_server` checks a
server before anything is streamed to it."""

from __future__ import annotations

import os
import time
from pathlib import Path

from dobdrive.agent.errors import RecordingError
from dobdrive.scenarios.output.files import atomic_temporary, publish
from dobdrive.scenarios.output.recording.entities import (
    RunChannels,
    _labels_of,
    _net_file,
    _rate_limit,
    _spatial_every,
    log_static,
    run_label,
)
from dobdrive.scenarios.output.recording.writer import FILE_FLUSH_TIMEOUT_S, _file_failure, blueprint

LIVE_BLOCK_S = 2.0  # simulated time per block the engine hands the live sink, as fast as it goes ...
LIVE_SEND_WALL_S = 0.2  # ... which sends what it holds at most this often (wall time): 5 updates/s to the viewer
LIVE_BLOCK_PACED_S = 0.25  # ... and with --realtime, where the loop waits anyway: smooth updates
FILE_BLOCK_S = 2.0  # simulated time per chunk of a recording written only to a file: `rerun rrd verify` takes
#                     time in proportion to the rows of a chunk (a 20 min run: 1.3 s with 2 s chunks, 32 s with 60 s,
#                     12 min with one chunk a signal)
FOOTER_MAX_SAMPLES = 360_000  # a recording of more samples (all runs; an hour at 10 ms) is written without a footer
PROBE_TIMEOUT_S = 2.0  # a --connect server must accept and answer within this [s], or the stream is dropped
LIVE_FLUSH_TIMEOUT_S = 5.0  # the live stream's last data must be taken within this at the end [s]


class LiveRecording:
    """A recording written while the runs go: into a viewer (``--view``, spawned) or a server (``--connect URL``),
    into a file (``file_path``), or both.

    Each run gets a sink (:meth:`sink`) that the engine feeds in blocks of
    simulated time, so a run of any length is recorded without its trace in
    memory, in chunks of bounded size.  The file is written under a temporary
    name and renamed by :meth:`close`.  The live stream and the file are two
    rerun streams, so a viewer that stops taking data never holds up the file.

    Neither is the run: a server that cannot be reached (checked in
    ``PROBE_TIMEOUT_S`` before anything is sent: a TCP connection and the HTTP/2
    greeting every gRPC server answers) drops the stream at once, and a file
    that cannot be written (a full disk) is found when it is closed; each such
    failure is one line in :attr:`failures` (the stream's also in
    :attr:`stream_error` as soon as it is known), and the runs go on.

    ``controllers`` (the runs to come, in order): the default blueprint gets a view following each one's ego.
    ``planned_samples`` (every run's samples together): above
    ``FOOTER_MAX_SAMPLES`` the file is written without rerun's footer, whose
    manifest of chunks would otherwise grow in memory with the recording.
    """

    def __init__(self, url: str | None, scenario, file_path: Path | None = None, spatial_hz: float = 20.0,
                 application_id: str = "dobdrive", planned_samples: int | None = None, controllers=()) -> None:
        import rerun as rr

        self.rr = rr
        self.url = url
        self.scenario = scenario
        self.file_path = Path(file_path) if file_path else None
        self.spatial_hz = spatial_hz
        self.failures: list[str] = []
        self.stream_error: str | None = None
        self.footer = None  # whether the file gets rerun's footer (None: no file)
        self._streams = []  # (kind, RecordingStream): "stream" and/or "file"
        self._temporary = atomic_temporary(self.file_path, ".rrd.tmp") if self.file_path else None
        layout = blueprint(_labels_of(controllers, scenario.actuator_delay_s), scenario)
        recording_id = f"{scenario.name}-live-{time.time_ns()}"
        try:
            if url:
                reason = probe_server(url)
                if reason is None:
                    from datetime import timedelta

                    # the batcher flushes at the pace the sinks send (a network sink's default tick is 8 ms: idle
                    # wake-ups)
                    batching = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=LIVE_SEND_WALL_S))
                    stream = rr.RecordingStream(application_id, recording_id=recording_id, batcher_config=batching)
                    stream.set_sinks(rr.GrpcSink(url), default_blueprint=layout)
                    self._streams.append(("stream", stream))
                else:
                    self.stream_error = f"connect: cannot stream to {url} ({reason}); the runs go on without it"
                    self.failures.append(self.stream_error)
            if self._temporary:
                # rerun's footer (a manifest of every chunk) is held in memory until the file closes, about 1 kB a
                # chunk (17 MB an hour of one run): a long recording goes without (rerun reads it by scanning the
                # file; `rerun rrd optimize` can add a footer afterwards)
                footer = planned_samples is None or planned_samples <= FOOTER_MAX_SAMPLES
                file_stream = rr.RecordingStream(application_id, recording_id=recording_id)
                file_stream.set_sinks(rr.FileSink(self._temporary, write_footer=footer), default_blueprint=layout)
                self.footer = footer
                self._streams.append(("file", file_stream))
        except Exception as exc:  # noqa: BLE001 - a malformed URL
            self.abort()
            raise RecordingError(f"connect: cannot stream to {url!r} ({exc})") from None
        self.rec = _Tee([stream for _, stream in self._streams])
        self._static_done = False
        self._labels: dict[str, int] = {}

    def sink(self, controller: str, delay_s: float = 0.0) -> "_LiveSink":
        label = run_label(controller, delay_s)
        self._labels[label] = self._labels.get(label, 0) + 1
        if self._labels[label] > 1:
            label = f"{label}_{self._labels[label]}"
        return _LiveSink(self, label, controller)

    def close(self) -> list[str]:
        """Flush the stream, publish the file; returns :attr:`failures` (one line each, empty when all went)."""
        for kind, stream in self._streams:
            try:
                stream.flush(timeout_sec=LIVE_FLUSH_TIMEOUT_S if kind == "stream" else FILE_FLUSH_TIMEOUT_S)
            except RuntimeError as exc:
                if kind == "stream":  # a server that stopped answering: rerun cannot let go of it (see abandon)
                    self.failures.append(f"connect: {self.url} did not take the stream within "
                                         f"{LIVE_FLUSH_TIMEOUT_S:g} s; the rest of it is lost")
                    _ABANDONED.append(stream)
                    continue
                self.failures.append(_file_failure(self.file_path, exc))
                stream.disconnect()
                self._drop_temporary()
                continue
            stream.disconnect()
            if kind == "file" and self._temporary:
                publish(self._temporary, self.file_path)
                self._temporary = None
        self._streams = []
        return self.failures

    def abort(self) -> None:
        """Drop the stream and the unfinished file copy."""
        try:
            for _, stream in self._streams:
                stream.disconnect()
        finally:
            self._streams = []
            self._drop_temporary()

    def _drop_temporary(self) -> None:
        if self._temporary and os.path.exists(self._temporary):
            os.unlink(self._temporary)
        self._temporary = None


class _Tee:
    """One ``log`` / ``send_columns`` to several rerun streams (the static data; none: nothing is sent)."""

    def __init__(self, streams) -> None:
        self.streams = list(streams)

    def log(self, *args, **kwargs) -> None:
        for stream in self.streams:
            stream.log(*args, **kwargs)

    def send_columns(self, *args, **kwargs) -> None:
        for stream in self.streams:
            stream.send_columns(*args, **kwargs)


_ABANDONED: list = []  # live streams a server stopped taking: rerun blocks for ever when they are let go


def abandoned_streams() -> bool:
    """True when a live stream had to be abandoned: the process must end without waiting for it
    (``os._exit`` after its output; rerun would wait for the server at exit, as long as it lives)."""
    return bool(_ABANDONED)


_HTTP2_GREETING = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"  # preface + SETTINGS


def probe_server(url: str, timeout_s: float = None) -> str | None:
    """Why ``url`` cannot take a rerun stream, or None when it can: within ``timeout_s`` (default
    ``PROBE_TIMEOUT_S``) a TCP connection to it, and for ``rerun+http`` the HTTP/2 greeting every gRPC server
    answers with its settings (a port that accepts and never answers is no viewer)."""
    import socket
    from urllib.parse import urlsplit

    timeout_s = PROBE_TIMEOUT_S if timeout_s is None else timeout_s
    scheme, _, rest = url.partition("://")
    tls = scheme.endswith("https")
    parts = urlsplit(f"{'https' if tls else 'http'}://{rest}")
    host, port = parts.hostname or "127.0.0.1", parts.port or (443 if tls else 9876)
    deadline = time.monotonic() + timeout_s
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as connection:
            if tls:
                return None  # a TLS server answers only a TLS client: the connection is what can be checked
            connection.settimeout(max(0.05, deadline - time.monotonic()))
            connection.sendall(_HTTP2_GREETING)
            answer = b""
            while len(answer) < 9:
                part = connection.recv(9 - len(answer))
                if not part:
                    return f"{host}:{port} closed the connection without answering"
                answer += part
            if answer[3] != 0x04:  # the server's first frame is its SETTINGS
                return f"{host}:{port} does not speak gRPC"
            return None
    except ConnectionRefusedError:
        return f"nothing listens on {host}:{port}"
    except TimeoutError:
        return f"{host}:{port} did not answer within {timeout_s:g} s"
    except OSError as exc:
        return f"{host}:{port}: {exc.strerror or exc}"


class _LiveSink:
    """The engine's sink for one run of a :class:`LiveRecording`: one lane per rerun stream.

    The live stream's lane sends what it holds at most every ``LIVE_SEND_WALL_S``
    of wall time (or every block when the run is paced); the file's lane sends
    every block of ``FILE_BLOCK_S``, so the file's chunks stay small whatever the
    viewer does.
    """

    def __init__(self, live: LiveRecording, label: str, controller: str) -> None:
        self.live = live
        self.label = label
        self.controller = controller
        self.block = 1
        self._paced = False
        self._trace = None
        self._held = 0  # samples handed over so far
        self._lanes: list[dict] = []  # {"channels", "pending" (first sample not sent), "live", "last_send"}

    def start(self, case) -> None:
        live = self.live
        dt = case.dt
        self._paced = bool(case.realtime_factor)
        block_s = LIVE_BLOCK_PACED_S if self._paced else min(LIVE_BLOCK_S, FILE_BLOCK_S)
        self.block = max(1, int(round(block_s / dt)))
        self._trace, self._held = None, 0
        if not live._static_done:
            net_file = None
            folder = getattr(case.host, "net_folder", "")
            if folder:
                net_file = _net_file({"net_folder": folder})
            log_static(live.rec, case.road, live.scenario, net_file)
            live._static_done = True
        every = _spatial_every(live.spatial_hz, dt)
        now = time.perf_counter()
        rate_limit = _rate_limit(live.scenario)
        self._lanes = [{"channels": RunChannels(stream, self.label, self.controller, case.road, dt, every, rate_limit),
                        "pending": 0, "live": kind == "stream", "last_send": now} for kind, stream in live._streams]

    def samples(self, trace, start: int, stop: int) -> None:
        """Take samples [start, stop): the file's lane sends them now, the live lane when paced or when
        ``LIVE_SEND_WALL_S`` has passed.

        An unpaced run goes far faster than anyone can watch: sending its blocks
        at most five times a second keeps the viewer current at a fraction of
        the per-call cost of sending every block.
        """
        self._trace, self._held = trace, stop
        now = time.perf_counter()
        for lane in self._lanes:
            if not lane["live"] or self._paced or now - lane["last_send"] >= LIVE_SEND_WALL_S:
                self._send(lane)
                lane["last_send"] = now

    def unsent_from(self) -> int:
        """The first sample some lane has not sent yet (the trace keeps it until it is)."""
        return min((lane["pending"] for lane in self._lanes), default=self._held)

    def finish(self) -> None:
        """The run ended: send what is still held."""
        for lane in self._lanes:
            self._send(lane)

    def _send(self, lane) -> None:
        if self._trace is not None and self._held > lane["pending"]:
            lane["channels"].block(self._trace, lane["pending"], self._held)
            lane["pending"] = self._held
