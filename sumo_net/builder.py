"""Build the SUMO networks of the built-in roads from Python (netconvert from the eclipse-sumo wheel).

Roads (:class:`NetworkConfig` ``road``):

``ellipse``
    The paper's pinned 500 x 300 m ellipse, a closed loop (the ego lane's centre
    line *is* the ellipse).
``straight``
    A straight road from the origin heading north, ``length_m`` long.
``double-lane-change``
    A two-lane straight road along +x (X from -100 m to 500 m); the ego's
    reference is the double lane change drawn across its two lanes.
``clothoid-highway``
    straight - clothoid - arc (R = 500 m) - clothoid - straight and the reversed
    curve, three lanes, 120 km/h (the ego lane's centre line is the designed curve).
any other name, with ``geometry``
    A road no builder here knows (a plug-in's, :mod:`dobdrive.agent.road_plugins`),
    given as its centre line sampled along its arc length
    (:class:`dobdrive.sumo_net.sampled_road.SampledRoad`): the ego lane's centre
    line is that polyline, as for the clothoid highway; the geometry's digest is
    part of the configuration's.

Generated files (all reproducible from the configuration, each declaring its
XML schema so that ``sumo -X always`` accepts it):

``<road>.nod.xml``, ``<road>.edg.xml``
    Plain XML input for netconvert: nodes on the road, edges with shape points
    about ``shape_spacing_m`` apart.  The edge shape is the ego lane's centre line
    offset to the centre of the lane group.
``<road>.net.xml``
    netconvert output (``--offset.disable-normalization``, ``--precision 4``).
``<road>.rou.xml``
    The routes and the background vehicles (loops repeat; an open road gets a flow too).
``crosswind.add.xml``
    Crosswind zones as filled polygons of type ``crosswind`` with a ``force_n``
    parameter, drawn above the road in sumo-gui.
``<road>.sumocfg``
    Step length 0.01 s.
``build.json``
    What was built from what (configuration hash, SUMO version), the measured
    distance between the ego lane's centre line and the designed road, and the
    SHA-256 of every file: a cached network whose files no longer match is rebuilt.

This module builds (:func:`build_network`, :func:`cached_network`); what a network
is built from is :mod:`dobdrive.sumo_net.network_config`, the files' text
:mod:`dobdrive.sumo_net.network_xml`, reading a built network and the cache folder
:mod:`dobdrive.sumo_net.network_files` (every name is importable from here too).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from dobdrive.agent.errors import NetworkError
from dobdrive.agent.road import EllipseRoad
from dobdrive.sumo_net.network_config import BUILDER_VERSION, DLC_X_RANGE_M, ROADS, NetworkConfig, TrafficConfig
from dobdrive.sumo_net.network_files import (
    FILE_SUFFIXES,
    NetworkFiles,
    _usable_cache,  # noqa: F401 - kept importable from here (it lived here)
    cache_dir,
    file_digest,
    file_names,
    read_network,
)
from dobdrive.sumo_net.network_xml import (
    POLYGON_LAYER,
    _fmt_shape,  # noqa: F401 - kept importable from here (it lived here)
    _offset_points,  # noqa: F401
    edges_xml,
    friction_polygons_xml,
    nodes_xml,
    routes_xml,
    sumocfg_xml,
    xml_header,
    zone_polygon,
    zones_xml,
)

__all__ = [
    "BUILDER_VERSION",
    "ROADS",
    "TrafficConfig",
    "NetworkConfig",
    "NetworkFiles",
    "find_netconvert",
    "sumo_version",
    "build_network",
    "read_network",
    "cache_dir",
    "cached_network",
    "lane_shapes",
    "distance_to_ellipse",
    "xml_header",
    # moved into the modules beside this one, named from here too
    "DLC_X_RANGE_M",
    "FILE_SUFFIXES",
    "POLYGON_LAYER",
    "file_names",
    "zone_polygon",
    "friction_polygons_xml",
]

_file_digest = file_digest  # the name it had here before it moved (dobdrive.sumo_net.network_files)


def find_netconvert() -> str:
    """The netconvert binary of the eclipse-sumo wheel (or $SUMO_HOME)."""
    try:
        import sumolib

        binary = sumolib.checkBinary("netconvert")
    except Exception as exc:  # noqa: BLE001 - sumolib missing
        raise NetworkError(f"netconvert: cannot locate it ({exc}); install eclipse-sumo") from None
    if not (os.path.isfile(binary) and os.access(binary, os.X_OK)) and shutil.which(binary) is None:
        raise NetworkError("netconvert: not found (install the eclipse-sumo wheel: pip install eclipse-sumo)")
    return binary


def sumo_version() -> str:
    """Version of the installed SUMO wheel."""
    try:
        from importlib.metadata import version

        return version("eclipse-sumo")
    except Exception:  # noqa: BLE001
        return "unknown"


def _write(path: Path, text: str) -> None:
    path.write_text(text, encoding="utf-8")


def build_network(out_dir: str | os.PathLike, config: NetworkConfig | None = None) -> NetworkFiles:
    """Write all files into ``out_dir`` (created; replaced atomically) and return their paths.

    Raises
    ------
    NetworkError
        netconvert missing or failing, an output folder that cannot be written.
    """
    config = config or NetworkConfig()
    out = Path(out_dir)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    except OSError as exc:
        raise NetworkError(f"out: cannot write in {str(out.parent)!r} ({exc.strerror})") from None
    netconvert = find_netconvert()
    try:
        _build_into(staging, config, netconvert)
        if out.exists():
            try:  # another process (a sweep worker) may have built the same network meanwhile
                existing = read_network(out, expect=config)
            except NetworkError:
                shutil.rmtree(out, ignore_errors=True)
            else:
                shutil.rmtree(staging, ignore_errors=True)
                return existing
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return read_network(out, expect=config)


def _build_into(folder: Path, config: NetworkConfig, netconvert: str) -> None:
    """Every file of the network into ``folder``: netconvert's input, its output, the routes, zones, ``.sumocfg``
    and ``build.json``."""
    net_name, routes_name, zones_name, config_name = names = file_names(config.road)
    stem = net_name.removesuffix(".net.xml")
    road = config.lane_road()
    length = road.length_m
    left = config.lane_group_left_m
    m = config.edges
    bounds = [length * k / m for k in range(m + 1)]
    ids = [f"e{k}" for k in range(m)]
    _write(folder / f"{stem}.nod.xml", nodes_xml(road, bounds, left, config.closed))
    _write(folder / f"{stem}.edg.xml", edges_xml(config, road, bounds, ids, left))
    _netconvert(netconvert, folder, stem, net_name)
    _write(folder / routes_name, routes_xml(config, ids, length))
    _write(folder / zones_name, zones_xml(config, road, left))
    _write(folder / config_name, sumocfg_xml(names))
    report = {
        "builder_version": BUILDER_VERSION,
        "config_digest": config.digest(),
        "sumo_version": sumo_version(),
        "road": config.road,
        "closed": config.closed,
        "road_length_m": length,
        "loop_length_m": length,
        "ego_lane": config.ego_lane,
        "edges": ids,
        "ego_lane_max_error_m": ego_lane_error_m(folder / net_name, config),
        "zones": [asdict(z) for z in config.crosswind],
        "friction_zones": [asdict(z) for z in config.friction_zones],
        "traffic": asdict(config.traffic),
        "files": {name: file_digest(folder / name) for name in names},
    }
    if config.geometry is not None:  # a sampled road (a plug-in's): what it was built from
        report["geometry_digest"] = config.geometry.digest
    _write(folder / "build.json", json.dumps(report, indent=2))


def _netconvert(netconvert: str, folder: Path, stem: str, net_name: str) -> None:
    """``<stem>.nod.xml`` and ``<stem>.edg.xml`` in ``folder`` into ``net_name`` (:class:`NetworkError` if it fails)."""
    command = [
        netconvert, "--node-files", f"{stem}.nod.xml", "--edge-files", f"{stem}.edg.xml",
        "--output-file", net_name, "--offset.disable-normalization", "true", "--precision", "4",
        "--no-turnarounds", "true", "--geometry.remove", "false", "--junctions.corner-detail", "0",
        "--no-warnings", "true",
    ]
    done = subprocess.run(command, cwd=folder, capture_output=True, text=True)
    if done.returncode != 0:
        detail = (done.stderr or done.stdout).strip().splitlines()
        raise NetworkError(f"netconvert: failed ({detail[-1] if detail else done.returncode})")


def lane_shapes(net_file: Path) -> dict[str, np.ndarray]:
    """Lane id -> shape (n, 2) from a .net.xml (sumolib, no simulation)."""
    from dobdrive.sumo_net.routes import read_net

    net = read_net(net_file)
    shapes = {}
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            shapes[lane.getID()] = np.asarray(lane.getShape(), dtype=float)
    return shapes


def ego_lane_error_m(net_file: Path, config: NetworkConfig) -> float:
    """Largest distance between the ego lane's centre line (vertices and segment midpoints) and the designed road."""
    from dobdrive.sumo_net.routes import route_geometry

    geometry = route_geometry(net_file, [f"e{k}" for k in range(config.edges)], config.ego_lane)
    points = geometry.points
    mids = 0.5 * (points[1:] + points[:-1])
    probe = np.vstack([points, mids])
    if config.road == "ellipse":
        return float(np.max(np.abs(distance_to_ellipse(probe, config.path))))
    track = config.lane_road().track()
    return float(max(abs(track.project(float(x), float(y))[1]) for x, y in probe))


def distance_to_ellipse(points: np.ndarray, path: EllipseRoad) -> np.ndarray:
    """Signed distance of points to the ellipse (positive outside), by Newton on the foot point."""
    a, b = path.semi_axis_x_m, path.semi_axis_y_m
    x, y = points[:, 0], points[:, 1]
    t = np.arctan2(a * y, b * x)
    for _ in range(30):
        ct, st = np.cos(t), np.sin(t)
        ex, ey = a * ct - x, b * st - y
        dx, dy = -a * st, b * ct
        f = ex * dx + ey * dy
        df = dx * dx + dy * dy + ex * (-a * ct) + ey * (-b * st)
        t = t - f / df
    fx, fy = a * np.cos(t), b * np.sin(t)
    dist = np.hypot(x - fx, y - fy)
    outside = (x / a) ** 2 + (y / b) ** 2 > 1.0
    return np.where(outside, dist, -dist)


def _stderr_line(line: str) -> None:
    print(f"dobdrive: {line}", file=sys.stderr, flush=True)


def cached_network(config: NetworkConfig | None = None, progress=None, note=_stderr_line) -> NetworkFiles:
    """The network for ``config`` from the cache, built first if missing, rebuilt if stale or damaged.

    ``progress`` (a callable taking one line, or None) hears about a first
    build; ``note`` about a damaged network being rebuilt (a one-line note).
    """
    config = config or NetworkConfig()
    folder = cache_dir() / f"net-{config.digest()}"
    damaged = None
    if folder.is_dir():  # a valid network is used where it is, also from a cache that cannot be written
        try:
            return read_network(folder, expect=config)
        except NetworkError as exc:
            damaged = exc
    folder = _usable_cache() / folder.name  # building needs a writable cache
    if damaged is None:
        if progress:
            progress(f"building the SUMO network ({config.road}, first use) into {folder} ...")
    else:
        if note:
            note(f"note: the cached network was unusable ({str(damaged).removeprefix('network: ')}); rebuilding it")
        shutil.rmtree(folder, ignore_errors=True)
    return build_network(folder, config)
