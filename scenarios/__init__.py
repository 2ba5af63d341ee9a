"""dobdrive scenarios: scenario files (TOML), the runners and the ``dobdrive`` command.

The Python API for headless scenario scripts::

    from scenarios import load_scenario, run_case, run_table2

    scenario = load_scenario("paper-ellipse").with_overrides(speed_kmh=90.0, mass_kg=3200.0)
    result = run_case(scenario, controller="pd+dob")
    print(result.summary["rms_lateral_m"], result.lateral_deviation_m[:10])
"""

from scenarios.api import CaseResult, run_case, run_cases, run_table2, table2_rows
from scenarios.config import Scenario, ScenarioError, available_scenarios, load_scenario

__all__ = [
    "CaseResult",
    "Scenario",
    "ScenarioError",
    "available_scenarios",
    "load_scenario",
    "run_case",
    "run_cases",
    "run_table2",
    "table2_rows",
]
