"""Every predicate against Euclidean truth on 1,000 random cases.

Cases within 1e-6 (in the quantity that decides) of tangency are left out: there the
answer rests on rounding, whichever method gives it.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

import cga

N = 1000
MARGIN = 1e-6


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_line_sphere(rng):
    a, b = rng.normal(size=(2, N, 3))
    c = rng.normal(size=(N, 3))
    r = rng.uniform(0.1, 2.0, N)
    d = _unit(b - a)
    dist = np.linalg.norm(np.cross(c - a, d), axis=1)
    result = cga.line_sphere(cga.line_through(a, b), cga.sphere(c, r))
    keep = np.abs(dist**2 - r**2) > MARGIN
    assert keep.sum() > 0.9 * N
    assert np.array_equal(result.hit[keep], (dist < r)[keep])
    # B² is ρ² − δ² for the normalised inputs
    assert_allclose(cga.scalar_product(result.meet, result.meet), r**2 - dist**2, atol=1e-9)
    # the point pair's points are on both the line and the sphere
    hits = np.flatnonzero(result.hit & keep)
    pts = cga.point_pair_points(result.meet[hits])
    assert_allclose(
        np.linalg.norm(pts - c[hits, None], axis=-1), np.repeat(r[hits, None], 2, 1), atol=1e-9
    )
    assert_allclose(
        np.linalg.norm(np.cross(pts - a[hits, None], d[hits, None]), axis=-1), 0, atol=1e-9
    )
    # direct-form spheres give the same answer
    P = rng.normal(size=(4, 3))
    direct = cga.sphere_through(*P)
    center, radius = cga.sphere_center_radius(direct)
    other = cga.line_sphere(cga.line_through(a, b), direct)
    dist2 = np.linalg.norm(np.cross(center - a, d), axis=1)
    keep2 = np.abs(dist2**2 - radius**2) > MARGIN
    assert np.array_equal(other.hit[keep2], (dist2 < radius)[keep2])


def test_line_sphere_tangent():
    result = cga.line_sphere(
        cga.line_through([2.0, 0, -1], [2.0, 0, 1]), cga.sphere([0, 0, 0], 2.0)
    )
    assert result.hit and result.tangent


def test_sphere_sphere(rng):
    c1, c2 = rng.normal(size=(2, N, 3))
    r1, r2 = rng.uniform(0.1, 1.5, size=(2, N))
    d = np.linalg.norm(c1 - c2, axis=1)
    truth = (d <= r1 + r2) & (d >= np.abs(r1 - r2))
    result = cga.sphere_sphere(cga.sphere(c1, r1), cga.sphere(c2, r2))
    keep = (np.abs(d - (r1 + r2)) > MARGIN) & (np.abs(d - np.abs(r1 - r2)) > MARGIN)
    assert np.array_equal(result.hit[keep], truth[keep])
    assert truth.sum() > 100 and (~truth).sum() > 100


def test_plane_sphere(rng):
    n = _unit(rng.normal(size=(N, 3)))
    off = rng.normal(size=N)
    c = rng.normal(size=(N, 3))
    r = rng.uniform(0.1, 2.0, N)
    dist = np.abs(np.sum(n * c, axis=1) - off)
    result = cga.plane_sphere(cga.plane(n, off), cga.sphere(c, r))
    keep = np.abs(dist - r) > MARGIN
    assert np.array_equal(result.hit[keep], (dist < r)[keep])
    # the direct plane through three points gives the same verdicts
    a = n * off[:, None]
    t1 = _unit(np.cross(n, rng.normal(size=(N, 3))))
    t2 = np.cross(n, t1)
    direct = cga.plane_through(a, a + t1, a + t2)
    assert np.array_equal(cga.plane_sphere(direct, cga.sphere(c, r)).hit[keep], (dist < r)[keep])


def test_line_plane(rng):
    a, b = rng.normal(size=(2, N, 3))
    n = _unit(rng.normal(size=(N, 3)))
    off = rng.normal(size=N)
    d = _unit(b - a)
    sin = np.abs(np.sum(d * n, axis=1))
    # make a tenth of them parallel
    par = np.arange(N) < N // 10
    b[par] = a[par] + np.cross(n[par], rng.normal(size=(par.sum(), 3)))
    d = _unit(b - a)
    sin = np.abs(np.sum(d * n, axis=1))
    result = cga.line_plane(cga.line_through(a, b), cga.plane(n, off))
    assert np.array_equal(result.hit, sin > 1e-6)
    assert result.tangent[par].all()
    # the flat point lies on both
    hits = np.flatnonzero(result.hit)
    s = (off[hits] - np.sum(n[hits] * a[hits], axis=1)) / np.sum(n[hits] * d[hits], axis=1)
    expected = a[hits] + s[:, None] * d[hits]
    flat = result.meet[hits]
    point = cga.down(cga.left_contraction(cga.e0, flat) * -1 + 0 * flat)  # not used
    del point
    # flat point X ∧ e∞ carries the point x on e_i∞ ∝ (x, then weight on e45)
    x = np.stack([flat[:, 8], flat[:, 11], flat[:, 13]], axis=1) / -flat[:, 15:16]
    assert_allclose(x, expected, atol=1e-8)


def test_line_line(rng):
    a, b = rng.normal(size=(2, N, 3))
    d = _unit(b - a)
    kind = rng.integers(0, 3, N)  # 0 skew, 1 crossing, 2 parallel
    p = a + rng.normal(size=(N, 1)) * d  # a point on the first line
    e = _unit(rng.normal(size=(N, 3)))
    c = np.where((kind == 1)[:, None], p - e, rng.normal(size=(N, 3)))
    f = np.where((kind == 2)[:, None], c + d, c + e)
    result = cga.line_line(cga.line_through(a, b), cga.line_through(c, f))
    # Euclidean truth: distance between the lines and their angle
    dd = _unit(f - c)
    cross = np.cross(d, dd)
    sin = np.linalg.norm(cross, axis=1)
    safe = np.where(sin[:, None] > 1e-12, cross / np.maximum(sin, 1e-300)[:, None], 0.0)
    dist = np.abs(np.sum((c - a) * safe, axis=1))
    crossing = (sin > 1e-6) & (dist < 1e-9)
    assert np.array_equal(result.hit, crossing)
    assert np.array_equal(result.tangent, sin**2 <= 1e-12)
    assert crossing.sum() > 250 and result.tangent.sum() > 250
    # the meet's coefficient is ±distance·sin(angle) (eq. 39 erratum)
    coeff = cga.meet(
        cga.line_through(a, b) / np.linalg.norm(b - a, axis=1)[:, None],
        cga.line_through(c, f) / np.linalg.norm(f - c, axis=1)[:, None],
    )
    assert_allclose(cga.scalar_product(coeff, coeff), 0.0, atol=1e-12)  # B² is always 0
    skew = kind == 0
    assert_allclose(np.abs(coeff[skew, 4]), (dist * sin)[skew], atol=1e-9)
    hits = np.flatnonzero(result.hit)
    assert_allclose(cga.down(result.meet[hits]), p[hits], atol=1e-8)


def test_triple_product_is_the_trivector_coefficient(rng):
    a, b, c = rng.normal(size=(3, N, 3))
    wedge = cga.outer_product(cga.outer_product(cga.vectors(a), cga.vectors(b)), cga.vectors(c))
    assert_allclose(cga.triple_product(a, b, c), wedge[:, 16], atol=1e-12)
    assert_allclose(cga.triple_product(a, b, c), np.linalg.det(np.stack([a, b, c], -1)), atol=1e-12)


def test_segment_triangle(rng):
    tri = rng.normal(size=(N, 3, 3))
    p, q = rng.normal(size=(2, N, 3)) * 1.5
    hit, point = cga.segment_triangle(p, q, tri)
    # truth: solve p + s (q − p) = A + u (B − A) + v (C − A)
    A, B, C = tri[:, 0], tri[:, 1], tri[:, 2]
    mat = np.stack([q - p, A - B, A - C], axis=-1)
    s, u, v = np.linalg.solve(mat, (A - p)[..., None])[..., 0].T
    truth = (s >= 0) & (s <= 1) & (u >= 0) & (v >= 0) & (u + v <= 1)
    keep = (
        np.minimum.reduce([np.abs(s), np.abs(1 - s), np.abs(u), np.abs(v), np.abs(1 - u - v)])
        > MARGIN
    )
    assert np.array_equal(hit[keep], truth[keep])
    assert truth.sum() > 20
    expected = p + s[:, None] * (q - p)
    assert_allclose(point[hit & keep], expected[hit & keep], atol=1e-9)


def test_segment_triangle_refuses_bad_shapes():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        cga.segment_triangle([0, 0, 0], [1, 1, 1], np.zeros((3, 2)))


def test_triangle_record(rng):
    v = rng.normal(size=(20, 3, 3))
    T = cga.Triangle.from_vertices(v)
    assert T.points.shape == (20, 3, 32) and T.edges.shape == (20, 3, 32)
    assert_allclose(T.edges[:, 0], cga.line_through(v[:, 0], v[:, 1]), atol=1e-14)
    assert_allclose(T.edges[:, 1], cga.line_through(v[:, 1], v[:, 2]), atol=1e-14)
    assert_allclose(T.edges[:, 2], cga.line_through(v[:, 0], v[:, 2]), atol=1e-14)
    normal, _ = cga.plane_normal_distance(T.plane)
    n = _unit(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]))
    assert_allclose(normal, n, atol=1e-9)
    assert len(T) == 20
