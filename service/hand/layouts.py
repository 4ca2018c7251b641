"""The joint layouts clients send, and how each maps onto the 25 WebXR joints.

A hand arrives either as named joints (``"joints": {name: pose}``) or as MediaPipe's 21
landmarks (``"landmarks": [[x, y, z], ...]``). Joint names may follow any one of three
naming schemes, so that native apps post what their runtime gives them:

===============================  ========================  =====================  ============
WebXR (XRHandJoint)              OpenXR (XR_HAND_JOINT_…)  Unity (XRHandJointID)  MediaPipe
===============================  ========================  =====================  ============
palm (optional, kept aside)      PALM_EXT                  Palm                   —
wrist                            WRIST_EXT                 Wrist                  0 WRIST
thumb-metacarpal                 THUMB_METACARPAL_EXT      ThumbMetacarpal        1 THUMB_CMC
thumb-phalanx-proximal           THUMB_PROXIMAL_EXT        ThumbProximal          2 THUMB_MCP
thumb-phalanx-distal             THUMB_DISTAL_EXT          ThumbDistal            3 THUMB_IP
thumb-tip                        THUMB_TIP_EXT             ThumbTip               4 THUMB_TIP
<f>-finger-metacarpal            <F>_METACARPAL_EXT        <F>Metacarpal          — (inferred)
<f>-finger-phalanx-proximal      <F>_PROXIMAL_EXT          <F>Proximal            <F>_MCP
<f>-finger-phalanx-intermediate  <F>_INTERMEDIATE_EXT      <F>Intermediate        <F>_PIP
<f>-finger-phalanx-distal        <F>_DISTAL_EXT            <F>Distal              <F>_DIP
<f>-finger-tip                   <F>_TIP_EXT               <F>Tip                 <F>_TIP
===============================  ========================  =====================  ============

with the fingers ``<f>`` = ``index``, ``middle``, ``ring``, ``pinky`` in WebXR; ``INDEX``,
``MIDDLE``, ``RING``, ``LITTLE`` in OpenXR; ``Index``, ``Middle``, ``Ring``, ``Little`` in
Unity; MediaPipe's landmarks 5–8 (index), 9–12 (middle), 13–16 (ring), 17–20 (pinky), each
``MCP, PIP, DIP, TIP`` (MediaPipe names the fingers ``INDEX_FINGER``, ``MIDDLE_FINGER``,
``RING_FINGER`` and ``PINKY``).

Rules: one hand uses one scheme (mixing two is a 422 naming both); two names for one
joint (``"wrist"`` and ``"Wrist"``) are a 422 naming the joint; an unknown name is a 422
listing the schemes. Joints may be missing or ``null`` (see :mod:`service.hand.tracked`).

The finger metacarpal joints (the bases of the metacarpal bones, by the wrist) have no
MediaPipe landmark. :func:`landmark_positions` infers them from the hand model's palm:
the similarity transform (rotation, uniform scale, translation; Umeyama's least
squares) that best carries the model's rest wrist, thumb CMC and four finger MCP joints
onto the landmarks carries the model's four finger metacarpal joints along with them.

Coordinates
-----------
Positions and orientations are accepted in any right-handed frame in metres (WebXR's
and OpenXR's reference spaces, or MediaPipe's world landmarks: right-handed, ``x``
right, ``y`` down, ``z`` away from the camera, origin at the hand's centre). Objects
must be posed in the same frame. Unity's world is left-handed: a hand with
``"coordinates": "unity"`` is converted on arrival by :func:`from_unity` (position
``z`` negated, quaternion ``(x, y, z, w) → (-x, -y, z, w)``, what the Unity OpenXR
plug-in's ``XrPosef(Pose)`` does), so that Unity XR Hands' joint poses can be posted as
they are; the results are then in the right-handed frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from service.errors import InvalidInput
from service.hand.joints import FINGERS, JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PALM
from service.limits import MAX_COORDINATE

__all__ = [
    "JOINT_LAYOUTS",
    "LAYOUT_NAMES",
    "MEDIAPIPE_LANDMARKS",
    "MEDIAPIPE_ROWS",
    "MEDIAPIPE_UNTRACKED",
    "fit_similarity",
    "from_unity",
    "landmark_positions",
    "parse_landmarks",
    "webxr_joints",
]

JOINT_LAYOUTS: tuple[str, ...] = ("webxr", "openxr", "unity")
"""The naming schemes of ``joints``."""

_OPENXR_FINGER = {"index": "INDEX", "middle": "MIDDLE", "ring": "RING", "pinky": "LITTLE"}
_UNITY_FINGER = {"index": "Index", "middle": "Middle", "ring": "Ring", "pinky": "Little"}
_OPENXR_PART = {
    "metacarpal": "METACARPAL",
    "phalanx-proximal": "PROXIMAL",
    "phalanx-intermediate": "INTERMEDIATE",
    "phalanx-distal": "DISTAL",
    "tip": "TIP",
}


def _other_name(webxr: str, layout: str) -> str:
    """A WebXR joint name in the OpenXR or Unity scheme."""
    if webxr in (PALM, "wrist"):
        return f"XR_HAND_JOINT_{webxr.upper()}_EXT" if layout == "openxr" else webxr.title()
    digit, _, part = webxr.partition("-")
    part = part.removeprefix("finger-")
    if layout == "openxr":
        name = "THUMB" if digit == "thumb" else _OPENXR_FINGER[digit]
        return f"XR_HAND_JOINT_{name}_{_OPENXR_PART[part]}_EXT"
    name = "Thumb" if digit == "thumb" else _UNITY_FINGER[digit]
    return name + _OPENXR_PART[part].title()


LAYOUT_NAMES: dict[str, tuple[str, ...]] = {
    "webxr": (*JOINT_NAMES, PALM),
    "openxr": tuple(_other_name(n, "openxr") for n in (*JOINT_NAMES, PALM)),
    "unity": tuple(_other_name(n, "unity") for n in (*JOINT_NAMES, PALM)),
}
"""Each scheme's 26 names in WebXR joint order, ``palm`` last (row 25)."""

_WEBXR = frozenset(LAYOUT_NAMES["webxr"])
_WEBXR_OF = {
    name: LAYOUT_NAMES["webxr"][row]
    for layout in JOINT_LAYOUTS[1:]
    for row, name in enumerate(LAYOUT_NAMES[layout])
}
_LAYOUT_OF = {name: layout for layout in JOINT_LAYOUTS for name in LAYOUT_NAMES[layout]}
_NAME_SETS = {layout: frozenset(LAYOUT_NAMES[layout]) for layout in JOINT_LAYOUTS}

MEDIAPIPE_LANDMARKS: tuple[str, ...] = (
    "WRIST",
    "THUMB_CMC", "THUMB_MCP", "THUMB_IP", "THUMB_TIP",
    *(
        f"{f}_{p}"
        for f in ("INDEX_FINGER", "MIDDLE_FINGER", "RING_FINGER", "PINKY")
        for p in ("MCP", "PIP", "DIP", "TIP")
    ),
)  # fmt: skip
"""MediaPipe's 21 hand landmarks in its order."""

_WEBXR_OF_LANDMARK = (
    "wrist",
    "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
    *(
        f"{f}-finger-{p}"
        for f in FINGERS[1:]
        for p in ("phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")
    ),
)  # fmt: skip
MEDIAPIPE_ROWS: np.ndarray = np.array([JOINT_INDEX[n] for n in _WEBXR_OF_LANDMARK])
"""(21,) int: the WebXR joint row of each MediaPipe landmark."""
MEDIAPIPE_ROWS.flags.writeable = False

MEDIAPIPE_UNTRACKED: np.ndarray = np.array(
    [JOINT_INDEX[f"{f}-finger-metacarpal"] for f in FINGERS[1:]]
)
"""(4,) int: the WebXR rows no landmark gives, the finger metacarpal joints."""
MEDIAPIPE_UNTRACKED.flags.writeable = False

# the palm's joints the similarity fit of landmark_positions matches: the wrist, the
# thumb's CMC and the four finger MCPs (they move with the palm, not with the fingers)
_PALM_ROWS = np.array(
    [JOINT_INDEX["wrist"], JOINT_INDEX["thumb-metacarpal"]]
    + [JOINT_INDEX[f"{f}-finger-phalanx-proximal"] for f in FINGERS[1:]]
)


_TITLES = {"webxr": "WebXR", "openxr": "OpenXR", "unity": "Unity XR Hands"}


def _scheme_examples(layout: str) -> str:
    names = LAYOUT_NAMES[layout]
    return (
        f"{_TITLES[layout]} ({names[0]!r}, {names[1]!r}, …, {names[24]!r}, "
        f"optional {names[25]!r})"
    )


def webxr_joints(joints: Mapping) -> tuple[Mapping, str]:
    """A hand's joints under WebXR names, and the scheme they came in.

    Parameters
    ----------
    joints : mapping of str to object
        Joint name -> pose, the names of one scheme of :data:`LAYOUT_NAMES`.

    Returns
    -------
    joints : mapping of str to object
        ``joints`` itself when its names are WebXR's, else a new dict under WebXR
        names (the values are not copied).
    layout : {"webxr", "openxr", "unity"}
        ``"webxr"`` for an empty mapping.

    Raises
    ------
    InvalidInput
        An unknown name (the message lists the schemes), two names for one joint, or
        names of two schemes.
    """
    if not isinstance(joints, Mapping):
        raise InvalidInput(f"expected `joints` to be an object, got {type(joints).__name__}")
    if _WEBXR.issuperset(joints):
        return joints, "webxr"
    layout = _LAYOUT_OF.get(next(iter(joints)))
    if layout is None or not _NAME_SETS[layout].issuperset(joints):
        layout = _layout_of(joints)  # a 422 that says why
    return {_WEBXR_OF[name]: value for name, value in joints.items()}, layout


def _layout_of(joints: Mapping) -> str:
    """The one scheme of a hand's names (or a 422 that says what is wrong)."""
    unknown = [k for k in joints if k not in _LAYOUT_OF]
    if unknown:
        shown = ", ".join(repr(k) for k in sorted(map(str, unknown))[:5])
        more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
        raise InvalidInput(
            f"unknown joint name(s) {shown}{more}; expected the names of one of the "
            f"layouts {'; '.join(_scheme_examples(la) for la in JOINT_LAYOUTS)}"
        )
    by_joint: dict[str, list[str]] = {}
    for name in joints:
        by_joint.setdefault(_WEBXR_OF.get(name, name), []).append(name)
    twice = {j: names for j, names in by_joint.items() if len(names) > 1}
    if twice:
        joint, names = next(iter(twice.items()))
        raise InvalidInput(
            f"joint {joint!r} is given twice, as {' and '.join(map(repr, names))}; "
            "expected each joint once, under the names of one layout"
        )
    layouts = {la: [k for k in joints if _LAYOUT_OF[k] == la] for la in JOINT_LAYOUTS}
    used = [la for la in JOINT_LAYOUTS if layouts[la]]
    if len(used) > 1:
        shown = " and ".join(f"{_TITLES[la]} ({layouts[la][0]!r}, …)" for la in used)
        raise InvalidInput(f"expected the joint names of one layout, got names of {shown}")
    return used[0]


def from_unity(matrices: np.ndarray) -> np.ndarray:
    """Poses in Unity's left-handed world as poses in the right-handed one (``z`` flipped).

    ``M' = S M S`` with ``S = diag(1, 1, -1, 1)``: a position's ``z`` is negated, a
    rotation ``R`` becomes ``S R S`` (quaternion ``(x, y, z, w) → (-x, -y, z, w)``).
    Unity XR Hands' joint frames (``+Z`` toward the fingertip, ``+Y`` out of the back of
    the hand) then follow the WebXR convention (``-Z`` toward the fingertip).

    Parameters
    ----------
    matrices : (..., 4, 4) float64
        NaN entries (unknown parts) stay NaN.

    Returns
    -------
    (..., 4, 4) float64
        A new array.
    """
    return np.asarray(matrices, dtype=np.float64) * _UNITY_SIGNS


_UNITY_SIGNS = np.ones((4, 4))
_UNITY_SIGNS[2, :] *= -1.0
_UNITY_SIGNS[:, 2] *= -1.0


_PLAIN = frozenset((float, int))


def _plain_landmarks(value: object) -> np.ndarray | None:
    """The landmarks when they are 21 JSON lists of 3 plain finite numbers in range,
    else None (the per-landmark checks then say what is wrong)."""
    if type(value) is not list or len(value) != len(MEDIAPIPE_LANDMARKS):
        return None
    for point in value:
        if type(point) is not list or len(point) != 3 or not _PLAIN.issuperset(map(type, point)):
            return None
    try:
        out = np.array(value, dtype=np.float64)
    except OverflowError:
        return None
    if not (np.isfinite(out).all() and np.abs(out).max() <= MAX_COORDINATE):
        return None
    return out


def parse_landmarks(value: object) -> np.ndarray:
    """Validate MediaPipe's 21 landmarks.

    Parameters
    ----------
    value : sequence of 21 sequences of 3 numbers
        ``[x, y, z]`` per landmark, metres, MediaPipe's order (:data:`MEDIAPIPE_LANDMARKS`).

    Returns
    -------
    (21, 3) float64

    Raises
    ------
    InvalidInput
        Another count, a landmark that is not 3 finite numbers, or a coordinate beyond
        10⁶ m.
    """
    plain = _plain_landmarks(value)
    if plain is not None:
        return plain
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        raise InvalidInput(
            f"expected `landmarks` to be a list of 21 [x, y, z], got {type(value).__name__}"
        )
    if len(value) != len(MEDIAPIPE_LANDMARKS):  # type: ignore[arg-type]
        raise InvalidInput(
            f"expected `landmarks` to hold MediaPipe's 21 hand landmarks, got {len(value)}"  # type: ignore[arg-type]
        )
    out = np.empty((len(MEDIAPIPE_LANDMARKS), 3))
    for i, point in enumerate(value):  # type: ignore[arg-type]
        where = f"`landmarks[{i}]` ({MEDIAPIPE_LANDMARKS[i]})"
        if isinstance(point, (str, bytes, Mapping)) or not hasattr(point, "__len__"):
            raise InvalidInput(f"expected {where} to be [x, y, z], got {type(point).__name__}")
        if len(point) != 3:
            raise InvalidInput(f"expected {where} to have 3 components, got {len(point)}")
        for c, x in enumerate(point):
            if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
                raise InvalidInput(f"expected {where} to hold numbers, got {type(x).__name__}")
            f = float(x)
            if not math.isfinite(f) or abs(f) > MAX_COORDINATE:
                raise InvalidInput(f"expected {where} to be finite metres, got {f}")
            out[i, c] = f
    return out


def fit_similarity(
    source: np.ndarray, target: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity transform that best maps matched points onto others.

    Minimises ``Σ |s R x_i + t − y_i|²`` (Umeyama, IEEE TPAMI 13(4), 1991): a proper
    rotation, a uniform scale and a translation.

    Parameters
    ----------
    source, target : (N, 3) float64
        Matched points, ``N ≥ 3`` not all on a line for a unique rotation.

    Returns
    -------
    scale : float
    rotation : (3, 3) float64
    translation : (3,) float64
    """
    mx, my = source.mean(axis=0), target.mean(axis=0)
    x, y = source - mx, target - my
    u, d, vt = np.linalg.svd(y.T @ x)
    sign = np.ones(3)
    sign[2] = np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0
    r = (u * sign) @ vt
    var = float(np.einsum("ij,ij->", x, x))
    s = float(d @ sign) / var if var > 0 else 1.0
    return s, r, my - s * r @ mx


def landmark_positions(landmarks: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """The 25 WebXR joint positions of MediaPipe's 21 landmarks.

    Landmarks go to their joints (:data:`MEDIAPIPE_ROWS`); the four finger metacarpal
    joints are the model's, carried by the similarity transform that best maps the
    model's rest wrist, thumb CMC and finger MCP joints onto their landmarks.

    Parameters
    ----------
    landmarks : (21, 3) float64
        MediaPipe's order, metres.
    rest : (25, 3) float64
        The hand model's rest joint positions (``HandModel.rest_positions()``).

    Returns
    -------
    (25, 3) float64

    Raises
    ------
    InvalidInput
        The palm's landmarks do not span a plane (all within 1 mm of a line).
    """
    out = np.empty((NUM_JOINTS, 3))
    out[MEDIAPIPE_ROWS] = landmarks
    palm = out[_PALM_ROWS]
    spread = np.linalg.svd(palm - palm.mean(axis=0), compute_uv=False)
    if spread[1] < 1e-3:
        raise InvalidInput(
            "no usable hand: expected the landmarks of the wrist, the thumb's CMC and the "
            "finger MCPs to span the palm, got them (nearly) on a line"
        )
    s, r, t = fit_similarity(rest[_PALM_ROWS], palm)
    out[MEDIAPIPE_UNTRACKED] = s * rest[MEDIAPIPE_UNTRACKED] @ r.T + t
    return out
