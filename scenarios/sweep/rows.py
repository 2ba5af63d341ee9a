"""One run of a sweep on the engine, and the result row of a run (finished, or not: a crash, a dead worker).

Every (case, controller) pair is one *run* and one row; a row depends only on
its case, so results are the same whatever the number of workers or the backend.
"""

from __future__ import annotations

import threading
import time

from dobdrive.agent.status import RunStatus
from dobdrive.scenarios.config import Scenario
from dobdrive.scenarios.sweep.spec import case_scenario

__all__ = ["error_row", "summary_row", "execute"]


def error_row(base: Scenario, case_id: int, controller: str, params: dict, error: str, wall_s=None) -> dict:
    """The row of a run that did not finish: a crash, a dead worker, a lost task."""
    return {"case_id": case_id, "controller": controller, **params, "status": RunStatus.ERROR, "stable": None,
            "rms_lateral_m": None, "max_lateral_m": None, "unstable_at_s": None, "event": None, "error": error,
            "host": base.host, "plant": base.plant, "path": "engine", "wall_s": wall_s}


def summary_row(case_id: int, controller: str, params: dict, summary: dict, path: str, wall_s: float) -> dict:
    """The row of a finished run."""
    return {"case_id": case_id, "controller": controller, **params, "status": summary["status"],
            "stable": summary["stable"], "rms_lateral_m": summary["rms_lateral_m"],
            "max_lateral_m": summary["max_lateral_m"], "unstable_at_s": summary["unstable_at_s"],
            "event": summary["event"], "error": summary.get("error"), "host": summary["host"],
            "plant": summary["plant"], "path": path, "wall_s": wall_s}


def _first_line(exc: BaseException) -> str:
    message = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {message}"


_SUMO_LOCK = threading.Lock()  # libsumo holds one simulation per process: threads of one worker take turns


def execute(base: Scenario, case_id: int, controller: str, params: dict) -> dict:
    """Run one (case, controller) and return its row; a crash is a row with its error."""
    from dobdrive.scenarios.api import run_case

    started = time.perf_counter()
    try:
        scenario = case_scenario(base, params)
        if scenario.host == "sumo":
            with _SUMO_LOCK:
                summary = run_case(scenario, controller).summary
        else:
            summary = run_case(scenario, controller).summary
    except Exception as exc:  # noqa: BLE001 - a crashing case is a result row, never a lost sweep
        return error_row(base, case_id, controller, params, _first_line(exc), time.perf_counter() - started)
    return summary_row(case_id, controller, params, summary, "engine", time.perf_counter() - started)
