"""The plain-float floor of ``dobdrive bench --only loop``: the engine's per-step work with no dobdrive objects.

:func:`plain_float_loop` is what a careful programmer would write in plain
Python for one case of ``paper-ellipse`` under ``pd+dob`` without a world:
local floats and lists only, every sample doing the work the engine's step
must do on that case:

* measure: the lateral offset e = y - l_s sin(dpsi) from the plant's state and
  the divergence check on |y|;
* control: the PD on r - y and the DOB's two IIR filters (transposed direct
  form II, Q / G_n on y and Q on u) with the algebraic loop of a Q with
  feed-through solved as the controller does;
* integrate: the 4-state plant update [Ad | Bd] [beta, r, dpsi, y, u, rho, F]
  with the road's curvature looked up at the plant's arc length (the road's
  curvature table, linear interpolation, the lap wrapped) and the arc length
  advanced with the compensated sum;
* record: the channels that vary on that case (y, e, dpsi, s, the steering
  command, the observer's estimate, the yaw rate) into preallocated lists.

:func:`floor_inputs` takes the numbers from a built case (the plant's
matrices, the controller's filter coefficients, the road's table) before the
loop, so both loops run on the same coefficients and produce the same samples
(tested to 1e-12): the floor does the same work, not a similar one.
"""

from __future__ import annotations

import time
from math import sin

__all__ = ["floor_inputs", "plain_float_loop"]


def floor_inputs(case) -> dict:
    """The plain numbers of a ``pd+dob`` case without a world (a rest start on an analytic road).

    Parameters
    ----------
    case : dobdrive.agent.engine.Case
        Built by :func:`dobdrive.scenarios.api.build_case` for ``paper-ellipse`` and ``pd+dob`` (ideal car, no delays,
        no sensor, no crosswind).

    Returns
    -------
    dict
        Floats, tuples and lists only: ``flat`` (the 28 entries of [Ad | Bd] row by row), ``preview_m``,
        ``dt`` [s], ``speed_mps``, ``kp``, ``kd``, ``g`` and ``q`` (each ``(b, a)`` coefficient lists of a
        filter, a_0 = 1), ``table`` (curvature values [1/m]), ``inverse_spacing`` [1/m], ``lap_m`` [m],
        ``limit_m`` [m].
    """
    plant, controller = case.plant, case.controller
    speed = case.speed_mps
    rows = plant.cells(speed)
    table = case.road.curvature_table()
    return {
        "flat": [float(v) for row in rows for v in row],
        "preview_m": float(plant.preview_m),
        "dt": float(case.dt),
        "speed_mps": float(speed),
        "kp": float(controller.pd._kp),
        "kd": float(controller.pd._kd),
        "g": (list(controller._q_over_gn.tf.num), list(controller._q_over_gn.tf.den)),
        "q": (list(controller._q_u.tf.num), list(controller._q_u.tf.den)),
        "table": list(table._values),
        "inverse_spacing": float(table._inverse_spacing),
        "lap_m": float(table.length_m),
        "limit_m": float(case.divergence_limit_m),
    }


def plain_float_loop(inputs: dict, steps: int) -> tuple[dict, float]:
    """Run ``steps`` samples of the plain-float loop; (the recorded channels, the loop's wall time [s]).

    Parameters
    ----------
    inputs : dict
        From :func:`floor_inputs`.
    steps : int
        Samples.

    Returns
    -------
    channels : dict of list of float
        ``y``, ``e``, ``dpsi``, ``s``, ``u``, ``estimate``, ``yaw_rate`` per sample (the state at the sample,
        the command computed from it).
    wall_s : float
        perf_counter seconds of the loop alone.
    """
    (a00, a01, a02, a03, b00, b01, b02, a10, a11, a12, a13, b10, b11, b12,
     a20, a21, a22, a23, b20, b21, b22, a30, a31, a32, a33, b30, b31, b32) = inputs["flat"]
    preview, dt, speed = inputs["preview_m"], inputs["dt"], inputs["speed_mps"]
    kp, kd = inputs["kp"], inputs["kd"]
    g_num, g_den = inputs["g"]
    q_num, q_den = inputs["q"]
    g0, q0 = g_num[0], q_num[0]
    g_b, g_a, q_b, q_a = g_num[1:], g_den[1:], q_num[1:], q_den[1:]
    ng, nq = len(g_b), len(q_b)
    gs, qs = [0.0] * ng, [0.0] * nq
    table, inverse_spacing, lap = inputs["table"], inputs["inverse_spacing"], inputs["lap_m"]
    last = len(table) - 2
    limit = inputs["limit_m"]
    y_log, e_log, dpsi_log, s_log = [0.0] * steps, [0.0] * steps, [0.0] * steps, [0.0] * steps
    u_log, est_log, r_log = [0.0] * steps, [0.0] * steps, [0.0] * steps
    beta = r = dpsi = y = 0.0
    s = carry = 0.0
    last_error = 0.0
    wind = 0.0
    scale = 1.0 / (1.0 - q0)
    started = time.perf_counter()
    for k in range(steps):
        # measure
        e = y - preview * sin(dpsi)
        if not (-limit <= y <= limit):
            break
        # control: PD on r - y (r = 0), Q / G_n on y, Q on u (its feed-through q0 solved)
        error = -y
        u1 = kp * error + kd * (error - last_error)
        last_error = error
        qy = g0 * y + gs[0]
        for i in range(ng - 1):
            gs[i] = g_b[i] * y - g_a[i] * qy + gs[i + 1]
        gs[ng - 1] = g_b[ng - 1] * y - g_a[ng - 1] * qy
        u = (u1 - qy + qs[0]) * scale
        qu = q0 * u + qs[0]
        for i in range(nq - 1):
            qs[i] = q_b[i] * u - q_a[i] * qu + qs[i + 1]
        qs[nq - 1] = q_b[nq - 1] * u - q_a[nq - 1] * qu
        # record the sample (the yaw rate after the step, as the engine's trace does)
        y_log[k] = y
        e_log[k] = e
        dpsi_log[k] = dpsi
        s_log[k] = s
        u_log[k] = u
        est_log[k] = qy - qu
        # integrate: the curvature at the plant's arc length, the 4-state update, the arc length
        increment = speed * dt - carry
        pos = (s % lap) * inverse_spacing
        j = int(pos)
        if j > last:
            rho = table[-1]
        else:
            frac = pos - j
            rho = table[j] * (1.0 - frac) + table[j + 1] * frac
        beta, r, dpsi, y = (
            a00 * beta + a01 * r + a02 * dpsi + a03 * y + b00 * u + b01 * rho + b02 * wind,
            a10 * beta + a11 * r + a12 * dpsi + a13 * y + b10 * u + b11 * rho + b12 * wind,
            a20 * beta + a21 * r + a22 * dpsi + a23 * y + b20 * u + b21 * rho + b22 * wind,
            a30 * beta + a31 * r + a32 * dpsi + a33 * y + b30 * u + b31 * rho + b32 * wind,
        )
        r_log[k] = r
        total = s + increment
        carry = (total - s) - increment
        s = total
    wall = time.perf_counter() - started
    return {"y": y_log, "e": e_log, "dpsi": dpsi_log, "s": s_log, "u": u_log, "estimate": est_log,
            "yaw_rate": r_log}, wall
