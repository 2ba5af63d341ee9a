"""The picture of a sweep: one panel per controller, the RMS over the swept axes (a line or a heat map)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobdrive.scenarios.output.plots import pyplot, save_png

__all__ = ["sweep_figure"]


def sweep_figure(rows, spec, path: Path) -> Path:
    """RMS over the sweep's two leading parameters, one panel per controller; unstable cases marked x.


    A grid is drawn as a heat map (cells at the grid values); Monte Carlo samples
    as a scatter coloured by RMS.  One parameter: RMS against it.
    """
    plt = pyplot()
    params = spec.parameters
    controllers = list(spec.controllers)
    fig, axes = plt.subplots(1, len(controllers), figsize=(5.2 * len(controllers), 4.4), squeeze=False)
    rms_all = [r["rms_lateral_m"] for r in rows if r.get("rms_lateral_m") is not None]
    vmin, vmax = (min(rms_all), max(rms_all)) if rms_all else (0.0, 1.0)
    for ax, name in zip(axes[0], controllers):
        mine = [r for r in rows if r["controller"] == name]
        bad = [r for r in mine if r.get("rms_lateral_m") is None]
        good = [r for r in mine if r.get("rms_lateral_m") is not None]
        if len(params) == 1:
            xs = [r[params[0]] for r in good]
            ax.plot(sorted(xs), [r["rms_lateral_m"] for r in sorted(good, key=lambda r: r[params[0]])], "o-")
            for r in bad:
                ax.axvline(r[params[0]], color="red", lw=0.8)
            ax.set_xlabel(params[0])
            ax.set_ylabel("RMS lateral deviation [m]")
        else:
            px, py = params[0], params[1]
            image = None
            if spec.grid:
                xv = sorted({r[px] for r in mine})
                yv = sorted({r[py] for r in mine})
                grid = np.full((len(yv), len(xv)), np.nan)
                for r in good:  # more than two parameters: the worst over the others
                    j, i = xv.index(r[px]), yv.index(r[py])
                    grid[i, j] = np.nanmax([grid[i, j], r["rms_lateral_m"]])
                image = ax.pcolormesh(_edges(xv), _edges(yv), grid, vmin=vmin, vmax=vmax, cmap="viridis", shading="flat")
            else:
                image = ax.scatter([r[px] for r in good], [r[py] for r in good], c=[r["rms_lateral_m"] for r in good],
                                   vmin=vmin, vmax=vmax, cmap="viridis", s=18)
            if bad:
                ax.plot([r[px] for r in bad], [r[py] for r in bad], "x", color="red", ms=8, mew=2,
                        label=f"unstable / failed ({len(bad)})")
                ax.legend(fontsize=8, loc="upper left")
            if image is not None:
                fig.colorbar(image, ax=ax, label="RMS lateral deviation [m]")
            ax.set_xlabel(px)
            ax.set_ylabel(py)
        ax.set_title(f"{name}: {len(good)} stable of {len(mine)}")
    fig.suptitle(f"sweep of {spec.scenario}" + (" (worst over further parameters)" if len(params) > 2 else ""))
    fig.tight_layout()
    save_png(fig, Path(path))
    return Path(path)


def _edges(values):
    values = np.asarray(values, dtype=float)
    if values.size == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mids = (values[1:] + values[:-1]) / 2.0
    return np.concatenate([[2 * values[0] - mids[0]], mids, [2 * values[-1] - mids[-1]]])
