"""Zero-order-hold discretisation (paper Section VI), computed once per case.

Everything here runs at set-up time; the step loop only sees the resulting
coefficient tuples.  python-control and scipy are imported here, never in the
per-step code.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from agent.model import PUBLISHED_GN_DEN_S, PUBLISHED_GN_NUM_S

PAPER_SAMPLE_TIME_S = 0.01

# Continuous Q filters, paper eq. (22) and (25).
Q_DOB_DEN_S = (0.25, 1.0, 1.0)
Q_CDOB_DEN_S = (0.0004, 0.04, 1.0)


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
            raise ValueError("transfer function: denominator is zero")
        if num.size == 0:
            num = np.zeros(1)
        if num.size > den.size:
            raise ValueError("transfer function: improper (numerator degree exceeds denominator)")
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
        """self / other (the result must be proper, e.g. Q / G_n)."""
        return DiscreteTF.from_coefficients(
            np.polymul(self.num, other.den), np.polymul(self.den, other.num), self.dt
        )

    def as_dict(self) -> dict[str, list[float]]:
        """JSON form: ``{"num": [...], "den": [...]}``, descending powers, den monic."""
        return {"num": self.trimmed_num(), "den": list(self.den)}


def zoh_tf(num_s, den_s, dt: float) -> DiscreteTF:
    """ZOH discretisation of a continuous transfer function.

    The numerator comes from ``control.c2d(..., 'zoh')``; the denominator is
    rebuilt from the exact pole map ``z = exp(p dt)`` so that integrators land at
    exactly z = 1 (the state-space round trip would put a double integrator at
    1 +/- 1e-7).
    """
    import control  # set-up only; imported lazily to keep the command line fast

    sys_c = control.tf(list(num_s), list(den_s))
    sys_d = control.c2d(sys_c, dt, "zoh")
    num_z = np.array(sys_d.num[0][0], dtype=float)
    den_z_approx = np.array(sys_d.den[0][0], dtype=float)
    poles_s = np.roots(np.trim_zeros(np.asarray(den_s, dtype=float), "f"))
    den_z = np.real(np.poly(np.exp(poles_s * dt)))
    num_z = num_z / den_z_approx[0]
    return DiscreteTF.from_coefficients(num_z, den_z, dt)


def zoh_state_space(a_matrix: np.ndarray, b_matrix: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of ``x' = A x + B w``: returns (Ad, Bd) with ``Ad = e^{A dt}``.

    Uses the augmented matrix exponential ``expm([[A, B], [0, 0]] dt)``.
    """
    import scipy.linalg

    n_states = a_matrix.shape[0]
    n_inputs = b_matrix.shape[1]
    augmented = np.zeros((n_states + n_inputs, n_states + n_inputs))
    augmented[:n_states, :n_states] = a_matrix
    augmented[:n_states, n_states:] = b_matrix
    phi = scipy.linalg.expm(augmented * dt)
    return phi[:n_states, :n_states].copy(), phi[:n_states, n_states:].copy()


@lru_cache(maxsize=16)
def published_gn_z(dt: float = PAPER_SAMPLE_TIME_S) -> DiscreteTF:
    """The paper's nominal plant G_n(z): full-precision ZOH of the printed eq. (21).

    Its printed, rounded form is eq. (23); simulations use this one (NOTES.md s. 1).
    """
    return zoh_tf(PUBLISHED_GN_NUM_S, PUBLISHED_GN_DEN_S, dt)


@lru_cache(maxsize=16)
def q_dob_z(dt: float = PAPER_SAMPLE_TIME_S) -> DiscreteTF:
    """Q_DOB(z): ZOH of eq. (22), 1 / (0.25 s^2 + s + 1).

    The paper's eq. (24) misprints the constant numerator term (0.0001974 for
    0.0001947); this is the computed, unit-DC-gain filter.
    """
    return zoh_tf((1.0,), Q_DOB_DEN_S, dt)


@lru_cache(maxsize=16)
def q_cdob_z(dt: float = PAPER_SAMPLE_TIME_S) -> DiscreteTF:
    """Q_CDOB(z): ZOH of eq. (25), 1 / (0.0004 s^2 + 0.04 s + 1) (50 rad/s)."""
    return zoh_tf((1.0,), Q_CDOB_DEN_S, dt)


def derived_gn_z(params, speed_mps: float, virtual_mass_kg: float, dt: float) -> DiscreteTF:
    """ZOH of G(s) = y / delta_f derived from a parameter set (eq. 5)."""
    from agent.model import steering_to_deviation_tf

    num_s, den_s = steering_to_deviation_tf(params, speed_mps, virtual_mass_kg)
    return zoh_tf(num_s, den_s, dt)
