"""``lqr+actuator``: LQ preview control on a predictor that models the steering actuator; delay, lag and mass
identified online.  Prototype."""

from __future__ import annotations

import math

import numpy as np

from agent.discretize import zoh_state_space
from agent.errors import InputError
from agent.model import path_frame_matrices, steady_cornering
from agent.plants import SpeedCells

__all__ = ["ActuatorLQR", "lag_model", "dare", "kalman_gain", "lq_preview", "TAU_GRID_S"]

TAU_GRID_S = (0.0, 0.03, 0.06, 0.1, 0.15, 0.21, 0.28, 0.37, 0.5, 0.7)
MASS_FACTORS = tuple(2.0 ** (i / 8.0) for i in range(-8, 17))  # 0.5 .. 4, 9% apart
SCHEDULE_RATIO = 0.02
MASS_QUANTUM = 1.005
NEAR_STEPS = 10  # a delay estimate that moves by at most this many samples keeps the other estimates
SETTLE_S = 0.2  # the (lag, mass) grid decides only after the delay estimate held this long [s]
NOISE_MEMORY_S = 2.0  # the measurement noise is estimated over this time [s]
NOISE_FLOOR = np.array([3e-5, 1e-3])  # the least noise the hypotheses are scored against [rad, m]
SETTLE_LAG_S = 2.0  # the lag moves only once delay, mass and lag have held this long [s]
WINDOW_STEPS = 12  # every lag is tried with the delays within this many samples of the current one
SMOOTHING_S = 0.2  # the refined lag and mass are smoothed over this time [s]
DITHER_SHAPE = (0.25, -0.5, 0.25)
PREVIEW_MAX_STEPS = 600
EVIDENCE = 8.0  # chi-square units
TIE = 1e-9
C_ROWS = (2, 3)  # dpsi, y


def _number(name, value, low, high, low_open=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not (
            (value > low if low_open else value >= low) and value <= high):
        raise InputError(f"{name}: must be in {'(' if low_open else '['}{low:g}, {high:g}] (got {value!r})")
    return float(value)


def lag_model(vehicle, speed_mps: float, mass_kg: float, tau_s: float, dt: float):
    """Discrete model of the car behind a first-order steering lag, with a steering-equivalent disturbance.

    State [beta, r, dpsi, y, delta, d]: eq. 2's four, the front-wheel angle delta (the lag's state) and a
    constant d added to delta at the tyres.  Inputs: the lag's target u and the road's curvature rho.
    Returns (A (6, 6), b_u (6,), b_rho (6,)), exact ZOH (u and rho held over the step).  tau_s = 0: the angle
    is the target at once (delta_{k+1} = u_k, the car sees u_k over the step).
    """
    a, b = path_frame_matrices(vehicle, speed_mps, mass_kg)
    if tau_s > 0.0:
        ac = np.zeros((6, 6))
        ac[:4, :4] = a
        ac[:4, 4] = b[:, 0]
        ac[:4, 5] = b[:, 0]
        ac[4, 4] = -1.0 / tau_s
        bc = np.zeros((6, 2))
        bc[4, 0] = 1.0 / tau_s
        bc[:4, 1] = b[:, 1]
        ad, bd = zoh_state_space(ac, bc, dt)
        ad[5] = 0.0
        ad[5, 5] = 1.0
        return ad, bd[:, 0].copy(), bd[:, 1].copy()
    ad4, bd4 = zoh_state_space(a, b[:, :2], dt)
    ad = np.zeros((6, 6))
    ad[:4, :4] = ad4
    ad[:4, 5] = bd4[:, 0]
    ad[5, 5] = 1.0
    b_u = np.zeros(6)
    b_u[:4] = bd4[:, 0]
    b_u[4] = 1.0
    b_rho = np.zeros(6)
    b_rho[:4] = bd4[:, 1]
    return ad, b_u, b_rho


def dare(a, b, q, r, tol: float = 1e-13, max_iter: int = 100) -> np.ndarray:
    """X of X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q by the structure-preserving doubling algorithm."""
    n = a.shape[0]
    eye = np.eye(n)
    ak = np.array(a, dtype=float)
    gk = b @ np.linalg.solve(r, b.T)
    hk = np.array(q, dtype=float)
    for _ in range(max_iter):
        w = eye + gk @ hk
        w_a = np.linalg.solve(w, ak)  # W^-1 A
        w_g = np.linalg.solve(w, gk)  # W^-1 G
        h_next = hk + ak.T @ hk @ w_a
        gk = gk + ak @ w_g @ ak.T
        ak = ak @ w_a
        h_next = 0.5 * (h_next + h_next.T)
        gk = 0.5 * (gk + gk.T)
        done = np.linalg.norm(h_next - hk, 1) <= tol * max(1.0, np.linalg.norm(h_next, 1))
        hk = h_next
        if done:
            return hk
    raise InputError("dare: the Riccati iteration did not converge")


def kalman_gain(a, c, process, noise):
    """Steady-state filter gain K (x(k|k) = x(k|k-1) + K nu) and the innovation covariance's inverse."""
    p = dare(a.T, c.T, process, noise)
    s = c @ p @ c.T + noise
    s_inv = np.linalg.inv(s)
    return p @ c.T @ s_inv, s_inv


def lq_preview(a, b, q, r, x1, max_steps: int = PREVIEW_MAX_STEPS):
    """LQ state feedback K and the preview gains c_j of a known disturbance x1 (rho_{k+j} - rho_{k+j+1}).

    u = -K xi - sum_j c_j (rho_{k+j} - rho_{k+j+1}) minimises sum xi'Q xi + r v^2 for
    xi+ = A xi + b v + x1 (rho_k - rho_{k+1}).
    """
    bm = b[:, None]
    p = dare(a, bm, q, np.array([[r]]))
    g = b / (r + float(b @ p @ b))  # (R + B'PB)^-1 B'
    k = g @ p @ a
    a_cl = a - np.outer(b, k)
    h = p @ x1
    c = []
    scale = None
    for _ in range(max_steps):
        value = float(g @ h)
        c.append(value)
        scale = abs(value) if scale is None else max(scale, abs(value))
        if len(c) > 20 and abs(value) < 1e-9 * scale:
            break
        h = a_cl.T @ h
    return k, np.array(c)


class _Noise:
    """Assumed measurement noise and the filter's process noise."""

    def __init__(self, heading_rad: float, position_m: float, disturbance_rate: float, dt: float,
                 heading_drift: float = 1e-4) -> None:
        self.r = np.diag([heading_rad**2, position_m**2])
        self.heading_drift = heading_drift
        self.angle_noise = 1e-8  # [rad^2 per sample] the front-wheel angle's
        self.curvature_noise = 1e-8  # [(1/m)^2 per sample] the road's
        self.steer_noise = 0.0  # [rad^2 per sample] a steering-equivalent force for one sample
        self.heading_walk = 0.0  # [rad^2 per sample] of the heading (the control filter's: 1e-8)
        self.lateral_walk = 0.0  # [m^2 per sample] of the lateral deviation
        self.disturbance_rate = disturbance_rate
        self.dt = dt

    def process(self, b_u, b_rho, b_steer=None) -> np.ndarray:
        q = np.outer(b_rho, b_rho) * self.curvature_noise + 1e-14 * np.eye(6)
        if b_steer is not None:
            q += np.outer(b_steer, b_steer) * self.steer_noise
        q[2, 2] += self.heading_walk
        q[3, 3] += self.lateral_walk
        q[4, 4] += self.angle_noise
        q[5, 5] += self.disturbance_rate**2 * self.dt
        return q


_C = np.zeros((2, 6))
_C[0, 2] = _C[1, 3] = 1.0


class _Grid:
    """The (lag x mass) grid's models at one speed: A^T, b_u, b_rho per hypothesis, filter gains per lag."""

    def __init__(self, vehicle, speed, taus, masses, dt, gains) -> None:
        shape = (len(taus), len(masses))
        self.a_t = np.zeros(shape + (6, 6))
        self.b_u = np.zeros(shape + (6,))
        self.b_rho = np.zeros(shape + (6,))
        for i, tau in enumerate(taus):
            for j, mass in enumerate(masses):
                a, bu, br = lag_model(vehicle, speed, float(mass), float(tau), dt)
                self.a_t[i, j], self.b_u[i, j], self.b_rho[i, j] = a.T, bu, br
        k_t = np.array([gain[0].T for gain in gains])  # (T, 2, 6)
        s_inv = np.array([gain[1] for gain in gains])  # (T, 2, 2)
        self.k_t = np.repeat(k_t[:, None], len(masses), axis=1)
        self.s = np.repeat(np.stack([s_inv[:, 0, 0], 2.0 * s_inv[:, 0, 1], s_inv[:, 1, 1]], axis=1)[:, None],
                           len(masses), axis=1)  # (T, M, 3)
        self._rows_key, self._rows = None, None

    def rows(self, control: "_Control", delays: int, window: int, tau_index: int, mass_index: int):
        """The stacked per-row arrays of the bank: ``delays`` rows on the control model; every lag at the current
        mass, ``window`` rows each; every mass at the current lag."""
        key = (id(control), delays, window, tau_index, mass_index)
        if self._rows_key != key:
            def stack(here, values):
                joint = np.repeat(values[:, mass_index], window, axis=0)
                return np.concatenate([np.repeat(here[None], delays, axis=0), joint, values[tau_index]])
            s = stack(control.bank_s, self.s)
            self._rows = (stack(control.a.T, self.a_t), stack(control.b_u, self.b_u), stack(control.b_rho, self.b_rho),
                          stack(control.bank_k_t, self.k_t), s[:, 0].copy(), s[:, 1].copy(), s[:, 2].copy())
            self._rows_key = key
        return self._rows


class _Control:
    """The control model of one (speed, mass, lag): filter, LQ and preview gains, prediction powers."""

    def __init__(self, vehicle, speed, mass, tau, dt, max_steps, weights, noise: _Noise, bank_noise: _Noise) -> None:
        a, b_u, b_rho = lag_model(vehicle, speed, mass, tau, dt)
        self.a, self.b_u, self.b_rho = a, b_u, b_rho
        # the control filter has a second disturbance, an offset of the measured heading (a heading bias, or the
        # steady side-slip a wrong mass gets wrong): with as many disturbances as measurements, y is offset-free
        a7 = np.eye(7)
        a7[:6, :6] = a
        c7 = np.zeros((2, 7))
        c7[:, :6] = _C
        c7[0, 6] = 1.0
        q7 = np.zeros((7, 7))
        b_steer = a[:, 5].copy()
        b_steer[5] = 0.0
        q7[:6, :6] = noise.process(b_u, b_rho, b_steer)
        q7[6, 6] = noise.heading_drift**2 * dt
        self.kf, _ = kalman_gain(a7, c7, q7, noise.r)
        bank_k, bank_s_inv = kalman_gain(a, _C, bank_noise.process(b_u, b_rho), bank_noise.r)
        self.bank_k_t = bank_k.T
        self.bank_s = np.array([bank_s_inv[0, 0], 2.0 * bank_s_inv[0, 1], bank_s_inv[1, 1]])
        x1c, delta1 = steady_cornering(vehicle, speed, mass, 1.0)
        self.x1 = np.append(np.asarray(x1c, dtype=float), delta1)  # steady cornering per unit curvature, 5 states
        self.delta1 = float(delta1)
        self._weights = weights
        self._lq: dict = {}
        powers = [np.eye(6)]
        for _ in range(max_steps):
            powers.append(a @ powers[-1])
        self.powers = np.array(powers)
        self.g_u = self.powers @ b_u
        self.g_rho = self.powers @ b_rho

    def lq(self, scale: float):
        """(K, preview gains) of the LQ with the state weights times ``scale``: on (xi, v_prev) with the change of
        the command as its input, u_k = u_{k-1} + dv."""
        gains = self._lq.get(scale)
        if gains is None:
            q_heading, q_lateral, r_steer, r_rate = self._weights
            a, b_u = self.a, self.b_u
            a6 = np.zeros((6, 6))
            a6[:5, :5] = a[:5, :5]
            a6[:5, 5] = b_u[:5]
            a6[5, 5] = 1.0
            b6 = np.append(b_u[:5], 1.0)
            q = np.diag([0.0, 0.0, scale * q_heading, scale * q_lateral, 0.0, r_steer])
            gains = self._lq[scale] = lq_preview(a6, b6, q, r_rate, np.append(self.x1, self.delta1))
        return gains


class ActuatorLQR:
    """LQ preview control with the actuator in the model; delay, lag and mass identified (module docstring)."""

    def __init__(self, context, max_delay_s: float = 1.5, q_lateral: float = 1.0, q_heading: float = 0.1,
                 r_steer: float = 10.0, r_rate: float = 1.0, robust_delay_s: float = 0.5, dither_rad: float = 1e-3, memory_s: float = 4.0,
                 heading_noise_rad: float = 1e-4, position_noise_m: float = 0.01, disturbance_rate: float = 0.003,
                 control_disturbance_rate: float = 0.0003, control_heading_noise_rad: float = 1e-4,
                 max_steer_rad: float = 0.5, lag_evidence: float = 50.0, near_evidence: float = 20.0, far_evidence: float = 500.0, prior_delay_s: float = 0.5, identify_mass: bool = True, identify_lag: bool = True,
                 delay_s: float | None = None, time_constant_s: float | None = None, mass_kg: float | None = None,
                 seed: int = 1) -> None:
        dt = context.sample_time_s
        self.dt = dt
        max_delay_s = _number("max_delay_s", max_delay_s, 0.0, 3.0)
        self.max_steps = int(round(max_delay_s / dt))
        self._weights = (_number("q_heading", q_heading, 0.0, 1e9), _number("q_lateral", q_lateral, 0.0, 1e9),
                         _number("r_steer", r_steer, 0.0, 1e9, low_open=True),
                         _number("r_rate", r_rate, 0.0, 1e12, low_open=True))
        self._robust_delay = _number("robust_delay_s", robust_delay_s, dt, 10.0)
        self.dither_rad = _number("dither_rad", dither_rad, 0.0, 0.1)
        self.forgetting = 1.0 - dt / _number("memory_s", memory_s, dt, 1e6)
        self._smoothing = dt / SMOOTHING_S
        self._settle = int(round(SETTLE_S / dt))
        self._noise_gain = dt / NOISE_MEMORY_S
        self.noise = _Noise(_number("heading_noise_rad", heading_noise_rad, 0.0, 1.0, low_open=True),
                            _number("position_noise_m", position_noise_m, 0.0, 10.0, low_open=True),
                            _number("disturbance_rate", disturbance_rate, 0.0, 10.0, low_open=True), dt)
        self.control_noise = _Noise(_number("control_heading_noise_rad", control_heading_noise_rad, 0.0, 1.0, low_open=True),
                                    self.noise.r[1, 1] ** 0.5,
                                    _number("control_disturbance_rate", control_disturbance_rate, 0.0, 10.0,
                                            low_open=True), dt)
        self.control_noise.heading_walk = 1e-8
        import os
        if os.environ.get("H25C_ANGLE"):
            self.control_noise.angle_noise = float(os.environ["H25C_ANGLE"])
        if os.environ.get("H25C_STEER"):
            self.control_noise.steer_noise = float(os.environ["H25C_STEER"])
        if os.environ.get("H25C_DRIFT"):
            self.control_noise.heading_drift = float(os.environ["H25C_DRIFT"])
        if os.environ.get("H25C_HW"):
            self.control_noise.heading_walk = float(os.environ["H25C_HW"])
        if os.environ.get("H25C_LW"):
            self.control_noise.lateral_walk = float(os.environ["H25C_LW"])
        if os.environ.get("H25C_CURV"):
            self.control_noise.curvature_noise = float(os.environ["H25C_CURV"])
        self.max_steer = _number("max_steer_rad", max_steer_rad, 0.0, 1.5, low_open=True)
        self._lag_evidence = _number("lag_evidence", lag_evidence, EVIDENCE, 1e9)
        self._far_evidence = _number("far_evidence", far_evidence, EVIDENCE, 1e9)
        self._near_evidence = _number("near_evidence", near_evidence, EVIDENCE, 1e9)
        self.seed = int(seed)
        self._vehicle = context.vehicle
        nominal_mass = self._vehicle.nominal_mass_kg / self._vehicle.nominal_friction
        factors = MASS_FACTORS if identify_mass and mass_kg is None else (1.0,)
        if mass_kg is not None:
            nominal_mass = _number("mass_kg", mass_kg, 100.0, 1e5)
        self._masses = nominal_mass * np.array(factors)
        self._log_masses = np.log(self._masses)
        self._nominal_mass_index = factors.index(1.0)
        if time_constant_s is not None:
            self._taus = np.array([_number("time_constant_s", time_constant_s, 0.0, 5.0)])
        else:
            self._taus = np.array(TAU_GRID_S if identify_lag else (0.0,))
        self._delays = (np.arange(self.max_steps + 1) if delay_s is None
                        else np.array([int(round(_number("delay_s", delay_s, 0.0, max_delay_s) / dt))]))
        self._settle_lag = int(round(SETTLE_LAG_S / dt))
        self._width = 2 * WINDOW_STEPS + 1 if len(self._delays) > 1 else 1
        self._prior_delay = int(np.argmin(np.abs(self._delays * dt - _number("prior_delay_s", prior_delay_s, 0.0,
                                                                                   max_delay_s))))
        self.road = context.road
        self.set_speed = float(context.nominal_speed_mps)
        self.speed = self.set_speed
        self._cells = SpeedCells(lambda v: v, self.set_speed, ratio=SCHEDULE_RATIO)
        self._grid_cache, self._control_cache, self._gain_cache = {}, {}, {}
        self._size = self.max_steps + 8
        self._rho_size = 2 * (self.max_steps + PREVIEW_MAX_STEPS + 8)
        self.reset()

    # -- models ---------------------------------------------------------------------------------------------
    def _cell_speed(self) -> tuple[int, float]:
        cell = self._cells.index(self.speed)
        return cell, self._cells.speed_of(cell)

    def _gain(self, cell: int, speed: float, tau: float):
        """The filter gain of a lag hypothesis at the nominal mass (shared by every mass: it need not be optimal)."""
        key = (cell, tau)
        gain = self._gain_cache.get(key)
        if gain is None:
            a, b_u, b_rho = lag_model(self._vehicle, speed, float(self._masses[self._nominal_mass_index]), tau, self.dt)
            gain = self._gain_cache[key] = kalman_gain(a, _C, self.noise.process(b_u, b_rho), self.noise.r)
        return gain

    def _grid(self) -> _Grid:
        cell, speed = self._cell_speed()
        grid = self._grid_cache.get(cell)
        if grid is None:
            gains = [self._gain(cell, speed, float(tau)) for tau in self._taus]
            grid = self._grid_cache[cell] = _Grid(self._vehicle, speed, self._taus, self._masses, self.dt, gains)
        return grid

    def _control(self) -> _Control:
        cell, speed = self._cell_speed()
        key = (cell, self._mass_step, self._tau_index)
        model = self._control_cache.get(key)
        if model is None:
            model = self._control_cache[key] = _Control(self._vehicle, speed, MASS_QUANTUM ** self._mass_step,
                                                        float(self._taus[self._tau_index]), self.dt, self.max_steps,
                                                        self._weights, self.control_noise, self.noise)
        return model

    def _weight_scale(self, n: int) -> float:
        """The LQ's state weights shrink as (robust_delay / delay)^2 beyond ``robust_delay_s``: a longer prediction
        multiplies the model's errors (mass, lag, a sample of delay) more, and wants gentler feedback.  On a grid
        of 10% steps, so that each speed, mass and lag has a few LQ designs."""
        delay = n * self.dt
        if delay <= self._robust_delay:
            return 1.0
        steps = round(math.log((self._robust_delay / delay) ** 2) / math.log(0.9))
        return 0.9 ** steps

    # -- contract -------------------------------------------------------------------------------------------
    def reset(self) -> None:
        self._fill(0.0, 0.0)

    def warm_start(self, steering_rad: float, curvature_1pm: float) -> None:
        self._fill(steering_rad, curvature_1pm)

    def schedule_speed(self, speed_mps: float) -> None:
        self.speed = float(speed_mps)

    def _fill(self, command: float, curvature_1pm: float) -> None:
        self._u = np.full(2 * self._size, float(command))
        self._rho = np.zeros(self._rho_size)
        self._rho_until = 0  # samples 0 .. until-1 have a previewed curvature
        self._mass_index = self._nominal_mass_index
        self._tau_index = len(self._taus) // 2
        self._delay_index = self._prior_delay
        self._log_mass = float(self._log_masses[self._mass_index])
        self._mass_step = int(round(self._log_mass / math.log(MASS_QUANTUM)))
        state = self._steady(float(self._masses[self._mass_index]), command, curvature_1pm)
        n_delays, n_joint = len(self._delays), len(self._taus) * self._width
        self._joint = slice(n_delays, n_delays + n_joint)
        self._mass_rows = slice(n_delays + n_joint, n_delays + n_joint + len(self._masses))
        n_rows = self._mass_rows.stop
        self._bank = np.tile(state, (n_rows, 1))
        for j, mass in enumerate(self._masses):  # every mass hypothesis in its own steady state
            self._bank[self._mass_rows.start + j] = self._steady(float(mass), command, curvature_1pm)
        self._cost = np.zeros(n_rows)
        self._lags = np.zeros(n_rows, dtype=int)
        self._lags[:n_delays] = self._delays
        self._anchor = int(self._delays[self._delay_index])
        self._was_blind = True
        self._set_grid_lags(True)
        self._z_history = []
        self._noise_var = np.diag(self.noise.r).copy()  # until measured: the assumed noise
        self._control_key = None
        self._since_delay = self._since_anchor = self._since_mass = self._since_lag = 0
        self._x = np.append(state, 0.0)  # the control filter: the bank's six states and the heading offset
        self._index = 0
        self._first = True
        self._last_rho = curvature_1pm
        self._rng = np.random.default_rng(self.seed)
        self._prbs = [0.0, 0.0, 0.0]
        self.estimate = 0.0
        self.delay_estimate_s = 0.0
        self.time_constant_estimate_s = float(self._taus[self._tau_index])
        self.mass_estimate_kg = MASS_QUANTUM ** self._mass_step
        self._cell = self._control()

    def _steady(self, mass_kg: float, command: float, curvature_1pm: float) -> np.ndarray:
        """A hypothesis' state in steady cornering with ``command`` as the front-wheel angle: what its model needs
        beyond that is the steering-equivalent disturbance d."""
        state = np.zeros(6)
        state[4] = command
        if curvature_1pm:
            x, delta = steady_cornering(self._vehicle, self.speed, mass_kg, curvature_1pm)
            state[:4] = x
            state[5] = delta - command
        return state

    # -- curvature preview -----------------------------------------------------------------------------------
    def _preview(self, k: int, until: int, arc_length_m: float) -> None:
        """Curvatures of samples up to ``until`` - 1, each previewed once (from where the car is at sample k)."""
        size = self._rho_size // 2
        road = self.road
        for j in range(max(self._rho_until, k), until):
            value = float(road.curvature_at(arc_length_m + self.speed * (j - k) * self.dt))
            self._rho[j % size] = self._rho[j % size + size] = value
        self._rho_until = max(self._rho_until, until)

    def _rho_window(self, start: int, count: int) -> np.ndarray:
        size = self._rho_size // 2
        i = start % size
        return self._rho[i:i + count]

    def _window(self, start: int, count: int) -> np.ndarray:
        i = start % self._size
        return self._u[i:i + count]

    def _dither(self) -> float:
        if not self.dither_rad:
            return 0.0
        self._prbs = [1.0 if self._rng.random() < 0.5 else -1.0] + self._prbs[:2]
        return self.dither_rad * sum(c * p for c, p in zip(DITHER_SHAPE, self._prbs))

    # -- identification --------------------------------------------------------------------------------------
    def _update_bank(self, k: int, z: np.ndarray, valid: bool) -> None:
        """Advance every hypothesis from sample k - 1 to k, score it on z_k, pick the estimates."""
        grid = self._grid()
        n_delays = len(self._delays)
        a_t, b_u, b_rho, k_t, s00, s01, s11 = grid.rows(self._control(), n_delays, self._width, self._tau_index,
                                                         self._mass_index)
        applied = self._u[(k - 1 - self._lags) % self._size]
        x = np.einsum("ij,ijk->ik", self._bank, a_t) + applied[:, None] * b_u + self._last_rho * b_rho
        if valid:
            nu = z - x[:, 2:4]
            n0, n1 = nu[:, 0], nu[:, 1]
            w0, w1 = self._noise_weights(z)
            self._cost = self._cost * self.forgetting + (w0 * n0 * n0 + w1 * n1 * n1)
            x += np.einsum("ij,ijk->ik", nu, k_t)
        self._bank = x
        if valid:
            self._choose_delay()
            self._choose_lag()
            self._choose_mass()

    def _noise_weights(self, z: np.ndarray) -> tuple[float, float]:
        """1 / variance of the measurement noise of (dpsi, y), estimated from the measurements' second differences
        (white noise of variance s^2 gives differences of variance 6 s^2; the car's own motion adds little at this
        sample rate), floored: the hypotheses are scored in units of the noise the car really has."""
        history = self._z_history
        if len(history) == 2:
            second = z - 2.0 * history[1] + history[0]
            self._noise_var += self._noise_gain * (second * second / 6.0 - self._noise_var)
            history.pop(0)
        history.append(z)
        var = np.maximum(self._noise_var, NOISE_FLOOR**2)
        return float(1.0 / var[0]), float(1.0 / var[1])

    def _blind(self) -> bool:
        """True while "no command has arrived yet" (the longest delay) explains the measurements within the evidence
        of the best hypothesis: from a rest or steady start, until the first response shows (then never again)."""
        if not self._was_blind:
            return False
        cost = self._cost[:len(self._delays)]
        return bool(cost[-1] - cost.min() <= EVIDENCE)

    def _set_grid_lags(self, blind: bool) -> None:
        """The lag hypotheses run at the delays around the anchor, the mass hypotheses at the current delay; while
        blind all at the longest: none of their commands has arrived either, so they stay alike."""
        if blind:
            self._lags[self._joint] = self._lags[self._mass_rows] = self._delays[-1]
            return
        if len(self._delays) == 1:
            self._lags[self._joint] = self._lags[self._mass_rows] = self._delays[0]
            return
        offsets = np.arange(self._width) - WINDOW_STEPS
        window = np.clip(self._anchor + offsets, 0, int(self._delays[-1]))
        self._lags[self._joint] = np.tile(window, len(self._taus))
        self._lags[self._mass_rows] = self._delays[self._delay_index]

    def _reanchor(self) -> None:
        """The lag hypotheses start again around the current delay, from its state."""
        self._anchor = int(self._delays[self._delay_index])
        self._bank[self._joint] = self._bank[self._delay_index]
        self._cost[self._joint] = 0.0
        self._since_anchor = 0

    def _choose_delay(self) -> None:
        cost = self._cost[:len(self._delays)]
        self._since_delay += 1
        current = self._delay_index
        blind = self._blind()
        if blind:
            # the hypotheses at the end predict alike (none of their commands has arrived): the current one stays
            # unless it predicted a response that did not come; then the shortest of those
            last = cost[-1]
            tied = np.flatnonzero(np.abs(cost - last) > TIE * (1.0 + abs(last)))
            tie_start = int(tied[-1]) + 1 if tied.size else 0
            if current < tie_start and cost[current] - last > EVIDENCE:
                self._delay_index = tie_start
        else:
            best = int(np.argmin(cost))  # ties: the smallest delay
            far = abs(int(self._delays[best]) - int(self._delays[current])) > NEAR_STEPS
            if self._was_blind or cost[current] - cost[best] > (self._far_evidence if far else self._near_evidence):
                # (the first response: the delay that explains it best, at once)
                self._delay_index = best
                if far or self._was_blind:
                    # another delay altogether: the mass hypotheses start again from its state
                    self._bank[self._mass_rows] = self._bank[best]
                    self._cost[self._mass_rows] = 0.0
                    self._since_delay = 0
                if self._was_blind or abs(int(self._delays[best]) - self._anchor) > WINDOW_STEPS // 2:
                    self._reanchor()
        self._was_blind = blind
        self._set_grid_lags(blind)

    def _choose_lag(self) -> None:
        """The lag: a neighbour with its own best delay among those around the current one (a slower lag and a
        shorter delay explain a response alike at low frequency), on strong evidence, and only once delay, mass
        and lag have held for a while: right after a first response a heavier car and a slower lag explain it
        alike too, and in a quiet steady state the lag's effect is small."""
        self._since_anchor += 1
        self._since_lag += 1
        if self._was_blind or len(self._taus) == 1 or min(self._since_anchor, self._since_lag, self._since_mass,
                                                          self._since_delay) < self._settle_lag:
            return
        cost = self._cost[self._joint].reshape(len(self._taus), self._width)
        t = self._tau_index
        here = int(self._delays[self._delay_index]) - self._anchor + WINDOW_STEPS
        if not 0 <= here < self._width:
            return
        best = None
        for i in (t - 1, t + 1):
            if 0 <= i < len(self._taus):
                j = int(np.argmin(cost[i]))
                if best is None or cost[i, j] < cost[best]:
                    best = (i, j)
        if best is not None and cost[t, here] - cost[best] > self._lag_evidence:
            i, j = best
            row = self._joint.start + i * self._width + j
            self._tau_index = int(i)
            self._delay_index = int(self._lags[row])  # the delays are 0, 1, ..., N_max samples
            # the delay and mass hypotheses were under the old lag: they start again from the new one's state
            self._bank[:len(self._delays)] = self._bank[row]
            self._cost[:len(self._delays)] = 0.0
            self._bank[self._mass_rows] = self._bank[row]
            self._cost[self._mass_rows] = 0.0
            self._since_lag = 0
            self._set_grid_lags(False)

    def _choose_mass(self) -> None:
        """The mass: one neighbour at a time towards the hypothesis that explains the measurements best."""
        if self._was_blind or min(self._since_delay, self._since_lag) < self._settle:
            return
        cost = self._cost[self._mass_rows]
        m = self._mass_index
        m0, m1 = max(m - 1, 0), min(m + 2, len(cost))
        j = m0 + int(np.argmin(cost[m0:m1]))
        self._since_mass += 1
        if j != m and cost[m] - cost[j] > EVIDENCE:
            self._mass_index = m = j
            self._since_mass = 0
        self._refine(cost, m)

    def _refine(self, cost: np.ndarray, m: int) -> None:
        """The control model's mass: the parabola through the costs around the chosen hypothesis, smoothed."""
        log_mass = _vertex(self._log_masses, cost, m)
        self._log_mass += self._smoothing * (log_mass - self._log_mass)
        step = int(round(self._log_mass / math.log(MASS_QUANTUM)))
        if abs(step - self._mass_step) >= 2:
            self._mass_step = step

    # -- the step --------------------------------------------------------------------------------------------
    def step(self, m) -> float:
        k = self._index
        z = np.array([m.heading_error_rad, m.lateral_deviation_m - m.lateral_reference_m])
        valid = bool(getattr(m, "valid", True))
        if self._first:
            self._bank[:, 2:4] = z
            self._x[3] = z[1]
            self._x[6] = z[0] - self._x[2]  # the heading the model's steady state does not explain
            self._first = False
        else:
            self._update_bank(k, z, valid)
        n = int(self._delays[self._delay_index])
        self._preview(k, k + n + PREVIEW_MAX_STEPS + 2, m.arc_length_m)
        cell = self._control()
        # the control filter runs on the refined model; it starts from the bank's state when the model changes
        if n != self._control_key:  # another delay: its hypothesis' state (the commands it says have arrived)
            self._x[:5] = self._bank[self._delay_index, :5]  # (its own, slower, disturbance estimates stay)
            self._cell, self._control_key = cell, n
        else:
            self._cell, self._control_key = cell, n
            x = self._x
            x[:6] = cell.a @ x[:6] + cell.b_u * self._u[(k - 1 - n) % self._size] + cell.b_rho * self._last_rho
            if valid:
                x += cell.kf @ (z - np.array([x[2] + x[6], x[3]]))
        state = self._x[:6]
        if n:
            predicted = (cell.powers[n] @ state + self._window(k - n, n) @ cell.g_u[n - 1::-1]
                         + self._rho_window(k, n) @ cell.g_rho[n - 1::-1])
        else:
            predicted = state
        rho_then = float(self._rho_window(k + n, 1)[0])
        disturbance = float(predicted[5])
        u_prev = float(self._u[(k - 1) % self._size])
        xi = np.empty(6)
        xi[:5] = predicted[:5] - cell.x1 * rho_then
        xi[4] += disturbance
        xi[5] = u_prev + disturbance - cell.delta1 * rho_then  # the effective command now, off the steady one
        gain, preview = cell.lq(self._weight_scale(n))
        ahead = self._rho_window(k + n, len(preview) + 1)
        feedforward = float(preview @ (ahead[:-1] - ahead[1:]))
        u = u_prev - float(gain @ xi) - feedforward + self._dither()
        u = max(-self.max_steer, min(self.max_steer, u))
        slot = k % self._size
        self._u[slot] = self._u[slot + self._size] = u
        self._last_rho = float(self.road.curvature_at(m.arc_length_m))
        self._index = k + 1
        self.estimate = disturbance
        self.delay_estimate_s = n * self.dt
        self.time_constant_estimate_s = float(self._taus[self._tau_index])
        self.mass_estimate_kg = MASS_QUANTUM ** self._mass_step
        return u


def _vertex(grid: np.ndarray, cost: np.ndarray, i: int) -> float:
    """The minimum of the parabola through (grid, cost) at i - 1, i, i + 1, kept within half a cell of grid[i]."""
    if not 0 < i < len(grid) - 1:
        return float(grid[i])
    x0, x1, x2 = grid[i - 1:i + 2]
    c0, c1, c2 = cost[i - 1:i + 2]
    denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a2 = (x2 * (c1 - c0) + x1 * (c0 - c2) + x0 * (c2 - c1)) / denom
    a1 = (x2 * x2 * (c0 - c1) + x1 * x1 * (c2 - c0) + x0 * x0 * (c1 - c2)) / denom
    if not a2 > 0.0:
        return float(x1)
    return float(min(max(-a1 / (2.0 * a2), 0.5 * (x0 + x1)), 0.5 * (x1 + x2)))
