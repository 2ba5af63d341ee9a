"""``dobdrive view``: open a recording in the rerun viewer, serve it with ``--web``, or draw it into a PNG
(the CLI layer: the sub-parser and :func:`cmd_view`; the recordings are :mod:`dobdrive.scenarios.output.recording`)."""

from __future__ import annotations

import argparse

from dobdrive.agent.errors import RecordingError, ScenarioError
from dobdrive.scenarios.cli.options import add_web_options
from dobdrive.scenarios.cli.viewer import has_display, serve_until_interrupted, shell_quote, web_ports

__all__ = ["add_parser", "cmd_view"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``view`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    view = subparsers.add_parser("view", help="open a recording in the rerun viewer (or draw it into a PNG)")
    view.add_argument("file", help="a .rrd recording")
    view.add_argument("--png", metavar="FILE.png",
                      help="no viewer: draw what the recording holds into a PNG (the headless preview)")
    add_web_options(view)
    return view


def cmd_view(args) -> int:
    """``dobdrive view``: the viewer's exit status, 0 after ``--png``, or the serving's status with ``--web``.

    Raises
    ------
    ScenarioError
        ``--png`` and ``--web`` together.
    RecordingError
        No recording at the path, or no display for the native viewer.
    """
    import subprocess

    from dobdrive.scenarios.output.files import check_writable
    from dobdrive.scenarios.output.recording import (
        _viewer_binary,
        check_recording,
        free_port,
        render_preview,
    )

    png = check_writable(args.png, "png", suffixes=(".png",)) if args.png else None
    if png and args.web:
        raise ScenarioError("web: --web serves the recording to a browser, --png draws it into a file; give one of them")
    check_recording(args.file)
    address = web_ports(args)
    if address:
        from dobdrive.scenarios.output.run_outputs import announce_web
        from dobdrive.scenarios.output.recording import serve_web

        server = serve_web(*address, recording=args.file)
        announce_web(address)
        return serve_until_interrupted(server, address, f"{args.file} is in the viewer")
    if png:
        print(render_preview(args.file, png))
        return 0
    if not has_display():
        raise RecordingError(f"view: no display (DISPLAY is not set); draw the recording instead: "
                             f"dobdrive view {shell_quote(args.file)} --png out.png")
    return subprocess.call([_viewer_binary(), "--bind", "127.0.0.1", "--port", str(free_port()), str(args.file)])
