"""A run's summary figures computed online, exactly: the same bits whether the samples are all in memory or not.

A run of a day at 10 ms is 8.64 M samples; its trace is not kept in memory
(:mod:`dobdrive.agent.engine` keeps a bounded tail), so the summary (RMS and maximum of
the lateral deviation, inside the crosswind zones too, and the ego's speed in
traffic) is accumulated block by block as the samples are recorded.

The RMS is ``sqrt(S / n)`` with ``S`` the *exactly rounded* sum of the squares
(each square rounded as float64 multiplication rounds it): the value
``math.fsum`` gives over all the squares at once.  :class:`ExactSum` keeps the
running sum exactly (an integer count of 2^-1127), so adding the squares in
blocks of any size gives the very same bits as one ``math.fsum`` over the
whole run; nothing depends on the block size or the order of the blocks.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ExactSum", "RunStatistics"]


class ExactSum:
    """The exactly rounded sum of every float added, in any number of blocks.

    Every finite float is an integer multiple of 2^-1074, so the running sum is
    kept exactly as a Python integer in units of 2^-1127 (53 bits below the
    smallest subnormal, so that every float's 53-bit significand shifts left,
    never right).  A block is split into significands and exponents
    (``numpy.frexp``); the significands of equal exponent are summed in
    float64, exactly (halves of 26 and 27 bits, at most 2^20 of them per
    exponent: below 2^53), and each exponent's sum joins the integer.  The
    value is one correctly rounded integer division: the bits ``math.fsum``
    gives over all the values at once.
    """

    _SCALE_BITS = 1074 + 53  # the integer counts units of 2^-1127
    _CHUNK = 1 << 20  # values per exponent sum at most: 2^20 x 2^27 < 2^53 (exact in float64)

    def __init__(self) -> None:
        self._units = 0

    def add(self, values) -> None:
        """Add a sequence of finite floats (a numpy array, or anything ``numpy.asarray`` takes)."""
        values = np.asarray(values, dtype=float).ravel()
        for start in range(0, values.size, self._CHUNK):
            self._add(values[start:start + self._CHUNK])

    def _add(self, values: np.ndarray) -> None:
        if not values.size:
            return
        fraction, exponent = np.frexp(values)  # value = fraction * 2^exponent, |fraction| in [0.5, 1)
        significand = np.ldexp(fraction, 53).astype(np.int64)  # exact: value = significand * 2^(exponent - 53)
        lowest = int(exponent.min())
        group = (exponent - lowest).astype(np.intp)
        high = np.bincount(group, weights=(significand >> 26).astype(float))
        low = np.bincount(group, weights=(significand & ((1 << 26) - 1)).astype(float))
        units = 0
        for i in np.flatnonzero((high != 0.0) | (low != 0.0)):
            units += ((int(high[i]) << 26) + int(low[i])) << (lowest + int(i) - 53 + self._SCALE_BITS)
        self._units += units

    @property
    def value(self) -> float:
        """The exactly rounded sum of everything added so far (0.0 for nothing)."""
        return self._units / (1 << self._SCALE_BITS)  # int / int: correctly rounded


class RunStatistics:
    """What a run's summary needs, accumulated block by block (numpy arrays of the recorded channels).

    Parameters
    ----------
    slow_speed_mps : float
        Samples with a speed below this count as slowed by traffic [m/s].
    """

    def __init__(self, slow_speed_mps: float = 0.0) -> None:
        self.slow_speed_mps = float(slow_speed_mps)
        self.samples = 0
        self._squares = ExactSum()
        self.max_abs_m = 0.0
        self.zone_samples = 0
        self._zone_squares = ExactSum()
        self.zone_max_abs_m = 0.0
        self.min_speed_mps = math.inf
        self.slowed_samples = 0
        self._measured_squares = ExactSum()
        self.measured_max_abs_m = 0.0
        self.max_abs: dict[str, float] = {}  # the largest magnitude of other channels

    def add(self, lateral_m: np.ndarray, wind_n: np.ndarray, speed_mps: np.ndarray,
            measured_m: np.ndarray | None = None, maxima: dict | None = None) -> None:
        """A block of samples: the true lateral deviation y [m], crosswind force [N] and speed [m/s] per sample,
        y as the sensor measured it [m], and channels whose largest magnitude to keep ({name: values})."""
        if not lateral_m.size:
            return
        self.samples += lateral_m.size
        self._squares.add(lateral_m * lateral_m)
        if measured_m is not None:
            self._measured_squares.add(measured_m * measured_m)
            self.measured_max_abs_m = max(self.measured_max_abs_m, float(np.max(np.abs(measured_m))))
        for name, values in (maxima or {}).items():
            self.max_abs[name] = max(self.max_abs.get(name, 0.0), float(np.max(np.abs(values))))
        self.max_abs_m = max(self.max_abs_m, float(np.max(np.abs(lateral_m))))
        zone = wind_n != 0.0
        if zone.any():
            inside = lateral_m[zone]
            self.zone_samples += inside.size
            self._zone_squares.add(inside * inside)
            self.zone_max_abs_m = max(self.zone_max_abs_m, float(np.max(np.abs(inside))))
        self.min_speed_mps = min(self.min_speed_mps, float(np.min(speed_mps)))
        self.slowed_samples += int(np.count_nonzero(speed_mps < self.slow_speed_mps))

    @property
    def rms_m(self) -> float | None:
        """RMS of y over every sample [m] (None without samples)."""
        return math.sqrt(self._squares.value / self.samples) if self.samples else None

    @property
    def measured_rms_m(self) -> float | None:
        """RMS of y as measured over every sample [m] (None without samples)."""
        return math.sqrt(self._measured_squares.value / self.samples) if self.samples else None

    @property
    def zone_rms_m(self) -> float | None:
        """RMS of y over the samples inside the crosswind zones [m] (None when there were none)."""
        return math.sqrt(self._zone_squares.value / self.zone_samples) if self.zone_samples else None
