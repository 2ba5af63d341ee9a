"""``dobdrive discretization-study``: which discretisation of the observers' filters, and how slow a sampling.

The paper discretises everything by ZOH.  Its introduction cites two open
points: backward difference, bilinear (Tustin) and Al-Alaoui discretisations
of a DOB behave differently (its ref. [16] finds bilinear and Al-Alaoui
significantly better than backward difference), and for a discrete DOB the
ratio of the Q filter's time constant to the sampling time matters for
stability (ref. [18]).  This study answers both for the vehicle:

1. **Table II per method.**  The four corners of the uncertainty box (and
   the crosswind case) with ``pd`` and ``pd+dob``, at the scenario's sampling
   time, the observers' filters (Q, Q/G_n) discretised by each method; the
   plant is always the exact ZOH.
2. **Sampling-time sweep.**  For each method and each Ts (plant
   rediscretised at each): whether Q(z) and Q/G_n(z) are stable, the
   closed loop's spectral radius at every corner (eigenvalues of the loop the
   engine steps, composed from the plant's ZOH matrices and the controller's
   own realisation, :func:`loop_radius`), and the RMS of the 60 s runs.  The
   largest Ts at which the DOB loop is stable at every corner is then found
   by bisection between the grid points.

The PD keeps its continuous-time meaning across the sweep: a ``backward``
PD's per-sample gain ``kd`` [rad/m] becomes ``kd * Ts0`` [rad s/m] in the
``backward-ts`` form (identical at the scenario's Ts0), so the derivative
action does not shrink with the sampling time.

A method whose filter cannot be built at some Ts (improper, singular
algebraic loop) is a result of the study, reported in its row, not a crash.
"""

from __future__ import annotations

import time

import numpy as np

from dobdrive.agent.discretize import DISCRETIZATIONS, Q_CDOB_DEN_S, Q_DOB_DEN_S
from dobdrive.agent.errors import InputError, ScenarioError
from dobdrive.scenarios.studies.discretization_loop import (JORDAN_CLUSTER, MARGIN, jordan_at_one, loop_matrix,
                                                            loop_radius, loop_verdict, verdict_of_radius)
from dobdrive.scenarios.studies.discretization_report import findings, format_report, plot

__all__ = ["run_study", "loop_radius", "loop_verdict", "jordan_at_one", "DEFAULT_SAMPLE_TIMES_S", "format_report", "plot",
           "findings", "MARGIN"]

DEFAULT_SAMPLE_TIMES_S = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.07, 0.1)
BISECTIONS = 14  # halvings of the bracket between two grid points: the limit to ~1e-4 of the bracket


def _pd_at(scenario, sample_time_s: float, method: str):
    """``scenario`` at ``sample_time_s`` with the filters by ``method``, the PD kept in continuous time."""
    overrides = {"sample_time_s": sample_time_s, "discretization": method}
    if scenario.pd_form == "backward":
        overrides.update(pd_form="backward-ts", kd=scenario.kd * scenario.sample_time_s)
    return scenario.with_overrides(**overrides)


def _filters(case) -> dict:
    """Q(z) and Q/G_n(z) of an observer case: stable?  (and the plain quotient a realisation without the
    cancellation of common factors would carry)."""
    controller = case.controller
    q = controller.q_filter
    ratio = controller._q_over_gn.tf
    raw = q.quotient_uncancelled(controller.nominal)
    poles = raw.poles() if raw.order else np.zeros(0)
    raw_radius = float(np.max(np.abs(poles))) if raw.order else 0.0
    verdict = verdict_of_radius(raw_radius)
    if verdict == "marginal" and _repeated_on_circle(poles):
        verdict = "unstable"  # a repeated pole on the unit circle: the impulse response grows like k
    return {"q_stable": q.is_stable(), "q_over_gn_stable": ratio.is_stable(),
            "q_over_gn_order": ratio.order, "q_over_gn_max_pole": float(np.max(np.abs(ratio.poles()))) if ratio.order else 0.0,
            "uncancelled_order": raw.order, "uncancelled_max_pole": raw_radius,
            "uncancelled_verdict": verdict}


def _repeated_on_circle(poles) -> bool:
    """Whether two of a transfer function's poles on the unit circle coincide (within :data:`JORDAN_CLUSTER`: a
    double root is found to about sqrt(eps)); a transfer function's repeated pole is one Jordan block."""
    on = [p for p in poles if abs(abs(p) - 1.0) <= JORDAN_CLUSTER]
    return any(abs(a - b) <= JORDAN_CLUSTER for i, a in enumerate(on) for b in on[i + 1:])


def _build(scenario, controller: str):
    from dobdrive.scenarios.api import build_case

    return build_case(scenario, controller).case


def _sweep_point(corners, method: str, sample_time_s: float, simulate: bool) -> dict:
    """One (method, Ts): filters, the loops' radii at every corner, and (``simulate``) the runs' RMS."""
    from dobdrive.scenarios.api import finished, run_case

    row = {"method": method, "sample_time_s": sample_time_s, "radius": {}, "cdob_radius": {}, "pd_radius": {},
           "verdicts": {"pd+dob": {}, "pd+cdob": {}, "pd": {}}, "cdob_jordan": {},
           "dob_rms_m": {}, "dob_status": {}, "dob_unstable_at_s": {}, "error": None}
    try:
        for name, corner in corners:
            scenario = _pd_at(corner, sample_time_s, method)
            case = _build(scenario, "pd+dob")
            if "q_stable" not in row:
                row.update(_filters(case))
            speed = scenario.speed_mps
            for controller, key, built in (("pd+dob", "radius", case), ("pd+cdob", "cdob_radius", None),
                                           ("pd", "pd_radius", None)):
                matrix = loop_matrix(built or _build(scenario, controller), speed)
                row[key][name], row["verdicts"][controller][name] = loop_verdict(matrix)
                if controller == "pd+cdob":
                    row["cdob_jordan"][name] = jordan_at_one(matrix)
            if simulate:
                result = finished(run_case(scenario, "pd+dob"))
                row["dob_rms_m"][name] = result.rms_lateral_m if result.stable else None
                row["dob_status"][name] = result.summary["status"]
                row["dob_unstable_at_s"][name] = result.summary["unstable_at_s"]
    except InputError as exc:  # a filter that cannot be built at this Ts: a result
        row["error"] = str(exc)
    radii = list(row["radius"].values())
    row["worst_radius"] = max(radii) if radii and row["error"] is None else None
    verdicts = set(row["verdicts"]["pd+dob"].values())
    row["verdict"] = ("cannot be built" if row["worst_radius"] is None else
                      next(v for v in ("unstable", "marginal", "stable") if v in verdicts))
    row["note"] = _note(row)
    return row


def _note(row) -> str:
    ms = f"{1e3 * row['sample_time_s']:g} ms"
    method = row["method"]
    if row["error"]:
        return f"{row['error']} ({method} at {ms})"
    notes = []
    if not row["q_stable"]:
        notes.append(f"Q unstable with {method} at {ms}")
    if not row["q_over_gn_stable"]:
        notes.append(f"Q/G_n unstable with {method} at {ms} (largest pole |z| = {row['q_over_gn_max_pole']:.6g})")
    if row["verdict"] != "stable":
        worst = max(row["radius"], key=row["radius"].get)
        notes.append(f"DOB loop {row['verdict']} with {method} at {ms} (corner {worst}: spectral radius "
                     f"{row['radius'][worst]:.6f})")
    return "; ".join(notes)


# what counts as holding, per loop (the published CDOB would hold if it were at least marginally stable; it is not:
# its double pole at z = 1 is a Jordan block at every Ts)
ACCEPTED = {"pd+dob": ("stable",), "pd": ("stable",), "pd+cdob": ("stable", "marginal")}


def _stable_everywhere(corners, method: str, sample_time_s: float, controller: str) -> bool:
    try:
        return all(loop_verdict(loop_matrix(_build(_pd_at(c, sample_time_s, method), controller), c.speed_mps))[1]
                   in ACCEPTED[controller] for _, c in corners)
    except InputError:
        return False


RADIUS_KEYS = {"pd+dob": "radius", "pd+cdob": "cdob_radius", "pd": "pd_radius"}


def _grid_verdict(row, controller: str) -> str:
    if row["error"] is not None:
        return "cannot be built"
    verdicts = row["verdicts"][controller]
    return "stable" if verdicts and all(v in ACCEPTED[controller] for v in verdicts.values()) else "not stable"


def _limit(corners, method: str, rows, controller: str = "pd+dob") -> dict:
    """The largest grid Ts with ``controller``'s loop stable at every corner, and the limit bisected above it.

    The bracket is the first grid Ts that fails above the smallest one that
    holds (stability need not be monotone in Ts: the grid decides the bracket).
    """
    ordered = sorted((r for r in rows if r["method"] == method), key=lambda r: r["sample_time_s"])
    verdicts = [(r["sample_time_s"], _grid_verdict(r, controller)) for r in ordered]
    stable = [t for t, v in verdicts if v == "stable"]
    if not stable:
        return {"largest_stable_grid_s": None, "limit_s": None, "bracket_s": None}
    low, high = stable[0], None
    for t, v in verdicts:
        if t < stable[0]:
            continue
        if v == "stable":
            low = t
        else:
            high = t
            break
    if high is None:
        return {"largest_stable_grid_s": low, "limit_s": None, "bracket_s": [low, None]}
    bracket = [low, high]
    for _ in range(BISECTIONS):
        mid = 0.5 * (low + high)
        if _stable_everywhere(corners, method, mid, controller):
            low = mid
        else:
            high = mid
    return {"largest_stable_grid_s": bracket[0], "limit_s": low, "bracket_s": bracket}


def q_time_constant_s(den_s) -> float:
    """The slowest time constant of a Q(s) = 1 / den(s) [s] (1 / the smallest |pole|)."""
    return float(1.0 / np.min(np.abs(np.roots(den_s))))


def run_study(scenario, crosswind_scenario, methods=DISCRETIZATIONS, sample_times_s=DEFAULT_SAMPLE_TIMES_S,
              simulate: bool = True, on_step=None) -> dict:
    """The study (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Table II's scenario (its ``cases`` are the corners), e.g. ``paper-ellipse``.
    crosswind_scenario : Scenario or None
        The crosswind case (``pd`` and ``pd+dob``, zone RMS), e.g. ``paper-crosswind``.
    methods : sequence of str
        Discretisations of the observers' filters (``zoh``, ``tustin``, ``backward``, ``al-alaoui``).
    sample_times_s : sequence of float
        The sweep's sampling times [s], each in the scenario range [1e-4, 0.1] s.
    simulate : bool
        Also run each (method, Ts, corner) for its RMS (the verdicts come from the eigenvalues either way).
    on_step : callable, optional
        Called once per finished unit of work (progress).
    """
    from dobdrive.scenarios.api import finished, run_case
    from dobdrive.scenarios.studies.table2 import table_rows

    tick = on_step or (lambda: None)
    corners = list(zip(scenario.case_names(), scenario.case_scenarios()))
    table = []
    for method in methods:
        for row in table_rows(scenario.with_overrides(discretization=method), ("pd", "pd+dob")):
            per = row["controllers"]
            table.append({"method": method, "corner": row["corner"], "speed_kmh": row["speed_kmh"],
                          "mass_kg": row["mass_kg"], "pd_rms_m": per["pd"]["rms_lateral_m"],
                          "dob_rms_m": per["pd+dob"]["rms_lateral_m"], "dob_status": per["pd+dob"]["status"],
                          "ratio": row.get("ratio")})
        if crosswind_scenario is not None:
            wind = crosswind_scenario.with_overrides(discretization=method)
            pd, dob = finished(run_case(wind, "pd")), finished(run_case(wind, "pd+dob"))
            table.append({"method": method, "corner": "crosswind", "speed_kmh": wind.speed_kmh, "mass_kg": wind.mass_kg,
                          "pd_rms_m": pd.summary["zone_rms_lateral_m"], "dob_rms_m": dob.summary["zone_rms_lateral_m"],
                          "dob_status": dob.summary["status"],
                          "ratio": (dob.summary["zone_rms_lateral_m"] / pd.summary["zone_rms_lateral_m"]
                                    if pd.stable and dob.stable and pd.summary["zone_rms_lateral_m"] else None)})
        tick()
    sweep = []
    for method in methods:
        for ts in sample_times_s:
            sweep.append(_sweep_point(corners, method, float(ts), simulate))
            tick()
    limits = {method: _limit(corners, method, sweep, "pd+dob") for method in methods}
    cdob_limits = {method: _limit(corners, method, sweep, "pd+cdob") for method in methods}
    pd_limit = _limit(corners, methods[0], sweep, "pd")  # PD has no observer filters: one method suffices
    growth = _cdob_growth(corners, methods[0], scenario.sample_time_s)
    report = {"scenario": scenario.name, "crosswind_scenario": crosswind_scenario.name if crosswind_scenario else None,
              "sample_time_s": scenario.sample_time_s, "methods": list(methods),
              "sample_times_s": [float(t) for t in sample_times_s], "pd_form_in_sweep": "backward-ts",
              "kd_in_sweep_rad_s_per_m": scenario.kd * scenario.sample_time_s if scenario.pd_form == "backward" else scenario.kd,
              "q_dob_time_constant_s": q_time_constant_s(Q_DOB_DEN_S),
              "q_cdob_time_constant_s": q_time_constant_s(Q_CDOB_DEN_S),
              "table": table, "sweep": sweep, "limits": limits, "cdob_limits": cdob_limits, "pd_limit": pd_limit,
              "cdob_growth": growth}
    report["findings"] = findings(report)
    return report


def _cdob_growth(corners, method: str, sample_time_s: float) -> dict:
    """The CDOB loop's Jordan chain at z = 1 at one corner: the growth of y per second along it, against V dpsi."""
    name, corner = corners[0]
    scenario = _pd_at(corner, sample_time_s, method)
    matrix = loop_matrix(_build(scenario, "pd+cdob"), scenario.speed_mps)
    shifted = matrix - np.eye(len(matrix))
    eigenvector = np.linalg.svd(shifted)[2][-1]  # A v1 = v1
    chain = np.linalg.lstsq(shifted, eigenvector, rcond=None)[0]  # A v2 = v2 + v1: y(k) = y(0) + k v1[y]
    chain *= 1e-3 / chain[2]  # a heading error of 1 mrad
    state = chain.copy()
    for _ in range(int(round(1.0 / sample_time_s))):  # one second along the chain, by the loop itself
        state = matrix @ state
    return {"corner": name, "sample_time_s": sample_time_s, "dy_dt_mps": float(state[3] - chain[3]),
            "v_dpsi_mps": float(scenario.speed_mps * chain[2]), "heading_change_rad": float(state[2] - chain[2])}


# -- the command ----------------------------------------------------------------------------------------------

def run_command(args, progress) -> int:
    """``dobdrive discretization-study``."""
    from dobdrive.scenarios.config import load_scenario
    from dobdrive.scenarios.output.files import check_writable, report_study

    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    methods = tuple(dict.fromkeys(args.methods or DISCRETIZATIONS))
    for method in methods:
        if method not in DISCRETIZATIONS:
            raise ScenarioError(f"methods: unknown discretisation {method!r} (allowed: {', '.join(DISCRETIZATIONS)})")
    times = tuple(sorted(set(1e-3 * t for t in args.sample_times_ms))) if args.sample_times_ms else DEFAULT_SAMPLE_TIMES_S
    scenario = load_scenario(args.scenario).with_overrides(params=args.params, host="none", plant="linear")
    if not scenario.cases:
        raise ScenarioError(f"scenario: {scenario.name!r} has no [[cases]] (the corners of Table II)")
    for t in times:
        scenario.with_overrides(sample_time_s=t)  # each Ts in the scenario range, before any run
    wind = None
    if args.crosswind_scenario != "none":
        wind = load_scenario(args.crosswind_scenario).with_overrides(params=args.params, host="none", plant="linear")
    t0 = time.perf_counter()
    with progress.bar(len(methods) * (1 + len(times)), "discretization-study") as bar:
        report = run_study(scenario, wind, methods, times, simulate=not args.no_runs, on_step=lambda: bar.update(1))
    report["wall_s"] = time.perf_counter() - t0
    text = "" if args.json else format_report(report)
    return report_study(report, text, report["findings"], f"{report['wall_s']:.3g} s", plot_path, plot, args.json)
