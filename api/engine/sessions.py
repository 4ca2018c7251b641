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
from typing import NamedTuple

from starlette.concurrency import run_in_threadpool

from api.problems import ApiProblem
from api.responses import json_bytes
from api.workers.pool import NoWorkers
from service.errors import NotFound
from service.pipeline import PlacedObject, Session
from service.prepared import PreparedHand
from service.results import mesh_dict
from service.thresholds import Thresholds

__all__ = [
    "EngineLost",
    "EngineSession",
    "EngineTimeout",
    "FrameJson",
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


class FrameJson(NamedTuple):
    """A frame's result as JSON bytes, and the JSON of its skinned mesh
    (:func:`service.results.mesh_dict`) when it was asked for."""

    result: bytes
    mesh: bytes | None = None

    def with_mesh(self) -> bytes:
        """The result with the mesh as its last member ``"mesh"`` (the result alone
        when there is none); ``result`` is a compact JSON object, so this is a splice."""
        if self.mesh is None:
            return self.result
        return b"".join((self.result[:-1], b',"mesh":', self.mesh, b"}"))


def result_json(
    engine: Session, frame: Mapping, extra: dict | None = None, mesh: bool = False
) -> FrameJson:
    """One frame through an engine session: the result's JSON, ``extra`` keys added,
    and its mesh's JSON when ``mesh``."""
    result = engine.process(frame)
    data = result.as_dict()
    if extra:
        data.update(extra)
    return FrameJson(json_bytes(data), json_bytes(mesh_dict(result.skin)) if mesh else None)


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
    def process_json(self, frame: Mapping, extra: dict | None = None, mesh: bool = False
                     ) -> FrameJson:  # fmt: skip
        """One validated frame (a plain dict), from a thread: the result's JSON with
        ``extra`` keys added, and the skinned mesh's when ``mesh``."""

    @abc.abstractmethod
    async def process_json_async(
        self, frame: Mapping, extra: dict | None = None, mesh: bool = False
    ) -> FrameJson:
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

    def process_json(self, frame: Mapping, extra: dict | None = None, mesh: bool = False
                     ) -> FrameJson:  # fmt: skip
        with self._lock:
            return result_json(self.engine, frame, extra, mesh)

    async def process_json_async(
        self, frame: Mapping, extra: dict | None = None, mesh: bool = False
    ) -> FrameJson:
        """The frame in the thread pool (the engine holds the GIL for most of it)."""
        return await run_in_threadpool(self.process_json, frame, extra, mesh)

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
