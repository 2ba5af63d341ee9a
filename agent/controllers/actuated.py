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
computed when a (speed, mass, lag, rear stiffness) is first visited.  The Riccati equations are solved here
(structure-preserving doubling, numpy only); the tests check them against python-control.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from dobdrive.agent.controllers.contract import option_in_range
from dobdrive.agent.discretize import zoh_state_space
from dobdrive.agent.errors import InputError
from dobdrive.agent.model import path_frame_matrices, steady_cornering
from dobdrive.agent.plants import SpeedCells

__all__ = ["ActuatorLQR", "lag_model", "dare", "kalman_gain", "lq_preview", "TAU_GRID_S", "MASS_FACTORS",
           "REAR_FACTORS"]

TAU_GRID_S = (0.0, 0.03, 0.06, 0.1, 0.15, 0.21, 0.28, 0.37, 0.5, 0.7)  # the lag hypotheses [s]
MASS_FACTORS = tuple(2.0 ** (i / 8.0) for i in range(-8, 17))  # 0.5 .. 4 x the nominal mass, 9% apart
REAR_FACTORS = tuple(2.0 ** (i / 4.0) for i in range(-8, 4))  # 0.25 .. 1.68 x the nominal c_r, 19% apart
SCHEDULE_RATIO = 0.02  # speed cells of the models (relative width)
MASS_QUANTUM = 1.005  # the control model's mass is kept on a grid of 0.5% steps
SMOOTHING_S = 0.2  # the refined mass is smoothed over this time [s]
EVIDENCE = 8.0  # least cost difference (chi-square units: squared innovations over the noise variance) that moves
#                 an estimate: a likelihood ratio of e^4
TIE = 1e-9  # relative: costs this close are the same hypothesis ("no command has arrived yet")
NEAR_STEPS = 10  # a delay estimate that moves by more is a far move (needs ``far_evidence``)
WINDOW_STEPS = 12  # every lag hypothesis is run with the delays within this many samples of the current one
SETTLE_S = 0.2  # the mass moves only once the delay and the lag have held this long [s]
SETTLE_LAG_S = 2.0  # the lag moves only once delay, mass and lag have held this long [s]
MASS_HOLD_S = 0.05  # the mass moves by at most one hypothesis per this time [s]
NOISE_MEMORY_S = 2.0  # the measurement noise is estimated over this time [s]
NOISE_FLOOR = (3e-5, 1e-3)  # the least noise of (dpsi [rad], y [m]) the hypotheses are scored against
PREVIEW_MAX_STEPS = 600  # the longest curvature preview beyond the predicted sample [samples]
HEADING_WALK = 1e-8  # [rad^2 per sample] the control filter's random walk of the heading: it keeps the filter's
#                      heading gain moderate, which a delay or lag that is a little off needs (tested)


# -- models and gains (pure functions of the parameters) -------------------------------------------------------

def lag_model(vehicle, speed_mps: float, mass_kg: float, tau_s: float, dt: float):
    """The car behind a first-order steering lag, with a steering-equivalent disturbance, discretised (ZOH).

    Parameters
    ----------
    vehicle : VehicleParams
    speed_mps, mass_kg, tau_s, dt : float
        Speed [m/s], virtual mass [kg], the lag's time constant [s] (0: none), sample time [s].

    Returns
    -------
    a : ndarray (6, 6), b_u : ndarray (6,), b_rho : ndarray (6,)
        State [beta, r, dpsi, y, delta, d]: eq. 2's four, the front-wheel angle delta (the lag's state) and a
        constant d added to delta at the tyres; inputs the lag's target u [rad] and the curvature rho [1/m], both
        held over the step.  With tau_s = 0 the angle is the target at once (delta_{k+1} = u_k, the car sees u_k
        over the step), the limit of the lag as tau -> 0.
    """
    a, b = path_frame_matrices(vehicle, speed_mps, mass_kg)
    if tau_s > 0.0:
        ac = np.zeros((6, 6))
        ac[:4, :4] = a
        ac[:4, 4] = ac[:4, 5] = b[:, 0]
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
    """X of the discrete algebraic Riccati equation X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q.

    The structure-preserving doubling algorithm (Chu, Fan, Lin 2005): A_{k+1} = A_k W^-1 A_k,
    G_{k+1} = G_k + A_k W^-1 G_k A_k', H_{k+1} = H_k + A_k' H_k W^-1 A_k with W = I + G_k H_k, G_0 = B R^-1 B',
    H_0 = Q; H_k -> X quadratically.  :class:`InputError` if it does not converge (no stabilising solution).
    """
    eye = np.eye(a.shape[0])
    ak = np.array(a, dtype=float)
    gk = b @ np.linalg.solve(r, b.T)
    hk = np.array(q, dtype=float)
    for _ in range(max_iter):
        w = eye + gk @ hk
        w_a = np.linalg.solve(w, ak)
        h_next = hk + ak.T @ hk @ w_a
        gk = gk + ak @ np.linalg.solve(w, gk) @ ak.T
        ak = ak @ w_a
        h_next = 0.5 * (h_next + h_next.T)
        gk = 0.5 * (gk + gk.T)
        done = np.linalg.norm(h_next - hk, 1) <= tol * max(1.0, np.linalg.norm(h_next, 1))
        hk = h_next
        if done:
            return hk
    raise InputError("dare: the Riccati iteration did not converge (no stabilising solution)")


def kalman_gain(a, c, process, noise) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state filter gain K (x(k|k) = x(k|k-1) + K nu) and the innovation covariance's inverse."""
    p = dare(a.T, c.T, process, noise)
    s_inv = np.linalg.inv(c @ p @ c.T + noise)
    return p @ c.T @ s_inv, s_inv


def lq_preview(a, b, q, r: float, w, max_steps: int = PREVIEW_MAX_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """LQ state feedback and the preview gains of a disturbance known ahead.

    For x_{k+1} = A x_k + b v_k + w s_k with s_k known ahead, v_k = -K x_k - sum_j c_j s_{k+j} minimises
    sum x'Q x + r v^2: c_j = (r + b'Pb)^-1 b' (A - bK)'^j P w, P the Riccati solution.  The sum is cut where
    c_j has fallen below 1e-9 of its largest value (or after ``max_steps``).

    Returns
    -------
    k : ndarray (n,), c : ndarray (J,)
    """
    p = dare(a, b[:, None], q, np.array([[r]]))
    g = b / (r + float(b @ p @ b))
    k = g @ p @ a
    a_cl_t = (a - np.outer(b, k)).T
    h = p @ w
    c = []
    for _ in range(max_steps):
        c.append(float(g @ h))
        if len(c) > 20 and abs(c[-1]) < 1e-9 * max(abs(v) for v in c):
            break
        h = a_cl_t @ h
    return k, np.array(c)


_C = np.zeros((2, 6))
_C[0, 2] = _C[1, 3] = 1.0  # the measurements: dpsi, y


class _Noise:
    """The filters' noise model: the measurement noise assumed for their gains, and the process noise."""

    def __init__(self, heading_rad: float, position_m: float, disturbance_rate: float, dt: float,
                 heading_walk: float = 0.0) -> None:
        self.r = np.diag([heading_rad**2, position_m**2])
        self.disturbance_rate = disturbance_rate  # d's random walk [rad/sqrt(s)]
        self.heading_walk = heading_walk  # [rad^2 per sample]
        self.dt = dt

    def process(self, b_rho) -> np.ndarray:
        q = np.outer(b_rho, b_rho) * 1e-8 + 1e-14 * np.eye(6)  # the road's curvature: 1e-4 1/m per sample
        q[2, 2] += self.heading_walk
        q[4, 4] += 1e-8  # the front-wheel angle: 1e-4 rad per sample
        q[5, 5] += self.disturbance_rate**2 * self.dt
        return q


class _Grid:
    """The models of the (lag, mass, rear stiffness) hypotheses at one speed, built when first asked for, and the
    filter gain of each lag (at the nominal mass and axle balance: it need not be optimal for every hypothesis)."""

    def __init__(self, vehicles, speed, taus, masses, dt, gains) -> None:
        self._vehicles, self._speed, self._taus, self._masses, self._dt = vehicles, speed, taus, masses, dt
        self._k_t = [gain.T for gain in gains]
        self._models: dict = {}
        self._key, self._rows = None, None

    def _model(self, i: int, j: int, b: int):
        model = self._models.get((i, j, b))
        if model is None:
            a, b_u, b_rho = lag_model(self._vehicles[b], self._speed, float(self._masses[j]), float(self._taus[i]),
                                      self._dt)
            model = self._models[(i, j, b)] = (a.T, b_u, b_rho, self._k_t[i])
        return model

    def rows(self, control: "_Control", delays: int, width: int, tau_index: int, mass_index: int, rear_index: int):
        """(A^T, b_u, b_rho, K^T) stacked per row of the bank: ``delays`` rows on the control model; every lag at
        the current mass and rear stiffness, ``width`` rows each; every (mass, rear stiffness) at the current lag."""
        key = (id(control), delays, width, tau_index, mass_index, rear_index)
        if self._key != key:
            models = ([self._model(i, mass_index, rear_index) for i in range(len(self._taus)) for _ in range(width)]
                      + [self._model(tau_index, j, b) for j in range(len(self._masses))
                         for b in range(len(self._vehicles))])
            here = (control.a.T, control.b_u, control.b_rho, control.bank_k_t)
            self._rows = tuple(np.concatenate([np.repeat(here[q][None], delays, axis=0),
                                               np.array([model[q] for model in models])]) for q in range(4))
            self._key = key
        return self._rows


class _Control:
    """The control model of one (speed, mass, lag): the control filter, the bank's gain, the LQ designs and the
    prediction's matrix powers."""

    def __init__(self, vehicle, speed, mass, tau, dt, max_steps, weights, noise: _Noise, bank_noise: _Noise) -> None:
        a, b_u, b_rho = lag_model(vehicle, speed, mass, tau, dt)
        self.a, self.b_u, self.b_rho = a, b_u, b_rho
        # the control filter's 7th state is an offset of the measured heading (a heading bias, or the steady
        # side-slip a wrong mass gets wrong): with as many disturbances as measurements, y is offset-free
        a7 = np.eye(7)
        a7[:6, :6] = a
        c7 = np.zeros((2, 7))
        c7[:, :6] = _C
        c7[0, 6] = 1.0
        q7 = np.zeros((7, 7))
        q7[:6, :6] = noise.process(b_rho)
        q7[6, 6] = 1e-8 * dt  # the heading offset's random walk, 1e-4 rad/sqrt(s)
        self.kf, _ = kalman_gain(a7, c7, q7, noise.r)
        self.bank_k_t = kalman_gain(a, _C, bank_noise.process(b_rho), bank_noise.r)[0].T
        x1, delta1 = steady_cornering(vehicle, speed, mass, 1.0)
        self.x1 = np.append(np.asarray(x1, dtype=float), delta1)  # steady cornering per unit curvature
        self.delta1 = float(delta1)
        self._weights = weights
        self._lq: dict = {}
        powers = [np.eye(6)]
        for _ in range(max_steps):
            powers.append(a @ powers[-1])
        self.powers = np.array(powers)  # A^j, (N_max + 1, 6, 6)
        self.g_u = self.powers @ b_u  # A^j b_u
        self.g_rho = self.powers @ b_rho

    def lq(self, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """(K, preview gains) of the LQ with the state weights times ``scale``.

        On xi = (x - x1 rho, u_prev + d - delta1 rho): the deviation from steady cornering and the last command's,
        with the command's change as the input (u_k = u_{k-1} + dv, cost q_heading dpsi^2 + q_lateral y^2 +
        r_steer v_prev^2 + r_rate dv^2).  The curvature's change rho_k - rho_{k+1} drives xi through (x1, delta1).
        """
        gains = self._lq.get(scale)
        if gains is None:
            q_heading, q_lateral, r_steer, r_rate = self._weights
            a6 = np.zeros((6, 6))
            a6[:5, :5] = self.a[:5, :5]
            a6[:5, 5] = self.b_u[:5]
            a6[5, 5] = 1.0
            b6 = np.append(self.b_u[:5], 1.0)
            q = np.diag([0.0, 0.0, scale * q_heading, scale * q_lateral, 0.0, r_steer])
            gains = self._lq[scale] = lq_preview(a6, b6, q, r_rate, np.append(self.x1, self.delta1))
        return gains


class ActuatorLQR:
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
        heading = option_in_range("heading_noise_rad", heading_noise_rad, 0.0, 1.0, low_open=True)
        position = option_in_range("position_noise_m", position_noise_m, 0.0, 10.0, low_open=True)
        rate = option_in_range("disturbance_rate", disturbance_rate, 0.0, 10.0, low_open=True)
        control_rate = option_in_range("control_disturbance_rate", control_disturbance_rate, 0.0, 10.0, low_open=True)
        self.noise = _Noise(heading, position, rate, dt)
        self.control_noise = _Noise(heading, position, control_rate, dt, HEADING_WALK)
        self.max_steer = option_in_range("max_steer_rad", max_steer_rad, 0.0, 1.5, low_open=True)
        self._lag_evidence = option_in_range("lag_evidence", lag_evidence, EVIDENCE, 1e9)
        self._near_evidence = option_in_range("near_evidence", near_evidence, EVIDENCE, 1e9)
        self._far_evidence = option_in_range("far_evidence", far_evidence, EVIDENCE, 1e9)
        self._rear_evidence = option_in_range("rear_evidence", rear_evidence, EVIDENCE, 1e9)
        self.seed = int(seed)
        self._vehicle = context.vehicle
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
            gain = self._gain_cache[key] = kalman_gain(a, _C, self.noise.process(b_rho), self.noise.r)[0]
        return gain

    def _grid(self) -> _Grid:
        cell, speed = self._cell_speed()
        grid = self._grid_cache.get(cell)
        if grid is None:
            gains = [self._gain(cell, speed, float(tau)) for tau in self._taus]
            grid = self._grid_cache[cell] = _Grid(self._vehicles, speed, self._taus, self._masses, self.dt, gains)
        return grid

    def _control(self) -> _Control:
        cell, speed = self._cell_speed()
        key = (cell, self._mass_step, self._tau_index, self._rear_index)
        model = self._control_cache.get(key)
        if model is None:
            model = self._control_cache[key] = _Control(self._vehicles[self._rear_index], speed,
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

    # -- contract -------------------------------------------------------------------------------------------
    def reset(self) -> None:
        self._fill(0.0, 0.0)

    def warm_start(self, steering_rad: float, curvature_1pm: float) -> None:
        """Hook: every hypothesis in steady cornering with the steady steering in the command history."""
        self._fill(steering_rad, curvature_1pm)

    def schedule_speed(self, speed_mps: float) -> None:
        """Hook: the models of the speed cell of ``speed_mps``."""
        self.speed = float(speed_mps)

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

    # -- identification --------------------------------------------------------------------------------------
    def _update_bank(self, k: int, z: np.ndarray, valid: bool) -> None:
        """Advance every hypothesis from sample k - 1 to k, score it on z_k, pick the estimates."""
        a_t, b_u, b_rho, k_t = self._grid().rows(self._control(), len(self._delays), self._width, self._tau_index,
                                                 self._mass_index, self._rear_index)
        applied = self._u[(k - 1 - self._lags) % self._size]
        x = np.einsum("ij,ijk->ik", self._bank, a_t) + applied[:, None] * b_u + self._last_rho * b_rho
        if valid:
            nu = z - x[:, 2:4]
            w_heading, w_lateral = self._noise_weights(z)
            self._cost *= self.forgetting
            self._cost += w_heading * nu[:, 0] ** 2 + w_lateral * nu[:, 1] ** 2
            x += np.einsum("ij,ijk->ik", nu, k_t)
        self._bank = x
        if valid:
            self._choose_delay()
            self._choose_lag()
            self._choose_mass()

    def _noise_weights(self, z: np.ndarray) -> tuple[float, float]:
        """1 / variance of the noise of (dpsi, y), estimated from the measurements' second differences (white noise
        of variance s^2 gives differences of variance 6 s^2; the car's own motion adds little at this sample rate)
        and floored: the hypotheses are scored in units of the noise the car really has."""
        last = self._z_last
        if len(last) == 2:
            for i in (0, 1):
                second = float(z[i]) - 2.0 * float(last[1][i]) + float(last[0][i])
                self._noise_var[i] += self._noise_gain * (second * second / 6.0 - self._noise_var[i])
            last.pop(0)
        last.append(z)
        return (1.0 / max(self._noise_var[0], NOISE_FLOOR[0] ** 2), 1.0 / max(self._noise_var[1], NOISE_FLOOR[1] ** 2))

    def _blind(self) -> bool:
        """True while "no command has arrived yet" (the longest delay) explains the measurements within the evidence
        of the best hypothesis: from the start until the first response shows (then never again)."""
        if not self._was_blind:
            return False
        cost = self._cost[:len(self._delays)]
        return bool(cost[-1] - cost.min() <= EVIDENCE)

    def _set_lags(self, blind: bool) -> None:
        """The lag hypotheses run at the delays around the anchor, the mass hypotheses at the current delay; while
        blind all at the longest: none of their commands has arrived either, so they stay alike and learn nothing
        they would have to unlearn."""
        key = (blind, self._delay_index, self._anchor)
        if key == self._lags_key:
            return
        self._lags_key = key
        after = self._mass_rows
        if blind or len(self._delays) == 1:
            self._lags[self._lag_rows] = self._lags[after] = self._delays[-1 if blind else 0]
            return
        window = np.clip(self._anchor + np.arange(self._width) - WINDOW_STEPS, 0, int(self._delays[-1]))
        self._lags[self._lag_rows] = np.tile(window, len(self._taus))
        self._lags[after] = self._delays[self._delay_index]

    def _reanchor(self) -> None:
        """The lag hypotheses start again around the current delay, from its state."""
        self._anchor = int(self._delays[self._delay_index])
        self._bank[self._lag_rows] = self._bank[self._delay_index]
        self._cost[self._lag_rows] = 0.0
        self._since_anchor = 0

    def _choose_delay(self) -> None:
        """The delay: while blind the current one (the prior) stays unless it predicted a response that did not
        come, then the shortest delay of the hypotheses that predict none; at the first response the best at once;
        then a move needs evidence, a far one strong evidence (in a quiet steady state the scores of distant
        delays drift apart by chance)."""
        cost = self._cost[:len(self._delays)]
        self._since_delay += 1
        current = self._delay_index
        blind = self._blind()
        if blind:
            last = cost[-1]
            apart = np.flatnonzero(np.abs(cost - last) > TIE * (1.0 + abs(last)))
            tie_start = int(apart[-1]) + 1 if apart.size else 0
            if current < tie_start and cost[current] - last > EVIDENCE:
                self._delay_index = tie_start
        else:
            best = int(np.argmin(cost))  # ties: the smallest delay
            far = abs(int(self._delays[best]) - int(self._delays[current])) > NEAR_STEPS
            if self._was_blind or cost[current] - cost[best] > (self._far_evidence if far else self._near_evidence):
                self._delay_index = best
                if far or self._was_blind:  # another delay altogether: masses, rears start again from its state
                    self._bank[self._mass_rows.start:] = self._bank[best]
                    self._cost[self._mass_rows.start:] = 0.0
                    self._since_delay = 0
                if self._was_blind or abs(int(self._delays[best]) - self._anchor) > WINDOW_STEPS // 2:
                    self._reanchor()
        self._was_blind = blind
        self._set_lags(blind)

    def _choose_lag(self) -> None:
        """The lag: a neighbour with its own best delay among those around the current one (a slower lag and a
        shorter delay explain a response alike at low frequency), on strong evidence, and only once delay, mass
        and lag have held for ``SETTLE_LAG_S``: right after a first response a heavier car and a slower lag explain
        it alike too, and in a quiet steady state the lag's effect is small."""
        self._since_anchor += 1
        self._since_lag += 1
        if self._was_blind or len(self._taus) == 1 or min(self._since_anchor, self._since_lag, self._since_mass,
                                                          self._since_delay) < self._settle_lag:
            return
        cost = self._cost[self._lag_rows].reshape(len(self._taus), self._width)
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
            row = self._lag_rows.start + best[0] * self._width + best[1]
            self._tau_index = best[0]
            self._delay_index = int(self._lags[row])  # (the delays are 0, 1, ..., N_max samples)
            # the delay, mass and rear hypotheses were under the old lag: they start again from the new one's state
            n_delays, after = len(self._delays), slice(self._mass_rows.start, None)
            self._bank[:n_delays] = self._bank[after] = self._bank[row]
            self._cost[:n_delays] = self._cost[after] = 0.0
            self._since_lag = 0
            self._set_lags(False)

    def _choose_mass(self) -> None:
        """The mass and the rear stiffness: one neighbour at a time (of the 3 x 3 around the current pair) towards
        the hypothesis that explains the measurements best, a move of the rear stiffness on stronger evidence (a
        heavier car and a softer rear explain a quiet steady state alike); the mass refined by the parabola through
        the scores at the current rear stiffness and smoothed for the control model."""
        if self._was_blind or min(self._since_delay, self._since_lag) < self._settle:
            return
        n_rears = len(self._rears)
        cost = self._cost[self._mass_rows].reshape(len(self._masses), n_rears)
        m, b = self._mass_index, self._rear_index
        m0, b0 = max(m - 1, 0), max(b - 1, 0)
        near = cost[m0:m + 2, b0:b + 2]
        flat = int(np.argmin(near))
        j, c = m0 + flat // near.shape[1], b0 + flat % near.shape[1]
        self._since_mass += 1
        if (j, c) != (m, b) and self._since_mass >= self._mass_hold:
            if c != b and cost[m, b] - cost[j, c] > self._rear_evidence:
                self._mass_index, self._rear_index = m, b = j, c
                self._since_mass = 0
            else:
                j = m0 + int(np.argmin(cost[m0:m + 2, b]))
                if j != m and cost[m, b] - cost[j, b] > EVIDENCE:
                    self._mass_index = m = j
                    self._since_mass = 0
        log_mass = _vertex(self._log_masses, cost[:, b], m)
        self._log_mass += self._smoothing * (log_mass - self._log_mass)
        step = int(round(self._log_mass / math.log(MASS_QUANTUM)))
        if abs(step - self._mass_step) >= 2:  # (each move builds a control model: only on a 1% change)
            self._mass_step = step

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
