"""Tier 2 (and one SUMO case): the recommended controller on the real car (issue 25, section 3).

``lqr+actuator`` on ``real-car`` (Autoware's sample steering actuator and sensors), told neither the actuator's
parameters nor the mass: centimetres at every corner from the steady start, within twice the blind bound (the
total dead time: CAN delay + the actuator's 0.24 s) from rest, and the identified delay, lag and mass against the
truth of the scenario.
"""

import math

import numpy as np
import pytest

from dobdrive.agent.actuator import AUTOWARE_SAMPLE
from dobdrive.agent.controllers.actuated import REAR_FACTORS
from dobdrive.scenarios import load_scenario, run_case
from dobdrive.scenarios.api import build_case, make_road
from dobdrive.scenarios.studies.delay import blind_bound_m, blind_delay_s, delay_study

CORNERS = {"a": (50, 1600), "b": (50, 3200), "c": (90, 1600), "d": (90, 3200)}
DT = 0.01


def _real_car(corner, **overrides):
    speed, mass = CORNERS[corner]
    return load_scenario("real-car").with_overrides(speed_kmh=speed, mass_kg=mass, cases=(), **overrides)


def _run_logged(scenario):
    """Run like ``run_case`` and log the controller's estimates at every recorded sample: (t, delay, lag, mass)."""
    from dobdrive.agent.engine import run

    built = build_case(scenario, "lqr+actuator")
    controller = built.case.controller
    log = []
    step = controller.step

    def logged(m):
        u = step(m)
        if m.time_s >= 0.0:
            log.append((m.time_s, controller.delay_estimate_s, controller.time_constant_estimate_s,
                        controller.mass_estimate_kg))
        return u

    controller.step = logged
    trace, outcome, _ = run(built.case)
    return trace, outcome, np.array(log)


@pytest.mark.parametrize("corner", list(CORNERS))
def test_it_tracks_the_real_car_to_centimetres_at_every_corner(corner):
    """The issue's bound: steady-start RMS of the true deviation <= 0.02 m (the measured one carries 1 cm of noise)."""
    result = run_case(_real_car(corner), "lqr+actuator")
    assert result.stable, result.summary["event"]
    assert result.rms_lateral_m <= 0.02
    # measured here: 1.9-2.3 mm, sensor noise driven; a tenth of the bound keeps the claim from resting on luck
    assert result.rms_lateral_m <= 0.005, result.rms_lateral_m
    assert float(result.trace.delay_estimate_s[-1]) == pytest.approx(AUTOWARE_SAMPLE.dead_time_s, abs=DT + 1e-9)


@pytest.mark.parametrize("corner, delay", [("d", 0.1), ("d", 1.0), ("b", 0.3), ("c", 0.7)])
def test_it_recovers_from_rest_within_twice_the_blind_bound(corner, delay):
    """Zero state at the tightest point (R = 180 m), the CAN delay on top of the actuator's dead time."""
    scenario = _real_car(corner, start="rest", actuator_delay_s=delay)
    result = run_case(scenario, "lqr+actuator")
    assert result.stable, result.summary["event"]
    total = delay + AUTOWARE_SAMPLE.dead_time_s
    assert blind_delay_s(scenario) == pytest.approx(total)
    bound = blind_bound_m(scenario.speed_mps, make_road(scenario).curvature_at(0.0), total,
                          scenario.params.preview_distance_m)
    assert result.summary["max_lateral_m"] <= 2.0 * bound, (result.summary["max_lateral_m"], bound)
    assert abs(float(result.lateral_deviation_m[-1])) < 0.05  # and back on the lane's centre


@pytest.mark.parametrize("corner, delay", [("d", 0.5), ("c", 1.0)])
def test_it_identifies_delay_lag_and_mass_from_a_rest_start(corner, delay):
    """Against the scenario's truth: the delay to the sample at the first response, the mass, the lag."""
    scenario = _real_car(corner, start="rest", actuator_delay_s=delay)
    trace, outcome, log = _run_logged(scenario)
    assert outcome.status == "ok"
    t, delay_s, lag_s, mass_kg = log.T
    total = delay + AUTOWARE_SAMPLE.dead_time_s
    # the first response shows the delay: within 3 samples from 0.1 s after it arrives (the lag is still the
    # prior 0.21 s, and a lag trades for a delay), within one (the lag hypothesis nearest 0.27 s is 0.28 s) from
    # 5 s on, for the rest of the run
    error = np.abs(delay_s - total)
    assert np.all(error[t >= total + 0.1] <= 3 * DT + 1e-9), error[t >= total + 0.1].max()
    assert np.all(error[t >= 5.0] <= DT + 1e-9), error[t >= 5.0].max()
    # the lag: the hypothesis nearest the truth (0.28 s on the grid 0.21, 0.28, 0.37) within 5 s
    assert np.all(lag_s[t >= 5.0] == pytest.approx(0.28))
    # the mass: within 5% after 20 s (the hypotheses are 9% apart; a parabola refines them)
    late = mass_kg[t >= 20.0]
    assert np.all(np.abs(late / CORNERS[corner][1] - 1.0) <= 0.05), (late.min(), late.max())


def test_it_identifies_the_dead_time_and_the_mass_in_the_warm_up():
    """The steady start: the estimates are settled at t = 0 (the lag is not: see the README, it stays at its prior
    in a quiet steady state)."""
    trace, outcome, log = _run_logged(_real_car("d"))
    assert outcome.status == "ok"
    assert np.all(log[:, 1] == pytest.approx(AUTOWARE_SAMPLE.dead_time_s))
    assert np.all(np.abs(log[:, 3] / CORNERS["d"][1] - 1.0) <= 0.03)


def test_the_rest_study_counts_the_actuators_dead_time_in_the_blind_bound():
    """delay-study on real-car: T = CAN delay + 0.24 s (and on the ideal car, as before, the CAN delay alone)."""
    rows = delay_study((0.3,), load_scenario("real-car").with_overrides(start="rest"),
                       points=[("d", 90.0, 3200.0)], controllers=("lqr+actuator",))
    (row,) = rows
    assert row["blind_delay_s"] == pytest.approx(0.54)
    assert row["blind_bound_m"] == pytest.approx(blind_bound_m(25.0, 1 / 180, 0.54, 2.0), rel=1e-9)
    assert row["stable"] and row["max_over_bound"] <= 2.0
    ideal = load_scenario("paper-delay").with_overrides(actuator_delay_s=0.3)
    assert blind_delay_s(ideal) == pytest.approx(0.3)


def _run_with_controller(scenario):
    """Run like ``run_case``; (trace, outcome, the controller at the end, RMS of the true deviation)."""
    from dobdrive.agent.engine import run

    built = build_case(scenario, "lqr+actuator")
    trace, outcome, _ = run(built.case)
    return trace, outcome, built.case.controller, float(np.sqrt(np.mean(np.asarray(trace.lateral_deviation_m) ** 2)))


def _commonroad_rear_ratio():
    """The CommonRoad car's axle balance as the controller's model can hold it: its c_r / c_f (one tyre on both
    axles, stiffness proportional to the axle load) over eq21's (the mass hypotheses scale c_f / m)."""
    from dobdrive.agent.params import EQ21 as eq21
    from dobdrive.agent.tyre_plants import equivalent_linear_params

    car = equivalent_linear_params(eq21, eq21.nominal_mass_kg)
    return (car.cornering_stiffness_rear_npr / car.cornering_stiffness_front_npr) / (
        eq21.cornering_stiffness_rear_npr / eq21.cornering_stiffness_front_npr)


REAR_STEP = math.log(REAR_FACTORS[1] / REAR_FACTORS[0])


@pytest.mark.parametrize("corner", list(CORNERS))
def test_it_tracks_the_commonroad_car_to_centimetres_at_every_corner(corner):
    """CommonRoad's single-track drift model (Pacejka tyres, neutral steer: not the controller's eq21 car, whose rear
    axle is 2.6 x stiffer than its front): stable, RMS <= 0.02 m, and the identified rear stiffness moves towards
    the car's (0.32 x eq21's at eq21's c_f) where the evidence is strong, at 90 km/h."""
    pytest.importorskip("vehiclemodels")
    trace, outcome, controller, rms = _run_with_controller(_real_car(corner, plant="commonroad-std"))
    assert outcome.status == "ok", outcome
    assert rms <= 0.02, rms
    truth = _commonroad_rear_ratio()
    assert truth == pytest.approx(0.32, abs=0.01)
    error = abs(math.log(controller.rear_stiffness_estimate / truth)) / REAR_STEP  # in grid steps
    # measured: c 0.30 (the nearest hypothesis), d 0.42 (two steps short); at 50 km/h the evidence stays below the
    # rear's threshold and it keeps 1 x (the mass hypotheses absorb the balance: RMS ~5 mm)
    if CORNERS[corner][0] == 90:
        assert error <= (1.0 if corner == "c" else 2.0) + 1e-9, controller.rear_stiffness_estimate
    else:
        assert truth <= controller.rear_stiffness_estimate <= 1.0


@pytest.mark.parametrize("corner", ["b", "d"])
def test_it_keeps_the_rear_stiffness_of_the_eq21_car(corner):
    """On the nonlinear eq21 car the balance is the controller's own: the rear hypothesis stays at 1 x."""
    trace, outcome, controller, rms = _run_with_controller(_real_car(corner, plant="nonlinear"))
    assert outcome.status == "ok"
    assert controller.rear_stiffness_estimate == 1.0
    assert rms <= 0.005, rms


@pytest.mark.sumo
@pytest.mark.parametrize("plant", ["nonlinear", "commonroad-std"])
def test_it_tracks_the_real_car_in_sumo(plant):
    """The nonlinear single-track car and CommonRoad's hosted by libsumo, the hardest corner."""
    if plant == "commonroad-std":
        pytest.importorskip("vehiclemodels")
    result = run_case(_real_car("d", host="sumo", plant=plant), "lqr+actuator")
    assert result.stable, result.summary["event"]
    assert result.summary["host"] == "sumo" and result.summary["plant"] == plant
    assert result.rms_lateral_m <= 0.02
