"""What a recording holds: the static road and zones (:func:`log_static`) and each run's entities, written
block by block (:class:`RunChannels`), the same for a file written after the runs and a live recording.

The layout (entity paths, timeline ``sim_time``) is described in :mod:`dobdrive.scenarios.output.recording`.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from pathlib import Path

import numpy as np

from dobdrive.agent.engine import Trace
from dobdrive.agent.params import KMH_PER_MPS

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
FOLLOW_CHORD_M = 10.0  # the follow view is turned to the road's chord from 10 m behind the ego to 10 m ahead
OTHER_LENGTH_M, OTHER_WIDTH_M = 4.6, 1.8  # the other vehicles are drawn as the built-in networks' car (SUMO's
#                                           front position and angle; a vehicle of another size is drawn as this car)
DRAW_ORDER = {"zones": 10.0, "friction_zones": 11.0, "lane_edges": 20.0, "reference": 21.0, "trail": 30.0,
              "traffic": 40.0, "ego": 50.0, "where": 60.0}  # 2D draw order, larger on top: the ego over all, the zones under all
RATE_AT_LIMIT_REL = 1e-6  # a step's mean steering rate within this (relative) of the actuator's limit is at it


def run_label(controller: str, delay_s: float = 0.0) -> str:
    """Entity-safe label of a run: its controller (plus the delay when there is one)."""
    label = controller + (f"@{delay_s:g}s" if delay_s else "")
    label = label.replace("+", "_").replace("@", "_at_").replace(".", "p")
    return re.sub(r"[^A-Za-z0-9_\-]", "_", label)


def _shade(color, towards_white: float = 0.55):
    """A lighter shade of an RGB colour (the measured or commanded twin of a run's signal)."""
    return tuple(round(c + (255 - c) * towards_white) for c in color)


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
    """The labels a live recording's sinks give runs of these controllers, in this order, at this delay
    (:meth:`dobdrive.scenarios.output.recording.live.LiveRecording.sink`)."""
    return _distinct(run_label(controller, delay_s) for controller in controllers)


def _net_file(summary: dict) -> str | None:
    folder = summary.get("net_folder")
    if summary.get("net_file"):
        return summary["net_file"]
    if folder:
        for candidate in sorted(Path(folder).glob("*.net.xml")):
            return str(candidate)
    return None
