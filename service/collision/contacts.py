"""Hand–object contacts: per hand segment, a point, the object's normal and a depth.

:func:`collide` runs one frame: refit the hand's sphere tree, then per placed object
the broad phase (sphere trees, :mod:`service.collision.spheres`), the CGA narrow phase
(:mod:`service.collision.narrowphase`), penetration depths (signed distances,
:mod:`service.collision.distance`) and the "about to touch" distances.

Frames: the hand's tree lives in the world frame (refit once per frame for all
objects); everything per object (narrow phase, distances) runs in the **object's
frame**, where the object's tree and tables were built, with the hand's vertices
moved there by the inverse pose. Results (points, normals, segments) are returned in
the **world** frame.

Contact rules, per (hand segment label, object):

* **point**: of the intersection segments of the label's intersecting triangle pairs,
  the midpoint nearest the centroid of all their midpoints (a point on both surfaces,
  central to the contact patch, never a triangle vertex in general). A label with no
  intersecting pair but vertices inside a watertight object (a piece of hand wholly
  inside) gets the closest surface point of its deepest vertex.
* **normal**: the object's outward unit face normal of the object triangle of that
  pair (the surface normal at the point; never the hand's). For the wholly-inside
  case, the angle-weighted pseudo-normal of the closest feature.
* **depth** ``>= 0``: the largest distance to the object's surface over the label's
  hand vertices inside the object; the candidates are the vertices in the object's
  box and root sphere. Watertight objects: "inside" is exact (pseudo-normal sign), so
  hand pieces wholly inside count, and give a contact even without intersecting pairs.
  Open meshes have no inside: a vertex counts when it lies behind its nearest piece of
  surface (pseudo-normal side), only labels with intersecting pairs get a contact, and
  the depth is measured against the surface only.
* **near**: labels without contact whose vertices come within ``margin`` of the object
  get a :class:`NearSegment` with the smallest vertex–surface distance (an upper bound
  of the true mesh distance, equal to it where a hand vertex is the closest feature).

Broad phase per object: the roots (with the margin) first; then the hand's leaves
against the object's root sphere (these also bound the vertices that can come within
the margin); then every hand triangle of the leaves that reach it descends the
object's tree (:func:`~service.collision.spheres.ball_leaf_pairs`) as a ball with the
slab of its plane, meeting each node's sphere and, near the leaves, the node's own slab
(:class:`~service.collision.distance.SurfaceTables`); the object triangles of the
leaves reached are kept when the triangle balls overlap, the hand ball reaches the
object triangle's plane and the object ball the hand triangle's slab. Every test only
drops pairs that cannot touch (a ball or a slab holds its triangle), so the narrow
phase decides exactly the pairs it would decide on all pairs: the results are those of
an all-pairs test.

Depths are found without a signed distance for every candidate vertex: an upper bound
``u(v)`` of each vertex's distance comes first, then rounds of exact queries on each
label's candidates with the largest ``u`` (4, then all whose ``u`` still reaches the
label's verified depth); a candidate with ``u(v)`` below it cannot change the depth.
``u(v)`` is the distance to the vertex's nearest object triangle of an earlier frame,
which the collider remembers per object (while the vertex stays within 1 cm of where it
was), else a greedy descent. Bounds only prune searches, so no result depends on the
memory (ties are broken by vertex id, as in one exact pass over all candidates).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from service.collision.distance import (
    _greedy,
    nearest_surface_points,
    signed_distances,
    surface_tables,
    triangle_upper_bounds,
)
from service.collision.hand import HandCollider
from service.collision.narrowphase import _cross_rows, _dot_rows, _intersect_rows
from service.collision.spheres import ball_leaf_pairs, rigid_parts
from service.errors import InvalidInput

__all__ = ["DEFAULT_MARGIN", "CollisionResult", "Contact", "NearSegment", "collide"]

#: Default "about to touch" margin, metres.
DEFAULT_MARGIN = 0.005


@dataclass(frozen=True, eq=False)
class Contact:
    """One hand segment touching one object (world frame).

    Attributes
    ----------
    object_id : str
    label : int
        Index into the hand's label names (``service.hand.joints.SEGMENT_LABELS``).
    finger : str
        ``"palm"``, ``"thumb"``, ``"index"``, ``"middle"``, ``"ring"`` or ``"pinky"``.
    segment : str or None
        ``"PP"``, ``"MP"``, ``"DP"``; None for the palm.
    point : (3,) float64
        Contact point on the intersection segments (see the module notes).
    normal : (3,) float64
        The object's outward unit surface normal at ``point``.
    depth : float
        Penetration depth, metres, ``>= 0``.
    triangle_pairs : int
        Number of intersecting (hand triangle, object triangle) pairs of the segment.
    """

    object_id: str
    label: int
    finger: str
    segment: str | None
    point: np.ndarray
    normal: np.ndarray
    depth: float
    triangle_pairs: int


@dataclass(frozen=True, eq=False)
class NearSegment:
    """A hand segment not touching an object but within the margin (world frame).

    Attributes
    ----------
    object_id : str
    label : int
    finger : str
    segment : str or None
    distance : float
        Smallest distance from one of the segment's vertices to the object, metres.
    hand_point : (3,) float64
        That vertex.
    object_point : (3,) float64
        Its closest point on the object.
    """

    object_id: str
    label: int
    finger: str
    segment: str | None
    distance: float
    hand_point: np.ndarray
    object_point: np.ndarray


@dataclass(frozen=True, eq=False)
class CollisionResult:
    """Everything :func:`collide` found in one frame.

    Attributes
    ----------
    contacts : list of Contact
        Grouped per (label, object), objects in input order, labels ascending.
    near : list of NearSegment
    pairs : list of (P, 2) int64
        Per input object, the intersecting ``(hand triangle, object triangle)`` pairs,
        sorted.
    segments : list of (P, 2, 3) float64
        Per input object, the intersection segment of each pair (world frame).
    timings : dict of str to float
        Milliseconds: ``refit``, ``broad``, ``narrow``, ``depth``, ``near``, ``total``.
    """

    contacts: list[Contact]
    near: list[NearSegment]
    pairs: list[np.ndarray]
    segments: list[np.ndarray]
    timings: dict[str, float] = field(default_factory=dict)


def _group_starts(sorted_ids: np.ndarray) -> np.ndarray:
    change = np.ones(sorted_ids.shape[0], dtype=bool)
    change[1:] = sorted_ids[1:] != sorted_ids[:-1]
    return change.nonzero()[0]


_ONE_PASS = 32  # up to this many candidate vertices, one exact pass beats the rounds
#: A vertex's remembered nearest triangle bounds its distance while the vertex stays
#: this close (object frame, metres) to where it was when that triangle was found.
_MEMORY_REACH = 0.01


class _Depths:
    """Exact signed distances of the few vertices needed for per-label depths.

    Upper bounds of the distances come from ``memory``, each vertex's nearest object
    triangle when it was last computed (the collider keeps it between frames), or a
    greedy descent for vertices never computed. Bounds only prune the searches: the
    depths, the deepest vertices (the lowest vertex id on ties) and the distances are
    the same whatever the memory holds.
    """

    def __init__(self, hand: HandCollider, obj, local, candidates, memory):
        self.obj = obj
        self.tables = surface_tables(obj)
        self.local = local
        self.memory = memory
        n_v = local.shape[0]
        self.signed = np.full(n_v, np.nan)
        self.closest = np.zeros((n_v, 3))
        self.normal = np.zeros((n_v, 3))
        self.depth = np.zeros(hand.n_labels)
        self.deepest = np.full(hand.n_labels, -1, dtype=np.int64)
        rows = hand.label_vertex[candidates[hand.label_vertex[:, 1]]]
        if not rows.shape[0]:
            return
        ids = candidates.nonzero()[0]
        if ids.shape[0] <= _ONE_PASS:
            self._exact(ids, self.bounds(ids))
            self._update(rows)
            return
        bound = np.zeros(n_v)
        bound[ids] = self.bounds(ids)
        self._rounds(rows, bound)

    def bounds(self, ids: np.ndarray) -> np.ndarray:
        """(n,) upper bounds of the distances of vertices ``ids``.

        The distance to the remembered triangle where the vertex moved less than
        :data:`_MEMORY_REACH` since (so the bound is off by at most twice that), a
        greedy descent elsewhere.
        """
        triangles, where = self.memory
        last = triangles.take(ids)
        points = self.local.take(ids, axis=0)
        moved = points - where.take(ids, axis=0)
        known = (last >= 0) & (_sq(moved) <= _MEMORY_REACH * _MEMORY_REACH)
        if known.all():
            return triangle_upper_bounds(self.tables, points, last)
        bound = np.empty(ids.shape[0])
        if known.any():
            bound[known] = triangle_upper_bounds(self.tables, points[known], last[known])
        fresh = ~known
        bound[fresh], triangles[ids[fresh]] = _greedy(self.obj.tree, self.tables, points[fresh])
        where[ids[fresh]] = points[fresh]
        return bound

    def remember(self, ids: np.ndarray, triangles: np.ndarray) -> None:
        """Vertices ``ids`` are nearest to ``triangles`` (-1: keep what is known)."""
        found = triangles >= 0
        ids = ids[found]
        self.memory[0][ids] = triangles[found]
        self.memory[1][ids] = self.local[ids]

    def _exact(self, query: np.ndarray, upper) -> None:
        sd = signed_distances(self.obj, self.local[query], upper=upper)
        self.signed[query] = sd.distance
        self.closest[query] = sd.closest
        self.normal[query] = sd.normal
        self.remember(query, sd.triangle)

    def _update(self, rows: np.ndarray) -> None:
        """Per label, the largest depth over the vertices computed so far."""
        label, vertex = rows[:, 0], rows[:, 1]
        inside = self.signed[vertex] < 0  # NaN (not computed) compares False
        if not inside.any():
            return
        lab_in, ver_in = label[inside], vertex[inside]
        reach = -self.signed[ver_in]
        order = np.lexsort((-reach, lab_in))  # rows are sorted by vertex within a label
        first = order[_group_starts(lab_in[order])]
        self.depth[lab_in[first]] = reach[first]
        self.deepest[lab_in[first]] = ver_in[first]

    def _rounds(self, rows: np.ndarray, bound: np.ndarray) -> None:
        """Round 1: each label's 4 candidates with the largest bound; round 2: the rest
        whose bound still reaches the label's verified depth."""
        label, vertex = rows[:, 0], rows[:, 1]
        for per_label in (4, None):
            todo = (bound[vertex] >= self.depth[label]) & np.isnan(self.signed[vertex])
            if not todo.any():
                return
            lab, ver = label[todo], vertex[todo]
            if per_label is not None:
                order = np.lexsort((-bound[ver], lab))
                lab, ver = lab[order], ver[order]
                starts = _group_starts(lab)
                rank = np.arange(lab.shape[0]) - np.repeat(
                    starts, np.diff(np.append(starts, lab.shape[0]))
                )
                ver = ver[rank < per_label]
            query = np.unique(ver)
            self._exact(query, bound[query])
            self._update(rows)


def _label_points(hand, pairs, segments, normals_obj):
    """Per label with pairs: count, contact point and normal (object frame)."""
    labels = hand.face_labels[pairs[:, 0]]
    order = np.argsort(labels, kind="stable")
    labels, mid = labels[order], segments[order].mean(axis=1)
    obj_tri = pairs[order, 1]
    starts = _group_starts(labels)
    counts = np.diff(np.append(starts, labels.shape[0]))
    centroid = np.add.reduceat(mid, starts, axis=0) / counts[:, None]
    d2 = ((mid - np.repeat(centroid, counts, axis=0)) ** 2).sum(axis=1)
    best = np.lexsort((d2, labels))[starts]
    return labels[starts], counts, mid[best], normals_obj[obj_tri[best]]


def _object_frame_contacts(hand, obj, local, pairs, segments, memory, subset):
    """Contacts of one object as ``(label, point, normal, depth, count)``, object frame,
    and the :class:`_Depths` computed on the way."""
    candidates = _near_object(obj, local, 0.0, subset)
    if not obj.watertight:  # only labels that cut the surface can have a depth
        cutting = np.zeros(hand.n_labels, dtype=bool)
        cutting[hand.face_labels[pairs[:, 0]]] = True
        keep = np.zeros(local.shape[0], dtype=bool)
        lv = hand.label_vertex
        keep[lv[cutting[lv[:, 0]], 1]] = True
        candidates &= keep
    depths = _Depths(hand, obj, local, candidates, memory)
    found = []
    with_pairs = np.zeros(hand.n_labels, dtype=bool)
    if pairs.shape[0]:
        labels, counts, points, normals = _label_points(hand, pairs, segments, obj.face_normals)
        with_pairs[labels] = True
        for lab, count, point, normal in zip(labels, counts, points, normals, strict=True):
            found.append((int(lab), point, normal, float(depths.depth[lab]), int(count)))
    if obj.watertight:
        for lab in ((depths.depth > 0) & ~with_pairs).nonzero()[0]:
            v = depths.deepest[lab]
            found.append(
                (int(lab), depths.closest[v], depths.normal[v], float(depths.depth[lab]), 0)
            )
    found.sort(key=lambda item: item[0])
    return found, depths


def _near_object(obj, local: np.ndarray, margin: float, subset: np.ndarray) -> np.ndarray:
    """(V,) whether each vertex is in the object's box and root sphere, grown by margin.

    Only the vertices ``subset`` are tested (the others are known to be out).
    """
    lo, hi = obj.bounds[0] - margin, obj.bounds[1] + margin
    points = local.take(subset, axis=0)
    gap = points - obj.tree.centers[0]
    reach = obj.tree.radii[0] + margin
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    inside = np.zeros(local.shape[0], dtype=bool)
    inside[subset] = (
        (x >= lo[0])
        & (x <= hi[0])
        & (y >= lo[1])
        & (y <= hi[1])
        & (z >= lo[2])
        & (z <= hi[2])
        & (_sq(gap) <= reach * reach)
    )
    return inside


def _near_segments(hand, obj, local, touching, margin, depths, subset):
    """Labels not touching within ``margin``: ``(label, distance, vertex, closest)``.

    Vertices whose distance ``depths`` already knows reuse it; the others get one
    search for all, each bounded by its remembered nearest triangle and by the best
    bound of its labels: a vertex farther than every vertex's bound of each of its
    labels cannot be the nearest of any, so only the vertices that can be are found
    exactly (ties included), the others may come back not found or farther.
    """
    if touching.all():
        return []
    lv = hand.label_vertex
    close = _near_object(obj, local, margin, subset)
    rows = lv[close[lv[:, 1]] & ~touching[lv[:, 0]]]
    if not rows.shape[0]:
        return []
    ids = np.unique(rows[:, 1])
    slot = np.searchsorted(ids, rows[:, 1])
    known = depths.signed.take(ids)
    done = ~np.isnan(known)
    dist = np.abs(known)
    dist[dist > margin] = np.inf
    cp = depths.closest.take(ids, axis=0)
    todo = (~done).nonzero()[0]
    if todo.shape[0]:
        query = ids[todo]
        bound = dist.copy()
        bound[todo] = depths.bounds(query)
        # rows are sorted by label: each label's best bound, then per vertex the
        # largest over its labels (a vertex on a border belongs to two)
        starts = _group_starts(rows[:, 0])
        best = np.minimum.reduceat(bound.take(slot), starts)
        reach = np.zeros(ids.shape[0])
        np.maximum.at(reach, slot, np.repeat(best, np.diff(np.append(starts, slot.shape[0]))))
        upper = np.minimum(np.minimum(bound.take(todo), reach.take(todo)), margin)
        tri, cp[todo], dist[todo], _ = nearest_surface_points(
            obj.tree, depths.tables, local[query], max_distance=margin, upper=upper
        )
        depths.remember(query, tri)
    d = dist[slot]
    ok = np.isfinite(d)
    rows, d, slot = rows[ok], d[ok], slot[ok]
    if not rows.shape[0]:
        return []
    order = np.lexsort((d, rows[:, 0]))
    first = order[_group_starts(rows[order, 0])]
    return [
        (int(lab), float(dd), local[ids[k]], cp[k])
        for lab, k, dd in zip(rows[first, 0], slot[first], d[first], strict=True)
    ]


def _near_leaves(leaves, obj, rotation, shift, margin):
    """The hand's leaves (compute order) whose spheres come within ``margin`` of the
    object's root sphere, and those that reach it (world frame, padded for rounding)."""
    centers, radii = leaves
    gap = centers - (rotation @ obj.tree.centers[0] + shift)[:, None]
    d2 = gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2]
    reach = (radii + (obj.tree.radii[0] + margin)) * (1.0 + 1e-12) + 1e-15
    near = (d2 <= reach * reach).nonzero()[0]
    reach = (radii.take(near) + obj.tree.radii[0]) * (1.0 + 1e-12) + 1e-15
    return near, near[d2.take(near) <= reach * reach]


def _hand_triangles(hand, touching_leaves, obj, local):
    """The hand triangles that may reach the object, with their balls and slabs.

    The triangles of the hand leaves that reach the object's root sphere: ball
    (centroid, largest corner distance, padded for rounding), against the root sphere
    and the object's box (object frame), and the slab of the triangle's plane (unit
    normal through the centroid, half-thickness the largest corner height: the
    rounding of the plane). Arrays on coordinate rows: ``corners`` (3, 3, n),
    ``center`` and ``normal`` (3, n).
    """
    tris = hand._leaf_triangles_compute.take(touching_leaves, axis=0).ravel()
    tris = tris[tris >= 0]
    corners = local.T.take(hand._face_rows.take(tris, axis=1), axis=1)
    center = corners[:, 0] + corners[:, 1]
    center += corners[:, 2]
    center /= 3.0
    offset = corners - center[:, None, :]
    r2 = _dot_rows(offset, offset)
    radius = np.sqrt(np.maximum(np.maximum(r2[0], r2[1]), r2[2])) * (1.0 + 1e-12) + 1e-15
    lo, hi = obj.bounds
    out = np.maximum(np.maximum(lo[:, None] - center, center - hi[:, None]), 0.0)
    gap = center - obj.tree.centers[0][:, None]
    reach = radius + obj.tree.radii[0]
    ok = (_dot_rows(out, out) <= radius * radius) & (_dot_rows(gap, gap) <= reach * reach)
    keep = ok.nonzero()[0]
    tris, radius = tris.take(keep), radius.take(keep)
    corners, center, offset = (
        corners.take(keep, axis=2),
        center.take(keep, axis=1),
        offset.take(keep, axis=2),
    )
    normal = _cross_rows(offset[:, 1] - offset[:, 0], offset[:, 2] - offset[:, 0])
    length = np.sqrt(_dot_rows(normal, normal))
    normal /= np.where(length > 0.0, length, 1.0)
    height = np.abs(_dot_rows(offset, normal[:, None, :]))
    height = np.maximum(np.maximum(height[0], height[1]), height[2])
    return tris, corners, center, radius, normal, height * (1.0 + 1e-9) + 1e-15


def _candidates(hand, touching_leaves, obj, local):
    """Hand–object triangle pairs that may intersect (a superset of the hits).

    The hand triangles near the object (:func:`_hand_triangles`) descend the object's
    tree (:func:`ball_leaf_pairs`: sphere against sphere, and the node against the
    hand triangle's slab); each pair with an object leaf gives the leaf's triangles,
    kept when the two triangle balls overlap, the hand ball reaches the object
    triangle's plane and the object ball reaches the hand triangle's slab. Each test
    only drops pairs that cannot touch (a ball or a slab holds its triangle).

    Returns ``(P, 2)`` pairs ``(hand triangle, object triangle)`` and the hand
    triangle's corners of each, (3, 3, P) coordinate rows.
    """
    tris, corners, center, radius, normal, thickness = _hand_triangles(
        hand, touching_leaves, obj, local
    )
    if not tris.shape[0]:
        return np.zeros((0, 2), dtype=np.int64), np.zeros((3, 3, 0))
    tables = surface_tables(obj)
    ball, leaf = ball_leaf_pairs(
        obj.tree,
        center.T,
        radius,
        normal.T,
        thickness,
        (tables.node_normal_columns, tables.node_thickness),
    )
    width = tables.leaf_triangles.shape[1]
    co = tables.leaf_triangles.take(leaf, axis=0).ravel()
    ball = ball.repeat(width)
    real = (co >= 0).nonzero()[0]
    co, ball = co.take(real), ball.take(real)
    hc = center.take(ball, axis=1)
    rh = radius.take(ball)
    ro = tables.radii.take(co)
    gap = tables.center_columns.take(co, axis=1)
    gap -= hc
    reach = rh + ro
    lift = np.abs(_dot_rows(hc, tables.normal_columns.take(co, axis=1)) - obj.face_offsets.take(co))
    side = np.abs(_dot_rows(gap, normal.take(ball, axis=1)))
    ok = (_dot_rows(gap, gap) <= reach * reach) & (lift <= rh)
    ok &= side <= ro * (1.0 + 1e-12) + 1e-15 + thickness.take(ball)
    keep = ok.nonzero()[0]
    ball = ball.take(keep)
    return np.stack([tris.take(ball), co.take(keep)], axis=1), corners.take(ball, axis=2)


def _sq(v: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", v, v)


def collide(
    hand: HandCollider,
    vertices,
    objects,
    margin: float = DEFAULT_MARGIN,
) -> CollisionResult:
    """Contacts between a skinned hand and placed objects, one frame.

    Parameters
    ----------
    hand : HandCollider
    vertices : (V, 3) float64
        This frame's skinned hand vertices, world frame.
    objects : sequence of (ObjectModel, (4, 4) float64)
        Each object with its rigid pose (object frame to world, column vectors).
    margin : float
        "About to touch" distance, metres, ``>= 0`` (default 5 mm).

    Returns
    -------
    CollisionResult
    """
    t_start = time.perf_counter()
    margin = float(margin)
    if not np.isfinite(margin) or margin < 0.0:
        raise InvalidInput(f"expected `margin` to be a finite number >= 0, got {margin}")
    vertices = np.asarray(vertices, dtype=np.float64)
    leaf_centers, leaf_radii, root_center, root_radius = hand._refitter.leaves_and_root(vertices)
    timings = dict.fromkeys(("refit", "broad", "narrow", "depth", "near"), 0.0)
    t_last = time.perf_counter()
    timings["refit"] = t_last - t_start
    contacts, near, all_pairs, all_segments = [], [], [], []
    seen = []  # the objects so far (one memory per placement of an object)

    def lap(name):
        nonlocal t_last
        now = time.perf_counter()
        timings[name] += now - t_last
        t_last = now

    for item in objects:
        try:
            obj, pose = item
        except (TypeError, ValueError):
            raise InvalidInput("expected `objects` to hold (ObjectModel, pose) pairs") from None
        rotation, shift = rigid_parts(pose, "an object pose")
        all_pairs.append(np.zeros((0, 2), dtype=np.int64))
        all_segments.append(np.zeros((0, 2, 3)))
        gap = rotation @ obj.tree.centers[0] + shift - root_center
        if np.sqrt(gap @ gap) > root_radius + obj.tree.radii[0] + margin:
            lap("broad")
            continue  # roots apart: nothing within the margin
        local = (vertices - shift) @ rotation
        near_leaves, touching_leaves = _near_leaves(
            (leaf_centers, leaf_radii), obj, rotation, shift, margin
        )
        # the only vertices that can be within the margin of the object
        subset = np.unique(hand._leaf_vertices_compute.take(near_leaves, axis=1))
        candidates, corners = _candidates(hand, touching_leaves, obj, local)
        lap("broad")
        pairs = np.zeros((0, 2), dtype=np.int64)
        segments = np.zeros((0, 2, 3))
        if candidates.shape[0]:
            tables = surface_tables(obj)
            result = _intersect_rows(
                corners,
                tables.triangle_rows,
                candidates[:, 1],
                tables.normal_columns,
                obj.face_offsets,
            )
            pairs, segments = candidates[result.hit], result.segment[result.hit]
            order = np.lexsort((pairs[:, 1], pairs[:, 0]))
            pairs, segments = pairs[order], segments[order]
            lap("narrow")
        memory = hand._nearest_memory(obj, seen.count(obj))
        seen.append(obj)
        found, depths = _object_frame_contacts(hand, obj, local, pairs, segments, memory, subset)
        lap("depth")
        touching = np.zeros(hand.n_labels, dtype=bool)
        touching[[item[0] for item in found]] = True
        close = _near_segments(hand, obj, local, touching, margin, depths, subset)
        for lab, point, normal, depth, count in found:
            finger, segment = hand.finger_segment(lab)
            contacts.append(
                Contact(
                    obj.id,
                    lab,
                    finger,
                    segment,
                    rotation @ point + shift,
                    rotation @ normal,
                    depth,
                    count,
                )
            )
        for lab, dist, hand_point, obj_point in close:
            finger, segment = hand.finger_segment(lab)
            near.append(
                NearSegment(
                    obj.id,
                    lab,
                    finger,
                    segment,
                    dist,
                    rotation @ hand_point + shift,
                    rotation @ obj_point + shift,
                )
            )
        all_pairs[-1] = pairs
        all_segments[-1] = segments @ rotation.T + shift
        lap("near")
    timings = {name: 1e3 * value for name, value in timings.items()}
    timings["total"] = 1e3 * (time.perf_counter() - t_start)
    return CollisionResult(contacts, near, all_pairs, all_segments, timings)
