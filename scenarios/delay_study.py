"""The delay study (paper Figures 18-19): PD, the published CDOB and pd+pdob against CAN delay.

Every case runs on ``paper-delay`` with the steady-state start; the reference is
the undelayed PD at the same corner, started the same way.
"""

from __future__ import annotations

from agent.params import NOMINAL_POINT, PAPER_BOX
from scenarios.api import run_case
from scenarios.config import Scenario, load_scenario

DEFAULT_DELAYS_S = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
STUDY_CONTROLLERS = ("pd", "pd+cdob", "pd+pdob")
CDOB_REASON = (
    "the published CDOB feeds back y_fb = (1 - Q) y + Q G_n u: with Q -> 1 it passes disturbances "
    "through (eq. 20 -> 1), and the road curvature is such a disturbance, so the deviation drifts "
    "off even without delay"
)


def study_points():
    """The nominal corner and the four corners of the box: (name, speed_kmh, mass_kg)."""
    return [(NOMINAL_POINT.name, NOMINAL_POINT.speed_kmh, NOMINAL_POINT.mass_kg)] + [
        (c.name, c.speed_kmh, c.mass_kg) for c in PAPER_BOX.corners()
    ]


def delay_study(delays_s=DEFAULT_DELAYS_S, scenario: Scenario | None = None, points=None,
                controllers=STUDY_CONTROLLERS) -> list[dict]:
    """Rows with delay_s, controller, corner, speed_kmh, mass_kg, stable, rms/max, reference_rms_m."""
    base = scenario or load_scenario("paper-delay")
    rows = []
    for name, speed, mass in points or study_points():
        corner = base.with_overrides(speed_kmh=speed, mass_kg=mass, cases=())
        reference = run_case(corner.with_overrides(actuator_delay_s=0.0), "pd")
        for delay in delays_s:
            case = corner.with_overrides(actuator_delay_s=float(delay))
            for controller in controllers:
                result = run_case(case, controller)
                s = result.summary
                rows.append({
                    "delay_s": float(delay),
                    "controller": controller,
                    "corner": name,
                    "speed_kmh": speed,
                    "mass_kg": mass,
                    "stable": s["stable"],
                    "unstable_at_s": s["unstable_at_s"],
                    "rms_lateral_m": s["rms_lateral_m"],
                    "max_lateral_m": s["max_lateral_m"],
                    "reference_rms_m": reference.rms_lateral_m,
                    "delay_estimate_s": float(result.trace.delay_estimate_s[-1]) if controller == "pd+pdob" else None,
                })
    return rows


def findings(rows: list[dict]) -> list[str]:
    """Plain sentences about what the rows show (no claim is assumed)."""
    out = []
    by = {(r["corner"], r["controller"], r["delay_s"]): r for r in rows}
    corners = list(dict.fromkeys(r["corner"] for r in rows))
    delays = sorted({r["delay_s"] for r in rows})
    for corner in corners:
        pd_unstable = [d for d in delays if not by[(corner, "pd", d)]["stable"]] if (corner, "pd", delays[0]) in by else []
        if pd_unstable:
            stable_below = [d for d in delays if d < pd_unstable[0]]
            out.append(f"{corner}: PD alone is stable up to {max(stable_below) if stable_below else 'no'} s and "
                       f"unstable from {pd_unstable[0]:g} s of delay.")
    cdob = [r for r in rows if r["controller"] == "pd+cdob"]
    if cdob:
        drifted = [r for r in cdob if not r["stable"]]
        out.append(f"Published CDOB: left the 10 m band in {len(drifted)} of {len(cdob)} cases "
                   f"(earliest at t = {min(r['unstable_at_s'] for r in drifted):.2f} s); {CDOB_REASON}."
                   if drifted else "Published CDOB: stayed within the 10 m band in every case.")
    mine = [r for r in rows if r["controller"] == "pd+pdob"]
    if mine:
        unstable = [r for r in mine if not r["stable"]]
        out.append("pd+pdob: stable in every case." if not unstable else
                   f"pd+pdob: UNSTABLE in {len(unstable)} cases: "
                   + ", ".join(f"{r['corner']}@{r['delay_s']:g}s" for r in unstable))
        for corner in corners:
            ok = [r for r in mine if r["corner"] == corner and r["stable"]]
            if not ok:
                continue
            worst = max(r["rms_lateral_m"] / r["reference_rms_m"] for r in ok)
            line = f"{corner}: pd+pdob RMS at most {worst:.3g} x the undelayed PD's"
            lo, hi = by.get((corner, "pd+pdob", 0.1)), by.get((corner, "pd+pdob", 1.0))
            if lo and hi and lo["stable"] and hi["stable"]:
                line += f"; RMS(1.0 s) / RMS(0.1 s) = {hi['rms_lateral_m'] / lo['rms_lateral_m']:.2f}"
            out.append(line + ".")
    return out


def _cell(row) -> str:
    if not row["stable"]:
        return f"unstable t={row['unstable_at_s']:.1f}s"
    return f"{row['rms_lateral_m']:.2e}/{row['max_lateral_m']:.2e}"


def format_table(rows: list[dict]) -> str:
    """Text table: one block per corner, RMS/max [m] per controller and delay."""
    lines = []
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    for corner in dict.fromkeys(r["corner"] for r in rows):
        sub = [r for r in rows if r["corner"] == corner]
        first = sub[0]
        lines.append(f"{corner}: {first['speed_kmh']:g} km/h, {first['mass_kg']:g} kg; "
                     f"undelayed PD reference RMS {first['reference_rms_m']:.4f} m; cells: RMS/max [m]")
        lines.append(f"  {'delay s':>8}" + "".join(f"{c:>22}" for c in controllers) + f"{'N^ s':>8}")
        for delay in dict.fromkeys(r["delay_s"] for r in sub):
            cells = {r["controller"]: r for r in sub if r["delay_s"] == delay}
            est = cells.get("pd+pdob", {}).get("delay_estimate_s")
            lines.append(f"  {delay:>8g}" + "".join(f"{_cell(cells[c]):>22}" for c in controllers)
                         + (f"{est:>8.2f}" if est is not None else ""))
    return "\n".join(lines)


def plot(rows: list[dict], path) -> None:
    """RMS against delay, log scale, one panel per corner; unstable cases marked at the top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    corners = list(dict.fromkeys(r["corner"] for r in rows))
    fig, axes = plt.subplots(1, len(corners), figsize=(3.6 * len(corners), 3.6), sharey=True, squeeze=False)
    top = max((r["rms_lateral_m"] for r in rows if r["stable"]), default=1.0) * 3
    for ax, corner in zip(axes[0], corners):
        sub = [r for r in rows if r["corner"] == corner]
        for lane, controller in enumerate(dict.fromkeys(r["controller"] for r in sub)):
            pts = [r for r in sub if r["controller"] == controller]
            xs = [r["delay_s"] for r in pts if r["stable"]]
            ys = [r["rms_lateral_m"] for r in pts if r["stable"]]
            line, = ax.plot(xs, ys, marker="o", label=controller)
            bad = [r["delay_s"] for r in pts if not r["stable"]]
            if bad:
                ax.plot(bad, [top * 2.0**lane] * len(bad), "x", color=line.get_color(), markersize=9)
        ax.axhline(sub[0]["reference_rms_m"], color="k", linestyle="--", label="undelayed PD")
        ax.set_yscale("log")
        ax.set_xlabel("CAN delay [s]")
        ax.set_title(f"{corner}: {sub[0]['speed_kmh']:g} km/h, {sub[0]['mass_kg']:g} kg")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("RMS lateral deviation [m] (x: unstable)")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle("paper-delay: lateral RMS against actuator delay")
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)

