"""The SUMO network builder: real netconvert, real files, geometry checked against the designed road."""

import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dobdrive.agent.errors import NetworkError
from dobdrive.agent.geometry import PolylineTrack
from dobdrive.agent.road import CrosswindZone, EllipseRoad
from dobdrive.sumo_net.builder import (
    NetworkConfig,
    TrafficConfig,
    build_network,
    distance_to_ellipse,
    lane_shapes,
    read_network,
)
from dobdrive.sumo_net.routes import route_geometry

pytestmark = pytest.mark.sumo
EDGES = [f"e{k}" for k in range(32)]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    config = NetworkConfig(traffic=TrafficConfig(vehicles=12, speed_min_kmh=50, speed_max_kmh=90, seed=3),
                           crosswind=(CrosswindZone(400.0, 700.0, 500.0, "z1"), CrosswindZone(1000.0, 1100.0, -300.0, "z2")))
    return config, build_network(tmp_path_factory.mktemp("net") / "ellipse", config)


def test_files_and_config(built):
    config, files = built
    assert files.net.name == "ellipse.net.xml" and files.config.name == "ellipse.sumocfg"
    for path in (files.net, files.routes, files.additional, files.config):
        assert path.is_file()
    cfg = files.config.read_text()
    assert '<step-length value="0.01"/>' in cfg
    routes = files.routes.read_text()
    assert len(re.findall(r"<vehicle ", routes)) == 12
    assert f'repeat="{config.laps}"' in routes
    report = json.loads((files.folder / "build.json").read_text())
    assert set(report["files"]) == {"ellipse.net.xml", "ellipse.rou.xml", "crosswind.add.xml", "ellipse.sumocfg"}


def test_every_file_declares_its_schema_and_sumo_validates_it(built):
    """``sumo -c ellipse.sumocfg -X always --end 60`` with SUMO_HOME set exits 0."""
    _, files = built
    for path in files.folder.glob("*.xml"):
        assert "xsi:noNamespaceSchemaLocation=" in path.read_text()[:600], path.name
    assert "xsi:noNamespaceSchemaLocation=" in files.config.read_text()[:600]
    import sumo

    from dobdrive.agent.sumo_adapter import sumo_binary

    env = {**os.environ, "SUMO_HOME": str(Path(sumo.__file__).parent)}
    done = subprocess.run([sumo_binary(), "-c", str(files.config), "-X", "always", "--end", "60"],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr


def test_ego_lane_is_the_ellipse_within_5_mm(built):
    config, files = built
    points = route_geometry(files.net, EDGES, 0).points
    error = np.max(np.abs(distance_to_ellipse(np.vstack([points, 0.5 * (points[1:] + points[:-1])]), config.path)))
    assert error == pytest.approx(files.max_lane_error_m)
    assert error < 0.005
    # and the other lane is one lane width inside
    inner = np.asarray(lane_shapes(files.net)["e3_1"])
    assert np.allclose(distance_to_ellipse(inner, config.path), -config.lane_width_m, atol=0.005)


def test_the_lane_tangent_is_exact_at_the_junction_connectors(built):
    """The projection's tangent, checked at every vertex (0.3 m junction connectors among 1 m segments): 0.1 mrad."""
    config, files = built
    geometry = route_geometry(files.net, EDGES, 0)
    track = PolylineTrack(geometry.points, closed=True)
    ellipse = EllipseRoad()
    x, y = geometry.points[:, 0], geometry.points[:, 1]
    t = np.arctan2(ellipse.semi_axis_x_m * y, ellipse.semi_axis_y_m * x)  # the foot point's parameter, near enough
    exact = np.arctan2(ellipse.semi_axis_y_m * np.cos(t), -ellipse.semi_axis_x_m * np.sin(t))
    error = np.angle(np.exp(1j * (track.vertex_tangents() - exact)))
    assert np.max(np.abs(error)) < 1e-4
    lengths = np.hypot(*np.diff(geometry.points, axis=0).T)
    assert lengths.min() < 0.5  # the short connectors are there, and were checked


def test_loop_is_closed_with_at_least_four_edges(built):
    _, files = built
    geometry = route_geometry(files.net, EDGES, 0)
    assert geometry.closed
    points = geometry.points
    gaps = np.hypot(*np.diff(np.vstack([points, points[:1]]), axis=0).T)
    assert gaps.max() < 1.5  # no hole anywhere around the loop (junctions included)
    assert files.report["loop_length_m"] == pytest.approx(gaps.sum(), rel=1e-4)


def test_zones_are_polygons_above_the_road_with_their_force(built):
    _, files = built
    text = files.additional.read_text()
    assert text.count('type="crosswind"') == 2
    assert '<param key="force_n" value="500"/>' in text and '<param key="force_n" value="-300"/>' in text
    layers = [int(v) for v in re.findall(r'layer="(-?\d+)"', text)]
    assert layers and min(layers) >= 3  # sumo-gui draws polygons below layer 3 under the road


def test_reproducible(built, tmp_path):
    config, files = built
    again = build_network(tmp_path / "again", config)
    strip = lambda p: re.sub(r"<!--.*?-->", "", p.read_text(), flags=re.S)  # noqa: E731 - netconvert's dated header
    for a, b in ((files.net, again.net), (files.routes, again.routes), (files.additional, again.additional)):
        assert strip(a) == strip(b)


def test_stale_damaged_and_broken_networks_are_refused(built, tmp_path):
    config, files = built
    with pytest.raises(NetworkError, match="stale"):
        read_network(files.folder, expect=NetworkConfig())
    with pytest.raises(NetworkError, match="missing"):
        read_network(tmp_path)
    with pytest.raises(NetworkError, match="ego_lane"):
        NetworkConfig(lanes=2, ego_lane=2)
    copy = build_network(tmp_path / "copy", config)
    with open(copy.net, "r+b") as handle:
        handle.truncate(100_000)
    with pytest.raises(NetworkError, match="ellipse.net.xml is damaged"):
        read_network(copy.folder, expect=config)


def test_missing_netconvert_is_a_clear_error(monkeypatch, tmp_path):
    import sumolib

    monkeypatch.setattr(sumolib, "checkBinary", lambda name: str(tmp_path / "no-such-netconvert"))
    with pytest.raises(NetworkError, match="netconvert: not found"):
        build_network(tmp_path / "net", NetworkConfig())


@pytest.mark.parametrize("road, lanes", [("double-lane-change", 2), ("clothoid-highway", 3), ("straight", 2)])
def test_the_built_in_open_roads(tmp_path, road, lanes):
    config = NetworkConfig(road=road, lanes=lanes, crosswind=(), traffic=TrafficConfig(vehicles=6), edges=12)
    files = build_network(tmp_path / road, config)
    geometry = route_geometry(files.net, files.edges, 0)
    assert not geometry.closed and files.max_lane_error_m < 0.005
    assert geometry.length_m == pytest.approx(config.lane_road().length_m, rel=1e-3)


def test_cli_lane_that_does_not_exist(tmp_path):
    from conftest import run_dobdrive

    scenario = tmp_path / "bad-lane.toml"
    scenario.write_text('name = "bad-lane"\n[path]\nkind = "ellipse"\n[simulation]\nhost = "sumo"\n'
                        '[traffic]\nlanes = 2\nego_lane = 3\n')
    out = run_dobdrive("run", "--scenario", str(scenario))
    assert out.returncode == 2 and "ego_lane" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
