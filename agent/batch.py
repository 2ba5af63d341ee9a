"""Many linear time-invariant cases stepped together: the sweep's fast path.

A case is batchable when everything in its loop is linear and time-invariant:
no world (host none), the linear path-frame plant, a rest start, no lateral
reference, constant CAN delays, and a controller that gives its own state
space (``state_space()``: the paper's ``pd``, ``pd+dob`` and ``pd+cdob`` with a
fixed nominal model).  The batch takes each case's closed loop from the very
objects the engine would step: the plant's ZOH matrices
(:meth:`agent.plants.PathFramePlant.matrices`), the controller's realisation in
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

import time
from dataclasses import dataclass

import numpy as np

from agent.engine import NoHost
from agent.filters import DelayLine
from agent.plants import PathFramePlant

__all__ = ["batchable", "BatchRow", "run_batch", "CHUNK_STEPS"]

CHUNK_STEPS = 500  # samples whose road inputs are evaluated at once (per case: curvature and wind)


def batchable(case) -> bool:
    """True when :func:`run_batch` can run this :class:`agent.engine.Case` exactly as the engine would."""
    if not (isinstance(case.host, NoHost) and isinstance(case.plant, PathFramePlant)):
        return False
    if case.start != "rest" or case.reference_m is not None or case.sink is not None or case.realtime_factor:
        return False
    if not (isinstance(case.actuator_delay, DelayLine) and isinstance(case.sensor_delay, DelayLine)):
        return False
    realise = getattr(case.controller, "state_space", None)
    return realise is not None and realise() is not None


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


def _curvature(road, s: np.ndarray) -> np.ndarray:
    """The road's curvature at arc lengths ``s``, read as the engine's scalar lookups read it."""
    table = getattr(road, "curvature_table", None)
    return table().at_array(s) if table is not None else np.asarray(road.curvature_at(s), dtype=float)


class _Drives:
    """The distinct drives of a batch: road, zone layout and forces, speed.  Runs that share a drive (a case's
    controllers) share its arc lengths, curvature and wind, which are looked up once per drive."""

    def __init__(self, cases, dt: float) -> None:
        keys: dict = {}
        self.of_run = np.empty(len(cases), dtype=np.int64)
        self.members: list[tuple] = []
        for j, case in enumerate(cases):
            zones = case.host.zones
            key = (_key(case.road), zones.edges, zones.lap_m, zones.forces, case.speed_mps)
            if key not in keys:
                keys[key] = len(keys)
                self.members.append((case.road, zones, case.speed_mps))
            self.of_run[j] = keys[key]
        count = len(self.members)
        self.ds = np.array([speed * dt for _, _, speed in self.members])
        self.s = np.zeros(count)
        self._carry = np.zeros(count)
        roads: dict = {}
        layouts: dict = {}
        width = max(len(zones.forces) for _, zones, _ in self.members)
        self.forces = np.zeros((count, width + 1))  # column 0: outside every zone
        for d, (road, zones, _) in enumerate(self.members):
            roads.setdefault(_key(road), (road, []))[1].append(d)
            layouts.setdefault((zones.edges, zones.lap_m), (zones, []))[1].append(d)
            if zones.active:
                self.forces[d, 1:1 + len(zones.forces)] = zones.forces
        self.roads = [(road, np.array(members)) for road, members in roads.values()]
        self.layouts = [(zones, np.array(members)) for zones, members in layouts.values() if zones.active]

    def chunk(self, samples: int) -> tuple[np.ndarray, np.ndarray]:
        """Curvature and wind of every drive for the next ``samples`` samples: arrays (drives, samples)."""
        count = len(self.members)
        s_chunk = np.empty((count, samples))  # one drive per row: its lookups run along memory
        s, carry, ds = self.s, self._carry, self.ds
        for i in range(samples):  # the engine's compensated sum of V Ts
            s_chunk[:, i] = s
            increment = ds - carry
            total = s + increment
            carry = (total - s) - increment
            s = total
        self.s, self._carry = s, carry
        kappa = np.empty_like(s_chunk)
        wind = np.zeros_like(s_chunk)
        for road, members in self.roads:
            kappa[members] = _curvature(road, s_chunk[members])
        for zones, members in self.layouts:
            segment = zones.segments(s_chunk[members]) + 1  # 0: before the first edge
            wind[members] = np.take_along_axis(self.forces[members], segment, axis=1)
        return kappa, wind


def _key(road):
    try:
        hash(road)
        return ("value", road)
    except TypeError:
        return ("object", id(road))


class _Group:
    """Runs with the same controller state dimension, stepped together.

    ``fused``: no CAN delay in any run, so plant and controller are one closed
    loop, X = [x_p; x_c], X+ = A_cl X + E_k (one product per sample); otherwise
    plant and controller are stepped apart with ring buffers for the delays.
    """

    def __init__(self, cases, realisations, index, fused: bool) -> None:
        count = len(index)
        self.index = np.asarray(index)
        n_c = realisations[0][0].shape[0]
        self.fused = fused
        self.n_c = n_c
        a_p = np.empty((4, 4, count))
        b_p = np.empty((4, 3, count))
        a_c = np.empty((n_c, n_c, count))
        b_c = np.empty((n_c, count))
        c_c = np.empty((n_c, count))
        d_c = np.empty(count)
        for j, (case, (a, b, c, d)) in enumerate(zip(cases, realisations)):
            ad, bd = case.plant.matrices(case.speed_mps)  # the engine's own plant object
            a_p[:, :, j], b_p[:, :, j] = ad, bd
            a_c[:, :, j], b_c[:, j], c_c[:, j], d_c[j] = a, b, c, d
        self.b_road = b_p[:, 1]  # (4, N): the curvature's column
        self.b_wind = b_p[:, 2]
        self.steps = np.array([case.steps for case in cases])
        self.limits = np.array([case.divergence_limit_m for case in cases])
        self.smallest_limit = float(self.limits.min())
        self.masked = not bool(np.all(self.steps == self.steps[0]))
        self.active = np.ones(count, dtype=bool)
        self.ended = np.full(count, -1)
        self.sum_y2 = np.zeros(count)
        self.max_y = np.zeros(count)
        n = 4 + n_c
        if fused:
            # u = C_c x_c + D_c y, y = x_p[3]: A_cl = [[A_p + B_u D_c e3', B_u C_c], [B_c e3', A_c]]
            a = np.zeros((n, n, count))
            b_u = b_p[:, 0]
            a[:4, :4] = a_p
            a[:4, 3] += b_u * d_c
            a[:4, 4:] = b_u[:, None, :] * c_c[None, :, :]
            a[4:, 3] = b_c
            a[4:, 4:] = a_c
            self.a = a
            self.x = np.zeros((n, count))
        else:
            self.a_p, self.b_u = a_p, np.ascontiguousarray(b_p[:, 0])
            self.a_c, self.b_c, self.c_c, self.d_c = a_c, b_c, c_c, d_c
            self.act = np.array([case.actuator_delay.steps for case in cases])
            self.sen = np.array([case.sensor_delay.steps for case in cases])
            self.ring = int(max(self.act.max(), self.sen.max())) + 1
            self.u_ring = np.zeros((self.ring, count))
            self.y_ring = np.zeros((self.ring, count))
            self.columns = np.arange(count)
            self.x_p = np.zeros((4, count))
            self.x_c = np.zeros((n_c, count))

    def exogenous(self, kappa: np.ndarray, wind: np.ndarray, drive_of_run: np.ndarray) -> np.ndarray:
        """B_rho rho + B_w F of every sample of a chunk: (samples, 4, N) so that one sample is one slice."""
        drives = drive_of_run[self.index]
        return np.ascontiguousarray((self.b_road[:, :, None] * kappa[drives][None] +
                                     self.b_wind[:, :, None] * wind[drives][None]).transpose(2, 0, 1))

    def step(self, k: int, e_k: np.ndarray) -> bool:
        """One sample; False when every run has ended."""
        y = (self.x[3] if self.fused else self.x_p[3]).copy()
        running = None
        if self.masked or not (np.max(np.abs(y)) <= self.smallest_limit):
            running = self.active & (k < self.steps)
            diverged = running & ~(np.abs(y) <= self.limits)
            if diverged.any():
                self.ended[diverged] = k
                self.active &= ~diverged
                running &= ~diverged
            self.masked = True
            if not running.any():
                return bool(self.active.any()) and k < int(self.steps[self.active].max())
            y = np.where(running, y, 0.0)
        if self.fused:
            x_next = np.einsum("ijn,jn->in", self.a, self.x)
            x_next[:4] += e_k
            self.x = x_next if running is None else np.where(running, x_next, self.x)
        else:
            slot = k % self.ring
            self.y_ring[slot] = y
            sen, act = self.sen, self.act
            y_m = np.where(k >= sen, self.y_ring[(k - sen) % self.ring, self.columns], 0.0) if sen.any() else y
            u = np.einsum("in,in->n", self.c_c, self.x_c) + self.d_c * y_m
            x_c = np.einsum("ijn,jn->in", self.a_c, self.x_c) + self.b_c * y_m
            self.u_ring[slot] = u
            u_a = np.where(k >= act, self.u_ring[(k - act) % self.ring, self.columns], 0.0) if act.any() else u
            x_p = np.einsum("ijn,jn->in", self.a_p, self.x_p) + self.b_u * u_a + e_k
            if running is None:
                self.x_c, self.x_p = x_c, x_p
            else:
                self.x_c = np.where(running, x_c, self.x_c)
                self.x_p = np.where(running, x_p, self.x_p)
        magnitude = np.abs(y)
        if running is None:
            self.sum_y2 += y * y
            np.maximum(self.max_y, magnitude, out=self.max_y)
        else:
            self.sum_y2 += np.where(running, y * y, 0.0)
            np.maximum(self.max_y, np.where(running, magnitude, 0.0), out=self.max_y)
        return True

    def rows(self, dt: float, wall: float) -> list[BatchRow]:
        out = []
        for j in range(len(self.index)):
            if self.ended[j] >= 0:
                t = self.ended[j] * dt
                out.append(BatchRow("unstable", False, f"unstable at t = {t:.2f} s", float(t), None, None,
                                    int(self.ended[j]), wall))
            else:
                n = int(self.steps[j])
                out.append(BatchRow("ok", True, None, None, float(np.sqrt(self.sum_y2[j] / n)), float(self.max_y[j]),
                                    n, wall))
        return out


def run_batch(cases) -> list[BatchRow]:
    """Run batchable cases (:func:`batchable`) together; one :class:`BatchRow` per case, in order.

    Cases may differ in everything (speed, mass, friction, wind, gains, delays,
    duration, road); runs with the same controller state dimension (and delay
    or none) are one group, and every group is stepped in the same time loop.
    """
    by_dt: dict[float, list[int]] = {}
    for index, case in enumerate(cases):
        by_dt.setdefault(case.dt, []).append(index)
    rows: list[BatchRow | None] = [None] * len(cases)
    for dt, members in by_dt.items():
        for index, row in zip(members, _run_same_dt([cases[i] for i in members], dt)):
            rows[index] = row
    return rows


def _run_same_dt(cases, dt: float) -> list[BatchRow]:
    started = time.perf_counter()
    realisations = [case.controller.state_space() for case in cases]
    layout: dict[tuple, list[int]] = {}
    for j, (case, realisation) in enumerate(zip(cases, realisations)):
        fused = case.actuator_delay.steps == 0 and case.sensor_delay.steps == 0
        layout.setdefault((realisation[0].shape[0], fused), []).append(j)
    groups = [_Group([cases[j] for j in index], [realisations[j] for j in index], index, fused)
              for (_, fused), index in layout.items()]
    drives = _Drives(cases, dt)
    horizon = max(case.steps for case in cases)
    alive = list(groups)
    for chunk_start in range(0, horizon, CHUNK_STEPS):
        chunk = min(CHUNK_STEPS, horizon - chunk_start)
        kappa, wind = drives.chunk(chunk)
        inputs = [group.exogenous(kappa, wind, drives.of_run) for group in alive]
        for i in range(chunk):
            k = chunk_start + i
            still = []
            for group, e in zip(alive, inputs):
                if group.step(k, e[i]):
                    still.append((group, e))
            if len(still) != len(alive):
                alive = [g for g, _ in still]
                inputs = [e for _, e in still]
            if not alive:
                break
        if not alive:
            break
    wall = (time.perf_counter() - started) / max(len(cases), 1)
    rows: list[BatchRow | None] = [None] * len(cases)
    for group in groups:
        for j, row in zip(group.index, group.rows(dt, wall)):
            rows[j] = row
    return rows
