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
Everything is batched over pairs with no Python loop per pair; pairs are first
rejected by the plane sides (most candidates), then the survivors are compacted.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from service.errors import InvalidInput

__all__ = [
    "TrianglePairIntersections",
    "edge_crossings",
    "edge_lines",
    "intersect_triangle_pairs",
    "triangles_intersect",
]

_NEXT = np.array([1, 2, 0])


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


def _as_triangles(name: str, value) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 3 or array.shape[1:] != (3, 3):
        raise InvalidInput(f"expected `{name}` to have shape (P, 3, 3), got {array.shape}")
    return array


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
    tri = _as_triangles("triangles", triangles)
    d = tri[:, _NEXT] - tri
    return np.concatenate([d, _cross(tri, d)], axis=2)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (cheaper than ``np.cross`` for small batches)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    np.subtract(u1 * v2, u2 * v1, out=out[..., 0])
    np.subtract(u2 * v0, u0 * v2, out=out[..., 1])
    np.subtract(u0 * v1, u1 * v0, out=out[..., 2])
    return out


def _normals(tri: np.ndarray) -> np.ndarray:
    return _cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def _sides(tri: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(P, 3) volumes ``det[e1, e2, v_i − origin]`` = ``n · (v_i − origin)`` (eq. 43)."""
    return np.einsum("pij,pj->pi", tri, normal) - np.einsum("pj,pj->p", origin, normal)[:, None]


def _min3(x: np.ndarray) -> np.ndarray:
    """Minimum over a last axis of length 3 (explicit: numpy's small-axis reduce is slow)."""
    return np.minimum(np.minimum(x[..., 0], x[..., 1]), x[..., 2])


def _max3(x: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(x[..., 0], x[..., 1]), x[..., 2])


def _nonzero3(x: np.ndarray) -> np.ndarray:
    """Any of the three components non-zero, over the last axis."""
    return (x[..., 0] != 0) | (x[..., 1] != 0) | (x[..., 2] != 0)


def _one_side(s: np.ndarray) -> np.ndarray:
    return (_min3(s) > 0) | (_max3(s) < 0)


def _straddle(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per edge ``k → k+1``: crosses the plane (a zero end counts), and the parameter."""
    s0, s1 = s, s[:, _NEXT]
    cross = (((s0 <= 0) & (s1 >= 0)) | ((s0 >= 0) & (s1 <= 0))) & (s0 != s1)
    t = s0 / np.where(cross, s0 - s1, 1.0)
    return cross, t


def _same_sign(w: np.ndarray) -> np.ndarray:
    """Over the last axis (length 3): all >= 0 or all <= 0, and not all zero."""
    return ((_min3(w) >= 0) | (_max3(w) <= 0)) & _nonzero3(w)


def _crossings(tri_a, tri_b, sa, sb):
    """Edge crossings of both triangles with the other's plane, and their validity."""
    la = edge_lines(tri_a)
    lb = edge_lines(tri_b)
    # W[p, i, k] = d_a_i · m_b_k + m_a_i · d_b_k: eq. 43's volume for edge i of A against
    # edge k of B, up to a common sign per row (row i) and per column (column k)
    w = np.einsum("pic,pkc->pik", la[:, :, :3], lb[:, :, 3:])
    w += np.einsum("pic,pkc->pik", la[:, :, 3:], lb[:, :, :3])
    cross_a, ta = _straddle(sa)
    cross_b, tb = _straddle(sb)
    valid_a = cross_a & _same_sign(w)
    valid_b = cross_b & _same_sign(w.transpose(0, 2, 1))
    pa = tri_a + ta[:, :, None] * (tri_a[:, _NEXT] - tri_a)
    pb = tri_b + tb[:, :, None] * (tri_b[:, _NEXT] - tri_b)
    return pa, valid_a, pb, valid_b, cross_a, cross_b, w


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
    tri_a = _as_triangles("tri_a", tri_a)
    tri_b = _as_triangles("tri_b", tri_b)
    na, nb = _normals(tri_a), _normals(tri_b)
    sa = _sides(tri_a, tri_b[:, 0], nb)
    sb = _sides(tri_b, tri_a[:, 0], na)
    pa, valid_a, pb, valid_b, cross_a, cross_b, w = _crossings(tri_a, tri_b, sa, sb)
    return pa, cross_a, valid_a, pb, cross_b, valid_b, w


def _general(tri_a, tri_b, na, nb, sa, sb):
    """Non-coplanar pairs: valid crossings from the reciprocal-product matrix ``W``."""
    pa, valid_a, pb, valid_b, _, _, _ = _crossings(tri_a, tri_b, sa, sb)
    points = np.concatenate([pa, pb], axis=1)  # (P, 6, 3)
    valid = np.concatenate([valid_a, valid_b], axis=1)
    direction = _cross(na, nb)
    along = np.einsum("pkj,pj->pk", points, direction)
    return _extremes(points, valid, along)


def _extremes(points, valid, along):
    """Per row, the valid points with the smallest and largest ``along``."""
    hit = valid.any(axis=1)
    lo = np.argmin(np.where(valid, along, np.inf), axis=1)
    hi = np.argmax(np.where(valid, along, -np.inf), axis=1)
    rows = np.arange(points.shape[0])
    segment = np.stack([points[rows, lo], points[rows, hi]], axis=1)
    return hit, segment


def _orient(p, q, x, n):
    """``((q − p) × (x − p)) · n``, broadcast over leading axes."""
    return np.einsum("...j,...j->...", _cross(q - p, x - p), n)


def _inside_coplanar(points, tri, normal):
    """(C, 3) whether each of ``points`` (C, 3, 3) lies in the coplanar ``tri`` (inclusive)."""
    o = _orient(
        tri[:, None, :, :], tri[:, None, _NEXT, :], points[:, :, None, :], normal[:, None, None, :]
    )  # (C, 3 points, 3 edges)
    area = _orient(tri[:, 0], tri[:, 1], tri[:, 2], normal)[:, None, None]
    return _min3(o * area) >= 0


def _coplanar(tri_a, tri_b, na):
    """Coplanar pairs: overlap in the common plane (normal ``na``)."""
    in_b = _inside_coplanar(tri_a, tri_b, na)  # a_i inside B
    in_a = _inside_coplanar(tri_b, tri_a, na)  # b_k inside A
    # edge i of A against edge k of B: proper or touching crossings
    p, q = tri_a[:, :, None, :], tri_a[:, _NEXT][:, :, None, :]
    r, s = tri_b[:, None, :, :], tri_b[:, None, _NEXT, :]
    n4 = na[:, None, None, :]
    o_pq_r, o_pq_s = _orient(p, q, r, n4), _orient(p, q, s, n4)
    o_rs_p, o_rs_q = _orient(r, s, p, n4), _orient(r, s, q, n4)
    crosses = ((o_pq_r * o_pq_s) <= 0) & ((o_rs_p * o_rs_q) <= 0)
    crosses &= (o_rs_p != o_rs_q) & (o_pq_r != o_pq_s)  # collinear: left to the vertex tests
    t = o_rs_p / np.where(crosses, o_rs_p - o_rs_q, 1.0)
    x = p + t[..., None] * (q - p)  # (C, 3, 3, 3)
    c = tri_a.shape[0]
    points = np.concatenate([tri_a, tri_b, x.reshape(c, 9, 3)], axis=1)
    valid = np.concatenate([in_b, in_a, crosses.reshape(c, 9)], axis=1)
    along = np.einsum("pkj,pj->pk", points, tri_a[:, 1] - tri_a[:, 0])
    return _extremes(points, valid, along)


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
    tri_a = _as_triangles("tri_a", tri_a)
    tri_b = _as_triangles("tri_b", tri_b)
    if tri_a.shape != tri_b.shape:
        raise InvalidInput(
            f"expected `tri_a` and `tri_b` to have the same shape, got {tri_a.shape} "
            f"and {tri_b.shape}"
        )
    nb = _normals(tri_b)
    sa = _sides(tri_a, tri_b[:, 0], nb)
    return _decide(tri_a, sa, nb, lambda rows: tri_b[rows])


def _decide(tri_a, sa, nb, tri_b_of) -> TrianglePairIntersections:
    """Staged test: A's vertices against B's plane, then B's against A's, then edges.

    ``tri_a`` (P, 3, 3), ``sa`` (P, 3) the volumes of A's vertices against B's plane,
    ``nb`` (P, 3) B's normals (any positive scale); ``tri_b_of(rows)`` gathers B's
    corners for a subset of the rows (only the pairs that survive stage 1 need them).
    """
    n_pairs = tri_a.shape[0]
    hit = np.zeros(n_pairs, dtype=bool)
    coplanar = np.zeros(n_pairs, dtype=bool)
    segment = np.full((n_pairs, 2, 3), np.nan)
    # stage 1: a_i against plane B (most candidates end here)
    rows = (~_one_side(sa)).nonzero()[0]
    tri_a, tri_b = tri_a.take(rows, axis=0), tri_b_of(rows)
    nb, sa = nb.take(rows, axis=0), sa.take(rows, axis=0)
    # stage 2: b_k against plane A
    na = _normals(tri_a)
    sb = _sides(tri_b, tri_a[:, 0], na)
    live = (~_one_side(sb)).nonzero()[0]
    rows = rows[live]
    tri_a, tri_b, na, nb, sa, sb = (x.take(live, axis=0) for x in (tri_a, tri_b, na, nb, sa, sb))
    if not rows.shape[0]:
        return TrianglePairIntersections(hit, segment, coplanar)
    flat = ~_nonzero3(sa) | ~_nonzero3(sb)
    degenerate = ~_nonzero3(na) | ~_nonzero3(nb)
    general = ~flat & ~degenerate
    if general.any():
        h, seg = _general(
            tri_a[general], tri_b[general], na[general], nb[general], sa[general], sb[general]
        )
        hit[rows[general]], segment[rows[general]] = h, seg
    planar = flat & ~degenerate
    if planar.any():
        h, seg = _coplanar(tri_a[planar], tri_b[planar], na[planar])
        hit[rows[planar]], segment[rows[planar]] = h, seg
        coplanar[rows[planar]] = True
    segment[~hit] = np.nan
    return TrianglePairIntersections(hit, segment, coplanar)


# -- the same staged test on coordinate rows --------------------------------------
#
# The arrays below hold a batch of P triangles as (3 coordinates, 3 corners, P): every
# step is a few whole-row ufunc calls instead of einsum over short axes (5-10x faster
# at a few thousand pairs). The results are bit for bit those of the (P, 3, 3) code
# above: a dot product is summed as einsum sums a contiguous axis of length 3,
# ``(x0 y0 + x2 y2) + x1 y1``, and every other operation is the same.


def _dot_rows(x, y):
    """``x · y`` over the leading (coordinate) axis, in einsum's order of additions."""
    out = x[0] * y[0]
    out += x[2] * y[2]
    out += x[1] * y[1]
    return out


def _cross_rows(u, v):
    """Cross product over the leading (coordinate) axis."""
    return np.stack(
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    )


def _min_rows(x):
    return np.minimum(np.minimum(x[0], x[1]), x[2])


def _max_rows(x):
    return np.maximum(np.maximum(x[0], x[1]), x[2])


def _one_side_rows(s):
    return (_min_rows(s) > 0) | (_max_rows(s) < 0)


def _nonzero_rows(x):
    return (x[0] != 0) | (x[1] != 0) | (x[2] != 0)


def _same_sign_rows(w):
    return ((_min_rows(w) >= 0) | (_max_rows(w) <= 0)) & _nonzero_rows(w)


def _straddle_rows(s):
    s1 = s[_NEXT]
    cross = (((s <= 0) & (s1 >= 0)) | ((s >= 0) & (s1 <= 0))) & (s != s1)
    return cross, s / np.where(cross, s - s1, 1.0)


def _general_rows(a, b, na, nb, sa, sb):
    """:func:`_general` on coordinate rows: ``hit`` (g,), ``segment`` (g, 2, 3) (NaN
    where not ``hit``: the crossings are only formed for the pairs that hit)."""
    da, db = a[:, _NEXT] - a, b[:, _NEXT] - b  # edge directions (3, 3 edges, g)
    ma, mb = _cross_rows(a, da), _cross_rows(b, db)  # edge moments
    w = _dot_rows(da[:, :, None], mb[:, None, :])  # w[i, k]: A's edge i, B's edge k
    w += _dot_rows(ma[:, :, None], db[:, None, :])
    cross_a, ta = _straddle_rows(sa)
    cross_b, tb = _straddle_rows(sb)
    valid = np.concatenate(
        [cross_a & _same_sign_rows(w.transpose(1, 0, 2)), cross_b & _same_sign_rows(w)]
    )
    hit = valid.any(axis=0)
    segment = np.full((a.shape[2], 2, 3), np.nan)
    rows = hit.nonzero()[0]
    if not rows.shape[0]:
        return hit, segment
    valid = valid.take(rows, axis=1)
    pa = ta.take(rows, axis=1) * da.take(rows, axis=2)
    pa += a.take(rows, axis=2)
    pb = tb.take(rows, axis=1) * db.take(rows, axis=2)
    pb += b.take(rows, axis=2)
    points = np.concatenate([pa, pb], axis=1)  # (3, 6 crossings, h)
    direction = _cross_rows(na.take(rows, axis=1), nb.take(rows, axis=1))
    along = _dot_rows(points, direction[:, None, :])
    lo = np.where(valid, along, np.inf).argmin(axis=0)
    hi = np.where(valid, along, -np.inf).argmax(axis=0)
    h = rows.shape[0]
    flat = points.reshape(3, 6 * h)
    cols = np.arange(h)
    found = np.empty((h, 2, 3))
    found[:, 0] = flat.take(lo * h + cols, axis=1).T
    found[:, 1] = flat.take(hi * h + cols, axis=1).T
    segment[rows] = found
    return hit, segment


def _as_rows(tri):
    """(P, 3, 3) corners to (3 coordinates, 3 corners, P)."""
    return np.ascontiguousarray(tri.transpose(2, 1, 0))


def _as_pairs(rows):
    """(3 coordinates, 3 corners, P) to (P, 3, 3)."""
    return np.ascontiguousarray(rows.transpose(2, 1, 0))


def _decide_rows(a, sa, nb, b_of) -> TrianglePairIntersections:
    """:func:`_decide` on coordinate rows: ``a`` (3, 3, P), ``sa`` (3, P), ``nb`` (3, P),
    ``b_of(rows)`` B's corners (3, 3, m) of a subset of the pairs."""
    n_pairs = a.shape[2]
    hit = np.zeros(n_pairs, dtype=bool)
    coplanar = np.zeros(n_pairs, dtype=bool)
    segment = np.full((n_pairs, 2, 3), np.nan)
    rows = (~_one_side_rows(sa)).nonzero()[0]
    a, b = a.take(rows, axis=2), b_of(rows)
    nb, sa = nb.take(rows, axis=1), sa.take(rows, axis=1)
    na = _cross_rows(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
    sb = _dot_rows(b, na[:, None, :])
    sb -= _dot_rows(a[:, 0], na)
    live = ~_one_side_rows(sb)
    flat = ~_nonzero_rows(sa) | ~_nonzero_rows(sb)
    live &= _nonzero_rows(na) & _nonzero_rows(nb)  # not degenerate
    general = (live & ~flat).nonzero()[0]
    if general.shape[0]:
        h, seg = _general_rows(
            a.take(general, axis=2),
            b.take(general, axis=2),
            *(x.take(general, axis=1) for x in (na, nb, sa, sb)),
        )
        hit[rows[general]], segment[rows[general]] = h, seg
    planar = (live & flat).nonzero()[0]
    if planar.shape[0]:
        h, seg = _coplanar(
            _as_pairs(a.take(planar, axis=2)),
            _as_pairs(b.take(planar, axis=2)),
            np.ascontiguousarray(na.take(planar, axis=1).T),
        )
        hit[rows[planar]], segment[rows[planar]] = h, seg
        coplanar[rows[planar]] = True
    segment[~hit] = np.nan
    return TrianglePairIntersections(hit, segment, coplanar)


def _intersect_rows(a, rows_b, faces, normals_b, offsets_b) -> TrianglePairIntersections:
    """:func:`triangles_intersect` with B's triangles, normals and offsets already on
    coordinate rows: ``a`` (3, 3, P) A's corners per pair, ``rows_b`` (3, 3, Fb) all of
    B's corners, ``faces`` (P,) B's triangle per pair, ``normals_b`` (3, Fb) unit,
    ``offsets_b`` (Fb,)."""
    nb = normals_b.take(faces, axis=1)
    sa = _dot_rows(a, nb[:, None, :])
    sa -= offsets_b.take(faces)
    return _decide_rows(a, sa, nb, lambda rows: rows_b.take(faces.take(rows), axis=2))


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
    faces_b = np.asarray(faces_b)
    fb = pairs[:, 1]
    if normals_b is None:
        tri_a = va.take(np.asarray(faces_a).take(pairs[:, 0], axis=0), axis=0)
        tri_b = vb.take(faces_b.take(fb, axis=0), axis=0)
        return intersect_triangle_pairs(tri_a, tri_b)
    a = _as_rows(va.take(np.asarray(faces_a).take(pairs[:, 0], axis=0), axis=0))

    def b_of(rows):
        return _as_rows(vb.take(faces_b.take(fb.take(rows), axis=0), axis=0))

    nb = np.ascontiguousarray(np.asarray(normals_b, dtype=np.float64).take(fb, axis=0).T)
    sa = _dot_rows(a, nb[:, None, :])
    sa -= np.asarray(offsets_b, dtype=np.float64).take(fb)
    return _decide_rows(a, sa, nb, b_of)
