"""The sweep's batched path: the linear time-invariant runs stepped together (:mod:`dobdrive.agent.batch`).

Each run is assembled by :func:`dobdrive.scenarios.api.build_case`, exactly as the
engine would run it; :func:`dobdrive.agent.batch.batchable` says whether its loop is
linear and time-invariant.  Those runs go into one vectorised batch (in blocks,
so memory stays bounded); the others (``pd+pdob``, your own controllers, SUMO,
the nonlinear plant, a steady-state start, a varying delay) go back to the
per-case engine.  Every row names its ``path``: ``batch`` or ``engine``.
"""

from __future__ import annotations

import contextlib
import gc
import time

from dobdrive.agent.batch import FORK_MIN_RUNS, batchable, default_processes, in_two_processes, run_batch
from dobdrive.scenarios.api import build_case

__all__ = ["run_batchable", "BATCH_BLOCK", "paused_gc"]

BATCH_BLOCK = 4096  # runs stepped together at most (bounds the memory of the road inputs)


@contextlib.contextmanager
def paused_gc():
    """No automatic cyclic garbage collection inside (restored after, and the young generations collected).

    Building tens of thousands of scenarios and cases allocates millions of
    objects that all stay alive: the collector's automatic passes would scan
    the growing heap again and again (half of the build time of a
    10,000-case sweep).  Nothing is lost: reference counting frees as usual,
    and the cycles made inside are collected when the block ends.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.collect(1)


def run_batchable(case_scenarios, tasks, on_rows, summary_row, processes: int | None = None) -> list:
    """Run the batchable tasks [(case_id, controller, params)] as vectorised batches, hand each batch's rows
    to ``on_rows`` (a list); return the tasks that need the engine.  ``case_scenarios[case_id]`` is the case's
    scenario; ``summary_row(case_id, controller, params, summary, path, wall_s)`` makes a row.

    ``processes``: as :func:`dobdrive.agent.batch.run_batch` (default: 2 on Linux).  Many tasks are split in two at
    a case: the second half is built and run in a forked child (its rows handed on when it ends), the first
    here.  Every run is computed alone, so the rows do not depend on the split; they come in task order.
    """
    if processes is None:
        processes = default_processes()
    with paused_gc():
        if processes < 2 or len(tasks) < FORK_MIN_RUNS:
            return _run_batchable(case_scenarios, tasks, on_rows, summary_row, processes)
        half = _case_boundary(tasks, len(tasks) // 2)
        first, second = tasks[:half], tasks[half:]

        def there():
            rows: list = []
            return rows, _run_batchable(case_scenarios, second, rows.extend, summary_row, 1)

        rest, (rows, rest_there) = in_two_processes(
            lambda: _run_batchable(case_scenarios, first, on_rows, summary_row, 1), there)
        if rows:
            on_rows(rows)
        return rest + rest_there


def _case_boundary(tasks, index: int) -> int:
    """The first task at or after ``index`` that starts a new case (a case's controllers stay together)."""
    while 0 < index < len(tasks) and tasks[index][0] == tasks[index - 1][0]:
        index += 1
    return index


def _run_batchable(case_scenarios, tasks, on_rows, summary_row, processes: int) -> list:
    rest, pending = [], []
    shared_for, shared = None, {}
    for task in tasks:
        case_id, controller, params = task
        scenario = case_scenarios[case_id]
        if scenario.host != "none":
            rest.append(task)
            continue
        started = time.perf_counter()
        try:
            if scenario is not shared_for:  # the controllers of one case share its plant and host (read only)
                shared_for, shared = scenario, {}
            # (a batched row carries no warnings)
            built = build_case(scenario, controller, warnings=False, shared=shared)
        except Exception:  # noqa: BLE001 - the engine path reports it as the run's error row
            rest.append(task)
            continue
        if batchable(built.case):
            pending.append((task, built, time.perf_counter() - started))
        else:
            rest.append(task)
        if len(pending) >= BATCH_BLOCK:
            _flush(pending, on_rows, summary_row, processes)
            pending = []
            gc.collect(1)  # the block's cycles (its plants' speed-cell closures), young: the scan is short
    if pending:
        _flush(pending, on_rows, summary_row, processes)
    return rest


def _flush(pending, on_rows, summary_row, processes: int) -> None:
    rows = run_batch([built.case for _, built, _ in pending], processes=processes)
    finished = []
    for ((case_id, controller, params), built, setup_s), row in zip(pending, rows):
        summary = {"status": row.status, "stable": row.stable, "rms_lateral_m": row.rms_lateral_m,
                   "max_lateral_m": row.max_lateral_m, "unstable_at_s": row.unstable_at_s, "event": row.event,
                   "error": None, "host": "none", "plant": built.plant_kind}
        finished.append(summary_row(case_id, controller, params, summary, "batch", setup_s + row.wall_s))
    on_rows(finished)
