"""Rerun recordings of finished runs (one-way: the loops hand plain arrays here).

Layout of a recording (timeline ``sim_time``, seconds):

- ``/world/road/...``  lane edges (from the SUMO network, or the analytic road) and
  the reference path, logged once as static data; ``/world/zones/<name>`` the
  crosswind zones as translucent bands labelled with their force;
- ``/world/<run>/ego`` the ego as a box oriented by its heading, ``/world/<run>/trail``
  its last seconds of path, ``/world/traffic`` every other vehicle (SUMO host), at
  ``spatial_hz`` (default 20 Hz);
- ``/signals/<signal>/<run>`` full-rate time series (lateral deviation, steering,
  yaw rate, speed, wind force, observer estimate), written with ``send_columns``.

Runs of several controllers on the same case share one recording, one time axis.
"""

from __future__ import annotations

import os
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

SIGNALS = (
    ("lateral_deviation_m", "lateral deviation [m]"),
    ("steering_rad", "steering angle [rad]"),
    ("yaw_rate_rps", "yaw rate [rad/s]"),
    ("speed_kmh", "speed [km/h]"),
    ("wind_force_n", "crosswind force [N]"),
    ("observer_estimate", "observer estimate"),
)
COLORS = {"pd": (230, 80, 60), "pd+dob": (40, 140, 230), "pd+cdob": (240, 170, 30), "pd+pdob": (60, 180, 90)}
EGO_LENGTH_M, EGO_WIDTH_M, CG_TO_REAR_M = 4.9, 1.9, 2.7
TRAIL_S = 10.0


def run_label(result) -> str:
    """Entity-safe label of a run: its controller (plus delay when there is one)."""
    s = result.summary
    label = result.controller
    if s.get("actuator_delay_s"):
        label += f"@{s['actuator_delay_s']:g}s"
    return label.replace("+", "_").replace("@", "_at_").replace(".", "p")


def world_pose(result) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CG position and heading of the ego per sample (SUMO: measured; otherwise from the path-frame state)."""
    trace = result.trace
    if "world_pose" in trace.extra:
        x, y, heading = trace.extra["world_pose"]
        return x, y, heading
    from scenarios.api import make_path

    path = make_path(result.scenario)
    from agent.params import get_param_set

    params_ls = get_param_set(result.scenario.params).preview_distance_m
    s = result.arc_length_m
    dpsi = trace.states[2]
    e = trace.lateral_deviation_m - params_ls * np.sin(dpsi)
    px, py = path.point_at(s)
    tangent = path.heading_at(s)
    return px - np.sin(tangent) * e, py + np.cos(tangent) * e, tangent + dpsi


def _signals(result) -> dict[str, np.ndarray]:
    trace = result.trace
    speed = trace.extra.get("speed_mps")
    n = trace.steps
    return {
        "lateral_deviation_m": trace.lateral_deviation_m,
        "steering_rad": trace.steering_rad,
        "yaw_rate_rps": trace.extra.get("yaw_rate_rps", trace.states[1] if trace.states.shape[0] > 1 else np.zeros(n)),
        "speed_kmh": (speed if speed is not None else np.full(n, result.scenario.speed_mps)) * 3.6,
        "wind_force_n": trace.wind_force_n,
        "observer_estimate": trace.observer_estimate,
    }


def _box(x, y, heading):
    """Closed outline (5, 2) of the ego's box around its CG."""
    c, s = np.cos(heading), np.sin(heading)
    front, rear, half = EGO_LENGTH_M - CG_TO_REAR_M, -CG_TO_REAR_M, EGO_WIDTH_M / 2
    local = np.array([[front, half], [rear, half], [rear, -half], [front, -half], [front, half]])
    return np.column_stack([x + c * local[:, 0] - s * local[:, 1], y + s * local[:, 0] + c * local[:, 1]])


def _road_lines(result):
    """Lane edges: from the SUMO network when there is one, else from the analytic road."""
    folder = result.trace.extra.get("net_folder")
    if folder:
        return _network_lane_edges(str(folder))
    from scenarios.api import make_path

    path = make_path(result.scenario)
    s = np.linspace(0.0, getattr(path, "length_m", 1000.0), 3000)
    x, y = path.point_at(s)
    t = path.heading_at(s)
    return [np.column_stack([x - np.sin(t) * off, y + np.cos(t) * off]) for off in (1.75, -1.75)]


@lru_cache(maxsize=4)
def _network_lane_edges(folder: str):
    """Both borders of every lane of a built network (read once per folder)."""
    from sumo_net.builder import lane_shapes

    shapes = lane_shapes(Path(folder) / "ellipse.net.xml")
    width = 3.5
    edges = []
    for lane_id, shape in shapes.items():
        if lane_id.startswith(":") or len(shape) < 2:
            continue
        d = np.diff(shape, axis=0)
        normal = np.column_stack([-d[:, 1], d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None]
        normal = np.vstack([normal, normal[-1:]])
        edges += [shape + normal * width / 2, shape - normal * width / 2]
    return edges


def write_recording(results, path, spatial_hz: float = 20.0, application_id: str = "dobdrive") -> Path:
    """Write one .rrd with every run in ``results`` (same case, different controllers).

    Written to a temporary file and renamed: an existing recording is never truncated.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    results = list(results)
    if not results:
        raise ValueError("rerun: nothing to record")
    path = Path(path)
    first = results[0]
    dt = first.scenario.sample_time_s
    labels = [run_label(r) for r in results]
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/world", name="road (top-down)"),
            rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/signals/{key}", name=title) for key, title in SIGNALS]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".rrd.tmp", dir=path.parent or ".")
    os.close(handle)
    rec = rr.RecordingStream(application_id, recording_id=f"{first.scenario.name}-{'-'.join(labels)}")
    try:
        rec.save(temporary, default_blueprint=blueprint)
        rec.log("world/road/lane_edges", rr.LineStrips2D(_road_lines(first), colors=[(150, 150, 150)], radii=[0.15]),
                static=True)
        from scenarios.api import make_path

        road = make_path(first.scenario)
        s_ref = np.linspace(0.0, getattr(road, "length_m", 1000.0), 4000)
        rec.log("world/road/reference", rr.LineStrips2D([np.column_stack(road.point_at(s_ref))], colors=[(90, 90, 90)],
                                                          radii=[0.05]), static=True)
        for zone in first.scenario.crosswind:
            s_zone = np.linspace(zone.start_m, zone.end_m, 200)
            band = np.column_stack(road.point_at(s_zone))
            rec.log(f"world/zones/{zone.name or 'zone'}",
                    rr.LineStrips2D([band], radii=[5.0], colors=[(0, 120, 255, 70)],
                                    labels=[f"crosswind {zone.force_n:g} N"]), static=True)
        every = max(1, int(round(1.0 / (spatial_hz * dt))))
        for result, label in zip(results, labels):
            n = result.trace.steps
            if n == 0:
                continue
            time_s = result.trace.time_s
            color = COLORS.get(result.controller, (200, 200, 200))
            for key, values in _signals(result).items():
                entity = f"signals/{key}/{label}"
                rec.log(entity, rr.SeriesLines(names=label, colors=[color]), static=True)
                rec.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=time_s)],
                                 columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))
            x, y, heading = world_pose(result)
            frames = np.arange(0, n, every)
            boxes = [_box(x[k], y[k], heading[k]) for k in frames]
            times = rr.TimeColumn("sim_time", duration=time_s[frames])
            rec.send_columns(f"world/{label}/ego", indexes=[times],
                             columns=rr.LineStrips2D.columns(strips=boxes, colors=[color] * len(frames)).partition([1] * len(frames)))
            span = int(round(TRAIL_S / dt))
            trails = [np.column_stack([x[max(0, k - span):k + 1:every], y[max(0, k - span):k + 1:every]]) for k in frames]
            trails = [t if len(t) > 1 else np.vstack([t, t]) for t in trails]
            rec.send_columns(f"world/{label}/trail", indexes=[times],
                             columns=rr.LineStrips2D.columns(strips=trails, colors=[color] * len(frames)).partition([1] * len(frames)))
            traffic = result.trace.extra.get("traffic") or []
            if traffic:
                ks = [k for k, _ in traffic]
                counts = [len(v) for _, v in traffic]
                flat = np.asarray([(px, py) for _, v in traffic for (_, px, py, _) in v], dtype=float).reshape(-1, 2)
                rec.send_columns(f"world/traffic/{label}", indexes=[rr.TimeColumn("sim_time", duration=time_s[ks])],
                                 columns=rr.Points2D.columns(positions=flat).partition(counts))
        rec.flush()
    except BaseException:
        rec.disconnect()
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    rec.disconnect()
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(temporary, 0o666 & ~umask)
    os.replace(temporary, path)
    return path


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


def entity_paths(path) -> set[str]:
    """Every entity path in a recording."""
    import rerun.chunk as rrc

    return {chunk.entity_path for chunk in rrc.RrdReader(str(path)).stream()}


def render_preview(path, png_path, window_s: float = 60.0) -> Path:
    """A PNG of what a recording holds, read back from the .rrd (for machines without a screen).

    Left: the top-down world (lane edges, zones, every run's trail, the other
    vehicles at the last sample); right: the lateral deviation and steering of
    every run.  This is matplotlib drawing the recording's data, not the viewer.
    """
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
    fig = plt.figure(figsize=(14, 6.5))
    world = fig.add_axes([0.04, 0.08, 0.5, 0.84])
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
    for run in runs:
        trail = strips.get(f"/world/{run}/trail")
        if trail:
            a = np.asarray(trail[-1])
            world.plot(a[:, 0], a[:, 1], linewidth=2, label=f"{run} (last 10 s)")
        box = strips.get(f"/world/{run}/ego")
        if box:
            a = np.asarray(box[-1])
            world.fill(a[:, 0], a[:, 1], alpha=0.8)
        others = points.get(f"/world/traffic/{run}")
        if others:
            a = np.asarray(others)
            world.plot(a[:, 0], a[:, 1], "s", color="0.2", markersize=3, label="other vehicles")
    world.set_aspect("equal")
    world.set_xlabel("x [m]")
    world.set_ylabel("y [m]")
    world.set_title(f"{Path(path).name}: top-down view at the last sample")
    world.legend(fontsize=7, loc="center")
    for i, (signal, title) in enumerate((("lateral_deviation_m", "lateral deviation [m]"),
                                         ("steering_rad", "steering angle [rad]"))):
        ax = fig.add_axes([0.6, 0.56 - 0.47 * i, 0.38, 0.36])
        for run in runs:
            t, v = read_signal(path, signal, run)
            keep = t >= (t.max() - window_s if len(t) else 0)
            ax.plot(t[keep], v[keep], linewidth=1, label=run)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("sim_time [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    from scenarios.cli import write_atomically

    png_path = Path(png_path)
    write_atomically(png_path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))
    plt.close(fig)
    return png_path
