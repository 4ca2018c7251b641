"""One frame's stages after the hand is read: skinning → collision → gesture → rules.

:func:`evaluate` runs them in order on the joint poses of a read hand
(:class:`~service.hand.reader.HandPoses`) and the placed objects, and times each; the
pipeline (:mod:`service.pipeline`) reads the hand before and keeps the state over time
after. Everything a stage derives from the hand model comes from a
:class:`~service.prepared.PreparedHand`; the collision queries' scratch from the
caller's :class:`~service.collision.HandCollider`.

A stage is a function of the previous stages' outputs; adding one means a call here,
its output in :class:`Evaluation` and its JSON in :mod:`service.results`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from service.collision import CollisionResult, HandCollider, collide
from service.errors import InvalidInput
from service.gesture import GestureResult, recognize
from service.hand.pose import parse_pose
from service.hand.reader import HandPoses
from service.objects import ObjectModel
from service.prepared import PreparedHand
from service.results import FrameResult
from service.rules import RulesResult, evaluate_rules
from service.skinning import METHODS, joint_motions
from service.thresholds import Thresholds

__all__ = ["Evaluation", "PlacedObject", "check_method", "evaluate", "parse_object_pose"]


@dataclass
class PlacedObject:
    """An object and its pose (object frame → world), ``(4, 4)``."""

    model: ObjectModel
    pose: np.ndarray

    @property
    def id(self) -> str:
        return self.model.id


def parse_object_pose(value: object, where: str) -> np.ndarray:
    """A client's object pose (position + orientation, or a matrix) as ``(4, 4)``."""
    if value is None:
        return np.eye(4)
    matrix, _ = parse_pose(value, where)
    return matrix


def check_method(method: str) -> str:
    """``method`` if it is a skinning method clients may ask for."""
    if method not in METHODS:
        raise InvalidInput(f"expected `skinning` to be one of {list(METHODS[:5])}, got {method!r}")
    return method


@dataclass
class Evaluation:
    """The stages' outputs for one frame (:func:`evaluate`)."""

    hand: HandPoses
    gesture: GestureResult
    contacts: list
    near: list
    per_object: dict[str, RulesResult]
    primary: RulesResult
    timing: dict[str, float]
    skin: np.ndarray  # (V, 3) the skinned vertices

    def result(
        self, frame: int, timestamp_ms, state: str, objects: list[dict], tracking=None, **extra
    ) -> FrameResult:
        """The result record of this evaluation for one frame (``tracking`` adds to the
        hand's own ``tracking`` member)."""
        tracking = {**self.hand.tracking, **(tracking or {})}
        return FrameResult(
            frame=frame,
            timestamp_ms=timestamp_ms,
            hand_state=state,
            gesture=self.gesture,
            contacts=self.contacts,
            near=self.near,
            rules=self.primary,
            per_object=self.per_object,
            objects=objects,
            timing_ms=self.timing,
            fit=self.hand.fit,
            tracking=tracking,
            skin=self.skin,
            **extra,
        )


def evaluate(
    prepared: PreparedHand,
    hp: HandPoses,
    collider: HandCollider,
    objects: Sequence[PlacedObject],
    method: str,
    thresholds: Thresholds,
    timing: dict[str, float],
) -> Evaluation:
    """Skinning, collision, gesture and rules on a read hand; ``timing`` gets the stages.

    ``prepared`` is the prepared hand of ``hp.model`` (the base model's, or its
    :meth:`~service.prepared.PreparedHand.fitted` one): a fitted model has the faces,
    labels and winding of its base, so the collider and the gesture's arrays are the
    base's.
    """
    t1 = time.perf_counter()
    motions = joint_motions(hp.model, hp.poses, inverse=prepared.inverse_binds)
    skinned = prepared.skinner.skin(motions, method)
    t2 = time.perf_counter()
    collision = collide(collider, skinned, [(o.model, o.pose) for o in objects],
                        margin=thresholds.contact_margin)  # fmt: skip
    t3 = time.perf_counter()
    gesture = recognize(
        hp.base,  # the same faces, labels and winding as the fitted model it skinned
        skinned,
        hp.poses,
        threshold=thresholds.visibility_threshold,
        max_mismatches=thresholds.mismatch_limit,
        limits=thresholds.posture_limits(),
        tracked=hp.tracked,
        arrays=prepared.gesture,
    )
    t4 = time.perf_counter()
    per_object, primary = _rules(gesture, collision, objects, thresholds)
    t5 = time.perf_counter()
    timing["skinning"] = 1e3 * (t2 - t1)
    timing["collision"] = 1e3 * (t3 - t2)
    timing["gesture"] = 1e3 * (t4 - t3)
    timing["rules"] = 1e3 * (t5 - t4)
    return Evaluation(
        hp, gesture, collision.contacts, collision.near, per_object, primary, timing, skinned
    )


def _rules(
    gesture: GestureResult,
    collision: CollisionResult,
    objects: Sequence[PlacedObject],
    thresholds: Thresholds,
) -> tuple[dict[str, RulesResult], RulesResult]:
    """The four rules per object, and the verdict of the object the frame is about: a
    valid one first, then the most touched (no object: the gesture alone)."""
    per_object = {}
    for o in objects:
        mine = [c for c in collision.contacts if c.object_id == o.id]
        per_object[o.id] = evaluate_rules(
            o.id, gesture.label, gesture.reasons, mine, o.model.friction, thresholds.min_contacts
        )
    if per_object:
        primary = max(per_object.values(), key=lambda r: (r.valid, r.contact_count))
    else:
        primary = evaluate_rules(
            None, gesture.label, gesture.reasons, [], 0.5, thresholds.min_contacts
        )
    return per_object, primary
