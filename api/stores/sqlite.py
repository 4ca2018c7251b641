"""The embedded store: uploaded objects and hands in one SQLite file.

Schema (version 1)::

    objects(id PK, name, friction, source, created_at, meta JSON)
    object_arrays(object_id FK → objects ON DELETE CASCADE, name, dtype, shape JSON, data)
    hands(id PK, name, handedness, file_type, created_at, meta JSON, data BLOB)

An object keeps its *cleaned* mesh (``vertices`` float64 and ``faces`` int64, raw
``tobytes()`` with dtype and shape beside them); preprocessing (normals, sphere tree)
is rebuilt on load, never stored, so a change to the preprocessing code cannot leave
stale trees behind. A hand keeps its original glTF/GLB bytes and is re-imported on
load. Every upload is one transaction: a failure mid-way leaves no row behind.

One connection shared by the threadpool under a lock (writes are rare and small next
to the numpy work around them); WAL journal, ``synchronous=NORMAL``.
"""

from __future__ import annotations

import json
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from api.stores.records import (
    StoredHand,
    StoredObject,
    StoreError,
    decode_array,
    encode_array,
    now_iso,
)

__all__ = [
    "SCHEMA_VERSION",
    "SqliteStore",
    "StoreError",
    "StoredHand",
    "StoredObject",
    "now_iso",
]

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS objects (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    friction REAL NOT NULL,
    source TEXT NOT NULL,
    created_at TEXT NOT NULL,
    meta TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS object_arrays (
    object_id TEXT NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    dtype TEXT NOT NULL,
    shape TEXT NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (object_id, name)
);
CREATE TABLE IF NOT EXISTS hands (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    handedness TEXT NOT NULL,
    file_type TEXT NOT NULL,
    created_at TEXT NOT NULL,
    meta TEXT NOT NULL,
    data BLOB NOT NULL
);
"""

class SqliteStore:
    """Objects and hands in the SQLite file at ``path`` (directories created).

    Parameters
    ----------
    path : Path
        The database file; ``":memory:"`` for a throwaway store.
    """

    #: Other processes do not write to this store (see :attr:`PostgresStore.shared`).
    shared = False

    def __init__(self, path: Path | str) -> None:
        self.path = path
        if str(path) != ":memory:":
            path = Path(path)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(
                    f"cannot create the data directory {str(path.parent)!r}: {exc.strerror or exc}"
                ) from None
        try:
            self._conn = sqlite3.connect(
                str(path), check_same_thread=False, isolation_level=None, timeout=10.0
            )
            self._conn.execute("PRAGMA foreign_keys=ON")
            if str(path) != ":memory:":
                self._conn.execute("PRAGMA journal_mode=WAL")
                self._conn.execute("PRAGMA synchronous=NORMAL")
            self._migrate()
        except (sqlite3.Error, StoreError) as exc:
            if hasattr(self, "_conn"):
                self._conn.close()
            if isinstance(exc, StoreError):
                raise
            raise StoreError(f"cannot open the store {str(path)!r}: {exc}") from None
        self._lock = threading.RLock()
        self._closed = False

    # -- plumbing -------------------------------------------------------------
    def _migrate(self) -> None:
        version = self._conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"the store has schema version {version}; this cgahand "
                f"understands up to {SCHEMA_VERSION}"
            )
        self._conn.executescript(_SCHEMA)
        self._conn.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._check_open()
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self._conn
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            self._conn.execute("COMMIT")

    def _check_open(self) -> None:
        if self._closed:
            raise StoreError("the store is closed")

    @property
    def is_open(self) -> bool:
        """True until :meth:`close`, as long as the file answers a trivial query."""
        if self._closed:
            return False
        try:
            with self._lock:
                self._conn.execute("SELECT 1").fetchone()
        except sqlite3.Error:
            return False
        return True

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._conn.close()

    # -- objects ---------------------------------------------------------------
    def add_object(self, obj: StoredObject) -> None:
        """Insert an object row and its arrays, all or nothing."""
        with self._transaction() as conn:
            conn.execute(
                "INSERT INTO objects (id, name, friction, source, created_at, meta) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (
                    obj.id,
                    obj.name,
                    float(obj.friction),
                    obj.source,
                    obj.created_at,
                    json.dumps(obj.meta),
                ),
            )
            for name, array in obj.arrays.items():
                self._insert_array(conn, obj.id, name, array)

    def _insert_array(
        self, conn: sqlite3.Connection, object_id: str, name: str, array: np.ndarray
    ) -> None:
        dtype, shape, data = encode_array(array)
        conn.execute(
            "INSERT INTO object_arrays (object_id, name, dtype, shape, data) "
            "VALUES (?, ?, ?, ?, ?)",
            (object_id, name, dtype, shape, sqlite3.Binary(data)),
        )

    def delete_object(self, object_id: str) -> bool:
        """Delete an object and its arrays; False if there was none."""
        with self._transaction() as conn:
            cursor = conn.execute("DELETE FROM objects WHERE id = ?", (object_id,))
            return cursor.rowcount > 0

    def iter_objects(self) -> Iterator[StoredObject]:
        """Every stored object with its arrays, oldest first."""
        with self._lock:
            self._check_open()
            rows = self._conn.execute(
                "SELECT id, name, friction, source, created_at, meta FROM objects "
                "ORDER BY created_at, rowid"
            ).fetchall()
        for row in rows:
            yield self._with_arrays(row)

    def get_object(self, object_id: str) -> StoredObject | None:
        """The stored object with that id and its arrays, or None."""
        with self._lock:
            self._check_open()
            row = self._conn.execute(
                "SELECT id, name, friction, source, created_at, meta FROM objects WHERE id = ?",
                (object_id,),
            ).fetchone()
        return None if row is None else self._with_arrays(row)

    def _with_arrays(self, row: tuple) -> StoredObject:
        object_id, name, friction, source, created_at, meta = row
        with self._lock:
            parts = self._conn.execute(
                "SELECT name, dtype, shape, data FROM object_arrays WHERE object_id = ?",
                (object_id,),
            ).fetchall()
        try:
            arrays = {
                part: decode_array(dtype, shape, bytes(data)) for part, dtype, shape, data in parts
            }
        except (StoreError, ValueError, TypeError):  # the catalog reports the row
            arrays = {}
        return StoredObject(
            object_id, name, float(friction), source, created_at, json.loads(meta), arrays
        )

    def exists(self, kind: str, item_id: str) -> bool:
        """Whether an ``"object"`` or ``"hand"`` with that id is stored."""
        table = {"object": "objects", "hand": "hands"}[kind]
        with self._lock:
            self._check_open()
            query = f"SELECT 1 FROM {table} WHERE id = ?"
            return self._conn.execute(query, (item_id,)).fetchone() is not None

    def ids(self, kind: str) -> set[str]:
        """The ids of every stored ``"object"`` or ``"hand"``."""
        table = {"object": "objects", "hand": "hands"}[kind]
        with self._lock:
            self._check_open()
            return {row[0] for row in self._conn.execute(f"SELECT id FROM {table}")}

    def count_objects(self) -> int:
        with self._lock:
            self._check_open()
            return int(self._conn.execute("SELECT COUNT(*) FROM objects").fetchone()[0])

    # -- hands -----------------------------------------------------------------
    def add_hand(self, hand: StoredHand) -> None:
        """Insert a hand row (one statement, one transaction)."""
        with self._transaction() as conn:
            conn.execute(
                "INSERT INTO hands (id, name, handedness, file_type, created_at, meta, data) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                (
                    hand.id,
                    hand.name,
                    hand.handedness,
                    hand.file_type,
                    hand.created_at,
                    json.dumps(hand.meta),
                    sqlite3.Binary(hand.data),
                ),
            )

    def delete_hand(self, hand_id: str) -> bool:
        """Delete a hand; False if there was none."""
        with self._transaction() as conn:
            return conn.execute("DELETE FROM hands WHERE id = ?", (hand_id,)).rowcount > 0

    def iter_hands(self) -> Iterator[StoredHand]:
        """Every stored hand, oldest first."""
        with self._lock:
            self._check_open()
            ids = [
                row[0]
                for row in self._conn.execute(
                    "SELECT id FROM hands ORDER BY created_at, rowid"
                ).fetchall()
            ]
        for hand_id in ids:
            hand = self.get_hand(hand_id)
            if hand is not None:
                yield hand

    def get_hand(self, hand_id: str) -> StoredHand | None:
        """The stored hand with that id, or None."""
        with self._lock:
            self._check_open()
            row = self._conn.execute(
                "SELECT id, name, handedness, file_type, created_at, meta, data "
                "FROM hands WHERE id = ?",
                (hand_id,),
            ).fetchone()
        if row is None:
            return None
        return StoredHand(row[0], row[1], row[2], row[3], row[4], json.loads(row[5]), bytes(row[6]))

    def count_hands(self) -> int:
        with self._lock:
            self._check_open()
            return int(self._conn.execute("SELECT COUNT(*) FROM hands").fetchone()[0])
