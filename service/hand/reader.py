"""A frame's ``hand`` as joint poses, and the hand model to skin them with.

The first stage of a frame (:mod:`service.pipeline`): :func:`read_hand` turns the
client's ``hand`` (tracked joints in any layout, positions only, MediaPipe landmarks,
partial hands: :mod:`service.hand.tracked`; or joint angles: forward kinematics) into
25 joint poses and says which joints were really tracked; :func:`fitted_hand` gives the
model to skin them with, fitted bone by bone to the tracked skeleton
(:class:`service.hand.fit.SkeletonFit`). A session filters the poses in between.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from service.errors import InvalidInput
from service.hand.fit import FitReport, SkeletonFit
from service.hand.kinematics import angles_to_poses
from service.hand.model import HandModel
from service.hand.pose import parse_pose
from service.hand.tracked import tracked_hand

__all__ = ["HandInput", "HandPoses", "fitted_hand", "hand_poses", "read_hand"]

_ALL_TRACKED = np.ones(25, dtype=bool)
_ALL_TRACKED.flags.writeable = False
_HAND_FORMS = ("joints", "landmarks", "angles")


@dataclass(frozen=True)
class HandInput:
    """A frame's hand as read (:func:`read_hand`)."""

    poses: np.ndarray  # (25, 4, 4), every joint (inferred ones included)
    tracked: np.ndarray  # (25,) bool: the joints the client gave; fits use only these
    tracking: dict  # the result's ``tracking`` member
    angles: bool  # posed on the model's own skeleton (no fit)


@dataclass(frozen=True)
class HandPoses:
    """A read hand and the model to skin it with (:func:`fitted_hand`)."""

    base: HandModel  # the model asked for: its collider and gesture tables serve `model`
    model: HandModel  # the model to skin (fitted to the tracked skeleton when tracked)
    poses: np.ndarray  # (25, 4, 4), every joint (inferred ones included)
    fit: FitReport | None  # None for angles (the model as it is)
    tracked: np.ndarray  # (25,) bool
    tracking: dict


def read_hand(
    model: HandModel,
    hand: Mapping,
    previous: np.ndarray | None = None,
    *,
    offsets: np.ndarray | None = None,
) -> HandInput:
    """A frame's ``hand`` as joint poses ``(25, 4, 4)``, with what was tracked.

    ``hand`` is ``{"handedness", "joints": {name: pose}}`` or ``{"handedness",
    "landmarks": [...]}`` (tracked joints in any layout, some possibly missing or given
    by position alone: :func:`service.hand.tracked.tracked_hand`) or ``{"handedness",
    "angles": {...}, "wrist": pose}`` (forward kinematics on ``model``'s own skeleton).
    ``previous`` is the last accepted frame's poses (a session's), from which missing
    joints are inferred; without it they come from ``model``'s rest skeleton.
    ``offsets`` are ``model``'s bone offsets when the caller holds them
    (:attr:`service.prepared.PreparedHand.bone_offsets`).
    """
    if not isinstance(hand, Mapping):
        raise InvalidInput(f"expected `hand` to be an object, got {type(hand).__name__}")
    side = hand.get("handedness", model.handedness)
    if side != model.handedness:
        raise InvalidInput(
            f"the frame's hand is {side!r} but model '{model.id}' is a {model.handedness} hand"
        )
    if sum(form in hand for form in _HAND_FORMS) != 1:
        raise InvalidInput(
            "expected the hand to carry exactly one of `joints`, `landmarks` or `angles`"
        )
    if "angles" in hand:
        wrist = hand.get("wrist")  # none: the model's rest pose
        wrist = None if wrist is None else parse_pose(wrist, "the wrist")[0]
        tracking = {"input": "angles", "layout": None, "inferred": []}
        poses = angles_to_poses(model, hand["angles"], wrist, offsets=offsets)
        return HandInput(poses, _ALL_TRACKED, tracking, True)
    tracked = tracked_hand(model, hand, previous)
    return HandInput(tracked.poses, tracked.tracked, tracked.tracking(), False)


def fitted_hand(
    model: HandModel, hand: HandInput, fit: SkeletonFit | None, poses: np.ndarray | None = None
) -> HandPoses:
    """The model to skin a read hand with: ``model`` for angles, else fitted bone by bone
    to the tracked skeleton (``fit``, needed for a tracked hand only, is updated with
    the hand as read: its running estimate averages the tracking noise, while a filter's
    blend of two poses would shorten the bones). ``poses`` are the poses to skin,
    default the hand's (a session passes its filtered ones)."""
    poses = hand.poses if poses is None else poses
    if hand.angles:
        return HandPoses(model, model, poses, None, hand.tracked, hand.tracking)
    if fit is None:
        raise ValueError("a tracked hand needs a skeleton fit")
    report = _fit_of(model, fit).update(hand.poses, hand.tracked)
    return HandPoses(model, report.model, poses, report, hand.tracked, hand.tracking)


def hand_poses(
    model: HandModel,
    hand: Mapping,
    fit: SkeletonFit | None = None,
    previous: np.ndarray | None = None,
    *,
    offsets: np.ndarray | None = None,
) -> HandPoses:
    """Joint poses ``(25, 4, 4)`` from a frame's ``hand`` and the model to skin with them
    (:func:`read_hand`, then :func:`fitted_hand`).

    ``fit`` is the fit state to use and update (a caller's kept over stateless calls of
    one model); without it the tracked hand is fitted for this frame alone. Missing
    joints are inferred from ``previous`` or the rest skeleton of the fit's model.
    ``offsets`` are the bone offsets of the fit's model, when the caller holds them.
    """
    in_use = model if fit is None else _fit_of(model, fit).model
    read = read_hand(in_use, hand, previous, offsets=offsets)
    if fit is None and not read.angles:  # angles need no fit (building one is ~0.07 ms)
        fit = SkeletonFit(model)
    return fitted_hand(model, read, fit)


def _fit_of(model: HandModel, fit: SkeletonFit) -> SkeletonFit:
    if fit.base is not model:
        raise ValueError(f"the skeleton fit is of model '{fit.base.id}', not '{model.id}'")
    return fit
