"""Narrow phase: exact triangle–triangle intersection by CGA sign tests (eqs. 22–26, 34–43).

Two triangles ``A = a0 a1 a2`` and ``B = b0 b1 b2`` (the paper's Fig. 6) intersect when
an edge of one crosses the other: the edge line ``L = a_i ∧ a_j ∧ e∞`` (eqs. 23–25)
meets the plane ``P_B = b0 ∧ b1 ∧ b2 ∧ e∞`` (eq. 26) in a flat point (the meet of
eq. 40), which must lie between the edge's end points and inside the triangle.

Closed forms (each derived from the algebra and tested against :func:`cga.meet` in
``tests/service/collision/test_collision_narrowphase.py``):

* **Side of a plane** (eq. 43): ``s = (b1−b0) ∧ (b2−b0) ∧ (a_i−b0)`` as an e123
  coefficient, i.e. ``det[b1−b0, b2−b0, a_i−b0]``. The edge ``a_i a_j`` straddles
  ``P_B`` when ``s_i`` and ``s_j`` differ in sign (a zero is an end point on the plane);
  the flat point of the meet ``P_B ∨ L`` is ``a_i + t (a_j − a_i)`` with
  ``t = s_i / (s_i − s_j)``.
* **Inside the triangle**: the flat point lies inside ``B`` when the three volumes
  ``(b_k − a_i) ∧ (b_{k+1} − a_i) ∧ (a_j − a_i)`` agree in sign (eq. 43 again). Each is
  the e∞ coefficient of the meet of two lines, the edge line of ``A`` and the edge line
  ``b_k ∧ b_{k+1} ∧ e∞`` of ``B`` (eqs. 37–39; see DESIGN §6 on eq. 39: the coefficient,
  not ``B²``, carries the information); in Plücker coordinates ``(d, m = p × d)`` it is
  the reciprocal product ``d_1 · m_2 + d_2 · m_1``. One ``(3, 3)`` matrix ``W`` of these
  products serves both directions: row ``i`` (edge ``i`` of A against the three edge
  lines of B) decides whether A's edge ``i`` passes through B, column ``k`` whether B's
  edge ``k`` passes through A.
* **Segment**: for triangles that are not coplanar, ``A ∩ B`` is a segment on the
  line ``P_A ∩ P_B`` whose end points are among the (at most six) valid crossings; the
  pair intersects exactly when one crossing is valid. The reported end points are
  the two valid crossings that lie furthest apart along ``n_A × n_B``.
* **Coplanar** pairs (all three ``s`` zero, on either side) get a separate 2D test in
  the common plane: edge–edge crossings and vertices inside the other triangle
  (orientations ``((q − p) × (x − p)) · n_A``). Their segment is the extent of the
  overlap polygon along ``a1 − a0`` (two of its vertices).

Touching counts as intersecting (all tests are inclusive), as in python-fcl's SAT.

The test is one compiled loop over the candidate pairs (:data:`service.jit.kernel`).
A pair stops at the first stage that decides it: A's vertices all on one side of B's
plane (most candidates end here, after three dot products), then B's vertices on one
side of A's plane, then a degenerate (zero-area) triangle; only the pairs left form
the edge lines, ``W`` and the segment, or the coplanar test. Vectors are tuples of
three floats; a dot product is summed ``(x0 y0 + x2 y2) + x1 y1``, the order of
numpy's einsum over a contiguous axis of length 3, so the kernel and array code
agree bit for bit on the same formula. Among
equally extreme crossings the segment takes the first one in the order A's edges,
B's edges (coplanar: A's vertices, B's vertices, then the edge pairs ``(i, k)``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from service.errors import InvalidInput
from service.jit import kernel

__all__ = [
    "TrianglePairIntersections",
    "edge_crossings",
    "edge_lines",
    "intersect_triangle_pairs",
    "triangles_intersect",
]


class TrianglePairIntersections(NamedTuple):
    """Result of :func:`intersect_triangle_pairs`.

    Attributes
    ----------
    hit : (P,) bool
        The two triangles intersect (touching included).
    segment : (P, 2, 3) float64
        End points of the intersection segment ``[start, end]`` (rows where ``hit``;
        NaN elsewhere). Both lie on both triangles' planes; they coincide for a
        single touching point.
    coplanar : (P,) bool
        The pair was decided by the coplanar (2D) test.
    """

    hit: np.ndarray
    segment: np.ndarray
    coplanar: np.ndarray


# -- vectors as (x, y, z) tuples, triangles as three of them -----------------------


@kernel
def _sub(u, v):
    return (u[0] - v[0], u[1] - v[1], u[2] - v[2])


@kernel
def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


@kernel
def _dot(u, v):
    """``u · v`` summed ``(u0 v0 + u2 v2) + u1 v1`` (einsum's order)."""
    return (u[0] * v[0] + u[2] * v[2]) + u[1] * v[1]


@kernel
def _nonzero(u):
    return (u[0] != 0) | (u[1] != 0) | (u[2] != 0)


@kernel
def _one_side(s):
    """All three volumes strictly positive or all strictly negative."""
    return (s[0] > 0 and s[1] > 0 and s[2] > 0) or (s[0] < 0 and s[1] < 0 and s[2] < 0)


@kernel
def _same_sign(w):
    """All three ``>= 0`` or all ``<= 0``, and not all zero."""
    agree = ((w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0)) | ((w[0] <= 0) & (w[1] <= 0) & (w[2] <= 0))
    return agree & _nonzero(w)


@kernel
def _corners(rows, j):
    """Triangle ``j`` of coordinate rows ``(3 coordinates, 3 corners, n)``."""
    return (
        (rows[0, 0, j], rows[1, 0, j], rows[2, 0, j]),
        (rows[0, 1, j], rows[1, 1, j], rows[2, 1, j]),
        (rows[0, 2, j], rows[1, 2, j], rows[2, 2, j]),
    )


@kernel
def _normal(t):
    """``(t1 − t0) × (t2 − t0)``."""
    return _cross(_sub(t[1], t[0]), _sub(t[2], t[0]))


@kernel
def _sides(t, n, offset):
    """Volumes ``n · t_i − offset`` of the three vertices against a plane (eq. 43)."""
    return (_dot(t[0], n) - offset, _dot(t[1], n) - offset, _dot(t[2], n) - offset)


@kernel
def _lines(t):
    """Plücker coordinates of the edge lines ``t_k → t_{k+1}``: directions, moments."""
    d = (_sub(t[1], t[0]), _sub(t[2], t[1]), _sub(t[0], t[2]))
    return d, (_cross(t[0], d[0]), _cross(t[1], d[1]), _cross(t[2], d[2]))


@kernel
def _volume_row(d, m, db, mb):
    """Reciprocal products of one line ``(d, m)`` with B's three edge lines."""
    return (
        _dot(d, mb[0]) + _dot(m, db[0]),
        _dot(d, mb[1]) + _dot(m, db[1]),
        _dot(d, mb[2]) + _dot(m, db[2]),
    )


@kernel
def _straddles(s0, s1):
    """The edge with end volumes ``s0, s1`` reaches the plane (an end on it counts)."""
    return (((s0 <= 0) & (s1 >= 0)) | ((s0 >= 0) & (s1 <= 0))) & (s0 != s1)


@kernel
def _parameter(s0, s1):
    """Parameter ``t`` of the edge's flat point (``s0`` where it does not cross)."""
    return s0 / (s0 - s1 if _straddles(s0, s1) else 1.0)


@kernel
def _store(points, j, x):
    points[j, 0] = x[0]
    points[j, 1] = x[1]
    points[j, 2] = x[2]


@kernel
def _along(p, d, t):
    """``p + t d``."""
    return (t * d[0] + p[0], t * d[1] + p[1], t * d[2] + p[2])


@kernel
def _valid_crossings(ta, tb, sa, sb, crosses, valid):
    """Which edges of both triangles cross the other's plane inside the other triangle.

    ``ta``, ``tb`` the triangles, ``sa`` (``sb``) the volumes of A's (B's) vertices
    against the other's plane. Fills ``crosses`` and ``valid`` (6,) (A's edges, then
    B's); returns ``W`` as three rows (A's edges) and whether any crossing is valid.
    """
    da, ma = _lines(ta)
    db, mb = _lines(tb)
    # W[i][k] = d_a_i · m_b_k + m_a_i · d_b_k: eq. 43's volume for edge i of A against
    # edge k of B, up to a common sign per row (row i) and per column (column k)
    w = (
        _volume_row(da[0], ma[0], db, mb),
        _volume_row(da[1], ma[1], db, mb),
        _volume_row(da[2], ma[2], db, mb),
    )
    found = False
    for k in range(3):
        j = (k + 1) % 3
        cross = _straddles(sa[k], sa[j])
        crosses[k] = cross
        valid[k] = cross & _same_sign(w[k])
        cross = _straddles(sb[k], sb[j])
        crosses[3 + k] = cross
        valid[3 + k] = cross & _same_sign((w[0][k], w[1][k], w[2][k]))
        found = found | valid[k] | valid[3 + k]
    return w, found


@kernel
def _crossing_points(ta, tb, sa, sb, points):
    """Fill ``points`` (6, 3), A's edges then B's: each edge's flat point with the other
    triangle's plane (the meet of eq. 40; meaningful where the edge crosses it)."""
    for k in range(3):
        j = (k + 1) % 3
        _store(points, k, _along(ta[k], _sub(ta[j], ta[k]), _parameter(sa[k], sa[j])))
        _store(points, 3 + k, _along(tb[k], _sub(tb[j], tb[k]), _parameter(sb[k], sb[j])))


@kernel
def _orient(p, q, x, n):
    """``((q − p) × (x − p)) · n``."""
    return _dot(_cross(_sub(q, p), _sub(x, p)), n)


@kernel
def _inside(x, t, n, area):
    """``x`` lies in the coplanar triangle ``t`` (inclusive); ``area`` its orientation."""
    return (
        _orient(t[0], t[1], x, n) * area >= 0
        and _orient(t[1], t[2], x, n) * area >= 0
        and _orient(t[2], t[0], x, n) * area >= 0
    )


@kernel
def _coplanar_points(ta, tb, na, points, valid):
    """Coplanar pair (normal ``na``): the candidate vertices of the overlap polygon.

    Fills ``points`` and ``valid`` (15,): rows 0–2 A's vertices (valid inside B), 3–5
    B's vertices (inside A), ``6 + 3 i + k`` where A's edge ``i`` crosses B's edge ``k``
    (a proper or touching crossing; collinear edges are left to the vertex tests).
    """
    area_a = _orient(ta[0], ta[1], ta[2], na)
    area_b = _orient(tb[0], tb[1], tb[2], na)
    for i in range(3):
        _store(points, i, ta[i])
        valid[i] = _inside(ta[i], tb, na, area_b)
        _store(points, 3 + i, tb[i])
        valid[3 + i] = _inside(tb[i], ta, na, area_a)
    for i in range(3):
        p, q = ta[i], ta[(i + 1) % 3]
        for k in range(3):
            r, s = tb[k], tb[(k + 1) % 3]
            o_pq_r, o_pq_s = _orient(p, q, r, na), _orient(p, q, s, na)
            o_rs_p, o_rs_q = _orient(r, s, p, na), _orient(r, s, q, na)
            cross = o_pq_r * o_pq_s <= 0 and o_rs_p * o_rs_q <= 0
            cross = cross and o_rs_p != o_rs_q and o_pq_r != o_pq_s
            t = o_rs_p / (o_rs_p - o_rs_q if cross else 1.0)
            _store(points, 6 + 3 * i + k, _along(p, _sub(q, p), t))
            valid[6 + 3 * i + k] = cross


@kernel
def _extremes(points, valid, n, direction, segment, row):
    """Write the valid points with the smallest and largest ``points · direction`` to
    ``segment[row]``; False (nothing written) when none of the ``n`` is valid.

    As ``argmin`` / ``argmax`` over the values with invalid points at ``±inf``: the
    first extreme wins, a NaN value beats every number.
    """
    found = False
    lo = hi = 0
    lo_value, hi_value = np.inf, -np.inf
    for j in range(n):
        found = found | valid[j]
        value = _dot((points[j, 0], points[j, 1], points[j, 2]), direction)
        low = value if valid[j] else np.inf
        high = value if valid[j] else -np.inf
        if j == 0 or (lo_value == lo_value and (low < lo_value or low != low)):
            lo, lo_value = j, low
        if j == 0 or (hi_value == hi_value and (high > hi_value or high != high)):
            hi, hi_value = j, high
    if not found:
        return False
    for c in range(3):
        segment[row, 0, c] = points[lo, c]
        segment[row, 1, c] = points[hi, c]
    return True


@kernel
def _decide_pairs(a, rows_b, faces, normals_b, offsets_b):
    """The staged test (see the module notes) of pair ``p``: ``a[:, :, p]`` against B's
    triangle ``faces[p]``. Shapes as :func:`_intersect_rows`; returns hit, segment,
    coplanar."""
    n_pairs = faces.shape[0]
    hit = np.zeros(n_pairs, dtype=np.bool_)
    coplanar = np.zeros(n_pairs, dtype=np.bool_)
    segment = np.full((n_pairs, 2, 3), np.nan)
    points = np.empty((15, 3))
    crosses = np.empty(6, dtype=np.bool_)
    valid = np.empty(15, dtype=np.bool_)
    for p in range(n_pairs):
        f = faces[p]
        nb = (normals_b[0, f], normals_b[1, f], normals_b[2, f])
        ta = _corners(a, p)
        sa = _sides(ta, nb, offsets_b[f])
        if _one_side(sa):  # stage 1: A on one side of B's plane
            continue
        tb = _corners(rows_b, f)
        na = _normal(ta)
        sb = _sides(tb, na, _dot(ta[0], na))
        if _one_side(sb) or not (_nonzero(na) and _nonzero(nb)):  # stage 2, degenerate
            continue
        if _nonzero(sa) and _nonzero(sb):
            if _valid_crossings(ta, tb, sa, sb, crosses, valid)[1]:
                _crossing_points(ta, tb, sa, sb, points)
                hit[p] = _extremes(points, valid, 6, _cross(na, nb), segment, p)
        else:
            coplanar[p] = True
            _coplanar_points(ta, tb, na, points, valid)
            hit[p] = _extremes(points, valid, 15, _sub(ta[1], ta[0]), segment, p)
    return hit, segment, coplanar


@kernel
def _face_planes(rows):
    """Normals ``(t1 − t0) × (t2 − t0)`` (3, n) and offsets ``n · t0`` (n,) of triangles
    on coordinate rows (3, 3, n)."""
    n = rows.shape[2]
    normals = np.empty((3, n))
    offsets = np.empty(n)
    for j in range(n):
        t = _corners(rows, j)
        normal = _normal(t)
        normals[0, j], normals[1, j], normals[2, j] = normal
        offsets[j] = _dot(t[0], normal)
    return normals, offsets


@kernel
def _edge_lines_of(rows):
    """:func:`edge_lines` of triangles on coordinate rows (3, 3, n): (n, 3, 6)."""
    n = rows.shape[2]
    out = np.empty((n, 3, 6))
    for j in range(n):
        d, m = _lines(_corners(rows, j))
        for k in range(3):
            for c in range(3):
                out[j, k, c] = d[k][c]
                out[j, k, 3 + c] = m[k][c]
    return out


@kernel
def _edge_crossings_of(a, b):
    """:func:`edge_crossings` of pairs on coordinate rows (3, 3, n), every pair: points
    (n, 6, 3), crosses and valid (n, 6) (A's edges, then B's), volumes (n, 3, 3)."""
    n = a.shape[2]
    points = np.empty((n, 6, 3))
    crosses = np.empty((n, 6), dtype=np.bool_)
    valid = np.empty((n, 6), dtype=np.bool_)
    volumes = np.empty((n, 3, 3))
    for p in range(n):
        ta, tb = _corners(a, p), _corners(b, p)
        na, nb = _normal(ta), _normal(tb)
        sa = _sides(ta, nb, _dot(tb[0], nb))
        sb = _sides(tb, na, _dot(ta[0], na))
        w = _valid_crossings(ta, tb, sa, sb, crosses[p], valid[p])[0]
        _crossing_points(ta, tb, sa, sb, points[p])
        for i in range(3):
            for k in range(3):
                volumes[p, i, k] = w[i][k]
    return points, crosses, valid, volumes


# -- Python entry points: validate, convert to contiguous rows, run a kernel -------


def _as_triangles(name: str, value) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 3 or array.shape[1:] != (3, 3):
        raise InvalidInput(f"expected `{name}` to have shape (P, 3, 3), got {array.shape}")
    return array


def _as_rows(tri):
    """(P, 3, 3) corners to (3 coordinates, 3 corners, P)."""
    return np.ascontiguousarray(tri.transpose(2, 1, 0))


def _pair_arrays(tri_a, tri_b):
    tri_a = _as_triangles("tri_a", tri_a)
    tri_b = _as_triangles("tri_b", tri_b)
    if tri_a.shape != tri_b.shape:
        raise InvalidInput(
            f"expected `tri_a` and `tri_b` to have the same shape, got {tri_a.shape} "
            f"and {tri_b.shape}"
        )
    return _as_rows(tri_a), _as_rows(tri_b)


def edge_lines(triangles) -> np.ndarray:
    """Plücker coordinates of the three edge lines of each triangle (eqs. 23–25).

    Parameters
    ----------
    triangles : (P, 3, 3) float64
        Vertices ``v0, v1, v2``.

    Returns
    -------
    (P, 3, 6) float64
        For edge ``k`` (``v_k → v_{k+1}``, cyclic): ``[d, m]`` with direction
        ``d = v_{k+1} − v_k`` and moment ``m = v_k × d``. Up to scale these are the
        e∞-free and e∞ parts of the line ``V_k ∧ V_{k+1} ∧ e∞``.
    """
    return _edge_lines_of(_as_rows(_as_triangles("triangles", triangles)))


def edge_crossings(tri_a, tri_b):
    """Where the edges of each triangle cross the other's plane (the meet of eq. 40).

    The closed form used by :func:`intersect_triangle_pairs` for non-coplanar pairs,
    exposed for tests and diagnostics.

    Parameters
    ----------
    tri_a, tri_b : (P, 3, 3) float64

    Returns
    -------
    points_a : (P, 3, 3) float64
        Flat point of edge ``k`` of A (``a_k → a_{k+1}``) with B's plane (meaningful
        where ``crosses_a``).
    crosses_a : (P, 3) bool
        The edge segment reaches B's plane (end points on opposite sides or one on it).
    valid_a : (P, 3) bool
        ``crosses_a`` and the flat point lies inside B (boundary included).
    points_b, crosses_b, valid_b
        The same for B's edges against A's plane.
    volumes : (P, 3, 3) float64
        ``W[i, k]``: the reciprocal product of A's edge line ``i`` and B's edge line
        ``k`` (eq. 43's volume ``(b_k − a_i) ∧ (b_{k+1} − a_i) ∧ (a_{i+1} − a_i)``).
    """
    a, b = _pair_arrays(tri_a, tri_b)
    points, crosses, valid, volumes = _edge_crossings_of(a, b)
    return (
        points[:, :3], crosses[:, :3], valid[:, :3],
        points[:, 3:], crosses[:, 3:], valid[:, 3:],
        volumes,
    )  # fmt: skip


def _intersect_rows(a, rows_b, faces, normals_b, offsets_b) -> TrianglePairIntersections:
    """The staged test of each pair, with B's triangles, normals and offsets given per
    triangle of B on coordinate rows.

    Parameters
    ----------
    a : (3, 3, P) float64
        A's corners per pair (coordinate, corner, pair).
    rows_b : (3, 3, Fb) float64
        All of B's corners.
    faces : (P,) int64
        B's triangle of each pair.
    normals_b : (3, Fb) float64
        B's normals along ``(b1 − b0) × (b2 − b0)``, any positive scale (unit, say).
    offsets_b : (Fb,) float64
        ``n · b0`` with those normals.

    Returns
    -------
    TrianglePairIntersections
    """
    a, rows_b, normals_b, offsets_b = (
        np.ascontiguousarray(x, dtype=np.float64) for x in (a, rows_b, normals_b, offsets_b)
    )
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    n_faces = offsets_b.shape[0] if offsets_b.ndim == 1 else -1
    if (
        faces.ndim != 1
        or a.shape != (3, 3, faces.shape[0])
        or rows_b.shape != (3, 3, n_faces)
        or normals_b.shape != (3, n_faces)
    ):
        raise InvalidInput(
            "expected corners (3, 3, P), faces (P,), B's corners (3, 3, Fb), normals "
            f"(3, Fb) and offsets (Fb,), got {a.shape}, {faces.shape}, {rows_b.shape}, "
            f"{normals_b.shape} and {offsets_b.shape}"
        )
    if faces.shape[0] and (faces.min() < 0 or faces.max() >= n_faces):
        raise InvalidInput(f"expected `faces` in [0, {n_faces}), got {faces.min()}..{faces.max()}")
    return TrianglePairIntersections(*_decide_pairs(a, rows_b, faces, normals_b, offsets_b))


def intersect_triangle_pairs(tri_a, tri_b) -> TrianglePairIntersections:
    """Exact intersection of triangle pairs, batched (see the module notes).

    Parameters
    ----------
    tri_a, tri_b : (P, 3, 3) float64
        Pair ``p`` is ``tri_a[p]`` (vertices in rows) against ``tri_b[p]``, both in one
        frame. Degenerate (zero-area) triangles never intersect.

    Returns
    -------
    TrianglePairIntersections
    """
    a, b = _pair_arrays(tri_a, tri_b)
    normals, offsets = _face_planes(b)
    return _intersect_rows(a, b, np.arange(b.shape[2]), normals, offsets)


def triangles_intersect(
    vertices_a, faces_a, vertices_b, faces_b, pairs, *, normals_b=None, offsets_b=None
) -> TrianglePairIntersections:
    """:func:`intersect_triangle_pairs` for index pairs into two meshes.

    Parameters
    ----------
    vertices_a : (Va, 3) float64
    faces_a : (Fa, 3) int64
    vertices_b : (Vb, 3) float64
        In the same frame as ``vertices_a``.
    faces_b : (Fb, 3) int64
    pairs : (P, 2) int64
        ``(face of A, face of B)``.
    normals_b : (Fb, 3) float64, optional
        B's face normals along ``(b1 − b0) × (b2 − b0)`` (unit, say), with
        ``offsets_b`` (Fb,) ``n · b0``: stage 1 then reads them instead of computing
        them (an object's are precomputed). Without them, the same as
        :func:`intersect_triangle_pairs` on the gathered corners.

    Returns
    -------
    TrianglePairIntersections
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    va = np.asarray(vertices_a, dtype=np.float64)
    vb = np.asarray(vertices_b, dtype=np.float64)
    fb = pairs[:, 1]
    tri_a = va.take(np.asarray(faces_a).take(pairs[:, 0], axis=0), axis=0)
    tri_b = vb.take(np.asarray(faces_b).take(fb, axis=0), axis=0)
    if normals_b is None:
        return intersect_triangle_pairs(tri_a, tri_b)
    normals = np.asarray(normals_b, dtype=np.float64)
    if normals.ndim != 2 or normals.shape[1] != 3:
        raise InvalidInput(f"expected `normals_b` to have shape (Fb, 3), got {normals.shape}")
    a, b = _pair_arrays(tri_a, tri_b)
    offsets = np.asarray(offsets_b, dtype=np.float64).take(fb)
    return _intersect_rows(a, b, np.arange(fb.shape[0]), normals.take(fb, axis=0).T, offsets)
