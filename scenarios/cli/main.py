"""The ``dobdrive`` command line: a thin layer over the Python API (:mod:`dobdrive.scenarios.api` and the studies).

Bad input ends with one line ``dobdrive: error: FIELD: ...`` on stderr and exit
status 2, never a traceback.  Ctrl-C ends with status 130 and SIGTERM with 143,
both leaving every output intact and no temporary file behind.  A run that
diverges is a result (status 0); one whose controller raised ends with status 1.
An output that fails once the runs went (a full disk under a recording or a
trace file, a viewer that cannot be reached) is one line after the printed
results, and status 3.  Nothing heavy is imported before the subcommand needs it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys

from dobdrive.agent.choices import (BATCH_MODES, BENCH_PARTS, DISCRETIZATIONS, HOSTS, PD_FORMS, START_MODES,
                                    WEIGHT_METHODS)
from dobdrive.agent.errors import (
    DobdriveError,
    OutputError,
    RecordingError,
    ScenarioError,
    given,
)
from dobdrive.agent.status import FAILED, RunStatus

from dobdrive.scenarios.cli.options import (  # the argument types and the option groups several commands share
    int_at_least as _int_at_least,
    finite_float as _finite_float,
    sample_time as _sample_time,
    controller_list as _controller_names,
    add_case_options as _add_case_options,
    add_real_car_options as _add_real_car_options,
    add_route_options as _add_route_options,
    add_point_options as _add_point_options,
    add_web_options as _add_web_options,
    PLANT_HELP as _PLANT_HELP,
)

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_OUTPUT_FAILED = 3  # the results are printed, but an output failed (a full disk, a viewer not reached)
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
_TERMINATED = {"flag": False}
MAX_FREQUENCIES = 200_000  # design: frequency points (each costs a few complex numbers per plant and per curve)
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class UsageError(Exception):
    """Bad command-line input (exit status 2)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C (the run stops cleanly, outputs stay intact), exit status 143."""


def _on_sigterm(signum, frame):  # noqa: ARG001 - signal handler signature
    _TERMINATED["flag"] = True
    raise Terminated()


class _Parser(argparse.ArgumentParser):
    """argparse, but errors are one line and raise instead of printing usage, and no option may be abbreviated
    (``--dur 5`` is not ``--duration-s 5``): every parser and sub-parser is one of these."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(message)


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dobdrive", description="Digital PD + DOB/CDOB path following (Wang & Guvenc), "
                                                  "with SUMO hosting the ego.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    run = sub.add_parser("run", help="run one case (several controllers side by side)",
                         description="Run one case. Controllers: built-in names, package.module:Class or path/file.py:Class.")
    _add_case_options(run)
    _add_point_options(run)
    run.add_argument("--controller", nargs="+", metavar="CONTROLLER",
                     help=f"controller(s) (default: the scenario's); built-ins: {_controller_names()}")
    run.add_argument("--rerun", metavar="FILE.rrd", help="write a rerun recording of the run(s) (while they run)")
    run.add_argument("--trace", metavar="FILE.parquet",
                     help="write every sample of the run(s) to a Parquet file (while they run)")
    run.add_argument("--view", action="store_true", help="spawn the rerun viewer and stream the run into it as it goes")
    run.add_argument("--connect", metavar="URL",
                     help="stream the run into a running viewer or server (e.g. rerun+http://127.0.0.1:9876/proxy)")
    _add_web_options(run)
    run.add_argument("--realtime", type=_finite_float("realtime"), metavar="FACTOR",
                     help="pace the run to the wall clock (1.0 real time, 0.5 half speed)")
    run.add_argument("--gui", action="store_true", help="SUMO host: run in sumo-gui (TraCI), the view following the ego")
    run.add_argument("--screenshot", metavar="FILE.png",
                     help="with --gui: save sumo-gui's view (the ego in its traffic) to FILE.png at --screenshot-at")
    run.add_argument("--screenshot-at", type=_finite_float("screenshot_at_s"), default=None, metavar="S",
                     help="run time t [s] of the --screenshot (default: the middle of the run)")
    run.add_argument("--spatial-hz", type=_finite_float("spatial_hz"), default=20.0,
                     help="rate of the spatial data in a recording (default: %(default)s Hz)")

    table2 = sub.add_parser("table2", help="the paper's Table II (any controllers, any scenario's cases)")
    _add_case_options(table2)
    table2.add_argument("--controller", nargs="+", metavar="CONTROLLER", default=["pd", "pd+dob"],
                        help="controllers, one column each (default: pd pd+dob)")
    table2.add_argument("--rerun", metavar="DIR", help="write one recording per corner into this folder")
    table2.set_defaults(default_host="sumo")

    figures = sub.add_parser("figures", help="write the paper's Figures 8-19 and Table II as PNG files")
    figures.add_argument("--out", default="figures", help="folder (created; default: %(default)s)")
    figures.add_argument("--host", choices=HOSTS, default="none", help="simulation host (default: none)")
    figures.add_argument("--no-progress", action="store_true", help="no progress output on stderr")

    view = sub.add_parser("view", help="open a recording in the rerun viewer (or draw it into a PNG)")
    view.add_argument("file", help="a .rrd recording")
    view.add_argument("--png", metavar="FILE.png",
                      help="no viewer: draw what the recording holds into a PNG (the headless preview)")
    _add_web_options(view)

    net = sub.add_parser("net", help="SUMO networks: build the built-in roads, import OpenDRIVE")
    net_sub = net.add_subparsers(dest="net_command", required=True, parser_class=_Parser, metavar="NET_COMMAND")
    net_build = net_sub.add_parser("build", help="write a built-in road's network, routes, zones and .sumocfg")
    net_build.add_argument("--out", default="dobdrive-net", help="folder (default: %(default)s)")
    net_build.add_argument("--scenario", default="paper-ellipse",
                           help="scenario whose road, zones and traffic to build (default: %(default)s, as `run`)")
    net_build.add_argument("--vehicles", type=_int_at_least("vehicles", 0, 500), help="background vehicles")
    net_build.add_argument("--json", action="store_true", help="print the build report as JSON")
    net_import = net_sub.add_parser("import", help="convert an OpenDRIVE file into a SUMO network (netconvert)")
    net_import.add_argument("file", help="the .xodr file")
    net_import.add_argument("--out", required=True, help="folder for the network")
    net_import.add_argument("--json", action="store_true", help="print the result as JSON")
    net_show = net_sub.add_parser("show", help="list a network's edges, their lanes and where they lead")
    net_show.add_argument("file", help="a .net.xml")

    disc = sub.add_parser("discretize", help="print the discretised nominal plant and Q filters")
    disc.add_argument("--sample-time-s", type=_sample_time(), default=0.01,
                      help="Ts in [1e-4, 0.1] s (default: %(default)s)")
    disc.add_argument("--discretization", choices=DISCRETIZATIONS, default="zoh",
                      help="method for Q_DOB, Q_CDOB and G_n (default: zoh, the paper's)")
    disc.add_argument("--json", action="store_true", help="print JSON: descending powers of z, den monic")

    study = sub.add_parser("delay-study", help="controllers against CAN delay (Figs. 18-19)")
    study.add_argument("--delays", type=_finite_float("delays"), nargs="+", default=None,
                       help="actuator delays [s] (default: 0 0.1 0.2 0.3 0.5 0.7 1.0)")
    study.add_argument("--corners", choices=("all", "nominal"), default="all",
                       help="the nominal point and the four box corners, or the nominal only")
    study.add_argument("--scenario", default="paper-delay", help="scenario (default: %(default)s)")
    study.add_argument("--controller", nargs="+", metavar="CONTROLLER",
                       help="controllers (default: pd pd+cdob pd+pdob pd+smith lqr+predictor)")
    study.add_argument("--start", choices=START_MODES, default=None,
                       help="start in steady-state cornering (the scenario's) or at rest (the blind bound is reported)")
    study.add_argument("--offset-m", type=_finite_float("offset_m"), default=None, metavar="D",
                       help="a lateral offset step: the car starts D m to the left, in [-5, 5] (default: none)")
    study.add_argument("--host", choices=HOSTS, default="none", help="simulation host (default: none)")
    study.add_argument("--plant", metavar="PLANT", help=_PLANT_HELP + " (with --host sumo; default: nonlinear)")
    study.add_argument("--discretization", choices=DISCRETIZATIONS,
                       help="how the observers' nominal model and Q filters are discretised (default zoh, the paper's)")
    _add_real_car_options(study)
    _add_route_options(study)
    study.add_argument("--plot", metavar="FILE.png", help="write a PNG of RMS against delay")
    study.add_argument("--json", action="store_true", help="print the rows as JSON")
    study.add_argument("--no-progress", action="store_true", help="no progress output on stderr")

    real = sub.add_parser("realism-study", help="controllers on a car that gets more real part by part")
    real.add_argument("--controller", nargs="+", metavar="CONTROLLER",
                      help="controllers (default: the built-ins and the designed PD, PD+DOB)")
    real.add_argument("--scenario", default="paper-ellipse", help="whose cases are the corners (default: %(default)s)")
    real.add_argument("--rungs", nargs="+", metavar="RUNG", help="a part of the ladder (default: all seven)")
    real.add_argument("--start", choices=START_MODES, help="start (default: the scenario's)")
    real.add_argument("--host", choices=HOSTS, help="simulation host (default: the scenario's)")
    real.add_argument("--workers", type=_int_at_least("workers", 1, 64), default=min(2, os.cpu_count() or 1),
                      help="processes (default: 2, or 1 on one core)")
    real.add_argument("--plot", metavar="FILE.png", help="write a PNG of controllers x rungs")
    real.add_argument("--json", action="store_true", help="print the rows as JSON")
    real.add_argument("--no-progress", action="store_true", help="no progress output on stderr")

    dstudy = sub.add_parser("discretization-study",
                            help="Table II per discretisation of the observers' filters, and the DOB loop against Ts")
    dstudy.add_argument("--methods", nargs="+", metavar="METHOD",
                        help="discretisations to compare: zoh tustin backward al-alaoui (default: all four)")
    dstudy.add_argument("--sample-times-ms", type=_finite_float("sample_times_ms"), nargs="+", metavar="MS",
                        help="the sweep's sampling times [ms], each in [0.1, 100] (default: 1 2 5 10 20 50 70 100)")
    dstudy.add_argument("--scenario", default="paper-ellipse", help="Table II's scenario, its cases the corners "
                        "(default: %(default)s)")
    dstudy.add_argument("--crosswind-scenario", default="paper-crosswind",
                        help="the crosswind case, or 'none' (default: %(default)s)")
    dstudy.add_argument("--params", metavar="NAME|FILE.toml", help="vehicle parameter set (default: the scenario's)")
    dstudy.add_argument("--no-runs", action="store_true",
                        help="the sweep from the eigenvalues only (no 60 s runs at each Ts)")
    dstudy.add_argument("--plot", metavar="FILE.png", help="write a PNG of both results")
    dstudy.add_argument("--json", action="store_true", help="print everything as JSON")
    dstudy.add_argument("--no-progress", action="store_true", help="no progress output on stderr")

    des = sub.add_parser("design", help="robust PD design in the (kd, kp) parameter space (Section V, Figs. 8-10)")
    des.add_argument("--params", metavar="NAME|FILE.toml",
                     help="derive the plant(s) from this parameter set (default: the published G_n of eq. 21/23)")
    des.add_argument("--pd-form", choices=PD_FORMS, default="backward", help="PD form (default: %(default)s)")
    des.add_argument("--pm", type=_finite_float("pm"), nargs=2, metavar=("MIN", "MAX"), default=[20.0, 80.0],
                     help="phase-margin range [deg] (default: 20 80)")
    des.add_argument("--ws", type=_finite_float("ws"), nargs=3, metavar=("L", "H", "W"), default=[0.5, 4.0, 5.0],
                     help="sensitivity weight (l_s, h_s, w_s [rad/s]) (default: 0.5 4 5)")
    des.add_argument("--wt", type=_finite_float("wt"), nargs=3, metavar=("L", "H", "W"), default=[0.2, 1.8, 120.0],
                     help="complementary-sensitivity weight (l_T, h_T, w_T [rad/s]) (default: 0.2 1.8 120)")
    des.add_argument("--weights", choices=WEIGHT_METHODS, default="analog",
                     help="how the weights meet the digital loop (default: %(default)s, |W(jw)|)")
    des.add_argument("--vertices", action="store_true", help="robust design: intersect the regions of the box's corners a-d")
    des.add_argument("--box-grid", type=_int_at_least("box_grid", 0, 50), default=0, metavar="N",
                     help="with --vertices: an N x N grid of the box instead of its corners")
    des.add_argument("--actuator", nargs="+", metavar="PRESET|FILE.toml|KEY=VALUE",
                     help="design for the car behind this steering actuator: ZOH{G(s)/(tau s + 1)} z^-N (lag, dead time)")
    des.add_argument("--actuator-box", nargs="+", metavar="FIELD=MIN:MAX",
                     help="the actuator's uncertainty as box dimensions (dead_time_s, time_constant_s)")
    des.add_argument("--plant-num", type=_finite_float("plant_num"), nargs="+", metavar="B",
                     help="your own plant G(z): numerator coefficients in descending powers of z (with --plant-den)")
    des.add_argument("--plant-den", type=_finite_float("plant_den"), nargs="+", metavar="A",
                     help="denominator coefficients in descending powers of z")
    des.add_argument("--point", type=_finite_float("point"), nargs=2, metavar=("KD", "KP"), default=[0.07, 0.2],
                     help="the point to check (default: the paper's 0.07 0.2)")
    des.add_argument("--frequencies", type=_int_at_least("frequencies", 50, MAX_FREQUENCIES), default=2000,
                     help=f"frequency points of the sweep, 50 to {MAX_FREQUENCIES:,} (default: %(default)s)")
    des.add_argument("--kd-range", type=_finite_float("kd_range"), nargs=2, metavar=("MIN", "MAX"),
                     help="window of the (kd, kp) plane (default: the stability region)")
    des.add_argument("--kp-range", type=_finite_float("kp_range"), nargs=2, metavar=("MIN", "MAX"),
                     help="window of the (kd, kp) plane, kp axis (with --kd-range)")
    des.add_argument("--sample-time-s", type=_sample_time(), default=0.01, help="Ts in [1e-4, 0.1] s (default: %(default)s)")
    des.add_argument("--plot", metavar="FILE.png",
                     help="draw the region (Fig. 8), the loop's Bode plot (Fig. 9) and the robust-performance plot (Fig. 10)")
    des.add_argument("--table2", action="store_true", help="also run Table II (host none) with the suggested gains")
    des.add_argument("--json", action="store_true", help="print JSON")

    sw = sub.add_parser("sweep", help="grid or Monte Carlo sweep over scenario parameters, on all cores or a Dask cluster")
    sw.add_argument("--scenario", default="paper-ellipse", help="scenario name or .toml path (default: %(default)s)")
    sw.add_argument("--controller", nargs="+", metavar="CONTROLLER", default=["pd", "pd+dob"],
                    help="controllers, each run on every case (default: pd pd+dob)")
    sw.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                    help="an option for the controllers (VALUE a TOML scalar; repeatable)")
    sw.add_argument("--grid", nargs="+", metavar="NAME=MIN:MAX:N", help="grid axes, e.g. speed_kmh=50:90:9 mass_kg=1600:3200:9")
    sw.add_argument("--samples", type=_int_at_least("samples", 0), default=0,
                    help="Monte Carlo: number of cases (a sweep holds at most 100,000)")
    sw.add_argument("--seed", type=_int_at_least("seed", 0), default=0, help="Monte Carlo seed (default: %(default)s)")
    sw.add_argument("--ranges", nargs="+", metavar="NAME=MIN:MAX", help="Monte Carlo: uniform ranges")
    sw.add_argument("--params", metavar="NAME|FILE.toml", help="vehicle parameter set (default: the scenario's)")
    sw.add_argument("--pd-form", choices=PD_FORMS, help="PD form")
    sw.add_argument("--kp", type=_finite_float("kp"), help="PD proportional gain [rad/m]")
    sw.add_argument("--kd", type=_finite_float("kd"), help="PD derivative gain")
    sw.add_argument("--discretization", choices=DISCRETIZATIONS,
                    help="the observers' discretisation")
    sw.add_argument("--duration-s", type=_finite_float("duration_s"), help="simulated time per case [s]")
    sw.add_argument("--host", choices=HOSTS, help="simulation host (default: the scenario's)")
    sw.add_argument("--plant", metavar="PLANT", help=_PLANT_HELP)
    _add_real_car_options(sw)
    _add_route_options(sw)
    sw.add_argument("--workers", type=_int_at_least("workers", 1), metavar="K",
                    help="local worker processes (default: the number of cores; at most 4 x the cores)")
    sw.add_argument("--batch", choices=BATCH_MODES, default="auto",
                    help="auto: linear time-invariant cases run as one vectorised batch; off: every case by the engine")
    sw.add_argument("--cluster", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (e.g. tcp://10.0.0.5:8786)")
    sw.add_argument("--out", metavar="FILE", help="results file, .parquet or .csv (written in chunks as runs finish)")
    sw.add_argument("--resume", action="store_true", help="finish an interrupted sweep: run only the missing rows")
    sw.add_argument("--force", action="store_true", help="replace an existing results file")
    sw.add_argument("--plot", metavar="FILE.png", help="heat map of RMS over the two leading parameters")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--json", action="store_true", help="print the summary (and the rows without --out) as JSON")

    bench = sub.add_parser("bench", help="measure start-up, set-up, loop and sweep speed as ratios (medians, machine load)")
    bench.add_argument("--repeat", type=_int_at_least("repeat", 1, 50), default=5,
                       help="interleaved repeats of each measurement, medians reported (default: %(default)s)")
    bench.add_argument("--quick", action="store_true", help="fewer, shorter measurements (a smoke test)")
    bench.add_argument("--only", nargs="+", metavar="PART",
                       choices=BENCH_PARTS,
                       help="measure only these parts")
    bench.add_argument("--soak-full", action="store_true",
                       help="soak: the day without SUMO and the SUMO traffic-loop for an hour (default: 1 h and 10 min)")
    bench.add_argument("--json", action="store_true", help="print every figure as JSON")
    bench.add_argument("--no-progress", action="store_true", help="no progress output on stderr")

    params = sub.add_parser("params", help="vehicle parameter sets")
    params_sub = params.add_subparsers(dest="params_command", required=True, parser_class=_Parser, metavar="PARAMS_COMMAND")
    show = params_sub.add_parser("show", help="print a parameter set and what follows from it")
    show.add_argument("name", metavar="NAME|FILE.toml", help="eq21, table1, or a TOML parameter file")
    show.add_argument("--speed-kmh", type=_finite_float("speed_kmh"), help="speed for the yaw-rate gain (default: nominal)")
    show.add_argument("--json", action="store_true", help="print JSON")

    return parser


# -- helpers ----------------------------------------------------------------------------------------------

def _progress(args):
    from dobdrive.scenarios.output.progress import Progress

    return Progress(not getattr(args, "no_progress", False))


def _controller_options(args) -> dict:
    from dobdrive.agent.controllers.registry import parse_option

    return dict(parse_option(text) for text in getattr(args, "controller_option", []) or [])


def _scenario_from_args(args):
    from dobdrive.scenarios.config import load_scenario, nested_overrides, route_overrides

    scenario = load_scenario(args.scenario)
    overrides = {
        "params": getattr(args, "params", None),
        "pd_form": getattr(args, "pd_form", None),
        "kp": getattr(args, "kp", None),
        "kd": getattr(args, "kd", None),
        "nominal_model": getattr(args, "nominal_model", None),
        "discretization": getattr(args, "discretization", None),
        "duration_s": getattr(args, "duration_s", None),
        "host": getattr(args, "host", None) or getattr(args, "default_host", None),
        "plant": getattr(args, "plant", None),
        "longitudinal": getattr(args, "longitudinal", None),
        "traffic_vehicles": getattr(args, "vehicles", None),
        "sublane_resolution_m": getattr(args, "sublane", None),
        "speed_kmh": getattr(args, "speed_kmh", None),
        "mass_kg": getattr(args, "mass_kg", None),
        "friction": getattr(args, "friction", None),
        "actuator_delay_s": getattr(args, "delay_s", None),
        "sensor_delay_s": getattr(args, "sensor_delay_s", None),
        "start": getattr(args, "start", None),
    }
    overrides.update(route_overrides(args))
    for name in ("actuator", "sensors"):
        if getattr(args, name, None):
            overrides.update(nested_overrides(name, getattr(args, name)))
    options = _controller_options(args)
    if options:
        overrides["controller_options"] = tuple(sorted({**dict(scenario.controller_options), **options}.items()))
    scenario = scenario.with_overrides(**overrides)
    if getattr(args, "wind_n", None) is not None:
        from dataclasses import replace

        if not scenario.crosswind:
            raise ScenarioError(f"wind_n: scenario {scenario.name!r} has no crosswind zone to set")
        scenario = scenario.with_overrides(crosswind=tuple(replace(z, force_n=args.wind_n) for z in scenario.crosswind))
    if getattr(args, "net_dir", None) and scenario.host != "sumo":
        raise ScenarioError("net_dir: --net-dir is for the SUMO host (add --host sumo)")
    return scenario


def _check_controllers(scenario, names: list[str]) -> list[str]:
    """Resolve and import every controller once, before anything runs; check the explicit options."""
    from dobdrive.agent.controllers.registry import check_explicit_options
    from dobdrive.scenarios.api import controller_class

    loaded = [controller_class(scenario, name) for name in names]
    check_explicit_options(loaded, dict(scenario.controller_options))
    return names


def _unique(names: list[str], what: str = "controller") -> list[str]:
    seen = []
    for name in names:
        if name in seen:
            print(f"dobdrive: note: {what} {name} given twice; running it once", file=sys.stderr)
        else:
            seen.append(name)
    return seen


def _warn(lines) -> None:
    for line in dict.fromkeys(lines):
        print(f"dobdrive: warning: {line}", file=sys.stderr)


def shell_quote(path) -> str:
    """A path as a shell wants it in a printed hint (``dobdrive view 'my runs/x.rrd'``)."""
    import shlex

    return shlex.quote(str(path))


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _interrupted_status() -> int:
    return EXIT_TERMINATED if _TERMINATED["flag"] else EXIT_INTERRUPTED


# -- run ----------------------------------------------------------------------------------------------------

def cmd_run(args) -> int:
    from dobdrive.scenarios.output.files import check_writable

    record = check_writable(args.rerun, "rerun", suffixes=(".rrd",)) if args.rerun else None
    trace_path = check_writable(args.trace, "trace", suffixes=(".parquet",)) if args.trace else None
    if not 0 < args.spatial_hz <= 100:
        raise ScenarioError(f"spatial_hz: must be in (0, 100] Hz (got {given(args.spatial_hz)})")
    if args.realtime is not None and not 0.01 <= args.realtime <= 100:
        raise ScenarioError(f"realtime: must be in [0.01, 100] (got {given(args.realtime)})")
    if args.view and args.connect:
        raise ScenarioError("view: --view spawns a viewer, --connect streams to one that runs; give one of them")
    if args.web and (args.view or args.connect):
        raise ScenarioError(f"web: --web serves the viewer in a browser, {'--view' if args.view else '--connect'} "
                            f"streams to a native one; give one of them")
    web_ports(args)
    scenario = _scenario_from_args(args)
    names = _check_controllers(scenario, _unique(args.controller or [scenario.controller]))
    if args.gui:
        if scenario.host != "sumo":
            raise ScenarioError("gui: sumo-gui needs the SUMO host (add --host sumo)")
        if not _has_display():
            raise ScenarioError("gui: no display (DISPLAY is not set); sumo-gui needs a screen (or run under Xvfb)")
    screenshot = None
    if args.screenshot or args.screenshot_at is not None:
        if not args.screenshot:
            raise ScenarioError("screenshot_at: give --screenshot FILE.png as well")
        if not args.gui:
            raise ScenarioError("screenshot: sumo-gui takes it; add --host sumo --gui")
        if len(names) > 1:
            raise ScenarioError("screenshot: one controller per shot (got several --controller)")
        shot = check_writable(args.screenshot, "screenshot", suffixes=(".png",))
        at = scenario.duration_s / 2 if args.screenshot_at is None else args.screenshot_at
        screenshot = (shot.resolve(), at)
    from dobdrive.agent.engine import Sinks
    from dobdrive.scenarios.api import run_case
    from dobdrive.scenarios.output.run_outputs import RunOutputs
    from dobdrive.scenarios.output.progress import stdout_to_stderr

    outputs = RunOutputs(args, scenario, record, trace_path, names)  # written while the runs go (never held in memory)
    progress = _progress(args)
    results = []
    every = max(1, int(round(1.0 / (args.spatial_hz * scenario.sample_time_s)))) if outputs.records else 0
    try:
        with stdout_to_stderr(args.json):  # what a controller prints must not break the JSON on stdout
            for name in names:
                sinks = Sinks(outputs.sinks(name, scenario.actuator_delay_s) + [progress.run_sink(f"{name} {scenario.name}")])
                result = run_case(scenario, name, net_dir=args.net_dir, traffic_every=every,
                                  sink=sinks if sinks.sinks else None, realtime_factor=args.realtime, gui=args.gui,
                                  progress=progress, screenshot=screenshot)
                results.append(result)
                if result.summary["status"] == RunStatus.INTERRUPTED:
                    break
    except BaseException:
        outputs.abort()
        raise
    failures = outputs.close()
    if any(r.summary["status"] == RunStatus.INTERRUPTED for r in results):
        outputs.stop_web()
    _warn(w for r in results for w in r.warnings)
    if args.json:
        summaries = [{k: v for k, v in r.summary.items() if k != "error_traceback"} for r in results]
        print(json.dumps(summaries[0] if len(summaries) == 1 else summaries))
    else:
        for result in results:
            _print_run(result)
        if outputs.recording_written:
            print(f"recording: {record} (open it: dobdrive view {shell_quote(record)})")
        if outputs.trace_written:
            print(f"trace: {trace_path} ({outputs.trace.rows:,} rows)")
    for line in failures:  # the results are printed; each output that failed is one line
        print(f"dobdrive: {line}", file=sys.stderr)
    failed = [r for r in results if r.summary["status"] == RunStatus.CONTROLLER_ERROR]
    for result in failed:
        print(f"dobdrive: {result.summary['event']}", file=sys.stderr)
        if result.summary.get("error_traceback"):
            print(result.summary["error_traceback"].rstrip(), file=sys.stderr)
    if any(r.summary["status"] == RunStatus.INTERRUPTED for r in results):
        where = " (the recording holds what was simulated)" if outputs.recording_written else ""
        print(f"dobdrive: interrupted{where}", file=sys.stderr)
        return _interrupted_status()
    status = EXIT_FAILED if failed else EXIT_OUTPUT_FAILED if failures or outputs.live and outputs.live.failures else 0
    if outputs.web_server is not None:
        return serve_until_interrupted(outputs.web_server, outputs.web_address, "the runs are in the viewer")
    return status


def web_ports(args) -> tuple[int, int] | None:
    """The ports ``--web`` serves on (a free one for 0), checked free on 127.0.0.1; None without ``--web``.

    Sets ``args.web_ports`` for the command that serves.  Bad input (one line, exit 2): a port option without
    ``--web``, a port in use, the same port twice."""
    if not args.web:
        for name in ("web_port", "grpc_port"):
            if getattr(args, name) is not None:
                raise ScenarioError(f"{name}: serves the web viewer; give --web as well")
        args.web_ports = None
        return None
    from dobdrive.scenarios.output.recording import GRPC_PORT, WEB_PORT, free_port, port_in_use

    ports = []
    for name, default in (("web_port", WEB_PORT), ("grpc_port", GRPC_PORT)):
        port = getattr(args, name)
        port = default if port is None else port
        if port == 0:
            port = free_port()
            while port in ports:
                port = free_port()
        elif port_in_use(port):
            raise ScenarioError(f"{name}: port {port} is in use on 127.0.0.1; give another with "
                                f"--{name.replace('_', '-')} PORT (0: a free one)")
        ports.append(port)
    if ports[0] == ports[1]:
        raise ScenarioError(f"grpc_port: must differ from web_port (both {ports[0]})")
    args.web_ports = tuple(ports)
    return args.web_ports


def serve_until_interrupted(server, address: tuple[int, int], what: str) -> int:
    """Keep the web viewer up until Ctrl-C (130) or SIGTERM (143); 3 if its server ends by itself."""
    import time

    from dobdrive.scenarios.output.recording import stop_receiver, web_url

    print(f"web: {what} at {web_url(*address)}; serving until Ctrl-C", file=sys.stderr, flush=True)
    try:
        while server.poll() is None:
            time.sleep(0.2)
    except KeyboardInterrupt:
        stop_receiver(server, settle_s=0.0)
        print("dobdrive: interrupted (the web viewer is stopped)", file=sys.stderr)
        return _interrupted_status()
    print(f"dobdrive: web: rerun's web server ended by itself (status {server.returncode})", file=sys.stderr)
    return EXIT_OUTPUT_FAILED


def _print_run(result) -> None:
    """Human-readable lines for one run."""
    s = result.summary
    print(result.describe())
    if s["start"] != "rest":
        print(f"  start: {s['start']}")
    print(f"  {s['steps']} steps in {s['wall_s']:.3g} s (host {s['host']}, plant {s['plant']})")
    if "screenshot" in s:
        print(f"  screenshot: {s['screenshot']}" if s["screenshot"] else "  screenshot: sumo-gui drew none")
    if s.get("event") and s["status"] not in FAILED:
        print(f"  event: {s['event']}")
    if s.get("note"):
        print(f"  note: {s['note']}")
    if s["host"] == "sumo":
        lane = f"; lane centre vs road {1000 * s['lane_error_m']:.2f} mm" if s.get("lane_error_m") is not None else ""
        slowed = (f"ego slowed by traffic {100 * s['slowed_fraction']:.1f}% of the time (min {s['min_speed_kmh']:.1f} km/h); "
                  if "slowed_fraction" in s else "")
        print(f"  SUMO: {s.get('background_vehicles', 0)} background vehicles; {slowed}"
              f"collisions {s['collisions']}, teleports {s['teleports']}, samples outside its lane {s['lane_violations']}"
              f"{lane}")


# -- table2 -------------------------------------------------------------------------------------------------

def cmd_table2(args) -> int:
    import time

    from dobdrive.agent.errors import RunInterrupted
    from dobdrive.scenarios.api import controller_class
    from dobdrive.scenarios.studies.table2 import format_table2, table_rows
    from dobdrive.scenarios.output.files import check_output_folder
    from dobdrive.scenarios.output.progress import stdout_to_stderr

    record_dir = check_output_folder(args.rerun, "rerun") if args.rerun else None
    scenario = _scenario_from_args(args)
    names = _check_controllers(scenario, _unique(args.controller))
    labels = [controller_class(scenario, name)[0].label for name in names]  # the rows' keys (a file's class name)
    progress = _progress(args)
    total = len(scenario.case_names()) * len(names)
    t0 = time.perf_counter()
    interrupted = None
    with progress.bar(total, "table2") as bar, stdout_to_stderr(args.json):
        try:
            rows = table_rows(scenario, names, net_dir=args.net_dir, record_dir=record_dir, progress=progress,
                              on_result=lambda corner, result: bar.update(1))
        except RunInterrupted as stop:  # Ctrl-C or SIGTERM: what finished is printed, then the status says so
            rows, interrupted = stop.partial or [], stop
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps(rows))
    elif rows:
        print(format_table2(scenario, rows, labels))
        print(f"({sum(len(r['controllers']) for r in rows)} runs in {wall:.3g} s)")
    failures = [row["recording_error"] for row in rows if row.get("recording_error")]
    for line in failures:
        print(f"dobdrive: {line}", file=sys.stderr)
    if interrupted is not None:
        done = sum(len(r["controllers"]) for r in rows)
        raise RunInterrupted(note=f"{done} of {total} runs finished" + (" (printed above)" if done else ""))
    return EXIT_OUTPUT_FAILED if failures else 0


# -- the other commands ---------------------------------------------------------------------------------------

def cmd_discretize(args) -> int:
    from dobdrive.agent.discretize import published_gn_z, q_cdob_z, q_dob_z

    dt, method = args.sample_time_s, args.discretization
    out = {"Gn_z": published_gn_z(dt, method).as_dict(), "Q_dob_z": q_dob_z(dt, method).as_dict(),
           "Q_cdob_z": q_cdob_z(dt, method).as_dict(), "sample_time_s": dt, "discretization": method}
    if args.json:
        print(json.dumps(out))
        return 0
    for key in ("Gn_z", "Q_dob_z", "Q_cdob_z"):
        num = " ".join(f"{c:+.6g}" for c in out[key]["num"])
        den = " ".join(f"{c:+.6g}" for c in out[key]["den"])
        print(f"{key}: num [{num}]  den [{den}]  ({method}, Ts = {dt:g} s)")
    return 0


def cmd_design(args) -> int:
    from dobdrive.scenarios.studies.design import run_design

    return run_design(args)


def cmd_sweep(args) -> int:
    from dobdrive.scenarios.sweep import run_sweep_command

    code = run_sweep_command(args, _controller_options(args))
    return _interrupted_status() if code == EXIT_INTERRUPTED else code


def _with_progress(module: str, function: str):
    """A command that is ``module.function(args, progress)``, imported only when it runs."""
    def command(args) -> int:
        import importlib

        return getattr(importlib.import_module(module), function)(args, _progress(args))

    return command


def cmd_figures(args) -> int:
    from dobdrive.scenarios.studies.paper_figures import write_figures
    from dobdrive.scenarios.output.files import check_output_folder

    out = check_output_folder(args.out, "out", create=True)
    for path in write_figures(out, host=args.host, progress=_progress(args)):
        print(path)
    return 0


def cmd_view(args) -> int:
    import subprocess

    from dobdrive.scenarios.output.files import check_writable
    from dobdrive.scenarios.output.recording import (
        _viewer_binary,
        check_recording,
        free_port,
        render_preview,
    )

    png = check_writable(args.png, "png", suffixes=(".png",)) if args.png else None
    if png and args.web:
        raise ScenarioError("web: --web serves the recording to a browser, --png draws it into a file; give one of them")
    check_recording(args.file)
    address = web_ports(args)
    if address:
        from dobdrive.scenarios.output.run_outputs import announce_web
        from dobdrive.scenarios.output.recording import serve_web

        server = serve_web(*address, recording=args.file)
        announce_web(address)
        return serve_until_interrupted(server, address, f"{args.file} is in the viewer")
    if png:
        print(render_preview(args.file, png))
        return 0
    if not _has_display():
        raise RecordingError(f"view: no display (DISPLAY is not set); draw the recording instead: "
                             f"dobdrive view {shell_quote(args.file)} --png out.png")
    return subprocess.call([_viewer_binary(), "--bind", "127.0.0.1", "--port", str(free_port()), str(args.file)])


def cmd_params(args) -> int:
    from dobdrive.scenarios.vehicles import describe_params

    text, data = describe_params(args.name, args.speed_kmh)
    print(json.dumps(data) if args.json else text)
    return 0


COMMANDS = {"run": cmd_run, "view": cmd_view, "figures": cmd_figures, "table2": cmd_table2,
            "discretize": cmd_discretize, "bench": _with_progress("dobdrive.scenarios.cli.bench", "run_bench"),
            "delay-study": _with_progress("dobdrive.scenarios.studies.delay", "run_delay_study_command"), "net": _with_progress("dobdrive.scenarios.cli.net", "run_net_command"),
            "design": cmd_design, "sweep": cmd_sweep, "params": cmd_params,
            "discretization-study": _with_progress("dobdrive.scenarios.studies.discretization", "run_command"),
            "realism-study": _with_progress("dobdrive.scenarios.studies.realism", "run_command")}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("dobdrive")
    except PackageNotFoundError:
        return "unknown (not installed)"


def main(argv=None) -> int:
    """Entry point of the ``dobdrive`` console script."""
    status = _main(argv)
    recording = sys.modules.get("dobdrive.scenarios.output.recording")
    if recording is not None and recording.abandoned_streams():  # rerun would wait at exit for a server that
        sys.stdout.flush()  # stopped answering, as long as it lives: everything is written, so end now
        sys.stderr.flush()
        os._exit(status)
    return status


def _main(argv=None) -> int:
    for key in _BLAS_THREADS:  # small linear algebra: threads cost more than they bring (set before numpy loads)
        os.environ.setdefault(key, "1")
    os.environ.setdefault("RUST_LOG", "off")  # rerun's own log lines (a full disk, a lost viewer): ours say it once
    if threading_is_main():
        signal.signal(signal.SIGTERM, _on_sigterm)
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # a shell's background job: an interrupt is still one
            signal.signal(signal.SIGINT, signal.default_int_handler)
    parser = _build_parser()
    try:
        args = parser.parse_args(_dash_values(sys.argv[1:] if argv is None else list(argv)))
        if args.version:
            print(f"dobdrive {_version()}")
            return 0
        if not args.command:
            raise UsageError("command: give a command (run, table2, ...; dobdrive --help lists them)")
        return COMMANDS[args.command](args)
    except (UsageError, DobdriveError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        print(f"dobdrive: error: {message}", file=sys.stderr)
        if getattr(exc, "details", ""):  # the user's own code's traceback; the edges a route may use
            print(exc.details.rstrip(), file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM (Terminated) or a command's RunInterrupted with its note
        note = getattr(exc, "note", "")
        print(f"dobdrive: interrupted{': ' + note if note else ''}", file=sys.stderr)
        return _interrupted_status()
    except BrokenPipeError:  # the reader went away (| head): not an error
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - no second BrokenPipeError at exit
        except OSError:
            pass
        return 0
    except OutputError as exc:  # an output failed after the runs (their results are printed): not bad input
        print(f"dobdrive: {exc}", file=sys.stderr)
        return EXIT_OUTPUT_FAILED
    except OSError as exc:  # an output that cannot be written, a file that cannot be read
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"dobdrive: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


_DASH_VALUE_OPTIONS = ("--route",)  # their value may start with "-" (netconvert's edge ids: -0#1)


def _dash_values(argv: list[str]) -> list[str]:
    """``--route -0#0,-0#1`` as ``--route=-0#0,-0#1``: argparse would take the value for an option."""
    out = []
    i = 0
    while i < len(argv):
        if argv[i] in _DASH_VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and not argv[i + 1].startswith("--"):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def threading_is_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
