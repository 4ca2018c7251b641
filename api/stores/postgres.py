"""The shared store: uploaded objects and hands in PostgreSQL (``CGAHAND_DATABASE_URL``).

The same rows as :mod:`api.stores.sqlite`, for several replicas at once::

    cgahand_schema(version)
    objects(seq, id PK, name, friction, source, created_at, meta JSONB)
    object_arrays(object_id FK → objects ON DELETE CASCADE, name, dtype, shape, data BYTEA)
    hands(seq, id PK, name, handedness, file_type, created_at, meta JSONB, data BYTEA)

``seq`` orders rows by insertion (``created_at`` has second precision). The schema is
created, or checked, when the store opens, inside a transaction holding an advisory
lock, so that replicas starting together do not race on it; a database written by a
newer cgahand (a higher version) is refused. Every upload is one transaction.

Other replicas write here too (:attr:`PostgresStore.shared` is true): the catalogs
(:mod:`api.stores.catalog`) look an id they do not hold up by id, and check that an
upload they hold still exists, so an upload or a deletion through one replica is seen
through every other at once.

One connection under a lock (uploads and look-ups by id are rare and small next to the
work around them), opened again after the server went away. Any failure to reach the
server is a :class:`StoreUnavailable` (the request is answered 503) rather than a
driver error.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import psycopg
from psycopg.types.json import Jsonb

from api.stores.records import (
    StoredHand,
    StoredObject,
    StoreError,
    StoreUnavailable,
    decode_array,
    describe_url,
    encode_array,
)
from service.errors import Conflict

__all__ = ["SCHEMA_VERSION", "PostgresStore"]

SCHEMA_VERSION = 1
_LOCK_KEY = 0x63676168616E64  # the advisory lock of schema changes ("cgahand")

_SCHEMA = [
    "CREATE TABLE IF NOT EXISTS cgahand_schema (version integer NOT NULL)",
    """CREATE TABLE IF NOT EXISTS objects (
        seq bigserial NOT NULL,
        id text PRIMARY KEY,
        name text NOT NULL,
        friction double precision NOT NULL,
        source text NOT NULL,
        created_at text NOT NULL,
        meta jsonb NOT NULL
    )""",
    """CREATE TABLE IF NOT EXISTS object_arrays (
        object_id text NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
        name text NOT NULL,
        dtype text NOT NULL,
        shape text NOT NULL,
        data bytea NOT NULL,
        PRIMARY KEY (object_id, name)
    )""",
    """CREATE TABLE IF NOT EXISTS hands (
        seq bigserial NOT NULL,
        id text PRIMARY KEY,
        name text NOT NULL,
        handedness text NOT NULL,
        file_type text NOT NULL,
        created_at text NOT NULL,
        meta jsonb NOT NULL,
        data bytea NOT NULL
    )""",
]
_OBJECT_COLUMNS = "id, name, friction, source, created_at, meta"
_HAND_COLUMNS = "id, name, handedness, file_type, created_at, meta, data"
_TABLES = {"object": "objects", "hand": "hands"}


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class PostgresStore:
    """Objects and hands in the PostgreSQL database at ``url`` (``postgresql://…``).

    Raises :class:`StoreUnavailable` when the server cannot be reached,
    :class:`StoreError` when the database holds a schema this version cannot use.
    """

    #: Other replicas write to this store too: the catalogs re-check it by id.
    shared = True

    def __init__(self, url: str, connect_timeout_s: float = 5.0) -> None:
        self.url = url
        self.path = describe_url(url)  # what the logs name (no password)
        self._connect_timeout = max(1, round(connect_timeout_s))
        self._lock = threading.RLock()
        self._conn: psycopg.Connection | None = None
        self._closed = False
        try:
            with self._connection() as conn, conn.transaction():
                self._migrate(conn)
        except BaseException:
            self.close()
            raise

    # -- plumbing -------------------------------------------------------------
    def _connect(self) -> psycopg.Connection:
        try:
            return psycopg.connect(
                self.url, autocommit=True, connect_timeout=self._connect_timeout
            )
        except psycopg.Error as exc:
            raise StoreUnavailable(
                f"cannot reach the database at {self.path}: {_first_line(exc)}"
            ) from None

    @contextmanager
    def _connection(self) -> Iterator[psycopg.Connection]:
        """The connection (opened again if the server closed it), under the lock; a lost
        connection is dropped and reported as :class:`StoreUnavailable`."""
        with self._lock:
            if self._closed:
                raise StoreError("the store is closed")
            if self._conn is None or self._conn.closed:
                self._conn = self._connect()
            try:
                yield self._conn
            except (psycopg.OperationalError, psycopg.InterfaceError) as exc:
                self._drop()
                raise StoreUnavailable(
                    f"the database at {self.path} does not answer: {_first_line(exc)}"
                ) from None
            except psycopg.errors.UniqueViolation:
                raise Conflict("an upload with that id exists already") from None

    def _drop(self) -> None:
        if self._conn is not None:
            try:
                self._conn.close()
            except psycopg.Error:  # closing a broken connection
                pass
            self._conn = None

    def _migrate(self, conn: psycopg.Connection) -> None:
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (_LOCK_KEY,))
        for statement in _SCHEMA:
            conn.execute(statement)
        row = conn.execute("SELECT max(version) FROM cgahand_schema").fetchone()
        version = row[0] if row else None
        if version is None:
            conn.execute("INSERT INTO cgahand_schema (version) VALUES (%s)", (SCHEMA_VERSION,))
        elif version > SCHEMA_VERSION:
            raise StoreError(
                f"the database at {self.path} has schema version {version}; this cgahand "
                f"understands up to {SCHEMA_VERSION}"
            )

    @property
    def is_open(self) -> bool:
        """True until :meth:`close`, as long as the server answers a trivial query."""
        try:
            with self._connection() as conn:
                conn.execute("SELECT 1").fetchone()
        except StoreError:
            return False
        return True

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._drop()

    # -- objects ---------------------------------------------------------------
    def add_object(self, obj: StoredObject) -> None:
        """Insert an object row and its arrays, all or nothing."""
        with self._connection() as conn, conn.transaction():
            conn.execute(
                f"INSERT INTO objects ({_OBJECT_COLUMNS}) VALUES (%s, %s, %s, %s, %s, %s)",
                (
                    obj.id,
                    obj.name,
                    float(obj.friction),
                    obj.source,
                    obj.created_at,
                    Jsonb(obj.meta),
                ),
            )
            with conn.cursor() as cursor:
                cursor.executemany(
                    "INSERT INTO object_arrays (object_id, name, dtype, shape, data) "
                    "VALUES (%s, %s, %s, %s, %s)",
                    [(obj.id, name, *encode_array(a)) for name, a in obj.arrays.items()],
                )

    def delete_object(self, object_id: str) -> bool:
        """Delete an object and its arrays; False if there was none."""
        with self._connection() as conn:
            return conn.execute("DELETE FROM objects WHERE id = %s", (object_id,)).rowcount > 0

    def iter_objects(self) -> Iterator[StoredObject]:
        """Every stored object with its arrays, oldest first."""
        with self._connection() as conn:
            ids = [r[0] for r in conn.execute("SELECT id FROM objects ORDER BY seq")]
        for object_id in ids:
            stored = self.get_object(object_id)
            if stored is not None:  # deleted in between by another replica
                yield stored

    def get_object(self, object_id: str) -> StoredObject | None:
        """The stored object with that id and its arrays, or None."""
        with self._connection() as conn, conn.transaction():
            row = conn.execute(
                f"SELECT {_OBJECT_COLUMNS} FROM objects WHERE id = %s", (object_id,)
            ).fetchone()
            if row is None:
                return None
            parts = conn.execute(
                "SELECT name, dtype, shape, data FROM object_arrays WHERE object_id = %s",
                (object_id,),
            ).fetchall()
        try:
            arrays = {name: decode_array(d, s, bytes(data)) for name, d, s, data in parts}
        except (StoreError, ValueError, TypeError):  # the catalog reports the row
            arrays = {}
        oid, name, friction, source, created_at, meta = row
        return StoredObject(oid, name, float(friction), source, created_at, meta, arrays)

    def count_objects(self) -> int:
        with self._connection() as conn:
            return int(conn.execute("SELECT count(*) FROM objects").fetchone()[0])

    def ids(self, kind: str) -> set[str]:
        """The ids of every stored ``"object"`` or ``"hand"``."""
        with self._connection() as conn:
            return {r[0] for r in conn.execute(f"SELECT id FROM {_TABLES[kind]}")}

    def exists(self, kind: str, item_id: str) -> bool:
        """Whether an ``"object"`` or ``"hand"`` with that id is stored."""
        with self._connection() as conn:
            query = f"SELECT 1 FROM {_TABLES[kind]} WHERE id = %s"
            return conn.execute(query, (item_id,)).fetchone() is not None

    # -- hands -----------------------------------------------------------------
    def add_hand(self, hand: StoredHand) -> None:
        """Insert a hand row (one statement, one transaction)."""
        with self._connection() as conn:
            conn.execute(
                f"INSERT INTO hands ({_HAND_COLUMNS}) VALUES (%s, %s, %s, %s, %s, %s, %s)",
                (
                    hand.id,
                    hand.name,
                    hand.handedness,
                    hand.file_type,
                    hand.created_at,
                    Jsonb(hand.meta),
                    bytes(hand.data),
                ),
            )

    def delete_hand(self, hand_id: str) -> bool:
        """Delete a hand; False if there was none."""
        with self._connection() as conn:
            return conn.execute("DELETE FROM hands WHERE id = %s", (hand_id,)).rowcount > 0

    def iter_hands(self) -> Iterator[StoredHand]:
        """Every stored hand, oldest first."""
        with self._connection() as conn:
            ids = [r[0] for r in conn.execute("SELECT id FROM hands ORDER BY seq")]
        for hand_id in ids:
            stored = self.get_hand(hand_id)
            if stored is not None:
                yield stored

    def get_hand(self, hand_id: str) -> StoredHand | None:
        """The stored hand with that id, or None."""
        with self._connection() as conn:
            row = conn.execute(
                f"SELECT {_HAND_COLUMNS} FROM hands WHERE id = %s", (hand_id,)
            ).fetchone()
        if row is None:
            return None
        hid, name, handedness, file_type, created_at, meta, data = row
        return StoredHand(hid, name, handedness, file_type, created_at, meta, bytes(data))

    def count_hands(self) -> int:
        with self._connection() as conn:
            return int(conn.execute("SELECT count(*) FROM hands").fetchone()[0])
