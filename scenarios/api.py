"""The Python API behind the ``dobdrive`` command: a scenario and a controller in, a run's result out.

:func:`build_case` assembles the engine's parts from a :class:`dobdrive.scenarios.config.Scenario`
(road, plant, host, controller, CAN delays, start; each made in :mod:`dobdrive.scenarios.case_parts`),
:func:`run_case` runs the one loop of :mod:`dobdrive.agent.engine` and summarises it
(:mod:`dobdrive.scenarios.summary`). The paper's Table II (every controller at
every operating point) is :mod:`dobdrive.scenarios.studies.table2`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dobdrive.agent.engine import TRACE_TAIL_SAMPLES, Case, Outcome, Trace, run
from dobdrive.agent.errors import RunInterrupted, ScenarioError, given
from dobdrive.agent.filters import DelayLine
from dobdrive.agent.params import GRAVITY_MPS2, KMH_PER_MPS
from dobdrive.agent.status import FAILED, RunStatus
from dobdrive.scenarios.case_parts import (
    _actuator_delay,
    _sensor,
    case_host,
    case_plants,
    checked_road,
    controller_class,
    controller_context,
    friction_along,
    make_road,
    plant_kind_of,
    scenario_controller,
)
from dobdrive.scenarios.config import Scenario
from dobdrive.scenarios.summary import fmt_m, summarise

__all__ = [
    "BuiltCase",
    "CaseResult",
    "make_road",
    "controller_class",
    "build_case",
    "run_case",
    "run_cases",
    "summarise",
    "case_warnings",
    "finished",
]

DEFAULT_PARAMS = "eq21"  # the parameter set a run line does not name
SLOWED_FRACTION_OF_SET_SPEED = 0.98
KINK_WARNING_RAD = np.radians(1.0)  # a kink in the lane this sharp is a warning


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

    ``shared``: a dict kept for the cases of one scenario (its controllers), which then share one road,
    controller context, plant, host, delay lines and sensor, made by the first: for the batched sweep, which
    only reads them.  Cases built so must never
    be run by the engine (they would step the same plant).
    """
    _check_host_options(scenario, net_dir, gui, screenshot)
    reused = shared is not None and "road" in shared  # the scenario's other controllers: its parts made once
    if reused:
        road, (lead, context) = shared["road"], shared["context"]
    else:
        road = checked_road(scenario, road)
        lead, context = controller_context(scenario, road)
    spec, instance = scenario_controller(scenario, controller, context)
    plant_kind = plant_kind_of(scenario)
    plant, warmup = case_plants(scenario, plant_kind, road, shared)
    host, world = case_host(scenario, road, shared, net_dir=net_dir, traffic_every=traffic_every, gui=gui,
                            progress=progress, screenshot=screenshot)
    if reused:
        actuator_delay, sensor_delay, sensor, friction = shared["signals"]
    else:
        actuator_delay, sensor_delay = _actuator_delay(scenario), DelayLine(scenario.sensor_delay_steps)
        sensor, friction = _sensor(scenario), friction_along(scenario, road)
    if shared is not None:  # the first case of a scenario leaves its parts (read only) to the others
        shared.setdefault("plant", plant)
        shared.setdefault("host", host)
        shared.setdefault("road", road)
        shared.setdefault("context", (lead, context))
        shared.setdefault("signals", (actuator_delay, sensor_delay, sensor, friction))
    reference_m = _reference_samples(reference_m, scenario.steps)
    case = Case(instance, spec.label, context, road, plant, host, scenario.steps, actuator_delay, sensor_delay,
                scenario.divergence_limit_m, scenario.start, lead, warmup, reference_m, sink, realtime_factor,
                traffic_every, scenario.start_offset_m, trace_tail, SLOWED_FRACTION_OF_SET_SPEED * scenario.speed_mps,
                sensor, scenario.friction, friction)
    return BuiltCase(case, spec, plant_kind, case_warnings(scenario, road) if warnings else [], world)


def _check_host_options(scenario: Scenario, net_dir, gui: bool, screenshot) -> None:
    """:class:`ScenarioError` for an option of :func:`build_case` that the scenario's host does not take (a
    prebuilt network, sumo-gui and its screenshot are the SUMO host's)."""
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


def _reference_samples(reference_m, steps: int) -> list[float] | None:
    """The lateral reference [m] of every sample as floats (None: follow the road); :class:`ScenarioError` when
    it has fewer than the run's ``steps`` samples."""
    if reference_m is None:
        return None
    reference_m = [float(v) for v in np.asarray(reference_m, dtype=float)]
    if len(reference_m) < steps:
        raise ScenarioError(f"reference_m: needs {steps} samples (got {len(reference_m)})")
    return reference_m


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


