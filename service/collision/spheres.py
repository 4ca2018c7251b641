"""Layered bounding spheres over triangles (the paper's "layered bounding boxes").

One tree type serves both sides of a collision query:

* an object's tree is built once, on upload (:func:`build_sphere_tree`);
* a hand's tree topology is built once per hand model and its spheres are refit every
  frame from the skinned vertex positions (:class:`SphereTreeRefitter`, or
  :func:`refit_sphere_tree` for a one-off).

Design
------
* **Balanced 2^m-ary tree, all leaves at one depth.** The triangles are ordered by a
  top-down median split of their centroids along the longest axis of each part's
  centroid box (one vectorised sort per binary depth). Binary depth ``d`` splits the
  ordered triangles at ``floor(j * F / 2**d)``, so every part of a depth holds
  ``floor`` or ``ceil`` of ``F / 2**d`` triangles and the parts nest. The leaves are
  the parts of the smallest depth ``D`` with at most ``leaf_size`` triangles each
  (so each holds ``leaf_size // 2`` to ``leaf_size``; default ``leaf_size`` 4). The
  tree keeps every ``m``-th binary depth counted up from ``D``, so each internal node
  has ``branching = 2**m`` children (default 8); only the root may have fewer
  (``2**(D mod m)``).
* **Node order.** Nodes are numbered level by level from the root, within a level in
  triangle order. A node's children are contiguous in the next level
  (``child_start``, ``child_count``, CSR style); a leaf's triangles are contiguous in
  ``tri_order`` (``leaf_tri_start``, ``leaf_tri_count``).
* **Bounds** (one code path for build and refit, so a refit equals a fresh build):

  - leaf: centre = centre of the bounding box of the leaf's vertices, radius = the
    largest distance from that centre to one of those vertices (exact);
  - internal node: centre = centre of the bounding box of all the vertices below it
    (exact, propagated from the children's boxes), radius =
    ``max_j(|c - c_j| + r_j)`` over the *leaves* ``j`` below it. So it contains every
    leaf sphere below it, hence all its triangles, and two leaf spheres overlap only
    if all their ancestors do: traversal finds exactly the overlapping leaf pairs.
    (Bounding the children's spheres instead, ``max_k(|c - c_k| + r_k)``, loosens
    with every level: the root of a unit icosphere of 320 triangles got radius 2.06,
    against 1.31 with this rule.)

  A sphere containing a triangle's three vertices contains the triangle (a ball is
  convex). Radii are exact up to rounding (about 1e-16 relative); there is no padding.
* **Refit cost.** Build precomputes, per leaf, the distinct vertex ids of its
  triangles (a padded ``(W, n_leaves)`` table) and a "compute order" of the nodes in
  which a node's children are one stride apart; a refit is then one gather and a few
  whole-array ufunc calls for the leaves, ten per internal level (on ``n_leaves``
  entries each) and one permutation back to the stored order.
* **Per-frame refit for collisions** (:meth:`SphereTreeRefitter.leaves_and_root`):
  only the leaf spheres and the root, the values :meth:`~SphereTreeRefitter.refit`
  gives them (the root's box is the box of the leaves' boxes; its radius is a maximum
  over the leaves either way), about half the cost of the full refit.
* **One-sided traversal** (:func:`ball_leaf_pairs`): query balls (the hand's triangles)
  stay whole while one tree is descended level by level, all (ball, node) pairs of a
  level at once in ``(rows, children)`` blocks; optionally with slabs on both sides.
* **Traversal** (:func:`overlapping_leaf_pairs`) works on pairs of nodes of the two
  trees, all pairs of one step at once: test, drop the pairs whose spheres are apart,
  keep leaf x leaf pairs, and replace every other pair by the children of its node
  with the larger radius (the other node if that one is a leaf). The first step tests
  the two roots: apart roots return no pairs at once.

Sphere overlap with a margin ``m >= 0``: ``|c_a - c_b| <= r_a + r_b + m``, i.e. the
gap between the spheres is at most ``m``. Tree B is given in its own frame with a
rigid transform into A's frame; only centres move (rigid motion keeps radii).
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass

import numpy as np

from service.collision._layout import (
    binary_depths,
    compute_order,
    leaf_vertex_table,
    median_split_order,
    split_bounds,
)
from service.errors import InvalidInput

__all__ = [
    "SphereLevel",
    "SphereTree",
    "SphereTreeRefitter",
    "ball_leaf_pairs",
    "build_sphere_tree",
    "candidate_triangle_pairs",
    "overlapping_leaf_pairs",
    "refit_sphere_tree",
    "rigid_parts",
    "spheres_overlap",
]

_RIGID_ATOL = 1e-6


@dataclass(frozen=True, eq=False)
class SphereLevel:
    """One level of a :class:`SphereTree` (views into the tree's flat arrays).

    Attributes
    ----------
    centers : (n_l, 3) float64
        Sphere centres.
    radii : (n_l,) float64
        Sphere radii.
    child_start : (n_l,) int64
        Index of each node's first child in the next level (0 on the leaf level).
    child_count : (n_l,) int64
        Number of children (0 on the leaf level).
    """

    centers: np.ndarray
    radii: np.ndarray
    child_start: np.ndarray
    child_count: np.ndarray


@dataclass(frozen=True, eq=False)
class _RefitPlan:
    """Index arrays that turn a refit into a few whole-array numpy calls.

    Refits run in a *compute order* in which the children of node ``p`` of a level
    with ``n`` nodes are nodes ``p, p + n, ..., p + (k - 1) n`` of the next level, so a
    reduction over children is a reduction over the leading axis of a ``(k, n)``
    reshape (fast in numpy, unlike a reduction over a short trailing axis).
    """

    fanout: tuple[int, ...]  # children per node, per internal level
    width: int  # W, the most distinct vertices in one leaf
    leaf_table: np.ndarray  # (W * n_leaves,) int64, layout (W, n_leaves), compute order
    to_storage: np.ndarray  # (N,) int64, compute index of each stored node


@dataclass(frozen=True, eq=False)
class SphereTree:
    """A balanced sphere tree over the triangles of a mesh (see the module notes).

    The flat arrays hold every node, level by level from the root; ``levels`` gives
    per-level views with level-local child indices. Arrays are read-only, so a tree
    can be shared between sessions and threads.

    Attributes
    ----------
    levels : tuple of SphereLevel
        From the root (one node) to the leaves.
    centers : (N, 3) float64
        All sphere centres, root first.
    radii : (N,) float64
        All sphere radii.
    level_start : (L + 1,) int64
        Level ``l`` owns nodes ``level_start[l]:level_start[l + 1]``.
    child_start : (N,) int64
        Global index of each node's first child (0 for leaves).
    child_count : (N,) int64
        Number of children, 0 for leaves.
    leaf_tri_start : (n_leaves,) int64
        Start of each leaf's triangles in ``tri_order``.
    leaf_tri_count : (n_leaves,) int64
        Number of triangles in each leaf (at least 1).
    tri_order : (F,) int64
        Permutation of the triangle ids, leaf by leaf.
    leaf_vertices : (W, n_leaves) int64
        Distinct vertex ids of each leaf's triangles (column per leaf), padded by
        repeating the leaf's first one.
    n_vertices : int
        Number of vertices of the mesh the tree was built for.
    n_triangles : int
        Number of triangles ``F``.
    leaf_size : int
        Largest number of triangles in a leaf.
    branching : int
        Children per internal node (the root may have fewer).
    """

    levels: tuple[SphereLevel, ...]
    centers: np.ndarray
    radii: np.ndarray
    level_start: np.ndarray
    child_start: np.ndarray
    child_count: np.ndarray
    leaf_tri_start: np.ndarray
    leaf_tri_count: np.ndarray
    tri_order: np.ndarray
    leaf_vertices: np.ndarray
    n_vertices: int
    n_triangles: int
    leaf_size: int
    branching: int
    _plan: _RefitPlan = dataclasses.field(repr=False)

    @property
    def depth(self) -> int:
        """Number of levels, root and leaves included."""
        return len(self.levels)

    @property
    def n_leaves(self) -> int:
        """Number of leaves."""
        return int(self.leaf_tri_start.shape[0])

    @property
    def n_nodes(self) -> int:
        """Number of nodes over all levels."""
        return int(self.level_start[-1])

    def leaf_triangles(self, leaf: int) -> np.ndarray:
        """Triangle ids held by one leaf, ``(n,) int64``."""
        start = int(self.leaf_tri_start[leaf])
        return self.tri_order[start : start + int(self.leaf_tri_count[leaf])]


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InvalidInput(f"expected `vertices` to have shape (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InvalidInput(f"expected `faces` to have shape (F, 3), got {faces.shape}")
    if faces.shape[0] == 0:
        raise InvalidInput("expected at least one face, got none")
    if not np.issubdtype(faces.dtype, np.integer):
        raise InvalidInput(f"expected integer `faces`, got dtype {faces.dtype}")
    faces = faces.astype(np.int64, copy=False)
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise InvalidInput(
            f"expected face indices in 0..{vertices.shape[0] - 1}, got {faces.min()}..{faces.max()}"
        )
    if not np.isfinite(vertices).all():
        raise InvalidInput("expected finite `vertices`, got NaN or infinity")
    return vertices, faces


class SphereTreeRefitter:
    """Reusable scratch buffers for refitting one tree topology, frame after frame.

    Keeps the scratch arrays of a refit (the gathered leaf vertices are the largest)
    instead of allocating them every frame. Each :meth:`refit` returns a new,
    independent, read-only :class:`SphereTree`. Not thread-safe: one refitter per
    session (or per thread).

    Parameters
    ----------
    tree : SphereTree
        Supplies the topology; its spheres are not used.
    """

    def __init__(self, tree: SphereTree) -> None:
        plan = tree._plan
        n_leaves, n_nodes = tree.n_leaves, tree.n_nodes
        self.tree = tree
        self._vt = np.empty((3, tree.n_vertices))
        self._points = np.empty((3, plan.width * n_leaves))
        self._d2 = np.empty((plan.width, n_leaves))
        self._lo = np.empty((3, n_nodes))
        self._hi = np.empty((3, n_nodes))
        self._c = np.empty((3, n_nodes))
        self._r = np.empty(n_nodes)
        self._gap = np.empty((3, n_leaves))
        self._dist = np.empty(n_leaves)

    def refit(self, vertices) -> SphereTree:
        """The tree with spheres fitted to new vertex positions.

        Parameters
        ----------
        vertices : (V, 3) float64
            Same vertex count as at build time, finite.

        Returns
        -------
        SphereTree
        """
        tree = self.tree
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (tree.n_vertices, 3):
            raise InvalidInput(
                f"expected `vertices` to have shape ({tree.n_vertices}, 3), got {vertices.shape}"
            )
        self._vt[...] = vertices.T
        self._fit()
        to_storage = tree._plan.to_storage
        radii = self._r.take(to_storage)
        if not np.isfinite(radii[0]):  # NaN or infinity anywhere reaches the root
            raise InvalidInput("expected finite `vertices`, got NaN or infinity")
        centers = self._c.T.take(to_storage, axis=0)
        return _with_spheres(tree, centers, radii)

    def leaves_and_root(self, vertices):
        """Only the leaf spheres and the root sphere, fitted to new vertex positions.

        The same values as :meth:`refit` (the root's box is the box of the leaves'
        boxes, its radius a maximum over the leaves either way) without the levels
        in between. Leaves come in the refitter's *compute order*
        (:attr:`leaf_order` gives the stored leaf index of each).

        Returns
        -------
        leaf_centers : (3, n_leaves) float64
            Coordinate rows (a view of scratch memory, valid until the next call).
        leaf_radii : (n_leaves,) float64
        root_center : (3,) float64
        root_radius : float
        """
        tree = self.tree
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (tree.n_vertices, 3):
            raise InvalidInput(
                f"expected `vertices` to have shape ({tree.n_vertices}, 3), got {vertices.shape}"
            )
        self._vt[...] = vertices.T
        first = self._fit_leaves()
        n = tree.n_leaves
        if tree.depth > 1:
            self._fit_parents(0, 1, first, first + n, n)
        radius = float(self._r[0])
        if not np.isfinite(radius):
            raise InvalidInput("expected finite `vertices`, got NaN or infinity")
        return self._c[:, first:], self._r[first:], self._c[:, 0].copy(), radius

    @property
    def leaf_order(self) -> np.ndarray:
        """(n_leaves,) stored leaf index of each leaf in compute order."""
        plan = self.tree._plan
        first = int(self.tree.level_start[-2])
        order = np.empty(self.tree.n_leaves, dtype=np.int64)
        order[plan.to_storage[first:] - first] = np.arange(self.tree.n_leaves)
        return order

    def _fit_leaves(self) -> int:
        plan = self.tree._plan
        ls = self.tree.level_start
        lo_all, hi_all, c_all, r_all = self._lo, self._hi, self._c, self._r
        first, n, width = int(ls[-2]), self.tree.n_leaves, plan.width
        # leaves: box of the distinct vertices, exact radius around its centre
        self._vt.take(plan.leaf_table, axis=1, out=self._points, mode="clip")
        points = self._points.reshape(3, width, n)
        lo, hi, c, r = lo_all[:, first:], hi_all[:, first:], c_all[:, first:], r_all[first:]
        np.minimum.reduce(points, axis=1, out=lo)
        np.maximum.reduce(points, axis=1, out=hi)
        np.add(lo, hi, out=c)
        np.multiply(c, 0.5, out=c)
        np.subtract(points, c[:, None, :], out=points)
        np.multiply(points, points, out=points)
        d2 = self._d2
        np.add.reduce(points, axis=0, out=d2)
        np.maximum.reduce(d2, axis=0, out=r)
        np.sqrt(r, out=r)
        return first

    def _fit_parents(self, a: int, b: int, cb: int, ce: int, k: int) -> None:
        """Nodes ``a:b`` from their ``k`` children each, nodes ``cb:ce``."""
        n_p = b - a
        lo_all, hi_all, c_all, r_all = self._lo, self._hi, self._c, self._r
        first, n = int(self.tree.level_start[-2]), self.tree.n_leaves
        lo, hi, c, r = lo_all[:, a:b], hi_all[:, a:b], c_all[:, a:b], r_all[a:b]
        np.minimum.reduce(lo_all[:, cb:ce].reshape(3, k, n_p), axis=1, out=lo)
        np.maximum.reduce(hi_all[:, cb:ce].reshape(3, k, n_p), axis=1, out=hi)
        np.add(lo, hi, out=c)
        np.multiply(c, 0.5, out=c)
        below = n // n_p
        gap = self._gap.reshape(3, below, n_p)
        np.subtract(c_all[:, first:].reshape(3, below, n_p), c[:, None, :], out=gap)
        np.multiply(gap, gap, out=gap)
        dist = self._dist.reshape(below, n_p)
        np.add.reduce(gap, axis=0, out=dist)
        np.sqrt(dist, out=dist)
        np.add(dist, r_all[first:].reshape(below, n_p), out=dist)
        np.maximum.reduce(dist, axis=0, out=r)

    def _fit(self) -> None:
        plan = self.tree._plan
        ls = self.tree.level_start
        self._fit_leaves()
        # internal levels, bottom up: box of the children's boxes; the sphere around
        # every leaf sphere below (in compute order the leaves below node q of a level
        # of n nodes are q, q + n, q + 2n, ...: one (3, n_leaves / n, n) reshape)
        for level in range(ls.shape[0] - 3, -1, -1):
            a, b, e = int(ls[level]), int(ls[level + 1]), int(ls[level + 2])
            self._fit_parents(a, b, b, e, plan.fanout[level])


def _with_spheres(tree: SphereTree, centers: np.ndarray, radii: np.ndarray) -> SphereTree:
    _frozen(centers)
    _frozen(radii)
    ls = tree.level_start
    levels = tuple(
        SphereLevel(
            centers[ls[i] : ls[i + 1]], radii[ls[i] : ls[i + 1]], old.child_start, old.child_count
        )
        for i, old in enumerate(tree.levels)
    )
    return dataclasses.replace(tree, levels=levels, centers=centers, radii=radii)


def build_sphere_tree(vertices, faces, *, leaf_size: int = 4, branching: int = 8) -> SphereTree:
    """Build a balanced sphere tree over a triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
        Vertex positions, finite.
    faces : (F, 3) int64
        Triangles as vertex indices, ``F >= 1``.
    leaf_size : int
        Largest number of triangles per leaf, at least 2 (default 4); leaves hold
        ``leaf_size // 2`` to ``leaf_size`` triangles.
    branching : int
        Children per internal node, a power of two from 2 to 64 (default 8).

    Returns
    -------
    SphereTree
        Every node's sphere contains the vertices of all triangles below it.
    """
    vertices, faces = _check_mesh(vertices, faces)
    if isinstance(leaf_size, bool) or not isinstance(leaf_size, int | np.integer) or leaf_size < 2:
        raise InvalidInput(f"expected `leaf_size` to be an integer >= 2, got {leaf_size!r}")
    if (
        isinstance(branching, bool)
        or not isinstance(branching, int | np.integer)
        or not 2 <= branching <= 64
        or branching & (branching - 1)
    ):
        raise InvalidInput(
            f"expected `branching` to be a power of two from 2 to 64, got {branching!r}"
        )
    leaf_size, branching = int(leaf_size), int(branching)
    n_tri = faces.shape[0]
    depths = binary_depths(n_tri, leaf_size, branching)
    tri_order = median_split_order(vertices[faces].mean(axis=1), depths[-1])

    sizes = [1 << d for d in depths]
    level_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n_nodes = int(level_start[-1])
    child_start = np.zeros(n_nodes, dtype=np.int64)
    child_count = np.zeros(n_nodes, dtype=np.int64)
    levels = []
    for level, size in enumerate(sizes):
        a, b = int(level_start[level]), int(level_start[level + 1])
        if level + 1 < len(sizes):
            k = sizes[level + 1] // size
            local = k * np.arange(size, dtype=np.int64)
            child_start[a:b] = level_start[level + 1] + local
            child_count[a:b] = k
        else:
            local = np.zeros(size, dtype=np.int64)
        levels.append(SphereLevel(None, None, _frozen(local), _frozen(child_count[a:b].copy())))
    bounds = split_bounds(n_tri, depths[-1])
    leaf_tri_count = np.diff(bounds)
    table = leaf_vertex_table(faces, tri_order, leaf_tri_count, vertices.shape[0])

    order = compute_order(sizes)
    leaf_table = np.empty_like(table)
    leaf_table[:, order[-1]] = table
    to_storage = np.concatenate([o + level_start[i] for i, o in enumerate(order)])
    plan = _RefitPlan(
        fanout=tuple(sizes[i + 1] // sizes[i] for i in range(len(sizes) - 1)),
        width=int(table.shape[0]),
        leaf_table=_frozen(leaf_table.reshape(-1)),
        to_storage=_frozen(to_storage),
    )
    topology = SphereTree(
        levels=tuple(levels),
        centers=np.empty((0, 3)),
        radii=np.empty(0),
        level_start=_frozen(level_start),
        child_start=_frozen(child_start),
        child_count=_frozen(child_count),
        leaf_tri_start=_frozen(bounds[:-1].copy()),
        leaf_tri_count=_frozen(leaf_tri_count),
        tri_order=_frozen(tri_order),
        leaf_vertices=_frozen(table),
        n_vertices=int(vertices.shape[0]),
        n_triangles=int(n_tri),
        leaf_size=leaf_size,
        branching=branching,
        _plan=plan,
    )
    return SphereTreeRefitter(topology).refit(vertices)


def refit_sphere_tree(tree: SphereTree, vertices, faces=None) -> SphereTree:
    """The same tree with its spheres recomputed from new vertex positions.

    For a refit every frame, keep a :class:`SphereTreeRefitter` instead (same result,
    reused buffers).

    Parameters
    ----------
    tree : SphereTree
        Built by :func:`build_sphere_tree` for a mesh with the same faces.
    vertices : (V, 3) float64
        New vertex positions (same vertex count as at build time).
    faces : (F, 3) int64, optional
        Only checked for its shape; the topology comes from ``tree``.

    Returns
    -------
    SphereTree
        Equal to ``build_sphere_tree(vertices, faces)`` with ``tree``'s topology.
    """
    if faces is not None and np.shape(faces) != (tree.n_triangles, 3):
        raise InvalidInput(
            f"expected `faces` to have shape ({tree.n_triangles}, 3), got {np.shape(faces)}"
        )
    return SphereTreeRefitter(tree).refit(vertices)


def rigid_parts(transform, what: str = "`transform_b_to_a`") -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``(3, 3)`` and translation ``(3,)`` of a rigid 4×4 matrix, checked;
    ``what`` names it in the error message."""
    matrix = np.asarray(transform, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise InvalidInput(f"expected {what} to have shape (4, 4), got {matrix.shape}")
    if not np.isfinite(matrix).all():
        raise InvalidInput(f"expected {what} to be finite, got NaN or infinity")
    rotation = matrix[:3, :3]
    if (
        np.abs(matrix[3] - [0.0, 0.0, 0.0, 1.0]).max() > _RIGID_ATOL
        or np.abs(rotation.T @ rotation - np.eye(3)).max() > _RIGID_ATOL
        or np.linalg.det(rotation) <= 0.0
    ):
        raise InvalidInput(
            f"expected {what} to be rigid (rotation and translation, last row [0, 0, 0, 1])"
        )
    return rotation, matrix[:3, 3]


def spheres_overlap(centers_a, radii_a, centers_b, radii_b, margin: float = 0.0) -> np.ndarray:
    """Whether spheres overlap or are at most ``margin`` apart, elementwise.

    Parameters
    ----------
    centers_a, centers_b : (..., 3) float64
    radii_a, radii_b : (...,) float64
    margin : float

    Returns
    -------
    (...,) bool
        ``|c_a - c_b| <= r_a + r_b + margin`` (compared squared).
    """
    diff = np.asarray(centers_a) - np.asarray(centers_b)
    reach = np.asarray(radii_a) + np.asarray(radii_b) + margin
    return np.einsum("...i,...i->...", diff, diff) <= reach * reach


def _children(
    parent: np.ndarray, start: np.ndarray, count: np.ndarray, other: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each parent's children, paired with the parent's partner, ((n,), (n,)) int64."""
    counts = count.take(parent)
    offsets = np.cumsum(counts)
    total = int(offsets[-1]) if offsets.shape[0] else 0
    rank = np.arange(total) - np.repeat(offsets - counts, counts)
    return np.repeat(start.take(parent), counts) + rank, np.repeat(other, counts)


def overlapping_leaf_pairs(
    tree_a: SphereTree, tree_b: SphereTree, transform_b_to_a=None, margin: float = 0.0
) -> np.ndarray:
    """Pairs of leaves whose spheres overlap (or are within ``margin``).

    Parameters
    ----------
    tree_a : SphereTree
        In frame A.
    tree_b : SphereTree
        In its own frame B.
    transform_b_to_a : (4, 4) float64, optional
        Rigid transform taking B's coordinates to A's; identity if omitted.
    margin : float
        Extra gap allowed between spheres, metres, ``>= 0``.

    Returns
    -------
    (K, 2) int64
        ``(leaf of A, leaf of B)``, leaf indices within each tree's leaf level,
        sorted lexicographically.
    """
    margin = float(margin)
    if not np.isfinite(margin) or margin < 0.0:
        raise InvalidInput(f"expected `margin` to be a finite number >= 0, got {margin}")
    if transform_b_to_a is None:
        rotation, shift = np.eye(3), np.zeros(3)
    else:
        rotation, shift = rigid_parts(transform_b_to_a)
    ia = np.zeros(1, dtype=np.int64)
    ib = np.zeros(1, dtype=np.int64)
    found = []
    while ia.shape[0]:
        cb = tree_b.centers.take(ib, axis=0) @ rotation.T
        cb += shift
        ra = tree_a.radii.take(ia)
        rb = tree_b.radii.take(ib)
        overlap = spheres_overlap(tree_a.centers.take(ia, axis=0), ra, cb, rb, margin)
        keep = overlap.nonzero()[0]
        if not keep.shape[0]:
            break
        ia, ib, ra, rb = ia[keep], ib[keep], ra[keep], rb[keep]
        leaf_a = tree_a.child_count.take(ia) == 0
        leaf_b = tree_b.child_count.take(ib) == 0
        both = leaf_a & leaf_b
        if both.any():
            found.append(np.stack([ia[both], ib[both]], axis=1))
        grow_a = ~leaf_a & (leaf_b | (ra >= rb))
        grow_b = ~leaf_b & ~grow_a
        na, nb_a = _children(ia[grow_a], tree_a.child_start, tree_a.child_count, ib[grow_a])
        nb, na_b = _children(ib[grow_b], tree_b.child_start, tree_b.child_count, ia[grow_b])
        ia = np.concatenate([na, na_b])
        ib = np.concatenate([nb_a, nb])
    if not found:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = np.concatenate(found)
    pairs[:, 0] -= tree_a.level_start[-2]
    pairs[:, 1] -= tree_b.level_start[-2]
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def candidate_triangle_pairs(
    tree_a: SphereTree,
    tree_b: SphereTree,
    transform_b_to_a=None,
    margin: float = 0.0,
    *,
    leaf_pairs=None,
) -> np.ndarray:
    """Triangle pairs of the overlapping leaves: a superset of the intersecting pairs.

    Parameters
    ----------
    tree_a, tree_b, transform_b_to_a, margin
        As for :func:`overlapping_leaf_pairs`.
    leaf_pairs : (K, 2) int64, optional
        Leaf pairs already found; computed if omitted.

    Returns
    -------
    (P, 2) int64
        ``(triangle of A, triangle of B)``, each pair once, grouped by leaf pair.
    """
    if leaf_pairs is None:
        leaf_pairs = overlapping_leaf_pairs(tree_a, tree_b, transform_b_to_a, margin)
    leaf_pairs = np.asarray(leaf_pairs, dtype=np.int64).reshape(-1, 2)
    la, lb = leaf_pairs[:, 0], leaf_pairs[:, 1]
    count_a = tree_a.leaf_tri_count[la]
    count_b = tree_b.leaf_tri_count[lb]
    per_pair = count_a * count_b
    total = int(per_pair.sum())
    pair = np.repeat(np.arange(leaf_pairs.shape[0]), per_pair)
    local = np.arange(total) - np.repeat(np.cumsum(per_pair) - per_pair, per_pair)
    cb = count_b[pair]
    tri_a = tree_a.tri_order[tree_a.leaf_tri_start[la][pair] + local // cb]
    tri_b = tree_b.tri_order[tree_b.leaf_tri_start[lb][pair] + local % cb]
    return np.stack([tri_a, tri_b], axis=1)


_COLUMNS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: :func:`ball_leaf_pairs` starts at the deepest level with at most this many nodes
_START_NODES = 16
_SLAB_LEVELS = 2  # the slab test pays off on the two deepest levels only


def _center_columns(tree: SphereTree) -> np.ndarray:
    """(3, N) the tree's centres as contiguous coordinate rows (cached per tree)."""
    columns = _COLUMNS.get(tree)
    if columns is None:
        columns = _COLUMNS[tree] = _frozen(np.ascontiguousarray(tree.centers.T))
    return columns


def _pair_test(xyz, radii, nodes, q, qr, rows, qn, slack, node_slabs):
    """(m, k) whether ball ``rows[i]`` reaches node ``nodes[i, j]`` (and the slabs)."""
    d = xyz.take(nodes, axis=1)
    d -= q.take(rows, axis=1)[:, :, None]
    r = radii.take(nodes)
    ball_r = qr.take(rows)[:, None]
    if qn is not None:  # the node's sphere against the ball's slab
        n = qn.take(rows, axis=1)
        h = d[0] * n[0][:, None]
        h += d[1] * n[1][:, None]
        h += d[2] * n[2][:, None]
        np.abs(h, out=h)
        h -= slack.take(rows)[:, None]
        ok = h <= r * (1.0 + 1e-12)
    if node_slabs is not None:  # the ball against the node's slab
        n = node_slabs[0].take(nodes, axis=1)
        h = d[0] * n[0]
        h += d[1] * n[1]
        h += d[2] * n[2]
        np.abs(h, out=h)
        h -= node_slabs[1].take(nodes)
        ok &= h <= ball_r * (1.0 + 1e-12)
    d *= d
    d2 = d[0]
    d2 += d[1]
    d2 += d[2]
    r += ball_r
    r *= r
    if qn is None:
        return d2 <= r
    ok &= d2 <= r
    return ok


def ball_leaf_pairs(
    tree: SphereTree, centers, radii, normals=None, thickness=None, node_slabs=None
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of query balls and leaves of ``tree`` whose spheres overlap.

    A one-sided traversal: the balls stay whole while ``tree`` is descended level by
    level (starting at its deepest level with at most 16 nodes), all pairs of one
    level at once. A node's sphere contains its leaves' spheres, so the pairs found
    are the overlapping (ball, leaf) pairs.

    With ``normals``, each ball also carries a slab ``|n · (x − c)| <= thickness``
    (e.g. the plane of a triangle through its centroid; a ball and its slab together
    bound the triangle) and a node must reach the slab too: an object triangle below
    a node that misses a hand triangle's slab cannot touch that triangle.

    Parameters
    ----------
    tree : SphereTree
    centers : (n, 3) float64
        Ball centres, in the tree's frame.
    radii : (n,) float64
    normals : (n, 3) float64, optional
        Unit slab normals (zero rows: no slab test).
    thickness : (n,) float64, optional
        Slab half-thickness, required with ``normals``.
    node_slabs : ((3, N), (N,)) float64, optional
        With ``normals``: per node of ``tree`` a unit normal (coordinate rows) and a
        half-thickness of a slab through the node's centre that holds its triangles
        (:class:`~service.collision.distance.SurfaceTables`); the ball must reach it.

    Returns
    -------
    ball : (K,) int64
    leaf : (K,) int64
        Leaf index within the leaf level; pairs sorted by ball, then leaf.
    """
    q = np.ascontiguousarray(np.asarray(centers, dtype=np.float64).T)
    qr = np.asarray(radii, dtype=np.float64)
    qn = None if normals is None else np.ascontiguousarray(np.asarray(normals).T)
    slack = None if normals is None else np.asarray(thickness, dtype=np.float64)
    xyz = _center_columns(tree)
    ls = tree.level_start
    levels = tree.depth
    level = 0
    while level + 1 < levels and ls[level + 2] - ls[level + 1] <= _START_NODES:
        level += 1
    a, b = int(ls[level]), int(ls[level + 1])
    rows = np.arange(q.shape[1])
    nodes = np.arange(a, b)[None, :].repeat(rows.shape[0], axis=0)
    while True:
        if level >= levels - _SLAB_LEVELS and qn is not None:
            ok = _pair_test(xyz, tree.radii, nodes, q, qr, rows, qn, slack, node_slabs)
        else:
            ok = _pair_test(xyz, tree.radii, nodes, q, qr, rows, None, None, None)
        hit = ok.ravel().nonzero()[0]
        k = nodes.shape[1]
        rows = rows.take(hit // k)
        nodes = nodes.take(hit)
        level += 1
        if level == levels or not hit.shape[0]:
            break
        k = int(tree.child_count[nodes[0]])
        nodes = tree.child_start.take(nodes)[:, None] + np.arange(k)
    return rows, nodes - ls[-2]
