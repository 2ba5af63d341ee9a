"""Issue 13: your own SUMO network and route, OpenDRIVE import, traffic on any network.

The networks here are built outside the project's builder, with netconvert
itself (plain node/edge files, an OpenDRIVE file written by the test).
"""

import json
import math
import subprocess

import numpy as np
import pytest
from conftest import run_dobdrive as dobdrive
from conftest import textbook_single_track_zoh

from dobdrive.agent.params import EQ21
from dobdrive.scenarios import load_scenario, run_case
from dobdrive.sumo_net.builder import find_netconvert
from dobdrive.sumo_net.imports import scenario_route

RADIUS_M = 250.0


def _circle_net(folder, radius=RADIUS_M, lanes=1):
    """A closed two-edge circle, lanes centred on the edge shapes (spreadType center), shape points every ~2 m."""
    def arc(a0, a1, n=400):
        t = np.linspace(a0, a1, n)
        return " ".join(f"{radius * np.cos(x):.4f},{radius * np.sin(x):.4f}" for x in t)

    (folder / "c.nod.xml").write_text(f'<nodes><node id="E" x="{radius}" y="0"/><node id="W" x="{-radius}" y="0"/></nodes>')
    (folder / "c.edg.xml").write_text(
        f'<edges><edge id="north" from="E" to="W" numLanes="{lanes}" speed="40" spreadType="center" shape="{arc(0, np.pi)}"/>'
        f'<edge id="south" from="W" to="E" numLanes="{lanes}" speed="40" spreadType="center" shape="{arc(np.pi, 2 * np.pi)}"/>'
        "</edges>")
    net = folder / "circle.net.xml"
    subprocess.run([find_netconvert(), "--node-files", str(folder / "c.nod.xml"), "--edge-files", str(folder / "c.edg.xml"),
                    "-o", str(net), "--offset.disable-normalization", "true", "--precision", "4",
                    "--no-turnarounds", "true", "--no-warnings"], check=True, capture_output=True)
    return net


@pytest.fixture(scope="module")
def circle(tmp_path_factory):
    return _circle_net(tmp_path_factory.mktemp("circle"))


def _reference_rms(curvature_1pm: float, speed_kmh: float, mass_kg: float, steps: int, dt: float = 0.01) -> float:
    """Independent reference: the textbook single-track model (python-control c2d) and the paper's PD on a
    road of constant curvature, from rest (no dobdrive code)."""
    p = EQ21
    ad, bd = textbook_single_track_zoh(speed_kmh / 3.6, mass_kg, p.cornering_stiffness_front_npr,
                                       p.cornering_stiffness_rear_npr, p.cg_to_front_axle_m, p.cg_to_rear_axle_m,
                                       p.yaw_inertia_kgm2, p.preview_distance_m, dt)
    x, last, total = np.zeros(4), 0.0, 0.0
    for _ in range(steps):
        total += x[3] ** 2
        error = -x[3]
        u = 0.2 * error + 0.07 * (error - last)
        last = error
        x = ad @ x + bd @ np.array([u, curvature_1pm])
    return math.sqrt(total / steps)


def _scenario(net, host, **more):
    fields = {"path_kind": "sumo", "net_file": str(net), "route": ("north", "south"), "crosswind": (), "cases": (),
              "host": host, "plant": "linear", **more}
    return load_scenario("paper-ellipse").with_overrides(**fields)


def test_the_route_is_the_circle(circle):
    route = scenario_route(_scenario(circle, "none"))
    assert route.geometry.closed and route.geometry.edges == ("north", "south")
    # the lane centre line: radius 250 m (netconvert writes 4 decimals), one lap 2 pi R
    radius = np.hypot(*route.geometry.points.T)
    assert np.max(np.abs(radius - RADIUS_M)) < 0.05
    assert route.road.length_m == pytest.approx(2 * np.pi * RADIUS_M, rel=1e-3)
    assert np.median(route.road.curvature_at(np.linspace(0, 1500, 3001))) == pytest.approx(1 / RADIUS_M, rel=1e-3)


@pytest.mark.sumo
def test_a_netconvert_circle_agrees_with_an_independent_reference_on_both_hosts(circle):
    """The issue's check: within 2% of the reference in SUMO (linear plant) and without SUMO; and the
    linear plant in SUMO drives the very road of the run without SUMO (equal to 1e-6 relative)."""
    steps = 6000
    reference = _reference_rms(1 / RADIUS_M, 60.0, 2000.0, steps)
    none = run_case(_scenario(circle, "none"), "pd")
    sumo = run_case(_scenario(circle, "sumo"), "pd")
    assert none.summary["steps"] == sumo.summary["steps"] == steps
    assert none.rms_lateral_m == pytest.approx(reference, rel=0.02)
    assert sumo.rms_lateral_m == pytest.approx(reference, rel=0.02)
    assert sumo.rms_lateral_m == pytest.approx(none.rms_lateral_m, rel=1e-6)
    np.testing.assert_allclose(sumo.lateral_deviation_m, none.lateral_deviation_m, rtol=0,
                               atol=1e-6 * np.max(np.abs(none.lateral_deviation_m)))
    # a closed route loops: 2.3 laps
    assert sumo.summary["status"] == "ok" and np.ptp(sumo.trace.arc_length_m) > 0.99 * 2 * np.pi * RADIUS_M


@pytest.mark.sumo
def test_an_open_route_ends_the_run_with_a_note(circle):
    result = run_case(_scenario(circle, "sumo", route=("north",), duration_s=120.0), "pd+dob")
    assert result.summary["status"] == "ok" and result.summary["stable"]
    assert "the road ended at t = " in (result.summary.get("note") or "")
    assert result.summary["steps"] < 12000


@pytest.mark.parametrize("args, message", [
    (["--route", "north,nowhere"], "route: no edge 'nowhere' in circle.net.xml"),
    (["--route", "north,north"], "route: edge 'north' does not lead to 'north' (not connected)"),
    (["--route", "north,south", "--lane", "1"], "lane: edge 'north' has no lane 1 (it has 1: 0..0)"),
    (["--route", "myroute"], "route: 'myroute' is no edge of circle.net.xml"),
])
def test_route_errors_exit_2_with_one_line(circle, args, message):
    """One line naming the fault, then (in text) the network's edges with their lanes and where they lead."""
    for host in ("none", "sumo"):
        done = dobdrive("run", "--net", str(circle), *args, "--host", host, "--no-progress")
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert message in lines[0] and "Traceback" not in done.stderr
        assert lines[1].strip().startswith("edges of circle.net.xml")
        assert {line.split(":")[0].strip() for line in lines[2:]} == {"north", "south"}
        assert any(line.strip().startswith("north: 1 lane(s) (0)") and "-> south [0>0]" in line for line in lines)


def test_a_file_that_is_not_a_network(tmp_path):
    fake = tmp_path / "fake.net.xml"
    fake.write_text("<routes/>")
    done = dobdrive("run", "--net", str(fake), "--route", "a,b", "--no-progress")
    assert done.returncode == 2 and "is not a SUMO network" in done.stderr and "Traceback" not in done.stderr


def test_a_route_id_from_a_route_file_and_the_friction_warning(circle, tmp_path):
    routes = tmp_path / "mine.rou.xml"
    routes.write_text('<routes><route id="loop" edges="north south"/></routes>')
    done = dobdrive("run", "--net", str(circle), "--route", "loop", "--route-file", str(routes), "--host", "none",
                    "--speed-kmh", "150", "--friction", "0.5", "--json", "--no-progress", check=True)
    assert json.loads(done.stdout)["stable"] is not None
    # |rho| V^2 = (150 / 3.6)^2 / 250 = 6.9 m/s^2 > mu g = 4.9 m/s^2: a warning, not a refusal
    assert "warning" in done.stderr and "more than friction allows" in done.stderr


ODR = """<?xml version="1.0" standalone="yes"?>
<OpenDRIVE>
  <header revMajor="1" revMinor="4" name="dobdrive-test" version="1"/>
  <road name="r" length="{length:.6f}" id="1" junction="-1">
    <link/>
    <planView>
      <geometry s="0" x="0" y="0" hdg="0" length="100"><line/></geometry>
      <geometry s="100" x="100" y="0" hdg="0" length="60"><spiral curvStart="0" curvEnd="0.004"/></geometry>
      <geometry s="160" x="{x2:.6f}" y="{y2:.6f}" hdg="{h2:.6f}" length="150"><arc curvature="0.004"/></geometry>
    </planView>
    <lanes>
      <laneSection s="0">
        <center><lane id="0" type="none" level="false"/></center>
        <right><lane id="-1" type="driving" level="false"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></right>
      </laneSection>
    </lanes>
  </road>
</OpenDRIVE>
"""


def _spiral_end(length=60.0, k1=0.004, n=20000):
    """End of a clothoid from curvature 0 to k1 (numerical integration)."""
    s = np.linspace(0, length, n)
    heading = 0.5 * k1 / length * s**2
    x = np.trapezoid(np.cos(heading), s)
    y = np.trapezoid(np.sin(heading), s)
    return 100.0 + x, y, heading[-1]


@pytest.mark.sumo
def test_opendrive_import_line_spiral_arc(tmp_path):
    x2, y2, h2 = _spiral_end()
    xodr = tmp_path / "three.xodr"
    xodr.write_text(ODR.format(length=310.0, x2=x2, y2=y2, h2=h2))
    done = dobdrive("net", "import", str(xodr), "--out", str(tmp_path / "net"), "--json", check=True)
    report = json.loads(done.stdout)
    assert report["edges"] >= 1 and report["lanes"] >= 1
    edge = report["edge_ids"][0]  # the right-hand lane of road 1, in its direction
    for host in ("none", "sumo"):
        run = dobdrive("run", "--net", report["net_file"], "--route", edge, "--host", host, "--controller", "pd+dob",
                       "--speed-kmh", "50", "--json", "--no-progress", check=True)
        summary = json.loads(run.stdout)
        assert summary["status"] == "ok" and summary["stable"], summary
    # the road's curvature reaches the arc's 0.004 1/m
    scenario = load_scenario("paper-ellipse").with_overrides(path_kind="sumo", net_file=report["net_file"],
                                                             route=(edge,), crosswind=(), cases=())
    kappa = np.abs(scenario_route(scenario).road.curvature_at(np.linspace(0, 290, 600)))
    assert np.max(kappa) == pytest.approx(0.004, rel=0.05) and np.min(kappa[:150]) < 1e-4
    bad = dobdrive("net", "import", str(tmp_path / "net" / "three.net.xml"), "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "not an OpenDRIVE file" in bad.stderr


@pytest.mark.sumo
def test_traffic_on_any_network_own_routes_and_random_trips(circle, tmp_path):
    routes = tmp_path / "traffic.rou.xml"
    routes.write_text('<routes><vType id="slow" maxSpeed="12"/><route id="r" edges="south north south north"/>'
                      + "".join(f'<vehicle id="v{i}" type="slow" route="r" depart="{i}"/>' for i in range(5)) + "</routes>")
    own = _scenario(circle, "sumo", route_files=(str(routes),), duration_s=20.0)
    first = run_case(own, "pd+dob")
    assert first.summary["status"] == "ok" and first.summary["vehicles_seen"] >= 5
    trips = _scenario(circle, "sumo", random_trips_period_s=4.0, traffic_seed=3, duration_s=20.0)
    a, b = run_case(trips, "pd+dob"), run_case(trips, "pd+dob")
    assert a.summary["vehicles_seen"] >= 2
    assert a.rms_lateral_m == b.rms_lateral_m  # seeded: the same traffic every time


@pytest.mark.sumo
def test_net_import_writes_a_readable_file_and_an_interrupt_or_a_bad_out_leaves_nothing(tmp_path):
    """Issue 23: the .net.xml was written with mode 0600; an interrupted import left an empty folder behind;
    ``--out /proc/x`` named no field."""
    import os
    import signal
    import stat
    import subprocess
    import time

    from conftest import dobdrive_command

    x2, y2, h2 = _spiral_end()
    small = tmp_path / "three.xodr"
    small.write_text(ODR.format(length=310.0, x2=x2, y2=y2, h2=h2))
    done = dobdrive("net", "import", str(small), "--out", str(tmp_path / "a" / "net"), "--json", check=True)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(json.loads(done.stdout)["net_file"]).st_mode) == 0o666 & ~umask
    bad = dobdrive("net", "import", str(small), "--out", "/proc/dobdrive-net-import")
    assert bad.returncode == 2 and bad.stderr.startswith("dobdrive: error: out: cannot write in '/proc/dobdrive-net-import'")
    assert len(bad.stderr.strip().splitlines()) == 1
    # 400 roads: netconvert takes long enough for the interrupt to land while it runs
    road = ODR[ODR.index("  <road"):ODR.index("</OpenDRIVE>")]
    roads = "".join(road.replace('id="1"', f'id="{i}"').replace('y="0"', f'y="{50 * i}"', 1) for i in range(1, 400))
    big = tmp_path / "big.xodr"
    big.write_text((ODR[:ODR.index("  <road")] + roads + "</OpenDRIVE>\n").format(length=310.0, x2=x2, y2=y2, h2=h2))
    out = tmp_path / "b" / "net"
    proc = subprocess.Popen(dobdrive_command("net", "import", str(big), "--out", str(out)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out.is_dir() and any(out.glob(".import.*"))) and time.monotonic() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert not (tmp_path / "b").exists()  # the folders it made are gone
