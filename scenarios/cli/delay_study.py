"""``dobdrive delay-study``: controllers against CAN delay, Figs. 18-19 (the CLI layer: the sub-parser and
:func:`cmd_delay_study`; the study is :mod:`dobdrive.scenarios.studies.delay`)."""

from __future__ import annotations

import argparse

from dobdrive.scenarios.cli.arguments import progress_command
from dobdrive.scenarios.cli.options import (PLANT_HELP, add_field_option, add_real_car_options, add_route_options,
                                            finite_float)
from dobdrive.scenarios.cli.parsing import add_study_outputs

__all__ = ["add_parser", "cmd_delay_study"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``delay-study`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    study = subparsers.add_parser("delay-study", help="controllers against CAN delay (Figs. 18-19)")
    study.add_argument("--delays", type=finite_float("delays"), nargs="+", default=None,
                       help="actuator delays [s] (default: 0 0.1 0.2 0.3 0.5 0.7 1.0)")
    study.add_argument("--corners", choices=("all", "nominal"), default="all",
                       help="the nominal point and the four box corners, or the nominal only")
    study.add_argument("--scenario", default="paper-delay", help="scenario (default: %(default)s)")
    study.add_argument("--controller", nargs="+", metavar="CONTROLLER",
                       help="controllers (default: pd pd+cdob pd+pdob pd+smith lqr+predictor)")
    add_field_option(study, "--start", "start", default=None,
                     what="start in steady-state cornering (the scenario's) or at rest (the blind bound is reported)")
    add_field_option(study, "--offset-m", "start_offset_m", default=None, metavar="D",
                     what="a lateral offset step: the car starts D m to the left", note=" (default: none)")
    add_field_option(study, "--host", "host", default="none", note=" (default: none)")
    add_field_option(study, "--plant", "plant", metavar="PLANT", what=PLANT_HELP + " (with --host sumo; default: nonlinear)")
    add_field_option(study, "--discretization", "discretization",
                     what="how the observers' nominal model and Q filters are discretised (default zoh, the paper's)")
    add_real_car_options(study)
    add_route_options(study)
    add_study_outputs(study, plot_help="write a PNG of RMS against delay", json_help="print the rows as JSON")
    return study


# ``dobdrive delay-study``: :func:`dobdrive.scenarios.studies.delay.run_delay_study_command`'s exit status
cmd_delay_study = progress_command("dobdrive.scenarios.studies.delay", "run_delay_study_command")
