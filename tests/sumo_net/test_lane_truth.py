"""Issue 22: the road is the lane. On networks nobody here wrote (OpenDRIVE files and netconvert networks written
by the test: a 500 m straight into an R = 100 m arc, a lane that continues with another index, a lane drop, a
kink, a coarse shape, a U-turn, a highway exit), the reported lateral offset equals the distance of the car's
centre of gravity from SUMO's lane polyline, computed here with sumolib and shapely from lane ids the test names
(not with dobdrive's geometry), on both hosts.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import shapely
import sumolib
from conftest import run_dobdrive as dobdrive

from dobdrive.scenarios import load_scenario, run_case
from dobdrive.sumo_net.builder import find_netconvert

pytestmark = pytest.mark.sumo

LANE_WIDTH_M = 3.2  # netconvert's default lane width (the OpenDRIVE roads: 3.5 m)
# |e| against shapely's distance to the polyline: dobdrive's road stays within its lane tolerance (1 cm) of the
# polyline, and the lateral offset is measured along the chord's normal (second order in the bend angles, which
# the tolerance keeps below 27 tol / (8 L)); 2 cm is the bound, the tests meet the tolerance + 1 mm.
SECOND_ORDER_M = 1e-3

CURVE_XODR = """<?xml version="1.0" standalone="yes"?>
<OpenDRIVE>
  <header revMajor="1" revMinor="4" name="curve_r100" version="1"/>
  <road name="r" length="757.079633" id="0" junction="-1">
    <link/>
    <planView>
      <geometry s="0" x="0" y="0" hdg="0" length="500"><line/></geometry>
      <geometry s="500" x="500" y="0" hdg="0" length="157.079633"><arc curvature="0.01"/></geometry>
      <geometry s="657.079633" x="600" y="100" hdg="1.5707963268" length="100"><line/></geometry>
    </planView>
    <lanes>
      <laneSection s="0">
        <left><lane id="1" type="driving" level="false"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></left>
        <center><lane id="0" type="none" level="false"/></center>
        <right><lane id="-1" type="driving" level="false"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></right>
      </laneSection>
    </lanes>
  </road>
</OpenDRIVE>
"""

# one lane that widens to two at s = 250 m: lane 0 of the first edge continues as lane 1 of the second
WIDEN_XODR = """<?xml version="1.0" standalone="yes"?>
<OpenDRIVE>
  <header revMajor="1" revMinor="4" name="widen" version="1"/>
  <road name="r" length="600" id="7" junction="-1">
    <link/>
    <planView><geometry s="0" x="0" y="0" hdg="0" length="600"><line/></geometry></planView>
    <lanes>
      <laneSection s="0">
        <center><lane id="0" type="none" level="false"/></center>
        <right><lane id="-1" type="driving" level="false"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></right>
      </laneSection>
      <laneSection s="250">
        <center><lane id="0" type="none" level="false"/></center>
        <right>
          <lane id="-1" type="driving" level="false"><link><predecessor id="-1"/></link><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane>
          <lane id="-2" type="driving" level="false"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane>
        </right>
      </laneSection>
    </lanes>
  </road>
</OpenDRIVE>
"""


def _netconvert(folder, name, nodes, edges, connections=""):
    (folder / f"{name}.nod.xml").write_text("<nodes>" + "".join(f'<node id="{i}" x="{x}" y="{y}"/>' for i, x, y in nodes)
                                            + "</nodes>")
    (folder / f"{name}.edg.xml").write_text("<edges>" + "".join(edges) + "</edges>")
    extra = []
    if connections:
        (folder / f"{name}.con.xml").write_text(f"<connections>{connections}</connections>")
        extra = ["--connection-files", str(folder / f"{name}.con.xml")]
    net = folder / f"{name}.net.xml"
    subprocess.run([find_netconvert(), "--node-files", str(folder / f"{name}.nod.xml"), "--edge-files",
                    str(folder / f"{name}.edg.xml"), *extra, "-o", str(net), "--offset.disable-normalization", "true",
                    "--precision", "4", "--no-warnings"], check=True, capture_output=True)
    return net


def _import(folder, name, text):
    xodr = folder / f"{name}.xodr"
    xodr.write_text(text)
    done = dobdrive("net", "import", str(xodr), "--out", str(folder / name), "--json", check=True)
    return json.loads(done.stdout)["net_file"]


@pytest.fixture(scope="module")
def roads(tmp_path_factory):
    """name -> (net file, route, start lane, the SUMO lane ids the ego drives, closed)."""
    folder = tmp_path_factory.mktemp("lane-truth")
    edge = '<edge id="{}" from="{}" to="{}" numLanes="{}" speed="30"{}/>'
    out = {}
    out["curve_r100"] = (_import(folder, "curve", CURVE_XODR), "-0", 0, ["-0_0"], False)
    out["widen"] = (_import(folder, "widen", WIDEN_XODR), "-7#0,-7#1", 0, ["-7#0_0", ":7#1_0_0", "-7#1_1"], False)
    drop = _netconvert(folder, "drop", [("A", 0, 0), ("B", 200, 0), ("C", 400, 0)],
                       [edge.format("AB", "A", "B", 2, ""), edge.format("BC", "B", "C", 1, "")])
    out["drop"] = (drop, "AB,BC", 1, ["AB_1", ":B_0_0", "BC_0"], False)
    shift = _netconvert(folder, "shift", [("A", 0, 0), ("B", 200, 0), ("C", 400, 0)],
                        [edge.format("AB", "A", "B", 2, ""), edge.format("BC", "B", "C", 1, "")],
                        '<connection from="AB" to="BC" fromLane="0" toLane="0"/>')
    out["drop, right lane shifted"] = (shift, "AB,BC", 0, ["AB_0", ":B_0_0", "BC_0"], False)
    kink = _netconvert(folder, "kink", [("A", 0, 0), ("B", 300, 0), ("C", 500, 60)],
                       [edge.format("AB", "A", "B", 1, ""), edge.format("BC", "B", "C", 1, "")])
    out["kink"] = (kink, "AB,BC", 0, ["AB_0", ":B_0_0", "BC_0"], False)
    coarse = _netconvert(folder, "coarse", [("A", 0, 0), ("B", 400, 100)],
                         [edge.format("E", "A", "B", 1, ' shape="0,0 150,0 250,50 400,100"')])
    out["coarse shape"] = (coarse, "E", 0, ["E_0"], False)
    uturn = _netconvert(folder, "uturn", [("A", 0, 0), ("B", 300, 0)],
                        [edge.format("E0", "A", "B", 1, ""), edge.format("-E0", "B", "A", 1, "")])
    out["U-turn"] = (uturn, "E0,-E0", 0, ["E0_0", ":B_0_0", "-E0_0", ":A_0_0"], True)
    ramp = " ".join(f"{300 + 200 * np.sin(a):.2f},{-200 + 200 * np.cos(a):.2f}" for a in np.linspace(0, 0.9, 10))
    exit_net = _netconvert(folder, "exit", [("A", 0, 0), ("B", 300, 0), ("C", 700, 0), ("D", 300 + 200 * np.sin(0.9),
                                                                                         -200 + 200 * np.cos(0.9))],
                           [edge.format("AB", "A", "B", 2, ""), edge.format("BC", "B", "C", 2, ""),
                            edge.format("BD", "B", "D", 1, f' shape="{ramp}"')])
    out["highway exit"] = (exit_net, "AB,BD", 0, ["AB_0", ":B_0_0", "BD_0"], False)
    return out


def _distance_to_lanes(net_file, lane_ids, closed, x, y) -> np.ndarray:
    """Distance of each point from the ego's SUMO lanes (shapely), the lanes tracked in route order."""
    net = sumolib.net.readNet(str(net_file), withInternal=True)
    lines = [shapely.LineString(net.getLane(lane).getShape()) for lane in lane_ids]
    points = shapely.points(x, y)
    table = np.vstack([shapely.distance(line, points) for line in lines])  # (lanes, samples)
    n = len(lines)
    index, out = 0, np.empty(len(x))
    for k in range(len(x)):
        for _ in range(n):  # move on to the next lane once it is the nearer one
            following = (index + 1) % n if closed else index + 1
            if following >= n or table[following, k] >= table[index, k]:
                break
            index = following
        near = [(index + j) % n for j in (-1, 0, 1) if closed or 0 <= index + j < n]
        out[k] = table[near, k].min()
    return out


def _scenario(net_file, route, lane, host, plant, **more):
    fields = {"path_kind": "sumo", "net_file": str(net_file), "route": tuple(route.split(",")), "route_lane": lane,
              "crosswind": (), "cases": (), "host": host, "plant": plant, "speed_kmh": 60.0, "duration_s": 40.0,
              **more}
    return load_scenario("paper-ellipse").with_overrides(**fields)


CASES = ["curve_r100", "widen", "drop", "drop, right lane shifted", "kink", "coarse shape", "U-turn", "highway exit"]


@pytest.mark.parametrize("name", CASES)
def test_the_reported_offset_is_the_distance_from_the_sumo_lane_on_both_hosts(roads, name):
    net_file, route, lane, lane_ids, closed = roads[name]
    results = {}
    for host in ("none", "sumo"):
        result = run_case(_scenario(net_file, route, lane, host, "nonlinear"), "pd+dob")
        x, y, _ = result.trace.world_pose(result.road)
        distance = _distance_to_lanes(net_file, lane_ids, closed, x, y)
        reported = np.abs(result.trace.lateral_offset_m)
        bound = result.road.track().deviation_from_polyline_m() + SECOND_ORDER_M
        assert bound <= 0.02  # the 2 cm
        worst = np.max(np.abs(distance - reported))
        assert worst <= bound, (name, host, worst, bound)
        results[host] = result
        if host == "sumo" and np.max(reported) < 0.5 * LANE_WIDTH_M - 1.0:  # clearly inside: front bumper too
            assert result.summary["lane_violations"] == 0, result.summary
    none, sumo = results["none"], results["sumo"]
    # hosts agree: the same verdict, the same note at the same arc length, the same deviations
    assert none.summary["status"] == sumo.summary["status"], (none.summary["event"], sumo.summary["event"])
    assert none.summary["event"] == sumo.summary["event"] and none.summary["note"] == sumo.summary["note"]
    assert none.summary["steps"] == sumo.summary["steps"]
    n = none.summary["steps"]
    np.testing.assert_allclose(sumo.trace.lateral_deviation_m[:n], none.trace.lateral_deviation_m[:n], rtol=0,
                               atol=1e-9 + 1e-6 * np.max(np.abs(none.trace.lateral_deviation_m)))



def test_the_linear_plant_in_sumo_drives_the_road_without_sumo_and_the_default_plants_agree(roads):
    """The linear plant placed in SUMO equals the run without SUMO (1e-9 m) on roads without kinks (at a kink its
    path frame, linear in the offset, and the projection differ at first order in offset x turn); with each host's
    default plant (linear without SUMO, nonlinear in SUMO) the verdicts agree, the U-turn included."""
    for name in ("curve_r100", "kink", "highway exit", "U-turn"):
        net_file, route, lane, _, _ = roads[name]
        none = run_case(_scenario(net_file, route, lane, "none", "linear"), "pd+dob")
        sumo = run_case(_scenario(net_file, route, lane, "sumo", "linear"), "pd+dob")
        assert none.summary["status"] == sumo.summary["status"] and none.summary["event"] == sumo.summary["event"]
        n = none.summary["steps"]
        if not none.road.track().kinks:
            np.testing.assert_allclose(sumo.trace.lateral_offset_m[:n], none.trace.lateral_offset_m[:n], rtol=0,
                                       atol=1e-9)
        auto_none = run_case(_scenario(net_file, route, lane, "none", "auto"), "pd+dob")
        auto_sumo = run_case(_scenario(net_file, route, lane, "sumo", "auto"), "pd+dob")
        assert auto_none.summary["status"] == auto_sumo.summary["status"], (name, auto_none.summary["event"],
                                                                            auto_sumo.summary["event"])
    assert auto_sumo.summary["status"] == "left the road"  # the U-turn (R = 1.6 m) at 60 km/h


def test_a_linear_plant_turns_at_a_kink_as_the_lane_does(roads):
    """Without SUMO the linear plant on the coarse shape (kinks of 26.6 and -18.4 deg) ends up heading along the
    last segment: its world heading (road tangent + heading error) equals that segment's direction (shapely-free:
    the lane's last two vertices from sumolib)."""
    net_file, route, lane, lane_ids, _ = roads["coarse shape"]
    result = run_case(_scenario(net_file, route, lane, "none", "linear"), "pd")
    shape = np.asarray(sumolib.net.readNet(str(net_file)).getLane(lane_ids[0]).getShape())
    last = np.arctan2(*(shape[-1] - shape[-2])[::-1])
    _, _, heading = result.trace.world_pose(result.road)
    assert heading[-1] == pytest.approx(last, abs=0.01)
    assert result.summary["stable"] and np.max(np.abs(result.trace.lateral_offset_m)) > 0.3  # the kinks are felt


def test_routes_as_sumo_has_them(roads, tmp_path):
    """ids that start with '-', a lane index that changes along SUMO's connections, a start lane that does not
    lead on, a lane the ego's vehicle class may not use: on both hosts."""
    net_file, route, _, _, _ = roads["widen"]
    for host in ("none", "sumo"):
        done = dobdrive("run", "--net", net_file, "--route", route, "--host", host, "--json", "--no-progress", check=True)
        summary = json.loads(done.stdout)
        assert summary["status"] == "ok" and summary["rms_lateral_m"] < 1e-9, summary
        if host == "sumo":
            assert summary["lane_violations"] == 0  # it drove -7#0_0, the junction, then -7#1_1
    drop = roads["drop"][0]
    for host in ("none", "sumo"):
        done = dobdrive("run", "--net", str(drop), "--route", "AB,BC", "--lane", "0", "--host", host, "--no-progress")
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and "Traceback" not in done.stderr
        assert lines[0] == "dobdrive: error: lane: lane 'AB_0' does not lead to edge 'BC' (the lanes of 'AB' that do: 1)"
        assert "AB: 2 lane(s) (0, 1), 196.0 m -> BC [1>0]" in done.stderr
    bus = _netconvert(tmp_path, "bus", [("A", 0, 0), ("B", 300, 0)],
                      ['<edge id="E" from="A" to="B" numLanes="2" speed="30"><lane index="0" allow="bus"/></edge>'])
    for host in ("none", "sumo"):
        done = dobdrive("run", "--net", str(bus), "--route", "E", "--lane", "0", "--host", host, "--no-progress")
        assert done.returncode == 2 and "Traceback" not in done.stderr
        assert done.stderr.splitlines()[0] == ("dobdrive: error: lane: lane 'E_0' does not allow the ego's vehicle "
                                               "class passenger (it allows bus)")
        ok = dobdrive("run", "--net", str(bus), "--route", "E", "--lane", "1", "--host", host, "--no-progress",
                      "--duration-s", "5")
        assert ok.returncode == 0, ok.stderr


def test_net_import_lists_the_edges_and_shows_netconvert_warnings(tmp_path):
    broken = CURVE_XODR.replace('<geometry s="500" x="500" y="0"', '<geometry s="500" x="505" y="0"')
    (tmp_path / "gap.xodr").write_text(broken)
    done = dobdrive("net", "import", str(tmp_path / "gap.xodr"), "--out", str(tmp_path / "gap"), check=True)
    assert "netconvert: Warning: Mismatched geometry for edge '0'" in done.stderr
    assert "SUMO_HOME" not in done.stderr  # netconvert runs with the wheel's SUMO_HOME: warnings are the file's
    lines = done.stdout.splitlines()
    assert lines[0].startswith("wrote ") and "2 edges, 2 lanes" in lines[0]
    assert any(line.strip().startswith("-0: 1 lane(s) (0),") and "-> 0 [0>0]" in line for line in lines)
    shown = dobdrive("net", "show", str(tmp_path / "gap" / "gap.net.xml"), check=True)
    assert shown.stdout.splitlines()[0].startswith(("-0: 1 lane(s)", "0: 1 lane(s)"))


def test_the_grip_warning_names_where_and_a_kink_is_a_kink(roads):
    net_file, route, lane, _, _ = roads["kink"]
    done = dobdrive("run", "--net", str(net_file), "--route", route, "--host", "none", "--no-progress",
                    "--duration-s", "2")
    assert "its tightest curve R = 1.14 m at s = 300 m (junction B) needs" in done.stderr
    net_file, route, lane, _, _ = roads["coarse shape"]
    done = dobdrive("run", "--net", str(net_file), "--route", route, "--host", "none", "--no-progress",
                    "--duration-s", "2")
    assert "the lane has a kink of 26.6 deg at s = 150 m (edge E), the largest of 2" in done.stderr


@pytest.mark.parametrize("scenario, overrides", [
    ("paper-ellipse", {"speed_kmh": 90.0, "mass_kg": 3200.0}),
    ("paper-crosswind", {"speed_kmh": 90.0, "mass_kg": 3200.0}),
    ("clothoid-highway", {"speed_kmh": 120.0, "mass_kg": 3200.0, "duration_s": 30.0}),
    ("traffic-loop", {"duration_s": 30.0}),
])
def test_the_built_in_roads_offset_is_the_distance_from_their_sumo_lane(scenario, overrides):
    """The built-in roads in SUMO: |e| against shapely's distance from every lane of the network (internal lanes
    included; the car stays far nearer its own lane than any other)."""
    result = run_case(load_scenario(scenario).with_overrides(cases=(), host="sumo", **overrides), "pd+dob")
    assert result.summary["stable"] and result.summary["host"] == "sumo"
    (net_file,) = Path(result.summary["net_folder"]).glob("*.net.xml")
    net = sumolib.net.readNet(str(net_file), withInternal=True)
    lanes = shapely.MultiLineString([lane.getShape() for edge in net.getEdges(withInternal=True)
                                     for lane in edge.getLanes()])
    x, y, _ = result.trace.world_pose(result.road)
    distance = shapely.distance(lanes, shapely.points(x, y))
    reported = np.abs(result.trace.lateral_offset_m)
    assert np.max(reported) < 0.5
    # the road is within the chords' sagitta of SUMO's polyline (1 m shape points on R >= 180 m: 0.7 mm)
    assert np.max(np.abs(distance - reported)) <= 0.75e-3


def test_the_double_lane_change_is_measured_against_its_curve():
    """The double lane change in SUMO is measured against its reference, y_ref(X) sampled every 0.25 m: the
    reported y equals y = e + l_s sin(dpsi) computed from the analytic curve (Newton foot points), within 0.1 mm.
    (A quadratic tangent fit over 2 m was 2.4 mrad off there: 4.9 mm of y.)"""
    from dobdrive.agent.road import DLC_CENTRING_M, double_lane_change_offset_m

    scenario = load_scenario("double-lane-change").with_overrides(cases=(), duration_s=15.0)
    result = run_case(scenario, "lqr")
    px, py, heading = result.trace.world_pose(result.road)

    def curve(x):
        return double_lane_change_offset_m(x) + DLC_CENTRING_M

    foot, h = px.copy(), 1e-5
    for _ in range(20):  # the foot point: (X - px) + (f(X) - py) f'(X) = 0
        f0, f1 = curve(foot), (curve(foot + h) - curve(foot - h)) / (2 * h)
        f2 = (curve(foot + h) - 2 * f0 + curve(foot - h)) / h**2
        foot -= ((foot - px) + (f0 - py) * f1) / (1 + f1**2 + (f0 - py) * f2)
    slope = (curve(foot + h) - curve(foot - h)) / (2 * h)
    tangent = np.arctan(slope)
    e = (py - curve(foot)) * np.cos(tangent) - (px - foot) * np.sin(tangent)
    y_true = e + scenario.params.preview_distance_m * np.sin(np.angle(np.exp(1j * (heading - tangent))))
    assert np.max(np.abs(result.trace.lateral_deviation_m - y_true)) < 1e-4
