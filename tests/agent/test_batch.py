"""The batched sweep core (dobdrive.agent.batch) against the per-case engine, on a grid that covers what it batches.

Both paths step the same plant and controller objects; they differ only in the
order of floating-point operations (a matrix product per sample instead of the
filters' scalar recursions).  Over a stable 10 s run that reorders sums of ~1e3
terms of size ~1e-2 m, so the RMS and maximum agree to ~1e-13 relative; the
issue's bound, 1e-9, is the tolerance.  Unstable runs must stop at the same
sample.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dobdrive.agent import batch
from dobdrive.agent.batch import batchable, run_batch
from dobdrive.scenarios.api import build_case, run_case
from dobdrive.scenarios.config import load_scenario

RTOL = 1e-9


def _grid():
    base = load_scenario("paper-crosswind").with_overrides(duration_s=10.0)
    out = []
    for controller in ("pd", "pd+dob", "pd+cdob"):
        for speed, mass, wind, act, sen in itertools.product((50.0, 90.0), (1600.0, 3200.0), (0.0, 800.0),
                                                             (0.0, 0.1), (0.0, 0.05)):
            scenario = base.with_overrides(speed_kmh=speed, mass_kg=mass, actuator_delay_s=act, sensor_delay_s=sen,
                                           crosswind=tuple(replace(z, force_n=wind) for z in base.crosswind))
            out.append((scenario, controller))
    # a shorter run among the others (runs of different lengths share a batch)
    out.append((base.with_overrides(duration_s=4.0, speed_kmh=70.0), "pd+dob"))
    return out


GRID = _grid()


@pytest.fixture(scope="module")
def engine_rows():
    return [run_case(scenario, controller).summary for scenario, controller in GRID]


@pytest.fixture(scope="module")
def cases():
    built = [build_case(scenario, controller).case for scenario, controller in GRID]
    assert all(batchable(case) for case in built)
    return built


def _compare(rows, reference):
    assert any(r["status"] == "unstable" for r in reference), "the grid should hold unstable runs too"
    assert any(r["status"] == "ok" for r in reference)
    for row, ref, (scenario, controller) in zip(rows, reference, GRID):
        where = f"{controller} at {scenario.speed_kmh} km/h, {scenario.mass_kg} kg"
        assert row.status == ref["status"], where
        assert row.unstable_at_s == ref["unstable_at_s"], where
        assert row.event == ref["event"], where
        if ref["status"] == "ok":
            assert_allclose(row.rms_lateral_m, ref["rms_lateral_m"], rtol=RTOL, err_msg=where)
            assert_allclose(row.max_lateral_m, ref["max_lateral_m"], rtol=RTOL, err_msg=where)


def test_batch_equals_engine_on_a_grid(cases, engine_rows):
    _compare(run_batch(cases, processes=1), engine_rows)


def test_forked_halves_give_the_same_rows(cases, engine_rows, monkeypatch):
    monkeypatch.setattr(batch, "FORK_MIN_RUNS", 2)
    if not batch._can_fork():
        pytest.skip("the batch forks only on Linux")
    _compare(run_batch(cases, processes=2), engine_rows)


def test_what_is_not_batchable_says_so():
    base = load_scenario("paper-crosswind")
    assert not batchable(build_case(base, "pd+pdob").case)  # adapts online
    assert not batchable(build_case(base.with_overrides(plant="nonlinear"), "pd").case)
    assert not batchable(build_case(base.with_overrides(start="steady-state"), "pd").case)
    assert not batchable(build_case(base.with_overrides(nominal_model="scheduled"), "pd+dob").case)


def test_a_diverging_run_does_not_disturb_its_neighbours():
    base = load_scenario("paper-crosswind").with_overrides(duration_s=10.0)
    unstable = base.with_overrides(kp=50.0)  # far beyond the stable PD gains: diverges within a second
    runs = [(base, "pd"), (unstable, "pd"), (base, "pd+dob"), (unstable, "pd+dob")]
    rows = run_batch([build_case(s, c).case for s, c in runs], processes=1)
    alone = [run_batch([build_case(s, c).case], processes=1)[0] for s, c in runs]
    assert rows[1].status == "unstable" and rows[3].status == "unstable"
    for together, single in zip(rows, alone):
        assert together.status == single.status and together.unstable_at_s == single.unstable_at_s
        if together.status == "ok":
            assert_allclose(together.rms_lateral_m, single.rms_lateral_m, rtol=RTOL)
    assert np.isfinite(rows[0].rms_lateral_m)


@pytest.mark.parametrize("method", ["tustin", "backward", "al-alaoui"])
def test_batch_equals_engine_with_every_discretisation(method):
    """The observers' filters by Tustin (a feed-through in Q: the algebraic loop the realisation solves),
    backward difference and Al-Alaoui (their cancelled common factors): the batch still equals the engine."""
    base = load_scenario("paper-crosswind").with_overrides(duration_s=10.0, discretization=method)
    grid = [(base.with_overrides(speed_kmh=speed, mass_kg=mass, actuator_delay_s=act), controller)
            for controller in ("pd+dob", "pd+cdob") for speed, mass in ((50.0, 1600.0), (90.0, 3200.0))
            for act in (0.0, 0.1)]
    cases = [build_case(scenario, controller).case for scenario, controller in grid]
    assert all(batchable(case) for case in cases)
    for row, (scenario, controller) in zip(run_batch(cases), grid):
        ref = run_case(scenario, controller).summary
        assert (row.status, row.unstable_at_s) == (ref["status"], ref["unstable_at_s"]), (controller, scenario.speed_kmh)
        if ref["status"] == "ok":
            assert_allclose(row.rms_lateral_m, ref["rms_lateral_m"], rtol=RTOL)
            assert_allclose(row.max_lateral_m, ref["max_lateral_m"], rtol=RTOL)


def test_cases_that_share_their_plant_and_host_give_the_same_rows(cases):
    """The batched sweep builds a case's controllers on one shared plant and host (issue 27): the same rows,
    to the bit, as cases built apart."""
    shared_built = []
    for scenario, controller in GRID:
        shared_built.append(build_case(scenario, controller, warnings=False, shared={}).case)
    pairs = {}
    for scenario, controller in GRID[:8]:
        parts = pairs.setdefault(id(scenario), {})
        shared_built.append(build_case(scenario, controller, shared=parts).case)
    rows = run_batch(shared_built[:len(GRID)] + shared_built[len(GRID):], processes=1)
    apart = run_batch(cases + cases[:8], processes=1)
    assert [(r.status, r.rms_lateral_m, r.max_lateral_m, r.unstable_at_s) for r in rows] == \
        [(r.status, r.rms_lateral_m, r.max_lateral_m, r.unstable_at_s) for r in apart]


def test_a_shared_plant_is_one_object_for_the_controllers_of_a_scenario():
    scenario = GRID[0][0]
    parts = {}
    first = build_case(scenario, "pd", shared=parts).case
    second = build_case(scenario, "pd+dob", shared=parts).case
    alone = build_case(scenario, "pd+dob").case
    assert first.plant is second.plant and first.host is second.host and alone.plant is not first.plant
    assert first.controller is not second.controller
