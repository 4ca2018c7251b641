"""JSON request bodies, parsed and validated where they cannot stall the server.

pydantic validates a body while holding the GIL (a thread would not let the event loop
run meanwhile either), and parsing JSON materialises every value (about 17 bytes of
memory per byte of a body of small numbers). So:

- a body of at most :data:`INLINE_BYTES` (64 KiB; a tracked frame is 2-5 KiB) is
  validated where it arrives: its worst case is bounded by its size (about a
  millisecond for 64 KiB of wrong items; ``bench/bench_hostile.py``), and a hop
  elsewhere would cost more than the validation;
- a larger body is validated in a bulk worker process (:mod:`api.bulk`; in the thread
  pool when ``CGAHAND_BULK_WORKERS`` = 0): the API process holds only its bytes, and
  its event loop keeps answering.

Either way a failure is :func:`api.problems.validation_problem`: 400 for malformed
JSON, 422 otherwise, with the first 20 errors and their count. (The schemas stop a
long list, a recording's frames or a mesh's vertices, at its first invalid item:
``fail_fast``.)

Routes that take such a body declare it with :func:`json_body` (the dependency) and
:func:`json_request_body` (its OpenAPI entry): FastAPI's own body parameters would
parse and validate on the event loop.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection, Request

from api.bulk.messages import ValidateBody
from api.problems import ApiProblem
from api.validation import validated

__all__ = [
    "INLINE_BYTES",
    "json_body",
    "json_request_body",
    "parse_json",
    "read_json",
]

Model = TypeVar("Model", bound=BaseModel)

#: Largest body validated where it arrives (on the event loop); larger ones go to a
#: bulk worker.
INLINE_BYTES = 64 * 1024


async def parse_json(
    conn: HTTPConnection, model: type[Model], data: bytes | str, prefix: Sequence[str | int] = ()
) -> Model:
    """:func:`validated`, in a bulk worker when ``data`` is over :data:`INLINE_BYTES`."""
    if len(data) <= INLINE_BYTES:
        return validated(model, data, prefix)
    bulk = getattr(conn.app.state, "bulk", None)
    if bulk is None:  # before the lifespan started
        return await run_in_threadpool(validated, model, data, prefix)
    return await bulk.call(ValidateBody(model, data, tuple(prefix)))


async def read_json(request: Request, model: type[Model]) -> Model:
    """The request's JSON body validated against ``model`` (``loc`` starts with
    ``"body"``); 400 when the body is empty."""
    body = await request.body()
    if not body.strip():
        raise ApiProblem(
            400, "the request body is empty; expected a JSON object", slug="malformed-json"
        )
    return await parse_json(request, model, body, ("body",))


def json_body(model: type[Model]) -> Callable[[Request], Any]:
    """A dependency giving the validated body (see the module notes)."""

    async def body(request: Request) -> Model:
        return await read_json(request, model)

    body.__name__ = f"{model.__name__.lower()}_body"
    return body


def json_request_body(model: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra`` declaring ``model`` as the required JSON body (the model must
    be among :data:`api.main.OPENAPI_EXTRA_MODELS`, which puts it in the components)."""
    return {
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}
            },
        }
    }
