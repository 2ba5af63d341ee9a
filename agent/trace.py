"""The recorded samples of one run (:class:`Trace`): plain lists of a block of samples, then numpy blocks.

The loop writes each sample into the lists; a full block joins the run's online statistics (exact RMS and
maximum) and is kept while it is within the last ``tail`` samples or a live sink still needs it, so memory
holds only the last ``trace_tail`` samples and a run of a day fits.
"""

from __future__ import annotations

import numpy as np

from dobdrive.agent.stats import RunStatistics

__all__ = ["Trace", "pose_on_road", "TRACE_TAIL_SAMPLES", "TRACE_BLOCK_SAMPLES"]

TRACE_TAIL_SAMPLES = 60_000  # samples a run keeps in memory by default: 10 min at 10 ms (every sample streams on)
TRACE_BLOCK_SAMPLES = 8192  # samples the loop writes into plain lists before they become arrays (a run of up to
#                             82 s at 10 ms is one block: converted once, after the loop, as it always was)


class Trace:
    """The recorded samples of one run: every sample passes through, the last ``tail`` stay in memory.

    While the run goes, the loop writes each channel into a Python list of
    ``block_len`` samples; a full block becomes numpy arrays (:meth:`seal`),
    joins the run's online statistics (:attr:`stats`: RMS and maximum, exact)
    and is kept while it is within the last ``tail`` samples, or while a live
    sink still needs it (``keep_from``).  Sinks read any retained span with
    :meth:`window` (absolute sample numbers).  :meth:`finish` leaves numpy
    arrays of the retained tail on the channel attributes: samples
    ``first .. steps - 1`` (everything, ``first == 0``, when the run had at
    most ``tail`` samples or ``tail`` is None).
    """

    CHANNELS = ("lateral_deviation_m", "lateral_offset_m", "heading_error_rad", "arc_length_m", "steering_rad",
                "command_rad", "observer_estimate", "delay_estimate_s", "speed_mps", "wind_force_n",
                "yaw_rate_rps", "front_wheel_angle_rad", "measured_lateral_deviation_m", "friction")
    POSE = ("pose_x", "pose_y", "pose_heading")

    def __init__(self, steps: int, dt: float, world_pose: bool, tail: int | None = None,
                 slow_speed_mps: float = 0.0) -> None:
        self.dt = dt
        self.planned = steps
        self.n = 0
        self.tail = None if tail is None else max(1, int(tail))
        self.block_len = max(1, min(int(steps), TRACE_BLOCK_SAMPLES))
        self.names = self.CHANNELS + (self.POSE if world_pose else ())
        for name in self.names:
            setattr(self, name, [0.0] * self.block_len)
        if not world_pose:
            self.pose_x = self.pose_y = self.pose_heading = None
        self.base = 0  # the sample at position 0 of the lists
        self.first = 0  # the first sample kept
        self._blocks: list[tuple[int, dict]] = []  # sealed blocks still kept: (first sample, {channel: array})
        self.traffic: list = []  # (sample, other vehicles) snapshots, kept like the samples
        self.stats = RunStatistics(slow_speed_mps)
        self.keep_from = None  # callable: the first sample a sink has not taken yet (kept until it has)
        self.finished = False
        self.curvature_1pm = None
        self.extra: dict = {}

    @property
    def steps(self) -> int:
        """Samples actually simulated."""
        return self.n

    @property
    def kept(self) -> int:
        """Samples held in memory after :meth:`finish` (``steps - first``)."""
        return self.n - self.first

    @property
    def time_s(self) -> np.ndarray:
        return (self.first + np.arange(self.kept)) * self.dt

    def seal(self) -> None:
        """Samples ``base .. n - 1`` (in the lists) become a block: arrays, statistics; old blocks are dropped."""
        count = self.n - self.base
        if count <= 0:
            return
        arrays = {name: np.fromiter(getattr(self, name), float, count) for name in self.names}
        self.stats.add(arrays["lateral_deviation_m"], arrays["wind_force_n"], arrays["speed_mps"],
                       arrays["measured_lateral_deviation_m"],
                       {name: arrays[name] for name in ("command_rad", "front_wheel_angle_rad")})
        self._blocks.append((self.base, arrays))
        self.base = self.n
        self._drop()

    def _drop(self) -> None:
        if self.tail is None:
            return
        keep = self.n - self.tail
        if self.keep_from is not None:
            keep = min(keep, self.keep_from())
        while self._blocks and self._blocks[0][0] + len(self._blocks[0][1]["lateral_deviation_m"]) <= keep:
            self._blocks.pop(0)
        if self.traffic and self.traffic[0][0] < keep:
            self.traffic = [entry for entry in self.traffic if entry[0] >= keep]
        self.first = max(self.first, self._blocks[0][0] if self._blocks else self.base)

    def window(self, name: str, start: int, stop: int) -> np.ndarray:
        """Samples ``start .. stop - 1`` of a channel (absolute numbers; they must still be kept)."""
        if start < self.first or stop > self.n:
            raise IndexError(f"trace: samples {start}..{stop - 1} of {name} are not kept "
                             f"(kept: {self.first}..{self.n - 1})")
        if self.finished:
            return getattr(self, name)[start - self.first:stop - self.first]
        parts = []
        for begin, arrays in self._blocks:
            values = arrays[name]
            if begin < stop and begin + len(values) > start:
                parts.append(values[max(start, begin) - begin:min(stop, begin + len(values)) - begin])
        if stop > self.base:
            parts.append(np.array(getattr(self, name)[max(start, self.base) - self.base:stop - self.base], dtype=float))
        if not parts:
            return np.zeros(0)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def finish(self, road=None) -> None:
        """Seal what is left; the channels become arrays of the kept tail (``road``: its curvature beside them)."""
        if self.finished:
            return
        self.n = max(self.n, self.base)  # an interrupt between a block's seal and the loop's count
        self.seal()
        first = self.n - self.tail if self.tail is not None and self.n > self.tail else 0
        for name in self.names:
            parts = [arrays[name] for _, arrays in self._blocks]
            values = np.concatenate(parts) if parts else np.zeros(0)
            begin = self._blocks[0][0] if self._blocks else self.n
            setattr(self, name, values[first - begin:] if first > begin else values)
        self.first = first
        self._blocks = []
        self.keep_from = None
        self.traffic = [entry for entry in self.traffic if entry[0] >= first]
        self.finished = True
        if road is not None:
            arc = self.arc_length_m
            self.curvature_1pm = np.asarray(road.curvature_at(arc), dtype=float) if arc.size else np.zeros(0)

    def world_pose(self, road) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CG position and heading per kept sample: logged when the host has a world, else from (s, e, dpsi)
        on the road."""
        if self.pose_x is not None:
            return self.pose_x, self.pose_y, self.pose_heading
        return pose_on_road(road, self.arc_length_m, self.lateral_offset_m, self.heading_error_rad)


def pose_on_road(road, arc_length_m, lateral_offset_m, heading_error_rad):
    """CG position [m] and heading [rad] of path-frame samples (s, e, dpsi) on ``road``."""
    s = np.asarray(arc_length_m, dtype=float)
    px, py = road.point_at(s)
    tangent = road.heading_at(s)
    e = np.asarray(lateral_offset_m, dtype=float)
    return px - np.sin(tangent) * e, py + np.cos(tangent) * e, tangent + np.asarray(heading_error_rad, dtype=float)
