"""The argument types and option groups the ``dobdrive`` commands share (the CLI layer; no simulation here).

A flag that sets a scenario field is declared by the field (:func:`add_field_option`): its type, its choices
and its help (with the unit and the range) come from the scenario schema (:mod:`dobdrive.scenarios.schema`),
and its word is checked by the schema as the command line is read, so a bad value ends the command before
anything runs, with the very line a scenario file's value gets (``speed_kmh: must be in [1, 300] km/h (got
400)``), exit status 2.
"""

from __future__ import annotations

import argparse

from dobdrive.agent.errors import DobdriveError, ScenarioError, given
from dobdrive.agent.validation import Field
from dobdrive.scenarios.schema import SCENARIO_SCHEMA, ZONE_SCHEMA

PLANT_HELP = SCENARIO_SCHEMA["plant"].help

__all__ = ["PLANT_HELP", "int_at_least", "finite_float", "sample_time", "controller_list", "FieldOption",
           "add_field_option", "add_case_options", "add_real_car_options", "add_route_options", "add_point_options",
           "add_web_options"]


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


class FieldOption(argparse.Action):
    """The action of a flag that sets a field (:func:`add_field_option`): the word, checked by the field, is
    the flag's value.

    A bad word raises the field's :class:`ScenarioError` as the flag is read; argparse lets it through (it
    turns only its own errors into usage lines), and the command line prints it as every
    :class:`~dobdrive.agent.errors.DobdriveError`: one line, exit status 2.
    """

    def __init__(self, option_strings, dest, field: Field | None = None, label: str | None = None, **kwargs) -> None:
        super().__init__(option_strings, dest, **kwargs)
        self.field = field
        self.label = label

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, self.field.parse(values, self.label, ScenarioError, given))


def add_field_option(parser: argparse.ArgumentParser, flag: str, field: str | Field, *, label: str | None = None,
                     what: str | None = None, note: str = "", **kwargs) -> None:
    """Add ``flag``, setting the field ``field`` (a scenario field's name, or a :class:`Field`).

    Parameters
    ----------
    flag : str
        The option (``--speed-kmh``); its name, default (None: the scenario's) and ``dest`` are argparse's.
    label : str, optional
        The name a bad value's line gives (default: the field's, ``speed_kmh``).
    what : str, optional
        The help's words (default: the field's); the range and the unit are added (:meth:`Field.describe`).
    note : str
        Words after the range (`` (default 0)``).
    **kwargs
        More of ``add_argument`` (``metavar``); a choice's values are its metavar (``{zoh,tustin,...}``,
        as argparse shows choices) unless the field takes plug-ins' names too.
    """
    field = SCENARIO_SCHEMA[field] if isinstance(field, str) else field
    if field.kind == "choice" and field.more_choices is None:
        kwargs.setdefault("metavar", "{" + ",".join(field.choices) + "}")
    parser.add_argument(flag, action=FieldOption, field=field, label=label or field.name,
                        help=(field.describe(what) + note).replace("%", "%%"), **kwargs)


def controller_list() -> str:
    from dobdrive.agent.controllers.registry import controller_names

    return ", ".join(controller_names())


def add_case_options(parser: argparse.ArgumentParser, default_scenario: str = "paper-ellipse") -> None:
    parser.add_argument("--scenario", default=default_scenario,
                        help="a shipped scenario name or a .toml path (default: %(default)s)")
    parser.add_argument("--params", metavar="NAME|FILE.toml",
                        help="vehicle parameter set: eq21, table1, or a TOML parameter file (default: the scenario's)")
    add_field_option(parser, "--pd-form", "pd_form")
    add_field_option(parser, "--kp", "kp")
    add_field_option(parser, "--kd", "kd")
    add_field_option(parser, "--nominal-model", "nominal_model")
    add_field_option(parser, "--discretization", "discretization")
    parser.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                        help="an option for the controllers (VALUE a TOML scalar; repeatable)")
    add_field_option(parser, "--duration-s", "duration_s")
    add_field_option(parser, "--host", "host")
    add_field_option(parser, "--plant", "plant", metavar="PLANT",
                     what=PLANT_HELP + " (default: linear without SUMO, nonlinear with SUMO)")
    add_field_option(parser, "--longitudinal", "longitudinal")
    add_field_option(parser, "--vehicles", "traffic_vehicles")
    add_field_option(parser, "--sublane", "sublane_resolution_m", metavar="RES_M",
                     what="turn on SUMO's sublane model with this lateral resolution")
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
    add_field_option(parser, "--lane", "route_lane", what="the ego's lane index on --net", note=" (default 0)")
    add_field_option(parser, "--start-m", "start_m", what="where the run starts along --route")


def add_point_options(parser: argparse.ArgumentParser) -> None:
    add_field_option(parser, "--speed-kmh", "speed_kmh")
    add_field_option(parser, "--mass-kg", "mass_kg")
    add_field_option(parser, "--friction", "friction")
    add_field_option(parser, "--delay-s", "actuator_delay_s")
    add_field_option(parser, "--sensor-delay-s", "sensor_delay_s")
    add_field_option(parser, "--wind-n", ZONE_SCHEMA["force_n"], label="crosswind.force_n",
                     what="crosswind force in every zone of the scenario")
    add_field_option(parser, "--start", "start")


def add_web_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--web", action="store_true",
                        help="serve rerun's web viewer on 127.0.0.1 (open the printed URL in a browser, here or through "
                             "an SSH tunnel); it stays up until Ctrl-C")
    parser.add_argument("--web-port", type=int_at_least("web_port", 0, 65535), metavar="PORT",
                        help="with --web: the viewer page's port (default 9090; 0: a free one)")
    parser.add_argument("--grpc-port", type=int_at_least("grpc_port", 0, 65535), metavar="PORT",
                        help="with --web: the port the page takes the data from (default 9876; 0: a free one)")
