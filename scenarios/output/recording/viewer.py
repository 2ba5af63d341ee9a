"""The rerun viewer and its servers as processes on 127.0.0.1: the native viewer (:func:`spawn_viewer`), the
web viewer (:func:`serve_web`, a recording pushed into it with :func:`push_recording`), a headless receiver
that saves what it gets (:func:`start_receiver`), stopped with :func:`stop_receiver`; and the ports they use."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

from dobdrive.agent.errors import RecordingError
from dobdrive.scenarios.output.recording.writer import FILE_FLUSH_TIMEOUT_S

WEB_PORT, GRPC_PORT = 9090, 9876  # rerun's defaults: the web viewer's page (HTTP) and its data (gRPC proxy)


def spawn_viewer(port: int) -> subprocess.Popen:
    """Start the native rerun viewer listening on 127.0.0.1:``port`` only (nothing on other addresses); return
    once it accepts connections (so the first blocks of a short run are not sent into the void)."""
    process = subprocess.Popen([_viewer_binary(), "--port", str(port), "--bind", "127.0.0.1", "--hide-welcome-screen"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    return _listening(process, port, "view: the rerun viewer")


def port_in_use(port: int) -> bool:
    """True when a TCP port cannot be bound on 127.0.0.1 (something listens there, or on every address)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def web_url(web_port: int, grpc_port: int) -> str:
    """The address to open in a browser: the web viewer's page, told where its data is."""
    from urllib.parse import quote

    return f"http://127.0.0.1:{web_port}/?url={quote(f'rerun+http://127.0.0.1:{grpc_port}/proxy', safe='')}"


def serve_web(web_port: int, grpc_port: int, recording=None) -> subprocess.Popen:
    """rerun's web viewer on 127.0.0.1 only: its page on ``web_port`` (HTTP) and a gRPC proxy on ``grpc_port``
    that holds what is streamed into it (``rerun+http://127.0.0.1:GRPC_PORT/proxy``; with ``recording``, that
    .rrd file, its default blueprint too), for every browser that opens the page (no browser is started).
    Returns once both ports accept connections (and the file is handed over); stop it with :func:`stop_receiver`.

    The file is pushed into the proxy rather than given to ``rerun`` to serve: rerun's server of a file keeps
    a core half busy once a browser has been there, for as long as it runs (measured: 60% of a core).
    """
    command = [_viewer_binary(), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
               "--web-viewer-port", str(web_port)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _listening(process, grpc_port, "web: rerun's gRPC server")
        _listening(process, web_port, "web: rerun's web viewer")
        if recording:
            push_recording(recording, f"rerun+http://127.0.0.1:{grpc_port}/proxy")
    except BaseException:
        stop_receiver(process, settle_s=0.0)
        raise
    return process


def push_recording(path, url: str) -> None:
    """Send a recording file, its data and its blueprint, into a rerun gRPC proxy at ``url`` (which keeps it
    for every viewer that connects)."""
    import warnings

    import rerun as rr
    import rerun.chunk as rrc
    import rerun_bindings
    from rerun.recording_stream import RecordingStream

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": a long recording is read by scanning it (LiveRecording)
        reader = rrc.RrdReader(str(path))
    for entry in reader.recordings():
        stream = rr.RecordingStream(entry.application_id, recording_id=entry.recording_id, send_properties=False)
        stream.set_sinks(rr.GrpcSink(url))
        rr.send_chunks(reader.stream(store=entry), recording=stream)
        stream.flush(timeout_sec=FILE_FLUSH_TIMEOUT_S)
    for entry in reader.blueprints():  # as rerun's own Blueprint.connect_grpc sends one (rerun-sdk 0.41)
        layout = RecordingStream._from_native(rerun_bindings.new_blueprint(
            application_id=entry.application_id, make_default=False, make_thread_default=False, default_enabled=True))
        rr.send_chunks(reader.stream(store=entry), recording=layout)
        rerun_bindings.connect_grpc_blueprint(url, True, True, layout.to_native())


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_receiver(port: int, save_path) -> subprocess.Popen:
    """A headless rerun receiver on 127.0.0.1:``port`` that writes what it receives to ``save_path`` (.rrd);
    stream to it with ``rerun+http://127.0.0.1:PORT/proxy``.  Stop it with :func:`stop_receiver`."""
    process = subprocess.Popen([_viewer_binary(), "--port", str(port), "--bind", "127.0.0.1", "--save", str(save_path)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    return _listening(process, port, "receiver: rerun")


def _listening(process: subprocess.Popen, port: int, what: str, timeout_s: float = 20.0) -> subprocess.Popen:
    """Wait until ``process`` accepts connections on 127.0.0.1:``port``; a clear error if it exits or never does."""
    import socket

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RecordingError(f"{what} exited (status {process.returncode}) before listening on 127.0.0.1:{port}")
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.settimeout(0.2)
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                return process
        time.sleep(0.05)
    stop_receiver(process, settle_s=0.0)
    raise RecordingError(f"{what} did not listen on 127.0.0.1:{port} within {timeout_s:g} s")


def stop_receiver(process: subprocess.Popen, settle_s: float = 0.5) -> None:
    """Let a receiver write what it holds, then stop it (SIGINT, then SIGKILL)."""
    import signal

    time.sleep(settle_s)
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _viewer_binary() -> str:
    import shutil
    import sys

    viewer = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not os.path.exists(viewer):
        raise RecordingError("view: the rerun viewer is not installed (pip install rerun-sdk)")
    return viewer
