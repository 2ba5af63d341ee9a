"""``lqr+actuator``'s models and gains (:mod:`dobdrive.agent.controllers.actuated`): the car behind a first-order
steering lag, the Riccati solutions (structure-preserving doubling, numpy only; the tests check them against
python-control), the filters' noise model, the models of the hypotheses at one speed and the control model of one
(speed, mass, lag, rear stiffness) with its LQ designs and prediction powers.

Pure functions of the parameters, and the objects that compute and keep them when first asked for.
"""

from __future__ import annotations

import numpy as np

from dobdrive.agent.discretize import zoh_state_space
from dobdrive.agent.errors import InputError
from dobdrive.agent.model import path_frame_matrices, steady_cornering

__all__ = ["lag_model", "dare", "kalman_gain", "lq_preview", "Noise", "HypothesisGrid", "ControlModel", "MEASUREMENT",
           "PREVIEW_MAX_STEPS", "MASS_QUANTUM"]

MASS_QUANTUM = 1.005  # the control model's mass is kept on a grid of 0.5% steps
PREVIEW_MAX_STEPS = 600  # the longest curvature preview beyond the predicted sample [samples]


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


MEASUREMENT = np.zeros((2, 6))
MEASUREMENT[0, 2] = MEASUREMENT[1, 3] = 1.0  # the measurements: dpsi, y


class Noise:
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


class HypothesisGrid:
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

    def rows(self, control: "ControlModel", delays: int, width: int, tau_index: int, mass_index: int, rear_index: int):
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


class ControlModel:
    """The control model of one (speed, mass, lag): the control filter, the bank's gain, the LQ designs and the
    prediction's matrix powers."""

    def __init__(self, vehicle, speed, mass, tau, dt, max_steps, weights, noise: Noise, bank_noise: Noise) -> None:
        a, b_u, b_rho = lag_model(vehicle, speed, mass, tau, dt)
        self.a, self.b_u, self.b_rho = a, b_u, b_rho
        # the control filter's 7th state is an offset of the measured heading (a heading bias, or the steady
        # side-slip a wrong mass gets wrong): with as many disturbances as measurements, y is offset-free
        a7 = np.eye(7)
        a7[:6, :6] = a
        c7 = np.zeros((2, 7))
        c7[:, :6] = MEASUREMENT
        c7[0, 6] = 1.0
        q7 = np.zeros((7, 7))
        q7[:6, :6] = noise.process(b_rho)
        q7[6, 6] = 1e-8 * dt  # the heading offset's random walk, 1e-4 rad/sqrt(s)
        self.kf, _ = kalman_gain(a7, c7, q7, noise.r)
        self.bank_k_t = kalman_gain(a, MEASUREMENT, bank_noise.process(b_rho), bank_noise.r)[0].T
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
