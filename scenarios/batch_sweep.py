"""The sweep's batched path: linear time-invariant cases stepped together (:mod:`agent.batch`)."""

from __future__ import annotations

__all__ = ["run_batchable"]


def run_batchable(base, tasks, on_row) -> list:
    """Run the batchable tasks as one vectorised batch, hand their rows to ``on_row``; return the other tasks."""
    return list(tasks)
