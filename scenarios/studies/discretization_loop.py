"""The discrete closed loop of the discretisation study: its state matrix, spectral radius and verdict
(``stable``, ``marginal`` or ``unstable``, a Jordan block at z = 1 included)."""

from __future__ import annotations

import math

import numpy as np

from dobdrive.agent.errors import ScenarioError

__all__ = ["MARGIN", "JORDAN_CLUSTER", "NULL_TOLERANCE", "verdict_of_radius", "jordan_at_one", "loop_verdict",
           "loop_matrix", "loop_radius"]

# a loop is stable when its spectral radius is below 1 - MARGIN, unstable above 1 + MARGIN, else marginal (a mode
# on the unit circle: the eigenvalues of a double pole are found to about sqrt(eps) ~ 1.5e-8, so 1e-6 separates
# "on the circle" from a genuinely slow mode; the slowest stable mode here, at Ts = 1 ms, is 1e-3 inside)
MARGIN = 1e-6
JORDAN_CLUSTER = 1e-4  # eigenvalues this close to z = 1 are one (repeated) eigenvalue: a double eigenvalue is found to
#                        about sqrt(eps |A|) (1e-8 .. 1e-5 here), the slowest genuine mode is 3.7e-4 from 1 (Ts = 1 ms)
NULL_TOLERANCE = 1e-9  # singular values of A - I below this (relative to |A|) span its null space (found: < 1e-15,
#                        the next ones >= 5e-5)


def verdict_of_radius(radius: float) -> str:
    """``stable`` below 1 - MARGIN, ``unstable`` above 1 + MARGIN (or not finite), else ``marginal``."""
    if not math.isfinite(radius):
        return "unstable"
    if radius < 1.0 - MARGIN:
        return "stable"
    return "unstable" if radius > 1.0 + MARGIN else "marginal"


def jordan_at_one(matrix: np.ndarray) -> tuple[int, int]:
    """(algebraic, geometric) multiplicity of the eigenvalue z = 1 of ``matrix``: the eigenvalues within
    ``JORDAN_CLUSTER`` of 1, and the dimension of the null space of ``matrix - I`` (its eigenvectors).  A
    geometric multiplicity below the algebraic one is a Jordan block: states grow like k (polynomially)."""
    eigenvalues = np.linalg.eigvals(matrix)
    algebraic = int(np.count_nonzero(np.abs(eigenvalues - 1.0) < JORDAN_CLUSTER))
    if not algebraic:
        return 0, 0
    singular = np.linalg.svd(matrix - np.eye(len(matrix)), compute_uv=False)
    geometric = int(np.count_nonzero(singular < NULL_TOLERANCE * max(1.0, float(singular[0]))))
    return algebraic, geometric


def loop_verdict(matrix: np.ndarray) -> tuple[float, str]:
    """(spectral radius, verdict) of a closed loop: ``stable``, ``marginal`` (simple modes on the unit circle)
    or ``unstable`` (a mode outside, or a Jordan block at z = 1: a repeated eigenvalue 1 with fewer eigenvectors,
    whose states grow without bound although the computed radius rounds to about 1)."""
    if not np.all(np.isfinite(matrix)):
        return math.inf, "unstable"
    radius = float(np.max(np.abs(np.linalg.eigvals(matrix))))
    verdict = verdict_of_radius(radius)
    if verdict != "stable":
        algebraic, geometric = jordan_at_one(matrix)
        if geometric < algebraic:
            verdict = "unstable"
    return radius, verdict


def loop_matrix(case, speed_mps: float) -> np.ndarray:
    """The state matrix of the closed loop ``case`` is stepped in at ``speed_mps`` [m/s] (the linear plant, a
    controller with ``state_space``): states [plant's beta, r, dpsi, y; the controller's].

    Plant ``x+ = A x + B_u u`` (the path-frame ZOH at the speed), ``y = x[3]``;
    controller ``x_c+ = A_c x_c + B_c y``, ``u = C_c x_c + D_c y`` (its own
    realisation, the one the batched sweep steps).  Road curvature and wind
    are inputs and do not enter it.
    """
    a_p, b_p = case.plant.matrices(speed_mps)
    realisation = case.controller.state_space()
    if realisation is None:
        raise ScenarioError("discretization-study: the controller has no fixed realisation (a scheduled nominal model)")
    a_c, b_c, c_c, d_c = (np.atleast_1d(np.asarray(v, dtype=float)) for v in realisation)
    a_c = a_c.reshape(len(b_c), len(b_c))
    b_u = b_p[:, 0]
    n_p, n_c = a_p.shape[0], a_c.shape[0]
    c_p = np.zeros(n_p)
    c_p[3] = 1.0
    loop = np.zeros((n_p + n_c, n_p + n_c))
    loop[:n_p, :n_p] = a_p + float(d_c[0]) * np.outer(b_u, c_p)
    loop[:n_p, n_p:] = np.outer(b_u, c_c)
    loop[n_p:, :n_p] = np.outer(b_c, c_p)
    loop[n_p:, n_p:] = a_c
    return loop


def loop_radius(case, speed_mps: float) -> float:
    """Spectral radius of :func:`loop_matrix` (< 1: the loop is stable; inf when it is not finite)."""
    loop = loop_matrix(case, speed_mps)
    if not np.all(np.isfinite(loop)):
        return math.inf
    return float(np.max(np.abs(np.linalg.eigvals(loop))))
