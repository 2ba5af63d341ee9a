"""Ranges of inputs that light modules read too: plain numbers, no imports.

The scenario schema (:mod:`dobdrive.scenarios.schema`) declares its fields with
them, and the command line builds its parser from that schema, without
importing numpy (``dobdrive --help`` answers at once);
:mod:`dobdrive.agent.discretize` and :mod:`dobdrive.agent.geometry`, which
check against them, re-export them.
"""

__all__ = ["SAMPLE_TIME_RANGE_S", "LANE_TOLERANCE_M", "MAX_LANE_TOLERANCE_M"]

SAMPLE_TIME_RANGE_S = (1e-4, 0.1)  # the documented range of every sample time [s]
LANE_TOLERANCE_M = 0.01  # how far the road may leave its polyline to keep its heading continuous, by default [m]
MAX_LANE_TOLERANCE_M = 0.05
