"""``lqr+predictor``: LQR on a delay predictor whose delay is identified by a bank of hypotheses.

Why: a controller behind a CAN delay of T seconds cannot steer for T seconds,
and then acts on a car that has moved on.  From a disturbed state (the rest
start on a curve, a lateral offset step) the best it can do is to send, *now*,
the command that is right for the state the car will be in when the command
arrives.  This controller does that without being told the delay or the car's
true mass.

Structure (u: steering command before the CAN delay; z = (dpsi, y) measured;
rho(s): the road's curvature; N^: the delay estimate [samples])::

    z --> bank of Kalman predictors, one per delay hypothesis n = 0 .. N_max,
          each driven by u[k - n] (5 states: eq. 2's beta, r, dpsi, y and a
          steering-equivalent disturbance d that absorbs the nominal model's
          error: mass, friction, wind)
      --> J_n: forgotten sum of squared innovations; N^ = the hypothesis that
          explains the measurements best (ties go to the smallest delay)
      --> x^, d^ of hypothesis N^
      --> prediction N^ samples ahead with the commands in flight and the road
          where the car will be:  x_p = A^N x^ + sum A^(N-1-i) (B_u (u[k-N+i] + d^) + B_rho rho_(k+i))
      --> u = u_ss(rho_(k+N)) - K (x_p - x_ss(rho_(k+N))) - d^

- K is a discrete LQR on the nominal model (the parameter set's nominal mass,
  the set speed; python-control ``dlqr`` at set-up), u_ss, x_ss the steady
  cornering per unit curvature (the curvature feed-forward of :class:`LQR`).
- The hypotheses that are consistent with "no command has arrived yet" have
  the same innovations and tie; the smallest one is chosen, so that from a rest
  start the estimate is the elapsed time until the first command shows in the
  measurement, and then the true delay (no dither needed for that).
- In a steady state nothing distinguishes the hypotheses; a small dither
  (``dither_rad``, a second difference of a seeded +-1 sequence, bounded in its
  effect on y) keeps them apart, and the estimate changes only when another
  hypothesis explains the measurements clearly better (``switch_margin``).

The per-sample work is a handful of numpy operations on the (N_max + 1, 5)
bank and one slice product for the prediction; the matrix powers are computed
once per speed cell.
"""

from __future__ import annotations

import math

import numpy as np

from dobdrive.agent.controllers.contract import option_in_range
from dobdrive.agent.controllers.pdob import road_models
from dobdrive.agent.discretize import zoh_state_space
from dobdrive.agent.filters import DigitalFilter
from dobdrive.agent.model import path_frame_matrices, steady_cornering
from dobdrive.agent.plants import SpeedCells

__all__ = ["DelayPredictorLQR"]

SCHEDULE_RATIO = 0.02  # speed cells of the scheduled models (relative width)
EVIDENCE = 2.0  # (1 mm)^2: the least absolute improvement of the innovation sums that moves an estimate
STRONG_RATIO, STRONG_FLOOR = 0.05, 1e-3  # "explains them almost perfectly": 20 times better
JUMP_M, JUMP_RAD = 0.25, 0.1  # |dy|, |dpsi| in one sample beyond these is a jump, not motion
MASS_QUANTUM = 1.005  # the control model's mass is kept on a grid of 0.5% steps
DITHER_SHAPE = (0.25, -0.5, 0.25)


def _augmented(ad: np.ndarray, b_u: np.ndarray, b_rho: np.ndarray):
    """The bank's model: x = (beta, r, dpsi, y, d), d a constant steering-equivalent disturbance."""
    aa = np.zeros((5, 5))
    aa[:4, :4] = ad
    aa[:4, 4] = b_u
    aa[4, 4] = 1.0
    return aa, np.append(b_u, 0.0), np.append(b_rho, 0.0)


class _Models:
    """The bank's models at one speed: one per mass hypothesis (transposed for row-stacked states)."""

    def __init__(self, vehicle, speed_mps: float, masses_kg: np.ndarray, nominal_index: int, dt: float,
                 disturbance_rate: float) -> None:
        import control  # set-up only: the reference tool for the (dual) Riccati equation

        aa_t, ba_u, ba_rho = [], [], []
        for mass in masses_kg:
            a_matrix, b_matrix = path_frame_matrices(vehicle, speed_mps, float(mass))
            ad, bd = zoh_state_space(a_matrix, b_matrix, dt)
            aa, bu, brho = _augmented(ad, bd[:, 0], bd[:, 1])
            aa_t.append(aa.T)
            ba_u.append(bu)
            ba_rho.append(brho)
        self.aa_t, self.ba_u, self.ba_rho = np.array(aa_t), np.array(ba_u), np.array(ba_rho)
        c = np.zeros((2, 5))
        c[0, 2] = c[1, 3] = 1.0
        self.c_t = c.T.copy()
        # one steady-state Kalman gain (at the nominal mass) for every hypothesis: it need not be optimal
        bu, brho = ba_u[nominal_index], ba_rho[nominal_index]
        process = (np.outer(bu, bu) * 1e-4 + np.outer(brho, brho) * 1e-6
                   + np.diag([0.0, 0.0, 0.0, 0.0, disturbance_rate**2 * dt]) + 1e-12 * np.eye(5))
        observer, _, _ = control.dlqr(aa_t[nominal_index], c.T, process, np.diag([1e-6, 1e-6]))
        self.l_t = np.asarray(observer, dtype=float)  # (2, 5): x+ = A x + B u + (z - C x) @ L^T


class _Control:
    """LQR, feed-forward and prediction powers of one (speed, mass) model."""

    def __init__(self, vehicle, speed_mps: float, mass_kg: float, dt: float, max_steps: int,
                 q_lateral: float, q_heading: float, r_steer: float) -> None:
        import control  # set-up only: the reference tool for dlqr

        a_matrix, b_matrix = path_frame_matrices(vehicle, speed_mps, mass_kg)
        ad, bd = zoh_state_space(a_matrix, b_matrix, dt)
        b_u, b_rho = bd[:, 0], bd[:, 1]
        gain, _, _ = control.dlqr(ad, b_u[:, None], np.diag([0.0, 0.0, q_heading, q_lateral]), np.array([[r_steer]]))
        self.k = np.asarray(gain, dtype=float).ravel()
        x1, _ = steady_cornering(vehicle, speed_mps, mass_kg, 1.0)
        self.x1 = np.asarray(x1, dtype=float)  # steady cornering per unit curvature
        self.ad, self.b_u, self.b_rho = ad, b_u, b_rho
        aa, self.ba_u, self.ba_rho = _augmented(ad, b_u, b_rho)  # the delay bank runs on this model
        self.aa_t = aa.T.copy()
        self.inversion = road_models(vehicle, speed_mps, mass_kg, dt)[1]  # F = G_rho / G_n
        # prediction: x_p = A^N x + sum_{i<N} A^(N-1-i) (B_u u_i + B_rho rho_i); rows reversed for the slices
        powers = [np.eye(4)]
        for _ in range(max_steps):
            powers.append(ad @ powers[-1])
        self.powers = np.array(powers)  # (N_max + 1, 4, 4)
        self.g_u = self.powers @ b_u  # A^j B_u, (N_max + 1, 4)
        self.g_rho = self.powers @ b_rho
        self.g_u_sum = np.cumsum(self.g_u, axis=0)  # sum_{j<=J} A^j B_u: a constant d over the horizon


class DelayPredictorLQR:
    """LQR on a delay predictor; delay and mass identified by banks of hypotheses (see the module docstring).

    Options: ``delay_s`` (tell it the round-trip delay [s] and skip the delay
    identification; default: identified), ``max_delay_s`` (identification
    range, default 1.5 s), ``identify_mass`` (default true: a bank of 13 virtual
    masses from 0.5 to 4 times the nominal one), ``q_lateral``, ``q_heading``,
    ``r_steer`` (LQR weights as in ``lqr``), ``dither_rad`` (default 3e-3, as pd+pdob; 0
    disables it), ``memory_s`` (forgetting time of the innovation sums, default
    2 s), ``switch_margin`` (a new hypothesis must explain the measurements this
    much better, relative, default 0.5), ``disturbance_rate`` (how fast d may
    move [rad/sqrt(s)], default 0.01), ``max_steer_rad`` (the command's
    limit, default 0.5 rad).
    """

    MASS_FACTORS = tuple(2.0 ** (i / 8.0) for i in range(-8, 17))  # 0.5 .. 4, steps of 9%

    def __init__(self, context, delay_s: float | None = None, max_delay_s: float = 1.5, identify_mass: bool = True,
                 q_lateral: float = 10.0, q_heading: float = 1.0, r_steer: float = 10.0, dither_rad: float = 3e-3,
                 memory_s: float = 2.0, switch_margin: float = 0.5, disturbance_rate: float = 0.01,
                 max_steer_rad: float = 0.5, seed: int = 1) -> None:
        dt = context.sample_time_s
        self.dt = dt
        max_delay_s = option_in_range("max_delay_s", max_delay_s, 0.0, 5.0)
        self.max_steps = int(round(max_delay_s / dt))
        if delay_s is not None:
            delay_s = option_in_range("delay_s", delay_s, 0.0, max_delay_s)
        self._told = None if delay_s is None else int(round(delay_s / dt))
        self._weights = (option_in_range("q_lateral", q_lateral, 0.0, 1e9),
                         option_in_range("q_heading", q_heading, 0.0, 1e9),
                         option_in_range("r_steer", r_steer, 0.0, 1e9, low_open=True))
        self.dither_rad = option_in_range("dither_rad", dither_rad, 0.0, 0.1)
        self.forgetting = 1.0 - dt / option_in_range("memory_s", memory_s, dt, 1e6)
        self.switch_margin = option_in_range("switch_margin", switch_margin, 0.0, 0.99)
        self._rate = option_in_range("disturbance_rate", disturbance_rate, 0.0, 10.0, low_open=True)
        self.max_steer = option_in_range("max_steer_rad", max_steer_rad, 0.0, 1.5, low_open=True)
        self.seed = int(seed)
        vehicle = context.vehicle
        self._vehicle = vehicle
        nominal_mass = vehicle.nominal_mass_kg / vehicle.nominal_friction
        factors = self.MASS_FACTORS if identify_mass else (1.0,)
        self._masses = nominal_mass * np.array(factors)
        self._nominal_mass_index = factors.index(1.0)
        self._log_mass_step = math.log(factors[1] / factors[0]) if len(factors) > 1 else 0.0
        self.road = context.road
        self.set_speed = context.nominal_speed_mps
        self._models = SpeedCells(self._build_models, self.set_speed, ratio=SCHEDULE_RATIO)
        self._controls: dict[tuple[int, int], _Control] = {}
        self.speed = self.set_speed
        self._delays = np.arange(self.max_steps + 1) if self._told is None else np.array([self._told])
        # command history: a doubled ring buffer, so that any window is one contiguous slice
        self._size = self.max_steps + 8
        self.reset()

    def _build_models(self, speed_mps: float) -> _Models:
        return _Models(self._vehicle, speed_mps, self._masses, self._nominal_mass_index, self.dt, self._rate)

    def _control(self) -> _Control:
        key = (self._models.index(self.speed), self._mass_step)
        cell = self._controls.get(key)
        if cell is None:
            cell = self._controls[key] = _Control(self._vehicle, self._models.speed_of(key[0]),
                                                  MASS_QUANTUM ** key[1], self.dt, self.max_steps, *self._weights)
        return cell

    def _refine_mass(self) -> None:
        """The control model's mass: the parabola through the innovation sums around the chosen hypothesis.

        The bank's masses are 9% apart; the feed-forward needs the mass to about 1%.
        The estimate is kept on a 0.5% grid and moves only by 1% or more (each
        move rebuilds the control model).
        """
        cost, i = self._mass_cost, self._mass_index
        offset = 0.0
        if 0 < i < len(cost) - 1:
            curvature = cost[i - 1] - 2.0 * cost[i] + cost[i + 1]
            if curvature > 0.0:
                offset = min(0.5, max(-0.5, 0.5 * (cost[i - 1] - cost[i + 1]) / curvature))
        log_mass = math.log(self._masses[i]) + offset * self._log_mass_step
        step = int(round(log_mass / math.log(MASS_QUANTUM)))
        if abs(step - self._mass_step) >= 2:
            self._mass_step = step

    # -- contract -------------------------------------------------------------------------------------------
    def reset(self) -> None:
        self._fill(0.0, 0.0)

    def warm_start(self, steering_rad: float, curvature_1pm: float) -> None:
        """Hook: every hypothesis in steady cornering, the command history full of the steady steering."""
        self._fill(steering_rad, curvature_1pm)

    def schedule_speed(self, speed_mps: float) -> None:
        """Hook: the models of the speed cell of ``speed_mps``."""
        self.speed = float(speed_mps)

    def _fill(self, command: float, curvature_1pm: float) -> None:
        self._u = np.full(2 * self._size, float(command))  # u[j] at j % size and at j % size + size
        self._mass_index = self._nominal_mass_index
        self._mass_step = int(round(math.log(self._masses[self._mass_index]) / math.log(MASS_QUANTUM)))
        self._delay_index = 0
        state = np.zeros(5)
        if curvature_1pm:
            state[:4] = steady_cornering(self._vehicle, self.speed, float(self._masses[self._mass_index]),
                                         curvature_1pm)[0]
        self._delay_bank = np.tile(state, (len(self._delays), 1))
        self._delay_cost = np.zeros(len(self._delays))
        self._mass_bank = np.tile(state, (len(self._masses), 1))
        self._mass_cost = np.zeros(len(self._masses))
        self._index = 0
        self._rho: dict[int, float] = {}  # sample index -> curvature previewed for it
        self._last_z = None
        self._last_rho = curvature_1pm
        self._rng = np.random.default_rng(self.seed)
        self._prbs = [0.0, 0.0, 0.0]
        self.estimate = 0.0
        self.delay_estimate_s = int(self._delays[0]) * self.dt
        self.mass_estimate_kg = MASS_QUANTUM ** self._mass_step
        cell = self._control()
        self._cell = cell
        self._inversion = DigitalFilter(cell.inversion)
        self._inversion.reset(curvature_1pm)
        self._reference = cell.x1 * curvature_1pm  # the ideal state when the next command arrives

    def _window(self, start: int, count: int) -> np.ndarray:
        """u[start], ..., u[start + count - 1] as one slice (count <= size)."""
        i = start % self._size
        return self._u[i:i + count]

    def _dither(self) -> float:
        if not self.dither_rad:
            return 0.0
        self._prbs = [1.0 if self._rng.random() < 0.5 else -1.0] + self._prbs[:2]
        return self.dither_rad * sum(c * p for c, p in zip(DITHER_SHAPE, self._prbs))

    def _curvature(self, index: int, arc_length_m: float, k: int) -> float:
        """The road's curvature where the car will be at sample ``index`` (previewed once, from sample k)."""
        rho = self._rho.get(index)
        if rho is None:
            rho = self._rho[index] = float(self.road.curvature_at(arc_length_m + self.speed * (index - k) * self.dt))
        return rho

    def _choose(self, cost: np.ndarray, current: int) -> int:
        """The hypothesis to use next: the current one unless another explains the measurements clearly better.

        Costs are forgotten sums of squared innovations in units of (1 mm)^2.
        Either the best explains them almost perfectly while the current one
        does not (from a rest start, before the first command shows: "no command
        has arrived yet" fits exactly), or it is better by ``switch_margin``
        relative *and* by ``EVIDENCE`` absolute (so that near-equal costs in a
        quiet steady state never flip the estimate).
        """
        best = int(np.argmin(cost))  # ties: the first, the smallest delay or mass
        low, high = cost[best], cost[current]
        strong = high > STRONG_FLOOR and low < STRONG_RATIO * high
        clear = low < (1.0 - self.switch_margin) * high and high - low > EVIDENCE
        return best if strong or clear else current

    def _update_banks(self, models: _Models, k: int, z: np.ndarray, jump: np.ndarray | None) -> None:
        """Advance both banks from sample k - 1 to k, score them on z_k and pick the best hypotheses.

        Each bank is a steady-state Kalman predictor: x(k|k-1) = A x(k-1|k-2) + B u + E rho + L nu(k-1);
        nu(k) = z(k) - C x(k|k-1) is scored at once, so the first sample that shows a command counts.
        """
        rho = self._last_rho
        size = self._size
        # delays: every hypothesis on the control model (the refined mass), driven by u[k - 1 - n]
        cell = self._cell
        applied = self._u[(k - 1 - self._delays) % size]
        bank = (self._delay_bank @ cell.aa_t + applied[:, None] * cell.ba_u + rho * cell.ba_rho
                + self._delay_innovation @ models.l_t)
        # masses: every hypothesis at the current delay
        u_applied = self._u[(k - 1 - int(self._delays[self._delay_index])) % size]
        masses = (np.einsum("ij,ijk->ik", self._mass_bank, models.aa_t) + u_applied * models.ba_u
                  + rho * models.ba_rho + self._mass_innovation @ models.l_t)
        if jump is not None:
            # a step no car can make in one sample (a relocated car, a new reference): every hypothesis
            # is moved with it, and the sample is no evidence for or against any of them
            bank[:, 2:4] += jump
            masses[:, 2:4] += jump
        self._delay_bank, self._mass_bank = bank, masses
        self._delay_innovation = innovation = z - bank @ models.c_t
        self._mass_innovation = mass_innovation = z - masses @ models.c_t
        if jump is not None:
            return
        self._delay_cost = self._delay_cost * self.forgetting + np.einsum("ij,ij->i", innovation, innovation) * 1e6
        self._mass_cost = (self._mass_cost * self.forgetting
                           + np.einsum("ij,ij->i", mass_innovation, mass_innovation) * 1e6)
        m = self._mass_index
        if len(self._delays) > 1:
            chosen = self._choose(self._delay_cost, self._delay_index)
            if chosen != self._delay_index:
                self._delay_index = chosen
                # the masses start again from the new delay's state: what they learnt was under another delay
                self._mass_bank[:] = self._delay_bank[chosen]
                self._mass_cost[:] = 0.0
        if len(self._masses) > 1:
            chosen = self._choose(self._mass_cost, m)
            if chosen != m:
                self._mass_index = chosen
                self._delay_bank[:] = self._mass_bank[chosen]
            self._refine_mass()

    def step(self, m) -> float:
        models = self._models(self.speed)
        k = self._index
        z = np.array([m.heading_error_rad, m.lateral_deviation_m - m.lateral_reference_m])
        last = self._last_z
        if last is not None:
            step = z - last
            jumped = abs(step[1]) > JUMP_M or abs(step[0]) > JUMP_RAD
            self._update_banks(models, k, z, step if jumped else None)
        else:  # the first sample: every hypothesis starts where the car is measured
            self._delay_bank[:, 2:4] = z
            self._mass_bank[:, 2:4] = z
            self._delay_innovation = np.zeros((len(self._delays), 2))
            self._mass_innovation = np.zeros((len(self._masses), 2))
        self._last_z = z
        self._last_rho = self._curvature(k, m.arc_length_m, k)
        cell = self._control()
        n = int(self._delays[self._delay_index])
        rho_then = self._curvature(k + n, m.arc_length_m, k)
        if cell is not self._cell:  # another speed or mass: the inversion and its ideal state start steady
            self._inversion = DigitalFilter(cell.inversion)
            self._inversion.reset(rho_then)
            self._reference = cell.x1 * rho_then
            self._cell = cell
        # the state at this sample, corrected by this sample's measurement
        estimate = self._delay_bank[self._delay_index].copy()
        estimate[2:4] = z
        state, disturbance = estimate[:4], estimate[4]
        # predict n samples ahead with the commands in flight (u[k-n] .. u[k-1]) and the road then
        if n:
            rho = np.array([self._curvature(k + i, m.arc_length_m, k) for i in range(n)])
            predicted = (cell.powers[n] @ state + self._window(k - n, n) @ cell.g_u[n - 1::-1]
                         + rho @ cell.g_rho[n - 1::-1] + disturbance * cell.g_u_sum[n - 1])
        else:
            predicted = state
        # two degrees of freedom: the road's inversion (y = 0 on the nominal model) and LQR on the difference
        # between the predicted state and the state that inversion would have brought the car to
        feedforward = -self._inversion.step(rho_then)
        reference = self._reference
        u = feedforward - float(cell.k @ (predicted - reference)) - disturbance + self._dither()
        u = max(-self.max_steer, min(self.max_steer, u))  # the steering's travel; the banks see what was sent
        self._reference = cell.ad @ reference + cell.b_u * feedforward + cell.b_rho * rho_then
        slot = k % self._size
        self._u[slot] = self._u[slot + self._size] = u
        self._rho.pop(k - 1, None)
        self._index = k + 1
        self.estimate = float(disturbance)
        self.delay_estimate_s = n * self.dt
        self.mass_estimate_kg = MASS_QUANTUM ** self._mass_step
        return u
