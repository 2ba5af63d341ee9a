"""The field's standard lateral controllers, written to the contract, so the DOB can be compared with them.

:class:`Stanley`
    Front-axle cross-track error plus heading error (Hoffmann, Tomlin,
    Montemerlo, Thrun, "Autonomous automobile trajectory tracking for off-road
    driving", ACC 2007): ``delta = -dpsi - atan(k e_f / (k_soft + V))`` with
    ``e_f = e + l_f sin(dpsi)`` the lateral offset of the front axle.  Default
    gain k = 2.5 1/s (Stanley's published value is of this order; it is stable
    at all four corners of the paper's box here).  Like the original it has no
    curvature feed-forward (the option ``feedforward = true`` adds the
    kinematic ``L kappa``).
:class:`LQR`
    Discrete LQR (python-control ``dlqr``) on the path-frame model of eq. (2)
    at the nominal point (the parameter set's nominal mass, the set speed),
    with curvature feed-forward from ``context.road``: the steady-cornering
    state and steering for the curvature at the car, x_ss(rho), u_ss(rho)
    (linear in rho), so ``u = u_ss - K (x^ - x_ss)``.  Side-slip and yaw rate
    are not measured: a steady-state Kalman predictor on the same model (its gain
    from ``dlqr`` on the dual system) estimates them from y and dpsi, with the
    commanded steering and the road's curvature as known inputs.
"""

from __future__ import annotations

import math

import numpy as np

from dobdrive.agent.discretize import zoh_state_space
from dobdrive.agent.errors import InputError
from dobdrive.agent.model import path_frame_matrices, steady_cornering

__all__ = ["Stanley", "LQR"]


def _positive(name: str, value, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
            value < 0 if allow_zero else value <= 0):
        raise InputError(f"{name}: must be a {'non-negative' if allow_zero else 'positive'} number (got {value!r})")
    return float(value)


class Stanley:
    """Stanley lateral control (Hoffmann et al. 2007), see the module docstring.

    Options: ``gain`` k [1/s] (default 2.5), ``softening_mps`` k_soft [m/s]
    (default 1), ``feedforward`` (default false), ``max_steer_rad`` (default 0.6).
    """

    def __init__(self, context, gain: float = 2.5, softening_mps: float = 1.0, feedforward: bool = False,
                 max_steer_rad: float = 0.6) -> None:
        self.gain = _positive("gain", gain)
        self.softening = _positive("softening_mps", softening_mps)
        self.max_steer = _positive("max_steer_rad", max_steer_rad)
        self.feedforward = bool(feedforward)
        self.front_m = context.vehicle.cg_to_front_axle_m
        self.wheelbase_m = context.vehicle.wheelbase_m
        self.road = context.road

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def step(self, m) -> float:
        dpsi = m.heading_error_rad
        front_offset = m.lateral_offset_m - m.lateral_reference_m + self.front_m * math.sin(dpsi)
        steer = -dpsi - math.atan(self.gain * front_offset / (self.softening + m.speed_mps))
        if self.feedforward:
            steer += self.wheelbase_m * self.road.curvature_at(m.arc_length_m + self.front_m)
        return max(-self.max_steer, min(self.max_steer, steer))


class LQR:
    """Discrete LQR with curvature feed-forward and a Kalman predictor (see the module docstring).

    Options: ``q_lateral`` (weight on y [1/m^2], default 10), ``q_heading``
    (on dpsi [1/rad^2], default 1), ``r_steer`` (on delta [1/rad^2], default 1),
    ``preview_s`` (the curvature feed-forward is read this far ahead [s], default 0).
    """

    def __init__(self, context, q_lateral: float = 10.0, q_heading: float = 1.0, r_steer: float = 1.0,
                 preview_s: float = 0.0) -> None:
        import control  # set-up only: the reference tool for dlqr

        vehicle = context.vehicle
        dt = context.sample_time_s
        speed = context.nominal_speed_mps
        mass = vehicle.nominal_mass_kg / vehicle.nominal_friction
        a_matrix, b_matrix = path_frame_matrices(vehicle, speed, mass)
        ad, bd = zoh_state_space(a_matrix, b_matrix, dt)
        self._ad, self._bd = ad, bd
        q = np.diag([0.0, 0.0, _positive("q_heading", q_heading, True), _positive("q_lateral", q_lateral, True)])
        r = np.array([[_positive("r_steer", r_steer)]])
        gain, _, _ = control.dlqr(ad, bd[:, :1], q, r)
        self._k = np.asarray(gain, dtype=float).ravel()
        # steady cornering per unit curvature (y = 0): x_ss = rho * x1, u_ss = rho * u1
        x1, u1 = steady_cornering(vehicle, speed, mass, 1.0)
        self._x1, self._u1 = x1, u1
        # Kalman predictor gain from the dual LQR: outputs dpsi and y, noise on the steering and curvature inputs
        c = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        w = bd[:, :2] @ np.diag([1e-4, 1e-6]) @ bd[:, :2].T + 1e-12 * np.eye(4)
        v = np.diag([1e-6, 1e-6])
        observer, _, _ = control.dlqr(ad.T, c.T, w, v)
        self._l = np.asarray(observer, dtype=float).T  # x^+ = A x^ + B u + L (m - C x^)
        self._c = c
        self.road = context.road
        self.dt = dt
        self.preview_m = _positive("preview_s", preview_s, True) * speed
        self.reset()

    def reset(self) -> None:
        self._x = np.zeros(4)
        self._last_u = 0.0
        self._last_rho = 0.0
        self._last_measured = np.zeros(2)
        self._started = False
        self.estimate = 0.0

    def warm_start(self, steering_rad: float, curvature_1pm: float) -> None:
        """Hook: start the predictor in steady cornering (the car's state is the steady one)."""
        self.reset()
        self._x = self._x1 * curvature_1pm
        self._last_u = steering_rad
        self._last_rho = curvature_1pm
        self._last_measured = self._c @ self._x  # what the steady car showed: no innovation at the first step
        self._started = True

    def step(self, m) -> float:
        measured = np.array([m.heading_error_rad, m.lateral_deviation_m - m.lateral_reference_m])
        if self._started:  # predict from the last sample with what was commanded and the road then
            inputs = np.array([self._last_u, self._last_rho, 0.0])
            self._x = self._ad @ self._x + self._bd @ inputs + self._l @ (self._last_measured - self._c @ self._x)
        else:
            self._x = np.array([0.0, 0.0, measured[0], measured[1]])
            self._started = True
        self._last_measured = measured
        # the estimate for this sample, corrected by this sample's measurement
        estimate = self._x.copy()
        estimate[2:] = measured
        rho = self.road.curvature_at(m.arc_length_m + self.preview_m)
        rho_now = self.road.curvature_at(m.arc_length_m)
        u = self._u1 * rho - float(self._k @ (estimate - self._x1 * rho))
        self._last_u = u
        self._last_rho = rho_now
        self.estimate = float(estimate[0])
        return u
