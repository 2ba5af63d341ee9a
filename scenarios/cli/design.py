"""``dobdrive design``: the robust PD design in the (kd, kp) parameter space (the CLI layer: the sub-parser and
:func:`cmd_design`; the design is :mod:`dobdrive.scenarios.studies.design`)."""

from __future__ import annotations

import argparse

from dobdrive.agent.choices import WEIGHT_METHODS
from dobdrive.scenarios.cli.options import add_field_option, finite_float, int_at_least, sample_time

MAX_FREQUENCIES = 200_000  # frequency points (each costs a few complex numbers per plant and per curve)

__all__ = ["MAX_FREQUENCIES", "add_parser", "cmd_design"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``design`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    des = subparsers.add_parser("design", help="robust PD design in the (kd, kp) parameter space (Section V, Figs. 8-10)")
    des.add_argument("--params", metavar="NAME|FILE.toml",
                     help="derive the plant(s) from this parameter set (default: the published G_n of eq. 21/23)")
    add_field_option(des, "--pd-form", "pd_form", default="backward", note=" (default: backward)")
    des.add_argument("--pm", type=finite_float("pm"), nargs=2, metavar=("MIN", "MAX"), default=[20.0, 80.0],
                     help="phase-margin range [deg] (default: 20 80)")
    des.add_argument("--ws", type=finite_float("ws"), nargs=3, metavar=("L", "H", "W"), default=[0.5, 4.0, 5.0],
                     help="sensitivity weight (l_s, h_s, w_s [rad/s]) (default: 0.5 4 5)")
    des.add_argument("--wt", type=finite_float("wt"), nargs=3, metavar=("L", "H", "W"), default=[0.2, 1.8, 120.0],
                     help="complementary-sensitivity weight (l_T, h_T, w_T [rad/s]) (default: 0.2 1.8 120)")
    des.add_argument("--weights", choices=WEIGHT_METHODS, default="analog",
                     help="how the weights meet the digital loop (default: %(default)s, |W(jw)|)")
    des.add_argument("--vertices", action="store_true", help="robust design: intersect the regions of the box's corners a-d")
    des.add_argument("--box-grid", type=int_at_least("box_grid", 0, 50), default=0, metavar="N",
                     help="with --vertices: an N x N grid of the box instead of its corners")
    des.add_argument("--actuator", nargs="+", metavar="PRESET|FILE.toml|KEY=VALUE",
                     help="design for the car behind this steering actuator: ZOH{G(s)/(tau s + 1)} z^-N (lag, dead time)")
    des.add_argument("--actuator-box", nargs="+", metavar="FIELD=MIN:MAX",
                     help="the actuator's uncertainty as box dimensions (dead_time_s, time_constant_s)")
    des.add_argument("--plant-num", type=finite_float("plant_num"), nargs="+", metavar="B",
                     help="your own plant G(z): numerator coefficients in descending powers of z (with --plant-den)")
    des.add_argument("--plant-den", type=finite_float("plant_den"), nargs="+", metavar="A",
                     help="denominator coefficients in descending powers of z")
    des.add_argument("--point", type=finite_float("point"), nargs=2, metavar=("KD", "KP"), default=[0.07, 0.2],
                     help="the point to check (default: the paper's 0.07 0.2)")
    des.add_argument("--frequencies", type=int_at_least("frequencies", 50, MAX_FREQUENCIES), default=2000,
                     help=f"frequency points of the sweep, 50 to {MAX_FREQUENCIES:,} (default: %(default)s)")
    des.add_argument("--kd-range", type=finite_float("kd_range"), nargs=2, metavar=("MIN", "MAX"),
                     help="window of the (kd, kp) plane (default: the stability region)")
    des.add_argument("--kp-range", type=finite_float("kp_range"), nargs=2, metavar=("MIN", "MAX"),
                     help="window of the (kd, kp) plane, kp axis (with --kd-range)")
    des.add_argument("--sample-time-s", type=sample_time(), default=0.01, help="Ts in [1e-4, 0.1] s (default: %(default)s)")
    des.add_argument("--plot", metavar="FILE.png",
                     help="draw the region (Fig. 8), the loop's Bode plot (Fig. 9) and the robust-performance plot (Fig. 10)")
    des.add_argument("--table2", action="store_true", help="also run Table II (host none) with the suggested gains")
    des.add_argument("--json", action="store_true", help="print JSON")
    return des


def cmd_design(args) -> int:
    """``dobdrive design``: :func:`dobdrive.scenarios.studies.design.run_design`'s exit status."""
    from dobdrive.scenarios.studies.design import run_design

    return run_design(args)
