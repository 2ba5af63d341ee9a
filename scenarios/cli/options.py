"""The argument types and option groups the ``dobdrive`` commands share (the CLI layer; no simulation here)."""

from __future__ import annotations

import argparse

from dobdrive.agent.choices import (BUILT_PLANTS, DISCRETIZATIONS, HOSTS, LONGITUDINAL_MODELS, NOMINAL_MODELS, PD_FORMS,
                                    START_MODES)
from dobdrive.agent.errors import DobdriveError

PLANT_HELP = ("lateral plant: " + ", ".join(BUILT_PLANTS)
              + " or an installed plug-in's name (entry points dobdrive.plants)")

__all__ = ["PLANT_HELP", "int_at_least", "finite_float", "sample_time", "controller_list", "add_case_options",
           "add_real_car_options", "add_route_options", "add_point_options", "add_web_options"]


# -- argument types ---------------------------------------------------------------------------------------

def int_at_least(name: str, low: int = 0, high: int | None = None):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: must be a whole number (got {text!r})") from None
        if value < low or (high is not None and value > high):
            allowed = f"[{low}, {high}]" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"{name}: must be {allowed} (got {value})")
        return value

    return parse


def finite_float(name: str):
    def parse(text: str) -> float:
        import math

        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: must be a number (got {text!r})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name}: must be finite (got {text!r})")
        return value

    return parse


def sample_time(name: str = "sample_time_s"):
    def parse(text: str) -> float:
        from dobdrive.agent.discretize import check_sample_time

        value = finite_float(name)(text)
        try:
            return check_sample_time(value, name)
        except DobdriveError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse




def controller_list() -> str:
    from dobdrive.agent.controllers.registry import controller_names

    return ", ".join(controller_names())


def add_case_options(parser: argparse.ArgumentParser, default_scenario: str = "paper-ellipse") -> None:
    parser.add_argument("--scenario", default=default_scenario,
                        help="a shipped scenario name or a .toml path (default: %(default)s)")
    parser.add_argument("--params", metavar="NAME|FILE.toml",
                        help="vehicle parameter set: eq21, table1, or a TOML parameter file (default: the scenario's)")
    parser.add_argument("--pd-form", choices=PD_FORMS, help="PD form of the paper's controllers")
    parser.add_argument("--kp", type=finite_float("kp"), help="PD proportional gain [rad/m]")
    parser.add_argument("--kd", type=finite_float("kd"), help="PD derivative gain [rad/m] (backward) or [rad s/m]")
    parser.add_argument("--nominal-model", choices=NOMINAL_MODELS,
                        help="the observers' nominal model G_n (with-actuator: pd+dob only, behind a nominal actuator)")
    parser.add_argument("--discretization", choices=DISCRETIZATIONS,
                        help="how the observers' nominal model and Q filters are discretised (default zoh, the paper's)")
    parser.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                        help="an option for the controllers (VALUE a TOML scalar; repeatable)")
    parser.add_argument("--duration-s", type=finite_float("duration_s"), help="simulated time [s]")
    parser.add_argument("--host", choices=HOSTS, help="simulation host")
    parser.add_argument("--plant", metavar="PLANT",
                        help=PLANT_HELP + " (default: linear without SUMO, nonlinear with SUMO)")
    parser.add_argument("--longitudinal", choices=LONGITUDINAL_MODELS,
                        help="SUMO host: the ego's speed in traffic from SUMO's car-following model or our IDM")
    parser.add_argument("--vehicles", type=int_at_least("vehicles", 0, 500), help="background vehicles (built-in roads)")
    parser.add_argument("--sublane", type=finite_float("sublane_resolution_m"), metavar="RES_M",
                        help="turn on SUMO's sublane model with this lateral resolution [m]")
    parser.add_argument("--net-dir", help="SUMO host: a network folder from `dobdrive net build` (default: the cache)")
    add_real_car_options(parser)
    add_route_options(parser)
    parser.add_argument("--json", action="store_true", help="print JSON on stdout")
    parser.add_argument("--no-progress", action="store_true", help="no progress output on stderr")


def add_real_car_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--actuator", nargs="+", metavar="PRESET|FILE.toml|KEY=VALUE",
                        help="steering actuator: ideal (default), autoware-sample, a .toml file, and/or fields "
                             "(dead_time_s, time_constant_s, angle_limit_rad, rate_limit_rps, dead_band_rad)")
    parser.add_argument("--sensors", nargs="+", metavar="PRESET|FILE.toml|KEY=VALUE",
                        help="sensors: ideal (default), autoware-sample, a .toml file, and/or fields (position_noise_m, "
                             "heading_noise_rad, *_bias_*, update_rate_hz, dropout_probability, seed)")


def add_route_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--net", metavar="FILE.net.xml", help="drive your own SUMO network (with --route)")
    parser.add_argument("--route", metavar="E1,E2,...|ROUTE_ID", help="the ego's route on --net: edge ids, or a route id")
    parser.add_argument("--route-file", metavar="FILE.rou.xml", help="the file that defines --route's route id")
    parser.add_argument("--lane", type=int_at_least("lane", 0, 31), help="the ego's lane index on --net (default 0)")
    parser.add_argument("--start-m", type=finite_float("start_m"), help="where the run starts along --route [m]")


def add_point_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--speed-kmh", type=finite_float("speed_kmh"), help="speed V [km/h]")
    parser.add_argument("--mass-kg", type=finite_float("mass_kg"), help="virtual mass m~ = m / mu [kg]")
    parser.add_argument("--friction", type=finite_float("friction"), help="road-tyre friction mu")
    parser.add_argument("--delay-s", type=finite_float("actuator_delay_s"), help="actuator (CAN) delay [s]")
    parser.add_argument("--sensor-delay-s", type=finite_float("sensor_delay_s"), help="sensor (CAN) delay [s]")
    parser.add_argument("--wind-n", type=finite_float("wind_n"), help="crosswind force in every zone of the scenario [N]")
    parser.add_argument("--start", choices=START_MODES, help="start at rest or in steady-state cornering")


def add_web_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--web", action="store_true",
                        help="serve rerun's web viewer on 127.0.0.1 (open the printed URL in a browser, here or through "
                             "an SSH tunnel); it stays up until Ctrl-C")
    parser.add_argument("--web-port", type=int_at_least("web_port", 0, 65535), metavar="PORT",
                        help="with --web: the viewer page's port (default 9090; 0: a free one)")
    parser.add_argument("--grpc-port", type=int_at_least("grpc_port", 0, 65535), metavar="PORT",
                        help="with --web: the port the page takes the data from (default 9876; 0: a free one)")
