"""The deterministic closed loop without SUMO: measure -> control -> integrate -> record.

Set-up (ZOH, curvature and wind along the path) happens before the loop; the
loop itself runs on Python floats and preallocated lists and never calls
python-control, scipy or numpy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from agent.discretize import DiscreteTF, zoh_state_space
from agent.filters import DelayLine
from agent.model import path_frame_matrices
from agent.params import VehicleParams


class LinearPlant:
    """Discrete LTI plant ``x+ = Ad x + Bd [delta_f, rho_ref, F_wind]``, output ``y = x[out]``.

    Parameters
    ----------
    ad, bd : array_like
        Discrete matrices, shapes (n, n) and (n, 3).
    output_index : int
        Index of the state that is the lateral deviation y [m].
    """

    def __init__(self, ad, bd, output_index: int) -> None:
        ad = np.asarray(ad, dtype=float)
        bd = np.asarray(bd, dtype=float)
        if bd.shape[1] != 3:
            raise ValueError("plant: Bd must have three columns (steering, curvature, wind)")
        self.ad = ad
        self.bd = bd
        self.output_index = int(output_index)
        self.n_states = ad.shape[0]
        # rows of [Ad | Bd] as float tuples for the step
        self.rows = tuple(tuple(float(v) for v in row) for row in np.hstack([ad, bd]))
        self.initial_state = (0.0,) * self.n_states

    @staticmethod
    def path_frame(
        params: VehicleParams,
        speed_mps: float,
        virtual_mass_kg: float,
        dt: float,
        wind_arm_m: float = 0.0,
        friction: float = 1.0,
    ) -> "LinearPlant":
        """Eq. (2) discretised exactly (ZOH) with all three inputs held over a step."""
        a_matrix, b_matrix = path_frame_matrices(params, speed_mps, virtual_mass_kg, wind_arm_m, friction)
        ad, bd = zoh_state_space(a_matrix, b_matrix, dt)
        return LinearPlant(ad, bd, output_index=3)

    @staticmethod
    def from_transfer_function(tf: DiscreteTF) -> "LinearPlant":
        """Observable-canonical realisation of ``y / delta_f = G(z)`` (no curvature, no wind input).

        Used to run a loop on the nominal model itself (model-regulation checks).
        """
        if not tf.strictly_proper:
            raise ValueError("plant: transfer function must be strictly proper")
        n = tf.order
        a = np.array(tf.den[1:])
        b = np.array(tf.num[1:])
        ad = np.zeros((n, n))
        ad[:, 0] = -a
        ad[:-1, 1:] = np.eye(n - 1)
        bd = np.zeros((n, 3))
        bd[:, 0] = b
        return LinearPlant(ad, bd, output_index=0)


@dataclass
class LoopTrace:
    """What one closed-loop run produced (all arrays have ``steps`` samples)."""

    time_s: np.ndarray
    lateral_deviation_m: np.ndarray  # true deviation y at the preview distance [m]
    steering_rad: np.ndarray  # steering applied to the plant (after the actuator delay) [rad]
    command_rad: np.ndarray  # controller output (before the actuator delay) [rad]
    observer_estimate: np.ndarray  # DOB: d^ [rad]; CDOB: G_n d^ [m]; PD: 0
    delay_estimate_s: np.ndarray  # the controller's estimate of the round-trip delay [s] (pd+pdob; else 0)
    curvature_1pm: np.ndarray
    wind_force_n: np.ndarray
    states: np.ndarray  # shape (n_states, steps)
    stable: bool
    unstable_at_s: float | None
    wall_s: float
    steps_planned: int = 0
    final_state: tuple = ()
    extra: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Samples actually simulated."""
        return int(self.time_s.size)


def run_closed_loop(
    plant: LinearPlant,
    controller,
    curvature_1pm,
    wind_force_n,
    dt: float,
    reference_m=None,
    actuator_delay: DelayLine | None = None,
    sensor_delay: DelayLine | None = None,
    divergence_limit_m: float = 10.0,
    initial_state=None,
    arc_length_m=None,
) -> LoopTrace:
    """Run the loop for ``len(curvature_1pm)`` samples.

    At sample k: measure y_k (through the sensor delay), ``u_k = controller.step``,
    pass u_k through the actuator delay, integrate the plant over one sample with
    the curvature and wind held, record.  The run stops early, as *unstable*, when
    |y| exceeds ``divergence_limit_m`` or stops being finite.

    The controller and the delay lines are used as they are (not reset), so a
    run can continue where a warm-up run left them.  The measurement that goes
    through the sensor delay is the pair (lateral deviation, arc length): a
    controller that previews the road knows where the car was, not where it is.

    Returns
    -------
    LoopTrace
    """
    steps = len(curvature_1pm)
    curvature = [float(v) for v in curvature_1pm]
    wind = [float(v) for v in wind_force_n]
    if len(wind) != steps:
        raise ValueError("run: curvature and wind sequences differ in length")
    reference = [0.0] * steps if reference_m is None else [float(v) for v in reference_m]
    arc = [0.0] * steps if arc_length_m is None else [float(v) for v in arc_length_m]
    rows = plant.rows
    n = plant.n_states
    out = plant.output_index
    x = list(plant.initial_state if initial_state is None else initial_state)
    actuator = DelayLine(0) if actuator_delay is None else actuator_delay
    sensor = DelayLine(0) if sensor_delay is None else sensor_delay

    y_log = [0.0] * steps
    u_log = [0.0] * steps
    cmd_log = [0.0] * steps
    est_log = [0.0] * steps
    delay_log = [0.0] * steps
    x_log = [[0.0] * steps for _ in range(n)]
    limit = float(divergence_limit_m)
    unstable_at = None
    ctrl_step = controller.step
    act_step = actuator.step
    sen_step = sensor.step
    isfinite = math.isfinite
    k = 0
    t0 = time.perf_counter()
    interrupted = False
    try:
        for k in range(steps):
            y = x[out]
            if not (abs(y) <= limit and isfinite(y)):
                unstable_at = k * dt
                break
            y_measured, s_measured = sen_step((y, arc[k]))
            command = ctrl_step(y_measured, reference[k], s_measured)
            steering = act_step(command)
            y_log[k] = y
            cmd_log[k] = command
            u_log[k] = steering
            est_log[k] = controller.estimate
            delay_log[k] = controller.delay_estimate_s
            for i in range(n):
                x_log[i][k] = x[i]
            xw = x + [steering, curvature[k], wind[k]]
            x = [sum([c * v for c, v in zip(row, xw)]) for row in rows]
        else:
            k = steps
    except KeyboardInterrupt:  # Ctrl-C: keep what was simulated
        interrupted = True
    wall = time.perf_counter() - t0
    done = k
    return LoopTrace(
        time_s=np.arange(done) * dt,
        lateral_deviation_m=np.asarray(y_log[:done]),
        steering_rad=np.asarray(u_log[:done]),
        command_rad=np.asarray(cmd_log[:done]),
        observer_estimate=np.asarray(est_log[:done]),
        delay_estimate_s=np.asarray(delay_log[:done]),
        curvature_1pm=np.asarray(curvature[:done]),
        wind_force_n=np.asarray(wind[:done]),
        states=np.asarray([row[:done] for row in x_log]).reshape(n, done),
        stable=unstable_at is None,
        unstable_at_s=unstable_at,
        wall_s=wall,
        steps_planned=steps,
        final_state=tuple(x),
        extra={"event": "interrupted" if interrupted else None},
    )
