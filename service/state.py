"""The hand's state over time: free → manipulating → released (the paper's §3.2).

Per frame the tracker takes the joint poses, the rule verdicts per object, the objects'
poses and the hand frame held objects follow, and decides:

* **stability (eq. 44)**: for the thumb–finger angles φ_j (the angle between the
  thumb's direction, proximal phalanx to tip, and each finger's, proximal phalanx to
  tip), the change over the last n frames against the change over the n before,
  ``|φ^t − φ^(t−n)| / |φ^(t−n) − φ^(t−2n)| < δvar``. The ratio's denominator is zero for
  a hand that has not moved, so a change below ``stable_angle_deg`` counts as steady
  whatever the ratio (the guard). The test needs 2n + 1 frames of history.
* **start**: a free hand starts manipulating an object when the object's four rules
  hold, the hand is steady and the PIP flexion (the paper's "MIP") of the index and
  middle fingers, the larger of the two, has reached ``quarter_range`` of its range
  (0–110°, Hume et al. 1990). At that frame the object's pose relative to the hand
  frame is stored as a motor ``D = M_hand⁻¹ M_object``.
* **hold**: every later frame the object's pose is ``M_hand D``: it follows the hand.
  The frame's contacts are found with the object there too
  (:meth:`StateTracker.carried`), not where the last frame left it, which a moving
  hand has left behind by its motion of one frame (3 mm at 0.3 m/s and 90 Hz: more
  than a pinch presses into what it holds).
  The hand frame is the session's palm frame (:func:`service.filtering.palm_pose` of
  the filtered joints: the wrist, the metacarpals and the MCP joints, which move
  together), not the raw wrist joint, whose orientation alone jitters by the degree
  a headset gives it (1° at 10 cm is 1.7 mm of the object).
* **release**: when the PIP flexion drops below the quarter of its range again (the
  fingers open), the hand no longer holds on to the object (fewer than two digits
  touch it: let go), or the rules fail.
  Opening and letting go are what a user does to release: a held object survives up
  to ``hysteresis_frames`` consecutive such frames, and in any case ``hysteresis_ms``
  from the first, so that one bad tracking frame does not drop it; it is released on
  the next. Rules that fail while the hand stays closed and holds on to the object
  (a marginal grip: the friction cone missed by a degree, the thumb's contact a
  millimetre off) release it only after ``grip_hysteresis_ms`` of failing frames in a
  row (and more than ``hysteresis_frames``): tracking noise, even filtered, makes such
  grips fail for runs of tens of frames (``bench/bench_temporal.py``), while a grip
  still broken that long is a real one.
  The release frame reports ``released``; the object stays where it was let go and
  the next frame is ``free`` again.
* **tracking loss**, measured in timestamps: a frame without a hand
  (:meth:`StateTracker.untracked`) changes nothing but the clock: held objects stay
  held where they are, the hysteresis does not count it. Once the hand has been unseen
  for more than ``tracking_loss_ms`` (on the first frame after that, with a hand or
  without) the hand is lost: a ``tracking_lost`` event, then a ``release`` (reason
  ``tracking lost``) per held object, the state ``released`` (``free`` if nothing was
  held) and the eq. 44 history cleared.

The tracker changes its memory only at the end of a call, in one assignment: a call
that raises leaves it as it was.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

import cga
from service.hand.joints import JOINT_INDEX
from service.thresholds import Thresholds

__all__ = [
    "PIP_RANGE_DEG",
    "HandState",
    "StateTracker",
    "StateUpdate",
    "TrackerMemory",
    "hand_angles",
    "holding_on",
]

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


def holding_on(contacts: Iterable, object_ids: Iterable[str]) -> dict[str, bool]:
    """Whether the hand still holds on to each object: two digits (or a digit and the
    palm) touch it. One digit alone, or none, is a hand letting go.

    Parameters
    ----------
    contacts : iterable of service.collision.Contact
        This frame's contacts (``object_id``, ``finger``).
    object_ids : iterable of str
    """
    digits: dict[str, set[str]] = {oid: set() for oid in object_ids}
    for c in contacts:
        digits.setdefault(c.object_id, set()).add(c.finger)
    return {oid: len(d) >= 2 for oid, d in digits.items()}


@dataclass(frozen=True)
class _Held:
    relative: np.ndarray  # motor D = M_hand⁻¹ M_object, (32,)
    relative_matrix: np.ndarray  # D as a (4, 4) matrix: the pose is ``hand @ D``
    pose: np.ndarray  # current object pose (4, 4)
    failing_frames: int = 0  # consecutive frames the rules failed
    failing_since_ms: float | None = None
    letgo_frames: int = 0  # consecutive frames the hand was open or not touching
    letgo_since_ms: float | None = None

    def after(
        self, ok: bool, letting_go: bool, timestamp_ms: float, th: Thresholds
    ) -> tuple[_Held, bool]:
        """This record after a frame (the rules held: ``ok``; the hand open or not
        touching: ``letting_go``), and whether the object is released."""
        if ok:
            return replace(self, failing_frames=0, failing_since_ms=None, letgo_frames=0,
                           letgo_since_ms=None), False  # fmt: skip
        since = timestamp_ms if self.failing_since_ms is None else self.failing_since_ms
        h = replace(self, failing_frames=self.failing_frames + 1, failing_since_ms=since)
        if letting_go:
            start = timestamp_ms if h.letgo_since_ms is None else h.letgo_since_ms
            h = replace(h, letgo_frames=h.letgo_frames + 1, letgo_since_ms=start)
        else:
            h = replace(h, letgo_frames=0, letgo_since_ms=None)
        frames = h.letgo_frames if letting_go else h.failing_frames
        waited = timestamp_ms - (h.letgo_since_ms if letting_go else since)
        limit = th.hysteresis_ms if letting_go else th.grip_hysteresis_ms
        return h, frames > th.hysteresis_frames and waited >= limit


def _grasped(starting, hand_frame: np.ndarray, object_poses) -> dict[str, _Held]:
    """A held record per object of ``starting``: its pose relative to the hand frame,
    the motor ``D = M_hand⁻¹ M_object``."""
    reverse_hand = cga.reverse(cga.matrix4_to_motor(hand_frame))
    out = {}
    for oid in starting:
        rel = cga.geometric_product(reverse_hand, cga.matrix4_to_motor(object_poses[oid]))
        out[oid] = _Held(rel, cga.motor_to_matrix4(rel), object_poses[oid].copy())
    return out


@dataclass(frozen=True)
class TrackerMemory:
    """Everything a tracker remembers between frames (small and picklable; replaced
    as a whole at the end of each frame, never modified)."""

    state: str = HandState.FREE
    history: tuple[np.ndarray, ...] = ()  # φ of the last 2n + 1 tracked frames
    held: Mapping[str, _Held] = field(default_factory=dict)
    released_poses: Mapping[str, np.ndarray] = field(default_factory=dict)
    last_tracked_ms: float | None = None
    loss_reported: bool = False


@dataclass
class StateUpdate:
    """What one frame changed."""

    state: str
    stable: bool
    pip_deg: float | None  # None on a frame without a hand
    phi_deg: list[float]
    held: dict[str, np.ndarray] = field(default_factory=dict)  # object id -> pose (4, 4)
    events: list[dict] = field(default_factory=list)
    tracked: bool = True
    since_tracked_ms: float | None = None  # since the previous frame with a hand


class StateTracker:
    """The temporal state of one hand: the thresholds and a :class:`TrackerMemory`
    (a fresh one, or one to continue from), replaced by each call."""

    def __init__(self, thresholds: Thresholds, memory: TrackerMemory | None = None) -> None:
        self.thresholds = thresholds
        self._memory = TrackerMemory() if memory is None else memory

    @property
    def memory(self) -> TrackerMemory:
        """The tracker's whole memory (immutable)."""
        return self._memory

    @property
    def state(self) -> str:
        return self._memory.state

    @property
    def held(self) -> Mapping[str, _Held]:
        """Held objects by id."""
        return self._memory.held

    @property
    def released_poses(self) -> Mapping[str, np.ndarray]:
        """Where each object was let go, ``(4, 4)``, by id."""
        return self._memory.released_poses

    @property
    def last_tracked_ms(self) -> float | None:
        """The timestamp of the last frame with a hand."""
        return self._memory.last_tracked_ms

    def _stable(self, history: tuple[np.ndarray, ...]) -> bool:
        n = self.thresholds.stability_frames
        if len(history) < 2 * n + 1:
            return False
        now, mid, old = history[-1], history[-1 - n], history[-1 - 2 * n]
        change, before = np.abs(now - mid), np.abs(mid - old)
        steady = (change <= self.thresholds.stable_angle_deg) | (
            change < self.thresholds.delta_var * before
        )
        return bool(steady.all())

    def _hold(self, before, held, released, closed, valid, touching, timestamp_ms) -> list[dict]:
        """Each object ``before`` held after a manipulating frame, in ``held``; those let
        go move to ``released``. Returns their release events."""
        events = []
        for oid, h in before.items():
            ok = closed and valid.get(oid, False)
            touches = touching.get(oid, False)
            held[oid], release = h.after(ok, not (closed and touches), timestamp_ms,
                                         self.thresholds)  # fmt: skip
            if release:
                reason = "fingers opened" if not closed else "rules failed" if touches else "let go"
                events.append(
                    {"event": "release", "object_id": oid, "timestamp_ms": timestamp_ms,
                     "reason": reason}
                )  # fmt: skip
                released[oid] = held.pop(oid).pose
        return events

    def _since_tracked(self, m: TrackerMemory, timestamp_ms: float) -> float | None:
        return None if m.last_tracked_ms is None else timestamp_ms - m.last_tracked_ms

    def _begin(self, timestamp_ms: float) -> tuple[TrackerMemory, list[dict]]:
        """The memory at the start of a frame: ``released`` turns ``free``, and a hand
        unseen for longer than ``tracking_loss_ms`` is lost (everything it held is let go
        where it was)."""
        m = self._memory
        if m.state == HandState.RELEASED:
            m = replace(m, state=HandState.FREE)
        gap = self._since_tracked(m, timestamp_ms)
        if gap is None or m.loss_reported or gap <= self.thresholds.tracking_loss_ms:
            return m, []
        released = sorted(m.held)
        events: list[dict] = [
            {"event": "tracking_lost", "timestamp_ms": timestamp_ms,
             "last_tracked_ms": m.last_tracked_ms, "gap_ms": gap, "released": released}
        ]  # fmt: skip
        events += [
            {"event": "release", "object_id": oid, "timestamp_ms": timestamp_ms,
             "reason": "tracking lost"}
            for oid in released
        ]  # fmt: skip
        dropped = {**m.released_poses, **{oid: h.pose for oid, h in m.held.items()}}
        state = HandState.RELEASED if released else HandState.FREE
        m = replace(m, state=state, history=(), held={}, released_poses=dropped)
        return replace(m, loss_reported=True), events

    def carried(self, timestamp_ms: float, hand_frame: np.ndarray) -> dict[str, np.ndarray]:
        """Where the hand frame ``hand_frame`` (4, 4) of a frame at ``timestamp_ms``
        carries each object it holds, ``M_hand D`` (object id to (4, 4) float64): the
        poses :meth:`update` returns for them, known before the frame's contacts. Empty
        once the hand has been lost (its objects stay where they were)."""
        m, _ = self._begin(timestamp_ms)
        return {oid: hand_frame @ h.relative_matrix for oid, h in m.held.items()}

    def untracked(self, timestamp_ms: float) -> StateUpdate:
        """Advance the clock by a frame without a hand (see the module notes)."""
        m, events = self._begin(timestamp_ms)
        since = self._since_tracked(m, timestamp_ms)
        self._memory = m
        return StateUpdate(
            state=m.state,
            stable=False,
            pip_deg=None,
            phi_deg=[],
            held={oid: h.pose for oid, h in m.held.items()},
            events=events,
            tracked=False,
            since_tracked_ms=since,
        )

    def update(
        self,
        timestamp_ms: float,
        poses: np.ndarray,
        valid: dict[str, bool],
        object_poses: dict[str, np.ndarray],
        hand_frame: np.ndarray,
        touching: dict[str, bool] | None = None,
    ) -> StateUpdate:
        """Advance one frame with a hand.

        Parameters
        ----------
        timestamp_ms : float
        poses : (25, 4, 4) float64
            This frame's joint poses.
        valid : dict of object id to bool
            Whether all four rules hold for each object this frame.
        object_poses : dict of object id to (4, 4) float64
            Where each object is before this frame's update (held ones included).
        hand_frame : (4, 4) float64
            The rigid frame held objects follow (the palm frame).
        touching : dict of object id to bool, optional
            Whether the hand holds on to each object this frame (the session: two
            digits touch it); default ``valid`` (a failing frame then counts as letting
            go).
        """
        th = self.thresholds
        m, events = self._begin(timestamp_ms)
        phi, pip = hand_angles(poses)
        history = (*m.history, phi)[-(2 * th.stability_frames + 1) :]
        stable = self._stable(history)
        closed = pip >= th.quarter_range * PIP_RANGE_DEG
        state, held, released = m.state, dict(m.held), dict(m.released_poses)
        if state == HandState.FREE:
            starting = [oid for oid, ok in valid.items() if ok] if closed and stable else []
            if starting:
                state = HandState.MANIPULATING
                held.update(_grasped(starting, hand_frame, object_poses))
            events += [{"event": "grasp_start", "object_id": oid, "timestamp_ms": timestamp_ms}
                       for oid in starting]  # fmt: skip
        elif state == HandState.MANIPULATING:
            touching = valid if touching is None else touching
            events += self._hold(m.held, held, released, closed, valid, touching, timestamp_ms)
            if not held:
                state = HandState.RELEASED
        # M_hand D as matrices: the matrix of a motor product is the product of the matrices
        held = {oid: replace(h, pose=hand_frame @ h.relative_matrix) for oid, h in held.items()}
        since_tracked = self._since_tracked(m, timestamp_ms)
        self._memory = TrackerMemory(state, history, held, released, float(timestamp_ms), False)
        return StateUpdate(
            state=state,
            stable=stable,
            pip_deg=float(pip),
            phi_deg=[float(x) for x in phi],
            held={oid: h.pose for oid, h in held.items()},
            events=events,
            tracked=True,
            since_tracked_ms=since_tracked,
        )
