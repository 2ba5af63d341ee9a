"""The summary of a run (:func:`summarise`): one dict with the same keys for every host, the case's
parameters, how the run ended and its lateral deviation; and :func:`fmt_m`, a length as the summaries print it."""

from __future__ import annotations

from dobdrive.agent.engine import Outcome, Trace
from dobdrive.agent.params import KMH_PER_MPS
from dobdrive.agent.status import DIVERGED, RunStatus
from dobdrive.scenarios.config import Scenario

__all__ = ["summarise", "fmt_m", "case_fields", "outcome_fields", "deviation_fields"]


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
    summary = {
        **case_fields(scenario, controller_label),
        "start": start_note,
        "host": host,
        "plant": plant,
        **outcome_fields(outcome),
        **deviation_fields(scenario, trace, outcome),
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


def case_fields(scenario: Scenario, controller_label: str) -> dict:
    """The case of a summary: scenario, controller and the parameters of the run (speed in km/h, mass in kg,
    delays in s, the strongest crosswind in N, the actuator and sensors described)."""
    return {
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
    }


def outcome_fields(outcome: Outcome) -> dict:
    """How a run ended: its status, whether it was stable or interrupted, when it diverged [s] (None if it did
    not), the event, the note and the controller's error (None without)."""
    return {
        "status": outcome.status,
        "stable": outcome.stable,
        "interrupted": outcome.status == RunStatus.INTERRUPTED,
        "unstable_at_s": outcome.at_s if outcome.status in DIVERGED else None,
        "event": outcome.event,
        "note": outcome.note,
        "error": outcome.event if outcome.status == RunStatus.CONTROLLER_ERROR else None,
    }


def deviation_fields(scenario: Scenario, trace: Trace, outcome: Outcome) -> dict:
    """The lateral deviation over every sample simulated [m] (RMS and maximum, in the wind zones too, as
    measured with a sensor that is not ideal) and the largest command and front-wheel angle [rad]; None
    when the run diverged or failed (a table never shows a NaN), the zones' when it met none."""
    stats = trace.stats
    measured = outcome.status in (RunStatus.OK, RunStatus.INTERRUPTED) and stats.samples > 0
    in_zone = measured and bool(scenario.crosswind) and stats.zone_samples > 0
    return {
        "rms_lateral_m": stats.rms_m if measured else None,
        "max_lateral_m": stats.max_abs_m if measured else None,
        "zone_rms_lateral_m": stats.zone_rms_m if in_zone else None,
        "zone_max_lateral_m": stats.zone_max_abs_m if in_zone else None,
        "zone_samples": stats.zone_samples,
        "measured_rms_lateral_m": stats.measured_rms_m if measured and not scenario.sensors.ideal else None,
        "max_command_rad": stats.max_abs.get("command_rad") if measured else None,
        "max_front_wheel_angle_rad": stats.max_abs.get("front_wheel_angle_rad") if measured else None,
    }
