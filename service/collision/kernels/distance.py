"""Compiled point–mesh distance loops behind :mod:`service.collision.distance`.

Kernels of the collision kernel layer (:mod:`service.collision.kernels`): the public
functions of :mod:`service.collision.distance` (and the depth and near queries of
:mod:`service.collision.contacts`) validate their input and call these
:data:`~service.jit.kernel` loops on contiguous float64 / int64 arrays.

* :func:`closest_point`: Ericson's closest point of a triangle (*Real-Time Collision
  Detection*, 5.1.5), each operation in the order of the coordinate-row formulation, so
  the bits are those of ``(N, 3, 3)`` einsum arithmetic (three-term dot products summed
  ``x, z, y``, as einsum sums them).
* :func:`nearest_one`: one point's nearest triangle by a depth-first branch and bound
  over the sphere tree with an explicit stack, nearest child first. A node is dropped
  when a lower bound of the distance to anything below it exceeds the current bound
  (the given upper bound, tightened by ``|p − c| + r`` at the leaves and by every exact
  triangle distance): the node's sphere on the upper levels, the node's slab-and-disc
  on the two deepest ones and each triangle's own slab-and-disc before its exact
  distance. The bound is padded (``(1 + 1e-9) b + 1e-12``,
  :mod:`~service.collision.kernels.padding`) so that rounding never drops the nearest
  triangle nor one tied with it; ties go to the first triangle in the tree's order
  (leaf, then slot), whatever the bounds.
* :func:`signed_one`: the same with the angle-weighted pseudo-normal of the closest
  feature and the sign of ``(p − closest) · normal`` (negative inside).
* Batched loops over points: :func:`nearest_points`, :func:`signed_points`,
  :func:`greedy_bounds`, :func:`triangle_bounds`, :func:`memory_bounds` and
  :func:`closest_pairs`.

The batched loops take the mesh as the six arrays of a :class:`MeshArrays` (call them
with ``*mesh``: array arguments are passed to compiled code much faster than a tuple),
the per-point functions as the tuple itself.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from service.collision.kernels.padding import GROW, PAD, REACH_PAD, SLAB_GROW
from service.jit import kernel

__all__ = [
    "MeshArrays",
    "closest_pairs",
    "closest_point",
    "dot",
    "greedy_bounds",
    "memory_bounds",
    "memory_bounds_of",
    "nearest_one",
    "nearest_points",
    "signed_one",
    "signed_points",
    "triangle_bounds",
]

_NO_POSITION = np.iinfo(np.int64).max


class MeshArrays(NamedTuple):
    """A mesh and its sphere tree packed for the kernels (object frame, read-only).

    Few arrays, one row per node or triangle: a kernel call unpacks each argument, and
    a descent reads one row per node or triangle it visits.

    Attributes
    ----------
    nodes : (N, 9) float64
        Per node of the tree (root first, level by level): sphere centre (0–2) and
        radius (3), slab normal (4–6), half-thickness (7) and disc radius (8) (see
        :class:`~service.collision.distance.SurfaceTables`).
    links : (N, 2) int64
        First child and number of children of each node.
    faces : (F, 17) float64
        Per triangle: corners ``v0, v1, v2`` (0–8, corner by corner), centroid (9–11),
        unit normal (12–14), padded slab half-thickness (15) and disc radius (16).
    pseudo_normals : (F, 7, 3) float64
        Per triangle and feature code, the unit pseudo-normal.
    leaves : (n_leaves, W) int64
        Triangles of each leaf, padded with -1 at the end.
    layout : (3,) int64
        First node tested against its slab (the two deepest levels), first leaf node
        (leaf ``j`` is node ``layout[1] + j``) and the stack size of a descent.
    """

    nodes: np.ndarray
    links: np.ndarray
    faces: np.ndarray
    pseudo_normals: np.ndarray
    leaves: np.ndarray
    layout: np.ndarray


@kernel
def dot(ax, ay, az, bx, by, bz):
    """Three-term dot product summed ``x, z, y`` (einsum's order: the kernels' one form)."""
    out = ax * bx
    out += az * bz
    out += ay * by
    return out


@kernel
def _unit_interval(t):
    """``np.clip(t, 0, 1)``: NaN and ``-0.0`` stay as they are."""
    if t < 0.0:
        return 0.0
    if t > 1.0:
        return 1.0
    return t


@kernel
def _edge(px, py, pz, ax, ay, az, ex, ey, ez, nx, ny, nz):
    """Edge ``a .. a + e`` against ``p``: the clamped parameter ``t``, the edge's
    closest point, its squared distance and ``(e x (p − a)) · n`` (``n``: the
    triangle's normal), each in the coordinate-row formulation's order."""
    wx, wy, wz = px - ax, py - ay, pz - az
    ee = dot(ex, ey, ez, ex, ey, ez)
    t = dot(wx, wy, wz, ex, ey, ez)
    t /= ee if ee > 0 else 1.0
    t = _unit_interval(t)
    qx, qy, qz = t * ex + ax, t * ey + ay, t * ez + az
    dx, dy, dz = px - qx, py - qy, pz - qz
    ox = ey * wz - ez * wy
    oy = ez * wx - ex * wz
    oz = ex * wy - ey * wx
    return t, qx, qy, qz, dot(dx, dy, dz, dx, dy, dz), dot(ox, oy, oz, nx, ny, nz)


@kernel
def closest_point(px, py, pz, tri, f):
    """Closest point of the triangle with corners ``tri[f, 0:9]`` (corner by corner)
    to ``p``.

    Returns ``(x, y, z, feature)``: 0 face interior, 1–3 vertex ``v0, v1, v2``, 4–6
    edge ``v0v1, v1v2, v2v0``. Inside the triangle's prism the projection onto its
    plane; elsewhere the nearest (first on ties) of the clamped edge projections.
    """
    ax, ay, az = tri[f, 0], tri[f, 1], tri[f, 2]
    bx, by, bz = tri[f, 3], tri[f, 4], tri[f, 5]
    cx, cy, cz = tri[f, 6], tri[f, 7], tri[f, 8]
    e0x, e0y, e0z = bx - ax, by - ay, bz - az
    e1x, e1y, e1z = cx - bx, cy - by, cz - bz
    e2x, e2y, e2z = ax - cx, ay - cy, az - cz
    vx, vy, vz = -e2x, -e2y, -e2z  # normal = e0 x (-e2)
    nx = e0y * vz - e0z * vy
    ny = e0z * vx - e0x * vz
    nz = e0x * vy - e0y * vx
    t0, q0x, q0y, q0z, d0, o0 = _edge(px, py, pz, ax, ay, az, e0x, e0y, e0z, nx, ny, nz)
    t1, q1x, q1y, q1z, d1, o1 = _edge(px, py, pz, bx, by, bz, e1x, e1y, e1z, nx, ny, nz)
    t2, q2x, q2y, q2z, d2, o2 = _edge(px, py, pz, cx, cy, cz, e2x, e2y, e2z, nx, ny, nz)
    nn = dot(nx, ny, nz, nx, ny, nz)
    if o0 >= 0 and o1 >= 0 and o2 >= 0 and nn > 0:
        wx, wy, wz = px - ax, py - ay, pz - az
        lift = dot(wx, wy, wz, nx, ny, nz) / nn
        return px - lift * nx, py - lift * ny, pz - lift * nz, 0
    if d2 < d0 and d2 < d1:
        k, t, qx, qy, qz = 2, t2, q2x, q2y, q2z
    elif d1 < d0:
        k, t, qx, qy, qz = 1, t1, q1x, q1y, q1z
    else:
        k, t, qx, qy, qz = 0, t0, q0x, q0y, q0z
    if t <= 0.0:
        feature = 1 + k
    elif t >= 1.0:
        feature = 1 + (k + 1 if k < 2 else 0)
    else:
        feature = 4 + k
    return qx, qy, qz, feature


@kernel
def _slab_lower(px, py, pz, cx, cy, cz, nx, ny, nz, thickness, disc):
    """Squared lower bound of the distance from ``p`` to a set within ``thickness`` of
    the plane through ``c`` with unit (or zero) normal ``n`` and within ``disc`` of
    ``c`` along it, and the squared distance to ``c``."""
    gx, gy, gz = cx - px, cy - py, cz - pz
    lift = gx * nx
    lift += gy * ny
    lift += gz * nz
    hx, hy, hz = gx - lift * nx, gy - lift * ny, gz - lift * nz
    flat = hx * hx
    flat += hy * hy
    flat += hz * hz
    lift = abs(lift)
    d2 = lift * lift + flat
    flat = math.sqrt(flat) - disc
    flat = flat if flat > 0.0 else 0.0
    lift -= thickness
    lift = lift if lift > 0.0 else 0.0
    return flat * flat + lift * lift, d2


@kernel
def _reach2(best):
    """Squared pruning radius for a bound ``best``, padded for rounding."""
    reach = best * SLAB_GROW + REACH_PAD
    return reach * reach


@kernel
def _node_key(mesh, node, px, py, pz):
    """``(a, d2)``: the test value of ``node`` (squared lower bound on the slab
    levels, squared centre distance above them) and the squared centre distance."""
    c = mesh.nodes
    if node >= mesh.layout[0]:
        return _slab_lower(
            px, py, pz, c[node, 0], c[node, 1], c[node, 2],
            c[node, 4], c[node, 5], c[node, 6], c[node, 7], c[node, 8],
        )  # fmt: skip
    gx, gy, gz = c[node, 0] - px, c[node, 1] - py, c[node, 2] - pz
    d2 = gx * gx
    d2 += gy * gy
    d2 += gz * gz
    return d2, d2


@kernel
def _kept(mesh, node, a, best):
    """Whether ``node`` (test value ``a``) can hold a triangle within ``best``."""
    if node >= mesh.layout[0]:
        return a <= _reach2(best)
    reach = mesh.nodes[node, 3] + best
    return a <= reach * reach


@kernel
def nearest_one(mesh, px, py, pz, upper, stack, keys):
    """Nearest triangle of the mesh to ``p`` within ``upper`` (see the module notes).

    ``stack`` (int64) and ``keys`` (float64) are scratch of ``mesh.layout[2]``.
    Returns ``(triangle, x, y, z, d2, feature)``; triangle -1 (and ``d2 = inf``) when
    no triangle lies within the bound.
    """
    best = upper
    best_d2 = np.inf
    best_pos = _NO_POSITION
    best_tri = -1
    bx = by = bz = np.nan
    best_feature = 0
    tri = mesh.faces
    leaf_start = mesh.layout[1]
    width = mesh.leaves.shape[1]
    a, d2 = _node_key(mesh, 0, px, py, pz)
    if 0 >= leaf_start:
        best = min(best, math.sqrt(d2) + mesh.nodes[0, 3])
    top = 0
    if _kept(mesh, 0, a, best):
        stack[0] = 0
        keys[0] = a
        top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if not _kept(mesh, node, keys[top], best):
            continue
        if node >= leaf_start:
            leaf = node - leaf_start
            for slot in range(width):
                f = mesh.leaves[leaf, slot]
                if f < 0:
                    break
                lower, _ = _slab_lower(
                    px, py, pz, tri[f, 9], tri[f, 10], tri[f, 11],
                    tri[f, 12], tri[f, 13], tri[f, 14], tri[f, 15], tri[f, 16],
                )  # fmt: skip
                if not lower <= _reach2(best):
                    continue
                cx, cy, cz, feature = closest_point(px, py, pz, tri, f)
                dx, dy, dz = px - cx, py - cy, pz - cz
                dd = dot(dx, dy, dz, dx, dy, dz)
                pos = leaf * width + slot
                if dd < best_d2 or (dd == best_d2 and pos < best_pos):
                    best_d2, best_pos, best_tri = dd, pos, f
                    bx, by, bz, best_feature = cx, cy, cz, feature
                    best = min(best, math.sqrt(dd))
            continue
        top, best = _push_children(mesh, node, px, py, pz, best, stack, keys, top)
    return best_tri, bx, by, bz, best_d2, best_feature


@kernel
def _push_children(mesh, node, px, py, pz, best, stack, keys, top):
    """Push the children of ``node`` onto the descent's stack by decreasing key (the
    nearest is popped first); a leaf child's sphere tightens the bound ``best``.
    Returns the new stack size and bound."""
    leaf_start = mesh.layout[1]
    first = mesh.links[node, 0]
    count = mesh.links[node, 1]
    base = top
    for c in range(first, first + count):
        a, d2 = _node_key(mesh, c, px, py, pz)
        if c >= leaf_start:  # a leaf's sphere bounds its triangles' distance
            best = min(best, math.sqrt(d2) + mesh.nodes[c, 3])
        j = top
        while j > base and keys[j - 1] < a:
            stack[j] = stack[j - 1]
            keys[j] = keys[j - 1]
            j -= 1
        stack[j] = c
        keys[j] = a
        top += 1
    return top, best


@kernel
def signed_one(mesh, px, py, pz, upper, stack, keys):
    """:func:`nearest_one` and the sign: ``(triangle, x, y, z, distance, nx, ny, nz)``,
    distance negative inside (``inf`` and zero normal when not found)."""
    f, cx, cy, cz, d2, feature = nearest_one(mesh, px, py, pz, upper, stack, keys)
    if f < 0:
        return f, cx, cy, cz, np.inf, 0.0, 0.0, 0.0
    pn = mesh.pseudo_normals
    nx, ny, nz = pn[f, feature, 0], pn[f, feature, 1], pn[f, feature, 2]
    distance = math.sqrt(d2)
    if dot(px - cx, py - cy, pz - cz, nx, ny, nz) < 0:
        distance = -distance
    return f, cx, cy, cz, distance, nx, ny, nz


@kernel
def nearest_points(
    nodes, links, faces, pseudo_normals, leaves, layout, points, upper, max_distance
):
    """:func:`nearest_one` for each row of ``points`` (N, 3) within
    ``min(upper, max_distance)``; returns triangle, closest, distance, feature."""
    mesh = MeshArrays(nodes, links, faces, pseudo_normals, leaves, layout)
    n = points.shape[0]
    triangle = np.full(n, -1, dtype=np.int64)
    closest = np.full((n, 3), np.nan)
    distance = np.full(n, np.inf)
    feature = np.zeros(n, dtype=np.int64)
    stack = np.empty(mesh.layout[2], dtype=np.int64)
    keys = np.empty(mesh.layout[2])
    for i in range(n):
        f, cx, cy, cz, d2, feat = nearest_one(
            mesh, points[i, 0], points[i, 1], points[i, 2],
            min(upper[i], max_distance), stack, keys,
        )  # fmt: skip
        if f < 0:
            continue
        d = math.sqrt(d2)
        if d > max_distance:
            continue
        triangle[i], distance[i], feature[i] = f, d, feat
        closest[i, 0], closest[i, 1], closest[i, 2] = cx, cy, cz
    return triangle, closest, distance, feature


@kernel
def signed_points(nodes, links, faces, pseudo_normals, leaves, layout, points, upper, max_distance):
    """:func:`signed_one` for each row of ``points``: distance, closest, triangle,
    normal (``inf``, NaN, -1 and zero where farther than ``max_distance``)."""
    mesh = MeshArrays(nodes, links, faces, pseudo_normals, leaves, layout)
    n = points.shape[0]
    triangle = np.full(n, -1, dtype=np.int64)
    closest = np.full((n, 3), np.nan)
    distance = np.full(n, np.inf)
    normal = np.zeros((n, 3))
    stack = np.empty(mesh.layout[2], dtype=np.int64)
    keys = np.empty(mesh.layout[2])
    for i in range(n):
        f, cx, cy, cz, d, nx, ny, nz = signed_one(
            mesh, points[i, 0], points[i, 1], points[i, 2],
            min(upper[i], max_distance), stack, keys,
        )  # fmt: skip
        if f < 0 or abs(d) > max_distance:
            continue
        triangle[i], distance[i] = f, d
        closest[i, 0], closest[i, 1], closest[i, 2] = cx, cy, cz
        normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
    return distance, closest, triangle, normal


@kernel
def _greedy_one(mesh, px, py, pz):
    """Greedy descent to one leaf (nearest child centre at every level) and the
    leaf's nearest triangle (first on ties): ``(d2, triangle)``."""
    c = mesh.nodes
    node = 0
    while node < mesh.layout[1]:
        first = mesh.links[node, 0]
        pick, pick_d2 = first, np.inf
        for k in range(first, first + mesh.links[node, 1]):
            gx, gy, gz = c[k, 0] - px, c[k, 1] - py, c[k, 2] - pz
            gx *= gx
            gy *= gy
            gz *= gz
            d2 = gx + gy
            d2 += gz
            if d2 < pick_d2:
                pick, pick_d2 = k, d2
        node = pick
    leaf = node - mesh.layout[1]
    best_d2, best_tri = np.inf, mesh.leaves[leaf, 0]
    for slot in range(mesh.leaves.shape[1]):
        f = mesh.leaves[leaf, slot]
        if f < 0:
            break
        cx, cy, cz, _ = closest_point(px, py, pz, mesh.faces, f)
        dx, dy, dz = px - cx, py - cy, pz - cz
        dd = dot(dx, dy, dz, dx, dy, dz)
        if dd < best_d2:
            best_d2, best_tri = dd, f
    return best_d2, best_tri


@kernel
def greedy_bounds(nodes, links, faces, pseudo_normals, leaves, layout, points):
    """Per point of ``points`` (N, 3), the padded distance to the triangles of the leaf
    a greedy descent reaches (an upper bound of its distance to the mesh) and the
    triangle that gives it."""
    mesh = MeshArrays(nodes, links, faces, pseudo_normals, leaves, layout)
    n = points.shape[0]
    bound = np.empty(n)
    triangle = np.empty(n, dtype=np.int64)
    for i in range(n):
        d2, f = _greedy_one(mesh, points[i, 0], points[i, 1], points[i, 2])
        bound[i] = math.sqrt(d2) * GROW + PAD
        triangle[i] = f
    return bound, triangle


@kernel
def _triangle_bound(tri, px, py, pz, f):
    cx, cy, cz, _ = closest_point(px, py, pz, tri, f)
    dx, dy, dz = px - cx, py - cy, pz - cz
    return math.sqrt(dot(dx, dy, dz, dx, dy, dz)) * GROW + PAD


@kernel
def triangle_bounds(tri, points, triangle):
    """Padded distance from each row of ``points`` (N, 3) to triangle ``triangle[i]``,
    whose corners are ``tri[triangle[i], 0:9]``."""
    n = points.shape[0]
    bound = np.empty(n)
    for i in range(n):
        bound[i] = _triangle_bound(tri, points[i, 0], points[i, 1], points[i, 2], triangle[i])
    return bound


@kernel
def closest_pairs(points, tri):
    """Closest point of the triangle with corners ``tri[i]`` (N, 9: corner by corner)
    to ``points[i]`` (N, 3), and its feature code."""
    n = points.shape[0]
    closest = np.empty((n, 3))
    feature = np.empty(n, dtype=np.int64)
    for i in range(n):
        x, y, z, feat = closest_point(points[i, 0], points[i, 1], points[i, 2], tri, i)
        closest[i, 0], closest[i, 1], closest[i, 2] = x, y, z
        feature[i] = feat
    return closest, feature


@kernel
def memory_bounds(
    nodes, links, faces, pseudo_normals, leaves, layout,
    points, ids, memory_triangle, memory_where, reach,
):  # fmt: skip
    """:func:`memory_bounds_of` on the mesh's arrays (see :class:`MeshArrays`)."""
    mesh = MeshArrays(nodes, links, faces, pseudo_normals, leaves, layout)
    return memory_bounds_of(mesh, points, ids, memory_triangle, memory_where, reach)


@kernel
def memory_bounds_of(mesh, points, ids, memory_triangle, memory_where, reach):
    """Upper bounds of the distances of vertices ``ids`` (rows of ``points``, (V, 3)).

    Where a vertex moved at most ``reach`` since its remembered nearest triangle
    ``memory_triangle`` (-1: none) was found at ``memory_where``, the padded distance to
    that triangle; elsewhere a greedy descent, whose triangle and position are stored
    in the memory.
    """
    bound = np.empty(ids.shape[0])
    reach2 = reach * reach
    for i in range(ids.shape[0]):
        v = ids[i]
        px, py, pz = points[v, 0], points[v, 1], points[v, 2]
        last = memory_triangle[v]
        dx = px - memory_where[v, 0]
        dy = py - memory_where[v, 1]
        dz = pz - memory_where[v, 2]
        if last >= 0 and dot(dx, dy, dz, dx, dy, dz) <= reach2:
            bound[i] = _triangle_bound(mesh.faces, px, py, pz, last)
            continue
        d2, f = _greedy_one(mesh, px, py, pz)
        bound[i] = math.sqrt(d2) * GROW + PAD
        memory_triangle[v] = f
        memory_where[v, 0], memory_where[v, 1], memory_where[v, 2] = px, py, pz
    return bound
