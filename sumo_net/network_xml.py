"""The XML files of a built-in road's network, as text: netconvert's plain input (nodes, edges), the routes and
background vehicles, the zones as polygons, the ``.sumocfg``.  Each declares its SUMO schema so that
``sumo -X always`` accepts it.  :mod:`dobdrive.sumo_net.builder` writes them; :mod:`dobdrive.sumo_net.imports`
draws its zones with the same polygons."""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

import numpy as np

from dobdrive.agent.params import MPS_PER_KMH
from dobdrive.agent.road import CrosswindZone

__all__ = ["POLYGON_LAYER", "SUMOCFG_REPORT", "xml_header", "zone_polygon", "friction_polygons_xml", "nodes_xml",
           "edges_xml", "routes_xml", "zones_xml", "sumocfg_xml"]

POLYGON_LAYER = 4  # sumo-gui draws the road at layer 0-2; polygons from layer 3 up are visible above it
# how every .sumocfg dobdrive writes ends: SUMO quiet (no step log, no warnings, no duration log)
SUMOCFG_REPORT = """    <report>
        <no-step-log value="true"/>
        <no-warnings value="true"/>
        <duration-log.disable value="true"/>
    </report>
</configuration>
"""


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


def nodes_xml(road, bounds_m, left_m: float, closed: bool) -> str:
    """netconvert's nodes: one where each edge begins (and one at an open road's end), ``left_m`` [m] to the left
    of ``road`` at the arc lengths ``bounds_m`` (the edges' ends, ``len(bounds_m) - 1`` edges)."""
    m = len(bounds_m) - 1
    nodes = []
    for k in range(m if closed else m + 1):
        x, y = (float(v[0]) for v in road.point_at(np.array([bounds_m[k]])))
        heading = float(road.heading_at(np.array([bounds_m[k]]))[0])
        nx, ny = x - math.sin(heading) * left_m, y + math.cos(heading) * left_m
        kind = "priority" if (closed or 0 < k < m) else "dead_end"
        nodes.append(f'    <node id="n{k}" x="{nx:.4f}" y="{ny:.4f}" type="{kind}"/>')
    return xml_header("nodes", "nodes_file.xsd") + "\n" + "\n".join(nodes) + "\n</nodes>\n"


def edges_xml(config, road, bounds_m, ids, left_m: float) -> str:
    """netconvert's edges ``ids`` between the nodes of :func:`nodes_xml`, each shaped by points about
    ``config.shape_spacing_m`` apart along ``road``, offset ``left_m`` [m] to its left (the lane group's centre)."""
    m = len(ids)
    node_count = m if config.closed else m + 1
    edges = []
    for k in range(m):
        points = _offset_points(road, bounds_m[k], bounds_m[k + 1], config.shape_spacing_m, left_m)
        edges.append(
            f'    <edge id="{ids[k]}" from="n{k}" to="n{(k + 1) % node_count}" numLanes="{config.lanes}" '
            f'speed="{config.speed_limit_kmh * MPS_PER_KMH:.4f}" width="{config.lane_width_m}" spreadType="center" '
            f'shape="{_fmt_shape(points)}"/>'
        )
    return xml_header("edges", "edges_file.xsd") + "\n" + "\n".join(edges) + "\n</edges>\n"


def routes_xml(config, ids: list[str], length: float) -> str:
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


def zones_xml(config, road, left: float) -> str:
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


def sumocfg_xml(names) -> str:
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
""" + SUMOCFG_REPORT
