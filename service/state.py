"""The hand's state over time: free → manipulating → released (the paper's §3.2).

Per frame the tracker takes the joint poses, the rule verdicts per object and the
objects' poses, and decides:

* **stability (eq. 44)**: for the thumb–finger angles φ_j (the angle between the
  thumb's direction, proximal phalanx to tip, and each finger's, proximal phalanx to
  tip), the change over the last n frames against the change over the n before,
  ``|φ^t − φ^(t−n)| / |φ^(t−n) − φ^(t−2n)| < δvar``. The ratio's denominator is zero for
  a hand that has not moved, so a change below ``stable_angle_deg`` counts as steady
  whatever the ratio (the guard). The test needs 2n + 1 frames of history.
* **start**: a free hand starts manipulating an object when the object's four rules
  hold, the hand is steady and the PIP flexion (the paper's "MIP") of the index and
  middle fingers, the larger of the two, has reached ``quarter_range`` of its range
  (0–110°, Hume et al. 1990). At that frame the object's pose relative to the wrist is
  stored as a motor ``D = M_wrist⁻¹ M_object``.
* **hold**: every later frame the object's pose is ``M_wrist D``: it follows the hand.
* **release**: when the PIP flexion drops below the quarter of its range again (the
  fingers open) or the rules fail. A held object survives up to ``hysteresis_frames``
  consecutive failing frames, and in any case ``hysteresis_ms`` from the first, so
  that one bad tracking frame does not drop it; it is released on the next.
  The release frame reports ``released``; the object stays where it was let go and
  the next frame is ``free`` again.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

import cga
from service.hand.joints import JOINT_INDEX, WRIST
from service.thresholds import Thresholds

__all__ = ["PIP_RANGE_DEG", "HandState", "StateTracker", "StateUpdate", "hand_angles"]

PIP_RANGE_DEG = 110.0
_FINGERS = ("index", "middle", "ring", "pinky")


class HandState:
    FREE = "free"
    MANIPULATING = "manipulating"
    RELEASED = "released"


def _bone_vectors() -> tuple[np.ndarray, np.ndarray]:
    """Joint index pairs (to, from) of the vectors the angles are taken between: the
    thumb and the four fingers (proximal phalanx to tip), then for index and middle the
    intermediate − proximal and distal − intermediate phalanges."""
    j = JOINT_INDEX
    to = [j["thumb-tip"]] + [j[f"{f}-finger-tip"] for f in _FINGERS]
    frm = [j["thumb-phalanx-proximal"]] + [j[f"{f}-finger-phalanx-proximal"] for f in _FINGERS]
    for f in ("index", "middle"):
        to.append(j[f"{f}-finger-phalanx-intermediate"])
        frm.append(j[f"{f}-finger-phalanx-proximal"])
    for f in ("index", "middle"):
        to.append(j[f"{f}-finger-phalanx-distal"])
        frm.append(j[f"{f}-finger-phalanx-intermediate"])
    return np.array(to), np.array(frm)


_TO, _FROM = _bone_vectors()
# the six angles: thumb against each finger, then the two PIP flexions
_FIRST = np.array([0, 0, 0, 0, 5, 6])
_SECOND = np.array([1, 2, 3, 4, 7, 8])


def hand_angles(poses: np.ndarray) -> tuple[np.ndarray, float]:
    """Thumb–finger angles φ ``(4,)`` (index, middle, ring, pinky) and the PIP flexion
    (the larger of index and middle), degrees, from joint poses ``(25, 4, 4)``."""
    p = poses[:, :3, 3]
    d = p[_TO] - p[_FROM]  # (9, 3)
    norms = np.sqrt(np.sum(d * d, axis=-1))  # as np.linalg.norm(d, axis=-1)
    dots = np.sum(d[_FIRST] * d[_SECOND], axis=-1)
    cos = dots / (norms[_FIRST] * norms[_SECOND])
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return ang[:4], max(float(ang[4]), float(ang[5]))


@dataclass
class _Held:
    relative: np.ndarray  # motor D = M_wrist⁻¹ M_object, (32,)
    pose: np.ndarray  # current object pose (4, 4)
    relative_matrix: np.ndarray  # D as a (4, 4) matrix: the pose is ``wrist @ D``
    failing_frames: int = 0
    failing_since_ms: float | None = None


@dataclass
class StateUpdate:
    """What one frame changed."""

    state: str
    stable: bool
    pip_deg: float
    phi_deg: list[float]
    held: dict[str, np.ndarray] = field(default_factory=dict)  # object id -> pose (4, 4)
    events: list[dict] = field(default_factory=list)


class StateTracker:
    """The temporal state of one hand (one per session)."""

    def __init__(self, thresholds: Thresholds) -> None:
        self.thresholds = thresholds
        self.history: deque[np.ndarray] = deque(maxlen=2 * thresholds.stability_frames + 1)
        self.state = HandState.FREE
        self.held: dict[str, _Held] = {}
        self.released_poses: dict[str, np.ndarray] = {}

    def _stable(self) -> bool:
        n = self.thresholds.stability_frames
        if len(self.history) < 2 * n + 1:
            return False
        now, mid, old = self.history[-1], self.history[-1 - n], self.history[-1 - 2 * n]
        change, before = np.abs(now - mid), np.abs(mid - old)
        steady = (change <= self.thresholds.stable_angle_deg) | (
            change < self.thresholds.delta_var * before
        )
        return bool(steady.all())

    def update(
        self,
        timestamp_ms: float,
        poses: np.ndarray,
        valid: dict[str, bool],
        object_poses: dict[str, np.ndarray],
    ) -> StateUpdate:
        """Advance one frame.

        Parameters
        ----------
        timestamp_ms : float
        poses : (25, 4, 4) float64
            This frame's joint poses.
        valid : dict of object id to bool
            Whether all four rules hold for each object this frame.
        object_poses : dict of object id to (4, 4) float64
            Where each object is before this frame's update (held ones included).
        """
        th = self.thresholds
        phi, pip = hand_angles(poses)
        self.history.append(phi)
        stable = self._stable()
        closed = pip >= th.quarter_range * PIP_RANGE_DEG
        events: list[dict] = []
        if self.state == HandState.RELEASED:
            self.state = HandState.FREE
        if self.state == HandState.FREE:
            starting = [oid for oid, ok in valid.items() if ok] if closed and stable else []
            if starting:
                reverse_wrist = cga.reverse(cga.matrix4_to_motor(poses[WRIST]))
            for oid in starting:
                rel = cga.geometric_product(reverse_wrist, cga.matrix4_to_motor(object_poses[oid]))
                self.held[oid] = _Held(
                    relative=rel,
                    pose=object_poses[oid].copy(),
                    relative_matrix=cga.motor_to_matrix4(rel),
                )
                events.append(
                    {"event": "grasp_start", "object_id": oid, "timestamp_ms": timestamp_ms}
                )
            if starting:
                self.state = HandState.MANIPULATING
        elif self.state == HandState.MANIPULATING:
            for oid, h in list(self.held.items()):
                failing = not (closed and valid.get(oid, False))
                if not failing:
                    h.failing_frames, h.failing_since_ms = 0, None
                else:
                    h.failing_frames += 1
                    if h.failing_since_ms is None:
                        h.failing_since_ms = timestamp_ms
                    waited = timestamp_ms - h.failing_since_ms
                    if h.failing_frames > th.hysteresis_frames and waited >= th.hysteresis_ms:
                        reason = "fingers opened" if not closed else "rules failed"
                        events.append(
                            {"event": "release", "object_id": oid, "timestamp_ms": timestamp_ms,
                             "reason": reason}
                        )  # fmt: skip
                        self.released_poses[oid] = h.pose
                        del self.held[oid]
            if not self.held:
                self.state = HandState.RELEASED
        if self.held:
            # M_wrist D as matrices: the matrix of a motor product is the product of the
            # matrices (and the wrist's matrix is the tracked pose itself)
            wrist = poses[WRIST]
            for h in self.held.values():
                h.pose = wrist @ h.relative_matrix
        return StateUpdate(
            state=self.state,
            stable=stable,
            pip_deg=float(pip),
            phi_deg=[float(x) for x in phi],
            held={oid: h.pose for oid, h in self.held.items()},
            events=events,
        )
