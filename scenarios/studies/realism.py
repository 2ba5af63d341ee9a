"""The realism study: how far the paper's design, and every other controller, survives a real car.

For each controller, at the four corners of Table II, the car gets one
more real part per rung of a ladder:

1. ``ideal``          the car of every figure before: instant steering, exact sensors, linear tyres;
2. ``+ sensors``      Autoware's sample sensor noise (1 cm lateral position, 1e-4 rad heading);
3. ``+ lag``          a first-order steering lag of 0.27 s;
4. ``+ dead time``    and 0.24 s of actuator dead time;
5. ``+ limits``       the whole ``autoware-sample`` actuator (5 rad/s rate limit, +-1 rad);
6. ``+ Pacejka tyres`` CommonRoad's single-track drift model (``--plant commonroad-std``), mu = 1;
7. ``+ mu = 0.5``     a wet road: a friction zone of mu = 0.5 over the whole lap.

Each cell is stable or not, the RMS and maximum of the *true* deviation, and
each controller's first rung where it breaks (is unstable at some corner).
Beside the built-in controllers the study runs the PD that ``dobdrive design
--actuator autoware-sample`` suggests for the box (:data:`DESIGNED_PD`) and the
paper's DOB with the actuator in its nominal model on top of it.  The runs are
independent; ``workers`` share them over processes.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor

from dobdrive.agent.actuator import AUTOWARE_SAMPLE, IDEAL
from dobdrive.agent.errors import RunInterrupted
from dobdrive.agent.road import FrictionZone
from dobdrive.agent.sensors import AUTOWARE_SAMPLE_SENSORS, IDEAL_SENSORS
from dobdrive.agent.status import RunStatus
from dobdrive.scenarios.api import finished, fmt_m, make_road, run_case
from dobdrive.scenarios.config import Scenario, load_scenario

__all__ = ["RUNGS", "STUDY_CONTROLLERS", "rung_scenario", "realism_study", "findings", "format_table", "plot",
           "run_command"]

# the PD that `dobdrive design --vertices --actuator autoware-sample` suggests for the paper's box (the
# admissible region is empty there; mixed sensitivity dropped), and the DOB whose nominal model has the actuator
DESIGNED_PD = {"kd": 1.462, "kp": 0.003861}
CONFIGURED = {
    "pd (designed)": ("pd", DESIGNED_PD),
    "pd+dob (designed, with-actuator)": ("pd+dob", {**DESIGNED_PD, "nominal_model": "with-actuator"}),
}
STUDY_CONTROLLERS = ("pd", "pd+dob", "lqr", "stanley", "pd+pdob", "lqr+predictor", "pd (designed)",
                     "pd+dob (designed, with-actuator)", "lqr+actuator")
WET_FRICTION = 0.5
RUNGS = ("ideal", "+ sensors", "+ lag", "+ dead time", "+ limits", "+ Pacejka tyres", "+ mu = 0.5")
_LAG_ONLY = AUTOWARE_SAMPLE.__class__("lag", time_constant_s=AUTOWARE_SAMPLE.time_constant_s)
_LAG_AND_DEAD_TIME = AUTOWARE_SAMPLE.__class__("lag + dead time", dead_time_s=AUTOWARE_SAMPLE.dead_time_s,
                                               time_constant_s=AUTOWARE_SAMPLE.time_constant_s)


def rung_scenario(base: Scenario, rung: str, road_length_m: float) -> Scenario:
    """The scenario of one rung of the ladder (each rung keeps every part of the rungs below it); the wet road's
    zone covers ``road_length_m``."""
    index = RUNGS.index(rung)
    actuator = [IDEAL, IDEAL, _LAG_ONLY, _LAG_AND_DEAD_TIME, AUTOWARE_SAMPLE, AUTOWARE_SAMPLE, AUTOWARE_SAMPLE][index]
    fields = {"actuator": actuator, "sensors": AUTOWARE_SAMPLE_SENSORS if index >= 1 else IDEAL_SENSORS,
              "plant": "commonroad-std" if index >= 5 else base.plant, "friction_zones": ()}
    if index >= 6:  # the whole road (a loop's zones repeat every lap)
        fields["friction_zones"] = (FrictionZone(0.0, float(road_length_m), WET_FRICTION, "wet"),)
    return base.with_overrides(**fields)


def _configured(scenario: Scenario, name: str) -> tuple[Scenario, str]:
    """A study entry as (scenario, controller): a controller's name, or one of :data:`CONFIGURED`."""
    if name in CONFIGURED:
        controller, overrides = CONFIGURED[name]
        return scenario.with_overrides(**overrides), controller
    return scenario, name


def _run(job):
    """One cell (a picklable job for a worker process): the summary's figures."""
    scenario, name, rung, corner = job
    scenario, controller = _configured(scenario, name)
    result = finished(run_case(scenario, controller))
    s = result.summary
    return {"controller": name, "rung": rung, "corner": corner, "speed_kmh": s["speed_kmh"],
            "mass_kg": s["mass_kg"], "status": s["status"], "stable": s["stable"], "event": s["event"],
            "rms_lateral_m": s["rms_lateral_m"], "max_lateral_m": s["max_lateral_m"],
            "measured_rms_lateral_m": s.get("measured_rms_lateral_m"), "plant": s["plant"],
            "actuator": s["actuator"], "sensors": s["sensors"]}


def realism_study(base: Scenario | None = None, controllers=STUDY_CONTROLLERS, rungs=RUNGS, workers: int = 1,
                  on_result=None) -> list[dict]:
    """Rows (controller, rung, corner, status, stable, rms / max of the true deviation) for every cell.

    ``base``: the scenario whose ``cases`` are the corners (default ``paper-ellipse``: Table II, rest start).
    Ctrl-C or SIGTERM raises :class:`dobdrive.agent.errors.RunInterrupted` with the rows that finished.
    """
    base = base or load_scenario("paper-ellipse")
    names = base.case_names()
    length = make_road(base).length_m
    jobs = [(rung_scenario(case, rung, length), controller, rung, corner)
            for controller in controllers for rung in rungs
            for corner, case in zip(names, base.case_scenarios())]
    rows = []
    try:
        if workers > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for row in pool.map(_run, jobs):
                    rows.append(row)
                    if on_result:
                        on_result(row)
        else:
            for job in jobs:
                rows.append(_run(job))
                if on_result:
                    on_result(rows[-1])
    except (RunInterrupted, KeyboardInterrupt):
        raise RunInterrupted(partial=rows) from None
    return rows


def first_break(rows, controller: str, rungs=RUNGS) -> str | None:
    """The first rung at which ``controller`` is unstable (or leaves the road) at some corner; None if never."""
    for rung in rungs:
        cells = [r for r in rows if r["controller"] == controller and r["rung"] == rung]
        if any(r["stable"] is False for r in cells):
            return rung
    return None


def _cell(row) -> str:
    if row is None:
        return "-"
    if row["stable"] is False:
        return "unstable"
    if row["status"] != RunStatus.OK:
        return row["status"]
    return fmt_m(row["rms_lateral_m"], 2).removesuffix(" m")


def _rungs_of(rows) -> list[str]:
    """The rungs the rows hold, in the ladder's order."""
    return [rung for rung in RUNGS if any(r["rung"] == rung for r in rows)]


def format_table(rows) -> str:
    """One block per controller: rungs down, corners across (RMS of the true deviation [m])."""
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    corners = list(dict.fromkeys(r["corner"] for r in rows))
    rungs = _rungs_of(rows)
    index = {(r["controller"], r["rung"], r["corner"]): r for r in rows}
    lines = ["RMS of the true lateral deviation [m] per rung of the ladder (each rung adds to the ones above)"]
    for controller in controllers:
        lines.append("")
        lines.append(f"{controller}: breaks at {first_break(rows, controller, rungs) or 'no rung'}")
        lines.append(f"  {'rung':<16}" + "".join(f"{c:>11}" for c in corners))
        for rung in rungs:
            lines.append(f"  {rung:<16}" + "".join(f"{_cell(index.get((controller, rung, c))):>11}" for c in corners))
    return "\n".join(lines)


# the paper's claim PD+DOB <= 0.55 PD, checked for its gains and for the designed ones: (PD, PD+DOB, whose)
_DOB_CLAIMS = (("pd", "pd+dob", "the paper's"), ("pd (designed)", "pd+dob (designed, with-actuator)", "the designed"))


def findings(rows) -> list[str]:
    """Per rung, which controllers survive at every corner; the paper's claims against the ladder."""
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    rungs = _rungs_of(rows)
    out = [_survivors(rows, controllers, rung) for rung in rungs]
    for pd_name, dob_name, label in _DOB_CLAIMS:
        out += _dob_claim(rows, rungs, pd_name, dob_name, label)
    return out


def _survivors(rows, controllers: list[str], rung: str) -> str:
    """Which controllers are stable at every corner of ``rung``."""
    alive = [c for c in controllers if all(r["stable"] for r in rows if r["controller"] == c and r["rung"] == rung)]
    return f"{rung}: {', '.join(alive) if alive else 'no controller'} stable at every corner"


def _dob_claim(rows, rungs: list[str], pd_name: str, dob_name: str, label: str) -> list[str]:
    """PD+DOB <= 0.55 PD at each rung, for the pair ``pd_name``, ``dob_name`` (nothing if either was not run)."""
    pd, dob = ({(r["rung"], r["corner"]): r for r in rows if r["controller"] == name} for name in (pd_name, dob_name))
    if not (pd and dob):
        return []
    corners = list(dict.fromkeys(r["corner"] for r in rows))
    return [_dob_claim_at(rung, [(pd.get((rung, c)), dob.get((rung, c))) for c in corners], label) for rung in rungs]


def _dob_claim_at(rung: str, pairs: list, label: str) -> str:
    """The claim at one rung from its (PD row, PD+DOB row) per corner: the range of RMS ratios and whether the
    claim holds, or that it cannot be checked (a pair is missing, unstable or without an RMS)."""
    ratios = [b["rms_lateral_m"] / a["rms_lateral_m"] for a, b in pairs if _both_have_rms(a, b)]
    if len(ratios) == len(pairs) and ratios:
        verdict = "holds" if max(ratios) <= 0.55 else "does NOT hold"
        return (f"{label} PD+DOB <= 0.55 PD at {rung}: PD+DOB / PD {min(ratios):.2f}-{max(ratios):.2f}, "
                f"{verdict}")
    return f"{label} PD+DOB <= 0.55 PD at {rung}: cannot be checked (a loop is unstable)"


def _both_have_rms(a, b) -> bool:
    """Whether both rows are there, stable and with a nonzero RMS."""
    return bool(a and b and a["stable"] and b["stable"] and a["rms_lateral_m"] and b["rms_lateral_m"])


def plot(rows, path) -> None:
    """Controllers x rungs: the worst corner's RMS (log colour), unstable cells crossed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    rungs = _rungs_of(rows)
    worst, broken = _worst_corners(rows, controllers, rungs)
    fig, ax = plt.subplots(figsize=(10, 0.6 * len(controllers) + 2.5))
    image = ax.imshow(np.log10(worst), cmap="viridis_r", aspect="auto", vmin=-5, vmax=0)
    _label_cells(ax, worst, broken)
    ax.set_xticks(range(len(rungs)), rungs, rotation=25, ha="right")
    ax.set_yticks(range(len(controllers)), controllers)
    fig.colorbar(image, ax=ax, label="log10 worst-corner RMS of the true deviation [m]")
    ax.set_title("Which controllers survive a real car (Table II corners; each rung adds to the ones left of it)")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _worst_corners(rows, controllers: list[str], rungs: list[str]):
    """(worst, broken), controllers x rungs: the worst corner's RMS [m] (NaN if a cell has none) and whether the
    controller is unstable at some corner of the rung."""
    import numpy as np

    worst = np.full((len(controllers), len(rungs)), np.nan)
    broken = np.zeros_like(worst, dtype=bool)
    for i, c in enumerate(controllers):
        for j, rung in enumerate(rungs):
            cells = [r for r in rows if r["controller"] == c and r["rung"] == rung]
            if any(r["stable"] is False for r in cells):
                broken[i, j] = True
            elif cells and all(r["rms_lateral_m"] for r in cells):
                worst[i, j] = max(r["rms_lateral_m"] for r in cells)
    return worst, broken


def _label_cells(ax, worst, broken) -> None:
    """Each cell's text: 'unstable' in red, else the worst RMS [m] (or '-')."""
    import numpy as np

    for i in range(worst.shape[0]):
        for j in range(worst.shape[1]):
            text = "unstable" if broken[i, j] else (f"{worst[i, j]:.2g}" if np.isfinite(worst[i, j]) else "-")
            ax.text(j, i, text, ha="center", va="center", fontsize=8, color="red" if broken[i, j] else "white")


def run_command(args, progress) -> int:
    """``dobdrive realism-study``."""
    from dobdrive.scenarios.output.files import check_writable, report_study
    from dobdrive.scenarios.studies.command import study_rows

    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    base = load_scenario(args.scenario)
    if args.host:
        base = base.with_overrides(host=args.host)
    if args.start:
        base = base.with_overrides(start=args.start)
    controllers = _checked_entries(base, args.controller)
    rungs = _checked_rungs(args.rungs)
    total = len(controllers) * len(rungs) * len(base.case_names())
    t0 = time.perf_counter()
    rows = study_rows(lambda on_result: realism_study(base, controllers, rungs, args.workers, on_result=on_result),
                      total, "realism-study", progress, args.json, format_table)
    wall = time.perf_counter() - t0
    text, lines = ("", []) if args.json else (format_table(rows), findings(rows))
    return report_study(rows, text, lines, f"{len(rows)} runs in {wall:.3g} s on {base.name}", plot_path, plot,
                        args.json)


def _checked_entries(base: Scenario, names) -> tuple[str, ...]:
    """``--controller`` (default :data:`STUDY_CONTROLLERS`) without repeats, each entry checked to exist (a
    controller's name, or one of :data:`CONFIGURED`) before the runs."""
    from dobdrive.scenarios.api import controller_class

    entries = tuple(dict.fromkeys(names or STUDY_CONTROLLERS))
    for name in entries:
        scenario, controller = _configured(base, name)
        controller_class(scenario, controller)
    return entries


def _checked_rungs(names) -> tuple[str, ...]:
    """``--rungs`` (default all of :data:`RUNGS`), each checked to be a rung of the ladder."""
    rungs = tuple(names) if names else RUNGS
    for rung in rungs:
        if rung not in RUNGS:
            from dobdrive.agent.errors import ScenarioError

            raise ScenarioError(f"rungs: unknown rung {rung!r} (allowed: {', '.join(repr(r) for r in RUNGS)})")
    return rungs
