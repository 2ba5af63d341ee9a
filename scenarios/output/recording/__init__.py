"""Rerun recordings, to a file or live to a viewer (one-way: the loop hands plain arrays here).

Layout of a recording (timeline ``sim_time``, seconds):

- ``/world/road/...``  lane edges (from the SUMO network, or the analytic road) and
  the reference path, logged once as static data; ``/world/zones/<name>`` the
  crosswind zones as translucent bands labelled with their force;
- ``/world/<run>/ego`` the ego as a box oriented by its heading, ``/world/<run>/trail``
  its last seconds of path, ``/world/traffic/<run>`` every other vehicle (SUMO
  host), at ``spatial_hz`` (default 20 Hz);
- ``/signals/<signal>/<run>`` full-rate time series (lateral deviation, steering,
  yaw rate, speed, wind force, observer estimate), written with ``send_columns``.

Runs of several controllers on the same case share one recording and one time
axis.  The command line records while the runs go (:class:`LiveRecording`: into
a file, a viewer, or both, in blocks of simulated time, so a run of a day is
recorded without its trace in memory); :func:`write_recording` writes finished
runs whose traces are whole.  Both go through :class:`RunChannels`, so they hold
the same data.  A file that cannot be written, or a viewer that cannot be
reached, is a failure of that output, never of the runs.

The modules: :mod:`.entities` (what a recording holds, :class:`RunChannels`), :mod:`.writer` (a file of
finished runs, the default blueprint), :mod:`.live` (:class:`LiveRecording` and its sinks), :mod:`.viewer`
(the viewer, the web viewer and receivers as processes), :mod:`.reader` (reading a recording back) and
:mod:`.preview` (the headless PNG).  Every name is importable from this package, as before.
"""

from __future__ import annotations

# every name of the old module stays importable from here (those outside __all__ too: the layout's constants,
# the parts the writers share, and the private names the command line and the tests use)
from dobdrive.scenarios.output.recording.entities import (
    CG_TO_REAR_M,
    COLORS,
    DRAW_ORDER,
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    FOLLOW_CHORD_M,
    OTHER_LENGTH_M,
    OTHER_WIDTH_M,
    RATE_AT_LIMIT_REL,
    SIGNALS,
    TRAIL_POINT_S,
    TRAIL_S,
    RunChannels,
    log_static,
    run_label,
)
from dobdrive.scenarios.output.recording.live import (
    FILE_BLOCK_S,
    FOOTER_MAX_SAMPLES,
    LIVE_BLOCK_PACED_S,
    LIVE_BLOCK_S,
    LIVE_FLUSH_TIMEOUT_S,
    LIVE_SEND_WALL_S,
    PROBE_TIMEOUT_S,
    LiveRecording,
    _LiveSink,
    abandoned_streams,
    probe_server,
)
from dobdrive.scenarios.output.recording.preview import ELONGATED, preview_figure, render_preview
from dobdrive.scenarios.output.recording.reader import blueprint_views, check_recording, entity_paths, read_signal
from dobdrive.scenarios.output.recording.viewer import (
    GRPC_PORT,
    WEB_PORT,
    _viewer_binary,
    free_port,
    port_in_use,
    push_recording,
    serve_web,
    spawn_viewer,
    start_receiver,
    stop_receiver,
    web_url,
)
from dobdrive.scenarios.output.recording.writer import (
    FILE_FLUSH_TIMEOUT_S,
    FOLLOW_HALF_SPAN_M,
    blueprint,
    follow_view,
    plots,
    write_recording,
)

__all__ = ["SIGNALS", "run_label", "write_recording", "LiveRecording", "read_signal", "entity_paths",
           "check_recording", "render_preview", "spawn_viewer", "blueprint", "free_port", "start_receiver",
           "stop_receiver", "probe_server", "abandoned_streams", "preview_figure", "plots", "follow_view",
           "serve_web", "web_url", "port_in_use", "WEB_PORT", "GRPC_PORT", "blueprint_views", "push_recording"]

