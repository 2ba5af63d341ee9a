"""Tier 1: parameter sets and the continuous single-track model (eq. 1-5, 21)."""

import dataclasses
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dobdrive.agent.errors import InputError, ParamsError
from dobdrive.agent.model import (
    PUBLISHED_GN_DEN_S,
    PUBLISHED_GN_NUM_S,
    path_frame_matrices,
    single_track_derivative,
    steady_cornering,
    steering_to_deviation_tf,
)
from dobdrive.agent.params import EQ21, PAPER_BOX, TABLE1, load_params

V_NOMINAL = 60.0 / 3.6


def test_parameter_sets_are_frozen_and_named():
    assert load_params("eq21") is EQ21 and load_params("table1") is TABLE1
    with pytest.raises(dataclasses.FrozenInstanceError):
        EQ21.cornering_stiffness_rear_npr = 1.0  # type: ignore[misc]
    with pytest.raises(ParamsError, match="params: unknown parameter set"):
        load_params("nope")
    assert (TABLE1.cornering_stiffness_front_npr, TABLE1.cornering_stiffness_rear_npr) == (195_000.0, 50_000.0)
    assert (EQ21.cornering_stiffness_front_npr, EQ21.cornering_stiffness_rear_npr) == (190_000.0, 500_000.0)


def test_uncertainty_box_corners_follow_table2_columns():
    corners = [(c.name, c.speed_kmh, c.mass_kg) for c in PAPER_BOX.corners()]
    assert corners == [("a", 50, 1600), ("b", 50, 3200), ("c", 90, 1600), ("d", 90, 3200)]
    assert PAPER_BOX.corner("d").speed_kmh == 90


def test_eq21_set_reproduces_published_nominal_plant():
    """docs/paper-notes.md s. 2: numerator 4713.7 s^2 + 159,763 s + 751,054 and 933.88 s^3 + 10,614.7 s^2,
    scaled by 1e-8 J m V^2."""
    num, den = steering_to_deviation_tf(EQ21, V_NOMINAL, 2000.0)
    scale = 1e-8 * EQ21.yaw_inertia_kgm2 * 2000.0 * V_NOMINAL**2
    assert_allclose(num * scale, [4713.7, 159_763, 751_054], rtol=2e-5)
    assert_allclose(den[1:3] * scale, [933.88, 10_614.7], rtol=2e-5)
    assert_allclose(den[3:], 0.0, atol=1e-9)
    # the printed coefficients of eq. 21 agree to their printed digits (s^4 term excepted)
    assert_allclose(num * scale, PUBLISHED_GN_NUM_S, rtol=2e-3)
    assert_allclose(den[1:3] * scale, PUBLISHED_GN_DEN_S[1:3], rtol=2e-3)
    # the printed s^4 coefficient 1.242 is 1e-8 J m V (a factor V missing)
    assert_allclose(1e-8 * EQ21.yaw_inertia_kgm2 * 2000.0 * V_NOMINAL, PUBLISHED_GN_DEN_S[0], rtol=1e-3)
    poles = np.sort_complex(np.roots(den[:3]))
    assert_allclose(poles, [-22.5453 - 2.0546j, -22.5453 + 2.0546j], atol=1e-3)


def test_table1_set_is_open_loop_unstable_at_nominal_speed():
    a_matrix, _ = path_frame_matrices(TABLE1, V_NOMINAL, 2000.0)
    eig = np.sort(np.real(np.linalg.eigvals(a_matrix)))
    assert_allclose(eig, [-15.1867, 0.0, 0.0, 0.60462], atol=1e-3)


def test_crosswind_and_curvature_columns():
    _, b_matrix = path_frame_matrices(EQ21, 20.0, 1600.0, wind_arm_m=0.3)
    assert_allclose(b_matrix[:, 1], [0, 0, -20.0, -2.0 * 20.0])
    assert_allclose(b_matrix[:, 2], [1 / (1600 * 20.0), 0.3 / 3728.0, 0, 0])


@pytest.mark.parametrize("bad", [(0.0, 2000.0), (-1.0, 2000.0), (20.0, 0.0)])
def test_model_rejects_nonpositive_speed_or_mass(bad):
    with pytest.raises(InputError):
        path_frame_matrices(EQ21, *bad)


def test_steady_cornering_is_an_equilibrium():
    rho = 1.0 / 180.0
    state, steering = steady_cornering(EQ21, V_NOMINAL, 2000.0, rho)
    a_matrix, b_matrix = path_frame_matrices(EQ21, V_NOMINAL, 2000.0)
    derivative = a_matrix @ state + b_matrix @ np.array([steering, rho, 0.0])
    assert_allclose(derivative, 0.0, atol=1e-12)
    assert steering > 0.0  # a left curve needs left steering


def test_derived_quantities_of_the_two_sets():
    """K = (m / L)(l_r / c_f - l_f / c_r); table1 oversteers (critical ~54 km/h), eq21 understeers."""
    assert TABLE1.understeer_gradient() < 0 < EQ21.understeer_gradient()
    assert TABLE1.limit_speed_mps() * 3.6 == pytest.approx(53.9, abs=0.1)
    # the critical speed is where the linear model's open-loop pole crosses zero
    v = TABLE1.limit_speed_mps()
    for factor, sign in ((0.98, -1), (1.02, 1)):
        a_matrix, _ = path_frame_matrices(TABLE1, factor * v, TABLE1.nominal_mass_kg)
        assert np.sign(np.max(np.real(np.linalg.eigvals(a_matrix[:2, :2])))) == sign
    # the steady-state yaw-rate gain equals the model's DC gain r / delta
    speed = 60 / 3.6
    state, steering = steady_cornering(EQ21, speed, 2000.0, 0.004)
    assert EQ21.yaw_rate_gain(speed) == pytest.approx(state[1] / steering, rel=1e-12)


def test_a_parameter_file_is_checked_field_by_field(tmp_path):
    good = tmp_path / "mycar.toml"
    fields = {**EQ21.as_dict(), "name": "mycar", "yaw_inertia_kgm2": 2500.0}
    good.write_text("\n".join(f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v}" for k, v in fields.items()).replace("'", '"'))
    car = load_params(good)
    assert car.name == "mycar" and car.yaw_inertia_kgm2 == 2500.0
    for text, message in [
        ("yaw_inertia_kgm2 = -1.0", "yaw_inertia_kgm2: must be in [10, 1e+06] kg m^2 (got -1)"),
        ("colour = 3", "colour: unknown key"),
        ("cornering_stiffness_front_npr = \"soft\"", "cornering_stiffness_front_npr: must be a number"),
    ]:
        key = text.split(" = ")[0]
        lines = [line for line in good.read_text().splitlines() if not line.startswith(key + " ")] + [text]
        bad = tmp_path / "bad.toml"
        bad.write_text("\n".join(lines))
        with pytest.raises(ParamsError, match=re.escape(f"params file bad.toml: {message}")):
            load_params(bad)
    missing = tmp_path / "missing.toml"
    missing.write_text("\n".join(line for line in good.read_text().splitlines() if not line.startswith("cg_to_rear")))
    with pytest.raises(ParamsError, match="cg_to_rear_axle_m: missing"):
        load_params(missing)
    binary = tmp_path / "car.toml"
    binary.write_bytes(b"\x00\xff\x10")
    with pytest.raises(ParamsError, match="not a text file"):
        load_params(binary)


def test_the_pure_single_track_derivative_is_the_path_frame_model():
    """Rows 1-2 of eq. 2 in global coordinates: beta' and r' agree with path_frame_matrices."""
    speed, mass = 20.0, 1800.0
    a_matrix, b_matrix = path_frame_matrices(EQ21, speed, mass, 0.3, 1.0)
    state = np.array([1.0, 2.0, 0.3, 0.01, 0.05])
    d = single_track_derivative(state, 0.02, 300.0, speed, EQ21, mass, 0.3, 1.0)
    expected = a_matrix[:2, :2] @ state[3:] + b_matrix[:2, 0] * 0.02 + b_matrix[:2, 2] * 300.0
    assert_allclose(d[3:], expected, rtol=1e-14)
    assert_allclose(d[:3], [speed * np.cos(0.31), speed * np.sin(0.31), 0.05], rtol=1e-14)
