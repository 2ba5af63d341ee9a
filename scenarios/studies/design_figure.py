"""The picture of a robust design (``dobdrive design``): the gain region over the uncertainty box, the
chosen and suggested gains, and the comparison with the design that ignores the actuator."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobdrive.scenarios.output.plots import pyplot, save_png

__all__ = ["design_figure"]


def design_figure(result, point, suggested, path: Path, without=None, relaxed=None) -> Path:
    """Figures 8-10 equivalents of a parameter-space design, one PNG with three panels.


    Left (Fig. 8): the (kd, kp) plane with every plant's stability, phase-margin
    and mixed-sensitivity boundaries, the admissible region filled, the checked
    point and the suggested one.  Middle (Fig. 9): the loop's Bode plot at the
    checked point for every plant with the phase-margin range.  Right (Fig. 10):
    |W_S S| + |W_T T| in dB with the 0 dB line.


    ``without``: the same design without the actuator (a :class:`dobdrive.agent.design.DesignResult`); a fourth panel
    at the left draws both designs' regions on log axes (their scales differ by orders of magnitude).
    ``relaxed``: the region a relaxed suggestion came from (a lowered phase-margin range), filled as well.
    """
    plt = pyplot()
    fig, (ax_region, ax_mag, ax_phase, ax_ms) = _figure(plt, result, without, suggested)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    _region_panel(ax_region, result, point, suggested, relaxed, colours)
    _loop_panels(ax_mag, ax_phase, ax_ms, result, point, colours)
    fig.tight_layout()
    save_png(fig, Path(path))
    return Path(path)


def _figure(plt, result, without, suggested):
    """(the figure, its axes (region, |L|, phase, mixed sensitivity)); with ``without`` the comparison panel at
    the left is drawn too."""
    columns = 4 if without is not None else 3
    fig = plt.figure(figsize=(16 + 5.5 * (columns - 3), 5.6))
    grid = fig.add_gridspec(2, columns, width_ratios=((1.25,) if without is not None else ()) + (1.25, 1, 1))
    first = 1 if without is not None else 0
    ax_region = fig.add_subplot(grid[:, first])
    ax_mag = fig.add_subplot(grid[0, first + 1])
    ax_phase = fig.add_subplot(grid[1, first + 1], sharex=ax_mag)
    ax_ms = fig.add_subplot(grid[:, first + 2])
    if without is not None:
        _design_comparison(fig.add_subplot(grid[:, 0]), result, without, suggested)
    return fig, (ax_region, ax_mag, ax_phase, ax_ms)


def _fill_polygons(ax, geometry, **style) -> None:
    """Fill every polygon of ``geometry`` on ``ax`` (the label on the first only, one legend entry)."""
    import shapely

    for part in shapely.get_parts(geometry):
        if part.geom_type == "Polygon" and not part.is_empty:
            ax.fill(*part.exterior.xy, **style)
            style.pop("label", None)


def _region_panel(ax, result, point, suggested, relaxed, colours) -> None:
    """Fig. 8: the regions filled, every plant's boundaries, the checked and the suggested point."""
    spec = result.spec
    _fill_polygons(ax, result.stable, color="0.9", label="stable (all plants)")
    _fill_polygons(ax, result.phase_margin, color="#cfe3f7",
                   label=f"PM in [{spec.pm_range_deg[0]:g}, {spec.pm_range_deg[1]:g}] deg")
    if relaxed is not None:
        _fill_polygons(ax, relaxed, color="#f6d3a1", label="relaxed PM range (the suggestion's region)")
    _fill_polygons(ax, result.admissible, color="#8fd19e", label="admissible (PM and mixed sensitivity)")
    _plant_boundaries(ax, result, colours)
    ax.plot(*point, "o", color="red", ms=7, label=f"point ({point[0]:g}, {point[1]:g})")
    if suggested:
        ax.plot(*suggested, "*", color="black", ms=12, label=f"suggested ({suggested[0]:.3g}, {suggested[1]:.3g})")
    _zoom(ax, result, point)
    unit = "rad s/m" if spec.pd_form == "backward-ts" else "rad/m"
    ax.set_xlabel(f"kd [{unit}]")
    ax.set_ylabel("kp [rad/m]")
    ax.set_title(f"(kd, kp) solution region, {spec.pd_form} PD (Fig. 8)")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)


def _plant_boundaries(ax, result, colours) -> None:
    """Each plant's stability (solid), phase-margin (dashed) and mixed-sensitivity (dotted) boundaries."""
    import shapely

    for k, region in enumerate(result.plants):
        colour = colours[k % len(colours)]
        for part in shapely.get_parts(region.stable.boundary):
            ax.plot(*part.xy, color=colour, lw=1.0)
        for part in shapely.get_parts(region.phase_margin.boundary):
            ax.plot(*part.xy, color=colour, lw=1.0, ls="--")
        for part in shapely.get_parts(region.mixed_sensitivity.boundary):
            ax.plot(*part.xy, color=colour, lw=1.0, ls=":")
        ax.plot([], [], color=colour, label=f"{region.name}: stability -, PM --, mixed sens. :")


def _zoom(ax, result, point) -> None:
    """Limits around the admissible region (else the phase-margin or the stable one) and the point, padded."""
    focus = result.admissible if not result.admissible.is_empty else (
        result.phase_margin if not result.phase_margin.is_empty else result.stable)
    if focus.is_empty:
        return
    kd0, kp0, kd1, kp1 = focus.bounds
    kd0, kd1 = min(kd0, point[0]), max(kd1, point[0])
    kp0, kp1 = min(kp0, point[1]), max(kp1, point[1])
    pad_kd, pad_kp = 0.12 * (kd1 - kd0 or 1.0), 0.12 * (kp1 - kp0 or 1.0)
    ax.set_xlim(max(result.window[0], kd0 - pad_kd), kd1 + pad_kd)
    ax.set_ylim(max(result.window[2], kp0 - pad_kp), kp1 + pad_kp)


def _loop_panels(ax_mag, ax_phase, ax_ms, result, point, colours) -> None:
    """Figs. 9 and 10 at ``point``: every plant's loop |L| and phase, and its |W_S S| + |W_T T|."""
    from dobdrive.agent import design

    spec = result.spec
    dt = result.plants[0].plant.dt
    omega = design.frequency_grid(dt, 1500, 0.05)
    for k, region in enumerate(result.plants):
        colour = colours[k % len(colours)]
        loop = design.loop_response(region.plant, point[0], point[1], spec.pd_form, omega)
        pm, wc = design.phase_margin(loop, omega)
        ax_mag.semilogx(omega, 20 * np.log10(np.abs(loop)), color=colour, label=region.name)
        phase = np.degrees(np.unwrap(np.angle(loop)))
        phase -= 360.0 * np.ceil(phase[0] / 360.0)  # start in (-360, 0] deg
        ax_phase.semilogx(omega, phase, color=colour,
                          label=f"{region.name}: PM {pm:.1f} deg" if np.isfinite(pm) else f"{region.name}: no crossover")
        if np.isfinite(wc):
            ax_phase.plot(wc, np.interp(np.log(wc), np.log(omega), phase), "o", color=colour, ms=4)
        ms = design.mixed_sensitivity(loop, omega, spec, dt)
        ax_ms.semilogx(omega, 20 * np.log10(ms), color=colour, label=f"{region.name}: peak {np.max(ms):.2f}")
    _label_loop_panels(ax_mag, ax_phase, ax_ms, spec, point)


def _label_loop_panels(ax_mag, ax_phase, ax_ms, spec, point) -> None:
    """The loop panels' reference lines (0 dB, -180 deg and the PM range, the robust-performance bound), axes and
    legends."""
    ax_mag.axhline(0.0, color="black", lw=0.8)
    ax_mag.set_ylabel("|L| [dB]")
    ax_mag.set_title(f"loop at ({point[0]:g}, {point[1]:g}) (Fig. 9)")
    ax_mag.grid(alpha=0.3)
    for pm_deg in spec.pm_range_deg:
        ax_phase.axhline(pm_deg - 180.0, color="0.5", lw=0.8, ls="--")
    ax_phase.axhline(-180.0, color="black", lw=0.8)
    ax_phase.set_xlabel("frequency [rad/s]")
    ax_phase.set_ylabel("phase [deg]")
    ax_phase.legend(fontsize=7)
    ax_phase.grid(alpha=0.3)
    ax_ms.axhline(0.0, color="black", lw=1.2, label="|W_S S| + |W_T T| = 1 (0 dB)")
    ax_ms.set_xlabel("frequency [rad/s]")
    ax_ms.set_ylabel("|W_S S| + |W_T T| [dB]")
    ax_ms.set_title(f"robust performance at ({point[0]:g}, {point[1]:g}) (Fig. 10)")
    ax_ms.legend(fontsize=7)
    ax_ms.grid(alpha=0.3)


def _design_comparison(ax, result, without, suggested) -> None:
    """The regions with the actuator (filled in colour) over those without it (grey and green), log axes."""
    import shapely

    tops = [r.stable.bounds for r in (result, without) if not r.stable.is_empty]
    if not tops:
        ax.set_title("no stable region with or without the actuator")
        return
    floor_kd = 0.01 * min(b[2] for b in tops)
    floor_kp = 0.01 * min(b[3] for b in tops)
    top_kd = max(b[2] for b in tops) * 1.3
    top_kp = max(b[3] for b in tops) * 1.3
    frame = shapely.box(floor_kd, floor_kp, top_kd, top_kp)
    spec = result.spec
    pm = f"PM in [{spec.pm_range_deg[0]:g}, {spec.pm_range_deg[1]:g}] deg"
    for geometry, style in ((without.stable, {"color": "0.88", "label": "without the actuator: stable"}),
                            (without.phase_margin, {"color": "#cfe3f7", "label": f"without: {pm}"}),
                            (without.admissible, {"color": "#8fd19e", "label": "without: admissible"}),
                            (result.stable, {"color": "#f4a582", "alpha": 0.9, "label": "with the actuator: stable"}),
                            (result.phase_margin, {"color": "#ca0020", "alpha": 0.8, "label": f"with: {pm}"}),
                            (result.admissible, {"color": "#1a9641", "label": "with: admissible"})):
        _fill_polygons(ax, shapely.intersection(geometry, frame), **style)
    if suggested:
        ax.plot(*suggested, "*", color="black", ms=12, label=f"suggested ({suggested[0]:.3g}, {suggested[1]:.3g})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(floor_kd, top_kd)
    ax.set_ylim(floor_kp, top_kp)
    unit = "rad s/m" if spec.pd_form == "backward-ts" else "rad/m"
    ax.set_xlabel(f"kd [{unit}] (log)")
    ax.set_ylabel("kp [rad/m] (log)")
    ax.set_title("with and without the actuator (all plants)")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3, which="both")
