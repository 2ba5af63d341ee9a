"""The one closed loop, for every host: measure -> control -> integrate -> move -> step -> record.

Every sample k:

1. measure   -- the host gives the ego's arc length s, lateral offset e, heading
   error dpsi and y = e + l_s sin(dpsi) (eq. 1), and the crosswind where the car
   is.  Without a world (:class:`NoHost`) it reads the linear plant's path-frame
   state, or projects a global plant's pose on the road; the SUMO host
   (:class:`dobdrive.agent.sumo_host.SumoHost`) projects the pose SUMO reports on the lane.
2. control   -- the measurement passes the sensor's CAN delay, the controller
   returns a steering command, which passes the actuator's CAN delay.
3. integrate -- the plant advances one sample at the host's speed (constant, or
   the ACC's in traffic).
4. move, 5. step -- the host places the ego where the plant is and advances its world.
6. record    -- plain lists of a block of samples, then numpy blocks: a run's summary is accumulated
   online (exact RMS and maximum), live sinks (a recording, a trace file) see every sample in blocks, and
   memory holds only the last ``trace_tail`` samples (:class:`Trace`), so a run of a day fits.

The stages of a sample are built once per run in :mod:`dobdrive.agent.engine_stages`; the trace is
:mod:`dobdrive.agent.trace`, the host without a world and what every host judges alike (leaving the road,
the road's end) :mod:`dobdrive.agent.road_host`, the outcome :mod:`dobdrive.agent.outcome`.

The parts meet through the protocols of :mod:`dobdrive.agent.protocols` (Controller, Plant,
Host, Sink), the types of :class:`Case`; a controller's optional hooks are those of
:data:`dobdrive.agent.controllers.contract.HOOKS`.

The run's outcome is a result, never an exception: ``ok``, ``unstable`` (|y|
beyond the limit or not finite), ``left the road``, ``interrupted`` (Ctrl-C,
SIGTERM) or ``controller error`` (the controller raised or returned something
that is not a finite number), each with its event text and time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dobdrive.agent.controllers.contract import ControllerContext, Measurement, hooks_of
from dobdrive.agent.delay import VariableDelayLine
# the stages of a sample, attributes of the engine too (_checked_command: what step 2 checks a command with)
from dobdrive.agent.engine_stages import (_checked_command, _control_stage, _grip_stage, _record_stage, _Stop,
                                          _world_stage)
from dobdrive.agent.filters import DelayLine
from dobdrive.agent.model import steady_cornering
from dobdrive.agent.outcome import Outcome
from dobdrive.agent.plants import PathFramePlant
from dobdrive.agent.protocols import Controller, Host, Plant, Sink
from dobdrive.agent.road import LeadInRoad, Road
from dobdrive.agent.road_host import (OFF_ROAD_CONFIRM_STEPS, OPEN_ROAD_END_MARGIN_M, NoHost, OffRoadWatch, road_end_m,
                                      road_end_note)
from dobdrive.agent.sensors import Sensor
from dobdrive.agent.status import RunStatus
from dobdrive.agent.trace import TRACE_BLOCK_SAMPLES, TRACE_TAIL_SAMPLES, Trace, pose_on_road

__all__ = ["Case", "Trace", "Outcome", "NoHost", "OffRoadWatch", "Sinks", "run", "road_end_note", "pose_on_road",
           "WARMUP_S", "STATUSES", "OFF_ROAD_CONFIRM_STEPS", "OPEN_ROAD_END_MARGIN_M", "road_end_m",
           "TRACE_TAIL_SAMPLES", "TRACE_BLOCK_SAMPLES"]

WARMUP_S = 60.0  # constant-curvature warm-up of a steady-state start [s]
WARMUP_SETTLED_M = 1e-5  # change of the 1 s mean of y between the last two seconds that counts as settled [m]
STATUSES = tuple(status.value for status in RunStatus if status is not RunStatus.ERROR)  # a run's statuses


@dataclass
class Case:
    """Everything one run needs, assembled before the loop (``dobdrive.scenarios.api.build_case`` does it from a
    scenario).

    Attributes
    ----------
    controller : Controller
        A controller of the contract (:mod:`dobdrive.agent.controllers.contract`,
        :class:`dobdrive.agent.protocols.Controller`).
    controller_label : str
        Its name in tables and recordings.
    context : ControllerContext
        What the controller was built with (its ``road`` includes the lead-in arc of a steady start).
    road : Road
        The real road.
    plant : Plant
        PathFramePlant, GlobalSingleTrack or a plant of your own (:class:`dobdrive.agent.protocols.Plant`).
    host : Host
        NoHost, SumoHost (:class:`dobdrive.agent.protocols.Host`).
    steps : int
        Recorded samples.
    actuator_delay, sensor_delay : DelayLine or VariableDelayLine
        CAN delays [samples].
    divergence_limit_m : float
        |y| beyond this ends the run as unstable [m].
    start : str
        ``rest`` (zero state at s = 0) or ``steady-state`` (steady cornering, warmed up).
    lead_in_steps : int
        Steady start with a world: samples driven in the world before t = 0 (not recorded).
    warmup_plant : PathFramePlant or None
        The path-frame model the steady start warms up on (on the lead-in arc).
    reference_m : sequence of float or None
        Lateral reference per recorded sample [m] (None: 0, follow the road).
    sink : Sink or None
        A live recorder (:class:`dobdrive.agent.protocols.Sink`): ``sink.start(case)``,
        ``sink.samples(trace, start, stop)`` every ``sink.block``
        samples (it reads them with ``trace.window``), ``sink.finish()``; optionally ``sink.unsent_from()``,
        the first sample it has not sent yet (the trace keeps the samples until it has).
    realtime_factor : float or None
        Pace the recorded samples to the wall clock (1.0: real time).
    traffic_every : int
        Record the other vehicles every this many samples (0: never).
    start_offset_m : float
        A lateral step at t = 0: the car starts this far to the left of where
        ``start`` puts it [m] (the controller is not told).
    sensor : dobdrive.agent.sensors.Sensor or None
        What the controller measures (noise, bias, update rate, dropouts); None: the truth.
    friction : float
        The road's friction coefficient mu (recorded).
    friction_at : callable or None
        ``friction_at(s) -> mu`` where friction zones lie on the road: handed to a plant with a grip limit
        (``plant.set_friction``) every sample.
    trace_tail : int or None
        Samples the trace keeps in memory (the last ones; None: all).  The
        summary is computed over every sample either way.
    slow_speed_mps : float
        Samples below this speed count as slowed by traffic [m/s].
    """

    controller: Controller
    controller_label: str
    context: ControllerContext
    road: Road
    plant: Plant
    host: Host
    steps: int
    actuator_delay: DelayLine | VariableDelayLine
    sensor_delay: DelayLine | VariableDelayLine
    divergence_limit_m: float = 10.0
    start: str = "rest"
    lead_in_steps: int = 0
    warmup_plant: PathFramePlant | None = None
    reference_m: Sequence[float] | None = None
    sink: Sink | None = None
    realtime_factor: float | None = None
    traffic_every: int = 0
    start_offset_m: float = 0.0
    trace_tail: int | None = TRACE_TAIL_SAMPLES
    slow_speed_mps: float = 0.0
    sensor: Sensor | None = None
    friction: float = 1.0
    friction_at: Callable[[float], float] | None = None

    @property
    def dt(self) -> float:
        return self.context.sample_time_s

    @property
    def speed_mps(self) -> float:
        return self.context.nominal_speed_mps





def _warm_start(case: Case, s_start: float) -> tuple[tuple, str]:
    """Warm the loop up on a constant-curvature arc ending at ``s_start``; ((the path-frame state, the front-wheel
    angle) to start from, how it started).

    The car starts in steady cornering for the curvature at ``s_start`` (on the
    path), the actuator delay line full of the steady steering angle; the whole
    loop then drives the arc for ``WARMUP_S`` so controller and observer states
    settle.  If the warm-up diverges (an unstable loop, a drifting observer) it
    is discarded and the run starts from the open-loop steady state instead.
    """
    plant = case.warmup_plant
    dt = case.dt
    speed = case.speed_mps
    params = case.context.vehicle
    rho0 = float(case.road.curvature_at(float(s_start)))
    state, steering = steady_cornering(params, speed, plant.virtual_mass_kg, rho0)
    steps = int(round(WARMUP_S / dt))
    s_begin = s_start - steps * speed * dt
    controller = case.controller
    actuator, sensor = case.actuator_delay, case.sensor_delay
    dpsi0 = float(state[2])
    e0 = -params.preview_distance_m * math.sin(dpsi0)

    def fresh():
        hook = hooks_of(controller).warm_start
        if hook is not None:
            hook(steering, rho0)
        else:
            controller.reset()
        actuator.reset(steering)
        n = getattr(sensor, "steps", 0)
        if n:
            sensor.fill([Measurement(-(WARMUP_S + (n - i) * dt), 0.0, e0, dpsi0, s_begin - speed * dt * (n - i), speed)
                         for i in range(n)])

    fresh()
    plant.road = LeadInRoad(case.road, s_start, rho0)
    plant.start_at(state, s_begin, steering_rad=steering)
    warm = Case(controller, case.controller_label, case.context, plant.road, plant, NoHost(plant.road),
                steps, actuator, sensor, case.divergence_limit_m,
                sensor=case.sensor.for_stream("warm-up") if case.sensor is not None else None)
    warm.host.open(plant)
    trace, outcome = _loop(warm, steps, 0, time_offset_s=-WARMUP_S - case.lead_in_steps * dt)
    trace.finish()
    if outcome.status == RunStatus.OK:
        second = int(round(1.0 / dt))
        y = trace.lateral_deviation_m
        settled = abs(np.mean(y[-second:]) - np.mean(y[-2 * second:-second])) < WARMUP_SETTLED_M
        start = (tuple(plant.state), plant.steering_angle_rad), ("steady state (settled)" if settled
                                                                 else f"after a {WARMUP_S:g} s warm-up (still settling)")
    elif outcome.status == RunStatus.INTERRUPTED:
        raise KeyboardInterrupt
    else:
        fresh()
        reason = outcome.event or outcome.status
        start = (tuple(state), steering), f"open-loop steady state (the warm-up ended: {reason})"
    if hasattr(actuator, "rewind"):
        actuator.rewind()
    return start


def run(case: Case) -> tuple[Trace, Outcome, str]:
    """Run a case: (trace of the recorded samples, outcome, how it started).

    The controller, plant, host and delay lines are used as they are; a rest
    start resets the controller, a steady-state start warms the loop up first.
    """
    dt = case.dt
    lead = case.lead_in_steps
    s_start = -lead * dt * case.speed_mps
    angle = 0.0
    if case.sensor is not None:
        case.sensor.reset()
    if case.start == "steady-state":
        (path_state, angle), start_note = _warm_start(case, s_start)
        if lead:
            start_note += f", then {lead * dt:g} s in the world before t = 0"
    else:
        case.controller.reset()
        if getattr(case.sensor_delay, "steps", 0):  # before t = 0 the sensor reported the car at rest at the start
            case.sensor_delay.reset(Measurement(0.0, 0.0, 0.0, 0.0, 0.0, case.speed_mps))
        path_state, start_note = (0.0, 0.0, 0.0, 0.0), "rest"
    if case.start_offset_m:
        beta, yaw_rate, dpsi, y = path_state
        path_state = (beta, yaw_rate, dpsi, y + case.start_offset_m)
        start_note += f", {case.start_offset_m:+g} m lateral offset step"
    track, origin = case.host.placement()
    case.plant.start_at(path_state, s_start, track, origin, steering_rad=angle)
    if case.sink is not None:
        case.sink.start(case)
    case.host.open(case.plant)
    try:
        trace, outcome = _loop(case, case.steps, lead)
    finally:
        case.host.close()
    trace.finish(case.road)
    return trace, outcome, start_note


class Sinks:
    """Several live sinks as one: each is fed when its own ``block`` of samples is full."""

    def __init__(self, sinks) -> None:
        self.sinks = [s for s in sinks if s is not None]
        self.block = min((int(s.block) for s in self.sinks), default=0)
        self._sent = [0] * len(self.sinks)

    def start(self, case) -> None:
        for sink in self.sinks:
            sink.start(case)
        self.block = min((int(s.block) for s in self.sinks), default=0)
        self._sent = [0] * len(self.sinks)

    def samples(self, trace, start: int, stop: int) -> None:
        for i, sink in enumerate(self.sinks):
            if stop - self._sent[i] >= sink.block:
                sink.samples(trace, self._sent[i], stop)
                self._sent[i] = stop

    def flush(self, trace) -> None:
        for i, sink in enumerate(self.sinks):
            if trace.n > self._sent[i]:
                sink.samples(trace, self._sent[i], trace.n)
                self._sent[i] = trace.n

    def finish(self) -> None:
        for sink in self.sinks:
            if hasattr(sink, "finish"):
                sink.finish()

    def unsent_from(self) -> int:
        """The first sample some sink has not taken yet (the trace keeps it until then)."""
        return min((min(sent, sink.unsent_from()) if hasattr(sink, "unsent_from") else sent
                    for sink, sent in zip(self.sinks, self._sent)), default=2**62)




def _ended_early(k: int, t: float, y: float, limit: float, host) -> Outcome:
    """Step 1 says stop: |y| beyond the limit (or not finite), else the host's event (left the road, road's end)."""
    if not (-limit <= y <= limit):
        return Outcome(RunStatus.UNSTABLE, f"diverged in the lead-in at t = {t:.2f} s" if k < 0
                       else f"unstable at t = {t:.2f} s", t)
    return host.event


def _loop(case: Case, steps: int, lead: int, time_offset_s: float = 0.0) -> tuple[Trace, Outcome]:
    """The loop itself: ``lead`` unrecorded samples (k < 0), then ``steps`` recorded ones, each the module's steps."""
    dt, host, plant, limit, mu = case.dt, case.host, case.plant, float(case.divergence_limit_m), case.friction
    hooks = hooks_of(case.controller)  # looked up once for the run (contract.HOOKS)
    measure, plant_step, grip = host.measure, plant.step, _grip_stage(case)
    control = _control_stage(case, hooks, time_offset_s)
    delay = None if type(case.actuator_delay) is DelayLine and case.actuator_delay.steps == 0 else case.actuator_delay.step
    advance = _world_stage(host, plant)
    trace, record, close = _record_stage(case, hooks, steps)
    speed, static_speed, k, outcome = case.speed_mps, max(0.1, case.speed_mps), -lead, Outcome()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        for k in range(-lead, steps):
            t = k * dt
            s, e, dpsi, y, wind, pose = measure(plant, t)  # 1. measure
            if not (-limit <= y <= limit) or host.event is not None:
                outcome = _ended_early(k, t, y, limit, host)
                break
            command, y_m = control(k, t, s, e, dpsi, y, speed)  # 2. control
            steering = delay(command) if delay is not None else command  # the actuator's CAN delay
            if grip is not None:
                mu = grip(s)
            if advance is None:  # 3. integrate: no world to move or step, the speed constant (>= 0.1 m/s)
                plant_step(steering, wind, static_speed, speed)
                speed_next = speed
            else:  # 3. integrate, 4. move, 5. step
                speed_next = advance(steering, wind, speed)
            if k >= 0:  # 6. record
                record(k, s, e, dpsi, y, y_m, steering, command, speed, wind, mu, pose)
            speed = speed_next
        else:
            k = steps
    except _Stop as stop:  # the controller failed: a result
        outcome = stop.outcome
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: keep what was simulated
        outcome = Outcome(RunStatus.INTERRUPTED, f"interrupted at t = {max(k, 0) * dt:.2f} s", max(k, 0) * dt)
    trace.extra["loop_wall_s"] = time.perf_counter() - wall0
    trace.extra["loop_cpu_s"] = time.process_time() - cpu0  # (benchmarks: not inflated by other processes)
    close(k)
    return trace, outcome
