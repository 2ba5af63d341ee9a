"""The paper's Table II, extended: every controller at every operating point of a scenario.

:func:`table_rows` runs the rows (recording each point while its runs go when asked),
:func:`format_table2` writes them as the text table and :func:`ratio_text` as the
sentence about the paper's claim (PD+DOB at about half of PD).
"""

from __future__ import annotations

from dobdrive.agent.errors import RunInterrupted
from dobdrive.agent.params import PAPER_TABLE2_RMS_M
from dobdrive.agent.status import DIVERGED, RunStatus
from dobdrive.scenarios.api import finished, fmt_m, run_case
from dobdrive.scenarios.config import Scenario

__all__ = ["table_rows", "run_table2", "format_table2", "ratio_text", "record_files", "PAPER_CLAIM_RATIO"]


PAPER_CLAIM_RATIO = 0.55  # the paper's Table II: PD+DOB at about half of PD (0.51); checked as <= 0.55


def table_rows(scenario: Scenario, controllers=("pd", "pd+dob"), net_dir=None, record_dir=None, progress=None,
               on_result=None) -> list[dict]:
    """Every controller at every operating point of ``scenario`` (the paper's Table II, extended).

    One row per operating point: ``corner``, ``speed_kmh``, ``mass_kg``,
    ``host``, ``plant``, and ``controllers`` = {label: {``rms_lateral_m``,
    ``max_lateral_m``, ``status``, ``stable``, ``event``, ``unstable_at_s``,
    ``zone_rms_lateral_m``, ``ratio_to_pd``}}; with both ``pd`` and ``pd+dob``
    also ``ratio`` (PD+DOB / PD) and the paper's values (``paper_pd_rms_m``,
    ``paper_pd_dob_rms_m``, ``paper_ratio``) where the point is one of Table II's.
    With ``record_dir`` each point is also written to ``record_dir/table2_<corner>.rrd`` (the corner's name
    made safe for a file name) while its runs go; the row says where (``recording``) or, when the file could
    not be written (a full disk), why (``recording_error``, one line; the runs' results stand).

    Ctrl-C or SIGTERM raises :class:`dobdrive.agent.errors.RunInterrupted` whose ``partial`` holds the rows of what
    finished (the point being run with the controllers that finished there).
    """
    rows = []
    names = scenario.case_names()
    files = record_files(names, record_dir) if record_dir else {}
    try:
        for name, case in zip(names, scenario.case_scenarios()):
            recording = _live_recording(case, files.get(name), controllers)
            rows.append(_point_row(name, case, controllers, recording, rows, net_dir=net_dir, progress=progress,
                                   on_result=on_result))
            if recording:
                failures = recording.close()
                rows[-1]["recording"] = None if failures else str(files[name])
                rows[-1]["recording_error"] = failures[0] if failures else None
    except KeyboardInterrupt as stop:
        raise RunInterrupted(rows) from stop
    return rows


def _live_recording(case: Scenario, file_path, controllers):
    """The recording of one operating point written while its runs go (a trace keeps only its tail), or None."""
    if file_path is None:
        return None
    from dobdrive.scenarios.output.recording import LiveRecording

    return LiveRecording(None, case, file_path=file_path, planned_samples=len(controllers) * case.steps,
                         controllers=controllers)


def _point_row(name: str, case: Scenario, controllers, recording, rows: list, *, net_dir, progress,
               on_result) -> dict:
    """Every controller at one operating point, its row returned.

    On Ctrl-C the recording keeps what was simulated and the point's partial row (if any controller finished)
    is appended to ``rows`` before the interrupt goes on; on any other error the recording is dropped."""
    results = []
    try:
        for controller in controllers:
            sink = recording.sink(controller, case.actuator_delay_s) if recording else None
            result = finished(run_case(case, controller, net_dir=net_dir, traffic_every=5 if recording else 0,
                                       progress=progress, sink=sink))
            results.append(result)
            if on_result:
                on_result(name, result)
    except KeyboardInterrupt:
        if recording:
            recording.close()  # what was simulated
        if results:
            rows.append(_table_row(name, case, results))
        raise
    except BaseException:
        if recording:
            recording.abort()
        raise
    return _table_row(name, case, results)


def record_files(names, folder) -> dict:
    """One recording per operating point inside ``folder``: ``table2_<name>.rrd`` with the name made safe."""
    from pathlib import Path

    from dobdrive.scenarios.output.files import safe_file_names

    return {name: Path(folder) / f"table2_{safe}.rrd" for name, safe in zip(names, safe_file_names(names))}


def _table_row(name: str, case: Scenario, results) -> dict:
    """The row of one operating point from its finished results."""
    pd = next((r for r in results if r.controller == "pd"), None)
    pd_rms = pd.rms_lateral_m if pd is not None and pd.stable else None
    per = {result.controller: _controller_entry(result, pd_rms) for result in results}
    row = {"corner": name, "speed_kmh": case.speed_kmh, "mass_kg": case.mass_kg,
           "host": results[0].summary["host"], "plant": results[0].summary["plant"], "controllers": per}
    if "pd" in per and "pd+dob" in per:
        paper = PAPER_TABLE2_RMS_M.get((case.speed_kmh, case.mass_kg)) if case.path_kind == "ellipse" else None
        row["ratio"] = per["pd+dob"]["ratio_to_pd"]
        row["paper_pd_rms_m"] = paper[0] if paper else None
        row["paper_pd_dob_rms_m"] = paper[1] if paper else None
        row["paper_ratio"] = paper[1] / paper[0] if paper else None
    return row


def _controller_entry(result, pd_rms: float | None) -> dict:
    """One controller's cell of a row: its RMS and peak [m], status, zone figures and its ratio to PD's RMS."""
    s = result.summary
    return {
        "rms_lateral_m": s["rms_lateral_m"], "max_lateral_m": s["max_lateral_m"], "status": s["status"],
        "stable": s["stable"], "event": s["event"], "unstable_at_s": s["unstable_at_s"],
        "zone_rms_lateral_m": s["zone_rms_lateral_m"], "zone_max_lateral_m": s["zone_max_lateral_m"],
        "ratio_to_pd": (s["rms_lateral_m"] / pd_rms if pd_rms and s["rms_lateral_m"] is not None
                        and result.stable else None),
    }


def _table_cell(entry) -> str:
    if entry is None:
        return "-"  # not run (interrupted before)
    status = entry["status"]
    if status in DIVERGED:
        return f"{status} t={entry['unstable_at_s']:.1f}s"
    if status == RunStatus.CONTROLLER_ERROR:
        return "controller error"
    return fmt_m(entry["rms_lateral_m"]).removesuffix(" m")


def format_table2(scenario: Scenario, rows, labels) -> str:
    """The text table of :func:`table_rows` (one column per controller label), its zone RMS and the ratio sentence."""
    paper = any(r.get("paper_pd_rms_m") is not None for r in rows)
    ratio = any("ratio" in r for r in rows)
    width = max(12, *(len(n) + 2 for n in labels),
                *(len(_table_cell(row["controllers"].get(n))) + 2 for row in rows for n in labels))
    header = _table_header(labels, width, ratio, paper)
    lines = [_table_title(scenario, rows[0]), header, "-" * len(header)]
    lines += [_table_line(row, labels, width, ratio, paper) for row in rows]
    lines += [line for line in (_zone_line(rows, labels), ratio_text(rows)) if line]
    return "\n".join(lines)


def _table_header(labels, width: int, ratio: bool, paper: bool) -> str:
    """The column heads: the point, one column per controller, the ratio and the paper's columns if shown."""
    header = f"{'case':<16}{'V km/h':>7}{'m~ kg':>7}  " + "".join(f"{n:>{width}}" for n in labels)
    if ratio:
        header += f"{'DOB/PD':>8}"
    if paper:
        header += f"   {'paper PD':>9}{'paper DOB':>10}{'ratio':>7}"
    return header


def _zone_line(rows, labels) -> str | None:
    """The RMS inside the crosswind zones of every point and controller that has it, or None."""
    zones = [(row["corner"], n, row["controllers"][n]["zone_rms_lateral_m"]) for row in rows for n in labels
             if n in row["controllers"] and row["controllers"][n]["zone_rms_lateral_m"] is not None]
    if not zones:
        return None
    return "inside the crosswind zones (RMS): " + "; ".join(f"{c} {n} {fmt_m(v)}" for c, n, v in zones)


def _table_title(scenario: Scenario, first: dict) -> str:
    """The table's first line: the road, host, plant, car and controller settings it was run with."""
    return (f"RMS lateral deviation [m] on {scenario.name}, host {first['host']} ({first['plant']} plant), "
            f"params {scenario.params.name}, PD form {scenario.pd_form} (kp={scenario.kp:g}, kd={scenario.kd:g}), "
            f"nominal model {scenario.nominal_model}"
            + (f", actuator {scenario.actuator.describe()}" if not scenario.actuator.ideal else "")
            + (f", sensors {scenario.sensors.describe()}" if not scenario.sensors.ideal else ""))


def _table_line(row: dict, labels, width: int, ratio: bool, paper: bool) -> str:
    """One operating point's line: its cells, the DOB/PD ratio and the paper's figures where it has them."""
    line = f"{row['corner']:<16}{row['speed_kmh']:>7g}{row['mass_kg']:>7g}  "
    line += "".join(f"{_table_cell(row['controllers'].get(n)):>{width}}" for n in labels)
    if ratio:
        line += f"{'-' if row.get('ratio') is None else format(row['ratio'], '.2f'):>8}"
    if paper and row.get("paper_pd_rms_m") is not None:
        line += f"   {row['paper_pd_rms_m']:>9.4g}{row['paper_pd_dob_rms_m']:>10.4g}{row['paper_ratio']:>7.2f}"
    return line


def run_table2(scenario: Scenario | None = None, controllers=("pd", "pd+dob")) -> list[dict]:
    """Table II on ``paper-ellipse`` (or the given scenario)."""
    from dobdrive.scenarios.config import load_scenario

    return table_rows(scenario or load_scenario("paper-ellipse"), controllers)


def ratio_text(rows) -> str | None:
    """The sentence about the paper's claim PD+DOB <= 0.55 PD, when the rows hold both."""
    ratios = [r.get("ratio") for r in rows if "ratio" in r]
    if not ratios:
        return None
    if all(v is not None for v in ratios):
        return _claim_sentence(max(ratios), [r.get("paper_ratio") for r in rows if "ratio" in r])
    unstable = any(c.get("stable") is False for r in rows if "ratio" in r and r["ratio"] is None
                   for c in r["controllers"].values())
    if unstable:
        return "Some cases are unstable: the paper's claim cannot be checked there (see the cells)."
    return "PD's RMS is 0 in some cases (nothing to follow: a straight road, no wind): no ratio there."


def _claim_sentence(worst: float, papers: list) -> str:
    """The worst PD+DOB / PD ratio against the claim, citing the paper's ratios when every point is one of its."""
    verdict = "holds" if worst <= PAPER_CLAIM_RATIO else "does NOT hold"
    if all(p is not None for p in papers):  # the paper's Table II points on its ellipse: cite its figure
        cited = ", ".join(f"{p:.2f}" for p in dict.fromkeys(round(p, 2) for p in papers))
        return f"PD+DOB / PD at most {worst:.2f} (paper: {cited}; claim 'PD+DOB <= {PAPER_CLAIM_RATIO} PD' {verdict})."
    return (f"PD+DOB / PD at most {worst:.2f} (the paper has no figure for this road or these points; its claim "
            f"'PD+DOB <= {PAPER_CLAIM_RATIO} PD' {verdict} here).")
