"""``/docs`` (Swagger UI), ``/redoc`` (ReDoc) and the assets they load, all served by
the service itself (no CDN: the pages work on a network without internet).

The assets come from npm through ``web/`` (see :mod:`api.webassets`). When they have
not been built, the two pages answer 503 with a page that says how to build them, and
``/static/...`` answers 404 like any missing file. No API key: like ``/openapi.json``,
these are public.
"""

from __future__ import annotations

import html

from fastapi import APIRouter, Request
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import FileResponse, HTMLResponse

from api import webassets
from api.webassets import STATIC_PREFIX
from service.errors import NotFound

__all__ = ["DOCS_URL", "OAUTH2_REDIRECT_URL", "REDOC_URL", "missing_page", "router"]

DOCS_URL = "/docs"
REDOC_URL = "/redoc"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"

router = APIRouter(include_in_schema=False)


def missing_page(page: str) -> HTMLResponse:
    """The 503 page served in place of ``page`` while the web assets are not built."""
    hint = html.escape(webassets.BUILD_HINT)
    body = (
        "<!doctype html><html><head><meta charset=utf-8>"
        f"<title>cgahand: {page} is not built</title></head><body>"
        f"<h1>{page}: the web assets are not built</h1>"
        f"<p>This service serves {page} from its own web assets (no CDN), and they are "
        f"missing from <code>{html.escape(str(webassets.web_dir()))}</code>.</p>"
        f"<p>To build them: {hint}.</p>"
        "<p>The API itself works: its document is <a href=/openapi.json>/openapi.json</a>.</p>"
        "</body></html>"
    )
    return HTMLResponse(body, status_code=503, headers={"Retry-After": "3600"})


@router.get(DOCS_URL)
async def swagger_ui(request: Request) -> HTMLResponse:
    app = request.app
    if not webassets.is_built():
        return missing_page("Swagger UI (/docs)")
    return get_swagger_ui_html(
        openapi_url=app.openapi_url,
        title=f"{app.title} - Swagger UI",
        oauth2_redirect_url=OAUTH2_REDIRECT_URL,
        swagger_js_url=f"{STATIC_PREFIX}/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url=f"{STATIC_PREFIX}/swagger-ui/swagger-ui.css",
        swagger_favicon_url=f"{STATIC_PREFIX}/swagger-ui/favicon-32x32.png",
    )


@router.get(OAUTH2_REDIRECT_URL)
async def swagger_ui_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get(REDOC_URL)
async def redoc(request: Request) -> HTMLResponse:
    app = request.app
    if not webassets.is_built():
        return missing_page("ReDoc (/redoc)")
    return get_redoc_html(
        openapi_url=app.openapi_url,
        title=f"{app.title} - ReDoc",
        redoc_js_url=f"{STATIC_PREFIX}/redoc/redoc.standalone.js",
        redoc_favicon_url=f"{STATIC_PREFIX}/swagger-ui/favicon-32x32.png",
        with_google_fonts=False,
    )


@router.api_route(STATIC_PREFIX + "/{path:path}", methods=["GET", "HEAD"])
async def static_asset(path: str) -> FileResponse:
    found = webassets.asset(path)
    if found is None:
        raise NotFound(f"no web asset {path!r}")
    return FileResponse(found, headers={"Cache-Control": "public, max-age=3600"})
