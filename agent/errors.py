"""The project's exceptions, in one module.

Every error that means *bad input* derives from :class:`DobdriveError`; its
message is one line that names the field and, where there is one, the allowed
range.  The command line turns exactly these into ``dobdrive: error: ...`` and
exit status 2.  Anything else (a ``ValueError`` from a bug, say) is not taken
for bad input: it surfaces with its traceback.
"""

from __future__ import annotations

__all__ = [
    "DobdriveError",
    "InputError",
    "ScenarioError",
    "ParamsError",
    "ControllerSpecError",
    "ControllerBuildError",
    "DesignError",
    "NetworkError",
    "SumoError",
    "RecordingError",
    "OutputError",
    "RunInterrupted",
    "given",
]


class DobdriveError(Exception):
    """Bad input: a one-line message naming the field (exit status 2 on the command line).

    ``details``: more lines the command line prints after the message (what there is to choose from).
    """

    def __init__(self, message: str = "", details: str = "") -> None:
        super().__init__(message)
        self.details = details


class InputError(DobdriveError, ValueError):
    """A value out of its documented range (a model, filter or path argument).

    Also a :class:`ValueError`, as python-control's errors subclass the built-ins: ``except ValueError``
    in a user's script catches it.
    """


class ScenarioError(InputError):
    """Invalid scenario content or override."""


class ParamsError(InputError):
    """An invalid vehicle parameter set (a missing, negative or unknown field)."""


class ControllerSpecError(InputError):
    """A controller that cannot be found, imported or given its options."""


class ControllerBuildError(DobdriveError):
    """A user controller raised while it was imported or built; ``details`` holds its traceback."""

    def __init__(self, message: str, details: str = "") -> None:
        super().__init__(message)
        self.details = details


class DesignError(InputError):
    """Bad input to the parameter-space design."""


class NetworkError(DobdriveError):
    """A SUMO network that cannot be built, read or used (missing netconvert, stale or broken files)."""


class SumoError(DobdriveError):
    """SUMO refused something (a route, a lane, a start)."""


class RecordingError(DobdriveError):
    """A file that is not a readable rerun recording, or a viewer that cannot be shown."""


class OutputError(Exception):
    """An output that failed *after* the runs started (a full disk, a viewer that stopped taking the stream):
    not bad input; the results are kept and printed, the command ends with its own status."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a command of several runs: ``partial`` holds what finished (rows, results).

    A ``KeyboardInterrupt``, so that whatever does not catch it still stops as Ctrl-C stops it.
    """

    def __init__(self, partial=None, note: str = "") -> None:
        super().__init__()
        self.partial = partial
        self.note = note  # what the command line adds to its "interrupted" line ("3 of 8 runs finished ...")


def given(value) -> str:
    """A value in a message as the user gave it: the shortest text that reads back as the same number
    (``100000.01``, not ``100000``; ``1e-100``; ``5`` for 5.0), anything else as ``str``."""
    if isinstance(value, float):
        if value.is_integer() and abs(value) < 1e16:
            return str(int(value))
        return repr(value)
    return str(value)
