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

Broad phase per object: the roots (with the margin) first, then the sphere trees at
margin 0; the candidate triangle pairs of overlapping leaves are thinned by each hand
triangle's ball against the object triangle's ball and plane (exact: a ball holds its
triangle) before the narrow phase.

Depths are found without a signed distance for every candidate vertex: a cheap
greedy upper bound ``u(v)`` of each vertex's distance comes first, then rounds of exact
queries on each label's candidates with the largest ``u`` (4, 8, 16, ... per label); a
candidate with ``u(v)`` not above the label's best verified depth cannot change it
and is dropped.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from service.collision.distance import (
    greedy_upper_bounds,
    nearest_surface_points,
    signed_distances,
    surface_tables,
)
from service.collision.hand import HandCollider
from service.collision.narrowphase import triangles_intersect
from service.collision.spheres import candidate_triangle_pairs, overlapping_leaf_pairs
from service.errors import InvalidInput

__all__ = ["DEFAULT_MARGIN", "CollisionResult", "Contact", "NearSegment", "collide"]

#: Default "about to touch" margin, metres.
DEFAULT_MARGIN = 0.005
_RIGID_ATOL = 1e-6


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


def _pose(pose) -> tuple[np.ndarray, np.ndarray]:
    matrix = np.asarray(pose, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise InvalidInput(f"expected an object pose of shape (4, 4), got {matrix.shape}")
    if not np.isfinite(matrix).all():
        raise InvalidInput("expected a finite object pose, got NaN or infinity")
    rotation = matrix[:3, :3]
    if (
        np.abs(matrix[3] - [0.0, 0.0, 0.0, 1.0]).max() > _RIGID_ATOL
        or np.abs(rotation.T @ rotation - np.eye(3)).max() > _RIGID_ATOL
        or np.linalg.det(rotation) <= 0.0
    ):
        raise InvalidInput(
            "expected a rigid object pose (rotation and translation, last row [0, 0, 0, 1])"
        )
    return rotation, matrix[:3, 3]


def _group_starts(sorted_ids: np.ndarray) -> np.ndarray:
    change = np.ones(sorted_ids.shape[0], dtype=bool)
    change[1:] = sorted_ids[1:] != sorted_ids[:-1]
    return np.flatnonzero(change)


_ONE_PASS = 96  # up to this many candidate vertices, one exact pass beats the rounds


class _Depths:
    """Exact signed distances of the few vertices needed for per-label depths."""

    def __init__(self, hand: HandCollider, obj, local: np.ndarray, candidates: np.ndarray):
        self.obj = obj
        self.local = local
        n_v = local.shape[0]
        self.signed = np.full(n_v, np.nan)
        self.closest = np.zeros((n_v, 3))
        self.normal = np.zeros((n_v, 3))
        self.depth = np.zeros(hand.n_labels)
        self.deepest = np.full(hand.n_labels, -1, dtype=np.int64)
        rows = hand.label_vertex[candidates[hand.label_vertex[:, 1]]]
        if not rows.shape[0]:
            return
        ids = np.flatnonzero(candidates)
        if ids.shape[0] <= _ONE_PASS:
            self._exact(ids, None)
            self._update(rows)
            return
        bound = np.zeros(n_v)
        bound[ids] = greedy_upper_bounds(obj.tree, surface_tables(obj), local[ids])
        self._rounds(rows, bound)

    def _exact(self, query: np.ndarray, upper) -> None:
        sd = signed_distances(self.obj, self.local[query], upper=upper)
        self.signed[query] = sd.distance
        self.closest[query] = sd.closest
        self.normal[query] = sd.normal

    def _update(self, rows: np.ndarray) -> None:
        label, vertex = rows[:, 0], rows[:, 1]
        inside = self.signed[vertex] < 0  # NaN (not computed) compares False
        if not inside.any():
            return
        lab_in, ver_in = label[inside], vertex[inside]
        reach = -self.signed[ver_in]
        order = np.lexsort((-reach, lab_in))
        first = order[_group_starts(lab_in[order])]
        better = reach[first] > self.depth[lab_in[first]]
        self.depth[lab_in[first][better]] = reach[first][better]
        self.deepest[lab_in[first][better]] = ver_in[first][better]

    def _rounds(self, rows: np.ndarray, bound: np.ndarray) -> None:
        """Round 1: each label's 4 candidates with the largest bound; round 2: the rest
        whose bound still exceeds the label's verified depth."""
        label, vertex = rows[:, 0], rows[:, 1]
        for per_label in (4, None):
            todo = (bound[vertex] > self.depth[label]) & np.isnan(self.signed[vertex])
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


def _object_frame_contacts(hand, obj, local, pairs, segments):
    """Contacts of one object as ``(label, point, normal, depth, count)``, object frame."""
    candidates = _near_object(obj, local, 0.0)
    if not obj.watertight:  # only labels that cut the surface can have a depth
        cutting = np.zeros(hand.n_labels, dtype=bool)
        cutting[hand.face_labels[pairs[:, 0]]] = True
        keep = np.zeros(local.shape[0], dtype=bool)
        lv = hand.label_vertex
        keep[lv[cutting[lv[:, 0]], 1]] = True
        candidates &= keep
    depths = _Depths(hand, obj, local, candidates)
    found = []
    with_pairs = np.zeros(hand.n_labels, dtype=bool)
    if pairs.shape[0]:
        labels, counts, points, normals = _label_points(hand, pairs, segments, obj.face_normals)
        with_pairs[labels] = True
        for lab, count, point, normal in zip(labels, counts, points, normals, strict=True):
            found.append((int(lab), point, normal, float(depths.depth[lab]), int(count)))
    if obj.watertight:
        for lab in np.flatnonzero((depths.depth > 0) & ~with_pairs):
            v = depths.deepest[lab]
            found.append(
                (int(lab), depths.closest[v], depths.normal[v], float(depths.depth[lab]), 0)
            )
    found.sort(key=lambda item: item[0])
    return found


def _near_object(obj, local: np.ndarray, margin: float) -> np.ndarray:
    """(V,) whether each vertex is in the object's box and root sphere, grown by margin."""
    lo, hi = obj.bounds[0] - margin, obj.bounds[1] + margin
    gap = local - obj.tree.centers[0]
    reach = obj.tree.radii[0] + margin
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    return (
        (x >= lo[0])
        & (x <= hi[0])
        & (y >= lo[1])
        & (y <= hi[1])
        & (z >= lo[2])
        & (z <= hi[2])
        & (_sq(gap) <= reach * reach)
    )


def _near_segments(hand, obj, local, touching, margin):
    """Labels not touching within ``margin``: ``(label, distance, vertex, closest)``."""
    if touching.all():
        return []
    lv = hand.label_vertex
    close = _near_object(obj, local, margin)
    rows = lv[close[lv[:, 1]] & ~touching[lv[:, 0]]]
    if not rows.shape[0]:
        return []
    ids = np.unique(rows[:, 1])
    # the margin is itself an upper bound of every distance that matters here
    _, cp, dist, _ = nearest_surface_points(
        obj.tree,
        surface_tables(obj),
        local[ids],
        max_distance=margin,
        upper=np.full(ids.shape[0], margin),
    )
    slot = np.searchsorted(ids, rows[:, 1])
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


def _triangle_balls(vertices: np.ndarray, corners: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Balls around triangles: centroids (F, 3) and radii (F,), padded for rounding.

    ``corners`` are the three (F,) vertex-id columns of the faces.
    """
    a, b, c = (np.take(vertices, k, axis=0) for k in corners)
    centers = (a + b + c) / 3.0
    r2 = np.maximum(np.maximum(_sq(a - centers), _sq(b - centers)), _sq(c - centers))
    return centers, np.sqrt(r2) * (1.0 + 1e-12) + 1e-15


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
    tree = hand.refit(vertices)
    timings = dict.fromkeys(("refit", "broad", "narrow", "depth", "near"), 0.0)
    t_last = time.perf_counter()
    timings["refit"] = t_last - t_start
    contacts, near, all_pairs, all_segments = [], [], [], []
    balls = None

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
        rotation, shift = _pose(pose)
        all_pairs.append(np.zeros((0, 2), dtype=np.int64))
        all_segments.append(np.zeros((0, 2, 3)))
        gap = rotation @ obj.tree.centers[0] + shift - tree.centers[0]
        if np.sqrt(gap @ gap) > tree.radii[0] + obj.tree.radii[0] + margin:
            lap("broad")
            continue  # roots apart: nothing within the margin
        local = (vertices - shift) @ rotation
        leaf_pairs = overlapping_leaf_pairs(tree, obj.tree, pose, 0.0)
        lap("broad")
        pairs = np.zeros((0, 2), dtype=np.int64)
        segments = np.zeros((0, 2, 3))
        if leaf_pairs.shape[0]:
            candidates = candidate_triangle_pairs(tree, obj.tree, leaf_pairs=leaf_pairs)
            if balls is None:
                balls = _triangle_balls(vertices, hand.corner_columns)
            tables = surface_tables(obj)
            # triangle balls: the hand's against the object's, and against its plane
            ch, co = candidates[:, 0], candidates[:, 1]
            hc = (np.take(balls[0], ch, axis=0) - shift) @ rotation
            rh = np.take(balls[1], ch)
            gap = hc - np.take(tables.centers, co, axis=0)
            reach = rh + np.take(tables.radii, co)
            height = np.einsum("ij,ij->i", hc, np.take(obj.face_normals, co, axis=0))
            height -= np.take(obj.face_offsets, co)
            keep = np.flatnonzero((_sq(gap) <= reach * reach) & (np.abs(height) <= rh))
            candidates = np.take(candidates, keep, axis=0)
            lap("broad")
            result = triangles_intersect(
                local,
                hand.faces,
                obj.vertices,
                obj.faces,
                candidates,
                normals_b=obj.face_normals,
                offsets_b=obj.face_offsets,
            )
            pairs, segments = candidates[result.hit], result.segment[result.hit]
            order = np.lexsort((pairs[:, 1], pairs[:, 0]))
            pairs, segments = pairs[order], segments[order]
            lap("narrow")
        found = _object_frame_contacts(hand, obj, local, pairs, segments)
        lap("depth")
        touching = np.zeros(hand.n_labels, dtype=bool)
        touching[[item[0] for item in found]] = True
        close = _near_segments(hand, obj, local, touching, margin)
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
