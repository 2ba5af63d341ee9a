"""``dobdrive discretization-study``: Table II per discretisation of the observers' filters, and the DOB loop
against Ts (the CLI layer: the sub-parser and :func:`cmd_discretization_study`; the study is
:mod:`dobdrive.scenarios.studies.discretization`)."""

from __future__ import annotations

import argparse

from dobdrive.scenarios.cli.arguments import progress_command
from dobdrive.scenarios.cli.options import finite_float
from dobdrive.scenarios.cli.parsing import add_study_outputs

__all__ = ["add_parser", "cmd_discretization_study"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``discretization-study`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    dstudy = subparsers.add_parser("discretization-study",
                                   help="Table II per discretisation of the observers' filters, and the DOB loop against Ts")
    dstudy.add_argument("--methods", nargs="+", metavar="METHOD",
                        help="discretisations to compare: zoh tustin backward al-alaoui (default: all four)")
    dstudy.add_argument("--sample-times-ms", type=finite_float("sample_times_ms"), nargs="+", metavar="MS",
                        help="the sweep's sampling times [ms], each in [0.1, 100] (default: 1 2 5 10 20 50 70 100)")
    dstudy.add_argument("--scenario", default="paper-ellipse", help="Table II's scenario, its cases the corners "
                        "(default: %(default)s)")
    dstudy.add_argument("--crosswind-scenario", default="paper-crosswind",
                        help="the crosswind case, or 'none' (default: %(default)s)")
    dstudy.add_argument("--params", metavar="NAME|FILE.toml", help="vehicle parameter set (default: the scenario's)")
    dstudy.add_argument("--no-runs", action="store_true",
                        help="the sweep from the eigenvalues only (no 60 s runs at each Ts)")
    add_study_outputs(dstudy, plot_help="write a PNG of both results", json_help="print everything as JSON")
    return dstudy


# ``dobdrive discretization-study``: :func:`dobdrive.scenarios.studies.discretization.run_command`'s exit status
cmd_discretization_study = progress_command("dobdrive.scenarios.studies.discretization", "run_command")
