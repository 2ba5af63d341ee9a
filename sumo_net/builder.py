"""Build the SUMO network of the pinned ellipse from Python (netconvert from the eclipse-sumo wheel).

Generated files (all reproducible from :class:`NetworkConfig`):

``ellipse.nod.xml``, ``ellipse.edg.xml``
    Plain XML input for netconvert: four nodes on the ellipse, four edges with
    shape points about ``shape_spacing_m`` apart.  The edge shape is the ellipse
    offset inwards by half a lane, so that the centre line of lane 0 (the right
    lane when driving counter-clockwise, the ego's lane) *is* the ellipse.
``ellipse.net.xml``
    netconvert output (``--offset.disable-normalization``, ``--precision 4``).
``ellipse.rou.xml``
    The looping route (``repeat``) and the background vehicles.
``crosswind.add.xml``
    Crosswind zones as filled polygons of type ``crosswind`` with a ``force_n``
    parameter (visible in sumo-gui).
``ellipse.sumocfg``
    Step length 0.01 s.
``build.json``
    What was built from what (config hash, SUMO version) and the measured
    distance between the ego lane's centre line and the analytic ellipse.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from agent.path import CrosswindZone, EllipsePath

BUILDER_VERSION = 5
EGO_ROUTE_ID = "loop"
EGO_LANE_INDEX = 0


class NetworkError(RuntimeError):
    """The network cannot be built or read (missing netconvert, stale or broken files)."""


@dataclass(frozen=True)
class TrafficConfig:
    """Background traffic on the loop (deterministic from ``seed``)."""

    vehicles: int = 20  # number of background vehicles
    speed_min_kmh: float = 60.0  # slowest desired speed [km/h]
    speed_max_kmh: float = 100.0  # fastest desired speed [km/h]
    seed: int = 7


@dataclass(frozen=True)
class NetworkConfig:
    """Everything the generated files depend on."""

    semi_axis_x_m: float = 500.0  # a [m]
    semi_axis_y_m: float = 300.0  # b [m]
    lanes: int = 2
    ego_lane: int = 0  # the lane whose centre line is the ellipse (0 = rightmost)
    lane_width_m: float = 3.5
    speed_limit_kmh: float = 110.0  # suitable for 90 km/h
    shape_spacing_m: float = 1.0  # distance between shape points [m]
    edges: int = 32  # edges around the loop (short edges keep moveToXY's lane matching cheap)
    crosswind: tuple[CrosswindZone, ...] = (CrosswindZone(400.0, 700.0, 500.0, "paper-zone"),)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    laps: int = 400  # route repetitions (enough for hours)

    def __post_init__(self) -> None:
        if self.lanes < 1:
            raise NetworkError(f"lanes: must be >= 1 (got {self.lanes})")
        if not 0 <= self.ego_lane < self.lanes:
            raise NetworkError(f"ego_lane: no lane {self.ego_lane} on a {self.lanes}-lane road (allowed: 0..{self.lanes - 1})")
        if self.edges < 2:
            raise NetworkError(f"edges: a closed loop needs >= 2 edges (got {self.edges})")

    def digest(self) -> str:
        """Hash of the configuration and the builder version."""
        data = asdict(self)
        data["builder_version"] = BUILDER_VERSION
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]

    @property
    def path(self) -> EllipsePath:
        """The analytic ellipse (the ego lane's centre line)."""
        return EllipsePath(self.semi_axis_x_m, self.semi_axis_y_m)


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
        """Largest distance between the ego lane's centre line and the ellipse [m]."""
        return float(self.report["ego_lane_max_error_m"])


def find_netconvert() -> str:
    """The netconvert binary of the eclipse-sumo wheel (or $SUMO_HOME)."""
    try:
        import sumolib

        binary = sumolib.checkBinary("netconvert")
    except Exception as exc:  # pragma: no cover - sumolib missing
        raise NetworkError(f"netconvert: cannot locate it ({exc}); install eclipse-sumo") from None
    if not (os.path.isfile(binary) and os.access(binary, os.X_OK)) and shutil.which(binary) is None:
        raise NetworkError("netconvert: not found (install the eclipse-sumo wheel: pip install eclipse-sumo)")
    return binary


def sumo_version() -> str:
    """Version of the installed SUMO wheel."""
    try:
        from importlib.metadata import version

        return version("eclipse-sumo")
    except Exception:  # pragma: no cover
        return "unknown"


def _ellipse_points(path: EllipsePath, s_from: float, s_to: float, spacing: float, inward_m: float) -> np.ndarray:
    n = max(2, int(math.ceil((s_to - s_from) / spacing)) + 1)
    s = np.linspace(s_from, s_to, n)
    x, y = path.point_at(s)
    heading = path.heading_at(s)
    # left normal (inwards for a counter-clockwise loop)
    return np.column_stack([x - np.sin(heading) * inward_m, y + np.cos(heading) * inward_m])


def _fmt_shape(points: np.ndarray) -> str:
    return " ".join(f"{x:.4f},{y:.4f}" for x, y in points)


def zone_polygon(path: EllipsePath, zone: CrosswindZone, half_width_m: float, inward_m: float) -> np.ndarray:
    """Road-covering polygon of a crosswind zone: between the road borders over [start, end)."""
    centre = _ellipse_points(path, zone.start_m, zone.end_m, 2.0, inward_m)
    s = np.linspace(zone.start_m, zone.end_m, len(centre))
    heading = path.heading_at(s)
    normal = np.column_stack([-np.sin(heading), np.cos(heading)])
    left = centre + normal * half_width_m
    right = centre - normal * half_width_m
    return np.vstack([right, left[::-1]])


def _write(path: Path, text: str) -> None:
    path.write_text(text, encoding="utf-8")


def build_network(out_dir: str | os.PathLike, config: NetworkConfig | None = None) -> NetworkFiles:
    """Write all files into ``out_dir`` (created; replaced atomically) and return their paths.

    Raises
    ------
    NetworkError
        netconvert missing or failing.
    """
    config = config or NetworkConfig()
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    netconvert = find_netconvert()
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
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
    path = config.path
    length = path.length_m
    inward = (config.lanes - 1) * config.lane_width_m / 2.0 - config.ego_lane * config.lane_width_m
    # the edge shape is the centre of the lane group; lane 0 (rightmost) lies half the group width outwards
    m = config.edges
    bounds = [length * k / m for k in range(m + 1)]
    ids = edge_ids(config)
    nodes = []
    edges = []
    for k in range(m):
        start, end = bounds[k], bounds[k + 1]
        points = _ellipse_points(path, start, end, config.shape_spacing_m, inward)
        nodes.append(f'    <node id="n{k}" x="{points[0][0]:.4f}" y="{points[0][1]:.4f}" type="priority"/>')
        edges.append(
            f'    <edge id="{ids[k]}" from="n{k}" to="n{(k + 1) % m}" numLanes="{config.lanes}" '
            f'speed="{config.speed_limit_kmh / 3.6:.4f}" width="{config.lane_width_m}" spreadType="center" '
            f'shape="{_fmt_shape(points)}"/>'
        )
    _write(folder / "ellipse.nod.xml", "<nodes>\n" + "\n".join(nodes) + "\n</nodes>\n")
    _write(folder / "ellipse.edg.xml", "<edges>\n" + "\n".join(edges) + "\n</edges>\n")
    command = [
        netconvert, "--node-files", "ellipse.nod.xml", "--edge-files", "ellipse.edg.xml",
        "--output-file", "ellipse.net.xml", "--offset.disable-normalization", "true", "--precision", "4",
        "--no-turnarounds", "true", "--geometry.remove", "false", "--junctions.corner-detail", "0",
        "--no-warnings", "true",
    ]
    done = subprocess.run(command, cwd=folder, capture_output=True, text=True)
    if done.returncode != 0:
        detail = (done.stderr or done.stdout).strip().splitlines()
        raise NetworkError(f"netconvert: failed ({detail[-1] if detail else done.returncode})")
    _write(folder / "ellipse.rou.xml", _routes_xml(config, length))
    _write(folder / "crosswind.add.xml", _zones_xml(config, inward))
    _write(folder / "ellipse.sumocfg", _sumocfg_xml())
    report = {
        "builder_version": BUILDER_VERSION,
        "config_digest": config.digest(),
        "sumo_version": sumo_version(),
        "loop_length_m": length,
        "ego_lane": config.ego_lane,
        "ego_lane_max_error_m": ego_lane_error_m(folder / "ellipse.net.xml", path, config.ego_lane),
        "zones": [asdict(z) for z in config.crosswind],
        "traffic": asdict(config.traffic),
    }
    _write(folder / "build.json", json.dumps(report, indent=2))


def edge_ids(config: NetworkConfig) -> list[str]:
    """Edge ids around the loop, in driving order."""
    return [f"e{k}" for k in range(config.edges)]


def _routes_xml(config: NetworkConfig, length: float) -> str:
    traffic = config.traffic
    rng = np.random.default_rng(traffic.seed)
    lines = [
        "<routes>",
        '    <vType id="ego" length="4.9" width="1.9" minGap="2.0" accel="2.6" decel="4.5" sigma="0" '
        'maxSpeed="50" color="1,0,0" guiShape="passenger/sedan"/>',
        '    <vType id="car" length="4.6" width="1.8" minGap="2.5" accel="2.0" decel="4.5" sigma="0" '
        'maxSpeed="50" speedDev="0" lcStrategic="-1"/>',
    ]
    ids = edge_ids(config)
    m = len(ids)
    for k in range(m):
        # one route per starting edge, each looping forever
        edges = " ".join(ids[(k + i) % m] for i in range(m))
        lines.append(f'    <route id="{EGO_ROUTE_ID if k == 0 else f"loop{k}"}" edges="{edges}" repeat="{config.laps}"/>')
    n = traffic.vehicles
    speeds = rng.uniform(traffic.speed_min_kmh, traffic.speed_max_kmh, size=n) / 3.6
    # spread over the loop, away from the ego's start (arc length 0 on e0)
    edge_len = length / m
    for i in range(n):
        s = 60.0 + (length - 120.0) * (i + 0.5) / max(n, 1)
        edge = min(int(s // edge_len), m - 1)
        pos = min(s - edge * edge_len, edge_len - 1.0)
        lane = i % config.lanes
        lines.append(
            f'    <vehicle id="bg{i}" type="car" route="{EGO_ROUTE_ID if edge == 0 else f"loop{edge}"}" depart="0" '
            f'departLane="{lane}" departPos="{pos:.2f}" departSpeed="{speeds[i]:.3f}" '
            f'speedFactor="{speeds[i] / (config.speed_limit_kmh / 3.6):.5f}"/>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def _zones_xml(config: NetworkConfig, inward: float) -> str:
    half = config.lanes * config.lane_width_m / 2.0
    lines = ["<additional>"]
    for i, zone in enumerate(config.crosswind):
        poly = zone_polygon(config.path, zone, half, inward)
        name = zone.name or f"zone{i}"
        lines.append(
            f'    <poly id={quoteattr("wind_" + name)} type="crosswind" color="0,120,255,90" fill="1" layer="1" '
            f'shape="{_fmt_shape(poly)}">'
        )
        lines.append(f'        <param key="force_n" value="{zone.force_n:g}"/>')
        lines.append(f'        <param key="start_m" value="{zone.start_m:g}"/>')
        lines.append(f'        <param key="end_m" value="{zone.end_m:g}"/>')
        lines.append("    </poly>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def _sumocfg_xml() -> str:
    return """<configuration>
    <input>
        <net-file value="ellipse.net.xml"/>
        <route-files value="ellipse.rou.xml"/>
        <additional-files value="crosswind.add.xml"/>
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
    import sumolib

    try:
        net = sumolib.net.readNet(str(net_file), withInternal=True)
    except Exception as exc:
        raise NetworkError(f"network: cannot read {net_file}: {exc}") from None
    shapes = {}
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            shapes[lane.getID()] = np.asarray(lane.getShape(), dtype=float)
    return shapes


def ego_lane_polyline(net_file: Path, lane_index: int = EGO_LANE_INDEX) -> np.ndarray:
    """The closed centre line of lane ``lane_index`` around the loop (edges and the internal lanes between them)."""
    shapes = lane_shapes(net_file)
    m = sum(1 for lid in shapes if not lid.startswith(":") and lid.endswith("_0"))
    if m == 0 or f"e0_{lane_index}" not in shapes:
        raise NetworkError(f"lane: the network {net_file} has no lane e0_{lane_index}")
    pieces = []
    for k in range(m):
        pieces.append(shapes[f"e{k}_{lane_index}"])
        internal = [lid for lid in shapes if lid.startswith(f":n{(k + 1) % m}_") and lid.endswith(f"_{lane_index}")]
        for lid in sorted(internal):
            pieces.append(shapes[lid])
    points = np.vstack(pieces)
    keep = np.r_[True, np.hypot(*np.diff(points, axis=0).T) > 1e-6]
    return points[keep]


def ego_lane_error_m(net_file: Path, path: EllipsePath, lane_index: int = EGO_LANE_INDEX) -> float:
    """Largest distance between the ego lane's centre line (vertices and segment midpoints) and the ellipse."""
    points = ego_lane_polyline(net_file, lane_index)
    mids = 0.5 * (points[1:] + points[:-1])
    probe = np.vstack([points, mids])
    return float(np.max(np.abs(distance_to_ellipse(probe, path))))


def distance_to_ellipse(points: np.ndarray, path: EllipsePath) -> np.ndarray:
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


def read_network(folder: str | os.PathLike, expect: NetworkConfig | None = None) -> NetworkFiles:
    """Open a built network folder; check it is complete and (with ``expect``) not stale.

    Raises
    ------
    NetworkError
        Missing or unreadable files, or files built from another configuration.
    """
    folder = Path(folder)
    files = {name: folder / name for name in ("ellipse.net.xml", "ellipse.rou.xml", "crosswind.add.xml",
                                               "ellipse.sumocfg", "build.json")}
    for path in files.values():
        if not path.is_file():
            raise NetworkError(f"network: {path} is missing (rebuild with: dobdrive net build --out {folder})")
    try:
        report = json.loads(files["build.json"].read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise NetworkError(f"network: unreadable {files['build.json']}: {exc}") from None
    if expect is not None and report.get("config_digest") != expect.digest():
        raise NetworkError(f"network: {folder} is stale (built from another configuration); rebuild it")
    try:
        head = files["ellipse.net.xml"].read_text(encoding="utf-8", errors="strict")[:2000]
    except (OSError, UnicodeDecodeError) as exc:
        raise NetworkError(f"network: unreadable {files['ellipse.net.xml']}: {exc}") from None
    if "<net" not in head:
        raise NetworkError(f"network: {files['ellipse.net.xml']} is not a SUMO network")
    return NetworkFiles(folder, files["ellipse.net.xml"], files["ellipse.rou.xml"], files["crosswind.add.xml"],
                        files["ellipse.sumocfg"], report)


def cache_dir() -> Path:
    """Where the runners keep built networks ($DOBDRIVE_CACHE, else $XDG_CACHE_HOME/dobdrive, else ~/.cache/dobdrive)."""
    explicit = os.environ.get("DOBDRIVE_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "dobdrive"


def cached_network(config: NetworkConfig | None = None) -> NetworkFiles:
    """The network for ``config`` from the cache, built first if missing or stale."""
    config = config or NetworkConfig()
    folder = cache_dir() / f"net-{config.digest()}"
    try:
        return read_network(folder, expect=config)
    except NetworkError:
        return build_network(folder, config)
