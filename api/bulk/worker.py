"""A bulk worker process, and the answer to each bulk request wherever it runs.

:func:`bulk_main` is the process (a lower CPU priority, ``nice`` 10, so that the engine
workers' frames come first; kernels ready; then :func:`api.workers.protocol.serve`);
:class:`BulkHandler` answers the requests of :mod:`api.bulk.messages`, in a worker or,
with ``CGAHAND_BULK_WORKERS`` = 0, in the API process's thread pool
(:class:`api.bulk.pool.LocalBulk`).
"""

from __future__ import annotations

import collections
import time
import uuid
from typing import Any

from api.bulk.messages import (
    DropReplay,
    HandFromFile,
    ObjectFromFile,
    ObjectFromJson,
    ParsedReplay,
    ParseReplay,
    RunReplay,
    ValidateBody,
)
from api.frames import replay_results
from api.replay_input import ReplayInput, parse_replay
from api.responses import json_bytes
from api.schemas.frames import frames_handedness
from api.schemas.objects import ObjectCreate
from api.validation import validated
from api.workers.protocol import Emit, Handler, child_setup, serve
from service.errors import InvalidInput
from service.hand import HandModel, load_gltf
from service.objects import ObjectModel, from_file, from_mesh, from_primitive
from service.pipeline import Session

__all__ = ["PART_BYTES", "PART_INTERVAL_S", "BulkHandler", "build_object", "bulk_main"]

#: A replay sends a part at least this often (or once it has this many bytes).
PART_INTERVAL_S = 0.25
PART_BYTES = 64 * 1024
_MAX_JOBS = 4  # parsed recordings a worker keeps waiting for their run


def build_object(upload: ObjectCreate, max_triangles: int, object_id: str) -> ObjectModel:
    """The object of a validated JSON upload (a mesh or a primitive)."""
    if upload.mesh is not None:
        return from_mesh(
            upload.mesh.vertices,
            upload.mesh.faces,
            name=upload.name or "mesh",
            friction=upload.friction,
            max_triangles=max_triangles,
            object_id=object_id,
        )
    return from_primitive(
        upload.primitive.model_dump(),
        name=upload.name,
        friction=upload.friction,
        object_id=object_id,
    )


class BulkHandler(Handler):
    """A bulk worker's state (parsed recordings waiting for their run) and its answer to
    each request (see the module notes)."""

    def __init__(self) -> None:
        self.jobs: collections.OrderedDict[str, ReplayInput] = collections.OrderedDict()
        super().__init__(
            {
                ValidateBody: self.validate,
                ObjectFromJson: self.object_json,
                ObjectFromFile: self.object_file,
                HandFromFile: self.hand_file,
                ParseReplay: self.parse,
                RunReplay: self.run,
                DropReplay: self.drop,
            }
        )

    def validate(self, request: ValidateBody, emit: Emit) -> Any:
        return validated(request.model, request.data, request.prefix)

    def object_json(self, request: ObjectFromJson, emit: Emit) -> ObjectModel:
        upload = validated(ObjectCreate, request.body, ("body",))
        return build_object(upload, request.max_triangles, request.object_id)

    def object_file(self, request: ObjectFromFile, emit: Emit) -> ObjectModel:
        return from_file(
            request.data, request.kind, name=request.name, friction=request.friction,
            max_triangles=request.max_triangles, object_id=request.object_id,
        )  # fmt: skip

    def hand_file(self, request: HandFromFile, emit: Emit) -> HandModel:
        return load_gltf(request.data, request.handedness, name=request.name, id=request.hand_id)

    def parse(self, request: ParseReplay, emit: Emit) -> ParsedReplay:
        recording = parse_replay(request.kind, request.data, request.form, request.limit)
        job = uuid.uuid4().hex
        self.jobs[job] = recording
        while len(self.jobs) > _MAX_JOBS:
            self.jobs.popitem(last=False)
        handedness = frames_handedness(recording.frames)
        return ParsedReplay(job, recording.settings, handedness, len(recording.frames))

    def run(self, request: RunReplay, emit: Emit) -> dict:
        recording = self.jobs.pop(request.job, None)
        if recording is None:
            raise InvalidInput("the parsed recording is gone (the worker restarted); send it again")
        session = Session(request.hand, request.objects, request.method, request.thresholds)
        batch: list[bytes] = []
        size, sent = 0, time.monotonic()
        for result in replay_results(session, recording):
            if request.include_frames:
                batch.append(json_bytes(result.as_dict(request.include_mesh)))
                size += len(batch[-1])
            now = time.monotonic()
            if size >= PART_BYTES or now - sent >= PART_INTERVAL_S:
                emit(b",".join(batch))  # an empty part still says the worker is alive
                batch, size, sent = [], 0, now
        if batch:
            emit(b",".join(batch))
        return session.summary()

    def drop(self, request: DropReplay, emit: Emit) -> None:
        self.jobs.pop(request.job, None)


def bulk_main(conn) -> None:
    """A bulk worker: at a lower CPU priority, kernels ready, then answer requests."""
    from service.warmup import warm_up

    child_setup(nice=10)
    warm_up()
    serve(conn, BulkHandler())
