"""Roads from installed packages (entry points ``dobdrive.roads``): a package a user installs makes
``[path] kind = "its-name"`` work, without SUMO and in SUMO (a network built from the road's own centre line,
the lane as true to the road as the built-in polyline roads' lanes), and a plug-in that is not a road is one
line, exit 2."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import pip_install_target, plugin_wheel, run_dobdrive

from dobdrive.agent.errors import InputError
from dobdrive.agent.road_plugins import build_plugin_road, road_names

PLUGIN = '''
import bisect

import numpy as np

from dobdrive.agent.geometry import PolylineTrack
from dobdrive.agent.road import EllipseRoad, clothoid_highway_road


class SCurve:
    """A gentle S-curve along +x from the origin: a straight, an arc to the left, one to the right (``radius_m``,
    ``arc_m`` each), a straight; its geometry exact (its own protocol members, no dobdrive road behind them)."""

    closed = False

    def __init__(self, radius_m=300.0, arc_m=150.0, straight_m=60.0, name="s-curve"):
        self.name = name
        lengths = [straight_m, arc_m, arc_m, 2.0 * straight_m]
        self.length_m = float(sum(lengths))
        self._kappa = [0.0, 1.0 / radius_m, -1.0 / radius_m, 0.0]
        self._begin = [0.0, *np.cumsum(lengths)[:-1].tolist()]
        poses = [(0.0, 0.0, 0.0)]
        for kappa, length in zip(self._kappa[:3], lengths[:3]):
            x, y, heading = self._along(*(np.array([v]) for v in poses[-1]), np.array([kappa]), np.array([length]))
            poses.append((float(x[0]), float(y[0]), float(heading[0])))
        self._poses = np.array(poses)
        self._track = None

    @staticmethod
    def _along(x0, y0, heading0, kappa, d):
        heading = heading0 + kappa * d
        bent = kappa != 0.0
        k = np.where(bent, kappa, 1.0)
        x = np.where(bent, x0 + (np.sin(heading) - np.sin(heading0)) / k, x0 + d * np.cos(heading0))
        y = np.where(bent, y0 - (np.cos(heading) - np.cos(heading0)) / k, y0 + d * np.sin(heading0))
        return x, y, heading

    def _frame(self, arc_length_m):
        s = np.asarray(arc_length_m, dtype=float)
        piece = np.clip(np.searchsorted(self._begin, s, side="right") - 1, 0, 3)
        x0, y0, heading0 = self._poses[piece].T
        return self._along(x0, y0, heading0, np.take(self._kappa, piece), s - np.take(self._begin, piece))

    def curvature_at(self, arc_length_m):
        if isinstance(arc_length_m, float):
            return self._kappa[min(3, max(0, bisect.bisect_right(self._begin, arc_length_m) - 1))]
        s = np.asarray(arc_length_m, dtype=float)
        return np.take(self._kappa, np.clip(np.searchsorted(self._begin, s, side="right") - 1, 0, 3))

    def point_at(self, arc_length_m):
        x, y, _ = self._frame(arc_length_m)
        return x, y

    def heading_at(self, arc_length_m):
        return self._frame(arc_length_m)[2]

    def track(self):
        if self._track is None:
            x, y = self.point_at(np.linspace(0.0, self.length_m, int(self.length_m / 0.5) + 1))
            self._track = PolylineTrack(np.column_stack([x, y]), closed=False)
        return self._track


def highway(**options):
    """The built-in clothoid highway, by the plug-in door."""
    return clothoid_highway_road(**options)


def loop(semi_axis_x_m=400.0, semi_axis_y_m=250.0):
    """A closed road: an ellipse of other axes than the paper's."""
    return EllipseRoad(semi_axis_x_m, semi_axis_y_m, name="my-loop")


class NotARoad:
    def __init__(self, **options):
        self.name = "nothing"


def flat(**options):
    road = clothoid_highway_road()
    road.length_m = 0.0
    return road


def broken(**options):
    raise RuntimeError("no asphalt")
'''
ENTRY_POINTS = ("[dobdrive.roads]\ns-curve = tiny_road:SCurve\nmy-highway = tiny_road:highway\n"
                "my-loop = tiny_road:loop\nnot-a-road = tiny_road:NotARoad\nflat-road = tiny_road:flat\n"
                "broken-road = tiny_road:broken\nmissing-road = tiny_road:nowhere\nellipse = tiny_road:broken\n")
S_CURVE = """name = "s-curve"
[path]
kind = "s-curve"
[path.options]
{options}
[vehicle]
speed_kmh = 60.0
[simulation]
duration_s = 25.0
host = "{host}"
"""


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory):
    folder = tmp_path_factory.mktemp("road-plugin")
    site = folder / "site"
    env = pip_install_target(plugin_wheel(folder, "tiny_road", PLUGIN, ENTRY_POINTS), site)
    return site, env


@pytest.fixture(scope="module")
def plugin_env(plugin_site):
    return plugin_site[1]


@pytest.fixture
def installed(plugin_site, monkeypatch):
    """The plug-in importable in this process too (as a package installed into the environment would be)."""
    monkeypatch.syspath_prepend(str(plugin_site[0]))


def _s_curve(folder, host, options="radius_m = 300.0", name="s-curve"):
    """A scenario file on the plug-in's S-curve (``options``: the ``[path.options]`` lines)."""
    path = folder / f"{name}-{host}.toml"
    path.write_text(S_CURVE.format(host=host, options=options))
    return str(path)


def _as_plugin(folder, shipped="clothoid-highway"):
    """The shipped scenario with its road from the plug-in that returns the built-in road."""
    from importlib import resources

    text = (resources.files("dobdrive.scenarios") / "data" / f"{shipped}.toml").read_text(encoding="utf-8")
    assert f'kind = "{shipped}"' in text
    path = folder / f"{shipped}-by-plugin.toml"
    path.write_text(text.replace(f'kind = "{shipped}"', 'kind = "my-highway"'))
    return str(path)


def _summary(env, *args):
    done = run_dobdrive("run", "--json", "--no-progress", *args, env=env)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_an_installed_road_runs_without_sumo_as_the_builtin_it_wraps(plugin_env, tmp_path):
    mine = _summary(plugin_env, "--scenario", _s_curve(tmp_path, "none"))
    assert mine["status"] == "ok" and 0.0 < mine["max_lateral_m"] < 0.5, mine
    wrapped, builtin = (_summary(plugin_env, "--scenario", scenario, "--host", "none", "--duration-s", "20")
                        for scenario in (_as_plugin(tmp_path), "clothoid-highway"))
    assert wrapped["rms_lateral_m"] == builtin["rms_lateral_m"] and wrapped["max_lateral_m"] == builtin["max_lateral_m"]


def test_path_options_reach_the_road_and_a_builtin_kind_takes_none(plugin_env, tmp_path, installed):
    from dobdrive.scenarios.api import make_road
    from dobdrive.scenarios.config import load_scenario

    scenario = load_scenario(_s_curve(tmp_path, "none"))
    assert scenario.path_options == (("radius_m", 300.0),)
    road = make_road(scenario.with_overrides(path_options={"radius_m": 200.0, "arc_m": 100.0}))
    assert road.length_m == pytest.approx(380.0) and road.curvature_at(100.0) == pytest.approx(1 / 200.0)
    done = run_dobdrive("run", "--scenario", _s_curve(tmp_path, "none", "lanes = 3"), "--no-progress", env=plugin_env)
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "dobdrive: error: path_kind: plug-in 's-curve' (tiny_road:SCurve) raised: TypeError: "
        "SCurve.__init__() got an unexpected keyword argument 'lanes'"]
    bad = tmp_path / "ellipse-options.toml"
    bad.write_text('[path]\nkind = "ellipse"\n[path.options]\nradius_m = 3.0\n')
    done = run_dobdrive("run", "--scenario", str(bad), "--no-progress", env=plugin_env)
    assert done.returncode == 2 and done.stderr.strip() == (
        "dobdrive: error: path.options: only a plug-in road takes options (path.kind = 'ellipse' is built in)")


@pytest.mark.parametrize("kind, message", [
    ("not-a-road", "path_kind: plug-in 'not-a-road' (tiny_road:NotARoad) returned NotARoad, not a road "
                   "(missing: length_m, closed, curvature_at, point_at, heading_at, track)"),
    ("flat-road", "path_kind: plug-in 'flat-road' (tiny_road:flat) returned a road of length_m = 0.0 "
                  "(must be a finite length > 0 m)"),
    ("broken-road", "path_kind: plug-in 'broken-road' (tiny_road:broken) raised: RuntimeError: no asphalt"),
    ("missing-road", "path_kind: plug-in 'missing-road' (tiny_road:nowhere) does not import: AttributeError"),
    ("s-curvex", "path_kind: unknown value 's-curvex' (allowed: ellipse, straight, sumo, double-lane-change, "
                 "clothoid-highway, broken-road, flat-road, missing-road, my-highway, my-loop, not-a-road, s-curve)"),
])
@pytest.mark.parametrize("host", ["none", "sumo"])
def test_a_plugin_that_is_not_a_road_is_one_line_exit_2(plugin_env, tmp_path, kind, message, host):
    scenario = tmp_path / "plugin.toml"
    scenario.write_text(f'[path]\nkind = "{kind}"\n[simulation]\nhost = "{host}"\n')
    done = run_dobdrive("run", "--scenario", str(scenario), "--no-progress", env=plugin_env)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert done.stderr.strip().startswith(f"dobdrive: error: {message}"), done.stderr


def test_a_builtin_name_wins_and_without_plugins_the_builtins_are_all(plugin_env):
    """A plug-in named ``ellipse`` (that would raise) is never imported: the built-in ellipse runs, as without it."""
    args = ("--scenario", "paper-ellipse", "--host", "none", "--duration-s", "5")
    with_plugin, without = _summary(plugin_env, *args), _summary(None, *args)
    assert with_plugin["status"] == "ok" and with_plugin["rms_lateral_m"] == without["rms_lateral_m"]
    assert road_names() == ("ellipse", "straight", "sumo", "double-lane-change", "clothoid-highway")
    with pytest.raises(InputError, match="path_kind: unknown road 's-curve'"):
        build_plugin_road("s-curve")


@pytest.mark.sumo
def test_an_installed_road_drives_in_sumo_on_a_network_of_its_own_geometry(plugin_env, tmp_path):
    mine = _summary(plugin_env, "--scenario", _s_curve(tmp_path, "sumo"))
    assert mine["host"] == "sumo" and mine["status"] == "ok" and mine["lane_violations"] == 0, mine
    assert mine["max_lateral_m"] < 0.5
    # another radius is another road: another network in the cache (named by the sampled geometry's digest)
    other = _summary(plugin_env, "--scenario", _s_curve(tmp_path, "sumo", "radius_m = 250.0", name="tighter"))
    assert other["status"] == "ok" and other["net_folder"] != mine["net_folder"]
    wrapped, builtin = (_summary(plugin_env, "--scenario", scenario, "--duration-s", "20")
                        for scenario in (_as_plugin(tmp_path), "clothoid-highway"))
    assert wrapped["status"] == builtin["status"] == "ok" and wrapped["net_folder"] != builtin["net_folder"]
    assert wrapped["rms_lateral_m"] == pytest.approx(builtin["rms_lateral_m"], rel=1e-3)
    loop = tmp_path / "loop.toml"
    loop.write_text('[path]\nkind = "my-loop"\n[simulation]\nhost = "sumo"\nduration_s = 150.0\n'
                    '[vehicle]\nspeed_kmh = 60.0\n')
    lapped = _summary(plugin_env, "--scenario", str(loop))  # a closed road: a loop network, driven past its lap
    assert lapped["status"] == "ok" and lapped["lane_violations"] == 0, lapped


def _lane_truth_m(net_file, exact_points) -> float:
    """The larger of: the farthest point of the exact centre line from SUMO's lanes, and the farthest vertex or
    chord midpoint of SUMO's ego lanes (lane 0 of every edge, internal lanes included) from the exact centre line
    (sumolib and shapely, not dobdrive's geometry)."""
    import shapely
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=True)
    lanes = [np.asarray(lane.getShape()) for edge in net.getEdges(withInternal=True) for lane in edge.getLanes()]
    road = shapely.LineString(exact_points)
    outward = shapely.distance(shapely.MultiLineString([lane.tolist() for lane in lanes]), shapely.points(exact_points))
    ego = [np.asarray(edge.getLane(0).getShape()) for edge in net.getEdges(withInternal=True)]
    probe = np.vstack([np.vstack([shape, 0.5 * (shape[1:] + shape[:-1])]) for shape in ego])
    inward = shapely.distance(road, shapely.points(probe))
    return float(max(np.max(outward), np.max(inward)))


@pytest.mark.sumo
def test_the_plugin_roads_sumo_lane_is_the_road_as_the_builtin_polyline_roads_are(installed):
    """The lane truth of the built-in polyline roads, for the plug-in's S-curve (exact arcs): the SUMO ego lane lies
    within 0.75 mm of the plug-in's own centre line both ways (the 1 m shape points' chords on R = 300 m: 0.42 mm),
    as the clothoid highway's lane lies from its designed curve; and the reported offset is the distance of the
    car from SUMO's lanes (as test_lane_truth measures the built-in roads)."""
    import shapely
    import sumolib

    from dobdrive.agent.road import clothoid_highway_road
    from dobdrive.scenarios.api import run_case
    from dobdrive.scenarios.config import load_scenario
    from dobdrive.scenarios.worlds import network_config
    from dobdrive.sumo_net.builder import cached_network

    scenario = load_scenario("paper-ellipse").with_overrides(
        path_kind="s-curve", path_options={"radius_m": 300.0}, crosswind=(), cases=(), host="sumo",
        speed_kmh=60.0, duration_s=25.0)
    result = run_case(scenario, "pd+dob")
    assert result.summary["status"] == "ok" and result.summary["host"] == "sumo", result.summary
    (net_file,) = Path(result.summary["net_folder"]).glob("*.net.xml")
    road = result.road
    s = np.linspace(0.0, road.length_m, int(road.length_m / 0.05) + 1)
    plugin_m = _lane_truth_m(net_file, np.column_stack(road.point_at(s)))
    highway = clothoid_highway_road()
    files = cached_network(network_config(load_scenario("clothoid-highway").with_overrides(cases=())))
    builtin_m = _lane_truth_m(files.net, highway.track().points)
    print(f"lane truth: plug-in S-curve {1e3 * plugin_m:.3f} mm, built-in clothoid highway {1e3 * builtin_m:.3f} mm")
    assert plugin_m <= 0.75e-3 and builtin_m <= 0.75e-3
    net = sumolib.net.readNet(str(net_file), withInternal=True)
    lanes = shapely.MultiLineString([lane.getShape() for edge in net.getEdges(withInternal=True)
                                     for lane in edge.getLanes()])
    x, y, _ = result.trace.world_pose(road)
    distance = shapely.distance(lanes, shapely.points(x, y))
    reported = np.abs(result.trace.lateral_offset_m)
    assert np.max(np.abs(distance - reported)) <= 0.75e-3
