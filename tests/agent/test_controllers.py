"""Tier 1: the paper's PD, DOB and CDOB, proven against eq. 12-14 and 19-20.

The loop is simulated with the project's own controller objects against a
plant realised from its transfer function; the frequency response of the
simulated loop is the DTFT of its impulse response, compared with the formulas.

Tolerance, from what is compared:

- the formulas are well conditioned here (evaluated in float64 and in extended
  precision they agree to 1e-10 at every frequency used): ``rtol = 1e-8``;
- the DTFT is a sum of N = 12,000 terms whose result can be far smaller than the
  terms (the disturbance response Y/D -> 0 at low frequency while h_0 = 1); its
  rounding is bounded by N eps sum |h_k|, the worst-case error of a float64 sum;
- the simulated response has one more, larger, error: the CDOB loop's
  closed-loop transfer function has a double
pole-zero cancellation at z = 1 (both G and G_n hold a double integrator); the
cancelled modes are exactly invisible, but rounding excites them, and their
drift (a ramp of order 1e-13 per sample) is what remains in the tail of a
response that has otherwise decayed.  Its DTFT is bounded by the sum of its
magnitudes, at most N times its final size, which the test *measures* from the
same run: ``atol = N * max|h[-200:]|``.  Near z = 1 (the lowest frequencies) this
bound dominates; a fixed rtol alone would hold on one machine and fail on another.
"""

import numpy as np
import pytest
from conftest import context, impulse
from numpy.testing import assert_allclose

from dobdrive.agent.controllers.contract import Measurement
from dobdrive.agent.controllers.paper import PD, PDCDOB, PDDOB, PDGains
from dobdrive.agent.discretize import derived_gn_z, published_gn_z, q_cdob_z, q_dob_z
from dobdrive.agent.errors import InputError
from dobdrive.agent.params import EQ21, PAPER_BOX

DT = 0.01
N_SAMPLES = 12000
OMEGA = np.logspace(-1.5, np.log10(250.0), 25)  # rad/s, below Nyquist (314 rad/s)
RTOL = 1e-8  # formula and DTFT rounding (see the module docstring)


def dtft(h: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Frequency response of an impulse response, sum_k h_k z^-k at z = exp(j w dt)."""
    k = np.arange(h.size)
    return np.exp(-1j * np.outer(omega, k) * DT) @ h


def drift_bound(h: np.ndarray) -> float:
    """The DTFT's error bound: the drift of cancelled modes (N times what is left at the end of a response
    whose exact tail has decayed) plus the rounding of the sum (N eps sum |h_k|)."""
    return h.size * float(np.max(np.abs(h[-200:]))) + h.size * np.finfo(float).eps * float(np.sum(np.abs(h)))


def corner_plant(corner):
    return derived_gn_z(EQ21, corner.speed_kmh / 3.6, corner.mass_kg, DT)


def test_pd_forms():
    backward = PDGains(0.2, 0.07, "backward").transfer_function(DT)
    scaled = PDGains(0.2, 0.07, "backward-ts").transfer_function(DT)
    assert_allclose(backward.num, [0.27, -0.07])
    assert_allclose(scaled.num, [7.2, -7.0])
    pd = PD(context(), 0.2, 0.07, "backward")
    assert pd.step(Measurement(0.0, 1.0, 1.0, 0.0, 0.0, 16.7)) == pytest.approx(-0.27)
    assert pd.step(Measurement(0.01, 1.0, 1.0, 0.0, 0.0, 16.7)) == pytest.approx(-0.2)
    with pytest.raises(InputError, match="pd_form"):
        PDGains(form="forward")
    with pytest.raises(InputError, match="nominal_model: unknown value 'nope'"):
        PDDOB(context(), nominal_model="nope")


@pytest.mark.parametrize("corner", PAPER_BOX.corners(), ids=lambda c: c.name)
def test_dob_loop_matches_eq12(corner, siso_loop):
    gn = published_gn_z(DT)
    plant = corner_plant(corner)
    dob = PDDOB(context(), nominal=gn, q_filter=q_dob_z(DT))
    h_r = siso_loop(plant, dob, impulse(N_SAMPLES), np.zeros(N_SAMPLES))
    h_d = siso_loop(plant, dob, np.zeros(N_SAMPLES), impulse(N_SAMPLES))
    assert np.max(np.abs(h_r[-200:])) < 1e-8  # decayed: the DTFT of the record is the response

    C = PDGains().transfer_function(DT).freqresp(OMEGA)
    G, Gn, Q = plant.freqresp(OMEGA), gn.freqresp(OMEGA), q_dob_z(DT).freqresp(OMEGA)
    den = Gn * (1 - Q) + G * (C * Gn + Q)
    assert_allclose(dtft(h_r, OMEGA), C * G * Gn / den, rtol=RTOL, atol=drift_bound(h_r))  # eq. 12, Y/R
    assert_allclose(dtft(h_d, OMEGA), Gn * (1 - Q) / den, rtol=RTOL, atol=drift_bound(h_d))  # eq. 12, Y/D

    # eq. 13-14: where Q -> 1 (low frequency) Y/R -> C Gn / (1 + C Gn) and Y/D -> 0
    low = OMEGA < 0.1
    nominal = C * Gn / (1 + C * Gn)
    assert np.all(np.abs(dtft(h_r, OMEGA)[low] - nominal[low]) < 0.02 * np.abs(nominal[low]))
    assert np.all(np.abs(dtft(h_d, OMEGA)[low]) < 0.01)


@pytest.mark.parametrize("delay_steps", [0, 5, 20])
@pytest.mark.parametrize("corner_name", ["nominal", "d"])
def test_cdob_loop_matches_eq19_eq20(delay_steps, corner_name, siso_loop):
    gn = published_gn_z(DT)
    plant = gn if corner_name == "nominal" else corner_plant(PAPER_BOX.corner(corner_name))
    cdob = PDCDOB(context(), nominal=gn, q_filter=q_cdob_z(DT))
    h_r = siso_loop(plant, cdob, impulse(N_SAMPLES), np.zeros(N_SAMPLES), delay_steps)
    h_d = siso_loop(plant, cdob, np.zeros(N_SAMPLES), impulse(N_SAMPLES), delay_steps)
    assert np.max(np.abs(h_r[-200:])) < 1e-8

    z_n = np.exp(-1j * OMEGA * DT * delay_steps)
    C = PDGains().transfer_function(DT).freqresp(OMEGA)
    G, Gn, Q = plant.freqresp(OMEGA), gn.freqresp(OMEGA), q_cdob_z(DT).freqresp(OMEGA)
    den = 1 + C * Gn * Q + C * G * z_n * (1 - Q)
    assert_allclose(dtft(h_r, OMEGA), C * G * z_n / den, rtol=RTOL, atol=drift_bound(h_r))  # eq. 19
    # eq. 20 (its impulse response starts with the unit output disturbance itself)
    assert_allclose(dtft(h_d, OMEGA), (1 + C * Gn * Q) / den, rtol=RTOL, atol=drift_bound(h_d))

    # the finding of docs/paper-notes.md s. 5: with Q -> 1 the CDOB passes output disturbances through
    low = OMEGA < 0.1
    assert np.all(np.abs(dtft(h_d, OMEGA)[low] - 1.0) < 0.05)


def test_pd_alone_is_destroyed_by_delay_the_cdob_is_not(siso_loop):
    """With 0.3 s actuator delay the PD loop on G_n diverges; with the CDOB it does not (eq. 19)."""
    gn = published_gn_z(DT)
    steps = 30
    h_pd = siso_loop(gn, PD(context()), impulse(3000), np.zeros(3000), steps)
    cdob = PDCDOB(context(), nominal=gn, q_filter=q_cdob_z(DT))
    h_cdob = siso_loop(gn, cdob, impulse(3000), np.zeros(3000), steps)
    assert np.max(np.abs(h_pd[-300:])) > 1.0
    assert np.max(np.abs(h_cdob[-300:])) < 1e-6


@pytest.mark.parametrize("method", ["tustin", "backward", "al-alaoui"])
def test_observers_with_feed_through_filters_match_eq12_and_eq19(method, siso_loop):
    """Discretisations other than ZOH give Q(z) a direct feed-through: the algebraic loops are solved exactly."""
    gn = published_gn_z(DT, method)
    plant = corner_plant(PAPER_BOX.corner("c"))
    dob = PDDOB(context(), discretization=method)
    assert dob.q_filter.num[0] != 0.0 and dob.nominal.num[0] != 0.0
    h = siso_loop(plant, dob, impulse(N_SAMPLES), np.zeros(N_SAMPLES))
    C = PDGains().transfer_function(DT).freqresp(OMEGA)
    G, Gn, Q = plant.freqresp(OMEGA), gn.freqresp(OMEGA), dob.q_filter.freqresp(OMEGA)
    assert_allclose(dtft(h, OMEGA), C * G * Gn / (Gn * (1 - Q) + G * (C * Gn + Q)), rtol=RTOL, atol=drift_bound(h))
    cdob = PDCDOB(context(), discretization=method)
    h = siso_loop(plant, cdob, impulse(N_SAMPLES), np.zeros(N_SAMPLES), 5)
    Q = cdob.q_filter.freqresp(OMEGA)
    z_n = np.exp(-1j * OMEGA * DT * 5)
    assert_allclose(dtft(h, OMEGA), C * G * z_n / (1 + C * Gn * Q + C * G * z_n * (1 - Q)), rtol=RTOL,
                    atol=drift_bound(h))
