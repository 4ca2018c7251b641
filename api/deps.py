"""FastAPI dependencies giving routers what ``create_app`` put on ``app.state``."""

from __future__ import annotations

from starlette.requests import HTTPConnection

from api.engine.pool import Engines
from api.metrics import Metrics
from api.settings import Settings
from api.stores import HandCatalog, ObjectCatalog
from api.watch import Watchers

__all__ = [
    "get_engines",
    "get_hands",
    "get_metrics",
    "get_objects",
    "get_settings",
    "get_watchers",
]

# ``async`` because they never block: FastAPI runs a sync dependency in the thread
# pool, a hop that costs more than the lookup.


async def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.settings


async def get_objects(conn: HTTPConnection) -> ObjectCatalog:
    return conn.app.state.objects


async def get_hands(conn: HTTPConnection) -> HandCatalog:
    return conn.app.state.hands


async def get_metrics(conn: HTTPConnection) -> Metrics:
    return conn.app.state.metrics


async def get_engines(conn: HTTPConnection) -> Engines:
    """What makes the sessions' engines: the engine workers, or this process."""
    return conn.app.state.engines


async def get_watchers(conn: HTTPConnection) -> Watchers:
    """The viewers of the live sessions (:mod:`api.watch`)."""
    return conn.app.state.watchers
