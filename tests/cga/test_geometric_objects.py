"""Spheres, planes, lines, circles and point pairs against Euclidean truth."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

import cga


def test_dual_sphere_contains_its_surface(rng):
    c = rng.normal(size=(100, 3))
    r = rng.uniform(0.1, 3, size=100)
    u = rng.normal(size=(100, 3))
    on = c + r[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True)
    S = cga.sphere(c, r)
    assert_allclose(cga.scalar_product(cga.up(on), S), 0.0, atol=1e-12)
    center, radius = cga.sphere_center_radius(S)
    assert_allclose(center, c, atol=1e-12)
    assert_allclose(radius, r, atol=1e-12)


def test_sphere_through_four_points(rng):
    pts = rng.normal(size=(200, 4, 3))
    S = cga.sphere_through(pts[:, 0], pts[:, 1], pts[:, 2], pts[:, 3])
    center, radius = cga.sphere_center_radius(S)
    dist = np.linalg.norm(pts - center[:, None, :], axis=-1)
    assert_allclose(dist, np.broadcast_to(radius[:, None], dist.shape), rtol=1e-7)
    assert np.all(radius > 0)


def test_imaginary_sphere_has_negative_radius():
    S = cga.up([1.0, 2.0, 3.0]) + 0.5 * 4.0 * cga.einf  # ρ² = −4
    _, radius = cga.sphere_center_radius(S)
    assert_allclose(radius, -2.0, atol=1e-12)


def test_plane_through_three_points_oriented(rng):
    a, b, c = rng.normal(size=(3, 300, 3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    normal, d = cga.plane_normal_distance(cga.plane_through(a, b, c))
    assert_allclose(normal, n, atol=1e-9)
    assert_allclose(d, np.sum(n * a, axis=1), atol=1e-9)
    # the direct and dual forms agree: undual(direct) ∝ n + d e∞
    dual_form = cga.plane(n, np.sum(n * a, axis=1))
    normal2, d2 = cga.plane_normal_distance(dual_form)
    assert_allclose(normal2, n, atol=1e-12)
    assert_allclose(d2, d, atol=1e-9)


def test_plane_dual_form_contains_its_points(rng):
    n = rng.normal(size=(50, 3))
    d = rng.normal(size=50)
    P = cga.plane(n, d)
    nn = n / np.linalg.norm(n, axis=1, keepdims=True)
    t = rng.normal(size=(50, 3))
    t -= np.sum(t * nn, axis=1, keepdims=True) * nn
    on = nn * d[:, None] + t
    assert_allclose(cga.scalar_product(cga.up(on), P), 0.0, atol=1e-12)


def test_line_direction_and_moment(rng):
    a, b = rng.normal(size=(2, 300, 3))
    d, m = cga.line_direction_moment(cga.line_through(a, b))
    dd = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    assert_allclose(d, dd, atol=1e-12)
    assert_allclose(m, np.cross(a, dd), atol=1e-12)
    # d × m is the point of the line nearest the origin
    nearest = np.cross(d, m)
    assert_allclose(np.sum(nearest * d, axis=1), 0.0, atol=1e-12)
    # a third point on the line lies in it: X ∧ L = 0
    s = rng.normal(size=(300, 1))
    X = cga.up(a + s * (b - a))
    assert_allclose(cga.outer_product(X, cga.line_through(a, b)), 0.0, atol=1e-10)


def test_circle_through_contains_points_of_the_circle(rng):
    a, b, c = rng.normal(size=(3, 100, 3))
    C = cga.circle_through(a, b, c)
    for p in (a, b, c):
        assert_allclose(cga.outer_product(cga.up(p), C), 0.0, atol=1e-10)
    # a point off the plane is not on it
    off = a + 5 * np.cross(b - a, c - a)
    assert np.all(np.abs(cga.outer_product(cga.up(off), C)).max(axis=1) > 1e-6)


def test_point_pair_points(rng):
    a, b = rng.normal(size=(2, 300, 3))
    pts = cga.point_pair_points(cga.point_pair(a, b))
    assert_allclose(pts[:, 0], a, atol=1e-9)
    assert_allclose(pts[:, 1], b, atol=1e-9)


def test_readers_refuse_the_wrong_objects(rng):
    a, b, c = rng.normal(size=(3, 3))
    with pytest.raises(ValueError, match="grade 3"):
        cga.line_direction_moment(cga.plane_through(a, b, c))
    with pytest.raises(ValueError, match="got a plane"):
        cga.sphere_center_radius(cga.plane_through(a, b, c))
    with pytest.raises(ValueError, match="got a sphere"):
        cga.plane_normal_distance(cga.sphere(a, 1.0))
    with pytest.raises(ValueError, match="imaginary"):
        cga.point_pair_points(cga.point_pair(a, b) * 0 + cga.outer_product(cga.E1, cga.E2))
    with pytest.raises(ValueError, match="radius"):
        cga.sphere(a, -1.0)
