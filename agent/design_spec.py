"""What the robust PD design asks for (:class:`DesignSpec`, its weights :class:`Weight`) and what plant it
accepts (:func:`check_plant`); the method is :mod:`dobdrive.agent.design`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dobdrive.agent.choices import PD_FORMS, WEIGHT_METHODS
from dobdrive.agent.discretize import DiscreteTF
from dobdrive.agent.errors import DesignError

DEFAULT_PM_RANGE_DEG = (20.0, 80.0)
DEFAULT_WS = (0.5, 4.0, 5.0)  # (l_s, h_s, w_s): low-frequency bound, high-frequency bound, bandwidth [rad/s]
DEFAULT_WT = (0.2, 1.8, 120.0)  # (l_T, h_T, w_T): low/high-frequency gain, transition frequency [rad/s]
DEFAULT_FREQUENCIES = 2000


@dataclass(frozen=True)
class Weight:
    """A first-order weight from an (l, h, w) triple (docs/paper-notes.md s. 3).

    ``kind="sensitivity"``: ``W_S(s) = (s/h + w) / (s + w l)`` (|W_S| = 1/l at low
    and 1/h at high frequency: |S| below l at low and below h at high frequency).
    ``kind="complementary"``: ``W_T(s) = (s + w l) / (s/h + w)`` (|W_T| = l at low,
    h at high frequency).  Evaluated at ``s = j w`` (an analog weight on the
    digital loop's frequency axis up to Nyquist).
    """

    low: float
    high: float
    frequency_rps: float
    kind: str = "sensitivity"

    def __post_init__(self) -> None:
        name = "ws" if self.kind == "sensitivity" else "wt"
        for label, value in (("l", self.low), ("h", self.high), ("w", self.frequency_rps)):
            if not (math.isfinite(value) and value > 0.0):
                raise DesignError(f"{name}: {label} must be a positive number (got {value})")
        if self.kind not in ("sensitivity", "complementary"):
            raise DesignError(f"weight kind: unknown {self.kind!r} (allowed: sensitivity, complementary)")

    def coefficients(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(num, den) of W(s) in descending powers of s."""
        if self.kind == "sensitivity":
            return (1.0 / self.high, self.frequency_rps), (1.0, self.frequency_rps * self.low)
        return (1.0, self.frequency_rps * self.low), (1.0 / self.high, self.frequency_rps)

    def magnitude(self, omega_rps: np.ndarray, dt: float | None = None, method: str = "analog") -> np.ndarray:
        """|W| at the given frequencies [rad/s].

        ``method="analog"``: |W(j w)|.  ``"tustin"``: the bilinear discretisation
        on the unit circle, |W(j (2/Ts) tan(w Ts / 2))|.  ``"zoh"``: the ZOH
        discretisation of W on the unit circle.
        """
        omega_rps = np.asarray(omega_rps, dtype=float)
        num, den = self.coefficients()
        if method == "zoh":
            from dobdrive.agent.discretize import zoh_tf

            return np.abs(zoh_tf(num, den, dt).freqresp(omega_rps))
        if method == "tustin":
            s = 1j * (2.0 / dt) * np.tan(omega_rps * dt / 2.0)
        else:
            s = 1j * omega_rps
        return np.abs(np.polyval(num, s) / np.polyval(den, s))

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.low, self.high, self.frequency_rps)


@dataclass(frozen=True)
class DesignSpec:
    """What the design asks for."""

    pd_form: str = "backward"
    pm_range_deg: tuple[float, float] = DEFAULT_PM_RANGE_DEG
    ws: Weight = field(default_factory=lambda: Weight(*DEFAULT_WS, kind="sensitivity"))
    wt: Weight = field(default_factory=lambda: Weight(*DEFAULT_WT, kind="complementary"))
    n_frequencies: int = DEFAULT_FREQUENCIES
    min_frequency_rps: float = 0.01  # lowest frequency of the sweep [rad/s]
    weight_method: str = "analog"  # how W_S, W_T meet the digital loop: analog, tustin or zoh

    def __post_init__(self) -> None:
        if self.weight_method not in WEIGHT_METHODS:
            raise DesignError(f"weight_method: unknown {self.weight_method!r} (allowed: {', '.join(WEIGHT_METHODS)})")
        if self.pd_form not in PD_FORMS:
            raise DesignError(f"pd_form: unknown form {self.pd_form!r} (allowed: {', '.join(PD_FORMS)})")
        lo, hi = self.pm_range_deg
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise DesignError(f"pm: must be finite (got {lo}, {hi})")
        if not (0.0 <= lo < hi <= 180.0):
            raise DesignError(f"pm: need 0 <= min < max <= 180 deg (got {lo:g} {hi:g})")
        if self.n_frequencies < 50:
            raise DesignError(f"frequencies: need at least 50 points (got {self.n_frequencies})")
        if not self.min_frequency_rps > 0.0:
            raise DesignError(f"min_frequency_rps: must be > 0 (got {self.min_frequency_rps})")


def check_plant(plant: DiscreteTF, name: str = "plant") -> None:
    """Raise :class:`DesignError` unless ``plant`` has the structure the method needs.

    Needed: a discrete SISO transfer function, strictly proper (a PD in the loop
    must leave it causal without an algebraic loop), a nonzero numerator, and
    finite coefficients.
    """
    if not isinstance(plant, DiscreteTF):
        raise DesignError(f"{name}: must be a discrete transfer function")
    if not (plant.dt > 0.0 and math.isfinite(plant.dt)):
        raise DesignError(f"{name}: sample time must be > 0 (got {plant.dt})")
    if not all(math.isfinite(c) for c in plant.num + plant.den):
        raise DesignError(f"{name}: coefficients must be finite")
    if plant.order < 1:
        raise DesignError(f"{name}: needs at least one pole (got a static gain)")
    if not plant.strictly_proper:
        raise DesignError(f"{name}: must be strictly proper (numerator degree below denominator degree)")
    if not any(c != 0.0 for c in plant.num):
        raise DesignError(f"{name}: numerator is zero")
