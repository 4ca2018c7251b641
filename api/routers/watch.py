"""``WS /v1/sessions/{id}/watch``: a live session's results, for a viewer.

Protocol (the API key as a header or ``?api_key=``):

- the server accepts, then closes with **4404** (reason: ``session 'x' is unknown or
  expired``) if the session does not exist, or when it expires or is deleted while
  watched;
- the first message is ``{"type": "session", ...}``: the session as ``GET
  /v1/sessions/{id}`` describes it (model, skinning, objects, ...);
- then one text message per frame the session accepts, whoever sent it (HTTP or its
  stream): the result its client got, with the skinned hand (``mesh``). A viewer that
  falls behind skips to the newest results (:mod:`api.watch`); it never slows the
  session down;
- messages from the viewer are ignored; closing the socket ends the watch.

Watching does not extend the session's life. With the sessions in Redis, a viewer
sees the frames that reach its own replica.
"""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket
from starlette.websockets import WebSocketDisconnect

from api.problems import ApiProblem
from api.responses import json_bytes
from api.routers.sessions import (
    WS_CLOSE_TRY_AGAIN,
    WS_CLOSE_UNKNOWN_SESSION,
    Store,
    Watching,
    close_reason,
    problem_message,
    session_out,
)
from api.sessions import unknown_session
from service.errors import NotFound

__all__ = ["router"]

router = APIRouter(prefix="/sessions", tags=["sessions"])

#: Seconds between checks that a watched session still exists.
CHECK_S = 1.0


async def _closed(websocket: WebSocket) -> None:
    """Returns when the viewer closes the socket (its messages are ignored)."""
    with contextlib.suppress(WebSocketDisconnect):
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass


@router.websocket("/{session_id}/watch")
async def watch(websocket: WebSocket, session_id: str, store: Store, watchers: Watching) -> None:
    """Each result of the session, with its mesh, as it is produced (see the module doc)."""
    await websocket.accept()
    try:
        entry = store.get(session_id)
    except NotFound as exc:
        await websocket.close(WS_CLOSE_UNKNOWN_SESSION, reason=close_reason(str(exc)))
        return
    except ApiProblem as exc:  # the shared session store does not answer
        await websocket.send_text(problem_message(exc))
        await websocket.close(WS_CLOSE_TRY_AGAIN, reason=close_reason(exc.detail))
        return
    described = {"type": "session", **session_out(entry).model_dump(mode="json")}
    await websocket.send_text(json_bytes(described).decode("utf-8"))
    closed = asyncio.create_task(_closed(websocket))
    try:
        with watchers.subscribe(session_id) as results:
            while not closed.done():
                taken = asyncio.ensure_future(results.get())
                await asyncio.wait({taken, closed}, timeout=CHECK_S,
                                   return_when=asyncio.FIRST_COMPLETED)  # fmt: skip
                if taken.done():
                    await websocket.send_text(taken.result().decode("utf-8"))
                    continue
                taken.cancel()
                if not closed.done() and not _exists(store, session_id):
                    detail = str(unknown_session(session_id))
                    await websocket.close(WS_CLOSE_UNKNOWN_SESSION, reason=close_reason(detail))
                    return
    except WebSocketDisconnect:
        return
    finally:
        closed.cancel()


def _exists(store, session_id: str) -> bool:
    try:
        return session_id in store
    except ApiProblem:  # the shared store does not answer: keep watching
        return True
