"""The built-in polyline roads: the double lane change (Falcone et al. 2007) and the clothoid highway (straight -
clothoid - arc - clothoid and the reversed curve).  Each is a :class:`dobdrive.agent.polyline_road.PolylineRoad`
sampled from its analytic curve; :mod:`dobdrive.sumo_net.builder` builds their SUMO networks.  Re-exported by
:mod:`dobdrive.agent.road`."""

from __future__ import annotations

import numpy as np

from dobdrive.agent.polyline_road import PolylineRoad

__all__ = ["DLC_CENTRING_M", "double_lane_change_offset_m", "double_lane_change_road", "clothoid_highway_road"]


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
