"""dobdrive scenarios: scenario files (TOML), the runners, the studies and the ``dobdrive`` command.

The Python API for headless scenario scripts::

    from dobdrive.scenarios import load_scenario, run_case

    scenario = load_scenario("paper-ellipse").with_overrides(speed_kmh=90.0, mass_kg=3200.0)
    result = run_case(scenario, controller="pd+dob")
    print(result.summary["rms_lateral_m"], result.lateral_deviation_m[:10])
"""

from importlib import import_module

_EXPORTS = {
    "CaseResult": "dobdrive.scenarios.api",
    "run_case": "dobdrive.scenarios.api",
    "run_cases": "dobdrive.scenarios.api",
    "run_table2": "dobdrive.scenarios.studies.table2",
    "table_rows": "dobdrive.scenarios.studies.table2",
    "Scenario": "dobdrive.scenarios.config",
    "available_scenarios": "dobdrive.scenarios.config",
    "load_scenario": "dobdrive.scenarios.config",
    "ScenarioError": "dobdrive.agent.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import the API lazily, so ``dobdrive --help`` and input errors answer at once."""
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'dobdrive.scenarios' has no attribute {name!r}")
