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
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from dobdrive.agent.engine import Trace
from dobdrive.agent.errors import OutputError, RecordingError
from dobdrive.agent.params import KMH_PER_MPS
from dobdrive.scenarios.output.files import atomic_temporary, publish, write_atomically

__all__ = ["SIGNALS", "run_label", "write_recording", "LiveRecording", "read_signal", "entity_paths",
           "check_recording", "render_preview", "spawn_viewer", "blueprint", "free_port", "start_receiver",
           "stop_receiver", "probe_server", "abandoned_streams", "preview_figure", "plots", "follow_view",
           "serve_web", "web_url", "port_in_use", "WEB_PORT", "GRPC_PORT", "blueprint_views", "push_recording"]

SIGNALS = (
    ("lateral_deviation_m", "lateral deviation [m]"),
    ("steering_rad", "steering angle [rad]"),
    ("yaw_rate_rps", "yaw rate [rad/s]"),
    ("speed_kmh", "speed [km/h]"),
    ("wind_force_n", "crosswind force [N]"),
    ("observer_estimate", "observer estimate"),
    ("command_rad", "commanded front-wheel angle [rad]"),
    ("front_wheel_angle_rad", "actual front-wheel angle [rad]"),
    ("measured_lateral_deviation_m", "measured lateral deviation [m]"),
    ("friction", "friction under the tyres"),
)
COLORS = {"pd": (230, 80, 60), "pd+dob": (40, 140, 230), "pd+cdob": (240, 170, 30), "pd+pdob": (60, 180, 90),
          "stanley": (150, 90, 200), "lqr": (20, 170, 170), "pd+smith": (200, 120, 160)}
EGO_LENGTH_M, EGO_WIDTH_M, CG_TO_REAR_M = 4.9, 1.9, 2.7
TRAIL_S = 10.0  # the trail behind the ego [s]
TRAIL_POINT_S = 0.25  # one trail point every this [s]
LIVE_BLOCK_S = 2.0  # simulated time per block the engine hands the live sink, as fast as it goes ...
LIVE_SEND_WALL_S = 0.2  # ... which sends what it holds at most this often (wall time): 5 updates/s to the viewer
LIVE_BLOCK_PACED_S = 0.25  # ... and with --realtime, where the loop waits anyway: smooth updates
FILE_BLOCK_S = 2.0  # simulated time per chunk of a recording written only to a file: `rerun rrd verify` takes
#                     time in proportion to the rows of a chunk (a 20 min run: 1.3 s with 2 s chunks, 32 s with 60 s,
#                     12 min with one chunk a signal)
FOOTER_MAX_SAMPLES = 360_000  # a recording of more samples (all runs; an hour at 10 ms) is written without a footer
PROBE_TIMEOUT_S = 2.0  # a --connect server must accept and answer within this [s], or the stream is dropped
LIVE_FLUSH_TIMEOUT_S = 5.0  # the live stream's last data must be taken within this at the end [s]
FILE_FLUSH_TIMEOUT_S = 120.0  # a recording file's last data must be written within this [s]


def run_label(controller: str, delay_s: float = 0.0) -> str:
    """Entity-safe label of a run: its controller (plus the delay when there is one)."""
    label = controller + (f"@{delay_s:g}s" if delay_s else "")
    label = label.replace("+", "_").replace("@", "_at_").replace(".", "p")
    return re.sub(r"[^A-Za-z0-9_\-]", "_", label)


FOLLOW_HALF_SPAN_M = (100.0, 12.0)  # the follow view shows at least +-100 m along the road and +-12 m across it
FOLLOW_CHORD_M = 10.0  # the follow view is turned to the road's chord from 10 m behind the ego to 10 m ahead
OTHER_LENGTH_M, OTHER_WIDTH_M = 4.6, 1.8  # the other vehicles are drawn as the built-in networks' car (SUMO's
#                                           front position and angle; a vehicle of another size is drawn as this car)
DRAW_ORDER = {"zones": 10.0, "friction_zones": 11.0, "lane_edges": 20.0, "reference": 21.0, "trail": 30.0,
              "traffic": 40.0, "ego": 50.0, "where": 60.0}  # 2D draw order, larger on top: the ego over all, the zones under all
RATE_AT_LIMIT_REL = 1e-6  # a step's mean steering rate within this (relative) of the actuator's limit is at it


def _shade(color, towards_white: float = 0.55):
    """A lighter shade of an RGB colour (the measured or commanded twin of a run's signal)."""
    return tuple(round(c + (255 - c) * towards_white) for c in color)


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


def _box(x, y, heading, front=EGO_LENGTH_M - CG_TO_REAR_M, rear=-CG_TO_REAR_M, width=EGO_WIDTH_M):
    """Closed outline (5, 2) of a vehicle's box, ``front`` and ``rear`` [m] along its heading from (x, y) (the
    ego's around its CG by default; arrays of poses give (n, 5, 2))."""
    x, y, heading = np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(heading, dtype=float)
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    half = width / 2
    along = np.array([front, rear, rear, front, front])
    across = np.array([half, half, -half, -half, half])
    return np.stack([x[..., None] + c * along - s * across, y[..., None] + s * along + c * across], axis=-1)


@lru_cache(maxsize=4)
def _network_lane_edges(net_file: str):
    """Both borders of every lane of a network (read once per file)."""
    from dobdrive.sumo_net.builder import lane_shapes

    width = 3.5
    edges = []
    for lane_id, shape in lane_shapes(Path(net_file)).items():
        if lane_id.startswith(":") or len(shape) < 2:
            continue
        d = np.diff(shape, axis=0)
        normal = np.column_stack([-d[:, 1], d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None]
        normal = np.vstack([normal, normal[-1:]])
        edges += [shape + normal * width / 2, shape - normal * width / 2]
    return edges


def _road_samples(road, n: int = 4000) -> np.ndarray:
    return np.linspace(0.0, road.length_m, n, endpoint=not road.closed)


def log_static(rec, road, scenario, net_file: str | None) -> None:
    """Road, reference path and crosswind zones, once, as static data."""
    import rerun as rr

    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)  # y up on screen (see blueprint)
    s = _road_samples(road)
    x, y = road.point_at(s)
    if net_file:
        lines = _network_lane_edges(str(net_file))
    else:
        t = road.heading_at(s)
        lines = [np.column_stack([x - np.sin(t) * off, y + np.cos(t) * off]) for off in (1.75, -1.75)]
    rec.log("world/road/lane_edges", rr.LineStrips2D(lines, colors=[(150, 150, 150)], radii=[0.15],
                                                     draw_order=DRAW_ORDER["lane_edges"]), static=True)
    rec.log("world/road/reference", rr.LineStrips2D([np.column_stack([x, y])], colors=[(90, 90, 90)], radii=[0.05],
                                                    draw_order=DRAW_ORDER["reference"]), static=True)
    bands = [(f"world/zones/{z.name or 'zone'}", z, 5.0, (45, 55, 100), f"crosswind {z.force_n:g} N", "zones")
             for z in scenario.crosswind]
    bands += [(f"world/friction_zones/{z.name or 'zone'}", z, 4.0, (150, 90, 40, 90), f"friction {z.friction:g}",
               "friction_zones") for z in scenario.friction_zones]
    for entity, zone, radius, color, label, kind in bands:
        band = np.column_stack(road.point_at(np.linspace(zone.start_m, zone.end_m, 200)))
        rec.log(entity, rr.LineStrips2D([band], radii=[radius], colors=[color], labels=[label],
                                        draw_order=DRAW_ORDER[kind]), static=True)


class RunChannels:
    """One run's entities in a recording, written block by block (the file writer and the live stream share it).

    The spatial entities are sent at the frame rate (``spatial_every`` samples):
    the ego box, and its trail as a strip of fixed length (one point every
    ``TRAIL_POINT_S`` over the last ``TRAIL_S``, then the ego's position), so
    every frame's data is one array and each block is one ``send_columns``.
    """

    def __init__(self, rec, label: str, controller: str, road, dt: float, spatial_every: int,
                 rate_limit_rps: float = math.inf) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.label = label
        self.road = road
        self.dt = dt
        self.every = max(1, int(spatial_every))
        self.rate_limit_rps = rate_limit_rps  # the actuator's (inf: none, nothing to mark)
        self._last_angle = None  # the front-wheel angle at the last sample sent [rad]
        color = COLORS.get(controller, (200, 200, 200))
        frame_s = self.every * dt
        self.trail_stride = max(1, int(round(TRAIL_POINT_S / frame_s)))  # frames between trail points
        self.trail_points = max(1, int(round(TRAIL_S / (self.trail_stride * frame_s))))
        self._frames_xy = np.zeros((0, 2))  # the ego's position at the last frames (as many as a trail reaches)
        self._frames_before = 0  # frames before the first one held
        self._traffic_sent = 0  # the sample up to which the other vehicles were sent
        # the twin of a signal (measured beside true, commanded beside actual) in a lighter shade, named apart
        twins = {"measured_lateral_deviation_m": "measured", "command_rad": "commanded", "front_wheel_angle_rad": "actual"}
        for key, _ in SIGNALS:
            shade = _shade(color) if key in ("measured_lateral_deviation_m", "command_rad") else color
            name = f"{label} {twins[key]}" if key in twins else label
            rec.log(f"signals/{key}/{label}", rr.SeriesLines(names=name, colors=[shade]), static=True)
        if math.isfinite(rate_limit_rps):
            rec.log(f"signals/rate_at_limit/{label}", rr.SeriesPoints(names=f"{label} rate at its limit", colors=[color],
                                                                      markers="cross", marker_sizes=[3.0]), static=True)
        for part, radius in (("ego", 0.12), ("trail", 0.25)):  # style once; the blocks carry geometry only
            rec.log(f"world/{label}/{part}", rr.LineStrips2D.from_fields(colors=[color], radii=[radius],
                                                                          draw_order=DRAW_ORDER[part]), static=True)
        # where the ego is, as a dot of a fixed size on screen: the whole road's view shows it at any zoom
        rec.log(f"world/{label}/where", rr.Points2D.from_fields(colors=[color], radii=[rr.Radius.ui_points(5.0)],
                                                                draw_order=DRAW_ORDER["where"]), static=True)
        rec.log(f"world/traffic/{label}", rr.Points2D.from_fields(draw_order=DRAW_ORDER["traffic"]), static=True)
        rec.log(f"world/traffic/{label}/boxes", rr.LineStrips2D.from_fields(
            colors=[(230, 200, 60)], radii=[0.1], draw_order=DRAW_ORDER["traffic"]), static=True)
        # the follow view's frame: /world/<label>/follow is at the ego's CG (a translation per frame, the world's
        # axes); its child flips y back, so that the view, drawn y downwards as every 2D view, has y up
        rec.log(f"world/{label}/follow/view", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)

    def _pose(self, trace, frames: np.ndarray, start: int, stop: int):
        """CG x, y [m] and heading [rad] at the frames (absolute sample numbers in ``start .. stop - 1``)."""
        pick = frames - start
        if trace.pose_x is not None:
            return tuple(trace.window(name, start, stop)[pick] for name in Trace.POSE)
        s = trace.window("arc_length_m", start, stop)[pick]
        e = trace.window("lateral_offset_m", start, stop)[pick]
        dpsi = trace.window("heading_error_rad", start, stop)[pick]
        frame = getattr(self.road, "frame_along", None)
        if frame is not None:
            px, py, tangent = frame(s)
        else:
            (px, py), tangent = self.road.point_at(s), self.road.heading_at(s)
        return px - np.sin(tangent) * e, py + np.cos(tangent) * e, tangent + dpsi

    def block(self, trace, start: int, stop: int) -> None:
        """Send samples [start, stop) of ``trace``."""
        if stop <= start:
            return
        rr, rec = self.rr, self.rec
        time_s = np.arange(start, stop) * self.dt
        index = [rr.TimeColumn("sim_time", duration=time_s)]
        channels = {"lateral_deviation_m": "lateral_deviation_m", "steering_rad": "steering_rad",
                    "yaw_rate_rps": "yaw_rate_rps", "speed_kmh": "speed_mps", "wind_force_n": "wind_force_n",
                    "observer_estimate": "observer_estimate", "command_rad": "command_rad",
                    "front_wheel_angle_rad": "front_wheel_angle_rad",
                    "measured_lateral_deviation_m": "measured_lateral_deviation_m", "friction": "friction"}
        for key, channel in channels.items():
            data = trace.window(channel, start, stop)
            if key == "speed_kmh":
                data = data * KMH_PER_MPS
            rec.send_columns(f"signals/{key}/{self.label}", indexes=index, columns=rr.Scalars.columns(scalars=data))
        frames = np.arange(start + (-start) % self.every, stop, self.every)
        if frames.size:
            x, y, heading = self._pose(trace, frames, start, stop)
            first_frame = self._frames_before + len(self._frames_xy)
            held = np.vstack([self._frames_xy, np.column_stack([x, y])])
            # trail of frame f: frames f - m stride, ..., f - stride (clipped at the first frame), then f itself
            numbers = first_frame + np.arange(len(frames))
            back = self.trail_stride * np.arange(self.trail_points, 0, -1)
            picks = np.maximum(numbers[:, None] - back[None, :], 0) - self._frames_before
            trails = np.concatenate([held[np.maximum(picks, 0)], held[numbers - self._frames_before][:, None, :]], axis=1)
            reach = self.trail_stride * self.trail_points  # frames a later trail can still reach back to
            drop = max(0, len(held) - reach)
            self._frames_xy, self._frames_before = held[drop:], self._frames_before + drop
            times = [rr.TimeColumn("sim_time", duration=frames * self.dt)]
            ones = [1] * len(frames)
            rec.send_columns(f"world/{self.label}/ego", indexes=times,
                             columns=rr.LineStrips2D.columns(strips=_box(x, y, heading)).partition(ones))
            rec.send_columns(f"world/{self.label}/trail", indexes=times,
                             columns=rr.LineStrips2D.columns(strips=trails).partition(ones))
            rec.send_columns(f"world/{self.label}/where", indexes=times,
                             columns=rr.Points2D.columns(positions=np.column_stack([x, y])))
            turn = 0.5 * self._road_direction(trace.window("arc_length_m", start, stop)[frames - start])
            quaternions = np.column_stack([np.zeros_like(turn), np.zeros_like(turn), np.sin(turn), np.cos(turn)])
            rec.send_columns(f"world/{self.label}/follow", indexes=times,
                             columns=rr.Transform3D.columns(translation=np.column_stack([x, y, np.zeros_like(x)]),
                                                            quaternion=quaternions))
        if math.isfinite(self.rate_limit_rps):
            self._rate_marks(trace, start, stop)
        self._traffic(trace, stop)

    def _road_direction(self, arc_length_m: np.ndarray) -> np.ndarray:
        """The direction [rad] of the road's chord from ``FOLLOW_CHORD_M`` behind to as far ahead of each arc
        length (smooth on any road, a polyline's too; clipped at an open road's ends)."""
        road = self.road
        behind, ahead = arc_length_m - FOLLOW_CHORD_M, arc_length_m + FOLLOW_CHORD_M
        if not road.closed:
            behind, ahead = np.clip(behind, 0.0, road.length_m), np.clip(ahead, 0.0, road.length_m)
        (x0, y0), (x1, y1) = road.point_at(behind), road.point_at(ahead)
        return np.arctan2(np.asarray(y1) - y0, np.asarray(x1) - x0)

    def _rate_marks(self, trace, start: int, stop: int) -> None:
        """Mark the samples [start, stop) whose step moved the front wheels at the actuator's rate limit (the
        step's mean rate, from the angle at its end and at the sample before, within ``RATE_AT_LIMIT_REL``)."""
        rr = self.rr
        angle = trace.window("front_wheel_angle_rad", start, stop)
        before = self._last_angle
        self._last_angle = float(angle[-1])
        previous = np.concatenate([[angle[0] if before is None else before], angle[:-1]])
        at = np.abs(angle - previous) >= (1.0 - RATE_AT_LIMIT_REL) * self.rate_limit_rps * self.dt
        if before is None:
            at[0] = False  # the first sample of the run has no step before it here
        if at.any():
            ks = np.arange(start, stop)[at]
            self.rec.send_columns(f"signals/rate_at_limit/{self.label}",
                                  indexes=[rr.TimeColumn("sim_time", duration=ks * self.dt)],
                                  columns=rr.Scalars.columns(scalars=angle[at]))

    def _traffic(self, trace, stop: int) -> None:
        """The other vehicles up to sample ``stop``: their front positions (points), and boxes of the built-in
        networks' car behind them at their heading."""
        rr = self.rr
        traffic = [(k, v) for k, v in trace.traffic if self._traffic_sent <= k < stop]
        self._traffic_sent = stop
        if not traffic:
            return
        ks = np.asarray([k for k, _ in traffic])
        counts = [len(v) for _, v in traffic]
        poses = np.asarray([(px, py, angle) for _, v in traffic for (_, px, py, angle) in v], dtype=float).reshape(-1, 3)
        index = [rr.TimeColumn("sim_time", duration=ks * self.dt)]
        self.rec.send_columns(f"world/traffic/{self.label}", indexes=index,
                              columns=rr.Points2D.columns(positions=poses[:, :2]).partition(counts))
        heading = np.radians(90.0 - poses[:, 2])  # SUMO's angle: degrees clockwise from north
        boxes = _box(poses[:, 0], poses[:, 1], heading, front=0.0, rear=-OTHER_LENGTH_M, width=OTHER_WIDTH_M)
        self.rec.send_columns(f"world/traffic/{self.label}/boxes", indexes=index,
                              columns=rr.LineStrips2D.columns(strips=boxes).partition(counts))


def _rate_limit(scenario) -> float:
    """The steering actuator's rate limit [rad/s] (inf: none)."""
    return float(getattr(getattr(scenario, "actuator", None), "rate_limit_rps", math.inf))


def _spatial_every(spatial_hz: float, dt: float) -> int:
    return max(1, int(round(1.0 / (spatial_hz * dt))))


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


def _distinct(labels) -> list[str]:
    """Labels made distinct in order: the second ``pd`` is ``pd_2``."""
    out, seen = [], {}
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        out.append(label if seen[label] == 1 else f"{label}_{seen[label]}")
    return out


def _unique_labels(results) -> list[str]:
    return _distinct(run_label(r.controller, r.summary.get("actuator_delay_s") or 0.0) for r in results)


def _labels_of(controllers, delay_s: float) -> list[str]:
    """The labels :meth:`LiveRecording.sink` gives runs of these controllers, in this order, at this delay."""
    return _distinct(run_label(controller, delay_s) for controller in controllers)


def _net_file(summary: dict) -> str | None:
    folder = summary.get("net_folder")
    if summary.get("net_file"):
        return summary["net_file"]
    if folder:
        for candidate in sorted(Path(folder).glob("*.net.xml")):
            return str(candidate)
    return None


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


def spawn_viewer(port: int) -> subprocess.Popen:
    """Start the native rerun viewer listening on 127.0.0.1:``port`` only (nothing on other addresses); return
    once it accepts connections (so the first blocks of a short run are not sent into the void)."""
    process = subprocess.Popen([_viewer_binary(), "--port", str(port), "--bind", "127.0.0.1", "--hide-welcome-screen"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    return _listening(process, port, "view: the rerun viewer")


WEB_PORT, GRPC_PORT = 9090, 9876  # rerun's defaults: the web viewer's page (HTTP) and its data (gRPC proxy)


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


def check_recording(path) -> None:
    """:class:`RecordingError` (one line) unless ``path`` is a complete, readable rerun recording."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"file: no recording at {str(path)!r}")
    with open(path, "rb") as handle:
        magic = handle.read(4)
    if magic[:3] != b"RRF":
        raise RecordingError(f"file: {str(path)!r} is not a rerun recording (.rrd)")
    import warnings

    import rerun.chunk as rrc

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": said below, in one line, if the file is damaged
            for _ in rrc.RrdReader(str(path)).stream():
                pass
    except Exception as exc:  # noqa: BLE001 - the reader raises RuntimeError / ValueError on a damaged file
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"file: {str(path)!r} is a damaged or truncated recording ({reason})") from None


def read_signal(path, signal: str, label: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a full-rate signal back from a recording: (sim_time [s], values)."""
    import rerun.chunk as rrc

    times, values = [], []
    entity = f"/signals/{signal}/{label}"
    for chunk in rrc.RrdReader(str(path)).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        t = batch.column(names.index("sim_time")).cast("int64").to_numpy() * 1e-9
        v = np.concatenate([np.asarray(x, dtype=float) for x in batch.column(names.index("Scalars:scalars")).to_pylist()])
        times.append(t)
        values.append(v)
    if not times:
        return np.zeros(0), np.zeros(0)
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.concatenate(values)[order]


def blueprint_views(path) -> dict[str, dict]:
    """The views of a recording's default blueprint, read back from the .rrd: {display name: {"origin",
    "contents" (the entity expressions), "bounds" (a 2D view's visual bounds, or None)}}."""
    import rerun.chunk as rrc

    reader = rrc.RrdReader(str(path))
    fields: dict[str, dict] = {}
    for entry in reader.blueprints():
        for chunk in reader.stream(store=entry):
            batch = chunk.to_record_batch()
            view = "/".join(chunk.entity_path.split("/")[:3])
            for column, key in (("ViewBlueprint:display_name", "name"), ("ViewBlueprint:space_origin", "origin"),
                                ("ViewContents:query", "contents"), ("VisualBounds2D:range", "bounds")):
                if column in batch.schema.names:
                    value = batch.column(column).to_pylist()[-1]
                    fields.setdefault(view, {})[key] = value if key == "contents" else value[0]
    return {f["name"]: {"origin": f.get("origin"), "contents": f.get("contents", []), "bounds": f.get("bounds")}
            for f in fields.values() if "name" in f}


def entity_paths(path) -> set[str]:
    """Every entity path in a recording."""
    import rerun.chunk as rrc

    return {chunk.entity_path for chunk in rrc.RrdReader(str(path)).stream()}


def render_preview(path, png_path, window_s: float = 60.0) -> Path:
    """A PNG of what a recording holds, read back from the .rrd (the headless preview).

    The top-down world (lane edges, zones, every run's trail, the other
    vehicles at the last sample) beside, or for a long and thin road above, the
    lateral deviation and steering of every run.  This is matplotlib drawing
    the recording's data, not the viewer.
    """
    import matplotlib.pyplot as plt

    fig = preview_figure(path, window_s)
    png_path = Path(png_path)
    write_atomically(png_path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))
    plt.close(fig)
    return png_path


ELONGATED = 4.0  # a world this many times longer than wide is drawn across the figure, its y axis stretched


def preview_figure(path, window_s: float = 60.0):
    """The figure :func:`render_preview` saves (matplotlib, Agg)."""
    check_recording(path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import rerun.chunk as rrc

    strips: dict[str, list] = {}
    points: dict[str, list] = {}
    labels: dict[str, str] = {}
    for chunk in rrc.RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "LineStrips2D:strips" in names:
            for row in batch.column(names.index("LineStrips2D:strips")).to_pylist():
                strips.setdefault(chunk.entity_path, []).extend(row or [])
            if "LineStrips2D:labels" in names:
                value = batch.column(names.index("LineStrips2D:labels")).to_pylist()[0]
                if value:
                    labels[chunk.entity_path] = value[0]
        if "Points2D:positions" in names:
            rows = batch.column(names.index("Points2D:positions")).to_pylist()
            if rows:
                points[chunk.entity_path] = rows[-1]
    runs = sorted({e.split("/")[3] for e in entity_paths(path) if e.startswith("/signals/lateral_deviation_m/")})
    road = [np.asarray(line) for entity, lines in strips.items() if entity.startswith("/world/road/") for line in lines]
    extent = np.vstack(road) if road else np.zeros((1, 2))
    span = np.ptp(extent, axis=0)
    elongated = span[0] > ELONGATED * max(span[1], 1e-9) or span[1] > ELONGATED * max(span[0], 1e-9)
    fig = plt.figure(figsize=(14, 6.5))
    fig.suptitle(f"{Path(path).name}: top-down view at the last sample (headless preview, not the viewer)", fontsize=11)
    if elongated:  # a long, thin road: the world across the figure (y stretched), the signals below it
        world = fig.add_axes([0.06, 0.62, 0.77, 0.26])
        signal_axes = [fig.add_axes([0.06, 0.08, 0.41, 0.4]), fig.add_axes([0.56, 0.08, 0.41, 0.4])]
    else:
        world = fig.add_axes([0.07, 0.08, 0.47, 0.8])
        signal_axes = [fig.add_axes([0.6, 0.55, 0.38, 0.33]), fig.add_axes([0.6, 0.09, 0.38, 0.33])]
    for entity, lines in strips.items():
        if entity.startswith("/world/road/lane_edges"):
            for line in lines:
                a = np.asarray(line)
                world.plot(a[:, 0], a[:, 1], color="0.6", linewidth=0.6)
        elif entity.startswith("/world/zones/"):
            for line in lines:
                a = np.asarray(line)
                world.plot(a[:, 0], a[:, 1], color="tab:blue", alpha=0.3, linewidth=8,
                           label=labels.get(entity, "crosswind zone"))
    others = [np.asarray(points[f"/world/traffic/{run}"]) for run in runs if points.get(f"/world/traffic/{run}")]
    for run in runs:
        trail = strips.get(f"/world/{run}/trail")
        if trail:
            a = np.asarray(trail[-1])
            world.plot(a[:, 0], a[:, 1], linewidth=2, label=f"{run} (last 10 s)")
        box = strips.get(f"/world/{run}/ego")
        if box:
            a = np.asarray(box[-1])
            world.fill(a[:, 0], a[:, 1], alpha=0.8)
    if others:  # every run's recording holds the same traffic (one world): drawn, and named, once
        a = others[-1]
        world.plot(a[:, 0], a[:, 1], "s", color="0.2", markersize=3, label="other vehicles")
    if elongated:
        world.set_aspect("auto")
        world.set_ylabel("y [m] (stretched)")
    else:
        world.set_aspect("equal")
        world.set_ylabel("y [m]")
    world.set_xlabel("x [m]")
    handles, names = world.get_legend_handles_labels()
    unique = dict(zip(names, handles))
    if elongated:
        world.legend(unique.values(), unique.keys(), fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        world.legend(unique.values(), unique.keys(), fontsize=7, loc="center")
    for ax, (signal, title) in zip(signal_axes, (("lateral_deviation_m", "lateral deviation [m]"),
                                                 ("steering_rad", "steering angle [rad]"))):
        for run in runs:
            t, v = read_signal(path, signal, run)
            keep = t >= (t.max() - window_s if len(t) else 0)
            ax.plot(t[keep], v[keep], linewidth=1, label=run)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("sim_time [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return fig
