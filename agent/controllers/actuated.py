"""``lqr+actuator``: LQ preview control on a predictor with the steering actuator in its model; the round-trip
delay, the actuator's lag, the car's mass and its axle balance identified online by banks of hypotheses.

Why: a real drive-by-wire car has a steering actuator between the CAN bus and the tyres (Autoware's sample
vehicle: 0.24 s dead time, a first-order lag of 0.27 s) and noisy sensors (1 cm, 1e-4 rad).  ``lqr+predictor``
predicts over the delay but knows no lag, and diverges; ``pd+pdob`` survives but is slow.  This controller is
told neither the actuator's parameters nor the mass nor the tyres.

Structure (u: the command before the CAN bus; z = (dpsi, y) measured; rho(s): the road's curvature)::

    z --> one bank of steady-state Kalman predictors, every row a hypothesis of the car behind a delay of n samples
          and a first-order lag tau (6 states: eq. 2's beta, r, dpsi, y, the front-wheel angle delta and a
          steering-equivalent disturbance d):
            - every delay n = 0 .. N_max at the current (tau, mass)    -> N^ (the dead time and the CAN delay)
            - every lag of TAU_GRID_S, each with the delays near N^    -> tau^ (with the delay it trades for)
            - every (mass 0.5 .. 4 x nominal, rear cornering stiffness 0.25 .. 1.68 x nominal) at (N^, tau^)
                                                                       -> m^ (refined by a parabola), c_r^
          scored by the forgotten sum of squared innovations in units of the measured noise
      --> the control filter on the chosen model (a 7th state: an offset of the measured heading, so that
          y is offset-free with a wrong mass or a heading bias) --> x^(k|k)
      --> prediction N^ samples ahead with the commands in flight and the road where the car will be
      --> u_k = u_{k-1} + dv,  dv = -K [x_p - x1 rho; u_{k-1} + d^ - delta1 rho] - sum_j c_j (rho_j - rho_{j+1})

- K is a discrete LQ on the model with the lag, in deviations from steady cornering (x1, delta1 per unit
  curvature), so a constant curvature leaves no offset; c_j are the LQ's preview gains of the curvature ahead
  (the optimal feed-forward of a known disturbance: it steers ahead of a curve by what the lag and the car need).
  Beyond ``robust_delay_s`` the state weights shrink as (robust_delay / N^ Ts)^2: a longer prediction multiplies
  the model's errors, and wants gentler feedback.
- From a rest start no command arrives for N Ts: "no command has arrived yet" explains the measurements, and all
  the hypotheses with delays beyond the elapsed time tie.  The controller then plans with ``prior_delay_s`` (or the
  elapsed time, when longer); the first response shows the delay; the mass is identified next; the lag only once
  delay and mass have held for ``SETTLE_LAG_S`` (right after a first response a heavier car and a slower lag
  explain it alike).  On a steady start the noise-driven commands and a small held dither (``dither_rad``) excite
  the hypotheses.
- The axle balance: the mass hypotheses scale both axles' stiffness over the mass alike, and a car that is not the
  nominal one (CommonRoad's single-track model runs one tyre on both axles: neutral steer, its c_r / c_f 0.32 x
  eq21's) needs a rear stiffness of its own.  Mass and rear stiffness are one bank of pairs: a quiet steady state
  shows chiefly m / c_r (the steady side-slip), so the pairs along m / c_r = const score alike within a few units
  on the eq21 car, and a move of the rear stiffness needs ``rear_evidence`` (1000: the eq21 car keeps 1 x; the
  CommonRoad car at 90 km/h finds 0.30-0.42 x, at 50 km/h the evidence stays below it and the mass absorbs the
  balance).  Each step moves to the best of the 3 x 3 neighbouring pairs.
- The command is limited to +-``max_steer_rad``; the bank sees what was sent.  The controller does not know the
  actuator's angle or rate limits; its commands stay far inside Autoware's (1 rad, 5 rad/s) on the paper's roads.

The per-sample work is a few numpy operations on a (~700, 6) bank; models, gains and prediction powers are
computed when a (speed, mass, lag, rear stiffness) is first visited.  The Riccati equations are solved in
:mod:`dobdrive.agent.controllers.actuated_models` with the models and gains (structure-preserving doubling, numpy
only; the tests check them against python-control); the bank's identification is
:mod:`dobdrive.agent.controllers.actuated_identification`'s.  Their public names are importable from here.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from dobdrive.agent.controllers.actuated_identification import (
    EVIDENCE,
    NEAR_STEPS,
    NOISE_FLOOR,
    TIE,
    WINDOW_STEPS,
    BankIdentification,
)
from dobdrive.agent.controllers.actuated_models import (
    MASS_QUANTUM,
    MEASUREMENT,
    PREVIEW_MAX_STEPS,
    ControlModel,
    HypothesisGrid,
    Noise,
    dare,
    kalman_gain,
    lag_model,
    lq_preview,
)
from dobdrive.agent.controllers.contract import option_in_range
from dobdrive.agent.controllers.predictor import HistoryHooks
from dobdrive.agent.model import steady_cornering
from dobdrive.agent.plants import SpeedCells

__all__ = ["ActuatorLQR", "lag_model", "dare", "kalman_gain", "lq_preview", "TAU_GRID_S", "MASS_FACTORS",
           "REAR_FACTORS", "MASS_QUANTUM", "PREVIEW_MAX_STEPS", "EVIDENCE", "TIE", "NEAR_STEPS", "WINDOW_STEPS",
           "NOISE_FLOOR"]

TAU_GRID_S = (0.0, 0.03, 0.06, 0.1, 0.15, 0.21, 0.28, 0.37, 0.5, 0.7)  # the lag hypotheses [s]
MASS_FACTORS = tuple(2.0 ** (i / 8.0) for i in range(-8, 17))  # 0.5 .. 4 x the nominal mass, 9% apart
REAR_FACTORS = tuple(2.0 ** (i / 4.0) for i in range(-8, 4))  # 0.25 .. 1.68 x the nominal c_r, 19% apart
SCHEDULE_RATIO = 0.02  # speed cells of the models (relative width)
SMOOTHING_S = 0.2  # the refined mass is smoothed over this time [s]
SETTLE_S = 0.2  # the mass moves only once the delay and the lag have held this long [s]
SETTLE_LAG_S = 2.0  # the lag moves only once delay, mass and lag have held this long [s]
MASS_HOLD_S = 0.05  # the mass moves by at most one hypothesis per this time [s]
NOISE_MEMORY_S = 2.0  # the measurement noise is estimated over this time [s]
HEADING_WALK = 1e-8  # [rad^2 per sample] the control filter's random walk of the heading: it keeps the filter's
#                      heading gain moderate, which a delay or lag that is a little off needs (tested)


class ActuatorLQR(BankIdentification, HistoryHooks):
    """LQ preview control with the steering actuator in the model; delay, lag, mass and rear stiffness identified
    (module doc).

    Parameters
    ----------
    context : ControllerContext
    max_delay_s : float
        The longest round-trip delay (CAN delay and actuator dead time) it looks for [s], in [0, 3].
    q_lateral, q_heading, r_steer, r_rate : float
        LQ weights on y [1/m^2], dpsi [1/rad^2], the command off the steady one [1/rad^2] and its change per
        sample [1/rad^2].
    robust_delay_s : float
        Beyond this predicted delay [s] the state weights shrink as (robust_delay / delay)^2.
    dither_rad, dither_hold_s : float
        A seeded random +-dither_rad [rad], held for dither_hold_s [s], on the command (0: none).
    memory_s : float
        Forgetting time of the hypotheses' scores [s].
    heading_noise_rad, position_noise_m : float
        The measurement noise the filters are designed for [rad], [m] (the scores use the measured noise).
    disturbance_rate, control_disturbance_rate : float
        Random walk of the steering-equivalent disturbance d [rad/sqrt(s)] in the bank and in the control filter.
    max_steer_rad : float
        The command's limit [rad].
    lag_evidence, near_evidence, far_evidence : float
        Cost differences (chi-square units) that move the lag, the delay by up to ``NEAR_STEPS`` samples, and
        farther (the first response of a rest start moves it at once).
    rear_evidence : float
        Cost difference that moves the rear cornering stiffness (the mass moves on ``EVIDENCE``).
    prior_delay_s, prior_lag_s : float
        The delay [s] planned with while no command has shown, and the lag [s] assumed until identified.
    identify_mass, identify_lag, identify_rear : bool
        False: the nominal mass, no lag, the nominal rear stiffness.
    delay_s, time_constant_s, mass_kg, rear_stiffness_factor : float or None
        Tell it the delay [s], the lag [s], the virtual mass [kg] or the rear cornering stiffness relative to the
        vehicle's (that part is then not identified).
    seed : int
        Seed of the dither.
    """

    def __init__(self, context, max_delay_s: float = 1.5, q_lateral: float = 1.0, q_heading: float = 0.1,
                 r_steer: float = 10.0, r_rate: float = 1.0, robust_delay_s: float = 0.5, dither_rad: float = 1e-4,
                 dither_hold_s: float = 0.1, memory_s: float = 4.0, heading_noise_rad: float = 1e-4,
                 position_noise_m: float = 0.01, disturbance_rate: float = 0.003,
                 control_disturbance_rate: float = 3e-4, max_steer_rad: float = 0.5, lag_evidence: float = 50.0,
                 near_evidence: float = 20.0, far_evidence: float = 500.0,
                 rear_evidence: float = 1000.0, prior_delay_s: float = 0.5,
                 prior_lag_s: float = 0.21, identify_mass: bool = True, identify_lag: bool = True,
                 identify_rear: bool = True, delay_s: float | None = None, time_constant_s: float | None = None,
                 mass_kg: float | None = None, rear_stiffness_factor: float | None = None, seed: int = 1) -> None:
        dt = context.sample_time_s
        self.dt = dt
        max_delay_s = option_in_range("max_delay_s", max_delay_s, 0.0, 3.0)
        self.max_steps = int(round(max_delay_s / dt))
        self._weights = (option_in_range("q_heading", q_heading, 0.0, 1e9),
                         option_in_range("q_lateral", q_lateral, 0.0, 1e9),
                         option_in_range("r_steer", r_steer, 0.0, 1e9, low_open=True),
                         option_in_range("r_rate", r_rate, 0.0, 1e12, low_open=True))
        self._robust_delay = option_in_range("robust_delay_s", robust_delay_s, dt, 10.0)
        self.dither_rad = option_in_range("dither_rad", dither_rad, 0.0, 0.1)
        self._dither_hold = max(1, int(round(option_in_range("dither_hold_s", dither_hold_s, 0.0, 10.0) / dt)))
        self.forgetting = 1.0 - dt / option_in_range("memory_s", memory_s, dt, 1e6)
        self._set_noise(heading_noise_rad, position_noise_m, disturbance_rate, control_disturbance_rate)
        self.max_steer = option_in_range("max_steer_rad", max_steer_rad, 0.0, 1.5, low_open=True)
        self._lag_evidence = option_in_range("lag_evidence", lag_evidence, EVIDENCE, 1e9)
        self._near_evidence = option_in_range("near_evidence", near_evidence, EVIDENCE, 1e9)
        self._far_evidence = option_in_range("far_evidence", far_evidence, EVIDENCE, 1e9)
        self._rear_evidence = option_in_range("rear_evidence", rear_evidence, EVIDENCE, 1e9)
        self.seed = int(seed)
        self._vehicle = context.vehicle
        self._set_masses_and_rears(mass_kg, identify_mass, rear_stiffness_factor, identify_rear)
        self._set_lags_and_delays(time_constant_s, identify_lag, prior_lag_s, delay_s, prior_delay_s, max_delay_s)
        self._width = 2 * WINDOW_STEPS + 1 if len(self._delays) > 1 else 1
        self._smoothing = dt / SMOOTHING_S
        self._settle = int(round(SETTLE_S / dt))
        self._settle_lag = int(round(SETTLE_LAG_S / dt))
        self._mass_hold = int(round(MASS_HOLD_S / dt))
        self._noise_gain = dt / NOISE_MEMORY_S
        self.road = context.road
        self.set_speed = float(context.nominal_speed_mps)
        self.speed = self.set_speed
        self._cells = SpeedCells(lambda v: v, self.set_speed, ratio=SCHEDULE_RATIO)
        self._grid_cache, self._control_cache, self._gain_cache = {}, {}, {}
        # command history and previewed curvatures: doubled ring buffers, any window is one contiguous slice
        self._size = self.max_steps + 8
        self._rho_half = self.max_steps + PREVIEW_MAX_STEPS + 8
        self.reset()

    # -- set-up: the options' hypotheses ---------------------------------------------------------------------
    def _set_noise(self, heading_noise_rad: float, position_noise_m: float, disturbance_rate: float,
                   control_disturbance_rate: float) -> None:
        """The noise models of the bank's filters and of the control filter, the options checked.

        Parameters
        ----------
        heading_noise_rad, position_noise_m : float
            The measurement noise both are designed for [rad], [m].
        disturbance_rate, control_disturbance_rate : float
            The random walk of the disturbance d in the bank and in the control filter [rad/sqrt(s)].
        """
        heading = option_in_range("heading_noise_rad", heading_noise_rad, 0.0, 1.0, low_open=True)
        position = option_in_range("position_noise_m", position_noise_m, 0.0, 10.0, low_open=True)
        rate = option_in_range("disturbance_rate", disturbance_rate, 0.0, 10.0, low_open=True)
        control_rate = option_in_range("control_disturbance_rate", control_disturbance_rate, 0.0, 10.0, low_open=True)
        self.noise = Noise(heading, position, rate, self.dt)
        self.control_noise = Noise(heading, position, control_rate, self.dt, HEADING_WALK)

    def _set_masses_and_rears(self, mass_kg: float | None, identify_mass: bool, rear_stiffness_factor: float | None,
                              identify_rear: bool) -> None:
        """The hypotheses of the virtual mass [kg] and of the rear cornering stiffness (a factor on the vehicle's,
        one parameter set each): the grids, one told value, or the nominal one alone."""
        nominal_mass = self._vehicle.nominal_mass_kg / self._vehicle.nominal_friction
        if mass_kg is not None:
            nominal_mass = option_in_range("mass_kg", mass_kg, 100.0, 1e5)
        factors = MASS_FACTORS if identify_mass and mass_kg is None else (1.0,)
        self._masses = nominal_mass * np.array(factors)
        self._log_masses = np.log(self._masses)
        self._nominal_mass_index = factors.index(1.0)
        if rear_stiffness_factor is not None:
            rears = (option_in_range("rear_stiffness_factor", rear_stiffness_factor, 0.01, 100.0),)
        else:
            rears = REAR_FACTORS if identify_rear else (1.0,)
        self._rears = np.array(rears)
        self._nominal_rear_index = int(np.argmin(np.abs(np.log(self._rears))))
        rear = self._vehicle.cornering_stiffness_rear_npr
        self._vehicles = [replace(self._vehicle, cornering_stiffness_rear_npr=rear * float(f)) for f in rears]

    def _set_lags_and_delays(self, time_constant_s: float | None, identify_lag: bool, prior_lag_s: float,
                             delay_s: float | None, prior_delay_s: float, max_delay_s: float) -> None:
        """The hypotheses of the lag [s] and of the delay [samples] (the grids, or one told value) and the priors
        planned with until they are identified."""
        dt = self.dt
        if time_constant_s is not None:
            self._taus = np.array([option_in_range("time_constant_s", time_constant_s, 0.0, 5.0)])
        else:
            self._taus = np.array(TAU_GRID_S if identify_lag else (0.0,))
        self._prior_tau = option_in_range("prior_lag_s", prior_lag_s, 0.0, 5.0)
        if delay_s is not None:
            delay_s = option_in_range("delay_s", delay_s, 0.0, max_delay_s)
        self._delays = np.arange(self.max_steps + 1) if delay_s is None else np.array([int(round(delay_s / dt))])
        prior = option_in_range("prior_delay_s", prior_delay_s, 0.0, max_delay_s)
        self._prior_delay = int(np.argmin(np.abs(self._delays * dt - prior)))

    # -- models ---------------------------------------------------------------------------------------------
    def _cell_speed(self) -> tuple[int, float]:
        cell = self._cells.index(self.speed)
        return cell, self._cells.speed_of(cell)

    def _gain(self, cell: int, speed: float, tau: float) -> np.ndarray:
        key = (cell, tau)
        gain = self._gain_cache.get(key)
        if gain is None:
            a, _, b_rho = lag_model(self._vehicles[self._nominal_rear_index], speed,
                                    float(self._masses[self._nominal_mass_index]), tau, self.dt)
            gain = self._gain_cache[key] = kalman_gain(a, MEASUREMENT, self.noise.process(b_rho), self.noise.r)[0]
        return gain

    def _grid(self) -> HypothesisGrid:
        cell, speed = self._cell_speed()
        grid = self._grid_cache.get(cell)
        if grid is None:
            gains = [self._gain(cell, speed, float(tau)) for tau in self._taus]
            grid = self._grid_cache[cell] = HypothesisGrid(self._vehicles, speed, self._taus, self._masses, self.dt, gains)
        return grid

    def _control(self) -> ControlModel:
        cell, speed = self._cell_speed()
        key = (cell, self._mass_step, self._tau_index, self._rear_index)
        model = self._control_cache.get(key)
        if model is None:
            model = self._control_cache[key] = ControlModel(self._vehicles[self._rear_index], speed,
                                                        MASS_QUANTUM ** self._mass_step,
                                                        float(self._taus[self._tau_index]), self.dt, self.max_steps,
                                                        self._weights, self.control_noise, self.noise)
        return model

    def _weight_scale(self, n: int) -> float:
        """(robust_delay / delay)^2 beyond ``robust_delay_s``, on a grid of 10% steps (a few LQ designs per model)."""
        delay = n * self.dt
        if delay <= self._robust_delay:
            return 1.0
        return 0.9 ** round(math.log((self._robust_delay / delay) ** 2) / math.log(0.9))

    def _fill(self, command: float, curvature_1pm: float) -> None:
        self._u = np.full(2 * self._size, float(command))
        self._rho = np.zeros(2 * self._rho_half)
        self._rho_until = 0  # samples 0 .. until - 1 have a previewed curvature
        self._mass_index = self._nominal_mass_index
        self._rear_index = self._nominal_rear_index
        self._tau_index = int(np.argmin(np.abs(self._taus - self._prior_tau)))
        self._delay_index = self._prior_delay
        self._log_mass = float(self._log_masses[self._mass_index])
        self._mass_step = int(round(self._log_mass / math.log(MASS_QUANTUM)))
        state = self._steady(float(self._masses[self._mass_index]), command, curvature_1pm)
        n_delays = len(self._delays)
        self._lag_rows = slice(n_delays, n_delays + len(self._taus) * self._width)
        n_rears = len(self._rears)
        self._mass_rows = slice(self._lag_rows.stop, self._lag_rows.stop + len(self._masses) * n_rears)
        self._bank = np.tile(state, (self._mass_rows.stop, 1))
        for j, mass in enumerate(self._masses):  # every (mass, rear) hypothesis in its own steady state
            for b in range(n_rears):
                self._bank[self._mass_rows.start + j * n_rears + b] = self._steady(float(mass), command,
                                                                                   curvature_1pm, b)
        self._cost = np.zeros(self._mass_rows.stop)
        self._lags = np.zeros(self._mass_rows.stop, dtype=int)
        self._lags[:n_delays] = self._delays
        self._anchor = int(self._delays[self._delay_index])
        self._was_blind = True
        self._lags_key = None
        self._set_lags(True)
        self._z_last = []
        self._noise_var = [self.noise.r[0, 0], self.noise.r[1, 1]]  # until measured: the assumed noise
        self._since_delay = self._since_anchor = self._since_mass = self._since_lag = 0
        self._x = np.append(state, 0.0)  # the control filter: the six states and the heading offset
        self._control_delay = None
        self._index = 0
        self._first = True
        self._last_rho = float(curvature_1pm)
        self._rng = np.random.default_rng(self.seed)
        self._dither_sign = 0.0
        self.estimate = 0.0
        self.delay_estimate_s = float(self._delays[self._delay_index]) * self.dt
        self.time_constant_estimate_s = float(self._taus[self._tau_index])
        self.mass_estimate_kg = MASS_QUANTUM ** self._mass_step
        self.rear_stiffness_estimate = float(self._rears[self._rear_index])

    def _steady(self, mass_kg: float, command: float, curvature_1pm: float, rear_index: int | None = None
                ) -> np.ndarray:
        """A hypothesis in steady cornering with ``command`` as the front-wheel angle (what its model needs beyond
        that is the disturbance d); the rear stiffness the current one unless given."""
        state = np.zeros(6)
        state[4] = command
        if curvature_1pm:
            vehicle = self._vehicles[self._rear_index if rear_index is None else rear_index]
            x, delta = steady_cornering(vehicle, self.speed, mass_kg, curvature_1pm)
            state[:4] = x
            state[5] = delta - command
        return state

    # -- curvature preview, command history, dither ------------------------------------------------------------
    def _preview(self, k: int, until: int, arc_length_m: float) -> None:
        """The curvature of samples up to ``until`` - 1, each previewed once, from where the car is at sample k."""
        half, road = self._rho_half, self.road
        for j in range(max(self._rho_until, k), until):
            value = float(road.curvature_at(arc_length_m + self.speed * (j - k) * self.dt))
            self._rho[j % half] = self._rho[j % half + half] = value
        self._rho_until = max(self._rho_until, until)

    def _rho_window(self, start: int, count: int) -> np.ndarray:
        i = start % self._rho_half
        return self._rho[i:i + count]

    def _u_window(self, start: int, count: int) -> np.ndarray:
        i = start % self._size
        return self._u[i:i + count]

    def _dither(self) -> float:
        """A seeded random +-dither_rad held for dither_hold samples: slow enough for a lag and a delay to show in
        the heading, with zero mean."""
        if not self.dither_rad:
            return 0.0
        if self._index % self._dither_hold == 0:
            self._dither_sign = 1.0 if self._rng.random() < 0.5 else -1.0
        return self.dither_rad * self._dither_sign

    # -- the step --------------------------------------------------------------------------------------------
    def step(self, m) -> float:
        """Steering command [rad] from the measured heading error and deviation, and the road ahead."""
        k = self._index
        z = np.array([m.heading_error_rad, m.lateral_deviation_m - m.lateral_reference_m])
        valid = bool(getattr(m, "valid", True))  # a lost update: predict only
        if self._first:
            self._bank[:, 2:4] = z
            self._x[3] = z[1]
            self._x[6] = z[0] - self._x[2]  # the heading its steady state does not explain
            self._first = False
        else:
            self._update_bank(k, z, valid)
        n = int(self._delays[self._delay_index])
        self._preview(k, k + n + PREVIEW_MAX_STEPS + 2, m.arc_length_m)
        cell = self._control()
        x = self._x
        if n != self._control_delay:
            # another delay: its hypothesis' state (the commands it says have arrived); the control filter keeps
            # its own, slower, disturbance estimates
            x[:5] = self._bank[self._delay_index, :5]
            self._control_delay = n
        else:
            x[:6] = cell.a @ x[:6] + cell.b_u * self._u[(k - 1 - n) % self._size] + cell.b_rho * self._last_rho
            if valid:
                x += cell.kf @ (z - np.array([x[2] + x[6], x[3]]))
        state = x[:6]
        if n:  # n samples ahead, with the commands in flight and the road then
            predicted = (cell.powers[n] @ state + self._u_window(k - n, n) @ cell.g_u[n - 1::-1]
                         + self._rho_window(k, n) @ cell.g_rho[n - 1::-1])
        else:
            predicted = state
        rho_then = float(self._rho_window(k + n, 1)[0])
        disturbance = float(predicted[5])
        u_prev = float(self._u[(k - 1) % self._size])
        xi = np.empty(6)
        xi[:5] = predicted[:5] - cell.x1 * rho_then
        xi[4] += disturbance  # the effective front-wheel angle
        xi[5] = u_prev + disturbance - cell.delta1 * rho_then  # the effective command now, off the steady one
        gain, preview = cell.lq(self._weight_scale(n))
        ahead = self._rho_window(k + n, len(preview) + 1)
        u = u_prev - float(gain @ xi) - float(preview @ (ahead[:-1] - ahead[1:])) + self._dither()
        u = max(-self.max_steer, min(self.max_steer, u))
        slot = k % self._size
        self._u[slot] = self._u[slot + self._size] = u
        self._last_rho = float(self.road.curvature_at(m.arc_length_m))
        self._index = k + 1
        self.estimate = disturbance
        self.delay_estimate_s = n * self.dt
        self.time_constant_estimate_s = float(self._taus[self._tau_index])
        self.mass_estimate_kg = MASS_QUANTUM ** self._mass_step
        self.rear_stiffness_estimate = float(self._rears[self._rear_index])
        return u
