"""The loop at one frequency, for the design in the parameter space (:mod:`dobdrive.agent.design`): the affine
map of a target value of C to (kd, kp), the point properties of a PD (closed-loop roots, phase margin, the
mixed-sensitivity peak) and the boundary curves mapped from the plant's frequency response."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dobdrive.agent.design_spec import DesignSpec
from dobdrive.agent.discretize import DiscreteTF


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
