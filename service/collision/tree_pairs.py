"""Pairs between two sphere trees, and the rigid poses that place one in the other.

* :func:`overlapping_leaf_pairs` works on pairs of nodes of the two trees
  (:class:`~service.collision.spheres.SphereTree`), all pairs of one step at once:
  test, drop the pairs whose spheres are apart, keep leaf x leaf pairs, and replace
  every other pair by the children of its node with the larger radius (the other node
  if that one is a leaf). The first step tests the two roots: apart roots return no
  pairs at once. :func:`candidate_triangle_pairs` expands the leaf pairs into
  triangle pairs.
* Sphere overlap with a margin ``m >= 0``: ``|c_a - c_b| <= r_a + r_b + m``, i.e. the
  gap between the spheres is at most ``m`` (:func:`spheres_overlap`). Tree B is given
  in its own frame with a rigid transform into A's frame (:func:`rigid_parts` checks
  and splits it); only centres move (rigid motion keeps radii).
"""

from __future__ import annotations

import numpy as np

from service.collision.spheres import SphereTree
from service.errors import InvalidInput
from service.jit import kernel

__all__ = ["candidate_triangle_pairs", "overlapping_leaf_pairs", "rigid_parts", "spheres_overlap"]

_RIGID_ATOL = 1e-6


def rigid_parts(transform, what: str = "`transform_b_to_a`") -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``(3, 3)`` and translation ``(3,)`` of a rigid 4×4 matrix, checked;
    ``what`` names it in the error message."""
    matrix = np.ascontiguousarray(transform, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise InvalidInput(f"expected {what} to have shape (4, 4), got {matrix.shape}")
    finite, error, det = _rigid_error_kernel(matrix)
    if not finite:
        raise InvalidInput(f"expected {what} to be finite, got NaN or infinity")
    if error > _RIGID_ATOL or det <= 0.0:
        raise InvalidInput(
            f"expected {what} to be rigid (rotation and translation, last row [0, 0, 0, 1])"
        )
    return matrix[:3, :3], matrix[:3, 3]


@kernel
def _rigid_error_kernel(m):
    """Of a ``(4, 4)`` matrix: whether it is finite, the largest deviation of its last
    row from ``[0, 0, 0, 1]`` and of ``RᵀR`` from the identity, and ``det R``."""
    finite = True
    for i in range(4):
        for j in range(4):
            finite &= np.isfinite(m[i, j])
    error = max(abs(m[3, 0]), abs(m[3, 1]), abs(m[3, 2]), abs(m[3, 3] - 1.0))
    for i in range(3):
        for j in range(3):
            g = m[0, i] * m[0, j] + m[1, i] * m[1, j] + m[2, i] * m[2, j]
            error = max(error, abs(g - (1.0 if i == j else 0.0)))
    det = (
        m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
        - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
        + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
    )
    return finite, error, det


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
