"""A road no builder knows (a plug-in's, :mod:`dobdrive.agent.road_plugins`) as the geometry its SUMO network is
built from: its centre line sampled along its arc length, and the digest of those samples.

:func:`sample_road` reads the road's positions every ~``SAMPLE_SPACING_M`` along
its arc length; the samples, as a :class:`dobdrive.agent.road.PolylineRoad`
(:attr:`SampledRoad.road`), are the ego lane's centre line the builder offsets
into SUMO edge shapes, as it does with the built-in polyline roads (the clothoid
highway is such a polyline, sampled every 0.5 m).  The digest of the sampled
floats (and of whether the road is a loop) names the network in the cache: two
plug-in roads of different geometry never share a cache entry.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from dobdrive.agent.errors import NetworkError
from dobdrive.agent.road import PolylineRoad

__all__ = ["SAMPLE_SPACING_M", "SampledRoad", "sample_road"]

SAMPLE_SPACING_M = 0.25  # between the samples of a plug-in road's centre line [m] (the clothoid highway's: 0.5 m)


@dataclass(frozen=True)
class SampledRoad:
    """A road's centre line sampled along its arc length; equal (and hashed) by name, closedness and digest.

    Attributes
    ----------
    name : str
        The road's name.
    closed : bool
        A loop (the last sample joins the first).
    digest : str
        SHA-256 (16 hex digits) of the closedness and the sampled points' float64 bytes.
    points : numpy.ndarray
        (n, 2) positions [m] at arc lengths 0 .. length_m (a loop: up to, not including, length_m).
    """

    name: str
    closed: bool
    digest: str
    points: np.ndarray = field(compare=False, repr=False)

    @cached_property
    def road(self) -> PolylineRoad:
        """The samples as a polyline road: the ego lane's centre line the network is built around."""
        return PolylineRoad(self.points, closed=self.closed, name=self.name)


def sample_road(road, spacing_m: float = SAMPLE_SPACING_M) -> SampledRoad:
    """``road``'s centre line (its ``point_at``) every ~``spacing_m`` [m] along its arc length.

    Raises
    ------
    NetworkError
        A road whose positions are not finite numbers.
    """
    length = float(road.length_m)
    closed = bool(road.closed)
    n = max(8, int(math.ceil(length / spacing_m)))
    s = np.linspace(0.0, length, n + (0 if closed else 1), endpoint=not closed)
    x, y = road.point_at(s)
    points = np.ascontiguousarray(np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)]))
    if points.shape != (len(s), 2) or not np.all(np.isfinite(points)):
        raise NetworkError(f"path_kind: road {road.name!r} gives no finite position for every arc length in "
                           f"[0, {length:g}] m (its point_at)")
    digest = hashlib.sha256(bytes([closed]) + points.tobytes()).hexdigest()[:16]
    return SampledRoad(str(road.name), closed, digest, points)
