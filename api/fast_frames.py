"""``POST /v1/sessions/{id}/frames`` at 90 Hz: the accepted frame without the framework.

A client streaming frames over HTTP sends one request every 11 ms; FastAPI's request
handling (routing over every route, dependency solving, body decoding, exception
middleware) costs about half a millisecond of that per request, more than parsing
and answering the frame itself. :class:`FramePostFastPath` answers the common case
directly: a well-formed JSON frame for a live session. The route
:func:`api.routers.sessions.post_frame` stays the definition of the endpoint (its
OpenAPI entry, its errors): whenever the fast path is not sure of the answer it
hands the request, body included, to the application, which answers exactly as if
the fast path were not there:

* another method or path, a content type other than JSON;
* a body over :data:`api.bodies.INLINE_BYTES` (the application validates it in a bulk
  worker, off the event loop);
* an unknown or expired session;
* a body that is not a valid frame (the application's 400/422 problem);
* any error while processing the frame (the session is left unchanged by a rejected
  frame, so the application processes it again and reports the error its way), but
  a stalled engine worker: that frame is answered 503 here (its session is gone).

It sits inside the metrics, body-size and API-key middleware (they apply to it as to
every request) and outside the application's own error handling. A session's engine
in this process runs in the thread pool, as the route does; one in an engine worker
is awaited on the event loop.
"""

from __future__ import annotations

import re

from pydantic import ValidationError
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from api.bodies import INLINE_BYTES
from api.engine.sessions import EngineTimeout
from api.problems import problem_response
from api.routers.sessions import run_frame_async
from api.schemas.frames import FrameIn
from api.sessions import SessionStore

__all__ = ["FramePostFastPath"]

_FRAMES = re.compile(r"/v1/sessions/([^/]+)/frames")


class _Declined(Exception):
    """The fast path cannot answer this frame; the application will."""


def _is_json(scope: Scope) -> bool:
    for key, value in scope.get("headers", ()):
        if key == b"content-type":
            media = value.split(b";", 1)[0].strip().lower()
            return media == b"application/json" or media.endswith(b"+json")
    return False


class FramePostFastPath:
    """ASGI middleware answering accepted session frames (see the module notes).

    Parameters
    ----------
    app : ASGI app
        The application (it answers everything the fast path declines).
    sessions : callable
        Returns the live :class:`~api.sessions.SessionStore` (or None before the
        application created it).
    """

    def __init__(self, app: ASGIApp, sessions) -> None:
        self.app = app
        self.sessions = sessions

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "POST":
            await self.app(scope, receive, send)
            return
        match = _FRAMES.fullmatch(scope["path"])
        store: SessionStore | None = self.sessions()
        if match is None or store is None or not _is_json(scope):
            await self.app(scope, receive, send)
            return
        body, end = await _read_body(receive)
        try:
            response = await self._answer(store, match.group(1), body)
        except _Declined:
            await self.app(scope, _replay(body, end, receive), send)
            return
        await response(scope, receive, send)

    async def _answer(self, store: SessionStore, session_id: str, body: bytes) -> Response:
        if len(body) > INLINE_BYTES:
            raise _Declined
        try:
            frame = FrameIn.model_validate_json(body)
        except ValidationError:
            raise _Declined from None
        try:
            result = await run_frame_async(store.get(session_id), frame)
        except EngineTimeout as exc:
            path = f"/v1/sessions/{session_id}/frames"
            return problem_response(
                exc.status, exc.detail, slug=exc.slug, instance=path, headers=exc.headers
            )
        except Exception:  # the application answers it (the session is unchanged)
            raise _Declined from None
        return Response(result, media_type="application/json")


async def _read_body(receive: Receive) -> tuple[bytes, Message | None]:
    """The whole body, and the message that ended the request early (a disconnect)."""
    chunks = []
    while True:
        message = await receive()
        if message["type"] != "http.request":
            return b"".join(chunks), message
        chunks.append(message.get("body", b""))
        if not message.get("more_body", False):
            return b"".join(chunks), None


def _replay(body: bytes, end: Message | None, receive: Receive) -> Receive:
    """A ``receive`` that gives the body again (in one message), then the original."""
    pending = [{"type": "http.request", "body": body, "more_body": False}]
    if end is not None:
        pending = [end]

    async def replayed() -> Message:
        if pending:
            return pending.pop()
        return await receive()

    return replayed
