"""Sweeps over scenario parameters: grid or Monte Carlo, on local processes or a Dask cluster.

A sweep is a list of *cases* (one dict of parameter values each, numbered
``case_id``) times a list of controllers; every (case, controller) pair is one
*run* and one result row.  Cases depend only on the sweep's definition (and the
seed), rows only on their case, so results are the same whatever the number of
workers or the backend.

Local backend: one process per worker (libsumo holds one simulation per
process), started with ``spawn`` so that no worker inherits a libsumo state,
each fed one run at a time over a pipe.  A worker that dies is replaced; its run
is retried once and then written as an error row.  Dask backend: the same runs
are submitted to a ``distributed`` scheduler whose workers have dobdrive
installed.

Results are loss-free: finished rows are written in chunks into
``OUT.parts/`` (each chunk written to a temporary file and renamed), and
consolidated into ``OUT`` (Parquet or CSV, by extension) at the end or on
Ctrl-C.  ``--resume`` reads ``OUT`` and the chunks and runs only the missing
rows; ``OUT.sweep.json`` holds the definition a resume must match.
"""

from __future__ import annotations

import json
import os
import sys

from dobdrive.agent.errors import ScenarioError
from dobdrive.agent.status import DIVERGED, RunStatus
from dobdrive.scenarios.sweep.backends import LocalPool, connect_cluster, run_on_cluster
from dobdrive.scenarios.sweep.rows import error_row, execute, summary_row
from dobdrive.scenarios.sweep.run import SweepOutcome, check_controllers, prepare_networks, run_sweep
from dobdrive.scenarios.sweep.spec import (
    ALIASES, DELAY_FIELDS, EXTRA_PARAMETERS, MAX_CASES, MAX_WORKERS_PER_CORE, Axis, Range, SweepSpec, case_scenario,
    max_workers, scenario_digest, sweepable_parameters, validate_cases)
from dobdrive.scenarios.sweep.store import ResultStore, read_results


# ---------------------------------------------------------------------------
# Summaries


def worst_cases(rows, controllers) -> dict:
    """Per controller: the stable row with the largest RMS, and the unstable and failed rows."""
    out = {}
    for name in controllers:
        mine = [r for r in rows if r["controller"] == name]
        stable = [r for r in mine if r["stable"] and r.get("rms_lateral_m") is not None]
        out[name] = {
            "runs": len(mine),
            "worst": max(stable, key=lambda r: r["rms_lateral_m"]) if stable else None,
            "unstable": [r for r in mine if r.get("status") in DIVERGED],
            "errors": [r for r in mine if r.get("status") in (RunStatus.ERROR, RunStatus.CONTROLLER_ERROR)],
        }
    return out


def dob_ratio_check(rows, limit: float = 0.55) -> dict | None:
    """PD+DOB / PD RMS at every case where PD is stable (the paper's claim: <= ``limit``)."""
    pd = {r["case_id"]: r for r in rows if r["controller"] == "pd"}
    dob = {r["case_id"]: r for r in rows if r["controller"] == "pd+dob"}
    if not pd or not dob:
        return None
    ratios, exceptions = [], []
    for cid, pd_row in pd.items():
        if not (pd_row["stable"] and pd_row.get("rms_lateral_m")) or cid not in dob:
            continue
        dob_row = dob[cid]
        if not dob_row["stable"] or dob_row.get("rms_lateral_m") is None:
            exceptions.append({"case_id": cid, "ratio": None, "reason": "PD+DOB unstable where PD is stable"})
            continue
        ratio = dob_row["rms_lateral_m"] / pd_row["rms_lateral_m"]
        ratios.append((ratio, cid))
        if ratio > limit:
            exceptions.append({"case_id": cid, "ratio": ratio, "reason": f"ratio above {limit:g}"})
    if not ratios:
        return {"cases": 0, "max_ratio": None, "exceptions": exceptions, "limit": limit}
    worst_ratio, worst_id = max(ratios)
    return {"cases": len(ratios), "max_ratio": worst_ratio, "max_ratio_case": worst_id,
            "min_ratio": min(ratios)[0], "exceptions": exceptions, "limit": limit}


# ---------------------------------------------------------------------------
# The command


def sweep_spec_from_args(args, options: dict) -> SweepSpec:
    """The :class:`SweepSpec` of ``dobdrive sweep`` arguments."""
    from dataclasses import replace

    if args.resume and args.force:
        raise ScenarioError("resume: --resume and --force exclude each other")
    if (args.resume or args.force) and not args.out:
        raise ScenarioError("out: --resume and --force need --out FILE")
    if args.workers is not None and args.workers > max_workers():
        raise ScenarioError(f"workers: must be in [1, {max_workers()}] (4 x the {os.cpu_count() or 1} cores; "
                            f"got {args.workers})")
    grid = tuple(Axis.parse(text) for text in (args.grid or ()))
    ranges = tuple(Range.parse(text) for text in (args.ranges or ()))
    from dobdrive.scenarios.config import nested_overrides, route_overrides

    overrides = {"params": args.params, "pd_form": args.pd_form, "kp": args.kp, "kd": args.kd,
                 "discretization": args.discretization, "duration_s": args.duration_s, "host": args.host,
                 "plant": args.plant, **route_overrides(args)}
    for section in ("actuator", "sensors"):  # the real car's parts (a preset's words as a tuple: hashable, recorded)
        if getattr(args, section, None):
            overrides.update({k: tuple(v) if isinstance(v, list) else v
                              for k, v in nested_overrides(section, getattr(args, section)).items()})
    overrides = tuple(sorted((k, v) for k, v in overrides.items() if v is not None))
    controllers = tuple(dict.fromkeys(args.controller))
    # the path every row takes is part of the sweep: a Dask cluster runs every case on the engine
    spec = SweepSpec(args.scenario, controllers, grid, ranges, args.samples, args.seed, overrides,
                     controller_options=tuple(sorted(options.items())), batch="off" if args.cluster else args.batch)
    return replace(spec, base_digest=scenario_digest(spec.base()))


def _fmt(value) -> str:
    from dobdrive.scenarios.api import fmt_m

    return fmt_m(value)


def run_sweep_command(args, options: dict) -> int:
    """``dobdrive sweep``: validate everything, run, write, summarise; 130 when interrupted."""
    from dobdrive.scenarios.output.files import check_writable

    spec = sweep_spec_from_args(args, options)
    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    cases = spec.cases()
    base = spec.base()
    case_scenarios = validate_cases(spec, base, cases)
    check_controllers(spec, base)
    store = None
    if args.out:
        check_writable(args.out, "out", suffixes=(".parquet", ".csv"))
    if args.cluster:
        connect_cluster(args.cluster).close()  # fail early, before anything is written, if it is unreachable
    if args.out:
        store = ResultStore(args.out, spec, spec.parameters, resume=args.resume, force=args.force)
    from dobdrive.scenarios.output.progress import stdout_to_stderr

    with stdout_to_stderr(args.json):  # what a controller prints must not break the JSON on stdout
        outcome = run_sweep(spec, store, workers=args.workers, cluster=args.cluster, progress=not args.no_progress,
                            validated_cases=cases, batch=spec.batch, case_scenarios=case_scenarios)
    rows = outcome.rows
    worst = worst_cases(rows, spec.controllers)
    ratio = dob_ratio_check(rows)
    if plot_path and rows:
        from dobdrive.scenarios.sweep.report import sweep_figure

        sweep_figure(rows, spec, plot_path)
    summary = {
        "cases": len(cases), "controllers": list(spec.controllers), "runs_total": len(cases) * len(spec.controllers),
        "ran": outcome.ran, "resumed_rows": outcome.skipped, "rows": len(rows), "interrupted": outcome.interrupted,
        "backend": outcome.backend, "workers": outcome.workers, "batched_runs": outcome.batched,
        "wall_s": outcome.wall_s, "runs_per_s": outcome.runs_per_s, "steady_runs_per_s": outcome.steady_runs_per_s,
        "worst": {name: w["worst"] for name, w in worst.items()},
        "unstable": {name: len(w["unstable"]) for name, w in worst.items()},
        "errors": {name: len(w["errors"]) for name, w in worst.items()},
        "dob_ratio": ratio, "out": str(store.out) if store else None,
        "plot": str(plot_path) if plot_path else None,
    }
    if args.json:
        if not store:
            summary["results"] = rows
        print(json.dumps(summary))
    else:
        if args.cluster:
            where = f"the Dask cluster at {args.cluster} ({outcome.workers} workers)"
        else:
            if outcome.workers:
                where = f"{outcome.workers} local worker process(es)"
                if outcome.batched:
                    where += f", {outcome.batched} runs as one vectorised batch in this process"
            else:
                where = "this process, as one vectorised batch"
        steady = f" ({outcome.steady_runs_per_s:.1f} runs/s once the workers were up)" if outcome.steady_runs_per_s else ""
        print(f"sweep {base.name}: {len(cases)} cases x {len(spec.controllers)} controllers; ran {outcome.ran}"
              + (f", {outcome.skipped} already done" if outcome.skipped else "")
              + f" in {outcome.wall_s:.3g} s on {where}: {outcome.runs_per_s:.4g} runs/s{steady}")
        for name, w in worst.items():
            row = w["worst"]
            if row:
                at = ", ".join(f"{p}={row[p]:g}" for p in spec.parameters)
                print(f"  {name:<8} worst RMS {_fmt(row['rms_lateral_m'])} (max {_fmt(row['max_lateral_m'])}) at {at}; "
                      f"{len(w['unstable'])} unstable, {len(w['errors'])} failed of {w['runs']}")
            else:
                print(f"  {name:<8} no stable run; {len(w['unstable'])} unstable, {len(w['errors'])} failed of {w['runs']}")
            for bad in (w["unstable"] + w["errors"])[:3]:
                at = ", ".join(f"{p}={bad[p]:g}" for p in spec.parameters)
                print(f"           {bad.get('error') or bad.get('event') or bad.get('status')} at {at}")
        if ratio:
            if ratio["max_ratio"] is None:
                print("  PD+DOB / PD: PD is stable at no case; the paper's claim cannot be checked")
            else:
                verdict = "holds" if not ratio["exceptions"] else f"does NOT hold at {len(ratio['exceptions'])} case(s)"
                print(f"  PD+DOB / PD: {ratio['min_ratio']:.2f}-{ratio['max_ratio']:.2f} over the {ratio['cases']} cases where "
                      f"PD is stable (paper's claim <= {ratio['limit']:g} {verdict})")
        if store:
            print(f"  results: {store.out} ({len(rows)} rows)")
        if plot_path:
            print(f"  plot: {plot_path}")
    if outcome.interrupted:
        print(f"dobdrive: interrupted: {len(rows)} finished rows kept"
              + (f" in {store.out}; run again with --resume to finish" if store else ""), file=sys.stderr)
        return 130
    return 0
