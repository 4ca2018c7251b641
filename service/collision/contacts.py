"""Hand–object contacts: per hand segment, a point, the object's normal and a depth.

:func:`collide` runs one frame: refit the hand's sphere tree, then per placed object
the broad phase (sphere trees, :mod:`service.collision.broadphase`), the CGA narrow phase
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
  never a triangle vertex in general). Where a fingertip presses into a closed surface
  the intersection is a ring around the patch, so the point lies on the ring, not at
  the patch's centre, and on a small curved object its normal is tilted from the
  patch's by the object's curvature over the ring's radius (about 25° on a 3 mm bead
  pressed 0.4 mm). A label with no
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

Broad phase per object (:mod:`service.collision.broadphase`): the roots (with the
margin) first; then the hand's leaves against the object's root sphere (these also
bound the vertices that can come within the margin); then every hand triangle of the
leaves that reach it descends the object's tree as a ball with the slab of its plane,
and the object triangles of the leaves reached that may touch it are kept. Every test
only drops pairs that cannot touch (a ball or a slab holds its triangle), so the narrow
phase decides exactly the pairs it would decide on all pairs: the results are those of
an all-pairs test.

Depths are found without a signed distance for every candidate vertex: an upper bound
``u(v)`` of each vertex's distance comes first, then each label takes its candidates by
decreasing ``u`` and computes exact signed distances (a compiled tree descent, shared
by the labels of a border vertex) until ``u(v)`` falls below the label's depth so far:
such a candidate, and every later one, cannot change the depth. ``u(v)`` is the
distance to the vertex's nearest object triangle of an earlier frame, which the
collider remembers per object (while the vertex stays within 1 cm of where it was),
else a greedy descent. Bounds only prune searches, so no result depends on the memory
(ties are broken by vertex id, as in one exact pass over all candidates).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from service.collision.broadphase import broad_phase
from service.collision.hand import HandCollider, HandSpheres
from service.collision.kernels import contact, distance, passes, read_only
from service.collision.narrowphase import intersecting_pairs
from service.collision.objects import ObjectCollision
from service.errors import InvalidInput
from service.hand.transforms import rigid_parts

__all__ = [
    "DEFAULT_MARGIN",
    "MEMORY_REACH",
    "CollisionResult",
    "Contact",
    "NearSegment",
    "ObjectContacts",
    "VertexDistances",
    "collide",
    "near_segments",
    "near_vertices",
    "object_contacts",
]

#: Default "about to touch" margin, metres.
DEFAULT_MARGIN = 0.005
#: A vertex's remembered nearest triangle bounds its distance while the vertex stays
#: this close (object frame, metres) to where it was when that triangle was found.
MEMORY_REACH = 0.01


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


def near_vertices(obj: ObjectCollision, local: np.ndarray, margin: float, subset) -> np.ndarray:
    """(V,) whether each vertex is in the object's box and root sphere, grown by margin.

    Only the vertices ``subset`` are tested (the others are known to be out).
    """
    lo, hi, center, radius = obj.broad
    reach = radius + margin
    return contact.near_box_and_sphere(
        np.ascontiguousarray(local, dtype=np.float64),
        np.ascontiguousarray(subset, dtype=np.int64),
        np.ascontiguousarray(lo - margin, dtype=np.float64),
        np.ascontiguousarray(hi + margin, dtype=np.float64),
        np.ascontiguousarray(center, dtype=np.float64),
        float(reach * reach),
    )


def _group_starts(sorted_ids: np.ndarray) -> np.ndarray:
    change = np.ones(sorted_ids.shape[0], dtype=bool)
    change[1:] = sorted_ids[1:] != sorted_ids[:-1]
    return change.nonzero()[0]


class VertexDistances:
    """The exact signed distances of the hand vertices one object's queries computed,
    and the collider's memory of each vertex's nearest object triangle.

    Upper bounds of the distances come from ``memory``, each vertex's nearest object
    triangle when it was last computed (the collider keeps it between frames), or a
    greedy descent for vertices never computed (:meth:`bounds`). Bounds only prune the
    searches: no result depends on what the memory holds.

    Attributes
    ----------
    mesh : MeshArrays
        The object's packed tables (``ObjectCollision.mesh``).
    local : (V, 3) float64
        The hand's vertices, object frame.
    memory : ((V,) int64, (V, 3) float64)
        :meth:`HandCollider.nearest_memory` of the object (updated in place).
    signed : (V,) float64
        Signed distance of each vertex computed so far, NaN elsewhere.
    closest, normal : (V, 3) float64
        Its closest surface point and pseudo-normal (where computed).
    """

    def __init__(self, obj: ObjectCollision, local: np.ndarray, memory) -> None:
        self.mesh = obj.mesh
        self.local = np.ascontiguousarray(local, dtype=np.float64)
        self.memory = memory
        n_v = self.local.shape[0]
        self.signed = np.full(n_v, np.nan)
        self.closest = np.zeros((n_v, 3))
        self.normal = np.zeros((n_v, 3))

    def bounds(self, ids: np.ndarray) -> np.ndarray:
        """(n,) upper bounds of the distances of vertices ``ids``.

        The distance to the remembered triangle where the vertex moved less than
        :data:`MEMORY_REACH` since (so the bound is off by at most twice that), a
        greedy descent elsewhere (remembered in turn).
        """
        triangles, where = self.memory
        return distance.memory_bounds(
            *self.mesh, self.local, ids, triangles, where, MEMORY_REACH
        )

    def remember(self, ids: np.ndarray, triangles: np.ndarray) -> None:
        """Vertices ``ids`` are nearest to ``triangles`` (-1: keep what is known)."""
        found = triangles >= 0
        ids = ids[found]
        self.memory[0][ids] = triangles[found]
        self.memory[1][ids] = self.local[ids]


class ObjectContacts(NamedTuple):
    """The contacts of one object, object frame, one row per touching label.

    Attributes
    ----------
    labels : (K,) int64
        Ascending.
    points, normals : (K, 3) float64
    depths : (K,) float64
    counts : (K,) int64
        Intersecting triangle pairs of the label (0: a piece wholly inside).
    """

    labels: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    depths: np.ndarray
    counts: np.ndarray


def object_contacts(
    hand: HandCollider,
    obj: ObjectCollision,
    local: np.ndarray,
    vertices: np.ndarray,
    pairs: np.ndarray,
    segments: np.ndarray,
    memory,
) -> tuple[ObjectContacts, VertexDistances]:
    """The contacts of one placed object (the rules of the module notes), object frame.

    Parameters
    ----------
    hand : HandCollider
    obj : ObjectCollision
    local : (V, 3) float64
        The hand's vertices in the object's frame.
    vertices : (m,) int64
        The only vertices that can be near the object
        (:attr:`~service.collision.broadphase.BroadPhase.vertices`).
    pairs : (P, 2) int64
    segments : (P, 2, 3) float64
        The intersecting pairs and their segments, object frame
        (:func:`~service.collision.narrowphase.intersecting_pairs`).
    memory : ((V,) int64, (V, 3) float64)
        :meth:`HandCollider.nearest_memory` of the object.

    Returns
    -------
    ObjectContacts
    VertexDistances
        The distances computed on the way (the near query reuses them).
    """
    found = VertexDistances(obj, local, memory)
    rows = passes.contact_pass(
        *obj.mesh, found.local, np.ascontiguousarray(vertices, dtype=np.int64),
        *obj.box, obj.watertight, hand.face_labels, hand.label_vertex,
        hand.label_start, *memory, MEMORY_REACH, np.ascontiguousarray(pairs, dtype=np.int64),
        np.ascontiguousarray(segments, dtype=np.float64), obj.face_normals,
        found.signed, found.closest, found.normal,
    )  # fmt: skip
    return ObjectContacts(*rows), found


def near_segments(
    hand: HandCollider,
    obj: ObjectCollision,
    local: np.ndarray,
    touching: np.ndarray,
    margin: float,
    distances: VertexDistances,
    subset: np.ndarray,
) -> list[tuple[int, float, np.ndarray, np.ndarray]]:
    """Labels not touching within ``margin``: ``(label, distance, vertex, closest)``,
    object frame, by label.

    ``touching`` (L,) bool marks the labels with a contact, ``subset`` the vertices
    that can be near (:attr:`~service.collision.broadphase.BroadPhase.vertices`).
    Vertices whose distance ``distances`` already knows reuse it; the others get one
    search for all, each bounded by its remembered nearest triangle and by the best
    bound of its labels: a vertex farther than every vertex's bound of each of its
    labels cannot be the nearest of any, so only the vertices that can be are found
    exactly (ties included), the others may come back not found or farther.
    """
    if touching.all():
        return []
    lv = hand.label_vertex
    close = near_vertices(obj, local, margin, subset)
    rows = lv[close[lv[:, 1]] & ~touching[lv[:, 0]]]
    if not rows.shape[0]:
        return []
    ids = np.unique(rows[:, 1])
    slot = np.searchsorted(ids, rows[:, 1])
    dist, cp = _vertex_distances(rows, ids, slot, margin, distances)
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


def _vertex_distances(rows, ids, slot, margin, distances: VertexDistances):
    """Distances (inf beyond ``margin``) and closest points of the vertices ``ids`` of
    the label rows ``rows`` (``slot``: each row's vertex in ``ids``): known ones reused,
    the others searched within the best bound of their labels (see
    :func:`near_segments`)."""
    known = distances.signed.take(ids)
    done = ~np.isnan(known)
    dist = np.abs(known)
    dist[dist > margin] = np.inf
    cp = distances.closest.take(ids, axis=0)
    todo = (~done).nonzero()[0]
    if todo.shape[0]:
        query = ids[todo]
        bound = dist.copy()
        bound[todo] = distances.bounds(query)
        # rows are sorted by label: each label's best bound, then per vertex the
        # largest over its labels (a vertex on a border belongs to two)
        starts = _group_starts(rows[:, 0])
        best = np.minimum.reduceat(bound.take(slot), starts)
        reach = np.zeros(ids.shape[0])
        np.maximum.at(reach, slot, np.repeat(best, np.diff(np.append(starts, slot.shape[0]))))
        upper = np.minimum(np.minimum(bound.take(todo), reach.take(todo)), margin)
        tri, cp[todo], dist[todo], _ = distance.nearest_points(
            *distances.mesh, distances.local.take(query, axis=0), upper, margin
        )
        distances.remember(query, tri)
    return dist, cp


def _check_margin(margin) -> float:
    margin = float(margin)
    if not np.isfinite(margin) or margin < 0.0:
        raise InvalidInput(f"expected `margin` to be a finite number >= 0, got {margin}")
    return margin


class _Laps:
    """Stage timings of one frame (seconds while running, milliseconds at the end)."""

    def __init__(self, start: float) -> None:
        self.start = self.last = start
        self.seconds = dict.fromkeys(("refit", "broad", "narrow", "depth", "near"), 0.0)

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] += now - self.last
        self.last = now

    def milliseconds(self) -> dict[str, float]:
        timings = {name: 1e3 * value for name, value in self.seconds.items()}
        timings["total"] = 1e3 * (time.perf_counter() - self.start)
        return timings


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
    laps = _Laps(time.perf_counter())
    margin = _check_margin(margin)
    spheres = hand.spheres(vertices)
    laps.lap("refit")
    result = CollisionResult([], [], [], [])
    seen = []  # the objects so far (one memory per placement of an object)
    no_pairs, no_segments = np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 3))
    for item in objects:
        try:
            obj, pose = item
        except (TypeError, ValueError):
            raise InvalidInput("expected `objects` to hold (ObjectModel, pose) pairs") from None
        rotation, shift = rigid_parts(pose, "an object pose")
        result.pairs.append(no_pairs)
        result.segments.append(no_segments)
        _placement(hand, spheres, obj, rotation, shift, margin, seen, laps, result)
    result.timings.update(laps.milliseconds())
    return result


def _placement(hand, spheres: HandSpheres, obj, rotation, shift, margin, seen, laps, result):
    """One placed object's pairs and segments, contacts and near segments, added to
    ``result`` (world frame; ``result.pairs`` and ``segments`` hold empty ones for it);
    ``seen`` the objects placed so far."""
    prepared = obj.collision
    root = rotation @ prepared.broad[2] + shift
    gap = root - spheres.root_center
    if np.sqrt(gap @ gap) > spheres.root_radius + prepared.broad[3] + margin:
        laps.lap("broad")
        return  # roots apart: nothing within the margin
    memory = hand.nearest_memory(obj, seen.count(obj))  # one memory per placement
    seen.append(obj)
    local = passes.offset_rows(spheres.vertices, read_only(shift)) @ rotation
    broad = broad_phase(hand, spheres, prepared, root, local, margin)
    laps.lap("broad")
    pairs, segments = result.pairs[-1], result.segments[-1]
    if broad.pairs.shape[0]:
        pairs, segments = intersecting_pairs(broad.pairs, broad.corners, prepared)
        laps.lap("narrow")
    rows, distances = object_contacts(
        hand, prepared, local, broad.vertices, pairs, segments, memory
    )
    laps.lap("depth")
    touching = np.zeros(hand.n_labels, dtype=bool)
    touching[rows.labels] = True
    close = near_segments(hand, prepared, local, touching, margin, distances, broad.vertices)
    _to_world(hand, obj.id, rotation, shift, rows, close, result)
    result.pairs[-1] = pairs
    result.segments[-1] = segments @ rotation.T + shift
    laps.lap("near")


def _to_world(hand, object_id, rotation, shift, rows: ObjectContacts, close, result) -> None:
    """The contacts and near segments of one object, moved to the world frame."""
    segments = hand.tables.finger_segments
    for k, lab in enumerate(rows.labels.tolist()):
        result.contacts.append(
            Contact(
                object_id,
                lab,
                *segments[lab],
                rotation @ rows.points[k] + shift,
                rotation @ rows.normals[k],
                float(rows.depths[k]),
                int(rows.counts[k]),
            )
        )
    for lab, dist, hand_point, obj_point in close:
        result.near.append(
            NearSegment(
                object_id,
                lab,
                *segments[lab],
                dist,
                rotation @ hand_point + shift,
                rotation @ obj_point + shift,
            )
        )
