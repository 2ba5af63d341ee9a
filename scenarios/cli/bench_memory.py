"""A process's own peak resident memory (from ``wait4``), for ``dobdrive bench --only soak`` and the memory
tests: the command is started by a small helper that forks it, so no other process's memory counts."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time

__all__ = ["PEAK_RSS_HELPER", "peak_rss_command", "peak_rss"]


# A child's peak RSS as wait4 reports it starts from the memory of the process it was forked (or vforked) from:
# Linux keeps the larger of the two across exec.  So the command is started by a small helper that forks it
# (a copy of a few MB) and reports the child's own peak on its last stderr line.
PEAK_RSS_HELPER = ("import os, sys\n"
                   "pid = os.fork()\n"
                   "if pid == 0:\n"
                   "    os.execv(sys.argv[1], sys.argv[1:])\n"
                   "_, status, usage = os.wait4(pid, 0)\n"
                   "print(f'peak_rss_kb={usage.ru_maxrss}', file=sys.stderr)\n"
                   "sys.exit(os.waitstatus_to_exitcode(status))\n")


def peak_rss_command(command: list[str]) -> list[str]:
    """``command`` started by :data:`PEAK_RSS_HELPER` (``command[0]`` must be an executable path)."""
    return [sys.executable, "-S", "-c", PEAK_RSS_HELPER, shutil.which(command[0]) or command[0], *command[1:]]


def peak_rss(command: list[str], cwd: str) -> tuple[float, float, dict]:
    """Run ``command`` (a ``dobdrive ... --json``): its own peak resident memory [MB] (no other process counts),
    its wall time [s] and its JSON summary."""
    started = time.perf_counter()
    done = subprocess.run(peak_rss_command(command), cwd=cwd, capture_output=True, text=True)
    lines = done.stderr.strip().splitlines()
    if done.returncode != 0 or not lines or not lines[-1].startswith("peak_rss_kb="):
        tail = [line for line in lines if not line.startswith("peak_rss_kb=")][-1:] or [""]
        raise RuntimeError(f"bench: `{' '.join(command[-6:])}` exited {done.returncode}: {tail[0]}")
    return int(lines[-1].split("=", 1)[1]) / 1024.0, time.perf_counter() - started, json.loads(done.stdout)


