"""Synthetic skinned models for probing skinning: a closed tube on a chain of joints,
and the artefact measures that tests, benchmarks and figures share.

The two-bone tube (radius 1 cm, length 6 cm, joint in the middle, weights blended
linearly over ±1 cm) is the classic test of joint artifacts: linear blending shrinks
the bent joint to ``cos(θ/2)`` of its radius and collapses it under a half twist,
while motor and dual-quaternion blending keep it round. Tests, benchmarks and the
skinning figure share it.
"""

from __future__ import annotations

import itertools

import numpy as np

from service.hand.joints import FINGERS, NUM_JOINTS, finger_chain
from service.hand.model import HandModel

__all__ = [
    "bone_distances",
    "joint_rotation_motions",
    "knuckle_excess",
    "ring_radii",
    "tube_artefacts",
    "tube_model",
    "tube_volume",
]


def tube_model(
    joint_xs: tuple[float, ...] = (0.0, 0.03),
    length: float = 0.06,
    radius: float = 0.01,
    blend: float = 0.01,
    rings: int = 121,
    sides: int = 48,
) -> HandModel:
    """A closed tube along +x driven by joints 0, 1, … placed at ``joint_xs``.

    Each vertex follows the joint of its stretch of the tube; within ``blend`` of an
    inner joint its weight ramps linearly from the previous joint to that one. Every
    other joint of the 25 carries no weight. Faces are outward.
    """
    xs = np.linspace(0.0, length, rings)
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([np.zeros_like(a), radius * np.cos(a), radius * np.sin(a)], axis=1)
    verts = (xs[:, None, None] * [1.0, 0, 0] + ring[None]).reshape(-1, 3)
    verts = np.concatenate([verts, [[0.0, 0, 0], [length, 0, 0]]])
    i, k = np.meshgrid(np.arange(rings - 1), np.arange(sides), indexing="ij")
    p = (i * sides + k).ravel()
    q = (i * sides + (k + 1) % sides).ravel()
    side = np.concatenate([np.stack([p, q, p + sides], 1), np.stack([q, q + sides, p + sides], 1)])
    start, end, last = rings * sides, rings * sides + 1, (rings - 1) * sides
    kk = np.arange(sides)
    caps = np.concatenate(
        [
            np.stack([np.full(sides, start), (kk + 1) % sides, kk], 1),
            np.stack([np.full(sides, end), last + kk, last + (kk + 1) % sides], 1),
        ]
    )
    faces = np.concatenate([side, caps])
    nj = len(joint_xs)
    vx = verts[:, 0]
    wx = np.zeros((len(verts), max(nj, 4)))  # zero-weight columns pad to 4 influences
    seg = np.clip(np.searchsorted(joint_xs, vx, side="right") - 1, 0, nj - 1)
    wx[np.arange(len(vx)), seg] = 1.0
    for j in range(1, nj):
        t = np.clip((vx - (joint_xs[j] - blend)) / (2 * blend), 0.0, 1.0)
        near = np.abs(vx - joint_xs[j]) <= blend
        wx[near] = 0.0
        wx[near, j - 1] = 1 - t[near]
        wx[near, j] = t[near]
    order = np.argsort(-wx, axis=1, kind="stable")[:, :4]
    bind = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    bind[:nj, 0, 3] = joint_xs
    return HandModel(
        id="tube", name="two-bone tube" if nj == 2 else f"{nj}-bone tube",
        handedness="right", vertices=verts, faces=faces, bind=bind,
        weights=np.take_along_axis(wx, order, axis=1), weight_joints=order.astype(np.int64),
        face_labels=np.zeros(len(faces), dtype=np.int64),
        vertex_labels=np.zeros(len(verts), dtype=np.int64),
        joint_radius=np.full(NUM_JOINTS, radius),
    )  # fmt: skip


def joint_rotation_motions(model: HandModel, joint: int, rotation: np.ndarray) -> np.ndarray:
    """Joint motions ``(25, 4, 4)``: ``joint`` and every later joint of the tube turned
    by ``rotation (3, 3)`` about the joint's bind position; earlier joints still."""
    motions = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    pivot = model.bind[joint, :3, 3]
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = pivot - rotation @ pivot
    motions[joint:] = m
    return motions


def ring_radii(
    model: HandModel, skinned: np.ndarray, sides: int = 48
) -> tuple[np.ndarray, np.ndarray]:
    """Rest x ``(R,)`` of each ring of a :func:`tube_model` and the deformed ring's
    smallest and largest distance from its centroid ``(R, 2)``."""
    rings = skinned[:-2].reshape(-1, sides, 3)
    xs = model.vertices[:-2].reshape(-1, sides, 3)[:, 0, 0]
    d = np.linalg.norm(rings - rings.mean(axis=1, keepdims=True), axis=2)
    return xs, np.stack([d.min(axis=1), d.max(axis=1)], axis=1)


def tube_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed, outward-oriented mesh (divergence theorem)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def bone_distances(
    model: HandModel, skinned: np.ndarray, motions: np.ndarray, sides: int = 48
) -> np.ndarray:
    """Distance ``(R, S)`` of every ring vertex of a :func:`tube_model` skinned by
    ``motions (25, 4, 4)`` from the nearest of its bones moved by their joints' motions
    (bone ``j`` runs from joint ``j`` to the next joint or the tube's end). On a skin
    that follows its bones exactly it is the tube's radius everywhere; below it, the
    skin collapses, above it, it bulges."""
    rest = model.vertices[:-2]
    starts = model.bind[:, 0, 3]
    joints = np.unique(model.weight_joints[model.weights > 0])
    ends = np.append(starts[joints[1:]], rest[:, 0].max())
    points = skinned[:-2]
    best = np.full(len(points), np.inf)
    for j, a_x, b_x in zip(joints, starts[joints], ends, strict=True):
        a = motions[j, :3, :3] @ [a_x, 0.0, 0.0] + motions[j, :3, 3]
        b = motions[j, :3, :3] @ [b_x, 0.0, 0.0] + motions[j, :3, 3]
        best = np.minimum(best, _segment_distance(points, a, b))
    return best.reshape(-1, sides)


def tube_artefacts(
    model: HandModel, skinned: np.ndarray, motions: np.ndarray, radius: float = 0.01
) -> dict[str, float]:
    """The joint artefacts of a skinned :func:`tube_model`, all over the rest radius
    or volume: ``bulge`` and ``collapse``, the largest and smallest distance of the skin
    from the moved bones (:func:`bone_distances`); ``outer``, the smallest on the side
    away from a bend's crease (rest ``y < 0``: a bend about +z turns the tube toward
    +y); ``volume``."""
    d = bone_distances(model, skinned, motions) / radius
    outer = model.vertices[:-2, 1].reshape(d.shape) < -1e-9
    rest_volume = tube_volume(model.vertices, model.faces)
    return {
        "bulge": float(d.max()),
        "collapse": float(d.min()),
        "outer": float(d[outer].min()),
        "volume": tube_volume(skinned, model.faces) / rest_volume,
    }


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def knuckle_excess(model: HandModel, skinned: np.ndarray, motions: np.ndarray) -> np.ndarray:
    """How far each knuckle vertex of a skinned hand lies outside the union of its two
    phalanx capsules, metres ``(K,)`` (0 inside), over the knuckles between two
    phalanges (the fingers' PIP and DIP, the thumb's MCP and IP).

    A phalanx's capsule runs from its joint to the next along the digit, with the
    radius that holds every rest vertex the joint dominates; both move with the joint's
    motion (``motions (25, 4, 4)``). A knuckle vertex is one whose two largest weights
    are on two consecutive phalanges.
    """
    rest, bind = model.vertices, model.bind
    dominant = model.weight_joints[:, 0]
    second = np.where(model.weights[:, 1] > 0, model.weight_joints[:, 1], -1)
    out = []
    for finger in FINGERS:
        chain = finger_chain(finger)
        phalanges = chain[0:3] if finger == "thumb" else chain[1:4]
        caps = {}
        for j in phalanges:
            a, b = bind[j, :3, 3], bind[chain[chain.index(j) + 1], :3, 3]
            mine = dominant == j
            radius = _segment_distance(rest[mine], a, b).max() if mine.any() else 0.0
            m = motions[j]
            caps[j] = (m[:3, :3] @ a + m[:3, 3], m[:3, :3] @ b + m[:3, 3], radius)
        for j, k in itertools.pairwise(phalanges):
            knuckle = ((dominant == j) & (second == k)) | ((dominant == k) & (second == j))
            points = skinned[knuckle]
            d = np.minimum(*(_segment_distance(points, *caps[i][:2]) - caps[i][2] for i in (j, k)))
            out.append(np.maximum(d, 0.0))
    return np.concatenate(out)
