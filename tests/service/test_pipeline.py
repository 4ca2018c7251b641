"""The frame pipeline: the result record, input paths, sessions and replay."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from service.errors import InvalidInput, NotFound
from service.hand.builtin import default_hand
from service.hand.fit import SkeletonFit
from service.hand.joint_frames import frames_from_positions
from service.hand.joints import JOINT_NAMES
from service.hand.kinematics import angles_to_poses, load_preset
from service.objects import from_primitive
from service.pipeline import (
    PlacedObject,
    Session,
    hand_poses,
    pose_dict,
    replay,
    validate_frame,
)
from service.results import fit_dict

HAND = default_hand("right")
HANDY = Path(__file__).resolve().parents[1] / "data" / "handy" / "handy-poses-right.json"
GRASP = load_preset("grasp")["angles"]


def _box(offset=(0.0, -0.05, -0.12)):
    pose = np.eye(4)
    pose[:3, 3] = offset
    return PlacedObject(
        from_primitive({"type": "box", "extents": [0.05, 0.05, 0.1]}, object_id="box"), pose
    )


def _joints(poses: np.ndarray) -> dict:
    return {name: pose_dict(poses[j]) for j, name in enumerate(JOINT_NAMES)}


def test_result_record_has_every_field_of_the_contract():
    r = validate_frame(HAND, {"handedness": "right", "angles": GRASP}, [_box()], timestamp_ms=12.5)
    d = r.as_dict()
    for key in ("frame", "timestamp_ms", "hand_state", "gesture", "contacts", "grasp_pairs",
                "rules", "valid", "reasons", "objects", "timing_ms"):  # fmt: skip
        assert key in d
    assert set(d["gesture"]) >= {"label", "mismatches", "visibility"}
    assert set(d["gesture"]["mismatches"]) == {"grasp", "pinch", "hold"}
    assert set(d["gesture"]["visibility"]) == {"thumb", "index", "middle"}
    assert set(d["rules"]) == {
        "gesture_recognized",
        "enough_contacts",
        "thumb_distal_contact",
        "friction_cone",
    }
    assert set(d["timing_ms"]) >= {"skinning", "collision", "gesture", "rules", "total"}
    assert (
        d["objects"][0]["object_id"] == "box" and len(d["objects"][0]["pose"]["orientation"]) == 4
    )
    for c in d["contacts"]:
        assert set(c) >= {
            "object_id",
            "finger",
            "segment",
            "point",
            "normal",
            "depth",
            "triangle_pairs",
        }
    assert d["valid"] == all(d["rules"].values())
    assert d["hand_state"] == ("manipulating" if d["valid"] else "free")


def test_joint_poses_and_angles_give_the_same_verdict():
    poses = angles_to_poses(HAND, GRASP)
    a = validate_frame(HAND, {"handedness": "right", "angles": GRASP}, [_box()])
    b = validate_frame(HAND, {"handedness": "right", "joints": _joints(poses)}, [_box()])
    assert fit_dict(b.fit)["applied_scale"] == pytest.approx(1.0)
    assert a.valid == b.valid and a.gesture.label == b.gesture.label
    assert [(c.finger, c.segment) for c in a.contacts] == [
        (c.finger, c.segment) for c in b.contacts
    ]
    # the poses differ by rounding (quaternions), which can move a contact point to
    # a neighbouring intersection-segment midpoint: points agree to the size of a
    # hand triangle (about 3 mm)
    for ca, cb in zip(a.contacts, b.contacts, strict=True):
        assert_allclose(ca.point, cb.point, atol=3e-3)
        assert ca.depth == pytest.approx(cb.depth, abs=1e-6)


def test_a_larger_tracked_hand_is_fitted():
    big = HAND.scaled(1.1)
    r = validate_frame(
        HAND, {"handedness": "right", "joints": _joints(angles_to_poses(big, GRASP))}, []
    )
    assert fit_dict(r.fit)["scale"] == pytest.approx(1.1, abs=1e-9)
    assert fit_dict(r.fit)["applied_scale"] == pytest.approx(1.1)
    assert fit_dict(r.fit)["refitted"] is True and fit_dict(r.fit)["residual_mm"] < 1e-6


def _handy_hands(n: int = 12) -> list[dict]:
    """The first ``n`` Handy poses (Quest captures) as tracked right hands."""
    data = json.loads(HANDY.read_text(encoding="utf-8"))["poses"][:n]
    return [
        {
            "handedness": "right",
            "joints": _joints(frames_from_positions(np.array(p["positions_mm"]) * 1e-3, "right")),
        }
        for p in data
    ]


def test_a_session_keeps_its_fit_and_reuses_the_model():
    session = Session(HAND, [_box()])
    results = [session.process({"hand": h}) for h in _handy_hands()]
    fits = [fit_dict(r.fit) for r in results]
    assert fits[0]["refitted"] and session.fit.refits == sum(f["refitted"] for f in fits) <= 3
    assert all(f["residual_mm"] <= 1.0 and f["fingertip_mm"] <= 2.0 for f in fits)
    assert session.fit.model is not HAND and session.fit.model.id == HAND.id
    # angle-form frames in the same session skin the model's own skeleton, untouched
    r = session.process({"hand": {"handedness": "right", "angles": GRASP}})
    assert r.fit is None and session.fit.refits == fits[-1]["refits"]


def test_stateless_frames_are_fitted_alone_unless_a_fit_is_given():
    hands = _handy_hands(4)
    alone = [fit_dict(validate_frame(HAND, h, []).fit) for h in hands]
    assert all(f["refitted"] and f["refits"] == 1 and f["residual_mm"] < 1e-6 for f in alone)
    fit = SkeletonFit(HAND)
    kept = [fit_dict(validate_frame(HAND, h, [], fit=fit).fit) for h in hands]
    assert kept[0]["refitted"] and fit.refits < len(hands)
    with pytest.raises(ValueError, match="skeleton fit"):
        validate_frame(default_hand("left"), {**hands[0], "handedness": "left"}, [], fit=fit)


def test_angle_hands_use_the_model_as_it_is():
    hp = hand_poses(HAND, {"handedness": "right", "angles": GRASP})
    assert hp.model is HAND and hp.fit is None
    # tracked poses of the model's own skeleton keep it too
    hp = hand_poses(HAND, {"handedness": "right", "joints": _joints(angles_to_poses(HAND, GRASP))})
    assert hp.model is HAND and hp.fit.refitted is False and hp.fit.refits == 0


def test_bad_hand_input_is_refused_clearly():
    with pytest.raises(InvalidInput, match="is a right hand"):
        validate_frame(HAND, {"handedness": "left", "angles": {}}, [])
    with pytest.raises(InvalidInput, match="exactly one of `joints`, `landmarks` or `angles`"):
        validate_frame(HAND, {"handedness": "right"}, [])
    with pytest.raises(InvalidInput, match="skinning"):
        validate_frame(HAND, {"handedness": "right", "angles": {}}, [], method="fast")
    joints = _joints(HAND.bind)
    del joints["index-finger-tip"]
    with pytest.raises(InvalidInput, match="index-finger-tip"):
        validate_frame(HAND, {"handedness": "right", "joints": joints}, [])


def test_session_moves_objects_and_refuses_unknown_ones():
    s = Session(HAND, [_box()])
    frame = {"hand": {"handedness": "right", "angles": GRASP}}
    r0 = s.process(frame)
    assert r0.frame == 0 and r0.timestamp_ms == 0.0
    moved = {
        "object_id": "box",
        "pose": {"position": [0.0, -0.3, 0.0], "orientation": [0, 0, 0, 1]},
    }
    r1 = s.process({**frame, "objects": [moved]})
    assert r1.frame == 1 and r1.timestamp_ms == pytest.approx(1000 / 90)
    assert r1.contacts == [] and r1.objects[0]["pose"]["position"] == [0.0, -0.3, 0.0]
    with pytest.raises(NotFound, match="not part of this session"):
        s.process({**frame, "objects": [{"object_id": "nope", "pose": None}]})
    with pytest.raises(InvalidInput, match="back in time"):
        s.process({**frame, "timestamp_ms": 1.0})
    summary = s.summary()
    assert summary["frames"] == 2 and summary["time_to_grasp_ms"] is None
    with pytest.raises(InvalidInput, match="twice"):
        Session(HAND, [_box(), _box()])


def test_replay_returns_results_and_summary():
    frames = [
        {"timestamp_ms": 10.0 * i, "hand": {"handedness": "right", "angles": GRASP}}
        for i in range(4)
    ]
    done = []
    results, summary = replay(HAND, [_box()], frames, progress=done.append)
    assert [r.frame for r in results] == [0, 1, 2, 3] and done == [1, 2, 3, 4]
    assert summary["frames"] == 4
    assert set(summary) >= {"events", "frames_valid", "time_to_grasp_ms", "contacts_per_segment"}
    with pytest.raises(InvalidInput, match="frame 1"):
        replay(HAND, [], [frames[0], {"hand": {"handedness": "right"}}])


# -- sessions over time: filtering, rejected frames, frames without a hand -------------

MOVE = {"object_id": "cuboid", "pose": {"position": [0, -0.3, 0], "orientation": [0, 0, 0, 1]}}


def _grasp(n: int, seed: int = 0, noise_mm: float = 1.0, **thresholds):
    """A session on scenario 8b (the valid power grasp of the cuboid) and ``n`` frames of
    its hand held still, tracked with noise."""
    from service.simulation import hold_sequence, joints_frame, scenario_session

    session, hand = scenario_session("8b", **thresholds)
    frames = hold_sequence(hand, n / 90.0, noise_mm=noise_mm, seed=seed, carry=None)
    return session, [joints_frame(f) for f in frames]


def _comparable(result) -> dict:
    d = result.as_dict()
    del d["timing_ms"]
    return d


def _assert_close(a, b, atol=1e-9):
    """Equal records, floats to ``atol``."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b)
        for k in a:
            _assert_close(a[k], b[k], atol)
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_close(x, y, atol)
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, abs=atol)
    else:
        assert a == b


def test_a_session_with_the_filter_off_evaluates_the_tracked_poses_as_they_are():
    """Filter off: every frame's contacts, gesture and rules are those of the stateless
    validation of the same frame, given the same skeleton fit."""
    s, frames = _grasp(16, filter_enabled=False)
    fit = SkeletonFit(HAND)  # fed the same frames as the session's own fit
    for frame in frames:
        r = s.process(frame).as_dict()
        # the objects where the frame has them: a held one where this frame's hand
        # carries it, the pose the result returns (no release here to leave one behind)
        assert not any(e["event"] == "release" for e in r["events"])
        objects = [PlacedObject(o.model, o.pose.copy()) for o in s.objects.values()]
        alone = validate_frame(HAND, frame["hand"], objects, fit=fit).as_dict()
        for key in ("gesture", "contacts", "near", "grasp_pairs", "rules", "reasons", "fit"):
            _assert_close(r[key], alone[key], atol=1e-12)  # a grasp's D: round-off
        assert r["tracking"] == {
            **alone["tracking"],
            "tracked": True,
            "since_tracked_ms": None if r["frame"] == 0 else pytest.approx(1000 / 90),
            "filtered": False,
        }


def test_the_filter_smooths_what_the_session_evaluates_and_is_the_identity_at_rest():
    on, still = _grasp(8, noise_mm=0.0)
    off, _ = _grasp(8, noise_mm=0.0, filter_enabled=False)
    for frame in still:  # a hand that does not move: filtered or not, the same
        a, b = _comparable(on.process(frame)), _comparable(off.process(frame))
        assert a["tracking"]["filtered"] == (a["frame"] > 0)
        a["tracking"]["filtered"] = b["tracking"]["filtered"] = None
        _assert_close(a, b)  # up to the rounding of composing the palm and the joints
    on, noisy = _grasp(30, seed=5, noise_mm=2.0)
    off, _ = _grasp(30, seed=5, noise_mm=2.0, filter_enabled=False)
    pip_on = [on.process(f).stability["pip_deg"] for f in noisy]
    pip_off = [off.process(f).stability["pip_deg"] for f in noisy]
    assert np.std(np.diff(pip_on[10:])) < 0.3 * np.std(np.diff(pip_off[10:]))


@pytest.mark.parametrize(
    ("bad", "error"),
    [
        ({"objects": [{"object_id": "nope"}]}, NotFound),
        ({"timestamp_ms": -1.0}, InvalidInput),
        ({"timestamp_ms": "soon"}, InvalidInput),
        ({"hand": {"handedness": "left", "angles": {}}}, InvalidInput),
        ({"hand": {"handedness": "right", "joints": {"wrist": {}}}}, InvalidInput),
        ({"objects": "cuboid"}, InvalidInput),
    ],
)
def test_a_refused_frame_leaves_the_session_as_it_was(bad, error):
    """Even when it also moves an object (applied only once the frame is accepted): the
    session goes on exactly as a twin that never saw the frame."""
    s, frames = _grasp(20, seed=6)
    twin, _ = _grasp(20, seed=6)
    for f in frames[:14]:
        s.process(f)
        twin.process(f)
    assert s.tracker.state == "manipulating"
    free, _ = _grasp(1)
    free.process(frames[0])
    for session in (s, free):  # a held object and a free one (which the move would move)
        before = session.tracker.memory, session.filter_state, session.frames
        state = session.state  # the session's whole memory, one value
        poses = {k: o.pose.copy() for k, o in session.objects.items()}
        with pytest.raises(error):
            session.process({**frames[14], "objects": [MOVE], **bad})
        assert session.state is state
        assert (session.tracker.memory, session.filter_state, session.frames) == before
        for k, o in session.objects.items():
            assert_allclose(o.pose, poses[k], atol=0)
    for f in frames[14:]:
        assert _comparable(s.process(f)) == _comparable(twin.process(f))
    assert s.summary()["events"] == twin.summary()["events"]


def test_a_sessions_state_is_replaced_never_changed_and_carries_it_elsewhere():
    """Each accepted frame gives the session a new SessionState and leaves the old one as
    it was; a pickled state lets a fresh session (another process, say) go on exactly
    as the first one does."""
    s, frames = _grasp(30, seed=4)
    for f in frames[:12]:
        s.process(f)
    old = s.state
    kept = pickle.dumps(old)
    poses = {k: v.copy() for k, v in old.object_poses.items()}
    s.process(frames[12])
    assert s.state is not old and s.state.frames == old.frames + 1 == 13
    assert old.frames == 12 and pickle.dumps(old) == kept  # untouched, to the byte
    for k, v in old.object_poses.items():
        assert_allclose(v, poses[k], atol=0)
    assert len(kept) < 20_000  # small: the models are not in it
    twin, _ = _grasp(1)
    twin.resume(pickle.loads(kept))
    assert twin.fit.model is not s.fit.model or twin.fit.refits == 0
    twin.process(frames[12])
    for f in frames[13:]:
        assert _comparable(twin.process(f)) == _comparable(s.process(f))
    assert twin.summary()["events"] == s.summary()["events"] and s.tracker.held


def test_frames_without_a_hand_advance_the_clock_and_move_free_objects():
    s, frames = _grasp(14, seed=7)
    for f in frames:
        r = s.process(f)
    assert r.hand_state == "manipulating"
    held = r.objects[0]["pose"]
    for frame in ({"hand": None}, {}, {"timestamp_ms": r.timestamp_ms + 100.0}):
        lost = s.process(frame).as_dict()
        assert lost["hand_state"] == "manipulating" and lost["objects"][0]["pose"] == held
        assert lost["gesture"] == {
            "label": "none", "mismatches": {}, "visibility": {}, "posture": None,
            "reasons": ["no hand tracked in this frame (tracking lost)"],
        }  # fmt: skip
        assert lost["contacts"] == [] and lost["valid"] is False
        assert lost["reasons"] == ["no hand tracked in this frame (tracking lost)"]
        assert lost["tracking"]["tracked"] is False and lost["stability"] is None
    assert lost["timestamp_ms"] == pytest.approx(frames[-1]["timestamp_ms"] + 100.0)
    assert lost["tracking"]["since_tracked_ms"] == pytest.approx(100.0)
    summary = s.summary()
    assert summary["frames"] == 17 and summary["frames_untracked"] == 3
    # a free session: a hand-less frame may still move an object
    s, _ = _grasp(1)
    r = s.process({"timestamp_ms": 5.0, "objects": [MOVE]})
    assert r.hand_state == "free" and r.objects[0]["pose"]["position"] == [0.0, -0.3, 0.0]
    assert r.as_dict()["tracking"] == {
        "input": None,
        "layout": None,
        "inferred": [],
        "tracked": False,
        "since_tracked_ms": None,
        "filtered": False,
    }


def test_a_held_object_is_touched_where_the_moving_hand_carries_it():
    """While the hand carries what it holds, each frame's contacts are found with the
    object where this frame's hand puts it (the pose the result returns), not where the
    previous frame left it: every contact point lies on the cuboid at its returned pose,
    though the object moves by up to 5 mm a frame."""
    from service.simulation import Carry, hold_sequence, joints_frame, scenario_session

    s, hand = scenario_session("8b")
    carry = Carry(start_s=0.25, back_s=10.0, duration_s=0.5)
    frames = hold_sequence(hand, 0.8, carry=carry)
    (box,) = s.objects.values()
    half = (box.model.bounds[1] - box.model.bounds[0]) / 2
    centre = (box.model.bounds[1] + box.model.bounds[0]) / 2
    checked, travelled = 0, []
    for f in frames:
        r = s.process(joints_frame(f))
        (placed,) = r.objects
        pose = s.objects[placed["object_id"]].pose  # the pose the result returns
        travelled.append(pose[:3, 3])
        if not (f.moving and placed["held"]):
            continue
        assert len(r.contacts) >= 3
        for c in r.contacts:
            local = np.linalg.solve(pose, [*c.point, 1.0])[:3] - centre
            assert_allclose(np.max(np.abs(local) - half), 0.0, atol=1e-9)
        checked += 1
    steps = np.linalg.norm(np.diff(travelled, axis=0), axis=1)
    assert checked >= 40 and steps.max() > 0.004
