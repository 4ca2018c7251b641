"""The catalog in PostgreSQL (CGAHAND_DATABASE_URL): a real server, started by the
``postgres_server`` fixture; two apps on one database stand for two replicas."""

from __future__ import annotations

import numpy as np
import psycopg
import pytest
from api_support import TestClient, assert_problem, free_port, serve_refused
from frames_support import GRASP_ANGLES, SPHERE
from pydantic import ValidationError
from servers_support import PostgresServer

from api.main import create_app
from api.settings import Settings
from api.stores import StoredObject, StoreError
from api.stores.postgres import PostgresStore

BOX = {"name": "box", "friction": 0.8, "primitive": {"type": "box", "extents": [0.1, 0.2, 0.3]}}
HAND_KEYS = ("id", "name", "handedness", "triangles", "vertices", "source", "created_at")


def _frame_with(client, object_id: str, hand_id: str | None = None) -> dict:
    body = {"objects": [{"object_id": object_id, "pose": SPHERE[0]["pose"]}]}
    if hand_id is not None:
        body["model"] = hand_id
    reply = client.post("/v1/sessions", json=body)
    assert reply.status_code == 201, reply.text
    sid = reply.json()["session_id"]
    frame = {"hand": {"handedness": "right", "angles": GRASP_ANGLES}}
    reply = client.post(f"/v1/sessions/{sid}/frames", json=frame)
    assert reply.status_code == 200, reply.text
    return reply.json()


@pytest.fixture
def replicas(client_factory, database_url, tmp_path):
    """Two apps sharing one PostgreSQL database, each with a data directory of its own."""
    return [
        client_factory(database_url=database_url, data_dir=tmp_path / name) for name in "ab"
    ]


def test_an_upload_through_one_replica_is_usable_through_the_other_at_once(replicas, hand_glb):
    a, b = replicas
    obj = a.post("/v1/objects", json=BOX)
    assert obj.status_code == 201, obj.text
    obj = obj.json()
    hand = a.post(
        "/v1/hands",
        files={"file": ("right.glb", hand_glb)},
        data={"handedness": "right", "name": "generic"},
    ).json()
    # b never listed them: a look-up by id finds them in the database and prepares them
    assert b.get(f"/v1/objects/{obj['id']}").json() == a.get(f"/v1/objects/{obj['id']}").json()
    seen = b.get(f"/v1/hands/{hand['id']}").json()
    assert {k: seen[k] for k in HAND_KEYS} == {k: hand[k] for k in HAND_KEYS}
    assert _frame_with(b, obj["id"], hand["id"])["objects"][0]["object_id"] == obj["id"]
    listed = b.get("/v1/objects").json()["items"]
    assert [o["id"] for o in listed][-1] == obj["id"]

    # a deletion through b is a 404 through a at once, listing included
    assert b.delete(f"/v1/objects/{obj['id']}").status_code == 204
    assert b.delete(f"/v1/hands/{hand['id']}").status_code == 204
    assert_problem(a.get(f"/v1/objects/{obj['id']}"), 404)
    assert_problem(a.get(f"/v1/hands/{hand['id']}"), 404)
    assert obj["id"] not in [o["id"] for o in a.get("/v1/objects").json()["items"]]
    assert_problem(
        a.post("/v1/sessions", json={"objects": [{"object_id": obj["id"]}]}), 404
    )


def test_everything_survives_a_restart(settings_factory, database_url, hand_glb):
    settings = settings_factory(database_url=database_url)
    with TestClient(create_app(settings)) as client:
        ids = [client.post("/v1/objects", json=BOX).json()["id"] for _ in range(3)]
        hand = client.post(
            "/v1/hands", files={"file": ("right.glb", hand_glb)}, data={"handedness": "right"}
        ).json()
        before = [client.get(f"/v1/objects/{i}").json() for i in ids]
    assert not settings.database_path.exists()  # nothing went to SQLite
    with TestClient(create_app(settings)) as client:
        listed = [o["id"] for o in client.get("/v1/objects").json()["items"]]
        assert listed[3:] == ids  # upload order kept
        assert [client.get(f"/v1/objects/{i}").json() for i in ids] == before
        again = client.get(f"/v1/hands/{hand['id']}").json()
        assert {k: again[k] for k in HAND_KEYS} == {k: hand[k] for k in HAND_KEYS}
        assert client.get("/readyz").json()["load_errors"] == []
        assert _frame_with(client, ids[0], hand["id"])["frame"] == 0


def test_an_upload_is_one_transaction(database_url):
    store = PostgresStore(database_url)
    bad = StoredObject(
        "x1", "bad", 0.5, "test", "2026-01-01T00:00:00Z", {},
        {"vertices": np.zeros((3, 3)), "faces": np.zeros((1, 3), dtype=np.float32)},
    )  # fmt: skip
    with pytest.raises(ValueError, match="dtype"):
        store.add_object(bad)  # the arrays fail after the object's row went in
    assert store.get_object("x1") is None and store.count_objects() == 0
    store.close()


def test_a_newer_schema_is_refused(database_url):
    PostgresStore(database_url).close()
    with psycopg.connect(database_url, autocommit=True) as conn:
        conn.execute("UPDATE cgahand_schema SET version = 99")
    with pytest.raises(StoreError, match="schema version 99"):
        PostgresStore(database_url)


def test_database_down_mid_request_is_a_503_and_back_when_it_is(settings_factory, tmp_path):
    server = PostgresServer()  # of this test only: it is stopped and started again
    try:
        url = server.new_database()
        with TestClient(create_app(settings_factory(database_url=url))) as client:
            obj = client.post("/v1/objects", json=BOX).json()
            with psycopg.connect(url, autocommit=True) as conn:  # the server drops us
                conn.execute(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                    "WHERE datname = current_database() AND pid <> pg_backend_pid()"
                )
            # the store's connection is gone: opened again on the next request
            assert client.get(f"/v1/objects/{obj['id']}").status_code in (200, 503)
            assert client.get(f"/v1/objects/{obj['id']}").status_code == 200
            server.stop()
            for path in (f"/v1/objects/{obj['id']}", "/v1/objects"):
                reply = client.get(path)
                body = assert_problem(reply, 503, contains="database")
                assert body["type"].endswith("store-unavailable")
                assert reply.headers["retry-after"] == "1"
            assert_problem(client.post("/v1/objects", json=BOX), 503)
            assert_problem(client.get("/readyz"), 503)
            assert client.get("/v1/objects/demo-sphere").status_code == 200  # built in
            server.start()
            assert client.get(f"/v1/objects/{obj['id']}").status_code == 200
            assert client.get("/readyz").status_code == 200
    finally:
        server.close()


def test_serve_stops_with_one_line_when_the_database_is_unreachable(tmp_path):
    url = f"postgresql://cgahand@127.0.0.1:{free_port()}/nothing"
    returncode, lines = serve_refused(tmp_path, CGAHAND_DATABASE_URL=url)
    assert returncode == 1
    assert len(lines) == 1 and lines[0].startswith("cgahand: cannot reach the database at ")
    assert "127.0.0.1" in lines[0]


@pytest.mark.parametrize("url", ["mysql://x@h/db", "127.0.0.1:5432", "sqlite:///x"])
def test_a_database_url_that_is_not_postgresql_is_refused_at_start(url, tmp_path):
    with pytest.raises(ValidationError, match="postgresql://"):
        Settings(database_url=url, data_dir=tmp_path)
    assert Settings(database_url="  ", data_dir=tmp_path).database_url is None
