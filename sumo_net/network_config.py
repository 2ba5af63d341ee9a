"""What a road's SUMO network is built from: :class:`NetworkConfig` (the road, its lanes, zones and traffic) and
:class:`TrafficConfig`; its :meth:`NetworkConfig.digest` names the network in the cache.  A built-in road is
named (``ROADS``); any other road (a plug-in's) comes as its sampled centre line
(:class:`dobdrive.sumo_net.sampled_road.SampledRoad`).  :mod:`dobdrive.sumo_net.builder` builds it."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from dobdrive.agent.errors import NetworkError
from dobdrive.agent.road import (
    CrosswindZone,
    EllipseRoad,
    PolylineRoad,
    StraightRoad,
    check_zones_on_road,
    clothoid_highway_road,
)
from dobdrive.sumo_net.sampled_road import SampledRoad

__all__ = ["BUILDER_VERSION", "ROADS", "DLC_X_RANGE_M", "TrafficConfig", "NetworkConfig"]

BUILDER_VERSION = 7
ROADS = ("ellipse", "straight", "double-lane-change", "clothoid-highway")
DLC_X_RANGE_M = (-100.0, 500.0)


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
    geometry: SampledRoad | None = None  # a road no builder knows (a plug-in's): its sampled centre line

    def __post_init__(self) -> None:
        if self.geometry is None and self.road not in ROADS:
            raise NetworkError(f"road: unknown road {self.road!r} (allowed: {', '.join(ROADS)}, or any road's "
                               "sampled geometry)")
        if self.geometry is not None and self.road in ROADS:
            raise NetworkError(f"geometry: {self.road!r} is a built-in road (its network is built from its design)")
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
    def lane_group_left_m(self) -> float:
        """How far left of the ego lane's centre line the edge shape lies [m]: the edge shape is the centre of the
        lane group, lane 0 (rightmost) half the group width to its right."""
        return (self.lanes - 1) * self.lane_width_m / 2.0 - self.ego_lane * self.lane_width_m

    @property
    def closed(self) -> bool:
        return self.geometry.closed if self.geometry is not None else self.road == "ellipse"

    def digest(self) -> str:
        """Hash of the configuration and the builder version (a sampled road's geometry by its digest)."""
        data = asdict(self)
        if not data["friction_zones"]:
            del data["friction_zones"]  # networks built before friction zones existed stay valid
        del data["geometry"]  # (the built-in roads' networks stay valid)
        if self.geometry is not None:
            data["geometry_digest"] = self.geometry.digest
        data["builder_version"] = BUILDER_VERSION
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def lane_road(self):
        """The road whose centre line is the ego lane (for the double lane change: the straight lanes; for a sampled
        road: its samples as a polyline)."""
        if self.geometry is not None:
            return self.geometry.road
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
