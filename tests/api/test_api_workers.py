"""Engine worker faults heal: real worker processes killed (SIGKILL) and stopped (SIGSTOP).

A dead worker's sessions leave the store and the cap at once; a stopped one is found
by the engine timeout (``CGAHAND_ENGINE_TIMEOUT_S``, 1 s here): its frames get a 503
with ``Retry-After``, it is killed and started again; a session is created on a live
worker; ``/readyz`` is 503 while no worker can take work.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from api_support import TestClient, assert_problem, eventually, make_settings
from frames_support import SPHERE, angles_frame, new_session
from starlette.websockets import WebSocketDisconnect

from api.main import create_app

pytestmark = pytest.mark.slow

TIMEOUT_S = 1.0


@pytest.fixture(scope="module")
def pooled(tmp_path_factory) -> Iterator[TestClient]:
    data = Path(tmp_path_factory.mktemp("faults"))
    settings = make_settings(
        data, engine_workers=2, engine_timeout_s=TIMEOUT_S, max_sessions=2, session_ttl_s=600
    )
    with TestClient(create_app(settings)) as client:
        yield client


def _engines(client):
    return client.app.state.engines


def _worker_of(client, sid: str):
    return client.app.state.sessions.get(sid).engine.worker


@pytest.fixture
def healthy(pooled) -> Iterator[TestClient]:
    """Both workers ready and no session before and after the test."""
    ready = eventually(lambda: _engines(pooled).ready_count() == 2, 60.0)
    assert ready, "the workers did not come back"
    yield pooled
    for entry in list(pooled.app.state.sessions):
        pooled.delete(f"/v1/sessions/{entry.id}")
    ready = eventually(lambda: _engines(pooled).ready_count() == 2, 60.0)
    assert ready, "the workers did not come back"


@contextlib.contextmanager
def stopped(*pids: int) -> Iterator[None]:
    """SIGSTOP the processes; SIGCONT whichever is still there afterwards."""
    for pid in pids:
        os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)


def _sessions_gauge(client) -> str:
    return next(
        line for line in client.get("/metrics").text.splitlines()
        if line.startswith("cgahand_sessions ")
    )  # fmt: skip


def test_a_killed_workers_sessions_leave_the_store_and_the_cap_at_once(healthy):
    a, b = new_session(healthy), new_session(healthy)
    victim = _worker_of(healthy, a)
    assert _worker_of(healthy, b) is not victim  # one on each worker
    assert_problem(healthy.post("/v1/sessions", json={"objects": SPHERE}), 503)  # the cap is 2
    os.kill(victim.pid, signal.SIGKILL)
    assert eventually(lambda: _sessions_gauge(healthy) == "cgahand_sessions 1", 5.0)
    c = new_session(healthy)  # the freed place, on the live worker (the other restarts)
    assert _worker_of(healthy, c) is _worker_of(healthy, b)
    r = healthy.post(f"/v1/sessions/{a}/frames", json=angles_frame(0.3))
    assert_problem(r, 404, contains="engine worker stopped")
    with healthy.websocket_connect(f"/v1/sessions/{a}/stream") as ws:
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_text()
    assert closed.value.code == 4404 and "engine worker stopped" in closed.value.reason
    assert healthy.post(f"/v1/sessions/{b}/frames", json=angles_frame(0.3)).status_code == 200


def test_a_stopped_worker_answers_503_and_is_restarted(healthy):
    sid, other = new_session(healthy), new_session(healthy)
    worker = _worker_of(healthy, sid)
    with stopped(worker.pid):
        t0 = time.monotonic()
        r = healthy.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2))
        waited = time.monotonic() - t0
        assert_problem(r, 503, contains="CGAHAND_ENGINE_TIMEOUT_S")
        assert int(r.headers["retry-after"]) >= 1
        assert TIMEOUT_S <= waited < TIMEOUT_S + 10.0
        # the other worker still takes work: ready, and its session answers
        assert healthy.get("/readyz").status_code == 200
        assert healthy.post(f"/v1/sessions/{other}/frames", json=angles_frame(0.2)).is_success
    r = healthy.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2))
    assert_problem(r, 404, contains="engine worker stopped")  # the session went with it
    assert eventually(lambda: _engines(healthy).ready_count() == 2, 60.0)
    assert worker not in _engines(healthy).workers  # replaced


def test_a_stream_on_a_stopped_worker_gets_503_then_4404(healthy):
    sid = new_session(healthy)
    worker = _worker_of(healthy, sid)
    with healthy.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.send_text(json.dumps(angles_frame(0.1)))
        assert json.loads(ws.receive_text())["type"] == "result"
        with stopped(worker.pid):
            ws.send_text(json.dumps(angles_frame(0.2)))
            answer = json.loads(ws.receive_text())
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_text()
    assert (answer["type"], answer["status"]) == ("error", 503)
    assert answer["retry_after"] >= 1 and "CGAHAND_ENGINE_TIMEOUT_S" in answer["detail"]
    assert closed.value.code == 4404


def test_a_session_is_created_on_a_live_worker_when_its_worker_stalls(healthy):
    engines = _engines(healthy)
    first = min(engines.workers, key=lambda w: (w.load, w.pending))  # where it would go
    with stopped(first.pid):
        t0 = time.monotonic()
        sid = new_session(healthy)  # times out on `first`, then retried on the other
        assert time.monotonic() - t0 < TIMEOUT_S + 10.0
    assert _worker_of(healthy, sid) is not first
    assert healthy.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2)).is_success


def test_readyz_is_503_while_no_worker_can_take_work(healthy):
    engines = _engines(healthy)
    with stopped(*(w.pid for w in engines.workers)):
        # idle workers are pinged: both are found stalled, killed and restarted (the
        # 503 itself is checked: a replacement may be ready by the next request)
        answers = []
        assert eventually(lambda: answers.append(healthy.get("/readyz")) or
                          answers[-1].status_code == 503, 10.0)  # fmt: skip
        body = assert_problem(answers[-1], 503, contains="no engine worker")
        assert body["instance"] == "/readyz"
        r = healthy.post("/v1/sessions", json={"objects": SPHERE})
        if r.status_code == 503:  # unless a replacement is ready already
            assert_problem(r, 503, contains="engine worker")
            assert int(r.headers["retry-after"]) >= 1
        else:
            assert r.status_code == 201
    assert eventually(lambda: healthy.get("/readyz").status_code == 200, 60.0)  # one is back
    assert eventually(lambda: healthy.get("/readyz").json()["engine_workers"]["ready"] == 2, 60.0)
    assert healthy.get("/readyz").json()["engine_workers"] == {"ready": 2, "total": 2}
