"""Scenario definitions: TOML files read with :mod:`tomllib`, validated field by field.

A scenario file has the sections ``[path]``, ``[vehicle]``, ``[controller]``,
``[simulation]``, optional ``[[crosswind]]`` zones and optional ``[[cases]]``
(operating points, e.g. the four corners of Table II).  Unknown keys and values
out of range raise :class:`ScenarioError` with a one-line message naming the
field and the allowed range.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path

from agent.controllers import PD_FORMS
from agent.delay import DELAY_PROFILES
from agent.params import PARAM_SETS
from agent.path import CrosswindZone

CONTROLLERS = ("pd", "pd+dob", "pd+cdob", "pd+pdob")
NOMINAL_MODELS = ("published", "params", "scheduled")
PATH_KINDS = ("ellipse", "straight")
START_MODES = ("rest", "steady-state")
HOSTS = ("none", "sumo")
PLANTS = ("auto", "linear", "nonlinear")


class ScenarioError(ValueError):
    """Invalid scenario content or override; the message is one line naming the field."""


@dataclass(frozen=True)
class Case:
    """One operating point of a scenario (a row of Table II)."""

    name: str
    speed_kmh: float
    mass_kg: float


# field -> (section, kind, low, high, low_open, unit/choices)
# kind: "float", "str", "choice"
_SCHEMA: dict[str, tuple] = {
    "path_kind": ("path", "choice", PATH_KINDS),
    "semi_axis_x_m": ("path", "float", 1.0, 1e5, False, "m"),
    "semi_axis_y_m": ("path", "float", 1.0, 1e5, False, "m"),
    "straight_length_m": ("path", "float", 1.0, 1e6, False, "m"),
    "params": ("vehicle", "choice", tuple(sorted(PARAM_SETS))),
    "speed_kmh": ("vehicle", "float", 0.0, 300.0, True, "km/h"),
    "mass_kg": ("vehicle", "float", 0.0, 1e5, True, "kg"),
    "friction": ("vehicle", "float", 0.0, 2.0, True, ""),
    "wind_arm_m": ("vehicle", "float", -10.0, 10.0, False, "m"),
    "controller": ("controller", "choice", CONTROLLERS),
    "pd_form": ("controller", "choice", PD_FORMS),
    "kp": ("controller", "float", -1e3, 1e3, False, "rad/m"),
    "kd": ("controller", "float", -1e3, 1e3, False, ""),
    "nominal_model": ("controller", "choice", NOMINAL_MODELS),
    "actuator_delay_s": ("controller", "float", 0.0, 10.0, False, "s"),
    "sensor_delay_s": ("controller", "float", 0.0, 10.0, False, "s"),
    "delay_profile": ("controller", "choice", DELAY_PROFILES),
    "actuator_delay_max_s": ("controller", "float", 0.0, 10.0, False, "s"),
    "delay_period_s": ("controller", "float", 0.0, 3600.0, True, "s"),
    "delay_seed": ("controller", "float", 0.0, 2.0**31, False, ""),
    "pdob_kp": ("controller", "float", 0.0, 10.0, False, "rad/m"),
    "pdob_kd": ("controller", "float", 0.0, 10.0, False, "rad s/m"),
    "dither_rad": ("controller", "float", 0.0, 0.01, False, "rad"),
    "pdob_q_bandwidth_rps": ("controller", "float", 0.0, 100.0, True, "rad/s"),
    "pdob_learn_rate": ("controller", "float", 0.0, 10.0, False, "1/s"),
    "identification_max_s": ("controller", "float", 0.0, 5.0, True, "s"),
    "sample_time_s": ("simulation", "float", 0.0, 1.0, True, "s"),
    "duration_s": ("simulation", "float", 0.0, 36_000.0, True, "s"),
    "divergence_limit_m": ("simulation", "float", 0.0, 1e3, True, "m"),
    "start": ("simulation", "choice", START_MODES),
    "host": ("simulation", "choice", HOSTS),
    "plant": ("simulation", "choice", PLANTS),
    "traffic_vehicles": ("traffic", "float", 0.0, 500.0, False, "vehicles"),
    "traffic_speed_min_kmh": ("traffic", "float", 0.0, 200.0, True, "km/h"),
    "traffic_speed_max_kmh": ("traffic", "float", 0.0, 200.0, True, "km/h"),
    "traffic_seed": ("traffic", "float", 0.0, 2.0**31, False, ""),
    "sublane_resolution_m": ("traffic", "float", 0.0, 10.0, False, "m"),
    "lanes": ("traffic", "float", 1.0, 6.0, False, "lanes"),
    "ego_lane": ("traffic", "float", 0.0, 5.0, False, ""),
}
# TOML key inside its section -> field name, where they differ
_TOML_ALIASES = {("path", "kind"): "path_kind", ("path", "length_m"): "straight_length_m"}
_FIELD_TO_TOML = {v: k[1] for k, v in _TOML_ALIASES.items()}


def _check_float(name: str, value, low: float, high: float, low_open: bool, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{name}: must be a number (got {value!r})")
    value = float(value)
    lo_ok = value > low if low_open else value >= low
    unit_txt = f" {unit}" if unit else ""
    if not (math.isfinite(value) and lo_ok and value <= high):
        bracket = "(" if low_open else "["
        raise ScenarioError(f"{name}: must be in {bracket}{low:g}, {high:g}]{unit_txt} (got {value:g})")
    return value


def _check_field(name: str, value):
    spec = _SCHEMA[name]
    if spec[1] == "choice":
        if value not in spec[2]:
            raise ScenarioError(f"{name}: unknown value {value!r} (allowed: {', '.join(spec[2])})")
        return value
    return _check_float(name, value, *spec[2:])


def _whole_samples(name: str, delay_s: float, sample_time_s: float) -> int:
    samples = delay_s / sample_time_s
    rounded = round(samples)
    if abs(samples - rounded) > 1e-9 * max(1.0, samples):
        raise ScenarioError(
            f"{name}: must be a whole number of samples of {sample_time_s:g} s (got {delay_s:g} s)"
        )
    return int(rounded)


@dataclass(frozen=True)
class Scenario:
    """A fully resolved scenario: one case plus optional extra operating points.

    Build with :func:`load_scenario` or directly; change with :meth:`with_overrides`.
    Every field is validated on construction.
    """

    name: str = "custom"
    description: str = ""
    path_kind: str = "ellipse"
    semi_axis_x_m: float = 500.0  # ellipse semi-axis along x [m]
    semi_axis_y_m: float = 300.0  # ellipse semi-axis along y [m]
    straight_length_m: float = 10_000.0  # straight road length [m]
    params: str = "eq21"  # parameter set name
    speed_kmh: float = 60.0  # V [km/h]
    mass_kg: float = 2000.0  # virtual mass m~ [kg]
    friction: float = 1.0  # mu [-]
    wind_arm_m: float = 0.3  # l_wind [m] (not printed in the paper; NOTES.md s. 6)
    controller: str = "pd+dob"
    pd_form: str = "backward"
    kp: float = 0.2  # [rad/m]
    kd: float = 0.07  # [rad/m] (backward) or [rad s/m] (backward-ts)
    nominal_model: str = "published"  # observer nominal model: eq. 23; "params": derived at the set's nominal point; "scheduled": derived at the measured speed
    actuator_delay_s: float = 0.0  # CAN delay command -> steering [s]
    sensor_delay_s: float = 0.0  # CAN delay measurement -> controller [s]
    delay_profile: str = "constant"  # actuator delay over time: constant, random, triangle
    actuator_delay_max_s: float = 0.0  # upper bound of a varying actuator delay [s]
    delay_period_s: float = 5.0  # hold time (random) or period (triangle) of a varying delay [s]
    delay_seed: float = 0  # seed of the random delay profile
    pdob_kp: float = 0.004  # pd+pdob: slow PD proportional gain at 60 km/h [rad/m]
    pdob_kd: float = 0.012  # pd+pdob: slow PD derivative gain at 60 km/h [rad s/m]
    dither_rad: float = 3e-3  # pd+pdob: identification dither amplitude [rad]
    pdob_q_bandwidth_rps: float = 4.0  # pd+pdob: DOB Q-filter bandwidth [rad/s]
    pdob_learn_rate: float = 0.05  # pd+pdob: road-gain learning rate [1/s]
    identification_max_s: float = 1.5  # pd+pdob: longest round-trip delay it looks for [s]
    sample_time_s: float = 0.01  # Ts [s]
    duration_s: float = 60.0  # [s]
    divergence_limit_m: float = 10.0  # |y| beyond this ends the run as unstable [m]
    start: str = "rest"  # "rest" (zero state) or "steady-state" cornering
    host: str = "none"  # "none": the loop without SUMO; "sumo": SUMO hosts the ego
    plant: str = "auto"  # "linear" path-frame, "nonlinear" global; auto: linear without SUMO, nonlinear with
    traffic_vehicles: float = 0  # background vehicles on the loop (SUMO host)
    traffic_speed_min_kmh: float = 60.0  # slowest background vehicle [km/h]
    traffic_speed_max_kmh: float = 100.0  # fastest background vehicle [km/h]
    traffic_seed: float = 7  # seed of the background traffic
    sublane_resolution_m: float = 0.0  # > 0 turns SUMO's sublane model on [m]
    lanes: float = 2  # lanes of the SUMO road
    ego_lane: float = 0  # the ego's lane (0 = rightmost); its centre line is the ellipse
    crosswind: tuple[CrosswindZone, ...] = ()
    cases: tuple[Case, ...] = ()

    def __post_init__(self) -> None:
        for name in _SCHEMA:
            object.__setattr__(self, name, _check_field(name, getattr(self, name)))
        _whole_samples("actuator_delay_s", self.actuator_delay_s, self.sample_time_s)
        _whole_samples("sensor_delay_s", self.sensor_delay_s, self.sample_time_s)
        if self.delay_profile != "constant":
            _whole_samples("actuator_delay_max_s", self.actuator_delay_max_s, self.sample_time_s)
            if not self.actuator_delay_max_s >= self.actuator_delay_s:
                raise ScenarioError(
                    f"actuator_delay_max_s: must be >= actuator_delay_s = {self.actuator_delay_s:g} s "
                    f"for a varying delay (got {self.actuator_delay_max_s:g})"
                )
        for name in ("delay_seed", "traffic_vehicles", "traffic_seed", "lanes", "ego_lane"):
            if getattr(self, name) != int(getattr(self, name)):
                raise ScenarioError(f"{name}: must be a whole number (got {getattr(self, name):g})")
        if self.traffic_speed_min_kmh > self.traffic_speed_max_kmh:
            raise ScenarioError(f"traffic_speed_min_kmh: must be <= traffic_speed_max_kmh = {self.traffic_speed_max_kmh:g}")
        if self.path_kind == "ellipse" and self.semi_axis_x_m < self.semi_axis_y_m:
            raise ScenarioError("semi_axis_x_m: must be >= semi_axis_y_m (the x axis is the major axis)")
        object.__setattr__(self, "crosswind", tuple(self.crosswind))
        for index, zone in enumerate(self.crosswind):
            _check_float(f"crosswind[{index}].force_n", zone.force_n, -1e5, 1e5, False, "N")
            _check_float(f"crosswind[{index}].start_m", zone.start_m, 0.0, 1e6, False, "m")
        object.__setattr__(self, "cases", tuple(self.cases))

    # -- derived quantities -------------------------------------------------
    @property
    def speed_mps(self) -> float:
        """V [m/s]."""
        return self.speed_kmh / 3.6

    @property
    def steps(self) -> int:
        """Number of samples in a run."""
        return int(round(self.duration_s / self.sample_time_s))

    @property
    def actuator_delay_steps(self) -> int:
        """Actuator delay N [samples]."""
        return _whole_samples("actuator_delay_s", self.actuator_delay_s, self.sample_time_s)

    @property
    def sensor_delay_steps(self) -> int:
        """Sensor delay [samples]."""
        return _whole_samples("sensor_delay_s", self.sensor_delay_s, self.sample_time_s)

    def with_overrides(self, **overrides) -> "Scenario":
        """A copy with some fields replaced (validated).  ``None`` values are ignored."""
        known = {f.name for f in fields(self)}
        clean = {}
        for key, value in overrides.items():
            if key not in known:
                raise ScenarioError(f"{key}: unknown scenario field (allowed: {', '.join(sorted(known))})")
            if value is not None:
                clean[key] = value
        return replace(self, **clean)

    def case_scenarios(self) -> list["Scenario"]:
        """One scenario per operating point in ``cases`` (or ``[self]`` if there are none)."""
        if not self.cases:
            return [self]
        return [self.with_overrides(speed_kmh=c.speed_kmh, mass_kg=c.mass_kg, cases=()) for c in self.cases]


_SECTIONS = ("path", "vehicle", "controller", "simulation", "traffic")


def scenario_from_dict(data: dict, source: str = "scenario") -> Scenario:
    """Build a :class:`Scenario` from the parsed TOML document.

    Raises
    ------
    ScenarioError
        Unknown section or key, wrong type, value out of range.
    """
    kwargs: dict = {}
    for key, value in data.items():
        if key in ("name", "description"):
            if not isinstance(value, str):
                raise ScenarioError(f"{key}: must be a string")
            kwargs[key] = value
        elif key in _SECTIONS:
            if not isinstance(value, dict):
                raise ScenarioError(f"{key}: must be a table [{key}]")
            for sub_key, sub_value in value.items():
                field_name = _TOML_ALIASES.get((key, sub_key), sub_key)
                if field_name not in _SCHEMA or _SCHEMA[field_name][0] != key:
                    allowed = sorted(_FIELD_TO_TOML.get(f, f) for f, s in _SCHEMA.items() if s[0] == key)
                    raise ScenarioError(f"{key}.{sub_key}: unknown key (allowed: {', '.join(allowed)})")
                kwargs[field_name] = sub_value
        elif key == "crosswind":
            kwargs["crosswind"] = tuple(_zone_from_dict(i, z) for i, z in enumerate(_array_of_tables(key, value)))
        elif key == "cases":
            kwargs["cases"] = tuple(_case_from_dict(i, c) for i, c in enumerate(_array_of_tables(key, value)))
        else:
            allowed = ", ".join(("name", "description", *_SECTIONS, "crosswind", "cases"))
            raise ScenarioError(f"{key}: unknown key in {source} (allowed: {allowed})")
    return Scenario(**kwargs)


def _array_of_tables(key: str, value) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ScenarioError(f"{key}: must be an array of tables [[{key}]]")
    return value


def _zone_from_dict(index: int, zone: dict) -> CrosswindZone:
    allowed = {"start_m", "end_m", "force_n", "name"}
    for key in zone:
        if key not in allowed:
            raise ScenarioError(f"crosswind[{index}].{key}: unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in ("start_m", "end_m", "force_n"):
        if key not in zone:
            raise ScenarioError(f"crosswind[{index}].{key}: missing")
    start = _check_float(f"crosswind[{index}].start_m", zone["start_m"], 0.0, 1e6, False, "m")
    end = _check_float(f"crosswind[{index}].end_m", zone["end_m"], 0.0, 1e6, False, "m")
    force = _check_float(f"crosswind[{index}].force_n", zone["force_n"], -1e5, 1e5, False, "N")
    if not end > start:
        raise ScenarioError(f"crosswind[{index}].end_m: must be > start_m = {start:g} m (got {end:g})")
    return CrosswindZone(start, end, force, str(zone.get("name", f"zone{index}")))


def _case_from_dict(index: int, case: dict) -> Case:
    allowed = {"name", "speed_kmh", "mass_kg"}
    for key in case:
        if key not in allowed:
            raise ScenarioError(f"cases[{index}].{key}: unknown key (allowed: {', '.join(sorted(allowed))})")
    speed = _check_field("speed_kmh", case.get("speed_kmh", 60.0))
    mass = _check_field("mass_kg", case.get("mass_kg", 2000.0))
    return Case(str(case.get("name", f"case{index}")), speed, mass)


def _builtin_dir():
    return resources.files("scenarios") / "data"


def available_scenarios() -> list[str]:
    """Names of the scenario files shipped with dobdrive."""
    return sorted(p.name[: -len(".toml")] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``paper-ellipse``) or a TOML file by path.

    Raises
    ------
    ScenarioError
        Unknown name, unreadable or malformed file, invalid content.
    """
    text_source = str(name_or_path)
    path = Path(text_source)
    if text_source.endswith(".toml") or path.exists():
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(f"scenario: cannot read {text_source}: {exc.strerror}") from None
    else:
        candidate = _builtin_dir() / f"{text_source}.toml"
        if not candidate.is_file():
            raise ScenarioError(
                f"scenario: unknown scenario {text_source!r} (allowed: {', '.join(available_scenarios())}, or a .toml path)"
            )
        text = candidate.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario: malformed TOML in {text_source}: {exc}") from None
    return scenario_from_dict(data, source=text_source)
