"""Tier 3: the closed loop in SUMO (real libsumo on the generated network, no mocks)."""

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from conftest import interrupt_mid_run, run_dobdrive

from dobdrive.scenarios import load_scenario, run_case
from dobdrive.scenarios.studies.table2 import table_rows

pytestmark = pytest.mark.sumo

CORNERS = [(50, 1600), (50, 3200), (90, 1600), (90, 3200)]
REPO = Path(__file__).resolve().parents[2]
MY_PD = f"{REPO / 'scenarios' / 'examples' / 'my_pd.py'}:MyPD"


def _run(scenario, controller, host, plant=None):
    result = run_case(scenario.with_overrides(host=host, plant=plant), controller)
    assert result.stable, result.summary
    return result


@pytest.mark.parametrize("corner", CORNERS)
def test_sumo_host_does_not_change_the_physics(corner):
    """Linear plant in SUMO = the run without SUMO to 1e-9 relative; the nonlinear car within 0.5%."""
    scenario = load_scenario("paper-crosswind").with_overrides(speed_kmh=corner[0], mass_kg=corner[1])
    for controller in ("pd", "pd+dob"):
        reference = _run(scenario, controller, "none").rms_lateral_m
        linear = _run(scenario, controller, "sumo", "linear")
        nonlinear = _run(scenario, controller, "sumo", "nonlinear")
        assert linear.rms_lateral_m == pytest.approx(reference, rel=1e-9)
        assert nonlinear.rms_lateral_m == pytest.approx(reference, rel=0.005)
        assert linear.summary["host"] == "sumo" and nonlinear.summary["lane_violations"] == 0
        # the wind came from the zone polygon: on inside [400, 700) m of arc length, off well outside
        s, wind = nonlinear.arc_length_m, nonlinear.trace.wind_force_n
        assert np.all(wind[(s > 405) & (s < 695)] == 500.0) and np.all(wind[(s < 395) | (s > 705)] == 0.0)


def test_your_own_controller_in_sumo_equals_the_builtin():
    scenario = load_scenario("paper-crosswind").with_overrides(host="sumo")
    mine = run_case(scenario, MY_PD)
    builtin = run_case(scenario, "pd")
    np.testing.assert_allclose(mine.lateral_deviation_m, builtin.lateral_deviation_m, rtol=1e-9, atol=1e-12)
    assert mine.summary["controller"] == "MyPD"


def test_table2_in_sumo_holds_the_papers_ratio():
    rows = table_rows(load_scenario("paper-ellipse").with_overrides(host="sumo"))
    for row in rows:
        assert row["host"] == "sumo" and row["plant"] == "nonlinear"
        assert row["ratio"] <= 0.55, row


def test_traffic_loop_follows_slower_traffic_without_incidents():
    scenario = load_scenario("traffic-loop")
    assert scenario.traffic_vehicles >= 30 and scenario.duration_s >= 300
    assert scenario.traffic_speed_min_kmh < scenario.speed_kmh
    result = run_case(scenario)
    s = result.summary
    assert result.stable and s["steps"] == scenario.steps and s["longitudinal"] == "sumo"
    assert s["collisions"] == 0 and s["teleports"] == 0 and s["lane_violations"] == 0
    assert 0.0 < s["slowed_fraction"] <= 1.0 and s["min_speed_kmh"] < 0.95 * scenario.speed_kmh
    speed = result.trace.speed_mps
    assert np.all(np.diff(speed) <= 2.6 * 0.01 + 1e-9)  # never faster than the ego vType's acceleration
    idm = run_case(scenario.with_overrides(longitudinal="idm", duration_s=60.0))
    assert idm.summary["longitudinal"] == "idm" and idm.stable
    assert np.all(np.diff(idm.trace.speed_mps) <= 1.5 * 0.01 + 1e-12)  # the IDM's acceleration a = 1.5 m/s^2


def test_divergence_ends_cleanly_and_the_next_run_works():
    bad = load_scenario("paper-ellipse").with_overrides(cases=(), params="table1", speed_kmh=90.0, host="sumo")
    first = run_case(bad, "pd")
    assert not first.stable and first.summary["unstable_at_s"] > 0 and first.summary["rms_lateral_m"] is None
    good = run_case(bad.with_overrides(params="eq21"), "pd+dob")
    assert good.stable


def test_leaving_the_road_is_an_event():
    scenario = load_scenario("paper-ellipse").with_overrides(cases=(), host="sumo", kp=-0.05, kd=0.0)
    result = run_case(scenario, "pd")
    assert result.stable is False and result.summary["status"] == "left the road"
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


def test_a_lead_in_that_diverges_says_so():
    """The SUMO steady start drives 20 s in the world before t = 0: a PD that cannot hold 0.5 s of delay
    diverges there, and the row says so instead of 'unstable at t = 0'."""
    result = run_case(load_scenario("paper-delay").with_overrides(host="sumo", actuator_delay_s=0.5), "pd")
    s = result.summary
    assert s["status"] in ("unstable", "left the road") and s["stable"] is False and s["unstable_at_s"] < 0
    assert "in the lead-in at t = -" in s["event"]
    rows = json.loads(run_dobdrive("delay-study", "--host", "sumo", "--corners", "nominal", "--delays", "0.5",
                                   "--controller", "pd", "--json", "--no-progress", check=True).stdout)
    assert "in the lead-in at t = -" in rows[0]["event"]
    text = run_dobdrive("delay-study", "--host", "sumo", "--corners", "nominal", "--delays", "0.5",
                        "--controller", "pd", "--no-progress", check=True).stdout
    assert "lead-in " in text and "in the lead-in at t = -" in text and "t=0.0s" not in text


def test_cli_net_build_agrees_with_run_and_names_the_rebuild(tmp_path):
    out = run_dobdrive("net", "build", "--out", str(tmp_path / "net"), check=True).stdout
    assert "ego lane centre line vs the designed road: max" in out and " mm" in out
    ok = json.loads(run_dobdrive("run", "--host", "sumo", "--net-dir", str(tmp_path / "net"), "--duration-s", "2",
                                 "--json", check=True).stdout)  # the defaults agree
    assert ok["status"] == "ok" and ok["net_folder"] == str(tmp_path / "net")
    bad = run_dobdrive("run", "--scenario", "paper-crosswind", "--host", "sumo", "--net-dir", str(tmp_path / "net"))
    assert bad.returncode == 2 and "stale" in bad.stderr and "Traceback" not in bad.stderr
    assert f"rebuild it with: dobdrive net build --scenario paper-crosswind --out {tmp_path / 'net'}" in bad.stderr
    vehicles = run_dobdrive("run", "--host", "sumo", "--vehicles", "3", "--net-dir", str(tmp_path / "net"))
    assert f"dobdrive net build --scenario paper-ellipse --vehicles 3 --out {tmp_path / 'net'}" in vehicles.stderr
    missing = run_dobdrive("run", "--host", "sumo", "--net-dir", str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "missing" in missing.stderr


def test_the_network_cache_heals_itself(tmp_path):
    env = {**os.environ, "DOBDRIVE_CACHE": str(tmp_path / "cache")}
    first = run_dobdrive("run", "--host", "sumo", "--duration-s", "2", "--json", env=env, check=True)
    assert "building the SUMO network" in first.stderr
    net = next((tmp_path / "cache").glob("net-*/ellipse.net.xml"))
    reference = json.loads(first.stdout)["rms_lateral_m"]
    os.truncate(net, 100_000)
    second = run_dobdrive("run", "--host", "sumo", "--duration-s", "2", "--json", env=env)
    assert second.returncode == 0, second.stderr
    notes = [line for line in second.stderr.splitlines() if "note:" in line]
    assert len(notes) == 1 and "damaged" in notes[0] and "rebuilding" in notes[0]
    assert json.loads(second.stdout)["rms_lateral_m"] == reference
    net.unlink()
    third = run_dobdrive("run", "--host", "sumo", "--duration-s", "2", "--json", "--no-progress", env=env)
    assert third.returncode == 0 and "missing" in third.stderr and "rebuilding" in third.stderr


@pytest.mark.parametrize("where", ["file", "unwritable", "proc"])
def test_an_unusable_cache_names_dobdrive_cache(tmp_path, where):
    if where == "file":
        target = tmp_path / "cache-file"
        target.write_text("x")
    elif where == "unwritable":
        target = tmp_path / "locked"
        target.mkdir()
        target.chmod(0o500)
        if os.access(target, os.W_OK):  # root ignores the mode: use a path under a read-only file system
            target = Path("/proc/1/dobdrive-cache")
    else:
        target = Path("/proc/dobdrive-cache")
    out = run_dobdrive("run", "--host", "sumo", "--duration-s", "1", env={**os.environ, "DOBDRIVE_CACHE": str(target)})
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dobdrive: error: DOBDRIVE_CACHE:") and "Traceback" not in out.stderr


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_sumo_run_is_interrupted_not_unstable(tmp_path, sig, status):
    record = tmp_path / "keep.rrd"
    record.write_bytes(b"precious")
    # an hour of simulated time (tens of seconds on a fast machine): the signal lands in the loop, at 5 s simulated
    returncode, out, err, sim_s = interrupt_mid_run(("run", "--scenario", "traffic-loop", "--json",
                                                     "--duration-s", "3600"), sig, after=5.0, cwd=tmp_path)
    assert sim_s is not None, f"the run ended before its progress showed 5 s: {err}"
    assert returncode == status, err
    summary = json.loads(out)
    assert summary["status"] == "interrupted" and summary["stable"] is None and summary["unstable_at_s"] is None
    assert summary["event"].startswith("interrupted at t = ") and "Traceback" not in err
    assert sim_s <= float(summary["event"].removeprefix("interrupted at t = ").split()[0]) < 3600
    assert "dobdrive: interrupted" in err and "recording" not in err  # there was no recording
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.rrd"] and record.read_bytes() == b"precious"


def test_a_lane_dropout_at_a_junction_is_not_leaving_the_road():
    """Found by the 9 x 9 SUMO sweep: at 55 km/h, 2400 kg SUMO reports no lane for one step as the ego
    passes from the junction's internal lane to edge e1; that was once ended as "left the road"."""
    scenario = load_scenario("paper-ellipse").with_overrides(cases=(), host="sumo", speed_kmh=55.0, mass_kg=2400.0)
    result = run_case(scenario, "pd")
    assert result.stable and result.summary["event"] is None, result.summary["event"]
    assert result.summary["lane_violations"] == 0 and result.summary["lane_dropouts"] >= 0
    without = run_case(scenario.with_overrides(host="none"), "pd")
    assert result.rms_lateral_m == pytest.approx(without.rms_lateral_m, rel=0.005)


@pytest.mark.sumo
@pytest.mark.parametrize("name, duration_s, bound_m", [("double-lane-change", None, 0.5), ("clothoid-highway", 60.0, 0.1)])
def test_the_built_in_open_roads_run_stable_in_sumo_with_pd_and_pd_dob(name, duration_s, bound_m):
    """Issue 13: the double lane change (sublane model, traffic) and the clothoid highway (three lanes, traffic)."""
    scenario = load_scenario(name).with_overrides(duration_s=duration_s)
    assert scenario.host == "sumo" and scenario.traffic_vehicles > 0
    for controller in ("pd", "pd+dob"):
        result = run_case(scenario, controller)
        summary = result.summary
        assert summary["status"] == "ok" and summary["stable"], summary["event"]
        assert summary["rms_lateral_m"] < bound_m
        assert summary["collisions"] == 0 and summary["vehicles_seen"] > 0


@pytest.mark.parametrize("host", ["none", "sumo"])
@pytest.mark.parametrize("start", ["rest", "steady-state"])
def test_every_builtin_controller_runs_from_every_start_on_every_host(host, start):
    """Issue 23: the built-in ``lqr`` crashed on a steady-state start (its predictor had no last measurement).
    Every built-in, every start, every host: a result (ok, unstable or off the road), never a controller error."""
    from dobdrive.agent.controllers.registry import controller_names

    scenario = load_scenario("paper-ellipse").with_overrides(cases=(), duration_s=1.0, host=host, start=start)
    for name in controller_names():
        summary = run_case(scenario, name).summary
        assert summary["status"] in ("ok", "unstable", "left the road"), (name, summary["event"])
        assert summary["error"] is None and "error_traceback" not in summary, name
        if summary["status"] == "ok":
            assert summary["steps"] == 100 and summary["rms_lateral_m"] is not None, name


def test_a_read_only_cache_with_a_valid_network_is_used(tmp_path):
    """Issue 23: a cache that holds a valid network was refused because it could not be written."""
    from conftest import read_only_folder

    cache = tmp_path / "cache"
    env = {**os.environ, "DOBDRIVE_CACHE": str(cache)}
    args = ("run", "--host", "sumo", "--duration-s", "1", "--json", "--no-progress")
    first = json.loads(run_dobdrive(*args, env=env, check=True).stdout)
    with read_only_folder(cache):
        with pytest.raises(OSError):
            (cache / "probe").write_text("x")  # it really is read-only
        again = run_dobdrive(*args, env=env)
        assert again.returncode == 0, again.stderr
        assert json.loads(again.stdout)["rms_lateral_m"] == first["rms_lateral_m"]
        other = run_dobdrive("run", "--host", "sumo", "--duration-s", "1", "--vehicles", "3", env=env)
        assert other.returncode == 2 and "DOBDRIVE_CACHE: cannot write" in other.stderr  # a build still needs it


def test_a_run_closed_between_its_move_and_its_step_leaves_libsumo_usable():
    """Found with issue 23: Ctrl-C between ``moveToXY`` and the step left libsumo's table of pending moves
    holding the old ego, and the next simulation in the process could not insert its own ("the ego could
    not be inserted ... within 500 steps"), so table2 reported an interrupt as a route error."""
    from dobdrive.scenarios.api import build_case

    scenario = load_scenario("paper-ellipse").with_overrides(cases=(), host="sumo", duration_s=1.0)
    case = build_case(scenario, "pd").case
    track, origin = case.host.placement()
    case.plant.start_at((0.0, 0.0, 0.0, 0.0), 0.0, track, origin)
    case.host.open(case.plant)
    for k in range(10):
        case.host.measure(case.plant, k * 0.01)
        case.host.move(case.plant)
        case.host.step()
    case.host.move(case.plant)  # the move of a step that never came
    case.host.close()
    result = run_case(scenario, "pd")
    assert result.summary["status"] == "ok" and result.summary["steps"] == 100


@pytest.mark.parametrize("command, done, total, sig, status", [
    (("table2", "--host", "sumo"), 3, "8", signal.SIGINT, 130),
    (("delay-study", "--host", "sumo", "--corners", "nominal", "--delays", "0", "0.1", "0.2"), 2, "15",
     signal.SIGTERM, 143),
])
def test_an_interrupted_study_in_sumo_stops_and_prints_what_finished(command, done, total, sig, status):
    """Issue 23: Ctrl-C or SIGTERM during table2 or delay-study with SUMO was reported as a route error (libsumo
    kept the interrupted run's pending move), or ignored (the interrupted run became a cell, exit 0)."""
    code, out, err, shown = interrupt_mid_run(command, sig, after=done, total=total)  # the bar at "| done/total"
    assert shown is not None and code == status, err
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.startswith("dobdrive:")]
    assert len(lines) == 1 and lines[0].startswith("dobdrive: interrupted: ") and "runs finished" in lines[0], err
    assert "Traceback" not in err and "route" not in err
    finished = int(lines[0].split("interrupted: ")[1].split(" of ")[0])
    assert finished >= done  # at least what the bar had shown
    if command[0] == "table2":
        assert out.startswith("RMS lateral deviation [m] on paper-ellipse, host sumo") and "\na " in out
    else:
        assert out.startswith("nominal: 60 km/h") and "pd+cdob" in out  # the first two runs, at 0 s


def test_in_traffic_the_summary_does_not_depend_on_what_the_trace_keeps():
    """Issue 23: the SUMO summary (RMS, max, slowed fraction, slowest speed) is online: the same bits with a
    trace of 50 samples as with the whole run in memory."""
    scenario = load_scenario("traffic-loop").with_overrides(duration_s=30.0)
    whole = run_case(scenario, "pd+dob", trace_tail=None)
    short = run_case(scenario, "pd+dob", trace_tail=50)
    assert whole.trace.kept == 3000 and short.trace.kept == 50 and short.trace.first == 2950
    speed = whole.trace.speed_mps
    assert whole.summary["slowed_fraction"] == np.count_nonzero(speed < 0.98 * scenario.speed_mps) / speed.size
    assert whole.summary["min_speed_kmh"] == np.min(speed) * 3.6
    for key in ("rms_lateral_m", "max_lateral_m", "slowed_fraction", "min_speed_kmh", "steps", "collisions"):
        assert short.summary[key] == whole.summary[key], key
    np.testing.assert_array_equal(short.trace.pose_x, whole.trace.pose_x[-50:])
