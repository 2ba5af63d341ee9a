"""The steering actuator (issue 24): its law against a numerical integration, the plants' exact ZOH with the lag
against python-control, the rate-limited plant against an ODE solver, the presets and bad input."""

import math

import numpy as np
import pytest
from conftest import textbook_single_track_with_lag
from scipy.integrate import solve_ivp

from dobdrive.agent.actuator import (
    AUTOWARE_SAMPLE,
    IDEAL,
    ActuatorParams,
    actuator_from_spec,
    advance_angle,
    steering_rate_rps,
    target_angle,
)
from dobdrive.agent.errors import InputError
from dobdrive.agent.params import EQ21
from dobdrive.agent.plants import GlobalSingleTrack, PathFramePlant
from dobdrive.agent.road import StraightRoad

DT = 0.01


def test_the_law_over_a_step_is_exact():
    """advance_angle (closed form: the ramp at the rate limit, then the exponential; the dead band) against
    scipy's integration of the law dδ/dt = clamp(-db(δ - clamp(u)) / τ, ±rate): the end angle and the mean."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(200):
        params = ActuatorParams("x", 0.0, rng.choice([math.inf, 0.3]), rng.choice([0.05, 0.27]),
                                rng.choice([math.inf, 0.5, 5.0]), rng.choice([0.0, 0.002]))
        angle, command = rng.uniform(-0.5, 0.5), rng.uniform(-1.0, 1.0)
        target = target_angle(command, params)
        solution = solve_ivp(lambda t, x: [steering_rate_rps(x[0], target, params), x[0]], (0.0, DT), [angle, 0.0],
                             rtol=1e-12, atol=1e-14, max_step=DT / 200)
        end, mean = advance_angle(angle, command, DT, params)
        worst = max(worst, abs(end - solution.y[0, -1]), abs(mean - solution.y[1, -1] / DT))
    assert worst < 1e-10  # the solver's own tolerance, summed over 200 steps of at most 1 rad


def test_the_plant_with_a_lag_is_the_exact_zoh_of_the_car_and_the_lag():
    """PathFramePlant with time_constant_s = 0.27 against python-control's c2d of the car with the lag, for a
    random command sequence: every state within the conditioning of two matrix exponentials."""
    import control

    speed, mass, tau = 25.0, 2000.0, 0.27
    a, b = textbook_single_track_with_lag(speed, mass, tau)
    reference = control.c2d(control.ss(a, b, np.eye(5), np.zeros((5, 2))), DT, "zoh")
    plant = PathFramePlant(EQ21, mass, DT, StraightRoad(), speed, actuator=ActuatorParams("lag", time_constant_s=tau))
    plant.start_at((0.0, 0.0, 0.0, 0.0), 0.0)
    x = np.zeros(5)
    rng = np.random.default_rng(1)
    for command in rng.uniform(-0.05, 0.05, 500):
        plant.step(float(command), 0.0, speed, speed)
        x = np.asarray(reference.A) @ x + np.asarray(reference.B) @ np.array([command, 0.0])
        got = np.array([*plant.state, plant.steering_angle_rad])
        np.testing.assert_allclose(got, x, rtol=1e-9, atol=1e-12 * max(1.0, np.max(np.abs(x))))


def test_the_rate_limit_is_integrated_as_the_ode():
    """GlobalSingleTrack with Autoware's actuator (5 rad/s) and a command that saturates the rate, against scipy's
    integration of the car's (beta, r, psi) equations with the actuator's law, held command per sample."""
    p = EQ21
    speed, mass = 25.0, 2000.0
    actuator = ActuatorParams("rate", time_constant_s=0.05, rate_limit_rps=0.5, angle_limit_rad=1.0)
    plant = GlobalSingleTrack(p, mass, DT, speed, actuator=actuator)
    plant.reset(0.0, 0.0, 0.0)
    cf, cr, lf, lr, inertia = (p.cornering_stiffness_front_npr, p.cornering_stiffness_rear_npr, p.cg_to_front_axle_m,
                               p.cg_to_rear_axle_m, p.yaw_inertia_kgm2)

    def rhs(t, x, target):
        beta, r, psi, delta, px, py = x
        beta_dot = (-(cr + cf) * beta / (mass * speed) + (-1 + (cr * lr - cf * lf) / (mass * speed**2)) * r
                    + cf * delta / (mass * speed))
        r_dot = (cr * lr - cf * lf) * beta / inertia - (cr * lr**2 + cf * lf**2) * r / (inertia * speed) \
            + cf * lf * delta / inertia
        return [beta_dot, r_dot, r, steering_rate_rps(delta, target, actuator),
                speed * math.cos(psi + beta), speed * math.sin(psi + beta)]

    x = [0.0] * 6
    commands = [0.1] * 30 + [-0.05] * 30 + [0.0] * 40  # 0.1 rad in 10 ms: 20 times the rate limit
    for command in commands:
        x = solve_ivp(rhs, (0.0, DT), x, args=(target_angle(command, actuator),), rtol=1e-11, atol=1e-13).y[:, -1]
        plant.step(command, 0.0, speed, speed)
    assert plant.steering_angle_rad == pytest.approx(x[3], abs=1e-9)  # the angle: exact
    # the car: the angle held at its exact mean over each of 10 sub-steps, second order in 1 ms
    assert plant.heading == pytest.approx(x[2], abs=1e-6)
    # the position: the plant's mid-point course rule (the same without an actuator), second order per sample in
    # the course angle's change: 3e-5 m here after 25 m with the steering stepping three times; the heading above
    # shows the actuator's part is exact to 1e-6
    assert plant.x == pytest.approx(x[4], abs=1e-4) and plant.y == pytest.approx(x[5], abs=1e-4)


def test_the_ideal_actuator_is_the_command_bit_for_bit():
    plain = PathFramePlant(EQ21, 2000.0, DT, StraightRoad(), 20.0)
    ideal = PathFramePlant(EQ21, 2000.0, DT, StraightRoad(), 20.0, actuator=IDEAL)
    for plant in (plain, ideal):
        plant.start_at((0.0, 0.0, 0.0, 0.0), 0.0)
        for k in range(200):
            plant.step(0.01 * math.sin(0.1 * k), 0.0, 20.0, 20.0)
    assert plain.state == ideal.state and ideal.steering == plain.steering is None


def test_presets_and_specs():
    assert AUTOWARE_SAMPLE.dead_time_s == 0.24 and AUTOWARE_SAMPLE.time_constant_s == 0.27
    assert AUTOWARE_SAMPLE.rate_limit_rps == 5.0 and AUTOWARE_SAMPLE.angle_limit_rad == 1.0
    assert actuator_from_spec("ideal").ideal
    assert actuator_from_spec(["autoware-sample", "time_constant_s=0.1"]).time_constant_s == 0.1
    assert actuator_from_spec(["time_constant_s=0.1"]).name == "custom"
    assert AUTOWARE_SAMPLE.dead_time_steps(0.01) == 24


@pytest.mark.parametrize("spec, message", [
    (["time_constant_s=-0.1"], r"actuator.time_constant_s: must be in \[0, 10\] s"),
    (["dead_time_s=-1"], r"actuator.dead_time_s: must be in \[0, 5\] s"),
    (["rate_limit_rps=0"], r"actuator.rate_limit_rps: must be > 0 rad/s"),
    (["angle_limit_rad=-1"], r"actuator.angle_limit_rad: must be > 0 rad"),
    (["dead_band_rad=0.5"], r"actuator.dead_band_rad: must be in \[0, 0.5\) rad"),
    (["gain=2"], r"actuator: unknown key 'gain'"),
    (["autoware"], r"actuator: unknown preset 'autoware'"),
    (["time_constant_s=fast"], r"actuator.time_constant_s: must be a number"),
])
def test_bad_actuators_are_one_line_errors(spec, message):
    with pytest.raises(InputError, match=message):
        actuator_from_spec(spec)


def test_a_dead_time_must_be_whole_samples():
    with pytest.raises(InputError, match=r"actuator.dead_time_s: must be a whole number of samples of 0.01 s"):
        ActuatorParams("x", dead_time_s=0.015).dead_time_steps(0.01)
