"""The in-memory session store (``app.state.sessions``).

A session is an engine session (:class:`api.engine.sessions.EngineSession`) plus what
the API reports about it. Behaviour:

- **TTL, sliding.** A session lives ``CGAHAND_SESSION_TTL_S`` seconds after its last
  frame (HTTP or WebSocket); creating it or opening its stream counts as use, reading
  it (``GET``) does not. An expired session is gone: every route answers 404
  ``session 'x' is unknown or expired``. Expired sessions are dropped lazily, on the
  next create, lookup or count (the ``cgahand_sessions`` gauge counts live ones).
- **Cap.** At most ``CGAHAND_MAX_SESSIONS`` live sessions; creating one more is a 503
  problem (``urn:cgahand:problem:too-many-sessions``) with ``Retry-After`` set to the
  seconds until the oldest idle session expires. A full store is a capacity limit of
  this replica, not a fault of the request, hence 503 rather than 409.
- **Engines.** A session's engine lives in this process or in an engine worker
  (``CGAHAND_ENGINE_WORKERS``, :mod:`api.engine`); the entry uses it through the one
  interface and closing an entry frees it. When a worker dies its sessions leave the
  store at once (:meth:`SessionStore.discard_lost`, also done on every create and
  count), so they no longer hold a place under the cap; for a TTL afterwards their ids
  answer 404 "the session's engine worker stopped".
- **Order.** Frames of one session are processed one at a time in the order they reach
  it (HTTP requests in the thread pool, a WebSocket's frames one in flight): an engine
  session in this process holds its own lock, an engine worker runs its requests in
  the order they were sent. The store's own lock guards only the dict, never engine
  work.

The store is per API process (its engine workers included). Behind several replicas
the sessions live in Redis instead (``CGAHAND_REDIS_URL``,
:class:`api.shared_sessions.RedisSessionStore`, the same interface): a session's state
is one value (:attr:`service.pipeline.Session.state`) that another process resumes
(``docs/ARCHITECTURE.md``, "Where state lives").
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime

from api.engine.sessions import EngineLost, EngineSession, FrameJson
from api.problems import ApiProblem
from service.errors import NotFound

__all__ = ["SessionEntry", "SessionStore", "iso_time", "unknown_session"]


def iso_time(epoch_s: float) -> str:
    """``2026-01-31T12:00:00.123Z`` for a Unix time."""
    return datetime.fromtimestamp(epoch_s, UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def unknown_session(session_id: str) -> NotFound:
    return NotFound(f"session {session_id!r} is unknown or expired")


@dataclass
class SessionEntry:
    """One live session: the engine state, its settings and its lifetime."""

    id: str
    engine: EngineSession
    model_id: str
    handedness: str
    skinning: str
    thresholds: dict[str, bool | int | float]
    objects: list[dict]
    created_at: float  # Unix time
    ttl_s: float
    expires_mono: float  # monotonic deadline
    clock: Callable[[], float] = field(repr=False, default=time.monotonic)

    def touch(self) -> None:
        """Push the deadline back to ``ttl_s`` from now."""
        self.expires_mono = self.clock() + self.ttl_s

    def expired(self, now: float | None = None) -> bool:
        return (self.clock() if now is None else now) >= self.expires_mono

    @property
    def expires_at(self) -> float:
        """The deadline as a Unix time."""
        return time.time() + (self.expires_mono - self.clock())

    @property
    def frames(self) -> int:
        return self.engine.frames

    def process_json(self, frame: Mapping, extra: dict | None = None, mesh: bool = False
                     ) -> FrameJson:  # fmt: skip
        """Run one frame (a plain dict) through the engine session, from a thread: the
        result's JSON, with ``extra`` keys added, and the skinned mesh's when ``mesh``.
        A frame is a use (:meth:`touch`)."""
        data = self.engine.process_json(frame, extra, mesh)
        self.touch()
        return data

    async def process_json_async(
        self, frame: Mapping, extra: dict | None = None, mesh: bool = False
    ) -> FrameJson:
        """:meth:`process_json` from a coroutine, without blocking the event loop."""
        data = await self.engine.process_json_async(frame, extra, mesh)
        self.touch()
        return data

    @property
    def lost(self) -> bool:
        """The engine worker holding the session died (the session with it)."""
        return self.engine.lost

    def close(self) -> None:
        """Free the engine; the entry is out of the store."""
        self.engine.close()

    def summary(self) -> dict:
        return self.engine.summary()


class SessionStore:
    """Live sessions by id, with a sliding TTL and a cap."""

    def __init__(
        self,
        ttl_s: float,
        max_sessions: int,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.ttl_s = float(ttl_s)
        self.max_sessions = int(max_sessions)
        self.clock = clock
        self._entries: dict[str, SessionEntry] = {}
        self._lost: dict[str, float] = {}  # ids of sessions a dead worker took: deadline
        self._lock = threading.Lock()

    def _purge(self, now: float) -> None:  # with self._lock held
        dead = [k for k, e in self._entries.items() if e.expired(now) or e.lost]
        for key in dead:
            entry = self._entries.pop(key)
            if entry.lost and not entry.expired(now):
                self._lost[key] = now + self.ttl_s
            entry.close()
        if self._lost:
            self._lost = {k: t for k, t in self._lost.items() if t > now}
            while len(self._lost) > self.max_sessions:  # the oldest first
                del self._lost[next(iter(self._lost))]

    def discard_lost(self) -> None:
        """Drop the sessions whose engine worker died (called by the engine pool)."""
        with self._lock:
            self._purge(self.clock())

    def create(
        self,
        engine: EngineSession,
        *,
        model_id: str,
        handedness: str,
        skinning: str,
        thresholds: dict[str, bool | int | float],
        objects: list[dict],
    ) -> SessionEntry:
        """Register a new session; 503 :class:`ApiProblem` when the store is full."""
        now = self.clock()
        with self._lock:
            self._purge(now)
            if len(self._entries) >= self.max_sessions:
                soonest = min(e.expires_mono for e in self._entries.values())
                retry = max(1, math.ceil(soonest - now))
                raise ApiProblem(
                    503,
                    f"too many live sessions ({self.max_sessions}, CGAHAND_MAX_SESSIONS); "
                    f"delete finished sessions or retry in {retry} s, when the oldest "
                    "idle one expires",
                    slug="too-many-sessions",
                    headers={"Retry-After": str(retry)},
                )
            entry = SessionEntry(
                id=uuid.uuid4().hex,
                engine=engine,
                model_id=model_id,
                handedness=handedness,
                skinning=skinning,
                thresholds=thresholds,
                objects=objects,
                created_at=time.time(),
                ttl_s=self.ttl_s,
                expires_mono=now + self.ttl_s,
                clock=self.clock,
            )
            self._entries[entry.id] = entry
        return entry

    def get(self, session_id: str, *, touch: bool = False, fresh: bool = True) -> SessionEntry:
        """The live session ``session_id``; :class:`NotFound` if unknown or expired.
        (``fresh``: for the shared store's sake; an entry here is always current.)"""
        now = self.clock()
        with self._lock:
            entry = self._entries.get(session_id)
            if entry is not None and (entry.expired(now) or entry.lost):
                self._purge(now)
                entry = None
            if entry is None:
                if session_id in self._lost:
                    raise EngineLost("the session's engine worker stopped; start a new session")
                raise unknown_session(session_id)
            if touch:
                entry.touch()
        return entry

    def delete(self, session_id: str) -> None:
        """Drop a session; :class:`NotFound` if unknown or expired (a session a dead
        worker took is dropped quietly)."""
        now = self.clock()
        with self._lock:
            entry = self._entries.pop(session_id, None)
            if entry is None and self._lost.pop(session_id, None) is not None:
                return
        if entry is not None:
            entry.close()
        if entry is None or entry.expired(now):
            raise unknown_session(session_id)

    def __contains__(self, session_id: object) -> bool:
        with self._lock:
            entry = self._entries.get(session_id)  # type: ignore[call-overload]
            return entry is not None and not entry.expired() and not entry.lost

    def __len__(self) -> int:
        with self._lock:
            self._purge(self.clock())
            return len(self._entries)

    def __iter__(self) -> Iterator[SessionEntry]:
        with self._lock:
            self._purge(self.clock())
            return iter(list(self._entries.values()))
