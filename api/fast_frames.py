"""``POST /v1/sessions/{id}/frames`` at 90 Hz: the accepted frame without the framework.

A client streaming frames over HTTP sends one request every 11 ms; FastAPI's request
handling (routing over every route, dependency solving, body decoding, exception
middleware) costs about half a millisecond of that per request, more than parsing
and answering the frame itself. :class:`FramePostFastPath` answers the common case
directly: a well-formed JSON frame for a live session. The route
:func:`api.routers.sessions.post_frame` stays the definition of the endpoint (its
path and method, which the fast path takes from the route itself, its OpenAPI entry,
its errors): whenever the fast path is not sure of the answer it hands the request,
body included, to the application, which answers exactly as if the fast path were
not there:

* another method or path, a query string (``?include=mesh``), a content type other
  than JSON;
* a body over :data:`api.bodies.INLINE_BYTES` (the application validates it in a bulk
  worker, off the event loop);
* an unknown or expired session;
* a body that is not a valid frame (the application's 400/422 problem);
* any error while processing the frame (the session is left unchanged by a rejected
  frame, so the application processes it again and reports the error its way), but
  a problem the engine path raised itself (a stalled engine worker, whose session is
  gone; the shared session store not answering, where the frame may have been
  committed): that frame is answered here with its problem, never run twice.

It sits inside the metrics, body-size and API-key middleware (they apply to it as to
every request) and outside the application's own error handling. The frame runs as
the route and the WebSocket stream run theirs (:func:`api.frames.run_frame_async`): a
session's engine in this process in the thread pool, one in an engine worker awaited
on the event loop.
"""

from __future__ import annotations

from pydantic import ValidationError
from starlette.responses import Response
from starlette.routing import Match, Route
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from api.bodies import INLINE_BYTES
from api.frames import run_frame_async
from api.problems import ApiProblem, problem_response
from api.schemas.frames import FrameIn
from api.sessions import SessionStore
from api.watch import Watchers

__all__ = ["FramePostFastPath"]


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
    route : starlette Route
        The application's route of the endpoint (``POST
        /v1/sessions/{session_id}/frames``): the fast path takes the requests it
        matches fully (path and method) without a query (``?include=mesh`` is the
        route's), and its one path parameter is the session id.
    watchers : Watchers
        The viewers of the sessions (:mod:`api.watch`).
    """

    def __init__(self, app: ASGIApp, sessions, route: Route, watchers: Watchers) -> None:
        if len(route.param_convertors) != 1:
            raise ValueError(f"expected a route with one path parameter, got {route.path!r}")
        self.app = app
        self.sessions = sessions
        self.route = route
        self.watchers = watchers
        (self.parameter,) = route.param_convertors

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        match, child = self.route.matches(scope)
        store: SessionStore | None = self.sessions() if match is Match.FULL else None
        if store is None or scope.get("query_string") or not _is_json(scope):
            await self.app(scope, receive, send)
            return
        body, end = await _read_body(receive)
        session_id = child["path_params"][self.parameter]
        try:
            response = await self._answer(store, session_id, body, scope["path"])
        except _Declined:
            await self.app(scope, _replay(body, end, receive), send)
            return
        await response(scope, receive, send)

    async def _answer(
        self, store: SessionStore, session_id: str, body: bytes, path: str
    ) -> Response:
        if len(body) > INLINE_BYTES:
            raise _Declined
        try:
            frame = FrameIn.model_validate_json(body)
        except ValidationError:
            raise _Declined from None
        try:
            entry = store.get(session_id, fresh=False)
            result = await run_frame_async(entry, frame, watchers=self.watchers)
        except ApiProblem as exc:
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
