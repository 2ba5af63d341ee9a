"""The one validation module: each check's line names the field, its interval and unit, and what was given."""

import math
from pathlib import Path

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


# -- declared fields ------------------------------------------------------------------------------------------

from dobdrive.agent.errors import ScenarioError  # noqa: E402
from dobdrive.agent.validation import FIELD_KINDS, Field  # noqa: E402

SPEED = Field("speed_kmh", "float", 1.0, 300.0, unit="km/h", help="speed V")


def _line(call) -> str:
    with pytest.raises(InputError) as raised:
        call()
    return str(raised.value)


def test_a_float_field_checks_as_number_then_in_range_did():
    for value in (400, 0.5, math.nan, math.inf, -1e-300):
        for show in (repr, given):
            expected = _line(lambda: in_range("speed_kmh", value, 1.0, 300.0, unit="km/h", show=show))
            assert _line(lambda: SPEED.check(value, show=show)) == expected
    for value in ("90", True, None, [90]):
        assert _line(lambda: SPEED.check(value)) == _line(lambda: number("speed_kmh", value))
    assert SPEED.check(90) == 90.0 and type(SPEED.check(90)) is float
    with pytest.raises(ScenarioError, match=r"^cases\[2\]\.speed_kmh: must be in \[1, 300\] km/h \(got 400\)$"):
        SPEED.check(400, "cases[2].speed_kmh", ScenarioError, given)


@pytest.mark.parametrize("word, value", [("400", 400), ("1e-300", 1e-300), ("nan", math.nan), ("-inf", -math.inf),
                                         ("fast", "fast"), ("", "")])
def test_a_word_gets_the_line_its_value_gets_in_a_file(word, value):
    """``--speed-kmh 400`` and ``speed_kmh = 400`` are the same line (the flag's word read as a number first)."""
    assert _line(lambda: SPEED.parse(word, show=given)) == _line(lambda: SPEED.check(value, show=given))
    assert SPEED.parse(" 90 ") == 90.0


def test_an_int_field_takes_whole_numbers_and_prints_its_ends_as_integers():
    seed = Field("seed", "int", 0, 2**31, high_open=True)
    assert seed.check(3.0) == 3 and type(seed.check(3.0)) is int and seed.parse("1e3") == 1000
    assert _line(lambda: seed.check(2.5)) == "seed: must be a whole number (got 2.5)"
    assert _line(lambda: seed.parse("2.5")) == "seed: must be a whole number (got 2.5)"
    assert _line(lambda: seed.parse("abc")) == "seed: must be a whole number (got 'abc')"
    assert _line(lambda: seed.check(True)) == "seed: must be a whole number (got True)"
    assert _line(lambda: seed.check(2**31)) == "seed: must be in [0, 2147483648) (got 2147483648)"
    lanes = Field("lanes", "int", 1, 6)
    assert _line(lambda: lanes.check(7.0, show=given)) == "lanes: must be in [1, 6] (got 7)"


def test_a_limit_is_a_number_above_its_low_end_inf_meaning_none():
    rate = Field("rate_limit_rps", "limit", 0.0, unit="rad/s", inf_means="inf: no limit")
    assert rate.check(math.inf) == math.inf and rate.check(5) == 5.0
    for bad in (0.0, -1.0, math.nan):
        assert _line(lambda: rate.check(bad, "actuator.rate_limit_rps")) == (
            f"actuator.rate_limit_rps: must be > 0 rad/s (inf: no limit) (got {bad!r})")
    assert _line(lambda: rate.check("fast")) == "rate_limit_rps: must be a number (got 'fast')"


def test_choices_paths_and_edges():
    form = Field("pd_form", "choice", choices=("backward", "backward-ts"))
    assert form.check("backward") == "backward" and form.parse("backward-ts") == "backward-ts"
    assert _line(lambda: form.check("forward")) == "pd_form: unknown value 'forward' (allowed: backward, backward-ts)"
    plant = Field("plant", "choice", choices=("auto",), more_choices=lambda: ("auto", "mine"))
    assert plant.check("mine") == "mine"
    assert _line(lambda: plant.check(3)) == "plant: unknown value 3 (allowed: auto, mine)"
    assert Field("net_file", "path").check(None) == "" and Field("net_file", "path").check(Path("a.xml")) == "a.xml"
    assert _line(lambda: Field("net_file", "path").check(3)) == "net_file: must be a file path (got 3)"
    assert Field("route_files", "paths").check("a.rou.xml") == ("a.rou.xml",)
    assert _line(lambda: Field("route_files", "paths").check([1])) == "route_files: must be a list of file paths"
    assert Field("route", "edges").check("e1, e2 e3") == ("e1", "e2", "e3")
    assert _line(lambda: Field("route", "edges").check([""])) == "route: must be a route id or a list of edge ids"


def test_the_help_line_has_the_range_and_unit_and_an_unknown_kind_is_refused():
    assert SPEED.describe() == "speed V in [1, 300] km/h" and SPEED.interval() == "[1, 300] km/h"
    assert Field("t", "float", 0.0, 604800.0, low_open=True, unit="s").describe("time") == "time in (0, 604800] s"
    assert Field("n", "int", 0, 500).describe("vehicles") == "vehicles in [0, 500]"
    assert Field("r", "limit", 0.0, unit="Hz", inf_means="inf: every sample").describe("rate") == (
        "rate, > 0 Hz (inf: every sample)")
    assert Field("host", "choice", choices=("none",), help="simulation host").describe() == "simulation host"
    assert set(FIELD_KINDS) == {"float", "limit", "int", "choice", "path", "paths", "edges"}
    with pytest.raises(ValueError, match="unknown kind 'number'"):
        Field("x", "number")
