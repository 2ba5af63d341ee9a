"""CAN delays: fixed (:class:`dobdrive.agent.filters.DelayLine`) or changing at run time.

The delay sits in the actuator path (command -> steering) and, separately, in
the sensor path (measurement -> controller), as whole samples.
"""

from __future__ import annotations

import numpy as np

from dobdrive.agent.errors import InputError

__all__ = ["DELAY_PROFILES", "VariableDelayLine", "delay_schedule"]

DELAY_PROFILES = ("constant", "random", "triangle")


class VariableDelayLine:
    """A CAN delay that changes over time: sample k leaves after ``schedule[k]`` samples.

    Parameters
    ----------
    schedule_steps : sequence of int
        Delay [samples] for each sample (the last value holds after the end).
    """

    def __init__(self, schedule_steps) -> None:
        schedule = [int(v) for v in schedule_steps]
        if not schedule or min(schedule) < 0:
            raise InputError("delay: schedule must be non-empty with delays >= 0 samples")
        self.schedule = schedule
        self.steps = max(schedule)
        self._size = self.steps + 1
        self._buffer = [0.0] * self._size
        self._k = 0

    def reset(self, fill_value=0.0) -> None:
        """Fill with a constant and restart the schedule."""
        self._buffer = [fill_value] * self._size
        self._k = 0

    def rewind(self) -> None:
        """Restart the schedule, keep the contents (after a warm-up run)."""
        self._k = 0

    def step(self, value):
        """Push ``value``; return the value pushed ``schedule[k]`` samples ago."""
        k = self._k
        schedule = self.schedule
        delay = schedule[k] if k < len(schedule) else schedule[-1]
        size = self._size
        self._buffer[k % size] = value
        self._k = k + 1
        return self._buffer[(k - delay) % size]


def delay_schedule(profile: str, min_steps: int, max_steps: int, period_steps: int, n_steps: int, seed: int) -> list[int]:
    """Per-sample delays [samples] for a time-varying delay between ``min_steps`` and ``max_steps``.

    ``random``: a new delay, uniform in [min, max], every ``period_steps``;
    ``triangle``: a triangle wave min -> max -> min with period ``period_steps``;
    ``constant``: ``min_steps`` throughout.
    """
    if profile == "constant" or max_steps == min_steps:
        return [min_steps] * max(n_steps, 1)
    if profile == "random":
        rng = np.random.default_rng(seed)
        n_hold = -(-n_steps // period_steps) + 1
        values = rng.integers(min_steps, max_steps + 1, size=n_hold)
        return [int(v) for v in np.repeat(values, period_steps)[:n_steps]]
    if profile == "triangle":
        phase = (np.arange(n_steps) % period_steps) / period_steps
        tri = 1.0 - np.abs(2.0 * phase - 1.0)
        return [int(round(min_steps + (max_steps - min_steps) * t)) for t in tri]
    raise InputError(f"delay_profile: unknown profile {profile!r} (allowed: {', '.join(DELAY_PROFILES)})")
