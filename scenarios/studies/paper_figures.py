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
    inputs = _FigureInputs(Path(out_dir), host)
    bar = progress.bar(len(FIGURE_NAMES), "figures", unit="figure") if progress else None
    written = []
    for writer in (_fig11_path, _fig12_crosswind_profile, _fig13_16_corners, _fig17_crosswind, _fig18_19_delays,
                   _table2_figure, _fig08_10_design, _real_car):
        for path in writer(inputs):
            written.append(path)
            _tick(bar)
    if bar:
        bar.close()
    return written


class _FigureInputs:
    """What the figures share: the folder, the host, the paper's ellipse and crosswind scenarios, the road, and
    the PD run in the crosswind (Figures 12 and 17)."""

    def __init__(self, out: Path, host: str):
        self.out, self.host = out, host
        self.ellipse = load_scenario("paper-ellipse").with_overrides(host=host, cases=())
        self.wind = load_scenario("paper-crosswind").with_overrides(host=host)
        self.road = make_road(self.ellipse)
        self._wind_pd = None

    @property
    def wind_pd(self):
        """PD in the paper's crosswind, run once."""
        if self._wind_pd is None:
            self._wind_pd = finished(run_case(self.wind, "pd"))
        return self._wind_pd


def _fig11_path(inputs: _FigureInputs):
    """Figure 11: the desired path with its crosswind zone and the start."""
    plt, path, wind = pyplot(), inputs.road, inputs.wind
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
    save_png(fig, inputs.out / FIGURE_NAMES[0])
    yield inputs.out / FIGURE_NAMES[0]


def _fig12_crosswind_profile(inputs: _FigureInputs):
    """Figure 12: the crosswind force along the route and over time."""
    result_wind_pd = inputs.wind_pd
    fig, (a1, a2) = pyplot().subplots(2, 1, figsize=(8, 4.4))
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
    save_png(fig, inputs.out / FIGURE_NAMES[1])
    yield inputs.out / FIGURE_NAMES[1]


def _fig13_16_corners(inputs: _FigureInputs):
    """Figures 13-16: PD and PD+DOB at the four corners of the uncertainty box."""
    for corner, name in zip(PAPER_BOX.corners(), FIGURE_NAMES[2:6]):
        case = inputs.ellipse.with_overrides(speed_kmh=corner.speed_kmh, mass_kg=corner.mass_kg)
        results = [("PD", finished(run_case(case, "pd"))), ("PD+DOB", finished(run_case(case, "pd+dob")))]
        _deviation_plot(results, f"Fig. {13 + 'abcd'.index(corner.name)} equivalent: corner {corner.name} "
                        f"({corner.speed_kmh:g} km/h, {corner.mass_kg:g} kg)", inputs.out / name)
        yield inputs.out / name


def _fig17_crosswind(inputs: _FigureInputs):
    """Figure 17: PD and PD+DOB through the crosswind zone."""
    _deviation_plot([("PD", inputs.wind_pd), ("PD+DOB", finished(run_case(inputs.wind, "pd+dob")))],
                    "Fig. 17 equivalent: 500 N crosswind on s in [400, 700) m, 60 km/h, 2000 kg",
                    inputs.out / FIGURE_NAMES[6])
    yield inputs.out / FIGURE_NAMES[6]


def _fig18_19_delays(inputs: _FigureInputs):
    """Figures 18 and 19: the 1 s CAN delay (the published CDOB and dobdrive's pd+pdob), and several delays."""
    out = inputs.out
    delay = load_scenario("paper-delay").with_overrides(host=inputs.host)
    results = [
        ("PD, no delay (reference)", finished(run_case(delay.with_overrides(actuator_delay_s=0.0), "pd"))),
        ("PD, 1 s delay", finished(run_case(delay, "pd"))),
        ("PD+CDOB as published, 1 s delay", finished(run_case(delay, "pd+cdob"))),
        ("pd+pdob (dobdrive), 1 s delay", finished(run_case(delay, "pd+pdob"))),
    ]
    _deviation_plot(results, "Fig. 18 equivalent: 1 s CAN delay, steady-state start (y clipped to +-0.5 m)",
                    out / FIGURE_NAMES[7], ylim=(-0.5, 0.5))
    yield out / FIGURE_NAMES[7]
    results = [(f"pd+pdob, {d:g} s", finished(run_case(delay.with_overrides(actuator_delay_s=d), "pd+pdob")))
               for d in (0.1, 0.3, 0.5, 0.7, 1.0)]
    _deviation_plot(results, "Fig. 19 equivalent: pd+pdob for several delays (the published CDOB drifts off: see Fig. 18)",
                    out / FIGURE_NAMES[8])
    yield out / FIGURE_NAMES[8]


def _table2_figure(inputs: _FigureInputs):
    """Table II as a picture: dobdrive's RMS beside the paper's at the four corners."""
    rows = table_rows(load_scenario("paper-ellipse").with_overrides(host=inputs.host))
    fig, ax = pyplot().subplots(figsize=(8.6, 2.4))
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
    save_png(fig, inputs.out / FIGURE_NAMES[9])
    yield inputs.out / FIGURE_NAMES[9]


def _fig08_10_design(inputs: _FigureInputs):
    """Figures 8-10: the parameter-space design on the published G_n, and the robust table1 design."""
    from dobdrive.agent import design
    from dobdrive.agent.discretize import published_gn_z
    from dobdrive.agent.params import TABLE1

    nominal = design.design_region([("nominal", published_gn_z(0.01))], design.DesignSpec())
    design_figure(nominal, (0.07, 0.2), design.suggestion(nominal)[0], inputs.out / FIGURE_NAMES[10])
    yield inputs.out / FIGURE_NAMES[10]
    box = design.design_region(design.box_plants(TABLE1, PAPER_BOX, 0.01), design.DesignSpec())
    suggested = design.suggestion(box)[0]
    design_figure(box, suggested, suggested, inputs.out / FIGURE_NAMES[11])
    yield inputs.out / FIGURE_NAMES[11]


def _real_car(inputs: _FigureInputs):
    """The real car (issue 25): corner d with Autoware's actuator and sensors."""
    yield real_car_figure(inputs.out / FIGURE_NAMES[12], inputs.host)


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


