"""Two real ``cgahand serve`` replicas sharing a real Redis and a real PostgreSQL, as
behind a load balancer: a session's frames go to either, a replica killed mid-session
loses nothing, an upload through one is used through the other."""

from __future__ import annotations

import signal
import threading

import httpx
import pytest
from api_support import free_port, serve, stop, wait_ready
from frames_support import SPHERE, grasp_release_frames, without_timing

pytestmark = pytest.mark.slow


@pytest.fixture
def two_replicas(redis_server, database_url, tmp_path):
    procs, bases = [], []
    try:
        for name in "ab":
            port = free_port()
            procs.append(
                serve(
                    tmp_path / name,
                    port,
                    CGAHAND_REDIS_URL=redis_server.url,
                    CGAHAND_DATABASE_URL=database_url,
                    CGAHAND_ENGINE_WORKERS="0",
                    CGAHAND_BULK_WORKERS="0",
                )
            )
            bases.append(f"http://127.0.0.1:{port}")
        for proc, base in zip(procs, bases, strict=True):
            wait_ready(proc, base, timeout=120)
        yield procs, bases
    finally:
        for proc in procs:
            stop(proc)


def _frame(base: str, sid: str, frame: dict) -> dict:
    reply = httpx.post(f"{base}/v1/sessions/{sid}/frames", json=frame, timeout=30)
    assert reply.status_code == 200, reply.text
    return reply.json()


def test_a_session_across_two_replicas_one_of_them_killed(two_replicas, client):
    procs, (a, b) = two_replicas
    frames = grasp_release_frames()
    one = client.post("/v1/sessions", json={"objects": SPHERE}).json()["session_id"]
    expected = [without_timing(client.post(f"/v1/sessions/{one}/frames", json=f).json())
                for f in frames]  # fmt: skip

    # an object uploaded through b, the session created through a
    box = {"name": "box", "primitive": {"type": "box", "extents": [0.06, 0.06, 0.12]}}
    uploaded = httpx.post(f"{b}/v1/objects", json=box, timeout=30).json()
    objects = [*SPHERE, {"object_id": uploaded["id"], "pose": {"position": [0.5, 0, 0],
                                                             "orientation": [0, 0, 0, 1]}}]
    sid = httpx.post(f"{a}/v1/sessions", json={"objects": SPHERE}, timeout=30).json()[
        "session_id"
    ]
    other = httpx.post(f"{a}/v1/sessions", json={"objects": objects}, timeout=30)
    assert other.status_code == 201, other.text
    moved = _frame(b, other.json()["session_id"], frames[0])
    assert [o["object_id"] for o in moved["objects"]] == [SPHERE[0]["object_id"], uploaded["id"]]

    half = len(frames) // 2
    got = [without_timing(_frame((a, b)[i % 2], sid, f)) for i, f in enumerate(frames[:half])]
    last = (a, b)[(half - 1) % 2]
    procs[(half - 1) % 2].send_signal(signal.SIGKILL)  # the replica of the last frame
    procs[(half - 1) % 2].wait(timeout=10)
    survivor = b if last == a else a
    got += [without_timing(_frame(survivor, sid, f)) for f in frames[half:]]
    assert got == expected  # nothing lost, nothing applied twice
    detail = httpx.get(f"{survivor}/v1/sessions/{sid}", timeout=30).json()
    assert detail["frames"] == len(frames)
    assert [e["event"] for e in detail["summary"]["events"]] == [
        e["event"] for r in expected for e in r["events"]
    ]


def test_two_replicas_racing_then_redis_restarted(two_replicas, redis_server):
    _, bases = two_replicas
    sid = httpx.post(f"{bases[0]}/v1/sessions", json={"objects": SPHERE}, timeout=30).json()[
        "session_id"
    ]
    frames = grasp_release_frames()
    accepted: list[tuple[float, int]] = []
    lock = threading.Lock()

    def send(base: str, picks: list[dict]) -> None:
        with httpx.Client(base_url=base, timeout=30) as http:
            for frame in picks:
                reply = http.post(f"/v1/sessions/{sid}/frames", json=frame)
                assert reply.status_code in (200, 422), reply.text  # 422: older than the last
                if reply.status_code == 200:
                    with lock:
                        accepted.append((frame["timestamp_ms"], reply.json()["frame"]))

    threads = [threading.Thread(target=send, args=(b, frames[k::2])) for k, b in enumerate(bases)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(i for _, i in accepted) == list(range(len(accepted)))  # each once
    in_order = [ts for ts, _ in sorted(accepted, key=lambda p: p[1])]
    assert in_order == sorted(in_order)
    count = len(accepted)

    redis_server.stop()
    reply = httpx.post(f"{bases[1]}/v1/sessions/{sid}/frames", json={"hand": None}, timeout=30)
    assert reply.status_code == 503, reply.text
    assert reply.headers["content-type"].startswith("application/problem+json")
    redis_server.start()  # its append-only file brings the session back
    for base in bases:
        result = _frame(base, sid, {"hand": None})
        assert result["frame"] == count
        count += 1
