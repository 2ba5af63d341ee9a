"""The ``dobdrive`` command line: a thin layer over the Python API (:mod:`dobdrive.scenarios.api` and the studies).

Bad input ends with one line ``dobdrive: error: FIELD: ...`` on stderr and exit
status 2, never a traceback.  Ctrl-C ends with status 130 and SIGTERM with 143,
both leaving every output intact and no temporary file behind.  A run that
diverges is a result (status 0); one whose controller raised ends with status 1.
An output that fails once the runs went (a full disk under a recording or a
trace file, a viewer that cannot be reached) is one line after the printed
results, and status 3.  Nothing heavy is imported before the subcommand needs it.

Each command is a module of this package that holds its sub-parser (``add_parser``) and its ``cmd_*``
(``run``, ``table2``, ...; ``bench_command`` for ``bench``); this one assembles the parser, dispatches to the
command, and turns errors and interrupts into the exit statuses of :mod:`dobdrive.scenarios.cli.exits`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from dobdrive.agent.errors import DobdriveError, OutputError
from dobdrive.scenarios.cli.bench_command import add_parser as _add_bench, cmd_bench
from dobdrive.scenarios.cli.delay_study import add_parser as _add_delay_study, cmd_delay_study
from dobdrive.scenarios.cli.design import add_parser as _add_design, cmd_design
from dobdrive.scenarios.cli.discretization_study import (add_parser as _add_discretization_study,
                                                         cmd_discretization_study)
from dobdrive.scenarios.cli.discretize import add_parser as _add_discretize, cmd_discretize
from dobdrive.scenarios.cli.exits import EXIT_BAD_INPUT, EXIT_OUTPUT_FAILED, UsageError, interrupted_status, on_sigterm
from dobdrive.scenarios.cli.figures import add_parser as _add_figures, cmd_figures
from dobdrive.scenarios.cli.net import add_parser as _add_net, cmd_net
from dobdrive.scenarios.cli.params import add_parser as _add_params, cmd_params
from dobdrive.scenarios.cli.parsing import Parser
from dobdrive.scenarios.cli.realism_study import add_parser as _add_realism_study, cmd_realism_study
from dobdrive.scenarios.cli.run import add_parser as _add_run, cmd_run
from dobdrive.scenarios.cli.sweep import add_parser as _add_sweep, cmd_sweep
from dobdrive.scenarios.cli.table2 import add_parser as _add_table2, cmd_table2
from dobdrive.scenarios.cli.view import add_parser as _add_view, cmd_view

# re-exported: the names code imported from here before each command had its module
from dobdrive.scenarios.cli.design import MAX_FREQUENCIES  # noqa: F401
from dobdrive.scenarios.cli.exits import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated  # noqa: F401
from dobdrive.scenarios.cli.viewer import serve_until_interrupted, shell_quote, web_ports  # noqa: F401

_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
# the commands' sub-parsers, in the order ``dobdrive --help`` lists them
_ADD_PARSERS = (_add_run, _add_table2, _add_figures, _add_view, _add_net, _add_discretize, _add_delay_study,
                _add_realism_study, _add_discretization_study, _add_design, _add_sweep, _add_bench, _add_params)


def _build_parser() -> argparse.ArgumentParser:
    """The ``dobdrive`` parser: ``--version`` and each command's sub-parser, added by the command's module."""
    parser = Parser(prog="dobdrive", description="Digital PD + DOB/CDOB path following (Wang & Guvenc), "
                                                 "with SUMO hosting the ego.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=Parser, metavar="COMMAND")
    for add_parser in _ADD_PARSERS:
        add_parser(sub)
    return parser


COMMANDS = {"run": cmd_run, "view": cmd_view, "figures": cmd_figures, "table2": cmd_table2,
            "discretize": cmd_discretize, "bench": cmd_bench, "delay-study": cmd_delay_study, "net": cmd_net,
            "design": cmd_design, "sweep": cmd_sweep, "params": cmd_params,
            "discretization-study": cmd_discretization_study, "realism-study": cmd_realism_study}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("dobdrive")
    except PackageNotFoundError:
        return "unknown (not installed)"


def main(argv=None) -> int:
    """Entry point of the ``dobdrive`` console script."""
    status = _main(argv)
    if argv is None:  # the program itself (not a call from Python): what is left is the interpreter's shutdown
        _leave_at_the_next_interrupt()
    recording = sys.modules.get("dobdrive.scenarios.output.recording")
    if recording is not None and recording.abandoned_streams():  # rerun would wait at exit for a server that
        sys.stdout.flush()  # stopped answering, as long as it lives: everything is written, so end now
        sys.stderr.flush()
        os._exit(status)
    return status


def _leave_at_the_next_interrupt() -> None:
    """Everything is written and the status known; the interpreter's shutdown is left (rerun's exit hook flushes
    its global state there).  An interrupt landing in it (Ctrl-C or SIGTERM, again and again) would be raised
    inside that hook and printed as a traceback: instead the process ends at once, its output flushed, with
    the interrupt's status (130, 143)."""
    if not threading_is_main():
        return

    def leave(signum, frame) -> None:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a reader gone, a stream closed: leaving anyway
                pass
        os._exit(128 + signum)

    signal.signal(signal.SIGTERM, leave)
    signal.signal(signal.SIGINT, leave)


def _main(argv=None) -> int:
    """Parse the command line and run the command; every error and interrupt becomes its exit status."""
    _prepare_process()
    parser = _build_parser()
    try:
        return _dispatch(parser.parse_args(_dash_values(sys.argv[1:] if argv is None else list(argv))))
    except (UsageError, DobdriveError) as exc:
        return _bad_input(exc)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM (Terminated) or a command's RunInterrupted with its note
        note = getattr(exc, "note", "")
        print(f"dobdrive: interrupted{': ' + note if note else ''}", file=sys.stderr)
        return interrupted_status()
    except BrokenPipeError:  # the reader went away (| head): not an error
        return _reader_gone()
    except OutputError as exc:  # an output failed after the runs (their results are printed): not bad input
        print(f"dobdrive: {exc}", file=sys.stderr)
        return EXIT_OUTPUT_FAILED
    except OSError as exc:  # an output that cannot be written, a file that cannot be read
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"dobdrive: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _prepare_process() -> None:
    """What the process needs before any command: one BLAS thread, rerun's log off, SIGTERM as an interrupt."""
    for key in _BLAS_THREADS:  # small linear algebra: threads cost more than they bring (set before numpy loads)
        os.environ.setdefault(key, "1")
    os.environ.setdefault("RUST_LOG", "off")  # rerun's own log lines (a full disk, a lost viewer): ours say it once
    if threading_is_main():
        signal.signal(signal.SIGTERM, on_sigterm)
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # a shell's background job: an interrupt is still one
            signal.signal(signal.SIGINT, signal.default_int_handler)


def _dispatch(args) -> int:
    """``--version``, or the command's exit status; no command is bad input."""
    if args.version:
        print(f"dobdrive {_version()}")
        return 0
    if not args.command:
        raise UsageError("command: give a command (run, table2, ...; dobdrive --help lists them)")
    return COMMANDS[args.command](args)


def _bad_input(exc: Exception) -> int:
    """Bad input as one line on stderr (and the details it carries, if any): exit status 2."""
    message = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
    print(f"dobdrive: error: {message}", file=sys.stderr)
    if getattr(exc, "details", ""):  # the user's own code's traceback; the edges a route may use
        print(exc.details.rstrip(), file=sys.stderr)
    return EXIT_BAD_INPUT


def _reader_gone() -> int:
    """The reader of stdout went away (``| head``): not an error, and no second BrokenPipeError at exit."""
    try:
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - no second BrokenPipeError at exit
    except OSError:
        pass
    return 0


_DASH_VALUE_OPTIONS = ("--route",)  # their value may start with "-" (netconvert's edge ids: -0#1)


def _dash_values(argv: list[str]) -> list[str]:
    """``--route -0#0,-0#1`` as ``--route=-0#0,-0#1``: argparse would take the value for an option."""
    out = []
    i = 0
    while i < len(argv):
        if argv[i] in _DASH_VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and not argv[i + 1].startswith("--"):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def threading_is_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
