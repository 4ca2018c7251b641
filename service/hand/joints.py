"""The WebXR Hand Input joint set and the paper's finger segments.

Joint order follows the WebXR Hand Input specification (``XRHandJoint``), which is
also OpenXR's ``XrHandJointEXT`` order without its leading ``palm`` joint. OpenXR's
optional 26th joint, ``palm``, is accepted by the pose parser but is not part of the
skeleton.

Segments follow the paper (and anatomy): for the four fingers PP is the proximal
phalanx (bone from ``*-phalanx-proximal`` to ``*-phalanx-intermediate``, driven by the
``*-phalanx-proximal`` joint), MP the intermediate phalanx and DP the distal phalanx
(to the tip). The thumb has no intermediate phalanx: its PP is the metacarpal (driven
by ``thumb-metacarpal``), MP the proximal and DP the distal phalanx. The wrist and the
four finger metacarpals belong to the palm.
"""

from __future__ import annotations

from itertools import pairwise

from service.errors import InvalidInput

__all__ = [
    "FINGERS",
    "JOINT_INDEX",
    "JOINT_LABEL",
    "JOINT_NAMES",
    "NUM_JOINTS",
    "PALM",
    "PARENTS",
    "SEGMENTS",
    "SEGMENT_JOINT",
    "SEGMENT_LABELS",
    "WRIST",
    "finger_chain",
    "finger_of_joint",
    "label_of",
]

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
"""The five digits, radial to ulnar."""

SEGMENTS: tuple[str, ...] = ("PP", "MP", "DP")
"""The paper's three segments of each digit, from the palm to the tip."""

_THUMB = (
    "thumb-metacarpal",
    "thumb-phalanx-proximal",
    "thumb-phalanx-distal",
    "thumb-tip",
)
_FINGER_PARTS = (
    "metacarpal",
    "phalanx-proximal",
    "phalanx-intermediate",
    "phalanx-distal",
    "tip",
)

JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    *_THUMB,
    *(f"{f}-finger-{p}" for f in FINGERS[1:] for p in _FINGER_PARTS),
)
"""The 25 WebXR joint names in specification order."""

NUM_JOINTS: int = len(JOINT_NAMES)
PALM: str = "palm"
"""OpenXR's optional extra joint; accepted in input, not part of the skeleton."""

WRIST: int = 0
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}


def _chain_of(finger: str) -> tuple[int, ...]:
    if finger == "thumb":
        return tuple(JOINT_INDEX[n] for n in _THUMB)
    return tuple(JOINT_INDEX[f"{finger}-finger-{p}"] for p in _FINGER_PARTS)


_CHAINS: dict[str, tuple[int, ...]] = {f: _chain_of(f) for f in FINGERS}


def _parents() -> tuple[int, ...]:
    parents = [-1] * NUM_JOINTS
    for chain in _CHAINS.values():
        parents[chain[0]] = WRIST
        for a, b in pairwise(chain):
            parents[b] = a
    return tuple(parents)


PARENTS: tuple[int, ...] = _parents()
"""Parent joint index of each joint; -1 for the wrist, the wrist for every metacarpal."""

SEGMENT_LABELS: tuple[str, ...] = ("palm", *(f"{f}-{s}" for f in FINGERS for s in SEGMENTS))
"""The 16 labels of a skin triangle or vertex: ``palm`` then ``<finger>-<segment>``."""


def _segment_joint() -> tuple[int, ...]:
    out = [WRIST]
    for f in FINGERS:
        chain = _CHAINS[f]
        # thumb: metacarpal, proximal, distal; fingers: proximal, intermediate, distal
        drivers = chain[0:3] if f == "thumb" else chain[1:4]
        out.extend(drivers)
    return tuple(out)


SEGMENT_JOINT: tuple[int, ...] = _segment_joint()
"""Index of the joint that drives each entry of :data:`SEGMENT_LABELS` (palm: wrist)."""


def _joint_label() -> tuple[int, ...]:
    out = [0] * NUM_JOINTS
    for label, j in enumerate(SEGMENT_JOINT):
        if label:
            out[j] = label
    for f in FINGERS:  # a tip has no bone of its own: it belongs to its distal segment
        out[_CHAINS[f][-1]] = out[_CHAINS[f][-2]]
    return tuple(out)


JOINT_LABEL: tuple[int, ...] = _joint_label()
"""Label (index into :data:`SEGMENT_LABELS`) of skin dominated by each joint: the segment
the joint drives; tips map to their DP; the wrist and finger metacarpals to ``palm``."""


def label_of(finger: str, segment: str) -> int:
    """Index into :data:`SEGMENT_LABELS` of one digit segment.

    Parameters
    ----------
    finger : str
        One of :data:`FINGERS`.
    segment : str
        One of :data:`SEGMENTS` (``"PP"``, ``"MP"``, ``"DP"``), or ``"palm"`` (then
        ``finger`` is ignored and 0 is returned).

    Returns
    -------
    int
    """
    if segment == "palm":
        return 0
    if finger not in FINGERS:
        raise InvalidInput(f"expected `finger` to be one of {list(FINGERS)}, got {finger!r}")
    if segment not in SEGMENTS:
        raise InvalidInput(f"expected `segment` to be one of {list(SEGMENTS)}, got {segment!r}")
    return 1 + 3 * FINGERS.index(finger) + SEGMENTS.index(segment)


def finger_chain(finger: str) -> tuple[int, ...]:
    """Joint indices of one digit from its metacarpal to its tip.

    Parameters
    ----------
    finger : str
        One of :data:`FINGERS`.

    Returns
    -------
    tuple of int
        4 indices for the thumb (metacarpal, proximal, distal, tip), 5 for the fingers
        (metacarpal, proximal, intermediate, distal, tip).
    """
    try:
        return _CHAINS[finger]
    except KeyError:
        raise InvalidInput(
            f"expected `finger` to be one of {list(FINGERS)}, got {finger!r}"
        ) from None


def finger_of_joint(joint: int) -> str | None:
    """The digit a joint belongs to, or ``None`` for the wrist.

    Parameters
    ----------
    joint : int
        Index into :data:`JOINT_NAMES`.

    Returns
    -------
    str or None
    """
    for f, chain in _CHAINS.items():
        if joint in chain:
            return f
    return None
