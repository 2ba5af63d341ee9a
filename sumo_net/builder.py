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
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from dobdrive.agent.errors import NetworkError
from dobdrive.agent.params import MPS_PER_KMH
from dobdrive.agent.road import (
    CrosswindZone,
    EllipseRoad,
    PolylineRoad,
    StraightRoad,
    check_zones_on_road,
    clothoid_highway_road,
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
]

BUILDER_VERSION = 7
ROADS = ("ellipse", "straight", "double-lane-change", "clothoid-highway")
FILE_SUFFIXES = (".net.xml", ".rou.xml", ".sumocfg")  # named after the road: ellipse.net.xml, ...
DLC_X_RANGE_M = (-100.0, 500.0)
POLYGON_LAYER = 4  # sumo-gui draws the road at layer 0-2; polygons from layer 3 up are visible above it


@dataclass(frozen=True)
class TrafficConfig:
    """Background traffic (deterministic from ``seed``)."""

    vehicles: int = 20  # number of background vehicles
    speed_min_kmh: float = 60.0  # slowest desired speed [km/h]
    speed_max_kmh: float = 100.0  # fastest desired speed [km/h]
    seed: int = 7


@dataclass(frozen=True)
class NetworkConfig:
    """Everything the generated files depend on."""

    road: str = "ellipse"
    semi_axis_x_m: float = 500.0  # ellipse: a [m]
    semi_axis_y_m: float = 300.0  # ellipse: b [m]
    length_m: float = 10_000.0  # straight: length [m]
    lanes: int = 2
    ego_lane: int = 0  # the lane whose centre line is the road (0 = rightmost)
    lane_width_m: float = 3.5
    speed_limit_kmh: float = 110.0  # suitable for 90 km/h
    shape_spacing_m: float = 1.0  # distance between shape points [m]
    edges: int = 32  # edges along the road (short edges keep moveToXY's lane matching cheap)
    crosswind: tuple[CrosswindZone, ...] = (CrosswindZone(400.0, 700.0, 500.0, "paper-zone"),)
    friction_zones: tuple = ()  # FrictionZone: drawn in sumo-gui (the plant reads them by arc length)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    laps: int = 400  # loops: route repetitions (enough for hours)

    def __post_init__(self) -> None:
        if self.road not in ROADS:
            raise NetworkError(f"road: unknown road {self.road!r} (allowed: {', '.join(ROADS)})")
        if self.lanes < 1:
            raise NetworkError(f"lanes: must be >= 1 (got {self.lanes})")
        if not 0 <= self.ego_lane < self.lanes:
            raise NetworkError(f"ego_lane: no lane {self.ego_lane} on a {self.lanes}-lane road (allowed: 0..{self.lanes - 1})")
        if self.edges < 2:
            raise NetworkError(f"edges: a road needs >= 2 edges (got {self.edges})")
        try:
            check_zones_on_road(self.crosswind, self.lane_road())
        except Exception as exc:  # noqa: BLE001 - InputError from the road check: a network error here
            raise NetworkError(str(exc)) from None

    @property
    def closed(self) -> bool:
        return self.road == "ellipse"

    def digest(self) -> str:
        """Hash of the configuration and the builder version."""
        data = asdict(self)
        if not data["friction_zones"]:
            del data["friction_zones"]  # networks built before friction zones existed stay valid
        data["builder_version"] = BUILDER_VERSION
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def lane_road(self):
        """The road whose centre line is the ego lane (for the double lane change: the straight lanes)."""
        if self.road == "ellipse":
            return EllipseRoad(self.semi_axis_x_m, self.semi_axis_y_m)
        if self.road == "straight":
            return StraightRoad(self.length_m)
        if self.road == "double-lane-change":
            x0, x1 = DLC_X_RANGE_M
            return PolylineRoad([(x0, 0.0), (x1, 0.0)], closed=False, name="double-lane-change lanes")
        return clothoid_highway_road()

    @property
    def path(self) -> EllipseRoad:
        """The analytic ellipse (the ego lane's centre line); ellipse networks only."""
        return EllipseRoad(self.semi_axis_x_m, self.semi_axis_y_m)


@dataclass(frozen=True)
class NetworkFiles:
    """Paths of a built network."""

    folder: Path
    net: Path
    routes: Path
    additional: Path
    config: Path
    report: dict

    @property
    def max_lane_error_m(self) -> float:
        """Largest distance between the ego lane's centre line and the designed road [m]."""
        return float(self.report["ego_lane_max_error_m"])

    @property
    def edges(self) -> list[str]:
        return list(self.report["edges"])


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


def xml_header(root: str, schema: str) -> str:
    """An opening tag that declares the SUMO schema of the file (``sumo -X always`` validates it)."""
    return (f'<{root} xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
            f'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/{schema}">')


def _offset_points(road, s_from: float, s_to: float, spacing: float, left_m: float) -> np.ndarray:
    n = max(2, int(math.ceil((s_to - s_from) / spacing)) + 1)
    s = np.linspace(s_from, s_to, n)
    x, y = road.point_at(s)
    heading = road.heading_at(s)
    return np.column_stack([x - np.sin(heading) * left_m, y + np.cos(heading) * left_m])


def _fmt_shape(points: np.ndarray) -> str:
    return " ".join(f"{x:.4f},{y:.4f}" for x, y in points)


def zone_polygon(road, zone: CrosswindZone, half_width_m: float, left_m: float) -> np.ndarray:
    """Road-covering polygon of a crosswind zone: between the road borders over [start, end)."""
    centre = _offset_points(road, zone.start_m, zone.end_m, 2.0, left_m)
    s = np.linspace(zone.start_m, zone.end_m, len(centre))
    heading = road.heading_at(s)
    normal = np.column_stack([-np.sin(heading), np.cos(heading)])
    return np.vstack([centre - normal * half_width_m, (centre + normal * half_width_m)[::-1]])


def file_names(road: str) -> tuple[str, str, str, str]:
    """(network, routes, zones, configuration) file names of a built road."""
    return f"{road}.net.xml", f"{road}.rou.xml", "crosswind.add.xml", f"{road}.sumocfg"


def _write(path: Path, text: str) -> None:
    path.write_text(text, encoding="utf-8")


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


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
    net_name, routes_name, zones_name, config_name = names = file_names(config.road)
    stem = config.road
    road = config.lane_road()
    length = road.length_m
    # the edge shape is the centre of the lane group; lane 0 (rightmost) lies half the group width to the right
    left = (config.lanes - 1) * config.lane_width_m / 2.0 - config.ego_lane * config.lane_width_m
    m = config.edges
    bounds = [length * k / m for k in range(m + 1)]
    ids = [f"e{k}" for k in range(m)]
    node_count = m if config.closed else m + 1
    nodes, edges = [], []
    for k in range(node_count):
        x, y = (float(v[0]) for v in road.point_at(np.array([bounds[k]])))
        heading = float(road.heading_at(np.array([bounds[k]]))[0])
        nx, ny = x - math.sin(heading) * left, y + math.cos(heading) * left
        kind = "priority" if (config.closed or 0 < k < m) else "dead_end"
        nodes.append(f'    <node id="n{k}" x="{nx:.4f}" y="{ny:.4f}" type="{kind}"/>')
    for k in range(m):
        points = _offset_points(road, bounds[k], bounds[k + 1], config.shape_spacing_m, left)
        edges.append(
            f'    <edge id="{ids[k]}" from="n{k}" to="n{(k + 1) % node_count}" numLanes="{config.lanes}" '
            f'speed="{config.speed_limit_kmh * MPS_PER_KMH:.4f}" width="{config.lane_width_m}" spreadType="center" '
            f'shape="{_fmt_shape(points)}"/>'
        )
    _write(folder / f"{stem}.nod.xml", xml_header("nodes", "nodes_file.xsd") + "\n" + "\n".join(nodes) + "\n</nodes>\n")
    _write(folder / f"{stem}.edg.xml", xml_header("edges", "edges_file.xsd") + "\n" + "\n".join(edges) + "\n</edges>\n")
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
    _write(folder / routes_name, _routes_xml(config, ids, length))
    _write(folder / zones_name, _zones_xml(config, road, left))
    _write(folder / config_name, _sumocfg_xml(names))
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
        "files": {name: _file_digest(folder / name) for name in names},
    }
    _write(folder / "build.json", json.dumps(report, indent=2))


def _routes_xml(config: NetworkConfig, ids: list[str], length: float) -> str:
    traffic = config.traffic
    rng = np.random.default_rng(traffic.seed)
    lines = [
        xml_header("routes", "routes_file.xsd"),
        '    <vType id="ego" length="4.9" width="1.9" minGap="2.0" accel="2.6" decel="4.5" sigma="0" '
        'maxSpeed="50" color="1,0,0" guiShape="passenger/sedan"/>',
        '    <vType id="car" length="4.6" width="1.8" minGap="2.5" accel="2.0" decel="4.5" sigma="0" '
        'maxSpeed="50" speedDev="0" lcStrategic="-1"/>',
    ]
    m = len(ids)
    if config.closed:
        for k in range(m):  # one route per starting edge, each looping forever
            edges = " ".join(ids[(k + i) % m] for i in range(m))
            lines.append(f'    <route id="{"loop" if k == 0 else f"loop{k}"}" edges="{edges}" repeat="{config.laps}"/>')
    else:
        for k in range(m):  # one route per starting edge, to the end of the road
            lines.append(f'    <route id="{"main" if k == 0 else f"main{k}"}" edges="{" ".join(ids[k:])}"/>')
    n = traffic.vehicles
    speeds = rng.uniform(traffic.speed_min_kmh, traffic.speed_max_kmh, size=n) * MPS_PER_KMH
    edge_len = length / m
    prefix = "loop" if config.closed else "main"
    # spread along the road, away from the ego's start (s = 0 on e0); on an open road well ahead of it
    first, span = (60.0, length - 120.0) if config.closed else (0.45 * length, 0.5 * length)
    for i in range(n):
        s = first + span * (i + 0.5) / max(n, 1)
        edge = min(int(s // edge_len), m - 1)
        pos = min(s - edge * edge_len, edge_len - 1.0)
        lane = i % config.lanes
        route = prefix if edge == 0 else f"{prefix}{edge}"
        lines.append(
            f'    <vehicle id="bg{i}" type="car" route="{route}" depart="0" departLane="{lane}" '
            f'departPos="{pos:.2f}" departSpeed="{speeds[i]:.3f}" '
            f'speedFactor="{speeds[i] / (config.speed_limit_kmh * MPS_PER_KMH):.5f}"/>'
        )
    if not config.closed and n:
        mean = 0.5 * (traffic.speed_min_kmh + traffic.speed_max_kmh) / config.speed_limit_kmh
        # the inflow's speeds spread about the mean speed: a vType distribution (speedFactor mean, speedDev)
        lines.insert(3, f'    <vType id="inflow_car" length="4.6" width="1.8" minGap="2.5" accel="2.0" decel="4.5" '
                        f'sigma="0" maxSpeed="50" speedFactor="{mean:.3f}" speedDev="0.1" lcStrategic="-1"/>')
        lines.append(f'    <flow id="inflow" type="inflow_car" route="main" begin="0" end="36000" '
                     f'period="{120.0 / max(n, 1):.3f}" departLane="random" departSpeed="max"/>')
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def _zones_xml(config: NetworkConfig, road, left: float) -> str:
    half = config.lanes * config.lane_width_m / 2.0
    lines = [xml_header("additional", "additional_file.xsd")]
    for i, zone in enumerate(config.crosswind):
        poly = zone_polygon(road, zone, half, left)
        name = zone.name or f"zone{i}"
        lines.append(
            f'    <poly id={quoteattr("wind_" + name)} type="crosswind" color="0,120,255,90" fill="1" '
            f'layer="{POLYGON_LAYER}" shape="{_fmt_shape(poly)}">'
        )
        lines.append(f'        <param key="force_n" value="{zone.force_n:g}"/>')
        lines.append(f'        <param key="start_m" value="{zone.start_m:g}"/>')
        lines.append(f'        <param key="end_m" value="{zone.end_m:g}"/>')
        lines.append("    </poly>")
    lines += friction_polygons_xml(road, config.friction_zones, half, left)
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def friction_polygons_xml(road, zones, half_width_m: float, left_m: float) -> list[str]:
    """Friction zones as filled brown polygons of type ``friction`` with a ``friction`` parameter (sumo-gui)."""
    lines = []
    for i, zone in enumerate(zones):
        poly = zone_polygon(road, zone, half_width_m, left_m)
        name = zone.name or f"friction{i}"
        lines.append(f'    <poly id={quoteattr("friction_" + name)} type="friction" color="150,90,40,110" fill="1" '
                     f'layer="{POLYGON_LAYER}" shape="{_fmt_shape(poly)}">')
        lines.append(f'        <param key="friction" value="{zone.friction:g}"/>')
        lines.append(f'        <param key="start_m" value="{zone.start_m:g}"/>')
        lines.append(f'        <param key="end_m" value="{zone.end_m:g}"/>')
        lines.append("    </poly>")
    return lines


def _sumocfg_xml(names) -> str:
    net_name, routes_name, zones_name, _ = names
    return xml_header("configuration", "sumoConfiguration.xsd") + f"""
    <input>
        <net-file value="{net_name}"/>
        <route-files value="{routes_name}"/>
        <additional-files value="{zones_name}"/>
    </input>
    <time>
        <step-length value="0.01"/>
    </time>
    <processing>
        <collision.action value="warn"/>
        <collision.check-junctions value="true"/>
        <time-to-teleport value="-1"/>
    </processing>
    <report>
        <no-step-log value="true"/>
        <no-warnings value="true"/>
        <duration-log.disable value="true"/>
    </report>
</configuration>
"""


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


def read_network(folder: str | os.PathLike, expect: NetworkConfig | None = None,
                 rebuild_hint: str | None = None) -> NetworkFiles:
    """Open a built network folder; check it is complete, intact and (with ``expect``) not stale.

    Raises
    ------
    NetworkError
        Missing, unreadable or damaged files (their SHA-256 differs from the
        build's), or files built from another configuration.  ``rebuild_hint``
        (a ``dobdrive net build ...`` command) is named in the message.
    """
    folder = Path(folder)
    hint = (f"; rebuild it with: {rebuild_hint}" if rebuild_hint
            else f" (rebuild with: dobdrive net build --out {shlex.quote(str(folder))})")
    build_json = folder / "build.json"
    if not build_json.is_file():
        raise NetworkError(f"network: {build_json} is missing{hint}")
    try:
        report = json.loads(build_json.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise NetworkError(f"network: unreadable {build_json}: {exc}{hint}") from None
    if not isinstance(report, dict) or report.get("builder_version") != BUILDER_VERSION or report.get("road") not in ROADS:
        raise NetworkError(f"network: {folder} was built by another dobdrive version{hint}")
    if expect is not None and report.get("config_digest") != expect.digest():
        raise NetworkError(f"network: {folder} is stale (built from another configuration){hint}")
    names = file_names(report["road"])
    recorded = report.get("files") or {}
    for name in names:
        path = folder / name
        if not path.is_file():
            raise NetworkError(f"network: {path} is missing{hint}")
        try:
            actual = _file_digest(path)
        except OSError as exc:
            raise NetworkError(f"network: unreadable {path}: {exc.strerror}{hint}") from None
        if recorded.get(name) != actual:
            raise NetworkError(f"network: {path} is damaged (its content changed since the build){hint}")
    net, routes, zones, sumocfg = (folder / name for name in names)
    return NetworkFiles(folder, net, routes, zones, sumocfg, report)


def cache_dir() -> Path:
    """Where the runners keep built networks ($DOBDRIVE_CACHE, else $XDG_CACHE_HOME/dobdrive, else ~/.cache/dobdrive)."""
    explicit = os.environ.get("DOBDRIVE_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "dobdrive"


def _usable_cache() -> Path:
    """The cache folder, created if needed; :class:`NetworkError` naming DOBDRIVE_CACHE when it cannot be used."""
    folder = cache_dir()
    name = "DOBDRIVE_CACHE" if os.environ.get("DOBDRIVE_CACHE") else "the network cache (set DOBDRIVE_CACHE to move it)"
    if folder.exists() and not folder.is_dir():
        raise NetworkError(f"DOBDRIVE_CACHE: {name} {str(folder)!r} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle, probe = tempfile.mkstemp(prefix=".probe.", dir=folder)
        os.close(handle)
        os.unlink(probe)
    except OSError as exc:
        raise NetworkError(f"DOBDRIVE_CACHE: cannot write in {name} {str(folder)!r} ({exc.strerror or exc})") from None
    return folder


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
