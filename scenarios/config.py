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

The fields, their ranges, choices and units are declared once, in the schema
(:mod:`dobdrive.scenarios.schema`); the file is read by
:mod:`dobdrive.scenarios.scenario_reading`; this module holds the
:class:`Scenario` and the checks that involve several fields.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

from dobdrive.agent.controllers.registry import resolve_controller
from dobdrive.agent.actuator import ACTUATOR_FIELDS, IDEAL, ActuatorParams, actuator_from_spec
from dobdrive.agent.choices import (BUILTIN_ROADS, HOSTS, LONGITUDINAL_MODELS, NOMINAL_MODELS, PATH_KINDS, PD_FORMS,
                                    PLANTS, START_MODES)
from dobdrive.agent.errors import DobdriveError, ScenarioError, given
from dobdrive.agent.geometry import LANE_TOLERANCE_M
from dobdrive.agent.params import MPS_PER_KMH, VehicleParams, load_params
from dobdrive.agent.road import CrosswindZone, EllipseRoad, FrictionZone, check_zones_on_road
from dobdrive.agent.sensors import IDEAL_SENSORS, SENSOR_FIELDS, SensorParams, sensors_from_spec
from dobdrive.agent.validation import key_values
from dobdrive.scenarios.scenario_reading import (OperatingPoint, available_scenarios, check_options, read_document,
                                                 scenario_kwargs)
from dobdrive.scenarios.schema import MAX_DURATION_S, MAX_SAMPLES, SCENARIO_SCHEMA, ZONE_SCHEMA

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

NESTED_SECTIONS = {"actuator": ACTUATOR_FIELDS, "sensors": SENSOR_FIELDS}  # "actuator.time_constant_s" etc.


def numeric_fields() -> list[str]:
    """The scenario fields a sweep may vary (numbers; the actuator's and the sensors' as ``actuator.KEY``)."""
    nested = [f"{section}.{key}" for section, keys in NESTED_SECTIONS.items() for key in keys]
    return sorted([name for name, field in SCENARIO_SCHEMA.items() if field.kind in ("float", "int")] + nested)


def _whole_samples(name: str, delay_s: float, sample_time_s: float) -> int:
    samples = delay_s / sample_time_s
    rounded = round(samples)
    if abs(samples - rounded) > 1e-9 * max(1.0, samples):
        raise ScenarioError(
            f"{name}: must be a whole number of samples of {sample_time_s:g} s (got {given(delay_s)} s)"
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
        self._check_fields(SCENARIO_SCHEMA)
        self._check_special(("params", "controller", "controller_options", "path_options", "crosswind",
                             "friction_zones", "actuator", "sensors", "cases"))
        self._check_together()

    def _check_fields(self, names) -> None:
        """The schema's fields ``names``, each checked and converted (:mod:`dobdrive.scenarios.schema`)."""
        for name in names:
            object.__setattr__(self, name, SCENARIO_SCHEMA[name].check(getattr(self, name), name, ScenarioError, given))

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
            object.__setattr__(self, "controller_options", check_options(self.controller_options))
        if "path_options" in names:
            object.__setattr__(self, "path_options", check_options(self.path_options, "path.options"))
        if "crosswind" in names:
            object.__setattr__(self, "crosswind", tuple(self.crosswind))
            for index, zone in enumerate(self.crosswind):
                for key in ("force_n", "start_m"):
                    ZONE_SCHEMA[key].check(getattr(zone, key), f"crosswind[{index}].{key}", ScenarioError, given)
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
        """The checks that involve several fields: the timing, then the road and its traffic."""
        self._check_timing()
        self._check_road_and_traffic()

    def _check_timing(self) -> None:
        """The duration in samples, the delays and the actuator's and sensors' periods in whole samples."""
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

    def _check_road_and_traffic(self) -> None:
        """The traffic's speeds and lanes, the ellipse's axes, a SUMO road's files, the zones on the ellipse."""
        if self.traffic_speed_min_kmh > self.traffic_speed_max_kmh:
            raise ScenarioError(f"traffic_speed_min_kmh: must be <= traffic_speed_max_kmh = {self.traffic_speed_max_kmh:g}")
        if not self.ego_lane < self.lanes:
            raise ScenarioError(f"ego_lane: no lane {self.ego_lane} on a {self.lanes}-lane road "
                                f"(allowed: 0..{self.lanes - 1})")
        if self.path_kind == "ellipse" and self.semi_axis_x_m < self.semi_axis_y_m:
            raise ScenarioError("semi_axis_x_m: must be >= semi_axis_y_m (the x axis is the major axis)")
        if self.path_options and self.path_kind in PATH_KINDS:
            raise ScenarioError(f"path.options: only a plug-in road takes options (path.kind = {self.path_kind!r} "
                                "is built in)")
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
        clean, nested = _split_overrides(overrides)
        for section, changes in nested.items():
            clean[section] = _changed_section(section, clean.get(section, getattr(self, section)), changes)
        copy = object.__new__(Scenario)
        copy.__dict__.update(self.__dict__)
        for key, value in clean.items():
            object.__setattr__(copy, key, value)
        copy._check_fields([name for name in clean if name in SCENARIO_SCHEMA])
        copy._check_special([name for name in clean if name not in SCENARIO_SCHEMA])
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


def _split_overrides(overrides: dict) -> tuple[dict, dict[str, dict]]:
    """Overrides as (the scenario's fields, ``{section: {key: value}}`` of the ``actuator.KEY`` / ``sensors.KEY``
    ones), ``None`` values left out; an unknown name is a :class:`ScenarioError`."""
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
        if key not in _FIELD_NAMES:
            raise ScenarioError(f"{key}: unknown scenario field (allowed: {', '.join(sorted(_FIELD_NAMES))})")
        if value is not None:
            clean[key] = value
    return clean, nested


def _changed_section(section: str, base, changes: dict):
    """The actuator or sensors ``base`` (a spec or the parameters) with the fields ``changes`` (numbers) set;
    named ``custom``, or after the preset with a ``+``."""
    parse = actuator_from_spec if section == "actuator" else sensors_from_spec
    try:
        base = parse(base)
        numbers = {k: (int(v) if k == "seed" and float(v) == int(v) else float(v)) for k, v in changes.items()}
        name = "custom" if base.name in ("ideal", "custom") else base.name.rstrip("+") + "+"
        return replace(base, name=name, **numbers)
    except DobdriveError as exc:
        raise ScenarioError(str(exc)) from None
    except (TypeError, ValueError):
        raise ScenarioError(f"{section}: {changes} must be numbers") from None


def scenario_from_dict(data: dict, source: str = "scenario", base_dir: Path | None = None) -> Scenario:
    """Build a :class:`Scenario` from the parsed TOML document.

    ``base_dir`` resolves relative file paths (the scenario file's folder).

    Raises
    ------
    ScenarioError
        Unknown section or key, wrong type, value out of range.
    """
    return Scenario(**scenario_kwargs(data, source, base_dir))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``paper-ellipse``) or a TOML file by path.

    Raises
    ------
    ScenarioError
        Unknown name, unreadable, empty, binary or malformed file, invalid content.
    """
    data, source, base_dir = read_document(name_or_path)
    scenario = scenario_from_dict(data, source=source, base_dir=base_dir)
    return replace(scenario, source=source)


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
