"""The plants a robust design must hold: G(z) at the vertices (or a lattice) of the (speed, mass) box, behind
the steering actuator's linear part and each vertex of its own (lag, dead time) box."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np

from dobdrive.agent.actuator import ACTUATOR_FIELDS, ActuatorParams
from dobdrive.agent.discretize import DiscreteTF, derived_ga_z, derived_gn_z, zoh_with_actuator
from dobdrive.agent.errors import DesignError, InputError
from dobdrive.agent.params import MPS_PER_KMH

ACTUATOR_BOX_FIELDS = ("dead_time_s", "time_constant_s")  # the actuator's linear part: what a box can span
_BOX_LABELS = {"dead_time_s": "Td", "time_constant_s": "tau"}


def box_plants(params, box, dt: float, grid: int = 0, actuator: ActuatorParams | None = None,
               actuator_box=()) -> list[tuple[str, DiscreteTF]]:
    """Plants G(z) (eq. 5, ZOH) at the box's vertices a-d, or on a ``grid`` x ``grid`` lattice of it.

    ``grid`` 0 (or 2) gives the four vertices; ``grid`` >= 3 adds the interior and
    edge points (the vertices are always included).  With ``actuator`` every
    plant is G_A(z) = ZOH{G(s) / (tau s + 1)} z^-N behind the actuator's lag and
    dead time; ``actuator_box`` (from :func:`parse_actuator_box`) crosses every
    point with each vertex of the actuator's own box (:func:`actuator_variants`).
    """
    if grid in (0, 2):
        points = [(c.name, c.speed_kmh, c.mass_kg) for c in box.corners()]
    elif grid >= 3:
        points = []
        for speed in np.linspace(box.speed_min_kmh, box.speed_max_kmh, grid):
            for mass in np.linspace(box.mass_min_kg, box.mass_max_kg, grid):
                points.append((f"V{speed:g}-m{mass:g}", float(speed), float(mass)))
    else:
        raise DesignError(f"grid: need 0 (vertices) or at least 3 points per side (got {grid})")
    if actuator is None and not actuator_box:
        return [(name, derived_gn_z(params, speed * MPS_PER_KMH, mass, dt)) for name, speed, mass in points]
    variants = actuator_variants(actuator, actuator_box, dt)
    return [(f"{name} {label}".strip(), derived_ga_z(params, speed * MPS_PER_KMH, mass, dt, variant))
            for name, speed, mass in points for label, variant in variants]


def parse_actuator_box(words) -> tuple[tuple[str, float, float], ...]:
    """``FIELD=MIN:MAX`` words -> ((field, min, max), ...), in the order given.

    Only the actuator's linear part can span a box (:data:`ACTUATOR_BOX_FIELDS`): its limits and dead band
    are nonlinear and not in the design.  :class:`DesignError` (one line naming the field and its range) for
    anything else, for min > max and for a field given twice.
    """
    allowed = ", ".join(ACTUATOR_BOX_FIELDS)
    out, seen = [], set()
    for word in words or ():
        key, sep, value = str(word).partition("=")
        key = key.strip()
        if not sep:
            raise DesignError(f"actuator_box: expected FIELD=MIN:MAX with FIELD one of {allowed} (got {word!r})")
        if key not in ACTUATOR_BOX_FIELDS:
            if key in ACTUATOR_FIELDS:
                raise DesignError(f"actuator_box.{key}: nonlinear (a limit or dead band), not part of the linear "
                                  f"design (allowed: {allowed})")
            raise DesignError(f"actuator_box: {key!r} is not an actuator field (allowed: {allowed})")
        if key in seen:
            raise DesignError(f"actuator_box.{key}: given twice")
        low_text, sep, high_text = value.partition(":")
        try:
            low, high = float(low_text), float(high_text)
        except ValueError:
            low = high = math.nan
        if not sep or not (math.isfinite(low) and math.isfinite(high)):
            raise DesignError(f"actuator_box.{key}: expected MIN:MAX, two finite numbers (got {value!r})")
        if low > high:
            raise DesignError(f"actuator_box.{key}: need min <= max (got {low:g}:{high:g})")
        seen.add(key)
        out.append((key, low, high))
    return tuple(out)


def actuator_variants(actuator: ActuatorParams | None, actuator_box, dt: float) -> list[tuple[str, ActuatorParams]]:
    """(label, actuator) at every vertex of the actuator's box: each field of ``actuator_box`` at its min and max.

    Without a box: ``[("", actuator)]``.  Every variant's dead time must be a whole number of samples of ``dt``
    (:class:`DesignError` naming the field and its range otherwise), as must the actuator's own.
    """
    base = actuator if actuator is not None else ActuatorParams()
    if not actuator_box:
        _check_dead_time(base, dt, "actuator")
        return [("", base)]
    keys = [key for key, _, _ in actuator_box]
    corners = itertools.product(*[sorted({low, high}) for _, low, high in actuator_box])
    variants = []
    for values in corners:
        try:
            variant = replace(base, name=f"{base.name} (box vertex)", **dict(zip(keys, values)))
        except InputError as exc:
            raise DesignError(f"actuator_box.{str(exc).removeprefix('actuator.')}") from None
        _check_dead_time(variant, dt, "actuator_box")
        variants.append((" ".join(f"{_BOX_LABELS[k]}={v:g}" for k, v in zip(keys, values)), variant))
    return variants


def _check_dead_time(actuator: ActuatorParams, dt: float, field_prefix: str) -> None:
    try:
        actuator.dead_time_steps(dt)
    except InputError as exc:
        raise DesignError(f"{field_prefix}.{str(exc).removeprefix('actuator.')}") from None


def actuator_plants(num_s, den_s, dt: float, name: str, actuator: ActuatorParams | None,
                    actuator_box=()) -> list[tuple[str, DiscreteTF]]:
    """One continuous plant G(s) behind every variant of the actuator (:func:`actuator_variants`), named."""
    return [(f"{name} {label}".strip(), zoh_with_actuator(num_s, den_s, dt, variant.time_constant_s,
                                                         variant.dead_time_steps(dt)))
            for label, variant in actuator_variants(actuator, actuator_box, dt)]
