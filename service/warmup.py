"""The demo frame, and the warm-up that compiles the engine's kernels before a client frame.

:func:`demo_frame` is the frame the documentation shows (the API's example frame): the
built-in right hand in the demo grasp (:data:`service.hand.kinematics.DEMO_GRASP`), its
wrist at the origin, closing around the demo sphere (radius 30 mm, :data:`DEMO_SPHERE`)
placed where the grasp closes (:data:`DEMO_SPHERE_POSE`). :func:`warm_up` runs it once
through the whole engine.

This module sits above the pipeline (it runs frames); :mod:`service.jit`, which every
kernel module imports, holds the decorator alone.
"""

from __future__ import annotations

import copy
import time

import numpy as np

import cga
from service.filtering import OneEuro, filter_hand
from service.hand.builtin import default_hand
from service.hand.fit import SkeletonFit
from service.hand.joints import JOINT_NAMES
from service.hand.kinematics import DEMO_GRASP, angles_to_poses
from service.objects import from_primitive
from service.pipeline import PlacedObject, parse_object_pose, validate_frame
from service.prepared import prepare_hand

__all__ = ["DEMO_OBJECT_ID", "DEMO_SPHERE", "DEMO_SPHERE_POSE", "demo_frame", "warm_up"]

DEMO_OBJECT_ID = "demo-sphere"
"""The id of the demo sphere (one of the API's built-in objects)."""
DEMO_SPHERE: dict = {"type": "sphere", "radius": 0.03}
"""The demo sphere as a primitive."""
DEMO_SPHERE_POSE: dict = {"position": [-0.04, -0.08, -0.08], "orientation": [0.0, 0.0, 0.0, 1.0]}
"""Where the demo grasp closes around the demo sphere (the wrist at the origin)."""
_WRIST = {"position": [0.0, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]}


def demo_frame() -> dict:
    """The demo frame, a fresh copy: ``{"timestamp_ms", "hand", "objects"}`` with the
    hand in the demo grasp and the demo sphere in it."""
    return {
        "timestamp_ms": 0.0,
        "hand": {
            "handedness": "right",
            "angles": copy.deepcopy(DEMO_GRASP),
            "wrist": copy.deepcopy(_WRIST),
        },
        "objects": [{"object_id": DEMO_OBJECT_ID, "pose": copy.deepcopy(DEMO_SPHERE_POSE)}],
    }


def warm_up() -> float:
    """Compile (or load from the cache) every per-frame kernel; returns the seconds taken.

    Runs the demo frame (contacts, depths, near segments and both ID buffers; its wrist
    given as a matrix, which compiles the kernel that makes tracked matrices exactly
    rigid) and the same pose as tracked joint poses (``position`` + ``orientation``: the
    quaternion kernel; skinned with ``cor``, the other blend's kernel), fits the hand
    to a tracked hand of another size (:class:`service.hand.fit.SkeletonFit`, and the
    fitted hand's prepared tables) and runs
    two frames of a session's pose filter, so that a server's first client frame does
    not pay for compilation. Safe to call more than once.
    """
    t0 = time.perf_counter()
    frame = demo_frame()
    sphere = from_primitive(DEMO_SPHERE, object_id=DEMO_OBJECT_ID)
    placed = [PlacedObject(sphere, parse_object_pose(o["pose"], "the demo sphere"))
              for o in frame["objects"]]  # fmt: skip
    model = prepare_hand(default_hand("right"))
    hand = {**frame["hand"], "wrist": {"matrix": np.eye(4).ravel().tolist()}}
    validate_frame(model, hand, placed)
    # the same pose as tracked joints, position + orientation: the quaternion kernel
    poses = angles_to_poses(model.model, DEMO_GRASP)
    quaternions = cga.matrix_to_quaternion(poses[:, :3, :3])
    joints = {
        name: {"position": p[:3, 3].tolist(), "orientation": q.tolist()}
        for name, p, q in zip(JOINT_NAMES, poses, quaternions, strict=True)
    }
    validate_frame(model, {"handedness": "right", "joints": joints}, placed, "cor")
    fit = SkeletonFit(model.model)
    fit.update(model.model.scaled(1.05).bind, np.ones(len(poses), dtype=bool))
    model.fitted(fit.model)  # the fitted hand's tables: its centres of rotation carried
    poses, state = model.model.bind, None  # the filter's first frame passes through, the second
    for t in (0.0, 11.0):
        _, state = filter_hand(state, poses, t, OneEuro(), "right", restart_ms=400.0)
    return time.perf_counter() - t0
