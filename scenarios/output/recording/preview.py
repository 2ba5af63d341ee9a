"""The headless preview of a recording: matplotlib drawing what a .rrd file holds (:func:`render_preview`, a
PNG; :func:`preview_figure`, the figure), read back from the file, not the viewer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobdrive.scenarios.output.files import write_atomically
from dobdrive.scenarios.output.recording.reader import check_recording, entity_paths, read_signal

ELONGATED = 4.0  # a world this many times longer than wide is drawn across the figure, its y axis stretched
PREVIEW_SIGNALS = (("lateral_deviation_m", "lateral deviation [m]"), ("steering_rad", "steering angle [rad]"))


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


def preview_figure(path, window_s: float = 60.0):
    """The figure :func:`render_preview` saves (matplotlib, Agg).

    Parameters
    ----------
    path : path
        The recording (.rrd); :class:`dobdrive.agent.errors.RecordingError` unless it is whole.
    window_s : float
        The signals are drawn over their last ``window_s`` of simulated time [s].
    """
    check_recording(path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strips, points, labels = _world_geometry(path)
    runs = sorted({e.split("/")[3] for e in entity_paths(path) if e.startswith("/signals/lateral_deviation_m/")})
    elongated = _is_elongated(strips)
    fig = plt.figure(figsize=(14, 6.5))
    fig.suptitle(f"{Path(path).name}: top-down view at the last sample (headless preview, not the viewer)", fontsize=11)
    world, signal_axes = _preview_axes(fig, elongated)
    _draw_road(world, strips, labels)
    _draw_runs(world, strips, points, runs)
    _finish_world(world, elongated)
    _draw_signals(signal_axes, path, runs, window_s)
    return fig


def _world_geometry(path) -> tuple[dict, dict, dict]:
    """What the preview draws of a recording's world, read from its chunks.

    Returns
    -------
    strips : dict
        Every line strip (a list of [x, y] points [m]) of each entity that has them, in the file's order.
    points : dict
        The last row of points ([x, y] [m] each) of each entity that has them.
    labels : dict
        The label of each entity whose strips carry one (a zone's force or friction).
    """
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
    return strips, points, labels


def _is_elongated(strips: dict) -> bool:
    """True when the road's extent is ``ELONGATED`` times longer one way than the other."""
    road = [np.asarray(line) for entity, lines in strips.items() if entity.startswith("/world/road/") for line in lines]
    extent = np.vstack(road) if road else np.zeros((1, 2))
    span = np.ptp(extent, axis=0)
    return span[0] > ELONGATED * max(span[1], 1e-9) or span[1] > ELONGATED * max(span[0], 1e-9)


def _preview_axes(fig, elongated: bool):
    """The world's axes and the two signals' axes of the figure: a long, thin road across the figure (y
    stretched) with the signals below it; any other road beside them."""
    if elongated:
        world = fig.add_axes([0.06, 0.62, 0.77, 0.26])
        signal_axes = [fig.add_axes([0.06, 0.08, 0.41, 0.4]), fig.add_axes([0.56, 0.08, 0.41, 0.4])]
    else:
        world = fig.add_axes([0.07, 0.08, 0.47, 0.8])
        signal_axes = [fig.add_axes([0.6, 0.55, 0.38, 0.33]), fig.add_axes([0.6, 0.09, 0.38, 0.33])]
    return world, signal_axes


def _draw_road(world, strips: dict, labels: dict) -> None:
    """The lane edges and the crosswind zones (named by their label)."""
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


def _draw_runs(world, strips: dict, points: dict, runs: list[str]) -> None:
    """Every run's trail and ego box at the last sample, and the other vehicles there."""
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


def _finish_world(world, elongated: bool) -> None:
    """The world's aspect, axis labels and legend (each name once)."""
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


def _draw_signals(signal_axes, path, runs: list[str], window_s: float) -> None:
    """The lateral deviation and the steering of every run over the last ``window_s`` [s]."""
    for ax, (signal, title) in zip(signal_axes, PREVIEW_SIGNALS):
        for run in runs:
            t, v = read_signal(path, signal, run)
            keep = t >= (t.max() - window_s if len(t) else 0)
            ax.plot(t[keep], v[keep], linewidth=1, label=run)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("sim_time [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
