"""A road's curvature on a dense grid, looked up in floats: the per-step lookup of the analytic roads
(:mod:`dobdrive.agent.road`), read vectorised by the batched sweep; and :func:`wrap_lap`, arc length taken
onto a loop's lap as ``np.mod`` does it, cheaper."""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_lap"]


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

    def arrays(self) -> tuple[np.ndarray, int, float]:
        """What :meth:`at` reads: the values [1/m] on the grid, the last index it interpolates from, and
        1 / the grid spacing [1/m] (for the batch's compiled loop, :mod:`dobdrive.agent.batch_kernel`)."""
        return self._array, self._last, self._inverse_spacing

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
