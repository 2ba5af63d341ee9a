"""One door for every controller: the built-ins and yours are named, loaded and built the same way.

A controller is named by

- a built-in name (``pd``, ``pd+dob``, ``pd+cdob``, ``pd+pdob``, ``pd+smith``,
  ``stanley``, ``lqr``, ``lqr+predictor``, ``lqr+actuator``), which is only a short name for a dotted path below;
- the name of an installed plug-in: an entry point in the group ``dobdrive.controllers``
  (``[project.entry-points."dobdrive.controllers"]`` in the plug-in's ``pyproject.toml``,
  ``its-name = "package.module:ClassName"``); a built-in name wins over a plug-in of the same name;
- ``package.module:ClassName`` (importable from ``sys.path``); or
- ``path/to/file.py:ClassName`` (a file, loaded by path; a relative path is
  taken from the current folder).

Options are keyword arguments of the class's ``__init__(context, **options)``;
:func:`parse_option` reads ``KEY=VALUE`` with VALUE a TOML scalar.  A built-in
also takes some scenario fields as options (``scenario_fields``, e.g. the
paper PD's ``kp``, ``kd``, ``pd_form``), so ``--kp 0.3`` reaches it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import inspect
import pkgutil
import sys
import tomllib
import traceback
from dataclasses import dataclass
from pathlib import Path

from dobdrive.agent.errors import ControllerBuildError, ControllerSpecError, DobdriveError

__all__ = [
    "Builtin",
    "BUILTINS",
    "controller_names",
    "ENTRY_POINT_GROUP",
    "plugin_controllers",
    "ControllerSpec",
    "resolve_controller",
    "load_controller_class",
    "controller_options",
    "select_options",
    "parse_option",
    "check_explicit_options",
    "build_controller",
]

_PAPER_PD_FIELDS = (("kp", "kp"), ("kd", "kd"), ("pd_form", "pd_form"))
_OBSERVER_FIELDS = _PAPER_PD_FIELDS + (("nominal_model", "nominal_model"), ("discretization", "discretization"))


@dataclass(frozen=True)
class Builtin:
    """A shipped controller: where its class lives and which scenario fields it takes as options."""

    target: str  # "package.module:ClassName"
    scenario_fields: tuple[tuple[str, str], ...] = ()  # (scenario field, option name)
    summary: str = ""


BUILTINS: dict[str, Builtin] = {
    "pd": Builtin("dobdrive.agent.controllers.paper:PD", _PAPER_PD_FIELDS, "the paper's digital PD (Section V)"),
    "pd+dob": Builtin("dobdrive.agent.controllers.paper:PDDOB", _OBSERVER_FIELDS, "PD with the disturbance observer (eq. 11, Fig. 4)"),
    "pd+cdob": Builtin("dobdrive.agent.controllers.paper:PDCDOB", _OBSERVER_FIELDS,
                       "PD with the communication disturbance observer as published (Fig. 7)"),
    "pd+pdob": Builtin("dobdrive.agent.controllers.pdob:PreviewDOB", (
        ("pdob_kp", "kp"), ("pdob_kd", "kd"), ("dither_rad", "dither_rad"),
        ("pdob_q_bandwidth_rps", "q_bandwidth_rps"), ("pdob_learn_rate", "learn_rate"),
        ("identification_max_s", "identification_max_s")), "dobdrive's delay-identifying preview DOB"),
    "pd+smith": Builtin("dobdrive.agent.controllers.smith:SmithPredictorPD", _PAPER_PD_FIELDS,
                        "the paper's PD on a Smith predictor (told or identified delay)"),
    "stanley": Builtin("dobdrive.agent.controllers.baselines:Stanley", (), "Stanley (Hoffmann et al. 2007)"),
    "lqr": Builtin("dobdrive.agent.controllers.baselines:LQR", (), "discrete LQR with curvature feed-forward"),
    "lqr+predictor": Builtin("dobdrive.agent.controllers.predictor:DelayPredictorLQR", (),
                             "LQR on a delay predictor; delay and mass identified by banks of hypotheses"),
    "lqr+actuator": Builtin("dobdrive.agent.controllers.actuated:ActuatorLQR", (),
                            "LQ preview control with the steering actuator in the model; delay, lag and mass "
                            "identified"),
}


ENTRY_POINT_GROUP = "dobdrive.controllers"


def plugin_controllers() -> dict[str, str]:
    """Installed plug-in controllers: entry-point name -> ``"package.module:ClassName"``.

    Read from the installed distributions' metadata each time (no import of the plug-ins); a plug-in
    named like a built-in is left out (the built-in wins).
    """
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name not in BUILTINS}


def controller_names() -> list[str]:
    """The built-in names, in registry order."""
    return list(BUILTINS)


@dataclass(frozen=True)
class ControllerSpec:
    """A resolved controller name."""

    text: str  # as given
    label: str  # how tables and recordings name it: the built-in name, or the class name
    target: str  # "module:Class" or "/abs/path/file.py:Class"
    builtin: bool
    scenario_fields: tuple[tuple[str, str], ...] = ()


_ALLOWED = ("a built-in (" + ", ".join(BUILTINS) + "), an installed plug-in's name, package.module:ClassName or "
            "path/to/file.py:ClassName")


def resolve_controller(text) -> ControllerSpec:
    """Resolve a controller name (no import yet); :class:`ControllerSpecError` if it has no valid form."""
    if not isinstance(text, str) or not text.strip():
        raise ControllerSpecError(f"controller: must be {_ALLOWED} (got {text!r})")
    text = text.strip()
    if text in BUILTINS:
        entry = BUILTINS[text]
        return ControllerSpec(text, text, entry.target, True, entry.scenario_fields)
    if ":" not in text:
        plugins = plugin_controllers()
        if text in plugins:
            return ControllerSpec(text, text, plugins[text], False)
        installed = f"; installed plug-ins: {', '.join(sorted(plugins))}" if plugins else ""
        raise ControllerSpecError(f"controller: unknown controller {text!r} (allowed: {_ALLOWED}{installed})")
    where, _, class_name = text.rpartition(":")
    if not class_name.isidentifier() or not where:
        raise ControllerSpecError(f"controller: {text!r} must end in :ClassName (allowed: {_ALLOWED})")
    if where.endswith(".py"):
        path = Path(where).expanduser().resolve()
        target = f"{path}:{class_name}"
    else:
        if not all(part.isidentifier() for part in where.split(".")):
            raise ControllerSpecError(f"controller: {where!r} is neither a .py file nor a dotted module path")
        target = text
    return ControllerSpec(text, class_name, target, False)


_FILE_MODULES: dict[str, object] = {}


def _import_file(path: Path):
    key = str(path)
    if key in _FILE_MODULES:
        return _FILE_MODULES[key]
    if not path.is_file():
        raise ControllerSpecError(f"controller: no file {str(path)!r}")
    name = f"dobdrive_user_{path.stem}_{hashlib.sha256(key.encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ControllerSpecError(f"controller: cannot load {str(path)!r} as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # a sys.exit() in the user's module is its failure, not dobdrive's end
        del sys.modules[name]
        raise ControllerBuildError(f"controller: importing {path.name} raised {type(exc).__name__}: {exc}",
                                   traceback.format_exc()) from None
    _FILE_MODULES[key] = module
    return module


def load_controller_class(spec: ControllerSpec) -> type:
    """Import the class a spec names; :class:`ControllerSpecError` (one line) if it cannot be found."""
    module_part, _, class_name = spec.target.rpartition(":")
    if module_part.endswith(".py"):
        module = _import_file(Path(module_part))
    else:
        try:
            module = importlib.import_module(module_part)  # its own errors apart from a missing class
        except ModuleNotFoundError as exc:
            raise ControllerSpecError(f"controller: cannot import {module_part!r} ({exc})") from None
        except (Exception, SystemExit) as exc:
            raise ControllerBuildError(f"controller: importing {module_part} raised {type(exc).__name__}: {exc}",
                                       traceback.format_exc()) from None
    try:
        cls = getattr(module, class_name) if module_part.endswith(".py") else pkgutil.resolve_name(spec.target)
    except AttributeError:
        cls = None
    if cls is None or not inspect.isclass(cls):
        raise ControllerSpecError(f"controller: {module_part} has no class {class_name!r}")
    for method in ("reset", "step"):
        if not callable(getattr(cls, method, None)):
            raise ControllerSpecError(f"controller: {class_name} has no {method}() method (the contract: "
                                      "__init__(context, **options), reset(), step(m) -> float)")
    return cls


@functools.lru_cache(maxsize=128)
def controller_options(cls: type) -> tuple[list[str], bool]:
    """(named keyword options of ``cls.__init__`` after the context, whether it takes ``**options``)."""
    try:
        signature = inspect.signature(cls.__init__)
    except (TypeError, ValueError):
        return [], True
    params = list(signature.parameters.values())[2:]  # self, context
    named = tuple(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))
    return named, any(p.kind is p.VAR_KEYWORD for p in params)


def select_options(spec: ControllerSpec, cls: type, scenario_values: dict, options: dict) -> dict:
    """The keyword options one controller gets: its scenario fields, then the explicit ``options`` it accepts."""
    named, takes_any = controller_options(cls)
    chosen = {option: scenario_values[field] for field, option in spec.scenario_fields
              if field in scenario_values and option in named}
    for key, value in options.items():
        if takes_any or key in named:
            chosen[key] = value
    return chosen


def check_explicit_options(specs_and_classes, options: dict) -> None:
    """Every explicit option must be accepted by at least one of the run's controllers."""
    for key in options:
        accepted = False
        for _, cls in specs_and_classes:
            named, takes_any = controller_options(cls)
            accepted = accepted or takes_any or key in named
        if not accepted:
            offered = sorted({name for _, cls in specs_and_classes for name in controller_options(cls)[0]})
            labels = ", ".join(spec.label for spec, _ in specs_and_classes)
            raise ControllerSpecError(f"controller-option: {key!r} is not an option of {labels} "
                                      f"(their options: {', '.join(offered) or 'none'})")


def parse_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> (key, value); VALUE is read as a TOML scalar (``0.3``, ``true``, ``"fast"``; a bare word is a string)."""
    if "=" not in text:
        raise ControllerSpecError(f"controller-option: expected KEY=VALUE (got {text!r})")
    key, _, raw = text.partition("=")
    key = key.strip()
    if not key.isidentifier():
        raise ControllerSpecError(f"controller-option: {key!r} is not a valid option name")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw
    if isinstance(value, (list, dict)):
        raise ControllerSpecError(f"controller-option: {key} must be a TOML scalar (got {raw!r})")
    return key, value


def build_controller(spec: ControllerSpec, cls: type, context, options: dict):
    """Instantiate ``cls(context, **options)``.

    A built-in's bad option value raises its own one-line :class:`DobdriveError`;
    anything a user class raises becomes a :class:`ControllerBuildError` with the traceback.
    """
    try:
        return cls(context, **options)
    except DobdriveError:
        raise
    except TypeError as exc:
        if spec.builtin:
            raise ControllerSpecError(f"controller {spec.label}: {exc}") from None
        raise ControllerBuildError(f"controller {spec.label} could not be built: TypeError: {exc}",
                                   traceback.format_exc()) from None
    except (Exception, SystemExit) as exc:
        if spec.builtin:
            raise
        raise ControllerBuildError(f"controller {spec.label} could not be built: {type(exc).__name__}: {exc}",
                                   traceback.format_exc()) from None
