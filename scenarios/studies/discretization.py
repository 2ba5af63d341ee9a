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

import math
import time

import numpy as np

from dobdrive.agent.discretize import DISCRETIZATIONS, Q_CDOB_DEN_S, Q_DOB_DEN_S
from dobdrive.agent.errors import InputError, ScenarioError
from dobdrive.agent.status import RunStatus

__all__ = ["run_study", "loop_radius", "loop_verdict", "jordan_at_one", "DEFAULT_SAMPLE_TIMES_S", "format_report", "plot", "findings"]

DEFAULT_SAMPLE_TIMES_S = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.07, 0.1)
# a loop is stable when its spectral radius is below 1 - MARGIN, unstable above 1 + MARGIN, else marginal (a mode
# on the unit circle: the eigenvalues of a double pole are found to about sqrt(eps) ~ 1.5e-8, so 1e-6 separates
# "on the circle" from a genuinely slow mode; the slowest stable mode here, at Ts = 1 ms, is 1e-3 inside)
MARGIN = 1e-6
BISECTIONS = 14  # halvings of the bracket between two grid points: the limit to ~1e-4 of the bracket


JORDAN_CLUSTER = 1e-4  # eigenvalues this close to z = 1 are one (repeated) eigenvalue: a double eigenvalue is found to
#                        about sqrt(eps |A|) (1e-8 .. 1e-5 here), the slowest genuine mode is 3.7e-4 from 1 (Ts = 1 ms)
NULL_TOLERANCE = 1e-9  # singular values of A - I below this (relative to |A|) span its null space (found: < 1e-15,
#                        the next ones >= 5e-5)


def _verdict(radius: float) -> str:
    if not math.isfinite(radius):
        return "unstable"
    if radius < 1.0 - MARGIN:
        return "stable"
    return "unstable" if radius > 1.0 + MARGIN else "marginal"


def jordan_at_one(matrix: np.ndarray) -> tuple[int, int]:
    """(algebraic, geometric) multiplicity of the eigenvalue z = 1 of ``matrix``: the eigenvalues within
    ``JORDAN_CLUSTER`` of 1, and the dimension of the null space of ``matrix - I`` (its eigenvectors).  A
    geometric multiplicity below the algebraic one is a Jordan block: states grow like k (polynomially)."""
    eigenvalues = np.linalg.eigvals(matrix)
    algebraic = int(np.count_nonzero(np.abs(eigenvalues - 1.0) < JORDAN_CLUSTER))
    if not algebraic:
        return 0, 0
    singular = np.linalg.svd(matrix - np.eye(len(matrix)), compute_uv=False)
    geometric = int(np.count_nonzero(singular < NULL_TOLERANCE * max(1.0, float(singular[0]))))
    return algebraic, geometric


def loop_verdict(matrix: np.ndarray) -> tuple[float, str]:
    """(spectral radius, verdict) of a closed loop: ``stable``, ``marginal`` (simple modes on the unit circle)
    or ``unstable`` (a mode outside, or a Jordan block at z = 1: a repeated eigenvalue 1 with fewer eigenvectors,
    whose states grow without bound although the computed radius rounds to about 1)."""
    if not np.all(np.isfinite(matrix)):
        return math.inf, "unstable"
    radius = float(np.max(np.abs(np.linalg.eigvals(matrix))))
    verdict = _verdict(radius)
    if verdict != "stable":
        algebraic, geometric = jordan_at_one(matrix)
        if geometric < algebraic:
            verdict = "unstable"
    return radius, verdict


def loop_matrix(case, speed_mps: float) -> np.ndarray:
    """The state matrix of the closed loop ``case`` is stepped in at ``speed_mps`` [m/s] (the linear plant, a
    controller with ``state_space``): states [plant's beta, r, dpsi, y; the controller's].

    Plant ``x+ = A x + B_u u`` (the path-frame ZOH at the speed), ``y = x[3]``;
    controller ``x_c+ = A_c x_c + B_c y``, ``u = C_c x_c + D_c y`` (its own
    realisation, the one the batched sweep steps).  Road curvature and wind
    are inputs and do not enter it.
    """
    a_p, b_p = case.plant.matrices(speed_mps)
    realisation = case.controller.state_space()
    if realisation is None:
        raise ScenarioError("discretization-study: the controller has no fixed realisation (a scheduled nominal model)")
    a_c, b_c, c_c, d_c = (np.atleast_1d(np.asarray(v, dtype=float)) for v in realisation)
    a_c = a_c.reshape(len(b_c), len(b_c))
    b_u = b_p[:, 0]
    n_p, n_c = a_p.shape[0], a_c.shape[0]
    c_p = np.zeros(n_p)
    c_p[3] = 1.0
    loop = np.zeros((n_p + n_c, n_p + n_c))
    loop[:n_p, :n_p] = a_p + float(d_c[0]) * np.outer(b_u, c_p)
    loop[:n_p, n_p:] = np.outer(b_u, c_c)
    loop[n_p:, :n_p] = np.outer(b_c, c_p)
    loop[n_p:, n_p:] = a_c
    return loop


def loop_radius(case, speed_mps: float) -> float:
    """Spectral radius of :func:`loop_matrix` (< 1: the loop is stable; inf when it is not finite)."""
    loop = loop_matrix(case, speed_mps)
    if not np.all(np.isfinite(loop)):
        return math.inf
    return float(np.max(np.abs(np.linalg.eigvals(loop))))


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
    verdict = _verdict(raw_radius)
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


# -- what it says ---------------------------------------------------------------------------------------------

SIGNIFICANT = 0.10  # a method is "significantly" better than another by more than this, relatively


def _limit_value(limit) -> float | None:
    return limit["limit_s"] if limit["limit_s"] is not None else limit["largest_stable_grid_s"]


def _limit_text(limit) -> str:
    if limit["limit_s"] is not None:
        return f"{1e3 * limit['limit_s']:.2f} ms"  # the table's digits (the bisection is good to 1e-3 ms)
    if limit["largest_stable_grid_s"] is not None:
        return f"above {1e3 * limit['largest_stable_grid_s']:g} ms (every Ts tried)"
    return "at no Ts tried"


def _rms_at(report, method: str, sample_time_s: float) -> float | None:
    """The worst PD+DOB RMS over the corners at one sweep point (None when a run was unstable or not run)."""
    row = next((r for r in report["sweep"] if r["method"] == method and r["sample_time_s"] == sample_time_s), None)
    if row is None or not row["dob_rms_m"] or any(v is None for v in row["dob_rms_m"].values()):
        return None
    return max(row["dob_rms_m"].values())


def findings(report) -> list[str]:
    """Plain sentences about the results, computed from them (nothing is assumed)."""
    lines = []
    table = [r for r in report["table"] if r["corner"] != "crosswind"]
    methods = report["methods"]
    ts0 = 1e3 * report["sample_time_s"]
    worst = {m: max((r["ratio"] for r in table if r["method"] == m and r["ratio"] is not None), default=None)
             for m in methods}
    if worst and all(v is not None for v in worst.values()):
        ranking = sorted(methods, key=lambda m: worst[m])
        lines.append(f"At Ts = {ts0:g} ms the worst PD+DOB / PD over the four corners is "
                     + ", ".join(f"{m} {worst[m]:.4f}" for m in ranking) + ".")
        dob = {m: [r["dob_rms_m"] for r in table if r["method"] == m] for m in methods}
        if "zoh" in dob and all(v is not None for m in methods for v in dob[m]):
            rel = max(abs(a / b - 1.0) for m in methods for a, b in zip(dob[m], dob["zoh"]) if b)
            lines.append(f"At {ts0:g} ms the method hardly matters: every method's PD+DOB RMS is within "
                         f"{100 * rel:.2g}% of ZOH's at every corner.")
    limits, pd = report["limits"], report["pd_limit"]
    order = sorted(methods, key=lambda m: -(_limit_value(limits[m]) or -1.0))
    lines.append("Largest sampling time with the DOB loop stable at all four corners: "
                 + ", ".join(f"{m} {_limit_text(limits[m])}" for m in order) + f"; PD alone: {_limit_text(pd)}.")
    lines.append(_cdob_finding(report))
    tau = report["q_dob_time_constant_s"]
    at_limit = [(m, limits[m]["limit_s"]) for m in order if limits[m]["limit_s"]]
    if at_limit:
        lines.append(f"Ref. [18]'s ratio: Q_DOB's time constant ({tau:g} s) is "
                     + ", ".join(f"{tau / t:.3g} Ts ({m})" for m, t in at_limit) + " at the DOB loop's limits.")
    if all(r.get("q_stable", True) for r in report["sweep"]):
        lines.append("Q(z) is stable for every method at every Ts: all four map the left half-plane into the unit "
                     "disc. Q/G_n is stable wherever it could be built: G_n(z)'s zeros (ZOH's sampling zero, "
                     "the substitutions' images of s = infinity, cancelled) stay inside the unit circle.")
    marginal = sorted({r["method"] for r in report["sweep"] if r.get("uncancelled_verdict") not in (None, "stable")})
    if marginal:
        lines.append("Without cancelling the factors Q and G_n share, Q/G_n would have poles on the unit circle with "
                     + ", ".join(marginal) + " (Tustin maps s = infinity to z = -1, a double zero of both): dobdrive "
                     "cancels them; a realisation that does not is unstable (a double pole at z = -1: its response "
                     "grows like k (-1)^k), not marginally stable.")
    lines.extend(r["note"] for r in report["sweep"] if r["note"])
    if {"tustin", "al-alaoui", "backward"} <= set(methods):
        lines.append(_ref16(report, limits))
    return lines


def _cdob_finding(report) -> str:
    """What the CDOB loop's eigenvalues say, from the rows: its verdicts, the Jordan structure at z = 1, the radii."""
    rows = [r for r in report["sweep"] if r["error"] is None]
    verdicts = [v for r in rows for v in r["verdicts"]["pd+cdob"].values()]
    jordans = [tuple(j) for r in rows for j in r["cdob_jordan"].values()]
    radii = [(v, r["method"], r["sample_time_s"]) for r in rows for v in r["cdob_radius"].values()]
    high = max(radii) if radii else (None, None, None)
    above = sum(1 for v, _, _ in radii if v > 1.0 + MARGIN)
    if verdicts and all(v == "unstable" for v in verdicts) and jordans and all(a == 2 and g == 1 for a, g in jordans):
        growth = report.get("cdob_growth")
        rate = (f" (computed along the Jordan chain at {growth['corner']}, {1e3 * growth['sample_time_s']:g} ms: a "
                f"heading error of 1 mrad, held, and dy/dt = {growth['dy_dt_mps']:.6g} m/s; V x 1 mrad = "
                f"{growth['v_dpsi_mps']:.6g} m/s)" if growth else "")
        return ("The published CDOB loop (Q_CDOB of 50 rad/s) is unstable at every Ts, with every method, at every "
                "corner: its double closed-loop pole at z = 1 has a single eigenvector (a Jordan block: A - I has a "
                "null space of dimension 1, (A - I)^2 of dimension 2), so y grows without bound, linearly: a constant "
                f"heading error is held while y grows at V times it{rate}. At DC its feedback y_fb = (1 - Q) y + "
                "Q G_n u is G_n u, not y, so neither the drift nor the heading is fed back. Its computed spectral "
                f"radii scatter about 1 by the rounding of a double eigenvalue (up to {high[0]:.7f}, {above} of "
                f"{len(radii)} above 1 + {MARGIN:g}); the verdict is the Jordan block's, not theirs.")
    worst = "unstable" if "unstable" in verdicts else ("marginal" if "marginal" in verdicts else "stable")
    return (f"The published CDOB loop is {worst} at worst over the Ts tried (largest spectral radius "
            f"{high[0]:.7f} with {high[1]} at {1e3 * high[2]:g} ms).")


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


def _ref16(report, limits) -> str:
    """Does ref. [16]'s ranking (bilinear and Al-Alaoui significantly better than backward) hold here?"""
    t, a, b = (_limit_value(limits[m]) or 0.0 for m in ("tustin", "al-alaoui", "backward"))
    parts = []
    if b > 0:
        gain_t, gain_a = t / b - 1.0, a / b - 1.0
        parts.append(f"stability limit Tustin {gain_t:+.0%} and Al-Alaoui {gain_a:+.0%} against backward")
        holds_order = t >= b and a >= b
        holds_significant = gain_t > SIGNIFICANT and gain_a > SIGNIFICANT
    else:
        holds_order = holds_significant = False
    # performance where it differs most: the largest Ts at which all three loops are stable (by their eigenvalues;
    # a run of an unstable loop may not have diverged within its 60 s) and every run was
    three = ("tustin", "al-alaoui", "backward")

    def all_stable(ts):
        rows = [r for r in report["sweep"] if r["method"] in three and r["sample_time_s"] == ts]
        return len(rows) == 3 and all(r["verdict"] == "stable" for r in rows) \
            and all(_rms_at(report, m, ts) is not None for m in three)

    common = [ts for ts in report["sample_times_s"] if all_stable(ts)]
    if common:
        ts = max(common)
        rt, ra, rb = (_rms_at(report, m, ts) for m in ("tustin", "al-alaoui", "backward"))
        parts.append(f"worst RMS at {1e3 * ts:g} ms Tustin {rt / rb - 1.0:+.0%} and Al-Alaoui {ra / rb - 1.0:+.0%} "
                     "against backward")
    if holds_significant:
        verdict = "holds"
    elif holds_order:
        verdict = "holds in order but not in size (less than 10% for at least one of them)"
    else:
        verdict = "does not hold"
    zoh = _limit_value(limits["zoh"]) if "zoh" in limits else None
    tail = ""
    if zoh and zoh >= max(t, a, b):
        tail = f"; the paper's ZOH beats all three ({1e3 * zoh:.2f} ms)"
    return f"Ref. [16]'s ranking (bilinear and Al-Alaoui significantly better than backward difference) {verdict} here: " \
        + "; ".join(parts) + tail + "."


def format_report(report) -> str:
    methods = report["methods"]
    corner_names = [r["corner"] for r in report["table"] if r["method"] == methods[0]]
    lines = [f"Table II per discretisation of the observers' filters (plant: exact ZOH; Ts = "
             f"{1e3 * report['sample_time_s']:g} ms; RMS lateral deviation [m]; crosswind: RMS in the zone)"]
    header = f"{'method':10s} " + " ".join(f"{c:>19s}" for c in corner_names)
    lines += [header, f"{'':10s} " + " ".join(f"{'pd   pd+dob  ratio':>19s}" for _ in corner_names), "-" * len(header)]
    for m in methods:
        cells = []
        for r in (r for r in report["table"] if r["method"] == m):
            if r["dob_status"] != RunStatus.OK and r["dob_rms_m"] is None:
                cells.append(f"{r['dob_status'][:19]:>19s}")
            else:
                ratio = f"{r['ratio']:.3f}" if r["ratio"] is not None else "-"
                cells.append(f"{r['pd_rms_m']:.4f} {r['dob_rms_m']:.4f} {ratio:>5s}")
        lines.append(f"{m:10s} " + " ".join(f"{c:>19s}" for c in cells))
    lines += ["", "DOB loop against the sampling time (plant rediscretised at each Ts; the PD in continuous time):",
              "worst spectral radius over the four corners (< 1 stable), and the worst PD+DOB RMS [m] of the runs"]
    times = report["sample_times_s"]
    lines.append(f"{'method':10s} " + " ".join(f"{1e3 * t:>10g}ms" for t in times))
    for m in methods:
        cells = []
        for t in times:
            row = next(r for r in report["sweep"] if r["method"] == m and r["sample_time_s"] == t)
            if row["worst_radius"] is None:
                cells.append(f"{'n/a':>12s}")
            else:
                cells.append(f"{row['worst_radius']:>10.6f}{'' if row['verdict'] == 'stable' else ('*' if row['verdict'] == 'unstable' else '~'):2s}")
        lines.append(f"{m:10s} " + "".join(cells))
        rms = []
        for t in times:
            row = next(r for r in report["sweep"] if r["method"] == m and r["sample_time_s"] == t)
            values = [v for v in row["dob_rms_m"].values() if v is not None]
            if row["dob_rms_m"] and len(values) == len(row["dob_rms_m"]):
                text = f"{max(values):.4g}"
                rms.append(f"{text if row['verdict'] == 'stable' else '(' + text + ')':>12s}")
            elif row["dob_rms_m"]:
                rms.append(f"{'unstable':>12s}")
            else:
                rms.append(f"{'-':>12s}")
        lines.append(f"{'  RMS':10s} " + "".join(rms))
    lines.append("(* unstable, ~ marginal: a mode within 1e-6 of the unit circle; (RMS): an unstable loop whose mode "
                 "had not yet diverged within the run)")
    lines.append("")
    lines.append("Largest Ts with the loop stable at every corner (bisected between grid points):")
    lines.append(f"  {'method':10s} {'PD+DOB':>10s} {'PD+CDOB':>10s}  (PD+CDOB: at least marginally stable; it is "
                 "not, at any Ts: a Jordan block at z = 1)")
    for m in methods:
        lines.append(f"  {m:10s} {_limit_cell(report['limits'][m]):>10s} {_limit_cell(report['cdob_limits'][m]):>10s}")
    lines.append(f"  {'PD alone':10s} {_limit_cell(report['pd_limit']):>10s}")
    return "\n".join(lines)


def _limit_cell(limit) -> str:
    if limit["limit_s"] is not None:
        return f"{1e3 * limit['limit_s']:.2f} ms"
    if limit["largest_stable_grid_s"] is not None:
        return f">{1e3 * limit['largest_stable_grid_s']:g} ms"
    return "none"


def plot(report, path) -> None:
    """Both results in one figure: PD+DOB / PD per method and corner, and the spectral radius against Ts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = report["methods"]
    fig, (left, right, rms_axes) = plt.subplots(1, 3, figsize=(18, 5))
    corners = [r["corner"] for r in report["table"] if r["method"] == methods[0]]
    width = 0.8 / len(methods)
    for i, m in enumerate(methods):
        ratios = [r["ratio"] if r["ratio"] is not None else np.nan for r in report["table"] if r["method"] == m]
        left.bar(np.arange(len(corners)) + (i - (len(methods) - 1) / 2) * width, ratios, width, label=m)
    left.set_xticks(np.arange(len(corners)), corners)
    left.set_ylabel("PD+DOB / PD (RMS; crosswind: in the zone)")
    left.set_title(f"Table II per method, Ts = {1e3 * report['sample_time_s']:g} ms")
    left.legend()
    left.grid(axis="y", alpha=0.3)
    for m in methods:
        rows = sorted((r for r in report["sweep"] if r["method"] == m and r["worst_radius"] is not None),
                      key=lambda r: r["sample_time_s"])
        right.plot([1e3 * r["sample_time_s"] for r in rows], [r["worst_radius"] for r in rows], "o-", label=m)
        limit = report["limits"][m]["limit_s"]
        if limit is not None:
            right.axvline(1e3 * limit, ls=":", lw=1, color=right.lines[-1].get_color())
    pd_rows = sorted((r for r in report["sweep"] if r["method"] == methods[0] and r["pd_radius"]),
                     key=lambda r: r["sample_time_s"])
    right.plot([1e3 * r["sample_time_s"] for r in pd_rows], [max(r["pd_radius"].values()) for r in pd_rows], "k--",
               lw=1, label="PD alone")
    right.axhline(1.0, color="k", lw=1)
    for m in methods:
        rows = sorted((r for r in report["sweep"] if r["method"] == m and r["verdict"] == "stable"
                       and _rms_at(report, m, r["sample_time_s"]) is not None), key=lambda r: r["sample_time_s"])
        rms_axes.plot([1e3 * r["sample_time_s"] for r in rows], [_rms_at(report, m, r["sample_time_s"]) for r in rows],
                      "o-", label=m)
    rms_axes.set_xscale("log")
    rms_axes.set_xlabel("sampling time Ts [ms]")
    rms_axes.set_ylabel("worst PD+DOB RMS over the corners [m]")
    rms_axes.set_title("Tracking against Ts (stable loops only)")
    rms_axes.legend()
    rms_axes.grid(alpha=0.3, which="both")
    right.set_xscale("log")
    right.set_xlabel("sampling time Ts [ms] (plant rediscretised)")
    right.set_ylabel("worst closed-loop spectral radius over the corners")
    right.set_title("DOB loop stability against Ts (dotted: bisected limit)")
    right.legend()
    right.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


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
