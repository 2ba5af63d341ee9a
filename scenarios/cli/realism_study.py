"""``dobdrive realism-study``: controllers on a car that gets more real part by part (the CLI layer: the
sub-parser and :func:`cmd_realism_study`; the study is :mod:`dobdrive.scenarios.studies.realism`)."""

from __future__ import annotations

import argparse
import os

from dobdrive.scenarios.cli.arguments import progress_command
from dobdrive.scenarios.cli.options import add_field_option, int_at_least
from dobdrive.scenarios.cli.parsing import add_study_outputs

__all__ = ["add_parser", "cmd_realism_study"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``realism-study`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    real = subparsers.add_parser("realism-study", help="controllers on a car that gets more real part by part")
    real.add_argument("--controller", nargs="+", metavar="CONTROLLER",
                      help="controllers (default: the built-ins and the designed PD, PD+DOB)")
    real.add_argument("--scenario", default="paper-ellipse", help="whose cases are the corners (default: %(default)s)")
    real.add_argument("--rungs", nargs="+", metavar="RUNG", help="a part of the ladder (default: all seven)")
    add_field_option(real, "--start", "start", note=" (default: the scenario's)")
    add_field_option(real, "--host", "host", note=" (default: the scenario's)")
    real.add_argument("--workers", type=int_at_least("workers", 1, 64), default=min(2, os.cpu_count() or 1),
                      help="processes (default: 2, or 1 on one core)")
    add_study_outputs(real, plot_help="write a PNG of controllers x rungs", json_help="print the rows as JSON")
    return real


# ``dobdrive realism-study``: :func:`dobdrive.scenarios.studies.realism.run_command`'s exit status
cmd_realism_study = progress_command("dobdrive.scenarios.studies.realism", "run_command")
