"""The exit statuses of the ``dobdrive`` command, and how an interrupt becomes one (the CLI layer).

Bad input is status 2 (:class:`UsageError` from the parser, or a :class:`~dobdrive.agent.errors.DobdriveError`),
a controller that raised 1, an output that failed once the runs went 3, Ctrl-C 130 and SIGTERM 143.
"""

from __future__ import annotations

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_OUTPUT_FAILED = 3  # the results are printed, but an output failed (a full disk, a viewer not reached)
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
_TERMINATED = {"flag": False}

__all__ = ["EXIT_FAILED", "EXIT_BAD_INPUT", "EXIT_OUTPUT_FAILED", "EXIT_INTERRUPTED", "EXIT_TERMINATED",
           "UsageError", "Terminated", "on_sigterm", "interrupted_status"]


class UsageError(Exception):
    """Bad command-line input (exit status 2)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C (the run stops cleanly, outputs stay intact), exit status 143."""


def on_sigterm(signum, frame):  # noqa: ARG001 - signal handler signature
    """The SIGTERM handler: remember that the interrupt was a SIGTERM, then stop the command like Ctrl-C.

    Raises
    ------
    Terminated
        Always.
    """
    _TERMINATED["flag"] = True
    raise Terminated()


def interrupted_status() -> int:
    """The exit status of an interrupted command: 143 after a SIGTERM, 130 after Ctrl-C."""
    return EXIT_TERMINATED if _TERMINATED["flag"] else EXIT_INTERRUPTED
