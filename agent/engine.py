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
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dobdrive.agent.controllers.contract import ControllerContext, Measurement, hooks_of
from dobdrive.agent.delay import VariableDelayLine
from dobdrive.agent.filters import DelayLine
from dobdrive.agent.model import steady_cornering
from dobdrive.agent.plants import PathFramePlant
from dobdrive.agent.protocols import Controller, Host, Plant, Sink
from dobdrive.agent.road import LeadInRoad, Road, ZonesAlongRoad, zones_along
from dobdrive.agent.sensors import Sensor
from dobdrive.agent.stats import RunStatistics
from dobdrive.agent.status import DIVERGED, RunStatus

__all__ = ["Case", "Trace", "Outcome", "NoHost", "OffRoadWatch", "Sinks", "run", "road_end_note", "pose_on_road",
           "WARMUP_S", "STATUSES", "OFF_ROAD_CONFIRM_STEPS", "OPEN_ROAD_END_MARGIN_M", "road_end_m",
           "TRACE_TAIL_SAMPLES", "TRACE_BLOCK_SAMPLES"]

WARMUP_S = 60.0  # constant-curvature warm-up of a steady-state start [s]
WARMUP_SETTLED_M = 1e-5  # change of the 1 s mean of y between the last two seconds that counts as settled [m]
STATUSES = tuple(status.value for status in RunStatus if status is not RunStatus.ERROR)  # a run's statuses
TRACE_TAIL_SAMPLES = 60_000  # samples a run keeps in memory by default: 10 min at 10 ms (every sample streams on)
TRACE_BLOCK_SAMPLES = 8192  # samples the loop writes into plain lists before they become arrays (a run of up to
#                             82 s at 10 ms is one block: converted once, after the loop, as it always was)
_FINITE = 1e300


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


@dataclass
class Outcome:
    """How a run ended."""

    status: RunStatus = RunStatus.OK
    event: str | None = None  # the sentence for humans ("unstable at t = 3.14 s")
    at_s: float | None = None  # when it ended early [s] (negative: in the lead-in)
    details: str | None = None  # the traceback of a controller that raised
    note: str | None = None  # a remark that is not a failure ("the route ended at t = ...")

    @property
    def stable(self) -> bool | None:
        """True when the run went to its end, False when it diverged or left the road, None when
        it was interrupted or the controller failed (nothing is known about stability then)."""
        if self.status == RunStatus.OK:
            return True
        if self.status in DIVERGED:
            return False
        return None


class Trace:
    """The recorded samples of one run: every sample passes through, the last ``tail`` stay in memory.

    While the run goes, the loop writes each channel into a Python list of
    ``block_len`` samples; a full block becomes numpy arrays (:meth:`seal`),
    joins the run's online statistics (:attr:`stats`: RMS and maximum, exact)
    and is kept while it is within the last ``tail`` samples, or while a live
    sink still needs it (``keep_from``).  Sinks read any retained span with
    :meth:`window` (absolute sample numbers).  :meth:`finish` leaves numpy
    arrays of the retained tail on the channel attributes: samples
    ``first .. steps - 1`` (everything, ``first == 0``, when the run had at
    most ``tail`` samples or ``tail`` is None).
    """

    CHANNELS = ("lateral_deviation_m", "lateral_offset_m", "heading_error_rad", "arc_length_m", "steering_rad",
                "command_rad", "observer_estimate", "delay_estimate_s", "speed_mps", "wind_force_n",
                "yaw_rate_rps", "front_wheel_angle_rad", "measured_lateral_deviation_m", "friction")
    POSE = ("pose_x", "pose_y", "pose_heading")

    def __init__(self, steps: int, dt: float, world_pose: bool, tail: int | None = None,
                 slow_speed_mps: float = 0.0) -> None:
        self.dt = dt
        self.planned = steps
        self.n = 0
        self.tail = None if tail is None else max(1, int(tail))
        self.block_len = max(1, min(int(steps), TRACE_BLOCK_SAMPLES))
        self.names = self.CHANNELS + (self.POSE if world_pose else ())
        for name in self.names:
            setattr(self, name, [0.0] * self.block_len)
        if not world_pose:
            self.pose_x = self.pose_y = self.pose_heading = None
        self.base = 0  # the sample at position 0 of the lists
        self.first = 0  # the first sample kept
        self._blocks: list[tuple[int, dict]] = []  # sealed blocks still kept: (first sample, {channel: array})
        self.traffic: list = []  # (sample, other vehicles) snapshots, kept like the samples
        self.stats = RunStatistics(slow_speed_mps)
        self.keep_from = None  # callable: the first sample a sink has not taken yet (kept until it has)
        self.finished = False
        self.curvature_1pm = None
        self.extra: dict = {}

    @property
    def steps(self) -> int:
        """Samples actually simulated."""
        return self.n

    @property
    def kept(self) -> int:
        """Samples held in memory after :meth:`finish` (``steps - first``)."""
        return self.n - self.first

    @property
    def time_s(self) -> np.ndarray:
        return (self.first + np.arange(self.kept)) * self.dt

    def seal(self) -> None:
        """Samples ``base .. n - 1`` (in the lists) become a block: arrays, statistics; old blocks are dropped."""
        count = self.n - self.base
        if count <= 0:
            return
        arrays = {name: np.fromiter(getattr(self, name), float, count) for name in self.names}
        self.stats.add(arrays["lateral_deviation_m"], arrays["wind_force_n"], arrays["speed_mps"],
                       arrays["measured_lateral_deviation_m"],
                       {name: arrays[name] for name in ("command_rad", "front_wheel_angle_rad")})
        self._blocks.append((self.base, arrays))
        self.base = self.n
        self._drop()

    def _drop(self) -> None:
        if self.tail is None:
            return
        keep = self.n - self.tail
        if self.keep_from is not None:
            keep = min(keep, self.keep_from())
        while self._blocks and self._blocks[0][0] + len(self._blocks[0][1]["lateral_deviation_m"]) <= keep:
            self._blocks.pop(0)
        if self.traffic and self.traffic[0][0] < keep:
            self.traffic = [entry for entry in self.traffic if entry[0] >= keep]
        self.first = max(self.first, self._blocks[0][0] if self._blocks else self.base)

    def window(self, name: str, start: int, stop: int) -> np.ndarray:
        """Samples ``start .. stop - 1`` of a channel (absolute numbers; they must still be kept)."""
        if start < self.first or stop > self.n:
            raise IndexError(f"trace: samples {start}..{stop - 1} of {name} are not kept "
                             f"(kept: {self.first}..{self.n - 1})")
        if self.finished:
            return getattr(self, name)[start - self.first:stop - self.first]
        parts = []
        for begin, arrays in self._blocks:
            values = arrays[name]
            if begin < stop and begin + len(values) > start:
                parts.append(values[max(start, begin) - begin:min(stop, begin + len(values)) - begin])
        if stop > self.base:
            parts.append(np.array(getattr(self, name)[max(start, self.base) - self.base:stop - self.base], dtype=float))
        if not parts:
            return np.zeros(0)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def finish(self, road=None) -> None:
        """Seal what is left; the channels become arrays of the kept tail (``road``: its curvature beside them)."""
        if self.finished:
            return
        self.n = max(self.n, self.base)  # an interrupt between a block's seal and the loop's count
        self.seal()
        first = self.n - self.tail if self.tail is not None and self.n > self.tail else 0
        for name in self.names:
            parts = [arrays[name] for _, arrays in self._blocks]
            values = np.concatenate(parts) if parts else np.zeros(0)
            begin = self._blocks[0][0] if self._blocks else self.n
            setattr(self, name, values[first - begin:] if first > begin else values)
        self.first = first
        self._blocks = []
        self.keep_from = None
        self.traffic = [entry for entry in self.traffic if entry[0] >= first]
        self.finished = True
        if road is not None:
            arc = self.arc_length_m
            self.curvature_1pm = np.asarray(road.curvature_at(arc), dtype=float) if arc.size else np.zeros(0)

    def world_pose(self, road) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CG position and heading per kept sample: logged when the host has a world, else from (s, e, dpsi)
        on the road."""
        if self.pose_x is not None:
            return self.pose_x, self.pose_y, self.pose_heading
        return pose_on_road(road, self.arc_length_m, self.lateral_offset_m, self.heading_error_rad)


def pose_on_road(road, arc_length_m, lateral_offset_m, heading_error_rad):
    """CG position [m] and heading [rad] of path-frame samples (s, e, dpsi) on ``road``."""
    s = np.asarray(arc_length_m, dtype=float)
    px, py = road.point_at(s)
    tangent = road.heading_at(s)
    e = np.asarray(lateral_offset_m, dtype=float)
    return px - np.sin(tangent) * e, py + np.cos(tangent) * e, tangent + np.asarray(heading_error_rad, dtype=float)


OFF_ROAD_CONFIRM_STEPS = 10  # samples without a lane under the car (0.1 s) that count as leaving the road


class OffRoadWatch:
    """Leaving the road, as both hosts judge it: no lane under the car for ``confirm_steps`` samples in a row.

    A shorter lane-less stretch is a dropout (counted): SUMO maps a vehicle placed by moveToXY onto no lane
    for a single step when it passes from a continuation junction's (near zero-length) internal lane to the
    next edge (cf. SUMO issue #7459).
    """

    def __init__(self, confirm_steps: int = OFF_ROAD_CONFIRM_STEPS) -> None:
        self.confirm_steps = int(confirm_steps)
        self.reset()

    def reset(self) -> None:
        self.dropouts = 0
        self._steps = 0
        self._since = None

    def update(self, on_road: bool, time_s: float, x_m: float, y_m: float) -> "Outcome | None":
        """One sample; the outcome "left the road" when the car has been off the road long enough."""
        if on_road:
            if self._steps:
                self.dropouts += 1
            self._steps = 0
            return None
        if self._steps == 0:
            self._since = (time_s, x_m, y_m)
        self._steps += 1
        if self._steps < self.confirm_steps:
            return None
        t0, x0, y0 = self._since
        where = " in the lead-in" if t0 < 0 else ""
        return Outcome(RunStatus.LEFT_ROAD, f"left the road{where} at t = {t0:.2f} s, (x, y) = ({x0:.1f}, {y0:.1f}) m", t0)


OPEN_ROAD_END_MARGIN_M = 10.0  # a run on an open road ends this far before the road ends (every host) [m]


def road_end_m(road) -> float | None:
    """Where a run on an open road ends, on every host [m] (None on a loop): ``OPEN_ROAD_END_MARGIN_M`` before
    its end, so that SUMO still has route ahead of the ego's front bumper."""
    return None if road.closed else float(road.length_m) - OPEN_ROAD_END_MARGIN_M


def road_end_note(time_s: float, end_m: float) -> str:
    """The note of a run that reached the end of an open road (the same on every host)."""
    return f"the road ended at t = {time_s:.2f} s (s = {end_m:.1f} m)"


class NoHost:
    """The run without a world: the road itself is the host.

    The measurement comes from the linear plant's path-frame state (exact), or
    from projecting a global plant's pose on the road; the crosswind acts by arc
    length; the speed is constant.

    Parameters
    ----------
    road : Road
    zones : sequence of CrosswindZone
    preview_distance_m : float
        l_s [m] (y = e + l_s sin(dpsi)).
    end_m : float, optional
        An open road's run ends where s reaches this [m] (default: the road's length).
    surface : object, optional
        The network's drivable area, ``surface.contains(x, y) -> bool`` for the front bumper (a SUMO route's
        lanes, :class:`dobdrive.agent.geometry.LaneSurface`): the car leaves the road as in SUMO.
    cg_to_front_m : float
        CG to front bumper [m] (with ``surface``).
    """

    name = "none"

    def __init__(self, road, zones=(), preview_distance_m: float = 0.0, *, end_m: float | None = None,
                 surface=None, cg_to_front_m: float = 0.0) -> None:
        self.road = road
        self._zones = zones_along(zones, road)
        self._preview_m = float(preview_distance_m)
        self._track = None
        self._end = end_m
        self.surface = surface
        self.cg_to_front_m = float(cg_to_front_m)
        self.watch = OffRoadWatch()
        self.event = None

    @property
    def zones(self) -> ZonesAlongRoad:
        """The crosswind zones along the road."""
        return self._zones

    def placement(self):
        return self.road.track(), 0.0

    def open(self, plant) -> None:
        self._track = self.road.track()
        self._path_frame = isinstance(plant, PathFramePlant)
        self._end_m = math.inf if self.road.closed else float(self.road.length_m if self._end is None else self._end)
        self.watch.reset()
        self.event = None

    def measure(self, plant, time_s: float):
        if self._path_frame:
            s, e, dpsi, y = plant.path_state()
            pose = None
        else:
            x, yy, heading = plant.pose()
            s, e, tangent = self._track.project(x, yy)
            dpsi = math.atan2(math.sin(heading - tangent), math.cos(heading - tangent))
            y = e + self._preview_m * math.sin(dpsi)
            pose = (x, yy, heading)
        if self.surface is not None:
            self._watch_surface(plant, pose, time_s)
        if s >= self._end_m and self.event is None:
            self.event = Outcome(RunStatus.OK, None, time_s, note=road_end_note(time_s, self._end_m))
        return s, e, dpsi, y, self._zones.force_at(s), pose

    def _watch_surface(self, plant, pose, time_s: float) -> None:
        x, y, heading = pose if pose is not None else plant.pose()
        front_x = x + self.cg_to_front_m * math.cos(heading)
        front_y = y + self.cg_to_front_m * math.sin(heading)
        left = self.watch.update(self.surface.contains(front_x, front_y), time_s, x, y)
        if left is not None and self.event is None:
            self.event = left

    def next_speed(self, speed_mps: float) -> float:
        return speed_mps

    def move(self, plant) -> None:
        pass

    def step(self) -> None:
        pass

    def close(self) -> None:
        pass

    def summary(self) -> dict:
        if self.surface is None:
            return {}
        return {"lane_dropouts": self.watch.dropouts}

    def traffic_snapshot(self) -> list:
        return []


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


def _controller_name(controller) -> str:
    return type(controller).__name__


class _Stop(Exception):
    """Ends the loop with an outcome: the controller raised, exited or returned no finite number."""

    def __init__(self, outcome: Outcome) -> None:
        super().__init__(outcome.event)
        self.outcome = outcome


def _checked_command(command, controller, time_s: float) -> float:
    """A command that is not a finite float: the float it stands for (a numpy or integer number), or :class:`_Stop`."""
    name = _controller_name(controller)
    if isinstance(command, bool) or not isinstance(command, (int, float, np.floating, np.integer)):
        raise _Stop(Outcome(RunStatus.CONTROLLER_ERROR, f"controller {name} returned {type(command).__name__} "
                                                        f"{command!r:.40} at t = {time_s:.2f} s, not a number", time_s))
    command = float(command)
    if not (-_FINITE < command < _FINITE):
        raise _Stop(Outcome(RunStatus.CONTROLLER_ERROR, f"controller {name} returned a non-finite steering command "
                                                        f"({command}) at t = {time_s:.2f} s", time_s))
    return command


def _control_stage(case: Case, hooks, time_offset_s: float):
    """Step 2 as one callable: ``control(k, t, s, e, dpsi, y, speed) -> (command [rad], measured y [m])``.

    The sensor (what the controller sees; the trace keeps the truth), the sensor's CAN delay, the speed
    schedule and the controller (by its ``step_deviation`` hook where it is the same step: no
    :class:`Measurement` per sample); a command that is not a finite number ends the run (:class:`_Stop`).
    """
    controller = case.controller
    fast_step, schedule, ctrl_step = hooks.step_deviation, hooks.schedule_speed, controller.step
    sen_step = case.sensor_delay.step if getattr(case.sensor_delay, "steps", 0) else None
    reference = case.reference_m
    sensed = case.sensor.measure if case.sensor is not None else None
    scheduled_speed = case.speed_mps

    def control(k, t, s, e, dpsi, y, speed):
        nonlocal scheduled_speed
        ref = reference[k] if reference is not None and k >= 0 else 0.0
        valid = True
        if sensed is not None:
            e, dpsi, y, valid = sensed(k, e, dpsi)
        if sen_step is not None or fast_step is None:
            m = Measurement(t + time_offset_s, y, e, dpsi, s, speed, ref, valid)
            if sen_step is not None:
                m = sen_step(m)
        if schedule is not None and speed != scheduled_speed:
            schedule(speed)
            scheduled_speed = speed
        try:
            if fast_step is None:
                command = ctrl_step(m)
            elif sen_step is None:
                command = fast_step(y, ref)
            else:
                command = fast_step(m.lateral_deviation_m, m.lateral_reference_m)
        except (Exception, SystemExit) as exc:  # the controller is the user's code: its failure (sys.exit too)
            raise _Stop(Outcome(RunStatus.CONTROLLER_ERROR, f"controller {_controller_name(controller)} raised at "
                                f"t = {t:.2f} s: {type(exc).__name__}: {exc}", t, traceback.format_exc())) from None
        if type(command) is not float or not (-_FINITE < command < _FINITE):
            command = _checked_command(command, controller, t)
        return command, y

    return control


def _grip_stage(case: Case):
    """``grip(s) -> mu`` where friction zones lie on the road (handed to a plant with a grip limit), else None."""
    friction_at = case.friction_at
    if friction_at is None:
        return None
    set_friction = getattr(case.plant, "set_friction", None)
    if set_friction is None:
        return friction_at

    def grip(s):
        mu = friction_at(s)
        set_friction(mu)
        return mu

    return grip


def _world_stage(host, plant):
    """Steps 3-5 with a world: ``advance(steering, wind, speed) -> next speed``: the plant at the host's speed
    (at least 0.1 m/s), then the host places the ego and steps its world; None without one (``NoHost``)."""
    if type(host) is NoHost:
        return None
    plant_step, next_speed, host_move, host_step = plant.step, host.next_speed, host.move, host.step

    def advance(steering, wind, speed):
        speed_next = next_speed(speed)
        plant_step(steering, wind, speed if speed > 0.1 else 0.1, speed_next)
        host_move(plant)
        host_step()
        return speed_next

    return advance


def _record_stage(case: Case, hooks, steps: int):
    """Step 6: (trace, ``record(k, s, e, dpsi, y, y_m, steering, command, speed, wind, mu, pose)``, ``close(k)``).

    ``record`` writes sample ``k`` into the trace's lists, the other vehicles every ``traffic_every`` samples,
    feeds the live sink every ``sink.block`` samples, seals a full block, and paces to the wall clock;
    ``close(k)`` counts the samples recorded (k = steps: all) and flushes and finishes the sink.
    """
    host, plant, controller, sink = case.host, case.plant, case.controller, case.sink
    has_estimate, has_delay = hooks.estimate, hooks.delay_estimate_s
    # the front-wheel angle: the plant's state where it has one (an actuator, CommonRoad's model), else the command
    actuated = hasattr(plant, "steering_angle_rad") and getattr(plant, "steering", True) is not None
    world = not isinstance(host, NoHost) or not isinstance(plant, PathFramePlant)
    trace = Trace(steps, case.dt, world, case.trace_tail, case.slow_speed_mps)
    y_log, e_log, dpsi_log, s_log = (trace.lateral_deviation_m, trace.lateral_offset_m, trace.heading_error_rad,
                                     trace.arc_length_m)
    u_log, cmd_log, est_log, dly_log = trace.steering_rad, trace.command_rad, trace.observer_estimate, trace.delay_estimate_s
    v_log, w_log, r_log = trace.speed_mps, trace.wind_force_n, trace.yaw_rate_rps
    angle_log, measured_log, mu_log = trace.front_wheel_angle_rad, trace.measured_lateral_deviation_m, trace.friction
    px_log, py_log, ph_log = trace.pose_x, trace.pose_y, trace.pose_heading
    block_len, traffic_every, pace, dt = trace.block_len, case.traffic_every, case.realtime_factor, case.dt
    block = int(getattr(sink, "block", 0)) if sink is not None else 0
    base = flushed = 0
    pace_origin = None
    if sink is not None:  # what a sink has not taken yet stays in memory until it has
        sink_unsent = getattr(sink, "unsent_from", None)
        trace.keep_from = ((lambda: min(flushed, sink_unsent())) if sink_unsent is not None else (lambda: flushed))

    def record(k, s, e, dpsi, y, y_m, steering, command, speed, wind, mu, pose):
        nonlocal base, flushed, pace_origin
        j = k - base
        y_log[j] = y
        e_log[j] = e
        dpsi_log[j] = dpsi
        s_log[j] = s
        u_log[j] = steering
        cmd_log[j] = command
        v_log[j] = speed
        w_log[j] = wind
        r_log[j] = plant.yaw_rate_rps
        angle_log[j] = plant.steering_angle_rad if actuated else steering
        measured_log[j] = y_m
        mu_log[j] = mu
        if has_estimate:
            est_log[j] = controller.estimate
        if has_delay:
            dly_log[j] = controller.delay_estimate_s
        if pose is not None and px_log is not None:
            px_log[j], py_log[j], ph_log[j] = pose
        if traffic_every and k % traffic_every == 0:
            trace.traffic.append((k, host.traffic_snapshot()))
        if block and k + 1 - flushed >= block:
            trace.n = k + 1
            sink.samples(trace, flushed, k + 1)
            flushed = k + 1
        if j + 1 == block_len and k + 1 < steps:  # the lists are full, more follow: a block of arrays
            trace.n = k + 1
            trace.seal()
            base = k + 1
        if pace:  # paced from the first recorded sample (after the lead-in)
            if pace_origin is None:
                pace_origin = time.perf_counter()
            ahead = (k + 1) * dt / pace - (time.perf_counter() - pace_origin)
            if ahead > 0.002:
                time.sleep(ahead)

    def close(k: int) -> None:
        trace.n = max(k, 0, trace.base)  # samples 0 .. k-1 were recorded (k = steps when the run went to its end)
        trace.extra["has_estimate"] = has_estimate
        trace.extra["has_delay_estimate"] = has_delay
        if sink is not None and block:
            if hasattr(sink, "flush"):
                sink.flush(trace)
            elif trace.n > flushed:
                sink.samples(trace, flushed, trace.n)
        if sink is not None and hasattr(sink, "finish"):
            sink.finish()

    return trace, record, close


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
