"""Roads: the path the ego follows, the crosswind zones along it.

Every road offers the same small protocol (:class:`Road`), used by the
measurement, by the controllers' preview (``context.road``), by the linear
plant's curvature input and by the recordings:

``name``, ``length_m``, ``closed``
    What it is; a closed road wraps its arc length at ``length_m``.
``curvature_at(s)``
    Curvature [1/m] at arc length s [m] (positive: turning left).  A float gives
    a float (a fast table lookup for analytic roads, interpolation error below
    1e-9 relative); an array gives the exact values.  On a polyline road this is
    the curvature a controller previews (a kink's turn spread over a window).
``step_curvature(s0, s1)`` (optional)
    The curvature a plant holds over a step from s0 to s1 [1/m], exact for a
    road with kinks (their turn over the step); a road without it is read with
    ``curvature_at(s0)``.
``point_at(s)``, ``heading_at(s)``
    Vectorised position [m] and tangent heading [rad, mathematical].
``track()``
    The road as a :class:`dobdrive.agent.geometry.PolylineTrack` (projection and poses per step).

Shipped: :class:`EllipseRoad` (the paper's pinned ellipse), :class:`StraightRoad`,
:class:`PolylineRoad` (a SUMO route's lane centre line, any sampled curve) and
:class:`LeadInRoad` (a road preceded by a constant-curvature arc, the warm-up of
a steady-state start).  Nothing here reads files; everything is vectorised over
arc length at set-up.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from dobdrive.agent.errors import InputError
from dobdrive.agent.geometry import LANE_TOLERANCE_M, PolylineTrack

__all__ = [
    "Road",
    "EllipseRoad",
    "StraightRoad",
    "PolylineRoad",
    "LeadInRoad",
    "lane_at",
    "CrosswindZone",
    "FrictionZone",
    "friction_along",
    "FrictionAlongRoad",
    "ZonesAlongRoad",
    "wind_force_along",
    "check_zones_on_road",
    "double_lane_change_offset_m",
    "double_lane_change_road",
    "clothoid_highway_road",
    "DLC_CENTRING_M",
]

# Gauss-Legendre rules for the ellipse's arc-length integral (numpy only, no scipy.special)
_GL10_NODES, _GL10_WEIGHTS = np.polynomial.legendre.leggauss(10)
_GL3_NODES, _GL3_WEIGHTS = np.polynomial.legendre.leggauss(3)
_ANGLE_GRID = 65536  # intervals of the tabulated s(t) per lap


@lru_cache(maxsize=8)
def _ellipse_arc_table(a: float, b: float) -> tuple[float, np.ndarray]:
    """Arc length of the ellipse at t = j h, 10-point Gauss-Legendre per interval (cumulative)."""
    h = 2.0 * np.pi / _ANGLE_GRID
    lo = np.arange(_ANGLE_GRID) * h
    nodes = lo[:, None] + 0.5 * h * (_GL10_NODES + 1.0)
    speed = np.sqrt((a * np.sin(nodes)) ** 2 + (b * np.cos(nodes)) ** 2)
    return h, np.concatenate([[0.0], np.cumsum(0.5 * h * (speed @ _GL10_WEIGHTS))])


_TABLE_SPACING_M = 0.01  # scalar curvature lookups on analytic roads


@runtime_checkable
class Road(Protocol):
    """What a road offers (see the module docstring)."""

    name: str
    length_m: float
    closed: bool

    def curvature_at(self, arc_length_m):  # pragma: no cover - protocol
        ...

    def point_at(self, arc_length_m):  # pragma: no cover - protocol
        ...

    def heading_at(self, arc_length_m):  # pragma: no cover - protocol
        ...

    def track(self) -> PolylineTrack:  # pragma: no cover - protocol
        ...


def wrap_lap(arc_length_m: np.ndarray, lap_m: float) -> np.ndarray:
    """``np.mod(s, lap_m)`` bit for bit, cheaper for arc lengths within the first two laps.

    For lap <= s < 2 lap the difference s - lap is exact (Sterbenz), which is
    what fmod returns; anything else goes through ``np.mod``.
    """
    s = np.asarray(arc_length_m, dtype=float)
    if s.size and s.min() >= 0.0 and s.max() < 2.0 * lap_m:
        return s - lap_m * (s >= lap_m)
    return np.mod(s, lap_m)


class _CurvatureTable:
    """Curvature on a dense grid, looked up with floats only (linear interpolation)."""

    __slots__ = ("closed", "length_m", "_values", "_inverse_spacing", "_last", "_array")

    def __init__(self, road, spacing_m: float) -> None:
        self.closed = bool(road.closed)
        self.length_m = float(road.length_m)
        s = np.arange(0.0, self.length_m + 2 * spacing_m, spacing_m)
        self._array = np.asarray(road.curvature_at(s), dtype=float)
        self._values = self._array.tolist()
        self._inverse_spacing = 1.0 / spacing_m
        self._last = len(self._values) - 2

    def at_array(self, arc_length_m: np.ndarray, wrapped: bool = False) -> np.ndarray:
        """:meth:`at` for an array, with the same arithmetic (so the batched sweep reads the same values).

        ``wrapped``: the arc lengths are already taken modulo the loop length (:func:`wrap_lap`).
        """
        s = np.asarray(arc_length_m, dtype=float)
        x = wrap_lap(s, self.length_m) if self.closed and not wrapped else s
        pos = x * self._inverse_spacing
        j = pos.astype(np.int64)  # int() of the scalar lookup: truncation
        values = self._array
        if j.size and j.min() >= 0 and x.min() >= 0.0 and j.max() <= self._last:
            frac = pos - j
            low = np.take(values, j)
            j += 1
            high = np.take(values, j)
            high *= frac
            np.subtract(1.0, frac, out=frac)
            low *= frac
            low += high
            return low  # values[j] * (1 - frac) + values[j + 1] * frac, as in at()
        j_clip = np.clip(j, 0, self._last)
        frac = pos - j_clip
        out = values[j_clip] * (1.0 - frac) + values[j_clip + 1] * frac
        out = np.where((j < 0) | (pos < 0.0), values[0], out)
        return np.where(j > self._last, values[-1], out)

    def at(self, arc_length_m: float) -> float:
        x = arc_length_m % self.length_m if self.closed else arc_length_m
        pos = x * self._inverse_spacing
        j = int(pos)
        if j < 0 or pos < 0.0:
            return self._values[0]
        if j > self._last:
            return self._values[-1]
        frac = pos - j
        values = self._values
        return values[j] * (1.0 - frac) + values[j + 1] * frac


@lru_cache(maxsize=8)
def _shared_table(road) -> _CurvatureTable:
    """One curvature table per analytic road (roads are frozen and compare by value)."""
    return _CurvatureTable(road, _TABLE_SPACING_M)


@lru_cache(maxsize=8)
def _sampled_track(road, spacing_m: float = 0.5) -> PolylineTrack:
    """An analytic road sampled every ~``spacing_m`` as a polyline."""
    n = max(8, int(math.ceil(road.length_m / spacing_m)))
    s = np.linspace(0.0, road.length_m, n + (0 if road.closed else 1), endpoint=not road.closed)
    x, y = road.point_at(s)
    return PolylineTrack(np.column_stack([x, y]), closed=road.closed)


class _AnalyticRoad:
    """Shared parts of the analytic roads: the scalar curvature table and the sampled track."""

    def curvature_at(self, arc_length_m):
        """Curvature [1/m]: a float gives a float (table lookup), an array the exact values."""
        if isinstance(arc_length_m, float):
            table = self.__dict__.get("_scalar_table")
            if table is None:  # frozen dataclass: cache the shared table on the instance once
                table = _shared_table(self)
                object.__setattr__(self, "_scalar_table", table)
            return table.at(arc_length_m)
        return self.curvature_along(np.asarray(arc_length_m, dtype=float))

    def float_curvature(self):
        """The function ``curvature_at`` calls for a float arc length [m] -> [1/m] (the table's own lookup, or
        ``curvature_at`` itself where a road answers floats another way): for callers that look up every step."""
        if type(self).curvature_at is _AnalyticRoad.curvature_at:
            return _shared_table(self).at
        return self.curvature_at

    def curvature_table(self) -> _CurvatureTable:
        """The table behind scalar ``curvature_at`` lookups (the batched sweep reads it vectorised)."""
        return _shared_table(self)

    def track(self) -> PolylineTrack:
        """The road sampled every ~0.5 m as a polyline (projection of a global pose)."""
        return _sampled_track(self)


@dataclass(frozen=True, eq=True)
class EllipseRoad(_AnalyticRoad):
    """Ellipse centred at the origin, driven counter-clockwise from (a, 0) heading north.

    Arc length ``s`` [m] is measured from the start point; the curvature is the
    exact ellipse curvature kappa = a b / (a^2 sin^2 t + b^2 cos^2 t)^(3/2) at the
    parameter angle t with s(t) = s (docs/paper-notes.md section 6).
    """

    semi_axis_x_m: float = 500.0  # a [m]
    semi_axis_y_m: float = 300.0  # b [m]
    name: str = "ellipse"
    closed = True

    def __post_init__(self) -> None:
        if not (self.semi_axis_x_m > 0 and self.semi_axis_y_m > 0):
            raise InputError("path: semi-axes must be > 0 m")

    def _speed(self, t):
        """|dp/dt| at parameter angle t."""
        a, b = self.semi_axis_x_m, self.semi_axis_y_m
        return np.sqrt((a * np.sin(t)) ** 2 + (b * np.cos(t)) ** 2)

    @property
    def _cumulative(self) -> tuple[float, np.ndarray]:
        """(grid step h, arc length at t = j h for j = 0..M), shared by every ellipse with these axes."""
        return _ellipse_arc_table(self.semi_axis_x_m, self.semi_axis_y_m)

    def _arc_length_of_angle(self, angle_rad) -> np.ndarray:
        """s(t): the tabulated arc length at the grid node below t plus a 3-point Gauss-Legendre remainder."""
        t = np.asarray(angle_rad, dtype=float)
        h, cumulative = self._cumulative
        lap = cumulative[-1]
        laps = np.floor(t / (2.0 * np.pi))
        rest = t - laps * 2.0 * np.pi
        j = np.minimum((rest / h).astype(int), _ANGLE_GRID - 1)
        t0 = j * h
        width = rest - t0
        nodes = t0[..., None] + 0.5 * width[..., None] * (_GL3_NODES + 1.0)
        return laps * lap + cumulative[j] + 0.5 * width * (self._speed(nodes) @ _GL3_WEIGHTS)

    @property
    def length_m(self) -> float:
        """Perimeter [m]."""
        return float(self._cumulative[1][-1])

    def angle_at(self, arc_length_m) -> np.ndarray:
        """Parameter angle t [rad] for arc length s [m] (wrapped onto one lap)."""
        s = np.mod(np.asarray(arc_length_m, dtype=float), self.length_m)
        h, cumulative = self._cumulative
        t = np.interp(s, cumulative, np.arange(_ANGLE_GRID + 1) * h)
        # one Newton step on s(t) - s = 0: the interpolated start is within ~1e-6 rad
        return t - (self._arc_length_of_angle(t) - s) / self._speed(t)

    def curvature_along(self, arc_length_m: np.ndarray) -> np.ndarray:
        t = self.angle_at(arc_length_m)
        a, b = self.semi_axis_x_m, self.semi_axis_y_m
        return a * b / self._speed(t) ** 3

    def point_at(self, arc_length_m) -> tuple[np.ndarray, np.ndarray]:
        """Position (x, y) [m] on the path."""
        t = self.angle_at(arc_length_m)
        return self.semi_axis_x_m * np.cos(t), self.semi_axis_y_m * np.sin(t)

    def heading_at(self, arc_length_m) -> np.ndarray:
        """Tangent heading [rad], mathematical convention (0 = +x, counter-clockwise)."""
        t = self.angle_at(arc_length_m)
        return np.arctan2(self.semi_axis_y_m * np.cos(t), -self.semi_axis_x_m * np.sin(t))

    def frame_along(self, arc_length_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x [m], y [m], heading [rad]) at arc lengths s: :meth:`point_at` and :meth:`heading_at` in one go."""
        t = self.angle_at(arc_length_m)
        a, b = self.semi_axis_x_m, self.semi_axis_y_m
        cos_t, sin_t = np.cos(t), np.sin(t)
        return a * cos_t, b * sin_t, np.arctan2(b * cos_t, -a * sin_t)


@dataclass(frozen=True, eq=True)
class StraightRoad(_AnalyticRoad):
    """Straight road from the origin along +y (heading north); curvature zero."""

    length_m: float = 10_000.0
    name: str = "straight"
    closed = False

    def curvature_at(self, arc_length_m):
        """Zero everywhere [1/m]."""
        if isinstance(arc_length_m, float):
            return 0.0
        return np.zeros_like(np.asarray(arc_length_m, dtype=float))

    curvature_along = curvature_at

    def point_at(self, arc_length_m) -> tuple[np.ndarray, np.ndarray]:
        """Position (x, y) [m]."""
        s = np.asarray(arc_length_m, dtype=float)
        return np.zeros_like(s), s

    def heading_at(self, arc_length_m) -> np.ndarray:
        """pi / 2 everywhere [rad]."""
        return np.full_like(np.asarray(arc_length_m, dtype=float), np.pi / 2.0)

    def track(self) -> PolylineTrack:
        """The road as a two-point polyline."""
        return _straight_track(self.length_m)


@lru_cache(maxsize=8)
def _straight_track(length_m: float) -> PolylineTrack:
    return PolylineTrack([(0.0, 0.0), (0.0, length_m)], closed=False)


class PolylineRoad:
    """A road given by its centre line as a polyline (a SUMO route's lanes, a sampled curve).

    The geometry is the :class:`PolylineTrack`'s: the polyline, bent between its
    vertices by at most ``tolerance_m`` to keep the heading continuous, kinks
    where it cannot.  ``origin_m`` shifts the arc length so that s = 0 is where
    the run starts.  ``lanes`` names what lies where: (lane id, s_begin, s_end)
    in the polyline's own arc length (a SUMO route's lanes and junctions).
    """

    def __init__(self, points, closed: bool, name: str = "polyline", origin_m: float = 0.0,
                 tolerance_m: float = LANE_TOLERANCE_M, lanes=()) -> None:
        self.name = name
        self._polyline = PolylineTrack(points, closed=closed, tolerance_m=tolerance_m)
        self.closed = self._polyline.closed
        self.origin_m = float(origin_m)
        self.length_m = self._polyline.length_m - (0.0 if self.closed else self.origin_m)
        self.lanes = tuple(lanes)

    def track(self) -> PolylineTrack:
        """The polyline itself (arc length from its first vertex, not from ``origin_m``)."""
        return self._polyline

    def curvature_at(self, arc_length_m):
        """The previewed curvature [1/m]: the road's, each kink's turn spread over a window (the road unmoved)."""
        if isinstance(arc_length_m, float):
            return self._polyline.curvature_at(arc_length_m + self.origin_m)
        return self._polyline.curvatures(np.asarray(arc_length_m, dtype=float) + self.origin_m)

    curvature_along = curvature_at

    def step_curvature(self, start_m: float, stop_m: float) -> float:
        """The curvature a plant holds over a step from s = start to stop [1/m] (kinks as their turn over the step)."""
        return self._polyline.step_curvature(start_m + self.origin_m, stop_m + self.origin_m)

    def step_curvatures(self, start_m, stop_m) -> np.ndarray:
        """Vectorised :meth:`step_curvature`."""
        return self._polyline.step_curvatures(np.asarray(start_m, dtype=float) + self.origin_m,
                                              np.asarray(stop_m, dtype=float) + self.origin_m)

    def point_at(self, arc_length_m) -> tuple[np.ndarray, np.ndarray]:
        x, y, _ = self._polyline.poses(np.asarray(arc_length_m, dtype=float) + self.origin_m)
        return x, y

    def heading_at(self, arc_length_m) -> np.ndarray:
        return self._polyline.poses(np.asarray(arc_length_m, dtype=float) + self.origin_m)[2]

    def _road_s(self, track_s: float) -> float:
        s = track_s - self.origin_m
        return s % self.length_m if self.closed else s

    def lane_at(self, arc_length_m: float) -> str:
        """The id of the lane at arc length s ("" when the road names none)."""
        s = arc_length_m + self.origin_m
        if self.closed:
            s %= self._polyline.length_m
        return lane_at(self.lanes, s)

    def sharpest(self) -> dict:
        """Where the road turns hardest: ``curvature_1pm`` and ``at_m`` of its tightest curve (kinks apart), and its
        ``kinks`` as (s [m], turn [rad]), in this road's arc length."""
        track = self._polyline
        curvature = np.abs(np.asarray(track._curvature))
        if not self.closed:  # only what the run drives: from the start on
            ends = np.asarray(track._s0) + np.asarray(track._len)
            curvature = np.where(ends > self.origin_m, curvature, 0.0)
        i = int(np.argmax(curvature))
        at = self._road_s(track._s0[i] + 0.5 * track._len[i])
        kinks = [(self._road_s(s), turn) for s, turn in track.kinks if self.closed or s >= self.origin_m]
        return {"curvature_1pm": float(curvature[i]), "at_m": float(at), "kinks": kinks}


def lane_at(lanes, arc_length_m: float) -> str:
    """The id of the lane that holds arc length s in ``lanes`` ((lane id, s_begin, s_end), in order; "" if none)."""
    index = bisect.bisect_right([begin for _, begin, _ in lanes], arc_length_m) - 1
    return lanes[index][0] if index >= 0 else (lanes[0][0] if lanes else "")


class LeadInRoad:
    """``road``, preceded (for s < ``until_m``) by a circular arc of constant curvature.

    The warm-up of a steady-state start drives the arc; what the controllers
    preview beyond ``until_m`` is the real road.  Geometry other than the
    curvature is the real road's.
    """

    def __init__(self, road, until_m: float, curvature_1pm: float) -> None:
        self.road = road
        self.until_m = float(until_m)
        self.lead_in_curvature = float(curvature_1pm)
        self.name = road.name
        self.length_m = road.length_m
        self.closed = road.closed

    def curvature_at(self, arc_length_m):
        if isinstance(arc_length_m, float):
            return self.lead_in_curvature if arc_length_m < self.until_m else self.road.curvature_at(arc_length_m)
        s = np.asarray(arc_length_m, dtype=float)
        return np.where(s < self.until_m, self.lead_in_curvature, self.road.curvature_at(s))

    def step_curvature(self, start_m: float, stop_m: float) -> float:
        """The curvature a plant holds over a step [1/m]: the arc's before ``until_m``, the road's after."""
        if start_m < self.until_m:
            return self.lead_in_curvature
        step = getattr(self.road, "step_curvature", None)
        return step(start_m, stop_m) if step is not None else self.road.curvature_at(start_m)

    def point_at(self, arc_length_m):
        return self.road.point_at(arc_length_m)

    def heading_at(self, arc_length_m):
        return self.road.heading_at(arc_length_m)

    def track(self) -> PolylineTrack:
        return self.road.track()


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
    where = "the loop length" if road.closed else "the end of the road"
    for index, zone in enumerate(zones):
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
        self._force = [float(f) for f in wind_force_along(zones, np.array(edges), None)]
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


# -- built-in roads ---------------------------------------------------------------------------------------

DLC_CENTRING_M = 0.825  # the double lane change starts this far left of lane 0's centre: centred on the two lanes


def double_lane_change_offset_m(x_m) -> np.ndarray:
    """The double-lane-change reference y_ref(X) [m] (Falcone, Borrelli, Asgari, Tseng, Hrovat, IEEE TCST 2007).

    y_ref = dy1/2 (1 + tanh z1) - dy2/2 (1 + tanh z2), z1 = 2.4/25 (X - 27.19) - 1.2,
    z2 = 2.4/21.95 (X - 56.46) - 1.2, dy1 = 4.05 m, dy2 = 5.7 m.
    """
    x = np.asarray(x_m, dtype=float)
    z1 = 2.4 / 25.0 * (x - 27.19) - 1.2
    z2 = 2.4 / 21.95 * (x - 56.46) - 1.2
    return 4.05 / 2.0 * (1.0 + np.tanh(z1)) - 5.7 / 2.0 * (1.0 + np.tanh(z2))


def double_lane_change_road(x_from_m: float = -100.0, x_to_m: float = 500.0, spacing_m: float = 0.25,
                            centring_m: float = DLC_CENTRING_M) -> PolylineRoad:
    """The double lane change as a road: X along +x from ``x_from_m``, Y = y_ref(X) + ``centring_m``.

    Its heading reference is the tangent atan(dY/dX); s = 0 at X = ``x_from_m``.
    """
    x = np.arange(x_from_m, x_to_m + 0.5 * spacing_m, spacing_m)
    y = double_lane_change_offset_m(x) + centring_m
    return PolylineRoad(np.column_stack([x, y]), closed=False, name="double-lane-change")


def clothoid_highway_road(radius_m: float = 500.0, clothoid_m: float = 125.0, arc_m: float = 600.0,
                          straight_m: float = 500.0, spacing_m: float = 0.5) -> PolylineRoad:
    """straight - clothoid - arc - clothoid - straight, then the reversed curve, then a straight (C1 curvature).

    The curvature is piecewise linear in arc length (0 -> 1/R over a clothoid,
    1/R on the arc, back to 0; then the same to the right); heading and
    position are its integrals on a 1 cm grid (trapezoidal rule), sampled every
    ``spacing_m``.  Starts at the origin heading east (+x).
    """
    kappa = 1.0 / radius_m
    pieces = [(straight_m, 0.0, 0.0), (clothoid_m, 0.0, kappa), (arc_m, kappa, kappa), (clothoid_m, kappa, 0.0),
              (straight_m - 100.0, 0.0, 0.0), (clothoid_m, 0.0, -kappa), (arc_m, -kappa, -kappa),
              (clothoid_m, -kappa, 0.0), (straight_m, 0.0, 0.0)]
    length = sum(p[0] for p in pieces)
    h = 0.01
    s = np.arange(0.0, length + 0.5 * h, h)
    k = np.zeros_like(s)
    begin = 0.0
    for piece_length, k0, k1 in pieces:
        inside = (s >= begin) & (s <= begin + piece_length)
        k[inside] = k0 + (k1 - k0) * (s[inside] - begin) / piece_length
        begin += piece_length
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * h)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(heading[1:]) + np.cos(heading[:-1])) * h)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(heading[1:]) + np.sin(heading[:-1])) * h)])
    step = int(round(spacing_m / h))
    return PolylineRoad(np.column_stack([x[::step], y[::step]]), closed=False, name="clothoid-highway")
