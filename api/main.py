"""The FastAPI application: ``create_app(settings)``.

``app.state`` holds, once the lifespan has started:

``settings``
    :class:`api.settings.Settings`.
``store``
    :class:`api.stores.SqliteStore` (``settings.database_path``), or
    :class:`api.stores.postgres.PostgresStore` (``settings.database_url`` set).
``objects``
    :class:`api.stores.ObjectCatalog`: demo objects + uploads, preprocessed.
``hands``
    :class:`api.stores.HandCatalog`: built-in hands + uploads.
``metrics``
    :class:`api.metrics.Metrics` (register more with ``metrics.gauge`` / ``metrics.add``).
``sessions``
    :class:`api.sessions.SessionStore` (in memory), or
    :class:`api.shared_sessions.RedisSessionStore` (``settings.redis_url`` set).
``engines``
    :class:`api.engine.pool.EnginePool`, or :class:`api.engine.sessions.LocalEngines`
    (sessions in this process).
``bulk``
    :class:`api.bulk.pool.BulkPool`, or :class:`api.bulk.pool.LocalBulk` (this
    process's threads).

Routers never touch ``app.state`` directly: they use the dependencies of
:mod:`api.deps`.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import APIRouter, Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic.json_schema import models_json_schema
from starlette.concurrency import run_in_threadpool
from starlette.routing import Route

from api.bulk.pool import BulkPool, LocalBulk
from api.engine.pool import EnginePool
from api.engine.sessions import LocalEngines
from api.fast_frames import FramePostFastPath
from api.metrics import Metrics, MetricsMiddleware
from api.middleware import BodySizeLimitMiddleware, InternalErrorMiddleware
from api.problems import PROBLEM_MEDIA_TYPE, install_problem_handlers, problem_response
from api.routers import V1_ROUTERS, docs, health, sessions, viewer
from api.schemas.frames import FrameIn, ValidateRequest
from api.schemas.objects import ObjectCreate
from api.schemas.sessions import SessionCreate
from api.security import ApiKeyMiddleware, install_key_redaction, require_api_key
from api.sessions import SessionStore
from api.settings import Settings
from api.stores import HandCatalog, ObjectCatalog, StoreUnavailable, open_store, store_label
from api.watch import Watchers
from service.warmup import warm_up

__all__ = ["API_PREFIX", "OPENAPI_EXTRA_MODELS", "VERSION", "create_app", "frames_route"]

VERSION = "0.1.0"
API_PREFIX = "/v1"
#: Request models referenced from ``openapi_extra`` (bodies parsed by hand) that
#: must appear in the document's components.
OPENAPI_EXTRA_MODELS: list[type] = [ObjectCreate, FrameIn, SessionCreate, ValidateRequest]

log = logging.getLogger("cgahand.api")

_DESCRIPTION = """\
Decides, frame by frame, whether a tracked virtual hand grasps, pinches or holds an
object (conformal geometric algebra). Units: metres; WebXR conventions (right-handed,
Y up, quaternions `[x, y, z, w]`).

Errors are `application/problem+json` (RFC 9457). When `CGAHAND_API_KEY` is set,
`/v1` needs `X-API-Key: <key>` or `Authorization: Bearer <key>`.
"""


def _sessions(settings: Settings, hands: HandCatalog, objects: ObjectCatalog):
    """In this process's memory, or in Redis (``CGAHAND_REDIS_URL``, every replica's)."""
    if settings.redis_url is None:
        return SessionStore(settings.session_ttl_s, settings.max_sessions)
    from api.shared_sessions import RedisSessionStore  # needs the scale extra's redis

    return RedisSessionStore(
        settings.redis_url, settings.session_ttl_s, settings.max_sessions, hands, objects
    )


def _load(app: FastAPI) -> None:
    settings: Settings = app.state.settings
    store = open_store(settings)
    app.state.store = store
    app.state.objects = ObjectCatalog(store, settings.max_triangles)
    app.state.hands = HandCatalog(store)
    app.state.hands.load()
    app.state.objects.load()
    sessions = app.state.sessions = _sessions(settings, app.state.hands, app.state.objects)
    workers = settings.engine_worker_count
    app.state.engines = LocalEngines()
    app.state.bulk = LocalBulk()
    # the workers start (and compile) alongside this process's own warm-up
    if workers:
        app.state.engines = EnginePool(
            workers, timeout_s=settings.engine_timeout_s, on_lost=sessions.discard_lost
        )
    if settings.bulk_workers:
        app.state.bulk = BulkPool(settings.bulk_workers, timeout_s=settings.engine_timeout_s)
    compiled = warm_up()  # the engine's kernels, before the first client frame
    for pool in (app.state.engines, app.state.bulk):
        pool.wait_ready()
    log.info(
        "cgahand ready: %d objects, %d hands, store %s, sessions %s, kernels ready in %.2f s, "
        "%d engine workers, %d bulk workers",
        len(app.state.objects),
        len(app.state.hands),
        store_label(settings),
        "in memory" if settings.redis_url is None else "in Redis",
        compiled,
        workers,
        settings.bulk_workers,
    )


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    try:
        await run_in_threadpool(_load, app)
        yield
    finally:
        for name in ("bulk", "engines"):
            pool = getattr(app.state, name, None)
            if pool is not None:
                pool.close()
        close_sessions = getattr(getattr(app.state, "sessions", None), "close", None)
        if close_sessions is not None:
            close_sessions()
        store = getattr(app.state, "store", None)
        if store is not None:
            store.close()


def _count(app: FastAPI, name: str) -> float:
    value = getattr(app.state, name, None)
    return float(len(value)) if value is not None else 0.0


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's document, with problem replies as problem+json and extra models added."""
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(
        title=app.title,
        version=app.version,
        description=app.description,
        routes=app.routes,
        tags=app.openapi_tags,
    )
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    _, defs = models_json_schema(
        [(m, "validation") for m in OPENAPI_EXTRA_MODELS],
        ref_template="#/components/schemas/{model}",
    )
    for name, schema in defs.get("$defs", {}).items():
        schemas.setdefault(name, schema)
    problem = {"$ref": "#/components/schemas/Problem"}
    for path in doc.get("paths", {}).values():
        for operation in path.values():
            for code, reply in operation.get("responses", {}).items():
                content = reply.get("content", {})
                if code[:1] in "45" and "application/json" in content:
                    media = content.pop("application/json")
                    if "HTTPValidationError" in str(media.get("schema", {}).get("$ref", "")):
                        media = {"schema": problem}  # FastAPI's default 422
                        reply["description"] = "Invalid input; `errors` lists each failure."
                    content[PROBLEM_MEDIA_TYPE] = media
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    app.openapi_schema = doc
    return doc


def frames_route() -> Route:
    """The route of :func:`api.routers.sessions.post_frame` as :func:`create_app`
    mounts it (``POST /v1/sessions/{session_id}/frames``): the fast path's."""
    for route in sessions.router.routes:
        if isinstance(route, APIRoute) and route.endpoint is sessions.post_frame:
            return Route(API_PREFIX + route.path, route.endpoint, methods=sorted(route.methods))
    raise LookupError("the sessions router has no route of post_frame")


def _metrics(app: FastAPI) -> Metrics:
    metrics = Metrics()
    metrics.gauge(
        "cgahand_objects",
        "Objects in the catalog (demo objects included).",
        lambda: _count(app, "objects"),
    )
    metrics.gauge(
        "cgahand_hands",
        "Hand models in the catalog (built-ins included).",
        lambda: _count(app, "hands"),
    )
    metrics.gauge("cgahand_sessions", "Live sessions.", lambda: _count(app, "sessions"))
    return metrics


def _mount_routers(app: FastAPI) -> None:
    app.include_router(health.router)
    app.include_router(docs.router)  # /docs, /redoc and their assets, served offline
    app.include_router(viewer.router)  # /viewer, from the same assets
    v1 = APIRouter(prefix=API_PREFIX, dependencies=[Depends(require_api_key)])
    for router in V1_ROUTERS:
        v1.include_router(router)
    app.include_router(v1)


def _add_middleware(app: FastAPI, settings: Settings) -> None:
    """From the innermost out (each ``add_middleware`` wraps what came before)."""
    # inside the API key, the body limit, CORS and the metrics
    app.add_middleware(
        FramePostFastPath,
        sessions=lambda: getattr(app.state, "sessions", None),
        route=frames_route(),
        watchers=app.state.watchers,
    )
    # a bug anywhere inside is a 500 problem on a connection that stays usable, with
    # the CORS headers and counted by the metrics
    app.add_middleware(InternalErrorMiddleware)
    if settings.api_key is not None:
        app.add_middleware(
            ApiKeyMiddleware, api_key=settings.api_key.get_secret_value(), prefix=API_PREFIX
        )
        install_key_redaction()
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=settings.max_body_bytes)
    if settings.cors_origin_list:
        # outside the API key and the body limit: a browser's preflight (which carries
        # no key) is answered here, and a 401 or a 413 carries the CORS headers that
        # let the page read it
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origin_list,
            allow_methods=["*"],
            allow_headers=["*"],
            expose_headers=["Location", "Retry-After", "WWW-Authenticate"],
        )
    app.add_middleware(
        MetricsMiddleware,
        metrics=app.state.metrics,
        templates=lambda: [
            *app.openapi().get("paths", {}),
            app.openapi_url,
            docs.DOCS_URL,
            docs.REDOC_URL,
            viewer.VIEWER_URL,
        ],
    )


async def _on_store_unavailable(request, exc: StoreUnavailable):
    """The catalog's database went away mid-request: 503, try again shortly."""
    log.warning("%s", exc)
    return problem_response(
        503, str(exc), slug="store-unavailable", headers={"Retry-After": "1"}
    )


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the application for the given settings (read from the environment if None).

    Nothing is opened here: the store is opened and the catalogs are loaded by the
    lifespan (uvicorn's startup, or entering ``TestClient(app)``).
    """
    settings = settings or Settings()
    app = FastAPI(
        title="cgahand",
        version=VERSION,
        description=_DESCRIPTION,
        lifespan=_lifespan,
        docs_url=None,  # served by api.routers.docs from the service's own assets
        redoc_url=None,
        openapi_tags=[
            {"name": "frames"},
            {"name": "sessions"},
            {"name": "objects"},
            {"name": "hands"},
            {"name": "health"},
        ],
    )
    app.state.settings = settings
    app.state.metrics = _metrics(app)
    app.state.watchers = Watchers()
    install_problem_handlers(app)
    app.add_exception_handler(StoreUnavailable, _on_store_unavailable)
    _mount_routers(app)
    _add_middleware(app, settings)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app
