"""The drives of a batch (:class:`_Drives`): the road inputs every batched run needs, looked up once per drive.

A drive is a road, a crosswind zone layout with its forces, and a speed; runs that share one (a case's
controllers) share its arc lengths (the engine's compensated sum of V Ts), curvature and wind.  The numpy
loop takes them a chunk of samples at a time (:meth:`_Drives.chunk`), the compiled loop as flat tables
(:meth:`_Drives.tables`).
"""

from __future__ import annotations

import numpy as np

from dobdrive.agent.road import wrap_lap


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
        forces = np.zeros((count, width + 1))  # column 0: outside every zone
        for d, (road, zones, _) in enumerate(self.members):
            roads.setdefault(_key(road), (road, []))[1].append(d)
            layouts.setdefault((zones.edges, zones.lap_m), (zones, []))[1].append(d)
            if zones.active:
                forces[d, 1:1 + len(zones.forces)] = zones.forces
        self.roads = [(key, road, _members(m, count)) for key, (road, m) in roads.items()]
        # per layout: its drives, where each drive's force row starts in the flat force table, and its road
        # when the layout's drives are exactly that road's drives (then the wrapped arc lengths are shared)
        by_road = {key: m for key, (_, m) in roads.items()}
        self.layouts = []
        self._whole_road = set()
        for zones, m in layouts.values():
            if not zones.active:
                continue
            road_key = _key(self.members[m[0]][0])
            if by_road.get(road_key) == m and zones.lap_m == float(self.members[m[0]][0].length_m):
                self._whole_road.add(road_key)
            self.layouts.append((zones, _members(m, count), np.asarray(m) * (width + 1), road_key))
        self._forces = forces.ravel()

    def tables(self) -> tuple | None:
        """The drives as the compiled loop reads them (:func:`dobdrive.agent.batch_kernel.step_runs`: roads, tables,
        zones, edges, forces), or None when a road has no curvature table (the numpy loop's lookups)."""
        roads, zones = np.zeros((len(self.members), 5)), np.zeros((len(self.members), 3))
        tables, starts, edges, forces = [], {}, [], []
        for d, (road, layout, _) in enumerate(self.members):
            table = getattr(road, "curvature_table", None)
            if table is None:
                return None
            values, last, inverse = table().arrays()
            key = _key(road)
            if key not in starts:
                starts[key] = sum(len(v) for v in tables)
                tables.append(values)
            roads[d] = (self.ds[d], float(road.length_m) if road.closed else 0.0, starts[key], last, inverse)
            if layout.active:
                zones[d] = (layout.lap_m or 0.0, len(edges), len(layout.edges))
                edges.extend(layout.edges)
                forces.extend(layout.forces)
        return roads, np.concatenate(tables), zones, np.array(edges, dtype=float), np.array(forces, dtype=float)

    def chunk(self, samples: int) -> tuple[np.ndarray, np.ndarray]:
        """Curvature and wind of every drive for the next ``samples`` samples: arrays (samples, drives)."""
        count = len(self.members)
        s_chunk = np.empty((samples, count))  # one sample per row: a row is what every run needs at that step
        s, carry, ds = self.s, self._carry, self.ds
        increment = np.empty(count)
        total = np.empty(count)
        for i in range(samples):  # the engine's compensated sum of V Ts
            s_chunk[i] = s
            np.subtract(ds, carry, out=increment)
            np.add(s, increment, out=total)
            carry = (total - s) - increment
            s, total = total, s
        self.s, self._carry = s.copy(), carry
        s_after = None  # each sample's end arc length, for roads with kinks (their turn over the sample)
        kappa = np.empty_like(s_chunk)
        wind = np.zeros_like(s_chunk)
        wrapped = {}  # road key -> s modulo its loop length, shared by its curvature and zone lookups
        for key, road, members in self.roads:
            table = getattr(road, "curvature_table", None)
            s = s_chunk[:, members]
            if table is None and hasattr(road, "step_curvatures"):
                if s_after is None:
                    s_after = np.vstack([s_chunk[1:], self.s[None, :]])
                kappa[:, members] = road.step_curvatures(s, s_after[:, members])
            elif table is None:
                kappa[:, members] = np.asarray(road.curvature_at(s), dtype=float)
            elif road.closed:
                x = wrap_lap(s, float(road.length_m))
                wrapped[key] = x
                kappa[:, members] = table().at_array(x, wrapped=True)
            else:
                kappa[:, members] = table().at_array(s)
        for zones, members, offsets, key in self.layouts:
            x = wrapped.get(key) if zones.lap_m is not None else None
            if x is not None and x.shape[1] == len(offsets) and key in self._whole_road:
                segment = zones.segments(x, wrapped=True)
            else:
                segment = zones.segments(s_chunk[:, members])
            segment += offsets + 1  # column 0 of a force row: before the first edge
            wind[:, members] = np.take(self._forces, segment)
        return kappa, wind


def _members(indices, count: int):
    """A column selector for drive indices: a slice when they are all drives in order (no copy)."""
    if len(indices) == count and indices[0] == 0 and indices[-1] == count - 1:
        return slice(None)
    return np.asarray(indices)


def _key(road):
    try:
        hash(road)
        return ("value", road)
    except TypeError:
        return ("object", id(road))
