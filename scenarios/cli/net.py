"""``dobdrive net``: build a built-in road's network, import OpenDRIVE, show a network's edges (the CLI layer:
the sub-parser, :func:`cmd_net` and :func:`run_net_command`)."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios.cli.arguments import progress_from_args
from dobdrive.scenarios.cli.options import int_at_least
from dobdrive.scenarios.cli.parsing import Parser

__all__ = ["add_parser", "cmd_net", "run_net_command"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``net`` and its sub-commands ``build``, ``import`` and ``show`` to the ``dobdrive`` parser's
    sub-parsers; return its parser."""
    net = subparsers.add_parser("net", help="SUMO networks: build the built-in roads, import OpenDRIVE")
    net_sub = net.add_subparsers(dest="net_command", required=True, parser_class=Parser, metavar="NET_COMMAND")
    net_build = net_sub.add_parser("build", help="write a built-in road's network, routes, zones and .sumocfg")
    net_build.add_argument("--out", default="dobdrive-net", help="folder (default: %(default)s)")
    net_build.add_argument("--scenario", default="paper-ellipse",
                           help="scenario whose road, zones and traffic to build (default: %(default)s, as `run`)")
    net_build.add_argument("--vehicles", type=int_at_least("vehicles", 0, 500), help="background vehicles")
    net_build.add_argument("--json", action="store_true", help="print the build report as JSON")
    net_import = net_sub.add_parser("import", help="convert an OpenDRIVE file into a SUMO network (netconvert)")
    net_import.add_argument("file", help="the .xodr file")
    net_import.add_argument("--out", required=True, help="folder for the network")
    net_import.add_argument("--json", action="store_true", help="print the result as JSON")
    net_show = net_sub.add_parser("show", help="list a network's edges, their lanes and where they lead")
    net_show.add_argument("file", help="a .net.xml")
    return net


def cmd_net(args) -> int:
    """``dobdrive net``: :func:`run_net_command`'s exit status."""
    return run_net_command(args, progress_from_args(args))


def run_net_command(args, progress=None) -> int:
    """``net build``, ``net import`` or ``net show``: print what was written (or what the network holds)."""
    if args.net_command == "import":
        return _import(args)
    if args.net_command == "show":
        from dobdrive.sumo_net.routes import describe_network

        for line in describe_network(args.file, limit=10_000):
            print(line)
        return 0
    return _build(args)


def _import(args) -> int:
    from dobdrive.sumo_net.imports import import_opendrive

    report = import_opendrive(args.file, args.out)
    for warning in report["netconvert_warnings"]:
        print(f"netconvert: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"wrote {report['net_file']}: {report['edges']} edges, {report['lanes']} lanes")
    print("  edges (lane indices; where they lead [from lane>to lane]):")
    for line in report["network"]:
        print(f"    {line}")
    print(f"  drive it: dobdrive run --net {shlex.quote(report['net_file'])} --route EDGE,EDGE,... [--lane START_LANE] "
          "--host sumo")
    return 0


def _build(args) -> int:
    from dobdrive.scenarios.config import load_scenario
    from dobdrive.scenarios.output.files import check_writable
    from dobdrive.scenarios.worlds import network_config
    from dobdrive.sumo_net.builder import build_network

    scenario = load_scenario(args.scenario)
    if args.vehicles is not None:
        scenario = scenario.with_overrides(traffic_vehicles=args.vehicles)
    out = args.out
    if os.path.exists(out) and not os.path.isdir(out):
        raise ScenarioError(f"out: {out!r} exists and is not a folder")
    check_writable(os.path.join(out, "x") if os.path.isdir(out) else out, "out")
    files = build_network(out, network_config(scenario))
    report = dict(files.report, folder=str(files.folder), config=str(files.config))
    if args.json:
        print(json.dumps(report))
        return 0
    vehicles = f" --vehicles {args.vehicles}" if args.vehicles is not None else ""
    print(f"wrote {files.folder}: {files.net.name}, {files.routes.name}, {files.additional.name}, {files.config.name}")
    print(f"  {report['road']} road {report['road_length_m']:.2f} m, {len(report['zones'])} crosswind zone(s), "
          f"{report['traffic']['vehicles']} background vehicles")
    print(f"  ego lane centre line vs the designed road: max {1000 * report['ego_lane_max_error_m']:.3f} mm")
    scenario_word, folder = shlex.quote(args.scenario), shlex.quote(str(files.folder))
    print(f"  drive it: dobdrive run --scenario {scenario_word} --host sumo --net-dir {folder}{vehicles}")
    print(f"  watch it: dobdrive run --scenario {scenario_word} --host sumo --gui --net-dir {folder}{vehicles}")
    return 0
