"""Which plants the parameter-space design works on: the published G_n, a parameter set, the box, or yours."""

from __future__ import annotations

from agent.discretize import DiscreteTF, derived_gn_z, published_gn_z
from agent.errors import InputError, ScenarioError
from agent.params import MPS_PER_KMH, NOMINAL_POINT, PAPER_BOX, load_params

__all__ = ["design_plants"]


def design_plants(dt: float, params=None, vertices: bool = False, box_grid: int = 0, plant_num=None,
                  plant_den=None) -> tuple[list[tuple[str, DiscreteTF]], str, str]:
    """(named plants, a label for humans, the parameter set's name) for a design.

    - ``plant_num`` / ``plant_den``: your own G(z) (excludes the rest);
    - ``vertices``: the box's corners a-d (or an N x N grid, ``box_grid``) derived from ``params`` (default eq21);
    - ``params`` alone: that set at 60 km/h, 2000 kg (eq. 5);
    - nothing: the published G_n (eq. 21, ZOH = eq. 23).
    """
    from agent import design

    if box_grid and not vertices:
        raise ScenarioError("box_grid: only with --vertices")
    vehicle = load_params(params or "eq21")
    if plant_num or plant_den:
        if not (plant_num and plant_den):
            raise ScenarioError("plant_num: give --plant-num and --plant-den together")
        if vertices or params:
            raise ScenarioError("plant_num: a given plant excludes --params and --vertices")
        try:
            plant = DiscreteTF.from_coefficients(plant_num, plant_den, dt)
        except InputError as exc:
            raise ScenarioError(f"plant: {exc}") from None
        design.check_plant(plant, "plant")
        label = f"given G(z) = [{' '.join(f'{c:g}' for c in plant_num)}] / [{' '.join(f'{c:g}' for c in plant_den)}]"
        return [("plant", plant)], label, vehicle.name
    if vertices:
        plants = design.box_plants(vehicle, PAPER_BOX, dt, box_grid)
        label = f"params {vehicle.name}, " + (f"{box_grid} x {box_grid} grid of the box" if box_grid else "box vertices a-d")
        return plants, label, vehicle.name
    if params:
        plant = derived_gn_z(vehicle, NOMINAL_POINT.speed_kmh * MPS_PER_KMH, NOMINAL_POINT.mass_kg, dt)
        return [("nominal", plant)], f"params {vehicle.name} at 60 km/h, 2000 kg (eq. 5)", vehicle.name
    return [("nominal", published_gn_z(dt))], "published G_n (eq. 21, ZOH = eq. 23)", vehicle.name
