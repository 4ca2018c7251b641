"""The state machine: eq. 44 stability, the quarter-range start, hysteresis, following,
tracking loss."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from service.filtering import palm_pose
from service.hand.builtin import default_hand
from service.hand.kinematics import angles_to_poses
from service.state import HandState, StateTracker, hand_angles, holding_on
from service.thresholds import Thresholds

HAND = default_hand("right")
FINGERS = ("index", "middle", "ring", "pinky")


def _poses(pip: float, wrist: np.ndarray | None = None) -> np.ndarray:
    angles = {f: {"mcp_flexion": pip / 2, "pip_flexion": pip} for f in FINGERS}
    angles["thumb"] = {"cmc_abduction": 30, "mcp_flexion": pip / 4}
    return angles_to_poses(HAND, angles, wrist)


def _wrist(angle_deg: float, shift) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("y", angle_deg, degrees=True).as_matrix() @ HAND.bind[0, :3, :3]
    m[:3, 3] = HAND.bind[0, :3, 3] + np.asarray(shift)
    return m


OBJECT = np.eye(4)
OBJECT[:3, 3] = [0.0, -0.04, -0.1]


def _update(tracker, t, poses, ok, obj=OBJECT, touching=None):
    """One frame with a hand: rules ``ok`` for the object "o", the palm frame followed."""
    return tracker.update(t, poses, {"o": ok}, {"o": obj}, palm_pose(poses, "right"), touching)


def _held(tracker, t0=0.0, dt=10.0, th=None) -> float:
    """Run the tracker into manipulating "o" with a closed, valid hand; the next time."""
    th = th or tracker.thresholds
    for i in range(2 * th.stability_frames + 1):
        u = _update(tracker, t0 + i * dt, _poses(60.0), True)
    assert u.state == HandState.MANIPULATING
    return t0 + (2 * th.stability_frames + 1) * dt


def test_hand_angles_measure_the_pip_flexion():
    for pip in (0.0, 30.0, 80.0):
        _, measured = hand_angles(_poses(pip))
        assert measured == pytest.approx(pip + 8.0, abs=1.5)  # the built-in rest is ~8° flexed


def test_grasp_starts_only_when_closed_steady_and_valid_then_follows_and_releases():
    th = Thresholds()
    tracker = StateTracker(th)
    t, states = 0.0, []
    # close from open to 60° PIP over 20 frames, valid contact from frame 10
    for i in range(20):
        pip = 3.0 * i
        u = _update(tracker, t, _poses(pip), i >= 10, OBJECT)
        states.append(u.state)
        t += 11.1
    assert HandState.MANIPULATING not in states  # still closing: not steady (eq. 44)
    # hold still: steady within 2n + 1 frames
    events = []
    for _ in range(2 * th.stability_frames + 1):
        u = _update(tracker, t, _poses(57.0), True, OBJECT)
        events += u.events
        t += 11.1
    assert u.state == HandState.MANIPULATING
    assert [e["event"] for e in events] == ["grasp_start"]
    start_wrist = _poses(57.0)[0]
    # move the hand: the object follows the hand (its palm frame) rigidly
    wrist = _wrist(40.0, [0.1, 0.05, -0.02])
    u = _update(tracker, t, _poses(57.0, wrist), True, OBJECT)
    t += 11.1
    expected = wrist @ np.linalg.inv(start_wrist) @ OBJECT
    assert_allclose(u.held["o"], expected, atol=1e-9)
    # one bad frame (tracking glitch) does not drop it
    u = _update(tracker, t, _poses(57.0, wrist), False, expected)
    t += 11.1
    assert u.state == HandState.MANIPULATING
    u = _update(tracker, t, _poses(57.0, wrist), True, expected)
    t += 11.1
    # open the hand: released after the hysteresis, then free; the object stays
    frames_open = 0
    while u.state == HandState.MANIPULATING:
        u = _update(tracker, t, _poses(5.0, wrist), False, expected)
        frames_open += 1
        t += 11.1
    # the (h+1)-th failing frame, and at least hysteresis_ms after the first one
    assert frames_open == max(th.hysteresis_frames + 1, int(np.ceil(th.hysteresis_ms / 11.1)) + 1)
    assert u.state == HandState.RELEASED and u.events[0]["reason"] == "fingers opened"
    assert_allclose(tracker.released_poses["o"], expected, atol=1e-9)
    u = _update(tracker, t, _poses(5.0, wrist), False, expected)
    assert u.state == HandState.FREE


def test_hysteresis_needs_frames_and_time():
    th = Thresholds(hysteresis_frames=1, hysteresis_ms=100.0, stability_frames=1)
    tracker = StateTracker(th)
    for i in range(3):
        u = _update(tracker, i * 10.0, _poses(60.0), True, OBJECT)
    assert u.state == HandState.MANIPULATING
    # failing frames 10 ms apart: past the frame count at the second, not the time
    for i in range(3, 8):
        u = _update(tracker, i * 10.0, _poses(60.0), False, OBJECT)
        assert u.state == HandState.MANIPULATING and not u.events, i  # < 100 ms so far
        held = tracker.held["o"]
        assert held.failing_frames == i - 2 and held.failing_since_ms == 30.0
    assert held.failing_frames > th.hysteresis_frames  # enough frames, not enough time
    for i in range(8, 20):
        u = _update(tracker, i * 10.0, _poses(60.0), False, OBJECT)
        if u.state == HandState.RELEASED:
            break
    assert u.state == HandState.RELEASED and i == 13  # first failing at 30 ms, 100 ms later


def test_a_hand_that_never_moves_is_steady():
    """Eq. 44's denominator is zero for a still hand: the guard makes it steady."""
    th = Thresholds(stability_frames=2)
    tracker = StateTracker(th)
    for i in range(5):
        u = _update(tracker, i * 11.0, _poses(60.0), True, OBJECT)
    assert u.stable and u.state == HandState.MANIPULATING


def test_open_hand_never_starts_manipulation():
    tracker = StateTracker(Thresholds(stability_frames=1))
    for i in range(10):
        u = _update(tracker, i * 11.0, _poses(10.0), True, OBJECT)
    assert u.state == HandState.FREE and u.pip_deg < 0.25 * 110


def test_the_held_object_follows_the_palm_frame_not_the_wrist_joint():
    """Turn only the wrist joint's orientation (as its tracking noise does): the palm
    frame, made from the palm's joint positions, does not move, nor does the object."""
    tracker = StateTracker(Thresholds(stability_frames=1))
    t = _held(tracker)
    poses = _poses(60.0)
    turned = poses.copy()
    turned[0, :3, :3] = _wrist(5.0, [0, 0, 0])[:3, :3]
    u = _update(tracker, t, turned, True)
    assert_allclose(u.held["o"], OBJECT, atol=1e-12)
    assert_allclose(palm_pose(turned, "right"), palm_pose(poses, "right"), atol=1e-15)


def test_a_marginal_grip_survives_the_grip_hysteresis():
    """Rules failing while the hand is closed and holds on: released only after
    ``grip_hysteresis_ms``; opening the hand instead releases after ``hysteresis_ms``."""
    th = Thresholds(stability_frames=1, hysteresis_frames=2, hysteresis_ms=30.0,
                    grip_hysteresis_ms=200.0)  # fmt: skip
    tracker = StateTracker(th)
    t = _held(tracker, th=th)
    first = t
    while True:
        u = _update(tracker, t, _poses(60.0), False, touching={"o": True})
        if u.state != HandState.MANIPULATING:
            break
        t += 10.0
    assert u.state == HandState.RELEASED and t - first == 200.0
    assert u.events == [
        {"event": "release", "object_id": "o", "timestamp_ms": t, "reason": "rules failed"}
    ]
    # a valid frame in between restarts the clock
    tracker = StateTracker(th)
    t = _held(tracker, th=th)
    for i in range(40):
        ok = i % 15 == 14
        u = _update(tracker, t + 10.0 * i, _poses(60.0), ok, touching={"o": True})
        assert u.state == HandState.MANIPULATING
    # the hand no longer holds on (one digit or none touches): the short hysteresis
    t += 400.0
    for k in range(10):
        u = _update(tracker, t + 10.0 * k, _poses(60.0), False, touching={"o": False})
        if u.state != HandState.MANIPULATING:
            break
    assert k == 3 and u.events[0]["reason"] == "let go"  # 3 frames > 2, 30 ms


def test_carried_is_where_the_next_update_puts_what_the_hand_holds():
    """Before a frame's contacts: ``carried`` gives the held objects' poses that the
    frame's update returns (the hand frame times the grasp's relative pose), changes
    nothing, and gives nothing once the hand is lost or for a free hand."""
    th = Thresholds(stability_frames=1, tracking_loss_ms=300.0)
    tracker = StateTracker(th)
    assert tracker.carried(0.0, np.eye(4)) == {}
    t = _held(tracker, th=th)
    memory = tracker.memory
    poses = _poses(60.0, _wrist(20.0, [0.05, -0.02, 0.1]))
    hand_frame = palm_pose(poses, "right")
    carried = tracker.carried(t, hand_frame)
    assert tracker.memory is memory and set(carried) == {"o"}
    assert np.max(np.abs(carried["o"][:3, 3] - OBJECT[:3, 3])) > 0.04  # it moved
    u = _update(tracker, t, poses, True)
    assert u.state == HandState.MANIPULATING
    assert_allclose(carried["o"], u.held["o"], atol=1e-12)
    assert tracker.carried(t + 10.0 + th.tracking_loss_ms, hand_frame) == {}


def test_frames_without_a_hand_keep_the_held_object_until_the_tracking_loss():
    th = Thresholds(stability_frames=1, tracking_loss_ms=300.0)
    tracker = StateTracker(th)
    t = _held(tracker, th=th)
    last_tracked = t - 10.0
    held_pose = tracker.held["o"].pose
    # a brief loss: held, nothing counted, the object where it was
    for k in range(25):
        u = tracker.untracked(t + 10.0 * k)
        assert u.state == HandState.MANIPULATING and not u.events and not u.tracked
        assert_allclose(u.held["o"], held_pose, atol=0)
    assert u.since_tracked_ms == pytest.approx(t + 240.0 - last_tracked)
    assert tracker.held["o"].failing_frames == 0
    # the hand is back: still held
    u = _update(tracker, t + 250.0, _poses(60.0), True)
    assert u.state == HandState.MANIPULATING and u.since_tracked_ms == pytest.approx(260.0)
    # a long loss: the first hand-less frame past 300 ms gives it up, once
    t += 250.0
    states, events = [], []
    for k in range(1, 60):
        u = tracker.untracked(t + 10.0 * k)
        states.append(u.state)
        events += u.events
    assert states[:30] == [HandState.MANIPULATING] * 30  # up to 300 ms unseen
    assert states[30] == HandState.RELEASED and set(states[31:]) == {HandState.FREE}
    lost, release = events
    assert lost == {"event": "tracking_lost", "timestamp_ms": t + 300.0 + 10.0,
                    "last_tracked_ms": t, "gap_ms": 310.0, "released": ["o"]}  # fmt: skip
    assert release["event"] == "release" and release["reason"] == "tracking lost"
    assert_allclose(tracker.released_poses["o"], held_pose, atol=0)


def test_a_gap_between_two_frames_releases_at_the_next_frame_event_first():
    th = Thresholds(stability_frames=2, tracking_loss_ms=400.0)
    tracker = StateTracker(th)
    t = _held(tracker, th=th)
    u = _update(tracker, t + 1000.0, _poses(60.0), True)
    assert [e["event"] for e in u.events] == ["tracking_lost", "release"]
    assert u.events[0]["gap_ms"] == pytest.approx(1010.0)
    assert u.state == HandState.RELEASED and not u.held
    # the eq. 44 history restarts: no grasp before 2n + 1 new frames
    states = [_update(tracker, t + 1000.0 + 10.0 * k, _poses(60.0), True).state
              for k in range(1, 6)]  # fmt: skip
    assert states == [HandState.FREE] * 3 + [HandState.MANIPULATING] * 2
    # a free hand that comes back after a gap: the event, nothing released
    tracker = StateTracker(th)
    _update(tracker, 0.0, _poses(10.0), False)
    u = _update(tracker, 500.0, _poses(10.0), False)
    assert u.events[0]["released"] == [] and len(u.events) == 1 and u.state == HandState.FREE


def test_an_update_that_raises_leaves_the_tracker_as_it_was():
    tracker = StateTracker(Thresholds(stability_frames=1))
    for i in range(3):  # steady and closed, nothing valid yet
        _update(tracker, 10.0 * i, _poses(60.0), False)
    before = tracker.memory
    poses = _poses(60.0)
    with pytest.raises(KeyError):  # a valid object without a pose: the start fails
        tracker.update(30.0, poses, {"x": True}, {}, palm_pose(poses, "right"))
    assert tracker.memory is before
    assert _update(tracker, 30.0, poses, True).state == HandState.MANIPULATING


def test_holding_on_needs_two_digits():
    from types import SimpleNamespace as C

    contacts = [C(object_id="a", finger="thumb"), C(object_id="a", finger="thumb"),
                C(object_id="b", finger="thumb"), C(object_id="b", finger="palm")]  # fmt: skip
    assert holding_on(contacts, ["a", "b", "c"]) == {"a": False, "b": True, "c": False}
