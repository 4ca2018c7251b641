"""``POST /v1/replay``: a recorded sequence through a fresh session, in a bulk worker.

The body (JSON, JSON Lines or a multipart JSONL file: :mod:`api.replay_input`) goes to
a bulk worker (:mod:`api.bulk`), which parses and validates it and sends back the
settings; the hand and the objects are looked up here (404 naming an unknown id) and
the worker runs the recording, sending the results back in parts as it computes them.
They are spooled (in memory up to 4 MiB, then to a temporary file), and the reply
streams from the spool once the last frame is done: a frame the engine refuses is
still a 422 naming the frame (and line), and neither process holds a long recording's
results in memory. The API process's CPU does none of the replay's work.
"""

from __future__ import annotations

import tempfile
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response
from starlette.types import Receive, Scope, Send

from api.bulk.messages import DropReplay, ParseReplay, RunReplay
from api.bulk.pool import BULK_TIMEOUT_S
from api.deps import get_hands, get_objects, get_settings
from api.problems import problem_responses
from api.replay_input import JSONL_TYPES, ReplayForm
from api.responses import json_bytes
from api.scene import Scene, resolve_scene
from api.schemas.results import Include, wants_mesh
from api.schemas.sessions import ReplayRequest, ReplayResult
from api.settings import Settings
from api.stores import HandCatalog, ObjectCatalog
from api.uploads import is_json, media_type, read_multipart, unsupported_media

__all__ = ["JSONL_TYPES", "ReplayForm", "router"]

router = APIRouter(tags=["frames"])

SPOOL_BYTES = 4 * 1024 * 1024
_CHUNK = 64 * 1024


def _component_schema(model: type) -> dict[str, Any]:
    schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
    schema.pop("$defs", None)  # every definition is a component of another route's body
    return schema


_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": _component_schema(ReplayRequest),
                "examples": {
                    "sequence": {
                        "summary": "Two frames of the grasp preset around the demo sphere",
                        "value": ReplayRequest.model_config["json_schema_extra"]["examples"][0],
                    }
                },
            },
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "properties": {
                        "file": {
                            "type": "string",
                            "format": "binary",
                            "description": "a JSONL recording",
                        },
                        **_component_schema(ReplayForm)["properties"],
                    },
                }
            },
        },
    }
}


class SpooledJsonResponse(Response):
    """``prefix``, the spooled bytes, ``suffix``: a reply streamed from a spool file,
    with its ``Content-Length`` (the spool is read in the thread pool and closed)."""

    media_type = "application/json"

    def __init__(self, prefix: bytes, spool, suffix: bytes) -> None:
        self.prefix, self.spool, self.suffix = prefix, spool, suffix
        spooled = spool.tell()
        spool.seek(0)
        super().__init__(None, status_code=200)
        self.headers["content-length"] = str(len(prefix) + spooled + len(suffix))

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await send({"type": "http.response.start", "status": 200, "headers": self.raw_headers})
            await send({"type": "http.response.body", "body": self.prefix, "more_body": True})
            while chunk := await run_in_threadpool(self.spool.read, _CHUNK):
                await send({"type": "http.response.body", "body": chunk, "more_body": True})
            await send({"type": "http.response.body", "body": self.suffix})
        finally:
            self.spool.close()


async def _recording(request: Request) -> tuple[str, bytes, ReplayForm | None]:
    media = media_type(request)
    if media in JSONL_TYPES:
        return "jsonl", await request.body(), None
    if media == "multipart/form-data":
        upload = await read_multipart(request, ReplayForm)
        return "multipart", upload.data, upload.fields  # type: ignore[return-value]
    if is_json(media) or not media:
        return "json", await request.body(), None
    raise unsupported_media(media, "application/json, application/x-ndjson or multipart/form-data")


async def _run(job, job_id: str, scene: Scene, include: tuple[bool, bool], spool) -> dict:
    """Run the parsed recording in its worker on the scene's prepared hand and objects,
    its results written to ``spool`` as they come (comma-separated); the summary.
    ``include``: the frames' results, and their meshes."""
    run = RunReplay(
        job_id, scene.hand, tuple(scene.objects), scene.skinning, scene.thresholds, *include
    )
    parts = job.stream(run, timeout_s=BULK_TIMEOUT_S)
    first, summary = True, {}
    async for done, value in parts:
        if done:
            summary = value
        elif value:
            await run_in_threadpool(spool.write, value if first else b"," + value)
            first = False
    return summary


@router.post(
    "/replay",
    response_model=ReplayResult,
    summary="Replay a recorded sequence",
    responses=problem_responses(400, 401, 404, 413, 415, 422, 503),
    openapi_extra=_BODY,
)
async def replay(
    request: Request,
    hands: Annotated[HandCatalog, Depends(get_hands)],
    objects: Annotated[ObjectCatalog, Depends(get_objects)],
    settings: Annotated[Settings, Depends(get_settings)],
    include_frames: Annotated[
        bool, Query(description="false: only the summary (for long recordings)")
    ] = True,
    include: Include = None,
) -> Response:
    """Per-frame results and the summary: grasp start / release events, frames valid,
    time to grasp, contacts per segment.

    Body: JSON (settings + `frames`, or a bare array of frames), a multipart JSONL
    `file`, or JSON Lines sent as `application/x-ndjson` (also `application/jsonl`):
    an optional header line with the settings (an object without `hand`), then one
    frame a line. At most CGAHAND_MAX_REPLAY_FRAMES frames (413 beyond). The replay
    runs in a bulk worker; the reply starts once the last frame is done."""
    kind, data, form = await _recording(request)
    spool = tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES)
    try:
        async with request.app.state.bulk.job() as job:
            parsed = await job.call(ParseReplay(kind, data, form, settings.max_replay_frames))
            del data
            s = parsed.settings
            try:
                scene = resolve_scene(
                    hands,
                    objects,
                    model=s.model,
                    handedness=s.handedness or parsed.handedness,
                    skinning=s.skinning,
                    thresholds=s.thresholds,
                    placements=s.objects,
                )
            except BaseException:
                await job.call(DropReplay(parsed.job))
                raise
            wanted = (include_frames, wants_mesh(include))
            summary = await _run(job, parsed.job, scene, wanted, spool)
    except BaseException:
        spool.close()
        raise
    head = json_bytes(
        {
            "model": scene.model.id,
            "handedness": scene.model.handedness,
            "skinning": scene.skinning,
            "thresholds": scene.thresholds.as_dict(),
        }
    )
    prefix = head[:-1] + (b',"frames":[' if include_frames else b',"frames":null')
    suffix = (b"]" if include_frames else b"") + b',"summary":' + json_bytes(summary) + b"}"
    return SpooledJsonResponse(prefix, spool, suffix)
