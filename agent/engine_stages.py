"""The engine's stages (:func:`dobdrive.agent.engine.run`'s loop): each step of a sample as one callable, built once
per run from the :class:`~dobdrive.agent.engine.Case` and the controller's hooks (looked up once,
:func:`dobdrive.agent.controllers.contract.hooks_of`).

- :func:`_control_stage`: step 2 (the sensor, its CAN delay, the speed schedule, the controller);
  :func:`_checked_command` turns what is not a finite number into :class:`_Stop`.
- :func:`_grip_stage`: the friction under the car, for a plant with a grip limit.
- :func:`_world_stage`: steps 3-5 with a world (integrate at the host's speed, move, step).
- :func:`_record_stage`: step 6 (the trace's lists, the live sink, pacing to the wall clock).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable

import numpy as np

from dobdrive.agent.controllers.contract import Measurement
from dobdrive.agent.outcome import Outcome
from dobdrive.agent.plants import PathFramePlant
from dobdrive.agent.road_host import NoHost
from dobdrive.agent.status import RunStatus
from dobdrive.agent.trace import Trace

_FINITE = 1e300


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


def _control_stage(case, hooks, time_offset_s: float):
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


def _grip_stage(case):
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


def _record_stage(case, hooks, steps: int):
    """Step 6: (trace, ``record(k, s, e, dpsi, y, y_m, steering, command, speed, wind, mu, pose)``, ``close(k)``).

    ``record`` writes sample ``k`` into the trace's lists, the other vehicles every ``traffic_every`` samples,
    feeds the live sink every ``sink.block`` samples, seals a full block, and paces to the wall clock
    (:func:`_pacer`); ``close(k)`` (:func:`_closer`) counts the samples recorded and ends the sink.
    """
    host, plant, controller, sink = case.host, case.plant, case.controller, case.sink
    has_estimate, has_delay = hooks.estimate, hooks.delay_estimate_s
    # the front-wheel angle: the plant's state where it has one (an actuator, CommonRoad's model), else the command
    actuated = hasattr(plant, "steering_angle_rad") and getattr(plant, "steering", True) is not None
    trace = _new_trace(case, steps)
    y_log, e_log, dpsi_log, s_log = (trace.lateral_deviation_m, trace.lateral_offset_m, trace.heading_error_rad,
                                     trace.arc_length_m)
    u_log, cmd_log, est_log, dly_log = trace.steering_rad, trace.command_rad, trace.observer_estimate, trace.delay_estimate_s
    v_log, w_log, r_log = trace.speed_mps, trace.wind_force_n, trace.yaw_rate_rps
    angle_log, measured_log, mu_log = trace.front_wheel_angle_rad, trace.measured_lateral_deviation_m, trace.friction
    px_log, py_log, ph_log = trace.pose_x, trace.pose_y, trace.pose_heading
    block_len, traffic_every, pace = trace.block_len, case.traffic_every, _pacer(case.realtime_factor, case.dt)
    block = int(getattr(sink, "block", 0)) if sink is not None else 0
    base = flushed = 0
    if sink is not None:
        _keep_unsent(trace, sink, lambda: flushed)

    def record(k, s, e, dpsi, y, y_m, steering, command, speed, wind, mu, pose):
        nonlocal base, flushed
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
        if pace is not None:  # paced from the first recorded sample (after the lead-in)
            pace(k)

    return trace, record, _closer(trace, sink, block, lambda: flushed, hooks)


def _new_trace(case, steps: int) -> Trace:
    """The run's trace, with the pose channels when the host has a world or the plant is not the path-frame one."""
    world = not isinstance(case.host, NoHost) or not isinstance(case.plant, PathFramePlant)
    return Trace(steps, case.dt, world, case.trace_tail, case.slow_speed_mps)


def _keep_unsent(trace: Trace, sink, flushed: Callable[[], int]) -> None:
    """What a sink has not taken yet stays in memory until it has: the trace's ``keep_from``.

    ``flushed()`` is the first sample the record stage has not fed to ``sink``; a sink with ``unsent_from``
    (:class:`dobdrive.agent.engine.Sinks`) may hold samples back longer.
    """
    sink_unsent = getattr(sink, "unsent_from", None)
    trace.keep_from = (lambda: min(flushed(), sink_unsent())) if sink_unsent is not None else flushed


def _pacer(factor: float | None, dt: float):
    """``pace(k)``: sleeps until the end of sample ``k`` on the wall clock at ``factor`` times real time, counted
    from its first call; None when ``factor`` is None or 0 (no pacing).

    Parameters
    ----------
    factor : float or None
        The realtime factor (1.0: real time; 2.0: twice as fast).
    dt : float
        The sample time [s].
    """
    if not factor:
        return None
    origin = None

    def pace(k: int) -> None:
        nonlocal origin
        if origin is None:
            origin = time.perf_counter()
        ahead = (k + 1) * dt / factor - (time.perf_counter() - origin)
        if ahead > 0.002:
            time.sleep(ahead)

    return pace


def _closer(trace: Trace, sink, block: int, flushed: Callable[[], int], hooks):
    """``close(k)`` of the record stage: samples 0 .. k-1 were recorded (k = steps when the run went to its end);
    the trace notes which controller hooks it recorded, the live sink gets what it has not had yet (``flushed()``:
    the first sample not fed to it) and finishes."""
    has_estimate, has_delay = hooks.estimate, hooks.delay_estimate_s

    def close(k: int) -> None:
        trace.n = max(k, 0, trace.base)
        trace.extra["has_estimate"] = has_estimate
        trace.extra["has_delay_estimate"] = has_delay
        if sink is not None and block:
            if hasattr(sink, "flush"):
                sink.flush(trace)
            elif trace.n > flushed():
                sink.samples(trace, flushed(), trace.n)
        if sink is not None and hasattr(sink, "finish"):
            sink.finish()

    return close
