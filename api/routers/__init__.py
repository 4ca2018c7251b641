"""One router per resource. ``V1_ROUTERS`` are mounted under ``/v1`` behind the API key.

Adding a resource (``/v1/validate``, ``/v1/sessions``, ``/v1/replay``) is a module here
with a ``router`` and one entry in ``V1_ROUTERS``.
"""

from api.routers import hands, health, objects, replay, sessions, validate, watch

__all__ = ["V1_ROUTERS", "health"]

V1_ROUTERS = (
    objects.router,
    hands.router,
    validate.router,
    sessions.router,
    watch.router,
    replay.router,
)
