"""A plant with tyres that saturate: CommonRoad's single-track drift model (``commonroad-vehicle-models``, BSD).

:class:`CommonRoadSingleTrack` has the protocol of :class:`dobdrive.agent.plants.GlobalSingleTrack`
(``start_at``, ``step``, ``pose``, ``yaw_rate_rps``, ``reset``); its dynamics are the
package's own ``vehiclemodels.vehicle_dynamics_std.vehicle_dynamics_std`` (single track,
Pacejka magic-formula tyres with combined slip, wheel spin dynamics, blended with a
kinematic model below 0.2 m/s), called as it is; nothing of the tyre is written here.

The mapping of a dobdrive car onto CommonRoad's parameter object (:func:`commonroad_parameters`)
    mass ``m`` = the run's mass (on this plant the *physical* mass: friction is a grip
    limit here, not the virtual mass m / mu of the linear plants), yaw inertia ``I_z`` = J,
    axle distances ``a`` = l_f and ``b`` = l_r from the :class:`dobdrive.agent.params.VehicleParams`;
    everything else (the tyre coefficients, wheel inertia 1.7 kg m^2, rolling radius
    0.344 m, sprung-mass CG height 0.614 m, rear-wheel drive, brake split, the speed
    limits) from CommonRoad's vehicle 2, the BMW 320i: of the three shipped cars it is
    the saloon (vehicle 3 is a van with a 0.80 m CG), with the wheelbase closest to
    dobdrive's (2.58 m against 2.85 m) and a top speed (50.8 m/s) above every dobdrive
    scenario (the model cuts the acceleration to 0 above it).
Cornering stiffness
    The package runs *one* tyre on both axles, and its small-slip stiffness is
    ``-p_ky1 F_z`` (21.92 F_z per rad): each axle's stiffness is proportional to its
    static load, so the model is neutral-steer for every car and every scaling of the
    tyre (K = m/L (l_r/c_f - l_f/c_r) = 0 with c = 21.92 F_z).  dobdrive's ``eq21`` set
    (c_f = 190,000, c_r = 500,000 N/rad: 17.8 and 55.8 per rad of the axle loads at
    2000 kg) is strongly understeering, and its rear axle is not a tyre that exists.
    No scaling of the shared tyre reproduces it: scaled to eq21's front axle or to its
    total, the linear car still differs from eq21's in the closed loop as much as the
    unscaled one does (the paper's PD on the ellipse at 90 km/h, 1600 kg: unstable with
    the front-matched and the unscaled tyre, 0.045 m RMS with the total-matched one, 0.075 m
    with eq21).  So the shipped tyre is kept as it is (``cornering_scale = 1``, a factor
    on ``p_ky1`` for a study), and the car this plant equals at small slip is
    :func:`equivalent_linear_params` (c_f = 233,500, c_r = 196,600 N/rad at 2000 kg).
Friction
    The shipped tyre's data are for a dry road (peak mu_y = ``p_dy1`` = 1.05, mu_x =
    ``p_dx1`` = 1.17); a road of friction mu scales both peaks by mu (Pacejka's
    friction scaling factor lambda_mu, which the package fixes at 1): the grip limit is
    mu p_dy1 F_z, the small-slip stiffness ``p_ky1 F_z`` stays (B = K / (C D) grows), as
    on a wet road.  The friction under the tyres may change every sample:
    ``step(..., friction=mu)`` (or :meth:`CommonRoadSingleTrack.set_friction`).
A quirk of the package, kept
    Its longitudinal formula adds the vertical shift ``p_vx1 F_z`` (a force) inside the
    sine (an angle), so a free-rolling wheel settles at a load-dependent slip (-0.27% at
    1600 kg, -0.67% at 3200 kg), which the combined-slip shift ``r_vy1`` turns into a
    small lateral force: the whole of the 0.6-1.3% by which this plant and its linear
    car differ at 0.5 m/s^2 (tests/agent/test_tyre_plants.py).
Inputs the package has not
    The steering angle is a state of the CommonRoad model (its input is the steering
    rate); dobdrive's front-wheel angle is held over each sample (rate 0), as on the
    other plants, and not limited (an actuator's limits belong to the actuator).  The
    crosswind is a lateral body force at the CG plus its yaw moment
    ``wind_arm_m * F`` (as on :class:`~dobdrive.agent.plants.GlobalSingleTrack`), added to the
    package's derivative (:func:`std_derivative`).  The speed is held at the host's by
    a longitudinal controller on the package's acceleration input (which it turns into
    engine / brake torque on the wheels): the host's speed ramp as feedforward plus
    ``speed_gain_1ps`` (2 1/s, a 0.5 s time constant) times the speed error; the steady
    error is the tyres' drag over m k: 0.03 m/s on the 90 km/h, R = 180 m arc.
Integration
    Classic RK4 with ``n`` equal substeps per sample.  The wheel spin is the stiff part:
    its eigenvalue is about -R_w^2 p_kx1 F_z / (I_y_w v) (-1900 1/s at 50 km/h and
    3200 kg, -26,000 1/s at 1 m/s and 3200 kg; checked against the Jacobian of the package's
    function), so ``n`` is chosen each sample so that h |lambda| <= 2 (RK4 is stable to
    2.785 on the real axis): 4 substeps at 90 km/h and 2000 kg, 10 at 50 km/h and 3200 kg.
    A car crawling at 1 m/s needs ~140, a car sliding sideways more (its wheel centres
    are slow): the plant is slow there, never unstable.

The multi-body model (``vehicle_dynamics_mb``) is not offered: it runs at a usable speed
(35 us a call against std's 16; with dobdrive's car mapped on it, 2,500 samples/s at the 2
RK4 substeps its wheel modes need at 90 km/h and 2000 kg, 1,100 at 5 at 50 km/h and 3200 kg),
but driving straight ahead with the wheel held at 0 the package's own BMW 320i rolls in a
self-excited limit cycle of +-0.004 rad with +-2.5 cm/s of lateral velocity (its tyre switches
the shifts p_hy1, p_vy1 with the sign of the camber; with them at 0 the cycle is gone), an
artefact at the scale of the centimetres this study measures; and it needs some 30 suspension
fields dobdrive's car has not.

The package is optional (``pip install commonroad-vehicle-models``, the ``tyres``
extra); without it the plant's constructor raises :class:`dobdrive.agent.errors.InputError`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

from dobdrive.agent.actuator import IDEAL, ActuatorParams, advance_angle
from dobdrive.agent.errors import InputError
from dobdrive.agent.params import GRAVITY_MPS2, VehicleParams

__all__ = [
    "MISSING_PACKAGE",
    "COMMONROAD_VEHICLE",
    "commonroad_parameters",
    "equivalent_linear_params",
    "std_derivative",
    "rk4",
    "wheel_spin_rate_1ps",
    "CommonRoadSingleTrack",
]

MISSING_PACKAGE = ("plant: commonroad-std needs the commonroad-vehicle-models package "
                   "(pip install commonroad-vehicle-models)")
COMMONROAD_VEHICLE = 2  # CommonRoad's vehicle 2, the BMW 320i (module docstring)
BLEND_SPEED_MPS = 0.2  # vehicle_dynamics_std's v_s: below it the kinematic model takes over
BLEND_WIDTH_MPS = 0.05  # its v_b: the width of the tanh blend
RK4_STEP_BOUND = 2.0  # h |lambda| of the stiffest mode per RK4 substep (the real-axis limit is 2.785)
MAX_SUBSTEPS = 2000


def _package():
    """The package's dynamics function and parameter loader, or the one-line hint to install it."""
    try:
        from vehiclemodels.vehicle_dynamics_std import vehicle_dynamics_std
        from vehiclemodels.vehicle_parameters import setup_vehicle_parameters
    except ImportError:
        raise InputError(MISSING_PACKAGE) from None
    return vehicle_dynamics_std, setup_vehicle_parameters


@lru_cache(maxsize=8)
def _shipped_vehicle(vehicle_id: int):
    """CommonRoad's shipped parameter object (never modified: every mapping is a copy)."""
    return _package()[1](vehicle_id)


def commonroad_parameters(params: VehicleParams, mass_kg: float, friction: float = 1.0,
                          cornering_scale: float = 1.0, vehicle_id: int = COMMONROAD_VEHICLE):
    """CommonRoad's parameter object for a dobdrive car on a road of friction ``friction``.

    Parameters
    ----------
    params : VehicleParams
        Yaw inertia J [kg m^2] and axle distances l_f, l_r [m] are taken from it (its
        cornering stiffnesses are not: see the module docstring).
    mass_kg : float
        Physical mass m [kg], > 0.
    friction : float
        Road friction mu [-], > 0: both tyre peaks (``p_dy1``, ``p_dx1``) times mu.
    cornering_scale : float
        Factor on the tyre's small-slip cornering stiffness ``p_ky1`` [-], > 0.
    vehicle_id : int
        CommonRoad's shipped vehicle the remaining fields come from (1, 2 or 3).

    Returns
    -------
    vehiclemodels.vehicle_parameters.VehicleParameters
        A new object (the shipped one is not modified).
    """
    for name, value in (("mass_kg", mass_kg), ("friction", friction), ("cornering_scale", cornering_scale)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise InputError(f"plant: {name} must be a finite number > 0 (got {value!r})")
    base = _shipped_vehicle(int(vehicle_id))
    tire = replace(base.tire, p_dy1=base.tire.p_dy1 * friction, p_dx1=base.tire.p_dx1 * friction,
                   p_ky1=base.tire.p_ky1 * cornering_scale)
    return replace(base, m=float(mass_kg), a=params.cg_to_front_axle_m, b=params.cg_to_rear_axle_m,
                   I_z=params.yaw_inertia_kgm2, tire=tire)


def equivalent_linear_params(params: VehicleParams, mass_kg: float, cornering_scale: float = 1.0,
                             vehicle_id: int = COMMONROAD_VEHICLE) -> VehicleParams:
    """The linear-tyre parameter set this plant equals at small slip, at constant speed.

    c_f = -p_ky1 F_zf and c_r = -p_ky1 F_zr with the static axle loads
    F_zf = m g l_r / L, F_zr = m g l_f / L; everything else is ``params``'.  (For a
    warm-up on the path-frame model, or the linear plant to compare this one with.)
    """
    p = commonroad_parameters(params, mass_kg, 1.0, cornering_scale, vehicle_id)
    weight = mass_kg * GRAVITY_MPS2 / params.wheelbase_m
    return replace(params, name=f"{params.name}+commonroad-std-linear",
                   cornering_stiffness_front_npr=-p.tire.p_ky1 * weight * params.cg_to_rear_axle_m,
                   cornering_stiffness_rear_npr=-p.tire.p_ky1 * weight * params.cg_to_front_axle_m)


def std_derivative(state, acceleration_mps2: float, wind_force_n: float, wind_arm_m: float, p,
                   dynamics=None) -> list:
    """Time derivative of CommonRoad's single-track drift model with a crosswind (a pure function).

    Parameters
    ----------
    state : sequence of 9 floats
        CommonRoad's state: CG x, y [m], front-wheel angle delta [rad], speed v [m/s],
        heading psi [rad], yaw rate r [rad/s], side-slip beta [rad], front and rear wheel
        speeds [rad/s].
    acceleration_mps2 : float
        The package's longitudinal input [m/s^2] (engine / brake torque m R_w a).
    wind_force_n, wind_arm_m : float
        Lateral body force F at the CG [N] and the lever of its yaw moment [m].
    p : VehicleParameters
    dynamics : callable, optional
        ``vehicle_dynamics_std`` (looked up when None; the plant passes it to save the look-up).

    Returns
    -------
    list of 9 floats
        The package's derivative (steering rate 0: the angle is held) plus the wind:
        v' += F sin(beta) / m, beta' += F cos(beta) / (m v), r' += l F / I_z, weighted
        by the package's own blend towards the kinematic model at low speed (which
        has no lateral dynamics for a force to act on).
    """
    if dynamics is None:
        dynamics = _package()[0]
    f = dynamics(list(state), [0.0, acceleration_mps2], p)  # a copy: the package clips wheel speeds in place
    if wind_force_n:
        v, beta = state[3], state[6]
        weight = 0.5 * (math.tanh((v - BLEND_SPEED_MPS) / BLEND_WIDTH_MPS) + 1.0)
        force = weight * wind_force_n
        f[3] += force * math.sin(beta) / p.m
        f[5] += force * wind_arm_m / p.I_z
        if v > 0.5 * BLEND_SPEED_MPS:  # the package's v_min: beta' is 0 below it
            f[6] += force * math.cos(beta) / (p.m * v)
    return f


def rk4(rhs, state, t0_s: float, dt_s: float, substeps: int) -> list:
    """Classic fourth-order Runge-Kutta over ``dt_s`` in ``substeps`` equal steps; ``rhs(t, x) -> dx/dt``."""
    h = dt_s / substeps
    x = list(state)
    t = t0_s
    for _ in range(substeps):
        k1 = rhs(t, x)
        k2 = rhs(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k1)])
        k3 = rhs(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k2)])
        k4 = rhs(t + h, [a + h * b for a, b in zip(x, k3)])
        x = [a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        t += h
    return x


def wheel_spin_rate_1ps(p, state) -> float:
    """|lambda| of the wheel spin mode, the model's stiffest [1/s]: R_w^2 dF_x/ds / (I_y_w u_w).

    dF_x/ds = p_kx1 F_z on the more loaded axle at rest (the magic formula is steepest at
    zero slip); u_w is the slower wheel centre's longitudinal speed (the package's slip is
    1 - R_w omega / max(u_w, v_min): a car sliding sideways has slow wheel centres), the
    package's blend weight applied at low speed; its ``1/0.02`` s kinematic wheel law is
    added.  Within 1% of the Jacobian's eigenvalue at 1-25 m/s straight ahead.
    """
    v, delta, r, beta = state[3], state[2], state[5], state[6]
    rear = v * math.cos(beta)
    front = rear * math.cos(delta) + (v * math.sin(beta) + p.a * r) * math.sin(delta)
    wheel_speed = max(min(front, rear), 0.5 * BLEND_SPEED_MPS)
    axle_load = p.m * GRAVITY_MPS2 * max(p.a, p.b) / (p.a + p.b)
    weight = 0.5 * (math.tanh((v - BLEND_SPEED_MPS) / BLEND_WIDTH_MPS) + 1.0)
    return weight * p.R_w ** 2 * p.tire.p_kx1 * axle_load / (p.I_y_w * wheel_speed) + 1.0 / 0.02


class CommonRoadSingleTrack:
    """CommonRoad's single-track drift model (Pacejka tyres, wheel dynamics) as a dobdrive plant.

    Same protocol as :class:`dobdrive.agent.plants.GlobalSingleTrack`; the module docstring
    says how the car is mapped, how friction and wind enter and how it is integrated.

    Parameters
    ----------
    params : VehicleParams
        J, l_f, l_r and l_s (the preview distance of a path-frame start).
    mass_kg : float
        Physical mass [kg] (not a virtual mass m / mu: friction is a grip limit here).
    dt : float
        Sample time [s].
    set_speed_mps : float
        The speed a start puts the car at [m/s].
    wind_arm_m : float
        Lever of the crosswind's yaw moment [m].
    friction : float
        Road friction mu under the tyres until ``step(..., friction=...)`` says otherwise.
    cornering_scale : float
        Factor on the tyre's small-slip cornering stiffness (1: CommonRoad's tyre).
    speed_gain_1ps : float
        Gain of the speed controller on the acceleration input [1/s].
    vehicle_id : int
        CommonRoad's vehicle for the fields dobdrive has not (2, the BMW 320i).
    actuator : ActuatorParams
        The steering actuator (:mod:`dobdrive.agent.actuator`): the front-wheel angle follows its law within the sample
        (exactly, :func:`dobdrive.agent.actuator.advance_angle` at each RK4 stage's time), instead of the package's own
        steering constraints; the ideal one holds the command.
    """

    def __init__(self, params: VehicleParams, mass_kg: float, dt: float, set_speed_mps: float,
                 wind_arm_m: float = 0.0, friction: float = 1.0, *, cornering_scale: float = 1.0,
                 speed_gain_1ps: float = 2.0, vehicle_id: int = COMMONROAD_VEHICLE,
                 actuator: ActuatorParams = IDEAL) -> None:
        self._dynamics = _package()[0]
        self.actuator = actuator
        self.params = params
        self.mass_kg = float(mass_kg)
        self.dt = float(dt)
        self.set_speed_mps = float(set_speed_mps)
        self.wind_arm_m = float(wind_arm_m)
        self.cornering_scale = float(cornering_scale)
        self.speed_gain_1ps = float(speed_gain_1ps)
        self.vehicle_id = int(vehicle_id)
        self.preview_m = params.preview_distance_m
        self.friction = float(friction)
        self.cr_params = commonroad_parameters(params, self.mass_kg, self.friction, self.cornering_scale,
                                               self.vehicle_id)
        self.substeps = 0  # RK4 substeps of the last sample
        self.reset(0.0, 0.0, 0.0)

    def set_friction(self, friction: float) -> None:
        """The road friction under the tyres from now on (a friction zone) [-], > 0."""
        friction = float(friction)
        if friction != self.friction:
            self.cr_params = commonroad_parameters(self.params, self.mass_kg, friction, self.cornering_scale,
                                                   self.vehicle_id)
            self.friction = friction

    def reset(self, x_m: float, y_m: float, heading_rad: float, side_slip_rad: float = 0.0,
              yaw_rate_rps: float = 0.0, speed_mps: float | None = None, steering_rad: float = 0.0) -> None:
        """Set the state; the wheels roll without slip (R_w omega = the wheel centre's longitudinal speed)."""
        v = self.set_speed_mps if speed_mps is None else float(speed_mps)
        beta, r, delta = float(side_slip_rad), float(yaw_rate_rps), float(steering_rad)
        p = self.cr_params
        front = v * math.cos(beta) * math.cos(delta) + (v * math.sin(beta) + p.a * r) * math.sin(delta)
        rear = v * math.cos(beta)
        self.state = [float(x_m), float(y_m), delta, v, float(heading_rad), r, beta,
                      max(front, 0.0) / p.R_w, max(rear, 0.0) / p.R_w]

    def start_at(self, path_state, arc_length_m: float, track, origin_m: float = 0.0, steering_rad: float = 0.0) -> None:
        """Start from a path-frame state [beta, r, dpsi, y] at arc length s on ``track``, at the set speed, with the
        front-wheel angle ``steering_rad`` [rad]."""
        beta, r, dpsi, y = (float(v) for v in path_state)
        e = y - self.preview_m * math.sin(dpsi)
        x, yy, tangent = track.pose_at(origin_m + arc_length_m, e)
        self.reset(x, yy, tangent + dpsi, beta, r, steering_rad=steering_rad)

    @property
    def steering_angle_rad(self) -> float:
        """The front-wheel angle [rad] (the command itself with the ideal actuator)."""
        return self.state[2]

    def step(self, steering_rad: float, wind_force_n: float, speed_mps: float, next_speed_mps: float,
             friction: float | None = None) -> None:
        """Advance one sample: front-wheel angle [rad] held, wind [N] held, the speed following the
        host's ramp ``speed_mps -> next_speed_mps`` [m/s]; ``friction`` [-]: the road under the tyres
        for this sample and after (None: unchanged)."""
        if friction is not None:
            self.set_friction(friction)
        p, dynamics, dt = self.cr_params, self._dynamics, self.dt
        wind, arm, gain = float(wind_force_n), self.wind_arm_m, self.speed_gain_1ps
        v0, ramp = float(speed_mps), (float(next_speed_mps) - float(speed_mps)) / dt

        actuator = self.actuator
        state = self.state
        if actuator.ideal:
            def angle_at(t):
                return float(steering_rad)
        else:
            start_angle, command = state[2], float(steering_rad)

            def angle_at(t):  # the actuator's own law, exact (it does not depend on the car)
                return advance_angle(start_angle, command, t, actuator)[0] if t > 0.0 else start_angle

        def rhs(t, x):
            accel = ramp + gain * (v0 + ramp * t - x[3])
            x = list(x)
            x[2] = angle_at(t)
            return std_derivative(x, accel, wind, arm, p, dynamics)

        state[2] = angle_at(0.0) if actuator.ideal else state[2]
        rate = wheel_spin_rate_1ps(p, state)
        self.substeps = min(MAX_SUBSTEPS, max(1, math.ceil(dt * rate / RK4_STEP_BOUND)))
        self.state = rk4(rhs, state, 0.0, dt, self.substeps)
        self.state[2] = angle_at(dt)

    def pose(self) -> tuple[float, float, float]:
        """CG position [m] and heading [rad]."""
        return self.state[0], self.state[1], self.state[4]

    @property
    def yaw_rate_rps(self) -> float:
        return self.state[5]

    @property
    def side_slip(self) -> float:
        """Side-slip angle at the CG [rad]."""
        return self.state[6]

    @property
    def speed_mps(self) -> float:
        """The car's own speed [m/s] (the speed controller's, close to the host's)."""
        return self.state[3]
