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

# the constraints whose regions the design maps, in the order its output lists them
_CONSTRAINTS = ("stable", "phase_margin", "mixed_sensitivity", "admissible")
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

    plot_path = check_writable(args.plot, "plot", suffixes=(".png",)) if args.plot else None
    dt = args.sample_time_s
    spec = _spec_of(args)
    actuator, actuator_box = _actuator_of(args)
    plants, plant_label, _ = design_plants(dt, args.params, args.vertices, args.box_grid,
                                           args.plant_num, args.plant_den, actuator, actuator_box)
    result = design.design_region(plants, spec, _window_of(args))
    choice = design.relaxed_suggestion(result)
    out = _design_json(result, plants, plant_label, tuple(args.point), choice)
    without = None
    if actuator is not None or actuator_box:
        out["actuator"] = _actuator_json(actuator, actuator_box, dt)
        without = _without_actuator(out, args, spec)
    if args.table2 and choice.point:
        out["table2"] = _table2_rows(args, spec, choice.point)
    if plot_path:
        from dobdrive.scenarios.studies.design_figure import design_figure

        design_figure(result, tuple(args.point), choice.point, plot_path, without=without,
                      relaxed=choice.region if choice.pm_range_deg != spec.pm_range_deg else None)
        out["plot"] = str(plot_path)
    if args.json:
        print(json.dumps(out))
        return 0
    _print_design(out, result, choice, len(plants))
    return 0


def _spec_of(args):
    """The :class:`dobdrive.agent.design.DesignSpec` of the command line (PD form, PM range, weights)."""
    from dobdrive.agent import design

    return design.DesignSpec(
        pd_form=args.pd_form, pm_range_deg=tuple(args.pm),
        ws=design.Weight(*args.ws, kind="sensitivity"), wt=design.Weight(*args.wt, kind="complementary"),
        n_frequencies=args.frequencies, weight_method=args.weights)


def _actuator_of(args):
    """(``--actuator`` or None, ``--actuator-box``'s dimensions); refuses ``--table2`` with either."""
    from dobdrive.agent import design
    from dobdrive.agent.actuator import actuator_from_spec

    actuator = actuator_from_spec(args.actuator) if getattr(args, "actuator", None) else None
    actuator_box = design.parse_actuator_box(getattr(args, "actuator_box", None))
    if (actuator is not None or bool(actuator_box)) and args.table2:
        raise ScenarioError("table2: --table2 runs the ideal car's Table II; with --actuator run dobdrive table2 "
                            "with the car's actuator and the suggested --kd/--kp instead")
    return actuator, actuator_box


def _window_of(args):
    """``--kd-range`` and ``--kp-range`` as the window (kd0, kd1, kp0, kp1), or None (the stability region's)."""
    if not (args.kd_range or args.kp_range):
        return None
    if not (args.kd_range and args.kp_range):
        raise ScenarioError("kd_range: give --kd-range and --kp-range together")
    return (args.kd_range[0], args.kd_range[1], args.kp_range[0], args.kp_range[1])


def _reports(plants, kd: float, kp: float, spec) -> dict:
    """Each plant's :class:`dobdrive.agent.design.PointReport` at (kd, kp), as a dict, by the plant's name."""
    from dobdrive.agent import design

    return {name: design.evaluate_point(plant, kd, kp, spec).as_dict() for name, plant in plants}


def _design_json(result, plants, plant_label: str, point: tuple[float, float], choice) -> dict:
    """What the design found (the JSON of ``--json``, before the actuator, Table II and plot entries)."""
    from dobdrive.agent import design

    spec, (kd, kp), suggested = result.spec, point, choice.point
    inside = {c: result.region(c).contains(design.shapely_point(kd, kp)) for c in _CONSTRAINTS}
    out = {
        "plants": plant_label, "pd_form": spec.pd_form, "pm_range_deg": list(spec.pm_range_deg),
        "ws": list(spec.ws.as_tuple()), "wt": list(spec.wt.as_tuple()), "weight_method": spec.weight_method,
        "frequencies": spec.n_frequencies, "window": [float(v) for v in result.window],
        "kd_unit": "rad s/m" if spec.pd_form == "backward-ts" else "rad/m",
        "areas": {c: float(result.region(c).area) for c in _CONSTRAINTS},
        "admissible_boundary": design.polylines(result.admissible),
        "point": {"kd": kd, "kp": kp, "inside": inside, "per_plant": _reports(plants, kd, kp, spec)},
        "suggested": ({"kd": suggested[0], "kp": suggested[1], **choice.as_dict(),
                       "per_plant": _reports(plants, *suggested, spec)} if suggested else None),
        "all_constraints_met": choice.all_constraints, "relaxed": list(choice.dropped),
        "relaxation_order": list(design.RELAXATION_ORDER),
        "elapsed_s": result.elapsed_s,
    }
    if choice.unstabilisable:
        out["unstabilisable"] = list(choice.unstabilisable)
    return out


def _without_actuator(out: dict, args, spec):
    """The same design without the actuator (a :class:`dobdrive.agent.design.DesignResult`); its plants, window
    and areas go into ``out["without_actuator"]``."""
    from dobdrive.agent import design

    ideal_plants, ideal_label, _ = design_plants(args.sample_time_s, args.params, args.vertices, args.box_grid)
    without = design.design_region(ideal_plants, spec)
    out["without_actuator"] = {"plants": ideal_label, "window": [float(v) for v in without.window],
                               "areas": {c: float(without.region(c).area) for c in out["areas"]}}
    return without


def _table2_rows(args, spec, suggested: tuple[float, float]) -> list[dict]:
    """Table II (paper-ellipse, host none) with the suggested gains (``--table2``)."""
    from dobdrive.scenarios.config import load_scenario
    from dobdrive.scenarios.studies.table2 import table_rows

    scenario = load_scenario("paper-ellipse").with_overrides(
        params=args.params or "eq21", pd_form=spec.pd_form, kd=suggested[0], kp=suggested[1], host="none")
    return table_rows(scenario)


def _print_design(out: dict, result, choice, n_plants: int) -> None:
    """The design as text: the set-up, the regions, the checked point, the suggestion, Table II."""
    spec = result.spec
    print(f"Parameter-space PD design: {out['plants']}; PD form {spec.pd_form} (kd in {out['kd_unit']})")
    print(f"  PM in [{spec.pm_range_deg[0]:g}, {spec.pm_range_deg[1]:g}] deg; W_S (l, h, w) = {spec.ws.as_tuple()}, "
          f"W_T = {spec.wt.as_tuple()}, {spec.weight_method} weights; {spec.n_frequencies} frequencies")
    if "actuator" in out:
        _print_actuator(out["actuator"], out["without_actuator"])
    _print_regions(out, result.window)
    point = out["point"]
    verdict = ", ".join(f"{c.replace('_', ' ')}: {'inside' if v else 'OUTSIDE'}" for c, v in point["inside"].items())
    print(f"  point (kd, kp) = ({point['kd']:g}, {point['kp']:g}): {verdict}")
    _print_reports(point["per_plant"])
    _print_suggestion(out, choice, n_plants)
    if "table2" in out:
        print("  Table II (paper-ellipse, host none) with the suggested gains, RMS [m]:")
        for row in out["table2"]:
            print(f"    {row['corner']}  PD {_cell(row['controllers']['pd']):>22}"
                  f"  PD+DOB {_cell(row['controllers']['pd+dob']):>22}")
    if "plot" in out:
        print(f"  plot: {out['plot']}")
    print(f"  computed in {result.elapsed_s:.2f} s ({n_plants} plant(s) x {spec.n_frequencies} frequencies)")


def _print_regions(out: dict, window) -> None:
    """The window, the regions' areas and the admissible region's boundary (its first four rings)."""
    w = window
    print(f"  window kd [{w[0]:.4g}, {w[1]:.4g}], kp [{w[2]:.4g}, {w[3]:.4g}]; region areas: "
          + ", ".join(f"{c.replace('_', ' ')} {a:.4g}" for c, a in out["areas"].items()))
    for ring in out["admissible_boundary"][:4]:
        xs = [p[0] for p in ring]
        ys = [p[1] for p in ring]
        print(f"  admissible boundary: {len(ring)} vertices, kd [{min(xs):.4g}, {max(xs):.4g}], kp [{min(ys):.4g}, {max(ys):.4g}]")
    if not out["admissible_boundary"]:
        print("  admissible region: EMPTY")


def _print_reports(reports: dict) -> None:
    """A line per plant: stable or not, its phase margin and crossover, its mixed-sensitivity peak."""
    for name, rep in reports.items():
        pm = "none" if rep["phase_margin_deg"] is None else f"{rep['phase_margin_deg']:.1f} deg at {rep['crossover_rps']:.2f} rad/s"
        print(f"    {name:<12} {'stable' if rep['stable'] else 'UNSTABLE':<9} PM {pm:<26} "
              f"max |W_S S| + |W_T T| = {rep['mixed_sensitivity_peak']:.3f} at {rep['mixed_sensitivity_peak_rps']:.2f} rad/s")


def _print_suggestion(out: dict, choice, n_plants: int) -> None:
    """Whether a PD meets every constraint (else what was relaxed), and the suggestion: its reports, or why no PD
    stabilises the plants."""
    from dobdrive.agent import design

    if choice.all_constraints:
        print(f"  a PD meets every constraint over all {n_plants} plant(s)")
    else:
        print(f"  NO PD meets every constraint over all {n_plants} plant(s); relaxed in the order "
              f"{' -> '.join(design.RELAXATION_ORDER)}: dropped {'; '.join(choice.dropped)}")
    suggested = choice.point
    if suggested:
        print(f"  suggested (kd, kp) = ({suggested[0]:.4g}, {suggested[1]:.4g}), farthest from the boundary; "
              f"meets {choice.meets}")
        _print_reports(out["suggested"]["per_plant"])
        return
    print(f"  suggested: {choice.meets}")
    for entry in choice.unstabilisable:
        alone = "it" if len(entry["plants"]) == 1 else f"all of {', '.join(entry['plants'])} at once"
        print(f"    {entry['plant']}: no PD in the window stabilises {alone}; the smallest closed-loop spectral "
              f"radius a PD in the window reaches is {entry['min_spectral_radius']:.5f} "
              f"at (kd, kp) = ({entry['at']['kd']:.4g}, {entry['at']['kp']:.4g})")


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
