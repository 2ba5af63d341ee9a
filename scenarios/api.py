"""The Python API behind the ``dobdrive`` command: a scenario and a controller in, a run's result out.

:func:`build_case` assembles the engine's parts from a :class:`dobdrive.scenarios.config.Scenario`
(road, plant, host, controller, CAN delays, start), :func:`run_case` runs the
one loop of :mod:`dobdrive.agent.engine` and summarises it, :func:`table_rows` runs
every controller at every operating point (the paper's Table II and its
extension to any controller).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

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
from dobdrive.agent.engine import TRACE_TAIL_SAMPLES, Case, NoHost, Outcome, Trace, road_end_m, run
from dobdrive.agent.errors import InputError, RunInterrupted, ScenarioError, given
from dobdrive.agent.filters import DelayLine
from dobdrive.agent.params import GRAVITY_MPS2, KMH_PER_MPS, PAPER_TABLE2_RMS_M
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
from dobdrive.agent.status import DIVERGED, FAILED, RunStatus
from dobdrive.scenarios.config import Scenario

__all__ = [
    "BuiltCase",
    "CaseResult",
    "make_road",
    "controller_class",
    "build_case",
    "run_case",
    "run_cases",
    "summarise",
    "table_rows",
    "run_table2",
    "case_warnings",
    "PAPER_CLAIM_RATIO",
    "format_table2",
    "record_files",
    "finished",
]

DEFAULT_PARAMS = "eq21"  # the parameter set a run line does not name
PAPER_CLAIM_RATIO = 0.55  # the paper's Table II: PD+DOB at about half of PD (0.51); checked as <= 0.55
SLOWED_FRACTION_OF_SET_SPEED = 0.98
KINK_WARNING_RAD = np.radians(1.0)  # a kink in the lane this sharp is a warning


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


def case_warnings(scenario: Scenario, road) -> list[str]:
    """Warnings (not refusals): an oversteering car above its critical speed; a road that needs more grip."""
    out = []
    params = scenario.params
    gradient = params.understeer_gradient(scenario.mass_kg)
    if gradient < 0.0:
        critical = params.limit_speed_mps(scenario.mass_kg)
        if scenario.speed_mps > critical:
            out.append(f"params {params.name} oversteers: {scenario.speed_kmh:g} km/h is above its critical speed "
                       f"{critical * KMH_PER_MPS:.1f} km/h at {scenario.mass_kg:g} kg (the car is open-loop unstable)")
    out += _grip_warnings(scenario, road)
    return out


def _grip_warnings(scenario: Scenario, road) -> list[str]:
    """A curve that needs more grip than mu g, named where it is; a kink in the lane, always (no car follows it)."""
    lowest = min([scenario.friction, *(z.friction for z in scenario.friction_zones)])
    saturating = scenario.plant == "commonroad-std"
    grip = (lowest if saturating else scenario.friction) * GRAVITY_MPS2
    sharpest = getattr(road, "sharpest", None)
    if sharpest is None:
        kappa, where, kinks = _tightest_curvature(road), "", []
    else:
        found = sharpest()
        kappa, kinks = found["curvature_1pm"], found["kinks"]
        where = f" at s = {found['at_m']:.0f} m{_place(road, found['at_m'])}"
    out = []
    need = kappa * scenario.speed_mps**2
    if need > grip:
        out.append(f"road {road.name}: its tightest curve R = {1 / kappa:.3g} m{where} needs {need:.1f} m/s^2 of lateral "
                   f"acceleration at {scenario.speed_kmh:g} km/h, more than friction allows (mu g = {grip:.1f} m/s^2); "
                   + ("the tyres saturate: the car cannot hold that curve" if saturating else
                      "the linear tyres do not saturate, so the run follows it anyway (--plant commonroad-std has "
                      "a grip limit)"))
    if scenario.friction_zones and not saturating:
        out.append(f"friction zones ({len(scenario.friction_zones)}, mu down to {lowest:g}) act on the tyres of "
                   "--plant commonroad-std only; the linear tyres do not saturate (the zones are recorded)")
    sharp = [(s, turn) for s, turn in kinks if abs(turn) >= KINK_WARNING_RAD]
    if sharp:
        s, turn = max(sharp, key=lambda k: abs(k[1]))
        more = f", the largest of {len(sharp)} kinks over {np.degrees(KINK_WARNING_RAD):g} deg" if len(sharp) > 1 else ""
        out.append(f"road {road.name}: the lane has a kink of {np.degrees(abs(turn)):.1f} deg at s = {s:.0f} m"
                   f"{_place(road, s)}{more}: its heading jumps there, no car follows it exactly")
    return out


def _place(road, arc_length_m: float) -> str:
    """" (edge E)" or " (junction J)" for a road that names its lanes."""
    lane_at = getattr(road, "lane_at", None)
    lane = lane_at(arc_length_m) if lane_at is not None else ""
    if not lane:
        return ""
    owner = lane.rpartition("_")[0] or lane
    if owner.startswith(":"):
        return f" (junction {owner[1:].rpartition('_')[0] or owner[1:]})"
    return f" (edge {owner})"


_TIGHTEST: dict = {}


def _tightest_curvature(road) -> float:
    """The largest |curvature| of a road [1/m] (sampled every 0.5 m; remembered per road)."""
    try:
        key = ("value", road)
        hash(key)
    except TypeError:
        key = ("object", id(road))
    value = _TIGHTEST.get(key)
    if value is None:
        s = np.linspace(0.0, road.length_m, max(2, int(road.length_m / 0.5)))
        value = _TIGHTEST[key] = float(np.max(np.abs(road.curvature_at(s))))
    return value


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


@dataclass
class BuiltCase:
    """One run, assembled by :func:`build_case` and not run yet.

    Attributes
    ----------
    case : dobdrive.agent.engine.Case
        What the engine runs (:func:`dobdrive.agent.engine.run`).
    spec : dobdrive.agent.controllers.registry.ControllerSpec
        The controller as resolved (its label, target and options).
    plant_kind : str
        ``linear``, ``nonlinear``, ``commonroad-std`` or an installed plug-in's name: the plant built.
    warnings : list of str
        What :func:`case_warnings` says about the scenario on this road.
    world : dict
        What the host built (the network, routes) for the summary.
    """

    case: Case
    spec: object
    plant_kind: str
    warnings: list
    world: dict = field(default_factory=dict)


def build_case(scenario: Scenario, controller: str | None = None, *, reference_m=None, net_dir=None,
               traffic_every: int = 0, sink=None, realtime_factor: float | None = None, gui: bool = False,
               progress=None, road=None, screenshot=None, trace_tail: int | None = TRACE_TAIL_SAMPLES,
               warnings: bool = True, shared: dict | None = None) -> BuiltCase:
    """Assemble the engine's parts for one run (nothing runs yet); ``trace_tail``: see :func:`run_case`;
    ``warnings=False``: skip :func:`case_warnings` (the batched sweep, whose rows carry none).

    ``shared``: a dict kept for the cases of one scenario (its controllers), which then share one plant and
    one host, made by the first: for the batched sweep, which only reads them.  Cases built so must never
    be run by the engine (they would step the same plant).
    """
    if scenario.host != "sumo" and net_dir:
        raise ScenarioError("net_dir: a prebuilt network is used by the SUMO host only (host = sumo)")
    if gui and scenario.host != "sumo":
        raise ScenarioError("gui: sumo-gui needs the SUMO host (host = sumo)")
    if screenshot is not None:
        if not gui:
            raise ScenarioError("screenshot: needs sumo-gui (gui)")
        if not 0.0 <= float(screenshot[1]) <= scenario.duration_s:
            raise ScenarioError(f"screenshot_at_s: must be in [0, {scenario.duration_s:g}] s, the run's duration "
                                f"(got {given(float(screenshot[1]))})")
    road = road if road is not None else make_road(scenario)
    try:
        check_zones_on_road(scenario.crosswind, road)
        check_zones_on_road(scenario.friction_zones, road)
    except InputError as exc:  # reported as scenario content
        raise ScenarioError(str(exc)) from None
    dt = scenario.sample_time_s
    speed = scenario.speed_mps
    params = scenario.params
    plant_kind = scenario.plant if scenario.plant != "auto" else ("nonlinear" if scenario.host == "sumo" else "linear")
    lead = 0
    if scenario.host == "sumo" and scenario.start == "steady-state":
        from dobdrive.agent.sumo_host import LEAD_IN_S

        lead = int(round(LEAD_IN_S / dt))
    s_start = -lead * dt * speed
    context_road = road
    if scenario.start == "steady-state":
        context_road = LeadInRoad(road, s_start, road.curvature_at(float(s_start)))
    context = ControllerContext(dt, params, speed, context_road)
    spec, cls = controller_class(scenario, controller)
    options = dict(scenario.controller_options)
    check_explicit_options([(spec, cls)], options)
    scenario_values = {name: getattr(scenario, name) for name in (
        "kp", "kd", "pd_form", "nominal_model", "discretization", "pdob_kp", "pdob_kd", "dither_rad",
        "pdob_q_bandwidth_rps", "pdob_learn_rate", "identification_max_s")}
    instance = build_controller(spec, cls, context, select_options(spec, cls, scenario_values, options))
    plant = shared.get("plant") if shared is not None else None
    if plant is None:
        plant = _plant(scenario, plant_kind, road)
    warmup = _warmup_plant(scenario, plant_kind, road) if scenario.start == "steady-state" else None
    world = {}
    if shared is not None and "host" in shared:
        host = shared["host"]
    elif scenario.host == "sumo":
        from dobdrive.scenarios.worlds import sumo_host

        host, world = sumo_host(scenario, road, net_dir=net_dir, traffic_every=traffic_every, gui=gui,
                                progress=progress, screenshot=screenshot)
    else:
        host = _no_host(scenario, road)
    if shared is not None:
        shared.setdefault("plant", plant)
        shared.setdefault("host", host)
    if reference_m is not None:
        reference_m = [float(v) for v in np.asarray(reference_m, dtype=float)]
        if len(reference_m) < scenario.steps:
            raise ScenarioError(f"reference_m: needs {scenario.steps} samples (got {len(reference_m)})")
    case = Case(instance, spec.label, context, road, plant, host, scenario.steps, _actuator_delay(scenario),
                DelayLine(scenario.sensor_delay_steps), scenario.divergence_limit_m, scenario.start, lead, warmup,
                reference_m, sink, realtime_factor, traffic_every, scenario.start_offset_m, trace_tail,
                SLOWED_FRACTION_OF_SET_SPEED * speed, _sensor(scenario), scenario.friction,
                FrictionAlongRoad(scenario.friction_zones, road, scenario.friction) if scenario.friction_zones else None)
    return BuiltCase(case, spec, plant_kind, case_warnings(scenario, road) if warnings else [], world)


@dataclass
class CaseResult:
    """One run: the time series (numpy arrays), how it ended, and the summary.

    ``summary`` holds ``status``, ``stable``, ``event``, ``rms_lateral_m``,
    ``max_lateral_m`` (None when the run diverged or failed), ``unstable_at_s``,
    ``steps``, ``wall_s`` and the case parameters.
    """

    scenario: Scenario
    controller: str
    trace: Trace
    outcome: Outcome
    road: object
    summary: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    @property
    def time_s(self) -> np.ndarray:
        """Sample times [s]."""
        return self.trace.time_s

    @property
    def lateral_deviation_m(self) -> np.ndarray:
        """Lateral deviation y at the preview distance [m]."""
        return self.trace.lateral_deviation_m

    @property
    def steering_rad(self) -> np.ndarray:
        """Front-wheel steering angle applied [rad]."""
        return self.trace.steering_rad

    @property
    def arc_length_m(self) -> np.ndarray:
        """Arc length along the road [m]."""
        return self.trace.arc_length_m

    @property
    def stable(self) -> bool | None:
        """True: ran to its end; False: diverged or left the road; None: interrupted or failed."""
        return self.outcome.stable

    @property
    def rms_lateral_m(self) -> float | None:
        """RMS lateral deviation over every sample [m], None if the run diverged or failed."""
        return self.summary["rms_lateral_m"]

    def describe(self) -> str:
        """One line for humans (significant digits, not fixed decimals)."""
        s = self.summary
        head = f"{self.scenario.name} {self.controller} V={s['speed_kmh']:g} km/h m={s['mass_kg']:g} kg"
        if s["params"] != DEFAULT_PARAMS:  # your own car: m is the run's mass, not the set's nominal one
            head += f" (params {s['params']})"
        for name in ("actuator", "sensors"):
            if not getattr(self.scenario, name).ideal:
                head += f" ({name} {s[name]})"
        if s["status"] in FAILED:
            return f"{head}: {s['event']}"
        text = f"{head}: RMS {fmt_m(s['rms_lateral_m'])}, max {fmt_m(s['max_lateral_m'])}"
        if s.get("measured_rms_lateral_m") is not None:
            text += f" (true deviation; as measured RMS {fmt_m(s['measured_rms_lateral_m'])})"
        if s.get("zone_rms_lateral_m") is not None:
            text += f"; in the wind zones RMS {fmt_m(s['zone_rms_lateral_m'])}, max {fmt_m(s['zone_max_lateral_m'])}"
        if s["status"] == RunStatus.INTERRUPTED:
            text += f" ({s['event']}: over the {s['steps']} samples simulated)"
        return text


def fmt_m(value: float | None, digits: int = 3) -> str:
    """A length [m] with ``digits`` significant digits ("0.0482 m", "1.1e-05 m", "-")."""
    if value is None:
        return "-"
    if value == 0.0:
        return "0 m"
    return f"{value:#.{digits}g} m"


def summarise(scenario: Scenario, controller_label: str, trace: Trace, outcome: Outcome, *, start_note: str,
              wall_s: float, host: str, plant: str, extra: dict | None = None) -> dict:
    """The summary of a run, the same keys for every host (``extra`` adds host-specific ones).

    RMS and maximum are None when the run diverged or the controller failed: a
    table never shows a NaN.  An interrupted run reports them over the samples
    it simulated.
    """
    stats = trace.stats  # over every sample simulated, exactly (the trace itself may hold only the last ones)
    measured = outcome.status in (RunStatus.OK, RunStatus.INTERRUPTED) and stats.samples > 0
    in_zone = measured and bool(scenario.crosswind) and stats.zone_samples > 0
    summary = {
        "scenario": scenario.name,
        "controller": controller_label,
        "params": scenario.params.name,
        "pd_form": scenario.pd_form,
        "speed_kmh": scenario.speed_kmh,
        "mass_kg": scenario.mass_kg,
        "friction": scenario.friction,
        "actuator_delay_s": scenario.actuator_delay_s,
        "delay_profile": scenario.delay_profile,
        "sensor_delay_s": scenario.sensor_delay_s,
        "wind_n": max((abs(z.force_n) for z in scenario.crosswind), default=0.0),
        "actuator": scenario.actuator.describe(),
        "sensors": scenario.sensors.describe(),
        "start": start_note,
        "host": host,
        "plant": plant,
        "status": outcome.status,
        "stable": outcome.stable,
        "interrupted": outcome.status == RunStatus.INTERRUPTED,
        "unstable_at_s": outcome.at_s if outcome.status in DIVERGED else None,
        "event": outcome.event,
        "note": outcome.note,
        "error": outcome.event if outcome.status == RunStatus.CONTROLLER_ERROR else None,
        "rms_lateral_m": stats.rms_m if measured else None,
        "max_lateral_m": stats.max_abs_m if measured else None,
        "zone_rms_lateral_m": stats.zone_rms_m if in_zone else None,
        "zone_max_lateral_m": stats.zone_max_abs_m if in_zone else None,
        "zone_samples": stats.zone_samples,
        "measured_rms_lateral_m": stats.measured_rms_m if measured and not scenario.sensors.ideal else None,
        "max_command_rad": stats.max_abs.get("command_rad") if measured else None,
        "max_front_wheel_angle_rad": stats.max_abs.get("front_wheel_angle_rad") if measured else None,
        "steps": trace.steps,
        "steps_planned": trace.planned,
        "loop_wall_s": trace.extra.get("loop_wall_s"),
        "wall_s": wall_s,
    }
    if host == "sumo" and stats.samples:  # slowed: below SLOWED_FRACTION_OF_SET_SPEED of the set speed (build_case)
        summary["slowed_fraction"] = stats.slowed_samples / stats.samples
        summary["min_speed_kmh"] = stats.min_speed_mps * KMH_PER_MPS
    summary.update(extra or {})
    return summary


def run_case(scenario: Scenario, controller: str | None = None, reference_m=None, net_dir=None,
             traffic_every: int = 0, sink=None, realtime_factor: float | None = None, gui: bool = False,
             progress=None, screenshot=None, trace_tail: int | None = TRACE_TAIL_SAMPLES) -> CaseResult:
    """Run one case and summarise it.

    Parameters
    ----------
    scenario : Scenario
        The case (use :meth:`Scenario.with_overrides` to change parameters);
        ``scenario.host`` chooses the host: ``none`` or ``sumo``.
    controller : str, optional
        A built-in name, ``package.module:Class`` or ``path/file.py:Class``; default the scenario's.
    reference_m : array_like, optional
        Lateral reference r_k [m] per sample (default 0: follow the road).
    net_dir : path, optional
        A prebuilt SUMO network folder (default: the cache, built when needed).
    traffic_every : int
        SUMO host: record the other vehicles every this many samples (0: not at all).
    sink : object, optional
        A live recorder (see :class:`dobdrive.agent.engine.Case`).
    realtime_factor : float, optional
        Pace the run to the wall clock (1.0: real time).
    gui : bool
        SUMO host: run in sumo-gui.
    progress : callable, optional
        Hears one-line progress notes (a first network build).
    screenshot : (path, float), optional
        With ``gui``: save sumo-gui's view to this .png at run time t [s]
        (``summary["screenshot"]`` says where it went, empty when sumo-gui
        drew none).
    trace_tail : int or None
        Samples the result's trace keeps in memory: the last ``trace_tail``
        (default :data:`dobdrive.agent.engine.TRACE_TAIL_SAMPLES`, 10 min at 10 ms);
        ``None`` keeps every sample.  The summary is over every sample either
        way, and a ``sink`` (a recording, a trace file) sees every sample.
    """
    wall0 = time.perf_counter()
    built = build_case(scenario, controller, reference_m=reference_m, net_dir=net_dir, traffic_every=traffic_every,
                       sink=sink, realtime_factor=realtime_factor, gui=gui, progress=progress, screenshot=screenshot,
                       trace_tail=trace_tail)
    case = built.case
    trace, outcome, start_note = run(case)
    extra = dict(case.host.summary())
    extra.update(built.world)
    summary = summarise(scenario, built.spec.label, trace, outcome, start_note=start_note,
                        wall_s=time.perf_counter() - wall0, host=case.host.name, plant=built.plant_kind, extra=extra)
    if outcome.details:
        summary["error_traceback"] = outcome.details
    if scenario.traffic_vehicles or case.host.name == "sumo":
        summary.setdefault("background_vehicles", int(scenario.traffic_vehicles))
    result = CaseResult(scenario, built.spec.label, trace, outcome, case.road, summary, built.warnings)
    return result


def finished(result: CaseResult) -> CaseResult:
    """``result``, unless Ctrl-C or SIGTERM interrupted it: then :class:`dobdrive.agent.errors.RunInterrupted` (a loop
    of runs stops where the interrupt came, as a single run does)."""
    if result.summary["status"] == RunStatus.INTERRUPTED:
        raise RunInterrupted()
    return result


def run_cases(scenario: Scenario, controllers=("pd", "pd+dob"), net_dir=None) -> list[CaseResult]:
    """Run every operating point of ``scenario.cases`` with each controller (an interrupt stops them all)."""
    return [finished(run_case(case, name, net_dir=net_dir)) for case in scenario.case_scenarios()
            for name in controllers]


def table_rows(scenario: Scenario, controllers=("pd", "pd+dob"), net_dir=None, record_dir=None, progress=None,
               on_result=None) -> list[dict]:
    """Every controller at every operating point of ``scenario`` (the paper's Table II, extended).

    One row per operating point: ``corner``, ``speed_kmh``, ``mass_kg``,
    ``host``, ``plant``, and ``controllers`` = {label: {``rms_lateral_m``,
    ``max_lateral_m``, ``status``, ``stable``, ``event``, ``unstable_at_s``,
    ``zone_rms_lateral_m``, ``ratio_to_pd``}}; with both ``pd`` and ``pd+dob``
    also ``ratio`` (PD+DOB / PD) and the paper's values (``paper_pd_rms_m``,
    ``paper_pd_dob_rms_m``, ``paper_ratio``) where the point is one of Table II's.
    With ``record_dir`` each point is also written to ``record_dir/table2_<corner>.rrd`` (the corner's name
    made safe for a file name) while its runs go; the row says where (``recording``) or, when the file could
    not be written (a full disk), why (``recording_error``, one line; the runs' results stand).

    Ctrl-C or SIGTERM raises :class:`dobdrive.agent.errors.RunInterrupted` whose ``partial`` holds the rows of what
    finished (the point being run with the controllers that finished there).
    """
    rows = []
    names = scenario.case_names()
    files = record_files(names, record_dir) if record_dir else {}
    try:
        for name, case in zip(names, scenario.case_scenarios()):
            results = []
            recording = None
            if name in files:  # written while the runs go (a trace keeps only its tail)
                from dobdrive.scenarios.recording import LiveRecording

                recording = LiveRecording(None, case, file_path=files[name],
                                          planned_samples=len(controllers) * case.steps, controllers=controllers)
            try:
                for controller in controllers:
                    sink = recording.sink(controller, case.actuator_delay_s) if recording else None
                    result = finished(run_case(case, controller, net_dir=net_dir, traffic_every=5 if recording else 0,
                                               progress=progress, sink=sink))
                    results.append(result)
                    if on_result:
                        on_result(name, result)
            except KeyboardInterrupt:
                if recording:
                    recording.close()  # what was simulated
                if results:
                    rows.append(_table_row(name, case, results))
                raise
            except BaseException:
                if recording:
                    recording.abort()
                raise
            rows.append(_table_row(name, case, results))
            if recording:
                failures = recording.close()
                rows[-1]["recording"] = None if failures else str(files[name])
                rows[-1]["recording_error"] = failures[0] if failures else None
    except KeyboardInterrupt as stop:
        raise RunInterrupted(rows) from stop
    return rows


def record_files(names, folder) -> dict:
    """One recording per operating point inside ``folder``: ``table2_<name>.rrd`` with the name made safe."""
    from pathlib import Path

    from dobdrive.scenarios.files import safe_file_names

    return {name: Path(folder) / f"table2_{safe}.rrd" for name, safe in zip(names, safe_file_names(names))}


def _table_row(name: str, case: Scenario, results) -> dict:
    """The row of one operating point from its finished results."""
    per = {}
    pd = next((r for r in results if r.controller == "pd"), None)
    pd_rms = pd.rms_lateral_m if pd is not None and pd.stable else None
    for result in results:
        s = result.summary
        per[result.controller] = {
            "rms_lateral_m": s["rms_lateral_m"], "max_lateral_m": s["max_lateral_m"], "status": s["status"],
            "stable": s["stable"], "event": s["event"], "unstable_at_s": s["unstable_at_s"],
            "zone_rms_lateral_m": s["zone_rms_lateral_m"], "zone_max_lateral_m": s["zone_max_lateral_m"],
            "ratio_to_pd": (s["rms_lateral_m"] / pd_rms if pd_rms and s["rms_lateral_m"] is not None
                            and result.stable else None),
        }
    row = {"corner": name, "speed_kmh": case.speed_kmh, "mass_kg": case.mass_kg,
           "host": results[0].summary["host"], "plant": results[0].summary["plant"], "controllers": per}
    if "pd" in per and "pd+dob" in per:
        paper = PAPER_TABLE2_RMS_M.get((case.speed_kmh, case.mass_kg)) if case.path_kind == "ellipse" else None
        row["ratio"] = per["pd+dob"]["ratio_to_pd"]
        row["paper_pd_rms_m"] = paper[0] if paper else None
        row["paper_pd_dob_rms_m"] = paper[1] if paper else None
        row["paper_ratio"] = paper[1] / paper[0] if paper else None
    return row


def _table_cell(entry) -> str:
    if entry is None:
        return "-"  # not run (interrupted before)
    status = entry["status"]
    if status in DIVERGED:
        return f"{status} t={entry['unstable_at_s']:.1f}s"
    if status == RunStatus.CONTROLLER_ERROR:
        return "controller error"
    return fmt_m(entry["rms_lateral_m"]).removesuffix(" m")


def format_table2(scenario: Scenario, rows, labels) -> str:
    """The text table of :func:`table_rows` (one column per controller label), its zone RMS and the ratio sentence."""
    first = rows[0]
    lines = [f"RMS lateral deviation [m] on {scenario.name}, host {first['host']} ({first['plant']} plant), "
             f"params {scenario.params.name}, PD form {scenario.pd_form} (kp={scenario.kp:g}, kd={scenario.kd:g}), "
             f"nominal model {scenario.nominal_model}"
             + (f", actuator {scenario.actuator.describe()}" if not scenario.actuator.ideal else "")
             + (f", sensors {scenario.sensors.describe()}" if not scenario.sensors.ideal else "")]
    paper = any(r.get("paper_pd_rms_m") is not None for r in rows)
    ratio = any("ratio" in r for r in rows)
    width = max(12, *(len(n) + 2 for n in labels),
                *(len(_table_cell(row["controllers"].get(n))) + 2 for row in rows for n in labels))
    header = f"{'case':<16}{'V km/h':>7}{'m~ kg':>7}  " + "".join(f"{n:>{width}}" for n in labels)
    if ratio:
        header += f"{'DOB/PD':>8}"
    if paper:
        header += f"   {'paper PD':>9}{'paper DOB':>10}{'ratio':>7}"
    lines += [header, "-" * len(header)]
    for row in rows:
        line = f"{row['corner']:<16}{row['speed_kmh']:>7g}{row['mass_kg']:>7g}  "
        line += "".join(f"{_table_cell(row['controllers'].get(n)):>{width}}" for n in labels)
        if ratio:
            line += f"{'-' if row.get('ratio') is None else format(row['ratio'], '.2f'):>8}"
        if paper and row.get("paper_pd_rms_m") is not None:
            line += f"   {row['paper_pd_rms_m']:>9.4g}{row['paper_pd_dob_rms_m']:>10.4g}{row['paper_ratio']:>7.2f}"
        lines.append(line)
    zones = [(row["corner"], n, row["controllers"][n]["zone_rms_lateral_m"]) for row in rows for n in labels
             if n in row["controllers"] and row["controllers"][n]["zone_rms_lateral_m"] is not None]
    if zones:
        lines.append("inside the crosswind zones (RMS): " + "; ".join(f"{c} {n} {fmt_m(v)}" for c, n, v in zones))
    sentence = ratio_text(rows)
    if sentence:
        lines.append(sentence)
    return "\n".join(lines)


def run_table2(scenario: Scenario | None = None, controllers=("pd", "pd+dob")) -> list[dict]:
    """Table II on ``paper-ellipse`` (or the given scenario)."""
    from dobdrive.scenarios.config import load_scenario

    return table_rows(scenario or load_scenario("paper-ellipse"), controllers)


def ratio_text(rows) -> str | None:
    """The sentence about the paper's claim PD+DOB <= 0.55 PD, when the rows hold both."""
    ratios = [r.get("ratio") for r in rows if "ratio" in r]
    if not ratios:
        return None
    if all(v is not None for v in ratios):
        worst = max(ratios)
        verdict = "holds" if worst <= PAPER_CLAIM_RATIO else "does NOT hold"
        papers = [r.get("paper_ratio") for r in rows if "ratio" in r]
        if all(p is not None for p in papers):  # the paper's Table II points on its ellipse: cite its figure
            cited = ", ".join(f"{p:.2f}" for p in dict.fromkeys(round(p, 2) for p in papers))
            return f"PD+DOB / PD at most {worst:.2f} (paper: {cited}; claim 'PD+DOB <= {PAPER_CLAIM_RATIO} PD' {verdict})."
        return (f"PD+DOB / PD at most {worst:.2f} (the paper has no figure for this road or these points; its claim "
                f"'PD+DOB <= {PAPER_CLAIM_RATIO} PD' {verdict} here).")
    unstable = any(c.get("stable") is False for r in rows if "ratio" in r and r["ratio"] is None
                   for c in r["controllers"].values())
    if unstable:
        return "Some cases are unstable: the paper's claim cannot be checked there (see the cells)."
    return "PD's RMS is 0 in some cases (nothing to follow: a straight road, no wind): no ratio there."
