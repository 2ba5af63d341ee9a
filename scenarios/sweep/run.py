"""Running a sweep: every missing (case, controller) of a :class:`~dobdrive.scenarios.sweep.spec.SweepSpec`.

The linear time-invariant runs go into one vectorised batch in this process
(:mod:`dobdrive.scenarios.sweep.batch`), the others to the local worker
processes or to a Dask cluster (:mod:`dobdrive.scenarios.sweep.backends`); rows go
to a :class:`~dobdrive.scenarios.sweep.store.ResultStore` as they finish.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios.config import Scenario
from dobdrive.scenarios.sweep.backends import LocalPool, connect_cluster, run_on_cluster
from dobdrive.scenarios.sweep.rows import summary_row
from dobdrive.scenarios.sweep.spec import SweepSpec, case_scenario, max_workers, validate_cases
from dobdrive.scenarios.sweep.store import ResultStore

__all__ = ["SweepOutcome", "prepare_networks", "check_controllers", "run_sweep"]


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


def _note(line: str) -> None:
    """A progress line of the sweep's set-up (the networks it builds), on stderr."""
    print(f"dobdrive: {line}", file=sys.stderr, flush=True)


class _SweepRun:
    """One sweep while it runs: where its rows go (the store, or a list), what ran where, the progress bar.

    Parameters
    ----------
    store : ResultStore or None
        Finished rows are added to it; without one they are kept in :attr:`rows`.
    workers : int
        The local workers asked for (the cluster's count once connected).
    bar : tqdm or None
        Advanced by one per finished run.
    """

    def __init__(self, store: ResultStore | None, workers: int, bar) -> None:
        self.store = store
        self.rows: list[dict] = []
        self.bar = bar
        self.workers = workers
        self.backend = "local"
        self.ran = 0
        self.batched = 0
        self.ready_at: float | None = None  # when every worker was up
        self.pool: LocalPool | None = None

    def add_row(self, row: dict) -> None:
        self.ran += 1
        if self.store:
            self.store.add(row)
        else:
            self.rows.append(row)
        if self.bar:
            self.bar.update(1)

    def add_rows(self, finished: list[dict]) -> None:
        self.ran += len(finished)
        if self.store:
            self.store.extend(finished)
        else:
            self.rows.extend(finished)
        if self.bar:
            self.bar.update(len(finished))

    def workers_ready(self) -> None:
        self.ready_at = time.perf_counter()

    def on_cluster(self, cluster: str, base: Scenario, tasks: list, digest: str) -> None:
        """Every task on the Dask cluster at ``cluster``."""
        self.backend = "dask"
        client = connect_cluster(cluster)
        try:
            self.workers = len(client.scheduler_info().get("workers", {})) or self.workers
            self.workers_ready()
            run_on_cluster(client, base, tasks, self.add_row, digest)
        finally:
            client.close()

    def locally(self, base: Scenario, tasks: list, case_scenarios: list[Scenario], batch: str) -> None:
        """The batchable tasks as one vectorised batch here (``batch == "auto"``), the rest on local workers."""
        if batch == "auto":
            from dobdrive.scenarios.sweep.batch import run_batchable

            tasks = run_batchable(case_scenarios, tasks, self.add_rows, summary_row)
            self.batched = self.ran
        if not tasks:
            self.workers = 0  # everything ran in the batch, in this process
            return
        self.workers = min(self.workers, len(tasks))
        self.pool = LocalPool(base, self.workers)
        self.pool.run(tasks, self.add_row, on_ready=self.workers_ready)
        self.pool.close()

    def stop(self) -> None:
        """Ctrl-C: the workers are stopped at once."""
        if self.pool:
            self.pool.terminate()

    def close(self) -> None:
        if self.bar:
            self.bar.close()
        if self.store:
            self.store.consolidate()

    def outcome(self, started: float, skipped: int, interrupted: bool) -> SweepOutcome:
        end = time.perf_counter()
        final_rows = self.store.rows if self.store else self.rows
        return SweepOutcome(sorted(final_rows, key=lambda r: (int(r["case_id"]), r["controller"])), self.ran, skipped,
                            end - started, (end - self.ready_at) if self.ready_at else None, interrupted,
                            self.workers, self.backend, self.batched)


def _batch_mode(spec: SweepSpec, store: ResultStore | None, batch: str | None) -> str:
    """The batch mode asked for (the sweep's own by default; a stored sweep takes no other)."""
    if batch is None:
        return spec.batch
    if batch != spec.batch and store is not None:
        raise ScenarioError(f"batch: {batch!r} is not the sweep's own {spec.batch!r} (its record says how rows were made)")
    return batch


def _checked_cases(spec: SweepSpec, base: Scenario, cases: list[dict] | None,
                   case_scenarios: list[Scenario] | None) -> tuple[list[dict], list[Scenario]]:
    """The cases and their scenarios, built and checked here unless the caller did."""
    if cases is None:
        cases = spec.cases()
        case_scenarios = validate_cases(spec, base, cases)
        check_controllers(spec, base)
    elif case_scenarios is None:
        case_scenarios = validate_cases(spec, base, cases)
    return cases, case_scenarios


def _worker_count(workers: int | None) -> int:
    """``--workers`` checked against :func:`max_workers`; one per core by default."""
    if workers is not None and not 1 <= workers <= max_workers():
        raise ScenarioError(f"workers: must be in [1, {max_workers()}] (4 x the {os.cpu_count() or 1} cores; got {workers})")
    return workers or os.cpu_count() or 1


def _progress_bar(spec: SweepSpec, tasks: list):
    from tqdm import tqdm

    return tqdm(total=len(tasks), unit="run", file=sys.stderr, dynamic_ncols=True, smoothing=0.1,
                desc=f"sweep {spec.scenario}")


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
    batch = _batch_mode(spec, store, batch)
    cases, case_scenarios = _checked_cases(spec, base, validated_cases, case_scenarios)
    done = store.done() if store else set()
    tasks = [(cid, ctl, case) for cid, case in enumerate(cases) for ctl in spec.controllers if (cid, ctl) not in done]
    skipped = len(store.rows) if store else 0
    run = _SweepRun(store, _worker_count(workers), _progress_bar(spec, tasks) if progress and tasks else None)
    started = time.perf_counter()
    interrupted = False
    try:
        if tasks:
            prepare_networks(base, cases, progress=_note if progress else None)
        if cluster:
            run.on_cluster(cluster, base, tasks, spec.digest())
        elif tasks:
            run.locally(base, tasks, case_scenarios, batch)
    except KeyboardInterrupt:
        interrupted = True
        run.stop()
    finally:
        run.close()
    return run.outcome(started, skipped, interrupted)
