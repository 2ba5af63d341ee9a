"""Sweeps over scenario parameters: grid or Monte Carlo, on local processes or a Dask cluster.

A sweep is a list of *cases* (one dict of parameter values each, numbered
``case_id``) times a list of controllers; every (case, controller) pair is one
*run* and one result row.  Cases depend only on the sweep's definition (and the
seed), rows only on their case, so results are the same whatever the number of
workers or the backend.

The package's modules:

- :mod:`~dobdrive.scenarios.sweep.spec`: the axes, :class:`SweepSpec` and its cases;
- :mod:`~dobdrive.scenarios.sweep.rows`: one run on the engine and the row of a run;
- :mod:`~dobdrive.scenarios.sweep.store`: :class:`ResultStore` (chunks, the results file, resume)
  and :func:`read_results`;
- :mod:`~dobdrive.scenarios.sweep.backends`: the local worker processes and the Dask cluster;
- :mod:`~dobdrive.scenarios.sweep.batch`: the linear time-invariant runs as one vectorised batch;
- :mod:`~dobdrive.scenarios.sweep.run`: :func:`run_sweep`, which puts them together;
- :mod:`~dobdrive.scenarios.sweep.report`: the worst cases, the paper's check, the text report, the figure;
- :mod:`~dobdrive.scenarios.sweep.command`: ``dobdrive sweep``.
"""

from dobdrive.scenarios.sweep.backends import LocalPool, connect_cluster, run_on_cluster
from dobdrive.scenarios.sweep.command import run_sweep_command, sweep_spec_from_args
from dobdrive.scenarios.sweep.report import dob_ratio_check, worst_cases
from dobdrive.scenarios.sweep.rows import error_row, execute, summary_row
from dobdrive.scenarios.sweep.run import SweepOutcome, check_controllers, prepare_networks, run_sweep
from dobdrive.scenarios.sweep.spec import (
    ALIASES, DELAY_FIELDS, EXTRA_PARAMETERS, MAX_CASES, MAX_WORKERS_PER_CORE, Axis, Range, SweepSpec, case_scenario,
    max_workers, scenario_digest, sweepable_parameters, validate_cases)
from dobdrive.scenarios.sweep.store import ResultStore, read_results

__all__ = ["EXTRA_PARAMETERS", "ALIASES", "DELAY_FIELDS", "MAX_WORKERS_PER_CORE", "MAX_CASES", "max_workers",
           "sweepable_parameters", "Axis", "Range", "SweepSpec", "scenario_digest", "case_scenario", "validate_cases",
           "error_row", "summary_row", "execute", "read_results", "ResultStore", "LocalPool", "connect_cluster",
           "run_on_cluster", "SweepOutcome", "prepare_networks", "check_controllers", "run_sweep", "worst_cases",
           "dob_ratio_check", "sweep_spec_from_args", "run_sweep_command"]
