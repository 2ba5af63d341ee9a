"""``dobdrive figures``: the paper's Figures 8-19 and Table II as PNG files (the CLI layer: the sub-parser and
:func:`cmd_figures`; the figures are :mod:`dobdrive.scenarios.studies.paper_figures`)."""

from __future__ import annotations

import argparse

from dobdrive.scenarios.cli.arguments import progress_from_args
from dobdrive.scenarios.cli.options import add_field_option

__all__ = ["add_parser", "cmd_figures"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``figures`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    figures = subparsers.add_parser("figures", help="write the paper's Figures 8-19 and Table II as PNG files")
    figures.add_argument("--out", default="figures", help="folder (created; default: %(default)s)")
    add_field_option(figures, "--host", "host", default="none", note=" (default: none)")
    figures.add_argument("--no-progress", action="store_true", help="no progress output on stderr")
    return figures


def cmd_figures(args) -> int:
    """``dobdrive figures``: write every figure into ``--out`` (created), one path a line on stdout; 0."""
    from dobdrive.scenarios.studies.paper_figures import write_figures
    from dobdrive.scenarios.output.files import check_output_folder

    out = check_output_folder(args.out, "out", create=True)
    for path in write_figures(out, host=args.host, progress=progress_from_args(args)):
        print(path)
    return 0
