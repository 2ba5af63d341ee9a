"""``dobdrive bench``: speed measured as ratios (interleaved repeats, medians, the machine load beside them)."""

from __future__ import annotations

__all__ = ["run_bench"]


def run_bench(args, progress) -> int:
    raise NotImplementedError
