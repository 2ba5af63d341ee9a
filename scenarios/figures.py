"""The paper's Figures 8-19 and Table II as PNG files (matplotlib, Agg backend).

Plotting lives here, never in the model modules.  Each figure is written to a
temporary file and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobdrive.agent.params import PAPER_BOX, PAPER_TABLE2_RMS_M
from dobdrive.scenarios.api import finished, make_road, run_case, table_rows
from dobdrive.scenarios.config import load_scenario
from dobdrive.scenarios.files import write_atomically

FIGURE_NAMES = (
    "fig11_path.png", "fig12_crosswind_profile.png", "fig13_corner_a.png", "fig14_corner_b.png",
    "fig15_corner_c.png", "fig16_corner_d.png", "fig17_crosswind.png", "fig18_delay_1s.png",
    "fig19_delays.png", "table2.png", "fig08_10_design.png", "fig08_10_design_table1_box.png",
    "real_car_corner_d.png",
)
REAL_CAR_RECOMMENDED = "lqr+actuator"  # the built-in recommended for a real car (README)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    _plt().close(fig)


def _deviation_plot(results, title, path, ylim=None):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for label, result in results:
        line = f"{label}: " + (f"RMS {result.rms_lateral_m:.3g} m" if result.stable else result.summary["event"])
        ax.plot(result.time_s, result.lateral_deviation_m, label=line, linewidth=1.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("lateral deviation y [m]")
    ax.set_title(title)
    if ylim:
        ax.set_ylim(*ylim)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    _save(fig, path)


def write_figures(out_dir, host: str = "none", progress=None) -> list[Path]:
    """Write every figure into ``out_dir``; returns the paths."""
    plt = _plt()
    out = Path(out_dir)
    written = []
    ellipse = load_scenario("paper-ellipse").with_overrides(host=host, cases=())
    wind = load_scenario("paper-crosswind").with_overrides(host=host)
    path = make_road(ellipse)
    bar = progress.bar(len(FIGURE_NAMES), "figures", unit="figure") if progress else None

    # Figure 11: the desired path
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    s = np.linspace(0, path.length_m, 2000)
    x, y = path.point_at(s)
    ax.plot(x, y, "k-", label="desired path (500 x 300 m ellipse)")
    for zone in wind.crosswind:
        zs = np.linspace(zone.start_m, zone.end_m, 100)
        zx, zy = path.point_at(zs)
        ax.plot(zx, zy, color="tab:blue", linewidth=6, alpha=0.4, label=f"crosswind zone {zone.force_n:g} N")
    ax.plot([500], [0], "ro", label="start (500, 0), heading north")
    ax.annotate("", xy=(500, 60), xytext=(500, 0), arrowprops={"arrowstyle": "->", "color": "r"})
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Fig. 11 equivalent: desired path (counter-clockwise)")
    ax.legend(fontsize=8, loc="center")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    _save(fig, out / FIGURE_NAMES[0])
    written.append(out / FIGURE_NAMES[0])
    _tick(bar)

    # Figure 12: crosswind profile along the route
    result_wind_pd = finished(run_case(wind, "pd"))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 4.4))
    a1.plot(result_wind_pd.arc_length_m, result_wind_pd.trace.wind_force_n, color="tab:blue")
    a1.set_xlabel("arc length s [m]")
    a1.set_ylabel("F_wind [N]")
    a1.set_title("Fig. 12 equivalent: crosswind force along the route and over time (60 km/h)")
    a2.plot(result_wind_pd.time_s, result_wind_pd.trace.wind_force_n, color="tab:blue")
    a2.set_xlabel("time [s]")
    a2.set_ylabel("F_wind [N]")
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    _save(fig, out / FIGURE_NAMES[1])
    written.append(out / FIGURE_NAMES[1])
    _tick(bar)

    # Figures 13-16: the four corners
    for corner, name in zip(PAPER_BOX.corners(), FIGURE_NAMES[2:6]):
        case = ellipse.with_overrides(speed_kmh=corner.speed_kmh, mass_kg=corner.mass_kg)
        results = [("PD", finished(run_case(case, "pd"))), ("PD+DOB", finished(run_case(case, "pd+dob")))]
        _deviation_plot(results, f"Fig. {13 + 'abcd'.index(corner.name)} equivalent: corner {corner.name} "
                        f"({corner.speed_kmh:g} km/h, {corner.mass_kg:g} kg)", out / name)
        written.append(out / name)
        _tick(bar)

    # Figure 17: crosswind
    _deviation_plot([("PD", result_wind_pd), ("PD+DOB", finished(run_case(wind, "pd+dob")))],
                    "Fig. 17 equivalent: 500 N crosswind on s in [400, 700) m, 60 km/h, 2000 kg", out / FIGURE_NAMES[6])
    written.append(out / FIGURE_NAMES[6])
    _tick(bar)

    # Figure 18: 1 s delay
    delay = load_scenario("paper-delay").with_overrides(host=host)
    results = [
        ("PD, no delay (reference)", finished(run_case(delay.with_overrides(actuator_delay_s=0.0), "pd"))),
        ("PD, 1 s delay", finished(run_case(delay, "pd"))),
        ("PD+CDOB as published, 1 s delay", finished(run_case(delay, "pd+cdob"))),
        ("pd+pdob (dobdrive), 1 s delay", finished(run_case(delay, "pd+pdob"))),
    ]
    _deviation_plot(results, "Fig. 18 equivalent: 1 s CAN delay, steady-state start (y clipped to +-0.5 m)",
                    out / FIGURE_NAMES[7], ylim=(-0.5, 0.5))
    written.append(out / FIGURE_NAMES[7])
    _tick(bar)

    # Figure 19: several delays, dobdrive's design
    results = [(f"pd+pdob, {d:g} s", finished(run_case(delay.with_overrides(actuator_delay_s=d), "pd+pdob")))
               for d in (0.1, 0.3, 0.5, 0.7, 1.0)]
    _deviation_plot(results, "Fig. 19 equivalent: pd+pdob for several delays (the published CDOB drifts off: see Fig. 18)",
                    out / FIGURE_NAMES[8])
    written.append(out / FIGURE_NAMES[8])
    _tick(bar)

    # Table II
    rows = table_rows(load_scenario("paper-ellipse").with_overrides(host=host))
    fig, ax = plt.subplots(figsize=(8.6, 2.4))
    ax.axis("off")
    header = ["corner", "V [km/h]", "m~ [kg]", "PD (ours)", "PD+DOB (ours)", "ratio", "PD (paper)", "PD+DOB (paper)", "ratio"]
    cells = []
    for row in rows:
        paper = PAPER_TABLE2_RMS_M[(row["speed_kmh"], row["mass_kg"])]
        fmt = lambda v: "unstable" if v is None else f"{v:.4f}"  # noqa: E731
        cells.append([row["corner"], f"{row['speed_kmh']:g}", f"{row['mass_kg']:g}",
                      fmt(row["controllers"]["pd"]["rms_lateral_m"]), fmt(row["controllers"]["pd+dob"]["rms_lateral_m"]),
                      "-" if row["ratio"] is None else f"{row['ratio']:.2f}",
                      f"{paper[0]:.4f}", f"{paper[1]:.4f}", f"{paper[1] / paper[0]:.2f}"])
    table = ax.table(cellText=cells, colLabels=header, loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.scale(1.0, 1.4)
    ax.set_title(f"Table II: RMS lateral deviation [m], host {rows[0]['host']} ({rows[0]['plant']} plant), eq21 set")
    fig.tight_layout()
    _save(fig, out / FIGURE_NAMES[9])
    written.append(out / FIGURE_NAMES[9])
    _tick(bar)

    # Figures 8-10: the parameter-space design on the published G_n, and the robust table1 design
    from dobdrive.agent import design
    from dobdrive.agent.discretize import published_gn_z
    from dobdrive.agent.params import TABLE1

    nominal = design.design_region([("nominal", published_gn_z(0.01))], design.DesignSpec())
    design_figure(nominal, (0.07, 0.2), design.suggestion(nominal)[0], out / FIGURE_NAMES[10])
    written.append(out / FIGURE_NAMES[10])
    _tick(bar)
    box = design.design_region(design.box_plants(TABLE1, PAPER_BOX, 0.01), design.DesignSpec())
    suggested = design.suggestion(box)[0]
    design_figure(box, suggested, suggested, out / FIGURE_NAMES[11])
    written.append(out / FIGURE_NAMES[11])
    _tick(bar)
    # the real car (issue 25): corner d with Autoware's actuator and sensors
    real_car_figure(out / FIGURE_NAMES[12], host)
    written.append(out / FIGURE_NAMES[12])
    _tick(bar)
    if bar:
        bar.close()
    return written


def real_car_figure(path: Path, host: str = "none", recommended: str = REAL_CAR_RECOMMENDED) -> Path:
    """Corner d (90 km/h, 3200 kg) of ``real-car``: the paper's PD, the PD designed for the actuator with the DOB
    whose nominal model has it, and the controller recommended for a real car (true deviation)."""
    from dobdrive.scenarios.realism_study import DESIGNED_PD

    case = load_scenario("real-car").with_overrides(host=host, speed_kmh=90.0, mass_kg=3200.0, cases=())
    designed = case.with_overrides(**DESIGNED_PD)
    results = [("pd (the paper's gains)", finished(run_case(case, "pd"))),
               ("pd (designed for the actuator)", finished(run_case(designed, "pd"))),
               ("pd+dob (designed, with-actuator)",
                finished(run_case(designed.with_overrides(nominal_model="with-actuator"), "pd+dob"))),
               (f"{recommended} (recommended)", finished(run_case(case, recommended)))]
    _deviation_plot(results, "real-car, corner d (90 km/h, 3200 kg, Autoware's actuator and sensors)", path,
                    ylim=(-8.0, 8.0))
    return path


def _tick(bar) -> None:
    if bar:
        bar.update(1)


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
    import shapely

    from dobdrive.agent import design

    plt = _plt()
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
    spec = result.spec
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    def fill(geometry, **style):
        for part in shapely.get_parts(geometry):
            if part.geom_type == "Polygon" and not part.is_empty:
                xs, ys = part.exterior.xy
                ax_region.fill(xs, ys, **style)
                style.pop("label", None)

    fill(result.stable, color="0.9", label="stable (all plants)")
    fill(result.phase_margin, color="#cfe3f7", label=f"PM in [{spec.pm_range_deg[0]:g}, {spec.pm_range_deg[1]:g}] deg")
    if relaxed is not None:
        fill(relaxed, color="#f6d3a1", label="relaxed PM range (the suggestion's region)")
    fill(result.admissible, color="#8fd19e", label="admissible (PM and mixed sensitivity)")
    for k, region in enumerate(result.plants):
        colour = colours[k % len(colours)]
        for part in shapely.get_parts(region.stable.boundary):
            ax_region.plot(*part.xy, color=colour, lw=1.0)
        for part in shapely.get_parts(region.phase_margin.boundary):
            ax_region.plot(*part.xy, color=colour, lw=1.0, ls="--")
        for part in shapely.get_parts(region.mixed_sensitivity.boundary):
            ax_region.plot(*part.xy, color=colour, lw=1.0, ls=":")
        ax_region.plot([], [], color=colour, label=f"{region.name}: stability -, PM --, mixed sens. :")
    ax_region.plot(*point, "o", color="red", ms=7, label=f"point ({point[0]:g}, {point[1]:g})")
    if suggested:
        ax_region.plot(*suggested, "*", color="black", ms=12, label=f"suggested ({suggested[0]:.3g}, {suggested[1]:.3g})")
    focus = result.admissible if not result.admissible.is_empty else (
        result.phase_margin if not result.phase_margin.is_empty else result.stable)
    if not focus.is_empty:
        kd0, kp0, kd1, kp1 = focus.bounds
        kd0, kd1 = min(kd0, point[0]), max(kd1, point[0])
        kp0, kp1 = min(kp0, point[1]), max(kp1, point[1])
        pad_kd, pad_kp = 0.12 * (kd1 - kd0 or 1.0), 0.12 * (kp1 - kp0 or 1.0)
        ax_region.set_xlim(max(result.window[0], kd0 - pad_kd), kd1 + pad_kd)
        ax_region.set_ylim(max(result.window[2], kp0 - pad_kp), kp1 + pad_kp)
    unit = "rad s/m" if spec.pd_form == "backward-ts" else "rad/m"
    ax_region.set_xlabel(f"kd [{unit}]")
    ax_region.set_ylabel("kp [rad/m]")
    ax_region.set_title(f"(kd, kp) solution region, {spec.pd_form} PD (Fig. 8)")
    ax_region.legend(fontsize=7, loc="upper right")
    ax_region.grid(alpha=0.3)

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
    fig.tight_layout()
    _save(fig, Path(path))
    return Path(path)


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

    def fill(geometry, **style):
        for part in shapely.get_parts(shapely.intersection(geometry, frame)):
            if part.geom_type == "Polygon" and not part.is_empty:
                ax.fill(*part.exterior.xy, **style)
                style.pop("label", None)

    spec = result.spec
    pm = f"PM in [{spec.pm_range_deg[0]:g}, {spec.pm_range_deg[1]:g}] deg"
    fill(without.stable, color="0.88", label="without the actuator: stable")
    fill(without.phase_margin, color="#cfe3f7", label=f"without: {pm}")
    fill(without.admissible, color="#8fd19e", label="without: admissible")
    fill(result.stable, color="#f4a582", alpha=0.9, label="with the actuator: stable")
    fill(result.phase_margin, color="#ca0020", alpha=0.8, label=f"with: {pm}")
    fill(result.admissible, color="#1a9641", label="with: admissible")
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


def sweep_figure(rows, spec, path: Path) -> Path:
    """RMS over the sweep's two leading parameters, one panel per controller; unstable cases marked x.

    A grid is drawn as a heat map (cells at the grid values); Monte Carlo samples
    as a scatter coloured by RMS.  One parameter: RMS against it.
    """
    plt = _plt()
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
    _save(fig, Path(path))
    return Path(path)


def _edges(values):
    values = np.asarray(values, dtype=float)
    if values.size == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mids = (values[1:] + values[:-1]) / 2.0
    return np.concatenate([[2 * values[0] - mids[0]], mids, [2 * values[-1] - mids[-1]]])
