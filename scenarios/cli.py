"""The ``dobdrive`` command line: a thin layer over :mod:`scenarios.api`.

Bad input ends with one line ``dobdrive: error: FIELD: ...`` on stderr and exit
status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from agent.sumo_adapter import SumoError
from scenarios.config import CONTROLLERS, ScenarioError
from sumo_net.builder import NetworkError

EXIT_BAD_INPUT = 2


class UsageError(Exception):
    """Bad command-line input (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse, but errors are one line and raise instead of printing usage."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(message)


def _non_negative_int(name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: must be a whole number (got {text!r})") from None
        if value < 0:
            raise argparse.ArgumentTypeError(f"{name}: must be >= 0 (got {value})")
        return value

    return parse


def _finite_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: must be a number (got {text!r})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name}: must be finite (got {text!r})")
        return value

    return parse


def _add_case_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="paper-ellipse", help="scenario name or .toml path (default: %(default)s)")
    parser.add_argument("--params", choices=("eq21", "table1"), help="vehicle parameter set (default: the scenario's, eq21)")
    parser.add_argument("--pd-form", choices=("backward", "backward-ts"), help="PD form (default: backward)")
    parser.add_argument("--kp", type=_finite_float("kp"), help="PD proportional gain [rad/m]")
    parser.add_argument("--kd", type=_finite_float("kd"), help="PD derivative gain")
    parser.add_argument("--nominal-model", choices=("published", "params", "scheduled"), help="observer nominal model")
    parser.add_argument("--duration-s", type=_finite_float("duration_s"), help="simulated time [s]")
    parser.add_argument("--host", choices=("none", "sumo"), help="simulation host (run: the scenario's; table2: sumo)")
    parser.add_argument("--plant", choices=("linear", "nonlinear"),
                        help="lateral plant (default: linear without SUMO, nonlinear with SUMO)")
    parser.add_argument("--vehicles", type=_non_negative_int("vehicles"), help="background vehicles on the SUMO loop")
    parser.add_argument("--sublane", type=_finite_float("sublane_resolution_m"), metavar="RES_M",
                        help="turn on SUMO's sublane model with this lateral resolution [m]")
    parser.add_argument("--net-dir", help="a prebuilt network folder (default: built into the cache when needed)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dobdrive", description="Digital PD + DOB/CDOB path following (Wang & Guvenc).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run one case")
    _add_case_options(run)
    run.add_argument("--controller", choices=CONTROLLERS, nargs="+",
                     help="controller(s) (default: the scenario's); several run side by side")
    run.add_argument("--rerun", metavar="FILE.rrd", help="write a rerun recording of the run(s)")
    run.add_argument("--spatial-hz", type=_finite_float("spatial_hz"), default=20.0,
                     help="rate of the spatial data in a recording (default: %(default)s Hz)")
    run.add_argument("--speed-kmh", type=_finite_float("speed_kmh"), help="speed V [km/h]")
    run.add_argument("--mass-kg", type=_finite_float("mass_kg"), help="virtual mass m~ [kg]")
    run.add_argument("--delay-s", type=_finite_float("actuator_delay_s"), help="actuator (CAN) delay [s]")
    run.add_argument("--sensor-delay-s", type=_finite_float("sensor_delay_s"), help="sensor (CAN) delay [s]")
    run.add_argument("--wind-n", type=_finite_float("wind_n"), help="crosswind force in every zone of the scenario [N]")

    table2 = sub.add_parser("table2", help="reproduce the paper's Table II")
    _add_case_options(table2)
    table2.set_defaults(default_host="sumo")
    table2.add_argument("--rerun", metavar="DIR", help="write one recording per corner (PD and PD+DOB side by side)")

    figures = sub.add_parser("figures", help="write the paper's Figures 8-19 and Table II as PNG files")
    figures.add_argument("--out", default="figures", help="folder (created; default: %(default)s)")
    figures.add_argument("--host", choices=("none", "sumo"), default="none", help="simulation host (default: none)")

    view = sub.add_parser("view", help="open a recording in the rerun viewer")
    view.add_argument("file", help="a .rrd recording")
    view.add_argument("--png", metavar="FILE.png",
                      help="no viewer: draw what the recording holds into a PNG (for machines without a screen)")

    net = sub.add_parser("net", help="the SUMO network")
    net_sub = net.add_subparsers(dest="net_command", required=True, parser_class=_Parser)
    net_build = net_sub.add_parser("build", help="write the network, routes, zones and .sumocfg")
    net_build.add_argument("--out", default="dobdrive-net", help="folder (default: %(default)s)")
    net_build.add_argument("--scenario", default="paper-crosswind", help="scenario whose zones and traffic to build (default: %(default)s)")
    net_build.add_argument("--vehicles", type=_non_negative_int("vehicles"), help="background vehicles")
    net_build.add_argument("--json", action="store_true")

    disc = sub.add_parser("discretize", help="print the ZOH-discretised nominal plant and Q filters")
    disc.add_argument("--sample-time-s", type=_finite_float("sample_time_s"), default=0.01)
    disc.add_argument("--json", action="store_true")

    study = sub.add_parser("delay-study", help="PD, published CDOB and pd+pdob against CAN delay (Figs. 18-19)")
    study.add_argument("--delays", type=_finite_float("delays"), nargs="+", default=None,
                       help="actuator delays [s] (default: 0 0.1 0.2 0.3 0.5 0.7 1.0)")
    study.add_argument("--corners", choices=("all", "nominal"), default="all",
                       help="nominal corner and the four box corners, or the nominal only")
    study.add_argument("--scenario", default="paper-delay", help="scenario (default: %(default)s)")
    study.add_argument("--host", choices=("none", "sumo"), default="none", help="simulation host (default: none)")
    study.add_argument("--plant", choices=("linear", "nonlinear"), help="lateral plant with --host sumo (default: nonlinear)")
    study.add_argument("--plot", help="write a PNG of RMS against delay")
    study.add_argument("--json", action="store_true")

    des = sub.add_parser("design", help="robust PD design in the (kd, kp) parameter space (Section V, Figs. 8-10)")
    des.add_argument("--params", choices=("eq21", "table1"),
                     help="derive the plant(s) from this parameter set (default: the published G_n of eq. 21/23)")
    des.add_argument("--pd-form", choices=("backward", "backward-ts"), default="backward", help="PD form (default: %(default)s)")
    des.add_argument("--pm", type=_finite_float("pm"), nargs=2, metavar=("MIN", "MAX"), default=[20.0, 80.0],
                     help="phase-margin range [deg] (default: 20 80)")
    des.add_argument("--ws", type=_finite_float("ws"), nargs=3, metavar=("L", "H", "W"), default=[0.5, 4.0, 5.0],
                     help="sensitivity weight (l_s, h_s, w_s [rad/s]) (default: 0.5 4 5)")
    des.add_argument("--wt", type=_finite_float("wt"), nargs=3, metavar=("L", "H", "W"), default=[0.2, 1.8, 120.0],
                     help="complementary-sensitivity weight (l_T, h_T, w_T [rad/s]) (default: 0.2 1.8 120)")
    des.add_argument("--weights", choices=("analog", "tustin", "zoh"), default="analog",
                     help="how the weights meet the digital loop (default: %(default)s, |W(jw)|)")
    des.add_argument("--vertices", action="store_true", help="robust design: intersect the regions of the box's corners a-d")
    des.add_argument("--box-grid", type=_non_negative_int("box_grid"), default=0, metavar="N",
                     help="with --vertices: an N x N grid of the box instead of its corners")
    des.add_argument("--plant-num", type=_finite_float("plant_num"), nargs="+", metavar="B",
                     help="your own plant G(z): numerator coefficients in descending powers of z (with --plant-den)")
    des.add_argument("--plant-den", type=_finite_float("plant_den"), nargs="+", metavar="A",
                     help="denominator coefficients in descending powers of z")
    des.add_argument("--point", type=_finite_float("point"), nargs=2, metavar=("KD", "KP"), default=[0.07, 0.2],
                     help="the point to check (default: the paper's 0.07 0.2)")
    des.add_argument("--frequencies", type=_non_negative_int("frequencies"), default=2000,
                     help="frequency points of the sweep (default: %(default)s)")
    des.add_argument("--kd-range", type=_finite_float("kd_range"), nargs=2, metavar=("MIN", "MAX"),
                     help="window of the (kd, kp) plane (default: the stability region)")
    des.add_argument("--kp-range", type=_finite_float("kp_range"), nargs=2, metavar=("MIN", "MAX"))
    des.add_argument("--sample-time-s", type=_finite_float("sample_time_s"), default=0.01)
    des.add_argument("--plot", metavar="FILE.png", help="draw the region (Fig. 8), the loop's Bode plot (Fig. 9) and the robust-performance plot (Fig. 10)")
    des.add_argument("--table2", action="store_true", help="also run Table II (host none) with the suggested gains")
    des.add_argument("--json", action="store_true")

    sw = sub.add_parser("sweep", help="grid or Monte Carlo sweep over scenario parameters, on all cores or a Dask cluster")
    sw.add_argument("--scenario", default="paper-ellipse", help="scenario name or .toml path (default: %(default)s)")
    sw.add_argument("--controller", choices=CONTROLLERS, nargs="+", default=["pd", "pd+dob"],
                    help="controllers, each run on every case (default: pd pd+dob)")
    sw.add_argument("--grid", nargs="+", metavar="NAME=MIN:MAX:N", help="grid axes, e.g. speed_kmh=50:90:9 mass_kg=1600:3200:9")
    sw.add_argument("--samples", type=_non_negative_int("samples"), default=0, help="Monte Carlo: number of cases")
    sw.add_argument("--seed", type=_non_negative_int("seed"), default=0, help="Monte Carlo seed (default: %(default)s)")
    sw.add_argument("--ranges", nargs="+", metavar="NAME=MIN:MAX", help="Monte Carlo: uniform ranges")
    sw.add_argument("--params", choices=("eq21", "table1"), help="vehicle parameter set (default: the scenario's)")
    sw.add_argument("--pd-form", choices=("backward", "backward-ts"), help="PD form")
    sw.add_argument("--kp", type=_finite_float("kp"), help="PD proportional gain [rad/m]")
    sw.add_argument("--kd", type=_finite_float("kd"), help="PD derivative gain")
    sw.add_argument("--duration-s", type=_finite_float("duration_s"), help="simulated time per case [s]")
    sw.add_argument("--host", choices=("none", "sumo"), help="simulation host (default: the scenario's)")
    sw.add_argument("--plant", choices=("linear", "nonlinear"), help="lateral plant")
    sw.add_argument("--workers", type=_non_negative_int("workers"), help="local worker processes (default: the number of cores)")
    sw.add_argument("--cluster", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (e.g. tcp://10.0.0.5:8786)")
    sw.add_argument("--out", metavar="FILE", help="results file, .parquet or .csv (written in chunks as runs finish)")
    sw.add_argument("--resume", action="store_true", help="finish an interrupted sweep: run only the missing rows")
    sw.add_argument("--force", action="store_true", help="replace an existing results file")
    sw.add_argument("--plot", metavar="FILE.png", help="heat map of RMS over the two leading parameters")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--json", action="store_true", help="print the summary (and the rows without --out) as JSON")

    bench = sub.add_parser("bench", help="measure closed-loop steps per second")
    bench.add_argument("--steps", type=int, default=60_000, help="samples per timed run (default: %(default)s)")
    bench.add_argument("--repeat", type=int, default=3, help="timed runs, best kept (default: %(default)s)")
    bench.add_argument("--host", choices=("none", "sumo"), default="none")
    bench.add_argument("--vehicles", type=_non_negative_int("vehicles"), default=20, help="background vehicles for --host sumo (default: %(default)s)")
    bench.add_argument("--sweep", action="store_true",
                       help="sweep throughput: the 9 x 9 speed x mass grid (PD, PD+DOB) on 1 and 2 workers")
    bench.add_argument("--json", action="store_true")
    return parser


def _scenario_from_args(args):
    from scenarios.config import load_scenario

    scenario = load_scenario(args.scenario)
    overrides = {
        "params": args.params,
        "pd_form": args.pd_form,
        "kp": args.kp,
        "kd": args.kd,
        "nominal_model": args.nominal_model,
        "duration_s": args.duration_s,
        "host": args.host or getattr(args, "default_host", None),
        "plant": args.plant,
        "traffic_vehicles": args.vehicles,
        "sublane_resolution_m": args.sublane,
    }
    for attr, field_name in (("speed_kmh", "speed_kmh"), ("mass_kg", "mass_kg"),
                             ("delay_s", "actuator_delay_s"), ("sensor_delay_s", "sensor_delay_s")):
        if hasattr(args, attr):
            overrides[field_name] = getattr(args, attr)
    scenario = scenario.with_overrides(**overrides)
    if getattr(args, "wind_n", None) is not None:
        if not scenario.crosswind:
            raise ScenarioError(f"wind_n: scenario {scenario.name!r} has no crosswind zone to set")
        from dataclasses import replace

        zones = tuple(replace(z, force_n=args.wind_n) for z in scenario.crosswind)
        scenario = scenario.with_overrides(crosswind=zones)
    return scenario


def _fmt(value, digits: int = 4) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _record_path(args):
    return check_writable(args.rerun, "rerun") if getattr(args, "rerun", None) else None


def cmd_run(args) -> int:
    from scenarios.api import run_case

    record = _record_path(args)
    if args.spatial_hz <= 0 or args.spatial_hz > 100:
        raise ScenarioError(f"spatial_hz: must be in (0, 100] Hz (got {args.spatial_hz:g})")
    scenario = _scenario_from_args(args)
    controllers = args.controller or [scenario.controller]
    every = max(1, int(round(1.0 / (args.spatial_hz * scenario.sample_time_s)))) if record else 0
    results = []
    interrupted = False
    for name in controllers:
        result = run_case(scenario, name, net_dir=args.net_dir, traffic_every=every)
        results.append(result)
        if (result.summary.get("event") or "").startswith("interrupted"):
            interrupted = True
            break
    if record:
        from scenarios.recording import write_recording

        write_recording(results, record, spatial_hz=args.spatial_hz)
    if args.json:
        print(json.dumps(results[0].summary if len(results) == 1 else [r.summary for r in results]))
    else:
        for result in results:
            _print_run(result)
        if record:
            print(f"recording: {record} (open it: dobdrive view {record})")
    if interrupted:
        print("dobdrive: interrupted (the recording holds what was simulated)", file=sys.stderr)
        return 130
    return 0


def _print_run(result) -> None:
    """Human-readable lines for one run."""
    print(result.describe())
    if result.summary["start"] != "rest":
        print(f"  start: {result.summary['start']}")
    print(f"  {result.summary['steps']} steps in {result.summary['wall_s']:.3f} s (host {result.summary['host']}, "
          f"plant {result.summary['plant']})")
    if result.summary.get("event"):
        print(f"  event: {result.summary['event']}")
    if result.summary["host"] == "sumo":
        s = result.summary
        print(f"  SUMO: {s['background_vehicles']} background vehicles; ego slowed by traffic "
              f"{100 * s['slowed_fraction']:.1f}% of the time (min {s['min_speed_kmh']:.1f} km/h); "
              f"collisions {s['collisions']}, teleports {s['teleports']}, samples outside its lane {s['lane_violations']}; "
              f"lane centre vs ellipse {1000 * s['lane_error_m']:.2f} mm")


def _cell(rms, stable, unstable_at) -> str:
    if not stable:
        return f"unstable at t = {unstable_at:.2f} s"
    return f"{rms:.4f}"


def cmd_table2(args) -> int:
    from scenarios.api import table2_rows

    record_dir = None
    if args.rerun:
        record_dir = Path(args.rerun)
        if not record_dir.is_dir():
            raise ScenarioError(f"rerun: folder {args.rerun!r} does not exist")
        check_writable(str(record_dir / "table2.rrd"), "rerun")
    scenario = _scenario_from_args(args)
    t0 = time.perf_counter()
    rows = table2_rows(scenario, net_dir=args.net_dir, record_dir=record_dir)
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"Table II: RMS lateral deviation [m] on {scenario.name}, host {rows[0]['host']} "
          f"({rows[0]['plant']} plant), params {scenario.params}, "
          f"PD form {scenario.pd_form} (kp={scenario.kp:g}, kd={scenario.kd:g}), nominal model {scenario.nominal_model}")
    header = f"{'corner':<7}{'V km/h':>7}{'m~ kg':>7}  {'PD':>24}{'PD+DOB':>24}{'ratio':>7}   {'paper PD':>9}{'paper DOB':>10}{'ratio':>7}"
    print(header)
    print("-" * len(header))
    for row in rows:
        print(
            f"{row['corner']:<7}{row['speed_kmh']:>7g}{row['mass_kg']:>7g}  "
            f"{_cell(row['pd_rms_m'], row['pd_stable'], row['pd_unstable_at_s']):>24}"
            f"{_cell(row['pd_dob_rms_m'], row['pd_dob_stable'], row['pd_dob_unstable_at_s']):>24}"
            f"{_fmt(row['ratio'], 2):>7}   {_fmt(row['paper_pd_rms_m']):>9}{_fmt(row['paper_pd_dob_rms_m']):>10}"
            f"{_fmt(row['paper_ratio'], 2):>7}"
        )
    ratios = [r["ratio"] for r in rows]
    if all(r is not None for r in ratios):
        worst = max(ratios)
        verdict = "holds" if worst <= 0.55 else "does NOT hold"
        print(f"PD+DOB / PD at most {worst:.2f} (paper: 0.51; claim 'PD+DOB <= 0.55 PD' {verdict}).")
    else:
        print("Some cases are unstable: the paper's claim cannot be checked there (see the cells).")
    print(f"({len(rows) * 2} runs in {wall:.2f} s)")
    return 0


def cmd_discretize(args) -> int:
    from agent.discretize import published_gn_z, q_cdob_z, q_dob_z

    dt = args.sample_time_s
    if not dt > 0:
        raise ScenarioError(f"sample_time_s: must be > 0 s (got {dt:g})")
    out = {"Gn_z": published_gn_z(dt).as_dict(), "Q_dob_z": q_dob_z(dt).as_dict(),
           "Q_cdob_z": q_cdob_z(dt).as_dict(), "sample_time_s": dt}
    if args.json:
        print(json.dumps(out))
        return 0
    for key in ("Gn_z", "Q_dob_z", "Q_cdob_z"):
        num = " ".join(f"{c:+.6g}" for c in out[key]["num"])
        den = " ".join(f"{c:+.6g}" for c in out[key]["den"])
        print(f"{key}: num [{num}]  den [{den}]")
    return 0


def cmd_design(args) -> int:
    from agent import design
    from agent.discretize import derived_gn_z, published_gn_z
    from agent.params import NOMINAL_POINT, PAPER_BOX, get_param_set

    plot_path = check_writable(args.plot, "plot") if args.plot else None
    dt = args.sample_time_s
    if not dt > 0:
        raise ScenarioError(f"sample_time_s: must be > 0 s (got {dt:g})")
    if args.box_grid and not args.vertices:
        raise ScenarioError("box_grid: only with --vertices")
    spec = design.DesignSpec(
        pd_form=args.pd_form, pm_range_deg=tuple(args.pm),
        ws=design.Weight(*args.ws, kind="sensitivity"), wt=design.Weight(*args.wt, kind="complementary"),
        n_frequencies=args.frequencies, weight_method=args.weights)
    params_name = args.params or "eq21"
    if args.plant_num or args.plant_den:
        if not (args.plant_num and args.plant_den):
            raise ScenarioError("plant_num: give --plant-num and --plant-den together")
        if args.vertices or args.params:
            raise ScenarioError("plant_num: a given plant excludes --params and --vertices")
        from agent.discretize import DiscreteTF

        try:
            plant = DiscreteTF.from_coefficients(args.plant_num, args.plant_den, dt)
        except ValueError as exc:
            raise ScenarioError(f"plant: {exc}") from None
        design.check_plant(plant, "plant")
        plants = [("plant", plant)]
        plant_label = f"given G(z) = [{' '.join(f'{c:g}' for c in args.plant_num)}] / [{' '.join(f'{c:g}' for c in args.plant_den)}]"
    elif args.vertices:
        plants = design.box_plants(get_param_set(params_name), PAPER_BOX, dt, args.box_grid)
        plant_label = f"params {params_name}, " + (f"{args.box_grid} x {args.box_grid} grid of the box" if args.box_grid
                                                  else "box vertices a-d")
    elif args.params:
        plants = [("nominal", derived_gn_z(get_param_set(args.params), NOMINAL_POINT.speed_kmh / 3.6,
                                           NOMINAL_POINT.mass_kg, dt))]
        plant_label = f"params {args.params} at 60 km/h, 2000 kg (eq. 5)"
    else:
        plants = [("nominal", published_gn_z(dt))]
        plant_label = "published G_n (eq. 21, ZOH = eq. 23)"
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
    suggested, meets = design.suggestion(result)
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
        "suggested": ({"kd": suggested[0], "kp": suggested[1], "meets": meets, "per_plant": suggested_reports}
                      if suggested else None),
        "elapsed_s": result.elapsed_s,
    }
    if args.table2 and suggested:
        from scenarios.api import table2_rows
        from scenarios.config import load_scenario

        scenario = load_scenario("paper-ellipse").with_overrides(
            params=params_name, pd_form=spec.pd_form, kd=suggested[0], kp=suggested[1], host="none")
        out["table2"] = table2_rows(scenario)
    if plot_path:
        from scenarios.figures import design_figure

        design_figure(result, (kd, kp), suggested, plot_path)
        out["plot"] = str(plot_path)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"Parameter-space PD design: {plant_label}; PD form {spec.pd_form} (kd in {out['kd_unit']})")
    print(f"  PM in [{spec.pm_range_deg[0]:g}, {spec.pm_range_deg[1]:g}] deg; W_S (l, h, w) = {spec.ws.as_tuple()}, "
          f"W_T = {spec.wt.as_tuple()}, {spec.weight_method} weights; {spec.n_frequencies} frequencies")
    w = result.window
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
    if suggested:
        print(f"  suggested (kd, kp) = ({suggested[0]:.4g}, {suggested[1]:.4g}), farthest from the boundary; meets {meets}")
        describe(suggested_reports)
    else:
        print(f"  suggested: {meets}")
    if "table2" in out:
        print("  Table II (paper-ellipse, host none) with the suggested gains, RMS [m]:")
        for row in out["table2"]:
            print(f"    {row['corner']}  PD {_cell(row['pd_rms_m'], row['pd_stable'], row['pd_unstable_at_s']):>22}"
                  f"  PD+DOB {_cell(row['pd_dob_rms_m'], row['pd_dob_stable'], row['pd_dob_unstable_at_s']):>22}")
    if plot_path:
        print(f"  plot: {plot_path}")
    print(f"  computed in {result.elapsed_s:.2f} s ({len(plants)} plant(s) x {spec.n_frequencies} frequencies)")
    return 0


def _sweep_spec(args):
    from dataclasses import replace

    from scenarios.sweep import Axis, Range, SweepSpec, scenario_digest

    if args.resume and args.force:
        raise ScenarioError("resume: --resume and --force exclude each other")
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"workers: must be >= 1 (got {args.workers})")
    if (args.resume or args.force) and not args.out:
        raise ScenarioError("out: --resume and --force need --out FILE")
    grid = tuple(Axis.parse(text) for text in (args.grid or ()))
    ranges = tuple(Range.parse(text) for text in (args.ranges or ()))
    overrides = {"params": args.params, "pd_form": args.pd_form, "kp": args.kp, "kd": args.kd,
                 "duration_s": args.duration_s, "host": args.host, "plant": args.plant}
    overrides = tuple(sorted((k, v) for k, v in overrides.items() if v is not None))
    spec = SweepSpec(args.scenario, tuple(dict.fromkeys(args.controller)), grid, ranges, args.samples, args.seed, overrides)
    return replace(spec, base_digest=scenario_digest(spec.base()))


def cmd_sweep(args) -> int:
    from scenarios import sweep

    spec = _sweep_spec(args)
    plot_path = check_writable(args.plot, "plot") if args.plot else None
    cases = spec.cases()
    base = spec.base()
    sweep.validate_cases(spec, base, cases)
    store = None
    if args.out:
        check_writable(args.out, "out")
    if args.cluster:
        sweep.connect_cluster(args.cluster).close()  # fail early, before anything is written, if it is unreachable
    if args.out:
        store = sweep.ResultStore(args.out, spec, spec.parameters, resume=args.resume, force=args.force)
    outcome = sweep.run_sweep(spec, store, workers=args.workers, cluster=args.cluster, progress=not args.no_progress,
                              validated_cases=cases)
    rows = outcome.rows
    worst = sweep.worst_cases(rows, spec.controllers)
    ratio = sweep.dob_ratio_check(rows)
    if plot_path and rows:
        from scenarios.figures import sweep_figure

        sweep_figure(rows, spec, plot_path)
    summary = {
        "cases": len(cases), "controllers": list(spec.controllers), "runs_total": len(cases) * len(spec.controllers),
        "ran": outcome.ran, "resumed_rows": outcome.skipped, "rows": len(rows), "interrupted": outcome.interrupted,
        "backend": outcome.backend, "workers": outcome.workers, "wall_s": outcome.wall_s,
        "runs_per_s": outcome.runs_per_s, "steady_runs_per_s": outcome.steady_runs_per_s,
        "worst": {name: w["worst"] for name, w in worst.items()},
        "unstable": {name: len(w["unstable"]) for name, w in worst.items()},
        "errors": {name: len(w["errors"]) for name, w in worst.items()},
        "dob_ratio": ratio, "out": str(store.out) if store else None,
        "plot": str(plot_path) if plot_path else None,
    }
    if args.json:
        if not store:
            summary["results"] = rows
        print(json.dumps(summary))
    else:
        where = f"the Dask cluster at {args.cluster} ({outcome.workers} workers)" if args.cluster else f"{outcome.workers} local worker(s)"
        steady = f" ({outcome.steady_runs_per_s:.1f} runs/s once the workers were up)" if outcome.steady_runs_per_s else ""
        print(f"sweep {spec.scenario}: {len(cases)} cases x {len(spec.controllers)} controllers; ran {outcome.ran}"
              + (f", {outcome.skipped} already done" if outcome.skipped else "")
              + f" in {outcome.wall_s:.1f} s on {where}: {outcome.runs_per_s:.1f} runs/s{steady}")
        for name, w in worst.items():
            row = w["worst"]
            if row:
                at = ", ".join(f"{p}={row[p]:g}" for p in spec.parameters)
                print(f"  {name:<8} worst RMS {row['rms_lateral_m']:.4f} m (max {row['max_lateral_m']:.4f} m) at {at}; "
                      f"{len(w['unstable'])} unstable, {len(w['errors'])} failed of {w['runs']}")
            else:
                print(f"  {name:<8} no stable run; {len(w['unstable'])} unstable, {len(w['errors'])} failed of {w['runs']}")
            for bad in (w["unstable"] + w["errors"])[:3]:
                at = ", ".join(f"{p}={bad[p]:g}" for p in spec.parameters)
                what = bad.get("error") or (f"unstable at t = {bad['unstable_at_s']:.2f} s" if bad.get("unstable_at_s") else "unstable")
                print(f"           {what} at {at}")
        if ratio:
            if ratio["max_ratio"] is None:
                print("  PD+DOB / PD: PD is stable at no case; the paper's claim cannot be checked")
            else:
                verdict = "holds" if not ratio["exceptions"] else f"does NOT hold at {len(ratio['exceptions'])} case(s)"
                print(f"  PD+DOB / PD: {ratio['min_ratio']:.2f}-{ratio['max_ratio']:.2f} over the {ratio['cases']} cases where "
                      f"PD is stable (paper's claim <= {ratio['limit']:g} {verdict})")
        if store:
            print(f"  results: {store.out} ({len(rows)} rows)")
        if plot_path:
            print(f"  plot: {plot_path}")
    if outcome.interrupted:
        print(f"dobdrive: interrupted: {len(rows)} finished rows kept"
              + (f" in {store.out}; run again with --resume to finish" if store else ""), file=sys.stderr)
        return 130
    return 0


def _bench_sweep(args) -> dict:
    from scenarios.sweep import Axis, SweepSpec, run_sweep

    spec = SweepSpec("paper-ellipse", ("pd", "pd+dob"),
                     (Axis("speed_kmh", 50.0, 90.0, 9), Axis("mass_kg", 1600.0, 3200.0, 9)),
                     overrides=(("host", "none"),))
    out = {"runs": 162}
    for workers in (1, 2):
        outcome = run_sweep(spec, None, workers=workers, progress=False)
        out[f"workers_{workers}"] = {"wall_s": outcome.wall_s, "runs_per_s": outcome.runs_per_s,
                                     "steady_runs_per_s": outcome.steady_runs_per_s}
        case_walls = [r["wall_s"] for r in outcome.rows]
    out["scaling_steady"] = out["workers_2"]["steady_runs_per_s"] / out["workers_1"]["steady_runs_per_s"]
    out["scaling_wall"] = out["workers_2"]["runs_per_s"] / out["workers_1"]["runs_per_s"]
    out["case_60s_wall_s_max"] = max(case_walls)
    out["case_60s_wall_s_median"] = float(sorted(case_walls)[len(case_walls) // 2])
    return out


def cmd_net(args) -> int:
    from scenarios.config import load_scenario
    from scenarios.sumo_host import network_config
    from sumo_net.builder import build_network

    scenario = load_scenario(args.scenario)
    if args.vehicles is not None:
        scenario = scenario.with_overrides(traffic_vehicles=args.vehicles)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"out: {args.out!r} exists and is not a folder")
    check_writable(str(out / "x"), "out") if out.is_dir() else check_writable(str(out), "out")
    files = build_network(out, network_config(scenario))
    report = dict(files.report, folder=str(files.folder), config=str(files.config))
    if args.json:
        print(json.dumps(report))
    else:
        print(f"wrote {files.folder}: {files.net.name}, {files.routes.name}, {files.additional.name}, {files.config.name}")
        print(f"  loop {report['loop_length_m']:.2f} m, {len(report['zones'])} crosswind zone(s), "
              f"{report['traffic']['vehicles']} background vehicles")
        print(f"  ego lane centre line vs the analytic ellipse: max {1000 * report['ego_lane_max_error_m']:.3f} mm")
        print(f"  open it: sumo-gui -c {files.config}")
    return 0


def _bench_sumo(args) -> dict:
    from agent.sumo_adapter import SumoAdapter
    from agent.geometry import PolylineTrack
    from scenarios.api import run_case
    from scenarios.config import load_scenario
    from scenarios.sumo_host import network_config
    from sumo_net.builder import cached_network, ego_lane_polyline

    steps = args.steps
    scenario = load_scenario("paper-crosswind").with_overrides(
        host="sumo", traffic_vehicles=args.vehicles, duration_s=steps * 0.01)
    files = cached_network(network_config(scenario))
    # bare SUMO stepping with the same traffic and one moveToXY per step
    track = PolylineTrack(ego_lane_polyline(files.net))
    bare = math.inf
    for _ in range(args.repeat):
        adapter = SumoAdapter(files.config)
        adapter.start()
        try:
            adapter.add_ego("loop", 0, 4.0, scenario.speed_mps)
            s = 4.0
            t0 = time.perf_counter()
            for _ in range(steps):
                x, y, heading = track.pose_at(s)
                adapter.move_ego(x, y, (90.0 - math.degrees(heading)) % 360.0)
                adapter.step()
                adapter.set_ego_speed(scenario.speed_mps)
                s += scenario.speed_mps * 0.01
            bare = min(bare, time.perf_counter() - t0)
        finally:
            adapter.close()
    t0 = time.perf_counter()
    import rerun  # noqa: F401  - one-time cost, reported separately
    from scenarios.recording import write_recording

    import_s = time.perf_counter() - t0
    full = math.inf
    plain_wall = math.inf
    recorded_wall = math.inf
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = run_case(scenario, "pd+dob", net_dir=files.folder)
            plain_wall = min(plain_wall, time.perf_counter() - t0)
            full = min(full, result.summary["loop_wall_s"])
            t0 = time.perf_counter()
            recorded = run_case(scenario, "pd+dob", net_dir=files.folder, traffic_every=5)
            write_recording([recorded], Path(folder) / "bench.rrd")
            recorded_wall = min(recorded_wall, time.perf_counter() - t0)
    return {"host": "sumo", "controller": "pd+dob", "plant": "nonlinear", "background_vehicles": args.vehicles,
            "steps": steps, "steps_per_s": steps / full, "bare_sumo_steps_per_s": steps / bare,
            "cost_ratio": full / bare, "run_wall_s": plain_wall, "recorded_run_wall_s": recorded_wall,
            "recording_overhead": recorded_wall / plain_wall - 1.0, "rerun_import_s": import_s}


def cmd_bench(args) -> int:
    from scenarios.api import build_case
    from scenarios.config import load_scenario
    from agent.sim import run_closed_loop

    if args.steps < 1 or args.repeat < 1:
        raise ScenarioError("steps: --steps and --repeat must be >= 1")
    if args.sweep:
        out = _bench_sweep(args)
        if args.json:
            print(json.dumps(out))
        else:
            for workers in (1, 2):
                rec = out[f"workers_{workers}"]
                print(f"sweep, 9 x 9 grid x (PD, PD+DOB) = 162 runs, {workers} worker(s): {rec['runs_per_s']:.1f} runs/s "
                      f"({rec['wall_s']:.1f} s incl. worker start-up), {rec['steady_runs_per_s']:.1f} runs/s once up")
            print(f"scaling 2 vs 1 worker: {out['scaling_steady']:.2f}x once up, {out['scaling_wall']:.2f}x overall (target 1.7x)")
            print(f"one 60 s case without SUMO: median {out['case_60s_wall_s_median']:.3f} s, max {out['case_60s_wall_s_max']:.3f} s")
        return 0
    if args.host == "sumo":
        out = _bench_sumo(args)
        if args.json:
            print(json.dumps(out))
        else:
            print(f"SUMO-hosted PD+DOB loop (nonlinear plant, {args.vehicles} vehicles): {out['steps_per_s']:,.0f} steps/s")
            print(f"bare SUMO stepping + one moveToXY per step:  {out['bare_sumo_steps_per_s']:,.0f} steps/s")
            print(f"cost ratio full / bare: {out['cost_ratio']:.3f} (target <= 1.25)")
            print(f"run {out['run_wall_s']:.2f} s, recorded (20 Hz spatial, all vehicles) {out['recorded_run_wall_s']:.2f} s: "
                  f"overhead {100 * out['recording_overhead']:.0f}% (target <= 20%), plus {out['rerun_import_s']:.2f} s "
                  "once per process to import rerun-sdk")
        return 0
    scenario = load_scenario("paper-ellipse").with_overrides(duration_s=args.steps * 0.01, cases=())
    best = math.inf
    for _ in range(args.repeat):
        setup = build_case(scenario, "pd+dob")
        setup.controller.reset()
        trace = run_closed_loop(setup.plant, setup.controller, setup.curvature_1pm, setup.wind_force_n, 0.01)
        best = min(best, trace.wall_s)
    t0 = time.perf_counter()
    from scenarios.api import run_table2

    run_table2()
    table2_wall = time.perf_counter() - t0
    from agent import design
    from agent.params import EQ21, PAPER_BOX

    design.design_region(design.box_plants(EQ21, PAPER_BOX, 0.01), design.DesignSpec())  # imports, caches
    design_wall = math.inf
    for _ in range(args.repeat):
        design_wall = min(design_wall, design.design_region(design.box_plants(EQ21, PAPER_BOX, 0.01),
                                                            design.DesignSpec()).elapsed_s)
    out = {"controller": "pd+dob", "host": "none", "steps": args.steps, "steps_per_s": args.steps / best,
           "table2_wall_s": table2_wall, "design_4_vertices_2000_frequencies_s": design_wall}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"PD+DOB closed loop without SUMO: {out['steps_per_s']:,.0f} steps/s (best of {args.repeat} x {args.steps} steps)")
        print(f"dobdrive table2 (8 runs of 60 s): {table2_wall:.2f} s")
        print(f"parameter-space design, 4 vertices x 2000 frequencies: {design_wall:.2f} s (target < 2 s)")
    return 0


def check_writable(path_text: str, field: str) -> Path:
    """Fail before any work if ``path_text`` cannot be written (missing folder, no permission)."""
    path = Path(path_text)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ScenarioError(f"{field}: folder {str(folder)!r} does not exist")
    if path.is_dir():
        raise ScenarioError(f"{field}: {path_text!r} is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise ScenarioError(f"{field}: cannot write {path_text!r} (permission denied)")
    try:  # the temporary file the result will be written to, then renamed
        handle, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(handle)
        os.unlink(probe)
    except OSError as exc:
        raise ScenarioError(f"{field}: cannot write in {str(folder)!r} ({exc.strerror})") from None
    return path


def write_atomically(path: Path, write) -> None:
    """Call ``write(temporary_path)`` and rename onto ``path``: a failed run never truncates ``path``."""
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    os.close(handle)
    try:
        write(temporary)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def cmd_delay_study(args) -> int:
    from scenarios.config import load_scenario
    from scenarios.delay_study import DEFAULT_DELAYS_S, delay_study, findings, format_table, plot, study_points

    delays = tuple(args.delays) if args.delays else DEFAULT_DELAYS_S
    plot_path = check_writable(args.plot, "plot") if args.plot else None
    scenario = load_scenario(args.scenario).with_overrides(host=args.host, plant=args.plant)
    for delay in delays:
        scenario.with_overrides(actuator_delay_s=delay)  # validates every delay before the runs
    points = study_points()[:1] if args.corners == "nominal" else None
    t0 = time.perf_counter()
    rows = delay_study(delays, scenario, points)
    wall = time.perf_counter() - t0
    if plot_path:
        write_atomically(plot_path, lambda tmp: plot(rows, tmp))
    if args.json:
        print(json.dumps(rows))
        return 0
    print(format_table(rows))
    print()
    for line in findings(rows):
        print(f"- {line}")
    print(f"({len(rows)} runs in {wall:.1f} s{'; plot: ' + str(plot_path) if plot_path else ''})")
    return 0


def cmd_figures(args) -> int:
    from scenarios.figures import write_figures

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"out: {args.out!r} exists and is not a folder")
    if not out.exists():
        check_writable(str(out), "out")
        out.mkdir()
    check_writable(str(out / "fig11_path.png"), "out")
    for path in write_figures(out, host=args.host):
        print(path)
    return 0


def cmd_view(args) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise ScenarioError(f"file: no recording at {args.file!r}")
    with open(path, "rb") as handle:
        magic = handle.read(4)
    if magic[:3] != b"RRF":
        raise ScenarioError(f"file: {args.file!r} is not a rerun recording (.rrd)")
    if args.png:
        from scenarios.recording import render_preview

        print(render_preview(path, check_writable(args.png, "png")))
        return 0
    viewer = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not os.path.exists(viewer):
        raise ScenarioError("view: the rerun viewer is not installed (pip install rerun-sdk)")
    return subprocess.call([viewer, str(path)])


COMMANDS = {"run": cmd_run, "view": cmd_view, "figures": cmd_figures, "table2": cmd_table2, "discretize": cmd_discretize, "bench": cmd_bench,
            "delay-study": cmd_delay_study, "net": cmd_net, "design": cmd_design, "sweep": cmd_sweep}


def main(argv=None) -> int:
    """Entry point of the ``dobdrive`` console script."""
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        return COMMANDS[args.command](args)
    except (UsageError, ScenarioError, ValueError, NetworkError, SumoError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        print(f"dobdrive: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("dobdrive: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (| head): not an error
        return 0
    except OSError as exc:  # an output that cannot be written, a file that cannot be read
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"dobdrive: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
