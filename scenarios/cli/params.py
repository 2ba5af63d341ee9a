"""``dobdrive params``: vehicle parameter sets (the CLI layer: the sub-parser and :func:`cmd_params`; the sets
are :mod:`dobdrive.scenarios.vehicles`)."""

from __future__ import annotations

import argparse
import json

from dobdrive.scenarios.cli.options import finite_float
from dobdrive.scenarios.cli.parsing import Parser

__all__ = ["add_parser", "cmd_params"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``params`` and its sub-command ``show`` to the ``dobdrive`` parser's sub-parsers; return its parser."""
    params = subparsers.add_parser("params", help="vehicle parameter sets")
    params_sub = params.add_subparsers(dest="params_command", required=True, parser_class=Parser, metavar="PARAMS_COMMAND")
    show = params_sub.add_parser("show", help="print a parameter set and what follows from it")
    show.add_argument("name", metavar="NAME|FILE.toml", help="eq21, table1, or a TOML parameter file")
    show.add_argument("--speed-kmh", type=finite_float("speed_kmh"), help="speed for the yaw-rate gain (default: nominal)")
    show.add_argument("--json", action="store_true", help="print JSON")
    return params


def cmd_params(args) -> int:
    """``dobdrive params show``: a parameter set and what follows from it, as text or JSON; 0."""
    from dobdrive.scenarios.vehicles import describe_params

    text, data = describe_params(args.name, args.speed_kmh)
    print(json.dumps(data) if args.json else text)
    return 0
