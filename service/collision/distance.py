"""Distances from points to a triangle mesh, signed by angle-weighted pseudo-normals.

* :func:`closest_points_on_triangles`: the closest point of a triangle to a point,
  batched, with the feature (face, edge or vertex) it lies on (Ericson, *Real-Time
  Collision Detection*, 5.1.5: Voronoi regions from six dot products).
* :func:`nearest_surface_points`: nearest triangle of a mesh for many points, by a
  branch-and-bound over the mesh's :class:`~service.collision.spheres.SphereTree`, level
  by level for all points at once. A node is dropped when its sphere's lower bound
  ``|p − c| − r`` exceeds the point's best upper bound ``min |p − c'| + r'`` so far (any
  triangle below a node lies inside its sphere, so both bounds are valid); at the
  leaves the exact point–triangle distances decide. Exact: ties aside, it returns the
  same triangle as a brute-force search.
* :func:`signed_distances`: sign from the angle-weighted pseudo-normal of the closest
  feature (Bærentzen & Aanæs, "Signed distance computation using the angle weighted
  pseudonormal", IEEE TVCG 2005): face normal on a face, the sum of the two adjacent
  face normals on an edge, the incident face normals weighted by their angles at a
  vertex. ``(p − closest) · pseudo_normal < 0`` means inside; this is exact for
  watertight, consistently wound meshes. For open meshes the sign only says on which
  side of the nearest piece of surface the point is.

Per-object tables (triangle corners, the ``(F, 7, 3)`` pseudo-normal table, the
padded leaf table) are computed once per :class:`~service.objects.ObjectModel` and
cached (weakly keyed by the object).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from service.collision.narrowphase import _cross
from service.collision.spheres import SphereTree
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
    n_rows = p.shape[0]
    e = v[:, _NEXT] - v
    w = p[:, None, :] - v
    ee = np.einsum("nkj,nkj->nk", e, e)
    t = np.einsum("nkj,nkj->nk", w, e) / np.where(ee > 0, ee, 1.0)
    np.clip(t, 0.0, 1.0, out=t)
    q = v + t[:, :, None] * e
    dq = p[:, None, :] - q
    d2 = np.einsum("nkj,nkj->nk", dq, dq)
    # argmin over the three edges, explicitly (first one on ties)
    k = np.where(d2[:, 1] < d2[:, 0], 1, 0)
    k = np.where(d2[:, 2] < np.minimum(d2[:, 0], d2[:, 1]), 2, k)
    flat = np.arange(n_rows) * 3 + k
    tk = np.take(t, flat)
    feature = np.where(tk <= 0.0, 1 + k, np.where(tk >= 1.0, 1 + _NEXT[k], 4 + k))
    closest = np.take(q.reshape(-1, 3), flat, axis=0)
    normal = _cross(e[:, 0], -e[:, 2])
    nn = np.einsum("nj,nj->n", normal, normal)
    orient = np.einsum("nkj,nj->nk", _cross(e, w), normal)
    inside = (orient[:, 0] >= 0) & (orient[:, 1] >= 0) & (orient[:, 2] >= 0) & (nn > 0)
    if inside.any():
        lift = np.einsum("nj,nj->n", w[inside, 0], normal[inside]) / nn[inside]
        closest[inside] = p[inside] - lift[:, None] * normal[inside]
        feature[inside] = FACE
    return closest, feature.astype(np.int64)


@dataclass(frozen=True, eq=False)
class SurfaceTables:
    """Per-mesh tables for distance queries (object frame).

    Attributes
    ----------
    triangles : (F, 3, 3) float64
        Corner positions.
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
    """

    triangles: np.ndarray
    pseudo_normals: np.ndarray
    leaf_triangles: np.ndarray
    centers: np.ndarray
    radii: np.ndarray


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
    arrays = (tri, table, leaf, centers, radii)
    for array in arrays:
        array.flags.writeable = False
    return SurfaceTables(*arrays)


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
    return np.flatnonzero(change)


def greedy_upper_bounds(tree: SphereTree, tables: SurfaceTables, points) -> np.ndarray:
    """(N,) exact distance to the triangles of one leaf, found by a greedy descent.

    At every level each point steps into the child whose centre is nearest; the exact
    distance to the reached leaf's triangles is an upper bound of the true one, and
    usually equal to it, which makes the branch and bound prune hard from the root on.
    """
    n = points.shape[0]
    ni = np.zeros(n, dtype=np.int64)
    rows = np.arange(n)
    for _ in range(tree.depth - 1):
        k = int(tree.child_count[ni[0]])
        children = np.take(tree.child_start, ni)[:, None] + np.arange(k)
        diff = points[:, None, :] - np.take(tree.centers, children, axis=0)
        d2 = np.einsum("ijk,ijk->ij", diff, diff)
        ni = np.take(children.ravel(), rows * k + np.argmin(d2, axis=1))
    tris = np.take(tables.leaf_triangles, ni - tree.level_start[-2], axis=0)
    tris = np.where(tris >= 0, tris, tris[:, :1])  # padding repeats the first triangle
    width = tris.shape[1]
    repeated = np.repeat(points, width, axis=0)
    cp, _ = closest_points_on_triangles(repeated, np.take(tables.triangles, tris.ravel(), axis=0))
    diff = repeated - cp
    d2 = np.einsum("ij,ij->i", diff, diff).reshape(n, width)
    best = d2[:, 0]
    for j in range(1, width):
        best = np.minimum(best, d2[:, j])
    return np.sqrt(best) * (1.0 + 1e-12) + 1e-15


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
        Known upper bounds of the distances (from :func:`greedy_upper_bounds`);
        computed if omitted.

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
    qi = np.arange(n, dtype=np.int64)
    ni = np.zeros(n, dtype=np.int64)
    levels = tree.depth
    for level in range(levels):
        diff = np.take(points, qi, axis=0) - np.take(tree.centers, ni, axis=0)
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        r = np.take(tree.radii, ni)
        starts = _group_starts(qi)
        owner = qi[starts]
        best[owner] = np.minimum(best[owner], np.minimum.reduceat(d + r, starts))
        keep = np.flatnonzero(d - r <= np.take(best, qi))
        qi, ni = np.take(qi, keep), np.take(ni, keep)
        if not qi.shape[0]:
            return triangle, closest, distance, feature
        if level + 1 < levels:
            k = int(tree.child_count[ni[0]])
            ni = (np.take(tree.child_start, ni)[:, None] + np.arange(k)).ravel()
            qi = np.repeat(qi, k)
    leaf = ni - tree.level_start[-2]
    tris = np.take(tables.leaf_triangles, leaf, axis=0)
    width = tris.shape[1]
    qi = np.repeat(qi, width)
    tris = tris.ravel()
    real = tris >= 0
    qi, tris = qi[real], tris[real]
    # triangle balls: a tighter bound than the leaf's before the exact distances
    diff = np.take(points, qi, axis=0) - np.take(tables.centers, tris, axis=0)
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    r = np.take(tables.radii, tris)
    starts = _group_starts(qi)
    owner = qi[starts]
    best[owner] = np.minimum(best[owner], np.minimum.reduceat(d + r, starts))
    keep = np.flatnonzero(d - r <= np.take(best, qi))
    qi, tris = np.take(qi, keep), np.take(tris, keep)
    pq = np.take(points, qi, axis=0)
    cp, feat = closest_points_on_triangles(pq, np.take(tables.triangles, tris, axis=0))
    diff = pq - cp
    d2 = np.einsum("ij,ij->i", diff, diff)
    order = np.lexsort((d2, qi))
    first = order[_group_starts(qi[order])]
    owner = qi[first]
    triangle[owner] = tris[first]
    closest[owner] = cp[first]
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
