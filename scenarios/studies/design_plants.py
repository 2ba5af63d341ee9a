"""Which plants the parameter-space design works on: the published G_n, a parameter set, the box, or yours."""

from __future__ import annotations

from dobdrive.agent.discretize import DiscreteTF, derived_gn_s, derived_gn_z, published_gn_z
from dobdrive.agent.errors import InputError, ScenarioError
from dobdrive.agent.model import PUBLISHED_GN_DEN_S, PUBLISHED_GN_NUM_S
from dobdrive.agent.params import MPS_PER_KMH, NOMINAL_POINT, PAPER_BOX, load_params

__all__ = ["design_plants"]


def design_plants(dt: float, params=None, vertices: bool = False, box_grid: int = 0, plant_num=None,
                  plant_den=None, actuator=None, actuator_box=()) -> tuple[list[tuple[str, DiscreteTF]], str, str]:
    """(named plants, a label for humans, the parameter set's name) for a design.

    - ``plant_num`` / ``plant_den``: your own G(z) (excludes the rest);
    - ``vertices``: the box's corners a-d (or an N x N grid, ``box_grid``) derived from ``params`` (default eq21);
    - ``params`` alone: that set at 60 km/h, 2000 kg (eq. 5);
    - nothing: the published G_n (eq. 21, ZOH = eq. 23).

    ``actuator`` (an :class:`dobdrive.agent.actuator.ActuatorParams`) puts every plant behind the actuator's lag and dead
    time, G_A(z) = ZOH{G(s) / (tau s + 1)} z^-N, discretised from the continuous G(s) (so not with a given
    G(z)); ``actuator_box`` (:func:`dobdrive.agent.design.parse_actuator_box`) adds the actuator's vertices.
    """
    if box_grid and not vertices:
        raise ScenarioError("box_grid: only with --vertices")
    vehicle = load_params(params or "eq21")
    behind = actuator is not None or bool(actuator_box)
    if plant_num or plant_den:
        return _given_plant(dt, plant_num, plant_den, bool(vertices or params), behind) + (vehicle.name,)
    suffix = _actuator_label(actuator, actuator_box, dt) if behind else ""
    if vertices:
        plants, label = _box_plants(vehicle, dt, box_grid, actuator, actuator_box, behind)
    elif params:
        plants, label = _nominal_plants(vehicle, dt, actuator, actuator_box, behind)
    else:
        plants, label = _published_plants(dt, actuator, actuator_box, behind)
    return plants, label + suffix, vehicle.name


def _given_plant(dt: float, plant_num, plant_den, with_params: bool, behind: bool) -> tuple[list, str]:
    """([("plant", G(z))], its label) from ``plant_num`` / ``plant_den``, which exclude ``params``, ``vertices``
    (``with_params``) and an actuator (``behind``)."""
    from dobdrive.agent import design

    if not (plant_num and plant_den):
        raise ScenarioError("plant_num: give --plant-num and --plant-den together")
    if with_params:
        raise ScenarioError("plant_num: a given plant excludes --params and --vertices")
    if behind:
        raise ScenarioError("plant_num: a given G(z) excludes --actuator (the lag is discretised together "
                            "with the continuous G(s))")
    try:
        plant = DiscreteTF.from_coefficients(plant_num, plant_den, dt)
    except InputError as exc:
        raise ScenarioError(f"plant: {exc}") from None
    design.check_plant(plant, "plant")
    label = f"given G(z) = [{' '.join(f'{c:g}' for c in plant_num)}] / [{' '.join(f'{c:g}' for c in plant_den)}]"
    return [("plant", plant)], label


def _box_plants(vehicle, dt: float, box_grid: int, actuator, actuator_box, behind: bool) -> tuple[list, str]:
    """(the box's corners a-d or its ``box_grid`` x ``box_grid`` grid, their label), behind the actuator if
    ``behind``."""
    from dobdrive.agent import design

    plants = design.box_plants(vehicle, PAPER_BOX, dt, box_grid, actuator, actuator_box) if behind else \
        design.box_plants(vehicle, PAPER_BOX, dt, box_grid)
    label = f"params {vehicle.name}, " + (f"{box_grid} x {box_grid} grid of the box" if box_grid else "box vertices a-d")
    return plants, label


def _nominal_plants(vehicle, dt: float, actuator, actuator_box, behind: bool) -> tuple[list, str]:
    """(the parameter set's G_n at 60 km/h, 2000 kg (eq. 5), its label), behind the actuator if ``behind``."""
    from dobdrive.agent import design

    speed, mass = NOMINAL_POINT.speed_kmh * MPS_PER_KMH, NOMINAL_POINT.mass_kg
    label = f"params {vehicle.name} at 60 km/h, 2000 kg (eq. 5)"
    if behind:
        num_s, den_s = derived_gn_s(vehicle, speed, mass)
        return design.actuator_plants(num_s, den_s, dt, "nominal", actuator, actuator_box), label
    return [("nominal", derived_gn_z(vehicle, speed, mass, dt))], label


def _published_plants(dt: float, actuator, actuator_box, behind: bool) -> tuple[list, str]:
    """(the published G_n (eq. 21; ZOH = eq. 23 without an actuator), its label), behind the actuator if
    ``behind``."""
    from dobdrive.agent import design

    if behind:
        plants = design.actuator_plants(PUBLISHED_GN_NUM_S, PUBLISHED_GN_DEN_S, dt, "nominal", actuator, actuator_box)
        return plants, "published G_n (eq. 21)"
    return [("nominal", published_gn_z(dt))], "published G_n (eq. 21, ZOH = eq. 23)"


def _actuator_label(actuator, actuator_box, dt: float) -> str:
    """', behind the actuator ...' for the design's heading."""
    from dobdrive.agent.actuator import IDEAL

    actuator = actuator if actuator is not None else IDEAL
    text = f", behind the actuator {actuator.describe()} (ZOH{{G(s)/(tau s + 1)}} z^-N"
    if not actuator_box:
        return text + f", N = {actuator.dead_time_steps(dt)})"
    ranges = ", ".join(f"{key} in [{low:g}, {high:g}]" for key, low, high in actuator_box)
    return text + f"; actuator box {ranges})"
