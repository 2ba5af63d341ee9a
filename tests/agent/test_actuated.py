"""Tier 1: the parts of ``lqr+actuator``: the model with the lag, the Riccati solver, the preview gains, bad options.

The references are python-control (``dare``, ``c2d``) and a batch least-squares solution of the finite-horizon
problem, neither of which the controller uses.
"""

import control
import numpy as np
import pytest

from dobdrive.agent.controllers.actuated import ActuatorLQR, dare, kalman_gain, lag_model, lq_preview
from dobdrive.agent.controllers.contract import ControllerContext
from dobdrive.agent.errors import InputError
from dobdrive.agent.model import path_frame_matrices
from dobdrive.agent.params import EQ21

DT = 0.01


class _Arc:
    def curvature_at(self, arc_length_m):
        return 1 / 180


def _continuous_with_lag(speed, mass, tau):
    """The textbook augmentation, written out: car (eq. 2) + delta' = (u - delta)/tau + a constant d at the tyres."""
    a, b = path_frame_matrices(EQ21, speed, mass)
    ac = np.zeros((6, 6))
    ac[:4, :4] = a
    ac[:4, 4] = b[:, 0]
    ac[:4, 5] = b[:, 0]
    ac[4, 4] = -1 / tau
    bc = np.zeros((6, 2))
    bc[4, 0] = 1 / tau
    bc[:4, 1] = b[:, 1]
    return ac, bc


@pytest.mark.parametrize("speed, mass, tau", [(50 / 3.6, 1600.0, 0.27), (90 / 3.6, 3200.0, 0.05)])
def test_the_model_with_the_lag_is_python_controls_zoh(speed, mass, tau):
    ad, b_u, b_rho = lag_model(EQ21, speed, mass, tau, DT)
    ac, bc = _continuous_with_lag(speed, mass, tau)
    ref = control.c2d(control.ss(ac, bc, np.eye(6), np.zeros((6, 2))), DT, "zoh")
    # both are the exact ZOH of a matrix with eigenvalues up to ~50/s at 10 ms: the matrix exponentials agree
    # to roundoff of |e^(A Ts)| ~ 1 times the condition of the scaling-and-squaring steps
    np.testing.assert_allclose(ad, ref.A, atol=1e-12)
    np.testing.assert_allclose(np.column_stack([b_u, b_rho]), ref.B, atol=1e-12)


def test_the_model_without_a_lag_is_its_limit():
    """tau -> 0: the angle reaches the target within the step; the car sees the target over the whole step."""
    instant = lag_model(EQ21, 25.0, 2000.0, 0.0, DT)
    fast = lag_model(EQ21, 25.0, 2000.0, 1e-5, DT)
    # exp(-Ts/tau) = exp(-1000): the lag is gone; what is left is the car's response within the first 1e-5 s
    # of the step, of relative order tau / Ts = 1e-3 in the input columns
    np.testing.assert_allclose(instant[1], fast[1], rtol=2e-3, atol=1e-12)
    np.testing.assert_allclose(instant[0][:4, :4], fast[0][:4, :4], atol=1e-12)


def _random_stabilisable(rng, n, m):
    a = rng.normal(size=(n, n)) * 0.6
    a[0, 0] = 1.0  # an integrator, as the car's heading and position
    return a, rng.normal(size=(n, m))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_riccati_solver_is_python_controls(seed):
    rng = np.random.default_rng(seed)
    a, b = _random_stabilisable(rng, 5, 2)
    q = np.diag(rng.uniform(0.1, 2.0, 5))
    r = np.diag(rng.uniform(0.5, 2.0, 2))
    mine = dare(a, b, q, r)
    ref, _, _ = control.dare(a, b, q, r)
    # the doubling iteration stops at a relative change of 1e-13; the solution's conditioning on these small
    # well-scaled problems is O(10), so 1e-9 relative leaves three orders of margin
    np.testing.assert_allclose(mine, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_the_filter_and_the_regulator_on_the_cars_model_are_python_controls():
    """The badly scaled case that matters: the car with the lag (states in rad and m, noise of 1e-4 rad, 1 cm)."""
    ad, b_u, b_rho = lag_model(EQ21, 90 / 3.6, 3200.0, 0.27, DT)
    c = np.zeros((2, 6))
    c[0, 2] = c[1, 3] = 1.0
    process = np.outer(b_rho, b_rho) * 1e-8 + 1e-14 * np.eye(6)
    process[4, 4] += 1e-8
    process[5, 5] += 0.003**2 * DT
    noise = np.diag([1e-8, 1e-4])
    gain, _ = kalman_gain(ad, c, process, noise)
    p_ref, _, _ = control.dare(ad.T, c.T, process, noise)
    gain_ref = p_ref @ c.T @ np.linalg.inv(c @ p_ref @ c.T + noise)
    # the covariances span 1e-14 .. 1e-2: compare the gains relative to their largest entry
    np.testing.assert_allclose(gain, gain_ref, atol=1e-7 * np.abs(gain_ref).max())
    q = np.diag([0.0, 0.0, 0.1, 1.0, 0.0])
    k, _ = lq_preview(ad[:5, :5], b_u[:5], q, 10.0, np.zeros(5))
    k_ref, _, _ = control.dlqr(ad[:5, :5], b_u[:5, None], q, np.array([[10.0]]))
    np.testing.assert_allclose(k, np.ravel(k_ref), rtol=1e-7, atol=1e-9)


def test_the_preview_gains_solve_the_finite_horizon_problem():
    """v_0 = -K x_0 - sum_j c_j s_j against the batch least-squares solution of the same problem (horizon H with the
    Riccati solution as terminal cost, s_j = 0 from j0 < H on: then the two problems are the same)."""
    ad, b_u, _ = lag_model(EQ21, 60 / 3.6, 2000.0, 0.27, DT)
    a, b = ad[:5, :5], b_u[:5]
    q = np.diag([0.0, 0.0, 0.1, 1.0, 0.0])
    r = 10.0
    w = np.array([0.001, 0.05, -0.001, 0.0, 0.02])  # a disturbance direction (a curvature change's)
    k, c = lq_preview(a, b, q, r, w, max_steps=150)
    p = dare(a, b[:, None], q, np.array([[r]]))
    horizon, j0 = 150, 60
    rng = np.random.default_rng(4)
    s = np.zeros(horizon)
    s[:j0] = rng.normal(size=j0)
    x0 = rng.normal(size=5) * [0.01, 0.05, 0.02, 0.3, 0.01]
    # x_k = A^k x0 + sum_{i<k} A^(k-1-i) (b v_i + w s_i): stack x_1 .. x_H, minimise sum_{k<H} x'Qx + r v^2 + x_H' P x_H
    # (x'Px is the whole cost to go from x_H on, its stage cost included)
    n = 5
    phi = np.zeros((horizon * n, n))
    gam = np.zeros((horizon * n, horizon))
    drift = np.zeros(horizon * n)
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(a @ powers[-1])
    for kk in range(1, horizon + 1):
        rows = slice((kk - 1) * n, kk * n)
        phi[rows] = powers[kk]
        for i in range(kk):
            gam[rows, i] = powers[kk - 1 - i] @ b
            drift[rows] += powers[kk - 1 - i] @ w * s[i]
    weights = [q] * (horizon - 1) + [p]
    root = np.zeros((horizon * n, horizon * n))
    for kk, wk in enumerate(weights):
        evals, evecs = np.linalg.eigh(wk)
        root[kk * n:(kk + 1) * n, kk * n:(kk + 1) * n] = (evecs * np.sqrt(np.maximum(evals, 0.0))) @ evecs.T
    lhs = np.vstack([root @ gam, np.sqrt(r) * np.eye(horizon)])
    rhs = -np.concatenate([root @ (phi @ x0 + drift), np.zeros(horizon)])
    v_batch = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    v_riccati = -k @ x0 - c[:horizon] @ s
    # a least-squares problem of 900 rows whose columns span ~1e-6 .. 1: its solution carries ~1e-9 relative error
    assert v_riccati == pytest.approx(v_batch[0], rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("option, value", [("max_delay_s", 4.0), ("r_steer", 0.0), ("dither_rad", -1e-4),
                                           ("delay_s", 2.0), ("time_constant_s", -0.1), ("mass_kg", 10.0),
                                           ("memory_s", float("nan")), ("lag_evidence", 1.0),
                                           ("prior_delay_s", 2.0)])
def test_bad_options_name_the_field(option, value):
    with pytest.raises(InputError, match=option):
        ActuatorLQR(ControllerContext(DT, EQ21, 25.0, _Arc()), **{option: value})
