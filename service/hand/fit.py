"""Fit a hand model's size to a tracked hand from bone lengths."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.errors import InvalidInput
from service.hand.joints import FINGERS, NUM_JOINTS, PARENTS, finger_chain
from service.hand.model import HandModel
from service.hand.pose import JointPoses

__all__ = ["FitResult", "fit_scale", "tracked_bone_lengths"]

_MIN_BONE = 1e-6  # bones shorter than this (m) carry no scale information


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
    parents = np.array(PARENTS)
    out = np.linalg.norm(p - p[np.maximum(parents, 0)], axis=1)
    out[parents < 0] = 0.0
    return out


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
    ref = model.bone_lengths()
    use = np.isfinite(tracked) & (ref > _MIN_BONE)
    if not np.any(use):
        raise InvalidInput("cannot fit a scale: no bone is present in both hand and model")
    s = _ls(tracked[use], ref[use])
    resid = float(np.sqrt(np.mean((tracked[use] - s * ref[use]) ** 2)))
    per: dict[str, float] = {}
    for f in FINGERS:
        idx = np.array(finger_chain(f))
        u = idx[use[idx]]
        per[f] = _ls(tracked[u], ref[u]) if len(u) else float("nan")
    return FitResult(scale=s, finger_scales=per, residual_m=resid, bones=int(use.sum()))
