"""Digital PD, disturbance observer (DOB) and communication disturbance observer (CDOB).

Each controller is a small object with ``reset()`` and ``step()``.  ``step`` takes
the measured lateral deviation [m] (and the reference, 0 for path following) and
returns the steering command delta_f [rad].  All discrete realisations are
computed once at construction (:mod:`agent.discretize`); ``step`` runs on floats.

Sign convention: the loop is ``u = C(z) (r - y)``; ``G_n`` has positive DC sign.
"""

from __future__ import annotations

from dataclasses import dataclass

from agent.discretize import DiscreteTF
from agent.filters import DigitalFilter

PD_FORMS = ("backward", "backward-ts")
PAPER_KP = 0.2
PAPER_KD = 0.07


@dataclass(frozen=True)
class PDGains:
    """Digital PD gains (paper Section V: (kd, kp) = (0.07, 0.2))."""

    kp: float = PAPER_KP  # proportional gain [rad/m]
    kd: float = PAPER_KD  # derivative gain [rad/m] (backward) or [rad s/m] (backward-ts)
    form: str = "backward"  # "backward": kp + kd (1 - z^-1); "backward-ts": kp + kd (1 - z^-1) / Ts

    def __post_init__(self) -> None:
        if self.form not in PD_FORMS:
            raise ValueError(f"pd_form: unknown form {self.form!r} (allowed: {', '.join(PD_FORMS)})")

    def transfer_function(self, dt: float) -> DiscreteTF:
        """C(z) in descending powers of z: ((kp + kd') z - kd') / z."""
        kd_eff = self.kd / dt if self.form == "backward-ts" else self.kd
        return DiscreteTF.from_coefficients((self.kp + kd_eff, -kd_eff), (1.0, 0.0), dt)


class FilterSchedule:
    """Precomputed coefficient sets of one filter, one per speed cell (gain scheduling without expm in the loop)."""

    def __init__(self, grid, digital_filter: DigitalFilter, transfer_functions) -> None:
        self.grid = grid
        self.filter = digital_filter
        self.transfer_functions = list(transfer_functions)
        self.cell = -1

    def apply(self, speed_mps: float) -> bool:
        """Switch to the speed cell of ``speed_mps``; True if the cell changed."""
        cell = self.grid.index(speed_mps)
        if cell == self.cell:
            return False
        self.filter.retune(self.transfer_functions[cell])
        self.cell = cell
        return True


class Controller:
    """What the loop needs of a controller: ``reset``, ``step`` and the warm-start hooks."""

    name = "controller"
    _schedules: tuple = ()
    estimate = 0.0  # the observer's estimate (0 without an observer)
    delay_estimate_s = 0.0  # the controller's estimate of the round-trip delay [s] (0: it does not estimate)

    def reset(self) -> None:  # pragma: no cover - overridden
        """Back to rest."""
        raise NotImplementedError

    def warm_start(self, steering_rad: float, curvature_1pm: float, start_m: float = 0.0) -> None:
        """Prepare a steady-state start (arc of ``curvature_1pm`` ending at ``start_m``);
        a warm-up run then settles the states."""
        self.reset()

    def end_warm_start(self) -> None:
        """Undo what :meth:`warm_start` changed for the warm-up (nothing by default)."""

    def schedule_speed(self, speed_mps: float) -> None:
        """Adapt to the measured speed: apply the filter schedules (none for a fixed design)."""
        for schedule in self._schedules:
            schedule.apply(speed_mps)

    def step(self, lateral_deviation_m: float, reference_m: float = 0.0, arc_length_m: float = 0.0) -> float:
        """Steering command [rad]."""
        raise NotImplementedError


class PDController(Controller):
    """Digital PD, C(z) = kp + kd (1 - z^-1) [/ Ts] acting on e = r - y."""

    name = "pd"

    def __init__(self, gains: PDGains, dt: float) -> None:
        self.gains = gains
        self.dt = dt
        self._kp = float(gains.kp)
        self._kd = float(gains.kd / dt if gains.form == "backward-ts" else gains.kd)
        self._last_error = 0.0
        self.estimate = 0.0  # no observer: always 0

    def transfer_function(self) -> DiscreteTF:
        """C(z)."""
        return self.gains.transfer_function(self.dt)

    def reset(self, error_m: float = 0.0) -> None:
        """Forget the past error (or set it, for a steady-state start)."""
        self._last_error = float(error_m)

    def control(self, error_m: float) -> float:
        """One PD step on the error e = r - y [m]; returns the command [rad]."""
        out = self._kp * error_m + self._kd * (error_m - self._last_error)
        self._last_error = error_m
        return out

    def step(self, lateral_deviation_m: float, reference_m: float = 0.0, arc_length_m: float = 0.0) -> float:
        """Steering command [rad] for the measured deviation [m] (arc length unused)."""
        return self.control(reference_m - lateral_deviation_m)


class DOBController(Controller):
    """PD with disturbance observer, paper eq. (11) / Figure 4.

    ``u = u1 - (Q / G_n) y + Q u`` with ``u1 = C (r - y)``.  ``estimate`` is the
    equivalent input disturbance ``d^ = (Q / G_n) y - Q u`` [rad].
    """

    name = "pd+dob"

    def __init__(self, pd: PDController, nominal: DiscreteTF, q_filter: DiscreteTF) -> None:
        if not q_filter.strictly_proper:
            raise ValueError("dob: Q(z) must be strictly proper (no algebraic loop in Q u)")
        self.pd = pd
        self.nominal = nominal
        self.q_filter = q_filter
        self._q_over_gn = DigitalFilter(q_filter / nominal)
        self._q_u = DigitalFilter(q_filter)
        self.estimate = 0.0

    def set_schedule(self, grid, nominals) -> None:
        """Schedule the nominal model on speed: ``nominals[i]`` is G_n(z) at ``grid.speeds[i]`` (precomputed)."""
        self._schedules = (FilterSchedule(grid, self._q_over_gn, [self.q_filter / gn for gn in nominals]),)

    def reset(self) -> None:
        """Back to rest."""
        self.pd.reset()
        self._q_over_gn.reset()
        self._q_u.reset()
        self.estimate = 0.0

    def step(self, lateral_deviation_m: float, reference_m: float = 0.0, arc_length_m: float = 0.0) -> float:
        """Steering command [rad] for the measured deviation [m] (arc length unused)."""
        u1 = self.pd.control(reference_m - lateral_deviation_m)
        qy = self._q_over_gn.step(lateral_deviation_m)
        qu = self._q_u.output()
        estimate = qy - qu
        u = u1 - estimate
        self._q_u.step(u)
        self.estimate = estimate
        return u


class CDOBController(Controller):
    """PD with communication disturbance observer, paper eq. (15)-(18) / Figure 7.

    ``d^ = Q (u - G_n^-1 y)`` and the feedback signal is ``y_fb = y + G_n d^``,
    realised as ``y_fb = (1 - Q) y + Q G_n u``; ``u = C (r - y_fb)``.  ``u`` is the
    command *before* the delay line, as in Figure 7.  ``estimate`` is the
    correction ``G_n d^ = y_fb - y`` [m].
    """

    name = "pd+cdob"

    def __init__(self, pd: PDController, nominal: DiscreteTF, q_filter: DiscreteTF) -> None:
        self.pd = pd
        self.nominal = nominal
        self.q_filter = q_filter
        q_gn = q_filter * nominal
        if not q_gn.strictly_proper:
            raise ValueError("cdob: Q(z) G_n(z) must be strictly proper")
        self._q_y = DigitalFilter(q_filter)
        self._q_gn_u = DigitalFilter(q_gn)
        self.estimate = 0.0

    def set_schedule(self, grid, nominals) -> None:
        """Schedule the nominal model on speed: ``nominals[i]`` is G_n(z) at ``grid.speeds[i]`` (precomputed)."""
        self._schedules = (FilterSchedule(grid, self._q_gn_u, [self.q_filter * gn for gn in nominals]),)

    def reset(self) -> None:
        """Back to rest."""
        self.pd.reset()
        self._q_y.reset()
        self._q_gn_u.reset()
        self.estimate = 0.0

    def step(self, lateral_deviation_m: float, reference_m: float = 0.0, arc_length_m: float = 0.0) -> float:
        """Steering command [rad] for the measured (delayed) deviation [m] (arc length unused)."""
        correction = self._q_gn_u.output() - self._q_y.step(lateral_deviation_m)
        u = self.pd.control(reference_m - lateral_deviation_m - correction)
        self._q_gn_u.step(u)
        self.estimate = correction
        return u
