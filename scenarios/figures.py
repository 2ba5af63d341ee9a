"""The paper's Figures 11-19 and Table II as PNG files (matplotlib, Agg backend).

Plotting lives here, never in the model modules.  Each figure is written to a
temporary file and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agent.params import PAPER_BOX, PAPER_TABLE2_RMS_M
from scenarios.api import make_path, run_case, table2_rows
from scenarios.config import load_scenario

FIGURE_NAMES = (
    "fig11_path.png", "fig12_crosswind_profile.png", "fig13_corner_a.png", "fig14_corner_b.png",
    "fig15_corner_c.png", "fig16_corner_d.png", "fig17_crosswind.png", "fig18_delay_1s.png",
    "fig19_delays.png", "table2.png",
)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    from scenarios.cli import write_atomically

    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    _plt().close(fig)


def _deviation_plot(results, title, path, ylim=None):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for label, result in results:
        line = f"{label}: " + (f"RMS {result.rms_lateral_m:.3g} m" if result.stable
                               else f"unstable at t = {result.summary['unstable_at_s']:.2f} s")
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


def write_figures(out_dir, host: str = "none") -> list[Path]:
    """Write every figure into ``out_dir``; returns the paths."""
    plt = _plt()
    out = Path(out_dir)
    written = []
    ellipse = load_scenario("paper-ellipse").with_overrides(host=host, cases=())
    wind = load_scenario("paper-crosswind").with_overrides(host=host)
    path = make_path(ellipse)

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

    # Figure 12: crosswind profile along the route
    result_wind_pd = run_case(wind, "pd")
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

    # Figures 13-16: the four corners
    for corner, name in zip(PAPER_BOX.corners(), FIGURE_NAMES[2:6]):
        case = ellipse.with_overrides(speed_kmh=corner.speed_kmh, mass_kg=corner.mass_kg)
        results = [("PD", run_case(case, "pd")), ("PD+DOB", run_case(case, "pd+dob"))]
        _deviation_plot(results, f"Fig. {13 + 'abcd'.index(corner.name)} equivalent: corner {corner.name} "
                        f"({corner.speed_kmh:g} km/h, {corner.mass_kg:g} kg)", out / name)
        written.append(out / name)

    # Figure 17: crosswind
    _deviation_plot([("PD", result_wind_pd), ("PD+DOB", run_case(wind, "pd+dob"))],
                    "Fig. 17 equivalent: 500 N crosswind on s in [400, 700) m, 60 km/h, 2000 kg", out / FIGURE_NAMES[6])
    written.append(out / FIGURE_NAMES[6])

    # Figure 18: 1 s delay
    delay = load_scenario("paper-delay").with_overrides(host=host)
    results = [
        ("PD, no delay (reference)", run_case(delay.with_overrides(actuator_delay_s=0.0), "pd")),
        ("PD, 1 s delay", run_case(delay, "pd")),
        ("PD+CDOB as published, 1 s delay", run_case(delay, "pd+cdob")),
        ("pd+pdob (dobdrive), 1 s delay", run_case(delay, "pd+pdob")),
    ]
    _deviation_plot(results, "Fig. 18 equivalent: 1 s CAN delay, steady-state start (y clipped to +-0.5 m)",
                    out / FIGURE_NAMES[7], ylim=(-0.5, 0.5))
    written.append(out / FIGURE_NAMES[7])

    # Figure 19: several delays, dobdrive's design
    results = [(f"pd+pdob, {d:g} s", run_case(delay.with_overrides(actuator_delay_s=d), "pd+pdob"))
               for d in (0.1, 0.3, 0.5, 0.7, 1.0)]
    _deviation_plot(results, "Fig. 19 equivalent: pd+pdob for several delays (the published CDOB drifts off: see Fig. 18)",
                    out / FIGURE_NAMES[8])
    written.append(out / FIGURE_NAMES[8])

    # Table II
    rows = table2_rows(load_scenario("paper-ellipse").with_overrides(host=host))
    fig, ax = plt.subplots(figsize=(8.6, 2.4))
    ax.axis("off")
    header = ["corner", "V [km/h]", "m~ [kg]", "PD (ours)", "PD+DOB (ours)", "ratio", "PD (paper)", "PD+DOB (paper)", "ratio"]
    cells = []
    for row in rows:
        paper = PAPER_TABLE2_RMS_M[(row["speed_kmh"], row["mass_kg"])]
        fmt = lambda v: "unstable" if v is None else f"{v:.4f}"  # noqa: E731
        cells.append([row["corner"], f"{row['speed_kmh']:g}", f"{row['mass_kg']:g}", fmt(row["pd_rms_m"]),
                      fmt(row["pd_dob_rms_m"]), "-" if row["ratio"] is None else f"{row['ratio']:.2f}",
                      f"{paper[0]:.4f}", f"{paper[1]:.4f}", f"{paper[1] / paper[0]:.2f}"])
    table = ax.table(cellText=cells, colLabels=header, loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.scale(1.0, 1.4)
    ax.set_title(f"Table II: RMS lateral deviation [m], host {rows[0]['host']} ({rows[0]['plant']} plant), eq21 set")
    fig.tight_layout()
    _save(fig, out / FIGURE_NAMES[9])
    written.append(out / FIGURE_NAMES[9])
    return written
