"""The scenario schema: one Field per scenario field, the sections' fields declared beside their dataclasses,
and the same line for a bad value wherever it is given (a file, Python, a word of the command line)."""

from dataclasses import fields

import pytest

from dobdrive.agent.actuator import ACTUATOR_FIELDS, ACTUATOR_SCHEMA, ActuatorParams
from dobdrive.agent.errors import ScenarioError
from dobdrive.agent.params import PARAMS_SCHEMA, VehicleParams
from dobdrive.agent.sensors import SENSOR_FIELDS, SENSOR_SCHEMA, SensorParams
from dobdrive.scenarios.config import Scenario, numeric_fields, scenario_from_dict
from dobdrive.scenarios.schema import (SCENARIO_SCHEMA, SECTIONS, ZONE_SCHEMA, check_field, field_from_text,
                                       scenario_field)


def test_every_schema_field_is_a_scenario_field_in_one_of_the_sections():
    names = {f.name for f in fields(Scenario)}
    assert set(SCENARIO_SCHEMA) <= names
    assert {field.section for field in SCENARIO_SCHEMA.values()} == set(SECTIONS)
    assert {(f.section, f.key): f.name for f in SCENARIO_SCHEMA.values() if f.key} == {
        ("path", "kind"): "path_kind", ("path", "length_m"): "straight_length_m", ("path", "lane"): "route_lane"}
    assert ZONE_SCHEMA["friction"] is SCENARIO_SCHEMA["friction"]  # a friction zone's mu is the vehicle's field
    default = Scenario()
    for name, field in SCENARIO_SCHEMA.items():
        assert field.check(getattr(default, name)) == getattr(default, name), name


def test_the_sections_declare_the_fields_of_their_dataclasses():
    for schema, klass in ((ACTUATOR_SCHEMA, ActuatorParams), (SENSOR_SCHEMA, SensorParams),
                          (PARAMS_SCHEMA, VehicleParams)):
        assert [field.name for field in schema] == [f.name for f in fields(klass) if f.name != "name"]
    assert ACTUATOR_FIELDS == tuple(f.name for f in ACTUATOR_SCHEMA)
    assert SENSOR_FIELDS == tuple(f.name for f in SENSOR_SCHEMA)
    assert "actuator.dead_time_s" in numeric_fields() and "speed_kmh" in numeric_fields()
    assert "pd_form" not in numeric_fields()


@pytest.mark.parametrize("name, word, line", [
    ("kp", "nan", "kp: must be in [-1000, 1000] rad/m (got nan)"),
    ("speed_kmh", "fast", "speed_kmh: must be a number (got 'fast')"),
    ("traffic_vehicles", "2.5", "traffic_vehicles: must be a whole number (got 2.5)"),
    ("pd_form", "forward", "pd_form: unknown value 'forward' (allowed: backward, backward-ts)"),
    ("actuator.dead_time_s", "6", "actuator.dead_time_s: must be in [0, 5] s (got 6)"),
    ("sensors.update_rate_hz", "0", "sensors.update_rate_hz: must be > 0 Hz (inf: every sample) (got 0)"),
])
def test_a_word_for_a_field_is_checked_by_the_schema(name, word, line):
    with pytest.raises(ScenarioError) as raised:
        field_from_text(name, word)
    assert str(raised.value) == line
    assert field_from_text("speed_kmh", "90") == 90.0 and field_from_text("actuator.dead_time_s", "0.1") == 0.1


def test_the_same_bad_value_is_the_same_line_in_a_file_in_python_and_as_a_word():
    def line(call):
        with pytest.raises(ScenarioError) as raised:
            call()
        return str(raised.value)

    path = {"path": {"kind": "ellipse"}}
    for section, name, value in (("vehicle", "speed_kmh", 400), ("controller", "kp", float("nan")),
                                 ("traffic", "lanes", 7), ("simulation", "host", "cloud")):
        from_file = line(lambda: scenario_from_dict({**path, section: {name: value}}))
        assert from_file == line(lambda: Scenario(**{name: value})) == line(lambda: field_from_text(name, str(value)))
        assert from_file == line(lambda: check_field(name, value))
    in_a_case = line(lambda: scenario_from_dict({**path, "cases": [{"speed_kmh": 400}]}))
    assert in_a_case == "cases[0]." + line(lambda: field_from_text("speed_kmh", "400"))


def test_an_unknown_field_or_section_is_one_line():
    for name, start in (("speed", "speed: unknown scenario field (allowed: "),
                        ("actuator.lag_s", "actuator.lag_s: unknown actuator field (allowed: dead_time_s, "),
                        ("wheels.count", "wheels: unknown section")):
        with pytest.raises(ScenarioError, match="^" + start.replace("(", r"\(").replace(".", r"\.")):
            scenario_field(name)
