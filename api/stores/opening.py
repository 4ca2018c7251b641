"""The store the settings name: SQLite under the data directory, or PostgreSQL.

``CGAHAND_DATABASE_URL`` unset: :class:`api.stores.sqlite.SqliteStore` on
``settings.database_path`` (one machine, embedded). Set (``postgresql://…``):
:class:`api.stores.postgres.PostgresStore`, shared by every replica. Both keep one
interface (``add_object``, ``get_object``, ``iter_objects``, ``delete_object``, the
same for hands, ``exists``, ``ids``, ``is_open``, ``close`` and ``shared``), which the
catalogs use.
"""

from __future__ import annotations

from api.settings import Settings
from api.stores.records import StoreError, describe_url
from api.stores.sqlite import SqliteStore

__all__ = ["open_store", "store_label"]


def open_store(settings: Settings):
    """Open the configured store; :class:`StoreError` (one line) when it cannot be."""
    if settings.database_url is None:
        return SqliteStore(settings.database_path)
    try:
        from api.stores.postgres import PostgresStore
    except ImportError:
        raise StoreError(
            "CGAHAND_DATABASE_URL needs psycopg: pip install 'cgahand[scale]'"
        ) from None
    return PostgresStore(settings.database_url)


def store_label(settings: Settings) -> str:
    """What the logs call the store (a URL without its credentials)."""
    if settings.database_url is None:
        return str(settings.database_path)
    return "postgresql://" + describe_url(settings.database_url)
