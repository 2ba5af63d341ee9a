"""Sensors (issue 24): the noise's statistics, seeds, the held value of a slow sensor, dropouts, bias."""

import math

import numpy as np
import pytest

from dobdrive.agent.errors import InputError
from dobdrive.agent.sensors import AUTOWARE_SAMPLE_SENSORS, Sensor, SensorParams, sensors_from_spec


def _errors(params, samples=20000, stream="run"):
    sensor = Sensor(params, 0.01, 2.0, stream)
    out = np.array([sensor.measure(k, 0.0, 0.0)[:2] for k in range(samples)])
    return out[:, 0], out[:, 1]


def test_the_noise_has_the_standard_deviations_asked_for():
    e, dpsi = _errors(AUTOWARE_SAMPLE_SENSORS)
    # 20,000 samples: the sample standard deviation is within 3 sigma = 3 / sqrt(2 n) = 1.5% of the truth
    assert np.std(e) == pytest.approx(0.01, rel=0.015) and abs(np.mean(e)) < 3 * 0.01 / math.sqrt(len(e))
    assert np.std(dpsi) == pytest.approx(1e-4, rel=0.015)
    assert abs(np.corrcoef(e, dpsi)[0, 1]) < 3 / math.sqrt(len(e))  # independent


def test_seeds_streams_and_sample_indices():
    a, _ = _errors(AUTOWARE_SAMPLE_SENSORS, 100)
    b, _ = _errors(AUTOWARE_SAMPLE_SENSORS, 100)
    c, _ = _errors(SensorParams("x", position_noise_m=0.01, seed=1), 100)
    d, _ = _errors(AUTOWARE_SAMPLE_SENSORS, 100, stream="warm-up")
    assert np.array_equal(a, b) and not np.allclose(a, c) and not np.allclose(a, d)
    late = Sensor(AUTOWARE_SAMPLE_SENSORS, 0.01, 2.0)
    assert late.measure(57, 0.0, 0.0)[0] == a[57]  # the noise of sample k does not depend on what came before


def test_a_slow_sensor_holds_its_value_and_y_is_formed_from_what_is_measured():
    sensor = Sensor(SensorParams("gnss", position_noise_m=0.01, update_rate_hz=10.0), 0.01, 2.0)
    values = [sensor.measure(k, 0.001 * k, 0.0) for k in range(30)]
    e = [v[0] for v in values]
    assert len(set(e[0:10])) == 1 and len(set(e[10:20])) == 1 and e[10] != e[9]
    biased = Sensor(SensorParams("bias", position_bias_m=0.2, heading_bias_rad=0.01), 0.01, 2.0)
    e_m, dpsi_m, y_m, valid = biased.measure(0, 0.5, 0.02)
    assert (e_m, dpsi_m, valid) == (pytest.approx(0.7), pytest.approx(0.03), True)
    assert y_m == pytest.approx(0.7 + 2.0 * math.sin(0.03))


def test_dropouts_keep_the_last_value_and_say_so():
    sensor = Sensor(SensorParams("lossy", position_noise_m=0.01, dropout_probability=0.3, seed=4), 0.01, 2.0)
    values = [sensor.measure(k, 0.0, 0.0) for k in range(5000)]
    lost = [not v[3] for v in values]
    assert np.mean(lost) == pytest.approx(0.3, abs=3 * math.sqrt(0.3 * 0.7 / 5000))
    for previous, current in zip(values, values[1:]):
        if not current[3]:
            assert current[0] == previous[0]  # the last value received


@pytest.mark.parametrize("spec, message", [
    (["position_noise_m=-0.1"], r"sensors.position_noise_m: must be in \[0, 10\] m"),
    (["dropout_probability=1"], r"sensors.dropout_probability: must be in \[0, 1\)"),
    (["update_rate_hz=0"], r"sensors.update_rate_hz: must be > 0 Hz"),
    (["noise=1"], r"sensors: unknown key 'noise'"),
    (["perfect"], r"sensors: unknown preset 'perfect'"),
])
def test_bad_sensors_are_one_line_errors(spec, message):
    with pytest.raises(InputError, match=message):
        sensors_from_spec(spec)


def test_the_update_period_must_be_whole_samples():
    with pytest.raises(InputError, match="sensors.update_rate_hz: the update period must be a whole number"):
        SensorParams("x", update_rate_hz=30.0).update_period_steps(0.01)
    assert SensorParams("x", update_rate_hz=10.0).update_period_steps(0.01) == 10
