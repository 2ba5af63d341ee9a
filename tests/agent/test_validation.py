"""The one validation module: each check's line names the field, its interval and unit, and what was given."""

import math

import pytest

from dobdrive.agent.errors import InputError, ParamsError, given
from dobdrive.agent.validation import in_range, key_values, number, positive


@pytest.mark.parametrize("value, message", [
    (400, "speed_kmh: must be in [1, 300] km/h (got 400)"),
    (0.5, "speed_kmh: must be in [1, 300] km/h (got 0.5)"),
    (math.nan, "speed_kmh: must be in [1, 300] km/h (got nan)"),
    (math.inf, "speed_kmh: must be in [1, 300] km/h (got inf)"),
    (True, "speed_kmh: must be in [1, 300] km/h (got True)"),
    ("90", "speed_kmh: must be in [1, 300] km/h (got '90')"),
])
def test_in_range_refuses_with_the_interval_and_unit(value, message):
    with pytest.raises(InputError) as raised:
        in_range("speed_kmh", value, 1.0, 300.0, unit="km/h")
    assert str(raised.value) == message


def test_the_ends_open_or_closed_and_the_error_class_and_display_chosen():
    assert in_range("x", 1, 1.0, 2.0) == 1.0 and type(in_range("x", 1, 1.0, 2.0)) is float
    assert in_range("x", 2.0, 1.0, 2.0) == 2.0
    with pytest.raises(InputError, match=r"^x: must be in \(1, 2\] \(got 1\.0\)$"):
        in_range("x", 1.0, 1.0, 2.0, low_open=True)
    with pytest.raises(InputError, match=r"^x: must be in \[1, 2\) \(got 2\.0\)$"):
        in_range("x", 2.0, 1.0, 2.0, high_open=True)
    with pytest.raises(ParamsError, match=r"^params\.mass: must be in \[1, 2\] kg \(got 5\)$"):
        in_range("params.mass", 5.0, 1.0, 2.0, unit="kg", error=ParamsError, show=given)


def test_number_positive_and_key_values():
    assert number("kp", 3) == 3.0 and math.isnan(number("kp", math.nan))
    for bad in (math.nan, "1", None, False):
        with pytest.raises(InputError, match=r"^kp: must be a number \(got "):
            number("kp", bad, nan_ok=False)
    assert positive("gain", 0.0, allow_zero=True) == 0.0
    with pytest.raises(InputError, match=r"^gain: must be a positive number \(got 0\.0\)$"):
        positive("gain", 0.0)
    assert key_values("actuator", ["rate_limit_radps=0.5", " dead_time_s = 0.02"]) == [
        ("rate_limit_radps", 0.5), ("dead_time_s", 0.02)]
    with pytest.raises(InputError, match=r"^actuator: 'lag' is not KEY=VALUE"):
        key_values("actuator", ["lag"])
    with pytest.raises(InputError, match=r"^actuator\.lag: must be a number \(got 'slow'\)$"):
        key_values("actuator", ["lag=slow"])
