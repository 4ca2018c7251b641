"""The skinned hand in results (``include=mesh``) and the hand's skin
(``GET /v1/hands/{id}?include_mesh=true``), against the engine's own skinning."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from api_support import assert_problem
from frames_support import SPHERE, angles_frame, grasp_release_frames, jsonl, new_session
from numpy.testing import assert_allclose
from starlette.websockets import WebSocketDisconnect

from service.hand.builtin import default_hand
from service.hand.joints import SEGMENT_LABELS
from service.pipeline import validate_frame
from service.skinning import DEFAULT_METHOD


def vertices_of(mesh: dict) -> np.ndarray:
    """A result's ``mesh`` decoded: ``(V, 3)`` float64."""
    assert mesh["encoding"] == "float32-le-base64"
    data = np.frombuffer(base64.b64decode(mesh["vertices"]), dtype="<f4")
    assert data.size == 3 * mesh["vertex_count"]
    return data.reshape(-1, 3).astype(np.float64)


def engine_skin(frame: dict, method: str = DEFAULT_METHOD) -> np.ndarray:
    """The engine's skinned vertices of a stateless frame (objects do not move skin)."""
    return validate_frame(default_hand("right"), frame["hand"], [], method).skin


def test_validate_gives_the_engines_skin_in_float32(client):
    frame = angles_frame(0.8)
    r = client.post("/v1/validate?include=mesh", json={**frame, "objects": SPHERE})
    assert r.status_code == 200, r.text
    body = r.json()
    expected = engine_skin(frame)
    got = vertices_of(body["mesh"])
    assert got.shape == expected.shape == (default_hand("right").num_vertices, 3)
    assert_allclose(got, expected, atol=1e-7)  # float32 at 10 cm: 4e-9 m
    assert list(body)[-1] == "mesh"  # the last member
    plain = client.post("/v1/validate", json={**frame, "objects": SPHERE}).json()
    assert "mesh" not in plain
    assert plain["contacts"] == body["contacts"] and plain["gesture"] == body["gesture"]


def test_the_mesh_follows_the_skinning_method(client):
    frame = angles_frame(1.0)
    r = client.post("/v1/validate?include=mesh", json={**frame, "skinning": "lbs"})
    lbs = vertices_of(r.json()["mesh"])
    assert_allclose(lbs, engine_skin(frame, "lbs"), atol=1e-7)
    assert np.abs(lbs - engine_skin(frame)).max() > 1e-4


def test_unknown_include_values_are_422(client):
    r = client.post("/v1/validate?include=joints", json=angles_frame(0.5))
    assert_problem(r, 422, contains="mesh")
    sid = new_session(client)
    r = client.post(f"/v1/sessions/{sid}/frames?include=joints", json=angles_frame(0.5))
    assert_problem(r, 422, contains="mesh")
    assert client.get(f"/v1/sessions/{sid}").json()["frames"] == 0  # nothing ran
    # the stream is refused with the reason (policy violation, as for a wrong API key)
    with pytest.raises(WebSocketDisconnect) as closed:
        with client.websocket_connect(f"/v1/sessions/{sid}/stream?include=joints") as ws:
            ws.receive_text()
    assert closed.value.code == 1008 and "mesh" in str(closed.value.reason)


def test_session_frames_with_and_without_the_mesh(client):
    sid = new_session(client)
    frames = grasp_release_frames(steps=4, hold=2)
    with_mesh = client.post(f"/v1/sessions/{sid}/frames?include=mesh", json=frames[0]).json()
    without = client.post(f"/v1/sessions/{sid}/frames", json=frames[1]).json()
    assert "mesh" not in without and with_mesh["frame"] == 0 and without["frame"] == 1
    assert vertices_of(with_mesh["mesh"]).shape[1] == 3
    # a frame without a hand has no skin
    empty = client.post(f"/v1/sessions/{sid}/frames?include=mesh", json={"hand": None}).json()
    assert empty["mesh"] is None


def test_the_stream_adds_the_mesh_when_asked(client):
    sid = new_session(client)
    frame = angles_frame(1.0, 0.0)
    with client.websocket_connect(f"/v1/sessions/{sid}/stream?include=mesh") as ws:
        ws.send_text(json.dumps(frame))
        result = json.loads(ws.receive_text())
    assert result["type"] == "result"
    # the session filters nothing on its first frame: the stateless skin
    assert_allclose(vertices_of(result["mesh"]), engine_skin(frame), atol=1e-6)


def test_replay_results_carry_meshes(client):
    frames = grasp_release_frames(steps=3, hold=1)
    body = jsonl(frames, {"objects": SPHERE})
    r = client.post(
        "/v1/replay?include=mesh", content=body, headers={"content-type": "application/x-ndjson"}
    )
    assert r.status_code == 200, r.text
    results = r.json()["frames"]
    assert len(results) == len(frames)
    skins = [vertices_of(x["mesh"]) for x in results]
    # the first frame is the stateless skin (nothing to filter yet); the hand closes
    assert_allclose(skins[0], engine_skin(frames[0]), atol=1e-6)
    assert np.abs(skins[3] - skins[0]).max() > 0.01
    plain = client.post(
        "/v1/replay", content=body, headers={"content-type": "application/x-ndjson"}
    ).json()
    assert all("mesh" not in x for x in plain["frames"])


@pytest.mark.parametrize("hand_id", ["builtin-right", "builtin-left"])
def test_a_hands_skin_labels_every_vertex_and_triangle(client, hand_id):
    body = client.get(f"/v1/hands/{hand_id}?include_mesh=true").json()
    mesh = body["mesh"]
    model = default_hand(hand_id.removeprefix("builtin-"))
    assert mesh["labels"] == list(SEGMENT_LABELS)
    assert_allclose(np.array(mesh["vertices"]), model.vertices, atol=1e-12)
    assert np.array_equal(np.array(mesh["faces"]), model.faces)
    assert np.array_equal(np.array(mesh["vertex_labels"]), model.vertex_labels)
    assert np.array_equal(np.array(mesh["face_labels"]), model.face_labels)
    assert len(mesh["vertices"]) == body["vertices"]
    assert client.get(f"/v1/hands/{hand_id}").json()["mesh"] is None


def test_an_uploaded_hands_skin(client, hand_glb):
    r = client.post(
        "/v1/hands",
        files={"file": ("hand.glb", hand_glb, "model/gltf-binary")},
        data={"handedness": "right"},
    )
    assert r.status_code == 201, r.text
    hand = client.get(f"/v1/hands/{r.json()['id']}?include_mesh=true").json()
    frame = {**angles_frame(0.5), "model": hand["id"]}
    result = client.post("/v1/validate?include=mesh", json=frame).json()
    assert result["mesh"]["vertex_count"] == len(hand["mesh"]["vertices"]) == hand["vertices"]
    assert max(max(f) for f in hand["mesh"]["faces"]) < hand["vertices"]
