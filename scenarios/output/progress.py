"""Progress on stderr for long jobs (``--no-progress`` turns it off; ``--json`` output stays clean on stdout)."""

from __future__ import annotations

import contextlib
import sys
import time

__all__ = ["Progress", "RunProgressSink", "stdout_to_stderr"]

RUN_BAR_AFTER_S = 2.0  # a run shows a progress bar once it has taken this long


def stdout_to_stderr(enabled: bool = True):
    """A context in which what Python code prints goes to stderr (``--json``: a controller that prints must not
    break the JSON on stdout); a no-op context when not ``enabled``."""
    return contextlib.redirect_stdout(sys.stderr) if enabled else contextlib.nullcontext()


class Progress:
    """Where progress goes: one-line notes and tqdm bars on stderr, or nothing."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = bool(enabled)

    def note(self, line: str) -> None:
        """One line on stderr, prefixed ``dobdrive:``."""
        if self.enabled:
            print(f"dobdrive: {line}", file=sys.stderr, flush=True)

    __call__ = note

    def bar(self, total: int, desc: str, unit: str = "run"):
        """A tqdm bar (or a silent stand-in) for ``total`` items."""
        if not self.enabled or total <= 0:
            return _Silent()
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True, leave=False)

    def run_sink(self, label: str):
        """An engine sink that shows a bar of simulated time for a run longer than a few seconds."""
        return RunProgressSink(label) if self.enabled else None


class _Silent:
    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


class RunProgressSink:
    """Shows the simulated time of a long run as a tqdm bar (appears after ``RUN_BAR_AFTER_S`` of wall time)."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.block = 100
        self._bar = None
        self._t0 = time.perf_counter()

    def start(self, case) -> None:
        self.block = max(1, int(round(0.5 / case.dt)))
        self._dt = case.dt
        self._t0 = time.perf_counter()

    def samples(self, trace, start: int, stop: int) -> None:
        if self._bar is None:
            if time.perf_counter() - self._t0 < RUN_BAR_AFTER_S:
                return
            from tqdm import tqdm

            self._bar = tqdm(total=round(trace.planned * self._dt, 2), desc=self.label, unit="sim s",
                             file=sys.stderr, dynamic_ncols=True, leave=False, bar_format=None)
            self._shown = 0.0
        shown = round(stop * self._dt, 2)
        self._bar.update(shown - self._shown)
        self._shown = shown

    def finish(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
