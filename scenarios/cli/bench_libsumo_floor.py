"""The floor libsumo alone sets under ``dobdrive table2`` (``dobdrive bench --only setup``): a script with no
dobdrive code making table2's loads and steps of one ``moveToXY`` and one ``simulationStep``."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

__all__ = ["LIBSUMO_FLOOR_SCRIPT", "table2_floor_loads", "libsumo_floor_command"]


# The floor libsumo alone sets under `dobdrive table2` (a whole process, no dobdrive code): per load (a JSON file)
# SUMO started with the host's own options, the ego inserted on the host's route, then per step one
# moveToXY(keepRoute=2) along the ego lane's centre line at the run's speed (with the load's match radius, or
# SUMO's default of 100 m where it has none) and one simulationStep; closed.  It prints the steps it made and the
# lane the ego ended on in each load (a check that it drove where table2's ego drives).
LIBSUMO_FLOOR_SCRIPT = """\
import json, math, sys
import libsumo
with open(sys.argv[1]) as handle:
    loads, steps, lanes = json.load(handle), 0, []
for load in loads:
    libsumo.simulation.start(["sumo", *load["args"]])
    shape = []
    for edge in load["edges"]:
        shape.extend(libsumo.lane.getShape(edge + "_" + str(load["lane"])))
    libsumo.route.add("floor", load["edges"] * load["laps"])
    libsumo.vehicle.add("ego", "floor", depart="now", departLane=str(load["lane"]), departPos="1")
    libsumo.vehicle.setSpeedMode("ego", 0)
    libsumo.vehicle.setLaneChangeMode("ego", 0)
    while "ego" not in libsumo.vehicle.getIDList():
        libsumo.simulation.step()
    move, step = libsumo.vehicle.moveToXY, libsumo.simulation.step
    options = {"matchThreshold": load["match_radius_m"]} if load.get("match_radius_m") else {}
    ahead, i, n, advance = 1.0, 0, len(shape), load["speed_mps"] * load["dt"]
    for _ in range(load["steps"]):
        ahead += advance
        while True:
            (x0, y0), (x1, y1) = shape[i], shape[(i + 1) % n]
            length = math.hypot(x1 - x0, y1 - y0)
            if ahead <= length:
                break
            ahead -= length
            i = (i + 1) % n
        f = ahead / length
        move(vehID="ego", edgeID="", laneIndex=-1, x=x0 + f * (x1 - x0), y=y0 + f * (y1 - y0),
             angle=(90.0 - math.degrees(math.atan2(y1 - y0, x1 - x0))) % 360.0, keepRoute=2, **options)
        step()
        steps += 1
    lanes.append(libsumo.vehicle.getLaneID("ego"))
    libsumo.simulation.close()
print(json.dumps({"steps": steps, "lanes": lanes}))
"""


def table2_floor_loads(scenario_name: str = "paper-ellipse", controllers=("pd", "pd+dob"),
                       own_radius: bool = False) -> list[dict]:
    """What :data:`LIBSUMO_FLOOR_SCRIPT` loads for ``dobdrive table2``: one entry per run (operating point x
    controller) with the SUMO host's own options, route edges and laps, ego lane, speed [m/s], sample time [s]
    and steps; with ``own_radius`` also the match radius the host gives moveToXY [m] (else SUMO's default)."""
    from dobdrive.agent.sumo_adapter import MATCH_RADIUS_M
    from dobdrive.scenarios.api import build_case
    from dobdrive.scenarios.config import load_scenario

    loads = []
    for case in load_scenario(scenario_name).with_overrides(host="sumo").case_scenarios():
        for controller in controllers:
            built = build_case(case, controller).case
            host = built.host
            loads.append({"args": host.adapter.command_args(), "edges": [edge for edge, _, _ in host.edges],
                          "laps": host.laps + 1, "lane": host.lane_index, "speed_mps": host.set_speed,
                          "dt": host.dt, "steps": built.steps, "match_radius_m": MATCH_RADIUS_M if own_radius else None})
    return loads


def libsumo_floor_command(loads: list[dict], folder: str, name: str = "libsumo_floor") -> list[str]:
    """The command that runs :data:`LIBSUMO_FLOOR_SCRIPT` on ``loads`` (the script and the loads written into
    ``folder`` as ``<name>.py`` and ``<name>.json``)."""
    script, loads_file = os.path.join(folder, f"{name}.py"), os.path.join(folder, f"{name}.json")
    Path(script).write_text(LIBSUMO_FLOOR_SCRIPT)
    Path(loads_file).write_text(json.dumps(loads))
    return [sys.executable, script, loads_file]
