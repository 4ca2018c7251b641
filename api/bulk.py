"""Bulk work off the API process: large bodies, uploads and replays.

What would hold the API process's GIL (and its event loop) for long, or grow its memory
by many times a body, runs in ``CGAHAND_BULK_WORKERS`` worker processes (default 1;
:class:`api.workers.WorkerPool`, at a lower CPU priority, ``nice`` 10, so that the
engine workers' frames come first):

``validate``
    a JSON body over :data:`api.bodies.INLINE_BYTES` validated against its schema; the
    validated model comes back (a valid frame or session body is small);
``object_json``, ``object_file``
    an object upload, from its JSON body or its file's bytes to the
    :class:`~service.objects.ObjectModel` (cleaned, its sphere tree built; it prepares
    its collision structures again as it is unpickled here);
``hand_file``
    a glTF/GLB hand upload to its :class:`~service.prepared.PreparedHand` (imported
    and prepared here, so that the API process only stores it);
``replay_parse``, ``replay_run``, ``replay_drop``
    a replay: the recording parsed and kept in the worker (its settings come back, so
    that the API resolves the hand and the objects), then run there, the results sent
    back in parts as they are computed (:mod:`api.routers.replay`).

With ``CGAHAND_BULK_WORKERS`` = 0 the same work runs in the API process's thread pool
(:class:`LocalBulk`), with the same answers and limits but without the isolation.
A worker that dies or stalls while it works answers the request 503 with
``Retry-After`` and is started again.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import time
import uuid
from collections.abc import AsyncIterator, Callable
from typing import Any

from starlette.concurrency import run_in_threadpool

from api.bodies import validated
from api.problems import ApiProblem
from api.replay_input import ReplayForm, ReplayInput, parse_replay
from api.responses import json_bytes
from api.schemas.frames import frames_handedness
from api.schemas.objects import ObjectCreate
from api.workers import (
    WorkerPool,
    WorkerProcess,
    WorkerStalled,
    WorkerStopped,
    child_setup,
    serve,
)
from service.errors import InvalidInput, NotFound
from service.hand import load_gltf
from service.objects import ObjectModel, from_file, from_mesh, from_primitive
from service.pipeline import PlacedObject, Session
from service.prepared import PreparedHand, prepare_hand

__all__ = ["BULK_TIMEOUT_S", "BulkHandler", "BulkPool", "LocalBulk", "bulk_main"]

#: A bulk request (a parse, an upload) may make no progress for this long.
BULK_TIMEOUT_S = 300.0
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


class BulkHandler:
    """A bulk worker's state (parsed recordings waiting for their run) and its answer to
    each request (:func:`api.workers.serve`)."""

    def __init__(self) -> None:
        self.jobs: collections.OrderedDict[str, ReplayInput] = collections.OrderedDict()

    def __call__(self, op: str, args: tuple, emit: Callable[[Any], None]) -> Any:
        if op == "validate":
            model, data, prefix = args
            return validated(model, data, prefix)
        if op == "object_json":
            body, max_triangles, object_id = args
            return build_object(validated(ObjectCreate, body, ("body",)), max_triangles, object_id)
        if op == "object_file":
            data, kind, name, friction, max_triangles, object_id = args
            return from_file(
                data, kind, name=name, friction=friction, max_triangles=max_triangles,
                object_id=object_id,
            )  # fmt: skip
        if op == "hand_file":
            data, handedness, name, hand_id = args
            return prepare_hand(load_gltf(data, handedness, name=name, id=hand_id))
        if op == "replay_parse":
            return self._parse(*args)
        if op == "replay_run":
            return self._run(*args, emit=emit)
        if op == "replay_drop":
            self.jobs.pop(args[0], None)
            return None
        raise InvalidInput(f"unknown bulk request {op!r}")

    def _parse(self, kind: str, data: bytes, form: ReplayForm | None, limit: int) -> dict:
        recording = parse_replay(kind, data, form, limit)
        job = uuid.uuid4().hex
        self.jobs[job] = recording
        while len(self.jobs) > _MAX_JOBS:
            self.jobs.popitem(last=False)
        return {
            "job": job,
            "settings": recording.settings,
            "handedness": frames_handedness(recording.frames),
            "frames": len(recording.frames),
        }

    def _run(
        self,
        job: str,
        hand: PreparedHand,
        objects: list[PlacedObject],
        method: str,
        thresholds,
        include_frames: bool,
        *,
        emit: Callable[[Any], None],
    ) -> dict:
        recording = self.jobs.pop(job, None)
        if recording is None:
            raise InvalidInput("the parsed recording is gone (the worker restarted); send it again")
        session = Session(hand, objects, method, thresholds)
        batch: list[bytes] = []
        size, sent = 0, time.monotonic()
        for i, frame in enumerate(recording.frames):
            try:
                result = session.process(frame.engine_frame())
            except (InvalidInput, NotFound) as exc:
                raise InvalidInput(f"{recording.where(i)}: {exc}") from None
            if include_frames:
                batch.append(json_bytes(result.as_dict()))
                size += len(batch[-1])
            now = time.monotonic()
            if size >= PART_BYTES or now - sent >= PART_INTERVAL_S:
                emit(b",".join(batch))  # an empty part still says the worker is alive
                batch, size, sent = [], 0, now
        if batch:
            emit(b",".join(batch))
        return session.summary()


def bulk_main(conn) -> None:
    """A bulk worker: at a lower CPU priority, kernels ready, then answer requests."""
    from service.warmup import warm_up

    child_setup(nice=10)
    warm_up()
    serve(conn, BulkHandler())


# -- the API side ------------------------------------------------------------------------


def _lost(timeout: bool, retry_after_s: int) -> ApiProblem:
    what = "made no progress in time" if timeout else "stopped"
    return ApiProblem(
        503,
        f"the bulk worker {what} while working on this request and is being restarted; "
        f"retry in {retry_after_s} s",
        slug="worker-lost",
        headers={"Retry-After": str(retry_after_s)},
    )


class _Job:
    """Requests of one replay, all to the same worker (it keeps the parsed recording)."""

    def __init__(self, pool: BulkPool, worker: WorkerProcess) -> None:
        self._pool, self._worker = pool, worker

    async def call(self, op: str, *args: Any, timeout_s: float = BULK_TIMEOUT_S) -> Any:
        try:
            return await self._worker.call_async(op, *args, timeout_s=timeout_s)
        except WorkerStopped as exc:
            raise self._pool.lost_error(exc) from None

    async def stream(
        self, op: str, *args: Any, timeout_s: float = BULK_TIMEOUT_S
    ) -> AsyncIterator[tuple[bool, Any]]:
        try:
            async for item in self._worker.stream_async(op, *args, timeout_s=timeout_s):
                yield item
        except WorkerStopped as exc:
            raise self._pool.lost_error(exc) from None


class BulkPool:
    """``workers`` bulk processes (see the module notes).

    Parameters
    ----------
    workers : int
        >= 1.
    timeout_s : float
        How long an idle worker may take to answer a ping (``CGAHAND_ENGINE_TIMEOUT_S``);
        a request may make no progress for :data:`BULK_TIMEOUT_S`.
    """

    def __init__(self, workers: int, *, timeout_s: float = 10.0) -> None:
        self._pool = WorkerPool(workers, bulk_main, "cgahand-bulk", timeout_s=timeout_s)

    def __len__(self) -> int:
        return len(self._pool)

    def wait_ready(self) -> None:
        """Wait for the workers the constructor started."""
        self._pool.wait_ready()

    @property
    def workers(self) -> list[WorkerProcess]:
        return self._pool.workers

    def ready_count(self) -> int:
        return self._pool.ready_count()

    def lost_error(self, exc: WorkerStopped) -> ApiProblem:
        return _lost(isinstance(exc, WorkerStalled), self._pool.retry_after_s)

    @contextlib.asynccontextmanager
    async def job(self) -> AsyncIterator[_Job]:
        """A worker (the least busy) for the requests of one job."""
        worker = self._pool.pick()
        worker.load += 1
        try:
            yield _Job(self, worker)
        finally:
            worker.load -= 1

    async def call(self, op: str, *args: Any) -> Any:
        """One request to the least busy worker."""
        async with self.job() as job:
            return await job.call(op, *args)

    def close(self) -> None:
        self._pool.close()


class _LocalJob:
    def __init__(self, handler: BulkHandler) -> None:
        self._handler = handler

    async def call(self, op: str, *args: Any, timeout_s: float = BULK_TIMEOUT_S) -> Any:
        return await run_in_threadpool(self._handler, op, args, _no_parts)

    async def stream(
        self, op: str, *args: Any, timeout_s: float = BULK_TIMEOUT_S
    ) -> AsyncIterator[tuple[bool, Any]]:
        loop = asyncio.get_running_loop()
        parts: asyncio.Queue = asyncio.Queue()

        def emit(value: Any) -> None:
            loop.call_soon_threadsafe(parts.put_nowait, (False, value))

        task = asyncio.ensure_future(run_in_threadpool(self._handler, op, args, emit))
        task.add_done_callback(lambda _: loop.call_soon(parts.put_nowait, None))
        while (item := await parts.get()) is not None:
            yield item
        yield True, task.result()


def _no_parts(value: Any) -> None:
    raise RuntimeError("this bulk request does not stream")


class LocalBulk:
    """The bulk work in this process's thread pool (``CGAHAND_BULK_WORKERS`` = 0)."""

    def __init__(self) -> None:
        self._handler = BulkHandler()

    def __len__(self) -> int:
        return 0

    def wait_ready(self) -> None:
        pass

    def ready_count(self) -> int:
        return 0

    @contextlib.asynccontextmanager
    async def job(self) -> AsyncIterator[_LocalJob]:
        yield _LocalJob(self._handler)

    async def call(self, op: str, *args: Any) -> Any:
        return await _LocalJob(self._handler).call(op, *args)

    def close(self) -> None:
        pass
