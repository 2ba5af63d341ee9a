"""Tier 1: the pinned ellipse (NOTES.md s. 6) and crosswind zones."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from agent.path import CrosswindZone, EllipsePath, StraightPath, wind_force_along

A, B = 500.0, 300.0


def test_perimeter_matches_quadrature():
    ellipse = EllipsePath(A, B)
    expected, _ = quad(lambda t: np.hypot(A * np.sin(t), B * np.cos(t)), 0.0, 2 * np.pi, limit=200)
    assert ellipse.length_m == pytest.approx(expected, rel=1e-12)


def test_start_point_heading_and_direction():
    ellipse = EllipsePath(A, B)
    x, y = ellipse.point_at(np.array([0.0, 1.0]))
    assert_allclose([x[0], y[0]], [A, 0.0], atol=1e-12)
    assert y[1] > 0.0  # counter-clockwise: going north first
    assert ellipse.heading_at(0.0) == pytest.approx(np.pi / 2)


def test_arc_length_is_distance_along_the_curve():
    ellipse = EllipsePath(A, B)
    s = np.linspace(0.0, ellipse.length_m, 200_001)
    x, y = ellipse.point_at(s)
    chord_sum = np.cumsum(np.hypot(np.diff(x), np.diff(y)))
    assert_allclose(chord_sum, s[1:], rtol=1e-8, atol=1e-6)


def test_curvature_is_exact():
    ellipse = EllipsePath(A, B)
    quarter = ellipse.length_m / 4
    assert ellipse.curvature_at(0.0) == pytest.approx(A / B**2, rel=1e-12)
    assert ellipse.curvature_at(quarter) == pytest.approx(B / A**2, rel=1e-9)
    # curvature = d(heading)/ds, by finite differences of the tangent heading
    s = np.linspace(10.0, ellipse.length_m - 10.0, 2000)
    ds = 1e-3
    dheading = np.unwrap(ellipse.heading_at(s + ds)) - np.unwrap(ellipse.heading_at(s - ds))
    dheading = np.mod(dheading + np.pi, 2 * np.pi) - np.pi
    assert_allclose(dheading / (2 * ds), ellipse.curvature_at(s), rtol=1e-5)


def test_wind_zones_and_laps():
    zone = CrosswindZone(400.0, 700.0, 500.0)
    s = np.array([399.9, 400.0, 699.9, 700.0, 400.0 + 2000.0])
    assert_allclose(wind_force_along([zone], s, None), [0, 500, 500, 0, 0])
    assert_allclose(wind_force_along([zone], s, 2000.0), [0, 500, 500, 0, 500])
    with pytest.raises(ValueError, match="end_m"):
        CrosswindZone(10.0, 5.0, 1.0)


def test_straight_path():
    road = StraightPath()
    assert_allclose(road.curvature_at(np.arange(5.0)), 0.0)
    assert not road.closed
