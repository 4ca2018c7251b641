"""The fast path of ``POST /v1/sessions/{id}/frames``: it answers accepted frames and
hands everything else, body included, to the application."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest
from api_support import assert_problem, make_settings
from frames_support import angles_frame, grasp_release_frames, new_session, without_timing
from starlette.routing import Route

from api.engine.sessions import FrameJson
from api.fast_frames import FramePostFastPath
from api.main import create_app, frames_route
from api.watch import Watchers


def test_http_frames_match_the_websocket_route(client):
    """The fast path (HTTP) and the route's own code (WebSocket) give the same results."""
    frames = grasp_release_frames()
    http_sid, ws_sid = new_session(client), new_session(client)
    over_http = []
    for frame in frames:
        r = client.post(f"/v1/sessions/{http_sid}/frames", json=frame)
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "application/json"
        over_http.append(r.json())
    with client.websocket_connect(f"/v1/sessions/{ws_sid}/stream") as ws:
        over_ws = []
        for frame in frames:
            ws.send_text(json.dumps(frame))
            over_ws.append(json.loads(ws.receive_text()))
    assert [r["hand_state"] for r in over_http] == [r["hand_state"] for r in over_ws]
    assert "manipulating" in {r["hand_state"] for r in over_http}
    for a, b in zip(over_http, over_ws, strict=True):
        assert without_timing(a) == without_timing(b)
    detail = client.get(f"/v1/sessions/{http_sid}").json()
    assert detail["frames"] == len(frames)


@pytest.mark.parametrize(
    ("body", "status", "contains"),
    [
        (b"{not json", 400, "JSON"),
        (json.dumps({"hand": {"handedness": "right"}}).encode(), 422, None),
        (b'{"hand": {"handedness": "right", "angles": {}}, "timestamp_ms": 1e400}', 422, None),
    ],
)  # fmt: skip
def test_bad_frames_get_the_applications_problems(client, body, status, contains):
    sid = new_session(client)
    r = client.post(
        f"/v1/sessions/{sid}/frames", content=body, headers={"content-type": "application/json"}
    )
    assert_problem(r, status, contains=contains)
    ok = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.5))
    assert ok.status_code == 200 and ok.json()["frame"] == 0  # the session lost nothing


def test_engine_errors_and_unknown_sessions_get_the_applications_problems(client):
    sid = new_session(client)
    assert client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2, 100.0)).is_success
    r = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.3, 50.0))
    assert_problem(r, 422, contains="back in time")
    assert client.get(f"/v1/sessions/{sid}").json()["frames"] == 1
    assert_problem(client.post("/v1/sessions/nope/frames", json=angles_frame(0.2)), 404)


# -- the middleware on its own, around a recording application ---------------------------


class _Recorder:
    """An ASGI app that records what reached it (the body it was given) and answers 299."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, bytes]] = []

    async def __call__(self, scope, receive, send):
        body = b""
        while True:
            message = await receive()
            body += message.get("body", b"")
            if not message.get("more_body", False):
                break
        self.calls.append((scope["path"], body))
        await send({"type": "http.response.start", "status": 299, "headers": []})
        await send({"type": "http.response.body", "body": b"app"})


class _Entry:
    """A session entry whose engine answers with the frame's handedness."""

    def __init__(self, fail: bool = False) -> None:
        self.fail, self.frames, self.id = fail, 0, "s1"

    async def process_json_async(self, frame, extra=None, mesh=False) -> FrameJson:
        if self.fail:
            raise ValueError("engine failure")
        self.frames += 1
        return FrameJson(json.dumps({"ok": True, "hand": frame["hand"]["handedness"]}).encode())


class _Store:
    def __init__(self, **entries) -> None:
        self.entries = entries

    def get(self, session_id: str, *, touch: bool = False, fresh: bool = True):
        if session_id not in self.entries:
            raise LookupError(session_id)
        return self.entries[session_id]


def _call(app, method, path, body, chunks=1, content_type=b"application/json"):
    size = -(-len(body) // chunks) if body else 1
    parts = [body[i : i + size] for i in range(0, len(body), size)] or [b""]
    messages = [
        {"type": "http.request", "body": p, "more_body": i < len(parts) - 1}
        for i, p in enumerate(parts)
    ]
    sent = []

    async def receive():
        return messages.pop(0) if messages else {"type": "http.disconnect"}

    async def send(message):
        sent.append(message)

    headers = [(b"content-type", content_type)] if content_type else []
    scope = {"type": "http", "method": method, "path": path, "headers": headers}
    asyncio.run(app(scope, receive, send))
    return sent[0]["status"], b"".join(m.get("body", b"") for m in sent[1:])


FRAME = json.dumps(angles_frame(0.5)).encode()
ROUTE = frames_route()


def test_the_route_is_the_applications():
    """The fast path's route is the endpoint the application documents."""
    paths = create_app(make_settings(Path("unused"))).openapi()["paths"]  # nothing is opened
    assert (ROUTE.path, ROUTE.methods) == ("/v1/sessions/{session_id}/frames", {"POST"})
    assert paths[ROUTE.path]["post"]["operationId"].startswith("post_frame")


def test_an_accepted_frame_never_reaches_the_application():
    inner, entry = _Recorder(), _Entry()
    app = FramePostFastPath(inner, lambda: _Store(s1=entry), ROUTE, Watchers())
    status, body = _call(app, "POST", "/v1/sessions/s1/frames", FRAME, chunks=3)
    assert (status, json.loads(body)) == (200, {"ok": True, "hand": "right"})
    assert inner.calls == [] and entry.frames == 1


@pytest.mark.parametrize(
    ("method", "path", "body", "content_type", "store"),
    [
        ("GET", "/v1/sessions/s1/frames", b"", b"application/json", True),
        ("POST", "/v1/sessions/s1", FRAME, b"application/json", True),
        ("POST", "/v1/sessions/s1/frames/x", FRAME, b"application/json", True),
        ("POST", "/v1/sessions/s1/frames", FRAME, b"text/plain", True),
        ("POST", "/v1/sessions/s1/frames", FRAME, None, True),
        ("POST", "/v1/sessions/s1/frames", FRAME, b"application/json", False),
        ("POST", "/v1/sessions/other/frames", FRAME, b"application/json", True),
        ("POST", "/v1/sessions/s1/frames", b"{broken", b"application/json", True),
        ("POST", "/v1/sessions/s1/frames", b'{"hand": 3}', b"application/json", True),
        ("POST", "/v1/sessions/bad/frames", FRAME, b"application/json", True),
    ],
)
def test_everything_else_reaches_the_application_with_its_body(
    method, path, body, content_type, store
):
    inner = _Recorder()
    entries = _Store(s1=_Entry(), bad=_Entry(fail=True))
    app = FramePostFastPath(inner, lambda: entries if store else None, ROUTE, Watchers())
    status, answer = _call(app, method, path, body, chunks=2, content_type=content_type)
    assert (status, answer) == (299, b"app")
    assert inner.calls == [(path, body)]


def test_the_fast_path_takes_what_its_route_matches():
    """Another route (another prefix, method and parameter name): the fast path answers
    its paths and leaves the usual one to the application."""
    route = Route("/v2/s/{sid}/in", lambda request: None, methods=["PUT"])
    inner, entry = _Recorder(), _Entry()
    app = FramePostFastPath(inner, lambda: _Store(s1=entry), route, Watchers())
    assert _call(app, "PUT", "/v2/s/s1/in", FRAME)[0] == 200 and entry.frames == 1
    for method, path in (("POST", "/v1/sessions/s1/frames"), ("POST", "/v2/s/s1/in")):
        assert _call(app, method, path, FRAME) == (299, b"app")
    with pytest.raises(ValueError, match="one path parameter"):
        route = Route("/v1/frames", lambda request: None)
        FramePostFastPath(inner, lambda: None, route, Watchers())


def test_an_oversized_frame_is_a_413_and_the_session_goes_on(client_factory):
    client = client_factory(max_body_bytes=4096)
    sid = new_session(client)
    big = json.dumps({**angles_frame(0.5), "pad": "x" * 5000}).encode()
    r = client.post(
        f"/v1/sessions/{sid}/frames", content=big, headers={"content-type": "application/json"}
    )
    assert_problem(r, 413, contains="CGAHAND_MAX_BODY_BYTES")

    def chunks():  # no Content-Length: counted as it streams
        yield big[:3000]
        yield big[3000:]

    r = client.post(
        f"/v1/sessions/{sid}/frames", content=chunks(), headers={"content-type": "application/json"}
    )
    assert_problem(r, 413)
    ok = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.5))
    assert ok.status_code == 200 and ok.json()["frame"] == 0
