"""``dobdrive bench``: its sub-parser and :func:`cmd_bench` (the CLI layer; the measuring is
:mod:`dobdrive.scenarios.cli.bench`, imported when the command runs)."""

from __future__ import annotations

import argparse

from dobdrive.agent.choices import BENCH_PARTS
from dobdrive.scenarios.cli.arguments import progress_command
from dobdrive.scenarios.cli.options import int_at_least

__all__ = ["add_parser", "cmd_bench"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``bench`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    bench = subparsers.add_parser("bench", help="measure start-up, set-up, loop and sweep speed as ratios (medians, machine load)")
    bench.add_argument("--repeat", type=int_at_least("repeat", 1, 50), default=5,
                       help="interleaved repeats of each measurement, medians reported (default: %(default)s)")
    bench.add_argument("--quick", action="store_true", help="fewer, shorter measurements (a smoke test)")
    bench.add_argument("--only", nargs="+", metavar="PART",
                       choices=BENCH_PARTS,
                       help="measure only these parts")
    bench.add_argument("--soak-full", action="store_true",
                       help="soak: the day without SUMO and the SUMO traffic-loop for an hour (default: 1 h and 10 min)")
    bench.add_argument("--json", action="store_true", help="print every figure as JSON")
    bench.add_argument("--no-progress", action="store_true", help="no progress output on stderr")
    return bench


# ``dobdrive bench``: :func:`dobdrive.scenarios.cli.bench.run_bench`'s exit status
cmd_bench = progress_command("dobdrive.scenarios.cli.bench", "run_bench")
