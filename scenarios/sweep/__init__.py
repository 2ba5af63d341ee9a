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
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass

from dobdrive.agent.errors import ScenarioError
from dobdrive.agent.status import DIVERGED, RunStatus
from dobdrive.scenarios.config import Scenario
from dobdrive.scenarios.sweep.rows import _first_line, error_row, execute, summary_row
from dobdrive.scenarios.sweep.spec import (
    ALIASES, DELAY_FIELDS, EXTRA_PARAMETERS, MAX_CASES, MAX_WORKERS_PER_CORE, Axis, Range, SweepSpec, case_scenario,
    max_workers, scenario_digest, sweepable_parameters, validate_cases)
from dobdrive.scenarios.sweep.store import ResultStore, read_results


# ---------------------------------------------------------------------------
# Local process pool


def _worker_main(connection, base: Scenario) -> None:  # pragma: no cover - runs in the worker process
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    sys.stdout = sys.stderr  # a worker's own output (a controller that prints) never mixes into the parent's stdout
    try:
        import dobdrive.scenarios.api  # noqa: F401 - the set-up path's imports, paid once before reporting ready

        connection.send(("ready", os.getpid()))
        while True:
            task = connection.recv()
            if task is None:
                return
            case_id, controller, params = task
            connection.send(("row", execute(base, case_id, controller, params)))
    except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
        return  # the parent went away (Ctrl-C, SIGTERM, a crash): exit quietly, without a traceback


class LocalPool:
    """K worker processes (spawned), one run at a time each; dead workers are replaced."""

    def __init__(self, base: Scenario, workers: int) -> None:
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.base = base
        self.workers: list[dict] = []
        for _ in range(workers):
            self._start()

    # One BLAS thread per worker: the workers already fill the cores, and threaded BLAS in every
    # worker made two workers barely faster than one (measured: 1.1x instead of 1.8x on 2 cores).
    SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

    def _start(self) -> dict:
        parent, child = self.ctx.Pipe()
        process = self.ctx.Process(target=_worker_main, args=(child, self.base), daemon=True)
        saved = {key: os.environ.get(key) for key in self.SINGLE_THREAD_ENV}
        for key, value in self.SINGLE_THREAD_ENV.items():
            os.environ.setdefault(key, value)
        # Ctrl-C reaches the whole process group; the parent stops the workers itself.  An ignored
        # SIGINT survives the exec of a spawned child, so a worker never prints a KeyboardInterrupt
        # traceback, not even while it is still importing.
        in_main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main_thread else None
        try:
            process.start()  # spawn: the child starts with this environment
        finally:
            if in_main_thread:
                signal.signal(signal.SIGINT, previous)
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
        child.close()
        worker = {"process": process, "conn": parent, "task": None, "ready": False}
        self.workers.append(worker)
        return worker

    def run(self, tasks, on_row, on_ready=None) -> None:
        """Run ``tasks`` [(case_id, controller, params)], calling ``on_row(row)`` as each finishes."""
        from multiprocessing.connection import wait

        queue = list(tasks)[::-1]
        tries: dict[tuple[int, str], int] = {}
        running = 0
        ready_reported = False

        def feed(worker):
            nonlocal running
            if queue and worker["ready"] and worker["task"] is None:
                task = queue.pop()
                worker["task"] = task
                worker["conn"].send(task)
                running += 1

        while queue or running:
            handles = {}
            for worker in self.workers:
                handles[worker["conn"]] = worker
                handles[worker["process"].sentinel] = worker
            for handle in wait(list(handles)):
                worker = handles[handle]
                if worker not in self.workers:
                    continue
                message = None
                if handle is worker["conn"] or worker["conn"].poll():
                    try:
                        message = worker["conn"].recv()
                    except (EOFError, OSError):
                        message = None
                if message is None:
                    # the worker died: retry its run once in a new worker, then write it as an error row
                    task = worker["task"]
                    self.workers.remove(worker)
                    worker["process"].join(timeout=1)
                    code = worker["process"].exitcode
                    if task is not None:
                        running -= 1
                        key = (task[0], task[1])
                        tries[key] = tries.get(key, 0) + 1
                        if tries[key] >= 2:
                            on_row(error_row(self.base, *task, f"WorkerDied: worker process exited with code {code} twice"))
                        else:
                            queue.append(task)
                    self._start()
                    continue
                kind, payload = message
                if kind == "ready":
                    worker["ready"] = True
                    if on_ready and not ready_reported and all(w["ready"] for w in self.workers):
                        ready_reported = True
                        on_ready()
                elif kind == "row":
                    worker["task"] = None
                    running -= 1
                    on_row(payload)
                feed(worker)

    def close(self) -> None:
        for worker in self.workers:
            try:
                worker["conn"].send(None)
            except (OSError, BrokenPipeError):
                pass
        for worker in self.workers:
            worker["process"].join(timeout=2)
            if worker["process"].is_alive():
                worker["process"].terminate()
                worker["process"].join(timeout=2)
        self.workers = []

    def terminate(self) -> None:
        for worker in self.workers:
            if worker["process"].is_alive():
                worker["process"].terminate()
        for worker in self.workers:
            worker["process"].join(timeout=2)
        self.workers = []


# ---------------------------------------------------------------------------
# Dask backend


def _dask_execute(base: Scenario, case_id: int, controller: str, params: dict) -> dict:  # runs on a worker
    return execute(base, case_id, controller, params)


def connect_cluster(address: str, timeout_s: float = 5.0):
    """A ``distributed.Client`` for ``address``; an unreachable scheduler is a one-line ScenarioError."""
    try:
        from distributed import Client
    except ImportError:
        raise ScenarioError("cluster: Dask is not installed (pip install distributed, or install dobdrive with its [cluster] extra)") from None
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioError(f"cluster: cannot reach a Dask scheduler at {address!r} ({reason})") from None


def run_on_cluster(client, base: Scenario, tasks, on_row, digest: str) -> None:
    from distributed import as_completed

    futures = {}
    for case_id, controller, params in tasks:
        future = client.submit(_dask_execute, base, case_id, controller, params, pure=False,
                               key=f"dobdrive-{digest}-{case_id}-{controller}-{time.time_ns()}")
        futures[future] = (case_id, controller, params)
    try:
        for future in as_completed(futures):
            case_id, controller, params = futures[future]
            try:
                on_row(future.result())
            except Exception as exc:  # noqa: BLE001 - a killed worker or a lost task is a row with its error
                on_row(error_row(base, case_id, controller, params, _first_line(exc)))
    finally:
        client.cancel([f for f in futures if not f.done()])


# ---------------------------------------------------------------------------
# Orchestration


@dataclass
class SweepOutcome:
    rows: list[dict]
    ran: int
    skipped: int
    wall_s: float
    steady_s: float | None  # from all workers ready to the end
    interrupted: bool
    workers: int
    backend: str
    batched: int = 0  # runs done by the vectorised batch

    @property
    def runs_per_s(self) -> float:
        return self.ran / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def steady_runs_per_s(self) -> float | None:
        if self.steady_s is None or self.steady_s <= 0:
            return None
        return self.ran / self.steady_s


def prepare_networks(base: Scenario, cases: list[dict], progress=None) -> int:
    """With the SUMO host: build every distinct network once, before the workers start (no build races)."""
    if base.host != "sumo":
        return 0
    if base.path_kind == "sumo":
        from dobdrive.sumo_net.imports import scenario_route, scenario_sumocfg

        configs = {}
        for case in cases:
            scenario = case_scenario(base, case)
            configs.setdefault(repr((scenario.traffic_seed, scenario.random_trips_period_s, scenario.crosswind)), scenario)
        for scenario in configs.values():
            scenario_sumocfg(scenario, scenario_route(scenario), progress=progress)
        return len(configs)
    from dobdrive.scenarios.worlds import network_config
    from dobdrive.sumo_net.builder import cached_network

    digests = {}
    for case in cases:
        config = network_config(case_scenario(base, case))
        digests.setdefault(config.digest(), config)
    for config in digests.values():
        cached_network(config, progress=progress)
    return len(digests)


def check_controllers(spec: SweepSpec, base: Scenario) -> None:
    """Import every controller once in this process: one that cannot be imported is one error before the sweep."""
    from dobdrive.agent.controllers.registry import check_explicit_options
    from dobdrive.scenarios.api import controller_class

    loaded = [controller_class(base, name) for name in spec.controllers]
    check_explicit_options(loaded, dict(base.controller_options))


def run_sweep(spec: SweepSpec, store: ResultStore | None = None, workers: int | None = None,
              cluster: str | None = None, progress: bool = True, validated_cases: list[dict] | None = None,
              batch: str | None = None, case_scenarios: list[Scenario] | None = None) -> SweepOutcome:
    """Run every missing (case, controller) of ``spec``; rows go to ``store`` as they finish.

    ``validated_cases``: ``spec.cases()`` already checked with :func:`validate_cases` (the command
    line checks them before it creates the store; ``case_scenarios`` what that check built).  ``batch``: ``auto`` runs the linear
    time-invariant cases as one vectorised batch (:mod:`dobdrive.agent.batch`), ``off`` runs every case by
    the engine.
    """
    base = spec.base()
    if batch is None:
        batch = spec.batch
    elif batch != spec.batch and store is not None:
        raise ScenarioError(f"batch: {batch!r} is not the sweep's own {spec.batch!r} (its record says how rows were made)")
    cases = validated_cases
    if cases is None:
        cases = spec.cases()
        case_scenarios = validate_cases(spec, base, cases)
        check_controllers(spec, base)
    elif case_scenarios is None:
        case_scenarios = validate_cases(spec, base, cases)
    done = store.done() if store else set()
    tasks = [(cid, ctl, case) for cid, case in enumerate(cases) for ctl in spec.controllers if (cid, ctl) not in done]
    rows: list[dict] = list(store.rows) if store else []
    skipped = len(rows)
    if workers is not None and not 1 <= workers <= max_workers():
        raise ScenarioError(f"workers: must be in [1, {max_workers()}] (4 x the {os.cpu_count() or 1} cores; got {workers})")
    workers = workers or os.cpu_count() or 1
    note = (lambda line: print(f"dobdrive: {line}", file=sys.stderr, flush=True)) if progress else None
    bar = None
    if progress and tasks:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", file=sys.stderr, dynamic_ncols=True, smoothing=0.1,
                   desc=f"sweep {spec.scenario}")
    started = time.perf_counter()
    ready_at = [None]
    ran = [0]
    batched = 0

    def on_row(row):
        ran[0] += 1
        if store:
            store.add(row)
        else:
            rows.append(row)
        if bar:
            bar.update(1)

    def on_rows(finished):
        ran[0] += len(finished)
        if store:
            store.extend(finished)
        else:
            rows.extend(finished)
        if bar:
            bar.update(len(finished))

    interrupted = False
    backend = "local"
    pool = None
    try:
        if tasks:
            prepare_networks(base, cases, progress=note)
        if cluster:
            backend = "dask"
            client = connect_cluster(cluster)
            try:
                workers = len(client.scheduler_info().get("workers", {})) or workers
                ready_at[0] = time.perf_counter()
                run_on_cluster(client, base, tasks, on_row, spec.digest())
            finally:
                client.close()
        elif tasks:
            if batch == "auto":
                from dobdrive.scenarios.sweep.batch import run_batchable

                tasks = run_batchable(case_scenarios, tasks, on_rows, summary_row)
                batched = ran[0]
            if tasks:
                workers = min(workers, len(tasks))
                pool = LocalPool(base, workers)
                pool.run(tasks, on_row, on_ready=lambda: ready_at.__setitem__(0, time.perf_counter()))
                pool.close()
            else:
                workers = 0  # everything ran in the batch, in this process
    except KeyboardInterrupt:
        interrupted = True
        if pool:
            pool.terminate()
    finally:
        if bar:
            bar.close()
        if store:
            store.consolidate()
    end = time.perf_counter()
    final_rows = store.rows if store else rows
    return SweepOutcome(sorted(final_rows, key=lambda r: (int(r["case_id"]), r["controller"])), ran[0], skipped,
                        end - started, (end - ready_at[0]) if ready_at[0] else None, interrupted, workers, backend,
                        batched)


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
