"""Sessions in Redis (CGAHAND_REDIS_URL), the catalog in PostgreSQL: two apps on one
real Redis and one real PostgreSQL stand for two replicas behind a load balancer."""

from __future__ import annotations

import pickle
import threading

import pytest
from api_support import assert_problem, free_port, serve_refused
from frames_support import SPHERE, angles_frame, grasp_release_frames, without_timing
from pydantic import ValidationError

from api.settings import Settings
from api.state_codec import StateFormatError, decode_state, encode_state
from service.hand import default_hand
from service.pipeline import Session


@pytest.fixture
def replicas(client_factory, redis_server, database_url, tmp_path):
    return [
        client_factory(
            redis_url=redis_server.url, database_url=database_url, data_dir=tmp_path / n
        )
        for n in "ab"
    ]


def _post(client, sid: str, frame: dict) -> dict:
    reply = client.post(f"/v1/sessions/{sid}/frames", json=frame)
    assert reply.status_code == 200, reply.text
    return reply.json()


def test_frames_alternated_between_replicas_match_one_process(replicas, client):
    frames = grasp_release_frames()
    one = client.post("/v1/sessions", json={"objects": SPHERE}).json()["session_id"]
    expected = [without_timing(_post(client, one, f)) for f in frames]
    shared = replicas[0].post("/v1/sessions", json={"objects": SPHERE}).json()["session_id"]
    got = [without_timing(_post(replicas[i % 2], shared, f)) for i, f in enumerate(frames)]
    assert got == expected  # bit for bit, whichever replica ran each frame
    assert {e["event"] for r in got for e in r["events"]} >= {"grasp_start", "release"}
    # the event log and the summary, through either replica
    summaries = [c.get(f"/v1/sessions/{shared}").json() for c in replicas]
    alone = client.get(f"/v1/sessions/{one}").json()
    for detail in (*summaries, alone):
        detail["summary"].pop("mean_timing_ms")
    assert summaries[0]["summary"] == summaries[1]["summary"] == alone["summary"]
    assert summaries[1]["frames"] == len(frames)
    assert replicas[1].delete(f"/v1/sessions/{shared}").status_code == 204
    assert_problem(replicas[0].post(f"/v1/sessions/{shared}/frames", json=frames[0]), 404)
    assert_problem(replicas[0].get(f"/v1/sessions/{shared}"), 404)


def test_an_uploaded_object_used_in_a_session_through_the_other_replica(replicas):
    a, b = replicas
    obj = a.post("/v1/objects", json={"name": "ball", "primitive": {"type": "sphere",
                                                                    "radius": 0.03}}).json()
    objects = [{"object_id": obj["id"], "pose": SPHERE[0]["pose"]}]
    sid = a.post("/v1/sessions", json={"objects": objects}).json()["session_id"]
    result = _post(b, sid, angles_frame(1.0, 0.0))  # b prepares the object on its miss
    assert result["objects"][0]["object_id"] == obj["id"]
    assert result["contacts"]


def test_the_cap_and_the_gauge_count_every_replica(client_factory, redis_server, tmp_path):
    a, b = (
        client_factory(redis_url=redis_server.url, max_sessions=2, data_dir=tmp_path / n)
        for n in "ab"
    )
    assert a.post("/v1/sessions", json={}).status_code == 201
    assert b.post("/v1/sessions", json={}).status_code == 201
    body = assert_problem(a.post("/v1/sessions", json={}), 503, contains="every replica")
    assert body["type"].endswith("too-many-sessions")
    for c in (a, b):
        assert "\ncgahand_sessions 2\n" in c.get("/metrics").text


def test_redis_restarted_mid_session_goes_on_or_answers_503(replicas, redis_server):
    a, b = replicas
    frames = grasp_release_frames()
    sid = a.post("/v1/sessions", json={"objects": SPHERE}).json()["session_id"]
    for i in range(8):
        _post((a, b)[i % 2], sid, frames[i])
    redis_server.stop()
    for client in (a, b):
        reply = client.post(f"/v1/sessions/{sid}/frames", json=frames[8])
        body = assert_problem(reply, 503, contains="Redis")
        assert body["type"].endswith("session-store-unavailable")
        assert reply.headers["retry-after"] == "1"
        assert_problem(client.get(f"/v1/sessions/{sid}"), 503)
        assert_problem(client.post("/v1/sessions", json={}), 503)
    redis_server.start()  # the same append-only file: nothing was lost
    results = [_post((b, a)[i % 2], sid, f) for i, f in enumerate(frames[8:])]
    assert [r["frame"] for r in results] == list(range(8, len(frames)))
    assert a.get(f"/v1/sessions/{sid}").json()["frames"] == len(frames)


def test_two_replicas_racing_one_session_apply_each_frame_once_in_order(replicas):
    sid = replicas[0].post("/v1/sessions", json={"objects": SPHERE}).json()["session_id"]
    accepted: list[tuple[float, int]] = []
    refused: list[int] = []
    lock = threading.Lock()

    def send(client, timestamps):
        for ts in timestamps:
            reply = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.5, ts))
            with lock:
                if reply.status_code == 200:
                    accepted.append((ts, reply.json()["frame"]))
                else:  # older than a frame the other replica committed first
                    assert reply.status_code == 422, reply.text
                    refused.append(reply.status_code)

    threads = [
        threading.Thread(target=send, args=(c, [float(t) for t in range(k, 60, 2)]))
        for k, c in enumerate(replicas)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(accepted) + len(refused) == 60
    indices = sorted(i for _, i in accepted)
    assert indices == list(range(len(accepted)))  # each accepted frame applied once
    by_index = [ts for ts, _ in sorted(accepted, key=lambda p: p[1])]
    assert by_index == sorted(by_index)  # and in the order of their timestamps
    assert replicas[1].get(f"/v1/sessions/{sid}").json()["frames"] == len(accepted)


def test_redis_settings_are_checked_at_start(tmp_path):
    with pytest.raises(ValidationError, match="ENGINE_WORKERS must be 0"):
        Settings(redis_url="redis://127.0.0.1:1/0", engine_workers=2, data_dir=tmp_path)
    with pytest.raises(ValidationError, match="redis://"):
        Settings(redis_url="http://127.0.0.1:1", data_dir=tmp_path)
    s = Settings(redis_url="redis://127.0.0.1:1/0", data_dir=tmp_path)
    assert s.engine_worker_count == 0


def test_serve_stops_with_one_line_when_redis_is_unreachable(tmp_path):
    url = f"redis://127.0.0.1:{free_port()}/0"
    returncode, lines = serve_refused(tmp_path, CGAHAND_REDIS_URL=url)
    assert returncode == 1
    assert len(lines) == 1 and lines[0].startswith("cgahand: cannot reach Redis at 127.0.0.1:")


def test_a_state_is_compact_versioned_and_names_only_the_engine():
    session = Session(default_hand("right"), [], "cga")
    for frame in grasp_release_frames()[:5]:
        session.process(frame)
    data = encode_state(session.state)
    assert len(data) < 16_000
    again = decode_state(data)
    assert again.frames == 5 and again.events == session.state.events
    with pytest.raises(StateFormatError, match="format"):
        decode_state(bytes([99]) + data[1:])
    planted = bytes([data[0]]) + pickle.dumps(print)
    with pytest.raises(StateFormatError, match=r"builtins\.print"):
        decode_state(planted)
