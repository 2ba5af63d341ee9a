"""Tier 2: closed loop without SUMO: Table II, model regulation, crosswind, stability, determinism."""

import numpy as np
import pytest
from conftest import context, simulate_siso_loop
from numpy.testing import assert_array_equal

from dobdrive.agent.controllers.paper import PD
from dobdrive.agent.discretize import published_gn_z
from dobdrive.agent.road import CrosswindZone
from dobdrive.scenarios import load_scenario, run_case, run_table2


@pytest.fixture(scope="module")
def table2():
    return run_table2()


def test_table2_dob_at_most_055_of_pd_everywhere(table2):
    assert len(table2) == 4
    for row in table2:
        pd, dob = row["controllers"]["pd"], row["controllers"]["pd+dob"]
        assert pd["stable"] and dob["stable"]
        assert dob["rms_lateral_m"] <= 0.55 * pd["rms_lateral_m"], row
        assert row["ratio"] == pytest.approx(dob["rms_lateral_m"] / pd["rms_lateral_m"])


def test_table2_pd_trend_matches_the_paper(table2):
    """PD RMS grows with speed and with mass, as in the paper's Table II."""
    rms = {(r["speed_kmh"], r["mass_kg"]): r["controllers"]["pd"]["rms_lateral_m"] for r in table2}
    assert rms[(50, 1600)] < rms[(50, 3200)] < rms[(90, 3200)]
    assert rms[(50, 1600)] < rms[(90, 1600)] < rms[(90, 3200)]
    for value in rms.values():
        assert 0.01 < value < 0.5  # centimetres, as in the paper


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
    nominal = simulate_siso_loop(published_gn_z(), PD(context()), reference, np.zeros(scenario.steps))
    gap = {}
    for controller in ("pd", "pd+dob"):
        y = run_case(scenario, controller, reference_m=reference).lateral_deviation_m
        gap[controller] = np.sqrt(np.mean((y - nominal) ** 2))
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
        path_kind="straight", duration_s=40.0, crosswind=(CrosswindZone(0.0, 10_000.0, 500.0),))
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
    """docs/paper-notes.md s. 5: the CDOB loop is blind to low-frequency deviation; curvature drives it off."""
    result = run_case(load_scenario("paper-ellipse").with_overrides(cases=()), "pd+cdob")
    assert not result.stable
    assert result.summary["unstable_at_s"] < 60.0


def test_same_inputs_give_identical_outputs():
    scenario = load_scenario("paper-crosswind")
    first = run_case(scenario, "pd+dob")
    second = run_case(scenario, "pd+dob")
    assert_array_equal(first.lateral_deviation_m, second.lateral_deviation_m)
    assert_array_equal(first.trace.observer_estimate, second.trace.observer_estimate)


def test_crosswind_deviation_is_reported_inside_the_zones():
    """The whole-run RMS barely moves with the wind; inside the zones it does."""
    windy = run_case(load_scenario("paper-crosswind"), "pd")
    calm = run_case(load_scenario("paper-crosswind").with_overrides(crosswind=(CrosswindZone(400, 700, 0.0, "calm"),)), "pd")
    inside = windy.trace.wind_force_n != 0
    assert windy.summary["zone_samples"] == int(np.count_nonzero(inside)) > 0
    assert windy.summary["zone_rms_lateral_m"] == pytest.approx(np.sqrt(np.mean(windy.lateral_deviation_m[inside] ** 2)))
    assert windy.summary["zone_max_lateral_m"] == pytest.approx(np.max(np.abs(windy.lateral_deviation_m[inside])))
    assert abs(windy.rms_lateral_m / calm.rms_lateral_m - 1) < 0.05  # the whole run hardly tells the wind
    inside_calm = calm.lateral_deviation_m[inside]
    assert abs(windy.summary["zone_rms_lateral_m"] / np.sqrt(np.mean(inside_calm ** 2)) - 1) > 0.2  # inside it does
    assert "in the wind zones RMS" in windy.describe()


def test_a_delay_that_diverges_in_the_warm_up_falls_back_and_says_so():
    result = run_case(load_scenario("paper-delay").with_overrides(actuator_delay_s=1.0), "pd")
    assert result.summary["start"].startswith("open-loop steady state (the warm-up ended: unstable at t = ")
