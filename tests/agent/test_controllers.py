"""Tier 1: PD, DOB and CDOB realisations, proven against the paper's eq. 12-14 and 19-20.

The loop is simulated with the project's own controller objects against a
plant realised from its transfer function; the frequency response of the
simulated loop is the DTFT of its impulse response, compared with the formulas.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from agent.controllers import CDOBController, DOBController, PDController, PDGains
from agent.discretize import derived_gn_z, published_gn_z, q_cdob_z, q_dob_z
from agent.params import EQ21, PAPER_BOX
from conftest import impulse

DT = 0.01
N_SAMPLES = 12000
OMEGA = np.logspace(-1.5, np.log10(250.0), 25)  # rad/s, below Nyquist (314 rad/s)


def dtft(h: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Frequency response of an impulse response, sum_k h_k z^-k at z = exp(j w dt)."""
    k = np.arange(h.size)
    return np.exp(-1j * np.outer(omega, k) * DT) @ h


def corner_plant(corner):
    return derived_gn_z(EQ21, corner.speed_kmh / 3.6, corner.mass_kg, DT)


def test_pd_forms():
    backward = PDGains(0.2, 0.07, "backward").transfer_function(DT)
    scaled = PDGains(0.2, 0.07, "backward-ts").transfer_function(DT)
    assert_allclose(backward.num, [0.27, -0.07])
    assert_allclose(scaled.num, [7.2, -7.0])
    pd = PDController(PDGains(0.2, 0.07, "backward"), DT)
    assert pd.step(1.0) == pytest.approx(-0.27)
    assert pd.step(1.0) == pytest.approx(-0.2)
    with pytest.raises(ValueError, match="pd_form"):
        PDGains(form="forward")


@pytest.mark.parametrize("corner", PAPER_BOX.corners(), ids=lambda c: c.name)
def test_dob_loop_matches_eq12(corner, siso_loop):
    gn = published_gn_z(DT)
    plant = corner_plant(corner)
    dob = DOBController(PDController(PDGains(), DT), gn, q_dob_z(DT))
    h_r = siso_loop(plant, dob, impulse(N_SAMPLES), np.zeros(N_SAMPLES))
    h_d = siso_loop(plant, dob, np.zeros(N_SAMPLES), impulse(N_SAMPLES))
    assert np.max(np.abs(h_r[-200:])) < 1e-8  # decayed: the DTFT of the record is the response

    C = PDGains().transfer_function(DT).freqresp(OMEGA)
    G, Gn, Q = plant.freqresp(OMEGA), gn.freqresp(OMEGA), q_dob_z(DT).freqresp(OMEGA)
    den = Gn * (1 - Q) + G * (C * Gn + Q)
    assert_allclose(dtft(h_r, OMEGA), C * G * Gn / den, rtol=1e-6)  # eq. 12, Y/R
    assert_allclose(dtft(h_d, OMEGA), Gn * (1 - Q) / den, rtol=1e-6, atol=1e-9)  # eq. 12, Y/D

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
    cdob = CDOBController(PDController(PDGains(), DT), gn, q_cdob_z(DT))
    h_r = siso_loop(plant, cdob, impulse(N_SAMPLES), np.zeros(N_SAMPLES), delay_steps)
    h_d = siso_loop(plant, cdob, np.zeros(N_SAMPLES), impulse(N_SAMPLES), delay_steps)
    assert np.max(np.abs(h_r[-200:])) < 1e-8

    z_n = np.exp(-1j * OMEGA * DT * delay_steps)
    C = PDGains().transfer_function(DT).freqresp(OMEGA)
    G, Gn, Q = plant.freqresp(OMEGA), gn.freqresp(OMEGA), q_cdob_z(DT).freqresp(OMEGA)
    den = 1 + C * Gn * Q + C * G * z_n * (1 - Q)
    assert_allclose(dtft(h_r, OMEGA), C * G * z_n / den, rtol=1e-6)  # eq. 19
    assert_allclose(dtft(h_d, OMEGA), (1 + C * Gn * Q) / den, rtol=1e-6)  # eq. 20

    # the finding of NOTES.md s. 5: with Q -> 1 the CDOB passes output disturbances through
    low = OMEGA < 0.1
    assert np.all(np.abs(dtft(h_d, OMEGA)[low] - 1.0) < 0.05)


def test_pd_alone_is_destroyed_by_delay_the_cdob_is_not(siso_loop):
    """With 0.3 s actuator delay the PD loop on G_n diverges; with the CDOB it does not (eq. 19)."""
    gn = published_gn_z(DT)
    steps = 30
    h_pd = siso_loop(gn, PDController(PDGains(), DT), impulse(3000), np.zeros(3000), steps)
    cdob = CDOBController(PDController(PDGains(), DT), gn, q_cdob_z(DT))
    h_cdob = siso_loop(gn, cdob, impulse(3000), np.zeros(3000), steps)
    assert np.max(np.abs(h_pd[-300:])) > 1.0
    assert np.max(np.abs(h_cdob[-300:])) < 1e-6
