"""Joint angles to joint poses by forward kinematics on a hand model's rest skeleton.

Angles are in degrees, measured from the model's rest (bind) pose, given per digit::

    {"index": {"mcp_flexion": 45, "mcp_abduction": 5, "pip_flexion": 60, "dip_flexion": 30},
     "thumb": {"cmc_flexion": 20, "cmc_abduction": 10, "mcp_flexion": 30, "ip_flexion": 20}}

Missing digits and missing values are 0 (rest). Degrees of freedom and the joint that
carries them:

=========  ==================  ===============================  ==========
digit      dof                 joint (WebXR)                    range, deg
=========  ==================  ===============================  ==========
finger     ``mcp_flexion``     ``<f>-finger-phalanx-proximal``   -30 … 90
finger     ``mcp_abduction``   ``<f>-finger-phalanx-proximal``   -20 … 20
finger     ``pip_flexion``     ``<f>-finger-phalanx-intermediate`` 0 … 110
finger     ``dip_flexion``     ``<f>-finger-phalanx-distal``     -10 … 90
thumb      ``cmc_flexion``     ``thumb-metacarpal``              -15 … 50
thumb      ``cmc_abduction``   ``thumb-metacarpal``                0 … 60
thumb      ``mcp_flexion``     ``thumb-phalanx-proximal``          0 … 60
thumb      ``ip_flexion``      ``thumb-phalanx-distal``          -15 … 80
=========  ==================  ===============================  ==========

The ranges are the active ranges of motion of the American Academy of Orthopaedic
Surgeons (*Joint Motion: Method of Measuring and Recording*, AAOS 1965; the values
tabulated in Hume et al., "Functional range of motion of the joints of the hand",
J. Hand Surg. 15A:240-243, 1990), rounded. Negative flexion is hyperextension.
Out-of-range values are **rejected** (a validator should not silently alter its input).

Axes. Flexion rotates about the joint frame's X axis so that the distal bone bends
toward the palm (the frame's -Y side); abduction rotates about the joint frame's Y
axis. Positive abduction spreads a finger away from the middle finger (index, middle:
toward the thumb; ring, pinky: away from it) and moves the thumb away from the index
finger; the sign of the rotation therefore depends on handedness, so that the same
angles give mirror-image poses on a left and a right hand. This assumes the model's
joint frames follow the WebXR convention (+Y dorsal, -Z along the bone), which holds
for the built-in hands and for the WebXR generic hand asset.
"""

from __future__ import annotations

import json
import math
import weakref
from collections.abc import Mapping
from functools import lru_cache
from numbers import Real
from pathlib import Path

import numpy as np

from service.errors import InvalidInput
from service.hand.joints import FINGERS, JOINT_INDEX, NUM_JOINTS, PARENTS, WRIST
from service.hand.model import HandModel
from service.hand.transforms import axis_angle_matrix, invert_rigid, is_rigid

__all__ = [
    "ANGLE_LIMITS",
    "DOFS",
    "PRESETS_DIR",
    "angles_to_poses",
    "list_presets",
    "load_preset",
    "local_rotations",
    "validate_angles",
]

FINGER_DOFS = ("mcp_flexion", "mcp_abduction", "pip_flexion", "dip_flexion")
THUMB_DOFS = ("cmc_flexion", "cmc_abduction", "mcp_flexion", "ip_flexion")
DOFS: dict[str, tuple[str, ...]] = {
    f: (THUMB_DOFS if f == "thumb" else FINGER_DOFS) for f in FINGERS
}

_FINGER_LIMITS = {
    "mcp_flexion": (-30.0, 90.0),
    "mcp_abduction": (-20.0, 20.0),
    "pip_flexion": (0.0, 110.0),
    "dip_flexion": (-10.0, 90.0),
}
_THUMB_LIMITS = {
    "cmc_flexion": (-15.0, 50.0),
    "cmc_abduction": (0.0, 60.0),
    "mcp_flexion": (0.0, 60.0),
    "ip_flexion": (-15.0, 80.0),
}
ANGLE_LIMITS: dict[str, dict[str, tuple[float, float]]] = {
    f: dict(_THUMB_LIMITS if f == "thumb" else _FINGER_LIMITS) for f in FINGERS
}
"""Accepted range (degrees, inclusive) of every degree of freedom, per digit."""

# (digit, dof) -> (joint name, axis: "flex" | "abd")
_DOF_JOINT: dict[tuple[str, str], tuple[str, str]] = {}
for _f in FINGERS[1:]:
    _DOF_JOINT[(_f, "mcp_flexion")] = (f"{_f}-finger-phalanx-proximal", "flex")
    _DOF_JOINT[(_f, "mcp_abduction")] = (f"{_f}-finger-phalanx-proximal", "abd")
    _DOF_JOINT[(_f, "pip_flexion")] = (f"{_f}-finger-phalanx-intermediate", "flex")
    _DOF_JOINT[(_f, "dip_flexion")] = (f"{_f}-finger-phalanx-distal", "flex")
_DOF_JOINT[("thumb", "cmc_flexion")] = ("thumb-metacarpal", "flex")
_DOF_JOINT[("thumb", "cmc_abduction")] = ("thumb-metacarpal", "abd")
_DOF_JOINT[("thumb", "mcp_flexion")] = ("thumb-phalanx-proximal", "flex")
_DOF_JOINT[("thumb", "ip_flexion")] = ("thumb-phalanx-distal", "flex")

#: the axes of :func:`local_rotations`' batch: X for the flexions, then Y for the abductions
_FLEX_ABD_AXES = np.repeat(np.eye(3)[:2], NUM_JOINTS, axis=0)
_FLEX_ABD_AXES.flags.writeable = False

# sign of a positive abduction as a rotation about the joint's +Y, right hand
_ABDUCTION_SIGN = {"thumb": 1.0, "index": 1.0, "middle": 1.0, "ring": -1.0, "pinky": -1.0}

PRESETS_DIR: Path = Path(__file__).resolve().parents[2] / "examples" / "poses"


def validate_angles(angles: Mapping[str, object]) -> dict[str, dict[str, float]]:
    """Check joint angles and fill the missing ones with 0.

    Parameters
    ----------
    angles : mapping
        ``{digit: {dof: degrees}}``; see the module docstring.

    Returns
    -------
    dict of str to dict of str to float
        Every digit and every degree of freedom, degrees.

    Raises
    ------
    InvalidInput
        Unknown digit or dof, a non-number, NaN/infinity, or a value out of range
        (the message names the digit, the dof, the joint and the range).
    """
    if not isinstance(angles, Mapping):
        raise InvalidInput(f"expected `angles` to be an object, got {type(angles).__name__}")
    out = {f: dict.fromkeys(DOFS[f], 0.0) for f in FINGERS}
    for digit, dofs in angles.items():
        if digit not in DOFS:
            raise InvalidInput(
                f"unknown digit {digit!r} in `angles`; expected one of {list(FINGERS)}"
            )
        if not isinstance(dofs, Mapping):
            raise InvalidInput(
                f"expected `angles.{digit}` to be an object of {list(DOFS[digit])}, "
                f"got {type(dofs).__name__}"
            )
        for dof, value in dofs.items():
            if dof not in DOFS[digit]:
                raise InvalidInput(
                    f"unknown angle {dof!r} for {digit}; expected one of {list(DOFS[digit])}"
                )
            if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
                raise InvalidInput(
                    f"expected `angles.{digit}.{dof}` to be a number of degrees, "
                    f"got {type(value).__name__}"
                )
            v = float(value)
            if not math.isfinite(v):
                raise InvalidInput(f"expected `angles.{digit}.{dof}` to be finite, got {v}")
            lo, hi = ANGLE_LIMITS[digit][dof]
            if not lo <= v <= hi:
                joint = _DOF_JOINT[(digit, dof)][0]
                raise InvalidInput(
                    f"`angles.{digit}.{dof}` = {v:g} deg is outside the anatomical range "
                    f"[{lo:g}, {hi:g}] deg of joint {joint!r}"
                )
            out[digit][dof] = v
    return out


def local_rotations(angles: Mapping[str, object], handedness: str) -> np.ndarray:
    """Joint-local rotations of the 25 joints for a set of angles.

    Parameters
    ----------
    angles : mapping
        ``{digit: {dof: degrees}}``.
    handedness : str
        ``"left"`` or ``"right"`` (abduction changes sign with handedness).

    Returns
    -------
    (25, 3, 3) float64
        Rotation applied in each joint's own frame (identity where no dof acts);
        flexion ``R_x(-flex)`` then abduction ``R_y(±abd)``, composed as
        ``R_y(abd) @ R_x(-flex)`` (abduct the flexed finger).
    """
    full = validate_angles(angles)
    hand_sign = 1.0 if handedness == "right" else -1.0
    flex = np.zeros(NUM_JOINTS)
    abd = np.zeros(NUM_JOINTS)
    for (digit, dof), (joint, kind) in _DOF_JOINT.items():
        j = JOINT_INDEX[joint]
        a = math.radians(full[digit][dof])
        if kind == "flex":
            flex[j] = a
        else:
            abd[j] = a * _ABDUCTION_SIGN[digit] * hand_sign
    # both rotations of every joint in one batch: R_x(-flex) (rows :25), R_y(abd) (25:)
    rxy = axis_angle_matrix(_FLEX_ABD_AXES, np.concatenate([-flex, abd]))
    return rxy[NUM_JOINTS:] @ rxy[:NUM_JOINTS]


def angles_to_poses(
    model: HandModel,
    angles: Mapping[str, object],
    wrist: np.ndarray | None = None,
) -> np.ndarray:
    """Joint poses from joint angles by forward kinematics on the rest skeleton.

    ``Pose_wrist = wrist`` and, down each chain,
    ``Pose_j = Pose_parent · (bind_parent⁻¹ · bind_j) · L_j`` with ``L_j`` the joint's
    local rotation (:func:`local_rotations`). Bone lengths are those of the model.

    Parameters
    ----------
    model : HandModel
    angles : mapping
        ``{digit: {dof: degrees}}``, see the module docstring; ``{}`` is the rest pose.
    wrist : (4, 4) float64, optional
        World pose of the wrist joint (a rigid transform); default the model's own
        bind pose of the wrist, so that all-zero angles give back ``model.bind``.

    Returns
    -------
    (25, 4, 4) float64
        Joint frame -> world.
    """
    if wrist is None:
        wrist = model.bind[WRIST]
    else:
        wrist = np.asarray(wrist, dtype=np.float64)
        if wrist.shape != (4, 4):
            raise InvalidInput(f"expected `wrist` to be a 4x4 matrix, got shape {wrist.shape}")
        if not bool(is_rigid(wrist, atol=1e-4)):
            raise InvalidInput("expected `wrist` to be a rigid transform (orthonormal, det +1)")
    # each joint's pose from its parent's: (bind_parent⁻¹ · bind_j) · L_j, all at once
    step = _bone_offsets(model).copy()
    step[:, :3, :3] = step[:, :3, :3] @ local_rotations(angles, model.handedness)
    poses = np.empty((NUM_JOINTS, 4, 4))
    for j in range(NUM_JOINTS):  # parents precede children in WebXR order
        p = PARENTS[j]
        poses[j] = (wrist if p < 0 else poses[p]) @ step[j]
    return poses


_OFFSETS: weakref.WeakKeyDictionary[HandModel, np.ndarray] = weakref.WeakKeyDictionary()


def _bone_offsets(model: HandModel) -> np.ndarray:
    """(25, 4, 4) ``bind_parent⁻¹ · bind_j`` (identity for the wrist), cached per model."""
    got = _OFFSETS.get(model)
    if got is None:
        bind = model.bind
        parents = np.array([max(p, 0) for p in PARENTS])
        got = invert_rigid(bind)[parents] @ bind
        got[[j for j, p in enumerate(PARENTS) if p < 0]] = np.eye(4)
        got.flags.writeable = False
        _OFFSETS[model] = got
    return got


def list_presets() -> list[str]:
    """Names of the pose presets shipped in ``examples/poses``.

    Returns
    -------
    list of str
        Sorted file stems.
    """
    return sorted(p.stem for p in PRESETS_DIR.glob("*.json"))


@lru_cache(maxsize=32)
def _read_preset(name: str) -> str:
    path = PRESETS_DIR / f"{name}.json"
    if not path.is_file():
        raise InvalidInput(f"unknown pose preset {name!r}; expected one of {list_presets()}")
    return path.read_text(encoding="utf-8")


def load_preset(name: str) -> dict:
    """A named pose preset: ``{"name", "description", "angles"}``.

    Parameters
    ----------
    name : str
        File stem in ``examples/poses`` (``"open"``, ``"fist"``, ``"pinch"``, ...).

    Returns
    -------
    dict
        A fresh copy; its ``angles`` are validated.
    """
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or ".." in name:
        raise InvalidInput(f"expected a preset name, got {name!r}")
    data = json.loads(_read_preset(name))
    for key in ("name", "description", "angles"):
        if key not in data:
            raise InvalidInput(f"preset {name!r} is missing `{key}`")
    validate_angles(data["angles"])
    return data
