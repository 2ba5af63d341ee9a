"""What the controller measures: the true lateral offset and heading error, through a sensor.

A sensor adds, to the lateral position (so to e, and through it to y) and to
the heading (so to dpsi), a constant bias and seeded Gaussian noise; it updates
at ``update_rate_hz`` (the last value held in between, as a 10 Hz GNSS would),
and each update is lost with ``dropout_probability`` (the controller gets the
last value and ``valid = False``).  y is formed from what is measured:
y_m = e_m + l_s sin(dpsi_m).  The sensor's CAN delay (``sensor_delay_s``)
comes after the sensor, as before.

The noise is drawn per sample index from streams seeded by (seed, stream,
block of samples), so the noise at time t is the same on every host and does
not depend on how many samples a host drove before t = 0 (the lead-in in SUMO,
the warm-up of a steady start: streams of their own).  :data:`IDEAL` (no
noise, bias, delay, or dropout, every sample) is the default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from dobdrive.agent.errors import InputError
from dobdrive.agent.presets import section_from_spec
from dobdrive.agent.validation import Field

__all__ = ["SensorParams", "IDEAL_SENSORS", "AUTOWARE_SAMPLE_SENSORS", "SENSOR_PRESETS", "SENSOR_FIELDS",
           "SENSOR_SCHEMA", "sensors_from_spec", "Sensor"]

_BLOCK = 4096  # samples drawn at once from one (seed, stream, block) generator
STREAMS = {"run": 0, "lead-in": 1, "warm-up": 2}

# The [sensors] section's fields (``sensors.KEY`` in a sweep or an override), in the dataclass's order
SENSOR_SCHEMA = (
    Field("position_noise_m", "float", 0.0, 10.0, unit="m", section="sensors",
          help="standard deviation of the lateral position's noise"),
    Field("heading_noise_rad", "float", 0.0, 1.0, unit="rad", section="sensors",
          help="standard deviation of the heading's noise"),
    Field("position_bias_m", "float", -10.0, 10.0, unit="m", section="sensors",
          help="constant error of the lateral position"),
    Field("heading_bias_rad", "float", -1.0, 1.0, unit="rad", section="sensors", help="constant error of the heading"),
    Field("update_rate_hz", "limit", 0.0, unit="Hz", inf_means="inf: every sample", section="sensors",
          help="updates per second (the period a whole number of samples)"),
    Field("dropout_probability", "float", 0.0, 1.0, high_open=True, section="sensors",
          help="the chance that an update is lost"),
    Field("seed", "int", 0, 2**31, high_open=True, section="sensors", help="seeds the noise and the dropouts"),
)


@dataclass(frozen=True)
class SensorParams:
    """A lateral-position and heading sensor (module docstring).

    Attributes
    ----------
    name : str
    position_noise_m : float
        Standard deviation of the lateral position's noise [m], in [0, 10].
    heading_noise_rad : float
        Standard deviation of the heading's noise [rad], in [0, 1].
    position_bias_m, heading_bias_rad : float
        Constant errors [m], [rad], in [-10, 10] and [-1, 1].
    update_rate_hz : float
        Updates per second, > 0 (inf: every sample); the update period must be a whole number of samples.
    dropout_probability : float
        The chance that an update is lost, in [0, 1).
    seed : int
        Seeds the noise and the dropouts, in [0, 2^31).
    """

    name: str = "ideal"
    position_noise_m: float = 0.0
    heading_noise_rad: float = 0.0
    position_bias_m: float = 0.0
    heading_bias_rad: float = 0.0
    update_rate_hz: float = math.inf
    dropout_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for field in SENSOR_SCHEMA:
            field.check(getattr(self, field.name), f"sensors.{field.name}")

    @property
    def ideal(self) -> bool:
        """True when the controller measures the truth at every sample."""
        return (self.position_noise_m == 0.0 and self.heading_noise_rad == 0.0 and self.position_bias_m == 0.0
                and self.heading_bias_rad == 0.0 and math.isinf(self.update_rate_hz)
                and self.dropout_probability == 0.0)

    def update_period_steps(self, sample_time_s: float) -> int:
        """Samples between updates; :class:`InputError` unless the period is a whole number of samples >= 1."""
        if math.isinf(self.update_rate_hz):
            return 1
        steps = 1.0 / (self.update_rate_hz * sample_time_s)
        whole = round(steps)
        if whole < 1 or abs(steps - whole) > 1e-9 * steps:
            raise InputError(f"sensors.update_rate_hz: the update period must be a whole number of samples of "
                             f"{sample_time_s:g} s, at most the sample rate {1 / sample_time_s:g} Hz "
                             f"(got {self.update_rate_hz:g} Hz = every {steps:g} samples)")
        return int(whole)

    def describe(self) -> str:
        parts = [f"{f.name}={getattr(self, f.name):g}" for f in fields(self) if f.name not in ("name", "seed")
                 and getattr(self, f.name) != getattr(IDEAL_SENSORS, f.name)]
        return f"{self.name} ({', '.join(parts)}, seed {self.seed})" if parts else self.name


IDEAL_SENSORS = SensorParams()
# Autoware's simple planning simulator with measurement noise (pos_noise_stddev 0.01 m, rpy_noise_stddev 1e-4 rad)
AUTOWARE_SAMPLE_SENSORS = SensorParams("autoware-sample", position_noise_m=0.01, heading_noise_rad=1e-4)
SENSOR_PRESETS = {"ideal": IDEAL_SENSORS, "autoware-sample": AUTOWARE_SAMPLE_SENSORS}
SENSOR_FIELDS = tuple(field.name for field in SENSOR_SCHEMA)


def sensors_from_spec(spec) -> SensorParams:
    """A sensor from a preset name (``ideal``, ``autoware-sample``), a TOML file, ``KEY=VALUE`` words or a mapping
    (:func:`dobdrive.agent.presets.section_from_spec`)."""
    return section_from_spec(spec, section="sensors", presets=SENSOR_PRESETS, ideal=IDEAL_SENSORS, integers=("seed",))


class Sensor:
    """The sensor of one run: :meth:`measure` turns the true (e, dpsi) of sample k into the measured ones.

    Parameters
    ----------
    params : SensorParams
    sample_time_s : float
    preview_distance_m : float
        l_s [m]: y_m = e_m + l_s sin(dpsi_m).
    stream : str
        ``run``, ``lead-in`` or ``warm-up``: the noise streams of the recorded run and of what comes before it.
    """

    def __init__(self, params: SensorParams, sample_time_s: float, preview_distance_m: float,
                 stream: str = "run") -> None:
        self.params = params
        self.period = params.update_period_steps(sample_time_s)
        self.preview_m = float(preview_distance_m)
        self.stream = STREAMS[stream]
        self._block = None
        self._noise = None
        self.reset()

    def for_stream(self, stream: str) -> "Sensor":
        """The same sensor on another noise stream (the warm-up of a steady start, the lead-in in a world)."""
        other = object.__new__(Sensor)
        other.params, other.period, other.preview_m = self.params, self.period, self.preview_m
        other.stream, other._block, other._noise = STREAMS[stream], None, None
        other.reset()
        return other

    def reset(self) -> None:
        self._held = None  # (e_m, dpsi_m) of the last update
        self._valid = True  # whether the last update arrived

    def _draws(self, k: int) -> tuple[float, float, float]:
        """(position noise, heading noise, dropout uniform) of sample k (k < 0: the block before 0)."""
        block, index = divmod(k, _BLOCK)
        if block != self._block:
            rng = np.random.default_rng([int(self.params.seed), self.stream, block + 2**31])
            self._noise = rng.standard_normal((_BLOCK, 2)).tolist(), rng.random(_BLOCK).tolist()
            self._block = block
        normal, uniform = self._noise
        return normal[index][0], normal[index][1], uniform[index]

    def measure(self, k: int, lateral_offset_m: float, heading_error_rad: float) -> tuple[float, float, float, bool]:
        """(e_m, dpsi_m, y_m, valid) for sample k: a new value at an update (unless it is lost: then the last one
        and valid = False), the last one in between (valid as that update was)."""
        params = self.params
        if self._held is None or k % self.period == 0:
            position, heading, uniform = self._draws(k)
            if self._held is not None and uniform < params.dropout_probability:
                self._valid = False
            else:
                self._held = (lateral_offset_m + params.position_bias_m + params.position_noise_m * position,
                              heading_error_rad + params.heading_bias_rad + params.heading_noise_rad * heading)
                self._valid = True
        e_m, dpsi_m = self._held
        return e_m, dpsi_m, e_m + self.preview_m * math.sin(dpsi_m), self._valid
