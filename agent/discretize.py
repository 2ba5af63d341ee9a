"""Discretisation (paper Section VI), computed once per case, never in the step loop.

- :func:`zoh_state_space`: exact ZOH of ``x' = A x + B w`` (the augmented matrix exponential).
- :func:`zoh_tf`: ZOH of a continuous transfer function, with the denominator taken
  from the exact pole map ``z = exp(p Ts)`` (integrators land exactly on z = 1)
  and the numerator from the first Markov parameters of the exact ZOH system.
- :func:`discretize_tf`: ZOH, or one of the substitutions ``s = k (z - 1) / (z - a)``
  (Tustin, backward difference, Al-Alaoui) for the observers' filters.
- :func:`zoh_with_actuator`: the plant a controller sees through the steering
  actuator's linear part, ``ZOH{G(s) / (tau s + 1)} z^-N`` (lag and car discretised
  together, the dead time as a pure delay); :func:`minimum_phase_split` factors
  out its zeros on or outside the unit circle (the DOB inverts only the rest).

python-control is not imported here: it is the independent reference the tests
compare against (``control.c2d``), and leaving it out keeps a run's start-up
short.  No scipy: the matrix exponential is :func:`dobdrive.agent.matrix_exponential.expm` (numpy only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dobdrive.agent.choices import DISCRETIZATIONS
from dobdrive.agent.errors import InputError
from dobdrive.agent.limits import SAMPLE_TIME_RANGE_S  # re-exported: the documented range of every sample time [s]
from dobdrive.agent.matrix_exponential import expm, expm_many
from dobdrive.agent.model import PUBLISHED_GN_DEN_S, PUBLISHED_GN_NUM_S, steering_to_deviation_tf

__all__ = [
    "expm",
    "expm_many",
    "zoh_state_space_many",
    "PAPER_SAMPLE_TIME_S",
    "SAMPLE_TIME_RANGE_S",
    "DISCRETIZATIONS",
    "Q_DOB_DEN_S",
    "Q_CDOB_DEN_S",
    "DiscreteTF",
    "check_sample_time",
    "zoh_state_space",
    "zoh_tf",
    "discretize_tf",
    "published_gn_z",
    "q_dob_z",
    "q_cdob_z",
    "derived_gn_s",
    "derived_gn_z",
    "zoh_with_actuator",
    "derived_ga_z",
    "minimum_phase_split",
]

PAPER_SAMPLE_TIME_S = 0.01

# Continuous Q filters, paper eq. (22) and (25).
Q_DOB_DEN_S = (0.25, 1.0, 1.0)
Q_CDOB_DEN_S = (0.0004, 0.04, 1.0)


def check_sample_time(dt, field: str = "sample_time_s") -> float:
    """``dt`` if it is a number in :data:`SAMPLE_TIME_RANGE_S`, else :class:`InputError` naming ``field``."""
    low, high = SAMPLE_TIME_RANGE_S
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and low <= dt <= high):
        raise InputError(f"{field}: must be in [{low:g}, {high:g}] s (got {dt!r})")
    return float(dt)


@dataclass(frozen=True)
class DiscreteTF:
    """A SISO discrete transfer function in descending powers of z.

    ``den`` is monic; ``num`` is padded on the left to the length of ``den``
    (so ``num[0]`` is the direct feed-through term).
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    dt: float  # sample time [s]

    @staticmethod
    def from_coefficients(num, den, dt: float) -> "DiscreteTF":
        """Normalise (num, den) to a monic, equal-length proper transfer function."""
        num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if den.size == 0:
            raise InputError("transfer function: denominator is zero")
        if num.size == 0:
            num = np.zeros(1)
        if num.size > den.size:
            raise InputError("transfer function: improper (numerator degree exceeds denominator)")
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise InputError("transfer function: coefficients must be finite")
        lead = den[0]
        num = np.concatenate([np.zeros(den.size - num.size), num]) / lead
        den = den / lead
        return DiscreteTF(tuple(float(c) for c in num), tuple(float(c) for c in den), float(dt))

    @property
    def order(self) -> int:
        """Number of poles."""
        return len(self.den) - 1

    @property
    def strictly_proper(self) -> bool:
        """True if there is no direct feed-through."""
        return self.num[0] == 0.0

    def poles(self) -> np.ndarray:
        """Roots of the denominator."""
        return np.roots(self.den) if self.order else np.zeros(0)

    def is_stable(self) -> bool:
        """All poles strictly inside the unit circle."""
        poles = self.poles()
        return bool(poles.size == 0 or np.max(np.abs(poles)) < 1.0)

    def trimmed_num(self) -> list[float]:
        """Numerator without leading zeros (the printed form)."""
        num = list(self.num)
        while len(num) > 1 and num[0] == 0.0:
            num.pop(0)
        return num

    def to_control(self):
        """The python-control ``TransferFunction`` (for analysis and tests, never in the loop)."""
        import control

        return control.tf(list(self.num), list(self.den), self.dt)

    def freqresp(self, omega_rps: np.ndarray) -> np.ndarray:
        """Complex frequency response at ``z = exp(j omega dt)``."""
        zz = np.exp(1j * np.asarray(omega_rps, dtype=float) * self.dt)
        return np.polyval(self.num, zz) / np.polyval(self.den, zz)

    def dc_gain(self) -> float:
        """Value at z = 1 (inf for a pole at 1)."""
        den1 = float(np.polyval(self.den, 1.0))
        num1 = float(np.polyval(self.num, 1.0))
        return np.inf if den1 == 0.0 else num1 / den1

    def __mul__(self, other: "DiscreteTF") -> "DiscreteTF":
        return DiscreteTF.from_coefficients(
            np.polymul(self.num, other.num), np.polymul(self.den, other.den), self.dt
        )

    def __truediv__(self, other: "DiscreteTF") -> "DiscreteTF":
        """self / other (the result must be proper, e.g. Q / G_n), with the factors both share cancelled.

        Tustin, backward difference and Al-Alaoui map s = infinity to z = -1, 0
        and -1/7: a filter of relative degree r gets r zeros there, so Q and G_n
        of the same relative degree share them.  In Q / G_n they would become
        poles cancelled by zeros only in exact arithmetic; with Tustin those
        poles sit on the unit circle as a double pole (one Jordan block), and the
        observer would be unstable.  They are removed (:func:`cancel_common_roots`).
        """
        return cancel_common_roots(np.polymul(self.num, other.den), np.polymul(self.den, other.num), self.dt)

    def quotient_uncancelled(self, other: "DiscreteTF") -> "DiscreteTF":
        """self / other as the plain product num1 den2 / (den1 num2): what a realisation without cancellation
        carries (the discretisation study reports its poles)."""
        return DiscreteTF.from_coefficients(
            np.polymul(self.num, other.den), np.polymul(self.den, other.num), self.dt
        )

    def as_dict(self) -> dict[str, list[float]]:
        """JSON form: ``{"num": [...], "den": [...]}``, descending powers, den monic."""
        return {"num": self.trimmed_num(), "den": list(self.den)}


CANCEL_TOLERANCE = 1e-6  # relative distance of a pole and a zero that cancel (a double root is found to ~sqrt(eps))


def cancel_common_roots(num, den, dt: float) -> DiscreteTF:
    """num / den with the factors both share divided out.

    A pole within ``CANCEL_TOLERANCE`` (relative) of a zero is a common root;
    the common factor (the product of z - r over them, r the mean of each
    pair) is divided out of both polynomials by polynomial division, so every
    other root stays where the coefficients put it (an exact double zero at
    z = 1, say, is not moved by a round trip through computed roots).  When
    nothing is shared the coefficients are kept as given.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if num.size < 2 or den.size < 2:
        return DiscreteTF.from_coefficients(num, den, dt)
    zeros = list(np.roots(num))
    common = []
    for pole in np.roots(den):
        distances = [abs(pole - zero) for zero in zeros]
        nearest = int(np.argmin(distances)) if distances else -1
        if nearest >= 0 and distances[nearest] <= CANCEL_TOLERANCE * max(1.0, abs(pole)):
            common.append(0.5 * (pole + zeros.pop(nearest)))
    if not common:
        return DiscreteTF.from_coefficients(num, den, dt)
    factor = np.real(np.poly(common))
    return DiscreteTF.from_coefficients(np.polydiv(num, factor)[0], np.polydiv(den, factor)[0], dt)


def zoh_state_space(a_matrix: np.ndarray, b_matrix: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of ``x' = A x + B w``: returns (Ad, Bd) with ``Ad = e^{A dt}``.

    Uses the augmented matrix exponential ``expm([[A, B], [0, 0]] dt)``
    (:func:`expm`, numpy only: a run imports no scipy).
    """
    n_states = a_matrix.shape[0]
    n_inputs = b_matrix.shape[1]
    augmented = np.zeros((n_states + n_inputs, n_states + n_inputs))
    augmented[:n_states, :n_states] = a_matrix
    augmented[:n_states, n_states:] = b_matrix
    phi = expm(augmented * dt)
    return phi[:n_states, :n_states].copy(), phi[:n_states, n_states:].copy()


def zoh_state_space_many(a_matrices: np.ndarray, b_matrices: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`zoh_state_space` of a stack of systems (shapes (count, n, n) and (count, n, m)): (Ad, Bd) stacks."""
    a_matrices = np.asarray(a_matrices, dtype=float)
    b_matrices = np.asarray(b_matrices, dtype=float)
    count, n_states = a_matrices.shape[:2]
    n_inputs = b_matrices.shape[2]
    augmented = np.zeros((count, n_states + n_inputs, n_states + n_inputs))
    augmented[:, :n_states, :n_states] = a_matrices
    augmented[:, :n_states, n_states:] = b_matrices
    phi = expm_many(augmented * dt)
    return phi[:, :n_states, :n_states].copy(), phi[:, :n_states, n_states:].copy()


def _monic(num_s, den_s) -> tuple[np.ndarray, np.ndarray]:
    num = np.trim_zeros(np.atleast_1d(np.asarray(num_s, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den_s, dtype=float)), "f")
    if den.size == 0:
        raise InputError("transfer function: denominator is zero")
    if num.size > den.size:
        raise InputError("transfer function: improper (numerator degree exceeds denominator)")
    num = np.concatenate([np.zeros(den.size - max(num.size, 1)), num if num.size else np.zeros(1)]) / den[0]
    return num, den / den[0]


def zoh_tf(num_s, den_s, dt: float) -> DiscreteTF:
    """ZOH discretisation of a continuous transfer function ``num_s / den_s`` (descending powers of s).

    The denominator comes from the exact pole map ``z = exp(p dt)`` (a double
    integrator lands on exactly z = 1, where a state-space round trip would put
    it at 1 +/- 1e-7); the numerator is the unique one that, over that
    denominator, reproduces the first n Markov parameters C Ad^(k-1) Bd of the
    exact ZOH system (controllable canonical realisation, augmented ``expm``).
    """
    num, den = _monic(num_s, den_s)
    n = den.size - 1
    direct = num[0]
    if n == 0:
        return DiscreteTF.from_coefficients([direct], [1.0], dt)
    strict = num[1:] - direct * den[1:]  # numerator of the strictly proper part, length n
    a_matrix = np.zeros((n, n))
    a_matrix[0, :] = -den[1:]
    a_matrix[1:, :-1] = np.eye(n - 1)
    b_col = np.zeros((n, 1))
    b_col[0, 0] = 1.0
    c_row = strict  # controllable canonical form: y = strict . x
    ad, bd = zoh_state_space(a_matrix, b_col, dt)
    markov = np.empty(n)
    x = bd[:, 0]
    for k in range(n):
        markov[k] = c_row @ x
        x = ad @ x
    poles = np.roots(den)
    den_z = np.real(np.poly(np.exp(poles * dt)))
    # N(z) = D(z) * sum_k h_k z^-k, truncated: b_j = sum_{i<j} a_i h_{j-i}
    num_z = np.zeros(n + 1)
    for j in range(1, n + 1):
        num_z[j] = sum(den_z[i] * markov[j - i - 1] for i in range(j))
    num_z = num_z + direct * den_z
    return DiscreteTF.from_coefficients(num_z, den_z, dt)


_SUBSTITUTIONS = {
    # method -> (k * dt, a) in s = k (z - 1) / (z - a)
    "tustin": (2.0, -1.0),
    "backward": (1.0, 0.0),
    "al-alaoui": (8.0 / 7.0, -1.0 / 7.0),
}


def discretize_tf(num_s, den_s, dt: float, method: str = "zoh") -> DiscreteTF:
    """Discretise ``num_s / den_s`` by ``method``: ``zoh`` (:func:`zoh_tf`), ``tustin``
    (s = 2/Ts (z-1)/(z+1)), ``backward`` (s = (z-1)/(Ts z)) or ``al-alaoui``
    (s = 8/(7 Ts) (z-1)/(z+1/7)).

    The three substitutions are one mapping s = k (z - 1)/(z - a): with n the
    degree of the denominator, num and den are multiplied by (z - a)^n, so that
    ``c_i s^i`` becomes ``c_i k^i (z - 1)^i (z - a)^(n - i)``.
    """
    if method == "zoh":
        return zoh_tf(num_s, den_s, dt)
    if method not in _SUBSTITUTIONS:
        raise InputError(f"discretization: unknown method {method!r} (allowed: {', '.join(DISCRETIZATIONS)})")
    num, den = _monic(num_s, den_s)
    k_dt, a = _SUBSTITUTIONS[method]
    k = k_dt / dt
    n = den.size - 1

    def substitute(coeffs: np.ndarray) -> np.ndarray:
        out = np.zeros(n + 1)
        for power, c in enumerate(coeffs[::-1]):  # c multiplies s^power
            if c == 0.0:
                continue
            term = np.array([c * k**power])
            for _ in range(power):
                term = np.polymul(term, [1.0, -1.0])
            for _ in range(n - power):
                term = np.polymul(term, [1.0, -a])
            out = np.polyadd(out, term)
        return out

    return DiscreteTF.from_coefficients(substitute(num), substitute(den), dt)


@lru_cache(maxsize=16)
def published_gn_z(dt: float = PAPER_SAMPLE_TIME_S, method: str = "zoh") -> DiscreteTF:
    """The paper's nominal plant G_n(z): full-precision ZOH of the printed eq. (21).

    Its printed, rounded form is eq. (23); simulations use this one (docs/paper-notes.md s. 1).
    """
    return discretize_tf(PUBLISHED_GN_NUM_S, PUBLISHED_GN_DEN_S, dt, method)


@lru_cache(maxsize=16)
def q_dob_z(dt: float = PAPER_SAMPLE_TIME_S, method: str = "zoh") -> DiscreteTF:
    """Q_DOB(z): ZOH of eq. (22), 1 / (0.25 s^2 + s + 1).

    The paper's eq. (24) misprints the constant numerator term (0.0001974 for
    0.0001947); this is the computed, unit-DC-gain filter.
    """
    return discretize_tf((1.0,), Q_DOB_DEN_S, dt, method)


@lru_cache(maxsize=16)
def q_cdob_z(dt: float = PAPER_SAMPLE_TIME_S, method: str = "zoh") -> DiscreteTF:
    """Q_CDOB(z): ZOH of eq. (25), 1 / (0.0004 s^2 + 0.04 s + 1) (50 rad/s)."""
    return discretize_tf((1.0,), Q_CDOB_DEN_S, dt, method)


def derived_gn_s(params, speed_mps: float, virtual_mass_kg: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous G(s) = y / delta_f of eq. (5) derived from a parameter set."""
    return steering_to_deviation_tf(params, speed_mps, virtual_mass_kg)


def derived_gn_z(params, speed_mps: float, virtual_mass_kg: float, dt: float, method: str = "zoh") -> DiscreteTF:
    """G(z) = y / delta_f derived from a parameter set (eq. 5), discretised by ``method``."""
    num_s, den_s = derived_gn_s(params, speed_mps, virtual_mass_kg)
    return discretize_tf(num_s, den_s, dt, method)


def zoh_with_actuator(num_s, den_s, dt: float, time_constant_s: float = 0.0, dead_time_steps: int = 0) -> DiscreteTF:
    """G_A(z) = ZOH{G(s) / (tau s + 1)} z^-N: a plant behind the steering actuator's linear part.

    The lag is discretised *together* with the plant (the ZOH of the series
    system, the command held over each sample, as the simulator integrates the
    front-wheel angle as a state of the plant), not as a product of separately
    discretised factors; the dead time is a pure delay of ``dead_time_steps``
    whole samples (N poles at z = 0, no Pade approximation).

    Parameters
    ----------
    num_s, den_s : sequence of float
        G(s) in descending powers of s (e.g. :func:`derived_gn_s`).
    dt : float
        Sample time [s].
    time_constant_s : float
        The lag's time constant tau [s], >= 0 (0: no lag).
    dead_time_steps : int
        The dead time N [samples], >= 0 (see
        :meth:`dobdrive.agent.actuator.ActuatorParams.dead_time_steps`).

    Returns
    -------
    DiscreteTF
        Of order ``order(G) + (tau > 0) + N``.
    """
    if isinstance(time_constant_s, bool) or not (isinstance(time_constant_s, (int, float))
                                                  and math.isfinite(time_constant_s) and time_constant_s >= 0.0):
        raise InputError(f"actuator.time_constant_s: must be a number >= 0 s (got {time_constant_s!r})")
    if isinstance(dead_time_steps, bool) or not isinstance(dead_time_steps, (int, np.integer)) or dead_time_steps < 0:
        raise InputError(f"actuator.dead_time_s: must be a whole number >= 0 of samples (got {dead_time_steps!r})")
    den = np.polymul(np.asarray(den_s, dtype=float), [time_constant_s, 1.0]) if time_constant_s > 0.0 else den_s
    lagged = zoh_tf(num_s, den, dt)
    if not dead_time_steps:
        return lagged
    return DiscreteTF.from_coefficients(lagged.num, list(lagged.den) + [0.0] * int(dead_time_steps), dt)


def derived_ga_z(params, speed_mps: float, virtual_mass_kg: float, dt: float, actuator) -> DiscreteTF:
    """G_A(z) of eq. (5) derived from a parameter set behind ``actuator`` (:class:`dobdrive.agent.actuator.ActuatorParams`).

    Only the actuator's linear part enters (its lag and dead time); its angle
    and rate limits and its dead band are nonlinear and are not part of a
    transfer function.  :class:`InputError` if the dead time is not a whole
    number of samples.
    """
    num_s, den_s = derived_gn_s(params, speed_mps, virtual_mass_kg)
    return zoh_with_actuator(num_s, den_s, dt, actuator.time_constant_s, actuator.dead_time_steps(dt))


def minimum_phase_split(tf: DiscreteTF) -> tuple[DiscreteTF, DiscreteTF]:
    """``tf = G_m G_u``: G_u holds the zeros on or outside the unit circle, G_m the rest (and the poles).

    ``G_u(z) = prod (z - z_u) / (1 - z_u) / z^m`` over the m zeros with
    ``|z_u| >= 1``: an FIR filter of unit DC gain, proper, with m poles at
    z = 0; ``G_m = tf / G_u`` keeps tf's poles, its other zeros and tf's
    relative degree (each removed zero is replaced by one at z = 0), and is
    minimum phase, so ``1 / G_m`` is stable.  With no such zero, ``G_u = 1``.

    A ZOH plant of continuous relative degree 3 (the car behind a lag) has a
    sampling zero near -3.7 (Astrom, Hagander and Sternby 1984): its inverse is
    unstable, so a disturbance observer can only invert ``G_m``.
    """
    dt = tf.dt
    num = np.trim_zeros(np.asarray(tf.num, dtype=float), "f")
    zeros = np.roots(num) if num.size > 1 else np.zeros(0)
    outside = zeros[np.abs(zeros) >= 1.0]
    if outside.size == 0:
        return tf, DiscreteTF.from_coefficients((1.0,), (1.0,), dt)
    factor = np.real(np.poly(outside))  # monic, real (the zeros come in conjugate pairs)
    gain = float(np.polyval(factor, 1.0))
    if gain == 0.0:
        raise InputError("plant: a zero at z = 1 cannot be split off with unit DC gain")
    m = outside.size
    rest, _ = np.polydiv(num, factor)
    g_m = DiscreteTF.from_coefficients(np.concatenate([rest * gain, np.zeros(m)]), tf.den, dt)
    g_u = DiscreteTF.from_coefficients(factor / gain, np.concatenate([[1.0], np.zeros(m)]), dt)
    return g_m, g_u
