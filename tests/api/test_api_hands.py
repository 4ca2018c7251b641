"""``/v1/hands``: built-in hands, glTF/GLB upload, get, delete."""

from __future__ import annotations

import gc
import json
import weakref

import pytest
from api_support import assert_problem
from frames_support import SPHERE, angles_frame, grasp_release_frames

from service import pipeline
from service.hand import JOINT_NAMES, default_hand
from service.prepared import PreparedHand


def test_builtin_hands_are_listed(client):
    items = client.get("/v1/hands").json()["items"]
    assert [h["id"] for h in items] == [default_hand("left").id, default_hand("right").id]
    for hand in items:
        assert hand["builtin"] and hand["source"] == "builtin"
        assert hand["joints"] == list(JOINT_NAMES)
        assert hand["triangles"] == default_hand(hand["handedness"]).triangles


def test_get_builtin_hand_has_rest_skeleton(client):
    body = client.get("/v1/hands/builtin-right").json()
    assert body["handedness"] == "right"
    assert set(body["rest_joints"]) == set(JOINT_NAMES)
    wrist = body["rest_joints"]["wrist"]
    assert len(wrist["position"]) == 3 and wrist["radius"] > 0


def test_upload_glb_hand(client, hand_glb):
    r = client.post(
        "/v1/hands",
        files={"file": ("right.glb", hand_glb)},
        data={"handedness": "right", "name": "generic"},
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert r.headers["location"] == f"/v1/hands/{body['id']}"
    assert body["name"] == "generic" and body["handedness"] == "right"
    assert body["source"] == "upload:glb" and not body["builtin"]
    assert body["triangles"] > 1000 and body["vertices"] > 500
    assert body["joints"] == list(JOINT_NAMES)
    listed = [h["id"] for h in client.get("/v1/hands").json()["items"]]
    assert listed[-1] == body["id"]
    detail = client.get(f"/v1/hands/{body['id']}").json()
    assert detail["triangles"] == body["triangles"] and len(detail["rest_joints"]) == 25


def test_upload_without_extension_is_sniffed(client, hand_glb):
    r = client.post("/v1/hands", files={"file": ("blob", hand_glb)}, data={"handedness": "left"})
    assert r.status_code == 201, r.text
    assert r.json()["source"] == "upload:glb" and r.json()["handedness"] == "left"


def test_upload_errors(client, hand_glb):
    r = client.post(
        "/v1/hands", files={"file": ("right.glb", hand_glb)}, data={"handedness": "middle"}
    )
    assert assert_problem(r, 422)["errors"][0]["loc"] == ["body", "handedness"]
    r = client.post("/v1/hands", files={"file": ("right.glb", hand_glb)})
    assert assert_problem(r, 422)["errors"][0]["loc"] == ["body", "handedness"]
    r = client.post("/v1/hands", files={"handedness": (None, "right")})  # multipart, no file
    assert assert_problem(r, 422)["errors"][0]["loc"] == ["body", "file"]
    assert_problem(client.post("/v1/hands", data={"handedness": "right"}), 415)
    r = client.post(
        "/v1/hands", files={"file": ("hand.stl", b"solid x")}, data={"handedness": "right"}
    )
    assert_problem(r, 415, contains="stl")
    r = client.post(
        "/v1/hands", files={"file": ("hand.glb", hand_glb[:200])}, data={"handedness": "right"}
    )
    assert_problem(r, 422)
    gltf = json.dumps({"asset": {"version": "2.0"}, "meshes": []}).encode()
    r = client.post("/v1/hands", files={"file": ("hand.gltf", gltf)}, data={"handedness": "right"})
    assert_problem(r, 422)


def test_unknown_hand_is_404(client):
    assert_problem(client.get("/v1/hands/nobody"), 404, contains="nobody")


@pytest.mark.parametrize("hand_id", ["builtin-left", "builtin-right"])
def test_builtin_hands_cannot_be_deleted(client, hand_id):
    assert_problem(client.delete(f"/v1/hands/{hand_id}"), 409, contains=hand_id)


def test_delete_uploaded_hand(client, hand_glb):
    hand_id = client.post(
        "/v1/hands", files={"file": ("r.glb", hand_glb)}, data={"handedness": "right"}
    ).json()["id"]
    assert client.delete(f"/v1/hands/{hand_id}").status_code == 204
    assert_problem(client.get(f"/v1/hands/{hand_id}"), 404)


def test_the_catalog_holds_a_prepared_hand_and_frees_it_once_deleted(
    client, hand_glb, monkeypatch
):
    """An upload is prepared once, when it is stored: a validation, a session and a
    replay run on the catalog's prepared hand and prepare nothing; once the hand is
    deleted (its session ended) nothing keeps it or its model."""
    hand_id = client.post(
        "/v1/hands", files={"file": ("r.glb", hand_glb)}, data={"handedness": "right"}
    ).json()["id"]
    entry = client.app.state.hands.get(hand_id)
    assert isinstance(entry.hand, PreparedHand) and entry.hand.model is entry.model
    refs = [weakref.ref(entry.hand), weakref.ref(entry.model)]
    del entry
    prepared = []
    real = pipeline.prepare_hand
    monkeypatch.setattr(pipeline, "prepare_hand", lambda m: prepared.append(m) or real(m))
    frames = grasp_release_frames(steps=3, hold=1)
    body = {"model": hand_id, "hand": angles_frame(0.8)["hand"], "objects": SPHERE}
    assert client.post("/v1/validate", json=body).status_code == 200
    sid = client.post("/v1/sessions", json={"model": hand_id, "objects": SPHERE}).json()
    for frame in frames:
        r = client.post(f"/v1/sessions/{sid['session_id']}/frames", json=frame)
        assert r.status_code == 200, r.text
    replay = {"model": hand_id, "objects": SPHERE, "frames": frames}
    assert client.post("/v1/replay", json=replay).status_code == 200
    assert prepared == []
    assert all(ref() is not None for ref in refs)  # the catalog and the session hold it
    assert client.delete(f"/v1/hands/{hand_id}").status_code == 204
    assert client.delete(f"/v1/sessions/{sid['session_id']}").status_code == 204
    gc.collect()
    assert [ref() for ref in refs] == [None, None]
