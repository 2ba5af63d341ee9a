"""``dobdrive sweep``: a grid or Monte Carlo sweep over scenario parameters (the CLI layer: the sub-parser and
:func:`cmd_sweep`; the sweep is :mod:`dobdrive.scenarios.sweep`)."""

from __future__ import annotations

import argparse

from dobdrive.agent.choices import BATCH_MODES
from dobdrive.scenarios.cli.arguments import controller_options
from dobdrive.scenarios.cli.exits import EXIT_INTERRUPTED, interrupted_status
from dobdrive.scenarios.cli.options import (PLANT_HELP, add_field_option, add_real_car_options, add_route_options,
                                            int_at_least)

__all__ = ["add_parser", "cmd_sweep"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``sweep`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    sw = subparsers.add_parser("sweep", help="grid or Monte Carlo sweep over scenario parameters, on all cores or a Dask cluster")
    sw.add_argument("--scenario", default="paper-ellipse", help="scenario name or .toml path (default: %(default)s)")
    sw.add_argument("--controller", nargs="+", metavar="CONTROLLER", default=["pd", "pd+dob"],
                    help="controllers, each run on every case (default: pd pd+dob)")
    sw.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                    help="an option for the controllers (VALUE a TOML scalar; repeatable)")
    sw.add_argument("--grid", nargs="+", metavar="NAME=MIN:MAX:N", help="grid axes, e.g. speed_kmh=50:90:9 mass_kg=1600:3200:9")
    sw.add_argument("--samples", type=int_at_least("samples", 0), default=0,
                    help="Monte Carlo: number of cases (a sweep holds at most 100,000)")
    sw.add_argument("--seed", type=int_at_least("seed", 0), default=0, help="Monte Carlo seed (default: %(default)s)")
    sw.add_argument("--ranges", nargs="+", metavar="NAME=MIN:MAX", help="Monte Carlo: uniform ranges")
    sw.add_argument("--params", metavar="NAME|FILE.toml", help="vehicle parameter set (default: the scenario's)")
    add_field_option(sw, "--pd-form", "pd_form")
    add_field_option(sw, "--kp", "kp")
    add_field_option(sw, "--kd", "kd")
    add_field_option(sw, "--discretization", "discretization")
    add_field_option(sw, "--duration-s", "duration_s", what="simulated time per case")
    add_field_option(sw, "--host", "host", note=" (default: the scenario's)")
    add_field_option(sw, "--plant", "plant", metavar="PLANT", what=PLANT_HELP)
    add_real_car_options(sw)
    add_route_options(sw)
    sw.add_argument("--workers", type=int_at_least("workers", 1), metavar="K",
                    help="local worker processes (default: the number of cores; at most 4 x the cores)")
    sw.add_argument("--batch", choices=BATCH_MODES, default="auto",
                    help="auto: linear time-invariant cases run as one vectorised batch; off: every case by the engine")
    sw.add_argument("--cluster", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (e.g. tcp://10.0.0.5:8786)")
    sw.add_argument("--out", metavar="FILE", help="results file, .parquet or .csv (written in chunks as runs finish)")
    sw.add_argument("--resume", action="store_true", help="finish an interrupted sweep: run only the missing rows")
    sw.add_argument("--force", action="store_true", help="replace an existing results file")
    sw.add_argument("--plot", metavar="FILE.png", help="heat map of RMS over the two leading parameters")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--json", action="store_true", help="print the summary (and the rows without --out) as JSON")
    return sw


def cmd_sweep(args) -> int:
    """``dobdrive sweep``: the sweep's exit status (an interrupt's is 130 after Ctrl-C, 143 after SIGTERM)."""
    from dobdrive.scenarios.sweep import run_sweep_command

    code = run_sweep_command(args, controller_options(args))
    return interrupted_status() if code == EXIT_INTERRUPTED else code
