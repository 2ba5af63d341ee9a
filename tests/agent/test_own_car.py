"""Tier 2: your own car (a parameter file with other tyres and yaw inertia) against an independent reference.

The reference is written here from the textbook single-track equations (not
dobdrive's model module), discretised with python-control's ``c2d`` (not
dobdrive's ZOH), driven by the ellipse curvature from scipy's elliptic
integral (not dobdrive's road) and closed with the paper's PD in a plain numpy
loop.  Tolerance: dobdrive reads the curvature from a 1 cm table whose linear
interpolation is exact to 1e-9 relative (``tests/agent/test_road.py``); that
error passes linearly to y, hence rtol = 1e-7 on y (and its RMS).
"""

import numpy as np
import pytest
import scipy.optimize
import scipy.special
from conftest import textbook_single_track_zoh
from numpy.testing import assert_allclose

from dobdrive.agent.params import EQ21
from dobdrive.scenarios import load_scenario, run_case

CAR = {**EQ21.as_dict(), "name": "other-car", "cornering_stiffness_front_npr": 150_000.0,
       "cornering_stiffness_rear_npr": 300_000.0, "yaw_inertia_kgm2": 2800.0}


def _write_car(path) -> None:
    path.write_text("\n".join(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}" for k, v in CAR.items()))


def _ellipse_curvature(arc_length_m, a=500.0, b=300.0):
    """kappa(s) of the ellipse from scipy's incomplete elliptic integral of the second kind."""
    m = 1.0 - (a * a) / (b * b)
    lap = 4.0 * b * scipy.special.ellipe(m)
    out = []
    for s in np.mod(arc_length_m, lap):
        t = scipy.optimize.brentq(lambda t, s=s: b * scipy.special.ellipeinc(t, m) - s, 0.0, 2 * np.pi + 1e-9, xtol=1e-15)
        out.append(a * b / (a * a * np.sin(t) ** 2 + b * b * np.cos(t) ** 2) ** 1.5)
    return np.asarray(out)


def _reference(speed_kmh: float, mass_kg: float, steps: int, dt: float = 0.01) -> np.ndarray:
    v = speed_kmh / 3.6
    ad, bd = textbook_single_track_zoh(v, mass_kg, CAR["cornering_stiffness_front_npr"],
                                       CAR["cornering_stiffness_rear_npr"], CAR["cg_to_front_axle_m"],
                                       CAR["cg_to_rear_axle_m"], CAR["yaw_inertia_kgm2"], CAR["preview_distance_m"], dt)
    kappa = _ellipse_curvature(np.arange(steps) * v * dt)
    x = np.zeros(4)
    last_error = 0.0
    y = np.empty(steps)
    for k in range(steps):
        y[k] = x[3]
        error = -x[3]
        u = 0.2 * error + 0.07 * (error - last_error)
        last_error = error
        x = ad @ x + bd @ np.array([u, kappa[k]])
    return y


def test_a_parameter_file_reproduces_an_independent_reference(tmp_path):
    car = tmp_path / "other-car.toml"
    _write_car(car)
    steps = 3000
    scenario = load_scenario("paper-ellipse").with_overrides(params=str(car), speed_kmh=70.0, mass_kg=1800.0, cases=(),
                                                             duration_s=steps * 0.01)
    assert scenario.params.name == "other-car" and scenario.params.yaw_inertia_kgm2 == 2800.0
    result = run_case(scenario, "pd")
    reference = _reference(70.0, 1800.0, steps)
    assert_allclose(result.lateral_deviation_m, reference, rtol=1e-7, atol=1e-9 * np.max(np.abs(reference)))
    assert result.rms_lateral_m == pytest.approx(np.sqrt(np.mean(reference**2)), rel=1e-7)
    # and the car is not the eq21 car: the tyres and the inertia did reach the model
    assert abs(run_case(scenario.with_overrides(params="eq21"), "pd").rms_lateral_m / result.rms_lateral_m - 1) > 0.01
