"""An engine worker process: its models, its sessions, and its answer to each request.

:func:`engine_main` is the process (kernels compiled or loaded, then
:func:`api.workers.protocol.serve`); :class:`EngineHandler` answers the requests of
:mod:`api.engine.messages`. Models arrive ready (a prepared hand and an object each
prepare themselves again as they are unpickled, as they were in the API process), so
a session's first frame builds and compiles nothing; a model is dropped once no
session of the worker uses it.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from typing import Any

from api.engine.messages import (
    AddModel,
    CreateSession,
    DropSession,
    FrameReply,
    GetSummary,
    RunFrame,
)
from api.engine.sessions import EngineLost, result_json
from api.workers.protocol import Emit, Handler, child_setup, serve
from service.pipeline import PlacedObject, Session

__all__ = ["EngineHandler", "WorkerSession", "engine_main"]


@dataclass(frozen=True)
class WorkerSession:
    """A session in the worker and the keys of the models it uses."""

    engine: Session
    models: tuple[str, ...]


class EngineHandler(Handler):
    """An engine worker's state and its answer to each request (see the module notes).

    Attributes
    ----------
    models : dict
        Prepared hands and objects by the key the pool gave them.
    sessions : dict
        :class:`WorkerSession` by session id.
    """

    def __init__(self) -> None:
        self.models: dict[str, Any] = {}
        self.sessions: dict[str, WorkerSession] = {}
        super().__init__(
            {
                AddModel: self.add_model,
                CreateSession: self.create,
                RunFrame: self.frame,
                GetSummary: self.summary,
                DropSession: self.drop,
            }
        )

    def add_model(self, request: AddModel, emit: Emit) -> None:
        # a PreparedHand or an ObjectModel: each prepares itself as it is unpickled
        self.models[request.key] = pickle.loads(request.blob)

    def create(self, request: CreateSession, emit: Emit) -> None:
        objects = [PlacedObject(self.models[key], pose) for key, pose in request.objects]
        engine = Session(self.models[request.hand], objects, request.method, request.thresholds)
        keys = (request.hand, *(key for key, _ in request.objects))
        self.sessions[request.session] = WorkerSession(engine, keys)

    def frame(self, request: RunFrame, emit: Emit) -> FrameReply:
        engine = self._engine(request.session)
        return FrameReply(result_json(engine, request.frame, request.extra), engine.frames)

    def summary(self, request: GetSummary, emit: Emit) -> dict:
        return self._engine(request.session).summary()

    def drop(self, request: DropSession, emit: Emit) -> list[str]:
        self.sessions.pop(request.session, None)
        used = {key for session in self.sessions.values() for key in session.models}
        unused = [key for key in self.models if key not in used]
        for key in unused:
            del self.models[key]
        return unused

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
