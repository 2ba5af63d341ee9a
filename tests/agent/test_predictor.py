"""Tier 1: the delay predictor's parts (``lqr+predictor``): prediction, delay and mass identification."""

import numpy as np
import pytest

from dobdrive.agent.controllers.contract import ControllerContext, Measurement
from dobdrive.agent.controllers.predictor import MASS_QUANTUM, DelayPredictorLQR, _Control
from dobdrive.agent.discretize import zoh_state_space
from dobdrive.agent.errors import InputError
from dobdrive.agent.model import path_frame_matrices
from dobdrive.agent.params import EQ21 as EQ21_PARAMS

DT = 0.01


class _Arc:
    """A road of constant curvature (only what the controller asks: the curvature ahead)."""

    def __init__(self, curvature_1pm):
        self.curvature_1pm = curvature_1pm

    def curvature_at(self, arc_length_m):
        return self.curvature_1pm


def _context(speed_mps=70 / 3.6, curvature=1 / 180):
    return ControllerContext(DT, EQ21_PARAMS, speed_mps, _Arc(curvature))


def test_prediction_powers_equal_stepping_the_model():
    """x_p = A^N x + sum A^(N-1-i) (B_u u_i + B_rho rho_i) is the model stepped N times."""
    speed = 70 / 3.6
    cell = _Control(EQ21_PARAMS, speed, 2000.0, DT, 150, 10.0, 1.0, 10.0)
    a_matrix, b_matrix = path_frame_matrices(EQ21_PARAMS, speed, 2000.0)
    ad, bd = zoh_state_space(a_matrix, b_matrix, DT)
    rng = np.random.default_rng(3)
    x0 = rng.normal(size=4) * [0.01, 0.05, 0.02, 0.5]
    commands, curvatures = rng.normal(size=100) * 0.02, rng.normal(size=100) * 0.005
    stepped = x0.copy()
    for u, rho in zip(commands, curvatures):
        stepped = ad @ stepped + bd[:, 0] * u + bd[:, 1] * rho
    n = len(commands)
    predicted = cell.powers[n] @ x0 + commands @ cell.g_u[n - 1::-1] + curvatures @ cell.g_rho[n - 1::-1]
    # the two sums differ only in the order of 100 products of O(1) terms: rounding of order 100 eps
    np.testing.assert_allclose(predicted, stepped, rtol=1e-10, atol=1e-12 * np.abs(stepped).max())


def _drive(controller, delay_steps, true_mass_kg, steps, speed_mps=70 / 3.6, curvature=1 / 180, offset_m=0.0):
    """The linear path-frame car behind a CAN delay of ``delay_steps``, from rest on a constant arc."""
    a_matrix, b_matrix = path_frame_matrices(EQ21_PARAMS, speed_mps, true_mass_kg)
    ad, bd = zoh_state_space(a_matrix, b_matrix, DT)
    x = np.array([0.0, 0.0, 0.0, offset_m])
    in_flight = [0.0] * delay_steps
    controller.reset()
    ys, delays, masses = [], [], []
    for k in range(steps):
        u = controller.step(Measurement(k * DT, float(x[3]), float(x[3]), float(x[2]), speed_mps * k * DT, speed_mps))
        in_flight.append(u)
        x = ad @ x + bd[:, 0] * in_flight.pop(0) + bd[:, 1] * curvature
        ys.append(float(x[3]))
        delays.append(controller.delay_estimate_s)
        masses.append(controller.mass_estimate_kg)
    return np.array(ys), np.array(delays), np.array(masses)


@pytest.mark.parametrize("delay_steps", [10, 30, 100])
def test_the_bank_finds_the_delay_from_the_first_response(delay_steps):
    """From rest, "no command has arrived yet" fits exactly until the first command shows; then the true delay wins."""
    ys, delays, _ = _drive(DelayPredictorLQR(_context()), delay_steps, 2000.0, 3 * delay_steps + 200)
    # at sample k, z_0 .. z_k show no command yet: the smallest delay that fits is k samples, the elapsed time
    np.testing.assert_allclose(delays[:delay_steps + 1], np.arange(delay_steps + 1) * DT, atol=DT / 2)
    assert delays[-1] == pytest.approx(delay_steps * DT, abs=DT / 2)
    assert np.all(np.abs(delays[2 * delay_steps + 20:] - delay_steps * DT) < DT / 2)  # and it stays


@pytest.mark.parametrize("true_mass_kg", [1600.0, 3200.0])
def test_the_bank_finds_the_mass(true_mass_kg):
    """The control model's mass ends within 3% of the true one (the bank's grid is 9% apart, refined by a parabola)."""
    controller = DelayPredictorLQR(_context())
    _, _, masses = _drive(controller, 30, true_mass_kg, 3000)
    assert masses[-1] == pytest.approx(true_mass_kg, rel=0.03)


def test_without_identification_it_uses_what_it_is_told():
    controller = DelayPredictorLQR(_context(), delay_s=0.3, identify_mass=False)
    _, delays, masses = _drive(controller, 30, 2000.0, 300)
    assert np.all(delays == pytest.approx(0.3))
    assert masses[-1] == pytest.approx(2000.0, rel=np.log(MASS_QUANTUM))


@pytest.mark.parametrize("option, value", [("delay_s", -0.1), ("delay_s", 2.0), ("max_steer_rad", 0.0),
                                           ("r_steer", 0.0), ("memory_s", float("nan")), ("switch_margin", 1.0)])
def test_bad_options_name_the_field(option, value):
    with pytest.raises(InputError, match=option):
        DelayPredictorLQR(_context(), **{option: value})
