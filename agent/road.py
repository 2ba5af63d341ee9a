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

This module holds the protocol, the analytic roads and the lead-in; it names
everything else a road needs from where it lives: :mod:`dobdrive.agent.polyline_road`
(:class:`PolylineRoad`, :func:`lane_at`), :mod:`dobdrive.agent.zones` (the crosswind
and friction zones along a road), :mod:`dobdrive.agent.builtin_roads` (the double
lane change and the clothoid highway) and :mod:`dobdrive.agent.curvature_table`
(the float curvature lookup, :func:`wrap_lap`).  Roads from installed packages:
:mod:`dobdrive.agent.road_plugins`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from dobdrive.agent.builtin_roads import (
    DLC_CENTRING_M,
    clothoid_highway_road,
    double_lane_change_offset_m,
    double_lane_change_road,
)
from dobdrive.agent.curvature_table import _CurvatureTable, wrap_lap
from dobdrive.agent.errors import InputError
from dobdrive.agent.geometry import PolylineTrack
from dobdrive.agent.polyline_road import PolylineRoad, lane_at
from dobdrive.agent.zones import (
    CrosswindZone,
    FrictionAlongRoad,
    FrictionZone,
    ZonesAlongRoad,
    check_zones_on_road,
    friction_along,
    wind_force_along,
    zones_along,
)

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
