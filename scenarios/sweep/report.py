"""What a sweep found: the worst cases, the paper's PD+DOB / PD check, the summary (JSON or text), the figure.

The figure: one panel per controller, the RMS over the swept axes (a line or a heat map).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobdrive.agent.status import DIVERGED, RunStatus
from dobdrive.scenarios.output.plots import pyplot, save_png

__all__ = ["worst_cases", "dob_ratio_check", "sweep_summary", "print_report", "sweep_figure"]


# ---------------------------------------------------------------------------
# Summaries


def worst_cases(rows, controllers) -> dict:
    """Per controller: the stable row with the largest RMS, and the unstable and failed rows."""
    out = {}
    for name in controllers:
        mine = [r for r in rows if r["controller"] == name]
        stable = [r for r in mine if r["stable"] and r.get("rms_lateral_m") is not None]
        out[name] = {
            "runs": len(mine),
            "worst": max(stable, key=lambda r: r["rms_lateral_m"]) if stable else None,
            "unstable": [r for r in mine if r.get("status") in DIVERGED],
            "errors": [r for r in mine if r.get("status") in (RunStatus.ERROR, RunStatus.CONTROLLER_ERROR)],
        }
    return out


def dob_ratio_check(rows, limit: float = 0.55) -> dict | None:
    """PD+DOB / PD RMS at every case where PD is stable (the paper's claim: <= ``limit``)."""
    pd = {r["case_id"]: r for r in rows if r["controller"] == "pd"}
    dob = {r["case_id"]: r for r in rows if r["controller"] == "pd+dob"}
    if not pd or not dob:
        return None
    ratios, exceptions = [], []
    for cid, pd_row in pd.items():
        if not (pd_row["stable"] and pd_row.get("rms_lateral_m")) or cid not in dob:
            continue
        dob_row = dob[cid]
        if not dob_row["stable"] or dob_row.get("rms_lateral_m") is None:
            exceptions.append({"case_id": cid, "ratio": None, "reason": "PD+DOB unstable where PD is stable"})
            continue
        ratio = dob_row["rms_lateral_m"] / pd_row["rms_lateral_m"]
        ratios.append((ratio, cid))
        if ratio > limit:
            exceptions.append({"case_id": cid, "ratio": ratio, "reason": f"ratio above {limit:g}"})
    if not ratios:
        return {"cases": 0, "max_ratio": None, "exceptions": exceptions, "limit": limit}
    worst_ratio, worst_id = max(ratios)
    return {"cases": len(ratios), "max_ratio": worst_ratio, "max_ratio_case": worst_id,
            "min_ratio": min(ratios)[0], "exceptions": exceptions, "limit": limit}


def sweep_summary(spec, cases: list, outcome, worst: dict, ratio: dict | None, store, plot_path) -> dict:
    """The summary ``dobdrive sweep --json`` prints (without the rows).

    Parameters
    ----------
    spec : SweepSpec
    cases : list of dict
        Every case of the sweep.
    outcome : SweepOutcome
    worst, ratio : dict
        :func:`worst_cases` and :func:`dob_ratio_check` of the outcome's rows.
    store : ResultStore or None
    plot_path : Path or None
        Where the figure was written.
    """
    return {
        "cases": len(cases), "controllers": list(spec.controllers), "runs_total": len(cases) * len(spec.controllers),
        "ran": outcome.ran, "resumed_rows": outcome.skipped, "rows": len(outcome.rows),
        "interrupted": outcome.interrupted, "backend": outcome.backend, "workers": outcome.workers,
        "batched_runs": outcome.batched, "wall_s": outcome.wall_s, "runs_per_s": outcome.runs_per_s,
        "steady_runs_per_s": outcome.steady_runs_per_s,
        "worst": {name: w["worst"] for name, w in worst.items()},
        "unstable": {name: len(w["unstable"]) for name, w in worst.items()},
        "errors": {name: len(w["errors"]) for name, w in worst.items()},
        "dob_ratio": ratio, "out": str(store.out) if store else None,
        "plot": str(plot_path) if plot_path else None,
    }


# ---------------------------------------------------------------------------
# The text report


def _fmt(value) -> str:
    from dobdrive.scenarios.api import fmt_m

    return fmt_m(value)


def _where(outcome, cluster: str | None) -> str:
    """Where the runs ran: the cluster, the local workers, the batch in this process."""
    if cluster:
        return f"the Dask cluster at {cluster} ({outcome.workers} workers)"
    if not outcome.workers:
        return "this process, as one vectorised batch"
    where = f"{outcome.workers} local worker process(es)"
    if outcome.batched:
        where += f", {outcome.batched} runs as one vectorised batch in this process"
    return where


def _controller_lines(name: str, w: dict, parameters: list[str]) -> list[str]:
    """A controller's worst stable run, its counts, and up to three of its unstable or failed runs."""
    row = w["worst"]
    counts = f"{len(w['unstable'])} unstable, {len(w['errors'])} failed of {w['runs']}"
    if row:
        at = ", ".join(f"{p}={row[p]:g}" for p in parameters)
        lines = [f"  {name:<8} worst RMS {_fmt(row['rms_lateral_m'])} (max {_fmt(row['max_lateral_m'])}) at {at}; "
                 f"{counts}"]
    else:
        lines = [f"  {name:<8} no stable run; {counts}"]
    for bad in (w["unstable"] + w["errors"])[:3]:
        at = ", ".join(f"{p}={bad[p]:g}" for p in parameters)
        lines.append(f"           {bad.get('error') or bad.get('event') or bad.get('status')} at {at}")
    return lines


def _ratio_line(ratio: dict) -> str:
    """The paper's claim, PD+DOB / PD <= the limit, over the cases where PD is stable."""
    if ratio["max_ratio"] is None:
        return "  PD+DOB / PD: PD is stable at no case; the paper's claim cannot be checked"
    verdict = "holds" if not ratio["exceptions"] else f"does NOT hold at {len(ratio['exceptions'])} case(s)"
    return (f"  PD+DOB / PD: {ratio['min_ratio']:.2f}-{ratio['max_ratio']:.2f} over the {ratio['cases']} cases where "
            f"PD is stable (paper's claim <= {ratio['limit']:g} {verdict})")


def print_report(name: str, spec, outcome, worst: dict, summary: dict, cluster: str | None) -> None:
    """The text summary of ``dobdrive sweep`` on stdout.

    Parameters
    ----------
    name : str
        The base scenario's name.
    spec : SweepSpec
    outcome : SweepOutcome
    worst : dict
        :func:`worst_cases` of the outcome's rows.
    summary : dict
        :func:`sweep_summary` of the sweep.
    cluster : str or None
        The Dask scheduler's address if the sweep ran there.
    """
    steady = f" ({outcome.steady_runs_per_s:.1f} runs/s once the workers were up)" if outcome.steady_runs_per_s else ""
    print(f"sweep {name}: {summary['cases']} cases x {len(spec.controllers)} controllers; ran {outcome.ran}"
          + (f", {outcome.skipped} already done" if outcome.skipped else "")
          + f" in {outcome.wall_s:.3g} s on {_where(outcome, cluster)}: {outcome.runs_per_s:.4g} runs/s{steady}")
    for controller, w in worst.items():
        for line in _controller_lines(controller, w, spec.parameters):
            print(line)
    if summary["dob_ratio"]:
        print(_ratio_line(summary["dob_ratio"]))
    if summary["out"]:
        print(f"  results: {summary['out']} ({summary['rows']} rows)")
    if summary["plot"]:
        print(f"  plot: {summary['plot']}")


# ---------------------------------------------------------------------------
# The figure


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
            _line_panel(ax, good, bad, params[0])
        else:
            _map_panel(fig, ax, spec, mine, good, bad, (vmin, vmax))
        ax.set_title(f"{name}: {len(good)} stable of {len(mine)}")
    fig.suptitle(f"sweep of {spec.scenario}" + (" (worst over further parameters)" if len(params) > 2 else ""))
    fig.tight_layout()
    save_png(fig, Path(path))
    return Path(path)


def _line_panel(ax, good: list, bad: list, param: str) -> None:
    """One parameter: the RMS of the stable runs against it, a red line at each unstable or failed run."""
    xs = [r[param] for r in good]
    ax.plot(sorted(xs), [r["rms_lateral_m"] for r in sorted(good, key=lambda r: r[param])], "o-")
    for r in bad:
        ax.axvline(r[param], color="red", lw=0.8)
    ax.set_xlabel(param)
    ax.set_ylabel("RMS lateral deviation [m]")


def _map_panel(fig, ax, spec, mine: list, good: list, bad: list, limits: tuple[float, float]) -> None:
    """Two or more parameters: the RMS over the two leading ones (a heat map of a grid, a scatter of samples)."""
    px, py = spec.parameters[0], spec.parameters[1]
    vmin, vmax = limits
    if spec.grid:
        image = _grid_image(ax, mine, good, px, py, limits)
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


def _grid_image(ax, mine: list, good: list, px: str, py: str, limits: tuple[float, float]):
    """A grid's heat map, cells at the grid values; more than two parameters: the worst over the others."""
    xv = sorted({r[px] for r in mine})
    yv = sorted({r[py] for r in mine})
    grid = np.full((len(yv), len(xv)), np.nan)
    for r in good:
        j, i = xv.index(r[px]), yv.index(r[py])
        grid[i, j] = np.nanmax([grid[i, j], r["rms_lateral_m"]])
    return ax.pcolormesh(_edges(xv), _edges(yv), grid, vmin=limits[0], vmax=limits[1], cmap="viridis", shading="flat")


def _edges(values):
    values = np.asarray(values, dtype=float)
    if values.size == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mids = (values[1:] + values[:-1]) / 2.0
    return np.concatenate([[2 * values[0] - mids[0]], mids, [2 * values[-1] - mids[-1]]])
