"""Tier 2: closed loop without SUMO: Table II, model regulation, crosswind, stability, determinism."""

import sys

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from agent.controllers import PDController, PDGains
from agent.discretize import published_gn_z
from agent.path import CrosswindZone
from agent.sim import LinearPlant, run_closed_loop
from scenarios import load_scenario, run_case, run_table2


@pytest.fixture(scope="module")
def table2():
    return run_table2()


def test_table2_dob_at_most_055_of_pd_everywhere(table2):
    assert len(table2) == 4
    for row in table2:
        assert row["pd_stable"] and row["pd_dob_stable"]
        assert row["pd_dob_rms_m"] <= 0.55 * row["pd_rms_m"], row


def test_table2_pd_trend_matches_the_paper(table2):
    """PD RMS grows with speed and with mass, as in the paper's Table II."""
    rms = {(r["speed_kmh"], r["mass_kg"]): r["pd_rms_m"] for r in table2}
    assert rms[(50, 1600)] < rms[(50, 3200)] < rms[(90, 3200)]
    assert rms[(50, 1600)] < rms[(90, 1600)] < rms[(90, 3200)]
    for row in table2:
        assert 0.01 < row["pd_rms_m"] < 0.5  # centimetres, as in the paper


def test_rms_is_over_every_sample():
    result = run_case(load_scenario("paper-ellipse").with_overrides(cases=()), "pd")
    y = result.lateral_deviation_m
    assert result.summary["steps"] == 6000 == y.size
    assert result.rms_lateral_m == pytest.approx(np.sqrt(np.mean(y**2)))
    assert result.summary["max_lateral_m"] == pytest.approx(np.max(np.abs(y)))


def _lane_change(duration_s, steps):
    t = np.arange(steps) * 0.01
    return np.where(t < duration_s, 0.5 * (1 - np.cos(np.pi * t / duration_s)), 1.0)


@pytest.mark.parametrize("corner", ["a", "b", "c", "d"])
def test_dob_regulates_the_uncertain_plant_towards_the_nominal(corner):
    """Model regulation (eq. 13), in the time domain.

    Metric: RMS over 20 s of y(t) - y_nominal(t) for a 1 m half-cosine lane change
    of 8 s on a straight road, where y_nominal is PD on the nominal model G_n(z)
    (eq. 23 at full precision).  The manoeuvre is inside the band where Q_DOB is
    close to 1 (its natural frequency is 2 rad/s); for a 2 s lane change or a step
    the DOB loop is *not* closer (see README, findings).
    """
    base = load_scenario("paper-ellipse")
    point = next(c for c in base.cases if c.name == corner)
    scenario = base.with_overrides(path_kind="straight", duration_s=20.0, cases=(),
                                   speed_kmh=point.speed_kmh, mass_kg=point.mass_kg)
    reference = _lane_change(8.0, scenario.steps)
    nominal = run_closed_loop(LinearPlant.from_transfer_function(published_gn_z()), PDController(PDGains(), 0.01),
                              np.zeros(scenario.steps), np.zeros(scenario.steps), 0.01, reference_m=reference)
    gap = {}
    for controller in ("pd", "pd+dob"):
        y = run_case(scenario, controller, reference_m=reference).lateral_deviation_m
        gap[controller] = np.sqrt(np.mean((y - nominal.lateral_deviation_m) ** 2))
    assert gap["pd+dob"] < gap["pd"], gap


def test_crosswind_dob_beats_pd():
    scenario = load_scenario("paper-crosswind")
    pd = run_case(scenario, "pd")
    dob = run_case(scenario, "pd+dob")
    assert pd.summary["wind_n"] == 500.0
    assert dob.rms_lateral_m < pd.rms_lateral_m
    # the wind acts where s is in [400, 700): the DOB's estimate moves there
    inside = (dob.arc_length_m >= 450) & (dob.arc_length_m < 700)
    before = dob.arc_length_m < 390
    assert np.abs(np.diff(dob.trace.observer_estimate[inside])).max() > 0
    assert not np.allclose(dob.trace.wind_force_n[inside], 0) and np.allclose(dob.trace.wind_force_n[before], 0)


def test_constant_crosswind_on_a_straight_road_leaves_no_steady_deviation_with_dob():
    scenario = load_scenario("paper-crosswind").with_overrides(
        path_kind="straight", duration_s=40.0, crosswind=(CrosswindZone(0.0, 1e6, 500.0),))
    dob = run_case(scenario, "pd+dob").lateral_deviation_m
    pd = run_case(scenario, "pd").lateral_deviation_m
    assert np.abs(dob).max() > 1e-3  # the wind did push the car
    assert np.abs(dob[-500:]).max() < 1e-9  # ... and the DOB removed it entirely
    assert np.abs(pd[-500:]).min() > 1e-3  # PD alone keeps an offset


@pytest.mark.parametrize("corner", ["c", "d"])
def test_table1_with_paper_gains_is_unstable_at_90_kmh(corner):
    base = load_scenario("paper-ellipse").with_overrides(params="table1")
    point = next(c for c in base.cases if c.name == corner)
    for controller in ("pd", "pd+dob"):
        result = run_case(base.with_overrides(speed_kmh=point.speed_kmh, mass_kg=point.mass_kg, cases=()), controller)
        assert not result.stable
        assert 0.0 < result.summary["unstable_at_s"] < 60.0
        assert result.summary["rms_lateral_m"] is None
        assert np.all(np.isfinite(result.lateral_deviation_m))


def test_published_cdob_drifts_on_the_ellipse_without_delay():
    """NOTES.md s. 5: the CDOB loop is blind to low-frequency deviation; curvature drives it off."""
    result = run_case(load_scenario("paper-ellipse").with_overrides(cases=()), "pd+cdob")
    assert not result.stable
    assert result.summary["unstable_at_s"] < 60.0


def test_same_inputs_give_identical_outputs():
    scenario = load_scenario("paper-crosswind")
    first = run_case(scenario, "pd+dob")
    second = run_case(scenario, "pd+dob")
    assert_array_equal(first.lateral_deviation_m, second.lateral_deviation_m)
    assert_array_equal(first.trace.observer_estimate, second.trace.observer_estimate)


def test_the_step_loop_calls_neither_control_nor_scipy():
    scenario = load_scenario("paper-crosswind").with_overrides(duration_s=2.0)
    from scenarios.api import build_case

    setup = build_case(scenario, "pd+dob")
    setup.controller.reset()
    called = set()

    def profiler(frame, event, arg):
        if event in ("call", "c_call"):
            module = frame.f_globals.get("__name__", "") if event == "call" else getattr(arg, "__module__", "") or ""
            called.add(module.split(".")[0])

    sys.setprofile(profiler)
    try:
        trace = run_closed_loop(setup.plant, setup.controller, setup.curvature_1pm, setup.wind_force_n, 0.01)
    finally:
        sys.setprofile(None)
    assert trace.steps == 200
    assert "control" not in called and "scipy" not in called, called
    assert {"agent"} <= called
