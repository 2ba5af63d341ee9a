"""The checks every input goes through, written once: a number, a number in a range, a declared field.

Each raises one line that names the field, its range and its unit, and what was
given (``speed_kmh: must be in [1, 300] km/h (got 400)``): an
:class:`~dobdrive.agent.errors.InputError` by default, or the error class the
caller names (``ScenarioError`` for a scenario file, ``ParamsError`` for a
parameter set), so the command line exits 2 with that line.

:class:`Field` declares one input (its kind, range or choices, unit and help);
the scenario schema (:mod:`dobdrive.scenarios.schema`), the actuator and sensor
sections, the parameter files and the controllers' options are tables of them,
checked by :meth:`Field.check` (a value from a file or from Python) and
:meth:`Field.parse` (the text of a command-line flag), so the same bad value
gets the same line wherever it is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from dobdrive.agent.errors import InputError

__all__ = ["number", "in_range", "positive", "key_values", "Field", "FIELD_KINDS"]


def number(label: str, value, error: type[Exception] = InputError, *, nan_ok: bool = True) -> float:
    """``value`` as a float if it is a real number, not a bool (infinities pass, and NaN unless not ``nan_ok``:
    :func:`in_range` refuses them with the interval)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (not nan_ok and value != value):
        raise error(f"{label}: must be a number (got {value!r})")
    return float(value)


def _interval(low, high, low_open: bool = False, high_open: bool = False, show=None) -> str:
    """``[low, high]`` with a round bracket at an open end; the ends by ``show`` (default ``:g``)."""
    show = show or (lambda end: f"{end:g}")
    return f"{'(' if low_open else '['}{show(low)}, {show(high)}{')' if high_open else ']'}"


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
        raise error(f"{label}: must be in {_interval(low, high, low_open, high_open)}{' ' + unit if unit else ''} "
                    f"(got {show(value)})")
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


# -- declared fields ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Field:
    """One input, declared: what kind of value it takes, its range or choices, its unit and what it means.

    Attributes
    ----------
    name : str
        The field's name (``speed_kmh``); the label of its messages unless the caller gives another
        (``cases[2].speed_kmh``, ``actuator.dead_time_s``).
    kind : str
        One of :data:`FIELD_KINDS`: ``float`` (a finite number in the interval), ``limit`` (a number above
        ``low``, inf meaning ``inf_means``), ``int`` (a whole number in the interval), ``choice`` (one of
        ``choices``), ``path`` (a file, "" for none), ``paths`` (a list of files), ``edges`` (a route id or a
        list of edge ids).
    low, high : float
        The interval's ends (``float``, ``int``; ``limit``: ``low`` only).
    low_open, high_open : bool
        Whether an end is left out.
    unit : str
        Printed after the interval ("" for none).
    choices : tuple of str
        ``choice``: the values taken.
    more_choices : callable or None
        ``choice``: called for a value not in ``choices``, returns every value taken (the installed plug-ins
        too); the message lists them.
    inf_means : str
        ``limit``: what inf stands for (``inf: no limit``).
    section : str
        The table of a file the field lives in (``vehicle`` for ``[vehicle]``), "" for none.
    key : str
        Its key in that table where it differs from ``name`` (``[path] kind`` is ``path_kind``).
    help : str
        What it is, for the command line's help (:meth:`describe` adds the range and the unit).
    """

    name: str
    kind: str = "float"
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    unit: str = ""
    choices: tuple[str, ...] = ()
    more_choices: Callable[[], tuple[str, ...]] | None = None
    inf_means: str = ""
    section: str = ""
    key: str = ""
    help: str = ""

    def __post_init__(self) -> None:
        if self.kind not in FIELD_KINDS:
            raise ValueError(f"Field {self.name!r}: unknown kind {self.kind!r} (allowed: {', '.join(FIELD_KINDS)})")

    def check(self, value, label: str | None = None, error: type[Exception] = InputError, show=repr):
        """``value`` checked and converted (a float, an int, a tuple of paths ...), else one line.

        Parameters
        ----------
        value
            As a file or Python gives it (a TOML number, a string, a list).
        label : str, optional
            Where the user wrote it (default: the field's name).
        error : type
            The exception raised (``ScenarioError``, ``ParamsError``; default :class:`InputError`).
        show : callable
            How a given number is printed (``repr``, or :func:`dobdrive.agent.errors.given`).
        """
        return FIELD_KINDS[self.kind][0](self, value, label or self.name, error, show)

    def parse(self, text: str, label: str | None = None, error: type[Exception] = InputError, show=repr):
        """The value of a command-line word ``text`` (``"90"``, ``"nan"``, ``"zoh"``), checked as :meth:`check`
        checks a file's value: text that is no number reaches the check as the string it is, so its line is
        the one a file's string gets (``speed_kmh: must be a number (got 'fast')``)."""
        return self.check(FIELD_KINDS[self.kind][1](text), label, error, show)

    def interval(self) -> str:
        """The allowed values as the messages print them: ``[1, 300] km/h``, ``> 0 rad/s (inf: no limit)``,
        ``one of a, b``; "" for the kinds that have none."""
        unit = f" {self.unit}" if self.unit else ""
        if self.kind == "float":
            return _interval(self.low, self.high, self.low_open, self.high_open) + unit
        if self.kind == "int":
            return _interval(self.low, self.high, self.low_open, self.high_open, show=str) + unit
        if self.kind == "limit":
            return f"> {self.low:g}{unit}" + (f" ({self.inf_means})" if self.inf_means else "")
        return ""

    def describe(self, what: str | None = None) -> str:
        """A help line: ``what`` (default: :attr:`help`) and the range with its unit
        (``PD proportional gain in [-1000, 1000] rad/m``)."""
        what = self.help if what is None else what
        allowed = self.interval()
        if not allowed:
            return what
        return f"{what}, {allowed}" if self.kind == "limit" else f"{what} in {allowed}"


def _check_float(field: Field, value, label: str, error, show) -> float:
    number(label, value, error)  # a string, a bool: "must be a number"; the value is printed as given
    return in_range(label, value, field.low, field.high, low_open=field.low_open, high_open=field.high_open,
                    unit=field.unit, error=error, show=show)


def _check_limit(field: Field, value, label: str, error, show) -> float:
    if not number(label, value, error) > field.low:  # NaN too
        raise error(f"{label}: must be {field.interval()} (got {show(value)})")
    return float(value)


def _check_int(field: Field, value, label: str, error, show) -> int:
    whole = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) \
        and value == int(value)
    if not whole:
        raise error(f"{label}: must be a whole number (got {value!r})")
    low_ok = value > field.low if field.low_open else value >= field.low
    if not (low_ok and (value < field.high if field.high_open else value <= field.high)):
        raise error(f"{label}: must be in {field.interval()} (got {show(value)})")
    return int(value)


def _check_choice(field: Field, value, label: str, error, show) -> str:
    if value in field.choices:
        return value
    allowed = field.more_choices() if field.more_choices is not None else field.choices
    if not isinstance(value, str) or value not in allowed:
        raise error(f"{label}: unknown value {value!r} (allowed: {', '.join(allowed)})")
    return value


def _check_path(field: Field, value, label: str, error, show) -> str:
    if value is None or value == "":
        return ""
    if not isinstance(value, (str, Path)):
        raise error(f"{label}: must be a file path (got {value!r})")
    return str(value)


def _check_paths(field: Field, value, label: str, error, show) -> tuple[str, ...]:
    if isinstance(value, (str, Path)):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, (str, Path)) for v in value):
        raise error(f"{label}: must be a list of file paths")
    return tuple(str(v) for v in value)


def _check_edges(field: Field, value, label: str, error, show) -> tuple[str, ...]:
    if isinstance(value, str):
        return tuple(part for part in value.replace(",", " ").split() if part)
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        raise error(f"{label}: must be a route id or a list of edge ids")
    return tuple(value)


def _float_text(text: str):
    """A flag's word as a float, or the word itself when it is none (the check then says so)."""
    try:
        return float(text)
    except ValueError:
        return text


def _int_text(text: str):
    """A flag's word as an int (``"3"``), else as a float (``"2.5"``, ``"1e3"``), else the word itself."""
    try:
        return int(text)
    except ValueError:
        return _float_text(text)


def _same_text(text: str) -> str:
    return text


# kind -> (check of a value, reading of a flag's word)
FIELD_KINDS: dict[str, tuple[Callable, Callable]] = {
    "float": (_check_float, _float_text),
    "limit": (_check_limit, _float_text),
    "int": (_check_int, _int_text),
    "choice": (_check_choice, _same_text),
    "path": (_check_path, _same_text),
    "paths": (_check_paths, _same_text),
    "edges": (_check_edges, _same_text),
}
