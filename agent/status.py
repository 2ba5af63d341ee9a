"""How a run ended: the run statuses, one enumeration for every module that writes or reads them.

A :class:`RunStatus` is a :class:`enum.StrEnum`: it *is* its string, so the
summaries, the JSON, the Parquet rows and the comparisons with plain strings
are what they were (``RunStatus.LEFT_ROAD == "left the road"``).
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["RunStatus", "DIVERGED", "FAILED"]


class RunStatus(StrEnum):
    """The status of one run (``Outcome.status``, the summary's and a sweep row's ``status``)."""

    OK = "ok"  #: the run went to its end (or to the road's end)
    UNSTABLE = "unstable"  #: |y| passed the divergence limit
    LEFT_ROAD = "left the road"  #: the car was off every lane long enough (the SUMO test)
    INTERRUPTED = "interrupted"  #: Ctrl-C or SIGTERM: what finished is kept
    CONTROLLER_ERROR = "controller error"  #: the controller raised, exited or returned a non-finite command
    ERROR = "error"  #: a sweep case that could not be built (bad values): no run


DIVERGED = frozenset({RunStatus.UNSTABLE, RunStatus.LEFT_ROAD})  # the runs that say "not stable"
FAILED = DIVERGED | {RunStatus.CONTROLLER_ERROR}  # the runs with no figures
