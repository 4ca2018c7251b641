"""Persistence: the stores (SQLite embedded, PostgreSQL shared) and the in-memory
catalogs over them."""

from api.stores.catalog import (
    DEMO_OBJECTS,
    HandCatalog,
    HandEntry,
    ObjectCatalog,
    ObjectEntry,
)
from api.stores.opening import open_store, store_label
from api.stores.records import StoredHand, StoredObject, StoreError, StoreUnavailable
from api.stores.sqlite import SqliteStore

__all__ = [
    "DEMO_OBJECTS",
    "HandCatalog",
    "HandEntry",
    "ObjectCatalog",
    "ObjectEntry",
    "SqliteStore",
    "StoreError",
    "StoreUnavailable",
    "StoredHand",
    "StoredObject",
    "open_store",
    "store_label",
]
