"""Where a sweep's engine runs happen: local worker processes (:class:`LocalPool`) or a Dask cluster.

Local backend: one process per worker (libsumo holds one simulation per
process), started with ``spawn`` so that no worker inherits a libsumo state,
each fed one run at a time over a pipe.  A worker that dies is replaced; its run
is retried once and then written as an error row.  Dask backend: the same runs
are submitted to a ``distributed`` scheduler whose workers have dobdrive
installed.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios.config import Scenario
from dobdrive.scenarios.sweep.rows import _first_line, error_row, execute

__all__ = ["LocalPool", "connect_cluster", "run_on_cluster"]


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


@dataclass
class _Dispatch:
    """The state of one :meth:`LocalPool.run`: the runs still to hand out and those handed out."""

    queue: list  # the tasks still to run, the next one last
    on_row: Callable[[dict], None]
    on_ready: Callable[[], None] | None
    tries: dict = field(default_factory=dict)  # (case_id, controller) -> times its worker died
    running: int = 0  # tasks handed to a worker and not finished
    ready_reported: bool = False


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
        """Run ``tasks`` [(case_id, controller, params)], calling ``on_row(row)`` as each finishes.

        ``on_ready()`` is called once, when every worker has started up.
        """
        from multiprocessing.connection import wait

        state = _Dispatch(list(tasks)[::-1], on_row, on_ready)
        while state.queue or state.running:
            handles = {}
            for worker in self.workers:
                handles[worker["conn"]] = worker
                handles[worker["process"].sentinel] = worker
            for handle in wait(list(handles)):
                worker = handles[handle]
                if worker in self.workers:
                    self._serve(worker, handle, state)

    def _serve(self, worker: dict, handle, state: _Dispatch) -> None:
        """What ``worker`` has to say (``handle`` is ready): it is ready, a row, or it died."""
        message = None
        if handle is worker["conn"] or worker["conn"].poll():
            try:
                message = worker["conn"].recv()
            except (EOFError, OSError):
                message = None
        if message is None:
            self._replace(worker, state)
            return
        kind, payload = message
        if kind == "ready":
            worker["ready"] = True
            if state.on_ready and not state.ready_reported and all(w["ready"] for w in self.workers):
                state.ready_reported = True
                state.on_ready()
        elif kind == "row":
            worker["task"] = None
            state.running -= 1
            state.on_row(payload)
        self._feed(worker, state)

    def _replace(self, worker: dict, state: _Dispatch) -> None:
        """The worker died: retry its run once in a new worker, then write it as an error row."""
        task = worker["task"]
        self.workers.remove(worker)
        worker["process"].join(timeout=1)
        code = worker["process"].exitcode
        if task is not None:
            state.running -= 1
            key = (task[0], task[1])
            state.tries[key] = state.tries.get(key, 0) + 1
            if state.tries[key] >= 2:
                state.on_row(error_row(self.base, *task, f"WorkerDied: worker process exited with code {code} twice"))
            else:
                state.queue.append(task)
        self._start()

    @staticmethod
    def _feed(worker: dict, state: _Dispatch) -> None:
        """The next task to ``worker`` if it is ready and idle."""
        if state.queue and worker["ready"] and worker["task"] is None:
            task = state.queue.pop()
            worker["task"] = task
            worker["conn"].send(task)
            state.running += 1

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
        raise ScenarioError("cluster: Dask is not installed (pip install distributed, or install dobdrive with its "
                            "[cluster] extra)") from None
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioError(f"cluster: cannot reach a Dask scheduler at {address!r} ({reason})") from None


def run_on_cluster(client, base: Scenario, tasks, on_row, digest: str) -> None:
    """Run ``tasks`` [(case_id, controller, params)] on the cluster of ``client``, ``on_row(row)`` as each finishes.

    A task the cluster loses (a killed worker) is a row with its error.
    """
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
