"""From validated request settings to engine inputs, and engine results to JSON bytes.

Shared by ``/v1/validate``, ``/v1/sessions`` (HTTP and WebSocket), ``/v1/replay`` and
the local ``cgahand replay``: :func:`resolve_scene` looks the hand and the objects up
in the catalogs (404 naming the id), builds :class:`service.thresholds.Thresholds` and
places the objects. The hand is the catalog's :class:`service.prepared.PreparedHand`
and each object the catalog's prepared :class:`service.objects.ObjectModel`: the
engine runs on them as they are, preparing nothing.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from starlette.requests import HTTPConnection

from api.schemas.frames import ObjectPlacement, ThresholdsIn
from api.sessions import SessionStore
from api.stores import HandCatalog, ObjectCatalog
from service.errors import InvalidInput
from service.hand import HandModel
from service.pipeline import PlacedObject, parse_object_pose
from service.prepared import PreparedHand
from service.results import pose_dict
from service.thresholds import Thresholds

__all__ = ["Scene", "get_sessions", "resolve_scene"]


@dataclass(frozen=True)
class Scene:
    """What a validation, a session or a replay runs with."""

    hand: PreparedHand
    objects: list[PlacedObject]
    skinning: str
    thresholds: Thresholds

    @property
    def model(self) -> HandModel:
        return self.hand.model

    def objects_out(self) -> list[dict]:
        return [{"object_id": o.id, "pose": pose_dict(o.pose)} for o in self.objects]


def resolve_scene(
    hands: HandCatalog,
    objects: ObjectCatalog,
    *,
    model: str | None,
    handedness: str | None,
    skinning: str,
    thresholds: ThresholdsIn | None,
    placements: list[ObjectPlacement],
) -> Scene:
    """The prepared hand (``model``, else the built-in of ``handedness``, else right).

    Raises NotFound for an unknown hand or object id, InvalidInput for a model of the
    other handedness, an object listed twice or a pose that is not rigid.
    """
    if model is not None:
        hand = hands.hand(model)
        side = hand.model.handedness
        if handedness is not None and side != handedness:
            raise InvalidInput(f"the hand is {handedness!r} but model '{model}' is a {side} hand")
    else:
        hand = hands.default(handedness or "right")
    placed, seen = [], set()
    for i, p in enumerate(placements):
        if p.object_id in seen:
            raise InvalidInput(f"object '{p.object_id}' is listed twice (objects[{i}])")
        seen.add(p.object_id)
        pose = parse_object_pose(
            None if p.pose is None else p.pose.model_dump(exclude_none=True),
            f"the pose of objects[{i}] ('{p.object_id}')",
        )
        placed.append(PlacedObject(objects.model(p.object_id), pose))
    limits = Thresholds.from_mapping(thresholds.overrides() if thresholds else None)
    return Scene(hand, placed, skinning, limits)


# -- the session store on app.state ----------------------------------------------------

_CREATE_LOCK = threading.Lock()


async def get_sessions(conn: HTTPConnection) -> SessionStore:
    """Dependency: ``app.state.sessions``, created on first use from the settings.

    ``async`` because it never blocks: FastAPI runs a sync dependency in the thread
    pool, a hop that costs more than the lookup.
    """
    state = conn.app.state
    store = getattr(state, "sessions", None)
    if store is None:
        with _CREATE_LOCK:
            store = getattr(state, "sessions", None)
            if store is None:
                settings = state.settings
                store = SessionStore(settings.session_ttl_s, settings.max_sessions)
                state.sessions = store
    return store
