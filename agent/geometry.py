"""A closed polyline track (a SUMO lane centre line): arc length, projection, pose.

Projection is incremental (it starts from the last segment), so a step costs a
few segment tests on Python floats.
"""

from __future__ import annotations

import bisect
import math

import numpy as np


class PolylineTrack:
    """Closed polyline with arc length from its first vertex.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Vertices [m]; the polyline is closed from the last vertex to the first.
    """

    def __init__(self, points) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ValueError("track: need at least three (x, y) points")
        if np.hypot(*(pts[-1] - pts[0])) < 1e-9:
            pts = pts[:-1]
        closed = np.vstack([pts, pts[:1]])
        seg = np.diff(closed, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        keep = lengths > 1e-9
        closed = np.vstack([closed[:-1][keep], closed[:1]])
        seg = np.diff(closed, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        self.n = len(lengths)
        self._x = [float(v) for v in closed[:-1, 0]]
        self._y = [float(v) for v in closed[:-1, 1]]
        self._dx = [float(v) for v in seg[:, 0]]
        self._dy = [float(v) for v in seg[:, 1]]
        self._len = [float(v) for v in lengths]
        self._s0 = [0.0] + [float(v) for v in np.cumsum(lengths)[:-1]]
        self._heading = [math.atan2(dy, dx) for dx, dy in zip(self._dx, self._dy)]
        # tangent heading at each vertex: mean of the adjoining segments; a segment is treated as
        # the circular arc between its vertex tangents (curvature = heading change / length)
        n = len(self._heading)
        vertex = []
        for i in range(n):
            previous = self._heading[i - 1]
            turn = math.atan2(math.sin(self._heading[i] - previous), math.cos(self._heading[i] - previous))
            vertex.append(previous + 0.5 * turn)
        self._vertex_heading = vertex
        self._turn = []
        for i in range(n):
            turn = vertex[(i + 1) % n] - vertex[i]
            self._turn.append(math.atan2(math.sin(turn), math.cos(turn)))
        self.length_m = float(np.sum(lengths))
        self._hint = 0

    def rotate_to(self, x: float, y: float) -> None:
        """Make arc length 0 the projection of (x, y) (a global search, once)."""
        pts = np.column_stack([self._x, self._y])
        index = int(np.argmin(np.hypot(pts[:, 0] - x, pts[:, 1] - y)))
        order = list(range(index, self.n)) + list(range(index))
        self.__init__(pts[order])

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

        The lateral offset is positive to the left of the direction of travel.  Each
        segment is read as the circular arc through its two vertices that matches
        the vertex tangents: the tangent heading varies linearly along it and the
        offset is measured from the arc, not the chord (no saw-tooth at vertices).
        """
        n = self.n
        i = self._hint
        best = self._segment_projection(i, x, y)
        for direction in (1, -1):
            j = i
            while True:
                k = (j + direction) % n
                cand = self._segment_projection(k, x, y)
                if cand[2] < best[2]:
                    best, j = cand, k
                    i = k
                else:
                    break
        self._hint = i
        frac, lateral, _ = best
        length = self._len[i]
        turn = self._turn[i]
        sagitta = 0.5 * frac * (1.0 - frac) * length * turn  # arc offset from the chord, to the right for turn > 0
        tangent = self._vertex_heading[i] + frac * turn
        return self._s0[i] + frac * length, lateral + sagitta, tangent

    def pose_at(self, arc_length_m: float, lateral_m: float = 0.0) -> tuple[float, float, float]:
        """Point at arc length s (on the arc of its segment), offset ``lateral_m`` to the left, and the tangent heading."""
        s = arc_length_m % self.length_m
        i = max(0, bisect.bisect_right(self._s0, s) - 1)
        length = self._len[i]
        frac = (s - self._s0[i]) / length
        turn = self._turn[i]
        chord = self._heading[i]
        offset = lateral_m - 0.5 * frac * (1.0 - frac) * length * turn
        x = self._x[i] + frac * self._dx[i] - math.sin(chord) * offset
        y = self._y[i] + frac * self._dy[i] + math.cos(chord) * offset
        return x, y, self._vertex_heading[i] + frac * turn


def wrap_angle(angle_rad: float) -> float:
    """Angle wrapped onto (-pi, pi]."""
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


class ZoneSet:
    """Crosswind zones as polygons; ``force_at(x, y)`` is the force of the zone containing the point."""

    def __init__(self, zones) -> None:
        from matplotlib.path import Path

        self._zones = []
        for zone in zones:
            shape = np.asarray(zone["shape"], dtype=float)
            box = (shape[:, 0].min(), shape[:, 0].max(), shape[:, 1].min(), shape[:, 1].max())
            self._zones.append((box, Path(shape), float(zone["force_n"]), zone["id"]))

    def __len__(self) -> int:
        return len(self._zones)

    def force_at(self, x: float, y: float) -> float:
        """Sum of the forces of the zones containing (x, y) [N]."""
        total = 0.0
        for (x0, x1, y0, y1), path, force, _ in self._zones:
            if x0 <= x <= x1 and y0 <= y <= y1 and path.contains_point((x, y)):
                total += force
        return total
