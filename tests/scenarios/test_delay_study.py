"""Tier 2: the delay study's claims (issue: CDOB as published, and a delay-tolerant design)."""

import json

import numpy as np
import pytest
from conftest import run_dobdrive

from dobdrive.scenarios import load_scenario, run_case
from dobdrive.scenarios.api import _actuator_delay
from dobdrive.scenarios.studies.delay import STUDY_CONTROLLERS, delay_study, findings

DELAYS = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)


@pytest.fixture(scope="module")
def nominal_rows():
    return delay_study(DELAYS, points=[("nominal", 60.0, 2000.0)], controllers=("pd", "pd+cdob", "pd+pdob"))


def _row(rows, controller, delay):
    return next(r for r in rows if r["controller"] == controller and r["delay_s"] == delay)


def test_pd_alone_is_unstable_from_a_delay_below_half_a_second(nominal_rows):
    assert _row(nominal_rows, "pd", 0.0)["stable"] and _row(nominal_rows, "pd", 0.1)["stable"]
    unstable = [d for d in DELAYS if _row(nominal_rows, "pd", d)["stable"] is False]
    assert unstable and min(unstable) < 0.5
    assert all(_row(nominal_rows, "pd", d)["stable"] is False for d in DELAYS if d >= 0.3)


def test_published_cdob_drifts_off_and_the_study_says_why(nominal_rows):
    for delay in DELAYS:
        row = _row(nominal_rows, "pd+cdob", delay)
        assert row["stable"] is False and row["rms_lateral_m"] is None
    text = " ".join(findings(nominal_rows))
    assert "eq. 20 -> 1" in text and "curvature" in text


def test_pdob_meets_the_papers_claim_at_the_nominal_corner(nominal_rows):
    reference = _row(nominal_rows, "pd", 0.0)["rms_lateral_m"]
    assert reference == pytest.approx(nominal_rows[0]["reference_rms_m"])
    for delay in DELAYS:
        row = _row(nominal_rows, "pd+pdob", delay)
        assert row["stable"]
        assert row["rms_lateral_m"] <= 1.5 * reference
        assert row["delay_estimate_s"] == pytest.approx(delay, abs=0.011)  # it found the delay itself
    assert _row(nominal_rows, "pd+pdob", 1.0)["rms_lateral_m"] <= 1.2 * _row(nominal_rows, "pd+pdob", 0.1)["rms_lateral_m"]


@pytest.mark.parametrize("corner", [(50, 1600), (50, 3200), (90, 1600), (90, 3200)])
def test_pdob_is_stable_at_every_corner_for_every_delay(corner):
    base = load_scenario("paper-delay").with_overrides(speed_kmh=corner[0], mass_kg=corner[1])
    for delay in DELAYS:
        result = run_case(base.with_overrides(actuator_delay_s=delay), "pd+pdob")
        assert result.stable, (corner, delay)
        assert result.summary["max_lateral_m"] < 0.1  # inside the lane, by far


@pytest.mark.parametrize("corner", [(60, 2000), (50, 1600), (50, 3200), (90, 1600), (90, 3200)])
def test_pdob_is_stable_in_crosswind_with_delay(corner):
    base = load_scenario("paper-crosswind").with_overrides(start="steady-state", speed_kmh=corner[0], mass_kg=corner[1])
    for delay in (0.0, 0.5, 1.0):
        result = run_case(base.with_overrides(actuator_delay_s=delay), "pd+pdob")
        assert result.stable, (corner, delay)


@pytest.mark.parametrize("profile", ["random", "triangle"])
@pytest.mark.parametrize("corner", [(60, 2000), (90, 1600), (90, 3200)])
def test_pdob_survives_a_delay_that_changes_at_run_time(profile, corner):
    scenario = load_scenario("paper-delay").with_overrides(
        speed_kmh=corner[0], mass_kg=corner[1], actuator_delay_s=0.2, actuator_delay_max_s=0.8,
        delay_profile=profile, delay_period_s=5.0)
    result = run_case(scenario, "pd+pdob")
    assert result.stable
    assert result.summary["max_lateral_m"] < 1.0
    if profile == "random":  # CAN delay that jumps every 5 s: the estimate moves with it, inside the bounds
        true_delay = np.asarray(_actuator_delay(scenario).schedule) * 0.01
        estimate = result.trace.delay_estimate_s
        assert len(np.unique(estimate)) >= 2
        assert np.mean((estimate >= 0.15) & (estimate <= 0.85)) >= 0.9
        # it follows with a lag (a ~20 s correlation window): closer to the truth than a fixed mid-range guess
        assert np.mean(np.abs(estimate - true_delay)) < np.mean(np.abs(0.5 - true_delay))


def test_sensor_delay_is_separate_and_adds_up():
    scenario = load_scenario("paper-delay").with_overrides(actuator_delay_s=0.3, sensor_delay_s=0.2)
    result = run_case(scenario, "pd+pdob")
    assert result.stable and result.trace.delay_estimate_s[-1] == pytest.approx(0.5, abs=0.011)
    pd = run_case(scenario.with_overrides(actuator_delay_s=0.0, sensor_delay_s=0.3), "pd")
    assert not pd.stable  # a sensor delay destabilises PD just as an actuator delay does


def test_steady_state_start_is_steady():
    """At t = 0 the delayed loops start in steady cornering: no start transient."""
    result = run_case(load_scenario("paper-delay").with_overrides(actuator_delay_s=1.0), "pd+pdob")
    assert result.summary["start"].startswith(("steady state", "after a"))
    from dobdrive.agent.model import steady_cornering
    from dobdrive.agent.params import EQ21

    _, steady = steady_cornering(EQ21, 60 / 3.6, 2000.0, float(result.trace.curvature_1pm[0]))
    assert abs(result.lateral_deviation_m[0]) < 1e-4
    dither = result.scenario.dither_rad  # the identification dither rides on the command
    assert np.all(np.abs(result.steering_rad[:100] - steady) < 0.02 * steady + dither)


def test_cli_delay_study_json(tmp_path):
    plot = tmp_path / "delay.png"
    out = run_dobdrive("delay-study", "--corners", "nominal", "--delays", "0", "0.5", "--json", "--plot", str(plot),
                       check=True)
    rows = json.loads(out.stdout)
    assert len(rows) == 2 * len(STUDY_CONTROLLERS)
    for row in rows:
        assert {"delay_s", "controller", "speed_kmh", "mass_kg", "stable", "rms_lateral_m", "max_lateral_m",
                "reference_rms_m"} <= set(row)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = run_dobdrive("delay-study", "--delays", "0.005")
    assert bad.returncode == 2 and "actuator_delay_s" in bad.stderr and "Traceback" not in bad.stderr
    missing = run_dobdrive("delay-study", "--plot", str(tmp_path / "no" / "x.png"))
    assert missing.returncode == 2 and "plot" in missing.stderr


def test_cli_delay_study_plots_when_the_undelayed_pd_is_unstable(tmp_path):
    """On the real car the undelayed PD reference is unstable (its RMS is None): a result, drawn without the
    reference line; the plot used to crash after every run had finished, losing the table too."""
    plot = tmp_path / "delay.png"
    out = run_dobdrive("delay-study", "--scenario", "real-car", "--corners", "nominal", "--delays", "0", "0.3",
                       "--controller", "pd", "pd+pdob", "--plot", str(plot), "--no-progress")
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    assert "the undelayed PD is unstable here" in out.stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- recovery from a disturbed state (lqr+predictor): within 2x what physics forces ---------------------------

def _bound(scenario):
    from dobdrive.scenarios.api import make_road
    from dobdrive.scenarios.studies.delay import blind_bound_m

    drift = blind_bound_m(scenario.speed_mps, make_road(scenario).curvature_at(0.0), scenario.actuator_delay_s,
                          scenario.params.preview_distance_m)
    return abs(scenario.start_offset_m) + (drift if scenario.start == "rest" else 0.0)


@pytest.mark.parametrize("corner", [(50, 1600), (50, 3200), (90, 1600), (90, 3200)])
@pytest.mark.parametrize("delay", [0.1, 0.5, 1.0])
def test_predictor_recovers_from_rest_within_twice_the_blind_bound(corner, delay):
    """Zero state at the tightest point (R = 180 m): max |y| <= 2 y_blind, not told the delay or the mass."""
    case = load_scenario("paper-delay").with_overrides(speed_kmh=corner[0], mass_kg=corner[1], start="rest",
                                                       actuator_delay_s=delay)
    result = run_case(case, "lqr+predictor")
    assert result.stable, (corner, delay)
    bound = _bound(case)
    assert result.summary["max_lateral_m"] <= 2.0 * bound, (corner, delay, result.summary["max_lateral_m"], bound)
    assert float(result.trace.delay_estimate_s[-1]) == pytest.approx(delay, abs=0.011)  # it found the delay


@pytest.mark.parametrize("start, offset", [("steady-state", -1.0), ("rest", -1.0), ("rest", 1.0)])
def test_predictor_recovers_from_a_lateral_offset_step(start, offset):
    """A 1 m step the controller is not told about, at the hardest corner and 0.5 s of delay."""
    case = load_scenario("paper-delay").with_overrides(speed_kmh=90, mass_kg=3200, start=start,
                                                       start_offset_m=offset, actuator_delay_s=0.5)
    result = run_case(case, "lqr+predictor")
    assert result.stable
    assert result.summary["max_lateral_m"] <= 2.0 * _bound(case)
    assert abs(float(result.trace.lateral_deviation_m[-1])) < 0.05  # and it is back on the lane's centre


@pytest.mark.parametrize("corner", [(60, 2000), (90, 3200)])
def test_predictor_tracks_from_the_steady_state_start(corner):
    """The settled start: centimetres at most, at the nominal point and the hardest corner, 0.5 s of delay."""
    case = load_scenario("paper-delay").with_overrides(speed_kmh=corner[0], mass_kg=corner[1], actuator_delay_s=0.5)
    result = run_case(case, "lqr+predictor")
    assert result.stable
    assert result.summary["max_lateral_m"] < 0.05
    pdob = run_case(case, "pd+pdob")
    assert result.rms_lateral_m <= 2.0 * pdob.rms_lateral_m  # no worse than twice the preview DOB here


@pytest.mark.sumo
def test_predictor_recovers_from_rest_in_sumo():
    """The same rest start in SUMO (nonlinear single-track, libsumo, traffic): within 2x the blind bound."""
    case = load_scenario("paper-delay").with_overrides(speed_kmh=90, mass_kg=3200, start="rest",
                                                       actuator_delay_s=0.5, host="sumo")
    result = run_case(case, "lqr+predictor")
    assert result.stable
    assert result.summary["max_lateral_m"] <= 2.0 * _bound(case)


def test_cli_delay_study_rejects_a_bad_offset():
    done = run_dobdrive("delay-study", "--offset-m", "9", "--corners", "nominal", "--delays", "0.1")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "start_offset_m" in lines[0] and "[-5, 5]" in lines[0], done.stderr


def test_one_unstable_case_is_one_case():
    """Issue 23: "NOT stable in 1 cases"."""
    rows = delay_study((0.2,), load_scenario("paper-delay").with_overrides(start="rest"),
                       points=[("nominal", 60.0, 2000.0)], controllers=("pd", "pd+smith"))
    assert [r["stable"] for r in rows if r["controller"] == "pd+smith"] == [False]
    lines = findings(rows)
    assert "pd+smith: NOT stable in 1 case: nominal@0.2s" in lines, lines


def test_without_delay_a_smith_predictor_told_it_is_its_pd_and_the_identified_one_is_not():
    """Issue 23: pd+smith with zero delay from rest was 2.02 m / 3.12 m RMS at c / d where PD is 0.075 / 0.106 m.
    Explained, not fixed: with no delay a Smith predictor *is* its inner PD, and pd+smith told the delay
    (``delay_s = 0``) is the PD sample for sample (to the rounding of y^_fast + (y - y^_slow)). The default
    pd+smith identifies the delay with pd+pdob's dither correlation, which assumes a slow loop; closed by the
    paper's PD at 90 km/h the correlation peak moves, the estimate N^ wanders up to more than a second, and a
    Smith predictor with a wrong delay is not the PD."""
    base = load_scenario("paper-delay").with_overrides(start="rest", actuator_delay_s=0.0)
    for speed, mass in ((90.0, 1600.0), (90.0, 3200.0)):
        corner = base.with_overrides(speed_kmh=speed, mass_kg=mass)
        pd = run_case(corner, "pd")
        told = run_case(corner.with_overrides(controller_options=(("delay_s", 0.0),)), "pd+smith")
        np.testing.assert_allclose(told.lateral_deviation_m, pd.lateral_deviation_m, rtol=0, atol=1e-12)
        identified = run_case(corner, "pd+smith")
        assert np.max(identified.trace.delay_estimate_s) >= 1.0  # told nothing, it "finds" a second of delay
        assert identified.rms_lateral_m > 10 * pd.rms_lateral_m


def test_a_pd_unstable_at_every_delay_is_said_so():
    """"PD alone is stable up to no s" was the sentence when the PD diverged at the first delay of the study."""
    rows = delay_study((0.3,), load_scenario("real-car"), points=[("nominal", 60.0, 2000.0)], controllers=("pd",))
    assert rows[0]["stable"] is False
    assert "nominal: PD alone is unstable at every delay studied (from 0.3 s)." in findings(rows)
