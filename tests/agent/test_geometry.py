"""The road is its polyline (issue 22), checked against shapely's distances on polylines the tests draw: a long
straight into a finely sampled arc stays straight, a kink stays a kink, the offset is the distance to the polyline
within the road's own bound, and a plant that holds the curvature over a step turns at a kink as the lane does."""

import math

import numpy as np
import pytest
import shapely

from dobdrive.agent.geometry import LANE_TOLERANCE_M, PolylineTrack, wrap_angle
from dobdrive.agent.road import PolylineRoad


def _straight_into_arc(radius=100.0, straight=500.0, spacing=1.0):
    arc = np.arange(0.0, 0.5 * math.pi * radius + 1e-9, spacing) / radius
    points = [(0.0, 0.0)] + [(straight + radius * math.sin(a), radius - radius * math.cos(a)) for a in arc]
    return np.array(points)


def _offset_bound(track, lateral_m):
    """|e| against shapely's distance: the road's deviation from its polyline plus the chord-normal reading's
    second-order term |e| (1 - cos(max bend))."""
    return track.deviation_from_polyline_m() + abs(lateral_m) * (1.0 - math.cos(track.max_bend_rad)) + 1e-9


def test_a_long_straight_beside_a_finely_sampled_arc_stays_straight():
    points = _straight_into_arc()
    track = PolylineTrack(points, closed=False)
    assert track.kinks == []
    s = np.linspace(0.0, 499.9, 2000)
    assert np.all(track.curvatures(s) == 0.0)  # exactly straight, not an arc of R = 7400 km
    x, y, heading = track.poses(s)
    assert np.max(np.abs(y)) == 0.0 and np.max(np.abs(heading)) == 0.0
    arc = np.linspace(501.0, 500.0 + 0.5 * math.pi * 100.0 - 1.0, 500)
    assert np.allclose(track.curvatures(arc), 1.0 / 100.0, rtol=1e-3)
    assert track.deviation_from_polyline_m() <= 1.0 / (8 * 100.0) * 1.01  # the chords' sagitta L^2 / 8R


@pytest.mark.parametrize("tolerance", [0.0, LANE_TOLERANCE_M])
def test_the_offset_is_the_distance_to_the_polyline(tolerance):
    """Random polylines (segments 0.3-60 m, turns up to 40 deg) and random points within 1 m: |e| equals
    shapely's distance to the polyline within the road's bound (exactly for tolerance 0)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        lengths = rng.choice([0.3, 1.0, 5.0, 60.0], size=12)
        turns = rng.uniform(-0.7, 0.7, size=12) * rng.choice([0.01, 0.1, 1.0], size=12)
        heading = np.cumsum(turns)
        points = np.vstack([[0.0, 0.0], np.cumsum(np.column_stack([lengths * np.cos(heading),
                                                                   lengths * np.sin(heading)]), axis=0)])
        track = PolylineTrack(points, closed=False, tolerance_m=tolerance)
        line = shapely.LineString(points)
        assert track.deviation_from_polyline_m() <= tolerance * (1 + 1e-9)
        for s in rng.uniform(0.5, track.length_m - 0.5, 40):
            px, py, _ = track.pose_at(s, 0.0)
            for lateral in rng.uniform(-1.0, 1.0, 3):
                x, y = px + lateral * rng.normal(), py + lateral * rng.normal()  # near the road, any direction
                track._hint = track._segment_of(s)[0]
                _, e, _ = track.project(x, y)
                distance = line.distance(shapely.Point(x, y))
                if distance > 0.9 * min(lengths):  # near a short segment a farther part may be nearer: not the road
                    continue
                assert abs(abs(e) - distance) <= _offset_bound(track, e), (s, x, y, e, distance)


def test_a_kink_is_a_kink():
    """Two 100 m segments meeting at 30 deg: the heading jumps there, outside the corner the offset is the distance
    to the vertex and the tangent turns with the direction from it; the preview spreads the turn, the plant's step
    curvature carries it exactly."""
    turn = math.radians(30.0)
    points = [(0.0, 0.0), (100.0, 0.0), (100.0 + 100.0 * math.cos(turn), 100.0 * math.sin(turn))]
    road = PolylineRoad(points, closed=False)
    track = road.track()
    assert track.kinks == [(100.0, pytest.approx(turn))]
    # outside (to the right of a left turn), on the bisector's side of the wedge
    s, e, tangent = track.project(100.0 + 0.5, -1.0)
    assert s == 100.0 and e == pytest.approx(-math.hypot(0.5, 1.0))
    assert 0.0 < tangent < turn and tangent == pytest.approx(math.atan2(-1.0, 0.5) + math.pi / 2)
    # inside: the nearest segment's distance
    s, e, tangent = track.project(99.0, 3.0)
    line = shapely.LineString(points)
    assert abs(e) == pytest.approx(line.distance(shapely.Point(99.0, 3.0))) and tangent in (0.0, pytest.approx(turn))
    # the plant: steps of 0.25 m turn by the kink once, in the step that crosses it
    steps = np.arange(0.0, 150.0, 0.25)
    total = sum(road.step_curvature(a, a + 0.25) * 0.25 for a in steps)
    assert total == pytest.approx(turn, rel=1e-12)
    assert road.step_curvature(100.0, 100.25) == 0.0  # at the vertex itself the kink is behind
    vectorised = road.step_curvatures(steps, steps + 0.25)
    assert np.allclose(vectorised, [road.step_curvature(a, a + 0.25) for a in steps], rtol=0, atol=1e-15)
    # the preview: the turn spread over a window, its integral the kink's turn
    fine = np.arange(80.0, 120.0, 0.001)
    assert np.sum(road.curvature_at(fine)) * 0.001 == pytest.approx(turn, rel=1e-3)
    assert road.curvature_at(50.0) == 0.0 and road.curvature_at(150.0) == 0.0


def test_a_loop_counts_its_kinks_once_a_lap():
    square = PolylineTrack([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)], closed=True)
    assert len(square.kinks) == 4 and all(t == pytest.approx(math.pi / 2) for _, t in square.kinks)
    assert square.turn_between(-0.1, 40.1) == pytest.approx(5 * math.pi / 2)  # (-0.1, 40.1]: the start vertex twice
    assert square.turn_between(0.0, 40.0) == pytest.approx(4 * math.pi / 2)
    assert square.turn_between(0.0, 80.0) == pytest.approx(8 * math.pi / 2)
    assert square.turn_between(5.0, 9.0) == 0.0


def test_pose_and_projection_round_trip():
    """project(pose_at(s, e)) = (s, e): exactly, except within |e| x the vertex's turn of a vertex, where the
    neighbouring segment's chord is as near (the arc length moves by at most that, the offset by its square)."""
    track = PolylineTrack(_straight_into_arc(), closed=False)
    turn = 1.0 / 100.0  # the arc's vertices turn by 1 m / R
    for s in np.linspace(1.0, track.length_m - 1.0, 97):
        for lateral in (-0.8, 0.0, 0.3):
            x, y, heading = track.pose_at(s, lateral)
            s2, e2, tangent = track.project(x, y)
            assert abs(s2 - s) <= 1e-9 + abs(lateral) * turn
            assert abs(e2 - lateral) <= 1e-9 + abs(lateral) * turn**2
            assert abs(wrap_angle(tangent - heading)) <= 1e-12 + turn * abs(s2 - s)


def test_bad_tolerance():
    from dobdrive.agent.errors import InputError

    with pytest.raises(InputError, match=r"lane_tolerance_m: must be in \[0, 0.05\] m"):
        PolylineTrack([(0.0, 0.0), (1.0, 0.0)], closed=False, tolerance_m=0.1)
