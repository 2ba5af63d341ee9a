"""``dobdrive sweep``: the :class:`~dobdrive.scenarios.sweep.spec.SweepSpec` of its arguments, checked, run, reported.

Everything is checked before anything is written: the axes, every case's
scenario, the controllers, the output files, the cluster.  The summary goes to
stdout (one JSON object with ``--json``); Ctrl-C keeps the finished rows and
returns 130.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios.sweep.backends import connect_cluster
from dobdrive.scenarios.sweep.report import dob_ratio_check, print_report, sweep_figure, sweep_summary, worst_cases
from dobdrive.scenarios.sweep.run import check_controllers, run_sweep
from dobdrive.scenarios.sweep.spec import Axis, Range, SweepSpec, max_workers, scenario_digest, validate_cases
from dobdrive.scenarios.sweep.store import ResultStore

__all__ = ["sweep_spec_from_args", "run_sweep_command"]

# the scenario fields a `dobdrive sweep` option fixes for every case (None: not given)
FIXED_OPTIONS = ("params", "pd_form", "kp", "kd", "discretization", "duration_s", "host", "plant")


def _check_output_options(args) -> None:
    """``--resume`` / ``--force`` (one, with ``--out``) and ``--workers`` (at most :func:`max_workers`)."""
    if args.resume and args.force:
        raise ScenarioError("resume: --resume and --force exclude each other")
    if (args.resume or args.force) and not args.out:
        raise ScenarioError("out: --resume and --force need --out FILE")
    if args.workers is not None and args.workers > max_workers():
        raise ScenarioError(f"workers: must be in [1, {max_workers()}] (4 x the {os.cpu_count() or 1} cores; "
                            f"got {args.workers})")


def _fixed_overrides(args) -> tuple[tuple[str, object], ...]:
    """The scenario fields the options fix, sorted (hashable and recorded with the sweep)."""
    from dobdrive.scenarios.config import nested_overrides, route_overrides

    overrides = {**{name: getattr(args, name) for name in FIXED_OPTIONS}, **route_overrides(args)}
    for section in ("actuator", "sensors"):  # the real car's parts (a preset's words as a tuple: hashable, recorded)
        if getattr(args, section, None):
            overrides.update({k: tuple(v) if isinstance(v, list) else v
                              for k, v in nested_overrides(section, getattr(args, section)).items()})
    return tuple(sorted((k, v) for k, v in overrides.items() if v is not None))


def sweep_spec_from_args(args, options: dict) -> SweepSpec:
    """The :class:`SweepSpec` of ``dobdrive sweep`` arguments."""
    _check_output_options(args)
    grid = tuple(Axis.parse(text) for text in (args.grid or ()))
    ranges = tuple(Range.parse(text) for text in (args.ranges or ()))
    overrides = _fixed_overrides(args)
    controllers = tuple(dict.fromkeys(args.controller))
    # the path every row takes is part of the sweep: a Dask cluster runs every case on the engine
    spec = SweepSpec(args.scenario, controllers, grid, ranges, args.samples, args.seed, overrides,
                     controller_options=tuple(sorted(options.items())), batch="off" if args.cluster else args.batch)
    return replace(spec, base_digest=scenario_digest(spec.base()))


def _open_store(args, spec: SweepSpec) -> ResultStore | None:
    """The store of ``--out`` (none without it), once ``--cluster`` is known to answer."""
    from dobdrive.scenarios.output.files import check_writable

    if args.out:
        check_writable(args.out, "out", suffixes=(".parquet", ".csv"))
    if args.cluster:
        connect_cluster(args.cluster).close()  # fail early, before anything is written, if it is unreachable
    if not args.out:
        return None
    return ResultStore(args.out, spec, spec.parameters, resume=args.resume, force=args.force)


def run_sweep_command(args, options: dict) -> int:
    """``dobdrive sweep``: validate everything, run, write, summarise; 130 when interrupted."""
    from dobdrive.scenarios.output.files import check_writable
    from dobdrive.scenarios.output.progress import stdout_to_stderr

    spec = sweep_spec_from_args(args, options)
    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    cases = spec.cases()
    base = spec.base()
    case_scenarios = validate_cases(spec, base, cases)
    check_controllers(spec, base)
    store = _open_store(args, spec)
    with stdout_to_stderr(args.json):  # what a controller prints must not break the JSON on stdout
        outcome = run_sweep(spec, store, workers=args.workers, cluster=args.cluster, progress=not args.no_progress,
                            validated_cases=cases, batch=spec.batch, case_scenarios=case_scenarios)
    rows = outcome.rows
    worst = worst_cases(rows, spec.controllers)
    if plot_path and rows:
        sweep_figure(rows, spec, plot_path)
    summary = sweep_summary(spec, cases, outcome, worst, dob_ratio_check(rows), store, plot_path)
    if args.json:
        if not store:
            summary["results"] = rows
        print(json.dumps(summary))
    else:
        print_report(base.name, spec, outcome, worst, summary, args.cluster)
    if outcome.interrupted:
        print(f"dobdrive: interrupted: {len(rows)} finished rows kept"
              + (f" in {store.out}; run again with --resume to finish" if store else ""), file=sys.stderr)
        return 130
    return 0
