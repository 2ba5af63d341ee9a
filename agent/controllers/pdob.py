"""``pd+pdob``: dobdrive's delay-tolerant path follower (a preview DOB that identifies the delay).

The published CDOB (:class:`dobdrive.agent.controllers.paper.PDCDOB`) removes the delay
from the characteristic equation but passes disturbances through (eq. 20 -> 1);
on a curved road the curvature is such a disturbance and the CDOB loop drifts
(docs/paper-notes.md s. 5, README "Delay").  :class:`PreviewDOB` ("pd+pdob") is
dobdrive's delay-tolerant design.  It is *not told* the delay: it measures it.

Structure (u: steering command before the CAN delay, y: measured deviation,
s: measured arc length, V: speed)::

                 road map rho(s)                       dither w (+-a, high-passed PRBS)
                     |                                     |
      s --> [ preview s + V N^ dt ] --> [ -F(z) ] --> u_ff  |
                                                      |     v
      y --> [ C_slow(z) ] ---------------------- u_fb -(+)-(+)--> u --> [ z^-N (CAN) ] --> vehicle
      |                                               ^ -d^
      +--> [ Q/G_n ] --(+)-------------------------- d^     |
              [ Q ] <-- u[k - N^] + F(z) rho(s) <---------- u
      y --> [ Q_c/G_n ] --> v --> correlate with w[k - n] --> N^ = argmax_n - lag

- u_ff = -F(z) rho(s + V N^ dt): model inversion of the road, F = G_rho / G_n
  (curvature -> y over steering -> y, both ZOH; the common double integrator
  cancels, F is proper and stable), previewed by the identified delay.
- d^ = (Q / G_n) y - Q (u[k - N^] + F rho(s)): a DOB whose nominal model is the
  *delayed* G_n z^-N^ with the known road effect removed, so it estimates only
  what the model does not know (mass, friction, wind, timing).  Q is the
  critically damped low-pass of eq. 22 with its bandwidth doubled (4 rad/s).
- theta: the static part of d^ that follows the road (d^ ~ theta Q rho: the
  understeer the nominal mass gets wrong) is learned by normalised LMS and added
  to the road inversion, so the preview, not the late DOB, removes it.
- C_slow: PD with kp, kd scheduled as (V_nom / V)^2, stable for delays up to
  the identification range at every corner of the box.
- N^: the dither w passes through the CAN delay and the vehicle; v = (Q_c / G_n) y
  recovers it (Q_c = Q_CDOB, eq. 25); the lag of the peak of the correlation of v
  with past w, minus the model's own lag, is the round-trip delay.  Exponential
  forgetting lets it track a delay that changes at run time.

G_n here is derived from the parameter set at the measured speed and the nominal
mass (speed scheduling; the speed is measured, the mass is not).
"""

from __future__ import annotations

import numpy as np

from dobdrive.agent.discretize import DiscreteTF, q_cdob_z, zoh_state_space, zoh_tf
from dobdrive.agent.errors import InputError
from dobdrive.agent.filters import DigitalFilter
from dobdrive.agent.model import DEVIATION_OUTPUT, path_frame_matrices, siso_numerator
from dobdrive.agent.params import MPS_PER_KMH, VehicleParams
from dobdrive.agent.plants import SpeedCells

__all__ = ["PreviewDOB", "DelayIdentifier", "road_models", "q_lowpass_z"]

ROAD_POWER_SMOOTHING = 1e-3  # per-sample smoothing of the road regressor's power
STEADY_SPEED_SAMPLES = 500  # theta is learned only after this many samples in one speed cell
SCHEDULE_RATIO = 0.02  # speed cells of the scheduled models
SCHEDULE_MIN_MPS = 5.0


def q_lowpass_z(bandwidth_rps: float, dt: float) -> DiscreteTF:
    """ZOH of the critically damped Q(s) = 1 / ((s / w)^2 + 2 s / w + 1); w = 2 rad/s is eq. 22."""
    if not bandwidth_rps > 0:
        raise InputError(f"q_bandwidth_rps: must be > 0 rad/s (got {bandwidth_rps})")
    w = float(bandwidth_rps)
    return zoh_tf((1.0,), (1.0 / (w * w), 2.0 / w, 1.0), dt)


def road_models(params: VehicleParams, speed_mps: float, mass_kg: float, dt: float) -> tuple[DiscreteTF, DiscreteTF]:
    """ZOH models y/delta_f = G_n(z) and the road inversion F(z) = G_rho(z) / G_n(z).

    Both inputs see the same (A, C), so G_rho / G_n is the ratio of the two ZOH
    numerators: the common denominator (with its double integrator) cancels.
    """
    a_matrix, b_matrix = path_frame_matrices(params, speed_mps, mass_kg)
    ad, bd = zoh_state_space(a_matrix, b_matrix, dt)
    den = np.real(np.poly(ad))
    steering_num, road_num = (siso_numerator(ad, bd[:, col], DEVIATION_OUTPUT) for col in (0, 1))
    gn = DiscreteTF.from_coefficients(steering_num, den, dt)
    road = DiscreteTF.from_coefficients(road_num, steering_num, dt)
    return gn, road


class DelayIdentifier:
    """Round-trip delay from a dither: N^ = argmax_n sum_k v_k w_{k-n} - lag.

    Parameters
    ----------
    nominal : DiscreteTF
        G_n(z) used to recover the input from the output.
    dt : float
        Sample time [s].
    amplitude_rad : float
        Dither amplitude a [rad]; the dither is a (p_k - 2 p_{k-1} + p_{k-2}) / 4 for
        a seeded random +-1 sequence p: a second difference, so that its response
        through the double-integrating vehicle stays bounded.
    max_delay_steps : int
        Identification range [samples].
    forgetting : float
        Per-sample forgetting factor of the correlation.
    seed : int
        Seed of the dither sequence (runs are deterministic).
    initial_steps : int
        Estimate before enough data arrived.
    """

    BLOCK = 20  # samples per correlation update
    HYSTERESIS = 1.1  # a new lag must correlate 10% better than the current one
    SHAPE = (0.25, -0.5, 0.25)  # dither = a * (SHAPE convolved with p)

    def __init__(self, nominal: DiscreteTF, dt: float, amplitude_rad: float = 1e-3, max_delay_steps: int = 150,
                 forgetting: float = 0.9995, seed: int = 1, initial_steps: int = 50) -> None:
        self.nominal = nominal
        self.dt = dt
        self.amplitude_rad = float(amplitude_rad)
        self.max_delay_steps = int(max_delay_steps)
        self.forgetting = float(forgetting)
        self.seed = int(seed)
        self.initial_steps = int(initial_steps)
        self._inverse = q_cdob_z(dt) / nominal
        self.lag_steps = self._model_lag()
        self._recover = DigitalFilter(self._inverse)
        self.reset()

    def _model_lag(self) -> int:
        """Lag of the correlation peak through the undelayed nominal model.

        The response h of v to an input impulse, correlated with the dither's own
        autocorrelation (the autocorrelation of SHAPE, since p is white).
        """
        plant = DigitalFilter(self.nominal)
        recover = DigitalFilter(self._inverse)
        response = []
        for i in range(60):
            response.append(recover.step(plant.output()))
            plant.step(1.0 if i == 0 else 0.0)
        autocorrelation = np.correlate(self.SHAPE, self.SHAPE, "full")  # lags -m..m
        m = len(self.SHAPE) - 1
        expected = np.correlate(np.asarray(response), autocorrelation, "full")[m: m + len(response)]
        return int(np.argmax(expected))

    def reset(self) -> None:
        """Forget everything (the dither sequence restarts too)."""
        self._rng = np.random.default_rng(self.seed)
        self._chunk = [float(v) for v in self._rng.choice((-1.0, 1.0), size=4096)]
        self._chunk_index = 0
        self._signs = [0.0] * len(self.SHAPE)
        self._recover.reset()
        span = self.max_delay_steps + self.BLOCK
        self._dither_history = [0.0] * span
        self._v_block: list[float] = []
        self._correlation = np.zeros(self.max_delay_steps + 1)
        self._energy = 0.0
        self.estimate_steps = self.initial_steps
        self.converged = False  # True once there was enough dither energy for a first estimate

    def next_dither(self) -> float:
        """The dither sample to add to this step's command [rad]."""
        if self._chunk_index == len(self._chunk):
            self._chunk = [float(v) for v in self._rng.choice((-1.0, 1.0), size=4096)]
            self._chunk_index = 0
        signs = self._signs
        signs.insert(0, self._chunk[self._chunk_index])
        signs.pop()
        self._chunk_index += 1
        dither = self.amplitude_rad * sum(c * p for c, p in zip(self.SHAPE, signs))
        self._dither_history.append(dither)
        return dither

    def observe(self, lateral_deviation_m: float) -> int:
        """Feed the measured deviation of this step; returns the current estimate [samples]."""
        self._v_block.append(self._recover.step(lateral_deviation_m))
        if len(self._v_block) == self.BLOCK:
            self._update()
        return self.estimate_steps

    def _update(self) -> None:
        block = self.BLOCK
        n_max = self.max_delay_steps
        v = np.asarray(self._v_block)
        w = np.asarray(self._dither_history[-(n_max + block):])
        # c[n] += sum_j v_j w_{j-n}; w[-block:] are this block's dither samples
        lagged = np.lib.stride_tricks.sliding_window_view(w, block)[::-1]  # row n: w shifted by n
        decay = self.forgetting**block
        self._correlation = self._correlation * decay + lagged @ v
        self._energy = self._energy * decay + float(np.dot(w[-block:], w[-block:]))
        self._v_block = []
        del self._dither_history[:block]
        if self.amplitude_rad > 0 and self._energy > 50.0 * self.amplitude_rad**2:
            correlation = self._correlation
            peak = int(np.argmax(correlation))
            current = min(self.estimate_steps + self.lag_steps, n_max)
            # hysteresis: move only to a clearly better lag (noise must not make the estimate jump)
            if not self.converged or correlation[current] <= 0.0 or correlation[peak] > self.HYSTERESIS * correlation[current]:
                self.estimate_steps = min(max(peak - self.lag_steps, 0), n_max)
            self.converged = True


class PreviewDOB:
    """Delay-tolerant path follower ``pd+pdob`` (see the module docstring for the structure).

    Parameters
    ----------
    context : ControllerContext
        The nominal model comes from ``context.vehicle`` at the nominal mass and
        the set speed (scheduled on the measured speed); the road ahead from ``context.road``.
    kp, kd : float
        Slow PD gains at the nominal speed, backward form kp + kd (1 - z^-1) / dt
        with kd in [rad s/m]; scaled by (V_nom / V)^2.
    dither_rad : float
        Identification dither amplitude [rad].
    q_bandwidth_rps : float
        Bandwidth of the DOB's Q filter [rad/s].
    learn_rate : float
        Normalised LMS rate of the road-gain correction theta [1/s] (0: off).
    identification_max_s : float
        Longest round-trip delay the identifier looks for [s].
    dither_seed : int
        Seed of the dither sequence.
    """

    HISTORY = 512  # command history [samples], must exceed the identification range

    def __init__(self, context, kp: float = 0.004, kd: float = 0.012, dither_rad: float = 3e-3,
                 q_bandwidth_rps: float = 4.0, learn_rate: float = 0.05, identification_max_s: float = 1.5,
                 dither_seed: int = 1) -> None:
        params = context.vehicle
        dt = context.sample_time_s
        self.params = params
        self.speed_mps = float(context.nominal_speed_mps)
        self._set_speed = self.speed_mps
        self.road = context.road
        self.dt = dt
        self.learn_rate = float(learn_rate)
        scale = (params.nominal_speed_kmh * MPS_PER_KMH / self.speed_mps) ** 2
        self._kp = kp * scale
        self._kd = kd * scale / dt
        self.nominal, self.road_inverse = road_models(params, self.speed_mps, params.nominal_mass_kg, dt)
        q_filter = q_lowpass_z(q_bandwidth_rps, dt)
        self._q_tf = q_filter
        max_steps = int(round(identification_max_s / dt))
        if max_steps >= self.HISTORY:
            raise InputError(f"identification_max_s: must be below {self.HISTORY * dt:g} s (got {identification_max_s:g})")
        self.identifier = DelayIdentifier(self.nominal, dt, amplitude_rad=dither_rad, max_delay_steps=max_steps,
                                          seed=dither_seed)
        self._q_over_gn = DigitalFilter(q_filter / self.nominal)
        self._q_u = DigitalFilter(q_filter)
        self._ff_preview = DigitalFilter(self.road_inverse)
        self._ff_now = DigitalFilter(self.road_inverse)
        self._q_road = DigitalFilter(q_filter)

        def cell(speed_mps: float) -> tuple:
            gn, road = road_models(params, speed_mps, params.nominal_mass_kg, dt)
            return q_filter / gn, road, q_cdob_z(dt) / gn

        self._cells = SpeedCells(cell, self._set_speed, SCHEDULE_RATIO, SCHEDULE_MIN_MPS)
        self._cell = 0
        self.reset()

    def reset(self) -> None:
        """Back to rest (the command history is zero)."""
        self._last_error = 0.0
        for filt in (self._q_over_gn, self._q_u, self._q_road):
            filt.reset()
        # the road inversion starts settled on the curvature at the start (arc length 0): a curvature
        # step through the exact inversion F would be an impulse-like steering command
        rho_start = self.road.curvature_at(0.0)
        self._ff_preview.reset(rho_start)
        self._ff_now.reset(rho_start)
        self.identifier.reset()
        self._road_power = 1e-12
        self.road_gain_correction = 0.0
        self._steady_samples = STEADY_SPEED_SAMPLES
        self._history = [0.0] * self.HISTORY
        self._index = 0
        self.estimate = 0.0
        self.delay_estimate_s = self.identifier.estimate_steps * self.dt

    def schedule_speed(self, speed_mps: float) -> None:
        """Hook: the models switch per speed cell; the preview distance and the PD gains follow."""
        cell = self._cells.index(speed_mps)
        if cell == self._cell:
            return
        q_over_gn, road, recover = self._cells.get(cell)
        self._q_over_gn.retune(q_over_gn)
        self._ff_preview.retune(road)
        self._ff_now.retune(road)
        self.identifier._recover.retune(recover)
        self._cell = cell
        self._steady_samples = 0
        v = self._cells.speed_of(cell)
        scale = (self.speed_mps / v) ** 2
        self._kp *= scale
        self._kd *= scale
        self.speed_mps = v

    def warm_start(self, steering_rad: float, curvature_1pm: float) -> None:
        """Hook: prepare a steady-state start on an arc of constant curvature.

        The command history holds the steady steering angle and the road filters
        sit at their steady state; the warm-up's road is the arc, then (from the
        run's start on) the real road, which the preview sees before t = 0.
        """
        self.reset()
        # on the warm-up arc the DOB acts from the first sample: the warm-up is long enough to
        # settle it (from rest it waits for the first delay estimate)
        self.identifier.converged = True
        self._history = [float(steering_rad)] * self.HISTORY
        self._ff_preview.reset(curvature_1pm)
        self._ff_now.reset(curvature_1pm)

    def step(self, m) -> float:
        """Steering command [rad] from the measured deviation [m] and arc length [m]."""
        lateral_deviation_m = m.lateral_deviation_m
        arc_length_m = m.arc_length_m
        dither = self.identifier.next_dither()
        n_hat = self.identifier.observe(lateral_deviation_m)
        index = self._index
        size = self.HISTORY
        error = m.lateral_reference_m - lateral_deviation_m
        u_fb = self._kp * error + self._kd * (error - self._last_error)
        self._last_error = error
        road = self.road
        # road inversion previewed by the identified delay: the command acts n_hat samples later
        rho_ahead = road.curvature_at(arc_length_m + self.speed_mps * n_hat * self.dt)
        rho_now = road.curvature_at(arc_length_m)
        theta = self.road_gain_correction
        u_ff = -self._ff_preview.step(rho_ahead) - theta * rho_ahead
        road_now = self._ff_now.step(rho_now) + theta * rho_now
        # DOB on the delayed model G_n z^-n_hat, the known road effect removed
        q_y = self._q_over_gn.step(lateral_deviation_m)
        # the DOB acts once the delay is known: with a wrong delay model it would fight the car
        d_hat = q_y - self._q_u.output() if self.identifier.converged else 0.0
        # learn the static error of the road model (mass, friction): d^ ~ theta_err Q rho
        q_rho = self._q_road.step(rho_now)
        self._road_power += ROAD_POWER_SMOOTHING * (q_rho * q_rho - self._road_power)
        if self._steady_samples < STEADY_SPEED_SAMPLES:
            self._steady_samples += 1
        elif self.learn_rate:
            self.road_gain_correction = theta + self.learn_rate * self.dt * d_hat * q_rho / self._road_power
        u = u_fb + u_ff - d_hat + dither
        history = self._history
        u_delayed = u if n_hat == 0 else history[(index - n_hat) % size]
        self._q_u.step(u_delayed + road_now)
        history[index % size] = u
        self._index = index + 1
        self.estimate = d_hat
        self.delay_estimate_s = n_hat * self.dt
        return u
