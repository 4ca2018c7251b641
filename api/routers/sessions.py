"""``/v1/sessions``: stateful validation over HTTP, and the WebSocket stream.

WebSocket protocol (``/v1/sessions/{id}/stream``; the API key as a header or
``?api_key=``):

- the server accepts, then closes with **4404** (reason: ``session 'x' is unknown or
  expired``) if the session does not exist (or expires, or is deleted, while
  streaming);
- each client message (text, or binary UTF-8) is one frame, the JSON of
  ``POST /v1/sessions/{id}/frames``; each answer is one text message: the frame's
  result with ``"type": "result"`` added (and the skinned hand, ``mesh``, with
  ``?include=mesh``), in order, one frame in flight per socket;
  a frame whose ``hand`` is null or absent is a frame the hand was not tracked in
  (see ``POST /v1/sessions/{id}/frames``);
- a message that is not JSON or not a valid frame is answered with ``{"type":
  "error", "status": 400 | 404 | 422, "title", "detail", "errors": [{"loc", "msg",
  "type"}]}`` and the socket stays open (the session is unchanged);
- a message over ``CGAHAND_MAX_WS_MESSAGE_BYTES`` is answered with an error of status
  413, then the socket is closed with **1009** (message too big);
- when the session's engine worker stops, the frame is answered with an error of
  status 404 (it died) or 503 (it answered nothing for ``CGAHAND_ENGINE_TIMEOUT_S``;
  ``retry_after`` in seconds), then the socket is closed with 4404: the session is gone.
"""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Depends, Response, WebSocket, status
from starlette.websockets import WebSocketDisconnect

from api.bodies import json_body, json_request_body, parse_json
from api.deps import get_engines, get_hands, get_objects, get_settings, get_watchers
from api.engine.pool import Engines
from api.engine.sessions import EngineLost, EngineTimeout
from api.frames import run_frame, run_frame_async
from api.problems import ApiProblem, problem_body, problem_responses
from api.responses import JsonBytesResponse, json_bytes
from api.scene import get_sessions, resolve_scene
from api.schemas.frames import FrameIn
from api.schemas.results import FrameResult, Include, wants_mesh
from api.schemas.sessions import SessionCreate, SessionDetail, SessionOut
from api.sessions import SessionEntry, SessionStore, iso_time, unknown_session
from api.settings import Settings
from api.stores import HandCatalog, ObjectCatalog
from api.watch import Watchers
from service.errors import InvalidInput, NotFound

__all__ = [
    "WS_CLOSE_TOO_BIG",
    "WS_CLOSE_TRY_AGAIN",
    "WS_CLOSE_UNKNOWN_SESSION",
    "Store",
    "Watching",
    "close_reason",
    "problem_message",
    "router",
    "session_out",
]

log = logging.getLogger("cgahand.api")

router = APIRouter(prefix="/sessions", tags=["sessions"])

WS_CLOSE_UNKNOWN_SESSION = 4404
WS_CLOSE_TOO_BIG = 1009
WS_CLOSE_TRY_AGAIN = 1013  # the shared session store does not answer
_RESULT = {"type": "result"}  # added to each result sent on a stream

Store = Annotated[SessionStore, Depends(get_sessions)]
Watching = Annotated[Watchers, Depends(get_watchers)]


def session_out(entry: SessionEntry, cls: type[SessionOut] = SessionOut, **extra) -> SessionOut:
    return cls(
        session_id=entry.id,
        model=entry.model_id,
        handedness=entry.handedness,
        skinning=entry.skinning,
        thresholds=entry.thresholds,
        objects=entry.objects,
        created_at=iso_time(entry.created_at),
        expires_at=iso_time(entry.expires_at),
        ttl_s=entry.ttl_s,
        frames=entry.frames,
        stream=f"/v1/sessions/{entry.id}/stream",
        **extra,
    )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=SessionOut,
    summary="Start a session",
    responses=problem_responses(400, 401, 404, 413, 422, 503),
    openapi_extra=json_request_body(SessionCreate),
)
def create_session(
    body: Annotated[SessionCreate, Depends(json_body(SessionCreate))],
    hands: Annotated[HandCatalog, Depends(get_hands)],
    objects: Annotated[ObjectCatalog, Depends(get_objects)],
    store: Store,
    engines: Annotated[Engines, Depends(get_engines)],
    response: Response,
) -> SessionOut:
    """A hand model, skinning, thresholds and the scene's objects, tracked over time.

    Frames go to ``POST /v1/sessions/{id}/frames`` or the WebSocket
    ``/v1/sessions/{id}/stream``. The session expires ``ttl_s`` after its last frame;
    with ``CGAHAND_MAX_SESSIONS`` live sessions, or no engine worker ready, creating
    another is a 503 (``Retry-After``).
    """
    scene = resolve_scene(
        hands,
        objects,
        model=body.model,
        handedness=body.handedness,
        skinning=body.skinning,
        thresholds=body.thresholds,
        placements=body.objects,
    )
    engine = engines.session(scene.hand, scene.objects, scene.skinning, scene.thresholds)
    try:
        entry = store.create(
            engine,
            model_id=scene.model.id,
            handedness=scene.model.handedness,
            skinning=scene.skinning,
            thresholds=scene.thresholds.as_dict(),
            objects=scene.objects_out(),
        )
    except BaseException:
        engine.close()
        raise
    response.headers["Location"] = f"/v1/sessions/{entry.id}"
    return session_out(entry)


@router.post(
    "/{session_id}/frames",
    response_model=FrameResult,
    response_class=JsonBytesResponse,
    summary="Send one frame to a session",
    responses=problem_responses(400, 401, 404, 413, 422, 503),
    openapi_extra=json_request_body(FrameIn),
)
def post_frame(
    session_id: str,
    frame: Annotated[FrameIn, Depends(json_body(FrameIn))],
    store: Store,
    watchers: Watching,
    include: Include = None,
) -> Response:
    """The frame's result, with the hand's state over time and the session's events.

    A frame's ``objects`` only move the session's objects (a held object follows the
    hand whatever the frame says); ``timestamp_ms`` must not go back in time (default:
    the last one + 1/90 s). The joint poses are smoothed by the session's One Euro
    filter (``filter_*`` thresholds) before anything is evaluated. A 503
    (``Retry-After``) means that the session's engine worker answered nothing in time
    and is being restarted: the session is lost.

    A frame with ``hand`` null or absent says the hand was not tracked: it advances the
    clock and nothing else, and held objects stay held where they are. Once the hand has
    been unseen for longer than ``tracking_loss_ms`` (measured in timestamps, whether
    hand-less frames came or none at all), the next frame carries a ``tracking_lost``
    event and the release of every held object (reason ``tracking lost``).

    ``include=mesh`` adds the skinned hand (``mesh``).
    """
    entry = store.get(session_id, fresh=False)  # a shared store checks it at the commit
    data = run_frame(entry, frame, mesh=wants_mesh(include), watchers=watchers)
    return Response(data, media_type="application/json")


@router.get(
    "/{session_id}",
    response_model=SessionDetail,
    summary="A session and its summary",
    responses=problem_responses(401, 404),
)
def get_session(session_id: str, store: Store) -> SessionDetail:
    """Settings, lifetime and the summary: frames, valid frames, the event log
    (grasp_start / release), time to grasp, contacts per segment, held objects.
    Reading a session does not extend its life."""
    entry = store.get(session_id)
    return session_out(entry, SessionDetail, summary=entry.summary())


@router.delete(
    "/{session_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    summary="End a session",
    responses=problem_responses(401, 404),
)
def delete_session(session_id: str, store: Store) -> Response:
    store.delete(session_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- WebSocket -------------------------------------------------------------------------


def _error(
    status_code: int,
    detail: str,
    errors: list[dict] | None = None,
    error_count: int | None = None,
    **extra,
) -> str:
    """A stream's error message: the problem's members, ``"type": "error"``."""
    items = errors or [{"loc": [], "msg": detail, "type": "invalid_input"}]
    body = problem_body(status_code, detail, errors=items, error_count=error_count)
    return json_bytes({**body, "type": "error", **extra}).decode("utf-8")


def problem_message(problem: ApiProblem) -> str:
    extra = {}
    if problem.headers and "Retry-After" in problem.headers:
        extra["retry_after"] = int(problem.headers["Retry-After"])
    errors = problem.errors or [{"loc": [], "msg": problem.detail, "type": problem.slug}]
    return _error(problem.status, problem.detail, errors, problem.error_count, **extra)


def close_reason(text: str) -> str:
    """A close reason fits in 123 bytes."""
    data = text.encode("utf-8")
    return text if len(data) <= 123 else data[:120].decode("utf-8", "ignore") + "..."


async def _parse(websocket: WebSocket, data: str | bytes) -> FrameIn | str:
    """The frame, or the error message to send back (a message over
    :data:`api.bodies.INLINE_BYTES` is validated in a bulk worker)."""
    try:
        return await parse_json(websocket, FrameIn, data)
    except ApiProblem as problem:
        items = problem.errors or []
        if problem.status == 422 and any(i["type"] == "model_type" and not i["loc"] for i in items):
            problem = ApiProblem(
                422,
                "expected a frame object (one JSON object per message)",
                errors=items,
                error_count=problem.error_count,
            )
        return problem_message(problem)


async def _frame_reply(
    entry: SessionEntry, frame: FrameIn, mesh: bool, watchers: Watchers
) -> tuple[str, str | None]:
    """A stream's answer to a frame, and the close reason when the session is gone."""
    try:
        data = await run_frame_async(entry, frame, _RESULT, mesh=mesh, watchers=watchers)
    except EngineLost as exc:
        return _error(404, str(exc)), str(exc)
    except EngineTimeout as exc:  # the worker is restarted: the session is gone
        return problem_message(exc), exc.detail
    except ApiProblem as exc:  # e.g. the shared session store does not answer
        return problem_message(exc), None
    except InvalidInput as exc:
        return _error(422, str(exc)), None
    except Exception as exc:  # a bug: logged, the socket stays usable
        log.error("unhandled %s in a session stream", type(exc).__name__, exc_info=exc)
        return _error(500, "internal error; the failure was logged"), None
    return data.decode("utf-8"), None


@router.websocket("/{session_id}/stream")
async def stream(
    websocket: WebSocket,
    session_id: str,
    store: Store,
    settings: Annotated[Settings, Depends(get_settings)],
    watchers: Watching,
    include: Include = None,
) -> None:
    """One frame per message in, one result per message out (see the module doc)."""
    mesh = wants_mesh(include)
    await websocket.accept()
    try:
        entry = store.get(session_id, touch=True)
    except NotFound as exc:
        await websocket.close(WS_CLOSE_UNKNOWN_SESSION, reason=close_reason(str(exc)))
        return
    except ApiProblem as exc:  # the shared session store does not answer: try again later
        await websocket.send_text(problem_message(exc))
        await websocket.close(WS_CLOSE_TRY_AGAIN, reason=close_reason(exc.detail))
        return
    limit = settings.max_ws_message_bytes
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("text")
            if data is not None:
                size = len(data) if len(data) * 4 <= limit else len(data.encode("utf-8"))
            else:
                data = message.get("bytes") or b""
                size = len(data)
            if size > limit:
                detail = (
                    f"the message has {size} bytes, more than the limit of {limit} "
                    "(CGAHAND_MAX_WS_MESSAGE_BYTES)"
                )
                await websocket.send_text(_error(413, detail))
                await websocket.close(WS_CLOSE_TOO_BIG, reason="message too big")
                return
            frame = await _parse(websocket, data)
            if isinstance(frame, str):
                await websocket.send_text(frame)
                continue
            try:
                gone = session_id not in store
            except ApiProblem as exc:  # the shared session store does not answer
                await websocket.send_text(problem_message(exc))
                continue
            if gone:
                detail = str(unknown_session(session_id))
                await websocket.send_text(_error(404, detail))
                await websocket.close(WS_CLOSE_UNKNOWN_SESSION, reason=close_reason(detail))
                return
            reply, close = await _frame_reply(entry, frame, mesh, watchers)
            await websocket.send_text(reply)
            if close is not None:
                await websocket.close(WS_CLOSE_UNKNOWN_SESSION, reason=close_reason(close))
                return
    except WebSocketDisconnect:
        return
