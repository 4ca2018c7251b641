"""Fit a hand model's size to a tracked hand from bone lengths."""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np

from service.errors import InvalidInput
from service.hand.joints import FINGERS, NUM_JOINTS, PARENTS, finger_chain
from service.hand.model import HandModel
from service.hand.pose import JointPoses

__all__ = ["FitResult", "fit_scale", "tracked_bone_lengths"]

_MIN_BONE = 1e-6  # bones shorter than this (m) carry no scale information
_PARENTS = np.array(PARENTS)
_PARENT_ROWS = np.maximum(_PARENTS, 0)
_ROOTS = _PARENTS < 0
# the digits' bones are consecutive runs of joints (WebXR order): sums over them are
# one np.add.reduceat from the digits' first joints
_CHAIN_STARTS = np.array([finger_chain(f)[0] for f in FINGERS])
_CHAIN_JOINTS = np.arange(_CHAIN_STARTS[0], NUM_JOINTS)
assert [j for f in FINGERS for j in finger_chain(f)] == _CHAIN_JOINTS.tolist()
_CHAIN_STARTS -= _CHAIN_STARTS[0]


@dataclass(frozen=True)
class FitResult:
    """Least-squares scale of a model to a tracked hand.

    Attributes
    ----------
    scale : float
        Uniform scale ``s`` minimising ``Σ (tracked_b − s · model_b)²`` over the bones.
    finger_scales : dict of str to float
        The same fit restricted to each digit's bones (metacarpal included); NaN when a
        digit has no usable bone.
    residual_m : float
        RMS bone-length residual of the uniform fit, metres.
    bones : int
        Number of bones used.
    """

    scale: float
    finger_scales: dict[str, float] = field(default_factory=dict)
    residual_m: float = 0.0
    bones: int = 0


def tracked_bone_lengths(poses: JointPoses | np.ndarray) -> np.ndarray:
    """Length of each bone (joint to parent) of a tracked hand.

    Parameters
    ----------
    poses : JointPoses or (25, 4, 4) float64

    Returns
    -------
    (25,) float64
        0 for the wrist, NaN where a joint or its parent is missing.
    """
    m = poses.matrices if isinstance(poses, JointPoses) else np.asarray(poses, dtype=np.float64)
    if m.shape != (NUM_JOINTS, 4, 4):
        raise InvalidInput(f"expected poses of shape (25, 4, 4), got {m.shape}")
    p = m[:, :3, 3]
    d = p - p[_PARENT_ROWS]
    out = np.sqrt(np.add.reduce(d * d, axis=1))  # np.linalg.norm(d, axis=1)
    out[_ROOTS] = 0.0
    return out


_MODEL_BONES: weakref.WeakKeyDictionary[HandModel, tuple[np.ndarray, np.ndarray]] = (
    weakref.WeakKeyDictionary()
)


def _model_bones(model: HandModel) -> tuple[np.ndarray, np.ndarray]:
    """The model's bone lengths and which carry scale information (cached per model)."""
    hit = _MODEL_BONES.get(model)
    if hit is None:
        ref = model.bone_lengths()
        ref.flags.writeable = False
        hit = _MODEL_BONES[model] = (ref, ref > _MIN_BONE)
    return hit


def _ls(tracked: np.ndarray, model: np.ndarray) -> float:
    den = float(np.dot(model, model))
    return float(np.dot(tracked, model) / den) if den > 0 else float("nan")


def fit_scale(model: HandModel, poses: JointPoses | np.ndarray) -> FitResult:
    """Uniform (and per-digit) scale of ``model`` that best matches tracked bone lengths.

    ``s = Σ tracked_b · model_b / Σ model_b²`` over the bones present in both and longer
    than 1 µm in the model.

    Parameters
    ----------
    model : HandModel
    poses : JointPoses or (25, 4, 4) float64
        Tracked joint poses (missing joints as NaN are skipped).

    Returns
    -------
    FitResult
    """
    tracked = tracked_bone_lengths(poses)
    ref, usable = _model_bones(model)
    use = np.isfinite(tracked) & usable
    if not use.any():
        raise InvalidInput("cannot fit a scale: no bone is present in both hand and model")
    t, r = tracked[use], ref[use]
    s = _ls(t, r)
    e = t - s * r
    resid = math.sqrt(float(np.add.reduce(e * e)) / e.shape[0])  # the RMS, as np.mean
    # the per-digit fits at once: Σ tracked·model and Σ model² over each digit's bones
    ru = np.where(use, ref, 0.0)[_CHAIN_JOINTS]
    tu = np.where(use, tracked, 0.0)[_CHAIN_JOINTS]
    num = np.add.reduceat(tu * ru, _CHAIN_STARTS)
    den = np.add.reduceat(ru * ru, _CHAIN_STARTS)
    any_bone = np.logical_or.reduceat(use[_CHAIN_JOINTS], _CHAIN_STARTS)
    per = {
        f: float(num[i] / den[i]) if any_bone[i] and den[i] > 0 else float("nan")
        for i, f in enumerate(FINGERS)
    }
    return FitResult(scale=s, finger_scales=per, residual_m=resid, bones=int(use.sum()))
