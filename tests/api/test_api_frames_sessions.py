"""``/v1/sessions``: create, frames, summary, delete; the store's TTL, cap and locking."""

from __future__ import annotations

import threading
import time

import pytest
from api_support import assert_problem
from frames_support import SPHERE, angles_frame, grasp_release_frames

from api.engine.sessions import LocalEngines
from api.schemas.sessions import SessionCreate
from api.sessions import SessionStore
from service.errors import NotFound
from service.hand import default_hand
from service.prepared import prepare_hand
from service.thresholds import Thresholds


def new_session(client, **body) -> dict:
    r = client.post("/v1/sessions", json={"objects": SPHERE, **body})
    assert r.status_code == 201, r.text
    return r.json()


def test_create_answers_201_with_the_session(client):
    r = client.post("/v1/sessions", json={"objects": SPHERE, "thresholds": {"min_contacts": 2}})
    assert r.status_code == 201, r.text
    body = r.json()
    assert r.headers["location"] == f"/v1/sessions/{body['session_id']}"
    assert body["model"] == "builtin-right" and body["handedness"] == "right"
    assert body["skinning"] == "cor"
    assert body["thresholds"]["min_contacts"] == 2 and body["thresholds"]["mismatch_limit"] == 18
    assert body["objects"][0]["object_id"] == "demo-sphere"
    assert body["objects"][0]["pose"]["position"] == pytest.approx([-0.04, -0.08, -0.08])
    assert body["created_at"].endswith("Z") and body["expires_at"] > body["created_at"]
    assert body["frames"] == 0 and body["stream"].endswith("/stream")


@pytest.mark.parametrize("example", SessionCreate.model_config["json_schema_extra"]["examples"])
def test_openapi_examples_are_accepted(client, example):
    assert client.post("/v1/sessions", json=example).status_code == 201


def test_create_errors(client):
    assert_problem(client.post("/v1/sessions", json={"model": "nope"}), 404, contains="nope")
    r = client.post("/v1/sessions", json={"objects": [{"object_id": "ghost"}]})
    assert_problem(r, 404, contains="ghost")
    r = client.post("/v1/sessions", json={"model": "builtin-left", "handedness": "right"})
    assert_problem(r, 422)
    assert_problem(client.post("/v1/sessions", json={"skinning": "x"}), 422)
    assert_problem(client.post("/v1/sessions", json={"thresholds": {"nope": 1}}), 422)
    assert_problem(client.post("/v1/sessions", json=[]), 422)


def test_a_grasp_and_its_release_are_in_the_event_log(client):
    sid = new_session(client)["session_id"]
    states = []
    for frame in grasp_release_frames():
        r = client.post(f"/v1/sessions/{sid}/frames", json=frame)
        assert r.status_code == 200, r.text
        states.append(r.json()["hand_state"])
        if r.json()["events"]:
            assert r.json()["stability"] is not None
    assert "manipulating" in states and states[-1] == "free"
    detail = client.get(f"/v1/sessions/{sid}").json()
    summary = detail["summary"]
    assert detail["frames"] == summary["frames"] == len(states)
    assert [e["event"] for e in summary["events"]] == ["grasp_start", "release"]
    assert summary["time_to_grasp_ms"] == pytest.approx(summary["events"][0]["timestamp_ms"])
    assert summary["frames_valid"] > 0
    assert summary["contacts_per_segment"]["thumb-DP"] > 0
    assert summary["held"] == []


def test_frame_errors(client):
    sid = new_session(client)["session_id"]
    ok = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2, 100.0))
    assert ok.status_code == 200
    back = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2, 50.0))
    assert_problem(back, 422, contains="back in time")
    foreign = {**angles_frame(0.2, 200.0), "objects": [{"object_id": "demo-cuboid"}]}
    assert_problem(
        client.post(f"/v1/sessions/{sid}/frames", json=foreign), 422, contains="demo-cuboid"
    )
    left = angles_frame(0.2, 300.0, side="left")
    assert_problem(client.post(f"/v1/sessions/{sid}/frames", json=left), 422, contains="left")
    assert_problem(client.post(f"/v1/sessions/{sid}/frames", json={"hand": 1}), 422)
    # the refused frames left the session as it was
    assert client.get(f"/v1/sessions/{sid}").json()["frames"] == 1


def test_a_frame_moves_the_sessions_objects(client):
    sid = new_session(client)["session_id"]
    far = {"object_id": "demo-sphere", "pose": {"position": [1, 1, 1], "orientation": [0, 0, 0, 1]}}
    body = client.post(f"/v1/sessions/{sid}/frames", json={**angles_frame(1.0), "objects": [far]})
    assert body.json()["objects"][0]["pose"]["position"] == [1, 1, 1]
    assert body.json()["contacts"] == []


@pytest.mark.parametrize("method, path", [
    ("get", ""), ("delete", ""), ("post", "/frames"),
])  # fmt: skip
def test_unknown_session_is_404(client, method, path):
    kwargs = {"json": angles_frame(0.0)} if method == "post" else {}
    r = getattr(client, method)(f"/v1/sessions/nope{path}", **kwargs)
    assert_problem(r, 404, contains="session 'nope' is unknown or expired")


def test_delete(client):
    sid = new_session(client)["session_id"]
    r = client.delete(f"/v1/sessions/{sid}")
    assert r.status_code == 204 and r.content == b""
    assert_problem(client.get(f"/v1/sessions/{sid}"), 404)
    assert_problem(client.delete(f"/v1/sessions/{sid}"), 404)


def test_sessions_expire_after_the_ttl_and_frames_extend_it(client_factory):
    client = client_factory(session_ttl_s=0.6)
    idle = new_session(client)["session_id"]
    busy = new_session(client)["session_id"]
    for i in range(4):
        time.sleep(0.25)
        r = client.post(f"/v1/sessions/{busy}/frames", json=angles_frame(0.0, 10.0 * i))
        assert r.status_code == 200, r.text
    assert_problem(client.get(f"/v1/sessions/{idle}"), 404, contains="unknown or expired")
    assert client.get(f"/v1/sessions/{busy}").status_code == 200


def test_the_cap_is_a_503_with_retry_after(client_factory):
    client = client_factory(max_sessions=2)
    first = new_session(client)["session_id"]
    new_session(client)
    r = client.post("/v1/sessions", json={})
    body = assert_problem(r, 503, contains="CGAHAND_MAX_SESSIONS")
    assert body["type"] == "urn:cgahand:problem:too-many-sessions"
    assert int(r.headers["retry-after"]) >= 1
    assert client.delete(f"/v1/sessions/{first}").status_code == 204
    new_session(client)


def test_the_sessions_gauge(client):
    assert "cgahand_sessions 0" in client.get("/metrics").text
    ids = [new_session(client)["session_id"] for _ in range(3)]
    assert "cgahand_sessions 3" in client.get("/metrics").text
    client.delete(f"/v1/sessions/{ids[0]}")
    assert "cgahand_sessions 2" in client.get("/metrics").text


def test_concurrent_frames_of_one_session_are_serialised(client):
    sid = new_session(client)["session_id"]
    codes: list[int] = []
    lock = threading.Lock()

    def send(i: int) -> None:
        r = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.5))
        with lock:
            codes.append(r.status_code)

    threads = [threading.Thread(target=send, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert codes == [200] * 8
    summary = client.get(f"/v1/sessions/{sid}").json()["summary"]
    assert summary["frames"] == 8


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_store_ttl_slides_and_the_cap_counts_live_sessions():
    clock = FakeClock()
    store = SessionStore(ttl_s=10.0, max_sessions=2, clock=clock)
    common = {"model_id": "m", "handedness": "right", "skinning": "cga", "thresholds": {}}
    hand = prepare_hand(default_hand("right"))

    def engine():  # a real engine session in this process
        return LocalEngines().session(hand, [], "cga", Thresholds())

    a = store.create(engine(), objects=[], **common)
    b = store.create(engine(), objects=[], **common)
    clock.now += 6
    store.get(a.id, touch=True)
    clock.now += 6  # b is 12 s idle, a 6 s
    assert a.id in store and b.id not in store and len(store) == 1
    with pytest.raises(NotFound, match="unknown or expired"):
        store.get(b.id)
    store.create(engine(), objects=[], **common)
    assert len(store) == 2
    clock.now += 100
    assert len(store) == 0


def test_frame_examples_are_accepted(client):
    from api.schemas.frames import FrameIn

    sid = new_session(client)["session_id"]
    for example in FrameIn.model_config["json_schema_extra"]["examples"]:
        r = client.post(f"/v1/sessions/{sid}/frames", json=example)
        assert r.status_code == 200, r.text


# -- the temporal thresholds, frames without a hand, tracking loss --------------------

TEMPORAL = {
    "filter_enabled": False,
    "filter_min_cutoff_hz": 2.5,
    "filter_beta": 10.0,
    "filter_beta_rotation": 3.0,
    "filter_d_cutoff_hz": 1.5,
    "tracking_loss_ms": 250.0,
    "grip_hysteresis_ms": 500.0,
}


def test_the_temporal_thresholds_are_accepted_and_echoed(client):
    body = new_session(client, thresholds=TEMPORAL)
    assert {k: body["thresholds"][k] for k in TEMPORAL} == TEMPORAL
    assert body["thresholds"]["filter_enabled"] is False  # a boolean, not 0
    defaults = new_session(client)["thresholds"]
    assert defaults["filter_enabled"] is True and defaults["tracking_loss_ms"] == 400.0
    detail = client.get(f"/v1/sessions/{body['session_id']}").json()
    assert detail["thresholds"]["filter_enabled"] is False


@pytest.mark.parametrize(
    "bad",
    [
        {"filter_enabled": "no"},
        {"filter_enabled": 0},
        {"filter_min_cutoff_hz": 0},
        {"filter_d_cutoff_hz": -1},
        {"filter_beta": 1e5},
        {"filter_beta_rotation": -0.1},
        {"tracking_loss_ms": 0},
        {"grip_hysteresis_ms": 1e9},
    ],
)
def test_bad_temporal_thresholds_are_422(client, bad):
    r = client.post("/v1/sessions", json={"objects": SPHERE, "thresholds": bad})
    body = assert_problem(r, 422)
    assert next(iter(bad)) in str(body["errors"])
    r = client.post("/v1/validate", json={**angles_frame(1.0), "thresholds": bad})
    assert_problem(r, 422)


def test_frames_without_a_hand_and_the_tracking_loss(client):
    sid = new_session(client, thresholds={"tracking_loss_ms": 300.0})["session_id"]
    t, states = 0.0, []
    for _ in range(16):  # the grasp held still: manipulating once steady
        states.append(client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(1.0, t)).json())
        t += 1000 / 90
    assert states[-1]["hand_state"] == "manipulating"
    held = states[-1]["objects"][0]["pose"]
    # a brief loss, hand null or absent: still held where it was
    for frame in ({"timestamp_ms": t, "hand": None}, {"timestamp_ms": t + 100.0}):
        r = client.post(f"/v1/sessions/{sid}/frames", json=frame)
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["hand_state"] == "manipulating" and body["objects"][0]["pose"] == held
        assert body["tracking"]["tracked"] is False and body["events"] == []
        assert body["gesture"]["label"] == "none" and body["valid"] is False
    # the hand back after 600 ms: lost, released at this frame, the event first
    r = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(1.0, t + 600.0)).json()
    assert [e["event"] for e in r["events"]] == ["tracking_lost", "release"]
    assert r["events"][0]["released"] == ["demo-sphere"]
    assert r["events"][1]["reason"] == "tracking lost" and r["hand_state"] == "released"
    summary = client.get(f"/v1/sessions/{sid}").json()["summary"]
    assert summary["frames_untracked"] == 2
    assert [e["event"] for e in summary["events"]] == ["grasp_start", "tracking_lost", "release"]


def test_validate_still_needs_a_hand(client):
    assert_problem(client.post("/v1/validate", json={"hand": None}), 422)
    assert_problem(client.post("/v1/validate", json={"timestamp_ms": 1.0}), 422)


def test_a_replay_may_start_without_a_hand(client):
    frames = [{"timestamp_ms": 0.0, "hand": None}, *grasp_release_frames()[1:]]
    for f in frames[1:]:
        f["timestamp_ms"] += 20.0
    r = client.post("/v1/replay", json={"objects": SPHERE, "frames": frames})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["handedness"] == "right" and body["frames"][0]["tracking"]["tracked"] is False
    assert [e["event"] for e in body["summary"]["events"]] == ["grasp_start", "release"]
