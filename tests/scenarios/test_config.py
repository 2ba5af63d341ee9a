"""Scenario files: shipped scenarios load, bad content is rejected with a one-line message."""

import pytest

from scenarios.config import Scenario, ScenarioError, available_scenarios, load_scenario, scenario_from_dict


def test_shipped_scenarios_load():
    assert {"paper-ellipse", "paper-crosswind", "paper-delay"} <= set(available_scenarios())
    ellipse = load_scenario("paper-ellipse")
    assert [(c.name, c.speed_kmh, c.mass_kg) for c in ellipse.cases] == [
        ("a", 50, 1600), ("b", 50, 3200), ("c", 90, 1600), ("d", 90, 3200)]
    assert (ellipse.semi_axis_x_m, ellipse.semi_axis_y_m, ellipse.sample_time_s, ellipse.duration_s) == (500, 300, 0.01, 60)
    wind = load_scenario("paper-crosswind")
    assert [(z.start_m, z.end_m, z.force_n) for z in wind.crosswind] == [(400, 700, 500)]
    assert wind.wind_arm_m == 0.3
    delay = load_scenario("paper-delay")
    assert delay.actuator_delay_steps == 100 and delay.start == "steady-state"


@pytest.mark.parametrize(
    "document, message",
    [
        ({"vehicle": {"speed_kmh": 0}}, "speed_kmh: must be in (0, 300] km/h"),
        ({"vehicle": {"mass_kg": -5}}, "mass_kg: must be in (0, 100000] kg"),
        ({"vehicle": {"colour": "red"}}, "vehicle.colour: unknown key"),
        ({"wheels": 4}, "wheels: unknown key"),
        ({"vehicle": {"params": "table3"}}, "params: unknown value 'table3' (allowed: eq21, table1)"),
        ({"controller": {"controller": "lqr"}}, "controller: unknown value 'lqr'"),
        ({"controller": {"actuator_delay_s": -0.1}}, "actuator_delay_s: must be in [0, 10] s"),
        ({"controller": {"actuator_delay_s": 0.005}}, "actuator_delay_s: must be a whole number of samples"),
        ({"crosswind": [{"start_m": 5, "end_m": 1, "force_n": 1}]}, "crosswind[0].end_m: must be > start_m"),
        ({"crosswind": [{"start_m": 0, "end_m": 1, "force": 1}]}, "crosswind[0].force: unknown key"),
        ({"cases": [{"speed_kmh": 50, "mass": 1}]}, "cases[0].mass: unknown key"),
        ({"vehicle": {"speed_kmh": "fast"}}, "speed_kmh: must be a number"),
    ],
)
def test_bad_content_is_rejected_with_the_field(document, message):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(document)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_malformed_and_missing_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle\nspeed_kmh = 3")
    with pytest.raises(ScenarioError, match="malformed TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")


def test_overrides_are_validated():
    scenario = Scenario()
    assert scenario.with_overrides(speed_kmh=90.0, mass_kg=None).speed_kmh == 90.0
    with pytest.raises(ScenarioError, match="speed_kmh"):
        scenario.with_overrides(speed_kmh=-1.0)
    with pytest.raises(ScenarioError, match="top_speed: unknown scenario field"):
        scenario.with_overrides(top_speed=3)
