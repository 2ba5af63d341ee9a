"""The delay study (paper Figures 18-19): controllers against CAN delay, from a steady or a rest start.

Every case runs on ``paper-delay``; the reference is the undelayed PD at the
same corner, started the same way.  From the steady-state start every
controller's states are settled at t = 0.  From the rest start (zero state at
the ellipse's tightest point) no command reaches the wheels for the first T
seconds, and the car drifts by about the *blind bound*

    y_blind(T) = 1/2 V^2 kappa T^2 + l_s V kappa T

(the deviation at the preview distance of a car that keeps its heading while
the road turns away with curvature kappa); the study reports it beside every
rest-start case.  T is every pure delay between the controller and the tyres:
the CAN delays (actuator and sensor path) and the steering actuator's dead time
(``[actuator] dead_time_s``, 0.24 s on ``real-car``), for no command reaches the
wheels before all of them have passed.  The actuator's lag is not in T: a lag
passes a command at once (slowly at first), so the car is no longer blind.  With ``--offset-m D`` the car also starts D metres to the
side (a lateral step the controller is not told about); the bound is then
|D| + y_blind from rest and |D| from the steady state (a settled car keeps
its offset while it cannot steer).
"""

from __future__ import annotations

import time
from typing import NamedTuple

from dobdrive.agent.errors import RunInterrupted
from dobdrive.agent.params import NOMINAL_POINT, PAPER_BOX
from dobdrive.agent.status import RunStatus
from dobdrive.scenarios.api import finished, fmt_m, run_case
from dobdrive.scenarios.config import Scenario, load_scenario

__all__ = ["DEFAULT_DELAYS_S", "STUDY_CONTROLLERS", "study_points", "blind_bound_m", "blind_delay_s", "delay_study",
           "findings",
           "format_table", "plot", "run_delay_study_command"]

DEFAULT_DELAYS_S = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
STUDY_CONTROLLERS = ("pd", "pd+cdob", "pd+pdob", "pd+smith", "lqr+predictor")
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


def blind_bound_m(speed_mps: float, curvature_1pm: float, delay_s: float, preview_m: float) -> float:
    """y_blind = 1/2 V^2 kappa T^2 + l_s V kappa T [m]: how far a car that cannot steer for T seconds drifts."""
    kappa = abs(curvature_1pm)
    return 0.5 * speed_mps**2 * kappa * delay_s**2 + preview_m * speed_mps * kappa * delay_s


def blind_delay_s(scenario: Scenario) -> float:
    """T of the blind bound [s]: the CAN delays of both paths and the steering actuator's dead time."""
    return scenario.actuator_delay_s + scenario.sensor_delay_s + scenario.actuator.dead_time_s


def delay_study(delays_s=DEFAULT_DELAYS_S, scenario: Scenario | None = None, points=None,
                controllers=STUDY_CONTROLLERS, on_result=None) -> list[dict]:
    """Rows with delay_s, controller, corner, speed_kmh, mass_kg, status, stable, rms/max, reference_rms_m
    (and, from a rest start, blind_bound_m and max_over_bound).

    Ctrl-C or SIGTERM raises :class:`dobdrive.agent.errors.RunInterrupted` with the rows that finished.
    """
    rows = []
    try:
        _study(rows, delays_s, scenario or load_scenario("paper-delay"), points or study_points(), controllers,
               on_result)
    except KeyboardInterrupt as stop:
        raise RunInterrupted(rows) from stop
    return rows


def _study(rows, delays_s, base, points, controllers, on_result) -> None:
    for name, speed, mass in points:
        corner = base.with_overrides(speed_kmh=speed, mass_kg=mass, cases=())
        reference = finished(run_case(corner.with_overrides(actuator_delay_s=0.0), "pd"))
        for delay in delays_s:
            case = corner.with_overrides(actuator_delay_s=float(delay))
            bound = None
            if case.start == "rest" or case.start_offset_m:
                from dobdrive.scenarios.api import make_road

                drift = blind_bound_m(case.speed_mps, make_road(case).curvature_at(0.0), blind_delay_s(case),
                                      case.params.preview_distance_m)
                bound = abs(case.start_offset_m) + (drift if case.start == "rest" else 0.0)
            for controller in controllers:
                result = finished(run_case(case, controller))
                s = result.summary
                rows.append({
                    "delay_s": float(delay),
                    "controller": result.controller,
                    "corner": name,
                    "speed_kmh": speed,
                    "mass_kg": mass,
                    "start": case.start,
                    "start_offset_m": case.start_offset_m,
                    "status": s["status"],
                    "stable": s["stable"],
                    "event": s["event"],
                    "unstable_at_s": s["unstable_at_s"],
                    "rms_lateral_m": s["rms_lateral_m"],
                    "max_lateral_m": s["max_lateral_m"],
                    "reference_rms_m": reference.rms_lateral_m,
                    "blind_bound_m": bound,
                    "blind_delay_s": blind_delay_s(case),
                    "max_over_bound": (s["max_lateral_m"] / bound if bound and s["max_lateral_m"] is not None else None),
                    "delay_estimate_s": (float(result.trace.delay_estimate_s[-1])
                                         if result.trace.steps and result.trace.extra.get("has_delay_estimate")
                                         else None),
                })
                if on_result:
                    on_result(rows[-1])


class _Rows(NamedTuple):
    """The rows of a delay study, indexed for its findings."""

    rows: list[dict]
    by: dict  # (corner, controller, delay_s) -> row
    corners: list[str]  # in the order of the rows
    delays: list[float]  # sorted [s]

    @classmethod
    def of(cls, rows: list[dict]) -> _Rows:
        """The rows with their index and their corners and delays."""
        return cls(rows, {(r["corner"], r["controller"], r["delay_s"]): r for r in rows},
                   list(dict.fromkeys(r["corner"] for r in rows)), sorted({r["delay_s"] for r in rows}))


def findings(rows: list[dict]) -> list[str]:
    """Plain sentences about what the rows show (no claim is assumed)."""
    study = _Rows.of(rows)
    return [line for finding, subject in _findings_in_order(study) if (line := finding(study, *subject)) is not None]


def _findings_in_order(study: _Rows):
    """(finding, its arguments after the rows) in the order the sentences are printed: PD's delay limit per
    corner, the published CDOB, then each other controller's stability and its figures per corner."""
    for corner in study.corners:
        yield _pd_limit, (corner,)
    yield _cdob_drift, ()
    for controller in dict.fromkeys(r["controller"] for r in study.rows):
        if controller in ("pd", "pd+cdob"):
            continue
        yield _stability, (controller,)
        for corner in study.corners:
            yield _corner_figures, (controller, corner)


def _pd_limit(study: _Rows, corner: str) -> str | None:
    """Up to which delay PD alone is stable at ``corner`` (None if it is stable at every delay or not run)."""
    if (corner, "pd", study.delays[0]) not in study.by:
        return None
    pd_unstable = [d for d in study.delays if study.by[(corner, "pd", d)]["stable"] is False]
    if not pd_unstable:
        return None
    stable_below = [d for d in study.delays if d < pd_unstable[0]]
    if stable_below:
        return (f"{corner}: PD alone is stable up to {max(stable_below):g} s and unstable from "
                f"{pd_unstable[0]:g} s of delay.")
    return f"{corner}: PD alone is unstable at every delay studied (from {pd_unstable[0]:g} s)."


def _cdob_drift(study: _Rows) -> str | None:
    """How often the published CDOB left the 10 m band, and why (None if it was not run)."""
    cdob = [r for r in study.rows if r["controller"] == "pd+cdob"]
    if not cdob:
        return None
    drifted = [r for r in cdob if r["stable"] is False]
    if not drifted:
        return "Published CDOB: stayed within the 10 m band in every case."
    return (f"Published CDOB: left the 10 m band in {len(drifted)} of {len(cdob)} cases "
            f"(earliest at t = {min(r['unstable_at_s'] for r in drifted):.2f} s); {CDOB_REASON}.")


def _stability(study: _Rows, controller: str) -> str:
    """Whether ``controller`` is stable in every case, or in which it is not."""
    bad = [r for r in study.rows if r["controller"] == controller and r["stable"] is not True]
    if not bad:
        return f"{controller}: stable in every case."
    return (f"{controller}: NOT stable in {len(bad)} case{'' if len(bad) == 1 else 's'}: "
            + ", ".join(f"{r['corner']}@{r['delay_s']:g}s" for r in bad))


def _corner_figures(study: _Rows, controller: str, corner: str) -> str | None:
    """``controller``'s figures at ``corner`` over its stable runs: against the blind bound (a rest start or an
    offset step), else against the undelayed PD (None if no run was stable)."""
    ok = [r for r in study.rows if r["controller"] == controller and r["corner"] == corner and r["stable"]]
    if not ok:
        return None
    if ok[0]["blind_bound_m"] is not None:
        return _against_blind_bound(controller, corner, ok)
    ratios = [r["rms_lateral_m"] / r["reference_rms_m"] for r in ok if r["reference_rms_m"]]
    if not ratios:  # the undelayed PD is unstable here (a real car): no reference to compare with
        return (f"{corner}: {controller} RMS {fmt_m(min(r['rms_lateral_m'] for r in ok))} to "
                f"{fmt_m(max(r['rms_lateral_m'] for r in ok))} (the undelayed PD is unstable here)")
    return (f"{corner}: {controller} RMS at most {max(ratios):.3g} x the undelayed PD's"
            + _delay_growth(study, controller, corner) + ".")


def _against_blind_bound(controller: str, corner: str, ok: list[dict]) -> str | None:
    """The worst max |y| / blind bound of the delayed stable runs ``ok`` (None if none has a ratio)."""
    bounded = [r for r in ok if r["max_over_bound"] is not None and r["delay_s"] > 0]
    if not bounded:
        return None
    worst = max(bounded, key=lambda r: r["max_over_bound"])
    return (f"{corner}: {controller} max |y| at most {worst['max_over_bound']:.2f} x the blind bound "
            f"(at {worst['delay_s']:g} s: {fmt_m(worst['max_lateral_m'])} against "
            f"{fmt_m(worst['blind_bound_m'])}).")


def _delay_growth(study: _Rows, controller: str, corner: str) -> str:
    """'; RMS(1.0 s) / RMS(0.1 s) = ...' (and against 0 s) when those runs are there and stable, else ''."""
    lo, hi = study.by.get((corner, controller, 0.1)), study.by.get((corner, controller, 1.0))
    if not (lo and hi and lo["stable"] and hi["stable"]):
        return ""
    text = f"; RMS(1.0 s) / RMS(0.1 s) = {hi['rms_lateral_m'] / lo['rms_lateral_m']:.3g}"
    lo0 = study.by.get((corner, controller, 0.0))
    if lo0 and lo0["stable"]:
        text += f", RMS(1.0 s) / RMS(0 s) = {hi['rms_lateral_m'] / lo0['rms_lateral_m']:.3g}"
    return text


def _cell(row) -> str:
    status = row["status"]
    lead_in = "lead-in" in (row["event"] or "")
    if status == RunStatus.UNSTABLE:
        return f"lead-in diverged t={row['unstable_at_s']:.1f}s" if lead_in else f"unstable t={row['unstable_at_s']:.1f}s"
    if status == RunStatus.LEFT_ROAD:
        return f"lead-in off road t={row['unstable_at_s']:.1f}s" if lead_in else f"off road t={row['unstable_at_s']:.1f}s"
    if status == RunStatus.CONTROLLER_ERROR:
        return "controller error"
    return f"{row['rms_lateral_m']:.2e}/{row['max_lateral_m']:.2e}"


def format_table(rows: list[dict]) -> str:
    """Text table: one block per corner, RMS/max [m] per controller and delay (and the blind bound from rest)."""
    lines = []
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    for corner in dict.fromkeys(r["corner"] for r in rows):
        lines += _corner_block([r for r in rows if r["corner"] == corner], controllers)
    return "\n".join(lines)


def _corner_block(sub: list[dict], controllers: list[str]) -> list[str]:
    """The table's lines of one corner: its heading, a line per delay, the lead-in events."""
    first = sub[0]
    rest = first["blind_bound_m"] is not None or first["start"] == "rest"
    lines = _block_heading(first, rest)
    lines.append(f"  {'delay s':>8}" + "".join(f"{c:>22}" for c in controllers)
                 + (f"{'blind bound':>13}" if rest else "") + f"{'N^ s':>8}")
    for delay in dict.fromkeys(r["delay_s"] for r in sub):
        lines.append(_delay_line(delay, {r["controller"]: r for r in sub if r["delay_s"] == delay}, controllers, rest))
    lines += [f"  {r['controller']} at {r['delay_s']:g} s: {r['event']}" for r in sub
              if r["event"] and "lead-in" in r["event"]]
    return lines


def _block_heading(first: dict, rest: bool) -> list[str]:
    """A corner's first line (its speed, mass, start and the undelayed PD's RMS), and from rest the actuator's
    dead time that the blind bound counts."""
    offset = f" with a {first['start_offset_m']:+g} m offset step" if first.get("start_offset_m") else ""
    lines = [f"{first['corner']}: {first['speed_kmh']:g} km/h, {first['mass_kg']:g} kg, {first['start']} start{offset}; "
             f"undelayed PD reference RMS {fmt_m(first['reference_rms_m'])}; cells: RMS/max [m]"]
    dead = (first.get("blind_delay_s") or 0.0) - first["delay_s"]
    if rest and dead > 1e-9:
        lines.append(f"  the blind bound counts the actuator's dead time: T = CAN delay + {dead:g} s")
    return lines


def _delay_line(delay: float, cells: dict, controllers: list[str], rest: bool) -> str:
    """One line of a corner's block: the delay [s], a cell per controller, the blind bound [m] and N^ [s]."""
    est = next((r["delay_estimate_s"] for r in cells.values() if r["delay_estimate_s"] is not None), None)
    bound = next(iter(cells.values()))["blind_bound_m"]
    return (f"  {delay:>8g}" + "".join(f"{_cell(cells[c]):>22}" for c in controllers)
            + (f"{bound:>13.3g}" if rest and bound is not None else "")
            + (f"{est:>8.2f}" if est is not None else ""))


def plot(rows: list[dict], path) -> None:
    """RMS against delay, log scale, one panel per corner; unstable cases marked at the top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    corners = list(dict.fromkeys(r["corner"] for r in rows))
    fig, axes = plt.subplots(1, len(corners), figsize=(3.6 * len(corners), 3.6), sharey=True, squeeze=False)
    top = max((r["rms_lateral_m"] for r in rows if r["stable"]), default=1.0) * 3
    for ax, corner in zip(axes[0], corners):
        _plot_corner(ax, [r for r in rows if r["corner"] == corner], top)
    axes[0][0].set_ylabel("RMS lateral deviation [m] (x: unstable)")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle(f"{rows[0]['start']} start: lateral RMS against actuator delay")
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)


def _plot_corner(ax, sub: list[dict], top: float) -> None:
    """One corner's panel: a line per controller over its stable runs, x at ``top`` [m] (a lane each) for the
    unstable ones, the undelayed PD dashed."""
    for lane, controller in enumerate(dict.fromkeys(r["controller"] for r in sub)):
        pts = [r for r in sub if r["controller"] == controller]
        xs = [r["delay_s"] for r in pts if r["stable"]]
        ys = [r["rms_lateral_m"] for r in pts if r["stable"]]
        line, = ax.plot(xs, ys, marker="o", label=controller)
        bad = [r["delay_s"] for r in pts if not r["stable"]]
        if bad:
            ax.plot(bad, [top * 2.0**lane] * len(bad), "x", color=line.get_color(), markersize=9)
    if sub[0]["reference_rms_m"] is not None:  # None: the undelayed PD itself is unstable here (a result)
        ax.axhline(sub[0]["reference_rms_m"], color="k", linestyle="--", label="undelayed PD")
    ax.set_yscale("log")
    ax.set_xlabel("CAN delay [s]")
    ax.set_title(f"{sub[0]['corner']}: {sub[0]['speed_kmh']:g} km/h, {sub[0]['mass_kg']:g} kg")
    ax.grid(True, which="both", alpha=0.3)


def run_delay_study_command(args, progress) -> int:
    """``dobdrive delay-study``."""
    from dobdrive.scenarios.output.files import check_writable, report_study
    from dobdrive.scenarios.studies.command import study_rows

    delays = tuple(args.delays) if args.delays else DEFAULT_DELAYS_S
    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    scenario = _scenario_of(args)
    for delay in delays:
        scenario.with_overrides(actuator_delay_s=delay)  # validates every delay before the runs
    controllers = _checked_controllers(scenario, args.controller)
    points = study_points()[:1] if args.corners == "nominal" else study_points()
    t0 = time.perf_counter()
    rows = study_rows(lambda on_result: delay_study(delays, scenario, points, controllers, on_result=on_result),
                      len(points) * len(delays) * len(controllers), "delay-study", progress, args.json, format_table)
    wall = time.perf_counter() - t0
    text, lines = ("", []) if args.json else (format_table(rows), findings(rows))
    return report_study(rows, text, lines, f"{len(rows)} runs in {wall:.3g} s", plot_path, plot, args.json)


def _scenario_of(args) -> Scenario:
    """``--scenario`` with the command line's host, plant, start, offset step, discretisation, route and real
    parts (``--actuator``, ``--sensors``)."""
    from dobdrive.scenarios.config import nested_overrides, route_overrides

    real = {}
    for section in ("actuator", "sensors"):
        if getattr(args, section, None):
            real.update(nested_overrides(section, getattr(args, section)))
    return load_scenario(args.scenario).with_overrides(host=args.host, plant=args.plant, start=args.start,
                                                       start_offset_m=args.offset_m,
                                                       discretization=args.discretization, **route_overrides(args),
                                                       **real)


def _checked_controllers(scenario: Scenario, names) -> tuple[str, ...]:
    """``--controller`` (default :data:`STUDY_CONTROLLERS`) without repeats, each checked to exist before the runs."""
    from dobdrive.scenarios.api import controller_class

    controllers = tuple(dict.fromkeys(names or STUDY_CONTROLLERS))
    for name in controllers:
        controller_class(scenario, name)
    return controllers
