"""Tier 1: discretisation against the paper's printed eq. 23, 24, 26 and against python-control; the filters.

Frequency responses near z = 1 are ill-conditioned in any representation (G_n
holds a double integrator): evaluating a polynomial p at z loses about
cond(z) = sum |p_i| / |p(z)| in relative accuracy.  Comparisons of responses
therefore use ``err <= 1e-12 + K eps cond(z)`` with K = 1000 (observed: 0.5-170),
which holds for any machine's rounding; coefficient comparisons against exact
rational arithmetic use a plain 1e-13.
"""

from fractions import Fraction

import control
import numpy as np
import pytest
import scipy.signal
from numpy.testing import assert_allclose
from tests_helpers_printed import round_sig

from dobdrive.agent.discretize import (
    DISCRETIZATIONS,
    DiscreteTF,
    check_sample_time,
    discretize_tf,
    expm,
    published_gn_z,
    q_cdob_z,
    q_dob_z,
    zoh_state_space,
    zoh_tf,
)
from dobdrive.agent.errors import InputError
from dobdrive.agent.filters import DelayLine, DigitalFilter
from dobdrive.agent.model import PUBLISHED_GN_DEN_S, PUBLISHED_GN_NUM_S, path_frame_matrices
from dobdrive.agent.params import EQ21

# The paper's printed coefficients
EQ23_NUM = [0.04867, -0.07432, 0.02046, 0.005954]
EQ23_DEN = [1.0, -2.892, 2.784, -0.8927, 0.0005429]
EQ24_NUM = [0.0001974, 0.0001974]  # misprinted constant term
EQ24_DEN = [1.0, -1.96, 0.9608]
EQ26_NUM = [0.0902, 0.06461]
EQ26_DEN = [1.0, -1.213, 0.3679]
EPS = np.finfo(float).eps
OMEGA = np.logspace(-2, np.log10(300.0), 40)
FILTERS_S = [(PUBLISHED_GN_NUM_S, PUBLISHED_GN_DEN_S), ((1.0,), (0.25, 1.0, 1.0)), ((1.0,), (0.0004, 0.04, 1.0)),
             ((2.0, 1.0, 0.5), (1.0, 3.0, 2.0))]


def condition(tf: DiscreteTF, omega) -> np.ndarray:
    """How much evaluating num and den at z = exp(j w Ts) magnifies their rounding."""
    z = np.exp(1j * np.asarray(omega) * tf.dt)
    num = np.polyval(np.abs(tf.num), 1.0) / np.abs(np.polyval(tf.num, z))
    den = np.polyval(np.abs(tf.den), 1.0) / np.abs(np.polyval(tf.den, z))
    return num + den


def state_space_response(sys_d, omega) -> np.ndarray:
    """C (zI - A)^-1 B + D of a python-control state-space system."""
    a, b, c, d = (np.asarray(m) for m in (sys_d.A, sys_d.B, sys_d.C, sys_d.D))
    out = []
    for w in omega:
        z = np.exp(1j * w * sys_d.dt)
        out.append((c @ np.linalg.solve(z * np.eye(a.shape[0]) - a, b) + d)[0, 0])
    return np.array(out)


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
    # the printed filter's DC gain is far from 1: the misprint (docs/paper-notes.md s. 1)
    assert printed.dc_gain() == pytest.approx(0.49, abs=0.03)


def test_gn_z_has_an_exact_double_integrator():
    gn = published_gn_z(0.01)
    assert np.polyval(gn.den, 1.0) == pytest.approx(0.0, abs=1e-14)
    assert np.polyval(np.polyder(gn.den), 1.0) == pytest.approx(0.0, abs=1e-13)


@pytest.mark.parametrize("method, control_method", [("zoh", "zoh"), ("tustin", "tustin"), ("backward", "backward_diff")])
@pytest.mark.parametrize("index", range(len(FILTERS_S)))
def test_discretisations_match_python_control_c2d(method, control_method, index):
    """Our own ZOH (no python-control at run time) and the substitutions, against control.c2d (state space)."""
    num_s, den_s = FILTERS_S[index]
    ours = discretize_tf(num_s, den_s, 0.01, method)
    reference = control.c2d(control.ss(control.tf(list(num_s), list(den_s))), 0.01, control_method)
    error = np.abs(ours.freqresp(OMEGA) - state_space_response(reference, OMEGA))
    scale = np.abs(state_space_response(reference, OMEGA))
    assert np.all(error <= scale * (1e-12 + 1e3 * EPS * condition(ours, OMEGA)))


@pytest.mark.parametrize("method, k_dt, a", [("tustin", Fraction(2), Fraction(-1)), ("backward", Fraction(1), Fraction(0)),
                                             ("al-alaoui", Fraction(8, 7), Fraction(-1, 7))])
def test_substitutions_match_exact_rational_arithmetic(method, k_dt, a):
    """s = k (z - 1)/(z - a) done with fractions: Q_DOB and Q_CDOB coefficients to 1e-13."""
    dt = Fraction(0.01)
    k = k_dt / dt
    for den_s in ((Fraction(1, 4), Fraction(1), Fraction(1)), (Fraction(1, 2500), Fraction(1, 25), Fraction(1))):
        n = len(den_s) - 1

        def substitute(coeffs, n=n):  # coeffs descending in s, padded to degree n
            out = [Fraction(0)] * (n + 1)
            for power, c in enumerate(reversed(coeffs)):
                term = [c * k**power]
                for _ in range(power):
                    term = np.polymul(term, [Fraction(1), Fraction(-1)]).tolist()
                for _ in range(n - power):
                    term = np.polymul(term, [Fraction(1), -a]).tolist()
                out = [x + y for x, y in zip(out, [Fraction(0)] * (n + 1 - len(term)) + list(term))]
            return out

        num = substitute([Fraction(0)] * n + [Fraction(1)])
        den = substitute(list(den_s))
        exact_num = [float(c / den[0]) for c in num]
        exact_den = [float(c / den[0]) for c in den]
        ours = discretize_tf((1.0,), tuple(float(c) for c in den_s), 0.01, method)
        assert_allclose(ours.num, exact_num, rtol=1e-13, atol=1e-16)
        assert_allclose(ours.den, exact_den, rtol=1e-13, atol=1e-16)


def test_al_alaoui_is_the_direct_substitution():
    """Q_DOB(z) under Al-Alaoui equals Q(s) at s = 8/(7 Ts) (z - 1)/(z + 1/7), point by point on the unit circle."""
    dt = 0.01
    q = discretize_tf((1.0,), (0.25, 1.0, 1.0), dt, "al-alaoui")
    z = np.exp(1j * OMEGA * dt)
    s = 8.0 / (7.0 * dt) * (z - 1.0) / (z + 1.0 / 7.0)
    direct = 1.0 / (0.25 * s**2 + s + 1.0)
    assert_allclose(q.freqresp(OMEGA), direct, rtol=1e-12)
    assert q.dc_gain() == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(InputError, match="discretization: unknown method 'euler' \\(allowed: zoh, tustin, backward, al-alaoui\\)"):
        discretize_tf((1.0,), (1.0, 1.0), dt, "euler")
    assert DISCRETIZATIONS == ("zoh", "tustin", "backward", "al-alaoui")


def test_zoh_state_space_matches_scipy_cont2discrete():
    a_matrix, b_matrix = path_frame_matrices(EQ21, 25.0, 3200.0, wind_arm_m=0.3)
    ad, bd = zoh_state_space(a_matrix, b_matrix, 0.01)
    ref = scipy.signal.cont2discrete((a_matrix, b_matrix, np.eye(4), np.zeros((4, 3))), 0.01, "zoh")
    assert_allclose(ad, ref[0], rtol=1e-12, atol=1e-14)
    assert_allclose(bd, ref[1], rtol=1e-12, atol=1e-14)


def test_zoh_of_a_proper_filter_keeps_its_feed_through():
    tf = zoh_tf((2.0, 1.0), (1.0, 3.0), 0.01)  # 2 - 5/(s + 3)
    assert tf.num[0] == pytest.approx(2.0)
    assert tf.dc_gain() == pytest.approx(1.0 / 3.0, rel=1e-12)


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
    with pytest.raises(InputError, match="delay"):
        DelayLine(-1)


@pytest.mark.parametrize("value", [1e-300, 1e308, 100.0, 0.5, 0.0, -0.01, float("nan"), True])
def test_sample_time_outside_the_documented_range_is_refused(value):
    with pytest.raises(InputError, match=r"sample_time_s: must be in \[0.0001, 0.1\] s"):
        check_sample_time(value)
    assert check_sample_time(0.01) == 0.01


@pytest.mark.parametrize("method, image_of_infinity", [("tustin", -1.0), ("backward", 0.0), ("al-alaoui", -1.0 / 7.0)])
def test_q_over_gn_cancels_the_factors_q_and_gn_share(method, image_of_infinity):
    """The substitutions give Q_DOB and G_n (both of relative degree 2) a double zero at the image of
    s = infinity; Q / G_n drops that pair of poles and zeros and keeps the frequency response of the plain
    quotient (away from the cancelled point), and its poles are stable."""
    dt = 0.01
    q, gn = q_dob_z(dt, method), published_gn_z(dt, method)
    ratio, plain = q / gn, q.quotient_uncancelled(gn)
    assert plain.order == ratio.order + 2
    assert np.sum(np.abs(plain.poles() - image_of_infinity) < 1e-6) == 2  # a double root: found to ~sqrt(eps)
    assert not np.any(np.abs(ratio.poles() - image_of_infinity) < 1e-3)
    assert ratio.is_stable()
    # G_n's exact double integrator stays Q/G_n's exact double zero at z = 1 (to the rounding of the coefficients)
    scale = np.sum(np.abs(ratio.num))
    assert abs(np.polyval(ratio.num, 1.0)) <= 100 * EPS * scale
    assert abs(np.polyval(np.polyder(ratio.num), 1.0)) <= 100 * EPS * scale * len(ratio.num)
    # the cancelled pair moves the response by the rounding of a double root (~1e-8 relative), not more
    assert_allclose(ratio.freqresp(OMEGA), plain.freqresp(OMEGA), rtol=1e-6)
    if method == "tustin":
        assert not plain.is_stable()  # the uncancelled quotient has its double pole on the unit circle


def test_zoh_quotient_is_the_plain_product():
    """ZOH gives Q and G_n no common factor: the quotient is the plain polynomial product, coefficient for
    coefficient (no round trip through roots)."""
    q, gn = q_dob_z(0.01), published_gn_z(0.01)
    assert (q / gn) == q.quotient_uncancelled(gn)


def test_expm_matches_scipy_and_exact_cases():
    """Our numpy-only matrix exponential (a run imports no scipy) against scipy.linalg.expm, on the plants'
    augmented ZOH matrices over the speed and sample-time range and on random matrices up to a norm that needs
    scaling; and exactly known cases.  Tolerance: the exponential's relative condition is about |A| for these
    matrices, so the two agree to a few eps |A| |e^A|."""
    import scipy.linalg

    rng = np.random.default_rng(7)
    matrices = []
    for speed in (5.0, 50 / 3.6, 90 / 3.6, 40.0):
        a, b = path_frame_matrices(EQ21, speed, EQ21.nominal_mass_kg)[:2]
        for dt in (1e-4, 0.01, 0.1):
            augmented = np.zeros((a.shape[0] + b.shape[1],) * 2)
            augmented[:a.shape[0], :a.shape[0]] = a
            augmented[:a.shape[0], a.shape[0]:] = b
            matrices.append(augmented * dt)
    matrices += [rng.normal(size=(n, n)) * scale for n in (2, 5, 9) for scale in (1e-3, 0.5, 3.0, 8.0)]
    for m in matrices:
        ours, reference = expm(m), scipy.linalg.expm(m)
        scale = max(1.0, np.linalg.norm(m, 1)) * np.linalg.norm(reference, 1)
        assert np.max(np.abs(ours - reference)) <= 100 * EPS * scale
    nilpotent = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    assert_allclose(expm(nilpotent), np.eye(3) + nilpotent + nilpotent @ nilpotent / 2, rtol=0, atol=4 * EPS)
    assert_allclose(expm(np.diag([-50.0, 0.0, 2.0])), np.diag(np.exp([-50.0, 0.0, 2.0])), rtol=20 * EPS, atol=0)
    with pytest.raises(InputError, match="expm: needs a square matrix"):
        expm(np.zeros((2, 3)))


def test_expm_many_equals_expm_matrix_by_matrix():
    """Issue 27: the batched sweep discretises thousands of cars as one stack; each result is expm's own (the
    same scaling and approximant), on matrices that need no scaling and matrices that need many squarings."""
    from dobdrive.agent.discretize import expm, expm_many, zoh_state_space, zoh_state_space_many

    rng = np.random.default_rng(7)
    stack = rng.normal(size=(40, 6, 6)) * rng.uniform(0.01, 50.0, size=(40, 1, 1))
    many = expm_many(stack)
    for matrix, result in zip(stack, many):
        single = expm(matrix)
        assert np.max(np.abs(result - single)) <= 1e-13 * np.max(np.abs(single))
    a, b = rng.normal(size=(5, 4, 4)), rng.normal(size=(5, 4, 3))
    ad, bd = zoh_state_space_many(a, b, 0.01)
    for j in range(5):
        ad1, bd1 = zoh_state_space(a[j], b[j], 0.01)
        assert_allclose(ad[j], ad1, rtol=1e-13, atol=1e-15)
        assert_allclose(bd[j], bd1, rtol=1e-13, atol=1e-15)
    with pytest.raises(InputError, match="square"):
        expm_many(np.zeros((2, 3, 4)))


@pytest.mark.parametrize("order", [0, 1, 2, 3, 5, 7])
def test_the_unrolled_filter_step_is_the_transposed_direct_form_loop(order):
    """DigitalFilter.step is generated straight-line code per order (issue 27); it gives the very samples of
    the transposed direct form II loop, also after pickling and after a retune."""
    import pickle

    rng = np.random.default_rng(order)
    den = np.poly(rng.uniform(-0.9, 0.9, size=order)) if order else np.array([1.0])
    tf = DiscreteTF.from_coefficients(tuple(rng.normal(size=order + 1)), tuple(den), 0.01)
    num, den = list(tf.num), list(tf.den)

    def reference(inputs, state):
        out = []
        for x in inputs:
            y = num[0] * x + (state[0] if order else 0.0)
            for i in range(order - 1):
                state[i] = num[i + 1] * x - den[i + 1] * y + state[i + 1]
            if order:
                state[order - 1] = num[order] * x - den[order] * y
            out.append(y)
        return out

    inputs = rng.normal(size=50).tolist()
    filt = DigitalFilter(tf)
    state = [0.0] * order
    assert [filt.step(x) for x in inputs[:25]] == reference(inputs[:25], state)
    copy = pickle.loads(pickle.dumps(filt))
    assert [copy.step(x) for x in inputs[25:]] == reference(inputs[25:], list(state))
    assert [filt.step(x) for x in inputs[25:]] == reference(inputs[25:], state)
    filt.retune(tf)  # the same coefficients: the state is kept, the samples go on
    assert filt.step(0.5) == reference([0.5], state)[0]
