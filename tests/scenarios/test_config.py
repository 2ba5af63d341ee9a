"""Scenario files: shipped scenarios load, bad content is rejected with a one-line message naming the field."""

import pytest

from dobdrive.agent.errors import InputError, ScenarioError
from dobdrive.agent.params import EQ21
from dobdrive.scenarios.config import (
    Scenario,
    available_scenarios,
    load_scenario,
    scenario_from_dict,
)

PATH = {"path": {"kind": "ellipse"}}


def test_shipped_scenarios_load():
    assert {"paper-ellipse", "paper-crosswind", "paper-delay", "traffic-loop", "double-lane-change",
            "clothoid-highway"} <= set(available_scenarios())
    ellipse = load_scenario("paper-ellipse")
    assert [(c.name, c.speed_kmh, c.mass_kg) for c in ellipse.cases] == [
        ("a", 50, 1600), ("b", 50, 3200), ("c", 90, 1600), ("d", 90, 3200)]
    assert (ellipse.semi_axis_x_m, ellipse.semi_axis_y_m, ellipse.sample_time_s, ellipse.duration_s) == (500, 300, 0.01, 60)
    assert ellipse.params is EQ21 and ellipse.source == "paper-ellipse"
    wind = load_scenario("paper-crosswind")
    assert [(z.start_m, z.end_m, z.force_n) for z in wind.crosswind] == [(400, 700, 500)]
    assert wind.wind_arm_m == 0.3
    delay = load_scenario("paper-delay")
    assert delay.actuator_delay_steps == 100 and delay.start == "steady-state"
    for name in available_scenarios():
        load_scenario(name)


@pytest.mark.parametrize(
    "document, message",
    [
        ({"vehicle": {"speed_kmh": 0}}, "speed_kmh: must be in [1, 300] km/h (got 0)"),
        ({"vehicle": {"mass_kg": -5}}, "mass_kg: must be in [100, 100000] kg (got -5)"),
        ({"vehicle": {"colour": "red"}}, "vehicle.colour: unknown key"),
        ({"wheels": 4}, "wheels: unknown key"),
        ({"vehicle": {"params": "table3"}}, "params: unknown parameter set 'table3' (allowed: eq21, table1"),
        ({"vehicle": {"params": {"name": "x"}}}, "vehicle.params.yaw_inertia_kgm2: missing"),
        ({"controller": {"controller": "lqg"}}, "controller: unknown controller 'lqg'"),
        ({"controller": {"options": {"kp": [1, 2]}}}, "controller.options.kp: must be a scalar"),
        ({"controller": {"actuator_delay_s": -0.1}}, "actuator_delay_s: must be in [0, 10] s"),
        ({"controller": {"actuator_delay_s": 0.005}}, "actuator_delay_s: must be a whole number of samples"),
        ({"crosswind": [{"start_m": 5, "end_m": 1, "force_n": 1}]}, "crosswind[0].end_m: must be > start_m"),
        ({"crosswind": [{"start_m": 0, "end_m": 1, "force": 1}]}, "crosswind[0].force: unknown key"),
        ({"crosswind": [{"start_m": 900000, "end_m": 900100, "force_n": 500, "name": "far"}]},
         "crosswind[0] (far).start_m: 900000 m lies beyond the loop length (2552.7 m)"),
        ({"crosswind": [{"start_m": 2500, "end_m": 2600, "force_n": 500}]}, "crosswind[0] (zone0).end_m: 2600 m lies beyond"),
        ({"cases": [{"speed_kmh": 50, "mass": 1}]}, "cases[0].mass: unknown key"),
        ({"cases": [{"speed_kmh": 50}, {"speed_kmh": -3}]}, "cases[1].speed_kmh: must be in [1, 300] km/h (got -3)"),
        ({"vehicle": {"speed_kmh": "fast"}}, "speed_kmh: must be a number"),
        ({"simulation": {"duration_s": 0.004}}, "duration_s: must be at least one sample (>= sample_time_s = 0.01 s"),
        ({"simulation": {"sample_time_s": 1e-9}}, "sample_time_s: must be in [0.0001, 0.1] s"),
        ({"simulation": {"sample_time_s": 0.0001, "duration_s": 36000}}, "duration_s: at most 60,480,000 samples"),
        ({"traffic": {"lanes": 2, "ego_lane": 9}}, "ego_lane: must be in [0, 5]"),
        ({"traffic": {"lanes": 2, "ego_lane": 2}}, "ego_lane: no lane 2 on a 2-lane road"),
        ({"path": {"kind": "sumo"}}, "net_file: path.kind = 'sumo' needs net_file"),
        # issue 23: physical minimums (a 1e-100 kg car was a perfect score), the value printed as it was given
        ({"vehicle": {"mass_kg": 1e-100}}, "mass_kg: must be in [100, 100000] kg (got 1e-100)"),
        ({"vehicle": {"mass_kg": 100000.01}}, "mass_kg: must be in [100, 100000] kg (got 100000.01)"),
        ({"vehicle": {"friction": 1e-100}}, "friction: must be in [0.05, 2] (got 1e-100)"),
        ({"vehicle": {"speed_kmh": 1e-300}}, "speed_kmh: must be in [1, 300] km/h (got 1e-300)"),
        ({"cases": [{"speed_kmh": 50, "mass_kg": 99.5}]}, "cases[0].mass_kg: must be in [100, 100000] kg (got 99.5)"),
        ({"vehicle": {"params": {**EQ21.as_dict(), "yaw_inertia_kgm2": 1e-100}}},
         "vehicle.params.yaw_inertia_kgm2: must be in [10, 1e+06] kg m^2 (got 1e-100)"),
        ({"vehicle": {"params": {**EQ21.as_dict(), "nominal_mass_kg": 1.0}}},
         "vehicle.params.nominal_mass_kg: must be in [100, 100000] kg (got 1)"),
        ({"vehicle": {"params": {**EQ21.as_dict(), "cg_to_front_axle_m": 1e-9}}},
         "vehicle.params.cg_to_front_axle_m: must be in [0.1, 20] m (got 1e-09)"),
    ],
)
def test_bad_content_is_rejected_with_the_field(document, message):
    with pytest.raises(InputError) as info:
        scenario_from_dict({**PATH, **document} if "path" not in document else document)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_malformed_empty_binary_and_missing_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle\nspeed_kmh = 3")
    with pytest.raises(ScenarioError, match="malformed TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    empty = tmp_path / "empty.toml"
    empty.write_bytes(b"")
    with pytest.raises(ScenarioError, match=f"scenario: {empty} is empty"):
        load_scenario(empty)
    pathless = tmp_path / "pathless.toml"
    pathless.write_text("[vehicle]\nspeed_kmh = 60\n")
    with pytest.raises(ScenarioError, match="has no \\[path\\] section"):
        load_scenario(pathless)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ScenarioError, match=f"scenario: {binary} is not a text file"):
        load_scenario(binary)


def test_your_own_car_inline_or_from_a_file_next_to_the_scenario(tmp_path):
    car = {**EQ21.as_dict(), "name": "mycar", "yaw_inertia_kgm2": 3000.0}
    (tmp_path / "cars").mkdir()
    (tmp_path / "cars" / "mycar.toml").write_text("\n".join(
        f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}" for k, v in car.items()))
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text('[path]\nkind = "ellipse"\n[vehicle]\nparams = "cars/mycar.toml"\n')
    assert load_scenario(scenario_file).params.yaw_inertia_kgm2 == 3000.0
    inline = tmp_path / "inline.toml"
    inline.write_text('[path]\nkind = "ellipse"\n[vehicle.params]\n' + "\n".join(
        f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}" for k, v in car.items()))
    assert load_scenario(inline).params.name == "mycar"


def test_controller_options_from_the_file(tmp_path):
    path = tmp_path / "opts.toml"
    path.write_text('[path]\nkind = "ellipse"\n[controller]\ncontroller = "stanley"\n[controller.options]\ngain = 3.0\n')
    scenario = load_scenario(path)
    assert scenario.controller == "stanley" and scenario.controller_options == (("gain", 3.0),)


def test_overrides_are_validated():
    scenario = Scenario()
    assert scenario.with_overrides(speed_kmh=90.0, mass_kg=None).speed_kmh == 90.0
    with pytest.raises(ScenarioError, match="speed_kmh"):
        scenario.with_overrides(speed_kmh=-1.0)
    with pytest.raises(ScenarioError, match="top_speed: unknown scenario field"):
        scenario.with_overrides(top_speed=3)
    assert scenario.with_overrides(params="table1").params.name == "table1"
