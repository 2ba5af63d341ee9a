"""Single-track (bicycle) lateral model in the path frame (paper eq. 1-3 and 5).

The dynamics are pure functions of the parameters and the operating point; they
return matrices and hold no state.  Integration lives in :mod:`dobdrive.agent.discretize`.

State ``x = [beta, r, dpsi, y]``:

=========  =========================================================  ======
beta       vehicle side-slip angle                                     rad
r          yaw rate                                                    rad/s
dpsi       yaw angle error with respect to the path                   rad
y          lateral deviation at the preview distance l_s              m
=========  =========================================================  ======

Input ``w = [delta_f, rho_ref, F_wind]``: front-wheel steering angle [rad], path
curvature [1/m] and crosswind force [N].
"""

from __future__ import annotations

import numpy as np

from dobdrive.agent.errors import InputError
from dobdrive.agent.params import VehicleParams

__all__ = [
    "PUBLISHED_GN_NUM_S",
    "PUBLISHED_GN_DEN_S",
    "DEVIATION_OUTPUT",
    "path_frame_matrices",
    "siso_numerator",
    "steering_to_deviation_tf",
    "steady_cornering",
    "single_track_derivative",
    "with_steering_lag",
]

# Paper eq. (21), as printed: G_n(s) = num / (s^2 * den_quadratic).
PUBLISHED_GN_NUM_S = (4713.0, 1.598e5, 7.51e5)
PUBLISHED_GN_DEN_S = (1.242, 933.8, 10610.0, 0.0, 0.0)


def path_frame_matrices(
    params: VehicleParams,
    speed_mps: float,
    virtual_mass_kg: float,
    wind_arm_m: float = 0.0,
    friction: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous single-track model in the path frame, paper eq. (2)-(3).

    Parameters
    ----------
    params : VehicleParams
        Parameter set (Table I or the eq. 21 set).
    speed_mps : float
        Vehicle speed V [m/s], > 0.
    virtual_mass_kg : float
        Virtual mass m~ = m / mu [kg], > 0; used in a_11, a_12 and b_11 (eq. 3).
    wind_arm_m : float
        l_wind, distance from the crosswind's point of action to the CG [m].
    friction : float
        Road-tyre friction mu [-]; only the crosswind term uses the physical mass
        m = mu * m~ (eq. 2), the tyre terms use m~.

    Returns
    -------
    A : ndarray, shape (4, 4)
        System matrix of eq. (2).  a_22 uses the dimensionally correct
        -(c_r l_r^2 + c_f l_f^2) / (J V) (docs/paper-notes.md section 2).
    B : ndarray, shape (4, 3)
        Input matrix for ``[delta_f, rho_ref, F_wind]``.
    """
    if not speed_mps > 0.0:
        raise InputError(f"speed: must be > 0 m/s (got {speed_mps})")
    if not virtual_mass_kg > 0.0:
        raise InputError(f"mass: must be > 0 kg (got {virtual_mass_kg})")
    v = float(speed_mps)
    m = float(virtual_mass_kg)
    return _system_matrix(params, v, m), _input_matrix(params, v, m, wind_arm_m, friction)


def _system_matrix(params: VehicleParams, v: float, m: float) -> np.ndarray:
    """A of eq. (2) at speed ``v`` [m/s] and virtual mass ``m`` [kg] (checked by :func:`path_frame_matrices`).

    Returns
    -------
    ndarray, shape (4, 4)
        Rows beta', r', dpsi', y' on the columns beta [rad], r [rad/s], dpsi [rad], y [m].
    """
    cf = params.cornering_stiffness_front_npr
    cr = params.cornering_stiffness_rear_npr
    lf = params.cg_to_front_axle_m
    lr = params.cg_to_rear_axle_m
    inertia = params.yaw_inertia_kgm2
    ls = params.preview_distance_m

    a11 = -(cr + cf) / (m * v)
    a12 = -1.0 + (cr * lr - cf * lf) / (m * v * v)
    a21 = (cr * lr - cf * lf) / inertia
    a22 = -(cr * lr * lr + cf * lf * lf) / (inertia * v)
    return np.array(
        [
            [a11, a12, 0.0, 0.0],
            [a21, a22, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [v, ls, v, 0.0],
        ]
    )


def _input_matrix(params: VehicleParams, v: float, m: float, wind_arm_m: float, friction: float) -> np.ndarray:
    """B of eq. (2) at speed ``v`` [m/s] and virtual mass ``m`` [kg]: the tyre term on m, the crosswind's on the
    physical mass ``friction * m`` [kg] with its arm ``wind_arm_m`` [m].

    Returns
    -------
    ndarray, shape (4, 3)
        The columns of ``[delta_f, rho_ref, F_wind]`` ([rad], [1/m], [N]).
    """
    cf = params.cornering_stiffness_front_npr
    lf = params.cg_to_front_axle_m
    inertia = params.yaw_inertia_kgm2
    ls = params.preview_distance_m

    b11 = cf / (m * v)
    b21 = cf * lf / inertia
    physical_mass = friction * m
    return np.array(
        [
            [b11, 0.0, 1.0 / (physical_mass * v)],
            [b21, 0.0, wind_arm_m / inertia],
            [0.0, -v, 0.0],
            [0.0, -ls * v, 0.0],
        ]
    )


DEVIATION_OUTPUT = np.array([0.0, 0.0, 0.0, 1.0])  # y = x[3]


def siso_numerator(a_matrix: np.ndarray, b_col: np.ndarray, c_row: np.ndarray) -> np.ndarray:
    """Numerator of c (sI - A)^-1 b over det(sI - A), by the adjugate identity
    c adj(sI - A) b = det(sI - A + b c) - det(sI - A); descending powers, same length as np.poly(A).

    Works for a continuous A (in s) and a discrete Ad (in z) alike.
    """
    return np.real(np.poly(a_matrix - np.outer(b_col, c_row))) - np.real(np.poly(a_matrix))


def steering_to_deviation_tf(
    params: VehicleParams, speed_mps: float, virtual_mass_kg: float
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous G(s) = y / delta_f of eq. (5), as (num, den) in descending powers of s.

    The denominator is monic.  For the ``eq21`` set at 60 km/h and 2000 kg this is
    the paper's eq. (21) with the s^4 coefficient corrected (docs/paper-notes.md section 2).
    """
    a_matrix, b_matrix = path_frame_matrices(params, speed_mps, virtual_mass_kg)
    den = np.poly(a_matrix)
    num = siso_numerator(a_matrix, b_matrix[:, 0], DEVIATION_OUTPUT)
    num = np.trim_zeros(np.where(np.abs(num) < 1e-9 * np.max(np.abs(num)), 0.0, num), "f")
    den = np.where(np.abs(den) < 1e-12 * np.max(np.abs(den)), 0.0, den)
    return num, den


def steady_cornering(
    params: VehicleParams, speed_mps: float, virtual_mass_kg: float, curvature_1pm: float
) -> tuple[np.ndarray, float]:
    """Steady-state cornering on the path at constant curvature (y = 0).

    Solves rows 1-2 of eq. (1) for (beta, delta_f) with r = V rho, then the heading
    error that keeps y' = 0: V beta + l_s r + V dpsi - l_s V rho = 0, i.e. dpsi = -beta.

    Returns
    -------
    state : ndarray, shape (4,)
        ``[beta, r, dpsi, 0]``.
    steering_rad : float
        The steady front-wheel angle delta_f [rad].
    """
    a_matrix, b_matrix = path_frame_matrices(params, speed_mps, virtual_mass_kg)
    yaw_rate = speed_mps * curvature_1pm
    lhs = np.array([[a_matrix[0, 0], b_matrix[0, 0]], [a_matrix[1, 0], b_matrix[1, 0]]])
    rhs = -np.array([a_matrix[0, 1], a_matrix[1, 1]]) * yaw_rate
    side_slip, steering = np.linalg.solve(lhs, rhs)
    heading_error = -(
        a_matrix[3, 0] * side_slip + a_matrix[3, 1] * yaw_rate + b_matrix[3, 1] * curvature_1pm
    ) / a_matrix[3, 2]
    return np.array([side_slip, yaw_rate, heading_error, 0.0]), float(steering)


def single_track_derivative(state, steering_rad: float, wind_force_n: float, speed_mps: float,
                            params: VehicleParams, virtual_mass_kg: float, wind_arm_m: float = 0.0,
                            friction: float = 1.0) -> np.ndarray:
    """Time derivative of the single-track car in global coordinates (pure function, no integrator).

    State ``[x, y, psi, beta, r]``: CG position [m], heading [rad, mathematical],
    side-slip [rad], yaw rate [rad/s].  Rows 1-2 of eq. (2) with linear tyres
    give (beta', r'); the CG moves along the course angle psi + beta at speed V.
    :class:`dobdrive.agent.plants.GlobalSingleTrack` integrates the same equations (exact
    ZOH for the linear part); the tests integrate this function with RK4 as an
    independent reference.
    """
    x, y, psi, beta, r = (float(v) for v in state)
    a_matrix, b_matrix = path_frame_matrices(params, speed_mps, virtual_mass_kg, wind_arm_m, friction)
    beta_dot = a_matrix[0, 0] * beta + a_matrix[0, 1] * r + b_matrix[0, 0] * steering_rad + b_matrix[0, 2] * wind_force_n
    r_dot = a_matrix[1, 0] * beta + a_matrix[1, 1] * r + b_matrix[1, 0] * steering_rad + b_matrix[1, 2] * wind_force_n
    course = psi + beta
    return np.array([speed_mps * np.cos(course), speed_mps * np.sin(course), r, beta_dot, r_dot])


def with_steering_lag(a_matrix: np.ndarray, b_matrix: np.ndarray, time_constant_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The model with its front-wheel angle (input column 0) a first-order lag state (the steering actuator).

    ``x' = A x + B [delta, w...]`` with ``delta' = (target - delta) / tau`` becomes
    ``[x; delta]' = A' [x; delta] + B' [target, w...]``: A' = [[A, b_delta], [0, -1/tau]],
    B' = [[0, B_w], [1/tau, 0]].  Pure function of the matrices and tau [s] > 0.
    """
    if not time_constant_s > 0.0:
        raise InputError(f"actuator.time_constant_s: must be > 0 s for a lag (got {time_constant_s})")
    n, m = b_matrix.shape
    a_aug = np.zeros((n + 1, n + 1))
    a_aug[:n, :n] = a_matrix
    a_aug[:n, n] = b_matrix[:, 0]
    a_aug[n, n] = -1.0 / time_constant_s
    b_aug = np.zeros((n + 1, m))
    b_aug[:n, 1:] = b_matrix[:, 1:]
    b_aug[n, 0] = 1.0 / time_constant_s
    return a_aug, b_aug
