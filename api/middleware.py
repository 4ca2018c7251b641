"""Pure ASGI middleware: the request body size limit."""

from __future__ import annotations

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from api.problems import problem_response

__all__ = ["BodySizeLimitMiddleware", "BodyTooLarge"]


def _message(limit: int) -> str:
    return f"the request body exceeds the limit of {limit} bytes (CGAHAND_MAX_BODY_BYTES)"


class BodyTooLarge(HTTPException):
    """The body grew past the limit while it was being read.

    An ``HTTPException`` so that FastAPI's own body parsing passes it on (it turns
    other exceptions from ``receive`` into a 400).
    """

    def __init__(self, limit: int) -> None:
        super().__init__(413, _message(limit), headers={"Connection": "close"})


class BodySizeLimitMiddleware:
    """Answer 413 to HTTP requests whose body exceeds ``max_bytes``.

    A ``Content-Length`` above the limit is refused before anything is read; a body
    without one (chunked) is counted as it streams, and the first chunk past the
    limit raises :class:`BodyTooLarge` inside ``receive`` (FastAPI passes it on to the
    problem handler). If it escapes the app before a response started, the answer is
    sent here.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = int(max_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_bytes
        for key, value in scope.get("headers", ()):
            if key == b"content-length":
                try:
                    length = int(value)
                except ValueError:
                    length = -1
                if length < 0:
                    response = problem_response(
                        400, "invalid Content-Length header", instance=scope.get("path")
                    )
                    await response(scope, receive, send)
                    return
                if length > limit:
                    response = problem_response(
                        413,
                        _message(limit),
                        instance=scope.get("path"),
                        headers={"Connection": "close"},
                    )
                    await response(scope, receive, send)
                    return
                break

        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as exc:
            if started:
                raise
            response = problem_response(
                413, exc.detail, instance=scope.get("path"), headers={"Connection": "close"}
            )
            await response(scope, receive, send)
