"""``CGAHAND_API_KEY``: /v1 needs the key (X-API-Key or Bearer); probes stay open."""

from __future__ import annotations

import pytest
from api_support import TestClient, assert_problem
from fastapi import WebSocket
from starlette.websockets import WebSocketDisconnect

from api.main import create_app

KEY = "s3cret-key"


@pytest.fixture
def secured(client_factory):
    return client_factory(api_key=KEY)


@pytest.mark.parametrize(
    "path",
    [
        "/v1/objects",
        "/v1/hands",
        "/v1/objects/demo-cuboid",
        "/v1/hands/builtin-left",
        "/v1/does-not-exist",
    ],
)
def test_missing_key_is_401(secured, path):
    r = secured.get(path)
    assert_problem(r, 401, contains="missing API key")
    assert r.headers["www-authenticate"].startswith("Bearer")


def test_wrong_key_is_401(secured):
    assert_problem(
        secured.get("/v1/objects", headers={"X-API-Key": "nope"}), 401, contains="wrong API key"
    )
    assert_problem(secured.get("/v1/objects", headers={"Authorization": "Bearer nope"}), 401)
    assert_problem(secured.get("/v1/objects", headers={"Authorization": f"Basic {KEY}"}), 401)


def test_right_key_passes(secured):
    assert secured.get("/v1/objects", headers={"X-API-Key": KEY}).status_code == 200
    assert secured.get("/v1/hands", headers={"Authorization": f"Bearer {KEY}"}).status_code == 200


def test_upload_without_key_is_refused_before_reading(secured):
    r = secured.post("/v1/objects", json={"primitive": {"type": "box", "extents": [1, 1, 1]}})
    assert_problem(r, 401)
    assert len(secured.get("/v1/objects", headers={"X-API-Key": KEY}).json()["items"]) == 3


@pytest.mark.parametrize("path", ["/healthz", "/readyz", "/metrics", "/openapi.json"])
def test_probes_need_no_key(secured, path):
    assert secured.get(path).status_code == 200


def test_openapi_declares_the_schemes(secured):
    doc = secured.get("/openapi.json").json()
    assert {"APIKeyHeader", "HTTPBearer"} <= set(doc["components"]["securitySchemes"])


def test_no_key_configured_means_open(client):
    assert client.get("/v1/objects").status_code == 200


def test_websockets_under_v1_need_the_key_too(settings_factory):
    app = create_app(settings_factory(api_key=KEY))

    @app.websocket("/v1/echo")
    async def echo(ws: WebSocket) -> None:
        await ws.accept()
        await ws.send_text(await ws.receive_text())
        await ws.close()

    with TestClient(app) as client:
        with (
            pytest.raises(WebSocketDisconnect) as refused,
            client.websocket_connect("/v1/echo") as ws,
        ):
            ws.receive_text()
        assert refused.value.code == 1008
        for url, headers in ((f"/v1/echo?api_key={KEY}", {}), ("/v1/echo", {"X-API-Key": KEY})):
            with client.websocket_connect(url, headers=headers) as ws:
                ws.send_text("hi")
                assert ws.receive_text() == "hi"
