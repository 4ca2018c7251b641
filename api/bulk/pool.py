"""The bulk workers seen from the API: :class:`BulkPool`, or :class:`LocalBulk` in-process.

A request (:mod:`api.bulk.messages`) goes to the least busy worker; a replay's requests
all go to the same one (:meth:`BulkPool.job`: it keeps the parsed recording). A
worker that dies or stalls while it works answers the request 503 with
``Retry-After`` and is started again. With ``CGAHAND_BULK_WORKERS`` = 0 the same
handler runs in the API process's thread pool (:class:`LocalBulk`), with the same
answers and limits but without the isolation.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Any, TypeVar

from starlette.concurrency import run_in_threadpool

from api.bulk.worker import BulkHandler, bulk_main
from api.problems import ApiProblem
from api.workers.pool import NoWorkers, PooledWorkers, WorkerPool
from api.workers.process import WorkerProcess, WorkerStalled, WorkerStopped
from api.workers.protocol import Request

__all__ = ["BULK_TIMEOUT_S", "BulkJob", "BulkPool", "LocalBulk"]

T = TypeVar("T")

#: A bulk request (a parse, an upload) may make no progress for this long.
BULK_TIMEOUT_S = 300.0


def _lost(timeout: bool, retry_after_s: int) -> ApiProblem:
    what = "made no progress in time" if timeout else "stopped"
    return ApiProblem(
        503,
        f"the bulk worker {what} while working on this request and is being restarted; "
        f"retry in {retry_after_s} s",
        slug="worker-lost",
        headers={"Retry-After": str(retry_after_s)},
    )


class BulkJob:
    """Requests of one job (a replay), all to the same worker."""

    def __init__(self, pool: BulkPool, worker: WorkerProcess) -> None:
        self._pool, self._worker = pool, worker

    async def call(self, request: Request[T], *, timeout_s: float = BULK_TIMEOUT_S) -> T:
        try:
            return await self._worker.call_async(request, timeout_s=timeout_s)
        except WorkerStopped as exc:
            raise self._pool.lost_error(exc) from None

    async def stream(
        self, request: Request, *, timeout_s: float = BULK_TIMEOUT_S
    ) -> AsyncIterator[tuple[bool, Any]]:
        """``(False, part)`` for each part, then ``(True, answer)``."""
        try:
            async for item in self._worker.stream_async(request, timeout_s=timeout_s):
                yield item
        except WorkerStopped as exc:
            raise self._pool.lost_error(exc) from None


class BulkPool(PooledWorkers):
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
        super().__init__(WorkerPool(workers, bulk_main, "cgahand-bulk", timeout_s=timeout_s))

    def lost_error(self, exc: WorkerStopped) -> ApiProblem:
        return _lost(isinstance(exc, WorkerStalled), self.pool.retry_after_s)

    @contextlib.asynccontextmanager
    async def job(self) -> AsyncIterator[BulkJob]:
        """A worker (the least busy) for the requests of one job."""
        worker = self.pool.pick()
        worker.load += 1
        try:
            yield BulkJob(self, worker)
        finally:
            worker.load -= 1

    async def call(self, request: Request[T]) -> T:
        """One request to the least busy worker."""
        async with self.job() as job:
            return await job.call(request)


class _LocalJob:
    """:class:`BulkJob` for the handler in this process."""

    def __init__(self, handler: BulkHandler) -> None:
        self._handler = handler

    async def call(self, request: Request[T], *, timeout_s: float = BULK_TIMEOUT_S) -> T:
        return await run_in_threadpool(self._handler, request)

    async def stream(
        self, request: Request, *, timeout_s: float = BULK_TIMEOUT_S
    ) -> AsyncIterator[tuple[bool, Any]]:
        loop = asyncio.get_running_loop()
        parts: asyncio.Queue = asyncio.Queue()

        def emit(value: Any) -> None:
            loop.call_soon_threadsafe(parts.put_nowait, (False, value))

        task = asyncio.ensure_future(run_in_threadpool(self._handler, request, emit))
        task.add_done_callback(lambda _: loop.call_soon(parts.put_nowait, None))
        while (item := await parts.get()) is not None:
            yield item
        yield True, task.result()


class LocalBulk(NoWorkers):
    """The bulk work in this process's thread pool (``CGAHAND_BULK_WORKERS`` = 0)."""

    def __init__(self) -> None:
        self._handler = BulkHandler()

    @contextlib.asynccontextmanager
    async def job(self) -> AsyncIterator[_LocalJob]:
        yield _LocalJob(self._handler)

    async def call(self, request: Request[T]) -> T:
        return await _LocalJob(self._handler).call(request)
