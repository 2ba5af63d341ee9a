"""Plants from installed packages: an entry point in the group ``dobdrive.plants`` makes ``--plant its-name`` work.

A plug-in's ``pyproject.toml``::

    [project.entry-points."dobdrive.plants"]
    its-car = "its_package.module:make_plant"

The target is called with keyword arguments only (a class works too)::

    make_plant(params=VehicleParams, virtual_mass_kg=float, sample_time_s=float, speed_mps=float,
               wind_arm_m=float, friction=float, actuator=ActuatorParams) -> Plant

and returns a car in the world, as :class:`dobdrive.agent.plants.GlobalSingleTrack`
is: the members of :class:`dobdrive.agent.protocols.Plant` (``start_at(path_state,
arc_length_m, track, origin_m, steering_rad)``, ``step``, ``pose``,
``yaw_rate_rps``), optionally ``steering_angle_rad`` (a front-wheel angle of its
own, recorded) and ``set_friction(mu)`` (a grip that follows the friction zones).
The engine measures it as it measures the built-in nonlinear car: its pose
projected on the road (or on SUMO's lane).  A steady-state start warms the
controller up on the linear car of the same parameters.  A built-in name
(``auto``, ``linear``, ``nonlinear``, ``commonroad-std``) wins over a plug-in
of the same name.
"""

from __future__ import annotations

from dobdrive.agent.choices import PLANTS
from dobdrive.agent.entry_points import call_plugin, installed_plugins
from dobdrive.agent.errors import InputError
from dobdrive.agent.protocols import Plant

__all__ = ["PLANT_ENTRY_POINT_GROUP", "plugin_plants", "plant_names", "build_plugin_plant"]

PLANT_ENTRY_POINT_GROUP = "dobdrive.plants"


def plugin_plants() -> dict[str, str]:
    """Installed plug-in plants: entry-point name -> ``"package.module:callable"`` (none imported).

    Read from the installed distributions' metadata each time; a plug-in named like a built-in is left out.
    """
    return installed_plugins(PLANT_ENTRY_POINT_GROUP, PLANTS)


def plant_names() -> tuple[str, ...]:
    """Every name ``plant`` takes here: the built-ins, then the installed plug-ins."""
    return PLANTS + tuple(sorted(plugin_plants()))


def build_plugin_plant(name: str, **arguments) -> Plant:
    """Import the plug-in ``name`` and call it with ``arguments`` (see the module docstring).

    Raises
    ------
    InputError
        ``name`` is not installed, its target does not import, it raises, or what it returns lacks a member
        of :class:`dobdrive.agent.protocols.Plant` (one line, naming the plug-in).
    """
    target = plugin_plants().get(name)
    if target is None:
        raise InputError(f"plant: unknown plant {name!r} (allowed: {', '.join(plant_names())})")
    plant = call_plugin(f"plant: plug-in {name!r} ({target})", target, arguments, InputError)
    if not isinstance(plant, Plant):
        missing = [m for m in ("start_at", "step", "pose", "yaw_rate_rps") if not hasattr(plant, m)]
        raise InputError(f"plant: plug-in {name!r} ({target}) returned {type(plant).__name__}, not a plant "
                         f"(missing: {', '.join(missing)})")
    return plant
