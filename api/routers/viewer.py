"""``GET /viewer``: the live viewer of sessions and recordings, a page of the service's
own web assets (three.js, built from ``web/`` like ``/docs``; no CDN).

The page (``web/src/viewer.js``) draws a live session (``/viewer?session=<id>``,
through ``WS /v1/sessions/{id}/watch``) or a recording replayed by ``POST
/v1/replay?include=mesh`` (a file chosen or dropped on the page): the skinned hand,
red where a segment touches, the objects at their poses, each contact's point and
normal, and a panel with the verdict (state, gesture and mismatches, the four rules,
reasons, contacts, timings, events); a timeline scrubs through the frames. The page
itself needs no API key; the API calls it makes send the ``?api_key=`` it was opened
with.
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse

from api import webassets
from api.routers.docs import missing_page

__all__ = ["VIEWER_URL", "router"]

VIEWER_URL = "/viewer"

router = APIRouter(include_in_schema=False)


@router.get(VIEWER_URL, response_model=None)
async def viewer() -> FileResponse | HTMLResponse:
    page = webassets.asset("viewer.html") if webassets.is_built() else None
    if page is None:
        return missing_page("the viewer (/viewer)")
    return FileResponse(page, media_type="text/html", headers={"Cache-Control": "no-cache"})
