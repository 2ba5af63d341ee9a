"""Zones along a road: stretches of crosswind (:class:`CrosswindZone`) and of another friction coefficient
(:class:`FrictionZone`), their values by arc length (vectorised, and one scalar lookup per step), and the check
that they lie on the road.  Zones repeat every lap on a loop.  Re-exported by :mod:`dobdrive.agent.road`."""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dobdrive.agent.curvature_table import wrap_lap
from dobdrive.agent.errors import InputError

__all__ = [
    "CrosswindZone",
    "FrictionZone",
    "friction_along",
    "FrictionAlongRoad",
    "ZonesAlongRoad",
    "zones_along",
    "wind_force_along",
    "check_zones_on_road",
]


@dataclass(frozen=True)
class CrosswindZone:
    """A stretch of road where a constant lateral wind force acts (eq. 2, F_wind)."""

    start_m: float  # arc length where the zone starts [m]
    end_m: float  # arc length where it ends (exclusive) [m]
    force_n: float  # lateral force, positive pushing to the left of the path [N]
    name: str = ""

    def __post_init__(self) -> None:
        if not self.end_m > self.start_m:
            raise InputError(f"crosswind.end_m: must be > start_m ({self.start_m}) (got {self.end_m})")


@dataclass(frozen=True)
class FrictionZone:
    """A stretch of road with another friction coefficient (a wet or icy patch): a grip limit for the tyre plants."""

    start_m: float  # arc length where the zone starts [m]
    end_m: float  # where it ends (exclusive) [m]
    friction: float  # mu under the tyres there [-]
    name: str = ""

    def __post_init__(self) -> None:
        if not self.end_m > self.start_m:
            raise InputError(f"friction_zone.end_m: must be > start_m ({self.start_m}) (got {self.end_m})")


def friction_along(zones, arc_length_m, base_friction: float, lap_length_m: float | None) -> np.ndarray:
    """The friction coefficient at each arc length: a zone's where one lies, ``base_friction`` elsewhere (zones
    repeat every lap on a loop; where zones overlap the last one counts)."""
    s = np.asarray(arc_length_m, dtype=float)
    if lap_length_m is not None:
        s = np.mod(s, lap_length_m)
    mu = np.full_like(s, float(base_friction))
    for zone in zones:
        mu = np.where((s >= zone.start_m) & (s < zone.end_m), zone.friction, mu)
    return mu


class FrictionAlongRoad:
    """The friction coefficient by arc length, one scalar lookup per step (zones repeat every lap on a loop)."""

    def __init__(self, zones, road, base_friction: float) -> None:
        self.lap_m = float(road.length_m) if road.closed else None
        edges = sorted({0.0, *(z.start_m for z in zones), *(z.end_m for z in zones)})
        self._edges = edges
        self._mu = [float(v) for v in friction_along(zones, np.array(edges), base_friction, None)]
        self.base = float(base_friction)

    def __call__(self, arc_length_m: float) -> float:
        s = arc_length_m % self.lap_m if self.lap_m else arc_length_m
        i = bisect.bisect_right(self._edges, s) - 1
        return self._mu[i] if i >= 0 else self.base


def check_zones_on_road(zones, road) -> None:
    """Raise :class:`InputError` for a zone that lies outside the road (beyond a loop's length or an open road's end)."""
    length = float(road.length_m)
    for index, zone in enumerate(zones):
        if zone.start_m <= length and zone.end_m <= length:
            continue  # (the message is made only for a zone that needs it: a sweep checks thousands)
        where = "the loop length" if road.closed else "the end of the road"
        kind = "friction_zone" if isinstance(zone, FrictionZone) else "crosswind"
        label = f"{kind}[{index}] ({zone.name})" if zone.name else f"{kind}[{index}]"
        for key in ("start_m", "end_m"):
            value = getattr(zone, key)
            if value > length:
                raise InputError(f"{label}.{key}: {value:g} m lies beyond {where} ({length:.1f} m); "
                                 f"allowed: 0 <= start_m < end_m <= {length:.1f} m")


def wind_force_along(zones, arc_length_m: np.ndarray, lap_length_m: float | None) -> np.ndarray:
    """Total crosswind force [N] at each arc length; zones repeat every lap on a loop."""
    s = np.asarray(arc_length_m, dtype=float)
    if lap_length_m is not None:
        s = np.mod(s, lap_length_m)
    force = np.zeros_like(s)
    for zone in zones:
        force += np.where((s >= zone.start_m) & (s < zone.end_m), zone.force_n, 0.0)
    return force


def _force_at(zones, arc_length_m: float) -> float:
    """:func:`wind_force_along` at one arc length [m] within the lap, in floats: the same sum, zone by zone [N]."""
    force = 0.0
    for zone in zones:
        force += zone.force_n if zone.start_m <= arc_length_m < zone.end_m else 0.0
    return float(force)


def zones_along(zones, road) -> "ZonesAlongRoad":
    """The :class:`ZonesAlongRoad` of these zones on this road, shared between runs when both are hashable (the
    frozen built-in roads and zones: a sweep builds thousands of runs on one road); never mutated after it is
    built."""
    zones = tuple(zones)
    try:
        return _shared_zones(zones, road)
    except TypeError:  # a user's road that cannot be hashed
        return ZonesAlongRoad(zones, road)


@lru_cache(maxsize=64)
def _shared_zones(zones: tuple, road) -> "ZonesAlongRoad":
    return ZonesAlongRoad(zones, road)


class ZonesAlongRoad:
    """Crosswind by arc length, one scalar lookup per step (zones repeat every lap on a loop)."""

    def __init__(self, zones, road) -> None:
        self.lap_m = float(road.length_m) if road.closed else None
        edges = sorted({0.0, *(z.start_m for z in zones), *(z.end_m for z in zones)})
        self._edges = edges
        self._force = [_force_at(zones, s) for s in edges]
        self.active = bool(zones)

    def force_at(self, arc_length_m: float) -> float:
        """Crosswind force [N] at arc length s."""
        if not self.active:
            return 0.0
        s = arc_length_m % self.lap_m if self.lap_m else arc_length_m
        i = bisect.bisect_right(self._edges, s) - 1
        return self._force[i] if i >= 0 else 0.0

    def segments(self, arc_length_m: np.ndarray, wrapped: bool = False) -> np.ndarray:
        """Index of the zone segment at each arc length (-1 before the first edge): :meth:`force_at` vectorised.

        ``wrapped``: the arc lengths are already taken modulo the lap (:func:`wrap_lap`).
        """
        s = np.asarray(arc_length_m, dtype=float)
        if self.lap_m and not wrapped:
            s = wrap_lap(s, self.lap_m)
        edges = self._edges
        if len(edges) <= 9 and edges[0] == 0.0 and s.size and s.min() >= 0.0:
            # bisect_right - 1 = the number of edges after the first one that are <= s (few edges: compare)
            index = np.zeros(s.shape, dtype=np.int64)
            for edge in edges[1:]:
                index += s >= edge
            return index
        return np.searchsorted(np.asarray(edges), s, side="right") - 1

    @property
    def edges(self) -> tuple[float, ...]:
        return tuple(self._edges)

    @property
    def forces(self) -> tuple[float, ...]:
        return tuple(self._force)
