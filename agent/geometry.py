"""Polylines as roads (a SUMO lane centre line, a sampled analytic curve): arc length, projection, pose.

Each segment of a :class:`PolylineTrack` is read as the circular arc between
its vertex tangents: the tangent heading varies linearly along the segment, the
lateral offset is measured from the arc (not the chord), and the curvature is
constant on the segment.  A vertex tangent is the direction of a local
quadratic least-squares fit of x(s) and y(s) over the vertices within
``TANGENT_WINDOW_M`` of it: exact to rounding on a circle, also where a long
edge meets a short junction connector whose end points netconvert cut off the
curve (by up to half a millimetre), which a three-point stencil turns into
tenths of a milliradian of heading error and millimetres of y at the preview
distance.

Projection is incremental (it starts from the last segment), so a step costs a
few segment tests on Python floats.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from agent.errors import InputError

__all__ = ["PolylineTrack", "wrap_angle", "ZonePolygons", "TANGENT_WINDOW_M"]

TANGENT_WINDOW_M = 2.0  # half-width of the vertex tangents' least-squares fit [m]
_TANGENT_MAX_NEIGHBOURS = 8  # per side, at most


def _vertex_tangents(points: np.ndarray, s0: np.ndarray, length: float, closed: bool) -> np.ndarray:
    """Heading of the local quadratic least-squares fit of (x(s), y(s)) at every vertex (vectorised)."""
    n = len(points)
    offsets = np.arange(-_TANGENT_MAX_NEIGHBOURS, _TANGENT_MAX_NEIGHBOURS + 1)
    index = np.arange(n)[:, None] + offsets[None, :]
    if closed:
        wrapped = np.mod(index, n)
        ds = s0[wrapped] - s0[:, None] + length * np.floor_divide(index, n)
        valid = np.ones_like(ds, dtype=bool)
        index = wrapped
    else:
        valid = (index >= 0) & (index < n)
        index = np.clip(index, 0, n - 1)
        ds = s0[index] - s0[:, None]
    weight = (valid & (np.abs(ds) <= TANGENT_WINDOW_M)).astype(float)
    # at least the immediate neighbours, however far they are
    near = (np.abs(offsets) <= 1)[None, :] & valid
    weight = np.maximum(weight, near.astype(float))
    dx = points[index, 0] - points[:, None, 0]
    dy = points[index, 1] - points[:, None, 1]
    basis = np.stack([np.ones_like(ds), ds, ds * ds], axis=-1)  # (n, k, 3)
    normal = np.einsum("nki,nk,nkj->nij", basis, weight, basis)
    rhs_x = np.einsum("nki,nk,nk->ni", basis, weight, dx)
    rhs_y = np.einsum("nki,nk,nk->ni", basis, weight, dy)
    count = weight.sum(axis=1)
    solvable = count >= 3
    heading = np.empty(n)
    if np.any(solvable):
        normal_s = normal[solvable] + 1e-12 * np.eye(3)
        cx = np.linalg.solve(normal_s, rhs_x[solvable][..., None])[..., 0]
        cy = np.linalg.solve(normal_s, rhs_y[solvable][..., None])[..., 0]
        heading[solvable] = np.arctan2(cy[:, 1], cx[:, 1])
    return heading, solvable


def wrap_angle(angle_rad: float) -> float:
    """Angle wrapped onto (-pi, pi]."""
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


class PolylineTrack:
    """A polyline with arc length from its first vertex, closed (a loop) or open.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Vertices [m].  A closed track joins the last vertex to the first.
    closed : bool
        True for a loop.
    """

    def __init__(self, points, closed: bool = True) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < (3 if closed else 2):
            raise InputError(f"track: need at least {3 if closed else 2} (x, y) points")
        if not np.all(np.isfinite(pts)):
            raise InputError("track: points must be finite")
        keep = np.r_[True, np.hypot(*np.diff(pts, axis=0).T) > 1e-9]
        pts = pts[keep]
        if closed and np.hypot(*(pts[-1] - pts[0])) < 1e-9:
            pts = pts[:-1]
        self.closed = bool(closed)
        ends = np.vstack([pts, pts[:1]]) if closed else pts
        seg = np.diff(ends, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        self.n = len(lengths)
        if self.n < 1:
            raise InputError("track: the points span no length")
        self.points = ends
        self._x = [float(v) for v in ends[:-1, 0]]
        self._y = [float(v) for v in ends[:-1, 1]]
        self._dx = [float(v) for v in seg[:, 0]]
        self._dy = [float(v) for v in seg[:, 1]]
        self._len = [float(v) for v in lengths]
        self._s0 = [0.0] + [float(v) for v in np.cumsum(lengths)[:-1]]
        chord = [math.atan2(dy, dx) for dx, dy in zip(self._dx, self._dy)]
        self._chord = chord
        n = self.n
        vertex_points = ends[:-1] if closed else ends
        s_vertex = np.concatenate([[0.0], np.cumsum(lengths)])[: len(vertex_points)]
        fitted, solvable = _vertex_tangents(vertex_points, s_vertex, float(np.sum(lengths)), closed)
        vertex = []  # tangent heading at the start vertex of each segment (and one more at the end if open)
        for i in range(n + (0 if closed else 1)):
            if solvable[i]:
                # the fitted direction, unwrapped next to the chord of the segment it starts (or ends)
                near = chord[i % n] if (closed or i < n) else chord[n - 1]
                vertex.append(near + math.atan2(math.sin(fitted[i] - near), math.cos(fitted[i] - near)))
            elif not closed and i == n:
                vertex.append(chord[n - 1])
            else:
                vertex.append(chord[min(i, n - 1)])
        if closed:
            vertex.append(vertex[0])
        self._vertex_heading = vertex[:n]
        self._turn = []
        for i in range(n):
            turn = vertex[i + 1] - vertex[i]
            self._turn.append(math.atan2(math.sin(turn), math.cos(turn)))
        self._curvature = [t / length for t, length in zip(self._turn, self._len)]
        self.length_m = float(np.sum(lengths))
        self._hint = 0

    # -- scalar, per step ---------------------------------------------------------------
    def _segment_projection(self, i: int, x: float, y: float) -> tuple[float, float, float]:
        """(fraction along segment i clipped to [0, 1], signed lateral offset, squared distance)."""
        dx, dy, length = self._dx[i], self._dy[i], self._len[i]
        rx, ry = x - self._x[i], y - self._y[i]
        frac = (rx * dx + ry * dy) / (length * length)
        lateral = (dx * ry - dy * rx) / length  # positive to the left of the direction of travel
        clipped = 0.0 if frac < 0.0 else 1.0 if frac > 1.0 else frac
        px, py = rx - clipped * dx, ry - clipped * dy
        return clipped, lateral, px * px + py * py

    def project(self, x: float, y: float) -> tuple[float, float, float]:
        """Project (x, y): (arc length s [m], signed lateral offset [m], tangent heading [rad]).

        The lateral offset is positive to the left of the direction of travel and
        measured from the segment's arc (no saw-tooth at vertices).  On an open
        track a point before the start or beyond the end projects onto the end
        segment's extension (s < 0 or s > length).
        """
        n = self.n
        closed = self.closed
        i = self._hint
        project = self._segment_projection
        best = project(i, x, y)
        # the squared distance is unimodal along the track near it: walk forward while it falls, else backward
        for direction in (1, -1):
            moved = False
            while True:
                k = i + direction
                if closed:
                    k %= n
                elif k < 0 or k >= n:
                    break
                candidate = project(k, x, y)
                if candidate[2] < best[2]:
                    best, i, moved = candidate, k, True
                else:
                    break
            if moved:
                break  # the other side is where we came from
        self._hint = i
        frac, lateral, _ = best
        length = self._len[i]
        if not closed and (i == 0 or i == n - 1):
            # beyond an end: continue along the end segment's chord
            dx, dy = self._dx[i], self._dy[i]
            raw = ((x - self._x[i]) * dx + (y - self._y[i]) * dy) / (length * length)
            if (i == 0 and raw < 0.0) or (i == n - 1 and raw > 1.0):
                return self._s0[i] + raw * length, lateral, self._chord[i]
        turn = self._turn[i]
        sagitta = 0.5 * frac * (1.0 - frac) * length * turn  # arc offset from the chord, to the right for turn > 0
        tangent = self._vertex_heading[i] + frac * turn
        return self._s0[i] + frac * length, lateral + sagitta, tangent

    def _segment_of(self, s: float) -> tuple[int, float]:
        if self.closed:
            s = s % self.length_m
        i = bisect.bisect_right(self._s0, s) - 1
        i = 0 if i < 0 else i
        return i, (s - self._s0[i]) / self._len[i]

    def pose_at(self, arc_length_m: float, lateral_m: float = 0.0) -> tuple[float, float, float]:
        """Point at arc length s (on the arc of its segment), offset ``lateral_m`` to the left, and the tangent heading."""
        i, frac = self._segment_of(arc_length_m)
        length = self._len[i]
        turn = self._turn[i]
        chord = self._chord[i]
        if not self.closed and (frac < 0.0 or frac > 1.0):
            turn = 0.0  # beyond an open end: straight on
        offset = lateral_m - 0.5 * frac * (1.0 - frac) * length * turn
        x = self._x[i] + frac * self._dx[i] - math.sin(chord) * offset
        y = self._y[i] + frac * self._dy[i] + math.cos(chord) * offset
        return x, y, self._vertex_heading[i] + frac * turn

    def curvature_at(self, arc_length_m: float) -> float:
        """Curvature [1/m] of the segment at arc length s (constant along a segment; 0 beyond an open end)."""
        i, frac = self._segment_of(arc_length_m)
        if not self.closed and (frac < 0.0 or frac > 1.0):
            return 0.0
        return self._curvature[i]

    # -- vectorised (set-up, recordings) -------------------------------------------------
    def poses(self, arc_length_m, lateral_m=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`pose_at`: (x, y, heading) arrays."""
        s = np.asarray(arc_length_m, dtype=float)
        lateral = np.broadcast_to(np.asarray(lateral_m, dtype=float), s.shape)
        s_wrapped = np.mod(s, self.length_m) if self.closed else s
        s0 = np.asarray(self._s0)
        i = np.clip(np.searchsorted(s0, s_wrapped, side="right") - 1, 0, self.n - 1)
        length = np.asarray(self._len)[i]
        frac = (s_wrapped - s0[i]) / length
        turn = np.asarray(self._turn)[i]
        if not self.closed:
            turn = np.where((frac < 0.0) | (frac > 1.0), 0.0, turn)
        chord = np.asarray(self._chord)[i]
        offset = lateral - 0.5 * frac * (1.0 - frac) * length * turn
        x = np.asarray(self._x)[i] + frac * np.asarray(self._dx)[i] - np.sin(chord) * offset
        y = np.asarray(self._y)[i] + frac * np.asarray(self._dy)[i] + np.cos(chord) * offset
        return x, y, np.asarray(self._vertex_heading)[i] + frac * turn

    def curvatures(self, arc_length_m) -> np.ndarray:
        """Vectorised :meth:`curvature_at`."""
        s = np.asarray(arc_length_m, dtype=float)
        s_wrapped = np.mod(s, self.length_m) if self.closed else s
        i = np.clip(np.searchsorted(np.asarray(self._s0), s_wrapped, side="right") - 1, 0, self.n - 1)
        kappa = np.asarray(self._curvature)[i]
        if not self.closed:
            kappa = np.where((s_wrapped < 0.0) | (s_wrapped > self.length_m), 0.0, kappa)
        return kappa

    def vertex_tangents(self) -> np.ndarray:
        """Tangent heading at every vertex [rad] (for checks against an analytic curve)."""
        return np.asarray(self._vertex_heading)


class ZonePolygons:
    """Crosswind zones as polygons in the world; :meth:`force_at` is the force of the zones containing a point.

    ``zones``: dicts with ``id``, ``shape`` [(x, y), ...] and ``force_n``.  Each
    polygon is prepared once (shapely), so a lookup costs a bounding-box test
    and, inside the box, one compiled point-in-polygon test.
    """

    def __init__(self, zones) -> None:
        import shapely

        self._zones = []
        for zone in zones:
            shape = np.asarray(zone["shape"], dtype=float)
            polygon = shapely.Polygon(shape)
            shapely.prepare(polygon)
            box = (float(shape[:, 0].min()), float(shape[:, 0].max()), float(shape[:, 1].min()), float(shape[:, 1].max()))
            self._zones.append((box, polygon, float(zone["force_n"]), zone["id"]))
        self._contains = shapely.contains_xy

    def __len__(self) -> int:
        return len(self._zones)

    @property
    def ids(self) -> list[str]:
        """Polygon ids, in order."""
        return [z[3] for z in self._zones]

    def force_at(self, x: float, y: float) -> float:
        """Sum of the forces of the zones containing (x, y) [N]."""
        total = 0.0
        for (x0, x1, y0, y1), polygon, force, _ in self._zones:
            if x0 <= x <= x1 and y0 <= y <= y1 and self._contains(polygon, x, y):
                total += force
        return total
