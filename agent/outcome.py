"""How a run ended: :class:`Outcome`, a result and never an exception (the engine's and every host's)."""

from __future__ import annotations

from dataclasses import dataclass

from dobdrive.agent.status import DIVERGED, RunStatus

__all__ = ["Outcome"]


@dataclass
class Outcome:
    """How a run ended."""

    status: RunStatus = RunStatus.OK
    event: str | None = None  # the sentence for humans ("unstable at t = 3.14 s")
    at_s: float | None = None  # when it ended early [s] (negative: in the lead-in)
    details: str | None = None  # the traceback of a controller that raised
    note: str | None = None  # a remark that is not a failure ("the route ended at t = ...")

    @property
    def stable(self) -> bool | None:
        """True when the run went to its end, False when it diverged or left the road, None when
        it was interrupted or the controller failed (nothing is known about stability then)."""
        if self.status == RunStatus.OK:
            return True
        if self.status in DIVERGED:
            return False
        return None
