"""A custom crosswind case: two gusts on the ellipse at 90 km/h, and where the DOB helps most."""

import numpy as np

from dobdrive.agent.road import CrosswindZone
from dobdrive.scenarios import load_scenario, run_case

scenario = load_scenario("paper-crosswind").with_overrides(
    speed_kmh=90.0,
    mass_kg=1600.0,
    crosswind=(CrosswindZone(200.0, 350.0, 800.0, "gust-1"), CrosswindZone(900.0, 1000.0, -600.0, "gust-2")),
)
for controller in ("pd", "pd+dob"):
    result = run_case(scenario, controller)
    windy = result.trace.wind_force_n != 0.0
    print(f"{controller:7s} {result.describe()}; RMS inside the gusts "
          f"{np.sqrt(np.mean(result.lateral_deviation_m[windy] ** 2)):.4f} m")
