"""Plants that live in the world: speed-scheduled discrete models for the SUMO-hosted loop.

- :class:`SpeedGrid`: speeds at which discrete matrices are precomputed (set-up
  only; the loop picks the nearest cell).
- :class:`GlobalSingleTrack`: the nonlinear single-track model in global
  coordinates (CG position, heading, side-slip, yaw rate), linear tyres from the
  same parameter set; (beta, r, psi) is ZOH-exact per speed cell, the position
  is integrated with the mid-point heading.
- :class:`ScheduledPathFramePlant`: the linear path-frame plant of eq. 2 with its
  matrices scheduled on speed.
"""

from __future__ import annotations

import math

import numpy as np

from agent.discretize import zoh_state_space
from agent.model import path_frame_matrices
from agent.params import VehicleParams

MIN_SCHEDULED_SPEED_MPS = 2.0


class SpeedGrid:
    """Speeds v_set * (1 - k * ratio) down to ``min_mps`` (exact at the set speed)."""

    def __init__(self, set_speed_mps: float, ratio: float = 0.005, min_mps: float = MIN_SCHEDULED_SPEED_MPS) -> None:
        speeds = []
        k = 0
        while True:
            v = set_speed_mps * (1.0 - k * ratio)
            if v < min_mps or k > 100_000:
                break
            speeds.append(v)
            k += 1
        self.speeds = speeds or [set_speed_mps]
        self.set_speed_mps = set_speed_mps
        self.ratio = ratio

    def index(self, speed_mps: float) -> int:
        """Cell of the nearest grid speed."""
        k = int(round((1.0 - speed_mps / self.set_speed_mps) / self.ratio))
        return 0 if k < 0 else len(self.speeds) - 1 if k >= len(self.speeds) else k


def _rows(ad: np.ndarray, bd: np.ndarray) -> tuple:
    return tuple(tuple(float(v) for v in row) for row in np.hstack([ad, bd]))


class GlobalSingleTrack:
    """Nonlinear single-track vehicle in global coordinates.

    State: CG position (x, y) [m], heading psi [rad, mathematical], side-slip
    beta [rad], yaw rate r [rad/s]; inputs steering delta_f [rad] and lateral
    wind force [N] (body frame).  Rows 1-2 of eq. (2) with linear tyres.
    """

    def __init__(self, params: VehicleParams, virtual_mass_kg: float, grid: SpeedGrid, dt: float,
                 wind_arm_m: float = 0.0, friction: float = 1.0) -> None:
        self.dt = dt
        self.grid = grid
        self.cells = []
        for v in grid.speeds:
            a_matrix, b_matrix = path_frame_matrices(params, v, virtual_mass_kg, wind_arm_m, friction)
            # states beta, r, psi; inputs delta, wind
            a3 = np.zeros((3, 3))
            a3[:2, :2] = a_matrix[:2, :2]
            a3[2, 1] = 1.0
            b3 = np.zeros((3, 2))
            b3[:2, 0] = b_matrix[:2, 0]
            b3[:2, 1] = b_matrix[:2, 2]
            ad, bd = zoh_state_space(a3, b3, dt)
            self.cells.append(_rows(ad, bd))
        self.reset(0.0, 0.0, 0.0)

    def reset(self, x_m: float, y_m: float, heading_rad: float, side_slip_rad: float = 0.0, yaw_rate_rps: float = 0.0) -> None:
        """Set the state."""
        self.x, self.y, self.heading = float(x_m), float(y_m), float(heading_rad)
        self.side_slip, self.yaw_rate = float(side_slip_rad), float(yaw_rate_rps)

    def step(self, steering_rad: float, wind_force_n: float, speed_mps: float, next_speed_mps: float) -> None:
        """Advance one sample."""
        rows = self.cells[self.grid.index(speed_mps)]
        beta, r, psi = self.side_slip, self.yaw_rate, self.heading
        state = (beta, r, psi, steering_rad, wind_force_n)
        nb = sum(c * v for c, v in zip(rows[0], state))
        nr = sum(c * v for c, v in zip(rows[1], state))
        npsi = sum(c * v for c, v in zip(rows[2], state))
        course = 0.5 * (psi + beta + npsi + nb)
        distance = 0.5 * (speed_mps + next_speed_mps) * self.dt
        self.x += distance * math.cos(course)
        self.y += distance * math.sin(course)
        self.side_slip, self.yaw_rate, self.heading = nb, nr, npsi


class ScheduledPathFramePlant:
    """The linear path-frame plant of eq. (2), matrices per speed cell; state [beta, r, dpsi, y]."""

    def __init__(self, params: VehicleParams, virtual_mass_kg: float, grid: SpeedGrid, dt: float,
                 wind_arm_m: float = 0.0, friction: float = 1.0) -> None:
        self.grid = grid
        self.cells = []
        for v in grid.speeds:
            a_matrix, b_matrix = path_frame_matrices(params, v, virtual_mass_kg, wind_arm_m, friction)
            ad, bd = zoh_state_space(a_matrix, b_matrix, dt)
            self.cells.append(_rows(ad, bd))
        self.state = [0.0, 0.0, 0.0, 0.0]

    def step(self, steering_rad: float, curvature_1pm: float, wind_force_n: float, speed_mps: float) -> None:
        """Advance one sample."""
        rows = self.cells[self.grid.index(speed_mps)]
        xw = self.state + [steering_rad, curvature_1pm, wind_force_n]
        self.state = [sum([c * v for c, v in zip(row, xw)]) for row in rows]
