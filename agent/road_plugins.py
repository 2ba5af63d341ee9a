"""Roads from installed packages: an entry point in the group ``dobdrive.roads`` makes ``[path] kind = "its-name"``
work.

A plug-in's ``pyproject.toml``::

    [project.entry-points."dobdrive.roads"]
    its-road = "its_package.module:make_road"

The target is called with the scenario's ``[path.options]`` table as keyword
arguments (none without one; numbers, strings and booleans, as the table holds
them), for instance ``make_road(length_m=800.0, spacing_m=0.5)``, and returns a
road: the members of :class:`dobdrive.agent.road.Road` (``name``, ``length_m``
[m], ``closed``, ``curvature_at(s)``, ``point_at(s)``, ``heading_at(s)``,
``track()``; see :mod:`dobdrive.agent.road`), a
:class:`dobdrive.agent.road.PolylineRoad` of its own points for instance.  The
road runs as a built-in one does: without SUMO as it is, with SUMO on a network
built from its own centre line (sampled along its arc length,
:mod:`dobdrive.sumo_net.sampled_road`).

A built-in path kind (``ellipse``, ``straight``, ``sumo``, ``double-lane-change``,
``clothoid-highway``) wins over a plug-in of the same name: that plug-in is never
imported.  A plug-in that does not import, raises, or returns something that is
not a road is an :class:`dobdrive.agent.errors.InputError` of one line naming it.
"""

from __future__ import annotations

import math

from dobdrive.agent.choices import PATH_KINDS
from dobdrive.agent.entry_points import call_plugin, installed_plugins
from dobdrive.agent.errors import InputError
from dobdrive.agent.road import Road

__all__ = ["ROAD_ENTRY_POINT_GROUP", "ROAD_MEMBERS", "plugin_roads", "road_names", "build_plugin_road"]

ROAD_ENTRY_POINT_GROUP = "dobdrive.roads"
ROAD_MEMBERS = ("name", "length_m", "closed", "curvature_at", "point_at", "heading_at", "track")  # the protocol's


def plugin_roads() -> dict[str, str]:
    """Installed plug-in roads: entry-point name -> ``"package.module:callable"`` (none imported).

    Read from the installed distributions' metadata each time; a plug-in named like a built-in path kind is left out.
    """
    return installed_plugins(ROAD_ENTRY_POINT_GROUP, PATH_KINDS)


def road_names() -> tuple[str, ...]:
    """Every name ``[path] kind`` takes here: the built-ins, then the installed plug-ins."""
    return PATH_KINDS + tuple(sorted(plugin_roads()))


def build_plugin_road(name: str, **options) -> Road:
    """Import the plug-in ``name`` and call it with ``options`` (see the module docstring).

    Returns
    -------
    Road
        What the plug-in returned, checked to have every member of the protocol and a finite ``length_m`` > 0 [m].

    Raises
    ------
    InputError
        ``name`` is not installed, its target does not import, it raises, or what it returns is not a road
        (one line, naming the plug-in).
    """
    target = plugin_roads().get(name)
    if target is None:
        raise InputError(f"path_kind: unknown road {name!r} (allowed: {', '.join(road_names())})")
    label = f"path_kind: plug-in {name!r} ({target})"
    road = call_plugin(label, target, options, InputError)
    if not isinstance(road, Road):
        missing = [m for m in ROAD_MEMBERS if not hasattr(road, m)]
        raise InputError(f"{label} returned {type(road).__name__}, not a road (missing: {', '.join(missing)})")
    length = road.length_m
    if isinstance(length, bool) or not isinstance(length, (int, float)) or not (math.isfinite(length) and length > 0):
        raise InputError(f"{label} returned a road of length_m = {length!r} (must be a finite length > 0 m)")
    return road
