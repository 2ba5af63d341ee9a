"""The argument parser every ``dobdrive`` parser and sub-parser is (the CLI layer)."""

from __future__ import annotations

import argparse

from dobdrive.scenarios.cli.exits import UsageError

__all__ = ["Parser"]


class Parser(argparse.ArgumentParser):
    """argparse, but errors are one line and raise instead of printing usage, and no option may be abbreviated
    (``--dur 5`` is not ``--duration-s 5``): every parser and sub-parser is one of these."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(message)
