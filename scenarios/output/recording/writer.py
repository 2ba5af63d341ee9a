"""Writing finished runs into one .rrd file (:func:`write_recording`), and the default blueprint every
recording gets (:func:`blueprint`: the views following each ego, the whole road, the time series)."""

from __future__ import annotations

import math
import os
from pathlib import Path

from dobdrive.agent.errors import OutputError, RecordingError
from dobdrive.scenarios.output.files import atomic_temporary, publish
from dobdrive.scenarios.output.recording.entities import (
    SIGNALS,
    RunChannels,
    _net_file,
    _rate_limit,
    _spatial_every,
    _unique_labels,
    log_static,
)

FILE_FLUSH_TIMEOUT_S = 120.0  # a recording file's last data must be written within this [s]
FOLLOW_HALF_SPAN_M = (100.0, 12.0)  # the follow view shows at least +-100 m along the road and +-12 m across it


def plots(scenario=None) -> list[tuple[str, list[str]]]:
    """The time series of the default blueprint: (title, entity expressions), one plot each.

    The realism signals join them when the scenario has them: the measured lateral deviation in the
    deviation's plot (sensors that are not ideal), the commanded and actual front-wheel angle in one plot with
    the samples where the actuator's rate is at its limit marked (an actuator that is not ideal), the friction
    under the tyres (friction zones).  Every signal is recorded either way (``/signals/<signal>/<run>``).
    """
    sensors = getattr(scenario, "sensors", None)
    actuator = getattr(scenario, "actuator", None)
    measured = sensors is not None and not getattr(sensors, "ideal", True)
    actuated = actuator is not None and not getattr(actuator, "ideal", True)
    deviation = ["/signals/lateral_deviation_m/**"] + (["/signals/measured_lateral_deviation_m/**"] if measured else [])
    out = [("lateral deviation, true and measured [m]" if measured else "lateral deviation [m]", deviation),
           ("steering angle [rad]", ["/signals/steering_rad/**"])]
    if actuated:
        marks = ["/signals/rate_at_limit/**"] if math.isfinite(actuator.rate_limit_rps) else []
        title = "front-wheel angle, commanded and actual [rad]" + (" (x: rate at its limit)" if marks else "")
        out.append((title, ["/signals/command_rad/**", "/signals/front_wheel_angle_rad/**"] + marks))
    out += [(title, [f"/signals/{key}/**"]) for key, title in SIGNALS
            if key in ("yaw_rate_rps", "speed_kmh", "wind_force_n", "observer_estimate")]
    if getattr(scenario, "friction_zones", ()):
        out.append(("friction under the tyres", ["/signals/friction/**"]))
    return out


def follow_view(label: str, name: str | None = None):
    """A top-down view that follows the ego of run ``label``: its origin is the frame ``/world/<label>/follow/view``
    at the ego's CG, turned so that the road runs from left to right (the direction of travel) at every frame,
    so fixed visual bounds of ``FOLLOW_HALF_SPAN_M`` around it keep the ego at the centre at any time, and the
    road along the view's long side; the road, the zones, the run's ego (its box at its true heading: its angle
    to the lane is its heading error), its trail and the traffic around it are drawn in that frame."""
    import rerun.blueprint as rrb

    half_x, half_y = FOLLOW_HALF_SPAN_M
    return rrb.Spatial2DView(
        origin=f"/world/{label}/follow/view",
        contents=["/world/road/**", "/world/zones/**", "/world/friction_zones/**", f"/world/{label}/**",
                  f"- /world/{label}/where", f"/world/traffic/{label}/**"],
        name=name or f"{label}: following the ego",
        visual_bounds=rrb.VisualBounds2D(x_range=[-half_x, half_x], y_range=[-half_y, half_y]))


def blueprint(labels=(), scenario=None):
    """The default layout: across the top, the view following each run's ego (a strip along the road; several
    runs one above the other, up to three, else one tab each); below it the whole road (top-down) beside the
    time series (:func:`plots`, two columns)."""
    import rerun.blueprint as rrb

    # the whole road's space is the root, so that the y flip logged on /world (log_static) applies: rerun's 2D
    # views draw y downwards (image convention) and ignore view coordinates; the road is drawn with y up
    whole = rrb.Spatial2DView(origin="/", contents="/world/**", name="road (top-down)")
    series = [rrb.TimeSeriesView(origin="/signals", contents=contents, name=title) for title, contents in plots(scenario)]
    below = rrb.Horizontal(whole, rrb.Grid(*series, grid_columns=2), column_shares=[1, 2])
    follows = [follow_view(label) for label in labels]
    if not follows:
        return rrb.Blueprint(below, collapse_panels=True)
    followers = follows[0] if len(follows) == 1 else rrb.Vertical(*follows) if len(follows) <= 3 else rrb.Tabs(*follows)
    return rrb.Blueprint(rrb.Vertical(followers, below, row_shares=[2 if len(follows) == 1 else 3, 3]),
                         collapse_panels=True)


def write_recording(results, path, spatial_hz: float = 20.0, application_id: str = "dobdrive") -> Path:
    """Write one .rrd with every run in ``results`` (same case, different controllers), after the runs.

    Written to a temporary file and renamed: an existing recording is never
    truncated, and an interrupted write leaves nothing behind.  Each trace must
    hold its whole run (a longer run keeps only its tail: record it while it
    runs, :class:`LiveRecording` with ``url=None``).  A write that fails (a full
    disk) raises :class:`dobdrive.agent.errors.OutputError` with one line naming the file.
    """
    import rerun as rr

    results = list(results)
    if not results:
        raise RecordingError("rerun: nothing to record")
    for result in results:
        if result.trace.first:
            raise RecordingError(f"rerun: the trace of {result.controller} holds only its last {result.trace.kept:,} "
                                 f"of {result.trace.steps:,} samples; record the run while it goes (a sink)")
    path = Path(path)
    first = results[0]
    dt = first.scenario.sample_time_s
    labels = _unique_labels(results)
    temporary = atomic_temporary(path, ".rrd.tmp")
    rec = rr.RecordingStream(application_id, recording_id=f"{first.scenario.name}-{'-'.join(labels)}")
    try:
        rec.save(temporary, default_blueprint=blueprint(labels, first.scenario))
        log_static(rec, first.road, first.scenario, _net_file(first.summary))
        every = _spatial_every(spatial_hz, dt)
        for result, label in zip(results, labels):
            if result.trace.steps:
                RunChannels(rec, label, result.controller, result.road, dt, every,
                            _rate_limit(result.scenario)).block(result.trace, 0, result.trace.steps)
        try:
            rec.flush(timeout_sec=FILE_FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            raise OutputError(_file_failure(path, exc)) from None
        rec.disconnect()
        publish(temporary, path)
    except BaseException:
        rec.disconnect()
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return path


def _file_failure(path: Path, exc: BaseException) -> str:
    """One line for a recording that could not be written (rerun's file writer says only that it stopped)."""
    import shutil

    folder = path.parent if str(path.parent) else Path(".")
    try:
        full = shutil.disk_usage(folder).free < 1 << 20
    except OSError:
        full = False
    reason = "No space left on device" if full else (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    kept = "; the older file is intact" if path.exists() else "; no file written"
    return f"rerun: cannot write {str(path)!r} ({reason}){kept}"

