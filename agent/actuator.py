"""The steering actuator between the CAN bus and the tyres: dead time, angle limit, lag, rate limit, dead band.

The model is the one of Autoware's simple planning simulator (``DELAY_STEER_*``
vehicle models): the command u, delayed by ``dead_time_s`` (whole samples) and
clamped to +-``angle_limit_rad``, is the target of the front-wheel angle delta,
which follows it as a first-order lag whose rate is clamped, and a dead band
shrinks the gap the lag sees::

    g = delta - clamp(u(t - T_d), +-angle_limit)
    g_db = g - sign(g) dead_band  if |g| > dead_band  else 0
    d delta / dt = clamp(-g_db / time_constant, +-rate_limit)

With ``time_constant_s = 0`` the angle reaches the target at once (at the rate
limit, if one is set).  :data:`IDEAL` (no dead time, no lag, no limits) is the
default: the front-wheel angle is the command, as before the actuator existed.

The front-wheel angle is a state of the plant (:mod:`dobdrive.agent.plants`): where the
lag is unsaturated the plants discretise it exactly with the car (ZOH of the
augmented system); :func:`advance_angle` is the exact solution of the scalar
law over a held target (the ramp at the rate limit, then the exponential),
which the plants use for the steps where the rate limit binds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from dobdrive.agent.errors import InputError
from dobdrive.agent.presets import section_from_spec
from dobdrive.agent.validation import Field

__all__ = ["ActuatorParams", "IDEAL", "AUTOWARE_SAMPLE", "ACTUATOR_PRESETS", "ACTUATOR_FIELDS", "ACTUATOR_SCHEMA",
           "actuator_from_spec", "target_angle", "steering_rate_rps", "advance_angle", "MAX_DEAD_TIME_S"]

MAX_DEAD_TIME_S = 5.0
_MAX_TIME_CONSTANT_S = 10.0

# The [actuator] section's fields (``actuator.KEY`` in a sweep or an override), in the dataclass's order
ACTUATOR_SCHEMA = (
    Field("dead_time_s", "float", 0.0, MAX_DEAD_TIME_S, unit="s", section="actuator",
          help="pure delay of the command (a whole number of samples)"),
    Field("angle_limit_rad", "limit", 0.0, unit="rad", inf_means="inf: no limit", section="actuator",
          help="the front-wheel angle's limit +-"),
    Field("time_constant_s", "float", 0.0, _MAX_TIME_CONSTANT_S, unit="s", section="actuator",
          help="the first-order lag's time constant (0: no lag)"),
    Field("rate_limit_rps", "limit", 0.0, unit="rad/s", inf_means="inf: no limit", section="actuator",
          help="the angle's rate limit +-"),
    Field("dead_band_rad", "float", 0.0, 0.5, high_open=True, unit="rad", section="actuator",
          help="dead band on the gap between angle and target"),
)


@dataclass(frozen=True)
class ActuatorParams:
    """A steering actuator (module docstring); every field 0 / unlimited is the ideal actuator.

    Attributes
    ----------
    name : str
        A preset's name, or "custom".
    dead_time_s : float
        Pure delay of the command [s], in [0, 5], a whole number of samples (checked against the sample time
        by :meth:`dead_time_steps`).
    angle_limit_rad : float
        The front-wheel angle's limit +- [rad], > 0 (inf: none).
    time_constant_s : float
        The first-order lag's time constant [s], in [0, 10] (0: no lag).
    rate_limit_rps : float
        The angle's rate limit +- [rad/s], > 0 (inf: none).
    dead_band_rad : float
        Dead band on the gap between angle and target [rad], in [0, 0.5).
    """

    name: str = "ideal"
    dead_time_s: float = 0.0
    angle_limit_rad: float = math.inf
    time_constant_s: float = 0.0
    rate_limit_rps: float = math.inf
    dead_band_rad: float = 0.0

    def __post_init__(self) -> None:
        for field in ACTUATOR_SCHEMA:
            field.check(getattr(self, field.name), f"actuator.{field.name}")

    @property
    def ideal(self) -> bool:
        """True when the front-wheel angle is the command (no dead time, lag, limit or dead band)."""
        return (self.dead_time_s == 0.0 and self.time_constant_s == 0.0 and math.isinf(self.angle_limit_rad)
                and math.isinf(self.rate_limit_rps) and self.dead_band_rad == 0.0)

    @property
    def linear(self) -> bool:
        """True when the actuator is linear and time-invariant (dead time and lag only): the batched sweep's part."""
        return math.isinf(self.angle_limit_rad) and math.isinf(self.rate_limit_rps) and self.dead_band_rad == 0.0

    def dead_time_steps(self, sample_time_s: float) -> int:
        """The dead time in samples; :class:`InputError` unless it is a whole number of them."""
        steps = self.dead_time_s / sample_time_s
        whole = round(steps)
        if abs(steps - whole) > 1e-9 * max(1.0, steps):
            raise InputError(f"actuator.dead_time_s: must be a whole number of samples of {sample_time_s:g} s "
                             f"(got {self.dead_time_s:g} s = {steps:g} samples)")
        return int(whole)

    def describe(self) -> str:
        """One line: the name and the fields that are not ideal."""
        parts = [f"{f.name}={getattr(self, f.name):g}" for f in fields(self) if f.name != "name"
                 and getattr(self, f.name) != getattr(IDEAL, f.name)]
        return f"{self.name} ({', '.join(parts)})" if parts else self.name


IDEAL = ActuatorParams()
# Autoware's sample vehicle (sample_vehicle_description/config/simulator_model.param.yaml): steer_time_delay 0.24 s,
# steer_time_constant 0.27 s, steer_rate_lim 5 rad/s, steer_lim 1 rad, steer_dead_band 0
AUTOWARE_SAMPLE = ActuatorParams("autoware-sample", dead_time_s=0.24, angle_limit_rad=1.0, time_constant_s=0.27,
                                 rate_limit_rps=5.0, dead_band_rad=0.0)
ACTUATOR_PRESETS = {"ideal": IDEAL, "autoware-sample": AUTOWARE_SAMPLE}
ACTUATOR_FIELDS = tuple(field.name for field in ACTUATOR_SCHEMA)


def actuator_from_spec(spec) -> ActuatorParams:
    """An actuator from a preset name (``ideal``, ``autoware-sample``), a TOML file, ``KEY=VALUE`` words (on top
    of a preset or file, or of the ideal actuator), or a mapping of fields (:func:`dobdrive.agent.presets.section_from_spec`).
    """
    return section_from_spec(spec, section="actuator", presets=ACTUATOR_PRESETS, ideal=IDEAL)


# -- the law, as pure functions ----------------------------------------------------------------------------------

def target_angle(command_rad: float, params: ActuatorParams) -> float:
    """The command clamped to the angle limit [rad]."""
    limit = params.angle_limit_rad
    return -limit if command_rad < -limit else limit if command_rad > limit else command_rad


def steering_rate_rps(angle_rad: float, target_rad: float, params: ActuatorParams) -> float:
    """d delta / dt of the law (module docstring) for a lag (``time_constant_s > 0``) [rad/s]."""
    gap = angle_rad - target_rad
    band = params.dead_band_rad
    gap = gap - band if gap > band else gap + band if gap < -band else 0.0
    rate = -gap / params.time_constant_s
    limit = params.rate_limit_rps
    return -limit if rate < -limit else limit if rate > limit else rate


def advance_angle(angle_rad: float, command_rad: float, dt: float, params: ActuatorParams) -> tuple[float, float]:
    """The front-wheel angle after ``dt`` [s] with the command held, and its mean over the step [rad] (exact).

    The gap to the target, outside the dead band, first closes at the rate limit (a ramp) while the lag would be
    faster, then decays exponentially with the time constant; with no lag the angle ramps to the target and
    stays (within the dead band it does not move).
    """
    target = target_angle(command_rad, params)
    gap = angle_rad - target
    band = params.dead_band_rad
    if abs(gap) <= band:
        return angle_rad, angle_rad
    sign = 1.0 if gap > 0.0 else -1.0
    effective = abs(gap) - band  # the gap the law sees, > 0
    tau, rate = params.time_constant_s, params.rate_limit_rps
    knee = rate * tau  # the lag is at its rate limit while the effective gap exceeds this
    ramp_time = (effective - knee) / rate if effective > knee else 0.0  # (inf rate: 0)
    if tau == 0.0:
        ramp_time = min(effective / rate, dt) if math.isfinite(rate) else 0.0
        travelled = rate * ramp_time if math.isfinite(rate) else effective
        end_gap = effective - travelled
        mean_gap = ((effective - 0.5 * travelled) * ramp_time + end_gap * (dt - ramp_time)) / dt \
            if math.isfinite(rate) else 0.0
        return target + sign * (band + end_gap), target + sign * (band + mean_gap)
    ramp_time = min(ramp_time, dt)
    after_ramp = effective - rate * ramp_time if ramp_time > 0.0 else effective
    rest = dt - ramp_time
    decay = math.exp(-rest / tau)
    end_gap = after_ramp * decay
    area = (effective - 0.5 * rate * ramp_time) * ramp_time if ramp_time > 0.0 else 0.0
    area += after_ramp * tau * (1.0 - decay)
    return target + sign * (band + end_gap), target + sign * (band + area / dt)
