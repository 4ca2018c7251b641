"""Triangle layout of a sphere tree: median-split order and per-leaf index tables.

Private helpers of :mod:`service.collision.spheres`; see its notes for the design.
"""

import numpy as np

__all__ = [
    "binary_depths",
    "compute_order",
    "leaf_vertex_table",
    "median_split_order",
    "split_bounds",
]


def binary_depths(n_triangles: int, leaf_size: int, branching: int) -> list[int]:
    """Binary split depths kept as tree levels, root (0) first."""
    depth = 0
    while -(-n_triangles // (1 << depth)) > leaf_size:
        depth += 1
    step = branching.bit_length() - 1
    return [0, *reversed(range(depth, 0, -step))]


def split_bounds(n_triangles: int, depth: int) -> np.ndarray:
    """(2**depth + 1,) int64 part boundaries ``floor(j * F / 2**depth)`` in the order."""
    return (np.arange((1 << depth) + 1, dtype=np.int64) * n_triangles) >> depth


def median_split_order(centroids: np.ndarray, depth: int) -> np.ndarray:
    """Triangle order after ``depth`` rounds of median splits on the longest axis."""
    n = centroids.shape[0]
    order = np.arange(n, dtype=np.int64)
    rows = np.arange(n)
    for d in range(depth):
        bounds = split_bounds(n, d)
        starts = bounds[:-1]
        segment = np.repeat(np.arange(starts.shape[0]), np.diff(bounds))
        points = centroids[order]
        lo = np.minimum.reduceat(points, starts, axis=0)
        hi = np.maximum.reduceat(points, starts, axis=0)
        extent = hi - lo
        axis = np.argmax(extent, axis=1)
        span = extent[np.arange(axis.shape[0]), axis]
        span = np.where(span > 0.0, span, 1.0)
        axis_of = axis[segment]
        key = (points[rows, axis_of] - lo[segment, axis_of]) / span[segment]
        # the segment id keeps the parts apart; 0.5 * key in [0, 0.5] orders within one
        order = order[np.argsort(segment + 0.5 * key, kind="stable")]
    return order


def leaf_vertex_table(
    faces: np.ndarray, tri_order: np.ndarray, leaf_tri_count: np.ndarray, n_vertices: int
) -> np.ndarray:
    """(W, n_leaves) distinct vertex ids per leaf, padded with the leaf's first one."""
    n_leaves = leaf_tri_count.shape[0]
    corner = faces[tri_order].reshape(-1)
    leaf = np.repeat(np.arange(n_leaves, dtype=np.int64), 3 * leaf_tri_count)
    key = np.sort(leaf * n_vertices + corner)
    distinct = np.ones(key.shape[0], dtype=bool)
    distinct[1:] = key[1:] != key[:-1]
    key = key[distinct]
    leaf_of = key // n_vertices
    vertex = key - leaf_of * n_vertices
    start = np.searchsorted(leaf_of, np.arange(n_leaves))
    count = np.diff(np.append(start, key.shape[0]))
    table = np.repeat(vertex[start][None, :], int(count.max()), axis=0)
    table[np.arange(key.shape[0]) - start[leaf_of], leaf_of] = vertex
    return table


def compute_order(sizes: list[int]) -> list[np.ndarray]:
    """Per level, the compute index of each stored node (see ``spheres._RefitPlan``)."""
    order = [np.zeros(1, dtype=np.int64)]
    for level in range(len(sizes) - 1):
        n, k = sizes[level], sizes[level + 1] // sizes[level]
        order.append((np.arange(k, dtype=np.int64)[None, :] * n + order[-1][:, None]).ravel())
    return order
