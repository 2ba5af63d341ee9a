"""Plants from installed packages (entry points ``dobdrive.plants``): a package a user installs makes
``--plant its-name`` work, without SUMO and in SUMO, and a plug-in that is not a plant is one line, exit 2."""

import json

import pytest
from conftest import pip_install_target, plugin_wheel, run_dobdrive

from dobdrive.agent.errors import InputError
from dobdrive.agent.plant_plugins import build_plugin_plant, plant_names

PLUGIN = '''
from dobdrive.agent.plants import GlobalSingleTrack


def make_car(*, params, virtual_mass_kg, sample_time_s, speed_mps, wind_arm_m, friction, actuator):
    """The built-in nonlinear car, by the plug-in door."""
    return GlobalSingleTrack(params, virtual_mass_kg, sample_time_s, speed_mps, wind_arm_m, friction, actuator)


class NotACar:
    def __init__(self, **arguments):
        pass


def broken(**arguments):
    raise RuntimeError("no tyres")
'''
ENTRY_POINTS = ("[dobdrive.plants]\ntiny-car = tiny_plant:make_car\nnot-a-car = tiny_plant:NotACar\n"
                "broken-car = tiny_plant:broken\nmissing-car = tiny_plant:nowhere\nlinear = tiny_plant:broken\n")


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plant-plugin")
    return pip_install_target(plugin_wheel(folder, "tiny_plant", PLUGIN, ENTRY_POINTS), folder / "site")


def _summary(env, *args):
    done = run_dobdrive("run", "--duration-s", "10", "--json", "--no-progress", *args, env=env)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_an_installed_plant_runs_as_the_builtin_it_wraps(plugin_env):
    mine, builtin = (_summary(plugin_env, "--host", "none", "--plant", plant) for plant in ("tiny-car", "nonlinear"))
    assert mine["plant"] == "tiny-car" and builtin["plant"] == "nonlinear"
    assert mine["rms_lateral_m"] == builtin["rms_lateral_m"] and mine["max_lateral_m"] == builtin["max_lateral_m"]
    assert _summary(plugin_env, "--host", "none", "--plant", "linear")["plant"] == "linear"  # the built-in wins


@pytest.mark.sumo
def test_an_installed_plant_drives_in_sumo_as_the_builtin_it_wraps(plugin_env):
    mine, builtin = (_summary(plugin_env, "--host", "sumo", "--plant", plant) for plant in ("tiny-car", "nonlinear"))
    assert mine["status"] == builtin["status"] == "ok"
    assert mine["rms_lateral_m"] == builtin["rms_lateral_m"]


@pytest.mark.parametrize("plant, message", [
    ("not-a-car", "plant: plug-in 'not-a-car' (tiny_plant:NotACar) returned NotACar, not a plant "
                  "(missing: start_at, step, pose, yaw_rate_rps)"),
    ("broken-car", "plant: plug-in 'broken-car' (tiny_plant:broken) raised: RuntimeError: no tyres"),
    ("missing-car", "plant: plug-in 'missing-car' (tiny_plant:nowhere) does not import: AttributeError"),
    ("tiny-carx", "plant: unknown value 'tiny-carx' (allowed: auto, linear, nonlinear, commonroad-std, broken-car, "
                  "missing-car, not-a-car, tiny-car)"),
])
def test_a_plugin_that_is_not_a_plant_is_one_line_exit_2(plugin_env, plant, message):
    done = run_dobdrive("run", "--host", "none", "--plant", plant, "--no-progress", env=plugin_env)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert done.stderr.strip().startswith(f"dobdrive: error: {message}"), done.stderr


def test_a_builtin_name_wins_and_without_plugins_the_builtins_are_all():
    assert plant_names() == ("auto", "linear", "nonlinear", "commonroad-std")  # no plug-in in this environment
    with pytest.raises(InputError, match="plant: unknown plant 'tiny-car'"):
        build_plugin_plant("tiny-car")
