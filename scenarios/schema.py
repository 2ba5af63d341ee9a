"""The scenario schema: every field of a scenario file, declared once (kind, range or choices, unit, help).

A table of :class:`~dobdrive.agent.validation.Field`: the scenario
(:class:`dobdrive.scenarios.config.Scenario`) checks its fields with it, the
scenario reader takes the sections and keys of a file from it, a sweep varies
its numbers, and the command line's flags (:mod:`dobdrive.scenarios.cli.options`)
take their type, choices and help from it, so a bad value is the same line
wherever it is given: ``speed_kmh: must be in [1, 300] km/h (got 400)``
(``cases[2].speed_kmh: ...`` in a ``[[cases]]`` table), exit status 2.

A light module (no numpy): ``dobdrive --help`` builds its parser from it.
"""

from __future__ import annotations

from dataclasses import replace

from dobdrive.agent.choices import (BUILT_PLANTS, DELAY_PROFILES, DISCRETIZATIONS, HOSTS, LONGITUDINAL_MODELS,
                                    NOMINAL_MODELS, PATH_KINDS, PD_FORMS, PLANTS, START_MODES)
from dobdrive.agent.errors import ScenarioError, given
from dobdrive.agent.limits import MAX_LANE_TOLERANCE_M, SAMPLE_TIME_RANGE_S
from dobdrive.agent.params import MIN_FRICTION, MIN_MASS_KG, MIN_SPEED_KMH
from dobdrive.agent.validation import Field

__all__ = ["MAX_DURATION_S", "MAX_SAMPLES", "SCENARIO_SCHEMA", "ZONE_SCHEMA", "SECTIONS", "scenario_field",
           "check_field", "field_from_text"]

MAX_DURATION_S = 604_800.0  # longest run: a week (memory is bounded: the trace keeps a tail, the summary is online)
MAX_SAMPLES = 60_480_000  # ... and at most a week's samples at 10 ms (a run's time grows with its samples)
SECTIONS = ("path", "vehicle", "controller", "simulation", "traffic")  # the tables of the schema's fields


def _plant_names() -> tuple[str, ...]:
    """The built-in plants and the installed plug-ins' (read only for a name that is not built in)."""
    from dobdrive.agent.plant_plugins import plant_names

    return plant_names()


def _road_names() -> tuple[str, ...]:
    """The built-in path kinds and the installed road plug-ins' (read only for a name that is not built in)."""
    from dobdrive.agent.road_plugins import road_names

    return road_names()


def _in(section: str, *fields: Field) -> tuple[Field, ...]:
    """The fields of one table of a scenario file (``[vehicle]``)."""
    return tuple(replace(field, section=section) for field in fields)


_FIELDS = (
    *_in("path",
         Field("path_kind", "choice", choices=PATH_KINDS, more_choices=_road_names, key="kind",
               help="the road: a built-in kind or an installed plug-in's name (entry points dobdrive.roads)"),
         Field("semi_axis_x_m", "float", 1.0, 1e5, unit="m", help="the ellipse's semi-axis along x"),
         Field("semi_axis_y_m", "float", 1.0, 1e5, unit="m", help="the ellipse's semi-axis along y"),
         Field("straight_length_m", "float", 1.0, 1e6, unit="m", key="length_m", help="the straight road's length"),
         Field("net_file", "path", help="kind = sumo: the .net.xml"),
         Field("route", "edges", help="kind = sumo: edge ids in driving order, or one route id"),
         Field("route_file", "path", help="kind = sumo: the .rou.xml that defines a route id"),
         Field("route_lane", "int", 0, 31, key="lane", help="the ego's lane index on the route's first edge"),
         Field("start_m", "float", 0.0, 1e7, unit="m", help="where the run starts along the route"),
         Field("lane_tolerance_m", "float", 0.0, MAX_LANE_TOLERANCE_M, unit="m",
               help="how far the road may leave SUMO's lane polyline")),
    *_in("vehicle",
         Field("speed_kmh", "float", MIN_SPEED_KMH, 300.0, unit="km/h", help="speed V"),
         Field("mass_kg", "float", MIN_MASS_KG, 1e5, unit="kg", help="virtual mass m~ = m / mu"),
         Field("friction", "float", MIN_FRICTION, 2.0, help="road-tyre friction mu"),
         Field("wind_arm_m", "float", -10.0, 10.0, unit="m", help="the crosswind's lever arm l_wind")),
    *_in("controller",
         Field("pd_form", "choice", choices=PD_FORMS, help="PD form of the paper's controllers"),
         Field("kp", "float", -1e3, 1e3, unit="rad/m", help="PD proportional gain"),
         Field("kd", "float", -1e3, 1e3, help="PD derivative gain [rad/m] (backward) or [rad s/m] (backward-ts)"),
         Field("nominal_model", "choice", choices=NOMINAL_MODELS,
               help="the observers' nominal model G_n (with-actuator: pd+dob only, behind a nominal actuator)"),
         Field("discretization", "choice", choices=DISCRETIZATIONS,
               help="how the observers' nominal model and Q filters are discretised (default zoh, the paper's)"),
         Field("actuator_delay_s", "float", 0.0, 10.0, unit="s", help="actuator (CAN) delay"),
         Field("sensor_delay_s", "float", 0.0, 10.0, unit="s", help="sensor (CAN) delay"),
         Field("delay_profile", "choice", choices=DELAY_PROFILES, help="the actuator delay over time"),
         Field("actuator_delay_max_s", "float", 0.0, 10.0, unit="s", help="upper bound of a varying actuator delay"),
         Field("delay_period_s", "float", 0.0, 3600.0, low_open=True, unit="s",
               help="hold time (random) or period (triangle) of a varying delay"),
         Field("delay_seed", "int", 0, 2**31, help="seed of the random delay profile"),
         Field("pdob_kp", "float", 0.0, 10.0, unit="rad/m", help="pd+pdob: slow PD proportional gain at 60 km/h"),
         Field("pdob_kd", "float", 0.0, 10.0, unit="rad s/m", help="pd+pdob: slow PD derivative gain at 60 km/h"),
         Field("dither_rad", "float", 0.0, 0.01, unit="rad", help="pd+pdob: identification dither amplitude"),
         Field("pdob_q_bandwidth_rps", "float", 0.0, 100.0, low_open=True, unit="rad/s",
               help="pd+pdob: DOB Q-filter bandwidth"),
         Field("pdob_learn_rate", "float", 0.0, 10.0, unit="1/s", help="pd+pdob: road-gain learning rate"),
         Field("identification_max_s", "float", 0.0, 5.0, low_open=True, unit="s",
               help="pd+pdob: longest round-trip delay it looks for")),
    *_in("simulation",
         Field("sample_time_s", "float", *SAMPLE_TIME_RANGE_S, unit="s", help="Ts"),
         Field("duration_s", "float", 0.0, MAX_DURATION_S, low_open=True, unit="s", help="simulated time"),
         Field("divergence_limit_m", "float", 0.0, 1e3, low_open=True, unit="m",
               help="|y| beyond this ends the run as unstable"),
         Field("start", "choice", choices=START_MODES, help="start at rest or in steady-state cornering"),
         Field("start_offset_m", "float", -5.0, 5.0, unit="m", help="a lateral step at t = 0: the car starts this "
               "far left"),
         Field("host", "choice", choices=HOSTS, help="simulation host"),
         Field("plant", "choice", choices=PLANTS, more_choices=_plant_names,
               help="lateral plant: " + ", ".join(BUILT_PLANTS)
                    + " or an installed plug-in's name (entry points dobdrive.plants)"),
         Field("longitudinal", "choice", choices=LONGITUDINAL_MODELS,
               help="SUMO host: the ego's speed in traffic from SUMO's car-following model or our IDM")),
    *_in("traffic",
         Field("traffic_vehicles", "int", 0, 500, help="background vehicles (built-in roads)"),
         Field("traffic_speed_min_kmh", "float", 0.0, 200.0, low_open=True, unit="km/h",
               help="slowest background vehicle"),
         Field("traffic_speed_max_kmh", "float", 0.0, 200.0, low_open=True, unit="km/h",
               help="fastest background vehicle"),
         Field("traffic_seed", "int", 0, 2**31, help="seed of the background traffic (and of randomTrips)"),
         Field("sublane_resolution_m", "float", 0.0, 10.0, unit="m",
               help="SUMO's sublane model's lateral resolution (0: off)"),
         Field("lanes", "int", 1, 6, help="lanes of the built-in SUMO road"),
         Field("ego_lane", "int", 0, 5, help="the ego's lane on the built-in road (0 = rightmost)"),
         Field("route_files", "paths", help="kind = sumo: your own traffic (.rou.xml)"),
         Field("random_trips_period_s", "float", 0.0, 3600.0, unit="s",
               help="kind = sumo: > 0 generates traffic with randomTrips.py, one trip every this")),
)
SCENARIO_SCHEMA: dict[str, Field] = {field.name: field for field in _FIELDS}

# [[crosswind]] and [[friction_zone]] tables: a span of the road (a friction zone's friction is the vehicle's field)
ZONE_SCHEMA: dict[str, Field] = {field.name: field for field in (
    Field("start_m", "float", 0.0, 1e7, unit="m", help="where the zone starts along the road"),
    Field("end_m", "float", 0.0, 1e7, unit="m", help="where the zone ends along the road"),
    Field("force_n", "float", -1e5, 1e5, unit="N", help="the crosswind's lateral force"),
    SCENARIO_SCHEMA["friction"],
)}


def scenario_field(name: str) -> Field:
    """The declared field ``name``: a scenario field, or ``actuator.KEY`` / ``sensors.KEY``.

    Raises
    ------
    ScenarioError
        ``name`` is no field.
    """
    section, dot, key = name.partition(".")
    if not dot:
        if name not in SCENARIO_SCHEMA:
            raise ScenarioError(f"{name}: unknown scenario field (allowed: {', '.join(sorted(SCENARIO_SCHEMA))})")
        return SCENARIO_SCHEMA[name]
    table = {field.name: field for field in _nested_schema(section)}
    if key not in table:
        raise ScenarioError(f"{name}: unknown {section} field (allowed: {', '.join(table)})")
    return table[key]


def _nested_schema(section: str) -> tuple[Field, ...]:
    """The fields of ``[actuator]`` or ``[sensors]`` (imported here: the sensors' module loads numpy)."""
    if section == "actuator":
        from dobdrive.agent.actuator import ACTUATOR_SCHEMA

        return ACTUATOR_SCHEMA
    if section == "sensors":
        from dobdrive.agent.sensors import SENSOR_SCHEMA

        return SENSOR_SCHEMA
    raise ScenarioError(f"{section}: unknown section (allowed: actuator, sensors, or a scenario field)")


def check_field(name: str, value, label: str | None = None):
    """``value`` checked as the field ``name`` (:func:`scenario_field`), the :class:`ScenarioError` line naming
    ``label`` (default: ``name``), the value as the user gave it."""
    return scenario_field(name).check(value, label or name, ScenarioError, given)


def field_from_text(name: str, text: str, label: str | None = None):
    """The value of the word ``text`` (a command-line flag's, a sweep's ``NAME=VALUE``) for the field ``name``,
    checked: the line a scenario file's value gets (``kp: must be in [-1000, 1000] rad/m (got nan)``).

    Parameters
    ----------
    name : str
        A scenario field, or ``actuator.KEY`` / ``sensors.KEY``.
    text : str
        The word as typed (``"90"``, ``"1e-3"``, ``"nan"``, ``"zoh"``).
    label : str, optional
        The name in the message (default: ``name``).

    Raises
    ------
    ScenarioError
        Unknown field, a word that is no number, a value out of range or not among the choices.
    """
    return scenario_field(name).parse(text, label or name, ScenarioError, given)
