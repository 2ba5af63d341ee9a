"""Tier 3: closed loop in SUMO (real libsumo on the generated network, no mocks)."""

import numpy as np
import pytest

from conftest import run_dobdrive
from scenarios import load_scenario, run_case
from scenarios.api import table2_rows

pytestmark = pytest.mark.sumo

CORNERS = [(50, 1600), (50, 3200), (90, 1600), (90, 3200)]


def _rms(scenario, controller, host, plant=None):
    result = run_case(scenario.with_overrides(host=host, plant=plant), controller)
    assert result.stable, result.summary
    return result


@pytest.mark.parametrize("corner", CORNERS)
def test_sumo_host_does_not_change_the_physics(corner):
    scenario = load_scenario("paper-crosswind").with_overrides(speed_kmh=corner[0], mass_kg=corner[1])
    for controller in ("pd", "pd+dob"):
        reference = _rms(scenario, controller, "none").rms_lateral_m
        linear = _rms(scenario, controller, "sumo", "linear")
        nonlinear = _rms(scenario, controller, "sumo", "nonlinear")
        assert linear.rms_lateral_m == pytest.approx(reference, rel=0.01)
        assert nonlinear.rms_lateral_m == pytest.approx(reference, rel=0.05)
        assert linear.summary["host"] == "sumo" and nonlinear.summary["lane_violations"] == 0
        # the wind came from the zone polygon: on inside [400, 700) m of arc length, off well outside
        s, wind = nonlinear.arc_length_m, nonlinear.trace.wind_force_n
        assert np.all(wind[(s > 405) & (s < 695)] == 500.0) and np.all(wind[(s < 395) | (s > 705)] == 0.0)


def test_table2_in_sumo_holds_the_papers_ratio():
    rows = table2_rows(load_scenario("paper-ellipse").with_overrides(host="sumo"))
    for row in rows:
        assert row["host"] == "sumo" and row["plant"] == "nonlinear"
        assert row["pd_dob_rms_m"] <= 0.55 * row["pd_rms_m"], row


def test_traffic_loop_follows_slower_traffic_without_incidents():
    scenario = load_scenario("traffic-loop")
    assert scenario.traffic_vehicles >= 30 and scenario.duration_s >= 300
    assert scenario.traffic_speed_min_kmh < scenario.speed_kmh
    result = run_case(scenario)
    s = result.summary
    assert result.stable and s["steps"] == scenario.steps
    assert s["collisions"] == 0 and s["teleports"] == 0 and s["lane_violations"] == 0
    assert 0.0 < s["slowed_fraction"] <= 1.0 and s["min_speed_kmh"] < 0.95 * scenario.speed_kmh
    speed = result.trace.extra["speed_mps"]
    assert np.all(np.diff(speed) <= 1.5 * 0.01 + 1e-12)  # the ACC never exceeds its acceleration


def test_divergence_ends_cleanly_and_the_next_run_works():
    bad = load_scenario("paper-ellipse").with_overrides(cases=(), params="table1", speed_kmh=90.0, host="sumo")
    first = run_case(bad, "pd")
    assert not first.stable and first.summary["unstable_at_s"] > 0 and first.summary["rms_lateral_m"] is None
    good = run_case(bad.with_overrides(params="eq21"), "pd+dob")
    assert good.stable


def test_leaving_the_road_is_an_event():
    scenario = load_scenario("paper-ellipse").with_overrides(cases=(), host="sumo", kp=-0.05, kd=0.0)
    result = run_case(scenario, "pd")
    assert not result.stable
    assert "left the road at t = " in result.summary["event"] and "(x, y)" in result.summary["event"]


@pytest.mark.parametrize("corner", [(60, 2000)] + CORNERS)
def test_pdob_with_sumo_hosting_survives_a_second_of_delay(corner):
    base = load_scenario("paper-delay").with_overrides(host="sumo", speed_kmh=corner[0], mass_kg=corner[1])
    reference = run_case(base.with_overrides(actuator_delay_s=0.0), "pd").rms_lateral_m
    slow = run_case(base.with_overrides(actuator_delay_s=1.0), "pd+pdob")
    assert slow.stable
    if corner == (60, 2000):
        fast = run_case(base.with_overrides(actuator_delay_s=0.1), "pd+pdob")
        assert fast.stable
        assert max(fast.rms_lateral_m, slow.rms_lateral_m) <= 1.5 * reference
        assert slow.rms_lateral_m <= 1.2 * fast.rms_lateral_m


def test_cli_net_build_bench_and_bad_networks(tmp_path):
    out = run_dobdrive("net", "build", "--out", str(tmp_path / "net"), check=True).stdout
    assert "ego lane centre line vs the analytic ellipse: max" in out and " mm" in out
    # a network built for other zones is stale for this scenario: exit 2, one line
    bad = run_dobdrive("run", "--scenario", "paper-ellipse", "--host", "sumo", "--net-dir", str(tmp_path / "net"))
    assert bad.returncode == 2 and "stale" in bad.stderr and "Traceback" not in bad.stderr
    missing = run_dobdrive("run", "--host", "sumo", "--net-dir", str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "missing" in missing.stderr
    import json

    bench = json.loads(run_dobdrive("bench", "--host", "sumo", "--steps", "1000", "--repeat", "1", "--json",
                                    check=True).stdout)
    assert bench["steps_per_s"] > 0 and bench["bare_sumo_steps_per_s"] > 0 and bench["background_vehicles"] == 20


def test_a_lane_dropout_at_a_junction_is_not_leaving_the_road():
    """Found by the 9 x 9 SUMO sweep: at 55 km/h, 2400 kg SUMO reports no lane for one step as the ego
    passes from the junction's internal lane to edge e1; that was once ended as "left the road"."""
    scenario = load_scenario("paper-ellipse").with_overrides(cases=(), host="sumo", speed_kmh=55.0, mass_kg=2400.0)
    result = run_case(scenario, "pd")
    assert result.stable and result.summary["event"] is None, result.summary["event"]
    assert result.summary["lane_violations"] == 0 and result.summary["lane_dropouts"] >= 0
    without = run_case(scenario.with_overrides(host="none"), "pd")
    assert result.rms_lateral_m == pytest.approx(without.rms_lateral_m, rel=0.05)
