"""Robust digital PD design in the parameter space (paper Section V).

The controller is ``C(z) = kp + kd' (1 - z^-1)`` with ``kd' = kd`` (form
``backward``) or ``kd' = kd / Ts`` (form ``backward-ts``).  Because C is affine in
(kd, kp), every point condition on the loop ``L = C G`` at one frequency is a
*linear* equation in (kd, kp): with ``q = 1 - exp(-j w Ts)`` and a target value
``c`` of ``C(exp(j w Ts))``,

    kd' = Im(c) / Im(q),        kp = Re(c) - kd' Re(q).

Sweeping the frequency maps the boundaries into the (kd, kp) plane
(boundary mapping, as in Ackermann's parameter space approach and the paper's
ref. [21]):

* stability: real-root crossings at z = 1 (``kp N(1) = -D(1)``) and z = -1
  (``kp + 2 kd' = -D(-1)/N(-1)``), and complex crossings ``c = -1/G``;
* phase margin equal to ``PM``: ``c = -exp(j PM) / G``;
* mixed sensitivity ``|W_S S| + |W_T T| = 1``: for each frequency the set of loop
  values ``L = r exp(j phi)`` on the boundary solves
  ``(|W_T|^2 - 1) r^2 + 2 (|W_S||W_T| - cos phi) r + |W_S|^2 - 1 = 0``; its image
  under the same affine map is one closed curve per frequency, and the
  admissible set is the intersection over frequency of the sets these curves bound.

The stability and phase-margin curves cut the plane into cells; each cell is
classified once at one interior point (closed-loop roots and the loop's
frequency response), which is the parameter space method's region test, not a
grid search.  Nothing here simulates, and the regions need no python-control
(it derives the plants; the tests use it as the independent check).

With a steering actuator (:func:`box_plants` ``actuator=``) every plant is
``G_A(z) = ZOH{G(s) / (tau s + 1)} z^-N`` (:func:`dobdrive.agent.discretize.zoh_with_actuator`):
the lag discretised with the car, the dead time as N whole samples of pure
delay (exactly, no Pade approximation).  The method needs nothing else: the
boundaries are mapped from ``G_A(e^{j w Ts})`` as before.  The actuator's angle
and rate limits and its dead band are nonlinear and do not enter.
``actuator_box`` adds the lag and the dead time as box dimensions: the
(speed, mass) vertices crossed with every (min, max) combination of them.

If no PD meets every constraint, :func:`relaxed_suggestion` relaxes them in
the order of :data:`RELAXATION_ORDER` and says which it dropped; if no PD in
the window stabilises every plant, :func:`stabilisation_evidence` gives the
plant and the smallest closed-loop spectral radius a PD in the window reaches.

This module maps the regions, suggests and relaxes; its parts live beside it, every name importable from
here: the spec and its weights (:mod:`dobdrive.agent.design_spec`), the loop at one frequency and the
boundary curves (:mod:`dobdrive.agent.design_frequency`), the plants of the box
(:mod:`dobdrive.agent.design_box`) and the evidence when nothing stabilises
(:mod:`dobdrive.agent.design_evidence`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

# the design's parts (see the module's docstring), every name importable from here as before
from dobdrive.agent.design_box import (ACTUATOR_BOX_FIELDS, actuator_plants, actuator_variants, box_plants,
                                       parse_actuator_box)
from dobdrive.agent.design_evidence import min_spectral_radius, stabilisation_evidence
from dobdrive.agent.design_frequency import (BoundaryCurves, PointReport, _kd_scale, boundary_curves,
                                             closed_loop_roots, controller_value, evaluate_point, frequency_grid,
                                             is_stable, loop_response, map_controller_value, mixed_sensitivity,
                                             mixed_sensitivity_sets, phase_margin, weight_magnitudes)
from dobdrive.agent.design_spec import (DEFAULT_FREQUENCIES, DEFAULT_PM_RANGE_DEG, DEFAULT_WS, DEFAULT_WT, DesignSpec,
                                        Weight, check_plant)
from dobdrive.agent.discretize import DiscreteTF
from dobdrive.agent.errors import DesignError

DEFAULT_PM_STEP_DEG = 5.0
RELAXATION_ORDER = (
    "mixed sensitivity",  # 1. drop |W_S S| + |W_T T| < 1
    "phase-margin lower bound",  # 2. lower the PM range's lower bound by pm_step_deg at a time, down to 0 deg
    "phase margin",  # 3. stability alone
)


# ---------------------------------------------------------------------------
# Regions


@dataclass
class PlantRegion:
    """The admissible sets of one plant inside the design window (shapely geometries)."""

    name: str
    plant: DiscreteTF
    curves: BoundaryCurves
    stable: object
    phase_margin: object  # stable and PM within range
    mixed_sensitivity: object  # |W_S S| + |W_T T| < 1 (stable part)
    mixed_sensitivity_infeasible: bool
    admissible: object  # all three


@dataclass
class DesignResult:
    """The parameter-space design over a set of plants."""

    spec: DesignSpec
    window: tuple[float, float, float, float]
    plants: list[PlantRegion]
    stable: object  # intersection over plants
    phase_margin: object
    mixed_sensitivity: object
    admissible: object
    elapsed_s: float

    def region(self, constraint: str):
        return {"stable": self.stable, "phase_margin": self.phase_margin,
                "mixed_sensitivity": self.mixed_sensitivity, "admissible": self.admissible}[constraint]


def _cells(lines, window):
    """Polygonise boundary polylines together with the window frame."""
    import shapely

    kd0, kd1, kp0, kp1 = window
    box = shapely.box(kd0, kp0, kd1, kp1)
    geoms = [shapely.LineString(line) for line in lines if len(line) >= 2]
    geoms = [g for g in shapely.intersection(geoms, box) if not g.is_empty] if geoms else []
    geoms.append(box.exterior)
    noded = shapely.union_all(geoms)
    return list(shapely.get_parts(shapely.polygonize(shapely.get_parts(noded)))), box


def _finite_curve(curve: np.ndarray, window) -> list[np.ndarray]:
    """Split a mapped curve where it leaves a generous frame (poles of the map)."""
    kd0, kd1, kp0, kp1 = window
    span = max(kd1 - kd0, kp1 - kp0) * 50.0
    ok = np.all(np.isfinite(curve), axis=1) & (np.abs(curve[:, 0]) < span + abs(kd0) + abs(kd1)) & (
        np.abs(curve[:, 1]) < span + abs(kp0) + abs(kp1))
    pieces, start = [], None
    for i, flag in enumerate(ok):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start >= 2:
                pieces.append(curve[start:i])
            start = None
    if start is not None and len(curve) - start >= 2:
        pieces.append(curve[start:])
    return pieces


def _extend_ends(piece: np.ndarray, window) -> np.ndarray:
    """Prolong both ends of a polyline straight out of the window.

    A curve that ends inside the window (a frequency-grid end, an asymptote into
    a corner) would leave a dangling edge that bounds no cell.  Extra edges only
    split cells further, and every cell is classified by its own point test, so
    prolonging is safe.
    """
    kd0, kd1, kp0, kp1 = window
    length = 10.0 * math.hypot(kd1 - kd0, kp1 - kp0)
    ends = []
    for tip, before in ((piece[0], piece[1]), (piece[-1], piece[-2])):
        direction = tip - before
        norm = math.hypot(*direction)
        ends.append(tip + direction / norm * length if norm > 0 else tip)
    return np.vstack([ends[0], piece, ends[1]])


def _polygons(rings):
    """Valid shapely polygons from rings of possibly different lengths (vectorised per length)."""
    import shapely

    by_length: dict[int, list[np.ndarray]] = {}
    for ring in rings:
        by_length.setdefault(len(ring), []).append(ring)
    parts = [shapely.polygons(np.asarray(group)) for group in by_length.values()]
    return shapely.make_valid(np.concatenate(parts))


def plant_region(name: str, plant: DiscreteTF, spec: DesignSpec, window, omega_rps=None,
                 mixed_sensitivity: bool = True) -> PlantRegion:
    """Admissible sets of one plant in ``window = (kd_min, kd_max, kp_min, kp_max)``.

    ``mixed_sensitivity=False`` skips that constraint (its region and the admissible one are then empty):
    the relaxation steps that no longer ask for it.
    """
    import shapely

    check_plant(plant, name)
    if omega_rps is None:
        omega_rps = frequency_grid(plant.dt, spec.n_frequencies, spec.min_frequency_rps)
    curves = boundary_curves(plant, spec, omega_rps, window)
    lines = [line for line in curves.stability if len(line) == 2]  # the z = +-1 lines
    for curve in curves.stability + [curves.pm_min, curves.pm_max]:
        if len(curve) > 2:
            lines.extend(_extend_ends(piece, window) for piece in _finite_curve(curve, window))
    cells, box = _cells(lines, window)
    stable_cells, pm_cells = _classified_cells(cells, plant, spec)
    empty = shapely.Polygon()
    stable = shapely.union_all(stable_cells) if stable_cells else empty
    pm_region = shapely.union_all(pm_cells) if pm_cells else empty
    if not mixed_sensitivity:
        return PlantRegion(name, plant, curves, stable, pm_region, empty, False, empty)
    ms_region, infeasible = _mixed_sensitivity_region(plant, spec, omega_rps, box, stable)
    admissible = shapely.intersection(pm_region, ms_region)
    return PlantRegion(name, plant, curves, stable, pm_region, ms_region, infeasible, admissible)


def _classified_cells(cells, plant: DiscreteTF, spec: DesignSpec) -> tuple[list, list]:
    """(stable cells, cells also within the phase-margin range): each cell judged at one interior point, its
    closed-loop roots and its phase margin on a dense grid (the parameter space method's region test)."""
    stable_cells, pm_cells = [], []
    pm_lo, pm_hi = spec.pm_range_deg
    dense = frequency_grid(plant.dt, max(spec.n_frequencies, 4000), spec.min_frequency_rps * 0.1)
    for cell in cells:
        point = cell.representative_point()
        if not is_stable(plant, point.x, point.y, spec.pd_form):
            continue
        stable_cells.append(cell)
        pm, _ = phase_margin(loop_response(plant, point.x, point.y, spec.pd_form, dense), dense)
        if pm_lo <= pm <= pm_hi:
            pm_cells.append(cell)
    return stable_cells, pm_cells


def _mixed_sensitivity_region(plant: DiscreteTF, spec: DesignSpec, omega_rps: np.ndarray, box, stable):
    """(the stable part of ``box`` where |W_S S| + |W_T T| < 1 at every frequency, infeasible): inside every
    bounded allowed set, outside every forbidden one (:func:`mixed_sensitivity_sets`); empty, and infeasible
    True, when some frequency admits no loop value."""
    import shapely

    forbidden, allowed, infeasible = mixed_sensitivity_sets(plant, spec, omega_rps)
    if infeasible:
        return shapely.Polygon(), infeasible
    ms_region = box
    if allowed:
        polys = _polygons(allowed)
        ms_region = shapely.intersection_all(np.append(polys, box))
    if forbidden:
        polys = _polygons(forbidden)
        polys = polys[shapely.intersects(polys, box)]
        if polys.size:
            ms_region = shapely.difference(ms_region, shapely.union_all(polys))
    return shapely.intersection(ms_region, stable), infeasible


def default_window(plants, spec: DesignSpec) -> tuple[float, float, float, float]:
    """A (kd, kp) window that holds every plant's stability region (the paper's first quadrant if bounded)."""
    kd_hi, kp_hi = 0.0, 0.0
    for plant in plants:
        scale = _kd_scale(spec.pd_form, plant.dt)
        omega = frequency_grid(plant.dt, 400, spec.min_frequency_rps)
        kd, kp = map_controller_value(-1.0 / plant.freqresp(omega), omega * plant.dt, scale)
        ok = np.isfinite(kd) & np.isfinite(kp) & (kd > 0) & (kp > 0)
        if np.any(ok):
            kd_hi = max(kd_hi, float(np.max(kd[ok])))
            kp_hi = max(kp_hi, float(np.max(kp[ok])))
        nm1, dm1 = np.polyval(plant.num, -1.0), np.polyval(plant.den, -1.0)
        if nm1 != 0.0:
            c = -dm1 / nm1
            if c > 0:
                kp_hi = max(kp_hi, c)
                kd_hi = max(kd_hi, c * scale / 2.0)
    kd_hi = kd_hi if kd_hi > 0 else 1.0
    kp_hi = kp_hi if kp_hi > 0 else 1.0
    return (0.0, 1.05 * kd_hi, 0.0, 1.05 * kp_hi)


def design_region(named_plants, spec: DesignSpec, window=None, mixed_sensitivity: bool = True) -> DesignResult:
    """Regions of every plant and their intersection (robustness over the box's vertices).

    ``mixed_sensitivity=False``: stability and phase margin only (see :func:`plant_region`).
    """
    import shapely

    started = time.perf_counter()
    named_plants = list(named_plants)
    if not named_plants:
        raise DesignError("plants: need at least one plant")
    for name, plant in named_plants:
        check_plant(plant, name)
    auto_window = window is None
    if auto_window:
        window = default_window([p for _, p in named_plants], spec)
    kd0, kd1, kp0, kp1 = window
    if not (kd0 < kd1 and kp0 < kp1):
        raise DesignError(f"window: need kd_min < kd_max and kp_min < kp_max (got {window})")
    omega = frequency_grid(named_plants[0][1].dt, spec.n_frequencies, spec.min_frequency_rps)
    regions = [plant_region(name, plant, spec, window, omega, mixed_sensitivity) for name, plant in named_plants]

    def meet(attr):
        return shapely.intersection_all([getattr(r, attr) for r in regions])

    if auto_window:
        # The mapped curves overshoot far beyond the stability region; report the part that matters.
        union = shapely.union_all([r.stable for r in regions])
        if not union.is_empty:
            b0, b1, b2, b3 = union.bounds
            window = (kd0, min(kd1, b2 + 0.05 * (b2 - b0)), kp0, min(kp1, b3 + 0.05 * (b3 - b1)))
    result = DesignResult(spec, tuple(float(v) for v in window), regions, meet("stable"), meet("phase_margin"),
                          meet("mixed_sensitivity"), meet("admissible"), 0.0)
    result.elapsed_s = time.perf_counter() - started
    return result


def suggest_point(region, window) -> tuple[float, float] | None:
    """The point of ``region`` farthest from its boundary, with both axes scaled to the window.

    Returns None for an empty region.  Uses the pole of inaccessibility
    (shapely's ``polylabel``) of the largest part, in window-normalised units so
    that kd and kp weigh alike.
    """
    import shapely
    from shapely import affinity
    from shapely.ops import polylabel

    if region.is_empty or region.area <= 0.0:
        return None
    kd0, kd1, kp0, kp1 = window
    sx, sy = 1.0 / (kd1 - kd0), 1.0 / (kp1 - kp0)
    parts = [p for p in shapely.get_parts(region) if p.geom_type == "Polygon" and p.area > 0]
    largest = max(parts, key=lambda p: p.area)
    scaled = affinity.scale(largest, xfact=sx, yfact=sy, origin=(0.0, 0.0))
    centre = polylabel(scaled, tolerance=1e-4)
    return float(centre.x / sx), float(centre.y / sy)


def boundary_distance(region, kd: float, kp: float, window) -> float:
    """Signed distance (window-normalised) from (kd, kp) to the region's boundary; > 0 inside."""
    import shapely
    from shapely import affinity

    if region.is_empty:
        return -math.inf
    kd0, kd1, kp0, kp1 = window
    sx, sy = 1.0 / (kd1 - kd0), 1.0 / (kp1 - kp0)
    scaled = affinity.scale(region, xfact=sx, yfact=sy, origin=(0.0, 0.0))
    point = shapely.Point(kd * sx, kp * sy)
    dist = scaled.boundary.distance(point)
    return float(dist if scaled.contains(point) else -dist)


def polylines(geometry) -> list[list[list[float]]]:
    """Exterior and interior rings of a (multi)polygon as coordinate lists."""
    import shapely

    rings = []
    for part in shapely.get_parts(geometry):
        if part.geom_type != "Polygon" or part.is_empty:
            continue
        rings.append([[round(x, 7), round(y, 7)] for x, y in part.exterior.coords])
        for hole in part.interiors:
            rings.append([[round(x, 7), round(y, 7)] for x, y in hole.coords])
    return rings


def suggestion(result: DesignResult) -> tuple[tuple[float, float] | None, str]:
    """The suggested (kd, kp) and which constraints it meets.

    From the admissible region if it is not empty, else from stability and phase
    margin, else from stability alone (the second value says which).
    """
    for constraint, label in (("admissible", "stability, phase margin and mixed sensitivity"),
                              ("phase_margin", "stability and phase margin (no point meets the mixed-sensitivity bound as well)"),
                              ("stable", "stability only (no point meets the phase-margin range as well)")):
        region = result.region(constraint)
        if not region.is_empty and region.area > 0.0:
            kd0, kp0, kd1, kp1 = region.bounds
            return suggest_point(region, (kd0, kd1, kp0, kp1)), label
    return None, "nothing: no stabilising PD in the window"


def shapely_point(kd: float, kp: float):
    """A shapely point in the (kd, kp) plane (for ``region.contains``)."""
    import shapely

    return shapely.Point(kd, kp)


# ---------------------------------------------------------------------------
# Relaxation and the evidence when nothing stabilises


@dataclass(frozen=True)
class Suggestion:
    """A suggested PD and what it meets (:func:`relaxed_suggestion`).

    Attributes
    ----------
    point : (kd, kp) or None
        The suggestion (None: no PD in the window stabilises every plant).
    meets : str
        The constraints it meets, in words.
    all_constraints : bool
        True if it meets every constraint asked for (stability, the PM range and mixed sensitivity).
    dropped : tuple of str
        What was relaxed, in :data:`RELAXATION_ORDER` (e.g. "mixed sensitivity",
        "phase-margin lower bound 20 -> 10 deg").
    pm_range_deg : (float, float) or None
        The phase-margin range the region was taken for (None: stability alone).
    region : shapely geometry
        The region the point was taken from (empty if none).
    unstabilisable : tuple of dict
        When nothing stabilises: :func:`stabilisation_evidence`.
    """

    point: tuple[float, float] | None
    meets: str
    all_constraints: bool
    dropped: tuple[str, ...]
    pm_range_deg: tuple[float, float] | None
    region: object
    unstabilisable: tuple[dict, ...] = ()

    def as_dict(self) -> dict:
        return {"meets": self.meets, "all_constraints": self.all_constraints, "relaxed": list(self.dropped),
                "pm_range_deg": list(self.pm_range_deg) if self.pm_range_deg else None}


def _point_of(region):
    if region.is_empty or region.area <= 0.0:
        return None
    kd0, kp0, kd1, kp1 = region.bounds
    return suggest_point(region, (kd0, kd1, kp0, kp1))


def relaxed_suggestion(result: DesignResult, pm_step_deg: float = DEFAULT_PM_STEP_DEG) -> Suggestion:
    """The suggested PD, relaxing the constraints in the order of :data:`RELAXATION_ORDER` until one exists.

    1. All constraints (the admissible region).
    2. Mixed sensitivity dropped: stability and the PM range.
    3. The PM range's lower bound lowered by ``pm_step_deg`` at a time, down
       to 0 deg (the upper bound kept): the regions are mapped again for each
       lowered range, in the same window.
    4. Stability alone.

    The point is the region's pole of inaccessibility (:func:`suggest_point`),
    as :func:`suggestion` gives it.  If no PD in the window stabilises every
    plant, ``point`` is None and ``unstabilisable`` holds the evidence.
    """
    if not (math.isfinite(pm_step_deg) and pm_step_deg > 0.0):
        raise DesignError(f"pm_step: must be > 0 deg (got {pm_step_deg})")
    spec = result.spec
    lo, hi = spec.pm_range_deg
    point = _point_of(result.admissible)
    if point:
        return Suggestion(point, "stability, phase margin and mixed sensitivity", True, (), (lo, hi),
                          result.admissible)
    dropped = ("mixed sensitivity",)
    point = _point_of(result.phase_margin)
    if point:
        return Suggestion(point, f"stability and phase margin in [{lo:g}, {hi:g}] deg", False, dropped, (lo, hi),
                          result.phase_margin)
    if result.stable.is_empty or result.stable.area <= 0.0:
        everything = dropped + (f"phase-margin lower bound {lo:g} -> 0 deg", "phase margin")
        return Suggestion(None, "nothing: no PD in the window stabilises every plant", False, everything, None,
                          result.stable, tuple(stabilisation_evidence(result)))
    named = [(r.name, r.plant) for r in result.plants]
    low = lo
    while low > 0.0:
        low = max(0.0, low - pm_step_deg)
        relaxed = design_region(named, replace(spec, pm_range_deg=(low, hi)), result.window, mixed_sensitivity=False)
        point = _point_of(relaxed.phase_margin)
        if point:
            return Suggestion(point, f"stability and phase margin in [{low:g}, {hi:g}] deg", False,
                              dropped + (f"phase-margin lower bound {lo:g} -> {low:g} deg",), (low, hi),
                              relaxed.phase_margin)
    point = _point_of(result.stable)
    return Suggestion(point, "stability only", False,
                      dropped + (f"phase-margin lower bound {lo:g} -> 0 deg", "phase margin"), None, result.stable)


