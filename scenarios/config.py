"""Scenario definitions: TOML files read with :mod:`tomllib`, validated field by field.

A scenario file has the sections ``[path]``, ``[vehicle]`` (with an optional
inline ``[vehicle.params]`` car), ``[controller]`` (with optional
``[controller.options]``), ``[simulation]``, ``[traffic]``, optional
``[actuator]`` (the steering actuator: ``preset`` and/or its fields, see
:mod:`dobdrive.agent.actuator`), ``[sensors]`` (:mod:`dobdrive.agent.sensors`), ``[[crosswind]]``
and ``[[friction_zone]]`` zones and optional ``[[cases]]`` (operating points,
e.g. the four corners of Table II).  Unknown keys and values out of range raise
:class:`dobdrive.agent.errors.ScenarioError` with a one-line message naming the field
and the allowed range.  Relative paths in a file (``params``, ``net_file``,
``route_file``, ``route_files``) are taken from the file's folder.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path

from dobdrive.agent.controllers.registry import resolve_controller
from dobdrive.agent.actuator import ACTUATOR_FIELDS, IDEAL, ActuatorParams, actuator_from_spec
from dobdrive.agent.choices import (BUILTIN_ROADS, DELAY_PROFILES, DISCRETIZATIONS, HOSTS, LONGITUDINAL_MODELS,
                                    NOMINAL_MODELS, PATH_KINDS, PD_FORMS, PLANTS, START_MODES)
from dobdrive.agent.discretize import SAMPLE_TIME_RANGE_S
from dobdrive.agent.errors import DobdriveError, ScenarioError, given
from dobdrive.agent.geometry import LANE_TOLERANCE_M, MAX_LANE_TOLERANCE_M
from dobdrive.agent.params import MIN_FRICTION, MIN_MASS_KG, MIN_SPEED_KMH, MPS_PER_KMH, PARAM_SETS, VehicleParams, load_params
from dobdrive.agent.road import CrosswindZone, EllipseRoad, FrictionZone, check_zones_on_road
from dobdrive.agent.sensors import IDEAL_SENSORS, SENSOR_FIELDS, SensorParams, sensors_from_spec
from dobdrive.agent.validation import in_range, key_values, number

__all__ = [
    "NOMINAL_MODELS",
    "PD_FORMS",
    "PATH_KINDS",
    "BUILTIN_ROADS",
    "START_MODES",
    "HOSTS",
    "PLANTS",
    "LONGITUDINAL_MODELS",
    "MAX_SAMPLES",
    "MAX_DURATION_S",
    "OperatingPoint",
    "Scenario",
    "scenario_from_dict",
    "available_scenarios",
    "load_scenario",
    "numeric_fields",
]

MAX_DURATION_S = 604_800.0  # longest run: a week (memory is bounded: the trace keeps a tail, the summary is online)
MAX_SAMPLES = 60_480_000  # ... and at most a week's samples at 10 ms (a run's time grows with its samples)


@dataclass(frozen=True)
class OperatingPoint:
    """One operating point of a scenario (a row of Table II): its name, speed and mass (a ``[[cases]]`` entry)."""

    name: str
    speed_kmh: float
    mass_kg: float


# field -> (section, kind, ...): "float" (low, high, low_open, unit), "int" (low, high), "choice" (choices),
# "str", "path" (a file), "edges" (a list of edge ids or one route id), "paths" (a list of files)
_SCHEMA: dict[str, tuple] = {
    "path_kind": ("path", "road"),  # PATH_KINDS or an installed plug-in (dobdrive.agent.road_plugins)
    "semi_axis_x_m": ("path", "float", 1.0, 1e5, False, "m"),
    "semi_axis_y_m": ("path", "float", 1.0, 1e5, False, "m"),
    "straight_length_m": ("path", "float", 1.0, 1e6, False, "m"),
    "net_file": ("path", "path"),
    "route": ("path", "edges"),
    "route_file": ("path", "path"),
    "route_lane": ("path", "int", 0, 31),
    "start_m": ("path", "float", 0.0, 1e7, False, "m"),
    "lane_tolerance_m": ("path", "float", 0.0, MAX_LANE_TOLERANCE_M, False, "m"),
    "speed_kmh": ("vehicle", "float", MIN_SPEED_KMH, 300.0, False, "km/h"),
    "mass_kg": ("vehicle", "float", MIN_MASS_KG, 1e5, False, "kg"),
    "friction": ("vehicle", "float", MIN_FRICTION, 2.0, False, ""),
    "wind_arm_m": ("vehicle", "float", -10.0, 10.0, False, "m"),
    "pd_form": ("controller", "choice", PD_FORMS),
    "kp": ("controller", "float", -1e3, 1e3, False, "rad/m"),
    "kd": ("controller", "float", -1e3, 1e3, False, ""),
    "nominal_model": ("controller", "choice", NOMINAL_MODELS),
    "discretization": ("controller", "choice", DISCRETIZATIONS),
    "actuator_delay_s": ("controller", "float", 0.0, 10.0, False, "s"),
    "sensor_delay_s": ("controller", "float", 0.0, 10.0, False, "s"),
    "delay_profile": ("controller", "choice", DELAY_PROFILES),
    "actuator_delay_max_s": ("controller", "float", 0.0, 10.0, False, "s"),
    "delay_period_s": ("controller", "float", 0.0, 3600.0, True, "s"),
    "delay_seed": ("controller", "int", 0, 2**31),
    "pdob_kp": ("controller", "float", 0.0, 10.0, False, "rad/m"),
    "pdob_kd": ("controller", "float", 0.0, 10.0, False, "rad s/m"),
    "dither_rad": ("controller", "float", 0.0, 0.01, False, "rad"),
    "pdob_q_bandwidth_rps": ("controller", "float", 0.0, 100.0, True, "rad/s"),
    "pdob_learn_rate": ("controller", "float", 0.0, 10.0, False, "1/s"),
    "identification_max_s": ("controller", "float", 0.0, 5.0, True, "s"),
    "sample_time_s": ("simulation", "float", SAMPLE_TIME_RANGE_S[0], SAMPLE_TIME_RANGE_S[1], False, "s"),
    "duration_s": ("simulation", "float", 0.0, MAX_DURATION_S, True, "s"),
    "divergence_limit_m": ("simulation", "float", 0.0, 1e3, True, "m"),
    "start": ("simulation", "choice", START_MODES),
    "start_offset_m": ("simulation", "float", -5.0, 5.0, False, "m"),
    "host": ("simulation", "choice", HOSTS),
    "plant": ("simulation", "plant"),  # PLANTS or an installed plug-in (dobdrive.agent.plant_plugins)
    "longitudinal": ("simulation", "choice", LONGITUDINAL_MODELS),
    "traffic_vehicles": ("traffic", "int", 0, 500),
    "traffic_speed_min_kmh": ("traffic", "float", 0.0, 200.0, True, "km/h"),
    "traffic_speed_max_kmh": ("traffic", "float", 0.0, 200.0, True, "km/h"),
    "traffic_seed": ("traffic", "int", 0, 2**31),
    "sublane_resolution_m": ("traffic", "float", 0.0, 10.0, False, "m"),
    "lanes": ("traffic", "int", 1, 6),
    "ego_lane": ("traffic", "int", 0, 5),
    "route_files": ("traffic", "paths"),
    "random_trips_period_s": ("traffic", "float", 0.0, 3600.0, False, "s"),
}
# TOML key inside its section -> field name, where they differ
_TOML_ALIASES = {("path", "kind"): "path_kind", ("path", "length_m"): "straight_length_m",
                 ("path", "lane"): "route_lane"}
_FIELD_TO_TOML = {v: k[1] for k, v in _TOML_ALIASES.items()}
_PATH_FIELDS = ("net_file", "route_file")
_OPTION_TABLES = {("controller", "options"): "controller_options", ("path", "options"): "path_options"}


NESTED_SECTIONS = {"actuator": ACTUATOR_FIELDS, "sensors": SENSOR_FIELDS}  # "actuator.time_constant_s" etc.


def numeric_fields() -> list[str]:
    """The scenario fields a sweep may vary (numbers; the actuator's and the sensors' as ``actuator.KEY``)."""
    nested = [f"{section}.{key}" for section, keys in NESTED_SECTIONS.items() for key in keys]
    return sorted([name for name, spec in _SCHEMA.items() if spec[1] in ("float", "int")] + nested)


def _check_float(name: str, value, low: float, high: float, low_open: bool, unit: str) -> float:
    return in_range(name, number(name, value, ScenarioError), low, high, low_open=low_open, unit=unit, error=ScenarioError, show=given)


def _check_field(name: str, value, prefix: str = ""):
    spec = _SCHEMA[name]
    label = prefix + name
    kind = spec[1]
    if kind == "choice":
        if value not in spec[2]:
            raise ScenarioError(f"{label}: unknown value {value!r} (allowed: {', '.join(spec[2])})")
        return value
    if kind in _NAMED_KINDS:  # a built-in or an installed plug-in's name
        return _check_name(kind, label, value)
    if kind == "float":
        return _check_float(label, value, *spec[2:])
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value != int(value):
            raise ScenarioError(f"{label}: must be a whole number (got {value!r})")
        if not spec[2] <= value <= spec[3]:
            raise ScenarioError(f"{label}: must be in [{spec[2]}, {spec[3]}] (got {given(value)})")
        return int(value)
    if kind == "path":
        if value is None or value == "":
            return ""
        if not isinstance(value, (str, Path)):
            raise ScenarioError(f"{label}: must be a file path (got {value!r})")
        return str(value)
    if kind == "paths":
        if isinstance(value, (str, Path)):
            value = [value]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, (str, Path)) for v in value):
            raise ScenarioError(f"{label}: must be a list of file paths")
        return tuple(str(v) for v in value)
    if kind == "edges":
        if isinstance(value, str):
            parts = [p for p in value.replace(",", " ").split() if p]
            return tuple(parts)
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
            raise ScenarioError(f"{label}: must be a route id or a list of edge ids")
        return tuple(value)
    return value


def _plant_names() -> tuple[str, ...]:
    from dobdrive.agent.plant_plugins import plant_names

    return plant_names()


def _road_names() -> tuple[str, ...]:
    from dobdrive.agent.road_plugins import road_names

    return road_names()


# schema kind -> (the built-in names, every name including the installed plug-ins')
_NAMED_KINDS = {"plant": (PLANTS, _plant_names), "road": (PATH_KINDS, _road_names)}


def _check_name(kind: str, label: str, value) -> str:
    """A built-in plant or path kind, or an installed plug-in's name (the entry points are read only for another
    name)."""
    builtins, every_name = _NAMED_KINDS[kind]
    if value in builtins:
        return value
    names = every_name()
    if not isinstance(value, str) or value not in names:
        raise ScenarioError(f"{label}: unknown value {value!r} (allowed: {', '.join(names)})")
    return value


def _check_path_options(kind: str, options) -> None:
    """``[path.options]`` are a plug-in road's keyword arguments: refused with a built-in path kind."""
    if options and kind in PATH_KINDS:
        raise ScenarioError(f"path.options: only a plug-in road takes options (path.kind = {kind!r} is built in)")


def _whole_samples(name: str, delay_s: float, sample_time_s: float) -> int:
    samples = delay_s / sample_time_s
    rounded = round(samples)
    if abs(samples - rounded) > 1e-9 * max(1.0, samples):
        raise ScenarioError(
            f"{name}: must be a whole number of samples of {sample_time_s:g} s (got {given(delay_s)} s)"
        )
    return int(rounded)


def _check_options(value, label: str = "controller.options") -> tuple[tuple[str, object], ...]:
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


@dataclass(frozen=True)
class Scenario:
    """A fully resolved scenario: one case plus optional extra operating points.

    Build with :func:`load_scenario` or directly; change with :meth:`with_overrides`.
    Every field is validated on construction.
    """

    name: str = "custom"
    description: str = ""
    source: str = ""  # where it was loaded from (a shipped name or a file path); empty when built in Python
    path_kind: str = "ellipse"
    semi_axis_x_m: float = 500.0  # ellipse semi-axis along x [m]
    semi_axis_y_m: float = 300.0  # ellipse semi-axis along y [m]
    straight_length_m: float = 10_000.0  # straight road length [m]
    net_file: str = ""  # kind = "sumo": the .net.xml
    route: tuple[str, ...] = ()  # kind = "sumo": edge ids in driving order, or one route id
    route_file: str = ""  # kind = "sumo": the .rou.xml that defines a route id (default: the route files)
    route_lane: int = 0  # kind = "sumo": the ego's start lane (its index on the first edge; SUMO's connections the rest)
    start_m: float = 0.0  # kind = "sumo": where the run starts, along the route [m]
    lane_tolerance_m: float = LANE_TOLERANCE_M  # kind = "sumo": how far the road may leave SUMO's lane polyline [m]
    path_options: tuple[tuple[str, object], ...] = ()  # [path.options]: a plug-in road's keyword arguments
    params: VehicleParams | str = "eq21"  # a shipped name, a TOML parameter file, or a VehicleParams
    speed_kmh: float = 60.0  # V [km/h]
    mass_kg: float = 2000.0  # virtual mass m~ [kg]
    friction: float = 1.0  # mu [-]
    wind_arm_m: float = 0.3  # l_wind [m] (not printed in the paper; docs/paper-notes.md s. 6)
    controller: str = "pd+dob"  # a built-in name, package.module:Class or path/file.py:Class
    controller_options: tuple[tuple[str, object], ...] = ()  # [controller.options]
    pd_form: str = "backward"
    kp: float = 0.2  # [rad/m]
    kd: float = 0.07  # [rad/m] (backward) or [rad s/m] (backward-ts)
    nominal_model: str = "published"  # observer nominal model: eq. 23; "params": derived at the set's nominal point; "scheduled": derived at the measured speed; "with-actuator" (pd+dob): behind a nominal actuator
    discretization: str = "zoh"  # the observers' filters: zoh (the paper's), tustin, backward, al-alaoui
    actuator_delay_s: float = 0.0  # CAN delay command -> steering [s]
    sensor_delay_s: float = 0.0  # CAN delay measurement -> controller [s]
    delay_profile: str = "constant"  # actuator delay over time: constant, random, triangle
    actuator_delay_max_s: float = 0.0  # upper bound of a varying actuator delay [s]
    delay_period_s: float = 5.0  # hold time (random) or period (triangle) of a varying delay [s]
    delay_seed: int = 0  # seed of the random delay profile
    pdob_kp: float = 0.004  # pd+pdob: slow PD proportional gain at 60 km/h [rad/m]
    pdob_kd: float = 0.012  # pd+pdob: slow PD derivative gain at 60 km/h [rad s/m]
    dither_rad: float = 3e-3  # pd+pdob: identification dither amplitude [rad]
    pdob_q_bandwidth_rps: float = 4.0  # pd+pdob: DOB Q-filter bandwidth [rad/s]
    pdob_learn_rate: float = 0.05  # pd+pdob: road-gain learning rate [1/s]
    identification_max_s: float = 1.5  # pd+pdob: longest round-trip delay it looks for [s]
    sample_time_s: float = 0.01  # Ts [s], in [1e-4, 0.1]
    duration_s: float = 60.0  # [s]
    divergence_limit_m: float = 10.0  # |y| beyond this ends the run as unstable [m]
    start: str = "rest"  # "rest" (zero state) or "steady-state" cornering
    start_offset_m: float = 0.0  # a lateral step at t = 0: the car starts this far left of where `start` puts it [m]
    host: str = "none"  # "none": the loop without SUMO; "sumo": SUMO hosts the ego
    plant: str = "auto"  # "linear" path-frame, "nonlinear" global, "commonroad-std" (Pacejka tyres), a plug-in's name; auto: linear without SUMO, nonlinear with
    longitudinal: str = "sumo"  # SUMO host in traffic: SUMO's car-following for the ego's vType, or "idm" (ours)
    traffic_vehicles: int = 0  # background vehicles on the built-in roads (SUMO host)
    traffic_speed_min_kmh: float = 60.0  # slowest background vehicle [km/h]
    traffic_speed_max_kmh: float = 100.0  # fastest background vehicle [km/h]
    traffic_seed: int = 7  # seed of the background traffic (and of randomTrips)
    sublane_resolution_m: float = 0.0  # > 0 turns SUMO's sublane model on [m]
    lanes: int = 2  # lanes of the built-in SUMO road
    ego_lane: int = 0  # the ego's lane on the built-in road (0 = rightmost); its centre line is the path
    route_files: tuple[str, ...] = ()  # kind = "sumo": your own traffic (.rou.xml)
    random_trips_period_s: float = 0.0  # kind = "sumo": > 0 generates traffic with randomTrips.py, one trip every this [s]
    crosswind: tuple[CrosswindZone, ...] = ()
    friction_zones: tuple[FrictionZone, ...] = ()  # [[friction_zone]]: arc-length ranges of another mu (wet, icy)
    actuator: ActuatorParams | str = IDEAL  # [actuator]: the steering actuator (a preset name, or its fields)
    sensors: SensorParams | str = IDEAL_SENSORS  # [sensors]: what the controller measures
    cases: tuple[OperatingPoint, ...] = ()

    def __post_init__(self) -> None:
        self._check_fields(_SCHEMA)
        self._check_special(("params", "controller", "controller_options", "path_options", "crosswind",
                             "friction_zones", "actuator", "sensors", "cases"))
        self._check_together()

    def _check_fields(self, names) -> None:
        for name in names:
            object.__setattr__(self, name, _check_field(name, getattr(self, name)))

    def _check_special(self, names) -> None:
        """The fields that are not in the schema table (a parameter set, the controller, tuples)."""
        if "params" in names:
            try:
                object.__setattr__(self, "params", load_params(self.params))
            except DobdriveError as exc:
                raise ScenarioError(str(exc)) from None
        if "controller" in names:
            resolve_controller(self.controller)
        if "controller_options" in names:
            object.__setattr__(self, "controller_options", _check_options(self.controller_options))
        if "path_options" in names:
            object.__setattr__(self, "path_options", _check_options(self.path_options, "path.options"))
        if "crosswind" in names:
            object.__setattr__(self, "crosswind", tuple(self.crosswind))
            for index, zone in enumerate(self.crosswind):
                _check_float(f"crosswind[{index}].force_n", zone.force_n, -1e5, 1e5, False, "N")
                _check_float(f"crosswind[{index}].start_m", zone.start_m, 0.0, 1e7, False, "m")
        if "friction_zones" in names:
            object.__setattr__(self, "friction_zones", tuple(self.friction_zones))
        for name, parse in (("actuator", actuator_from_spec), ("sensors", sensors_from_spec)):
            if name in names:
                try:
                    object.__setattr__(self, name, parse(getattr(self, name)))
                except DobdriveError as exc:
                    raise ScenarioError(str(exc)) from None
        if "cases" in names:
            object.__setattr__(self, "cases", tuple(self.cases))

    def _check_together(self) -> None:
        """The checks that involve several fields."""
        if self.duration_s < self.sample_time_s:
            raise ScenarioError(f"duration_s: must be at least one sample (>= sample_time_s = {self.sample_time_s:g} s; "
                                f"got {given(self.duration_s)} s)")
        if self.steps > MAX_SAMPLES:
            raise ScenarioError(f"duration_s: at most {MAX_SAMPLES:,} samples, i.e. {MAX_SAMPLES * self.sample_time_s:g} s "
                                f"at sample_time_s = {self.sample_time_s:g} s (got {given(self.duration_s)} s)")
        _whole_samples("actuator_delay_s", self.actuator_delay_s, self.sample_time_s)
        _whole_samples("sensor_delay_s", self.sensor_delay_s, self.sample_time_s)
        if self.delay_profile != "constant":
            _whole_samples("actuator_delay_max_s", self.actuator_delay_max_s, self.sample_time_s)
            if not self.actuator_delay_max_s >= self.actuator_delay_s:
                raise ScenarioError(
                    f"actuator_delay_max_s: must be >= actuator_delay_s = {self.actuator_delay_s:g} s "
                    f"for a varying delay (got {given(self.actuator_delay_max_s)})"
                )
        try:
            self.actuator.dead_time_steps(self.sample_time_s)
            self.sensors.update_period_steps(self.sample_time_s)
        except DobdriveError as exc:
            raise ScenarioError(str(exc)) from None
        if self.traffic_speed_min_kmh > self.traffic_speed_max_kmh:
            raise ScenarioError(f"traffic_speed_min_kmh: must be <= traffic_speed_max_kmh = {self.traffic_speed_max_kmh:g}")
        if not self.ego_lane < self.lanes:
            raise ScenarioError(f"ego_lane: no lane {self.ego_lane} on a {self.lanes}-lane road "
                                f"(allowed: 0..{self.lanes - 1})")
        if self.path_kind == "ellipse" and self.semi_axis_x_m < self.semi_axis_y_m:
            raise ScenarioError("semi_axis_x_m: must be >= semi_axis_y_m (the x axis is the major axis)")
        _check_path_options(self.path_kind, self.path_options)
        if self.path_kind == "sumo":
            if not self.net_file:
                raise ScenarioError("net_file: path.kind = 'sumo' needs net_file (a .net.xml)")
            if not self.route:
                raise ScenarioError("route: path.kind = 'sumo' needs route (edge ids, or a route id)")
        if self.path_kind == "ellipse" and self.crosswind:  # the other roads are checked when they are built
            try:
                check_zones_on_road(self.crosswind, EllipseRoad(self.semi_axis_x_m, self.semi_axis_y_m))
            except DobdriveError as exc:
                raise ScenarioError(str(exc)) from None

    # -- derived quantities -------------------------------------------------
    @property
    def speed_mps(self) -> float:
        """V [m/s]."""
        return self.speed_kmh * MPS_PER_KMH

    @property
    def steps(self) -> int:
        """Number of samples in a run."""
        return int(round(self.duration_s / self.sample_time_s))

    @property
    def params_name(self) -> str:
        """The parameter set's name."""
        return self.params.name

    @property
    def actuator_delay_steps(self) -> int:
        """Actuator delay N [samples]."""
        return _whole_samples("actuator_delay_s", self.actuator_delay_s, self.sample_time_s)

    @property
    def sensor_delay_steps(self) -> int:
        """Sensor delay [samples]."""
        return _whole_samples("sensor_delay_s", self.sensor_delay_s, self.sample_time_s)

    def with_overrides(self, **overrides) -> "Scenario":
        """A copy with some fields replaced.  ``None`` values are ignored.

        The changed fields are checked one by one and then everything that
        involves several fields (the unchanged ones were checked when this
        scenario was made), so a sweep of 10,000 cases validates fast.
        """
        known = _FIELD_NAMES
        clean = {}
        nested: dict[str, dict] = {}
        for key, value in overrides.items():
            section, dot, inner = key.partition(".")
            if dot and section in NESTED_SECTIONS:
                if inner not in NESTED_SECTIONS[section]:
                    raise ScenarioError(f"{key}: unknown {section} field (allowed: "
                                        f"{', '.join(NESTED_SECTIONS[section])})")
                if value is not None:
                    nested.setdefault(section, {})[inner] = value
                continue
            if key not in known:
                raise ScenarioError(f"{key}: unknown scenario field (allowed: {', '.join(sorted(known))})")
            if value is not None:
                clean[key] = value
        for section, changes in nested.items():
            base = clean.get(section, getattr(self, section))
            parse = actuator_from_spec if section == "actuator" else sensors_from_spec
            try:
                base = parse(base)
                numbers = {k: (int(v) if k == "seed" and float(v) == int(v) else float(v)) for k, v in changes.items()}
                name = "custom" if base.name in ("ideal", "custom") else base.name.rstrip("+") + "+"
                clean[section] = replace(base, name=name, **numbers)
            except DobdriveError as exc:
                raise ScenarioError(str(exc)) from None
            except (TypeError, ValueError):
                raise ScenarioError(f"{section}: {changes} must be numbers") from None
        copy = object.__new__(Scenario)
        copy.__dict__.update(self.__dict__)
        for key, value in clean.items():
            object.__setattr__(copy, key, value)
        copy._check_fields([name for name in clean if name in _SCHEMA])
        copy._check_special([name for name in clean if name not in _SCHEMA])
        copy._check_together()
        return copy

    def case_scenarios(self) -> list["Scenario"]:
        """One scenario per operating point in ``cases`` (or ``[self]`` if there are none)."""
        if not self.cases:
            return [self]
        return [self.with_overrides(speed_kmh=c.speed_kmh, mass_kg=c.mass_kg, cases=()) for c in self.cases]

    def case_names(self) -> list[str]:
        """The names of the operating points (the scenario's name when it has none)."""
        return [c.name for c in self.cases] or [self.name]


_FIELD_NAMES = frozenset(f.name for f in fields(Scenario))
_SECTIONS = ("path", "vehicle", "controller", "simulation", "traffic")


def scenario_from_dict(data: dict, source: str = "scenario", base_dir: Path | None = None) -> Scenario:
    """Build a :class:`Scenario` from the parsed TOML document.

    ``base_dir`` resolves relative file paths (the scenario file's folder).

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
                if (key, sub_key) == ("vehicle", "params"):
                    kwargs["params"] = _params_value(sub_value, base_dir)
                    continue
                if (key, sub_key) == ("controller", "controller"):
                    kwargs["controller"] = _controller_value(sub_value, base_dir)
                    continue
                if (key, sub_key) in _OPTION_TABLES:  # [controller.options], [path.options]
                    kwargs[_OPTION_TABLES[key, sub_key]] = _check_options(sub_value, f"{key}.options")
                    continue
                field_name = _TOML_ALIASES.get((key, sub_key), sub_key)
                if field_name not in _SCHEMA or _SCHEMA[field_name][0] != key:
                    allowed = sorted(_FIELD_TO_TOML.get(f, f) for f, s in _SCHEMA.items() if s[0] == key)
                    allowed += {"vehicle": ["params"], "controller": ["controller", "options"],
                                "path": ["options"]}.get(key, [])
                    raise ScenarioError(f"{key}.{sub_key}: unknown key (allowed: {', '.join(sorted(allowed))})")
                kwargs[field_name] = _resolve_paths(field_name, sub_value, base_dir)
        elif key == "crosswind":
            kwargs["crosswind"] = tuple(_zone_from_dict(i, z) for i, z in enumerate(_array_of_tables(key, value)))
        elif key == "friction_zone":
            kwargs["friction_zones"] = tuple(_friction_zone_from_dict(i, z)
                                             for i, z in enumerate(_array_of_tables(key, value)))
        elif key in NESTED_SECTIONS:
            kwargs[key] = _nested_from_dict(key, value, base_dir)
        elif key == "cases":
            kwargs["cases"] = tuple(_case_from_dict(i, c) for i, c in enumerate(_array_of_tables(key, value)))
        else:
            allowed = ", ".join(("name", "description", *_SECTIONS, "actuator", "sensors", "crosswind", "friction_zone",
                                 "cases"))
            raise ScenarioError(f"{key}: unknown key in {source} (allowed: {allowed})")
    if "path" not in data:
        raise ScenarioError(f"scenario: {source} has no [path] section (every scenario names its road: "
                            f"[path] kind = {' | '.join(repr(k) for k in PATH_KINDS)})")
    return Scenario(**kwargs)


def _resolve_paths(field_name: str, value, base_dir: Path | None):
    if base_dir is None:
        return value
    if field_name in _PATH_FIELDS and isinstance(value, str) and value and not Path(value).is_absolute():
        return str(base_dir / value)
    if field_name == "route_files":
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


def _array_of_tables(key: str, value) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ScenarioError(f"{key}: must be an array of tables [[{key}]]")
    return value


def _zone_span(kind: str, index: int, zone: dict, value_key: str) -> tuple[float, float]:
    """A zone table's keys checked (start_m, end_m, the value's key, name), and its span [m]."""
    allowed = {"start_m", "end_m", value_key, "name"}
    for key in zone:
        if key not in allowed:
            raise ScenarioError(f"{kind}[{index}].{key}: unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in ("start_m", "end_m", value_key):
        if key not in zone:
            raise ScenarioError(f"{kind}[{index}].{key}: missing")
    start = _check_float(f"{kind}[{index}].start_m", zone["start_m"], 0.0, 1e7, False, "m")
    end = _check_float(f"{kind}[{index}].end_m", zone["end_m"], 0.0, 1e7, False, "m")
    if not end > start:
        raise ScenarioError(f"{kind}[{index}].end_m: must be > start_m = {start:g} m (got {given(end)})")
    return start, end


def _zone_from_dict(index: int, zone: dict) -> CrosswindZone:
    start, end = _zone_span("crosswind", index, zone, "force_n")
    force = _check_float(f"crosswind[{index}].force_n", zone["force_n"], -1e5, 1e5, False, "N")
    return CrosswindZone(start, end, force, str(zone.get("name", f"zone{index}")))


def _friction_zone_from_dict(index: int, zone: dict) -> FrictionZone:
    start, end = _zone_span("friction_zone", index, zone, "friction")
    mu = _check_float(f"friction_zone[{index}].friction", zone["friction"], MIN_FRICTION, 2.0, False, "")
    return FrictionZone(start, end, mu, str(zone.get("name", f"friction{index}")))


def _nested_from_dict(section: str, value, base_dir: Path | None):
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
            return parse([preset, *(f"{k}={v}" for k, v in data.items())])
        return parse(data)
    except DobdriveError as exc:
        raise ScenarioError(str(exc)) from None


def _case_from_dict(index: int, case: dict) -> OperatingPoint:
    allowed = {"name", "speed_kmh", "mass_kg"}
    for key in case:
        if key not in allowed:
            raise ScenarioError(f"cases[{index}].{key}: unknown key (allowed: {', '.join(sorted(allowed))})")
    prefix = f"cases[{index}]."
    speed = _check_field("speed_kmh", case.get("speed_kmh", 60.0), prefix)
    mass = _check_field("mass_kg", case.get("mass_kg", 2000.0), prefix)
    name = case.get("name", f"case{index}")
    if not isinstance(name, str):
        raise ScenarioError(f"{prefix}name: must be a string")
    return OperatingPoint(name, speed, mass)


def _builtin_dir():
    return resources.files("dobdrive.scenarios") / "data"


def available_scenarios() -> list[str]:
    """Names of the scenario files shipped with dobdrive."""
    return sorted(p.name[: -len(".toml")] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``paper-ellipse``) or a TOML file by path.

    Raises
    ------
    ScenarioError
        Unknown name, unreadable, empty, binary or malformed file, invalid content.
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
    if not raw.strip():
        raise ScenarioError(f"scenario: {text_source} is empty (a scenario needs at least [path] kind = ...)")
    try:
        text = raw.decode("utf-8")
        if "\x00" in text:
            raise UnicodeDecodeError("utf-8", raw, 0, 1, "NUL byte")
    except UnicodeDecodeError:
        raise ScenarioError(f"scenario: {text_source} is not a text file (a scenario is UTF-8 TOML)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario: malformed TOML in {text_source}: {exc}") from None
    scenario = scenario_from_dict(data, source=text_source, base_dir=base_dir)
    return replace(scenario, source=text_source)


def nested_overrides(section: str, words) -> dict:
    """``--actuator``/``--sensors`` words as scenario overrides: a preset or .toml file (then KEY=VALUE words on top)
    replaces the section; KEY=VALUE words alone change the scenario's own (``actuator.KEY`` fields)."""
    words = list(words)
    if "=" not in words[0]:
        return {section: words}
    return {f"{section}.{key}": value for key, value in key_values(section, words, ScenarioError)}


def route_overrides(args) -> dict:
    """The scenario fields of ``--net/--route/--route-file/--lane/--start-m`` (empty without --net)."""
    if getattr(args, "net", None) or getattr(args, "route", None):
        if not (args.net and args.route):
            raise ScenarioError("net: give --net FILE.net.xml and --route together")
        return {"path_kind": "sumo", "net_file": args.net, "route": args.route, "route_file": args.route_file or "",
                "route_lane": args.lane or 0, "start_m": args.start_m or 0.0, "crosswind": (), "cases": (),
                "name": Path(args.net).name.removesuffix(".net.xml")}
    for flag in ("route_file", "lane", "start_m"):
        if getattr(args, flag, None) is not None:
            raise ScenarioError(f"{flag}: only with --net and --route")
    return {}
