"""``POST /v1/validate``: one frame, stateless, settings inline."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from api_support import assert_problem
from frames_support import GRASP_ANGLES, SPHERE, angles_frame

from api.schemas.frames import EXAMPLE_FRAME, ValidateRequest
from service.hand import JOINT_NAMES, default_hand
from service.hand.kinematics import angles_to_poses
from service.results import pose_dict

RESULT_KEYS = {
    "frame", "timestamp_ms", "hand_state", "gesture", "contacts", "near", "grasp_pairs",
    "rules", "valid", "reasons", "objects", "events", "fit", "stability", "timing_ms",
}  # fmt: skip


def grasp(**extra) -> dict:
    return {**copy.deepcopy(EXAMPLE_FRAME), "objects": copy.deepcopy(SPHERE), **extra}


def test_the_example_grasp_around_the_demo_sphere_is_valid(client):
    r = client.post("/v1/validate", json=grasp())
    assert r.status_code == 200, r.text
    body = r.json()
    assert RESULT_KEYS <= set(body)
    assert body["valid"] is True and body["reasons"] == []
    assert body["hand_state"] == "manipulating"
    assert body["gesture"]["label"] == "grasp"
    assert set(body["rules"]) == {
        "gesture_recognized", "enough_contacts", "thumb_distal_contact", "friction_cone",
    }  # fmt: skip
    assert {c["finger"] for c in body["contacts"]} >= {"thumb", "index"}
    contact = body["contacts"][0]
    assert contact["object_id"] == "demo-sphere" and len(contact["point"]) == 3
    assert body["objects"][0]["object_id"] == "demo-sphere"
    assert body["objects"][0]["held"] is True
    assert body["timing_ms"]["total"] > 0
    assert body["timestamp_ms"] == 0.0


@pytest.mark.parametrize("example", ValidateRequest.model_config["json_schema_extra"]["examples"])
def test_openapi_examples_are_accepted(client, example):
    assert client.post("/v1/validate", json=example).status_code == 200


def test_no_objects_is_a_free_hand(client):
    r = client.post("/v1/validate", json=angles_frame(0.0))
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["valid"] is False and body["contacts"] == [] and body["objects"] == []
    assert body["hand_state"] == "free" and body["reasons"]


def test_left_hand_defaults_to_the_left_builtin(client):
    r = client.post("/v1/validate", json=angles_frame(0.5, side="left"))
    assert r.status_code == 200, r.text
    r = client.post(
        "/v1/validate", json={**angles_frame(0.5, side="left"), "model": "builtin-right"}
    )
    assert_problem(r, 422, contains="left")


def test_unknown_model_and_object_are_404_naming_the_id(client):
    r = client.post("/v1/validate", json=grasp(model="no-such-hand"))
    assert_problem(r, 404, contains="no-such-hand")
    r = client.post("/v1/validate", json=grasp(objects=[{"object_id": "no-such-object"}]))
    assert_problem(r, 404, contains="'no-such-object'")


@pytest.mark.parametrize("method", ["cor", "cga", "dqs", "lbs", "rigid"])
def test_every_skinning_method(client, method):
    r = client.post("/v1/validate", json=grasp(skinning=method))
    assert r.status_code == 200, r.text
    assert r.json()["gesture"]["label"] == "grasp"


def test_thresholds_change_the_verdict(client):
    strict = client.post("/v1/validate", json=grasp(thresholds={"min_contacts": 16})).json()
    assert strict["valid"] is False and strict["rules"]["enough_contacts"] is False


@pytest.mark.parametrize(
    "change, where",
    [
        ({"skinning": "nurbs"}, "skinning"),
        ({"thresholds": {"min_contacts": 0}}, "min_contacts"),
        ({"thresholds": {"min_contacts": 2.5}}, "min_contacts"),
        ({"thresholds": {"friction": 1}}, "friction"),
        ({"objects": [{"object_id": "demo-sphere", "pose": {"position": [0, 0, 0]}}]}, "pose"),
        ({"objects": [{"object_id": "demo-sphere"}, {"object_id": "demo-sphere"}]}, "twice"),
        ({"colour": "red"}, "colour"),
        ({"timestamp_ms": "soon"}, "timestamp_ms"),
    ],
)
def test_bad_settings_are_422(client, change, where):
    body = assert_problem(client.post("/v1/validate", json=grasp(**change)), 422)
    assert where in body["detail"] + str(body.get("errors"))


def test_a_non_rigid_object_pose_is_422(client):
    objects = [{"object_id": "demo-sphere", "pose": {"matrix": [2.0] * 16}}]
    assert_problem(client.post("/v1/validate", json=grasp(objects=objects)), 422)


@pytest.mark.parametrize(
    "hand, fragment",
    [
        ({"handedness": "right"}, "exactly one"),
        ({"handedness": "right", "angles": {}, "joints": {}}, "exactly one"),
        ({"handedness": "middle", "angles": {}}, "handedness"),
        ({"handedness": "right", "angles": {"toe": {}}}, "angles"),
        ({"handedness": "right", "angles": {"index": {"pip_flexion": 400}}}, "pip_flexion"),
        ({"handedness": "right", "angles": {"index": {"pip_flexion": 170}}}, "anatomical"),
        ({"handedness": "right", "angles": {"index": {"elbow": 10}}}, "elbow"),
        ({"handedness": "right", "joints": {"wrist": {"position": [0, 0, 0]}}}, "no usable hand"),
        ({"handedness": "right", "joints": {"wrist": {"orientation": [0, 0, 0, 1]}}}, "position"),
        ({"handedness": "right", "joints": {}}, "missing"),
        ({"handedness": "right", "angles": {}, "wrist": {"matrix": [1.0] * 15}}, "matrix"),
    ],
)
def test_bad_hands_are_422(client, hand, fragment):
    body = assert_problem(client.post("/v1/validate", json={"hand": hand}), 422)
    assert fragment in body["detail"] + str(body.get("errors"))


def test_nan_and_infinity_are_422(client):
    for literal in ("NaN", "Infinity", "-Infinity", "1e400"):
        text = (
            '{"hand": {"handedness": "right", "angles": {"index": {"pip_flexion": '
            + literal
            + "}}}}"
        )
        r = client.post("/v1/validate", content=text, headers={"content-type": "application/json"})
        assert_problem(r, 422)


def test_malformed_json_is_400_and_an_empty_body_422(client):
    r = client.post("/v1/validate", content=b"{", headers={"content-type": "application/json"})
    assert_problem(r, 400)
    r = client.post("/v1/validate", content=b"", headers={"content-type": "application/json"})
    assert r.status_code in (400, 422)


def test_a_body_over_the_limit_is_413(client_factory):
    small = client_factory(max_body_bytes=2048)
    body = grasp(objects=[{"object_id": "x" * 100}] * 30)
    assert_problem(small.post("/v1/validate", json=body), 413)


def test_tracked_joint_poses(client):
    model = default_hand("right")
    poses = angles_to_poses(model, GRASP_ANGLES)
    joints = {name: pose_dict(p) for name, p in zip(JOINT_NAMES, poses, strict=True)}
    joints["wrist"]["radius"] = 0.02
    r = client.post(
        "/v1/validate",
        json={"hand": {"handedness": "right", "joints": joints}, "objects": SPHERE},
    )
    assert r.status_code == 200, r.text
    body = r.json()
    by_angles = client.post("/v1/validate", json=grasp()).json()
    assert body["gesture"]["label"] == by_angles["gesture"]["label"] == "grasp"
    assert body["valid"] == by_angles["valid"]
    assert body["fit"]["scale"] == pytest.approx(1.0, abs=1e-6)
    assert body["fit"]["refitted"] is False  # the model's own skeleton: the model as it is
    # column-major matrices are accepted as well
    matrices = {
        n: {"matrix": np.asarray(p).T.ravel().tolist()}
        for n, p in zip(JOINT_NAMES, poses, strict=True)
    }
    r = client.post("/v1/validate", json={"hand": {"handedness": "right", "joints": matrices}})
    assert r.status_code == 200, r.text


def test_validate_needs_the_key(client_factory):
    secured = client_factory(api_key="k-1")
    assert_problem(secured.post("/v1/validate", json=grasp()), 401)
    r = secured.post("/v1/validate", json=grasp(), headers={"X-API-Key": "k-1"})
    assert r.status_code == 200


def test_the_gesture_says_what_the_posture_allows_and_why_not(client):
    open_hand = angles_frame(0.0)  # the rest pose: fingers straight, the thumb out
    body = client.post("/v1/validate", json=open_hand).json()
    gesture = body["gesture"]
    assert gesture["label"] == "none" and body["rules"]["gesture_recognized"] is False
    assert set(gesture["posture"]) >= {
        "palm_length_mm", "curl_deg", "aperture", "thumb_opposition", "pinch", "power",
    }  # fmt: skip
    assert gesture["posture"]["pinch"] is False and gesture["posture"]["power"] is False
    assert any("thumb is not opposed" in why for why in gesture["reasons"])
    assert body["reasons"][0].startswith("gesture not recognized: the thumb is not opposed")
    grasped = client.post("/v1/validate", json=grasp()).json()["gesture"]
    assert grasped["posture"]["power"] is True and grasped["reasons"] == []


def test_posture_thresholds_move_the_decision(client):
    body = client.post("/v1/validate", json=grasp(thresholds={"power_curl_deg": 200})).json()
    assert body["gesture"]["label"] == "none" and body["valid"] is False
    assert "power limit 200°" in body["gesture"]["reasons"][-1]
    r = client.post(
        "/v1/validate", json=grasp(thresholds={"grip_curl_min_deg": 200, "grip_curl_max_deg": 90})
    )
    assert_problem(r, 422, contains="grip_curl_min_deg")


def test_a_captured_hand_is_fitted_to_its_skeleton(client, data_dir):
    """A Quest capture (Handy) posted as positions and orientations: the model is fitted
    to it, and the result says how well."""
    import json

    from service.hand.joint_frames import frames_from_positions

    poses = json.loads((data_dir / "handy" / "handy-poses-right.json").read_text())["poses"]
    frames = frames_from_positions(np.array(poses[0]["positions_mm"]) * 1e-3, "right")
    joints = {n: pose_dict(p) for n, p in zip(JOINT_NAMES, frames, strict=True)}
    r = client.post("/v1/validate", json={"hand": {"handedness": "right", "joints": joints}})
    assert r.status_code == 200, r.text
    fit = r.json()["fit"]
    assert fit["refitted"] is True and fit["bones"] == 24
    assert fit["residual_mm"] < 0.01 and fit["fingertip_mm"] < 0.01
    assert set(fit["fingertips_mm"]) == {"thumb", "index", "middle", "ring", "pinky"}


def test_skinning_about_centres_of_rotation_is_selectable(client):
    """``cor`` is accepted and gives the example grasp the verdict of the default."""
    r = client.post("/v1/validate", json=grasp(skinning="cor"))
    assert r.status_code == 200, r.text
    body, default = r.json(), client.post("/v1/validate", json=grasp()).json()
    assert body["valid"] is True and body["gesture"]["label"] == default["gesture"]["label"]
    assert {c["finger"] for c in body["contacts"]} == {c["finger"] for c in default["contacts"]}
    assert_problem(client.post("/v1/validate", json=grasp(skinning="corr")), 422)
