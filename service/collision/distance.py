"""Distances from points to a triangle mesh, signed by angle-weighted pseudo-normals.

* :func:`closest_points_on_triangles`: the closest point of a triangle to a point,
  batched, with the feature (face, edge or vertex) it lies on (Ericson, *Real-Time
  Collision Detection*, 5.1.5: Voronoi regions from six dot products).
* :func:`nearest_surface_points`: nearest triangle of a mesh for many points, by a
  branch-and-bound over the mesh's :class:`~service.collision.spheres.SphereTree`, one
  depth-first descent per point, nearest child first. A node is dropped when a lower
  bound of the distance to anything below it exceeds the point's current bound (given,
  e.g. the distance to the point's nearest triangle of the previous frame, or a greedy
  descent; tightened at the leaves by ``|p − c| + r`` and by every exact triangle
  distance): ``|p − c| − r`` for a node's sphere, and on the two deepest levels and
  for the triangles the distance to the node's (triangle's) slab-and-disc, its plane
  thickened by its triangles' heights and cut to its reach within the plane, much
  tighter on a smooth surface. Exact: it returns the same triangle as a brute-force
  search (the first nearest in the tree's order on ties), whatever the bounds.
* :func:`signed_distances`: sign from the angle-weighted pseudo-normal of the closest
  feature (Bærentzen & Aanæs, "Signed distance computation using the angle weighted
  pseudonormal", IEEE TVCG 2005): face normal on a face, the sum of the two adjacent
  face normals on an edge, the incident face normals weighted by their angles at a
  vertex. ``(p − closest) · pseudo_normal < 0`` means inside; this is exact for
  watertight, consistently wound meshes. For open meshes the sign only says on which
  side of the nearest piece of surface the point is.

Per-object tables (triangle corners, the ``(F, 7, 3)`` pseudo-normal table, the
padded leaf table, triangle and node slabs: :func:`build_surface_tables`) and their
packed kernel view (:func:`mesh_arrays`) are built once, with the
:class:`~service.objects.ObjectModel` (its ``collision``, see
:func:`service.collision.objects.prepare_collision`), never during a frame. The
searches are compiled loops (:mod:`service.collision.kernels.distance`), one point
at a time; their arithmetic is that of the ``(N, 3)`` formulation, bit for bit, with
three-term dot products summed in einsum's order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from service.collision.kernels import distance as kernels
from service.collision.kernels.padding import GROW, PAD, SLAB_GROW
from service.collision.spheres import SphereTree
from service.errors import InvalidInput

__all__ = [
    "FACE",
    "SignedDistances",
    "SurfaceTables",
    "build_surface_tables",
    "closest_points_on_triangles",
    "greedy_upper_bounds",
    "mesh_arrays",
    "nearest_surface_points",
    "signed_distances",
    "surface_tables",
    "triangle_upper_bounds",
]

#: Feature codes of :func:`closest_points_on_triangles`: 0 face interior, 1–3 vertex
#: ``v0, v1, v2``, 4–6 edge ``v0v1, v1v2, v2v0``.
FACE = 0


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
    p = _points(points)
    v = np.ascontiguousarray(triangles, dtype=np.float64)
    if v.shape != (p.shape[0], 3, 3):
        raise InvalidInput(
            f"expected `triangles` to have shape ({p.shape[0]}, 3, 3), got {v.shape}"
        )
    return kernels.closest_pairs(p, v.reshape(-1, 9))


def _points(points, name: str = "points") -> np.ndarray:
    """``points`` as a contiguous (N, 3) float64 array, or InvalidInput."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInput(f"expected `{name}` to have shape (N, 3), got {p.shape}")
    return p


def _per_point(values, n: int, name: str, dtype) -> np.ndarray:
    """One value per point as a contiguous (n,) array, or InvalidInput."""
    out = np.ascontiguousarray(values, dtype=dtype)
    if out.shape != (n,):
        raise InvalidInput(f"expected `{name}` to have shape ({n},), got {out.shape}")
    return out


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


def build_surface_tables(vertices, faces, face_normals, tree: SphereTree) -> SurfaceTables:
    """The distance tables of a mesh (read-only arrays), built once per mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    face_normals : (F, 3) float64
        Unit normals from the winding.
    tree : SphereTree
        The mesh's sphere tree (its leaves give ``leaf_triangles`` and node slabs).

    Returns
    -------
    SurfaceTables
    """
    tri = vertices[faces]
    table = _pseudo_normals(tri, faces, face_normals, vertices.shape[0])
    counts = tree.leaf_tri_count
    width = int(counts.max())
    slot = np.arange(width)[None, :]
    index = tree.leaf_tri_start[:, None] + np.minimum(slot, counts[:, None] - 1)
    leaf = np.where(slot < counts[:, None], tree.tri_order[index], -1)
    centers = 0.5 * (tri.min(axis=1) + tri.max(axis=1))
    radii = np.linalg.norm(tri - centers[:, None, :], axis=2).max(axis=1)
    centroid = tri.mean(axis=1)
    offset = tri - centroid[:, None, :]
    disc = np.sqrt(np.einsum("fkj,fkj->fk", offset, offset).max(axis=1)) * GROW + PAD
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
        height * SLAB_GROW + PAD,
        *_node_slabs(tri, face_normals, tree),
    )
    for array in arrays:
        array.flags.writeable = False
    return SurfaceTables(*arrays)


def _pseudo_normals(tri, faces, face_normals, n_v: int) -> np.ndarray:
    """(F, 7, 3) unit pseudo-normal of each feature of each face (see SurfaceTables)."""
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
    return np.concatenate([face_normals[:, None, :], vn[faces], en], axis=1)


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
        thickness * SLAB_GROW + pad + PAD,
        disc * SLAB_GROW + pad + PAD,
    )


def surface_tables(obj) -> SurfaceTables:
    """The :class:`SurfaceTables` of an :class:`~service.objects.ObjectModel`, prepared
    with it (``obj.collision.surface``)."""
    return obj.collision.surface


#: The deepest levels whose nodes are tested against their slabs.
_DISTANCE_SLABS = 2


def mesh_arrays(tree: SphereTree, tables: SurfaceTables) -> kernels.MeshArrays:
    """The kernels' view of a mesh: its tree and tables packed in a few read-only
    arrays (:class:`~service.collision.kernels.distance.MeshArrays`). Built anew on
    each call: an object's is prepared with it (``obj.collision.mesh``)."""
    ls = tree.level_start
    nodes = np.concatenate(
        [
            tree.centers,
            tree.radii[:, None],
            tables.node_normal_columns.T,
            tables.node_thickness[:, None],
            tables.node_disc[:, None],
        ],
        axis=1,
    )
    faces = np.concatenate(
        [
            tables.triangles.reshape(-1, 9),
            tables.centroid_columns.T,
            tables.normal_columns.T,
            tables.thickness[:, None],
            tables.disc_radii[:, None],
        ],
        axis=1,
    )
    layout = [
        ls[max(tree.depth - _DISTANCE_SLABS, 0)],
        ls[-2],
        tree.depth * max(int(tree.child_count.max()), 1) + 1,  # a descent's stack
    ]
    mesh = kernels.MeshArrays(
        nodes=np.ascontiguousarray(nodes, dtype=np.float64),
        links=np.stack([tree.child_start, tree.child_count], axis=1).astype(np.int64),
        faces=np.ascontiguousarray(faces, dtype=np.float64),
        pseudo_normals=np.ascontiguousarray(tables.pseudo_normals, dtype=np.float64),
        leaves=np.ascontiguousarray(tables.leaf_triangles, dtype=np.int64),
        layout=np.array(layout, dtype=np.int64),
    )
    for array in mesh:
        array.flags.writeable = False
    return mesh


def greedy_upper_bounds(tree: SphereTree, tables: SurfaceTables, points) -> np.ndarray:
    """(N,) exact distance to the triangles of one leaf, found by a greedy descent.

    At every level each point steps into the child whose centre is nearest; the exact
    distance to the reached leaf's triangles (padded for rounding) is an upper bound of
    the true one, and usually equal to it, which makes the branch and bound prune hard
    from the root on.

    Parameters
    ----------
    tree : SphereTree
    tables : SurfaceTables
    points : (N, 3) float64
    """
    return kernels.greedy_bounds(*mesh_arrays(tree, tables), _points(points))[0]


def triangle_upper_bounds(tables: SurfaceTables, points, triangles) -> np.ndarray:
    """(N,) distance from each point to a given triangle, padded: an upper bound.

    Any triangle of the mesh gives an upper bound of a point's distance to the mesh;
    the one nearest in an earlier frame usually gives it exactly.

    Parameters
    ----------
    tables : SurfaceTables
    points : (N, 3) float64
    triangles : (N,) int64
        One triangle id per point, in ``0 .. F - 1``.
    """
    p = _points(points)
    tris = _per_point(triangles, p.shape[0], "triangles", np.int64)
    n_tri = tables.triangles.shape[0]
    if tris.shape[0] and (tris.min() < 0 or tris.max() >= n_tri):
        raise InvalidInput(
            f"expected `triangles` to hold ids in [0, {n_tri}), "
            f"got ids from {tris.min()} to {tris.max()}"
        )
    return kernels.triangle_bounds(tables.triangles.reshape(-1, 9), p, tris)


def _search_input(mesh, points, max_distance, upper):
    """Validated arguments ``(*mesh, points, upper, max_distance)`` of the search
    kernels for the packed ``mesh`` (:func:`mesh_arrays`); the greedy bounds where
    ``upper`` is omitted."""
    p = _points(points)
    if upper is None:
        upper = kernels.greedy_bounds(*mesh, p)[0]
    else:
        upper = _per_point(upper, p.shape[0], "upper", np.float64)
    return (*mesh, p, upper, float(max_distance))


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
    mesh = mesh_arrays(tree, tables)
    return kernels.nearest_points(*_search_input(mesh, points, max_distance, upper))


class SignedDistances(NamedTuple):
    """Result of :func:`signed_distances` (object frame).

    Attributes
    ----------
    distance : (N,) float64
        Signed distance, negative inside (inf where farther than ``max_distance``).
    closest : (N, 3) float64
        Closest surface point (NaN where not found).
    triangle : (N,) int64
        Triangle of the closest point (-1 where not found).
    normal : (N, 3) float64
        Unit pseudo-normal of the closest feature (outward for a watertight mesh; zero
        where not found).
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
    inputs = _search_input(obj.collision.mesh, points, max_distance, upper)
    return SignedDistances(*kernels.signed_points(*inputs))
