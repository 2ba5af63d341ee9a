"""Reading a scenario file: the TOML document's sections, zones and cases as a scenario's fields.

:func:`read_document` finds and parses a file (a shipped name or a path);
:func:`scenario_kwargs` turns the parsed document into the keyword arguments of
:class:`dobdrive.scenarios.config.Scenario` (which checks every field with the
schema, :mod:`dobdrive.scenarios.schema`): the keys of each section come from
the schema, ``[[crosswind]]``, ``[[friction_zone]]`` and ``[[cases]]`` are read
into their objects here, relative paths are taken from the file's folder.
Every fault is one :class:`~dobdrive.agent.errors.ScenarioError` line naming the
key (``cases[2].speed_kmh: must be in [1, 300] km/h (got 400)``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from dobdrive.agent.actuator import actuator_from_spec
from dobdrive.agent.choices import PATH_KINDS
from dobdrive.agent.errors import DobdriveError, ScenarioError, given
from dobdrive.agent.params import PARAM_SETS, load_params
from dobdrive.agent.road import CrosswindZone, FrictionZone
from dobdrive.agent.sensors import sensors_from_spec
from dobdrive.scenarios.schema import SCENARIO_SCHEMA, SECTIONS, ZONE_SCHEMA, check_field

__all__ = ["OperatingPoint", "scenario_kwargs", "check_options", "read_document", "available_scenarios"]

# TOML key inside its section -> field name, where they differ (``[path] kind`` is ``path_kind``)
_TOML_ALIASES = {(field.section, field.key): field.name for field in SCENARIO_SCHEMA.values() if field.key}
_FIELD_TO_TOML = {name: key[1] for key, name in _TOML_ALIASES.items()}


@dataclass(frozen=True)
class OperatingPoint:
    """One operating point of a scenario (a row of Table II): its name, speed and mass (a ``[[cases]]`` entry)."""

    name: str
    speed_kmh: float
    mass_kg: float


def check_options(value, label: str = "controller.options") -> tuple[tuple[str, object], ...]:
    """``[controller.options]`` (a table, or KEY, VALUE pairs) as sorted pairs of a name and a scalar."""
    if isinstance(value, dict):
        items = list(value.items())
    elif isinstance(value, (list, tuple)):
        items = [tuple(item) for item in value]
    else:
        raise ScenarioError(f"{label}: must be a table of KEY = VALUE")
    out = []
    for key, option in items:
        if not isinstance(key, str) or not key.isidentifier():
            raise ScenarioError(f"{label}: {key!r} is not a valid option name")
        if isinstance(option, (dict, list)):
            raise ScenarioError(f"{label}.{key}: must be a scalar (number, string or boolean)")
        out.append((key, option))
    return tuple(sorted(out))


# -- the document's top-level keys ---------------------------------------------------------------------------

def scenario_kwargs(data: dict, source: str = "scenario", base_dir: Path | None = None) -> dict:
    """The keyword arguments of a scenario from the parsed TOML document (the fields as written, checked when
    the scenario is made; the zones and cases read and checked here).

    ``base_dir`` resolves relative file paths (the scenario file's folder).

    Raises
    ------
    ScenarioError
        Unknown section or key, wrong type, a zone or case out of range, no ``[path]``.
    """
    kwargs: dict = {}
    for key, value in data.items():
        read = _TOP_LEVEL.get(key)
        if read is None:
            raise ScenarioError(f"{key}: unknown key in {source} (allowed: {', '.join(_TOP_LEVEL)})")
        kwargs.update(read(key, value, base_dir))
    if "path" not in data:
        raise ScenarioError(f"scenario: {source} has no [path] section (every scenario names its road: "
                            f"[path] kind = {' | '.join(repr(k) for k in PATH_KINDS)})")
    return kwargs


def _text(key: str, value, base_dir: Path | None) -> dict:
    if not isinstance(value, str):
        raise ScenarioError(f"{key}: must be a string")
    return {key: value}


def _section(section: str, value, base_dir: Path | None) -> dict:
    """One of the schema's tables (``[vehicle]``): its keys as fields, the special keys read by their readers."""
    if not isinstance(value, dict):
        raise ScenarioError(f"{section}: must be a table [{section}]")
    out = {}
    for key, item in value.items():
        if (section, key) in _SPECIAL_KEYS:
            name, read = _SPECIAL_KEYS[section, key]
            out[name] = read(item, base_dir)
            continue
        name = _TOML_ALIASES.get((section, key), key)
        if name not in SCENARIO_SCHEMA or SCENARIO_SCHEMA[name].section != section:
            raise ScenarioError(f"{section}.{key}: unknown key (allowed: {', '.join(_section_keys(section))})")
        out[name] = _resolve_paths(name, item, base_dir)
    return out


def _section_keys(section: str) -> list[str]:
    keys = [_FIELD_TO_TOML.get(name, name) for name, field in SCENARIO_SCHEMA.items() if field.section == section]
    return sorted(keys + [key for table, key in _SPECIAL_KEYS if table == section])


def _nested(section: str, value, base_dir: Path | None) -> dict:
    """[actuator] / [sensors]: ``preset`` (a name or a .toml file) and/or the fields."""
    if not isinstance(value, dict):
        raise ScenarioError(f"{section}: must be a table [{section}]")
    data = dict(value)
    preset = data.pop("preset", None)
    parse = actuator_from_spec if section == "actuator" else sensors_from_spec
    try:
        if preset is not None:
            if not isinstance(preset, str):
                raise ScenarioError(f"{section}.preset: must be a preset name or a .toml file")
            if preset.endswith(".toml") and base_dir is not None and not Path(preset).is_absolute():
                preset = str(base_dir / preset)
            return {section: parse([preset, *(f"{k}={v}" for k, v in data.items())])}
        return {section: parse(data)}
    except DobdriveError as exc:
        raise ScenarioError(str(exc)) from None


def _crosswind(key: str, value, base_dir: Path | None) -> dict:
    return {"crosswind": tuple(_zone_from_dict(i, zone) for i, zone in enumerate(_array_of_tables(key, value)))}


def _friction_zones(key: str, value, base_dir: Path | None) -> dict:
    return {"friction_zones": tuple(_friction_zone_from_dict(i, zone)
                                    for i, zone in enumerate(_array_of_tables(key, value)))}


def _cases(key: str, value, base_dir: Path | None) -> dict:
    return {"cases": tuple(_case_from_dict(i, case) for i, case in enumerate(_array_of_tables(key, value)))}


# -- the values that are files or tables -----------------------------------------------------------------------

def _resolve_paths(field_name: str, value, base_dir: Path | None):
    if base_dir is None:
        return value
    kind = SCENARIO_SCHEMA[field_name].kind
    if kind == "path" and isinstance(value, str) and value and not Path(value).is_absolute():
        return str(base_dir / value)
    if kind == "paths":
        values = [value] if isinstance(value, str) else value
        if isinstance(values, list):
            return [str(base_dir / v) if isinstance(v, str) and not Path(v).is_absolute() else v for v in values]
    return value


def _params_value(value, base_dir: Path | None):
    if isinstance(value, dict):
        return load_params(value)
    if isinstance(value, str) and value not in PARAM_SETS and base_dir is not None and not Path(value).is_absolute():
        return str(base_dir / value)
    return value


def _controller_value(value, base_dir: Path | None):
    if isinstance(value, str) and base_dir is not None:
        where, sep, cls = value.rpartition(":")
        if sep and where.endswith(".py") and not Path(where).is_absolute():
            return f"{base_dir / where}:{cls}"
    return value


def _options_value(value, base_dir: Path | None):
    return check_options(value)


def _path_options_value(value, base_dir: Path | None):
    return check_options(value, "path.options")


# (section, key) -> (the scenario's field, its reader): the keys of a section that are no schema field
_SPECIAL_KEYS = {("vehicle", "params"): ("params", _params_value),
                 ("controller", "controller"): ("controller", _controller_value),
                 ("controller", "options"): ("controller_options", _options_value),
                 ("path", "options"): ("path_options", _path_options_value)}
# the document's top-level keys, in the order the messages list them
_TOP_LEVEL = {"name": _text, "description": _text, **{section: _section for section in SECTIONS},
              "actuator": _nested, "sensors": _nested, "crosswind": _crosswind, "friction_zone": _friction_zones,
              "cases": _cases}


# -- zones and cases -----------------------------------------------------------------------------------------

def _array_of_tables(key: str, value) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ScenarioError(f"{key}: must be an array of tables [[{key}]]")
    return value


def _zone_value(kind: str, index: int, zone: dict, key: str) -> float:
    return ZONE_SCHEMA[key].check(zone[key], f"{kind}[{index}].{key}", ScenarioError, given)


def _zone_span(kind: str, index: int, zone: dict, value_key: str) -> tuple[float, float]:
    """A zone table's keys checked (start_m, end_m, the value's key, name), and its span [m]."""
    allowed = {"start_m", "end_m", value_key, "name"}
    for key in zone:
        if key not in allowed:
            raise ScenarioError(f"{kind}[{index}].{key}: unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in ("start_m", "end_m", value_key):
        if key not in zone:
            raise ScenarioError(f"{kind}[{index}].{key}: missing")
    start = _zone_value(kind, index, zone, "start_m")
    end = _zone_value(kind, index, zone, "end_m")
    if not end > start:
        raise ScenarioError(f"{kind}[{index}].end_m: must be > start_m = {start:g} m (got {given(end)})")
    return start, end


def _zone_from_dict(index: int, zone: dict) -> CrosswindZone:
    start, end = _zone_span("crosswind", index, zone, "force_n")
    force = _zone_value("crosswind", index, zone, "force_n")
    return CrosswindZone(start, end, force, str(zone.get("name", f"zone{index}")))


def _friction_zone_from_dict(index: int, zone: dict) -> FrictionZone:
    start, end = _zone_span("friction_zone", index, zone, "friction")
    mu = _zone_value("friction_zone", index, zone, "friction")
    return FrictionZone(start, end, mu, str(zone.get("name", f"friction{index}")))


def _case_from_dict(index: int, case: dict) -> OperatingPoint:
    allowed = {"name", "speed_kmh", "mass_kg"}
    for key in case:
        if key not in allowed:
            raise ScenarioError(f"cases[{index}].{key}: unknown key (allowed: {', '.join(sorted(allowed))})")
    prefix = f"cases[{index}]."
    speed = check_field("speed_kmh", case.get("speed_kmh", 60.0), prefix + "speed_kmh")
    mass = check_field("mass_kg", case.get("mass_kg", 2000.0), prefix + "mass_kg")
    name = case.get("name", f"case{index}")
    if not isinstance(name, str):
        raise ScenarioError(f"{prefix}name: must be a string")
    return OperatingPoint(name, speed, mass)


# -- the file ------------------------------------------------------------------------------------------------

def _builtin_dir():
    return resources.files("dobdrive.scenarios") / "data"


def available_scenarios() -> list[str]:
    """Names of the scenario files shipped with dobdrive."""
    return sorted(p.name[: -len(".toml")] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def read_document(name_or_path: str | Path) -> tuple[dict, str, Path | None]:
    """A shipped scenario's (``paper-ellipse``) or a TOML file's parsed document, its source as given, and the
    folder its relative paths are taken from (None for a shipped one).

    Raises
    ------
    ScenarioError
        Unknown name, unreadable, empty, binary or malformed file.
    """
    text_source = str(name_or_path)
    path = Path(text_source)
    base_dir = None
    if text_source.endswith(".toml") or path.exists():
        if path.is_dir():
            raise ScenarioError(f"scenario: {text_source} is a folder, not a scenario file")
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise ScenarioError(f"scenario: cannot read {text_source}: {exc.strerror}") from None
        base_dir = path.resolve().parent
    else:
        candidate = _builtin_dir() / f"{text_source}.toml"
        if not candidate.is_file():
            raise ScenarioError(
                f"scenario: unknown scenario {text_source!r} (allowed: {', '.join(available_scenarios())}, or a .toml path)"
            )
        raw = candidate.read_bytes()
    return _parsed(raw, text_source), text_source, base_dir


def _parsed(raw: bytes, text_source: str) -> dict:
    """A scenario file's bytes as its TOML document."""
    if not raw.strip():
        raise ScenarioError(f"scenario: {text_source} is empty (a scenario needs at least [path] kind = ...)")
    try:
        text = raw.decode("utf-8")
        if "\x00" in text:
            raise UnicodeDecodeError("utf-8", raw, 0, 1, "NUL byte")
    except UnicodeDecodeError:
        raise ScenarioError(f"scenario: {text_source} is not a text file (a scenario is UTF-8 TOML)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario: malformed TOML in {text_source}: {exc}") from None
