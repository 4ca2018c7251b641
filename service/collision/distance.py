"""Distances from points to a triangle mesh, signed by angle-weighted pseudo-normals.

* :func:`closest_points_on_triangles`: the closest point of a triangle to a point,
  batched, with the feature (face, edge or vertex) it lies on (Ericson, *Real-Time
  Collision Detection*, 5.1.5: Voronoi regions from six dot products).
* :func:`nearest_surface_points`: nearest triangle of a mesh for many points, by a
  branch-and-bound over the mesh's :class:`~service.collision.spheres.SphereTree`, level
  by level for all points at once. A node is dropped when a lower bound of the
  distance to anything below it exceeds the point's upper bound (given, e.g. the
  distance to the point's nearest triangle of the previous frame, or a greedy
  descent; tightened at the leaves by ``|p − c| + r``): ``|p − c| − r`` for a node's
  sphere, and on the two deepest levels and for the triangles the distance to the
  node's (triangle's) slab-and-disc, its plane thickened by its triangles' heights and
  cut to its reach within the plane, much tighter on a smooth surface. At the end the
  exact point–triangle distances decide. Exact: it returns the same triangle as a
  brute-force search (the first nearest in the tree's order on ties), whatever the
  bounds.
* :func:`signed_distances`: sign from the angle-weighted pseudo-normal of the closest
  feature (Bærentzen & Aanæs, "Signed distance computation using the angle weighted
  pseudonormal", IEEE TVCG 2005): face normal on a face, the sum of the two adjacent
  face normals on an edge, the incident face normals weighted by their angles at a
  vertex. ``(p − closest) · pseudo_normal < 0`` means inside; this is exact for
  watertight, consistently wound meshes. For open meshes the sign only says on which
  side of the nearest piece of surface the point is.

Per-object tables (triangle corners, the ``(F, 7, 3)`` pseudo-normal table, the
padded leaf table, triangle and node slabs) are computed once per
:class:`~service.objects.ObjectModel` and cached (weakly keyed by the object). The
kernels work on coordinate rows, ``(3, ..., N)`` arrays, with dot products summed in
einsum's order: the bits of the plain ``(N, 3)`` formulation, several times faster.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from service.collision.narrowphase import _cross_rows, _dot_rows
from service.collision.spheres import _START_NODES, SphereTree, _center_columns
from service.errors import InvalidInput

__all__ = [
    "FACE",
    "SignedDistances",
    "SurfaceTables",
    "closest_points_on_triangles",
    "greedy_upper_bounds",
    "nearest_surface_points",
    "signed_distances",
    "surface_tables",
    "triangle_upper_bounds",
]

#: Feature codes of :func:`closest_points_on_triangles`: 0 face interior, 1–3 vertex
#: ``v0, v1, v2``, 4–6 edge ``v0v1, v1v2, v2v0``.
FACE = 0
_NEXT = np.array([1, 2, 0])


def closest_points_on_triangles(points, triangles) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of each triangle to each point (pairwise, batched).

    Inside the triangle's prism the closest point is the projection onto its plane;
    outside it is the nearest of the three closest points on the edges (each the
    clamped projection onto the edge segment).

    Parameters
    ----------
    points : (N, 3) float64
    triangles : (N, 3, 3) float64
        Vertices ``v0, v1, v2`` in rows.

    Returns
    -------
    closest : (N, 3) float64
    feature : (N,) int64
        0 face interior, 1–3 vertex ``v0, v1, v2``, 4–6 edge ``v0v1, v1v2, v2v0``.
    """
    p = np.asarray(points, dtype=np.float64)
    v = np.asarray(triangles, dtype=np.float64)
    closest, feature = _closest_rows(
        np.ascontiguousarray(p.T), np.ascontiguousarray(v.transpose(2, 1, 0))
    )
    return np.ascontiguousarray(closest.T), feature


def _closest_rows(p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`closest_points_on_triangles` on coordinate rows: ``p`` (3, N), ``v``
    (3 coordinates, 3 corners, N); returns ``closest`` (3, N) and ``feature`` (N,).

    Whole-row ufunc calls instead of einsum over short axes, the dot products summed
    in einsum's order (:func:`~service.collision.narrowphase._dot_rows`): the same
    bits as the (N, 3, 3) formulation.
    """
    n = p.shape[1]
    e = v[:, _NEXT] - v
    w = p[:, None, :] - v
    ee = _dot_rows(e, e)
    t = _dot_rows(w, e)
    t /= np.where(ee > 0, ee, 1.0)
    np.clip(t, 0.0, 1.0, out=t)
    q = t * e
    q += v
    dq = p[:, None, :] - q
    d2 = _dot_rows(dq, dq)
    # argmin over the three edges, explicitly (first one on ties)
    k = (d2[1] < d2[0]).astype(np.int64)
    k[d2[2] < np.minimum(d2[0], d2[1])] = 2
    flat = k * n
    flat += np.arange(n)
    tk = t.take(flat)
    feature = np.where(tk <= 0.0, 1 + k, np.where(tk >= 1.0, 1 + _NEXT[k], 4 + k))
    closest = q.reshape(3, 3 * n).take(flat, axis=1)
    normal = _cross_rows(e[:, 0], -e[:, 2])
    nn = _dot_rows(normal, normal)
    orient = _dot_rows(_cross_rows(e, w), normal[:, None, :])
    inside = ((orient[0] >= 0) & (orient[1] >= 0) & (orient[2] >= 0) & (nn > 0)).nonzero()[0]
    if inside.shape[0]:
        normal = normal.take(inside, axis=1)
        lift = _dot_rows(w[:, 0].take(inside, axis=1), normal) / nn.take(inside)
        closest[:, inside] = p.take(inside, axis=1) - lift * normal
        feature[inside] = FACE
    return closest, feature


@dataclass(frozen=True, eq=False)
class SurfaceTables:
    """Per-mesh tables for distance queries (object frame).

    Attributes
    ----------
    triangles : (F, 3, 3) float64
        Corner positions.
    triangle_rows : (3, 3, F) float64
        The same as (3 coordinates, 3 corners, F).
    pseudo_normals : (F, 7, 3) float64
        Unit pseudo-normal of each feature of each face, indexed by the feature codes of
        :func:`closest_points_on_triangles`: face, vertices ``v0..v2`` (angle-weighted),
        edges ``v0v1, v1v2, v2v0`` (mean of the faces sharing the edge).
    leaf_triangles : (n_leaves, L) int64
        Triangles of each leaf of the tree, padded with -1.
    centers : (F, 3) float64
        Centre of each triangle's bounding box.
    radii : (F,) float64
        Largest distance from that centre to a corner (a ball around the triangle).
    center_columns : (3, F) float64
        ``centers`` as contiguous coordinate rows.
    centroid_columns : (3, F) float64
        Triangle centroids, coordinate rows.
    normal_columns : (3, F) float64
        Unit face normals, coordinate rows.
    disc_radii : (F,) float64
        Largest distance from the centroid to a corner, padded for rounding: the
        triangle lies in the disc of this radius around its centroid in its plane.
    thickness : (F,) float64
        Largest corner height over the plane through the centroid (rounding only).
    node_normal_columns : (3, N) float64
        Per node of the tree, the unit area-weighted mean normal of its triangles
        (zero where they cancel), coordinate rows.
    node_thickness : (N,) float64
        Largest height of a corner below the node over the plane through the node's
        centre with that normal, padded: the node's triangles lie in that slab.
    node_disc : (N,) float64
        Largest distance of such a corner from the centre within that plane, padded.
    """

    triangles: np.ndarray
    triangle_rows: np.ndarray
    pseudo_normals: np.ndarray
    leaf_triangles: np.ndarray
    centers: np.ndarray
    radii: np.ndarray
    center_columns: np.ndarray
    centroid_columns: np.ndarray
    normal_columns: np.ndarray
    disc_radii: np.ndarray
    thickness: np.ndarray
    node_normal_columns: np.ndarray
    node_thickness: np.ndarray
    node_disc: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _build_tables(vertices, faces, face_normals, tree: SphereTree) -> SurfaceTables:
    tri = vertices[faces]
    n_v = vertices.shape[0]
    # angle-weighted vertex normals
    e_next = tri[:, [1, 2, 0]] - tri
    e_prev = tri[:, [2, 0, 1]] - tri
    cos = np.einsum("fkj,fkj->fk", _unit(e_next), _unit(e_prev))
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    weighted = angle[:, :, None] * face_normals[:, None, :]
    vn = np.stack(
        [
            np.bincount(faces.ravel(), weights=weighted[:, :, j].ravel(), minlength=n_v)
            for j in range(3)
        ],
        axis=1,
    )
    vn = _unit(vn)
    # edge pseudo-normals: sum of the normals of all faces on the (undirected) edge
    a, b = faces, faces[:, [1, 2, 0]]
    key = np.minimum(a, b) * n_v + np.maximum(a, b)
    _, edge_id = np.unique(key.ravel(), return_inverse=True)
    summed = np.stack(
        [np.bincount(edge_id, weights=np.repeat(face_normals[:, j], 3)) for j in range(3)], axis=1
    )
    en = _unit(summed)[edge_id].reshape(-1, 3, 3)
    table = np.concatenate([face_normals[:, None, :], vn[faces], en], axis=1)
    counts = tree.leaf_tri_count
    width = int(counts.max())
    slot = np.arange(width)[None, :]
    index = tree.leaf_tri_start[:, None] + np.minimum(slot, counts[:, None] - 1)
    leaf = np.where(slot < counts[:, None], tree.tri_order[index], -1)
    centers = 0.5 * (tri.min(axis=1) + tri.max(axis=1))
    radii = np.linalg.norm(tri - centers[:, None, :], axis=2).max(axis=1)
    centroid = tri.mean(axis=1)
    offset = tri - centroid[:, None, :]
    disc = np.sqrt(np.einsum("fkj,fkj->fk", offset, offset).max(axis=1)) * (1.0 + 1e-12) + 1e-15
    height = np.abs(np.einsum("fkj,fj->fk", offset, face_normals)).max(axis=1)
    arrays = (
        tri,
        np.ascontiguousarray(tri.transpose(2, 1, 0)),
        table,
        leaf,
        centers,
        radii,
        np.ascontiguousarray(centers.T),
        np.ascontiguousarray(centroid.T),
        np.ascontiguousarray(face_normals.T),
        disc,
        height * (1.0 + 1e-9) + 1e-15,
        *_node_slabs(tri, face_normals, tree),
    )
    for array in arrays:
        array.flags.writeable = False
    return SurfaceTables(*arrays)


def _node_slabs(tri: np.ndarray, face_normals: np.ndarray, tree: SphereTree):
    """Per node: mean normal, slab half-thickness and disc radius (see SurfaceTables)."""
    n_nodes, n_leaves = tree.n_nodes, tree.n_leaves
    normals = np.zeros((n_nodes, 3))
    thickness = np.zeros(n_nodes)
    disc = np.zeros(n_nodes)
    corners = tri[tree.tri_order]  # leaf by leaf: every node owns a contiguous run
    area = np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    weighted = face_normals[tree.tri_order] * area[:, None]
    ls = tree.level_start
    for level in range(tree.depth):
        a, b = int(ls[level]), int(ls[level + 1])
        per = n_leaves // (b - a)  # leaves below each node of the level
        starts = tree.leaf_tri_start[::per]
        owner = np.repeat(np.arange(b - a), np.diff(np.append(starts, corners.shape[0])))
        n = np.add.reduceat(weighted, starts, axis=0)
        n = _unit(n)
        offset = corners - tree.centers[a:b][owner][:, None, :]
        height = np.einsum("fkj,fj->fk", offset, n[owner])
        flat = offset - height[:, :, None] * n[owner][:, None, :]
        normals[a:b] = n
        thickness[a:b] = np.maximum.reduceat(np.abs(height).max(axis=1), starts)
        disc[a:b] = np.maximum.reduceat(np.linalg.norm(flat, axis=2).max(axis=1), starts)
    pad = 1e-12 * (tree.radii + 1e-3)
    return (
        np.ascontiguousarray(normals.T),
        thickness * (1.0 + 1e-9) + pad + 1e-15,
        disc * (1.0 + 1e-9) + pad + 1e-15,
    )


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def surface_tables(obj) -> SurfaceTables:
    """The cached :class:`SurfaceTables` of an :class:`~service.objects.ObjectModel`."""
    tables = _CACHE.get(obj)
    if tables is None:
        tables = _build_tables(obj.vertices, obj.faces, obj.face_normals, obj.tree)
        _CACHE[obj] = tables
    return tables


def _group_starts(sorted_ids: np.ndarray) -> np.ndarray:
    change = np.empty(sorted_ids.shape[0], dtype=bool)
    change[:1] = True
    np.not_equal(sorted_ids[1:], sorted_ids[:-1], out=change[1:])
    return change.nonzero()[0]


def greedy_upper_bounds(tree: SphereTree, tables: SurfaceTables, points) -> np.ndarray:
    """(N,) exact distance to the triangles of one leaf, found by a greedy descent.

    At every level each point steps into the child whose centre is nearest; the exact
    distance to the reached leaf's triangles is an upper bound of the true one, and
    usually equal to it, which makes the branch and bound prune hard from the root on.
    """
    return _greedy(tree, tables, np.asarray(points, dtype=np.float64))[0]


def _greedy(tree: SphereTree, tables: SurfaceTables, points: np.ndarray):
    """:func:`greedy_upper_bounds` and the triangle that gives each bound."""
    n = points.shape[0]
    q = np.ascontiguousarray(points.T)
    xyz = _center_columns(tree)
    ni = np.zeros(n, dtype=np.int64)
    rows = np.arange(n)
    for _ in range(tree.depth - 1):
        k = int(tree.child_count[ni[0]])
        children = tree.child_start.take(ni)[:, None] + np.arange(k)
        diff = xyz.take(children, axis=1)
        diff -= q[:, :, None]
        diff *= diff
        d2 = diff[0]
        d2 += diff[1]
        d2 += diff[2]
        ni = children.take(rows * k + np.argmin(d2, axis=1))
    tris = tables.leaf_triangles.take(ni - tree.level_start[-2], axis=0)
    tris = np.where(tris >= 0, tris, tris[:, :1])  # padding repeats the first triangle
    width = tris.shape[1]
    repeated = q.repeat(width, axis=1)
    cp, _ = _closest_rows(repeated, tables.triangle_rows.take(tris.ravel(), axis=2))
    repeated -= cp
    d2 = _dot_rows(repeated, repeated).reshape(n, width)
    pick = np.argmin(d2, axis=1)
    best = d2.take(rows * width + pick)
    return np.sqrt(best) * (1.0 + 1e-12) + 1e-15, tris.take(rows * width + pick)


def triangle_upper_bounds(tables: SurfaceTables, points, triangles) -> np.ndarray:
    """(N,) distance from each point to a given triangle, padded: an upper bound.

    Any triangle of the mesh gives an upper bound of a point's distance to the mesh;
    the one nearest in an earlier frame usually gives it exactly.

    Parameters
    ----------
    tables : SurfaceTables
    points : (N, 3) float64
    triangles : (N,) int64
        One triangle id per point.
    """
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    cp, _ = _closest_rows(p, tables.triangle_rows.take(triangles, axis=2))
    p -= cp
    return np.sqrt(_dot_rows(p, p)) * (1.0 + 1e-12) + 1e-15


def _row_min(x: np.ndarray) -> np.ndarray:
    """Minimum over the (short) last axis of a 2-D array, by halving its width
    (numpy's reduction over a short trailing axis is many times slower)."""
    while x.shape[1] > 1 and x.shape[1] % 2 == 0:
        half = x.shape[1] // 2
        x = np.minimum(x[:, :half], x[:, half:])
    out = x[:, 0].copy()
    for j in range(1, x.shape[1]):
        np.minimum(out, x[:, j], out=out)
    return out


_DISTANCE_SLABS = 2


def _slab_bound(gap, normal, thickness, disc):
    """Squared lower bound of the distances from points to sets that lie in a slab
    ``|n · (x − c)| <= thickness`` within ``disc`` of ``c`` along the plane, and the
    squared distances to ``c``: ``gap = c − p`` (3, m, k) and ``normal`` (3, m, k, unit
    or zero) are consumed, ``thickness`` and ``disc`` are (m, k)."""
    lift = gap[0] * normal[0]
    lift += gap[1] * normal[1]
    lift += gap[2] * normal[2]
    normal *= lift
    gap -= normal
    gap *= gap
    flat = gap[0]
    flat += gap[1]
    flat += gap[2]
    np.abs(lift, out=lift)
    d2 = lift * lift
    d2 += flat
    np.sqrt(flat, out=flat)
    flat -= disc
    np.maximum(flat, 0.0, out=flat)
    lift -= thickness
    np.maximum(lift, 0.0, out=lift)
    lift *= lift
    flat *= flat
    flat += lift
    return flat, d2


def _reach2(best, rows):
    """(m, 1) squared pruning radius of the rows' points: their bound, padded so that
    rounding never drops the nearest triangle (nor one tied with it)."""
    reach = best.take(rows) * (1.0 + 1e-9) + 1e-12
    reach *= reach
    return reach[:, None]


def nearest_surface_points(
    tree: SphereTree, tables: SurfaceTables, points, max_distance: float = np.inf, upper=None
):
    """Nearest triangle of a mesh to each point (branch and bound over ``tree``).

    Parameters
    ----------
    tree : SphereTree
        The mesh's tree, in the frame of ``points``.
    tables : SurfaceTables
        The mesh's tables (:func:`surface_tables`).
    points : (N, 3) float64
    max_distance : float
        Points farther than this from the mesh may be reported as not found.
    upper : (N,) float64, optional
        Known upper bounds of the distances (from :func:`greedy_upper_bounds` or
        :func:`triangle_upper_bounds`); computed if omitted. They only prune: any
        valid bounds give the same answer.

    Returns
    -------
    triangle : (N,) int64
        Nearest triangle, -1 where none within ``max_distance``.
    closest : (N, 3) float64
        Closest surface point (NaN where not found).
    distance : (N,) float64
        Unsigned distance (inf where not found).
    feature : (N,) int64
        Feature code of the closest point (see :func:`closest_points_on_triangles`).
    """
    points = np.asarray(points, dtype=np.float64)
    n = points.shape[0]
    triangle = np.full(n, -1, dtype=np.int64)
    closest = np.full((n, 3), np.nan)
    distance = np.full(n, np.inf)
    feature = np.zeros(n, dtype=np.int64)
    if not n:
        return triangle, closest, distance, feature
    if upper is None:
        upper = greedy_upper_bounds(tree, tables, points)
    best = np.minimum(upper, float(max_distance))
    # level by level from the deepest level with at most 16 nodes, all points at once,
    # in blocks (rows, k) of a point against the k children of a node kept
    q = np.ascontiguousarray(points.T)
    xyz = _center_columns(tree)
    ls, levels = tree.level_start, tree.depth
    level = 0
    while level + 1 < levels and ls[level + 2] - ls[level + 1] <= _START_NODES:
        level += 1
    rows = np.arange(n)
    nodes = np.arange(ls[level], ls[level + 1])[None, :].repeat(n, axis=0)
    slabs = levels - _DISTANCE_SLABS  # the first level tested against the nodes' slabs
    while True:
        k = nodes.shape[1]
        gap = xyz.take(nodes, axis=1)
        gap -= q.take(rows, axis=1)[:, :, None]
        if level >= slabs:  # the node's slab and disc: far tighter than its sphere
            normal = tables.node_normal_columns.take(nodes, axis=1)
            lower, d2 = _slab_bound(
                gap, normal, tables.node_thickness.take(nodes), tables.node_disc.take(nodes)
            )
        else:
            gap *= gap
            d2 = gap[0]
            d2 += gap[1]
            d2 += gap[2]
            lower = None
        r = tree.radii.take(nodes)
        if level + 1 == levels:  # leaves: tighten the bounds by d + r
            np.sqrt(d2, out=d2)
            d2 += r
            np.minimum.at(best, rows, _row_min(d2))
        if lower is None:  # d <= r + best, squared
            r += best.take(rows)[:, None]
            r *= r
            hit = (d2 <= r).ravel().nonzero()[0]
        else:
            hit = (lower <= _reach2(best, rows)).ravel().nonzero()[0]
        if not hit.shape[0]:
            return triangle, closest, distance, feature
        rows, nodes = rows.take(hit // k), nodes.take(hit)
        level += 1
        if level == levels:
            break
        k = int(tree.child_count[nodes[0]])
        nodes = tree.child_start.take(nodes)[:, None] + np.arange(k)
    # the leaves' triangles: the same bound from the disc around the centroid in the
    # triangle's plane (height over the plane, distance to the disc within it), much
    # tighter than the triangle's ball, before the exact distances
    tris = tables.leaf_triangles.take(nodes - ls[-2], axis=0)
    width = tris.shape[1]
    real = tris >= 0
    tris = np.where(real, tris, 0)
    gap = tables.centroid_columns.take(tris, axis=1)
    gap -= q.take(rows, axis=1)[:, :, None]
    lower, _ = _slab_bound(
        gap,
        tables.normal_columns.take(tris, axis=1),
        tables.thickness.take(tris),
        tables.disc_radii.take(tris),
    )
    lower[~real] = np.inf
    hit = (lower <= _reach2(best, rows)).ravel().nonzero()[0]
    qi, tris = rows.take(hit // width), tris.take(hit)
    pq = q.take(qi, axis=1)
    cp, feat = _closest_rows(pq, tables.triangle_rows.take(tris, axis=2))
    pq -= cp
    d2 = _dot_rows(pq, pq)
    order = np.lexsort((d2, qi))
    first = order[_group_starts(qi[order])]
    owner = qi[first]
    triangle[owner] = tris[first]
    closest[owner] = cp[:, first].T
    distance[owner] = np.sqrt(d2[first])
    feature[owner] = feat[first]
    far = distance > max_distance
    triangle[far], distance[far], feature[far] = -1, np.inf, 0
    closest[far] = np.nan
    return triangle, closest, distance, feature


class SignedDistances(NamedTuple):
    """Result of :func:`signed_distances` (object frame).

    Attributes
    ----------
    distance : (N,) float64
        Signed distance, negative inside (inf where farther than ``max_distance``).
    closest : (N, 3) float64
        Closest surface point.
    triangle : (N,) int64
        Triangle of the closest point (-1 where not found).
    normal : (N, 3) float64
        Unit pseudo-normal of the closest feature (outward for a watertight mesh).
    """

    distance: np.ndarray
    closest: np.ndarray
    triangle: np.ndarray
    normal: np.ndarray


def signed_distances(obj, points, max_distance: float = np.inf, upper=None) -> SignedDistances:
    """Signed distance of points (object frame) to an object's surface.

    Parameters
    ----------
    obj : ObjectModel
    points : (N, 3) float64
        In the object's frame.
    max_distance : float
        Points whose unsigned distance exceeds this are reported with ``inf``.
    upper : (N,) float64, optional
        Known upper bounds of the unsigned distances (see :func:`nearest_surface_points`).

    Returns
    -------
    SignedDistances
        Exact for watertight objects (negative inside); for open meshes the sign
        tells the side of the nearest surface piece.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InvalidInput(f"expected `points` to have shape (N, 3), got {points.shape}")
    tables = surface_tables(obj)
    tri, cp, dist, feat = nearest_surface_points(obj.tree, tables, points, max_distance, upper)
    found = tri >= 0
    normal = np.zeros_like(points)
    normal[found] = tables.pseudo_normals[tri[found], feat[found]]
    side = np.einsum("ij,ij->i", points - np.where(found[:, None], cp, 0.0), normal)
    signed = np.where(side < 0, -dist, dist)
    return SignedDistances(signed, cp, tri, normal)
