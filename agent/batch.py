"""Many linear time-invariant cases stepped together: the sweep's fast path.

A case is batchable when everything in its loop is linear and time-invariant:
no world (host none), the linear path-frame plant (with a steering actuator:
dead time and lag only; its front-wheel angle is then a fifth plant state), the
ideal sensor, a rest start, no lateral reference, constant CAN delays, and a
controller that gives its own state
space (``state_space()``: the paper's ``pd``, ``pd+dob`` and ``pd+cdob`` with a
fixed nominal model).  The batch takes each case's closed loop from the very
objects the engine would step: the plant's ZOH matrices
(:meth:`dobdrive.agent.plants.PathFramePlant.matrices`), the controller's realisation in
its own filter states (from the same coefficients its ``step`` uses), the
road's curvature table and the crosswind zones along the road.  No second copy
of the dynamics.

Every sample, for all cases at once (cases along the last axis, numpy):

    y = x_p[3]                                   # the measurement (engine: NoHost)
    stop the cases whose |y| left the divergence limit (unstable at k Ts)
    y_m = y delayed by the sensor's N_s samples  # ring buffer
    u = C_c x_c + D_c y_m ;  x_c+ = A_c x_c + B_c y_m
    u_a = u delayed by the actuator's N_a samples
    x_p+ = A_p x_p + B_u u_a + B_rho rho(s) + B_w F_wind(s) ;  s+ = s + V Ts (compensated sum)

Only the running sums a row needs are kept (sum of y^2, max |y|, the sample
count), so memory does not grow with the run's length.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from dobdrive.agent import batch_kernel
from dobdrive.agent.batch_drives import _Drives
from dobdrive.agent.filters import DelayLine
from dobdrive.agent.plants import PathFramePlant, path_frame_matrices_many
from dobdrive.agent.road_host import NoHost
from dobdrive.agent.status import RunStatus

__all__ = ["batchable", "BatchRow", "run_batch", "CHUNK_STEPS", "KERNELS", "in_two_processes", "default_processes"]

CHUNK_STEPS = 100  # samples whose road inputs are evaluated at once (per case: curvature and wind)
FORK_MIN_RUNS = 1000  # a batch this large is split over two processes (Linux)
MAX_SHARED_GROUPS = 8  # distinct controller realisations stepped as separate shared-matrix groups
KERNELS = ("auto", "compiled", "numpy")  # the time loop: compiled when it was built (auto), or either one


def batchable(case) -> bool:
    """True when :func:`run_batch` can run this :class:`dobdrive.agent.engine.Case` exactly as the engine would."""
    if not (isinstance(case.host, NoHost) and isinstance(case.plant, PathFramePlant)):
        return False
    if case.start != "rest" or case.reference_m is not None or case.sink is not None or case.realtime_factor:
        return False
    if not (isinstance(case.actuator_delay, DelayLine) and isinstance(case.sensor_delay, DelayLine)):
        return False
    if not case.plant.actuator.linear:
        return False  # an angle or rate limit, a dead band: the engine's path
    if case.sensor is not None:
        return False  # noise, a held or lost update: the engine's path
    if _reaches_the_end_of_the_road(case):
        return False  # the engine ends the run there with a note; the batch steps on: the engine's path
    realise = getattr(case.controller, "state_space", None)
    return realise is not None and realise() is not None


def _reaches_the_end_of_the_road(case) -> bool:
    """Whether a run on an open road could reach where the engine ends it within its samples (one sample's
    advance to spare) [m]."""
    dt = case.plant.dt
    return case.speed_mps * dt * (case.steps + 1) >= case.host.end_of_road_m


def _plant_states(case) -> int:
    """4, or 5 when the actuator's lag makes the front-wheel angle a state."""
    return 5 if case.plant.steering is not None and case.plant.actuator.time_constant_s > 0.0 else 4


@dataclass
class BatchRow:
    """What a sweep row needs of one batched run (the engine's summary keys)."""

    status: str
    stable: bool
    event: str | None
    unstable_at_s: float | None
    rms_lateral_m: float | None
    max_lateral_m: float | None
    steps: int
    wall_s: float


def _realisation_key(realisation) -> tuple:
    a, b, c, d = realisation
    return (a.shape[0], a.tobytes(), np.asarray(b).tobytes(), np.asarray(c).tobytes(), float(d))


class _Group:
    """Runs stepped together: the same controller state dimension, with CAN delays or without.

    Every sample, for all runs of the group at once (runs along the last axis):

        Z = [x_c; y_m]  ->  W = M Z = [x_c+; u]        M = [[A_c, B_c], [C_c, D_c]]
        P = [x_p; u_a; rho; F]  ->  x_p+ = [A_p, B_u, B_rho, B_w] P

    When every run has the same controller realisation (a Monte Carlo over the
    car, the speed and the wind) M is one matrix and its product one BLAS
    call; otherwise each run has its own M.  The plant is each run's own.
    The measurement y = x_p[3] of every sample is kept for the chunk, and
    divergence, the sum of squares and the maximum are read from it when the
    chunk ends (a run that left its divergence limit stops counting there).
    """

    def __init__(self, cases, realisations, index, delayed: bool, chunk_steps: int, matrices) -> None:
        count = len(index)
        self.index = np.asarray(index)
        n_c = realisations[0][0].shape[0]
        self.n_c = n_c
        self.delayed = delayed
        n_p = self.n_p = _plant_states(cases[0])  # 4, or 5 with the actuator's lag (the front-wheel angle)
        plant = np.empty((n_p, n_p + 3, count))  # [A_p | B_u B_rho B_w]
        # ``matrices``: the engine's own plant objects' (Ad, Bd), discretised together for the batch (_groups)
        for j, (ad, bd) in enumerate(matrices):
            plant[:, :n_p, j], plant[:, n_p:, j] = ad, bd
        self.plant = plant

        def stacked(realisation):
            a, b, c, d = realisation
            m = np.empty((n_c + 1, n_c + 1))
            m[:n_c, :n_c], m[:n_c, n_c], m[n_c, :n_c], m[n_c, n_c] = a, np.ravel(b), np.ravel(c), d
            return m

        self.shared = len({_realisation_key(r) for r in realisations}) == 1
        if self.shared:
            self.m = stacked(realisations[0])
        else:
            self.m = np.empty((n_c + 1, n_c + 1, count))
            for j, realisation in enumerate(realisations):
                self.m[:, :, j] = stacked(realisation)
        self.steps = np.array([case.steps for case in cases])
        self.limits = np.array([case.divergence_limit_m for case in cases])
        self.uniform = bool(np.all(self.steps == self.steps[0]))
        self.active = np.ones(count, dtype=bool)
        self.ended = np.full(count, -1)
        self.sum_y2 = np.zeros(count)
        self.max_y = np.zeros(count)
        self.p, self.p_next = np.zeros((n_p + 3, count)), np.zeros((n_p + 3, count))
        self.z, self.w = np.zeros((n_c + 1, count)), np.zeros((n_c + 1, count))
        self.y = np.empty((chunk_steps, count))
        if delayed:
            self.act = np.array([case.actuator_delay.steps for case in cases])
            self.sen = np.array([case.sensor_delay.steps for case in cases])
            ring = int(max(self.act.max(), self.sen.max())) + 1
            self.ring = ring
            columns = np.arange(count)
            # flat ring index of sample k's delayed value: ((k - delay) mod ring) * count + column
            self._sen_base = (ring - self.sen) * count + columns
            self._act_base = (ring - self.act) * count + columns
            self.y_ring = np.zeros(ring * count)
            self.u_ring = np.zeros(ring * count)
            self._span = ring * count
            self._index = np.empty(count, dtype=np.int64)

    def select(self, kappa: np.ndarray, wind: np.ndarray, drive_of_run: np.ndarray):
        """This group's columns of the chunk's road inputs: (samples, runs)."""
        drives = drive_of_run[self.index]
        if len(drives) == kappa.shape[1] and np.array_equal(drives, np.arange(kappa.shape[1])):
            return kappa, wind
        return kappa[:, drives], wind[:, drives]

    def run_chunk(self, k0: int, kappa: np.ndarray, wind: np.ndarray) -> None:
        """Step ``len(kappa)`` samples from sample ``k0``."""
        n_c, n_p = self.n_c, self.n_p
        p, p_next, z, w, y_chunk = self.p, self.p_next, self.z, self.w, self.y
        plant, m, shared = self.plant, self.m, self.shared
        einsum, matmul, copyto = np.einsum, np.matmul, np.copyto
        delayed = self.delayed
        if delayed:
            count = len(self.index)
            ring_y, ring_u, span, index = self.y_ring, self.u_ring, self._span, self._index
        for i in range(len(kappa)):
            y = p[3]
            copyto(y_chunk[i], y)
            if delayed:
                k = k0 + i
                slot = (k % self.ring) * count
                ring_y[slot:slot + count] = y
                np.remainder(self._sen_base + k * count, span, out=index)
                np.take(ring_y, index, out=z[n_c])
            else:
                copyto(z[n_c], y)
            if shared:
                matmul(m, z, out=w)
            else:
                einsum("ijn,jn->in", m, z, out=w)
            if delayed:
                ring_u[slot:slot + count] = w[n_c]
                np.remainder(self._act_base + k * count, span, out=index)
                np.take(ring_u, index, out=p[n_p])
            else:
                copyto(p[n_p], w[n_c])
            copyto(p[n_p + 1], kappa[i])
            copyto(p[n_p + 2], wind[i])
            einsum("ijn,jn->in", plant, p, out=p_next[:n_p])
            p, p_next = p_next, p
            z, w = w, z
        self.p, self.p_next, self.z, self.w = p, p_next, z, w
        self._account(k0, len(kappa))

    def _account(self, k0: int, samples: int) -> None:
        """Divergence, sum of squares and maximum of the chunk's measurements."""
        y = self.y[:samples]
        magnitude = np.abs(y)
        within = magnitude <= self.limits  # False for NaN too
        counted = self.active
        if not (self.uniform and k0 + samples <= self.steps[0]):
            counted = counted[None, :] & ((k0 + np.arange(samples))[:, None] < self.steps[None, :])
        bad = ~within & counted
        if bad.any():
            diverged = bad.any(axis=0)
            first = bad[:, diverged].argmax(axis=0)
            self.ended[diverged] = k0 + first
            self.active &= ~diverged  # (an unstable run reports no RMS: its later samples need no mask)
            for state in (self.p, self.p_next, self.z, self.w):  # no overflow in the samples still to come
                state[:, diverged] = 0.0
            if self.delayed:
                self.y_ring.reshape(-1, len(self.index))[:, diverged] = 0.0
                self.u_ring.reshape(-1, len(self.index))[:, diverged] = 0.0
        if counted is self.active and self.active.all():
            self.sum_y2 += np.einsum("kn,kn->n", y, y)
            np.maximum(self.max_y, magnitude.max(axis=0), out=self.max_y)
        else:
            y_counted = np.where(counted, y, 0.0)
            self.sum_y2 += np.einsum("kn,kn->n", y_counted, y_counted)
            np.maximum(self.max_y, np.abs(y_counted).max(axis=0), out=self.max_y)

    def run_compiled(self, drive_of_run: np.ndarray, tables: tuple) -> None:
        """All samples of every run at once in the compiled loop (:func:`dobdrive.agent.batch_kernel.step_runs`);
        ``tables``: :meth:`_Drives.tables`."""
        count = len(self.index)
        plant = np.ascontiguousarray(self.plant.transpose(2, 0, 1))
        if self.shared:
            m, m_of_run = self.m[None], np.zeros(count, dtype=np.int64)
        else:
            m, m_of_run = np.ascontiguousarray(self.m.transpose(2, 0, 1)), np.arange(count)
        none = np.zeros(count, dtype=np.int64)
        act, sen = (self.act, self.sen) if self.delayed else (none, none)
        self.sum_y2, self.max_y, self.ended = batch_kernel.step_runs(
            plant, m, m_of_run, drive_of_run[self.index], self.steps, self.limits, act, sen, *tables, CHUNK_STEPS)
        self.active = self.ended < 0

    def alive(self, k: int) -> bool:
        """Whether any run still has samples from sample ``k`` on."""
        return bool(np.any(self.active & (k < self.steps)))

    def rows(self, dt: float, wall: float) -> list[BatchRow]:
        out = []
        for j in range(len(self.index)):
            if self.ended[j] >= 0:
                t = self.ended[j] * dt
                out.append(BatchRow(RunStatus.UNSTABLE, False, f"unstable at t = {t:.2f} s", float(t), None, None,
                                    int(self.ended[j]), wall))
            else:
                n = int(self.steps[j])
                out.append(BatchRow(RunStatus.OK, True, None, None, float(np.sqrt(self.sum_y2[j] / n)), float(self.max_y[j]),
                                    n, wall))
        return out


def run_batch(cases, processes: int | None = None, kernel: str = "auto") -> list[BatchRow]:
    """Run batchable cases (:func:`batchable`) together; one :class:`BatchRow` per case, in order.

    Cases may differ in everything (speed, mass, friction, wind, gains, delays,
    duration, road); runs with the same controller state dimension (and delay
    or none) are one group, and every group is stepped in the same time loop.

    ``processes``: how many processes share a large batch (default: the CPU
    count, at most 2 on Linux, where a forked child inherits the cases; 1
    elsewhere).  Every run is computed alone in its column, so the rows do not
    depend on how the batch is split.

    ``kernel``: the time loop (:data:`KERNELS`): ``auto`` runs the compiled one (:mod:`dobdrive.agent.batch_kernel`)
    when it was built and every road has a curvature table, else numpy's; ``compiled`` or ``numpy`` insist
    on one.  The two agree to rounding (1e-12 relative).
    """
    if kernel not in KERNELS:
        raise ValueError(f"batch: kernel must be one of {', '.join(KERNELS)} (got {kernel!r})")
    by_dt: dict[float, list[int]] = {}
    for index, case in enumerate(cases):
        by_dt.setdefault(case.dt, []).append(index)
    if processes is None:
        processes = default_processes()
    rows: list[BatchRow | None] = [None] * len(cases)
    for dt, members in by_dt.items():
        part = [cases[i] for i in members]
        if processes > 1 and len(part) >= FORK_MIN_RUNS:
            done = _run_forked(part, dt, kernel)
        else:
            done = _run_same_dt(part, dt, kernel)
        for index, row in zip(members, done):
            rows[index] = row
    return rows


def default_processes() -> int:
    """How many processes share a large batch: the CPU count, at most 2, on Linux (fork); 1 elsewhere."""
    return min(2, os.cpu_count() or 1) if _can_fork() else 1


def _can_fork() -> bool:
    return sys.platform.startswith("linux") and hasattr(os, "fork")


def _run_forked(cases, dt: float, kernel: str) -> list[BatchRow]:
    """Half of the runs in a forked child, half here."""
    half = len(cases) // 2
    if half % 2:
        half += 1  # keep a case's controllers (adjacent runs) together: they share their road inputs
    mine, theirs = cases[:half], cases[half:]
    rows, value = in_two_processes(lambda: _run_same_dt(mine, dt, kernel), lambda: _run_same_dt(theirs, dt, kernel))
    return rows + value


def in_two_processes(here, there):
    """``(here(), there())``, ``there`` computed in a forked child (Linux) at the same time; its result comes
    back pickled through a pipe, an exception it raises is raised here."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: compute, send, leave without running the parent's cleanup
        status = 0
        try:
            os.close(read_end)
            try:
                payload = pickle.dumps(("value", there()))
            except Exception as exc:  # noqa: BLE001 - re-raised in the parent
                payload = pickle.dumps(("error", exc))
            with os.fdopen(write_end, "wb") as pipe:
                pipe.write(payload)
        except BaseException:  # noqa: BLE001 - Ctrl-C, SIGTERM: the parent reports it
            status = 1
        finally:
            os._exit(status)
    os.close(write_end)
    try:
        mine = here()
        with os.fdopen(read_end, "rb") as pipe:
            data = pipe.read()
    except BaseException:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(pid, 0)
        raise
    os.waitpid(pid, 0)
    if not data:
        raise RuntimeError("batch: the forked half ended without its result")
    kind, value = pickle.loads(data)
    if kind == "error":
        raise value
    return mine, value


def _run_same_dt(cases, dt: float, kernel: str) -> list[BatchRow]:
    """Every run of one sample time ``dt`` [s], in its group (:func:`_groups`), in the loop ``kernel`` says."""
    started = time.perf_counter()
    realisations = [case.controller.state_space() for case in cases]
    horizon = max(case.steps for case in cases)
    groups = _groups(cases, realisations, min(CHUNK_STEPS, horizon))
    drives = _Drives(cases, dt)
    tables = _compiled_tables(drives, kernel)
    if tables is not None:
        for group in groups:
            group.run_compiled(drives.of_run, tables)
    else:
        _run_numpy(groups, drives, horizon)
    wall = (time.perf_counter() - started) / max(len(cases), 1)
    rows: list[BatchRow | None] = [None] * len(cases)
    for group in groups:
        for j, row in zip(group.index, group.rows(dt, wall)):
            rows[j] = row
    return rows


def _groups(cases, realisations, chunk_steps: int) -> list[_Group]:
    """The runs stepped together: one layout per (controller state dimension, CAN delays or none, plant states),
    split by controller realisation (:func:`_by_realisation`)."""
    layout: dict[tuple, list[int]] = {}
    for j, (case, realisation) in enumerate(zip(cases, realisations)):
        delayed = case.actuator_delay.steps > 0 or case.sensor_delay.steps > 0
        layout.setdefault((realisation[0].shape[0], delayed, _plant_states(case)), []).append(j)
    groups = []
    keys: dict[int, tuple] = {}  # id of a realisation -> its key (controllers share memoised realisations)
    # every plant's matrices at once: a case's controllers drive one car, discretised once for all its groups
    matrices = path_frame_matrices_many([case.plant for case in cases], [case.speed_mps for case in cases])
    for (_, delayed, _), index in layout.items():
        for part in _by_realisation(index, realisations, keys):
            groups.append(_Group([cases[j] for j in part], [realisations[j] for j in part], part, delayed,
                                 chunk_steps, [matrices[j] for j in part]))
    return groups


def _by_realisation(index: list[int], realisations, keys: dict[int, tuple]) -> list[list[int]]:
    """The runs ``index`` of one layout as groups: a few distinct controllers, one shared product each
    (:data:`MAX_SHARED_GROUPS` at most); many, one group with a product per run.  ``keys`` memoises each
    realisation's key by its id."""
    distinct: dict[tuple, list[int]] = {}
    for j in index:
        key = keys.get(id(realisations[j]))
        if key is None:
            key = keys[id(realisations[j])] = _realisation_key(realisations[j])
        distinct.setdefault(key, []).append(j)
    return list(distinct.values()) if len(distinct) <= MAX_SHARED_GROUPS else [index]


def _compiled_tables(drives: _Drives, kernel: str) -> tuple | None:
    """The drives' tables for the compiled loop (:meth:`_Drives.tables`), or None for the numpy loop: ``auto``
    takes the compiled one when it was built and every road has a curvature table; ``compiled`` insists."""
    tables = drives.tables() if kernel == "compiled" or (kernel == "auto" and batch_kernel.available()) else None
    if tables is None and kernel == "compiled":
        raise ValueError("batch: the compiled loop needs roads with a curvature table")
    return tables


def _run_numpy(groups, drives: _Drives, horizon: int) -> None:
    """The numpy time loop: every group one chunk of samples after the other."""
    alive = list(groups)
    starts = list(range(0, horizon, CHUNK_STEPS))
    # The next chunk's road inputs are looked up in a second thread while this chunk is stepped (numpy
    # releases the GIL in both); the results do not depend on the overlap.
    with ThreadPoolExecutor(max_workers=1) as lookups, np.errstate(over="ignore", invalid="ignore"):
        upcoming = lookups.submit(drives.chunk, min(CHUNK_STEPS, horizon))
        for n, k0 in enumerate(starts):
            samples = min(CHUNK_STEPS, horizon - k0)
            kappa, wind = upcoming.result()
            if n + 1 < len(starts):
                upcoming = lookups.submit(drives.chunk, min(CHUNK_STEPS, horizon - starts[n + 1]))
            for group in alive:  # (a diverging run overflows before its chunk ends: errstate)
                group.run_chunk(k0, *group.select(kappa, wind, drives.of_run))
            alive = [group for group in alive if group.alive(k0 + samples)]
            if not alive:
                upcoming.cancel()
                break
