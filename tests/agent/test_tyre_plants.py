"""Tier 1-2: the CommonRoad plant (saturating Pacejka tyres) against the package itself, and against physics.

References written here, not in agent/: the package's own ``vehicle_dynamics_std`` with its own parameter
object integrated by scipy's Radau, a circle and a path-following controller, the cornering stiffness by
finite differences of the package's tyre formula.
"""

import math
import sys
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
from vehiclemodels.utils.tire_model import formula_lateral
from vehiclemodels.vehicle_dynamics_std import vehicle_dynamics_std

from dobdrive.agent import tyre_plants
from dobdrive.agent.errors import InputError
from dobdrive.agent.params import EQ21, GRAVITY_MPS2
from dobdrive.agent.plants import GlobalSingleTrack
from dobdrive.agent.tyre_plants import CommonRoadSingleTrack, equivalent_linear_params, std_derivative

DT = 0.01
L = EQ21.wheelbase_m


def _package_params(mass_kg: float, friction: float = 1.0):
    """The package's BMW 320i with dobdrive's mass, inertia and axle distances, set field by field here."""
    p = parameters_vehicle2()  # a fresh object on every call
    p.m, p.a, p.b, p.I_z = mass_kg, EQ21.cg_to_front_axle_m, EQ21.cg_to_rear_axle_m, EQ21.yaw_inertia_kgm2
    p.tire.p_dy1 *= friction
    p.tire.p_dx1 *= friction
    return p


class Circle:
    """A counter-clockwise circle of radius R, centre (0, R), entered at the origin heading +x (the track protocol)."""

    def __init__(self, radius_m: float) -> None:
        self.radius_m = radius_m

    def pose_at(self, s: float, e: float):
        angle, r = s / self.radius_m, self.radius_m - e
        return r * math.sin(angle), self.radius_m - r * math.cos(angle), angle

    def offset_and_heading_error(self, x: float, y: float, heading: float):
        """(e [m], left of the path positive; dpsi [rad])."""
        tangent = math.atan2(y - self.radius_m, x) + math.pi / 2
        dpsi = math.atan2(math.sin(heading - tangent), math.cos(heading - tangent))
        return self.radius_m - math.hypot(x, y - self.radius_m), dpsi


def follow_circle(plant, radius_m: float, speed_mps: float, duration_s: float, feedforward: bool = True,
                  natural_rps: float = 1.0, friction_at=None, stop_beyond_m: float = 20.0):
    """Steer ``plant`` round the circle: delta = [L / R] - k_e e - k_psi dpsi, gains placing the kinematic car's
    error dynamics at ``natural_rps`` with damping 0.8.  Returns the offsets e [m] and the last steering angle."""
    circle = Circle(radius_m)
    k_e, k_psi = L * natural_rps**2 / speed_mps**2, 2.0 * 0.8 * natural_rps * L / speed_mps
    start_yaw_rate = speed_mps / radius_m if feedforward else 0.0
    plant.start_at((0.0, start_yaw_rate, 0.0, 0.0), 0.0, circle)
    offsets, delta = [], 0.0
    for k in range(int(round(duration_s / DT))):
        e, dpsi = circle.offset_and_heading_error(*plant.pose())
        offsets.append(e)
        if abs(e) > stop_beyond_m:
            break
        delta = (L / radius_m if feedforward else 0.0) - k_e * e - k_psi * dpsi
        if friction_at is None:
            plant.step(delta, 0.0, speed_mps, speed_mps)
        else:
            plant.step(delta, 0.0, speed_mps, speed_mps, friction=friction_at(k * DT))
    return np.asarray(offsets), delta


def _rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


# --- against the package ---------------------------------------------------------------------------------------

def test_a_second_of_samples_equals_the_package_integrated_by_radau():
    """100 samples of the plant = CommonRoad's own function with its own parameter object, integrated by scipy's
    Radau (implicit, tolerance 1e-11), the same held steering and the speed law a = k (V - v) written here.

    Tolerances: RK4 with 4 substeps of 2.5 ms (the plant's choice at 90 km/h) has a global error O(h^4);
    doubling the substeps moves the end state by 2.5e-7 m in position and 1.3e-8 rad in heading, so the
    bounds are 4x that; Radau's own error is below 1e-10."""
    mass, speed, mu, delta = 2000.0, 25.0, 0.8, 0.03
    p = _package_params(mass, mu)
    plant = CommonRoadSingleTrack(EQ21, mass, DT, speed, friction=mu)
    plant.reset(0.0, 0.0, 0.0)
    x0 = [0.0, 0.0, delta, speed, 0.0, 0.0, 0.0, speed / p.R_w, speed / p.R_w]
    assert plant.state[3:] == x0[3:]  # rolling without slip, straight ahead

    def package(t, x):
        return vehicle_dynamics_std(list(x), [0.0, plant.speed_gain_1ps * (speed - x[3])], p)

    reference = solve_ivp(package, (0.0, 100 * DT), x0, method="Radau", rtol=1e-11, atol=1e-11).y[:, -1]
    for _ in range(100):
        plant.step(delta, 0.0, speed, speed)
    assert plant.substeps == 4
    assert reference[4] > 0.2 and reference[6] < -0.02  # a real manoeuvre: 13 degrees of yaw, side-slip built up
    assert_allclose(plant.state[:2], reference[:2], rtol=0, atol=1e-6)
    assert_allclose(plant.state[2:7], reference[2:7], rtol=0, atol=5e-8)
    assert_allclose(plant.state[7:], reference[7:], rtol=0, atol=1e-6)  # wheel speeds [rad/s], ~72


def test_the_wind_is_a_lateral_body_force_at_the_cg_with_its_yaw_moment():
    """The wind's share of the derivative, against Newton in the world frame: m dV/dt = F (-sin psi, cos psi)."""
    p = _package_params(2000.0)
    force, arm, mass = 800.0, 0.3, 2000.0
    psi, v, beta, yaw_rate = 0.4, 20.0, -0.01, 0.05
    state = [1.0, 2.0, 0.02, v, psi, yaw_rate, beta, v / p.R_w, v / p.R_w]
    share = np.subtract(std_derivative(state, 0.1, force, arm, p), std_derivative(state, 0.1, 0.0, arm, p))
    velocity = v * np.array([math.cos(psi + beta), math.sin(psi + beta)])
    accel = force / mass * np.array([-math.sin(psi), math.cos(psi)])
    speed_rate = velocity @ accel / v
    course_rate = (velocity[0] * accel[1] - velocity[1] * accel[0]) / v**2
    assert_allclose(share, [0, 0, 0, speed_rate, 0, force * arm / EQ21.yaw_inertia_kgm2, course_rate, 0, 0],
                    rtol=1e-12, atol=1e-15)


def test_the_mapping_keeps_the_shipped_vehicle_and_scales_the_grip():
    cr = CommonRoadSingleTrack(EQ21, 2400.0, DT, 20.0, friction=0.5).cr_params
    shipped = parameters_vehicle2()
    assert (cr.m, cr.a, cr.b, cr.I_z) == (2400.0, EQ21.cg_to_front_axle_m, EQ21.cg_to_rear_axle_m,
                                          EQ21.yaw_inertia_kgm2)
    assert (cr.R_w, cr.I_y_w, cr.h_s, cr.T_se, cr.T_sb) == (shipped.R_w, shipped.I_y_w, shipped.h_s, shipped.T_se,
                                                          shipped.T_sb)
    assert cr.tire.p_dy1 == 0.5 * shipped.tire.p_dy1 and cr.tire.p_dx1 == 0.5 * shipped.tire.p_dx1
    assert replace(cr.tire, p_dy1=shipped.tire.p_dy1, p_dx1=shipped.tire.p_dx1) == shipped.tire
    assert parameters_vehicle2().m == shipped.m  # the package's own object was not touched


def test_the_linear_equivalent_is_the_tyre_formulas_slope_at_the_static_loads():
    mass = 2000.0
    p = _package_params(mass)
    loads = mass * GRAVITY_MPS2 / L * np.array([EQ21.cg_to_rear_axle_m, EQ21.cg_to_front_axle_m])
    h = 1e-6  # central difference of a smooth function: error ~ h^2 f''' ~ 1e-9 relative
    slopes = [(formula_lateral(-h, 0.0, fz, p.tire)[0] - formula_lateral(h, 0.0, fz, p.tire)[0]) / (2 * h)
              for fz in loads]
    linear = equivalent_linear_params(EQ21, mass)
    assert_allclose([linear.cornering_stiffness_front_npr, linear.cornering_stiffness_rear_npr], slopes, rtol=1e-8)
    # the finding: c/F_z is the same on both axles (neutral steer), where eq21 has 17.8 and 55.8 per rad
    assert linear.understeer_gradient(mass) == pytest.approx(0.0, abs=1e-15)
    assert EQ21.understeer_gradient(mass) > 3e-3


def test_the_cornering_scale_scales_the_small_slip_stiffness_only():
    mass = 2000.0
    plain, stiff = (CommonRoadSingleTrack(EQ21, mass, DT, 20.0, cornering_scale=k).cr_params for k in (1.0, 1.5))
    assert stiff.tire.p_ky1 == 1.5 * plain.tire.p_ky1 and stiff.tire.p_dy1 == plain.tire.p_dy1
    linear, linear_stiff = (equivalent_linear_params(EQ21, mass, k) for k in (1.0, 1.5))
    assert linear_stiff.cornering_stiffness_front_npr == pytest.approx(1.5 * linear.cornering_stiffness_front_npr)
    assert linear_stiff.cornering_stiffness_rear_npr == pytest.approx(1.5 * linear.cornering_stiffness_rear_npr)


def test_start_at_places_the_car_on_the_track_rolling_without_slip():
    plant = CommonRoadSingleTrack(EQ21, 2000.0, DT, 25.0)
    circle = Circle(180.0)
    plant.start_at((-0.004, 25.0 / 180.0, 0.01, 0.3), 40.0, circle, origin_m=5.0)
    e = 0.3 - EQ21.preview_distance_m * math.sin(0.01)
    x, y, tangent = circle.pose_at(45.0, e)
    assert plant.pose() == pytest.approx((x, y, tangent + 0.01), abs=1e-12)
    assert (plant.side_slip, plant.yaw_rate_rps, plant.speed_mps) == (-0.004, 25.0 / 180.0, 25.0)
    p = plant.cr_params
    assert p.R_w * plant.state[7] == pytest.approx(25.0 * math.cos(-0.004), rel=1e-12)  # delta = 0 at a start
    assert p.R_w * plant.state[8] == pytest.approx(25.0 * math.cos(-0.004), rel=1e-12)


def test_without_the_package_one_line_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "vehiclemodels.vehicle_dynamics_std", None)
    with pytest.raises(InputError) as info:
        CommonRoadSingleTrack(EQ21, 2000.0, DT, 25.0)
    assert str(info.value) == ("plant: commonroad-std needs the commonroad-vehicle-models package "
                               "(pip install commonroad-vehicle-models)")


@pytest.mark.parametrize("field, value", [("mass_kg", 0.0), ("friction", -0.1), ("friction", math.nan)])
def test_bad_mass_or_friction_is_one_line(field, value):
    kwargs = {"mass_kg": 2000.0, "friction": 1.0, field: value}
    with pytest.raises(InputError, match=f"^plant: {field} must be a finite number > 0"):
        CommonRoadSingleTrack(EQ21, kwargs["mass_kg"], DT, 25.0, friction=kwargs["friction"])


# --- against physics ----------------------------------------------------------------------------------------------
# 90 km/h on R = 180 m (the ellipse's tightest arc) needs a_y = 3.47 m/s^2; the tyre's grip is mu p_dy1 g
# (p_dy1 = 1.0489): 8.2 m/s^2 at mu = 0.8, 3.1 m/s^2 at mu = 0.3.

FAST, TIGHT = 25.0, 180.0


def test_at_mu_0_8_the_car_holds_the_tight_arc():
    offsets, _ = follow_circle(CommonRoadSingleTrack(EQ21, 2000.0, DT, FAST, friction=0.8), TIGHT, FAST, 20.0,
                               natural_rps=2.0)
    assert np.max(np.abs(offsets)) < 0.5
    assert np.ptp(offsets[-500:]) < 0.01  # settled


def test_at_mu_0_3_the_car_slides_off_the_tight_arc():
    plant = CommonRoadSingleTrack(EQ21, 2000.0, DT, FAST, friction=0.3)
    offsets, _ = follow_circle(plant, TIGHT, FAST, 30.0, natural_rps=2.0)
    assert np.max(np.abs(offsets)) > 10.0  # dobdrive's divergence limit: declared unstable
    assert offsets[-1] < -10.0  # outwards, off the arc
    assert all(math.isfinite(v) for v in plant.state)


def test_the_linear_tyre_car_at_mu_0_3_keeps_following_the_same_arc():
    """The paper's friction (virtual mass m / mu) only makes the linear car understeer more: it follows."""
    plant = GlobalSingleTrack(EQ21, 2000.0 / 0.3, DT, FAST, friction=0.3)
    offsets, _ = follow_circle(plant, TIGHT, FAST, 30.0, natural_rps=2.0)
    assert np.max(np.abs(offsets)) < 10.0
    assert np.ptp(offsets[-500:]) < 0.01  # settled at its steady offset


def test_the_friction_under_the_tyres_changes_per_sample():
    """An icy patch from t = 3 s: the same car that held the arc at mu = 0.8 slides off on it."""
    plant = CommonRoadSingleTrack(EQ21, 2000.0, DT, FAST, friction=0.8)
    offsets, _ = follow_circle(plant, TIGHT, FAST, 30.0, natural_rps=2.0,
                               friction_at=lambda t: 0.8 if t < 3.0 else 0.3)
    assert np.max(np.abs(offsets[:300])) < 0.5
    assert np.max(np.abs(offsets)) > 10.0
    assert plant.friction == 0.3 and plant.cr_params.tire.p_dy1 == pytest.approx(0.3 * 1.0489)


# --- small lateral acceleration: the same car as its linear equivalent --------------------------------------------
# 50 km/h, mu = 1, R = 400 m (0.48 m/s^2), entered from straight-ahead driving, feedback only (no feedforward),
# so the deviation is the plant's steady-state and transient response (RMS ~0.4 m over 20 s).

SLOW, GENTLE = 50.0 / 3.6, 400.0


def _linear_from_finite_differences(mass: float):
    p = _package_params(mass)
    loads = mass * GRAVITY_MPS2 / L * np.array([EQ21.cg_to_rear_axle_m, EQ21.cg_to_front_axle_m])
    cf, cr = ((formula_lateral(-1e-6, 0.0, fz, p.tire)[0] - formula_lateral(1e-6, 0.0, fz, p.tire)[0]) / 2e-6
              for fz in loads)
    return replace(EQ21, cornering_stiffness_front_npr=cf, cornering_stiffness_rear_npr=cr)


@pytest.mark.parametrize("mass", [1600.0, 3200.0])
def test_at_small_lateral_acceleration_it_agrees_with_the_linear_car_of_its_tyre_stiffness(mass):
    """Within 2% of RMS (measured: 0.6% at 1600 kg, 1.3% at 3200 kg).  Where the rest comes from: the package's
    longitudinal formula adds its vertical shift p_vx1 F_z inside the sine, so a free-rolling wheel sits at a
    load-dependent slip (-0.27% at 1600 kg, -0.67% at 3200 kg), which the combined-slip lateral shift
    (r_vy1 ...) turns into a lateral force; with those two coefficients at 0 the plants agree to 0.1%
    (the next test); the tyre's cubic term is 0.07% of the axle forces here."""
    crs, _ = follow_circle(CommonRoadSingleTrack(EQ21, mass, DT, SLOW), GENTLE, SLOW, 20.0, feedforward=False)
    linear, _ = follow_circle(GlobalSingleTrack(_linear_from_finite_differences(mass), mass, DT, SLOW), GENTLE,
                              SLOW, 20.0, feedforward=False)
    assert _rms(linear) > 0.4
    assert _rms(crs) == pytest.approx(_rms(linear), rel=0.02)


def test_without_the_slip_shifts_the_agreement_is_a_tenth_of_a_per_cent():
    mass = 3200.0
    plant = CommonRoadSingleTrack(EQ21, mass, DT, SLOW)
    plant.cr_params = replace(plant.cr_params, tire=replace(plant.cr_params.tire, r_vy1=0.0, p_vx1=0.0))
    crs, _ = follow_circle(plant, GENTLE, SLOW, 20.0, feedforward=False)
    linear, _ = follow_circle(GlobalSingleTrack(_linear_from_finite_differences(mass), mass, DT, SLOW), GENTLE,
                              SLOW, 20.0, feedforward=False)
    assert _rms(crs) == pytest.approx(_rms(linear), rel=1e-3)


def test_the_finding_the_shared_tyre_is_neutral_steer_and_eq21_is_not():
    """CommonRoad's std model runs one tyre on both axles, stiffness proportional to load: its steady steering
    is L / R (within 0.5%), where eq21's car needs L / R + K a_y (+27% here at 2000 kg), so against eq21's
    linear car the RMS differs by 17%: the CommonRoad plant is another car, not eq21 with saturating tyres."""
    mass = 2000.0
    crs, steering = follow_circle(CommonRoadSingleTrack(EQ21, mass, DT, SLOW), GENTLE, SLOW, 30.0,
                                  feedforward=False)
    eq21, eq21_steering = follow_circle(GlobalSingleTrack(EQ21, mass, DT, SLOW), GENTLE, SLOW, 30.0,
                                        feedforward=False)
    assert steering == pytest.approx(L / GENTLE, rel=5e-3)
    assert eq21_steering == pytest.approx(L / GENTLE + EQ21.understeer_gradient(mass) * SLOW**2 / GENTLE, rel=0.02)
    assert _rms(crs) < 0.9 * _rms(eq21)


# --- robustness -----------------------------------------------------------------------------------------------------

def test_a_spin_on_ice_and_a_crawl_stay_finite():
    """A slalom at 90 km/h on mu = 0.3 (the car spins: side-slip beyond 1 rad, the driven wheels spin up) and a
    crawl at 0.5 m/s (where the wheel spin is stiffest): finite, and the substeps follow the stiffness."""
    plant = CommonRoadSingleTrack(EQ21, 2000.0, DT, FAST, friction=0.3)
    plant.reset(0.0, 0.0, 0.0)
    side_slip = 0.0
    for k in range(500):
        plant.step(0.15 * math.sin(math.pi * k * DT), 500.0, FAST, FAST)
        side_slip = max(side_slip, abs(plant.side_slip))
    assert all(math.isfinite(v) for v in plant.state) and side_slip > 1.0
    crawl = CommonRoadSingleTrack(EQ21, 2000.0, DT, 0.5)
    crawl.reset(0.0, 0.0, 0.0)
    for _ in range(20):
        crawl.step(0.1, 0.0, 0.5, 0.5)
    assert all(math.isfinite(v) for v in crawl.state) and crawl.speed_mps == pytest.approx(0.5, rel=0.02)
    assert tyre_plants.MAX_SUBSTEPS > crawl.substeps > 100


# --- in the engine ----------------------------------------------------------------------------------------------

def test_the_engine_drives_it_with_a_builtin_controller_like_its_linear_car():
    """The plant in the one loop (no host, the ellipse, pd+dob, 50 km/h, 20 s): the protocol fits, and the RMS
    is its linear-tyre car's, with the nonlinear global plant, within the 2% of the agreement test above."""
    from dobdrive.agent.engine import run
    from dobdrive.scenarios import load_scenario
    from dobdrive.scenarios.api import build_case

    mass = 2000.0
    scenario = load_scenario("paper-ellipse").with_overrides(speed_kmh=50.0, mass_kg=mass, duration_s=20.0, cases=(),
                                                             plant="nonlinear")
    case = build_case(scenario, "pd+dob").case
    case.plant = CommonRoadSingleTrack(scenario.params, mass, DT, scenario.speed_mps, scenario.wind_arm_m)
    trace, outcome, _ = run(case)
    linear = build_case(scenario.with_overrides(params=_linear_from_finite_differences(mass)), "pd+dob").case
    linear_trace, linear_outcome, _ = run(linear)
    assert outcome.status == linear_outcome.status == "ok" and trace.steps == 2000
    assert _rms(linear_trace.lateral_deviation_m) > 0.005
    assert _rms(trace.lateral_deviation_m) == pytest.approx(_rms(linear_trace.lateral_deviation_m), rel=0.02)
    assert trace.yaw_rate_rps[-1] == pytest.approx(linear_trace.yaw_rate_rps[-1], rel=0.02)
