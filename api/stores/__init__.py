"""Persistence: the SQLite store and the in-memory catalogs over it."""

from api.stores.catalog import (
    DEMO_OBJECTS,
    HandCatalog,
    HandEntry,
    ObjectCatalog,
    ObjectEntry,
)
from api.stores.sqlite import SqliteStore, StoredHand, StoredObject, StoreError

__all__ = [
    "DEMO_OBJECTS",
    "HandCatalog",
    "HandEntry",
    "ObjectCatalog",
    "ObjectEntry",
    "SqliteStore",
    "StoreError",
    "StoredHand",
    "StoredObject",
]
