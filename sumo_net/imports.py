"""Your own SUMO network: a route on it as the road, its traffic, and OpenDRIVE import.

:func:`scenario_route` reads a ``path.kind = "sumo"`` scenario's route once
(every edge checked, the ego lane's centre line through the junctions'
internal lanes) and gives the one road every host drives: a
:class:`dobdrive.agent.road.PolylineRoad` whose s = 0 is ``start_m`` along the route.

:func:`scenario_sumocfg` writes what SUMO needs beside the user's network into
the cache (a folder named by the content of everything that goes in): the ego's
vType, the crosswind zones as polygons along the route, the scenario's own
route files or trips from SUMO's ``randomTrips.py`` (seeded), and a
``.sumocfg`` that names them.  The network itself is read where it is.

:func:`import_opendrive` converts an OpenDRIVE file with netconvert.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from xml.sax.saxutils import quoteattr

from dobdrive.agent.errors import NetworkError
from dobdrive.agent.geometry import LANE_TOLERANCE_M, LaneSurface
from dobdrive.agent.road import CrosswindZone, PolylineRoad
from dobdrive.sumo_net.builder import find_netconvert
from dobdrive.sumo_net.network_config import BUILDER_VERSION
from dobdrive.sumo_net.network_files import _usable_cache, cache_dir
from dobdrive.sumo_net.network_files import file_digest as _file_digest
from dobdrive.sumo_net.network_xml import (
    POLYGON_LAYER,
    SUMOCFG_REPORT,
    _fmt_shape,
    friction_polygons_xml,
    xml_header,
    zone_polygon,
)
from dobdrive.sumo_net.routes import (
    EGO_WIDTH_M,
    RouteGeometry,
    describe_network,
    lane_outlines,
    read_net,
    route_edges_from_file,
    route_geometry,
    with_network_listing,
)

__all__ = ["ScenarioRoute", "scenario_route", "scenario_sumocfg", "import_opendrive", "random_trips_script"]

LANE_WIDTH_M = 3.2  # half the zone polygon's width beyond the lane centre, each side [m]
EGO_VTYPE = ('    <vType id="ego" length="4.9" width="1.9" minGap="2.0" accel="2.6" decel="4.5" sigma="0" '
             'maxSpeed="70" color="1,0,0" guiShape="passenger/sedan"/>')


@dataclass(frozen=True)
class ScenarioRoute:
    """A scenario's route: its lane geometry on the network and the road the runs drive."""

    geometry: RouteGeometry
    road: PolylineRoad
    net_file: str = ""

    @cached_property
    def surface(self) -> LaneSurface:
        """The network's lanes as the area the ego's front bumper must stay on (as SUMO judges it)."""
        return LaneSurface(lane_outlines(self.net_file), EGO_WIDTH_M)


def _edges_of(scenario) -> tuple[str, ...]:
    """The route's edges: the scenario's list, or the edges of a route id from a route file."""
    route = tuple(scenario.route)
    net = read_net(scenario.net_file)
    if len(route) == 1 and not net.hasEdge(route[0]):
        files = [scenario.route_file] if scenario.route_file else list(scenario.route_files)
        if not files:
            raise with_network_listing(NetworkError(f"route: {route[0]!r} is no edge of {Path(scenario.net_file).name}, "
                                                    "and no route file defines it (give route_file, or edge ids)"),
                                       scenario.net_file)
        for name in files:
            try:
                return route_edges_from_file(name, route[0])
            except NetworkError:
                continue
        raise with_network_listing(NetworkError(f"route: no edge and no route {route[0]!r} in "
                                                f"{', '.join(Path(f).name for f in files)}"), scenario.net_file)
    return route


@lru_cache(maxsize=16)
def _route(net_file: str, mtime_ns: int, edges: tuple[str, ...], lane: int, start_m: float, name: str,
           tolerance_m: float) -> ScenarioRoute:
    geometry = route_geometry(net_file, edges, lane)
    length = geometry.length_m
    if not geometry.closed and start_m >= length - 20.0:
        raise NetworkError(f"start_m: {start_m:g} m leaves less than 20 m of the route ({length:.1f} m long)")
    road = PolylineRoad(geometry.points, geometry.closed, name=name, origin_m=start_m % length if geometry.closed
                        else start_m, tolerance_m=tolerance_m, lanes=geometry.lanes)
    return ScenarioRoute(geometry, road, net_file)


def scenario_route(scenario) -> ScenarioRoute:
    """The route of a ``path.kind = "sumo"`` scenario (read once per network, route, lane and start)."""
    path = Path(scenario.net_file)
    read_net(path)  # one clear line for a missing or foreign file
    edges = _edges_of(scenario)
    name = f"{path.name.removesuffix('.net.xml')}:{edges[0]}..{edges[-1]}"
    return _route(str(path.resolve()), path.stat().st_mtime_ns, edges, int(scenario.route_lane),
                  float(scenario.start_m), name, float(getattr(scenario, "lane_tolerance_m", LANE_TOLERANCE_M)))


def random_trips_script() -> str:
    """SUMO's ``randomTrips.py`` (shipped with the eclipse-sumo package)."""
    try:
        import sumo
    except ImportError:  # pragma: no cover - eclipse-sumo is a dependency
        raise NetworkError("random_trips_period_s: randomTrips.py needs the eclipse-sumo package") from None
    script = Path(sumo.__file__).parent / "tools" / "randomTrips.py"
    if not script.is_file():
        raise NetworkError(f"random_trips_period_s: no randomTrips.py at {script}")
    return str(script)


def _zones_xml(road, zones, friction_zones=()) -> str:
    lines = [xml_header("additional", "additional_file.xsd")]
    for i, zone in enumerate(zones):
        polygon = zone_polygon(road, zone, LANE_WIDTH_M, 0.0)
        name = zone.name or f"zone{i}"
        lines.append(f'    <poly id={quoteattr("wind_" + name)} type="crosswind" color="0,120,255,90" fill="1" '
                     f'layer="{POLYGON_LAYER}" shape="{_fmt_shape(polygon)}">')
        for key, value in (("force_n", zone.force_n), ("start_m", zone.start_m), ("end_m", zone.end_m)):
            lines.append(f'        <param key="{key}" value="{value:g}"/>')
        lines.append("    </poly>")
    lines += friction_polygons_xml(road, friction_zones, LANE_WIDTH_M, 0.0)
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def _sumocfg_xml(net_file: str, route_files: list[str], additional: str) -> str:
    return xml_header("configuration", "sumoConfiguration.xsd") + f"""
    <input>
        <net-file value={quoteattr(net_file)}/>
        <route-files value={quoteattr(",".join(route_files))}/>
        <additional-files value={quoteattr(additional)}/>
    </input>
    <processing>
        <collision.action value="warn"/>
        <time-to-teleport value="-1"/>
        <ignore-route-errors value="true"/>
    </processing>
""" + SUMOCFG_REPORT


def scenario_sumocfg(scenario, route: ScenarioRoute, progress=None) -> Path:
    """The ``.sumocfg`` for a ``path.kind = "sumo"`` scenario on the SUMO host (built into the cache once)."""
    net_file = Path(scenario.net_file).resolve()
    route_files = [Path(f).resolve() for f in scenario.route_files]
    for path in route_files:
        if not path.is_file():
            raise NetworkError(f"route_files: no file {str(path)!r}")
    zones = tuple(CrosswindZone(z.start_m, z.end_m, z.force_n, z.name) for z in scenario.crosswind)
    period = float(scenario.random_trips_period_s)
    end_s = scenario.duration_s + 120.0
    key = {
        "version": BUILDER_VERSION, "net": _file_digest(net_file), "routes": [_file_digest(p) for p in route_files],
        "edges": list(route.geometry.edges), "lane": route.geometry.lane_index, "origin_m": route.road.origin_m,
        "zones": [(z.start_m, z.end_m, z.force_n, z.name) for z in zones],
        "friction_zones": [(z.start_m, z.end_m, z.friction, z.name) for z in scenario.friction_zones],
        "random_trips": [period, int(scenario.traffic_seed), end_s] if period > 0 else None,
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    config = cache_dir() / f"route-{digest}" / "run.sumocfg"
    if config.is_file():  # made before: used where it is, also from a cache that cannot be written
        return config
    folder = _usable_cache() / f"route-{digest}"
    if progress:
        progress(f"preparing SUMO files for {net_file.name} into {folder} ...")
    staging = Path(tempfile.mkdtemp(prefix=".route-", dir=folder.parent))
    try:
        (staging / "ego.rou.xml").write_text(f"{xml_header('routes', 'routes_file.xsd')}\n{EGO_VTYPE}\n</routes>\n",
                                             encoding="utf-8")
        (staging / "crosswind.add.xml").write_text(_zones_xml(route.road, zones, scenario.friction_zones),
                                                   encoding="utf-8")
        names = ["ego.rou.xml", *[str(p) for p in route_files]]
        if period > 0:
            _random_trips(net_file, staging / "trips.rou.xml", period, int(scenario.traffic_seed), end_s)
            names.append("trips.rou.xml")
        (staging / "run.sumocfg").write_text(_sumocfg_xml(str(net_file), names, "crosswind.add.xml"), encoding="utf-8")
        (staging / "key.json").write_text(json.dumps(key, indent=1), encoding="utf-8")
        try:
            os.replace(staging, folder)
        except OSError:  # another process made it first
            shutil.rmtree(staging, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return config


def _random_trips(net_file: Path, out: Path, period_s: float, seed: int, end_s: float) -> None:
    """Trips for the background traffic from SUMO's randomTrips.py, seeded (validated with duarouter)."""
    command = [sys.executable, random_trips_script(), "-n", str(net_file), "-o", str(out), "--period", f"{period_s:g}",
               "--seed", str(seed), "--begin", "1", "--end", f"{end_s:g}", "--validate", "--trip-attributes",
               'departLane="best" departSpeed="max"']
    done = subprocess.run(command, capture_output=True, text=True, cwd=out.parent)
    if done.returncode != 0 or not out.is_file():
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise NetworkError(f"random_trips_period_s: randomTrips.py failed on {net_file.name} ({tail[0]})")


def _sumo_environment() -> dict:
    """The environment for SUMO's tools: SUMO_HOME set to the eclipse-sumo wheel when it is not set (so netconvert
    validates its input and finds its type maps, and warns only about the file)."""
    env = dict(os.environ)
    if not env.get("SUMO_HOME"):
        try:
            import sumo

            env["SUMO_HOME"] = str(sumo.SUMO_HOME)
        except (ImportError, AttributeError):  # pragma: no cover - eclipse-sumo is a dependency
            pass
    return env


def _remove_empty(folders) -> None:
    """Remove the folders an import created (innermost first), if they are still empty."""
    for path in folders:
        try:
            path.rmdir()
        except OSError:
            pass


def _check_opendrive(source: Path) -> None:
    """:class:`NetworkError` unless ``source`` is a file that holds an ``<OpenDRIVE>`` element near its start."""
    if not source.is_file():
        raise NetworkError(f"file: no file {str(source)!r}")
    with open(source, "rb") as handle:
        head = handle.read(4096)
    if b"<OpenDRIVE" not in head:
        raise NetworkError(f"file: {str(source)!r} is not an OpenDRIVE file (no <OpenDRIVE> element)")


def _temporary_net_file(folder: Path) -> tuple[str, list[Path]]:
    """A new temporary ``.net.xml`` in ``folder`` (created with its parents) and the folders this made (innermost
    first), removed again when the folder cannot be written."""
    if folder.exists() and not folder.is_dir():
        raise NetworkError(f"out: {str(folder)!r} is a file, not a folder")
    created = [p for p in (folder, *folder.parents) if not p.exists()]  # removed again if the import fails
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=".import.", suffix=".net.xml", dir=folder)
    except OSError as exc:
        _remove_empty(created)
        raise NetworkError(f"out: cannot write in {str(folder)!r} ({exc.strerror or exc})") from None
    os.close(handle)
    return temporary, created


def _convert_opendrive(source: Path, temporary: str, target: Path) -> subprocess.CompletedProcess:
    """netconvert ``source`` into ``temporary``, then move it to ``target`` with a written file's usual mode."""
    done = subprocess.run([find_netconvert(), "--opendrive-files", str(source), "-o", temporary,
                           "--precision", "4", "--offset.disable-normalization", "true",
                           "--opendrive.curve-resolution", "1.0"],
                          capture_output=True, text=True, env=_sumo_environment())
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise NetworkError(f"file: netconvert could not convert {source.name} ({tail[0]})")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(temporary, 0o666 & ~umask)  # the usual mode of a written file, not mkstemp's 0600
    os.replace(temporary, target)
    return done


def import_opendrive(xodr, out) -> dict:
    """Convert an OpenDRIVE file into a SUMO network in folder ``out`` (netconvert ``--opendrive-files``)."""
    source = Path(xodr)
    _check_opendrive(source)
    folder = Path(out)
    temporary, created = _temporary_net_file(folder)
    target = folder / (source.name.removesuffix(".xodr") + ".net.xml")
    try:
        done = _convert_opendrive(source, temporary, target)
    except BaseException:  # a failed or interrupted import leaves no folder it made
        if os.path.exists(temporary):
            os.unlink(temporary)
        _remove_empty(created)
        raise
    net = read_net(target)
    edges = [e for e in net.getEdges() if e.getFunction() != "internal"]
    warnings = [line.strip() for line in (done.stderr or "").splitlines() if line.strip().startswith("Warning")]
    return {"net_file": str(target), "edges": len(edges), "lanes": sum(len(e.getLanes()) for e in edges),
            "edge_ids": [e.getID() for e in edges], "netconvert_warnings": warnings,
            "network": describe_network(target)}
