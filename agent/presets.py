"""Parameter sections given as a preset, a TOML file or ``KEY=VALUE`` words (the actuator, the sensors).

:func:`section_from_spec` reads one frozen dataclass of parameters from what a
user writes: a preset name (``autoware-sample``) or a ``.toml`` file (its keys
the fields, at the top or under ``[<section>]``) first, then ``KEY=VALUE``
words that change single fields (``autoware-sample time_constant_s=0.1``);
words alone start from the ideal one; a mapping of fields works too.  Every
fault is one :class:`dobdrive.agent.errors.InputError` line naming the section and key.
"""

from __future__ import annotations

import tomllib
from dataclasses import fields, replace
from pathlib import Path

from dobdrive.agent.errors import InputError
from dobdrive.agent.validation import key_values

__all__ = ["section_from_spec"]


def section_from_spec(spec, *, section: str, presets: dict, ideal, integers=()):
    """The parameters of ``section`` (module docstring); ``integers``: fields whose numbers are whole."""
    if isinstance(spec, type(ideal)):
        return spec
    if isinstance(spec, dict):
        return _from_mapping(spec, ideal, "custom", section, integers)
    words = [spec] if isinstance(spec, (str, Path)) else list(spec)
    if not words:
        raise InputError(f"{section}: give a preset ({', '.join(presets)}), a .toml file or KEY=VALUE")
    base, rest = ideal, words
    if "=" not in str(words[0]):
        base, rest = _base(str(words[0]), section, presets, ideal, integers), words[1:]
    changes = dict(key_values(section, rest))
    if not changes:
        return base
    name = "custom" if base is ideal else f"{base.name.rstrip('+')}+"
    return _from_mapping(changes, base, name, section, integers)


def _base(text: str, section: str, presets: dict, ideal, integers):
    if text in presets:
        return presets[text]
    path = Path(text)
    if path.suffix == ".toml":
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise InputError(f"{section}: cannot read {text!r} ({exc.strerror})") from None
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{section}: malformed TOML in {text!r}: {exc}") from None
        return _from_mapping(data.get(section, data), ideal, path.stem, section, integers)
    raise InputError(f"{section}: unknown preset {text!r} (allowed: {', '.join(presets)}, a .toml file, or KEY=VALUE)")


def _from_mapping(data, base, name: str, section: str, integers):
    allowed = [f.name for f in fields(base) if f.name != "name"]
    unknown = sorted(set(data) - set(allowed) - {"name"})
    if unknown:
        raise InputError(f"{section}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
    values = {}
    for key, value in data.items():
        if key == "name":
            continue
        if key in integers and isinstance(value, float) and value == int(value):
            value = int(value)
        elif key not in integers and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        values[key] = value
    return replace(base, name=str(data.get("name", name)), **values)
