"""Tier 1: ZOH discretisation against the paper's printed eq. 23, 24, 26, and the filters."""

import numpy as np
import pytest
import scipy.signal
from numpy.testing import assert_allclose

import control
from agent.discretize import DiscreteTF, published_gn_z, q_cdob_z, q_dob_z, zoh_state_space
from agent.filters import DelayLine, DigitalFilter
from agent.model import PUBLISHED_GN_DEN_S, PUBLISHED_GN_NUM_S, path_frame_matrices
from agent.params import EQ21
from tests_helpers_printed import round_sig

# The paper's printed coefficients
EQ23_NUM = [0.04867, -0.07432, 0.02046, 0.005954]
EQ23_DEN = [1.0, -2.892, 2.784, -0.8927, 0.0005429]
EQ24_NUM = [0.0001974, 0.0001974]  # misprinted constant term
EQ24_DEN = [1.0, -1.96, 0.9608]
EQ26_NUM = [0.0902, 0.06461]
EQ26_DEN = [1.0, -1.213, 0.3679]


def test_gn_z_reproduces_eq23_to_printed_digits():
    gn = published_gn_z(0.01).as_dict()
    assert round_sig(gn["num"], 4) == EQ23_NUM
    assert round_sig(gn["den"], 4) == EQ23_DEN


def test_q_cdob_z_reproduces_eq26():
    q = q_cdob_z(0.01).as_dict()
    assert round_sig(q["num"], 4) == EQ26_NUM
    assert round_sig(q["den"], 4) == EQ26_DEN


def test_q_dob_z_is_the_corrected_eq24():
    q = q_dob_z(0.01)
    assert round_sig(q.as_dict()["num"], 4) == [0.0001974, 0.0001947]
    assert round_sig(list(q.den), 4) == EQ24_DEN
    assert q.dc_gain() == pytest.approx(1.0, abs=1e-9)
    printed = DiscreteTF.from_coefficients(EQ24_NUM, EQ24_DEN, 0.01)
    # the printed filter's DC gain is far from 1: the misprint (NOTES.md s. 1)
    assert printed.dc_gain() == pytest.approx(0.49, abs=0.03)


def test_gn_z_has_an_exact_double_integrator_and_matches_control_c2d():
    gn = published_gn_z(0.01)
    assert np.polyval(gn.den, 1.0) == pytest.approx(0.0, abs=1e-14)
    reference = control.c2d(control.tf(PUBLISHED_GN_NUM_S, PUBLISHED_GN_DEN_S), 0.01, "zoh")
    omega = np.logspace(-1, 2.4, 30)
    assert_allclose(gn.freqresp(omega), reference(np.exp(1j * omega * 0.01)), rtol=1e-6)


def test_zoh_state_space_matches_scipy_cont2discrete():
    a_matrix, b_matrix = path_frame_matrices(EQ21, 25.0, 3200.0, wind_arm_m=0.3)
    ad, bd = zoh_state_space(a_matrix, b_matrix, 0.01)
    ref = scipy.signal.cont2discrete((a_matrix, b_matrix, np.eye(4), np.zeros((4, 3))), 0.01, "zoh")
    assert_allclose(ad, ref[0], rtol=1e-12, atol=1e-14)
    assert_allclose(bd, ref[1], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("tf_factory", [published_gn_z, q_dob_z, q_cdob_z])
def test_digital_filter_equals_lfilter(tf_factory):
    tf = tf_factory(0.01)
    rng = np.random.default_rng(7)
    x = rng.standard_normal(400)
    filt = DigitalFilter(tf)
    y = np.array([filt.step(v) for v in x])
    assert_allclose(y, scipy.signal.lfilter(tf.num, tf.den, x), rtol=1e-10, atol=1e-12)


def test_strictly_proper_output_is_known_before_the_input():
    filt = DigitalFilter(q_dob_z(0.01))
    for v in (1.0, -2.0, 0.5):
        predicted = filt.output()
        assert filt.step(v) == predicted


def test_steady_reset_holds_a_constant_input():
    filt = DigitalFilter(q_cdob_z(0.01))
    filt.reset(0.3)
    assert_allclose([filt.step(0.3) for _ in range(5)], 0.3, rtol=1e-12)


def test_delay_line():
    line = DelayLine(3)
    line.reset(7.0)
    assert [line.step(v) for v in (1.0, 2.0, 3.0, 4.0, 5.0)] == [7.0, 7.0, 7.0, 1.0, 2.0]
    assert DelayLine(0).step(4.2) == 4.2
    with pytest.raises(ValueError, match="delay"):
        DelayLine(-1)
