"""``pd+smith``: the paper's PD on a Smith predictor, the classic answer to a known delay (paper, Section I).

The PD acts on y_fb = y^_fast + (y - y^_slow):

- y^_fast: the nominal model (eq. 2 at the nominal mass and the set speed, ZOH)
  driven by the command *now* and by the road where the car will be when the
  command arrives, rho(s + V N Ts): the deviation N samples ahead;
- y^_slow: what the delayed car should show now: at constant speed exactly
  y^_fast of N samples ago (the same commands, the same road), so it is read
  from y^_fast's history and a new delay estimate needs no second model;
- y - y^_slow: the measured model error (mass, friction, wind, the start).

With an exact model and delay, y = y^_slow and the PD sees the undelayed car.
The delay N is an option (``delay_s``, "told"); without it the dither-based
identifier of ``pd+pdob`` measures it (:class:`dobdrive.agent.controllers.pdob.DelayIdentifier`).
"""

from __future__ import annotations

from dobdrive.agent.controllers.paper import PAPER_KD, PAPER_KP, PD
from dobdrive.agent.controllers.pdob import DelayIdentifier, road_models
from dobdrive.agent.discretize import zoh_state_space
from dobdrive.agent.errors import InputError
from dobdrive.agent.model import path_frame_matrices, steady_cornering

__all__ = ["SmithPredictorPD"]


class SmithPredictorPD:
    """The paper's PD on a Smith predictor (see the module docstring).

    Options: ``kp``, ``kd``, ``pd_form`` (the paper's PD), ``delay_s`` (the
    round-trip delay it is told [s]; default: identified), ``dither_rad``
    (identification dither, used only without ``delay_s``).
    """

    HISTORY = 512

    def __init__(self, context, kp: float = PAPER_KP, kd: float = PAPER_KD, pd_form: str = "backward",
                 delay_s: float | None = None, dither_rad: float = 3e-3) -> None:
        self.pd = PD(context, kp, kd, pd_form)
        vehicle = context.vehicle
        dt = context.sample_time_s
        self.dt = dt
        self.speed = context.nominal_speed_mps
        self.road = context.road
        mass = vehicle.nominal_mass_kg / vehicle.nominal_friction
        self._vehicle, self._mass = vehicle, mass
        a_matrix, b_matrix = path_frame_matrices(vehicle, self.speed, mass)
        ad, bd = zoh_state_space(a_matrix, b_matrix, dt)
        self._rows = [tuple(float(v) for v in list(ad[i]) + list(bd[i, :2])) for i in range(4)]
        if delay_s is not None:
            if isinstance(delay_s, bool) or not isinstance(delay_s, (int, float)) or not 0 <= delay_s < self.HISTORY * dt:
                raise InputError(f"delay_s: must be in [0, {self.HISTORY * dt:g}) s (got {delay_s!r})")
            self._told = int(round(delay_s / dt))
            self.identifier = None
        else:
            self._told = None
            nominal, _ = road_models(vehicle, self.speed, vehicle.nominal_mass_kg, dt)
            self.identifier = DelayIdentifier(nominal, dt, amplitude_rad=dither_rad, max_delay_steps=150)
        self.reset()

    def reset(self) -> None:
        self.pd.reset()
        self._fast = [0.0] * 4
        self._fast_y = [0.0] * self.HISTORY  # y^_fast per sample (ring buffer)
        self._index = 0
        if self.identifier is not None:
            self.identifier.reset()
        self.delay_estimate_s = (self._told if self._told is not None else self.identifier.estimate_steps) * self.dt
        self.estimate = 0.0

    def warm_start(self, steering_rad: float, curvature_1pm: float) -> None:
        """Hook: both models in steady cornering, the command history full of the steady steering."""
        self.reset()
        state, _ = steady_cornering(self._vehicle, self.speed, self._mass, curvature_1pm)
        self._fast = [float(v) for v in state]
        self._fast_y = [self._fast[3]] * self.HISTORY
        if self.identifier is not None:
            self.identifier.converged = True

    @staticmethod
    def _advance(rows, state, u, rho):
        xw = state + [u, rho]
        return [sum([c * v for c, v in zip(row, xw)]) for row in rows]

    def step(self, m) -> float:
        if self.identifier is not None:
            dither = self.identifier.next_dither()
            n = self.identifier.observe(m.lateral_deviation_m)
            if not self.identifier.converged:
                n = 0  # until the first estimate the PD acts on the measurement itself
        else:
            dither = 0.0
            n = self._told
        index = self._index
        fast_y = self._fast[3]
        self._fast_y[index % self.HISTORY] = fast_y
        slow_y = self._fast_y[(index - n) % self.HISTORY]
        feedback = fast_y + (m.lateral_deviation_m - slow_y)
        u = self.pd.control(m.lateral_reference_m - feedback) + dither
        self._index = index + 1
        ahead = self.road.curvature_at(m.arc_length_m + self.speed * n * self.dt)
        self._fast = self._advance(self._rows, self._fast, u, ahead)
        self.estimate = m.lateral_deviation_m - slow_y
        self.delay_estimate_s = n * self.dt
        return u
