"""The argument parser every ``dobdrive`` parser and sub-parser is, and the outputs the study commands share
(the CLI layer)."""

from __future__ import annotations

import argparse

from dobdrive.scenarios.cli.exits import UsageError

__all__ = ["Parser", "add_study_outputs"]


class Parser(argparse.ArgumentParser):
    """argparse, but errors are one line and raise instead of printing usage, and no option may be abbreviated
    (``--dur 5`` is not ``--duration-s 5``): every parser and sub-parser is one of these."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(message)


def add_study_outputs(parser: argparse.ArgumentParser, plot_help: str, json_help: str) -> None:
    """Add the outputs a study command offers, in this order: ``--plot FILE.png``, ``--json``, ``--no-progress``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The study command's parser.
    plot_help, json_help : str
        What ``--plot`` draws and what ``--json`` prints, for the help.
    """
    parser.add_argument("--plot", metavar="FILE.png", help=plot_help)
    parser.add_argument("--json", action="store_true", help=json_help)
    parser.add_argument("--no-progress", action="store_true", help="no progress output on stderr")
