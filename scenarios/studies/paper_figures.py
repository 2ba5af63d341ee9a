"""The paper's Figures 8-19 and Table II as PNG files (matplotlib, Agg backend).

Plotting lives here, never in the model modules.  Each figure is written to a
temporary file and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobdrive.agent.params import PAPER_BOX, PAPER_TABLE2_RMS_M
from dobdrive.scenarios.api import finished, make_road, run_case
from dobdrive.scenarios.studies.table2 import table_rows
from dobdrive.scenarios.config import load_scenario
from dobdrive.scenarios.output.plots import pyplot, save_png
from dobdrive.scenarios.studies.design_figure import design_figure

FIGURE_NAMES = (
    "fig11_path.png", "fig12_crosswind_profile.png", "fig13_corner_a.png", "fig14_corner_b.png",
    "fig15_corner_c.png", "fig16_corner_d.png", "fig17_crosswind.png", "fig18_delay_1s.png",
    "fig19_delays.png", "table2.png", "fig08_10_design.png", "fig08_10_design_table1_box.png",
    "real_car_corner_d.png",
)
REAL_CAR_RECOMMENDED = "lqr+actuator"  # the built-in recommended for a real car (README)


def _deviation_plot(results, title, path, ylim=None):
    plt = pyplot()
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
    save_png(fig, path)


def write_figures(out_dir, host: str = "none", progress=None) -> list[Path]:
    """Write every figure into ``out_dir``; returns the paths."""
    plt = pyplot()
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
    save_png(fig, out / FIGURE_NAMES[0])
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
    save_png(fig, out / FIGURE_NAMES[1])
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
    save_png(fig, out / FIGURE_NAMES[9])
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
    from dobdrive.scenarios.studies.realism import DESIGNED_PD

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


