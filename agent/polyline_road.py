"""A road given by its centre line as a polyline (a SUMO route's lanes, any sampled curve), and what lies where
along it (:func:`lane_at`).  Re-exported by :mod:`dobdrive.agent.road`, which describes the road protocol."""

from __future__ import annotations

import bisect

import numpy as np

from dobdrive.agent.geometry import LANE_TOLERANCE_M, PolylineTrack

__all__ = ["PolylineRoad", "lane_at"]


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
