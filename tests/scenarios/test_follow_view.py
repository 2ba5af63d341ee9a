"""Issue 28: the view that follows the ego, the realism plots, and `--web`'s bad input.

The recordings are real .rrd files read back with rerun's chunk reader; the follow view is checked by doing,
from the recorded transforms, what the viewer does with them: every ego box, taken into the view's frame,
must sit at the view's centre and along the road.
"""

import socket

import numpy as np
import pytest
from conftest import run_dobdrive

from dobdrive.scenarios import load_scenario, run_case
from dobdrive.scenarios.output.recording import (
    FOLLOW_HALF_SPAN_M,
    blueprint_views,
    entity_paths,
    plots,
    write_recording,
)


def _temporal(path, entity: str, column: str) -> tuple[np.ndarray, list]:
    """(sim_time [s], rows of ``column``) of an entity's temporal chunks, in time order."""
    import rerun.chunk as rrc

    times, rows = [], []
    for chunk in rrc.RrdReader(str(path)).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if column not in batch.schema.names:
            continue
        times.append(batch.column("sim_time").cast("int64").to_numpy() * 1e-9)
        rows += batch.column(column).to_pylist()
    t = np.concatenate(times) if times else np.zeros(0)
    order = np.argsort(t, kind="stable")
    return t[order], [rows[i] for i in order]


def _into_view(points: np.ndarray, translation, quaternion) -> np.ndarray:
    """World points (n, 2) in the follow view's frame: the inverse of the frame's pose, then its y flip."""
    x, y, z, w = quaternion
    assert x == 0.0 and y == 0.0  # a turn about the vertical only
    angle = 2.0 * np.arctan2(z, w)
    c, s = np.cos(angle), np.sin(angle)
    d = points - np.asarray(translation[:2])
    along, left = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return np.column_stack([along, -left])


def test_the_follow_view_holds_every_ego_box_at_its_centre_along_the_road(tmp_path):
    """At every frame of two runs, each ego's box, taken into its follow view's frame, is centred on the origin
    (the CG, 0.25 m behind the box's middle) and lies along the view's x axis, the road's direction; the
    default blueprint has one follow view per run with bounds around that origin."""
    scenario = load_scenario("paper-crosswind").with_overrides(duration_s=12.0)
    results = [run_case(scenario, name) for name in ("pd", "pd+dob")]
    path = write_recording(results, tmp_path / "follow.rrd")
    views = blueprint_views(path)
    half_x, half_y = FOLLOW_HALF_SPAN_M
    for label in ("pd", "pd_dob"):
        view = views[f"{label}: following the ego"]
        assert view["origin"] == f"/world/{label}/follow/view"
        assert f"/world/{label}/**" in view["contents"] and "/world/road/**" in view["contents"]
        assert view["bounds"] == {"x_range": [-half_x, half_x], "y_range": [-half_y, half_y]}
        t_frame, frames = _temporal(path, f"/world/{label}/follow", "Transform3D:translation")
        _, turns = _temporal(path, f"/world/{label}/follow", "Transform3D:quaternion")
        t_box, boxes = _temporal(path, f"/world/{label}/ego", "LineStrips2D:strips")
        assert len(t_frame) == len(t_box) == 12.0 * 20  # 20 Hz
        np.testing.assert_array_equal(t_frame, t_box)
        for translation, quaternion, box in zip(frames, turns, boxes):
            corners = _into_view(np.asarray(box[0])[:4], translation[0], quaternion[0])
            nose = corners[0] - corners[1]  # front-left minus rear-left: the car's length, along the road
            assert np.hypot(*nose) == pytest.approx(4.9, abs=1e-3)
            # the box's middle is (4.9 / 2 - 2.7) m = -0.25 m from the CG along the car; the CG is the view's
            # origin to 1e-3 m (the recording holds float32: 6e-5 m at a few hundred metres from the world's origin)
            cg = corners.mean(axis=0) + 0.25 * nose / np.hypot(*nose)
            assert np.hypot(*cg) < 1e-3
            assert np.degrees(abs(np.arctan2(nose[1], nose[0]))) < 2.0  # the car drives along x (rightwards)
    assert "/world/pd/follow/view" in entity_paths(path)


def test_the_road_runs_along_the_follow_view_at_every_frame(tmp_path):
    """The reference path near the ego, taken into the view's frame, runs through the origin along x: on the
    ellipse's tightest arc too (the view turns with the road)."""
    scenario = load_scenario("paper-ellipse").with_overrides(duration_s=40.0, cases=())
    result = run_case(scenario, "pd+dob")
    path = write_recording([result], tmp_path / "ellipse.rrd")
    _, frames = _temporal(path, "/world/pd_dob/follow", "Transform3D:translation")
    _, turns = _temporal(path, "/world/pd_dob/follow", "Transform3D:quaternion")
    s = np.linspace(0.0, result.road.length_m, 20000, endpoint=False)
    reference = np.column_stack(result.road.point_at(s))
    turned = []
    for translation, quaternion in zip(frames[::20], turns[::20]):
        local = _into_view(reference, translation[0], quaternion[0])
        near = local[np.abs(local[:, 0]) < 10.0]
        near = near[np.abs(near[:, 1]) < 5.0]
        assert len(near) > 10
        assert np.max(np.abs(near[:, 1])) < 0.5  # within 10 m of the ego the road stays on the x axis
        turned.append(2.0 * np.arctan2(quaternion[0][2], quaternion[0][3]))
    assert np.ptp(np.unwrap(turned)) > 1.0  # and the view did turn as the road did


def test_the_realism_plots_appear_when_the_signals_are_there(tmp_path):
    """Measured beside true deviation, commanded beside actual angle with the rate limit's samples marked, the
    friction: in the blueprint when the scenario has sensors, an actuator, friction zones; not for the ideal car.
    The marks are exactly the samples whose step moved the wheels at the rate limit (from the recorded angle)."""
    from dobdrive.agent.road import FrictionZone
    from dobdrive.scenarios.output.recording import read_signal

    ideal = load_scenario("paper-ellipse").with_overrides(duration_s=5.0, cases=())
    assert [title for title, _ in plots(ideal)] == ["lateral deviation [m]", "steering angle [rad]", "yaw rate [rad/s]",
                                                    "speed [km/h]", "crosswind force [N]", "observer estimate"]
    rate = 0.05  # [rad/s]: slow enough that the start's steering reaches the limit
    real = ideal.with_overrides(actuator=["time_constant_s=0.05", f"rate_limit_rps={rate}"], sensors="autoware-sample",
                                friction_zones=(FrictionZone(20.0, 60.0, 0.5, "wet"),))
    result = run_case(real, "pd+dob")
    path = write_recording([result], tmp_path / "real.rrd")
    views = blueprint_views(path)
    assert views["lateral deviation, true and measured [m]"]["contents"] == [
        "/signals/lateral_deviation_m/**", "/signals/measured_lateral_deviation_m/**"]
    assert views["front-wheel angle, commanded and actual [rad] (x: rate at its limit)"]["contents"] == [
        "/signals/command_rad/**", "/signals/front_wheel_angle_rad/**", "/signals/rate_at_limit/**"]
    assert views["friction under the tyres"]["contents"] == ["/signals/friction/**"]
    t, angle = read_signal(path, "front_wheel_angle_rad", "pd_dob")
    marked_t, marked = read_signal(path, "rate_at_limit", "pd_dob")
    step_rate = np.abs(np.diff(angle)) / 0.01
    expected = t[1:][step_rate >= rate * (1 - 1e-6)]
    assert 10 < len(expected) < len(t) - 1  # the limit binds, and not always
    np.testing.assert_allclose(marked_t, expected, atol=1e-9)
    np.testing.assert_array_equal(marked, angle[1:][step_rate >= rate * (1 - 1e-6)])
    assert np.all(step_rate <= rate * (1 + 1e-9))  # the actuator never went faster than its limit


def _busy_port():
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    return listener


def test_web_bad_input_is_one_line_each():
    listener = _busy_port()
    busy = listener.getsockname()[1]
    base = ["run", "--duration-s", "1", "--no-progress"]
    cases = [
        (base + ["--web", "--view"], "web: --web serves the viewer in a browser, --view streams to a native one"),
        (base + ["--web", "--connect", "rerun+http://127.0.0.1:9/proxy"], "--connect streams to a native one"),
        (base + ["--web", "--web-port", str(busy)], f"web_port: port {busy} is in use on 127.0.0.1"),
        (base + ["--web", "--web-port", "0", "--grpc-port", str(busy)], f"grpc_port: port {busy} is in use"),
        (base + ["--web-port", "0"], "web_port: serves the web viewer; give --web as well"),
        (base + ["--web", "--web-port", "70000"], "web_port: must be [0, 65535] (got 70000)"),
        (["view", "absent.rrd", "--web", "--png", "x.png"], "web: --web serves the recording to a browser"),
        (["view", "absent.rrd", "--web"], "no recording at 'absent.rrd'"),
    ]
    try:
        for args, message in cases:
            done = run_dobdrive(*args)
            assert done.returncode == 2, (args, done.stderr)
            assert message in done.stderr and "Traceback" not in done.stderr, (args, done.stderr)
            assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    finally:
        listener.close()


@pytest.mark.sumo
def test_the_other_vehicles_are_drawn_as_boxes_at_their_heading(tmp_path):
    """Each other vehicle is a 4.6 m x 1.8 m box behind its SUMO front position, along its SUMO angle."""
    scenario = load_scenario("traffic-loop").with_overrides(duration_s=4.0)
    result = run_case(scenario, "pd+dob", traffic_every=5)
    path = write_recording([result], tmp_path / "traffic.rrd")
    _, boxes = _temporal(path, "/world/traffic/pd_dob/boxes", "LineStrips2D:strips")
    assert len(boxes) == len(result.trace.traffic) == 80
    for (_, vehicles), row in zip(result.trace.traffic, boxes):
        assert len(row) == len(vehicles) > 0
        for (_, fx, fy, angle), box in zip(vehicles, row):
            box = np.asarray(box)
            heading = np.radians(90.0 - angle)
            back = np.array([fx, fy]) - 4.6 * np.array([np.cos(heading), np.sin(heading)])
            np.testing.assert_allclose(box[[0, 3]].mean(axis=0), [fx, fy], atol=1e-3)  # the front edge's middle
            np.testing.assert_allclose(box[[1, 2]].mean(axis=0), back, atol=1e-3)
            assert np.hypot(*(box[0] - box[3])) == pytest.approx(1.8, abs=1e-3)
