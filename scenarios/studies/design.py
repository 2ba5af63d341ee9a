"""``dobdrive design``: the parameter-space PD design of Section V, as a command (plot, Table II check).

With ``--actuator`` (and ``--actuator-box``) the plants are the car behind the steering actuator's lag and dead
time (:func:`dobdrive.agent.design.box_plants`); the same plants without the actuator are mapped too, for the comparison
(``without_actuator`` in the JSON, the left panel of the plot).
"""

from __future__ import annotations

import json

from dobdrive.agent.errors import ScenarioError
from dobdrive.agent.status import DIVERGED
from dobdrive.scenarios.studies.design_plants import design_plants
from dobdrive.scenarios.output.files import check_writable

__all__ = ["run_design"]

_NONLINEAR = (("angle_limit_rad", "angle limit", "rad"), ("rate_limit_rps", "rate limit", "rad/s"),
              ("dead_band_rad", "dead band", "rad"))


def _cell(entry) -> str:
    from dobdrive.scenarios.api import fmt_m

    if entry["status"] in DIVERGED:
        return f"unstable at t = {entry['unstable_at_s']:.2f} s"
    return fmt_m(entry["rms_lateral_m"])


def run_design(args) -> int:
    """Map the constraints into the (kd, kp) plane, check a point, suggest one; print or write JSON."""
    from dobdrive.agent import design

    from dobdrive.agent.actuator import actuator_from_spec

    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    dt = args.sample_time_s
    spec = design.DesignSpec(
        pd_form=args.pd_form, pm_range_deg=tuple(args.pm),
        ws=design.Weight(*args.ws, kind="sensitivity"), wt=design.Weight(*args.wt, kind="complementary"),
        n_frequencies=args.frequencies, weight_method=args.weights)
    actuator = actuator_from_spec(args.actuator) if getattr(args, "actuator", None) else None
    actuator_box = design.parse_actuator_box(getattr(args, "actuator_box", None))
    behind = actuator is not None or bool(actuator_box)
    if behind and args.table2:
        raise ScenarioError("table2: --table2 runs the ideal car's Table II; with --actuator run dobdrive table2 "
                            "with the car's actuator and the suggested --kd/--kp instead")
    plants, plant_label, _ = design_plants(dt, args.params, args.vertices, args.box_grid,
                                           args.plant_num, args.plant_den, actuator, actuator_box)
    window = None
    if args.kd_range or args.kp_range:
        if not (args.kd_range and args.kp_range):
            raise ScenarioError("kd_range: give --kd-range and --kp-range together")
        window = (args.kd_range[0], args.kd_range[1], args.kp_range[0], args.kp_range[1])
    result = design.design_region(plants, spec, window)
    kd, kp = args.point
    point_reports = {name: design.evaluate_point(plant, kd, kp, spec).as_dict() for name, plant in plants}
    inside = {c: result.region(c).contains(design.shapely_point(kd, kp))
              for c in ("stable", "phase_margin", "mixed_sensitivity", "admissible")}
    choice = design.relaxed_suggestion(result)
    suggested, meets = choice.point, choice.meets
    suggested_reports = ({name: design.evaluate_point(plant, *suggested, spec).as_dict() for name, plant in plants}
                         if suggested else {})
    out = {
        "plants": plant_label, "pd_form": spec.pd_form, "pm_range_deg": list(spec.pm_range_deg),
        "ws": list(spec.ws.as_tuple()), "wt": list(spec.wt.as_tuple()), "weight_method": spec.weight_method,
        "frequencies": spec.n_frequencies, "window": [float(v) for v in result.window],
        "kd_unit": "rad s/m" if spec.pd_form == "backward-ts" else "rad/m",
        "areas": {c: float(result.region(c).area) for c in ("stable", "phase_margin", "mixed_sensitivity", "admissible")},
        "admissible_boundary": design.polylines(result.admissible),
        "point": {"kd": kd, "kp": kp, "inside": inside, "per_plant": point_reports},
        "suggested": ({"kd": suggested[0], "kp": suggested[1], **choice.as_dict(), "per_plant": suggested_reports}
                      if suggested else None),
        "all_constraints_met": choice.all_constraints, "relaxed": list(choice.dropped),
        "relaxation_order": list(design.RELAXATION_ORDER),
        "elapsed_s": result.elapsed_s,
    }
    if choice.unstabilisable:
        out["unstabilisable"] = list(choice.unstabilisable)
    without = None
    if behind:
        out["actuator"] = _actuator_json(actuator, actuator_box, dt)
        ideal_plants, ideal_label, _ = design_plants(dt, args.params, args.vertices, args.box_grid)
        without = design.design_region(ideal_plants, spec)
        out["without_actuator"] = {"plants": ideal_label, "window": [float(v) for v in without.window],
                                   "areas": {c: float(without.region(c).area) for c in out["areas"]}}
    if args.table2 and suggested:
        from dobdrive.scenarios.studies.table2 import table_rows
        from dobdrive.scenarios.config import load_scenario

        scenario = load_scenario("paper-ellipse").with_overrides(
            params=args.params or "eq21", pd_form=spec.pd_form, kd=suggested[0], kp=suggested[1], host="none")
        out["table2"] = table_rows(scenario)
    if plot_path:
        from dobdrive.scenarios.studies.design_figure import design_figure

        design_figure(result, (kd, kp), suggested, plot_path, without=without,
                      relaxed=choice.region if choice.pm_range_deg != spec.pm_range_deg else None)
        out["plot"] = str(plot_path)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"Parameter-space PD design: {plant_label}; PD form {spec.pd_form} (kd in {out['kd_unit']})")
    print(f"  PM in [{spec.pm_range_deg[0]:g}, {spec.pm_range_deg[1]:g}] deg; W_S (l, h, w) = {spec.ws.as_tuple()}, "
          f"W_T = {spec.wt.as_tuple()}, {spec.weight_method} weights; {spec.n_frequencies} frequencies")
    w = result.window
    if behind:
        _print_actuator(out["actuator"], out["without_actuator"])
    print(f"  window kd [{w[0]:.4g}, {w[1]:.4g}], kp [{w[2]:.4g}, {w[3]:.4g}]; region areas: "
          + ", ".join(f"{c.replace('_', ' ')} {a:.4g}" for c, a in out["areas"].items()))
    for ring in out["admissible_boundary"][:4]:
        xs = [p[0] for p in ring]
        ys = [p[1] for p in ring]
        print(f"  admissible boundary: {len(ring)} vertices, kd [{min(xs):.4g}, {max(xs):.4g}], kp [{min(ys):.4g}, {max(ys):.4g}]")
    if not out["admissible_boundary"]:
        print("  admissible region: EMPTY")

    def describe(reports):
        for name, rep in reports.items():
            pm = "none" if rep["phase_margin_deg"] is None else f"{rep['phase_margin_deg']:.1f} deg at {rep['crossover_rps']:.2f} rad/s"
            print(f"    {name:<12} {'stable' if rep['stable'] else 'UNSTABLE':<9} PM {pm:<26} "
                  f"max |W_S S| + |W_T T| = {rep['mixed_sensitivity_peak']:.3f} at {rep['mixed_sensitivity_peak_rps']:.2f} rad/s")

    verdict = ", ".join(f"{c.replace('_', ' ')}: {'inside' if v else 'OUTSIDE'}" for c, v in inside.items())
    print(f"  point (kd, kp) = ({kd:g}, {kp:g}): {verdict}")
    describe(point_reports)
    if choice.all_constraints:
        print(f"  a PD meets every constraint over all {len(plants)} plant(s)")
    else:
        print(f"  NO PD meets every constraint over all {len(plants)} plant(s); relaxed in the order "
              f"{' -> '.join(design.RELAXATION_ORDER)}: dropped {'; '.join(choice.dropped)}")
    if suggested:
        print(f"  suggested (kd, kp) = ({suggested[0]:.4g}, {suggested[1]:.4g}), farthest from the boundary; meets {meets}")
        describe(suggested_reports)
    else:
        print(f"  suggested: {meets}")
        for entry in choice.unstabilisable:
            alone = "it" if len(entry["plants"]) == 1 else f"all of {', '.join(entry['plants'])} at once"
            print(f"    {entry['plant']}: no PD in the window stabilises {alone}; the smallest closed-loop spectral "
                  f"radius a PD in the window reaches is {entry['min_spectral_radius']:.5f} "
                  f"at (kd, kp) = ({entry['at']['kd']:.4g}, {entry['at']['kp']:.4g})")
    if "table2" in out:
        print("  Table II (paper-ellipse, host none) with the suggested gains, RMS [m]:")
        for row in out["table2"]:
            print(f"    {row['corner']}  PD {_cell(row['controllers']['pd']):>22}"
                  f"  PD+DOB {_cell(row['controllers']['pd+dob']):>22}")
    if plot_path:
        print(f"  plot: {plot_path}")
    print(f"  computed in {result.elapsed_s:.2f} s ({len(plants)} plant(s) x {spec.n_frequencies} frequencies)")
    return 0




def _actuator_json(actuator, actuator_box, dt: float) -> dict:
    """What the design took from the actuator, and what it could not (the nonlinear parts)."""
    from dobdrive.agent.actuator import IDEAL

    actuator = actuator if actuator is not None else IDEAL
    fields = {key: getattr(actuator, key) for key in ("dead_time_s", "time_constant_s", "angle_limit_rad",
                                                     "rate_limit_rps", "dead_band_rad")}
    return {"name": actuator.name, **{k: (None if v == float("inf") else v) for k, v in fields.items()},
            "dead_time_steps": None if any(k == "dead_time_s" for k, _, _ in actuator_box)
            else actuator.dead_time_steps(dt),
            "box": {key: [low, high] for key, low, high in actuator_box},
            "in_design": ["dead_time_s (z^-N)", "time_constant_s (ZOH with the car)"],
            "not_in_design": [key for key, _, _ in _NONLINEAR if getattr(actuator, key) != getattr(IDEAL, key)]}


def _print_actuator(info: dict, without: dict) -> None:
    box = "; ".join(f"{key} in [{low:g}, {high:g}]" for key, (low, high) in info["box"].items())
    delay = f"z^-{info['dead_time_steps']}" if info["dead_time_steps"] is not None else "z^-N at each vertex"
    print(f"  actuator {info['name']}: lag {info['time_constant_s']:g} s with the car (ZOH), dead time "
          f"{info['dead_time_s']:g} s as {delay}" + (f"; box: {box}" if box else ""))
    skipped = [f"{label} {info[key]:g} {unit}" for key, label, unit in _NONLINEAR if key in info["not_in_design"]]
    if skipped:
        print(f"  not in the design (nonlinear): {', '.join(skipped)}")
    print("  without the actuator: region areas "
          + ", ".join(f"{c.replace('_', ' ')} {a:.4g}" for c, a in without["areas"].items()))
