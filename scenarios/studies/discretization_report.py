"""What the discretisation study says: its findings (plain sentences computed from the results), its text
report and its figure."""

from __future__ import annotations

import numpy as np

from dobdrive.agent.status import RunStatus
from dobdrive.scenarios.output.plots import pyplot
from dobdrive.scenarios.studies.discretization_loop import MARGIN

__all__ = ["SIGNIFICANT", "findings", "format_report", "plot"]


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
    limits, methods = report["limits"], report["methods"]
    order = sorted(methods, key=lambda m: -(_limit_value(limits[m]) or -1.0))
    lines = _table_findings(report)
    lines.append("Largest sampling time with the DOB loop stable at all four corners: "
                 + ", ".join(f"{m} {_limit_text(limits[m])}" for m in order)
                 + f"; PD alone: {_limit_text(report['pd_limit'])}.")
    lines.append(_cdob_finding(report))
    lines += [line for line in (_q_ratio_finding(report, order), _q_stable_finding(report),
                                _uncancelled_finding(report)) if line]
    lines.extend(r["note"] for r in report["sweep"] if r["note"])
    if {"tustin", "al-alaoui", "backward"} <= set(methods):
        lines.append(_ref16(report, limits))
    return lines


def _table_findings(report) -> list[str]:
    """At the scenario's Ts: the methods ranked by their worst PD+DOB / PD, and how far they are from ZOH's RMS."""
    table = [r for r in report["table"] if r["corner"] != "crosswind"]
    methods = report["methods"]
    worst = {m: _worst_ratio(table, m) for m in methods}
    if not (worst and all(v is not None for v in worst.values())):
        return []
    ts0 = 1e3 * report["sample_time_s"]
    ranking = sorted(methods, key=lambda m: worst[m])
    lines = [f"At Ts = {ts0:g} ms the worst PD+DOB / PD over the four corners is "
             + ", ".join(f"{m} {worst[m]:.4f}" for m in ranking) + "."]
    spread = _spread_from_zoh(table, methods)
    if spread is not None:
        lines.append(f"At {ts0:g} ms the method hardly matters: every method's PD+DOB RMS is within "
                     f"{100 * spread:.2g}% of ZOH's at every corner.")
    return lines


def _worst_ratio(table, method: str) -> float | None:
    """The largest PD+DOB / PD of ``method`` over the corners (None when it has none)."""
    return max((r["ratio"] for r in table if r["method"] == method and r["ratio"] is not None), default=None)


def _spread_from_zoh(table, methods) -> float | None:
    """The largest relative difference of any method's PD+DOB RMS from ZOH's at the same corner (None without
    ZOH or with a missing RMS)."""
    dob = {m: [r["dob_rms_m"] for r in table if r["method"] == m] for m in methods}
    if "zoh" not in dob or any(v is None for m in methods for v in dob[m]):
        return None
    return max(abs(a / b - 1.0) for m in methods for a, b in zip(dob[m], dob["zoh"]) if b)


def _q_ratio_finding(report, order) -> str | None:
    """Ref. [18]'s ratio: Q_DOB's time constant in sampling times at each method's stability limit."""
    tau = report["q_dob_time_constant_s"]
    at_limit = [(m, report["limits"][m]["limit_s"]) for m in order if report["limits"][m]["limit_s"]]
    if not at_limit:
        return None
    return (f"Ref. [18]'s ratio: Q_DOB's time constant ({tau:g} s) is "
            + ", ".join(f"{tau / t:.3g} Ts ({m})" for m, t in at_limit) + " at the DOB loop's limits.")


def _q_stable_finding(report) -> str | None:
    """Q(z) and Q/G_n(z) stable for every method at every Ts, when they are."""
    if not all(r.get("q_stable", True) for r in report["sweep"]):
        return None
    return ("Q(z) is stable for every method at every Ts: all four map the left half-plane into the unit "
            "disc. Q/G_n is stable wherever it could be built: G_n(z)'s zeros (ZOH's sampling zero, "
            "the substitutions' images of s = infinity, cancelled) stay inside the unit circle.")


def _uncancelled_finding(report) -> str | None:
    """The methods whose Q/G_n would have poles on the unit circle without the cancellation dobdrive does."""
    marginal = sorted({r["method"] for r in report["sweep"] if r.get("uncancelled_verdict") not in (None, "stable")})
    if not marginal:
        return None
    return ("Without cancelling the factors Q and G_n share, Q/G_n would have poles on the unit circle with "
            + ", ".join(marginal) + " (Tustin maps s = infinity to z = -1, a double zero of both): dobdrive "
            "cancels them; a realisation that does not is unstable (a double pole at z = -1: its response "
            "grows like k (-1)^k), not marginally stable.")


def _cdob_finding(report) -> str:
    """What the CDOB loop's eigenvalues say, from the rows: its verdicts, the Jordan structure at z = 1, the radii."""
    rows = [r for r in report["sweep"] if r["error"] is None]
    verdicts = [v for r in rows for v in r["verdicts"]["pd+cdob"].values()]
    radii = [(v, r["method"], r["sample_time_s"]) for r in rows for v in r["cdob_radius"].values()]
    high = max(radii) if radii else (None, None, None)
    if _jordan_block_everywhere(rows, verdicts):
        return _cdob_jordan_finding(report.get("cdob_growth"), high[0], radii)
    worst = "unstable" if "unstable" in verdicts else ("marginal" if "marginal" in verdicts else "stable")
    return (f"The published CDOB loop is {worst} at worst over the Ts tried (largest spectral radius "
            f"{high[0]:.7f} with {high[1]} at {1e3 * high[2]:g} ms).")


def _jordan_block_everywhere(rows, verdicts) -> bool:
    """Whether the CDOB loop is unstable at every point, each time by a double eigenvalue 1 with one eigenvector."""
    jordans = [tuple(j) for r in rows for j in r["cdob_jordan"].values()]
    return bool(verdicts and all(v == "unstable" for v in verdicts) and jordans
                and all(a == 2 and g == 1 for a, g in jordans))


def _cdob_jordan_finding(growth, highest: float, radii) -> str:
    """The CDOB loop unstable everywhere by its Jordan block at z = 1, with the drift computed along the chain."""
    above = sum(1 for v, _, _ in radii if v > 1.0 + MARGIN)
    rate = (f" (computed along the Jordan chain at {growth['corner']}, {1e3 * growth['sample_time_s']:g} ms: a "
            f"heading error of 1 mrad, held, and dy/dt = {growth['dy_dt_mps']:.6g} m/s; V x 1 mrad = "
            f"{growth['v_dpsi_mps']:.6g} m/s)" if growth else "")
    return ("The published CDOB loop (Q_CDOB of 50 rad/s) is unstable at every Ts, with every method, at every "
            "corner: its double closed-loop pole at z = 1 has a single eigenvector (a Jordan block: A - I has a "
            "null space of dimension 1, (A - I)^2 of dimension 2), so y grows without bound, linearly: a constant "
            f"heading error is held while y grows at V times it{rate}. At DC its feedback y_fb = (1 - Q) y + "
            "Q G_n u is G_n u, not y, so neither the drift nor the heading is fed back. Its computed spectral "
            f"radii scatter about 1 by the rounding of a double eigenvalue (up to {highest:.7f}, {above} of "
            f"{len(radii)} above 1 + {MARGIN:g}); the verdict is the Jordan block's, not theirs.")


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
    """The study as text: Table II per method, the sweep against Ts (radii and RMS) and the bisected limits."""
    lines = _method_table(report)
    lines += ["", "DOB loop against the sampling time (plant rediscretised at each Ts; the PD in continuous time):",
              "worst spectral radius over the four corners (< 1 stable), and the worst PD+DOB RMS [m] of the runs"]
    lines += _sweep_table(report)
    lines.append("(* unstable, ~ marginal: a mode within 1e-6 of the unit circle; (RMS): an unstable loop whose mode "
                 "had not yet diverged within the run)")
    lines.append("")
    lines += _limits_table(report)
    return "\n".join(lines)


def _method_table(report) -> list[str]:
    """Table II per discretisation: PD, PD+DOB and their ratio at each corner (the crosswind: in the zone)."""
    methods = report["methods"]
    corner_names = [r["corner"] for r in report["table"] if r["method"] == methods[0]]
    lines = [f"Table II per discretisation of the observers' filters (plant: exact ZOH; Ts = "
             f"{1e3 * report['sample_time_s']:g} ms; RMS lateral deviation [m]; crosswind: RMS in the zone)"]
    header = f"{'method':10s} " + " ".join(f"{c:>19s}" for c in corner_names)
    lines += [header, f"{'':10s} " + " ".join(f"{'pd   pd+dob  ratio':>19s}" for _ in corner_names), "-" * len(header)]
    for m in methods:
        cells = [_method_cell(r) for r in report["table"] if r["method"] == m]
        lines.append(f"{m:10s} " + " ".join(f"{c:>19s}" for c in cells))
    return lines


def _method_cell(row) -> str:
    """One corner of one method: ``pd pd+dob ratio``, or PD+DOB's status when it has no RMS."""
    if row["dob_status"] != RunStatus.OK and row["dob_rms_m"] is None:
        return f"{row['dob_status'][:19]:>19s}"
    ratio = f"{row['ratio']:.3f}" if row["ratio"] is not None else "-"
    return f"{row['pd_rms_m']:.4f} {row['dob_rms_m']:.4f} {ratio:>5s}"


def _sweep_table(report) -> list[str]:
    """Per method, the worst spectral radius at each Ts and, beneath it, the worst PD+DOB RMS of the runs."""
    times = report["sample_times_s"]
    lines = [f"{'method':10s} " + " ".join(f"{1e3 * t:>10g}ms" for t in times)]
    for m in report["methods"]:
        rows = [next(r for r in report["sweep"] if r["method"] == m and r["sample_time_s"] == t) for t in times]
        lines.append(f"{m:10s} " + "".join(_radius_cell(row) for row in rows))
        lines.append(f"{'  RMS':10s} " + "".join(_rms_cell(row) for row in rows))
    return lines


def _radius_cell(row) -> str:
    """The worst radius of a sweep point, marked ``*`` unstable or ``~`` marginal (``n/a``: not built)."""
    if row["worst_radius"] is None:
        return f"{'n/a':>12s}"
    mark = '' if row['verdict'] == 'stable' else ('*' if row['verdict'] == 'unstable' else '~')
    return f"{row['worst_radius']:>10.6f}{mark:2s}"


def _rms_cell(row) -> str:
    """The worst PD+DOB RMS of a sweep point (in brackets for an unstable loop whose run had not diverged)."""
    values = [v for v in row["dob_rms_m"].values() if v is not None]
    if row["dob_rms_m"] and len(values) == len(row["dob_rms_m"]):
        text = f"{max(values):.4g}"
        return f"{text if row['verdict'] == 'stable' else '(' + text + ')':>12s}"
    if row["dob_rms_m"]:
        return f"{'unstable':>12s}"
    return f"{'-':>12s}"


def _limits_table(report) -> list[str]:
    """The largest Ts with each loop stable at every corner, bisected between the grid points."""
    lines = ["Largest Ts with the loop stable at every corner (bisected between grid points):",
             f"  {'method':10s} {'PD+DOB':>10s} {'PD+CDOB':>10s}  (PD+CDOB: at least marginally stable; it is "
             "not, at any Ts: a Jordan block at z = 1)"]
    for m in report["methods"]:
        lines.append(f"  {m:10s} {_limit_cell(report['limits'][m]):>10s} {_limit_cell(report['cdob_limits'][m]):>10s}")
    lines.append(f"  {'PD alone':10s} {_limit_cell(report['pd_limit']):>10s}")
    return lines


def _limit_cell(limit) -> str:
    if limit["limit_s"] is not None:
        return f"{1e3 * limit['limit_s']:.2f} ms"
    if limit["largest_stable_grid_s"] is not None:
        return f">{1e3 * limit['largest_stable_grid_s']:g} ms"
    return "none"


def plot(report, path) -> None:
    """Both results in one figure: PD+DOB / PD per method and corner, and the spectral radius against Ts."""
    plt = pyplot()
    fig, (left, right, rms_axes) = plt.subplots(1, 3, figsize=(18, 5))
    _ratio_panel(left, report)
    _radius_panel(right, report)
    _rms_panel(rms_axes, report)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def _ratio_panel(ax, report) -> None:
    """Bars of PD+DOB / PD per method at each corner, at the scenario's Ts."""
    methods = report["methods"]
    corners = [r["corner"] for r in report["table"] if r["method"] == methods[0]]
    width = 0.8 / len(methods)
    for i, m in enumerate(methods):
        ratios = [r["ratio"] if r["ratio"] is not None else np.nan for r in report["table"] if r["method"] == m]
        ax.bar(np.arange(len(corners)) + (i - (len(methods) - 1) / 2) * width, ratios, width, label=m)
    ax.set_xticks(np.arange(len(corners)), corners)
    ax.set_ylabel("PD+DOB / PD (RMS; crosswind: in the zone)")
    ax.set_title(f"Table II per method, Ts = {1e3 * report['sample_time_s']:g} ms")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)


def _radius_panel(ax, report) -> None:
    """The worst closed-loop spectral radius against Ts per method (dotted: its bisected limit), PD's dashed."""
    methods = report["methods"]
    for m in methods:
        rows = sorted((r for r in report["sweep"] if r["method"] == m and r["worst_radius"] is not None),
                      key=lambda r: r["sample_time_s"])
        ax.plot([1e3 * r["sample_time_s"] for r in rows], [r["worst_radius"] for r in rows], "o-", label=m)
        limit = report["limits"][m]["limit_s"]
        if limit is not None:
            ax.axvline(1e3 * limit, ls=":", lw=1, color=ax.lines[-1].get_color())
    pd_rows = sorted((r for r in report["sweep"] if r["method"] == methods[0] and r["pd_radius"]),
                     key=lambda r: r["sample_time_s"])
    ax.plot([1e3 * r["sample_time_s"] for r in pd_rows], [max(r["pd_radius"].values()) for r in pd_rows], "k--",
            lw=1, label="PD alone")
    ax.axhline(1.0, color="k", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("sampling time Ts [ms] (plant rediscretised)")
    ax.set_ylabel("worst closed-loop spectral radius over the corners")
    ax.set_title("DOB loop stability against Ts (dotted: bisected limit)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")


def _rms_panel(ax, report) -> None:
    """The worst PD+DOB RMS over the corners against Ts, stable loops only."""
    for m in report["methods"]:
        rows = sorted((r for r in report["sweep"] if r["method"] == m and r["verdict"] == "stable"
                       and _rms_at(report, m, r["sample_time_s"]) is not None), key=lambda r: r["sample_time_s"])
        ax.plot([1e3 * r["sample_time_s"] for r in rows], [_rms_at(report, m, r["sample_time_s"]) for r in rows],
                "o-", label=m)
    ax.set_xscale("log")
    ax.set_xlabel("sampling time Ts [ms]")
    ax.set_ylabel("worst PD+DOB RMS over the corners [m]")
    ax.set_title("Tracking against Ts (stable loops only)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
