"""Areas of the world a point is tested against: the crosswind zones' polygons and the road's surface.

Each area is prepared once (shapely), so a test is a bounding-box check and one compiled point-in-polygon test.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ZonePolygons", "LaneSurface"]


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


class LaneSurface:
    """Where a car is on the road, as SUMO judges a vehicle placed by ``moveToXY``: its front bumper within
    half a lane width plus half the car's width of some lane's centre line (internal lanes included).

    ``lanes``: (centre line [(x, y), ...] [m], width [m]) of every lane; ``car_width_m`` the car's width [m].
    The union of the lanes' buffers is prepared once (shapely), so a test is one compiled point-in-polygon test.
    """

    def __init__(self, lanes, car_width_m: float) -> None:
        import shapely

        buffers = []
        for shape, width in lanes:
            line = shapely.LineString(np.asarray(shape, dtype=float)) if len(shape) > 1 else shapely.Point(shape[0])
            buffers.append(line.buffer(0.5 * (float(width) + float(car_width_m)), quad_segs=8))
        self.area = shapely.union_all(buffers)
        shapely.prepare(self.area)
        self._contains = shapely.contains_xy

    def contains(self, x: float, y: float) -> bool:
        """True when (x, y) [m] lies on the road."""
        return bool(self._contains(self.area, x, y))
