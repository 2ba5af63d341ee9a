"""Tier 1: the controller registry: names, loading by path and by module, options."""

import pytest
from conftest import context

from dobdrive.agent.controllers.registry import (
    BUILTINS,
    build_controller,
    check_explicit_options,
    controller_names,
    controller_options,
    load_controller_class,
    parse_option,
    resolve_controller,
)
from dobdrive.agent.errors import ControllerBuildError, ControllerSpecError, InputError


def test_every_builtin_loads_through_the_same_door():
    assert controller_names() == ["pd", "pd+dob", "pd+cdob", "pd+pdob", "pd+smith", "stanley", "lqr",
                                  "lqr+predictor", "lqr+actuator"]
    for name in controller_names():
        spec = resolve_controller(name)
        assert spec.builtin and spec.label == name and spec.target == BUILTINS[name].target
        cls = load_controller_class(spec)
        assert callable(cls.reset) and callable(cls.step)
    same = resolve_controller("dobdrive.agent.controllers.paper:PD")
    assert load_controller_class(same) is load_controller_class(resolve_controller("pd")) and same.label == "PD"


def test_a_file_controller_loads_by_path(tmp_path):
    path = tmp_path / "mine.py"
    path.write_text("class Mine:\n    def __init__(self, context, gain=1.0):\n        self.gain = gain\n"
                    "    def reset(self):\n        pass\n    def step(self, m):\n        return -self.gain * m.lateral_deviation_m\n")
    spec = resolve_controller(f"{path}:Mine")
    assert spec.label == "Mine" and not spec.builtin
    cls = load_controller_class(spec)
    assert controller_options(cls) == (("gain",), False)
    assert build_controller(spec, cls, context(), {"gain": 2.0}).gain == 2.0
    with pytest.raises(ControllerSpecError, match="controller-option: 'speed' is not an option of Mine"):
        check_explicit_options([(spec, cls)], {"speed": 1})


@pytest.mark.parametrize("text, message", [
    ("lqg", "unknown controller 'lqg'"),
    ("nowhere.py:Cls", "no file"),
    ("dobdrive.agent.controllers.paper:Nope", "has no class 'Nope'"),
    ("no_such_package_xyz.mod:Cls", "cannot import 'no_such_package_xyz.mod'"),
    ("my file.txt:Cls", "neither a .py file nor a dotted module path"),
    ("mine.py:1Cls", "must end in :ClassName"),
    ("", "controller: must be"),
])
def test_bad_controller_names_are_one_line(text, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ControllerSpecError, match=message):
        load_controller_class(resolve_controller(text))


def test_a_class_without_the_contract_and_a_raising_import(tmp_path):
    (tmp_path / "half.py").write_text("class Half:\n    def reset(self):\n        pass\n")
    with pytest.raises(ControllerSpecError, match="has no step"):
        load_controller_class(resolve_controller(f"{tmp_path / 'half.py'}:Half"))
    (tmp_path / "broken.py").write_text("raise RuntimeError('my import fails')\n")
    with pytest.raises(ControllerBuildError, match="importing broken.py raised RuntimeError: my import fails") as info:
        load_controller_class(resolve_controller(f"{tmp_path / 'broken.py'}:X"))
    assert "broken.py" in info.value.details
    (tmp_path / "angry.py").write_text("class Angry:\n    def __init__(self, context):\n        raise ValueError('no')\n"
                                       "    def reset(self):\n        pass\n    def step(self, m):\n        return 0.0\n")
    spec = resolve_controller(f"{tmp_path / 'angry.py'}:Angry")
    with pytest.raises(ControllerBuildError, match="controller Angry could not be built: ValueError: no"):
        build_controller(spec, load_controller_class(spec), context(), {})


def test_builtin_option_values_are_checked():
    spec = resolve_controller("pd+dob")
    with pytest.raises(InputError, match="pd_form: unknown form 'forward'"):
        build_controller(spec, load_controller_class(spec), context(), {"pd_form": "forward"})
    with pytest.raises(InputError, match="gain: must be a positive number"):
        spec = resolve_controller("stanley")
        build_controller(spec, load_controller_class(spec), context(), {"gain": -1.0})


@pytest.mark.parametrize("text, expected", [("kp=0.3", ("kp", 0.3)), ("n=3", ("n", 3)), ("on=true", ("on", True)),
                                            ('mode="fast"', ("mode", "fast")), ("mode=fast", ("mode", "fast")),
                                            ("x = 1e-3", ("x", 0.001))])
def test_options_are_toml_scalars(text, expected):
    assert parse_option(text) == expected


@pytest.mark.parametrize("text, message", [("kp", "expected KEY=VALUE"), ("1x=2", "not a valid option name"),
                                           ("v=[1, 2]", "must be a TOML scalar")])
def test_bad_options(text, message):
    with pytest.raises(ControllerSpecError, match=message):
        parse_option(text)


def _tiny_plugin_wheel(folder):
    """A real wheel, built here by hand (no build backend needed): package ``tiny_dobdrive_plugin`` with the
    example PD (``scenarios/examples/my_pd.py``) and one entry point ``tiny-pd`` in ``dobdrive.controllers``."""
    import base64
    import hashlib
    import zipfile
    from pathlib import Path

    source = (Path(__file__).parents[2] / "scenarios" / "examples" / "my_pd.py").read_text()
    dist = "tiny_dobdrive_plugin-0.1.dist-info"
    files = {
        "tiny_dobdrive_plugin/__init__.py": source,
        f"{dist}/METADATA": "Metadata-Version: 2.1\nName: tiny-dobdrive-plugin\nVersion: 0.1\n",
        f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: dobdrive-tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{dist}/entry_points.txt": "[dobdrive.controllers]\ntiny-pd = tiny_dobdrive_plugin:MyPD\n",
    }
    record = []
    for name, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()
        record.append(f"{name},sha256={digest},{len(text.encode())}")
    files[f"{dist}/RECORD"] = "\n".join(record + [f"{dist}/RECORD,,"]) + "\n"
    wheel = Path(folder) / "tiny_dobdrive_plugin-0.1-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as archive:
        for name, text in files.items():
            archive.writestr(name, text)
    return wheel  # pathlib.Path


def test_an_installed_plugin_is_a_controller_by_its_entry_point_name(tmp_path):
    """A package a user installs (pip, into a folder on PYTHONPATH) makes ``--controller tiny-pd`` work: the same
    run as the built-in ``pd`` it copies, and as its class named by ``module:Class``."""
    import json
    import os
    import subprocess
    import sys

    from conftest import run_dobdrive

    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", str(site),
                    str(_tiny_plugin_wheel(tmp_path))], check=True, capture_output=True, text=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))}
    rms = {}
    for name in ("tiny-pd", "tiny_dobdrive_plugin:MyPD", "pd"):
        done = run_dobdrive("run", "--host", "none", "--duration-s", "20", "--controller", name, "--json",
                            "--no-progress", env=env)
        assert done.returncode == 0, done.stderr
        rms[name] = json.loads(done.stdout)["rms_lateral_m"]
    assert rms["tiny-pd"] == rms["tiny_dobdrive_plugin:MyPD"]
    assert rms["tiny-pd"] == pytest.approx(rms["pd"], rel=1e-9)
    wrong = run_dobdrive("run", "--host", "none", "--controller", "tiny-pdx", "--no-progress", env=env)
    assert wrong.returncode == 2 and "Traceback" not in wrong.stderr
    assert wrong.stderr.strip().splitlines()[-1].startswith("dobdrive: error: controller: unknown controller 'tiny-pdx'")
    assert "installed plug-ins: tiny-pd" in wrong.stderr


def test_input_errors_are_value_errors():
    """As python-control's exceptions subclass the built-ins, a user's ``except ValueError`` catches bad input."""
    assert issubclass(InputError, ValueError) and issubclass(ControllerSpecError, ValueError)
    with pytest.raises(ValueError, match="controller: unknown controller"):
        resolve_controller("no-such-controller")
