"""The batch's compiled time loop (agent/batch_step.c via dobdrive.agent.batch_kernel) against its numpy loop.

Both read the same plant and controller matrices and the same road tables;
they differ only in the order of the additions inside the two matrix products
(BLAS and einsum there, each row's non-zero entries in column order here), so
a stable run's RMS and maximum agree to rounding: within 1e-12 relative plus
1e-12 m.  (A run close to its stability limit, swinging ~2 m, amplifies the
reordering most: ~1.4e-12 relative, where the numpy loop and the engine differ
by ~2.6e-12.)  Unstable runs stop at the same sample.  Skipped, with the reason, where the extension
was not built (no C compiler at install); CI builds it and must run these.
"""

from __future__ import annotations

import os
from dataclasses import replace

import pytest
from numpy.testing import assert_allclose

from dobdrive.agent import batch_kernel
from dobdrive.agent.batch import batchable, run_batch
from dobdrive.agent.road import CrosswindZone
from dobdrive.scenarios.api import build_case
from dobdrive.scenarios.config import load_scenario
from test_batch import GRID as BATCH_GRID

RTOL = 1e-12
ATOL_M = 1e-12

built = pytest.mark.skipif(not batch_kernel.available() and not os.environ.get("CI"),
                           reason="the compiled batch loop was not built (agent/batch_step.c: no C compiler at install)")


def _grid():
    """test_batch's grid (the three controllers, delays, speeds, masses, winds, unstable runs, a shorter run)
    and what it lacks: a run that diverges at once, an actuator lag (a fifth plant state), another road."""
    base = load_scenario("paper-crosswind").with_overrides(duration_s=8.0)
    # lanes of one block with other zone layouts (more edges, a zone from s = 0, none at all): the force of
    # the last edge at or before s, lane by lane
    zones = (CrosswindZone(0.0, 60.0, 300.0), CrosswindZone(90.0, 120.0, -800.0), CrosswindZone(150.0, 151.0, 5e3))
    return BATCH_GRID + [(base.with_overrides(kp=50.0), "pd"),
                         (base.with_overrides(actuator=["time_constant_s=0.27"]), "pd+dob"),
                         (load_scenario("paper-ellipse").with_overrides(duration_s=8.0), "pd+cdob"),
                         (base.with_overrides(crosswind=zones, speed_kmh=75.0), "pd+dob"),
                         (load_scenario("paper-ellipse").with_overrides(duration_s=8.0), "pd+dob"),
                         (base.with_overrides(crosswind=zones[1:], speed_kmh=85.0), "pd+dob")]


GRID = _grid()


@pytest.fixture(scope="module")
def cases():
    return [build_case(scenario, controller).case for scenario, controller in GRID]


def _assert_same(rows, reference):
    assert any(r.status == "unstable" for r in reference) and any(r.status == "ok" for r in reference)
    for row, ref, (scenario, controller) in zip(rows, reference, GRID):
        where = f"{controller} at {scenario.speed_kmh} km/h, {scenario.mass_kg} kg"
        assert (row.status, row.steps, row.event, row.unstable_at_s) == \
            (ref.status, ref.steps, ref.event, ref.unstable_at_s), where
        if ref.status == "ok":
            assert_allclose(row.rms_lateral_m, ref.rms_lateral_m, rtol=RTOL, atol=ATOL_M, err_msg=where)
            assert_allclose(row.max_lateral_m, ref.max_lateral_m, rtol=RTOL, atol=ATOL_M, err_msg=where)


@built
def test_the_compiled_loop_equals_the_numpy_loop(cases):
    assert batch_kernel.available(), "CI builds agent/batch_step.c: the compiled loop must be there"
    assert all(batchable(case) for case in cases)
    _assert_same(run_batch(cases, processes=1, kernel="compiled"), run_batch(cases, processes=1, kernel="numpy"))


@built
def test_the_compiled_loop_is_the_default_and_any_split_gives_the_same_rows(cases, monkeypatch):
    monkeypatch.setattr("dobdrive.agent.batch.FORK_MIN_RUNS", 4)
    _assert_same(run_batch(cases, processes=2), run_batch(cases, processes=1, kernel="compiled"))


def test_a_road_without_a_curvature_table_takes_the_numpy_loop():
    scenario = load_scenario("double-lane-change").with_overrides(host="none", duration_s=3.0)
    case = build_case(scenario, "pd+dob").case
    assert batchable(case)
    (row,) = run_batch([case], processes=1)
    (numpy_row,) = run_batch([case], processes=1, kernel="numpy")
    assert row == replace(numpy_row, wall_s=row.wall_s)
    with pytest.raises(ValueError, match="curvature table"):
        run_batch([case], processes=1, kernel="compiled")


def test_the_environment_switches_the_compiled_loop_off(monkeypatch):
    monkeypatch.setenv("DOBDRIVE_BATCH_KERNEL", "numpy")
    assert not batch_kernel.available()
    with pytest.raises(ValueError, match="kernel"):
        run_batch([], kernel="fast")
