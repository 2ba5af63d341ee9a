"""Tier 1: roads (the pinned ellipse, polylines, the built-in roads) and crosswind zones."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from dobdrive.agent.errors import InputError
from dobdrive.agent.geometry import PolylineTrack
from dobdrive.agent.road import (
    CrosswindZone,
    EllipseRoad,
    LeadInRoad,
    PolylineRoad,
    StraightRoad,
    ZonesAlongRoad,
    check_zones_on_road,
    clothoid_highway_road,
    double_lane_change_offset_m,
    double_lane_change_road,
    wind_force_along,
)

A, B = 500.0, 300.0


def test_perimeter_matches_quadrature():
    ellipse = EllipseRoad(A, B)
    expected, _ = quad(lambda t: np.hypot(A * np.sin(t), B * np.cos(t)), 0.0, 2 * np.pi, limit=200)
    assert ellipse.length_m == pytest.approx(expected, rel=1e-12)


def test_start_point_heading_and_direction():
    ellipse = EllipseRoad(A, B)
    x, y = ellipse.point_at(np.array([0.0, 1.0]))
    assert_allclose([x[0], y[0]], [A, 0.0], atol=1e-12)
    assert y[1] > 0.0  # counter-clockwise: going north first
    assert ellipse.heading_at(0.0) == pytest.approx(np.pi / 2)


def test_arc_length_is_distance_along_the_curve():
    ellipse = EllipseRoad(A, B)
    s = np.linspace(0.0, ellipse.length_m, 200_001)
    x, y = ellipse.point_at(s)
    chord_sum = np.cumsum(np.hypot(np.diff(x), np.diff(y)))
    assert_allclose(chord_sum, s[1:], rtol=1e-8, atol=1e-6)


def test_curvature_is_exact_and_the_scalar_lookup_agrees():
    ellipse = EllipseRoad(A, B)
    quarter = ellipse.length_m / 4
    assert ellipse.curvature_at(np.array([0.0]))[0] == pytest.approx(A / B**2, rel=1e-12)
    assert ellipse.curvature_at(np.array([quarter]))[0] == pytest.approx(B / A**2, rel=1e-9)
    # curvature = d(heading)/ds, by finite differences of the tangent heading
    s = np.linspace(10.0, ellipse.length_m - 10.0, 2000)
    ds = 1e-3
    dheading = np.unwrap(ellipse.heading_at(s + ds)) - np.unwrap(ellipse.heading_at(s - ds))
    dheading = np.mod(dheading + np.pi, 2 * np.pi) - np.pi
    assert_allclose(dheading / (2 * ds), ellipse.curvature_at(s), rtol=1e-5)
    # a float in: the 1 cm table (linear interpolation of a smooth curve: below 1e-9 relative)
    probe = np.random.default_rng(3).uniform(0.0, 3 * ellipse.length_m, 500)
    scalar = np.array([ellipse.curvature_at(float(v)) for v in probe])
    assert isinstance(ellipse.curvature_at(12.3), float)
    assert_allclose(scalar, ellipse.curvature_at(probe), rtol=1e-9)


def test_wind_zones_and_laps():
    zone = CrosswindZone(400.0, 700.0, 500.0)
    s = np.array([399.9, 400.0, 699.9, 700.0, 400.0 + 2000.0])
    assert_allclose(wind_force_along([zone], s, None), [0, 500, 500, 0, 0])
    assert_allclose(wind_force_along([zone], s, 2000.0), [0, 500, 500, 0, 500])
    loop = ZonesAlongRoad([zone], EllipseRoad())
    lap = EllipseRoad().length_m
    assert [loop.force_at(v) for v in (399.9, 400.0, 699.9, 700.0, 450.0 + lap)] == [0, 500, 500, 0, 500]
    with pytest.raises(InputError, match="end_m"):
        CrosswindZone(10.0, 5.0, 1.0)


def test_zones_outside_the_road_are_refused():
    road = EllipseRoad()
    check_zones_on_road([CrosswindZone(400.0, 700.0, 1.0)], road)
    with pytest.raises(InputError, match=r"crosswind\[0\] \(far\)\.start_m: 900000 m lies beyond the loop length"):
        check_zones_on_road([CrosswindZone(900000.0, 900100.0, 1.0, "far")], road)
    with pytest.raises(InputError, match=r"crosswind\[1\]\.end_m: .* beyond the end of the road"):
        check_zones_on_road([CrosswindZone(0.0, 10.0, 1.0), CrosswindZone(10.0, 200.0, 1.0)], StraightRoad(100.0))


def test_straight_road():
    road = StraightRoad()
    assert_allclose(road.curvature_at(np.arange(5.0)), 0.0)
    assert road.curvature_at(3.0) == 0.0
    assert not road.closed


def test_lead_in_road_answers_the_arc_before_the_start():
    road = EllipseRoad()
    lead = LeadInRoad(road, -100.0, 0.01)
    assert lead.curvature_at(-150.0) == 0.01
    assert lead.curvature_at(50.0) == pytest.approx(road.curvature_at(50.0))
    assert_allclose(lead.curvature_at(np.array([-150.0, 50.0])), [0.01, road.curvature_at(50.0)])


def test_polyline_track_of_a_circle_is_exact_with_unequal_segments():
    """The vertex tangent is the circle's through three vertices, also for a short segment beside long ones."""
    radius = 200.0
    angles = np.concatenate([np.linspace(0.0, 1.0, 60), [1.0 + 0.0015], np.linspace(1.0 + 0.006, 2 * np.pi, 400, endpoint=False)])
    track = PolylineTrack(np.column_stack([radius * np.cos(angles), radius * np.sin(angles)]), closed=True)
    exact = np.mod(angles + np.pi / 2 + np.pi, 2 * np.pi) - np.pi
    error = np.angle(np.exp(1j * (track.vertex_tangents() - exact)))
    assert np.max(np.abs(error)) < 1e-6
    s, lateral, tangent = track.project(radius * math.cos(0.5) * 0.99, radius * math.sin(0.5) * 0.99)
    assert lateral == pytest.approx(0.01 * radius, rel=1e-4)  # 2 m inside the circle: to the left


def test_open_polyline_road_ends():
    road = PolylineRoad([(0.0, 0.0), (100.0, 0.0), (200.0, 0.0)], closed=False, origin_m=50.0)
    assert road.length_m == pytest.approx(150.0)
    x, y = road.point_at(np.array([0.0, 150.0]))
    assert_allclose(x, [50.0, 200.0])
    track = road.track()
    s, lateral, _ = track.project(250.0, 1.0)
    assert s == pytest.approx(250.0) and lateral == pytest.approx(1.0)


def test_built_in_roads():
    x = np.array([-100.0, 27.19, 200.0])
    y = double_lane_change_offset_m(x)
    assert abs(y[0]) < 1e-6 and y[2] == pytest.approx(4.05 - 5.7, abs=1e-6)
    dlc = double_lane_change_road()
    assert dlc.length_m > 600.0 and not dlc.closed
    highway = clothoid_highway_road()
    assert 3000.0 < highway.length_m < 3200.0
    kappa = highway.curvature_at(np.linspace(0.0, highway.length_m, 20000))
    assert np.max(np.abs(kappa)) == pytest.approx(1.0 / 500.0, rel=0.02)
    assert np.max(np.abs(np.diff(kappa))) < 1e-4  # continuous curvature: no jump between the pieces
