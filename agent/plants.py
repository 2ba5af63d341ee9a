"""The lateral plants: one protocol, linear-tyre models, discrete matrices per speed cell.

Protocol (what the engine uses)::

    plant.start_at(path_state, arc_length_m, track, origin_m, steering_rad=0.0)  # place it (path-frame state
                                                               # at arc length s, and the front-wheel angle)
    plant.step(steering_rad, wind_force_n, speed_mps, next_speed_mps)  # the command after the CAN delay
    plant.pose() -> (x_cg, y_cg, heading)                      # world pose (for a host that has a world)
    plant.yaw_rate_rps
    plant.steering_angle_rad                                   # the front-wheel angle (optional: else the command)
    plant.set_friction(mu)                                     # optional: a grip limit under friction zones

Three plants ship: these two (both with an optional steering actuator, :class:`Steering`, the front-wheel
angle a state) and :class:`dobdrive.agent.tyre_plants.CommonRoadSingleTrack` (Pacejka tyres).

:class:`PathFramePlant`
    The linear path-frame model of eq. (2): state [beta, r, dpsi, y], the road's
    curvature as input (read at the plant's own arc length), exact ZOH with
    steering, curvature and wind held over each step.  ``path_state()`` is the
    measurement without a world.
:class:`GlobalSingleTrack`
    The nonlinear single-track car in global coordinates (CG position, heading,
    side-slip, yaw rate), linear tyres from the same parameter set: the
    (beta, r, psi) part is ZOH-exact per speed cell, the position is integrated
    with the mid-point course angle (:func:`dobdrive.agent.model.single_track_derivative`
    is the same physics as a pure function).

Speed cells are computed when first visited (:class:`SpeedCells`), so a run at
constant speed computes one matrix exponential and a run in traffic only the
cells it visits.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from dobdrive.agent.actuator import IDEAL, ActuatorParams, advance_angle, target_angle
from dobdrive.agent.discretize import zoh_state_space, zoh_state_space_many
from dobdrive.agent.model import path_frame_matrices, with_steering_lag
from dobdrive.agent.params import VehicleParams

__all__ = ["SpeedCells", "PathFramePlant", "path_frame_matrices_many", "GlobalSingleTrack", "Steering", "MIN_SCHEDULED_SPEED_MPS",
           "ACTUATOR_SUBSTEPS"]

MIN_SCHEDULED_SPEED_MPS = 2.0
ACTUATOR_SUBSTEPS = 10  # a step where the rate limit binds is integrated in this many sub-steps


class SpeedCells:
    """Speeds ``v_set * (1 - k * ratio)`` (exact at the set speed), a value per cell built when first visited.

    Parameters
    ----------
    build : callable
        ``build(speed_mps)`` -> the cell's value (matrices, filter coefficients).
    set_speed_mps : float
        Cell 0 [m/s]; faster speeds use cell 0.
    ratio : float
        Relative width of a cell.
    min_mps : float
        The slowest cell's speed [m/s]; slower speeds use it.
    """

    __slots__ = ("_build", "set_speed_mps", "ratio", "last", "_cells", "_cache")

    def __init__(self, build, set_speed_mps: float, ratio: float = 0.005, min_mps: float = MIN_SCHEDULED_SPEED_MPS):
        self._build = build
        self.set_speed_mps = float(set_speed_mps)
        self.ratio = float(ratio)
        self.last = max(0, int(math.floor((1.0 - min(min_mps, set_speed_mps) / set_speed_mps) / ratio)))
        self._cache: dict[int, object] = {}

    def index(self, speed_mps: float) -> int:
        """Cell of the nearest grid speed."""
        k = int(round((1.0 - speed_mps / self.set_speed_mps) / self.ratio))
        return 0 if k < 0 else self.last if k > self.last else k

    def speed_of(self, cell: int) -> float:
        """Grid speed of a cell [m/s]."""
        return self.set_speed_mps * (1.0 - cell * self.ratio)

    def get(self, cell: int):
        """The value of a cell (built now if it was never visited)."""
        value = self._cache.get(cell)
        if value is None:
            value = self._cache[cell] = self._build(self.speed_of(cell))
        return value

    def __call__(self, speed_mps: float):
        return self.get(self.index(speed_mps))

    @property
    def visited(self) -> int:
        """Number of cells built so far."""
        return len(self._cache)


_HOLD, _LAG, _SUB = 0, 1, 2


class Steering:
    """The front-wheel angle as a state of a plant, driven by a steering actuator (:mod:`dobdrive.agent.actuator`).

    Each step :meth:`plan` says how the plant integrates it: ``hold`` (the angle constant over the step: inside
    the dead band, or reached at once without a lag), ``lag`` (the unsaturated lag towards a held target: the
    plant's exact ZOH of the car and the lag together; a dead band only shifts the target), or ``sub`` (the rate
    limit binds: :data:`ACTUATOR_SUBSTEPS` sub-steps, each with the angle held at its exact mean from
    :func:`dobdrive.agent.actuator.advance_angle`).  The dead time is not here: it is whole samples of delay in the
    engine's actuator delay line, in series with the CAN delay.
    """

    __slots__ = ("params", "dt", "angle")

    def __init__(self, params: ActuatorParams, dt: float) -> None:
        self.params = params
        self.dt = float(dt)
        self.angle = 0.0

    def plan(self, command_rad: float):
        """(mode, value) for one step from the current angle: the held angle, the lag's target, or the sub-steps'
        mean angles and the angle at the end."""
        params = self.params
        target = target_angle(command_rad, params)
        gap = self.angle - target
        band = params.dead_band_rad
        if abs(gap) <= band:
            return _HOLD, self.angle
        tau, rate = params.time_constant_s, params.rate_limit_rps
        if tau == 0.0 and math.isinf(rate):
            self.angle = target + math.copysign(band, gap)
            return _HOLD, self.angle
        if tau > 0.0 and abs(gap) - band <= rate * tau:
            return _LAG, target + math.copysign(band, gap)
        h = self.dt / ACTUATOR_SUBSTEPS
        means, angle = [], self.angle
        for _ in range(ACTUATOR_SUBSTEPS):
            angle, mean = advance_angle(angle, command_rad, h, params)
            means.append(mean)
        return _SUB, (means, angle)


def _apply(rows: tuple, vector: list) -> list:
    """rows @ vector for small matrices held as tuples of rows (floats)."""
    return [sum(a * b for a, b in zip(row, vector)) for row in rows]


def _rows(ad: np.ndarray, bd: np.ndarray) -> tuple:
    return tuple(tuple(float(v) for v in row) for row in np.hstack([ad, bd]))


@lru_cache(maxsize=4096)
def _path_frame_rows(params: VehicleParams, speed_mps: float, virtual_mass_kg: float, wind_arm_m: float,
                     friction: float, dt: float) -> tuple:
    """[Ad | Bd] of eq. 2 (ZOH), remembered: every controller of a sweep case drives the same car."""
    a_matrix, b_matrix = path_frame_matrices(params, speed_mps, virtual_mass_kg, wind_arm_m, friction)
    return _rows(*zoh_state_space(a_matrix, b_matrix, dt))


@lru_cache(maxsize=4096)
def _path_frame_lag_rows(params: VehicleParams, speed_mps: float, virtual_mass_kg: float, wind_arm_m: float,
                         friction: float, time_constant_s: float, dt: float) -> tuple:
    """[Ad | Bd] of eq. 2 with the front-wheel angle a lag state (ZOH): states [beta, r, dpsi, y, delta], inputs
    [target, rho, F_wind]."""
    a_matrix, b_matrix = path_frame_matrices(params, speed_mps, virtual_mass_kg, wind_arm_m, friction)
    return _rows(*zoh_state_space(*with_steering_lag(a_matrix, b_matrix, time_constant_s), dt))


class PathFramePlant:
    """The linear path-frame plant of eq. (2): state [beta, r, dpsi, y], inputs [delta_f, rho_ref, F_wind].

    Parameters
    ----------
    params : VehicleParams
    virtual_mass_kg : float
        m~ = m / mu [kg].
    dt : float
        Sample time [s].
    road : Road
        Supplies the curvature input at the plant's arc length.
    set_speed_mps : float
        Cell 0 of the speed schedule (the run's set speed) [m/s].
    wind_arm_m, friction : float
        l_wind [m] and mu (eq. 2).
    """

    def __init__(self, params: VehicleParams, virtual_mass_kg: float, dt: float, road, set_speed_mps: float,
                 wind_arm_m: float = 0.0, friction: float = 1.0, actuator: ActuatorParams = IDEAL) -> None:
        self.params = params
        self.virtual_mass_kg = float(virtual_mass_kg)
        self.wind_arm_m = float(wind_arm_m)
        self.friction = float(friction)
        self.dt = float(dt)
        self.road = road
        self.preview_m = params.preview_distance_m
        self.actuator = actuator
        self.steering = None if actuator.ideal else Steering(actuator, dt)
        self._last_steering = 0.0

        def build(speed_mps: float) -> tuple:
            return _path_frame_rows(params, speed_mps, self.virtual_mass_kg, self.wind_arm_m, self.friction, self.dt)

        self.cells = SpeedCells(build, set_speed_mps)
        if self.steering is not None:
            mass, arm, mu = self.virtual_mass_kg, self.wind_arm_m, self.friction
            tau = actuator.time_constant_s
            self.lag_cells = SpeedCells(lambda v: _path_frame_lag_rows(params, v, mass, arm, mu, tau, self.dt)
                                        if tau > 0.0 else None, set_speed_mps)
            self.sub_cells = SpeedCells(lambda v: _path_frame_rows(params, v, mass, arm, mu,
                                                                   self.dt / ACTUATOR_SUBSTEPS), set_speed_mps)
        self.state = [0.0, 0.0, 0.0, 0.0]
        self.arc_length_m = 0.0
        self._arc_carry = 0.0
        self._speed = None  # the speed whose cell ``_flat`` holds
        self._flat = ()
        self._track = None
        self._origin_m = 0.0

    def matrices(self, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Bd) of the speed cell of ``speed_mps`` (for analysis and the batched sweep path); with an actuator
        that has a lag, of the car and the lag together (states [beta, r, dpsi, y, delta], inputs [target, rho,
        F_wind]), exact where the lag is unsaturated."""
        if self.steering is not None and self.actuator.time_constant_s > 0.0:
            rows = np.asarray(self.lag_cells(speed_mps))
            return rows[:, :5], rows[:, 5:]
        rows = np.asarray(self.cells(speed_mps))
        return rows[:, :4], rows[:, 4:]

    def start_at(self, path_state, arc_length_m: float, track=None, origin_m: float = 0.0,
                 steering_rad: float = 0.0) -> None:
        """Start from a path-frame state at arc length s; ``track`` (+ ``origin_m``) places it in a world;
        ``steering_rad``: the front-wheel angle at the start (an actuated plant's state) [rad]."""
        self.state = [float(v) for v in path_state]
        self._last_steering = float(steering_rad)
        if self.steering is not None:
            self.steering.angle = float(steering_rad)
        self.arc_length_m = float(arc_length_m)
        self._arc_carry = 0.0
        self._track = track
        self._origin_m = float(origin_m)

    @property
    def steering_angle_rad(self) -> float:
        """The front-wheel angle reached in the last step [rad] (the command itself with the ideal actuator)."""
        return self.steering.angle if self.steering is not None else self._last_steering

    def step(self, steering_rad: float, wind_force_n: float, speed_mps: float, next_speed_mps: float) -> None:
        """Advance one sample (the road's curvature at the start of the sample held over it; a kink within the
        sample enters as its turn over the sample's length).  ``steering_rad``: the front-wheel angle, or with an
        actuator its command (after the dead time)."""
        if self.steering is not None:
            self._step_actuated(steering_rad, wind_force_n, speed_mps, next_speed_mps)
            return
        self._last_steering = steering_rad
        if speed_mps != self._speed:
            self._flat = sum(self.cells(speed_mps), ())
            self._speed = speed_mps
        (a00, a01, a02, a03, b00, b01, b02, a10, a11, a12, a13, b10, b11, b12,
         a20, a21, a22, a23, b20, b21, b22, a30, a31, a32, a33, b30, b31, b32) = self._flat
        beta, r, dpsi, y = self.state
        # compensated (Kahan) sum: at constant speed s_k stays k * V * dt rounded once, not k times
        increment = 0.5 * (speed_mps + next_speed_mps) * self.dt - self._arc_carry
        s = self.arc_length_m
        step_curvature = self._step_curvature
        rho = step_curvature(s, s + increment) if step_curvature is not None else self._curvature_at(s)
        u, w = steering_rad, wind_force_n
        self.state = [
            a00 * beta + a01 * r + a02 * dpsi + a03 * y + b00 * u + b01 * rho + b02 * w,
            a10 * beta + a11 * r + a12 * dpsi + a13 * y + b10 * u + b11 * rho + b12 * w,
            a20 * beta + a21 * r + a22 * dpsi + a23 * y + b20 * u + b21 * rho + b22 * w,
            a30 * beta + a31 * r + a32 * dpsi + a33 * y + b30 * u + b31 * rho + b32 * w,
        ]
        total = s + increment
        self._arc_carry = (total - s) - increment
        self.arc_length_m = total

    @property
    def road(self):
        """The road whose curvature is the plant's input (a road with ``step_curvature`` is read with it)."""
        return self._road

    @road.setter
    def road(self, road) -> None:
        self._road = road
        self._step_curvature = getattr(road, "step_curvature", None)
        lookup = getattr(road, "float_curvature", None)  # the road's float lookup itself, one call a step
        self._curvature_at = lookup() if lookup is not None else road.curvature_at

    def _road_input(self, speed_mps: float, next_speed_mps: float) -> tuple[float, float]:
        """(curvature held over the step, the step's arc-length increment) with the compensated sum's carry."""
        increment = 0.5 * (speed_mps + next_speed_mps) * self.dt - self._arc_carry
        step_curvature = self._step_curvature
        s = self.arc_length_m
        rho = step_curvature(s, s + increment) if step_curvature is not None else self._curvature_at(s)
        return rho, increment

    def _advance_arc(self, increment: float) -> None:
        total = self.arc_length_m + increment
        self._arc_carry = (total - self.arc_length_m) - increment
        self.arc_length_m = total

    def _step_actuated(self, command_rad: float, wind_force_n: float, speed_mps: float, next_speed_mps: float) -> None:
        """One sample with the front-wheel angle a state (:class:`Steering`)."""
        rho, increment = self._road_input(speed_mps, next_speed_mps)
        mode, value = self.steering.plan(command_rad)
        x = self.state
        if mode == _LAG:
            new = _apply(self.lag_cells(speed_mps), [*x, self.steering.angle, value, rho, wind_force_n])
            self.state, self.steering.angle = new[:4], new[4]
        elif mode == _HOLD:
            self.state = _apply(self.cells(speed_mps), [*x, value, rho, wind_force_n])
        else:
            means, end = value
            rows = self.sub_cells(speed_mps)
            for mean in means:
                x = _apply(rows, [*x, mean, rho, wind_force_n])
            self.state, self.steering.angle = x, end
        self._advance_arc(increment)

    def path_state(self) -> tuple[float, float, float, float]:
        """(arc length s [m], lateral offset of the CG e [m], heading error dpsi [rad], y [m]) from the state.

        e = y - l_s sin(dpsi): the measurement model y = e + l_s sin(dpsi) inverted.
        """
        _, _, dpsi, y = self.state
        return self.arc_length_m, y - self.preview_m * math.sin(dpsi), dpsi, y

    def pose(self) -> tuple[float, float, float]:
        """CG position and heading in the world, placed on the track at the plant's arc length and offset."""
        track = self._track if self._track is not None else self.road.track()
        _, e, dpsi, _ = self.path_state()
        x, y, tangent = track.pose_at(self._origin_m + self.arc_length_m, e)
        return x, y, tangent + dpsi

    @property
    def yaw_rate_rps(self) -> float:
        return self.state[1]


def path_frame_matrices_many(plants, speeds_mps) -> list[tuple[np.ndarray, np.ndarray]]:
    """:meth:`PathFramePlant.matrices` of many plants at once, (Ad, Bd) per plant in order.

    The speed cells of plants without a lag are discretised together
    (:func:`dobdrive.agent.discretize.zoh_state_space_many`: one stacked matrix
    exponential per distinct car, equal to a plant's own to the last bits);
    a plant with a lag answers itself.  For the batched sweep, which builds
    thousands of cars.
    """
    out: list = [None] * len(plants)
    keys: dict = {}
    pending = []
    for j, (plant, speed) in enumerate(zip(plants, speeds_mps)):
        if plant.steering is not None and plant.actuator.time_constant_s > 0.0:
            out[j] = plant.matrices(speed)
            continue
        cell_speed = plant.cells.speed_of(plant.cells.index(speed))
        key = (plant.params, cell_speed, plant.virtual_mass_kg, plant.wind_arm_m, plant.friction, plant.dt)
        if key not in keys:
            keys[key] = len(keys)
        pending.append((j, keys[key]))
    if keys:
        continuous = [path_frame_matrices(params, speed, mass, arm, mu) for params, speed, mass, arm, mu, _ in keys]
        by_dt: dict = {}
        for index, key in enumerate(keys):
            by_dt.setdefault(key[5], []).append(index)
        ad_all, bd_all = np.empty((len(keys), 4, 4)), np.empty((len(keys), 4, 3))
        for dt, members in by_dt.items():
            ad, bd = zoh_state_space_many(np.array([continuous[i][0] for i in members]),
                                          np.array([continuous[i][1] for i in members]), dt)
            ad_all[members], bd_all[members] = ad, bd
        for j, index in pending:
            out[j] = (ad_all[index], bd_all[index])
    return out


def _global_matrices(params: VehicleParams, speed_mps: float, virtual_mass_kg: float, wind_arm_m: float,
                     friction: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (beta, r, psi) part of the single-track car: inputs [delta, F_wind]."""
    a_matrix, b_matrix = path_frame_matrices(params, speed_mps, virtual_mass_kg, wind_arm_m, friction)
    a3 = np.zeros((3, 3))
    a3[:2, :2] = a_matrix[:2, :2]
    a3[2, 1] = 1.0
    b3 = np.zeros((3, 2))
    b3[:2, 0] = b_matrix[:2, 0]
    b3[:2, 1] = b_matrix[:2, 2]
    return a3, b3


class GlobalSingleTrack:
    """Nonlinear single-track vehicle in global coordinates.

    State: CG position (x, y) [m], heading psi [rad, mathematical], side-slip
    beta [rad], yaw rate r [rad/s]; inputs steering delta_f [rad] and lateral
    wind force [N] (body frame).  Rows 1-2 of eq. (2) with linear tyres.  With a
    steering actuator the front-wheel angle is a state too (:class:`Steering`).
    """

    def __init__(self, params: VehicleParams, virtual_mass_kg: float, dt: float, set_speed_mps: float,
                 wind_arm_m: float = 0.0, friction: float = 1.0, actuator: ActuatorParams = IDEAL) -> None:
        self.params = params
        self.virtual_mass_kg = float(virtual_mass_kg)
        self.dt = float(dt)
        self.preview_m = params.preview_distance_m
        self.actuator = actuator
        self.steering = None if actuator.ideal else Steering(actuator, dt)
        self._last_steering = 0.0
        mass = self.virtual_mass_kg

        def build(speed_mps: float, step_s: float = self.dt) -> tuple:
            return _rows(*zoh_state_space(*_global_matrices(params, speed_mps, mass, wind_arm_m, friction), step_s))

        self.cells = SpeedCells(build, set_speed_mps)
        if self.steering is not None:
            tau = actuator.time_constant_s

            def build_lag(speed_mps: float) -> tuple:
                a3, b3 = _global_matrices(params, speed_mps, mass, wind_arm_m, friction)
                return _rows(*zoh_state_space(*with_steering_lag(a3, b3, tau), self.dt))

            self.lag_cells = SpeedCells(build_lag if tau > 0.0 else (lambda v: None), set_speed_mps)
            self.sub_cells = SpeedCells(lambda v: build(v, self.dt / ACTUATOR_SUBSTEPS), set_speed_mps)
        self._speed = None
        self._flat = ()
        self.reset(0.0, 0.0, 0.0)

    def reset(self, x_m: float, y_m: float, heading_rad: float, side_slip_rad: float = 0.0,
              yaw_rate_rps: float = 0.0) -> None:
        """Set the state."""
        self.x, self.y, self.heading = float(x_m), float(y_m), float(heading_rad)
        self.side_slip, self.yaw_rate_rps = float(side_slip_rad), float(yaw_rate_rps)

    def start_at(self, path_state, arc_length_m: float, track, origin_m: float = 0.0, steering_rad: float = 0.0) -> None:
        """Start from a path-frame state [beta, r, dpsi, y] at arc length s on ``track`` (and the front-wheel angle
        ``steering_rad`` [rad])."""
        beta, r, dpsi, y = (float(v) for v in path_state)
        e = y - self.preview_m * math.sin(dpsi)
        x, yy, tangent = track.pose_at(origin_m + arc_length_m, e)
        self.reset(x, yy, tangent + dpsi, beta, r)
        self._last_steering = float(steering_rad)
        if self.steering is not None:
            self.steering.angle = float(steering_rad)

    @property
    def steering_angle_rad(self) -> float:
        """The front-wheel angle reached in the last step [rad] (the command itself with the ideal actuator)."""
        return self.steering.angle if self.steering is not None else self._last_steering

    def step(self, steering_rad: float, wind_force_n: float, speed_mps: float, next_speed_mps: float) -> None:
        """Advance one sample (``steering_rad``: the front-wheel angle, or with an actuator its command)."""
        if self.steering is not None:
            self._step_actuated(steering_rad, wind_force_n, speed_mps, next_speed_mps)
            return
        self._last_steering = steering_rad
        if speed_mps != self._speed:
            self._flat = sum(self.cells(speed_mps), ())
            self._speed = speed_mps
        a00, a01, a02, b00, b01, a10, a11, a12, b10, b11, a20, a21, a22, b20, b21 = self._flat
        beta, r, psi = self.side_slip, self.yaw_rate_rps, self.heading
        u, w = steering_rad, wind_force_n
        nb = a00 * beta + a01 * r + a02 * psi + b00 * u + b01 * w
        nr = a10 * beta + a11 * r + a12 * psi + b10 * u + b11 * w
        npsi = a20 * beta + a21 * r + a22 * psi + b20 * u + b21 * w
        course = 0.5 * (psi + beta + npsi + nb)
        distance = 0.5 * (speed_mps + next_speed_mps) * self.dt
        self.x += distance * math.cos(course)
        self.y += distance * math.sin(course)
        self.side_slip, self.yaw_rate_rps, self.heading = nb, nr, npsi

    def _step_actuated(self, command_rad: float, wind_force_n: float, speed_mps: float, next_speed_mps: float) -> None:
        """One sample with the front-wheel angle a state (:class:`Steering`)."""
        mode, value = self.steering.plan(command_rad)
        distance = 0.5 * (speed_mps + next_speed_mps) * self.dt
        if mode == _LAG:
            beta, r, psi, angle = _apply(self.lag_cells(speed_mps), [self.side_slip, self.yaw_rate_rps, self.heading,
                                                                     self.steering.angle, value, wind_force_n])
            self._move(beta, r, psi, distance)
            self.steering.angle = angle
        elif mode == _HOLD:
            self._move(*_apply(self.cells(speed_mps), [self.side_slip, self.yaw_rate_rps, self.heading, value,
                                                        wind_force_n]), distance)
        else:
            means, end = value
            rows = self.sub_cells(speed_mps)
            for mean in means:
                self._move(*_apply(rows, [self.side_slip, self.yaw_rate_rps, self.heading, mean, wind_force_n]),
                           distance / ACTUATOR_SUBSTEPS)
            self.steering.angle = end

    def _move(self, beta: float, r: float, psi: float, distance: float) -> None:
        """Move the CG ``distance`` [m] along the mid-point course angle to the new (beta, r, psi)."""
        course = 0.5 * (self.heading + self.side_slip + psi + beta)
        self.x += distance * math.cos(course)
        self.y += distance * math.sin(course)
        self.side_slip, self.yaw_rate_rps, self.heading = beta, r, psi

    def pose(self) -> tuple[float, float, float]:
        """CG position and heading."""
        return self.x, self.y, self.heading
