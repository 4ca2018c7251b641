"""Engine worker processes: sessions spread over the machine's cores.

One uvicorn process serves the API, but a frame's engine work holds the GIL for most of
a millisecond, so one process computes one frame at a time. With
``CGAHAND_ENGINE_WORKERS`` = N > 0 the sessions' engines live in N worker processes
instead (a :class:`api.workers.WorkerPool`): a new session goes to the ready worker
with the fewest sessions and stays there (its state never moves), and each frame is
sent to it over a pipe and answered with the result's JSON, which the API sends on as
it is. Frames of different workers run in parallel; the API process only parses,
routes and relays.

What crosses the pipe: the catalogs' prepared hands and objects once per worker
(pickled; a worker keeps one while one of its sessions uses it), the session's settings
at creation, then per frame the validated frame as a plain dict one way and the
result as JSON bytes the other. What arrives is ready: a
:class:`service.prepared.PreparedHand` carries its tables (its arrays read-only
again), an object prepares its collision structures as it is unpickled
(:class:`service.objects.ObjectModel`), so a session's first frame builds and
compiles nothing. Engine errors (``InvalidInput``, ``NotFound``) come back as themselves;
anything else is logged by the worker and raised here as a ``RuntimeError``.

Faults:

- A worker that dies takes its sessions with it: they leave the session store (and
  its cap, and the ``cgahand_sessions`` gauge) at once, and their clients get 404
  (``NotFound``: the session's engine stopped; a stream closes with 4404). The worker
  is started again in the background.
- A worker that answers nothing for ``CGAHAND_ENGINE_TIMEOUT_S`` while a request waits
  (stopped, looping) is killed and started again; the frames waiting on it are
  answered 503 with ``Retry-After`` (:class:`EngineTimeout`), and its sessions are
  lost as above.
- A session is created on another worker when the one picked dies or stalls meanwhile;
  with no worker ready, creating one is a 503 (:class:`api.workers.NoWorker`), and
  ``/readyz`` says 503 too.

``CGAHAND_ENGINE_WORKERS`` = 0 keeps every engine in the API process
(:class:`service.pipeline.Session` objects, no pipe), the default on one core.
"""

from __future__ import annotations

import pickle
import queue
import threading
import uuid
import weakref
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from api.problems import ApiProblem
from api.responses import json_bytes
from api.workers import (
    NoWorker,
    WorkerPool,
    WorkerProcess,
    WorkerStalled,
    WorkerStopped,
    child_setup,
    serve,
)
from service.errors import InvalidInput, NotFound
from service.pipeline import PlacedObject, Session

__all__ = [
    "EngineHandler",
    "EngineLost",
    "EnginePool",
    "EngineTimeout",
    "RemoteSession",
    "engine_main",
    "result_json",
]

#: A model sent to a worker may take the frame timeout plus a second per this many
#: bytes of its pickle to be unpickled and prepared (a 500,000-triangle object, 95 MB,
#: takes about 3 s: a thirtyfold margin).
MODEL_BYTES_PER_S = 1e6
_LOST = "the session's engine worker stopped; start a new session"


class EngineLost(NotFound):
    """The session's engine worker stopped (or no longer has the session)."""


class EngineTimeout(ApiProblem):
    """The session's engine worker answered nothing in time; it is being restarted."""

    def __init__(self, timeout_s: float, retry_after_s: int) -> None:
        super().__init__(
            503,
            f"the session's engine worker answered nothing for {timeout_s:g} s "
            "(CGAHAND_ENGINE_TIMEOUT_S) and is being restarted; the session is lost, "
            "start a new one",
            slug="engine-timeout",
            headers={"Retry-After": str(retry_after_s)},
        )
        self.timeout_s, self.retry_after_s = timeout_s, retry_after_s

    def __reduce__(self):
        return (type(self), (self.timeout_s, self.retry_after_s))


# -- the worker process ----------------------------------------------------------------


def result_json(engine: Session, frame: Mapping, extra: dict | None = None) -> bytes:
    """One frame through an engine session: the result's JSON, ``extra`` keys added."""
    result = engine.process(frame).as_dict()
    if extra:
        result.update(extra)
    return json_bytes(result)


class EngineHandler:
    """An engine worker's state and its answer to each request (:func:`api.workers.serve`).

    Attributes
    ----------
    models : dict
        Hand and object models by the key the pool gave them.
    sessions : dict
        ``sid -> (Session, [model keys it uses])``.
    """

    def __init__(self) -> None:
        self.models: dict[str, Any] = {}
        self.sessions: dict[str, tuple[Session, list[str]]] = {}

    def __call__(self, op: str, args: tuple, emit: Callable[[Any], None] | None = None) -> Any:
        if op == "frame":
            sid, frame, extra = args
            engine = self._session(sid)
            return result_json(engine, frame, extra), engine.frames
        if op == "model":
            key, blob = args
            # a PreparedHand, or an ObjectModel (prepared as it is unpickled)
            self.models[key] = pickle.loads(blob)
            return None
        if op == "create":
            sid, hand_key, placed, method, thresholds = args
            objects = [PlacedObject(self.models[key], pose) for key, pose in placed]
            engine = Session(self.models[hand_key], objects, method, thresholds)
            self.sessions[sid] = (engine, [hand_key, *(key for key, _ in placed)])
            return None
        if op == "summary":
            return self._session(args[0]).summary()
        if op == "drop":
            self.sessions.pop(args[0], None)
            used = {key for _, keys in self.sessions.values() for key in keys}
            unused = [key for key in self.models if key not in used]
            for key in unused:
                del self.models[key]
            return unused
        raise InvalidInput(f"unknown engine request {op!r}")

    def _session(self, sid: str) -> Session:
        try:
            return self.sessions[sid][0]
        except KeyError:
            raise EngineLost(f"session {sid!r} is not on this engine worker") from None


def engine_main(conn) -> None:
    """An engine worker: compile (or load) the kernels, then answer requests."""
    from service.warmup import warm_up

    child_setup()
    warm_up()
    serve(conn, EngineHandler())


# -- the API side ------------------------------------------------------------------------


class RemoteSession:
    """The API's handle on a session living in a worker (the interface
    :class:`api.sessions.SessionEntry` uses of an engine session)."""

    def __init__(self, pool: EnginePool, worker: WorkerProcess, sid: str) -> None:
        self._pool, self._worker, self._sid = pool, worker, sid
        self.frames = 0

    @property
    def worker(self) -> WorkerProcess:
        return self._worker

    @property
    def lost(self) -> bool:
        """The worker holding the session is gone (the session with it)."""
        return not self._worker.alive

    def process_json(self, frame: Mapping, extra: dict | None = None) -> bytes:
        """The frame's result as JSON bytes, with ``extra`` keys added."""
        try:
            data, self.frames = self._worker.call("frame", self._sid, dict(frame), extra)
        except WorkerStalled:
            raise self._pool.timeout_error() from None
        except WorkerStopped:
            raise EngineLost(_LOST) from None
        return data

    async def process_json_async(self, frame: Mapping, extra: dict | None = None) -> bytes:
        """:meth:`process_json` from a coroutine, without blocking the event loop."""
        try:
            data, self.frames = await self._worker.call_async(
                "frame", self._sid, dict(frame), extra
            )
        except WorkerStalled:
            raise self._pool.timeout_error() from None
        except WorkerStopped:
            raise EngineLost(_LOST) from None
        return data

    def summary(self) -> dict:
        try:
            return self._worker.call("summary", self._sid)
        except WorkerStalled:
            raise self._pool.timeout_error() from None
        except WorkerStopped:
            raise EngineLost(_LOST) from None

    def close(self) -> None:
        """Free the session in its worker (the worker keeps models still in use)."""
        self._pool.drop(self._worker, self._sid)


class EnginePool:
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
            self._pool = WorkerPool(
                workers, engine_main, "cgahand-engine", timeout_s=timeout_s, on_lost=self._lost
            )
        except BaseException:
            self._drops.put(None)
            raise

    def __len__(self) -> int:
        return len(self._pool)

    def wait_ready(self) -> None:
        """Wait for the workers the constructor started."""
        self._pool.wait_ready()

    @property
    def workers(self) -> list[WorkerProcess]:
        return self._pool.workers

    def ready_count(self) -> int:
        """Workers that can take work now."""
        return self._pool.ready_count()

    def timeout_error(self) -> EngineTimeout:
        return EngineTimeout(self.timeout_s, self._pool.retry_after_s)

    def _lost(self, worker: WorkerProcess) -> None:
        if self.on_lost is not None:
            self.on_lost()

    def _key(self, model: object) -> str:
        with self._lock:
            key = self._keys.get(model)
            if key is None:
                key = self._keys[model] = uuid.uuid4().hex
            return key

    def _send_model(self, worker: WorkerProcess, model: object) -> str:
        key = self._key(model)
        if key not in worker.models:
            blob = pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)
            timeout = self.timeout_s + len(blob) / MODEL_BYTES_PER_S
            worker.call("model", key, blob, timeout_s=timeout)
            worker.models.add(key)
        return key

    def _create(self, worker: WorkerProcess, model, objects, method, thresholds) -> str:
        with worker.admin:
            hand_key = self._send_model(worker, model)
            placed = [(self._send_model(worker, o.model), o.pose) for o in objects]
            sid = uuid.uuid4().hex
            worker.call("create", sid, hand_key, placed, method, thresholds)
        return sid

    def session(
        self, model, objects: Sequence[PlacedObject], method: str, thresholds
    ) -> RemoteSession:
        """A new engine session on the least loaded ready worker; on another one when
        that worker dies or stalls meanwhile (503 :class:`api.workers.NoWorker` when
        none is ready)."""
        for _ in range(len(self._pool) + 1):
            with self._lock:
                worker = self._pool.pick()
                worker.load += 1
            try:
                sid = self._create(worker, model, objects, method, thresholds)
            except WorkerStopped:
                with self._lock:
                    worker.load -= 1
                continue  # that worker is being replaced: the next ready one
            except BaseException:
                with self._lock:
                    worker.load -= 1
                raise
            return RemoteSession(self, worker, sid)
        raise NoWorker(self._pool.what, self._pool.retry_after_s)  # every attempt lost one

    def drop(self, worker: WorkerProcess, sid: str) -> None:
        """Free a session in its worker, soon (the caller may hold the store's lock)."""
        with self._lock:
            worker.load -= 1
        if worker.alive:
            self._drops.put((worker, sid))

    def _drop_loop(self) -> None:
        while (item := self._drops.get()) is not None:
            worker, sid = item
            with worker.admin:
                try:
                    unused = worker.call("drop", sid)
                except WorkerStopped:  # the worker is gone, and the session with it
                    continue
                worker.models.difference_update(unused)

    def close(self) -> None:
        """Stop every worker."""
        self._drops.put(None)
        self._dropper.join(timeout=10)
        self._pool.close()
