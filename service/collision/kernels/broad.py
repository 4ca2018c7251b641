"""Compiled loops of the broad phase (:mod:`service.collision.broadphase`).

Kernels of the collision kernel layer (:mod:`service.collision.kernels`): contiguous
float64 / int64 arrays in, no validation.

* :func:`descend`: one ball's descent of a sphere tree with an explicit stack, with the
  slab tests on the two deepest levels; :func:`ball_leaves` for many balls.
* :func:`near_leaves`: the hand's leaves near an object's root sphere, and their
  vertices.
* :func:`hand_triangles`: the triangles of the leaves that reach it, with their balls
  and slabs (object frame).
* :func:`candidate_pairs`: those triangles down the object's tree: the candidate
  triangle pairs.

Three-term sums are added in a fixed order (einsum's, ``x0 y0 + x2 y2 + x1 y1``, for the
triangles' balls and planes; ``x0 y0 + x1 y1 + x2 y2`` for the tree's spheres), so each
test is one well-defined floating-point computation.
"""

from __future__ import annotations

import numpy as np

from service.collision.kernels.padding import GROW, PAD, SLAB_GROW
from service.jit import kernel

__all__ = [
    "ball_leaves",
    "candidate_pairs",
    "descend",
    "grown",
    "hand_triangles",
    "near_leaves",
    "scratch",
]

SLAB_LEVELS = 2
"""The slab tests pay off on the two deepest levels only."""


@kernel
def descend(
    nodes, child_start, child_count, level_start, start,
    slab, node_slabs, qx, qy, qz, qr, nx, ny, nz, slack, stack, stack_level, out,
):  # fmt: skip
    """Leaves of the tree whose spheres a ball reaches, ascending, into ``out``.

    The ball (centre ``q``, radius ``qr``) meets every node's sphere from level
    ``start`` down; with ``slab``, on the two deepest levels the node's sphere must
    also reach the ball's slab (unit normal ``n``, half-thickness ``slack``) and, with
    ``node_slabs``, the ball the node's slab. A node is tested when its parent is
    expanded and pushed if it passes, the last child first, so nodes are expanded and
    leaves found in ascending order. Returns how many leaves were written.

    The tests are combined without branches and every node is written to the stack
    (or ``out``), the count moving on only if it passed: the outcomes are
    unpredictable, and mispredicted branches would cost more than the tests.
    """
    levels = level_start.shape[0] - 1
    leaf_level = levels - 1
    first_leaf = level_start[leaf_level]
    slab_from = levels - SLAB_LEVELS
    found = 0
    top = 0
    a, b, level = level_start[start], level_start[start + 1], start
    while True:
        slabs = slab and level >= slab_from
        leaf = level == leaf_level
        for j in range(b - a):
            node = a + j if leaf else b - 1 - j
            dx = nodes[node, 0] - qx
            dy = nodes[node, 1] - qy
            dz = nodes[node, 2] - qz
            r = nodes[node, 3]
            reach = r + qr
            ok = dx * dx + dy * dy + dz * dz <= reach * reach
            if slabs:
                ok &= abs(dx * nx + dy * ny + dz * nz) - slack <= r * GROW
                if node_slabs:
                    h = abs(dx * nodes[node, 4] + dy * nodes[node, 5] + dz * nodes[node, 6])
                    ok &= h - nodes[node, 7] <= qr * GROW
            if leaf:
                out[found] = node - first_leaf
                found += ok
            else:
                stack[top] = node
                stack_level[top] = level
                top += ok
        if top == 0:
            return found
        top -= 1
        node = stack[top]
        level = stack_level[top] + 1
        a = child_start[node]
        b = a + child_count[node]


@kernel
def scratch(level_start, start, branching):
    """Stack and leaf buffers for :func:`descend` on a tree."""
    levels = level_start.shape[0] - 1
    size = level_start[start + 1] - level_start[start] + branching * levels
    return (
        np.empty(size, np.int64),
        np.empty(size, np.int64),
        np.empty(level_start[levels] - level_start[levels - 1], np.int64),
    )


@kernel
def ball_leaves(
    nodes, child_start, child_count, level_start, start, branching,
    q, qr, normals, thickness, node_slabs,
):  # fmt: skip
    """(ball, leaf) pairs, sorted by ball then leaf, of the balls ``q`` (3, n)
    (coordinate rows) with radii ``qr`` (n,) and, if ``normals`` (3, n) has columns,
    slabs (half-thickness ``thickness``; see
    :func:`service.collision.broadphase.ball_leaf_pairs`), down the tree (its node
    table and child, level, start-level and branching arguments; ``node_slabs``: test
    the nodes' slabs too)."""
    slab = normals.shape[1] > 0
    stack, stack_level, leaves = scratch(level_start, start, branching)
    pairs = np.empty((max(64, 4 * q.shape[1]), 2), np.int64)
    count = 0
    for i in range(q.shape[1]):
        if slab:
            nx, ny, nz, slack = normals[0, i], normals[1, i], normals[2, i], thickness[i]
        else:
            nx, ny, nz, slack = 0.0, 0.0, 0.0, 0.0
        found = descend(
            nodes, child_start, child_count, level_start, start, slab, node_slabs,
            q[0, i], q[1, i], q[2, i], qr[i], nx, ny, nz, slack, stack, stack_level, leaves,
        )  # fmt: skip
        if count + found > pairs.shape[0]:
            pairs = grown(pairs, count, max(2 * pairs.shape[0], count + found))
        for j in range(found):
            pairs[count, 0] = i
            pairs[count, 1] = leaves[j]
            count += 1
    return pairs[:count, 0].copy(), pairs[:count, 1].copy()


@kernel
def grown(buffer, count, size):
    """A (size, 2) buffer holding the first ``count`` rows of ``buffer``."""
    out = np.empty((size, 2), np.int64)
    out[:count] = buffer[:count]
    return out


@kernel
def near_leaves(centers, radii, root, root_radius, margin, leaf_vertices, n_vertices):
    """The hand's leaves near an object, and the hand vertices they hold.

    ``centers`` (3, n) and ``radii`` (n,) are the hand's leaf spheres, coordinate rows,
    ``root`` (3,) and ``root_radius`` the object's root sphere, both in the world
    frame; ``leaf_vertices`` (W, n) the distinct vertex ids of each leaf (padded with
    its first one), ``n_vertices`` the hand's vertex count.

    Returns ``near`` (a,) int64, the leaves whose spheres come within ``margin`` of the
    root sphere (padded for rounding), ascending; ``touching`` (b,), those of them that
    reach the root sphere; and ``vertices`` (m,), the distinct vertex ids of the
    ``near`` leaves, ascending: the only vertices that can come within ``margin`` of
    the object.
    """
    n = radii.shape[0]
    near = np.empty(n, np.int64)
    touching = np.empty(n, np.int64)
    n_near = 0
    n_touching = 0
    for i in range(n):
        gx = centers[0, i] - root[0]
        gy = centers[1, i] - root[1]
        gz = centers[2, i] - root[2]
        d2 = gx * gx + gy * gy + gz * gz
        reach = (radii[i] + (root_radius + margin)) * GROW + PAD
        if not d2 <= reach * reach:
            continue
        near[n_near] = i
        n_near += 1
        reach = (radii[i] + root_radius) * GROW + PAD
        if d2 <= reach * reach:
            touching[n_touching] = i
            n_touching += 1
    seen = np.zeros(n_vertices, np.bool_)
    for j in range(n_near):
        for k in range(leaf_vertices.shape[0]):
            seen[leaf_vertices[k, near[j]]] = True
    return near[:n_near].copy(), touching[:n_touching].copy(), np.flatnonzero(seen)


@kernel
def _gather(local, face_rows, tri, c, o, m):
    """Corners ``c`` (coordinate, corner) of triangle ``tri``, their centroid ``m`` and
    offsets ``o`` from it."""
    for k in range(3):
        for a in range(3):
            c[a, k] = local[face_rows[k, tri], a]
    for a in range(3):
        m[a] = (c[a, 0] + c[a, 1] + c[a, 2]) / 3.0
        for k in range(3):
            o[a, k] = c[a, k] - m[a]


@kernel
def _ball_radius(o):
    """The padded largest centroid–corner distance of corner offsets ``o``."""
    r2 = 0.0
    for k in range(3):
        d2 = o[0, k] * o[0, k] + o[2, k] * o[2, k] + o[1, k] * o[1, k]
        r2 = max(r2, d2)
    return np.sqrt(r2) * GROW + PAD


@kernel
def _slab(o):
    """Unit normal (zero for a degenerate triangle) and the padded half-thickness of
    the slab through the centroid that holds the corners (offsets ``o``)."""
    ux, uy, uz = o[0, 1] - o[0, 0], o[1, 1] - o[1, 0], o[2, 1] - o[2, 0]
    vx, vy, vz = o[0, 2] - o[0, 0], o[1, 2] - o[1, 0], o[2, 2] - o[2, 0]
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    length = np.sqrt(nx * nx + nz * nz + ny * ny)
    if length > 0.0:
        nx, ny, nz = nx / length, ny / length, nz / length
    height = 0.0
    for k in range(3):
        height = max(height, abs(o[0, k] * nx + o[2, k] * nz + o[1, k] * ny))
    return nx, ny, nz, height * SLAB_GROW + PAD


@kernel
def _reaches(m, rad, lo, hi, root, root_radius):
    """Whether the ball (centre ``m``, radius ``rad``) reaches the box ``lo .. hi`` and
    the sphere (``root``, ``root_radius``)."""
    ox = max(max(lo[0] - m[0], m[0] - hi[0]), 0.0)
    oy = max(max(lo[1] - m[1], m[1] - hi[1]), 0.0)
    oz = max(max(lo[2] - m[2], m[2] - hi[2]), 0.0)
    if not ox * ox + oz * oz + oy * oy <= rad * rad:
        return False
    gx, gy, gz = m[0] - root[0], m[1] - root[1], m[2] - root[2]
    reach = rad + root_radius
    return gx * gx + gz * gz + gy * gy <= reach * reach


@kernel
def hand_triangles(leaf_triangles, touching, face_rows, local, lo, hi, root, root_radius):
    """The hand triangles that may reach an object, with their balls and slabs.

    ``leaf_triangles`` (n_leaves, L) are the hand's triangles per leaf (padded with
    -1), ``touching`` the leaves that reach the object's root sphere
    (:func:`near_leaves`), ``face_rows`` (3, F) the hand's faces as vertex-id rows and
    ``local`` (V, 3) its vertices in the object's frame; ``lo``, ``hi`` the object's
    box and ``root``, ``root_radius`` its root sphere there.

    Returns the triangles of the ``touching`` leaves whose balls reach the root sphere
    and the box, leaf by leaf: ``tris`` (n,) int64, ``corners`` (3, 3, n) (coordinate,
    corner, triangle), ``center`` (3, n) centroids, ``radius`` (n,) the largest
    centroid–corner distance, ``normal`` (3, n) unit normals (zero for a degenerate
    triangle) and ``thickness`` (n,) the largest corner height over the plane through
    the centroid (the slab holding the triangle), radii and thickness padded.
    """
    width = leaf_triangles.shape[1]
    cap = touching.shape[0] * width
    tris = np.empty(cap, np.int64)
    corners = np.empty((3, 3, cap))
    center = np.empty((3, cap))
    radius = np.empty(cap)
    normal = np.empty((3, cap))
    thickness = np.empty(cap)
    c = np.empty((3, 3))
    o = np.empty((3, 3))
    m = np.empty(3)
    n = 0
    for leaf in touching:
        for slot in range(width):
            tri = leaf_triangles[leaf, slot]
            if tri < 0:
                continue
            _gather(local, face_rows, tri, c, o, m)
            rad = _ball_radius(o)
            if not _reaches(m, rad, lo, hi, root, root_radius):
                continue
            tris[n] = tri
            corners[:, :, n] = c
            center[:, n] = m
            radius[n] = rad
            normal[0, n], normal[1, n], normal[2, n], thickness[n] = _slab(o)
            n += 1
    return (
        tris[:n].copy(),
        np.ascontiguousarray(corners[:, :, :n]),
        np.ascontiguousarray(center[:, :n]),
        radius[:n].copy(),
        np.ascontiguousarray(normal[:, :n]),
        thickness[:n].copy(),
    )


@kernel
def candidate_pairs(
    nodes, child_start, child_count, level_start, start, branching,
    triangles, tri_order, leaf_start, leaf_count,
    tris, corners, center, radius, normal, thickness,
):  # fmt: skip
    """Hand–object triangle pairs that may intersect (a superset of the hits).

    The object's tree comes as its node table and child, level, start-level and
    branching arguments, its triangles as their (F, 8) table in the tree's order (ball
    centre and radius, unit normal, plane offset), that order and the leaves' starts
    and counts (:func:`service.collision.broadphase.object_tables`); the hand
    triangles as :func:`hand_triangles` returns them. Each hand triangle descends the
    tree (sphere against sphere, the node against the triangle's slab, the ball
    against the node's slab); of each leaf reached, the object triangles are kept
    when the two balls overlap, the hand ball reaches the object triangle's plane and
    the object ball reaches the hand triangle's slab.

    Returns ``pairs`` (P, 2) int64, ``(hand triangle, object triangle)`` by hand
    triangle (in the order given), then object leaf and the leaf's triangles, and the
    hand triangle's ``corners`` (3, 3, P) of each pair.
    """
    stack, stack_level, leaves = scratch(level_start, start, branching)
    pairs = np.empty((max(64, 8 * center.shape[1]), 2), np.int64)
    count = 0
    for i in range(center.shape[1]):
        hx, hy, hz, rh = center[0, i], center[1, i], center[2, i], radius[i]
        nx, ny, nz, slack = normal[0, i], normal[1, i], normal[2, i], thickness[i]
        found = descend(
            nodes, child_start, child_count, level_start, start, True, True,
            hx, hy, hz, rh, nx, ny, nz, slack, stack, stack_level, leaves,
        )  # fmt: skip
        for j in range(found):
            first = leaf_start[leaves[j]]
            last = first + leaf_count[leaves[j]]
            if count + last - first > pairs.shape[0]:
                pairs = grown(pairs, count, max(2 * pairs.shape[0], count + last - first))
            for t in range(first, last):  # without branches, as in descend
                gx = triangles[t, 0] - hx
                gy = triangles[t, 1] - hy
                gz = triangles[t, 2] - hz
                ro = triangles[t, 3]
                reach = rh + ro
                plane = hx * triangles[t, 4] + hz * triangles[t, 6] + hy * triangles[t, 5]
                ok = gx * gx + gz * gz + gy * gy <= reach * reach
                ok &= abs(plane - triangles[t, 7]) <= rh
                ok &= abs(gx * nx + gz * nz + gy * ny) <= ro * GROW + PAD + slack
                pairs[count, 0] = i
                pairs[count, 1] = tri_order[t]
                count += ok
    out = np.empty((count, 2), np.int64)
    rows = np.empty((3, 3, count))
    for p in range(count):
        i = pairs[p, 0]
        out[p, 0] = tris[i]
        out[p, 1] = pairs[p, 1]
        for a in range(3):
            for k in range(3):
                rows[a, k, p] = corners[a, k, i]
    return out, rows
