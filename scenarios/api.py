"""The Python API behind the ``dobdrive`` command: build a case, run it, summarise.

A case is a :class:`scenarios.config.Scenario` plus a controller name.  Set-up
(ZOH, filters, curvature and wind along the path) happens in :func:`build_case`;
:func:`run_case` then runs the deterministic loop of :mod:`agent.sim`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.controllers import CDOBController, DOBController, PDController, PDGains
from agent.discretize import DiscreteTF, derived_gn_z, published_gn_z, q_cdob_z, q_dob_z
from agent.delay import CurvatureTable, PreviewDOBController, VariableDelayLine, delay_schedule
from agent.filters import DelayLine
from agent.model import steady_cornering
from agent.params import PAPER_TABLE2_RMS_M, get_param_set
from agent.path import EllipsePath, StraightPath, wind_force_along
from agent.sim import LinearPlant, LoopTrace, run_closed_loop
from scenarios.config import Scenario, ScenarioError

WARMUP_S = 60.0  # constant-curvature warm-up for the steady-state start [s]
WARMUP_SETTLED_M = 1e-5  # change of the 1 s mean of y between the last two seconds that counts as settled [m]


def make_path(scenario: Scenario):
    """The path object of a scenario."""
    if scenario.path_kind == "ellipse":
        return EllipsePath(scenario.semi_axis_x_m, scenario.semi_axis_y_m)
    return StraightPath(scenario.straight_length_m)


def nominal_model(scenario: Scenario) -> DiscreteTF:
    """The observers' nominal model G_n(z): published eq. 23, or derived from the parameter set."""
    if scenario.nominal_model == "published":
        return published_gn_z(scenario.sample_time_s)
    params = get_param_set(scenario.params)
    speed = scenario.speed_mps if scenario.nominal_model == "scheduled" else params.nominal_speed_kmh / 3.6
    return derived_gn_z(params, speed, params.nominal_mass_kg, scenario.sample_time_s)


def schedule_controller(controller, scenario: Scenario, grid) -> None:
    """Precompute the controller's speed-dependent models on ``grid`` (SUMO host, speed set by traffic)."""
    if isinstance(controller, PreviewDOBController):
        controller.set_schedule(grid)
    elif isinstance(controller, (DOBController, CDOBController)) and scenario.nominal_model == "scheduled":
        params = get_param_set(scenario.params)
        controller.set_schedule(grid, [derived_gn_z(params, v, params.nominal_mass_kg, scenario.sample_time_s)
                                       for v in grid.speeds])


def make_controller(scenario: Scenario, controller: str | None = None):
    """Controller object for ``controller`` (default: the scenario's)."""
    name = controller or scenario.controller
    dt = scenario.sample_time_s
    pd = PDController(PDGains(scenario.kp, scenario.kd, scenario.pd_form), dt)
    if name == "pd":
        return pd
    if name == "pd+dob":
        return DOBController(pd, nominal_model(scenario), q_dob_z(dt))
    if name == "pd+cdob":
        return CDOBController(pd, nominal_model(scenario), q_cdob_z(dt))
    if name == "pd+pdob":
        return PreviewDOBController(
            get_param_set(scenario.params), scenario.speed_mps, CurvatureTable(make_path(scenario)), dt,
            kp=scenario.pdob_kp, kd=scenario.pdob_kd,
            q_bandwidth_rps=scenario.pdob_q_bandwidth_rps, learn_rate=scenario.pdob_learn_rate,
            identifier_kwargs={
                "amplitude_rad": scenario.dither_rad,
                "max_delay_steps": int(round(scenario.identification_max_s / dt)),
            },
        )
    raise ScenarioError(f"controller: unknown controller {name!r} (allowed: pd, pd+dob, pd+cdob, pd+pdob)")


def make_actuator_delay(scenario: Scenario):
    """The CAN delay line in the steering path: fixed, or varying per ``delay_profile``."""
    if scenario.delay_profile == "constant":
        return DelayLine(scenario.actuator_delay_steps)
    dt = scenario.sample_time_s
    schedule = delay_schedule(
        scenario.delay_profile,
        scenario.actuator_delay_steps,
        int(round(scenario.actuator_delay_max_s / dt)),
        max(1, int(round(scenario.delay_period_s / dt))),
        scenario.steps,
        int(scenario.delay_seed),
    )
    return VariableDelayLine(schedule)


@dataclass
class CaseSetup:
    """Everything a run needs, computed once before the loop."""

    scenario: Scenario
    controller_name: str
    plant: LinearPlant
    controller: object
    arc_length_m: np.ndarray
    curvature_1pm: np.ndarray
    wind_force_n: np.ndarray
    reference_m: np.ndarray | None = None


def build_case(scenario: Scenario, controller: str | None = None, reference_m=None) -> CaseSetup:
    """Discretise the plant, build the controller and the per-step input sequences."""
    params = get_param_set(scenario.params)
    dt = scenario.sample_time_s
    plant = LinearPlant.path_frame(
        params, scenario.speed_mps, scenario.mass_kg, dt, scenario.wind_arm_m, scenario.friction
    )
    path = make_path(scenario)
    arc = np.arange(scenario.steps) * dt * scenario.speed_mps
    lap = path.length_m if path.closed else None
    curvature = path.curvature_at(arc)
    wind = wind_force_along(scenario.crosswind, arc, lap)
    return CaseSetup(
        scenario, controller or scenario.controller, plant, make_controller(scenario, controller),
        arc, curvature, wind, None if reference_m is None else np.asarray(reference_m, dtype=float),
    )


@dataclass
class CaseResult:
    """One run: the time series (numpy arrays) and the summary.

    ``summary`` holds ``stable``, ``rms_lateral_m``, ``max_lateral_m`` (None when
    unstable), ``unstable_at_s``, ``steps``, ``wall_s`` and the case parameters.
    """

    scenario: Scenario
    controller: str
    trace: LoopTrace
    arc_length_m: np.ndarray
    summary: dict = field(default_factory=dict)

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
    def stable(self) -> bool:
        """False if the run diverged."""
        return self.trace.stable

    @property
    def rms_lateral_m(self) -> float | None:
        """RMS lateral deviation over every sample [m], None if unstable."""
        return self.summary["rms_lateral_m"]

    def describe(self) -> str:
        """One line for humans."""
        s = self.summary
        head = f"{self.scenario.name} {self.controller} V={s['speed_kmh']:g} km/h m={s['mass_kg']:g} kg"
        if not s["stable"]:
            return f"{head}: unstable at t = {s['unstable_at_s']:.2f} s"
        return f"{head}: RMS {s['rms_lateral_m']:.4f} m, max {s['max_lateral_m']:.4f} m"


def steady_start(setup: CaseSetup, actuator, sensor: DelayLine):
    """Warm the loop up on a constant-curvature arc; return the plant state to start from.

    The vehicle starts in steady cornering for the start curvature (on the path),
    the actuator delay line full of the steady steering angle; the whole loop then
    drives the arc for ``WARMUP_S`` so controller and observer states settle.  If
    the warm-up diverges (an unstable loop, a drifting observer) it is discarded
    and the run starts from the open-loop steady state instead.
    """
    scenario = setup.scenario
    params = get_param_set(scenario.params)
    dt = scenario.sample_time_s
    rho0 = float(setup.curvature_1pm[0])
    s0 = float(setup.arc_length_m[0])
    state, steering = steady_cornering(params, scenario.speed_mps, scenario.mass_kg, rho0)
    steps = int(round(WARMUP_S / dt))

    def fresh():
        setup.controller.warm_start(steering, rho0, s0)
        actuator.reset(steering)
        sensor.fill([(0.0, s0 - scenario.speed_mps * dt * (sensor.steps - i)) for i in range(sensor.steps)])

    fresh()
    warm = run_closed_loop(
        setup.plant, setup.controller, np.full(steps, rho0), np.zeros(steps), dt,
        actuator_delay=actuator, sensor_delay=sensor,
        divergence_limit_m=scenario.divergence_limit_m, initial_state=tuple(state),
        arc_length_m=s0 + scenario.speed_mps * dt * (np.arange(steps) - steps),
    )
    second = int(round(1.0 / dt))
    y = warm.lateral_deviation_m
    if warm.stable:
        settled = abs(np.mean(y[-second:]) - np.mean(y[-2 * second:-second])) < WARMUP_SETTLED_M
        start = warm.final_state, "steady state (settled)" if settled else f"after a {WARMUP_S:g} s warm-up (still settling)"
    else:
        fresh()
        start = tuple(state), f"open-loop steady state (the warm-up diverged at t = {warm.unstable_at_s:.2f} s)"
    setup.controller.end_warm_start()
    if hasattr(actuator, "rewind"):
        actuator.rewind()
    return start


def run_case(scenario: Scenario, controller: str | None = None, reference_m=None, net_dir=None,
             traffic_every: int = 0) -> CaseResult:
    """Run one case and summarise it.

    Parameters
    ----------
    scenario : Scenario
        The case (use :meth:`Scenario.with_overrides` to change parameters).
        ``scenario.host`` chooses the runner: ``none`` (this module's loop) or
        ``sumo`` (:func:`scenarios.sumo_host.run_case_sumo`).
    controller : str, optional
        ``pd``, ``pd+dob``, ``pd+cdob`` or ``pd+pdob``; default the scenario's.
    reference_m : array_like, optional
        Lateral reference r_k [m] per sample (default 0: follow the path; host none only).
    net_dir : path, optional
        A prebuilt SUMO network folder (default: the cache, built when needed).
    traffic_every : int
        SUMO host: record the other vehicles every this many samples (0: not at all).
    """
    if scenario.host == "sumo":
        if reference_m is not None:
            raise ScenarioError("reference_m: a lateral reference is supported without SUMO only (host = none)")
        from scenarios.sumo_host import run_case_sumo

        return run_case_sumo(scenario, controller, net_files=net_dir, traffic_every=traffic_every)
    if scenario.plant == "nonlinear":
        raise ScenarioError("plant: the nonlinear global plant needs a world (host = sumo); use plant = linear")
    wall0 = time.perf_counter()
    setup = build_case(scenario, controller, reference_m)
    actuator = make_actuator_delay(scenario)
    sensor = DelayLine(scenario.sensor_delay_steps)
    initial_state = None
    start_note = "rest"
    if scenario.start == "steady-state":
        initial_state, start_note = steady_start(setup, actuator, sensor)
    else:
        setup.controller.reset()
    trace = run_closed_loop(
        setup.plant, setup.controller, setup.curvature_1pm, setup.wind_force_n, scenario.sample_time_s,
        reference_m=setup.reference_m, actuator_delay=actuator, sensor_delay=sensor,
        divergence_limit_m=scenario.divergence_limit_m, initial_state=initial_state,
        arc_length_m=setup.arc_length_m,
    )
    summary = summarise(
        scenario, setup.controller_name, trace, start_note=start_note, wall_s=time.perf_counter() - wall0,
        host="none", plant="linear", wind_force_n=setup.wind_force_n, unstable_at_s=trace.unstable_at_s,
        event=trace.extra.get("event"),
    )
    return CaseResult(scenario, setup.controller_name, trace, setup.arc_length_m[: trace.steps], summary)


def summarise(scenario: Scenario, controller_name: str, trace: LoopTrace, *, start_note: str, wall_s: float,
              host: str, plant: str, wind_force_n, unstable_at_s, event, **extra) -> dict:
    """The summary of a run, the same keys for every runner (``extra`` adds host-specific ones).

    RMS and maximum are None when the run was not stable: a table never shows a NaN.
    """
    y = trace.lateral_deviation_m
    stable = trace.stable
    wind = np.asarray(wind_force_n)
    return {
        "scenario": scenario.name,
        "controller": controller_name,
        "params": scenario.params,
        "pd_form": scenario.pd_form,
        "speed_kmh": scenario.speed_kmh,
        "mass_kg": scenario.mass_kg,
        "actuator_delay_s": scenario.actuator_delay_s,
        "delay_profile": scenario.delay_profile,
        "sensor_delay_s": scenario.sensor_delay_s,
        "wind_n": float(np.max(np.abs(wind))) if wind.size else 0.0,
        "start": start_note,
        "host": host,
        "plant": plant,
        "stable": stable,
        "unstable_at_s": unstable_at_s,
        "event": event,
        "rms_lateral_m": float(np.sqrt(np.mean(y * y))) if stable and y.size else None,
        "max_lateral_m": float(np.max(np.abs(y))) if stable and y.size else None,
        "steps": trace.steps,
        "loop_wall_s": trace.wall_s,
        "wall_s": wall_s,
        **extra,
    }


def run_cases(scenario: Scenario, controllers=("pd", "pd+dob"), net_dir=None) -> list[CaseResult]:
    """Run every operating point of ``scenario.cases`` with each controller."""
    return [run_case(case, name, net_dir=net_dir) for case in scenario.case_scenarios() for name in controllers]


def table2_rows(scenario: Scenario, net_dir=None, record_dir=None) -> list[dict]:
    """Table II: PD and PD+DOB RMS at each case, beside the paper's values.

    With ``record_dir`` each case is also written to ``record_dir/table2_<case>.rrd``.
    """
    rows = []
    names = [c.name for c in scenario.cases] or [scenario.name]
    for name, case in zip(names, scenario.case_scenarios()):
        every = 5 if record_dir else 0
        pd = run_case(case, "pd", net_dir=net_dir, traffic_every=every)
        dob = run_case(case, "pd+dob", net_dir=net_dir, traffic_every=every)
        if record_dir:
            from scenarios.recording import write_recording

            write_recording([pd, dob], Path(record_dir) / f"table2_{name}.rrd")
        paper = PAPER_TABLE2_RMS_M.get((case.speed_kmh, case.mass_kg), (None, None))
        ratio = (
            dob.rms_lateral_m / pd.rms_lateral_m if pd.stable and dob.stable and pd.rms_lateral_m else None
        )
        rows.append(
            {
                "corner": name,
                "speed_kmh": case.speed_kmh,
                "mass_kg": case.mass_kg,
                "pd_rms_m": pd.rms_lateral_m,
                "pd_dob_rms_m": dob.rms_lateral_m,
                "ratio": ratio,
                "pd_stable": pd.stable,
                "pd_dob_stable": dob.stable,
                "pd_unstable_at_s": pd.summary["unstable_at_s"],
                "pd_dob_unstable_at_s": dob.summary["unstable_at_s"],
                "paper_pd_rms_m": paper[0],
                "paper_pd_dob_rms_m": paper[1],
                "paper_ratio": paper[1] / paper[0] if paper[0] else None,
                "host": pd.summary["host"],
                "plant": pd.summary["plant"],
            }
        )
    return rows


def run_table2(scenario: Scenario | None = None) -> list[dict]:
    """Table II on ``paper-ellipse`` (or the given scenario)."""
    from scenarios.config import load_scenario

    return table2_rows(scenario or load_scenario("paper-ellipse"))
