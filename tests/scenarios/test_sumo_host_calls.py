"""Issue 27: what the SUMO host asks libsumo per step, cut to what the run uses, changes no run (real libsumo)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dobdrive.agent import sumo_adapter
from dobdrive.agent.engine import run
from dobdrive.agent.sumo_adapter import SumoAdapter
from dobdrive.scenarios.api import build_case
from dobdrive.scenarios.config import load_scenario

pytestmark = pytest.mark.sumo


def _run(scenario, controller="pd+dob", traffic=None):
    """A run on the SUMO host and the (lane, leader) SUMO reported at every sample; ``traffic`` overrides the
    host's."""
    case = build_case(scenario, controller).case
    if traffic is not None:
        case.host.traffic = traffic
    lanes = []
    read = case.host.adapter.ego

    def ego():
        pose = read()
        lanes.append((pose[3], pose[4]))
        return pose

    case.host.adapter.ego = ego
    trace, outcome, _ = run(case)
    return trace, outcome, case.host, lanes


def _same_run(a, b):
    trace_a, outcome_a, host_a, lanes_a = a
    trace_b, outcome_b, host_b, lanes_b = b
    assert outcome_a.status == outcome_b.status
    assert lanes_a == lanes_b
    for name in ("lateral_deviation_m", "heading_error_rad", "arc_length_m", "speed_mps", "steering_rad"):
        assert np.array_equal(getattr(trace_a, name), getattr(trace_b, name)), name
    assert host_a.summary() == host_b.summary()


@pytest.mark.parametrize("name, overrides", [
    ("paper-ellipse", {"speed_kmh": 90.0, "mass_kg": 3200.0, "duration_s": 30.0}),
    ("double-lane-change", {}),  # across both lanes, the sublane model on, traffic
    ("clothoid-highway", {"duration_s": 20.0}),  # three lanes, traffic
    ("traffic-loop", {"duration_s": 20.0}),
])
def test_the_match_radius_changes_no_lane_and_no_sample(monkeypatch, name, overrides):
    """moveToXY within MATCH_RADIUS_M maps the ego onto the very lanes SUMO's default 100 m radius does."""
    scenario = load_scenario(name).with_overrides(host="sumo", cases=(), **overrides)
    narrow = _run(scenario)
    monkeypatch.setattr(sumo_adapter, "MATCH_RADIUS_M", 100.0)
    wide = _run(scenario)
    assert len({lane for lane, _ in narrow[3]}) > 1  # the run crossed edges and junctions
    _same_run(narrow, wide)


def test_a_world_without_traffic_asks_less_and_runs_the_same():
    """No leader subscription, no incident queries, no setPreviousSpeed where the ego is alone: the same run."""
    scenario = load_scenario("paper-ellipse").with_overrides(host="sumo", cases=(), speed_kmh=90.0, duration_s=30.0)
    alone = _run(scenario)
    assert alone[2].traffic is False and alone[2].adapter.leader_subscribed is False
    full = _run(scenario, traffic=True)
    assert full[2].adapter.leader_subscribed is True
    _same_run(alone, full)


def test_a_vehicle_in_a_world_declared_empty_is_followed_all_the_same():
    """A host told there is no traffic subscribes the leader (and counts incidents) once another vehicle is in."""
    scenario = load_scenario("traffic-loop").with_overrides(host="sumo", duration_s=30.0)
    declared_empty = _run(scenario, traffic=False)
    assert declared_empty[2].adapter.leader_subscribed is True
    _same_run(declared_empty, _run(scenario))
    assert any(leader[0] for _, leader in declared_empty[3])  # it had a leader to follow


def test_the_ego_gone_is_a_clear_error():
    from dobdrive.sumo_net.builder import NetworkConfig, cached_network

    network = cached_network(NetworkConfig())
    with SumoAdapter(network.config) as adapter:
        adapter.add_ego([f"e{k}" for k in range(32)], 0, 5.0, 16.0, leader=False)
        adapter.ego()
        adapter._sumo.vehicle.remove(SumoAdapter.EGO)  # gone (as a vehicle SUMO removes at its route's end)
        adapter.step()
        with pytest.raises(sumo_adapter.SumoError, match="no longer in the simulation"):
            adapter.ego()


def test_the_libsumo_floor_script_drives_table2s_lane_without_dobdrive_code(tmp_path):
    """The bench's floor: table2's loads (here shortened), one moveToXY and one step each, no dobdrive module."""
    from dobdrive.scenarios.cli.bench_libsumo_floor import libsumo_floor_command, table2_floor_loads

    loads = table2_floor_loads()
    assert len(loads) == 8 and sum(load["steps"] for load in loads) == 48_000
    assert {load["match_radius_m"] for load in loads} == {None}
    assert {load["match_radius_m"] for load in table2_floor_loads(own_radius=True)} == {sumo_adapter.MATCH_RADIUS_M}
    short = [dict(load, steps=300) for load in loads[:1] + loads[-1:]]  # 50 km/h and 90 km/h
    _, script, loads_file = libsumo_floor_command(short, str(tmp_path))
    probe = ("import runpy, sys\n"
             f"sys.argv = [{script!r}, {loads_file!r}]\n"
             f"runpy.run_path({script!r}, run_name='__main__')\n"
             "print(sorted(m for m in sys.modules if m.split('.')[0] == 'dobdrive'))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=tmp_path, check=False)
    assert done.returncode == 0, done.stderr
    report, imported = done.stdout.strip().splitlines()[-2:]
    assert imported == "[]"
    report = json.loads(report)
    assert report["steps"] == 600 and len(report["lanes"]) == 2
    assert all(lane.endswith("_0") for lane in report["lanes"])  # on the ego's lane at the end of each load


def test_bench_setup_reports_table2_against_none_plus_the_floor_measured_in_the_same_run():
    from conftest import run_dobdrive

    from dobdrive.scenarios.cli.bench import BOUNDS

    done = run_dobdrive("bench", "--quick", "--repeat", "1", "--only", "setup", "--json", "--no-progress", check=True)
    report = json.loads(done.stdout)
    assert report["errors"] == {}
    setup = report["parts"]["setup"]
    walls = setup["walls_s"]
    assert set(walls) == {"none", "sumo", "floor", "own_floor"} and all(len(v) == 1 for v in walls.values())
    assert setup["floor_loads"] == 8 and setup["floor_steps"] == 48_000
    (none,), (sumo,), (floor,), (own,) = walls["none"], walls["sumo"], walls["floor"], walls["own_floor"]
    assert setup["table2_floor_ratio"] == pytest.approx(sumo / (none + floor))
    assert setup["table2_own_floor_ratio"] == pytest.approx(sumo / (none + own))
    checks = {c["figure"]: c for c in report["checks"]}
    assert set(checks) == {"setup.table2_ratio", "setup.table2_floor_ratio"}
    check = checks["setup.table2_floor_ratio"]
    assert check["bound"] == BOUNDS["setup.table2_floor_ratio"][0] == 1.25
    assert check["ok"] == (check["value"] <= 1.25)
