"""``dobdrive table2``: the paper's Table II for any controllers on any scenario's cases (the CLI layer: the
sub-parser and :func:`cmd_table2`; the runs are :mod:`dobdrive.scenarios.studies.table2`)."""

from __future__ import annotations

import argparse
import json
import sys

from dobdrive.scenarios.cli.arguments import check_controllers, progress_from_args, scenario_from_args, unique
from dobdrive.scenarios.cli.exits import EXIT_OUTPUT_FAILED
from dobdrive.scenarios.cli.options import add_case_options

__all__ = ["add_parser", "cmd_table2"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``table2`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    table2 = subparsers.add_parser("table2", help="the paper's Table II (any controllers, any scenario's cases)")
    add_case_options(table2)
    table2.add_argument("--controller", nargs="+", metavar="CONTROLLER", default=["pd", "pd+dob"],
                        help="controllers, one column each (default: pd pd+dob)")
    table2.add_argument("--rerun", metavar="DIR", help="write one recording per corner into this folder")
    table2.set_defaults(default_host="sumo")
    return table2


def cmd_table2(args) -> int:
    """``dobdrive table2``: one row per case, one column per controller; 3 when a recording failed.

    Raises
    ------
    RunInterrupted
        Ctrl-C or SIGTERM, after printing what finished (its note says how many runs).
    """
    import time

    from dobdrive.agent.errors import RunInterrupted
    from dobdrive.scenarios.api import controller_class
    from dobdrive.scenarios.studies.table2 import format_table2, table_rows
    from dobdrive.scenarios.output.files import check_output_folder
    from dobdrive.scenarios.output.progress import stdout_to_stderr

    record_dir = check_output_folder(args.rerun, "rerun") if args.rerun else None
    scenario = scenario_from_args(args)
    names = check_controllers(scenario, unique(args.controller))
    labels = [controller_class(scenario, name)[0].label for name in names]  # the rows' keys (a file's class name)
    progress = progress_from_args(args)
    total = len(scenario.case_names()) * len(names)
    t0 = time.perf_counter()
    interrupted = None
    with progress.bar(total, "table2") as bar, stdout_to_stderr(args.json):
        try:
            rows = table_rows(scenario, names, net_dir=args.net_dir, record_dir=record_dir, progress=progress,
                              on_result=lambda corner, result: bar.update(1))
        except RunInterrupted as stop:  # Ctrl-C or SIGTERM: what finished is printed, then the status says so
            rows, interrupted = stop.partial or [], stop
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps(rows))
    elif rows:
        print(format_table2(scenario, rows, labels))
        print(f"({sum(len(r['controllers']) for r in rows)} runs in {wall:.3g} s)")
    failures = [row["recording_error"] for row in rows if row.get("recording_error")]
    for line in failures:
        print(f"dobdrive: {line}", file=sys.stderr)
    if interrupted is not None:
        done = sum(len(r["controllers"]) for r in rows)
        raise RunInterrupted(note=f"{done} of {total} runs finished" + (" (printed above)" if done else ""))
    return EXIT_OUTPUT_FAILED if failures else 0

