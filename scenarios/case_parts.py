"""The engine's parts of one run, each made from a :class:`dobdrive.scenarios.config.Scenario`: the road, the
controller and the context it is built for, the plant (and the linear car a steady start warms up on), the host,
the command's delay line, the sensor and the friction along the road.

:func:`dobdrive.scenarios.api.build_case` assembles them into a :class:`dobdrive.agent.engine.Case`.
"""

from __future__ import annotations

from functools import lru_cache

from dobdrive.agent.choices import PLANTS
from dobdrive.agent.controllers.contract import ControllerContext
from dobdrive.agent.controllers.registry import (
    build_controller,
    check_explicit_options,
    load_controller_class,
    resolve_controller,
    select_options,
)
from dobdrive.agent.delay import VariableDelayLine, delay_schedule
from dobdrive.agent.engine import NoHost, road_end_m
from dobdrive.agent.errors import InputError, ScenarioError
from dobdrive.agent.filters import DelayLine
from dobdrive.agent.plants import GlobalSingleTrack, PathFramePlant
from dobdrive.agent.road import (
    EllipseRoad,
    FrictionAlongRoad,
    LeadInRoad,
    StraightRoad,
    check_zones_on_road,
    clothoid_highway_road,
    double_lane_change_road,
)
from dobdrive.scenarios.config import Scenario

__all__ = ["make_road", "controller_class", "checked_road", "controller_context", "scenario_controller",
           "plant_kind_of", "case_plants", "case_host", "friction_along"]


def make_road(scenario: Scenario):
    """The road of a scenario (a SUMO route's is read from its network, once; a plug-in's is made by its entry point
    from ``[path.options]``, :mod:`dobdrive.agent.road_plugins`)."""
    kind = scenario.path_kind
    if kind == "ellipse":
        return EllipseRoad(scenario.semi_axis_x_m, scenario.semi_axis_y_m)
    if kind == "straight":
        return StraightRoad(scenario.straight_length_m)
    if kind == "double-lane-change":
        return double_lane_change_road()
    if kind == "clothoid-highway":
        return clothoid_highway_road()
    if kind != "sumo":  # an installed plug-in (validated by the scenario)
        from dobdrive.agent.road_plugins import build_plugin_road

        try:
            return build_plugin_road(kind, **dict(scenario.path_options))
        except InputError as exc:  # reported as scenario content
            raise ScenarioError(str(exc)) from None
    from dobdrive.sumo_net.imports import scenario_route

    return scenario_route(scenario).road


@lru_cache(maxsize=64)
def _controller_class(text: str):
    spec = resolve_controller(text)
    return spec, load_controller_class(spec)


def controller_class(scenario: Scenario, controller: str | None = None):
    """(spec, class) of a controller name (default: the scenario's); imports it (once per name)."""
    return _controller_class(controller or scenario.controller)


def checked_road(scenario: Scenario, road=None):
    """The road of a run, with the scenario's crosswind and friction zones checked to lie on it.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    road : object, optional
        The road to use (default: the scenario's, :func:`make_road`).

    Raises
    ------
    ScenarioError
        A zone that does not lie on the road (reported as scenario content).
    """
    road = road if road is not None else make_road(scenario)
    try:
        check_zones_on_road(scenario.crosswind, road)
        check_zones_on_road(scenario.friction_zones, road)
    except InputError as exc:  # reported as scenario content
        raise ScenarioError(str(exc)) from None
    return road


def controller_context(scenario: Scenario, road) -> tuple[int, ControllerContext]:
    """The lead-in of a run and what its controller is built for.

    Returns
    -------
    lead : int
        Samples the SUMO host drives in its world before the run on a steady-state start (0 otherwise).
    context : ControllerContext
        The sample time [s], the parameters, the speed [m/s] and the road the controller sees: on a
        steady-state start the road led in, from ``lead`` samples before its start, at the start's curvature.
    """
    dt = scenario.sample_time_s
    speed = scenario.speed_mps
    lead = 0
    if scenario.host == "sumo" and scenario.start == "steady-state":
        from dobdrive.agent.sumo_host import LEAD_IN_S

        lead = int(round(LEAD_IN_S / dt))
    s_start = -lead * dt * speed
    context_road = road
    if scenario.start == "steady-state":
        context_road = LeadInRoad(road, s_start, road.curvature_at(float(s_start)))
    return lead, ControllerContext(dt, scenario.params, speed, context_road)


def scenario_controller(scenario: Scenario, controller: str | None, context: ControllerContext):
    """The controller of a run, built with the scenario's settings and options.

    Parameters
    ----------
    scenario : Scenario
        Its gains, forms and options (the ``controller_options`` are checked against the controller).
    controller : str or None
        A controller name (default: the scenario's).
    context : ControllerContext
        What it is built for (:func:`controller_context`).

    Returns
    -------
    spec : dobdrive.agent.controllers.registry.ControllerSpec
        The controller as resolved.
    instance : object
        The controller, built.
    """
    spec, cls = controller_class(scenario, controller)
    options = dict(scenario.controller_options)
    check_explicit_options([(spec, cls)], options)
    scenario_values = {name: getattr(scenario, name) for name in (
        "kp", "kd", "pd_form", "nominal_model", "discretization", "pdob_kp", "pdob_kd", "dither_rad",
        "pdob_q_bandwidth_rps", "pdob_learn_rate", "identification_max_s")}
    return spec, build_controller(spec, cls, context, select_options(spec, cls, scenario_values, options))


def plant_kind_of(scenario: Scenario) -> str:
    """The plant a run is built with: the scenario's, or for ``auto`` the nonlinear car in SUMO's world and the
    linear path-frame model without one."""
    return scenario.plant if scenario.plant != "auto" else ("nonlinear" if scenario.host == "sumo" else "linear")


def case_plants(scenario: Scenario, kind: str, road, shared: dict | None = None):
    """The plant of a run and the linear car its steady start warms up on.

    Returns
    -------
    plant : object
        The one ``shared`` holds (the cases of one scenario in the batched sweep), else a new plant of ``kind``.
    warmup : object or None
        The warm-up car of a steady-state start (None for any other start).
    """
    plant = shared.get("plant") if shared is not None else None
    if plant is None:
        plant = _plant(scenario, kind, road)
    warmup = _warmup_plant(scenario, kind, road) if scenario.start == "steady-state" else None
    return plant, warmup


def case_host(scenario: Scenario, road, shared: dict | None = None, *, net_dir=None, traffic_every: int = 0,
              gui: bool = False, progress=None, screenshot=None) -> tuple[object, dict]:
    """The host of a run and what it built of its world.

    Returns
    -------
    host : object
        The one ``shared`` holds, else SUMO's (``host = sumo``; the options go to
        :func:`dobdrive.scenarios.worlds.sumo_host`) or the host without a world.
    world : dict
        What the SUMO host built (the network, routes) for the summary; empty for the others.
    """
    if shared is not None and "host" in shared:
        return shared["host"], {}
    if scenario.host == "sumo":
        from dobdrive.scenarios.worlds import sumo_host

        return sumo_host(scenario, road, net_dir=net_dir, traffic_every=traffic_every, gui=gui, progress=progress,
                         screenshot=screenshot)
    return _no_host(scenario, road), {}


def friction_along(scenario: Scenario, road):
    """The friction along ``road`` of a scenario with friction zones (None without: the scenario's everywhere)."""
    return FrictionAlongRoad(scenario.friction_zones, road, scenario.friction) if scenario.friction_zones else None


def _no_host(scenario: Scenario, road) -> NoHost:
    """The host without a world; on a SUMO route it judges leaving the road on the network's lanes, as SUMO does."""
    surface, cg_to_front = None, 0.0
    if scenario.path_kind == "sumo":
        from dobdrive.agent.sumo_host import FRONT_OVERHANG_M
        from dobdrive.sumo_net.imports import scenario_route

        surface = scenario_route(scenario).surface
        cg_to_front = scenario.params.cg_to_front_axle_m + FRONT_OVERHANG_M
    return NoHost(road, scenario.crosswind, scenario.params.preview_distance_m, end_m=road_end_m(road),
                  surface=surface, cg_to_front_m=cg_to_front)


def _actuator_delay(scenario: Scenario):
    """The command's delay line: the CAN delay and, in series, the actuator's dead time (whole samples)."""
    dt = scenario.sample_time_s
    dead = scenario.actuator.dead_time_steps(dt)
    if scenario.delay_profile == "constant":
        return DelayLine(scenario.actuator_delay_steps + dead)
    schedule = delay_schedule(scenario.delay_profile, scenario.actuator_delay_steps,
                              int(round(scenario.actuator_delay_max_s / dt)),
                              max(1, int(round(scenario.delay_period_s / dt))), scenario.steps, scenario.delay_seed)
    return VariableDelayLine([steps + dead for steps in schedule])


def _plant(scenario: Scenario, kind: str, road, params=None):
    """The plant of a run: the linear path-frame model, the nonlinear car in the world, or CommonRoad's
    single-track drift model (Pacejka tyres; its physical mass is mu m~, the paper's virtual mass times mu)."""
    params = params or scenario.params
    dt, speed = scenario.sample_time_s, scenario.speed_mps
    if kind == "linear":
        return PathFramePlant(params, scenario.mass_kg, dt, road, speed, scenario.wind_arm_m, scenario.friction,
                              scenario.actuator)
    if kind not in PLANTS:  # an installed plug-in (validated by the scenario)
        from dobdrive.agent.plant_plugins import build_plugin_plant

        try:
            return build_plugin_plant(kind, params=params, virtual_mass_kg=scenario.mass_kg, sample_time_s=dt,
                                      speed_mps=speed, wind_arm_m=scenario.wind_arm_m, friction=scenario.friction,
                                      actuator=scenario.actuator)
        except InputError as exc:  # reported as scenario content
            raise ScenarioError(str(exc)) from None
    if kind == "commonroad-std":
        from dobdrive.agent.tyre_plants import CommonRoadSingleTrack

        return CommonRoadSingleTrack(params, scenario.mass_kg * scenario.friction, dt, speed, scenario.wind_arm_m,
                                     scenario.friction, actuator=scenario.actuator)
    return GlobalSingleTrack(params, scenario.mass_kg, dt, speed, scenario.wind_arm_m, scenario.friction,
                             scenario.actuator)


def _warmup_plant(scenario: Scenario, kind: str, road):
    """The linear car a steady start warms up on: the scenario's, or (for the CommonRoad plant) the linear car it
    equals at small slip, so that the start is its steady state."""
    if kind != "commonroad-std":
        return _plant(scenario, "linear", road)
    from dobdrive.agent.tyre_plants import equivalent_linear_params

    twin = equivalent_linear_params(scenario.params, scenario.mass_kg * scenario.friction)
    return _plant(scenario, "linear", road, params=twin)


def _sensor(scenario: Scenario):
    """What the controller measures: None for the ideal sensor (the truth, as before)."""
    if scenario.sensors.ideal:
        return None
    from dobdrive.agent.sensors import Sensor

    return Sensor(scenario.sensors, scenario.sample_time_s, scenario.params.preview_distance_m)

