"""An engine worker process: its models, its sessions, and its answer to each request.

:func:`engine_main` is the process (kernels compiled or loaded, then
:func:`api.workers.protocol.serve`); :class:`EngineHandler` answers the requests of
:mod:`api.engine.messages`. Models arrive ready (a prepared hand and an object each
prepare themselves again as they are unpickled, as they were in the API process), so
a session's first frame builds and compiles nothing.

A model no session uses any more is kept for the next session (preparing a hand
again costs about 25 ms), the least recently used dropped first beyond
:data:`KEEP_UNUSED_BYTES` of their pickles; one the API freed (a hand or object
deleted) is dropped as soon as no session uses it.
"""

from __future__ import annotations

import pickle
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

from api.engine.messages import (
    AddModel,
    CreateSession,
    DropModel,
    DropSession,
    FrameReply,
    GetSummary,
    RunFrame,
)
from api.engine.sessions import EngineLost, result_json
from api.workers.protocol import Emit, Handler, child_setup, serve
from service.pipeline import PlacedObject, Session

__all__ = ["KEEP_UNUSED_BYTES", "EngineHandler", "WorkerSession", "engine_main"]

#: How much of models no session uses a worker keeps (by the size of their pickles).
KEEP_UNUSED_BYTES = 256 * 2**20


@dataclass(frozen=True)
class WorkerSession:
    """A session in the worker and the keys of the models it uses."""

    engine: Session
    models: tuple[str, ...]


class EngineHandler(Handler):
    """An engine worker's state and its answer to each request (see the module notes).

    Parameters
    ----------
    keep_unused_bytes : int
        Models no session uses are kept up to this size of their pickles.

    Attributes
    ----------
    models : dict
        Prepared hands and objects by the key the pool gave them.
    sessions : dict
        :class:`WorkerSession` by session id.
    """

    def __init__(self, keep_unused_bytes: int = KEEP_UNUSED_BYTES) -> None:
        self.models: dict[str, Any] = {}
        self.sessions: dict[str, WorkerSession] = {}
        self.keep_unused_bytes = keep_unused_bytes
        self._sizes: dict[str, int] = {}  # each model's pickle size
        self._unused: OrderedDict[str, None] = OrderedDict()  # least recently used first
        self._freed: set[str] = set()  # freed by the API, still used by a session
        super().__init__(
            {
                AddModel: self.add_model,
                CreateSession: self.create,
                RunFrame: self.frame,
                GetSummary: self.summary,
                DropSession: self.drop,
                DropModel: self.drop_model,
            }
        )

    def add_model(self, request: AddModel, emit: Emit) -> None:
        # a PreparedHand or an ObjectModel: each prepares itself as it is unpickled
        self.models[request.key] = pickle.loads(request.blob)
        self._sizes[request.key] = len(request.blob)
        self._unused[request.key] = None  # until a session uses it

    def create(self, request: CreateSession, emit: Emit) -> None:
        objects = [PlacedObject(self.models[key], pose) for key, pose in request.objects]
        engine = Session(self.models[request.hand], objects, request.method, request.thresholds)
        keys = (request.hand, *(key for key, _ in request.objects))
        self.sessions[request.session] = WorkerSession(engine, keys)
        for key in keys:
            self._unused.pop(key, None)

    def frame(self, request: RunFrame, emit: Emit) -> FrameReply:
        engine = self._engine(request.session)
        reply = result_json(engine, request.frame, request.extra, request.mesh)
        return FrameReply(reply, engine.frames)

    def summary(self, request: GetSummary, emit: Emit) -> dict:
        return self._engine(request.session).summary()

    def drop(self, request: DropSession, emit: Emit) -> list[str]:
        session = self.sessions.pop(request.session, None)
        if session is None:
            return []
        used = {key for other in self.sessions.values() for key in other.models}
        dropped = []
        for key in dict.fromkeys(session.models):
            if key not in used:
                self._unused[key] = None
                self._unused.move_to_end(key)
                if key in self._freed:
                    dropped.append(self._forget(key))
        total = sum(self._sizes[key] for key in self._unused)
        while total > self.keep_unused_bytes:
            key = next(iter(self._unused))
            total -= self._sizes[key]
            dropped.append(self._forget(key))
        return dropped

    def drop_model(self, request: DropModel, emit: Emit) -> list[str]:
        if request.key in self._unused:
            return [self._forget(request.key)]
        if request.key in self.models:
            self._freed.add(request.key)  # dropped when its last session ends
        return []

    def _forget(self, key: str) -> str:
        del self.models[key], self._sizes[key], self._unused[key]
        self._freed.discard(key)
        return key

    def _engine(self, sid: str) -> Session:
        try:
            return self.sessions[sid].engine
        except KeyError:
            raise EngineLost(f"session {sid!r} is not on this engine worker") from None


def engine_main(conn) -> None:
    """An engine worker: compile (or load) the kernels, then answer requests."""
    from service.warmup import warm_up

    child_setup()
    warm_up()
    serve(conn, EngineHandler())
