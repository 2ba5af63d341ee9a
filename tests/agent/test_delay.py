"""Tier 1-2: CAN delay lines, the road inversion and the delay identifier of pd+pdob."""

import numpy as np
import pytest

from dobdrive.agent.controllers.pdob import DelayIdentifier, road_models
from dobdrive.agent.delay import VariableDelayLine, delay_schedule
from dobdrive.agent.discretize import zoh_state_space
from dobdrive.agent.errors import InputError
from dobdrive.agent.filters import DelayLine, DigitalFilter
from dobdrive.agent.model import path_frame_matrices, steady_cornering
from dobdrive.agent.params import EQ21

DT = 0.01


def test_variable_delay_line_follows_its_schedule():
    line = VariableDelayLine([0, 1, 2, 2, 1, 0])
    line.reset(-1.0)
    out = [line.step(float(v)) for v in range(6)]
    assert out == [0.0, 0.0, 0.0, 1.0, 3.0, 5.0]


def test_delay_schedules_stay_in_bounds():
    for profile in ("random", "triangle"):
        schedule = delay_schedule(profile, 20, 80, 500, 6000, seed=3)
        assert len(schedule) == 6000 and min(schedule) >= 20 and max(schedule) <= 80
        assert len(set(schedule)) > 3  # it does vary
    assert delay_schedule("random", 20, 80, 500, 6000, 3) == delay_schedule("random", 20, 80, 500, 6000, 3)
    with pytest.raises(InputError, match="delay_profile"):
        delay_schedule("sine", 1, 2, 10, 10, 0)


def test_road_inversion_keeps_the_nominal_car_on_any_road():
    """delta = -F(z) rho makes y = 0 exactly in the ZOH model: F = G_rho / G_n."""
    speed, mass = 20.0, 2000.0
    gn, road = road_models(EQ21, speed, mass, DT)
    a_matrix, b_matrix = path_frame_matrices(EQ21, speed, mass)
    ad, bd = zoh_state_space(a_matrix, b_matrix, DT)
    rng = np.random.default_rng(0)
    rho = np.cumsum(rng.normal(0, 1e-5, 3000)) + 0.004
    inverse = DigitalFilter(road)
    x = np.zeros(4)
    x_free = np.zeros(4)
    ys, ys_free = [], []
    for r in rho:
        delta = -inverse.step(r)
        ys.append(x[3])
        ys_free.append(x_free[3])
        x = ad @ x + bd @ np.array([delta, r, 0.0])
        x_free = ad @ x_free + bd @ np.array([0.0, r, 0.0])
    assert np.max(np.abs(ys_free)) > 10.0  # without the inversion the car leaves the road
    assert np.max(np.abs(ys)) < 1e-8  # with it, y is zero up to rounding through the double integrator
    # and F(1) is the steady-state cornering steer per unit curvature
    assert -road.dc_gain() == pytest.approx(steady_cornering(EQ21, speed, mass, 1.0)[1], rel=1e-6)
    assert gn.order == 4


@pytest.mark.parametrize("delay_steps", [0, 7, 42, 100])
def test_identifier_finds_the_delay_of_the_nominal_car(delay_steps):
    gn, _ = road_models(EQ21, 60 / 3.6, 2000.0, DT)
    ident = DelayIdentifier(gn, DT)
    plant = DigitalFilter(gn)
    line = DelayLine(delay_steps)
    for _ in range(3000):
        y = plant.output()
        dither = ident.next_dither()
        ident.observe(y)
        plant.step(line.step(dither))
    assert ident.estimate_steps == delay_steps
