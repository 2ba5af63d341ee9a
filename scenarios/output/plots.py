"""Plot helpers every figure uses: matplotlib on its Agg backend, figures written atomically as PNG.

Plotting lives in the rooms that draw (studies, sweep reports), never in the model modules.
"""

from __future__ import annotations

from pathlib import Path

from dobdrive.scenarios.output.files import write_atomically

__all__ = ["pyplot", "save_png"]


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path: Path) -> None:
    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    pyplot().close(fig)
