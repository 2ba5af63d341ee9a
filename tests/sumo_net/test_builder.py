"""The SUMO network builder: real netconvert, real files, geometry checked against the ellipse."""

import re

import numpy as np
import pytest

from agent.path import CrosswindZone
from sumo_net.builder import (
    NetworkConfig,
    NetworkError,
    TrafficConfig,
    build_network,
    distance_to_ellipse,
    ego_lane_error_m,
    ego_lane_polyline,
    lane_shapes,
    read_network,
)

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    config = NetworkConfig(traffic=TrafficConfig(vehicles=12, speed_min_kmh=50, speed_max_kmh=90, seed=3),
                           crosswind=(CrosswindZone(400.0, 700.0, 500.0, "z1"), CrosswindZone(1000.0, 1100.0, -300.0, "z2")))
    return config, build_network(tmp_path_factory.mktemp("net") / "ellipse", config)


def test_files_and_config(built):
    config, files = built
    for path in (files.net, files.routes, files.additional, files.config):
        assert path.is_file()
    cfg = files.config.read_text()
    assert '<step-length value="0.01"/>' in cfg
    routes = files.routes.read_text()
    assert len(re.findall(r"<vehicle ", routes)) == 12
    assert f'repeat="{config.laps}"' in routes


def test_ego_lane_is_the_ellipse_within_5_mm(built):
    config, files = built
    error = ego_lane_error_m(files.net, config.path)
    assert error == pytest.approx(files.max_lane_error_m)
    assert error < 0.005
    # and the other lane is one lane width inside
    inner = np.asarray(lane_shapes(files.net)["e3_1"])
    assert np.allclose(distance_to_ellipse(inner, config.path), -config.lane_width_m, atol=0.005)


def test_loop_is_closed_with_at_least_four_edges(built):
    _, files = built
    points = ego_lane_polyline(files.net)
    gaps = np.hypot(*np.diff(np.vstack([points, points[:1]]), axis=0).T)
    assert gaps.max() < 1.5  # no hole anywhere around the loop (junctions included)
    assert sum(1 for lid in lane_shapes(files.net) if not lid.startswith(":") and lid.endswith("_0")) >= 4
    assert files.report["loop_length_m"] == pytest.approx(gaps.sum(), rel=1e-4)


def test_zones_are_polygons_with_their_force(built):
    _, files = built
    text = files.additional.read_text()
    assert text.count('type="crosswind"') == 2
    assert '<param key="force_n" value="500"/>' in text and '<param key="force_n" value="-300"/>' in text


def test_reproducible(built, tmp_path):
    config, files = built
    again = build_network(tmp_path / "again", config)
    strip = lambda p: re.sub(r"<!--.*?-->", "", p.read_text(), flags=re.S)  # noqa: E731 - netconvert's dated header
    for a, b in ((files.net, again.net), (files.routes, again.routes), (files.additional, again.additional)):
        assert strip(a) == strip(b)


def test_stale_and_broken_networks_are_refused(built, tmp_path):
    config, files = built
    with pytest.raises(NetworkError, match="stale"):
        read_network(files.folder, expect=NetworkConfig())
    with pytest.raises(NetworkError, match="missing"):
        read_network(tmp_path)
    with pytest.raises(NetworkError, match="ego_lane"):
        NetworkConfig(lanes=2, ego_lane=2)


def test_missing_netconvert_is_a_clear_error(monkeypatch, tmp_path):
    import sumolib

    monkeypatch.setattr(sumolib, "checkBinary", lambda name: str(tmp_path / "no-such-netconvert"))
    with pytest.raises(NetworkError, match="netconvert: not found"):
        build_network(tmp_path / "net", NetworkConfig())


def test_cli_lane_that_does_not_exist(tmp_path):
    from conftest import run_dobdrive

    scenario = tmp_path / "bad-lane.toml"
    scenario.write_text('name = "bad-lane"\n[simulation]\nhost = "sumo"\n[traffic]\nlanes = 2\nego_lane = 3\n')
    out = run_dobdrive("run", "--scenario", str(scenario))
    assert out.returncode == 2 and "ego_lane" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
