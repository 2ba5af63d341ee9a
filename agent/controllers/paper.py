"""The paper's controllers: digital PD, disturbance observer (DOB) and communication disturbance observer (CDOB).

Each is a controller of the contract (:mod:`dobdrive.agent.controllers.contract`):
``__init__(context, **options)``, ``reset()``, ``step(m) -> steering [rad]``.
All discrete realisations are computed once at construction
(:mod:`dobdrive.agent.discretize`); ``step`` runs on floats.

Sign convention: the loop is ``u = C(z) (r - y)``; ``G_n`` has positive DC sign.

Options shared by the three (the scenario's ``kp``, ``kd``, ``pd_form``, and for the
observers ``nominal_model`` and ``discretization``):

``kp`` [rad/m], ``kd`` [rad/m (backward) or rad s/m (backward-ts)], ``pd_form``
    C(z) = kp + kd (1 - z^-1) (``backward``, the default: the paper's gains give
    PM 24 deg) or kp + kd (1 - z^-1) / Ts (``backward-ts``).
``nominal_model``
    The observers' G_n: ``published`` (eq. 21 as printed, discretised: eq. 23 for
    ZOH), ``params`` (derived from ``context.vehicle`` at its nominal speed and
    mass), ``scheduled`` (derived at the measured speed, per 2% speed cell), and
    for the DOB only ``with-actuator``: the ``params`` car behind a nominal
    steering actuator (lag and dead time), with its own Q (:class:`PDDOB`).
``discretization``
    How the observer's nominal model and Q filter are discretised: ``zoh`` (the
    paper's), ``tustin``, ``backward`` or ``al-alaoui``; the observer filters
    (Q, Q/G_n; Q_c, G_n Q_c) are formed from them, as the paper does with ZOH.
    A filter with direct feed-through closes an algebraic loop, solved exactly.

The nominal models and the filters built from them are :mod:`dobdrive.agent.controllers.observer_models`'s
(importable from here as before).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dobdrive.agent.choices import NOMINAL_MODELS, PD_FORMS
from dobdrive.agent.controllers.observer_models import (
    WITH_ACTUATOR_Q_TIME_CONSTANT_S,
    binomial_q_z,
    cached_product,
    cached_ratio,
    delayed_dob_filters,
    nominal_model_z,
    with_actuator_nominal,
    with_actuator_setup,
)
from dobdrive.agent.discretize import DISCRETIZATIONS, Q_CDOB_DEN_S, Q_DOB_DEN_S, DiscreteTF, q_cdob_z, q_dob_z
from dobdrive.agent.errors import InputError
from dobdrive.agent.filters import DigitalFilter, df2t_state_space
from dobdrive.agent.plants import SpeedCells
from dobdrive.agent.validation import number

__all__ = ["PD_FORMS", "NOMINAL_MODELS", "PAPER_KP", "PAPER_KD", "PDGains", "PD", "PDDOB", "PDCDOB",
           "FilterSchedule", "nominal_model_z", "WITH_ACTUATOR_Q_TIME_CONSTANT_S", "with_actuator_nominal",
           "binomial_q_z", "delayed_dob_filters"]

CDOB_NOMINAL_MODELS = tuple(m for m in NOMINAL_MODELS if m != "with-actuator")
PAPER_KP = 0.2
PAPER_KD = 0.07
SCHEDULE_RATIO = 0.02  # width of a speed cell of a scheduled nominal model
SCHEDULE_MIN_MPS = 5.0


@dataclass(frozen=True)
class PDGains:
    """Digital PD gains (paper Section V: (kd, kp) = (0.07, 0.2))."""

    kp: float = PAPER_KP  # proportional gain [rad/m]
    kd: float = PAPER_KD  # derivative gain [rad/m] (backward) or [rad s/m] (backward-ts)
    form: str = "backward"  # "backward": kp + kd (1 - z^-1); "backward-ts": kp + kd (1 - z^-1) / Ts

    def __post_init__(self) -> None:
        if self.form not in PD_FORMS:
            raise InputError(f"pd_form: unknown form {self.form!r} (allowed: {', '.join(PD_FORMS)})")
        for name in ("kp", "kd"):
            number(name, getattr(self, name), nan_ok=False)

    def derivative_gain(self, dt: float) -> float:
        """kd' of C(z) = kp + kd' (1 - z^-1)."""
        return self.kd / dt if self.form == "backward-ts" else self.kd

    def transfer_function(self, dt: float) -> DiscreteTF:
        """C(z) in descending powers of z: ((kp + kd') z - kd') / z."""
        kd_eff = self.derivative_gain(dt)
        return DiscreteTF.from_coefficients((self.kp + kd_eff, -kd_eff), (1.0, 0.0), dt)


class FilterSchedule:
    """One filter's coefficients per speed cell (gain scheduling), built when a cell is first visited."""

    def __init__(self, cells: SpeedCells, digital_filter: DigitalFilter) -> None:
        self.cells = cells
        self.filter = digital_filter
        self.cell = cells.index(cells.set_speed_mps)

    def apply(self, speed_mps: float) -> bool:
        """Switch to the cell of ``speed_mps``; True if the cell changed."""
        cell = self.cells.index(speed_mps)
        if cell == self.cell:
            return False
        self.filter.retune(self.cells.get(cell))
        self.cell = cell
        return True


def _check_choice(name: str, value, allowed) -> str:
    if value not in allowed:
        raise InputError(f"{name}: unknown value {value!r} (allowed: {', '.join(allowed)})")
    return value


class PD:
    """The paper's digital PD, C(z) = kp + kd (1 - z^-1) [/ Ts], acting on e = r - y (Section V)."""

    def __init__(self, context, kp: float = PAPER_KP, kd: float = PAPER_KD, pd_form: str = "backward") -> None:
        self.gains = PDGains(kp, kd, pd_form)
        self.dt = context.sample_time_s
        self._kp = float(kp)
        self._kd = float(self.gains.derivative_gain(self.dt))
        self._last_error = 0.0

    def transfer_function(self) -> DiscreteTF:
        """C(z)."""
        return self.gains.transfer_function(self.dt)

    def reset(self) -> None:
        """Forget the past error."""
        self._last_error = 0.0

    def control(self, error_m: float) -> float:
        """One PD step on the error e = r - y [m]; returns the command [rad]."""
        out = self._kp * error_m + self._kd * (error_m - self._last_error)
        self._last_error = error_m
        return out

    def step(self, m) -> float:
        """Steering command [rad]."""
        return self.control(m.lateral_reference_m - m.lateral_deviation_m)

    def step_deviation(self, lateral_deviation_m: float, lateral_reference_m: float = 0.0) -> float:
        """:meth:`step` on the two values it reads (y, r [m]), with no measurement object: the engine's hook."""
        error = lateral_reference_m - lateral_deviation_m
        out = self._kp * error + self._kd * (error - self._last_error)
        self._last_error = error
        return out

    def state_space(self):
        """(A, B, C, D) from y to u (r = 0) in this object's own state, the last error: for the batched sweep."""
        return (np.zeros((1, 1)), np.array([-1.0]), np.array([-self._kd]), -(self._kp + self._kd))


@lru_cache(maxsize=256)
def _filter_blocks(*tfs):
    """Block-diagonal A of several DigitalFilters' states and the slices of each block (read-only arrays,
    computed once per set of filters: a sweep realises thousands of controllers on the same ones)."""
    parts = [df2t_state_space(tf) for tf in tfs]
    sizes = [len(p[1]) for p in parts]
    n = sum(sizes)
    a = np.zeros((n, n))
    slices, start = [], 0
    for (a_rows, _, _, _), size in zip(parts, sizes):
        a[start:start + size, start:start + size] = np.asarray(a_rows, dtype=float).reshape(size, size)
        slices.append(slice(start, start + size))
        start += size
    inputs = [np.asarray(p[1], dtype=float) for p in parts]
    for array in (a, *inputs):
        array.setflags(write=False)
    return a, inputs, tuple(slices)


class _Observer:
    """Shared parts of the DOB and the CDOB: the PD, the nominal model and its speed schedule."""

    q_den_s: tuple = ()
    q_factory = None  # the cached discretised Q of the observer: q_dob_z or q_cdob_z
    nominal_models = NOMINAL_MODELS

    def __init__(self, context, kp, kd, pd_form, nominal_model, discretization, nominal, q_filter) -> None:
        self.pd = PD(context, kp, kd, pd_form)
        self.context = context
        self.nominal_model = _check_choice("nominal_model", nominal_model, type(self).nominal_models)
        self.discretization = _check_choice("discretization", discretization, DISCRETIZATIONS)
        dt = context.sample_time_s
        self.q_filter = q_filter if q_filter is not None else type(self).q_factory(dt, discretization)
        self._set_speed = context.nominal_speed_mps
        self.nominal = nominal if nominal is not None else self._nominal(self._set_speed)
        self.estimate = 0.0
        self._schedules: tuple = ()

    def _nominal(self, speed_mps: float) -> DiscreteTF:
        if self.nominal_model == "with-actuator":
            return with_actuator_nominal(self.context, self.nominal_actuator)[0]
        return nominal_model_z(self.context, self.nominal_model, self.discretization, speed_mps)

    def _schedule(self, digital_filter: DigitalFilter, combine) -> None:
        """With ``nominal_model = scheduled``: ``digital_filter`` follows the speed, ``combine(G_n) -> TF``."""
        if self.nominal_model != "scheduled":
            return
        cells = SpeedCells(lambda v: combine(self._nominal(v)), self._set_speed, SCHEDULE_RATIO, SCHEDULE_MIN_MPS)
        self._schedules = (FilterSchedule(cells, digital_filter),)

    def schedule_speed(self, speed_mps: float) -> None:
        """Hook: a scheduled nominal model switches to the speed cell of ``speed_mps``."""
        for schedule in self._schedules:
            schedule.apply(speed_mps)


class PDDOB(_Observer):
    """PD with disturbance observer, paper eq. (11) / Figure 4.

    ``u = u1 - (Q / G_n) y + Q u`` with ``u1 = C (r - y)``.  ``estimate`` is the
    equivalent input disturbance ``d^ = (Q / G_n) y - Q u`` [rad].  Q is eq. (22),
    ZOH-discretised by default (eq. 24 corrected).

    ``nominal`` and ``q_filter`` (Python API only) replace G_n(z) and Q(z).

    ``nominal_model = "with-actuator"``: the DOB for the car behind a steering
    actuator, whose nominal plant is ``G_nA(z) z^-N`` with
    ``G_nA = ZOH{G_n(s) / (tau_n s + 1)}`` (G_n of eq. 5 from the parameter set
    at its nominal point, the lag discretised with the car as the plant does)
    and ``N`` the nominal dead time in samples.  Its inverse is not causal (the
    delay) and not stable: ZOH of a plant of continuous relative degree 3 has a
    sampling zero near z = -3.7.  So it uses the standard structure for a
    delayed plant, with only the stably invertible part inverted::

        G_nA = G_m G_u   (G_u: the zeros with |z| >= 1, unit DC gain, FIR; G_m: the rest)
        d^ = Q [G_m^-1 y - G_u z^-N u] = (Q / G_m) y - (Q G_u z^-N) u,   u = u1 - d^

    For the nominal plant with an input disturbance d, ``y = G_m G_u z^-N (u + d)``
    gives ``d^ = Q G_u z^-N d``: the estimate is the disturbance, delayed and
    filtered, never an inverse of the delay.  Both filters are causal: Q / G_m
    is proper when Q's relative degree is at least G_m's (both ZOH: 1), and
    ``Q G_u z^-N`` is strictly proper, so ``u`` has no algebraic loop.  With the
    nominal plant the loop is the PD's on G_nA z^-N (the DOB only adds
    ``1 - Q G_u z^-N`` to the disturbance's path), so a PD designed for the car
    with the actuator (``dobdrive design --actuator``) keeps its margins.

    Q is ``1 / (tau_q s + 1)^r``, ZOH, with r the relative degree of
    G_n(s) / (tau_n s + 1) (3; 2 without a lag, where tau_q = 0.5 s is eq. 22).

    Options of ``with-actuator`` (ignored by no other model: giving them with
    another one is an error):

    nominal_time_constant_s : float
        The nominal lag tau_n [s] (default 0.27, autoware-sample).
    nominal_dead_time_s : float
        The nominal dead time [s], whole samples (default 0.24, autoware-sample);
        the DOB's own; a CAN delay in front of the actuator is not in it.
    q_time_constant_s : float
        tau_q [s] (default :data:`WITH_ACTUATOR_Q_TIME_CONSTANT_S`, 0.5).
    """

    q_den_s = Q_DOB_DEN_S
    q_factory = staticmethod(q_dob_z)

    def __init__(self, context, kp: float = PAPER_KP, kd: float = PAPER_KD, pd_form: str = "backward",
                 nominal_model: str = "published", discretization: str = "zoh",
                 nominal_time_constant_s: float | None = None, nominal_dead_time_s: float | None = None,
                 q_time_constant_s: float | None = None, *,
                 nominal: DiscreteTF | None = None, q_filter: DiscreteTF | None = None) -> None:
        options = {"nominal_time_constant_s": nominal_time_constant_s, "nominal_dead_time_s": nominal_dead_time_s,
                   "q_time_constant_s": q_time_constant_s}
        self.nominal_actuator = None
        steps = 0
        if nominal_model == "with-actuator":
            self.nominal_actuator, steps, q_filter = with_actuator_setup(context, discretization, q_filter, **options)
        else:
            for key, value in options.items():
                if value is not None:
                    raise InputError(f"{key}: only with nominal_model = with-actuator (got nominal_model "
                                     f"{nominal_model!r})")
        super().__init__(context, kp, kd, pd_form, nominal_model, discretization, nominal, q_filter)
        self.nominal_dead_time_steps = steps
        if self.nominal_actuator is not None:
            q_over_gm, q_u = delayed_dob_filters(self.q_filter, self.nominal, steps)
            self._q_over_gn = DigitalFilter(q_over_gm)
            self._q_u = DigitalFilter(q_u)
        else:
            self._q_over_gn = DigitalFilter(cached_ratio(self.q_filter, self.nominal))
            self._q_u = DigitalFilter(self.q_filter)
        self._q0 = self._q_u.tf.num[0]  # direct feed-through of Q (0 for ZOH): an algebraic loop in Q u
        if abs(1.0 - self._q0) < 1e-12:
            raise InputError("discretization: Q(z) has unit feed-through; the DOB loop u = u1 - d^ + Q u is singular")
        q_filter = self.q_filter
        self._schedule(self._q_over_gn, lambda gn: q_filter / gn)

    def reset(self) -> None:
        """Back to rest."""
        self.pd.reset()
        self._q_over_gn.reset()
        self._q_u.reset()
        self.estimate = 0.0

    def state_space(self):
        """(A, B, C, D) from y to u (r = 0) in the states [PD's last error, Q/G_n's, Q's]: for the batched sweep
        (None when the nominal model follows the speed).

        u = (u1 - (g0 y + s_g0) + s_q0) / (1 - q0) with u1 = -(kp + kd') y - kd' e_prev.
        """
        if self._schedules:
            return None  # a speed-scheduled nominal model is not time-invariant
        return _dob_realisation(self.pd._kp, self.pd._kd, self._q_over_gn.tf, self._q_u.tf)

    def step(self, m) -> float:
        """Steering command [rad]."""
        return self.step_deviation(m.lateral_deviation_m, m.lateral_reference_m)

    def step_deviation(self, lateral_deviation_m: float, lateral_reference_m: float = 0.0) -> float:
        """:meth:`step` on the two values it reads (y, r [m]), with no measurement object: the engine's hook."""
        y = lateral_deviation_m
        pd = self.pd
        error = lateral_reference_m - y
        u1 = pd._kp * error + pd._kd * (error - pd._last_error)  # PD.control, inline
        pd._last_error = error
        qy = self._q_over_gn.step(y)
        q_u = self._q_u
        pending = q_u._state[0] if q_u._n else 0.0  # q_u.output(), inline
        # u = u1 - qy + (q0 u + state) -> u (1 - q0) = u1 - qy + state
        u = (u1 - qy + pending) / (1.0 - self._q0) if self._q0 else u1 - qy + pending
        qu = q_u.step(u)
        self.estimate = qy - qu
        return u


@lru_cache(maxsize=256)
def _dob_realisation(kp: float, kd: float, q_over_gn: DiscreteTF, q_u: DiscreteTF) -> tuple:
    """:meth:`PDDOB.state_space` of these gains and filters, computed once (read-only arrays: a sweep realises
    thousands of DOBs on the same ones)."""
    filters, inputs, (g, q) = _filter_blocks(q_over_gn, q_u)
    n = 1 + filters.shape[0]
    scale = 1.0 / (1.0 - q_u.num[0])
    g0 = q_over_gn.num[0]
    c = np.zeros(n)
    c[0] = -kd * scale
    c[1 + g.start] = -scale
    c[1 + q.start] = scale
    d = (-(kp + kd) - g0) * scale
    a = np.zeros((n, n))
    a[1:, 1:] = filters
    b = np.zeros(n)
    b[0] = -1.0
    b[1 + g.start:1 + g.stop] = inputs[0]
    b_q = inputs[1]
    a[1 + q.start:1 + q.stop, :] += np.outer(b_q, c)
    b[1 + q.start:1 + q.stop] += b_q * d
    for array in (a, b, c):
        array.setflags(write=False)
    return a, b, c, d


class PDCDOB(_Observer):
    """PD with communication disturbance observer, paper eq. (15)-(18) / Figure 7.

    ``d^ = Q (u - G_n^-1 y)`` and the feedback signal is ``y_fb = y + G_n d^``,
    realised as ``y_fb = (1 - Q) y + Q G_n u``; ``u = C (r - y_fb)``.  ``u`` is the
    command *before* the delay line, as in Figure 7.  ``estimate`` is the
    correction ``G_n d^ = y_fb - y`` [m].  Q is eq. (25) (50 rad/s).
    """

    q_den_s = Q_CDOB_DEN_S
    q_factory = staticmethod(q_cdob_z)
    nominal_models = CDOB_NOMINAL_MODELS

    def __init__(self, context, kp: float = PAPER_KP, kd: float = PAPER_KD, pd_form: str = "backward",
                 nominal_model: str = "published", discretization: str = "zoh", *,
                 nominal: DiscreteTF | None = None, q_filter: DiscreteTF | None = None) -> None:
        super().__init__(context, kp, kd, pd_form, nominal_model, discretization, nominal, q_filter)
        q_gn = cached_product(self.q_filter, self.nominal)
        self._q_y = DigitalFilter(self.q_filter)
        self._q_gn_u = DigitalFilter(q_gn)
        self._g0 = q_gn.num[0]  # feed-through of Q G_n (0 for ZOH)
        self._c0 = self.pd._kp + self.pd._kd
        if abs(1.0 + self._c0 * self._g0) < 1e-12:
            raise InputError("discretization: 1 + C(inf) Q G_n(inf) = 0; the CDOB loop is singular")
        q_filter = self.q_filter
        self._schedule(self._q_gn_u, lambda gn: q_filter * gn)

    def reset(self) -> None:
        """Back to rest."""
        self.pd.reset()
        self._q_y.reset()
        self._q_gn_u.reset()
        self.estimate = 0.0

    def state_space(self):
        """(A, B, C, D) from y to u (r = 0) in the states [PD's last error, Q's (on y), Q G_n's (on u)].

        error = (q0 - 1) y + s_y0 - s_m0 - g0 u, u = (c0 (error + g0 u) - kd' e_prev) / (1 + c0 g0).
        """
        if self._schedules:
            return None  # a speed-scheduled nominal model is not time-invariant
        kd, c0, g0 = self.pd._kd, self._c0, self._g0
        filters, inputs, (qy, qm) = _filter_blocks(self._q_y.tf, self._q_gn_u.tf)
        n = 1 + filters.shape[0]
        q0 = self._q_y.tf.num[0]
        known = np.zeros(n)  # the error before the algebraic part: (q0 - 1) y + s_y0 - s_m0
        known[1 + qy.start] = 1.0
        known[1 + qm.start] = -1.0
        scale = 1.0 / (1.0 + c0 * g0)
        c = c0 * known * scale
        c[0] += -kd * scale
        d = c0 * (q0 - 1.0) * scale
        a = np.zeros((n, n))
        a[1:, 1:] = filters
        b = np.zeros(n)
        # e_prev+ = known - g0 u
        a[0, :] = known - g0 * c
        b[0] = (q0 - 1.0) - g0 * d
        b[1 + qy.start:1 + qy.stop] = inputs[0]
        b_m = inputs[1]
        a[1 + qm.start:1 + qm.stop, :] += np.outer(b_m, c)
        b[1 + qm.start:1 + qm.stop] += b_m * d
        return a, b, c, d

    def step(self, m) -> float:
        """Steering command [rad] for the measured (delayed) deviation."""
        return self.step_deviation(m.lateral_deviation_m, m.lateral_reference_m)

    def step_deviation(self, lateral_deviation_m: float, lateral_reference_m: float = 0.0) -> float:
        """:meth:`step` on the two values it reads (y, r [m]), with no measurement object: the engine's hook."""
        y = lateral_deviation_m
        # y_fb = y - Q y + Q G_n u, with Q G_n u = g0 u + state
        partial = self._q_gn_u.output() - self._q_y.step(y)
        error_known = lateral_reference_m - y - partial
        if self._g0:
            pd = self.pd
            u = (self._c0 * error_known - pd._kd * pd._last_error) / (1.0 + self._c0 * self._g0)
            correction = partial + self._g0 * u
            pd._last_error = error_known - self._g0 * u
        else:
            correction = partial
            u = self.pd.control(error_known)
        self._q_gn_u.step(u)
        self.estimate = correction
        return u
