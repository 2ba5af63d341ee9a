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
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from dobdrive.agent.actuator import ACTUATOR_FIELDS, ActuatorParams
from dobdrive.agent.discretize import DiscreteTF, derived_ga_z, derived_gn_z, zoh_with_actuator
from dobdrive.agent.errors import DesignError, InputError
from dobdrive.agent.params import MPS_PER_KMH

DEFAULT_PM_RANGE_DEG = (20.0, 80.0)
DEFAULT_WS = (0.5, 4.0, 5.0)  # (l_s, h_s, w_s): low-frequency bound, high-frequency bound, bandwidth [rad/s]
DEFAULT_WT = (0.2, 1.8, 120.0)  # (l_T, h_T, w_T): low/high-frequency gain, transition frequency [rad/s]
DEFAULT_FREQUENCIES = 2000
WEIGHT_METHODS = ("analog", "tustin", "zoh")
ACTUATOR_BOX_FIELDS = ("dead_time_s", "time_constant_s")  # the actuator's linear part: what a box can span
_BOX_LABELS = {"dead_time_s": "Td", "time_constant_s": "tau"}
DEFAULT_PM_STEP_DEG = 5.0
RELAXATION_ORDER = (
    "mixed sensitivity",  # 1. drop |W_S S| + |W_T T| < 1
    "phase-margin lower bound",  # 2. lower the PM range's lower bound by pm_step_deg at a time, down to 0 deg
    "phase margin",  # 3. stability alone
)




@dataclass(frozen=True)
class Weight:
    """A first-order weight from an (l, h, w) triple (docs/paper-notes.md s. 3).

    ``kind="sensitivity"``: ``W_S(s) = (s/h + w) / (s + w l)`` (|W_S| = 1/l at low
    and 1/h at high frequency: |S| below l at low and below h at high frequency).
    ``kind="complementary"``: ``W_T(s) = (s + w l) / (s/h + w)`` (|W_T| = l at low,
    h at high frequency).  Evaluated at ``s = j w`` (an analog weight on the
    digital loop's frequency axis up to Nyquist).
    """

    low: float
    high: float
    frequency_rps: float
    kind: str = "sensitivity"

    def __post_init__(self) -> None:
        name = "ws" if self.kind == "sensitivity" else "wt"
        for label, value in (("l", self.low), ("h", self.high), ("w", self.frequency_rps)):
            if not (math.isfinite(value) and value > 0.0):
                raise DesignError(f"{name}: {label} must be a positive number (got {value})")
        if self.kind not in ("sensitivity", "complementary"):
            raise DesignError(f"weight kind: unknown {self.kind!r} (allowed: sensitivity, complementary)")

    def coefficients(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(num, den) of W(s) in descending powers of s."""
        if self.kind == "sensitivity":
            return (1.0 / self.high, self.frequency_rps), (1.0, self.frequency_rps * self.low)
        return (1.0, self.frequency_rps * self.low), (1.0 / self.high, self.frequency_rps)

    def magnitude(self, omega_rps: np.ndarray, dt: float | None = None, method: str = "analog") -> np.ndarray:
        """|W| at the given frequencies [rad/s].

        ``method="analog"``: |W(j w)|.  ``"tustin"``: the bilinear discretisation
        on the unit circle, |W(j (2/Ts) tan(w Ts / 2))|.  ``"zoh"``: the ZOH
        discretisation of W on the unit circle.
        """
        omega_rps = np.asarray(omega_rps, dtype=float)
        num, den = self.coefficients()
        if method == "zoh":
            from dobdrive.agent.discretize import zoh_tf

            return np.abs(zoh_tf(num, den, dt).freqresp(omega_rps))
        if method == "tustin":
            s = 1j * (2.0 / dt) * np.tan(omega_rps * dt / 2.0)
        else:
            s = 1j * omega_rps
        return np.abs(np.polyval(num, s) / np.polyval(den, s))

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.low, self.high, self.frequency_rps)


@dataclass(frozen=True)
class DesignSpec:
    """What the design asks for."""

    pd_form: str = "backward"
    pm_range_deg: tuple[float, float] = DEFAULT_PM_RANGE_DEG
    ws: Weight = field(default_factory=lambda: Weight(*DEFAULT_WS, kind="sensitivity"))
    wt: Weight = field(default_factory=lambda: Weight(*DEFAULT_WT, kind="complementary"))
    n_frequencies: int = DEFAULT_FREQUENCIES
    min_frequency_rps: float = 0.01  # lowest frequency of the sweep [rad/s]
    weight_method: str = "analog"  # how W_S, W_T meet the digital loop: analog, tustin or zoh

    def __post_init__(self) -> None:
        if self.weight_method not in WEIGHT_METHODS:
            raise DesignError(f"weight_method: unknown {self.weight_method!r} (allowed: {', '.join(WEIGHT_METHODS)})")
        if self.pd_form not in ("backward", "backward-ts"):
            raise DesignError(f"pd_form: unknown form {self.pd_form!r} (allowed: backward, backward-ts)")
        lo, hi = self.pm_range_deg
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise DesignError(f"pm: must be finite (got {lo}, {hi})")
        if not (0.0 <= lo < hi <= 180.0):
            raise DesignError(f"pm: need 0 <= min < max <= 180 deg (got {lo:g} {hi:g})")
        if self.n_frequencies < 50:
            raise DesignError(f"frequencies: need at least 50 points (got {self.n_frequencies})")
        if not self.min_frequency_rps > 0.0:
            raise DesignError(f"min_frequency_rps: must be > 0 (got {self.min_frequency_rps})")


def check_plant(plant: DiscreteTF, name: str = "plant") -> None:
    """Raise :class:`DesignError` unless ``plant`` has the structure the method needs.

    Needed: a discrete SISO transfer function, strictly proper (a PD in the loop
    must leave it causal without an algebraic loop), a nonzero numerator, and
    finite coefficients.
    """
    if not isinstance(plant, DiscreteTF):
        raise DesignError(f"{name}: must be a discrete transfer function")
    if not (plant.dt > 0.0 and math.isfinite(plant.dt)):
        raise DesignError(f"{name}: sample time must be > 0 (got {plant.dt})")
    if not all(math.isfinite(c) for c in plant.num + plant.den):
        raise DesignError(f"{name}: coefficients must be finite")
    if plant.order < 1:
        raise DesignError(f"{name}: needs at least one pole (got a static gain)")
    if not plant.strictly_proper:
        raise DesignError(f"{name}: must be strictly proper (numerator degree below denominator degree)")
    if not any(c != 0.0 for c in plant.num):
        raise DesignError(f"{name}: numerator is zero")


# ---------------------------------------------------------------------------
# Frequency grid and the affine map C -> (kd, kp)


def frequency_grid(dt: float, n: int, min_frequency_rps: float = 0.01) -> np.ndarray:
    """Log-spaced frequencies [rad/s] from ``min_frequency_rps`` to just below Nyquist."""
    nyquist = math.pi / dt
    return np.geomspace(min_frequency_rps, nyquist * (1.0 - 1e-6), n)


def _kd_scale(pd_form: str, dt: float) -> float:
    """kd = kd' * scale: 1 for ``backward``, Ts for ``backward-ts``."""
    return dt if pd_form == "backward-ts" else 1.0


def map_controller_value(c_value: np.ndarray, theta: np.ndarray, kd_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(kd, kp) such that C(exp(j theta)) = c_value (the linear equation of one frequency)."""
    kd_eff = c_value.imag / np.sin(theta)
    kp = c_value.real - kd_eff * (1.0 - np.cos(theta))
    return kd_eff * kd_scale, kp


def controller_value(kd: float, kp: float, theta: np.ndarray, kd_scale: float) -> np.ndarray:
    """C(exp(j theta)) for gains (kd, kp)."""
    return kp + (kd / kd_scale) * (1.0 - np.exp(-1j * theta))


# ---------------------------------------------------------------------------
# Point properties (used to classify cells and to report a design point)


def closed_loop_roots(plant: DiscreteTF, kd: float, kp: float, pd_form: str) -> np.ndarray:
    """Roots of z D(z) + ((kp + kd') z - kd') N(z)."""
    kd_eff = kd / _kd_scale(pd_form, plant.dt)
    den = np.asarray(plant.den)
    num = np.asarray(plant.num)
    poly = np.polyadd(np.polymul(den, [1.0, 0.0]), np.polymul(num, [kp + kd_eff, -kd_eff]))
    return np.roots(np.trim_zeros(poly, "f"))


def is_stable(plant: DiscreteTF, kd: float, kp: float, pd_form: str) -> bool:
    roots = closed_loop_roots(plant, kd, kp, pd_form)
    return bool(roots.size == 0 or np.max(np.abs(roots)) < 1.0)


def loop_response(plant: DiscreteTF, kd: float, kp: float, pd_form: str, omega_rps: np.ndarray) -> np.ndarray:
    theta = np.asarray(omega_rps) * plant.dt
    return controller_value(kd, kp, theta, _kd_scale(pd_form, plant.dt)) * plant.freqresp(omega_rps)


def phase_margin(loop: np.ndarray, omega_rps: np.ndarray) -> tuple[float, float]:
    """Smallest phase margin [deg] over all gain crossovers and its frequency [rad/s].

    Crossovers are located on the grid and refined by interpolating log|L| and
    the unwrapped phase.  No crossover: ``(inf, nan)``.
    """
    log_mag = np.log(np.abs(loop))
    phase = np.unwrap(np.angle(loop))
    sign = np.sign(log_mag)
    idx = np.nonzero(sign[:-1] * sign[1:] < 0)[0]
    exact = np.nonzero(log_mag == 0.0)[0]
    best_pm, best_w = math.inf, math.nan
    for i in list(idx) + list(exact):
        if log_mag[i] == 0.0:
            frac = 0.0
        else:
            frac = log_mag[i] / (log_mag[i] - log_mag[i + 1])
        j = min(i + 1, len(omega_rps) - 1)
        ph = phase[i] + frac * (phase[j] - phase[i])
        w = omega_rps[i] * (omega_rps[j] / omega_rps[i]) ** frac
        pm = math.degrees((ph + math.pi + math.pi) % (2.0 * math.pi) - math.pi)
        if pm < best_pm:
            best_pm, best_w = pm, float(w)
    return best_pm, best_w


def weight_magnitudes(spec: DesignSpec, omega_rps: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(|W_S|, |W_T|) on the frequency grid, as ``spec.weight_method`` says."""
    return (spec.ws.magnitude(omega_rps, dt, spec.weight_method),
            spec.wt.magnitude(omega_rps, dt, spec.weight_method))


def mixed_sensitivity(loop: np.ndarray, omega_rps: np.ndarray, spec: DesignSpec, dt: float) -> np.ndarray:
    """|W_S S| + |W_T T| at each frequency."""
    w_s, w_t = weight_magnitudes(spec, omega_rps, dt)
    return (w_s + w_t * np.abs(loop)) / np.abs(1.0 + loop)


@dataclass(frozen=True)
class PointReport:
    """What one (kd, kp) does to one plant."""

    stable: bool
    phase_margin_deg: float
    crossover_rps: float
    mixed_sensitivity_peak: float
    mixed_sensitivity_peak_rps: float

    def as_dict(self) -> dict:
        def num(x):
            return None if not math.isfinite(x) else round(float(x), 6)

        return {
            "stable": self.stable,
            "phase_margin_deg": num(self.phase_margin_deg),
            "crossover_rps": num(self.crossover_rps),
            "mixed_sensitivity_peak": num(self.mixed_sensitivity_peak),
            "mixed_sensitivity_peak_rps": num(self.mixed_sensitivity_peak_rps),
        }


def evaluate_point(plant: DiscreteTF, kd: float, kp: float, spec: DesignSpec, omega_rps=None) -> PointReport:
    """Stability (closed-loop roots), phase margin and the mixed-sensitivity peak at (kd, kp)."""
    if omega_rps is None:
        omega_rps = frequency_grid(plant.dt, max(spec.n_frequencies, 4000), spec.min_frequency_rps * 0.1)
    loop = loop_response(plant, kd, kp, spec.pd_form, omega_rps)
    pm, wc = phase_margin(loop, omega_rps)
    ms = mixed_sensitivity(loop, omega_rps, spec, plant.dt)
    k = int(np.argmax(ms))
    return PointReport(is_stable(plant, kd, kp, spec.pd_form), pm, wc, float(ms[k]), float(omega_rps[k]))


# ---------------------------------------------------------------------------
# Boundary curves


@dataclass(frozen=True)
class BoundaryCurves:
    """Boundary polylines of one plant in the (kd, kp) plane (each an (n, 2) array)."""

    stability: list[np.ndarray]  # z = 1 line, z = -1 line, complex-root curve
    pm_min: np.ndarray
    pm_max: np.ndarray


def _line_through(window, a: float, b: float, c: float) -> np.ndarray | None:
    """The segment of a kd + b kp = c inside ``window`` (kd0, kd1, kp0, kp1), extended past it."""
    kd0, kd1, kp0, kp1 = window
    span = max(kd1 - kd0, kp1 - kp0) * 4.0
    if abs(b) > 1e-300:
        kd = np.array([kd0 - span, kd1 + span])
        return np.column_stack([kd, (c - a * kd) / b])
    if abs(a) > 1e-300:
        kp = np.array([kp0 - span, kp1 + span])
        return np.column_stack([np.full(2, c / a), kp])
    return None


def boundary_curves(plant: DiscreteTF, spec: DesignSpec, omega_rps: np.ndarray, window) -> BoundaryCurves:
    """Stability and phase-margin boundaries of ``plant`` mapped into (kd, kp)."""
    dt = plant.dt
    scale = _kd_scale(spec.pd_form, dt)
    theta = omega_rps * dt
    g = plant.freqresp(omega_rps)
    stability: list[np.ndarray] = []
    n1, d1 = np.polyval(plant.num, 1.0), np.polyval(plant.den, 1.0)
    if n1 != 0.0:
        # z = 1: D(1) + kp N(1) = 0 (kd does not enter).
        seg = _line_through(window, 0.0, 1.0, -d1 / n1)
        if seg is not None:
            stability.append(seg)
    nm1, dm1 = np.polyval(plant.num, -1.0), np.polyval(plant.den, -1.0)
    if nm1 != 0.0:
        # z = -1: kp + 2 kd' = -D(-1)/N(-1), i.e. (2/scale) kd + kp = ...
        seg = _line_through(window, 2.0 / scale, 1.0, -dm1 / nm1)
        if seg is not None:
            stability.append(seg)
    kd, kp = map_controller_value(-1.0 / g, theta, scale)
    stability.append(np.column_stack([kd, kp]))
    curves = []
    for pm_deg in spec.pm_range_deg:
        c_value = -np.exp(1j * math.radians(pm_deg)) / g
        kd, kp = map_controller_value(c_value, theta, scale)
        curves.append(np.column_stack([kd, kp]))
    return BoundaryCurves(stability, curves[0], curves[1])


def mixed_sensitivity_sets(plant: DiscreteTF, spec: DesignSpec, omega_rps: np.ndarray, n_phase: int = 48):
    """Per frequency, the closed curve |W_S S| + |W_T T| = 1 in (kd, kp).

    Returns ``(forbidden, allowed, infeasible)``: polygons (arrays of shape
    (n, 2)) of the bounded *forbidden* sets (where |W_T| < 1) and the bounded
    *allowed* sets (where |W_T| > 1), and whether some frequency admits no loop
    value at all (then the constraint is infeasible for this plant).
    """
    dt = plant.dt
    scale = _kd_scale(spec.pd_form, dt)
    theta = omega_rps * dt
    g = plant.freqresp(omega_rps)
    w_s, w_t = weight_magnitudes(spec, omega_rps, dt)
    # Nudge |W_T| = 1 exactly (a degenerate straight boundary) off the unit value.
    w_t = np.where(np.abs(w_t - 1.0) < 1e-9, 1.0 + 1e-9, w_t)
    u = np.linspace(0.0, 1.0, n_phase)
    forbidden, allowed = [], []
    infeasible = False

    def emit(index, loop_values, target):
        kd, kp = map_controller_value(loop_values / g[index], np.full(loop_values.shape, theta[index]), scale)
        target.append(np.column_stack([kd, kp]))

    for i in range(omega_rps.size):
        ws_i, wt_i = float(w_s[i]), float(w_t[i])
        a = wt_i * wt_i - 1.0
        c = ws_i * ws_i - 1.0
        if a < 0.0 and c >= 0.0:
            # Forbidden set star-shaped around L = 0: one positive root per phase.
            phi = 2.0 * math.pi * u[:-1]
            b = ws_i * wt_i - np.cos(phi)
            r = (-b - np.sqrt(b * b - a * c)) / a
            emit(i, r * np.exp(1j * phi), forbidden)
        elif a < 0.0:
            # Forbidden blob around L = -1 that excludes L = 0: two roots on a phase interval.
            kappa = ws_i * wt_i - math.sqrt((1.0 - wt_i * wt_i) * (1.0 - ws_i * ws_i))
            phi0 = math.acos(max(-1.0, min(1.0, kappa)))
            phi = phi0 + (2.0 * math.pi - 2.0 * phi0) * 0.5 * (1.0 - np.cos(math.pi * u))
            b = ws_i * wt_i - np.cos(phi)
            disc = np.sqrt(np.maximum(b * b - a * c, 0.0))
            r_near = (-b + disc) / a
            r_far = (-b - disc) / a
            ring = np.concatenate([r_far * np.exp(1j * phi), (r_near * np.exp(1j * phi))[::-1]])
            emit(i, ring, forbidden)
        elif c < 0.0:
            # |W_T| > 1: allowed set star-shaped around L = 0 (bounded).
            phi = 2.0 * math.pi * u[:-1]
            b = ws_i * wt_i - np.cos(phi)
            r = (-b + np.sqrt(b * b - a * c)) / a
            emit(i, r * np.exp(1j * phi), allowed)
        else:
            infeasible = True
    return forbidden, allowed, infeasible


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
    empty = shapely.Polygon()
    stable = shapely.union_all(stable_cells) if stable_cells else empty
    pm_region = shapely.union_all(pm_cells) if pm_cells else empty
    if not mixed_sensitivity:
        return PlantRegion(name, plant, curves, stable, pm_region, empty, False, empty)
    forbidden, allowed, infeasible = mixed_sensitivity_sets(plant, spec, omega_rps)
    if infeasible:
        ms_region = empty
    else:
        ms_region = box
        if allowed:
            polys = _polygons(allowed)
            ms_region = shapely.intersection_all(np.append(polys, box))
        if forbidden:
            polys = _polygons(forbidden)
            polys = polys[shapely.intersects(polys, box)]
            if polys.size:
                ms_region = shapely.difference(ms_region, shapely.union_all(polys))
        ms_region = shapely.intersection(ms_region, stable)
    admissible = shapely.intersection(pm_region, ms_region)
    return PlantRegion(name, plant, curves, stable, pm_region, ms_region, infeasible, admissible)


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


def box_plants(params, box, dt: float, grid: int = 0, actuator: ActuatorParams | None = None,
               actuator_box=()) -> list[tuple[str, DiscreteTF]]:
    """Plants G(z) (eq. 5, ZOH) at the box's vertices a-d, or on a ``grid`` x ``grid`` lattice of it.

    ``grid`` 0 (or 2) gives the four vertices; ``grid`` >= 3 adds the interior and
    edge points (the vertices are always included).  With ``actuator`` every
    plant is G_A(z) = ZOH{G(s) / (tau s + 1)} z^-N behind the actuator's lag and
    dead time; ``actuator_box`` (from :func:`parse_actuator_box`) crosses every
    point with each vertex of the actuator's own box (:func:`actuator_variants`).
    """
    if grid in (0, 2):
        points = [(c.name, c.speed_kmh, c.mass_kg) for c in box.corners()]
    elif grid >= 3:
        points = []
        for speed in np.linspace(box.speed_min_kmh, box.speed_max_kmh, grid):
            for mass in np.linspace(box.mass_min_kg, box.mass_max_kg, grid):
                points.append((f"V{speed:g}-m{mass:g}", float(speed), float(mass)))
    else:
        raise DesignError(f"grid: need 0 (vertices) or at least 3 points per side (got {grid})")
    if actuator is None and not actuator_box:
        return [(name, derived_gn_z(params, speed * MPS_PER_KMH, mass, dt)) for name, speed, mass in points]
    variants = actuator_variants(actuator, actuator_box, dt)
    return [(f"{name} {label}".strip(), derived_ga_z(params, speed * MPS_PER_KMH, mass, dt, variant))
            for name, speed, mass in points for label, variant in variants]


def parse_actuator_box(words) -> tuple[tuple[str, float, float], ...]:
    """``FIELD=MIN:MAX`` words -> ((field, min, max), ...), in the order given.

    Only the actuator's linear part can span a box (:data:`ACTUATOR_BOX_FIELDS`): its limits and dead band
    are nonlinear and not in the design.  :class:`DesignError` (one line naming the field and its range) for
    anything else, for min > max and for a field given twice.
    """
    allowed = ", ".join(ACTUATOR_BOX_FIELDS)
    out, seen = [], set()
    for word in words or ():
        key, sep, value = str(word).partition("=")
        key = key.strip()
        if not sep:
            raise DesignError(f"actuator_box: expected FIELD=MIN:MAX with FIELD one of {allowed} (got {word!r})")
        if key not in ACTUATOR_BOX_FIELDS:
            if key in ACTUATOR_FIELDS:
                raise DesignError(f"actuator_box.{key}: nonlinear (a limit or dead band), not part of the linear "
                                  f"design (allowed: {allowed})")
            raise DesignError(f"actuator_box: {key!r} is not an actuator field (allowed: {allowed})")
        if key in seen:
            raise DesignError(f"actuator_box.{key}: given twice")
        low_text, sep, high_text = value.partition(":")
        try:
            low, high = float(low_text), float(high_text)
        except ValueError:
            low = high = math.nan
        if not sep or not (math.isfinite(low) and math.isfinite(high)):
            raise DesignError(f"actuator_box.{key}: expected MIN:MAX, two finite numbers (got {value!r})")
        if low > high:
            raise DesignError(f"actuator_box.{key}: need min <= max (got {low:g}:{high:g})")
        seen.add(key)
        out.append((key, low, high))
    return tuple(out)


def actuator_variants(actuator: ActuatorParams | None, actuator_box, dt: float) -> list[tuple[str, ActuatorParams]]:
    """(label, actuator) at every vertex of the actuator's box: each field of ``actuator_box`` at its min and max.

    Without a box: ``[("", actuator)]``.  Every variant's dead time must be a whole number of samples of ``dt``
    (:class:`DesignError` naming the field and its range otherwise), as must the actuator's own.
    """
    base = actuator if actuator is not None else ActuatorParams()
    if not actuator_box:
        _check_dead_time(base, dt, "actuator")
        return [("", base)]
    keys = [key for key, _, _ in actuator_box]
    corners = itertools.product(*[sorted({low, high}) for _, low, high in actuator_box])
    variants = []
    for values in corners:
        try:
            variant = replace(base, name=f"{base.name} (box vertex)", **dict(zip(keys, values)))
        except InputError as exc:
            raise DesignError(f"actuator_box.{str(exc).removeprefix('actuator.')}") from None
        _check_dead_time(variant, dt, "actuator_box")
        variants.append((" ".join(f"{_BOX_LABELS[k]}={v:g}" for k, v in zip(keys, values)), variant))
    return variants


def _check_dead_time(actuator: ActuatorParams, dt: float, field_prefix: str) -> None:
    try:
        actuator.dead_time_steps(dt)
    except InputError as exc:
        raise DesignError(f"{field_prefix}.{str(exc).removeprefix('actuator.')}") from None


def actuator_plants(num_s, den_s, dt: float, name: str, actuator: ActuatorParams | None,
                    actuator_box=()) -> list[tuple[str, DiscreteTF]]:
    """One continuous plant G(s) behind every variant of the actuator (:func:`actuator_variants`), named."""
    return [(f"{name} {label}".strip(), zoh_with_actuator(num_s, den_s, dt, variant.time_constant_s,
                                                         variant.dead_time_steps(dt)))
            for label, variant in actuator_variants(actuator, actuator_box, dt)]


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


def _radius_batch(plant: DiscreteTF, kd: np.ndarray, kp: np.ndarray, pd_form: str) -> np.ndarray:
    """Closed-loop spectral radius for many (kd, kp): eigenvalues of the companion matrices, in one batch.

    The characteristic polynomial z D(z) + ((kp + kd') z - kd') N(z) is monic (N strictly proper).
    """
    kd_eff = np.asarray(kd, dtype=float) / _kd_scale(pd_form, plant.dt)
    kp = np.asarray(kp, dtype=float)
    den = np.asarray(plant.den)
    num = np.asarray(plant.num)
    base = np.polymul(den, [1.0, 0.0])
    p_kp = np.polymul(num, [1.0, 0.0])  # kp z N(z)
    p_kd = np.polymul(num, [1.0, -1.0])  # kd' (z - 1) N(z)
    width = base.size
    p_kp = np.concatenate([np.zeros(width - p_kp.size), p_kp])
    p_kd = np.concatenate([np.zeros(width - p_kd.size), p_kd])
    poly = base[None, :] + kp[:, None] * p_kp[None, :] + kd_eff[:, None] * p_kd[None, :]
    n = width - 1
    companion = np.zeros((kp.size, n, n))
    companion[:, 0, :] = -poly[:, 1:] / poly[:, :1]
    companion[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.max(np.abs(np.linalg.eigvals(companion)), axis=1)


def min_spectral_radius(plants, pd_form: str, window, n: int = 41, refine: int = 40) -> tuple[float, float, float, str]:
    """(radius, kd, kp, plant): the smallest, over PDs in ``window``, of the largest closed-loop spectral radius
    over ``plants`` (named), and the plant that has it there.

    A ``n`` x ``n`` grid of the window, then a pattern search from its best
    point (steps halved ``refine`` times), kept inside the window.  The result
    is what a PD in the window reaches (an upper bound of the true minimum).
    """
    kd0, kd1, kp0, kp1 = window
    kd_grid, kp_grid = np.meshgrid(np.linspace(kd0, kd1, n), np.linspace(kp0, kp1, n))
    kd_all, kp_all = kd_grid.ravel(), kp_grid.ravel()

    def worst(kd, kp):
        return np.max([_radius_batch(p, kd, kp, pd_form) for _, p in plants], axis=0)

    values = worst(kd_all, kp_all)
    best = int(np.argmin(values))
    kd, kp, radius = float(kd_all[best]), float(kp_all[best]), float(values[best])
    step = np.array([(kd1 - kd0) / (n - 1), (kp1 - kp0) / (n - 1)])
    for _ in range(refine):
        trial = np.array([[kd + s_kd * step[0], kp + s_kp * step[1]] for s_kd, s_kp in
                          ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))])
        trial[:, 0] = np.clip(trial[:, 0], kd0, kd1)
        trial[:, 1] = np.clip(trial[:, 1], kp0, kp1)
        values = worst(trial[:, 0], trial[:, 1])
        k = int(np.argmin(values))
        if values[k] < radius:
            kd, kp, radius = float(trial[k, 0]), float(trial[k, 1]), float(values[k])
        else:
            step = step / 2.0
    radii = [float(_radius_batch(p, np.array([kd]), np.array([kp]), pd_form)[0]) for _, p in plants]
    return radius, kd, kp, plants[int(np.argmax(radii))][0]


def stabilisation_evidence(result: DesignResult) -> list[dict]:
    """Why no PD in the window stabilises every plant.

    For every plant that no PD in the window stabilises on its own: the
    smallest closed-loop spectral radius a PD in the window reaches for it
    (>= 1) and where.  If each plant alone is stabilisable but no PD
    stabilises all, one entry for the whole set: the smallest, over the
    window, of the largest radius over the plants, and which plant has it.
    """
    window = result.window
    pd_form = result.spec.pd_form
    alone = [r for r in result.plants if r.stable.is_empty or r.stable.area <= 0.0]
    groups = [[(r.name, r.plant)] for r in alone] or [[(r.name, r.plant) for r in result.plants]]
    out = []
    for group in groups:
        radius, kd, kp, plant = min_spectral_radius(group, pd_form, window)
        out.append({"plant": plant, "plants": [name for name, _ in group], "min_spectral_radius": radius,
                    "at": {"kd": kd, "kp": kp}})
    return out
