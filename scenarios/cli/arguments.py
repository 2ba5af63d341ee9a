"""What the parsed arguments of a ``dobdrive`` command become: its scenario, its controllers, its progress
output, its notes and warnings (the CLI layer; everything heavy is imported when a command asks for it)."""

from __future__ import annotations

import sys

from dobdrive.agent.errors import ScenarioError

__all__ = ["progress_from_args", "progress_command", "controller_options", "scenario_from_args", "check_controllers", "unique", "warn"]


def progress_from_args(args):
    """The command's progress output on stderr, silent with ``--no-progress``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (a command without ``--no-progress`` shows its progress).

    Returns
    -------
    dobdrive.scenarios.output.progress.Progress
    """
    from dobdrive.scenarios.output.progress import Progress

    return Progress(not getattr(args, "no_progress", False))


def progress_command(module: str, function: str):
    """A command that is ``module.function(args, progress)``, with the command's progress output; the module is
    imported only when the command runs.

    Parameters
    ----------
    module, function : str
        Where the command's work is (``"dobdrive.scenarios.studies.realism"``, ``"run_command"``).

    Returns
    -------
    callable
        ``command(args) -> int``: the exit status ``function`` returns.
    """
    def command(args) -> int:
        import importlib

        return getattr(importlib.import_module(module), function)(args, progress_from_args(args))

    return command


def controller_options(args) -> dict:
    """The ``--controller-option KEY=VALUE`` options as a dict (VALUE a TOML scalar); empty without any."""
    from dobdrive.agent.controllers.registry import parse_option

    return dict(parse_option(text) for text in getattr(args, "controller_option", []) or [])


def scenario_from_args(args):
    """The scenario ``--scenario`` names, with every scenario-field flag the command has applied to it.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line; a flag the command does not have, or one not given, changes nothing.

    Returns
    -------
    dobdrive.scenarios.config.Scenario

    Raises
    ------
    ScenarioError
        A flag the scenario cannot take (``--wind-n`` without a crosswind zone, ``--net-dir`` without SUMO).
    """
    from dobdrive.scenarios.config import load_scenario, nested_overrides, route_overrides

    scenario = load_scenario(args.scenario)
    overrides = {
        "params": getattr(args, "params", None),
        "pd_form": getattr(args, "pd_form", None),
        "kp": getattr(args, "kp", None),
        "kd": getattr(args, "kd", None),
        "nominal_model": getattr(args, "nominal_model", None),
        "discretization": getattr(args, "discretization", None),
        "duration_s": getattr(args, "duration_s", None),
        "host": getattr(args, "host", None) or getattr(args, "default_host", None),
        "plant": getattr(args, "plant", None),
        "longitudinal": getattr(args, "longitudinal", None),
        "traffic_vehicles": getattr(args, "vehicles", None),
        "sublane_resolution_m": getattr(args, "sublane", None),
        "speed_kmh": getattr(args, "speed_kmh", None),
        "mass_kg": getattr(args, "mass_kg", None),
        "friction": getattr(args, "friction", None),
        "actuator_delay_s": getattr(args, "delay_s", None),
        "sensor_delay_s": getattr(args, "sensor_delay_s", None),
        "start": getattr(args, "start", None),
    }
    overrides.update(route_overrides(args))
    for name in ("actuator", "sensors"):
        if getattr(args, name, None):
            overrides.update(nested_overrides(name, getattr(args, name)))
    options = controller_options(args)
    if options:
        overrides["controller_options"] = tuple(sorted({**dict(scenario.controller_options), **options}.items()))
    scenario = scenario.with_overrides(**overrides)
    if getattr(args, "wind_n", None) is not None:
        from dataclasses import replace

        if not scenario.crosswind:
            raise ScenarioError(f"wind_n: scenario {scenario.name!r} has no crosswind zone to set")
        scenario = scenario.with_overrides(crosswind=tuple(replace(z, force_n=args.wind_n) for z in scenario.crosswind))
    if getattr(args, "net_dir", None) and scenario.host != "sumo":
        raise ScenarioError("net_dir: --net-dir is for the SUMO host (add --host sumo)")
    return scenario


def check_controllers(scenario, names: list[str]) -> list[str]:
    """Resolve and import every controller once, before anything runs; check the explicit options."""
    from dobdrive.agent.controllers.registry import check_explicit_options
    from dobdrive.scenarios.api import controller_class

    loaded = [controller_class(scenario, name) for name in names]
    check_explicit_options(loaded, dict(scenario.controller_options))
    return names


def unique(names: list[str], what: str = "controller") -> list[str]:
    """``names`` without repeats, in their order; each repeat is a note on stderr (it runs once)."""
    seen = []
    for name in names:
        if name in seen:
            print(f"dobdrive: note: {what} {name} given twice; running it once", file=sys.stderr)
        else:
            seen.append(name)
    return seen


def warn(lines) -> None:
    """Each distinct line once on stderr as ``dobdrive: warning: LINE``."""
    for line in dict.fromkeys(lines):
        print(f"dobdrive: warning: {line}", file=sys.stderr)
