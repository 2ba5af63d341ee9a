"""The checks every input goes through, written once: a number, a number in a range, a positive number.

Each raises one line that names the field, its range and its unit, and what was
given (``speed_kmh: must be in [1, 300] km/h (got 400)``): an
:class:`~dobdrive.agent.errors.InputError` by default, or the error class the
caller names (``ScenarioError`` for a scenario file, ``ParamsError`` for a
parameter set), so the command line exits 2 with that line.
"""

from __future__ import annotations

import math

from dobdrive.agent.errors import InputError

__all__ = ["number", "in_range", "positive", "key_values"]


def number(label: str, value, error: type[Exception] = InputError, *, nan_ok: bool = True) -> float:
    """``value`` as a float if it is a real number, not a bool (infinities pass, and NaN unless not ``nan_ok``:
    :func:`in_range` refuses them with the interval)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (not nan_ok and value != value):
        raise error(f"{label}: must be a number (got {value!r})")
    return float(value)


def in_range(label: str, value, low: float, high: float, *, low_open: bool = False, high_open: bool = False,
             unit: str = "", error: type[Exception] = InputError, show=repr) -> float:
    """``value`` as a float if it is a finite number in the interval from ``low`` to ``high``.

    Parameters
    ----------
    label : str
        The field as the user wrote it (``cases[2].speed_kmh``, ``actuator.rate_limit_radps``).
    low, high : float
        The interval's ends, closed unless ``low_open`` / ``high_open``.
    unit : str
        Printed after the interval ("" for none).
    error : type
        The exception raised.
    show : callable
        How the given value is printed (``repr``, or :func:`dobdrive.agent.errors.given`).
    """
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if not ok or not ((value > low if low_open else value >= low) and (value < high if high_open else value <= high)):
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise error(f"{label}: must be in {interval}{' ' + unit if unit else ''} (got {show(value)})")
    return float(value)


def positive(label: str, value, allow_zero: bool = False, error: type[Exception] = InputError) -> float:
    """``value`` as a float if it is a finite number above zero (or at least zero with ``allow_zero``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
            value < 0 if allow_zero else value <= 0):
        raise error(f"{label}: must be a {'non-negative' if allow_zero else 'positive'} number (got {value!r})")
    return float(value)


def key_values(section: str, words, error: type[Exception] = InputError) -> list[tuple[str, float]]:
    """``KEY=VALUE`` words of a section (``--actuator rate_limit_radps=0.5``) as (key, number) pairs."""
    out = []
    for word in words:
        key, sep, value = str(word).partition("=")
        if not sep:
            raise error(f"{section}: {word!r} is not KEY=VALUE (a preset or file comes first)")
        try:
            out.append((key.strip(), float(value)))
        except ValueError:
            raise error(f"{section}.{key.strip()}: must be a number (got {value.strip()!r})") from None
    return out
