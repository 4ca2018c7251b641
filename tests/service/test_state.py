"""The state machine: eq. 44 stability, the quarter-range start, hysteresis, following."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from service.hand.builtin import default_hand
from service.hand.kinematics import angles_to_poses
from service.state import HandState, StateTracker, hand_angles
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
        u = tracker.update(t, _poses(pip), {"o": i >= 10}, {"o": OBJECT})
        states.append(u.state)
        t += 11.1
    assert HandState.MANIPULATING not in states  # still closing: not steady (eq. 44)
    # hold still: steady within 2n + 1 frames
    events = []
    for _ in range(2 * th.stability_frames + 1):
        u = tracker.update(t, _poses(57.0), {"o": True}, {"o": OBJECT})
        events += u.events
        t += 11.1
    assert u.state == HandState.MANIPULATING
    assert [e["event"] for e in events] == ["grasp_start"]
    start_wrist = _poses(57.0)[0]
    # move the hand: the object follows the wrist rigidly
    wrist = _wrist(40.0, [0.1, 0.05, -0.02])
    u = tracker.update(t, _poses(57.0, wrist), {"o": True}, {"o": OBJECT})
    t += 11.1
    expected = wrist @ np.linalg.inv(start_wrist) @ OBJECT
    assert_allclose(u.held["o"], expected, atol=1e-9)
    # one bad frame (tracking glitch) does not drop it
    u = tracker.update(t, _poses(57.0, wrist), {"o": False}, {"o": expected})
    t += 11.1
    assert u.state == HandState.MANIPULATING
    u = tracker.update(t, _poses(57.0, wrist), {"o": True}, {"o": expected})
    t += 11.1
    # open the hand: released after the hysteresis, then free; the object stays
    frames_open = 0
    while u.state == HandState.MANIPULATING:
        u = tracker.update(t, _poses(5.0, wrist), {"o": False}, {"o": expected})
        frames_open += 1
        t += 11.1
    # the (h+1)-th failing frame, and at least hysteresis_ms after the first one
    assert frames_open == max(th.hysteresis_frames + 1, int(np.ceil(th.hysteresis_ms / 11.1)) + 1)
    assert u.state == HandState.RELEASED and u.events[0]["reason"] == "fingers opened"
    assert_allclose(tracker.released_poses["o"], expected, atol=1e-9)
    u = tracker.update(t, _poses(5.0, wrist), {"o": False}, {"o": expected})
    assert u.state == HandState.FREE


def test_hysteresis_needs_frames_and_time():
    th = Thresholds(hysteresis_frames=1, hysteresis_ms=100.0, stability_frames=1)
    tracker = StateTracker(th)
    for i in range(3):
        u = tracker.update(i * 10.0, _poses(60.0), {"o": True}, {"o": OBJECT})
    assert u.state == HandState.MANIPULATING
    # 2 failing frames 10 ms apart: enough frames, not enough time
    for i in range(3, 8):
        u = tracker.update(i * 10.0, _poses(60.0), {"o": False}, {"o": OBJECT})
        if i < 3 + 10:
            assert u.state in (HandState.MANIPULATING, HandState.RELEASED)
    assert u.state == HandState.MANIPULATING  # 40 ms < 100 ms
    for i in range(8, 20):
        u = tracker.update(i * 10.0, _poses(60.0), {"o": False}, {"o": OBJECT})
        if u.state == HandState.RELEASED:
            break
    assert u.state == HandState.RELEASED and i == 13  # first failing at 30 ms, 100 ms later


def test_a_hand_that_never_moves_is_steady():
    """Eq. 44's denominator is zero for a still hand: the guard makes it steady."""
    th = Thresholds(stability_frames=2)
    tracker = StateTracker(th)
    for i in range(5):
        u = tracker.update(i * 11.0, _poses(60.0), {"o": True}, {"o": OBJECT})
    assert u.stable and u.state == HandState.MANIPULATING


def test_open_hand_never_starts_manipulation():
    tracker = StateTracker(Thresholds(stability_frames=1))
    for i in range(10):
        u = tracker.update(i * 11.0, _poses(10.0), {"o": True}, {"o": OBJECT})
    assert u.state == HandState.FREE and u.pip_deg < 0.25 * 110
