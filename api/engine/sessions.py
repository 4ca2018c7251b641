"""A session's engine as the API uses it, wherever it runs: :class:`EngineSession`.

Two implementations: :class:`LocalSession`, a :class:`service.pipeline.Session` in
this process (``CGAHAND_ENGINE_WORKERS`` = 0, made by :class:`LocalEngines`), and
:class:`api.engine.pool.RemoteSession`, a session in an engine worker (made by
:class:`api.engine.pool.EnginePool`). The session store (:mod:`api.sessions`) and
the frame handling (:mod:`api.frames`) use only this interface.

An engine session is used by one request at a time in the order they reach it: a
local one under its own lock (frames from the thread pool), a remote one because its
worker answers its requests in the order they were sent.
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Mapping, Sequence

from starlette.concurrency import run_in_threadpool

from api.problems import ApiProblem
from api.responses import json_bytes
from api.workers.pool import NoWorkers
from service.errors import NotFound
from service.pipeline import PlacedObject, Session
from service.prepared import PreparedHand
from service.thresholds import Thresholds

__all__ = [
    "EngineLost",
    "EngineSession",
    "EngineTimeout",
    "LocalEngines",
    "LocalSession",
    "result_json",
]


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


def result_json(engine: Session, frame: Mapping, extra: dict | None = None) -> bytes:
    """One frame through an engine session: the result's JSON, ``extra`` keys added."""
    result = engine.process(frame).as_dict()
    if extra:
        result.update(extra)
    return json_bytes(result)


class EngineSession(abc.ABC):
    """A session's engine (see the module notes). Engine errors (``InvalidInput``,
    ``NotFound``) come out of it as themselves; :class:`EngineLost` and
    :class:`EngineTimeout` say that the session is gone with its worker."""

    @property
    @abc.abstractmethod
    def frames(self) -> int:
        """Frames processed so far."""

    @property
    @abc.abstractmethod
    def lost(self) -> bool:
        """The session is gone with the worker that held it."""

    @abc.abstractmethod
    def process_json(self, frame: Mapping, extra: dict | None = None) -> bytes:
        """One validated frame (a plain dict), from a thread: the result's JSON with
        ``extra`` keys added."""

    @abc.abstractmethod
    async def process_json_async(self, frame: Mapping, extra: dict | None = None) -> bytes:
        """:meth:`process_json` from a coroutine, without blocking the event loop."""

    @abc.abstractmethod
    def summary(self) -> dict:
        """The session's summary (:meth:`service.pipeline.Session.summary`)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Free the engine; the session is over."""


class LocalSession(EngineSession):
    """A :class:`service.pipeline.Session` in this process, used under its own lock."""

    def __init__(self, engine: Session) -> None:
        self.engine = engine
        self._lock = threading.Lock()

    @property
    def frames(self) -> int:
        return self.engine.frames

    @property
    def lost(self) -> bool:
        return False

    def process_json(self, frame: Mapping, extra: dict | None = None) -> bytes:
        with self._lock:
            return result_json(self.engine, frame, extra)

    async def process_json_async(self, frame: Mapping, extra: dict | None = None) -> bytes:
        """The frame in the thread pool (the engine holds the GIL for most of it)."""
        return await run_in_threadpool(self.process_json, frame, extra)

    def summary(self) -> dict:
        with self._lock:
            return self.engine.summary()

    def close(self) -> None:
        pass  # nothing outside this object holds the session


class LocalEngines(NoWorkers):
    """Engine sessions in this process (``CGAHAND_ENGINE_WORKERS`` = 0): the same
    :meth:`session` as :class:`api.engine.pool.EnginePool`, no worker."""

    def session(
        self,
        hand: PreparedHand,
        objects: Sequence[PlacedObject],
        method: str,
        thresholds: Thresholds,
    ) -> LocalSession:
        """A new engine session on the prepared hand and objects."""
        return LocalSession(Session(hand, objects, method, thresholds))
