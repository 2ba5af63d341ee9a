"""The SUMO world of a scenario: which network, which route, which centre line, and the host on it.

Built-in roads (``ellipse``, ``straight``, ``double-lane-change``,
``clothoid-highway``) are built by :mod:`dobdrive.sumo_net.builder` into the cache (or
read from ``--net-dir``), and so is a plug-in road's network, from its sampled
centre line; a ``path.kind = "sumo"`` scenario drives your own network and route
(:mod:`dobdrive.sumo_net.imports`).
"""

from __future__ import annotations

import copy
import math
from functools import lru_cache
from pathlib import Path

from dobdrive.agent.engine import road_end_m
from dobdrive.agent.errors import ScenarioError
from dobdrive.agent.geometry import PolylineTrack
from dobdrive.agent.sumo_host import SumoHost
from dobdrive.scenarios.config import Scenario
from dobdrive.sumo_net.builder import NetworkConfig, TrafficConfig, cached_network, read_network
from dobdrive.sumo_net.routes import route_geometry
from dobdrive.sumo_net.sampled_road import sample_road

__all__ = ["network_config", "net_build_command", "sumo_host", "ROAD_DEFAULTS"]

# per built-in road: (speed limit [km/h], edges)
ROAD_DEFAULTS = {"ellipse": (110.0, 32), "straight": (130.0, 20), "double-lane-change": (100.0, 12),
                 "clothoid-highway": (120.0, 31)}
PLUGIN_ROAD_SPEED_LIMIT_KMH = 130.0  # a plug-in road's network: its speed limit
PLUGIN_ROAD_EDGE_M = 100.0  # ... and about this long an edge (at least 4 edges)


def network_config(scenario: Scenario, road=None) -> NetworkConfig:
    """The SUMO network a scenario on a built-in or plug-in road needs (road, lanes, zones, traffic).

    A plug-in road's network is built from its own centre line (``road``, made from the scenario's entry point
    when not given), sampled along its arc length (:func:`dobdrive.sumo_net.sampled_road.sample_road`).
    """
    if scenario.path_kind == "sumo":
        raise ScenarioError("net: a path.kind = 'sumo' scenario brings its own network (net_file)")
    geometry = None
    if scenario.path_kind in ROAD_DEFAULTS:
        limit, edges = ROAD_DEFAULTS[scenario.path_kind]
    else:  # an installed plug-in (validated by the scenario)
        if road is None:
            from dobdrive.agent.road_plugins import build_plugin_road

            road = build_plugin_road(scenario.path_kind, **dict(scenario.path_options))
        geometry = sample_road(road)
        limit, edges = PLUGIN_ROAD_SPEED_LIMIT_KMH, max(4, math.ceil(float(road.length_m) / PLUGIN_ROAD_EDGE_M))
    return NetworkConfig(
        road=scenario.path_kind,
        geometry=geometry,
        semi_axis_x_m=scenario.semi_axis_x_m,
        semi_axis_y_m=scenario.semi_axis_y_m,
        length_m=scenario.straight_length_m,
        crosswind=tuple(scenario.crosswind),
        friction_zones=tuple(scenario.friction_zones),
        lanes=int(scenario.lanes),
        ego_lane=int(scenario.ego_lane),
        speed_limit_kmh=limit,
        edges=edges,
        traffic=TrafficConfig(
            vehicles=int(scenario.traffic_vehicles),
            speed_min_kmh=scenario.traffic_speed_min_kmh,
            speed_max_kmh=scenario.traffic_speed_max_kmh,
            seed=int(scenario.traffic_seed),
        ),
    )


def net_build_command(scenario: Scenario, out: str) -> str:
    """The ``dobdrive net build`` command that builds the network this scenario expects into ``out``."""
    import shlex

    parts = ["dobdrive net build", f"--scenario {shlex.quote(scenario.source or scenario.name)}"]
    from dobdrive.scenarios.config import load_scenario

    try:
        shipped = load_scenario(scenario.source or scenario.name)
    except Exception:  # noqa: BLE001 - a scenario built in Python: no file to name
        shipped = None
    if shipped is None or shipped.traffic_vehicles != scenario.traffic_vehicles:
        parts.append(f"--vehicles {int(scenario.traffic_vehicles)}")
    parts.append(f"--out {shlex.quote(str(out))}")
    return " ".join(parts)


@lru_cache(maxsize=8)
def _lane_track_of(net_file: str, mtime_ns: int, size: int, edges: tuple, lane: int):
    geometry = route_geometry(net_file, edges, lane)
    return geometry, PolylineTrack(geometry.points, closed=geometry.closed)


def _lane_track(net_file, edges, lane: int):
    """The ego lane's centre line along ``edges`` (:func:`dobdrive.sumo_net.routes.route_geometry`) and the track measured
    against it, built once per network file in a process (``table2`` runs eight cases on one network); the track
    is a copy of its own (its projection hint is per run)."""
    stat = Path(net_file).stat()
    geometry, track = _lane_track_of(str(net_file), stat.st_mtime_ns, stat.st_size, tuple(edges), int(lane))
    return geometry, copy.copy(track)


def sumo_host(scenario: Scenario, road, net_dir=None, traffic_every: int = 0, gui: bool = False,
              progress=None, screenshot=None) -> tuple[SumoHost, dict]:
    """The SUMO host for a scenario and what its summary reports about the world."""
    params = scenario.params
    dt = scenario.sample_time_s
    if scenario.path_kind == "sumo":
        from dobdrive.sumo_net.imports import scenario_route, scenario_sumocfg

        route = scenario_route(scenario)
        config_file = scenario_sumocfg(scenario, route, progress=progress)
        track = route.road.track()
        origin = route.road.origin_m
        spans = route.geometry.spans
        closed = route.geometry.closed
        lane = route.geometry.lane_indices
        lane_ids = [lane_id for lane_id, _, _ in route.geometry.lanes]
        lane_check = True
        world = {"net_file": scenario.net_file, "route": list(route.geometry.edges)}
        folder = str(config_file.parent)
    else:
        config = network_config(scenario, road)
        if net_dir:
            files = read_network(net_dir, expect=config, rebuild_hint=net_build_command(scenario, str(net_dir)))
        else:
            files = cached_network(config, progress=progress)
        geometry, lane_track = _lane_track(files.net, files.edges, scenario.ego_lane)
        closed = geometry.closed
        spans = geometry.spans
        lane = scenario.ego_lane
        lane_ids = None
        config_file = files.config
        if scenario.path_kind == "double-lane-change":
            track, origin, lane_check = road.track(), 0.0, False  # measured against the reference, across lanes
        else:
            track = lane_track
            x0, y0 = (float(v[0]) for v in road.point_at([0.0]))
            origin = track.project(x0, y0)[0]
            lane_check = True
        world = {"lane_error_m": files.max_lane_error_m}
        folder = str(files.folder)
    # a generated network without background traffic holds the ego alone (and never teleports: time-to-teleport -1)
    traffic = scenario.path_kind == "sumo" or bool(scenario.traffic_vehicles)
    distance = scenario.duration_s * scenario.speed_mps
    laps = int(math.ceil(distance / track.length_m)) + 2 if closed else 1
    host = SumoHost(config_file, track, origin, spans, lane, params, scenario.speed_mps, dt, closed=closed,
                    longitudinal=scenario.longitudinal, zone_count=len(scenario.crosswind), lane_check=lane_check,
                    route_length_m=road_end_m(road), gui=gui,
                    sublane_resolution_m=scenario.sublane_resolution_m or None, laps=laps,
                    traffic_radius_m=10_000.0 if traffic_every else 0.0, net_folder=folder, screenshot=screenshot,
                    lane_ids=lane_ids, traffic=traffic)
    return host, world
