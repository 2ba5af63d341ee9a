"""``dobdrive run``: one case, several controllers side by side, the outputs written while the runs go
(the CLI layer: the sub-parser and :func:`cmd_run`; the runs are :func:`dobdrive.scenarios.api.run_case`)."""

from __future__ import annotations

import argparse
import json
import sys

from dobdrive.agent.errors import ScenarioError, given
from dobdrive.agent.status import FAILED, RunStatus
from dobdrive.scenarios.cli.arguments import check_controllers, progress_from_args, scenario_from_args, unique, warn
from dobdrive.scenarios.cli.exits import EXIT_FAILED, EXIT_OUTPUT_FAILED, interrupted_status
from dobdrive.scenarios.cli.options import (add_case_options, add_point_options, add_web_options, controller_list,
                                            finite_float)
from dobdrive.scenarios.cli.viewer import has_display, serve_until_interrupted, shell_quote, web_ports

__all__ = ["add_parser", "cmd_run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``run`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    run = subparsers.add_parser("run", help="run one case (several controllers side by side)",
                                description="Run one case. Controllers: built-in names, package.module:Class or "
                                            "path/file.py:Class.")
    add_case_options(run)
    add_point_options(run)
    run.add_argument("--controller", nargs="+", metavar="CONTROLLER",
                     help=f"controller(s) (default: the scenario's); built-ins: {controller_list()}")
    run.add_argument("--rerun", metavar="FILE.rrd", help="write a rerun recording of the run(s) (while they run)")
    run.add_argument("--trace", metavar="FILE.parquet",
                     help="write every sample of the run(s) to a Parquet file (while they run)")
    run.add_argument("--view", action="store_true", help="spawn the rerun viewer and stream the run into it as it goes")
    run.add_argument("--connect", metavar="URL",
                     help="stream the run into a running viewer or server (e.g. rerun+http://127.0.0.1:9876/proxy)")
    add_web_options(run)
    run.add_argument("--realtime", type=finite_float("realtime"), metavar="FACTOR",
                     help="pace the run to the wall clock (1.0 real time, 0.5 half speed)")
    run.add_argument("--gui", action="store_true", help="SUMO host: run in sumo-gui (TraCI), the view following the ego")
    run.add_argument("--screenshot", metavar="FILE.png",
                     help="with --gui: save sumo-gui's view (the ego in its traffic) to FILE.png at --screenshot-at")
    run.add_argument("--screenshot-at", type=finite_float("screenshot_at_s"), default=None, metavar="S",
                     help="run time t [s] of the --screenshot (default: the middle of the run)")
    run.add_argument("--spatial-hz", type=finite_float("spatial_hz"), default=20.0,
                     help="rate of the spatial data in a recording (default: %(default)s Hz)")
    return run


def cmd_run(args) -> int:
    """``dobdrive run``: check the input, run each controller on the case, print the results.

    Returns
    -------
    int
        The exit status: 0 when every run ended (one that diverged too), 1 when a controller raised, 3 when an
        output failed, 130 (Ctrl-C) or 143 (SIGTERM) when interrupted; with ``--web`` the serving's status.
    """
    record, trace_path = _checked_outputs(args)
    web_ports(args)
    scenario = scenario_from_args(args)
    names = check_controllers(scenario, unique(args.controller or [scenario.controller]))
    _check_gui(args, scenario)
    screenshot = _screenshot(args, scenario, names)
    from dobdrive.scenarios.output.run_outputs import RunOutputs

    outputs = RunOutputs(args, scenario, record, trace_path, names)  # written while the runs go (never held in memory)
    results = _run_controllers(args, scenario, names, outputs, screenshot)
    failures = outputs.close()
    interrupted = any(r.summary["status"] == RunStatus.INTERRUPTED for r in results)
    if interrupted:
        outputs.stop_web()
    warn(w for r in results for w in r.warnings)
    _print_results(args, results, outputs, record, trace_path)
    for line in failures:  # the results are printed; each output that failed is one line
        print(f"dobdrive: {line}", file=sys.stderr)
    failed = _print_controller_errors(results)
    if interrupted:
        where = " (the recording holds what was simulated)" if outputs.recording_written else ""
        print(f"dobdrive: interrupted{where}", file=sys.stderr)
        return interrupted_status()
    status = EXIT_FAILED if failed else EXIT_OUTPUT_FAILED if failures or outputs.live and outputs.live.failures else 0
    if outputs.web_server is not None:
        return serve_until_interrupted(outputs.web_server, outputs.web_address, "the runs are in the viewer")
    return status


def _checked_outputs(args):
    """The ``--rerun`` and ``--trace`` paths, checked writable (None when not given), and the flags that say
    how the run is shown (``--spatial-hz``, ``--realtime``, ``--view``, ``--connect``, ``--web``) checked.

    Raises
    ------
    ScenarioError
        A value out of its range, or two flags that exclude each other.
    """
    from dobdrive.scenarios.output.files import check_writable

    record = check_writable(args.rerun, "rerun", suffixes=(".rrd",)) if args.rerun else None
    trace_path = check_writable(args.trace, "trace", suffixes=(".parquet",)) if args.trace else None
    if not 0 < args.spatial_hz <= 100:
        raise ScenarioError(f"spatial_hz: must be in (0, 100] Hz (got {given(args.spatial_hz)})")
    if args.realtime is not None and not 0.01 <= args.realtime <= 100:
        raise ScenarioError(f"realtime: must be in [0.01, 100] (got {given(args.realtime)})")
    if args.view and args.connect:
        raise ScenarioError("view: --view spawns a viewer, --connect streams to one that runs; give one of them")
    if args.web and (args.view or args.connect):
        raise ScenarioError(f"web: --web serves the viewer in a browser, {'--view' if args.view else '--connect'} "
                            f"streams to a native one; give one of them")
    return record, trace_path


def _check_gui(args, scenario) -> None:
    """``--gui`` needs the SUMO host and a display (a ScenarioError says which is missing)."""
    if args.gui:
        if scenario.host != "sumo":
            raise ScenarioError("gui: sumo-gui needs the SUMO host (add --host sumo)")
        if not has_display():
            raise ScenarioError("gui: no display (DISPLAY is not set); sumo-gui needs a screen (or run under Xvfb)")


def _screenshot(args, scenario, names: list[str]):
    """The ``--screenshot`` to take, checked.

    Returns
    -------
    tuple of (pathlib.Path, float) or None
        The PNG's absolute path and the run time t [s] to take it at (the middle of the run by default); None
        without ``--screenshot``.

    Raises
    ------
    ScenarioError
        ``--screenshot-at`` alone, a screenshot without ``--gui``, or several controllers.
    """
    if not (args.screenshot or args.screenshot_at is not None):
        return None
    if not args.screenshot:
        raise ScenarioError("screenshot_at: give --screenshot FILE.png as well")
    if not args.gui:
        raise ScenarioError("screenshot: sumo-gui takes it; add --host sumo --gui")
    if len(names) > 1:
        raise ScenarioError("screenshot: one controller per shot (got several --controller)")
    from dobdrive.scenarios.output.files import check_writable

    shot = check_writable(args.screenshot, "screenshot", suffixes=(".png",))
    at = scenario.duration_s / 2 if args.screenshot_at is None else args.screenshot_at
    return shot.resolve(), at


def _run_controllers(args, scenario, names: list[str], outputs, screenshot) -> list:
    """Run the case once per controller, in order, into the outputs' sinks; stop after an interrupted run.

    What a controller prints goes to stderr with ``--json`` (the JSON on stdout stays whole); an exception
    (Ctrl-C, SIGTERM) aborts the outputs, which leave no temporary file behind, and goes on.
    """
    from dobdrive.agent.engine import Sinks
    from dobdrive.scenarios.api import run_case
    from dobdrive.scenarios.output.progress import stdout_to_stderr

    progress = progress_from_args(args)
    results = []
    every = max(1, int(round(1.0 / (args.spatial_hz * scenario.sample_time_s)))) if outputs.records else 0
    try:
        with stdout_to_stderr(args.json):  # what a controller prints must not break the JSON on stdout
            for name in names:
                sinks = Sinks(outputs.sinks(name, scenario.actuator_delay_s) + [progress.run_sink(f"{name} {scenario.name}")])
                result = run_case(scenario, name, net_dir=args.net_dir, traffic_every=every,
                                  sink=sinks if sinks.sinks else None, realtime_factor=args.realtime, gui=args.gui,
                                  progress=progress, screenshot=screenshot)
                results.append(result)
                if result.summary["status"] == RunStatus.INTERRUPTED:
                    break
    except BaseException:
        outputs.abort()
        raise
    return results


def _print_results(args, results: list, outputs, record, trace_path) -> None:
    """The runs' summaries on stdout: JSON (one object, or a list for several runs) or lines for a reader,
    then where the recording and the trace went."""
    if args.json:
        summaries = [{k: v for k, v in r.summary.items() if k != "error_traceback"} for r in results]
        print(json.dumps(summaries[0] if len(summaries) == 1 else summaries))
        return
    for result in results:
        _print_run(result)
    if outputs.recording_written:
        print(f"recording: {record} (open it: dobdrive view {shell_quote(record)})")
    if outputs.trace_written:
        print(f"trace: {trace_path} ({outputs.trace.rows:,} rows)")


def _print_controller_errors(results: list) -> list:
    """Each run whose controller raised, as its event and traceback on stderr; return those runs."""
    failed = [r for r in results if r.summary["status"] == RunStatus.CONTROLLER_ERROR]
    for result in failed:
        print(f"dobdrive: {result.summary['event']}", file=sys.stderr)
        if result.summary.get("error_traceback"):
            print(result.summary["error_traceback"].rstrip(), file=sys.stderr)
    return failed


def _print_run(result) -> None:
    """Human-readable lines for one run."""
    s = result.summary
    print(result.describe())
    if s["start"] != "rest":
        print(f"  start: {s['start']}")
    print(f"  {s['steps']} steps in {s['wall_s']:.3g} s (host {s['host']}, plant {s['plant']})")
    if "screenshot" in s:
        print(f"  screenshot: {s['screenshot']}" if s["screenshot"] else "  screenshot: sumo-gui drew none")
    if s.get("event") and s["status"] not in FAILED:
        print(f"  event: {s['event']}")
    if s.get("note"):
        print(f"  note: {s['note']}")
    if s["host"] == "sumo":
        lane = f"; lane centre vs road {1000 * s['lane_error_m']:.2f} mm" if s.get("lane_error_m") is not None else ""
        slowed = (f"ego slowed by traffic {100 * s['slowed_fraction']:.1f}% of the time (min {s['min_speed_kmh']:.1f} km/h); "
                  if "slowed_fraction" in s else "")
        print(f"  SUMO: {s.get('background_vehicles', 0)} background vehicles; {slowed}"
              f"collisions {s['collisions']}, teleports {s['teleports']}, samples outside its lane {s['lane_violations']}"
              f"{lane}")

