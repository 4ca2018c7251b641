"""Engine worker processes, seen from the API: :class:`EnginePool` and its sessions.

A new session goes to the ready worker with the fewest sessions and stays there (its
state never moves); each of its frames is sent to that worker and answered with the
result's JSON, which the API sends on as it is (:class:`RemoteSession`). The catalogs'
prepared hands and objects are sent once per worker (:class:`~api.engine.messages.AddModel`,
keyed by the pool); the worker keeps them for its next sessions (within a budget,
:data:`api.engine.worker.KEEP_UNUSED_BYTES`) until the API frees them (a hand or object
deleted: :class:`~api.engine.messages.DropModel`, sent when the model is collected).

Faults:

- A worker that dies takes its sessions with it: ``on_lost`` runs (the session store
  drops them at once, :meth:`api.sessions.SessionStore.discard_lost`) and their
  clients get 404 (:class:`~api.engine.sessions.EngineLost`). The worker is started
  again in the background.
- A worker that answers nothing for ``CGAHAND_ENGINE_TIMEOUT_S`` while a request waits
  (stopped, looping) is killed and started again; the frames waiting on it are
  answered 503 with ``Retry-After`` (:class:`~api.engine.sessions.EngineTimeout`), and
  its sessions are lost as above.
- A session is created on another worker when the one picked dies or stalls meanwhile;
  with no worker ready, creating one is a 503 (:class:`api.workers.pool.NoWorker`).
"""

from __future__ import annotations

import contextlib
import pickle
import queue
import threading
import uuid
import weakref
from collections.abc import Callable, Iterator, Mapping, Sequence

from api.engine.messages import (
    AddModel,
    CreateSession,
    DropModel,
    DropSession,
    GetSummary,
    RunFrame,
)
from api.engine.sessions import (
    EngineLost,
    EngineSession,
    EngineTimeout,
    FrameJson,
    LocalEngines,
)
from api.engine.worker import engine_main
from api.workers.pool import NoWorker, PooledWorkers, WorkerPool
from api.workers.process import WorkerProcess, WorkerStalled, WorkerStopped
from service.objects import ObjectModel
from service.pipeline import PlacedObject
from service.prepared import PreparedHand
from service.thresholds import Thresholds

__all__ = ["MODEL_BYTES_PER_S", "EnginePool", "Engines", "RemoteSession"]

#: A model sent to a worker may take the frame timeout plus a second per this many
#: bytes of its pickle to be unpickled and prepared (a 500,000-triangle object, 95 MB,
#: takes about 3 s: a thirtyfold margin).
MODEL_BYTES_PER_S = 1e6
_LOST = "the session's engine worker stopped; start a new session"


class RemoteSession(EngineSession):
    """A session living in an engine worker (:class:`api.engine.sessions.EngineSession`)."""

    def __init__(self, pool: EnginePool, worker: WorkerProcess, sid: str) -> None:
        self._pool, self._worker, self._sid = pool, worker, sid
        self._frames = 0

    @property
    def worker(self) -> WorkerProcess:
        return self._worker

    @property
    def frames(self) -> int:
        return self._frames

    @property
    def lost(self) -> bool:
        """The worker holding the session is gone (the session with it)."""
        return not self._worker.alive

    @contextlib.contextmanager
    def _answers(self) -> Iterator[None]:
        try:
            yield
        except WorkerStalled:
            raise self._pool.timeout_error() from None
        except WorkerStopped:
            raise EngineLost(_LOST) from None

    def process_json(self, frame: Mapping, extra: dict | None = None, mesh: bool = False
                     ) -> FrameJson:  # fmt: skip
        with self._answers():
            reply = self._worker.call(RunFrame(self._sid, dict(frame), extra, mesh))
        self._frames = reply.frames
        return reply.json

    async def process_json_async(
        self, frame: Mapping, extra: dict | None = None, mesh: bool = False
    ) -> FrameJson:
        """The frame awaited on the event loop (no lock: the worker runs its requests
        one at a time, in the order they were sent)."""
        with self._answers():
            reply = await self._worker.call_async(RunFrame(self._sid, dict(frame), extra, mesh))
        self._frames = reply.frames
        return reply.json

    def summary(self) -> dict:
        with self._answers():
            return self._worker.call(GetSummary(self._sid))

    def close(self) -> None:
        """Free the session in its worker (the worker keeps models still in use)."""
        if not self.lost:
            self._pool.drop(self._worker, self._sid)


class EnginePool(PooledWorkers):
    """``workers`` engine processes (see the module notes), started by the constructor
    (:meth:`wait_ready` waits for them).

    Parameters
    ----------
    workers : int
        Number of processes, >= 1.
    timeout_s : float
        ``CGAHAND_ENGINE_TIMEOUT_S``: a frame waiting longer than this on a worker that
        answers nothing gets a 503 and the worker is restarted.
    on_lost : callable, optional
        Called with no argument when a worker died (its sessions are lost): the
        session store drops them (:meth:`api.sessions.SessionStore.discard_lost`).
    """

    def __init__(
        self, workers: int, *, timeout_s: float = 10.0, on_lost: Callable[[], None] | None = None
    ) -> None:
        if workers < 1:
            raise ValueError(f"expected at least one engine worker, got {workers}")
        self.timeout_s = float(timeout_s)
        self.on_lost = on_lost
        self._lock = threading.Lock()
        self._keys: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._drops: queue.SimpleQueue = queue.SimpleQueue()
        self._dropper = threading.Thread(target=self._drop_loop, name="cgahand-drops", daemon=True)
        self._dropper.start()
        try:
            pool = WorkerPool(
                workers, engine_main, "cgahand-engine", timeout_s=timeout_s, on_lost=self._lost
            )
        except BaseException:
            self._drops.put(None)
            raise
        super().__init__(pool)

    def timeout_error(self) -> EngineTimeout:
        return EngineTimeout(self.timeout_s, self.pool.retry_after_s)

    def _lost(self, worker: WorkerProcess) -> None:
        if self.on_lost is not None:
            self.on_lost()

    def _key(self, model: PreparedHand | ObjectModel) -> str:
        with self._lock:
            key = self._keys.get(model)
            if key is None:
                key = self._keys[model] = uuid.uuid4().hex
                # the API freed it (deleted, its sessions gone): the workers drop it too
                weakref.finalize(model, self._drops.put, ("model", key)).atexit = False
            return key

    def _send_model(self, worker: WorkerProcess, model: PreparedHand | ObjectModel) -> str:
        key = self._key(model)
        if key not in worker.models:
            blob = pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)
            timeout = self.timeout_s + len(blob) / MODEL_BYTES_PER_S
            worker.call(AddModel(key, blob), timeout_s=timeout)
            worker.models.add(key)
        return key

    def _create(self, worker: WorkerProcess, hand, objects, method, thresholds) -> str:
        with worker.admin:
            hand_key = self._send_model(worker, hand)
            placed = tuple((self._send_model(worker, o.model), o.pose) for o in objects)
            sid = uuid.uuid4().hex
            worker.call(CreateSession(sid, hand_key, placed, method, thresholds))
        return sid

    def session(
        self,
        hand: PreparedHand,
        objects: Sequence[PlacedObject],
        method: str,
        thresholds: Thresholds,
    ) -> RemoteSession:
        """A new engine session on the least loaded ready worker; on another one when
        that worker dies or stalls meanwhile (503 :class:`api.workers.pool.NoWorker`
        when none is ready)."""
        for _ in range(len(self.pool) + 1):
            with self._lock:
                worker = self.pool.pick()
                worker.load += 1
            try:
                sid = self._create(worker, hand, objects, method, thresholds)
            except WorkerStopped:
                with self._lock:
                    worker.load -= 1
                continue  # that worker is being replaced: the next ready one
            except BaseException:
                with self._lock:
                    worker.load -= 1
                raise
            return RemoteSession(self, worker, sid)
        raise NoWorker(self.pool.what, self.pool.retry_after_s)  # every attempt lost one

    def drop(self, worker: WorkerProcess, sid: str) -> None:
        """Free a session in its worker, soon (the caller may hold the store's lock)."""
        with self._lock:
            worker.load -= 1
        if worker.alive:
            self._drops.put(("session", worker, sid))

    def _drop_loop(self) -> None:
        while (item := self._drops.get()) is not None:
            if item[0] == "session":
                self._tell(item[1], DropSession(item[2]))
            else:  # a model the API freed: every worker holding it
                for worker in list(self.pool.workers):
                    if item[1] in worker.models:
                        self._tell(worker, DropModel(item[1]))

    @staticmethod
    def _tell(worker: WorkerProcess, request: DropSession | DropModel) -> None:
        with worker.admin:
            try:
                dropped = worker.call(request)
            except (WorkerStopped, WorkerStalled):  # gone (or going), its models with it
                return
            worker.models.difference_update(dropped)

    def close(self) -> None:
        """Stop every worker."""
        self._drops.put(None)
        self._dropper.join(timeout=10)
        super().close()


Engines = EnginePool | LocalEngines
"""What makes the sessions' engines (``app.state.engines``): both have
``session(hand, objects, method, thresholds)`` and the members of a pool."""
