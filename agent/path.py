"""Path geometry: the pinned ellipse (NOTES.md section 6), a straight road, crosswind zones.

Everything is vectorised over arc length and evaluated once per case before the
step loop (the loop reads precomputed lists).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.special


@dataclass(frozen=True)
class EllipsePath:
    """Ellipse centred at the origin, driven counter-clockwise from (a, 0) heading north.

    Arc length ``s`` [m] is measured from the start point; the curvature is the
    exact ellipse curvature kappa = a b / (a^2 sin^2 t + b^2 cos^2 t)^(3/2) at the
    parameter angle t with s(t) = s.
    """

    semi_axis_x_m: float = 500.0  # a [m]
    semi_axis_y_m: float = 300.0  # b [m]

    def __post_init__(self) -> None:
        if self.semi_axis_x_m <= 0 or self.semi_axis_y_m <= 0:
            raise ValueError("path: semi-axes must be > 0 m")

    @property
    def closed(self) -> bool:
        """A loop: arc length wraps at the perimeter."""
        return True

    def _arc_length_of_angle(self, angle_rad: np.ndarray) -> np.ndarray:
        a, b = self.semi_axis_x_m, self.semi_axis_y_m
        # ds/dt = sqrt(a^2 sin^2 t + b^2 cos^2 t) = b sqrt(1 - m sin^2 t), m = 1 - a^2 / b^2
        return b * scipy.special.ellipeinc(angle_rad, 1.0 - (a * a) / (b * b))

    @property
    def length_m(self) -> float:
        """Perimeter [m]."""
        return float(self._arc_length_of_angle(np.array(2.0 * np.pi)))

    def angle_at(self, arc_length_m) -> np.ndarray:
        """Parameter angle t [rad] for arc length s [m] (wrapped onto one lap)."""
        s = np.mod(np.asarray(arc_length_m, dtype=float), self.length_m)
        a, b = self.semi_axis_x_m, self.semi_axis_y_m
        # initial guess from a dense table, then Newton on s(t) - s = 0
        grid = np.linspace(0.0, 2.0 * np.pi, 4097)
        t = np.interp(s, self._arc_length_of_angle(grid), grid)
        for _ in range(4):
            speed = np.sqrt(a * a * np.sin(t) ** 2 + b * b * np.cos(t) ** 2)
            t = t - (self._arc_length_of_angle(t) - s) / speed
        return t

    def curvature_at(self, arc_length_m) -> np.ndarray:
        """Curvature rho_ref [1/m] (positive: turning left)."""
        t = self.angle_at(arc_length_m)
        a, b = self.semi_axis_x_m, self.semi_axis_y_m
        return a * b / (a * a * np.sin(t) ** 2 + b * b * np.cos(t) ** 2) ** 1.5

    def point_at(self, arc_length_m) -> tuple[np.ndarray, np.ndarray]:
        """Position (x, y) [m] on the path."""
        t = self.angle_at(arc_length_m)
        return self.semi_axis_x_m * np.cos(t), self.semi_axis_y_m * np.sin(t)

    def heading_at(self, arc_length_m) -> np.ndarray:
        """Tangent heading [rad], mathematical convention (0 = +x, counter-clockwise)."""
        t = self.angle_at(arc_length_m)
        return np.arctan2(self.semi_axis_y_m * np.cos(t), -self.semi_axis_x_m * np.sin(t))


@dataclass(frozen=True)
class StraightPath:
    """Straight road from the origin along +y (heading north); curvature zero."""

    length_m: float = 10_000.0

    @property
    def closed(self) -> bool:
        """Not a loop."""
        return False

    def curvature_at(self, arc_length_m) -> np.ndarray:
        """Zero everywhere [1/m]."""
        return np.zeros_like(np.asarray(arc_length_m, dtype=float))

    def point_at(self, arc_length_m) -> tuple[np.ndarray, np.ndarray]:
        """Position (x, y) [m]."""
        s = np.asarray(arc_length_m, dtype=float)
        return np.zeros_like(s), s

    def heading_at(self, arc_length_m) -> np.ndarray:
        """pi / 2 everywhere [rad]."""
        return np.full_like(np.asarray(arc_length_m, dtype=float), np.pi / 2.0)


@dataclass(frozen=True)
class CrosswindZone:
    """A stretch of road where a constant lateral wind force acts (eq. 2, F_wind)."""

    start_m: float  # arc length where the zone starts [m]
    end_m: float  # arc length where it ends (exclusive) [m]
    force_n: float  # lateral force, positive pushing to the left of the path [N]
    name: str = ""

    def __post_init__(self) -> None:
        if not self.end_m > self.start_m:
            raise ValueError(f"crosswind.end_m: must be > start_m ({self.start_m}) (got {self.end_m})")


def wind_force_along(zones, arc_length_m: np.ndarray, lap_length_m: float | None) -> np.ndarray:
    """Total crosswind force [N] at each arc length; zones repeat every lap on a loop."""
    s = np.asarray(arc_length_m, dtype=float)
    if lap_length_m is not None:
        s = np.mod(s, lap_length_m)
    force = np.zeros_like(s)
    for zone in zones:
        force += np.where((s >= zone.start_m) & (s < zone.end_m), zone.force_n, 0.0)
    return force
