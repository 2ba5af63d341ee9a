"""``dobdrive discretize``: print the discretised nominal plant and Q filters (the CLI layer: the sub-parser and
:func:`cmd_discretize`; the filters are :mod:`dobdrive.agent.discretize`)."""

from __future__ import annotations

import argparse
import json

from dobdrive.agent.choices import DISCRETIZATIONS
from dobdrive.scenarios.cli.options import sample_time

__all__ = ["add_parser", "cmd_discretize"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``discretize`` and its options to the ``dobdrive`` parser's sub-parsers; return its parser."""
    disc = subparsers.add_parser("discretize", help="print the discretised nominal plant and Q filters")
    disc.add_argument("--sample-time-s", type=sample_time(), default=0.01,
                      help="Ts in [1e-4, 0.1] s (default: %(default)s)")
    disc.add_argument("--discretization", choices=DISCRETIZATIONS, default="zoh",
                      help="method for Q_DOB, Q_CDOB and G_n (default: zoh, the paper's)")
    disc.add_argument("--json", action="store_true", help="print JSON: descending powers of z, den monic")
    return disc


def cmd_discretize(args) -> int:
    """``dobdrive discretize``: G_n(z), Q_DOB(z) and Q_CDOB(z) at ``--sample-time-s``, as lines or JSON; 0."""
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
