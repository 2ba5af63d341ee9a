"""``lqr+actuator``'s identification (:mod:`dobdrive.agent.controllers.actuated`, its module docstring): the bank of
hypotheses advanced and scored on every measurement, and the choices of delay, lag, mass and rear stiffness.
"""

from __future__ import annotations

import math

import numpy as np

from dobdrive.agent.controllers.actuated_models import MASS_QUANTUM

__all__ = ["BankIdentification", "EVIDENCE", "TIE", "NEAR_STEPS", "WINDOW_STEPS", "NOISE_FLOOR"]

EVIDENCE = 8.0  # least cost difference (chi-square units: squared innovations over the noise variance) that moves
#                 an estimate: a likelihood ratio of e^4
TIE = 1e-9  # relative: costs this close are the same hypothesis ("no command has arrived yet")
NEAR_STEPS = 10  # a delay estimate that moves by more is a far move (needs ``far_evidence``)
WINDOW_STEPS = 12  # every lag hypothesis is run with the delays within this many samples of the current one
NOISE_FLOOR = (3e-5, 1e-3)  # the least noise of (dpsi [rad], y [m]) the hypotheses are scored against


class BankIdentification:
    """The identification of :class:`dobdrive.agent.controllers.actuated.ActuatorLQR`, a part of it (a mixin): the
    bank's rows of hypotheses (``_bank``, their scores ``_cost`` and delays ``_lags``), advanced from one sample to
    the next and scored, and the estimates chosen from the scores (``_delay_index``, ``_tau_index``,
    ``_mass_index``, ``_rear_index``, the refined ``_mass_step``).

    The state is the controller's (set up by its ``__init__`` and ``_fill``); so are the models it runs
    (``_grid()``, ``_control()``) and the command history ``_u``.
    """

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
