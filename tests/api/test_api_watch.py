"""``WS /v1/sessions/{id}/watch``: a viewer gets each result of a live session, with
its skinned mesh, whoever sends the frames; and :class:`api.watch.Watchers`."""

from __future__ import annotations

import asyncio
import json

import pytest
from frames_support import angles_frame, grasp_release_frames, new_session
from starlette.websockets import WebSocketDisconnect

from api.watch import Watchers


def test_a_viewer_sees_http_and_stream_frames_with_their_mesh(client):
    sid = new_session(client)
    frames = grasp_release_frames(steps=3, hold=1)
    with client.websocket_connect(f"/v1/sessions/{sid}/watch") as viewer:
        first = json.loads(viewer.receive_text())
        assert first["type"] == "session" and first["session_id"] == sid
        assert first["model"] == "builtin-right" and first["objects"][0]["object_id"]
        plain = client.post(f"/v1/sessions/{sid}/frames", json=frames[0]).json()
        seen = json.loads(viewer.receive_text())
        # the client did not ask for the mesh: it gets the result alone, the viewer both
        assert "mesh" not in plain and seen["mesh"]["vertex_count"] > 0
        assert {k: v for k, v in seen.items() if k != "mesh"} == plain
        with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
            for frame in frames[1:]:
                ws.send_text(json.dumps(frame))
                assert "mesh" not in json.loads(ws.receive_text())
                watched = json.loads(viewer.receive_text())
                assert watched["frame"] == frames.index(frame) and watched["mesh"]
    # the viewer closed: nobody watches any more
    assert client.app.state.watchers.count(sid) == 0


def test_two_viewers_of_one_session(client):
    sid = new_session(client)
    with (
        client.websocket_connect(f"/v1/sessions/{sid}/watch") as a,
        client.websocket_connect(f"/v1/sessions/{sid}/watch") as b,
    ):
        a.receive_text(), b.receive_text()
        assert client.app.state.watchers.count(sid) == 2
        client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.5))
        assert json.loads(a.receive_text())["frame"] == json.loads(b.receive_text())["frame"] == 0


def test_a_viewer_of_another_session_sees_nothing_of_this_one(client):
    watched, other = new_session(client), new_session(client)
    with client.websocket_connect(f"/v1/sessions/{watched}/watch") as viewer:
        viewer.receive_text()
        client.post(f"/v1/sessions/{other}/frames", json=angles_frame(0.5))
        client.post(f"/v1/sessions/{watched}/frames", json=angles_frame(0.6))
        result = json.loads(viewer.receive_text())
    assert result["frame"] == 0 and result["gesture"]  # the watched session's first frame


def test_an_unknown_session_closes_4404(client):
    with client.websocket_connect("/v1/sessions/nope/watch") as viewer:
        with pytest.raises(WebSocketDisconnect) as closed:
            viewer.receive_text()
    assert closed.value.code == 4404 and "unknown or expired" in closed.value.reason


def test_deleting_the_session_ends_the_watch(client):
    sid = new_session(client)
    with client.websocket_connect(f"/v1/sessions/{sid}/watch") as viewer:
        viewer.receive_text()
        assert client.delete(f"/v1/sessions/{sid}").status_code == 204
        with pytest.raises(WebSocketDisconnect) as closed:
            viewer.receive_text()  # within CHECK_S
    assert closed.value.code == 4404


def test_a_watched_session_in_an_engine_worker(client_factory):
    client = client_factory(engine_workers=1)
    sid = new_session(client)
    with client.websocket_connect(f"/v1/sessions/{sid}/watch") as viewer:
        viewer.receive_text()
        plain = client.post(f"/v1/sessions/{sid}/frames", json=angles_frame(1.0)).json()
        seen = json.loads(viewer.receive_text())
    assert "mesh" not in plain and seen["mesh"]["vertex_count"] > 0
    assert seen["contacts"] == plain["contacts"]


# -- the registry ------------------------------------------------------------------------


def test_a_slow_viewer_skips_to_the_newest_results():
    async def main():
        watchers = Watchers(depth=3)
        with watchers.subscribe("s") as queue:
            assert watchers.watched("s") and not watchers.watched("t")
            for i in range(10):
                assert watchers.publish("s", str(i).encode()) == 1
            await asyncio.sleep(0)  # the puts run on this loop
            got = [queue.get_nowait() for _ in range(queue.qsize())]
        assert got == [b"7", b"8", b"9"]
        assert not watchers.watched("s") and watchers.publish("s", b"x") == 0

    asyncio.run(main())


def test_publishing_from_other_threads():
    async def main():
        watchers = Watchers(depth=100)
        with watchers.subscribe("s") as queue:
            await asyncio.gather(
                *(asyncio.to_thread(watchers.publish, "s", bytes([i])) for i in range(50))
            )
            got = {await asyncio.wait_for(queue.get(), 5) for _ in range(50)}
        assert got == {bytes([i]) for i in range(50)}

    asyncio.run(main())


def test_a_queue_depth_below_one_is_refused():
    with pytest.raises(ValueError, match="at least 1"):
        Watchers(depth=0)
