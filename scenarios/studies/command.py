"""What the study commands (``dobdrive delay-study``, ``dobdrive realism-study``) share: their runs under a
progress bar, and what they print when Ctrl-C or SIGTERM stops them."""

from __future__ import annotations

from dobdrive.agent.errors import RunInterrupted
from dobdrive.scenarios.output.progress import stdout_to_stderr

__all__ = ["study_rows"]


def study_rows(study, total: int, label: str, progress, as_json: bool, table) -> list[dict]:
    """The rows of ``study(on_result)``, run under a progress bar of ``total`` runs.

    Parameters
    ----------
    study : callable
        ``study(on_result) -> rows``: calls ``on_result(row)`` after each run and raises
        :class:`dobdrive.agent.errors.RunInterrupted` (``partial``: the rows that finished) when stopped.
    total : int
        How many runs the study makes (the bar's length).
    label : str
        The bar's name (the command's).
    progress : dobdrive.scenarios.output.progress.Progress
        Where the bar goes.
    as_json : bool
        ``--json``: what the runs print goes to stderr, and the rows that finished are printed as JSON.
    table : callable
        ``table(rows) -> str``: the text table of the rows that finished (without ``--json``).

    Returns
    -------
    list of dict
        Every row, when the study ran to its end.

    Raises
    ------
    RunInterrupted
        When the study was stopped: after the rows that finished are printed; its note says how many of
        ``total`` did.
    """
    interrupted = False
    with progress.bar(total, label) as bar, stdout_to_stderr(as_json):
        try:
            rows = study(lambda row: bar.update(1))
        except RunInterrupted as stop:
            rows, interrupted = stop.partial or [], True
    if interrupted:  # what finished is printed, then the command line says "interrupted"
        if rows:
            import json

            print(json.dumps(rows) if as_json else table(rows))
        raise RunInterrupted(note=f"{len(rows)} of {total} runs finished" + (" (printed above)" if rows else ""))
    return rows
