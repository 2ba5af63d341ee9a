"""``dobdrive realism-study``: controllers on a car that gets more real part by part (the CLI layer: the
sub-parser and :func:`cmd_realism_study`; the study is :mod:`dobdrive.scenarios.studies.realism`)."""

from __future__ import annotations

import argparse
import os

from dobdrive.agent.choices import HOSTS, START_MODES
from dobdrive.scenarios.cli.arguments import progress_from_args
from dobdrive.scenarios.cli.options import int_at_least

__all__ = ["add_parser", "cmd_realism_study"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``realism-study`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    real = subparsers.add_parser("realism-study", help="controllers on a car that gets more real part by part")
    real.add_argument("--controller", nargs="+", metavar="CONTROLLER",
                      help="controllers (default: the built-ins and the designed PD, PD+DOB)")
    real.add_argument("--scenario", default="paper-ellipse", help="whose cases are the corners (default: %(default)s)")
    real.add_argument("--rungs", nargs="+", metavar="RUNG", help="a part of the ladder (default: all seven)")
    real.add_argument("--start", choices=START_MODES, help="start (default: the scenario's)")
    real.add_argument("--host", choices=HOSTS, help="simulation host (default: the scenario's)")
    real.add_argument("--workers", type=int_at_least("workers", 1, 64), default=min(2, os.cpu_count() or 1),
                      help="processes (default: 2, or 1 on one core)")
    real.add_argument("--plot", metavar="FILE.png", help="write a PNG of controllers x rungs")
    real.add_argument("--json", action="store_true", help="print the rows as JSON")
    real.add_argument("--no-progress", action="store_true", help="no progress output on stderr")
    return real


def cmd_realism_study(args) -> int:
    """``dobdrive realism-study``: :func:`dobdrive.scenarios.studies.realism.run_command`'s exit status."""
    from dobdrive.scenarios.studies.realism import run_command

    return run_command(args, progress_from_args(args))
