"""Polylines as roads (a SUMO lane centre line, a sampled analytic curve): arc length, projection, pose.

The road of a :class:`PolylineTrack` is its polyline, bent between the vertices
only as far as ``tolerance_m`` allows (1 cm by default): a polyline that
samples a smooth curve is read as that curve, a polyline with long straight
segments stays straight, and a vertex that cannot be smoothed within the
tolerance stays a kink.

- Each segment is the cubic (Hermite) curve through its two vertices with the
  end tangents chosen there: its lateral offset from the chord is
  w(f) = L f (1 - f) [a0 (1 - f) - a1 f] at the fraction f in [0, 1] along the
  chord of length L, with a0 and a1 the end tangents' angles from the chord
  [rad].  Arc length is measured along the chords (as SUMO measures lane
  positions).
- A vertex tangent is the direction of a local cubic least-squares fit of
  x(s) and y(s) over the vertices within ``TANGENT_WINDOW_M`` of it (at most 8
  a side; a quadratic with three vertices): within 0.1 mrad on SUMO's ellipse,
  also where a long edge meets a short junction connector whose end points
  netconvert cut off the curve, and within 0.02 mrad on the double lane change
  sampled every 0.25 m, where a quadratic fit over 2 m was 2.4 mrad off (its
  tangent is biased by the curvature's change along the window); clamped so that neither
  adjacent segment leaves its chord by more than ``tolerance_m``
  (|a| <= 27 tolerance / (8 L), since max |w| <= (4/27) L (|a0| + |a1|));
  a segment that cannot follow the fitted tangent stays straight at that end
  (a long straight beside a finely sampled curve) and its neighbour takes the
  vertex's turn.
- Where no tangent satisfies both segments, the vertex is a **kink**: both
  segments end straight there and the heading jumps by the vertex's turn, as
  SUMO's lane does.  Outside a kink the lateral offset is the distance to the
  vertex.

So the road is within ``tolerance_m`` of the polyline everywhere (Hausdorff
distance), and a point's |lateral offset| equals its distance to the polyline
(shapely's) within ``tolerance_m`` plus second-order terms in the bend angles.
``tolerance_m = 0`` is the polyline itself, with a kink at every vertex that turns.

A segment's curvature is its curve's turn over its length (a1 - a0) / L (the
cubic's own curvature, linear along the segment, averaged: its slope only
reflects the fitted tangents' error).  It has two readings:
:meth:`PolylineTrack.step_curvature` is exact for a plant that holds the
curvature over a step (a kink's turn appears as the turn over the step that
crosses it); :meth:`PolylineTrack.curvature_at` is the smooth one a controller previews (each kink's turn spread over a window of
half-width between 0.25 m and ``KINK_SPREAD_MAX_M`` around it; the road itself
is not moved).

Projection is incremental (it starts from the last segment), so a step costs a
few segment tests on Python floats.

The set-up (the vertex tangents' fit, the end tangents, the kinks and the preview's
spread of their turns) is :mod:`dobdrive.agent.bends`; the areas a point is tested
against (crosswind zones, the lane surface) are :mod:`dobdrive.agent.areas`.  Their
public names are importable from here as before.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from dobdrive.agent.areas import LaneSurface, ZonePolygons
from dobdrive.agent.bends import (
    KINK_SPREAD_MAX_M,
    TANGENT_WINDOW_M,
    end_tangents,
    fitted_tangents,
    kink_half_widths,
    spread_table,
    wrap_angle,
)
from dobdrive.agent.errors import InputError
from dobdrive.agent.limits import LANE_TOLERANCE_M, MAX_LANE_TOLERANCE_M  # re-exported

__all__ = ["PolylineTrack", "wrap_angle", "ZonePolygons", "LaneSurface", "TANGENT_WINDOW_M", "LANE_TOLERANCE_M",
           "MAX_LANE_TOLERANCE_M", "KINK_SPREAD_MAX_M"]



class PolylineTrack:
    """A polyline as a road: arc length from its first vertex, closed (a loop) or open (module docstring).

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Vertices [m].  A closed track joins the last vertex to the first.
    closed : bool
        True for a loop.
    tolerance_m : float
        How far the road may leave the polyline between vertices to keep its heading continuous [m],
        in [0, ``MAX_LANE_TOLERANCE_M``]; 0 is the polyline itself.
    """

    def __init__(self, points, closed: bool = True, tolerance_m: float = LANE_TOLERANCE_M) -> None:
        pts = _checked_vertices(points, closed, tolerance_m)
        self.closed = bool(closed)
        self.tolerance_m = float(tolerance_m)
        ends = np.vstack([pts, pts[:1]]) if closed else pts
        seg = np.diff(ends, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        self.n = len(lengths)
        if self.n < 1:
            raise InputError("track: the points span no length")
        self.points = ends
        self._set_segments(ends, seg, lengths)
        self.length_m = float(np.sum(lengths))
        vertex_points = ends[:-1] if closed else ends
        s_vertex = np.concatenate([[0.0], np.cumsum(lengths)])[: len(vertex_points)]
        fitted, solvable = fitted_tangents(vertex_points, s_vertex, self.length_m, closed)
        self._bend(fitted, solvable)
        self._hint = 0

    def _set_segments(self, ends: np.ndarray, seg: np.ndarray, lengths: np.ndarray) -> None:
        """Every segment's start, chord, length, start arc length and chord heading as plain Python floats.

        Parameters
        ----------
        ends : ndarray, shape (n + 1, 2)
            The segments' end points [m] (a closed track's first vertex repeated at the end).
        seg : ndarray, shape (n, 2)
            The chords (dx, dy) [m].
        lengths : ndarray, shape (n,)
            The chords' lengths [m].
        """
        self._x = [float(v) for v in ends[:-1, 0]]
        self._y = [float(v) for v in ends[:-1, 1]]
        self._dx = [float(v) for v in seg[:, 0]]
        self._dy = [float(v) for v in seg[:, 1]]
        self._len = [float(v) for v in lengths]
        self._s0 = [0.0] + [float(v) for v in np.cumsum(lengths)[:-1]]
        self._chord = [math.atan2(dy, dx) for dx, dy in zip(self._dx, self._dy)]
        # per segment, as plain floats for the per-step walk of :meth:`project`: (x0, y0, dx, dy, length^2) [m, m^2]
        self._walk = [(x0, y0, dx, dy, length * length)
                      for x0, y0, dx, dy, length in zip(self._x, self._y, self._dx, self._dy, self._len)]

    # -- set-up: end tangents and kinks (:mod:`dobdrive.agent.bends`) ------------------------
    def _bend(self, fitted: np.ndarray, solvable: np.ndarray) -> None:
        """The end tangents of every segment (as angles from its chord), the kinks between them and the preview's
        spread of their turns."""
        n = self.n
        start, end, kinks = end_tangents(self._chord, self._len, fitted, solvable, self.closed, self.tolerance_m)
        self._a0, self._a1 = start, end
        self._curvature = [(a1 - a0) / length for a0, a1, length in zip(start, end, self._len)]
        self._kink_vertex = [v for v, _ in kinks]
        self._kink_turn = [t for _, t in kinks]
        self._kink_s = [self._s0[v] if v < n else self.length_m for v, _ in kinks]
        self._kink_at = {v: t for v, t in kinks}
        self._kink_half = kink_half_widths(kinks, self._len, self.closed)
        self._spread_edges, self._spread_values = spread_table(self._kink_s, self._kink_turn, self._kink_half,
                                                               self.length_m, self.closed)
        self._kink_cumulative = np.concatenate([[0.0], np.cumsum(self._kink_turn)])
        self._kink_s_array = np.asarray(self._kink_s)

    # -- the curve of one segment ----------------------------------------------------------
    def _offset_and_slope(self, i: int, frac: float) -> tuple[float, float]:
        """The curve's offset from segment i's chord [m] (left positive) and its tangent's angle from the chord."""
        a0, a1 = self._a0[i], self._a1[i]
        rest = 1.0 - frac
        offset = self._len[i] * frac * rest * (a0 * rest - a1 * frac)
        slope = a0 * rest * (1.0 - 3.0 * frac) + a1 * frac * (3.0 * frac - 2.0)
        return offset, slope

    def _curvature_of(self, i: int, frac: float) -> float:
        """The curvature of segment i [1/m]: its curve's turn over its length (the cubic's curvature, linear along
        the segment, averaged: its slope only reflects the vertex tangents' fitting error)."""
        return self._curvature[i]

    # -- scalar, per step ---------------------------------------------------------------
    def _nearest_segment(self, x: float, y: float) -> int:
        """The segment nearest to (x, y) [m] (it becomes the hint), found by walking from the hint: forward while
        the squared distance to the segment falls, else backward (it is unimodal along the track near the point).

        A step costs about three segment tests, on the plain floats of :attr:`_walk` and without allocation: the
        fraction along the segment's chord clipped to [0, 1] and the squared distance to the point it names.  The
        fraction is t / length^2 with t the dot product of the point's offset and the chord; t <= 0 (t >= length^2)
        clips it to 0 (1), whose point is the segment's start (end) to the bit, so no division is needed there.
        """
        n, closed, walk = self.n, self.closed, self._walk
        hint = i = k = self._hint
        best = math.inf
        direction = 0  # the hint itself, then +1 (forward) or -1 (backward)
        while True:
            if closed or 0 <= k < n:
                x0, y0, dx, dy, length2 = walk[k]
                rx, ry = x - x0, y - y0
                t = rx * dx + ry * dy
                if t <= 0.0:
                    distance2 = rx * rx + ry * ry
                elif t >= length2:
                    px, py = rx - dx, ry - dy
                    distance2 = px * px + py * py
                else:
                    frac = t / length2
                    px, py = rx - frac * dx, ry - frac * dy
                    distance2 = px * px + py * py
            else:
                distance2 = math.inf  # beyond an open end
            if distance2 < best:
                best, i = distance2, k
                direction = direction or 1
            elif direction == 1 and i == hint:
                direction = -1  # forward is no nearer: backward
            else:
                break
            k = (i + direction) % n if closed else i + direction
        self._hint = i
        return i

    def project(self, x: float, y: float) -> tuple[float, float, float]:
        """Project (x, y): (arc length s [m], signed lateral offset [m], tangent heading [rad]).

        The lateral offset is positive to the left of the direction of travel and
        measured from the road's curve (no saw-tooth at vertices); outside a kink
        it is the distance to the vertex.  On an open track a point before the
        start or beyond the end projects onto the end segment's extension
        (s < 0 or s > length).
        """
        n = self.n
        i = self._nearest_segment(x, y)
        x0, y0, dx, dy, length2 = self._walk[i]
        length = self._len[i]
        rx, ry = x - x0, y - y0
        raw = (rx * dx + ry * dy) / length2
        lateral = (dx * ry - dy * rx) / length  # positive to the left of the direction of travel
        if not self.closed and ((i == 0 and raw < 0.0) or (i == n - 1 and raw > 1.0)):
            return self._s0[i] + raw * length, lateral, self._chord[i]  # beyond an end: along the end segment's chord
        frac = 0.0 if raw < 0.0 else 1.0 if raw > 1.0 else raw
        if self._kink_at and (frac == 0.0 or frac == 1.0):
            vertex = (i + 1) % n if frac == 1.0 and self.closed else i + int(frac)
            if vertex in self._kink_at:
                px, py = rx - frac * dx, ry - frac * dy
                return self._outside_kink(i, vertex, x, y, lateral, px * px + py * py)
        # :meth:`_offset_and_slope`'s arithmetic, inline (a call less a step)
        a0, a1 = self._a0[i], self._a1[i]
        rest = 1.0 - frac
        offset = length * frac * rest * (a0 * rest - a1 * frac)
        slope = a0 * rest * (1.0 - 3.0 * frac) + a1 * frac * (3.0 * frac - 2.0)
        return self._s0[i] + frac * length, lateral - offset, self._chord[i] + slope

    def _outside_kink(self, i: int, vertex: int, x: float, y: float, lateral: float, distance2: float):
        """A point beyond segment i's end at a kink: the distance to the vertex, the tangent of the circle round it."""
        n = self.n
        vx, vy = (float(v) for v in self.points[vertex])
        side = 1.0 if lateral >= 0.0 else -1.0
        before = self._chord[(vertex - 1) % n]
        turn = self._kink_at[vertex]
        normal = math.atan2(y - vy, x - vx)
        tangent = before + wrap_angle(normal - side * 0.5 * math.pi - before)
        low, high = (before, before + turn) if turn > 0.0 else (before + turn, before)
        tangent = min(max(tangent, low), high)
        s = self._s0[vertex] if vertex < n else self.length_m
        return s, side * math.sqrt(distance2), tangent

    def _segment_of(self, s: float) -> tuple[int, float]:
        if self.closed:
            s = s % self.length_m
        i = bisect.bisect_right(self._s0, s) - 1
        i = 0 if i < 0 else i
        return i, (s - self._s0[i]) / self._len[i]

    def pose_at(self, arc_length_m: float, lateral_m: float = 0.0) -> tuple[float, float, float]:
        """Point at arc length s on the road, offset ``lateral_m`` to the left (along the chord's normal, so that
        :meth:`project` returns (s, lateral) again), and the tangent heading."""
        i, frac = self._segment_of(arc_length_m)
        chord = self._chord[i]
        if not self.closed and (frac < 0.0 or frac > 1.0):
            offset, slope = 0.0, 0.0  # beyond an open end: straight on
        else:
            offset, slope = self._offset_and_slope(i, frac)
        total = lateral_m + offset
        x = self._x[i] + frac * self._dx[i] - math.sin(chord) * total
        y = self._y[i] + frac * self._dy[i] + math.cos(chord) * total
        return x, y, chord + slope

    def curvature_at(self, arc_length_m: float) -> float:
        """The previewed curvature [1/m]: the curve's, plus each kink's turn spread over its window (0 beyond an open
        end).  Smooth for a controller; the road is not moved."""
        i, frac = self._segment_of(arc_length_m)
        if not self.closed and (frac < 0.0 or frac > 1.0):
            return 0.0
        kappa = self._curvature_of(i, frac)
        if self._kink_s:
            kappa += self._spread_kinks(arc_length_m % self.length_m if self.closed else arc_length_m)
        return kappa

    def _spread_kinks(self, s: float) -> float:
        """The kinks' turns spread over their windows at arc length s (wrapped) [1/m]."""
        j = bisect.bisect_right(self._spread_edges, s) - 1
        return self._spread_values[j] if j >= 0 else 0.0

    def turn_between(self, start_m: float, stop_m: float) -> float:
        """The kinks' turns at arc lengths in (start, stop] [rad] (laps unrolled on a loop).

        A kink at the start itself is behind: at a vertex the road's tangent is already the next segment's.
        """
        kinks = self._kink_s
        if not kinks:
            return 0.0
        cumulative = self._kink_cumulative
        if not self.closed:
            return float(cumulative[bisect.bisect_right(kinks, stop_m)] - cumulative[bisect.bisect_right(kinks, start_m)])
        lap = self.length_m
        total = 0.0
        for m in range(math.floor(start_m / lap), math.floor(stop_m / lap) + 1):
            low, high = start_m - m * lap, stop_m - m * lap
            total += float(cumulative[bisect.bisect_right(kinks, high)] - cumulative[bisect.bisect_right(kinks, low)])
        return total

    def step_curvature(self, start_m: float, stop_m: float) -> float:
        """Curvature to hold over a step from arc length start to stop [1/m]: the curve's at the start, plus the kinks'
        turns within the step over its length (so the heading a plant integrates turns as the road does)."""
        i, frac = self._segment_of(start_m)
        kappa = 0.0 if not self.closed and (frac < 0.0 or frac > 1.0) else self._curvature_of(i, frac)
        if self._kink_s and stop_m > start_m:
            kappa += self.turn_between(start_m, stop_m) / (stop_m - start_m)
        return kappa

    # -- vectorised (set-up, recordings, the batched sweep) ----------------------------------
    def _segments(self, arc_length_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(wrapped s, segment index, fraction along it) of each arc length."""
        s = np.asarray(arc_length_m, dtype=float)
        s_wrapped = np.mod(s, self.length_m) if self.closed else s
        s0 = np.asarray(self._s0)
        i = np.clip(np.searchsorted(s0, s_wrapped, side="right") - 1, 0, self.n - 1)
        return s_wrapped, i, (s_wrapped - s0[i]) / np.asarray(self._len)[i]

    def poses(self, arc_length_m, lateral_m=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`pose_at`: (x, y, heading) arrays."""
        s_wrapped, i, frac = self._segments(arc_length_m)
        lateral = np.broadcast_to(np.asarray(lateral_m, dtype=float), s_wrapped.shape)
        a0, a1, length = np.asarray(self._a0)[i], np.asarray(self._a1)[i], np.asarray(self._len)[i]
        if not self.closed:
            beyond = (frac < 0.0) | (frac > 1.0)
            a0, a1 = np.where(beyond, 0.0, a0), np.where(beyond, 0.0, a1)
        rest = 1.0 - frac
        offset = length * frac * rest * (a0 * rest - a1 * frac)
        slope = a0 * rest * (1.0 - 3.0 * frac) + a1 * frac * (3.0 * frac - 2.0)
        chord = np.asarray(self._chord)[i]
        total = lateral + offset
        x = np.asarray(self._x)[i] + frac * np.asarray(self._dx)[i] - np.sin(chord) * total
        y = np.asarray(self._y)[i] + frac * np.asarray(self._dy)[i] + np.cos(chord) * total
        return x, y, chord + slope

    def curvatures(self, arc_length_m) -> np.ndarray:
        """Vectorised :meth:`curvature_at` (the previewed curvature)."""
        s_wrapped, i, frac = self._segments(arc_length_m)
        kappa = np.asarray(self._curvature)[i]
        if self._spread_edges:
            j = np.searchsorted(np.asarray(self._spread_edges), s_wrapped, side="right") - 1
            kappa = kappa + np.where(j >= 0, np.asarray(self._spread_values)[np.maximum(j, 0)], 0.0)
        if not self.closed:
            kappa = np.where((s_wrapped < 0.0) | (s_wrapped > self.length_m), 0.0, kappa)
        return kappa

    def step_curvatures(self, start_m, stop_m) -> np.ndarray:
        """Vectorised :meth:`step_curvature` (arrays of step starts and ends, stop > start)."""
        s_wrapped, i, frac = self._segments(start_m)
        kappa = np.asarray(self._curvature)[i]
        if not self.closed:
            kappa = np.where((frac < 0.0) | (frac > 1.0), 0.0, kappa)
        if not self._kink_s:
            return kappa
        start = np.asarray(start_m, dtype=float)
        stop = np.asarray(stop_m, dtype=float)
        turns = np.vectorize(self.turn_between, otypes=[float])(start, stop)
        return kappa + turns / np.where(stop > start, stop - start, 1.0)

    # -- what the road is ----------------------------------------------------------------
    def vertex_tangents(self) -> np.ndarray:
        """Tangent heading at the start vertex of every segment [rad] (for checks against an analytic curve)."""
        return np.asarray(self._chord) + np.asarray(self._a0)

    @property
    def kinks(self) -> list[tuple[float, float]]:
        """The kinks: (arc length [m], turn [rad], positive left) of every vertex where the heading jumps."""
        return list(zip(self._kink_s, self._kink_turn))

    @property
    def max_bend_rad(self) -> float:
        """The largest end-tangent angle from its chord of any segment [rad] (how far the offset, measured along the
        chord's normal, can differ from the distance to the curve: |e| (1 - cos of it))."""
        return float(max(np.max(np.abs(self._a0)), np.max(np.abs(self._a1))))

    def deviation_from_polyline_m(self) -> float:
        """The largest distance between the road and its polyline [m] (max |w| over every segment, sampled)."""
        f = np.linspace(0.0, 1.0, 65)
        rest = 1.0 - f
        a0, a1, length = (np.asarray(v)[:, None] for v in (self._a0, self._a1, self._len))
        return float(np.max(np.abs(length * f * rest * (a0 * rest - a1 * f)))) if self.n else 0.0


def _checked_vertices(points, closed: bool, tolerance_m: float) -> np.ndarray:
    """A track's vertices [m], shape (n, 2), checked, without repeated points (nor, on a loop, a last point on the
    first); :class:`InputError` for too few or non-finite points or a tolerance outside its range."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < (3 if closed else 2):
        raise InputError(f"track: need at least {3 if closed else 2} (x, y) points")
    if not np.all(np.isfinite(pts)):
        raise InputError("track: points must be finite")
    if not 0.0 <= float(tolerance_m) <= MAX_LANE_TOLERANCE_M:
        raise InputError(f"lane_tolerance_m: must be in [0, {MAX_LANE_TOLERANCE_M:g}] m (got {tolerance_m})")
    keep = np.r_[True, np.hypot(*np.diff(pts, axis=0).T) > 1e-9]
    pts = pts[keep]
    if closed and np.hypot(*(pts[-1] - pts[0])) < 1e-9:
        pts = pts[:-1]
    return pts
