"""Sessions in Redis (``CGAHAND_REDIS_URL``): any replica serves any frame.

The same interface as :class:`api.sessions.SessionStore` (``create``, ``get``,
``delete``, ``in``, ``len``), with every session in Redis instead of in one process:

``cgahand:session:<id>``, a hash with its expiry as the session's TTL
    ``config``: JSON, what the session was created with (hand id, handedness,
    skinning, thresholds, objects, creation time); ``state``: the
    :class:`service.pipeline.SessionState` as bytes (:mod:`api.state_codec`, about
    10 kB, versioned by a format byte); ``version``: how many frames were committed;
    ``token``: the attempt that committed the last one.
``cgahand:sessions``, a sorted set
    Every session id scored by its expiry (Redis's clock): the cap
    (``CGAHAND_MAX_SESSIONS`` across all replicas) and the ``cgahand_sessions`` gauge
    count it, after dropping the expired.

**A frame, exactly once and in order: an optimistic version check.** A replica runs
the frame on the session's engine at the version it knows and commits the new state
with a compare-and-set (a Lua script): the write happens only if ``version`` is still
that one, and bumps it. When this replica committed the session's last frame itself,
that is the whole cost: one round trip. Otherwise (or when the compare-and-set fails)
it first reads the version and, only if it is not the one it holds, the state and
config (another Lua script, one round trip), resumes the engine from that state and
runs the frame on it. Two replicas racing frames of one session cannot both commit on
one version: the loser runs its frame again on the winner's state, where the
session's clock refuses a frame older than the last one (422), so frames are applied
in the order they were committed, each once. Each attempt carries a random token,
stored with its commit, so a commit whose reply was lost (a connection dropped, a
retry) is recognised as done rather than run twice. No lock is held across
replicas, so a replica that dies mid-frame leaves nothing behind: its frame was
committed or it was not. Within one replica a session's frames also take a local
lock, so they do not race each other.

**Caches, per replica, on the store object (nothing at module level).** Each replica
keeps the live :class:`service.pipeline.Session` of the sessions it served, with the
version it committed (least recently used dropped beyond ``max_sessions``): when it
served the previous frame, the frame costs one round trip and the state's encoding,
nothing is read, decoded or rebuilt. Otherwise the state is decoded and the
session resumed from it (:meth:`service.pipeline.Session.resume`). The heavy prepared
data, the hand's skinning and collision tables and the objects' sphere trees, is the
catalogs' (:mod:`api.stores.catalog`), one per hand or object id in each replica
(uploads are immutable, so an id names one content), looked up in the shared
catalog and prepared on a miss.

Engines run in the API process: with Redis, ``CGAHAND_ENGINE_WORKERS`` must be 0 (the
settings refuse more); a machine's cores are used by running a replica per core.

Redis unreachable (down, restarting): the request is a 503
(``urn:cgahand:problem:session-store-unavailable``, ``Retry-After``), never a 500; the
client library reconnects by itself, and scripts are loaded again after a restart.
"""

from __future__ import annotations

import json
import math
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field

import redis
from redis.backoff import ExponentialBackoff
from redis.retry import Retry
from starlette.concurrency import run_in_threadpool

from api.engine.sessions import EngineLost, FrameJson, LocalSession, result_json
from api.problems import ApiProblem
from api.sessions import unknown_session
from api.state_codec import StateFormatError, decode_state, encode_state
from api.stores.records import describe_url
from service.errors import NotFound
from service.pipeline import PlacedObject, Session, SessionState
from service.thresholds import Thresholds

__all__ = [
    "RedisSessionStore",
    "SessionGone",
    "SessionStoreUnavailable",
    "SharedSessionEntry",
    "connect",
]

_PREFIX = "cgahand:session:"
_INDEX = "cgahand:sessions"
_ATTEMPTS = 8  # commits lost to other replicas before a frame gives up (503)

# KEYS: index, session. ARGV: max, ttl ms, id, config, state. -> {1} or {0, soonest ms}
_CREATE = """
local t = redis.call('TIME')
local now = t[1] * 1000 + math.floor(t[2] / 1000)
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', now)
if redis.call('ZCARD', KEYS[1]) >= tonumber(ARGV[1]) then
  local first = redis.call('ZRANGE', KEYS[1], 0, 0, 'WITHSCORES')
  return {0, tonumber(first[2]) - now}
end
redis.call('HSET', KEYS[2], 'config', ARGV[4], 'state', ARGV[5], 'version', 0, 'token', '')
redis.call('PEXPIRE', KEYS[2], ARGV[2])
redis.call('ZADD', KEYS[1], now + tonumber(ARGV[2]), ARGV[3])
return {1}
"""
# KEYS: session. ARGV: the version this replica holds. -> nil | {v, pttl} | {v, pttl, state, config}
_LOAD = """
local v = redis.call('HGET', KEYS[1], 'version')
if not v then return nil end
local ttl = redis.call('PTTL', KEYS[1])
if v == ARGV[1] then return {v, ttl} end
local s = redis.call('HMGET', KEYS[1], 'state', 'config')
return {v, ttl, s[1], s[2]}
"""
# KEYS: session, index. ARGV: expected version, state, ttl ms, id, token.
# -> 1 committed, 2 committed before (this token), 0 another version, -1 gone
_COMMIT = """
local v = redis.call('HGET', KEYS[1], 'version')
if not v then return -1 end
if v ~= ARGV[1] then
  if redis.call('HGET', KEYS[1], 'token') == ARGV[5] then return 2 end
  return 0
end
redis.call('HSET', KEYS[1], 'state', ARGV[2], 'version', tonumber(v) + 1, 'token', ARGV[5])
redis.call('PEXPIRE', KEYS[1], ARGV[3])
local t = redis.call('TIME')
redis.call('ZADD', KEYS[2], t[1] * 1000 + math.floor(t[2] / 1000) + tonumber(ARGV[3]), ARGV[4])
return 1
"""
# KEYS: session, index. ARGV: ttl ms, id. -> 1 touched, 0 gone
_TOUCH = """
if redis.call('PEXPIRE', KEYS[1], ARGV[1]) == 0 then return 0 end
local t = redis.call('TIME')
redis.call('ZADD', KEYS[2], t[1] * 1000 + math.floor(t[2] / 1000) + tonumber(ARGV[1]), ARGV[2])
return 1
"""
# KEYS: index. -> live sessions
_COUNT = """
local t = redis.call('TIME')
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', t[1] * 1000 + math.floor(t[2] / 1000))
return redis.call('ZCARD', KEYS[1])
"""


class SessionGone(EngineLost):
    """The session is not (or no longer) in Redis: expired, or deleted, maybe through
    another replica (a 404, even in the middle of a frame)."""

    def __init__(self, session_id: str) -> None:
        super().__init__(str(unknown_session(session_id)))


class SessionStoreUnavailable(ApiProblem):
    """Redis does not answer: 503, retry shortly."""

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(
            503,
            f"the session store (Redis at {where}) does not answer: {reason}",
            slug="session-store-unavailable",
            headers={"Retry-After": "1"},
        )
        self.where, self.reason = where, reason

    def __reduce__(self):
        return (type(self), (self.where, self.reason))


def connect(url: str, timeout_s: float = 2.0) -> redis.Redis:
    """A client of the Redis at ``url``, retrying a dropped connection a few times
    (safe for every script here: a commit is recognised by its token)."""
    return redis.Redis.from_url(
        url,
        socket_timeout=timeout_s,
        socket_connect_timeout=timeout_s,
        retry=Retry(ExponentialBackoff(cap=0.25, base=0.02), 3),
        retry_on_error=[redis.ConnectionError, redis.TimeoutError],
    )


@dataclass
class _Live:
    """This replica's engine of one session, at the version it last committed."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    session: Session | None = None
    version: int | None = None
    config: dict | None = None


@dataclass
class _Snapshot:
    version: int
    ttl_ms: int
    state: SessionState | None  # None: the version this replica holds
    config: dict | None
    held: bool = False  # state and config are this replica's engine's (not decoded)
    checked: bool = True  # the version was read from Redis (else: as this replica knows it)


class SharedSessionEntry:
    """One session as :func:`RedisSessionStore.get` read it (the routes' entry)."""

    def __init__(self, store: RedisSessionStore, session_id: str, snap: _Snapshot) -> None:
        self.store, self.id = store, session_id
        self._snapshot: _Snapshot | None = snap
        config = snap.config
        self.config: dict = config
        self.model_id: str = config["model_id"]
        self.handedness: str = config["handedness"]
        self.skinning: str = config["skinning"]
        self.thresholds: dict = config["thresholds"]
        self.objects: list[dict] = config["objects"]
        self.created_at: float = config["created_at"]
        self.ttl_s: float = store.ttl_s
        self.expires_at: float = time.time() + snap.ttl_ms / 1000.0
        self.frames: int = snap.state.frames
        self.lost = False

    def take_snapshot(self) -> _Snapshot | None:
        snap, self._snapshot = self._snapshot, None
        return snap

    def process_json(self, frame: Mapping, extra: dict | None = None, mesh: bool = False
                     ) -> FrameJson:  # fmt: skip
        return self.store.run(self, lambda session: result_json(session, frame, extra, mesh))

    async def process_json_async(
        self, frame: Mapping, extra: dict | None = None, mesh: bool = False
    ) -> FrameJson:
        return await run_in_threadpool(self.process_json, frame, extra, mesh)

    def summary(self) -> dict:
        return self.store.run(self, Session.summary, commit=False)

    def close(self) -> None:
        pass  # the store owns the session


class RedisSessionStore:
    """Sessions in Redis at ``url``, rebuilt from the catalogs where needed.

    Parameters
    ----------
    url : str
        ``redis://…`` (``rediss://`` for TLS).
    ttl_s, max_sessions : float, int
        As for :class:`api.sessions.SessionStore` (the cap across every replica).
    hands, objects : HandCatalog, ObjectCatalog
        This replica's catalogs, where a session's hand and objects are found.
    """

    def __init__(self, url: str, ttl_s: float, max_sessions: int, hands, objects) -> None:
        self.where = describe_url(url)
        self.ttl_s, self.max_sessions = float(ttl_s), int(max_sessions)
        self._ttl_ms = max(1, math.ceil(self.ttl_s * 1000))
        self.hands, self.objects = hands, objects
        self.client = connect(url)
        with self._redis():
            self.client.ping()
        self._scripts = {
            name: self.client.register_script(text)
            for name, text in (
                ("create", _CREATE),
                ("load", _LOAD),
                ("commit", _COMMIT),
                ("touch", _TOUCH),
                ("count", _COUNT),
            )
        }
        self._live: OrderedDict[str, _Live] = OrderedDict()
        self._lock = threading.Lock()
        self._last_count = 0

    @contextmanager
    def _redis(self) -> Iterator[None]:
        try:
            yield
        except (redis.ConnectionError, redis.TimeoutError) as exc:
            raise SessionStoreUnavailable(self.where, str(exc) or type(exc).__name__) from None
        except redis.ResponseError as exc:  # e.g. loading its append-only file
            if "LOADING" in str(exc) or "BUSY" in str(exc):
                raise SessionStoreUnavailable(self.where, str(exc)) from None
            raise

    def close(self) -> None:
        self.client.close()

    # -- the per-replica cache ---------------------------------------------------------
    def live(self, session_id: str) -> _Live:
        """This replica's engine slot of ``session_id`` (made if new; LRU-bounded)."""
        with self._lock:
            live = self._live.get(session_id)
            if live is None:
                live = self._live[session_id] = _Live()
                while len(self._live) > self.max_sessions:
                    self._live.popitem(last=False)
            else:
                self._live.move_to_end(session_id)
            return live

    def _forget(self, session_id: str) -> None:
        with self._lock:
            self._live.pop(session_id, None)

    # -- the store's interface ---------------------------------------------------------
    def create(self, engine: LocalSession, *, model_id, handedness, skinning, thresholds,
               objects) -> SharedSessionEntry:  # fmt: skip
        """Register a new session (its engine: a fresh local one); 503 when full."""
        session_id = uuid.uuid4().hex
        config = {
            "model_id": model_id,
            "handedness": handedness,
            "skinning": skinning,
            "thresholds": thresholds,
            "objects": objects,
            "object_ids": list(engine.engine.object_models),
            "created_at": time.time(),
        }
        state = engine.engine.state
        with self._redis():
            done = self._scripts["create"](
                keys=[_INDEX, _PREFIX + session_id],
                args=[self.max_sessions, self._ttl_ms, session_id, json.dumps(config),
                      encode_state(state)],
            )  # fmt: skip
        if int(done[0]) == 0:
            retry = max(1, math.ceil(int(done[1]) / 1000))
            raise ApiProblem(
                503,
                f"too many live sessions ({self.max_sessions}, CGAHAND_MAX_SESSIONS, across "
                f"every replica); delete finished sessions or retry in {retry} s, when the "
                "oldest idle one expires",
                slug="too-many-sessions",
                headers={"Retry-After": str(retry)},
            )
        live = self.live(session_id)
        with live.lock:
            live.session, live.version = engine.engine, 0
            live.config = config
        return SharedSessionEntry(self, session_id, _Snapshot(0, self._ttl_ms, state, config))

    def _load(self, session_id: str, held: int | None) -> _Snapshot:
        with self._redis():
            reply = self._scripts["load"](
                keys=[_PREFIX + session_id], args=[-1 if held is None else held]
            )
        if reply is None:
            self._forget(session_id)
            raise SessionGone(session_id)
        version, ttl = int(reply[0]), int(reply[1])
        if len(reply) == 2:
            return _Snapshot(version, ttl, None, None)
        try:
            state = decode_state(reply[2])
        except StateFormatError as exc:
            raise EngineLost(f"session {session_id!r} cannot go on here: {exc}") from None
        return _Snapshot(version, ttl, state, json.loads(reply[3]))

    def get(
        self, session_id: str, *, touch: bool = False, fresh: bool = True
    ) -> SharedSessionEntry:
        """The live session; :class:`NotFound` if unknown or expired.

        ``fresh=False`` (a frame is about to run on it): when this replica committed
        the session's last known version, nothing is read here; the frame's commit
        finds out whether another replica went on meanwhile (then the frame runs again
        on that state) or the session is gone (a 404): one round trip per frame."""
        live = self.live(session_id)
        with live.lock:
            if not fresh and not touch and live.session is not None and live.version is not None:
                return SharedSessionEntry(self, session_id, self._held(live))
            held = live.version if live.session is not None else None
            snap = self._load(session_id, held)
            if snap.state is None:  # this replica's engine is at that version: its state
                snap.state, snap.config, snap.held = live.session.state, live.config, True
        if touch:
            with self._redis():
                self._scripts["touch"](keys=[_PREFIX + session_id, _INDEX],
                                       args=[self._ttl_ms, session_id])  # fmt: skip
        return SharedSessionEntry(self, session_id, snap)

    def _held(self, live: _Live) -> _Snapshot:
        """The snapshot of what this replica's engine holds (its last commit)."""
        return _Snapshot(
            live.version, self._ttl_ms, live.session.state, live.config, True, False
        )

    def delete(self, session_id: str) -> None:
        """Drop a session; :class:`NotFound` if unknown or expired."""
        self._forget(session_id)
        with self._redis():
            pipe = self.client.pipeline(transaction=True)
            pipe.delete(_PREFIX + session_id)
            pipe.zrem(_INDEX, session_id)
            deleted, _ = pipe.execute()
        if not deleted:
            raise SessionGone(session_id)

    def __contains__(self, session_id: object) -> bool:
        with self._redis():
            return bool(self.client.exists(_PREFIX + str(session_id)))

    def __len__(self) -> int:
        """Live sessions across every replica (the last count if Redis does not answer:
        a metrics scrape never fails on it)."""
        try:
            self._last_count = int(self._scripts["count"](keys=[_INDEX]))
        except redis.RedisError:
            pass
        return self._last_count

    def discard_lost(self) -> None:
        """Nothing to do: no engine worker holds a session here."""

    # -- a frame -----------------------------------------------------------------------
    def _engine(self, live: _Live, config: dict, state: SessionState) -> Session:
        """``live``'s session resumed from ``state`` (built on the catalogs if new)."""
        if live.session is None:
            try:
                hand = self.hands.hand(config["model_id"])
                placed = [
                    PlacedObject(self.objects.model(oid), state.object_poses[oid])
                    for oid in config["object_ids"]
                ]
            except NotFound as exc:
                raise EngineLost(f"the session cannot go on: {exc}") from None
            limits = Thresholds.from_mapping(config["thresholds"])
            live.session = Session(hand, placed, config["skinning"], limits)
            live.config = config
        live.session.resume(state)
        return live.session

    def run(self, entry: SharedSessionEntry, work: Callable[[Session], object],
            commit: bool = True):  # fmt: skip
        """``work(session)`` on the session at its latest version; with ``commit``, the
        session's new state committed (compare-and-set), ``work`` run again on the
        newer state when another replica committed first."""
        live = self.live(entry.id)
        with live.lock:
            snap = entry.take_snapshot()
            optimistic = snap is None or not snap.checked
            for _ in range(_ATTEMPTS):
                if snap is None and live.session is not None and live.version is not None:
                    snap = self._held(live)  # optimistic: the commit checks the version
                if snap is None or (
                    (snap.state is None or snap.held) and live.version != snap.version
                ):
                    snap = self._load(entry.id, live.version if live.session else None)
                    continue
                if snap.state is not None and not snap.held:
                    live.version = None
                    self._engine(live, entry.config, snap.state)
                    live.version = snap.version
                try:
                    out = work(live.session)
                except Exception:
                    if not optimistic:
                        raise
                    # refused on a version nobody checked: gone (404) or gone on elsewhere
                    # (run it again there), else refused for what it is
                    optimistic, current = False, self._load(entry.id, live.version)
                    if current.version == live.version:
                        raise
                    live.version, snap = None, None
                    continue
                if not commit:
                    return out
                token = uuid.uuid4().hex
                try:
                    with self._redis():
                        done = int(self._scripts["commit"](
                            keys=[_PREFIX + entry.id, _INDEX],
                            args=[snap.version, encode_state(live.session.state),
                                  self._ttl_ms, entry.id, token],
                        ))  # fmt: skip
                except BaseException:
                    live.version = None  # committed or not: the next frame reads Redis
                    raise
                if done in (1, 2):
                    live.version = snap.version + 1
                    return out
                live.version, snap = None, None  # not ours: the state is read again
                optimistic = False
                if done < 0:
                    self._forget(entry.id)
                    raise SessionGone(entry.id)
        raise ApiProblem(
            503,
            f"session {entry.id!r}: {_ATTEMPTS} frames of other requests were committed while "
            "this one ran; send one session's frames one at a time",
            slug="session-contended",
            headers={"Retry-After": "1"},
        )
